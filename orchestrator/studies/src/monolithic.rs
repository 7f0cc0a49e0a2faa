//! The master algorithm of [`master::algorithm`] with the models linked directly in one
//! process: no FMI, no `.ssd`, no algebraic loop across a boundary. It exists to check the
//! co-simulation against (`tests/monolithic.rs`) and to bench it against
//! (`benches/monolithic.rs`: issue 6, co-simulated <= 1.3x monolithic).
//!
//! One trial here is the co-simulated trial of [`master::algorithm::run_trial`] on
//! `scenarios/system.ssd`: the same scenario row, trial seed ([`Scenario::trial_seed`]), body
//! offsets ([`draw_body_offsets`]), component seeds ([`component_seed`]), bindings
//! ([`master::algorithm::bindings`]), iteration order (controller -> couch -> anatomy and
//! membranes -> X-ray -> controller, Fig. 7-1) and records. The components are the physics
//! libraries each FMU wraps, called the way its FMU face calls them:
//!
//! * couch: [`couch::Couch`] as `fmus/couch/fmu` (initialised with command 0, which the master
//!   does not propagate before initialisation: achieved pose 0; seed `seed as u32`);
//! * X-ray: [`xray::XRay`] as `fmus/xray/fmu` (ROI mask = scenario ROIs, zero sigma when the
//!   scenario has no measurement noise, registration references from the planned reference
//!   poses; a failed registration reads pose 0 and valid false);
//! * anatomy + eight membranes: the [`patient`] crate's monolithic equilibrium (anatomy with the
//!   Table 5-7 membranes on the no-slip tables, as `Membrane.fmu` with `model` = 1). The
//!   co-simulation's loop converges to this equilibrium (to its 1e-12 m tolerance in the
//!   compressions); the solve ([`Patient::solve_from`]) starts from the last equilibrium and,
//!   if it fails, from the placed head, as `fmus/anatomy/fmu` does (which minimises the
//!   potential of its per-try springs; both end at a stationary point of the same potential).
//!   ROI outputs `p^b + c(q)` for the ROIs of the mask, 0 for the others; compressions
//!   `max(x, 0)`; forces of the membranes at those compressions;
//!   no relief valve (Sec. 5-4-4): the membranes keep their nominal air charge, as
//!   `Membrane.fmu` with `relief_valve = false`; a row's `relief_valve` is not mirrored;
//! * force sensors: each membrane's `measured_force` (what `system.ssd` feeds the controller)
//!   is its force plus `v_F ~ N(0, sd^2)` as `Membrane.fmu` draws it: ChaCha8 seeded with the
//!   membrane's `seed` ([`component_seed`] with salt [`MEMBRANE_SALT`] + i), its own stream, one
//!   standard normal at initialisation and one after each step; `sd` is [`force_noise_sd`];
//! * controller: the [`controller`] library on the [`patient`] nominal model, as
//!   `fmus/controller/fmu/src/lib.rs` runs it. One definition with the FMU, in
//!   [`controller::face`]: the parameters' defaults and the settings they make
//!   ([`controller::face::Tuning`], here with the master's bindings), the ROI order, the
//!   remembered equilibrium and the patient's exact output Jacobian of the pose sum
//!   ([`controller::face::Remembered`]), the roll-back on a model failure (status 6), the
//!   output safety net (non-finite keeps the previous output, pistons clamped to [0, 1]) and
//!   the status numbering, and the start-up ([`controller::face::start`] on the patient: the
//!   reference solve of Eq. (7-38), the initial outputs, the planned reference poses as `r`,
//!   from the master's planning step, [`master::algorithm::planned_reference`], here
//!   [`System::planned_reference`]). As in the FMU, the force model is asked at the body
//!   offset the controller linearises at, and the correction is linearised with the patient's
//!   input-only `equilibrium_for_correction_near`. The `new_fraction` step (parameter estimation between fractions) is not mirrored: the
//!   controller is initialised at the first fraction only. Its `kill_switch` input is not
//!   connected in `system.ssd`, so it is always false here.
//!
//! [`Variant`] switches the couch's execution error off, for diagnosis. The ROI poses are in
//! the room frame, `p^c + p^b + c(q)` (Eq. 7-3), as `Anatomy.fmu` outputs them and as the
//! controller's output model predicts them.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use anatomy::actuator::{Actuator as Slot, ActuatorLaw, COUNT};
use anatomy::contact::ContactKind;
use anatomy::lower_neck::roi_output;
use anatomy::pose::compose;
use anatomy::Coordinates;
use controller::face::{self, Tuning};
use controller::{Controller, Observation, Pistons, Pose, Settings};
use membrane::{table_file, Contact, MechanicsTables, TableSpec};
use nalgebra::Vector3;
use patient::nominal::Nominal;
use patient::{Configuration, ContactSettings, MembraneModel, Membranes, Parameters, Patient};

use master::algorithm::{
    component_seed, draw_body_offsets, force_noise_sd, plain_bindings, CONTROLLER, COUCH_SALT,
    MEMBRANE_SALT, XRAY_SALT,
};
use master::execution::Value;
use master::observer::{IterationRecord, RoiRecord, TrialOutcome, TrialRecord};
use master::scenario::{ContactLaw, Roi, Scenario, StopRule};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// The no-slip tables' file in both FMUs' resources (one definition, in the membrane crate).
pub use membrane::table_file::NO_SLIP_TABLES;

/// Controller status of a nominal-model failure (`Controller.fmu`'s, [`controller::face`]).
pub use controller::face::STATUS_MODEL_FAILURE;

/// Why a monolithic trial stopped early (the co-simulation's fmi2Error / fmi2Discard).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Failure {
    #[error("component `{component}`: {message}")]
    Component {
        component: &'static str,
        message: String,
    },
    #[error("reading the membrane tables: {0}")]
    Tables(String),
    /// The controller released the patient ([`master::algorithm::Released`]).
    #[error(transparent)]
    Released(#[from] master::algorithm::Released),
}

fn fail(component: &'static str) -> impl Fn(String) -> Failure {
    move |message| Failure::Component { component, message }
}

/// Departures from the co-simulated system, for diagnosis. `Default` is the co-simulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Variant {
    /// No couch execution error (sigma 0). False (the co-simulation): Table 3-1's 0.05 deg /
    /// 0.1 mm, which the master never switches off.
    pub exact_couch: bool,
}

/// What every trial shares: the membrane tables of the plant and of the nominal model.
#[derive(Debug, Clone)]
pub struct Models {
    /// No-slip tables of the plant's membranes (`Membrane.fmu`'s resources).
    pub plant_tables: Arc<MechanicsTables>,
    /// No-slip tables of the controller's nominal model (`Controller.fmu`'s resources).
    pub nominal_tables: Arc<MechanicsTables>,
    pub variant: Variant,
    /// Applied to the controller's settings after the FMU defaults and the scenario's
    /// bindings, for diagnosis (e.g. the step check off); `None` (the co-simulation) leaves
    /// them.
    pub controller_settings: Option<fn(&mut Settings)>,
    /// For diagnosis: the controller's force model (`NominalModel::forces_at`, its contacts)
    /// at the plant's true body offset instead of the body offset the controller linearises
    /// at, its estimate (what `Controller.fmu` does; `false`, the co-simulation).
    pub force_model_at_true_body: bool,
    /// Patients already built, per tables (by address) and back of the head:
    /// `Patient::new` builds the back's ray-cast hierarchy (about 28 ms with the thesis'
    /// back), and a trial starts from a copy (`Patient::with_parameters`: the same patient as
    /// `Patient::new` with those parameters; a pure function of its inputs, so sharing it
    /// changes no result).
    /// Per tables (address), back of the head and surface file (path, RAS axes).
    #[allow(clippy::type_complexity)]
    prototypes: Arc<Mutex<Vec<(usize, patient::BackShape, Option<(PathBuf, bool)>, Patient)>>>,
}

impl Models {
    /// The patient with `parameters` on the membranes of `tables` (the plant's or the
    /// nominal model's), on the patient's own `surface` if given (the plant), from a
    /// prototype per tables, back of the head and surface.
    fn patient(
        &self,
        tables: &Arc<MechanicsTables>,
        parameters: Parameters,
        surface: Option<&master::scenario::Surface>,
    ) -> Result<Patient, String> {
        let key = Arc::as_ptr(tables) as usize;
        let own = surface.map(|f| (f.path.clone(), f.ras));
        let proto = {
            let mut cache = self
                .prototypes
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            match cache
                .iter()
                .find(|(k, b, f, _)| *k == key && *b == parameters.back && *f == own)
            {
                Some((_, _, _, p)) => p.clone(),
                None => {
                    let membranes = Membranes::table_5_7(&MembraneModel::Physical(tables.clone()))
                        .map_err(|e| format!("membranes: {e}"))?;
                    let p = Patient::new(
                        membranes,
                        Parameters {
                            back: parameters.back,
                            ..Parameters::default()
                        },
                    )
                    .map_err(|e| e.to_string())?;
                    let p = match surface {
                        Some(f) => p.with_surface(crate::surface::mesh(f)?),
                        None => p,
                    };
                    cache.push((key, parameters.back, own, p.clone()));
                    p
                }
            }
        };
        proto.with_parameters(parameters).map_err(|e| e.to_string())
    }

    /// Both models on the same tables.
    pub fn new(tables: Arc<MechanicsTables>) -> Models {
        Models {
            plant_tables: tables.clone(),
            nominal_tables: tables,
            variant: Variant::default(),
            controller_settings: None,
            force_model_at_true_body: false,
            prototypes: Arc::default(),
        }
    }

    /// The tables generated on the membrane crate's default grid, as `fmu-pack` writes them
    /// into the FMUs' resources (a few seconds).
    pub fn generate() -> Result<Models, Failure> {
        let t = MechanicsTables::generate(Contact::NoSlip, &TableSpec::default())
            .map_err(|e| Failure::Tables(e.to_string()))?;
        Ok(Models::new(Arc::new(t)))
    }

    /// The plant's tables from a packed `Membrane.fmu`, the nominal model's from a packed
    /// `Controller.fmu`: exactly what the co-simulated system uses.
    pub fn from_fmus(membrane_fmu: &Path, controller_fmu: &Path) -> Result<Models, Failure> {
        Ok(Models {
            plant_tables: Arc::new(tables_in_fmu(membrane_fmu)?),
            nominal_tables: Arc::new(tables_in_fmu(controller_fmu)?),
            variant: Variant::default(),
            controller_settings: None,
            force_model_at_true_body: false,
            prototypes: Arc::default(),
        })
    }
}

/// The bytes of `resources/membrane-noslip.tables` inside a packed FMU.
pub fn table_bytes_in_fmu(fmu: &Path) -> Result<Vec<u8>, Failure> {
    let err = |e: &dyn std::fmt::Display| Failure::Tables(format!("{}: {e}", fmu.display()));
    let file = std::fs::File::open(fmu).map_err(|e| err(&e))?;
    let mut zip = zip::ZipArchive::new(file).map_err(|e| err(&e))?;
    let mut entry = zip
        .by_name(&format!("resources/{NO_SLIP_TABLES}"))
        .map_err(|e| err(&e))?;
    let mut bytes = Vec::new();
    entry.read_to_end(&mut bytes).map_err(|e| err(&e))?;
    Ok(bytes)
}

/// The membranes' no-slip tables packed in an FMU ([`table_bytes_in_fmu`]).
pub fn tables_in_fmu(fmu: &Path) -> Result<MechanicsTables, Failure> {
    let bytes = table_bytes_in_fmu(fmu)?;
    table_file::read_tables(&bytes[..])
        .map_err(|e| Failure::Tables(format!("{}: {e}", fmu.display())))
}

// --- the controller, as Controller.fmu ---------------------------------------------------------

/// The controller's parameters: `Controller.fmu`'s defaults ([`Tuning::defaults`] and the
/// other constants of [`controller::face`]: the FMU declares its start values from them),
/// with the values the master binds from the scenario (`force_correction`, `observer`,
/// `f_min`, `f_max`, `aligned_*`, `hold_when_aligned`, `require_observability`, `use_<roi>`; the FMU has no
/// `seed`, `measurement_noise` or `force_noise_sd`, and `parameter_estimation` acts only at
/// the `new_fraction` step, which is not mirrored).
#[derive(Debug, Clone)]
struct ControllerConfig {
    rois: Vec<usize>,
    settings: Settings,
    neck_length_scale: f64,
    head_mass: f64,
    exact_output_jacobian: bool,
}

impl ControllerConfig {
    fn of(s: &Scenario) -> ControllerConfig {
        let uses = Roi::ALL.map(|r| s.rois.contains(&r));
        let rois: Vec<usize> = (0..4).filter(|&i| uses[i]).collect();
        // The FMU's defaults and its settings builder (one definition), with the master's
        // bindings.
        let mut tuning = Tuning::defaults(rois.len());
        for (component, variable, value) in plain_bindings(s) {
            if component != CONTROLLER {
                continue;
            }
            match (variable, value) {
                ("force_correction", Value::Boolean(v)) => tuning.options.force_correction = v,
                ("observer", Value::Boolean(v)) => tuning.options.observer = v,
                ("f_min", Value::Real(v)) => tuning.f_min = v,
                ("f_max", Value::Real(v)) => tuning.f_max = v,
                ("aligned_rotation", Value::Real(v)) => tuning.aligned.rotation = v,
                ("aligned_translation", Value::Real(v)) => tuning.aligned.translation = v,
                ("hold_when_aligned", Value::Boolean(v)) => tuning.hold_when_aligned = v,
                // The nominal model's contact law and placement: ControllerUnit::initialise.
                (
                    "contact"
                    | "friction_coefficient"
                    | "tangential_stiffness_scale"
                    | "placement"
                    | "back",
                    _,
                ) => {}
                // Not mirrored (see above).
                ("parameter_estimation" | "measurement_noise", _) => {}
                (v, value) => {
                    panic!("the monolithic runner does not mirror controller.{v} = {value:?}")
                }
            }
        }
        // One ROI is not observable (Sec. 7-2-2); the master waives the test then.
        tuning.require_observability = s.rois.len() > 1;
        ControllerConfig {
            rois,
            settings: tuning.settings(),
            neck_length_scale: face::NECK_LENGTH_SCALE,
            head_mass: Parameters::default().head_mass,
            exact_output_jacobian: face::EXACT_OUTPUT_JACOBIAN,
        }
    }
}

/// The FMU's nominal model of one iteration, [`face::Remembered`] on the patient (its last
/// equilibrium remembered, the patient's exact `C_k`, the patient's input-only linearisation
/// for the correction, as `Controller.fmu`), with one departure for diagnosis
/// ([`Models::force_model_at_true_body`]): the force model at `force_body`.
struct Memo<'a> {
    remembered: face::Remembered<'a, Nominal>,
    /// The body offset of the force model, in place of the one the controller asks at.
    force_body: Option<Pose>,
}

impl<'a> Memo<'a> {
    fn new(patient: &'a Nominal, exact_jacobian: bool) -> Self {
        Memo {
            remembered: face::Remembered::new(patient, exact_jacobian),
            force_body: None,
        }
    }
}

impl controller::NominalModel for Memo<'_> {
    fn rois(&self) -> &[controller::Roi] {
        self.remembered.rois()
    }
    fn output(&self, x: &controller::State, u: &controller::Input) -> nalgebra::DVector<f64> {
        self.remembered.output(x, u)
    }
    fn kinematic_jacobians(&self, q: &controller::Joints) -> Vec<nalgebra::Matrix6x5<f64>> {
        self.remembered.kinematic_jacobians(q)
    }
    fn output_jacobian(
        &self,
        x: &controller::State,
        u: &controller::Input,
    ) -> nalgebra::DMatrix<f64> {
        self.remembered.output_jacobian(x, u)
    }
    fn equilibrium(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
    ) -> Result<controller::Equilibrium, controller::ModelError> {
        self.remembered.equilibrium(couch, body, pistons)
    }
    fn equilibrium_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &controller::Joints,
    ) -> Result<controller::Equilibrium, controller::ModelError> {
        self.remembered
            .equilibrium_near(couch, body, pistons, start)
    }
    fn equilibrium_for_correction_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &controller::Joints,
    ) -> Result<controller::Equilibrium, controller::ModelError> {
        self.remembered
            .equilibrium_for_correction_near(couch, body, pistons, start)
    }
    fn equilibrium_point_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &controller::Joints,
    ) -> Result<controller::Joints, controller::ModelError> {
        self.remembered
            .equilibrium_point_near(couch, body, pistons, start)
    }
    fn forces(
        &self,
        q: &controller::Joints,
        pistons: &Pistons,
    ) -> Result<controller::Forces, controller::ModelError> {
        self.remembered.forces(q, pistons)
    }
    fn forces_at(
        &self,
        body: &Pose,
        q: &controller::Joints,
        pistons: &Pistons,
    ) -> Result<controller::Forces, controller::ModelError> {
        self.remembered
            .forces_at(self.force_body.as_ref().unwrap_or(body), q, pistons)
    }
}

/// The controller and its outputs (`Controller.fmu`'s `Core` and output variables).
#[derive(Debug, Clone)]
struct ControllerUnit {
    config: ControllerConfig,
    /// The nominal model (the patient with fast, remembered configurations).
    nominal: Nominal,
    controller: Controller,
    couch_command: [f64; 6],
    pistons: [f64; COUNT],
    status: i32,
    /// Reference poses of all four ROIs (body, c5, c2, skull).
    reference: [[f64; 6]; 4],
    /// What the last [`ControllerUnit::step`] returned (for diagnosis: step scale, QP, status).
    last: Option<Result<controller::StepOutput, String>>,
}

impl ControllerUnit {
    /// `exit_initialization`: nominal model, reference input (Eq. 7-38), controller there;
    /// with `planned` (`use_planned_reference` and `planned_<roi>_<axis>`), `r` is the
    /// planned poses of the ROIs in use instead of the nominal model's own.
    fn initialise(
        models: &Models,
        s: &Scenario,
        planned: Option<&[[f64; 6]; 4]>,
    ) -> Result<ControllerUnit, Failure> {
        let f = fail("controller");
        let mut config = ControllerConfig::of(s);
        if let Some(adjust) = models.controller_settings {
            adjust(&mut config.settings);
        }
        let parameters = Parameters {
            neck_length_scale: config.neck_length_scale,
            head_mass: config.head_mass,
            back: back_shape(s),
            ..Parameters::default()
        };
        let mut patient = models
            .patient(&models.nominal_tables, parameters, None)
            .map_err(|e| f(format!("nominal model: {e}")))?;
        patient.contact = contact_settings(s);
        patient.placement.cc = cc_placement(s);
        let started = face::start(
            patient,
            face::StartUp {
                rois: &config.rois,
                settings: config.settings.clone(),
                exact_output_jacobian: config.exact_output_jacobian,
                planned,
                reference_output: None,
            },
        )
        .map_err(|e| match e {
            face::StartError::Reference(e) => f(format!("reference input (Eq. 7-38): {e}")),
            face::StartError::Controller(e) => f(format!("controller: {e}")),
        })?;
        let mut unit = ControllerUnit {
            config,
            nominal: started.nominal,
            controller: started.controller,
            couch_command: [0.0; 6],
            pistons: [0.0; COUNT],
            status: 0,
            reference: started.reference_poses,
            last: None,
        };
        unit.set_outputs(&started.input, face::STATUS_INITIALIZED);
        Ok(unit)
    }

    /// `do_step`: one correction iteration; on a nominal-model failure the controller is
    /// rolled back and the command held (status 6).
    fn step(&mut self, obs: &Observation, true_body: Option<&Pose>) {
        let u = *self.controller.input();
        let mut model = Memo::new(&self.nominal, self.config.exact_output_jacobian);
        model.force_body = true_body.copied();
        let (command, status) = match face::step_or_roll_back(&mut self.controller, &model, obs) {
            Ok(out) => {
                let r = (out.command, face::status_code(out.status));
                self.last = Some(Ok(out));
                r
            }
            Err(e) => {
                self.last = Some(Err(e.to_string()));
                (u, STATUS_MODEL_FAILURE)
            }
        };
        self.set_outputs(&command, status);
    }

    /// The FMU's output safety net ([`face::safe_command`]): a non-finite value keeps the
    /// previous output, pistons in [0, 1] (the kill switch is not connected, so never pressed).
    fn set_outputs(&mut self, command: &controller::Input, status: i32) {
        let previous = controller::input(
            &Pose::from(self.couch_command),
            &Pistons::from(self.pistons),
        );
        let command = face::safe_command(&previous, command);
        self.couch_command = controller::couch_command_of(&command).into();
        self.pistons = controller::pistons_of(&command).into();
        self.status = status;
    }
}

// --- the plant: anatomy + membranes, as Anatomy.fmu + 8 Membrane.fmu at the loop's fixed point -

/// The scenario's contact law as the patient crate takes it (the Anatomy and Controller
/// FMUs' `contact`, `friction_coefficient`, `tangential_stiffness_scale`).
pub(crate) fn contact_settings(s: &Scenario) -> ContactSettings {
    ContactSettings {
        kind: match s.contact.law {
            ContactLaw::Point => ContactKind::Point,
            ContactLaw::Stuck => ContactKind::Stuck,
        },
        friction: s.contact.friction,
        stiffness_scale: s.contact.stiffness_scale,
    }
}

/// The scenario's back of the head (the FMUs' `back`).
pub(crate) fn back_shape(s: &Scenario) -> patient::BackShape {
    if s.anatomy.thesis_back {
        patient::BackShape::Thesis
    } else {
        patient::BackShape::Generated
    }
}

/// The scenario's head placement (the FMUs' `placement`).
pub(crate) fn cc_placement(s: &Scenario) -> patient::CcPlacement {
    if s.anatomy.cc_free {
        patient::CcPlacement::Free
    } else {
        patient::CcPlacement::Weighted
    }
}

/// The patient in the device for one fraction.
#[derive(Debug, Clone)]
struct Plant {
    patient: Patient,
    cfg: Configuration,
    /// The last equilibrium (start of the next solve).
    q: Coordinates,
    /// Anchors of the stuck patches (body frame), as Anatomy.fmu keeps them: where the
    /// membranes touched the placed head, then moved by the return mapping after each step.
    anchors: [Vector3<f64>; COUNT],
    /// ROIs output (the Anatomy FMU's `rois` mask), order of [`Roi::ALL`].
    mask: [bool; 4],
    /// ROI poses (order of [`Roi::ALL`]; 0 for a ROI not in the mask).
    rois: [[f64; 6]; 4],
    /// The membranes' forces at the compressions `max(x, 0)`.
    forces: [f64; COUNT],
    /// The last equilibrium's stability margin (Anatomy.fmu's `stability_margin`).
    stability_margin: f64,
}

impl Plant {
    fn initialise(
        models: &Models,
        s: &Scenario,
        fraction: u32,
        offset: &[f64; 6],
    ) -> Result<Plant, Failure> {
        let f = fail("anatomy");
        let parameters = Parameters {
            neck_length_scale: s.patient.neck_length_scale,
            head_mass: s.patient.head_mass_at(fraction),
            back: back_shape(s),
            ..Parameters::default()
        };
        let mut patient = models
            .patient(&models.plant_tables, parameters, s.surface.as_ref())
            .map_err(&f)?;
        patient.contact = contact_settings(s);
        patient.placement.cc = cc_placement(s);
        let body = Pose::from_column_slice(offset);
        let cfg = patient.configure(&body).map_err(|e| {
            f(format!(
                "no feasible placement/contact for this body offset: {e}"
            ))
        })?;
        let mask = Roi::ALL.map(|r| s.rois.contains(&r));
        Ok(Plant {
            q: cfg.placed,
            anchors: patient.patches_at(&cfg).anchors,
            patient,
            cfg,
            mask,
            rois: [[0.0; 6]; 4],
            forces: [0.0; COUNT],
            stability_margin: 0.0,
        })
    }

    /// The equilibrium at couch pose `couch` and pistons `pistons`; its outputs.
    fn step(&mut self, couch: &Pose, pistons: &[f64; COUNT]) -> Result<(), Failure> {
        let f = fail("anatomy");
        let u = Pistons::from_column_slice(pistons);
        let zero = Vector3::zeros();
        let p = &self.patient;
        let (sol, anchors) = match p.contact.kind {
            ContactKind::Point => p
                .solve_from(&self.cfg, couch, &u, &zero, &self.q)
                .or_else(|_| p.solve_from(&self.cfg, couch, &u, &zero, &self.cfg.placed))
                .map(|s| (s, self.anchors)),
            ContactKind::Stuck => {
                // As Anatomy.fmu: the patches stuck where the last step left them, the solve
                // from the last equilibrium, else from the placed head; then the return mapping.
                let law = p.law(&u).map_err(|e| f(e.to_string()))?;
                p.solve_stuck(&self.cfg, couch, &law, &zero, &self.q, &self.anchors)
                    .or_else(|_| {
                        p.solve_stuck(
                            &self.cfg,
                            couch,
                            &law,
                            &zero,
                            &self.cfg.placed,
                            &self.anchors,
                        )
                    })
                    .map(|s| (s.solution, s.anchors))
            }
        }
        .map_err(|e| f(format!("equilibrium: {e}")))?;
        let q = sol.equilibrium.q;
        let law = p.law(&u).map_err(|e| f(e.to_string()))?;
        let state = p.model.forward(&q);
        let mut x = [0.0; COUNT];
        let mut forces = [0.0; COUNT];
        for (i, a) in Slot::ALL.into_iter().enumerate() {
            let c = sol.contact().normal(
                &state,
                &self.cfg.geometry[i],
                law.free_deflection(a),
                law.sphere_curvature(a),
            );
            x[i] = c.compression.max(0.0);
            forces[i] = law.force(a, x[i]);
            if !forces[i].is_finite() {
                return Err(Failure::Component {
                    component: "membrane",
                    message: format!(
                        "actuator {} at compression {} m: outside the membrane's range",
                        a.name(),
                        x[i]
                    ),
                });
            }
        }
        // Eq. (7-3): the ROI in the room, carried by the couch and the body, which lies in
        // the device at its seat plus the body offset (`Patient::seated`, as Anatomy.fmu).
        let base = compose(couch, &p.seated(&self.cfg.body_offset));
        let mut rois = [[0.0; 6]; 4];
        for (i, roi) in anatomy::Roi::ALL.into_iter().enumerate() {
            if !self.mask[i] {
                continue;
            }
            let c = roi_output(&p.model, &p.lower, &q, roi)
                .map_err(|e| f(format!("ROI {}: {e}", roi.name())))?;
            let pose = compose(&base, &c.pose);
            rois[i] = std::array::from_fn(|a| pose[a]);
        }
        self.q = q;
        self.anchors = anchors;
        self.forces = forces;
        self.rois = rois;
        self.stability_margin = sol.equilibrium.stability_margin();
        Ok(())
    }
}

// --- the system ---------------------------------------------------------------------------------

/// ChaCha stream of `Membrane.fmu`'s force-noise generator ("membrane").
const FORCE_NOISE_STREAM: u64 = 0x6d65_6d62_7261_6e65;

/// A membrane's force sensor as `Membrane.fmu` has it: `measured_force = force + noise`, one
/// sample per communication point (the first drawn at initialisation).
#[derive(Debug, Clone)]
struct ForceSensor {
    sd: f64,
    rng: ChaCha8Rng,
    noise: f64,
}

impl ForceSensor {
    fn new(sd: f64, seed: i32) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(u64::from(seed as u32));
        rng.set_stream(FORCE_NOISE_STREAM);
        let mut s = ForceSensor {
            sd,
            rng,
            noise: 0.0,
        };
        s.draw();
        s
    }

    /// One standard normal per call, whatever `sd`.
    fn draw(&mut self) {
        let z: f64 = self.rng.sample(StandardNormal);
        self.noise = self.sd * z;
    }
}

/// The X-ray's outputs after a measurement.
#[derive(Debug, Clone, Copy, Default)]
struct Measured {
    poses: [[f64; 6]; 4],
    valid: [bool; 4],
}

/// One worker's system: the components of Fig. 7-1 linked directly. `Clone` copies the whole
/// state (random generators included), so an iteration can be repeated from a saved state.
#[derive(Debug, Clone)]
pub struct System<'m> {
    models: &'m Models,
    controller: Option<ControllerUnit>,
    couch: Option<couch::Couch>,
    xray: Option<xray::XRay>,
    plant: Option<Plant>,
    sensors: Vec<ForceSensor>,
    couch_pose: [f64; 6],
    measured: Measured,
    /// Wall time of the four parts of the last [`System::iterate`] (couch, anatomy and
    /// membranes, X-ray, controller), s: where an iteration's time goes.
    pub last_timing: [f64; 4],
    /// The planned reference of the last scenario planned ([`System::planned_reference`]),
    /// with what it was planned from (the planning bindings, formatted).
    planned: Option<(String, [[f64; 6]; 4])>,
}

fn not_initialised(component: &'static str) -> Failure {
    Failure::Component {
        component,
        message: "step before initialisation".into(),
    }
}

impl<'m> System<'m> {
    pub fn new(models: &'m Models) -> System<'m> {
        System {
            models,
            controller: None,
            couch: None,
            xray: None,
            plant: None,
            sensors: Vec::new(),
            couch_pose: [0.0; 6],
            measured: Measured::default(),
            last_timing: [0.0; 4],
            planned: None,
        }
    }

    /// The planned reference of scenario `s`, as [`master::algorithm::planned_reference`]:
    /// the controller initialised on the scenario (its Eq. 7-38 input, couch command 0), the
    /// couch without execution error executing that command, the plant with the fraction-0
    /// patient and a zero body offset at its equilibrium under that input; its ROI poses
    /// (zero for a ROI the scenario does not measure). Remembered for the scenario.
    pub fn planned_reference(&mut self, s: &Scenario) -> Result<[[f64; 6]; 4], Failure> {
        let seed = s.trial_seed(0);
        let zero = [0.0; 6];
        let key = format!("{:?}", master::algorithm::bindings(s, seed, 0, &zero));
        if let Some((k, p)) = &self.planned {
            if *k == key {
                return Ok(*p);
            }
        }
        let ctl = ControllerUnit::initialise(self.models, s, None)?;
        let cs = couch::CouchSettings {
            sigma: Pose::zeros(),
            ..Default::default()
        };
        let mut c = couch::Couch::new(cs, u64::from(component_seed(seed, COUCH_SALT) as u32))
            .map_err(|e| fail("couch")(e.to_string()))?;
        let e = c
            .execute(&Pose::from_column_slice(&ctl.couch_command))
            .map_err(|e| fail("couch")(e.to_string()))?;
        let mut plant = Plant::initialise(self.models, s, 0, &zero)?;
        plant.step(&e.achieved, &ctl.pistons)?;
        self.planned = Some((key, plant.rois));
        Ok(plant.rois)
    }

    /// The reference pose of each ROI of [`Roi::ALL`] (zero of the errors).
    pub fn reference(&self) -> [[f64; 6]; 4] {
        self.controller
            .as_ref()
            .map_or([[0.0; 6]; 4], |c| c.reference)
    }

    /// The couch command and pistons the controller outputs now (`u^c`, `u^m`).
    pub fn command(&self) -> Option<([f64; 6], [f64; COUNT])> {
        self.controller
            .as_ref()
            .map(|c| (c.couch_command, c.pistons))
    }

    /// What the controller's last step returned (`Err`: the nominal-model failure that made it
    /// hold the command, status 6), for diagnosis.
    pub fn last_step(&self) -> Option<&Result<controller::StepOutput, String>> {
        self.controller.as_ref().and_then(|c| c.last.as_ref())
    }

    /// The controller's nominal model (the patient crate, with the body offset of its last
    /// estimate), for diagnosis.
    pub fn nominal(&self) -> Option<&Nominal> {
        self.controller.as_ref().map(|c| &c.nominal)
    }

    /// The true ROI poses of the plant now (room frame, order of [`Roi::ALL`]) and its `q`.
    pub fn plant_state(&self) -> Option<([[f64; 6]; 4], [f64; 5])> {
        self.plant
            .as_ref()
            .map(|p| (p.rois, std::array::from_fn(|i| p.q[i])))
    }

    /// As [`master::algorithm::start_fraction`]: every component (re-)initialised, the
    /// controller only at the first fraction.
    pub fn start_fraction(
        &mut self,
        s: &Scenario,
        seed: u64,
        fraction: u32,
        offset: &[f64; 6],
    ) -> Result<(), Failure> {
        if fraction == 0 {
            // The co-simulation's planning step (Controller.fmu has use_planned_reference).
            let planned = self.planned_reference(s)?;
            self.controller = Some(ControllerUnit::initialise(self.models, s, Some(&planned))?);
        }
        let reference = self.reference();
        // Couch: Couch.fmu's parameters are its defaults; initialised with command 0.
        let mut cs = couch::CouchSettings::default();
        // The scenario's couch_error = false sets the co-simulation's sigma_* to 0 as well.
        if self.models.variant.exact_couch || !s.couch_error {
            cs.sigma = Pose::zeros();
        }
        let couch_seed = component_seed(seed, COUCH_SALT);
        let c = couch::Couch::new(cs, u64::from(couch_seed as u32))
            .map_err(|e| fail("couch")(e.to_string()))?;
        let limited = c
            .limit(&Pose::zeros())
            .map_err(|e| fail("couch")(e.to_string()))?;
        self.couch_pose = std::array::from_fn(|a| limited.pose[a]);
        self.couch = Some(c);
        // X-ray.
        let mut xs = xray::XRaySettings::default();
        if !s.measurement_noise {
            xs.sigma = Pose::zeros();
        }
        for (i, roi) in Roi::ALL.iter().enumerate() {
            xs.rois[i] = xray::RoiSettings {
                enabled: s.rois.contains(roi),
                dropout: 0.0,
                reference: Vector3::new(reference[i][3], reference[i][4], reference[i][5]),
            };
        }
        let xray_seed = component_seed(seed, XRAY_SALT);
        self.xray = Some(
            xray::XRay::new(xs, u64::from(xray_seed as u32))
                .map_err(|e| fail("xray")(e.to_string()))?,
        );
        self.measured = Measured::default();
        // Anatomy and membranes, with the membranes' force sensors.
        self.plant = Some(Plant::initialise(self.models, s, fraction, offset)?);
        let sd = force_noise_sd(s);
        self.sensors = (0..COUNT as u64)
            .map(|i| ForceSensor::new(sd, component_seed(seed, MEMBRANE_SALT + i)))
            .collect();
        Ok(())
    }

    /// One correction iteration, step `k` (Fig. 7-1): controller -> couch -> anatomy and
    /// membranes -> X-ray -> controller. Returns the equilibrium solver's accepted steps.
    pub fn iterate(&mut self, _k: u64) -> Result<u32, Failure> {
        let t0 = std::time::Instant::now();
        let ctl = self
            .controller
            .as_mut()
            .ok_or(not_initialised("controller"))?;
        // 1. controller -> couch.
        let couch = self.couch.as_mut().ok_or(not_initialised("couch"))?;
        let e = couch
            .execute(&Pose::from_column_slice(&ctl.couch_command))
            .map_err(|e| fail("couch")(e.to_string()))?;
        self.couch_pose = std::array::from_fn(|a| e.achieved[a]);
        let t1 = std::time::Instant::now();
        // 2. anatomy and membranes (the loop's fixed point).
        let plant = self.plant.as_mut().ok_or(not_initialised("anatomy"))?;
        plant.step(&e.achieved, &ctl.pistons)?;
        for sensor in &mut self.sensors {
            sensor.draw(); // the membranes' step: the sample of the new communication point
        }
        let iterations = 1;
        let t2 = std::time::Instant::now();
        // 3. anatomy -> X-ray.
        let xr = self.xray.as_mut().ok_or(not_initialised("xray"))?;
        let truth: [xray::Pose; 4] =
            std::array::from_fn(|i| xray::Pose::from_column_slice(&plant.rois[i]));
        let m = xr
            .measure(&truth)
            .map_err(|e| fail("xray")(e.to_string()))?;
        for (i, reg) in m.rois.iter().enumerate() {
            let p = reg.pose().unwrap_or_else(xray::Pose::zeros);
            self.measured.poses[i] = std::array::from_fn(|a| p[a]);
            self.measured.valid[i] = reg.is_valid();
        }
        let t3 = std::time::Instant::now();
        // 4. X-ray, membranes, couch -> controller.
        let rois = &ctl.config.rois;
        let obs = Observation {
            poses: rois
                .iter()
                .map(|&i| Pose::from_column_slice(&self.measured.poses[i]))
                .collect(),
            valid: rois.iter().map(|&i| self.measured.valid[i]).collect(),
            forces: Pistons::from_iterator(
                (0..COUNT).map(|i| plant.forces[i] + self.sensors[i].noise),
            ),
            couch_pose: Pose::from_column_slice(&self.couch_pose),
            kill: false,
        };
        let true_body = self
            .models
            .force_model_at_true_body
            .then_some(&plant.cfg.body_offset);
        ctl.step(&obs, true_body);
        let t4 = std::time::Instant::now();
        self.last_timing = [t1 - t0, t2 - t1, t3 - t2, t4 - t3].map(|d| d.as_secs_f64());
        Ok(iterations)
    }

    /// The record of the iteration just done (as the co-simulation's observer).
    fn observe(
        &self,
        s: &Scenario,
        fraction: u32,
        iteration: u32,
        loop_iterations: u32,
    ) -> IterationRecord {
        let reference = self.reference();
        let plant = self.plant.as_ref().expect("initialised");
        let mut rois = Vec::new();
        for (i, roi) in Roi::ALL.iter().enumerate() {
            if !s.rois.contains(roi) {
                continue;
            }
            let rel = |p: &[f64; 6]| std::array::from_fn::<f64, 6, _>(|a| p[a] - reference[i][a]);
            rois.push(RoiRecord {
                roi: *roi,
                truth: rel(&plant.rois[i]),
                measured: rel(&self.measured.poses[i]),
                valid: self.measured.valid[i],
            });
        }
        IterationRecord {
            fraction,
            iteration,
            rois,
            forces: plant.forces.to_vec(),
            loop_iterations,
            status: self.controller.as_ref().map(|c| i64::from(c.status)),
            stability_margin: Some(plant.stability_margin),
        }
    }
}

/// Trial `trial` (0-based) of scenario `s`, as [`master::algorithm::run_trial`].
pub fn run_trial(models: &Models, s: &Scenario, trial: u32) -> TrialRecord {
    run_trial_with_commands(models, s, trial).0
}

/// The controller's commands after one iteration: couch `u^c` and pistons `u^m`.
pub type Commands = ([f64; 6], [f64; COUNT]);

/// The commands the controller gave after each iteration of a trial (`u^c`, `u^m`), with the
/// trial's record: for comparisons of the commands themselves.
pub fn run_trial_with_commands(
    models: &Models,
    s: &Scenario,
    trial: u32,
) -> (TrialRecord, Vec<Commands>) {
    let seed = s.trial_seed(u64::from(trial));
    let offsets = draw_body_offsets(seed, &s.body_offset_sd, s.fractions);
    let mut record = TrialRecord {
        trial,
        seed,
        body_offsets: offsets.clone(),
        iterations: Vec::new(),
        outcome: TrialOutcome::Ok,
    };
    let mut commands = Vec::new();
    let mut sys = System::new(models);
    let mut k: u64 = 0;
    let r = (|| -> Result<(), Failure> {
        for (fraction, offset) in offsets.iter().enumerate() {
            let fraction = fraction as u32;
            sys.start_fraction(s, seed, fraction, offset)?;
            for iteration in 0..s.iterations {
                let n = sys.iterate(k)?;
                let it = sys.observe(s, fraction, iteration, n);
                let aligned = it.rois.iter().all(|r| r.measured_within(s));
                let released = it.status == Some(master::algorithm::status_code::RELEASED);
                record.iterations.push(it);
                commands.push(sys.command().expect("initialised"));
                k += 1;
                if released {
                    // As the co-simulation's master (run_fraction): the alignment ends.
                    return Err(master::algorithm::Released { iteration }.into());
                }
                if s.stop_rule == StopRule::Aligned && aligned {
                    break;
                }
            }
        }
        Ok(())
    })();
    if let Err(e) = r {
        record.outcome = TrialOutcome::Failed(e.to_string());
    }
    (record, commands)
}
