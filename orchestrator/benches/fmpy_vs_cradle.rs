//! The same scenario through the FMPy master (`tests/fmpy/master.py`, FMPy's FMU2Slave) and
//! through cradle, in one run (issue 6 benchmarks: the end-to-end ratio, goal >= 10x, bounded
//! by the FMUs' own compute that both share; the master's own overhead, i.e. the time outside
//! FMU code, goal >= 100x less than FMPy's).
//!
//! One run each, not criterion's repetitions: a run is seconds of Python. Measured:
//!
//! 1. end to end, one process each: `cradle run --threads 1 --no-plots` and `python master.py`
//!    (start-up, loading and unpacking the FMUs, every trial, writing trials.csv);
//! 2. the split: cradle in this process (load + instantiate + trials, one worker, with
//!    [`master::execution::Execution::enable_timing`] measuring every call into FMU code after
//!    instantiation) and master.py `--timing` (the same, measured around each ctypes call, so
//!    ctypes' argument conversion counts as FMU time: FMPy's overhead is a lower bound). The
//!    master's overhead is total minus FMU time.
//!
//! Both masters must produce the same trials.csv rows (checked by row count and status here;
//! value by value in tests/fmpy/test_master.py), i.e. do the same work.
//!
//! Inputs (environment): `CRADLE_MASTER_SYSTEM` (default `scenarios/system.ssd`, which needs
//! `make fmus`), `CRADLE_BENCH_SCENARIOS` (default `scenarios/smoke.csv`),
//! `CRADLE_BENCH_SCENARIO` (default `smoke_nofc_noob`), `CRADLE_BENCH_TRIALS` (default: the
//! row's), `CRADLE_PYTHON` (default `.venv/bin/python`, which needs `make venv`). Without
//! the Python or the system's FMUs it panics with a one-line reason: it never skips.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use fmi_import::{LoadOptions, Unpack};
use master::algorithm::{run_trial_with_extras, LoopSettings, Plan, Scratch};
use master::execution::{Execution, SystemModel};

fn env_path(var: &str, default: PathBuf) -> PathBuf {
    std::env::var_os(var).map(PathBuf::from).unwrap_or(default)
}

fn data_rows(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let mut r = csv::ReaderBuilder::new()
        .has_headers(true)
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    r.records()
        .map(|x| x.unwrap().iter().map(str::to_string).collect())
        .collect()
}

/// What [`cradle_split`] measured.
struct Split {
    total: Duration,
    /// Loading the system (unzip, dlopen, XML, SHA-256, wiring check): master time.
    load: Duration,
    /// fmi2Instantiate of every component: FMU code.
    instantiate: Duration,
    /// FMU code after instantiation.
    fmu: Duration,
    ok: usize,
}

/// cradle in this process, one worker.
fn cradle_split(
    ssd: &Path,
    table: &Path,
    name: &str,
    trials: Option<u32>,
    unpack: &Unpack,
) -> Split {
    let mut s = master::scenario::load(table)
        .unwrap()
        .into_iter()
        .find(|s| s.name == name)
        .unwrap_or_else(|| panic!("no scenario {name} in {}", table.display()));
    if let Some(n) = trials {
        s.trials = n;
    }
    let t0 = Instant::now();
    let options = LoadOptions {
        unpack: unpack.clone(),
        ..LoadOptions::default()
    };
    let mut model = SystemModel::load_with(ssd, &[], &options).unwrap();
    let mut plan = Plan::new(&mut model, LoopSettings::default()).unwrap();
    plan.check_bindings(&model, &s).unwrap();
    let load = t0.elapsed();
    let t1 = Instant::now();
    let mut ex = Execution::new(&model).unwrap();
    let mut instantiate = t1.elapsed();
    ex.enable_timing();
    let mut scratch = Scratch::default();
    let mut fmu = Duration::ZERO;
    let mut ok = 0;
    for trial in 0..s.trials {
        let (record, _) = run_trial_with_extras(&mut ex, &plan, &mut scratch, &s, trial);
        if record.ok() {
            ok += 1;
        } else {
            // As run_scenario: fmi2Reset of every instance, new instances if that fails.
            scratch.release(&mut ex, &plan);
            if !(0..model.components.len()).all(|c| ex.instance(c).reset().is_ok()) {
                fmu += ex.fmu_time();
                let t1 = Instant::now();
                ex = Execution::new(&model).unwrap();
                instantiate += t1.elapsed();
                ex.enable_timing();
            }
        }
    }
    scratch.release(&mut ex, &plan);
    fmu += ex.fmu_time();
    Split {
        total: t0.elapsed(),
        load,
        instantiate,
        fmu,
        ok,
    }
}

/// What the benchmark runs: the system, the table and its scenario, on both masters.
struct Bench {
    root: PathBuf,
    ssd: PathBuf,
    table: PathBuf,
    name: String,
    trials: Option<u32>,
    python: PathBuf,
    trial_args: Vec<String>,
    dir: tempfile::TempDir,
}

impl Bench {
    /// From the environment; fails, saying why in one line, without FMPy or the FMUs.
    fn from_env() -> Bench {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let ssd = env_path("CRADLE_MASTER_SYSTEM", root.join("scenarios/system.ssd"));
        let table = env_path("CRADLE_BENCH_SCENARIOS", root.join("scenarios/smoke.csv"));
        let name =
            std::env::var("CRADLE_BENCH_SCENARIO").unwrap_or_else(|_| "smoke_nofc_noob".into());
        let trials: Option<u32> = std::env::var("CRADLE_BENCH_TRIALS")
            .ok()
            .map(|t| t.parse().unwrap());
        let python = env_path("CRADLE_PYTHON", root.join(".venv/bin/python"));
        assert!(
            python.is_file(),
            "fmpy_vs_cradle: FMPy is missing: no Python at {} (make venv, or set CRADLE_PYTHON)",
            python.display()
        );
        if let Err(e) = SystemModel::load(&ssd, &[]) {
            panic!("fmpy_vs_cradle: the system does not load: {e} (make fmus, or set CRADLE_MASTER_SYSTEM)");
        }
        let dir = tempfile::tempdir().unwrap();
        let trial_args: Vec<String> = trials
            .map(|n| vec!["--trials".to_string(), n.to_string()])
            .unwrap_or_default();
        Bench {
            root,
            ssd,
            table,
            name,
            trials,
            python,
            trial_args,
            dir,
        }
    }

    /// One `cradle run` of the scenario, end to end, with `extra` arguments.
    fn cradle_run(&self, extra: &[&std::ffi::OsStr]) -> Duration {
        let t0 = Instant::now();
        let out = Command::new(env!("CARGO_BIN_EXE_cradle"))
            .args(["run", "--threads", "1", "--no-plots", "--only", &self.name])
            .args(&self.trial_args)
            .arg("--system")
            .arg(&self.ssd)
            .arg("--scenarios")
            .arg(&self.table)
            .arg("--out")
            .arg(self.dir.path().join("cradle"))
            .args(extra)
            .output()
            .unwrap();
        let t = t0.elapsed();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        t
    }

    /// One run of master.py on the scenario into `csv`, with `extra` arguments: its time
    /// and what it wrote to stderr.
    fn fmpy(&self, extra: &[&str], csv: &Path) -> (Duration, String) {
        let master = self.root.join("tests/fmpy/master.py");
        let t0 = Instant::now();
        let out = Command::new(&self.python)
            .arg(&master)
            .arg("--system")
            .arg(&self.ssd)
            .arg("--scenarios")
            .arg(&self.table)
            .args(["--only", &self.name])
            .args(&self.trial_args)
            .arg("--out")
            .arg(csv)
            .args(extra)
            .output()
            .unwrap_or_else(|e| panic!("cannot run {}: {e}", self.python.display()));
        let t = t0.elapsed();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        (t, String::from_utf8_lossy(&out.stderr).into_owned())
    }
}

/// The least of three runs.
fn best(f: &dyn Fn() -> Duration) -> Duration {
    (0..3).map(|_| f()).min().unwrap()
}

fn main() {
    let b = Bench::from_env();
    let Bench {
        ssd,
        table,
        name,
        trials,
        dir,
        ..
    } = &b;
    let trials = *trials;

    // 1. End to end, one process each, the least of three runs each. cradle as a user runs
    // it: FMUs unpacked into its cache (a cache folder of this run, filled by a first run
    // that is not timed), and with --no-fmu-cache (unpacked into temporary folders on every
    // run, as FMPy does).
    let cache = dir.path().join("fmu-cache");
    let cached_args = [std::ffi::OsStr::new("--fmu-cache"), cache.as_os_str()];
    b.cradle_run(&cached_args);
    let e2e_cradle = best(&|| b.cradle_run(&cached_args));
    let e2e_cradle_nocache = best(&|| b.cradle_run(&[std::ffi::OsStr::new("--no-fmu-cache")]));
    let e2e_fmpy = best(&|| b.fmpy(&[], &dir.path().join("fmpy.csv")).0);
    let ours = data_rows(&dir.path().join("cradle").join(name).join("trials.csv"));
    let theirs = data_rows(&dir.path().join("fmpy.csv"));
    let same = ours.len() == theirs.len()
        && ours
            .iter()
            .zip(&theirs)
            .all(|(a, b)| (a[5] == "ok") == (b[5] == "ok") && a[..5] == b[..5]);

    // 2. The split: FMU time and the master's own.
    let split = cradle_split(ssd, table, name, trials, &Unpack::Cache(cache.clone()));
    let split_nocache = cradle_split(ssd, table, name, trials, &Unpack::Temporary);
    let c_ok = split.ok;
    let (_, log) = b.fmpy(&["--timing"], &dir.path().join("fmpy_timed.csv"));
    let line = log
        .lines()
        .find_map(|l| l.strip_prefix("timing: "))
        .expect("master.py --timing prints a timing line");
    let j: serde_json::Value = serde_json::from_str(line).unwrap();
    let f_total = j["total_s"].as_f64().unwrap();
    let f_fmu = j["fmu_s"].as_f64().unwrap();
    // Instantiation is FMU code too (FMPy's is outside its measured calls: counted as its
    // overhead, which only makes its overhead larger; cradle's is counted as FMU time).
    let c_total = split.total.as_secs_f64();
    let c_fmu = (split.fmu + split.instantiate).as_secs_f64();
    let (c_own, f_own) = (c_total - c_fmu, f_total - f_fmu);

    println!(
        "fmpy_vs_cradle: scenario `{name}` of {} on {}",
        table.display(),
        ssd.display()
    );
    println!(
        "  trials.csv rows: cradle {}, fmpy {} ({}); {c_ok} trials succeeded",
        ours.len(),
        theirs.len(),
        if same {
            "same rows and outcomes"
        } else {
            "DIFFERENT: the comparison below is not like for like"
        }
    );
    println!(
        "  end to end (one process each, least of 3): cradle {:.3} s, fmpy {:.3} s, ratio {:.1}x (goal >= 10x); cradle --no-fmu-cache {:.3} s, ratio {:.1}x",
        e2e_cradle.as_secs_f64(),
        e2e_fmpy.as_secs_f64(),
        e2e_fmpy.as_secs_f64() / e2e_cradle.as_secs_f64(),
        e2e_cradle_nocache.as_secs_f64(),
        e2e_fmpy.as_secs_f64() / e2e_cradle_nocache.as_secs_f64()
    );
    println!(
        "  in FMU code: cradle {c_fmu:.3} s of {c_total:.3} s, fmpy {f_fmu:.3} s of {f_total:.3} s"
    );
    println!(
        "  master's own time (total - FMU): cradle {:.2} ms, fmpy {:.2} ms, ratio {:.0}x",
        c_own * 1e3,
        f_own * 1e3,
        f_own / c_own
    );
    // The same without loading the system (cradle: unzip, dlopen, XML, SHA-256, wiring check;
    // FMPy: the same plus its instantiation), i.e. the master's own time in the trials.
    let f_load = j["load_s"].as_f64().unwrap();
    let c_trials = c_own - split.load.as_secs_f64();
    let f_trials = f_total - f_load - f_fmu;
    println!(
        "  loading the system: cradle {:.2} ms from its FMU cache, {:.2} ms unpacking into temporary folders (+ instantiation {:.2} ms, counted as FMU time), fmpy {:.2} ms (with instantiation)",
        split.load.as_secs_f64() * 1e3,
        split_nocache.load.as_secs_f64() * 1e3,
        split.instantiate.as_secs_f64() * 1e3,
        f_load * 1e3
    );
    println!(
        "  master's own time in the trials (total - loading - FMU): cradle {:.3} ms, fmpy {:.2} ms, ratio {:.0}x (goal >= 100x)",
        c_trials * 1e3,
        f_trials * 1e3,
        f_trials / c_trials
    );
}
