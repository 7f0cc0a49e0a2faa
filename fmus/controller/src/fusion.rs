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

    /// `y_hat` of Eq. (7-15) (6n). `O'` stacks one 6x6 identity block per registration in the
    /// columns of its ROI, so `O'^T O' = diag(count_i I_6)` and `O'^T z'` sums each ROI's
    /// registrations: the minimum-norm least-squares solution `V_1 Sigma^-1 U_1^T z'` of the
    /// SVD is the per-ROI mean (singular values `sqrt(count_i)`), and zero for a ROI not
    /// registered (singular value 0, outside `V_1`). Computed in that closed form (the SVD of
    /// the 6m x 6n `O'` cost ~3 us a step; the same values to round-off, tested against it).
    pub fn estimate(&self) -> DVector<f64> {
        let mut sum = DVector::zeros(6 * self.n_rois);
        let mut count = vec![0usize; self.n_rois];
        for (i, p) in &self.rows {
            for r in 0..6 {
                sum[6 * i + r] += p[r];
            }
            count[*i] += 1;
        }
        for (i, &c) in count.iter().enumerate() {
            if c > 1 {
                for r in 0..6 {
                    sum[6 * i + r] /= c as f64;
                }
            }
        }
        sum
    }

    /// [`RegistrationFusion::estimate`] by the SVD of `O'` (Eq. 7-15 as written), for the
    /// tests.
    #[cfg(test)]
    fn estimate_svd(&self) -> DVector<f64> {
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

    #[test]
    fn the_closed_form_is_the_svd_solution_of_eq_7_15() {
        // Expected: the minimum-norm least-squares solution of O' y = z' by the SVD of O'
        // (Eq. 7-15 as written), for random registrations of 1..4 ROIs repeated 0..3 times
        // each with random validity; equal to the SVD's round-off (measured 7e-15 on poses up
        // to 0.05, with the mean of repeats; allowed 1e-13).
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut worst: f64 = 0.0;
        for _ in 0..200 {
            let n = rng.gen_range(1..=4);
            let mut f = RegistrationFusion::new(n);
            for _ in 0..rng.gen_range(0..=3) {
                let poses: Vec<Pose> = (0..n)
                    .map(|_| Pose::from_fn(|_, _| rng.gen_range(-0.05..0.05)))
                    .collect();
                let valid: Vec<bool> = (0..n).map(|_| rng.gen_bool(0.7)).collect();
                f.push(&poses, &valid);
            }
            let (a, b) = (f.estimate(), f.estimate_svd());
            worst = worst.max((&a - &b).amax());
            assert!((&a - &b).amax() <= 1e-13, "{a} vs {b}");
            for i in 0..n {
                if f.count(i) == 0 {
                    assert_eq!(a.rows(6 * i, 6).amax(), 0.0);
                }
            }
        }
        eprintln!("closed form vs SVD: largest deviation {worst:e}");
    }
}
