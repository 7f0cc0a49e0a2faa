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
//!   - `d q_eq / d p^b`: implicit function theorem, `-H^-1 d(grad Pi)/d p^b` at fixed `q`,
//!     the partial derivative by central differences (step 1e-6 rad / m) of the gradient
//!     through placement (to first order, by the placement's own implicit function theorem)
//!     and ray cast. The ray cast is piecewise linear over the mesh facets, so this is the
//!     derivative on the current facets.
//! * `forces_at(p^b, q, u^m)`: at the contacts of the configuration for `p^b`
//!   ([`Patient::configure`]); `forces(q, u^m)` at those of [`Patient::body_offset`].
//!   `dF/dq = k dx/dq` and the diagonal `dF/du = dF/du|_x + k dx/du`.

use controller::{
    Equilibrium, Forces, Input, Joints, ModelError, NominalModel, ParametricModel, Pistons, Pose,
    Roi, State,
};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix6, Matrix6x5};

use anatomy::lower_neck::roi_output;
use anatomy::pose::{angle_rate_map, angular_velocity_map, compose, rotation_from_angles, skew};

use crate::model::{Configuration, Parameters, Patient};
use crate::PatientError;

fn err(e: PatientError) -> ModelError {
    ModelError(e.to_string())
}

/// An angle wrapped to `(-pi, pi]` (as the placement residual of Eq. 6-20).
fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a.rem_euclid(t);
    if r > std::f64::consts::PI {
        r - t
    } else {
        r
    }
}

mod jacobians;
mod stable;

/// The head and neck meshes prepared for fast ray casting (a bounding-volume hierarchy each,
/// in the anatomy crate, which casts through it for every [`Patient::configure`]).
pub use anatomy::mesh::FastMesh;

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
        // The body in the room: couch, then the seated body (Patient::seated, a translation
        // added to p^b, so d(seat + p^b)/d p^b = I).
        let (pc, pb) = (
            controller::couch_of(x),
            self.seated(&controller::body_of(x)),
        );
        let base = compose(&pc, &pb);
        let (db_c, db_b) = pose_sum_jacobians(&pc, &pb);
        let n = self.rois.len();
        let mut c = DMatrix::from_element(6 * n, controller::STATE_DIM, f64::NAN);
        for (i, r) in self.rois.iter().enumerate() {
            let Ok(o) = roi_output(&self.model, &self.lower, &q, *r) else {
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
        let base = compose(
            &controller::couch_of(x),
            &self.seated(&controller::body_of(x)),
        );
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
                roi_output(&self.model, &self.lower, q, *r)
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

    fn equilibrium_for_correction_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Equilibrium, ModelError> {
        let cfg = self.configure(body).map_err(err)?;
        self.equilibrium_with_input_jacobians_from(&cfg, couch, pistons, Some(start))
            .map_err(err)
    }

    fn equilibrium_point_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Joints, ModelError> {
        let cfg = self.configure(body).map_err(err)?;
        self.equilibrium_point_in(&cfg, couch, pistons, start)
    }

    fn forces(&self, q: &Joints, pistons: &Pistons) -> Result<Forces, ModelError> {
        self.forces_at(&self.body_offset, q, pistons)
    }

    fn forces_at(&self, body: &Pose, q: &Joints, pistons: &Pistons) -> Result<Forces, ModelError> {
        let cfg = self.configure(body).map_err(err)?;
        self.forces_in(&cfg, q, pistons)
    }
}

/// The patient as the controller's nominal model with the configurations (placement and ray
/// cast, Section 7-5-1 steps 2a, 2b) made fast: the ray cast accelerated (the patient's
/// [`FastMesh`]) and the last few configurations remembered (the controller asks several
/// times per iteration at the same body offset). Same results as [`Patient`]'s own
/// [`NominalModel`] (tested),
/// except that the forces after a correction linearisation share its membrane law (equal
/// to the round-off of the contact solve).
#[derive(Debug, Clone)]
pub struct Nominal {
    pub patient: Patient,
    cache: std::cell::RefCell<Vec<Configuration>>,
    /// The forces at the start of the last correction linearisation (see
    /// [`NominalModel::equilibrium_for_correction_near`] below), keyed by body offset, `q` and
    /// inputs bit for bit.
    forces: std::cell::RefCell<Option<(ForcesKey, Forces)>>,
    /// The last [`NominalModel::equilibrium`] (searched from the placed head), keyed by couch
    /// pose, body offset and inputs bit for bit, if it is stable (see `equilibrium_near`).
    last: std::cell::RefCell<Option<(EquilibriumKey, Equilibrium)>>,
}

/// Couch pose, body offset and piston inputs, bit for bit.
type EquilibriumKey = [u64; 20];

fn equilibrium_key(couch: &Pose, body: &Pose, pistons: &Pistons) -> EquilibriumKey {
    bits(couch.iter().chain(body.iter()).chain(pistons.iter()))
}

/// Body offset, joints and piston inputs, bit for bit.
type ForcesKey = [u64; 19];

fn forces_key(body: &Pose, q: &Joints, pistons: &Pistons) -> ForcesKey {
    bits(body.iter().chain(q.iter()).chain(pistons.iter()))
}

/// The bits of the first `N` numbers of `all`, a key that tells numbers apart bit for bit.
fn bits<'a, const N: usize>(all: impl Iterator<Item = &'a f64>) -> [u64; N] {
    let mut k = [0; N];
    for (slot, v) in k.iter_mut().zip(all) {
        *slot = v.to_bits();
    }
    k
}

impl Nominal {
    /// Remembered configurations.
    const CACHE: usize = 4;

    pub fn new(patient: Patient) -> Self {
        Nominal {
            patient,
            cache: Default::default(),
            forces: Default::default(),
            last: Default::default(),
        }
    }

    /// The configuration for body offset `body` (remembered, or made).
    pub fn configuration(&self, body: &Pose) -> Result<Configuration, ModelError> {
        let same = |c: &Configuration| {
            c.body_offset
                .iter()
                .zip(body.iter())
                .all(|(a, b)| a.to_bits() == b.to_bits())
        };
        if let Some(c) = self.cache.borrow().iter().find(|c| same(c)) {
            return Ok(c.clone());
        }
        let c = self.patient.configure(body).map_err(err)?;
        let mut cache = self.cache.borrow_mut();
        if cache.len() == Self::CACHE {
            cache.remove(0);
        }
        cache.push(c.clone());
        Ok(c)
    }
}

/// The patient as the controller's start-up needs it ([`controller::face::start`]): its ROIs,
/// the force bounds of [`Patient::reference`] (Eq. 7-38) and the solve itself; the controller
/// then iterates on [`Nominal`].
impl controller::face::StartModel for Patient {
    type Iterated = Nominal;
    type Error = PatientError;
    fn set_rois(&mut self, rois: Vec<Roi>) {
        self.rois = rois;
    }
    fn set_force_bounds(&mut self, f_min: f64, f_max: f64) {
        self.f_min = f_min;
        self.f_max = f_max;
    }
    fn reference_input(&self) -> Result<controller::face::ReferenceInput, PatientError> {
        let r = self.reference()?;
        Ok(controller::face::ReferenceInput {
            input: r.input,
            q: r.q,
            forces: r.forces,
            residual: r.residual,
        })
    }
    fn iterated(self) -> Nominal {
        Nominal::new(self)
    }
}

impl NominalModel for Nominal {
    fn rois(&self) -> &[Roi] {
        self.patient.rois()
    }
    fn output(&self, x: &State, u: &Input) -> DVector<f64> {
        self.patient.output(x, u)
    }
    fn output_jacobian(&self, x: &State, u: &Input) -> DMatrix<f64> {
        self.patient.output_jacobian(x, u)
    }
    fn kinematic_jacobians(&self, q: &Joints) -> Vec<Matrix6x5<f64>> {
        self.patient.kinematic_jacobians(q)
    }
    fn equilibrium(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
    ) -> Result<Equilibrium, ModelError> {
        let cfg = self.configuration(body)?;
        let law = self.patient.law(pistons).map_err(err)?;
        let sol = self
            .patient
            .solve_with(&cfg, couch, &law, &cfg.placed)
            .map_err(err)?;
        let eq = self
            .patient
            .jacobians_at(&cfg, couch, &law, &sol, true)
            .map_err(err)?;
        let stable = sol.equilibrium.stability_margin() > 0.0;
        *self.last.borrow_mut() =
            stable.then(|| (equilibrium_key(couch, body, pistons), eq.clone()));
        Ok(eq)
    }
    /// Searched from a `start` that is the remembered stable equilibrium at the same
    /// arguments (the controller's first prediction after `Controller::new`, from the
    /// equilibrium it started at): the remembered result, which the search would return
    /// again (it starts converged, and the Jacobians are the same ones) up to the round-off
    /// of the membrane law's contact solves.
    fn equilibrium_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Equilibrium, ModelError> {
        if let Some((k, eq)) = self.last.borrow().as_ref() {
            let same_start =
                eq.q.iter()
                    .zip(start.iter())
                    .all(|(a, b)| a.to_bits() == b.to_bits());
            if same_start && *k == equilibrium_key(couch, body, pistons) {
                return Ok(eq.clone());
            }
        }
        let cfg = self.configuration(body)?;
        self.patient
            .equilibrium_with_jacobians_from(&cfg, couch, pistons, Some(start))
            .map_err(err)
    }
    fn equilibrium_for_correction_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Equilibrium, ModelError> {
        // The controller asks next for the forces at `start` with the same body offset and
        // inputs (`forces_at`, for N_k and F): they are made here with the same membrane law
        // (free inflations at u and u +- 1e-6 and contact states shared; the same forces to the
        // round-off of the contact solve) and remembered.
        let cfg = self.configuration(body)?;
        let law = self.patient.law(pistons).map_err(err)?;
        let eq = self
            .patient
            .jacobians_with(&cfg, couch, &law, Some(start), false)
            .map_err(err)?;
        *self.forces.borrow_mut() = self
            .patient
            .forces_with(&cfg, &law, start)
            .ok()
            .map(|f| (forces_key(body, start, pistons), f));
        Ok(eq)
    }
    fn equilibrium_point_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Joints, ModelError> {
        let cfg = self.configuration(body)?;
        self.patient
            .equilibrium_point_in(&cfg, couch, pistons, start)
    }
    fn forces(&self, q: &Joints, pistons: &Pistons) -> Result<Forces, ModelError> {
        self.forces_at(&self.patient.body_offset, q, pistons)
    }
    fn forces_at(&self, body: &Pose, q: &Joints, pistons: &Pistons) -> Result<Forces, ModelError> {
        if let Some((k, f)) = self.forces.borrow().as_ref() {
            if *k == forces_key(body, q, pistons) {
                return Ok(f.clone());
            }
        }
        let cfg = self.configuration(body)?;
        self.patient.forces_in(&cfg, q, pistons)
    }
}

impl ParametricModel for Nominal {
    fn parameter_names(&self) -> Vec<String> {
        self.patient.parameter_names()
    }
    fn nominal_parameters(&self) -> DVector<f64> {
        self.patient.nominal_parameters()
    }
    fn output_with_parameters(
        &self,
        x: &State,
        u: &Input,
        theta: &DVector<f64>,
    ) -> Result<DVector<f64>, ModelError> {
        self.patient.output_with_parameters(x, u, theta)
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
        // The stable equilibrium from x's q (the equilibrium the head is in, see
        // `equilibrium_near`), else from the placed head (`Patient::stable_solution`): the
        // refit must not explain the registration by a saddle of the potential.
        let (couch, pistons) = (controller::couch_command_of(u), controller::pistons_of(u));
        let sol = p
            .stable_solution(&cfg, &couch, &pistons, &controller::joints_of(x))
            .map_err(err)?;
        let xe = controller::state(&controller::couch_of(x), &body, &sol.equilibrium.q);
        Ok(p.output(&xe, u))
    }
}

#[cfg(test)]
mod tests;
