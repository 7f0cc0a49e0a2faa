//! The total potential `Pi_c(q)` of an [`ActuatorLaw`] with a stored energy
//! ([`ActuatorEnergy`]) and its minimisation from a start `q0` by a modified Newton descent
//! with a line search ([`Problem::minimise`]), globally convergent where `solve` can stall.

use super::{converged, Equilibrium, EquilibriumError, Evaluation, Problem, Settings};
use crate::actuator::{Actuator, ActuatorLaw, Compression, COUNT};
use crate::neck::{Coordinates, Link};
use nalgebra::{SymmetricEigen, Vector5, U5};

/// An [`ActuatorLaw`] whose force derives from a stored energy: `U(x) = int_0^x F`, so that
/// `dU/dx = F` (Eq. 6-31 with the physical sign, `docs/equilibrium.md`). With it the total
/// potential itself is available and [`Problem::minimise`] can descend on it.
pub trait ActuatorEnergy: ActuatorLaw {
    /// Energy stored in actuator `a` at compression `x`, J; 0 without contact (`x <= 0`).
    fn energy(&self, a: Actuator, x: f64) -> f64;
}

impl ActuatorEnergy for crate::actuator::LinearSpring {
    fn energy(&self, a: Actuator, x: f64) -> f64 {
        // F = k x for x > 0: U = k x^2 / 2.
        let x = x.max(0.0);
        0.5 * self.rate[a.index()] * x * x
    }
}

/// Largest step of [`Problem::minimise`] in one iteration: 5 mm on a prismatic joint, 0.05 rad
/// on a revolute one (a trust region: the point-contact potential is only locally convex, and
/// a longer Newton step can pass a membrane's sphere centre, Eq. 6-32).
const MAX_STEP: [f64; 5] = [5e-3, 5e-3, 0.05, 0.05, 0.05];

impl<'a, L: ActuatorEnergy> Problem<'a, L> {
    /// Energy of actuator `a`'s membrane at `c`, consistent with [`Problem::membrane_force`].
    fn membrane_energy(&self, a: Actuator, c: &Compression) -> f64 {
        let delta = self.law.free_deflection(a);
        if self.law.base_plate_stiffness(a).is_some() && c.compression > delta {
            self.law.energy(a, delta) + self.law.force(a, delta) * (c.compression - delta)
        } else {
            self.law.energy(a, c.compression)
        }
    }

    /// The conservative part of the total potential (Eqs. 6-21, 6-29, 6-31, 6-38):
    /// `Pi_c(q) = 1/2 q^T K q + sum_i U_i(x_i(q)) - f_g'^T p_cog(q)`, J. The external moment
    /// is not conservative (`docs/equilibrium.md`) and not included.
    pub fn potential(&self, q: &Coordinates) -> f64 {
        let m = self.model;
        let s = m.forward(q);
        let mut pi = 0.5 * q.dot(&(m.stiffness_matrix() * q));
        for (i, a) in Actuator::ALL.into_iter().enumerate() {
            let g = &self.actuators[i];
            let c = self.normal(&s, i);
            pi += self.membrane_energy(a, &c);
            if let Some(kp) = self.plate_behind(a, &c) {
                pi += 0.5 * kp * c.stroke * c.stroke;
            }
            if let Some(t) = self.contact.tangential(i, &s, g, &c) {
                pi += t.energy;
            }
        }
        pi - self
            .loads
            .gravity
            .dot(&s.point(Link::Skull.index(), &m.cog_reference()))
    }

    /// A minimum of the total potential from `q0` (Eq. 6-24 as a minimisation, the principle
    /// of minimum total potential energy of Section 6-3), globally convergent where
    /// [`Problem::solve`]'s Gauss-Newton on `grad Pi` can stall (a local minimum of
    /// `||grad Pi||^2` that is no stationary point, or a kink of the force law) or end on a
    /// saddle of the point-contact potential.
    ///
    /// Newton's method with a modified Hessian and a backtracking line search: where the
    /// symmetric part of the Hessian is positive definite the step is Newton's (quadratic
    /// convergence at a minimum); elsewhere its eigenvalues are replaced by their magnitudes
    /// (floored at `1e-8` of the largest), which gives a descent direction that moves away from
    /// saddles. Each step is limited to [`MAX_STEP`] and accepted when the merit
    /// `Pi_c(q) - W(q)` decreases (Armijo, `1e-4`), `W` the work of the external moment along
    /// the step (trapezoidal rule on `J_omega^T M`; zero without a moment). Near the solution,
    /// where the merit's change is at round-off level, a step that lowers `||grad Pi||` is
    /// accepted. A step that would put a contact behind its base plate (stroke < 0) is
    /// shortened unless the law carries the plate ([`ActuatorLaw::carries_base_plate`]: the
    /// head may then rest on it); when no step remains, the head is held against that plate
    /// ([`EquilibriumError::AgainstBasePlate`]). Converged when every component of `grad Pi` is below `settings.tolerance` and
    /// the Hessian has no negative curvature (below `-1e-8` of its largest eigenvalue): at a
    /// saddle the step follows the eigenvector of the lowest eigenvalue. Then every contact must be in front of its base plate, as in [`Problem::solve`].
    pub fn minimise(
        &self,
        q0: &Coordinates,
        settings: &Settings,
    ) -> Result<Equilibrium, EquilibriumError> {
        let e = self.start(q0)?;
        let mut at = Iterate {
            q: *q0,
            pi: self.potential(q0),
            gm: self.moment_force(q0),
            e,
        };
        let mut iterations = 0;
        loop {
            let g = at.e.gradient;
            let sym = 0.5 * (at.e.hessian + at.e.hessian.transpose());
            let eig = sym.symmetric_eigen();
            let largest = eig.eigenvalues.amax();
            let (_, lowest) = eig.eigenvalues.argmin();
            let stationary = g.amax() < settings.tolerance;
            if stationary && lowest >= -1e-8 * largest {
                break;
            }
            if iterations >= settings.max_iterations {
                return Err(EquilibriumError::NoConvergence {
                    iterations,
                    residual: g.amax(),
                });
            }
            let d = descent_direction(&at.e, &eig, stationary);
            let search = self.line_search(&at, &d, stationary);
            // Creeping along a base plate (steps shortened to nothing by the plate): held
            // against it.
            if let (Some(i), true) = (search.blocked, search.t < 1e-9) {
                return Err(against_plate(i, iterations, &at.e));
            }
            match search.accepted {
                Some(next) => at = next,
                None => {
                    return Err(match search.blocked {
                        Some(i) => against_plate(i, iterations, &at.e),
                        None => EquilibriumError::NoConvergence {
                            iterations,
                            residual: at.e.gradient.amax(),
                        },
                    })
                }
            }
            iterations += 1;
        }
        converged(self.law, at.q, at.e, iterations)
    }

    /// The backtracking line search of [`Problem::minimise`] along `d` from `at`: halves the
    /// step until the merit decreases (Armijo) or, away from a saddle, changes at round-off
    /// level with a smaller residual; a step that crosses a base plate is refused.
    fn line_search(&self, at: &Iterate, d: &Vector5<f64>, stationary: bool) -> Search {
        let (q, e, pi, gm) = (&at.q, &at.e, at.pi, &at.gm);
        let g = e.gradient;
        let slope = g.dot(d);
        let mut t = 1.0;
        let mut blocked = None;
        for _ in 0..60 {
            let qn = q + t * d;
            let en = self.evaluate(&qn);
            let pn = self.potential(&qn);
            // The head stays in front of every base plate (stroke >= 0, Fig. 6-4) when it
            // started there: behind a plate Eq. (6-32) no longer describes a contact,
            // unless the law carries the plate (the head then rests on it).
            let crosses = |i: usize| {
                en.actuators[i].stroke < 0.0
                    && e.actuators[i].stroke >= 0.0
                    && self.law.base_plate_stiffness(Actuator::ALL[i]).is_none()
            };
            let feasible = !(0..COUNT).any(crosses);
            if !feasible {
                blocked = (0..COUNT).position(crosses);
            }
            if feasible && en.is_finite() && pn.is_finite() {
                let gn = self.moment_force(&qn);
                let work = 0.5 * t * (gm + gn).dot(d);
                let change = pn - pi - work;
                let armijo = change <= 1e-4 * t * slope && (!stationary || change < 0.0);
                let round_off = !stationary
                    && change.abs() <= 1e-13 * (1.0 + pi.abs())
                    && en.gradient.norm() < g.norm();
                if armijo || round_off {
                    let next = Iterate {
                        q: qn,
                        e: en,
                        pi: pn,
                        gm: gn,
                    };
                    return Search {
                        t,
                        accepted: Some(next),
                        blocked,
                    };
                }
            }
            t *= 0.5;
        }
        Search {
            t,
            accepted: None,
            blocked,
        }
    }
}

/// An iterate of [`Problem::minimise`]: `q`, its evaluation, the potential `Pi_c(q)` and the
/// generalised force of the external moment `J_omega^T M` at `q`.
struct Iterate {
    q: Coordinates,
    e: Evaluation,
    pi: f64,
    gm: Vector5<f64>,
}

/// The end of a line search: the last step length tried, the iterate accepted (if any) and
/// the first actuator whose base plate a refused step crossed (if any).
struct Search {
    t: f64,
    accepted: Option<Iterate>,
    blocked: Option<usize>,
}

/// The step of [`Problem::minimise`] at `e` (`eig` the eigen-decomposition of the Hessian's
/// symmetric part), scaled into [`MAX_STEP`]: at a saddle (`stationary`) along the direction
/// of negative curvature, else Newton's where it descends on a positive definite Hessian,
/// else the descent direction of the Hessian with its eigenvalues replaced by their
/// magnitudes.
fn descent_direction(
    e: &Evaluation,
    eig: &SymmetricEigen<f64, U5>,
    stationary: bool,
) -> Vector5<f64> {
    let g = e.gradient;
    let largest = eig.eigenvalues.amax();
    let (imin, lowest) = eig.eigenvalues.argmin();
    let newton = if lowest > 1e-8 * largest {
        e.hessian.lu().solve(&(-g)).filter(|d| d.dot(&g) < 0.0)
    } else {
        None
    };
    let mut d = if stationary {
        // A saddle: leave it along the direction of negative curvature.
        let v = eig.eigenvectors.column(imin).into_owned();
        if v.dot(&g) > 0.0 {
            -v
        } else {
            v
        }
    } else {
        newton.unwrap_or_else(|| {
            let mut d = Vector5::zeros();
            for j in 0..5 {
                let v = eig.eigenvectors.column(j);
                let lambda = eig.eigenvalues[j].abs().max(1e-8 * largest);
                d -= v * (v.dot(&g) / lambda);
            }
            d
        })
    };
    let scale = (0..5)
        .map(|i| d[i].abs() / MAX_STEP[i])
        .fold(if stationary { 0.0 } else { 1.0 }, f64::max);
    d /= scale;
    d
}

/// The head held against actuator `i`'s base plate after `iterations` steps, at `e`.
fn against_plate(i: usize, iterations: usize, e: &Evaluation) -> EquilibriumError {
    EquilibriumError::AgainstBasePlate {
        actuator: Actuator::ALL[i].name(),
        iterations,
        residual: e.gradient.amax(),
    }
}
