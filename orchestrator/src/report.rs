//! Result files of a run: per scenario a folder `<out>/<scenario>/` with `trials.csv` (one row
//! per trial, fraction, iteration and ROI), `summary.csv` (one row per iteration), `run.json`
//! (provenance: program version, scenario row, every FMU's SHA-256 and GUID, the loop
//! settings, bindings skipped) and PNG plots (Figs. 7-3, 7-4, 7-8); and a summary table for
//! stdout.
//!
//! Nothing is written in place: [`Staging`] builds each scenario's folder under a hidden
//! temporary name in the output folder and [`Staging::commit`] renames all of them at the
//! end, so an error leaves no half-written results (only the previous ones, untouched).

use std::fmt::Write as _;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::algorithm::{LoopSettings, Plan, AXES};
use crate::csvio::py_repr;
use crate::execution::SystemModel;
use crate::observer::{IterationSummary, TrialExtras, TrialOutcome, TrialRecord};
use crate::scenario::Scenario;

pub mod compare;
pub mod plots;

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
    h
}

/// trials.csv: one row per (trial, fraction, iteration, ROI); a failed trial also gets one
/// row with its status and no values.
pub fn write_trials(
    out: &mut impl Write,
    header: &str,
    trials: &[TrialRecord],
    n_forces: usize,
) -> std::io::Result<()> {
    out.write_all(header.as_bytes())?;
    writeln!(out, "{}", trials_header(n_forces).join(","))?;
    for t in trials {
        let status = status_cell(t);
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
                writeln!(out, "{}", row.join(","))?;
            }
        }
        if t.iterations.is_empty() && !t.ok() {
            let mut row = vec![
                t.trial.to_string(),
                t.seed.to_string(),
                String::new(),
                String::new(),
                String::new(),
                status.clone(),
            ];
            row.resize(trials_header(n_forces).len(), String::new());
            writeln!(out, "{}", row.join(","))?;
        }
    }
    Ok(())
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

/// fixation.csv (Table 7-4): one row per (trial, fraction, sense of the moment) of the
/// fixation test; the skull's pose change under the moment and its largest rotation and
/// translation components (the 1D fixation errors).
pub fn write_fixation(
    out: &mut impl Write,
    header: &str,
    trials: &[TrialRecord],
    extras: &[TrialExtras],
    n_forces: usize,
) -> std::io::Result<()> {
    out.write_all(header.as_bytes())?;
    writeln!(out, "{}", fixation_header(n_forces).join(","))?;
    for (t, e) in trials.iter().zip(extras) {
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
            writeln!(out, "{}", row.join(","))?;
        }
    }
    Ok(())
}

/// estimates.csv (Fig. 7-9): one row per (trial, fraction) with the controller's
/// `estimated_*` outputs at the end of the fraction, and the patient's true neck length
/// scale and head mass of that fraction (Eq. 7-40).
pub fn write_estimates(
    out: &mut impl Write,
    header: &str,
    s: &Scenario,
    names: &[String],
    trials: &[TrialRecord],
    extras: &[TrialExtras],
) -> std::io::Result<()> {
    out.write_all(header.as_bytes())?;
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
    writeln!(out, "{}", h.join(","))?;
    for (t, e) in trials.iter().zip(extras) {
        let status = status_cell(t);
        for r in &e.estimates {
            let mut row = vec![
                t.trial.to_string(),
                t.seed.to_string(),
                r.fraction.to_string(),
                status.clone(),
                py_repr(s.patient.neck_length_scale),
                py_repr(s.patient.head_mass_at(r.fraction)),
                match e.failed_fractions.iter().find(|(f, _)| *f == r.fraction) {
                    Some((_, m)) => format!("\"failed: {}\"", m.replace('"', "'")),
                    None => "ok".to_string(),
                },
            ];
            row.extend(r.values.iter().map(|x| py_repr(*x)));
            writeln!(out, "{}", row.join(","))?;
        }
    }
    Ok(())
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
    trials: &[TrialRecord],
    extras: &[TrialExtras],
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
    let failed: Vec<serde_json::Value> = trials
        .iter()
        .filter_map(|t| match &t.outcome {
            TrialOutcome::Failed(m) => Some(serde_json::json!({"trial": t.trial, "reason": m})),
            TrialOutcome::Ok => None,
        })
        .collect();
    serde_json::json!({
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
        "workers": model.workers(threads).clamp(1, trials.len().max(1)),
        "once_per_process": model.once_per_process(),
        "trials": trials.len(),
        "failed_trials": failed,
        "failed_fractions": trials.iter().zip(extras).flat_map(|(t, e)| {
            e.failed_fractions.iter().map(move |(f, m)| serde_json::json!({"trial": t.trial, "fraction": f, "reason": m}))
        }).collect::<Vec<_>>(),
        "optional_bindings_skipped": plan.skipped.iter().map(|(c, v)| format!("{c}.{v}")).collect::<Vec<_>>(),
        "fixation": s.fixation.map(|f| {
            let (rot, tra, n) = crate::observer::fixation_summary(trials, extras);
            serde_json::json!({
                "moment": f.moment.as_str(),
                "magnitude_Nm": f.magnitude,
                "trials": n,
                "rotation_1d_rms_deg": rot,
                "translation_1d_rms_mm": tra,
            })
        }),
    })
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
}

impl Staging {
    pub fn new(out: &Path) -> std::io::Result<Staging> {
        fs::create_dir_all(out)?;
        Ok(Staging {
            out: out.to_path_buf(),
            pending: Vec::new(),
        })
    }

    /// A new hidden folder for scenario `name`, inside the output folder (same filesystem,
    /// so the final rename is atomic). Removed on drop unless committed.
    pub fn folder(&mut self, name: &str) -> std::io::Result<PathBuf> {
        let dir = tempfile::Builder::new()
            .prefix(&format!(".{name}.partial-"))
            .tempdir_in(&self.out)?;
        let p = dir.path().to_path_buf();
        self.pending.push((dir, name.to_string()));
        Ok(p)
    }

    /// Moves every staged folder to `<out>/<name>`, replacing an older result.
    pub fn commit(self) -> std::io::Result<Vec<PathBuf>> {
        let mut done = Vec::new();
        for (dir, name) in self.pending {
            let target = self.out.join(&name);
            let staged = dir.keep();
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
    /// Write the PNG plots.
    pub plots: bool,
    /// How the FMUs are loaded (where they are unpacked).
    pub load: crate::import::LoadOptions,
}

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
    pub trials: Vec<TrialRecord>,
    /// Per trial (same order): the fixation test and the parameter estimates.
    pub extras: Vec<TrialExtras>,
    /// Names of the controller's `estimated_*` outputs, the columns of the estimates.
    pub estimate_names: Vec<String>,
    /// Optional bindings the FMUs lack (component, variable), as in run.json.
    pub skipped: Vec<(String, String)>,
    pub summary: Vec<IterationSummary>,
    pub folder: PathBuf,
}

/// Loads, runs and writes every selected scenario; returns the results (after the folders
/// were committed) and the stdout table.
pub fn run(opts: &RunOptions) -> Result<(Vec<ScenarioResult>, String), RunError> {
    use crate::algorithm::{run_scenario_with_reference, Plan};
    use crate::scenario::CouchVariant;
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
    let load_err = |source| RunError::Load {
        system: opts.system.clone(),
        source: Box::new(source),
    };
    // Load every system (one per couch variant) and check every scenario's bindings before
    // running anything, so bad input fails at once.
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
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| RunError::Io { path, source }
    };
    let mut staging = Staging::new(&opts.out).map_err(io(&opts.out))?;
    let mut staged = Vec::new();
    let mut table = String::new();
    for s in scenarios {
        let (_, model, plan) = systems
            .iter_mut()
            .find(|(v, _, _)| *v == s.couch)
            .expect("loaded");
        plan.check_bindings(model, &s).map_err(load_err)?;
        let workers = model.workers(opts.threads).clamp(1, s.trials.max(1) as usize);
        if workers < opts.threads.min(s.trials as usize) {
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
                opts.threads.min(s.trials as usize)
            );
        }
        if let CouchVariant::Fmu(path) = &s.couch {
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
        let (results, reference) =
            run_scenario_with_reference(model, plan, &s, opts.threads, &|| bar.inc(1)).map_err(
                |source| RunError::Step {
                    scenario: s.name.clone(),
                    source: Box::new(source),
                },
            )?;
        let (trials, extras): (Vec<TrialRecord>, Vec<TrialExtras>) = results.into_iter().unzip();
        bar.finish_and_clear();
        let estimate_names: Vec<String> = plan.estimates.iter().map(|(n, _)| n.clone()).collect();
        let summary = crate::observer::summarise(&s, &trials);
        let dir = staging.folder(&s.name).map_err(io(&opts.out))?;
        let header = provenance_lines(&s, model);
        let n_forces = plan.forces.len();
        let mut buf = Vec::new();
        write_trials(&mut buf, &header, &trials, n_forces).map_err(io(&dir))?;
        write_file(&dir, "trials.csv", &buf).map_err(io(&dir))?;
        let mut buf = Vec::new();
        write_summary(&mut buf, &header, &summary).map_err(io(&dir))?;
        write_file(&dir, "summary.csv", &buf).map_err(io(&dir))?;
        if s.fixation.is_some() {
            let mut buf = Vec::new();
            write_fixation(&mut buf, &header, &trials, &extras, n_forces).map_err(io(&dir))?;
            write_file(&dir, "fixation.csv", &buf).map_err(io(&dir))?;
        }
        if s.fractions > 1 || s.parameter_estimation {
            let mut buf = Vec::new();
            write_estimates(&mut buf, &header, &s, &estimate_names, &trials, &extras)
                .map_err(io(&dir))?;
            write_file(&dir, "estimates.csv", &buf).map_err(io(&dir))?;
        }
        let mut json = run_json(
            &s,
            model,
            plan,
            &opts.loop_settings,
            opts.threads,
            &trials,
            &extras,
        );
        json["reference_poses"] = reference_json(reference.as_ref());
        let text = serde_json::to_string_pretty(&json).expect("json") + "\n";
        write_file(&dir, "run.json", text.as_bytes()).map_err(io(&dir))?;
        if opts.plots {
            crate::report::plots::write_all(&dir, &s, &trials, &summary).map_err(
                |(name, message)| RunError::Plot {
                    scenario: s.name.clone(),
                    name,
                    message,
                },
            )?;
        }
        let failed = trials.iter().filter(|t| !t.ok()).count();
        table.push_str(&summary_table(&s, &summary, failed));
        if let Some(f) = &s.fixation {
            let (rot, tra, n) = crate::observer::fixation_summary(&trials, &extras);
            let _ = writeln!(
                table,
                "  fixation ({} {:.2} N m, {n} trials): 1D RMS {rot:.3} deg, {tra:.3} mm",
                f.moment.as_str(),
                f.magnitude
            );
        }
        staged.push((
            s,
            trials,
            extras,
            estimate_names,
            plan.skipped.clone(),
            summary,
        ));
    }
    let folders = staging.commit().map_err(io(&opts.out))?;
    let results = staged
        .into_iter()
        .zip(folders)
        .map(
            |((scenario, trials, extras, estimate_names, skipped, summary), folder)| {
                ScenarioResult {
                    scenario,
                    trials,
                    extras,
                    estimate_names,
                    skipped,
                    summary,
                    folder,
                }
            },
        )
        .collect();
    Ok((results, table))
}
