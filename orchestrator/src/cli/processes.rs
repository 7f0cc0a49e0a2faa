//! `cradle run --processes N` and `--isolate`: the trials in worker processes, each with its
//! journal, supervised, with interrupts cleaned up and lost trials recorded.

use crate::*;

/// How a child process ended, for a message: its exit status, or the signal that killed it
/// by number and name (`signal 11 (SIGSEGV)`).
pub(crate) fn exit_cause(status: &std::process::ExitStatus) -> String {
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
pub(crate) fn check_share(share: f64) -> Result<()> {
    if !(0.0..=1.0).contains(&share) {
        bail!("--max-failed-share must be within 0..1, not {share}");
    }
    Ok(())
}

/// How `cradle run` splits its work: `--shard K/N`, `--processes N`, `--isolate` (with its
/// trial timeout in seconds) and a worker's `--journal DIR`.
pub(crate) struct Sharding {
    pub(crate) shard: Option<master::shard::Shard>,
    pub(crate) processes: Option<u32>,
    pub(crate) isolate: Option<f64>,
    pub(crate) journal: Option<PathBuf>,
    pub(crate) resume: bool,
    pub(crate) breadcrumb: Option<PathBuf>,
}

/// Where the shards of `cradle run --processes N` / `--isolate` end up: merged into `out`
/// (with or without plots, judged by `max_failed_share`); the shards' journals are in
/// `journals` (`journals/<k>/`), removed once the results are in place; temporary folders are
/// registered in `cleanup` for the interrupt handler.
pub(crate) struct Ends<'a> {
    pub(crate) out: &'a Path,
    pub(crate) no_plots: bool,
    pub(crate) max_failed_share: f64,
    pub(crate) judging: &'a Judging,
    pub(crate) journals: &'a Path,
    pub(crate) cleanup: &'a master::report::Cleanup,
}

/// The journal folder of the `n` shard processes of a `mode` (`processes`, `isolate`) run into
/// `out`: `<out>/.cradle-journal/<mode>-<n>`. Without `resume`, an earlier one is removed.
pub(crate) fn worker_journals(out: &Path, mode: &str, n: u32, resume: bool) -> Result<PathBuf> {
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
pub(crate) fn run_temp_dir(cleanup: &master::report::Cleanup) -> Option<tempfile::TempDir> {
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
pub(crate) fn register(cleanup: &master::report::Cleanup, dir: &Path) {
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
pub(crate) fn handle_interrupts(cleanup: master::report::Cleanup, run: bool) {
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
pub(crate) fn remove_journals(ends: &Ends<'_>) {
    let _ = std::fs::remove_dir_all(ends.journals);
    let _ = std::fs::remove_dir(ends.out.join(master::report::JOURNAL_DIR));
}

/// Asks the kernel to kill the child with SIGKILL when this process dies (SIGKILL, a crash,
/// the interrupt handler's exit), so that no shard or worker outlives the run.
pub(crate) fn die_with_parent(cmd: &mut std::process::Command) {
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
pub(crate) struct ChildArgs<'a> {
    pub(crate) scenarios: &'a Path,
    pub(crate) system: &'a Path,
    pub(crate) only: &'a [String],
    pub(crate) trials: Option<u32>,
    pub(crate) threads: usize,
    pub(crate) loop_tolerance: f64,
    pub(crate) loop_max_iterations: u32,
    pub(crate) cache: &'a CacheArgs,
}

/// The command line of the child `cradle run` that runs shard `k`/`n` of `a` into `out`.
pub(crate) fn child_command(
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
pub(crate) struct Workers(Vec<Worker>);

pub(crate) struct Worker {
    pub(crate) shard: u32,
    pub(crate) child: std::process::Child,
    pub(crate) stderr: PathBuf,
    /// The bytes in the worker's journals when they last grew, and when that was.
    pub(crate) journaled: u64,
    pub(crate) since: std::time::Instant,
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
pub(crate) fn journaled_bytes(dir: &Path) -> u64 {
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
pub(crate) fn run_isolated(
    a: &ChildArgs<'_>,
    n: u32,
    ends: &Ends<'_>,
    timeout: std::time::Duration,
) -> Result<()> {
    check_share(ends.max_failed_share)?;
    let exe = std::env::current_exe().context("cannot find this program to start its workers")?;
    let tmp = tempfile::Builder::new()
        .prefix(".cradle-isolate-")
        .tempdir()
        .context("cannot create a temporary folder for the workers")?;
    register(ends.cleanup, tmp.path());
    let journal = |k: u32| ends.journals.join(k.to_string());
    let crumb = |k: u32| crumb_path(tmp.path(), k);
    let mut started = 0u32;
    let mut spawn = |k: u32| -> Result<Worker> {
        started += 1;
        spawn_worker(&exe, a, k, n, tmp.path(), &journal(k), started)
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
                None => match kill_if_hung(w, &journal(k), timeout) {
                    Some(cause) => cause,
                    None => {
                        i += 1;
                        continue;
                    }
                },
                Some(status) => {
                    let stderr = std::fs::read_to_string(&w.stderr).unwrap_or_default();
                    collect_notes(&stderr, &mut notes);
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
                    crash_cause(&status, last)
                }
            };
            let cause = with_last_call(cause, &crumb(k));
            let opts = lost_trial_options(a, k, n, journal(k));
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

/// Where worker `k` of `--isolate` leaves the FMI call it is in.
fn crumb_path(tmp: &Path, k: u32) -> PathBuf {
    tmp.join(format!("breadcrumb-{k}"))
}

/// Starts worker `k` of `--isolate` (its `started`-th start) on shard k/n with its journal,
/// its breadcrumb and its stderr in files under `tmp`.
fn spawn_worker(
    exe: &Path,
    a: &ChildArgs<'_>,
    k: u32,
    n: u32,
    tmp: &Path,
    journal: &Path,
    started: u32,
) -> Result<Worker> {
    use std::process::Stdio;
    let stderr = tmp.join(format!("worker-{k}.{started}.stderr"));
    let file = std::fs::File::create(&stderr)
        .with_context(|| format!("cannot create {}", stderr.display()))?;
    std::fs::create_dir_all(journal)
        .with_context(|| format!("cannot create {}", journal.display()))?;
    let mut cmd = child_command(exe, a, k, n, &tmp.join(k.to_string()), journal);
    cmd.arg("--breadcrumb")
        .arg(crumb_path(tmp, k))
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
        journaled: journaled_bytes(journal),
        since: std::time::Instant::now(),
    })
}

/// A running worker that has journaled nothing new for `timeout` is killed; the cause, or
/// None while it is within its time.
fn kill_if_hung(w: &mut Worker, journal: &Path, timeout: std::time::Duration) -> Option<String> {
    let bytes = journaled_bytes(journal);
    if bytes != w.journaled {
        (w.journaled, w.since) = (bytes, std::time::Instant::now());
    }
    if w.since.elapsed() <= timeout {
        return None;
    }
    let _ = w.child.kill();
    let _ = w.child.wait();
    Some(format!(
        "the worker process ran past --trial-timeout ({} s) and was killed",
        timeout.as_secs_f64()
    ))
}

/// The cause of a worker's death by a signal or an exit status that is not cradle's, with
/// the last line it wrote unless that is a note.
fn crash_cause(status: &std::process::ExitStatus, last: &str) -> String {
    let how = exit_cause(status);
    let how = match status.code() {
        Some(_) => format!("the worker process exited ({how})"),
        None => format!("the worker process was {how}"),
    };
    if last.is_empty() || last.starts_with("note: ") || last.starts_with("warning: ") {
        how
    } else {
        format!("{how}: {last}")
    }
}

/// What the worker was doing: the FMI call it made last (a crash or a hang inside an FMU is
/// inside that call).
fn with_last_call(cause: String, crumb: &Path) -> String {
    match fmi_import::breadcrumb::read(crumb) {
        Some((function, instance)) => {
            format!("{cause} (its last FMI call: {function} of component `{instance}`)")
        }
        None => cause,
    }
}

/// A worker's notes and warnings, each kept once, to be passed on at the end.
fn collect_notes(stderr: &str, notes: &mut Vec<String>) {
    for line in stderr
        .lines()
        .filter(|l| l.starts_with("note: ") || l.starts_with("warning: "))
    {
        if !notes.iter().any(|x| x == line) {
            notes.push(line.to_string());
        }
    }
}

/// The options under which the supervisor records, in shard `k`'s journal, the trial a
/// worker lost.
fn lost_trial_options(
    a: &ChildArgs<'_>,
    k: u32,
    n: u32,
    journal: PathBuf,
) -> master::report::RunOptions {
    master::report::RunOptions {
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
        journal: Some(journal),
        resume: true,
        cleanup: None,
        breadcrumb: None,
        keep_records: false,
    }
}

/// The end of `--processes` and `--isolate`: the `n` shards in `dir`/1..n merged into the
/// results, then the workers' journals removed (also when the exit-status rules fail the run:
/// its results are complete).
pub(crate) fn merge_workers(dir: &Path, n: u32, ends: &Ends<'_>) -> Result<()> {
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

/// `cradle run --processes N`: runs shards 1/N..N/N as child processes of this program into
/// a temporary folder, then merges them into `out` (nothing is written there if a shard
/// fails). The children's notes are passed on once each.
pub(crate) fn run_in_processes(a: &ChildArgs<'_>, n: u32, ends: &Ends<'_>) -> Result<()> {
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
