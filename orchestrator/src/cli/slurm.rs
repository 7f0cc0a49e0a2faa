//! `cradle slurm`: a study submitted to a Slurm cluster as an array job and merged there.

use crate::*;

/// The options of `cradle slurm submit`.
#[derive(clap::Args)]
pub(crate) struct SubmitArgs {
    /// Scenario table (CSV), as for `cradle run`.
    #[arg(long, default_value = "scenarios/thesis.csv")]
    pub(crate) scenarios: PathBuf,
    /// System structure (.ssd).
    #[arg(long, default_value = "scenarios/system.ssd")]
    pub(crate) system: PathBuf,
    /// Study folder: shards/, results/ and slurm/ are made in it (on a file system every
    /// node sees).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Array tasks, one shard each (1 ..= 10000).
    #[arg(long)]
    pub(crate) tasks: u32,
    /// Run only these scenarios (as `cradle run --only`).
    #[arg(long, value_delimiter = ',')]
    pub(crate) only: Vec<String>,
    /// Override every scenario's number of trials.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=master::scenario::MAX_TRIALS as i64))]
    pub(crate) trials: Option<u32>,
    /// Slurm partition of both jobs.
    #[arg(long)]
    pub(crate) partition: Option<String>,
    /// Time limit of each array task (Slurm's format, e.g. 2:00:00).
    #[arg(long)]
    pub(crate) time: Option<String>,
    /// CPUs (cradle threads) per array task.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub(crate) cpus_per_task: u32,
    /// Memory of each array task (e.g. 4G).
    #[arg(long)]
    pub(crate) mem: Option<String>,
    /// Another #SBATCH option for both jobs (repeatable), e.g. --sbatch-arg=--qos=long.
    #[arg(long, value_name = "OPTION", allow_hyphen_values = true)]
    pub(crate) sbatch_arg: Vec<String>,
    /// The merge writes no PNG plots.
    #[arg(long)]
    pub(crate) no_plots: bool,
    #[command(flatten)]
    pub(crate) judging: JudgingArgs,
}

#[derive(Subcommand)]
pub(crate) enum SlurmCommand {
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

pub(crate) fn run_slurm(command: &SlurmCommand) -> Result<()> {
    match command {
        SlurmCommand::Status { out } => status(out),
        SlurmCommand::Resubmit { out } => resubmit(out),
        SlurmCommand::Submit(args) => submit(args),
    }
}

/// A Slurm client program, found on PATH.
fn tool(name: &str) -> Result<PathBuf> {
    master::slurm::find_on_path(name).with_context(|| {
        format!("{name} is not on PATH: `cradle slurm` needs a Slurm client (install slurm-client, or run it on the cluster's login node)")
    })
}

fn missing_of(out: &Path) -> Result<(master::slurm::Study, Vec<master::slurm::TaskState>)> {
    Ok(master::slurm::status(out, &tool("squeue")?)?)
}

/// `cradle slurm status`.
fn status(out: &Path) -> Result<()> {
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
    Ok(())
}

/// `cradle slurm resubmit`.
fn resubmit(out: &Path) -> Result<()> {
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
    Ok(())
}

/// `cradle slurm submit`.
fn submit(command: &SubmitArgs) -> Result<()> {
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
    } = command;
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
