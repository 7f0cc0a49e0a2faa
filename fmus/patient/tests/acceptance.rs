//! Acceptance items of the anatomy issue that need the real membrane: the monolithic model
//! with the physical no-slip membranes (Table 5-7 side and back sets) from tables generated
//! once and shared.
//!
//! Optimised builds (`cargo test --release -p patient`) use the membrane crate's default table
//! grid; debug builds a coarser grid over D/R in [0.1, 0.5] (the 10 mm working gaps are
//! D/R = 0.25 side, 0.17 back), which is cheap to generate unoptimised. The figures in the
//! report come from the release run.

use std::sync::{Arc, OnceLock};

use anatomy::actuator::COUNT;
use anatomy::equilibrium::Problem;
use anatomy::Pose;
use controller::{Linearisation, NominalModel};
use membrane::{Contact, MechanicsTables, TableSpec};
use nalgebra::{DMatrix, Vector3};
use patient::{MembraneModel, Membranes, Parameters, Patient, Reference};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

fn tables() -> Arc<MechanicsTables> {
    static T: OnceLock<Arc<MechanicsTables>> = OnceLock::new();
    T.get_or_init(|| {
        Arc::new(MechanicsTables::generate(Contact::NoSlip, &TableSpec::for_tests()).unwrap())
    })
    .clone()
}

fn patient() -> Patient {
    let m = Membranes::table_5_7(&MembraneModel::Physical(tables())).unwrap();
    Patient::new(m, Parameters::default()).unwrap()
}

fn reference(p: &Patient) -> Reference {
    p.reference().unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn reference_input_satisfies_eq_7_38_kkt_and_is_the_equilibrium() {
    let p = patient();
    let r = reference(&p);
    eprintln!(
        "u0 = {:?}\nF(q0, u0) = {:?} N\nresidual {:e}, lambda {:?}, mu {:?}, stationarity {:e}",
        r.input.as_slice(),
        r.forces.as_slice(),
        r.residual,
        r.lambda.as_slice(),
        r.mu.as_slice(),
        r.stationarity
    );
    check_reference(&p, &r);
    // Constraints of Eq. (7-38).
    assert!(r.residual < 1e-9, "{:e}", r.residual);
    for i in 0..COUNT {
        assert!(
            r.forces[i] >= p.f_min * (1.0 - 1e-9),
            "{i}: {}",
            r.forces[i]
        );
        assert!((0.0..=1.0).contains(&r.input[i]));
        assert!(r.configuration.strokes()[i] >= 0.0);
    }
    // KKT: stationarity holds and the bound multipliers are non-negative.
    assert!(
        r.stationarity < 1e-9 * r.input.norm(),
        "{:e}",
        r.stationarity
    );
    assert!(r.mu.iter().all(|m| *m >= 0.0), "{:?}", r.mu);
    // Solving the equilibrium at u0 from a displaced start returns to q0 (the Hessian is
    // positive definite there, so it is the local minimum of Pi).
    let mut start = r.q;
    start[0] += 1e-3;
    start[4] += 0.01;
    let sol = p
        .solve_from(
            &r.configuration,
            &Default::default(),
            &r.input,
            &Vector3::zeros(),
            &start,
        )
        .unwrap();
    eprintln!("q_eq(u0) - q0 = {:?}", (sol.equilibrium.q - r.q).as_slice());
    assert!((sol.equilibrium.q - r.q).amax() < 1e-9);
}

/// The checks of Eq. (7-38) shared by every `F_min`/`F_max` case: equilibrium at `q0`,
/// the force bounds (with the shortfall the equilibrium forces, and `F_max` on the sides),
/// `0 <= u <= 1`, the KKT stationarity with non-negative multipliers.
fn check_reference(p: &Patient, r: &Reference) {
    eprintln!(
        "F_min {} N, F_max {} N: u0 = {:?}\nF = {:?} N, shortfall {:?} N\nresidual {:e}, mu {:?}, nu {:?}, stationarity {:e}",
        p.f_min,
        p.f_max,
        r.input.as_slice(),
        r.forces.as_slice(),
        r.shortfall.as_slice(),
        r.residual,
        r.mu.as_slice(),
        r.nu.as_slice(),
        r.stationarity
    );
    assert!(r.residual < 1e-9, "{:e}", r.residual);
    for i in 0..COUNT {
        let lower = p.f_min - r.shortfall[i];
        assert!(
            r.forces[i] >= lower - 1e-9 * p.f_min,
            "{i}: {}",
            r.forces[i]
        );
        assert!(r.shortfall[i] >= 0.0);
        if i < 6 {
            assert!(
                r.forces[i] <= p.f_max + 1e-9 * p.f_min,
                "{i}: {}",
                r.forces[i]
            );
        }
        assert!((0.0..=1.0).contains(&r.input[i]));
        assert!(r.configuration.strokes()[i] >= 0.0);
    }
    assert!(
        r.stationarity < 1e-9 * r.input.norm(),
        "{:e}",
        r.stationarity
    );
    assert!(r.mu.iter().all(|m| *m >= 0.0), "{:?}", r.mu);
    assert!(r.nu.iter().all(|m| *m >= 0.0), "{:?}", r.nu);
}

#[test]
fn reference_with_f_min_25_n_holds_the_sides_and_reports_the_back_shortfall() {
    // Fig. 7-8 case 2: F_min = 25 N. At q0 the back pair alone carries the weight
    // (F_A4 + F_A5 = F_g = 4.36 x 9.81 = 42.77 N, Section 6-3-3; the side contacts push along x),
    // so both back forces >= 25 N is impossible: their forces are the default case's
    // (the equilibrium fixes them), the sides sit at 25 N, and the shortfall is reported.
    let mut p = patient();
    let base = reference(&p);
    p.f_min = 25.0;
    let r = reference(&p);
    check_reference(&p, &r);
    let fg = 4.36 * 9.81;
    assert!((r.forces[6] + r.forces[7] - fg).abs() < 1e-9);
    for i in 0..6 {
        assert!((r.forces[i] - 25.0).abs() < 1e-9, "{i}: {}", r.forces[i]);
        assert_eq!(r.shortfall[i], 0.0);
    }
    for i in 6..8 {
        assert!((r.forces[i] - base.forces[i]).abs() < 1e-6, "{i}");
        assert!((r.shortfall[i] - (25.0 - r.forces[i])).abs() < 1e-6, "{i}");
    }
}

#[test]
fn reference_with_f_min_above_f_max_keeps_f_max_on_the_sides() {
    // Fig. 7-8 case 3 (scenarios/thesis.csv fmin_25_fmax_20): F_min = 25 N > F_max = 20 N.
    // The hard F_max holds, the soft F_min yields (Section 7-5-3): every side force = 20 N
    // with a 5 N shortfall; the back pair carries the weight as before.
    let mut p = patient();
    p.f_min = 25.0;
    p.f_max = 20.0;
    let r = reference(&p);
    check_reference(&p, &r);
    for i in 0..6 {
        assert!((r.forces[i] - 20.0).abs() < 1e-9, "{i}: {}", r.forces[i]);
        assert!(
            (r.shortfall[i] - 5.0).abs() < 1e-6,
            "{i}: {}",
            r.shortfall[i]
        );
    }
    assert!((r.forces[6] + r.forces[7] - 4.36 * 9.81).abs() < 1e-9);
}

#[test]
fn reference_at_an_offset_body_is_a_kkt_point_of_eq_7_38() {
    // An asymmetric instance of Eq. (7-38): the head placed for a body offset of one standard
    // deviation of Eq. (7-39) (rz 1 deg, tx = ty = 2.24 mm; gravity rotated with the body,
    // Eq. 6-26), so the side pairs carry lateral loads and only one side of each pair sits at
    // the bound. Expected: equilibrium, bounds and KKT (check_reference), for the default
    // F_min, for F_min = 25 N, for the conflict F_min = 25 N > F_max = 20 N and for an F_max
    // (15.05 N) just above F_min, which the pair loads exceed (the loaded side stops at
    // F_max, the other yields below F_min); and in the default case each side pair has
    // exactly one actuator at F_min (the other above it).
    let offset = Pose::new(0.0, 0.0, 1f64.to_radians(), 2.236e-3, 2.236e-3, 0.0);
    for (f_min, f_max) in [
        (15.0, f64::INFINITY),
        (25.0, f64::INFINITY),
        (25.0, 20.0),
        (15.0, 15.05),
    ] {
        let mut p = patient();
        p.f_min = f_min;
        p.f_max = f_max;
        let cfg = p.configure(&offset).unwrap();
        let r = p.reference_at(cfg).unwrap_or_else(|e| panic!("{e}"));
        check_reference(&p, &r);
        if f_min == 15.0 && f_max == f64::INFINITY {
            for j in 0..3 {
                let at = [j, j + 3]
                    .iter()
                    .filter(|&&i| (r.forces[i] - f_min).abs() < 1e-9)
                    .count();
                assert_eq!(at, 1, "pair {j}: {:?}", r.forces.as_slice());
            }
        }
    }
}

#[test]
fn equilibrium_is_stationary_positive_definite_and_balances_gravity() {
    let p = patient();
    let r = reference(&p);
    // Perturb the inputs so that the head moves off q0 (every actuator by a different amount).
    let mut u = r.input;
    for (i, d) in [0.01, -0.02, 0.015, -0.01, 0.02, -0.005, 0.01, -0.01]
        .iter()
        .enumerate()
    {
        u[i] += d;
    }
    let sol = p
        .solve(&r.configuration, &Default::default(), &u, &Vector3::zeros())
        .unwrap();
    let eq = &sol.equilibrium;
    let ev = eq.hessian.symmetric_eigenvalues();
    eprintln!(
        "q_eq {:?}, residual {:e}, {} iterations, Hessian eigenvalues {:?}",
        eq.q.as_slice(),
        eq.residual.amax(),
        eq.iterations,
        ev.as_slice()
    );
    assert!(eq.residual.amax() < 1e-9);
    assert!(ev.min() > 0.0);
    // Independent statics (forces and cross products, no Jacobians): every joint carries its
    // spring load, and the actuators carry gravity F_g = 4.36 x 9.81 = 42.8 N (Section 6-3-3)
    // less the AP spring load K22 q2.
    let law = p.law(&u).unwrap();
    let prob = Problem {
        model: &p.model,
        actuators: &r.configuration.geometry,
        law: &law,
        loads: sol.loads,
        contact: &anatomy::contact::POINT,
    };
    let b = prob.load_balance(&eq.q);
    eprintln!(
        "joint balance residual {:e} (N, N m)",
        b.joint_residual.amax()
    );
    assert!(b.joint_residual.amax() < 1e-9);
    let f_act: Vector3<f64> = eq.actuators.iter().map(|a| a.force * a.direction).sum();
    let fg = 4.36 * 9.81;
    let k22q2 = p.model.stiffness[1] * eq.q[1];
    eprintln!("actuator force sum {:?} N", f_act.as_slice());
    assert!((f_act.z - fg - k22q2).abs() < 1e-9);
    assert!((b.total_force.x - p.model.stiffness[0] * eq.q[0]).abs() < 1e-9);
}

#[test]
fn back_pair_carries_the_head_at_the_reference() {
    // Section 5-2 (Fig. 5-3): F1 = 17.8 N (A5), F2 = 26.5 N (A4) with inclined contact
    // surfaces. Here the contact forces are along the horizontal axes (point contact,
    // Eq. 6-32), so the pair carries exactly F_g = 42.8 N and splits it by the moment balance
    // about the C1-skull axis (q0 = 0: the joint spring is unloaded; the side forces along x
    // have no moment about it): F_A4 (y4 - yc) + F_A5 (y5 - yc) = F_g (y_cog - yc), with the
    // contact heights y4 = 135, y5 = 236 mm (Table 5-2), yc = 123.5 mm (Table 6-4) and the
    // CoG of Section 6-3-3, y_cog = 123.5 + 59.2 mm. Expected: both by this statics.
    // With Table 5-2's CoG height (176 mm) the same balance gives A4 25.41 N, A5 17.36 N,
    // near the thesis' split: the difference from ours is the CoG reading (crate neck).
    let p = patient();
    let r = reference(&p);
    let fg = 4.36 * 9.81;
    let (y4, y5, yc) = (0.135, 0.236, 0.1235);
    let split = |y_cog: f64| {
        let f5 = fg * (y_cog - y4) / (y5 - y4);
        (fg - f5, f5)
    };
    let (f4, f5) = split(yc + 0.0592);
    let (t4, t5) = split(0.176);
    eprintln!(
        "back pair at the reference: A4 {:.2} N, A5 {:.2} N (statics {f4:.2} / {f5:.2} N; with Table 5-2's CoG {t4:.2} / {t5:.2} N; thesis F2 = 26.5 N, F1 = 17.8 N)",
        r.forces[6], r.forces[7]
    );
    assert!((r.forces[6] + r.forces[7] - fg).abs() < 1e-9);
    assert!((r.forces[6] - f4).abs() < 1e-9, "{} vs {f4}", r.forces[6]);
    assert!((r.forces[7] - f5).abs() < 1e-9, "{} vs {f5}", r.forces[7]);
}

#[test]
fn thesis_back_matches_fig_5_3_at_the_reference() {
    // Issue #15 decision 3 (anatomy::back, BackShape::Thesis): at the reference equilibrium
    // (Eq. 7-38 input, point contacts of Eq. 6-32) the back contacts match Section 5-2 /
    // Fig. 5-3: surface inclination theta within 1 deg (12.5 deg A4, 18.8 deg A5), lever arm
    // (contact height below / above the head's CoG) within 2 mm (41.3 / 59.5 mm), force
    // within 10 % (26.5 / 17.8 N), all against the thesis' printed values. The forces also
    // against the statics of `back_pair_carries_the_head_at_the_reference` at the new
    // contact heights (analytic, 1e-9 N).
    let m = Membranes::table_5_7(&MembraneModel::Physical(tables())).unwrap();
    let p = Patient::new(
        m,
        Parameters {
            back: anatomy::back::BackShape::Thesis,
            ..Parameters::default()
        },
    )
    .unwrap();
    let r = reference(&p);
    check_reference(&p, &r);
    let sol = p
        .solve(
            &r.configuration,
            &Pose::zeros(),
            &r.input,
            &Vector3::zeros(),
        )
        .unwrap();
    assert!((sol.equilibrium.q - r.q).amax() < 1e-9);
    let cog = p.model.cog_reference().y;
    let c = &r.configuration.contacts;
    let fg = 4.36 * 9.81;
    let (y4, y5) = (c[6].point.y, c[7].point.y);
    let f5 = fg * (cog - y4) / (y5 - y4);
    let thesis = [(6, 12.5, 41.3, 26.5), (7, 18.8, 59.5, 17.8)];
    for (i, theta, arm, force) in thesis {
        let ours_arm = (c[i].point.y - cog).abs() * 1e3;
        let ours_theta = c[i].inclination.to_degrees();
        eprintln!(
            "a{}: inclination {ours_theta:.2} deg (thesis {theta}), arm {ours_arm:.2} mm (thesis {arm}), force {:.2} N (thesis {force}, {:+.1} %)",
            i - 2,
            r.forces[i],
            (r.forces[i] / force - 1.0) * 100.0
        );
        assert!((ours_theta - theta).abs() < 1.0);
        assert!((ours_arm - arm).abs() < 2.0);
        assert!((r.forces[i] / force - 1.0).abs() < 0.10);
    }
    assert!((r.forces[7] - f5).abs() < 1e-9 && (r.forces[6] - (fg - f5)).abs() < 1e-9);
}

#[test]
fn input_sensitivity_has_rank_5_and_m_k_has_the_side_pairs_as_null_space() {
    let p = patient();
    let r = reference(&p);
    let eq = p
        .equilibrium(&Default::default(), &Default::default(), &r.input)
        .unwrap();
    // Eq. (7-18): rank(d q_eq / d u^m) = 5. Threshold: 1e-6 of the largest singular value
    // (the membranes' u-derivatives are central differences, relative error ~1e-6).
    let sv = eq.d_pistons.svd(false, false).singular_values;
    eprintln!("singular values of d q_eq / d u^m: {:?}", sv.as_slice());
    assert_eq!(sv.iter().filter(|s| **s > 1e-6 * sv.max()).count(), 5);
    // M_k (Eq. 7-25) through the controller's linearisation on this nominal model.
    let x = controller::state(&Default::default(), &Default::default(), &eq.q);
    let u = controller::input(&Default::default(), &r.input);
    let lin = Linearisation::at(&p, &x, &u).unwrap();
    let m = lin.steady_state_gain(1e-9).expect("I - A11 invertible");
    let svd = m.clone().svd(false, true);
    let s = &svd.singular_values;
    let vt = svd.v_t.unwrap();
    let mut order: Vec<usize> = (0..s.len()).collect();
    order.sort_by(|&i, &j| s[j].total_cmp(&s[i]));
    let sorted: Vec<f64> = order.iter().map(|&i| s[i]).collect();
    eprintln!("singular values of M_k: {sorted:?}");
    let zero: Vec<usize> = order[11..].to_vec();
    assert_eq!(m.ncols(), 14);
    for &i in &zero {
        assert!(s[i] < 1e-6 * sorted[0], "{}", s[i]);
    }
    assert!(sorted[10] > 1e-3 * sorted[0]);
    // Section 7-3-1: the null space is spanned by the three opposing side pairs,
    // (e_j- + e_j+)/sqrt 2 on the piston inputs (columns 6 + j and 6 + j + 3).
    let mut pairs = DMatrix::<f64>::zeros(14, 3);
    for j in 0..3 {
        pairs[(6 + j, j)] = 0.5f64.sqrt();
        pairs[(9 + j, j)] = 0.5f64.sqrt();
    }
    let mut null = DMatrix::<f64>::zeros(14, 3);
    for (c, &i) in zero.iter().enumerate() {
        null.set_column(c, &vt.row(i).transpose());
    }
    // Cosines of the principal angles between the two subspaces: all 1 when they coincide.
    let cos = (pairs.transpose() * null).svd(false, false).singular_values;
    eprintln!(
        "cosines of the principal angles (null space vs side pairs): {:?}",
        cos.as_slice()
    );
    assert!(cos.iter().all(|c| *c > 1.0 - 1e-6), "{cos:?}");
}

/// Table 7-4's subconscious moments (Table 5-3), one at a time, with the pistons held.
/// Axes (Fig. 6-2, Table 6-4): x lateral (extension-flexion about x, the C1-skull joint),
/// y cranio-caudal (axial rotation, C2-C1), z anterior (lateral bending, C3-C2).
/// Senses: `x = y x z`, so `+M_x` turns the crown (+y) towards the face (+z): flexion.
/// Extension is `-M_x` (1.30 N m); flexion gets its own 0.52 N m (Table 5-3; reported, not a
/// Table 7-4 row). Lateral bending and axial rotation are applied both ways (the layout is
/// mirror-symmetric, so both give the same errors).
fn fixation_errors(p: &Patient, r: &Reference) -> Vec<(&'static str, f64, f64)> {
    let cases: [(&str, &[Vector3<f64>]); 4] = [
        ("extension", &[Vector3::new(-1.30, 0.0, 0.0)]),
        ("flexion (Table 5-3)", &[Vector3::new(0.52, 0.0, 0.0)]),
        (
            "lateral bending",
            &[Vector3::new(0.0, 0.0, 0.64), Vector3::new(0.0, 0.0, -0.64)],
        ),
        (
            "axial rotation",
            &[Vector3::new(0.0, 0.43, 0.0), Vector3::new(0.0, -0.43, 0.0)],
        ),
    ];
    let mut out = Vec::new();
    for (name, moments) in cases {
        let mut worst = (0.0f64, 0.0f64);
        for m in moments {
            let (sol, dy) = p
                .fixation(&r.configuration, &r.input, m)
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(sol.equilibrium.residual.amax() < 1e-9);
            let rot = dy.fixed_rows::<3>(0).amax().to_degrees();
            let tr = dy.fixed_rows::<3>(3).amax() * 1e3;
            eprintln!(
                "{name} M = {:?} N m: skull d(rx, ry, rz) = {:?} deg, d(tx, ty, tz) = {:?} mm",
                m.as_slice(),
                dy.fixed_rows::<3>(0).map(f64::to_degrees).as_slice(),
                dy.fixed_rows::<3>(3).map(|v| v * 1e3).as_slice()
            );
            worst = (worst.0.max(rot), worst.1.max(tr));
        }
        out.push((name, worst.0, worst.1));
    }
    out
}

#[test]
fn fixation_errors_are_computed_with_the_pistons_held() {
    // Table 7-4 thesis values (rot deg / trans mm): extension 0.14/0.10, lateral bending
    // 0.06/0.09, axial rotation 0.14/0.48. Reported beside ours (max abs over the three
    // rotation and the three translation components of the skull pose; senses as in
    // `fixation_errors`). Lateral bending meets the 0.3 deg / 0.6 mm requirement (Table 3-1);
    // that is asserted here (thesis' point contact and placement, the library's defaults; the
    // system's defaults are in the gap test below). Measured:
    // extension 1.181 deg / 0.397 mm, flexion (0.52 N m) 0.386 / 0.123, lateral bending
    // 0.221 / 0.001, axial rotation 0.329 / 0.077 (causes: docs/actuator_layout.md).
    let p = patient();
    let r = reference(&p);
    let e = fixation_errors(&p, &r);
    for (name, rot, tr) in &e {
        eprintln!("{name}: {rot:.3} deg, {tr:.3} mm");
    }
    assert!(e[2].1 < 0.3 && e[2].2 < 0.6, "{e:?}");
}

/// The patient with the system's defaults (`docs/contact.md`): stuck contact
/// patches (mu 0.5, k_t from the membranes), the head placed without Eq. (6-20)'s CC term, the
/// thesis' back. (The library's defaults stay the thesis' point contact and placement.)
fn patient_with_the_systems_defaults() -> Patient {
    let m = Membranes::table_5_7(&MembraneModel::Physical(tables())).unwrap();
    let mut p = Patient::new(
        m,
        Parameters {
            back: patient::BackShape::Thesis,
            ..Parameters::default()
        },
    )
    .unwrap();
    p.contact = patient::ContactSettings::stuck();
    p.placement.cc = patient::CcPlacement::Free;
    p
}

#[test]
fn fixation_gap_to_table_3_1_with_the_systems_defaults() {
    // Table 3-1: each subconscious moment of Table 5-3 may move the skull by at most 0.3 deg /
    // 0.6 mm. With the system's defaults flexion, lateral bending and axial rotation meet it;
    // extension does not: the known gap (the back pair carries the extension moment as a
    // couple over its 101 mm spacing and the neck translations of Eq. 6-28 are soft;
    // docs/contact.md), which the redesign of the back pair takes. This test states
    // the gap: the day extension meets the requirement its last assertion fails, and this
    // becomes the requirement test for all four moments. Measured (release, k_t of the mode-1
    // linearisation): extension 0.430 deg / 0.134 mm, flexion 0.177 / 0.056, lateral bending
    // 0.164 / 0.001, axial rotation 0.164 / 0.063, the figures `cradle compare` gets for its
    // monolithic reference.
    let p = patient_with_the_systems_defaults();
    let r = reference(&p);
    let e = fixation_errors(&p, &r);
    for (name, rot, tr) in &e {
        eprintln!("{name}: {rot:.3} deg, {tr:.3} mm (requirement 0.3 deg / 0.6 mm)");
    }
    for (name, rot, tr) in &e[1..] {
        assert!(*rot < 0.3 && *tr < 0.6, "{name}: {rot} deg / {tr} mm");
    }
    let (_, ext_rot, ext_tr) = e[0];
    assert!(ext_tr < 0.6, "extension: {ext_tr} mm");
    assert!(
        ext_rot > 0.3,
        "the gap is closed: extension {ext_rot} deg meets 0.3 deg; assert the requirement for every moment here"
    );
}

/// Configure the patient for `offset` and solve the equilibrium at the reference input;
/// `Ok(min force of the back pair, min stroke)` when the head is held: the equilibrium
/// converged (residual < 1e-9, Hessian positive definite), every contact is in front of its
/// base plate, and the back pair still presses on the head.
fn held(p: &Patient, r: &Reference, offset: &Pose) -> Result<(f64, f64), String> {
    let cfg = p.configure(offset).map_err(|e| format!("configure: {e}"))?;
    let sol = p
        .solve(&cfg, &Pose::zeros(), &r.input, &Vector3::zeros())
        .map_err(|e| format!("solve: {e}"))?;
    let eq = &sol.equilibrium;
    if eq.residual.amax() >= 1e-9 {
        return Err(format!("residual {:e}", eq.residual.amax()));
    }
    let h = 0.5 * (eq.hessian + eq.hessian.transpose());
    if h.symmetric_eigenvalues().min() <= 0.0 {
        return Err("Hessian not positive definite".into());
    }
    let stroke = eq
        .actuators
        .iter()
        .map(|a| a.stroke)
        .fold(f64::INFINITY, f64::min);
    if stroke < 0.0 {
        return Err(format!(
            "a contact is {:e} m behind its base plate",
            -stroke
        ));
    }
    let back = eq.actuators[6].force.min(eq.actuators[7].force);
    Ok((back, stroke))
}

#[test]
fn layout_holds_the_head_for_drawn_body_offsets() {
    // Body offsets of Eq. (7-39), P^b = diag(0, 0, 1 deg^2, 5 mm^2, 5 mm^2, 0): the 14 offsets
    // at Mahalanobis distance 3 (a draw lies beyond it with probability 2.9 %) and 100 draws
    // (ChaCha8, seed 739) are held at the reference input (the pistons of Eq. 7-38, before any
    // correction): placed head, ray-cast contacts and a stable equilibrium with every contact
    // in front of its base plate and the back pair pressing. Expected: all of them (the
    // criterion is `held` above). Not held, and not asserted: all three of (rz, tx, ty) at
    // 3 sigma at once (distance 5.2) with rz != 0 and ty = +6.7 mm: A4 loses contact and the
    // stationary point is a saddle (see docs/actuator_layout.md).
    // The doubled offset of Fig. 7-6b (scenarios/thesis.csv: SD 2 deg and 5 mm on every axis)
    // is drawn too and its share reported; asserted >= 80 % as a regression guard (measured
    // with this layout: 84 of 100).
    let p = patient();
    let r = reference(&p);
    let sd = [
        0.0,
        0.0,
        1f64.to_radians(),
        5f64.sqrt() * 1e-3,
        5f64.sqrt() * 1e-3,
        0.0,
    ];
    let mut worst_back = f64::INFINITY;
    let mut worst_stroke = f64::INFINITY;
    // The offsets at Mahalanobis distance 3 along the axes and the diagonals of (rz, tx, ty):
    // +-3 sigma on one axis, or +-sqrt(3) sigma on all three.
    let mut points: Vec<[f64; 3]> = Vec::new();
    for a in 0..3 {
        for sg in [-3.0, 3.0] {
            let mut c = [0.0; 3];
            c[a] = sg;
            points.push(c);
        }
    }
    for k in 0..8 {
        let r3 = 3f64.sqrt();
        points.push(std::array::from_fn(
            |a| if k >> a & 1 == 1 { r3 } else { -r3 },
        ));
    }
    for c in &points {
        let o = Pose::new(0.0, 0.0, c[0] * sd[2], c[1] * sd[3], c[2] * sd[4], 0.0);
        let (back, stroke) =
            held(&p, &r, &o).unwrap_or_else(|e| panic!("3-sigma offset {c:?} sigma: {e}"));
        worst_back = worst_back.min(back);
        worst_stroke = worst_stroke.min(stroke);
    }
    eprintln!(
        "Eq. 7-39 at Mahalanobis distance 3: all {} held; smallest back force {worst_back:.2} N, smallest stroke {:.2} mm",
        points.len(),
        worst_stroke * 1e3
    );
    let mut rng = ChaCha8Rng::seed_from_u64(739);
    let mut draw = |sd: &[f64; 6]| {
        Pose::from_fn(|i, _| {
            let z: f64 = StandardNormal.sample(&mut rng);
            sd[i] * z
        })
    };
    for _ in 0..100 {
        let o = draw(&sd);
        let (back, stroke) =
            held(&p, &r, &o).unwrap_or_else(|e| panic!("offset {:?}: {e}", o.as_slice()));
        worst_back = worst_back.min(back);
        worst_stroke = worst_stroke.min(stroke);
    }
    eprintln!(
        "Eq. 7-39: 100 of 100 draws held; smallest back force {worst_back:.2} N, smallest stroke {:.2} mm",
        worst_stroke * 1e3
    );
    let double = [
        2f64.to_radians(),
        2f64.to_radians(),
        2f64.to_radians(),
        5e-3,
        5e-3,
        5e-3,
    ];
    let mut ok = 0;
    for _ in 0..100 {
        let o = draw(&double);
        match held(&p, &r, &o) {
            Ok(_) => ok += 1,
            Err(e) => eprintln!("doubled offset {:?}: {e}", o.as_slice()),
        }
    }
    eprintln!("doubled offset (Fig. 7-6b): {ok} of 100 draws held");
    assert!(ok >= 80, "{ok}");
}
