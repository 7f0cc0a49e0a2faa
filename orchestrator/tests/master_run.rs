//! The master algorithm on a stand-in system (real Couch and XRay FMUs, stand-in Anatomy,
//! Membrane and Controller FMUs from master_support/standin.c): the algebraic loop, thread
//! independence, result files, provenance and the refusal of bad input.

mod master_support;

use std::path::{Path, PathBuf};
use std::process::Command;

use master::algorithm::{draw_body_offsets, run_scenario, LoopSettings, Plan};
use master::execution::SystemModel;

use master_support::*;

const SMOKE: &str = "name,seed,trials,iterations,rois\nsa,1,5,3,body+skull\nsb,2,6,4,skull\n";

fn setup() -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let ssd = standin_system(dir.path());
    let sc = write_scenarios(dir.path(), SMOKE);
    (dir, ssd, sc)
}

fn cradle() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cradle"))
}

fn run_cli(ssd: &Path, sc: &Path, out: &Path, threads: usize) -> std::process::Output {
    cradle()
        .args(["run", "--threads", &threads.to_string(), "--no-plots"])
        .arg("--system")
        .arg(ssd)
        .arg("--scenarios")
        .arg(sc)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn loop_converges_to_the_equilibrium_of_the_stand_in() {
    // The stand-in anatomy solves its equilibrium with each membrane linearised at the
    // compression it was evaluated at; the master iterates to 1e-12 m. Independent check:
    // at the converged compressions, the membranes' cubic force law (standin.c: F = k0 y +
    // k3 y^3, y = x + 0.01 u) balances the neck spring KN d on each axis (Newton on the
    // exact equilibrium), i.e. the anatomy's reported residual is ~0 and the loop took more
    // than one try (the force law is nonlinear) but few (Newton converges quadratically).
    let (_d, ssd, sc) = setup();
    let scenarios = master::scenario::load(&sc).unwrap();
    let mut model = SystemModel::load(&ssd, &[]).unwrap();
    let mut plan = Plan::new(&mut model, LoopSettings::default()).unwrap();
    assert_eq!(
        plan.loop_members.len(),
        8,
        "the eight membranes form the loop with the anatomy"
    );
    let s = &scenarios[0];
    plan.check_bindings(&model, s).unwrap();
    let trials = run_scenario(&model, &plan, s, 1, &|| {}).unwrap();
    assert_eq!(trials.len(), 5);
    let mut max_loop = 0;
    for t in &trials {
        assert!(t.ok(), "{:?}", t.outcome);
        assert_eq!(t.iterations.len(), 3);
        for it in &t.iterations {
            assert!(
                it.loop_iterations >= 2,
                "a nonlinear loop needs more than one try"
            );
            max_loop = max_loop.max(it.loop_iterations);
            // Equilibrium of the exact (not linearised) system, per axis (standin.c: neck
            // stiffness KN = 2000, membrane i on axis AXIS[i] with sign SIGN[i]): the neck
            // deflection d = skull - body must satisfy KN d_a = sum_i SIGN_i F_i with the
            // forces the membranes report at the converged compressions.
            let kn = 2000.0;
            let axis = [3usize, 3, 4, 4, 0, 0, 2, 2];
            let sign = [1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0];
            let body = it
                .rois
                .iter()
                .find(|r| r.roi == master::scenario::Roi::Body)
                .unwrap();
            let skull = it
                .rois
                .iter()
                .find(|r| r.roi == master::scenario::Roi::Skull)
                .unwrap();
            for a in 0..6 {
                let d = skull.truth[a] - body.truth[a];
                let push: f64 = (0..8)
                    .filter(|&i| axis[i] == a)
                    .map(|i| sign[i] * it.forces[i])
                    .sum();
                assert!(
                    (kn * d - push).abs() < 1e-6,
                    "axis {a}: KN d = {} but forces give {push}",
                    kn * d
                );
            }
            assert!(
                it.forces.iter().any(|f| f.abs() > 1.0),
                "the membranes do push"
            );
        }
    }
    println!("max loop tries per step: {max_loop}");
    assert!(
        max_loop <= 10,
        "Newton-like convergence expected, got {max_loop} tries"
    );
}

#[test]
fn fixation_moment_is_held_by_the_membranes_at_the_aligned_inputs() {
    // Table 7-4 on the stand-in: after the corrections the master applies the controller's
    // last command, then sets +M and -M (0.64 N m lateral bending, about z) on the anatomy
    // with the couch and the pistons held. Independent check of the loaded equilibrium, from
    // standin.c's exact (not linearised) physics: on the loaded axis KN d = sum_i SIGN_i
    // F_i + M with d = skull - body and the membrane forces at the converged compressions;
    // the other axes do not move (the stand-in's axes are uncoupled); the two senses give
    // opposite changes of nearly equal size (the membranes' cubic law makes them differ at
    // second order).
    let (d, ssd, _) = setup();
    let sc = write_scenarios(
        d.path(),
        "name,seed,trials,iterations,rois,fixation_moment,fixation_moment_Nm\nfx,3,3,2,body+skull,lateral_bending,0.64\n",
    );
    let scenarios = master::scenario::load(&sc).unwrap();
    let s = &scenarios[0];
    let mut model = SystemModel::load(&ssd, &[]).unwrap();
    let mut plan = Plan::new(&mut model, LoopSettings::default()).unwrap();
    plan.check_bindings(&model, s).unwrap();
    let trials = master::algorithm::run_scenario_with_extras(&model, &plan, s, 1, &|| {}).unwrap();
    let (kn, axis, sign) = (
        2000.0,
        [3usize, 3, 4, 4, 0, 0, 2, 2],
        [1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0],
    );
    for (t, e) in &trials {
        assert!(t.ok(), "{:?}", t.outcome);
        assert_eq!(t.iterations.len(), 2);
        assert_eq!(e.fixation.len(), 2, "one record per sense");
        for f in &e.fixation {
            assert_eq!(f.vector, [0.0, 0.0, f64::from(f.sense) * 0.64]);
            let dfl = f.skull_loaded[2] - f.body[2];
            let push: f64 = (0..8)
                .filter(|&i| axis[i] == 2)
                .map(|i| sign[i] * f.forces[i])
                .sum();
            assert!(
                (kn * dfl - push - f.vector[2]).abs() < 1e-6,
                "KN d = {} but forces + moment give {}",
                kn * dfl,
                push + f.vector[2]
            );
            let ch = f.change();
            assert!(
                ch[2] * f64::from(f.sense) > 0.0,
                "the head turns with the moment"
            );
            for a in [0, 1, 3, 4, 5] {
                assert!(ch[a].abs() < 1e-12, "axis {a} moved by {}", ch[a]);
            }
            assert_eq!(f.rotation_1d(), ch[2].abs());
        }
        let (p, m) = (e.fixation[0].change()[2], e.fixation[1].change()[2]);
        assert!((p + m).abs() < 0.05 * p.abs(), "+M {p}, -M {m}");
    }
    // fixation.csv has the two rows per trial and the summary its RMS.
    let out = d.path().join("out");
    let r = run_cli(&ssd, &sc, &out, 1);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let text = std::fs::read_to_string(out.join("fx/fixation.csv")).unwrap();
    assert_eq!(
        text.lines().filter(|l| !l.starts_with('#')).count(),
        1 + 3 * 2
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("fx/run.json")).unwrap()).unwrap();
    let recs: Vec<f64> = trials
        .iter()
        .map(|(_, e)| {
            e.fixation
                .iter()
                .map(|f| f.rotation_1d().to_degrees())
                .fold(0.0, f64::max)
        })
        .collect();
    let rms = (recs.iter().map(|x| x * x).sum::<f64>() / recs.len() as f64).sqrt();
    assert_eq!(
        json["fixation"]["rotation_1d_rms_deg"].as_f64().unwrap(),
        rms
    );
}

#[test]
fn trials_csv_is_identical_with_one_and_two_threads() {
    // Trials are collected by index and seeded by trial index only.
    let (d, ssd, sc) = setup();
    let out1 = d.path().join("out1");
    let out2 = d.path().join("out2");
    let a = run_cli(&ssd, &sc, &out1, 1);
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    let b = run_cli(&ssd, &sc, &out2, 2);
    assert!(b.status.success(), "{}", String::from_utf8_lossy(&b.stderr));
    for name in ["sa", "sb"] {
        for f in ["trials.csv", "summary.csv"] {
            let x = std::fs::read(out1.join(name).join(f)).unwrap();
            let y = std::fs::read(out2.join(name).join(f)).unwrap();
            assert!(x == y, "{name}/{f} differs between 1 and 2 threads");
        }
    }
}

#[test]
fn results_record_provenance_and_every_trial() {
    let (d, ssd, sc) = setup();
    let out = d.path().join("out");
    let r = run_cli(&ssd, &sc, &out, 2);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(
        stdout.contains("sa (5 trials)") && stdout.contains("sb (6 trials)"),
        "{stdout}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sa/run.json")).unwrap()).unwrap();
    assert_eq!(json["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(json["scenario_row"]["trials"], "5");
    let fmus = json["fmus"].as_array().unwrap();
    assert_eq!(fmus.len(), 12);
    // SHA-256 of the couch FMU, computed here independently with sha2 on the file.
    use sha2::Digest;
    let couch = std::fs::read(d.path().join("Couch.fmu")).unwrap();
    let hex: String = sha2::Sha256::digest(&couch)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    let c = fmus.iter().find(|f| f["component"] == "couch").unwrap();
    assert_eq!(c["sha256"], hex.as_str());
    assert!(c["guid"].as_str().unwrap().len() > 4);
    // trials.csv: 5 trials x 3 iterations x 2 ROIs rows; sb: 6 x 4 x 1.
    let rows = |p: &Path| {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#'))
            .count()
            - 1
    };
    assert_eq!(rows(&out.join("sa/trials.csv")), 5 * 3 * 2);
    assert_eq!(rows(&out.join("sb/trials.csv")), 6 * 4);
    assert_eq!(rows(&out.join("sa/summary.csv")), 3);
    let text = std::fs::read_to_string(out.join("sa/trials.csv")).unwrap();
    assert!(text.starts_with("# cradle "));
    assert!(text.contains("# fmu couch: ") && text.contains(&hex));
    // The body offset in trials.csv is the one drawn from the trial seed (Eq. 7-39).
    let s = &master::scenario::load(&sc).unwrap()[0];
    let off = draw_body_offsets(s.trial_seed(0), &s.body_offset_sd, 1)[0];
    let first = text.lines().find(|l| l.starts_with("0,")).unwrap();
    let cells: Vec<&str> = first.split(',').collect();
    let rz_deg: f64 = cells[8].parse().unwrap();
    assert_eq!(rz_deg, off[2].to_degrees());
    // Nothing staged is left behind: the two scenario folders and the results page.
    let mut left: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(left, ["index.html", "sa", "sb"]);
}

fn assert_one_line_error(out: &std::process::Output, needle: &str) {
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "one line expected: {err}"
    );
    assert!(err.contains(needle), "`{needle}` not in: {err}");
}

#[test]
fn bad_input_gives_one_line_and_no_results() {
    let (d, ssd, sc) = setup();
    let out = d.path().join("out");
    // A connection to a variable the FMU does not have.
    let bad = d.path().join("bad_var.ssd");
    std::fs::write(
        &bad,
        standin_ssd(&[("anatomy.skull_rx", "xray.no_such_input")]),
    )
    .unwrap();
    assert_one_line_error(&run_cli(&bad, &sc, &out, 1), "no_such_input");
    // A unit mismatch (rad -> m).
    let bad = d.path().join("bad_unit.ssd");
    std::fs::write(
        &bad,
        standin_ssd(&[("anatomy.skull_rx", "xray.true_c2_tx")]),
    )
    .unwrap();
    let o = run_cli(&bad, &sc, &out, 1);
    assert_one_line_error(&o, "xray.true_c2_tx");
    // A missing FMU file.
    std::fs::rename(d.path().join("XRay.fmu"), d.path().join("XRay.moved")).unwrap();
    assert_one_line_error(&run_cli(&ssd, &sc, &out, 1), "XRay.fmu");
    std::fs::rename(d.path().join("XRay.moved"), d.path().join("XRay.fmu")).unwrap();
    // An unknown scenario column.
    let bad_sc = d.path().join("bad.csv");
    std::fs::write(&bad_sc, "name,seed,colour\nx,1,red\n").unwrap();
    assert_one_line_error(&run_cli(&ssd, &bad_sc, &out, 1), "colour");
    // An unknown --only name.
    let o = cradle()
        .args(["run", "--only", "nope", "--no-plots"])
        .arg("--system")
        .arg(&ssd)
        .arg("--scenarios")
        .arg(&sc)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_one_line_error(&o, "nope");
    assert!(
        !out.exists() || std::fs::read_dir(&out).unwrap().next().is_none(),
        "no partial results"
    );
}

/// Writes the stand-in system into $CRADLE_STANDIN_DIR, for tests/fmpy/test_master.py (which
/// runs it through the FMPy master and through `cradle run`). Ignored in normal runs.
#[test]
#[ignore]
fn export_standin_system() {
    let dir =
        PathBuf::from(std::env::var_os("CRADLE_STANDIN_DIR").expect("set CRADLE_STANDIN_DIR"));
    std::fs::create_dir_all(&dir).unwrap();
    let ssd = standin_system(&dir);
    println!("{}", ssd.display());
}
