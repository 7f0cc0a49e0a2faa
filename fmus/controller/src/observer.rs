//! Extended Kalman filter on `x = [p^c, p^b, q]`, Section 7-3-3 and Appendix F.
//!
//! Predict with the input applied since the last update, `x^- = f(x, u)` (Eq. 7-4) and
//! `P^- = F P F^T + Q` with `F = df/dx = A_k` (Eq. 7-30, F-1). Update with the valid ROIs only:
//! their 6-row blocks of `z`, `g(x^-)`, `H = dg/dx` and `R` are selected, the others are absent
//! (Eq. 7-13). The covariance update uses the Joseph form
//! `P = (I - K H) P^- (I - K H)^T + K R K^T`, algebraically equal to App. F's `(I - K H) P^-`
//! for the optimal gain but symmetric and positive semidefinite in floating point.

use nalgebra::{DMatrix, DVector, Matrix6, SMatrix, SVector};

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
        // From the current estimate of q: the equilibrium the head moves to (see
        // `NominalModel::equilibrium_near`).
        let eq = model.equilibrium_near(
            &couch,
            &body,
            &crate::pistons_of(u),
            &crate::joints_of(&self.x),
        )?;
        // F_k = df/dx at (x_hat_{k-1|k-1}, u), Eq. (F-1): only d q_eq / d p^b is non-trivial,
        // F = [0 0 0; 0 I 0; 0 D 0] (crate::Linearisation::from_jacobians), D = d q_eq / d p^b.
        // F P F^T in its blocks: with P_bb the body block, [P_bb, P_bb D^T; D P_bb,
        // D P_bb D^T] on (p^b, q) and zero elsewhere (the dense 17x17 products summed the
        // same nonzero terms and zeros).
        self.x = crate::state(&couch, &body, &eq.q);
        let pbb = self.p.fixed_view::<6, 6>(6, 6).into_owned();
        let d = eq.d_body;
        let dp = d * pbb;
        let mut fpf = Cov::zeros();
        fpf.fixed_view_mut::<6, 6>(6, 6).copy_from(&pbb);
        fpf.fixed_view_mut::<5, 6>(12, 6).copy_from(&dp);
        fpf.fixed_view_mut::<6, 5>(6, 12).copy_from(&dp.transpose());
        fpf.fixed_view_mut::<5, 5>(12, 12)
            .copy_from(&(dp * d.transpose()));
        self.p = fpf + self.q;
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
        let used = crate::usable_rois(model.rois().len(), z, valid);
        if used.is_empty() {
            return Ok(0);
        }
        let c = model.output_jacobian(&self.x, u);
        let y = model.output(&self.x, u);
        // Static sizes for 1..4 ROIs (the thesis' ROI sets), heap matrices beyond.
        match used.len() {
            1 => self.update_rows::<6>(&c, &y, z, &used),
            2 => self.update_rows::<12>(&c, &y, z, &used),
            3 => self.update_rows::<18>(&c, &y, z, &used),
            4 => self.update_rows::<24>(&c, &y, z, &used),
            _ => self.update_dynamic(&c, &y, z, &used),
        }?;
        Ok(used.len())
    }

    /// The update of [`StateEstimator::update`] with the `M / 6` ROIs `used`, given the
    /// stacked output Jacobian `c` and output `y` of all ROIs.
    fn update_rows<const M: usize>(
        &mut self,
        c: &DMatrix<f64>,
        y: &DVector<f64>,
        z: &[Pose],
        used: &[usize],
    ) -> Result<(), ModelError> {
        let mut h = SMatrix::<f64, M, STATE_DIM>::zeros();
        let mut innovation = SVector::<f64, M>::zeros();
        let mut r = SMatrix::<f64, M, M>::zeros();
        for (k, &i) in used.iter().enumerate() {
            h.fixed_view_mut::<6, STATE_DIM>(6 * k, 0)
                .copy_from(&c.fixed_view::<6, STATE_DIM>(6 * i, 0));
            innovation
                .fixed_rows_mut::<6>(6 * k)
                .copy_from(&(z[i] - y.fixed_rows::<6>(6 * i)));
            r.fixed_view_mut::<6, 6>(6 * k, 6 * k)
                .copy_from(&self.r_roi);
        }
        let ph = self.p * h.transpose();
        let s = h * ph + r;
        let chol = s
            .cholesky()
            .ok_or_else(|| ModelError("innovation covariance not positive definite".into()))?;
        // K = P H^T S^-1
        let k = chol.solve(&ph.transpose()).transpose();
        self.x += k * innovation;
        // Joseph form (I - K H) P (I - K H)^T + K R K^T, the products regrouped: with
        // T = (I - K H) P = P - K (P H^T)^T (P symmetric), it is T + (K R - T H^T) K^T
        // (four 17x12-sized products instead of two 17x17x17 ones and three more).
        let t = self.p - k * ph.transpose();
        let pn = t + (k * r - t * h.transpose()) * k.transpose();
        self.p = (pn + pn.transpose()) * 0.5;
        Ok(())
    }

    /// [`StateEstimator::update_rows`] for any number of ROIs (heap matrices).
    fn update_dynamic(
        &mut self,
        c: &DMatrix<f64>,
        y: &DVector<f64>,
        z: &[Pose],
        used: &[usize],
    ) -> Result<(), ModelError> {
        let rows: Vec<usize> = used.iter().flat_map(|&i| 6 * i..6 * i + 6).collect();
        let h = c.select_rows(&rows);
        let y = y.select_rows(&rows);
        let innovation = crate::stacked(z, used) - y;
        let r = crate::block_diagonal(&self.r_roi, used.len());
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
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{thesis_measurement_noise, thesis_prior, thesis_process_noise};
    use crate::synthetic::LinearModel;
    use crate::testutil::*;
    use crate::{input, Pistons};
    use common::chi2_quantile;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Draw from N(0, cov) with the Cholesky factor `l`.
    fn draw<const N: usize>(rng: &mut ChaCha8Rng, l: &SMatrix<f64, N, N>) -> SMatrix<f64, N, 1> {
        l * SMatrix::<f64, N, 1>::from_fn(|_, _| n(rng))
    }

    #[test]
    fn prediction_and_update_are_the_dense_formulas() {
        // Expected: App. F written out densely: P^- = F P F^T + Q with F the 17x17 A_k of
        // Linearisation::from_jacobians (Eq. F-1), and the Joseph form
        // (I - K H) P^- (I - K H)^T + K R K^T with K = P^- H^T S^-1, for a random positive
        // definite P and a body offset away from zero (d q_eq / d p^b nonzero); equal to
        // round-off (1e-14 relative to |P|).
        let model = LinearModel::two_roi(31);
        let mut rng = ChaCha8Rng::seed_from_u64(32);
        let g = SMatrix::<f64, STATE_DIM, STATE_DIM>::from_fn(|_, _| 1e-3 * n(&mut rng));
        let p0 = g * g.transpose() + thesis_prior();
        let u = input(&Pose::new(0.01, 0.0, -0.02, 1e-3, 0.0, 0.0), &model.u_ref);
        let pb = body_offset(&mut rng, 1.0);
        let x0 = true_state(&model, &u, &pb);
        let mut est =
            StateEstimator::new(x0, p0, thesis_process_noise(), thesis_measurement_noise());
        est.predict(&model, &u).unwrap();
        let eq = model
            .equilibrium_near(
                &crate::couch_command_of(&u),
                &crate::body_of(&x0),
                &crate::pistons_of(&u),
                &crate::joints_of(&x0),
            )
            .unwrap();
        assert!(eq.d_body.amax() > 0.0);
        let a = crate::Linearisation::from_jacobians(&eq, DMatrix::zeros(0, STATE_DIM)).a;
        let pm = a * p0 * a.transpose() + thesis_process_noise();
        let pm = (pm + pm.transpose()) * 0.5;
        let scale = pm.amax();
        let e_predict = (est.p - pm).amax() / scale;
        // Update with both ROIs, registrations off the prediction.
        let x = est.x;
        let y = model.output(&x, &u);
        let z: Vec<Pose> = (0..2)
            .map(|i| y.fixed_rows::<6>(6 * i).into_owned() + Pose::repeat(1e-3 * (i + 1) as f64))
            .collect();
        est.update(&model, &u, &z, &[true, true]).unwrap();
        let h = SMatrix::<f64, 12, STATE_DIM>::from_iterator(
            model.output_jacobian(&x, &u).iter().copied(),
        );
        let mut r = SMatrix::<f64, 12, 12>::zeros();
        r.fixed_view_mut::<6, 6>(0, 0)
            .copy_from(&thesis_measurement_noise());
        r.fixed_view_mut::<6, 6>(6, 6)
            .copy_from(&thesis_measurement_noise());
        let s = h * pm * h.transpose() + r;
        let k = pm * h.transpose() * s.try_inverse().unwrap();
        let ikh = SMatrix::<f64, STATE_DIM, STATE_DIM>::identity() - k * h;
        let pn = ikh * pm * ikh.transpose() + k * r * k.transpose();
        let pn = (pn + pn.transpose()) * 0.5;
        let e_update = (est.p - pn).amax() / pn.amax();
        eprintln!("P^- vs dense F P F^T + Q: {e_predict:e}; P+ vs the Joseph form: {e_update:e}");
        assert!(e_predict < 1e-14, "{e_predict:e}");
        assert!(e_update < 1e-14, "{e_update:e}");
    }

    #[test]
    fn ekf_is_consistent_and_beats_a_single_measurement() {
        // NEES: for a linear Gaussian system the normalised estimation error squared
        // e^T P^-1 e is chi-square with 17 dof; the mean over N = 1000 runs times N is
        // chi-square with 17 N dof, so its 95% band is [chi2_0.025(17N), chi2_0.975(17N)] / N.
        // Single measurement: the 3D error of N(0, sigma^2 I_3) has mean 1.5958 sigma (chi
        // distribution, App. B-3, Eq. B-2; Fig. 7-5: 1.60 * 0.3 deg and 1.60 * 0.4 mm).
        let model = LinearModel::two_roi(21);
        let q = thesis_process_noise();
        let r = thesis_measurement_noise();
        let p0 = thesis_prior();
        let (lq, lr, lp) = (
            q.cholesky().unwrap().l(),
            r.cholesky().unwrap().l(),
            p0.cholesky().unwrap().l(),
        );
        let runs = 1000;
        let iterations = 5;
        let mut rng = ChaCha8Rng::seed_from_u64(2026);
        let mut nees = vec![0.0; iterations];
        let (mut meas_rot, mut meas_trans, mut meas_count) = (0.0, 0.0, 0usize);
        let (mut est_rot, mut est_trans) = (vec![0.0; iterations], vec![0.0; iterations]);
        let skull = 1;
        let u_at = |k: usize| {
            let mut pistons = model.u_ref;
            for i in 0..8 {
                pistons[i] += 0.02 * (((k * 3 + i) % 5) as f64 - 2.0);
            }
            input(
                &Pose::new(0.0, 0.0, 1e-3 * k as f64, -1e-3 * k as f64, 0.0, 0.0),
                &pistons,
            )
        };
        for _ in 0..runs {
            let u0 = u_at(0);
            let eq = model
                .equilibrium(&crate::couch_command_of(&u0), &Pose::zeros(), &model.u_ref)
                .unwrap();
            let x_hat0 = crate::state(&crate::couch_command_of(&u0), &Pose::zeros(), &eq.q);
            let mut ekf = StateEstimator::new(x_hat0, p0, q, r);
            let mut x = x_hat0 + draw(&mut rng, &lp);
            let mut u = u0;
            for k in 0..iterations {
                if k > 0 {
                    let u_next = u_at(k);
                    let eq = model
                        .equilibrium(
                            &crate::couch_command_of(&u_next),
                            &crate::body_of(&x),
                            &crate::pistons_of(&u_next),
                        )
                        .unwrap();
                    x = crate::state(
                        &crate::couch_command_of(&u_next),
                        &crate::body_of(&x),
                        &eq.q,
                    ) + draw(&mut rng, &lq);
                    ekf.predict(&model, &u_next).unwrap();
                    u = u_next;
                }
                let y = model.output(&x, &u);
                let z: Vec<Pose> = (0..2)
                    .map(|i| y.fixed_rows::<6>(6 * i).into_owned() + draw(&mut rng, &lr))
                    .collect();
                assert_eq!(ekf.update(&model, &u, &z, &[true, true]).unwrap(), 2);
                let e = x - ekf.x;
                nees[k] += (e.transpose() * ekf.p.try_inverse().unwrap() * e)[0] / runs as f64;
                let w = z[skull] - y.fixed_rows::<6>(6 * skull);
                meas_rot += w.fixed_rows::<3>(0).norm();
                meas_trans += w.fixed_rows::<3>(3).norm();
                meas_count += 1;
                let ey = model.output(&ekf.x, &u) - &y;
                est_rot[k] += ey.fixed_rows::<3>(6 * skull).norm() / runs as f64;
                est_trans[k] += ey.fixed_rows::<3>(6 * skull + 3).norm() / runs as f64;
            }
        }
        let nn = runs as f64;
        let band = (
            chi2_quantile(17.0 * nn, -1.959964) / nn,
            chi2_quantile(17.0 * nn, 1.959964) / nn,
        );
        eprintln!(
            "mean NEES per iteration {nees:.3?}, 95% band [{:.3}, {:.3}]",
            band.0, band.1
        );
        let last = nees[iterations - 1];
        assert!(last > band.0 && last < band.1, "final NEES {last}");
        let sr = crate::params::deg(0.3);
        let st = crate::params::mm(0.4);
        let (mr, mt) = (meas_rot / meas_count as f64, meas_trans / meas_count as f64);
        eprintln!(
            "single measurement 3D mean: {:.3} deg ({:.3} sigma), {:.3} mm ({:.3} sigma)",
            mr.to_degrees(),
            mr / sr,
            mt * 1e3,
            mt / st
        );
        eprintln!(
            "EKF skull 3D mean error per iteration: rot {:.3?} deg, trans {:.3?} mm",
            est_rot.iter().map(|v| v.to_degrees()).collect::<Vec<_>>(),
            est_trans.iter().map(|v| v * 1e3).collect::<Vec<_>>()
        );
        // 5000 samples: sd of the mean 0.67 sigma / sqrt(5000) = 0.0095 sigma; 4 sd allowed.
        assert!((mr / sr - 1.5958).abs() < 0.04, "{}", mr / sr);
        assert!((mt / st - 1.5958).abs() < 0.04, "{}", mt / st);
        // After several iterations the estimate beats a single measurement (Fig. 7-5).
        assert!(est_rot[iterations - 1] < mr && est_trans[iterations - 1] < mt);
    }

    #[test]
    fn static_and_heap_updates_agree() {
        // Expected: the same formulas with fixed-size and heap matrices give the same estimate
        // up to round-off (different summation orders), for one and two ROIs.
        let model = LinearModel::two_roi(23);
        let u = input(&Pose::zeros(), &model.u_ref);
        let x0 = true_state(&model, &u, &Pose::new(0.0, 0.0, 0.01, 2e-3, -1e-3, 0.0));
        let est = StateEstimator::new(
            x0,
            thesis_prior(),
            thesis_process_noise(),
            thesis_measurement_noise(),
        );
        let c = model.output_jacobian(&est.x, &u);
        let y = model.output(&est.x, &u);
        let z = [
            y.fixed_rows::<6>(0) + Pose::repeat(1e-3),
            y.fixed_rows::<6>(6) - Pose::repeat(2e-3),
        ];
        for used in [vec![1], vec![0, 1]] {
            let (mut a, mut b) = (est.clone(), est.clone());
            match used.len() {
                1 => a.update_rows::<6>(&c, &y, &z, &used).unwrap(),
                _ => a.update_rows::<12>(&c, &y, &z, &used).unwrap(),
            }
            b.update_dynamic(&c, &y, &z, &used).unwrap();
            let dx = (a.x - b.x).amax() / (a.x - est.x).amax();
            let dp = (a.p - b.p).amax() / a.p.amax();
            assert!(dx < 1e-12 && dp < 1e-12, "{used:?}: {dx:e} {dp:e}");
        }
    }

    #[test]
    fn invalid_rois_are_absent_from_the_update() {
        // Expected: an update with the body flagged invalid (or NaN) equals an update with a
        // model measuring the skull only; nothing changes with no valid ROI.
        let model = LinearModel::two_roi(22);
        let skull_only = LinearModel::new(&[crate::Roi::Skull], 22);
        let u = input(&Pose::zeros(), &model.u_ref);
        let x0 = true_state(&model, &u, &Pose::zeros());
        let p0 = thesis_prior();
        let mut a = StateEstimator::new(x0, p0, thesis_process_noise(), thesis_measurement_noise());
        let mut b = a.clone();
        let mut c = a.clone();
        let skull = Pose::new(1e-3, 0.0, 0.0, 0.0, 0.25 + 1e-3, 0.05);
        let nan = Pose::repeat(f64::NAN);
        assert_eq!(
            a.update(&model, &u, &[Pose::repeat(9.0), skull], &[false, true])
                .unwrap(),
            1
        );
        assert_eq!(
            b.update(&model, &u, &[nan, skull], &[true, true]).unwrap(),
            1
        );
        assert_eq!(c.update(&skull_only, &u, &[skull], &[true]).unwrap(), 1);
        assert!((a.x - c.x).amax() < 1e-15 && (b.x - c.x).amax() < 1e-15);
        assert!((a.p - c.p).amax() < 1e-18);
        let before = a.clone();
        assert_eq!(a.update(&model, &u, &[nan, nan], &[true, true]).unwrap(), 0);
        assert_eq!(a, before);
        let _ = Pistons::zeros();
    }
}
