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
use nalgebra::{DMatrix, DVector, Matrix3, Matrix5x6, Matrix6, Matrix6x5, SMatrix, Vector3};

use anatomy::actuator::COUNT;
use anatomy::equilibrium::Problem;
use anatomy::lower_neck::roi_output;
use anatomy::pose::{angle_rate_map, angular_velocity_map, compose, rotation_from_angles, skew};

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
        self.equilibrium_with_jacobians_from(cfg, couch, pistons, None)
    }

    /// [`Patient::equilibrium_with_jacobians`] with the search started at `start` (falling
    /// back to the placed head if the search from `start` fails), see
    /// [`controller::NominalModel::equilibrium_near`].
    pub fn equilibrium_with_jacobians_from(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        pistons: &Pistons,
        start: Option<&Joints>,
    ) -> Result<Equilibrium, PatientError> {
        let zero = Vector3::zeros();
        let sol = match start {
            Some(q) => self
                .solve_from(cfg, couch, pistons, &zero, q)
                .or_else(|_| self.solve(cfg, couch, pistons, &zero))?,
            None => self.solve(cfg, couch, pistons, &zero)?,
        };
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

/// The Jacobians of the pose sum `p = p1 + p2` of Eq. (7-3) with respect to `p1` and `p2`
/// (6x6 each, pose vectors `[angles, translation]`).
///
/// With `R = R1 R2`, `t = R1 t2 + t1` and the angular velocities `w = E(a) a'` of the angle
/// rates (`E` = [`angular_velocity_map`], fixed frame): a change of `p1` turns the sum by
/// `w1` and moves its translation by `w1 x (R1 t2) + t1'`; a change of `p2` turns it by
/// `R1 w2` and moves it by `R1 t2'`. The angle rates of the sum are `E(a)^-1 w`.
pub fn pose_sum_jacobians(p1: &Pose, p2: &Pose) -> (Matrix6<f64>, Matrix6<f64>) {
    let angles = |p: &Pose| p.fixed_rows::<3>(0).into_owned();
    let sum = compose(p1, p2);
    let e_inv = angle_rate_map(&angles(&sum));
    let e1 = angular_velocity_map(&angles(p1));
    let e2 = angular_velocity_map(&angles(p2));
    let r1: Matrix3<f64> = *rotation_from_angles(&angles(p1)).matrix();
    let t2 = p2.fixed_rows::<3>(3).into_owned();
    let mut d1 = Matrix6::zeros();
    d1.fixed_view_mut::<3, 3>(0, 0).copy_from(&(e_inv * e1));
    d1.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(-skew(&(r1 * t2)) * e1));
    d1.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&Matrix3::identity());
    let mut d2 = Matrix6::zeros();
    d2.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(e_inv * r1 * e2));
    d2.fixed_view_mut::<3, 3>(3, 3).copy_from(&r1);
    (d1, d2)
}

impl NominalModel for Patient {
    fn rois(&self) -> &[Roi] {
        &self.rois
    }

    /// `C_k = dg/dx` of Eq. (7-5), differentiating the pose sum `p^c + p^b + c_i(q)` of
    /// Eq. (7-3) exactly ([`pose_sum_jacobians`], and the pose-vector Jacobian `d c_i/dq`):
    /// a couch or body rotation also moves each ROI's translation by its lever arm, which
    /// the block form `[I I J_i]` of Eq. (7-5) leaves out (the skull is ~0.18 m from the body
    /// origin). At zero couch and body pose the joint columns are the block form's up to
    /// the difference between angle rates and angular velocity of `c_i`.
    fn output_jacobian(&self, x: &State, _u: &Input) -> DMatrix<f64> {
        let q = controller::joints_of(x);
        let (pc, pb) = (controller::couch_of(x), controller::body_of(x));
        let base = compose(&pc, &pb);
        let (db_c, db_b) = pose_sum_jacobians(&pc, &pb);
        let n = self.rois.len();
        let mut c = DMatrix::from_element(6 * n, controller::STATE_DIM, f64::NAN);
        for (i, r) in self.rois.iter().enumerate() {
            let Ok(o) = roi_output(&self.model, &self.lower, &q, anatomy_roi(*r)) else {
                continue;
            };
            let (dy_b, dy_c) = pose_sum_jacobians(&base, &o.pose);
            c.view_mut((6 * i, 0), (6, 6)).copy_from(&(dy_b * db_c));
            c.view_mut((6 * i, 6), (6, 6)).copy_from(&(dy_b * db_b));
            c.view_mut((6 * i, 12), (6, 5))
                .copy_from(&(dy_c * o.pose_jacobian));
        }
        c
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

    fn equilibrium_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Equilibrium, ModelError> {
        let cfg = self.configure(body).map_err(err)?;
        self.equilibrium_with_jacobians_from(&cfg, couch, pistons, Some(start))
            .map_err(err)
    }

    fn equilibrium_point_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Joints, ModelError> {
        // Only from `start`, without the fallback to the placed head: the controller's step
        // check asks whether the head can move continuously from where it is to a stable
        // equilibrium, as the plant (the Anatomy FMU) solves from its last equilibrium.
        let cfg = self.configure(body).map_err(err)?;
        let sol = self
            .solve_from(&cfg, couch, pistons, &Vector3::zeros(), start)
            .map_err(err)?;
        let margin = sol.equilibrium.stability_margin();
        if !(margin > 0.0) {
            return Err(ModelError(format!(
                "the equilibrium reached from q = {:?} is not stable (smallest Hessian eigenvalue {margin:e})",
                start.as_slice()
            )));
        }
        Ok(sol.equilibrium.q)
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

#[cfg(test)]
mod tests {
    //! Derivatives of the nominal model against re-evaluation (central differences), with the
    //! geometric membranes (no tables: fast in debug builds).
    use super::*;
    use crate::{MembraneModel, Membranes};

    fn patient() -> Patient {
        Patient::new(
            Membranes::table_5_7(&MembraneModel::Geometric).unwrap(),
            Parameters::default(),
        )
        .unwrap()
    }

    fn off_reference(p: &Patient) -> Pistons {
        let mut u = p.reference().unwrap().input;
        for (i, d) in [0.01, -0.02, 0.015, -0.01, 0.02, -0.005, 0.01, -0.01]
            .iter()
            .enumerate()
        {
            u[i] += d;
        }
        u
    }

    #[test]
    fn equilibrium_jacobians_match_re_solving() {
        let p = patient();
        let u = off_reference(&p);
        let couch = Pose::new(0.01, -0.02, 0.015, 0.0, 0.0, 0.0);
        let body = Pose::new(0.0, 0.0, 0.01, 0.001, -0.001, 0.0);
        let eq = p.equilibrium(&couch, &body, &u).unwrap();
        let q = |c: &Pose, b: &Pose, u: &Pistons| p.equilibrium(c, b, u).unwrap().q;
        // d q / d u^m: step 1e-5 in u.
        let h = 1e-5;
        let mut worst: f64 = 0.0;
        for j in 0..COUNT {
            let (mut up, mut um) = (u, u);
            up[j] += h;
            um[j] -= h;
            let fd = (q(&couch, &body, &up) - q(&couch, &body, &um)) / (2.0 * h);
            worst = worst.max((eq.d_pistons.column(j) - fd).amax() / eq.d_pistons.amax());
        }
        eprintln!("d q/d u^m: relative deviation {worst:e}");
        assert!(worst < 1e-4, "{worst:e}");
        // d q / d u^c (rotations only act, through gravity): step 1e-5 rad.
        let mut worst: f64 = 0.0;
        for j in 0..6 {
            let (mut cp, mut cm) = (couch, couch);
            cp[j] += h;
            cm[j] -= h;
            let fd = (q(&cp, &body, &u) - q(&cm, &body, &u)) / (2.0 * h);
            worst = worst.max((eq.d_couch.column(j) - fd).amax() / eq.d_couch.amax());
        }
        eprintln!("d q/d u^c: relative deviation {worst:e}");
        assert!(worst < 1e-4, "{worst:e}");
        assert_eq!(eq.d_couch.columns(3, 3).amax(), 0.0);
    }

    #[test]
    fn output_jacobian_is_the_derivative_of_the_pose_sum() {
        // Expected: central differences (h = 1e-6) of g(x) = p^c + p^b + c_i(q) (Eq. 7-4) at
        // a state with couch, body and neck all away from zero, for the four ROIs.
        let mut p = patient();
        p.rois = vec![Roi::Body, Roi::C5, Roi::C2, Roi::Skull];
        let x = controller::state(
            &Pose::new(0.02, -0.015, 0.03, 0.004, -0.003, 0.002),
            &Pose::new(-0.01, 0.02, 0.025, 0.003, 0.002, -0.001),
            &Joints::new(0.0015, -0.001, 0.03, -0.02, 0.04),
        );
        let u = controller::input(&Pose::zeros(), &p.reference().unwrap().input);
        let c = p.output_jacobian(&x, &u);
        let h = 1e-6;
        let (mut worst, mut worst_c5): (f64, f64) = (0.0, 0.0);
        for j in 0..controller::STATE_DIM {
            let (mut xp, mut xm) = (x, x);
            xp[j] += h;
            xm[j] -= h;
            let d = c.column(j) - (p.output(&xp, &u) - p.output(&xm, &u)) / (2.0 * h);
            for i in 0..4 {
                let e = d.rows(6 * i, 6).amax();
                if i == 1 {
                    worst_c5 = worst_c5.max(e);
                } else {
                    worst = worst.max(e);
                }
            }
        }
        eprintln!(
            "output Jacobian vs central differences: body, C2, skull {worst:e}; C5 {worst_c5:e}"
        );
        // Truncation ~h^2 = 1e-12 on O(1) functions, round-off ~1e-10.
        assert!(worst < 1e-7, "{worst:e}");
        // C5's pose Jacobian is the anatomy crate's own central difference of the stitch
        // (Section 6-2-2 IK, solved iteratively): measured 8e-5, allowed 1e-3.
        assert!(worst_c5 < 1e-3, "{worst_c5:e}");
        // The block form [I I J] misses the lever arm of rotations: not within 1e-3.
        let block = controller::block_output_jacobian(&p, &x);
        assert!((&block - &c).amax() > 1e-3);
    }

    #[test]
    fn force_derivatives_match_differences() {
        let p = patient();
        let u = off_reference(&p);
        let q = Joints::new(0.0005, -0.0003, 0.004, -0.003, 0.005);
        let f = p.forces(&q, &u).unwrap();
        let h = 1e-7;
        let mut worst: f64 = 0.0;
        for j in 0..5 {
            let (mut qp, mut qm) = (q, q);
            qp[j] += h;
            qm[j] -= h;
            let fd =
                (p.forces(&qp, &u).unwrap().force - p.forces(&qm, &u).unwrap().force) / (2.0 * h);
            worst = worst.max((f.d_joints.column(j) - fd).amax() / f.d_joints.amax());
        }
        let h = 1e-5;
        for j in 0..COUNT {
            let (mut up, mut um) = (u, u);
            up[j] += h;
            um[j] -= h;
            let fd =
                (p.forces(&q, &up).unwrap().force - p.forces(&q, &um).unwrap().force) / (2.0 * h);
            worst = worst.max((f.d_pistons.column(j) - fd).amax() / f.d_pistons.amax());
        }
        eprintln!("dF/dq, dF/du: relative deviation {worst:e}");
        assert!(worst < 1e-4, "{worst:e}");
    }

    #[test]
    fn longer_neck_moves_the_skull_cranially_and_heavier_head_sinks() {
        // Expected by construction (module note of `model`): s = 1.1 moves the condyle, and
        // the rigid head with it, by 0.1 x 123.5 mm along y; a heavier head is pushed
        // further into the back membranes (q2, the AP translation, decreases).
        let p = patient();
        let u = p.reference().unwrap().input;
        let x = controller::state(&Pose::zeros(), &Pose::zeros(), &Joints::zeros());
        let inp = controller::input(&Pose::zeros(), &u);
        let y0 = p
            .output_with_parameters(&x, &inp, &p.nominal_parameters())
            .unwrap();
        let y1 = p
            .output_with_parameters(&x, &inp, &DVector::from_vec(vec![1.1, 4.36]))
            .unwrap();
        // At q = 0 the skull ROI moves by exactly (s - 1) y_condyle.
        let long = p
            .with_parameters(Parameters {
                neck_length_scale: 1.1,
                ..p.parameters
            })
            .unwrap();
        let skull = |m: &anatomy::HeadNeck| {
            m.roi_pose(&m.forward(&Joints::zeros()), anatomy::Roi::Skull)
                .unwrap()
        };
        let d = skull(&long.model) - skull(&p.model);
        assert!((d[4] - 0.1 * 0.1235).abs() < 1e-15 && d.fixed_rows::<3>(0).amax() == 0.0);
        // In equilibrium the head placement (Eq. 6-20) takes part of the shift back with the
        // rotations (there is no CC joint): the skull (first ROI, ty = row 4) still moves
        // cranially, by less than the full 12.35 mm.
        let dy = y1[4] - y0[4];
        eprintln!("skull ty shift in equilibrium for s = 1.1: {dy} m");
        assert!(dy > 0.0 && dy < 0.1 * 0.1235, "{dy}");
        let heavy = p
            .with_parameters(Parameters {
                head_mass: 5.0,
                ..p.parameters
            })
            .unwrap();
        let q0 = p.equilibrium(&Pose::zeros(), &Pose::zeros(), &u).unwrap().q;
        let q1 = heavy
            .equilibrium(&Pose::zeros(), &Pose::zeros(), &u)
            .unwrap()
            .q;
        assert!(q1[1] < q0[1], "{} {}", q1[1], q0[1]);
        let j = p
            .parameter_jacobian(&x, &inp, &p.nominal_parameters())
            .unwrap();
        assert!(j.iter().all(|v| v.is_finite()) && j.column(0).amax() > 0.0);
    }
}
