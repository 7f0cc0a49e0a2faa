//! `cradle run --shard K/N` and `cradle merge` on the real system (scenarios/smoke.csv): the
//! merged results are those of one unsharded run, byte for byte, and shards that do not
//! belong together are refused with one line, writing nothing. Needs the real FMUs
//! (`make fmus`, or $CRADLE_FMU_DIR).

mod master_support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use master_support::{real_system, smoke_csv};

fn cradle(args: &[&str], extra: &[&Path]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cradle"))
        .args(args)
        .args(extra)
        .output()
        .unwrap()
}

/// `cradle run <args> --system ssd --scenarios sc --out out`, as it ends.
fn run_with(args: &[&str], ssd: &Path, sc: &Path, out: &Path) -> Output {
    let paths = [
        Path::new("--system"),
        ssd,
        Path::new("--scenarios"),
        sc,
        Path::new("--out"),
        out,
    ];
    cradle(&[&["run"], args].concat(), &paths)
}

fn run(ssd: &Path, sc: &Path, out: &Path, threads: &str, shard: Option<&str>) -> Output {
    let mut args = vec!["--no-fmu-cache", "--threads", threads];
    if let Some(s) = shard {
        args.extend(["--shard", s]);
    }
    let r = run_with(&args, ssd, sc, out);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    r
}

/// `cradle merge` of `shards` into `out`, judged on scenarios/requirements.csv (as a run of
/// scenarios/smoke.csv is, by default).
fn merge(out: &Path, shards: &[&Path]) -> Output {
    let requirements = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/requirements.csv");
    let mut args: Vec<&Path> = shards.to_vec();
    args.extend([
        Path::new("--requirements"),
        &requirements,
        Path::new("--out"),
        out,
    ]);
    cradle(&["merge"], &args)
}

/// The scenario folders of an output folder (a run of scenarios/smoke.csv also writes
/// requirements.csv, from scenarios/requirements.csv beside it; a merge judges only with
/// --requirements).
fn scenario_dirs(dir: &Path) -> Vec<String> {
    files(dir)
        .into_iter()
        .filter(|n| dir.join(n).is_dir())
        .collect()
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn merged_shards_equal_one_run_byte_for_byte() {
    let d = tempfile::tempdir().unwrap();
    let ssd = real_system(d.path());
    let whole = d.path().join("whole");
    run(&ssd, &smoke_csv(), &whole, "2", None);
    // Three shards, on different thread counts; merged in a shuffled order.
    let shards: Vec<PathBuf> = (1..=3).map(|k| d.path().join(format!("s{k}"))).collect();
    for (k, (s, threads)) in shards.iter().zip(["1", "2", "1"]).enumerate() {
        let r = run(
            &ssd,
            &smoke_csv(),
            s,
            threads,
            Some(&format!("{}/3", k + 1)),
        );
        let stdout = String::from_utf8_lossy(&r.stdout);
        assert!(
            stdout.contains(&format!("smoke_fc_ob shard {}/3: ", k + 1)),
            "{stdout}"
        );
        // A shard writes its records, not results.
        assert_eq!(files(&s.join("smoke_fc_ob")), ["records.txt", "shard.json"]);
    }
    let merged = d.path().join("merged");
    let m = merge(&merged, &[&shards[2], &shards[0], &shards[1]]);
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    let scenarios = scenario_dirs(&whole);
    assert_eq!(scenario_dirs(&merged), scenarios);
    assert_eq!(
        std::fs::read(merged.join("requirements.csv")).unwrap(),
        std::fs::read(whole.join("requirements.csv")).unwrap()
    );
    for name in &scenarios {
        let (w, g) = (whole.join(name), merged.join(name));
        assert_eq!(files(&g), files(&w), "{name}: the same files");
        for f in files(&w) {
            let (a, b) = (
                std::fs::read(w.join(&f)).unwrap(),
                std::fs::read(g.join(&f)).unwrap(),
            );
            if f == "run.json" {
                // The same, except who ran it.
                let parse = |x: &[u8]| -> serde_json::Value { serde_json::from_slice(x).unwrap() };
                let (mut a, mut b) = (parse(&a), parse(&b));
                assert_eq!(b["merged_from"].as_array().unwrap().len(), 3);
                for key in ["threads", "workers", "merged_from"] {
                    a.as_object_mut().unwrap().remove(key);
                    b.as_object_mut().unwrap().remove(key);
                }
                assert_eq!(a, b, "{name}/run.json");
            } else {
                assert!(
                    a == b,
                    "{name}/{f} differs between the merged shards and one run"
                );
            }
        }
    }
    // The stdout table is the run's.
    let table = |o: &Output| -> String {
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter(|l| !l.starts_with("wrote "))
            .map(|l| l.to_string() + "\n")
            .collect()
    };
    let again = d.path().join("again");
    let one = run(&ssd, &smoke_csv(), &again, "1", None);
    assert_eq!(table(&m), table(&one));
}

#[test]
fn shards_that_do_not_belong_together_are_refused_and_nothing_is_written() {
    let d = tempfile::tempdir().unwrap();
    let ssd = real_system(d.path());
    let sc = d.path().join("one.csv");
    std::fs::write(
        &sc,
        "name,seed,trials,iterations,rois\nx,4,5,2,body+skull\n",
    )
    .unwrap();
    let s: Vec<PathBuf> = (1..=3).map(|k| d.path().join(format!("s{k}"))).collect();
    for (k, dir) in s.iter().enumerate() {
        run(&ssd, &sc, dir, "1", Some(&format!("{}/3", k + 1)));
    }
    let out = d.path().join("out");
    let refused = |shards: &[&Path], needle: &str| {
        let r = merge(&out, shards);
        let err = String::from_utf8_lossy(&r.stderr).into_owned();
        assert!(!r.status.success(), "accepted: {needle}");
        assert_eq!(err.lines().count(), 1, "one line: {err}");
        assert!(err.contains(needle), "expected `{needle}` in: {err}");
        assert!(
            !out.join("x").exists(),
            "results written although the merge was refused"
        );
    };
    refused(&[&s[0], &s[1]], "scenario `x`: shard 3/3 missing");
    refused(&[&s[0], &s[1], &s[1]], "are both shard 2/3");
    // A shard of another scenario row (a different seed).
    let other = d.path().join("other.csv");
    std::fs::write(
        &other,
        "name,seed,trials,iterations,rois\nx,5,5,2,body+skull\n",
    )
    .unwrap();
    let o = d.path().join("o3");
    run(&ssd, &other, &o, "1", Some("3/3"));
    refused(&[&s[0], &s[1], &o], "differ in scenario_columns");
    // A shard run on other FMUs.
    let t = d.path().join("t3");
    copy_dir(&s[2], &t);
    let manifest = t.join("x/shard.json");
    let text = std::fs::read_to_string(&manifest).unwrap();
    let sha = text.split("\"sha256\": \"").nth(1).unwrap()[..64].to_string();
    std::fs::write(&manifest, text.replace(&sha, &"0".repeat(64))).unwrap();
    refused(
        &[&s[0], &s[1], &t],
        "differ in the FMU of component `couch` (SHA-256)",
    );
    // A damaged record file: named with its line.
    let r3 = d.path().join("r3");
    copy_dir(&s[2], &r3);
    let records = r3.join("x/records.txt");
    let text = std::fs::read_to_string(&records).unwrap();
    let cut = text.lines().count() - 1;
    std::fs::write(
        &records,
        text.lines().take(cut).collect::<Vec<_>>().join("\n") + "\n",
    )
    .unwrap();
    refused(
        &[&s[0], &s[1], &r3],
        &format!(
            "x/records.txt:{}: the file ends where a `outcome` line was expected",
            cut + 1
        ),
    );
    // A manifest whose shard index is out of range.
    let i3 = d.path().join("i3");
    copy_dir(&s[2], &i3);
    let manifest = i3.join("x/shard.json");
    let text = std::fs::read_to_string(&manifest).unwrap();
    std::fs::write(&manifest, text.replacen("\"index\": 3", "\"index\": 9", 1)).unwrap();
    refused(
        &[&s[0], &s[1], &i3],
        "shard 9/3 in shard.json is not a shard",
    );
    // Record files that do not hold their share of the trials (5 trials in 3 shards: shard
    // 2/3 has trials 1 and 4), found as the merge reads them a trial at a time.
    let short = d.path().join("short2");
    copy_dir(&s[1], &short);
    let records = short.join("x/records.txt");
    let text = std::fs::read_to_string(&records).unwrap();
    let last = text.rfind("\ntrial ").unwrap() + 1;
    std::fs::write(&records, &text[..last]).unwrap();
    refused(
        &[&s[0], &short, &s[2]],
        "records.txt ends before trial 4, which shard 2/3 of 5 trials has",
    );
    std::fs::write(&records, text.replacen("\ntrial 4 ", "\ntrial 7 ", 1)).unwrap();
    refused(
        &[&s[0], &short, &s[2]],
        "records.txt holds trial 7 where shard 2/3 of 5 trials has trial 4",
    );
    std::fs::write(&records, text.clone() + &text[last..]).unwrap();
    refused(
        &[&s[0], &short, &s[2]],
        "records.txt holds trial 4 beyond the share of shard 2/3 of 5 trials",
    );
    // A folder without shards.
    refused(&[&s[0], d.path()], "no shard results in it");
    // A shard draws no plots: --no-plots belongs to the merge.
    let p = d.path().join("p1");
    let r = run_with(&["--shard", "1/3", "--no-plots"], &ssd, &sc, &p);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success());
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("--no-plots has no effect with --shard") && err.contains("`cradle merge`"),
        "{err}"
    );
    assert!(!p.exists());
    // And the three that belong together merge.
    let r = merge(&out, &[&s[0], &s[1], &s[2]]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(out.join("x/trials.csv").is_file());
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

#[test]
fn processes_n_runs_shards_in_child_processes_with_the_results_of_one_run() {
    let d = tempfile::tempdir().unwrap();
    let ssd = real_system(d.path());
    let whole = d.path().join("whole");
    run(&ssd, &smoke_csv(), &whole, "1", None);
    let split = d.path().join("split");
    let r = run_with(
        &["--no-fmu-cache", "--threads", "2", "--processes", "3"],
        &ssd,
        &smoke_csv(),
        &split,
    );
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{stderr}");
    assert!(
        stderr.contains("running 3 shard processes of 1 thread each"),
        "{stderr}"
    );
    // Both judged on scenarios/requirements.csv, beside the table, alike.
    assert_eq!(
        std::fs::read(split.join("requirements.csv")).unwrap(),
        std::fs::read(whole.join("requirements.csv")).unwrap()
    );
    for name in scenario_dirs(&whole) {
        for f in files(&whole.join(&name)) {
            if f == "run.json" {
                let json: serde_json::Value =
                    serde_json::from_slice(&std::fs::read(split.join(&name).join(&f)).unwrap())
                        .unwrap();
                assert_eq!(json["merged_from"].as_array().unwrap().len(), 3);
                continue;
            }
            let a = std::fs::read(whole.join(&name).join(&f)).unwrap();
            let b = std::fs::read(split.join(&name).join(&f)).unwrap();
            assert!(
                a == b,
                "{name}/{f} differs between --processes 3 and one process"
            );
        }
    }
    // A shard that fails is named, and nothing is written.
    let sc = d.path().join("bad.csv");
    std::fs::write(
        &sc,
        "name,seed,trials,iterations,rois,couch\nb,1,4,2,skull,missing.fmu\n",
    )
    .unwrap();
    let out = d.path().join("none");
    let r = run_with(&["--processes", "2"], &ssd, &sc, &out);
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success());
    let last = stderr.lines().last().unwrap();
    assert!(
        last.starts_with("error: shard 1/2 failed (exit status 1): error: ")
            && last.contains("missing.fmu")
            && last.ends_with("(and 1 more); nothing written"),
        "{stderr}"
    );
    assert!(!out.join("b").exists());
}
