//! Unit tests of the FMU face, calling the `Model` impl directly (no FFI).

use super::*;
use fmu_runtime::Model;
use membrane::{Contact, MechanicsTables, TableSpec};
use patient::{MembraneModel, Membranes, Patient};
use std::sync::{Arc, OnceLock};

fn membranes() -> Membranes {
    static T: OnceLock<Arc<MechanicsTables>> = OnceLock::new();
    let t = T
        .get_or_init(|| {
            Arc::new(MechanicsTables::generate(Contact::NoSlip, &TableSpec::for_tests()).unwrap())
        })
        .clone();
    Membranes::table_5_7(&MembraneModel::Physical(t)).unwrap()
}

/// Sets the membrane inputs of actuator `i` (0-based).
fn set_membrane(vars: &mut AnatomyVars, i: usize, v: [f64; 5]) {
    let f = match i {
        0 => [
            &mut vars.force_1,
            &mut vars.stiffness_1,
            &mut vars.free_deflection_1,
            &mut vars.sphere_curvature_1,
            &mut vars.evaluated_compression_1,
        ],
        1 => [
            &mut vars.force_2,
            &mut vars.stiffness_2,
            &mut vars.free_deflection_2,
            &mut vars.sphere_curvature_2,
            &mut vars.evaluated_compression_2,
        ],
        2 => [
            &mut vars.force_3,
            &mut vars.stiffness_3,
            &mut vars.free_deflection_3,
            &mut vars.sphere_curvature_3,
            &mut vars.evaluated_compression_3,
        ],
        3 => [
            &mut vars.force_4,
            &mut vars.stiffness_4,
            &mut vars.free_deflection_4,
            &mut vars.sphere_curvature_4,
            &mut vars.evaluated_compression_4,
        ],
        4 => [
            &mut vars.force_5,
            &mut vars.stiffness_5,
            &mut vars.free_deflection_5,
            &mut vars.sphere_curvature_5,
            &mut vars.evaluated_compression_5,
        ],
        5 => [
            &mut vars.force_6,
            &mut vars.stiffness_6,
            &mut vars.free_deflection_6,
            &mut vars.sphere_curvature_6,
            &mut vars.evaluated_compression_6,
        ],
        6 => [
            &mut vars.force_7,
            &mut vars.stiffness_7,
            &mut vars.free_deflection_7,
            &mut vars.sphere_curvature_7,
            &mut vars.evaluated_compression_7,
        ],
        _ => [
            &mut vars.force_8,
            &mut vars.stiffness_8,
            &mut vars.free_deflection_8,
            &mut vars.sphere_curvature_8,
            &mut vars.evaluated_compression_8,
        ],
    };
    for (o, x) in f.into_iter().zip(v) {
        *o = x;
    }
}

/// The FMU's variables with the thesis' model: the point contact of Eq. (6-32), the head
/// placement weighting the CC location and the generated back, the `patient` crate's defaults
/// that these tests compare against (the FMU's defaults are the decisions of docs/contact.md).
fn thesis_vars() -> AnatomyVars {
    AnatomyVars {
        contact: 0,
        placement: 0,
        back: 0,
        ..AnatomyVars::default()
    }
}

fn compressions(vars: &AnatomyVars) -> [f64; COUNT] {
    [
        vars.compression_1,
        vars.compression_2,
        vars.compression_3,
        vars.compression_4,
        vars.compression_5,
        vars.compression_6,
        vars.compression_7,
        vars.compression_8,
    ]
}

/// The membranes evaluated at compressions `x` (input `u`), fed to the anatomy's inputs.
fn feed(
    vars: &mut AnatomyVars,
    m: &Membranes,
    u: &anatomy::actuator::PerActuator,
    x: &[f64; COUNT],
) {
    for i in 0..COUNT {
        let a = &m.actuators[i];
        // As the Membrane FMU: past delta(u) (or the tables' edge) the documented
        // continuation onto the base plate (membrane::InflatedMembrane::state_extended).
        let s = a
            .at_input(u[i])
            .and_then(|m| m.state_extended(x[i].max(0.0)))
            .unwrap();
        set_membrane(
            vars,
            i,
            [
                s.force,
                s.stiffness,
                s.free_deflection,
                s.sphere_curvature,
                x[i].max(0.0),
            ],
        );
        // As the Membrane FMU's tangential_stiffness output (read with contact = 1 only).
        let kt = membrane::tangential_stiffness(a, &s);
        match i {
            0 => vars.tangential_stiffness_1 = kt,
            1 => vars.tangential_stiffness_2 = kt,
            2 => vars.tangential_stiffness_3 = kt,
            3 => vars.tangential_stiffness_4 = kt,
            4 => vars.tangential_stiffness_5 = kt,
            5 => vars.tangential_stiffness_6 = kt,
            6 => vars.tangential_stiffness_7 = kt,
            _ => vars.tangential_stiffness_8 = kt,
        }
    }
}

#[test]
fn declaration_is_consistent() {
    assert!(
        fmu_runtime::check::<AnatomyVars>().is_empty(),
        "{:?}",
        fmu_runtime::check::<AnatomyVars>()
    );
}

#[test]
fn master_loop_across_the_boundary_reaches_the_monolithic_equilibrium() {
    // Acceptance item: membranes(x) -> anatomy doStep -> x', restoring the anatomy's state
    // while |x' - x| > tol, reaches the monolithic equilibrium (patient crate, anatomy and
    // membranes linked directly) to 1e-9 m in q.
    let m = membranes();
    let patient = Patient::new(m.clone(), Parameters::default()).unwrap();
    let r = patient.reference().unwrap();
    // Inputs off the reference so that the head moves (every actuator differently).
    let mut u = r.input;
    for (i, d) in [0.01, -0.02, 0.015, -0.01, 0.02, -0.005, 0.01, -0.01]
        .iter()
        .enumerate()
    {
        u[i] += d;
    }
    let mono = patient
        .solve(&r.configuration, &Pose::zeros(), &u, &Vector3::zeros())
        .unwrap()
        .equilibrium;

    let mut vars = thesis_vars();
    // Start: membranes at the placed head's compressions (delta(u), kappa(u) known beforehand).
    let mut fmu = AnatomyFmu::new(&vars, None).unwrap();
    feed(&mut vars, &m, &u, &[0.0; COUNT]);
    fmu.exit_initialization(&mut vars).unwrap();
    let iterations = converge(&mut fmu, &mut vars, &m, &u);
    let q = Coordinates::new(vars.q_1, vars.q_2, vars.q_3, vars.q_4, vars.q_5);
    let dq = (q - mono.q).amax();
    eprintln!(
        "loop: {iterations} iterations, |q - q_mono| = {dq:e}, residual {:e}",
        vars.equilibrium_residual
    );
    assert!(dq < 1e-9, "{dq:e}");
    assert!(vars.equilibrium_residual < 1e-9);
    // The skull pose output is p^b + c_skull(q) of the monolithic q.
    let s = patient.model.forward(&mono.q);
    let skull = patient.model.roi_pose(&s, Roi::Skull).unwrap();
    assert!((vars.skull_rx - skull[0]).abs() < 1e-9 && (vars.skull_tz - skull[5]).abs() < 1e-9);
}

#[test]
fn master_loop_with_stuck_patches_reaches_the_monolithic_equilibrium() {
    // The same with the stuck-patch contact (contact = 1): the master's loop (membranes
    // report force, stiffness and k_t at x; the anatomy solves with the patches anchored at the
    // placed head) against the monolithic patient's Patient::solve_stuck (its own outer
    // iteration on k_t and mu F_n), to 1e-9 in q; the patches carry a tangential force here
    // (the head moves off the placed head), so the tangential term is exercised.
    let m = membranes();
    let mut patient = Patient::new(m.clone(), Parameters::default()).unwrap();
    patient.contact = patient::ContactSettings::stuck();
    let r = patient.reference().unwrap();
    let mut u = r.input;
    for (i, d) in [0.01, -0.02, 0.015, -0.01, 0.02, -0.005, 0.01, -0.01]
        .iter()
        .enumerate()
    {
        u[i] += d;
    }
    let mono = patient
        .solve(&r.configuration, &Pose::zeros(), &u, &Vector3::zeros())
        .unwrap();
    let tangential: f64 = mono
        .equilibrium
        .actuators
        .iter()
        .map(|a| a.tangential_force.norm())
        .sum();
    assert!(tangential > 1e-3, "no tangential force: {tangential}");
    let mut vars = AnatomyVars {
        contact: 1,
        ..thesis_vars()
    };
    let mut fmu = AnatomyFmu::new(&vars, None).unwrap();
    feed(&mut vars, &m, &u, &[0.0; COUNT]);
    fmu.exit_initialization(&mut vars).unwrap();
    let iterations = converge(&mut fmu, &mut vars, &m, &u);
    let q = Coordinates::new(vars.q_1, vars.q_2, vars.q_3, vars.q_4, vars.q_5);
    let dq = (q - mono.equilibrium.q).amax();
    eprintln!(
        "stuck loop: {iterations} iterations, |q - q_mono| = {dq:e}, tangential forces {tangential:.3} N, stability margin {}",
        vars.stability_margin
    );
    assert!(dq < 1e-9, "{dq:e}");
    assert!(vars.stability_margin > 0.0);
}

#[test]
fn a_flat_membrane_is_a_valid_input_and_the_head_may_rest_on_its_plate() {
    // A piston at u = 0 (Table 7-1: 0 <= u <= 1) leaves its membrane flat: the membrane reports
    // free_deflection = 0 and sphere_curvature = 0, a valid input: refusing it would fail every
    // trial of the thesis run in which a piston reaches 0. Here A1- (on C2) is flat at the
    // reference inputs of Eq. (7-38): nothing opposes A1+'s 15 N on C2 but the soft LR neck (K_11
    // q_1, Eq. 6-28), so C2 goes over to A1-'s base plate (10 mm away) and rests on it: the
    // monolithic patient crate, whose membrane law ends at delta(u), finds no equilibrium there.
    // Expected: the master's loop reaches a fixed point (|x' - x| < 1e-12 m); the flat membrane is
    // evaluated at x = delta = 0 (no force) and C2 is pressed into A1-'s plate (K_p = 1e6 N/m,
    // membrane::BASE_PLATE_STIFFNESS) by F_plate / K_p only (gap_1 < 0, above -0.1 mm); independent
    // statics (Problem::load_balance, no Jacobians, the plate force included) with the springs of
    // the fixed point balance every joint to 1e-9.
    let m = membranes();
    let patient = Patient::new(m.clone(), Parameters::default()).unwrap();
    let mut u = patient.reference().unwrap().input;
    u[0] = 0.0;
    let mut vars = thesis_vars();
    let mut fmu = AnatomyFmu::new(&vars, None).unwrap();
    feed(&mut vars, &m, &u, &[0.0; COUNT]);
    assert_eq!(
        (vars.free_deflection_1, vars.sphere_curvature_1),
        (0.0, 0.0)
    );
    fmu.exit_initialization(&mut vars).unwrap();
    let iterations = converge(&mut fmu, &mut vars, &m, &u);
    let x = compressions(&vars);
    let f1 = vars.force_1;
    eprintln!(
        "flat A1-: {iterations} tries, x {x:?}, gap_1 {} m, F_1 {f1} N, residual {:e}",
        vars.gap_1, vars.equilibrium_residual
    );
    assert!(vars.equilibrium_residual < 1e-9);
    assert!(x[0] == 0.0 && f1 == 0.0, "{x:?}");
    assert!(vars.gap_1 < 0.0 && vars.gap_1 > -1e-4, "{}", vars.gap_1);
    let core = fmu.core.as_ref().unwrap();
    let law = TangentLaw::new(
        vars.tangents(&core.compression).unwrap(),
        &core.prior,
        membrane::BASE_PLATE_STIFFNESS,
    );
    let model = core.parameters.head_neck();
    let p = Problem {
        model: &model,
        actuators: &core.geometry,
        law: &law,
        loads: Loads::supine(&model),
        contact: &anatomy::contact::POINT,
    };
    let b = p.load_balance(&core.q);
    eprintln!("statics: joint residual {:e}", b.joint_residual.amax());
    assert!(b.joint_residual.amax() < 1e-9, "{:?}", b.joint_residual);
}

/// The master's loop on one step: membranes at the anatomy's compressions, anatomy doStep,
/// rollback to the state before the step while `|x' - x| > 1e-12 m`. Returns the tries.
fn converge(
    fmu: &mut AnatomyFmu,
    vars: &mut AnatomyVars,
    m: &Membranes,
    u: &anatomy::actuator::PerActuator,
) -> usize {
    let mut x = compressions(vars);
    let saved = (fmu.clone(), vars.clone());
    let mut iterations = 0;
    loop {
        iterations += 1;
        assert!(iterations <= 30, "no fixed point");
        let (f0, v0) = saved.clone();
        *fmu = f0;
        *vars = v0;
        feed(vars, m, u, &x);
        fmu.do_step(0.0, 1.0, vars).unwrap();
        let xn = compressions(vars);
        let dx = xn
            .iter()
            .zip(&x)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        eprintln!("iteration {iterations}: |x' - x| = {dx:e} m");
        x = xn;
        if dx < 1e-12 {
            return iterations;
        }
    }
}

#[test]
fn roi_poses_are_in_the_room_frame_carried_by_the_couch() {
    // Eq. (7-3): the X-ray sees p^c + p^b + c(q). A pure couch translation does not rotate
    // gravity (Eq. 6-26), so the equilibrium q is unchanged and every ROI output moves by
    // exactly that translation (independent of the pose-composition code: R^c = I).
    let m = membranes();
    let patient = Patient::new(m.clone(), Parameters::default()).unwrap();
    let u = patient.reference().unwrap().input;
    let mut vars = AnatomyVars {
        rois: 15,
        ..thesis_vars()
    };
    let mut fmu = AnatomyFmu::new(&vars, None).unwrap();
    feed(&mut vars, &m, &u, &[0.0; COUNT]);
    fmu.exit_initialization(&mut vars).unwrap();
    converge(&mut fmu, &mut vars, &m, &u);
    let before = vars.clone();
    let t = [0.004, -0.003, 0.002];
    vars.couch_tx = t[0];
    vars.couch_ty = t[1];
    vars.couch_tz = t[2];
    converge(&mut fmu, &mut vars, &m, &u);
    let q0 = [before.q_1, before.q_2, before.q_3, before.q_4, before.q_5];
    let q1 = [vars.q_1, vars.q_2, vars.q_3, vars.q_4, vars.q_5];
    for (a, b) in q0.iter().zip(&q1) {
        assert!((a - b).abs() < 1e-12, "q moved: {a} -> {b}");
    }
    let pairs = [
        (before.skull_rx, vars.skull_rx, 0.0),
        (before.skull_tx, vars.skull_tx, t[0]),
        (before.skull_ty, vars.skull_ty, t[1]),
        (before.skull_tz, vars.skull_tz, t[2]),
        (before.body_tx, vars.body_tx, t[0]),
        (before.body_tz, vars.body_tz, t[2]),
        (before.c2_ty, vars.c2_ty, t[1]),
        (before.c5_tx, vars.c5_tx, t[0]),
    ];
    for (b, a, d) in pairs {
        assert!((a - b - d).abs() < 1e-12, "{b} + {d} != {a}");
    }
}

#[test]
fn bad_inputs_are_refused_naming_the_variable() {
    let m = membranes();
    let u = anatomy::actuator::PerActuator::repeat(0.65);
    let mut vars = thesis_vars();
    let mut fmu = AnatomyFmu::new(&vars, None).unwrap();
    feed(&mut vars, &m, &u, &[0.0; COUNT]);
    fmu.exit_initialization(&mut vars).unwrap();
    let before = vars.clone();
    let mut bad = vars.clone();
    bad.force_3 = -1.0;
    let e = fmu.do_step(0.0, 1.0, &mut bad).unwrap_err();
    assert!(
        matches!(&e, ModelError::Discard(s) if s.contains("force_3")),
        "{e:?}"
    );
    assert_eq!(bad.q_1, before.q_1);
    let mut bad = vars.clone();
    bad.sphere_curvature_7 = -1.0;
    let e = fmu.do_step(0.0, 1.0, &mut bad).unwrap_err();
    assert!(
        matches!(&e, ModelError::Discard(s) if s.contains("sphere_curvature_7")),
        "{e:?}"
    );
    let mut bad = vars.clone();
    bad.free_deflection_2 = -1e-3;
    let e = fmu.do_step(0.0, 1.0, &mut bad).unwrap_err();
    assert!(
        matches!(&e, ModelError::Discard(s) if s.contains("free_deflection_2")),
        "{e:?}"
    );
    let mut bad = vars.clone();
    bad.sphere_curvature_4 = f64::INFINITY;
    let e = fmu.do_step(0.0, 1.0, &mut bad).unwrap_err();
    assert!(
        matches!(&e, ModelError::Discard(s) if s.contains("sphere_curvature_4")),
        "{e:?}"
    );
    // A body offset that puts the head outside the device: no feasible contact.
    // 150 mm cranial: the neck has no CC joint to bring the head back, the axes miss it.
    let mut vars = AnatomyVars {
        body_offset_ty: 0.15,
        ..thesis_vars()
    };
    let mut fmu = AnatomyFmu::new(&vars, None).unwrap();
    let e = fmu.exit_initialization(&mut vars).unwrap_err();
    assert!(
        matches!(&e, ModelError::Error(s) if s.contains("body_offset")),
        "{e:?}"
    );
    let mut vars = AnatomyVars {
        head_mass: 0.0,
        ..thesis_vars()
    };
    let mut fmu = AnatomyFmu::new(&vars, None).unwrap();
    let e = fmu.exit_initialization(&mut vars).unwrap_err();
    assert!(
        matches!(&e, ModelError::Error(s) if s.contains("head_mass")),
        "{e:?}"
    );
}

#[test]
fn recorded_discard_of_the_smoke_scenario_now_finds_the_equilibrium() {
    // The step of `examples/smoke_discard.rs` (recorded from the FMPy master: smoke_fc_ob,
    // trial 0, step 0), which the Gauss-Newton solve refused (it stalled at a residual of
    // 0.61 N m). Expected: a stationary point of the anatomy's own spring model (residual
    // below 1e-9) that is a minimum (positive definite Hessian), checked by statics without
    // the Jacobians (Problem::load_balance) at the output q.
    let mut v = AnatomyVars {
        body_offset_rz: -0.038122644171235835,
        body_offset_tx: -0.0021622111990394865,
        body_offset_ty: 0.004357380695415341,
        rois: 9,
        ..thesis_vars()
    };
    let mut f = AnatomyFmu::new(&v, None).unwrap();
    f.exit_initialization(&mut v).unwrap();
    let x = [
        0.00716372807894456,
        0.007209811763680109,
        0.0072532749356852624,
        0.007568621030779148,
        0.007195761098856501,
        0.007480837032994889,
        0.00938540108844893,
        0.006909154259091013,
    ];
    let force = [
        18.12226505107054,
        18.61997938006948,
        19.10036217862202,
        22.917912422691746,
        18.466968280149082,
        21.795014643128773,
        116.08752685149365,
        19.00802192809621,
    ];
    let stiffness = [
        10671.610840746971,
        10929.512761835054,
        11176.297993865492,
        13064.027010903572,
        10850.45761541638,
        12521.369335691064,
        66821.69070331768,
        17060.481872894256,
    ];
    let side = (0.016845805135439148, 0.054264878881181706);
    let free = [
        side,
        side,
        side,
        side,
        side,
        side,
        (0.017159113292622895, 0.10795998329884367),
        (0.016977023415075496, 0.10893485959239262),
    ];
    for i in 0..COUNT {
        set_membrane(
            &mut v,
            i,
            [force[i], stiffness[i], free[i].0, free[i].1, x[i]],
        );
    }
    let prior = f.core.as_ref().unwrap().prior;
    f.do_step(0.0, 1.0, &mut v).unwrap();
    let q = Coordinates::new(v.q_1, v.q_2, v.q_3, v.q_4, v.q_5);
    eprintln!(
        "q {:?}, residual {:e}",
        q.as_slice(),
        v.equilibrium_residual
    );
    assert!(v.equilibrium_residual < 1e-9);
    // The same problem rebuilt here: the law from the inputs, gravity for a level couch.
    let core = f.core.as_ref().unwrap();
    let law = TangentLaw::new(
        v.tangents(&x).unwrap(),
        &prior,
        membrane::BASE_PLATE_STIFFNESS,
    );
    let m = core.parameters.head_neck();
    let r = anatomy::pose::rotation_from_angles(&Vector3::new(0.0, 0.0, v.body_offset_rz));
    let p = Problem {
        model: &m,
        actuators: &core.geometry,
        law: &law,
        loads: Loads::rotated(&m, &r.inverse()),
        contact: &anatomy::contact::POINT,
    };
    let e = p.evaluate(&q);
    assert!(e.gradient.amax() < 1e-9);
    let ev = e.hessian.symmetric_eigenvalues();
    assert!(ev.min() > 0.0, "{ev:?}");
    assert!(p.load_balance(&q).joint_residual.amax() < 1e-9);
}

#[test]
fn a_longer_neck_at_the_nominal_input_reaches_a_stable_equilibrium_of_the_patient() {
    // Eq. (7-40), Fig. 7-9 (scenario parameter_estimation): the patient's neck is 10 % longer
    // than the controller's nominal model, and each fraction starts at the nominal model's
    // Eq. (7-38) input. The median patient's device puts the longer neck's head at the device
    // centre by a 13.8 deg extension (patient::Patient::configure, Eq. 6-20), the temple
    // actuators A3 then have 4.0-4.7 mm of stroke instead of 10 mm and the nominal input
    // presses them to 112-228 N. The hazard: a loop that cycles between two heads 18 deg apart
    // (body offset 0) or runs away to q_5 = -1.76 rad (fraction 1), e.g. when a power spring
    // of A4 through 1.75 N at 4.0 mm lets the head fall 13 mm into a membrane that reports 426 N.
    // Expected: the master's loop reaches a fixed point (|x' - x| < 1e-12 m, at most 30 tries;
    // converge) whose q is an equilibrium of the patient crate's own model (its membrane law
    // evaluated directly, no spring model: |grad Pi| < 1e-9 N, N m) and a minimum there
    // (Hessian positive definite); a monolithic Newton solve (patient crate) started at it
    // stays within 1e-9 m / rad. The head is placed exactly as the patient crate places it
    // (same neck_length_scale, no unit slip on the way into the FMU).
    let m = membranes();
    let base = Patient::new(m.clone(), Parameters::default()).unwrap();
    let u = base.reference().unwrap().input;
    let p = base
        .with_parameters(Parameters {
            neck_length_scale: 1.1,
            ..base.parameters
        })
        .unwrap();
    // Body offsets: none, and fraction 1 of parameter_estimation (seed 1, trial 0; cradle's
    // draw_body_offsets, rounded to 1 um / 1 urad): rz, tx, ty.
    for [rz, tx, ty] in [[0.0, 0.0, 0.0], [-0.005066, -0.003609, 0.00134]] {
        let pb = Pose::new(0.0, 0.0, rz, tx, ty, 0.0);
        let cfg = p.configure(&pb).unwrap();
        let mut vars = AnatomyVars {
            neck_length_scale: 1.1,
            body_offset_rz: rz,
            body_offset_tx: tx,
            body_offset_ty: ty,
            rois: 9,
            ..thesis_vars()
        };
        let mut fmu = AnatomyFmu::new(&vars, None).unwrap();
        feed(&mut vars, &m, &u, &[0.0; COUNT]);
        fmu.exit_initialization(&mut vars).unwrap();
        let placed = Coordinates::new(vars.q_1, vars.q_2, vars.q_3, vars.q_4, vars.q_5);
        assert_eq!(placed, cfg.placed);
        let tries = converge(&mut fmu, &mut vars, &m, &u);
        let q = Coordinates::new(vars.q_1, vars.q_2, vars.q_3, vars.q_4, vars.q_5);
        let law = p.law(&u).unwrap();
        let problem = Problem {
            model: &p.model,
            actuators: &cfg.geometry,
            law: &law,
            loads: p.loads(&Pose::zeros(), &pb, &Vector3::zeros()),
            contact: &anatomy::contact::POINT,
        };
        let e = problem.evaluate(&q);
        let eig = e.hessian.symmetric_eigenvalues();
        let mono = p
            .solve_from(&cfg, &Pose::zeros(), &u, &Vector3::zeros(), &q)
            .unwrap()
            .equilibrium;
        let from_placed = p.solve(&cfg, &Pose::zeros(), &u, &Vector3::zeros());
        eprintln!(
            "offset {:?}: {tries} tries, q {:?} (placed {:?}); patient model there: |grad| {:e}, \
             smallest Hessian eigenvalue {:e}; Newton from it moves {:e}; the patient crate's \
             solve from the placed head: {:?}",
            [rz, tx, ty],
            q.as_slice(),
            placed.as_slice(),
            e.gradient.amax(),
            eig.min(),
            (mono.q - q).amax(),
            from_placed.map(|s| (
                s.equilibrium.q.as_slice().to_vec(),
                s.equilibrium.hessian.symmetric_eigenvalues().min()
            ))
        );
        assert!(e.gradient.amax() < 1e-9, "{:e}", e.gradient.amax());
        assert!(eig.min() > 0.0, "{eig:?}");
        assert!((mono.q - q).amax() < 1e-9, "{:e}", (mono.q - q).amax());
    }
}

#[test]
fn a_reset_instance_runs_as_a_fresh_one() {
    // fmi2Reset keeps the patient (mesh, ray-cast hierarchy) of the last parameters
    // (Model::reset). Expected: after a reset, every variable after initialization and after
    // the master's loop (with FMU-state rollback, as `converge` does) bit for bit as a fresh
    // instance's, for another body offset with the same parameters (patient kept) and for a
    // longer neck (patient rebuilt).
    let m = membranes();
    let u = Patient::new(m.clone(), Parameters::default())
        .unwrap()
        .reference()
        .unwrap()
        .input;
    let run = |fmu: &mut AnatomyFmu, start: &AnatomyVars| {
        let mut vars = start.clone();
        feed(&mut vars, &m, &u, &[0.0; COUNT]);
        fmu.exit_initialization(&mut vars).unwrap();
        let init = vars.clone();
        converge(fmu, &mut vars, &m, &u);
        (init, vars)
    };
    let offset = AnatomyVars {
        body_offset_rz: 0.01,
        body_offset_tx: 0.002,
        body_offset_ty: -0.002,
        ..thesis_vars()
    };
    let longer = AnatomyVars {
        neck_length_scale: 1.05,
        ..thesis_vars()
    };
    let starts = [thesis_vars(), offset, longer, thesis_vars()];
    let mut fmu = AnatomyFmu::new(&starts[0], None).unwrap();
    let mut kept: Option<Arc<Patient>> = None;
    for (k, start) in starts.iter().enumerate() {
        if k > 0 {
            fmu.reset(&thesis_vars(), None).unwrap();
            assert!(fmu.core.is_none());
        }
        let mut fresh = AnatomyFmu::new(start, None).unwrap();
        assert_eq!(run(&mut fmu, start), run(&mut fresh, start), "start {k}");
        let now = fmu.patient.get().cloned().unwrap();
        // Kept for the offset (same parameters), rebuilt for the longer neck and back.
        let reused = kept.as_ref().is_some_and(|p| Arc::ptr_eq(p, &now));
        assert_eq!(reused, k == 1, "start {k}");
        kept = Some(now);
    }
}

#[test]
fn bad_contact_parameters_are_refused_naming_the_variable() {
    // A contact law that does not exist, a negative or NaN friction coefficient, a k_t scale
    // that is not positive, an unknown placement or back: fmi2Error at initialization with the
    // variable's name (nothing built).
    let cases: [(&str, AnatomyVars); 7] = [
        (
            "contact",
            AnatomyVars {
                contact: 2,
                ..thesis_vars()
            },
        ),
        (
            "friction_coefficient",
            AnatomyVars {
                friction_coefficient: -0.1,
                ..thesis_vars()
            },
        ),
        (
            "friction_coefficient",
            AnatomyVars {
                friction_coefficient: f64::NAN,
                ..thesis_vars()
            },
        ),
        (
            "tangential_stiffness_scale",
            AnatomyVars {
                tangential_stiffness_scale: 0.0,
                ..thesis_vars()
            },
        ),
        (
            "tangential_stiffness_scale",
            AnatomyVars {
                tangential_stiffness_scale: -1.0,
                ..thesis_vars()
            },
        ),
        (
            "placement",
            AnatomyVars {
                placement: 3,
                ..thesis_vars()
            },
        ),
        (
            "back",
            AnatomyVars {
                back: -1,
                ..thesis_vars()
            },
        ),
    ];
    for (name, mut vars) in cases {
        let mut fmu = AnatomyFmu::new(&vars, None).unwrap();
        match fmu.exit_initialization(&mut vars) {
            Err(ModelError::Error(m)) => {
                assert!(m.contains(name) && !m.contains('\n'), "{name}: {m}")
            }
            other => panic!("{name}: {other:?}"),
        }
        assert!(fmu.core.is_none(), "{name}: a model was built");
    }
    // A negative tangential stiffness input is refused in the step (Discard), naming it.
    let mut vars = AnatomyVars {
        contact: 1,
        ..thesis_vars()
    };
    let mut fmu = AnatomyFmu::new(&vars, None).unwrap();
    fmu.exit_initialization(&mut vars).unwrap();
    vars.tangential_stiffness_3 = -5.0;
    match fmu.do_step(0.0, 1.0, &mut vars) {
        Err(ModelError::Discard(m)) => assert!(m.contains("tangential_stiffness_3"), "{m}"),
        other => panic!("{other:?}"),
    }
}

// ---------------------------------------------------- damaged FMU states

mod damaged_states {
    use crate::AnatomyFmu;
    use fmu_runtime::fmi2::fmi2Component;
    use fmu_runtime::testing::{check_damaged_states, check_fuzz_calls, check_fuzz_states};
    use fmu_runtime::testing::{forged_state_is_refused, replace_last, Master, Run};
    use rand_chacha::rand_core::{RngCore, SeedableRng};

    /// The FMU's defaults (the membranes' inputs are their start values, Table 5-7 at the
    /// nominal input).
    fn ready(m: &Master<AnatomyFmu>, name: &str) -> fmi2Component {
        m.ready(name, None, &[])
    }

    /// The couch moving by a few millimetres and tenths of a degree.
    fn inputs(m: &Master<AnatomyFmu>, c: fmi2Component, k: usize) {
        let s = (k as f64 + 1.0).sin();
        m.set(c, "couch_tx", 0.002 * s);
        m.set(c, "couch_rz", 0.003 * s);
    }

    fn run() -> Run<'static, AnatomyFmu> {
        Run::new(&ready, &inputs, 1.0, 2)
    }

    #[test]
    fn a_forged_compression_or_friction_is_refused_and_the_instance_steps_on() {
        // A compression after the warm-up, read as its output (= the core's `compression`,
        // serialized after the variables, so its last copy in the bytes).
        let x = run().after_warmup("compression_1");
        assert!(x > 0.0, "{x}");
        // Its last copy is the core's compression of actuator 1: no later field holds the same
        // bits (the head's vertices lie on the f32 grid, which breaks the mirror symmetry of
        // the side pairs in the last bits).
        forged_state_is_refused(
            &run(),
            &|p| replace_last(p, x, f64::NAN),
            "compression NaN of actuator 1 must be finite",
        );
        // The friction coefficient of the core (after the parameter's copy) made negative.
        let mu = anatomy::contact::DEFAULT_FRICTION;
        forged_state_is_refused(
            &run(),
            &|p| replace_last(p, mu, -mu),
            "anatomy: contact law is not that of the parameters",
        );
    }

    #[test]
    fn a_damaged_serialized_state_is_refused_and_the_instance_stays_usable() {
        check_damaged_states(&run());
    }

    #[test]
    fn fuzzed_serialized_states_never_reach_a_panic() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x17_11_08);
        // Each accepted state is stepped three times (an equilibrium each): few unoptimised.
        let n = if cfg!(debug_assertions) { 60 } else { 400 };
        let r = check_fuzz_states("anatomy", &run(), n, &mut || rng.next_u64());
        // Kinds 3-8 (2/3 of the mutations) are refused past the envelope often enough that
        // the FMU's checks are exercised (a count of this seed, with margin).
        assert!(r.refused_inside > n / 10, "{r:?}");
    }

    #[test]
    fn random_call_sequences_never_return_fatal() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x17_11_09);
        let n = if cfg!(debug_assertions) { 10 } else { 60 };
        let r = check_fuzz_calls("anatomy", &run(), n, 40, &mut || rng.next_u64());
        // The sequences reach the parts they are for (counts of this seed, with margin: 1 in
        // 4 calls is a step, 3 in 20 a (de)serialization; about a third are refused).
        assert!(r.steps > n && r.error > 4 * n && r.mutated > n, "{r:?}");
    }
}

// ---------------------------------------------------- the patient's own surface

mod surface_file {
    use crate::AnatomyFmu;
    use fmu_runtime::fmi2::fmi2Status;
    use fmu_runtime::testing::Master;

    #[test]
    fn a_surface_that_is_no_closed_mesh_is_fmi2error_with_a_log_line_naming_the_file() {
        // Through the C ABI: fmi2SetString of `surface` to a file that is not there, to a
        // mesh with one triangle removed (not closed) and to one without triangles:
        // fmi2ExitInitializationMode returns fmi2Error and the last log line names the file
        // and what is wrong with it; the generated head written out initialises.
        let dir = std::env::temp_dir().join(format!("anatomy-fmu-surface-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let g = anatomy::surface::joined(&anatomy::mesh::HeadNeckMesh::thesis());
        let mut open = g.clone();
        open.triangles.pop();
        let mut empty = g.clone();
        empty.triangles.clear();
        let write = |name: &str, text: String| {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            p.to_string_lossy().into_owned()
        };
        let cases = [
            (
                dir.join("missing.ply").to_string_lossy().into_owned(),
                "No such file",
            ),
            (
                write("open.ply", anatomy::surface::write_ply(&open)),
                "not closed",
            ),
            (
                write("empty.obj", anatomy::surface::write_obj(&empty)),
                "no triangles",
            ),
        ];
        let m = Master::<AnatomyFmu>::new();
        for (path, what) in &cases {
            let c = m.initializing("a", None);
            assert_eq!(m.set_string(c, "surface", path), fmi2Status::fmi2OK);
            assert_eq!(m.exit_initialization(c), fmi2Status::fmi2Error, "{path}");
            let last = m.last();
            assert!(
                last.contains("surface") && last.contains(path.as_str()) && last.contains(what),
                "{last}"
            );
            m.free(c);
        }
        let good = write("head.ply", anatomy::surface::write_ply(&g));
        let c = m.initializing("a", None);
        assert_eq!(m.set_string(c, "surface", &good), fmi2Status::fmi2OK);
        assert_eq!(
            m.exit_initialization(c),
            fmi2Status::fmi2OK,
            "{:#?}",
            m.messages()
        );
        m.free(c);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
