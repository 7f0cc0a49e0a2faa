//! Shared by the parameter-estimation test and example: the patient model (geometric membranes,
//! body and skull registered) as plant and nominal model, the series of Fig. 7-9 (the estimator's
//! prior, the patient of each fraction by Eq. 7-40, the body offsets) and one fraction of
//! Algorithm 1 (Section 7-5-1) on it without noise.
#![allow(dead_code)]

use controller::params::thesis_measurement_noise;
use controller::{
    errors_3d, Controller, Input, NominalModel, Observation, ParameterEstimator, Pose, Roi,
    Settings, State,
};
use nalgebra::{DMatrix, DVector, Vector3};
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

/// Body offsets of the ten fractions, within one standard deviation of Eq. (7-39).
pub fn offsets() -> [Pose; 10] {
    [
        offset(0.5, 1.0, -1.5),
        offset(-0.8, -2.0, 0.5),
        offset(0.3, 1.5, 2.0),
        offset(-0.2, -0.5, -2.2),
        offset(0.9, 2.2, 1.0),
        offset(-0.6, 0.8, -1.0),
        offset(0.4, -1.8, 1.6),
        offset(-1.0, 1.2, 0.3),
        offset(0.7, -1.1, -0.7),
        offset(-0.3, 2.0, 1.2),
    ]
}

/// Metres of neck length per unit of the neck length scale: `(s - 1)` times the C1-skull
/// point's height, 123.5 mm (`patient::model::Parameters::neck_length`).
pub const NECK_METRES_PER_SCALE: f64 = 0.1235;

/// The estimator of the series, at `theta0`: prior 10 % on the neck length scale and 0.5 kg on
/// the mass; random walk (Eq. 7-36): the length is static (1e-3 per fraction), the mass may
/// drift 0.05 kg per fraction; the registration noise of Eq. (7-34).
pub fn estimator(theta0: &DVector<f64>) -> ParameterEstimator {
    let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![0.1f64.powi(2), 0.5f64.powi(2)]));
    let q_theta =
        DMatrix::from_diagonal(&DVector::from_vec(vec![1e-3f64.powi(2), 0.05f64.powi(2)]));
    ParameterEstimator::new(theta0.clone(), p0, q_theta, thesis_measurement_noise())
}

/// The simulated patient of fraction `l`, Eq. (7-40): `theta_l = diag(1, 0.95^0.1)^l theta_0`
/// with the neck length 10 % longer than nominal.
pub fn fraction_parameters(base: &Patient, theta0: &DVector<f64>, l: usize) -> Parameters {
    Parameters {
        neck_length_scale: 1.1,
        head_mass: theta0[1] * 0.95f64.powf(0.1 * l as f64),
        ..base.parameters
    }
}

/// `base`'s parameters with the estimate `theta` (neck length scale, head mass).
pub fn estimated_parameters(base: &Patient, theta: &DVector<f64>) -> Parameters {
    Parameters {
        neck_length_scale: theta[0],
        head_mass: theta[1],
        ..base.parameters
    }
}

/// The controller's nominal model with the estimate `theta`.
pub fn nominal_with(base: &Patient, theta: &DVector<f64>) -> patient::nominal::Nominal {
    patient::nominal::Nominal::new(
        base.with_parameters(estimated_parameters(base, theta))
            .expect("estimate in the model's range"),
    )
}

/// The plant of one fraction, `base` with `truth`, and its own reference (pose `r`, input `u0`
/// of Eq. 7-38, fitted at treatment planning).
pub fn fraction_start(base: &Patient, truth: Parameters) -> (Patient, DVector<f64>, Input) {
    let plant = base.with_parameters(truth).expect("valid parameters");
    let pr = plant.reference().expect("the patient's reference input");
    let u0 = controller::input(&Pose::zeros(), &pr.input);
    let r = plant.output(
        &controller::state(&Pose::zeros(), &Pose::zeros(), &pr.q),
        &u0,
    );
    (plant, r, u0)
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
