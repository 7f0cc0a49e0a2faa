//! The `cradle` command line: inspect and simulate FMI 2.0 Co-Simulation FMUs.
//!
//! Errors are printed as one line (`error: <context>: <cause>: ...`) and exit with status 1.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};

use fmi_import::csvio;
use fmi_import::simulate::{simulate, SimulationOptions};
use fmi_import::{ExtractLimits, Extracted, Fmu, InstanceOptions};

/// cradle: FMI 2.0 Co-Simulation tools for the adaptive head-and-neck immobilisation device.
#[derive(Parser)]
#[command(
    name = "cradle",
    version,
    after_help = "Examples:\n  cradle inspect target/fmus/couch.fmu\n  cradle simulate lag.fmu --input in.csv --stop-time 2 --step 0.01 --output out.csv"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Where the FMUs are unpacked (`run` and `compare`).
#[derive(clap::Args, Clone)]
struct CacheArgs {
    /// Unpack FMUs into this cache folder, once per distinct .fmu file (keyed by its SHA-256),
    /// and reuse them on later runs. Default: $CRADLE_FMU_CACHE, else
    /// $XDG_CACHE_HOME/cradle/fmus, else ~/.cache/cradle/fmus. Entries unused for 30 days, and
    /// the least recently used beyond 64, are removed; the folder may be deleted at any time.
    #[arg(long, value_name = "DIR")]
    fmu_cache: Option<PathBuf>,
    /// Unpack every FMU into a fresh temporary folder instead, removed at exit.
    #[arg(long, conflicts_with = "fmu_cache")]
    no_fmu_cache: bool,
}

impl CacheArgs {
    /// The load options these flags ask for. A cache folder that cannot be created is
    /// reported on stderr and temporary folders are used instead (results do not depend on
    /// where the FMUs are unpacked).
    fn load_options(&self) -> fmi_import::LoadOptions {
        use fmi_import::{create_cache_dir, default_cache_dir, LoadOptions, Unpack};
        let dir = match (&self.fmu_cache, self.no_fmu_cache) {
            (_, true) => None,
            (Some(d), false) => Some(d.clone()),
            (None, false) => default_cache_dir(),
        };
        let unpack = match dir {
            None => Unpack::Temporary,
            Some(d) => match create_cache_dir(&d) {
                Ok(()) => Unpack::Cache(d),
                Err(e) => {
                    eprintln!(
                        "warning: cannot use the FMU cache folder {} ({e}); unpacking into temporary folders",
                        d.display()
                    );
                    Unpack::Temporary
                }
            },
        };
        LoadOptions {
            unpack,
            ..LoadOptions::default()
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Run scenarios/thesis.csv and write docs/validation.md: the thesis' figures (Tables 7-2,
    /// 7-3, 7-4; Figs. 7-3, 7-6, 7-9) beside ours, with a cause for each difference > 30 %,
    /// and (from scenarios/contact_sensitivity.csv) the contact model's sensitivity table.
    #[command(
        after_help = "Examples:\n  cradle compare --trials 20\n  cradle compare --trials 20 --no-sensitivity --doc /tmp/validation.md"
    )]
    Compare {
        /// Scenario table (the thesis cases).
        #[arg(long, default_value = "scenarios/thesis.csv")]
        scenarios: PathBuf,
        /// The system (SSP .ssd).
        #[arg(long, default_value = "scenarios/system.ssd")]
        system: PathBuf,
        /// Override every scenario's number of trials (1 ..= 1000000, see scenarios/README.md).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..=master::scenario::MAX_TRIALS as i64))]
        trials: Option<u32>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Output folder of the run's results.
        #[arg(long, default_value = "results")]
        out: PathBuf,
        /// The comparison document to write.
        #[arg(long, default_value = "docs/validation.md")]
        doc: PathBuf,
        /// Scenario table of the contact model's sensitivity (issue #15): pairs of rows
        /// `align_<variant>` (Table 7-2, Fig. 7-3) and `fix_<variant>` (Table 7-4), run after
        /// the thesis cases into <out>/sensitivity/ and tabulated in the document.
        #[arg(long, default_value = "scenarios/contact_sensitivity.csv")]
        sensitivity: PathBuf,
        /// Skip the sensitivity table (its section is left out of the document).
        #[arg(long)]
        no_sensitivity: bool,
        #[command(flatten)]
        cache: CacheArgs,
    },
    /// Run scenarios of the master algorithm (thesis Sec. 7-5, Algorithm 1) on the co-simulated
    /// system of an .ssd, write results/<scenario>/ and print a summary table.
    ///
    /// Each trial draws a body offset (Eq. 7-39) from its own seed, initialises every FMU of the
    /// system (the anatomy places the head by inverse kinematics; the controller starts from
    /// the reference input, Eq. 7-38) and runs the correction iterations, one communication
    /// step of 1 s each: controller -> couch -> anatomy + membranes (algebraic loop solved in
    /// the step by FMU-state rollback) -> X-ray -> controller. Trials run in parallel; results
    /// do not depend on --threads. Per scenario, results/<scenario>/ gets trials.csv,
    /// summary.csv, run.json (FMU SHA-256 and GUIDs, scenario row, version) and PNG plots;
    /// all folders are written at the end, none on error.
    #[command(
        after_help = "Examples:\n  cradle run\n  cradle run --only two_roi_fc_ob --trials 20 --threads 2\n  cradle run --scenarios scenarios/smoke.csv --out /tmp/results"
    )]
    Run {
        /// Scenario table (columns: scenarios/README.md).
        #[arg(long, default_value = "scenarios/thesis.csv")]
        scenarios: PathBuf,
        /// The system: an SSP .ssd (FMU sources relative to its folder) or an .ssp archive.
        #[arg(long, default_value = "scenarios/system.ssd")]
        system: PathBuf,
        /// Run only this scenario (repeatable, or comma-separated).
        #[arg(long, value_delimiter = ',')]
        only: Vec<String>,
        /// Override every scenario's number of trials (1 ..= 1000000, see scenarios/README.md).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..=master::scenario::MAX_TRIALS as i64))]
        trials: Option<u32>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Output folder; each scenario writes <out>/<name>/.
        #[arg(long, default_value = "results")]
        out: PathBuf,
        /// Tolerance on the compressions for the algebraic loop [m].
        #[arg(long, default_value_t = 1e-12)]
        loop_tolerance: f64,
        /// Most tries of the algebraic loop per step.
        #[arg(long, default_value_t = 50)]
        loop_max_iterations: u32,
        /// Exit with status 1 (after writing every result) when a scenario loses more than
        /// this share of its trials (0..1), or all of them. With --shard it is left to
        /// `cradle merge`.
        #[arg(long, default_value_t = 0.5, value_name = "SHARE")]
        max_failed_share: f64,
        /// Do not write the PNG plots. (A shard writes none: give it to `cradle merge`.)
        #[arg(long)]
        no_plots: bool,
        #[command(flatten)]
        judging: JudgingArgs,
        /// Run only shard K of N: trials K-1, K-1+N, K-1+2N, ... of each scenario, and write
        /// the shard's files (shard.json, records.txt) instead of the results. Run the N
        /// shards anywhere (other processes or machines, same FMUs), then `cradle merge`:
        /// the results equal one unsharded run's, byte for byte.
        #[arg(long, value_name = "K/N", value_parser = master::shard::Shard::parse)]
        shard: Option<master::shard::Shard>,
        /// Run the trials in N processes of this program (shards 1/N..N/N, merged at the end
        /// as `cradle merge` does; --threads is shared out among them): the same results as
        /// one process. Each process holds its own instances of every FMU, so an FMU that
        /// can be instantiated only once per process runs N at a time, and an FMU that
        /// crashes takes one process down, reported, not this one.
        #[arg(long, value_name = "N", conflicts_with = "shard")]
        processes: Option<u32>,
        /// Run every trial in a worker process under a supervisor (--processes workers, else
        /// one per thread, each on one thread): a worker that crashes, calls exit() or runs
        /// past --trial-timeout costs the trial it was running, which is recorded as failed
        /// with the cause (signal or exit status); the worker is replaced and the run goes on.
        /// The results are those of an in-process run, byte for byte, but for lost trials.
        #[arg(long, conflicts_with = "shard")]
        isolate: bool,
        /// With --isolate: the longest a worker may go without finishing a trial (its first
        /// one includes loading the FMUs) before it is killed and the trial recorded as failed.
        #[arg(
            long,
            value_name = "SECONDS",
            default_value_t = 60.0,
            requires = "isolate"
        )]
        trial_timeout: f64,
        /// (Worker processes of --isolate) append each finished trial to <DIR>/<scenario>.journal
        /// and take the trials already there from it.
        #[arg(long, value_name = "DIR", hide = true, requires = "shard")]
        journal: Option<PathBuf>,
        /// (Worker processes of --isolate) record every FMI call in this file, for the
        /// supervisor to name when the worker dies.
        #[arg(long, value_name = "FILE", hide = true, requires = "journal")]
        breadcrumb: Option<PathBuf>,
        /// Continue a run that was interrupted (killed, SIGINT, SIGTERM, a crash): every
        /// finished trial is journaled in <out>/.cradle-journal/ as it ends; with --resume the
        /// trials there are taken and only the others run, after checking that the journal is
        /// of this run (the same scenario row, FMUs by SHA-256, loop settings, trial count,
        /// --processes). The results equal an uninterrupted run's, byte for byte. Without
        /// --resume an earlier journal is removed and the run starts over.
        #[arg(long)]
        resume: bool,
        #[command(flatten)]
        cache: CacheArgs,
    },
    /// Check a system and scenario table without running a trial (e.g. after swapping in a
    /// vendor's FMU).
    ///
    /// Does everything `cradle run` does before its first correction iteration, for each
    /// selected scenario: loads every FMU the scenarios need (a scenario's `couch` column
    /// included), checks the wiring of the .ssd (units, types, causalities), the scenario's
    /// bindings, instantiates every component and initialises the system for the first trial
    /// (planning step included). Prints each system's components with their SHA-256 and the
    /// capabilities that change how they are run, and per scenario the workers a run would use
    /// and the optional parameters the FMUs lack. A scenario with its own `surface` first gets,
    /// per actuator, whether its axis meets the surface at rest and where (docs/surface.md).
    /// Exit status 1 with a one-line error at the first problem. Writes nothing.
    #[command(
        after_help = "Examples:\n  cradle check\n  cradle check --scenarios my_table.csv --only vendor_row"
    )]
    Check {
        /// Scenario table (columns: scenarios/README.md).
        #[arg(long, default_value = "scenarios/thesis.csv")]
        scenarios: PathBuf,
        /// The system: an SSP .ssd (FMU sources relative to its folder) or an .ssp archive.
        #[arg(long, default_value = "scenarios/system.ssd")]
        system: PathBuf,
        /// Check only this scenario (repeatable, or comma-separated).
        #[arg(long, value_delimiter = ',')]
        only: Vec<String>,
        /// Worker threads a run would ask for (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        #[command(flatten)]
        cache: CacheArgs,
    },
    /// Join the shards of `cradle run --shard K/N` into the results of one run.
    ///
    /// Checks that the shards belong together (the same scenario rows, settings and FMUs by
    /// SHA-256; every shard and every trial exactly once) and writes <out>/<scenario>/ as
    /// `cradle run` would have: trials.csv, summary.csv, fixation.csv, estimates.csv and the
    /// plots are byte for byte those of an unsharded run; run.json lists the shards under
    /// `merged_from`. Nothing is written if a check fails. Needs no FMUs.
    #[command(
        after_help = "Example:\n  cradle run --only two_roi_fc_ob --shard 1/2 --out /tmp/s1 &\n  cradle run --only two_roi_fc_ob --shard 2/2 --out /tmp/s2\n  cradle merge /tmp/s1 /tmp/s2 --out results"
    )]
    Merge {
        /// The shards' output folders (each holds <scenario>/shard.json and records.txt).
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// Output folder; each scenario writes <out>/<name>/.
        #[arg(long, default_value = "results")]
        out: PathBuf,
        /// Do not write the PNG plots.
        #[arg(long)]
        no_plots: bool,
        /// Exit with status 1 (after writing every result) when a scenario lost more than this
        /// share of its trials (0..1), or all of them.
        #[arg(long, default_value_t = 0.5, value_name = "SHARE")]
        max_failed_share: f64,
        #[command(flatten)]
        judging: JudgingArgs,
    },
    /// Print an FMU's model information and its variables (like `fmpy info`).
    #[command(after_help = "Example:\n  cradle inspect target/fmus/couch.fmu")]
    Inspect {
        /// The .fmu file.
        fmu: PathBuf,
    },
    /// Simulate one Co-Simulation FMU with FMPy's input-CSV and recording semantics.
    ///
    /// Inputs are read from a CSV file whose first column is time; continuous Real inputs are
    /// interpolated linearly, discrete ones (Integer, Boolean, discrete Real) are held; a
    /// repeated time is a discontinuity. The communication points are start + n*step. The
    /// result has one row at the start time after initialization, then one after each step,
    /// and holds all outputs unless --record says otherwise.
    #[command(
        after_help = "Example:\n  cradle simulate lag.fmu --input in.csv --stop-time 2 --step 0.01 --output out.csv --param tau=0.5"
    )]
    Simulate {
        /// The .fmu file.
        fmu: PathBuf,
        /// Input CSV (first column time, then one column per input or tunable parameter).
        #[arg(long)]
        input: Option<PathBuf>,
        /// Start time [s] (default: the FMU's DefaultExperiment, else 0).
        #[arg(long)]
        start_time: Option<f64>,
        /// Stop time [s] (default: the FMU's DefaultExperiment, else start + 1).
        #[arg(long)]
        stop_time: Option<f64>,
        /// Communication step size [s] (FMPy's --output-interval; default as FMPy chooses).
        #[arg(long)]
        step: Option<f64>,
        /// Relative tolerance passed to fmi2SetupExperiment.
        #[arg(long)]
        relative_tolerance: Option<f64>,
        /// Result CSV (written only if the whole simulation succeeds).
        #[arg(long)]
        output: PathBuf,
        /// Start value NAME=VALUE (repeatable); a Real may carry its unit or a display unit,
        /// e.g. --param "x0=40 mm".
        #[arg(long = "param", value_name = "NAME=VALUE")]
        params: Vec<String>,
        /// Variables to record, comma-separated (default: all outputs).
        #[arg(long, value_delimiter = ',')]
        record: Option<Vec<String>>,
        /// Ask the FMU to log (loggingOn) and print its messages to stderr.
        #[arg(long)]
        verbose: bool,
    },
    /// Actuator design (thesis Ch. 5): figures, Table 5-4 and the Section 5-6 optimisation.
    Actuator {
        #[command(subcommand)]
        command: studies::actuator::ActuatorCommand,
    },
    /// Run a study on a Slurm cluster (sbatch): an array job of shards, then their merge.
    Slurm {
        #[command(subcommand)]
        command: SlurmCommand,
    },
    /// SSP archives (.ssp): the system, its FMUs and parameter sets in one file, as FMI
    /// toolchains exchange them. `cradle run --system X.ssp` runs one.
    Ssp {
        #[command(subcommand)]
        command: SspCommand,
    },
}

#[derive(Subcommand)]
enum SspCommand {
    /// Write an SSP 1.0 archive: SystemStructure.ssd (the system, its FMU sources rewritten
    /// to resources/), every FMU, and resources/<scenario>.ssv per scenario row with the FMU
    /// parameters the row sets (by SSP's system-level names, component.variable) and those
    /// this master sets at the start of each trial (the X-ray's registration reference, the
    /// controller's planned reference, its initial pistons); the seeds and the body offset,
    /// which change from trial to trial, are left out. `cradle run --system X.ssp` on it gives
    /// the results of the system it was made from.
    ///
    /// With --plant: the variant for masters that do not solve algebraic loops (FMPy's
    /// simulate_ssp, most SSP tools): the anatomy and its eight membranes replaced by one
    /// Plant.fmu, which solves their loop inside each step; names `anatomy.V` -> `plant.V`,
    /// `membrane_i.V` -> `plant.V_i` (`plant.membrane_gap_i`). cradle's own master runs the
    /// separate FMUs (cradle run does not take the plant variant).
    #[command(
        after_help = "Examples:\n  cradle ssp export --out cradle.ssp\n  cradle run --system cradle.ssp --only two_roi_fc_ob\n  cradle ssp export --plant --out cradle-plant.ssp   # for a generic master"
    )]
    Export {
        /// The system (SSP .ssd).
        #[arg(long, default_value = "scenarios/system.ssd")]
        system: PathBuf,
        /// Scenario table: one parameter set per row.
        #[arg(long, default_value = "scenarios/thesis.csv")]
        scenarios: PathBuf,
        /// Only these rows (repeatable, or comma-separated).
        #[arg(long, value_delimiter = ',')]
        only: Vec<String>,
        /// The archive to write (replaced atomically).
        #[arg(long)]
        out: PathBuf,
        /// Write the plant variant (Plant.fmu in place of the anatomy and the membranes).
        #[arg(long)]
        plant: bool,
        /// The Plant.fmu of --plant [default: Plant.fmu beside the anatomy's FMU].
        #[arg(long, requires = "plant")]
        plant_fmu: Option<PathBuf>,
    },
}

/// The requirement verdicts of `cradle run` and `cradle merge`.
#[derive(clap::Args, Debug, Clone)]
struct JudgingArgs {
    /// Judge every scenario on this requirements table (columns: id, text, quantity,
    /// statistic, iteration, threshold, source; see scenarios/requirements.csv) and write
    /// <out>/requirements.csv with a verdict line per scenario on stdout. `cradle run`'s
    /// default: requirements.csv beside the scenario table, if there is one.
    #[arg(long, value_name = "FILE")]
    requirements: Option<PathBuf>,
    /// Exit with status 3 (after writing every result) when a scenario fails a requirement.
    #[arg(long)]
    require: bool,
}

/// A requirements table to judge the results on, and whether a miss is an error.
struct Judging {
    table: Option<master::requirements::Requirements>,
    require: bool,
}

impl JudgingArgs {
    /// The table (read and checked now, before anything runs): the one given, else for
    /// `cradle run` requirements.csv beside the scenario table.
    fn load(&self, beside: Option<&Path>) -> Result<Judging> {
        let path = match (&self.requirements, beside) {
            (Some(p), _) => Some(p.clone()),
            (None, Some(table)) => Some(
                table
                    .parent()
                    .unwrap_or(Path::new("."))
                    .join(master::requirements::VERDICTS),
            )
            .filter(|p| p.is_file()),
            (None, None) => None,
        };
        let table = match path {
            Some(p) => Some(master::requirements::Requirements::load(&p)?),
            None => None,
        };
        if self.require && table.is_none() {
            bail!("--require needs a requirements table (--requirements FILE)");
        }
        Ok(Judging {
            table,
            require: self.require,
        })
    }
}

/// After the results are written: the requirement verdicts (<out>/requirements.csv and stdout),
/// the page <out>/index.html, then the exit-status rules: too many failed trials (status 1), a requirement missed with
/// --require (status 3).
fn finish_results(
    results: &[master::report::ScenarioResult],
    out: &Path,
    judging: &Judging,
    max_failed_share: f64,
) -> Result<()> {
    let mut missed = Vec::new();
    let mut judgements = Vec::new();
    if let Some(table) = &judging.table {
        let (lines, failed, all) = master::requirements::write_verdicts(results, table, out)
            .with_context(|| {
                format!(
                    "cannot write {}",
                    out.join(master::requirements::VERDICTS).display()
                )
            })?;
        print!("{lines}");
        println!(
            "wrote {}",
            out.join(master::requirements::VERDICTS).display()
        );
        missed = failed;
        judgements = all;
    }
    // The page to open: every scenario of the run, its verdicts, plots and provenance.
    let command_line = std::env::args()
        .map(|a| {
            if !a.is_empty()
                && a.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c))
            {
                a
            } else {
                format!("'{}'", a.replace('\'', "'\\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ");
    let verdicts = judging.table.as_ref().map(|t| (t, judgements.as_slice()));
    let page = cradle::html::write(results, verdicts, &command_line, out)
        .with_context(|| format!("cannot write {}", out.join("index.html").display()))?;
    println!("wrote {}", page.display());
    master::report::failure_gate(results, max_failed_share).map_err(anyhow::Error::msg)?;
    if judging.require && !missed.is_empty() {
        return Err(master::requirements::RequirementsMissed {
            scenarios: missed,
            file: out.join(master::requirements::VERDICTS),
        }
        .into());
    }
    Ok(())
}

/// The options of `cradle slurm submit`.
#[derive(clap::Args)]
struct SubmitArgs {
    /// Scenario table (CSV), as for `cradle run`.
    #[arg(long, default_value = "scenarios/thesis.csv")]
    scenarios: PathBuf,
    /// System structure (.ssd).
    #[arg(long, default_value = "scenarios/system.ssd")]
    system: PathBuf,
    /// Study folder: shards/, results/ and slurm/ are made in it (on a file system every
    /// node sees).
    #[arg(long)]
    out: PathBuf,
    /// Array tasks, one shard each (1 ..= 10000).
    #[arg(long)]
    tasks: u32,
    /// Run only these scenarios (as `cradle run --only`).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Override every scenario's number of trials.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=master::scenario::MAX_TRIALS as i64))]
    trials: Option<u32>,
    /// Slurm partition of both jobs.
    #[arg(long)]
    partition: Option<String>,
    /// Time limit of each array task (Slurm's format, e.g. 2:00:00).
    #[arg(long)]
    time: Option<String>,
    /// CPUs (cradle threads) per array task.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1024))]
    cpus_per_task: u32,
    /// Memory of each array task (e.g. 4G).
    #[arg(long)]
    mem: Option<String>,
    /// Another #SBATCH option for both jobs (repeatable), e.g. --sbatch-arg=--qos=long.
    #[arg(long, value_name = "OPTION", allow_hyphen_values = true)]
    sbatch_arg: Vec<String>,
    /// The merge writes no PNG plots.
    #[arg(long)]
    no_plots: bool,
    #[command(flatten)]
    judging: JudgingArgs,
}

#[derive(Subcommand)]
enum SlurmCommand {
    /// Write and submit the array job (task K runs shard K/N of every scenario into
    /// <out>/shards/K, resuming from its journal when it is requeued or rerun) and the merge
    /// job (after every task succeeded: `cradle merge` into <out>/results, the results of one
    /// `cradle run` of the table, byte for byte). The scripts stay in <out>/slurm/ to read or
    /// adapt; the tasks' logs go to <out>/slurm/logs/. Prints the job ids.
    #[command(
        after_help = "Example:\n  cradle slurm submit --scenarios scenarios/thesis.csv --out /scratch/study --tasks 20 --time 2:00:00 --partition short\n  squeue -u $USER            # watch the jobs\n  ls /scratch/study/results  # the merged results, once the merge job ran"
    )]
    Submit(Box<SubmitArgs>),
    /// Which shards of a submitted study are done, queued (with Slurm's state) or missing
    /// (failed, cancelled, never run), with the trials each has journaled; and, if any is
    /// missing, the command that resubmits only those and re-points the merge.
    Status {
        /// The study folder given to `cradle slurm submit --out`.
        out: PathBuf,
    },
    /// Resubmit the missing shards of a study (they resume from their journals) and replace
    /// the merge job by one that waits for them.
    Resubmit {
        /// The study folder given to `cradle slurm submit --out`.
        out: PathBuf,
    },
}

fn run_slurm(command: &SlurmCommand) -> Result<()> {
    let tool = |name: &str| {
        master::slurm::find_on_path(name).with_context(|| {
            format!("{name} is not on PATH: `cradle slurm` needs a Slurm client (install slurm-client, or run it on the cluster's login node)")
        })
    };
    let missing_of = |out: &Path| -> Result<(master::slurm::Study, Vec<master::slurm::TaskState>)> {
        Ok(master::slurm::status(out, &tool("squeue")?)?)
    };
    let command = match command {
        SlurmCommand::Status { out } => {
            let (study, states) = missing_of(out)?;
            println!(
                "study {} ({} tasks; array jobs {}; merge job {}):",
                out.display(),
                study.tasks,
                study.array_jobs.join(", "),
                study.merge_job
            );
            let mut missing = Vec::new();
            for (k, state, journaled) in &states {
                let what = match state {
                    master::slurm::ShardState::Done => "done".to_string(),
                    master::slurm::ShardState::Queued(s) => s.to_lowercase(),
                    master::slurm::ShardState::Missing => {
                        missing.push(*k);
                        "missing (failed, cancelled or not run)".to_string()
                    }
                };
                println!(
                    "  shard {k}/{}: {what}; {journaled} trials journaled",
                    study.tasks
                );
            }
            if out.join("results").is_dir() {
                println!("merged results: {}", out.join("results").display());
            }
            if !missing.is_empty() {
                println!(
                    "resubmit the {} missing shard(s) and re-point the merge: cradle slurm resubmit {}",
                    missing.len(),
                    out.display()
                );
            }
            return Ok(());
        }
        SlurmCommand::Resubmit { out } => {
            let (_, states) = missing_of(out)?;
            let missing: Vec<u32> = states
                .iter()
                .filter(|(_, s, _)| *s == master::slurm::ShardState::Missing)
                .map(|(k, _, _)| *k)
                .collect();
            match master::slurm::resubmit(out, &missing, &tool("sbatch")?)? {
                None => println!("no shard is missing: nothing resubmitted"),
                Some((array, merge)) => println!(
                    "resubmitted shard(s) {} as array job {array} (they resume from their journals); merge job {merge} waits for them",
                    missing
                        .iter()
                        .map(u32::to_string)
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            }
            return Ok(());
        }
        SlurmCommand::Submit(args) => args,
    };
    let SubmitArgs {
        scenarios,
        system,
        out,
        tasks,
        only,
        trials,
        partition,
        time,
        cpus_per_task,
        mem,
        sbatch_arg,
        no_plots,
        judging,
    } = &**command;
    if !(1..=10000).contains(tasks) {
        bail!("--tasks must be at least 1 and at most 10000, not {tasks}; nothing written");
    }
    let sbatch = master::slurm::find_on_path("sbatch").context(
        "sbatch is not on PATH: `cradle slurm submit` needs a Slurm client (install slurm-client, \
         or run it on the cluster's login node); nothing written",
    )?;
    // Every path absolute: the jobs run elsewhere, from another folder.
    let absolute = |p: &Path, what: &str| -> Result<PathBuf> {
        std::fs::canonicalize(p).with_context(|| format!("{what} {}", p.display()))
    };
    let scenarios = absolute(scenarios, "scenario table")?;
    let system = absolute(system, "system")?;
    // The requirements table, checked now; the merge job judges the results on it.
    let requirements = match judging.load(Some(&scenarios))?.table {
        Some(t) => Some(absolute(&t.file, "requirements table")?),
        None => None,
    };
    // The table must be good before anything is submitted.
    let table = load_table(&scenarios)?;
    for name in only {
        if !table.iter().any(|s| &s.name == name) {
            bail!(
                "--only {name}: no such scenario in {}; nothing written",
                scenarios.display()
            );
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot write {}", out.display()))?;
    let out = absolute(out, "study folder")?;
    let opts = master::slurm::SubmitOptions {
        cradle: std::env::current_exe().context("cannot find this program for the jobs")?,
        scenarios,
        system,
        out: out.clone(),
        tasks: *tasks,
        only: only.clone(),
        trials: *trials,
        partition: partition.clone(),
        time: time.clone(),
        cpus_per_task: *cpus_per_task,
        mem: mem.clone(),
        sbatch_args: sbatch_arg.clone(),
        no_plots: *no_plots,
        requirements,
        require: judging.require,
        sbatch,
        scenario_names: table
            .iter()
            .filter(|s| only.is_empty() || only.contains(&s.name))
            .map(|s| s.name.clone())
            .collect(),
    };
    let s = master::slurm::submit(&opts)?;
    println!(
        "submitted array job {} ({tasks} tasks: shard K/{tasks} into {}/K; script {})",
        s.array,
        out.join("shards").display(),
        s.array_script.display()
    );
    println!(
        "submitted merge job {} (once every task succeeded: into {}; script {})",
        s.merge,
        out.join("results").display(),
        s.merge_script.display()
    );
    println!(
        "watch: squeue -j {},{}; logs: {}",
        s.array,
        s.merge,
        out.join("slurm").join("logs").display()
    );
    Ok(())
}

fn inspect(path: &Path) -> Result<()> {
    let ex = Extracted::open(path, ExtractLimits::default())
        .with_context(|| format!("cannot inspect FMU '{}'", path.display()))?;
    print!(
        "{}",
        cradle::inspect::fmu_info(&ex.model_description, &ex.platforms())
    );
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn run_simulate(
    path: &Path,
    input: Option<&Path>,
    start_time: Option<f64>,
    stop_time: Option<f64>,
    step: Option<f64>,
    relative_tolerance: Option<f64>,
    output: &Path,
    params: &[String],
    record: Option<Vec<String>>,
    verbose: bool,
) -> Result<()> {
    let mut start_values = Vec::new();
    for p in params {
        let Some((name, value)) = p.split_once('=') else {
            bail!("--param '{p}' is not of the form NAME=VALUE");
        };
        start_values.push((name.trim().to_string(), value.to_string()));
    }
    if let (Some(a), Some(b)) = (start_time, stop_time) {
        if b < a {
            bail!("--stop-time {b} is before --start-time {a}");
        }
    }
    let signals = match input {
        Some(p) => Some(csvio::read_signals(p).context("bad input file")?),
        None => None,
    };
    let fmu = Fmu::load(path).with_context(|| format!("cannot load FMU '{}'", path.display()))?;
    let options = SimulationOptions {
        start_time,
        stop_time,
        output_interval: step,
        relative_tolerance,
        start_values,
        input: signals,
        output: record,
        instance: InstanceOptions {
            logging_on: verbose,
            verbose,
            sink: None,
            breadcrumb: None,
        },
    };
    let result = simulate(&fmu, &options)
        .with_context(|| format!("simulation of '{}' failed", path.display()))?;
    csvio::write_result_file(output, &result)
        .with_context(|| format!("cannot write '{}'", output.display()))?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn run_master(
    scenarios: &Path,
    system: &Path,
    only: &[String],
    trials: Option<u32>,
    threads: Option<usize>,
    out: &Path,
    loop_tolerance: f64,
    loop_max_iterations: u32,
    max_failed_share: f64,
    no_plots: bool,
    judging: &JudgingArgs,
    sharding: Sharding,
    cache: &CacheArgs,
    cleanup: &master::report::Cleanup,
) -> Result<()> {
    use std::io::IsTerminal;
    let Sharding {
        shard,
        processes,
        isolate,
        journal,
        resume,
        breadcrumb,
    } = sharding;
    if loop_tolerance.is_nan() || loop_tolerance <= 0.0 {
        bail!("--loop-tolerance must be > 0, not {loop_tolerance}");
    }
    if loop_max_iterations == 0 {
        bail!("--loop-max-iterations must be at least 1 (every trial would fail)");
    }
    check_share(max_failed_share)?;
    if trials == Some(0) {
        bail!("--trials must be at least 1");
    }
    if no_plots && shard.is_some() {
        bail!(
            "--no-plots has no effect with --shard: a shard writes its records, not plots; \
             give --no-plots to `cradle merge`, which draws them"
        );
    }
    if shard.is_some() && (judging.requirements.is_some() || judging.require) {
        bail!(
            "--requirements and --require have no effect with --shard: a shard's share is not \
             the result; give them to `cradle merge`, which judges it"
        );
    }
    // A shard is judged by its merge.
    let judging = if shard.is_some() {
        Judging {
            table: None,
            require: false,
        }
    } else {
        judging.load(Some(scenarios))?
    };
    let threads = match threads {
        Some(0) => bail!("--threads must be at least 1"),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    if let Some(timeout) = isolate {
        if !(timeout.is_finite() && timeout > 0.0) {
            bail!("--trial-timeout must be a number of seconds > 0, not {timeout}");
        }
        let n = match processes {
            Some(0) => bail!("--processes must be at least 1"),
            Some(n) => n,
            None => threads as u32,
        };
        let child_args = ChildArgs {
            scenarios,
            system,
            only,
            trials,
            threads: 1,
            loop_tolerance,
            loop_max_iterations,
            cache,
        };
        let timeout = std::time::Duration::from_secs_f64(timeout);
        let journals = worker_journals(out, "isolate", n, resume)?;
        let ends = Ends {
            out,
            no_plots,
            max_failed_share,
            judging: &judging,
            journals: &journals,
            cleanup,
        };
        return run_isolated(&child_args, n, &ends, timeout);
    }
    match processes {
        Some(0) => bail!("--processes must be at least 1"),
        Some(n) if n > 1 => {
            let child_args = ChildArgs {
                scenarios,
                system,
                only,
                trials,
                threads: (threads / n as usize).max(1),
                loop_tolerance,
                loop_max_iterations,
                cache,
            };
            let journals = worker_journals(out, "processes", n, resume)?;
            let ends = Ends {
                out,
                no_plots,
                max_failed_share,
                judging: &judging,
                journals: &journals,
                cleanup,
            };
            return run_in_processes(&child_args, n, &ends);
        }
        _ => {}
    }
    let opts = master::report::RunOptions {
        read_surface: Some(studies::surface::read),
        scenarios: scenarios.to_path_buf(),
        system: system.to_path_buf(),
        only: only.to_vec(),
        trials,
        threads,
        out: out.to_path_buf(),
        loop_settings: master::algorithm::LoopSettings {
            tolerance: loop_tolerance,
            max_iterations: loop_max_iterations,
        },
        progress: std::io::stderr().is_terminal(),
        plots: (!no_plots).then_some(cradle::plots::write_all as master::report::DrawPlots),
        load: cache.load_options(),
        shard,
        // A worker's journal folder (given by its supervisor, which resumes it always), else
        // the output folder's.
        resume: resume || journal.is_some(),
        journal: Some(journal.unwrap_or_else(|| out.join(master::report::JOURNAL_DIR))),
        cleanup: Some(cleanup.clone()),
        breadcrumb,
        keep_records: false,
    };
    let (results, table) = master::report::run(&opts)?;
    print!("{table}");
    for r in &results {
        println!("wrote {}", r.folder.display());
    }
    // A shard's share is its part of the trials: `cradle merge` judges the whole.
    if opts.shard.is_none() {
        finish_results(&results, out, &judging, max_failed_share)?;
    }
    Ok(())
}

/// How a child process ended, for a message: its exit status, or the signal that killed it
/// by number and name (`signal 11 (SIGSEGV)`).
fn exit_cause(status: &std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(sig)) => {
            let name = match sig {
                1 => "SIGHUP",
                2 => "SIGINT",
                3 => "SIGQUIT",
                4 => "SIGILL",
                6 => "SIGABRT",
                7 => "SIGBUS",
                8 => "SIGFPE",
                9 => "SIGKILL",
                11 => "SIGSEGV",
                13 => "SIGPIPE",
                14 => "SIGALRM",
                15 => "SIGTERM",
                _ => "",
            };
            if name.is_empty() {
                format!("killed by signal {sig}")
            } else {
                format!("killed by signal {sig} ({name})")
            }
        }
        (None, None) => "ended without an exit status".to_string(),
    }
}

/// `--max-failed-share` must be a share.
fn check_share(share: f64) -> Result<()> {
    if !(0.0..=1.0).contains(&share) {
        bail!("--max-failed-share must be within 0..1, not {share}");
    }
    Ok(())
}

/// How `cradle run` splits its work: `--shard K/N`, `--processes N`, `--isolate` (with its
/// trial timeout in seconds) and a worker's `--journal DIR`.
struct Sharding {
    shard: Option<master::shard::Shard>,
    processes: Option<u32>,
    isolate: Option<f64>,
    journal: Option<PathBuf>,
    resume: bool,
    breadcrumb: Option<PathBuf>,
}

/// Where the shards of `cradle run --processes N` / `--isolate` end up: merged into `out`
/// (with or without plots, judged by `max_failed_share`); the shards' journals are in
/// `journals` (`journals/<k>/`), removed once the results are in place; temporary folders are
/// registered in `cleanup` for the interrupt handler.
struct Ends<'a> {
    out: &'a Path,
    no_plots: bool,
    max_failed_share: f64,
    judging: &'a Judging,
    journals: &'a Path,
    cleanup: &'a master::report::Cleanup,
}

/// The journal folder of the `n` shard processes of a `mode` (`processes`, `isolate`) run into
/// `out`: `<out>/.cradle-journal/<mode>-<n>`. Without `resume`, an earlier one is removed.
fn worker_journals(out: &Path, mode: &str, n: u32, resume: bool) -> Result<PathBuf> {
    let dir = out
        .join(master::report::JOURNAL_DIR)
        .join(format!("{mode}-{n}"));
    if !resume && dir.exists() {
        std::fs::remove_dir_all(&dir)
            .with_context(|| format!("cannot remove the old journal {}", dir.display()))?;
        eprintln!(
            "note: removed the journal {} of an interrupted run and started over; \
             `cradle run --resume` continues one",
            dir.display()
        );
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    Ok(dir)
}

/// The private temporary folder of a `cradle run`, `$TMPDIR/.cradle-run-<pid>-<random>`, made
/// this process's (and so its shard and worker processes') TMPDIR: the FMUs unpacked without
/// the cache and the shards' folders go in it, and it is removed on every exit path (the
/// interrupt handler included, [`handle_interrupts`]). Those of earlier runs that were killed
/// (their process is gone) are removed. Must be called while this is the only thread.
fn run_temp_dir(cleanup: &master::report::Cleanup) -> Option<tempfile::TempDir> {
    let base = std::env::temp_dir();
    if let Ok(entries) = std::fs::read_dir(&base) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let pid = name
                .strip_prefix(".cradle-run-")
                .and_then(|rest| rest.split('-').next()?.parse::<u32>().ok());
            if pid.is_some_and(|pid| !master::report::process_runs(pid)) {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
    let dir = tempfile::Builder::new()
        .prefix(&format!(".cradle-run-{}-", std::process::id()))
        .tempdir_in(&base)
        .ok()?;
    std::env::set_var("TMPDIR", dir.path());
    register(cleanup, dir.path());
    Some(dir)
}

/// Registers a temporary folder for the interrupt handler to remove.
fn register(cleanup: &master::report::Cleanup, dir: &Path) {
    cleanup
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push(dir.to_path_buf());
}

/// SIGINT, SIGTERM and SIGHUP are taken by a thread of their own (blocked in every other
/// thread; child processes start with them unblocked): it removes the run's temporary folders
/// (under the lock of `cleanup`, so never a result folder half-moved into place), says how the
/// run continues, and exits with 128 + the signal number. Shard and worker processes die with
/// this one ([`die_with_parent`]); finished trials stay in the journal for `--resume`.
fn handle_interrupts(cleanup: master::report::Cleanup, run: bool) {
    // SAFETY: the sigset is initialised by sigemptyset before use; pthread_sigmask and
    // sigwait take pointers to it that live as long as the calls.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            libc::sigaddset(&mut set, sig);
        }
        if libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut()) != 0 {
            return;
        }
        std::thread::spawn(move || {
            let mut sig: libc::c_int = 0;
            if libc::sigwait(&set, &mut sig) != 0 {
                return;
            }
            let list = cleanup.lock().unwrap_or_else(|e| e.into_inner());
            for dir in list.iter() {
                let _ = std::fs::remove_dir_all(dir);
            }
            let name = match sig {
                libc::SIGINT => "SIGINT",
                libc::SIGTERM => "SIGTERM",
                _ => "SIGHUP",
            };
            if run {
                eprintln!(
                    "interrupted by {name}; temporary folders removed. The finished trials are \
                     journaled in <out>/{}: `cradle run --resume` with the same arguments \
                     continues the run",
                    master::report::JOURNAL_DIR
                );
            } else {
                eprintln!("interrupted by {name}");
            }
            use std::io::Write as _;
            let _ = std::io::stdout().flush();
            // _exit, not exit: no atexit handlers or library destructors run while other
            // threads may still be inside an FMU.
            libc::_exit(128 + sig);
        });
    }
}

/// After the merge: the shards' journals are no longer needed.
fn remove_journals(ends: &Ends<'_>) {
    let _ = std::fs::remove_dir_all(ends.journals);
    let _ = std::fs::remove_dir(ends.out.join(master::report::JOURNAL_DIR));
}

/// Asks the kernel to kill the child with SIGKILL when this process dies (SIGKILL, a crash,
/// the interrupt handler's exit), so that no shard or worker outlives the run.
fn die_with_parent(cmd: &mut std::process::Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: prctl(2) is async-signal-safe; between fork and exec it only sets the child's
    // parent-death signal.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            Ok(())
        });
    }
}

/// What each shard process of `cradle run --processes N` (or worker of `--isolate`) is given.
struct ChildArgs<'a> {
    scenarios: &'a Path,
    system: &'a Path,
    only: &'a [String],
    trials: Option<u32>,
    threads: usize,
    loop_tolerance: f64,
    loop_max_iterations: u32,
    cache: &'a CacheArgs,
}

/// The command line of the child `cradle run` that runs shard `k`/`n` of `a` into `out`.
fn child_command(
    exe: &Path,
    a: &ChildArgs<'_>,
    k: u32,
    n: u32,
    out: &Path,
    journal: &Path,
) -> std::process::Command {
    let mut cmd = std::process::Command::new(exe);
    cmd.arg("run")
        .arg("--scenarios")
        .arg(a.scenarios)
        .arg("--system")
        .arg(a.system)
        .args(["--threads", &a.threads.to_string()])
        .args(["--loop-tolerance", &a.loop_tolerance.to_string()])
        .args(["--loop-max-iterations", &a.loop_max_iterations.to_string()])
        .args(["--shard", &format!("{k}/{n}")])
        .arg("--out")
        .arg(out)
        .arg("--journal")
        .arg(journal);
    if !a.only.is_empty() {
        cmd.args(["--only", &a.only.join(",")]);
    }
    if let Some(t) = a.trials {
        cmd.args(["--trials", &t.to_string()]);
    }
    match (&a.cache.fmu_cache, a.cache.no_fmu_cache) {
        (_, true) => {
            cmd.arg("--no-fmu-cache");
        }
        (Some(d), false) => {
            cmd.arg("--fmu-cache").arg(d);
        }
        (None, false) => {}
    }
    cmd
}

/// The worker processes of `cradle run --isolate`; dropping them kills those still running.
struct Workers(Vec<Worker>);

struct Worker {
    shard: u32,
    child: std::process::Child,
    stderr: PathBuf,
    /// The bytes in the worker's journals when they last grew, and when that was.
    journaled: u64,
    since: std::time::Instant,
}

impl Drop for Workers {
    fn drop(&mut self) {
        for w in &mut self.0 {
            let _ = w.child.kill();
            let _ = w.child.wait();
        }
    }
}

/// The bytes in the journals of a folder (0 before the first one is written).
fn journaled_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir).map_or(0, |entries| {
        entries
            .filter_map(|e| e.ok()?.metadata().ok())
            .map(|m| m.len())
            .sum()
    })
}

/// `cradle run --isolate`: every trial runs in one of `n` worker processes (shards 1/n..n/n of
/// this program, one thread each), each appending every trial it finishes to its journal. A
/// worker that dies (a signal, an exit status other than cradle's own error, which fails the
/// run as in-process) or goes `timeout` without finishing a trial (it is killed) costs the trial
/// it was running: the supervisor records it in the journal as failed with the cause and starts
/// a new worker for the shard, which takes the finished trials from the journal and goes on.
/// At the end the shards are merged into `out` as `cradle run --processes` does; nothing is
/// written there if the run fails.
fn run_isolated(
    a: &ChildArgs<'_>,
    n: u32,
    ends: &Ends<'_>,
    timeout: std::time::Duration,
) -> Result<()> {
    use std::process::Stdio;
    use std::time::Instant;
    check_share(ends.max_failed_share)?;
    let exe = std::env::current_exe().context("cannot find this program to start its workers")?;
    let tmp = tempfile::Builder::new()
        .prefix(".cradle-isolate-")
        .tempdir()
        .context("cannot create a temporary folder for the workers")?;
    register(ends.cleanup, tmp.path());
    let journal = |k: u32| ends.journals.join(k.to_string());
    let crumb = |k: u32| tmp.path().join(format!("breadcrumb-{k}"));
    let mut started = 0u32;
    let mut spawn = |k: u32| -> Result<Worker> {
        started += 1;
        let stderr = tmp.path().join(format!("worker-{k}.{started}.stderr"));
        let file = std::fs::File::create(&stderr)
            .with_context(|| format!("cannot create {}", stderr.display()))?;
        std::fs::create_dir_all(journal(k))
            .with_context(|| format!("cannot create {}", journal(k).display()))?;
        let mut cmd = child_command(&exe, a, k, n, &tmp.path().join(k.to_string()), &journal(k));
        cmd.arg("--breadcrumb")
            .arg(crumb(k))
            .stdout(Stdio::null())
            .stderr(file);
        die_with_parent(&mut cmd);
        let child = cmd
            .spawn()
            .with_context(|| format!("cannot start worker {k}/{n}"))?;
        Ok(Worker {
            shard: k,
            child,
            stderr,
            journaled: journaled_bytes(&journal(k)),
            since: Instant::now(),
        })
    };
    eprintln!(
        "running every trial in {n} worker process{} (one thread each) under a supervisor; \
         a worker that crashes or runs past {} s on a trial costs that trial",
        if n == 1 { "" } else { "es" },
        timeout.as_secs_f64()
    );
    let mut workers = Workers(Vec::new());
    for k in 1..=n {
        workers.0.push(spawn(k)?);
    }
    let mut notes: Vec<String> = Vec::new();
    while !workers.0.is_empty() {
        let mut i = 0;
        while i < workers.0.len() {
            let w = &mut workers.0[i];
            let k = w.shard;
            let status = w
                .child
                .try_wait()
                .with_context(|| format!("cannot wait for worker {k}/{n}"))?;
            let cause = match status {
                None => {
                    let bytes = journaled_bytes(&journal(k));
                    if bytes != w.journaled {
                        (w.journaled, w.since) = (bytes, Instant::now());
                    }
                    if w.since.elapsed() <= timeout {
                        i += 1;
                        continue;
                    }
                    let _ = w.child.kill();
                    let _ = w.child.wait();
                    format!(
                        "the worker process ran past --trial-timeout ({} s) and was killed",
                        timeout.as_secs_f64()
                    )
                }
                Some(status) => {
                    let stderr = std::fs::read_to_string(&w.stderr).unwrap_or_default();
                    for line in stderr
                        .lines()
                        .filter(|l| l.starts_with("note: ") || l.starts_with("warning: "))
                    {
                        if !notes.iter().any(|x| x == line) {
                            notes.push(line.to_string());
                        }
                    }
                    if status.success() {
                        workers.0.remove(i);
                        continue;
                    }
                    let last = stderr
                        .lines()
                        .rev()
                        .find(|l| !l.trim().is_empty())
                        .unwrap_or("");
                    if status.code() == Some(i32::from(EXIT_FATAL)) {
                        // An FMU returned fmi2Fatal: the worker journaled that trial (failed)
                        // and stopped, as FMI 2.0 allows no further call to the FMU. A new
                        // worker goes on from the journal.
                        let what = last.trim_start_matches("error: ");
                        eprintln!(
                            "warning: worker {k}/{n}: {} (recorded as failed); worker replaced, \
                             as FMI 2.0 allows no further call to the FMU in that process",
                            what.split_once(", after which").map_or(what, |(w, _)| w)
                        );
                        workers.0[i] = spawn(k)?;
                        i += 1;
                        continue;
                    }
                    if status.code() == Some(1) && last.starts_with("error: ") {
                        // cradle's own error (bad input, an FMU's fmi2Error it cannot recover
                        // from): the run fails as it would in one process.
                        bail!(
                            "worker {k}/{n} failed: {}; nothing written",
                            last.trim_start_matches("error: ")
                        );
                    }
                    let how = exit_cause(&status);
                    let how = match status.code() {
                        Some(_) => format!("the worker process exited ({how})"),
                        None => format!("the worker process was {how}"),
                    };
                    if last.is_empty()
                        || last.starts_with("note: ")
                        || last.starts_with("warning: ")
                    {
                        how
                    } else {
                        format!("{how}: {last}")
                    }
                }
            };
            // What the worker was doing: the FMI call it made last (a crash or a hang inside
            // an FMU is inside that call).
            let cause = match fmi_import::breadcrumb::read(&crumb(k)) {
                Some((function, instance)) => {
                    format!("{cause} (its last FMI call: {function} of component `{instance}`)")
                }
                None => cause,
            };
            let opts = master::report::RunOptions {
                read_surface: Some(studies::surface::read),
                scenarios: a.scenarios.to_path_buf(),
                system: a.system.to_path_buf(),
                only: a.only.to_vec(),
                trials: a.trials,
                threads: 1,
                out: PathBuf::new(),
                loop_settings: master::algorithm::LoopSettings::default(),
                progress: false,
                plots: None,
                load: a.cache.load_options(),
                shard: Some(master::shard::Shard { index: k, count: n }),
                journal: Some(journal(k)),
                resume: true,
                cleanup: None,
                breadcrumb: None,
                keep_records: false,
            };
            match master::report::record_lost_trial(&opts, &cause)? {
                Some((scenario, trial)) => {
                    eprintln!(
                        "warning: scenario `{scenario}`, trial {trial}: {cause}; \
                         recorded as failed, worker {k}/{n} restarted"
                    );
                    workers.0[i] = spawn(k)?;
                    i += 1;
                }
                None => bail!("worker {k}/{n}: {cause} after its last trial; nothing written"),
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    for line in &notes {
        eprintln!("{line}");
    }
    merge_workers(tmp.path(), n, ends)
}

/// `cradle run --processes N`: runs shards 1/N..N/N as child processes of this program into
/// a temporary folder, then merges them into `out` (nothing is written there if a shard
/// fails). The children's notes are passed on once each.
/// The end of `--processes` and `--isolate`: the `n` shards in `dir`/1..n merged into the
/// results, then the workers' journals removed (also when the exit-status rules fail the run:
/// its results are complete).
fn merge_workers(dir: &Path, n: u32, ends: &Ends<'_>) -> Result<()> {
    let shards: Vec<PathBuf> = (1..=n).map(|k| dir.join(k.to_string())).collect();
    let judged = run_merge(
        &shards,
        ends.out,
        ends.no_plots,
        ends.max_failed_share,
        ends.judging,
    )?;
    remove_journals(ends);
    judged
}

fn run_in_processes(a: &ChildArgs<'_>, n: u32, ends: &Ends<'_>) -> Result<()> {
    use std::process::Stdio;
    let exe = std::env::current_exe().context("cannot find this program to start its shards")?;
    let tmp = tempfile::Builder::new()
        .prefix(".cradle-shards-")
        .tempdir()
        .context("cannot create a temporary folder for the shards")?;
    register(ends.cleanup, tmp.path());
    eprintln!(
        "running {n} shard processes of {} thread{} each",
        a.threads,
        if a.threads == 1 { "" } else { "s" }
    );
    let mut children = Vec::new();
    for k in 1..=n {
        let mut cmd = child_command(
            &exe,
            a,
            k,
            n,
            &tmp.path().join(k.to_string()),
            &ends.journals.join(k.to_string()),
        );
        die_with_parent(&mut cmd);
        let child = cmd
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("cannot start shard {k}/{n}"))?;
        children.push((k, child));
    }
    let mut notes: Vec<String> = Vec::new();
    let mut failed = Vec::new();
    for (k, child) in children {
        let done = child
            .wait_with_output()
            .with_context(|| format!("shard {k}/{n} did not finish"))?;
        let stderr = String::from_utf8_lossy(&done.stderr).into_owned();
        for line in stderr
            .lines()
            .filter(|l| l.starts_with("note: ") || l.starts_with("warning: "))
        {
            if !notes.iter().any(|x| x == line) {
                notes.push(line.to_string());
            }
        }
        if !done.status.success() {
            let last = stderr
                .lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("");
            let how = exit_cause(&done.status);
            failed.push(format!("shard {k}/{n} failed ({how}): {last}"));
        }
    }
    for line in &notes {
        eprintln!("{line}");
    }
    if let Some(first) = failed.first() {
        bail!(
            "{first}{}; nothing written",
            if failed.len() > 1 {
                format!(" (and {} more)", failed.len() - 1)
            } else {
                String::new()
            }
        );
    }
    merge_workers(tmp.path(), n, ends)
}

fn run_check(
    scenarios: &Path,
    system: &Path,
    only: &[String],
    threads: Option<usize>,
    cache: &CacheArgs,
) -> Result<()> {
    let threads = match threads {
        Some(0) => bail!("--threads must be at least 1"),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let opts = master::report::RunOptions {
        read_surface: Some(studies::surface::read),
        scenarios: scenarios.to_path_buf(),
        system: system.to_path_buf(),
        only: only.to_vec(),
        trials: None,
        threads,
        out: PathBuf::new(),
        loop_settings: master::algorithm::LoopSettings::default(),
        progress: false,
        plots: None,
        load: cache.load_options(),
        shard: None,
        journal: None,
        resume: false,
        cleanup: None,
        breadcrumb: None,
        keep_records: false,
    };
    // A scenario's own surface first: per actuator whether its axis meets it and where,
    // also when the check then fails on an actuator that misses it.
    let table = load_table(scenarios)?;
    for s in table
        .iter()
        .filter(|s| only.is_empty() || only.contains(&s.name))
    {
        print!(
            "{}",
            studies::surface::report(s).map_err(|e| anyhow::anyhow!(e))?
        );
    }
    print!("{}", master::report::check(&opts)?);
    println!("ok: `cradle run` can start every selected scenario");
    Ok(())
}

/// `cradle ssp export` writes the parameters a row sets as .ssv values, and the surface
/// file's path is a String set by name at initialisation, which it does not write yet: a row
/// with a `surface` is refused rather than exported without it.
fn refuse_surface_in_ssp(scenarios: &Path, only: &[String]) -> Result<()> {
    let table = load_table(scenarios)?;
    if let Some(s) = table
        .iter()
        .find(|s| s.surface.is_some() && (only.is_empty() || only.contains(&s.name)))
    {
        bail!(
            "{}: scenario `{}` has its own `surface`, which `cradle ssp export` does not export yet; export the rows without it",
            scenarios.display(),
            s.name
        );
    }
    Ok(())
}

/// `cradle merge`: Err if nothing was written; Ok with the outcome of the exit-status rules
/// ([`finish_results`]) once the results are in place.
fn run_merge(
    shards: &[PathBuf],
    out: &Path,
    no_plots: bool,
    max_failed_share: f64,
    judging: &Judging,
) -> Result<Result<()>> {
    check_share(max_failed_share)?;
    let opts = master::report::MergeOptions {
        shards: shards.to_vec(),
        out: out.to_path_buf(),
        plots: (!no_plots).then_some(cradle::plots::write_all as master::report::DrawPlots),
    };
    let (results, table) = master::report::merge(&opts)?;
    print!("{table}");
    for r in &results {
        println!("wrote {}", r.folder.display());
    }
    Ok(finish_results(&results, out, judging, max_failed_share))
}

#[allow(clippy::too_many_arguments)]
fn run_compare(
    scenarios: &Path,
    system: &Path,
    trials: Option<u32>,
    threads: Option<usize>,
    out: &Path,
    doc: &Path,
    sensitivity: Option<&Path>,
    cache: &CacheArgs,
) -> Result<()> {
    use std::io::IsTerminal;
    let threads = match threads {
        Some(0) => bail!("--threads must be at least 1"),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let opts = master::report::RunOptions {
        read_surface: Some(studies::surface::read),
        scenarios: scenarios.to_path_buf(),
        system: system.to_path_buf(),
        only: Vec::new(),
        trials,
        threads,
        out: out.to_path_buf(),
        loop_settings: master::algorithm::LoopSettings::default(),
        progress: std::io::stderr().is_terminal(),
        plots: Some(cradle::plots::write_all),
        load: cache.load_options(),
        shard: None,
        journal: None,
        resume: false,
        cleanup: None,
        breadcrumb: None,
        keep_records: true,
    };
    let (results, table) = master::report::run(&opts)?;
    print!("{table}");
    // The contact model's sensitivity (issue #15), same system and trials.
    let sensitivity_rows = match sensitivity {
        None => None,
        Some(table) => {
            let opts = master::report::RunOptions {
                read_surface: Some(studies::surface::read),
                scenarios: table.to_path_buf(),
                out: out.join("sensitivity"),
                ..opts.clone()
            };
            let (results, printed) = master::report::run(&opts)
                .with_context(|| format!("the sensitivity table {}", table.display()))?;
            print!("{printed}");
            Some(Ok(studies::compare::sensitivity_rows(&results)))
        }
    };
    let header = format!(
        "Generated by `cradle compare` (cradle {}) from {} on {}, {} trial(s) per scenario as in the table{}.",
        master::report::VERSION,
        scenarios.display(),
        system.display(),
        results.first().map_or(0, |r| r.scenario.trials),
        if trials.is_some() { " (overridden by --trials)" } else { "" }
    );
    // Evidence for the cause column: Table 7-4 with the same models solved monolithically,
    // on the membrane tables of the run's Membrane.fmu; Table 7-2's first correction re-run
    // monolithically on the tables of its Membrane.fmu and Controller.fmu.
    let evidence = {
        use studies::compare;
        let moments = compare::fixation_moments(&results);
        let structure = ssp::SystemStructure::load(system).ok();
        let fmu_of = |prefix: &str| {
            structure.as_ref().and_then(|st| {
                st.components
                    .iter()
                    .find(|c| c.name.starts_with(prefix))
                    .map(|c| st.fmu_path(c))
            })
        };
        let membrane_fmu = fmu_of("membrane");
        // Table 7-2's scenarios re-run monolithically (no noise; the first correction).
        let t72: Vec<master::scenario::Scenario> = compare::TABLE_7_2
            .iter()
            .filter_map(|(_, name, _)| results.iter().find(|r| r.scenario.name == *name))
            .map(|r| r.scenario.clone())
            .collect();
        compare::Evidence {
            monolithic_fixation: match (moments.is_empty(), &membrane_fmu) {
                (true, _) => None,
                (false, Some(fmu)) => Some(compare::monolithic_fixation(
                    fmu,
                    &moments,
                    results
                        .iter()
                        .map(|r| &r.scenario)
                        .find(|s| s.fixation.is_some()),
                )),
                (false, None) => Some(Err("the system has no membrane component".into())),
            },
            monolithic_first_correction: match (t72.is_empty(), &membrane_fmu, fmu_of("controller"))
            {
                (true, _, _) => None,
                (false, Some(m), Some(c)) => {
                    Some(compare::monolithic_first_correction(m, &c, &t72))
                }
                _ => Some(Err(
                    "the system has no membrane or controller component".into()
                )),
            },
            sensitivity: sensitivity_rows,
        }
    };
    let md = studies::compare::markdown(&results, &evidence, &header);
    let tmp = doc.with_extension("md.partial");
    if let Some(dir) = doc.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    std::fs::write(&tmp, md).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, doc).with_context(|| format!("cannot write {}", doc.display()))?;
    println!("wrote {}", doc.display());
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let cleanup = master::report::Cleanup::default();
    // Before any other thread exists (it sets TMPDIR).
    let _run_tmp = match cli.command {
        Command::Run { .. } => run_temp_dir(&cleanup),
        _ => None,
    };
    handle_interrupts(cleanup.clone(), matches!(cli.command, Command::Run { .. }));
    let outcome = match &cli.command {
        Command::Inspect { fmu } => inspect(fmu),
        Command::Compare {
            scenarios,
            system,
            trials,
            threads,
            out,
            doc,
            sensitivity,
            no_sensitivity,
            cache,
        } => run_compare(
            scenarios,
            system,
            *trials,
            *threads,
            out,
            doc,
            (!*no_sensitivity).then_some(sensitivity.as_path()),
            cache,
        ),
        Command::Run {
            scenarios,
            system,
            only,
            trials,
            threads,
            out,
            loop_tolerance,
            loop_max_iterations,
            max_failed_share,
            no_plots,
            judging,
            shard,
            processes,
            isolate,
            trial_timeout,
            journal,
            resume,
            breadcrumb,
            cache,
        } => run_master(
            scenarios,
            system,
            only,
            *trials,
            *threads,
            out,
            *loop_tolerance,
            *loop_max_iterations,
            *max_failed_share,
            *no_plots,
            judging,
            Sharding {
                shard: *shard,
                processes: *processes,
                isolate: isolate.then_some(*trial_timeout),
                journal: journal.clone(),
                resume: *resume,
                breadcrumb: breadcrumb.clone(),
            },
            cache,
            &cleanup,
        ),
        Command::Merge {
            shards,
            out,
            no_plots,
            max_failed_share,
            judging,
        } => judging
            .load(None)
            .and_then(|j| run_merge(shards, out, *no_plots, *max_failed_share, &j)?),
        Command::Check {
            scenarios,
            system,
            only,
            threads,
            cache,
        } => run_check(scenarios, system, only, *threads, cache),
        Command::Actuator { command } => studies::actuator::run(command).map_err(Into::into),
        Command::Slurm { command } => run_slurm(command),
        Command::Ssp {
            command:
                SspCommand::Export {
                    system,
                    scenarios,
                    only,
                    out,
                    plant,
                    plant_fmu,
                },
        } => refuse_surface_in_ssp(scenarios, only)
            .and_then(|()| {
                master::ssp_export::plant_fmu_of(system, *plant, plant_fmu.as_deref())
                    .map_err(anyhow::Error::from)
            })
            .and_then(|plant| {
                master::ssp_export::export(&master::ssp_export::ExportOptions {
                    system: system.clone(),
                    scenarios: scenarios.clone(),
                    only: only.clone(),
                    out: out.clone(),
                    plant,
                })
                .map_err(anyhow::Error::from)
            })
            .map(|listing| {
                for line in listing {
                    println!("  {line}");
                }
                println!("wrote {}", out.display());
            }),
        Command::Simulate {
            fmu,
            input,
            start_time,
            stop_time,
            step,
            relative_tolerance,
            output,
            params,
            record,
            verbose,
        } => run_simulate(
            fmu,
            input.as_deref(),
            *start_time,
            *stop_time,
            *step,
            *relative_tolerance,
            output,
            params,
            record.clone(),
            *verbose,
        ),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the context chain joined by ": ", newlines in causes flattened.
            let line = format!("{e:#}").replace('\n', " ");
            eprintln!("error: {line}");
            if met_fatal(&e) {
                ExitCode::from(EXIT_FATAL)
            } else if e.is::<master::requirements::RequirementsMissed>() {
                ExitCode::from(EXIT_REQUIREMENTS)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// The exit status of a `cradle run` stopped by an FMU's fmi2Fatal (the trials that finished
/// are journaled; `--resume` continues in a new process). A worker of `--isolate` that exits
/// with it is replaced by its supervisor.
const EXIT_FATAL: u8 = 75;

/// The exit status of `cradle run --require` / `cradle merge --require` when a scenario failed a
/// requirement (the results and verdicts are written).
const EXIT_REQUIREMENTS: u8 = 3;

/// Whether the run stopped because an FMU returned fmi2Fatal.
fn met_fatal(e: &anyhow::Error) -> bool {
    e.chain().any(|cause| {
        cause
            .downcast_ref::<fmi_import::FmiError>()
            .is_some_and(|f| f.status() == Some(fmi_import::Status::Fatal))
    })
}

/// A scenario table, with each row's own surface read (one line naming the row and the file
/// when it cannot be).
fn load_table(path: &Path) -> Result<Vec<master::scenario::Scenario>> {
    let mut table = master::scenario::load(path)?;
    master::scenario::check_surfaces(&mut table, studies::surface::read)?;
    Ok(table)
}

#[cfg(test)]
mod tests {
    use super::exit_cause;
    use std::os::unix::process::ExitStatusExt;
    use std::process::ExitStatus;

    #[test]
    fn a_crashed_child_is_named_by_its_signal() {
        // wait(2) status words: a signal in the low 7 bits, an exit code in bits 8-15.
        assert_eq!(
            exit_cause(&ExitStatus::from_raw(11)),
            "killed by signal 11 (SIGSEGV)"
        );
        assert_eq!(
            exit_cause(&ExitStatus::from_raw(6)),
            "killed by signal 6 (SIGABRT)"
        );
        assert_eq!(exit_cause(&ExitStatus::from_raw(3 << 8)), "exit status 3");
    }
}
