//! The patient as the controller's nominal model (Eq. 7-4) and its parametric form (Section 7-4).
//!
//! * `output`: `y_i = p^c + p^b + c_i(q)` with the pose sum of Eq. (7-3).
//! * `equilibrium(u^c, p^b, u^m)`: [`Patient::configure`] for `p^b` (placement + ray cast),
//!   then the coupled equilibrium. Jacobians:
//!   - `d q_eq / d u^m`: implicit function theorem, `-H^-1 d2Pi/dq du` (Eq. 7-18), from the
//!     anatomy's analytic mixed Hessian with the membranes' `u`-derivatives;
//!   - `d q_eq / d u^c`: the couch rotation turns gravity (Eq. 6-26):
//!     `H^-1 J_cog^T d f_g'/d u^c`, with `d f_g'/d u^c` by central differences of the rotation
//!     (step 1e-7 rad); the couch translation does not act;
//!   - `d q_eq / d p^b`: central differences (step 1e-6 rad / m) of the whole pipeline
//!     (placement, ray cast, equilibrium). The ray cast is piecewise linear over the mesh
//!     facets, so this is the derivative on the current facets.
//! * `forces(q, u^m)`: at the contacts of [`Patient::body_offset`] (the trait passes no body
//!   offset); `dF/dq = k dx/dq` and the diagonal `dF/du = dF/du|_x + k dx/du`.

use controller::{
    Equilibrium, Forces, Input, Joints, ModelError, NominalModel, ParametricModel, Pistons, Pose,
    Roi, State,
};
use nalgebra::{DVector, Matrix5x6, Matrix6x5, SMatrix, Vector3};

use anatomy::actuator::COUNT;
use anatomy::equilibrium::Problem;
use anatomy::lower_neck::roi_output;
use anatomy::pose::compose;

use crate::model::{anatomy_roi, forces_at, Configuration, Parameters, Patient};
use crate::PatientError;

fn err(e: PatientError) -> ModelError {
    ModelError(e.to_string())
}

impl Patient {
    /// The ROI poses `c_i(q)` (body frame) in the order of [`Patient::rois`].
    pub fn roi_poses(&self, q: &Joints) -> Result<Vec<Pose>, PatientError> {
        self.rois
            .iter()
            .map(|r| Ok(roi_output(&self.model, &self.lower, q, anatomy_roi(*r))?.pose))
            .collect()
    }

    /// The equilibrium and its Jacobians for a configuration already made (see the module
    /// note); `start` is the first guess of `q`.
    pub fn equilibrium_with_jacobians(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        pistons: &Pistons,
    ) -> Result<Equilibrium, PatientError> {
        let zero = Vector3::zeros();
        let sol = self.solve(cfg, couch, pistons, &zero)?;
        let eq = &sol.equilibrium;
        let law = self.law(pistons)?;
        let p = Problem {
            model: &self.model,
            actuators: &cfg.geometry,
            law: &law,
            loads: sol.loads,
        };
        let d_pistons = p.input_sensitivity(eq)?;
        let h_lu = eq.hessian.lu();
        let s = self.model.forward(&eq.q);
        let jc = s.jacobian(
            anatomy::neck::Link::Skull.index(),
            &self.model.cog_reference(),
        );
        let jt = jc.fixed_rows::<3>(3).transpose();
        let mut d_couch = Matrix5x6::zeros();
        let h = 1e-7;
        for j in 0..3 {
            let (mut cp, mut cm) = (*couch, *couch);
            cp[j] += h;
            cm[j] -= h;
            let dg = (self.loads(&cp, &cfg.body_offset, &zero).gravity
                - self.loads(&cm, &cfg.body_offset, &zero).gravity)
                / (2.0 * h);
            let col = h_lu
                .solve(&(jt * dg))
                .ok_or(anatomy::equilibrium::EquilibriumError::Singular)?;
            d_couch.set_column(j, &col);
        }
        let mut d_body = Matrix5x6::zeros();
        let hb = 1e-6;
        for j in 0..6 {
            let (mut bp, mut bm) = (cfg.body_offset, cfg.body_offset);
            bp[j] += hb;
            bm[j] -= hb;
            let qp = self
                .solve_from(&self.configure(&bp)?, couch, pistons, &zero, &eq.q)?
                .equilibrium
                .q;
            let qm = self
                .solve_from(&self.configure(&bm)?, couch, pistons, &zero, &eq.q)?
                .equilibrium
                .q;
            d_body.set_column(j, &((qp - qm) / (2.0 * hb)));
        }
        Ok(Equilibrium {
            q: eq.q,
            d_couch,
            d_body,
            d_pistons,
        })
    }
}

impl NominalModel for Patient {
    fn rois(&self) -> &[Roi] {
        &self.rois
    }

    fn output(&self, x: &State, _u: &Input) -> DVector<f64> {
        let q = controller::joints_of(x);
        let base = compose(&controller::couch_of(x), &controller::body_of(x));
        let mut y = DVector::from_element(6 * self.rois.len(), f64::NAN);
        if let Ok(poses) = self.roi_poses(&q) {
            for (i, c) in poses.iter().enumerate() {
                y.rows_mut(6 * i, 6).copy_from(&compose(&base, c));
            }
        }
        y
    }

    fn kinematic_jacobians(&self, q: &Joints) -> Vec<Matrix6x5<f64>> {
        self.rois
            .iter()
            .map(|r| {
                roi_output(&self.model, &self.lower, q, anatomy_roi(*r))
                    .map(|o| o.jacobian)
                    .unwrap_or_else(|_| Matrix6x5::from_element(f64::NAN))
            })
            .collect()
    }

    fn equilibrium(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
    ) -> Result<Equilibrium, ModelError> {
        let cfg = self.configure(body).map_err(err)?;
        self.equilibrium_with_jacobians(&cfg, couch, pistons)
            .map_err(err)
    }

    fn forces(&self, q: &Joints, pistons: &Pistons) -> Result<Forces, ModelError> {
        let cfg = self.configure(&self.body_offset).map_err(err)?;
        let law = self.law(pistons).map_err(err)?;
        let (force, d_joints, du) = forces_at(&self.model, &cfg, &law, q);
        if !force.iter().all(|f| f.is_finite()) {
            return Err(ModelError(format!(
                "actuator forces are not finite at q = {:?} (compression beyond the membrane's range)",
                q.as_slice()
            )));
        }
        Ok(Forces {
            force,
            d_joints,
            d_pistons: SMatrix::<f64, COUNT, COUNT>::from_diagonal(&du),
        })
    }
}

impl ParametricModel for Patient {
    fn parameter_names(&self) -> Vec<String> {
        vec!["neck_length_scale [-]".into(), "head_mass [kg]".into()]
    }

    fn nominal_parameters(&self) -> DVector<f64> {
        DVector::from_vec(vec![
            self.parameters.neck_length_scale,
            self.parameters.head_mass,
        ])
    }

    fn output_with_parameters(
        &self,
        x: &State,
        u: &Input,
        theta: &DVector<f64>,
    ) -> Result<DVector<f64>, ModelError> {
        if theta.len() != 2 {
            return Err(ModelError(format!(
                "expected 2 parameters (neck_length_scale, head_mass), got {}",
                theta.len()
            )));
        }
        let p = self
            .with_parameters(Parameters {
                neck_length_scale: theta[0],
                head_mass: theta[1],
                ..self.parameters
            })
            .map_err(err)?;
        let body = controller::body_of(x);
        let cfg = p.configure(&body).map_err(err)?;
        let sol = p
            .solve(
                &cfg,
                &controller::couch_command_of(u),
                &controller::pistons_of(u),
                &Vector3::zeros(),
            )
            .map_err(err)?;
        let xe = controller::state(&controller::couch_of(x), &body, &sol.equilibrium.q);
        Ok(p.output(&xe, u))
    }
}
