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

/// A resource folder holding coarse tables, written once per test binary.
fn resources() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        write_tables(d.path(), &TableSpec::coarse()).unwrap();
        d
    })
    .path()
}

fn initialized(vars: &mut MembraneVars) -> Result<MembraneFmu, ModelError> {
    fmu_runtime::testing::initialized(vars, Some(resources()))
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
    fmu_runtime::testing::round_trip_resumes(&mut m, &mut v, 1..6, |k, v| {
        v.piston = 0.7 + 0.01 * f64::from(k)
    });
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
    fmu_runtime::testing::bad_parameters_are_refused(
        MembraneVars::default,
        &[
            ("parameter thickness =", |v| v.thickness = 0.0),
            ("parameter side_radius =", |v| v.side_radius = -1e-3),
            ("parameter back_radius =", |v| {
                v.set = 2;
                v.back_radius = 0.0
            }),
            ("parameter side_piston_volume =", |v| {
                v.side_piston_volume = -1e-6
            }),
            ("parameter back_piston_volume =", |v| {
                v.set = 2;
                v.back_piston_volume = 0.0;
                v.tube_volume = 0.0
            }),
            ("parameter tube_volume =", |v| v.tube_volume = -1e-6),
            ("parameter youngs_modulus =", |v| v.youngs_modulus = 0.0),
            ("parameter input_offset =", |v| v.input_offset = 1.0),
            ("parameter relief_force =", |v| {
                v.relief_valve = true;
                v.relief_force = 0.0
            }),
            ("parameter set =", |v| v.set = 3),
            ("parameter model =", |v| v.model = 5),
            ("parameter leak_rate =", |v| v.leak_rate = f64::NAN),
        ],
        initialized,
    );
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

// ---------------------------------------------------- damaged FMU states

mod damaged_states;
mod physics;
mod relief;
mod states;
