//! The physical model at its edges (base-plate contact, a plate closer than the tables, the
//! limit point, a flat membrane), the packaged resources, and the compression evaluated from
//! force and stiffness.

use super::*;

/// Force and stiffness at compression x (a read at the inputs).
fn force_stiffness(m: &mut MembraneFmu, v: &mut MembraneVars, x: f64) -> (f64, f64) {
    v.compression = x;
    m.update_outputs(v).unwrap();
    (v.force, v.stiffness)
}

#[test]
fn compression_beyond_the_free_deflection_is_base_plate_contact() {
    // x > delta(u) is no Discard: the head presses the flattened membrane onto the base
    // plate: F = F(delta) + BASE_PLATE_STIFFNESS (x - delta), k = BASE_PLATE_STIFFNESS
    // (the contact law of membrane::InflatedMembrane::state_extended).
    for model in [0, 1] {
        let mut v = MembraneVars {
            model,
            piston: 0.7,
            ..Default::default()
        };
        let mut m = initialized(&mut v).unwrap();
        let delta = v.free_deflection;
        let (f_delta, _) = force_stiffness(&mut m, &mut v, delta);
        let (f, k) = force_stiffness(&mut m, &mut v, delta + 1e-3);
        println!("model {model}: F(delta) {f_delta:.4} N, F(delta + 1 mm) {f:.4} N, k {k:.0} N/m");
        assert!(v.gap < 0.0 && (v.gap + 1e-3).abs() < 1e-12, "gap {}", v.gap);
        // Expected: the law itself, to round-off.
        let expected = f_delta + membrane::BASE_PLATE_STIFFNESS * 1e-3;
        assert!(
            (f - expected).abs() < 1e-9 * expected,
            "model {model}: {f} vs {expected}"
        );
        assert_eq!(k, membrane::BASE_PLATE_STIFFNESS);
        // The base plate's part is the penalty spring alone (BASE_PLATE_STIFFNESS * 1 mm).
        assert!((v.base_plate_force - membrane::BASE_PLATE_STIFFNESS * 1e-3).abs() < 1e-6);
        // Continuous at delta: a step of 1 nm changes F by about k * 1 nm.
        let (f_in, _) = force_stiffness(&mut m, &mut v, delta + 1e-9);
        assert!((f_in - f_delta).abs() < 2.0 * membrane::BASE_PLATE_STIFFNESS * 1e-9);
        // The step accepts it too, with finite outputs.
        v.compression = delta + 1e-3;
        m.do_step(0.0, 1.0, &mut v).unwrap();
        assert!(v.force.is_finite() && v.pressure.is_finite());
    }
    // A flat membrane (u = 0, delta = 0): the plate alone carries the load.
    let mut v = MembraneVars {
        piston: 0.0,
        ..Default::default()
    };
    let mut m = initialized(&mut v).unwrap();
    assert_eq!(v.free_deflection, 0.0);
    let (f, k) = force_stiffness(&mut m, &mut v, 5e-3);
    // Expected: BASE_PLATE_STIFFNESS * 5 mm (no membrane force at a flat membrane).
    assert!(
        (f - membrane::BASE_PLATE_STIFFNESS * 5e-3).abs() < 1e-9,
        "{f}"
    );
    assert_eq!(k, membrane::BASE_PLATE_STIFFNESS);
}

#[test]
fn plate_closer_than_the_tables_continues_the_edge_state() {
    // Physical model: the coarse test tables end at D/R = 0.1; between there and the clamp
    // plane force and stiffness continue from the edge to first order (the stiffness held).
    let mut v = MembraneVars {
        piston: 0.7,
        ..Default::default()
    };
    let mut m = initialized(&mut v).unwrap();
    let (delta, rr) = (v.free_deflection, v.radius);
    let x_m = delta - 0.1 * rr * (1.0 + 1e-9);
    let (f_m, k_m) = force_stiffness(&mut m, &mut v, x_m);
    for frac in [0.08, 0.05, 0.01] {
        let x = delta - frac * rr;
        let (f, k) = force_stiffness(&mut m, &mut v, x);
        println!("D/R {frac}: F {f:.4} N, k {k:.1} N/m (edge: {f_m:.4} N, {k_m:.1} N/m)");
        // Expected: the linear continuation F(x_m) + k(x_m) (x - x_m).
        let expected = f_m + k_m * (x - x_m);
        assert!((f - expected).abs() < 1e-9 * expected, "{f} vs {expected}");
        assert_eq!(k, k_m);
        assert!(v.pressure.is_finite() && v.pressure > 0.0);
        assert!(v.contact_radius > 0.0 && v.contact_radius <= rr);
        assert!((v.gap - frac * rr).abs() < 1e-12);
    }
    // Continuous at the table's edge: central finite difference of the tabulated force just
    // inside equals the continuation's slope to the interpolation error (5 %).
    let h = 1e-6;
    let (f_lo, _) = force_stiffness(&mut m, &mut v, x_m - h);
    let (f_hi, _) = force_stiffness(&mut m, &mut v, x_m + h);
    let fd = (f_hi - f_lo) / (2.0 * h);
    assert!((fd - k_m).abs() < 0.05 * k_m, "FD {fd} vs k {k_m}");
}

#[test]
fn inflation_past_the_limit_point_is_a_discard() {
    // A piston volume far above Table 5-7's inflates the membrane past the limit point
    // (Section 5-5-4) at full input.
    let mut v = MembraneVars {
        model: 0,
        side_piston_volume: 2e-3,
        piston: 0.0,
        ..Default::default()
    };
    let mut m = initialized(&mut v).unwrap();
    v.piston = 1.0;
    match m.update_outputs(&mut v) {
        Err(ModelError::Discard(msg)) => assert!(msg.contains("limit point"), "{msg}"),
        other => panic!("expected Discard, got {other:?}"),
    }
}

#[test]
fn flat_membrane_reports_finite_outputs() {
    // u + u_off = 0: flat membrane at atmospheric pressure (Eq. 5-12), R0 infinite, kappa 0.
    let mut v = MembraneVars {
        model: 0,
        piston: 0.0,
        ..Default::default()
    };
    initialized(&mut v).unwrap();
    assert_eq!((v.free_deflection, v.pressure, v.force), (0.0, 0.0, 0.0));
    assert_eq!(v.sphere_curvature, 0.0);
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "generates the full default tables; run with --release"
)]
fn packaged_resources_are_deterministic_and_load() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    MembraneFmu::write_resources(a.path()).unwrap();
    MembraneFmu::write_resources(b.path()).unwrap();
    for file in [
        NO_SLIP_TABLES,
        FRICTIONLESS_TABLES,
        NO_SLIP_TABLES_BINARY,
        FRICTIONLESS_TABLES_BINARY,
    ] {
        let (x, y) = (
            std::fs::read(a.path().join(file)).unwrap(),
            std::fs::read(b.path().join(file)).unwrap(),
        );
        assert!(!x.is_empty());
        assert!(x == y, "{file} differs between two generations");
    }
    // Text and binary forms hold the same tables.
    for (text, binary) in [
        (NO_SLIP_TABLES, NO_SLIP_TABLES_BINARY),
        (FRICTIONLESS_TABLES, FRICTIONLESS_TABLES_BINARY),
    ] {
        let bin = std::fs::read(a.path().join(binary)).unwrap();
        assert_eq!(
            table_file::read_tables_binary(&bin).unwrap(),
            table_file::load(&a.path().join(text)).unwrap()
        );
    }
    // The default-grid tables reproduce the library's tables generated in memory.
    let mut v = MembraneVars {
        piston: 0.6,
        ..Default::default()
    };
    let mut m = MembraneFmu::new(&v, Some(a.path())).unwrap();
    m.exit_initialization(&mut v).unwrap();
    let t = MechanicsTables::generate(Contact::NoSlip, &TableSpec::default()).unwrap();
    let act = Actuator::physical(ActuatorParams::side_optimal(), Arc::new(t)).unwrap();
    v.compression = v.free_deflection - 10e-3;
    m.update_outputs(&mut v).unwrap();
    let st = act.state(0.6, v.compression).unwrap();
    assert_eq!((v.force, v.stiffness), (st.force, st.stiffness));
    // And the FMU on its packaged tables agrees with the library's table-free direct solve
    // (shooting + Boyle) to the library's own table acceptance tolerance, 1e-4 relative.
    for (model, contact) in [(1, Contact::NoSlip), (2, Contact::Frictionless)] {
        for set in [1, 2] {
            let mut v = MembraneVars {
                model,
                set,
                piston: 0.6,
                ..Default::default()
            };
            let mut m = MembraneFmu::new(&v, Some(a.path())).unwrap();
            m.exit_initialization(&mut v).unwrap();
            v.compression = v.free_deflection - 10e-3;
            m.update_outputs(&mut v).unwrap();
            let prm = if set == 1 {
                ActuatorParams::side_optimal()
            } else {
                ActuatorParams::back_optimal()
            };
            let d =
                membrane::direct::closed_state(&prm, contact, 0.6, v.compression, 0.01).unwrap();
            let (ep, ef) = (v.pressure / d.pressure - 1.0, v.force / d.force - 1.0);
            println!("{contact:?} set {set}: rel. error P {ep:.1e}, F {ef:.1e}");
            assert!(
                ep.abs() <= 1e-4 && ef.abs() <= 1e-4,
                "{contact:?} set {set}: rel. error P {ep:e}, F {ef:e}"
            );
        }
    }
}

#[test]
fn evaluated_compression_is_the_compression_of_force_and_stiffness() {
    // The Anatomy FMU builds F(x') = force + stiffness (x' - evaluated_compression): the echo
    // must be the x the library evaluated at, also when a later read is discarded.
    for model in [0, 1] {
        let mut v = MembraneVars {
            model,
            piston: 0.7,
            ..Default::default()
        };
        let mut m = initialized(&mut v).unwrap();
        assert_eq!(v.evaluated_compression, 0.0, "start input x = 0");
        let x1 = v.free_deflection - 10e-3;
        v.compression = x1;
        m.update_outputs(&mut v).unwrap();
        assert_eq!(v.evaluated_compression, x1);
        let (f1, k1) = (v.force, v.stiffness);
        // The linearised spring predicts the force 0.1 mm further to first order: the
        // remainder is second order in the offset (k varies by well under 10 % over 0.1 mm).
        let dx = 1e-4;
        v.compression = x1 + dx;
        m.update_outputs(&mut v).unwrap();
        let linear = f1 + k1 * (v.compression - x1);
        println!(
            "model {model}: F {:.4} N, linearised {linear:.4} N",
            v.force
        );
        assert!((v.force - linear).abs() < 0.1 * k1 * dx, "model {model}");
        // A discarded read keeps force, stiffness and their compression together.
        let kept = v.clone();
        v.compression = -1e-3;
        assert!(matches!(
            m.update_outputs(&mut v),
            Err(ModelError::Discard(_))
        ));
        assert_eq!(
            (v.evaluated_compression, v.force, v.stiffness),
            (kept.evaluated_compression, kept.force, kept.stiffness)
        );
        assert_ne!(v.evaluated_compression, v.compression);
        // A step reports the outputs at t + h for the held input.
        v.compression = x1;
        m.do_step(0.0, 1.0, &mut v).unwrap();
        assert_eq!(v.evaluated_compression, x1);
    }
}
