//! FMU face of the intrafraction controller (thesis Ch. 7): the variables of `Controller.fmu` and
//! their mapping onto the [`controller`] library, with the monolithic [`patient`] model as the
//! nominal model (Eq. 7-4).
//!
//! Data flow:
//! * `fmi2Instantiate`: only the resource folder is remembered;
//! * `fmi2ExitInitializationMode`: the parameters are checked (an error names the FMU
//!   variable), the nominal model is built (anatomy of Ch. 6 + the eight Table 5-7 membranes,
//!   physical no-slip model from the tables in `resources/` or the geometric model), the
//!   reference configuration and its equilibrium input are solved (Eq. 7-38) and the
//!   controller starts there (Section 7-5-1 step 1). The outputs then ARE that input: pistons
//!   `u0^m`, couch command 0, predicted forces `F(q0, u0)`, `status` = 0;
//! * `fmi2DoStep`: one correction iteration of Algorithm 1 (Section 7-5-1 steps 4-7): the
//!   inputs hold this iteration's registration (`measured_<roi>_*`, `valid_<roi>`), the
//!   measured forces and the current couch pose; [`controller::Controller::step`] returns the
//!   next command, which is written to the outputs for `t + h`.
//!
//! # Status (`status`, Integer)
//! | value | meaning |
//! |---|---|
//! | 0 | initialized: no iteration yet, outputs are the Eq. (7-38) reference input |
//! | 1 | aligned: every registered ROI within 1.1 deg / 1.9 mm (3D); command held |
//! | 2 | correcting: a correction was commanded |
//! | 3 | repeat measurement: not observable (Eq. 7-10) or forces unknown; command held |
//! | 4 | saturated: a correction was commanded but a limit was active |
//! | 5 | released: kill switch or force fallback; pistons 0 |
//! | 6 | model failure: the nominal model refused (e.g. no equilibrium at the estimate); the controller state is rolled back, the command held and a repeat measurement asked for |
//! | 7 | refused: fmi2ExitInitializationMode returned fmi2Error (a parameter, or no nominal model or Eq. 7-38 reference input for them); readable after the refusal, as the FMI 2.0 state table allows in state error (for diagnosis) |
//!
//! `status_text` (a local String, for people) says the same in words, with the model's message
//! on a failure.
//!
//! # Choices
//! * Output Jacobian `C_k = dg/dx` (Eq. 7-5): by default (`exact_output_jacobian`) the
//!   patient crate's exact derivative of the pose sum of Eq. (7-3) (analytic), instead of the
//!   trait's block form `[I I J]`.
//!   The block form ignores that a couch or body rotation moves a ROI's translation by its
//!   lever arm (the skull is ~0.18 m from the body origin); with it the EKF mis-attributes the
//!   skull's translation and the observer variants barely improve in one iteration (tested:
//!   `||L^-1 e||^2` 54.9 -> 46.3 with the block form, -> 3.5 with the exact one).
//! * Within one iteration the last equilibrium is remembered ([`Controller::step`] asks twice
//!   at the same arguments); bit-identical to asking again (tested).
//! * Body offset of the force model: the controller asks for `F`, `dF/dq`, `dF/du^m`
//!   ([`controller::NominalModel::forces_at`]) at the body offset of its linearisation point,
//!   the estimate's `p^b` after the update with the current registration (observer; zero
//!   without), so `N_k` (Eq. 7-27) is taken at the same contacts as `q_eq`. (Before, the
//!   face set the patient's `body_offset` field from the estimate *before* the step, so at
//!   the first correction the contacts were those of offset zero.)
//! * FMU state serialization: the library's `Controller` is not serde-serialisable (private
//!   fields, not derived). A serialized state holds the parameters and the journal of every
//!   observation stepped so far; deserializing rebuilds the nominal model and the controller and
//!   replays the journal. The library is deterministic, so the restored controller is
//!   bit-identical (tested). In-memory FMU states (get/set) are plain clones.
//! * Reference `r` (Eq. 7-22): by default the nominal model's ROI poses at its Eq. (7-38)
//!   reference configuration. With `use_planned_reference` the parameters
//!   `planned_<roi>_<axis>` replace them: Algorithm 1 (Sec. 7-5-1 step 1) takes the reference
//!   pose of the patient (in the clinic the planning CT of this patient in the device), which
//!   equals the nominal model's only when the patient is the nominal one. The planned poses
//!   are what every part of the controller aligns to (the objective, the aligned test, the
//!   status) and what `reference_<roi>_<axis>` report; they are kept across `new_fraction`
//!   restarts (fixed at treatment planning) and in serialized states.
//! * Nothing is random: no seed parameter.
//! * What this face does besides FMI and what needs no patient model is in the library,
//!   [`controller::face`], which `cradle`'s monolithic runner (the models linked directly)
//!   calls as well: the tuning parameters' defaults (the start values declared here) and the
//!   settings they make, the ROI order, the remembered equilibrium and the choice of `C_k`,
//!   the status numbering, the roll-back on a model failure and the output safety net.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};

use controller::face::{
    self, ProcessNoise, RotationTranslation, StartError, Tuning, EXACT_OUTPUT_JACOBIAN,
    NECK_LENGTH_SCALE, ROIS, ROI_WEIGHT,
};
use controller::params::pose_covariance;
#[cfg(test)]
use controller::params::{deg, mm}; // for the tests (`use super::*`)
use controller::{Controller, Observation, Pistons, Pose, Settings, Status, ACTUATORS};
use fmu_runtime::{Kept, ModelError, ModelInfo};
use membrane::{table_file, Contact, MechanicsTables, TableSpec};
use patient::model::ContactSettings;
use patient::nominal::Nominal;
use patient::{MembraneModel, Membranes, Parameters, Patient};
use serde::{Deserialize, Serialize};

/// Resource files of the no-slip contact tables (`membrane_model` = 1): the same grid and file
/// names as `Membrane.fmu`'s, so the nominal model uses the plant's membrane tables. The
/// controller reads the binary form (`membrane::table_file::write_tables_binary`), parsed
/// several times faster than the text to the same values bit for bit; the text form stays for
/// other readers of the FMU.
pub use membrane::table_file::{NO_SLIP_TABLES, NO_SLIP_TABLES_BINARY};

/// The `status` values (see the table in the crate docs), shared with `cradle`'s monolithic
/// runner through the library ([`controller::face`]).
pub use controller::face::{status_code, STATUS_INITIALIZED, STATUS_MODEL_FAILURE, STATUS_REFUSED};

fn status_text(s: Status) -> &'static str {
    match s {
        Status::Aligned => "aligned",
        Status::Correcting => "correcting",
        Status::RepeatMeasurement => "repeat measurement",
        Status::Saturated => "saturated",
        Status::Released => "released",
    }
}

/// The ROIs' names in the variable names (`planned_<roi>_<axis>`), order of [`ROIS`].
const ROI_NAMES: [&str; 4] = ["body", "c5", "c2", "skull"];

/// Pose axes in the variable names, in the order of a pose vector.
const AXES: [&str; 6] = ["rx", "ry", "rz", "tx", "ty", "tz"];

fmu_runtime::variables! {
    /// The variables of the controller FMU (SI units; display units for people). Poses:
    /// `[rx, ry, rz, tx, ty, tz]`, Tait-Bryan XYZ (Eq. 6-8), frame of Fig. 6-2.
    pub struct ControllerVars {
        /// Registered pose of the body: rotation about x (LR).
        measured_body_rx: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Registered pose of the body: rotation about y (CC).
        measured_body_ry: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Registered pose of the body: rotation about z (AP).
        measured_body_rz: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Registered pose of the body: translation along x (LR).
        measured_body_tx: f64 = 0.0 => input().unit("m").display("mm"),
        /// Registered pose of the body: translation along y (CC).
        measured_body_ty: f64 = 0.0 => input().unit("m").display("mm"),
        /// Registered pose of the body: translation along z (AP).
        measured_body_tz: f64 = 0.0 => input().unit("m").display("mm"),
        /// Registered pose of C5: rotation about x (LR).
        measured_c5_rx: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Registered pose of C5: rotation about y (CC).
        measured_c5_ry: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Registered pose of C5: rotation about z (AP).
        measured_c5_rz: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Registered pose of C5: translation along x (LR).
        measured_c5_tx: f64 = 0.0 => input().unit("m").display("mm"),
        /// Registered pose of C5: translation along y (CC).
        measured_c5_ty: f64 = 0.0 => input().unit("m").display("mm"),
        /// Registered pose of C5: translation along z (AP).
        measured_c5_tz: f64 = 0.0 => input().unit("m").display("mm"),
        /// Registered pose of C2: rotation about x (LR).
        measured_c2_rx: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Registered pose of C2: rotation about y (CC).
        measured_c2_ry: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Registered pose of C2: rotation about z (AP).
        measured_c2_rz: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Registered pose of C2: translation along x (LR).
        measured_c2_tx: f64 = 0.0 => input().unit("m").display("mm"),
        /// Registered pose of C2: translation along y (CC).
        measured_c2_ty: f64 = 0.0 => input().unit("m").display("mm"),
        /// Registered pose of C2: translation along z (AP).
        measured_c2_tz: f64 = 0.0 => input().unit("m").display("mm"),
        /// Registered pose of the skull: rotation about x (LR).
        measured_skull_rx: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Registered pose of the skull: rotation about y (CC).
        measured_skull_ry: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Registered pose of the skull: rotation about z (AP).
        measured_skull_rz: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Registered pose of the skull: translation along x (LR).
        measured_skull_tx: f64 = 0.0 => input().unit("m").display("mm"),
        /// Registered pose of the skull: translation along y (CC).
        measured_skull_ty: f64 = 0.0 => input().unit("m").display("mm"),
        /// Registered pose of the skull: translation along z (AP).
        measured_skull_tz: f64 = 0.0 => input().unit("m").display("mm"),
        /// The body was registered this iteration (O_k, Eq. 7-13); false: its pose is ignored.
        valid_body: bool = false => input(),
        /// C5 was registered this iteration (O_k, Eq. 7-13).
        valid_c5: bool = false => input(),
        /// C2 was registered this iteration (O_k, Eq. 7-13).
        valid_c2: bool = false => input(),
        /// The skull was registered this iteration (O_k, Eq. 7-13).
        valid_skull: bool = false => input(),
        /// Measured clamping force of actuator 1 (A1-), Section 7-5-1 step 4.
        force_1: f64 = 0.0 => input().unit("N"),
        /// Measured clamping force of actuator 2 (A2-).
        force_2: f64 = 0.0 => input().unit("N"),
        /// Measured clamping force of actuator 3 (A3-).
        force_3: f64 = 0.0 => input().unit("N"),
        /// Measured clamping force of actuator 4 (A1+).
        force_4: f64 = 0.0 => input().unit("N"),
        /// Measured clamping force of actuator 5 (A2+).
        force_5: f64 = 0.0 => input().unit("N"),
        /// Measured clamping force of actuator 6 (A3+).
        force_6: f64 = 0.0 => input().unit("N"),
        /// Measured clamping force of actuator 7 (A4, back).
        force_7: f64 = 0.0 => input().unit("N"),
        /// Measured clamping force of actuator 8 (A5, back).
        force_8: f64 = 0.0 => input().unit("N"),
        /// Current couch pose: rotation about x (LR); held when the kill switch is pressed.
        couch_rx: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Current couch pose: rotation about y (CC).
        couch_ry: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Current couch pose: rotation about z (AP).
        couch_rz: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Current couch pose: translation along x (LR).
        couch_tx: f64 = 0.0 => input().unit("m").display("mm"),
        /// Current couch pose: translation along y (CC).
        couch_ty: f64 = 0.0 => input().unit("m").display("mm"),
        /// Current couch pose: translation along z (AP).
        couch_tz: f64 = 0.0 => input().unit("m").display("mm"),
        /// Kill switch (Section 3-3-3): release every membrane and hold the couch, in this step.
        kill_switch: bool = false => input(),
        /// Between fractions (Section 7-4): set true for one fmi2DoStep before the first iteration of the next fraction (no registration needed), then false. That step updates the parameter estimate (with parameter_estimation) and restarts the controller at the Eq. (7-38) input of the (personalised) nominal model; outputs: that input, status 0.
        new_fraction: bool = false => input(),

        /// Commanded couch pose u^c: rotation about x (LR); 0 at initialization.
        couch_command_rx: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Commanded couch pose u^c: rotation about y (CC).
        couch_command_ry: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Commanded couch pose u^c: rotation about z (AP).
        couch_command_rz: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Commanded couch pose u^c: translation along x (LR).
        couch_command_tx: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Commanded couch pose u^c: translation along y (CC).
        couch_command_ty: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Commanded couch pose u^c: translation along z (AP).
        couch_command_tz: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Piston input u^m of actuator 1 (A1-) in [0, 1]; the Eq. (7-38) input at initialization.
        piston_1: f64 = 0.0 => output().discrete().min(0.0).max(1.0),
        /// Piston input u^m of actuator 2 (A2-) in [0, 1].
        piston_2: f64 = 0.0 => output().discrete().min(0.0).max(1.0),
        /// Piston input u^m of actuator 3 (A3-) in [0, 1].
        piston_3: f64 = 0.0 => output().discrete().min(0.0).max(1.0),
        /// Piston input u^m of actuator 4 (A1+) in [0, 1].
        piston_4: f64 = 0.0 => output().discrete().min(0.0).max(1.0),
        /// Piston input u^m of actuator 5 (A2+) in [0, 1].
        piston_5: f64 = 0.0 => output().discrete().min(0.0).max(1.0),
        /// Piston input u^m of actuator 6 (A3+) in [0, 1].
        piston_6: f64 = 0.0 => output().discrete().min(0.0).max(1.0),
        /// Piston input u^m of actuator 7 (A4, back) in [0, 1].
        piston_7: f64 = 0.0 => output().discrete().min(0.0).max(1.0),
        /// Piston input u^m of actuator 8 (A5, back) in [0, 1].
        piston_8: f64 = 0.0 => output().discrete().min(0.0).max(1.0),
        /// Predicted clamping force of actuator 1 after the command, F + N du (Eq. 7-27); F(q0, u0) at initialization.
        predicted_force_1: f64 = 0.0 => output().discrete().unit("N"),
        /// Predicted clamping force of actuator 2 after the command.
        predicted_force_2: f64 = 0.0 => output().discrete().unit("N"),
        /// Predicted clamping force of actuator 3 after the command.
        predicted_force_3: f64 = 0.0 => output().discrete().unit("N"),
        /// Predicted clamping force of actuator 4 after the command.
        predicted_force_4: f64 = 0.0 => output().discrete().unit("N"),
        /// Predicted clamping force of actuator 5 after the command.
        predicted_force_5: f64 = 0.0 => output().discrete().unit("N"),
        /// Predicted clamping force of actuator 6 after the command.
        predicted_force_6: f64 = 0.0 => output().discrete().unit("N"),
        /// Predicted clamping force of actuator 7 after the command.
        predicted_force_7: f64 = 0.0 => output().discrete().unit("N"),
        /// Predicted clamping force of actuator 8 after the command.
        predicted_force_8: f64 = 0.0 => output().discrete().unit("N"),
        /// 0 initialized, 1 aligned, 2 correcting, 3 repeat measurement, 4 saturated, 5 released, 6 model failure, 7 initialisation refused (set before fmi2ExitInitializationMode returns fmi2Error).
        status: i32 = STATUS_INITIALIZED => output().min(0.0).max(7.0),
        /// Ask the radiographer for a repeat measurement (status 3 or 6); the command is held.
        repeat_measurement: bool = false => output(),
        /// The status in words (with the nominal model's message on a failure).
        status_text: String = String::from("not initialized") => local(),
        /// Number of correction iterations (fmi2DoStep calls) since initialization.
        iteration: i32 = 0 => local(),
        /// Estimated neck length scale of the nominal model (Section 7-4; the parameter neck_length_scale until the first update).
        estimated_neck_length_scale: f64 = NECK_LENGTH_SCALE => output().discrete(),
        /// Estimated head mass of the nominal model (Section 7-4).
        estimated_head_mass: f64 = anatomy_head_mass() => output().discrete().unit("kg"),

        /// Minimum clamping force F_min (Section 7-3-2, Section 5-4-2: 15 N).
        f_min: f64 = defaults().f_min => parameter().unit("N").min(0.0),
        /// Maximum clamping force F_max, a hard bound on each side actuator's force (S_N F, Eq. 7-29; not the back pair, which carries the head's weight F_g = 42.8 N); no thesis value, 40 N, the controller library's default.
        f_max: f64 = defaults().f_max => parameter().unit("N").min(0.0),
        /// Regularisation weight lambda of Table 7-1 (0.1: below the tracking term, note 1).
        lambda: f64 = defaults().lambda => parameter().min(0.0),
        /// Penalty weight sigma of Table 7-1 (100: above the tracking term, note 2).
        sigma: f64 = defaults().sigma => parameter().min(0.0),
        /// Tracking weight L_0 (Eq. 7-22) read as a standard deviation: rotations, 0.4 deg.
        weight_sigma_rotation: f64 = defaults().weight_sigma.rotation => parameter().unit("rad").display("deg").min(0.0),
        /// Tracking weight L_0 (Eq. 7-22) read as a standard deviation: translations, 0.7 mm.
        weight_sigma_translation: f64 = defaults().weight_sigma.translation => parameter().unit("m").display("mm").min(0.0),
        /// Relative weight w of the body in Eq. (7-22) (thesis: all equal).
        weight_body: f64 = ROI_WEIGHT => parameter().min(0.0),
        /// Relative weight w of C5 in Eq. (7-22).
        weight_c5: f64 = ROI_WEIGHT => parameter().min(0.0),
        /// Relative weight w of C2 in Eq. (7-22).
        weight_c2: f64 = ROI_WEIGHT => parameter().min(0.0),
        /// Relative weight w of the skull in Eq. (7-22).
        weight_skull: f64 = ROI_WEIGHT => parameter().min(0.0),
        /// Use the body registration (Section 7-5-2: body and skull by default).
        use_body: bool = true => parameter(),
        /// Use the C5 registration.
        use_c5: bool = false => parameter(),
        /// Use the C2 registration.
        use_c2: bool = false => parameter(),
        /// Use the skull registration.
        use_skull: bool = true => parameter(),
        /// Process noise Q (Eq. 7-33) as a standard deviation: couch rotations, 0.05 deg.
        q_couch_rotation: f64 = defaults().q.couch.rotation => parameter().unit("rad").display("deg").min(0.0),
        /// Process noise Q (Eq. 7-33): couch translations, 0.1 mm.
        q_couch_translation: f64 = defaults().q.couch.translation => parameter().unit("m").display("mm").min(0.0),
        /// Process noise Q (Eq. 7-33): body-offset rotations, 0.05 deg (Q_body = Q_couch).
        q_body_rotation: f64 = defaults().q.body.rotation => parameter().unit("rad").display("deg").min(0.0),
        /// Process noise Q (Eq. 7-33): body-offset translations, 0.1 mm.
        q_body_translation: f64 = defaults().q.body.translation => parameter().unit("m").display("mm").min(0.0),
        /// Process noise Q (Eq. 7-33): the two prismatic neck joints, 1 mm.
        q_device_translation: f64 = defaults().q.device_translation => parameter().unit("m").display("mm").min(0.0),
        /// Process noise Q (Eq. 7-33): the three revolute neck joints, 0.5 deg.
        q_device_rotation: f64 = defaults().q.device_rotation => parameter().unit("rad").display("deg").min(0.0),
        /// Measurement noise R_X-ray (Eq. 7-34) as a standard deviation: rotations, 0.3 deg.
        r_rotation: f64 = defaults().r.rotation => parameter().unit("rad").display("deg").min(0.0),
        /// Measurement noise R_X-ray (Eq. 7-34): translations, 0.4 mm.
        r_translation: f64 = defaults().r.translation => parameter().unit("m").display("mm").min(0.0),
        /// Prior of the body offset estimate: rotations, 1 deg (Eq. 7-39's rz; also used for rx, ry).
        prior_body_rotation: f64 = defaults().prior.rotation => parameter().unit("rad").display("deg").min(0.0),
        /// Prior of the body offset estimate: translations, sqrt(5) mm (Eq. 7-39's tx, ty; also tz).
        prior_body_translation: f64 = defaults().prior.translation => parameter().unit("m").display("mm").min(0.0),
        /// Per-iteration couch step limit, rotations (no thesis value; 2 deg).
        max_couch_step_rotation: f64 = defaults().couch_step.rotation => parameter().unit("rad").display("deg").min(0.0),
        /// Per-iteration couch step limit, translations (no thesis value; 10 mm).
        max_couch_step_translation: f64 = defaults().couch_step.translation => parameter().unit("m").display("mm").min(0.0),
        /// Per-iteration piston step limit, fraction of the stroke (no thesis value; 0.25).
        max_piston_step: f64 = defaults().piston_step => parameter().min(0.0).max(1.0),
        /// Aligned when every registered ROI's 3D rotation error is below this (Table 3-1: 1.1 deg).
        aligned_rotation: f64 = defaults().aligned.rotation => parameter().unit("rad").display("deg").min(0.0),
        /// ... and its 3D translation error below this (Table 3-1, App. B-3: 1.9 mm).
        aligned_translation: f64 = defaults().aligned.translation => parameter().unit("m").display("mm").min(0.0),
        /// Hold the command (status 1, aligned) when every registered ROI is within aligned_rotation / aligned_translation: the stop heuristic Sec. 7-5-1 step 3 says is used in practice; false: a new correction at every step, as the thesis' Algorithm 1 simulates (the master binds its scenario column hold_when_aligned, default false).
        hold_when_aligned: bool = defaults().hold_when_aligned => parameter(),
        /// Constrained QP with clamping-force correction (Table 7-1); false: bounded least squares.
        force_correction: bool = defaults().options.force_correction => parameter(),
        /// Extended Kalman filter (Section 7-3-3); false: M_k, N_k of the initial state are held.
        observer: bool = defaults().options.observer => parameter(),
        /// Ask for a repeat when the registered ROIs are not observable (Eq. 7-10); false allows single-ROI runs (Fig. 7-7).
        require_observability: bool = defaults().require_observability => parameter(),
        /// C_k = dg/dx (Eq. 7-5) by differentiating the pose sum of Eq. (7-3) (central differences); false: the block form [I I J] (component-wise pose errors).
        exact_output_jacobian: bool = EXACT_OUTPUT_JACOBIAN => parameter(),
        /// Nominal patient: neck length scale s (Section 7-4; 1 = the thesis' median male, 0.194 m, Eq. 7-40).
        neck_length_scale: f64 = NECK_LENGTH_SCALE => parameter().min(0.5).max(1.5),
        /// Nominal patient: head mass (Table 6-1: 4.36 kg).
        head_mass: f64 = anatomy_head_mass() => parameter().unit("kg").min(0.0),
        /// Membrane model of the nominal model: 0 geometric (Section 5-5-2), 1 physical no-slip (5-5-3, tables in resources/).
        membrane_model: i32 = 1 => parameter().min(0.0).max(1.0),
        /// Contact law of the nominal model (anatomy::contact, as Anatomy.fmu's contact): 0 the thesis' point contact (Eq. 6-32), 1 the stuck patch (docs/contact.md), its patches stuck where the membranes touch the placed head.
        contact: i32 = 1 => parameter().min(0.0).max(1.0),
        /// Head placement of the nominal model (Eq. 6-20, as Anatomy.fmu's placement): 0 the CC location weighted, 1 left out.
        placement: i32 = 1 => parameter().min(0.0).max(1.0),
        /// Back of the head of the nominal model (as Anatomy.fmu's back): 0 the generated head, 1 the thesis' back (Fig. 5-3).
        back: i32 = 1 => parameter().min(0.0).max(1.0),
        /// Coulomb friction coefficient mu of the nominal model's stuck patches (contact = 1).
        friction_coefficient: f64 = patient::DEFAULT_FRICTION => parameter().min(0.0),
        /// Factor on the nominal model's tangential patch stiffness k_t (contact = 1).
        tangential_stiffness_scale: f64 = 1.0 => parameter().min(0.0),
        /// Parameter estimation between fractions (Section 7-4, Eqs. 7-35..7-37): at each new_fraction step an (iterated) EKF over (neck_length_scale, head_mass) updates with the last registration of the fraction, and the nominal model is rebuilt with the estimate.
        parameter_estimation: bool = false => parameter(),
        /// Prior standard deviation of the neck length scale estimate (P_theta at the start).
        theta_prior_neck_length_scale: f64 = 0.1 => parameter().min(0.0),
        /// Prior standard deviation of the head mass estimate.
        theta_prior_head_mass: f64 = 0.5 => parameter().unit("kg").min(0.0),
        /// Random walk of the neck length scale per fraction, Q_theta of Eq. (7-36) as a standard deviation (static parameter: small).
        theta_walk_neck_length_scale: f64 = 1e-3 => parameter().min(0.0),
        /// Random walk of the head mass per fraction, Q_theta of Eq. (7-36) (dynamic parameter).
        theta_walk_head_mass: f64 = 0.05 => parameter().unit("kg").min(0.0),

        /// Track the planned poses `planned_<roi>_<axis>` (the patient's own reference pose of Algorithm 1 / Sec. 7-5-1 step 1: the planning CT of this patient in the device) instead of the nominal model's poses at its Eq. (7-38) reference configuration; false: the nominal model's.
        use_planned_reference: bool = false => parameter(),
        /// Planned reference pose of the body (room frame; used with use_planned_reference, must then be finite for every ROI in use): rotation about x (LR).
        planned_body_rx: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Planned reference pose of the body: rotation about y (CC).
        planned_body_ry: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Planned reference pose of the body: rotation about z (AP).
        planned_body_rz: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Planned reference pose of the body: translation along x (LR).
        planned_body_tx: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Planned reference pose of the body: translation along y (CC).
        planned_body_ty: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Planned reference pose of the body: translation along z (AP).
        planned_body_tz: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Planned reference pose of C5: rotation about x (LR).
        planned_c5_rx: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Planned reference pose of C5: rotation about y (CC).
        planned_c5_ry: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Planned reference pose of C5: rotation about z (AP).
        planned_c5_rz: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Planned reference pose of C5: translation along x (LR).
        planned_c5_tx: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Planned reference pose of C5: translation along y (CC).
        planned_c5_ty: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Planned reference pose of C5: translation along z (AP).
        planned_c5_tz: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Planned reference pose of C2: rotation about x (LR).
        planned_c2_rx: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Planned reference pose of C2: rotation about y (CC).
        planned_c2_ry: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Planned reference pose of C2: rotation about z (AP).
        planned_c2_rz: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Planned reference pose of C2: translation along x (LR).
        planned_c2_tx: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Planned reference pose of C2: translation along y (CC).
        planned_c2_ty: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Planned reference pose of C2: translation along z (AP).
        planned_c2_tz: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Planned reference pose of the skull: rotation about x (LR).
        planned_skull_rx: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Planned reference pose of the skull: rotation about y (CC).
        planned_skull_ry: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Planned reference pose of the skull: rotation about z (AP).
        planned_skull_rz: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Planned reference pose of the skull: translation along x (LR).
        planned_skull_tx: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Planned reference pose of the skull: translation along y (CC).
        planned_skull_ty: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Planned reference pose of the skull: translation along z (AP).
        planned_skull_tz: f64 = 0.0 => parameter().unit("m").display("mm"),

        /// Equilibrium residual ||grad Pi(q0, u0)||_inf of the reference (Eq. 7-38), N or N m.
        reference_residual: f64 = 0.0 => calculated_parameter(),
        /// Reference pose r of the body the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): rotation about x (LR).
        reference_body_rx: f64 = 0.0 => calculated_parameter().unit("rad").display("deg"),
        /// Reference pose r of the body the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): rotation about y (CC).
        reference_body_ry: f64 = 0.0 => calculated_parameter().unit("rad").display("deg"),
        /// Reference pose r of the body the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): rotation about z (AP).
        reference_body_rz: f64 = 0.0 => calculated_parameter().unit("rad").display("deg"),
        /// Reference pose r of the body the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): translation along x (LR).
        reference_body_tx: f64 = 0.0 => calculated_parameter().unit("m").display("mm"),
        /// Reference pose r of the body the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): translation along y (CC).
        reference_body_ty: f64 = 0.0 => calculated_parameter().unit("m").display("mm"),
        /// Reference pose r of the body the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): translation along z (AP).
        reference_body_tz: f64 = 0.0 => calculated_parameter().unit("m").display("mm"),
        /// Reference pose r of C5 the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): rotation about x (LR).
        reference_c5_rx: f64 = 0.0 => calculated_parameter().unit("rad").display("deg"),
        /// Reference pose r of C5 the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): rotation about y (CC).
        reference_c5_ry: f64 = 0.0 => calculated_parameter().unit("rad").display("deg"),
        /// Reference pose r of C5 the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): rotation about z (AP).
        reference_c5_rz: f64 = 0.0 => calculated_parameter().unit("rad").display("deg"),
        /// Reference pose r of C5 the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): translation along x (LR).
        reference_c5_tx: f64 = 0.0 => calculated_parameter().unit("m").display("mm"),
        /// Reference pose r of C5 the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): translation along y (CC).
        reference_c5_ty: f64 = 0.0 => calculated_parameter().unit("m").display("mm"),
        /// Reference pose r of C5 the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): translation along z (AP).
        reference_c5_tz: f64 = 0.0 => calculated_parameter().unit("m").display("mm"),
        /// Reference pose r of C2 the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): rotation about x (LR).
        reference_c2_rx: f64 = 0.0 => calculated_parameter().unit("rad").display("deg"),
        /// Reference pose r of C2 the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): rotation about y (CC).
        reference_c2_ry: f64 = 0.0 => calculated_parameter().unit("rad").display("deg"),
        /// Reference pose r of C2 the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): rotation about z (AP).
        reference_c2_rz: f64 = 0.0 => calculated_parameter().unit("rad").display("deg"),
        /// Reference pose r of C2 the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): translation along x (LR).
        reference_c2_tx: f64 = 0.0 => calculated_parameter().unit("m").display("mm"),
        /// Reference pose r of C2 the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): translation along y (CC).
        reference_c2_ty: f64 = 0.0 => calculated_parameter().unit("m").display("mm"),
        /// Reference pose r of C2 the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): translation along z (AP).
        reference_c2_tz: f64 = 0.0 => calculated_parameter().unit("m").display("mm"),
        /// Reference pose r of the skull the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): rotation about x (LR).
        reference_skull_rx: f64 = 0.0 => calculated_parameter().unit("rad").display("deg"),
        /// Reference pose r of the skull the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): rotation about y (CC).
        reference_skull_ry: f64 = 0.0 => calculated_parameter().unit("rad").display("deg"),
        /// Reference pose r of the skull the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): rotation about z (AP).
        reference_skull_rz: f64 = 0.0 => calculated_parameter().unit("rad").display("deg"),
        /// Reference pose r of the skull the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): translation along x (LR).
        reference_skull_tx: f64 = 0.0 => calculated_parameter().unit("m").display("mm"),
        /// Reference pose r of the skull the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): translation along y (CC).
        reference_skull_ty: f64 = 0.0 => calculated_parameter().unit("m").display("mm"),
        /// Reference pose r of the skull the controller tracks (nominal model at the Eq. 7-38 reference configuration; planned_* with use_planned_reference): translation along z (AP).
        reference_skull_tz: f64 = 0.0 => calculated_parameter().unit("m").display("mm"),
        /// Communication steps from a command to the first registration that sees it executed: 1 under cradle's master (controller, couch, plant, X-ray in turn within a step); 4 under a master that steps every FMU at once from the others' last outputs (FMPy's simulate_ssp: couch, plant, X-ray and controller each one step later). After a correction the controller holds its command for measurement_latency - 1 steps (status 3, a new registration asked for), not taking the registrations of a patient that has not moved yet for its answer; the kill switch acts at once.
        measurement_latency: i32 = face::MEASUREMENT_LATENCY as i32 => parameter().min(1.0),
    }
}

/// The thesis' head mass (Table 6-1), from the patient crate's defaults.
fn anatomy_head_mass() -> f64 {
    Parameters::default().head_mass
}

/// The start values of the tuning parameters: the library's defaults ([`Tuning::defaults`],
/// shared with `cradle`'s monolithic runner); the per-ROI weights are `weight_<roi>`,
/// [`ROI_WEIGHT`] each.
fn defaults() -> Tuning {
    Tuning::defaults(0)
}

/// Everything the controller is built from: the checked parameters, and where the tables are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Config {
    resources: Option<PathBuf>,
    /// Indices into [`ROIS`] of the ROIs used, in output order.
    rois: Vec<usize>,
    membrane_model: i32,
    neck_length_scale: f64,
    head_mass: f64,
    /// What the library's [`Settings`] are made from ([`Tuning::settings`]).
    tuning: Tuning,
    exact_output_jacobian: bool,
    parameter_estimation: bool,
    /// Prior and random-walk standard deviations of (neck length scale, head mass).
    theta_prior: (f64, f64),
    theta_walk: (f64, f64),
    /// With `use_planned_reference`: the planned poses of all four ROIs (body, c5, c2,
    /// skull), which replace the nominal model's reference poses as `r` (Eq. 7-22).
    #[serde(default)]
    planned: Option<[[f64; 6]; 4]>,
    /// The nominal model's contact law.
    contact: ContactSettings,
    /// The nominal model's head placement (Eq. 6-20) and back of the head.
    placement: patient::CcPlacement,
    back: patient::BackShape,
    /// `measurement_latency` (>= 1).
    #[serde(default = "one")]
    latency: u32,
}

fn one() -> u32 {
    face::MEASUREMENT_LATENCY
}

/// One observation as stepped, in plain arrays (the journal of a serialized state).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Entry {
    poses: Vec<[f64; 6]>,
    valid: Vec<bool>,
    forces: [f64; ACTUATORS],
    couch: [f64; 6],
    kill: bool,
    /// The step between fractions (input `new_fraction`).
    #[serde(default)]
    new_fraction: bool,
}

impl Entry {
    fn observation(&self) -> Observation {
        Observation {
            poses: self
                .poses
                .iter()
                .map(|p| Pose::from_column_slice(p))
                .collect(),
            valid: self.valid.clone(),
            forces: Pistons::from_column_slice(&self.forces),
            couch_pose: Pose::from_column_slice(&self.couch),
            kill: self.kill,
        }
    }
}

/// What one iteration gave the outputs.
#[derive(Debug, Clone, PartialEq)]
struct Outcome {
    command: controller::Input,
    predicted_force: Pistons,
    status: i32,
    repeat: bool,
    text: String,
}

/// The initialized controller: the nominal model, the library's controller, the journal.
#[derive(Debug, Clone)]
struct Core {
    config: Config,
    journal: Vec<Entry>,
    /// The nominal model (the patient with fast, remembered configurations).
    nominal: Nominal,
    controller: Controller,
    /// The reference input of Eq. (7-38) and its forces (the initial outputs).
    reference_input: Pistons,
    reference_forces: Pistons,
    reference_residual: f64,
    /// Reference poses of all four ROIs (body, c5, c2, skull), used or not.
    reference_poses: [[f64; 6]; 4],
    /// The reference output `r` of the ROIs in use (fixed at treatment planning: kept when
    /// the nominal model is personalised).
    reference_output: nalgebra::DVector<f64>,
    /// Parameter EKF of Section 7-4 (with `parameter_estimation`).
    parameters: Option<controller::ParameterEstimator>,
    /// The last valid registration of the fraction with the estimate after it and the input
    /// under which it was taken (Eq. 7-37's `x_hat_l`, `u_l`, `y_l`).
    last_registration: Option<(controller::State, controller::Input, Vec<Pose>, Vec<bool>)>,
    /// `measurement_latency` and the steps left to hold the last correction before a
    /// registration is used again (rebuilt by the journal's replay).
    latency: face::MeasurementLatency,
}

impl Config {
    fn from_vars(v: &ControllerVars, resources: Option<&Path>) -> Result<Self, ModelError> {
        positive("f_min", v.f_min)?;
        // F_max bounds the clamping force S_N F (side actuators only, controller::control).
        positive("f_max", v.f_max)?;
        non_negative("lambda", v.lambda)?;
        non_negative("sigma", v.sigma)?;
        positive("weight_sigma_rotation", v.weight_sigma_rotation)?;
        positive("weight_sigma_translation", v.weight_sigma_translation)?;
        let uses = [v.use_body, v.use_c5, v.use_c2, v.use_skull];
        let weights = [
            ("weight_body", v.weight_body),
            ("weight_c5", v.weight_c5),
            ("weight_c2", v.weight_c2),
            ("weight_skull", v.weight_skull),
        ];
        let rois: Vec<usize> = (0..4).filter(|&i| uses[i]).collect();
        if rois.is_empty() {
            return Err(ModelError::Error(
                "parameters use_body, use_c5, use_c2, use_skull are all false: the controller \
                 needs at least one ROI (two, e.g. body and skull, for observability, Eq. 7-10)"
                    .into(),
            ));
        }
        for &i in &rois {
            positive(weights[i].0, weights[i].1)?;
        }
        let q = [
            ("q_couch_rotation", v.q_couch_rotation),
            ("q_couch_translation", v.q_couch_translation),
            ("q_body_rotation", v.q_body_rotation),
            ("q_body_translation", v.q_body_translation),
            ("q_device_translation", v.q_device_translation),
            ("q_device_rotation", v.q_device_rotation),
        ];
        for (name, s) in q {
            sigma_positive(name, "Q (Eq. 7-33)", s)?;
        }
        sigma_positive("r_rotation", "R_X-ray (Eq. 7-34)", v.r_rotation)?;
        sigma_positive("r_translation", "R_X-ray (Eq. 7-34)", v.r_translation)?;
        sigma_positive("prior_body_rotation", "P_0", v.prior_body_rotation)?;
        sigma_positive("prior_body_translation", "P_0", v.prior_body_translation)?;
        positive("max_couch_step_rotation", v.max_couch_step_rotation)?;
        positive("max_couch_step_translation", v.max_couch_step_translation)?;
        positive("max_piston_step", v.max_piston_step)?;
        positive("aligned_rotation", v.aligned_rotation)?;
        positive("aligned_translation", v.aligned_translation)?;
        if !(v.neck_length_scale > 0.5 && v.neck_length_scale < 1.5) {
            return Err(param_error(
                "neck_length_scale",
                v.neck_length_scale,
                "must lie in (0.5, 1.5)",
            ));
        }
        positive("head_mass", v.head_mass)?;
        let contact = patient::ContactKind::from_code(v.contact).ok_or_else(|| {
            param_error("contact", v.contact, "is no contact law (0 point, 1 stuck)")
        })?;
        if !(v.friction_coefficient.is_finite() && v.friction_coefficient >= 0.0) {
            return Err(param_error(
                "friction_coefficient",
                v.friction_coefficient,
                "must be finite and >= 0",
            ));
        }
        positive("tangential_stiffness_scale", v.tangential_stiffness_scale)?;
        let cc = match v.placement {
            0 => patient::CcPlacement::Weighted,
            1 => patient::CcPlacement::Free,
            other => {
                return Err(param_error(
                    "placement",
                    other,
                    "is no head placement (0 CC weighted, 1 CC free)",
                ))
            }
        };
        let back = match v.back {
            0 => patient::BackShape::Generated,
            1 => patient::BackShape::Thesis,
            other => {
                return Err(param_error(
                    "back",
                    other,
                    "is no back of the head (0 generated, 1 the thesis')",
                ))
            }
        };
        sigma_positive(
            "theta_prior_neck_length_scale",
            "P_theta",
            v.theta_prior_neck_length_scale,
        )?;
        sigma_positive("theta_prior_head_mass", "P_theta", v.theta_prior_head_mass)?;
        sigma_positive(
            "theta_walk_neck_length_scale",
            "Q_theta (Eq. 7-36)",
            v.theta_walk_neck_length_scale,
        )?;
        sigma_positive(
            "theta_walk_head_mass",
            "Q_theta (Eq. 7-36)",
            v.theta_walk_head_mass,
        )?;
        let planned = if v.use_planned_reference {
            let all = v.planned();
            for &i in &rois {
                for (a, axis) in AXES.iter().enumerate() {
                    if !all[i][a].is_finite() {
                        return Err(param_error(
                            &format!("planned_{}_{axis}", ROI_NAMES[i]),
                            all[i][a],
                            "must be finite: use_planned_reference is true and the ROI is in use",
                        ));
                    }
                }
            }
            Some(all)
        } else {
            None
        };
        if !(0..=1).contains(&v.membrane_model) {
            return Err(param_error(
                "membrane_model",
                v.membrane_model,
                "must be 0 (geometric) or 1 (physical, no-slip)",
            ));
        }
        let pair = |rotation, translation| RotationTranslation {
            rotation,
            translation,
        };
        let tuning = Tuning {
            options: controller::Options {
                force_correction: v.force_correction,
                observer: v.observer,
            },
            f_min: v.f_min,
            f_max: v.f_max,
            lambda: v.lambda,
            sigma: v.sigma,
            weight_sigma: pair(v.weight_sigma_rotation, v.weight_sigma_translation),
            roi_weights: rois.iter().map(|&i| weights[i].1).collect(),
            q: ProcessNoise {
                couch: pair(v.q_couch_rotation, v.q_couch_translation),
                body: pair(v.q_body_rotation, v.q_body_translation),
                device_translation: v.q_device_translation,
                device_rotation: v.q_device_rotation,
            },
            r: pair(v.r_rotation, v.r_translation),
            prior: pair(v.prior_body_rotation, v.prior_body_translation),
            couch_step: pair(v.max_couch_step_rotation, v.max_couch_step_translation),
            piston_step: v.max_piston_step,
            aligned: pair(v.aligned_rotation, v.aligned_translation),
            hold_when_aligned: v.hold_when_aligned,
            require_observability: v.require_observability,
        };
        Ok(Config {
            resources: resources.map(Path::to_path_buf),
            rois,
            membrane_model: v.membrane_model,
            neck_length_scale: v.neck_length_scale,
            head_mass: v.head_mass,
            tuning,
            exact_output_jacobian: v.exact_output_jacobian,
            parameter_estimation: v.parameter_estimation,
            theta_prior: (v.theta_prior_neck_length_scale, v.theta_prior_head_mass),
            theta_walk: (v.theta_walk_neck_length_scale, v.theta_walk_head_mass),
            planned,
            contact: ContactSettings {
                kind: contact,
                friction: v.friction_coefficient,
                stiffness_scale: v.tangential_stiffness_scale,
            },
            placement: cc,
            back,
            latency: u32::try_from(v.measurement_latency)
                .ok()
                .filter(|&l| l >= 1)
                .ok_or_else(|| {
                    ModelError::Error(format!(
                        "measurement_latency = {} must be at least 1",
                        v.measurement_latency
                    ))
                })?,
        })
    }

    /// The checks of [`Config::from_vars`] on a configuration that was not made by it (a
    /// deserialized one): ROI indices in range, increasing and not empty, one weight per
    /// ROI, every tuning value in its domain, the planned poses of the ROIs in use finite.
    fn validate(&self) -> Result<(), ModelError> {
        let r = &self.rois;
        if r.is_empty() || r.iter().any(|&i| i >= ROIS.len()) || r.windows(2).any(|w| w[0] >= w[1])
        {
            return Err(ModelError::Error(format!(
                "ROIs in use {r:?} must be distinct increasing indices into the {} ROIs, at least one",
                ROIS.len()
            )));
        }
        let t = &self.tuning;
        if t.roi_weights.len() != r.len() {
            return Err(ModelError::Error(format!(
                "{} ROI weights for {} ROIs in use",
                t.roi_weights.len(),
                r.len()
            )));
        }
        for (&i, &w) in r.iter().zip(&t.roi_weights) {
            positive(&format!("weight_{}", ROI_NAMES[i]), w)?;
        }
        positive("f_min", t.f_min)?;
        positive("f_max", t.f_max)?;
        non_negative("lambda", t.lambda)?;
        non_negative("sigma", t.sigma)?;
        positive("weight_sigma_rotation", t.weight_sigma.rotation)?;
        positive("weight_sigma_translation", t.weight_sigma.translation)?;
        let q = &t.q;
        for (name, v) in [
            ("q_couch_rotation", q.couch.rotation),
            ("q_couch_translation", q.couch.translation),
            ("q_body_rotation", q.body.rotation),
            ("q_body_translation", q.body.translation),
            ("q_device_translation", q.device_translation),
            ("q_device_rotation", q.device_rotation),
        ] {
            sigma_positive(name, "Q (Eq. 7-33)", v)?;
        }
        sigma_positive("r_rotation", "R_X-ray (Eq. 7-34)", t.r.rotation)?;
        sigma_positive("r_translation", "R_X-ray (Eq. 7-34)", t.r.translation)?;
        sigma_positive("prior_body_rotation", "P_0", t.prior.rotation)?;
        sigma_positive("prior_body_translation", "P_0", t.prior.translation)?;
        positive("max_couch_step_rotation", t.couch_step.rotation)?;
        positive("max_couch_step_translation", t.couch_step.translation)?;
        positive("max_piston_step", t.piston_step)?;
        positive("aligned_rotation", t.aligned.rotation)?;
        positive("aligned_translation", t.aligned.translation)?;
        if !(self.neck_length_scale > 0.5 && self.neck_length_scale < 1.5) {
            return Err(param_error(
                "neck_length_scale",
                self.neck_length_scale,
                "must lie in (0.5, 1.5)",
            ));
        }
        positive("head_mass", self.head_mass)?;
        self.contact
            .validate()
            .map_err(|e| ModelError::Error(format!("contact: {e}")))?;
        let (pn, pm) = self.theta_prior;
        let (wn, wm) = self.theta_walk;
        sigma_positive("theta_prior_neck_length_scale", "P_theta", pn)?;
        sigma_positive("theta_prior_head_mass", "P_theta", pm)?;
        sigma_positive("theta_walk_neck_length_scale", "Q_theta (Eq. 7-36)", wn)?;
        sigma_positive("theta_walk_head_mass", "Q_theta (Eq. 7-36)", wm)?;
        if let Some(p) = &self.planned {
            for &i in r {
                if !p[i].iter().all(|v| v.is_finite()) {
                    return Err(ModelError::Error(format!(
                        "planned pose of {} is not finite",
                        ROI_NAMES[i]
                    )));
                }
            }
        }
        if !(0..=1).contains(&self.membrane_model) {
            return Err(param_error(
                "membrane_model",
                self.membrane_model,
                "must be 0 (geometric) or 1 (physical, no-slip)",
            ));
        }
        Ok(())
    }

    /// The library's settings: `Q` (Eq. 7-33), `R` (Eq. 7-34) and the prior from the sigmas
    /// ([`Tuning::settings`]).
    fn settings(&self) -> Settings {
        self.tuning.settings()
    }

    /// The membrane model of the nominal patient: the geometric model, or the physical no-slip
    /// model from the packaged tables.
    fn membranes(&self) -> Result<MembraneModel, ModelError> {
        if self.membrane_model == 0 {
            return Ok(MembraneModel::Geometric);
        }
        let advice = "repackage the FMU with fmu-pack (it writes the tables into resources/), \
                      or set membrane_model = 0 (geometric), which needs no tables";
        let dir = self.resources.as_deref().ok_or_else(|| {
            ModelError::Error(format!(
                "parameter membrane_model = 1 needs resources/{NO_SLIP_TABLES}, but the importer \
                 gave no usable fmuResourceLocation; {advice}"
            ))
        })?;
        // The binary form if the FMU has it (packed by this version), else the text.
        let binary = dir.join(NO_SLIP_TABLES_BINARY);
        let (path, tables) = match std::fs::read(&binary) {
            Ok(bytes) => (binary, table_file::read_tables_binary(&bytes)),
            Err(_) => {
                let path = dir.join(NO_SLIP_TABLES);
                let tables = table_file::load(&path);
                (path, tables)
            }
        };
        let tables = tables.map_err(|e| {
            ModelError::Error(format!(
                "parameter membrane_model = 1 needs {}: {e}; {advice}",
                path.display()
            ))
        })?;
        if tables.contact.contact != Contact::NoSlip {
            return Err(ModelError::Error(format!(
                "{} holds {:?} tables, membrane_model = 1 needs no-slip ones; {advice}",
                path.display(),
                tables.contact.contact
            )));
        }
        Ok(MembraneModel::Physical(Arc::new(tables)))
    }
}

fn param_error(name: &str, value: impl std::fmt::Display, why: &str) -> ModelError {
    ModelError::Error(format!("parameter {name} = {value}: {why}"))
}

fn positive(name: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(param_error(name, v, "must be finite and > 0"))
    }
}

fn non_negative(name: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(param_error(name, v, "must be finite and >= 0"))
    }
}

/// A standard deviation of a covariance: > 0 makes the matrix positive definite.
fn sigma_positive(name: &str, matrix: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(param_error(
            name,
            v,
            &format!("a standard deviation of {matrix} must be finite and > 0 (the covariance must be positive definite)"),
        ))
    }
}

impl Core {
    /// Build the nominal model, solve the reference (Eq. 7-38) and start the controller there.
    fn build(config: Config) -> Result<Self, ModelError> {
        let theta = (config.neck_length_scale, config.head_mass);
        let mut core = Self::start(config, theta, None)?;
        if core.config.parameter_estimation {
            let (pn, pm) = core.config.theta_prior;
            let (wn, wm) = core.config.theta_walk;
            let diag = |a: f64, b: f64| {
                nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![a * a, b * b]))
            };
            let mut est = controller::ParameterEstimator::new(
                nalgebra::DVector::from_vec(vec![theta.0, theta.1]),
                diag(pn, pm),
                diag(wn, wm),
                pose_covariance(
                    core.config.tuning.r.rotation,
                    core.config.tuning.r.translation,
                ),
            );
            // Iterated update: the outputs are far from linear in the neck length.
            est.iterations = 10;
            core.parameters = Some(est);
        }
        Ok(core)
    }

    /// The nominal model with parameters `theta` (neck length scale, head mass), its reference
    /// input (Eq. 7-38) and the controller started there; the reference output `r` is the
    /// model's own unless given.
    fn start(
        config: Config,
        theta: (f64, f64),
        reference_output: Option<nalgebra::DVector<f64>>,
    ) -> Result<Self, ModelError> {
        Self::start_with(config, theta, reference_output, None)
    }

    /// [`Core::start`] with the membranes given if `membranes` is `Some` (those of an earlier
    /// start with the same configuration: a pure function of it, so the same actuators,
    /// without reading the tables again).
    fn start_with(
        config: Config,
        theta: (f64, f64),
        reference_output: Option<nalgebra::DVector<f64>>,
        membranes: Option<Membranes>,
    ) -> Result<Self, ModelError> {
        let membranes = match membranes {
            Some(m) => m,
            None => Membranes::table_5_7(&config.membranes()?)
                .map_err(|e| ModelError::Error(format!("nominal model: membranes: {e}")))?,
        };
        let parameters = Parameters {
            neck_length_scale: theta.0,
            head_mass: theta.1,
            back: config.back,
            ..Parameters::default()
        };
        let mut patient = Patient::new(membranes, parameters)
            .map_err(|e| ModelError::Error(format!("nominal model: {e}")))?;
        patient.contact = config.contact;
        patient.placement.cc = config.placement;
        let started = face::start(
            patient,
            face::StartUp {
                rois: &config.rois,
                settings: config.settings(),
                exact_output_jacobian: config.exact_output_jacobian,
                planned: config.planned.as_ref(),
                reference_output,
            },
        )
        .map_err(|e| match e {
            StartError::Reference(e) => ModelError::Error(format!(
                "reference input (Eq. 7-38) with f_min = {} N: {e}",
                config.tuning.f_min
            )),
            StartError::Controller(e) => ModelError::Error(format!("controller: {e}")),
        })?;
        let latency = face::MeasurementLatency::new(config.latency).ok_or_else(|| {
            ModelError::Error(format!(
                "measurement_latency = {} must be at least 1",
                config.latency
            ))
        })?;
        Ok(Core {
            config,
            journal: Vec::new(),
            nominal: started.nominal,
            controller: started.controller,
            reference_input: started.reference.input,
            reference_forces: started.reference.forces,
            reference_residual: started.reference.residual,
            reference_poses: started.reference_poses,
            reference_output: started.reference_output,
            parameters: None,
            last_registration: None,
            latency,
        })
    }

    /// The step between fractions (input `new_fraction`): with parameter estimation, update
    /// the estimate with the fraction's last registration (Eqs. 7-36, 7-37) and rebuild the
    /// nominal model with it; then restart the controller at the model's Eq. (7-38) input
    /// (a fresh EKF: the next fraction has a new body offset), keeping the reference output
    /// `r` and the reference poses of the first fraction.
    fn next_fraction(&mut self) -> Outcome {
        let mut text = String::from("new fraction: reference input of Eq. (7-38)");
        let mut theta = (
            self.nominal.patient.parameters.neck_length_scale,
            self.nominal.patient.parameters.head_mass,
        );
        let mut estimator = self.parameters.clone();
        if let (Some(est), Some((x, u, z, valid))) =
            (estimator.as_mut(), self.last_registration.as_ref())
        {
            match est.update_fraction(&self.nominal.patient, x, u, z, valid) {
                Ok(_) if est.theta[0] > 0.5 && est.theta[0] < 1.5 && est.theta[1] > 0.0 => {
                    theta = (est.theta[0], est.theta[1]);
                    text = format!(
                        "new fraction: parameters estimated (neck length scale {:.4}, head mass {:.3} kg)",
                        theta.0, theta.1
                    );
                }
                Ok(_) => {
                    text = format!(
                        "new fraction: parameter estimate out of range ({:?}) discarded",
                        est.theta.as_slice()
                    );
                    estimator = self.parameters.clone();
                }
                Err(e) => {
                    text = format!("new fraction: parameter update failed ({e}), kept");
                    estimator = self.parameters.clone();
                }
            }
        }
        self.restart(theta, estimator, text)
    }

    /// The second half of [`Core::next_fraction`]: the nominal model with `theta`, its Eq.
    /// (7-38) input and a fresh controller, carrying the journal, `estimator` and the reference
    /// poses over. If the nominal model refuses `theta` (an estimate), the estimate is
    /// discarded and the parameters of the fraction just ended are kept.
    fn restart(
        &mut self,
        mut theta: (f64, f64),
        mut estimator: Option<controller::ParameterEstimator>,
        mut text: String,
    ) -> Outcome {
        let poses = self.reference_poses;
        let kept = (
            self.nominal.patient.parameters.neck_length_scale,
            self.nominal.patient.parameters.head_mass,
        );
        // The membranes depend on the configuration only, which a new fraction keeps.
        let membranes = || Some(self.nominal.patient.membranes.clone());
        let started = match Core::start_with(
            self.config.clone(),
            theta,
            Some(self.reference_output.clone()),
            membranes(),
        ) {
            // The estimate passed the range check but the nominal model refuses it (e.g. no
            // Eq. 7-38 input within the force bounds for that head mass): discard it and
            // restart with the parameters of the fraction just ended, which the nominal model
            // accepted, rather than hold the last command (after a release: every membrane
            // deflated, for the whole next fraction).
            Err(e) if theta != kept => {
                text = format!(
                    "new fraction: nominal model with the estimate {theta:?} refused ({e}); estimate discarded, parameters {kept:?} kept"
                );
                estimator = self.parameters.clone();
                theta = kept;
                Core::start_with(
                    self.config.clone(),
                    kept,
                    Some(self.reference_output.clone()),
                    membranes(),
                )
            }
            other => other,
        };
        match started {
            Ok(mut core) => {
                core.journal = std::mem::take(&mut self.journal);
                core.parameters = estimator;
                core.reference_poses = poses;
                *self = core;
                Outcome {
                    command: controller::input(&Pose::zeros(), &self.reference_input),
                    predicted_force: self.reference_forces,
                    status: STATUS_INITIALIZED,
                    repeat: false,
                    text,
                }
            }
            Err(e) => Outcome {
                command: *self.controller.input(),
                predicted_force: Pistons::repeat(f64::NAN),
                status: STATUS_MODEL_FAILURE,
                repeat: true,
                text: format!("new fraction: nominal model with {theta:?} refused ({e}); kept"),
            },
        }
    }

    /// One correction iteration. On a nominal-model failure the controller is rolled back and
    /// the command held (status 6).
    fn step(&mut self, entry: Entry) -> Outcome {
        let obs = entry.observation();
        let new_fraction = entry.new_fraction;
        self.journal.push(entry);
        if new_fraction {
            self.latency.clear();
            return self.next_fraction();
        }
        let u = *self.controller.input();
        if self.latency.hold(obs.kill) {
            return Outcome {
                command: u,
                predicted_force: Pistons::repeat(f64::NAN),
                status: status_code(controller::Status::RepeatMeasurement),
                repeat: true,
                text: format!(
                    "waiting for the registration after the last correction (measurement_latency \
                     {}: {} more step(s))",
                    self.latency.steps(),
                    self.latency.waiting()
                ),
            };
        }
        let model = Memo::new(&self.nominal, self.config.exact_output_jacobian);
        match face::step_or_roll_back(&mut self.controller, &model, &obs) {
            Ok(out) => {
                self.latency.stepped(out.command != u, obs.kill);
                // Eq. (7-37): the last registration of the fraction, with the estimate after
                // it and the input it was taken under.
                if let Some(x) = out.estimate {
                    if obs.valid.iter().any(|&v| v) && !obs.kill {
                        self.last_registration = Some((x, u, obs.poses.clone(), obs.valid.clone()));
                    }
                }
                Outcome {
                    command: out.command,
                    predicted_force: out.predicted_force,
                    status: status_code(out.status),
                    repeat: out.repeat_measurement,
                    text: status_text(out.status).to_string(),
                }
            }
            Err(e) => Outcome {
                command: u,
                predicted_force: Pistons::repeat(f64::NAN),
                status: STATUS_MODEL_FAILURE,
                repeat: true,
                text: format!("model failure, command held: {e}"),
            },
        }
    }

    /// Rebuild from the configuration and replay the journal (deserialization).
    fn replay(config: Config, journal: Vec<Entry>) -> Result<Self, ModelError> {
        let mut core = Core::build(config)?;
        for e in journal {
            core.step(e);
        }
        Ok(core)
    }
}

/// The nominal model with its last equilibrium remembered, for one iteration, and `C_k` by
/// `exact_output_jacobian` ([`face::Remembered`], shared with `cradle`'s monolithic runner).
type Memo<'a> = face::Remembered<'a, Nominal>;

/// Serialized form of [`Core`]: the configuration and the journal (see the crate docs).
#[derive(Serialize, Deserialize)]
struct Journal {
    config: Config,
    journal: Vec<Entry>,
}

impl Serialize for Core {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        Journal {
            config: self.config.clone(),
            journal: self.journal.clone(),
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for Core {
    /// Checks the journal ([`Journal::validate`]) before it is replayed: a damaged state is
    /// an error naming what is wrong, never a panic inside the replay.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let j = Journal::deserialize(d)?;
        j.validate().map_err(fmu_runtime::ffi::invalid_state)?;
        Core::replay(j.config, j.journal).map_err(fmu_runtime::ffi::invalid_state)
    }
}

impl Journal {
    /// What [`Core::replay`] relies on: a configuration that [`Config::from_vars`] could
    /// have made ([`Config::validate`]) and entries with one pose and one validity flag per
    /// ROI in use, every number finite (the runtime refuses non-finite inputs).
    fn validate(&self) -> Result<(), String> {
        self.config
            .validate()
            .map_err(|e| format!("controller configuration: {e}"))?;
        let n = self.config.rois.len();
        for (k, e) in self.journal.iter().enumerate() {
            let bad = |what: String| Err(format!("controller journal entry {k}: {what}"));
            if e.poses.len() != n || e.valid.len() != n {
                return bad(format!(
                    "{} poses and {} validity flags for {n} ROIs in use",
                    e.poses.len(),
                    e.valid.len()
                ));
            }
            let finite = e.poses.iter().flatten().all(|v| v.is_finite())
                && e.forces.iter().all(|v| v.is_finite())
                && e.couch.iter().all(|v| v.is_finite());
            if !finite {
                return bad("a pose, force or couch pose is not finite".into());
            }
        }
        Ok(())
    }
}

/// The controller behind `Controller.fmu`. Before initialization there is only the resource
/// folder.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ControllerFmu {
    resources: Option<PathBuf>,
    core: Option<Core>,
    /// The core as [`Core::build`] makes it for a configuration (nominal model with its mesh
    /// and ray-cast hierarchy, the tables, the reference input of Eq. 7-38, the controller
    /// started there), kept across fmi2Reset: a trial after a reset with the same parameters
    /// starts from a copy of it instead of building it again. `Core::build` is a pure
    /// function of the configuration (compared bit for bit), so the copy is the core it would
    /// build. Not serialized (a serialized state rebuilds its core from its configuration).
    #[serde(skip)]
    built: Kept<Mutex<Core>>,
}

impl ControllerFmu {
    /// The nominal model (after initialization), e.g. to compute the reference output.
    pub fn nominal_model(&self) -> Option<&Patient> {
        self.core.as_ref().map(|c| &c.nominal.patient)
    }

    /// The library's controller (after initialization): settings, estimate, current input.
    pub fn controller(&self) -> Option<&Controller> {
        self.core.as_ref().map(|c| &c.controller)
    }

    /// The input currently commanded, `u_k = [u^c, u^m]` (after initialization).
    pub fn command(&self) -> Option<controller::Input> {
        self.controller().map(|c| *c.input())
    }
}

impl ControllerVars {
    fn entry(&self, rois: &[usize]) -> Entry {
        let all = [
            [
                self.measured_body_rx,
                self.measured_body_ry,
                self.measured_body_rz,
                self.measured_body_tx,
                self.measured_body_ty,
                self.measured_body_tz,
            ],
            [
                self.measured_c5_rx,
                self.measured_c5_ry,
                self.measured_c5_rz,
                self.measured_c5_tx,
                self.measured_c5_ty,
                self.measured_c5_tz,
            ],
            [
                self.measured_c2_rx,
                self.measured_c2_ry,
                self.measured_c2_rz,
                self.measured_c2_tx,
                self.measured_c2_ty,
                self.measured_c2_tz,
            ],
            [
                self.measured_skull_rx,
                self.measured_skull_ry,
                self.measured_skull_rz,
                self.measured_skull_tx,
                self.measured_skull_ty,
                self.measured_skull_tz,
            ],
        ];
        let valid = [
            self.valid_body,
            self.valid_c5,
            self.valid_c2,
            self.valid_skull,
        ];
        Entry {
            poses: rois.iter().map(|&i| all[i]).collect(),
            valid: rois.iter().map(|&i| valid[i]).collect(),
            forces: [
                self.force_1,
                self.force_2,
                self.force_3,
                self.force_4,
                self.force_5,
                self.force_6,
                self.force_7,
                self.force_8,
            ],
            couch: self.couch_pose(),
            kill: self.kill_switch,
            new_fraction: self.new_fraction,
        }
    }

    /// The planned poses `planned_<roi>_<axis>` of all four ROIs (body, c5, c2, skull).
    fn planned(&self) -> [[f64; 6]; 4] {
        [
            [
                self.planned_body_rx,
                self.planned_body_ry,
                self.planned_body_rz,
                self.planned_body_tx,
                self.planned_body_ty,
                self.planned_body_tz,
            ],
            [
                self.planned_c5_rx,
                self.planned_c5_ry,
                self.planned_c5_rz,
                self.planned_c5_tx,
                self.planned_c5_ty,
                self.planned_c5_tz,
            ],
            [
                self.planned_c2_rx,
                self.planned_c2_ry,
                self.planned_c2_rz,
                self.planned_c2_tx,
                self.planned_c2_ty,
                self.planned_c2_tz,
            ],
            [
                self.planned_skull_rx,
                self.planned_skull_ry,
                self.planned_skull_rz,
                self.planned_skull_tx,
                self.planned_skull_ty,
                self.planned_skull_tz,
            ],
        ]
    }

    /// The reference poses of all four ROIs (body, c5, c2, skull).
    fn set_reference(&mut self, r: &[[f64; 6]; 4]) {
        [
            &mut self.reference_body_rx,
            &mut self.reference_body_ry,
            &mut self.reference_body_rz,
            &mut self.reference_body_tx,
            &mut self.reference_body_ty,
            &mut self.reference_body_tz,
        ]
        .into_iter()
        .zip(r[0])
        .for_each(|(o, v)| *o = v);
        [
            &mut self.reference_c5_rx,
            &mut self.reference_c5_ry,
            &mut self.reference_c5_rz,
            &mut self.reference_c5_tx,
            &mut self.reference_c5_ty,
            &mut self.reference_c5_tz,
        ]
        .into_iter()
        .zip(r[1])
        .for_each(|(o, v)| *o = v);
        [
            &mut self.reference_c2_rx,
            &mut self.reference_c2_ry,
            &mut self.reference_c2_rz,
            &mut self.reference_c2_tx,
            &mut self.reference_c2_ty,
            &mut self.reference_c2_tz,
        ]
        .into_iter()
        .zip(r[2])
        .for_each(|(o, v)| *o = v);
        [
            &mut self.reference_skull_rx,
            &mut self.reference_skull_ry,
            &mut self.reference_skull_rz,
            &mut self.reference_skull_tx,
            &mut self.reference_skull_ty,
            &mut self.reference_skull_tz,
        ]
        .into_iter()
        .zip(r[3])
        .for_each(|(o, v)| *o = v);
    }

    fn couch_pose(&self) -> [f64; 6] {
        [
            self.couch_rx,
            self.couch_ry,
            self.couch_rz,
            self.couch_tx,
            self.couch_ty,
            self.couch_tz,
        ]
    }

    fn pistons(&self) -> [f64; ACTUATORS] {
        [
            self.piston_1,
            self.piston_2,
            self.piston_3,
            self.piston_4,
            self.piston_5,
            self.piston_6,
            self.piston_7,
            self.piston_8,
        ]
    }

    fn couch_command(&self) -> [f64; 6] {
        [
            self.couch_command_rx,
            self.couch_command_ry,
            self.couch_command_rz,
            self.couch_command_tx,
            self.couch_command_ty,
            self.couch_command_tz,
        ]
    }

    fn predicted_forces(&self) -> [f64; ACTUATORS] {
        [
            self.predicted_force_1,
            self.predicted_force_2,
            self.predicted_force_3,
            self.predicted_force_4,
            self.predicted_force_5,
            self.predicted_force_6,
            self.predicted_force_7,
            self.predicted_force_8,
        ]
    }

    /// Write an outcome, with the face's own safety net: every output finite (a non-finite
    /// value keeps the previous output), pistons in [0, 1] ([`face::safe_command`]), and with
    /// the kill switch pistons 0 and the couch commanded to its current pose (if that is
    /// finite).
    fn set_outputs(&mut self, o: &Outcome) {
        let previous = controller::input(
            &Pose::from(self.couch_command()),
            &Pistons::from(self.pistons()),
        );
        let command = face::safe_command(&previous, &o.command);
        let mut couch: [f64; 6] = controller::couch_command_of(&command).into();
        let mut pistons: [f64; ACTUATORS] = controller::pistons_of(&command).into();
        let mut forces: [f64; ACTUATORS] =
            face::finite_or_previous(&Pistons::from(self.predicted_forces()), &o.predicted_force)
                .into();
        if self.kill_switch {
            pistons = [0.0; ACTUATORS];
            forces = [0.0; ACTUATORS];
            let pose = self.couch_pose();
            if pose.iter().all(|v| v.is_finite()) {
                couch = pose;
            }
        }
        [
            &mut self.couch_command_rx,
            &mut self.couch_command_ry,
            &mut self.couch_command_rz,
            &mut self.couch_command_tx,
            &mut self.couch_command_ty,
            &mut self.couch_command_tz,
        ]
        .into_iter()
        .zip(couch)
        .for_each(|(o, v)| *o = v);
        [
            &mut self.piston_1,
            &mut self.piston_2,
            &mut self.piston_3,
            &mut self.piston_4,
            &mut self.piston_5,
            &mut self.piston_6,
            &mut self.piston_7,
            &mut self.piston_8,
        ]
        .into_iter()
        .zip(pistons)
        .for_each(|(o, v)| *o = v);
        [
            &mut self.predicted_force_1,
            &mut self.predicted_force_2,
            &mut self.predicted_force_3,
            &mut self.predicted_force_4,
            &mut self.predicted_force_5,
            &mut self.predicted_force_6,
            &mut self.predicted_force_7,
            &mut self.predicted_force_8,
        ]
        .into_iter()
        .zip(forces)
        .for_each(|(o, v)| *o = v);
        self.status = if self.kill_switch {
            status_code(Status::Released)
        } else {
            o.status
        };
        self.repeat_measurement = o.repeat && !self.kill_switch;
        self.status_text.clone_from(&o.text);
    }
}

impl fmu_runtime::Model for ControllerFmu {
    type Vars = ControllerVars;
    const INFO: ModelInfo = ModelInfo {
        model_name: "Controller",
        model_identifier: "Controller",
        description:
            "Intrafraction controller (thesis Ch. 7): per correction iteration, EKF on the \
                      registered ROI poses, linearisation of the anatomy + membrane nominal model, \
                      constrained QP with clamping-force correction (Table 7-1) and a safety \
                      layer; outputs the couch command and the eight piston inputs. Starts at the \
                      Eq. (7-38) reference input.",
        default_step: 1.0,
        default_stop: 5.0,
    };

    fn new(_vars: &ControllerVars, resources: Option<&Path>) -> Result<Self, ModelError> {
        Ok(ControllerFmu {
            resources: resources.map(Path::to_path_buf),
            core: None,
            built: Kept::default(),
        })
    }

    /// A fresh model that keeps the core built for the last configuration.
    fn reset(&mut self, vars: &ControllerVars, resources: Option<&Path>) -> Result<(), ModelError> {
        let built = std::mem::take(&mut self.built);
        *self = Self::new(vars, resources)?;
        self.built = built;
        Ok(())
    }

    fn exit_initialization(&mut self, vars: &mut ControllerVars) -> Result<(), ModelError> {
        let r = self.initialise(vars);
        if r.is_err() {
            vars.status = STATUS_REFUSED;
        }
        r
    }

    fn do_step(&mut self, _t: f64, _h: f64, vars: &mut ControllerVars) -> Result<(), ModelError> {
        let core = self
            .core
            .as_mut()
            .ok_or_else(|| ModelError::Error("controller: do_step before initialization".into()))?;
        let entry = vars.entry(&core.config.rois);
        let outcome = core.step(entry);
        vars.set_outputs(&outcome);
        let p = &core.nominal.patient.parameters;
        vars.estimated_neck_length_scale = p.neck_length_scale;
        vars.estimated_head_mass = p.head_mass;
        vars.iteration += 1;
        Ok(())
    }

    /// A decoded FMU state (its journal was checked before the replay, [`Journal::validate`]):
    /// after initialization there is a core, its configuration is the one the parameters
    /// make, and `iteration` counts the journal's steps.
    fn validate(&self, vars: &ControllerVars, initialized: bool) -> Result<(), String> {
        let Some(core) = &self.core else {
            return if initialized {
                Err("controller: an initialized state without the controller".into())
            } else {
                Ok(())
            };
        };
        let described = Config::from_vars(vars, core.config.resources.as_deref())
            .map_err(|e| format!("controller: {e}"))?;
        if described != core.config {
            return Err("controller: configuration is not the one the parameters make".into());
        }
        if usize::try_from(vars.iteration).ok() != Some(core.journal.len()) {
            return Err(format!(
                "controller: iteration = {} but the journal holds {} steps",
                vars.iteration,
                core.journal.len()
            ));
        }
        Ok(())
    }

    /// A deserialized state keeps (shares) this instance's built core for later resets.
    fn deserialized(
        &mut self,
        instance: &Self,
        _resources: Option<&Path>,
    ) -> Result<(), ModelError> {
        self.built = instance.built.clone();
        Ok(())
    }

    /// Writes the no-slip tables on the membrane crate's default grid (the same file as
    /// `Membrane.fmu`'s `model` = 1), deterministic.
    fn write_resources(dir: &Path) -> Result<(), String> {
        write_tables(dir, &TableSpec::default())
    }
}

impl ControllerFmu {
    fn initialise(&mut self, vars: &mut ControllerVars) -> Result<(), ModelError> {
        let config = Config::from_vars(vars, self.resources.as_deref())?;
        let built = self
            .built
            .get_or_try_insert(&config, || Core::build(config.clone()).map(Mutex::new))?;
        let core = built.lock().unwrap_or_else(PoisonError::into_inner).clone();
        let init = Outcome {
            command: controller::input(&Pose::zeros(), &core.reference_input),
            predicted_force: core.reference_forces,
            status: STATUS_INITIALIZED,
            repeat: false,
            text: "initialized: reference input of Eq. (7-38)".into(),
        };
        // The initial outputs are the reference input whatever the inputs say.
        let kill = std::mem::replace(&mut vars.kill_switch, false);
        vars.set_outputs(&init);
        vars.kill_switch = kill;
        vars.reference_residual = core.reference_residual;
        vars.estimated_neck_length_scale = core.nominal.patient.parameters.neck_length_scale;
        vars.estimated_head_mass = core.nominal.patient.parameters.head_mass;
        vars.set_reference(&core.reference_poses);
        vars.iteration = 0;
        self.core = Some(core);
        Ok(())
    }
}

/// Generates and writes the no-slip table file for grid `spec` into `dir`.
pub fn write_tables(dir: &Path, spec: &TableSpec) -> Result<(), String> {
    let tables = MechanicsTables::generate(Contact::NoSlip, spec)
        .map_err(|e| format!("generating the no-slip tables: {e}"))?;
    table_file::save(&tables, &dir.join(NO_SLIP_TABLES)).map_err(|e| e.to_string())?;
    let mut bytes = Vec::new();
    table_file::write_tables_binary(&tables, &mut bytes).map_err(|e| e.to_string())?;
    std::fs::write(dir.join(NO_SLIP_TABLES_BINARY), bytes).map_err(|e| e.to_string())
}

fmu_runtime::export_fmu!(ControllerFmu);

#[cfg(test)]
mod tests;
