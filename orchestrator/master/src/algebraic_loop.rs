//! The anatomy-membrane algebraic loop of one correction iteration (step 2 of
//! [`crate::algorithm`]), solved across the FMU boundary with rollback
//! (`fmi2GetFMUstate`/`fmi2SetFMUstate` of the anatomy): each try evaluates the membranes at
//! the compressions as they stand, restores the anatomy and steps it once; the tries are
//! undamped (Newton-like, quadratic) unless a try fails to contract, which halves a relaxation
//! factor. [`LoopStop`] says when it has converged. `tests/fmpy/master.py` mirrors
//! [`solve_loop`] and [`LoopStop::converged`] exactly. Measured rates, the stop rules and the
//! damping: `docs/coupling.md`.

use crate::algorithm::{Plan, Scratch, TrialFailure, STEP};
use crate::execution::Execution;

/// When the loop counts as converged, from the largest change `d_1, d_2, ..., d_n` of any
/// loop value at each try so far (m).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LoopStop {
    /// Converged when `d_n <= tolerance`: the compressions the last try started from were
    /// within the tolerance of what it returned.
    Measured,
    /// As [`LoopStop::Measured`], or when the observed rate `rho = d_n / d_{n-1} < 1` bounds the
    /// distance of the last try's compressions from the fixed point, `rho / (1 - rho) * d_n`
    /// (the a-posteriori bound of a contraction with constant rho), by the tolerance; then the
    /// change the next try would make, at most `rho * d_n`, is within the tolerance too. For
    /// quadratic convergence the bound is pessimistic (the next change is
    /// `~ d_n^3 / d_{n-1}^2`), for linear convergence exact.
    #[default]
    Predicted,
}

impl LoopStop {
    /// Whether the tries whose largest changes are `changes` (in order) have converged.
    pub fn converged(self, changes: &[f64], tolerance: f64) -> bool {
        let Some(&last) = changes.last() else {
            return false;
        };
        if last <= tolerance {
            return true;
        }
        match (self, changes.len()) {
            (LoopStop::Predicted, n) if n >= 2 => {
                let prev = changes[n - 2];
                let rho = last / prev;
                rho < 1.0 && rho / (1.0 - rho) * last <= tolerance
            }
            _ => false,
        }
    }
}

/// How the algebraic loop is solved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopSettings {
    /// Largest change of any loop value (the compressions, m) between two tries that counts
    /// as converged. Default 1e-12 m.
    pub tolerance: f64,
    /// Most tries per step; more is a failed trial. Default 50.
    pub max_iterations: u32,
}

impl Default for LoopSettings {
    fn default() -> Self {
        LoopSettings {
            tolerance: 1e-12,
            max_iterations: 50,
        }
    }
}

/// Solves the algebraic loop of step `k`; returns the number of tries. One
/// `fmi2GetFMUstate` of the anatomy per step, into the buffer of the previous step
/// ([`Scratch`]), one `fmi2SetFMUstate` per try after the first; every value moves by value
/// reference in one `fmi2Set/GetReal` per component ([`Execution::propagate_into`],
/// [`Execution::refresh`]); no allocation once the buffers have grown.
pub fn solve_loop(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    k: u64,
) -> Result<u32, TrialFailure> {
    ex.save(plan.anatomy, &mut scratch.anatomy_state)?;
    scratch.changes.clear();
    // Relaxation factor of the next try (module docs).
    let mut omega = 1.0f64;
    for attempt in 1..=plan.settings.max_iterations {
        if attempt > 1 {
            ex.restore(plan.anatomy, scratch.anatomy_state.as_ref().expect("saved"))?;
        }
        // The loop values as they stand: the anatomy's compressions from its last try
        // (or from the previous step), sent to the membranes.
        scratch.sent.clear();
        for (slot, _) in &plan.tear {
            scratch.sent.push(ex.real(*slot));
        }
        for &m in &plan.loop_members {
            ex.propagate_into(m)?;
            ex.refresh(m)?; // direct feedthrough: force, stiffness at these compressions
        }
        ex.propagate_into(plan.anatomy)?;
        ex.step(plan.anatomy, k, STEP)?;
        let change = plan
            .tear
            .iter()
            .zip(&scratch.sent)
            .map(|((slot, _), old)| (ex.real(*slot) - old).abs())
            .fold(0.0, f64::max);
        scratch.changes.push(change);
        if change.is_nan() {
            return Err(TrialFailure::Loop(format!(
                "step {k}: the loop values are not finite after try {attempt}"
            )));
        }
        if plan
            .loop_stop
            .converged(&scratch.changes, plan.settings.tolerance)
        {
            for &m in &plan.loop_members {
                ex.propagate_into(m)?;
                ex.step(m, k, STEP)?;
            }
            return Ok(attempt);
        }
        let n = scratch.changes.len();
        if n >= 2 && change >= scratch.changes[n - 2] {
            omega *= 0.5;
        } else if omega < 1.0 {
            // A damped try that contracted: back towards the undamped (Newton-like) try.
            omega = (2.0 * omega).min(1.0);
        }
        if omega < 1.0 {
            for ((slot, _), old) in plan.tear.iter().zip(&scratch.sent) {
                let back = ex.real(*slot);
                ex.set_cached_real(*slot, old + omega * (back - old));
            }
        }
    }
    Err(TrialFailure::Loop(format!(
        "step {k}: the algebraic loop did not converge to {:e} in {} tries",
        plan.settings.tolerance, plan.settings.max_iterations
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOL: f64 = 1e-12;

    #[test]
    fn measured_stop_needs_the_change_itself_within_the_tolerance() {
        // A trace of two_roi_fc_ob (trial 1, step 2; benches/master_iteration.rs with the FMUs
        // of 9a9cdcc): the third try only confirms.
        let trace = [9.8e-7, 3.8e-11, 2.8e-17];
        let tries = (1..=3)
            .find(|&n| LoopStop::Measured.converged(&trace[..n], TOL))
            .unwrap();
        assert_eq!(tries, 3);
        assert!(!LoopStop::Measured.converged(&[], TOL));
    }

    #[test]
    fn predicted_stop_saves_the_confirming_try_of_quadratic_convergence() {
        // The same trace: after try 2, rho = 3.8e-11 / 9.8e-7 = 3.9e-5 and the bound
        // rho / (1 - rho) * 3.8e-11 = 1.5e-15 m <= 1e-12 m (the third try moved 2.8e-17 m).
        let trace = [9.8e-7, 3.8e-11, 2.8e-17];
        let tries = (1..=3)
            .find(|&n| LoopStop::Predicted.converged(&trace[..n], TOL))
            .unwrap();
        assert_eq!(tries, 2);
        // One try alone has no rate: only its own change counts.
        assert!(!LoopStop::Predicted.converged(&[2e-12], TOL));
        assert!(LoopStop::Predicted.converged(&[1e-12], TOL));
    }

    #[test]
    fn predicted_stop_is_exact_for_linear_convergence() {
        // d_n = d_1 r^(n-1) with r = 0.1 from 5e-6: the distance from the fixed point after
        // try n is the geometric tail sum_{j>n} d_j = d_n r / (1 - r). The rule stops at the
        // first n whose tail is within the tolerance (n = 7: tail 5.6e-13 m; n = 6: 5.6e-12 m),
        // never earlier; the measured rule waits for d_8 = 5e-13 m.
        let r: f64 = 0.1;
        let trace: Vec<f64> = (0..12).map(|j| 5e-6 * r.powi(j)).collect();
        let stop = |rule: LoopStop| {
            (1..=trace.len())
                .find(|&n| rule.converged(&trace[..n], TOL))
                .unwrap()
        };
        let n = stop(LoopStop::Predicted);
        let tail = |n: usize| trace[n - 1] * r / (1.0 - r);
        assert_eq!(n, 7);
        assert!(tail(n) <= TOL, "tail {:e}", tail(n));
        assert!(tail(n - 1) > TOL, "stopped late: tail {:e}", tail(n - 1));
        assert_eq!(stop(LoopStop::Measured), 8);
    }

    #[test]
    fn predicted_stop_waits_while_the_changes_do_not_fall() {
        // A growing or stalled change has no contraction rate to bound anything by.
        assert!(!LoopStop::Predicted.converged(&[1e-9, 1e-9], TOL));
        assert!(!LoopStop::Predicted.converged(&[1e-10, 1e-9], TOL));
        // NaN never converges (solve_loop reports it as an error first).
        assert!(!LoopStop::Predicted.converged(&[1e-6, f64::NAN], TOL));
    }
}
