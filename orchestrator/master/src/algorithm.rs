//! The master algorithm: one trial of thesis Algorithm 1 on the co-simulated system of
//! Fig. 7-1, one communication step (h = 1 s) per correction iteration.
//!
//! The master knows only the order of Fig. 7-1 and which components form the algebraic
//! loop, both read from the `.ssd` ([`crate::sequence`]); every value moves along a
//! connection of the `.ssd` ([`crate::execution`]). Per iteration `k` (time `t = k h`, `k` an
//! integer step count), in the default order:
//!
//! 1. controller -> couch: the couch executes the command (`fmi2DoStep`);
//! 2. couch and controller -> anatomy and membranes: the algebraic loop (static equilibrium
//!    with the membrane forces) is solved inside the step across the FMU boundary:
//!    `fmi2GetFMUstate` of the anatomy before, then repeatedly: membranes evaluated at the
//!    anatomy's compressions (direct feedthrough) -> anatomy steps (equilibrium with each
//!    membrane modelled by a spring through its force and slope at that point) -> unless the
//!    compressions are within [`LoopSettings::tolerance`] of the fixed point ([`LoopStop`]),
//!    `fmi2SetFMUstate` and retry with the new compressions. Once converged the membranes
//!    step with the converged compressions;
//! 3. anatomy -> X-ray: the X-ray system measures the ROIs;
//! 4. X-ray, membranes, couch -> controller: the controller computes the next command.
//!
//! A component the sequence adds without a role (e.g. a monitor) is stepped where it stands,
//! its inputs set from their connections first.
//!
//! The controller's outputs after initialisation are the reference equilibrium input
//! (Eq. 7-38), so iteration 0 shows the uncorrected error of the body offset and iteration
//! `k` the error after `k` corrections (Algorithm 1: k = 0..4).
//!
//! The reference pose (Algorithm 1, Sec. 7-5-1 step 1) is the patient's: before the first
//! trial of a scenario each worker plans it ([`planned_reference`]: the scenario's patient
//! with a zero body offset at the controller's reference input, as the planning CT shows
//! him), and every trial's controller aligns to it (`planned_<roi>_<axis>`,
//! `use_planned_reference`), the X-ray registers against it and the errors are measured from
//! it. For the nominal patient it equals the controller's own reference to the loop's
//! tolerance; for another (Eq. 7-40's longer neck) it is where that patient lies.
//!
//! Each trial's randomness comes from [`crate::scenario::trial_seed`]: the body offset of
//! each fraction is drawn from N(0, diag(sd^2)) (Eq. 7-39) with ChaCha20 (rand_chacha,
//! `seed_from_u64(trial seed)`, Box-Muller on two uniforms per normal, see
//! [`draw_body_offsets`]); the couch, X-ray, controller and each membrane get seeds
//! [`component_seed`] (salts [`COUCH_SALT`], [`XRAY_SALT`], [`CONTROLLER_SALT`] and
//! [`MEMBRANE_SALT`] + i for the i-th loop member, 0-based, in `.ssd` order).
//!
//! Clocks: every FMU checks that `fmi2DoStep` starts at its own time. The plant (couch,
//! X-ray, anatomy, membranes) is re-initialised at t = 0 at the start of each fraction and
//! stepped at `t = k h`, `k` counting the plant's steps in the fraction; the controller is
//! initialised once per trial and keeps its own count ([`Scratch::controller_step`]) across
//! fractions (it keeps its estimates, Sec. 7-4).
//!
//! Fixation (Table 7-4, Sec. 7-5-3), when the scenario asks for it, follows the last
//! correction of each fraction ([`fixate`]): the controller's last command is applied (couch
//! step and the loop at the command's pistons: the aligned state), then with couch and pistons
//! held (the closed membranes keep their air) the moment is set on the anatomy's
//! `moment_x/y/z` and the loop solved again, once per sense of the moment (extension: -M_x;
//! lateral bending, axial rotation: both senses). The skull's pose change is the fixation
//! error.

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

/// A value the master sets at initialisation from the scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Binding {
    pub component: String,
    pub variable: String,
    pub value: Value,
    /// A required binding whose variable the FMU lacks is a load error; an optional one is
    /// skipped (and listed as skipped in run.json).
    pub required: bool,
}

fn bind(
    component: impl Into<String>,
    variable: impl Into<String>,
    value: Value,
    required: bool,
) -> Binding {
    Binding {
        component: component.into(),
        variable: variable.into(),
        value,
        required,
    }
}

/// Receives each binding in turn: component, variable (formatted only if the receiver
/// needs the name), value, required.
type Emit<'e> = dyn FnMut(&str, std::fmt::Arguments<'_>, Value, bool) + 'e;

/// What the scenario sets in each FMU for trial seed `seed`, fraction `fraction`, with body
/// offset `offset`.
pub fn bindings(s: &Scenario, seed: u64, fraction: u32, offset: &[f64; 6]) -> Vec<Binding> {
    let mut b = Vec::new();
    visit_bindings(s, seed, fraction, offset, &mut |c, v, value, required| {
        b.push(bind(c, v.to_string(), value, required))
    });
    b
}

/// [`bindings`], one at a time into `emit` (no names built unless `emit` builds them).
fn visit_bindings(s: &Scenario, seed: u64, fraction: u32, offset: &[f64; 6], emit: &mut Emit) {
    use Value::*;
    // Optional: the couch contract (fmus/couch/README.md) makes every parameter optional; a
    // vendor's deterministic couch has no seed.
    emit(
        COUCH,
        format_args!("seed"),
        Integer(component_seed(seed, COUCH_SALT)),
        false,
    );
    if !s.couch_error {
        emit(COUCH, format_args!("sigma_rotation"), Real(0.0), false);
        emit(COUCH, format_args!("sigma_translation"), Real(0.0), false);
    }
    // The X-ray's seed and ROI mask are optional too (fmus/xray/README.md): a vendor's FMU
    // may have neither (it then registers every ROI it has; the controller uses only the
    // scenario's). Its noise parameters are required when the scenario turns the noise off:
    // a noise-free run cannot be had from an FMU without them.
    emit(
        XRAY,
        format_args!("seed"),
        Integer(component_seed(seed, XRAY_SALT)),
        false,
    );
    for roi in Roi::ALL {
        emit(
            XRAY,
            format_args!("enabled_{}", roi.as_str()),
            Boolean(s.rois.contains(&roi)),
            false,
        );
    }
    if !s.measurement_noise {
        emit(XRAY, format_args!("sigma_rotation"), Real(0.0), true);
        emit(XRAY, format_args!("sigma_translation"), Real(0.0), true);
    }
    for (axis, v) in AXES.iter().zip(offset) {
        emit(ANATOMY, format_args!("body_offset_{axis}"), Real(*v), true);
    }
    emit(
        ANATOMY,
        format_args!("head_mass"),
        Real(s.patient.head_mass_at(fraction)),
        false,
    );
    let mask: i32 = s
        .rois
        .iter()
        .map(|r| match r {
            Roi::Body => 1,
            Roi::C5 => 2,
            Roi::C2 => 4,
            Roi::Skull => 8,
        })
        .sum();
    emit(ANATOMY, format_args!("rois"), Integer(mask), false);
    // The plain parameters (the contact law and placement the same for the plant and the
    // nominal model).
    for (component, variable, value) in plain_bindings(s) {
        emit(component, format_args!("{variable}"), value, false);
    }
    // The patient's own surface, in the plant only (the nominal model keeps the generated
    // head, as it keeps the nominal neck): its axes here, its path by name
    // ([`string_bindings`]).
    if let Some(surface) = &s.surface {
        emit(
            ANATOMY,
            format_args!("{SURFACE_AXES}"),
            Integer(surface.axes_code()),
            true,
        );
    }
    emit(
        CONTROLLER,
        format_args!("seed"),
        Integer(component_seed(seed, CONTROLLER_SALT)),
        false,
    );
    // One ROI is not observable (Sec. 7-2-2); the thesis still runs it (Fig. 7-7).
    emit(
        CONTROLLER,
        format_args!("require_observability"),
        Boolean(s.rois.len() > 1),
        false,
    );
    for roi in Roi::ALL {
        emit(
            CONTROLLER,
            format_args!("use_{}", roi.as_str()),
            Boolean(s.rois.contains(&roi)),
            false,
        );
    }
}

/// The plain parameters of scenario `s`: (component, variable, value) for each target of
/// each column of the table that has a value ([`crate::scenario::Column::value`]), in the
/// table's order. Optional bindings, part of [`bindings`].
pub fn plain_bindings(
    s: &Scenario,
) -> impl Iterator<Item = (&'static str, &'static str, Value)> + '_ {
    COLUMNS.iter().flat_map(move |column| {
        let value = column.value;
        column.targets.iter().filter_map(move |target| {
            let (component, variable) = target
                .split_once('.')
                .expect("a target is component.variable");
            value.map(|get| (component, variable, get(s)))
        })
    })
}

/// The Anatomy FMU's String parameter: the patient's own surface file.
pub const SURFACE: &str = "surface";
/// The Anatomy FMU's parameter: the axes of the surface file (0 model, 1 RAS).
pub const SURFACE_AXES: &str = "surface_axes";

/// The String parameters the scenario sets (component, variable, value), by name at each
/// initialisation: the surface file's absolute path, when the scenario has one. Required.
pub fn string_bindings(s: &Scenario) -> Vec<(&'static str, &'static str, String)> {
    s.surface
        .iter()
        .map(|f| (ANATOMY, SURFACE, f.path.to_string_lossy().into_owned()))
        .collect()
}

/// What the scenario sets in each loop member (membrane) `members[i]` for trial seed `seed`:
/// the force measurement noise (`force_noise_sd`, N, [`force_noise_sd`]) and its seed
/// (`seed`, [`component_seed`] with salt [`MEMBRANE_SALT`] + i), optional (a membrane FMU
/// without them is listed as skipped in run.json); the relief valve (Sec. 5-4-4):
/// `relief_valve` (required when false: a run without the valve cannot be had from an FMU
/// that cannot leave it out) and, with the valve, `relief_force` = F_max (optional) on the
/// first [`SIDE_MEMBRANES`] members, the side actuators whose clamping force F_max bounds.
pub fn member_bindings(s: &Scenario, seed: u64, members: &[String]) -> Vec<Binding> {
    let mut b = Vec::new();
    visit_member_bindings(s, seed, members, &mut |c, v, value, required| {
        b.push(bind(c, v.to_string(), value, required))
    });
    b
}

/// [`member_bindings`], one at a time into `emit`.
fn visit_member_bindings(s: &Scenario, seed: u64, members: &[String], emit: &mut Emit) {
    for (i, m) in members.iter().enumerate() {
        emit(
            m,
            format_args!("force_noise_sd"),
            Value::Real(force_noise_sd(s)),
            false,
        );
        emit(
            m,
            format_args!("seed"),
            Value::Integer(component_seed(seed, MEMBRANE_SALT + i as u64)),
            false,
        );
        emit(
            m,
            format_args!("relief_valve"),
            Value::Boolean(s.relief_valve),
            !s.relief_valve,
        );
        // F_max bounds the six side actuators' clamping force (S_N = [I_6 0], the
        // controller's safety layer); the back pair carries the head's weight (21.4 N each,
        // above Fig. 7-8 case 3's F_max = 20 N) and keeps the FMU's default valve.
        if s.relief_valve && i < SIDE_MEMBRANES {
            emit(m, format_args!("relief_force"), Value::Real(s.f_max), false);
        }
    }
}

/// The bindings of the last initialisation resolved to value references, so that the next
/// one looks up no name: each binding is recognised by its component and variable name
/// (formatted into one reused buffer and compared) and resolved only when it differs.
#[derive(Debug, Default)]
struct Resolved {
    /// The model the targets belong to (its address).
    model: usize,
    /// Per binding, in the order of the last pass: component, variable, and where its value
    /// goes (component index and value reference; None: not set, as `Plan::check_bindings`
    /// reports).
    names: Vec<(String, String, Option<Target>)>,
    next: usize,
    buf: String,
}

/// Where a binding's value goes: component index and value reference.
type Target = (usize, u32);

impl Resolved {
    fn begin(&mut self, model: &SystemModel) {
        let id = model as *const SystemModel as usize;
        if self.model != id {
            self.model = id;
            self.names.clear();
        }
        self.next = 0;
    }

    /// Where binding number `self.next` goes.
    fn target(
        &mut self,
        model: &SystemModel,
        component: &str,
        variable: std::fmt::Arguments<'_>,
        value: &Value,
    ) -> Result<Option<Target>, StepError> {
        use std::fmt::Write as _;
        self.buf.clear();
        let _ = self.buf.write_fmt(variable);
        let i = self.next;
        self.next += 1;
        if let Some((c, v, t)) = self.names.get(i) {
            if c == component && *v == self.buf {
                return Ok(*t);
            }
        }
        let target = match model.index(component) {
            Ok(ci) => model
                .init_target(ci, &self.buf, value)
                .map_err(|source| StepError {
                    component: component.to_string(),
                    source,
                })?
                .map(|vr| (ci, vr)),
            Err(_) => None,
        };
        self.names.truncate(i);
        self.names
            .push((component.to_string(), self.buf.clone(), target));
        Ok(target)
    }
}

/// One stage of a correction iteration ([`iterate`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Set the component's inputs from their connections, step it at the plant's clock.
    Step(usize),
    /// The algebraic loop ([`solve_loop`]).
    Loop,
    /// The controller, on its own clock.
    Controller,
}

/// The master's plan for a loaded system: the components of Fig. 7-1 by index, the loop,
/// and the slots the observer reads. Built once per run; shared by all workers.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Who plays which role, and the order of a correction iteration.
    pub sequence: Sequence,
    /// The sequence's steps by component index, in order.
    pub stages: Vec<Stage>,
    pub couch: usize,
    pub xray: usize,
    pub anatomy: usize,
    pub controller: usize,
    /// The loop members other than the anatomy (components with connections both to and
    /// from it: the membranes), in `.ssd` order.
    pub loop_members: Vec<usize>,
    /// Loop values sent from the anatomy to the members: (source slot, member).
    pub tear: Vec<(Slot, usize)>,
    pub settings: LoopSettings,
    /// When the loop counts as converged (default [`LoopStop::Predicted`]).
    pub loop_stop: LoopStop,
    /// Per ROI of Roi::ALL: the anatomy's true pose slots and the X-ray's measured pose and
    /// valid slots (None when a system lacks the ROI).
    pub true_pose: Vec<Option<[Slot; 6]>>,
    pub measured_pose: Vec<Option<[Slot; 6]>>,
    pub valid: Vec<Option<Slot>>,
    /// Force output of each loop member.
    pub forces: Vec<Slot>,
    /// Component name of each loop member (the names [`member_bindings`] binds).
    pub member_names: Vec<String>,
    /// The controller's `estimated_*` outputs (parameter estimation, Sec. 7-4), by name.
    pub estimates: Vec<(String, Slot)>,
    /// The controller's reference pose `reference_<roi>_<axis>` per ROI of Roi::ALL and axis
    /// (None where it has none).
    pub reference: [[Option<Slot>; 6]; 4],
    pub status: Option<Slot>,
    /// The anatomy's `stability_margin` output (None where it has none, e.g. a vendor's).
    pub stability_margin: Option<Slot>,
    /// Whether the controller has the Boolean input `new_fraction` (Sec. 7-4: one step
    /// between fractions updates its parameter estimate and restarts it at Eq. 7-38).
    pub has_new_fraction: bool,
    /// Whether the anatomy has the moment inputs `moment_x`, `moment_y`, `moment_z` (N m)
    /// of the fixation test.
    pub has_moment: bool,
    /// Whether the controller takes a planned reference: the Boolean parameter
    /// [`USE_PLANNED_REFERENCE`] and `planned_<roi>_<axis>` for every ROI of Roi::ALL and
    /// axis. Then the master plans each scenario ([`planned_reference`]); a controller
    /// without them (e.g. a vendor's) keeps its own reference poses.
    pub has_planned_reference: bool,
    /// Which optional bindings each component has (component index, variable).
    pub skipped: Vec<(String, String)>,
}

impl Plan {
    /// Finds the components of Fig. 7-1 and the loop in `model`, and adds the observer's
    /// probes to it (so call before making executions).
    pub fn new(model: &mut SystemModel, settings: LoopSettings) -> Result<Plan, LoadError> {
        let sequence = Sequence::of(&model.structure)?;
        let name = |r: Role| sequence.component(r).to_string();
        let (couch_name, xray_name, anatomy_name, controller_name) = (
            name(Role::Couch),
            name(Role::Imager),
            name(Role::Loop),
            name(Role::Controller),
        );
        let couch = model.index(&couch_name)?;
        let xray = model.index(&xray_name)?;
        let anatomy = model.index(&anatomy_name).map_err(|e| {
            match model
                .components
                .iter()
                .find(|c| c.name == crate::ssp_export::plant::PLANT)
            {
                // The plant variant of `cradle ssp export --plant`.
                Some(_) => LoadError::Unsupported {
                    component: crate::ssp_export::plant::PLANT.to_string(),
                    message: "this is the plant variant for masters that do not solve \
                              algebraic loops (Plant.fmu in place of the anatomy and its \
                              membranes); cradle's master runs the separate FMUs: give it the \
                              archive written without --plant, or the .ssd"
                        .to_string(),
                },
                None => e,
            }
        })?;
        let controller = model.index(&controller_name)?;
        // Every input is fed by a connection, bound in the .ssd or set by this master.
        let driven: Vec<(&str, &str)> = std::iter::once((controller_name.as_str(), NEW_FRACTION))
            .chain(MOMENT_INPUTS.iter().map(|m| (anatomy_name.as_str(), *m)))
            .collect();
        let unfed = ssp::unfed_inputs(
            &model.structure,
            |name| {
                let c = model.components.iter().find(|c| c.name == name)?;
                Some(c.fmu.model_description())
            },
            &driven,
        );
        if let Some(first) = unfed.first() {
            return Err(LoadError::Wiring {
                first: first.to_string(),
                count: unfed.len(),
            });
        }
        // The stages in order, by index; a component with a step is no loop member.
        let mut stepped = Vec::new();
        let mut stages = Vec::new();
        for step in &sequence.steps {
            let c = model.index(&step.component)?;
            stepped.push(c);
            stages.push(match step.role {
                Some(Role::Loop) => Stage::Loop,
                Some(Role::Controller) => Stage::Controller,
                Some(Role::Couch | Role::Imager) | None => Stage::Step(c),
            });
        }
        let (into, out_of) = model.neighbours(anatomy);
        let loop_members: Vec<usize> = (0..model.components.len())
            .filter(|c| into.contains(c) && out_of.contains(c) && !stepped.contains(c))
            .collect();
        // A declared sequence steps every component (a default one keeps a vendor's system
        // as it was).
        if sequence.declared {
            if let Some(c) = model
                .components
                .iter()
                .enumerate()
                .find(|(i, _)| !stepped.contains(i) && !loop_members.contains(i))
            {
                let a = model
                    .structure
                    .annotation(crate::sequence::ANNOTATION_TYPE)
                    .expect("declared");
                return Err(LoadError::Ssd(ssp::SsdError::Invalid {
                    file: model.structure.file.clone(),
                    line: a.line,
                    column: 1,
                    element: "ssc:Annotation".into(),
                    message: format!(
                        "component `{}` has no step in the sequence and is no member of the \
                         loop (connected both to and from `{anatomy_name}`); add a step for it",
                        c.1.name
                    ),
                }));
            }
        }
        let tear = model
            .links
            .iter()
            .filter(|l| l.from.component == anatomy && loop_members.contains(&l.to))
            .map(|l| (l.from, l.to))
            .collect();
        let pose = |model: &mut SystemModel,
                    comp: &str,
                    prefix: &str|
         -> Result<Option<[Slot; 6]>, LoadError> {
            let ci = model.index(comp)?;
            if !AXES
                .iter()
                .all(|a| model.has_variable(ci, &format!("{prefix}_{a}")))
            {
                return Ok(None);
            }
            let mut s = Vec::new();
            for a in AXES {
                s.push(model.probe(comp, &format!("{prefix}_{a}"))?);
            }
            Ok(Some(s.try_into().expect("six axes")))
        };
        let mut true_pose = Vec::new();
        let mut measured_pose = Vec::new();
        let mut valid = Vec::new();
        for roi in Roi::ALL {
            let r = roi.as_str();
            true_pose.push(pose(model, &anatomy_name, r)?);
            measured_pose.push(pose(model, &xray_name, &format!("measured_{r}"))?);
            let v = format!("valid_{r}");
            valid.push(if model.has_variable(xray, &v) {
                Some(model.probe(&xray_name, &v)?)
            } else {
                None
            });
        }
        let mut forces = Vec::new();
        let mut member_names = Vec::new();
        for &m in &loop_members {
            let name = model.components[m].name.clone();
            forces.push(model.probe(&name, "force")?);
            member_names.push(name);
        }
        let has_moment = MOMENT_INPUTS.iter().all(|v| model.has_variable(anatomy, v));
        let has_new_fraction = model.has_variable(controller, NEW_FRACTION);
        let has_planned_reference = model.has_variable(controller, USE_PLANNED_REFERENCE)
            && Roi::ALL.iter().all(|r| {
                AXES.iter()
                    .all(|a| model.has_variable(controller, &format!("planned_{}_{a}", r.as_str())))
            });
        let mut reference = [[None; 6]; 4];
        for (i, roi) in Roi::ALL.iter().enumerate() {
            for (a, axis) in AXES.iter().enumerate() {
                let name = format!("reference_{}_{axis}", roi.as_str());
                if model.has_variable(controller, &name) {
                    reference[i][a] = Some(model.probe(&controller_name, &name)?);
                }
            }
        }
        // The controller's parameter estimates (Sec. 7-4), read at the end of each fraction:
        // every output named `estimated_*`.
        let estimate_names: Vec<String> = model.components[controller]
            .fmu
            .model_description()
            .model_variables
            .iter()
            .filter(|v| {
                v.name.starts_with("estimated_") && v.causality == modeldesc::Causality::Output
            })
            .map(|v| v.name.clone())
            .collect();
        let mut estimates = Vec::new();
        for n in estimate_names {
            let slot = model.probe(&controller_name, &n)?;
            estimates.push((n, slot));
        }
        let status = if model.has_variable(controller, "status") {
            Some(model.probe(&controller_name, "status")?)
        } else {
            None
        };
        let stability_margin = if model.has_variable(anatomy, "stability_margin") {
            Some(model.probe(&anatomy_name, "stability_margin")?)
        } else {
            None
        };
        Ok(Plan {
            sequence,
            stages,
            couch,
            xray,
            anatomy,
            controller,
            loop_members,
            tear,
            settings,
            loop_stop: LoopStop::default(),
            true_pose,
            measured_pose,
            valid,
            forces,
            member_names,
            estimates,
            reference,
            status,
            stability_margin,
            has_moment,
            has_new_fraction,
            has_planned_reference,
            skipped: Vec::new(),
        })
    }

    /// Checks a scenario's bindings against the FMUs: a missing required variable is an
    /// error; missing optional ones are remembered in `skipped`.
    pub fn check_bindings(&mut self, model: &SystemModel, s: &Scenario) -> Result<(), LoadError> {
        self.skipped.clear();
        if s.fixation.is_some() {
            if !self.has_moment {
                return Err(LoadError::Unsupported {
                    component: self.sequence.component(Role::Loop).to_string(),
                    message: format!(
                        "the FMU lacks the moment inputs {}, which the fixation test (Table 7-4) sets",
                        MOMENT_INPUTS.join(", ")
                    ),
                });
            }
            if self.true_pose[Roi::Skull as usize].is_none() {
                return Err(LoadError::Unsupported {
                    component: self.sequence.component(Role::Loop).to_string(),
                    message: "the FMU has no skull pose, whose change under the moment is the fixation error".into(),
                });
            }
        }
        let mut all = bindings(s, 0, 0, &[0.0; 6]);
        all.extend(member_bindings(s, 0, &self.member_names));
        for (c, variable, _) in string_bindings(s) {
            // A String set by name at initialisation: only its presence is checked here.
            all.push(bind(c, variable, Value::Integer(0), true));
        }
        for mut b in all {
            b.component = self.sequence.rename(&b.component).to_string();
            let c = model.index(&b.component)?;
            if !model.has_variable(c, &b.variable) {
                if b.required {
                    return Err(LoadError::Unsupported {
                        component: b.component.to_string(),
                        message: format!(
                            "the FMU has no variable `{}`, which the master sets from the scenario",
                            b.variable
                        ),
                    });
                }
                self.skipped.push((b.component.clone(), b.variable.clone()));
            }
        }
        Ok(())
    }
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

/// The reference parameters this master sets at the start of every trial of `s` (the same
/// in each: the planning step uses trial 0's seed and no body offset, and the controller's
/// own reference is its nominal model's), as bindings for a master that does not set them
/// (`cradle ssp export`'s parameter sets): the X-ray's registration reference
/// `reference_<roi>_<axis>`, with a planned reference the controller's
/// [`USE_PLANNED_REFERENCE`] and `planned_<roi>_<axis>`, and the controller's initial command
/// as the start values of the loop members' inputs it feeds (their pistons: what this master
/// propagates into them at the first step). Starts trial 0 as [`check_start`] does.
pub fn reference_bindings(
    model: &SystemModel,
    plan: &Plan,
    s: &Scenario,
) -> Result<Vec<Binding>, String> {
    let mut ex = Execution::new(model).map_err(|e| error_chain(&e))?;
    let mut scratch = Scratch::default();
    let seed = s.trial_seed(0);
    let offsets = draw_body_offsets(seed, &s.body_offset_sd, s.fractions);
    let started = start_fraction(&mut ex, plan, &mut scratch, s, seed, 0, &offsets[0]);
    // The controller's initial command into the loop members (their piston inputs), which
    // this master propagates at the first step: read before the instances are freed.
    let mut out = Vec::new();
    if started.is_ok() {
        let controller = &model.components[plan.controller].name;
        for k in &model.structure.connections {
            let (Some(from), Some(to)) = (&k.start_element, &k.end_element) else {
                continue;
            };
            if from != controller || !plan.member_names.contains(to) {
                continue;
            }
            let value = ex
                .instance(plan.controller)
                .get_real(&k.start_connector)
                .map_err(|e| format!("{controller}.{}: {e}", k.start_connector))?;
            out.push(bind(
                to.clone(),
                k.end_connector.clone(),
                Value::Real(value),
                true,
            ));
        }
    }
    scratch.release(&mut ex, plan);
    started.map_err(|e| error_chain(&e))?;
    let has = |c: usize, v: &str| model.has_variable(c, v);
    let planned = scratch.reference_source == Some(ReferenceSource::Planned);
    let (controller, xray) = (
        &model.components[plan.controller].name,
        &model.components[plan.xray].name,
    );
    if planned {
        out.push(bind(
            controller,
            USE_PLANNED_REFERENCE,
            Value::Boolean(true),
            true,
        ));
    }
    for (i, roi) in Roi::ALL.iter().enumerate() {
        for (a, axis) in AXES.iter().enumerate() {
            let value = Value::Real(scratch.reference[i][a]);
            let name = format!("planned_{}_{axis}", roi.as_str());
            if planned && has(plan.controller, &name) {
                out.push(bind(controller, name, value.clone(), true));
            }
            let name = format!("reference_{}_{axis}", roi.as_str());
            if has(plan.xray, &name) {
                out.push(bind(xray, name, value, true));
            }
        }
    }
    Ok(out)
}

/// Fills `scratch.inits` with what the scenario sets in each component for trial seed
/// `seed`, fraction `fraction`, body offset `offset` (resolved once, see [`Resolved`]).
#[allow(clippy::too_many_arguments)]
fn fill_inits(
    model: &SystemModel,
    plan: &Plan,
    scratch: &mut Scratch,
    s: &Scenario,
    seed: u64,
    fraction: u32,
    offset: &[f64; 6],
) -> Result<(), StepError> {
    let Scratch {
        resolved, inits, ..
    } = scratch;
    inits.resize_with(model.components.len(), InitValues::default);
    inits.iter_mut().for_each(InitValues::clear);
    resolved.begin(model);
    let mut failure = None;
    let mut add = |c: &str, v: std::fmt::Arguments<'_>, value: Value, _required: bool| {
        if failure.is_some() {
            return;
        }
        match resolved.target(model, plan.sequence.rename(c), v, &value) {
            Ok(Some((ci, vr))) => inits[ci].push(vr, &value),
            Ok(None) => {}
            Err(e) => failure = Some(e),
        }
    };
    visit_bindings(s, seed, fraction, offset, &mut add);
    visit_member_bindings(s, seed, &plan.member_names, &mut add);
    for (c, variable, value) in string_bindings(s) {
        if let Ok(ci) = model.index(plan.sequence.rename(c)) {
            inits[ci].strings.push((variable, value));
        }
    }
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// The couch parameters the planning step sets to zero (no execution error), if the couch
/// has them.
pub const PLANNING_COUCH_ZERO: [&str; 2] = ["sigma_rotation", "sigma_translation"];

/// The planned reference of scenario `s`: the pose of each ROI of Roi::ALL (zero for a ROI
/// the scenario does not measure) of the scenario's patient lying in the device at the
/// controller's reference configuration, as the planning CT of this patient shows it (thesis
/// Sec. 7-5-1 step 1, Algorithm 1: "generating a reference configuration with a
/// corresponding reference pose"; the reference pose is the patient's, not the controller's
/// nominal model's, which differ when the patient does, e.g. Eq. 7-40's longer neck).
///
/// Computed as one iteration's first half on the worker's own instances: the controller is
/// initialised with the scenario's fraction-0 bindings and its initial outputs (the Eq. 7-38
/// input, couch command 0) are the reference configuration; the plant (couch, anatomy,
/// membranes) is initialised with the fraction-0 bindings but a zero body offset and a
/// couch without execution error ([`PLANNING_COUCH_ZERO`], when the couch has them); the
/// controller's outputs go to the couch, which steps, and the anatomy-membrane loop is solved
/// as in [`iterate`]; the anatomy's ROI poses are the planned reference. The bindings are
/// those of trial 0's seed, but nothing random reaches the poses (the X-ray is not used, the
/// membranes' force noise is only on `measured_force`), so the result does not depend on the
/// trial, and every worker computes the same bits. Remembered per worker ([`Scratch`]) for
/// the scenario; every instance is re-initialised by the trial afterwards.
pub fn planned_reference(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    s: &Scenario,
) -> Result<[[f64; 6]; 4], TrialFailure> {
    let model = ex.model;
    let id = model as *const SystemModel as usize;
    let seed = s.trial_seed(0);
    let zero = [0.0; 6];
    // The planning bindings are those of trial 0's seed, fraction 0 and a zero body offset:
    // a function of the system and the scenario row alone, so those are the cache's key
    // (compared, not formatted: this runs at the start of every trial).
    if let Some((m, k, poses)) = &scratch.planned {
        if *m == id && **k == *s {
            return Ok(*poses);
        }
    }
    scratch.release(ex, plan);
    fill_inits(model, plan, scratch, s, seed, 0, &zero)?;
    for name in PLANNING_COUCH_ZERO {
        let value = Value::Real(0.0);
        let target = model
            .init_target(plan.couch, name, &value)
            .map_err(|source| StepError {
                component: model.components[plan.couch].name.clone(),
                source,
            })?;
        if let Some(vr) = target {
            scratch.inits[plan.couch].push(vr, &value);
        }
    }
    ex.initialise_with(plan.controller, &scratch.inits[plan.controller])?;
    let plant: Vec<usize> = [plan.couch, plan.anatomy]
        .into_iter()
        .chain(plan.loop_members.iter().copied())
        .collect();
    for &c in &plant {
        ex.initialise_with(c, &scratch.inits[c])?;
    }
    ex.propagate_into(plan.couch)?;
    ex.step(plan.couch, 0, STEP)?;
    solve_loop(ex, plan, scratch, 0)?;
    let mut poses = [[0.0; 6]; 4];
    for (i, roi) in Roi::ALL.iter().enumerate() {
        if !s.rois.contains(roi) {
            continue;
        }
        let Some(slots) = &plan.true_pose[i] else {
            continue;
        };
        poses[i] = pose_of(ex, slots);
        if !poses[i].iter().all(|v| v.is_finite()) {
            return Err(TrialFailure::Loop(format!(
                "the anatomy's {} pose at the reference configuration is not finite: {:?}",
                roi.as_str(),
                poses[i]
            )));
        }
    }
    scratch.release(ex, plan);
    scratch.planned = Some((id, Box::new(s.clone()), poses));
    Ok(poses)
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
/// those parameters (a vendor's) keeps today's behaviour: its own `reference_<roi>_<axis>`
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_what_a_run_cannot_do_without_is_a_required_binding() {
        // fmus/couch/README.md and fmus/xray/README.md make every parameter of a drop-in
        // optional. Required: the body offset (the trial's patient) and, when the scenario
        // asks for noise-free registration, the X-ray's noise parameters.
        let table = "name,seed,trials,iterations,measurement_noise,couch_error\n\
                     a,1,1,1,false,false\nb,1,1,1,true,true\n";
        let all = crate::scenario::parse(table, std::path::Path::new("t.csv")).unwrap();
        let required = |s: &Scenario| -> Vec<String> {
            bindings(s, 1, 0, &[0.0; 6])
                .into_iter()
                .filter(|b| b.required)
                .map(|b| format!("{}.{}", b.component, b.variable))
                .collect()
        };
        let offsets: Vec<String> = AXES
            .iter()
            .map(|a| format!("anatomy.body_offset_{a}"))
            .collect();
        let mut quiet = vec![
            "xray.sigma_rotation".to_string(),
            "xray.sigma_translation".into(),
        ];
        quiet.extend(offsets.clone());
        assert_eq!(required(&all[0]), quiet);
        assert_eq!(required(&all[1]), offsets);
        // couch_error = false asks the couch for sigma_* = 0, optionally.
        let couch: Vec<(String, bool)> = bindings(&all[0], 1, 0, &[0.0; 6])
            .into_iter()
            .filter(|b| b.component == COUCH)
            .map(|b| (b.variable, b.required))
            .collect();
        assert_eq!(
            couch,
            [
                ("seed", false),
                ("sigma_rotation", false),
                ("sigma_translation", false)
            ]
            .map(|(v, r)| (v.to_string(), r))
        );
    }

    #[test]
    fn component_seeds_are_non_negative_and_distinct() {
        // fmi2Integer seeds must be >= 0 for the couch/X-ray (their seed is cast via u32);
        // 31 bits guarantee it. Distinct salts give distinct streams (checked on 1000 seeds).
        for t in 0..1000u64 {
            let a = component_seed(t, COUCH_SALT);
            let b = component_seed(t, XRAY_SALT);
            assert!(a >= 0 && b >= 0);
            assert_ne!(a, b);
        }
    }

    #[test]
    fn body_offsets_have_the_scenario_covariance() {
        // Eq. (7-39): sample SD of 20000 draws within 3 % of the requested SD, zero SD gives 0.
        let sd = [0.0, 0.0, 0.01745, 0.002236, 0.002236, 0.0];
        let n = 20000;
        let draws: Vec<[f64; 6]> = (0..n)
            .flat_map(|t| draw_body_offsets(crate::scenario::trial_seed(7, t), &sd, 1))
            .collect();
        for a in 0..6 {
            let mean = draws.iter().map(|d| d[a]).sum::<f64>() / n as f64;
            let var = draws.iter().map(|d| (d[a] - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            if sd[a] == 0.0 {
                assert_eq!(var, 0.0);
            } else {
                assert!(
                    (var.sqrt() / sd[a] - 1.0).abs() < 0.03,
                    "axis {a}: {}",
                    var.sqrt()
                );
                // Standard error of the mean is sd/sqrt(n) ~ 0.7 % of sd; allow 4 of them.
                assert!(
                    mean.abs() < 4.0 * sd[a] / (n as f64).sqrt(),
                    "axis {a} mean {mean}"
                );
            }
        }
    }

    #[test]
    fn chacha20_stream_matches_rand_chacha_reference() {
        // rand_chacha 0.3's ChaCha20Rng::from_seed([0; 32]) first u32 outputs are the RFC 7539
        // section 2.3.2-style zero-key block: 0xade0b876, 0x903df1a0 (RFC 7539 A.1 test vector 1,
        // first two words of the keystream, little-endian). An independent check that the
        // generator is ChaCha with 20 rounds, which master.py re-implements.
        let mut rng = ChaCha20Rng::from_seed([0u8; 32]);
        assert_eq!(rng.next_u32(), 0xade0_b876);
        assert_eq!(rng.next_u32(), 0x903d_f1a0);
    }
}
