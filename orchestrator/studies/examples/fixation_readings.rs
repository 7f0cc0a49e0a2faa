//! Readings of Table 7-4 (Section 7-5-3) that `fixation_study` does not cover, each measured on
//! the `patient` crate's reference (Table 5-7 membranes on the no-slip tables, 10 mm gaps, the
//! median patient, no body offset). Nothing here changes the physics; every variant is a
//! different load, a different measurement of the error or a different membrane law put
//! beside the reference. The evidence is written up in `docs/fixation.md`.
//!
//! ```text
//! cargo run --release -p studies --example fixation_readings [-- OPTIONS]
//!   --parts abcd     which readings (default all)
//!   --iterations N   corrections of the closed loop, part (a) (default 4)
//!   --trials N       noisy closed-loop trials per moment, part (a) (default 40)
//! ```
//!
//! * (a) Table 7-4 after the controller has acted: the moment on the plant's skull from the
//!   start, the controller (observer and force correction, Section 7-5-2's default, body +
//!   skull ROIs) correcting it; the skull's 1D error before each correction, noise-free and with
//!   the X-ray (0.3 deg, 0.4 mm, Table 3-1) and force (1 N) noise.
//! * (b) what the moment acts on: external on the skull (reaction on the trunk, the reference
//!   reading); the same as constant joint torques; between skull and C2, skull and C1, C2 and
//!   the trunk; a force at the CoG whose moment about C4 is the Table 5-3 moment.
//! * (c) the membranes at Table 5-4's working point (no-slip physical model, 15 N side,
//!   `F_g / 2 = 21.4 N` back) over the 5-15 mm working range, against the reference; the
//!   extension error with the back pair at Table 5-4's minimum 11.4 kN/m; Table 5-4's
//!   rigid-lever formulas re-evaluated with Fig. 5-2's dimensions.
//! * (d) the rotational stiffness each thesis figure implies (`M / theta`) against ours; the
//!   lever arm `translation / rotation` of each thesis figure and the distances of the chain's
//!   points from the skull ROI (the CoG); the 1D/3D reading of Eq. (B-1).

use std::sync::Arc;

use anatomy::actuator::{Actuator, ActuatorLaw, InputSensitivity, PerActuator};
use anatomy::equilibrium::{Loads, Problem};
use anatomy::neck::{Link, C1_SKULL_POINT, C2_C1_AXIS_Z, C3_C2_POINT};
use anatomy::{Coordinates, Pose, Roi};
use controller::{Controller, NominalModel, Observation, Settings};
use membrane::{Contact, MechanicsTables, TableSpec};
use nalgebra::{Matrix5, Vector3, Vector5};
use patient::nominal::Nominal;
use patient::{Configuration, MembraneModel, Membranes, Parameters, Patient};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Table 5-3's subconscious moments in the body frame (`x = y x z`: `+M_x` is flexion, so
/// extension is `-M_x`; lateral bending about z, axial rotation about y), N m.
const MODES: [(&str, [f64; 3]); 3] = [
    ("extension 1.30", [-1.30, 0.0, 0.0]),
    ("lateral bending 0.64", [0.0, 0.0, 0.64]),
    ("axial rotation 0.43", [0.0, 0.43, 0.0]),
];
/// Table 7-4, rotation deg / translation mm, in the order of [`MODES`].
const THESIS: [(f64, f64); 3] = [(0.14, 0.10), (0.06, 0.09), (0.14, 0.48)];
/// Table 5-3's flexion moment (0.52 N m) is smaller than extension's; Table 5-4 uses 1.30.
const DEG: f64 = std::f64::consts::PI / 180.0;

/// Worst rotation component (deg) and translation component (mm) of a pose difference: the
/// 1D errors as `Patient::fixation` and the co-simulation's fixation summary report them.
fn one_d(d: &Pose) -> (f64, f64) {
    (
        d.fixed_rows::<3>(0).amax() / DEG,
        d.fixed_rows::<3>(3).amax() * 1e3,
    )
}

fn fmt(d: &Pose) -> String {
    let (r, t) = one_d(d);
    format!("{r:.3} deg / {t:.3} mm")
}

/// The skull ROI's pose at `q`.
fn skull(p: &Patient, q: &Coordinates) -> Pose {
    p.model
        .roi_pose(&p.model.forward(q), Roi::Skull)
        .expect("skull is on the chain")
}

/// The reference of the `patient` crate (Eq. 7-38 at the placed head).
struct Reference {
    cfg: Configuration,
    u: PerActuator,
    /// The equilibrium at `u` without load.
    q: Coordinates,
    hessian: Matrix5<f64>,
    forces: PerActuator,
    stiffness: PerActuator,
}

fn reference(p: &Patient) -> Reference {
    let r = p.reference().expect("reference input (Eq. 7-38)");
    let sol = p
        .solve(
            &r.configuration,
            &Pose::zeros(),
            &r.input,
            &Vector3::zeros(),
        )
        .expect("equilibrium at the reference input");
    let e = &sol.equilibrium;
    Reference {
        forces: PerActuator::from_fn(|i, _| e.actuators[i].force),
        stiffness: PerActuator::from_fn(|i, _| e.actuators[i].stiffness),
        q: e.q,
        hessian: e.hessian,
        cfg: r.configuration,
        u: r.input,
    }
}

/// `grad Pi(q) + diag(hold) (q - start) = tau` solved by Newton's method with a backtracking
/// line search on the residual, from `start`: the equilibrium under a constant generalised
/// force `tau` (constant joint torques are conservative, their potential is `-tau . q`), with
/// `loads` (gravity and a skull moment), the law `law`, and optional penalty springs `hold`
/// about `start` (N/m, N m/rad; zero at `start`, so they do not move the unloaded equilibrium).
fn solve_with_torques<L: ActuatorLaw>(
    p: &Patient,
    cfg: &Configuration,
    law: &L,
    loads: Loads,
    tau: &Vector5<f64>,
    start: &Coordinates,
    hold: &Vector5<f64>,
) -> Result<Coordinates, String> {
    let prob = Problem {
        model: &p.model,
        actuators: &cfg.geometry,
        law,
        loads,
        contact: &anatomy::contact::POINT,
    };
    let pen = Matrix5::from_diagonal(hold);
    let mut q = *start;
    let mut e = prob.evaluate(&q);
    let mut r = e.gradient - tau;
    for _ in 0..60 {
        if r.amax() < 1e-11 {
            return Ok(q);
        }
        let step = (e.hessian + pen)
            .lu()
            .solve(&(-r))
            .ok_or("singular Hessian".to_string())?;
        let mut t = 1.0;
        loop {
            let qn = q + t * step;
            let en = prob.evaluate(&qn);
            let rn = en.gradient - tau + pen * (qn - start);
            if rn.iter().all(|v| v.is_finite()) && rn.norm() < r.norm() {
                q = qn;
                e = en;
                r = rn;
                break;
            }
            t *= 0.5;
            if t < 1e-6 {
                return Err(format!("line search failed, residual {:e}", r.amax()));
            }
        }
    }
    Err(format!("no convergence, residual {:e}", r.amax()))
}

/// The membranes, except that the actuators in `linear` are linear springs through their
/// reference state: `F = F0 + k (x - x0)` (Table 5-4's picture of an actuator with stiffness
/// `k` at its preload).
struct LinearisedBack<'a, L: ActuatorLaw> {
    inner: &'a L,
    linear: [Option<(f64, f64, f64)>; 8],
}

impl<L: ActuatorLaw> ActuatorLaw for LinearisedBack<'_, L> {
    fn force(&self, a: Actuator, x: f64) -> f64 {
        match self.linear[a.index()] {
            Some((x0, f0, k)) if x > 0.0 => (f0 + k * (x - x0)).max(0.0),
            Some(_) => 0.0,
            None => self.inner.force(a, x),
        }
    }
    fn stiffness(&self, a: Actuator, x: f64) -> f64 {
        match self.linear[a.index()] {
            Some((x0, f0, k)) if x > 0.0 && f0 + k * (x - x0) > 0.0 => k,
            Some(_) => 0.0,
            None => self.inner.stiffness(a, x),
        }
    }
    fn free_deflection(&self, a: Actuator) -> f64 {
        self.inner.free_deflection(a)
    }
    fn sphere_curvature(&self, a: Actuator) -> f64 {
        self.inner.sphere_curvature(a)
    }
    fn input_sensitivity(&self, a: Actuator, x: f64) -> InputSensitivity {
        self.inner.input_sensitivity(a, x)
    }
    fn base_plate_stiffness(&self, a: Actuator) -> Option<f64> {
        self.inner.base_plate_stiffness(a)
    }
}

// ---------------------------------------------------------------------------------------
// (a) the closed loop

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

/// A pose error as `[rx ry rz] deg [tx ty tz] mm`.
fn components(d: &Pose) -> String {
    format!(
        "[{:+.3} {:+.3} {:+.3}] deg [{:+.3} {:+.3} {:+.3}] mm",
        d[0] / DEG,
        d[1] / DEG,
        d[2] / DEG,
        d[3] * 1e3,
        d[4] * 1e3,
        d[5] * 1e3
    )
}

fn part_a(plant: &Patient, iterations: usize, trials: usize) {
    println!("\n## (a) Table 7-4 after the controller has acted");
    println!(
        "The moment on the plant's skull from the start (reference, no body offset, aligned);\n\
         the controller corrects. Skull 1D error (worst component, room frame minus reference,\n\
         deg/mm) before each correction k = 0 (= pistons held, no correction) .. and after the last."
    );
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

// ---------------------------------------------------------------------------------------
// (b) what the moment acts on

fn part_b(p: &Patient, r: &Reference) {
    println!("\n## (b) what the moment acts on (pistons held, nonlinear equilibrium)");
    let law = p.law(&r.u).expect("law");
    let gravity = p.loads(&Pose::zeros(), &Pose::zeros(), &Vector3::zeros());
    let s0 = p.model.forward(&r.q);
    let j_w = |link: Link| {
        s0.jacobian(link.index(), &Vector3::zeros())
            .fixed_rows::<3>(0)
            .into_owned()
    };
    let base = skull(p, &r.q);
    // C4 for the "moment about C4" reading: Fig. 5-2 puts the lower back actuator L1 = 65 mm
    // above C4; our A4 is at y = 135 mm, so C4 at y = 70 mm on the neck's axis (an assumption:
    // the chain has no C4).
    let c4 = Vector3::new(0.0, 0.135 - 0.065, 0.0);
    let cog = p.model.cog_reference();
    println!(
        "(C4 taken at y = {:.0} mm, z = 0; CoG {:?} mm)",
        c4.y * 1e3,
        (cog * 1e3).as_slice()
    );
    for (i, (mode, m)) in MODES.iter().enumerate() {
        let m = Vector3::from(*m);
        println!(
            "{mode} N m (thesis {:.2} deg / {:.2} mm):",
            THESIS[i].0, THESIS[i].1
        );
        // 1. External moment on the skull, reaction on the trunk (Patient::fixation).
        match p.fixation(&r.cfg, &r.u, &m) {
            Ok((_, d)) => println!(
                "   external moment on the skull (reference reading): {}",
                fmt(&d)
            ),
            Err(e) => println!("   external moment on the skull: no equilibrium: {e}"),
        }
        let variants: [(&str, Vector5<f64>); 4] = [
            (
                "constant joint torques J_w,skull^T M (trunk <-> skull)",
                j_w(Link::Skull).transpose() * m,
            ),
            (
                "between skull and C2 ((J_w,skull - J_w,C2)^T M)",
                (j_w(Link::Skull) - j_w(Link::C2)).transpose() * m,
            ),
            (
                "between skull and C1 (the C1-skull joint only)",
                (j_w(Link::Skull) - j_w(Link::C1)).transpose() * m,
            ),
            (
                "between C2 and the trunk (J_w,C2^T M)",
                j_w(Link::C2).transpose() * m,
            ),
        ];
        for (name, tau) in variants {
            if tau.amax() < 1e-12 {
                println!("   {name}: generalised force zero (no joint spans it): 0 deg / 0 mm");
                continue;
            }
            match solve_with_torques(p, &r.cfg, &law, gravity, &tau, &r.q, &Vector5::zeros()) {
                Ok(q) => println!(
                    "   {name}: tau {:.3?} -> {}",
                    tau.as_slice(),
                    fmt(&(skull(p, &q) - base))
                ),
                Err(e) => println!("   {name}: {e}"),
            }
        }
        // A force F at the CoG, perpendicular to the lever from C4, with moment M about C4.
        let lever = cog - c4;
        let axis = m.normalize();
        let perp = lever - axis * axis.dot(&lever);
        let f = m.cross(&perp) / perp.norm_squared();
        let mut loads = gravity;
        loads.gravity += f;
        let prob = Problem {
            model: &p.model,
            actuators: &r.cfg.geometry,
            law: &law,
            loads,
            contact: &anatomy::contact::POINT,
        };
        match prob.solve(&r.q, &p.settings) {
            Ok(e) => println!(
                "   force {:.2?} N at the CoG (its moment about C4 {:.3?}, about the condyle {:.3?} N m): {}\n      {}",
                f.as_slice(),
                lever.cross(&f).as_slice(),
                ((cog - C1_SKULL_POINT).cross(&f)).as_slice(),
                fmt(&(skull(p, &e.q) - base)),
                components(&(skull(p, &e.q) - base))
            ),
            Err(e) => println!("   force at the CoG: {e}"),
        }
    }
}

// ---------------------------------------------------------------------------------------
// (c) membranes and working point

fn part_c(p: &Patient, r: &Reference) {
    println!("\n## (c) membrane model and working point");
    println!(
        "Reference (Table 5-7 membranes, no-slip physical model, 10 mm gaps): forces {:.2?} N,\n\
         stiffness {:.2?} kN/m (order A1- A2- A3- A1+ A2+ A3+ A4 A5)",
        r.forces.as_slice(),
        (r.stiffness / 1e3).as_slice()
    );
    println!(
        "Table 5-4's working point (Section 5-4-2: no-slip physical model, constant preload):"
    );
    let m = &p.membranes;
    let stiffness_at = |i: usize, gap: f64, force: f64| -> Option<f64> {
        let u = m.input_for_force(i, gap, force).ok()?;
        let a = &m.actuators[i];
        a.state_at_gap(u, gap, a.nominal_gas())
            .ok()
            .map(|s| s.stiffness)
    };
    let gaps = [0.005, 0.0075, 0.010, 0.0125, 0.015];
    let working: Vec<(f64, Option<f64>, Option<f64>)> = gaps
        .iter()
        .map(|&g| (g, stiffness_at(0, g, 15.0), stiffness_at(6, g, 21.4)))
        .collect();
    for (g, ks, kb) in &working {
        let show = |k: &Option<f64>| k.map(|k| format!("{:.2}", k / 1e3)).unwrap_or("-".into());
        println!(
            "   gap {:>4.1} mm: side at 15 N {} kN/m, back at 21.4 N {} kN/m",
            g * 1e3,
            show(ks),
            show(kb)
        );
    }
    // The extension error with the back pair as linear springs of a given stiffness through
    // their reference state (the side membranes unchanged), and the Hessian-based linear one.
    let law = p.law(&r.u).expect("law");
    let gravity = p.loads(&Pose::zeros(), &Pose::zeros(), &Vector3::zeros());
    let base = skull(p, &r.q);
    let ext = Vector3::new(-1.30, 0.0, 0.0);
    let s0 = p.model.forward(&r.q);
    let jw = s0
        .jacobian(Link::Skull.index(), &Vector3::zeros())
        .fixed_rows::<3>(0)
        .into_owned();
    let j_roi = p.model.roi_jacobian(&s0, Roi::Skull).expect("skull ROI");
    let e0 = Problem {
        model: &p.model,
        actuators: &r.cfg.geometry,
        law: &law,
        loads: gravity,
        contact: &anatomy::contact::POINT,
    }
    .evaluate(&r.q);
    println!("Extension 1.30 N m with the back pair as linear springs k (F0 = reference force):");
    for k in [11.4e3, r.stiffness[6], 2.0 * 11.4e3, 40e3, 80e3] {
        for held in [false, true] {
            let hold = if held {
                Vector5::new(1e7, 1e7, 0.0, 0.0, 0.0)
            } else {
                Vector5::zeros()
            };
            let lin = LinearisedBack {
                inner: &law,
                linear: std::array::from_fn(|i| {
                    (i >= 6).then(|| (e0.actuators[i].compression, e0.actuators[i].force, k))
                }),
            };
            let mut h = r.hessian + Matrix5::from_diagonal(&hold);
            for i in 6..8 {
                let g = e0.actuators[i].gradient;
                h += (k - e0.actuators[i].stiffness) * g * g.transpose();
            }
            let lin_d = j_roi * (h.try_inverse().expect("regular") * (jw.transpose() * ext));
            let mut loads = gravity;
            loads.moment = ext;
            let nonlinear =
                solve_with_torques(p, &r.cfg, &lin, loads, &Vector5::zeros(), &r.q, &hold)
                    .map(|q| fmt(&(skull(p, &q) - base)))
                    .unwrap_or_else(|e| format!("no equilibrium: {e}"));
            println!(
                "   k_back = {:.1} kN/m{}: linear {} | nonlinear {}",
                k / 1e3,
                if held { ", q1 q2 held" } else { "" },
                fmt(&Pose::from_iterator(lin_d.iter().copied())),
                nonlinear
            );
        }
    }
    // Table 5-4 as printed, with Fig. 5-2's dimensions (L1 = 65, L2 = 59, L3 = 43, L4 = 57 mm).
    let (l1, l2, l3, l4): (f64, f64, f64, f64) = (0.065, 0.059, 0.043, 0.057);
    let (theta, delta) = (0.3 * DEG, 0.6e-3);
    let ext_k = 1.30 / (l1 * l1 + (l1 + l2).powi(2)) * (l1 + l2) / delta;
    let lat_k = 0.5 * 0.64 / (l1 * l1 + 2.0 * (l1 + l2).powi(2)) * (l1 + l2) / delta;
    let ax_k = 0.5 * 0.43 / (l4 * l4 + 2.0 * l3 * l3) / theta;
    println!(
        "Table 5-4's formulas with Fig. 5-2's dimensions: extension {:.1} kN/m (printed 11.4),\n\
         lateral bending {:.2} kN/m (printed 1.5), axial rotation {:.2} kN/m (printed 5.9)",
        ext_k / 1e3,
        lat_k / 1e3,
        ax_k / 1e3
    );
    // The rigid-lever picture of Table 5-4 (rotation about a fixed C4, arms of Fig. 5-2) with
    // our membranes' stiffness: at the reference and at Table 5-4's working point per gap.
    let lever = |kb: f64, ks: f64| {
        let th_e = 1.30 / (kb * (l1 * l1 + (l1 + l2).powi(2)));
        let th_l = 0.64 / (2.0 * ks * (l1 * l1 + 2.0 * (l1 + l2).powi(2)));
        let th_a = 0.43 / (2.0 * ks * (l4 * l4 + 2.0 * l3 * l3));
        format!(
            "extension {:.3} deg / {:.3} mm, lateral bending {:.3} / {:.3}, axial rotation {:.3} / {:.3}",
            th_e / DEG,
            th_e * (l1 + l2) * 1e3,
            th_l / DEG,
            th_l * (l1 + l2) * 1e3,
            th_a / DEG,
            th_a * l4 * 1e3
        )
    };
    println!(
        "Table 5-4's rigid levers about C4 (translation at L1 + L2, at L4 for axial rotation):"
    );
    println!(
        "   our reference stiffness (back {:.1}, side {:.1} kN/m): {}",
        0.5 * (r.stiffness[6] + r.stiffness[7]) / 1e3,
        r.stiffness[1] / 1e3,
        lever(0.5 * (r.stiffness[6] + r.stiffness[7]), r.stiffness[1])
    );
    for (g, ks, kb) in &working {
        if let (Some(ks), Some(kb)) = (ks, kb) {
            println!(
                "   working point, gap {:.1} mm: {}",
                g * 1e3,
                lever(*kb, *ks)
            );
        }
    }
    println!(
        "   Table 5-4's minima (back 11.4, side 5.9 kN/m): {}",
        lever(11.4e3, 5.9e3)
    );
    // The back stiffness our chain needs for a given extension rotation (bisection in log k,
    // nonlinear equilibrium with the back pair as linear springs through the reference state).
    let extension_at = |k: f64, hold: &Vector5<f64>| -> Option<f64> {
        let lin = LinearisedBack {
            inner: &law,
            linear: std::array::from_fn(|i| {
                (i >= 6).then(|| (e0.actuators[i].compression, e0.actuators[i].force, k))
            }),
        };
        let mut loads = gravity;
        loads.moment = ext;
        solve_with_torques(p, &r.cfg, &lin, loads, &Vector5::zeros(), &r.q, hold)
            .ok()
            .map(|q| one_d(&(skull(p, &q) - base)).0)
    };
    for held in [false, true] {
        let hold = if held {
            Vector5::new(1e7, 1e7, 0.0, 0.0, 0.0)
        } else {
            Vector5::zeros()
        };
        for target in [0.3, 0.14] {
            let (mut lo, mut hi) = (1e3f64, 1e6f64);
            for _ in 0..40 {
                let mid = (lo * hi).sqrt();
                match extension_at(mid, &hold) {
                    Some(t) if t <= target => hi = mid,
                    _ => lo = mid,
                }
            }
            println!(
                "   k_back for an extension rotation of {target} deg in our chain{}: {:.1} kN/m",
                if held { " (q1 q2 held)" } else { "" },
                hi / 1e3
            );
        }
    }
}

// ---------------------------------------------------------------------------------------
// (d) stiffness and lever arms

fn part_d(p: &Patient, r: &Reference) {
    println!("\n## (d) implied stiffness, lever arms, 1D vs 3D");
    let h = r.hessian;
    // Schur complement of the rotational block on the translations q1, q2, and the diagonal.
    let s0 = p.model.forward(&r.q);
    let jw = s0
        .jacobian(Link::Skull.index(), &Vector3::zeros())
        .fixed_rows::<3>(0)
        .into_owned();
    let j_roi = p.model.roi_jacobian(&s0, Roi::Skull).expect("skull ROI");
    let c = h.try_inverse().expect("regular Hessian");
    for (i, (mode, m)) in MODES.iter().enumerate() {
        let m = Vector3::from(*m);
        let (tr, tt) = THESIS[i];
        let implied = m.norm() / (tr * DEG);
        let dy = j_roi * (c * (jw.transpose() * m));
        let rot = dy.fixed_rows::<3>(0).amax();
        let tra = dy.fixed_rows::<3>(3).amax();
        let joint = match i {
            0 => 4,
            1 => 2,
            _ => 3,
        };
        println!(
            "{mode}: thesis M/theta = {implied:.0} N m/rad, lever t/theta = {:.0} mm;\n\
             ours (linear, pistons held): M/theta = {:.1} N m/rad, t/theta = {:.1} mm, H_{}{} = {:.1} N m/rad",
            tt * 1e-3 / (tr * DEG) * 1e3,
            m.norm() / rot,
            tra / rot * 1e3,
            joint + 1,
            joint + 1,
            h[(joint, joint)]
        );
    }
    // Distance of the skull ROI (CoG) from points of the chain, per rotation axis: the largest
    // translation component of the CoG for a unit rotation about an axis through the point.
    let cog = p.model.cog_reference();
    let points = [
        ("T1 (origin)", Vector3::zeros()),
        ("C4 (y = 70 mm, assumed)", Vector3::new(0.0, 0.070, 0.0)),
        ("C3-C2 joint", C3_C2_POINT),
        ("A1 height (y = 100 mm)", Vector3::new(0.0, 0.100, 0.0)),
        ("C2 (axial axis)", Vector3::new(0.0, 0.11214, C2_C1_AXIS_Z)),
        ("C1-skull (condyle)", C1_SKULL_POINT),
        ("A4 contact", p.layout[6].point),
        ("A5 contact", p.layout[7].point),
        ("A2 contact", p.layout[1].point),
        ("A3 contact", p.layout[2].point),
    ];
    // What-if (not the thesis' model: Eq. 6-32 is a frictionless point contact): a tangential
    // stiffness at every contact, `ratio` times the actuator's normal stiffness, as a no-slip
    // patch gripping the head would give; linear, pistons held.
    println!(
        "what-if, tangential contact stiffness k_t = ratio x k at every contact (linear; Eq. 6-32 has none):"
    );
    for ratio in [0.25, 0.5, 1.0, 2.0] {
        let mut ht = h;
        for (i, g) in r.cfg.geometry.iter().enumerate() {
            let j = s0
                .jacobian(g.link.index(), &g.contact)
                .fixed_rows::<3>(3)
                .into_owned();
            let n = r.cfg.geometry[i].axis;
            let t = nalgebra::Matrix3::identity() - n * n.transpose();
            ht += ratio * r.stiffness[i] * j.transpose() * t * j;
        }
        let ct = ht.try_inverse().expect("regular");
        let cells: Vec<String> = MODES
            .iter()
            .map(|(mode, m)| {
                let dy = j_roi * (ct * (jw.transpose() * Vector3::from(*m)));
                format!(
                    "{mode} {:.3}/{:.3}",
                    dy.fixed_rows::<3>(0).amax() / DEG,
                    dy.fixed_rows::<3>(3).amax() * 1e3
                )
            })
            .collect();
        println!("   ratio {ratio}: {}", cells.join(", "));
    }
    // Constant clamping force (every actuator's k = 0: a force-controlled actuator): what is left
    // of the Hessian is the joints, gravity and the point contacts' geometric terms.
    let e = {
        let law = p.law(&r.u).expect("law");
        Problem {
            model: &p.model,
            actuators: &r.cfg.geometry,
            law: &law,
            loads: p.loads(&Pose::zeros(), &Pose::zeros(), &Vector3::zeros()),
            contact: &anatomy::contact::POINT,
        }
        .evaluate(&r.q)
    };
    let mut h0 = h;
    for a in e.actuators.iter() {
        h0 -= a.stiffness * a.gradient * a.gradient.transpose();
    }
    let eig = (0.5 * (h0 + h0.transpose())).symmetric_eigenvalues();
    println!(
        "constant clamping forces (all k = 0): Hessian eigenvalues {:.2?} (N/m, N m/rad mixed):\n\
         {}",
        eig.as_slice(),
        if eig.min() <= 0.0 {
            "not positive definite: no stable fixation at all"
        } else {
            "positive definite"
        }
    );
    println!("CoG lever arm (largest translation component per unit rotation, mm) about x | z | y through:");
    for (name, pt) in points {
        let d = cog - pt;
        let arm = |axis: Vector3<f64>| axis.cross(&d).amax() * 1e3;
        println!(
            "   {name:<26} {:6.1} | {:6.1} | {:6.1}",
            arm(Vector3::x()),
            arm(Vector3::z()),
            arm(Vector3::y())
        );
    }
    // Table 5-2's CoG ([0 176 27] mm) instead of Section 6-3-3's (the skull ROI moves with it).
    let mut p2 = p.clone();
    p2.model.cog_offset = Vector3::new(0.0, 0.176, 0.027) - C1_SKULL_POINT;
    // The same head in the same place: the placement target follows the ROI.
    p2.device_centre = anatomy::placement::device_centre(&p2.model);
    match p2.reference() {
        Ok(r2) => {
            let cells: Vec<String> = MODES
                .iter()
                .map(|(mode, m)| {
                    match p2.fixation(&r2.configuration, &r2.input, &Vector3::from(*m)) {
                        Ok((_, d)) => format!("{mode} {}", fmt(&d)),
                        Err(e) => format!("{mode}: {e}"),
                    }
                })
                .collect();
            println!(
                "Table 5-2's CoG [0 176 27] mm (back forces {:.2} / {:.2} N): {}",
                r2.forces[6],
                r2.forces[7],
                cells.join(", ")
            );
        }
        Err(e) => println!("Table 5-2's CoG: no reference: {e}"),
    }
    println!(
        "Table 7-2's metric (1D RMS pooled over the registered ROIs, body + skull; the body does\n\
         not move with the pistons held): skull / sqrt(2); pooled over the three directions as\n\
         well: skull / sqrt(6): extension {:.3} / {:.3} deg",
        1.181 / 2f64.sqrt(),
        1.181 / 6f64.sqrt()
    );
    println!(
        "1D vs 3D (Eq. B-1/B-2): one non-zero component makes the 3D error equal to the 1D one;\n\
         read as 3D/1.60 (mu' = 1.60 sigma) our extension would be {:.3} deg, as 3D/sqrt(3) {:.3} deg",
        1.181 / 1.60,
        1.181 / 3f64.sqrt()
    );
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |name: &str, default: usize| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .map(|v| v.parse().expect("a whole number after the option"))
            .unwrap_or(default)
    };
    let parts = args
        .iter()
        .position(|a| a == "--parts")
        .and_then(|i| args.get(i + 1))
        .cloned()
        .unwrap_or_else(|| "abcd".into());
    let iterations = value("--iterations", 4);
    let trials = value("--trials", 40);
    let t = Arc::new(MechanicsTables::generate(Contact::NoSlip, &TableSpec::default()).unwrap());
    let m = Membranes::table_5_7(&MembraneModel::Physical(t)).unwrap();
    let mut p = Patient::new(m, Parameters::default()).unwrap();
    p.rois = vec![controller::Roi::Body, controller::Roi::Skull];
    let r = reference(&p);
    println!(
        "# Table 7-4 readings on the patient reference; thesis: extension 0.14/0.10, lateral \
         bending 0.06/0.09, axial rotation 0.14/0.48 (deg/mm); requirement 0.3/0.6"
    );
    if parts.contains('b') {
        part_b(&p, &r);
    }
    if parts.contains('c') {
        part_c(&p, &r);
    }
    if parts.contains('d') {
        part_d(&p, &r);
    }
    if parts.contains('a') {
        part_a(&p, iterations, trials);
    }
}
