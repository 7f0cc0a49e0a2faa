//! Memory flat in the number of trials (issues #17 and #19): `cradle run` writes its result
//! files from its journal a trial at a time and `cradle merge` reads the shards' record files
//! side by side, so twenty times the trials take no more memory. Before, every record was
//! held until the end: the cradle of b0ae1e9 took 22 MiB more for the larger run here than for
//! the smaller (2.9 KiB per trial of this scenario: 3 iterations, 2 ROIs) and 29 MiB more for
//! the merge.
//!
//! The peak resident memory is the kernel's (`getrusage(RUSAGE_CHILDREN)`: the largest child
//! this process has waited for, its own children included), so this file holds one test: no
//! other test's processes in the figure.

mod master_support;

use std::path::Path;
use std::process::Command;

use master_support::*;

/// The largest peak resident set (KiB) of the children waited for so far.
fn children_peak_kib() -> i64 {
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    assert_eq!(
        unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) },
        0
    );
    usage.ru_maxrss
}

fn cradle(args: &[&str], paths: &[&Path]) {
    let o = Command::new(env!("CARGO_BIN_EXE_cradle"))
        .args(args)
        .args(paths)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn run(ssd: &Path, sc: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec!["run", "--threads", "2", "--no-fmu-cache"];
    args.extend(extra);
    args.extend(["--system"]);
    let o = Command::new(env!("CARGO_BIN_EXE_cradle"))
        .args(&args)
        .arg(ssd)
        .arg("--scenarios")
        .arg(sc)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn twenty_times_the_trials_take_no_more_memory_to_run_or_to_merge() {
    let dir = tempfile::tempdir().unwrap();
    let ssd = standin_system(dir.path());
    let (small, large) = (400u32, 8000u32);
    let table = |n: u32| {
        let d = dir.path().join(format!("t{n}"));
        std::fs::create_dir(&d).unwrap();
        write_scenarios(
            &d,
            &format!("name,seed,trials,iterations,rois\nm,1,{n},3,body+skull\n"),
        )
    };
    let (sc_small, sc_large) = (table(small), table(large));
    run(&ssd, &sc_small, &dir.path().join("small"), &[]);
    let base = children_peak_kib();
    let one = dir.path().join("large");
    run(&ssd, &sc_large, &one, &[]);
    let ran = children_peak_kib();
    // The same trials in two shards, merged (with the plots).
    let shards: Vec<_> = (1..=2).map(|k| dir.path().join(format!("s{k}"))).collect();
    for (k, s) in shards.iter().enumerate() {
        run(&ssd, &sc_large, s, &["--shard", &format!("{}/2", k + 1)]);
    }
    let merged = dir.path().join("merged");
    cradle(
        &["merge"],
        &[&shards[0], &shards[1], Path::new("--out"), &merged],
    );
    let merge = children_peak_kib();
    let lines = |p: &Path| std::fs::read_to_string(p.join("m/trials.csv")).unwrap();
    assert_eq!(lines(&merged), lines(&one), "the merge is the run");
    assert_eq!(
        lines(&one).lines().filter(|l| !l.starts_with('#')).count() as u32,
        1 + large * 3 * 2
    );
    // 4 MiB: a fifth of what holding the records took, well above the noise of the
    // allocator and of the stand-in FMUs' loading.
    let limit = 4 * 1024;
    assert!(
        ran - base < limit && merge - base < limit,
        "peak memory grew with the trials: {small} trials {base} KiB, {large} trials {ran} KiB, \
         their merge {merge} KiB"
    );
}
