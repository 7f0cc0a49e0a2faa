//! Unit tests of the FMU face, calling the `Model` impl directly.
//!
//! The plant in these tests is the nominal model itself (the patient crate, same parameters),
//! noise-free: the measurements are its own outputs `y = g(x, u)` at the true equilibrium for
//! a body offset, and the forces its own `F(q, u^m)` at the true contacts. Most tests use the
//! geometric membranes (no tables); one builds the physical no-slip model from a coarse table
//! file in a temporary resource folder (same file format and loading path as the packaged FMU).
//! Run optimised (`cargo test --release -p controller-fmu`): one iteration is ~0.1 s there.

use super::*;
use controller::{errors_3d, Input, NominalModel, Roi};
use fmu_runtime::Model;

/// The FMU's variables with the thesis' nominal model: the point contact of Eq. (6-32), the
/// head placement weighting the CC location and the generated back, as the `patient` crate's
/// defaults that the test plants here use (the FMU's defaults are the decisions of docs/contact.md).
fn thesis_vars() -> ControllerVars {
    ControllerVars {
        contact: 0,
        placement: 0,
        back: 0,
        ..Default::default()
    }
}

fn geometric_vars() -> ControllerVars {
    ControllerVars {
        membrane_model: 0,
        ..thesis_vars()
    }
}

fn initialized(
    vars: &mut ControllerVars,
    resources: Option<&Path>,
) -> Result<ControllerFmu, ModelError> {
    fmu_runtime::testing::initialized(vars, resources)
}

/// The patient crate's model as the FMU builds it by default (body and skull, Section 7-5-2).
fn plant(model: MembraneModel) -> Patient {
    let mut p = Patient::new(Membranes::table_5_7(&model).unwrap(), Parameters::default()).unwrap();
    p.rois = vec![Roi::Body, Roi::Skull];
    p
}

fn pistons(v: &ControllerVars) -> Pistons {
    Pistons::from_column_slice(&v.pistons())
}

fn command(v: &ControllerVars) -> Input {
    controller::input(&Pose::from_column_slice(&v.couch_command()), &pistons(v))
}

/// What the plant shows at input `u` with body offset `pb`: ROI poses (body, skull) and forces.
fn measure(p: &Patient, u: &Input, pb: &Pose) -> (nalgebra::DVector<f64>, Pistons) {
    let couch = controller::couch_command_of(u);
    let um = controller::pistons_of(u);
    let eq = p.equilibrium(&couch, pb, &um).unwrap();
    let x = controller::state(&couch, pb, &eq.q);
    let mut at = p.clone();
    at.body_offset = *pb;
    let f = at.forces(&eq.q, &um).unwrap().force;
    (p.output(&x, u), f)
}

/// Feed the plant's measurement to the inputs (body = block 0, skull = block 1).
fn set_inputs(v: &mut ControllerVars, y: &nalgebra::DVector<f64>, f: &Pistons, couch: &Pose) {
    let b = y.rows(0, 6);
    let s = y.rows(6, 6);
    (
        v.measured_body_rx,
        v.measured_body_ry,
        v.measured_body_rz,
        v.measured_body_tx,
        v.measured_body_ty,
        v.measured_body_tz,
    ) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    (
        v.measured_skull_rx,
        v.measured_skull_ry,
        v.measured_skull_rz,
        v.measured_skull_tx,
        v.measured_skull_ty,
        v.measured_skull_tz,
    ) = (s[0], s[1], s[2], s[3], s[4], s[5]);
    v.valid_body = true;
    v.valid_skull = true;
    (
        v.force_1, v.force_2, v.force_3, v.force_4, v.force_5, v.force_6, v.force_7, v.force_8,
    ) = (f[0], f[1], f[2], f[3], f[4], f[5], f[6], f[7]);
    (
        v.couch_rx, v.couch_ry, v.couch_rz, v.couch_tx, v.couch_ty, v.couch_tz,
    ) = (couch[0], couch[1], couch[2], couch[3], couch[4], couch[5]);
}

/// `||L^-1 (r - y)||^2`, Eq. (7-22), with the default sigmas 0.4 deg and 0.7 mm.
fn weighted(r: &nalgebra::DVector<f64>, y: &nalgebra::DVector<f64>) -> f64 {
    let e = r - y;
    (0..e.len())
        .map(|i| e[i] / if i % 6 < 3 { deg(0.4) } else { mm(0.7) })
        .map(|x| x * x)
        .sum()
}

/// The reference output `r = g(x0, u0)` of the patient crate's Eq. (7-38) reference.
fn reference_output(p: &Patient) -> (nalgebra::DVector<f64>, patient::Reference) {
    let r = p.reference().unwrap();
    let u0 = controller::input(&Pose::zeros(), &r.input);
    let x0 = controller::state(&Pose::zeros(), &Pose::zeros(), &r.q);
    (p.output(&x0, &u0), r)
}

/// A body offset inside Eq. (7-39)'s spread: 0.5 deg about AP, 1 mm LR, -1 mm CC.
fn body_offset() -> Pose {
    Pose::new(0.0, 0.0, deg(0.5), mm(1.0), mm(-1.0), 0.0)
}

#[test]
fn declaration_passes_the_runtime_check() {
    let problems = fmu_runtime::check::<ControllerVars>();
    assert!(problems.is_empty(), "{problems:#?}");
}

#[test]
fn initial_outputs_are_the_eq_7_38_reference_input() {
    // Expected: the patient crate's own Patient::reference() (Eq. 7-38) for the same patient,
    // couch command 0 (Section 7-5-1 step 1), forces F(q0, u0).
    let mut v = geometric_vars();
    v.couch_rx = 0.01; // inputs at initialization do not move the start
    v.kill_switch = true;
    initialized(&mut v, None).unwrap();
    let r = plant(MembraneModel::Geometric).reference().unwrap();
    eprintln!(
        "geometric: u0 = {:?}, F = {:?} N, residual {:e}",
        v.pistons(),
        v.predicted_forces(),
        v.reference_residual
    );
    assert_eq!(pistons(&v), r.input);
    assert_eq!(v.predicted_forces(), <[f64; 8]>::from(r.forces));
    assert_eq!(v.couch_command(), [0.0; 6]);
    assert_eq!(v.status, STATUS_INITIALIZED);
    assert!(!v.repeat_measurement);
    assert_eq!(v.reference_residual, r.residual);
    // The reference poses r = g(x0, u0) of the ROIs in use (body, skull).
    let (y_ref, _) = reference_output(&plant(MembraneModel::Geometric));
    let body = [
        v.reference_body_rx,
        v.reference_body_ry,
        v.reference_body_rz,
        v.reference_body_tx,
        v.reference_body_ty,
        v.reference_body_tz,
    ];
    let skull = [
        v.reference_skull_rx,
        v.reference_skull_ry,
        v.reference_skull_rz,
        v.reference_skull_tx,
        v.reference_skull_ty,
        v.reference_skull_tz,
    ];
    eprintln!("reference body {body:?}, skull {skull:?}");
    assert_eq!(body.as_slice(), y_ref.rows(0, 6).as_slice());
    assert_eq!(skull.as_slice(), y_ref.rows(6, 6).as_slice());
}

#[test]
fn physical_membranes_come_from_the_resource_tables() {
    // Expected: the patient crate's reference with the same (coarse) no-slip tables.
    let dir = tempfile::tempdir().unwrap();
    write_tables(dir.path(), &TableSpec::coarse()).unwrap();
    let mut v = thesis_vars();
    assert_eq!(v.membrane_model, 1, "physical no-slip is the default");
    initialized(&mut v, Some(dir.path())).unwrap();
    let tables = table_file::load(&dir.path().join(NO_SLIP_TABLES)).unwrap();
    // The binary form the FMU reads holds the same tables as the text form, bit for bit.
    let binary = std::fs::read(dir.path().join(NO_SLIP_TABLES_BINARY)).unwrap();
    let from_binary = table_file::read_tables_binary(&binary).unwrap();
    assert_eq!(format!("{from_binary:?}"), format!("{tables:?}"));
    let r = plant(MembraneModel::Physical(Arc::new(tables)))
        .reference()
        .unwrap();
    eprintln!("no-slip (coarse tables): u0 = {:?}", v.pistons());
    assert_eq!(pistons(&v), r.input);
    // With the text form only (an FMU packed before the binary form), the same input.
    std::fs::remove_file(dir.path().join(NO_SLIP_TABLES_BINARY)).unwrap();
    let mut w = thesis_vars();
    initialized(&mut w, Some(dir.path())).unwrap();
    assert_eq!(pistons(&w), r.input);
    // Without resources the physical model is refused, naming the variable.
    let err = initialized(&mut thesis_vars(), None).unwrap_err();
    assert!(
        matches!(&err, ModelError::Error(m) if m.contains("membrane_model")),
        "{err}"
    );
}

#[test]
fn one_iteration_reduces_a_small_misalignment() {
    // Noise-free nominal plant (module docs) with a body offset above the aligned thresholds:
    // the tracking error the controller minimises, ||L^-1 (r - y)||^2 of Eq. (7-22) with the
    // default sigmas 0.4 deg / 0.7 mm, must drop by more than half after the first correction
    // for every controller variant of Fig. 7-4 with the exact C_k (the default). With the
    // block form C_k = [I I J] (component-wise pose errors, no lever arm of a rotation) the
    // EKF mis-attributes the skull's translation and the observer variants only have to
    // improve at all (measured: 54.9 -> 46.3; the no-observer variants are unaffected).
    let p = plant(MembraneModel::Geometric);
    let (r, _) = reference_output(&p);
    let mut failures = Vec::new();
    for pb in [
        Pose::new(0.0, 0.0, deg(1.0), mm(2.0), mm(-2.0), 0.0),
        Pose::new(0.0, 0.0, 0.0, mm(3.0), mm(-3.0), 0.0),
    ] {
        for (force_correction, observer, exact) in [
            (true, true, true),
            (true, false, true),
            (false, true, true),
            (false, false, true),
            (true, true, false),
            (false, true, false),
        ] {
            let mut v = ControllerVars {
                force_correction,
                observer,
                exact_output_jacobian: exact,
                ..geometric_vars()
            };
            let mut m = initialized(&mut v, None).unwrap();
            let mut errs = Vec::new();
            let mut tracking = Vec::new();
            let mut statuses = Vec::new();
            for _ in 0..2 {
                let u = command(&v);
                let (y, f) = measure(&p, &u, &pb);
                errs.push(errors_3d(&r, &y));
                tracking.push(weighted(&r, &y));
                set_inputs(&mut v, &y, &f, &controller::couch_command_of(&u));
                m.do_step(0.0, 1.0, &mut v).unwrap();
                statuses.push(v.status_text.clone());
                assert!(pistons(&v).iter().all(|u| (0.0..=1.0).contains(u)));
            }
            eprintln!(
                "pb {:?} FC {force_correction} OB {observer} exact C {exact}: 3D errors (deg, mm) {errs:.3?}, ||L^-1 e||^2 {tracking:.2?}, {statuses:?}",
                pb.as_slice()
            );
            // With the block form of C_k (exact_output_jacobian = false) the observer variants
            // only have to improve at all: their EKF then ignores the lever arm of rotations.
            let factor = if observer && !exact { 1.0 } else { 0.5 };
            // (written so that a NaN error counts as a failure)
            if tracking[1].is_nan() || tracking[1] >= factor * tracking[0] {
                failures.push((pb, force_correction, observer, exact));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}

#[test]
fn kill_switch_releases_and_holds_the_couch_in_the_same_step() {
    let p = plant(MembraneModel::Geometric);
    let mut v = geometric_vars();
    let mut m = initialized(&mut v, None).unwrap();
    let u = command(&v);
    let (y, f) = measure(&p, &u, &body_offset());
    let couch = Pose::new(deg(0.3), 0.0, deg(-0.2), mm(2.0), 0.0, mm(-1.0));
    set_inputs(&mut v, &y, &f, &couch);
    v.kill_switch = true;
    m.do_step(0.0, 1.0, &mut v).unwrap();
    assert_eq!(v.pistons(), [0.0; 8]);
    assert_eq!(v.couch_command(), <[f64; 6]>::from(couch));
    assert_eq!(v.status, status_code(Status::Released));
    assert_eq!(v.predicted_forces(), [0.0; 8]);
    assert!(!v.repeat_measurement);
}

#[test]
fn invalid_or_nan_registrations_ask_for_a_repeat_without_nan_out() {
    // Eq. (7-10): the body alone is not observable; a NaN pose counts as not registered.
    let p = plant(MembraneModel::Geometric);
    let mut v = geometric_vars();
    let mut m = initialized(&mut v, None).unwrap();
    let start = (v.couch_command(), v.pistons());
    let u = command(&v);
    let (y, f) = measure(&p, &u, &body_offset());
    for case in ["skull invalid", "skull NaN", "force NaN"] {
        set_inputs(&mut v, &y, &f, &Pose::zeros());
        match case {
            "skull invalid" => v.valid_skull = false,
            "skull NaN" => v.measured_skull_tx = f64::NAN,
            _ => v.force_3 = f64::NAN,
        }
        m.do_step(0.0, 1.0, &mut v).unwrap();
        assert_eq!(v.status, status_code(Status::RepeatMeasurement), "{case}");
        assert!(v.repeat_measurement, "{case}");
        assert_eq!((v.couch_command(), v.pistons()), start, "{case}: held");
        assert!(
            v.couch_command()
                .iter()
                .chain(v.pistons().iter())
                .chain(v.predicted_forces().iter())
                .all(|x| x.is_finite()),
            "{case}"
        );
    }
}

#[test]
fn bad_parameters_are_refused_naming_the_variable() {
    let cases: [fmu_runtime::testing::BadParameter<ControllerVars>; 12] = [
        ("f_min", |v| v.f_min = -1.0),
        ("f_max", |v| v.f_max = -1.0),
        ("lambda", |v| v.lambda = -0.1),
        ("sigma", |v| v.sigma = -1.0),
        ("weight_sigma_rotation", |v| v.weight_sigma_rotation = 0.0),
        ("q_device_rotation", |v| v.q_device_rotation = -1e-3),
        ("q_couch_translation", |v| v.q_couch_translation = 0.0),
        ("r_rotation", |v| v.r_rotation = 0.0),
        ("r_translation", |v| v.r_translation = f64::NAN),
        ("max_piston_step", |v| v.max_piston_step = 0.0),
        ("use_body", |v| {
            v.use_body = false;
            v.use_skull = false
        }),
        ("membrane_model", |v| v.membrane_model = 3),
    ];
    fmu_runtime::testing::bad_parameters_are_refused(geometric_vars, &cases, |v| {
        initialized(v, None)
    });
}

#[test]
fn serialized_state_restores_bit_identically() {
    // Two iterations, serialize (postcard, as the runtime does), restore, and compare the
    // controllers (PartialEq over every field) and the next iteration's outputs bit for bit.
    let p = plant(MembraneModel::Geometric);
    let pb = body_offset();
    let mut v = geometric_vars();
    let mut m = initialized(&mut v, None).unwrap();
    for _ in 0..2 {
        let u = command(&v);
        let (y, f) = measure(&p, &u, &pb);
        set_inputs(&mut v, &y, &f, &controller::couch_command_of(&u));
        m.do_step(0.0, 1.0, &mut v).unwrap();
    }
    let bytes = postcard::to_allocvec(&(&m, &v)).unwrap();
    eprintln!("serialized state after 2 iterations: {} bytes", bytes.len());
    let (mut m2, mut v2): (ControllerFmu, ControllerVars) = postcard::from_bytes(&bytes).unwrap();
    let (a, b) = (m.core.as_ref().unwrap(), m2.core.as_ref().unwrap());
    assert_eq!(a.controller, b.controller);
    assert_eq!(a.journal, b.journal);
    assert_eq!(v, v2);
    let u = command(&v);
    let (y, f) = measure(&p, &u, &pb);
    set_inputs(&mut v, &y, &f, &controller::couch_command_of(&u));
    set_inputs(&mut v2, &y, &f, &controller::couch_command_of(&u));
    m.do_step(0.0, 1.0, &mut v).unwrap();
    m2.do_step(0.0, 1.0, &mut v2).unwrap();
    let bits = |v: &ControllerVars| {
        v.couch_command()
            .iter()
            .chain(v.pistons().iter())
            .chain(v.predicted_forces().iter())
            .map(|x| x.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&v), bits(&v2));
    assert_eq!((v.status, &v.status_text), (v2.status, &v2.status_text));
}

#[test]
fn the_remembered_equilibrium_changes_nothing() {
    // Memo only returns what the patient model returned for the same arguments, and the
    // fast configurations of `patient::nominal::Nominal` are the patient's own: one
    // iteration through Memo and one through the patient model directly must agree bit for
    // bit (Controller: PartialEq over every field, StepOutput including the QP).
    let p = plant(MembraneModel::Geometric);
    let mut v = ControllerVars {
        exact_output_jacobian: false,
        ..geometric_vars()
    };
    let m = initialized(&mut v, None).unwrap();
    let core = m.core.as_ref().unwrap();
    let u = command(&v);
    let (y, f) = measure(&p, &u, &body_offset());
    set_inputs(&mut v, &y, &f, &controller::couch_command_of(&u));
    let obs = v.entry(&core.config.rois).observation();
    let (mut a, mut b) = (core.controller.clone(), core.controller.clone());
    let oa = a.step(&core.nominal.patient, &obs).unwrap();
    // (Memo with exact_output_jacobian = true delegates C_k to the patient as well.)
    let ob = b.step(&Memo::new(&core.nominal, true), &obs).unwrap();
    assert_eq!(oa, ob);
    assert_eq!(a, b);
}

#[test]
fn a_nominal_model_failure_rolls_back_and_holds() {
    // A registration far outside the model's range (the skull 150 mm off the reference): the
    // EKF estimate lands where the patient model finds no configuration (placement, contacts
    // or equilibrium fail). Expected: status 6, the controller exactly as before the step, the
    // command held, a repeat asked for, no NaN out.
    let p = plant(MembraneModel::Geometric);
    let mut v = geometric_vars();
    let mut m = initialized(&mut v, None).unwrap();
    let u = command(&v);
    let (y, f) = measure(&p, &u, &Pose::zeros());
    let before = m.controller().unwrap().clone();
    let outputs = (v.couch_command(), v.pistons(), v.predicted_forces());
    set_inputs(&mut v, &y, &f, &Pose::zeros());
    v.measured_skull_tx += 0.15;
    v.measured_body_tx -= 0.15;
    m.do_step(0.0, 1.0, &mut v).unwrap();
    eprintln!("status {}: {}", v.status, v.status_text);
    assert_eq!(v.status, STATUS_MODEL_FAILURE, "{}", v.status_text);
    assert!(v.repeat_measurement);
    assert_eq!(m.controller().unwrap(), &before);
    assert_eq!(
        (v.couch_command(), v.pistons(), v.predicted_forces()),
        outputs
    );
}

#[test]
fn exact_output_jacobian_has_the_pose_sum_structure() {
    // Analytic expectations for C = dg/dx at the reference (couch and body at 0):
    // * couch and body translations move every ROI's translation 1:1 and nothing else;
    // * couch and body rotations rotate every ROI's orientation 1:1 (rotation columns, rows
    //   0-2 = I at zero pose) and move its translation by the lever arm w x p_i
    //   (p_i the ROI position): d t / d r_z = (-p_y, p_x, 0);
    // * the joint columns equal the block form's (the kinematic Jacobian J_i), since the pose
    //   sum with a zero base is the identity map. The block form has no lever arm.
    let mut v = geometric_vars();
    let m = initialized(&mut v, None).unwrap();
    let core = m.core.as_ref().unwrap();
    let p = &core.nominal.patient;
    let u = *core.controller.input();
    let x = core.controller.estimate().unwrap().x;
    let exact = Memo::new(&core.nominal, true).output_jacobian(&x, &u);
    let block = controller::block_output_jacobian(p, &x);
    let y = p.output(&x, &u);
    let mut worst: f64 = 0.0;
    for i in 0..p.rois.len() {
        let pos = y.fixed_rows::<3>(6 * i + 3);
        for base in [0, 6] {
            for k in 0..6 {
                let col = exact.view((6 * i, base + k), (6, 1));
                let mut expected = nalgebra::Vector6::<f64>::zeros();
                if k < 3 {
                    expected[k] = 1.0;
                    let w = nalgebra::Vector3::<f64>::ith(k, 1.0);
                    let lever = w.cross(&pos.into_owned());
                    expected.fixed_rows_mut::<3>(3).copy_from(&lever);
                } else {
                    expected[k] = 1.0;
                }
                worst = worst.max((col - expected).amax());
            }
        }
        let jq = exact.view((6 * i, 12), (6, 5)) - block.view((6 * i, 12), (6, 5));
        worst = worst.max(jq.amax());
    }
    eprintln!("max |C_exact - analytic| = {worst:e}");
    // Analytic on both sides (the pose sum's derivative at a zero base is the identity map).
    assert!(worst < 1e-12, "{worst:e}");
}

#[test]
fn physical_membranes_one_iteration_reduces_a_small_misalignment() {
    // As `one_iteration_reduces_a_small_misalignment`, default variant (FC + OB, exact C_k),
    // with the physical no-slip membranes from coarse resource tables on both sides.
    let dir = tempfile::tempdir().unwrap();
    write_tables(dir.path(), &TableSpec::coarse()).unwrap();
    let tables = table_file::load(&dir.path().join(NO_SLIP_TABLES)).unwrap();
    let p = plant(MembraneModel::Physical(Arc::new(tables)));
    let (r, _) = reference_output(&p);
    let pb = Pose::new(0.0, 0.0, deg(1.0), mm(2.0), mm(-2.0), 0.0);
    let mut v = thesis_vars();
    let mut m = initialized(&mut v, Some(dir.path())).unwrap();
    let mut tracking = Vec::new();
    let mut errs = Vec::new();
    for _ in 0..2 {
        let u = command(&v);
        let (y, f) = measure(&p, &u, &pb);
        tracking.push(weighted(&r, &y));
        errs.push(errors_3d(&r, &y));
        set_inputs(&mut v, &y, &f, &controller::couch_command_of(&u));
        m.do_step(0.0, 1.0, &mut v).unwrap();
    }
    eprintln!(
        "no-slip: 3D errors (deg, mm) {errs:.3?}, ||L^-1 e||^2 {tracking:.2?}, last status {}",
        v.status_text
    );
    assert!(tracking[1] < 0.5 * tracking[0], "{tracking:?}");
}

#[test]
fn new_fraction_restarts_at_the_reference_input_and_keeps_the_estimate() {
    // The step convention between fractions (input `new_fraction`, crate docs): the outputs
    // return to the Eq. (7-38) input (status 0). Without parameter estimation the model is
    // unchanged, so the input is the initial one bit for bit. With it, on the nominal plant
    // itself (noise-free) the parameter update may move the estimate only slightly: the
    // registration is explained by the nominal parameters (expected |d theta| < 1 % of
    // theta), and the journal replay reproduces the whole state after the fraction change.
    let p = plant(MembraneModel::Geometric);
    for estimation in [false, true] {
        let mut v = ControllerVars {
            parameter_estimation: estimation,
            ..geometric_vars()
        };
        let mut m = initialized(&mut v, None).unwrap();
        let start = (v.couch_command(), v.pistons());
        for _ in 0..2 {
            let u = command(&v);
            let (y, f) = measure(&p, &u, &body_offset());
            set_inputs(&mut v, &y, &f, &controller::couch_command_of(&u));
            m.do_step(0.0, 1.0, &mut v).unwrap();
        }
        v.new_fraction = true;
        m.do_step(0.0, 1.0, &mut v).unwrap();
        v.new_fraction = false;
        eprintln!(
            "estimation {estimation}: {} (scale {}, mass {})",
            v.status_text, v.estimated_neck_length_scale, v.estimated_head_mass
        );
        assert_eq!(v.status, STATUS_INITIALIZED, "{}", v.status_text);
        if estimation {
            assert!((v.estimated_neck_length_scale - 1.0).abs() < 0.01);
            assert!(
                (v.estimated_head_mass - anatomy_head_mass()).abs() < 0.01 * anatomy_head_mass()
            );
        } else {
            assert_eq!((v.couch_command(), v.pistons()), start);
            assert_eq!(v.estimated_neck_length_scale, 1.0);
        }
        // The next fraction corrects again, and a restored state is the same controller.
        let bytes = postcard::to_allocvec(&(&m, &v)).unwrap();
        let (m2, _): (ControllerFmu, ControllerVars) = postcard::from_bytes(&bytes).unwrap();
        assert_eq!(m.controller(), m2.controller());
        let u = command(&v);
        let (y, f) = measure(
            &p,
            &u,
            &Pose::new(0.0, 0.0, deg(-0.5), mm(-1.5), mm(1.0), 0.0),
        );
        set_inputs(&mut v, &y, &f, &controller::couch_command_of(&u));
        m.do_step(0.0, 1.0, &mut v).unwrap();
        assert!(
            [2, 4].contains(&v.status),
            "estimation {estimation}: {}",
            v.status_text
        );
    }
}

#[test]
fn initialisation_with_f_min_25_n_and_with_f_min_above_f_max() {
    // Fig. 7-8 cases 2 and 3. Expected: initialisation succeeds (the reference of Eq. 7-38
    // with the F_min bound active, patient crate); with F_min = 25 N every side actuator
    // presses with at least 25 N; with F_min = 25 N > F_max = 20 N the hard bound wins (the
    // soft F_min yields, Table 7-1 note 2): every side force at most F_max. Then one
    // correction of a body offset runs (no model failure) and the predicted side forces respect
    // F_max.
    let p = plant(MembraneModel::Geometric);
    for (f_min, f_max) in [(25.0, 40.0), (25.0, 20.0)] {
        let mut v = ControllerVars {
            f_min,
            f_max,
            ..geometric_vars()
        };
        let mut m = initialized(&mut v, None)
            .unwrap_or_else(|e| panic!("F_min {f_min}, F_max {f_max}: {e}"));
        let f = v.predicted_forces();
        eprintln!(
            "F_min {f_min} F_max {f_max}: reference forces {f:.3?}, u0 {:.3?}",
            v.pistons()
        );
        let tol = 1e-6 * f_min;
        for side in &f[..6] {
            if f_min <= f_max {
                assert!(*side >= f_min - tol, "{f:?}");
            } else {
                assert!(*side <= f_max + tol, "{f:?}");
            }
        }
        let u = command(&v);
        let (y, forces) = measure(&p, &u, &body_offset());
        set_inputs(&mut v, &y, &forces, &controller::couch_command_of(&u));
        m.do_step(0.0, 1.0, &mut v).unwrap();
        eprintln!(
            "  first step: {} predicted {:.3?}",
            v.status_text,
            v.predicted_forces()
        );
        assert_ne!(v.status, STATUS_MODEL_FAILURE, "{}", v.status_text);
        // F_max bounds the clamping force S_N F: the side actuators, not the back pair.
        assert!(v.predicted_forces()[..6].iter().all(|x| *x <= f_max + 1e-6));
    }
}

#[test]
fn the_correction_s_forces_are_at_the_estimated_body_offset() {
    // Defect fixed: before each step the face set the force model's contacts to the body
    // offset of the estimate *before* the update, so at the first correction `F`, `dF/dq`,
    // `dF/du^m` and `N_k` (Eq. 7-27) were those of offset zero. Expected: the predicted
    // forces the FMU outputs, `F + N du`, equal an independent evaluation with the patient
    // model's own `NominalModel` impl (placement and brute-force ray cast, no cache) of
    // `N_k` at the body offset of the estimate after the update (to 1e-9 N); `N_k` at zero
    // offset predicts differently (checked, so the comparison can fail). Body offset: 1 deg
    // axial, 2.2 mm LR and CC (one sd of Eq. 7-39).
    let mut v = geometric_vars();
    let mut m = initialized(&mut v, None).unwrap();
    let p = plant(MembraneModel::Geometric);
    let pb = Pose::new(0.0, 0.0, deg(1.0), mm(2.2), mm(-2.2), 0.0);
    let u = command(&v);
    let (y, f) = measure(&p, &u, &pb);
    set_inputs(&mut v, &y, &f, &controller::couch_command_of(&u));
    m.do_step(0.0, 1.0, &mut v).unwrap();
    assert!(
        [Status::Correcting, Status::Saturated]
            .map(status_code)
            .contains(&v.status),
        "a correction: status {}",
        v.status
    );
    let du = command(&v) - u;
    assert!(du.amax() > 1e-4, "{du:?}");
    let core = m.core.as_ref().unwrap();
    let est = core.controller.estimate().unwrap().x;
    let (couch, body, q, um) = (
        controller::couch_command_of(&u),
        controller::body_of(&est),
        controller::joints_of(&est),
        controller::pistons_of(&u),
    );
    let patient = &core.nominal.patient;
    let eq = patient
        .equilibrium_for_correction_near(&couch, &body, &um, &q)
        .unwrap();
    let n = controller::force_sensitivity(&eq, &patient.forces_at(&body, &q, &um).unwrap());
    let n_zero =
        controller::force_sensitivity(&eq, &patient.forces_at(&Pose::zeros(), &q, &um).unwrap());
    let predicted = Pistons::from_column_slice(&v.predicted_forces());
    let err = (predicted - (f + n * du)).amax();
    let gap = ((f + n_zero * du) - (f + n * du)).amax();
    eprintln!(
        "estimated p^b {:.4?}: |predicted - (F + N(p^b_hat) du)| {err:.1e} N; N at zero offset differs by {gap:.2} N",
        body.as_slice()
    );
    assert!(err < 1e-9, "{err}");
    assert!(gap > 0.1, "{gap}");
}

#[test]
fn a_refused_estimate_is_discarded_and_the_next_fraction_starts_at_the_reference_input() {
    // The Fig. 7-9 run: a fraction ends released (here by the kill switch: u^m = 0), and
    // the parameter update gives an estimate in range that the nominal model refuses (given
    // to `Core::restart` in place of the update's result: with it an actuator cannot press
    // as Eq. 7-38 asks even at u = 1, so it has no input; asserted as a precondition). Before, `new_fraction` then
    // reported a model failure (status 6) and held the released command, every membrane
    // deflated for the whole next fraction. Expected: status 0, the estimate discarded, the
    // outputs at the Eq. (7-38) input of the parameters kept (the initial input bit for bit:
    // the same model), and the next fraction corrects.
    let p = plant(MembraneModel::Geometric);
    let mut v = ControllerVars {
        parameter_estimation: true,
        ..geometric_vars()
    };
    let mut m = initialized(&mut v, None).unwrap();
    let start = (v.couch_command(), v.pistons());
    let u = command(&v);
    let (y, f) = measure(&p, &u, &body_offset());
    set_inputs(&mut v, &y, &f, &controller::couch_command_of(&u));
    m.do_step(0.0, 1.0, &mut v).unwrap();
    v.kill_switch = true;
    m.do_step(0.0, 1.0, &mut v).unwrap();
    v.kill_switch = false;
    assert_eq!(v.status, status_code(Status::Released));
    assert_eq!(v.pistons(), [0.0; 8]);
    let core = m.core.as_mut().unwrap();
    // The first of these in-range estimates that the nominal model refuses. Every neck length
    // scale in (0.5, 1.5) is accepted (geometric membranes: the seat puts a patient whose neck
    // differs with his skull at the device centre); a head mass of 100 kg is refused (the back
    // actuator A4 cannot carry its ~520 N share even at u = 1), and the update can run away
    // in the head mass.
    let mass = anatomy_head_mass();
    let candidates = [(1.3, mass), (1.0, 100.0)];
    let long = candidates
        .into_iter()
        .find(|&theta| Core::start(core.config.clone(), theta, None).is_err())
        .expect("precondition: the nominal model refuses one of the candidate estimates");
    eprintln!("refused estimate: {long:?}");
    // The update's result replaced by the refused estimate (the second half of
    // `next_fraction`), then the step's outputs set as `do_step` sets them.
    let estimator = core.parameters.clone();
    let o = core.restart(long, estimator, "new fraction: parameters estimated".into());
    v.set_outputs(&o);
    eprintln!("{}", v.status_text);
    assert_eq!(v.status, STATUS_INITIALIZED, "{}", v.status_text);
    assert!(v.status_text.contains("discarded"), "{}", v.status_text);
    assert_eq!((v.couch_command(), v.pistons()), start);
    assert_eq!(v.estimated_head_mass, anatomy_head_mass());
    let u = command(&v);
    let (y, f) = measure(&p, &u, &body_offset());
    set_inputs(&mut v, &y, &f, &controller::couch_command_of(&u));
    m.do_step(0.0, 1.0, &mut v).unwrap();
    assert!([2, 4].contains(&v.status), "{}", v.status_text);
}

/// The bits of every output (couch command, pistons, predicted forces).
fn output_bits(v: &ControllerVars) -> Vec<u64> {
    v.couch_command()
        .iter()
        .chain(v.pistons().iter())
        .chain(v.predicted_forces().iter())
        .map(|x| x.to_bits())
        .collect()
}

#[test]
fn a_reset_instance_runs_as_a_fresh_one() {
    // fmi2Reset keeps the core built for the last parameters (Model::reset, `built`). Expected:
    // after a reset every output of initialization and of two iterations bit for bit as a
    // fresh instance's, with the same parameters (the kept core reused, not rebuilt) and with
    // another F_min (rebuilt: the initial input differs), and back.
    let p = plant(MembraneModel::Geometric);
    let pb = body_offset();
    let run = |m: &mut ControllerFmu, v: &mut ControllerVars| {
        m.exit_initialization(v).unwrap();
        let mut bits = vec![output_bits(v)];
        for _ in 0..2 {
            let u = command(v);
            let (y, f) = measure(&p, &u, &pb);
            set_inputs(v, &y, &f, &controller::couch_command_of(&u));
            m.do_step(0.0, 1.0, v).unwrap();
            bits.push(output_bits(v));
        }
        bits
    };
    let fresh = |v: &ControllerVars| {
        let mut v = v.clone();
        let mut m = ControllerFmu::new(&v, None).unwrap();
        run(&mut m, &mut v)
    };
    let nominal = geometric_vars();
    let other = ControllerVars {
        f_min: 18.0,
        ..geometric_vars()
    };
    let (a, b) = (fresh(&nominal), fresh(&other));
    assert_ne!(a[0], b[0]);
    let mut v = nominal.clone();
    let mut m = ControllerFmu::new(&v, None).unwrap();
    assert_eq!(run(&mut m, &mut v), a);
    let kept = m.built.get().cloned().unwrap();
    for (vars, expected, reused) in [
        (&nominal, &a, true),
        (&other, &b, false),
        (&nominal, &a, false),
    ] {
        m.reset(&thesis_vars(), None).unwrap();
        assert!(m.core.is_none());
        let mut v = vars.clone();
        assert_eq!(&run(&mut m, &mut v), expected);
        assert_eq!(Arc::ptr_eq(m.built.get().unwrap(), &kept), reused);
    }
}

// ---------------------------------------------------- damaged FMU states

#[test]
fn with_a_measurement_latency_a_correction_is_held_until_its_registration_arrives() {
    // measurement_latency 3: after the first correction the next two registrations (of a
    // patient that has not moved yet: here the same registration again) are not used, the
    // command is held with status 3 (repeat measurement); the third step corrects again from
    // where latency 1 would have been at its second step. The kill switch is never held back.
    let p = plant(MembraneModel::Geometric);
    let pb = Pose::new(0.0, 0.0, deg(1.0), mm(2.0), mm(-2.0), 0.0);
    let run = |latency: i32, steps: usize, kill_at: Option<usize>| {
        let mut v = ControllerVars {
            measurement_latency: latency,
            ..geometric_vars()
        };
        let mut m = initialized(&mut v, None).unwrap();
        let u0 = command(&v);
        let (y, f) = measure(&p, &u0, &pb);
        let mut out = Vec::new();
        for k in 0..steps {
            // The registration of the patient under the initial command each time: what a
            // master with that latency shows the controller before its command is executed.
            set_inputs(&mut v, &y, &f, &controller::couch_command_of(&u0));
            v.kill_switch = kill_at == Some(k);
            m.do_step(k as f64, 1.0, &mut v).unwrap();
            out.push((v.status, output_bits(&v)));
        }
        out
    };
    let one = run(1, 1, None);
    let three = run(3, 4, None);
    assert_ne!(one[0].0, STATUS_MODEL_FAILURE);
    assert_eq!(three[0], one[0], "the first correction is latency 1's");
    for k in [1, 2] {
        assert_eq!(
            three[k].0,
            status_code(Status::RepeatMeasurement),
            "step {k}"
        );
        assert_eq!(three[k].1, three[0].1, "step {k}: the command is held");
    }
    assert_ne!(three[3].1, three[0].1, "step 3 corrects again");
    // The kill switch in a held step releases at once.
    let killed = run(3, 2, Some(1));
    assert_eq!(killed[1].0, status_code(Status::Released));
    // A latency below 1 is refused, naming the variable.
    let mut v = ControllerVars {
        measurement_latency: 0,
        ..geometric_vars()
    };
    let e = initialized(&mut v, None).unwrap_err();
    assert!(e.to_string().contains("measurement_latency"), "{e}");
}

mod damaged_states;
mod planned;
