//! The patient: anatomy + membranes, configured for a body offset, and its coupled equilibrium.
//!
//! # Data flow (Section 7-5-1)
//! body offset `p^b` -> [`Patient::configure`]: the head placed by inverse kinematics
//! (Eq. 6-20, step 2a) and the contacts found by ray casting the actuator axes onto the head
//! and neck mesh (step 2b) -> [`Patient::solve`] at couch pose `p^c` and inputs `u^m`: the
//! minimum of the total potential (Eq. 6-24) with gravity rotated into the body frame
//! (Eq. 6-26) and the membranes as closed-volume springs -> [`Solution`].
//!
//! # Gravity with couch and body rotated (Eq. 6-26)
//! The body lies on the couch, so its orientation in the room is `R = R_c R_b` (the pose sum of
//! Eq. 7-3). Gravity `[0 0 -m g]` (Eq. 6-36, room frame = body frame at zero pose) in the body
//! frame is `R^T f_g`. The device rides on the couch, so the couch pose moves the actuators
//! with the body; only the body offset changes the contacts.
//!
//! # Patient parameters (Section 7-4, Eq. 7-40)
//! * Neck length scale `s`: the neck from T1 to the occipital condyle is stretched by `s`
//!   along the CC axis (the C3-C2 and C1-skull rotation points and the neck mesh scale with
//!   `s`); the head is rigid and moves with the condyle (CoG, skull ROI, head mesh shifted by
//!   `(s - 1) y_condyle`). The thesis' neck length (C7 to CoG, 0.194 m, Eq. 7-40) then grows by
//!   `(s - 1) 123.5 mm`. The C2 ROI frame and the lower neck (C5) keep their nominal places
//!   (the anatomy library fixes them).
//! * Head mass `m` (gravity, Eq. 6-36).
//! * Joint stiffness `diag(K)` (Eq. 6-28).
//!
//! The device (actuator layout, its centre used as the placement target) does not change
//! with the patient.
//!
//! # The reference input, Eq. (7-38)
//! See [`Patient::reference`].

use anatomy::actuator::{
    compression, thesis_layout, Actuator as Slot, ActuatorGeometry, ActuatorLaw, PerActuator,
    Placement, COUNT, SIDE_PRELOAD,
};
use anatomy::chain::Twist;
use anatomy::equilibrium::{Equilibrium, Loads, Problem, Settings};
use anatomy::lower_neck::LowerNeck;
use anatomy::mesh::{contacts, geometry, Contact, HeadNeckMesh};
use anatomy::neck::{thesis_stiffness, C1_SKULL_POINT, C3_C2_POINT, COG_OFFSET, HEAD_MASS};
use anatomy::placement::{device_centre, place_head, PlacementSettings};
use anatomy::pose::{compose, rotation_from_angles};
use anatomy::{Coordinates, HeadNeck, Pose};
use nalgebra::{Matrix5, SMatrix, Vector3, Vector5};

use crate::law::{MembraneLaw, Membranes};
use crate::PatientError;

/// Gap between each base plate and the head surface along its axis at the reference
/// configuration, 10 mm: the middle of the 5-15 mm working gaps of the Table 5-7 designs
/// (Section 5-4). The Table 5-7 membranes reach at most about 25 mm of free deflection at
/// `u = 1`, so the anatomy's nominal 25 mm stand-off from the Table 5-2 points (plus the
/// distance from those points to the generated mesh) would leave them without contact.
pub const BASE_GAP: f64 = 0.010;

/// The device fitted to the median patient (Section 5-2 layout, Table 5-2 axes): each
/// actuator's axis is ray cast onto the nominal head and neck at rest (no body offset,
/// `q = 0`), and its base plate put `gap` behind the hit point along the axis. `point` becomes
/// the hit point. The device does not change with the patient parameters.
pub fn fitted_layout(gap: f64) -> Result<[Placement; COUNT], PatientError> {
    let model = HeadNeck::thesis();
    let mesh = HeadNeckMesh::thesis();
    let mut layout = thesis_layout();
    let c = contacts(
        &model,
        &mesh,
        &layout,
        &Pose::zeros(),
        &Coordinates::zeros(),
    )?;
    for (pl, ct) in layout.iter_mut().zip(c.iter()) {
        pl.point = ct.point;
        pl.base = ct.point - gap * pl.axis;
        pl.link = ct.geometry.link;
    }
    Ok(layout)
}

/// The thesis' neck length, C7 to the head's CoG, 0.194 m (Eq. 7-40).
pub const NECK_LENGTH: f64 = 0.194;

/// Patient parameters (Section 7-4).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Parameters {
    /// Neck length scale `s` (1 = the thesis' median male).
    pub neck_length_scale: f64,
    /// Head mass, kg (4.36 kg, Table 6-1).
    pub head_mass: f64,
    /// `diag(K)` (Eq. 6-28): N/m, N/m, N m/rad x3.
    pub stiffness: Vector5<f64>,
}

impl Default for Parameters {
    fn default() -> Self {
        Parameters {
            neck_length_scale: 1.0,
            head_mass: HEAD_MASS,
            stiffness: thesis_stiffness(),
        }
    }
}

impl Parameters {
    /// Check the parameters; the error names the one at fault.
    pub fn validate(&self) -> Result<(), PatientError> {
        let bad = |name, value: f64, ok: bool, reason| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(PatientError::Invalid {
                    name,
                    value,
                    reason,
                })
            }
        };
        bad(
            "neck_length_scale",
            self.neck_length_scale,
            self.neck_length_scale > 0.5 && self.neck_length_scale < 1.5,
            "must be finite and in (0.5, 1.5)",
        )?;
        bad(
            "head_mass",
            self.head_mass,
            self.head_mass > 0.0,
            "must be finite and positive",
        )?;
        for k in self.stiffness.iter() {
            bad(
                "joint stiffness",
                *k,
                *k > 0.0,
                "must be finite and positive",
            )?;
        }
        Ok(())
    }

    /// The neck length C7 to CoG that this scale gives (see the module note), m.
    pub fn neck_length(&self) -> f64 {
        NECK_LENGTH + (self.neck_length_scale - 1.0) * C1_SKULL_POINT.y
    }

    /// The head-neck chain with these parameters.
    pub fn head_neck(&self) -> HeadNeck {
        let s = self.neck_length_scale;
        let mut m = HeadNeck::thesis();
        m.chain.twists[2] = Twist::revolute(Vector3::z(), s * C3_C2_POINT);
        let condyle = Vector3::new(0.0, s * C1_SKULL_POINT.y, C1_SKULL_POINT.z);
        m.chain.twists[4] = Twist::revolute(Vector3::x(), condyle);
        // cog_reference() = C1_SKULL_POINT + cog_offset: put the CoG rigidly above the moved
        // condyle.
        m.cog_offset = COG_OFFSET + (condyle - C1_SKULL_POINT);
        m.head_mass = self.head_mass;
        m.stiffness = self.stiffness;
        m
    }

    /// The head-neck mesh with these parameters: head shifted with the condyle, neck stretched.
    pub fn mesh(&self) -> HeadNeckMesh {
        let s = self.neck_length_scale;
        let mut mesh = HeadNeckMesh::thesis();
        let shift = (s - 1.0) * C1_SKULL_POINT.y;
        for v in &mut mesh.head.vertices {
            v.y += shift;
        }
        for v in &mut mesh.neck.vertices {
            v.y *= s;
        }
        mesh
    }
}

/// The patient placed in the device for one body offset (Section 7-5-1 step 2).
#[derive(Debug, Clone, PartialEq)]
pub struct Configuration {
    /// Body offset `p^b` (the body's pose in the device frame).
    pub body_offset: Pose,
    /// Joint coordinates of the placed head (Eq. 6-20).
    pub placed: Coordinates,
    /// Ray-cast contacts at the placed head.
    pub contacts: [Contact; COUNT],
    /// Actuator geometry in the body frame for the equilibrium.
    pub geometry: [ActuatorGeometry; COUNT],
}

impl Configuration {
    /// Stroke of each actuator at the placed head (Fig. 6-4), m.
    pub fn strokes(&self) -> PerActuator {
        PerActuator::from_fn(|i, _| self.contacts[i].stroke)
    }
}

/// A solved equilibrium with the loads it was solved for.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    pub equilibrium: Equilibrium,
    pub loads: Loads,
}

/// The reference configuration and its equilibrium input (Eq. 7-38).
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    pub configuration: Configuration,
    /// The reference joint coordinates `q0` (the placed head).
    pub q: Coordinates,
    /// `u0^m`.
    pub input: PerActuator,
    /// Forces at `(q0, u0)`, N.
    pub forces: PerActuator,
    /// `||grad Pi(q0, u0)||_inf` after the polish (N, N m).
    pub residual: f64,
    /// KKT multipliers of the equilibrium constraint `grad Pi = 0` (Eq. 7-38, in `u` space).
    pub lambda: Vector5<f64>,
    /// KKT multipliers of `F_i >= F_min` (zero for inactive constraints); all `>= 0` at a KKT
    /// point.
    pub mu: PerActuator,
    /// Norm of the stationarity residual `2u - B^T lambda - sum mu_i dF_i/du` of the KKT
    /// conditions.
    pub stationarity: f64,
}

/// The monolithic patient model.
#[derive(Debug, Clone)]
pub struct Patient {
    pub parameters: Parameters,
    pub model: HeadNeck,
    pub mesh: HeadNeckMesh,
    pub lower: LowerNeck,
    /// Actuator layout in the device frame (Table 5-2).
    pub layout: [Placement; COUNT],
    pub membranes: Membranes,
    /// Measured ROIs, in output order (Section 7-5-2).
    pub rois: Vec<controller::Roi>,
    /// The placement target: the skull's pose at the device centre (nominal patient).
    pub device_centre: Pose,
    /// Body offset whose contacts [`controller::NominalModel::forces`] uses (it gets no body
    /// offset of its own).
    pub body_offset: Pose,
    pub settings: Settings,
    pub placement: PlacementSettings,
    /// Minimum clamping force `F_min` of Eq. (7-38), 15 N (Section 5-4-2).
    pub min_force: f64,
}

impl Patient {
    /// The patient with `parameters` in the device with `membranes`; ROIs skull, C2, body
    /// (Section 7-5-2's default set).
    pub fn new(membranes: Membranes, parameters: Parameters) -> Result<Self, PatientError> {
        parameters.validate()?;
        Ok(Patient {
            parameters,
            model: parameters.head_neck(),
            mesh: parameters.mesh(),
            lower: LowerNeck::thesis(),
            layout: fitted_layout(BASE_GAP)?,
            membranes,
            rois: vec![
                controller::Roi::Skull,
                controller::Roi::C2,
                controller::Roi::Body,
            ],
            device_centre: device_centre(&HeadNeck::thesis()),
            body_offset: Pose::zeros(),
            settings: Settings::default(),
            placement: PlacementSettings::default(),
            min_force: SIDE_PRELOAD,
        })
    }

    /// The same patient with other parameters.
    pub fn with_parameters(&self, parameters: Parameters) -> Result<Self, PatientError> {
        parameters.validate()?;
        let mut p = self.clone();
        p.parameters = parameters;
        p.model = parameters.head_neck();
        p.mesh = parameters.mesh();
        Ok(p)
    }

    /// Place the head for a body offset and find the contacts (Section 7-5-1 steps 2a, 2b).
    pub fn configure(&self, body_offset: &Pose) -> Result<Configuration, PatientError> {
        let placed = place_head(
            &self.model,
            &self.device_centre,
            body_offset,
            &Coordinates::zeros(),
            &self.placement,
        )?;
        let c = contacts(
            &self.model,
            &self.mesh,
            &self.layout,
            body_offset,
            &placed.q,
        )?;
        for (i, ct) in c.iter().enumerate() {
            if ct.stroke.is_nan() || ct.stroke <= 0.0 {
                return Err(anatomy::equilibrium::EquilibriumError::InfeasibleContact {
                    actuator: Slot::ALL[i].name(),
                    depth: -ct.stroke,
                }
                .into());
            }
        }
        Ok(Configuration {
            body_offset: *body_offset,
            placed: placed.q,
            geometry: geometry(&c),
            contacts: c,
        })
    }

    /// Gravity in the body frame for couch pose `couch` and body offset `body` (Eq. 6-26).
    pub fn loads(&self, couch: &Pose, body: &Pose, moment: &Vector3<f64>) -> Loads {
        let total = compose(couch, body);
        let r = rotation_from_angles(&Vector3::new(total[0], total[1], total[2]));
        Loads {
            moment: *moment,
            ..Loads::rotated(&self.model, &r.inverse())
        }
    }

    /// The law of the membranes at inputs `u` (each in `[0, 1]`).
    pub fn law(&self, u: &PerActuator) -> Result<MembraneLaw<'_>, PatientError> {
        for (i, v) in u.iter().enumerate() {
            if !(0.0..=1.0).contains(v) {
                return Err(PatientError::Invalid {
                    name: Slot::ALL[i].name(),
                    value: *v,
                    reason: "piston input must be in [0, 1]",
                });
            }
        }
        MembraneLaw::new(&self.membranes, u)
    }

    /// The coupled equilibrium (Eq. 6-24 with Eq. 6-26) from `start`, with an external moment
    /// on the skull (zero for the alignment, Table 7-4's moments for fixation).
    pub fn solve_from(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        u: &PerActuator,
        moment: &Vector3<f64>,
        start: &Coordinates,
    ) -> Result<Solution, PatientError> {
        let law = self.law(u)?;
        let loads = self.loads(couch, &cfg.body_offset, moment);
        let p = Problem {
            model: &self.model,
            actuators: &cfg.geometry,
            law: &law,
            loads,
        };
        let equilibrium = p.solve(start, &self.settings)?;
        Ok(Solution { equilibrium, loads })
    }

    /// [`Patient::solve_from`] started at the placed head.
    pub fn solve(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        u: &PerActuator,
        moment: &Vector3<f64>,
    ) -> Result<Solution, PatientError> {
        self.solve_from(cfg, couch, u, moment, &cfg.placed)
    }

    /// The reference configuration (no body offset, level couch, the head placed at the device
    /// centre) and its equilibrium input, Eq. (7-38):
    /// `min ||u||^2` s.t. `grad Pi(q0, u) = 0`, `F_i >= F_min`, stroke `>= 0`, `0 <= u <= 1`.
    ///
    /// Solved in the forces. At `q0` every contact lies on its actuator axis (the ray cast put
    /// it there), so the force directions are the axes whatever `u` is, and the equilibrium is
    /// linear in the forces: `sum_i F_i dx_i/dq = J_cog^T f_g - K q0` (5 equations, 8
    /// forces). Each force depends only on its own input and grows with it at a fixed stroke,
    /// so minimising `||u||` is minimising each force. The side actuators come in opposing
    /// pairs: each pair gets `F_min` on one side and `F_min + e_j` on the other (the side of
    /// the sign of `e_j`); with the back pair's two forces that is 5 unknowns for the 5
    /// equations, solved as a linear system with the pair sides re-chosen until the signs are
    /// consistent. Each input then follows from its force by bisection (`F(u)` at the stroke),
    /// and a few minimum-norm Newton steps on `grad Pi(q0, u) = 0` polish the result.
    ///
    /// The KKT conditions of Eq. (7-38) are then checked, not assumed: with
    /// `B = d grad Pi / du` the stationarity `2u = B^T lambda + sum mu_i dF_i/du` is solved for
    /// `lambda` (from the inactive constraints) and `mu` (active ones), and returned with its
    /// residual; a KKT point has `mu >= 0`.
    pub fn reference(&self) -> Result<Reference, PatientError> {
        let cfg = self.configure(&Pose::zeros())?;
        let q0 = cfg.placed;
        let loads = self.loads(&Pose::zeros(), &Pose::zeros(), &Vector3::zeros());
        let s = self.model.forward(&q0);
        // dx_i/dq at q0 for a sphere centre behind the contact (n = axis for on-axis contacts).
        let g: Vec<Vector5<f64>> = cfg
            .geometry
            .iter()
            .map(|ge| compression(&s, ge, 0.0, 1.0).gradient)
            .collect();
        let skull = anatomy::neck::Link::Skull.index();
        let jc = s.jacobian(skull, &self.model.cog_reference());
        // grad Pi = K q0 + sum F_i g_i - J_cog^T f_g = 0.
        let b =
            jc.fixed_rows::<3>(3).transpose() * loads.gravity - self.model.stiffness_matrix() * q0;
        let f_min = self.min_force;
        let side_sum: Vector5<f64> = (0..6).map(|i| g[i]).sum();
        let rhs = b - f_min * side_sum;
        let mut sign = [1.0; 3];
        let mut z = Vector5::zeros();
        for _ in 0..8 {
            let mut a = Matrix5::zeros();
            a.set_column(0, &g[6]);
            a.set_column(1, &g[7]);
            for j in 0..3 {
                let col = if sign[j] > 0.0 { g[j] } else { -g[j + 3] };
                a.set_column(2 + j, &col);
            }
            z = a
                .lu()
                .solve(&rhs)
                .ok_or(anatomy::equilibrium::EquilibriumError::Singular)?;
            let new: [f64; 3] = std::array::from_fn(|j| if z[2 + j] >= 0.0 { 1.0 } else { -1.0 });
            if new == sign {
                break;
            }
            sign = new;
        }
        let mut forces = PerActuator::repeat(f_min);
        forces[6] = z[0];
        forces[7] = z[1];
        for j in 0..3 {
            let e = z[2 + j];
            if e >= 0.0 {
                forces[j] += e;
            } else {
                forces[j + 3] -= e;
            }
        }
        for i in 6..8 {
            if forces[i] < f_min {
                return Err(PatientError::Invalid {
                    name: Slot::ALL[i].name(),
                    value: forces[i],
                    reason: "the back pair would need less than F_min to carry the head: the F_min bound on the back pair is active, which this solve does not handle",
                });
            }
        }
        let strokes = cfg.strokes();
        let mut u = PerActuator::zeros();
        for i in 0..COUNT {
            u[i] = self.membranes.input_for_force(i, strokes[i], forces[i])?;
        }
        // Polish: minimum-norm Newton steps on grad Pi(q0, u) = 0.
        let residual_at =
            |u: &PerActuator| -> Result<(Vector5<f64>, SMatrix<f64, 5, COUNT>), PatientError> {
                let law = self.law(u)?;
                let p = Problem {
                    model: &self.model,
                    actuators: &cfg.geometry,
                    law: &law,
                    loads,
                };
                Ok((p.evaluate(&q0).gradient, p.mixed_hessian(&q0)))
            };
        let (mut r, mut bm) = residual_at(&u)?;
        for _ in 0..4 {
            if r.amax() < 1e-12 {
                break;
            }
            let bbt = bm * bm.transpose();
            let Some(y) = bbt.lu().solve(&r) else { break };
            let un = u - bm.transpose() * y;
            let (rn, bn) = residual_at(&un)?;
            if rn.amax() >= r.amax() {
                break;
            }
            u = un;
            r = rn;
            bm = bn;
        }
        // KKT of Eq. (7-38) in u: 2u = B^T lambda + sum mu_i dF_i/du_i e_i.
        let law = self.law(&u)?;
        let mut df = PerActuator::zeros();
        let mut f_at = PerActuator::zeros();
        let p = Problem {
            model: &self.model,
            actuators: &cfg.geometry,
            law: &law,
            loads,
        };
        let e = p.evaluate(&q0);
        for i in 0..COUNT {
            let st = &e.actuators[i];
            f_at[i] = st.force;
            let sens = law.input_sensitivity(Slot::ALL[i], st.compression);
            let ge = &cfg.geometry[i];
            let dd_du = -(sens.free_deflection - sens.sphere_radius) * ge.axis;
            let dx_du = sens.sphere_radius - st.direction.dot(&dd_du);
            df[i] = sens.force + st.stiffness * dx_du;
        }
        let active: Vec<usize> = (0..COUNT)
            .filter(|&i| (f_at[i] - f_min).abs() < 1e-6 * f_min)
            .collect();
        // Unknowns [lambda (5), mu_active]; least squares (min norm) on the 8 stationarity rows.
        let n = 5 + active.len();
        let mut a = nalgebra::DMatrix::<f64>::zeros(COUNT, n);
        for i in 0..COUNT {
            for k in 0..5 {
                a[(i, k)] = bm[(k, i)];
            }
        }
        for (c, &i) in active.iter().enumerate() {
            a[(i, 5 + c)] = df[i];
        }
        let rhs = nalgebra::DVector::from_iterator(COUNT, u.iter().map(|v| 2.0 * v));
        let sol = a
            .clone()
            .svd(true, true)
            .solve(&rhs, 1e-12)
            .map_err(|_| anatomy::equilibrium::EquilibriumError::Singular)?;
        let lambda = Vector5::from_iterator(sol.iter().take(5).copied());
        let mut mu = PerActuator::zeros();
        for (c, &i) in active.iter().enumerate() {
            mu[i] = sol[5 + c];
        }
        let stationarity = (&a * &sol - rhs).norm();
        let equilibrium_residual = e.gradient.amax();
        Ok(Reference {
            configuration: cfg,
            q: q0,
            input: u,
            forces: f_at,
            residual: equilibrium_residual,
            lambda,
            mu,
            stationarity,
        })
    }

    /// Fixation (Section 7-5-3, Table 7-4): the equilibrium at the same inputs (pistons held:
    /// closed volumes) with `moment` on the skull, and the change of the skull pose
    /// (component-wise difference of pose vectors, the 1D errors).
    pub fn fixation(
        &self,
        cfg: &Configuration,
        u: &PerActuator,
        moment: &Vector3<f64>,
    ) -> Result<(Solution, Pose), PatientError> {
        let base = self.solve(cfg, &Pose::zeros(), u, &Vector3::zeros())?;
        let loaded = self.solve_from(cfg, &Pose::zeros(), u, moment, &base.equilibrium.q)?;
        let skull = |q: &Coordinates| {
            self.model
                .roi_pose(&self.model.forward(q), anatomy::Roi::Skull)
                .expect("skull is on the chain")
        };
        let dy = skull(&loaded.equilibrium.q) - skull(&base.equilibrium.q);
        Ok((loaded, dy))
    }
}

/// The anatomy ROI of a controller ROI.
pub fn anatomy_roi(r: controller::Roi) -> anatomy::Roi {
    match r {
        controller::Roi::Body => anatomy::Roi::Body,
        controller::Roi::C5 => anatomy::Roi::C5,
        controller::Roi::C2 => anatomy::Roi::C2,
        controller::Roi::Skull => anatomy::Roi::Skull,
    }
}

/// Force law helpers shared with the nominal model: force, `dF/dq` and `dF/du` (diagonal) at
/// `q` for the geometry of `cfg`.
pub(crate) fn forces_at<L: ActuatorLaw>(
    model: &HeadNeck,
    cfg: &Configuration,
    law: &L,
    q: &Coordinates,
) -> (PerActuator, SMatrix<f64, COUNT, 5>, PerActuator) {
    let s = model.forward(q);
    let mut f = PerActuator::zeros();
    let mut dq = SMatrix::<f64, COUNT, 5>::zeros();
    let mut du = PerActuator::zeros();
    for (i, a) in Slot::ALL.into_iter().enumerate() {
        let g = &cfg.geometry[i];
        let c = compression(&s, g, law.free_deflection(a), law.sphere_radius(a));
        let k = law.stiffness(a, c.compression);
        f[i] = law.force(a, c.compression);
        dq.set_row(i, &(k * c.gradient.transpose()));
        let sens = law.input_sensitivity(a, c.compression);
        let dd_du = -(sens.free_deflection - sens.sphere_radius) * g.axis;
        let dx_du = sens.sphere_radius - c.normal.dot(&dd_du);
        du[i] = sens.force + k * dx_du;
    }
    (f, dq, du)
}
