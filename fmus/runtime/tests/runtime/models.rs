//! Several models and threads: instantiation failures, a state of another model, threads,
//! restoring from Error, and the fuzzers of `fmu_runtime::testing` on the planted panic.

use super::*;

// ---------------------------------------------------------------- several models, threads

fn instantiate_twin(m: &Master, resources: &str) -> fmi2Component {
    let name = CString::new("twin").unwrap();
    let guid = CString::new(fmu_runtime::guid::<model::Twin>()).unwrap();
    let res = CString::new(resources).unwrap();
    unsafe {
        ffi::instantiate::<model::Twin>(
            name.as_ptr(),
            1,
            guid.as_ptr(),
            res.as_ptr(),
            &m.callbacks,
            0,
            0,
        )
    }
}

#[test]
fn model_creation_failure_or_panic_at_instantiate_is_null_with_a_message() {
    let m = Master::new();
    assert!(instantiate_twin(&m, "file:///fail").is_null());
    let e = m.last();
    assert_eq!(
        (e.category.as_str(), e.status),
        ("logStatusError", fmi2Error as i32)
    );
    assert!(
        e.message
            .contains("the model could not be created: cannot open /fail"),
        "{}",
        e.message
    );
    assert!(instantiate_twin(&m, "file:///panic").is_null());
    let e = m.last();
    assert_eq!(e.category, "logStatusFatal");
    assert!(
        e.message
            .contains("panic inside the FMU: twin panics on creation"),
        "{}",
        e.message
    );
}

#[test]
fn a_state_of_another_model_is_refused() {
    let m = Master::new();
    let a = m.ready("a");
    let mut s: fmi2FMUstate = std::ptr::null_mut();
    assert_eq!(unsafe { ffi::get_fmu_state::<Lag>(a, &mut s) }, fmi2OK);
    let t = instantiate_twin(&m, "file:///ok");
    assert!(!t.is_null());
    assert_ne!(fmu_runtime::guid::<model::Twin>(), Master::guid());
    assert_eq!(
        unsafe { ffi::set_fmu_state::<model::Twin>(t, s) },
        fmi2Error
    );
    m.assert_logged(&["fmi2SetFMUstate: FMUstate belongs to a model with GUID"]);
    unsafe {
        ffi::free_instance::<model::Twin>(t);
        ffi::free_fmu_state::<Lag>(a, &mut s);
    }
    free(a);
}

#[test]
fn instances_on_different_threads_do_not_interfere() {
    let handles: Vec<_> = (1..=4)
        .map(|k| {
            std::thread::spawn(move || {
                let m = Master::new();
                let c = m.ready(&format!("thread{k}"));
                let u = k as f64;
                set_r(c, U, u);
                for n in 0..200 {
                    assert_eq!(step(c, n as f64 * 0.01, 0.01), fmi2OK);
                }
                let y = real(c, Y);
                let t = inst(c).time();
                free(c);
                (u, t, y)
            })
        })
        .collect();
    for h in handles {
        let (u, t, y) = h.join().unwrap();
        // Analytic solution of the lag, tau = 1 (see `lag`).
        assert!((y - lag(u, 1.0, t)).abs() < 1e-12, "u = {u}: y = {y}");
    }
}

#[test]
fn a_saved_state_brings_an_instance_back_from_error() {
    let m = Master::new();
    let c = m.ready("a");
    assert_eq!(step(c, 0.0, 0.1), fmi2OK);
    let mut s: fmi2FMUstate = std::ptr::null_mut();
    assert_eq!(unsafe { ffi::get_fmu_state::<Lag>(c, &mut s) }, fmi2OK);
    assert_eq!(set_r(c, U, f64::NAN), fmi2Error);
    assert_eq!(state(c), State::Error);
    // In Error: values can be read for diagnosis, but not set, and no step is possible.
    assert_eq!(get_r(c, Y).0, fmi2OK);
    assert_eq!(set_r(c, U, 1.0), fmi2Error);
    assert_eq!(step(c, 0.1, 0.1), fmi2Error);
    m.assert_logged(&["fmi2DoStep: not allowed in state Error", "fmi2SetFMUstate"]);
    // FMI 2.0 section 2.1.3: restoring a state saved before the error continues the run.
    assert_eq!(unsafe { ffi::set_fmu_state::<Lag>(c, s) }, fmi2OK);
    assert_eq!(state(c), State::StepComplete);
    assert_eq!(step(c, 0.1, 0.1), fmi2OK);
    assert_eq!(get_i(c, STEPS), (fmi2OK, 2));
    unsafe { ffi::free_fmu_state::<Lag>(c, &mut s) };
    free(c);
}

// ---------------------------------------------------------------- fuzzing

/// The fuzzers of `fmu_runtime::testing` (run on the five FMUs in their crates) on the test
/// model, which has a planted panic: its input `panic_next` makes the next fmi2DoStep panic
/// (tests/model). Expected: the call fuzzer finds it (fmi2Fatal counted, so the `fatal == 0`
/// assertions in the FMU crates can fail), and the damaged states are refused without a
/// panic of the decoding (the panic guard of fmi2DeSerializeFMUstate unused).
#[test]
fn the_fuzzers_find_the_planted_panic_of_the_test_model() {
    use fmu_runtime::testing::{self, fuzz_calls, fuzz_states, Run};
    let ready = |m: &testing::Master<Lag>, name: &str| m.ready(name, None, &[("tau", 0.5)]);
    let inputs = |m: &testing::Master<Lag>, c: fmi2Component, k: usize| {
        m.set(c, "u", (k as f64).sin());
    };
    let run = Run {
        ready: &ready,
        inputs: &inputs,
        h: 0.1,
        warmup: 3,
    };
    // splitmix64, seeded.
    let mut x = 0x17_11_u64;
    let mut next = || {
        x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = x;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    };
    let r = fuzz_states(&run, 2000, &mut next);
    eprintln!("lag: {r:?}");
    assert_eq!(r.panics, 0, "{r:?}");
    assert_eq!(r.tried, r.refused + r.accepted);
    // (A mutation that sets panic_next, one bit of the state, would be accepted and then
    // counted fatal at the step of the restored instance; this seed does not hit that bit.)
    assert!(r.refused_inside > 500 && r.accepted > 100, "{r:?}");
    let r = fuzz_calls(&run, 200, 50, &mut next);
    eprintln!("lag: {r:?}");
    // fmi2SetBoolean(panic_next, true) then fmi2DoStep: each such sequence ends fatal.
    assert!(r.fatal > 0 && r.steps > 500, "{r:?}");
    assert_eq!(r.own_refused, 0, "{r:?}");
}
