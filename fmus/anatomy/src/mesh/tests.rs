//! Tests of the mesh: the ray-triangle intersection, the contacts on the analytic surface,
//! and the bounding-volume hierarchy against the brute-force cast, bit for bit.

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

/// Analytic intersection of a ray with the head ellipsoid of `shape` (smallest positive root).
fn head_hit(shape: &Shape, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
    let head = Ellipsoid {
        centre: shape.head_centre,
        semi_axes: shape.head_semi_axes,
    };
    crate::test_support::ellipsoid_hit(&head, o, d)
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
            let t = head_hit(&mesh.shape, &layout[i].base, &layout[i].axis).unwrap();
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
    // Mirror symmetry of the side pairs, to the f32 grid the vertices lie on (one unit in
    // the last place of f32 at 0.25 m: 1.5e-8 m; mirrored vertices can round apart by one).
    for i in 0..3 {
        let (a, b) = (c[i].point, c[i + 3].point);
        let tol = 3e-8;
        assert!(
            (a.x + b.x).abs() < tol && (a.y - b.y).abs() < tol && (a.z - b.z).abs() < tol,
            "{a:?} vs {b:?}"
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

/// `check(origin, dir)` on the rays of `bvh_cast_is_the_brute_force_cast_bit_for_bit`:
/// from the actuator bases towards the head with random directions around their axes, from
/// random points around and inside the head in random directions (rays that enter and
/// leave the surface several times), along the coordinate axes, and through vertices and
/// edge midpoints of `mesh` (hits shared by several triangles).
fn rays(mesh: &TriMesh, mut check: impl FnMut(Vector3<f64>, Vector3<f64>)) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut unit = || {
        let v: Vector3<f64> = Vector3::new(
            rng.gen_range(-1.0f64..1.0),
            rng.gen_range(-1.0f64..1.0),
            rng.gen_range(-1.0f64..1.0),
        );
        v / v.norm().max(1e-3)
    };
    for pl in &thesis_layout() {
        for _ in 0..50 {
            check(pl.base, pl.axis + 0.2 * unit());
        }
    }
    for _ in 0..400 {
        check(unit() * 0.15, unit() * 0.7);
    }
    // Directions along the axes (zero components: infinite slabs in the box test).
    for k in 0..60 {
        let mut d = Vector3::zeros();
        d[k % 3] = if k % 2 == 0 { 1.0 } else { -0.5 };
        check(unit() * 0.1, d);
    }
    // Through vertices and edge midpoints, from outside and from the centre of the box.
    let (lo, hi) = union(mesh.vertices.iter().map(|v| (*v, *v)));
    let centre = (lo + hi) / 2.0;
    for (j, tri) in mesh.triangles.iter().enumerate().step_by(7) {
        let [a, b, _] = tri.map(|i| mesh.vertices[i as usize]);
        for target in [a, (a + b) / 2.0] {
            let from = if j % 2 == 0 {
                centre
            } else {
                target + 0.3 * (target - centre).normalize()
            };
            check(from, target - from);
        }
    }
}

#[test]
fn bvh_cast_is_the_brute_force_cast_bit_for_bit() {
    // Expected: TriMesh::cast (every triangle tested), identical in t, point and normal
    // (or both missing), on the head and neck of the thesis mesh, also after the neck
    // parameters moved the vertices (as patient::Parameters::mesh does).
    // And with the hierarchy of the thesis mesh mapped (FastMesh::map_y) instead of one
    // built on the stretched mesh, for a longer and a shorter neck.
    let thesis = HeadNeckMesh::thesis();
    let thesis_fast = FastMesh::new(&thesis);
    let mut cases = vec![(thesis.clone(), FastMesh::new(&thesis))];
    for (shift, scale) in [(0.012, 1.06), (-0.03, 0.7)] {
        let mut stretched = thesis.clone();
        for v in &mut stretched.head.vertices {
            v.y += shift;
        }
        for v in &mut stretched.neck.vertices {
            v.y *= scale;
        }
        let mapped = thesis_fast.map_y(|y| y + shift, |y| y * scale);
        // (Here the same tree and boxes as built on the stretched mesh; in general the
        // tree may differ, the hits may not.)
        eprintln!("mapped == built: {}", mapped == FastMesh::new(&stretched));
        cases.push((stretched.clone(), FastMesh::new(&stretched)));
        cases.push((stretched, mapped));
    }
    let (mut n, mut hits) = (0, 0);
    for (mesh, fast) in &cases {
        for (m, f) in [(&mesh.head, &fast.head), (&mesh.neck, &fast.neck)] {
            rays(m, |o, d| {
                let a = m.cast(&o, &d);
                let b = f.cast(m, &o, &d);
                assert_eq!(a, b, "ray {o:?} + t {d:?}");
                n += 1;
                hits += a.is_some() as usize;
            });
        }
    }
    eprintln!("{n} rays, {hits} hits");
    assert!(hits > n / 4 && hits < n);
}

#[test]
fn bvh_cast_breaks_ties_as_the_brute_force_cast() {
    // A mesh whose every triangle appears twice (the same vertices in the same order, so
    // every hit is a tie in t bit for bit): the brute-force cast takes the lower index
    // (its strict `<`), and so must the BVH, whose leaves hold the two copies in any order
    // and the copies of one triangle possibly in different leaves (equal centroids).
    // Expected: the same (t, index) as TriMesh::nearest, and the index that of the first
    // copy; again with the copies' halves swapped (the tie then goes to the other half).
    let base = HeadNeckMesh::thesis().head;
    let n = base.triangles.len();
    let mut twice = base.clone();
    twice.triangles.extend_from_slice(&base.triangles);
    let mut swapped = twice.clone();
    swapped.triangles.rotate_left(n);
    for mesh in [&twice, &swapped] {
        let bvh = Bvh::new(mesh);
        let (mut rays_cast, mut ties) = (0, 0);
        rays(mesh, |o, d| {
            let a = mesh.nearest(&o, &d);
            assert_eq!(a, bvh.nearest(mesh, &o, &d), "ray {o:?} + t {d:?}");
            assert_eq!(a.map(|(t, k)| (t, k % n)), base.nearest(&o, &d));
            assert!(a.is_none_or(|(_, k)| k < n));
            rays_cast += 1;
            ties += a.is_some() as usize;
        });
        assert!(ties > rays_cast / 4, "{ties} ties of {rays_cast} rays");
    }
    // The copies do land in different leaves (else the test would not test the tie-break
    // across leaves): some triangle's two copies are in two leaves.
    let bvh = Bvh::new(&twice);
    let mut leaf = vec![usize::MAX; 2 * n];
    for (li, node) in bvh.nodes.iter().enumerate() {
        if node.children.is_none() {
            for &k in &bvh.order[node.first..node.first + node.count] {
                leaf[k] = li;
            }
        }
    }
    assert!((0..n).any(|k| leaf[k] != leaf[k + n]));
}

#[test]
fn fast_contacts_are_the_brute_force_contacts_bit_for_bit() {
    // Expected: contacts (every triangle tested) at body offsets and head poses around the
    // reference, identical to FastMesh::contacts.
    let m = HeadNeck::thesis();
    let mesh = HeadNeckMesh::thesis();
    let fast = FastMesh::new(&mesh);
    let layout = thesis_layout();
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
        (
            Pose::new(-0.02, 0.03, 0.03, 0.004, 0.008, -0.003),
            Coordinates::zeros(),
        ),
    ] {
        let a = contacts(&m, &mesh, &layout, &pb, &q);
        let b = fast.contacts(&m, &mesh, &layout, &pb, &q);
        assert_eq!(a, b, "{pb:?} {q:?}");
        assert!(a.is_ok());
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
