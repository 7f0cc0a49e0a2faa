//! Durable runs: every finished trial is journaled in `<out>/.cradle-journal/` as it
//! ends; after kill -9, SIGINT or SIGTERM, `cradle run --resume` continues the run and its
//! results equal those of an uninterrupted run, byte for byte (the reference is that
//! uninterrupted run, made here). SIGTERM to `--processes 2` leaves no process and no temporary
//! folder behind. Needs the real FMUs (`make fmus`, or $CRADLE_FMU_DIR).

mod master_support;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use master_support::{real_system, result_files};

/// Two scenarios of `trials` trials each: long enough (a few hundred ms each) to be
/// interrupted at a chosen moment.
fn table(dir: &Path, trials: u32) -> PathBuf {
    let sc = dir.join(format!("scenarios-{trials}.csv"));
    std::fs::write(
        &sc,
        format!(
            "name,seed,trials,iterations,rois\n\
             a,7,{trials},3,body+skull\n\
             b,8,{trials},3,body+skull\n"
        ),
    )
    .unwrap();
    sc
}

fn command(ssd: &Path, sc: &Path, out: &Path, args: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_cradle"));
    cmd.args(["run", "--no-plots", "--no-fmu-cache", "--threads", "2"])
        .args(args)
        .arg("--system")
        .arg(ssd)
        .arg("--scenarios")
        .arg(sc)
        .arg("--out")
        .arg(out);
    cmd
}

fn run(ssd: &Path, sc: &Path, out: &Path, args: &[&str]) -> Output {
    command(ssd, sc, out, args).output().unwrap()
}

/// The journal of scenario `s` of an in-process run into `out`.
fn journal(out: &Path, s: &str) -> PathBuf {
    out.join(".cradle-journal").join(format!("{s}.journal"))
}

/// Complete chunks (finished trials) in a journal.
fn journaled(journal: &Path) -> usize {
    std::fs::read_to_string(journal)
        .map(|t| t.lines().filter(|l| *l == "end").count())
        .unwrap_or(0)
}

/// Waits until `ready` holds (polling every millisecond), then sends `signal` to the child.
/// Fails if the child ended first: the moment was not reached.
fn interrupt_when(child: &mut Child, signal: i32, what: &str, ready: impl Fn() -> bool) {
    let start = Instant::now();
    while !ready() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended ({status}) before the moment `{what}`");
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "`{what}` not reached in 120 s"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    // SAFETY: kill(2) on the pid of our own child, which has not been waited for.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, signal) }, 0);
}

/// A moment to interrupt a run: what it is, the signal, and when it has come (given the
/// output folder).
type Moment = (&'static str, i32, Box<dyn Fn(&Path) -> bool>);

#[test]
fn kill_9_at_three_moments_or_sigint_then_resume_gives_the_uninterrupted_results() {
    let dir = tempfile::tempdir().unwrap();
    let ssd = real_system(dir.path());
    let trials = 200;
    let sc = table(dir.path(), trials);
    let reference = dir.path().join("uninterrupted");
    let r = run(&ssd, &sc, &reference, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let want = result_files(&reference);
    assert!(
        want.iter().any(|(f, _)| f == "b/trials.csv"),
        "the reference has every result file"
    );
    // The moments: a few trials of the first scenario done; the first scenario done (staged,
    // not yet in place) and the second begun; the second nearly done. Then SIGINT.
    let moments: [Moment; 4] = [
        (
            "5 trials of a",
            libc::SIGKILL,
            Box::new(|o: &Path| journaled(&journal(o, "a")) >= 5),
        ),
        (
            "a done, b begun",
            libc::SIGKILL,
            Box::new(|o: &Path| journaled(&journal(o, "b")) >= 1),
        ),
        (
            "b nearly done",
            libc::SIGKILL,
            Box::new(move |o: &Path| journaled(&journal(o, "b")) >= trials as usize - 20),
        ),
        (
            "SIGINT in a",
            libc::SIGINT,
            Box::new(|o: &Path| journaled(&journal(o, "a")) >= 50),
        ),
    ];
    for (i, (what, signal, ready)) in moments.iter().enumerate() {
        let out = dir.path().join(format!("interrupted-{i}"));
        let mut child = command(&ssd, &sc, &out, &[])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        interrupt_when(&mut child, *signal, what, || ready(&out));
        let ended = child.wait_with_output().unwrap();
        use std::os::unix::process::ExitStatusExt;
        if *signal == libc::SIGINT {
            // The interrupt handler: temporary folders removed, exit status 128 + 2.
            assert_eq!(ended.status.code(), Some(130), "{what}: exit status");
            let stderr = String::from_utf8_lossy(&ended.stderr);
            assert!(stderr.contains("interrupted by SIGINT"), "{what}: {stderr}");
            let hidden: Vec<_> = std::fs::read_dir(&out)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with('.') && n != ".cradle-journal")
                .collect();
            assert!(
                hidden.is_empty(),
                "{what}: staging folders left: {hidden:?}"
            );
        } else {
            assert_eq!(ended.status.signal(), Some(libc::SIGKILL), "{what}");
        }
        assert!(
            !out.join("b").exists(),
            "{what}: no result is in place before the run ends"
        );
        let r = run(&ssd, &sc, &out, &["--resume"]);
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert!(r.status.success(), "{what}: --resume: {stderr}");
        assert!(
            stderr.contains("resuming with"),
            "{what}: says it resumes: {stderr}"
        );
        same_results(&result_files(&out), &want, what);
    }
}

#[test]
fn resume_refuses_a_journal_of_another_run_and_a_plain_run_starts_over() {
    let dir = tempfile::tempdir().unwrap();
    let ssd = real_system(dir.path());
    let sc = table(dir.path(), 200);
    let out = dir.path().join("out");
    let mut child = command(&ssd, &sc, &out, &[])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let a = out.join(".cradle-journal/a.journal");
    interrupt_when(&mut child, libc::SIGKILL, "5 trials of a", || {
        journaled(&a) >= 5
    });
    child.wait().unwrap();
    // Another run: the same scenarios with 150 trials (the journal's scenario row says 200).
    let other = table(dir.path(), 150);
    let r = run(&ssd, &other, &out, &["--resume"]);
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{stderr}");
    let line = stderr.lines().last().unwrap();
    assert!(
        line.starts_with("error: ")
            && line.contains(&format!(
                "{}:2: the journal is not of this run",
                a.display()
            ))
            && line.contains("trials=150"),
        "one line naming the journal, its line and what differs: {stderr}"
    );
    assert!(!out.join("a").exists(), "nothing written");
    // A staging folder of a process that no longer runs (pid above Linux's pid_max, 2^22).
    let stale = out.join(".a.partial-4194305-XYZ");
    std::fs::create_dir_all(&stale).unwrap();
    std::fs::write(stale.join("trials.csv"), "half").unwrap();
    // Without --resume: the journal is removed, the run starts over, the stale folder goes.
    let r = run(&ssd, &other, &out, &[]);
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{stderr}");
    assert!(
        stderr.contains("removed the journal of an interrupted run"),
        "{stderr}"
    );
    assert!(stderr.contains("left by an interrupted run"), "{stderr}");
    assert!(!stale.exists(), "the stale staging folder is removed");
    let reference = dir.path().join("reference");
    assert!(run(&ssd, &other, &reference, &[]).status.success());
    same_results(
        &result_files(&out),
        &result_files(&reference),
        "a fresh run",
    );
}

/// Asserts that two runs wrote the same files with the same bytes.
fn same_results(got: &[(String, Vec<u8>)], want: &[(String, Vec<u8>)], what: &str) {
    let names = |f: &[(String, Vec<u8>)]| f.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
    assert_eq!(
        names(got),
        names(want),
        "{what}: the same files, nothing left over"
    );
    for ((name, a), (_, b)) in got.iter().zip(want) {
        assert!(
            a == b,
            "{what}: {name} differs from the uninterrupted run's"
        );
    }
}

/// The pids of the processes whose parent is `parent` (Linux /proc).
fn children_of(parent: u32) -> Vec<u32> {
    let mut kids = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else {
            continue;
        };
        // `pid (comm) state ppid ...`
        let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
        let mut f = rest.split_whitespace();
        let (_, ppid) = (f.next(), f.next());
        if ppid == Some(parent.to_string().as_str()) {
            kids.push(pid);
        }
    }
    kids
}

/// Whether process `pid` runs (a zombie, dead but not reaped, does not).
fn runs(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|stat| {
        let state = stat
            .rsplit_once(')')
            .and_then(|(_, r)| r.split_whitespace().next());
        !matches!(state, Some("Z" | "X"))
    })
}

#[test]
fn sigterm_to_processes_2_or_isolate_leaves_no_process_and_no_temporary_folder_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let ssd = real_system(dir.path());
    let sc = table(dir.path(), 200);
    let reference = dir.path().join("reference");
    assert!(run(&ssd, &sc, &reference, &[]).status.success());
    for (mode, args) in [
        ("processes", &["--processes", "2"][..]),
        ("isolate", &["--isolate", "--processes", "2"][..]),
    ] {
        let tmp = dir.path().join(format!("tmp-{mode}"));
        std::fs::create_dir_all(&tmp).unwrap();
        let out = dir.path().join(mode);
        let mut child = command(&ssd, &sc, &out, args)
            .env("TMPDIR", &tmp)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let journal = out.join(format!(".cradle-journal/{mode}-2"));
        let parent = child.id();
        let shards = std::cell::RefCell::new(Vec::new());
        interrupt_when(
            &mut child,
            libc::SIGTERM,
            "both shards running, trials journaled",
            || {
                *shards.borrow_mut() = children_of(parent);
                shards.borrow().len() == 2
                    && journaled(&journal.join("1/a.journal")) >= 5
                    && journaled(&journal.join("2/a.journal")) >= 5
            },
        );
        let ended = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&ended.stderr);
        assert_eq!(
            ended.status.code(),
            Some(143),
            "{mode}: 128 + SIGTERM: {stderr}"
        );
        let shards = shards.into_inner();
        let start = Instant::now();
        while shards.iter().any(|&p| runs(p)) && start.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(10));
        }
        let left: Vec<u32> = shards.iter().copied().filter(|&p| runs(p)).collect();
        assert!(
            left.is_empty(),
            "{mode}: shard processes still running: {left:?}"
        );
        let temporary: Vec<_> = std::fs::read_dir(&tmp)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .collect();
        assert!(
            temporary.is_empty(),
            "{mode}: temporary folders left: {temporary:?}"
        );
        // The run continues from the shards' journals, and ends as one uninterrupted run.
        let resume: Vec<&str> = args.iter().copied().chain(["--resume"]).collect();
        let r = run(&ssd, &sc, &out, &resume);
        assert!(
            r.status.success(),
            "{mode}: {}",
            String::from_utf8_lossy(&r.stderr)
        );
        same_results(
            &result_files(&out),
            &result_files(&reference),
            &format!("the resumed {mode} run"),
        );
    }
}
