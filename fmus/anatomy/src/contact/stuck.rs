//! The stuck contact patch (no-slip), as the physical membrane model of Sec. 5-5-3 assumes: the
//! patch sticks to the head point it touched; normal compression along the axis (Eq. 6-33's
//! on-axis form), tangential force `-k_t s` up to Coulomb's `mu F_n`, the slid part eliminated
//! by a return mapping ([`StuckPatch::slid_anchors`]) so the energy is a Huber function of the
//! slip. Coefficients are fixed within a solve ([`StuckPatch::with_coefficients`]). Derivation:
//! `docs/contact.md` (the contact law in the equilibrium).

use super::{ContactKind, ContactLaw, Tangential};
use crate::actuator::{
    compression, compression_gradient, ActuatorGeometry, Compression, InputSensitivity,
    PerActuator, COUNT,
};
use crate::chain::ChainState;
use nalgebra::{Matrix3, Matrix5, Vector3, Vector5};
use serde::{Deserialize, Serialize};

/// Default Coulomb friction coefficient of skin on the membrane: 0.5 (in-vivo friction of
/// silicone on skin 0.61 +- 0.21, all materials 0.46 +- 0.15; dry skin about 0.5; the
/// decision of `docs/contact.md`).
pub const DEFAULT_FRICTION: f64 = 0.5;

/// The stuck patches of the eight actuators during one solve: anchors, tangential stiffnesses
/// and Coulomb bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StuckPatch {
    /// Anchor `p*` of each patch, body frame, m.
    pub anchors: [Vector3<f64>; COUNT],
    /// Tangential stiffness `k_t` of each patch, N/m.
    pub stiffness: PerActuator,
    /// Coulomb bound `c = mu F_n` of each patch, N.
    pub bound: PerActuator,
}

impl StuckPatch {
    /// Patches anchored at `anchors` with no stiffness yet (frictionless until
    /// [`StuckPatch::with_coefficients`]).
    pub fn at(anchors: [Vector3<f64>; COUNT]) -> Self {
        StuckPatch {
            anchors,
            stiffness: PerActuator::zeros(),
            bound: PerActuator::zeros(),
        }
    }

    /// The patches with stiffnesses `k_t` and Coulomb bounds `c = mu F_n` (`friction` = mu).
    pub fn with_coefficients(
        mut self,
        stiffness: &PerActuator,
        normal_force: &PerActuator,
        friction: f64,
    ) -> Self {
        self.stiffness = stiffness.map(|k| k.max(0.0));
        self.bound = normal_force.map(|f| friction * f.max(0.0));
        self
    }

    /// The anchors after the return mapping at the contact points `contacts` (body frame) of a
    /// solution: where a patch would carry more than its bound it slides, towards the contact,
    /// until its elastic slip is `c / k_t`; a patch without force follows the contact.
    pub fn slid_anchors(
        &self,
        geometry: &[ActuatorGeometry; COUNT],
        contacts: &[Vector3<f64>; COUNT],
    ) -> [Vector3<f64>; COUNT] {
        std::array::from_fn(|i| {
            let r = geometry[i].axis;
            let d = contacts[i] - self.anchors[i];
            let s = d - r * r.dot(&d);
            let (k, c) = (self.stiffness[i], self.bound[i]);
            let n = s.norm();
            if k <= 0.0 || c <= 0.0 {
                self.anchors[i] + s
            } else if k * n > c {
                self.anchors[i] + s * (1.0 - c / (k * n))
            } else {
                self.anchors[i]
            }
        })
    }
}

/// Huber energy of the slip `s` (in the plane across `r`) with stiffness `k > 0` and bound
/// `c > 0`: energy, gradient in `s` and Hessian in `s` (see the module note).
fn huber(
    s: &Vector3<f64>,
    r: &Vector3<f64>,
    k: f64,
    c: f64,
) -> (f64, Vector3<f64>, Matrix3<f64>, bool) {
    let plane = Matrix3::identity() - r * r.transpose();
    let n = s.norm();
    if k * n <= c {
        (0.5 * k * n * n, k * s, k * plane, false)
    } else {
        let e = s / n;
        (
            c * n - c * c / (2.0 * k),
            c * e,
            (c / n) * (plane - e * e.transpose()),
            true,
        )
    }
}

impl ContactLaw for StuckPatch {
    fn kind(&self) -> ContactKind {
        ContactKind::Stuck
    }

    fn normal(
        &self,
        state: &ChainState<5>,
        g: &ActuatorGeometry,
        free_deflection: f64,
        _sphere_curvature: f64,
    ) -> Compression {
        // The axial compression: Eq. (6-32) at kappa = 0 is x = delta - (p - p_mu) . r (6-33).
        compression(state, g, free_deflection, 0.0)
    }

    fn normal_gradient(
        &self,
        state: &ChainState<5>,
        g: &ActuatorGeometry,
        free_deflection: f64,
        _sphere_curvature: f64,
    ) -> (f64, Vector5<f64>) {
        compression_gradient(state, g, free_deflection, 0.0)
    }

    fn normal_input_derivatives(
        &self,
        c: &Compression,
        sens: &InputSensitivity,
    ) -> (f64, Vector5<f64>) {
        // x depends on the input through delta alone.
        c.input_derivatives(sens.free_deflection, 0.0)
    }

    fn tangential(
        &self,
        i: usize,
        state: &ChainState<5>,
        g: &ActuatorGeometry,
        c: &Compression,
    ) -> Option<Tangential> {
        let (k, bound) = (self.stiffness[i], self.bound[i]);
        if k <= 0.0 || bound <= 0.0 {
            return None;
        }
        let r = g.axis;
        let d = c.contact - self.anchors[i];
        let s = d - r * r.dot(&d);
        let (energy, gs, hs, sliding) = huber(&s, &r, k, bound);
        // ds/dq = (I - r r^T) J and gs lies in the plane, so d psi/dq = J^T gs;
        // d2 psi/dq2 = J^T Hs J + sum_c gs_c d2 p_c / dq2.
        let j = &c.contact_jacobian;
        let j6 = state.jacobian_at(g.link.index(), &c.contact);
        let gradient = j.transpose() * gs;
        let hessian: Matrix5<f64> =
            j.transpose() * hs * j + state.contracted_position_hessian(&j6, &gs);
        Some(Tangential {
            energy,
            gradient,
            hessian,
            force: -gs,
            sliding,
        })
    }

    fn has_tangential(&self) -> bool {
        true
    }
}
