//! Model personalisation between fractions: an extended Kalman filter over the patient
//! parameters `theta`, Section 7-4, Eqs. (7-35)..(7-37).
//!
//! Per fraction l: predict `P <- P + Q_theta` (random walk, Eq. 7-36); update with the last
//! X-ray registration of the fraction through `y(x_hat_l, u_l, theta)` (Eq. 7-37),
//! `H = dy/dtheta`. Each update also reports the observability of the parameters: the singular
//! values of the noise-scaled Jacobian `R^-1/2 H` and, per parameter, the norm of its column
//! (the thesis compares these: the head mass is ~2000x less observable than the neck length,
//! Section 7-5-4). They depend on the parameters' units; the ratio is only meaningful for those
//! units.
//!
//! The update is evaluated at the couch command and a refitted body offset rather than at the
//! intrafraction estimate as Eq. (7-37) reads, and iterated (Gauss-Newton on the MAP
//! objective): why, in `docs/parameter-estimation.md`. Data flow of
//! [`ParameterEstimator::update_fraction_detailed`]: the valid registrations -> the MAP
//! problem over `w = [theta; p^b]` (prior, `R^-1`, the state it is evaluated at) -> the
//! Gauss-Newton iterations -> `theta` and the theta block of the inverse information.

use nalgebra::{DMatrix, DVector, Matrix6};

use crate::model::{ModelError, ParametricModel};
use crate::{Input, Pose, State};

/// Observability of the parameters from one measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservabilityReport {
    /// Singular values of `R^-1/2 H`, descending (`p^b` known).
    pub singular_values: DVector<f64>,
    /// `||R^-1/2 H e_i||` per parameter (`p^b` known).
    pub column_norms: DVector<f64>,
    /// `sigma_max / sigma_min` (infinite if a parameter is unobservable).
    pub condition: f64,
    /// Singular values of `R^-1/2 H` projected onto the orthogonal complement of the range of
    /// `R^-1/2 dy/dp^b`, descending: the observability of `theta` when the body offset is
    /// estimated from the same registration (the square roots of the eigenvalues of the Schur
    /// complement of the information matrix). Equal to `singular_values` when `p^b` is known.
    pub body_unknown_singular_values: DVector<f64>,
    /// Column norms of that projection, per parameter.
    pub body_unknown_column_norms: DVector<f64>,
}

/// How the update treats the body offset `p^b` of the registration (docs/parameter-estimation.md).
// One per estimator, never in a collection: the 288-byte variant needs no box.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum BodyOffset {
    /// `x_hat`'s `p^b` and `p^c` as given: Eq. (7-37) literally.
    FromEstimate,
    /// `p^c = u^c`; `p^b` estimated with `theta` from the registration, starting at `x_hat`'s,
    /// with prior information `information` (`P_b^-1`, rad^-2 and m^-2; zero: none). Needs
    /// the body ROI: from the skull alone a body offset explains any pose, and `theta` keeps
    /// its prior (tested). Should the information matrix be singular, the update falls back
    /// to [`BodyOffset::FromEstimate`].
    Refitted { information: Matrix6<f64> },
}

/// What one fraction's update did.
#[derive(Debug, Clone, PartialEq)]
pub struct FractionUpdate {
    /// Observability at the prior (the first linearisation).
    pub observability: ObservabilityReport,
    /// The body offset at the estimate (refitted, or `x_hat`'s).
    pub body_offset: Pose,
    /// `p^b` was estimated with `theta` ([`BodyOffset::Refitted`] and the information matrix
    /// was positive definite).
    pub body_refitted: bool,
    /// Gauss-Newton iterations taken.
    pub iterations: usize,
    /// `||R^-1/2 (z - y)||` at the prior and at the estimate.
    pub residual_before: f64,
    pub residual_after: f64,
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
    /// Default: [`BodyOffset::Refitted`] without prior information (docs/parameter-estimation.md).
    pub body_offset: BodyOffset,
}

/// Step of the central differences in `p^b`, rad and m (the ray cast is piecewise linear over
/// the mesh facets: a small step stays on the current facets).
const BODY_STEP: f64 = 1e-6;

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
            body_offset: BodyOffset::Refitted {
                information: Matrix6::zeros(),
            },
        }
    }

    /// One fraction: random-walk prediction and update with the final measurement `z` (valid
    /// ROIs only) at the final estimate `x_hat` and input `u`. See
    /// [`ParameterEstimator::update_fraction_detailed`].
    pub fn update_fraction<M: ParametricModel + ?Sized>(
        &mut self,
        model: &M,
        x_hat: &State,
        u: &Input,
        z: &[Pose],
        valid: &[bool],
    ) -> Result<ObservabilityReport, ModelError> {
        Ok(self
            .update_fraction_detailed(model, x_hat, u, z, valid)?
            .observability)
    }

    /// [`ParameterEstimator::update_fraction`] with what the update did. On error the
    /// estimator is unchanged.
    pub fn update_fraction_detailed<M: ParametricModel + ?Sized>(
        &mut self,
        model: &M,
        x_hat: &State,
        u: &Input,
        z: &[Pose],
        valid: &[bool],
    ) -> Result<FractionUpdate, ModelError> {
        let np = self.theta.len();
        let prior_p = &self.p + &self.q_theta; // Eq. (7-36)
        let (used, rows, zv) = registered_rows(model.rois().len(), z, valid);
        let r_inv = self.measurement_information(used.len())?;
        let prior_info = prior_p.clone().try_inverse().ok_or_else(|| {
            ModelError("parameter covariance P_theta + Q_theta is not invertible".into())
        })?;

        // The state the output is evaluated at, and whether p^b is estimated too.
        let mut x0 = *x_hat;
        let body_info = match &self.body_offset {
            BodyOffset::FromEstimate => None,
            BodyOffset::Refitted { information } => {
                x0.fixed_rows_mut::<6>(0)
                    .copy_from(&crate::couch_command_of(u));
                Some(*information)
            }
        };
        let refit = body_info.is_some() && !used.is_empty();
        let body_prior = refit.then(|| (crate::body_of(&x0), body_info.expect("refit")));
        let (w_prior, lambda0) = map_prior(&self.theta, &prior_info, body_prior);
        let pb = FractionProblem {
            model,
            u,
            np,
            rows,
            zv,
            r_inv,
            x0,
            w_prior,
            lambda0,
        };

        let w = pb.w_prior.clone();
        let (y, x) = pb.evaluate(&w)?;
        let residual_before = pb.weighted(&y);
        let h = pb.jacobian(&w, &x)?;
        let observability = observability_with_body(&h, np, &self.r_roi, used.len());
        if used.is_empty() {
            self.p = prior_p;
            return Ok(FractionUpdate {
                observability,
                body_offset: crate::body_of(&x),
                body_refitted: false,
                iterations: 0,
                residual_before,
                residual_after: residual_before,
            });
        }
        let info = &pb.lambda0 + h.transpose() * &pb.r_inv * &h;
        if refit && info.clone().cholesky().is_none() {
            // p^b not fixed by the valid ROIs: fall back to x_hat's p^b (Eq. 7-37 literally).
            let mut literal = self.clone();
            literal.body_offset = BodyOffset::FromEstimate;
            let out = literal.update_fraction_detailed(model, x_hat, u, z, valid)?;
            *self = Self {
                body_offset: self.body_offset.clone(),
                ..literal
            };
            return Ok(out);
        }
        let end = pb.iterate(
            self.iterations.max(1),
            Iterate {
                w,
                y,
                x,
                h,
                info,
                taken: 0,
            },
        )?;
        // Posterior covariance of theta: the theta block of the inverse information (p^b
        // marginalised).
        let cov = end
            .info
            .clone()
            .try_inverse()
            .ok_or_else(|| ModelError("parameter information matrix singular".into()))?;
        let p = cov.view((0, 0), (np, np)).into_owned();
        self.theta = end.w.rows(0, np).into_owned();
        self.p = (&p + p.transpose()) * 0.5;
        Ok(FractionUpdate {
            observability,
            body_offset: crate::body_of(&end.x),
            body_refitted: refit,
            iterations: end.taken,
            residual_before,
            residual_after: pb.weighted(&end.y),
        })
    }

    /// `R^-1` of `n_used` stacked ROI blocks (block diagonal).
    fn measurement_information(&self, n_used: usize) -> Result<DMatrix<f64>, ModelError> {
        let r_inv_roi = self
            .r_roi
            .try_inverse()
            .ok_or_else(|| ModelError("measurement covariance R_X-ray is not invertible".into()))?;
        Ok(crate::block_diagonal(&r_inv_roi, n_used))
    }
}

/// The usable ROIs of the registration `z`, their rows in the model's output and the stacked
/// measurement.
fn registered_rows(
    n_rois: usize,
    z: &[Pose],
    valid: &[bool],
) -> (Vec<usize>, Vec<usize>, DVector<f64>) {
    let used = crate::usable_rois(n_rois, z, valid);
    let rows: Vec<usize> = used.iter().flat_map(|&i| 6 * i..6 * i + 6).collect();
    let zv = crate::stacked(z, &used);
    (used, rows, zv)
}

/// The prior mean `w^-` and information `Lambda^-` of `w = [theta; p^b]`: `theta`'s, and
/// with `body` (refitting) the body offset's prior and information.
fn map_prior(
    theta: &DVector<f64>,
    prior_info: &DMatrix<f64>,
    body: Option<(Pose, Matrix6<f64>)>,
) -> (DVector<f64>, DMatrix<f64>) {
    let np = theta.len();
    let n = if body.is_some() { np + 6 } else { np };
    let mut w_prior = DVector::zeros(n);
    w_prior.rows_mut(0, np).copy_from(theta);
    let mut lambda0 = DMatrix::zeros(n, n);
    lambda0.view_mut((0, 0), (np, np)).copy_from(prior_info);
    if let Some((body_prior, body_info)) = body {
        w_prior.rows_mut(np, 6).copy_from(&body_prior);
        lambda0.view_mut((np, np), (6, 6)).copy_from(&body_info);
    }
    (w_prior, lambda0)
}

/// The MAP problem of one fraction's update over `w = [theta; p^b]` (`p^b` only when
/// refitted): `||w - w^-||^2_{Lambda^-} + ||z - y(w)||^2_{R^-1}` with `y` evaluated at `x0`
/// and the input `u`, on the rows of the registered ROIs.
struct FractionProblem<'a, M: ?Sized> {
    model: &'a M,
    u: &'a Input,
    np: usize,
    rows: Vec<usize>,
    zv: DVector<f64>,
    r_inv: DMatrix<f64>,
    x0: State,
    w_prior: DVector<f64>,
    lambda0: DMatrix<f64>,
}

/// One point of the Gauss-Newton iteration: `w`, the output and state there, `H` and the
/// information matrix it was linearised with, and the iterations taken.
struct Iterate {
    w: DVector<f64>,
    y: DVector<f64>,
    x: State,
    h: DMatrix<f64>,
    info: DMatrix<f64>,
    taken: usize,
}

impl<M: ParametricModel + ?Sized> FractionProblem<'_, M> {
    /// `y(w)` on the rows, and the state it was evaluated at.
    fn evaluate(&self, w: &DVector<f64>) -> Result<(DVector<f64>, State), ModelError> {
        let np = self.np;
        let mut x = self.x0;
        if w.len() > np {
            x.fixed_rows_mut::<6>(6).copy_from(&w.rows(np, 6));
        }
        let theta = w.rows(0, np).into_owned();
        let y = self
            .model
            .output_with_parameters(&x, self.u, &theta)?
            .select_rows(&self.rows);
        Ok((y, x))
    }

    /// dy/dw: the model's dy/dtheta and, refitting, central differences in p^b.
    fn jacobian(&self, w: &DVector<f64>, x: &State) -> Result<DMatrix<f64>, ModelError> {
        let (np, model, u, rows) = (self.np, self.model, self.u, &self.rows);
        let theta = w.rows(0, np).into_owned();
        let ht = model.parameter_jacobian(x, u, &theta)?.select_rows(rows);
        if w.len() == np {
            return Ok(ht);
        }
        let mut h = DMatrix::zeros(rows.len(), np + 6);
        h.columns_mut(0, np).copy_from(&ht);
        for k in 0..6 {
            let mut xp = *x;
            let mut xm = *x;
            xp[6 + k] += BODY_STEP;
            xm[6 + k] -= BODY_STEP;
            let d = (model.output_with_parameters(&xp, u, &theta)?
                - model.output_with_parameters(&xm, u, &theta)?)
            .select_rows(rows)
                / (2.0 * BODY_STEP);
            h.set_column(np + k, &d);
        }
        Ok(h)
    }

    /// The MAP objective at `w` with output `y`.
    fn objective(&self, w: &DVector<f64>, y: &DVector<f64>) -> f64 {
        let d = w - &self.w_prior;
        let r = &self.zv - y;
        (d.transpose() * &self.lambda0 * &d)[0] + (r.transpose() * &self.r_inv * &r)[0]
    }

    /// `||R^-1/2 (z - y)||`.
    fn weighted(&self, y: &DVector<f64>) -> f64 {
        let r = &self.zv - y;
        (r.transpose() * &self.r_inv * &r)[0].sqrt()
    }

    /// Up to `iterations` Gauss-Newton steps from `start`, each with a step-halving line
    /// search when more than one is asked for; one iteration is the plain EKF of Eq. (7-37)
    /// (the full step, the covariance from `H` at the prior).
    fn iterate(&self, iterations: usize, start: Iterate) -> Result<Iterate, ModelError> {
        let Iterate {
            mut w,
            mut y,
            mut x,
            mut h,
            mut info,
            mut taken,
        } = start;
        let (zv, r_inv, lambda0, w_prior) = (&self.zv, &self.r_inv, &self.lambda0, &self.w_prior);
        let mut current = self.objective(&w, &y);
        for it in 0..iterations {
            // Gauss-Newton step of the MAP objective (information form of the iterated EKF):
            // (Lambda^- + H^T R^-1 H) dw = H^T R^-1 (z - y) - Lambda^- (w - w^-).
            let chol = info.clone().cholesky().ok_or_else(|| {
                ModelError("parameter information matrix not positive definite".into())
            })?;
            let g = h.transpose() * r_inv * (zv - &y) - lambda0 * (&w - w_prior);
            let dw = chol.solve(&g);
            let mut alpha = 1.0;
            let mut accepted = None;
            for _ in 0..if iterations > 1 { 12 } else { 1 } {
                let trial = &w + &dw * alpha;
                match self.evaluate(&trial) {
                    Ok((yt, xt)) => {
                        let jt = self.objective(&trial, &yt);
                        // One iteration is the plain EKF: the full step, always.
                        if iterations == 1 || jt <= current {
                            accepted = Some((trial, yt, xt, jt));
                            break;
                        }
                    }
                    Err(e) if iterations == 1 => return Err(e),
                    Err(_) => {}
                }
                alpha *= 0.5;
            }
            let Some((wn, yn, xn, jn)) = accepted else {
                break;
            };
            let step = (&wn - &w).amax();
            w = wn;
            y = yn;
            x = xn;
            current = jn;
            taken = it + 1;
            if iterations == 1 {
                // The EKF's covariance update uses H at the prior.
                break;
            }
            h = self.jacobian(&w, &x)?;
            info = lambda0 + h.transpose() * r_inv * &h;
            if step <= 1e-10 * w.amax().max(1.0) {
                break;
            }
        }
        Ok(Iterate {
            w,
            y,
            x,
            h,
            info,
            taken,
        })
    }
}

/// `R^-1/2 h` for `n_used` stacked ROI blocks (`R^-1/2` from the Cholesky factor of `r_roi`:
/// `||L^-1 h||^2 = h^T R^-1 h`).
fn noise_scaled(h: &DMatrix<f64>, r_roi: &Matrix6<f64>, n_used: usize) -> DMatrix<f64> {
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
    scaled
}

/// Descending singular values and column norms of `a`.
fn singular_values_and_norms(a: &DMatrix<f64>) -> (DVector<f64>, DVector<f64>) {
    let mut s: Vec<f64> = a
        .clone()
        .svd(false, false)
        .singular_values
        .iter()
        .copied()
        .collect();
    s.sort_by(|a, b| b.total_cmp(a));
    (
        DVector::from_vec(s),
        DVector::from_fn(a.ncols(), |i, _| a.column(i).norm()),
    )
}

/// Observability of `theta` from `H` (6m x p) with per-ROI noise `r_roi` (`p^b` known).
pub fn observability(h: &DMatrix<f64>, r_roi: &Matrix6<f64>, n_used: usize) -> ObservabilityReport {
    observability_with_body(h, h.ncols(), r_roi, n_used)
}

/// Observability of the first `np` columns of `h` (`theta`); the remaining columns, if any,
/// are `dy/dp^b`, estimated from the same measurement (see
/// [`ObservabilityReport::body_unknown_singular_values`]).
pub fn observability_with_body(
    h: &DMatrix<f64>,
    np: usize,
    r_roi: &Matrix6<f64>,
    n_used: usize,
) -> ObservabilityReport {
    if n_used == 0 {
        return ObservabilityReport {
            singular_values: DVector::zeros(np),
            column_norms: DVector::zeros(np),
            condition: f64::INFINITY,
            body_unknown_singular_values: DVector::zeros(np),
            body_unknown_column_norms: DVector::zeros(np),
        };
    }
    let scaled = noise_scaled(h, r_roi, n_used);
    let ht = scaled.columns(0, np).into_owned();
    let (singular_values, column_norms) = singular_values_and_norms(&ht);
    let condition = if singular_values[np - 1] > 0.0 {
        singular_values[0] / singular_values[np - 1]
    } else {
        f64::INFINITY
    };
    let projected = if h.ncols() > np {
        // Remove the part of each theta column that a body offset change explains.
        let hb = scaled.columns(np, h.ncols() - np).into_owned();
        let svd = hb.svd(true, false);
        let u = svd.u.expect("u computed");
        let smax = svd.singular_values.max();
        let mut p = ht.clone();
        for (k, &sv) in svd.singular_values.iter().enumerate() {
            if sv > 1e-12 * smax {
                let uk = u.column(k);
                for j in 0..np {
                    let c = uk.dot(&ht.column(j));
                    p.column_mut(j).axpy(-c, &uk, 1.0);
                }
            }
        }
        p
    } else {
        ht
    };
    let (body_unknown_singular_values, body_unknown_column_norms) =
        singular_values_and_norms(&projected);
    ObservabilityReport {
        singular_values,
        column_norms,
        condition,
        body_unknown_singular_values,
        body_unknown_column_norms,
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

    #[test]
    fn a_biased_body_offset_in_the_estimate_is_refitted() {
        // The intrafraction EKF's x_hat carries the model error: here its body offset is 3 mm
        // (CC) and 0.5 deg off the true one and its couch 0.05 deg off the command. The
        // skull's CC translation moves one to one with the neck length and with p^b, so the
        // literal update of Eq. (7-37) puts the 3 mm into the neck length. Expected: refitting
        // p^b (docs/parameter-estimation.md) recovers the true length (10 % longer, Eq. 7-40)
        // to the prior's pull (the model is affine: Gauss-Newton is exact in one step), the
        // body offset with it, and the literal update is off by about the 3 mm.
        let model = LinearModel::two_roi(33);
        let r = thesis_measurement_noise();
        let theta0 = model.nominal_parameters();
        let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![0.02f64.powi(2), 1.0]));
        let q_theta = DMatrix::zeros(2, 2);
        let mut truth = theta0.clone();
        truth[0] *= 1.1;
        let u = input(&Pose::zeros(), &model.u_ref);
        let pb = Pose::new(0.0, 0.0, 0.01, 0.002, -0.001, 0.0);
        let x = true_state(&model, &u, &pb);
        let y = model.output_with_parameters(&x, &u, &truth).unwrap();
        let z: Vec<Pose> = (0..2)
            .map(|i| y.fixed_rows::<6>(6 * i).into_owned())
            .collect();
        let mut x_hat = x;
        x_hat[6 + 4] += 3e-3;
        x_hat[6] += 0.5f64.to_radians();
        x_hat[0] += 0.05f64.to_radians();
        let mut refit = ParameterEstimator::new(theta0.clone(), p0.clone(), q_theta.clone(), r);
        let up = refit
            .update_fraction_detailed(&model, &x_hat, &u, &z, &[true, true])
            .unwrap();
        let mut literal = ParameterEstimator::new(theta0, p0, q_theta, r);
        literal.body_offset = BodyOffset::FromEstimate;
        literal
            .update_fraction(&model, &x_hat, &u, &z, &[true, true])
            .unwrap();
        let (e_refit, e_literal) = (refit.theta[0] - truth[0], literal.theta[0] - truth[0]);
        eprintln!(
            "neck length error: refitted {:.4} mm, literal {:.4} mm; body offset error {:.2e}",
            e_refit * 1e3,
            e_literal * 1e3,
            (up.body_offset - pb).amax()
        );
        // The prior (0.02 m on a 19.4 mm change) pulls the refitted estimate by ~16 um
        // (measured); the criterion of Section 7-5-4 is the neck length to 1 mm.
        assert!(up.body_refitted);
        assert!(e_refit.abs() < 5e-5, "{e_refit}");
        assert!((up.body_offset - pb).amax() < 5e-5);
        assert!(e_literal.abs() > 2e-3, "{e_literal}");
        assert!(
            up.residual_after < 1e-2 * up.residual_before,
            "{} -> {}",
            up.residual_before,
            up.residual_after
        );
    }

    #[test]
    fn without_the_body_roi_theta_is_not_observable_with_an_unknown_body_offset() {
        // Only the skull registered: a body offset change can explain any skull pose, so the
        // registration says nothing about theta once p^b is estimated too. Expected: the
        // body-unknown singular values vanish (to the finite-difference round-off), theta and
        // its covariance stay at the prior, and p^b absorbs the skull's offset. The literal
        // update (x_hat's p^b) instead moves theta.
        let model = LinearModel::two_roi(34);
        let r = thesis_measurement_noise();
        let theta0 = model.nominal_parameters();
        let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![0.02f64.powi(2), 1.0]));
        let u = input(&Pose::zeros(), &model.u_ref);
        let x = true_state(&model, &u, &Pose::zeros());
        let mut truth = theta0.clone();
        truth[0] *= 1.05;
        let y = model.output_with_parameters(&x, &u, &truth).unwrap();
        let z: Vec<Pose> = (0..2)
            .map(|i| y.fixed_rows::<6>(6 * i).into_owned())
            .collect();
        let zero = DMatrix::zeros(2, 2);
        let mut a = ParameterEstimator::new(theta0.clone(), p0.clone(), zero.clone(), r);
        let up = a
            .update_fraction_detailed(&model, &x, &u, &z, &[false, true])
            .unwrap();
        eprintln!(
            "skull only: singular values p^b known {:?}, unknown {:?}",
            up.observability.singular_values.as_slice(),
            up.observability.body_unknown_singular_values.as_slice()
        );
        assert!(up.body_refitted);
        assert!(
            up.observability.body_unknown_singular_values.amax()
                < 1e-6 * up.observability.singular_values[0]
        );
        assert!((&a.theta - &theta0).amax() < 1e-9, "{}", a.theta);
        assert!((&a.p - &p0).amax() < 1e-9 * p0.amax(), "{}", a.p);
        let mut b = ParameterEstimator::new(theta0.clone(), p0, zero, r);
        b.body_offset = BodyOffset::FromEstimate;
        b.update_fraction(&model, &x, &u, &z, &[false, true])
            .unwrap();
        assert!((b.theta[0] - truth[0]).abs() < 1e-4, "literal: {}", b.theta);
    }

    #[test]
    fn body_unknown_observability_is_the_schur_complement() {
        // Expected: the singular values of theta with p^b estimated too are the square roots
        // of the eigenvalues of the Schur complement of the information matrix,
        // I_tt - I_tb I_bb^-1 I_bt with I = H^T R^-1 H (computed here independently), and never
        // above those with p^b known.
        let model = LinearModel::two_roi(35);
        let r = thesis_measurement_noise();
        let u = input(&Pose::zeros(), &model.u_ref);
        let x = true_state(&model, &u, &Pose::zeros());
        let theta = model.nominal_parameters();
        let ht = analytic_parameter_jacobian(&model);
        // dy/dp^b of the affine model: identity per ROI plus J_i d q_eq / d p^b.
        let mut h = DMatrix::zeros(12, 8);
        h.columns_mut(0, 2).copy_from(&ht);
        for i in 0..2 {
            let b = nalgebra::Matrix6::identity() + model.jacobians[i] * model.d_body;
            h.view_mut((6 * i, 2), (6, 6)).copy_from(&b);
        }
        // Check that block against the model (central differences of the output).
        for k in 0..6 {
            let (mut xp, mut xm) = (x, x);
            xp[6 + k] += 1e-6;
            xm[6 + k] -= 1e-6;
            let d = (model.output_with_parameters(&xp, &u, &theta).unwrap()
                - model.output_with_parameters(&xm, &u, &theta).unwrap())
                / 2e-6;
            assert!((d - h.column(2 + k)).amax() < 1e-8);
        }
        let rep = observability_with_body(&h, 2, &r, 2);
        let rinv = DMatrix::from_diagonal(&DVector::from_iterator(
            12,
            (0..12).map(|i| 1.0 / r[(i % 6, i % 6)]),
        ));
        let info = h.transpose() * rinv * &h;
        let itt = info.view((0, 0), (2, 2)).into_owned();
        let itb = info.view((0, 2), (2, 6)).into_owned();
        let ibb = info.view((2, 2), (6, 6)).into_owned();
        let schur = itt - &itb * ibb.try_inverse().unwrap() * itb.transpose();
        let mut expected: Vec<f64> = schur
            .symmetric_eigenvalues()
            .iter()
            .map(|v| v.max(0.0).sqrt())
            .collect();
        expected.sort_by(|a, b| b.total_cmp(a));
        eprintln!(
            "p^b known {:?}, p^b unknown {:?} (Schur {:?})",
            rep.singular_values.as_slice(),
            rep.body_unknown_singular_values.as_slice(),
            expected
        );
        for (s, e) in rep.body_unknown_singular_values.iter().zip(&expected) {
            assert!((s - e).abs() < 1e-6 * expected[0], "{s} vs {e}");
        }
        for (u, k) in rep
            .body_unknown_singular_values
            .iter()
            .zip(rep.singular_values.iter())
        {
            assert!(*u <= k * (1.0 + 1e-12));
        }
    }
}
