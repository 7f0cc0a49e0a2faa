//! The back of the head and the back pair A4, A5 as Section 5-2 and Fig. 5-3 describe them
//! (Eq. 5-8), selectable beside the generated head ([`BackShape`]). [`BackShape::Thesis`] moves
//! the pair's heights to Fig. 5-3's arms about the CoG and adds an occiput
//! ([`crate::mesh::Shape::occiput`]) with Fig. 5-3's inclinations, leaving A1..A3's contacts
//! as they are. Derivation and figures: `docs/actuator_layout.md` (the back pair).

use crate::actuator::{thesis_layout, Placement, COUNT};
use crate::mesh::{Ellipsoid, HeadNeckMesh, Shape};
use crate::neck::HeadNeck;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Fig. 5-3's inclination of the contact surface at A4 (`theta2`), rad.
pub const A4_INCLINATION: f64 = 12.5 * std::f64::consts::PI / 180.0;
/// Fig. 5-3's inclination of the contact surface at A5 (`theta1`), rad.
pub const A5_INCLINATION: f64 = 18.8 * std::f64::consts::PI / 180.0;
/// Fig. 5-3's height of A4's contact below the head's CoG (`L2`), m.
pub const A4_ARM: f64 = 0.0413;
/// Fig. 5-3's height of A5's contact above the head's CoG (`L1`), m.
pub const A5_ARM: f64 = 0.0595;
/// Fig. 5-3's force on A4 (`F2`), N.
pub const A4_FORCE: f64 = 26.5;
/// Fig. 5-3's force on A5 (`F1`), N.
pub const A5_FORCE: f64 = 17.8;

/// Which back of the head, and which heights of the back pair, the model uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub enum BackShape {
    /// The generated head ellipsoid ([`crate::mesh`]) and Table 5-2's heights.
    #[default]
    Generated,
    /// Fig. 5-3's back (module note): the back pair at Fig. 5-3's arms from the CoG and an
    /// occiput with its inclinations there.
    Thesis,
}

impl BackShape {
    /// The head-neck surface: [`HeadNeckMesh::thesis`] for `Generated`; with the occiput of
    /// [`thesis_occiput`] for `Thesis`.
    pub fn mesh(self, model: &HeadNeck) -> HeadNeckMesh {
        match self {
            BackShape::Generated => HeadNeckMesh::thesis(),
            BackShape::Thesis => HeadNeckMesh::generate(
                Shape {
                    occiput: Some(thesis_occiput(model)),
                    ..Shape::default()
                },
                64,
            ),
        }
    }

    /// The layout of Table 5-2 ([`thesis_layout`]); for `Thesis` with A4 and A5 at Fig. 5-3's
    /// arms below and above the CoG of `model` at `q = 0`.
    pub fn layout(self, model: &HeadNeck) -> [Placement; COUNT] {
        let mut l = thesis_layout();
        if self == BackShape::Thesis {
            let cog = model.cog_reference().y;
            l[6].point.y = cog - A4_ARM;
            l[7].point.y = cog + A5_ARM;
            for p in &mut l[6..] {
                p.base = p.point - crate::actuator::BASE_STANDOFF * p.axis;
            }
        }
        l
    }
}

/// The occiput of [`BackShape::Thesis`] for `model` (module note): the ellipsoid whose
/// sagittal section `z(y) = z_c - c sqrt(1 - ((y - y_c) / b)^2)` has slope `dz/dy =
/// -tan(theta_A4)` at A4's height and `+tan(theta_A5)` at A5's, with `c` the head's AP
/// semi-axis; the breadth 140 mm and the centre 1 mm behind the head's (assumptions).
pub fn thesis_occiput(model: &HeadNeck) -> Ellipsoid {
    let head = Shape::default();
    let c = head.head_semi_axes.z;
    let cog = model.cog_reference().y;
    let (y4, y5) = (cog - A4_ARM, cog + A5_ARM);
    let (t4, t5) = (A4_INCLINATION.tan(), A5_INCLINATION.tan());
    // On the ellipse, slope s at u = (y - y_c) / b: s = (c / b) u / sqrt(1 - u^2), so
    // u = k s / sqrt(1 + k^2 s^2) with k = b / c; the two contacts then lie
    // b (u5 - u4) apart, increasing in b: bisection for the spacing y5 - y4.
    let u = |b: f64, s: f64| {
        let k = b / c;
        k * s / (1.0 + k * k * s * s).sqrt()
    };
    let spacing = |b: f64| b * (u(b, t5) + u(b, t4));
    let (mut lo, mut hi) = (0.01, 10.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if spacing(mid) < y5 - y4 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let b = 0.5 * (lo + hi);
    Ellipsoid {
        centre: Vector3::new(0.0, y4 + b * u(b, t4), head.head_centre.z - 0.001),
        semi_axes: Vector3::new(0.070, b, c),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::contacts;
    use crate::neck::{Coordinates, Link};
    use crate::pose::Pose;

    use common::DEG;

    /// Analytic intersection of the ray `o + t d` with an ellipsoid (smallest positive root).
    fn ellipsoid_hit(e: &Ellipsoid, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let oo = (o - e.centre).component_div(&e.semi_axes);
        let dd = d.component_div(&e.semi_axes);
        let (a, b, c) = (dd.dot(&dd), 2.0 * oo.dot(&dd), oo.dot(&oo) - 1.0);
        let disc = b * b - 4.0 * a * c;
        (disc >= 0.0).then(|| (-b - disc.sqrt()) / (2.0 * a))
    }

    #[test]
    fn the_occiput_has_fig_5_3_slopes_at_the_back_pair_heights() {
        // Independent of the construction (which inverts the parametric slope): implicit
        // differentiation of ((y - y_c)/b)^2 + ((z - z_c)/c)^2 = 1 on the posterior branch,
        // dz/dy = -(c/b)^2 (y - y_c) / (z - z_c), at the heights y_cog - L2 and y_cog + L1.
        let m = HeadNeck::thesis();
        let o = thesis_occiput(&m);
        let (b, c) = (o.semi_axes.y, o.semi_axes.z);
        let cog = m.cog_reference().y;
        for (y, theta) in [
            (cog - A4_ARM, A4_INCLINATION),
            (cog + A5_ARM, A5_INCLINATION),
        ] {
            let u = (y - o.centre.y) / b;
            let z = o.centre.z - c * (1.0 - u * u).sqrt();
            let slope = -(c / b).powi(2) * (y - o.centre.y) / (z - o.centre.z);
            eprintln!(
                "y {:.1} mm: z {:.1} mm, inclination {:.6} deg",
                y * 1e3,
                z * 1e3,
                slope.atan().abs() / DEG
            );
            assert!((slope.atan().abs() - theta).abs() < 1e-9);
        }
        eprintln!(
            "occiput centre {:.2?} mm, semi-axes {:.2?} mm",
            (o.centre * 1e3).as_slice(),
            (o.semi_axes * 1e3).as_slice()
        );
    }

    #[test]
    fn thesis_back_contacts_match_fig_5_3() {
        // The thesis' back geometry (docs/contact.md, decision 3; the forces are the patient
        // crate's test): at the reference (no body offset, q = 0) the back pair's contacts,
        // ray cast on the mesh, are on the skull with the surface inclinations of Fig. 5-3
        // (theta2 = 12.5 deg at A4, theta1 = 18.8 deg at A5) within 1 deg, and at its arms
        // below / above the CoG (L2 = 41.3 mm, L1 = 59.5 mm) within 2 mm.
        let m = HeadNeck::thesis();
        let back = BackShape::Thesis;
        let c = contacts(
            &m,
            &back.mesh(&m),
            &back.layout(&m),
            &Pose::zeros(),
            &Coordinates::zeros(),
        )
        .unwrap();
        let cog = m.cog_reference().y;
        let checks = [
            (6, A4_INCLINATION, cog - c[6].point.y, A4_ARM),
            (7, A5_INCLINATION, c[7].point.y - cog, A5_ARM),
        ];
        for (i, theta, arm, thesis_arm) in checks {
            eprintln!(
                "a{}: contact {:.2?} mm on {:?}, inclination {:.3} deg (thesis {:.1}), arm {:.2} mm (thesis {:.1})",
                i - 2,
                (c[i].point * 1e3).as_slice(),
                c[i].geometry.link,
                c[i].inclination / DEG,
                theta / DEG,
                arm * 1e3,
                thesis_arm * 1e3
            );
            assert_eq!(c[i].geometry.link, Link::Skull);
            assert!((c[i].inclination - theta).abs() < 1.0 * DEG);
            assert!((arm - thesis_arm).abs() < 0.002);
        }
        // The generated head misses both (the reason for the option): 26.5 / 21.6 deg and
        // arms 47.7 / 53.3 mm (the anatomy::actuator note).
        let g = BackShape::Generated;
        let c = contacts(
            &m,
            &g.mesh(&m),
            &g.layout(&m),
            &Pose::zeros(),
            &Coordinates::zeros(),
        )
        .unwrap();
        assert!((c[6].inclination - A4_INCLINATION).abs() > 10.0 * DEG);
        assert!(((cog - c[6].point.y) - A4_ARM).abs() > 0.006);
    }

    #[test]
    fn the_side_actuators_touch_where_they_did() {
        // A1..A3 on both sides: the same contacts, bit for bit, on the thesis back as on the
        // generated head, at the reference and at body offsets and head poses around it
        // (the occiput stays inside the head and neck along their axes); the margin by which
        // it does (the analytic ray-occiput distance beyond the hit) printed.
        let m = HeadNeck::thesis();
        let (g, t) = (BackShape::Generated, BackShape::Thesis);
        let (mg, mt) = (g.mesh(&m), t.mesh(&m));
        let (lg, lt) = (g.layout(&m), t.layout(&m));
        let occiput = thesis_occiput(&m);
        let mut margin = f64::INFINITY;
        for (pb, q) in [
            (Pose::zeros(), Coordinates::zeros()),
            (
                Pose::new(0.0, 0.0, 0.01, 0.002, -0.002, 0.0),
                Coordinates::new(0.001, 0.0, 0.01, 0.0, -0.02),
            ),
            (
                Pose::new(0.01, -0.01, -0.05, -0.007, 0.006, 0.002),
                Coordinates::new(0.002, -0.003, 0.02, -0.03, 0.05),
            ),
        ] {
            let a = contacts(&m, &mg, &lg, &pb, &q).unwrap();
            let b = contacts(&m, &mt, &lt, &pb, &q).unwrap();
            for i in 0..6 {
                assert_eq!(a[i], b[i], "side actuator {i} at {pb:?} {q:?}");
            }
            if q == Coordinates::zeros() {
                for pl in &lg[..6] {
                    let t = ellipsoid_hit(&occiput, &pl.base, &pl.axis).unwrap_or(f64::INFINITY);
                    let hit = a
                        .iter()
                        .find(|c| (c.geometry.base - pl.base).norm() < 1e-12);
                    margin = margin.min(t - hit.unwrap().stroke);
                }
            }
        }
        eprintln!(
            "side axes meet the occiput at least {:.1} mm beyond their contacts",
            margin * 1e3
        );
        assert!(margin > 0.003);
    }

    #[test]
    fn the_occiput_is_the_back_of_the_head_along_the_midline() {
        // Rays along +z at x = 0 from behind, every 5 mm from 120 to 295 mm high: the mesh hit
        // lies outside the head ellipsoid (analytic), i.e. on the occiput, by the printed
        // margins.
        let m = HeadNeck::thesis();
        let mesh = BackShape::Thesis.mesh(&m);
        let head = Ellipsoid {
            centre: mesh.shape.head_centre,
            semi_axes: mesh.shape.head_semi_axes,
        };
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for k in 0..36 {
            let o = Vector3::new(0.0, 0.120 + 0.005 * k as f64, -0.2);
            let d = Vector3::z();
            let t = mesh.head.cast(&o, &d).unwrap().t;
            let gap = ellipsoid_hit(&head, &o, &d).map_or(f64::INFINITY, |th| th - t);
            lo = lo.min(gap);
            hi = hi.max(gap);
        }
        eprintln!(
            "occiput outside the head ellipsoid by {:.2} .. {:.2} mm",
            lo * 1e3,
            hi * 1e3
        );
        assert!(lo > 0.0003);
    }
}
