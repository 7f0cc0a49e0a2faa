//! Robust fusion of incomplete registrations, Eqs. (7-12)..(7-15).
//!
//! Repeated measurements of an unchanged pose (no correction in between) are stacked as
//! `z' = O' y + w'`; the pose is estimated by the minimum 2-norm least-squares solution
//! `y_hat = V_1 Sigma^-1 U_1^T z'` of the SVD of `O'`. The rows of an invalid or non-finite
//! registration are simply absent (`O_k` zeroes them, Eq. 7-13). ROIs never registered get
//! `y_hat = 0` from the minimum-norm solution and are reported as not covered, so that they
//! never drive a correction.

use nalgebra::DVector;

use crate::Pose;

/// Accumulates the registrations of one unchanged configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct RegistrationFusion {
    n_rois: usize,
    /// (ROI index, measured pose) of every valid registration.
    rows: Vec<(usize, Pose)>,
}

impl RegistrationFusion {
    pub fn new(n_rois: usize) -> Self {
        Self {
            n_rois,
            rows: Vec::new(),
        }
    }

    /// Forget all registrations (after a correction the pose has changed).
    pub fn clear(&mut self) {
        self.rows.clear();
    }

    /// Add one registration: `poses[i]` is used iff `valid[i]` and all its components are finite.
    pub fn push(&mut self, poses: &[Pose], valid: &[bool]) {
        for (i, (p, &v)) in poses.iter().zip(valid).enumerate().take(self.n_rois) {
            if v && p.iter().all(|c| c.is_finite()) {
                self.rows.push((i, *p));
            }
        }
    }

    /// ROIs registered at least once since the last [`Self::clear`].
    pub fn covered(&self) -> Vec<bool> {
        let mut c = vec![false; self.n_rois];
        for (i, _) in &self.rows {
            c[*i] = true;
        }
        c
    }

    /// Number of stacked registrations of ROI `i`.
    pub fn count(&self, roi: usize) -> usize {
        self.rows.iter().filter(|(i, _)| *i == roi).count()
    }

    /// `y_hat` of Eq. (7-15) (6n), via the SVD of `O'`.
    pub fn estimate(&self) -> DVector<f64> {
        let n = 6 * self.n_rois;
        let m = 6 * self.rows.len();
        if m == 0 {
            return DVector::zeros(n);
        }
        let mut o = nalgebra::DMatrix::zeros(m, n);
        let mut z = DVector::zeros(m);
        for (k, (i, p)) in self.rows.iter().enumerate() {
            for r in 0..6 {
                o[(6 * k + r, 6 * i + r)] = 1.0;
                z[6 * k + r] = p[r];
            }
        }
        let svd = o.svd(true, true);
        // O' has singular values sqrt(count) or 0, so a fixed tolerance separates them.
        svd.solve(&z, 0.5).unwrap_or_else(|_| DVector::zeros(n))
    }
}
