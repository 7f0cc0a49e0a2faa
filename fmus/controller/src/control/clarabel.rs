//! Clarabel, the fallback of `solve` and the reference of the tests: the dense problem data
//! to Clarabel's compressed-column form, its status to a [`QpOutcome`].

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};

use super::{input_of, QpOutcome, QpSolution, TOL};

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
}

/// `m` in Clarabel's compressed-column form, its upper triangle only if `upper_only` (`P`).
pub(super) fn csc(m: &DMatrix<f64>, upper_only: bool) -> CscMatrix<f64> {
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

/// Solve `sol`'s problem data with Clarabel (the fallback of `solve`); variable `k` is
/// input `first_input + k`.
pub(super) fn clarabel(mut sol: QpSolution, first_input: usize) -> QpSolution {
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
