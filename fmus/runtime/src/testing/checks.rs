//! The checks every FMU face runs on its model, with the assertions they share: a model
//! initialized without the C ABI ([`initialized`]), bad parameters refused by name
//! ([`bad_parameters_are_refused`]), a model state that resumes after a postcard round trip
//! ([`round_trip_resumes`]), and the damaged-state and random-call checks of [`Run`]
//! ([`check_damaged_states`], [`check_fuzz_states`], [`check_fuzz_calls`]). A face adds its
//! own bounds on the counts these return.

use super::*;
use crate::ModelError;
use std::fmt::Debug;
use std::path::Path;

/// `M::new` then `exit_initialization`: the model as fmi2ExitInitializationMode leaves it,
/// without the C ABI.
pub fn initialized<M: Model>(
    vars: &mut M::Vars,
    resources: Option<&Path>,
) -> Result<M, ModelError> {
    let mut m = M::new(vars, resources)?;
    m.exit_initialization(vars)?;
    Ok(m)
}

/// One bad-parameter case: the variable the message must name, and the edit of the valid
/// variables that makes it bad.
pub type BadParameter<V> = (&'static str, fn(&mut V));

/// Each case's edit applied to `valid()` must make `initialize` fail with
/// [`ModelError::Error`] whose message names the case's variable.
pub fn bad_parameters_are_refused<V, T>(
    valid: impl Fn() -> V,
    cases: &[BadParameter<V>],
    initialize: impl Fn(&mut V) -> Result<T, ModelError>,
) {
    for &(name, edit) in cases {
        let mut v = valid();
        edit(&mut v);
        match initialize(&mut v) {
            Err(ModelError::Error(msg)) => assert!(msg.contains(name), "{msg} should name {name}"),
            Err(e) => panic!("{name}: expected ModelError::Error, got {e:?}"),
            Ok(_) => panic!("{name}: accepted"),
        }
    }
}

/// Serializes the model with its variables (postcard, as fmi2SerializeFMUstate does), decodes
/// both, and asserts that the copy equals the original and steps on exactly as it does: at
/// t = k (h = 1) for each `k` of `steps`, after `set(k, vars)` on both.
pub fn round_trip_resumes<M: Model>(
    m: &mut M,
    v: &mut M::Vars,
    steps: std::ops::Range<u32>,
    set: impl Fn(u32, &mut M::Vars),
) where
    M::Vars: serde::Serialize + serde::de::DeserializeOwned + PartialEq + Debug,
{
    let saved = postcard::to_allocvec(&(&*m, &*v)).unwrap();
    let (mut m2, mut v2): (M, M::Vars) = postcard::from_bytes(&saved).unwrap();
    assert_eq!(*v, v2);
    for k in steps {
        set(k, v);
        set(k, &mut v2);
        m.do_step(f64::from(k), 1.0, v).unwrap();
        m2.do_step(f64::from(k), 1.0, &mut v2).unwrap();
        assert_eq!(*v, v2);
    }
}

/// [`damaged_states_are_refused`] with 400 payload bits: every header bit (22 bytes), the
/// 400 payload bits, 6 truncations, 2 extensions and the foreign GUID, more than 500 in all
/// (the exact count depends on the payload's length).
pub fn check_damaged_states<M: Model>(run: &Run<'_, M>) -> usize {
    let n = damaged_states_are_refused(run, 400);
    assert!(n > 500, "{n}");
    n
}

/// [`fuzz_states`] with `n` mutations, printed with its time under `label`: no fatal status,
/// no panic, and every mutated state either refused or accepted.
pub fn check_fuzz_states<M: Model>(
    label: &str,
    run: &Run<'_, M>,
    n: usize,
    next: &mut dyn FnMut() -> u64,
) -> Fuzzed {
    let t = std::time::Instant::now();
    let r = fuzz_states(run, n, next);
    eprintln!("{label}: {r:?} in {:?}", t.elapsed());
    assert_eq!((r.fatal, r.panics), (0, 0), "{r:?}");
    assert_eq!(r.tried, r.refused + r.accepted);
    r
}

/// [`fuzz_calls`] of `sequences` sequences of `len` calls, printed with its time under
/// `label`: no fatal status, and no state the model serialized refused.
pub fn check_fuzz_calls<M: Model>(
    label: &str,
    run: &Run<'_, M>,
    sequences: usize,
    len: usize,
    next: &mut dyn FnMut() -> u64,
) -> Called {
    let t = std::time::Instant::now();
    let r = fuzz_calls(run, sequences, len, next);
    eprintln!("{label}: {r:?} in {:?}", t.elapsed());
    assert_eq!((r.fatal, r.own_refused), (0, 0), "{r:?}");
    r
}
