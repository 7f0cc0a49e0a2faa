//! The patient: anatomy + membranes, configured for a body offset, and its coupled equilibrium.
//!
//! Data flow (Section 7-5-1): body offset `p^b` -> [`Patient::configure`]: the head placed by
//! inverse kinematics (Eq. 6-20, step 2a) and the contacts found by ray casting the actuator
//! axes onto the head and neck mesh (step 2b) -> [`Patient::solve`] at couch pose `p^c` and
//! inputs `u^m`: the minimum of the total potential (Eq. 6-24) with gravity rotated into the
//! body frame (Eq. 6-26) and the membranes as closed-volume springs -> [`Solution`]. The
//! reference input of Eq. (7-38) is in `reference`, the equilibrium on stuck patches in
//! `stuck`. Gravity with couch and body rotated, the patient parameters (Eq. 7-40) and the
//! seat: `docs/patient.md`.

use anatomy::actuator::{
    Actuator as Slot, ActuatorGeometry, ActuatorLaw, PerActuator, Placement, COUNT,
};
use anatomy::back::BackShape;
use anatomy::chain::Twist;
use anatomy::contact::{ContactKind, ContactLaw, StuckPatch, DEFAULT_FRICTION};
use anatomy::equilibrium::{Equilibrium, Loads, Problem, Settings};
use anatomy::lower_neck::LowerNeck;
use anatomy::mesh::{contacts, geometry, Contact, FastMesh, HeadNeckMesh, MeshError};
use anatomy::neck::{thesis_stiffness, C1_SKULL_POINT, C3_C2_POINT, COG_OFFSET, HEAD_MASS};
use anatomy::placement::{device_centre, place_head, PlacementSettings};
use anatomy::pose::{compose, rotation_from_angles};
use anatomy::{Coordinates, HeadNeck, Pose};
use nalgebra::{SMatrix, Vector3, Vector5};

use crate::law::{MembraneLaw, Membranes};
use crate::PatientError;

mod reference;
mod stuck;
use std::sync::Arc;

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
    fitted_layout_for(BackShape::Generated, gap)
}

/// [`fitted_layout`] for the back of the head `back`: its layout ([`BackShape::layout`]) ray
/// cast onto its mesh ([`BackShape::mesh`]) of the nominal patient.
pub fn fitted_layout_for(back: BackShape, gap: f64) -> Result<[Placement; COUNT], PatientError> {
    let model = HeadNeck::thesis();
    let mesh = back.mesh(&model);
    fit(back.layout(&model), gap, |layout| {
        contacts(&model, &mesh, layout, &Pose::zeros(), &Coordinates::zeros())
    })
}

/// `layout` with each point moved to its contact (found by `cast` at rest) and its base plate
/// `gap` behind it.
fn fit(
    mut layout: [Placement; COUNT],
    gap: f64,
    cast: impl FnOnce(&[Placement; COUNT]) -> Result<[Contact; COUNT], MeshError>,
) -> Result<[Placement; COUNT], PatientError> {
    let c = cast(&layout)?;
    for (pl, ct) in layout.iter_mut().zip(c.iter()) {
        pl.point = ct.point;
        pl.base = ct.point - gap * pl.axis;
        pl.link = ct.geometry.link;
    }
    Ok(layout)
}

/// The device as built: [`fitted_layout`]`(BASE_GAP)` recorded (axis, hit point, base plate,
/// link touched, in thesis_layout's order A1..A8), so that making a [`Patient`] (every FMU
/// initialization) does not cast the eight axes on the whole mesh again (about 1.5 ms). The
/// test `device_layout_is_the_fitted_layout` checks it against `fitted_layout` bit for bit.
pub fn device_layout() -> [Placement; COUNT] {
    use anatomy::neck::Link;
    /// Axis, hit point, base plate, link.
    type Built = ([f64; 3], [f64; 3], [f64; 3], Link);
    const BUILT: [Built; COUNT] = [
        (
            [1.0, 0.0, 0.0],
            [-0.058965242153112656, 0.1, -0.01],
            [-0.06896524215311266, 0.1, -0.01],
            Link::C2,
        ),
        (
            [1.0, 0.0, 0.0],
            [-0.06585118165273803, 0.222, -0.029],
            [-0.07585118165273802, 0.222, -0.029],
            Link::Skull,
        ),
        (
            [1.0, 0.0, 0.0],
            [-0.05418728521560781, 0.222, 0.0709],
            [-0.0641872852156078, 0.222, 0.0709],
            Link::Skull,
        ),
        (
            [-1.0, 0.0, 0.0],
            [0.058965242153112656, 0.1, -0.01],
            [0.06896524215311266, 0.1, -0.01],
            Link::C2,
        ),
        (
            [-1.0, 0.0, 0.0],
            [0.06585118122121522, 0.222, -0.029],
            [0.07585118122121522, 0.222, -0.029],
            Link::Skull,
        ),
        (
            [-1.0, 0.0, 0.0],
            [0.05418728472451493, 0.222, 0.0709],
            [0.06418728472451493, 0.222, 0.0709],
            Link::Skull,
        ),
        (
            [0.0, 0.0, 1.0],
            [0.0, 0.135, -0.07339166744886358],
            [0.0, 0.135, -0.08339166744886357],
            Link::Skull,
        ),
        (
            [0.0, 0.0, 1.0],
            [0.0, 0.236, -0.0769904948564084],
            [0.0, 0.236, -0.08699049485640839],
            Link::Skull,
        ),
    ];
    let v = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]);
    BUILT.map(|(axis, point, base, link)| Placement {
        axis: v(axis),
        point: v(point),
        base: v(base),
        link,
    })
}

/// The nominal patient's mesh for `back`, its ray-cast hierarchy and the device fitted to it
/// ([`fitted_layout_for`] with [`BASE_GAP`]; recorded for the generated head,
/// [`device_layout`], and cast through the hierarchy for the others, the same contacts).
fn nominal_device(
    back: BackShape,
) -> Result<(HeadNeckMesh, FastMesh, [Placement; COUNT]), PatientError> {
    let model = HeadNeck::thesis();
    let mesh = back.mesh(&model);
    let fast = FastMesh::new(&mesh);
    let layout = match back {
        BackShape::Generated => device_layout(),
        _ => fit(back.layout(&model), BASE_GAP, |layout| {
            fast.contacts(&model, &mesh, layout, &Pose::zeros(), &Coordinates::zeros())
        })?,
    };
    Ok((mesh, fast, layout))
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
    /// The back of the head, and the back pair's heights, that the device is fitted to
    /// ([`anatomy::back`]; default [`BackShape::Generated`]).
    pub back: BackShape,
}

impl Default for Parameters {
    fn default() -> Self {
        Parameters {
            neck_length_scale: 1.0,
            head_mass: HEAD_MASS,
            stiffness: thesis_stiffness(),
            back: BackShape::Generated,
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

    /// The neck length C7 to CoG that this scale gives (see `docs/patient.md`), m: `s L`.
    pub fn neck_length(&self) -> f64 {
        NECK_LENGTH + (self.stretch() - 1.0) * C1_SKULL_POINT.y
    }

    /// The stretch `s'` of the neck from T1 to the condyle that makes the neck length (C7 to
    /// CoG) `s L` (`docs/patient.md`): `s' - 1 = (s - 1) L / y_condyle`.
    pub fn stretch(&self) -> f64 {
        1.0 + (self.neck_length_scale - 1.0) * NECK_LENGTH / C1_SKULL_POINT.y
    }

    /// The seat: the translation (m, device frame) of this patient's body that puts his
    /// skull at `q = 0` where the nominal patient's is, the device centre (`docs/patient.md`).
    /// The neck parameters change lengths only, so the skull's orientation at `q = 0` is the
    /// nominal one and a translation suffices. Exactly zero for the nominal neck.
    pub fn seat(&self) -> Vector3<f64> {
        let nominal = device_centre(&HeadNeck::thesis());
        let own = device_centre(&self.head_neck());
        nominal.fixed_rows::<3>(3) - own.fixed_rows::<3>(3)
    }

    /// The head-neck chain with these parameters.
    pub fn head_neck(&self) -> HeadNeck {
        let s = self.stretch();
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

    /// The head-neck mesh with these parameters: the mesh of [`Parameters::back`], head
    /// shifted with the condyle, neck stretched.
    pub fn mesh(&self) -> HeadNeckMesh {
        self.mesh_from(&self.back.mesh(&HeadNeck::thesis()))
    }

    /// [`Parameters::mesh`] from the nominal patient's mesh `thesis`
    /// ([`BackShape::mesh`] of [`Parameters::back`]).
    pub fn mesh_from(&self, thesis: &HeadNeckMesh) -> HeadNeckMesh {
        let (shift, s) = self.mesh_map();
        let mut mesh = thesis.clone();
        for v in &mut mesh.head.vertices {
            v.y += shift;
        }
        for v in &mut mesh.neck.vertices {
            v.y *= s;
        }
        mesh
    }

    /// The ray-cast hierarchy of [`Parameters::mesh_from`]`(thesis)` from `fast`, the one of
    /// `thesis` (the same maps of `y` on its boxes, [`FastMesh::map_y`]: no new build).
    pub fn fast_mesh_from(&self, fast: &FastMesh) -> FastMesh {
        let (shift, s) = self.mesh_map();
        fast.map_y(|y| y + shift, |y| y * s)
    }

    /// What [`Parameters::mesh_from`] does to the thesis mesh: the head's `y += shift`, the
    /// neck's `y *= s` (`s` > 0: both maps increasing).
    fn mesh_map(&self) -> (f64, f64) {
        let s = self.stretch();
        ((s - 1.0) * C1_SKULL_POINT.y, s)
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
    /// The stuck patches it was solved with (anchors and coefficients); `None` for the point
    /// contact.
    pub patches: Option<StuckPatch>,
}

impl Solution {
    /// The contact law the equilibrium was solved with.
    pub fn contact(&self) -> &dyn ContactLaw {
        match &self.patches {
            Some(p) => p,
            None => &anatomy::contact::POINT,
        }
    }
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
    /// KKT multipliers of the lower force bounds `F_i >= F_min - t_i` (zero for inactive
    /// constraints); all `>= 0` at a KKT point.
    pub mu: PerActuator,
    /// KKT multipliers of the side actuators' `F_i <= F_max` (zero when inactive); `>= 0` at a
    /// KKT point.
    pub nu: PerActuator,
    /// Shortfall `t_i = max(0, F_min - F_i)` that no input can remove (step 1 of
    /// [`Patient::reference_at`]), N; zero when Eq. (7-38)'s `F_min` bound holds.
    pub shortfall: PerActuator,
    /// Norm of the stationarity residual `2u - B^T lambda - sum mu_i dF_i/du` of the KKT
    /// conditions.
    pub stationarity: f64,
}

/// The monolithic patient model.
#[derive(Debug, Clone)]
pub struct Patient {
    pub parameters: Parameters,
    pub model: HeadNeck,
    /// The head-neck mesh of `parameters` ([`Parameters::mesh`]). Read it, do not change it:
    /// the ray cast goes through `fast`, built for this mesh ([`Patient::with_parameters`]
    /// makes both for other parameters).
    pub mesh: HeadNeckMesh,
    /// `mesh` prepared for fast ray casting (shared between clones).
    fast: Arc<FastMesh>,
    /// The nominal patient's mesh (of [`Parameters::back`]) and its hierarchy, which `mesh`
    /// and `fast` are mapped from (for [`Patient::with_parameters`]: a new neck length without
    /// a new build).
    thesis: Arc<(HeadNeckMesh, FastMesh)>,
    /// Whether `thesis` is the patient's own surface ([`Patient::with_surface`]) rather than
    /// the mesh of [`Parameters::back`].
    own_surface: bool,
    pub lower: LowerNeck,
    /// Actuator layout in the device frame (Table 5-2), fitted to the nominal patient with
    /// [`Parameters::back`] ([`fitted_layout_for`]).
    pub layout: [Placement; COUNT],
    pub membranes: Membranes,
    /// Measured ROIs, in output order (Section 7-5-2).
    pub rois: Vec<controller::Roi>,
    /// The placement target: the skull's pose at the device centre (nominal patient).
    pub device_centre: Pose,
    /// [`Parameters::seat`] of `parameters` (m, device frame).
    pub seat: Vector3<f64>,
    /// Body offset whose contacts [`controller::NominalModel::forces`] uses (it gets no body
    /// offset of its own).
    pub body_offset: Pose,
    pub settings: Settings,
    pub placement: PlacementSettings,
    /// Minimum clamping force `F_min` of Eq. (7-38): by default the controller's
    /// ([`controller::face::Tuning::defaults`], Controller.fmu's start value, 15 N).
    pub f_min: f64,
    /// Maximum clamping force `F_max` of the side actuators (Table 7-1) for the reference solve;
    /// the thesis gives no value: unbounded by default.
    pub f_max: f64,
    /// How the membranes' forces act on the head ([`anatomy::contact`]).
    pub contact: ContactSettings,
}

/// The contact law of a patient and its parameters (`docs/contact.md`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ContactSettings {
    /// Point contact (Eq. 6-32) or stuck patch.
    pub kind: ContactKind,
    /// Coulomb friction coefficient `mu` of the stuck patch (default 0.5).
    pub friction: f64,
    /// Factor on the membranes' tangential stiffness `k_t` (default 1; a sensitivity knob).
    pub stiffness_scale: f64,
}

impl Default for ContactSettings {
    fn default() -> Self {
        ContactSettings {
            kind: ContactKind::Point,
            friction: DEFAULT_FRICTION,
            stiffness_scale: 1.0,
        }
    }
}

impl ContactSettings {
    /// The stuck patch with the default friction and stiffness.
    pub fn stuck() -> Self {
        ContactSettings {
            kind: ContactKind::Stuck,
            ..Self::default()
        }
    }

    /// Refuses a negative or non-finite friction coefficient and a stiffness factor that is
    /// not positive, naming the parameter.
    pub fn validate(&self) -> Result<(), PatientError> {
        if !(self.friction.is_finite() && self.friction >= 0.0) {
            return Err(PatientError::Invalid {
                name: "friction_coefficient",
                value: self.friction,
                reason: "must be finite and >= 0",
            });
        }
        if !(self.stiffness_scale.is_finite() && self.stiffness_scale > 0.0) {
            return Err(PatientError::Invalid {
                name: "tangential_stiffness_scale",
                value: self.stiffness_scale,
                reason: "must be finite and > 0",
            });
        }
        Ok(())
    }
}

/// An equilibrium on stuck patches, and the patches' anchors after it (the return mapping).
#[derive(Debug, Clone, PartialEq)]
pub struct StuckSolution {
    pub solution: Solution,
    /// The patches the equilibrium was solved with (anchors before it; coefficients at it).
    pub patches: StuckPatch,
    /// The anchors after the equilibrium: where the next step's patches stick.
    pub anchors: [Vector3<f64>; COUNT],
    /// Outer iterations on the coefficients `k_t`, `mu F_n`.
    pub outer_iterations: usize,
}

impl Patient {
    /// The patient with `parameters` in the device with `membranes`; ROIs skull, C2, body
    /// (Section 7-5-2's default set).
    pub fn new(membranes: Membranes, parameters: Parameters) -> Result<Self, PatientError> {
        parameters.validate()?;
        let (thesis, thesis_fast, layout) = nominal_device(parameters.back)?;
        let mesh = parameters.mesh_from(&thesis);
        Ok(Patient {
            parameters,
            model: parameters.head_neck(),
            fast: Arc::new(parameters.fast_mesh_from(&thesis_fast)),
            thesis: Arc::new((thesis, thesis_fast)),
            own_surface: false,
            mesh,
            lower: LowerNeck::thesis(),
            layout,
            membranes,
            rois: vec![
                controller::Roi::Skull,
                controller::Roi::C2,
                controller::Roi::Body,
            ],
            device_centre: device_centre(&HeadNeck::thesis()),
            seat: parameters.seat(),
            body_offset: Pose::zeros(),
            settings: Settings::default(),
            placement: PlacementSettings::default(),
            f_min: controller::face::Tuning::defaults(0).f_min,
            f_max: f64::INFINITY,
            contact: ContactSettings::default(),
        })
    }

    /// The same patient with other parameters.
    pub fn with_parameters(&self, parameters: Parameters) -> Result<Self, PatientError> {
        parameters.validate()?;
        let mut p = self.clone();
        p.parameters = parameters;
        p.model = parameters.head_neck();
        if parameters.back != self.parameters.back {
            let (thesis, thesis_fast, layout) = nominal_device(parameters.back)?;
            if !self.own_surface {
                p.thesis = Arc::new((thesis, thesis_fast));
            }
            p.layout = layout;
        }
        // The mesh depends on the back and the neck length scale only (a new head mass keeps
        // it).
        if parameters.back != self.parameters.back
            || parameters.neck_length_scale.to_bits() != self.parameters.neck_length_scale.to_bits()
        {
            p.mesh = parameters.mesh_from(&p.thesis.0);
            p.fast = Arc::new(parameters.fast_mesh_from(&p.thesis.1));
        }
        p.seat = parameters.seat();
        Ok(p)
    }

    /// The same patient on his own surface `surface` (registered to the chain,
    /// [`anatomy::surface::register`]) in place of the generated head (`docs/surface.md`).
    /// The device stays the one fitted to the nominal head of [`Parameters::back`]: it is
    /// built once and the patient lies in it, so his surface meets the axes where it is (a
    /// stroke other than [`BASE_GAP`], or none). The neck length scale maps it as it maps the
    /// generated mesh ([`Parameters::mesh_from`]: the head part moved with the condyle, the
    /// neck part stretched).
    pub fn with_surface(&self, surface: HeadNeckMesh) -> Self {
        let mut p = self.clone();
        let fast = FastMesh::new(&surface);
        p.mesh = p.parameters.mesh_from(&surface);
        p.fast = Arc::new(p.parameters.fast_mesh_from(&fast));
        p.thesis = Arc::new((surface, fast));
        p.own_surface = true;
        p
    }

    /// Whether the patient lies on his own surface ([`Patient::with_surface`]).
    pub fn own_surface(&self) -> bool {
        self.own_surface
    }

    /// Where each actuator's axis meets the surface with the patient seated at rest (no body
    /// offset, `q = 0`, as the device is fitted, [`fitted_layout_for`]): its contact, or the
    /// miss. Each axis is cast on its own, so one miss does not hide the others.
    pub fn meetings(&self) -> [Result<Contact, MeshError>; COUNT] {
        let body = self.seated(&Pose::zeros());
        std::array::from_fn(|i| {
            let alone = [self.layout[i]; COUNT];
            self.fast
                .contacts(
                    &self.model,
                    &self.mesh,
                    &alone,
                    &body,
                    &Coordinates::zeros(),
                )
                .map(|c| c[0])
                .map_err(|e| match e {
                    MeshError::Miss(_) => MeshError::Miss(Slot::ALL[i].name()),
                    MeshError::Inside(_) => MeshError::Inside(Slot::ALL[i].name()),
                    other => other,
                })
        })
    }

    /// The mesh prepared for fast ray casting (see [`Patient::mesh`]).
    pub fn fast_mesh(&self) -> &FastMesh {
        &self.fast
    }

    /// The body's pose in the device for body offset `body` (Eq. 7-39, from the seated body):
    /// `seat + p^b`, the pose sum (Eq. 7-3) of the seat's pure translation and `p^b`.
    pub fn seated(&self, body: &Pose) -> Pose {
        let mut b = *body;
        for i in 0..3 {
            b[3 + i] += self.seat[i];
        }
        b
    }

    /// Place the head for a body offset and find the contacts (Section 7-5-1 steps 2a, 2b).
    /// The ray cast goes through the mesh's bounding-volume hierarchy ([`FastMesh`]): the
    /// same contacts bit for bit as testing every triangle ([`Patient::configure_exhaustive`]).
    pub fn configure(&self, body_offset: &Pose) -> Result<Configuration, PatientError> {
        self.configure_by(body_offset, |in_device, q| {
            self.fast
                .contacts(&self.model, &self.mesh, &self.layout, in_device, q)
        })
    }

    /// [`Patient::configure`] with the ray cast testing every triangle of the mesh
    /// ([`anatomy::mesh::contacts`]): the reference of the accelerated cast.
    pub fn configure_exhaustive(&self, body_offset: &Pose) -> Result<Configuration, PatientError> {
        self.configure_by(body_offset, |in_device, q| {
            contacts(&self.model, &self.mesh, &self.layout, in_device, q)
        })
    }

    /// [`Patient::configure`] with the contacts of the placed head (body pose in the device,
    /// `q`) found by `contacts`.
    pub(crate) fn configure_by(
        &self,
        body_offset: &Pose,
        contacts: impl FnOnce(&Pose, &Coordinates) -> Result<[Contact; COUNT], MeshError>,
    ) -> Result<Configuration, PatientError> {
        let in_device = self.seated(body_offset);
        let placed = place_head(
            &self.model,
            &self.device_centre,
            &in_device,
            &Coordinates::zeros(),
            &self.placement,
        )?;
        let c = contacts(&in_device, &placed.q)?;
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

    /// The equilibrium problem of `law` on `cfg`'s geometry under `loads`, the membranes
    /// acting through `contact`.
    pub(crate) fn problem<'a, L: ActuatorLaw>(
        &'a self,
        cfg: &'a Configuration,
        law: &'a L,
        loads: Loads,
        contact: &'a dyn ContactLaw,
    ) -> Problem<'a, L> {
        Problem {
            model: &self.model,
            actuators: &cfg.geometry,
            law,
            loads,
            contact,
        }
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
        self.solve_in_law(cfg, couch, &law, moment, start, |_, _, _| false)
    }

    /// [`Patient::solve_from`] with the membrane law given (`law`, [`Patient::law`]: several
    /// solves at one input can share its free inflations and contact states), giving up when
    /// `give_up` says so ([`Problem::solve_until`]; never: [`Problem::solve`]).
    pub(crate) fn solve_in_law(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        law: &MembraneLaw,
        moment: &Vector3<f64>,
        start: &Coordinates,
        give_up: impl FnMut(usize, &Coordinates, &anatomy::equilibrium::Evaluation) -> bool,
    ) -> Result<Solution, PatientError> {
        if self.contact.kind == ContactKind::Stuck {
            // The membranes stick where they touch the placed head of `cfg`.
            let anchors = self.patches_at(cfg).anchors;
            return Ok(self
                .solve_stuck_until(cfg, couch, law, moment, start, &anchors, give_up)?
                .solution);
        }
        let loads = self.loads(couch, &cfg.body_offset, moment);
        let p = self.problem(cfg, law, loads, &anatomy::contact::POINT);
        let equilibrium = p.solve_until(start, &self.settings, give_up)?;
        Ok(Solution {
            equilibrium,
            loads,
            patches: None,
        })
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

/// Force law helpers shared with the nominal model: force, `dF/dq` and `dF/du` (diagonal) at
/// `q` for the geometry of `cfg`.
pub(crate) fn forces_at<L: ActuatorLaw>(
    model: &HeadNeck,
    cfg: &Configuration,
    law: &L,
    q: &Coordinates,
    contact: &dyn ContactLaw,
) -> (PerActuator, SMatrix<f64, COUNT, 5>, PerActuator) {
    let s = model.forward(q);
    let mut f = PerActuator::zeros();
    let mut dq = SMatrix::<f64, COUNT, 5>::zeros();
    let mut du = PerActuator::zeros();
    for (i, a) in Slot::ALL.into_iter().enumerate() {
        let g = &cfg.geometry[i];
        let c = contact.normal(&s, g, law.free_deflection(a), law.sphere_curvature(a));
        let k = law.stiffness(a, c.compression);
        f[i] = law.force(a, c.compression);
        dq.set_row(i, &(k * c.gradient.transpose()));
        let sens = law.input_sensitivity(a, c.compression);
        let (dx_du, _) = contact.normal_input_derivatives(&c, &sens);
        du[i] = sens.force + k * dx_du;
    }
    (f, dq, du)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_layout_is_the_fitted_layout() {
        // The recorded device against the ray cast that fits it (bit for bit, so that no
        // result changes by recording it).
        assert_eq!(device_layout(), fitted_layout(BASE_GAP).unwrap());
    }

    #[test]
    fn thesis_back_device_is_its_fitted_layout() {
        // The device Patient::new fits for the thesis back (through the ray-cast hierarchy)
        // against fitted_layout_for (every triangle tested), bit for bit; the side actuators
        // as on the generated head (anatomy::back: the side contacts do not change).
        let p = Patient::new(
            Membranes::table_5_7(&crate::MembraneModel::Geometric).unwrap(),
            Parameters {
                back: BackShape::Thesis,
                ..Parameters::default()
            },
        )
        .unwrap();
        let fitted = fitted_layout_for(BackShape::Thesis, BASE_GAP).unwrap();
        assert_eq!(p.layout, fitted);
        assert_eq!(p.layout[..6], device_layout()[..6]);
        // And switching back and forth by with_parameters gives the patients made new.
        let g = p.with_parameters(Parameters::default()).unwrap();
        assert_eq!(g.layout, device_layout());
        assert_eq!(g.mesh, HeadNeckMesh::thesis());
        let t = g.with_parameters(p.parameters).unwrap();
        assert_eq!((t.layout, &t.mesh), (p.layout, &p.mesh));
    }
}
