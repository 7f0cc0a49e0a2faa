//! Result files of a run: per scenario a folder `<out>/<scenario>/` with `trials.csv` (one row
//! per trial, fraction, iteration and ROI), `summary.csv` (one row per iteration), `run.json`
//! (provenance: program version, scenario row, every FMU's SHA-256 and GUID, the loop
//! settings, bindings skipped) and PNG plots (Figs. 7-3, 7-4, 7-8); and a summary table for
//! stdout.
//!
//! The files are written as the trials come, in trial order, one trial at a time
//! ([`stream`]): `cradle run` reads its trials back from its journal, `cradle merge` reads
//! the shards' record files side by side, so memory stays flat in the number of trials.
//!
//! Nothing is written in place: [`Staging`] builds each scenario's folder under a hidden
//! temporary name in the output folder and [`Staging::commit`] renames all of them at the
//! end, so an error leaves no half-written results (only the previous ones, untouched).

use std::fmt::Write as _;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::algorithm::{LoopSettings, Plan, AXES};
use crate::execution::SystemModel;
use crate::observer::{IterationSummary, TrialExtras, TrialOutcome, TrialRecord};
use crate::scenario::Scenario;
use fmi_import::csvio::py_repr;

pub mod stream;

/// Draws a scenario's figures into its result folder from what [`stream`] gathered of its
/// trials and its summary rows; the error is (figure, why). The renderer is the caller's
/// (`cradle` draws Figs. 7-3, 7-4 and 7-8).
pub type DrawPlots =
    fn(&Path, &Scenario, &stream::PlotData, &[IterationSummary]) -> Result<(), (String, String)>;

pub use stream::Tally;

/// The program's version, recorded in every result.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

fn deg(x: f64) -> f64 {
    x.to_degrees()
}
fn mm(x: f64) -> f64 {
    x * 1e3
}

/// Pose columns with their display unit: `rx_deg, ..., tz_mm`.
fn pose_columns(prefix: &str) -> Vec<String> {
    AXES.iter()
        .enumerate()
        .map(|(i, a)| format!("{prefix}{a}_{}", if i < 3 { "deg" } else { "mm" }))
        .collect()
}

fn pose_display(p: &[f64; 6]) -> [f64; 6] {
    [
        deg(p[0]),
        deg(p[1]),
        deg(p[2]),
        mm(p[3]),
        mm(p[4]),
        mm(p[5]),
    ]
}

/// The '#' header lines of every CSV file.
pub fn provenance_lines(s: &Scenario, model: &SystemModel) -> String {
    let mut h = String::new();
    let _ = writeln!(
        h,
        "# cradle {VERSION}; scenario `{}` from {} line {}",
        s.name,
        s.origin.file.display(),
        s.origin.line
    );
    let row: Vec<String> = s.raw.iter().map(|(k, v)| format!("{k}={v}")).collect();
    let _ = writeln!(h, "# scenario row: {}", row.join(", "));
    if let Some(f) = &s.surface {
        let _ = writeln!(h, "# surface: {} sha256={}", f.path.display(), f.sha256);
    }
    for c in &model.components {
        let _ = writeln!(
            h,
            "# fmu {}: {} sha256={} guid={}",
            c.name,
            c.path.display(),
            c.sha256,
            c.guid
        );
    }
    h
}

/// The header of trials.csv.
pub fn trials_header(n_forces: usize) -> Vec<String> {
    let mut h: Vec<String> = ["trial", "seed", "fraction", "iteration", "roi", "status"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    h.extend(pose_columns("offset_"));
    h.push("rotation_error_deg".into());
    h.push("translation_error_mm".into());
    h.extend(pose_columns("true_"));
    h.extend(pose_columns("measured_"));
    h.push("valid".into());
    for i in 1..=n_forces {
        h.push(format!("force_{i}_N"));
    }
    h.push("mean_force_N".into());
    h.push("loop_iterations".into());
    h.push("controller_status".into());
    h.push("stability_margin".into());
    h
}

/// trials.csv's rows of one trial: one per (fraction, iteration, ROI); a failed trial
/// without iterations gets one row with its status and no values.
pub fn trial_rows(out: &mut String, t: &TrialRecord, n_forces: usize) {
    let status = status_cell(t);
    let push_row = |out: &mut String, row: &[String]| {
        out.push_str(&row.join(","));
        out.push('\n');
    };
    for it in &t.iterations {
        let offset = pose_display(&t.body_offsets[it.fraction as usize]);
        for r in &it.rois {
            let mut row = vec![
                t.trial.to_string(),
                t.seed.to_string(),
                it.fraction.to_string(),
                it.iteration.to_string(),
                r.roi.as_str().to_string(),
                status.clone(),
            ];
            row.extend(offset.iter().map(|x| py_repr(*x)));
            row.push(py_repr(deg(r.rotation_error())));
            row.push(py_repr(mm(r.translation_error())));
            row.extend(pose_display(&r.truth).iter().map(|x| py_repr(*x)));
            row.extend(pose_display(&r.measured).iter().map(|x| py_repr(*x)));
            row.push((r.valid as u8).to_string());
            for i in 0..n_forces {
                row.push(it.forces.get(i).map_or(String::new(), |f| py_repr(*f)));
            }
            row.push(py_repr(it.mean_force()));
            row.push(it.loop_iterations.to_string());
            row.push(it.status.map_or(String::new(), |s| s.to_string()));
            row.push(it.stability_margin.map_or(String::new(), py_repr));
            push_row(out, &row);
        }
    }
    if t.iterations.is_empty() && !t.ok() {
        let mut row = vec![
            t.trial.to_string(),
            t.seed.to_string(),
            String::new(),
            String::new(),
            String::new(),
            status,
        ];
        row.resize(trials_header(n_forces).len(), String::new());
        push_row(out, &row);
    }
}

/// The header of fixation.csv.
pub fn fixation_header(n_forces: usize) -> Vec<String> {
    let mut h: Vec<String> = [
        "trial",
        "seed",
        "fraction",
        "status",
        "moment",
        "sense",
        "moment_x_Nm",
        "moment_y_Nm",
        "moment_z_Nm",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    h.extend(pose_columns("skull_change_"));
    h.push("rotation_1d_deg".into());
    h.push("translation_1d_mm".into());
    h.extend(pose_columns("skull_base_"));
    for i in 1..=n_forces {
        h.push(format!("force_{i}_N"));
    }
    h.push("loop_iterations".into());
    h
}

fn status_cell(t: &TrialRecord) -> String {
    match &t.outcome {
        TrialOutcome::Ok => "ok".to_string(),
        TrialOutcome::Failed(m) => format!("\"failed: {}\"", m.replace('"', "'")),
    }
}

/// fixation.csv's rows of one trial (Table 7-4): one per (fraction, sense of the moment) of
/// the fixation test; the skull's pose change under the moment and its largest rotation and
/// translation components (the 1D fixation errors).
pub fn fixation_rows(out: &mut String, t: &TrialRecord, e: &TrialExtras, n_forces: usize) {
    let status = status_cell(t);
    for f in &e.fixation {
        let mut row = vec![
            t.trial.to_string(),
            t.seed.to_string(),
            f.fraction.to_string(),
            status.clone(),
            f.moment.as_str().to_string(),
            f.sense.to_string(),
        ];
        row.extend(f.vector.iter().map(|x| py_repr(*x)));
        row.extend(pose_display(&f.change()).iter().map(|x| py_repr(*x)));
        row.push(py_repr(deg(f.rotation_1d())));
        row.push(py_repr(mm(f.translation_1d())));
        row.extend(pose_display(&f.skull_base).iter().map(|x| py_repr(*x)));
        for i in 0..n_forces {
            row.push(f.forces.get(i).map_or(String::new(), |v| py_repr(*v)));
        }
        row.push(f.loop_iterations.to_string());
        out.push_str(&row.join(","));
        out.push('\n');
    }
}

/// The header of estimates.csv: the controller's `estimated_*` outputs after the trial's
/// columns.
pub fn estimates_header(names: &[String]) -> Vec<String> {
    let mut h = vec![
        "trial".to_string(),
        "seed".into(),
        "fraction".into(),
        "status".into(),
        "true_neck_length_scale".into(),
        "true_head_mass_kg".into(),
        "fraction_status".into(),
    ];
    h.extend(names.iter().cloned());
    h
}

/// estimates.csv's rows of one trial (Fig. 7-9): one per fraction with the controller's
/// `estimated_*` outputs at the end of the fraction, and the patient's true neck length scale
/// and head mass of that fraction (Eq. 7-40).
pub fn estimate_rows(out: &mut String, s: &Scenario, t: &TrialRecord, e: &TrialExtras) {
    let status = status_cell(t);
    for r in &e.estimates {
        let mut row = vec![
            t.trial.to_string(),
            t.seed.to_string(),
            r.fraction.to_string(),
            status.clone(),
            py_repr(s.patient.neck_length_scale),
            py_repr(s.patient.head_mass_at(r.fraction)),
            match e.failed_fractions.iter().find(|(f, _, _)| *f == r.fraction) {
                Some((_, m, _)) => format!("\"failed: {}\"", m.replace('"', "'")),
                None => "ok".to_string(),
            },
        ];
        row.extend(r.values.iter().map(|x| py_repr(*x)));
        out.push_str(&row.join(","));
        out.push('\n');
    }
}

/// summary.csv: one row per (fraction, iteration).
pub fn write_summary(
    out: &mut impl Write,
    header: &str,
    rows: &[IterationSummary],
) -> std::io::Result<()> {
    out.write_all(header.as_bytes())?;
    writeln!(
        out,
        "fraction,iteration,trials,rotation_median_deg,rotation_rms_deg,rotation_p95_deg,\
translation_median_mm,translation_rms_mm,translation_p95_mm,\
rotation_rms_lr_deg,rotation_rms_cc_deg,rotation_rms_ap_deg,\
translation_rms_lr_mm,translation_rms_cc_mm,translation_rms_ap_mm,\
success_share,mean_force_N,mean_loop_iterations,max_loop_iterations"
    )?;
    for r in rows {
        let v = [
            r.rotation_median_deg,
            r.rotation_rms_deg,
            r.rotation_p95_deg,
            r.translation_median_mm,
            r.translation_rms_mm,
            r.translation_p95_mm,
            r.rotation_rms_1d_deg[0],
            r.rotation_rms_1d_deg[1],
            r.rotation_rms_1d_deg[2],
            r.translation_rms_1d_mm[0],
            r.translation_rms_1d_mm[1],
            r.translation_rms_1d_mm[2],
            r.success_share,
            r.mean_force_n,
            r.mean_loop_iterations,
        ];
        let cells: Vec<String> = v.iter().map(|x| py_repr(*x)).collect();
        writeln!(
            out,
            "{},{},{},{},{}",
            r.fraction,
            r.iteration,
            r.trials,
            cells.join(","),
            r.max_loop_iterations
        )?;
    }
    Ok(())
}

/// run.json: provenance of one scenario's results.
pub fn run_json(
    s: &Scenario,
    model: &SystemModel,
    plan: &Plan,
    settings: &LoopSettings,
    threads: usize,
    n_trials: usize,
) -> serde_json::Value {
    let fmus: Vec<serde_json::Value> = model
        .components
        .iter()
        .map(|c| {
            serde_json::json!({
                "component": c.name,
                "file": c.path.display().to_string(),
                "sha256": c.sha256,
                "guid": c.guid,
                "model_name": c.fmu.model_description().model_name,
            })
        })
        .collect();
    let row: serde_json::Map<String, serde_json::Value> = s
        .raw
        .iter()
        .map(|(k, v)| (k.clone(), serde_json::Value::String(v.clone())))
        .collect();
    let json = serde_json::json!({
        "program": "cradle",
        "version": VERSION,
        "scenario": s.name,
        "scenario_file": s.origin.file.display().to_string(),
        "scenario_line": s.origin.line,
        "scenario_row": row,
        "system": model.structure.file.display().to_string(),
        "fmus": fmus,
        "step_size_s": crate::algorithm::STEP,
        "loop_tolerance_m": settings.tolerance,
        "loop_max_iterations": settings.max_iterations,
        "threads": threads,
        // The workers that ran (one if an FMU can be instantiated only once per process).
        "workers": model.workers(threads, n_trials),
        "once_per_process": model.once_per_process(),
        "optional_bindings_skipped": plan.skipped.iter().map(|(c, v)| format!("{c}.{v}")).collect::<Vec<_>>(),
    });
    let mut json = json;
    if let Some(f) = &s.surface {
        json["surface"] = serde_json::json!({
            "file": f.path.display().to_string(),
            "sha256": f.sha256,
            "axes": if f.ras { "ras" } else { "model" },
            "scale": f.registration.map(|r| r.scale),
        });
    }
    json
}

/// run.json's `reference_poses`: the reference pose of each ROI (the X-ray's registration
/// reference and the zero of the errors; with `source` "planned" also the controller's `r`,
/// from the planning step of [`crate::algorithm::planned_reference`]; "controller": the
/// controller's own `reference_<roi>_<axis>`), rotations in deg and translations in mm, axes
/// `[rx, ry, rz, tx, ty, tz]`; null if no trial got that far.
pub fn reference_json(reference: Option<&crate::algorithm::RunReference>) -> serde_json::Value {
    let Some((source, poses)) = reference else {
        return serde_json::Value::Null;
    };
    let mut m = serde_json::Map::new();
    m.insert("source".into(), source.as_str().into());
    m.insert(
        "axes".into(),
        serde_json::json!(["rx_deg", "ry_deg", "rz_deg", "tx_mm", "ty_mm", "tz_mm"]),
    );
    for (roi, p) in crate::scenario::Roi::ALL.iter().zip(poses) {
        let display: Vec<f64> = (0..6)
            .map(|a| if a < 3 { p[a].to_degrees() } else { p[a] * 1e3 })
            .collect();
        m.insert(roi.as_str().into(), serde_json::json!(display));
    }
    serde_json::Value::Object(m)
}

/// The table printed on stdout for one scenario.
pub fn summary_table(s: &Scenario, rows: &[IterationSummary], failed: usize) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "{} ({} trials{}): 3D errors over trials and ROIs",
        s.name,
        s.trials,
        if failed > 0 {
            format!(", {failed} failed and excluded")
        } else {
            String::new()
        }
    );
    let _ = writeln!(t, "  frac iter | rot median  rms   p95 [deg] | trans median  rms   p95 [mm] | aligned | force [N] | loop");
    if rows.iter().all(|r| r.trials == 0) {
        let _ = writeln!(
            t,
            "  no trial completed: nothing to summarise (see run.json)"
        );
        return t;
    }
    for r in rows.iter().filter(|r| r.trials > 0) {
        let _ = writeln!(
            t,
            "  {:>4} {:>4} | {:>10.3} {:>5.3} {:>5.3}       | {:>12.3} {:>5.3} {:>5.3}      | {:>6.0}% | {:>9.2} | {:>4.1}",
            r.fraction, r.iteration, r.rotation_median_deg, r.rotation_rms_deg, r.rotation_p95_deg,
            r.translation_median_mm, r.translation_rms_mm, r.translation_p95_mm,
            100.0 * r.success_share, r.mean_force_n, r.mean_loop_iterations
        );
    }
    t
}

/// Result folders under construction in one output folder.
pub struct Staging {
    out: PathBuf,
    pending: Vec<(tempfile::TempDir, String)>,
    cleanup: Option<Cleanup>,
}

/// The process that made a staging folder `.<name>.partial-<pid>-<random>` or
/// `.<name>.old-<pid>` ([`Staging`]), from its file name.
fn staging_pid(file_name: &str) -> Option<Option<u32>> {
    let rest = file_name.strip_prefix('.')?;
    let tail = [".partial-", ".old-"]
        .iter()
        .find_map(|m| rest.rfind(m).map(|i| &rest[i + m.len()..]))?;
    Some(tail.split('-').next().and_then(|p| p.parse().ok()))
}

/// Whether process `pid` runs (Linux: it has a /proc entry and is not a zombie, a killed
/// process its parent has not reaped yet).
pub fn process_runs(pid: u32) -> bool {
    fs::read_to_string(Path::new("/proc").join(pid.to_string()).join("stat")).is_ok_and(|stat| {
        // `pid (comm) state ...`; comm may hold spaces and parentheses.
        let state = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next());
        !matches!(state, Some("Z" | "X"))
    })
}

impl Staging {
    /// The staging of results in `out`. Staging folders that an earlier run left there (it
    /// was killed) are removed, unless the process that made them is still running.
    pub fn new(out: &Path, cleanup: Option<Cleanup>) -> std::io::Result<Staging> {
        fs::create_dir_all(out)?;
        for e in fs::read_dir(out)? {
            let e = e?;
            let name = e.file_name().to_string_lossy().into_owned();
            let stale = match staging_pid(&name) {
                None => false,
                // An older cradle's folder has no process id: stale.
                Some(None) => true,
                Some(Some(pid)) => pid != std::process::id() && !process_runs(pid),
            };
            if stale && e.file_type()?.is_dir() {
                fs::remove_dir_all(e.path())?;
                eprintln!(
                    "note: removed {}, left by an interrupted run",
                    e.path().display()
                );
            }
        }
        Ok(Staging {
            out: out.to_path_buf(),
            pending: Vec::new(),
            cleanup,
        })
    }

    /// A new hidden folder for scenario `name`, inside the output folder (same filesystem,
    /// so the final rename is atomic). Removed on drop unless committed, and by the
    /// interrupt handler ([`RunOptions::cleanup`]).
    pub fn folder(&mut self, name: &str) -> std::io::Result<PathBuf> {
        let dir = tempfile::Builder::new()
            .prefix(&format!(".{name}.partial-{}-", std::process::id()))
            .tempdir_in(&self.out)?;
        let p = dir.path().to_path_buf();
        if let Some(c) = &self.cleanup {
            c.lock().unwrap_or_else(|e| e.into_inner()).push(p.clone());
        }
        self.pending.push((dir, name.to_string()));
        Ok(p)
    }

    /// Moves every staged folder to `<out>/<name>`, replacing an older result; under the
    /// cleanup lock, so that an interrupt waits until every folder is in place.
    pub fn commit(mut self) -> std::io::Result<Vec<PathBuf>> {
        let cleanup = self.cleanup.take();
        let mut guard = cleanup
            .as_ref()
            .map(|c| c.lock().unwrap_or_else(|e| e.into_inner()));
        let mut done = Vec::new();
        for (dir, name) in std::mem::take(&mut self.pending) {
            let target = self.out.join(&name);
            let staged = dir.keep();
            if let Some(list) = guard.as_mut() {
                list.retain(|p| *p != staged);
            }
            if target.exists() {
                let old = self.out.join(format!(".{name}.old-{}", std::process::id()));
                fs::rename(&target, &old)?;
                fs::rename(&staged, &target)?;
                fs::remove_dir_all(&old)?;
            } else {
                fs::rename(&staged, &target)?;
            }
            done.push(target);
        }
        Ok(done)
    }
}

/// Writes a file inside a staging folder.
pub fn write_file(dir: &Path, name: &str, bytes: &[u8]) -> std::io::Result<()> {
    fs::write(dir.join(name), bytes)
}

/// What `cradle run` does, as options.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub scenarios: PathBuf,
    pub system: PathBuf,
    /// Run only these scenarios (by name).
    pub only: Vec<String>,
    /// Override every scenario's trial count.
    pub trials: Option<u32>,
    pub threads: usize,
    pub out: PathBuf,
    pub loop_settings: LoopSettings,
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// Draw each scenario's figures with this.
    pub plots: Option<DrawPlots>,
    /// How the FMUs are loaded (where they are unpacked).
    pub load: fmi_import::LoadOptions,
    /// Run only this shard's trials and write shard files for `cradle merge`
    /// ([`crate::shard`]) instead of the results.
    pub shard: Option<crate::shard::Shard>,
    /// With [`RunOptions::shard`]: the folder of the worker's journals (`cradle run
    /// --isolate`). Each finished trial is appended to `<scenario>.journal` there and flushed;
    /// trials already in the journal (from an earlier worker of the same shard, or recorded
    /// as lost by the supervisor) are not run again but taken from it.
    pub journal: Option<PathBuf>,
    /// Take the trials already in the journals (`cradle run --resume`, and always for the
    /// workers of `--isolate`) once their fingerprint shows they are of this run: the same
    /// scenario row, FMUs (SHA-256) and settings. Without it an earlier journal is removed
    /// and the scenario starts over.
    pub resume: bool,
    /// The temporary folders to remove when the run is interrupted (SIGINT, SIGTERM): the
    /// staged result folders are registered here while they exist, and the lock is held
    /// while they are moved into place, so that an interrupt removes none half-moved.
    pub cleanup: Option<Cleanup>,
    /// Record every FMI call in this breadcrumb file ([`fmi_import::Breadcrumb`]): a worker
    /// of `cradle run --isolate`, whose supervisor reads it when the worker dies.
    pub breadcrumb: Option<PathBuf>,
    /// Keep every trial's record in the results ([`ScenarioResult::trials`]), for analyses
    /// over them (`cradle compare`). Without it the result files are written from the
    /// journal a trial at a time and memory stays flat in the number of trials.
    pub keep_records: bool,
    /// Reads each selected scenario's own surface before anything runs (a file that cannot
    /// be read is then one line naming it, and nothing is written); `None`: the Anatomy FMU
    /// reads it when a trial starts.
    pub read_surface: Option<crate::scenario::ReadSurface>,
}

/// The temporary folders of a run that an interrupt handler removes (under the lock) before
/// the process exits.
pub type Cleanup = std::sync::Arc<std::sync::Mutex<Vec<PathBuf>>>;

/// The folder of a run's journals inside its output folder.
pub const JOURNAL_DIR: &str = ".cradle-journal";

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Scenario(#[from] crate::scenario::ScenarioError),
    #[error("system {}", system.display())]
    Load {
        system: PathBuf,
        source: Box<crate::execution::LoadError>,
    },
    #[error("scenario `{scenario}`")]
    Step {
        scenario: String,
        source: Box<crate::execution::StepError>,
    },
    #[error("no scenario named `{name}` in {} (it has: {available})", file.display())]
    NoSuchScenario {
        name: String,
        file: PathBuf,
        available: String,
    },
    /// `cradle check`: the system could not be instantiated or initialised for a scenario.
    #[error("scenario `{scenario}`: {message}")]
    Check { scenario: String, message: String },
    /// Shards that cannot be merged, or whose files cannot be read: one line naming them.
    #[error("{0}")]
    Merge(String),
    /// A journal that `--resume` cannot continue: one line naming it.
    #[error("{0}")]
    Resume(String),
    #[error("cannot write results in {}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("scenario `{scenario}`: plot {name}: {message}")]
    Plot {
        scenario: String,
        name: String,
        message: String,
    },
}

/// One scenario's results.
#[derive(Debug, Clone)]
pub struct ScenarioResult {
    pub scenario: Scenario,
    /// Every trial's record, if the run kept them ([`RunOptions::keep_records`]; `cradle
    /// compare`); otherwise empty: the records are in the result files, and memory stays flat
    /// in the number of trials.
    pub trials: Vec<TrialRecord>,
    /// Per trial (same order): the fixation test and the parameter estimates (kept as
    /// `trials`).
    pub extras: Vec<TrialExtras>,
    /// The trials' counts, failures and fixation summary (whether or not they were kept).
    pub tally: Tally,
    /// Names of the controller's `estimated_*` outputs, the columns of the estimates.
    pub estimate_names: Vec<String>,
    /// Optional bindings the FMUs lack (component, variable), as in run.json.
    pub skipped: Vec<(String, String)>,
    pub summary: Vec<IterationSummary>,
    pub folder: PathBuf,
}

impl ScenarioResult {
    /// The result of records in memory (no folder, no bindings skipped).
    pub fn of_records(
        scenario: Scenario,
        trials: Vec<TrialRecord>,
        extras: Vec<TrialExtras>,
        summary: Vec<IterationSummary>,
    ) -> ScenarioResult {
        ScenarioResult {
            tally: Tally::of(&trials, &extras),
            scenario,
            trials,
            extras,
            estimate_names: Vec::new(),
            skipped: Vec::new(),
            summary,
            folder: PathBuf::new(),
        }
    }
}

/// The exit-status rule of `cradle run` and `cradle merge` (their results are written
/// first): an error naming every scenario that lost all its trials or more than
/// `max_failed_share` of them, with the count and the folder its results are in.
pub fn failure_gate(results: &[ScenarioResult], max_failed_share: f64) -> Result<(), String> {
    let bad: Vec<String> = results
        .iter()
        .filter_map(|r| {
            let (total, failed) = (r.tally.total, r.tally.failed);
            let share = failed as f64 / total.max(1) as f64;
            (total > 0 && (failed == total || share > max_failed_share)).then(|| {
                format!(
                    "`{}` {failed} of {total} trials ({:.0} %)",
                    r.scenario.name,
                    100.0 * share
                )
            })
        })
        .collect();
    if bad.is_empty() {
        return Ok(());
    }
    Err(format!(
        "too many failed trials (--max-failed-share {max_failed_share}, or every trial): {}; the results are written, the causes are in each scenario's run.json",
        bad.join(", ")
    ))
}

/// An I/O error at `path`, as a [`RunError`].
fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunError {
    let path = path.to_path_buf();
    move |source| RunError::Io { path, source }
}

/// The stdout table of one scenario: [`summary_table`] and the fixation line.
pub fn scenario_table(s: &Scenario, summary: &[IterationSummary], tally: &Tally) -> String {
    let mut table = summary_table(s, summary, tally.failed);
    if let Some(f) = &s.fixation {
        let (rot, tra, n) = tally.fixation();
        let _ = writeln!(
            table,
            "  fixation ({} {:.2} N m, {n} trials): 1D RMS {rot:.3} deg, {tra:.3} mm",
            f.moment.as_str(),
            f.magnitude
        );
    }
    table
}

/// The scenarios a run selects, each system they need (one per couch variant) loaded and
/// planned, and every scenario's bindings checked: everything that can fail before a trial
/// runs, so bad input fails at once.
type Loaded = (
    Vec<Scenario>,
    Vec<(
        crate::scenario::CouchVariant,
        SystemModel,
        crate::algorithm::Plan,
    )>,
);

/// The scenarios a run selects (`--only`, in the order of the table) with `--trials` applied.
fn select_scenarios(opts: &RunOptions) -> Result<Vec<Scenario>, RunError> {
    let mut scenarios = crate::scenario::load(&opts.scenarios)?;
    if !opts.only.is_empty() {
        for name in &opts.only {
            if !scenarios.iter().any(|s| &s.name == name) {
                return Err(RunError::NoSuchScenario {
                    name: name.clone(),
                    file: opts.scenarios.clone(),
                    available: scenarios
                        .iter()
                        .map(|s| s.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                });
            }
        }
        scenarios.retain(|s| opts.only.contains(&s.name));
    }
    if let Some(n) = opts.trials {
        for s in &mut scenarios {
            s.trials = n;
        }
    }
    if let Some(read) = opts.read_surface {
        crate::scenario::check_surfaces(&mut scenarios, read)?;
    }
    Ok(scenarios)
}

fn load_run(opts: &RunOptions) -> Result<Loaded, RunError> {
    use crate::algorithm::Plan;
    use crate::scenario::CouchVariant;
    let scenarios = select_scenarios(opts)?;
    let load_err = |source| RunError::Load {
        system: opts.system.clone(),
        source: Box::new(source),
    };
    let mut systems: Vec<(CouchVariant, SystemModel, Plan)> = Vec::new();
    for s in &scenarios {
        if !systems.iter().any(|(v, _, _)| *v == s.couch) {
            let sources = match &s.couch {
                CouchVariant::Default => vec![],
                CouchVariant::Fmu(p) => vec![(crate::algorithm::COUCH.to_string(), p.clone())],
            };
            let mut model =
                SystemModel::load_with(&opts.system, &sources, &opts.load).map_err(load_err)?;
            let plan = Plan::new(&mut model, opts.loop_settings).map_err(load_err)?;
            systems.push((s.couch.clone(), model, plan));
        }
        let (_, model, plan) = systems
            .iter_mut()
            .find(|(v, _, _)| *v == s.couch)
            .expect("loaded");
        plan.check_bindings(model, s).map_err(load_err)?;
    }
    Ok((scenarios, systems))
}

/// `cradle run --isolate`'s supervisor, after the worker process of `opts.shard` (journals in
/// `opts.journal`) died or was killed: records the trial it was running as failed with `cause`
/// in its journal, so that the next worker of the shard goes on after it, and returns the
/// scenario and trial. A worker runs on one thread, its scenarios in the order of the table and
/// each one's trials in order, appending every finished trial to the journal; the trial it was
/// running is the first one of its share that the journal lacks. `None`: the journal has every
/// trial of the share (the worker died after its last trial). A chunk the worker left half
/// written is cut off first.
pub fn record_lost_trial(
    opts: &RunOptions,
    cause: &str,
) -> Result<Option<(String, u32)>, RunError> {
    let (Some(shard), Some(dir)) = (opts.shard, opts.journal.as_ref()) else {
        return Ok(None);
    };
    for s in select_scenarios(opts)? {
        let path = crate::shard::journal_file(dir, &s.name);
        let done = if path.exists() {
            complete_journal(&path)?
        } else {
            Default::default()
        };
        let share = shard.trials(s.trials);
        if let Some(&trial) = share.iter().find(|t| !done.contains(**t)) {
            let seed = s.trial_seed(u64::from(trial));
            let offsets = crate::algorithm::draw_body_offsets(seed, &s.body_offset_sd, s.fractions);
            let record = crate::shard::lost_trial(trial, seed, offsets, cause);
            let chunk = crate::shard::journal_chunk(None, &record, &TrialExtras::default());
            fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)
                .and_then(|mut f| f.write_all(chunk.as_bytes()))
                .map_err(io(&path))?;
            return Ok(Some((s.name, trial)));
        }
    }
    Ok(None)
}

/// The index of the journal `path`, after cutting off a chunk that a kill left half-written
/// (its trial runs again), so that appending goes on after the last complete chunk.
fn complete_journal(path: &Path) -> Result<crate::shard::JournalIndex, RunError> {
    let index =
        crate::shard::JournalIndex::scan(path).map_err(|e| RunError::Merge(e.to_string()))?;
    cut_incomplete(path, &index)?;
    Ok(index)
}

/// Cuts off what follows the last complete chunk of the journal `path` (`index` its scan).
fn cut_incomplete(path: &Path, index: &crate::shard::JournalIndex) -> Result<(), RunError> {
    if index.complete_len < index.len {
        fs::OpenOptions::new()
            .write(true)
            .open(path)
            .and_then(|f| f.set_len(index.complete_len))
            .map_err(io(path))?;
    }
    Ok(())
}

/// `cradle check`: what `cradle run` would do with these options, without running a trial.
/// Loads every system the scenarios need (each FMU unpacked, its description read, the wiring
/// checked), checks each scenario's bindings, instantiates every component once (the FMUs'
/// GUID and instantiation checked) and initialises the system for each scenario's first trial
/// as a run does; returns a report: per system its components (FMU, SHA-256, capabilities that
/// change how it is run), per scenario the workers it would use and the optional parameters
/// the FMUs lack.
pub fn check(opts: &RunOptions) -> Result<String, RunError> {
    let (scenarios, mut systems) = load_run(opts)?;
    let mut out = String::new();
    for (variant, model, _) in &systems {
        let _ = writeln!(
            out,
            "system {}{}: {} components, {} connections: wiring OK",
            model.structure.file.display(),
            match variant {
                crate::scenario::CouchVariant::Default => String::new(),
                crate::scenario::CouchVariant::Fmu(p) => format!(" with couch {}", p.display()),
            },
            model.components.len(),
            model.structure.connections.len()
        );
        for c in &model.components {
            let md = c.fmu.model_description();
            let cs = md.co_simulation.as_ref();
            let mut notes = Vec::new();
            if cs.is_some_and(|cs| cs.can_be_instantiated_only_once_per_process) {
                notes.push("canBeInstantiatedOnlyOncePerProcess: one worker per process");
            }
            if cs.is_some_and(|cs| cs.needs_execution_tool) {
                notes.push("needsExecutionTool: its tool must be installed here");
            }
            let _ = writeln!(
                out,
                "  {:<12} {} ({}, sha256 {}){}",
                c.name,
                md.model_name,
                c.path.display(),
                &c.sha256[..12],
                if notes.is_empty() {
                    String::new()
                } else {
                    format!("; {}", notes.join("; "))
                }
            );
        }
    }
    for s in &scenarios {
        let (_, model, plan) = systems
            .iter_mut()
            .find(|(v, _, _)| *v == s.couch)
            .expect("loaded");
        plan.check_bindings(model, s)
            .map_err(|source| RunError::Load {
                system: opts.system.clone(),
                source: Box::new(source),
            })?;
        // Instantiate and initialise as trial 0 of the scenario starts.
        crate::algorithm::check_start(model, plan, s).map_err(|message| RunError::Check {
            scenario: s.name.clone(),
            message,
        })?;
        let workers = model.workers(opts.threads, s.trials as usize);
        let skipped: Vec<String> = plan
            .skipped
            .iter()
            .map(|(c, v)| format!("{c}.{v}"))
            .collect();
        let _ = writeln!(
            out,
            "scenario `{}`: {} trials on {workers} worker{}; bindings OK{}",
            s.name,
            s.trials,
            if workers == 1 { "" } else { "s" },
            if skipped.is_empty() {
                String::new()
            } else {
                format!("; not set (the FMUs lack them): {}", skipped.join(", "))
            }
        );
    }
    Ok(out)
}

/// A scenario's trials in trial order: read back from its journal one at a time (the last
/// complete chunk of each trial), or from the records a run without a journal kept.
struct TrialSource<'a, I> {
    which: &'a [u32],
    at: usize,
    index: Option<(&'a Path, &'a crate::shard::JournalIndex)>,
    file: Option<fs::File>,
    in_memory: I,
}

impl<I: Iterator<Item = (TrialRecord, TrialExtras)>> TrialSource<'_, I> {
    fn next(&mut self) -> Result<Option<(TrialRecord, TrialExtras)>, RunError> {
        let Some((path, index)) = self.index else {
            return Ok(self.in_memory.next());
        };
        let Some(&trial) = self.which.get(self.at) else {
            return Ok(None);
        };
        self.at += 1;
        let record = index
            .read(path, &mut self.file, trial)
            .map_err(|e| RunError::Resume(e.to_string()))?;
        match record {
            Some(r) => Ok(Some(r)),
            None => Err(RunError::Resume(format!(
                "{}: the journal has no record of trial {trial}",
                path.display()
            ))),
        }
    }
}

/// Loads, runs and writes every selected scenario; returns the results (after the folders
/// were committed) and the stdout table. With [`RunOptions::shard`], each scenario's folder
/// gets the shard's files instead ([`crate::shard`]; the results' `summary` is then empty).
pub fn run(opts: &RunOptions) -> Result<(Vec<ScenarioResult>, String), RunError> {
    let load_err = |source| RunError::Load {
        system: opts.system.clone(),
        source: Box::new(source),
    };
    let (scenarios, mut systems) = load_run(opts)?;
    if let Some(path) = &opts.breadcrumb {
        let crumb = std::sync::Arc::new(fmi_import::Breadcrumb::create(path).map_err(io(path))?);
        for (_, model, _) in &mut systems {
            model.breadcrumb = Some(crumb.clone());
        }
    }
    let mut staging = Staging::new(&opts.out, opts.cleanup.clone()).map_err(io(&opts.out))?;
    let mut staged = Vec::new();
    let mut table = String::new();
    for s in scenarios {
        let (_, model, plan) = systems
            .iter_mut()
            .find(|(v, _, _)| *v == s.couch)
            .expect("loaded");
        plan.check_bindings(model, &s).map_err(load_err)?;
        let workers = model.workers(opts.threads, s.trials as usize);
        let asked = opts.threads.min(s.trials as usize);
        if workers < asked {
            eprintln!(
                "note: scenario `{}`: {} can be instantiated only once per process \
                 (canBeInstantiatedOnlyOncePerProcess); running on 1 worker instead of {} \
                 (the results do not depend on it)",
                s.name,
                model
                    .once_per_process()
                    .iter()
                    .map(|c| format!("component `{c}`"))
                    .collect::<Vec<_>>()
                    .join(", "),
                asked
            );
        }
        if let crate::scenario::CouchVariant::Fmu(path) = &s.couch {
            let missing: Vec<&str> = plan
                .skipped
                .iter()
                .filter(|(c, _)| c == crate::algorithm::COUCH)
                .map(|(_, v)| v.as_str())
                .collect();
            if !missing.is_empty() {
                eprintln!(
                    "note: scenario `{}`: the couch FMU {} has no {}; not set (optional, see fmus/couch/README.md)",
                    s.name,
                    path.display(),
                    missing
                        .iter()
                        .map(|v| format!("`{v}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
        }
        let bar = if opts.progress {
            indicatif::ProgressBar::new(u64::from(s.trials))
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix:>24} [{bar:30}] {pos}/{len} trials {elapsed}",
            )
            .expect("a valid template")
            .progress_chars("=> "),
        );
        bar.set_prefix(s.name.clone());
        let shard_trials = opts.shard.map(|sh| sh.trials(s.trials));
        let all: Vec<u32>;
        let which: &[u32] = match &shard_trials {
            Some(t) => t,
            None => {
                all = (0..s.trials).collect();
                &all
            }
        };
        // A worker's journal: what an earlier worker of this shard finished (or the
        // supervisor recorded as lost) is taken from it, the rest is run and appended.
        let journal_path = opts
            .journal
            .as_ref()
            .map(|d| crate::shard::journal_file(d, &s.name));
        let header = provenance_lines(&s, model);
        // The provenance lines but the first (which names the table file and its line: a
        // resume may read the same row from a moved table).
        let provenance: String = header.split_inclusive('\n').skip(1).collect();
        let fingerprint = crate::shard::journal_header(
            &provenance,
            &format!(
                "loop_tolerance={} loop_max_iterations={} trials={} shard={}",
                opts.loop_settings.tolerance,
                opts.loop_settings.max_iterations,
                s.trials,
                opts.shard.map_or("-".to_string(), |sh| sh.to_string())
            ),
        );
        // The trials an earlier run (or worker) of this one journaled.
        let mut prior = crate::shard::JournalIndex::default();
        if let Some(path) = journal_path.as_ref().filter(|p| p.exists()) {
            if opts.resume {
                // One pass: the fingerprint checked, then the same index taken.
                let index = crate::shard::JournalIndex::scan(path)
                    .map_err(|e| RunError::Resume(e.to_string()))?;
                let found = index.fingerprint.as_str();
                // A worker's journal begun by its supervisor (the worker died before it wrote
                // one) has no fingerprint yet.
                if found != fingerprint && !(found.is_empty() && opts.shard.is_some()) {
                    let (line, expected) = found
                        .lines()
                        .zip(fingerprint.lines())
                        .enumerate()
                        .find(|(_, (a, b))| a != b)
                        .map_or((found.lines().count() + 1, ""), |(i, (_, b))| (i + 1, b));
                    return Err(RunError::Resume(format!(
                        "{}:{line}: the journal is not of this run (expected `{}`); run without \
                         --resume to start scenario `{}` over",
                        path.display(),
                        expected.trim_start_matches("# "),
                        s.name
                    )));
                }
                cut_incomplete(path, &index)?;
                prior = index;
                eprintln!(
                    "note: scenario `{}`: resuming with {} of {} trials from {}",
                    s.name,
                    which.iter().filter(|t| prior.contains(**t)).count(),
                    which.len(),
                    path.display()
                );
            } else {
                let done = crate::shard::JournalIndex::scan(path).map_or(0, |index| index.chunks);
                fs::remove_file(path).map_err(io(path))?;
                eprintln!(
                    "note: scenario `{}`: removed the journal of an interrupted run ({done} \
                     trials) and started over; `cradle run --resume` continues one",
                    s.name
                );
            }
        }
        if let Some(path) = journal_path.as_ref() {
            if let Some(dir) = path.parent() {
                fs::create_dir_all(dir).map_err(io(dir))?;
            }
            if !path.exists() || fs::metadata(path).map_err(io(path))?.len() == 0 {
                fs::write(path, fingerprint.as_bytes()).map_err(io(path))?;
            }
        }
        let todo: Vec<u32> = which
            .iter()
            .copied()
            .filter(|t| !prior.contains(*t))
            .collect();
        let done_before = which.len() - todo.len();
        let journal = match &journal_path {
            Some(path) => Some(std::sync::Mutex::new(
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(path)
                    .map_err(io(path))?,
            )),
            None => None,
        };
        let journal_error: std::sync::Mutex<Option<std::io::Error>> = Default::default();
        bar.set_length(which.len() as u64);
        bar.inc(done_before as u64);
        // With a journal, the records are read back from it in trial order, a trial at a
        // time; without one (`cradle compare`, `cradle check`) they are kept in memory.
        let (in_memory, reference) = crate::algorithm::run_trials_streaming(
            model,
            plan,
            &s,
            &todo,
            opts.threads,
            &|(trial, extras), reference| {
                if let Some(file) = &journal {
                    use std::io::Write as _;
                    let chunk = crate::shard::journal_chunk(reference, trial, extras);
                    let mut f = file.lock().unwrap();
                    if let Err(e) = f.write_all(chunk.as_bytes()).and_then(|_| f.flush()) {
                        journal_error.lock().unwrap().get_or_insert(e);
                    }
                }
                bar.inc(1)
            },
            journal.is_none(),
        )
        .map_err(|source| RunError::Step {
            scenario: s.name.clone(),
            source: Box::new(source),
        })?;
        bar.finish_and_clear();
        drop(journal);
        if let (Some(e), Some(path)) = (journal_error.into_inner().unwrap(), &journal_path) {
            return Err(io(path)(e));
        }
        let bad_journal = |e: crate::shard::RecordsError| RunError::Resume(e.to_string());
        let (index, reference) = match &journal_path {
            Some(path) => {
                let index = crate::shard::JournalIndex::scan(path).map_err(bad_journal)?;
                let reference = match reference {
                    Some(r) => Some(r),
                    None => index.reference(path).map_err(bad_journal)?,
                };
                (Some((path, index)), reference)
            }
            None => (None, reference),
        };
        let in_memory = in_memory.into_iter();
        let estimate_names: Vec<String> = plan.estimates.iter().map(|(n, _)| n.clone()).collect();
        let dir = staging.folder(&s.name).map_err(io(&opts.out))?;
        let n_forces = plan.forces.len();
        let mut json = run_json(
            &s,
            model,
            plan,
            &opts.loop_settings,
            opts.threads,
            which.len(),
        );
        // The trials in trial order, from the journal or from memory.
        let mut records = TrialSource {
            which,
            at: 0,
            index: index.as_ref().map(|(p, i)| (p.as_path(), i)),
            file: None,
            in_memory,
        };
        if let Some(shard) = opts.shard {
            let mut w =
                stream::RecordsWriter::create(&dir.join(crate::shard::RECORDS), reference.as_ref())
                    .map_err(io(&dir))?;
            let mut kept = (Vec::new(), Vec::new());
            while let Some((t, e)) = records.next()? {
                w.push(&t, &e).map_err(io(&dir))?;
                if opts.keep_records {
                    kept.0.push(t);
                    kept.1.push(e);
                }
            }
            let tally = w.finish().map_err(io(&dir))?;
            tally.write_json(&mut json, &s);
            let manifest = serde_json::json!({
                "shard": shard.to_string(),
                "index": shard.index,
                "count": shard.count,
                "trials_total": s.trials,
                "scenario_columns": s.raw.iter().map(|(k, v)| [k, v]).collect::<Vec<_>>(),
                "header": header,
                "n_forces": n_forces,
                "estimate_names": estimate_names,
                "run": json,
            });
            let text = serde_json::to_string_pretty(&manifest).expect("json") + "\n";
            write_file(&dir, crate::shard::MANIFEST, text.as_bytes()).map_err(io(&dir))?;
            let _ = writeln!(
                table,
                "{} shard {shard}: {} of {} trials ({} failed); join the shards with `cradle merge`",
                s.name, tally.total, s.trials, tally.failed
            );
            staged.push(ScenarioResult {
                scenario: s,
                trials: kept.0,
                extras: kept.1,
                tally,
                estimate_names,
                skipped: plan.skipped.clone(),
                summary: Vec::new(),
                folder: PathBuf::new(),
            });
            continue;
        }
        json["reference_poses"] = reference_json(reference.as_ref());
        let mut w = stream::ScenarioWriter::new(
            &dir,
            &s,
            &header,
            n_forces,
            &estimate_names,
            opts.keep_records,
        )
        .map_err(io(&dir))?;
        while let Some((t, e)) = records.next()? {
            w.push(&t, &e).map_err(io(&dir))?;
        }
        let written = w.finish(json, opts.plots)?;
        table.push_str(&scenario_table(&s, &written.summary, &written.tally));
        let (trials, extras) = written.kept.unwrap_or_default();
        staged.push(ScenarioResult {
            scenario: s,
            trials,
            extras,
            tally: written.tally,
            estimate_names,
            skipped: plan.skipped.clone(),
            summary: written.summary,
            folder: PathBuf::new(),
        });
    }
    let results = commit(staging, staged).map_err(io(&opts.out))?;
    // The results are in place: their journals are no longer needed. (A shard process's
    // journals, elsewhere, are its supervisor's to remove after the merge.)
    if let Some(dir) = opts
        .journal
        .as_ref()
        .filter(|d| **d == opts.out.join(JOURNAL_DIR))
    {
        for r in &results {
            let path = crate::shard::journal_file(dir, &r.scenario.name);
            if path.exists() {
                fs::remove_file(&path).map_err(io(&path))?;
            }
        }
        // Only if it is empty (another scenario's journal may wait for a --resume).
        let _ = fs::remove_dir(dir);
    }
    Ok((results, table))
}

/// What `cradle merge` does, as options.
#[derive(Debug, Clone)]
pub struct MergeOptions {
    /// The output folders of the shards' `cradle run --shard K/N`.
    pub shards: Vec<PathBuf>,
    pub out: PathBuf,
    /// Draw each scenario's figures with this.
    pub plots: Option<DrawPlots>,
}

/// One shard of one scenario: its folder, manifest and the reference poses of its records.
struct ShardPart {
    folder: PathBuf,
    manifest: serde_json::Value,
    reference: Option<crate::algorithm::RunReference>,
}

impl ShardPart {
    fn records_path(&self) -> PathBuf {
        self.folder.join(crate::shard::RECORDS)
    }

    /// Its record file, opened for reading a trial at a time (its first line read).
    fn records(
        &self,
    ) -> Result<crate::shard::RecordsReader<std::io::BufReader<fs::File>>, RunError> {
        let path = self.records_path();
        let file = fs::File::open(&path)
            .map_err(|e| RunError::Merge(format!("{}: {e}", path.display())))?;
        crate::shard::RecordsReader::new(std::io::BufReader::with_capacity(1 << 16, file), &path)
            .map_err(|e| RunError::Merge(e.to_string()))
    }
}

/// Joins the shards of `cradle run --shard K/N` ([`crate::shard`]): checks that they belong
/// together and writes each scenario's results as one unsharded run would have (the same
/// trials.csv, summary.csv, fixation.csv, estimates.csv and plots, byte for byte); run.json
/// lists the shards in `merged_from`. The shards' record files are read side by side, a trial
/// at a time, so memory stays flat in the number of trials. Nothing is written if any check
/// fails.
pub fn merge(opts: &MergeOptions) -> Result<(Vec<ScenarioResult>, String), RunError> {
    use crate::shard::MANIFEST;
    let bad = |m: String| RunError::Merge(m);
    if opts.shards.is_empty() {
        return Err(bad("no shard folders given".into()));
    }
    // The scenarios of each folder: its subfolders with a shard manifest.
    let mut names_of = Vec::new();
    for f in &opts.shards {
        let entries = fs::read_dir(f).map_err(|e| bad(format!("{}: {e}", f.display())))?;
        let mut names: Vec<String> = Vec::new();
        for e in entries {
            let e = e.map_err(|e| bad(format!("{}: {e}", f.display())))?;
            // Hidden folders (staging, journals) are never a shard's results.
            let hidden = e.file_name().to_string_lossy().starts_with('.');
            if !hidden && e.path().join(MANIFEST).is_file() {
                names.push(e.file_name().to_string_lossy().into_owned());
            }
        }
        names.sort();
        if names.is_empty() {
            return Err(bad(format!(
                "{}: no shard results in it (no */{MANIFEST}; write them with `cradle run --shard K/N`)",
                f.display()
            )));
        }
        names_of.push(names);
    }
    for (f, names) in opts.shards.iter().zip(&names_of).skip(1) {
        if *names != names_of[0] {
            return Err(bad(format!(
                "{} has the scenarios {} but {} has {}",
                f.display(),
                names.join(", "),
                opts.shards[0].display(),
                names_of[0].join(", ")
            )));
        }
    }
    // Every scenario checked before anything is written.
    let mut merged = Vec::new();
    for name in &names_of[0] {
        let mut parts = Vec::new();
        for f in &opts.shards {
            let folder = f.join(name);
            let p = folder.join(MANIFEST);
            let text = fs::read_to_string(&p).map_err(|e| bad(format!("{}: {e}", p.display())))?;
            let manifest: serde_json::Value =
                serde_json::from_str(&text).map_err(|e| bad(format!("{}: {e}", p.display())))?;
            let mut part = ShardPart {
                folder,
                manifest,
                reference: None,
            };
            part.reference = part.records()?.reference;
            parts.push(part);
        }
        merged.push(merge_scenario(name, parts)?);
    }
    // In the order of the scenario table.
    merged.sort_by_key(|m| (m.scenario.origin.line, m.scenario.name.clone()));
    let mut staging = Staging::new(&opts.out, None).map_err(io(&opts.out))?;
    let mut staged = Vec::new();
    let mut table = String::new();
    for m in merged {
        let dir = staging.folder(&m.scenario.name).map_err(io(&opts.out))?;
        let s = &m.scenario;
        let fail = |message: String| RunError::Merge(format!("scenario `{}`: {message}", s.name));
        let mut w =
            stream::ScenarioWriter::new(&dir, s, &m.header, m.n_forces, &m.estimate_names, false)
                .map_err(io(&dir))?;
        // Trial t is in shard t mod N + 1 (crate::shard), the parts are in shard order.
        let count = m.parts.len() as u32;
        let mut readers = m
            .parts
            .iter()
            .map(ShardPart::records)
            .collect::<Result<Vec<_>, _>>()?;
        for t in 0..s.trials {
            let k = (t % count) as usize;
            let shard = crate::shard::Shard {
                index: k as u32 + 1,
                count,
            };
            let path = m.parts[k].records_path();
            match readers[k]
                .next_trial()
                .map_err(|e| RunError::Merge(e.to_string()))?
            {
                Some((r, e)) if r.trial == t => w.push(&r, &e).map_err(io(&dir))?,
                Some((r, _)) => {
                    return Err(fail(format!(
                        "{} holds trial {} where shard {shard} of {} trials has trial {t}",
                        path.display(),
                        r.trial,
                        s.trials
                    )))
                }
                None => {
                    return Err(fail(format!(
                        "{} ends before trial {t}, which shard {shard} of {} trials has",
                        path.display(),
                        s.trials
                    )))
                }
            }
        }
        for (k, r) in readers.iter_mut().enumerate() {
            if let Some((extra, _)) = r.next_trial().map_err(|e| RunError::Merge(e.to_string()))? {
                return Err(fail(format!(
                    "{} holds trial {} beyond the share of shard {}/{count} of {} trials",
                    m.parts[k].records_path().display(),
                    extra.trial,
                    k + 1,
                    s.trials
                )));
            }
        }
        let written = w.finish(m.json, opts.plots)?;
        table.push_str(&scenario_table(s, &written.summary, &written.tally));
        staged.push(ScenarioResult {
            scenario: m.scenario,
            trials: Vec::new(),
            extras: Vec::new(),
            tally: written.tally,
            estimate_names: m.estimate_names,
            skipped: m.skipped,
            summary: written.summary,
            folder: PathBuf::new(),
        });
    }
    let results = commit(staging, staged).map_err(io(&opts.out))?;
    Ok((results, table))
}

/// A scenario to merge from its shards, checked: the scenario, the CSV header, the number of
/// forces, the estimates' names, the bindings skipped, run.json without the trials' part,
/// and the shards in shard order.
struct Merged {
    scenario: Scenario,
    header: String,
    n_forces: usize,
    estimate_names: Vec<String>,
    skipped: Vec<(String, String)>,
    json: serde_json::Value,
    parts: Vec<ShardPart>,
}

/// Commits the staged folders and gives each result its folder.
fn commit(
    staging: Staging,
    mut staged: Vec<ScenarioResult>,
) -> std::io::Result<Vec<ScenarioResult>> {
    let folders = staging.commit()?;
    for (r, folder) in staged.iter_mut().zip(folders) {
        r.folder = folder;
    }
    Ok(staged)
}

/// Checks that the shards of scenario `name` belong together: every shard once, the same
/// scenario row, system, FMUs (SHA-256), settings and reference poses. (That each holds its
/// share of the trials, in order, is checked as they are read.)
fn merge_scenario(name: &str, mut parts: Vec<ShardPart>) -> Result<Merged, RunError> {
    let bad = |m: String| RunError::Merge(format!("scenario `{name}`: {m}"));
    let first = &parts[0];
    let m0 = &first.manifest;
    let count = m0["count"].as_u64().unwrap_or(0);
    // Every shard once.
    let mut seen: Vec<Option<&Path>> = vec![None; count as usize];
    for p in &parts {
        let (k, n) = (p.manifest["index"].as_u64(), p.manifest["count"].as_u64());
        let (Some(k), Some(n)) = (k, n) else {
            return Err(bad(format!(
                "{}: no shard index in {}",
                p.folder.display(),
                crate::shard::MANIFEST
            )));
        };
        if k == 0 || k > n {
            return Err(bad(format!(
                "{}: shard {k}/{n} in {} is not a shard (1 <= K <= N)",
                p.folder.display(),
                crate::shard::MANIFEST
            )));
        }
        if n != count {
            return Err(bad(format!(
                "{} is a shard of {n} but {} of {count}",
                p.folder.display(),
                first.folder.display()
            )));
        }
        let slot = &mut seen[(k - 1) as usize];
        if let Some(other) = slot {
            return Err(bad(format!(
                "{} and {} are both shard {k}/{n}",
                other.display(),
                p.folder.display()
            )));
        }
        *slot = Some(&p.folder);
    }
    let missing: Vec<String> = (1..=count)
        .filter(|k| seen[(*k - 1) as usize].is_none())
        .map(|k| format!("{k}/{count}"))
        .collect();
    if !missing.is_empty() {
        return Err(bad(format!("shard {} missing", missing.join(", "))));
    }
    // The same scenario, system, FMUs and settings in every shard.
    let fmus = |m: &serde_json::Value| -> Vec<(String, String)> {
        m["run"]["fmus"]
            .as_array()
            .map(|a| {
                a.iter()
                    .map(|f| {
                        (
                            f["component"].as_str().unwrap_or("").to_string(),
                            f["sha256"].as_str().unwrap_or("").to_string(),
                        )
                    })
                    .collect()
            })
            .unwrap_or_default()
    };
    for p in &parts[1..] {
        let m = &p.manifest;
        let differs = |what: &str| {
            bad(format!(
                "{} and {} differ in {what}",
                first.folder.display(),
                p.folder.display()
            ))
        };
        for key in [
            "scenario_columns",
            "trials_total",
            "n_forces",
            "estimate_names",
        ] {
            if m[key] != m0[key] {
                return Err(differs(key));
            }
        }
        for key in [
            "version",
            "step_size_s",
            "loop_tolerance_m",
            "loop_max_iterations",
            "optional_bindings_skipped",
        ] {
            if m["run"][key] != m0["run"][key] {
                return Err(differs(key));
            }
        }
        let (a, b) = (fmus(m0), fmus(m));
        if a != b {
            let which = a
                .iter()
                .zip(&b)
                .find(|(x, y)| x != y)
                .map_or("the list of FMUs".to_string(), |(x, _)| {
                    format!("the FMU of component `{}` (SHA-256)", x.0)
                });
            return Err(differs(&which));
        }
        if let (Some(x), Some(y)) = (&first.reference, &p.reference) {
            if format!("{x:?}") != format!("{y:?}") {
                return Err(differs("the reference poses"));
            }
        }
    }
    let total = m0["trials_total"].as_u64().unwrap_or(0) as u32;
    // The scenario, from its row as the table had it.
    let columns: Vec<(String, String)> = m0["scenario_columns"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|kv| {
                    (
                        kv[0].as_str().unwrap_or("").to_string(),
                        kv[1].as_str().unwrap_or("").to_string(),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    let mut csv_text = Vec::new();
    {
        let mut w = csv::Writer::from_writer(&mut csv_text);
        w.write_record(columns.iter().map(|(k, _)| k))
            .and_then(|_| w.write_record(columns.iter().map(|(_, v)| v)))
            .map_err(|e| bad(e.to_string()))?;
        w.flush().map_err(|e| bad(e.to_string()))?;
    }
    let file = PathBuf::from(m0["run"]["scenario_file"].as_str().unwrap_or(name));
    let mut s = crate::scenario::parse(&String::from_utf8_lossy(&csv_text), &file)
        .map_err(|e| bad(format!("its scenario row: {e}")))?
        .pop()
        .ok_or_else(|| bad("its scenario row is empty".into()))?;
    s.trials = total;
    s.origin.line = m0["run"]["scenario_line"].as_u64().unwrap_or(0);
    let mut json = m0["run"].clone();
    let reference = parts.iter().find_map(|p| p.reference);
    json["reference_poses"] = reference_json(reference.as_ref());
    json["threads"] = serde_json::Value::Null;
    json["workers"] = serde_json::Value::Null;
    json["merged_from"] = parts
        .iter()
        .map(|p| {
            serde_json::json!({
                "folder": p.folder.display().to_string(),
                "shard": p.manifest["shard"],
                "threads": p.manifest["run"]["threads"],
                "workers": p.manifest["run"]["workers"],
            })
        })
        .collect::<Vec<_>>()
        .into();
    let header = m0["header"].as_str().unwrap_or("").to_string();
    let n_forces = m0["n_forces"].as_u64().unwrap_or(0) as usize;
    let estimate_names: Vec<String> = m0["estimate_names"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|v| v.as_str().map(str::to_string))
                .collect()
        })
        .unwrap_or_default();
    let skipped: Vec<(String, String)> = m0["run"]["optional_bindings_skipped"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|v| v.as_str())
                .filter_map(|v| v.split_once('.'))
                .map(|(c, v)| (c.to_string(), v.to_string()))
                .collect()
        })
        .unwrap_or_default();
    parts.sort_by_key(|p| p.manifest["index"].as_u64());
    Ok(Merged {
        scenario: s,
        header,
        n_forces,
        estimate_names,
        skipped,
        json,
        parts,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lost_trial_goes_after_the_last_complete_chunk_of_the_journal() {
        // A worker of shard 1/2 runs trials 0 and 2 of a 4-trial scenario, in that order
        // (the shard's share, crate::shard). It finished trial 0 and died while writing the
        // next chunk: the supervisor cuts the half chunk off and records trial 2 as lost.
        let dir = tempfile::tempdir().unwrap();
        let table = dir.path().join("t.csv");
        fs::write(&table, "name,seed,trials,iterations\na,5,4,2\n").unwrap();
        let journals = dir.path().join("j");
        fs::create_dir(&journals).unwrap();
        let file = crate::shard::journal_file(&journals, "a");
        let s = &crate::scenario::load(&table).unwrap()[0];
        let record = |t: u32, cause: &str| {
            let seed = s.trial_seed(u64::from(t));
            let offsets = crate::algorithm::draw_body_offsets(seed, &s.body_offset_sd, s.fractions);
            crate::shard::lost_trial(t, seed, offsets, cause)
        };
        let first = crate::shard::journal_chunk(None, &record(0, "x"), &TrialExtras::default());
        fs::write(&file, format!("{first}{}", &first[..first.len() / 2])).unwrap();
        let opts = RunOptions {
            scenarios: table,
            system: PathBuf::new(),
            only: vec![],
            trials: None,
            threads: 1,
            out: PathBuf::new(),
            loop_settings: LoopSettings::default(),
            progress: false,
            plots: None,
            read_surface: None,
            load: Default::default(),
            shard: Some(crate::shard::Shard { index: 1, count: 2 }),
            journal: Some(journals),
            resume: true,
            cleanup: None,
            breadcrumb: None,
            keep_records: false,
        };
        assert_eq!(
            record_lost_trial(&opts, "the worker process died").unwrap(),
            Some(("a".to_string(), 2))
        );
        let lost = crate::shard::journal_chunk(
            None,
            &record(2, "the worker process died"),
            &TrialExtras::default(),
        );
        assert_eq!(fs::read_to_string(&file).unwrap(), format!("{first}{lost}"));
        // The share is complete: nothing was running.
        assert_eq!(record_lost_trial(&opts, "again").unwrap(), None);
    }
}
