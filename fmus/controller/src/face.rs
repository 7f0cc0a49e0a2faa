//! What the Controller FMU does around [`Controller`] besides FMI, in plain Rust, so that the
//! FMU (`fmus/controller/fmu`) and `cradle`'s monolithic runner run one definition of it: the
//! tuning ([`Tuning`]), the ROI order, the start-up ([`start`], Section 7-5-1 step 1), one
//! iteration and the `status` numbering. The nominal model is not here.
//!
//! Data flow: parameters -> [`Tuning::settings`] -> [`start`] (-> [`Controller::new`]); per
//! iteration [`MeasurementLatency::hold`], [`step_or_roll_back`] on a fresh [`Remembered`]
//! model -> [`safe_command`] -> outputs, with [`status_code`] of its status or
//! [`STATUS_MODEL_FAILURE`]. Each item: `docs/controller-fmu.md`.

use std::cell::RefCell;

use nalgebra::{DMatrix, DVector, Matrix6x5, SMatrix, Vector6};
use serde::{Deserialize, Serialize};

use crate::model::{block_output_jacobian, Equilibrium, Forces, ModelError};
use crate::params::{deg, mm, pose_covariance};
use crate::safety::Limits;
use crate::{
    Controller, ControllerError, Input, Joints, NominalModel, Observation, Options, Pistons, Pose,
    Roi, Settings, State, Status, StepOutput, ACTUATORS, STATE_DIM,
};

/// The ROIs in the X-ray's order (body, c5, c2, skull), also the order of the nominal model's
/// output blocks; indices into it select the ROIs in use.
pub const ROIS: [Roi; 4] = [Roi::Body, Roi::C5, Roi::C2, Roi::Skull];

/// Default relative weight `w` of each ROI in Eq. (7-22) (thesis: all equal).
pub const ROI_WEIGHT: f64 = 1.0;

/// Default neck length scale `s` of the nominal patient (Section 7-4; 1 = the thesis' median
/// male, Eq. 7-40).
pub const NECK_LENGTH_SCALE: f64 = 1.0;

/// Default form of `C_k = dg/dx` (Eq. 7-5): the nominal model's exact derivative of the pose
/// sum of Eq. (7-3) (`true`), not the block form `[I I J]`.
pub const EXACT_OUTPUT_JACOBIAN: bool = true;

/// `status` value: initialised, no iteration yet (outputs: the Eq. 7-38 reference input).
pub const STATUS_INITIALIZED: i32 = 0;
/// `status` value of a nominal-model failure: the controller rolled back, the command held
/// and a repeat measurement asked for.
pub const STATUS_MODEL_FAILURE: i32 = 6;
/// `status` value of a refused initialisation (fmi2ExitInitializationMode returned fmi2Error:
/// a parameter, or no nominal model or Eq. 7-38 reference input for them), set before the call
/// returns so that a master can read why.
pub const STATUS_REFUSED: i32 = 7;

/// The `status` value of a library [`Status`]: 1 aligned, 2 correcting, 3 repeat
/// measurement, 4 saturated, 5 released (0 and 6: [`STATUS_INITIALIZED`],
/// [`STATUS_MODEL_FAILURE`]).
pub fn status_code(s: Status) -> i32 {
    match s {
        Status::Aligned => 1,
        Status::Correcting => 2,
        Status::RepeatMeasurement => 3,
        Status::Saturated => 4,
        Status::Released => 5,
    }
}

/// A value for rotations (rad) and one for translations (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RotationTranslation {
    pub rotation: f64,
    pub translation: f64,
}

/// Process noise `Q` of Eq. (7-33) as standard deviations per block of the state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProcessNoise {
    /// `Q_couch`: rotations (rad), translations (m).
    pub couch: RotationTranslation,
    /// `Q_body`: rotations (rad), translations (m).
    pub body: RotationTranslation,
    /// `Q_device`: the two prismatic neck joints, m.
    pub device_translation: f64,
    /// `Q_device`: the three revolute neck joints, rad.
    pub device_rotation: f64,
}

/// The controller's parameters as the Controller FMU takes them (SI units): standard
/// deviations and limits from which [`Tuning::settings`] builds the library's [`Settings`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tuning {
    /// Force correction (Table 7-1) and observer (Section 7-3-3).
    pub options: Options,
    /// Minimum clamping force `F_min`, N.
    pub f_min: f64,
    /// Maximum clamping force `F_max`, N (side actuators, see [`Settings::f_max`]).
    pub f_max: f64,
    /// Regularisation weight `lambda` of Table 7-1.
    pub lambda: f64,
    /// Penalty weight `sigma` of Table 7-1.
    pub sigma: f64,
    /// Tracking weight `L_0` (Eq. 7-22) read as standard deviations.
    pub weight_sigma: RotationTranslation,
    /// Relative weight `w` of each ROI in use (Eq. 7-22), in output order.
    pub roi_weights: Vec<f64>,
    /// Process noise `Q` (Eq. 7-33).
    pub q: ProcessNoise,
    /// Measurement noise `R_X-ray` (Eq. 7-34) per ROI.
    pub r: RotationTranslation,
    /// Prior of the body offset estimate (the `p^b` block of `P_0`; couch and device as `Q`).
    pub prior: RotationTranslation,
    /// Per-iteration couch step limit.
    pub couch_step: RotationTranslation,
    /// Per-iteration piston step limit, fraction of the stroke.
    pub piston_step: f64,
    /// Aligned when every registered ROI's 3D rotation and translation errors are below these.
    pub aligned: RotationTranslation,
    /// Hold the command when aligned (the stop heuristic; false: Algorithm 1's correction at
    /// every iteration), [`crate::Settings::hold_when_aligned`].
    pub hold_when_aligned: bool,
    /// Ask for a repeat when the registered ROIs are not observable (Eq. 7-10).
    pub require_observability: bool,
}

impl Tuning {
    /// The defaults (the Controller FMU's start values, and through [`Settings::thesis`] the
    /// library's) for `n_rois` ROIs, each of weight [`ROI_WEIGHT`]:
    /// `F_min` 15 N (Sections 7-3-2, 5-4-2), `F_max` 40 N (no thesis value), `lambda` 0.1 and
    /// `sigma` 100 (Table 7-1 notes 1, 2), `L_0` 0.4 deg / 0.7 mm (Eq. 7-22), `Q` 0.05 deg /
    /// 0.1 mm for couch and body, 1 mm / 0.5 deg for the neck joints (Eq. 7-33), `R_X-ray`
    /// 0.3 deg / 0.4 mm (Eq. 7-34), body-offset prior 1 deg / sqrt(5) mm (Eq. 7-39's rz and
    /// tx, ty, used for all three axes), step limits 2 deg / 10 mm and 0.25 stroke (no thesis
    /// values), aligned below 1.1 deg / 1.9 mm (Table 3-1, App. B-3), observability required.
    pub fn defaults(n_rois: usize) -> Tuning {
        Tuning {
            options: Options::default(),
            f_min: 15.0,
            f_max: 40.0,
            lambda: 0.1,
            sigma: 100.0,
            weight_sigma: RotationTranslation {
                rotation: deg(0.4),
                translation: mm(0.7),
            },
            roi_weights: vec![ROI_WEIGHT; n_rois],
            q: ProcessNoise {
                couch: RotationTranslation {
                    rotation: deg(0.05),
                    translation: mm(0.1),
                },
                body: RotationTranslation {
                    rotation: deg(0.05),
                    translation: mm(0.1),
                },
                device_translation: mm(1.0),
                device_rotation: deg(0.5),
            },
            r: RotationTranslation {
                rotation: deg(0.3),
                translation: mm(0.4),
            },
            prior: RotationTranslation {
                rotation: deg(1.0),
                translation: mm(5f64.sqrt()),
            },
            couch_step: RotationTranslation {
                rotation: deg(2.0),
                translation: mm(10.0),
            },
            piston_step: 0.25,
            aligned: RotationTranslation {
                rotation: deg(1.1),
                translation: mm(1.9),
            },
            hold_when_aligned: true,
            require_observability: true,
        }
    }

    /// The library's settings for the ROIs of [`Tuning::roi_weights`]: `Q` (Eq. 7-33) and
    /// `R_X-ray` (Eq. 7-34) from the sigmas, `P_0` as `Q` with the body-offset block from
    /// [`Tuning::prior`]. What no tuning parameter sets: singular-value tolerance 1e-9
    /// (Eqs. 7-10, 7-26), Tikhonov weight 1e-3, the step check on with tolerance 0.5 and at most
    /// 6 halvings, force tolerance 1e-6 N (no thesis values). [`Settings::thesis`] is this of
    /// [`Tuning::defaults`].
    pub fn settings(&self) -> Settings {
        let qn = &self.q;
        let mut q = SMatrix::<f64, STATE_DIM, STATE_DIM>::zeros();
        q.fixed_view_mut::<6, 6>(0, 0)
            .copy_from(&pose_covariance(qn.couch.rotation, qn.couch.translation));
        q.fixed_view_mut::<6, 6>(6, 6)
            .copy_from(&pose_covariance(qn.body.rotation, qn.body.translation));
        for i in 0..2 {
            q[(12 + i, 12 + i)] = qn.device_translation * qn.device_translation;
        }
        for i in 2..5 {
            q[(12 + i, 12 + i)] = qn.device_rotation * qn.device_rotation;
        }
        let mut p0 = q;
        p0.fixed_view_mut::<6, 6>(6, 6).copy_from(&pose_covariance(
            self.prior.rotation,
            self.prior.translation,
        ));
        let (cr, ct) = (self.couch_step.rotation, self.couch_step.translation);
        Settings {
            options: self.options,
            f_min: self.f_min,
            f_max: self.f_max,
            lambda: self.lambda,
            sigma: self.sigma,
            weight_sigma_rotation: self.weight_sigma.rotation,
            weight_sigma_translation: self.weight_sigma.translation,
            roi_weights: self.roi_weights.clone(),
            q,
            r_xray: pose_covariance(self.r.rotation, self.r.translation),
            p0,
            rank_tol: 1e-9,
            tikhonov: 1e-3,
            aligned_rotation: self.aligned.rotation,
            aligned_translation: self.aligned.translation,
            hold_when_aligned: self.hold_when_aligned,
            require_observability: self.require_observability,
            step_check: true,
            linearity_tolerance: 0.5,
            max_step_halvings: 6,
            limits: Limits {
                max_couch_step: Vector6::new(cr, cr, cr, ct, ct, ct),
                max_piston_step: self.piston_step,
                force_tolerance: 1e-6,
            },
        }
    }
}

/// What [`start`] asks of the nominal model beyond [`NominalModel`]: which ROIs to answer for,
/// the clamping-force bounds of its reference solve, the reference solve of Eq. (7-38) itself
/// and the form the controller iterates on. The patient crate implements it for its patient.
pub trait StartModel: NominalModel + Clone {
    /// The model the controller iterates on (the patient with its configurations remembered).
    type Iterated: NominalModel;
    /// Why the reference solve failed.
    type Error;
    /// Answer for `rois` (output blocks in this order).
    fn set_rois(&mut self, rois: Vec<Roi>);
    /// The bounds `F_min`, `F_max` (N) of the reference solve (Eq. 7-38, Table 7-1).
    fn set_force_bounds(&mut self, f_min: f64, f_max: f64);
    /// The reference configuration and its equilibrium input (Eq. 7-38).
    fn reference_input(&self) -> Result<ReferenceInput, Self::Error>;
    /// The model to iterate on.
    fn iterated(self) -> Self::Iterated;
}

/// The nominal model's reference configuration and its equilibrium input (Eq. 7-38).
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceInput {
    /// `u0^m`.
    pub input: Pistons,
    /// The joints `q0` of the reference configuration.
    pub q: Joints,
    /// Forces at `(q0, u0)`, N.
    pub forces: Pistons,
    /// `||grad Pi(q0, u0)||_inf` of the solve (N, N m).
    pub residual: f64,
}

/// What the controller is started with besides its nominal model.
#[derive(Debug, Clone)]
pub struct StartUp<'a> {
    /// Indices into [`ROIS`] of the ROIs in use, in output order.
    pub rois: &'a [usize],
    pub settings: Settings,
    /// `C_k` by the model's own output Jacobian ([`Remembered::new`]).
    pub exact_output_jacobian: bool,
    /// The planned poses of all four ROIs (`use_planned_reference`), which replace the
    /// model's as `r` (Eq. 7-22) and as the reference poses.
    pub planned: Option<&'a [[f64; 6]; 4]>,
    /// `r` itself, kept from an earlier start (fixed at treatment planning); `None`: the
    /// planned poses, or the model's own at its reference configuration.
    pub reference_output: Option<DVector<f64>>,
}

/// The started controller and what it was started at.
#[derive(Debug, Clone)]
pub struct Started<N> {
    /// The nominal model to iterate on.
    pub nominal: N,
    pub controller: Controller,
    pub reference: ReferenceInput,
    /// The initial command `u0 = [0, u0^m]`: couch command 0 and the reference input.
    pub input: Input,
    /// `r` of Eq. (7-22), the ROIs in use.
    pub reference_output: DVector<f64>,
    /// The reference poses of all four ROIs ([`ROIS`] order), used or not.
    pub reference_poses: [[f64; 6]; 4],
}

/// Why [`start`] failed.
#[derive(Debug, Clone, PartialEq)]
pub enum StartError<E> {
    /// The nominal model's reference solve (Eq. 7-38).
    Reference(E),
    /// [`Controller::new`].
    Controller(ControllerError),
}

/// The start-up of Section 7-5-1 step 1 (the FMU's `exit_initialization`): the nominal model
/// answering for the ROIs in use, its reference input (Eq. 7-38) under `F_min` and `F_max`
/// (the controller's safety bound holds from the start: Fig. 7-8 case 3, with `F_min > F_max`
/// the side forces end at `F_max`), `r` (Eq. 7-22) and the controller started at
/// `u0 = [0, u0^m]`, `x0 = [0, 0, q0]`.
pub fn start<M: StartModel>(
    mut model: M,
    s: StartUp<'_>,
) -> Result<Started<M::Iterated>, StartError<M::Error>> {
    model.set_rois(s.rois.iter().map(|&i| ROIS[i]).collect());
    model.set_force_bounds(s.settings.f_min, s.settings.f_max);
    let reference = model.reference_input().map_err(StartError::Reference)?;
    let u0 = crate::input(&Pose::zeros(), &reference.input);
    let x0 = crate::state(&Pose::zeros(), &Pose::zeros(), &reference.q);
    let y_ref = s.reference_output.unwrap_or_else(|| match s.planned {
        Some(p) => DVector::from_iterator(6 * s.rois.len(), s.rois.iter().flat_map(|&i| p[i])),
        None => model.output(&x0, &u0),
    });
    let reference_poses: [[f64; 6]; 4] = match s.planned {
        Some(p) => *p,
        None => {
            let mut all = model.clone();
            all.set_rois(ROIS.to_vec());
            let y_all = all.output(&x0, &u0);
            std::array::from_fn(|i| std::array::from_fn(|c| y_all[6 * i + c]))
        }
    };
    let nominal = model.iterated();
    let remembered = Remembered::new(&nominal, s.exact_output_jacobian);
    let controller = Controller::new(&remembered, s.settings, y_ref.clone(), u0)
        .map_err(StartError::Controller)?;
    Ok(Started {
        nominal,
        controller,
        reference,
        input: u0,
        reference_output: y_ref,
        reference_poses,
    })
}

/// Default `measurement_latency`: 1, cradle's master (controller, couch, plant, X-ray in turn
/// within a step, so the next registration sees the command executed): no hold.
pub const MEASUREMENT_LATENCY: u32 = 1;

/// `measurement_latency`, communication steps `n >= 1` from a command to the first
/// registration that sees it executed, and the hold it makes: after a correction the command
/// is held for `n - 1` iterations (status 3, a new registration asked for), so that the
/// registrations of a patient that has not moved yet are not taken for its answer; the kill
/// switch is never held back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MeasurementLatency {
    steps: u32,
    waiting: u32,
}

impl Default for MeasurementLatency {
    fn default() -> Self {
        MeasurementLatency {
            steps: MEASUREMENT_LATENCY,
            waiting: 0,
        }
    }
}

impl MeasurementLatency {
    /// A latency of `steps` communication steps; `None` below 1.
    pub fn new(steps: u32) -> Option<Self> {
        (steps >= 1).then_some(MeasurementLatency { steps, waiting: 0 })
    }

    /// The latency, communication steps.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Iterations left to hold the last correction.
    pub fn waiting(&self) -> u32 {
        self.waiting
    }

    /// At the start of an iteration: whether it holds the command (one iteration fewer left
    /// then); never with the kill switch.
    pub fn hold(&mut self, kill: bool) -> bool {
        if self.waiting > 0 && !kill {
            self.waiting -= 1;
            true
        } else {
            false
        }
    }

    /// After an iteration that stepped the controller: hold the next `n - 1` iterations if it
    /// changed the command (not under the kill switch), none otherwise.
    pub fn stepped(&mut self, command_changed: bool, kill: bool) {
        self.waiting = if command_changed && !kill {
            self.steps - 1
        } else {
            0
        };
    }

    /// A new fraction: nothing to wait for.
    pub fn clear(&mut self) {
        self.waiting = 0;
    }
}

/// The nominal model `M` with its last equilibrium remembered, for one iteration (make a new
/// one per [`Controller::step`]).
///
/// A repeated question at the same arguments, bit for bit (e.g. `Linearisation::at` after the
/// EKF's prediction), is answered from memory; with all Jacobians a call costs ~45 us
/// (geometric) to ~100 us (no-slip) of CPU time on the patient model (`cargo bench -p
/// controller-fmu`). The model is pure ([`NominalModel`]'s contract), so the remembered result
/// is the one a second call would return, bit for bit. Every other method is `M`'s.
pub struct Remembered<'a, M: ?Sized> {
    model: &'a M,
    /// `C_k` (Eq. 7-5): the model's own [`NominalModel::output_jacobian`] (the patient's is
    /// the exact derivative of the pose sum of Eq. 7-3), else the block form `[I I J]`
    /// ([`block_output_jacobian`]).
    own_output_jacobian: bool,
    /// Key (couch, body, pistons, whether a start, start) and the answer.
    last: RefCell<Option<([f64; 26], Equilibrium)>>,
}

impl<'a, M: NominalModel + ?Sized> Remembered<'a, M> {
    /// `model`, with its own `C_k` if `own_output_jacobian` (the FMU's
    /// `exact_output_jacobian`), else the block form.
    pub fn new(model: &'a M, own_output_jacobian: bool) -> Self {
        Remembered {
            model,
            own_output_jacobian,
            last: RefCell::new(None),
        }
    }

    /// The model's equilibrium (from `start` if given), or the remembered one for the same
    /// arguments.
    fn remembered(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: Option<&Joints>,
    ) -> Result<Equilibrium, ModelError> {
        let mut key = [f64::NAN; 26];
        key[..6].copy_from_slice(couch.as_slice());
        key[6..12].copy_from_slice(body.as_slice());
        key[12..20].copy_from_slice(pistons.as_slice());
        key[20] = if start.is_some() { 1.0 } else { 0.0 };
        if let Some(q) = start {
            key[21..].copy_from_slice(q.as_slice());
        }
        let same = |k: &[f64; 26]| k.iter().zip(&key).all(|(a, b)| a.to_bits() == b.to_bits());
        if let Some((k, eq)) = self.last.borrow().as_ref() {
            if same(k) {
                return Ok(eq.clone());
            }
        }
        let eq = match start {
            Some(q) => self.model.equilibrium_near(couch, body, pistons, q)?,
            None => self.model.equilibrium(couch, body, pistons)?,
        };
        *self.last.borrow_mut() = Some((key, eq.clone()));
        Ok(eq)
    }
}

impl<M: NominalModel + ?Sized> NominalModel for Remembered<'_, M> {
    fn rois(&self) -> &[Roi] {
        self.model.rois()
    }
    fn output(&self, x: &State, u: &Input) -> DVector<f64> {
        self.model.output(x, u)
    }
    fn kinematic_jacobians(&self, q: &Joints) -> Vec<Matrix6x5<f64>> {
        self.model.kinematic_jacobians(q)
    }
    /// `C_k = dg/dx` of Eq. (7-5): the model's own (for the patient the exact derivative of
    /// the pose sum of Eq. 7-3, so that a couch or body rotation moves the ROIs' translations
    /// by its lever arm), or the block form `[I I J]` ([`block_output_jacobian`]).
    fn output_jacobian(&self, x: &State, u: &Input) -> DMatrix<f64> {
        if self.own_output_jacobian {
            self.model.output_jacobian(x, u)
        } else {
            block_output_jacobian(self.model, x)
        }
    }
    fn equilibrium(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
    ) -> Result<Equilibrium, ModelError> {
        self.remembered(couch, body, pistons, None)
    }
    fn equilibrium_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Equilibrium, ModelError> {
        self.remembered(couch, body, pistons, Some(start))
    }
    fn equilibrium_for_correction_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Equilibrium, ModelError> {
        self.model
            .equilibrium_for_correction_near(couch, body, pistons, start)
    }
    fn equilibrium_point_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Joints, ModelError> {
        self.model
            .equilibrium_point_near(couch, body, pistons, start)
    }
    fn forces(&self, q: &Joints, pistons: &Pistons) -> Result<Forces, ModelError> {
        self.model.forces(q, pistons)
    }
    fn forces_at(&self, body: &Pose, q: &Joints, pistons: &Pistons) -> Result<Forces, ModelError> {
        self.model.forces_at(body, q, pistons)
    }
}

/// One iteration, [`Controller::step`]; if it fails (the nominal model refused, e.g. no
/// equilibrium at the estimate) the controller is rolled back to where it was before the call,
/// so that its input, the command to hold, and its estimate are those before this iteration.
pub fn step_or_roll_back<M: NominalModel + ?Sized>(
    controller: &mut Controller,
    model: &M,
    obs: &Observation,
) -> Result<StepOutput, ControllerError> {
    let before = controller.clone();
    controller
        .step(model, obs)
        .inspect_err(|_| *controller = before)
}

/// The output safety net on a command `u = [u^c, u^m]`: a component that is not finite keeps
/// its `previous` value, and the pistons are clamped to [0, 1].
pub fn safe_command(previous: &Input, command: &Input) -> Input {
    let mut out = finite_or_previous(previous, command);
    for i in 0..ACTUATORS {
        out[6 + i] = out[6 + i].clamp(0.0, 1.0);
    }
    out
}

/// `value` with every component that is not finite replaced by that of `previous` (an output
/// keeps its last finite value, e.g. the predicted forces after a model failure).
pub fn finite_or_previous<const N: usize>(
    previous: &nalgebra::SVector<f64, N>,
    value: &nalgebra::SVector<f64, N>,
) -> nalgebra::SVector<f64, N> {
    nalgebra::SVector::from_fn(|i, _| {
        if value[i].is_finite() {
            value[i]
        } else {
            previous[i]
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The defaults are the thesis' values (Eqs. 7-22, 7-33, 7-34, 7-39, Table 3-1, Section
    /// 7-3-2), written out here in degrees and millimetres; `Settings::thesis` is what they
    /// make.
    #[test]
    fn defaults_make_the_thesis_settings() {
        let s = Tuning::defaults(2).settings();
        assert_eq!(s, Settings::thesis(2));
        let rad = |d: f64| d * std::f64::consts::PI / 180.0;
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-15 * b.abs();
        // Q (Eq. 7-33): couch and body 0.05 deg / 0.1 mm, neck joints 1 mm / 0.5 deg.
        let q: Vec<f64> = [
            [rad(0.05).powi(2); 3],
            [1e-8; 3],
            [rad(0.05).powi(2); 3],
            [1e-8; 3],
        ]
        .concat()
        .into_iter()
        .chain([1e-6, 1e-6])
        .chain([rad(0.5).powi(2); 3])
        .collect();
        // P_0: as Q, the body offset 1 deg^2 and 5 mm^2 (Eq. 7-39).
        let mut p0 = q.clone();
        p0[6..9].copy_from_slice(&[rad(1.0).powi(2); 3]);
        p0[9..12].copy_from_slice(&[5e-6; 3]);
        for i in 0..STATE_DIM {
            assert!(close(s.q[(i, i)], q[i]), "Q_{i}");
            assert!(close(s.p0[(i, i)], p0[i]), "P0_{i}");
        }
        assert_eq!((s.q - SMatrix::from_diagonal(&s.q.diagonal())).amax(), 0.0);
        // R_X-ray (Eq. 7-34): 0.3 deg / 0.4 mm.
        for a in 0..3 {
            assert!(close(s.r_xray[(a, a)], rad(0.3).powi(2)));
            assert!(close(s.r_xray[(3 + a, 3 + a)], 0.16e-6));
        }
        assert_eq!(
            (s.f_min, s.f_max, s.lambda, s.sigma),
            (15.0, 40.0, 0.1, 100.0)
        );
        assert!(close(s.weight_sigma_rotation, rad(0.4)));
        assert!(close(s.weight_sigma_translation, 0.7e-3));
        assert_eq!(s.roi_weights, vec![1.0, 1.0]);
        assert!(close(s.aligned_rotation, rad(1.1)));
        assert!(close(s.aligned_translation, 1.9e-3));
        assert!(s.hold_when_aligned && s.require_observability);
        assert_eq!(s.options, Options::default());
        // Couch step 2 deg / 10 mm, piston step 0.25.
        assert_eq!(s.limits.max_piston_step, 0.25);
        for a in 0..3 {
            assert!((s.limits.max_couch_step[a] - 2f64.to_radians()).abs() < 1e-18);
            assert!((s.limits.max_couch_step[3 + a] - 0.01).abs() < 1e-18);
        }
        assert_eq!(s.limits, Limits::default());
        s.validate(2).unwrap();
    }

    /// Each sigma lands in its own block of `Q`, `P_0`, `R` (squared), each limit in its own
    /// entry: distinct values, read back.
    #[test]
    fn each_parameter_lands_in_its_place() {
        let mut t = Tuning::defaults(3);
        t.q = ProcessNoise {
            couch: RotationTranslation {
                rotation: 2.0,
                translation: 3.0,
            },
            body: RotationTranslation {
                rotation: 5.0,
                translation: 7.0,
            },
            device_translation: 11.0,
            device_rotation: 13.0,
        };
        t.prior = RotationTranslation {
            rotation: 17.0,
            translation: 19.0,
        };
        t.r = RotationTranslation {
            rotation: 23.0,
            translation: 29.0,
        };
        t.couch_step = RotationTranslation {
            rotation: 0.3,
            translation: 0.05,
        };
        t.roi_weights = vec![1.0, 2.0, 4.0];
        let s = t.settings();
        let diag = |m: &SMatrix<f64, STATE_DIM, STATE_DIM>| -> Vec<f64> {
            (0..STATE_DIM).map(|i| m[(i, i)]).collect()
        };
        let sq = |v: f64, n: usize| vec![v * v; n];
        let q: Vec<f64> = [
            sq(2.0, 3),
            sq(3.0, 3),
            sq(5.0, 3),
            sq(7.0, 3),
            sq(11.0, 2),
            sq(13.0, 3),
        ]
        .concat();
        assert_eq!(diag(&s.q), q);
        let p0: Vec<f64> = [
            sq(2.0, 3),
            sq(3.0, 3),
            sq(17.0, 3),
            sq(19.0, 3),
            sq(11.0, 2),
            sq(13.0, 3),
        ]
        .concat();
        assert_eq!(diag(&s.p0), p0);
        assert_eq!(s.q.amax(), 169.0);
        assert_eq!((s.q - SMatrix::from_diagonal(&s.q.diagonal())).amax(), 0.0);
        assert_eq!(
            s.r_xray.diagonal().as_slice(),
            &[529.0, 529.0, 529.0, 841.0, 841.0, 841.0]
        );
        assert_eq!(
            s.limits.max_couch_step.as_slice(),
            &[0.3, 0.3, 0.3, 0.05, 0.05, 0.05]
        );
        assert_eq!(s.roi_weights, vec![1.0, 2.0, 4.0]);
    }

    /// Counts the equilibrium searches of the model it wraps.
    struct Counting<'a> {
        model: &'a crate::synthetic::LinearModel,
        searches: std::cell::Cell<u32>,
    }

    impl NominalModel for Counting<'_> {
        fn rois(&self) -> &[Roi] {
            self.model.rois()
        }
        fn output(&self, x: &State, u: &Input) -> DVector<f64> {
            self.model.output(x, u)
        }
        fn kinematic_jacobians(&self, q: &Joints) -> Vec<Matrix6x5<f64>> {
            self.model.kinematic_jacobians(q)
        }
        fn equilibrium(&self, c: &Pose, b: &Pose, p: &Pistons) -> Result<Equilibrium, ModelError> {
            self.searches.set(self.searches.get() + 1);
            self.model.equilibrium(c, b, p)
        }
        fn forces(&self, q: &Joints, p: &Pistons) -> Result<Forces, ModelError> {
            self.model.forces(q, p)
        }
    }

    /// The same question twice is one search and the same answer; another question (a piston
    /// changed in its last bit, a start given) is a new search, answered as the model answers.
    #[test]
    fn remembered_answers_a_repeated_question_from_memory() {
        let lin = crate::synthetic::LinearModel::two_roi(7);
        let model = Counting {
            model: &lin,
            searches: std::cell::Cell::new(0),
        };
        let memo = Remembered::new(&model, true);
        let couch = Pose::new(0.01, 0.0, -0.02, 1e-3, 0.0, 2e-3);
        let body = Pose::new(0.0, 0.0, 0.01, -1e-3, 1e-3, 0.0);
        let mut pistons = Pistons::repeat(0.4);
        let a = memo.equilibrium(&couch, &body, &pistons).unwrap();
        let b = memo.equilibrium(&couch, &body, &pistons).unwrap();
        assert_eq!(model.searches.get(), 1);
        assert_eq!(a, b);
        assert_eq!(a, lin.equilibrium(&couch, &body, &pistons).unwrap());
        pistons[3] = f64::from_bits(pistons[3].to_bits() + 1);
        let c = memo.equilibrium(&couch, &body, &pistons).unwrap();
        assert_eq!(model.searches.get(), 2);
        assert_eq!(c, lin.equilibrium(&couch, &body, &pistons).unwrap());
        // From a start: another key (the default equilibrium_near searches again).
        memo.equilibrium_near(&couch, &body, &pistons, &c.q)
            .unwrap();
        assert_eq!(model.searches.get(), 3);
        memo.equilibrium_near(&couch, &body, &pistons, &c.q)
            .unwrap();
        assert_eq!(model.searches.get(), 3);
        // C_k: the model's own, or the block form.
        let x = crate::state(&couch, &body, &c.q);
        let u = crate::input(&couch, &pistons);
        assert_eq!(memo.output_jacobian(&x, &u), model.output_jacobian(&x, &u));
        assert_eq!(
            Remembered::new(&model, false).output_jacobian(&x, &u),
            block_output_jacobian(&model, &x)
        );
    }

    /// Latency 3: a changed command holds the next two iterations, the kill switch none; an
    /// unchanged command and a new fraction clear the hold; latency 0 is refused.
    #[test]
    fn a_measurement_latency_holds_a_correction_until_its_registration() {
        let mut l = MeasurementLatency::new(3).unwrap();
        l.stepped(true, false);
        assert_eq!(l.waiting(), 2);
        assert!(l.hold(false));
        assert!(!l.hold(true), "the kill switch is never held back");
        assert!(l.hold(false));
        assert!(!l.hold(false));
        l.stepped(true, true);
        assert_eq!(l.waiting(), 0);
        l.stepped(true, false);
        l.clear();
        assert!(!l.hold(false));
        let mut one = MeasurementLatency::default();
        assert_eq!(one.steps(), MEASUREMENT_LATENCY);
        one.stepped(true, false);
        assert!(!one.hold(false));
        assert_eq!(MeasurementLatency::new(0), None);
    }

    #[test]
    fn safety_net_keeps_the_last_finite_value_and_clamps_the_pistons() {
        let previous = Input::from_fn(|i, _| 0.01 * i as f64);
        let mut u = Input::from_fn(|i, _| 0.5 + 0.1 * i as f64);
        u[1] = f64::NAN;
        u[7] = f64::INFINITY;
        u[8] = -0.2;
        let out = safe_command(&previous, &u);
        assert_eq!(out[0], 0.5);
        assert_eq!(out[1], previous[1]);
        assert_eq!(out[5], u[5]);
        assert_eq!(out[6], 1.0); // 1.1 clamped
        assert_eq!(out[7], previous[7]);
        assert_eq!(out[8], 0.0);
        let f = finite_or_previous(&Pistons::repeat(3.0), &Pistons::repeat(f64::NAN));
        assert_eq!(f, Pistons::repeat(3.0));
    }
}
