//! Parameter estimation between fractions on the patient model (Section 7-4, Eqs. 7-35..7-37;
//! Section 7-5-4, Eq. 7-40, Fig. 7-9), in process: the `patient` crate is the simulated patient
//! and, with the estimated parameters, the controller's nominal model. No measurement noise, as
//! in Fig. 7-9. The series itself is printed by `cargo run --release -p controller --example
//! parameter_estimation`.

mod common;

use common::{fraction, offset, plant};
use controller::params::thesis_measurement_noise;
use controller::{BodyOffset, NominalModel, ParameterEstimator, ParametricModel, Pose};
use nalgebra::{DMatrix, DVector};
use patient::Parameters;

/// Metres of neck length per unit of the neck length scale: `(s - 1)` times the C1-skull
/// point's height, 123.5 mm (`patient::model::Parameters::neck_length`).
const NECK_METRES_PER_SCALE: f64 = 0.1235;

/// Body offsets of the ten fractions, within one standard deviation of Eq. (7-39).
fn offsets() -> [Pose; 10] {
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

#[test]
fn neck_length_is_estimated_within_about_five_fractions_on_the_patient() {
    // Section 7-4, Eq. (7-40), Fig. 7-9: the simulated patient's neck is 10 % longer than
    // nominal (scale 1.1, kept), its head mass loses 5 % per ten fractions. The controller's
    // nominal model starts at the nominal parameters and is rebuilt with the estimate before
    // each fraction; three corrections per fraction, started at the patient's own Eq. (7-38)
    // input (fitted at treatment planning). Expected (Section 7-5-4): the neck length
    // converges within about five fractions (here: within 1 mm of neck length, scale error
    // 0.008, after the fifth and the tenth fraction); the head mass is far less observable
    // (the thesis: its singular value ~2000x lower than the neck length's), so its estimate
    // moves little, but it must stay consistent with its own covariance (within 3 sd).
    let base = plant();
    let theta0 = base.nominal_parameters();
    // Prior: 10 % on the neck length scale, 0.5 kg on the mass; random walk (Eq. 7-36): the
    // length is static (1e-3 per fraction), the mass may drift 0.05 kg per fraction.
    let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![0.1f64.powi(2), 0.5f64.powi(2)]));
    let q_theta =
        DMatrix::from_diagonal(&DVector::from_vec(vec![1e-3f64.powi(2), 0.05f64.powi(2)]));
    let mut est = ParameterEstimator::new(theta0.clone(), p0, q_theta, thesis_measurement_noise());
    // Iterated update (Gauss-Newton, see controller::estimation); p^b refitted (the default).
    est.iterations = 10;
    assert!(matches!(est.body_offset, BodyOffset::Refitted { .. }));
    let mut neck_errors = Vec::new();
    let mut failed = Vec::new();
    let mut first = None;
    for (l, pb) in offsets().iter().enumerate() {
        // Eq. (7-40): theta_l = diag(1, 0.95^0.1)^l theta_0 with the length 10 % longer.
        let truth = Parameters {
            neck_length_scale: 1.1,
            head_mass: theta0[1] * 0.95f64.powf(0.1 * l as f64),
            ..base.parameters
        };
        let plant_l = base.with_parameters(truth).unwrap();
        let pr = plant_l.reference().unwrap();
        let u0 = controller::input(&Pose::zeros(), &pr.input);
        let r = plant_l.output(
            &controller::state(&Pose::zeros(), &Pose::zeros(), &pr.q),
            &u0,
        );
        let nominal = patient::nominal::Nominal::new(
            base.with_parameters(Parameters {
                neck_length_scale: est.theta[0],
                head_mass: est.theta[1],
                ..base.parameters
            })
            .unwrap(),
        );
        match fraction(&plant_l, &nominal, &r, &u0, pb, 3) {
            Ok(f) => {
                let up = est
                    .update_fraction_detailed(
                        &base,
                        &f.estimate,
                        &f.input,
                        &f.registration,
                        &[true, true],
                    )
                    .unwrap();
                eprintln!(
                    "fraction {l}: 3D errors {:.3?}; scale {:.5} (true 1.1), mass {:.3} +- {:.3} kg (true {:.3}); \
                     p^b refitted to {:.1e}; residual {:.2e} -> {:.2e} in {} iterations",
                    f.errors,
                    est.theta[0],
                    est.theta[1],
                    est.p[(1, 1)].sqrt(),
                    truth.head_mass,
                    (up.body_offset - controller::body_of(&f.truth)).amax(),
                    up.residual_before,
                    up.residual_after,
                    up.iterations
                );
                first.get_or_insert(up.observability);
            }
            // A fraction whose closed loop fails (plant or nominal model) leaves no
            // registration: no update, as a discarded fraction of the FMU.
            Err(e) => {
                eprintln!("fraction {l}: failed, no update: {e}");
                failed.push(l);
            }
        }
        neck_errors.push(est.theta[0] - 1.1);
        let mass_error = est.theta[1] - truth.head_mass;
        assert!(
            mass_error.abs() < 3.0 * est.p[(1, 1)].sqrt(),
            "fraction {l}: mass {} vs {} (sd {})",
            est.theta[1],
            truth.head_mass,
            est.p[(1, 1)].sqrt()
        );
    }
    let rep = first.expect("a fraction ran");
    let per_metre = rep.column_norms[0] / NECK_METRES_PER_SCALE;
    let per_metre_unknown = rep.body_unknown_column_norms[0] / NECK_METRES_PER_SCALE;
    eprintln!(
        "observability of theta (first fraction, R^-1/2 dy/dtheta): p^b known: singular values {:.4?} \
         (scale, kg), column norms {:.4e} per m of neck, {:.4e} per kg, ratio {:.0}; p^b estimated too: \
         singular values {:.4?}, column norms {:.4e} per m, {:.4e} per kg, ratio {:.0}",
        rep.singular_values.as_slice(),
        per_metre,
        rep.column_norms[1],
        per_metre / rep.column_norms[1],
        rep.body_unknown_singular_values.as_slice(),
        per_metre_unknown,
        rep.body_unknown_column_norms[1],
        per_metre_unknown / rep.body_unknown_column_norms[1]
    );
    eprintln!(
        "neck length scale errors per fraction: {:?}; failed fractions {failed:?}",
        neck_errors
            .iter()
            .map(|e| format!("{e:.1e}"))
            .collect::<Vec<_>>()
    );
    // Within about five fractions: the neck length within 1 mm (scale error 0.008).
    assert!(
        neck_errors[4].abs() < 0.008 && neck_errors[9].abs() < 0.008,
        "{neck_errors:?}"
    );
    // The closed loop itself (not the estimator) may fail a fraction (see the report); the
    // estimate must not depend on every fraction.
    assert!(failed.len() <= 2, "failed fractions {failed:?}");
    // The mass is far less observable than the length (per m and per kg), with p^b known and
    // with p^b estimated from the same registration; both remain observable (full rank).
    assert!(per_metre > 100.0 * rep.column_norms[1]);
    assert!(per_metre_unknown > 100.0 * rep.body_unknown_column_norms[1]);
    assert!(rep.body_unknown_singular_values.iter().all(|s| *s > 0.1));
}
