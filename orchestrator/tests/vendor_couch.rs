//! A vendor's couch dropped into the real cradle system (fmus/couch/README.md is the contract):
//! `tests/cfmu/vendor_couch.c`, written in C independently of our Rust couch, with only the
//! required variables (no `saturated`, no `seed`, no execution error, parameters of its own
//! names) and `canBeInstantiatedOnlyOncePerProcess="true"` backed by process-wide state (a
//! second live instance is refused). Built here with the system C compiler; no binary is
//! committed. Needs the real FMUs (`make fmus`, or $CRADLE_FMU_DIR).

mod master_support;

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use master::execution::{LoadError, SystemModel};
use master_support::{data_rows, real_system, result_files, run_cradle};

fn cfmu() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/cfmu")
}

/// Compiles and zips the vendor couch into `dir/VendorCouch.fmu`.
fn vendor_couch(dir: &Path) -> PathBuf {
    vendor_couch_with(dir, "VendorCouch.fmu", |xml| xml)
}

/// [`vendor_couch`] into `dir/name`, its model description passed through `edit`.
fn vendor_couch_with(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    build_couch(dir, name, &[], edit)
}

/// [`vendor_couch_with`], compiled with the C compiler flags `flags` (e.g. `-DHOSTILE`).
fn build_couch(dir: &Path, name: &str, flags: &[&str], edit: impl Fn(String) -> String) -> PathBuf {
    let so = dir.join(format!("{name}.so"));
    let status = Command::new("cc")
        .args(["-shared", "-fPIC", "-O1", "-Wall", "-Werror"])
        .args(flags)
        .arg("-o")
        .arg(&so)
        .arg(cfmu().join("vendor_couch.c"))
        .arg("-lm")
        .status()
        .expect("the system C compiler `cc` is needed for this test");
    assert!(status.success(), "cc failed on tests/cfmu/vendor_couch.c");
    let fmu = dir.join(name);
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&fmu).unwrap());
    let opts = zip::write::SimpleFileOptions::default();
    zip.start_file("modelDescription.xml", opts).unwrap();
    let xml = std::fs::read_to_string(cfmu().join("vendor_couch.xml")).unwrap();
    zip.write_all(edit(xml).as_bytes()).unwrap();
    zip.start_file("binaries/linux64/vendor_couch.so", opts)
        .unwrap();
    zip.write_all(&std::fs::read(&so).unwrap()).unwrap();
    zip.finish().unwrap();
    fmu
}

#[test]
fn a_vendor_couch_drops_in_and_matches_ours_without_execution_error() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = vendor_couch(dir.path());
    let ssd = real_system(dir.path());
    // The same patients twice: through the vendor's couch, and through ours with its
    // execution error off (couch_error = false sets sigma_* = 0; the vendor's has none).
    // A 4 deg SD yaw offset takes some commands past the 3 deg travel of both couches, so
    // their limits are exercised too. Two independent implementations of the contract's
    // "achieved = clamp(command)" must give the same bits in every result.
    let table = format!(
        "name,seed,trials,iterations,rois,couch,couch_error,offset_sd_rz_deg\n\
         vendor,7,6,3,body+skull,{},false,4\n\
         ours,7,6,3,body+skull,default,false,4\n",
        fmu.display()
    );
    let sc = dir.path().join("scenarios.csv");
    std::fs::write(&sc, table).unwrap();
    let out = dir.path().join("out");
    let r = run_cradle(&ssd, &sc, &out, 2);
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{stderr}");
    for f in ["trials.csv", "summary.csv"] {
        let (v, o) = (
            data_rows(&out.join("vendor").join(f)),
            data_rows(&out.join("ours").join(f)),
        );
        assert!(v.len() > 1, "{f} has data");
        assert!(v == o, "{f}: the vendor's couch and ours differ");
    }
    // The limits were reached: some true yaw offsets are beyond the couch's 3 deg.
    let header: Vec<String> = data_rows(&out.join("vendor/trials.csv"))[0]
        .split(',')
        .map(str::to_string)
        .collect();
    let col = header.iter().position(|h| h == "offset_rz_deg").unwrap();
    let beyond = data_rows(&out.join("vendor/trials.csv"))[1..]
        .iter()
        .filter(|l| l.split(',').nth(col).unwrap().parse::<f64>().unwrap().abs() > 3.0)
        .count();
    assert!(beyond > 0, "no trial needs more than the couch's travel");
    // The vendor's FMU can be instantiated only once per process: one worker ran it, and the
    // user is told; ours ran on the two asked for.
    assert!(
        stderr.contains(
            "scenario `vendor`: component `couch` can be instantiated only once per process"
        ),
        "{stderr}"
    );
    assert!(
        stderr.contains("has no `seed`, `sigma_rotation`, `sigma_translation`; not set"),
        "the skipped optional binding is reported: {stderr}"
    );
    let json = |name: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(out.join(name).join("run.json")).unwrap())
            .unwrap()
    };
    assert_eq!(json("vendor")["workers"], 1);
    assert_eq!(json("vendor")["once_per_process"][0], "couch");
    assert_eq!(json("ours")["workers"], 2);
    let skipped = json("vendor")["optional_bindings_skipped"].clone();
    for v in [
        "couch.seed",
        "couch.sigma_rotation",
        "couch.sigma_translation",
    ] {
        assert!(
            skipped.as_array().unwrap().iter().any(|s| s == v),
            "{v} not in {skipped}"
        );
    }
}

#[test]
fn a_once_per_process_fmu_cannot_serve_two_components() {
    // A worker instantiates every component at once, so one such FMU behind two components
    // cannot run in one process: refused at load, naming both.
    let dir = tempfile::tempdir().unwrap();
    let fmu = vendor_couch(dir.path());
    let ssd = real_system(dir.path());
    let sources = [
        ("couch".to_string(), fmu.clone()),
        ("membrane_3".to_string(), fmu.clone()),
    ];
    match SystemModel::load(&ssd, &sources) {
        Err(e @ LoadError::Unsupported { .. }) => {
            let m = e.to_string();
            assert!(
                m.starts_with("component `membrane_3`: its FMU ")
                    && m.contains("canBeInstantiatedOnlyOncePerProcess")
                    && m.contains("component `couch` uses the same FMU"),
                "{m}"
            );
        }
        Err(e) => panic!("expected the once-per-process refusal, got: {e}"),
        Ok(_) => panic!("a once-per-process FMU behind two components was accepted"),
    }
    // Behind one component it loads, and the master runs one worker whatever is asked.
    let model = SystemModel::load(&ssd, &sources[..1]).unwrap();
    assert_eq!(model.once_per_process(), vec!["couch"]);
    assert_eq!(model.workers(8, 100), 1);
    let ours = SystemModel::load(&ssd, &[]).unwrap();
    assert!(ours.once_per_process().is_empty());
    assert_eq!(ours.workers(8, 100), 8);
}

#[test]
fn a_once_per_process_couch_runs_in_parallel_as_shards_in_separate_processes() {
    // One process holds one instance; two shard processes at once run it on two cores, and
    // their merge is the one-worker run, byte for byte.
    let dir = tempfile::tempdir().unwrap();
    let fmu = vendor_couch(dir.path());
    let ssd = real_system(dir.path());
    let sc = dir.path().join("scenarios.csv");
    std::fs::write(
        &sc,
        format!(
            "name,seed,trials,iterations,rois,couch\nv,3,6,3,body+skull,{}\n",
            fmu.display()
        ),
    )
    .unwrap();
    let shard = |k: u32| {
        Command::new(env!("CARGO_BIN_EXE_cradle"))
            .args(["run", "--no-fmu-cache", "--threads", "1"])
            .arg("--shard")
            .arg(format!("{k}/2"))
            .arg("--system")
            .arg(&ssd)
            .arg("--scenarios")
            .arg(&sc)
            .arg("--out")
            .arg(dir.path().join(format!("s{k}")))
            .spawn()
            .unwrap()
    };
    let (mut a, mut b) = (shard(1), shard(2));
    assert!(a.wait().unwrap().success() && b.wait().unwrap().success());
    let merged = dir.path().join("merged");
    let m = Command::new(env!("CARGO_BIN_EXE_cradle"))
        .arg("merge")
        .arg(dir.path().join("s1"))
        .arg(dir.path().join("s2"))
        .args(["--no-plots", "--out"])
        .arg(&merged)
        .output()
        .unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    let one = dir.path().join("one");
    let r = run_cradle(&ssd, &sc, &one, 2);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    for f in ["trials.csv", "summary.csv"] {
        let x = std::fs::read(one.join("v").join(f)).unwrap();
        let y = std::fs::read(merged.join("v").join(f)).unwrap();
        assert!(
            x == y,
            "{f}: the merged shards differ from the one-worker run"
        );
    }
}

#[test]
fn cradle_check_reports_a_vendor_couch_before_any_trial_runs() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = vendor_couch(dir.path());
    // The binary refuses this one at fmi2Instantiate: its description's GUID is not the
    // binary's (only instantiating finds that).
    let wrong = vendor_couch_with(dir.path(), "WrongGuid.fmu", |xml| {
        xml.replace(
            "{5e0d7c1a-93b2-4c61-a0f4-7d2c8b1e4a55}",
            "{00000000-0000-0000-0000-000000000001}",
        )
    });
    let ssd = real_system(dir.path());
    let sc = dir.path().join("scenarios.csv");
    std::fs::write(
        &sc,
        format!(
            "name,seed,trials,iterations,rois,couch\nv,3,6,3,body+skull,{}\nw,3,6,3,body+skull,{}\n",
            fmu.display(),
            wrong.display()
        ),
    )
    .unwrap();
    let check = |only: &str| {
        Command::new(env!("CARGO_BIN_EXE_cradle"))
            .args(["check", "--no-fmu-cache", "--threads", "2", "--only", only])
            .arg("--system")
            .arg(&ssd)
            .arg("--scenarios")
            .arg(&sc)
            .output()
            .unwrap()
    };
    let ok = check("v");
    let stdout = String::from_utf8_lossy(&ok.stdout);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(
        stdout.contains("VendorCouch (")
            && stdout.contains("canBeInstantiatedOnlyOncePerProcess: one worker per process")
            && stdout.contains("scenario `v`: 6 trials on 1 worker; bindings OK; not set (the FMUs lack them): couch.seed"),
        "{stdout}"
    );
    let bad = check("w");
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success(), "the wrong GUID passed the check");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("error: scenario `w`: ") && stderr.contains("GUID mismatch"),
        "{stderr}"
    );
}

/// The hostile build of the vendor couch (`-DHOSTILE`, see tests/cfmu/vendor_couch.c): an
/// Integer parameter `seed` (value reference 14) that cradle binds to each trial's couch seed,
/// and a fault in the fmi2DoStep of the trial whose seed is $CFMU_FAULT_SEED.
fn hostile_couch(dir: &Path) -> PathBuf {
    build_couch(dir, "HostileCouch.fmu", &["-DHOSTILE"], |xml| {
        let seed = "    <!-- 15 --><ScalarVariable name=\"seed\" valueReference=\"14\" \
                    causality=\"parameter\" variability=\"fixed\" initial=\"exact\" \
                    description=\"the trial's couch seed; the fault's trigger\">\n      \
                    <Integer start=\"0\"/>\n    </ScalarVariable>\n  </ModelVariables>";
        let edited = xml.replace("  </ModelVariables>", seed);
        assert_ne!(edited, xml, "vendor_couch.xml has </ModelVariables>");
        edited
    })
}

/// A run of scenario `h` (seed 7, 10 trials of 3 iterations, on the hostile couch of
/// [`hostile_couch`]) into `dir/out`, one thread, with `args`; with `fault`, the couch fails
/// so in trial 2. Its output and the scenario's result folder.
struct Hostile {
    dir: PathBuf,
    ssd: PathBuf,
    sc: PathBuf,
}

impl Hostile {
    fn new(dir: &Path) -> Hostile {
        let fmu = hostile_couch(dir);
        let ssd = real_system(dir);
        let sc = dir.join("scenarios.csv");
        std::fs::write(
            &sc,
            format!(
                "name,seed,trials,iterations,rois,couch\nh,7,10,3,body+skull,{}\n",
                fmu.display()
            ),
        )
        .unwrap();
        Hostile {
            dir: dir.to_path_buf(),
            ssd,
            sc,
        }
    }

    fn run(
        &self,
        out: &str,
        args: &[&str],
        fault: Option<&str>,
    ) -> (std::process::Output, PathBuf) {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_cradle"));
        cmd.args(["run", "--no-plots", "--no-fmu-cache", "--threads", "1"])
            .args(["--max-failed-share", "0.5"])
            .args(args)
            .arg("--system")
            .arg(&self.ssd)
            .arg("--scenarios")
            .arg(&self.sc)
            .arg("--out")
            .arg(self.dir.join(out));
        // The couch seed of trial 2 (scenario seed 7), as cradle derives it
        // (orchestrator/master/src/algorithm/: component_seed, COUCH_SALT).
        let seed = master::algorithm::component_seed(
            master::scenario::trial_seed(7, 2),
            master::algorithm::COUCH_SALT,
        );
        match fault {
            Some(how) => cmd
                .env("CFMU_FAULT", how)
                .env("CFMU_FAULT_SEED", seed.to_string()),
            None => cmd.env_remove("CFMU_FAULT"),
        };
        (cmd.output().unwrap(), self.dir.join(out).join("h"))
    }

    /// A run that must succeed: its result folder and stderr.
    fn ok(&self, out: &str, args: &[&str], fault: Option<&str>) -> (PathBuf, String) {
        let (r, folder) = self.run(out, args, fault);
        let stderr = String::from_utf8_lossy(&r.stderr).into_owned();
        assert!(r.status.success(), "{out}: {stderr}");
        (folder, stderr)
    }
}

/// The rows of `trial` in trials.csv (one per fraction, iteration and ROI; a failed trial
/// has one row; the trial is the first column).
fn rows_of(rows: &[String], trial: u32) -> Vec<String> {
    rows[1..]
        .iter()
        .filter(|r| r.split(',').next() == Some(trial.to_string().as_str()))
        .cloned()
        .collect()
}

/// Trial 2 of `got` is one row, failed with `cause`; every other trial's rows are `want`'s.
fn only_trial_2_lost(got: &[String], want: &[String], cause: &str, what: &str) {
    assert_eq!(got[0], want[0], "{what}: the header");
    for trial in 0..10 {
        if trial == 2 {
            let lost = rows_of(got, 2);
            assert!(
                lost.len() == 1 && lost[0].contains(cause),
                "{what}: trial 2 is one row, failed with `{cause}`: {lost:?}"
            );
        } else {
            assert!(
                rows_of(got, trial) == rows_of(want, trial),
                "{what}: trial {trial} differs from the run without a fault"
            );
        }
    }
}

#[test]
fn an_isolated_run_loses_only_the_trial_whose_worker_an_fmu_kills() {
    // `cradle run --isolate`: each trial runs in a worker process. The hostile couch kills
    // its process (a segfault, abort(), exit(3), an endless loop) in one chosen trial; that
    // trial is recorded as failed with the cause, every other trial is the in-process run's,
    // byte for byte, and without a fault the isolated run is the in-process run.
    let dir = tempfile::tempdir().unwrap();
    let h = Hostile::new(dir.path());
    let isolate = ["--isolate", "--processes", "2"];
    let (plain, _) = h.ok("in-process", &[], None);
    let (isolated, _) = h.ok("isolated", &isolate, None);
    assert!(
        result_files(&plain) == result_files(&isolated),
        "without a fault the isolated run differs from the in-process run"
    );
    let rows = data_rows(&plain.join("trials.csv"));
    for (how, cause, extra) in [
        ("segv", "was killed by signal 11 (SIGSEGV)", &[][..]),
        ("abort", "was killed by signal 6 (SIGABRT)", &[][..]),
        ("exit", "exited (exit status 3)", &[][..]),
        (
            "loop",
            "ran past --trial-timeout (3 s) and was killed",
            &["--trial-timeout", "3"][..],
        ),
    ] {
        let args: Vec<&str> = isolate.iter().chain(extra).copied().collect();
        let (faulted, stderr) = h.ok(how, &args, Some(how));
        assert!(
            stderr.contains(&format!(
                "scenario `h`, trial 2: the worker process {cause}"
            )),
            "{how}: {stderr}"
        );
        let got = data_rows(&faulted.join("trials.csv"));
        // The cause names the call the worker was in, from its breadcrumb (the hostile
        // couch fails inside fmi2DoStep).
        let cause = format!(
            "\"failed: the worker process {cause} (its last FMI call: fmi2DoStep of component `couch`)"
        );
        only_trial_2_lost(&got, &rows, &cause, how);
    }
}

#[test]
fn after_fmi2_fatal_the_fmu_is_never_called_again_and_the_process_is_replaced() {
    // Issue #17, item 6. The hostile couch returns fmi2Fatal from fmi2DoStep in trial 2 and
    // aborts the process if any of its functions is called after that (FMI 2.0 section
    // 2.1.3: no further call, not even fmi2FreeInstance). In one process the run stops with
    // exit status 75 and one line (trials 0-2 journaled, nothing written); `--resume`
    // continues in a new process. With --isolate the supervisor replaces the worker and the
    // run goes on by itself. Either way trial 2 is failed with fmi2Fatal and the other trials
    // are those of the run without a fault.
    let dir = tempfile::tempdir().unwrap();
    let h = Hostile::new(dir.path());
    let (plain, _) = h.ok("in-process", &[], None);
    let rows = data_rows(&plain.join("trials.csv"));
    let (r, folder) = h.run("fatal", &[], Some("fatal"));
    let stderr = String::from_utf8_lossy(&r.stderr).into_owned();
    assert_eq!(r.status.code(), Some(75), "{stderr}");
    assert!(!stderr.contains("called after fmi2Fatal"), "{stderr}");
    let last = stderr.lines().last().unwrap_or("");
    assert!(
        last.starts_with("error: ")
            && last.contains("fmi2DoStep of instance 'couch' returned fmi2Fatal in trial 2")
            && last.contains("cradle run --resume"),
        "one line naming the call, the trial and how to go on: {stderr}"
    );
    assert!(!folder.exists(), "nothing written");
    let (resumed, stderr) = h.ok("fatal", &["--resume"], Some("fatal"));
    assert!(!stderr.contains("called after fmi2Fatal"), "{stderr}");
    let got = data_rows(&resumed.join("trials.csv"));
    only_trial_2_lost(&got, &rows, "fmi2Fatal", "in-process, resumed");
    let (isolated, stderr) = h.ok(
        "fatal-isolated",
        &["--isolate", "--processes", "2"],
        Some("fatal"),
    );
    assert!(!stderr.contains("called after fmi2Fatal"), "{stderr}");
    assert!(stderr.contains("worker replaced"), "{stderr}");
    let got = data_rows(&isolated.join("trials.csv"));
    only_trial_2_lost(&got, &rows, "fmi2Fatal", "isolated");
}
