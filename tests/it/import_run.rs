//! Running instances of the C test FMU through the importer's API: typed and raw access,
//! the life cycle, log routing, FMU state, thread hand-off. Expected values come from the
//! explicit-Euler recursion of the lag, x_{n+1} = x_n + h (gain k u - x_n) / tau
//! (tests/cfmu/lag.c), evaluated here independently.

#[path = "import_support.rs"]
mod support;

use std::sync::{Arc, Mutex};

use fmi_import::{FmiError, Fmu, InstanceOptions, LogRecord, Mode, Status};
use support::*;

fn initialized(fmu: &Fmu, tau: f64, x0: f64) -> fmi_import::Instance {
    let mut inst = fmu.instantiate("lag", InstanceOptions::default()).unwrap();
    inst.setup_experiment(None, 0.0, Some(1.0)).unwrap();
    inst.set_real("tau", tau).unwrap();
    inst.set_real("x0", x0).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    inst
}

#[test]
fn stepping_follows_the_explicit_euler_recursion() {
    let lag = lag_fmu();
    let fmu = Fmu::load(&lag.fmu).unwrap();
    let (tau, x0, h, u) = (0.25, 0.1, 0.05, 2.0);
    let mut inst = initialized(&fmu, tau, x0);
    assert_eq!(inst.get_real("x").unwrap(), x0);
    inst.set_real("u", u).unwrap();
    let mut x = x0;
    for n in 0..20 {
        inst.do_step(n as f64 * h, h).unwrap();
        x += h * (u - x) / tau; // gain = 1, k = 1 (start values)
        assert_eq!(inst.get_real("x").unwrap(), x, "step {n}");
    }
    assert_eq!(inst.get_integer("steps").unwrap(), 20);
    assert!(inst.get_boolean("positive").unwrap());
    // The raw fast path reads the same value as the typed one.
    let vr = fmu.real_vr("x", Some("m")).unwrap();
    let mut out = [0.0];
    inst.get_real_vr(&[vr], &mut out).unwrap();
    assert_eq!(out[0], x);
    inst.terminate().unwrap();
    assert_eq!(inst.mode(), Mode::Terminated);
}

#[test]
fn typed_access_refuses_outputs_wrong_types_units_and_unknown_names() {
    let lag = lag_fmu();
    let fmu = Fmu::load(&lag.fmu).unwrap();
    let mut inst = initialized(&fmu, 0.5, 0.0);
    let e = inst.set_real("x", 1.0).unwrap_err();
    assert!(matches!(e, FmiError::NotSettable { .. }), "{e}");
    assert!(
        e.to_string().contains("'x'") && e.to_string().contains("output"),
        "{e}"
    );
    // A fixed parameter cannot change once stepping.
    let e = inst.set_real("tau", 1.0).unwrap_err().to_string();
    assert!(e.contains("'tau'") && e.contains("during stepping"), "{e}");
    // A tunable parameter can.
    inst.set_real("gain", 2.0).unwrap();
    let e = inst.set_integer("u", 1).unwrap_err().to_string();
    assert!(
        e.contains("'u'") && e.contains("Real") && e.contains("Integer"),
        "{e}"
    );
    let e = inst.get_real_in("x", "mm").unwrap_err().to_string();
    assert!(e.contains("unit 'm'") && e.contains("'mm'"), "{e}");
    assert_eq!(inst.get_real_in("x", "m").unwrap(), 0.0);
    let e = inst.get_real("no_such").unwrap_err().to_string();
    assert!(e.contains("'no_such'"), "{e}");
    inst.set_integer("k", 3).unwrap();
    inst.set_boolean("enable", false).unwrap();
    assert_eq!(inst.get_integer("k").unwrap(), 3);
    assert!(!inst.get_boolean("enable").unwrap());
}

#[test]
fn the_resource_uri_reaches_the_fmu() {
    // lag.c reads <resources>/label.txt into `label`; the zip carries "from-resources".
    let lag = lag_fmu();
    let fmu = Fmu::load(&lag.fmu).unwrap();
    let mut inst = fmu.instantiate("lag", InstanceOptions::default()).unwrap();
    assert_eq!(inst.get_string("label").unwrap(), "from-resources");
    inst.set_string("label", "renamed").unwrap();
    assert_eq!(inst.get_string("label").unwrap(), "renamed");
}

#[test]
fn log_messages_are_routed_with_the_instance_name_and_never_used_as_formats() {
    let lag = lag_fmu();
    let fmu = Fmu::load(&lag.fmu).unwrap();
    let seen: Arc<Mutex<Vec<LogRecord>>> = Arc::default();
    let sink_seen = seen.clone();
    let options = InstanceOptions {
        logging_on: true,
        verbose: false,
        sink: Some(Arc::new(move |r: &LogRecord| {
            sink_seen.lock().unwrap().push(r.clone())
        })),
        breadcrumb: None,
    };
    let mut inst = fmu.instantiate("patient-7", options).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    inst.do_step(0.0, 0.125).unwrap();
    let records = inst.log_records();
    assert_eq!(records, *seen.lock().unwrap());
    // lag.c logs "instantiated with resources at %s (100%% ready)" at instantiation.
    let first = &records[0];
    assert_eq!(first.instance_name, "patient-7");
    assert_eq!(first.status, Status::Ok);
    assert_eq!(first.category, "logAll");
    assert!(
        first
            .message
            .starts_with("instantiated with resources at file:///"),
        "{first:?}"
    );
    assert!(first.message.ends_with("(100% ready)"), "{first:?}");
    // "doStep t=%g h=%g x=%g" with t = 0, h = 0.125, x = 0 (u = 0).
    assert_eq!(inst.last_log_message().unwrap(), "doStep t=0 h=0.125 x=0");
}

#[test]
fn long_log_messages_arrive_whole() {
    // lag.c's fmi2SetString logs "label set to '%s' (%zu chars)" with the value as an
    // argument; 3000 characters is beyond the shim's 1024-byte stack buffer (logger.c).
    let lag = lag_fmu();
    let fmu = Fmu::load(&lag.fmu).unwrap();
    let options = InstanceOptions {
        logging_on: true,
        ..Default::default()
    };
    let mut inst = fmu.instantiate("lag", options).unwrap();
    let long: String = "ab%d".repeat(750);
    inst.set_string("label", &long).unwrap();
    assert_eq!(
        inst.last_log_message().unwrap(),
        format!("label set to '{long}' (3000 chars)")
    );
}

#[test]
fn a_failing_call_names_the_function_status_and_last_message() {
    let lag = lag_fmu();
    let fmu = Fmu::load(&lag.fmu).unwrap();
    let mut inst = fmu.instantiate("lag", InstanceOptions::default()).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.set_real("tau", 0.0).unwrap();
    inst.enter_initialization_mode().unwrap();
    let e = inst.exit_initialization_mode().unwrap_err();
    assert_eq!(e.status(), Some(Status::Error));
    let m = e.to_string();
    assert!(
        m.contains("fmi2ExitInitializationMode returned fmi2Error"),
        "{m}"
    );
    assert!(m.contains("tau must be > 0, got 0"), "{m}");
    assert_eq!(inst.mode(), Mode::Failed);
}

#[test]
fn fmu_state_get_set_and_serialize_round_trip() {
    let lag = lag_fmu();
    let fmu = Fmu::load(&lag.fmu).unwrap();
    let mut inst = initialized(&fmu, 0.5, 0.0);
    inst.set_real("u", 1.0).unwrap();
    inst.do_step(0.0, 0.1).unwrap();
    let x1 = inst.get_real("x").unwrap();
    let state = inst.get_fmu_state().unwrap();
    let bytes = inst.serialize_fmu_state(&state).unwrap();
    inst.do_step(0.1, 0.1).unwrap();
    let x2 = inst.get_real("x").unwrap();
    assert_ne!(x1, x2);
    inst.set_fmu_state(&state).unwrap();
    assert_eq!(inst.get_real("x").unwrap(), x1);
    inst.do_step(0.1, 0.1).unwrap();
    assert_eq!(
        inst.get_real("x").unwrap(),
        x2,
        "replaying the step from the saved state"
    );
    let restored = inst.deserialize_fmu_state(&bytes).unwrap();
    inst.set_fmu_state(&restored).unwrap();
    assert_eq!(inst.get_real("x").unwrap(), x1);
    assert_eq!(inst.get_integer("steps").unwrap(), 1);
    inst.free_fmu_state(state).unwrap();
    inst.free_fmu_state(restored).unwrap();
}

#[test]
fn state_functions_are_refused_when_the_fmu_says_it_cannot() {
    let lag = lag_fmu();
    let xml = lag_xml().replacen(
        "canGetAndSetFMUstate=\"true\"",
        "canGetAndSetFMUstate=\"false\"",
        1,
    );
    let p = fmu_from(
        lag.dir.path(),
        "nostate.fmu",
        &lag_entries(&xml, Some(&lag.so), vec![]),
    );
    let fmu = Fmu::load(&p).unwrap();
    let mut inst = fmu.instantiate("lag", InstanceOptions::default()).unwrap();
    let e = inst.get_fmu_state().unwrap_err().to_string();
    assert!(e.contains("canGetAndSetFMUstate"), "{e}");
}

#[test]
fn reset_returns_to_start_values() {
    let lag = lag_fmu();
    let fmu = Fmu::load(&lag.fmu).unwrap();
    let mut inst = initialized(&fmu, 0.5, 0.3);
    inst.do_step(0.0, 0.1).unwrap();
    inst.reset().unwrap();
    assert_eq!(inst.mode(), Mode::Instantiated);
    // tau's start value is 0.5, x0's is 0 (cfmu/modelDescription.xml).
    assert_eq!(inst.get_real("tau").unwrap(), 0.5);
    assert_eq!(inst.get_real("x0").unwrap(), 0.0);
    assert_eq!(inst.get_integer("steps").unwrap(), 0);
}

#[test]
fn an_instance_runs_on_a_worker_thread_and_outlives_its_fmu_handle() {
    let lag = lag_fmu();
    let fmu = Fmu::load(&lag.fmu).unwrap();
    let mut inst = initialized(&fmu, 0.5, 0.0);
    drop(fmu); // the instance keeps the library (and the extracted files) alive
    let handle = std::thread::spawn(move || {
        inst.set_real("u", 1.0).unwrap();
        inst.do_step(0.0, 0.1).unwrap();
        inst.get_real("x").unwrap()
    });
    // x1 = 0 + 0.1 * (1 - 0) / 0.5 = 0.2
    assert_eq!(handle.join().unwrap(), 0.1 * (1.0 - 0.0) / 0.5);
}

#[test]
fn two_instances_of_one_fmu_are_independent() {
    let lag = lag_fmu();
    let fmu = Fmu::load(&lag.fmu).unwrap();
    let mut a = initialized(&fmu, 0.5, 0.0);
    let mut b = initialized(&fmu, 0.5, 1.0);
    a.set_real("u", 1.0).unwrap();
    a.do_step(0.0, 0.1).unwrap();
    assert_eq!(a.get_real("x").unwrap(), 0.2);
    assert_eq!(b.get_real("x").unwrap(), 1.0);
    b.do_step(0.0, 0.1).unwrap();
    // x1 = 1 + 0.1 * (0 - 1) / 0.5 = 0.8
    assert_eq!(b.get_real("x").unwrap(), 1.0 + 0.1 * (0.0 - 1.0) / 0.5);
}
