//! The series of Fig. 7-9 (Section 7-5-4): parameter estimation between fractions on the
//! patient model with the neck 10 % longer than nominal and the head mass losing 5 % per ten
//! fractions (Eq. 7-40), no measurement noise. Per fraction: the true and estimated neck length
//! scale (and neck length C7-CoG) and head mass with their standard deviations, and the 3D
//! alignment errors before each correction. Ends with the observability of the parameters.
//!
//! ```text
//! cargo run --release -p controller --example parameter_estimation [-- OPTIONS]
//!   --fractions N   number of fractions (default 10)
//!   --iterations N  corrections per fraction (default 3)
//!   --literal       Eq. (7-37) literally: x_hat's body offset and couch (BodyOffset::FromEstimate)
//!   --plain         one Gauss-Newton iteration, the plain EKF of Eq. (7-37)
//! ```
//!
//! The prior, the patient of each fraction and the body offsets (repeated past ten fractions)
//! are those of the test `tests/parameter_estimation.rs`, shared in `tests/common/mod.rs`.

#[path = "../tests/common/mod.rs"]
mod common;

use common::{
    estimated_parameters, estimator, fraction, fraction_parameters, fraction_start, nominal_with,
    offsets, plant, NECK_METRES_PER_SCALE,
};
use controller::estimation::{FractionUpdate, ObservabilityReport};
use controller::{BodyOffset, ParametricModel};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |name: &str, default: usize| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .map(|v| v.parse().expect("a whole number after the option"))
            .unwrap_or(default)
    };
    let fractions = value("--fractions", 10);
    let iterations = value("--iterations", 3);
    let base = plant();
    let theta0 = base.nominal_parameters();
    let mut est = estimator(&theta0);
    est.iterations = if args.iter().any(|a| a == "--plain") {
        1
    } else {
        10
    };
    if args.iter().any(|a| a == "--literal") {
        est.body_offset = BodyOffset::FromEstimate;
    }
    let offsets = offsets();
    println!(
        "# Fig. 7-9 series: {} Gauss-Newton iteration(s), body offset {:?}",
        est.iterations,
        match est.body_offset {
            BodyOffset::FromEstimate => "from the EKF (Eq. 7-37 literally)",
            BodyOffset::Refitted { .. } => "refitted with theta",
        }
    );
    println!(
        "fraction,scale_true,scale_est,scale_sd,neck_length_true_m,neck_length_est_m,\
         mass_true_kg,mass_est_kg,mass_sd_kg,rotation_errors_deg,translation_errors_mm,note"
    );
    let mut first = None;
    for l in 0..fractions {
        let truth = fraction_parameters(&base, &theta0, l);
        let (plant_l, r, u0) = fraction_start(&base, truth);
        let nominal = nominal_with(&base, &est.theta);
        let (errors, note) = match fraction(
            &plant_l,
            &nominal,
            &r,
            &u0,
            &offsets[l % offsets.len()],
            iterations,
        ) {
            Ok(f) => {
                let update = est.update_fraction_detailed(
                    &base,
                    &f.estimate,
                    &f.input,
                    &f.registration,
                    &[true, true],
                );
                let note = note_of(update, &mut first);
                (f.errors, note)
            }
            Err(e) => (Vec::new(), format!("fraction failed, no update: {e}")),
        };
        let estimate = estimated_parameters(&base, &est.theta);
        let join = |f: &dyn Fn(&(f64, f64)) -> f64| {
            errors
                .iter()
                .map(|e| format!("{:.3}", f(e)))
                .collect::<Vec<_>>()
                .join(" ")
        };
        println!(
            "{l},{:.5},{:.5},{:.2e},{:.5},{:.5},{:.4},{:.4},{:.4},{},{},{}",
            truth.neck_length_scale,
            est.theta[0],
            est.p[(0, 0)].sqrt(),
            truth.neck_length(),
            estimate.neck_length(),
            truth.head_mass,
            est.theta[1],
            est.p[(1, 1)].sqrt(),
            join(&|e| e.0),
            join(&|e| e.1),
            note.replace(',', ";")
        );
    }
    if let Some(rep) = first {
        print_observability(&rep);
    }
}

/// The note of one fraction's update; the first update's observability goes to `first`.
fn note_of(
    update: Result<FractionUpdate, controller::model::ModelError>,
    first: &mut Option<ObservabilityReport>,
) -> String {
    match update {
        Ok(up) => {
            let note = format!(
                "updated in {} iterations (weighted residual {:.2e} -> {:.2e})",
                up.iterations, up.residual_before, up.residual_after
            );
            first.get_or_insert(up.observability);
            note
        }
        Err(e) => format!("update failed: {e}"),
    }
}

/// The observability of the parameters at the first fraction, with the body offset known and
/// estimated from the same registration.
fn print_observability(rep: &ObservabilityReport) {
    let per_metre = |c: f64| c / NECK_METRES_PER_SCALE;
    println!(
        "# observability (first fraction, R^-1/2 dy/dtheta, R of Eq. 7-34): body offset known: \
         singular values {:.4?} (scale, kg), columns {:.4e} per m of neck, {:.4e} per kg, ratio {:.0}",
        rep.singular_values.as_slice(),
        per_metre(rep.column_norms[0]),
        rep.column_norms[1],
        per_metre(rep.column_norms[0]) / rep.column_norms[1]
    );
    println!(
        "# body offset estimated from the same registration: singular values {:.4?}, columns \
         {:.4e} per m, {:.4e} per kg, ratio {:.0} (thesis: ~2000)",
        rep.body_unknown_singular_values.as_slice(),
        per_metre(rep.body_unknown_column_norms[0]),
        rep.body_unknown_column_norms[1],
        per_metre(rep.body_unknown_column_norms[0]) / rep.body_unknown_column_norms[1]
    );
}
