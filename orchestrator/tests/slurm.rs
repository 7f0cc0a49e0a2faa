//! `cradle slurm submit` on a real single-node Slurm cluster, started here by
//! tests/slurm/cluster.sh (slurm-wlm and munge: `make deps` installs them): the array job of 3
//! shards and the merge job after it give every result file of one `cradle run` of the same
//! table, byte for byte (run.json aside, which lists the shards). Bad input is one line with
//! nothing submitted or written. Needs the real FMUs (`make fmus`, or $CRADLE_FMU_DIR) and root.

mod master_support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use master_support::{real_system, result_files};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The cluster, stopped (its daemons killed by PID) when dropped.
struct Cluster {
    dir: tempfile::TempDir,
    conf: PathBuf,
}

impl Cluster {
    fn start() -> Cluster {
        let dir = tempfile::tempdir().unwrap();
        let script = root().join("tests/slurm/cluster.sh");
        let out = Command::new("bash")
            .arg(&script)
            .arg("start")
            .arg(dir.path())
            .output()
            .expect("bash runs tests/slurm/cluster.sh");
        assert!(
            out.status.success(),
            "the test Slurm cluster cannot be started (tests/slurm/cluster.sh): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let conf = dir.path().join("slurm.conf");
        Cluster { dir, conf }
    }

    fn command(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = self.command("scancel").args(["--user", "root"]).status();
        let _ = Command::new("bash")
            .arg(root().join("tests/slurm/cluster.sh"))
            .arg("stop")
            .arg(self.dir.path())
            .status();
    }
}

fn cradle() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cradle"))
}

#[test]
fn a_study_submitted_to_slurm_merges_to_the_results_of_one_run() {
    let work = tempfile::tempdir().unwrap();
    let ssd = real_system(work.path()).canonicalize().unwrap();
    let table = root().join("scenarios/smoke.csv").canonicalize().unwrap();
    // The reference: one `cradle run` of the table on this machine.
    let reference = work.path().join("reference");
    let r = cradle()
        .args(["run", "--no-plots", "--scenarios"])
        .arg(&table)
        .arg("--system")
        .arg(&ssd)
        .arg("--out")
        .arg(&reference)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let cluster = Cluster::start();
    let study = work.path().join("study");
    let mut submit = cradle();
    submit
        .env("SLURM_CONF", &cluster.conf)
        .args([
            "slurm",
            "submit",
            "--tasks",
            "3",
            "--no-plots",
            "--scenarios",
        ])
        .arg(&table)
        .arg("--system")
        .arg(&ssd)
        .arg("--out")
        .arg(&study);
    let r = submit.output().unwrap();
    let stdout = String::from_utf8_lossy(&r.stdout).into_owned();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    // "submitted array job <id> ..." and "submitted merge job <id> ...".
    let id = |what: &str| -> String {
        stdout
            .lines()
            .find_map(|l| l.strip_prefix(&format!("submitted {what} job ")))
            .and_then(|rest| rest.split_whitespace().next())
            .unwrap_or_else(|| panic!("no {what} job id in: {stdout}"))
            .to_string()
    };
    let jobs = format!("{},{}", id("array"), id("merge"));
    // The scripts stay for the user to read.
    for script in ["shards.sbatch", "merge.sbatch"] {
        assert!(study.join("slurm").join(script).is_file(), "{script}");
    }
    // Wait until both jobs have left the queue.
    let start = Instant::now();
    loop {
        let q = cluster
            .command("squeue")
            .args(["-h", "-j", &jobs])
            .output()
            .unwrap();
        if String::from_utf8_lossy(&q.stdout).trim().is_empty() {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(600),
            "the jobs did not end in 600 s: {}",
            String::from_utf8_lossy(&q.stdout)
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let logs = |name: &str| {
        std::fs::read_to_string(study.join("slurm/logs").join(name)).unwrap_or_default()
    };
    let results = study.join("results");
    assert!(
        results.is_dir(),
        "the merge wrote no results; merge log: {}\nshard 1 log: {}",
        logs("merge.log"),
        logs("shard-1.log")
    );
    let (got, want) = (result_files(&results), result_files(&reference));
    let names = |f: &[(String, Vec<u8>)]| f.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
    assert_eq!(names(&got), names(&want), "the same result files");
    for ((name, a), (_, b)) in got.iter().zip(&want) {
        assert!(a == b, "{name} differs from the one-machine run's");
    }
    // Each task ran its shard: trials K-1, K-1+3, ... of every scenario.
    for k in 1..=3 {
        assert!(
            logs(&format!("shard-{k}.log")).contains(&format!("shard {k}/3")),
            "task {k}: {}",
            logs(&format!("shard-{k}.log"))
        );
    }
    cancelled_and_requeued_tasks(&cluster, work.path(), &ssd);
}

/// Waits until none of `jobs` (comma-separated ids) is in the queue.
fn wait_gone(cluster: &Cluster, jobs: &str, what: &str) {
    let start = Instant::now();
    loop {
        let q = cluster
            .command("squeue")
            .args(["-h", "-j", jobs])
            .output()
            .unwrap();
        if String::from_utf8_lossy(&q.stdout).trim().is_empty() {
            return;
        }
        assert!(
            start.elapsed() < Duration::from_secs(600),
            "{what}: not done in 600 s: {}",
            String::from_utf8_lossy(&q.stdout)
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// Journaled trials (complete chunks) in a shard's journals.
fn journaled(shard: &Path) -> usize {
    std::fs::read_dir(shard.join(".cradle-journal"))
        .map(|d| {
            d.flatten()
                .filter_map(|e| std::fs::read_to_string(e.path()).ok())
                .map(|t| t.lines().filter(|l| *l == "end").count())
                .sum()
        })
        .unwrap_or(0)
}

/// `scontrol` with `args`, which must succeed.
fn scontrol(cluster: &Cluster, args: &[&str]) {
    let r = cluster.command("scontrol").args(args).output().unwrap();
    assert!(
        r.status.success(),
        "scontrol {args:?}: {}",
        String::from_utf8_lossy(&r.stderr)
    );
}

/// Task 3 of `array`, once it has journaled some trials, is requeued (killed and queued
/// again) and started again at once.
fn requeue_task_3(cluster: &Cluster, study: &Path, array: &str) {
    let shard3 = study.join("shards/3");
    let start = Instant::now();
    while journaled(&shard3) < 20 {
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "task 3 journaled no trials"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    scontrol(cluster, &["requeue", &format!("{array}_3")]);
    // Slurm gives a requeued job a begin time about two minutes ahead: start it now (asked
    // again until the task runs or is done, as the update is refused while it completes).
    let start = Instant::now();
    loop {
        let _ = cluster
            .command("scontrol")
            .args(["update", &format!("JobId={array}_3"), "StartTime=now"])
            .output();
        let q = cluster
            .command("squeue")
            .args(["-h", "-r", "-o", "%K %T", "-j", array])
            .output()
            .unwrap();
        let running = String::from_utf8_lossy(&q.stdout)
            .lines()
            .any(|l| l.trim() == "3 RUNNING");
        if running || study.join("shards/3/long/shard.json").is_file() {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "the requeued task 3 did not start"
        );
        std::thread::sleep(Duration::from_millis(300));
    }
}

/// `cradle slurm status` of the study: tasks 1 and 3 done, 2 missing, and the resubmit
/// command.
fn assert_status(cluster: &Cluster, study: &Path) {
    let r = cradle()
        .env("SLURM_CONF", &cluster.conf)
        .args(["slurm", "status"])
        .arg(study)
        .output()
        .unwrap();
    let status = String::from_utf8_lossy(&r.stdout).into_owned();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(status.contains("shard 1/3: done"), "{status}");
    assert!(status.contains("shard 2/3: missing"), "{status}");
    assert!(status.contains("shard 3/3: done"), "{status}");
    let resubmit = format!("cradle slurm resubmit {}", study.display());
    assert!(status.contains(&resubmit), "{status}");
}

/// A study of 3 held tasks: task 2 is cancelled before it runs, task 3 is requeued while it
/// runs. `cradle slurm status` shows task 2 missing and names the resubmit command; the
/// requeued task resumes from its journal (its log says how many trials it took from it);
/// after `cradle slurm resubmit` the merged results equal one `cradle run`, with no manual
/// clean-up.
fn cancelled_and_requeued_tasks(cluster: &Cluster, work: &Path, ssd: &Path) {
    let table = work.join("long.csv");
    std::fs::write(
        &table,
        "name,seed,trials,iterations,rois\nlong,11,600,3,body+skull\n",
    )
    .unwrap();
    let reference = work.join("long-reference");
    let r = cradle()
        .args(["run", "--no-plots", "--scenarios"])
        .arg(&table)
        .arg("--system")
        .arg(ssd)
        .arg("--out")
        .arg(&reference)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let study = work.join("long-study");
    let r = cradle()
        .env("SLURM_CONF", &cluster.conf)
        .args(["slurm", "submit", "--tasks", "3", "--no-plots"])
        .arg("--sbatch-arg=--hold")
        .arg("--scenarios")
        .arg(&table)
        .arg("--system")
        .arg(ssd)
        .arg("--out")
        .arg(&study)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&r.stdout).into_owned();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let array = stdout
        .lines()
        .find_map(|l| l.strip_prefix("submitted array job "))
        .and_then(|r| r.split_whitespace().next())
        .unwrap()
        .to_string();
    let ok = |c: &mut Command| {
        let r = c.output().unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    };
    ok(cluster.command("scancel").arg(format!("{array}_2")));
    scontrol(cluster, &["release", &format!("{array}_1")]);
    scontrol(cluster, &["release", &format!("{array}_3")]);
    requeue_task_3(cluster, &study, &array);
    let tasks_done = |k: u32| study.join(format!("shards/{k}/long/shard.json")).is_file();
    let start = Instant::now();
    while !(tasks_done(1) && tasks_done(3)) {
        assert!(
            start.elapsed() < Duration::from_secs(600),
            "tasks 1 and 3 did not finish in 600 s"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let log3 = std::fs::read_to_string(study.join("slurm/logs/shard-3.log")).unwrap();
    let resumed: usize = log3
        .lines()
        .find_map(|l| {
            l.strip_prefix("note: scenario `long`: resuming with ")?
                .split_whitespace()
                .next()?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("task 3 did not resume from its journal: {log3}"));
    assert!(
        resumed >= 20,
        "task 3 took {resumed} trials from its journal: {log3}"
    );
    // Status: 1 and 3 done, 2 missing, and the resubmit command.
    assert_status(cluster, &study);
    let r = cradle()
        .env("SLURM_CONF", &cluster.conf)
        .args(["slurm", "resubmit"])
        .arg(&study)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&r.stdout).into_owned();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let merge = out
        .split("merge job ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .unwrap_or_else(|| panic!("no merge job in: {out}"))
        .to_string();
    let new_array = out
        .split("as array job ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .unwrap_or_else(|| panic!("no array job in: {out}"))
        .to_string();
    // The study's --sbatch-arg=--hold holds the resubmitted jobs too: release them.
    scontrol(cluster, &["release", &new_array]);
    scontrol(cluster, &["release", &merge]);
    wait_gone(
        cluster,
        &format!("{new_array},{merge}"),
        "the resubmitted task and the merge",
    );
    let results = study.join("results");
    assert!(
        results.is_dir(),
        "{}",
        std::fs::read_to_string(study.join("slurm/logs/merge.log")).unwrap_or_default()
    );
    let (got, want) = (result_files(&results), result_files(&reference));
    assert!(
        got == want,
        "the resubmitted study differs from one cradle run"
    );
}

#[test]
fn slurm_submit_refuses_bad_input_with_one_line_and_writes_nothing() {
    let work = tempfile::tempdir().unwrap();
    let table = root().join("scenarios/smoke.csv");
    let one_line = |args: &[&str], path: Option<&Path>, needle: &str| {
        let out = work.path().join("study");
        let mut c = cradle();
        c.args(["slurm", "submit", "--scenarios"])
            .arg(&table)
            .arg("--system")
            .arg(root().join("scenarios/system.ssd"))
            .arg("--out")
            .arg(&out)
            .args(args);
        if let Some(p) = path {
            c.env("PATH", p);
        }
        let r = c.output().unwrap();
        let stderr = String::from_utf8_lossy(&r.stderr).into_owned();
        assert!(!r.status.success(), "{args:?}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
        assert!(stderr.contains(needle), "`{needle}` not in: {stderr}");
        assert!(!out.exists(), "{args:?}: nothing written");
    };
    // No sbatch on PATH (an empty folder).
    let empty = work.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    one_line(&["--tasks", "3"], Some(&empty), "sbatch is not on PATH");
    one_line(
        &["--tasks", "0"],
        None,
        "--tasks must be at least 1 and at most 10000, not 0",
    );
    one_line(
        &["--tasks", "2", "--only", "nope"],
        None,
        "--only nope: no such scenario",
    );
    // `cradle run --shard slurm` outside a Slurm array task.
    let r = cradle()
        .env_remove("SLURM_ARRAY_TASK_ID")
        .args(["run", "--shard", "slurm", "--scenarios"])
        .arg(&table)
        .arg("--out")
        .arg(work.path().join("shard"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success());
    assert!(
        stderr.contains("SLURM_ARRAY_TASK_ID is not set"),
        "{stderr}"
    );
    assert!(!work.path().join("shard").exists());
}
