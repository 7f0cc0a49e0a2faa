//! The intrafraction controller of the adaptive head-and-neck immobilisation device (thesis Ch. 7).
//!
//! Each iteration of the alignment procedure (Fig. 7-1): registration `z_k` -> fusion of repeats
//! (Eqs. 7-12..7-15) -> extended Kalman filter (App. F) -> linearisation (Eq. 7-5) -> QP
//! (Table 7-1) or bounded least squares (Eq. 7-26) -> safety layer -> command `u_{k+1}`. The
//! physics is reached through the [`NominalModel`] trait. Units SI; a pose is
//! `[rx, ry, rz, tx, ty, tz]` (Eq. 6-8). Data flow and modelling choices: `docs/controller.md`.
//!
//! Modules: [`control`] the QPs, [`controller`] one iteration, [`estimation`] parameters
//! between fractions (Section 7-4), [`face`] what the FMU does besides FMI, [`fusion`] repeats,
//! [`linear`] `A..D`, `M_k`, `N_k`, [`model`] the model trait, [`observer`] the EKF, [`params`]
//! weights and settings, [`safety`] limits and status, [`synthetic`] an affine test model.

#![forbid(unsafe_code)]

pub mod control;
pub mod controller;
pub mod estimation;
pub mod face;
pub mod fusion;
pub mod linear;
pub mod model;
pub mod observer;
pub mod params;
pub mod safety;
pub mod synthetic;

pub use control::{
    bounded_least_squares, force_correction, minimum_norm_correction, KktResiduals, QpOutcome,
    QpSolution, TrackingProblem,
};
pub use controller::{Controller, ControllerError, Observation, StepOutput};
pub use estimation::{BodyOffset, FractionUpdate, ObservabilityReport, ParameterEstimator};
pub use fusion::RegistrationFusion;
pub use linear::{force_sensitivity, Linearisation, NormalForm};
pub use model::{
    block_output_jacobian, Equilibrium, Forces, ModelError, NominalModel, ParametricModel, Roi,
};
pub use observer::StateEstimator;
pub use params::{Options, ParameterError, Settings};
pub use safety::{Limits, Safety, SafetyReport, Status};

use nalgebra::{DMatrix, DVector, Matrix6, SVector, Vector5};

/// Number of generalised coordinates of the neck model, `q` (Section 6-2).
pub const JOINTS: usize = 5;
/// Number of membrane actuators, `u^m` (Section 5-1).
pub const ACTUATORS: usize = 8;
/// Number of side actuators (three opposing pairs), selected by `S_N` (Eq. 7-29 text).
pub const SIDE_ACTUATORS: usize = 6;
/// Dimension of the state `x = [p^c, p^b, q]`, Eq. (7-1).
pub const STATE_DIM: usize = 17;
/// Dimension of the input `u = [u^c, u^m]`, Eq. (7-2).
pub const INPUT_DIM: usize = 14;

/// A pose `[rx, ry, rz, tx, ty, tz]` in rad and m, Eq. (6-8).
pub use common::Pose;
/// Generalised coordinates of the neck `q` (2 prismatic in m, 3 revolute in rad), Section 6-2.
pub type Joints = Vector5<f64>;
/// One value per membrane actuator: piston inputs `u^m` in [0, 1] or forces in N.
pub type Pistons = SVector<f64, ACTUATORS>;
/// State `x = [p^c, p^b, q]`, Eq. (7-1).
pub type State = SVector<f64, STATE_DIM>;
/// Input `u = [u^c, u^m]`, Eq. (7-2).
pub type Input = SVector<f64, INPUT_DIM>;

/// Assemble the state of Eq. (7-1) from couch pose, body offset and joint coordinates.
pub fn state(couch: &Pose, body: &Pose, q: &Joints) -> State {
    let mut x = State::zeros();
    x.fixed_rows_mut::<6>(0).copy_from(couch);
    x.fixed_rows_mut::<6>(6).copy_from(body);
    x.fixed_rows_mut::<5>(12).copy_from(q);
    x
}

/// Couch pose `p^c` of a state.
pub fn couch_of(x: &State) -> Pose {
    x.fixed_rows::<6>(0).into_owned()
}

/// Body offset `p^b` of a state.
pub fn body_of(x: &State) -> Pose {
    x.fixed_rows::<6>(6).into_owned()
}

/// Joint coordinates `q` of a state.
pub fn joints_of(x: &State) -> Joints {
    x.fixed_rows::<5>(12).into_owned()
}

/// Assemble the input of Eq. (7-2) from couch command and piston inputs.
pub fn input(couch: &Pose, pistons: &Pistons) -> Input {
    let mut u = Input::zeros();
    u.fixed_rows_mut::<6>(0).copy_from(couch);
    u.fixed_rows_mut::<8>(6).copy_from(pistons);
    u
}

/// Couch command `u^c` of an input.
pub fn couch_command_of(u: &Input) -> Pose {
    u.fixed_rows::<6>(0).into_owned()
}

/// Piston inputs `u^m` of an input.
pub fn pistons_of(u: &Input) -> Pistons {
    u.fixed_rows::<8>(6).into_owned()
}

/// The largest 3D rotation (deg) and translation (mm) error over the ROIs of the stacked poses
/// `r` (reference) and `y` (actual), six rows per ROI (App. B-3): the figures the thesis reports
/// and the tests compare with it.
pub fn errors_3d(r: &DVector<f64>, y: &DVector<f64>) -> (f64, f64) {
    let e = r - y;
    let n = e.len() / 6;
    let rot = (0..n)
        .map(|i| e.rows(6 * i, 3).norm().to_degrees())
        .fold(0.0, f64::max);
    let tra = (0..n)
        .map(|i| e.rows(6 * i + 3, 3).norm() * 1e3)
        .fold(0.0, f64::max);
    (rot, tra)
}

/// The ROIs of a registration `z` that an update can use, of the model's `n_rois`: flagged
/// `valid` and finite (shared by the intrafraction EKF and the parameter update).
pub(crate) fn usable_rois(n_rois: usize, z: &[Pose], valid: &[bool]) -> Vec<usize> {
    (0..n_rois)
        .filter(|&i| {
            i < z.len()
                && valid.get(i).copied().unwrap_or(false)
                && z[i].iter().all(|v| v.is_finite())
        })
        .collect()
}

/// The poses `z[i]` of the ROIs `used`, stacked.
pub(crate) fn stacked(z: &[Pose], used: &[usize]) -> DVector<f64> {
    let mut zv = DVector::zeros(6 * used.len());
    for (k, &i) in used.iter().enumerate() {
        zv.rows_mut(6 * k, 6).copy_from(&z[i]);
    }
    zv
}

/// `n` copies of the 6 x 6 block `r` on the diagonal (the covariance, or information, of `n`
/// stacked ROI registrations).
pub(crate) fn block_diagonal(r: &Matrix6<f64>, n: usize) -> DMatrix<f64> {
    let mut out = DMatrix::zeros(6 * n, 6 * n);
    for k in 0..n {
        out.view_mut((6 * k, 6 * k), (6, 6)).copy_from(r);
    }
    out
}

#[cfg(test)]
pub(crate) mod testutil {
    //! Shared fixtures: the synthetic model at a misaligned configuration.
    use super::*;
    use crate::model::NominalModel;
    use crate::synthetic::LinearModel;
    use rand::Rng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::StandardNormal;

    /// A standard normal draw.
    pub fn n(rng: &mut ChaCha8Rng) -> f64 {
        rng.sample(StandardNormal)
    }

    /// The equilibrium input `u0 = [0, u_ref]` and its state with body offset `pb` (Eq. 7-4).
    pub fn true_state(model: &LinearModel, u: &Input, pb: &Pose) -> State {
        let eq = model
            .equilibrium(&couch_command_of(u), pb, &pistons_of(u))
            .unwrap();
        state(&couch_command_of(u), pb, &eq.q)
    }

    /// A body offset drawn from Eq. (7-39) `diag(0, 0, 1 deg^2, 5 mm^2, 5 mm^2, 0)`, scaled.
    pub fn body_offset(rng: &mut ChaCha8Rng, scale: f64) -> Pose {
        Pose::new(
            0.0,
            0.0,
            scale * 1f64.to_radians() * n(rng),
            scale * 5f64.sqrt() * 1e-3 * n(rng),
            scale * 5f64.sqrt() * 1e-3 * n(rng),
            0.0,
        )
    }

    /// The reference input `[0, u_ref]`.
    pub fn u0(model: &LinearModel) -> Input {
        input(&Pose::zeros(), &model.u_ref)
    }
}
