//! Shared by the parameter-estimation test and example: the patient model (geometric membranes,
//! body and skull registered) as plant and nominal model, and one fraction of Algorithm 1
//! (Section 7-5-1) on it without noise.
#![allow(dead_code)]

use controller::{Controller, Input, NominalModel, Observation, Pose, Roi, Settings, State};
use nalgebra::{DVector, Vector3};
use patient::{MembraneModel, Membranes, Parameters, Patient};

/// The median patient with the geometric membranes (Section 5-5-2: no tables), body and skull
/// registered (Section 7-5-2).
pub fn plant() -> Patient {
    let mut p = Patient::new(
        Membranes::table_5_7(&MembraneModel::Geometric).unwrap(),
        Parameters::default(),
    )
    .unwrap();
    p.rois = vec![Roi::Body, Roi::Skull];
    p
}

/// A body offset in the directions of Eq. (7-39): axial rotation (deg), LR and CC (mm).
pub fn offset(rz_deg: f64, tx_mm: f64, ty_mm: f64) -> Pose {
    Pose::new(
        0.0,
        0.0,
        rz_deg.to_radians(),
        tx_mm * 1e-3,
        ty_mm * 1e-3,
        0.0,
    )
}

/// Largest 3D rotation (deg) and translation (mm) error over the ROIs (App. B-3).
pub fn errors_3d(r: &DVector<f64>, y: &DVector<f64>) -> (f64, f64) {
    let e = r - y;
    let n = e.len() / 6;
    let rot = (0..n)
        .map(|i| e.rows(6 * i, 3).norm().to_degrees())
        .fold(0.0, f64::max);
    let tra = (0..n)
        .map(|i| e.rows(6 * i + 3, 3).norm() * 1e3)
        .fold(0.0, f64::max);
    (rot, tra)
}

/// What one fraction leaves for the parameter update (Eq. 7-37).
pub struct Fraction {
    /// The controller's final state estimate `x_hat_l` (after the last registration).
    pub estimate: State,
    /// The input `u_l` under which the last registration was taken.
    pub input: Input,
    /// That registration (body, skull), noise-free.
    pub registration: Vec<Pose>,
    /// The plant's true state at that registration.
    pub truth: State,
    /// 3D errors (deg, mm) per iteration, before each correction.
    pub errors: Vec<(f64, f64)>,
}

/// One fraction of Algorithm 1 on `plant` with the controller's nominal model `nominal`,
/// noise-free, `iterations` registrations (each followed by a correction). The start is the
/// plant's own reference (pose `r`, input `u0` of Eq. 7-38 fitted at treatment planning to the
/// patient). The plant settles from its last equilibrium (as the Anatomy FMU does).
pub fn fraction(
    plant: &Patient,
    nominal: &patient::nominal::Nominal,
    r: &DVector<f64>,
    u0: &Input,
    pb: &Pose,
    iterations: usize,
) -> Result<Fraction, String> {
    let mut s = Settings::thesis(2);
    // Keep correcting (the stop heuristic would end the fraction early).
    s.aligned_rotation = 1e-12;
    s.aligned_translation = 1e-12;
    let mut c = Controller::new(nominal, s, r.clone(), *u0).map_err(|e| e.to_string())?;
    let cfg = plant
        .configure(pb)
        .map_err(|e| format!("plant placement: {e}"))?;
    let mut truth = plant.clone();
    truth.body_offset = *pb;
    let mut q = cfg.placed;
    let mut errors = Vec::new();
    let mut last = None;
    for k in 0..iterations {
        let u = *c.input();
        let (couch, um) = (controller::couch_command_of(&u), controller::pistons_of(&u));
        let zero = Vector3::zeros();
        q = plant
            .solve_from(&cfg, &couch, &um, &zero, &q)
            .or_else(|_| plant.solve(&cfg, &couch, &um, &zero))
            .map_err(|e| format!("plant equilibrium, iteration {k}: {e}"))?
            .equilibrium
            .q;
        let x = controller::state(&couch, pb, &q);
        let y = plant.output(&x, &u);
        errors.push(errors_3d(r, &y));
        let poses: Vec<Pose> = (0..2)
            .map(|i| y.fixed_rows::<6>(6 * i).into_owned())
            .collect();
        let obs = Observation {
            poses: poses.clone(),
            valid: vec![true, true],
            forces: truth
                .forces(&q, &um)
                .map_err(|e| format!("plant forces, iteration {k}, u^m {um:.3?}: {e}"))?
                .force,
            couch_pose: couch,
            kill: false,
        };
        let out = c
            .step(nominal, &obs)
            .map_err(|e| format!("controller, iteration {k}: {e}"))?;
        last = Some((out.estimate.unwrap(), u, poses, x));
    }
    let (estimate, input, registration, truth) = last.expect("at least one iteration");
    Ok(Fraction {
        estimate,
        input,
        registration,
        truth,
        errors,
    })
}
