//! Derivatives of the equilibrium with respect to the inputs (implicit function theorem):
//! the mixed Hessian `d2 Pi / dq du`, `d q_eq / d u` (Eq. 7-18), the force sensitivity `N`
//! (Eq. 7-27), and the response of the equilibrium to an applied moment (Table 7-4).

use super::{Equilibrium, EquilibriumError, InputSensitivity, Loads, Problem, Settings};
use crate::actuator::{Actuator, ActuatorLaw, COUNT};
use crate::neck::Coordinates;
use nalgebra::{SMatrix, Vector3};

impl<'a, L: ActuatorLaw> Problem<'a, L> {
    /// `d2 Pi / dq du` (Eq. 6-25), column `i` for actuator `i`:
    /// `(dF/du + k dx/du) dx/dq + F d(dx/dq)/du`, with `x(q, delta(u), kappa(u))`:
    /// `dx/du = (n . r_0) delta' + (dx/dkappa) kappa'` and
    /// `d(dx/dq)/du = -J^T (I - n n^T) (w kappa' - kappa r_0 delta') / |kappa w + r_0|`
    /// ([`crate::actuator::Compression::input_derivatives`]; finite for a flat membrane,
    /// where `R0' = -kappa'/kappa^2` is not).
    pub fn mixed_hessian(&self, q: &Coordinates) -> InputSensitivity {
        let s = self.model.forward(q);
        let mut b = InputSensitivity::zeros();
        for (i, a) in Actuator::ALL.into_iter().enumerate() {
            let c = self.normal(&s, i);
            let sens = self.law.input_sensitivity(a, c.compression);
            let f = self.law.force(a, c.compression);
            let k = self.law.stiffness(a, c.compression);
            // The tangential coefficients are fixed within a solve (crate::contact::stuck),
            // so the contact's tangential term does not depend on u here.
            let (dx_du, dgrad_du) = self.contact.normal_input_derivatives(&c, &sens);
            let col = (sens.force + k * dx_du) * c.gradient + f * dgrad_du;
            b.set_column(i, &col);
        }
        b
    }

    /// `d q_eq / d u = -(d2Pi/dq2)^-1 d2Pi/dqdu` (implicit function theorem; Eq. 7-18).
    pub fn input_sensitivity(
        &self,
        eq: &Equilibrium,
    ) -> Result<InputSensitivity, EquilibriumError> {
        let b = self.mixed_hessian(&eq.q);
        let lu = eq.hessian.lu();
        lu.solve(&(-b)).ok_or(EquilibriumError::Singular)
    }

    /// `N = dF/dq dq_eq/du + dF/du` (Eq. 7-27): how the actuator forces change with the inputs
    /// once the head has settled.
    pub fn force_sensitivity(
        &self,
        eq: &Equilibrium,
        dq_du: &InputSensitivity,
    ) -> SMatrix<f64, COUNT, COUNT> {
        let s = self.model.forward(&eq.q);
        let mut n = SMatrix::<f64, COUNT, COUNT>::zeros();
        for (i, a) in Actuator::ALL.into_iter().enumerate() {
            let c = self.normal(&s, i);
            let sens = self.law.input_sensitivity(a, c.compression);
            let k = self.law.stiffness(a, c.compression);
            let (dx_du, _) = self.contact.normal_input_derivatives(&c, &sens);
            let row = k * c.gradient.transpose() * dq_du;
            n.set_row(i, &row);
            n[(i, i)] += sens.force + k * dx_du;
        }
        n
    }

    /// Fixation (Section 7-5-3, Table 7-4): the equilibrium with `moment` added to the loads,
    /// started from `eq0` (the equilibrium without it), and the change of the skull's pose
    /// vector (component-wise difference of Eq. 6-8 vectors, the 1D errors of Table 7-4).
    pub fn fixation_response(
        &self,
        eq0: &Equilibrium,
        moment: &Vector3<f64>,
        settings: &Settings,
    ) -> Result<(Equilibrium, crate::pose::Pose), EquilibriumError> {
        let loaded = Problem {
            model: self.model,
            actuators: self.actuators,
            law: self.law,
            loads: Loads {
                moment: self.loads.moment + moment,
                ..self.loads
            },
            contact: self.contact,
        };
        let eq = loaded.solve(&eq0.q, settings)?;
        let skull = |q: &Coordinates| {
            self.model
                .roi_pose(&self.model.forward(q), crate::neck::Roi::Skull)
                .expect("skull is on the chain")
        };
        let dy = skull(&eq.q) - skull(&eq0.q);
        Ok((eq, dy))
    }
}
