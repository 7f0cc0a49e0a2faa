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
    // The problems are small and dense: a dense interior-point method first (about ten
    // times faster than Clarabel's sparse one here, measured), Clarabel if it does not
    // converge.
    if let Some((v, z, s, iterations)) = dense_interior_point(&sol.p, &sol.q, &sol.a, &sol.b) {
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

/// Primal `v`, dual `z`, slack `s` and iterations of [`dense_interior_point`].
type IpmSolution = (DVector<f64>, DVector<f64>, DVector<f64>, u32);

/// Mehrotra predictor-corrector interior-point method for the dense convex QP
/// `min 1/2 v^T P v + q^T v  s.t.  A v + s = b, s >= 0` (the form handed to Clarabel), from an
/// infeasible start. Each iteration solves the reduced Newton system
/// `(P + A^T (Z/S) A) dv = -r_d - A^T S^-1 (r_c + Z r_p)` by Cholesky (n = 14 or 20
/// variables). Stops when the primal and dual residuals are below `TOL (1 + ||b||)`,
/// `TOL (1 + ||q||)` and the mean complementarity below `TOL`; `None` after 60 iterations
/// or on a failed factorisation (the caller then uses Clarabel).
fn dense_interior_point(
    p: &DMatrix<f64>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
) -> Option<IpmSolution> {
    let (m, n) = (a.nrows(), a.ncols());
    let mut v = DVector::zeros(n);
    let mut s = b.map(|bi| bi.max(1.0));
    let mut z = DVector::from_element(m, 1.0);
    let at = a.transpose();
    let bn = 1.0 + b.amax();
    let qn = 1.0 + q.amax();
    // Largest step in (0, 1] keeping x + alpha dx > 0.
    let max_step = |x: &DVector<f64>, dx: &DVector<f64>| {
        x.iter()
            .zip(dx.iter())
            .filter(|(_, d)| **d < 0.0)
            .map(|(xi, d)| -xi / d)
            .fold(1.0f64, f64::min)
    };
    for it in 0..60u32 {
        let rd = p * &v + q + &at * &z;
        let rp = a * &v + &s - b;
        let mu = s.dot(&z) / m as f64;
        if rp.amax() <= TOL * bn && rd.amax() <= TOL * qn && mu <= TOL {
            return Some((v, z, s, it));
        }
        let w = z.component_div(&s);
        let mut h = p.clone();
        // h += A^T W A
        let wa = DMatrix::from_fn(m, n, |i, j| w[i] * a[(i, j)]);
        h += &at * wa;
        let chol = h.cholesky()?;
        // Newton direction for a complementarity target `rc` (rows of Z ds + S dz = rc).
        let direction = |rc: &DVector<f64>| {
            let t = (rc + z.component_mul(&rp)).component_div(&s);
            let dv = chol.solve(&(-&rd - &at * &t));
            let ds = -&rp - a * &dv;
            let dz = (rc - z.component_mul(&ds)).component_div(&s);
            (dv, ds, dz)
        };
        let rc_aff = -s.component_mul(&z);
        let (_, ds_a, dz_a) = direction(&rc_aff);
        let alpha_a = max_step(&s, &ds_a).min(max_step(&z, &dz_a));
        let mu_aff = (&s + &ds_a * alpha_a).dot(&(&z + &dz_a * alpha_a)) / m as f64;
        let sigma = (mu_aff / mu).powi(3).clamp(0.0, 1.0);
        let rc = rc_aff.add_scalar(sigma * mu) - ds_a.component_mul(&dz_a);
        let (dv, ds, dz) = direction(&rc);
        let alpha = (0.99 * max_step(&s, &ds).min(max_step(&z, &dz))).min(1.0);
        v += &dv * alpha;
        s += &ds * alpha;
        z += &dz * alpha;
        if !(v
            .iter()
            .chain(s.iter())
            .chain(z.iter())
            .all(|x| x.is_finite()))
        {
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

    #[test]
    fn dense_interior_point_agrees_with_clarabel() {
        // Expected: the same QP solved by Clarabel (an independent solver) gives the same
        // step, for both QPs, small and large (saturating) offsets, and F_min > F_max.
        let limits = Limits::default();
        let mut worst: f64 = 0.0;
        for seed in 0..20 {
            let scale = [0.5, 1.0, 3.0, 6.0][seed as usize % 4];
            let (f_min, f_max) = if seed % 5 == 0 {
                (30.0, 25.0)
            } else {
                (15.0, 40.0)
            };
            let c = case(100 + seed, scale, &limits, f_min, f_max);
            for dense in [
                force_correction(&c.problem),
                bounded_least_squares(&c.problem, 1e-3, 1e-9),
            ] {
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
}
