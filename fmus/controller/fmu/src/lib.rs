//! FMU face of the intrafraction controller (thesis Ch. 7): the variables of `Controller.fmu` and
//! their mapping onto the [`controller`] library, with the monolithic [`patient`] model as the
//! nominal model (Eq. 7-4).
//!
//! `fmi2ExitInitializationMode` builds the nominal model, solves the Eq. (7-38) reference input
//! and starts the controller there (Section 7-5-1 step 1); each `fmi2DoStep` is one correction
//! iteration (steps 4-7, [`controller::Controller::step`]). `status` (0 initialized .. 7
//! refused) and `status_text` report the outcome. Data flow, the status table and the choices
//! of the face: `docs/controller-fmu.md`. Modules: `config` (the checked parameters),
//! `iteration` (the initialized controller, one iteration, the journal), `vars` (inputs and
//! outputs).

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

mod config;
mod iteration;
mod vars;
use config::*;
use iteration::*;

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
