//! Levenberg-Marquardt on the residual `grad Pi` (Eq. 6-24): from a start `q0`, steps of the
//! damped Gauss-Newton system of the analytic Hessian until every component of the residual
//! is below the tolerance; the end is checked by [`converged`].

use super::{converged, Equilibrium, EquilibriumError, Evaluation, Problem, Settings};
use crate::actuator::ActuatorLaw;
use crate::neck::Coordinates;

impl<'a, L: ActuatorLaw> Problem<'a, L> {
    /// Solve `grad Pi = 0` from `q0` by Levenberg-Marquardt (Eq. 6-24), then check that every
    /// contact is in front of its base plate.
    pub fn solve(
        &self,
        q0: &Coordinates,
        settings: &Settings,
    ) -> Result<Equilibrium, EquilibriumError> {
        self.solve_until(q0, settings, |_, _, _| false)
    }

    /// [`Problem::solve`] that gives up ([`EquilibriumError::NoConvergence`]) as soon as
    /// `give_up(iterations, q, evaluation)` is true at an iterate that has not converged (asked
    /// once per iterate, before its step; `iterations` accepted steps so far): for a caller
    /// that knows early that the search cannot end where it wants (back at a known saddle, or
    /// crawling). With a `give_up` that is never true, the same iterates as [`Problem::solve`].
    pub fn solve_until(
        &self,
        q0: &Coordinates,
        settings: &Settings,
        mut give_up: impl FnMut(usize, &Coordinates, &Evaluation) -> bool,
    ) -> Result<Equilibrium, EquilibriumError> {
        let mut e = self.start(q0)?;
        let mut q = *q0;
        let mut mu = settings.initial_damping;
        let mut iterations = 0;
        while e.gradient.amax() >= settings.tolerance {
            if iterations >= settings.max_iterations || give_up(iterations, &q, &e) {
                return Err(EquilibriumError::NoConvergence {
                    iterations,
                    residual: e.gradient.amax(),
                });
            }
            let a = e.hessian;
            let n = a.transpose() * a;
            let rhs = -(a.transpose() * e.gradient);
            let r0 = e.gradient.norm();
            let mut accepted = false;
            while mu < 1e12 {
                let mut d = n;
                for i in 0..5 {
                    d[(i, i)] += mu * n[(i, i)].max(1e-12);
                }
                let step = match d.cholesky() {
                    Some(c) => c.solve(&rhs),
                    None => {
                        mu = (mu * 10.0).max(1e-8);
                        continue;
                    }
                };
                let qn = q + step;
                let en = self.evaluate(&qn);
                if en.is_finite() && en.gradient.norm() < r0 {
                    q = qn;
                    e = en;
                    mu = (mu * 0.1).max(1e-15);
                    accepted = true;
                    break;
                }
                mu = (mu * 10.0).max(1e-8);
            }
            if !accepted {
                return Err(EquilibriumError::NoConvergence {
                    iterations,
                    residual: e.gradient.amax(),
                });
            }
            iterations += 1;
        }
        converged(self.law, q, e, iterations)
    }
}
