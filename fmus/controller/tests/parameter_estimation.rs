//! Parameter estimation between fractions on the patient model (Section 7-4, Eqs. 7-35..7-37;
//! Section 7-5-4, Eq. 7-40, Fig. 7-9), in process: the `patient` crate is the simulated patient
//! and, with the estimated parameters, the controller's nominal model. No measurement noise, as
//! in Fig. 7-9. The series itself is printed by `cargo run --release -p controller --example
//! parameter_estimation`.

mod common;

use common::{
    estimator, fraction, fraction_parameters, fraction_start, nominal_with, offsets, plant,
    NECK_METRES_PER_SCALE,
};
use controller::{BodyOffset, ObservabilityReport, ParametricModel};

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
    let mut est = estimator(&theta0);
    // Iterated update (Gauss-Newton, see controller::estimation); p^b refitted (the default).
    est.iterations = 10;
    assert!(matches!(est.body_offset, BodyOffset::Refitted { .. }));
    let mut neck_errors = Vec::new();
    let mut failed = Vec::new();
    let mut first = None;
    for (l, pb) in offsets().iter().enumerate() {
        let truth = fraction_parameters(&base, &theta0, l);
        let (plant_l, r, u0) = fraction_start(&base, truth);
        let nominal = nominal_with(&base, &est.theta);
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
    mass_is_far_less_observable_than_the_neck_length(&rep);
}

/// The observability of `theta` at the first fraction: printed, and the mass far less
/// observable than the length (per m and per kg), with p^b known and with p^b estimated from the
/// same registration; both remain observable (full rank).
fn mass_is_far_less_observable_than_the_neck_length(rep: &ObservabilityReport) {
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
    assert!(per_metre > 100.0 * rep.column_norms[1]);
    assert!(per_metre_unknown > 100.0 * rep.body_unknown_column_norms[1]);
    assert!(rep.body_unknown_singular_values.iter().all(|s| *s > 0.1));
}
