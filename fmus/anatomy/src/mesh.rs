//! A parametric head-and-neck surface and the contact points of the actuators on it, found by
//! casting each actuator's axis onto the posed surface (Section 7-5-1b, Fig. 7-2) with the
//! Moller-Trumbore ray-triangle intersection (ref. 75).
//!
//! The thesis imports a generic head model (ref. 74) scaled to its dimensions; that mesh is not
//! available, so the surface is generated here:
//! * head: an ellipsoid, breadth 152 mm (Table 6-1), AP length 190 mm and height 230 mm
//!   (assumptions for a median male), centred at `(0, 190, 10) mm`, carried by the skull;
//! * neck: an elliptic cylinder around the cervical spine, 120 mm wide and 110 mm deep,
//!   centred at `z = 0`, from `y = -30 mm` to `y = 170 mm` (assumptions), carried rigidly by
//!   link C2 (the neck is really a deformable tube; for the contacts it moves with C2).
//!
//! All Table 5-2 points lie within 10 mm of this surface.
//!
//! Data flow: layout (device frame) + body offset + `q` -> rays in the body frame -> each ray
//! taken into the reference coordinates of the head and neck parts (inverse link motion) ->
//! nearest hit -> [`Contact`] (an [`ActuatorGeometry`] for the equilibrium, plus the surface
//! normal). A hit on the neck below the C3-C2 joint is assigned to the lower-neck link.

use crate::actuator::{Actuator, ActuatorGeometry, Placement, COUNT};
use crate::neck::{Coordinates, HeadNeck, Link, C3_C2_POINT};
use crate::pose::{transform_from_pose, Pose};
use nalgebra::Vector3;

/// Moller-Trumbore ray-triangle intersection (ref. 75): the ray parameter `t > 0` with
/// `origin + t dir` inside the triangle, and the barycentric `(u, v)`.
pub fn ray_triangle(
    origin: &Vector3<f64>,
    dir: &Vector3<f64>,
    v0: &Vector3<f64>,
    v1: &Vector3<f64>,
    v2: &Vector3<f64>,
) -> Option<(f64, f64, f64)> {
    const EPS: f64 = 1e-14;
    let e1 = v1 - v0;
    let e2 = v2 - v0;
    let p = dir.cross(&e2);
    let det = e1.dot(&p);
    if det.abs() < EPS {
        return None; // parallel to the plane, or a degenerate triangle
    }
    let inv = 1.0 / det;
    let s = origin - v0;
    let u = s.dot(&p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let qv = s.cross(&e1);
    let v = dir.dot(&qv) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(&qv) * inv;
    (t > EPS).then_some((t, u, v))
}

/// The two parts of the surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Part {
    Head,
    Neck,
}

/// A triangle mesh of one part, in reference coordinates (`q = 0`), outward-oriented.
#[derive(Debug, Clone, PartialEq)]
pub struct TriMesh {
    pub vertices: Vec<Vector3<f64>>,
    pub triangles: Vec<[u32; 3]>,
}

/// Nearest hit of a ray on a mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Ray parameter (distance for a unit direction).
    pub t: f64,
    /// Hit point.
    pub point: Vector3<f64>,
    /// Outward unit normal of the triangle hit.
    pub normal: Vector3<f64>,
}

impl TriMesh {
    /// Nearest intersection of the ray with the mesh (brute force over all triangles).
    pub fn cast(&self, origin: &Vector3<f64>, dir: &Vector3<f64>) -> Option<Hit> {
        let mut best: Option<(f64, usize)> = None;
        for (k, tri) in self.triangles.iter().enumerate() {
            let [a, b, c] = tri.map(|i| self.vertices[i as usize]);
            if let Some((t, _, _)) = ray_triangle(origin, dir, &a, &b, &c) {
                if best.is_none_or(|(bt, _)| t < bt) {
                    best = Some((t, k));
                }
            }
        }
        best.map(|(t, k)| {
            let [a, b, c] = self.triangles[k].map(|i| self.vertices[i as usize]);
            Hit {
                t,
                point: origin + t * dir,
                normal: (b - a).cross(&(c - a)).normalize(),
            }
        })
    }

    /// Orient every triangle so that its normal points away from `inside(centroid)`.
    fn orient(&mut self, inside: impl Fn(&Vector3<f64>) -> Vector3<f64>) {
        for tri in &mut self.triangles {
            let [a, b, c] = tri.map(|i| self.vertices[i as usize]);
            let n = (b - a).cross(&(c - a));
            let centroid = (a + b + c) / 3.0;
            if n.dot(&(centroid - inside(&centroid))) < 0.0 {
                tri.swap(1, 2);
            }
        }
    }
}

/// Shape of the generated head and neck (all in m, reference coordinates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shape {
    /// Centre of the head ellipsoid.
    pub head_centre: Vector3<f64>,
    /// Semi-axes of the head ellipsoid (x = half breadth, y = half height, z = half length).
    pub head_semi_axes: Vector3<f64>,
    /// Semi-axes of the neck cylinder in x and z.
    pub neck_semi_axes: (f64, f64),
    /// AP position of the neck axis.
    pub neck_z: f64,
    /// Bottom and top of the neck cylinder.
    pub neck_y: (f64, f64),
}

impl Default for Shape {
    /// See the module note: breadth from Table 6-1, the rest assumed.
    fn default() -> Self {
        Shape {
            head_centre: Vector3::new(0.0, 0.190, 0.010),
            head_semi_axes: Vector3::new(crate::neck::HEAD_BREADTH / 2.0, 0.115, 0.095),
            neck_semi_axes: (0.060, 0.055),
            neck_z: 0.0,
            neck_y: (-0.030, 0.170),
        }
    }
}

/// The head-and-neck surface.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadNeckMesh {
    pub shape: Shape,
    pub head: TriMesh,
    pub neck: TriMesh,
}

impl HeadNeckMesh {
    /// Generate the surface with `n` segments around (>= 8); the head gets `n / 2` latitude
    /// bands, the neck 8 rings.
    pub fn generate(shape: Shape, n: usize) -> Self {
        let n = n.max(8);
        let nlat = n / 2;
        let c = shape.head_centre;
        let r = shape.head_semi_axes;
        let mut head = TriMesh {
            vertices: Vec::new(),
            triangles: Vec::new(),
        };
        for i in 0..=nlat {
            let phi = -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * i as f64 / nlat as f64;
            for j in 0..n {
                let lam = std::f64::consts::TAU * j as f64 / n as f64;
                head.vertices.push(
                    c + Vector3::new(
                        r.x * phi.cos() * lam.cos(),
                        r.y * phi.sin(),
                        r.z * phi.cos() * lam.sin(),
                    ),
                );
            }
        }
        let idx = |i: usize, j: usize| (i * n + j % n) as u32;
        for i in 0..nlat {
            for j in 0..n {
                if i > 0 {
                    head.triangles
                        .push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
                }
                if i + 1 < nlat {
                    head.triangles
                        .push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
                }
            }
        }
        head.orient(|_| c);
        let (ax, az) = shape.neck_semi_axes;
        let rings = 8;
        let mut neck = TriMesh {
            vertices: Vec::new(),
            triangles: Vec::new(),
        };
        for i in 0..=rings {
            let y = shape.neck_y.0 + (shape.neck_y.1 - shape.neck_y.0) * i as f64 / rings as f64;
            for j in 0..n {
                let lam = std::f64::consts::TAU * j as f64 / n as f64;
                neck.vertices.push(Vector3::new(
                    ax * lam.cos(),
                    y,
                    shape.neck_z + az * lam.sin(),
                ));
            }
        }
        for i in 0..rings {
            for j in 0..n {
                neck.triangles
                    .push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
                neck.triangles
                    .push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
            }
        }
        let nz = shape.neck_z;
        neck.orient(|p| Vector3::new(0.0, p.y, nz));
        HeadNeckMesh { shape, head, neck }
    }

    /// The default shape with 64 segments around (sagitta of the facets < 0.2 mm).
    pub fn thesis() -> Self {
        Self::generate(Shape::default(), 64)
    }
}

/// Where an actuator touches the posed head and neck.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Geometry for the equilibrium (body frame; contact in reference coordinates of `link`).
    pub geometry: ActuatorGeometry,
    /// Contact point, body frame.
    pub point: Vector3<f64>,
    /// Outward surface normal at the contact, body frame.
    pub normal: Vector3<f64>,
    /// Stroke: distance from the base plate to the contact along the axis, m.
    pub stroke: f64,
    /// Angle between the inward normal and the axis, rad: the inclination of the contact
    /// surface (Fig. 5-3's `theta` for the back pair).
    pub inclination: f64,
}

/// Why no contact was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshError {
    #[error("the axis of actuator {0} misses the head and neck; the body offset or head pose is too large, or the layout does not face the head")]
    Miss(&'static str),
    #[error("body offset or q is not finite")]
    NotFinite,
}

/// Contact points of all actuators for a head at `q` on a body offset by `body_offset`
/// (the body's pose in the device frame, Section 7-5-1). The layout is in the device frame.
pub fn contacts(
    model: &HeadNeck,
    mesh: &HeadNeckMesh,
    layout: &[Placement; COUNT],
    body_offset: &Pose,
    q: &Coordinates,
) -> Result<[Contact; COUNT], MeshError> {
    if !(body_offset.iter().all(|x| x.is_finite()) && q.iter().all(|x| x.is_finite())) {
        return Err(MeshError::NotFinite);
    }
    let hb_inv = transform_from_pose(body_offset).inverse();
    let s = model.forward(q);
    let g_skull = s.link_motion(Link::Skull.index());
    let g_c2 = s.link_motion(Link::C2.index());
    let g_low = s.link_motion(Link::LowerNeck.index());
    let mut out = Vec::with_capacity(COUNT);
    for (i, pl) in layout.iter().enumerate() {
        let base = hb_inv.transform_point(&pl.base.into()).coords;
        let axis = hb_inv.rotation * pl.axis;
        let cast = |g: &crate::pose::Transform, m: &TriMesh| {
            let gi = g.inverse();
            let o = gi.transform_point(&base.into()).coords;
            let d = gi.rotation * axis;
            m.cast(&o, &d)
        };
        let head = cast(&g_skull, &mesh.head);
        let neck = cast(&g_c2, &mesh.neck);
        let (link, hit, g) = match (head, neck) {
            (Some(h), Some(n)) if n.t < h.t => (Link::C2, n, g_c2),
            (Some(h), _) => (Link::Skull, h, g_skull),
            (None, Some(n)) => (Link::C2, n, g_c2),
            (None, None) => return Err(MeshError::Miss(Actuator::ALL[i].name())),
        };
        let point = g.transform_point(&hit.point.into()).coords;
        let normal = g.rotation * hit.normal;
        let (link, contact) = if link == Link::C2 && hit.point.y < C3_C2_POINT.y {
            (
                Link::LowerNeck,
                g_low.inverse().transform_point(&point.into()).coords,
            )
        } else {
            (link, hit.point)
        };
        out.push(Contact {
            geometry: ActuatorGeometry {
                base,
                axis,
                link,
                contact,
            },
            point,
            normal,
            stroke: (point - base).dot(&axis),
            inclination: (-normal.dot(&axis)).clamp(-1.0, 1.0).acos(),
        });
    }
    Ok(out.try_into().expect("one contact per actuator"))
}

/// The [`ActuatorGeometry`] of each contact.
pub fn geometry(contacts: &[Contact; COUNT]) -> [ActuatorGeometry; COUNT] {
    contacts.map(|c| c.geometry)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actuator::thesis_layout;

    #[test]
    fn moller_trumbore_hits_inside_and_misses_outside() {
        // Analytic: the unit triangle in z = 0, ray from (0.2, 0.3, 1) straight down hits at
        // t = 1 with barycentric (u, v) = (0.2, 0.3).
        let (a, b, c) = (Vector3::zeros(), Vector3::x(), Vector3::y());
        let o = Vector3::new(0.2, 0.3, 1.0);
        let d = -Vector3::z();
        let (t, u, v) = ray_triangle(&o, &d, &a, &b, &c).unwrap();
        assert!((t - 1.0).abs() < 1e-15 && (u - 0.2).abs() < 1e-15 && (v - 0.3).abs() < 1e-15);
        assert!(ray_triangle(&Vector3::new(0.8, 0.3, 1.0), &d, &a, &b, &c).is_none());
        assert!(ray_triangle(&o, &Vector3::z(), &a, &b, &c).is_none()); // behind the origin
        assert!(ray_triangle(&o, &Vector3::x(), &a, &b, &c).is_none()); // parallel
    }

    /// Analytic intersection of a ray with the ellipsoid of `shape` (smallest positive root).
    fn ellipsoid_hit(shape: &Shape, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let r = shape.head_semi_axes;
        let oo = (o - shape.head_centre).component_div(&r);
        let dd = d.component_div(&r);
        let (a, b, c) = (dd.dot(&dd), 2.0 * oo.dot(&dd), oo.dot(&oo) - 1.0);
        let disc = b * b - 4.0 * a * c;
        (disc >= 0.0).then(|| (-b - disc.sqrt()) / (2.0 * a))
    }

    #[test]
    fn head_contacts_lie_on_the_analytic_ellipsoid() {
        // Expected: the analytic ray-ellipsoid intersection; the facets of a 64-segment mesh
        // are within 0.2 mm of it (sagitta 95 mm * (1 - cos(pi/64)) = 0.11 mm).
        let m = HeadNeck::thesis();
        let mesh = HeadNeckMesh::thesis();
        let layout = thesis_layout();
        let c = contacts(&m, &mesh, &layout, &Pose::zeros(), &Coordinates::zeros()).unwrap();
        for (i, ct) in c.iter().enumerate() {
            let a = Actuator::ALL[i];
            eprintln!(
                "{}: link {:?}, contact {:?} mm, stroke {:.1} mm, inclination {:.1} deg",
                a.name(),
                ct.geometry.link,
                (ct.point * 1e3).as_slice(),
                ct.stroke * 1e3,
                ct.inclination.to_degrees()
            );
            // On the axis of the actuator.
            let off = (ct.point - layout[i].base).cross(&layout[i].axis).norm();
            assert!(off < 1e-12);
            if ct.geometry.link == Link::Skull {
                let t = ellipsoid_hit(&mesh.shape, &layout[i].base, &layout[i].axis).unwrap();
                assert!(
                    (ct.stroke - t).abs() < 2e-4,
                    "{}: {} vs {}",
                    a.name(),
                    ct.stroke,
                    t
                );
            }
        }
        // The links follow from the surface hit, as decided in the actuator module.
        for (i, l) in [
            Link::C2,
            Link::Skull,
            Link::Skull,
            Link::C2,
            Link::Skull,
            Link::Skull,
            Link::Skull,
            Link::Skull,
        ]
        .into_iter()
        .enumerate()
        {
            assert_eq!(c[i].geometry.link, l, "{}", Actuator::ALL[i].name());
            assert_eq!(layout[i].link, l);
        }
        // Mirror symmetry of the side pairs.
        for i in 0..3 {
            let (a, b) = (c[i].point, c[i + 3].point);
            assert!(
                (a.x + b.x).abs() < 1e-12 && (a.y - b.y).abs() < 1e-12 && (a.z - b.z).abs() < 1e-12
            );
        }
    }

    #[test]
    fn a_body_offset_moves_the_contacts() {
        // Shift the body 5 mm posterior (-z) in the device: in the body frame the side axes run
        // 5 mm further anterior, so the side contacts move to z + 5 mm on the surface; a 1 deg
        // yaw changes every contact.
        let m = HeadNeck::thesis();
        let mesh = HeadNeckMesh::thesis();
        let layout = thesis_layout();
        let c0 = contacts(&m, &mesh, &layout, &Pose::zeros(), &Coordinates::zeros()).unwrap();
        let off = Pose::new(0.0, 0.0, 0.0, 0.0, 0.0, -0.005);
        let c1 = contacts(&m, &mesh, &layout, &off, &Coordinates::zeros()).unwrap();
        for i in 0..6 {
            assert!((c1[i].point.z - c0[i].point.z - 0.005).abs() < 1e-12);
            assert!((c1[i].point - c0[i].point).norm() > 0.005 - 1e-12);
        }
        // Back actuators: the axis is along z, the base moves 5 mm closer, same surface point.
        for i in 6..8 {
            assert!((c1[i].point - c0[i].point).norm() < 1e-12);
            assert!((c1[i].stroke - c0[i].stroke + 0.005).abs() < 1e-12);
        }
        let yaw = Pose::new(0.0, 0.0, 1f64.to_radians(), 0.0, 0.0, 0.0);
        let c2 = contacts(&m, &mesh, &layout, &yaw, &Coordinates::zeros()).unwrap();
        for i in 0..8 {
            assert!((c2[i].point - c0[i].point).norm() > 1e-4, "{i}");
        }
    }

    #[test]
    fn contacts_follow_the_head_pose() {
        // Rotating the head (q5, extension) moves the contacts, and each contact stays on the
        // posed surface: its reference coordinates, posed again, give the same point.
        let m = HeadNeck::thesis();
        let mesh = HeadNeckMesh::thesis();
        let layout = thesis_layout();
        let q = Coordinates::new(0.002, -0.003, 0.02, -0.03, 0.05);
        let c = contacts(&m, &mesh, &layout, &Pose::zeros(), &q).unwrap();
        let s = m.forward(&q);
        for ct in &c {
            let p = s.point(ct.geometry.link.index(), &ct.geometry.contact);
            assert!((p - ct.point).norm() < 1e-12);
        }
    }
}
