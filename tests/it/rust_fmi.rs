//! Our FMUs through an importer this project did not write: the `fmi` crate (rust-fmi).
//!
//! rust-fmi parses modelDescription.xml strictly (unknown attributes/elements are errors), loads
//! the binary, instantiates with its own callbacks and steps the FMU. The expected values come
//! from the `couch` physics crate called directly with the same seed and settings, an
//! independent path to the same numbers: FMU glue, importer and packaging must add nothing.

#[path = "import_support.rs"]
mod support;

use couch::{Couch, CouchSettings, Pose};
use fmi::fmi2::import::Fmi2Import;
use fmi::fmi2::instance::{CoSimulation, Common};
use fmi::traits::FmiImport;

fn vr(import: &Fmi2Import, name: &str) -> u32 {
    import
        .model_description()
        .model_variable_by_name(name)
        .unwrap_or_else(|_| panic!("variable {name} not in the description rust-fmi read"))
        .value_reference
}

const AXES: [&str; 6] = ["rx", "ry", "rz", "tx", "ty", "tz"];

#[test]
fn couch_fmu_steps_through_rust_fmi_like_the_library() {
    let import: Fmi2Import =
        fmi::import::from_path(support::built_fmu("Couch")).expect("rust-fmi imports Couch.fmu");
    assert_eq!(import.model_description().fmi_version, "2.0");
    let mut inst = import
        .instantiate_cs("couch", false, true)
        .expect("instantiate");
    assert_eq!(inst.get_version(), "2.0");

    let cmd_vr: Vec<u32> = AXES
        .iter()
        .map(|a| vr(&import, &format!("command_{a}")))
        .collect();
    let out_vr: Vec<u32> = AXES
        .iter()
        .map(|a| vr(&import, &format!("achieved_{a}")))
        .collect();
    let seed_vr = vr(&import, "seed");

    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.set_integer(&[seed_vr], &[42]).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();

    // The same couch, linked directly (default settings are the FMU's parameter defaults).
    let mut direct = Couch::new(CouchSettings::default(), 42).unwrap();

    // Three correction iterations; the second command exceeds the +-3 deg / +-50 mm travel.
    let commands = [
        [0.01, -0.005, 0.02, 0.002, -0.004, 0.001],
        [0.08, 0.0, -0.03, 0.07, 0.0, -0.02],
        [0.0, 0.01, 0.0, -0.01, 0.03, 0.0],
    ];
    let mut t = 0.0;
    for c in commands {
        inst.set_real(&cmd_vr, &c).unwrap();
        inst.do_step(t, 1.0, true).unwrap();
        t += 1.0;
        let mut got = [0.0; 6];
        inst.get_real(&out_vr, &mut got).unwrap();
        let want = direct.execute(&Pose::from_row_slice(&c)).unwrap().achieved;
        for i in 0..6 {
            // Bit-identical: same binary arithmetic, same ChaCha8 stream.
            assert_eq!(
                got[i].to_bits(),
                want[i].to_bits(),
                "achieved_{} at t={t}",
                AXES[i]
            );
        }
    }
}

#[test]
fn couch_fmu_without_noise_returns_the_limited_command() {
    // With both sigmas 0 the achieved pose is the command clamped to the travel range (Sec. 7-2):
    // expected values computed here by hand from the default limits 3 deg and 50 mm.
    let import: Fmi2Import = fmi::import::from_path(support::built_fmu("Couch")).unwrap();
    let mut inst = import.instantiate_cs("couch0", false, true).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    let sig = [
        vr(&import, "sigma_rotation"),
        vr(&import, "sigma_translation"),
    ];
    inst.set_real(&sig, &[0.0, 0.0]).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    let cmd_vr: Vec<u32> = AXES
        .iter()
        .map(|a| vr(&import, &format!("command_{a}")))
        .collect();
    let out_vr: Vec<u32> = AXES
        .iter()
        .map(|a| vr(&import, &format!("achieved_{a}")))
        .collect();
    let c = [0.08, -0.01, 0.0, 0.07, -0.2, 0.01];
    inst.set_real(&cmd_vr, &c).unwrap();
    inst.do_step(0.0, 1.0, true).unwrap();
    let mut got = [0.0; 6];
    inst.get_real(&out_vr, &mut got).unwrap();
    let lim_r = 3.0_f64.to_radians();
    let want = [lim_r, -0.01, 0.0, 0.05, -0.05, 0.01];
    for i in 0..6 {
        assert!(
            (got[i] - want[i]).abs() <= 1e-15,
            "achieved_{}: {} vs {}",
            AXES[i],
            got[i],
            want[i]
        );
    }
    let mut sat = [0];
    inst.get_boolean(&[vr(&import, "saturated")], &mut sat)
        .unwrap();
    assert_eq!(sat[0], 1, "saturated flag");
}

#[test]
fn xray_fmu_loads_and_steps_through_rust_fmi() {
    let import: Fmi2Import =
        fmi::import::from_path(support::built_fmu("XRay")).expect("rust-fmi imports XRay.fmu");
    let mut inst = import.instantiate_cs("xray", false, true).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    let truth: Vec<u32> = AXES
        .iter()
        .map(|a| vr(&import, &format!("true_skull_{a}")))
        .collect();
    inst.set_real(&truth, &[0.0, 0.0, 0.0, 0.002, 0.0, 0.0])
        .unwrap();
    inst.do_step(0.0, 1.0, true).unwrap();
    inst.do_step(1.0, 1.0, true).unwrap();
    let mut valid = [0];
    inst.get_boolean(&[vr(&import, "valid_skull")], &mut valid)
        .unwrap();
    assert_eq!(valid[0], 1, "2 mm is inside the 15 mm capture range");
    let mut dose = [0.0];
    inst.get_real(&[vr(&import, "dose")], &mut dose).unwrap();
    // Two measurements x two images x 0.3 mGy (Table 3-1 defaults of the FMU), in Gy.
    assert!(
        (dose[0] - 2.0 * 2.0 * 0.3e-3).abs() < 1e-15,
        "dose {}",
        dose[0]
    );
}
