//! The correction `du` of one iteration: the unconstrained minimum-norm controller (Eq. 7-26),
//! the constrained controller with force correction (Table 7-1, Eqs. 7-28, 7-29) and the bounded
//! least-squares controller used without force correction (Section 7-5-1 step 7).
//!
//! The constrained problems are solved with Clarabel, written as
//! `min 1/2 v^T P v + q^T v  s.t.  A v + s = b, s >= 0`.
//!
//! Force correction, variables `v = [du (14); s_N (6)]`:
//! * tracking `||L^-1 (e - M du)||^2 = (e - M du)^T W (e - M du)`, `e = r - y_k`;
//! * regularisation `lambda ||1 - S_N (F + N du) / F_min||^2`;
//! * penalty `sigma ||max(0, 1 - S_N (F + N du) / F_min)||^2`, made exact with slacks:
//!   `sigma ||s_N||^2` with `s_N >= 0` and `s_N >= 1 - S_N (F + N du) / F_min`. At the optimum
//!   each `s_N,i` sits on the larger of its two lower bounds, i.e. equals the max() term.
//!   (The thesis solves the non-smooth penalty with `fmincon`'s SQP; the slack form is the same
//!   convex problem.)
//! * hard: `N du / F_max <= 1 - F / F_max` (Eq. 7-29), `lo <= du <= hi` (pistons
//!   `0 <= u^m + du^m <= 1` of Eq. 7-29 and the per-iteration step limits of the safety layer).
//!
//! Bounded least squares (no force correction): `||L^-1 (e - M du)||^2 + eps ||du||^2` with the
//! same hard constraints. `M` has a 3-dimensional null space (the opposing pairs); the small
//! Tikhonov term `eps = tikhonov * trace(M^T W M) / 14` makes the Hessian positive definite and
//! selects (approximately, to relative order `eps / sigma_min^2`) the minimum-norm solution of
//! Eq. (7-26) when no bound is active. The `F_max` constraint is kept: the safety requirement
//! holds with or without force correction.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector, SMatrix};

use crate::{Input, Pistons, ACTUATORS, INPUT_DIM, SIDE_ACTUATORS};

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
    /// Bounds on the step, `lo <= du <= hi` ([`crate::Limits::step_box`]).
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
    fn from_status(s: SolverStatus) -> Self {
        match s {
            SolverStatus::Solved => Self::Solved,
            SolverStatus::AlmostSolved => Self::AlmostSolved,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                Self::PrimalInfeasible
            }
            SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
                Self::DualInfeasible
            }
            SolverStatus::MaxIterations => Self::MaxIterations,
            SolverStatus::NumericalError => Self::NumericalError,
            _ => Self::Failed,
        }
    }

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

fn csc(m: &DMatrix<f64>, upper_only: bool) -> CscMatrix<f64> {
    let mut colptr = Vec::with_capacity(m.ncols() + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for j in 0..m.ncols() {
        let last = if upper_only {
            (j + 1).min(m.nrows())
        } else {
            m.nrows()
        };
        for i in 0..last {
            let v = m[(i, j)];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m.nrows(), m.ncols(), colptr, rowval, nzval)
}

fn solve(
    p: DMatrix<f64>,
    q: DVector<f64>,
    a: DMatrix<f64>,
    b: DVector<f64>,
    limit_rows: std::ops::Range<usize>,
) -> QpSolution {
    let finite = p
        .iter()
        .chain(q.iter())
        .chain(a.iter())
        .chain(b.iter())
        .all(|v| v.is_finite());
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
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .build()
        .expect("valid Clarabel settings");
    let cones: [SupportedConeT<f64>; 1] = [NonnegativeConeT(sol.a.nrows())];
    let pc = csc(&sol.p, true);
    let ac = csc(&sol.a, false);
    let mut solver = match DefaultSolver::new(
        &pc,
        sol.q.as_slice(),
        &ac,
        sol.b.as_slice(),
        &cones,
        settings,
    ) {
        Ok(s) => s,
        Err(_) => return sol,
    };
    solver.solve();
    let s = &solver.solution;
    sol.outcome = QpOutcome::from_status(s.status);
    sol.iterations = s.iterations;
    sol.primal = DVector::from_vec(s.x.clone());
    sol.dual = DVector::from_vec(s.z.clone());
    sol.slack = DVector::from_vec(s.s.clone());
    if sol.outcome.usable() && sol.primal.iter().all(|v| v.is_finite()) {
        sol.delta_u = Input::from_iterator(sol.primal.iter().take(INPUT_DIM).copied());
    } else if sol.outcome.usable() {
        sol.outcome = QpOutcome::NumericalError;
    }
    sol
}

/// Rows shared by both QPs: `N du / F_max <= 1 - F / F_max` (8) and `lo <= du <= hi` (28).
fn limit_constraints(pb: &TrackingProblem, nvar: usize) -> (DMatrix<f64>, DVector<f64>) {
    let rows = ACTUATORS + 2 * INPUT_DIM;
    let mut a = DMatrix::zeros(rows, nvar);
    let mut b = DVector::zeros(rows);
    for i in 0..ACTUATORS {
        for j in 0..INPUT_DIM {
            a[(i, j)] = pb.sensitivity[(i, j)] / pb.f_max;
        }
        b[i] = 1.0 - pb.force[i] / pb.f_max;
    }
    for j in 0..INPUT_DIM {
        a[(ACTUATORS + j, j)] = 1.0;
        b[ACTUATORS + j] = pb.hi[j];
        a[(ACTUATORS + INPUT_DIM + j, j)] = -1.0;
        b[ACTUATORS + INPUT_DIM + j] = -pb.lo[j];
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
    let rows = nl + 2 * ns;
    let mut a = DMatrix::zeros(rows, nvar);
    let mut b = DVector::zeros(rows);
    a.rows_mut(0, nl).copy_from(&al);
    b.rows_mut(0, nl).copy_from(&bl);
    for k in 0..ns {
        // -s_k <= 0
        a[(nl + k, INPUT_DIM + k)] = -1.0;
        // 1 - (S_N (F + N du))_k / F_min - s_k <= 0
        let r = nl + ns + k;
        for j in 0..INPUT_DIM {
            a[(r, j)] = -sn_n[(k, j)] / pb.f_min;
        }
        a[(r, INPUT_DIM + k)] = -1.0;
        b[r] = sn_f[k] / pb.f_min - 1.0;
    }
    solve(p, q, a, b, 0..nl)
}

/// Bounded least squares without force correction (Section 7-5-1 step 7; see module docs).
pub fn bounded_least_squares(pb: &TrackingProblem, tikhonov: f64) -> QpSolution {
    let (mtwm, mtwe) = tracking_terms(pb);
    let eps = tikhonov * (mtwm.trace() / INPUT_DIM as f64).max(f64::MIN_POSITIVE);
    let p = (mtwm + DMatrix::identity(INPUT_DIM, INPUT_DIM) * eps) * 2.0;
    let q = mtwe * -2.0;
    let (a, b) = limit_constraints(pb, INPUT_DIM);
    let nl = a.nrows();
    solve(p, q, a, b, 0..nl)
}
