//! Where the 1D errors of Table 7-2 come from (a cause for each difference above
//! 30 %). The two-ROI scenario of `scenarios/thesis.csv` is run with the models linked
//! directly (`studies::monolithic`, the co-simulation's trial to 1e-9) in variants that switch
//! one source of error off at a time, and the first correction of every trial is classified
//! by what the controller did with it (its status and `StepOutput`):
//!
//! * `aligned`: the first registration was already within 1.1 deg / 1.9 mm, no step;
//! * `full`: the QP's step was applied whole (step check kept alpha = 1, no limit active);
//! * `cut`: the step check shortened the step (alpha < 1) or a hard limit (F_max, step box,
//!   piston range) was active, i.e. status `Saturated`;
//! * `held`: the nominal model failed and the command was held (status 6).
//!
//! Per variant it prints the 1D RMS per axis (LR = x, CC = y, AP = z; Table 7-2) after one
//! correction, pooled over body and skull as `cradle`'s summary does, and per ROI and per
//! class, with the 3D RMS (Table 7-3).
//!
//! ```text
//! cargo run --release -p studies --example table_7_2_attribution -- \
//!     [--fmus target/fmus] [--trials 100] [--scenario two_roi_fc_ob] [--dump PREFIX]
//! ```
//!
//! `--dump PREFIX` writes `PREFIX-<variant>.csv`: per trial, iteration and ROI the errors (deg,
//! mm) and the class of the first correction.
//!
//! ```text
//! ```

use std::path::PathBuf;

use master::scenario::{Roi, Scenario};
use rayon::prelude::*;
use studies::compare::StepTrial;
use studies::monolithic::{Models, System, Variant};

/// The first correction of a trial, as the controller reported it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Class {
    Aligned,
    Full,
    Cut,
    Held,
}

const CLASSES: [Class; 4] = [Class::Aligned, Class::Full, Class::Cut, Class::Held];

/// One trial: per iteration the error of each ROI of the scenario (room frame minus
/// reference, `[rx, ry, rz, tx, ty, tz]`, rad and m), the class of the first correction and
/// its step scale.
struct Trial {
    trial: u32,
    errors: Vec<Vec<(Roi, [f64; 6])>>,
    class: Class,
    step_scale: f64,
    held_because: Option<String>,
    /// For a first step the step check shortened: what the nominal model says at the full
    /// step (`Err`: its equilibrium fails there, with the message) and the largest
    /// `alpha = 2^-j` at which it has a stable equilibrium.
    why_cut: Option<(Result<(), String>, f64)>,
    /// For a first step applied whole but `Saturated`: which hard limit holds it.
    limit: Option<&'static str>,
}

/// Which hard limit a whole first step `out` from `u` ends on (the QP's step box: pistons in
/// [0, 1] and the per-iteration piston and couch steps; `F_max`).
fn limit_of(u: &controller::Input, out: &controller::StepOutput, s: &Scenario) -> &'static str {
    let du = out.command - u;
    let tol = 1e-6;
    let pistons = (0..8).map(|i| out.command[6 + i]);
    if pistons.clone().any(|p| p <= tol) {
        "a piston at u = 0"
    } else if pistons.clone().any(|p| p >= 1.0 - tol) {
        "a piston at u = 1"
    } else if (0..8).any(|i| du[6 + i].abs() >= 0.25 - tol) {
        "a piston step of 0.25"
    } else if out.predicted_force.iter().any(|f| *f >= s.f_max - 1e-3) {
        "F_max"
    } else if (0..3).any(|a| du[a].abs() >= 2f64.to_radians() - tol)
        || (3..6).any(|a| du[a].abs() >= 0.01 - tol)
    {
        "a couch step"
    } else {
        "none found (within 1e-6)"
    }
}

/// The step check's question, asked again outside the controller: does the controller's
/// nominal model (the patient crate on the Controller.fmu tables, as `studies::monolithic`
/// builds it) have a stable equilibrium at `u + alpha du`, reached from the equilibrium at
/// `u`? (`controller::Controller::check_step` halves alpha until it has one and the output
/// change agrees with `M alpha du`.)
fn nominal_at_step(
    nominal: &patient::nominal::Nominal,
    u: &controller::Input,
    out: &controller::StepOutput,
) -> Option<(Result<(), String>, f64)> {
    use controller::NominalModel;
    let step = StepTrial::new(nominal, u, out)?;
    let (du, body, q0) = (step.du, step.body, step.q0);
    let at = |alpha: f64| step.at(alpha).map(|_| ()).map_err(|e| e.to_string());
    let full = at(1.0);
    if std::env::var_os("T72_PISTONS").is_some() {
        // The whole step's pistons (before clamping) and the membranes' forces at the start.
        let u1 = u + du;
        let p: Vec<String> = (0..8).map(|i| format!("{:+.3}", u1[6 + i])).collect();
        let d: Vec<String> = (0..8).map(|i| format!("{:+.3}", du[6 + i])).collect();
        // The forces the controller's force model gives (contacts of the body offset it
        // was last set to, `nominal.patient.body_offset`) and those at the estimate's.
        let show = |n: &patient::nominal::Nominal| {
            n.forces(&q0, &controller::pistons_of(u))
                .map(|f| {
                    f.force
                        .iter()
                        .map(|x| format!("{x:.1}"))
                        .collect::<Vec<_>>()
                        .join(" ")
                })
                .unwrap_or_else(|e| e.to_string())
        };
        let mut at_estimate = nominal.clone();
        at_estimate.patient.body_offset = body;
        let f = format!(
            "{} (model's body offset {:?}); at the estimate's body offset: {}",
            show(nominal),
            nominal.patient.body_offset.as_slice(),
            show(&at_estimate)
        );
        let couch: Vec<String> = (0..6)
            .map(|a| {
                format!(
                    "{:+.3}",
                    if a < 3 {
                        du[a].to_degrees()
                    } else {
                        du[a] * 1e3
                    }
                )
            })
            .collect();
        eprintln!(
            "whole step: pistons {} (du {}), couch du {} deg/mm; forces at start {f}; full step {}",
            p.join(" "),
            d.join(" "),
            couch.join(" "),
            match &full {
                Ok(()) => "ok".to_string(),
                Err(e) => e.chars().take(100).collect(),
            }
        );
    }
    let mut alpha = 1.0;
    while alpha > 1.0 / 64.0 && at(alpha).is_err() {
        alpha *= 0.5;
    }
    Some((full, alpha))
}

fn run(
    models: &Models,
    nominal: &patient::nominal::Nominal,
    s: &Scenario,
    trial: u32,
) -> Option<Trial> {
    let seed = s.trial_seed(u64::from(trial));
    let offset = master::algorithm::draw_body_offsets(seed, &s.body_offset_sd, 1)[0];
    let mut sys = System::new(models);
    sys.start_fraction(s, seed, 0, &offset).ok()?;
    let reference = sys.reference();
    let mut errors = Vec::new();
    let mut class = Class::Full;
    let mut step_scale = f64::NAN;
    let mut held_because = None;
    let mut why_cut = None;
    let mut limit = None;
    let (couch0, pistons0) = sys.command()?;
    let u0 = controller::input(
        &controller::Pose::from_column_slice(&couch0),
        &controller::Pistons::from_column_slice(&pistons0),
    );
    for it in 0..s.iterations {
        sys.iterate(u64::from(it)).ok()?;
        let (rois, _) = sys.plant_state()?;
        errors.push(
            Roi::ALL
                .iter()
                .enumerate()
                .filter(|(_, r)| s.rois.contains(r))
                .map(|(i, r)| (*r, std::array::from_fn(|a| rois[i][a] - reference[i][a])))
                .collect(),
        );
        if it == 0 {
            match sys.last_step()? {
                Ok(out) => {
                    step_scale = out.step_scale;
                    if out.step_scale < 1.0 {
                        why_cut = nominal_at_step(nominal, &u0, out);
                    } else if out.status == controller::Status::Saturated {
                        limit = Some(limit_of(&u0, out, s));
                    }
                    class = match out.status {
                        controller::Status::Aligned => Class::Aligned,
                        controller::Status::Correcting => Class::Full,
                        _ => Class::Cut,
                    };
                }
                Err(e) => {
                    class = Class::Held;
                    held_because = Some(e.clone());
                }
            }
        }
    }
    Some(Trial {
        trial,
        errors,
        class,
        step_scale,
        held_because,
        why_cut,
        limit,
    })
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v {
        s += x * x;
        n += 1;
    }
    (s / n as f64).sqrt()
}

/// 1D RMS per component (deg, mm) and 3D RMS (deg, mm) of iteration `it` over `trials`,
/// ROIs filtered by `roi`.
fn stats(trials: &[&Trial], it: usize, roi: Option<Roi>) -> ([f64; 6], f64, f64) {
    let errs: Vec<[f64; 6]> = trials
        .iter()
        .flat_map(|t| t.errors[it].iter())
        .filter(|(r, _)| roi.is_none_or(|x| x == *r))
        .map(|(_, e)| *e)
        .collect();
    let unit = |a: usize| {
        if a < 3 {
            180.0 / std::f64::consts::PI
        } else {
            1e3
        }
    };
    let one: [f64; 6] = std::array::from_fn(|a| rms(errs.iter().map(|e| e[a] * unit(a))));
    let rot = rms(errs
        .iter()
        .map(|e| master::observer::norm3(&e[0..3]) * unit(0)));
    let tra = rms(errs
        .iter()
        .map(|e| master::observer::norm3(&e[3..6]) * unit(3)));
    (one, rot, tra)
}

fn line(label: &str, n: usize, (one, rot, tra): ([f64; 6], f64, f64)) -> String {
    format!(
        "  {label:<22} n={n:>3} | rot LR CC AP {:.3} {:.3} {:.3} deg | tra LR CC AP {:.3} {:.3} {:.3} mm | 3D {:.3} deg {:.3} mm",
        one[0], one[1], one[2], one[3], one[4], one[5], rot, tra
    )
}

fn main() -> anyhow::Result<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut fmus = root.join("target/fmus");
    let mut trials = 100u32;
    let mut name = "two_roi_fc_ob".to_string();
    let mut dump: Option<PathBuf> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--fmus" => fmus = PathBuf::from(args.next().expect("--fmus DIR")),
            "--trials" => trials = args.next().expect("--trials N").parse()?,
            "--scenario" => name = args.next().expect("--scenario NAME"),
            "--dump" => dump = Some(PathBuf::from(args.next().expect("--dump PREFIX"))),
            other => anyhow::bail!("unknown argument {other}"),
        }
    }
    let base = Models::from_fmus(&fmus.join("Membrane.fmu"), &fmus.join("Controller.fmu"))?;
    let row = master::scenario::load(root.join("scenarios/thesis.csv"))?
        .into_iter()
        .find(|s| s.name == name)
        .ok_or_else(|| anyhow::anyhow!("no scenario {name}"))?;
    // The controller's nominal model as `studies::monolithic` (and Controller.fmu) builds it.
    let mut patient = patient::Patient::new(
        patient::Membranes::table_5_7(&patient::MembraneModel::Physical(
            base.nominal_tables.clone(),
        ))?,
        patient::Parameters::default(),
    )?;
    patient.rois = row
        .rois
        .iter()
        .map(|r| match r {
            Roi::Body => controller::Roi::Body,
            Roi::C5 => controller::Roi::C5,
            Roi::C2 => controller::Roi::C2,
            Roi::Skull => controller::Roi::Skull,
        })
        .collect();
    patient.f_min = row.f_min;
    patient.f_max = row.f_max;
    let nominal = patient::nominal::Nominal::new(patient);
    fn no_step_check(st: &mut controller::Settings) {
        st.step_check = false;
    }
    fn tolerance_quarter(st: &mut controller::Settings) {
        st.linearity_tolerance = 0.25;
    }
    fn tolerance_one(st: &mut controller::Settings) {
        st.linearity_tolerance = 1.0;
    }
    type Adjust = Option<fn(&mut controller::Settings)>;
    // (label, X-ray and force noise, exact couch, controller settings)
    let variants: [(&str, bool, bool, Adjust, bool); 9] = [
        ("as co-simulated", true, false, None, false),
        ("no measurement noise", false, false, None, false),
        ("no noise, exact couch", false, true, None, false),
        ("no step check", true, false, Some(no_step_check), false),
        (
            "no noise/couch/check",
            false,
            true,
            Some(no_step_check),
            false,
        ),
        (
            "step check tolerance 0.25",
            true,
            false,
            Some(tolerance_quarter),
            false,
        ),
        (
            "step check tolerance 1",
            true,
            false,
            Some(tolerance_one),
            false,
        ),
        (
            "force model at the true body offset",
            true,
            false,
            None,
            true,
        ),
        (
            "true-body forces, no step check",
            true,
            false,
            Some(no_step_check),
            true,
        ),
    ];
    for (label, noise, exact_couch, adjust, true_body) in variants {
        let mut s = row.clone();
        s.measurement_noise = noise;
        let mut m = base.clone();
        m.variant = Variant { exact_couch };
        m.controller_settings = adjust;
        m.force_model_at_true_body = true_body;
        let runs: Vec<Option<Trial>> = (0..trials)
            .into_par_iter()
            .map_with(nominal.clone(), |n, t| run(&m, n, &s, t))
            .collect();
        let ok: Vec<&Trial> = runs.iter().flatten().collect();
        if let Some(prefix) = &dump {
            dump_trials(prefix, label, &ok)?;
        }
        print_variant(&name, label, trials, &ok);
    }
    Ok(())
}

/// `PREFIX-<variant>.csv`: one line per trial, iteration and ROI, the errors in deg and mm.
fn dump_trials(prefix: &std::path::Path, label: &str, ok: &[&Trial]) -> anyhow::Result<()> {
    // One line per trial, iteration and ROI: errors in deg and mm.
    let mut out = String::from("trial,class,step_scale,iteration,roi,rx,ry,rz,tx,ty,tz\n");
    for t in ok {
        for (it, rois) in t.errors.iter().enumerate() {
            for (r, e) in rois {
                let v: Vec<String> = (0..6)
                    .map(|a| format!("{}", if a < 3 { e[a].to_degrees() } else { e[a] * 1e3 }))
                    .collect();
                out += &format!(
                    "{},{:?},{},{it},{},{}\n",
                    t.trial,
                    t.class,
                    t.step_scale,
                    r.as_str(),
                    v.join(",")
                );
            }
        }
    }
    let file = format!(
        "{}-{}.csv",
        prefix.display(),
        label.replace([' ', ',', '/'], "_")
    );
    std::fs::write(&file, out)?;
    Ok(())
}

/// The statistics of one variant: pooled, per ROI and per class of the first correction,
/// then why first steps were cut, limited or held.
fn print_variant(name: &str, label: &str, trials: u32, ok: &[&Trial]) {
    println!(
        "\n== {name}, {label}: {} of {trials} trials completed ==",
        ok.len()
    );
    for it in [0usize, 1] {
        println!(
            "{}",
            line(
                &format!("iteration {it}, pooled"),
                ok.len(),
                stats(ok, it, None)
            )
        );
    }
    for roi in [Roi::Body, Roi::Skull] {
        for it in [0usize, 1] {
            println!(
                "{}",
                line(
                    &format!("iteration {it}, {}", roi.as_str()),
                    ok.len(),
                    stats(ok, it, Some(roi))
                )
            );
        }
    }
    for c in CLASSES {
        let sel: Vec<&Trial> = ok.iter().copied().filter(|t| t.class == c).collect();
        if sel.is_empty() {
            continue;
        }
        let scale = rms(sel.iter().map(|t| t.step_scale).filter(|x| x.is_finite()));
        println!(
            "{}   (step scale rms {scale:.3}; iteration 0 3D {:.3} deg {:.3} mm)",
            line(
                &format!("first step {c:?}"),
                sel.len(),
                stats(&sel, 1, None)
            ),
            stats(&sel, 0, None).1,
            stats(&sel, 0, None).2
        );
    }
    let cut: Vec<&(Result<(), String>, f64)> =
        ok.iter().filter_map(|t| t.why_cut.as_ref()).collect();
    if !cut.is_empty() {
        let fails = cut.iter().filter(|(r, _)| r.is_err()).count();
        let range = cut
            .iter()
            .filter(|(r, _)| r.as_ref().is_err_and(|e| e.contains("not finite")))
            .count();
        let same = ok
            .iter()
            .filter_map(|t| t.why_cut.as_ref().map(|(_, a)| (a, t.step_scale)))
            .filter(|(a, s)| **a == *s)
            .count();
        println!(
            "  step check: {} shortened first steps; at the full step the nominal model has no stable equilibrium in {fails} ({range} of them: forces not finite, compression beyond the membrane's range); in {same} the controller's alpha is the largest 2^-j with an equilibrium",
            cut.len()
        );
        let mut msgs: Vec<String> = cut
            .iter()
            .filter_map(|(r, _)| r.as_ref().err())
            .map(|e| {
                // The message without its numbers: one line per kind of failure.
                let cut = e.find(|c: char| c.is_ascii_digit()).unwrap_or(e.len());
                e[..cut].chars().take(120).collect()
            })
            .collect();
        msgs.sort();
        let mut counted: Vec<(String, usize)> = Vec::new();
        for m in msgs {
            match counted.last_mut() {
                Some((l, n)) if *l == m => *n += 1,
                _ => counted.push((m, 1)),
            }
        }
        for (m, n) in counted {
            println!("    {n:>3} x {m}");
        }
    }
    let mut limits: Vec<&str> = ok.iter().filter_map(|t| t.limit).collect();
    limits.sort();
    for l in limits.iter().collect::<std::collections::BTreeSet<_>>() {
        println!(
            "  whole first step, saturated on {l}: {} trials",
            limits.iter().filter(|x| *x == l).count()
        );
    }
    let mut why: Vec<&str> = ok
        .iter()
        .filter_map(|t| t.held_because.as_deref())
        .collect();
    why.sort();
    why.dedup();
    for w in why {
        println!(
            "  held because: {}",
            w.chars().take(200).collect::<String>()
        );
    }
}
