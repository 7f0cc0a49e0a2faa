//! The behaviour of the test model: independent instances against the analytic solution,
//! lazy direct feedthrough, reset, derived data kept for the same parameters, calculated
//! parameters and a refused initialization.

use super::*;

#[test]
fn two_instances_are_independent_and_match_the_analytic_solution() {
    let m = Master::new();
    let a = m.ready("a");
    let b = m.ready("b");
    assert_eq!(set_r(a, U, 1.0), fmi2OK);
    assert_eq!(set_r(b, U, -2.0), fmi2OK);
    let h = 0.1;
    for k in 0..20 {
        assert_eq!(step(a, k as f64 * h, h), fmi2OK);
        assert_eq!(step(b, k as f64 * h, h), fmi2OK);
    }
    let t = inst(a).time();
    assert!((t - 2.0).abs() < 1e-12, "t = {t}");
    // The exact-discretization step reproduces the analytic solution to rounding.
    assert!(
        (real(a, Y) - lag(1.0, 1.0, t)).abs() < 1e-12,
        "{}",
        real(a, Y)
    );
    assert!(
        (real(b, Y) - lag(-2.0, 1.0, t)).abs() < 1e-12,
        "{}",
        real(b, Y)
    );
    free(a);
    free(b);
}

#[test]
fn direct_feedthrough_is_computed_lazily_once() {
    let m = Master::new();
    let c = m.ready("a");
    let calls0 = inst(c).model().feedthrough_calls; // one call from exit_initialization
    assert_eq!(set_r(c, U, 2.0), fmi2OK);
    assert_eq!(set_r(c, U, 3.0), fmi2OK);
    assert_eq!(
        inst(c).model().feedthrough_calls,
        calls0,
        "no computation on set"
    );
    // sum = u + offset with the default offset 0.5.
    assert_eq!(real(c, SUM), 3.5);
    assert_eq!(real(c, SUM), 3.5);
    assert_eq!(real(c, Y), 0.0);
    assert_eq!(
        inst(c).model().feedthrough_calls,
        calls0 + 1,
        "exactly one computation"
    );
    // Reading a non-output (the input itself) does not trigger it.
    assert_eq!(set_r(c, U, 4.0), fmi2OK);
    assert_eq!(real(c, U), 4.0);
    assert_eq!(inst(c).model().feedthrough_calls, calls0 + 1);
    assert_eq!(real(c, SUM), 4.5);
    free(c);
}

#[test]
fn reset_returns_to_start_values() {
    let m = Master::new();
    let c = m.ready("a");
    set_r(c, U, 5.0);
    for k in 0..3 {
        step(c, k as f64 * 0.1, 0.1);
    }
    assert_eq!(get_i(c, STEPS), (fmi2OK, 3));
    assert_eq!(unsafe { ffi::reset::<Lag>(c) }, fmi2OK);
    assert_eq!(state(c), State::Instantiated);
    assert_eq!(inst(c).time(), 0.0);
    assert_eq!(inst(c).vars(), &model::LagVars::default());
    unsafe {
        ffi::setup_experiment::<Lag>(c, 0, 0.0, 0.0, 0, 0.0);
        ffi::enter_initialization_mode::<Lag>(c);
        assert_eq!(ffi::exit_initialization_mode::<Lag>(c), fmi2OK);
    }
    assert_eq!(step(c, 0.0, 0.1), fmi2OK);
    assert_eq!(get_i(c, STEPS), (fmi2OK, 1));
    free(c);
}

#[test]
fn reset_keeps_derived_data_for_the_same_parameters_only() {
    // Lag keeps `upper` (label in upper case) across fmi2Reset (Model::reset): a reset
    // instance has the start values and is initialized again with the same result, building
    // the derived data again only when the parameter it depends on changes; FMU states share
    // it, and a state restored after a reset continues as it would have.
    let m = Master::new();
    let label = |c: fmi2Component, text: &str| {
        let s = CString::new(text).unwrap();
        let p = s.as_ptr();
        assert_eq!(unsafe { ffi::set_string::<Lag>(c, &LABEL, 1, &p) }, fmi2OK);
    };
    let echo = |c: fmi2Component| {
        let mut p: [fmi2String; 1] = [std::ptr::null()];
        assert_eq!(
            unsafe { ffi::get_string::<Lag>(c, &ECHO, 1, p.as_mut_ptr()) },
            fmi2OK
        );
        unsafe { CStr::from_ptr(p[0]) }
            .to_str()
            .unwrap()
            .to_string()
    };
    let init = |c: fmi2Component| unsafe {
        ffi::enter_initialization_mode::<Lag>(c);
        assert_eq!(ffi::exit_initialization_mode::<Lag>(c), fmi2OK);
    };
    let c = m.instantiate("a");
    label(c, "abc");
    init(c);
    assert_eq!((echo(c), inst(c).model().upper_builds), ("ABC".into(), 1));
    set_r(c, U, 2.0);
    step(c, 0.0, 0.1);
    let mut s: fmi2FMUstate = std::ptr::null_mut();
    assert_eq!(unsafe { ffi::get_fmu_state::<Lag>(c, &mut s) }, fmi2OK);
    let y1 = real(c, Y);
    assert_eq!(unsafe { ffi::reset::<Lag>(c) }, fmi2OK);
    assert_eq!(state(c), State::Instantiated);
    assert_eq!(inst(c).vars(), &model::LagVars::default());
    assert_eq!(inst(c).model().feedthrough_calls, 0);
    label(c, "abc");
    init(c);
    assert_eq!((echo(c), inst(c).model().upper_builds), ("ABC".into(), 1));
    assert_eq!(unsafe { ffi::reset::<Lag>(c) }, fmi2OK);
    label(c, "xyz");
    init(c);
    assert_eq!((echo(c), inst(c).model().upper_builds), ("XYZ".into(), 2));
    // The state taken before the resets: same time, same output, same next step.
    assert_eq!(unsafe { ffi::set_fmu_state::<Lag>(c, s) }, fmi2OK);
    assert_eq!(
        (inst(c).time(), real(c, Y), echo(c)),
        (0.1, y1, "ABC".into())
    );
    assert_eq!(step(c, 0.1, 0.1), fmi2OK);
    unsafe { ffi::free_fmu_state::<Lag>(c, &mut s) };
    free(c);
}

#[test]
fn calculated_parameter_is_computed_at_initialization() {
    let m = Master::new();
    let c = m.instantiate("a");
    assert_eq!(set_r(c, TAU, 4.0), fmi2OK);
    unsafe {
        ffi::enter_initialization_mode::<Lag>(c);
        assert_eq!(ffi::exit_initialization_mode::<Lag>(c), fmi2OK);
    }
    assert_eq!(real(c, RATE), 0.25, "rate = 1/tau with tau = 4");
    free(c);
}

#[test]
fn model_refusing_initialization_is_an_error() {
    let m = Master::new();
    let c = m.instantiate("a");
    let s = CString::new("refuse").unwrap();
    let p = s.as_ptr();
    assert_eq!(unsafe { ffi::set_string::<Lag>(c, &LABEL, 1, &p) }, fmi2OK);
    unsafe { ffi::enter_initialization_mode::<Lag>(c) };
    assert_eq!(
        unsafe { ffi::exit_initialization_mode::<Lag>(c) },
        fmi2Error
    );
    m.assert_logged(&[
        "fmi2ExitInitializationMode: initialization refused: label `refuse` refuses initialization",
    ]);
    assert_eq!(state(c), State::Error);
    free(c);
}
