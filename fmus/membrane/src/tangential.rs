//! Tangential stiffness k_t of a membrane whose contact patch sticks to the contact surface
//! (derivation in `docs/contact.md`, "Tangential stiffness of a stuck patch").
//!
//! **k_t is the second variation of the membrane's own total potential** about its
//! axisymmetric no-slip state (Sec. 5-5-3, Eqs. 5-18..5-25), in the cos(theta) mode that a
//! tangential shift s of the stuck patch excites ([`mode1_stiffness`]): the lobe between the
//! patch edge (material point rho*, displaced by s) and the clamp ring (fixed) takes the
//! displacement field `a(rho) cos(theta) e_r - b(rho) sin(theta) e_theta + c(rho) cos(theta)
//! e_z` that minimises the neo-Hookean strain energy less the pressure work; the minimum is
//! `k_t s^2 / 2`. At fixed air mass the first-order volume change of this mode vanishes, so the
//! gas enters only through `-P d2V`. Every mechanism is in it: the re-orientation of the lobe's
//! meridional and hoop tension, the change of lobe span, the in-surface shear of the lobe
//! material, its out-of-plane tilt. The no-slip tables carry it as `K = k_t / (E h0)` over their
//! grid ([`crate::tables::ContactTable::tangential`]), computed from the same shooting
//! solutions as the pressure and volume; at run time `k_t = E h0 K(D/R, a/R)`.
//!
//! The first-order strip model ([`strip_parts`]: the lobe as independent strips of edge tension
//! `N_a = P rho`, rho the radius of a circular arc tangent to the plane at the edge) gives the
//! closed form `pi a P (3 l^2 + d^2) / (2 d l)` (l = R - a): re-orientation plus span change
//! only. It is 24 % (side) to 48 % (back) below the independent 3D membrane model at the Table
//! 5-7 working points, the mode-1 linearisation 2-5 % above it (`docs/contact.md`). The strip
//! form remains what the geometric membrane model (Sec. 5-5-2, no tables) uses.

use std::f64::consts::PI;

use crate::actuator::{Actuator, ActuatorState};
use crate::error::MembraneError;
use crate::params::{ActuatorParams, Model};
use crate::physical::{meridian_rhs, Meridian, Profile};

/// Floor of the gap d and of the lobe span l, as a fraction of R. 0.05 is the smallest plate
/// distance D/R of the default tables ([`crate::TableSpec`]); closer than that the actuator
/// itself holds its state ([`crate::InflatedMembrane::state_extended`]), and the floors keep
/// the formula finite (it grows as 1/d and 1/l) for a membrane pressed flat or a lobe that has
/// vanished. Inside the thesis' working range (d 5-15 mm, a/R < 0.9) they never act.
pub const LOBE_FLOOR: f64 = 0.05;

/// The tangential stiffness of a stuck patch: the strip model's two mechanisms and, with the
/// physical no-slip tables, the mode-1 linearisation that [`TangentialStiffness::total`] is.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TangentialStiffness {
    /// k_t of the mode-1 linearisation of the no-slip state, E h0 K(D/R, a/R) \[N/m\]
    /// ([`mode1_stiffness`] through the tables); `None` for the geometric model (no tables).
    pub mode1: Option<f64>,
    /// Re-orientation of the lobe tension at the patch edge, pi a N_a / l.
    pub reorientation: f64,
    /// Change of the lobe span, pi a dN_a/dl.
    pub span: f64,
    /// Patch edge tension N_a = P rho \[N/m\].
    pub edge_tension: f64,
    /// Meridional radius rho of the lobe at the patch edge \[m\].
    pub lobe_radius: f64,
}

impl TangentialStiffness {
    /// k_t \[N/m\]: the mode-1 linearisation where the tables have it, else the strip model's
    /// reorientation + span.
    pub fn total(&self) -> f64 {
        self.mode1.unwrap_or(self.strip())
    }

    /// The strip model's k_t = reorientation + span \[N/m\].
    pub fn strip(&self) -> f64 {
        self.reorientation + self.span
    }
}

/// Meridional radius \[m\] of a circular arc tangent to the contact plane at the patch edge and
/// through the clamp ring a gap `gap` below it, `span` = R - a away: (l^2 + d^2) / (2 d).
pub fn lobe_radius(span: f64, gap: f64) -> f64 {
    (span * span + gap * gap) / (2.0 * gap)
}

/// The strip model of a stuck patch's tangential stiffness \[N/m\], with its parts (no
/// `mode1`); all zero without contact (a = 0 or P <= 0).
pub fn strip_parts(params: &ActuatorParams, state: &ActuatorState) -> TangentialStiffness {
    let (a, p) = (state.contact_radius, state.pressure);
    if !(a > 0.0 && p > 0.0) {
        return TangentialStiffness::default();
    }
    let floor = LOBE_FLOOR * params.radius;
    let span = (params.radius - a).max(floor);
    let gap = state.gap.max(floor);
    let rho = lobe_radius(span, gap);
    let n = p * rho;
    TangentialStiffness {
        mode1: None,
        reorientation: PI * a * n / span,
        span: PI * a * p * span / gap,
        edge_tension: n,
        lobe_radius: rho,
    }
}

/// The strip model's closed form k_t = pi a P (3 l^2 + d^2) / (2 d l) \[N/m\] (l = R - a); 0
/// without contact.
pub fn strip_stiffness(params: &ActuatorParams, state: &ActuatorState) -> f64 {
    strip_parts(params, state).strip()
}

/// The tangential stiffness of `act`'s stuck patch in `state`, with the strip model's parts:
/// `mode1` from the tables of the physical no-slip model (the frictionless model's patch does
/// not stick: 0), none for the geometric model. All zero without contact.
pub fn tangential_parts(act: &Actuator, state: &ActuatorState) -> TangentialStiffness {
    let params = act.params();
    let mut parts = strip_parts(params, state);
    let touching = state.contact_radius > 0.0 && state.pressure > 0.0;
    parts.mode1 = match (act.model(), act.tables()) {
        (Model::Geometric, _) | (_, None) => None,
        (Model::PhysicalFrictionless, _) => Some(0.0),
        (Model::PhysicalNoSlip, Some(t)) => Some(if touching {
            params.youngs_modulus
                * params.thickness
                * t.contact.tangential(
                    state.gap / params.radius,
                    state.contact_radius / params.radius,
                )
        } else {
            0.0
        }),
    };
    parts
}

/// Tangential stiffness k_t \[N/m\] of `act`'s stuck contact patch in `state`: the force
/// -k_t s that the membrane puts on the contact surface for a small tangential shift s of the
/// patch ([`tangential_parts`]). 0 without contact.
pub fn tangential_stiffness(act: &Actuator, state: &ActuatorState) -> f64 {
    tangential_parts(act, state).total()
}

/// Finite elements along the lobe's material coordinate in [`mode1_stiffness`] (uniform in
/// rho): K changes by 0.1 % from 16 to 80 elements at the Table 5-7 working points.
pub const MODE1_ELEMENTS: usize = 16;
/// Points of the theta quadrature (trapezoidal, exact for the cos / sin products of degree
/// 2 that the second variation is made of, and for the finite difference's degree-4 terms).
const MODE1_THETA: usize = 6;
/// Gauss-Legendre points per element.
const GAUSS3: [(f64, f64); 3] = [
    (-0.774_596_669_241_483_4, 5.0 / 9.0),
    (0.0, 8.0 / 9.0),
    (0.774_596_669_241_483_4, 5.0 / 9.0),
];
/// RK4 steps of the meridian between two consecutive evaluation points.
const MODE1_RK4_STEPS: usize = 24;
/// Step of the central differences of the element energies (dimensionless displacement).
const MODE1_FD_STEP: f64 = 1e-4;

/// The base state at one point of the lobe: material coordinate rho, radius r, height z above
/// the contact plane and dr/drho, dz/drho (dimensionless, lengths / R).
#[derive(Debug, Clone, Copy)]
struct LobePoint {
    rho: f64,
    r: f64,
    z: f64,
    dr: f64,
    dz: f64,
}

impl LobePoint {
    fn of(rho: f64, y: &Meridian) -> Self {
        let (lx, al, lp) = (y[0], y[1], y[2]);
        // Eq. (5-19): r = rho lambda_phi, dr/drho = lambda_xi cos(alpha), dz/drho = lambda_xi
        // sin(alpha).
        LobePoint {
            rho,
            r: rho * lp,
            z: y[3],
            dr: lx * al.cos(),
            dz: lx * al.sin(),
        }
    }
}

fn rk4(p: f64, rho0: f64, y0: Meridian, rho1: f64) -> Meridian {
    let h = (rho1 - rho0) / MODE1_RK4_STEPS as f64;
    let mut y = y0;
    let mut r = rho0;
    for _ in 0..MODE1_RK4_STEPS {
        let k1 = meridian_rhs(r, p, &y);
        let k2 = meridian_rhs(r + 0.5 * h, p, &(y + 0.5 * h * k1));
        let k3 = meridian_rhs(r + 0.5 * h, p, &(y + 0.5 * h * k2));
        let k4 = meridian_rhs(r + h, p, &(y + h * k3));
        y += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        r += h;
    }
    y
}

/// Total potential of one lobe element (dimensionless, / (E h0 R^2)) displaced by the mode-1
/// field with nodal amplitudes `d = [a0, b0, c0, a1, b1, c1]` (linear in rho): the
/// incompressible neo-Hookean energy W = (I1 - 3) / 6 per reference area (mu = E / 3, the
/// material of Eqs. 5-22/5-23; I1 = tr C + 1 / det C) less the pressure work p V, V the volume
/// between the membrane and the clamp plane (its lobe part -int z (x_rho x x_theta)_z).
fn element_potential(g: &[LobePoint; 3], h: f64, p: f64, d: &[f64; 6]) -> f64 {
    let mut total = 0.0;
    for (k, (xi, w)) in GAUSS3.iter().enumerate() {
        let q = g[k];
        let (n0, n1) = (0.5 * (1.0 - xi), 0.5 * (1.0 + xi));
        let (a, b, c) = (
            n0 * d[0] + n1 * d[3],
            n0 * d[1] + n1 * d[4],
            n0 * d[2] + n1 * d[5],
        );
        let (da, db, dc) = ((d[3] - d[0]) / h, (d[4] - d[1]) / h, (d[5] - d[2]) / h);
        let mut sum = 0.0;
        for m in 0..MODE1_THETA {
            let (st, ct) = (2.0 * PI * m as f64 / MODE1_THETA as f64).sin_cos();
            // In the local basis (e_r, e_theta, e_z):
            // x_rho = (r' + a' cos) e_r - b' sin e_theta + (z' + c' cos) e_z,
            // x_theta = (b - a) sin e_r + (r + (a - b) cos) e_theta - c sin e_z.
            let xr = [q.dr + da * ct, -db * st, q.dz + dc * ct];
            let xt = [(b - a) * st, q.r + (a - b) * ct, -c * st];
            let dot = |u: &[f64; 3], v: &[f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
            let c11 = dot(&xr, &xr);
            let c12 = dot(&xr, &xt) / q.rho;
            let c22 = dot(&xt, &xt) / (q.rho * q.rho);
            let det = c11 * c22 - c12 * c12;
            let energy = (c11 + c22 + 1.0 / det - 3.0) / 6.0;
            // (x_rho x x_theta) . e_z in the local basis (e_r x e_theta = e_z).
            let cross_z = xr[0] * xt[1] - xr[1] * xt[0];
            sum += energy * q.rho + p * (q.z + c * ct) * cross_z;
        }
        total += w * 0.5 * h * sum * 2.0 * PI / MODE1_THETA as f64;
    }
    total
}

/// `K = k_t / (E h0)` of the no-slip state `prof` (a [`crate::physical::Edge::NoSlip`]
/// solution): the second variation of the lobe's total potential in the cos(theta) mode, the
/// patch edge (material point rho*) translated by s along x with the patch (a = b = s, c = 0),
/// the clamp ring fixed (a = b = c = 0), minimised over the interior nodal amplitudes of
/// [`MODE1_ELEMENTS`] linear elements (the static condensation of the element Hessians, which
/// are central differences of [`element_potential`]). 0 without contact (a = 0).
pub fn mode1_stiffness(prof: &Profile) -> Result<f64, MembraneError> {
    mode1_stiffness_with(prof, MODE1_ELEMENTS)
}

/// [`mode1_stiffness`] on `n` elements.
pub fn mode1_stiffness_with(prof: &Profile, n: usize) -> Result<f64, MembraneError> {
    use nalgebra::DVector;
    if prof.a <= 0.0 {
        return Ok(0.0);
    }
    let hess = lobe_hessian(prof, n)?;
    let bad = |detail: String| MembraneError::Integration {
        what: "mode-1 tangential stiffness",
        detail,
    };
    // Node 0: a = b = s, c = 0; node n fixed; the rest free: the Schur complement on s.
    let interior: Vec<usize> = (3..3 * n).collect();
    let edge = [0usize, 1];
    let m = interior.len();
    let h_ii = nalgebra::DMatrix::from_fn(m, m, |x, z| hess[(interior[x], interior[z])]);
    let h_is = DVector::from_fn(m, |x, _| edge.iter().map(|&k| hess[(interior[x], k)]).sum());
    let h_ss: f64 = edge
        .iter()
        .flat_map(|&i| edge.iter().map(move |&j| (i, j)))
        .map(|(i, j)| hess[(i, j)])
        .sum();
    let sol = h_ii
        .lu()
        .solve(&h_is)
        .ok_or_else(|| bad("singular lobe Hessian".into()))?;
    let k = h_ss - h_is.dot(&sol);
    if !k.is_finite() {
        return Err(bad(format!("K = {k}")));
    }
    Ok(k)
}

/// The Hessian of the lobe's total potential over the nodal amplitudes (a, b, c) of nodes
/// 0..=n (node 0 the patch edge rho*, node n the clamp ring), at the no-slip state `prof`.
fn lobe_hessian(prof: &Profile, n: usize) -> Result<nalgebra::DMatrix<f64>, MembraneError> {
    use nalgebra::DMatrix;
    let (p, rs) = (prof.p, prof.rho_star);
    let bad = |detail: String| MembraneError::Integration {
        what: "mode-1 tangential stiffness",
        detail,
    };
    if !(rs > 0.0 && rs < 1.0) {
        return Err(bad(format!("contact edge rho* = {rs} outside (0, 1)")));
    }
    let h = (1.0 - rs) / n as f64;
    // The base state at each element's Gauss points, integrating Eq. (5-19) from the edge
    // (lambda_xi = the shot stretch, alpha = 0, lambda_phi = a / rho*, z = 0).
    let mut y = Meridian::new(prof.stretch, 0.0, prof.a / rs, 0.0, 0.0);
    let mut at = rs;
    let mut elements = Vec::with_capacity(n);
    for e in 0..n {
        let left = rs + e as f64 * h;
        let mut pts = [LobePoint::of(at, &y); 3];
        for (k, (xi, _)) in GAUSS3.iter().enumerate() {
            let rho = left + 0.5 * h * (1.0 + xi);
            y = rk4(p, at, y, rho);
            at = rho;
            pts[k] = LobePoint::of(rho, &y);
        }
        y = rk4(p, at, y, left + h);
        at = left + h;
        elements.push(pts);
    }
    if !y.iter().all(|v| v.is_finite()) || y[0] <= 0.0 || y[2] <= 0.0 {
        return Err(bad("the meridian left the physical domain".into()));
    }
    // Assemble the Hessian over the nodal amplitudes (a, b, c) of nodes 0..=n.
    let ndof = 3 * (n + 1);
    let mut hess = DMatrix::<f64>::zeros(ndof, ndof);
    let eps = MODE1_FD_STEP;
    for (e, g) in elements.iter().enumerate() {
        let f = |d: &[f64; 6]| element_potential(g, h, p, d);
        for i in 0..6 {
            for j in i..6 {
                let mut val = 0.0;
                for (si, sj, sign) in [
                    (1.0, 1.0, 1.0),
                    (1.0, -1.0, -1.0),
                    (-1.0, 1.0, -1.0),
                    (-1.0, -1.0, 1.0),
                ] {
                    let mut d = [0.0; 6];
                    d[i] += si * eps;
                    d[j] += sj * eps;
                    val += sign * f(&d);
                }
                let hij = val / (4.0 * eps * eps);
                let (gi, gj) = (3 * e + i, 3 * e + j);
                hess[(gi, gj)] += hij;
                if i != j {
                    hess[(gj, gi)] += hij;
                }
            }
        }
    }
    Ok(hess)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A state with only the fields k_t reads set.
    fn state(p: f64, a: f64, gap: f64) -> ActuatorState {
        ActuatorState {
            pressure: p,
            force: p * PI * a * a,
            stiffness: 0.0,
            stiffness_pressure: 0.0,
            stiffness_area: 0.0,
            free_deflection: gap + 1e-3,
            sphere_curvature: 0.0,
            contact_radius: a,
            contact_area: PI * a * a,
            compression: 1e-3,
            gap,
            membrane_volume: 0.0,
            total_volume: 0.0,
            gas_volume: 0.0,
            relief_open: false,
            base_plate_force: 0.0,
        }
    }

    #[test]
    fn lobe_arc_is_tangent_at_the_edge_and_passes_through_the_ring() {
        // Analytic geometry: the centre of the arc sits rho below the edge point (a, d) (tangent
        // to the plane there), so the ring point (R, 0) must lie at distance rho from it.
        let (r, d) = (39.3e-3, 10e-3);
        for a in [5e-3, 20e-3, 33e-3] {
            let rho = lobe_radius(r - a, d);
            let dist = (r - a).hypot(0.0 - (d - rho));
            assert!((dist / rho - 1.0).abs() < 1e-12, "a {a}: {dist} vs {rho}");
        }
    }

    #[test]
    fn closed_form_is_the_first_order_strip_model() {
        // Independent numerical check of both mechanisms: lobe strips from the shifted edge
        // points (a cos t + s, a sin t) to their ring points (R cos t, R sin t), each pulling the
        // patch with N(l_t) = P rho(l_t, d) per unit edge length along its plan direction
        // (l_t = the strip's plan span). The x-force, integrated by the midpoint rule over
        // 4000 strips and differentiated by a central difference in s, must equal -k_t.
        let prm = ActuatorParams::side_optimal();
        let (p, d) = (6.0e3, 10e-3);
        for a in [10e-3, 24e-3] {
            let force = |s: f64| {
                let n = 4000;
                let mut fx = 0.0;
                for i in 0..n {
                    let t = 2.0 * PI * (i as f64 + 0.5) / n as f64;
                    let (ex, ey) = (
                        prm.radius * t.cos() - a * t.cos() - s,
                        (prm.radius - a) * t.sin(),
                    );
                    let l = ex.hypot(ey);
                    fx += p * lobe_radius(l, d) * ex / l * a * 2.0 * PI / n as f64;
                }
                fx
            };
            let h = 1e-6;
            let k_num = -(force(h) - force(-h)) / (2.0 * h);
            let k = strip_stiffness(&prm, &state(p, a, d));
            assert!(
                (k_num / k - 1.0).abs() < 1e-6,
                "a {a}: strips {k_num} vs {k}"
            );
        }
    }

    #[test]
    fn vanishes_linearly_with_the_contact_and_scales_with_pressure() {
        // Limits of the closed form: k_t / a -> pi P (3 R^2 + d^2) / (2 d R) as a -> 0, and
        // k_t is proportional to P at a fixed geometry (N_a = P rho).
        let prm = ActuatorParams::back_optimal();
        let (p, d, r) = (4.0e3, 12e-3, prm.radius);
        assert_eq!(strip_stiffness(&prm, &state(p, 0.0, d)), 0.0);
        assert_eq!(strip_stiffness(&prm, &state(0.0, 0.02, d)), 0.0);
        let limit = PI * p * (3.0 * r * r + d * d) / (2.0 * d * r);
        let a = 1e-7;
        let k = strip_stiffness(&prm, &state(p, a, d));
        assert!((k / a / limit - 1.0).abs() < 1e-5, "{} vs {limit}", k / a);
        let k1 = strip_stiffness(&prm, &state(p, 0.03, d));
        let k2 = strip_stiffness(&prm, &state(2.5 * p, 0.03, d));
        assert!((k2 / k1 - 2.5).abs() < 1e-12);
    }

    #[test]
    fn smooth_in_the_state_inside_the_floors() {
        // Finite differences: the derivative of the closed form with l = R - a (dl/da = -1),
        // d k_t/d a = pi P (3 l^2 + d^2)/(2 d l) - pi a P (3 l^2 - d^2)/(2 d l^2), against a
        // central difference of the function itself.
        let prm = ActuatorParams::side_optimal();
        let (p, d, r) = (5.0e3, 9e-3, prm.radius);
        let a = 0.02;
        let l = r - a;
        let exact = PI * p * (3.0 * l * l + d * d) / (2.0 * d * l)
            - PI * a * p * (3.0 * l * l - d * d) / (2.0 * d * l * l);
        let h = 1e-7;
        let fd = (strip_stiffness(&prm, &state(p, a + h, d))
            - strip_stiffness(&prm, &state(p, a - h, d)))
            / (2.0 * h);
        assert!((fd / exact - 1.0).abs() < 1e-6, "{fd} vs {exact}");
    }

    /// The no-slip state of the side working point (Table 5-7 side set, 10 mm gap, 15 N:
    /// a = 27.34 mm), from the shooting solution.
    fn side_working_point() -> Profile {
        use crate::physical::{self, Contact};
        let r = 39.3e-3;
        physical::contact_path(Contact::NoSlip, 10e-3 / r, &[27.34e-3 / r], 8).unwrap()[0]
    }

    #[test]
    fn lobe_hessian_is_symmetric_and_annihilates_the_rigid_translation() {
        // Exact property of the total potential: translating the whole lobe (edge and ring) in
        // the plane changes neither the strain energy nor the enclosed volume, so H t = 0 for
        // t = (a, b, c) = (1, 1, 0) at every node; and a Hessian is symmetric.
        let prof = side_working_point();
        let n = 8;
        let h = lobe_hessian(&prof, n).unwrap();
        let t = nalgebra::DVector::from_fn(3 * (n + 1), |i, _| if i % 3 == 2 { 0.0 } else { 1.0 });
        let ht = &h * &t;
        let scale = h.amax();
        assert!(ht.amax() < 1e-6 * scale, "{} vs {scale}", ht.amax());
        assert!((&h - h.transpose()).amax() < 1e-9 * scale);
    }

    #[test]
    fn mode1_stiffness_converges_in_the_elements_and_vanishes_without_contact() {
        // Mesh convergence of the discretisation (16 elements, the code's, against 64), and
        // K = 0 for a free membrane (no patch).
        let prof = side_working_point();
        let k16 = mode1_stiffness_with(&prof, 16).unwrap();
        let k64 = mode1_stiffness_with(&prof, 64).unwrap();
        assert!((k16 / k64 - 1.0).abs() < 2e-3, "{k16} vs {k64}");
        let mut free = prof;
        free.a = 0.0;
        assert_eq!(mode1_stiffness(&free).unwrap(), 0.0);
    }

    #[test]
    #[cfg_attr(
        debug_assertions,
        ignore = "needs --release: generates the full tables"
    )]
    fn working_points_of_table_5_7() {
        // The Table 5-7 sets at the reference forces (side 15 N, back 22.57 / 20.20 N) at the
        // 10 mm stroke, no-slip tables: prints k_t beside k. Checked: the arc's edge tension
        // P rho against the exact one of the shooting solution at the same (D, a),
        // E h0 T_xi(lambda_xi, a / rho*) (Eq. 5-22), within 10 % (the arc's assumption).
        use crate::physical::{self, tension_xi, Contact};
        use crate::{Actuator, MechanicsTables, TableSpec};
        use std::sync::Arc;
        let tables =
            Arc::new(MechanicsTables::generate(Contact::NoSlip, &TableSpec::default()).unwrap());
        let gap = 10e-3;
        for (name, prm, force) in [
            ("side", ActuatorParams::side_optimal(), 15.0),
            ("back", ActuatorParams::back_optimal(), 22.57),
            ("back", ActuatorParams::back_optimal(), 20.20),
        ] {
            let act = Actuator::physical(prm.clone(), tables.clone()).unwrap();
            let f = |u: f64| act.state_at_gap(u, gap, act.nominal_gas()).unwrap().force - force;
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..50 {
                let mid = 0.5 * (lo + hi);
                if f(mid) < 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let st = act
                .state_at_gap(0.5 * (lo + hi), gap, act.nominal_gas())
                .unwrap();
            let kt = tangential_parts(&act, &st);
            let (d, a) = (gap / prm.radius, st.contact_radius / prm.radius);
            let prof = physical::contact_path(Contact::NoSlip, d, &[a], 8).unwrap()[0];
            let exact =
                prm.youngs_modulus * prm.thickness * tension_xi(prof.stretch, a / prof.rho_star);
            println!(
                "{name} {force} N at {gap} m: P {:.0} Pa, a {:.2} mm, k {:.0} N/m, k_t {:.0} N/m \
                 (re-orientation {:.0}, span {:.0}), k_t/k {:.3}, N_a arc {:.1} N/m, exact {:.1} N/m",
                st.pressure,
                1e3 * st.contact_radius,
                st.stiffness,
                kt.total(),
                kt.reorientation,
                kt.span,
                kt.total() / st.stiffness,
                kt.edge_tension,
                exact
            );
            assert!(
                (kt.edge_tension / exact - 1.0).abs() < 0.10,
                "{name}: {} vs {exact}",
                kt.edge_tension
            );
        }
    }
}
