//! Part (a) the closed loop.

use anatomy::Pose;
use controller::{Controller, NominalModel, Observation, Settings};
use master::scenario::DEG;
use nalgebra::Vector3;
use patient::nominal::Nominal;
use patient::Patient;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::{components, one_d, MODES, THESIS};

/// A controller variant for part (a).
#[derive(Clone, Copy)]
struct Variant {
    name: &'static str,
    force_correction: bool,
    /// Body and skull registered (Section 7-5-2's default); otherwise the skull alone
    /// (Fig. 7-7; the observability test waived as the master does for one ROI).
    two_rois: bool,
    /// Keep correcting (the stop heuristic `Aligned`, not in the thesis, off).
    keep_correcting: bool,
}

const VARIANTS: [Variant; 4] = [
    Variant {
        name: "FC on, body + skull, correcting every iteration",
        force_correction: true,
        two_rois: true,
        keep_correcting: true,
    },
    Variant {
        name: "FC on, body + skull, default stop rule (Aligned below 1.1 deg / 1.9 mm 3D)",
        force_correction: true,
        two_rois: true,
        keep_correcting: false,
    },
    Variant {
        name: "FC off, body + skull, correcting every iteration",
        force_correction: false,
        two_rois: true,
        keep_correcting: true,
    },
    Variant {
        name: "FC on, skull only (Fig. 7-7), correcting every iteration",
        force_correction: true,
        two_rois: false,
        keep_correcting: true,
    },
];

impl Variant {
    fn rois(&self) -> Vec<controller::Roi> {
        if self.two_rois {
            vec![controller::Roi::Body, controller::Roi::Skull]
        } else {
            vec![controller::Roi::Skull]
        }
    }

    /// `Controller.fmu`'s defaults (the thesis' Section 7-5-2: observer, F_min 15 N, F_max
    /// 40 N) with this variant's options.
    fn settings(&self) -> Settings {
        let n = self.rois().len();
        let mut s = Settings::thesis(n);
        s.options.force_correction = self.force_correction;
        s.require_observability = n > 1;
        if self.keep_correcting {
            s.aligned_rotation = 1e-12;
            s.aligned_translation = 1e-12;
        }
        s
    }
}

/// Errors of one closed-loop run: the skull's error pose (room frame minus reference) and
/// the body's 1D errors, before each correction and after the last; the statuses.
struct Run {
    skull: Vec<Pose>,
    body: Vec<(f64, f64)>,
    status: Vec<String>,
    /// Per iteration: back pistons (A4, A5) and their forces, N.
    back: Vec<(f64, f64, f64, f64)>,
    failure: Option<String>,
}

/// One fraction on the plant with `moment` on its skull from the start (no body offset):
/// registration, correction, `iterations` times, then a final registration. The X-ray noise
/// (Table 3-1: 0.3 deg, 0.4 mm per component) and 1 N force noise when `rng` is given.
fn closed_loop(
    plant: &Patient,
    variant: &Variant,
    moment: &Vector3<f64>,
    iterations: usize,
    rng: Option<&mut ChaCha8Rng>,
) -> Run {
    closed_loop_from(plant, variant, moment, 0, &Pose::zeros(), iterations, rng)
}

/// [`closed_loop`] with body offset `pb` and the moment acting from the registration
/// `onset` on (before it the controller aligns the patient).
fn closed_loop_from(
    plant: &Patient,
    variant: &Variant,
    moment_on: &Vector3<f64>,
    onset: usize,
    pb: &Pose,
    iterations: usize,
    mut rng: Option<&mut ChaCha8Rng>,
) -> Run {
    let rois = variant.rois();
    let mut np = plant.clone();
    np.rois = rois.clone();
    let mut nominal = Nominal::new(np);
    let np = &nominal.patient;
    let r0 = np.reference().expect("nominal reference");
    let u0 = controller::input(&Pose::zeros(), &r0.input);
    let x0 = controller::state(&Pose::zeros(), &Pose::zeros(), &r0.q);
    let r = NominalModel::output(np, &x0, &u0);
    let mut c = Controller::new(&nominal, variant.settings(), r.clone(), u0).expect("controller");
    let pb = *pb;
    let zero = Vector3::zeros();
    let mut truth = plant.clone();
    truth.rois = rois.clone();
    // The plant's force sensors see the plant's own contacts (NominalModel::forces uses them).
    truth.body_offset = pb;
    let cfg = truth.configure(&pb).expect("plant placement");
    let skull_row = 6 * rois
        .iter()
        .position(|r| *r == controller::Roi::Skull)
        .expect("skull registered");
    let mut q = cfg.placed;
    let mut run = Run {
        skull: Vec::new(),
        body: Vec::new(),
        status: Vec::new(),
        back: Vec::new(),
        failure: None,
    };
    for k in 0..=iterations {
        let moment = if k >= onset { moment_on } else { &zero };
        let u = *c.input();
        let (couch, um) = (controller::couch_command_of(&u), controller::pistons_of(&u));
        q = match truth
            .solve_from(&cfg, &couch, &um, moment, &q)
            .or_else(|_| truth.solve(&cfg, &couch, &um, moment))
        {
            Ok(s) => s.equilibrium.q,
            Err(e) => {
                run.failure = Some(format!("plant equilibrium failed at iteration {k}: {e}"));
                return run;
            }
        };
        let x = controller::state(&couch, &pb, &q);
        let y = NominalModel::output(&truth, &x, &u);
        let e = &y - &r;
        run.skull.push(e.fixed_rows::<6>(skull_row).into_owned());
        if let Ok(f) = NominalModel::forces(&truth, &q, &um) {
            run.back.push((um[6], um[7], f.force[6], f.force[7]));
        }
        if variant.two_rois {
            run.body.push(one_d(&e.fixed_rows::<6>(0).into_owned()));
        }
        if k == iterations {
            break;
        }
        let mut meas = y.clone();
        let mut forces = match NominalModel::forces(&truth, &q, &um) {
            Ok(f) => f.force,
            Err(e) => {
                run.failure = Some(format!("plant forces failed at iteration {k}: {e}"));
                return run;
            }
        };
        if let Some(g) = rng.as_deref_mut() {
            for i in 0..meas.len() {
                let sd = if i % 6 < 3 { 0.3 * DEG } else { 0.4e-3 };
                let z: f64 = g.sample(StandardNormal);
                meas[i] += sd * z;
            }
            for f in forces.iter_mut() {
                let z: f64 = g.sample(StandardNormal);
                *f += z;
            }
        }
        nominal.patient.body_offset = controller::body_of(&c.estimate().expect("observer on").x);
        let obs = Observation {
            poses: (0..rois.len())
                .map(|i| meas.fixed_rows::<6>(6 * i).into_owned())
                .collect(),
            valid: vec![true; rois.len()],
            forces,
            couch_pose: couch,
            kill: false,
        };
        match c.step(&nominal, &obs) {
            Ok(out) => run.status.push(format!("{:?}", out.status)),
            Err(e) => {
                run.failure = Some(format!("controller failed at iteration {k}: {e}"));
                return run;
            }
        }
    }
    run
}

pub(crate) fn part_a(plant: &Patient, iterations: usize, trials: usize) {
    println!("\n## (a) Table 7-4 after the controller has acted");
    println!(
        "The moment on the plant's skull from the start (reference, no body offset, aligned);\n\
         the controller corrects. Skull 1D error (worst component, room frame minus reference,\n\
         deg/mm) before each correction k = 0 (= pistons held, no correction) .. and after the last."
    );
    noise_free(plant, iterations);
    with_noise(plant, iterations, trials);
    after_alignment(plant, iterations, trials);
}

/// The closed loop of each variant without noise, per moment.
fn noise_free(plant: &Patient, iterations: usize) {
    for v in VARIANTS {
        println!("\n### noise-free, {}", v.name);
        for (i, (mode, m)) in MODES.iter().enumerate() {
            let run = closed_loop(plant, &v, &Vector3::from(*m), iterations, None);
            let sk: Vec<String> = run
                .skull
                .iter()
                .map(|d| {
                    let (r, t) = one_d(d);
                    format!("{r:.3}/{t:.3}")
                })
                .collect();
            let bd: Vec<String> = run
                .body
                .iter()
                .map(|(r, t)| format!("{r:.3}/{t:.3}"))
                .collect();
            println!(
                "{mode} N m (thesis {:.2}/{:.2}): skull [{}]; body [{}]; status [{}]{}",
                THESIS[i].0,
                THESIS[i].1,
                sk.join(", "),
                bd.join(", "),
                run.status.join(" "),
                run.failure.map(|f| format!("; {f}")).unwrap_or_default()
            );
            for (k, d) in run.skull.iter().enumerate().skip(1).take(2) {
                println!("      skull after correction {k}: {}", components(d));
            }
        }
    }
}

/// The closed loop with X-ray and force noise, RMS over `trials` trials per moment and
/// without one (the noise floor).
fn with_noise(plant: &Patient, iterations: usize, trials: usize) {
    for v in [VARIANTS[0], VARIANTS[2]] {
        println!(
            "\n### with X-ray (0.3 deg, 0.4 mm) and force (1 N) noise, {}, {trials} trials:\n\
             RMS over trials of the skull's worst component (deg/mm) per iteration; without a\n\
             moment: the noise floor",
            v.name
        );
        let mut cases: Vec<(String, Vector3<f64>)> = MODES
            .iter()
            .map(|(n, m)| (n.to_string(), Vector3::from(*m)))
            .collect();
        cases.push(("no moment (noise floor)".into(), Vector3::zeros()));
        for (name, m) in cases {
            let mut sums = vec![(0.0, 0.0); iterations + 1];
            let mut counts = vec![0usize; iterations + 1];
            let mut notes = Vec::new();
            let mut statuses = std::collections::BTreeMap::<String, usize>::new();
            let mut medians: Vec<Vec<f64>> = vec![Vec::new(); iterations + 1];
            type Worst = (
                f64,
                usize,
                Vec<Pose>,
                Vec<String>,
                Vec<(f64, f64, f64, f64)>,
            );
            let mut worst: Option<Worst> = None;
            let mut far = 0usize;
            for t in 0..trials {
                let mut rng = ChaCha8Rng::seed_from_u64(740 + t as u64);
                let run = closed_loop(plant, &v, &m, iterations, Some(&mut rng));
                let last = run.skull.last().map(|d| one_d(d).0).unwrap_or(0.0);
                if last > 1.0 {
                    far += 1;
                }
                if worst.as_ref().is_none_or(|w| last > w.0) {
                    worst = Some((
                        last,
                        t,
                        run.skull.clone(),
                        run.status.clone(),
                        run.back.clone(),
                    ));
                }
                for (k, d) in run.skull.iter().enumerate() {
                    let (r, tr) = one_d(d);
                    sums[k].0 += r * r;
                    sums[k].1 += tr * tr;
                    counts[k] += 1;
                    medians[k].push(r);
                }
                for st in run.status {
                    *statuses.entry(st).or_default() += 1;
                }
                if let Some(f) = run.failure {
                    notes.push(format!("trial {t}: {f}"));
                }
            }
            let cells: Vec<String> = sums
                .iter()
                .zip(&counts)
                .zip(medians.iter_mut())
                .map(|(((r, t), &n), med)| {
                    if n == 0 {
                        return "-".to_string();
                    }
                    med.sort_by(f64::total_cmp);
                    format!(
                        "{:.3}/{:.3} (median rot {:.3})",
                        (r / n as f64).sqrt(),
                        (t / n as f64).sqrt(),
                        med[med.len() / 2]
                    )
                })
                .collect();
            println!(
                "{name}: [{}]; statuses {:?}; {far} of {trials} trials end above 1 deg {}",
                cells.join(", "),
                statuses,
                notes.join("; ")
            );
            if let Some((_, t, skull, status, back)) = worst {
                println!("      worst trial {t}, statuses [{}]:", status.join(" "));
                for (k, d) in skull.iter().enumerate() {
                    let b =
                        back.get(k)
                            .copied()
                            .unwrap_or((f64::NAN, f64::NAN, f64::NAN, f64::NAN));
                    println!(
                        "        k = {k}: {}; u A4 {:.3} A5 {:.3}, F A4 {:.2} A5 {:.2} N",
                        components(d),
                        b.0,
                        b.1,
                        b.2,
                        b.3
                    );
                }
            }
        }
    }
}

/// The moment after alignment: a body offset from Eq. (7-39), `onset` corrections without
/// the moment, then with it.
fn after_alignment(plant: &Patient, iterations: usize, trials: usize) {
    let onset = 3;
    println!(
        "\n### after alignment: body offset drawn from Eq. (7-39) (rz 1 deg, tx ty sqrt(5) mm),\n\
         {onset} corrections without a moment, then the moment and {} more corrections; X-ray\n\
         and force noise, FC on, body + skull, {trials} trials. Median over the trials that ran\n\
         through of the skull's worst component, from the registration before the moment on",
        iterations
    );
    let v = VARIANTS[0];
    let mut cases: Vec<(String, Vector3<f64>)> = MODES
        .iter()
        .map(|(n, m)| (n.to_string(), Vector3::from(*m)))
        .collect();
    cases.push(("no moment".into(), Vector3::zeros()));
    for (name, m) in cases {
        let n = onset + iterations;
        // Per registration: the worst components (deg, mm) of the trials that ran through.
        let mut per_k: Vec<Vec<(f64, f64)>> = vec![Vec::new(); n + 1];
        let mut done = 0usize;
        let mut failed = 0usize;
        let mut far = 0usize;
        let mut reasons = std::collections::BTreeMap::<String, usize>::new();
        for t in 0..trials {
            let mut rng = ChaCha8Rng::seed_from_u64(7390 + t as u64);
            let mut z = || -> f64 { rng.sample(StandardNormal) };
            let pb = Pose::new(
                0.0,
                0.0,
                DEG * z(),
                5f64.sqrt() * 1e-3 * z(),
                5f64.sqrt() * 1e-3 * z(),
                0.0,
            );
            let run = closed_loop_from(plant, &v, &m, onset, &pb, n, Some(&mut rng));
            if let Some(f) = &run.failure {
                failed += 1;
                let key: String = f.chars().take(70).collect();
                *reasons.entry(key).or_default() += 1;
                continue;
            }
            done += 1;
            if one_d(&run.skull[n]).0 > 1.0 {
                far += 1;
            }
            for (k, d) in run.skull.iter().enumerate() {
                per_k[k].push(one_d(d));
            }
        }
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            if v.is_empty() {
                f64::NAN
            } else {
                v[v.len() / 2]
            }
        };
        let cells: Vec<String> = per_k
            .iter()
            .enumerate()
            .skip(onset - 1)
            .map(|(k, e)| {
                let mut r: Vec<f64> = e.iter().map(|x| x.0).collect();
                let mut t: Vec<f64> = e.iter().map(|x| x.1).collect();
                format!(
                    "k={k}{} {:.3}/{:.3}",
                    if k == onset { " (moment on)" } else { "" },
                    median(&mut r),
                    median(&mut t)
                )
            })
            .collect();
        println!(
            "{name}: medians [{}]; {done} ran through, {failed} failed, {far} end above 1 deg",
            cells.join(", ")
        );
        for (why, count) in reasons {
            println!("      {count} x {why}...");
        }
    }
}
