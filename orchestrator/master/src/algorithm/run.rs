//! Running the trials of a scenario on worker threads (rayon): each worker instantiates the
//! system once and runs trials by index, so results do not depend on the thread count.

use super::*;

/// Runs every trial of scenario `s` on `threads` workers (rayon), each with its own
/// instances of the system, instantiated once and reset (fmi2Reset) between trials. A system
/// with an FMU that can be instantiated only once per process runs on one worker
/// ([`SystemModel::workers`]). Trials
/// are handed out one at a time and collected by index, so the result does not depend on the
/// thread count. `on_trial` is called after each trial (e.g. to advance a progress bar).
pub fn run_scenario(
    model: &SystemModel,
    plan: &Plan,
    s: &Scenario,
    threads: usize,
    on_trial: &(dyn Fn() + Sync),
) -> Result<Vec<TrialRecord>, StepError> {
    Ok(run_scenario_with_extras(model, plan, s, threads, on_trial)?
        .into_iter()
        .map(|(r, _)| r)
        .collect())
}

/// [`run_scenario`], with each trial's [`TrialExtras`].
pub fn run_scenario_with_extras(
    model: &SystemModel,
    plan: &Plan,
    s: &Scenario,
    threads: usize,
    on_trial: &(dyn Fn() + Sync),
) -> Result<Vec<(TrialRecord, TrialExtras)>, StepError> {
    Ok(run_scenario_with_reference(model, plan, s, threads, &|_, _| on_trial())?.0)
}

/// The reference poses a run used (each ROI of Roi::ALL) and where they came from.
pub type RunReference = (ReferenceSource, [[f64; 6]; 4]);

/// Called as each trial finishes (from the worker that ran it), with its record and the
/// reference poses the worker has used so far (None before its first controller): progress
/// bars, and the journal of a worker process ([`crate::shard::journal_chunk`]).
pub type OnTrial<'a> = dyn Fn(&(TrialRecord, TrialExtras), Option<&RunReference>) + Sync + 'a;

/// Each trial's record and extras, with the reference poses of the run.
pub type RunWithReference = (Vec<(TrialRecord, TrialExtras)>, Option<RunReference>);

/// [`run_scenario_with_extras`], with the reference poses the trials used (the same in
/// every worker: the planning step, or the controller's initialisation, is deterministic);
/// None if no trial got as far as its first fraction's controller.
pub fn run_scenario_with_reference(
    model: &SystemModel,
    plan: &Plan,
    s: &Scenario,
    threads: usize,
    on_trial: &OnTrial<'_>,
) -> Result<RunWithReference, StepError> {
    let all: Vec<u32> = (0..s.trials).collect();
    run_trials_with_reference(model, plan, s, &all, threads, on_trial)
}

/// [`run_scenario_with_reference`] for the trials `trials` of the scenario only (each trial
/// index < `s.trials`; a shard of the run, see [`crate::shard`]). A trial's result depends on
/// its index alone (its seed is `s.trial_seed(index)`), so a trial gives the same record in
/// any subset, on any number of workers. Records are returned in the order of `trials`.
pub fn run_trials_with_reference(
    model: &SystemModel,
    plan: &Plan,
    s: &Scenario,
    trials: &[u32],
    threads: usize,
    on_trial: &OnTrial<'_>,
) -> Result<RunWithReference, StepError> {
    run_trials_streaming(model, plan, s, trials, threads, on_trial, true)
}

/// [`run_trials_with_reference`]; with `keep` false the records are given to `on_trial` only
/// (which journals them) and not kept: the returned records are empty, and memory stays flat
/// in the number of trials.
pub fn run_trials_streaming(
    model: &SystemModel,
    plan: &Plan,
    s: &Scenario,
    trials: &[u32],
    threads: usize,
    on_trial: &OnTrial<'_>,
    keep: bool,
) -> Result<RunWithReference, StepError> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Mutex;
    let reference: Mutex<Option<RunReference>> = Mutex::new(None);
    // One worker if a component can be instantiated only once per process.
    let threads = model.workers(threads, trials.len());
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<(TrialRecord, TrialExtras)>>> = Mutex::new(if keep {
        vec![None; trials.len()]
    } else {
        Vec::new()
    });
    let first_error: Mutex<Option<StepError>> = Mutex::new(None);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool");
    pool.scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|_| {
                let mut ex = match Execution::new(model) {
                    Ok(ex) => ex,
                    Err(e) => {
                        first_error.lock().unwrap().get_or_insert(e);
                        return;
                    }
                };
                let mut scratch = Scratch::default();
                loop {
                    // fmi2Fatal from an FMU (this worker's or another's): no trial starts.
                    if model.fatal().is_some() {
                        return;
                    }
                    let slot = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&trial) = trials.get(slot) else {
                        break;
                    };
                    let record = run_trial_with_extras(&mut ex, plan, &mut scratch, s, trial);
                    if let Some((component, earlier)) = model.fatal() {
                        // The trial that met fmi2Fatal is recorded (failed, with the cause) and
                        // the run stops: FMI 2.0 allows no further call to the FMU, not even
                        // to free its instances. A trial of another worker that was running
                        // then is dropped (its FMU may be corrupted too) and runs again on
                        // --resume, in a new process.
                        if ex.saw_fatal() {
                            let reference =
                                scratch.reference_source.map(|r| (r, scratch.reference));
                            on_trial(&record, reference.as_ref());
                            first_error.lock().unwrap().get_or_insert(StepError {
                                component,
                                source: fmi_import::FmiError::FatalStop { earlier, trial },
                            });
                        }
                        // Dropping `ex` frees the other FMUs' instances, not that FMU's.
                        return;
                    }
                    let failed = !record.0.ok();
                    let reference = scratch.reference_source.map(|r| (r, scratch.reference));
                    on_trial(&record, reference.as_ref());
                    if keep {
                        results.lock().unwrap()[slot] = Some(record);
                    }
                    if failed {
                        // The next trial starts with fmi2Reset of every instance (allowed
                        // after fmi2Error, FMI 2.0 section 2.1.5); only if that fails are the
                        // instances made anew.
                        scratch.release(&mut ex, plan);
                        let reset_ok =
                            (0..model.components.len()).all(|c| ex.instance(c).reset().is_ok());
                        if !reset_ok {
                            drop(ex);
                            ex = match Execution::new(model) {
                                Ok(ex) => ex,
                                Err(e) => {
                                    first_error.lock().unwrap().get_or_insert(e);
                                    return;
                                }
                            };
                        }
                    }
                }
                scratch.release(&mut ex, plan);
                if let Some(source) = scratch.reference_source {
                    reference
                        .lock()
                        .unwrap()
                        .get_or_insert((source, scratch.reference));
                }
            });
        }
    });
    if let Some(e) = first_error.into_inner().unwrap() {
        return Err(e);
    }
    let results = results
        .into_inner()
        .unwrap()
        .into_iter()
        .map(|r| r.expect("every trial ran"))
        .collect();
    Ok((results, reference.into_inner().unwrap()))
}
