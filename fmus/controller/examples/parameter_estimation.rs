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
//! The body offsets are those of the test `tests/parameter_estimation.rs`, repeated.

#[path = "../tests/common/mod.rs"]
mod common;

use common::{fraction, offset, plant};
use controller::params::thesis_measurement_noise;
use controller::{BodyOffset, NominalModel, ParameterEstimator, ParametricModel, Pose};
use nalgebra::{DMatrix, DVector};
use patient::Parameters;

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
    let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![0.1f64.powi(2), 0.5f64.powi(2)]));
    let q_theta =
        DMatrix::from_diagonal(&DVector::from_vec(vec![1e-3f64.powi(2), 0.05f64.powi(2)]));
    let mut est = ParameterEstimator::new(theta0.clone(), p0, q_theta, thesis_measurement_noise());
    est.iterations = if args.iter().any(|a| a == "--plain") {
        1
    } else {
        10
    };
    if args.iter().any(|a| a == "--literal") {
        est.body_offset = BodyOffset::FromEstimate;
    }
    let offsets = [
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
    ];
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
        let truth = Parameters {
            neck_length_scale: 1.1,
            head_mass: theta0[1] * 0.95f64.powf(0.1 * l as f64),
            ..base.parameters
        };
        let plant_l = base.with_parameters(truth).expect("valid parameters");
        let pr = plant_l.reference().expect("the patient's reference input");
        let u0 = controller::input(&Pose::zeros(), &pr.input);
        let r = plant_l.output(
            &controller::state(&Pose::zeros(), &Pose::zeros(), &pr.q),
            &u0,
        );
        let estimated = Parameters {
            neck_length_scale: est.theta[0],
            head_mass: est.theta[1],
            ..base.parameters
        };
        let nominal = patient::nominal::Nominal::new(
            base.with_parameters(estimated)
                .expect("estimate in the model's range"),
        );
        let (errors, note) = match fraction(
            &plant_l,
            &nominal,
            &r,
            &u0,
            &offsets[l % offsets.len()],
            iterations,
        ) {
            Ok(f) => {
                let note = match est.update_fraction_detailed(
                    &base,
                    &f.estimate,
                    &f.input,
                    &f.registration,
                    &[true, true],
                ) {
                    Ok(up) => {
                        let note = format!(
                            "updated in {} iterations (weighted residual {:.2e} -> {:.2e})",
                            up.iterations, up.residual_before, up.residual_after
                        );
                        first.get_or_insert(up.observability);
                        note
                    }
                    Err(e) => format!("update failed: {e}"),
                };
                (f.errors, note)
            }
            Err(e) => (Vec::new(), format!("fraction failed, no update: {e}")),
        };
        let estimate = Parameters {
            neck_length_scale: est.theta[0],
            head_mass: est.theta[1],
            ..base.parameters
        };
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
        // Metres of neck length per unit scale: the C1-skull point's height, 123.5 mm.
        let per_metre = |c: f64| c / 0.1235;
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
}
