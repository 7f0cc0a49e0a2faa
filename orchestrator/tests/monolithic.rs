//! The co-simulated trial (`scenarios/system.ssd`, the packed FMUs, the master of
//! `master::algorithm`) against the same trial with the models linked directly
//! (`studies::monolithic`): same scenario row, seeds and body offsets, so the records must agree
//! to the co-simulation's own accuracy. The algebraic loop stops when the compressions change by
//! at most 1e-12 m between tries and the Newton-type loop converges quadratically, so the
//! anatomy's equilibrium differs from the monolithic one by about that; through the joint
//! stiffness and lever arms (~0.2 m) that is ~1e-11 in poses. So before the first correction
//! (iteration 0) every ROI component must agree to 1e-9 rad / m and every force to 1e-6 N
//! (membrane stiffness ~2e4 N/m times 1e-12 m is 2e-8 N). The controller's QP then amplifies
//! these differences a little (see [`check`]). Registration validity must be equal throughout, and a
//! trial that fails in one must fail in the other at the same iteration; the controller's
//! status may differ where a limit is active within its tolerance in one run only (counted and
//! printed, not required). Rows with several fractions or parameter estimation are skipped:
//! the controller's `new_fraction` step is not mirrored.
//!
//! The monolithic membranes have no relief valve (Sec. 5-4-4), so every row is compared with
//! `relief_valve = false`.
//!
//! FMUs: `$CRADLE_FMU_DIR` if set, else `target/fmus` (`make fmus`; `make test` packs them
//! first). The membrane tables of the monolithic models are read from the same packed FMUs.

mod master_support;

use std::path::{Path, PathBuf};

use master::algorithm::{
    draw_body_offsets, iterate, run_trial, start_fraction, LoopSettings, Plan, Scratch,
};
use master::execution::{Execution, SystemModel};
use master::observer::TrialRecord;
use master::scenario::Scenario;
use studies::monolithic::{self, Models};

use master_support::{packed_sources, real_fmu_dir};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn fmu_dir() -> PathBuf {
    real_fmu_dir()
}

fn scenarios(file: &str) -> Vec<Scenario> {
    master::scenario::load(root().join("scenarios").join(file)).unwrap()
}

/// The default system with every FMU taken from `dir`.
fn system(dir: &Path) -> (SystemModel, Plan) {
    let sources = packed_sources(dir);
    let mut model = SystemModel::load(&root().join("scenarios/system.ssd"), &sources).unwrap();
    let plan = Plan::new(&mut model, LoopSettings::default()).unwrap();
    (model, plan)
}

type Command = ([f64; 6], [f64; 8]);

/// The controller's outputs after each iteration of a co-simulated trial (the records come
/// from `run_trial`; this replays the trial, which is deterministic, to read the commands).
fn cosim_commands(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    s: &Scenario,
    trial: u32,
    iterations: usize,
) -> Vec<Command> {
    let seed = s.trial_seed(u64::from(trial));
    let offsets = draw_body_offsets(seed, &s.body_offset_sd, s.fractions);
    let mut out = Vec::new();
    let mut k = 0;
    'fractions: for (f, offset) in offsets.iter().enumerate() {
        if start_fraction(ex, plan, scratch, s, seed, f as u32, offset).is_err() {
            break;
        }
        for _ in 0..s.iterations {
            if out.len() == iterations || iterate(ex, plan, scratch, k).is_err() {
                break 'fractions;
            }
            k += 1;
            let c = ex.instance(plan.controller);
            let axes = ["rx", "ry", "rz", "tx", "ty", "tz"];
            let couch = axes.map(|a| c.get_real(&format!("couch_command_{a}")).unwrap());
            let pistons: [f64; 8] =
                std::array::from_fn(|i| c.get_real(&format!("piston_{}", i + 1)).unwrap());
            out.push((couch, pistons));
        }
    }
    out
}

/// Largest differences between two trials' records and commands.
#[derive(Debug, Default, Clone, Copy)]
struct Diff {
    /// Iteration 0 of each fraction (before any correction): the loop against the monolithic
    /// equilibrium alone.
    first_pose: f64,
    first_force: f64,
    /// All iterations.
    rotation: f64,
    translation: f64,
    force: f64,
    /// The first command (after iteration 0).
    first_command: f64,
    /// Iterations whose controller status differs (a limit found active within its tolerance
    /// in one and not the other: saturated 4 vs correcting 2).
    status_mismatches: usize,
    /// Couch commands (rad, m) and pistons (stroke fractions).
    couch: f64,
    pistons: f64,
}

fn diff(a: &TrialRecord, b: &TrialRecord, ca: &[Command], cb: &[Command]) -> Diff {
    let mut d = Diff::default();
    for (ia, ib) in a.iterations.iter().zip(&b.iterations) {
        assert_eq!((ia.fraction, ia.iteration), (ib.fraction, ib.iteration));
        if ia.status != ib.status {
            d.status_mismatches += 1;
            eprintln!(
                "  status differs at fraction {} iteration {}: {:?} vs {:?}",
                ia.fraction, ia.iteration, ia.status, ib.status
            );
        }
        let mut pose_diff: f64 = 0.0;
        for (ra, rb) in ia.rois.iter().zip(&ib.rois) {
            for c in 0..6 {
                pose_diff = pose_diff.max((ra.truth[c] - rb.truth[c]).abs());
            }
        }
        eprintln!(
            "  iteration {}: ROI poses differ by {pose_diff:.1e}",
            ia.iteration
        );
        for (ra, rb) in ia.rois.iter().zip(&ib.rois) {
            assert_eq!(ra.roi, rb.roi);
            assert_eq!(
                ra.valid, rb.valid,
                "valid {:?}, iteration {}",
                ra.roi, ia.iteration
            );
            for c in 0..6 {
                let e = (ra.truth[c] - rb.truth[c])
                    .abs()
                    .max((ra.measured[c] - rb.measured[c]).abs());
                if ia.iteration == 0 {
                    d.first_pose = d.first_pose.max(e);
                }
                if c < 3 {
                    d.rotation = d.rotation.max(e);
                } else {
                    d.translation = d.translation.max(e);
                }
            }
        }
        for (fa, fb) in ia.forces.iter().zip(&ib.forces) {
            d.force = d.force.max((fa - fb).abs());
            if ia.iteration == 0 {
                d.first_force = d.first_force.max((fa - fb).abs());
            }
        }
    }
    let mut per_iteration = Vec::new();
    for (x, y) in ca.iter().zip(cb) {
        let mut w: f64 = 0.0;
        for i in 0..6 {
            d.couch = d.couch.max((x.0[i] - y.0[i]).abs());
            w = w.max((x.0[i] - y.0[i]).abs());
        }
        for i in 0..8 {
            d.pistons = d.pistons.max((x.1[i] - y.1[i]).abs());
            w = w.max((x.1[i] - y.1[i]).abs());
        }
        if per_iteration.is_empty() {
            d.first_command = w;
        }
        per_iteration.push(format!("{w:.1e}"));
    }
    eprintln!(
        "  command differences per iteration: {}",
        per_iteration.join(" ")
    );
    d
}

/// Runs `trials` of `s` both ways; returns the worst differences over the trials that ran in
/// both (a trial that fails in one must fail in the other, at the same iteration).
fn compare(dir: &Path, models: &Models, s: &Scenario, trials: &[u32]) -> (Diff, usize) {
    // The monolithic membranes have no relief valve (Sec. 5-4-4; crate::monolithic): the
    // co-simulation runs the row without it too (`relief_valve = false`).
    let s = &Scenario {
        relief_valve: false,
        ..s.clone()
    };
    let (model, mut plan) = system(dir);
    plan.check_bindings(&model, s).unwrap();
    let mut ex = Execution::new(&model).unwrap();
    let mut scratch = Scratch::default();
    let mut worst = Diff::default();
    let mut compared = 0;
    for &t in trials {
        // Each trial starts with a (re-)initialisation of every instance (fmi2Reset first).
        let co = run_trial(&mut ex, &plan, &mut scratch, s, t);
        let (mono, mono_cmd) = monolithic::run_trial_with_commands(models, s, t);
        eprintln!(
            "{} trial {t}: co-sim {} iterations {:?}, monolithic {} iterations {:?}",
            s.name,
            co.iterations.len(),
            co.outcome,
            mono.iterations.len(),
            mono.outcome
        );
        assert_eq!(co.seed, mono.seed);
        assert_eq!(co.body_offsets, mono.body_offsets);
        assert_eq!(
            co.ok(),
            mono.ok(),
            "{} trial {t}: co-sim {:?}, monolithic {:?}",
            s.name,
            co.outcome,
            mono.outcome
        );
        assert_eq!(co.iterations.len(), mono.iterations.len());
        let co_cmd = cosim_commands(&mut ex, &plan, &mut scratch, s, t, co.iterations.len());
        let d = diff(&co, &mono, &co_cmd, &mono_cmd);
        eprintln!("  {d:?}");
        worst = Diff {
            first_pose: worst.first_pose.max(d.first_pose),
            first_force: worst.first_force.max(d.first_force),
            rotation: worst.rotation.max(d.rotation),
            translation: worst.translation.max(d.translation),
            force: worst.force.max(d.force),
            first_command: worst.first_command.max(d.first_command),
            status_mismatches: worst.status_mismatches + d.status_mismatches,
            couch: worst.couch.max(d.couch),
            pistons: worst.pistons.max(d.pistons),
        };
        if co.ok() {
            compared += 1;
        }
    }
    scratch.release(&mut ex, &plan);
    (worst, compared)
}

fn models(dir: &Path) -> Models {
    let a = monolithic::table_bytes_in_fmu(&dir.join("Membrane.fmu")).unwrap();
    let b = monolithic::table_bytes_in_fmu(&dir.join("Controller.fmu")).unwrap();
    // Both FMUs ship the no-slip tables of the same grid; identical bytes are expected (a
    // difference would be a finding about the packaging, and is allowed for by reading each).
    eprintln!("membrane and controller tables identical: {}", a == b);
    Models::from_fmus(&dir.join("Membrane.fmu"), &dir.join("Controller.fmu")).unwrap()
}

/// The bounds of the module note: 1e-9 rad/m and 1e-6 N in the records, 1e-8 in the commands
/// (couch rad/m, pistons stroke fractions). The force-correction QP amplifies input
/// differences of ~1e-13 to ~1e-11 in its command (measured; without the QP the commands
/// agree to 1e-15), so 1e-8 leaves a margin of ~100 after five iterations.
fn check(d: Diff) {
    assert!(
        d.first_pose <= 1e-9,
        "iteration 0: poses differ by {:e}",
        d.first_pose
    );
    assert!(
        d.first_force <= 1e-6,
        "iteration 0: forces differ by {:e} N",
        d.first_force
    );
    assert!(
        d.first_command <= 1e-8,
        "first command differs by {:e}",
        d.first_command
    );
    assert!(d.couch <= 1e-8, "couch commands differ by {:e}", d.couch);
    assert!(d.pistons <= 1e-8, "pistons differ by {:e}", d.pistons);
    assert!(
        d.rotation <= 1e-9,
        "rotation differs by {:e} rad",
        d.rotation
    );
    assert!(
        d.translation <= 1e-9,
        "translation differs by {:e} m",
        d.translation
    );
    assert!(d.force <= 1e-6, "force differs by {:e} N", d.force);
}

/// Trials where the two runs are known to part (none): with the point contact,
/// `smoke_nofc_noob` trial 0 parted from iteration 1 on (ROI poses 0.12 apart, a cause
/// not established); with the system's defaults (docs/contact.md: stuck patches, the CC-free
/// placement, the thesis' back) it agrees like the others. A trial listed here must still
/// part; the test fails once it agrees again.
const KNOWN_DIVERGENT: &[(&str, u32)] = &[];

#[test]
fn smoke_trials_agree_with_the_co_simulation() {
    let dir = fmu_dir();
    let m = models(&dir);
    let mut total = 0;
    for s in scenarios("smoke.csv") {
        if s.fractions > 1 || s.parameter_estimation {
            // Not mirrored: the controller's `new_fraction` step and parameter estimation.
            eprintln!(
                "{}: skipped (several fractions / parameter estimation)",
                s.name
            );
            continue;
        }
        let mut trials = vec![];
        for t in [0u32, 1, 2] {
            if KNOWN_DIVERGENT.contains(&(s.name.as_str(), t)) {
                // Still divergent? (If it agrees now, it must leave the list.)
                let (d, _) = compare(&dir, &m, &s, &[t]);
                assert!(
                    d.rotation > 1e-6 || d.translation > 1e-6,
                    "{} trial {t} now agrees ({d:?}): remove it from KNOWN_DIVERGENT",
                    s.name
                );
                eprintln!("{} trial {t}: known divergence, not checked: {d:?}", s.name);
                continue;
            }
            trials.push(t);
        }
        let (d, n) = compare(&dir, &m, &s, &trials);
        eprintln!("{}: worst {d:?} over {n} completed trials", s.name);
        check(d);
        total += n;
    }
    assert!(
        total > 0,
        "no trial completed in both: nothing was compared"
    );
}

#[test]
fn thesis_default_row_agrees_with_the_co_simulation() {
    let dir = fmu_dir();
    let m = models(&dir);
    let s = scenarios("thesis.csv")
        .into_iter()
        .find(|s| s.name == "two_roi_fc_ob")
        .unwrap();
    let (d, n) = compare(&dir, &m, &s, &[0, 1]);
    eprintln!("{}: worst {d:?} over {n} completed trials", s.name);
    check(d);
    assert!(n > 0, "no trial completed in both: nothing was compared");
}

/// The planning step (`master::algorithm::planned_reference`, Algorithm 1's reference pose of
/// the patient) against the monolithic one (`monolithic::System::planned_reference`): the
/// same poses to the loop's accuracy (1e-9 rad / m, as iteration 0 above). For the nominal
/// patient (neck scale 1) the planned poses are the controller's own reference poses
/// (`reference_<roi>_<axis>` of a controller initialised without them: the same patient model
/// at the same Eq. 7-38 input, so equal to the loop's accuracy); for the Eq. 7-40 patient
/// (neck scale 1.1) they differ (another neck, another equilibrium). A second call is the
/// remembered value, bit for bit.
#[test]
fn planned_reference_agrees_with_the_monolithic_one() {
    let dir = fmu_dir();
    let models = models(&dir);
    let (model, mut plan) = system(&dir);
    assert!(
        plan.has_planned_reference,
        "Controller.fmu takes a planned reference"
    );
    let rows = scenarios("thesis.csv");
    let axes = ["rx", "ry", "rz", "tx", "ty", "tz"];
    for name in ["two_roi_fc_ob", "four_roi", "parameter_estimation"] {
        let s = rows.iter().find(|s| s.name == name).unwrap();
        plan.check_bindings(&model, s).unwrap();
        let mut ex = Execution::new(&model).unwrap();
        let mut scratch = Scratch::default();
        let co = master::algorithm::planned_reference(&mut ex, &plan, &mut scratch, s).unwrap();
        // The controller as the planning step left it: initialised without planned poses.
        let own: Vec<[f64; 6]> = master::scenario::Roi::ALL
            .iter()
            .map(|r| {
                axes.map(|a| {
                    ex.instance(plan.controller)
                        .get_real(&format!("reference_{}_{a}", r.as_str()))
                        .unwrap()
                })
            })
            .collect();
        let again = master::algorithm::planned_reference(&mut ex, &plan, &mut scratch, s).unwrap();
        assert_eq!(
            co.map(|p| p.map(f64::to_bits)),
            again.map(|p| p.map(f64::to_bits))
        );
        scratch.release(&mut ex, &plan);
        let mono = monolithic::System::new(&models)
            .planned_reference(s)
            .unwrap();
        let (mut d_mono, mut d_own): (f64, f64) = (0.0, 0.0);
        for (i, roi) in master::scenario::Roi::ALL.iter().enumerate() {
            if !s.rois.contains(roi) {
                assert_eq!(co[i], [0.0; 6], "{name}: unmeasured {roi:?}");
                continue;
            }
            for a in 0..6 {
                d_mono = d_mono.max((co[i][a] - mono[i][a]).abs());
                d_own = d_own.max((co[i][a] - own[i][a]).abs());
            }
        }
        eprintln!(
            "{name}: planned skull {:?}; co-sim vs monolithic {d_mono:.1e}, planned vs the controller's own {d_own:.1e}",
            co[3]
        );
        assert!(d_mono <= 1e-9, "{name}: {d_mono:e}");
        if s.patient.neck_length_scale == 1.0 {
            assert!(d_own <= 1e-9, "{name}: {d_own:e}");
        } else {
            assert!(d_own > 1e-6, "{name}: {d_own:e}");
        }
    }
}

/// Diagnosis of the error growth of `results/two_roi_fc_ob/summary.csv` (not a check: run with
/// `cargo test --release -p cradle --test monolithic -- --ignored --nocapture`). Monolithic
/// trials of `two_roi_fc_ob` with and without measurement noise and with an exact couch; per
/// iteration the RMS over the completed trials
/// of each DOF's error (skull and body) and of the commands (couch; pistons minus their
/// reference input).
#[test]
#[ignore]
fn diagnose_error_growth() {
    let dir = fmu_dir();
    let base = models(&dir);
    let row = scenarios("thesis.csv")
        .into_iter()
        .find(|s| s.name == "two_roi_fc_ob")
        .unwrap();
    let trials: u32 = std::env::var("CRADLE_DIAG_TRIALS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(30);
    let variants = [
        ("co-sim semantics, noise", true, false),
        ("co-sim semantics, no X-ray noise", false, false),
        ("co-sim semantics, no X-ray noise, exact couch", false, true),
    ];
    for (label, noise, exact_couch) in variants {
        let mut s = row.clone();
        s.measurement_noise = noise;
        s.trials = trials;
        let mut m = base.clone();
        m.variant = monolithic::Variant { exact_couch };
        let runs: Vec<_> = (0..trials)
            .map(|t| monolithic::run_trial_with_commands(&m, &s, t))
            .collect();
        // The reference input u0: the controller's pistons before any step equal it; take it
        // from a fresh system.
        let mut sys = monolithic::System::new(&m);
        sys.start_fraction(&s, s.trial_seed(0), 0, &[0.0; 6])
            .unwrap();
        let (_, u0) = sys.command().unwrap();
        let ok: Vec<_> = runs.iter().filter(|(r, _)| r.ok()).collect();
        println!("\n== {label}: {} of {trials} trials completed ==", ok.len());
        println!(
            "it | skull rms rx ry rz [deg] tx ty tz [mm] | body rms rx ry rz [deg] tx ty tz [mm] | 3D rot/trans rms skull | couch cmd rms rz [deg] tx ty [mm] | pistons-u0 rms | status counts"
        );
        for it in 0..s.iterations as usize {
            let mut sk = [0.0; 6];
            let mut bo = [0.0; 6];
            let (mut r3, mut t3) = (0.0, 0.0);
            let mut cc = [0.0; 6];
            let mut pu = 0.0;
            let mut status = std::collections::BTreeMap::new();
            for (r, c) in &ok {
                let rec = &r.iterations[it];
                for roi in &rec.rois {
                    let target = match roi.roi {
                        master::scenario::Roi::Skull => &mut sk,
                        _ => &mut bo,
                    };
                    for (t, x) in target.iter_mut().zip(roi.truth.iter()) {
                        *t += x * x;
                    }
                    if roi.roi == master::scenario::Roi::Skull {
                        r3 += roi.rotation_error().powi(2);
                        t3 += roi.translation_error().powi(2);
                    }
                }
                for (acc, x) in cc.iter_mut().zip(c[it].0.iter()) {
                    *acc += x * x;
                }
                pu += (0..8).map(|i| (c[it].1[i] - u0[i]).powi(2)).sum::<f64>() / 8.0;
                *status.entry(rec.status.unwrap_or(-1)).or_insert(0) += 1;
            }
            let n = ok.len().max(1) as f64;
            let rms = |v: f64| (v / n).sqrt();
            let deg = 180.0 / std::f64::consts::PI;
            println!(
                "{it} | {:.3} {:.3} {:.3} {:.2} {:.2} {:.2} | {:.3} {:.3} {:.3} {:.2} {:.2} {:.2} | {:.3} deg {:.2} mm | {:.3} {:.2} {:.2} | {:.4} | {:?}",
                rms(sk[0]) * deg, rms(sk[1]) * deg, rms(sk[2]) * deg,
                rms(sk[3]) * 1e3, rms(sk[4]) * 1e3, rms(sk[5]) * 1e3,
                rms(bo[0]) * deg, rms(bo[1]) * deg, rms(bo[2]) * deg,
                rms(bo[3]) * 1e3, rms(bo[4]) * 1e3, rms(bo[5]) * 1e3,
                rms(r3) * deg, rms(t3) * 1e3,
                rms(cc[2]) * deg, rms(cc[3]) * 1e3, rms(cc[4]) * 1e3,
                rms(pu), status
            );
        }
        let failed: Vec<String> = runs
            .iter()
            .filter(|(r, _)| !r.ok())
            .map(|(r, _)| format!("{}@{}", r.trial, r.iterations.len()))
            .collect();
        println!("failed (trial@iterations done): {}", failed.join(" "));
    }
}

/// A row with `couch_error = false` (the couch's sigma_* set to 0): the monolithic couch
/// has no execution error either, and the two agree as on the default row.
#[test]
fn a_row_without_couch_error_agrees_with_the_co_simulation() {
    let dir = fmu_dir();
    let m = models(&dir);
    let s = master::scenario::parse(
        "name,seed,trials,iterations,rois,couch_error\nexact_couch,1,2,5,body+skull,false\n",
        "inline.csv",
    )
    .unwrap()
    .remove(0);
    assert!(!s.couch_error);
    let (d, n) = compare(&dir, &m, &s, &[0, 1]);
    eprintln!("{}: worst {d:?} over {n} completed trials", s.name);
    check(d);
    assert!(n > 0, "no trial completed in both: nothing was compared");
}

#[test]
fn a_row_on_its_own_surface_agrees_with_the_co_simulation() {
    // The `surface` column in both: Anatomy.fmu reads the file (its String `surface`), the
    // monolithic plant takes the same registered mesh (`Patient::with_surface`). The surface
    // is a generated head 10 mm taller and 10 mm longer than the built-in one (semi-axes 120
    // and 100 mm), written to PLY; registered, its back lies 10 mm nearer the back pair's
    // plates, so F_max is raised to 1000 N to keep the controller from releasing the
    // membranes (as for fsaverage, tests/fmpy/test_surface.py).
    let dir = fmu_dir();
    let m = models(&dir);
    let tmp = tempfile::tempdir().unwrap();
    let shape = anatomy::mesh::Shape {
        head_semi_axes: nalgebra::Vector3::new(anatomy::neck::HEAD_BREADTH / 2.0, 0.120, 0.100),
        ..anatomy::mesh::Shape::default()
    };
    let own = anatomy::surface::joined(&anatomy::mesh::HeadNeckMesh::generate(shape, 64));
    std::fs::write(
        tmp.path().join("own.ply"),
        anatomy::surface::write_ply(&own),
    )
    .unwrap();
    let s = master::scenario::parse(
        "name,seed,trials,iterations,rois,surface,f_max_N\nown_surface,1,2,5,body+skull,own.ply,1000\n",
        tmp.path().join("inline.csv"),
    )
    .unwrap()
    .remove(0);
    assert!(s.surface.is_some());
    let (d, n) = compare(&dir, &m, &s, &[0, 1]);
    eprintln!("{}: worst {d:?} over {n} completed trials", s.name);
    check(d);
    assert!(n > 0, "no trial completed in both: nothing was compared");
}
