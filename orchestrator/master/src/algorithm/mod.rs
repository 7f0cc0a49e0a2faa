//! The master algorithm: one trial of thesis Algorithm 1 on the co-simulated system of
//! Fig. 7-1, one communication step (h = 1 s) per correction iteration.
//!
//! Data flows: [`Plan::new`] ([`plan`]) finds the components' roles and the loop in the
//! loaded system once per run; each trial draws its body offsets ([`draw_body_offsets`]),
//! [`start_fraction`] initialises the components with the scenario's [`bindings`] and the
//! planned [`reference`], [`iterate`] runs one correction iteration (couch, the algebraic
//! loop, X-ray, controller), [`fixate`] the fixation test, and [`run`] runs the trials on
//! worker threads. The order, the seeds, the clocks and the fixation test are described in
//! `docs/master-algorithm.md`.

use rand::RngCore;
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;

use crate::execution::{Execution, InitValues, LoadError, Slot, StepError, SystemModel, Value};
use crate::observer::{
    EstimateRecord, FixationRecord, IterationRecord, RoiRecord, TrialExtras, TrialOutcome,
    TrialRecord,
};
use crate::scenario::{splitmix64, Fixation, Roi, Scenario, StopRule, COLUMNS};
use crate::sequence::{Role, Sequence};
use fmi_import::FmuState;

pub use crate::algebraic_loop::{solve_loop, LoopSettings, LoopStop};

pub mod bindings;
pub mod plan;
pub mod reference;
pub mod run;

use bindings::{bind, visit_bindings, visit_member_bindings, Resolved};
pub use bindings::{
    bindings, member_bindings, plain_bindings, string_bindings, Binding, SURFACE, SURFACE_AXES,
};
pub use plan::{Plan, Stage};
use reference::fill_inits;
pub use reference::{planned_reference, reference_bindings, PLANNING_COUCH_ZERO};
pub use run::{
    run_scenario, run_scenario_with_extras, run_scenario_with_reference, run_trials_streaming,
    run_trials_with_reference, OnTrial, RunReference, RunWithReference,
};

/// The component names of Fig. 7-1: the default of each role ([`crate::sequence`]), and the
/// components the scenario's bindings address (renamed by [`Sequence::rename`]).
pub const COUCH: &str = "couch";
pub const XRAY: &str = "xray";
pub const ANATOMY: &str = "anatomy";
pub const CONTROLLER: &str = "controller";

/// Pose axes, in the order of every pose vector: `[rx, ry, rz, tx, ty, tz]`.
pub const AXES: [&str; 6] = ["rx", "ry", "rz", "tx", "ty", "tz"];

/// The communication step: one correction iteration per second.
pub const STEP: f64 = 1.0;

/// The seed handed to component number `salt` (couch 1, X-ray 2, controller 3) of a trial:
/// the top 31 bits of `splitmix64(trial_seed + salt)`, a non-negative fmi2Integer.
pub fn component_seed(trial_seed: u64, salt: u64) -> i32 {
    (splitmix64(trial_seed.wrapping_add(salt)) >> 33) as i32
}

/// Loop members (membranes, `.ssd` order) that are side actuators (`set = 1`, S_N = [I_6 0]):
/// the scenario's F_max sets their relief valves; the back pair keeps the FMU's default.
pub const SIDE_MEMBRANES: usize = 6;

/// Salts of [`component_seed`].
pub const COUCH_SALT: u64 = 1;
pub const XRAY_SALT: u64 = 2;
pub const CONTROLLER_SALT: u64 = 3;
/// Salt of the first loop member (membrane); member `i` (0-based, `.ssd` order) gets
/// `MEMBRANE_SALT + i`, i.e. 4..=11 for the eight membranes.
pub const MEMBRANE_SALT: u64 = 4;

/// Standard deviation of the force measurement noise v_F when the scenario has measurement
/// noise: the scenario's `force_noise_sd_N` (Sec. 7-5-1 step 4: v_F ~ N(0, I), i.e. 1 N);
/// 0 without measurement noise (the noise-free Fig. 7-9 run).
pub fn force_noise_sd(s: &Scenario) -> f64 {
    if s.measurement_noise {
        s.force_noise_sd
    } else {
        0.0
    }
}

/// A uniform in [0, 1) from 53 bits of a u64 (rand's `Standard` for f64).
fn uniform(rng: &mut ChaCha20Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Body offsets of `fractions` fractions of a trial, each `[rx, ry, rz, tx, ty, tz]` (rad, m)
/// drawn from N(0, diag(sd^2)) (Eq. 7-39). ChaCha20 seeded by `seed_from_u64(trial_seed)`;
/// each standard normal is Box-Muller `sqrt(-2 ln(1 - u1)) cos(2 pi u2)` of two uniforms
/// (written out so that an independent master, tests/fmpy/master.py, draws the same).
pub fn draw_body_offsets(trial_seed: u64, sd: &[f64; 6], fractions: u32) -> Vec<[f64; 6]> {
    let mut rng = ChaCha20Rng::seed_from_u64(trial_seed);
    (0..fractions)
        .map(|_| {
            let mut p = [0.0; 6];
            for (x, s) in p.iter_mut().zip(sd) {
                let u1 = uniform(&mut rng);
                let u2 = uniform(&mut rng);
                let z = (-2.0 * (1.0 - u1).ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
                *x = s * z;
            }
            p
        })
        .collect()
}

/// The controller's input marking the step between fractions.
pub const NEW_FRACTION: &str = "new_fraction";

/// The controller's Boolean parameter: track the planned poses `planned_<roi>_<axis>`.
pub const USE_PLANNED_REFERENCE: &str = "use_planned_reference";

/// Where the reference poses of a run (the X-ray's registration reference, the zero of the
/// errors and, when planned, the controller's `r`) come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReferenceSource {
    /// The planning step ([`planned_reference`]): the patient's own poses in the device.
    Planned,
    /// The controller's `reference_<roi>_<axis>` (its nominal model at Eq. 7-38): a
    /// controller without the planned-reference parameters.
    Controller,
}

impl ReferenceSource {
    pub fn as_str(self) -> &'static str {
        match self {
            ReferenceSource::Planned => "planned",
            ReferenceSource::Controller => "controller",
        }
    }
}

/// The anatomy's moment inputs (N m, about x LR, y CC, z AP of the anatomy frame).
pub const MOMENT_INPUTS: [&str; 3] = ["moment_x", "moment_y", "moment_z"];

/// Reusable FMU-state slots of one worker (fmi2GetFMUstate into the same memory each step).
#[derive(Default)]
pub struct Scratch {
    pub(crate) anatomy_state: Option<FmuState>,
    pub(crate) sent: Vec<f64>,
    /// The largest change of a loop value at each try of the last [`solve_loop`] (m).
    pub(crate) changes: Vec<f64>,
    /// Steps the controller has taken since its initialisation (its clock, `t = n h`).
    pub controller_step: u64,
    /// The reference pose of each ROI of Roi::ALL: the planned reference
    /// ([`planned_reference`]) when the controller takes one, else the controller's
    /// `reference_<roi>_<axis>` after its initialisation (the equilibrium pose of Eq. 7-38;
    /// zero if it has none).
    pub reference: [[f64; 6]; 4],
    /// Where [`Scratch::reference`] came from (None before the first fraction started).
    pub reference_source: Option<ReferenceSource>,
    /// The planned reference of the last scenario planned by this worker, with what it was
    /// planned from (the system and the scenario row, which determine the planning
    /// bindings): computed once per worker and scenario ([`planned_reference`]).
    planned: Option<(usize, Box<Scenario>, [[f64; 6]; 4])>,
    /// The scenario's bindings resolved to value references, and their values per component
    /// for the initialisation under way ([`start_fraction`]).
    resolved: Resolved,
    inits: Vec<InitValues>,
}

impl Scratch {
    /// The largest change of any loop value (m) at each try of the last [`solve_loop`], in
    /// order: the last is the one that met the tolerance (or the last tried).
    pub fn loop_changes(&self) -> &[f64] {
        &self.changes
    }

    /// Frees the saved states (call before the execution is dropped).
    pub fn release(&mut self, ex: &mut Execution<'_>, plan: &Plan) {
        if let Some(s) = self.anatomy_state.take() {
            let _ = ex.free(plan.anatomy, s);
        }
    }
}

/// An error and its sources, joined by ": " (for a record, where there is no anyhow).
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cur = c.source();
    }
    s
}

/// The Controller FMU's `status` output (`fmus/controller/fmu`, as cradle's monolithic runner
/// mirrors it): the status of the correction it just computed.
pub mod status_code {
    /// Every registered ROI within 1.1 deg / 1.9 mm: no step.
    pub const ALIGNED: i64 = 1;
    /// The QP's step applied whole.
    pub const CORRECTING: i64 = 2;
    /// The step was shortened (the step check on the nominal model) or ends on a hard limit
    /// (piston range, per-iteration step, F_max).
    pub const SATURATED: i64 = 4;
    /// Every membrane released (`u^m = 0`): the kill switch, or the safety layer's last
    /// resort when a measured force above F_max cannot be relieved within one step.
    pub const RELEASED: i64 = 5;
    /// The nominal model failed; the command was held.
    pub const MODEL_FAILURE: i64 = 6;
    /// The initialisation was refused (a parameter, or no Eq. 7-38 reference input); set
    /// before fmi2ExitInitializationMode returns fmi2Error.
    pub const REFUSED: i64 = 7;
}

/// The controller reported `status` = [`status_code::RELEASED`] (the kill switch or its
/// safety layer's last resort against a clamping force above F_max): every membrane is
/// deflated and the head lies on the base plates, so the alignment procedure ends there. The
/// trial (or, with several fractions, the fraction) is counted apart from the alignment
/// results.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("released: the controller released every membrane (status 5) at iteration {iteration}; the alignment stops there")]
pub struct Released {
    pub iteration: u32,
}

/// Why a trial stopped early.
#[derive(Debug, thiserror::Error)]
pub enum TrialFailure {
    #[error(transparent)]
    Fmi(#[from] StepError),
    #[error("{0}")]
    Loop(String),
    #[error("fixation test: {0}")]
    Fixation(String),
    /// The controller released the patient ([`Released`]).
    #[error(transparent)]
    Released(#[from] Released),
    /// The planning step ([`planned_reference`]) failed: no reference for the trial.
    #[error("planning the reference pose: {0}")]
    Planning(String),
}

impl TrialFailure {
    /// Whether the controller's FMU failed (the trial cannot go on to another fraction).
    pub fn is_controller(&self) -> bool {
        matches!(self, TrialFailure::Fmi(e) if e.component == CONTROLLER)
    }

    /// Whether the trial cannot go on to another fraction: the controller failed, or there
    /// is no planned reference to align to.
    pub fn ends_trial(&self) -> bool {
        self.is_controller() || matches!(self, TrialFailure::Planning(_))
    }
}

/// Runs trial `trial` (0-based) of scenario `s` on the worker's execution `ex`.
pub fn run_trial(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    s: &Scenario,
    trial: u32,
) -> TrialRecord {
    run_trial_with_extras(ex, plan, scratch, s, trial).0
}

/// [`run_trial`], with what the trial recorded beyond its iterations: the fixation test
/// and the controller's parameter estimates per fraction.
pub fn run_trial_with_extras(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    s: &Scenario,
    trial: u32,
) -> (TrialRecord, TrialExtras) {
    let seed = s.trial_seed(u64::from(trial));
    let offsets = draw_body_offsets(seed, &s.body_offset_sd, s.fractions);
    let mut record = TrialRecord {
        trial,
        seed,
        body_offsets: offsets.clone(),
        iterations: Vec::new(),
        outcome: TrialOutcome::Ok,
    };
    let mut extras = TrialExtras::default();
    // A refusal the master got over before this trial says nothing of its failure.
    let _ = ex.refusal();
    if let Err(e) = run_fractions(
        ex,
        plan,
        scratch,
        s,
        seed,
        &offsets,
        &mut record,
        &mut extras,
    ) {
        let message = error_chain(&e);
        extras.failure = match extras.failed_fractions.last() {
            // Every fraction failed: the last one's failure is the trial's.
            Some((_, m, f)) if *m == message => f.clone(),
            _ => Some(crate::outcome::classify(&e, ex.refusal())),
        };
        record.outcome = TrialOutcome::Failed(message);
    }
    (record, extras)
}

/// What `cradle check` runs: instantiates every component of `model` and starts trial 0's
/// first fraction of `s` as a run does (the planning step and every FMU's initialisation with
/// the scenario's bindings), then frees the instances. No correction iteration is run.
pub fn check_start(model: &SystemModel, plan: &Plan, s: &Scenario) -> Result<(), String> {
    let mut ex = Execution::new(model).map_err(|e| error_chain(&e))?;
    let mut scratch = Scratch::default();
    let seed = s.trial_seed(0);
    let offsets = draw_body_offsets(seed, &s.body_offset_sd, s.fractions);
    let started = start_fraction(&mut ex, plan, &mut scratch, s, seed, 0, &offsets[0]);
    scratch.release(&mut ex, plan);
    started.map_err(|e| error_chain(&e))
}

/// Starts fraction `fraction` of a trial: (re-)initialises every component with the
/// scenario's bindings, except the controller after the first fraction: it keeps its
/// estimates across fractions (Sec. 7-4) and, if it has the input `new_fraction`, takes one
/// step with it true (no new inputs), in which it updates its parameter estimate from the
/// last registration of the previous fraction and restarts at the Eq. (7-38) input of its
/// (personalised) nominal model. Frees the loop's saved state first.
///
/// At the first fraction, when the controller takes a planned reference
/// ([`Plan::has_planned_reference`]), the scenario is planned first ([`planned_reference`],
/// once per worker) and the controller is initialised with `planned_<roi>_<axis>` and
/// [`USE_PLANNED_REFERENCE`] true: it aligns the patient to his own planned poses, which are
/// also the X-ray's registration reference and the zero of the errors. A controller without
/// those parameters (a vendor's) keeps its own: its `reference_<roi>_<axis>`
/// (the nominal model's poses at Eq. 7-38) are the registration reference and the zero.
pub fn start_fraction(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    s: &Scenario,
    seed: u64,
    fraction: u32,
    offset: &[f64; 6],
) -> Result<(), TrialFailure> {
    let model = ex.model;
    // Free the saved state before any reset; fmi2GetFMUstate makes a fresh one.
    scratch.release(ex, plan);
    let planned = if fraction == 0 && plan.has_planned_reference {
        Some(
            planned_reference(ex, plan, scratch, s)
                .map_err(|e| TrialFailure::Planning(error_chain(&e)))?,
        )
    } else {
        None
    };
    // The scenario's values by component, by value reference (resolved once, see Resolved).
    fill_inits(model, plan, scratch, s, seed, fraction, offset)?;
    // The controller first: its reference poses (planned, or Eq. 7-38's equilibrium,
    // calculated parameters) are the X-ray's registration reference and the zero of the
    // errors.
    if fraction == 0 {
        if let Some(p) = &planned {
            let Scratch {
                resolved, inits, ..
            } = scratch;
            let value = Value::Boolean(true);
            let name = format_args!("{USE_PLANNED_REFERENCE}");
            let controller = &model.components[plan.controller].name;
            if let Some((ci, vr)) = resolved.target(model, controller, name, &value)? {
                inits[ci].push(vr, &value);
            }
            for (i, roi) in Roi::ALL.iter().enumerate() {
                for (a, axis) in AXES.iter().enumerate() {
                    let value = Value::Real(p[i][a]);
                    let name = format_args!("planned_{}_{axis}", roi.as_str());
                    if let Some((ci, vr)) = resolved.target(model, controller, name, &value)? {
                        inits[ci].push(vr, &value);
                    }
                }
            }
        }
        ex.initialise_with(plan.controller, &scratch.inits[plan.controller])?;
        scratch.controller_step = 0;
        match planned {
            Some(p) => {
                scratch.reference = p;
                scratch.reference_source = Some(ReferenceSource::Planned);
            }
            None => {
                scratch.reference = [[0.0; 6]; 4];
                for (i, slots) in plan.reference.iter().enumerate() {
                    for (a, slot) in slots.iter().enumerate() {
                        if let Some(slot) = slot {
                            scratch.reference[i][a] = ex.real(*slot);
                        }
                    }
                }
                scratch.reference_source = Some(ReferenceSource::Controller);
            }
        }
    }
    if fraction > 0 && plan.has_new_fraction {
        let set = |ex: &mut Execution<'_>, v: bool| {
            ex.instance(plan.controller)
                .set_boolean(NEW_FRACTION, v)
                .map_err(|source| StepError {
                    component: model.components[plan.controller].name.clone(),
                    source,
                })
        };
        set(ex, true)?;
        ex.step(plan.controller, scratch.controller_step, STEP)?;
        scratch.controller_step += 1;
        set(ex, false)?;
    }
    // The X-ray's registration reference.
    let Scratch {
        resolved,
        inits,
        reference,
        ..
    } = scratch;
    for (i, roi) in Roi::ALL.iter().enumerate() {
        for (a, axis) in AXES.iter().enumerate() {
            let value = Value::Real(reference[i][a]);
            let name = format_args!("reference_{}_{axis}", roi.as_str());
            let xray = &model.components[plan.xray].name;
            if let Some((ci, vr)) = resolved.target(model, xray, name, &value)? {
                inits[ci].push(vr, &value);
            }
        }
    }
    for c in 0..model.components.len() {
        if c == plan.controller {
            continue;
        }
        ex.initialise_with(c, &scratch.inits[c])?;
    }
    Ok(())
}

/// One correction iteration, communication step `k` (Fig. 7-1), in the order of
/// [`Plan::stages`] (by default controller -> couch -> anatomy and membranes (the loop) ->
/// X-ray -> controller). Returns the loop's tries.
pub fn iterate(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    k: u64,
) -> Result<u32, TrialFailure> {
    let mut loop_iterations = 0;
    for stage in &plan.stages {
        match *stage {
            Stage::Step(c) => {
                ex.propagate_into(c)?;
                ex.step(c, k, STEP)?;
            }
            Stage::Loop => loop_iterations = solve_loop(ex, plan, scratch, k)?,
            // On its own clock (it runs across fractions).
            Stage::Controller => {
                ex.propagate_into(plan.controller)?;
                ex.step(plan.controller, scratch.controller_step, STEP)?;
                scratch.controller_step += 1;
            }
        }
    }
    Ok(loop_iterations)
}

/// The fixation test (Table 7-4, Sec. 7-5-3) after the last correction of a fraction, plant
/// step `k` onwards (three steps: `k`, `k + 1`, `k + 2`):
///
/// 1. step `k`: the couch executes the controller's last command and the loop is solved at
///    its pistons: the aligned state; the skull pose there is the base;
/// 2. step `k + 1`: the moment (scenario type and magnitude, first sense of
///    [`Fixation::senses`]) is set on the anatomy's `moment_x/y/z` and the loop solved again
///    with the couch not stepped (its pose held) and the pistons held (no controller step:
///    the membranes keep their inputs and air);
/// 3. step `k + 2` (lateral bending, axial rotation): the same in the other sense.
///
/// Each record's skull pose change (loaded minus base) is a fixation error; the moment is
/// set back to zero at the end. The X-ray and the controller are not stepped.
pub fn fixate(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    fixation: &Fixation,
    fraction: u32,
    k: u64,
) -> Result<Vec<FixationRecord>, TrialFailure> {
    let skull = plan.true_pose[Roi::Skull as usize]
        .as_ref()
        .expect("checked by Plan::check_bindings");
    let body = plan.true_pose[Roi::Body as usize].as_ref();
    ex.propagate_into(plan.couch)?;
    ex.step(plan.couch, k, STEP)?;
    solve_loop(ex, plan, scratch, k)?;
    let base = rel_pose(ex, skull, &scratch.reference[Roi::Skull as usize]);
    let body_base = body.map(|b| rel_pose(ex, b, &scratch.reference[Roi::Body as usize]));
    let mut out = Vec::new();
    for (i, &sense) in fixation.senses().iter().enumerate() {
        let moment = fixation.vector(sense);
        set_moment(ex, plan, &moment)?;
        let step = k + 1 + i as u64;
        let loop_iterations = solve_loop(ex, plan, scratch, step)?;
        out.push(FixationRecord {
            fraction,
            moment: fixation.moment,
            sense: sense as i8,
            vector: moment,
            skull_base: base,
            skull_loaded: rel_pose(ex, skull, &scratch.reference[Roi::Skull as usize]),
            body: body_base.unwrap_or([f64::NAN; 6]),
            forces: plan.forces.iter().map(|f| ex.real(*f)).collect(),
            loop_iterations,
        });
    }
    set_moment(ex, plan, &[0.0; 3])?;
    Ok(out)
}

/// Sets the anatomy's moment inputs (by name: three calls per fixation, outside the loop).
fn set_moment(ex: &mut Execution<'_>, plan: &Plan, m: &[f64; 3]) -> Result<(), StepError> {
    for (name, v) in MOMENT_INPUTS.iter().zip(m) {
        ex.instance(plan.anatomy)
            .set_real(name, *v)
            .map_err(|source| StepError {
                component: ex.model.components[plan.anatomy].name.clone(),
                source,
            })?;
    }
    Ok(())
}

/// A pose read from `slots`, minus `reference`, component by component.
fn rel_pose(ex: &Execution<'_>, slots: &[Slot; 6], reference: &[f64; 6]) -> [f64; 6] {
    let p = pose_of(ex, slots);
    std::array::from_fn(|a| p[a] - reference[a])
}

/// Runs every fraction of a trial. With more than one fraction (one patient over a course of
/// treatment, Fig. 7-9), a fraction in which a plant FMU fails (an equilibrium the anatomy
/// cannot find, a membrane refusing its inputs, the loop not converging) is discarded, as
/// the thesis discards such simulations (Sec. 7-5-1, 2c): its iterations are dropped, the
/// failure is recorded in [`TrialExtras::failed_fractions`] and the patient continues with
/// the next fraction (the plant is initialised anew; the controller goes on). A controller
/// failure, or every fraction failing, fails the trial.
#[allow(clippy::too_many_arguments)]
fn run_fractions(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    s: &Scenario,
    seed: u64,
    offsets: &[[f64; 6]],
    record: &mut TrialRecord,
    extras: &mut TrialExtras,
) -> Result<(), TrialFailure> {
    for (fraction, offset) in offsets.iter().enumerate() {
        let fraction = fraction as u32;
        let outcome = run_fraction(ex, plan, scratch, s, seed, fraction, offset, record, extras);
        match outcome {
            Ok(()) => {}
            Err(e) if s.fractions > 1 && !e.ends_trial() => {
                record.iterations.retain(|it| it.fraction != fraction);
                extras.fixation.retain(|f| f.fraction != fraction);
                let failure = crate::outcome::classify(&e, ex.refusal());
                extras
                    .failed_fractions
                    .push((fraction, error_chain(&e), Some(failure)));
                extras.estimates.push(read_estimates(ex, plan, fraction));
                if extras.failed_fractions.len() == offsets.len() {
                    return Err(e);
                }
                continue;
            }
            Err(e) => return Err(e),
        }
        extras.estimates.push(read_estimates(ex, plan, fraction));
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn run_fraction(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    s: &Scenario,
    seed: u64,
    fraction: u32,
    offset: &[f64; 6],
    record: &mut TrialRecord,
    extras: &mut TrialExtras,
) -> Result<(), TrialFailure> {
    start_fraction(ex, plan, scratch, s, seed, fraction, offset)?;
    // The plant's clock restarts with its initialisation in each fraction.
    let mut k: u64 = 0;
    for iteration in 0..s.iterations {
        let loop_iterations = iterate(ex, plan, scratch, k)?;
        let it = observe(
            ex,
            plan,
            &scratch.reference,
            s,
            fraction,
            iteration,
            loop_iterations,
        );
        let aligned = it.rois.iter().all(|r| r.measured_within(s));
        let released = it.status == Some(status_code::RELEASED);
        record.iterations.push(it);
        k += 1;
        if released {
            return Err(Released { iteration }.into());
        }
        if s.stop_rule == StopRule::Aligned && aligned {
            break;
        }
    }
    if let Some(f) = &s.fixation {
        let records = fixate(ex, plan, scratch, f, fraction, k)
            .map_err(|e| TrialFailure::Fixation(error_chain(&e)))?;
        extras.fixation.extend(records);
    }
    Ok(())
}

/// The controller's `estimated_*` outputs at the end of fraction `fraction`: the estimate it
/// used in that fraction (updated in the `new_fraction` step at the fraction's start).
fn read_estimates(ex: &Execution<'_>, plan: &Plan, fraction: u32) -> EstimateRecord {
    EstimateRecord {
        fraction,
        values: plan.estimates.iter().map(|(_, s)| ex.value(*s)).collect(),
    }
}

fn pose_of(ex: &Execution<'_>, slots: &[Slot; 6]) -> [f64; 6] {
    slots.map(|s| ex.real(s))
}

fn observe(
    ex: &Execution<'_>,
    plan: &Plan,
    reference: &[[f64; 6]; 4],
    s: &Scenario,
    fraction: u32,
    iteration: u32,
    loop_iterations: u32,
) -> IterationRecord {
    let mut rois = Vec::new();
    for (i, roi) in Roi::ALL.iter().enumerate() {
        if !s.rois.contains(roi) {
            continue;
        }
        // Errors are deviations from the reference pose, component by component (the 1D
        // errors of Table 7-2; for rotations the difference of the XYZ angles, exact to
        // first order in the small misalignments).
        let rel = |p: [f64; 6]| std::array::from_fn::<f64, 6, _>(|a| p[a] - reference[i][a]);
        let truth = plan.true_pose[i].as_ref().map(|p| rel(pose_of(ex, p)));
        let measured = plan.measured_pose[i].as_ref().map(|p| rel(pose_of(ex, p)));
        let valid = plan.valid[i].map(|v| ex.boolean(v)).unwrap_or(false);
        rois.push(RoiRecord {
            roi: *roi,
            truth: truth.unwrap_or([f64::NAN; 6]),
            measured: measured.unwrap_or([f64::NAN; 6]),
            valid,
        });
    }
    IterationRecord {
        fraction,
        iteration,
        rois,
        forces: plan.forces.iter().map(|f| ex.real(*f)).collect(),
        loop_iterations,
        status: plan.status.map(|s| ex.value(s) as i64),
        stability_margin: plan.stability_margin.map(|s| ex.real(s)),
    }
}

#[cfg(test)]
mod tests;
