//! The controller's view of the patient: the nominal model of Eq. (7-4).
//!
//! The controller never integrates physics itself. It asks a [`NominalModel`] for the ROI poses
//! `y = g(x, u)`, the equilibrium `q_eq(u^c, p^b, u^m)` with its Jacobians, and the actuator
//! forces `F(q, u^m)` with theirs. The monolithic anatomy (Ch. 6) + membrane (Ch. 5) model
//! implements this trait; [`crate::synthetic::LinearModel`] is an affine stand-in for tests.

use nalgebra::{DMatrix, DVector, Matrix5x6, Matrix6x5, SMatrix};

use crate::{Input, Joints, Pistons, Pose, State, ACTUATORS, JOINTS, STATE_DIM};

/// The regions of interest that can be registered (Section 7-5-2, Fig. 7-6).
pub use common::Roi;

/// Failure of the nominal model (e.g. the equilibrium search did not converge, Section 7-5-1 2c).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("nominal model: {0}")]
pub struct ModelError(pub String);

/// The equilibrium `q_eq(u^c, p^b, u^m)` and its Jacobians, Eqs. (6-24), (7-4), (7-5).
#[derive(Debug, Clone, PartialEq)]
pub struct Equilibrium {
    /// Equilibrium joint coordinates `q_eq`.
    pub q: Joints,
    /// `d q_eq / d u^c` (5x6): the couch rotation changes the direction of gravity.
    pub d_couch: Matrix5x6<f64>,
    /// `d q_eq / d p^b` (5x6).
    pub d_body: Matrix5x6<f64>,
    /// `d q_eq / d u^m` (5x8); rank 5 with the three opposing side pairs in its null space
    /// (Eq. 7-18).
    pub d_pistons: SMatrix<f64, JOINTS, ACTUATORS>,
}

/// The actuator forces `F(q, u^m)` (Eq. 5-13) and their partial derivatives (Eq. 7-27).
#[derive(Debug, Clone, PartialEq)]
pub struct Forces {
    /// Clamping force of each actuator, N (positive = pressing on the head).
    pub force: Pistons,
    /// `dF / dq` (8x5) at constant piston inputs.
    pub d_joints: SMatrix<f64, ACTUATORS, JOINTS>,
    /// `dF / du^m` (8x8) at constant joint coordinates.
    pub d_pistons: SMatrix<f64, ACTUATORS, ACTUATORS>,
}

/// The nominal model of the alignment process, Eq. (7-4).
///
/// `f(x, u) = [u^c, p^b, q_eq(u^c, p^b, u^m)]` is fixed by the thesis and built by the controller
/// from [`NominalModel::equilibrium`]; the implementer supplies the physics.
///
/// Contract: all methods are pure (same arguments, same result); the ROI order of
/// [`NominalModel::rois`] is the order of the 6-row blocks of every output and Jacobian.
pub trait NominalModel {
    /// The measured ROIs, in the order of the output blocks (n = 1..4).
    fn rois(&self) -> &[Roi];

    /// Stacked ROI poses `y = g(x, u)`, 6 per ROI: `p^c + p^b + c_i(q)` with the pose sum of
    /// Eq. (7-3), Eq. (7-4).
    fn output(&self, x: &State, u: &Input) -> DVector<f64>;

    /// Geometric Jacobians `J_i = d c_i / d q` (6x5) of the ROIs at `q`, Eq. (6-14).
    fn kinematic_jacobians(&self, q: &Joints) -> Vec<Matrix6x5<f64>>;

    /// `C_k = dg/dx` (6n x 17). Default: the block structure `[I_6 I_6 J_i]` of Eq. (7-5)
    /// ([`block_output_jacobian`]); override it if the pose sum of Eq. (7-3) should be
    /// differentiated exactly.
    fn output_jacobian(&self, x: &State, _u: &Input) -> DMatrix<f64> {
        block_output_jacobian(self, x)
    }

    /// Equilibrium `q_eq(u^c, p^b, u^m)` and its Jacobians, Eqs. (7-4), (7-5).
    fn equilibrium(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
    ) -> Result<Equilibrium, ModelError>;

    /// [`NominalModel::equilibrium`] searched from `start` (the controller passes its current
    /// estimate of `q`). Where the potential has more than one minimum (soft membranes near
    /// their limit point can hold the head nodded as well as upright), the equilibrium that
    /// matters is the one the patient is in, i.e. the one reached from where the head is, not
    /// from a fixed start: the plant moves continuously from its last equilibrium.
    /// Default: ignores `start`.
    fn equilibrium_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Equilibrium, ModelError> {
        let _ = start;
        self.equilibrium(couch, body, pistons)
    }

    /// [`NominalModel::equilibrium_near`] for the correction only: the gain `M_k = C_k B_k`
    /// and `N_k` (Eqs. 7-25, 7-27) need `d_couch` and `d_pistons`, not `d_body` (which only
    /// the EKF's prediction uses). Implementations may skip `d_body` and return zeros there.
    /// Default: the full [`NominalModel::equilibrium_near`].
    fn equilibrium_for_correction_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Equilibrium, ModelError> {
        self.equilibrium_near(couch, body, pistons, start)
    }

    /// Only the equilibrium point of [`NominalModel::equilibrium_near`], without its
    /// Jacobians (the controller's step check asks for several). Implementations should
    /// refuse (`Err`) when no stable equilibrium is reached continuously from `start`: the
    /// step check then shortens the step. Default: drops the Jacobians.
    fn equilibrium_point_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Joints, ModelError> {
        Ok(self.equilibrium_near(couch, body, pistons, start)?.q)
    }

    /// Actuator forces `F(q, u^m)` and `dF/dq`, `dF/du^m`, Eqs. (5-13), (7-27). The forces do not
    /// depend on the couch input directly, only through `q`.
    fn forces(&self, q: &Joints, pistons: &Pistons) -> Result<Forces, ModelError>;

    /// [`NominalModel::forces`] with the head in the device at body offset `body`: the
    /// actuators' contacts with the head (Section 7-5-1 steps 2a, 2b: placement and ray cast)
    /// depend on where the body puts the head, so `F(q, u^m)` and its derivatives do too. The
    /// controller passes the body offset of the configuration it linearises at (the
    /// estimate's, after the update with the current registration; zero without observer,
    /// where `q_eq` is taken at zero offset as well), the one its equilibrium uses.
    /// Default: [`NominalModel::forces`] (for models whose forces do not depend on `p^b`).
    fn forces_at(&self, body: &Pose, q: &Joints, pistons: &Pistons) -> Result<Forces, ModelError> {
        let _ = body;
        self.forces(q, pistons)
    }
}

/// The block form `[I_6 I_6 J_i]` of `C_k` in Eq. (7-5), with the geometric Jacobians
/// `J_i` of [`NominalModel::kinematic_jacobians`] at the state's `q`.
pub fn block_output_jacobian<M: NominalModel + ?Sized>(model: &M, x: &State) -> DMatrix<f64> {
    let q = crate::joints_of(x);
    let jac = model.kinematic_jacobians(&q);
    let mut c = DMatrix::zeros(6 * jac.len(), STATE_DIM);
    for (i, j) in jac.iter().enumerate() {
        for r in 0..6 {
            c[(6 * i + r, r)] = 1.0;
            c[(6 * i + r, 6 + r)] = 1.0;
        }
        c.view_mut((6 * i, 12), (6, 5)).copy_from(j);
    }
    c
}

/// A nominal model with patient parameters `theta` (neck length, head mass, ...), Section 7-4.
pub trait ParametricModel: NominalModel {
    /// Names of the parameters, in the order of `theta`, with their unit, e.g. `"neck_length [m]"`.
    fn parameter_names(&self) -> Vec<String>;

    /// Nominal parameter values `theta_0`.
    fn nominal_parameters(&self) -> DVector<f64>;

    /// Output `y(x, u, theta)` of Eq. (7-37). Implementations should recompute the equilibrium
    /// `q_eq(u^c, p^b, u^m; theta)` rather than take `q` from `x`: a dynamic parameter such as the
    /// head mass acts on the output only through the equilibrium.
    fn output_with_parameters(
        &self,
        x: &State,
        u: &Input,
        theta: &DVector<f64>,
    ) -> Result<DVector<f64>, ModelError>;

    /// `d y / d theta` (6n x p). Default: central differences with step `1e-6 max(|theta_i|, 1e-3)`.
    fn parameter_jacobian(
        &self,
        x: &State,
        u: &Input,
        theta: &DVector<f64>,
    ) -> Result<DMatrix<f64>, ModelError> {
        let p = theta.len();
        let mut cols = Vec::with_capacity(p);
        for i in 0..p {
            let h = 1e-6 * theta[i].abs().max(1e-3);
            let mut tp = theta.clone();
            let mut tm = theta.clone();
            tp[i] += h;
            tm[i] -= h;
            let yp = self.output_with_parameters(x, u, &tp)?;
            let ym = self.output_with_parameters(x, u, &tm)?;
            cols.push((yp - ym) / (2.0 * h));
        }
        Ok(DMatrix::from_columns(&cols))
    }
}
