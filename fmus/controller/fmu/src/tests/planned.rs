//! The planned reference (`use_planned_reference`, `planned_<roi>_<axis>`): equal to the
//! nominal model's own it changes nothing, shifted it moves the command, non-finite it is refused.

use super::*;

/// The reported reference poses `reference_<roi>_<axis>` (body, c5, c2, skull).
fn reported_reference(v: &ControllerVars) -> [[f64; 6]; 4] {
    [
        [
            v.reference_body_rx,
            v.reference_body_ry,
            v.reference_body_rz,
            v.reference_body_tx,
            v.reference_body_ty,
            v.reference_body_tz,
        ],
        [
            v.reference_c5_rx,
            v.reference_c5_ry,
            v.reference_c5_rz,
            v.reference_c5_tx,
            v.reference_c5_ty,
            v.reference_c5_tz,
        ],
        [
            v.reference_c2_rx,
            v.reference_c2_ry,
            v.reference_c2_rz,
            v.reference_c2_tx,
            v.reference_c2_ty,
            v.reference_c2_tz,
        ],
        [
            v.reference_skull_rx,
            v.reference_skull_ry,
            v.reference_skull_rz,
            v.reference_skull_tx,
            v.reference_skull_ty,
            v.reference_skull_tz,
        ],
    ]
}

/// Sets `planned_<roi>_<axis>` to `p` (body, c5, c2, skull) and `use_planned_reference`.
fn set_planned(v: &mut ControllerVars, p: &[[f64; 6]; 4]) {
    v.use_planned_reference = true;
    [
        &mut v.planned_body_rx,
        &mut v.planned_body_ry,
        &mut v.planned_body_rz,
        &mut v.planned_body_tx,
        &mut v.planned_body_ty,
        &mut v.planned_body_tz,
        &mut v.planned_c5_rx,
        &mut v.planned_c5_ry,
        &mut v.planned_c5_rz,
        &mut v.planned_c5_tx,
        &mut v.planned_c5_ty,
        &mut v.planned_c5_tz,
        &mut v.planned_c2_rx,
        &mut v.planned_c2_ry,
        &mut v.planned_c2_rz,
        &mut v.planned_c2_tx,
        &mut v.planned_c2_ty,
        &mut v.planned_c2_tz,
        &mut v.planned_skull_rx,
        &mut v.planned_skull_ry,
        &mut v.planned_skull_rz,
        &mut v.planned_skull_tx,
        &mut v.planned_skull_ty,
        &mut v.planned_skull_tz,
    ]
    .into_iter()
    .zip(p.iter().flatten())
    .for_each(|(o, x)| *o = *x);
}

#[test]
fn planned_reference_equal_to_the_own_one_changes_nothing() {
    // With use_planned_reference and planned poses = the nominal model's own reference poses
    // (what reference_* report without it), the controller is the same one: every output bit
    // for bit over two iterations, a new_fraction restart with parameter estimation (which
    // rebuilds the nominal model and must keep the planned r), a serialized state restored,
    // and one more iteration.
    let p = plant(MembraneModel::Geometric);
    let mut own = ControllerVars {
        parameter_estimation: true,
        ..geometric_vars()
    };
    let mut m_own = initialized(&mut own, None).unwrap();
    let r = reported_reference(&own);
    let mut planned = ControllerVars {
        parameter_estimation: true,
        ..geometric_vars()
    };
    set_planned(&mut planned, &r);
    let mut m_planned = initialized(&mut planned, None).unwrap();
    assert_eq!(reported_reference(&planned), r);
    assert_eq!(output_bits(&own), output_bits(&planned));
    let run = |m: &mut ControllerFmu, v: &mut ControllerVars, pb: &Pose| {
        let u = command(v);
        let (y, f) = measure(&p, &u, pb);
        set_inputs(v, &y, &f, &controller::couch_command_of(&u));
        m.do_step(0.0, 1.0, v).unwrap();
    };
    for _ in 0..2 {
        run(&mut m_own, &mut own, &body_offset());
        run(&mut m_planned, &mut planned, &body_offset());
        assert_eq!(output_bits(&own), output_bits(&planned));
        assert_eq!(own.status, planned.status);
    }
    for v in [&mut own, &mut planned] {
        v.new_fraction = true;
    }
    m_own.do_step(0.0, 1.0, &mut own).unwrap();
    m_planned.do_step(0.0, 1.0, &mut planned).unwrap();
    for v in [&mut own, &mut planned] {
        v.new_fraction = false;
    }
    assert_eq!(output_bits(&own), output_bits(&planned));
    assert_eq!(own.status_text, planned.status_text);
    let bytes = postcard::to_allocvec(&(&m_planned, &planned)).unwrap();
    let (mut m2, mut v2): (ControllerFmu, ControllerVars) = postcard::from_bytes(&bytes).unwrap();
    assert_eq!(m2.controller(), m_planned.controller());
    let pb = Pose::new(0.0, 0.0, deg(-0.5), mm(-1.5), mm(1.0), 0.0);
    run(&mut m_own, &mut own, &pb);
    run(&mut m_planned, &mut planned, &pb);
    run(&mut m2, &mut v2, &pb);
    assert_eq!(output_bits(&own), output_bits(&planned));
    assert_eq!(output_bits(&v2), output_bits(&planned));
    assert_eq!(reported_reference(&v2), r);
}

#[test]
fn a_shifted_planned_pose_moves_the_first_command_toward_it() {
    // Plant = nominal model, noise-free, with a body offset. Planned poses = the own reference
    // with body and skull shifted +3 mm LR (x): the patient is to lie 3 mm further left, so the
    // first couch command must move +x relative to the unshifted case (the couch carries both
    // ROIs rigidly; Eq. 7-3), by a sizeable part of the 3 mm; and the reported reference is
    // the shifted one. The same shift of -3 mm moves it the other way.
    let p = plant(MembraneModel::Geometric);
    let first = |shift: f64| {
        let mut v = geometric_vars();
        let r0 = {
            let mut w = geometric_vars();
            initialized(&mut w, None).unwrap();
            reported_reference(&w)
        };
        let mut r = r0;
        if shift != 0.0 {
            r[0][3] += shift;
            r[3][3] += shift;
            set_planned(&mut v, &r);
        }
        let mut m = initialized(&mut v, None).unwrap();
        assert_eq!(reported_reference(&v), r);
        let u = command(&v);
        let (y, f) = measure(&p, &u, &body_offset());
        set_inputs(&mut v, &y, &f, &controller::couch_command_of(&u));
        m.do_step(0.0, 1.0, &mut v).unwrap();
        (v.couch_command(), v.status_text.clone())
    };
    let (c0, s0) = first(0.0);
    let (cp, sp) = first(mm(3.0));
    let (cm, sm) = first(mm(-3.0));
    eprintln!(
        "couch tx: unshifted {:.3} mm ({s0}), +3 mm {:.3} mm ({sp}), -3 mm {:.3} mm ({sm})",
        c0[3] * 1e3,
        cp[3] * 1e3,
        cm[3] * 1e3
    );
    assert!(cp[3] - c0[3] > mm(1.0), "{:?} vs {:?}", cp, c0);
    assert!(c0[3] - cm[3] > mm(1.0), "{:?} vs {:?}", cm, c0);
}

#[test]
fn a_non_finite_planned_pose_of_a_roi_in_use_is_refused() {
    let ok = {
        let mut w = geometric_vars();
        initialized(&mut w, None).unwrap();
        reported_reference(&w)
    };
    // Skull in use (the default body + skull): refused, naming the variable.
    for bad in [f64::NAN, f64::INFINITY] {
        let mut r = ok;
        r[3][5] = bad;
        let mut v = geometric_vars();
        set_planned(&mut v, &r);
        let err = initialized(&mut v, None).unwrap_err();
        assert!(
            matches!(&err, ModelError::Error(m) if m.contains("planned_skull_tz")),
            "{err}"
        );
    }
    // C5 not in use: its planned pose is not read.
    let mut r = ok;
    r[1][0] = f64::NAN;
    let mut v = geometric_vars();
    set_planned(&mut v, &r);
    initialized(&mut v, None).unwrap();
    // Without use_planned_reference the planned values are not read at all.
    let mut v = geometric_vars();
    v.planned_body_rx = f64::NAN;
    initialized(&mut v, None).unwrap();
    assert_eq!(reported_reference(&v), ok);
}
