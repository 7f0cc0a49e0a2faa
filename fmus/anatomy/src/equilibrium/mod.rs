//! Static equilibrium by the principle of minimum total potential energy (Section 6-3).
//!
//! `Pi(q, u) = 1/2 q^T K q + sum_i U_i(x_i(q, u)) - f_g'^T p_cog(q) - M . theta(q)`
//! (Eqs. 6-21..6-38, with an external moment `M` on the skull for fixation studies, Table 7-4).
//! The equilibrium `q_eq(u)` solves `grad Pi = 0` (Eq. 6-24) by Levenberg-Marquardt with the
//! analytic Hessian (Eq. 6-25, `solve`), or by a descent on `Pi` itself (`minimise`).
//!
//! Data flow: [`Problem`] (model, actuator geometry in the body frame, an [`ActuatorLaw`],
//! [`Loads`]) -> [`Problem::evaluate`] at `q` (gradient, Hessian, actuator states) ->
//! [`Problem::solve`] -> [`Equilibrium`] -> [`Problem::input_sensitivity`] (`d q_eq / d u`,
//! Eq. 7-18), [`Problem::force_sensitivity`] (`N_k`, Eq. 7-27), [`Problem::load_balance`]
//! (an independent check by statics). The sign of the actuator energy and why the external
//! moment makes the Hessian unsymmetric: `docs/equilibrium.md`.

use crate::actuator::{Actuator, ActuatorGeometry, ActuatorLaw, Compression, PerActuator, COUNT};
use crate::chain::ChainState;
use crate::contact::ContactLaw;
use crate::neck::{Coordinates, HeadNeck, Link};
use nalgebra::{Matrix5, Rotation3, SMatrix, Vector3, Vector5};

mod balance;
mod minimise;
mod sensitivity;
mod solve;

pub use minimise::ActuatorEnergy;

/// `d q_eq / d u^m` (Eq. 7-18).
pub type InputSensitivity = SMatrix<f64, 5, COUNT>;

/// External loads on the head.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Loads {
    /// Gravity on the head in the body frame, `f_g' = R f_g` (Eqs. 6-26, 6-36), N.
    pub gravity: Vector3<f64>,
    /// External moment on the skull, body frame, N m (fixation studies, Table 7-4).
    pub moment: Vector3<f64>,
}

impl Loads {
    /// Gravity of Eq. (6-36) for a level couch, no moment.
    pub fn supine(model: &HeadNeck) -> Self {
        Loads {
            gravity: model.gravity_force(),
            moment: Vector3::zeros(),
        }
    }

    /// Gravity rotated by `r` (Eq. 6-26: `f_g' = R f_g`); `r` takes world vectors into the body
    /// frame, i.e. it is the inverse of the body's (couch's) orientation in the world.
    pub fn rotated(model: &HeadNeck, r: &Rotation3<f64>) -> Self {
        Loads {
            gravity: r * model.gravity_force(),
            moment: Vector3::zeros(),
        }
    }
}

/// Settings of the solver. Defaults: residual tolerance `1e-11` (N and N m), 100 iterations,
/// initial Marquardt damping `1e-8`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Converged when every component of `grad Pi` is below this (N for the two prismatic
    /// rows, N m for the three revolute rows).
    pub tolerance: f64,
    /// Maximum number of accepted steps.
    pub max_iterations: usize,
    /// Initial Marquardt damping (relative to the diagonal of `A^T A`).
    pub initial_damping: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            tolerance: 1e-11,
            max_iterations: 100,
            initial_damping: 1e-8,
        }
    }
}

/// What went wrong in the equilibrium.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EquilibriumError {
    #[error("{what} is not finite; check the inputs (q0, loads, actuator geometry, law outputs)")]
    NotFinite { what: &'static str },
    #[error("no equilibrium after {iterations} iterations: largest residual {residual:e} (N or N m); the actuators may not hold the head (too little compression) or the start is far off")]
    NoConvergence { iterations: usize, residual: f64 },
    #[error("actuator {actuator} is infeasible: the head is {depth:e} m behind its base plate (stroke < 0); place the head inside the device first (placement::place_head)")]
    InfeasibleContact { actuator: &'static str, depth: f64 },
    #[error(
        "the Hessian of the potential is singular at the equilibrium; d q_eq / d u does not exist"
    )]
    Singular,
    #[error("no equilibrium in front of the base plates: after {iterations} iterations (largest residual {residual:e} N or N m) the potential still falls towards actuator {actuator}'s base plate, where the point contact of Eq. (6-32) ends; the actuators cannot hold the head there")]
    AgainstBasePlate {
        actuator: &'static str,
        iterations: usize,
        residual: f64,
    },
}

/// State of one actuator at a configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorState {
    /// Compression `x` (Eq. 6-32), m; `<= 0` means no contact.
    pub compression: f64,
    /// Force `F(x, u)`, N.
    pub force: f64,
    /// Stiffness `dF/dx`, N/m.
    pub stiffness: f64,
    /// Stroke (Fig. 6-4): distance of the contact from the base plate along the axis, m.
    pub stroke: f64,
    /// Contact point `p_nu`, body frame.
    pub contact: Vector3<f64>,
    /// Direction of the force on the head (unit).
    pub direction: Vector3<f64>,
    /// `dx/dq` (Eq. 6-34).
    pub gradient: Vector5<f64>,
    /// Force of the base plate on a contact behind it (along `r_0`), N; 0 in front of it or
    /// for a law without a plate ([`ActuatorLaw::base_plate_stiffness`]).
    pub plate_force: f64,
    /// Tangential force of the contact on the head, body frame, N (zero for a frictionless
    /// contact law, [`crate::contact`]).
    pub tangential_force: Vector3<f64>,
    /// True when the contact's patch slides (its Coulomb bound is active).
    pub sliding: bool,
}

/// `grad Pi` and its Jacobian at one configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// `grad Pi` (Eq. 6-23).
    pub gradient: Vector5<f64>,
    /// `d grad Pi / dq` (Eq. 6-25); symmetric when the external moment is zero.
    pub hessian: Matrix5<f64>,
    /// Per actuator.
    pub actuators: [ActuatorState; COUNT],
}

impl Evaluation {
    /// True when the gradient and the Hessian are finite.
    fn is_finite(&self) -> bool {
        self.gradient.iter().all(|x| x.is_finite()) && self.hessian.iter().all(|x| x.is_finite())
    }
}

/// The equilibrium found.
#[derive(Debug, Clone, PartialEq)]
pub struct Equilibrium {
    /// `q_eq(u)`.
    pub q: Coordinates,
    /// `grad Pi` at `q` (the residual).
    pub residual: Vector5<f64>,
    /// `d2 Pi / dq2` at `q`.
    pub hessian: Matrix5<f64>,
    /// Accepted Levenberg-Marquardt steps.
    pub iterations: usize,
    /// Actuator states at `q`.
    pub actuators: [ActuatorState; COUNT],
}

impl Equilibrium {
    /// Smallest eigenvalue of the symmetric part of the Hessian. Positive: a minimum of `Pi`
    /// (stable). Negative: a saddle, which the point-contact compression of Eq. (6-32) can
    /// produce (each compressed actuator has a transverse stiffness `-F / |p_nu - p_0|`, see
    /// [`crate::actuator::compression`]); the solver finds stationary points, as the thesis'
    /// `min ||delta Pi||^2` (Eq. 6-24) does.
    pub fn stability_margin(&self) -> f64 {
        (0.5 * (self.hessian + self.hessian.transpose()))
            .symmetric_eigenvalues()
            .min()
    }

    /// Actuator forces, N.
    pub fn forces(&self) -> PerActuator {
        PerActuator::from_fn(|i, _| self.actuators[i].force)
    }
}

/// Loads transmitted by each joint, computed by statics (forces and cross products at the
/// contacts, independent of the Jacobians used by the gradient).
#[derive(Debug, Clone, PartialEq)]
pub struct Balance {
    /// For each joint: the external load on everything distal to it, projected on its axis
    /// (N for prismatic, N m for revolute), minus the spring reaction `K_ii q_i`. Zero in
    /// equilibrium.
    pub joint_residual: Vector5<f64>,
    /// Total external force on the moving links (actuators + gravity), N: what the body
    /// (T1) and the CC constraint take up.
    pub total_force: Vector3<f64>,
    /// Total external moment about T1 (actuators + gravity + applied moment), N m.
    pub total_moment: Vector3<f64>,
}

/// An equilibrium problem.
pub struct Problem<'a, L: ActuatorLaw> {
    pub model: &'a HeadNeck,
    /// Actuator geometry in the body frame.
    pub actuators: &'a [ActuatorGeometry; COUNT],
    pub law: &'a L,
    pub loads: Loads,
    /// How the membrane forces act on the head ([`crate::contact`]).
    pub contact: &'a dyn ContactLaw,
}

impl<'a, L: ActuatorLaw> Problem<'a, L> {
    /// The problem of a supine patient on a level couch, no applied moment
    /// ([`Loads::supine`]).
    pub fn supine(
        model: &'a HeadNeck,
        actuators: &'a [ActuatorGeometry; COUNT],
        law: &'a L,
    ) -> Self {
        Problem {
            model,
            actuators,
            law,
            loads: Loads::supine(model),
            contact: &crate::contact::POINT,
        }
    }

    /// The same problem with the contact law `contact`.
    pub fn with_contact(self, contact: &'a dyn ContactLaw) -> Self {
        Problem { contact, ..self }
    }

    /// `grad Pi` and `d2 Pi/dq2` at `q` (Eqs. 6-29, 6-31, 6-34, 6-38).
    pub fn evaluate(&self, q: &Coordinates) -> Evaluation {
        let m = self.model;
        let s = m.forward(q);
        let k = m.stiffness_matrix();
        // Joints, Eq. (6-29).
        let mut gradient = k * q;
        let mut hessian = k;
        // Actuators, Eqs. (6-31), (6-34); Hessian k dx dx^T + F d2x.
        let mut states = [ActuatorState {
            compression: 0.0,
            force: 0.0,
            stiffness: 0.0,
            stroke: 0.0,
            contact: Vector3::zeros(),
            direction: Vector3::zeros(),
            gradient: Vector5::zeros(),
            plate_force: 0.0,
            tangential_force: Vector3::zeros(),
            sliding: false,
        }; COUNT];
        for (i, a) in Actuator::ALL.into_iter().enumerate() {
            let g = &self.actuators[i];
            let c = self.normal(&s, i);
            let (f, kk) = self.membrane_force(a, &c);
            gradient += f * c.gradient;
            hessian += kk * c.gradient * c.gradient.transpose() + f * c.hessian;
            let mut plate_force = 0.0;
            if let Some(kp) = self.plate_behind(a, &c) {
                // E = K_p d^2 / 2 for d < 0, d = (p_nu - p_mu) . r_0.
                let (gd, hd) = stroke_derivatives(&s, g, &c);
                plate_force = -kp * c.stroke;
                gradient += kp * c.stroke * gd;
                hessian += kp * gd * gd.transpose() + kp * c.stroke * hd;
            }
            let (mut tangential_force, mut sliding) = (Vector3::zeros(), false);
            if let Some(t) = self.contact.tangential(i, &s, g, &c) {
                gradient += t.gradient;
                hessian += t.hessian;
                tangential_force = t.force;
                sliding = t.sliding;
            }
            states[i] = ActuatorState {
                compression: c.compression,
                force: f,
                stiffness: kk,
                stroke: c.stroke,
                contact: c.contact,
                direction: c.normal,
                gradient: c.gradient,
                plate_force,
                tangential_force,
                sliding,
            };
        }
        // Gravity, Eq. (6-38): V = -f_g'^T p_cog.
        let skull = Link::Skull.index();
        let jc = s.jacobian(skull, &m.cog_reference());
        let fg = self.loads.gravity;
        gradient -= jc.fixed_rows::<3>(3).transpose() * fg;
        hessian -= s.contracted_position_hessian(&jc, &fg);
        // External moment: virtual work M^T J_omega dq.
        let mo = self.loads.moment;
        if mo != Vector3::zeros() {
            let hc = s.hessian_from_jacobian(&jc);
            gradient -= jc.fixed_rows::<3>(0).transpose() * mo;
            for j in 0..5 {
                for i in 0..j {
                    // d a_j / d q_i = a_i x a_j (i < j), zero for prismatic i.
                    hessian[(j, i)] -= hc.angular_derivative(i, j).dot(&mo);
                }
            }
        }
        Evaluation {
            gradient,
            hessian,
            actuators: states,
        }
    }

    /// `grad Pi` at `q` alone (Eqs. 6-29, 6-31, 6-34, 6-38): [`Problem::evaluate`]`(q)
    /// .gradient` bit for bit (the same operations, tested) without the Hessian, and without
    /// asking the law for stiffnesses.
    pub fn gradient(&self, q: &Coordinates) -> Vector5<f64> {
        self.gradient_in(&self.model.forward(q), q)
    }

    /// [`Problem::gradient`] with the chain state at `q` given (`state = model.forward(q)`,
    /// e.g. the same for several problems that differ only in the actuator geometry or the
    /// loads, as the differences in the body offset of a linearisation).
    pub fn gradient_in(&self, state: &ChainState<5>, q: &Coordinates) -> Vector5<f64> {
        let m = self.model;
        let s = state;
        let mut gradient = m.stiffness_matrix() * q;
        for (i, a) in Actuator::ALL.into_iter().enumerate() {
            let g = &self.actuators[i];
            let (delta, kappa) = (self.law.free_deflection(a), self.law.sphere_curvature(a));
            if self.law.base_plate_stiffness(a).is_some() || self.contact.has_tangential() {
                // The plate's and the contact's tangential terms need the whole compression
                // (stroke derivatives, contact Jacobian).
                let c = self.contact.normal(s, g, delta, kappa);
                let f = self.membrane_force(a, &c).0;
                gradient += f * c.gradient;
                if let Some(kp) = self.plate_behind(a, &c) {
                    let (gd, _) = stroke_derivatives(s, g, &c);
                    gradient += kp * c.stroke * gd;
                }
                if let Some(t) = self.contact.tangential(i, s, g, &c) {
                    gradient += t.gradient;
                }
                continue;
            }
            let (x, dx) = self.contact.normal_gradient(s, g, delta, kappa);
            gradient += self.law.force(a, x) * dx;
        }
        let jc = s.jacobian(Link::Skull.index(), &m.cog_reference());
        gradient -= jc.fixed_rows::<3>(3).transpose() * self.loads.gravity;
        let mo = self.loads.moment;
        if mo != Vector3::zeros() {
            gradient -= jc.fixed_rows::<3>(0).transpose() * mo;
        }
        gradient
    }

    /// The normal compression of actuator `i` at the chain state `s`, by the contact law
    /// (Eq. 6-32 for the point contact).
    fn normal(&self, s: &ChainState<5>, i: usize) -> Compression {
        let a = Actuator::ALL[i];
        self.contact.normal(
            s,
            &self.actuators[i],
            self.law.free_deflection(a),
            self.law.sphere_curvature(a),
        )
    }

    /// Force and stiffness of actuator `a`'s membrane at compression `c`: the law's, except
    /// that a law with a base plate ([`ActuatorLaw::base_plate_stiffness`]) is flat against
    /// it from `x = delta` on, where its force stays `F(delta)` (stiffness 0) and the plate
    /// takes the rest ([`Problem::plate_behind`]).
    fn membrane_force(&self, a: Actuator, c: &Compression) -> (f64, f64) {
        let delta = self.law.free_deflection(a);
        if self.law.base_plate_stiffness(a).is_some() && c.compression > delta {
            (self.law.force(a, delta), 0.0)
        } else {
            (
                self.law.force(a, c.compression),
                self.law.stiffness(a, c.compression),
            )
        }
    }

    /// The plate's stiffness `K_p` if actuator `a`'s law has a base plate and the contact is
    /// behind it (stroke < 0).
    fn plate_behind(&self, a: Actuator, c: &Compression) -> Option<f64> {
        self.law.base_plate_stiffness(a).filter(|_| c.stroke < 0.0)
    }

    /// The evaluation at the start `q0` of a search, after checking the inputs are finite.
    fn start(&self, q0: &Coordinates) -> Result<Evaluation, EquilibriumError> {
        self.check_inputs(q0)?;
        let e = self.evaluate(q0);
        if !e.is_finite() {
            return Err(EquilibriumError::NotFinite {
                what: "potential gradient at q0",
            });
        }
        Ok(e)
    }

    fn check_inputs(&self, q0: &Coordinates) -> Result<(), EquilibriumError> {
        let finite3 = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
        if !q0.iter().all(|x| x.is_finite()) {
            return Err(EquilibriumError::NotFinite { what: "start q0" });
        }
        if !finite3(&self.loads.gravity) || !finite3(&self.loads.moment) {
            return Err(EquilibriumError::NotFinite { what: "loads" });
        }
        for (i, g) in self.actuators.iter().enumerate() {
            if !(finite3(&g.base) && finite3(&g.axis) && finite3(&g.contact)) {
                return Err(EquilibriumError::NotFinite {
                    what: "actuator geometry",
                });
            }
            let a = Actuator::ALL[i];
            if !(self.law.free_deflection(a).is_finite()
                && self.law.sphere_curvature(a).is_finite())
            {
                return Err(EquilibriumError::NotFinite {
                    what: "law: free deflection or sphere curvature",
                });
            }
        }
        Ok(())
    }
    /// The angular part of the skull Jacobian applied to the external moment, `J_omega^T M`:
    /// the generalised force of the moment (its virtual work per `dq`).
    fn moment_force(&self, q: &Coordinates) -> Vector5<f64> {
        let mo = self.loads.moment;
        if mo == Vector3::zeros() {
            return Vector5::zeros();
        }
        let m = self.model;
        let s = m.forward(q);
        let jc = s.jacobian(Link::Skull.index(), &m.cog_reference());
        jc.fixed_rows::<3>(0).transpose() * mo
    }
}

/// `d d / dq = J^T r_0` and `d2 d / dq2 = sum_c r_0c d2 p_c / dq2` of the stroke
/// `d = (p_nu - p_mu) . r_0` (the base plate is device-fixed).
fn stroke_derivatives(
    s: &crate::chain::ChainState<5>,
    g: &ActuatorGeometry,
    c: &Compression,
) -> (Vector5<f64>, Matrix5<f64>) {
    let j6 = s.jacobian_at(g.link.index(), &c.contact);
    (
        c.contact_jacobian.transpose() * g.axis,
        s.contracted_position_hessian(&j6, &g.axis),
    )
}

/// The equilibrium at a converged `q` (evaluation `e`), refused if a contact ended up behind
/// its base plate where the law does not carry the plate (the end of both [`Problem::solve`]
/// and [`Problem::minimise`]).
fn converged<L: ActuatorLaw>(
    law: &L,
    q: Coordinates,
    e: Evaluation,
    iterations: usize,
) -> Result<Equilibrium, EquilibriumError> {
    for (i, st) in e.actuators.iter().enumerate() {
        if st.stroke < 0.0 && law.base_plate_stiffness(Actuator::ALL[i]).is_none() {
            return Err(EquilibriumError::InfeasibleContact {
                actuator: Actuator::ALL[i].name(),
                depth: -st.stroke,
            });
        }
    }
    Ok(Equilibrium {
        q,
        residual: e.gradient,
        hessian: e.hessian,
        iterations,
        actuators: e.actuators,
    })
}

#[cfg(test)]
mod tests;
