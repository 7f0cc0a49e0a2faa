//! Derivatives of the nominal model against re-evaluation (central differences), with the
//! geometric membranes (no tables: fast in debug builds).
use super::*;
use crate::{MembraneModel, Membranes};
use anatomy::actuator::COUNT;
use anatomy::equilibrium::Problem;
use anatomy::placement::place_head;
use anatomy::placement::CcPlacement;
use nalgebra::Vector3;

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

/// The central difference (step `h`) of `f` along component `j` of `x`.
fn central<X, T>(x: &X, j: usize, h: f64, f: impl Fn(&X) -> T) -> T
where
    X: Copy + std::ops::IndexMut<usize, Output = f64>,
    T: std::ops::Sub<Output = T> + std::ops::Div<f64, Output = T>,
{
    let (mut xp, mut xm) = (*x, *x);
    xp[j] += h;
    xm[j] -= h;
    (f(&xp) - f(&xm)) / (2.0 * h)
}

/// The nominal patient with a neck 10 % longer (the first fraction of Eq. 7-40).
fn longer_neck(p: &Patient) -> Patient {
    p.with_parameters(Parameters {
        neck_length_scale: 1.1,
        ..p.parameters
    })
    .unwrap()
}

#[test]
fn the_linearisation_and_the_refit_take_a_stable_equilibrium_not_a_saddle() {
    // The nominal (neck scale 1) patient under the pistons of Eq. (7-38) fitted to a neck
    // 10 % longer (the first fraction of Eq. 7-40), searched from the head bent 0.25 rad
    // in the last joint (where that longer-necked plant holds it, roughly): the solver
    // converges to a saddle (precondition, asserted). Expected: `equilibrium_near`
    // (linearisation) and `output_with_parameters` (refit) answer with a stable
    // equilibrium (smallest Hessian eigenvalue > 0, and a search started there stays
    // there to 1e-9); the step check's `equilibrium_point_near` still refuses the saddle
    // start (it asks for a continuous path, unchanged).
    let p = patient();
    let longer = longer_neck(&p);
    let u = longer.reference().unwrap().input;
    let cfg = p.configure(&Pose::zeros()).unwrap();
    let zero = Vector3::zeros();
    let start = Joints::new(0.0, -0.01, -0.01, 0.0, 0.25);
    let saddle = p
        .solve_from(&cfg, &Pose::zeros(), &u, &zero, &start)
        .unwrap()
        .equilibrium;
    assert!(saddle.stability_margin() < 0.0, "precondition: a saddle");
    let eq = p
        .equilibrium_near(&Pose::zeros(), &Pose::zeros(), &u, &start)
        .unwrap();
    let again = p
        .solve_from(&cfg, &Pose::zeros(), &u, &zero, &eq.q)
        .unwrap()
        .equilibrium;
    eprintln!(
        "saddle {:.4?} (margin {:.2}); linearised at {:.4?} (margin {:.2})",
        saddle.q.as_slice(),
        saddle.stability_margin(),
        eq.q.as_slice(),
        again.stability_margin()
    );
    assert!(again.stability_margin() > 0.0);
    assert!((again.q - eq.q).amax() < 1e-9);
    let nominal = Nominal::new(p.clone());
    let eq_n = nominal
        .equilibrium_near(&Pose::zeros(), &Pose::zeros(), &u, &start)
        .unwrap();
    assert!((eq_n.q - eq.q).amax() < 1e-12);
    let ui = controller::input(&Pose::zeros(), &u);
    let x_start = controller::state(&Pose::zeros(), &Pose::zeros(), &start);
    let y = p
        .output_with_parameters(&x_start, &ui, &p.nominal_parameters())
        .unwrap();
    let y_stable = p.output(
        &controller::state(&Pose::zeros(), &Pose::zeros(), &eq.q),
        &ui,
    );
    assert!((y - y_stable).amax() < 1e-9);
    assert!(p
        .equilibrium_point_near(&Pose::zeros(), &Pose::zeros(), &u, &start)
        .is_err());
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
        let fd = central(&u, j, h, |at| q(&couch, &body, at));
        worst = worst.max((eq.d_pistons.column(j) - fd).amax() / eq.d_pistons.amax());
    }
    eprintln!("d q/d u^m: relative deviation {worst:e}");
    assert!(worst < 1e-4, "{worst:e}");
    // d q / d u^c (rotations only act, through gravity): step 1e-5 rad.
    let mut worst: f64 = 0.0;
    for j in 0..6 {
        let fd = central(&couch, j, h, |at| q(at, &body, &u));
        worst = worst.max((eq.d_couch.column(j) - fd).amax() / eq.d_couch.amax());
    }
    eprintln!("d q/d u^c: relative deviation {worst:e}");
    assert!(worst < 1e-4, "{worst:e}");
    assert_eq!(eq.d_couch.columns(3, 3).amax(), 0.0);
    // d q / d p^b (implicit function theorem with the facet-plane re-cast) against
    // re-solving with the full placement and ray cast: step 1e-6 rad / m (within the
    // facets hit at this offset), with the CC location of Eq. (6-20) weighted and free.
    // Both differences carry the placement's convergence noise: solved from different
    // starts the placed head agrees to ~1e-15 (anatomy::placement's warm-start test),
    // ~1e-9 in a difference quotient; measured 7e-10 (Weighted). (Before the placement's
    // convergence test was made independent of its damping: 7e-5.)
    for cc in [CcPlacement::Weighted, CcPlacement::Free] {
        let mut p = p.clone();
        p.placement.cc = cc;
        let eq = p.equilibrium(&couch, &body, &u).unwrap();
        let q = |c: &Pose, b: &Pose, u: &Pistons| p.equilibrium(c, b, u).unwrap().q;
        let mut worst: f64 = 0.0;
        let h = 1e-6;
        for j in 0..6 {
            let fd = central(&body, j, h, |at| q(&couch, at, &u));
            worst = worst.max((eq.d_body.column(j) - fd).amax() / eq.d_body.amax());
        }
        eprintln!("{cc:?}: d q/d p^b: relative deviation {worst:e}");
        assert!(worst < 1e-7, "{cc:?}: {worst:e}");
    }
}

#[test]
fn fast_configuration_is_the_ray_cast_bit_for_bit() {
    // Expected: anatomy::mesh::contacts (brute force over all triangles) through
    // Patient::configure_exhaustive, identical to the accelerated cast (Patient::configure
    // with the patient's own FastMesh, configure_fast with another built for the same
    // mesh), at body offsets up to three standard deviations of Eq. (7-39) and beyond, for
    // the nominal neck and a longer one; and the Nominal wrapper's equilibrium and forces
    // identical to the patient's own.
    let p = patient();
    let longer = longer_neck(&p);
    for p in [&p, &longer] {
        let fast = FastMesh::new(&p.mesh);
        for pb in [
            Pose::zeros(),
            Pose::new(0.0, 0.0, 0.01, 0.002, -0.002, 0.0),
            Pose::new(0.01, -0.01, -0.05, -0.007, 0.006, 0.002),
            Pose::new(-0.02, 0.03, 0.03, 0.004, 0.008, -0.003),
        ] {
            let a = p.configure_exhaustive(&pb).unwrap();
            assert_eq!(a, p.configure(&pb).unwrap(), "{pb:?}");
            assert_eq!(a, p.configure_fast(&fast, &pb).unwrap(), "{pb:?}");
        }
    }
    let mut nominal = Nominal::new(p.clone());
    let mut p = p;
    let pb = Pose::new(0.0, 0.0, 0.01, 0.002, -0.002, 0.0);
    nominal.patient.body_offset = pb;
    p.body_offset = pb;
    let u = off_reference(&p);
    let a = p.equilibrium(&Pose::zeros(), &pb, &u).unwrap();
    let b = nominal.equilibrium(&Pose::zeros(), &pb, &u).unwrap();
    assert_eq!(a, b);
    assert_eq!(
        p.forces(&a.q, &u).unwrap(),
        nominal.forces(&a.q, &u).unwrap()
    );
}

#[test]
fn placement_sensitivity_matches_re_placing() {
    // Expected: central differences (step 1e-6 rad / m) of the placed head of Eq. (6-20)
    // re-solved by anatomy::placement::place_head, at the reference body offset and at an
    // Eq. (7-39)-sized one. Both carry the placement's convergence noise (step tolerance
    // 1e-12 -> ~1e-6 in a difference quotient with h = 1e-6).
    for cc in [CcPlacement::Weighted, CcPlacement::Free] {
        let mut p = patient();
        p.placement.cc = cc;
        for body in [
            Pose::zeros(),
            Pose::new(0.01, -0.005, 0.02, 0.003, -0.004, 0.001),
        ] {
            let cfg = p.configure(&body).unwrap();
            let d = p.placement_sensitivity(&cfg).unwrap();
            let placed = |b: &Pose| {
                place_head(&p.model, &p.device_centre, b, &cfg.placed, &p.placement)
                    .unwrap()
                    .q
            };
            let h = 1e-6;
            let mut worst: f64 = 0.0;
            for j in 0..6 {
                let fd = central(&body, j, h, placed);
                worst = worst.max((d.column(j) - fd).amax() / d.amax());
            }
            eprintln!(
                "{cc:?}: d q*/d p^b at {body:?}: relative deviation from re-placing {worst:e}"
            );
            assert!(worst < 1e-7, "{cc:?}: {worst:e}");
        }
    }
}

#[test]
fn body_jacobian_equals_central_differences_with_the_head_re_placed() {
    // Expected: the same implicit-function-theorem formula with the head re-placed by
    // Eq. (6-20) for each difference (`configure_near`, the placement solved again)
    // instead of placed to first order: in a central difference the placement's
    // second-order term cancels, so the two agree up to the placement's convergence
    // noise (step tolerance 1e-12, i.e. ~1e-7 relative in a quotient with h = 1e-6).
    // With the CC location weighted and free (Free once failed at 3.1e-6: the placement
    // stopped on a step shrunk by its damping, anatomy::placement's warm-start test).
    for cc in [CcPlacement::Weighted, CcPlacement::Free] {
        let mut p = patient();
        p.placement.cc = cc;
        let u = off_reference(&p);
        let couch = Pose::new(0.01, -0.02, 0.015, 0.0, 0.0, 0.0);
        let body = Pose::new(0.0, 0.0, 0.01, 0.001, -0.001, 0.0);
        let cfg = p.configure(&body).unwrap();
        let eq = p.equilibrium_with_jacobians(&cfg, &couch, &u).unwrap();
        let law = p.law(&u).unwrap();
        let zero = Vector3::zeros();
        let gradient = |b: &Pose| {
            let c = p.configure_near(&cfg, b).unwrap();
            Problem {
                model: &p.model,
                actuators: &c.geometry,
                law: &law,
                loads: p.loads(&couch, b, &zero),
                contact: &anatomy::contact::POINT,
            }
            .evaluate(&eq.q)
        };
        let hessian = gradient(&body).hessian;
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for j in 0..6 {
            let dg = central(&body, j, h, |at| gradient(at).gradient);
            let col = hessian.lu().solve(&(-dg)).unwrap();
            worst = worst.max((eq.d_body.column(j) - col).amax() / eq.d_body.amax());
        }
        eprintln!("{cc:?}: d q/d p^b vs central differences with the head re-placed: {worst:e}");
        assert!(worst < 1e-7, "{cc:?}: {worst:e}");
    }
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
    eprintln!("output Jacobian vs central differences: body, C2, skull {worst:e}; C5 {worst_c5:e}");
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
        let fd = central(&q, j, h, |at| p.forces(at, &u).unwrap().force);
        worst = worst.max((f.d_joints.column(j) - fd).amax() / f.d_joints.amax());
    }
    let h = 1e-5;
    for j in 0..COUNT {
        let fd = central(&u, j, h, |at| p.forces(&q, at).unwrap().force);
        worst = worst.max((f.d_pistons.column(j) - fd).amax() / f.d_pistons.amax());
    }
    eprintln!("dF/dq, dF/du: relative deviation {worst:e}");
    assert!(worst < 1e-4, "{worst:e}");
}

#[test]
fn longer_neck_moves_the_skull_cranially_and_heavier_head_sinks() {
    // Expected by construction (`docs/patient.md`): s = 1.1 makes the neck length
    // (C7 to the CoG, 0.194 m, Eq. 7-40) 10 % longer, so the rigid head moves by
    // 0.1 x 0.194 m along y in the body frame; a heavier head is pushed further into the
    // back membranes (q2, the AP translation, decreases).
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
    // At q = 0 the skull ROI moves by exactly (s - 1) L in the body frame.
    let long = longer_neck(&p);
    let skull = |m: &anatomy::HeadNeck| {
        m.roi_pose(&m.forward(&Joints::zeros()), anatomy::Roi::Skull)
            .unwrap()
    };
    let d = skull(&long.model) - skull(&p.model);
    assert!(
        (d[4] - 0.1 * crate::model::NECK_LENGTH).abs() < 1e-15
            && d.fixed_rows::<3>(0).amax() == 0.0
    );
    // In the room the seat (Patient::seated) puts the body that much towards the feet, so
    // the skull (first ROI, ty = row 4) stays at the device centre: the head rests on the
    // same membranes at the same compressions and its CoG keeps its lever about the
    // condyle (it moves with it), so at the reference input the equilibrium stays q = 0
    // (seen: to the bit). Bound: far less than the 19.4 mm. The body ROI (third) moves by
    // the seat exactly.
    let dy = y1[4] - y0[4];
    eprintln!(
        "skull ty shift in equilibrium for s = 1.1: {dy} m ({} -> {}); skull {:?} -> {:?}",
        y0[4],
        y1[4],
        y0.rows(0, 6).as_slice(),
        y1.rows(0, 6).as_slice()
    );
    assert!(dy.abs() < 0.1 * 0.1 * crate::model::NECK_LENGTH, "{dy}");
    assert!((y1[12 + 4] - y0[12 + 4] - long.seat.y).abs() < 1e-15);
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
