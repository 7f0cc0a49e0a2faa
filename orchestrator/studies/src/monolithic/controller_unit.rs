//! The controller as `Controller.fmu` runs it: its parameters from the scenario
//! ([`ControllerConfig`]), its nominal model ([`Memo`]) and the unit with its outputs
//! ([`ControllerUnit`]).

use anatomy::actuator::COUNT;
use controller::face::{self, Tuning};
use controller::{Controller, Observation, Pistons, Pose, Settings};
use patient::nominal::Nominal;
use patient::Parameters;

use master::algorithm::{plain_bindings, CONTROLLER};
use master::execution::Value;
use master::scenario::{Roi, Scenario};

use super::models::Models;
use super::plant::{back_shape, cc_placement, contact_settings};
use super::{fail, Failure, STATUS_MODEL_FAILURE};

/// The controller's parameters: `Controller.fmu`'s defaults ([`Tuning::defaults`] and the
/// other constants of [`controller::face`]: the FMU declares its start values from them),
/// with the values the master binds from the scenario (`force_correction`, `observer`,
/// `f_min`, `f_max`, `aligned_*`, `hold_when_aligned`, `require_observability`, `use_<roi>`; the FMU has no
/// `seed`, `measurement_noise` or `force_noise_sd`, and `parameter_estimation` acts only at
/// the `new_fraction` step, which is not mirrored).
#[derive(Debug, Clone)]
pub(super) struct ControllerConfig {
    pub(super) rois: Vec<usize>,
    pub(super) settings: Settings,
    pub(super) neck_length_scale: f64,
    pub(super) head_mass: f64,
    pub(super) exact_output_jacobian: bool,
}

impl ControllerConfig {
    pub(super) fn of(s: &Scenario) -> ControllerConfig {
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
pub(super) struct Memo<'a> {
    pub(super) remembered: face::Remembered<'a, Nominal>,
    /// The body offset of the force model, in place of the one the controller asks at.
    pub(super) force_body: Option<Pose>,
}

impl<'a> Memo<'a> {
    pub(super) fn new(patient: &'a Nominal, exact_jacobian: bool) -> Self {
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
pub(super) struct ControllerUnit {
    pub(super) config: ControllerConfig,
    /// The nominal model (the patient with fast, remembered configurations).
    pub(super) nominal: Nominal,
    pub(super) controller: Controller,
    pub(super) couch_command: [f64; 6],
    pub(super) pistons: [f64; COUNT],
    pub(super) status: i32,
    /// Reference poses of all four ROIs (body, c5, c2, skull).
    pub(super) reference: [[f64; 6]; 4],
    /// What the last [`ControllerUnit::step`] returned (for diagnosis: step scale, QP, status).
    pub(super) last: Option<Result<controller::StepOutput, String>>,
}

impl ControllerUnit {
    /// `exit_initialization`: nominal model, reference input (Eq. 7-38), controller there;
    /// with `planned` (`use_planned_reference` and `planned_<roi>_<axis>`), `r` is the
    /// planned poses of the ROIs in use instead of the nominal model's own.
    pub(super) fn initialise(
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
    pub(super) fn step(&mut self, obs: &Observation, true_body: Option<&Pose>) {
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
    pub(super) fn set_outputs(&mut self, command: &controller::Input, status: i32) {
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
