//! The tests of the actuator commands: the sensor reading, the extension lever arm, the
//! thickness bound and the geometric gap estimate.

use membrane::design;
use membrane::{Actuator, ActuatorParams};

use super::*;

#[test]
fn sensor_reading_rounds_to_the_adc_step() {
    // 1.2 MPa / 1024 = 1171.875 Pa (Fig. 5-10: 1.2 MPa sensor, 10-bit ADC).
    assert_eq!(sensor_reading(1171.875 * 3.4), 1171.875 * 3.0);
    assert_eq!(sensor_reading(1171.875 * 3.6), 1171.875 * 4.0);
}

#[test]
fn lever_arm_inverts_the_extension_formula() {
    // With the Fig. 5-2 arm (124 mm) the formula gives the library's extension value back.
    let k = table_5_4()[0].computed;
    let s = extension_lever_arm_for(k);
    assert!((s - 0.124).abs() < 1e-9, "{s}");
}

#[test]
fn thickness_bound_brackets_the_objective() {
    // At the bound the thickness term alone plus the smallest radius terms (2 lambda) equals
    // the objective (Eq. 5-32 with R = 20 mm).
    let (lo, hi) = thickness_bound(0.12);
    for h in [lo, hi] {
        assert!((design::objective(h, 20e-3, 20e-3) - 0.12).abs() < 1e-12);
    }
}

#[test]
fn geometric_estimate_recovers_the_gap_from_exact_pressure() {
    // Round trip through the model: the pressure of the state at a known gap, read without
    // quantisation, gives that gap back once the membrane touches, and delta(u) before.
    let act = Actuator::geometric(ActuatorParams::tested_side_fitted()).unwrap();
    let (est, free) = gap_estimates(&act, &[8e-3], 21, |p| p);
    assert!(!est[0].estimated.is_empty());
    for &(u, d) in &est[0].estimated {
        let delta = free.iter().find(|f| f.0 == u).unwrap().1;
        let expect = delta.min(8e-3);
        assert!((d - expect).abs() < 1e-9, "u {u}: {d} vs {expect}");
    }
}
