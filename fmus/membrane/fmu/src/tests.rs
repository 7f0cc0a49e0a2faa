//! Unit tests of the FMU face, calling the `Model` impl directly.
//!
//! Physical-model tests read tables from a resource folder written by [`write_tables`] on a
//! coarse grid (cheap in debug builds; same file format and loading path as the packaged
//! FMU). The test of the real, default-grid resources generates the full tables (seconds
//! optimised, minutes unoptimised) and is ignored in debug builds; `make test` runs
//! `cargo test --release`, which includes it.

use super::*;
use fmu_runtime::modeldesc::Causality;
use fmu_runtime::{Kind, Model, Variables};
use std::sync::OnceLock;

/// Coarse grid covering D/R in [0.1, 0.5]: gaps of 3.9-19.7 mm for the side set.
fn coarse_spec() -> TableSpec {
    TableSpec {
        depth_min: 0.1,
        depth_max: 0.5,
        n_depth: 9,
        radius_max: 1.0,
        n_radius: 11,
        eta_min: 0.005,
        eta_max: 1.3,
        n_eta: 40,
        substeps: 1,
    }
}

/// A resource folder holding coarse tables, written once per test binary.
fn resources() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        write_tables(d.path(), &coarse_spec()).unwrap();
        d
    })
    .path()
}

fn initialized(vars: &mut MembraneVars) -> Result<MembraneFmu, ModelError> {
    let mut m = MembraneFmu::new(vars, Some(resources()))?;
    m.exit_initialization(vars)?;
    Ok(m)
}

/// The library's actuator for the same parameters, built independently of the FMU face.
fn library_actuator(prm: ActuatorParams, model: i32) -> Actuator {
    match model {
        0 => Actuator::geometric(prm).unwrap(),
        1 => Actuator::physical(
            prm,
            Arc::new(table_file::load(&resources().join(NO_SLIP_TABLES)).unwrap()),
        )
        .unwrap(),
        2 => Actuator::physical(
            prm,
            Arc::new(table_file::load(&resources().join(FRICTIONLESS_TABLES)).unwrap()),
        )
        .unwrap(),
        _ => unreachable!(),
    }
}

/// (u, gap) points inside the coarse tables for both sets (gap / R in [0.1, 0.5]).
const POINTS: [(f64, f64); 3] = [(0.5, 8e-3), (0.7, 10e-3), (0.9, 12e-3)];

#[test]
fn declaration_passes_the_runtime_checks_and_describes() {
    assert_eq!(fmu_runtime::check::<MembraneVars>(), Vec::<String>::new());
    let xml = fmu_runtime::model_description_xml::<MembraneFmu>();
    assert!(xml.contains("modelName=\"Membrane\""), "{xml}");
    assert!(xml.contains("modelIdentifier=\"Membrane\""), "{xml}");
    assert!(xml.contains("DisplayUnit name=\"kPa\""), "{xml}");
    // The sphere's curvature has its own unit definition (1/m, base unit m^-1).
    assert!(xml.contains("<Unit name=\"1/m\">"), "{xml}");
    // Every variable has a description; value references are positions.
    for (i, v) in MembraneVars::decls().iter().enumerate() {
        assert!(!v.description.is_empty(), "{} has no description", v.name);
        assert_eq!(v.value_reference as usize, i);
    }
}

#[test]
fn direct_feedthrough_is_declared() {
    let d = MembraneVars::decls();
    let find = |n: &str| d.iter().find(|v| v.name == n).unwrap();
    let index = |n: &str| (find(n).value_reference + 1).to_string(); // 1-based in the XML
    for n in [
        "pressure",
        "force",
        "stiffness",
        "contact_radius",
        "membrane_volume",
        "gap",
        "estimated_gap",
        "relief_valve_open",
    ] {
        assert_eq!(find(n).spec.depends_on, &["piston", "compression"], "{n}");
    }
    for n in ["free_deflection", "sphere_curvature"] {
        assert_eq!(find(n).spec.depends_on, &["piston"], "{n}");
    }
    assert!(find("air_charge").spec.depends_on.is_empty());
    assert_eq!(
        find("evaluated_compression").spec.depends_on,
        &["compression"]
    );
    // Inputs: u in [0, 1], x >= 0 (the runtime refuses values outside on set).
    let u = find("piston");
    assert_eq!(
        (u.spec.causality, u.spec.min, u.spec.max),
        (Causality::Input, Some(0.0), Some(1.0))
    );
    let x = find("compression");
    assert_eq!(
        (x.spec.causality, x.spec.min),
        (Causality::Input, Some(0.0))
    );
    assert_eq!(find("relief_valve_open").kind, Kind::Boolean);
    // The generated ModelStructure lists the dependencies of force on both inputs.
    let xml = fmu_runtime::model_description_xml::<MembraneFmu>();
    let deps = format!(
        "index=\"{}\" dependencies=\"{} {}\"",
        index("force"),
        index("piston"),
        index("compression")
    );
    assert!(xml.contains(&deps), "{deps} not in {xml}");
}

#[test]
fn outputs_equal_the_library_for_every_model_and_set() {
    // Without the valve (its own tests below): the tight library actuator.
    for model in [0, 1, 2] {
        for set in [1, 2] {
            let mut v = MembraneVars {
                model,
                set,
                relief_valve: false,
                ..Default::default()
            };
            let mut m = initialized(&mut v).unwrap();
            let prm = if set == 1 {
                ActuatorParams::side_optimal()
            } else {
                ActuatorParams::back_optimal()
            };
            assert_eq!((v.radius, v.piston_volume), (prm.radius, prm.piston_volume));
            let act = library_actuator(prm.clone(), model);
            assert_eq!(
                (v.limit_deflection, v.limit_pressure),
                act.limit_point(),
                "model {model} set {set}"
            );
            for (u, gap) in POINTS {
                let x = act.free_deflection(u).unwrap() - gap;
                v.piston = u;
                v.compression = x;
                m.update_outputs(&mut v).unwrap();
                let st = act.state(u, x).unwrap();
                let est = act.estimate_gap(u, st.pressure).unwrap();
                let case = format!("model {model} set {set} u {u} x {x}");
                assert_eq!(v.pressure, st.pressure, "{case}");
                assert_eq!(v.force, st.force, "{case}");
                assert_eq!(v.stiffness, st.stiffness, "{case}");
                assert_eq!(v.free_deflection, st.free_deflection, "{case}");
                assert_eq!(v.sphere_curvature, st.sphere_curvature, "{case}");
                // Eq. (5-9): kappa = 1/R0 = 2 delta / (delta^2 + R^2).
                let d = v.free_deflection;
                let r0 = (d * d + prm.radius * prm.radius) / (2.0 * d);
                assert!((v.sphere_curvature * r0 - 1.0).abs() < 1e-14, "{case}");
                assert_eq!(v.contact_radius, st.contact_radius, "{case}");
                assert_eq!(v.membrane_volume, st.membrane_volume, "{case}");
                assert_eq!(v.gap, st.gap, "{case}");
                assert_eq!(v.estimated_gap, est, "{case}");
                assert_eq!(v.air_charge, act.nominal_gas(), "{case}");
                assert_eq!(v.evaluated_compression, x, "{case}");
                assert!(!v.relief_valve_open && v.force > 0.0, "{case}: in contact");
            }
        }
    }
}

#[test]
fn stiffness_output_is_the_slope_of_the_force_output() {
    // Eq. (5-14): k = dF/dx; checked against a central difference of the force output over
    // the compression input (independent of the analytic derivative the library uses).
    for model in [0, 1, 2] {
        let mut v = MembraneVars {
            model,
            piston: 0.7,
            ..Default::default()
        };
        let mut m = initialized(&mut v).unwrap();
        let x0 = v.free_deflection - 10e-3;
        let h = 1e-6;
        let mut force_at = |x: f64| {
            v.compression = x;
            m.update_outputs(&mut v).unwrap();
            (v.force, v.stiffness)
        };
        let (fp, _) = force_at(x0 + h);
        let (fm, _) = force_at(x0 - h);
        let (_, k) = force_at(x0);
        let fd = (fp - fm) / (2.0 * h);
        println!("model {model}: k {k:.3} N/m, central difference {fd:.3} N/m");
        assert!(k > 0.0, "model {model}: k = {k}");
        assert!(
            ((k - fd) / fd).abs() < 1e-3,
            "model {model}: k = {k}, central difference {fd}"
        );
    }
}

#[test]
fn estimated_gap_recovers_the_gap() {
    // Section 5-7-4: the estimator inverts the same model, so with the nominal charge and no
    // valve it returns the true distance d = delta - x (up to its solver tolerance).
    for model in [0, 1, 2] {
        let mut v = MembraneVars {
            model,
            relief_valve: false,
            ..Default::default()
        };
        let mut m = initialized(&mut v).unwrap();
        for (u, gap) in POINTS {
            v.piston = u;
            v.compression = 0.0;
            m.update_outputs(&mut v).unwrap();
            // Free inflation: no contact, the estimate is delta(u) itself.
            assert_eq!(v.estimated_gap, v.free_deflection);
            v.compression = v.free_deflection - gap;
            m.update_outputs(&mut v).unwrap();
            println!(
                "model {model} u {u}: estimated gap - gap = {:.1e} m",
                v.estimated_gap - gap
            );
            assert!(
                (v.estimated_gap - gap).abs() < 1e-7,
                "model {model} u {u}: estimated {} m, true {gap} m",
                v.estimated_gap
            );
        }
    }
}

#[test]
fn set_overrides_choose_the_parameters_in_use() {
    // A back actuator with a custom radius: only back_radius matters for set = 2.
    let mut v = MembraneVars {
        set: 2,
        model: 0,
        back_radius: 50e-3,
        side_radius: 20e-3,
        thickness: 0.3e-3,
        youngs_modulus: 1.57e6,
        input_offset: 0.05,
        tube_volume: 1.25e-5,
        ..Default::default()
    };
    let mut m = initialized(&mut v).unwrap();
    assert_eq!((v.radius, v.piston_volume), (50e-3, 144.5e-6));
    let prm = ActuatorParams {
        thickness: 0.3e-3,
        radius: 50e-3,
        youngs_modulus: 1.57e6,
        piston_volume: 144.5e-6,
        tube_volume: 1.25e-5,
        input_offset: 0.05,
        relief_pressure: None,
        leak_rate: 0.0,
    };
    let act = Actuator::geometric(prm).unwrap();
    v.piston = 0.6;
    v.compression = 2e-3;
    m.update_outputs(&mut v).unwrap();
    assert_eq!(v.force, act.state(0.6, 2e-3).unwrap().force);
}

#[test]
fn compression_changes_outputs_without_a_step() {
    let mut v = MembraneVars::default();
    let mut m = initialized(&mut v).unwrap();
    let delta = v.free_deflection;
    // Initialization at the start inputs u = 0.5, x = 0: free inflation.
    assert_eq!((v.force, v.contact_radius, v.gap), (0.0, 0.0, delta));
    v.compression = delta - 8e-3;
    m.update_outputs(&mut v).unwrap();
    let f1 = v.force;
    v.compression = delta - 7e-3;
    m.update_outputs(&mut v).unwrap();
    assert!(f1 > 0.0 && v.force > f1, "more compression presses harder");
    // Going back gives the same numbers again: no hidden state in update_outputs.
    v.compression = delta - 8e-3;
    m.update_outputs(&mut v).unwrap();
    assert_eq!(v.force, f1);
    assert_eq!(
        v.air_charge,
        ActuatorParams::side_optimal().atmospheric_volume()
    );
}

#[test]
fn model_state_round_trip_resumes() {
    let mut v = MembraneVars {
        leak_rate: 1e-8,
        piston: 0.7,
        ..Default::default()
    };
    let mut m = initialized(&mut v).unwrap();
    v.compression = v.free_deflection - 10e-3;
    m.do_step(0.0, 1.0, &mut v).unwrap();
    let saved = postcard::to_allocvec(&(&m, &v)).unwrap();
    let (mut m2, mut v2): (MembraneFmu, MembraneVars) = postcard::from_bytes(&saved).unwrap();
    assert_eq!(v, v2);
    for k in 1..6 {
        v.piston = 0.7 + 0.01 * k as f64;
        v2.piston = v.piston;
        m.do_step(k as f64, 1.0, &mut v).unwrap();
        m2.do_step(k as f64, 1.0, &mut v2).unwrap();
        assert_eq!(v, v2);
    }
    // A clone (what fmi2GetFMUstate keeps) rolls back exactly: stepping again from it gives
    // the same result, and the leaked air is back.
    let (m_saved, v_saved) = (m.clone(), v.clone());
    m.do_step(6.0, 1.0, &mut v).unwrap();
    assert!(v.air_charge < v_saved.air_charge);
    let (mut m3, mut v3) = (m_saved, v_saved);
    m3.update_outputs(&mut v3).unwrap();
    assert!(v3.air_charge > v.air_charge);
    m3.do_step(6.0, 1.0, &mut v3).unwrap();
    assert_eq!(v3, v);
}

#[test]
fn leak_removes_rate_times_step() {
    // Definition of leak_rate: volume at P_atm per second; over h the charge drops by rate * h.
    let rate = 2e-8; // m^3/s = 0.02 mL/s
    let mut v = MembraneVars {
        model: 0,
        leak_rate: rate,
        piston: 0.7,
        relief_valve: false,
        ..Default::default()
    };
    let mut m = initialized(&mut v).unwrap();
    v.compression = v.free_deflection - 10e-3;
    m.update_outputs(&mut v).unwrap();
    let (gas0, delta0) = (v.air_charge, v.free_deflection);
    m.do_step(0.0, 5.0, &mut v).unwrap();
    assert!((gas0 - v.air_charge - rate * 5.0).abs() < 1e-15);
    assert!(v.free_deflection < delta0, "less air inflates less");
    // The same as the library's state with that charge.
    let act = library_actuator(ActuatorParams::side_optimal(), 0);
    let st = act
        .state_with_gas(0.7, v.compression, v.air_charge)
        .unwrap();
    assert_eq!(v.pressure, st.pressure);
    // leak_rate is tunable: setting it to 0 stops the loss.
    v.leak_rate = 0.0;
    let gas1 = v.air_charge;
    m.do_step(5.0, 5.0, &mut v).unwrap();
    assert_eq!(v.air_charge, gas1);
}

#[test]
fn relief_valve_holds_the_opening_pressure_and_vents_in_the_step() {
    for model in [0, 1] {
        let mut v = MembraneVars {
            model,
            piston: 0.7,
            ..Default::default()
        };
        let mut m = initialized(&mut v).unwrap();
        v.compression = v.free_deflection - 8e-3;
        m.update_outputs(&mut v).unwrap();
        let (p_tight, f_tight) = (v.pressure, v.force);
        // A valve set for half that force opens below that pressure.
        let mut v = MembraneVars {
            model,
            piston: 0.7,
            relief_valve: true,
            relief_force: 0.5 * f_tight,
            ..Default::default()
        };
        let mut m = initialized(&mut v).unwrap();
        let pr = v.relief_pressure;
        assert!(pr > 0.0 && pr < p_tight, "model {model}: {pr} Pa");
        let x = v.free_deflection - 8e-3;
        v.compression = x;
        m.update_outputs(&mut v).unwrap();
        assert!(v.relief_valve_open, "model {model}");
        assert_eq!(v.pressure, pr);
        let gas0 = v.air_charge;
        // The library's relief state tells how much air the valve vents.
        let mut prm = ActuatorParams::side_optimal();
        prm.relief_pressure = Some(pr);
        let st = library_actuator(prm, model).state(0.7, x).unwrap();
        assert!(st.relief_open && st.gas_volume < gas0);
        m.do_step(0.0, 1.0, &mut v).unwrap();
        assert_eq!(v.air_charge, st.gas_volume, "model {model}");
        // With the air vented the pressure at this compression does not exceed the threshold.
        assert!(
            v.pressure <= pr * (1.0 + 1e-9),
            "model {model}: {}",
            v.pressure
        );
    }
}

#[test]
fn bad_parameters_are_refused_naming_the_variable() {
    let d = MembraneVars::default;
    let cases: Vec<(MembraneVars, &str)> = vec![
        (
            MembraneVars {
                thickness: 0.0,
                ..d()
            },
            "thickness",
        ),
        (
            MembraneVars {
                side_radius: -1e-3,
                ..d()
            },
            "side_radius",
        ),
        (
            MembraneVars {
                set: 2,
                back_radius: 0.0,
                ..d()
            },
            "back_radius",
        ),
        (
            MembraneVars {
                side_piston_volume: -1e-6,
                ..d()
            },
            "side_piston_volume",
        ),
        (
            MembraneVars {
                set: 2,
                back_piston_volume: 0.0,
                tube_volume: 0.0,
                ..d()
            },
            "back_piston_volume",
        ),
        (
            MembraneVars {
                tube_volume: -1e-6,
                ..d()
            },
            "tube_volume",
        ),
        (
            MembraneVars {
                youngs_modulus: 0.0,
                ..d()
            },
            "youngs_modulus",
        ),
        (
            MembraneVars {
                input_offset: 1.0,
                ..d()
            },
            "input_offset",
        ),
        (
            MembraneVars {
                relief_valve: true,
                relief_force: 0.0,
                ..d()
            },
            "relief_force",
        ),
        (MembraneVars { set: 3, ..d() }, "set"),
        (MembraneVars { model: 5, ..d() }, "model"),
        (
            MembraneVars {
                leak_rate: f64::NAN,
                ..d()
            },
            "leak_rate",
        ),
    ];
    for (mut v, name) in cases {
        match initialized(&mut v) {
            Err(ModelError::Error(msg)) => {
                assert!(
                    msg.contains(&format!("parameter {name} =")),
                    "{msg} should name {name}"
                )
            }
            other => panic!("{name}: expected ModelError::Error, got {other:?}"),
        }
    }
}

#[test]
fn physical_model_without_resources_is_refused_geometric_runs() {
    for (model, file) in [(1, NO_SLIP_TABLES_BINARY), (2, FRICTIONLESS_TABLES_BINARY)] {
        let mut v = MembraneVars {
            model,
            ..Default::default()
        };
        let mut m = MembraneFmu::new(&v, None).unwrap();
        match m.exit_initialization(&mut v) {
            Err(ModelError::Error(msg)) => {
                assert!(msg.contains("model = ") && msg.contains(file), "{msg}")
            }
            other => panic!("expected an error, got {other:?}"),
        }
        // A folder without the file names the path it tried.
        let empty = tempfile::tempdir().unwrap();
        let mut m = MembraneFmu::new(&v, Some(empty.path())).unwrap();
        match m.exit_initialization(&mut v) {
            Err(ModelError::Error(msg)) => assert!(
                msg.contains(&empty.path().join(file).display().to_string()),
                "{msg}"
            ),
            other => panic!("expected an error, got {other:?}"),
        }
    }
    let mut v = MembraneVars {
        model: 0,
        ..Default::default()
    };
    let mut m = MembraneFmu::new(&v, None).unwrap();
    m.exit_initialization(&mut v).unwrap();
    assert!(v.free_deflection > 0.0);
}

#[test]
fn physics_refusals_discard_and_keep_the_outputs() {
    for model in [0, 1] {
        let mut v = MembraneVars {
            model,
            piston: 0.7,
            ..Default::default()
        };
        let mut m = initialized(&mut v).unwrap();
        v.compression = v.free_deflection - 10e-3;
        m.update_outputs(&mut v).unwrap();
        let before = v.clone();
        // A negative compression is no input of the model (the plate off the membrane).
        v.compression = -1e-3;
        let e = m.update_outputs(&mut v).unwrap_err();
        match &e {
            ModelError::Discard(msg) => {
                assert!(msg.contains("piston = 0.7") && msg.contains("compression ="))
            }
            other => panic!("expected Discard, got {other:?}"),
        }
        assert_eq!(
            v.status,
            MembraneStatus::Compression as i32,
            "status says why"
        );
        assert_eq!(
            MembraneVars {
                compression: before.compression,
                status: before.status,
                ..v.clone()
            },
            before,
            "outputs but status are kept"
        );
        // do_step refuses the same way and changes nothing.
        let e2 = m.do_step(0.0, 1.0, &mut v).unwrap_err();
        assert!(matches!(e2, ModelError::Discard(_)));
        assert_eq!(v.pressure, before.pressure);
    }
}

/// Force and stiffness at compression x (a read at the inputs).
fn force_stiffness(m: &mut MembraneFmu, v: &mut MembraneVars, x: f64) -> (f64, f64) {
    v.compression = x;
    m.update_outputs(v).unwrap();
    (v.force, v.stiffness)
}

#[test]
fn compression_beyond_the_free_deflection_is_base_plate_contact() {
    // Issue #6: x > delta(u) was a Discard; now the head presses the flattened membrane onto
    // the base plate: F = F(delta) + BASE_PLATE_STIFFNESS (x - delta), k = BASE_PLATE_STIFFNESS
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

/// Serialized FMU state of the model, as the runtime's fmi2SerializeFMUstate carries it.
fn serialized(m: &MembraneFmu, v: &MembraneVars) -> Vec<u8> {
    postcard::to_allocvec(&(m, v)).unwrap()
}

/// Steps `m` through a fixed input sequence (piston ramp, leak rate changed half-way) and
/// returns the variables after each step.
fn run(m: &mut MembraneFmu, v: &mut MembraneVars, t0: f64) -> Vec<MembraneVars> {
    (0..6)
        .map(|k| {
            v.piston = 0.7 + 0.01 * k as f64;
            if k == 3 {
                v.leak_rate = 3e-8;
            }
            m.do_step(t0 + k as f64, 1.0, v).unwrap();
            v.clone()
        })
        .collect()
}

#[test]
fn serialized_state_names_its_tables_and_restores_bit_identically_in_another_instance() {
    // Instance A on the shared coarse tables, stepped with a leak.
    let mut va = MembraneVars {
        leak_rate: 1e-8,
        piston: 0.7,
        ..Default::default()
    };
    let mut a = initialized(&mut va).unwrap();
    va.compression = va.free_deflection - 10e-3;
    a.do_step(0.0, 1.0, &mut va).unwrap();
    let bytes = serialized(&a, &va);
    // The tables are a resource: the state holds a reference (file name and fingerprint).
    let table_bytes = std::fs::read(resources().join(NO_SLIP_TABLES_BINARY))
        .unwrap()
        .len();
    println!(
        "serialized state {} bytes, table file {table_bytes} bytes",
        bytes.len()
    );
    assert!(bytes.len() < 1024, "{} bytes", bytes.len());
    // Instance B: another resource folder holding copies of the same files, initialized,
    // then the state restored into it (what fmi2DeSerializeFMUstate + fmi2SetFMUstate do).
    let copy = tempfile::tempdir().unwrap();
    for f in [NO_SLIP_TABLES_BINARY, FRICTIONLESS_TABLES_BINARY] {
        std::fs::copy(resources().join(f), copy.path().join(f)).unwrap();
    }
    let mut vb = MembraneVars::default();
    let mut instance = MembraneFmu::new(&vb, Some(copy.path())).unwrap();
    instance.exit_initialization(&mut vb).unwrap();
    let mut b: MembraneFmu;
    (b, vb) = postcard::from_bytes(&bytes).unwrap();
    assert_eq!(vb, va);
    b.deserialized(&instance, Some(copy.path())).unwrap();
    // The restored state shares the tables of the instance it went into (no file read, no
    // registry): the same allocation.
    let tables = |m: &MembraneFmu| {
        m.core
            .as_ref()
            .unwrap()
            .tables
            .as_ref()
            .unwrap()
            .data
            .clone()
    };
    assert!(Arc::ptr_eq(
        &tables(&b).unwrap(),
        &tables(&instance).unwrap()
    ));
    assert_eq!(b.resources.as_deref(), Some(copy.path()));
    // Both continue identically, bit for bit (assert_eq! on f64 fields), through a change of
    // the tunable leak_rate (which rebuilds the actuator) ...
    let (ra, rb) = (run(&mut a, &mut va, 1.0), run(&mut b, &mut vb, 1.0));
    assert_eq!(ra, rb);
    assert!(ra[5].air_charge < ra[0].air_charge, "the leak acts");
    // ... and their states serialize to the same bytes, but for the resource folder each
    // belongs to.
    b.resources = a.resources.clone();
    assert_eq!(serialized(&a, &va), serialized(&b, &vb));
}

#[test]
fn restored_state_reads_its_tables_from_the_folder_of_its_instance() {
    // The state is deserialized into an instance that holds no tables (instantiated, not
    // initialized) in another folder; A and its folder are gone. The tables must be read from
    // the new instance's folder, the file having the recorded fingerprint.
    let first = tempfile::tempdir().unwrap();
    write_tables(first.path(), &coarse_spec()).unwrap();
    let mut va = MembraneVars {
        leak_rate: 1e-8,
        piston: 0.7,
        ..Default::default()
    };
    let mut a = MembraneFmu::new(&va, Some(first.path())).unwrap();
    a.exit_initialization(&mut va).unwrap();
    va.compression = va.free_deflection - 10e-3;
    a.do_step(0.0, 1.0, &mut va).unwrap();
    let bytes = serialized(&a, &va);
    let expected = run(&mut a, &mut va, 1.0);
    drop(a);
    let second = tempfile::tempdir().unwrap();
    for f in [NO_SLIP_TABLES_BINARY, FRICTIONLESS_TABLES_BINARY] {
        std::fs::copy(first.path().join(f), second.path().join(f)).unwrap();
    }
    drop(first);
    let b = MembraneFmu::new(&MembraneVars::default(), Some(second.path())).unwrap();
    let (mut m, mut v): (MembraneFmu, MembraneVars) = postcard::from_bytes(&bytes).unwrap();
    let core = m.core.as_ref().unwrap();
    assert!(
        core.actuator.is_none() && core.tables.as_ref().unwrap().data.is_none(),
        "a deserialized state carries no tables"
    );
    m.deserialized(&b, Some(second.path())).unwrap();
    assert!(m
        .core
        .as_ref()
        .unwrap()
        .tables
        .as_ref()
        .unwrap()
        .data
        .is_some());
    assert_eq!(run(&mut m, &mut v, 1.0), expected);
    // Into an instance whose folder lacks the file, the deserialization is refused by name.
    let empty = tempfile::tempdir().unwrap();
    let c = MembraneFmu::new(&MembraneVars::default(), Some(empty.path())).unwrap();
    let (mut m, _): (MembraneFmu, MembraneVars) = postcard::from_bytes(&bytes).unwrap();
    match m.deserialized(&c, Some(empty.path())) {
        Err(ModelError::Error(msg)) => {
            assert!(
                msg.contains(NO_SLIP_TABLES_BINARY) && msg.contains("same Membrane.fmu"),
                "{msg}"
            )
        }
        other => panic!("expected an error, got {other:?}"),
    }
}

#[test]
fn every_instance_owns_its_tables() {
    // No process-wide state: two instances initialized from the same folder each read their
    // own tables; an FMU state saved from one (fmi2GetFMUstate keeps a clone) shares that
    // instance's tables only.
    let mut va = MembraneVars::default();
    let a = initialized(&mut va).unwrap();
    let mut vb = MembraneVars::default();
    let b = initialized(&mut vb).unwrap();
    let tables = |m: &MembraneFmu| {
        m.core
            .as_ref()
            .unwrap()
            .tables
            .as_ref()
            .unwrap()
            .data
            .clone()
            .unwrap()
    };
    assert!(!Arc::ptr_eq(&tables(&a), &tables(&b)));
    assert_eq!(*tables(&a), *tables(&b));
    let saved = a.clone();
    assert!(Arc::ptr_eq(&tables(&saved), &tables(&a)));
    assert_eq!(va, vb);
}

#[test]
fn restored_state_without_its_tables_is_an_error_naming_them() {
    let mut v = MembraneVars::default();
    let m = initialized(&mut v).unwrap();
    let (mut m, mut v): (MembraneFmu, MembraneVars) =
        postcard::from_bytes(&serialized(&m, &v)).unwrap();
    // A state of tables that exist nowhere: another fingerprint, nothing attached.
    let core = m.core.as_mut().unwrap();
    core.actuator = None;
    let t = core.tables.as_mut().unwrap();
    t.key.fingerprint ^= 1;
    t.data = None;
    match m.update_outputs(&mut v) {
        Err(ModelError::Error(msg)) => {
            assert!(
                msg.contains(NO_SLIP_TABLES_BINARY) && msg.contains("same Membrane.fmu"),
                "{msg}"
            )
        }
        other => panic!("expected an error, got {other:?}"),
    }
}

#[test]
fn discarded_step_after_a_leak_rate_change_changes_nothing() {
    let mut v = MembraneVars {
        piston: 0.7,
        ..Default::default()
    };
    let mut m = initialized(&mut v).unwrap();
    v.compression = v.free_deflection - 10e-3;
    m.do_step(0.0, 1.0, &mut v).unwrap();
    let before = postcard::to_allocvec(&m).unwrap();
    // New leak rate, and an input the physics refuses: the step is discarded.
    v.leak_rate = 1e-8;
    v.compression = -1e-3;
    assert!(matches!(
        m.do_step(1.0, 1.0, &mut v),
        Err(ModelError::Discard(_))
    ));
    assert_eq!(postcard::to_allocvec(&m).unwrap(), before);
    // The next good step uses the new rate: 1e-8 m^3/s over 1 s.
    v.compression = v.free_deflection - 10e-3;
    let gas = v.air_charge;
    m.do_step(1.0, 1.0, &mut v).unwrap();
    assert!((gas - v.air_charge - 1e-8).abs() < 1e-18);
}

#[test]
fn gap_estimate_off_changes_only_estimated_gap() {
    for model in [0, 1, 2] {
        let outputs = |gap_estimate: bool| {
            let mut v = MembraneVars {
                model,
                piston: 0.7,
                leak_rate: 1e-8,
                gap_estimate,
                ..Default::default()
            };
            let mut m = initialized(&mut v).unwrap();
            v.compression = v.free_deflection - 10e-3;
            m.update_outputs(&mut v).unwrap();
            let read = v.clone();
            m.do_step(0.0, 1.0, &mut v).unwrap();
            (read, v)
        };
        let (on, off) = (outputs(true), outputs(false));
        for (a, b) in [(&on.0, &off.0), (&on.1, &off.1)] {
            assert!(
                a.estimated_gap > 0.0 && b.estimated_gap == 0.0,
                "model {model}"
            );
            let same = MembraneVars {
                estimated_gap: a.estimated_gap,
                gap_estimate: true,
                ..b.clone()
            };
            assert_eq!(&same, a, "model {model}");
        }
    }
}

#[test]
fn memo_of_the_last_evaluation_is_invisible() {
    // A step right after a read at the same inputs reuses that read's evaluation; it must
    // give what a step without the read gives (valve venting and leak change the charge).
    for model in [0, 1] {
        let start = MembraneVars {
            model,
            piston: 0.7,
            leak_rate: 1e-8,
            relief_valve: true,
            relief_force: 5.0,
            ..Default::default()
        };
        let (mut va, mut vb) = (start.clone(), start);
        let (mut a, mut b) = (initialized(&mut va).unwrap(), initialized(&mut vb).unwrap());
        for k in 0..4 {
            let x = va.free_deflection - (10e-3 - 1e-3 * k as f64);
            va.compression = x;
            vb.compression = x;
            a.update_outputs(&mut va).unwrap();
            assert!(va.relief_valve_open, "model {model}: the valve vents");
            a.do_step(k as f64, 1.0, &mut va).unwrap();
            b.do_step(k as f64, 1.0, &mut vb).unwrap();
            assert_eq!(va, vb, "model {model} step {k}");
        }
    }
}

/// Two-sided z bound of the statistical tests of the force noise: P(|N(0,1)| > 4) = 6.3e-5 per
/// check for a correct implementation (the seeds are fixed, so the tests are deterministic).
const Z: f64 = 4.0;

// The chi-square quantile by the Wilson-Hilferty approximation (relative error below 1e-5 for k
// in the thousands).
use common::chi2_quantile;

/// `measured_force - force` after each of `n` steps of a geometric-model membrane (cheap) with
/// noise `sd` and `seed`, the compression changing every step.
fn noise_samples(sd: f64, seed: i32, n: usize) -> Vec<f64> {
    let mut v = MembraneVars {
        model: 0,
        piston: 0.7,
        force_noise_sd: sd,
        seed,
        gap_estimate: false,
        ..Default::default()
    };
    let mut m = initialized(&mut v).unwrap();
    let x0 = v.free_deflection - 10e-3;
    let mut out = vec![v.measured_force - v.force];
    for k in 1..n {
        v.compression = x0 + 1e-3 * (k % 7) as f64;
        m.do_step(k as f64, 1.0, &mut v).unwrap();
        out.push(v.measured_force - v.force);
    }
    out
}

#[test]
fn force_noise_has_the_declared_distribution() {
    // Section 7-5-1 step 4: v_F ~ N(0, sd^2), here sd = 1 N (the thesis' value) and 2.5 N.
    // Mean within +-Z sd / sqrt(n) (the mean of n normals has sd sd/sqrt(n)); variance in the
    // chi-square band (n-1) s^2 / sd^2 ~ chi2(n-1) (exact for normal samples); lag-1
    // correlation within +-Z / sqrt(n) (independent draws, one per communication point).
    let n = 20_000;
    for (sd, seed) in [(1.0, 11), (2.5, 12)] {
        let x = noise_samples(sd, seed, n);
        let nf = n as f64;
        let mean = x.iter().sum::<f64>() / nf;
        let var = x.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (nf - 1.0);
        let lag1 = x
            .windows(2)
            .map(|w| (w[0] - mean) * (w[1] - mean))
            .sum::<f64>()
            / ((nf - 1.0) * var);
        eprintln!(
            "sd {sd}: n {n}, mean {mean:e}, std {:e}, lag-1 correlation {lag1:e}",
            var.sqrt()
        );
        assert!(mean.abs() < Z * sd / nf.sqrt(), "mean {mean}");
        let lo = chi2_quantile(nf - 1.0, -Z) * sd * sd / (nf - 1.0);
        let hi = chi2_quantile(nf - 1.0, Z) * sd * sd / (nf - 1.0);
        assert!(lo < var && var < hi, "variance {var} outside [{lo}, {hi}]");
        assert!(lag1.abs() < Z / nf.sqrt(), "lag-1 correlation {lag1}");
    }
}

#[test]
fn force_noise_is_drawn_once_per_communication_point() {
    // Many reads inside one communication step (the master's anatomy-membrane loop: other
    // compressions, direct feedthrough) see one sample; the next successful step draws a new
    // one; a discarded step draws none.
    let mut v = MembraneVars {
        piston: 0.7,
        force_noise_sd: 1.0,
        seed: 5,
        ..Default::default()
    };
    let mut m = initialized(&mut v).unwrap();
    let x0 = v.free_deflection - 10e-3;
    v.compression = x0;
    m.do_step(0.0, 1.0, &mut v).unwrap();
    let sample = v.measured_force - v.force;
    assert!(sample != 0.0);
    for k in 0..5 {
        v.compression = x0 + 0.5e-3 * k as f64;
        m.update_outputs(&mut v).unwrap();
        assert_eq!(v.measured_force, v.force + sample);
    }
    // A discarded step (negative compression) changes nothing, the sample included.
    let before = postcard::to_allocvec(&m).unwrap();
    v.compression = -1e-3;
    assert!(matches!(
        m.do_step(1.0, 1.0, &mut v),
        Err(ModelError::Discard(_))
    ));
    assert_eq!(postcard::to_allocvec(&m).unwrap(), before);
    v.compression = x0;
    m.do_step(1.0, 1.0, &mut v).unwrap();
    assert_ne!(v.measured_force - v.force, sample);
}

#[test]
fn force_noise_is_deterministic_per_seed_and_zero_by_default() {
    let a = noise_samples(1.0, 3, 50);
    assert_eq!(a, noise_samples(1.0, 3, 50), "same seed, same noise");
    let b = noise_samples(1.0, 4, 50);
    assert!(
        a.iter().zip(&b).all(|(x, y)| x != y),
        "another seed, other noise"
    );
    // The default sd = 0: measured_force is force, exactly, for every model.
    for model in [0, 1, 2] {
        let mut v = MembraneVars {
            model,
            piston: 0.7,
            ..Default::default()
        };
        assert_eq!(v.force_noise_sd, 0.0);
        let mut m = initialized(&mut v).unwrap();
        v.compression = v.free_deflection - 10e-3;
        for k in 0..3 {
            m.do_step(k as f64, 1.0, &mut v).unwrap();
            assert_eq!(v.measured_force, v.force, "model {model}");
            assert!(v.force > 0.0);
        }
    }
    // A negative sd is refused by name.
    let mut v = MembraneVars {
        force_noise_sd: -1.0,
        ..Default::default()
    };
    match initialized(&mut v) {
        Err(ModelError::Error(msg)) => assert!(msg.contains("force_noise_sd"), "{msg}"),
        other => panic!("expected an error, got {:?}", other.map(|_| ())),
    }
}

#[test]
fn force_noise_continues_from_a_restored_state() {
    // The generator is part of the FMU state: an in-memory copy (fmi2GetFMUstate) and a
    // serialized one (fmi2SerializeFMUstate, into another instance) both continue the noise
    // sequence exactly where it was saved.
    let mut v = MembraneVars {
        piston: 0.7,
        force_noise_sd: 1.0,
        seed: 9,
        ..Default::default()
    };
    let mut m = initialized(&mut v).unwrap();
    v.compression = v.free_deflection - 10e-3;
    m.do_step(0.0, 1.0, &mut v).unwrap();
    let (copy, vcopy) = (m.clone(), v.clone());
    let bytes = serialized(&m, &v);
    let steps = |m: &mut MembraneFmu, v: &mut MembraneVars| -> Vec<f64> {
        (1..6)
            .map(|k| {
                m.do_step(k as f64, 1.0, v).unwrap();
                v.measured_force
            })
            .collect()
    };
    let expected = steps(&mut m, &mut v);
    let (mut m1, mut v1) = (copy, vcopy);
    assert_eq!(steps(&mut m1, &mut v1), expected);
    let instance = initialized(&mut MembraneVars::default()).unwrap();
    let (mut m2, mut v2): (MembraneFmu, MembraneVars) = postcard::from_bytes(&bytes).unwrap();
    m2.deserialized(&instance, Some(resources())).unwrap();
    assert_eq!(steps(&mut m2, &mut v2), expected);
}

#[test]
fn a_reset_instance_runs_as_a_fresh_one() {
    // fmi2Reset keeps the tables and the actuator of the last parameters (Model::reset).
    // Expected: after a reset, every variable after initialization and after three steps (with
    // a read in between) bit for bit as a fresh instance's, with the same parameters (kept,
    // the same Arc), the back set and the geometric model (rebuilt), and back.
    let run = |m: &mut MembraneFmu, start: &MembraneVars| {
        let mut v = start.clone();
        m.exit_initialization(&mut v).unwrap();
        let mut seen = vec![v.clone()];
        for (k, (u, x)) in POINTS.into_iter().enumerate() {
            v.piston = u;
            v.compression = x * 0.5;
            m.update_outputs(&mut v).unwrap();
            seen.push(v.clone());
            m.do_step(k as f64, 1.0, &mut v).unwrap();
            seen.push(v.clone());
        }
        seen
    };
    // No valve: the coarse test tables do not reach the back set's 5 mm (D/R 0.086), where
    // its opening pressure is chosen.
    let side = MembraneVars {
        force_noise_sd: 0.05,
        relief_valve: false,
        ..MembraneVars::default()
    };
    let back = MembraneVars {
        set: 2,
        ..side.clone()
    };
    let geometric = MembraneVars {
        model: 0,
        ..side.clone()
    };
    let starts = [side.clone(), side.clone(), back, geometric, side];
    let mut m = MembraneFmu::new(&starts[0], Some(resources())).unwrap();
    let mut kept = None;
    for (k, start) in starts.iter().enumerate() {
        if k > 0 {
            m.reset(&MembraneVars::default(), Some(resources()))
                .unwrap();
            assert!(m.core.is_none());
        }
        let mut fresh = MembraneFmu::new(start, Some(resources())).unwrap();
        assert_eq!(run(&mut m, start), run(&mut fresh, start), "start {k}");
        let now = m.built.get().cloned().unwrap();
        let reused = kept.as_ref().is_some_and(|p| Arc::ptr_eq(p, &now));
        assert_eq!(reused, k == 1, "start {k}");
        kept = Some(now);
    }
}

/// A resource folder with the packaged (default-grid) tables, written once per test binary.
fn full_resources() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        MembraneFmu::write_resources(d.path()).unwrap();
        d
    })
    .path()
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "generates the full default tables; run with --release"
)]
fn default_relief_valve_holds_the_far_end_force_and_keeps_f_max_below_the_working_range() {
    // Section 5-4-4: the valve is fitted by default, set for F_max = 40 N and the set's hold
    // force at 15 mm (side 25 N, back 40 N: DEFAULT_*_HOLD_FORCE). The side valve's opening
    // pressure is the pressure at which a tight (valve-less) closed system with the same
    // membrane presses with 1.05 times the hold force at the far end of the working range,
    // 15 mm (Boyle, Eq. 5-12, and the contact Newton solve: another path than the design's
    // contact-table solve at a given pressure); the back valve's is capped, at the pressure at
    // which that closed system presses with F_max at 5 mm, the near end (1.05 x 40 N at 15 mm
    // needs more). A membrane driven into contact presses with at most 40 N, the valve open, at
    // every gap from 3 mm (side) or 5 mm (back) to 15 mm.
    for (set, hold, from_mm) in [
        (1, DEFAULT_SIDE_HOLD_FORCE, 3),
        (2, DEFAULT_BACK_HOLD_FORCE, 5),
    ] {
        let mut v = MembraneVars {
            set,
            piston: 1.0,
            ..Default::default()
        };
        assert!(v.relief_valve && v.relief_force == 40.0);
        assert_eq!(
            (v.side_hold_force, v.back_hold_force),
            (DEFAULT_SIDE_HOLD_FORCE, DEFAULT_BACK_HOLD_FORCE)
        );
        let mut m = MembraneFmu::new(&v, Some(full_resources())).unwrap();
        m.exit_initialization(&mut v).unwrap();
        let prm = if set == 1 {
            ActuatorParams::side_optimal()
        } else {
            ActuatorParams::back_optimal()
        };
        let tables = table_file::load(&full_resources().join(NO_SLIP_TABLES)).unwrap();
        // A piston of twice the volume (the Table 5-7 piston reaches about the hold force at
        // 15 mm with u = 1): the contact state at a given force and gap is the membrane's.
        let long = ActuatorParams {
            piston_volume: 2.0 * prm.piston_volume,
            ..prm
        };
        let tight = Actuator::physical(long, Arc::new(tables)).unwrap();
        let (_, at_hold) = membrane::design::preload_state(&tight, 15e-3, 1.05 * hold).unwrap();
        let (_, at_cap) = membrane::design::preload_state(&tight, 5e-3, 40.0).unwrap();
        let expected = at_hold.pressure.min(at_cap.pressure);
        assert_eq!(
            expected == at_cap.pressure,
            set == 2,
            "the back valve is the capped one"
        );
        assert!(
            (v.relief_pressure / expected - 1.0).abs() < 1e-6,
            "set {set}: {} Pa against {} Pa",
            v.relief_pressure,
            expected
        );
        let (mut opened, mut evaluated) = (0, 0);
        for u in [0.6, 0.8, 1.0] {
            v.piston = u;
            v.compression = 0.0;
            m.update_outputs(&mut v).unwrap();
            for gap_mm in from_mm..=15 {
                v.compression = v.free_deflection - gap_mm as f64 * 1e-3;
                // Refused: the tight state (solved before the valve) beyond the tables.
                if m.update_outputs(&mut v).is_err() {
                    continue;
                }
                evaluated += 1;
                opened += usize::from(v.relief_valve_open);
                assert!(
                    v.force <= 40.0 * (1.0 + 1e-9),
                    "set {set} u {u} gap {gap_mm} mm: {} N",
                    v.force
                );
            }
        }
        assert!(
            evaluated > 20 && opened > 0,
            "set {set}: {evaluated} states, {opened} open"
        );
    }
}

#[test]
fn relief_valve_can_be_left_out() {
    // relief_valve = false is the thesis' simulated system: no opening pressure, and at full
    // input a membrane presses on a 5 mm surface with more than F_max (the tight closed system).
    let mut v = MembraneVars {
        relief_valve: false,
        piston: 0.8,
        ..Default::default()
    };
    let mut m = initialized(&mut v).unwrap();
    assert_eq!(v.relief_pressure, 0.0);
    v.compression = v.free_deflection - 5e-3;
    m.update_outputs(&mut v).unwrap();
    assert!(!v.relief_valve_open && v.force > 40.0, "{} N", v.force);
}

// ---------------------------------------------------- damaged FMU states (issue #17, item 11)

mod damaged_states {
    use super::resources;
    use crate::MembraneFmu;
    use fmu_runtime::fmi2::{fmi2Component, fmi2Status};
    use fmu_runtime::testing::{
        damaged_states_are_refused, forged_state_is_refused, fuzz_calls, fuzz_states, replace_last,
        Master, Run,
    };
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
        Run {
            ready: &ready,
            inputs: &inputs,
            h: 1.0,
            warmup: 3,
        }
    }

    #[test]
    fn a_forged_negative_air_charge_is_refused_and_the_instance_steps_on() {
        // The air charge after the warm-up, read as the output air_charge (= the core's
        // `gas`, serialized after the variables, so its last copy in the bytes).
        let m = Master::<MembraneFmu>::new();
        let a = ready(&m, "a");
        for k in 0..run().warmup {
            inputs(&m, a, k);
            assert_eq!(m.step(a, 1.0), fmi2Status::fmi2OK, "{:#?}", m.messages());
        }
        let (_, gas) = m.get(a, "air_charge");
        m.free(a);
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
        let n = damaged_states_are_refused(&run(), 400);
        // Every header bit (22 bytes), 400 payload bits, 6 truncations, 2 extensions and the
        // foreign GUID: > 500 (the exact count depends on the payload's length).
        assert!(n > 500, "{n}");
    }

    #[test]
    fn fuzzed_serialized_states_never_reach_a_panic() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x17_11_06);
        let r = fuzz_states(&run(), 3000, &mut || rng.next_u64());
        eprintln!("membrane: {r:?}");
        assert_eq!((r.fatal, r.panics), (0, 0), "{r:?}");
        assert_eq!(r.tried, r.refused + r.accepted);
        // Kinds 3-8 (2/3 of the mutations) are refused past the envelope often enough that
        // the FMU's checks are exercised (a count of this seed, with margin).
        assert!(r.refused_inside > 100, "{r:?}");
    }

    #[test]
    fn random_call_sequences_never_return_fatal() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x17_11_07);
        // Fewer than for the other FMUs: each fresh instance reads the tables (slow unoptimised).
        let r = fuzz_calls(&run(), 120, 50, &mut || rng.next_u64());
        eprintln!("membrane: {r:?}");
        assert_eq!((r.fatal, r.own_refused), (0, 0), "{r:?}");
        // The sequences reach the parts they are for (counts of this seed, with margin).
        assert!(r.steps > 500 && r.error > 1000 && r.mutated > 200, "{r:?}");
    }
}
