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
//!
//! `run` holds `cradle run` and `check`, `merge` `cradle merge`, `files` what each result file
//! holds, `staging` the folders under construction.

use std::fmt::Write as _;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::algorithm::{LoopSettings, Plan, AXES};
use crate::execution::SystemModel;
use crate::observer::{IterationSummary, TrialExtras, TrialOutcome, TrialRecord};
use crate::scenario::Scenario;
use fmi_import::csvio::py_repr;

mod files;
mod merge;
mod run;
mod staging;
pub mod stream;

pub use files::{
    estimate_rows, estimates_header, fixation_header, fixation_rows, provenance_lines,
    reference_json, run_json, summary_table, trial_rows, trials_header, write_summary,
};
use merge::commit;
pub use merge::{merge, MergeOptions};
pub use run::{check, record_lost_trial, run};
pub use staging::{process_runs, write_file, Staging};

/// Draws a scenario's figures into its result folder from what [`stream`] gathered of its
/// trials and its summary rows; the error is (figure, why). The renderer is the caller's
/// (`cradle` draws Figs. 7-3, 7-4 and 7-8).
pub type DrawPlots =
    fn(&Path, &Scenario, &stream::PlotData, &[IterationSummary]) -> Result<(), (String, String)>;

pub use stream::Tally;

/// The program's version, recorded in every result.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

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

/// The scenarios of the table `file` named in `only` (every one when it is empty), in the
/// order of the table; a name the table lacks is an error that lists the ones it has.
pub fn load_only(file: &Path, only: &[String]) -> Result<Vec<Scenario>, RunError> {
    let mut scenarios = crate::scenario::load(file)?;
    for name in only {
        if !scenarios.iter().any(|s| &s.name == name) {
            return Err(RunError::NoSuchScenario {
                name: name.clone(),
                file: file.to_path_buf(),
                available: scenarios
                    .iter()
                    .map(|s| s.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
    }
    if !only.is_empty() {
        scenarios.retain(|s| only.contains(&s.name));
    }
    Ok(scenarios)
}

#[cfg(test)]
mod tests;
