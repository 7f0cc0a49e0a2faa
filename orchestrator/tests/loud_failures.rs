//! Loud failures (5 and the smaller ones): a run whose trials all fail,
//! or more than `--max-failed-share` of them, exits with status 1 after writing its results; a
//! header-only table, scenario names `.`, `..` or hidden, and `--loop-max-iterations 0` are
//! one-line errors with nothing written; a relative `--fmu-cache` folder gives the FMUs a
//! valid resource URI (not the URI's host: with that, Controller.fmu would refuse every
//! trial while `cradle run` exited 0).
//!
//! The stand-in system of `master_support` (real Couch and XRay FMUs, C stand-ins for the
//! rest) for the exit status; the packed FMUs (`$CRADLE_FMU_DIR`, else `target/fmus`) for the
//! cache folder, since only the real Controller reads its resources.

mod master_support;

use std::path::Path;
use std::process::{Command, Output};

use master_support::*;

const TWO: &str = "name,seed,trials,iterations,rois\nsa,1,5,3,body+skull\nsb,2,4,2,body+skull\n";

fn cradle() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cradle"))
}

fn run(ssd: &Path, sc: &Path, out: &Path, extra: &[&str]) -> Output {
    cradle()
        .args(["run", "--threads", "2", "--no-plots"])
        .arg("--system")
        .arg(ssd)
        .arg("--scenarios")
        .arg(sc)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn assert_one_line_error(o: &Output, needle: &str) {
    assert!(!o.status.success(), "{}", stderr(o));
    let err = stderr(o);
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "one line expected: {err}"
    );
    assert!(err.contains(needle), "`{needle}` not in: {err}");
}

#[test]
fn a_run_whose_trials_all_fail_exits_1_after_writing_its_results() {
    // One try per step cannot meet the loop's stop rule (it needs the change of a try within
    // the tolerance, and the first try moves the compressions by millimetres): every trial of
    // both scenarios fails in the loop.
    let dir = tempfile::tempdir().unwrap();
    let ssd = standin_system(dir.path());
    let sc = write_scenarios(dir.path(), TWO);
    let out = dir.path().join("out");
    let o = run(&ssd, &sc, &out, &["--loop-max-iterations", "1"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    let last = err.trim_end().lines().last().unwrap_or("");
    assert!(
        last.contains("too many failed trials")
            && last.contains("`sa` 5 of 5 trials (100 %)")
            && last.contains("`sb` 4 of 4 trials (100 %)"),
        "{err}"
    );
    // Nothing is lost: both scenarios' files are written, their trials marked failed.
    for s in ["sa", "sb"] {
        let trials = std::fs::read_to_string(out.join(s).join("trials.csv")).unwrap();
        assert!(trials.contains("failed: "), "{s}: {trials}");
        assert!(out.join(s).join("run.json").is_file());
    }
    // The same in two worker processes: the same status, and no worker journal left behind
    // (the results are complete; a later run there would take it for an interrupted one).
    let two = dir.path().join("two");
    let o = run(
        &ssd,
        &sc,
        &two,
        &["--loop-max-iterations", "1", "--processes", "2"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(two.join("sa/trials.csv").is_file());
    assert!(!two.join(".cradle-journal").exists());
    // The same run with every trial allowed to fail is still an error: all of them did.
    let o = run(
        &ssd,
        &sc,
        &dir.path().join("out2"),
        &["--loop-max-iterations", "1", "--max-failed-share", "1"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    // And the default loop: no trial fails, exit 0.
    let o = run(&ssd, &sc, &dir.path().join("out3"), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn bad_run_options_and_tables_are_one_line_errors_with_nothing_written() {
    let dir = tempfile::tempdir().unwrap();
    let ssd = standin_system(dir.path());
    let sc = write_scenarios(dir.path(), TWO);
    let out = dir.path().join("out");
    assert_one_line_error(
        &run(&ssd, &sc, &out, &["--loop-max-iterations", "0"]),
        "--loop-max-iterations must be at least 1",
    );
    for share in ["-0.1", "1.5", "NaN"] {
        assert_one_line_error(
            &run(&ssd, &sc, &out, &[&format!("--max-failed-share={share}")]),
            "--max-failed-share must be within 0..1",
        );
    }
    // A header and no row.
    let empty = dir.path().join("empty.csv");
    std::fs::write(&empty, "name,seed\n").unwrap();
    assert_one_line_error(
        &run(&ssd, &empty, &out, &[]),
        "empty.csv:2: the table has a header but no scenario row",
    );
    // Names that are not a plain folder.
    for name in [".", "..", ".hidden"] {
        let bad = dir.path().join("names.csv");
        std::fs::write(&bad, format!("name,seed\n{name},1\n")).unwrap();
        let o = run(&ssd, &bad, &out, &[]);
        assert_one_line_error(&o, "names.csv:2");
        assert!(
            stderr(&o).contains("must start with a letter or digit"),
            "{}",
            stderr(&o)
        );
    }
    assert!(
        !out.exists() || std::fs::read_dir(&out).unwrap().next().is_none(),
        "nothing written"
    );
}

#[test]
fn a_relative_fmu_cache_folder_runs_the_real_controller() {
    // The packed FMUs in a system of their own (sources relative to it), run from a working
    // directory in which the cache folder is given relatively. Controller.fmu reads its tables
    // through fmuResourceLocation: with the old URI (file://relcache/...) it refused every
    // trial.
    let fmus = real_fmu_dir();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for f in ["Couch", "XRay", "Anatomy", "Controller", "Membrane"] {
        let p = fmus.join(format!("{f}.fmu"));
        assert!(p.is_file(), "{} missing: run `make fmus`", p.display());
    }
    let dir = tempfile::tempdir().unwrap();
    let ssd = std::fs::read_to_string(root.join("scenarios/system.ssd"))
        .unwrap()
        .replace("../target/fmus/", &format!("{}/", fmus.display()));
    std::fs::write(dir.path().join("system.ssd"), ssd).unwrap();
    let o = cradle()
        .current_dir(dir.path())
        .args(["run", "--threads", "1", "--no-plots", "--trials", "1"])
        .args(["--only", "smoke_fc_ob", "--system", "system.ssd"])
        .arg("--scenarios")
        .arg(root.join("scenarios/smoke.csv"))
        .args(["--fmu-cache", "relcache", "--out", "out"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let trials = std::fs::read_to_string(dir.path().join("out/smoke_fc_ob/trials.csv")).unwrap();
    assert!(!trials.contains("failed"), "{trials}");
    assert!(
        dir.path().join("relcache").is_dir(),
        "the cache is where it was asked for"
    );
}

#[test]
fn resource_bounds_are_one_line_errors_before_any_work() {
    // Issue #17 item 9: `--trials 4294967295` reached 11 GB in 21 s and `simulate --stop-time
    // 1e9 --step 1e-9` 8.7 GB in 20 s. Both are refused before a trial or a step is taken.
    let dir = tempfile::tempdir().unwrap();
    let ssd = standin_system(dir.path());
    let sc = dir.path().join("two.csv");
    std::fs::write(&sc, TWO).unwrap();
    let out = dir.path().join("out");
    let o = run(&ssd, &sc, &out, &["--trials", "4294967295"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o)); // clap's usage error
    assert!(stderr(&o).contains("1..=1000000"), "{}", stderr(&o));
    assert!(!out.exists());
    let o = run(&ssd, &sc, &out, &["--trials", "1000001"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(!out.exists());

    // 1e18 rows on the couch FMU's grid: refused with the count, no row recorded.
    let fmu = real_fmu_dir().join("Couch.fmu");
    assert!(
        fmu.is_file(),
        "{} is missing: run `make fmus`",
        fmu.display()
    );
    let csv = dir.path().join("sim.csv");
    let o = cradle()
        .arg("simulate")
        .arg(&fmu)
        .args(["--stop-time", "1e9", "--step", "1e-9", "--output"])
        .arg(&csv)
        .output()
        .unwrap();
    assert_one_line_error(&o, "more than the limit of 1000000");
    assert!(!csv.exists());
    let o = cradle()
        .arg("simulate")
        .arg(&fmu)
        .args(["--stop-time", "inf", "--output"])
        .arg(&csv)
        .output()
        .unwrap();
    assert_one_line_error(&o, "the stop time must be a finite number, got inf");
    // At the limit it runs: 0 ..= 1 s in steps of 1e-6 s is 1000001 rows, one too many; 1e-5
    // gives 100001.
    let o = cradle()
        .arg("simulate")
        .arg(&fmu)
        .args(["--stop-time", "1", "--step", "1e-6", "--output"])
        .arg(&csv)
        .output()
        .unwrap();
    assert_one_line_error(&o, "record 1000001 output rows");
}

#[test]
fn an_input_no_connection_feeds_is_an_error_in_check_and_run() {
    // Issue #17, item 8: with the connection into couch.command_rx deleted from the .ssd, the
    // couch kept its start value (no rotation about LR, ever) and the results silently
    // differed. It must be a one-line error naming the component, its line and the input, in
    // `cradle check` and `cradle run`, with nothing written; binding the input's value in
    // the .ssd (as system.ssd does for xray.measure and controller.kill_switch) is accepted.
    let dir = tempfile::tempdir().unwrap();
    let ssd = real_system(dir.path());
    let text = std::fs::read_to_string(&ssd).unwrap();
    let line = text
        .lines()
        .find(|l| l.contains("endElement=\"couch\"") && l.contains("endConnector=\"command_rx\""))
        .expect("system.ssd connects couch.command_rx");
    let cut = dir.path().join("cut.ssd");
    std::fs::write(&cut, text.replace(&format!("{line}\n"), "")).unwrap();
    // The line of the couch's ssd:Component in the .ssd (counted in the file, 1-based).
    let couch_line = text
        .lines()
        .position(|l| l.contains("<ssd:Component name=\"couch\""))
        .unwrap()
        + 1;
    let needle = format!(
        "component `couch` (line {couch_line}): input `command_rx` is fed by no connection"
    );
    let sc = write_scenarios(
        dir.path(),
        "name,seed,trials,iterations,rois\nu,1,2,2,body+skull\n",
    );
    let check = cradle()
        .args(["check", "--system"])
        .arg(&cut)
        .arg("--scenarios")
        .arg(&sc)
        .output()
        .unwrap();
    assert_one_line_error(&check, &needle);
    let out = dir.path().join("out");
    let r = run(&cut, &sc, &out, &[]);
    assert_one_line_error(&r, &needle);
    assert!(!out.join("u").exists(), "nothing written");
    // Bound instead of connected: accepted, and the run goes.
    let bound = text.replace(&format!("{line}\n"), "");
    let at = bound.find("<ssd:Component name=\"couch\"").unwrap();
    let end = at + bound[at..].find("</ssd:Component>").unwrap();
    let bound = format!(
        "{}<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>\
         <ssv:ParameterSet version=\"1.0\" name=\"held\"><ssv:Parameters>\
         <ssv:Parameter name=\"command_rx\"><ssv:Real value=\"0\" unit=\"rad\"/></ssv:Parameter>\
         </ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>\
         </ssd:ParameterBindings>\n      {}",
        &bound[..end],
        &bound[end..]
    );
    let held = dir.path().join("held.ssd");
    std::fs::write(&held, bound).unwrap();
    let r = run(&held, &sc, &dir.path().join("held"), &[]);
    assert!(r.status.success(), "{}", stderr(&r));
}

#[test]
fn write_failures_say_cannot_write_and_name_the_path() {
    // Issue #17 (smaller): write failures were reported as "cannot read". Outputs under a
    // regular file cannot be created (ENOTDIR): the one-line error says "cannot write" and
    // names the path, for `cradle run --out` and `cradle simulate --output`.
    let dir = tempfile::tempdir().unwrap();
    let ssd = standin_system(dir.path());
    let sc = write_scenarios(dir.path(), TWO);
    let file = dir.path().join("a-file");
    std::fs::write(&file, "not a folder").unwrap();
    let out = file.join("out");
    let r = run(&ssd, &sc, &out, &[]);
    assert_one_line_error(&r, &format!("cannot write results in {}", out.display()));
    let csv = file.join("sim.csv");
    let r = cradle()
        .arg("simulate")
        .arg(dir.path().join("Couch.fmu"))
        .args(["--stop-time", "1", "--step", "0.5", "--output"])
        .arg(&csv)
        .output()
        .unwrap();
    assert_one_line_error(&r, &format!("cannot write '{}'", csv.display()));
    assert!(!stderr(&r).contains("cannot read"), "{}", stderr(&r));
}
