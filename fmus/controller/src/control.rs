//! The correction `du` of one iteration: the unconstrained minimum-norm controller (Eq. 7-26),
//! the constrained controller with force correction (Table 7-1, Eqs. 7-28, 7-29) and the bounded
//! least-squares controller used without force correction (Section 7-5-1 step 7).
//!
//! The constrained problems are written as `min 1/2 v^T P v + q^T v  s.t.  A v + s = b,
//! s >= 0` (Clarabel's form) and solved by an active-set method ([`active_set`]: the exact
//! KKT point of the strictly convex problem, verified, in a few changes of the working set),
//! then, where it gives up, by a small interior-point method that exploits their structure
//! ([`dense_interior_point`]: bounds on the diagonal, the penalty slacks eliminated, one
//! 14 x 14 Cholesky factorisation per iteration), with Clarabel as the fallback when that
//! does not converge either (infeasible problems) and as the reference in the tests.
//!
//! Force correction, variables `v = [du (14); s_N (6)]`:
//! * tracking `||L^-1 (e - M du)||^2 = (e - M du)^T W (e - M du)`, `e = r - y_k`;
//! * regularisation `lambda ||1 - S_N (F + N du) / F_min||^2`;
//! * penalty `sigma ||max(0, 1 - S_N (F + N du) / F_min)||^2`, made exact with slacks:
//!   `sigma ||s_N||^2` with `s_N >= 1 - S_N (F + N du) / F_min`. At the optimum each
//!   `s_N,i` equals the max() term: for fixed `du`, `min sigma s^2` over `s >= t` is
//!   `s = max(0, t)`, since `s = 0` is the unconstrained minimum. A bound `s_N >= 0` would
//!   therefore not change the solution (it did hold the rows in an earlier version, and the
//!   tests compare with that formulation solved by Clarabel), but it made every inactive
//!   penalty a degenerate pair for the interior-point method (`s_N -> 0` with its multiplier
//!   `2 sigma s_N -> 0`), which slowed the final iterations to linear convergence (11 -> 6
//!   iterations on the bench problem, measured). (The thesis solves the non-smooth penalty
//!   with `fmincon`'s SQP; the slack form is the same convex problem.)
//! * hard: `S_N N du / F_max <= 1 - S_N F / F_max` (Eq. 7-29, on the clamping force, see
//!   below), `lo <= du <= hi` (pistons `0 <= u^m + du^m <= 1` of Eq. 7-29 and the
//!   per-iteration step limits of the safety layer; with the measured `S_N F` above `F_max`
//!   the side pistons' lower bounds are `-u^m`, the relief rule of [`crate::safety`]).
//!
//! `F_max` bounds the clamping force `S_N F`, the six side actuators (`S_N = [I_6 0]`), not all
//! eight. Eq. (7-29) writes `F_k + N_k du <= F_max` without `S_N`, but read literally it
//! contradicts the thesis' own Fig. 7-8 case 3 (`F_min` = 25 N > `F_max` = 20 N: "the clamping
//! force correctly reaches the maximum force"): the back pair carries the head's weight,
//! `F_g` = 42.8 N (Section 6-3-3), so the two back actuators cannot both stay below 20 N and
//! the literal constraint is infeasible or drives the back pistons towards 0 (in the
//! co-simulated `fmin_25_fmax_20` scenario 94 of 100 trials failed). Section 7-3-2 also says
//! "only the clamping
//! force of the side actuators is corrected", and the reference input (Eq. 7-38,
//! `patient::Patient::reference`) applies `F_max` to the sides only. The back pair is not
//! clamped by this constraint: its force is set by the head's weight (about `F_g / 2` each)
//! and by the back inputs, which stay in `0 <= u^m <= 1` and within the per-iteration step
//! limit, like every piston.
//!
//! Bounded least squares (no force correction): `||L^-1 (e - M du)||^2 + eps ||V_2^T du||^2` with
//! the same hard constraints. `M` has a 3-dimensional null space (the opposing pairs), spanned by
//! `V_2`; the Tikhonov term on that null space only makes the Hessian positive definite without
//! biasing the tracking: when no bound is active the optimum is exactly the minimum-norm step of
//! Eq. (7-26) (a full `eps ||du||^2` would bias it by `O(eps / sigma_min^2)` and leave the
//! objective too flat for the solver's gap tolerance to pin the null-space part). The `F_max`
//! constraint is kept: the safety requirement holds with or without force correction.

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
    first_input: usize,
) -> QpSolution {
    // (A branch-free fold per slice: this check ran at a tenth of the solve's cost as an
    // early-exit chain.)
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
    // method that exploits the structure if it gives up (the unstructured dense one it
    // replaced was already about ten times faster than Clarabel's sparse one here, and this
    // one is about three times faster than that, benches/step.rs), Clarabel if that does not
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

/// Solve `sol`'s problem data with Clarabel (the fallback of [`solve`]); variable `k` is
/// input `first_input + k`.
fn clarabel(mut sol: QpSolution, first_input: usize) -> QpSolution {
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .tol_gap_abs(TOL)
        .tol_gap_rel(TOL)
        .tol_feas(TOL)
        // Ruiz equilibration raised the iteration count on these problems (19 vs 12, measured);
        // presolve only removes infinite bounds, of which there are none.
        .equilibrate_enable(false)
        .presolve_enable(false)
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
        sol.delta_u = input_of(&sol.primal, first_input);
    } else if sol.outcome.usable() {
        sol.outcome = QpOutcome::NumericalError;
    }
    sol
}

/// Most changes of the active set in [`active_set`] before it gives up.
const ACTIVE_SET_STEPS: usize = 60;

/// Primal-dual active-set method for the strictly convex QP
/// `min 1/2 v^T P v + q^T v  s.t.  A v <= b` (Clarabel's form, `s = b - A v`), for the problems
/// here whose optimum has few active rows (the penalty slacks of the clamping forces, the odd
/// bound). With `P = L L^T` (Cholesky; `None` if `P` is not positive definite, where the
/// optimum need not be unique), the equality-constrained optimum on a working set `W` of rows
/// is `v = v0 - P^-1 A_W^T z_W` with `v0 = -P^-1 q` and the multipliers from the Schur
/// complement `(Y_W^T Y_W) z_W = A_W v0 - b_W`, `Y_W = L^-1 A_W^T` (Cholesky again; `None`
/// if the rows of `W` are dependent). From `W` empty: a row with `z < -TOL (1 + ||q||)`
/// leaves `W` (the most negative), else the most violated row (`A v - b > TOL (1 + ||b||)`)
/// enters, else `v` is the KKT point: stationary by construction, primal feasible and
/// dual feasible to the interior-point method's tolerances ([`dense_interior_point`]),
/// complementary exactly (`z = 0` off `W`, `s = 0` on `W` to round-off). Strict convexity
/// makes that point the unique optimum, the one the interior-point method approaches to its
/// tolerance. `None` (the caller then runs the interior-point method) after
/// [`ACTIVE_SET_STEPS`] changes of `W` (the method can cycle on degenerate problems) or on
/// non-finite values. Returns the primal, dual, slack and the number of changes of `W`.
fn active_set(
    p: &DMatrix<f64>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
) -> Option<IpmSolution> {
    let (m, n) = (a.nrows(), a.ncols());
    if p.nrows() != n || q.len() != n || b.len() != m {
        return None;
    }
    let chol = p.clone().cholesky()?;
    let l = chol.l();
    let v0 = chol.solve(&(-q));
    let av0 = a * &v0;
    let bn = 1.0 + b.amax();
    let qn = 1.0 + q.amax();
    let mut w: Vec<usize> = Vec::new();
    // Y_W's columns, L^-1 a_r for the rows r of W.
    let mut y: Vec<DVector<f64>> = Vec::new();
    let mut in_w = vec![false; m];
    for changes in 0..=ACTIVE_SET_STEPS {
        let k = w.len();
        let (v, z_w) = if k == 0 {
            (v0.clone(), DVector::zeros(0))
        } else {
            let g = DMatrix::from_fn(k, k, |i, j| y[i].dot(&y[j]));
            let rhs = DVector::from_fn(k, |i, _| av0[w[i]] - b[w[i]]);
            let z_w = g.cholesky()?.solve(&rhs);
            // P^-1 A_W^T z_W = L^-T (Y_W z_W).
            let mut yz = DVector::zeros(n);
            for (yi, zi) in y.iter().zip(z_w.iter()) {
                yz.axpy(*zi, yi, 1.0);
            }
            (&v0 - l.tr_solve_lower_triangular(&yz)?, z_w)
        };
        if !(v.iter().all(|x| x.is_finite()) && z_w.iter().all(|x| x.is_finite())) {
            return None;
        }
        if changes == ACTIVE_SET_STEPS {
            return None;
        }
        // A row whose multiplier has the wrong sign leaves the working set.
        if let Some((i, &zi)) = z_w.iter().enumerate().min_by(|x, y| x.1.total_cmp(y.1)) {
            if zi < -TOL * qn {
                in_w[w[i]] = false;
                w.remove(i);
                y.remove(i);
                continue;
            }
        }
        // The most violated row enters it.
        let av = a * &v;
        let worst = (0..m)
            .filter(|&r| !in_w[r])
            .map(|r| (r, av[r] - b[r]))
            .max_by(|x, y| x.1.total_cmp(&y.1));
        match worst {
            Some((r, viol)) if viol > TOL * bn => {
                let col = a.row(r).transpose();
                y.push(l.solve_lower_triangular(&col)?);
                w.push(r);
                in_w[r] = true;
            }
            _ => {
                let mut z = DVector::zeros(m);
                for (i, &r) in w.iter().enumerate() {
                    z[r] = z_w[i];
                }
                // Verified, not assumed (the working set's rows hold and the point is
                // stationary only as far as the Schur complement is well conditioned): the
                // interior-point method's stopping test on every row.
                let rd = p * &v + q + a.transpose() * &z;
                let feasible = (0..m).all(|r| av[r] - b[r] <= TOL * bn);
                if !(feasible && rd.amax() <= TOL * qn) {
                    return None;
                }
                let s = b - av;
                return Some((v, z, s, changes as u32));
            }
        }
    }
    None
}

/// Primal `v`, dual `z`, slack `s` and iterations of [`dense_interior_point`].
type IpmSolution = (DVector<f64>, DVector<f64>, DVector<f64>, u32);

/// The structure of `A` and `P` that the Newton system of [`dense_interior_point`] exploits.
///
/// * Rows with one nonzero are bounds (the step box): they add to the diagonal of
///   `P + A^T (Z/S) A` only.
/// * "Separable" variables (the penalty slacks `s_N`) have no off-diagonal entry in `P`, and
///   each appears in at most one general row, which holds no other separable variable. Their
///   block of the Newton matrix is diagonal and is eliminated (Schur complement): a general
///   row `r` holding slack `k` then acts on the dense variables with the weight
///   `w_r D'_k / (D'_k + w_r a_rk^2)`, `D'_k` being the slack's own diagonal (`P_kk` and its
///   bounds), and the Cholesky factorisation is of the 14 x 14 block of `du` only.
/// * General rows whose dense parts are multiples of one another (the `F_max` and penalty
///   rows of an actuator) share one rank-one term of the Newton matrix ([`Self::direction`]).
///
/// The structure is found from the numbers (exact zeros), not assumed, so any problem in
/// this form is solved; one without it only costs more. Variables are held in the order `[dense; separable]` inside the solver.
struct Structure {
    /// Original index of each internal variable (dense first).
    order: Vec<usize>,
    dense: usize,
    /// Dense block of `P` (row-major, `dense x dense`) and its packed lower triangle.
    p_dense: Vec<f64>,
    p_lower: Vec<f64>,
    /// Diagonal of `P` on the separable variables.
    p_sep: Vec<f64>,
    /// Bound rows: (row, internal variable, coefficient).
    bounds: Vec<(usize, usize, f64)>,
    /// General rows: the row index, their dense part (`dense` entries each, in `coef`) and
    /// the separable variable (internal index minus `dense`) with its coefficient.
    general: Vec<(usize, Option<(usize, f64)>)>,
    coef: Vec<f64>,
    /// For each general row, its direction (the general row whose dense part it is a multiple
    /// of, itself if none earlier) and the multiple: the `F_max` row and the penalty row of an
    /// actuator share `(S_N N)_k`. Used for the Newton matrix only (one rank-one term per
    /// direction); the residuals use the rows as they are.
    direction: Vec<(usize, f64)>,
}

impl Structure {
    fn of(p: &DMatrix<f64>, a: &DMatrix<f64>) -> Self {
        let (m, n) = (a.nrows(), a.ncols());
        let col = |j: usize| &a.as_slice()[j * m..(j + 1) * m];
        // Nonzeros and the last nonzero column of each row (the column of a bound).
        let mut row_nnz = vec![0usize; m];
        let mut last = vec![0usize; m];
        for j in 0..n {
            for ((c, l), &x) in row_nnz.iter_mut().zip(&mut last).zip(col(j)) {
                if x != 0.0 {
                    *c += 1;
                    *l = j;
                }
            }
        }
        // Separable candidates in index order; a general row may take one of them.
        let mut row_taken = vec![false; m];
        let mut separable = vec![false; n];
        for j in 0..n {
            let pj = &p.as_slice()[j * n..(j + 1) * n];
            let diagonal_p = (0..n).all(|i| i == j || (pj[i] == 0.0 && p[(j, i)] == 0.0));
            if !diagonal_p {
                continue;
            }
            let mut general = col(j)
                .iter()
                .enumerate()
                .filter(|&(i, &x)| x != 0.0 && row_nnz[i] > 1);
            match (general.next(), general.next()) {
                (None, _) => separable[j] = true,
                (Some((i, _)), None) if !row_taken[i] => {
                    separable[j] = true;
                    row_taken[i] = true;
                }
                _ => {}
            }
        }
        let order: Vec<usize> = (0..n)
            .filter(|&j| !separable[j])
            .chain((0..n).filter(|&j| separable[j]))
            .collect();
        let dense = order.iter().filter(|&&j| !separable[j]).count();
        let mut internal = vec![0; n];
        for (k, &j) in order.iter().enumerate() {
            internal[j] = k;
        }
        // (Column-major slices: P is symmetric up to rounding; entry (i, j) is pc(j)[i].)
        let pc = |j: usize| &p.as_slice()[j * n..(j + 1) * n];
        let mut p_dense = Vec::with_capacity(dense * dense);
        let mut p_lower = Vec::with_capacity(dense * (dense + 1) / 2);
        for (r, &i) in order[..dense].iter().enumerate() {
            for (c, &j) in order[..dense].iter().enumerate() {
                p_dense.push(pc(j)[i]);
                if c <= r {
                    p_lower.push(pc(j)[i]);
                }
            }
        }
        let p_sep = order[dense..].iter().map(|&j| pc(j)[j]).collect();
        let mut bounds = Vec::with_capacity(m);
        let mut general = Vec::with_capacity(m);
        let mut coef = Vec::with_capacity(m * dense);
        for i in 0..m {
            if row_nnz[i] <= 1 {
                // (A row of zeros is kept as a bound with coefficient 0.)
                let j = last[i];
                bounds.push((i, internal[j], col(j)[i]));
                continue;
            }
            coef.extend(order[..dense].iter().map(|&j| col(j)[i]));
            let sep = order[dense..]
                .iter()
                .find(|&&j| col(j)[i] != 0.0)
                .map(|&j| (internal[j] - dense, col(j)[i]));
            general.push((i, sep));
        }
        let row = |g: usize| &coef[g * dense..(g + 1) * dense];
        // Largest entry of each row: (index, value).
        let peak: Vec<(usize, f64)> = (0..general.len())
            .map(|g| {
                row(g)
                    .iter()
                    .enumerate()
                    .fold((0, 0.0f64), |best, (j, &x)| {
                        if x.abs() > best.1.abs() {
                            (j, x)
                        } else {
                            best
                        }
                    })
            })
            .collect();
        let mut direction: Vec<(usize, f64)> = Vec::with_capacity(general.len());
        for g in 0..general.len() {
            // Row g = c row h to 1e-13 of its largest entry, c fixed at h's largest entry.
            let tol = 1e-13 * peak[g].1.abs();
            let d = (0..g)
                .filter(|&h| direction[h].0 == h && peak[h].1 != 0.0)
                .find_map(|h| {
                    let c = row(g)[peak[h].0] / peak[h].1;
                    row(g)
                        .iter()
                        .zip(row(h))
                        .all(|(x, y)| (x - c * y).abs() <= tol)
                        .then_some((h, c))
                })
                .unwrap_or((g, 1.0));
            direction.push(d);
        }
        Self {
            order,
            dense,
            p_dense,
            p_lower,
            p_sep,
            bounds,
            general,
            coef,
            direction,
        }
    }

    fn row(&self, g: usize) -> &[f64] {
        &self.coef[g * self.dense..(g + 1) * self.dense]
    }

    /// `out = A x` (`x` internal).
    fn mul(&self, x: &[f64], out: &mut [f64]) {
        for &(i, j, c) in &self.bounds {
            out[i] = c * x[j];
        }
        for (g, &(i, sep)) in self.general.iter().enumerate() {
            let mut y = dot(self.row(g), &x[..self.dense]);
            if let Some((k, c)) = sep {
                y += c * x[self.dense + k];
            }
            out[i] = y;
        }
    }

    /// `out += A^T y` (`out` internal).
    fn mul_transpose_add(&self, y: &[f64], out: &mut [f64]) {
        for &(i, j, c) in &self.bounds {
            out[j] += c * y[i];
        }
        let (out_dense, out_sep) = out.split_at_mut(self.dense);
        for (g, &(i, sep)) in self.general.iter().enumerate() {
            let yi = y[i];
            for (o, a) in out_dense.iter_mut().zip(self.row(g)) {
                *o += a * yi;
            }
            if let Some((k, c)) = sep {
                out_sep[k] += c * yi;
            }
        }
    }
}

/// In-place Cholesky factorisation `H = L L^T` of the packed lower triangle `h` (row-major,
/// row `i` at `i (i + 1) / 2`); `inv_diag` receives `1 / L_ii`. `false` if `H` is not
/// (numerically) positive definite.
fn cholesky_packed(h: &mut [f64], inv_diag: &mut [f64]) -> bool {
    for i in 0..inv_diag.len() {
        // Rows before i (factored) and row i.
        let (done, rest) = h.split_at_mut(i * (i + 1) / 2);
        let row = &mut rest[..=i];
        for j in 0..i {
            let rj = &done[j * (j + 1) / 2..][..j];
            row[j] = (row[j] - dot(&row[..j], rj)) * inv_diag[j];
        }
        let x = row[i] - dot(&row[..i], &row[..i]);
        if !(x > 0.0 && x.is_finite()) {
            return false;
        }
        let d = x.sqrt();
        row[i] = d;
        inv_diag[i] = 1.0 / d;
    }
    true
}

/// Solve `L L^T x = x` in place with the factor of [`cholesky_packed`].
fn cholesky_solve_packed(l: &[f64], inv_diag: &[f64], x: &mut [f64]) {
    let n = inv_diag.len();
    for i in 0..n {
        let ri = i * (i + 1) / 2;
        x[i] = (x[i] - dot(&l[ri..ri + i], &x[..i])) * inv_diag[i];
    }
    for i in (0..n).rev() {
        let ri = i * (i + 1) / 2;
        let xi = x[i] * inv_diag[i];
        x[i] = xi;
        for (xk, lik) in x[..i].iter_mut().zip(&l[ri..ri + i]) {
            *xk -= lik * xi;
        }
    }
}

/// Largest step in (0, 1] keeping `x + alpha dx > 0`.
fn max_step(x: &[f64], dx: &[f64]) -> f64 {
    x.iter()
        .zip(dx)
        .filter(|(_, d)| **d < 0.0)
        .map(|(xi, d)| -xi / d)
        .fold(1.0f64, f64::min)
}

fn amax(x: &[f64]) -> f64 {
    x.iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

/// The Newton matrix `P + A^T W A` (`W = diag(w)`, `w = z / s`) of one interior-point
/// iteration, factorised through [`Structure`]: the Cholesky factor of the dense block's
/// Schur complement and the diagonal of the separable block.
struct Newton {
    /// Packed lower triangle of the Schur complement, then its factor `L`.
    l: Vec<f64>,
    /// `1 / L_ii`.
    inv_diag: Vec<f64>,
    /// The separable variables' diagonal without (`own`) and with (`sep`) their general row.
    d_own: Vec<f64>,
    d_sep: Vec<f64>,
    /// `w` of the factorisation.
    w: Vec<f64>,
    /// Weight of each direction's rank-one term ([`Structure::direction`]).
    dir_w: Vec<f64>,
}

impl Newton {
    fn new(st: &Structure, m: usize) -> Self {
        let ns = st.p_sep.len();
        Self {
            l: vec![0.0; st.p_lower.len()],
            inv_diag: vec![0.0; st.dense],
            d_own: vec![0.0; ns],
            d_sep: vec![0.0; ns],
            w: vec![0.0; m],
            dir_w: vec![0.0; st.general.len()],
        }
    }

    /// Assemble and factorise the matrix for the row weights `self.w`; `false` if it is not
    /// (numerically) positive definite.
    fn factor(&mut self, st: &Structure) -> bool {
        let nd = st.dense;
        let (h, w) = (&mut self.l, &self.w);
        h.copy_from_slice(&st.p_lower);
        self.d_own.copy_from_slice(&st.p_sep);
        for &(i, j, c) in &st.bounds {
            let x = w[i] * c * c;
            if j < nd {
                h[j * (j + 3) / 2] += x;
            } else {
                self.d_own[j - nd] += x;
            }
        }
        self.d_sep.copy_from_slice(&self.d_own);
        self.dir_w.fill(0.0);
        for (g, &(i, sep)) in st.general.iter().enumerate() {
            // A general row holding separable variable k acts on the dense block with the
            // weight w_r D'_k / (D'_k + w_r a_rk^2) once k is eliminated.
            let mut wg = w[i];
            if let Some((k, c)) = sep {
                let wc2 = w[i] * c * c;
                self.d_sep[k] += wc2;
                wg *= self.d_own[k] / (self.d_own[k] + wc2);
            }
            let (d, c) = st.direction[g];
            self.dir_w[d] += wg * c * c;
        }
        for (g, &wg) in self.dir_w.iter().enumerate() {
            if wg == 0.0 {
                continue;
            }
            let row = st.row(g);
            for (r, &ar) in row.iter().enumerate() {
                let f = wg * ar;
                if f != 0.0 {
                    let start = r * (r + 1) / 2;
                    for (x, &ac) in h[start..start + r + 1].iter_mut().zip(&row[..=r]) {
                        *x += f * ac;
                    }
                }
            }
        }
        self.d_sep.iter().all(|d| *d > 0.0 && d.is_finite())
            && cholesky_packed(&mut self.l, &mut self.inv_diag)
    }

    /// Solve `(P + A^T W A) x = x` in place (internal variable order).
    fn solve(&self, st: &Structure, x: &mut [f64]) {
        let (x_dense, x_sep) = x.split_at_mut(st.dense);
        // Eliminate the separable variables: rhs_d -= H_ds D^-1 rhs_s, column k of H_ds being
        // w_r a_rk a_r,dense for the general row r holding k.
        for (g, &(i, sep)) in st.general.iter().enumerate() {
            if let Some((k, c)) = sep {
                let f = self.w[i] * c * x_sep[k] / self.d_sep[k];
                for (o, a) in x_dense.iter_mut().zip(st.row(g)) {
                    *o -= a * f;
                }
            }
        }
        cholesky_solve_packed(&self.l, &self.inv_diag, x_dense);
        // Back-substitute: x_k = (rhs_k - H_kd x_d) / D_k.
        for (g, &(i, sep)) in st.general.iter().enumerate() {
            if let Some((k, c)) = sep {
                x_sep[k] -= self.w[i] * c * dot(st.row(g), x_dense);
            }
        }
        for (x, d) in x_sep.iter_mut().zip(&self.d_sep) {
            *x /= d;
        }
    }
}

/// Mehrotra predictor-corrector interior-point method for the dense convex QP
/// `min 1/2 v^T P v + q^T v  s.t.  A v + s = b, s >= 0` (the form handed to Clarabel), from an
/// infeasible start. Each iteration solves the reduced Newton system
/// `(P + A^T (Z/S) A) dv = -r_d - A^T S^-1 (r_c + Z r_p)`, by Cholesky of its dense block
/// after eliminating the bounds and the penalty slacks ([`Structure`], [`Newton`]; 6 or 14
/// variables), all buffers allocated before the first iteration. Stops when the primal and
/// dual residuals are below `TOL (1 + ||b||)`, `TOL (1 + ||q||)` and the mean
/// complementarity below `TOL`; `None` after 60 iterations or on a failed factorisation (the
/// caller then uses Clarabel).
fn dense_interior_point(
    p: &DMatrix<f64>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
) -> Option<IpmSolution> {
    let (m, n) = (a.nrows(), a.ncols());
    let st = Structure::of(p, a);
    let nd = st.dense;
    let b = b.as_slice();
    let q: Vec<f64> = st.order.iter().map(|&j| q[j]).collect();
    let bn = 1.0 + amax(b);
    let qn = 1.0 + amax(&q);
    let mut newton = Newton::new(&st, m);
    let (mut v, mut rd, mut dv) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let [mut s, mut z, mut rp, mut inv_s, mut rc, mut ds_a, mut dz_a, mut ds, mut dz, mut t] =
        std::array::from_fn(|_| vec![0.0; m]);
    // Start (as CVXOPT's coneqp): the solution of the Newton system with W = I,
    // (P + A^T A) v = A^T b - q, s = b - A v, z = -s, both shifted to be >= 1.
    newton.w.fill(1.0);
    if !newton.factor(&st) {
        return None;
    }
    v.iter_mut().zip(&q).for_each(|(x, qi)| *x = -qi);
    st.mul_transpose_add(b, &mut v);
    newton.solve(&st, &mut v);
    st.mul(&v, &mut s);
    for i in 0..m {
        s[i] = b[i] - s[i];
        z[i] = -s[i];
    }
    for x in [&mut s, &mut z] {
        let shift = -x.iter().fold(f64::INFINITY, |m, v| m.min(*v));
        if shift >= 0.0 {
            x.iter_mut().for_each(|xi| *xi += 1.0 + shift);
        }
    }
    for it in 0..60u32 {
        // r_d = P v + q + A^T z
        for i in 0..nd {
            rd[i] = dot(&st.p_dense[i * nd..(i + 1) * nd], &v[..nd]) + q[i];
        }
        for (k, &pk) in st.p_sep.iter().enumerate() {
            rd[nd + k] = pk * v[nd + k] + q[nd + k];
        }
        st.mul_transpose_add(&z, &mut rd);
        // r_p = A v + s - b
        st.mul(&v, &mut rp);
        for i in 0..m {
            rp[i] += s[i] - b[i];
        }
        let mu = dot(&s, &z) / m as f64;
        if amax(&rp) <= TOL * bn && amax(&rd) <= TOL * qn && mu <= TOL {
            let mut primal = DVector::zeros(n);
            for (k, &j) in st.order.iter().enumerate() {
                primal[j] = v[k];
            }
            return Some((primal, DVector::from_vec(z), DVector::from_vec(s), it));
        }
        for i in 0..m {
            inv_s[i] = 1.0 / s[i];
            newton.w[i] = z[i] * inv_s[i];
        }
        if !newton.factor(&st) {
            return None;
        }
        // Newton direction for a complementarity target rc (rows of Z ds + S dz = rc):
        // dv = (P + A^T W A)^-1 (-r_d - A^T S^-1 (rc + Z r_p)), ds = -r_p - A dv,
        // dz = S^-1 (rc - Z ds).
        let direction =
            |rc: &[f64], t: &mut [f64], dv: &mut [f64], ds: &mut [f64], dz: &mut [f64]| {
                for i in 0..m {
                    t[i] = -(rc[i] + z[i] * rp[i]) * inv_s[i];
                }
                dv.iter_mut().zip(&rd).for_each(|(d, r)| *d = -r);
                st.mul_transpose_add(t, dv);
                newton.solve(&st, dv);
                st.mul(dv, ds);
                for i in 0..m {
                    ds[i] = -rp[i] - ds[i];
                    dz[i] = (rc[i] - z[i] * ds[i]) * inv_s[i];
                }
            };
        // Predictor (affine scaling), then the centred corrector.
        for i in 0..m {
            rc[i] = -s[i] * z[i];
        }
        direction(&rc, &mut t, &mut dv, &mut ds_a, &mut dz_a);
        let alpha_a = max_step(&s, &ds_a).min(max_step(&z, &dz_a));
        let mu_aff = (0..m)
            .map(|i| (s[i] + ds_a[i] * alpha_a) * (z[i] + dz_a[i] * alpha_a))
            .sum::<f64>()
            / m as f64;
        let sigma = (mu_aff / mu).powi(3).clamp(0.0, 1.0);
        for i in 0..m {
            rc[i] += sigma * mu - ds_a[i] * dz_a[i];
        }
        direction(&rc, &mut t, &mut dv, &mut ds, &mut dz);
        let alpha = (0.999 * max_step(&s, &ds).min(max_step(&z, &dz))).min(1.0);
        for i in 0..n {
            v[i] += dv[i] * alpha;
        }
        for i in 0..m {
            s[i] += ds[i] * alpha;
            z[i] += dz[i] * alpha;
        }
        let finite = |x: &[f64]| x.iter().fold(true, |ok, v| ok & v.is_finite());
        if !(finite(&v) && finite(&s) && finite(&z)) {
            return None;
        }
    }
    None
}

/// Rows shared by both QPs: `S_N N du / F_max <= 1 - S_N F / F_max` (6, the clamping force
/// of the side actuators, see the module docs) and `lo <= du <= hi` (28).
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
        // 1 - (S_N (F + N du))_k / F_min - s_k <= 0 (no s_k >= 0 row: module docs)
        let r = nl + k;
        for j in 0..INPUT_DIM {
            a[(r, j)] = -sn_n[(k, j)] / pb.f_min;
        }
        a[(r, INPUT_DIM + k)] = -1.0;
        b[r] = sn_f[k] / pb.f_min - 1.0;
    }
    solve(p, q, a, b, 0..nl, 0)
}

/// Bounded least squares without force correction (Section 7-5-1 step 7; see module docs).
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linear::{force_sensitivity, Linearisation};
    use crate::model::NominalModel;
    use crate::params::Settings;
    use crate::safety::Limits;
    use crate::synthetic::LinearModel;
    use crate::testutil::*;
    use crate::{input, Pose, State};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Tolerance of the comparisons: the solver runs with gap and feasibility tolerances
    /// `TOL = 1e-10`; 1e-6 relative leaves a wide margin for the flat null-space directions.
    const QP_TOL: f64 = 1e-6;

    struct Case {
        model: LinearModel,
        x: State,
        u: Input,
        problem: TrackingProblem,
    }

    /// A misaligned configuration: body offset of Eq. (7-39) scaled by `scale`, pistons off
    /// their reference by `0.01 N(0,1)`; the model is affine, so `M`, `N` are exact.
    fn case(seed: u64, scale: f64, limits: &Limits, f_min: f64, f_max: f64) -> Case {
        let model = LinearModel::two_roi(11);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let pistons = model.u_ref + Pistons::from_fn(|_, _| 0.01 * n(&mut rng));
        let u = input(&Pose::zeros(), &pistons);
        let x = true_state(&model, &u, &body_offset(&mut rng, scale));
        let lin = Linearisation::at(&model, &x, &u).unwrap();
        let eq = model
            .equilibrium(&crate::couch_command_of(&u), &crate::body_of(&x), &pistons)
            .unwrap();
        let f = model.forces(&eq.q, &pistons).unwrap();
        let settings = Settings::thesis(2);
        let (lo, hi) = limits.step_box(&u);
        let problem = TrackingProblem {
            gain: lin.steady_state_gain_structured(),
            weights: settings.tracking_weights(),
            error: model.reference() - model.output(&x, &u),
            force: f.force,
            sensitivity: force_sensitivity(&eq, &f),
            lo,
            hi,
            f_min,
            f_max,
            lambda: settings.lambda,
            sigma: settings.sigma,
        };
        Case {
            model,
            x,
            u,
            problem,
        }
    }

    fn wide() -> Limits {
        Limits {
            max_couch_step: nalgebra::Vector6::repeat(0.1),
            max_piston_step: 0.45,
            force_tolerance: 1e-6,
        }
    }

    /// Output after applying `du` to the true (noise-free) system, Eq. (7-4).
    fn output_after(c: &Case, du: &Input) -> DVector<f64> {
        let u1 = c.u + du;
        let x1 = true_state(&c.model, &u1, &crate::body_of(&c.x));
        c.model.output(&x1, &u1)
    }

    /// The test problems of both QPs for seeds `0..n`: small and large (saturating)
    /// offsets, F_min > F_max every fifth seed (the default limits).
    fn problem_set(n: u64) -> Vec<[QpSolution; 2]> {
        (0..n)
            .map(|seed| {
                let scale = [0.5, 1.0, 3.0, 6.0][seed as usize % 4];
                let (f_min, f_max) = if seed % 5 == 0 {
                    (30.0, 25.0)
                } else {
                    (15.0, 40.0)
                };
                let c = case(100 + seed, scale, &Limits::default(), f_min, f_max);
                [
                    force_correction(&c.problem),
                    bounded_least_squares(&c.problem, 1e-3, 1e-9),
                ]
            })
            .collect()
    }

    #[test]
    fn dense_interior_point_agrees_with_clarabel() {
        // Expected: the same QP solved by Clarabel (an independent solver) gives the same
        // step, for both QPs, small and large (saturating) offsets, and F_min > F_max.
        let mut worst: f64 = 0.0;
        for problems in problem_set(20) {
            for dense in problems {
                assert!(dense.outcome.usable(), "{:?}", dense.outcome);
                let reference = clarabel(
                    QpSolution {
                        outcome: QpOutcome::NumericalError,
                        delta_u: Input::zeros(),
                        primal: DVector::zeros(dense.p.nrows()),
                        dual: DVector::zeros(dense.a.nrows()),
                        slack: DVector::zeros(dense.a.nrows()),
                        iterations: 0,
                        ..dense.clone()
                    },
                    0,
                );
                assert!(reference.outcome.usable());
                let d =
                    (dense.delta_u - reference.delta_u).amax() / reference.delta_u.amax().max(1e-6);
                worst = worst.max(d);
            }
        }
        eprintln!("dense IPM vs Clarabel: worst relative step difference {worst:e}");
        assert!(worst < QP_TOL, "{worst:e}");
    }

    #[test]
    fn one_unconstrained_correction_removes_the_misalignment() {
        // Expected: zero residual (the error is in range M and the model is exact), to 1e-6 of
        // the initial misalignment.
        let c = case(1, 1.0, &wide(), 15.0, 40.0);
        let e0 = c.problem.error.amax();
        let du =
            minimum_norm_correction(&c.problem.gain, &c.problem.weights, &c.problem.error, 1e-9);
        let e1 = (c.model.reference() - output_after(&c, &du)).amax();
        eprintln!("misalignment {e0:.3e} -> {e1:.3e} after one unconstrained correction");
        assert!(e0 > 1e-4);
        assert!(e1 <= 1e-6 * e0, "{e1}");
        // Minimum norm: no component along the null space of L^-1 M (the pair directions).
        for pair in 0..3 {
            let v = du[6 + 2 * pair] + du[7 + 2 * pair];
            assert!(v.abs() < 1e-10 * du.amax(), "pair {pair}: {v}");
        }
    }

    #[test]
    fn bounded_least_squares_equals_the_minimum_norm_step_when_no_bound_is_active() {
        // Expected: Eq. (7-26), within the QP tolerance.
        let c = case(2, 1.0, &wide(), 15.0, 40.0);
        let mn =
            minimum_norm_correction(&c.problem.gain, &c.problem.weights, &c.problem.error, 1e-9);
        let qp = bounded_least_squares(&c.problem, 1e-3, 1e-9);
        assert_eq!(qp.outcome, QpOutcome::Solved);
        assert!(!qp.limit_active(1e-7));
        let d = (qp.delta_u - mn).amax() / mn.amax();
        eprintln!(
            "bounded LS vs Eq. (7-26): relative difference {d:.2e}, {} iterations",
            qp.iterations
        );
        assert!(d < QP_TOL, "{d}");
        let e1 = (c.model.reference() - output_after(&c, &qp.delta_u)).amax();
        assert!(e1 <= 1e-6 * c.problem.error.amax(), "{e1}");
    }

    #[test]
    fn force_correction_equals_the_closed_form_when_no_hard_constraint_is_active() {
        // Expected: with no hard limit active, the optimum of Table 7-1 solves the linear system
        // H du = -c of Eq. (7-29) extended by the penalty terms of the side actuators that end
        // below F_min (the active set of the max() term), solved here by Cholesky; and the
        // active set is consistent (below F_min <=> penalised).
        for seed in [3u64, 13, 23] {
            // F_min = 19 N near the forces (~20 N) keeps the force regularisation's squeeze of
            // the pairs inside the step limits.
            let c = case(seed, 1.0, &wide(), 19.0, 40.0);
            let pb = &c.problem;
            let qp = force_correction(pb);
            assert_eq!(qp.outcome, QpOutcome::Solved);
            assert!(!qp.limit_active(1e-7), "no hard limit active");
            let after = pb.force + pb.sensitivity * qp.delta_u;
            let sn_n = pb.sensitivity.fixed_rows::<6>(0).into_owned();
            let w = DMatrix::from_diagonal(&pb.weights);
            let mut h = pb.gain.transpose() * &w * &pb.gain * 2.0;
            let mut cvec = -(pb.gain.transpose() * &w * &pb.error) * 2.0;
            let mut penalised = 0;
            for k in 0..6 {
                let nk = DVector::from_iterator(14, sn_n.row(k).iter().copied());
                let mut weight = pb.lambda;
                if after[k] < pb.f_min {
                    weight += pb.sigma;
                    penalised += 1;
                }
                let g = 2.0 * weight / pb.f_min.powi(2);
                h += &nk * nk.transpose() * g;
                cvec -= &nk * (g * (pb.f_min - pb.force[k]));
            }
            let closed = h
                .cholesky()
                .expect("H positive definite (Section 7-3-2)")
                .solve(&(-cvec));
            let closed_after =
                pb.force + pb.sensitivity * Input::from_iterator(closed.iter().copied());
            for k in 0..6 {
                assert_eq!(
                    closed_after[k] < pb.f_min,
                    after[k] < pb.f_min,
                    "active set, seed {seed}"
                );
            }
            let d = (DVector::from_column_slice(qp.delta_u.as_slice()) - &closed).amax()
                / closed.amax();
            eprintln!("seed {seed}: QP vs closed form relative difference {d:.2e}, {penalised} side actuators penalised");
            // Near the kink of the max() term the interior-point solution is accurate to
            // O(sqrt(TOL / sigma)) only (see the slack test), hence 1e-5 here.
            assert!(d < 1e-5, "{d}");
            // The correction nearly removes the misalignment (lambda, sigma trade a little of it).
            let e1 = (c.model.reference() - output_after(&c, &qp.delta_u)).amax();
            eprintln!(
                "misalignment {:.3e} -> {e1:.3e} with force correction",
                pb.error.amax()
            );
            assert!(e1 < 0.05 * pb.error.amax());
        }
    }

    fn check_kkt(qp: &QpSolution) {
        let k = qp.kkt_residuals();
        assert!(k.stationarity < QP_TOL, "{k:?}");
        assert!(k.primal < QP_TOL, "{k:?}");
        assert!(k.dual < QP_TOL, "{k:?}");
        assert!(k.complementarity < QP_TOL, "{k:?}");
    }

    #[test]
    fn every_solution_satisfies_the_kkt_conditions() {
        // Expected: KKT residuals within the solver tolerance, with and without active limits.
        let mut worst = [0.0f64; 4];
        let mut active = 0;
        for seed in 0..40u64 {
            let tight = seed % 2 == 1;
            let limits = if tight {
                Limits {
                    max_couch_step: nalgebra::Vector6::repeat(2e-3),
                    max_piston_step: 0.01,
                    force_tolerance: 1e-6,
                }
            } else {
                wide()
            };
            let f_min = if seed % 3 == 0 { 25.0 } else { 15.0 };
            let mut c = case(100 + seed, 2.0, &limits, f_min, 40.0);
            if seed % 4 == 3 {
                // F_max just above the current clamping forces: the force limit becomes active.
                c.problem.f_max = c.problem.force.fixed_rows::<SIDE_ACTUATORS>(0).max() + 0.5;
            }
            for qp in [
                force_correction(&c.problem),
                bounded_least_squares(&c.problem, 1e-3, 1e-9),
            ] {
                assert_eq!(qp.outcome, QpOutcome::Solved, "seed {seed}");
                check_kkt(&qp);
                let k = qp.kkt_residuals();
                for (w, v) in
                    worst
                        .iter_mut()
                        .zip([k.stationarity, k.primal, k.dual, k.complementarity])
                {
                    *w = w.max(v);
                }
                active += qp.limit_active(1e-7) as usize;
            }
        }
        eprintln!("worst KKT residuals (stat, prim, dual, compl) = {worst:?}; {active}/80 with active limits");
        assert!(
            active > 10,
            "the tight cases must exercise active constraints"
        );
    }

    #[test]
    fn penalty_slacks_equal_the_max_term_exactly() {
        // Expected: s = max(0, 1 - S_N (F + N du) / F_min) at the optimum (module docs).
        let mut positive = 0;
        // Piston steps of 0.02 cannot raise the forces (~20 N) to F_min = 25 N: penalties active.
        let limits = Limits {
            max_piston_step: 0.02,
            ..wide()
        };
        for seed in 0..10u64 {
            let c = case(200 + seed, 1.0, &limits, 25.0, 40.0);
            let qp = force_correction(&c.problem);
            assert_eq!(qp.outcome, QpOutcome::Solved);
            let after = c.problem.force + c.problem.sensitivity * qp.delta_u;
            for k in 0..6 {
                let expected = (1.0 - after[k] / c.problem.f_min).max(0.0);
                let s = qp.primal[14 + k];
                positive += (expected > 1e-3) as usize;
                // Slack units are fractions of F_min. An interior-point solution approaches the
                // bound s >= 0 only to O(sqrt(TOL / sigma)) ~ 1e-6 (s z ~ TOL with z = 2 sigma s),
                // so the tolerance is 1e-5 (0.25 mN).
                assert!(
                    (s - expected).abs() < 1e-5,
                    "seed {seed} k {k}: {s} vs {expected}"
                );
            }
        }
        assert!(positive > 0, "some penalties must be active");
    }

    #[test]
    fn f_min_above_f_max_keeps_the_maximum_force() {
        // Fig. 7-8 case 3, F_min = 25 N > F_max = 20 N: the soft minimum yields to the hard
        // maximum; the solve succeeds and the clamping force (S_N F, the side actuators)
        // reaches F_max. The back pair (22 N each in the synthetic model, as F_g / 2 = 21.4 N
        // in the thesis) is above F_max and not bounded by it (module docs).
        for seed in [4u64, 14, 24] {
            let c = case(seed, 1.0, &wide(), 25.0, 20.0);
            let back = c.problem.force.fixed_rows::<2>(SIDE_ACTUATORS).min();
            assert!(back > 20.0, "the back pair carries more than F_max: {back}");
            for qp in [
                force_correction(&c.problem),
                bounded_least_squares(&c.problem, 1e-3, 1e-9),
            ] {
                assert_eq!(qp.outcome, QpOutcome::Solved, "seed {seed}");
                check_kkt(&qp);
                let after = c.problem.force + c.problem.sensitivity * qp.delta_u;
                eprintln!(
                    "seed {seed}: forces after the F_min > F_max step: {:.3?}",
                    after.as_slice()
                );
                let clamping = after.fixed_rows::<SIDE_ACTUATORS>(0);
                assert!(clamping.max() <= 20.0 + 1e-6, "{}", clamping.max());
                if qp.p.nrows() > INPUT_DIM {
                    // With force correction the penalty pushes towards F_min = 25 N, so the
                    // clamping force ends at F_max.
                    assert!(clamping.max() > 20.0 - 1e-4, "reaches F_max");
                }
            }
        }
    }

    #[test]
    fn an_infeasible_force_limit_is_reported_as_an_outcome() {
        // Current forces above F_max and pistons that may move only 1e-4: no feasible step.
        let limits = Limits {
            max_couch_step: nalgebra::Vector6::repeat(1e-3),
            max_piston_step: 1e-4,
            force_tolerance: 1e-6,
        };
        let c = case(5, 1.0, &limits, 15.0, 10.0);
        let qp = force_correction(&c.problem);
        assert_eq!(qp.outcome, QpOutcome::PrimalInfeasible);
        assert!(!qp.outcome.usable());
        assert_eq!(qp.delta_u, Input::zeros());
    }

    /// `sol`'s problem solved by Clarabel alone, with rows `-s_N,k <= 0` appended when it has
    /// penalty slacks: the formulation of the earlier version (module docs), an independent
    /// reference for both the solver and the dropped rows.
    fn clarabel_with_slack_bounds(sol: &QpSolution) -> QpSolution {
        let (n, m) = (sol.p.nrows(), sol.a.nrows());
        let ns = n.saturating_sub(INPUT_DIM);
        let mut a = sol.a.clone().resize_vertically(m + ns, 0.0);
        for k in 0..ns {
            a[(m + k, INPUT_DIM + k)] = -1.0;
        }
        clarabel(
            QpSolution {
                outcome: QpOutcome::NumericalError,
                delta_u: Input::zeros(),
                primal: DVector::zeros(n),
                dual: DVector::zeros(m + ns),
                slack: DVector::zeros(m + ns),
                iterations: 0,
                a,
                b: sol.b.clone().resize_vertically(m + ns, 0.0),
                ..sol.clone()
            },
            0,
        )
    }

    fn objective(sol: &QpSolution, v: &DVector<f64>) -> f64 {
        0.5 * v.dot(&(&sol.p * v)) + sol.q.dot(v)
    }

    /// The case a CI run's proptest found (shrunk): sigma = 0, where Clarabel on the
    /// formulation with the `s_N >= 0` rows stops without a certificate. The structured
    /// interior point's step must still satisfy its problem's KKT conditions.
    #[test]
    fn a_case_where_the_reference_gives_up_still_has_a_kkt_step() {
        let limits = Limits {
            max_couch_step: nalgebra::Vector6::repeat(0.007933446245821171),
            max_piston_step: 0.3572247137290158,
            force_tolerance: 1e-6,
        };
        let mut c = case(170887, 0.2, &limits, 10.0, 20.581884599163843);
        c.problem.lambda = 0.01;
        c.problem.sigma = 0.0;
        for fast in [
            force_correction(&c.problem),
            bounded_least_squares(&c.problem, 1e-3, 1e-9),
        ] {
            let reference = clarabel_with_slack_bounds(&fast);
            println!("fast {:?}, reference {:?}", fast.outcome, reference.outcome);
            assert!(fast.outcome.usable(), "{:?}", fast.outcome);
            check_kkt(&fast);
        }
    }

    /// The checks of the proptest below for one problem.
    #[allow(clippy::too_many_arguments)]
    fn agrees_with_clarabel(
        seed: u64,
        scale: f64,
        piston_step: f64,
        couch_step: f64,
        f_min: f64,
        f_max: f64,
        lambda: f64,
        sigma_choice: usize,
    ) -> Result<(), proptest::test_runner::TestCaseError> {
        let limits = Limits {
            max_couch_step: nalgebra::Vector6::repeat(couch_step),
            max_piston_step: piston_step,
            force_tolerance: 1e-6,
        };
        let mut c = case(seed, scale, &limits, f_min, f_max);
        c.problem.lambda = lambda;
        c.problem.sigma = [0.0, 1.0, 100.0, 1000.0][sigma_choice];
        for fast in [
            force_correction(&c.problem),
            bounded_least_squares(&c.problem, 1e-3, 1e-9),
        ] {
            let reference = clarabel_with_slack_bounds(&fast);
            if matches!(
                reference.outcome,
                QpOutcome::PrimalInfeasible | QpOutcome::DualInfeasible
            ) {
                proptest::prop_assert!(
                    !fast.outcome.usable(),
                    "{:?} vs {:?}",
                    fast.outcome,
                    reference.outcome
                );
                proptest::prop_assert_eq!(fast.delta_u, Input::zeros());
                continue;
            }
            if !reference.outcome.usable() {
                // The reference gave up without a certificate (lack of progress, e.g. with
                // sigma = 0, where the slacks have no cost; seen once in a CI run): there is
                // nothing to compare with, so a step, if any, must carry its own optimality
                // certificate, the KKT conditions of its convex problem.
                if fast.outcome.usable() {
                    check_kkt(&fast);
                }
                continue;
            }
            proptest::prop_assert!(fast.outcome.usable(), "{:?}", fast.outcome);
            check_kkt(&fast);
            let n = fast.p.nrows();
            if reference.outcome == QpOutcome::AlmostSolved {
                // Clarabel stopped at its reduced accuracy (defaults reduced_tol_gap_rel =
                // 5e-5, reduced_tol_feas = 1e-4), not at TOL: its point may lie off the
                // feasible set by that much, and its objective below the optimum (seen in a
                // run: 1.2e-5 of the scale, seed 743665, sigma = 0, with our method's KKT
                // conditions met). Compared at that accuracy only; the step carries its own
                // certificate (the KKT conditions, checked above).
                let v_ref = reference.primal.rows(0, n).into_owned();
                let scale = 1.0 + objective(&fast, &v_ref).abs();
                let f_diff = (objective(&fast, &fast.primal) - objective(&fast, &v_ref)).abs();
                proptest::prop_assert!(
                    f_diff <= 1e-4 * scale,
                    "objective differs from Clarabel's AlmostSolved by {f_diff:e} ({scale:e})"
                );
                continue;
            }
            // Same minimiser: for a convex QP and a feasible v, f(v) - f(v*) >=
            // 1/2 |v - v*|_P^2, so the objective and the P-norm distance are the measures
            // that do not depend on how flat the objective is along M's null space
            // (curvature lambda only). Tolerances: both solvers stop at gap and
            // feasibility TOL = 1e-10 relative; 1e-8 relative to the objective's scale.
            let v_ref = reference.primal.rows(0, n).into_owned();
            let scale = 1.0 + objective(&fast, &v_ref).abs();
            let f_diff = (objective(&fast, &fast.primal) - objective(&fast, &v_ref)).abs();
            let dv = &fast.primal - &v_ref;
            let p_dist = 0.5 * dv.dot(&(&fast.p * &dv));
            proptest::prop_assert!(
                f_diff <= 1e-8 * scale,
                "objective differs by {f_diff:e} ({scale:e})"
            );
            proptest::prop_assert!(
                p_dist <= 1e-8 * scale,
                "1/2 |dv|_P^2 = {p_dist:e} ({scale:e})"
            );
            // And the step itself, to 1e-3 of its size (1e-9 absolute for zero steps), plus
            // what the P-distance tolerance above allows along the flattest direction of the
            // step: P is block diagonal (inputs, slacks), so 1/2 |dv|_P^2 >= 1/2 mu |du|^2
            // with mu the least eigenvalue of the input block (lambda N^T N where M is flat),
            // i.e. |du| <= sqrt(2e-8 scale / mu). (A CI run's proptest found a step 4.9e-3
            // apart, relative, with lambda = 0.01 and sigma = 0, both objectives equal to
            // the tolerance: a flat direction, not a wrong step.)
            let mu = fast
                .p
                .view((0, 0), (INPUT_DIM, INPUT_DIM))
                .into_owned()
                .symmetric_eigenvalues()
                .min()
                .max(f64::MIN_POSITIVE);
            let flat = (2e-8 * scale / mu).sqrt();
            let d = (fast.delta_u - reference.delta_u).amax();
            proptest::prop_assert!(
                d <= 1e-3 * reference.delta_u.amax() + flat + 1e-9,
                "step differs by {d:e} (|du| = {:e}, flat-direction allowance {flat:e})",
                reference.delta_u.amax()
            );
        }
        Ok(())
    }

    #[test]
    fn the_active_set_method_finds_the_interior_point_optimum() {
        // Expected: on the problems of `dense_interior_point_agrees_with_clarabel` (small and
        // saturating offsets, F_min > F_max, both QPs) the active-set method's KKT point and
        // the interior-point method's solution are the same optimum (strictly convex, P
        // positive definite): equal objectives and P-distance 1/2 |dv|_P^2 (the measures of
        // `agrees_with_clarabel`, which do not depend on how flat the objective is along M's
        // null space) to the interior-point method's tolerance (1e-10; allowed 1e-10
        // relative to the objective's scale), and complementary exactly; and the active-set
        // method answers on all of them.
        let (mut worst, mut answered, mut total): (f64, usize, usize) = (0.0, 0, 0);
        for problems in problem_set(40) {
            for qp in problems {
                total += 1;
                let ipm = dense_interior_point(&qp.p, &qp.q, &qp.a, &qp.b).expect("converges");
                let Some(active) = active_set(&qp.p, &qp.q, &qp.a, &qp.b) else {
                    continue;
                };
                answered += 1;
                let scale = 1.0 + objective(&qp, &ipm.0).abs();
                let f_diff = (objective(&qp, &active.0) - objective(&qp, &ipm.0)).abs();
                let dv = &active.0 - &ipm.0;
                let p_dist = 0.5 * dv.dot(&(&qp.p * &dv));
                worst = worst.max(f_diff.max(p_dist) / scale);
                // Complementary exactly: no multiplier off the working set.
                assert!(active
                    .1
                    .iter()
                    .zip(active.2.iter())
                    .all(|(z, s)| *z == 0.0 || s.abs() <= 1e-9));
            }
        }
        eprintln!(
            "active set vs interior point: {answered} of {total} answered, objective and \
             P-distance within {worst:e} of the objective's scale"
        );
        assert_eq!(answered, total);
        assert!(worst < 1e-10, "{worst:e}");
    }

    /// The case a CI run's proptest found (shrunk): lambda = 0.01, sigma = 0; the two steps
    /// 4.9e-3 apart (relative) along a flat direction with equal objectives.
    #[test]
    fn a_flat_direction_case_agrees_within_its_tolerance() {
        agrees_with_clarabel(
            853662,
            3.738107692612665,
            0.08149078804120889,
            0.04110987514867584,
            21.158741779937582,
            38.000287239342235,
            0.01,
            0,
        )
        .unwrap();
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            cases: 256,
            failure_persistence: None,
            ..Default::default()
        })]

        /// Random problems of both QPs (offsets, step limits, F_min, F_max, lambda, sigma,
        /// including sigma = 0 and F_min > F_max; lambda > 0, which with M's null space makes
        /// the minimiser unique, Section 7-3-2): the structured interior-point method gives
        /// the step and the objective of Clarabel (an independent solver) on the formulation
        /// with the `s_N >= 0` rows, and satisfies the KKT conditions of its own problem; when
        /// Clarabel finds the problem infeasible, no step is returned.
        #[test]
        fn structured_interior_point_agrees_with_clarabel_on_random_problems(
            seed in 0u64..1_000_000,
            scale in 0.2f64..6.0,
            piston_step in 0.005f64..0.45,
            couch_step in 5e-4f64..0.1,
            f_min in 10.0f64..30.0,
            f_max in 15.0f64..45.0,
            lambda in 0.01f64..1.0,
            sigma_choice in 0usize..4,
        ) {
            agrees_with_clarabel(seed, scale, piston_step, couch_step, f_min, f_max, lambda, sigma_choice)?;
        }
    }

    #[test]
    fn an_infeasible_problem_falls_back_to_clarabel() {
        // The infeasible case above: the interior-point method does not return a point
        // (it has no infeasibility certificate), Clarabel then reports PrimalInfeasible.
        let limits = Limits {
            max_couch_step: nalgebra::Vector6::repeat(1e-3),
            max_piston_step: 1e-4,
            force_tolerance: 1e-6,
        };
        let c = case(5, 1.0, &limits, 15.0, 10.0);
        let qp = force_correction(&c.problem);
        assert!(dense_interior_point(&qp.p, &qp.q, &qp.a, &qp.b).is_none());
        assert_eq!(qp.outcome, QpOutcome::PrimalInfeasible);
        assert!(qp.iterations > 0, "Clarabel ran");
        assert_eq!(qp.delta_u, Input::zeros());
    }

    #[test]
    fn a_non_finite_problem_is_a_numerical_error() {
        // A NaN in the model (a failed linearisation) reaches neither solver.
        let mut c = case(6, 1.0, &wide(), 15.0, 40.0);
        c.problem.sensitivity[(2, 7)] = f64::NAN;
        for qp in [
            force_correction(&c.problem),
            bounded_least_squares(&c.problem, 1e-3, 1e-9),
        ] {
            assert_eq!(qp.outcome, QpOutcome::NumericalError);
            assert_eq!((qp.delta_u, qp.iterations), (Input::zeros(), 0));
        }
    }

    #[test]
    fn a_zero_width_box_gives_the_zero_step() {
        // Degenerate: lo = hi = 0 for every input (both rows of each box pair active, the
        // feasible set of du is one point), forces within F_max. Expected: du = 0 (the only
        // feasible step), to the solver tolerance, with the KKT conditions met.
        let limits = Limits {
            max_couch_step: nalgebra::Vector6::zeros(),
            max_piston_step: 0.0,
            force_tolerance: 1e-6,
        };
        let c = case(7, 1.0, &limits, 25.0, 40.0);
        assert_eq!(
            (c.problem.lo, c.problem.hi),
            (Input::zeros(), Input::zeros())
        );
        for qp in [
            force_correction(&c.problem),
            bounded_least_squares(&c.problem, 1e-3, 1e-9),
        ] {
            assert_eq!(qp.outcome, QpOutcome::Solved);
            check_kkt(&qp);
            assert!(qp.delta_u.amax() < 1e-9, "{}", qp.delta_u.amax());
            assert!(qp.limit_active(1e-7));
        }
    }

    #[test]
    fn the_solution_is_bit_identical_on_repetition() {
        // Determinism: no state, threads or clocks in the solvers.
        for seed in [8u64, 9] {
            let c = case(seed, 3.0, &Limits::default(), 25.0, 20.0);
            assert_eq!(force_correction(&c.problem), force_correction(&c.problem));
            assert_eq!(
                bounded_least_squares(&c.problem, 1e-3, 1e-9),
                bounded_least_squares(&c.problem, 1e-3, 1e-9)
            );
        }
    }
}
