//! The `cradle` command line: inspect and simulate FMI 2.0 Co-Simulation FMUs.
//!
//! Errors are printed as one line (`error: <context>: <cause>: ...`) and exit with status 1.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};

mod cli {
    pub mod processes;
    pub mod results;
    pub mod slurm;
}
use clap::{Parser, Subcommand};
use cli::{processes::*, results::*, slurm::*};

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
        /// Scenario table of the contact model's sensitivity: pairs of rows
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
    let Sharding {
        shard,
        processes,
        isolate,
        journal,
        resume,
        breadcrumb,
    } = sharding;
    check_run_flags(
        loop_tolerance,
        loop_max_iterations,
        max_failed_share,
        trials,
        no_plots,
        shard.is_some(),
        judging,
    )?;
    // A shard is judged by its merge.
    let judging = if shard.is_some() {
        Judging {
            table: None,
            require: false,
        }
    } else {
        judging.load(Some(scenarios))?
    };
    let threads = thread_count(threads)?;
    // What every worker process is given; `threads` is its own thread count.
    let child_args = |threads| ChildArgs {
        scenarios,
        system,
        only,
        trials,
        threads,
        loop_tolerance,
        loop_max_iterations,
        cache,
    };
    // Worker processes: each trial in a process of its own (--isolate), or the trials
    // shared among N processes.
    let workers = if let Some(timeout) = isolate {
        if !(timeout.is_finite() && timeout > 0.0) {
            bail!("--trial-timeout must be a number of seconds > 0, not {timeout}");
        }
        let n = match processes {
            Some(0) => bail!("--processes must be at least 1"),
            Some(n) => n,
            None => threads as u32,
        };
        let timeout = std::time::Duration::from_secs_f64(timeout);
        Some(("isolate", n, child_args(1), Some(timeout)))
    } else {
        match processes {
            Some(0) => bail!("--processes must be at least 1"),
            Some(n) if n > 1 => Some((
                "processes",
                n,
                child_args((threads / n as usize).max(1)),
                None,
            )),
            _ => None,
        }
    };
    if let Some((kind, n, child_args, timeout)) = workers {
        let journals = worker_journals(out, kind, n, resume)?;
        let ends = Ends {
            out,
            no_plots,
            max_failed_share,
            judging: &judging,
            journals: &journals,
            cleanup,
        };
        return match timeout {
            Some(timeout) => run_isolated(&child_args, n, &ends, timeout),
            None => run_in_processes(&child_args, n, &ends),
        };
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
    run_in_this_process(&opts, &judging, max_failed_share)
}

/// The trials run in this process; the results are listed and, unless this is a shard,
/// judged.
fn run_in_this_process(
    opts: &master::report::RunOptions,
    judging: &Judging,
    max_failed_share: f64,
) -> Result<()> {
    let (results, table) = master::report::run(opts)?;
    print!("{table}");
    for r in &results {
        println!("wrote {}", r.folder.display());
    }
    // A shard's share is its part of the trials: `cradle merge` judges the whole.
    if opts.shard.is_none() {
        finish_results(&results, &opts.out, judging, max_failed_share)?;
    }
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
    exit_code(dispatch(&cli.command, &cleanup))
}

/// `--threads`, by default the machine's parallelism.
fn thread_count(threads: Option<usize>) -> Result<usize> {
    Ok(match threads {
        Some(0) => bail!("--threads must be at least 1"),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    })
}

/// The flags of `cradle run` that no run could use, or that a shard would ignore.
fn check_run_flags(
    loop_tolerance: f64,
    loop_max_iterations: u32,
    max_failed_share: f64,
    trials: Option<u32>,
    no_plots: bool,
    sharded: bool,
    judging: &JudgingArgs,
) -> Result<()> {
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
    if no_plots && sharded {
        bail!(
            "--no-plots has no effect with --shard: a shard writes its records, not plots; \
             give --no-plots to `cradle merge`, which draws them"
        );
    }
    if sharded && (judging.requirements.is_some() || judging.require) {
        bail!(
            "--requirements and --require have no effect with --shard: a shard's share is not \
             the result; give them to `cradle merge`, which judges it"
        );
    }
    Ok(())
}

/// Runs one subcommand.
fn dispatch(command: &Command, cleanup: &master::report::Cleanup) -> Result<()> {
    match command {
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
            cleanup,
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
        } => ssp_export(system, scenarios, only, out, *plant, plant_fmu.as_deref()),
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
    }
}

/// `cradle ssp export`: the system and its scenarios as an SSP archive.
fn ssp_export(
    system: &Path,
    scenarios: &Path,
    only: &[String],
    out: &Path,
    plant: bool,
    plant_fmu: Option<&Path>,
) -> Result<()> {
    refuse_surface_in_ssp(scenarios, only)
        .and_then(|()| {
            master::ssp_export::plant_fmu_of(system, plant, plant_fmu).map_err(anyhow::Error::from)
        })
        .and_then(|plant| {
            master::ssp_export::export(&master::ssp_export::ExportOptions {
                system: system.to_path_buf(),
                scenarios: scenarios.to_path_buf(),
                only: only.to_vec(),
                out: out.to_path_buf(),
                plant,
            })
            .map_err(anyhow::Error::from)
        })
        .map(|listing| {
            for line in listing {
                println!("  {line}");
            }
            println!("wrote {}", out.display());
        })
}

/// Success, or the error printed as one line and the exit status that says what failed.
fn exit_code(outcome: Result<()>) -> ExitCode {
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
