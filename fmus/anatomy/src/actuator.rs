//! The eight membrane actuators: where they sit (Section 5-2, Table 5-2, Fig. 5-3), which link
//! they press on, their compression `x(q, u)` (Eq. 6-32) with its gradient (Eq. 6-34) and
//! Hessian, and the [`ActuatorLaw`] trait through which a membrane model supplies force and
//! stiffness.
//!
//! Data flow: a layout of [`Placement`]s (device frame) -> the ray cast of `crate::mesh` ->
//! [`ActuatorGeometry`] (body frame) -> [`compression`] at `q` -> the force of an
//! [`ActuatorLaw`] in the equilibrium. The layout, the back pair, which link each actuator
//! presses on, the base plates, what limits the fixation (Table 7-4) and the body offsets:
//! `docs/actuator_layout.md`.

use crate::chain::ChainState;
use crate::neck::Link;
use nalgebra::{Matrix3, SMatrix, SVector, Vector3, Vector5};
use serde::{Deserialize, Serialize};

/// Number of actuators.
pub const COUNT: usize = 8;
/// A value per actuator, in the order of [`Actuator::ALL`].
pub type PerActuator = SVector<f64, COUNT>;

/// The actuators, in the order of the thesis' input vector `u^m` (Section 7-3-2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Actuator {
    A1Neg,
    A2Neg,
    A3Neg,
    A1Pos,
    A2Pos,
    A3Pos,
    A4,
    A5,
}

impl Actuator {
    /// All actuators in order.
    pub const ALL: [Actuator; COUNT] = [
        Actuator::A1Neg,
        Actuator::A2Neg,
        Actuator::A3Neg,
        Actuator::A1Pos,
        Actuator::A2Pos,
        Actuator::A3Pos,
        Actuator::A4,
        Actuator::A5,
    ];

    /// Position in [`Actuator::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Name as used in messages and variables.
    pub fn name(self) -> &'static str {
        match self {
            Actuator::A1Neg => "a1_neg",
            Actuator::A2Neg => "a2_neg",
            Actuator::A3Neg => "a3_neg",
            Actuator::A1Pos => "a1_pos",
            Actuator::A2Pos => "a2_pos",
            Actuator::A3Pos => "a3_pos",
            Actuator::A4 => "a4",
            Actuator::A5 => "a5",
        }
    }
}

/// Where an actuator sits in the device (device frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    /// Actuation axis `r_0` (unit), pointing from the base plate towards the head.
    pub axis: Vector3<f64>,
    /// A point `u` on the axis near the head surface (Table 5-2).
    pub point: Vector3<f64>,
    /// Base plate `p_mu` of the membrane on the axis (device-fixed).
    pub base: Vector3<f64>,
    /// The link it presses on when no mesh decides it.
    pub link: Link,
}

/// Distance of the base plate outside the Table 5-2 point (assumption, see `docs/actuator_layout.md`).
pub const BASE_STANDOFF: f64 = 0.025;
/// A3's chosen point (see `docs/actuator_layout.md`).
pub const A3_POINT: Vector3<f64> = Vector3::new(-0.063, 0.222, 0.0709);

/// The layout of Table 5-2 with the choices of `docs/actuator_layout.md`.
pub fn thesis_layout() -> [Placement; COUNT] {
    let side = |p: [f64; 3], link: Link, sign: f64| {
        let point = Vector3::new(sign * p[0], p[1], p[2]);
        let axis = Vector3::new(sign, 0.0, 0.0);
        Placement {
            axis,
            point,
            base: point - BASE_STANDOFF * axis,
            link,
        }
    };
    let back = |p: [f64; 3]| {
        let point = Vector3::from(p);
        let axis = Vector3::z();
        Placement {
            axis,
            point,
            base: point - BASE_STANDOFF * axis,
            link: Link::Skull,
        }
    };
    let a1 = [-0.067, 0.100, -0.010];
    let a2 = [-0.075, 0.222, -0.029];
    let a3 = [A3_POINT.x, A3_POINT.y, A3_POINT.z];
    [
        side(a1, Link::C2, 1.0),
        side(a2, Link::Skull, 1.0),
        side(a3, Link::Skull, 1.0),
        side(a1, Link::C2, -1.0),
        side(a2, Link::Skull, -1.0),
        side(a3, Link::Skull, -1.0),
        back([0.0, 0.135, -0.065]),
        back([0.0, 0.236, -0.065]),
    ]
}

/// An actuator as the equilibrium sees it, everything in the body frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActuatorGeometry {
    /// Base plate `p_mu` (body frame; fixed).
    pub base: Vector3<f64>,
    /// Original actuation axis `r_0` (body frame; changed only by the couch/body pose).
    pub axis: Vector3<f64>,
    /// Link carrying the contact point `p_nu`.
    pub link: Link,
    /// Contact point `p_nu` in reference coordinates of its link (its place at `q = 0`).
    pub contact: Vector3<f64>,
}

impl ActuatorGeometry {
    /// Geometry from a placement when the head is at `q = 0` and the body is not offset: the
    /// contact is the Table 5-2 point itself.
    pub fn nominal(p: &Placement) -> Self {
        ActuatorGeometry {
            base: p.base,
            axis: p.axis,
            link: p.link,
            contact: p.point,
        }
    }
}

/// Nominal geometry of all eight actuators ([`ActuatorGeometry::nominal`] of the thesis layout).
pub fn nominal_geometry() -> [ActuatorGeometry; COUNT] {
    thesis_layout().map(|p| ActuatorGeometry::nominal(&p))
}

/// How an actuator's force, stiffness and inflation depend on its compression `x` and its
/// input `u`. The law holds the current inputs; the equilibrium asks it at the current
/// compressions. A full membrane model (Section 5-5) or its linearisation at the current
/// compression (force, stiffness, `delta`, `kappa`) can implement it.
pub trait ActuatorLaw {
    /// Force `F(x, u)` (Eq. 5-13), N, pushing the head away from the membrane; 0 without
    /// contact (`x <= 0`).
    fn force(&self, a: Actuator, x: f64) -> f64;
    /// Stiffness `k = dF/dx` (Eq. 5-14), N/m.
    fn stiffness(&self, a: Actuator, x: f64) -> f64;
    /// Deflection during free inflation `delta(u)`, m; 0 for a flat membrane (`u = 0` can
    /// give it, Table 7-1: `0 <= u <= 1`).
    fn free_deflection(&self, a: Actuator) -> f64;
    /// Curvature `kappa = 1/R0 = 2 delta / (R^2 + delta^2)` of the free-inflation sphere
    /// (Eq. 5-9), 1/m; 0 for a flat membrane (`R0` infinite).
    fn sphere_curvature(&self, a: Actuator) -> f64;
    /// Derivatives with respect to the actuator's own input `u` (for `d q_eq / d u`).
    fn input_sensitivity(&self, a: Actuator, x: f64) -> InputSensitivity;
    /// Stiffness of the base plate behind the membrane, N/m, if the law lets the head rest on
    /// it: the plate is then the plane through `p_mu` across the axis, pushing along `r_0`
    /// with `K_p (-d)` on a contact at stroke `d < 0` (a penalty spring, not a thesis
    /// equation: the thesis' plate is rigid), and the law's own force ends at the flattened
    /// membrane (`x <= delta`; see [`crate::equilibrium`]). `None` (the default): the point
    /// contact of Eq. (6-32) ends at the plate and a head behind it is refused.
    fn base_plate_stiffness(&self, _a: Actuator) -> Option<f64> {
        None
    }
    /// Tangential stiffness `k_t` of the membrane's contact patch at compression `x`, N/m, for
    /// the stuck-patch contact law ([`crate::contact::stuck`]); 0 (the default) for a law
    /// that has none, and without contact.
    fn tangential_stiffness(&self, _a: Actuator, _x: f64) -> f64 {
        0.0
    }
}

/// Derivatives of a law with respect to its input `u` at fixed compression `x`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct InputSensitivity {
    /// `dF/du` at fixed `x`, N.
    pub force: f64,
    /// `d delta / du`, m.
    pub free_deflection: f64,
    /// `d kappa / du`, 1/m (finite also at `delta = 0`, where `d R0 / du` is not).
    pub sphere_curvature: f64,
}

/// Curvature of the free-inflation sphere of a membrane of radius `radius` with free
/// deflection `delta`, `kappa = 1/R0 = 2 delta / (R^2 + delta^2)` (Eq. 5-9), and its
/// derivative in `delta`, `d kappa / d delta = 2 (R^2 - delta^2) / (R^2 + delta^2)^2`. Both are
/// finite at `delta = 0` (a flat membrane: `kappa = 0`).
pub fn sphere_curvature(radius: f64, delta: f64) -> (f64, f64) {
    let q = radius * radius + delta * delta;
    (
        2.0 * delta / q,
        2.0 * (radius * radius - delta * delta) / (q * q),
    )
}

/// A test law: a linear spring in compression, `F = k x` for `x > 0` (0 otherwise), on a
/// membrane of undeformed radius `R` whose free deflection is `delta = u delta_max` and whose
/// free-inflation sphere has the curvature of Eq. (5-9), `kappa = 2 delta / (R^2 + delta^2)`.
/// Not the thesis' membrane: a stand-in with the same interface and a real dependence on `u`
/// (through `delta` and `kappa`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinearSpring {
    /// Inputs `u` in `[0, 1]`.
    pub input: PerActuator,
    /// Spring rate `k`, N/m.
    pub rate: PerActuator,
    /// `delta_max`: free deflection at `u = 1`, m.
    pub max_deflection: PerActuator,
    /// Undeformed membrane radius `R`, m.
    pub radius: PerActuator,
}

/// Minimum actuator stiffness, 7.75 kN/m (Table 5-5's constraint, Section 5-4-2).
pub const MIN_STIFFNESS: f64 = 7.75e3;
/// Preload of a side actuator, 15 N (Section 5-4-2).
pub const SIDE_PRELOAD: f64 = 15.0;
/// Preload of a back actuator, `F_g / 2 = 21.4 N` (Section 5-4-2).
pub const BACK_PRELOAD: f64 = 21.4;

impl LinearSpring {
    /// Every actuator at the rate of the thesis' minimum stiffness (7.75 kN/m, Section 5-4-2)
    /// on a 30 mm membrane (inside the 20-50 mm design range of Table 5-5) with a 50 mm
    /// maximum free deflection (test values), all at input `u`.
    pub fn uniform(u: f64) -> Self {
        LinearSpring {
            input: PerActuator::repeat(u),
            rate: PerActuator::repeat(MIN_STIFFNESS),
            max_deflection: PerActuator::repeat(0.05),
            radius: PerActuator::repeat(0.03),
        }
    }

    /// Inputs that give each actuator the force `force[i]` at the stroke `stroke[i]`
    /// (for a contact on the axis, `x = delta - stroke`, Eq. 6-33).
    pub fn with_preload(mut self, stroke: &PerActuator, force: &PerActuator) -> Self {
        for i in 0..COUNT {
            self.input[i] = (stroke[i] + force[i] / self.rate[i]) / self.max_deflection[i];
        }
        self
    }

    /// The nominal preloads of Section 5-4-2 (15 N side, 21.4 N back) at the nominal stroke
    /// ([`BASE_STANDOFF`]).
    pub fn nominal() -> Self {
        let mut f = PerActuator::repeat(SIDE_PRELOAD);
        f[6] = BACK_PRELOAD;
        f[7] = BACK_PRELOAD;
        Self::uniform(0.5).with_preload(&PerActuator::repeat(BASE_STANDOFF), &f)
    }
}

impl ActuatorLaw for LinearSpring {
    fn force(&self, a: Actuator, x: f64) -> f64 {
        self.rate[a.index()] * x.max(0.0)
    }
    fn stiffness(&self, a: Actuator, x: f64) -> f64 {
        if x > 0.0 {
            self.rate[a.index()]
        } else {
            0.0
        }
    }
    fn free_deflection(&self, a: Actuator) -> f64 {
        self.input[a.index()] * self.max_deflection[a.index()]
    }
    fn sphere_curvature(&self, a: Actuator) -> f64 {
        sphere_curvature(self.radius[a.index()], self.free_deflection(a)).0 // Eq. (5-9)
    }
    fn input_sensitivity(&self, a: Actuator, _x: f64) -> InputSensitivity {
        let i = a.index();
        let dd = self.max_deflection[i];
        let (_, dk) = sphere_curvature(self.radius[i], self.free_deflection(a));
        InputSensitivity {
            force: 0.0,
            free_deflection: dd,
            sphere_curvature: dk * dd,
        }
    }
}

/// The compression of one actuator and its derivatives at one configuration.
///
/// The membrane's dome is the free-inflation sphere through the apex `p_mu + delta r_0` with
/// curvature `kappa = 1/R0` (Eq. 5-9); its centre `p_0 = p_mu + (delta - R0) r_0` (Fig. 6-4)
/// is not stored, since it is at infinity for a flat membrane (`kappa = 0`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Compression {
    /// Contact point `p_nu(q)`, body frame.
    pub contact: Vector3<f64>,
    /// Offset of the contact from the apex of free inflation, `w = p_nu - p_mu - delta r_0`.
    pub offset: Vector3<f64>,
    /// Actuation axis `r_0` (unit).
    pub axis: Vector3<f64>,
    /// Curvature `kappa = 1/R0` of the sphere, 1/m (0: flat membrane).
    pub curvature: f64,
    /// `|kappa w + r_0| = |p_nu - p_0| / R0`: the distance from the sphere centre in sphere
    /// radii (1 for a flat membrane).
    pub scale: f64,
    /// Unit vector from the sphere centre to the contact point, `(kappa w + r_0) / |kappa w +
    /// r_0|`: the direction of the force on the head (`r_0` for a flat membrane).
    pub normal: Vector3<f64>,
    /// `1 / |p_nu - p_0| = kappa / |kappa w + r_0|`, 1/m: the transverse curvature of the
    /// compression (0 for a flat membrane).
    pub inverse_distance: f64,
    /// Compression `x = R0 - |p_nu - p_0|` (Eq. 6-32).
    pub compression: f64,
    /// Stroke `d = (p_nu - p_mu) . r_0`: distance of the contact from the base plate along the
    /// axis (Fig. 6-4); negative means the head is behind the base plate (infeasible).
    pub stroke: f64,
    /// `dx/dq` (Eq. 6-34 with `J_mu = 0`: the base plate is device-fixed).
    pub gradient: Vector5<f64>,
    /// `d2x/dq2`, through the kinematic Hessian.
    pub hessian: SMatrix<f64, 5, 5>,
    /// Jacobian of the contact point, `[0 I] J_nu`.
    pub contact_jacobian: SMatrix<f64, 3, 5>,
    /// `dx / d delta = n . r_0` at fixed `q` and `kappa`.
    pub deflection_derivative: f64,
    /// `dx / d kappa` at fixed `q` and `delta`, m^2: `-(1 - n . r_0) / kappa^2`, in the form
    /// `-|w_perp|^2 / (|kappa w + r_0| (|kappa w + r_0| + 1 + kappa w . r_0))` that holds at
    /// `kappa = 0` (`-|w_perp|^2 / 2`, the sagitta of a shallow dome), `w_perp` the part of `w`
    /// across the axis.
    pub curvature_derivative: f64,
}

impl Compression {
    /// `dx/du` and `d(dx/dq)/du` at fixed `q` for an input that changes the free deflection by
    /// `d_delta` and the curvature by `d_kappa` (per unit of the input):
    /// `dx/du = (n . r_0) delta' + (dx/dkappa) kappa'` and
    /// `d(dx/dq)/du = -J^T (I - n n^T) (w kappa' - kappa r_0 delta') / |kappa w + r_0|`.
    pub fn input_derivatives(&self, d_delta: f64, d_kappa: f64) -> (f64, Vector5<f64>) {
        let dx = self.deflection_derivative * d_delta + self.curvature_derivative * d_kappa;
        let dv = self.offset * d_kappa - self.axis * (self.curvature * d_delta);
        let n = self.normal;
        let dn = (dv - n * n.dot(&dv)) / self.scale;
        (dx, -(self.contact_jacobian.transpose() * dn))
    }
}

/// Compression `x(q, u)` of Eq. (6-32), its gradient (Eq. 6-34) and Hessian
/// `d2x/dq2 = -(J^T (I - n n^T) J kappa / |kappa w + r_0| + sum_c n_c d2p_c/dq2)`, with the
/// sphere given by its curvature `kappa = 1/R0` so that a flat membrane (`kappa = 0`) is an
/// ordinary state.
///
/// With `w = p_nu - p_mu - delta r_0` the contact's offset from the apex, `p_nu - p_0 =
/// w + R0 r_0` and `x = R0 - |w + R0 r_0|`; multiplying by the conjugate,
/// `x = -(2 w . r_0 + kappa |w|^2) / (1 + |kappa w + r_0|)`, exact for every `kappa >= 0` and
/// free of cancellation (`|kappa w + r_0| = sqrt(1 + 2 kappa w.r_0 + kappa^2 |w|^2)` for a unit
/// axis). At `kappa = 0` it is the plane of the apex, `x = delta - (p_nu - p_mu) . r_0`: the
/// on-axis form of Eq. (6-33), now for every contact point.
///
/// The head is a point `p_nu` against the membrane's sphere, so a sideways motion `s` of the
/// contact lowers the compression, `d2x/ds2 = -1/|d|`: a compressed actuator has a transverse
/// stiffness `-F/|d|` (a ball on a dome), where a real membrane on a flat cheek has a small
/// positive shear stiffness (about 1 kN/m, Section 5-2). Whether an equilibrium is a minimum
/// therefore depends on the actuator stiffness against `F/|d|`
/// ([`crate::equilibrium::Equilibrium::stability_margin`]).
pub fn compression(
    state: &ChainState<5>,
    g: &ActuatorGeometry,
    free_deflection: f64,
    sphere_curvature: f64,
) -> Compression {
    let kappa = sphere_curvature;
    let r0 = g.axis;
    let SphereContact {
        p,
        j6,
        j,
        w,
        a,
        s,
        n,
        x,
        gradient,
    } = sphere_contact(state, g, free_deflection, kappa);
    let proj = Matrix3::identity() - n * n.transpose();
    let inverse_distance = kappa / s;
    let hessian =
        -(j.transpose() * proj * j) * inverse_distance - state.contracted_position_hessian(&j6, &n);
    let nr = n.dot(&r0);
    let near_pole = s + 1.0 + kappa * a;
    let curvature_derivative = if near_pole > 0.5 {
        -(w - a * r0).norm_squared() / (s * near_pole)
    } else {
        // Near the antipode of the apex (far inside the sphere, `kappa |w| > 1/2`).
        -(1.0 - nr) / (kappa * kappa)
    };
    Compression {
        contact: p,
        offset: w,
        axis: r0,
        curvature: kappa,
        scale: s,
        normal: n,
        inverse_distance,
        compression: x,
        stroke: (p - g.base).dot(&r0),
        gradient,
        hessian,
        contact_jacobian: j,
        deflection_derivative: nr,
        curvature_derivative,
    }
}

/// The compression `x` (Eq. 6-32) and its gradient `dx/dq` (Eq. 6-34) alone, for a gradient
/// of the potential without its Hessian ([`crate::equilibrium::Problem::gradient_in`]): the
/// first part of [`compression`], so the same numbers bit for bit (tested).
pub fn compression_gradient(
    state: &ChainState<5>,
    g: &ActuatorGeometry,
    free_deflection: f64,
    sphere_curvature: f64,
) -> (f64, Vector5<f64>) {
    let c = sphere_contact(state, g, free_deflection, sphere_curvature);
    (c.x, c.gradient)
}

/// The contact against the membrane's sphere at `state` (see [`compression`]): contact point
/// `p` and its Jacobians, apex offset `w`, `a = w . r_0`, `s = |kappa w + r_0|`, normal `n`,
/// compression `x` (Eq. 6-32) and its gradient (Eq. 6-34).
struct SphereContact {
    p: Vector3<f64>,
    j6: SMatrix<f64, 6, 5>,
    j: SMatrix<f64, 3, 5>,
    w: Vector3<f64>,
    a: f64,
    s: f64,
    n: Vector3<f64>,
    x: f64,
    gradient: Vector5<f64>,
}

fn sphere_contact(
    state: &ChainState<5>,
    g: &ActuatorGeometry,
    free_deflection: f64,
    kappa: f64,
) -> SphereContact {
    let k = g.link.index();
    let r0 = g.axis;
    let p = state.point(k, &g.contact);
    let j6 = state.jacobian_at(k, &p);
    let j: SMatrix<f64, 3, 5> = j6.fixed_rows::<3>(3).into_owned();
    let w = p - g.base - free_deflection * r0;
    let a = w.dot(&r0);
    let v = kappa * w + r0;
    let s = v.norm();
    let n = v / s;
    let x = -(2.0 * a + kappa * w.norm_squared()) / (1.0 + s);
    let gradient = -(j.transpose() * n);
    SphereContact {
        p,
        j6,
        j,
        w,
        a,
        s,
        n,
        x,
        gradient,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::neck::{Coordinates, HeadNeck};
    use nalgebra::{Matrix3, Rotation3};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn side_actuators_span_force_x_and_moments_y_z() {
        // Table 5-1/5-2: W = [u x r, r] for r = x. The three side actuators A1..A3 must give
        // independent (f_x, m_y, m_z), i.e. they span W1, W2, W4 (Eq. 5-7).
        let l = thesis_layout();
        let rows: Vec<Vector3<f64>> = (0..3)
            .map(|i| {
                let m = l[i].point.cross(&l[i].axis);
                Vector3::new(l[i].axis.x, m.y, m.z)
            })
            .collect();
        let w = Matrix3::from_rows(&[
            rows[0].transpose(),
            rows[1].transpose(),
            rows[2].transpose(),
        ]);
        let det = w.determinant();
        assert!(det.abs() > 1e-4, "side wrenches are dependent: det {det}");
    }

    #[test]
    fn all_eight_wrenches_have_rank_5_and_no_cc_force() {
        // Eq. (5-6): rank of the constraint space = 5; no actuator pushes along y (Eq. 5-3).
        let l = thesis_layout();
        let mut w = SMatrix::<f64, 8, 6>::zeros();
        for (i, p) in l.iter().enumerate() {
            let m = p.point.cross(&p.axis);
            w.fixed_view_mut::<1, 3>(i, 0).copy_from(&m.transpose());
            w.fixed_view_mut::<1, 3>(i, 3)
                .copy_from(&p.axis.transpose());
            assert_eq!(p.axis.y, 0.0);
        }
        let sv = w.svd(false, false).singular_values;
        let rank = sv.iter().filter(|s| **s > 1e-9 * sv.max()).count();
        assert_eq!(rank, 5, "{sv:?}");
    }

    #[test]
    fn compression_on_axis_is_eq_6_33() {
        // On the axis and in contact, Eq. (6-32) reduces to x = delta - |p_nu - p_mu| (6-33).
        let m = HeadNeck::thesis();
        let s = m.forward(&Coordinates::zeros());
        for g in nominal_geometry() {
            let c = compression(&s, &g, 0.035, 1.0 / 0.03);
            let e = 0.035 - (g.contact - g.base).norm();
            assert!((c.compression - e).abs() < 1e-15);
            assert!((c.stroke - BASE_STANDOFF).abs() < 1e-15);
        }
    }

    #[test]
    fn compression_derivatives_match_central_differences() {
        // Expected: central differences (h = 1e-6) of x(q) and of the analytic gradient, at 100
        // random configurations, with the axis tilted so that the general case of (6-32) is hit.
        // A third of the kinematic test range (+-7 mm, +-10 deg): the contact stays away from
        // the sphere centre, where d2x/dq2 is singular; the Hessian relative to the size of
        // its column (near the sphere centre d2x/dq2 grows like 1/|p_nu - p_0|).
        let (worst, _) = derivative_deviation(0.035, 1.0 / 0.04, 632);
        eprintln!("largest relative compression-derivative deviation: {worst:e}");
        assert!(worst < 1e-7, "{worst:e}");
    }

    #[test]
    fn point_contact_has_negative_transverse_stiffness() {
        // Analytic: moving the contact sideways by s from the axis gives
        // x = R0 - sqrt(rho^2 + s^2), so d2x/ds2 = -1/rho at s = 0. For a back actuator (axis z)
        // the prismatic x joint q1 is such a sideways motion: the energy F x has a transverse
        // stiffness -F/rho (a membrane pushing on a point is a ball on a dome).
        let m = HeadNeck::thesis();
        let s = m.forward(&Coordinates::zeros());
        let g = nominal_geometry()[7];
        let c = compression(&s, &g, 0.03, 1.0 / 0.035);
        assert!((c.hessian[(0, 0)] + c.inverse_distance).abs() < 1e-12);
        // On the axis, |p_nu - p_0| = R0 - (delta - stroke) = 35 - (30 - 25) mm.
        assert!((c.inverse_distance - 1.0 / 0.030).abs() < 1e-9);
        assert!(c.gradient[0].abs() < 1e-15);
    }

    #[test]
    fn test_law_sensitivities_match_differences() {
        // Expected: central differences in u of delta(u) and kappa(u) (Eq. 5-9).
        let a = Actuator::A2Neg;
        let h = 1e-6;
        let law = LinearSpring::uniform(0.7);
        let mut lp = law;
        let mut lm = law;
        lp.input[a.index()] += h;
        lm.input[a.index()] -= h;
        let s = law.input_sensitivity(a, 0.01);
        let dd = (lp.free_deflection(a) - lm.free_deflection(a)) / (2.0 * h);
        let dk = (lp.sphere_curvature(a) - lm.sphere_curvature(a)) / (2.0 * h);
        assert!((s.free_deflection - dd).abs() < 1e-8);
        assert!((s.sphere_curvature - dk).abs() < 1e-6 * dk.abs());
    }

    /// Largest deviation of `compression`'s gradient and Hessian from central differences
    /// (h = 1e-6) of `x(q)` and of the gradient over 100 random configurations (a third of the
    /// kinematic test range) on tilted axes, relative to the column size for the Hessian; and
    /// the largest `|x|` seen.
    fn derivative_deviation(delta: f64, kappa: f64, seed: u64) -> (f64, f64) {
        let m = HeadNeck::thesis();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let tilt = Rotation3::from_euler_angles(0.1, -0.2, 0.15);
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        let mut largest: f64 = 0.0;
        for _ in 0..100 {
            let q = crate::neck::tests::random_q(&mut rng) / 3.0;
            for g0 in nominal_geometry() {
                let g = ActuatorGeometry {
                    axis: tilt * g0.axis,
                    ..g0
                };
                let c = compression(&m.forward(&q), &g, delta, kappa);
                largest = largest.max(c.compression.abs());
                for i in 0..5 {
                    let mut qp = q;
                    let mut qm = q;
                    qp[i] += h;
                    qm[i] -= h;
                    let cp = compression(&m.forward(&qp), &g, delta, kappa);
                    let cm = compression(&m.forward(&qm), &g, delta, kappa);
                    let dx = (cp.compression - cm.compression) / (2.0 * h);
                    worst = worst.max((c.gradient[i] - dx).abs());
                    let dg = (cp.gradient - cm.gradient) / (2.0 * h);
                    worst = worst.max((c.hessian.column(i) - dg).abs().max() / (1.0 + dg.amax()));
                }
            }
        }
        (worst, largest)
    }

    #[test]
    fn flat_and_nearly_flat_membranes_have_exact_derivatives() {
        // A piston at u = 0 gives a flat membrane (delta = 0, kappa = 0, Table 7-1 allows it).
        // Expected: central differences (h = 1e-6) as in the curved case, at kappa = 0 and at
        // kappa = 1e-9 1/m (R0 = 1e6 km), both with delta = 0 and with delta = 5 mm.
        for delta in [0.0, 0.005] {
            for kappa in [0.0, 1e-9] {
                let (worst, largest) = derivative_deviation(delta, kappa, 633);
                eprintln!("delta {delta}, kappa {kappa:e}: deviation {worst:e}, |x| <= {largest}");
                assert!(largest.is_finite() && largest > 1e-3);
                assert!(worst < 1e-7, "delta {delta}, kappa {kappa:e}: {worst:e}");
            }
        }
    }

    #[test]
    fn flat_membrane_is_the_plane_of_eq_6_33_and_the_limit_of_tiny_curvature() {
        // kappa = 0: x = delta - (p_nu - p_mu) . r_0 (the plane through the apex; Eq. 6-33's
        // on-axis form, analytic), force along r_0, no transverse curvature (Hessian = the
        // kinematic term only). kappa = 1e-9 1/m: the sphere's x differs from the plane by
        // about the sagitta kappa |w_perp|^2 / 2 and its normal by about kappa |w_perp|
        // (analytic, first order in kappa; w_perp the contact's offset across the axis).
        let m = HeadNeck::thesis();
        let mut rng = ChaCha8Rng::seed_from_u64(934);
        let tilt = Rotation3::from_euler_angles(-0.12, 0.07, 0.2);
        for _ in 0..50 {
            let q = crate::neck::tests::random_q(&mut rng);
            let s = m.forward(&q);
            for g0 in nominal_geometry() {
                let g = ActuatorGeometry {
                    axis: tilt * g0.axis,
                    ..g0
                };
                for delta in [0.0, 0.012] {
                    let c = compression(&s, &g, delta, 0.0);
                    let plane = delta - (c.contact - g.base).dot(&g.axis);
                    assert!((c.compression - plane).abs() < 1e-15, "{c:?}");
                    assert!((c.normal - g.axis).amax() < 1e-15);
                    assert_eq!(c.inverse_distance, 0.0);
                    assert!((c.compression + c.stroke - delta).abs() < 1e-15);
                    let t = compression(&s, &g, delta, 1e-9);
                    let wp = (c.offset - c.offset.dot(&g.axis) * g.axis).norm();
                    let sagitta = 0.5e-9 * wp * wp;
                    assert!(
                        (c.compression - t.compression - sagitta).abs() < 1e-3 * sagitta + 1e-16
                    );
                    assert!((t.normal - c.normal).norm() < 1.001e-9 * wp + 1e-16);
                    assert!((t.gradient - c.gradient).amax() < 1e-9);
                    assert!((t.hessian - c.hessian).amax() < 1e-9 * (1.0 + c.hessian.amax()));
                }
            }
        }
    }

    #[test]
    fn curvature_form_is_the_sphere_of_eq_6_32() {
        // Independent implementation: the centre form of Fig. 6-4 / Eq. (6-32),
        // p_0 = p_mu + (delta - R0) r_0, x = R0 - |p_nu - p_0|, n = (p_nu - p_0)/|p_nu - p_0|,
        // at R0 = 40 mm and 3 m (curved and shallow domes).
        let m = HeadNeck::thesis();
        let mut rng = ChaCha8Rng::seed_from_u64(935);
        for _ in 0..50 {
            let q = crate::neck::tests::random_q(&mut rng) / 2.0;
            let s = m.forward(&q);
            for g in nominal_geometry() {
                for r0 in [0.04, 3.0] {
                    let delta = 0.03;
                    let c = compression(&s, &g, delta, 1.0 / r0);
                    let d = c.contact - (g.base + (delta - r0) * g.axis);
                    assert!((c.compression - (r0 - d.norm())).abs() < 1e-14 * r0.max(1.0));
                    assert!((c.normal - d / d.norm()).amax() < 1e-14);
                    assert!((c.inverse_distance - 1.0 / d.norm()).abs() < 1e-12 / d.norm());
                }
            }
        }
    }

    #[test]
    fn input_derivatives_match_differences_in_deflection_and_curvature() {
        // Expected: central differences (h = 1e-7 m in delta, 1e-5 1/m in kappa; the formula
        // holds for kappa < 0 too, so the difference is central also at kappa = 0) of x and of
        // dx/dq at fixed q, through Compression::input_derivatives with (1, 0) and (0, 1).
        let m = HeadNeck::thesis();
        let mut rng = ChaCha8Rng::seed_from_u64(936);
        let tilt = Rotation3::from_euler_angles(0.1, -0.2, 0.15);
        let mut worst: f64 = 0.0;
        for _ in 0..30 {
            let q = crate::neck::tests::random_q(&mut rng) / 3.0;
            let s = m.forward(&q);
            for g0 in nominal_geometry() {
                let g = ActuatorGeometry {
                    axis: tilt * g0.axis,
                    ..g0
                };
                for (delta, kappa) in [(0.0, 0.0), (0.02, 0.0), (0.02, 1e-9), (0.03, 25.0)] {
                    let c = compression(&s, &g, delta, kappa);
                    let (dxd, dgd) = c.input_derivatives(1.0, 0.0);
                    let (dxk, dgk) = c.input_derivatives(0.0, 1.0);
                    let hd = 1e-7;
                    let (p, n) = (
                        compression(&s, &g, delta + hd, kappa),
                        compression(&s, &g, delta - hd, kappa),
                    );
                    worst = worst.max((dxd - (p.compression - n.compression) / (2.0 * hd)).abs());
                    worst = worst.max((dgd - (p.gradient - n.gradient) / (2.0 * hd)).amax());
                    let hk = 1e-5;
                    let (p, n) = (
                        compression(&s, &g, delta, kappa + hk),
                        compression(&s, &g, delta, kappa - hk),
                    );
                    // dx/dkappa is of size |w_perp|^2 / 2 ~ 1e-3 m^2.
                    worst = worst.max((dxk - (p.compression - n.compression) / (2.0 * hk)).abs());
                    worst = worst.max((dgk - (p.gradient - n.gradient) / (2.0 * hk)).amax());
                }
            }
        }
        eprintln!("largest input-derivative deviation {worst:e}");
        assert!(worst < 1e-7, "{worst:e}");
    }

    #[test]
    fn compression_derivative_in_u_at_a_flat_membrane_is_the_one_sided_difference() {
        // At u = 0 (flat membrane) the input cannot go lower: expected a forward difference
        // (h = 1e-8, truncation O(h) ~ 1e-8 relative) of x(q, u) of the test law, against
        // dx/du = (n.r_0) delta' + (dx/dkappa) kappa' with delta' = delta_max and
        // kappa' = 2 delta_max / R^2 (d/du of Eq. 5-9 at delta = 0).
        let m = HeadNeck::thesis();
        let mut rng = ChaCha8Rng::seed_from_u64(937);
        let law = LinearSpring::uniform(0.0);
        let h = 1e-8;
        let mut up = law;
        up.input = PerActuator::repeat(h);
        let mut worst: f64 = 0.0;
        for _ in 0..30 {
            let q = crate::neck::tests::random_q(&mut rng) / 3.0;
            let s = m.forward(&q);
            for (g, a) in nominal_geometry().iter().zip(Actuator::ALL) {
                assert_eq!(law.sphere_curvature(a), 0.0);
                let sens = law.input_sensitivity(a, 0.0);
                assert!((sens.sphere_curvature - 2.0 * 0.05 / (0.03 * 0.03)).abs() < 1e-12);
                let c = compression(&s, g, law.free_deflection(a), law.sphere_curvature(a));
                let (dx, dg) = c.input_derivatives(sens.free_deflection, sens.sphere_curvature);
                let cu = compression(&s, g, up.free_deflection(a), up.sphere_curvature(a));
                let fd = (cu.compression - c.compression) / h;
                let fdg = (cu.gradient - c.gradient) / h;
                worst = worst.max((dx - fd).abs() / dx.abs().max(1e-3));
                worst = worst.max((dg - fdg).amax() / (1.0 + dg.amax()));
            }
        }
        eprintln!("dx/du at u = 0 vs forward difference: {worst:e}");
        assert!(worst < 1e-6, "{worst:e}");
    }
}
