//! The statics check of an equilibrium ([`Problem::load_balance`]): joint loads from the
//! forces at the contacts, gravity and the applied moment by cross products, independent of
//! the Jacobians that the gradient uses.

use super::{Balance, Problem};
use crate::actuator::{Actuator, ActuatorLaw, COUNT};
use crate::neck::{Coordinates, Link};
use nalgebra::{Vector3, Vector5};

impl<'a, L: ActuatorLaw> Problem<'a, L> {
    /// Statics check at `q`: for every joint, the load of all forces and moments acting
    /// distal to it, projected on the joint's axis, minus its spring load (Section 6-3-1).
    /// Uses the actuator forces `F n` at the contact points, gravity at the CoG and the
    /// applied moment, with cross products about the current joint axes; no Jacobian.
    pub fn load_balance(&self, q: &Coordinates) -> Balance {
        let m = self.model;
        let s = m.forward(q);
        // (link, point of application, force) of every external force; the moment acts on the
        // skull.
        let mut forces: Vec<(usize, Vector3<f64>, Vector3<f64>)> = Vec::with_capacity(COUNT + 1);
        for (i, a) in Actuator::ALL.into_iter().enumerate() {
            let g = &self.actuators[i];
            let p = s.point(g.link.index(), &g.contact);
            // Eq. (6-32) with the sphere by its curvature: w = p_nu - p_mu - delta r_0,
            // p_nu - p_0 = R0 (kappa w + r_0), x = R0 - |p_nu - p_0|.
            // (The stuck patch's normal compression is this at kappa = 0, along r_0.)
            let kappa = match self.contact.kind() {
                crate::contact::ContactKind::Point => self.law.sphere_curvature(a),
                crate::contact::ContactKind::Stuck => 0.0,
            };
            let delta = self.law.free_deflection(a);
            let w = p - g.base - delta * g.axis;
            let v = kappa * w + g.axis;
            let mut x = -(2.0 * w.dot(&g.axis) + kappa * w.norm_squared()) / (1.0 + v.norm());
            let plate = self.law.base_plate_stiffness(a);
            if plate.is_some() {
                x = x.min(delta);
            }
            let mut f = self.law.force(a, x) * v.normalize();
            // The contact's tangential force (its value, not its Jacobian).
            let c = self
                .contact
                .normal(&s, g, delta, self.law.sphere_curvature(a));
            if let Some(t) = self.contact.tangential(i, &s, g, &c) {
                f += t.force;
            }
            forces.push((g.link.index(), p, f));
            // The base plate: K_p (-d) along r_0 on a contact behind it.
            let d = (p - g.base).dot(&g.axis);
            if let (Some(kp), true) = (plate, d < 0.0) {
                forces.push((g.link.index(), p, -kp * d * g.axis));
            }
        }
        let skull = Link::Skull.index();
        forces.push((
            skull,
            s.point(skull, &m.cog_reference()),
            self.loads.gravity,
        ));
        let mut joint_residual = Vector5::zeros();
        for j in 0..5 {
            let mut load = 0.0;
            for (link, p, f) in &forces {
                if *link > j {
                    load += if s.revolute[j] {
                        s.direction[j].dot(&(p - s.axis_point[j]).cross(f))
                    } else {
                        s.direction[j].dot(f)
                    };
                }
            }
            if s.revolute[j] {
                load += s.direction[j].dot(&self.loads.moment);
            }
            joint_residual[j] = load - m.stiffness[j] * q[j];
        }
        let total_force = forces.iter().map(|(_, _, f)| f).sum();
        let total_moment = forces
            .iter()
            .map(|(_, p, f)| p.cross(f))
            .sum::<Vector3<f64>>()
            + self.loads.moment;
        Balance {
            joint_residual,
            total_force,
            total_moment,
        }
    }
}
