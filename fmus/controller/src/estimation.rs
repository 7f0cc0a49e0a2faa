//! Model personalisation between fractions: an extended Kalman filter over the patient
//! parameters `theta`, Section 7-4, Eqs. (7-35)..(7-37).
//!
//! Per fraction l: predict `P <- P + Q_theta` (random walk, Eq. 7-36); update with the last
//! X-ray measurement of the fraction through `y(x_hat_l, u_l, theta)` (Eq. 7-37), `H = dy/dtheta`.
//! Each update also reports the observability of the parameters: the singular values of the
//! noise-scaled Jacobian `R^-1/2 H` and, per parameter, the norm of its column (the thesis
//! compares these: the head mass is ~2000x less observable than the neck length, Section 7-5-4).
//! They depend on the parameters' units (m, kg); the ratio is only meaningful for those units.

use nalgebra::{DMatrix, DVector, Matrix6};

use crate::model::{ModelError, ParametricModel};
use crate::{Input, Pose, State};

/// Observability of the parameters from one measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservabilityReport {
    /// Singular values of `R^-1/2 H`, descending.
    pub singular_values: DVector<f64>,
    /// `||R^-1/2 H e_i||` per parameter.
    pub column_norms: DVector<f64>,
    /// `sigma_max / sigma_min` (infinite if a parameter is unobservable).
    pub condition: f64,
}

/// EKF over `theta`.
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterEstimator {
    pub theta: DVector<f64>,
    pub p: DMatrix<f64>,
    pub q_theta: DMatrix<f64>,
    pub r_roi: Matrix6<f64>,
    /// Gauss-Newton iterations of the update (1 = the plain EKF of Eq. 7-37; default 1).
    pub iterations: usize,
}

impl ParameterEstimator {
    pub fn new(
        theta0: DVector<f64>,
        p0: DMatrix<f64>,
        q_theta: DMatrix<f64>,
        r_roi: Matrix6<f64>,
    ) -> Self {
        Self {
            theta: theta0,
            p: p0,
            q_theta,
            r_roi,
            iterations: 1,
        }
    }

    /// One fraction: random-walk prediction and update with the final measurement `z` (valid
    /// ROIs only) at the final estimate `x_hat` and input `u`.
    pub fn update_fraction<M: ParametricModel + ?Sized>(
        &mut self,
        model: &M,
        x_hat: &State,
        u: &Input,
        z: &[Pose],
        valid: &[bool],
    ) -> Result<ObservabilityReport, ModelError> {
        self.p += &self.q_theta; // Eq. (7-36)
        let used: Vec<usize> = (0..model.rois().len())
            .filter(|&i| {
                i < z.len()
                    && valid.get(i).copied().unwrap_or(false)
                    && z[i].iter().all(|v| v.is_finite())
            })
            .collect();
        let rows: Vec<usize> = used.iter().flat_map(|&i| 6 * i..6 * i + 6).collect();
        let mut zv = DVector::zeros(rows.len());
        for (k, &i) in used.iter().enumerate() {
            zv.rows_mut(6 * k, 6).copy_from(&z[i]);
        }
        let m = rows.len();
        let mut r = DMatrix::zeros(m, m);
        for k in 0..used.len() {
            r.view_mut((6 * k, 6 * k), (6, 6)).copy_from(&self.r_roi);
        }
        // Iterated EKF update (Gauss-Newton on the MAP objective): relinearise `y(theta)` at
        // the current iterate, `theta_{i+1} = theta^- + K_i (z - y(theta_i) - H_i (theta^- -
        // theta_i))`. With one iteration this is the EKF of Eq. (7-37); the output is far from
        // linear in the neck length over 10 % (the contacts move), so one step overshoots.
        let prior = self.theta.clone();
        let mut theta = prior.clone();
        let mut report = None;
        let mut gain = None;
        for _ in 0..self.iterations.max(1) {
            let h = model
                .parameter_jacobian(x_hat, u, &theta)?
                .select_rows(&rows);
            if report.is_none() {
                report = Some(observability(&h, &self.r_roi, used.len()));
            }
            if used.is_empty() {
                return Ok(report.expect("set above"));
            }
            let y = model
                .output_with_parameters(x_hat, u, &theta)?
                .select_rows(&rows);
            let ph = &self.p * h.transpose();
            let s = &h * &ph + &r;
            let chol = s.cholesky().ok_or_else(|| {
                ModelError("parameter innovation covariance not positive definite".into())
            })?;
            let k = chol.solve(&ph.transpose()).transpose();
            let next = &prior + &k * (&zv - y - &h * (&prior - &theta));
            let step = (&next - &theta).norm();
            theta = next;
            gain = Some((k, h));
            if step <= 1e-10 * theta.norm().max(1.0) {
                break;
            }
        }
        let (k, h) = gain.expect("at least one iteration");
        self.theta = theta;
        let np = self.theta.len();
        let ikh = DMatrix::identity(np, np) - &k * &h;
        self.p = &ikh * &self.p * ikh.transpose() + &k * r * k.transpose();
        self.p = (&self.p + self.p.transpose()) * 0.5;
        Ok(report.expect("at least one iteration"))
    }
}

/// Observability of `theta` from `H` (6m x p) with per-ROI noise `r_roi`.
pub fn observability(h: &DMatrix<f64>, r_roi: &Matrix6<f64>, n_used: usize) -> ObservabilityReport {
    let p = h.ncols();
    if n_used == 0 {
        return ObservabilityReport {
            singular_values: DVector::zeros(p),
            column_norms: DVector::zeros(p),
            condition: f64::INFINITY,
        };
    }
    // R^-1/2 from the Cholesky factor: ||L^-1 h||^2 = h^T R^-1 h.
    let l = r_roi
        .cholesky()
        .map(|c| c.l())
        .unwrap_or_else(Matrix6::identity);
    let mut scaled = h.clone();
    for k in 0..n_used {
        let block = h.rows(6 * k, 6).into_owned();
        let solved = l.solve_lower_triangular(&block).unwrap_or(block);
        scaled.rows_mut(6 * k, 6).copy_from(&solved);
    }
    let sv = scaled.clone().svd(false, false).singular_values;
    let mut s: Vec<f64> = sv.iter().copied().collect();
    s.sort_by(|a, b| b.total_cmp(a));
    let condition = if s.last().copied().unwrap_or(0.0) > 0.0 {
        s[0] / s[s.len() - 1]
    } else {
        f64::INFINITY
    };
    ObservabilityReport {
        singular_values: DVector::from_vec(s),
        column_norms: DVector::from_fn(p, |i, _| scaled.column(i).norm()),
        condition,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::thesis_measurement_noise;
    use crate::synthetic::{analytic_parameter_jacobian, LinearModel};
    use crate::testutil::*;
    use crate::{input, Pose};

    #[test]
    fn finite_difference_parameter_jacobian_matches_the_closed_form() {
        let model = LinearModel::two_roi(31);
        let u = input(&Pose::zeros(), &model.u_ref);
        let x = true_state(&model, &u, &Pose::zeros());
        let fd = model
            .parameter_jacobian(&x, &u, &model.nominal_parameters())
            .unwrap();
        let exact = analytic_parameter_jacobian(&model);
        assert!(
            (&fd - &exact).amax() < 1e-7 * exact.amax(),
            "{fd} vs {exact}"
        );
    }

    #[test]
    fn neck_length_is_estimated_and_mass_is_poorly_observable() {
        // Eq. (7-40): the neck length is 10 % longer than nominal, the head mass loses 5 % per
        // ten fractions; no measurement noise (as in Fig. 7-9). Expected: the length converges
        // (Section 7-5-4: after about five fractions); the observability report equals the
        // singular values of R^-1/2 H computed here by eigenvalues of H^T R^-1 H.
        let model = LinearModel::two_roi(32);
        let r = thesis_measurement_noise();
        let theta0 = model.nominal_parameters();
        let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![0.02f64.powi(2), 1.0]));
        let q_theta = DMatrix::from_diagonal(&DVector::from_vec(vec![1e-8, 0.01]));
        let mut est = ParameterEstimator::new(theta0.clone(), p0, q_theta, r);
        let mut truth = theta0.clone();
        truth[0] *= 1.1;
        let mut first_report = None;
        let mut errors = Vec::new();
        for _fraction in 0..10 {
            truth[1] *= 0.95f64.powf(0.1);
            let u = input(&Pose::zeros(), &model.u_ref);
            let x = true_state(&model, &u, &Pose::zeros());
            let y = model.output_with_parameters(&x, &u, &truth).unwrap();
            let z: Vec<Pose> = (0..2)
                .map(|i| y.fixed_rows::<6>(6 * i).into_owned())
                .collect();
            let rep = est
                .update_fraction(&model, &x, &u, &z, &[true, true])
                .unwrap();
            first_report.get_or_insert(rep);
            errors.push((est.theta[0] - truth[0]).abs());
        }
        eprintln!(
            "neck length error per fraction [mm]: {:.4?}",
            errors.iter().map(|e| e * 1e3).collect::<Vec<_>>()
        );
        assert!(errors[4] < 0.1e-3, "after five fractions: {}", errors[4]);
        let rep = first_report.unwrap();
        let h = analytic_parameter_jacobian(&model);
        let rinv = DMatrix::from_diagonal(&DVector::from_iterator(
            12,
            (0..12).map(|i| 1.0 / r[(i % 6, i % 6)]),
        ));
        let eig = (h.transpose() * rinv * &h).symmetric_eigenvalues();
        let mut expected: Vec<f64> = eig.iter().map(|v| v.sqrt()).collect();
        expected.sort_by(|a, b| b.total_cmp(a));
        for (s, e) in rep.singular_values.iter().zip(&expected) {
            assert!((s - e).abs() < 1e-6 * expected[0], "{s} vs {e}");
        }
        eprintln!(
            "observability: singular values {:?}, column norms (length, mass) {:?}, ratio {:.0}",
            rep.singular_values.as_slice(),
            rep.column_norms.as_slice(),
            rep.column_norms[0] / rep.column_norms[1]
        );
        assert!(
            rep.column_norms[0] > 10.0 * rep.column_norms[1],
            "mass less observable than length"
        );
    }
}
