//! The damaged-state and random-call checks of `fmu_runtime::testing` on Controller.fmu, and
//! forged states that name what they break.

use crate::ControllerFmu;
use fmu_runtime::fmi2::fmi2Component;
use fmu_runtime::instance;
use fmu_runtime::testing::{check_damaged_states, check_fuzz_calls, check_fuzz_states};
use fmu_runtime::testing::{forged_state_is_refused, Master, Run};
use rand_chacha::rand_core::{RngCore, SeedableRng};

/// The geometric membranes (no tables), the other parameters the FMU's defaults (body
/// and skull in use).
fn ready(m: &Master<ControllerFmu>, name: &str) -> fmi2Component {
    m.ready(name, None, &[("membrane_model", 0.0)])
}

/// Registrations of body and skull a few millimetres off, once invalid, with forces and
/// the couch's pose.
fn inputs(m: &Master<ControllerFmu>, c: fmi2Component, k: usize) {
    let s = (k as f64 + 1.0).sin();
    for (n, v) in [
        ("measured_body_tx", 0.002 * s),
        ("measured_body_rz", 0.004 * s),
        ("measured_skull_ty", -0.003),
        ("measured_skull_rx", 0.01 * s),
        ("valid_body", 1.0),
        ("valid_skull", if k % 3 == 2 { 0.0 } else { 1.0 }),
        ("force_1", 10.0),
        ("force_7", 12.0),
        ("couch_tx", 0.001 * s),
    ] {
        m.set(c, n, v);
    }
}

fn run() -> Run<'static, ControllerFmu> {
    Run::new(&ready, &inputs, 1.0, 2)
}

type Payload = (String, instance::Core<ControllerFmu>);

/// `payload` decoded, changed by `f` and encoded again (a state the controller wrote
/// itself but with wrong values: the journal is serialized as it is, unchecked).
fn forged(payload: &mut Vec<u8>, f: impl Fn(&mut crate::Core)) {
    let (guid, mut core): Payload = postcard::from_bytes(payload).unwrap();
    f(core.model.core.as_mut().expect("initialized"));
    *payload = postcard::to_stdvec(&(guid, core)).unwrap();
}

#[test]
fn a_forged_roi_index_or_journal_is_refused_and_the_instance_steps_on() {
    // The reported panic (index out of bounds in the replay): a ROI index beyond the
    // four ROIs. Expected message: Config::validate's.
    let msg = forged_state_is_refused(
        &run(),
        &|p| forged(p, |c| c.config.rois = vec![0, 7]),
        "controller configuration: ROIs in use [0, 7] must be distinct increasing indices",
    );
    eprintln!("{msg}");
    // A journal entry with one pose for two ROIs in use.
    forged_state_is_refused(
        &run(),
        &|p| forged(p, |c| _ = c.journal[1].poses.pop()),
        "controller journal entry 1: 1 poses and 2 validity flags for 2 ROIs in use",
    );
    // A non-finite force in the journal (the runtime refuses non-finite inputs).
    forged_state_is_refused(
        &run(),
        &|p| forged(p, |c| c.journal[0].forces[3] = f64::NAN),
        "controller journal entry 0: a pose, force or couch pose is not finite",
    );
}

#[test]
fn a_damaged_serialized_state_is_refused_and_the_instance_stays_usable() {
    check_damaged_states(&run());
}

#[test]
fn fuzzed_serialized_states_never_reach_a_panic() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x17_11_0a);
    // An accepted state is rebuilt and its journal replayed: few unoptimised.
    let n = if cfg!(debug_assertions) { 24 } else { 80 };
    let r = check_fuzz_states("controller", &run(), n, &mut || rng.next_u64());
    // Kinds 3-8 (2/3 of the mutations) are refused past the envelope often enough that
    // the FMU's checks are exercised (a count of this seed, with margin).
    assert!(r.refused_inside > n / 10, "{r:?}");
}

#[test]
fn random_call_sequences_never_return_fatal() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x17_11_0b);
    let n = if cfg!(debug_assertions) { 4 } else { 30 };
    let r = check_fuzz_calls("controller", &run(), n, 40, &mut || rng.next_u64());
    // The sequences reach the parts they are for (counts of this seed, with margin: 1 in
    // 4 calls is a step, 3 in 20 a (de)serialization; about a third are refused).
    assert!(r.steps > n && r.error > 4 * n && r.mutated > n, "{r:?}");
}
