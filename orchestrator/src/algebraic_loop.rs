//! The anatomy-membrane algebraic loop of one correction iteration (step 2 of
//! [`crate::algorithm`]), solved across the FMU boundary with rollback
//! (`fmi2GetFMUstate`/`fmi2SetFMUstate` of the anatomy).
//!
//! Each try: the membranes are evaluated at the compressions as they stand (direct
//! feedthrough: force and stiffness at those compressions), the anatomy is restored to the
//! state saved before the loop and steps once; converged when no compression changes by more
//! than the tolerance. The master takes the anatomy's compressions as they come (no damping):
//! the Anatomy FMU models each membrane inside a try by a spring with the membrane's force and
//! slope at the evaluated compression and minimises the potential for it (see its module
//! doc), so a try is a Newton-like step on the coupled system and its fixed point is the
//! equilibrium with the true membrane laws. On the thesis scenarios: 3.9 tries per step on
//! average, at most 8.
//!
//! Kept apart from the rest of the master so that the loop's numerics can change without
//! touching the iteration order; `tests/fmpy/master.py` mirrors [`solve_loop`] exactly.

use crate::algorithm::{Plan, Scratch, TrialFailure, STEP};
use crate::execution::Execution;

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

/// Solves the algebraic loop of step `k`; returns the number of tries.
pub fn solve_loop(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    k: u64,
) -> Result<u32, TrialFailure> {
    ex.save(plan.anatomy, &mut scratch.anatomy_state)?;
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
        if change.is_nan() {
            return Err(TrialFailure::Loop(format!(
                "step {k}: the loop values are not finite after try {attempt}"
            )));
        }
        if change <= plan.settings.tolerance {
            for &m in &plan.loop_members {
                ex.propagate_into(m)?;
                ex.step(m, k, STEP)?;
            }
            return Ok(attempt);
        }
    }
    Err(TrialFailure::Loop(format!(
        "step {k}: the algebraic loop did not converge to {:e} in {} tries",
        plan.settings.tolerance, plan.settings.max_iterations
    )))
}
