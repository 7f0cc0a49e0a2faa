//! The damaged-state and random-call checks of `fmu_runtime::testing` on Membrane.fmu, and a
//! forged air charge refused by name.

use super::resources;
use crate::MembraneFmu;
use fmu_runtime::fmi2::fmi2Component;
use fmu_runtime::testing::{check_damaged_states, check_fuzz_calls, check_fuzz_states};
use fmu_runtime::testing::{forged_state_is_refused, replace_last, Master, Run};
use rand_chacha::rand_core::{RngCore, SeedableRng};

/// The physical no-slip model on the coarse tables, with a leak.
fn ready(m: &Master<MembraneFmu>, name: &str) -> fmi2Component {
    m.ready(name, Some(resources()), &[("leak_rate", 1e-8)])
}

/// A piston ramp with the plate 10 mm from the free membrane (inside the coarse tables).
fn inputs(m: &Master<MembraneFmu>, c: fmi2Component, k: usize) {
    m.set(c, "piston", 0.7 + 0.01 * (k % 10) as f64);
    let (_, free) = m.get(c, "free_deflection");
    m.set(c, "compression", (free - 10e-3).max(0.0));
}

fn run() -> Run<'static, MembraneFmu> {
    Run::new(&ready, &inputs, 1.0, 3)
}

#[test]
fn a_forged_negative_air_charge_is_refused_and_the_instance_steps_on() {
    // The air charge after the warm-up, read as the output air_charge (= the core's
    // `gas`, serialized after the variables, so its last copy in the bytes).
    let gas = run().after_warmup("air_charge");
    assert!(gas > 0.0);
    forged_state_is_refused(
        &run(),
        &|p| replace_last(p, gas, -gas),
        "membrane: air charge = -",
    );
    forged_state_is_refused(
        &run(),
        &|p| replace_last(p, gas, f64::NAN),
        "membrane: air charge = NaN",
    );
}

#[test]
fn a_damaged_serialized_state_is_refused_and_the_instance_stays_usable() {
    check_damaged_states(&run());
}

#[test]
fn fuzzed_serialized_states_never_reach_a_panic() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x17_11_06);
    let r = check_fuzz_states("membrane", &run(), 3000, &mut || rng.next_u64());
    // Kinds 3-8 (2/3 of the mutations) are refused past the envelope often enough that
    // the FMU's checks are exercised (a count of this seed, with margin).
    assert!(r.refused_inside > 100, "{r:?}");
}

#[test]
fn random_call_sequences_never_return_fatal() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x17_11_07);
    // Fewer than for the other FMUs: each fresh instance reads the tables (slow unoptimised).
    let r = check_fuzz_calls("membrane", &run(), 120, 50, &mut || rng.next_u64());
    // The sequences reach the parts they are for (counts of this seed, with margin).
    assert!(r.steps > 500 && r.error > 1000 && r.mutated > 200, "{r:?}");
}
