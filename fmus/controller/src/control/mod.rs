//! The correction `du` of one iteration: the unconstrained minimum-norm controller (Eq. 7-26),
//! the constrained controller with force correction (Table 7-1, Eqs. 7-28, 7-29) and the bounded
//! least-squares controller used without force correction (Section 7-5-1 step 7).
//!
//! Data flow: a [`TrackingProblem`] -> [`force_correction`] or [`bounded_least_squares`] write
//! it as the QP `min 1/2 v^T P v + q^T v  s.t.  A v + s = b, s >= 0` (Clarabel's form) ->
//! `solve` runs the active-set method ([`active_set`]), where it gives up the structured
//! interior-point method ([`interior_point`]), and Clarabel ([`clarabel`]) where that does not
//! converge either (infeasible problems) -> a [`QpSolution`] that carries its problem data, so
//! that its KKT residuals can be checked. The formulations (the exact penalty with slacks, why
//! `F_max` bounds the side actuators only, the null-space Tikhonov term of the bounded least
//! squares) are derived in `docs/controller-qp.md`.

mod active_set;
mod clarabel;
mod interior_point;
#[cfg(test)]
mod tests;

use nalgebra::{DMatrix, DVector, SMatrix};

use crate::{Input, Pistons, ACTUATORS, INPUT_DIM, SIDE_ACTUATORS};
use active_set::active_set;
use clarabel::clarabel;
use interior_point::dense_interior_point;

/// Data of one correction (rows of ROIs that are not observed are left out by the caller).
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingProblem {
    /// `M_k` (6m x 14), Eq. (7-25).
    pub gain: DMatrix<f64>,
    /// Diagonal of `W = (L^T L)^-1` for the same rows, Eq. (7-22).
    pub weights: DVector<f64>,
    /// Tracking error `r - y_k` for the same rows.
    pub error: DVector<f64>,
    /// Current clamping forces `F_k`, N.
    pub force: Pistons,
    /// `N_k` (8x14), Eq. (7-27).
    pub sensitivity: SMatrix<f64, ACTUATORS, INPUT_DIM>,
    /// Bounds on the step, `lo <= du <= hi` ([`crate::Limits::correction_box`]).
    pub lo: Input,
    pub hi: Input,
    pub f_min: f64,
    pub f_max: f64,
    pub lambda: f64,
    pub sigma: f64,
}

/// Outcome of a QP solve, mapped from Clarabel's status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum QpOutcome {
    Solved,
    AlmostSolved,
    PrimalInfeasible,
    DualInfeasible,
    MaxIterations,
    NumericalError,
    /// Any other solver termination (time limit, lack of progress, not run).
    Failed,
}

impl QpOutcome {
    /// The primal solution can be used.
    pub fn usable(self) -> bool {
        matches!(self, Self::Solved | Self::AlmostSolved)
    }
}

/// KKT residuals of a QP solution, each normalised by the size of the terms it balances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KktResiduals {
    /// `||P v + q + A^T z||_inf / max(1, ||P v||, ||q||, ||A^T z||)`.
    pub stationarity: f64,
    /// `max(0, max_i (A v - b)_i) / max(1, ||A v||, ||b||)`.
    pub primal: f64,
    /// `max(0, -min_i z_i)`.
    pub dual: f64,
    /// `|(b - A v)^T z| / max(1, |v^T P v| + |q^T v|)`.
    pub complementarity: f64,
}

/// A QP solution with its problem data (dense; the problems are small), so that it can be
/// checked.
#[derive(Debug, Clone, PartialEq)]
pub struct QpSolution {
    pub outcome: QpOutcome,
    /// The correction `du`; zero unless the outcome is usable.
    pub delta_u: Input,
    /// Full primal `v`, dual `z` and cone slack `s` as returned by Clarabel.
    pub primal: DVector<f64>,
    pub dual: DVector<f64>,
    pub slack: DVector<f64>,
    pub iterations: u32,
    /// `P` (full symmetric), `q`, `A`, `b` of the solved problem.
    pub p: DMatrix<f64>,
    pub q: DVector<f64>,
    pub a: DMatrix<f64>,
    pub b: DVector<f64>,
    /// Rows of `A` that are hard limits (`F_max` and the step box), for detecting saturation.
    pub limit_rows: std::ops::Range<usize>,
}

impl QpSolution {
    /// KKT residuals computed from the returned primal and dual, Clarabel's sign convention
    /// (`P v + q + A^T z = 0`, `A v + s = b`, `s, z >= 0`, `s^T z = 0`).
    pub fn kkt_residuals(&self) -> KktResiduals {
        let v = &self.primal;
        let z = &self.dual;
        let pv = &self.p * v;
        let atz = self.a.transpose() * z;
        let stat = (&pv + &self.q + &atz).amax();
        let stat_scale = 1f64.max(pv.amax()).max(self.q.amax()).max(atz.amax());
        let av = &self.a * v;
        let viol = (&av - &self.b).max().max(0.0);
        let prim_scale = 1f64.max(av.amax()).max(self.b.amax());
        let gap = (&self.b - &av).dot(z).abs();
        let obj_scale = 1f64.max(v.dot(&pv).abs() + self.q.dot(v).abs());
        KktResiduals {
            stationarity: stat / stat_scale,
            primal: viol / prim_scale,
            dual: (-z.min()).max(0.0),
            complementarity: gap / obj_scale,
        }
    }

    /// A hard limit (`F_max` or a step/piston bound) is active at the solution: its row slack is
    /// below `tol` (rows are scaled to order one or to the step units).
    pub fn limit_active(&self, tol: f64) -> bool {
        if !self.outcome.usable() {
            return false;
        }
        let av = &self.a * &self.primal;
        self.limit_rows.clone().any(|i| self.b[i] - av[i] < tol)
    }
}

/// Unconstrained minimum-norm correction, Eq. (7-26):
/// `du = V_1 Sigma^-1 U_1^T L^-1 e` with `L^-1 M = U Sigma V^T`; singular values below
/// `rank_tol * sigma_max` are treated as zero.
pub fn minimum_norm_correction(
    gain: &DMatrix<f64>,
    weights: &DVector<f64>,
    error: &DVector<f64>,
    rank_tol: f64,
) -> Input {
    let sqrt_w = weights.map(f64::sqrt);
    let lm = DMatrix::from_fn(gain.nrows(), gain.ncols(), |i, j| sqrt_w[i] * gain[(i, j)]);
    let le = error.component_mul(&sqrt_w);
    // nalgebra's SVD does not terminate on NaN/inf: a non-finite model gives no correction.
    if !lm.iter().chain(le.iter()).all(|v| v.is_finite()) {
        return Input::zeros();
    }
    let svd = lm.svd(true, true);
    let smax = svd.singular_values.max();
    let tol = rank_tol * smax;
    let u = svd.u.as_ref().expect("u computed");
    let vt = svd.v_t.as_ref().expect("v_t computed");
    let mut du = DVector::zeros(gain.ncols());
    for (k, &s) in svd.singular_values.iter().enumerate() {
        if s > tol {
            let coef = u.column(k).dot(&le) / s;
            du += vt.row(k).transpose() * coef;
        }
    }
    Input::from_iterator(du.iter().copied())
}

/// Clarabel's gap and feasibility tolerances (defaults 1e-8), tightened because the objective is
/// flat along the null space of `M` (curvature `lambda` or Tikhonov only).
pub const TOL: f64 = 1e-10;

fn solve(
    p: DMatrix<f64>,
    q: DVector<f64>,
    a: DMatrix<f64>,
    b: DVector<f64>,
    limit_rows: std::ops::Range<usize>,
    first_input: usize,
) -> QpSolution {
    // (A branch-free fold per slice: an early-exit chain costs a tenth of the solve.)
    let all_finite = |x: &[f64]| x.iter().fold(true, |ok, v| ok & v.is_finite());
    let finite = all_finite(p.as_slice())
        && all_finite(q.as_slice())
        && all_finite(a.as_slice())
        && all_finite(b.as_slice());
    let n = p.nrows();
    let mut sol = QpSolution {
        outcome: QpOutcome::NumericalError,
        delta_u: Input::zeros(),
        primal: DVector::zeros(n),
        dual: DVector::zeros(a.nrows()),
        slack: DVector::zeros(a.nrows()),
        iterations: 0,
        p,
        q,
        a,
        b,
        limit_rows,
    };
    if !finite {
        return sol;
    }
    // The problems are small and structured: the active-set method first (exact KKT point of
    // the strictly convex problem in a few dual steps, [`active_set`]), the interior-point
    // method that exploits the structure if it gives up (about thirty times faster than
    // Clarabel's sparse one on these problems, benches/step.rs), Clarabel if that does not
    // converge either.
    let first = active_set(&sol.p, &sol.q, &sol.a, &sol.b)
        .or_else(|| dense_interior_point(&sol.p, &sol.q, &sol.a, &sol.b));
    if let Some((v, z, s, iterations)) = first {
        if v.iter().all(|x| x.is_finite()) {
            sol.outcome = QpOutcome::Solved;
            sol.iterations = iterations;
            sol.delta_u = input_of(&v, first_input);
            sol.primal = v;
            sol.dual = z;
            sol.slack = s;
            return sol;
        }
    }
    clarabel(sol, first_input)
}

/// The step `du` held in `v`: variable `k` is input `first_input + k` (inputs past the
/// variables stay zero, variables past the inputs are slacks).
fn input_of(v: &DVector<f64>, first_input: usize) -> Input {
    let mut du = Input::zeros();
    for (k, &x) in v.iter().enumerate() {
        if first_input + k < INPUT_DIM {
            du[first_input + k] = x;
        }
    }
    du
}

/// Rows shared by both QPs: `S_N N du / F_max <= 1 - S_N F / F_max` (6, the clamping force
/// of the side actuators, see `docs/controller-qp.md`) and `lo <= du <= hi` (28).
fn limit_constraints(pb: &TrackingProblem, nvar: usize) -> (DMatrix<f64>, DVector<f64>) {
    let nf = SIDE_ACTUATORS;
    let rows = nf + 2 * INPUT_DIM;
    let mut a = DMatrix::zeros(rows, nvar);
    let mut b = DVector::zeros(rows);
    for i in 0..nf {
        for j in 0..INPUT_DIM {
            a[(i, j)] = pb.sensitivity[(i, j)] / pb.f_max;
        }
        b[i] = 1.0 - pb.force[i] / pb.f_max;
    }
    for j in 0..INPUT_DIM {
        a[(nf + j, j)] = 1.0;
        b[nf + j] = pb.hi[j];
        a[(nf + INPUT_DIM + j, j)] = -1.0;
        b[nf + INPUT_DIM + j] = -pb.lo[j];
    }
    (a, b)
}

/// `M^T W M` and `M^T W e`.
fn tracking_terms(pb: &TrackingProblem) -> (DMatrix<f64>, DVector<f64>) {
    let wm = DMatrix::from_fn(pb.gain.nrows(), INPUT_DIM, |i, j| {
        pb.weights[i] * pb.gain[(i, j)]
    });
    (pb.gain.transpose() * &wm, wm.transpose() * &pb.error)
}

/// Constrained controller with force correction, Table 7-1 and Eqs. (7-28), (7-29).
pub fn force_correction(pb: &TrackingProblem) -> QpSolution {
    let use_slack = pb.sigma > 0.0;
    let ns = if use_slack { SIDE_ACTUATORS } else { 0 };
    let nvar = INPUT_DIM + ns;
    let (mtwm, mtwe) = tracking_terms(pb);
    let sn_n = pb.sensitivity.fixed_rows::<SIDE_ACTUATORS>(0).into_owned(); // S_N N
    let sn_f = pb.force.fixed_rows::<SIDE_ACTUATORS>(0).into_owned(); // S_N F
    let c_f = 1.0 / (pb.f_min * pb.f_min);
    let mut p = DMatrix::zeros(nvar, nvar);
    let mut q = DVector::zeros(nvar);
    // H = 2 M^T W M + 2 lambda / F_min^2 N^T S_N^T S_N N, Eq. (7-29)
    let ntn = sn_n.transpose() * sn_n;
    // c = -2 M^T W (r - y) - 2 lambda / F_min^2 N^T S_N^T (F_min - S_N F), Eq. (7-29)
    let ntf = sn_n.transpose() * sn_f.map(|f| pb.f_min - f);
    for i in 0..INPUT_DIM {
        for j in 0..INPUT_DIM {
            p[(i, j)] = 2.0 * mtwm[(i, j)] + 2.0 * pb.lambda * c_f * ntn[(i, j)];
        }
        q[i] = -2.0 * mtwe[i] - 2.0 * pb.lambda * c_f * ntf[i];
    }
    for k in 0..ns {
        p[(INPUT_DIM + k, INPUT_DIM + k)] = 2.0 * pb.sigma;
    }
    let (al, bl) = limit_constraints(pb, nvar);
    let nl = al.nrows();
    let rows = nl + ns;
    let mut a = DMatrix::zeros(rows, nvar);
    let mut b = DVector::zeros(rows);
    a.rows_mut(0, nl).copy_from(&al);
    b.rows_mut(0, nl).copy_from(&bl);
    for k in 0..ns {
        // 1 - (S_N (F + N du))_k / F_min - s_k <= 0 (no s_k >= 0 row: docs/controller-qp.md)
        let r = nl + k;
        for j in 0..INPUT_DIM {
            a[(r, j)] = -sn_n[(k, j)] / pb.f_min;
        }
        a[(r, INPUT_DIM + k)] = -1.0;
        b[r] = sn_f[k] / pb.f_min - 1.0;
    }
    solve(p, q, a, b, 0..nl, 0)
}

/// Bounded least squares without force correction (Section 7-5-1 step 7; see docs/controller-qp.md).
/// The Tikhonov term acts on the null space of `L^-1 M` only (singular values below
/// `rank_tol * sigma_max`), `eps ||V_2^T du||^2` with `eps = tikhonov * trace(M^T W M) / 14`:
/// the unconstrained optimum is then exactly Eq. (7-26) for any `eps > 0`, and `eps` only
/// decides how the null space is used when a bound is active.
pub fn bounded_least_squares(pb: &TrackingProblem, tikhonov: f64, rank_tol: f64) -> QpSolution {
    let (mtwm, mtwe) = tracking_terms(pb);
    let eps = tikhonov * (mtwm.trace() / INPUT_DIM as f64).max(f64::MIN_POSITIVE);
    // Null space of L^-1 M: complement of its row space (SVD; V_1 = rows of V^T kept).
    let sqrt_w = pb.weights.map(f64::sqrt);
    let lm = DMatrix::from_fn(pb.gain.nrows(), INPUT_DIM, |i, j| {
        sqrt_w[i] * pb.gain[(i, j)]
    });
    // nalgebra's SVD does not terminate on NaN/inf; such a model is refused before the QP.
    let lm = if lm.iter().all(|v| v.is_finite()) {
        lm
    } else {
        DMatrix::zeros(lm.nrows(), INPUT_DIM)
    };
    let svd = lm.svd(false, true);
    let vt = svd.v_t.as_ref().expect("v_t computed");
    let smax = svd.singular_values.max();
    let mut null_proj = DMatrix::identity(INPUT_DIM, INPUT_DIM);
    for (k, &sv) in svd.singular_values.iter().enumerate() {
        if sv > rank_tol * smax {
            let v = vt.row(k).transpose();
            null_proj -= &v * v.transpose();
        }
    }
    let p = (mtwm + null_proj * eps) * 2.0;
    let q = mtwe * -2.0;
    let (a, b) = limit_constraints(pb, INPUT_DIM);
    let nl = a.nrows();
    solve(p, q, a, b, 0..nl, 0)
}

/// The minimum-norm deflation of the side pistons that brings the predicted clamping force
/// to `F_max` (the safety layer's fallback when the measured `S_N F` is above `F_max`, see
/// [`crate::safety`]): `min ||du_s||^2` over the six side-piston steps `du_s` subject to
/// `-u^m_s <= du_s <= 0` and `S_N (F + N du) <= F_max` (Eq. 7-29's row, with `N_k` of
/// Eq. 7-27), the couch and the back pair held (`du = 0` there). The constraint couples the
/// actuators: deflating one moves the head towards it and can raise its same-side
/// neighbours' forces. `PrimalInfeasible` when no deflation in the box satisfies the bound.
pub fn deflation_step(
    force: &Pistons,
    sensitivity: &SMatrix<f64, ACTUATORS, INPUT_DIM>,
    u: &Input,
    f_max: f64,
) -> QpSolution {
    let ns = SIDE_ACTUATORS;
    let p = DMatrix::identity(ns, ns) * 2.0;
    let q = DVector::zeros(ns);
    let mut a = DMatrix::zeros(3 * ns, ns);
    let mut b = DVector::zeros(3 * ns);
    for i in 0..ns {
        // (S_N N)_{i, side} du_s / F_max <= 1 - (S_N F)_i / F_max
        for j in 0..ns {
            a[(i, j)] = sensitivity[(i, 6 + j)] / f_max;
        }
        b[i] = 1.0 - force[i] / f_max;
        // du_s <= 0 (deflation only) and -du_s <= u^m_s
        a[(ns + i, i)] = 1.0;
        a[(2 * ns + i, i)] = -1.0;
        b[2 * ns + i] = u[6 + i].clamp(0.0, 1.0);
    }
    solve(p, q, a, b, 0..3 * ns, 6)
}
