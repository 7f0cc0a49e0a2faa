//! Running a study on a Slurm cluster: `cradle slurm submit` writes an array job
//! (task K runs `cradle run --shard K/N`, shard K/N of every scenario, into
//! `<out>/shards/K`) and a merge job (`cradle merge` of the N shards into `<out>/results`,
//! after every task succeeded), both readable scripts in `<out>/slurm/`, and submits them with
//! `sbatch`. A task that is preempted or requeued resumes from its journal (`--resume`); the
//! merged results equal one `cradle run` of the same table, byte for byte.

use std::path::{Path, PathBuf};

/// What `cradle slurm submit` is asked for.
#[derive(Debug, Clone)]
pub struct SubmitOptions {
    /// This program, as the jobs run it.
    pub cradle: PathBuf,
    pub scenarios: PathBuf,
    pub system: PathBuf,
    pub out: PathBuf,
    /// Array tasks (shards), >= 1.
    pub tasks: u32,
    pub only: Vec<String>,
    pub trials: Option<u32>,
    pub partition: Option<String>,
    /// `--time` of the array tasks (Slurm's format, e.g. `2:00:00`).
    pub time: Option<String>,
    pub cpus_per_task: u32,
    /// `--mem` of each task (e.g. `4G`).
    pub mem: Option<String>,
    /// More `#SBATCH` lines for both jobs, as given (`--qos=long`).
    pub sbatch_args: Vec<String>,
    pub no_plots: bool,
    /// The requirements table the merge judges the results on (absolute), and whether a miss
    /// fails the merge job (`--require`).
    pub requirements: Option<PathBuf>,
    pub require: bool,
    /// The `sbatch` program (found on PATH by the caller).
    pub sbatch: PathBuf,
    /// The names of the scenarios the study runs (the table's, `only` applied).
    pub scenario_names: Vec<String>,
}

/// Why a submission failed; nothing was submitted unless said.
#[derive(Debug, thiserror::Error)]
pub enum SlurmError {
    #[error("{0}")]
    Bad(String),
    #[error("cannot write {}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{what}: {message}")]
    Sbatch { what: String, message: String },
}

/// The program `name` on `PATH`, if there is one.
pub fn find_on_path(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// A word for bash, single-quoted.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

fn q(p: &Path) -> String {
    quote(&p.to_string_lossy())
}

/// The folder of task `k`'s shard results.
pub fn shard_dir(out: &Path, k: u32) -> PathBuf {
    out.join("shards").join(k.to_string())
}

/// The array job script and the merge job script.
pub fn scripts(o: &SubmitOptions) -> (String, String) {
    let version = env!("CARGO_PKG_VERSION");
    let logs = o.out.join("slurm").join("logs");
    let mut common = String::new();
    for a in &o.sbatch_args {
        common.push_str(&format!("#SBATCH {a}\n"));
    }
    if let Some(p) = &o.partition {
        common.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    let mut array = format!(
        "#!/bin/bash\n\
         # Written by `cradle slurm submit` (cradle {version}). Task K of this array (ids 1..{n}) runs shard K/{n}\n\
         # of every scenario of {scenarios} into {shards}/K; the merge job joins them.\n\
         # A task stopped (time limit, preemption: SIGTERM 60 s before) or requeued resumes\n\
         # from its journal. Adapt it as you need; resubmit with `sbatch` (then the merge job).\n\
         #SBATCH --job-name=cradle-shards\n\
         #SBATCH --array=1-{n}\n\
         #SBATCH --cpus-per-task={cpus}\n\
         #SBATCH --output={log}\n\
         #SBATCH --open-mode=append\n\
         #SBATCH --signal=B:TERM@60\n\
         #SBATCH --requeue\n",
        n = o.tasks,
        scenarios = o.scenarios.display(),
        shards = o.out.join("shards").display(),
        cpus = o.cpus_per_task,
        log = logs.join("shard-%a.log").display(),
    );
    if let Some(t) = &o.time {
        array.push_str(&format!("#SBATCH --time={t}\n"));
    }
    if let Some(m) = &o.mem {
        array.push_str(&format!("#SBATCH --mem={m}\n"));
    }
    array.push_str(&common);
    let mut run = format!(
        "exec {} run --shard \"$SLURM_ARRAY_TASK_ID/{}\" --resume --scenarios {} \
         --system {} --threads \"${{SLURM_CPUS_PER_TASK:-1}}\"",
        q(&o.cradle),
        o.tasks,
        q(&o.scenarios),
        q(&o.system)
    );
    if !o.only.is_empty() {
        run.push_str(&format!(" --only {}", quote(&o.only.join(","))));
    }
    if let Some(t) = o.trials {
        run.push_str(&format!(" --trials {t}"));
    }
    run.push_str(&format!(
        " --out {}\"/$SLURM_ARRAY_TASK_ID\"",
        q(&o.out.join("shards"))
    ));
    array.push_str("set -euo pipefail\n");
    array.push_str(&run);
    array.push('\n');
    let shards: Vec<String> = (1..=o.tasks).map(|k| q(&shard_dir(&o.out, k))).collect();
    let merge = format!(
        "#!/bin/bash\n\
         # Written by `cradle slurm submit` (cradle {version}): joins the {n} shards into\n\
         # {results}, as one `cradle run` of the table would have written them.\n\
         #SBATCH --job-name=cradle-merge\n\
         #SBATCH --output={log}\n\
         {common}\
         set -euo pipefail\n\
         exec {cradle} merge {shards}{plots}{judging} --out {out}\n",
        n = o.tasks,
        results = o.out.join("results").display(),
        log = logs.join("merge.log").display(),
        cradle = q(&o.cradle),
        shards = shards.join(" "),
        plots = if o.no_plots { " --no-plots" } else { "" },
        judging = match &o.requirements {
            None => String::new(),
            Some(r) => format!(
                " --requirements {}{}",
                q(r),
                if o.require { " --require" } else { "" }
            ),
        },
        out = q(&o.out.join("results")),
    );
    (array, merge)
}

/// Writes a file atomically (a temporary file beside it, then renamed).
fn write_atomic(path: &Path, text: &str) -> Result<(), SlurmError> {
    let io = |source| SlurmError::Io {
        path: path.to_path_buf(),
        source,
    };
    let dir = path.parent().unwrap_or(Path::new("."));
    let tmp = tempfile::NamedTempFile::new_in(dir).map_err(io)?;
    std::fs::write(tmp.path(), text).map_err(io)?;
    tmp.persist(path).map_err(|e| io(e.error))?;
    Ok(())
}

/// Runs `sbatch --parsable <args>`: the job id it prints.
fn sbatch_call(sbatch: &Path, args: &[String], what: &str) -> Result<String, SlurmError> {
    let out = std::process::Command::new(sbatch)
        .arg("--parsable")
        .args(args)
        .output()
        .map_err(|e| SlurmError::Sbatch {
            what: what.to_string(),
            message: format!("cannot run {}: {e}", sbatch.display()),
        })?;
    let text = String::from_utf8_lossy(&out.stdout);
    // `--parsable` prints `<id>` or `<id>;<cluster>`.
    let id = text.trim().split(';').next().unwrap_or("").to_string();
    if !out.status.success() || id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
        let err = String::from_utf8_lossy(&out.stderr);
        let line = err
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("no job id printed");
        return Err(SlurmError::Sbatch {
            what: what.to_string(),
            message: format!("sbatch failed ({}): {line}", out.status),
        });
    }
    Ok(id)
}

/// The submitted jobs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Submitted {
    pub array: String,
    pub merge: String,
    pub array_script: PathBuf,
    pub merge_script: PathBuf,
}

/// Writes the two scripts into `<out>/slurm/` and submits them: the array, then the merge with
/// `--dependency=afterok` on the whole array. If the merge cannot be submitted the array is
/// cancelled (`scancel`, best effort) and the error says so.
pub fn submit(o: &SubmitOptions) -> Result<Submitted, SlurmError> {
    if o.tasks == 0 {
        return Err(SlurmError::Bad("--tasks must be at least 1".into()));
    }
    if o.cpus_per_task == 0 {
        return Err(SlurmError::Bad("--cpus-per-task must be at least 1".into()));
    }
    let dir = o.out.join("slurm");
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(|source| SlurmError::Io {
        path: logs.clone(),
        source,
    })?;
    let (array, merge) = scripts(o);
    let array_script = dir.join("shards.sbatch");
    let merge_script = dir.join("merge.sbatch");
    write_atomic(&array_script, &array)?;
    write_atomic(&merge_script, &merge)?;
    let array_id = sbatch_call(
        &o.sbatch,
        &[array_script.to_string_lossy().into_owned()],
        "the array job",
    )?;
    let merge_id = match sbatch_call(
        &o.sbatch,
        &[
            format!("--dependency=afterok:{array_id}"),
            merge_script.to_string_lossy().into_owned(),
        ],
        "the merge job",
    ) {
        Ok(id) => id,
        Err(e) => {
            let _ = std::process::Command::new("scancel")
                .arg(&array_id)
                .status();
            return Err(SlurmError::Sbatch {
                what: format!("{e}"),
                message: format!("array job {array_id} was cancelled"),
            });
        }
    };
    let study = Study {
        tasks: o.tasks,
        scenarios: o.scenario_names.clone(),
        array_jobs: vec![array_id.clone()],
        merge_job: merge_id.clone(),
    };
    study.save(&o.out)?;
    Ok(Submitted {
        array: array_id,
        merge: merge_id,
        array_script,
        merge_script,
    })
}

/// What `<out>/slurm/study.json` records of a submitted study: the task count, the array
/// jobs (the first submission, then each resubmission) and the current merge job.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Study {
    pub tasks: u32,
    /// The scenarios of the study (by name): a shard is done when it has all of them.
    pub scenarios: Vec<String>,
    pub array_jobs: Vec<String>,
    pub merge_job: String,
}

impl Study {
    fn path(out: &Path) -> PathBuf {
        out.join("slurm").join("study.json")
    }

    pub fn load(out: &Path) -> Result<Study, SlurmError> {
        let path = Study::path(out);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            SlurmError::Bad(format!(
                "{}: {e} (not a study of `cradle slurm submit`)",
                path.display()
            ))
        })?;
        serde_json::from_str(&text).map_err(|e| SlurmError::Bad(format!("{}: {e}", path.display())))
    }

    fn save(&self, out: &Path) -> Result<(), SlurmError> {
        let text = serde_json::to_string_pretty(self).expect("json") + "\n";
        write_atomic(&Study::path(out), &text)
    }
}

/// The state of one shard (array task) of a study.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ShardState {
    /// Its results are complete (every scenario folder of the shard has its manifest).
    Done,
    /// In the queue: Slurm's state (PENDING, RUNNING, ...).
    Queued(String),
    /// Neither done nor queued: failed, cancelled or never run.
    Missing,
}

/// The trials a shard has journaled so far (complete chunks of its journals).
pub fn journaled_trials(out: &Path, k: u32) -> usize {
    let dir = shard_dir(out, k).join(crate::report::JOURNAL_DIR);
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .flatten()
        .filter_map(|e| std::fs::read_to_string(e.path()).ok())
        .map(|t| {
            t.lines()
                .filter(|l| *l == crate::shard::JOURNAL_END)
                .count()
        })
        .sum()
}

/// Whether shard `k`'s results are complete: a folder per scenario with its shard manifest,
/// for every scenario the study has (`scenarios`, by name).
fn shard_done(out: &Path, k: u32, scenarios: &[String]) -> bool {
    !scenarios.is_empty()
        && scenarios.iter().all(|s| {
            shard_dir(out, k)
                .join(s)
                .join(crate::shard::MANIFEST)
                .is_file()
        })
}

/// The queued tasks of the study's array jobs, by task index: `squeue -h -r -j <ids> -o
/// "%K %T"` (one line per task, `-r`).
fn queued(study: &Study, squeue: &Path) -> Result<Vec<(u32, String)>, SlurmError> {
    let out = std::process::Command::new(squeue)
        .args(["-h", "-r", "-o", "%K %T", "-j", &study.array_jobs.join(",")])
        .output()
        .map_err(|e| SlurmError::Sbatch {
            what: "squeue".into(),
            message: format!("cannot run {}: {e}", squeue.display()),
        })?;
    // An array job that left the queue makes squeue fail with "Invalid job id": nothing queued.
    let text = String::from_utf8_lossy(&out.stdout);
    Ok(text
        .lines()
        .filter_map(|l| {
            let (k, state) = l.trim().split_once(' ')?;
            Some((k.parse().ok()?, state.trim().to_string()))
        })
        .collect())
}

/// A task (1-based), its state and the trials it has journaled.
pub type TaskState = (u32, ShardState, usize);

/// Each task's state (1..=tasks) and journaled trials.
pub fn status(out: &Path, squeue: &Path) -> Result<(Study, Vec<TaskState>), SlurmError> {
    let study = Study::load(out)?;
    let scenarios = &study.scenarios;
    let queue = queued(&study, squeue)?;
    let states = (1..=study.tasks)
        .map(|k| {
            let state = if shard_done(out, k, scenarios) {
                ShardState::Done
            } else if let Some((_, st)) = queue.iter().find(|(t, _)| *t == k) {
                ShardState::Queued(st.clone())
            } else {
                ShardState::Missing
            };
            (k, state, journaled_trials(out, k))
        })
        .collect();
    Ok((study, states))
}

/// Resubmits the missing tasks (`sbatch --array=<them> shards.sbatch`; they resume from their
/// journals) and replaces the merge job by one that waits for them (`scancel` of the old one,
/// which can never run when a task it waits for failed). Nothing is done when no task is
/// missing. Returns the new array and merge job ids.
pub fn resubmit(
    out: &Path,
    missing: &[u32],
    sbatch: &Path,
) -> Result<Option<(String, String)>, SlurmError> {
    if missing.is_empty() {
        return Ok(None);
    }
    let mut study = Study::load(out)?;
    let dir = out.join("slurm");
    let list: Vec<String> = missing.iter().map(u32::to_string).collect();
    let o = |s: &Path| s.to_string_lossy().into_owned();
    let run = |args: Vec<String>, what: &str| sbatch_call(sbatch, &args, what);
    let array = run(
        vec![
            format!("--array={}", list.join(",")),
            o(&dir.join("shards.sbatch")),
        ],
        "the resubmitted tasks",
    )?;
    let _ = std::process::Command::new("scancel")
        .arg(&study.merge_job)
        .status();
    // The other tasks are done: the merge waits for the resubmitted ones.
    let merge = run(
        vec![
            format!("--dependency=afterok:{array}"),
            o(&dir.join("merge.sbatch")),
        ],
        "the merge job",
    )?;
    study.array_jobs.push(array.clone());
    study.merge_job = merge.clone();
    study.save(out)?;
    Ok(Some((array, merge)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> SubmitOptions {
        SubmitOptions {
            cradle: "/opt/cradle/bin/cradle".into(),
            scenarios: "/data/it's a table.csv".into(),
            system: "/data/system.ssd".into(),
            out: "/scratch/study".into(),
            tasks: 3,
            only: vec!["a".into(), "b".into()],
            trials: Some(100),
            partition: Some("short".into()),
            time: Some("1:00:00".into()),
            cpus_per_task: 4,
            mem: Some("4G".into()),
            sbatch_args: vec!["--qos=low".into()],
            no_plots: false,
            requirements: None,
            require: false,
            sbatch: "sbatch".into(),
            scenario_names: vec!["a".into(), "b".into()],
        }
    }

    #[test]
    fn the_array_script_runs_one_resumable_shard_per_task() {
        let (array, merge) = scripts(&opts());
        for line in [
            "#SBATCH --array=1-3",
            "#SBATCH --cpus-per-task=4",
            "#SBATCH --signal=B:TERM@60",
            "#SBATCH --requeue",
            "#SBATCH --time=1:00:00",
            "#SBATCH --mem=4G",
            "#SBATCH --qos=low",
            "#SBATCH --partition=short",
        ] {
            assert!(array.lines().any(|l| l == line), "{line} in:\n{array}");
        }
        // The single quote of the path survives bash (POSIX quoting: '\'' ends, escapes, reopens).
        assert!(array.contains(
            "exec '/opt/cradle/bin/cradle' run --shard \"$SLURM_ARRAY_TASK_ID/3\" --resume \
             --scenarios '/data/it'\\''s a table.csv' --system '/data/system.ssd' \
             --threads \"${SLURM_CPUS_PER_TASK:-1}\" --only 'a,b' --trials 100 \
             --out '/scratch/study/shards'\"/$SLURM_ARRAY_TASK_ID\""
        ));
        assert!(merge.contains(
            "exec '/opt/cradle/bin/cradle' merge '/scratch/study/shards/1' \
             '/scratch/study/shards/2' '/scratch/study/shards/3' --out '/scratch/study/results'"
        ));
        assert!(merge.lines().any(|l| l == "#SBATCH --qos=low"));
        assert!(!merge.contains("--array"));
    }

    #[test]
    fn bash_reads_the_quoted_words_back() {
        // An independent reader: bash itself echoes the words of the quoted string.
        let word = "it's \"odd\" $HOME `x` \\ name";
        let out = std::process::Command::new("bash")
            .arg("-c")
            .arg(format!("printf %s {}", quote(word)))
            .output()
            .expect("bash runs");
        assert_eq!(String::from_utf8_lossy(&out.stdout), word);
    }
}
