//! Extended Kalman filter on `x = [p^c, p^b, q]`, Section 7-3-3 and Appendix F.
//!
//! Predict with the input applied since the last update, `x^- = f(x, u)` (Eq. 7-4) and
//! `P^- = F P F^T + Q` with `F = df/dx = A_k` (Eq. 7-30, F-1). Update with the valid ROIs only:
//! their 6-row blocks of `z`, `g(x^-)`, `H = dg/dx` and `R` are selected, the others are absent
//! (Eq. 7-13). The covariance update uses the Joseph form
//! `P = (I - K H) P^- (I - K H)^T + K R K^T`, algebraically equal to App. F's `(I - K H) P^-`
//! for the optimal gain but symmetric and positive semidefinite in floating point.

use nalgebra::{DMatrix, DVector, Matrix6, SMatrix};

use crate::linear::Linearisation;
use crate::model::{ModelError, NominalModel};
use crate::{Input, Pose, State, STATE_DIM};

type Cov = SMatrix<f64, STATE_DIM, STATE_DIM>;

/// The state estimate `x_hat`, `P`.
#[derive(Debug, Clone, PartialEq)]
pub struct StateEstimator {
    pub x: State,
    pub p: Cov,
    pub q: Cov,
    pub r_roi: Matrix6<f64>,
}

impl StateEstimator {
    pub fn new(x0: State, p0: Cov, q: Cov, r_roi: Matrix6<f64>) -> Self {
        Self {
            x: x0,
            p: p0,
            q,
            r_roi,
        }
    }

    /// Prediction after the input `u` was applied, App. F.
    pub fn predict<M: NominalModel + ?Sized>(
        &mut self,
        model: &M,
        u: &Input,
    ) -> Result<(), ModelError> {
        let couch = crate::couch_command_of(u);
        let body = crate::body_of(&self.x);
        let eq = model.equilibrium(&couch, &body, &crate::pistons_of(u))?;
        // F_k = df/dx at (x_hat_{k-1|k-1}, u), Eq. (F-1): only d q_eq / d p^b is non-trivial.
        let lin = Linearisation::from_jacobians(&eq, DMatrix::zeros(0, STATE_DIM));
        self.x = crate::state(&couch, &body, &eq.q);
        self.p = lin.a * self.p * lin.a.transpose() + self.q;
        self.p = (self.p + self.p.transpose()) * 0.5;
        Ok(())
    }

    /// Measurement update with the ROIs where `valid[i]` and `z[i]` is finite. Returns the
    /// number of ROIs used. With none, the estimate is unchanged.
    pub fn update<M: NominalModel + ?Sized>(
        &mut self,
        model: &M,
        u: &Input,
        z: &[Pose],
        valid: &[bool],
    ) -> Result<usize, ModelError> {
        let used: Vec<usize> = (0..model.rois().len())
            .filter(|&i| {
                i < z.len()
                    && valid.get(i).copied().unwrap_or(false)
                    && z[i].iter().all(|v| v.is_finite())
            })
            .collect();
        if used.is_empty() {
            return Ok(0);
        }
        let rows: Vec<usize> = used.iter().flat_map(|&i| 6 * i..6 * i + 6).collect();
        let h = model.output_jacobian(&self.x, u).select_rows(&rows);
        let y = model.output(&self.x, u).select_rows(&rows);
        let mut zv = DVector::zeros(rows.len());
        for (k, &i) in used.iter().enumerate() {
            zv.rows_mut(6 * k, 6).copy_from(&z[i]);
        }
        let innovation = zv - y;
        let m = rows.len();
        let mut r = DMatrix::zeros(m, m);
        for k in 0..used.len() {
            r.view_mut((6 * k, 6 * k), (6, 6)).copy_from(&self.r_roi);
        }
        let pd = DMatrix::from_column_slice(STATE_DIM, STATE_DIM, self.p.as_slice());
        let ph = &pd * h.transpose();
        let s = &h * &ph + &r;
        let chol = s
            .cholesky()
            .ok_or_else(|| ModelError("innovation covariance not positive definite".into()))?;
        // K = P H^T S^-1
        let k = chol.solve(&ph.transpose()).transpose();
        let dx = &k * innovation;
        for i in 0..STATE_DIM {
            self.x[i] += dx[i];
        }
        let ikh = DMatrix::identity(STATE_DIM, STATE_DIM) - &k * &h;
        let pn = &ikh * pd * ikh.transpose() + &k * r * k.transpose();
        self.p = Cov::from_iterator(pn.iter().copied());
        self.p = (self.p + self.p.transpose()) * 0.5;
        Ok(used.len())
    }
}
