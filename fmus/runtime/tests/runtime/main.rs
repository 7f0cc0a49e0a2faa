//! The runtime, driven through its generic C entry points (`fmu_runtime::ffi`) exactly as a
//! master drives an FMU, with a variadic C logger recording what the FMU says.
#[path = "../harness/mod.rs"]
mod harness;
#[path = "../model/mod.rs"]
mod model;

use fmu_runtime::ffi;
use fmu_runtime::fmi2::*;
use fmu_runtime::instance::State;
use harness::*;
use model::Lag;
use std::ffi::{c_int, CStr, CString};

// ---------------------------------------------------------------- state machine

#[test]
fn happy_path_moves_through_the_states() {
    let m = Master::new();
    let c = m.instantiate("a");
    assert_eq!(state(c), State::Instantiated);
    unsafe {
        assert_eq!(ffi::setup_experiment::<Lag>(c, 0, 0.0, 0.0, 1, 1.0), fmi2OK);
        assert_eq!(ffi::enter_initialization_mode::<Lag>(c), fmi2OK);
        assert_eq!(state(c), State::InitializationMode);
        assert_eq!(ffi::exit_initialization_mode::<Lag>(c), fmi2OK);
        assert_eq!(state(c), State::StepComplete);
        assert_eq!(step(c, 0.0, 0.5), fmi2OK);
        assert_eq!(ffi::terminate::<Lag>(c), fmi2OK);
        assert_eq!(state(c), State::Terminated);
        // Values can still be read after termination.
        assert_eq!(get_i(c, STEPS), (fmi2OK, 1));
    }
    free(c);
}

#[test]
fn do_step_before_initialization_is_refused_with_a_hint_and_moves_to_error() {
    let m = Master::new();
    let c = m.instantiate("a");
    assert_eq!(step(c, 0.0, 0.1), fmi2Error);
    let e = m.last();
    assert_eq!(e.category, "logStatusError");
    assert_eq!(e.status, fmi2Error as i32);
    assert_eq!(e.instance, "a");
    assert!(
        e.message.starts_with(
            "fmi2DoStep: not allowed in state Instantiated (call fmi2EnterInitializationMode"
        ),
        "{}",
        e.message
    );
    assert_eq!(state(c), State::Error);
    // From Error: reset brings the instance back.
    assert_eq!(unsafe { ffi::reset::<Lag>(c) }, fmi2OK);
    assert_eq!(state(c), State::Instantiated);
    free(c);
}

#[test]
fn calls_outside_their_states_are_refused() {
    let m = Master::new();
    // (call, state it is made in) pairs the FMI 2.0 CS state table forbids.
    type Call = unsafe fn(fmi2Component) -> fmi2Status;
    let cases: &[(&str, Call, &str)] = &[
        (
            "exit init in Instantiated",
            ffi::exit_initialization_mode::<Lag>,
            "Instantiated",
        ),
        (
            "terminate in Instantiated",
            ffi::terminate::<Lag>,
            "Instantiated",
        ),
        ("cancel step", ffi::cancel_step::<Lag>, "StepComplete"),
        (
            "enter init twice",
            ffi::enter_initialization_mode::<Lag>,
            "StepComplete",
        ),
    ];
    for (what, call, in_state) in cases {
        let c = if *in_state == "Instantiated" {
            m.instantiate(what)
        } else {
            m.ready(what)
        };
        m.clear();
        assert_eq!(unsafe { call(c) }, fmi2Error, "{what}");
        m.assert_logged(&["not allowed in state", in_state]);
        if *what == "cancel step" {
            m.assert_logged(&["no step to cancel"]);
        }
        if *what == "enter init twice" {
            m.assert_logged(&["already initialized; call fmi2Reset"]);
        }
        assert_eq!(state(c), State::Error, "{what}");
        free(c);
    }
    // Getting values is not allowed in Instantiated.
    let c = m.instantiate("get");
    assert_eq!(get_r(c, U).0, fmi2Error);
    m.assert_logged(&["fmi2GetReal: not allowed in state Instantiated"]);
    free(c);
    // Setup after initialization.
    let c = m.ready("setup");
    assert_eq!(
        unsafe { ffi::setup_experiment::<Lag>(c, 0, 0.0, 0.0, 0, 0.0) },
        fmi2Error
    );
    m.assert_logged(&["fmi2SetupExperiment: not allowed in state StepComplete"]);
    free(c);
    // Stepping after termination.
    let c = m.ready("term");
    assert_eq!(unsafe { ffi::terminate::<Lag>(c) }, fmi2OK);
    assert_eq!(step(c, 0.0, 0.1), fmi2Error);
    m.assert_logged(&["fmi2DoStep: not allowed in state Terminated", "fmi2Reset"]);
    free(c);
}

#[test]
fn null_component_is_an_error_everywhere() {
    let n = std::ptr::null_mut();
    let mut v = 0.0;
    let vr = 0u32;
    unsafe {
        assert_eq!(ffi::do_step::<Lag>(n, 0.0, 0.1, 0), fmi2Error);
        assert_eq!(ffi::get_real::<Lag>(n, &vr, 1, &mut v), fmi2Error);
        assert_eq!(ffi::set_real::<Lag>(n, &vr, 1, &v), fmi2Error);
        assert_eq!(ffi::enter_initialization_mode::<Lag>(n), fmi2Error);
        assert_eq!(ffi::reset::<Lag>(n), fmi2Error);
        assert_eq!(
            ffi::set_debug_logging::<Lag>(n, 1, 0, std::ptr::null()),
            fmi2Error
        );
        ffi::free_instance::<Lag>(n); // ignored, must not crash
    }
}

// ---------------------------------------------------------------- value checks

#[test]
fn null_arrays_with_nonzero_nvr_are_refused() {
    let m = Master::new();
    let c = m.ready("a");
    let vr = U;
    let mut v = 0.0;
    assert_eq!(
        unsafe { ffi::get_real::<Lag>(c, std::ptr::null(), 1, &mut v) },
        fmi2Error
    );
    m.assert_logged(&["fmi2GetReal: vr is NULL but nvr = 1"]);
    free(c);
    let c = m.ready("b");
    assert_eq!(
        unsafe { ffi::set_real::<Lag>(c, &vr, 1, std::ptr::null()) },
        fmi2Error
    );
    m.assert_logged(&["fmi2SetReal: value is NULL but nvr = 1"]);
    free(c);
    // nvr = 0 with NULL arrays is a valid empty call.
    let c = m.ready("c");
    assert_eq!(
        unsafe { ffi::get_real::<Lag>(c, std::ptr::null(), 0, std::ptr::null_mut()) },
        fmi2OK
    );
    free(c);
}

#[test]
fn unknown_value_reference_and_wrong_type_name_the_variable() {
    let m = Master::new();
    let c = m.ready("a");
    assert_eq!(get_r(c, 99).0, fmi2Error);
    m.assert_logged(&["fmi2GetReal: unknown value reference 99", "13 variables"]);
    free(c);
    let c = m.ready("b");
    assert_eq!(get_r(c, STEPS).0, fmi2Error);
    m.assert_logged(&["fmi2GetReal: variable `steps` (vr 6) is an Integer, not a Real"]);
    free(c);
    let c = m.ready("c");
    assert_eq!(set_i(c, U, 1), fmi2Error);
    m.assert_logged(&["fmi2SetInteger: variable `u` (vr 0) is a Real, not an Integer"]);
    free(c);
}

#[test]
fn non_finite_reals_are_refused() {
    let m = Master::new();
    for (v, shown) in [
        (f64::NAN, "NaN"),
        (f64::INFINITY, "inf"),
        (f64::NEG_INFINITY, "-inf"),
    ] {
        let c = m.ready("a");
        assert_eq!(set_r(c, U, v), fmi2Error);
        m.assert_logged(&["fmi2SetReal: `u` (vr 0) =", shown, "not a finite number"]);
        free(c);
    }
}

#[test]
fn values_outside_min_max_are_refused_and_change_nothing() {
    let m = Master::new();
    let c = m.instantiate("a");
    assert_eq!(set_r(c, TAU, 0.0), fmi2Error);
    m.assert_logged(&["`tau` (vr 1) = 0 is below its min 0.001"]);
    free(c);
    let c = m.ready("b");
    assert_eq!(set_r(c, U, 10.5), fmi2Error);
    m.assert_logged(&["`u` (vr 0) = 10.5 is above its max 10"]);
    free(c);
    let c = m.ready("c");
    assert_eq!(set_i(c, MODE, 4), fmi2Error);
    m.assert_logged(&["`mode` (vr 7) = 4 is above its max 3"]);
    free(c);
    // The bounds themselves are allowed.
    let c = m.ready("d");
    assert_eq!(set_r(c, U, 10.0), fmi2OK);
    assert_eq!(set_i(c, MODE, 0), fmi2OK);
    // A call with one bad value sets none of its values.
    let vrs = [U, OFFSET];
    let vals = [3.0, f64::NAN];
    assert_eq!(
        unsafe { ffi::set_real::<Lag>(c, vrs.as_ptr(), 2, vals.as_ptr()) },
        fmi2Error
    );
    assert_eq!(inst(c).vars().u, 10.0);
    free(c);
}

#[test]
fn setting_rules_follow_causality_variability_and_state() {
    let m = Master::new();
    // Before initialization: inputs, parameters (fixed and tunable) can be set.
    let c = m.instantiate("a");
    assert_eq!(set_r(c, U, 1.0), fmi2OK);
    assert_eq!(set_r(c, TAU, 2.0), fmi2OK);
    assert_eq!(set_r(c, OFFSET, 1.0), fmi2OK);
    // Outputs, calculated parameters and calculated locals never.
    for (vr, name, why) in [
        (Y, "y", "output"),
        (RATE, "rate", "calculated parameter"),
        (CALLS, "calls", "initial calculated"),
    ] {
        m.clear();
        let s = if vr == CALLS {
            set_i(c, vr, 1)
        } else {
            set_r(c, vr, 1.0)
        };
        assert_eq!(s, fmi2Error, "{name}");
        m.assert_logged(&[&format!("cannot set `{name}`"), why]);
        unsafe { ffi::reset::<Lag>(c) };
    }
    free(c);
    // After initialization: inputs and tunable parameters only.
    let c = m.ready("b");
    assert_eq!(set_r(c, U, 1.0), fmi2OK);
    assert_eq!(set_r(c, OFFSET, 2.0), fmi2OK);
    assert_eq!(set_r(c, TAU, 2.0), fmi2Error);
    m.assert_logged(&["cannot set `tau`", "fixed parameter"]);
    free(c);
    let c = m.ready("c");
    let s = CString::new("x").unwrap();
    let p = s.as_ptr();
    assert_eq!(
        unsafe { ffi::set_string::<Lag>(c, &LABEL, 1, &p) },
        fmi2Error
    );
    m.assert_logged(&["cannot set `label`"]);
    free(c);
}

#[test]
fn do_step_checks_step_size_and_communication_point() {
    let m = Master::new();
    for (t, h, parts) in [
        (0.0, 0.0, vec!["communicationStepSize = 0 must be positive"]),
        (
            0.0,
            -0.1,
            vec!["communicationStepSize = -0.1 must be positive"],
        ),
        (0.0, f64::NAN, vec!["communicationStepSize = NaN"]),
        (0.0, f64::INFINITY, vec!["communicationStepSize = inf"]),
        (
            0.2,
            0.1,
            vec!["currentCommunicationPoint = 0.2 does not match the instance's time 0"],
        ),
    ] {
        let c = m.ready("a");
        assert_eq!(step(c, t, h), fmi2Error, "t={t} h={h}");
        m.assert_logged(&parts);
        free(c);
    }
    // Within the tolerance 1e-9 * max(1, |t|) the master's time is accepted.
    let c = m.ready("b");
    let mut t = 0.0;
    for _ in 0..10 {
        assert_eq!(step(c, t, 0.1), fmi2OK);
        t += 0.1;
    }
    // 10 additions of 0.1 in f64 are 0.9999999999999999, not 1.0: inside the tolerance.
    assert_eq!(step(c, 1.0, 0.1), fmi2OK);
    assert_eq!(step(c, 1.1 + 2e-9, 0.1), fmi2Error);
    free(c);
}

#[test]
fn stepping_past_stop_time_is_refused() {
    let m = Master::new();
    let c = m.instantiate("a");
    unsafe {
        assert_eq!(
            ffi::setup_experiment::<Lag>(c, 0, 0.0, 0.0, 1, 0.25),
            fmi2OK
        );
        ffi::enter_initialization_mode::<Lag>(c);
        ffi::exit_initialization_mode::<Lag>(c);
    }
    assert_eq!(step(c, 0.0, 0.25), fmi2OK);
    assert_eq!(step(c, 0.25, 0.1), fmi2Error);
    m.assert_logged(&["stopTime = 0.25"]);
    free(c);
}

#[test]
fn a_panic_in_the_model_is_fatal_not_an_abort() {
    let m = Master::new();
    let c = m.ready("a");
    assert_eq!(set_b(c, PANIC_NEXT, true), fmi2OK);
    assert_eq!(step(c, 0.0, 0.1), fmi2Fatal);
    let e = m.last();
    assert_eq!(e.category, "logStatusFatal");
    assert!(
        e.message
            .contains("fmi2DoStep: panic inside the FMU: model asked to panic"),
        "{}",
        e.message
    );
    assert_eq!(state(c), State::Fatal);
    // Only freeing is possible now.
    assert_eq!(unsafe { ffi::reset::<Lag>(c) }, fmi2Error);
    assert_eq!(get_r(c, Y).0, fmi2Error);
    assert_eq!(state(c), State::Fatal);
    free(c);
}

#[test]
fn a_discarded_step_leaves_time_and_allows_restore() {
    let m = Master::new();
    let c = m.ready("a");
    assert_eq!(step(c, 0.0, 0.1), fmi2OK);
    let mut s: fmi2FMUstate = std::ptr::null_mut();
    assert_eq!(unsafe { ffi::get_fmu_state::<Lag>(c, &mut s) }, fmi2OK);
    assert_eq!(set_b(c, DISCARD_NEXT, true), fmi2OK);
    assert_eq!(step(c, 0.1, 0.1), fmi2Discard);
    assert_eq!(state(c), State::StepFailed);
    assert_eq!(m.last().category, "logStatusDiscard");
    let mut st: c_int = -1;
    assert_eq!(unsafe { ffi::get_status::<Lag>(c, 0, &mut st) }, fmi2OK);
    assert_eq!(st, fmi2Discard as c_int);
    let mut last = f64::NAN;
    assert_eq!(
        unsafe { ffi::get_real_status::<Lag>(c, 2, &mut last) },
        fmi2OK
    );
    assert_eq!(last, 0.1);
    // Restoring the saved state continues from t = 0.1.
    assert_eq!(unsafe { ffi::set_fmu_state::<Lag>(c, s) }, fmi2OK);
    assert_eq!(state(c), State::StepComplete);
    assert_eq!(step(c, 0.1, 0.1), fmi2OK);
    assert_eq!(unsafe { ffi::free_fmu_state::<Lag>(c, &mut s) }, fmi2OK);
    assert!(s.is_null());
    free(c);
}

#[test]
fn status_queries() {
    let m = Master::new();
    let c = m.ready("a");
    let mut b: c_int = 7;
    assert_eq!(
        unsafe { ffi::get_boolean_status::<Lag>(c, 3, &mut b) },
        fmi2OK
    );
    assert_eq!(b, fmi2False);
    let mut i: c_int = 0;
    assert_eq!(
        unsafe { ffi::get_integer_status::<Lag>(c, 0, &mut i) },
        fmi2Discard
    );
    let mut p: fmi2String = std::ptr::null();
    assert_eq!(
        unsafe { ffi::get_string_status::<Lag>(c, 1, &mut p) },
        fmi2Discard
    );
    // A discard does not put the instance into Error.
    assert_eq!(state(c), State::StepComplete);
    free(c);
}

#[test]
fn unsupported_derivative_functions_say_so() {
    let m = Master::new();
    let c = m.ready("a");
    let vr = [Y];
    let known = [U];
    let dv = [1.0];
    let mut out = [0.0];
    let s = unsafe {
        ffi::get_directional_derivative::<Lag>(
            c,
            vr.as_ptr(),
            1,
            known.as_ptr(),
            1,
            dv.as_ptr(),
            out.as_mut_ptr(),
        )
    };
    assert_eq!(s, fmi2Error);
    m.assert_logged(&["fmi2GetDirectionalDerivative: not provided"]);
    free(c);
    let c = m.ready("b");
    let order = [1];
    assert_eq!(
        unsafe {
            ffi::set_real_input_derivatives::<Lag>(
                c,
                known.as_ptr(),
                1,
                order.as_ptr(),
                dv.as_ptr(),
            )
        },
        fmi2Error
    );
    m.assert_logged(&["canInterpolateInputs"]);
    free(c);
}

// ---------------------------------------------------------------- behaviour

/// y(t) of the lag with y(0) = 0 and constant u: u (1 - exp(-t/tau)) (analytic solution).
fn lag(u: f64, tau: f64, t: f64) -> f64 {
    u * (1.0 - (-t / tau).exp())
}

mod behaviour;
mod fmu_state;
mod instantiate;
mod models;
