//! Closed loop of the controller library on the nominal model itself: the `patient` crate is
//! both the controller's nominal model and the plant (noise-free, identical parameters), as in
//! Algorithm 1 (Section 7-5-1) without noise. Each iteration the plant settles from its last
//! equilibrium (as the Anatomy FMU does), the ROIs (body, skull, Section 7-5-2) are registered
//! exactly and the forces measured at the true contacts; the controller corrects.
//!
//! Expected (a model that matches the plant exactly, linearised at each iteration): the
//! weighted tracking error `||L^-1 (r - y)||^2` of Eq. (7-22) never grows, and where the
//! reference is reachable it falls towards 0 over the iterations, for the four controller
//! variants of Fig. 7-4. The EKF (observer variants) must fuse its prior with each new
//! registration so that its state error falls.
//!
//! The body offsets: one near one standard deviation of Eq. (7-39) in each direction, and
//! three from failed or diverging trials of the co-simulation (`results/two_roi_fc_ob`, trials
//! 5, 50, 65: up to 1.7 deg and 3.3 mm). Before the fixes of the step check and of the EKF's
//! prior and equilibrium branch (see the `controller` crate docs) these grew to 11-14 deg after
//! two or three corrections on this plant.
//!
//! Geometric membranes (Section 5-5-2): no tables, a few seconds in release.

// Negated comparisons on purpose: a NaN must count as a failure.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use controller::{
    errors_3d, Controller, NominalModel, Observation, Options, Pose, Roi, Settings, Status,
};
use nalgebra::{DVector, Vector3};
use patient::{MembraneModel, Membranes, Parameters, Patient};

fn plant() -> Patient {
    let mut p = Patient::new(
        Membranes::table_5_7(&MembraneModel::Geometric).unwrap(),
        Parameters::default(),
    )
    .unwrap();
    p.rois = vec![Roi::Body, Roi::Skull];
    p
}

/// `||L^-1 (r - y)||^2` with `L_0` = 0.4 deg, 0.7 mm (Eq. 7-22, read as standard deviations).
fn weighted(r: &DVector<f64>, y: &DVector<f64>) -> f64 {
    let e = r - y;
    (0..e.len())
        .map(|i| {
            e[i] / if i % 6 < 3 {
                0.4f64.to_radians()
            } else {
                0.7e-3
            }
        })
        .map(|x| x * x)
        .sum()
}

struct Run {
    tracking: Vec<f64>,
    errors: Vec<(f64, f64)>,
    statuses: Vec<Status>,
    estimate_errors: Vec<f64>,
}

/// `iterations` corrections of body offset `pb` with `options`; the aligned thresholds are
/// set to ~0 so that the controller keeps correcting.
fn run(p: &Patient, pb: &Pose, options: Options, iterations: usize) -> Run {
    let reference = p.reference().unwrap();
    let u0 = controller::input(&Pose::zeros(), &reference.input);
    let x0 = controller::state(&Pose::zeros(), &Pose::zeros(), &reference.q);
    let r = p.output(&x0, &u0);
    let cfg = p.configure(pb).unwrap();
    let mut s = Settings::thesis(2);
    s.options = options;
    s.aligned_rotation = 1e-12;
    s.aligned_translation = 1e-12;
    let mut nominal = p.clone();
    let mut c = Controller::new(&nominal, s, r.clone(), u0).unwrap();
    let mut truth = p.clone();
    truth.body_offset = *pb;
    let mut q = cfg.placed;
    let mut out = Run {
        tracking: vec![],
        errors: vec![],
        statuses: vec![],
        estimate_errors: vec![],
    };
    for _ in 0..iterations {
        let u = *c.input();
        let (couch, um) = (controller::couch_command_of(&u), controller::pistons_of(&u));
        // From the last equilibrium, else from the placed head (as the Anatomy FMU).
        let zero = Vector3::zeros();
        q = p
            .solve_from(&cfg, &couch, &um, &zero, &q)
            .or_else(|_| p.solve(&cfg, &couch, &um, &zero))
            .unwrap_or_else(|e| {
                panic!(
                    "plant: {e} ({options:?}, pb {pb:?}, after {:?})",
                    out.errors
                )
            })
            .equilibrium
            .q;
        let x = controller::state(&couch, pb, &q);
        let y = p.output(&x, &u);
        out.tracking.push(weighted(&r, &y));
        out.errors.push(errors_3d(&r, &y));
        // As the FMU face: the force model's contacts at the estimated body offset.
        if let Some(est) = c.estimate() {
            nominal.body_offset = controller::body_of(&est.x);
        }
        let obs = Observation {
            poses: (0..2)
                .map(|i| y.fixed_rows::<6>(6 * i).into_owned())
                .collect(),
            valid: vec![true, true],
            forces: truth.forces(&q, &um).unwrap().force,
            couch_pose: couch,
            kill: false,
        };
        let step = c.step(&nominal, &obs).unwrap();
        out.statuses.push(step.status);
        out.estimate_errors
            .push(step.estimate.map(|e| (e - x).amax()).unwrap_or(f64::NAN));
    }
    out
}

fn offset(rz_deg: f64, tx_mm: f64, ty_mm: f64) -> Pose {
    Pose::new(
        0.0,
        0.0,
        rz_deg.to_radians(),
        tx_mm * 1e-3,
        ty_mm * 1e-3,
        0.0,
    )
}

#[test]
fn the_alignment_error_never_grows_and_falls_towards_zero() {
    let p = plant();
    let offsets = [
        ("1 sd", offset(1.0, 2.2, -2.2)),
        ("trial 5", offset(1.4596, -2.622, 0.9205)),
        ("trial 50", offset(-0.871, -1.421, 1.6482)),
        ("trial 65", offset(-1.669, -1.438, -3.263)),
    ];
    let mut failures = Vec::new();
    for (name, pb) in offsets {
        for options in Options::ALL {
            let r = run(&p, &pb, options, 6);
            eprintln!(
                "{name} {options:?}:\n  ||L^-1 e||^2 {:.4?}\n  3D errors (deg, mm) {:.4?}\n  EKF max |x_hat - x| {:?}\n  {:?}",
                r.tracking, r.errors, r.estimate_errors.iter().map(|e| format!("{e:.1e}")).collect::<Vec<_>>(), r.statuses
            );
            // Never grows (beyond 1e-6 of the start: round-off and the QP's tolerance).
            let slack = 1e-6 * r.tracking[0];
            if r.tracking.windows(2).any(|w| !(w[1] <= w[0] + slack)) {
                failures.push(format!("{name} {options:?}: grows {:?}", r.tracking));
            }
            // Falls: after five corrections below 1 % of the start, i.e. 0.1 of the error
            // (a limit of the piston range, status Saturated, may hold it above that).
            let last = *r.tracking.last().unwrap();
            let reachable = *r.statuses.last().unwrap() != Status::Saturated;
            if reachable && !(last < 1e-2 * r.tracking[0]) {
                failures.push(format!("{name} {options:?}: stalls {:?}", r.tracking));
            }
            // The EKF's estimate improves with each registration of the corrected head.
            if options.observer {
                let e = &r.estimate_errors;
                if !(e[e.len() - 1] < e[0]) {
                    failures.push(format!("{name} {options:?}: EKF {e:?}"));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

// The closed-loop parameter estimation of Eq. (7-40) (Fig. 7-9), formerly an ignored test
// here, is `fmus/controller/tests/parameter_estimation.rs` (it converges since the body offset
// is refitted in the update, see `controller::estimation`).

#[test]
fn head_mass_is_far_less_observable_than_the_neck_length() {
    // Section 7-5-4: "the singular value of the observability matrix for the mass is
    // approximately 2000 times lower than that of the neck length". Here: the columns of
    // R^-1/2 dy/dtheta (Eq. 7-37, R of Eq. 7-34, central differences of the re-solved
    // equilibrium) at the reference of the nominal patient, body and skull registered; the
    // neck length scale converted to metres of neck length ((s - 1) 123.5 mm, patient::model).
    use controller::estimation::observability;
    use controller::params::thesis_measurement_noise;
    use controller::ParametricModel;
    let p = plant();
    let r = p.reference().unwrap();
    let x = controller::state(&Pose::zeros(), &Pose::zeros(), &r.q);
    let u = controller::input(&Pose::zeros(), &r.input);
    let h = p
        .parameter_jacobian(&x, &u, &p.nominal_parameters())
        .unwrap();
    let rep = observability(&h, &thesis_measurement_noise(), 2);
    let per_metre = rep.column_norms[0] / 0.1235;
    let ratio = per_metre / rep.column_norms[1];
    eprintln!(
        "singular values of R^-1/2 H (scale, kg): {:?}; column norms: neck {:.4e} per m, mass \
         {:.4e} per kg; ratio {ratio:.0} (thesis ~2000)",
        rep.singular_values.as_slice(),
        per_metre,
        rep.column_norms[1]
    );
    assert!(ratio > 100.0, "{ratio}");
    assert!(rep.singular_values.iter().all(|s| *s > 0.0), "full rank");
}
