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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fused_pose_is_the_per_roi_mean_and_missing_rois_stay_zero() {
        // Expected: for O' made of identity blocks the least-squares solution is the mean of
        // each ROI's registrations (an independent computation); never-registered ROIs get the
        // minimum-norm value 0 (Eq. 7-15).
        let mut f = RegistrationFusion::new(3);
        let a = Pose::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0);
        let b = Pose::new(3.0, 2.0, 1.0, 0.0, -1.0, -2.0);
        let nan = Pose::new(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0);
        f.push(&[a, nan, Pose::repeat(7.0)], &[true, true, false]);
        f.push(
            &[b, Pose::repeat(1.0), Pose::repeat(8.0)],
            &[true, true, false],
        );
        f.push(
            &[Pose::repeat(9.0), Pose::repeat(2.0), nan],
            &[false, true, true],
        );
        assert_eq!(f.covered(), vec![true, true, false]);
        assert_eq!((f.count(0), f.count(1), f.count(2)), (2, 2, 0));
        let y = f.estimate();
        let mean0 = (a + b) / 2.0;
        assert!((y.fixed_rows::<6>(0) - mean0).amax() < 1e-14);
        assert!((y.fixed_rows::<6>(6) - Pose::repeat(1.5)).amax() < 1e-14);
        assert_eq!(y.fixed_rows::<6>(12).into_owned(), Pose::zeros());
        f.clear();
        assert_eq!(f.covered(), vec![false; 3]);
        assert_eq!(f.estimate(), DVector::zeros(18));
    }
}
