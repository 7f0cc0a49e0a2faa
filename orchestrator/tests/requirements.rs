//! Requirement verdicts: `cradle run` and `cradle merge` judge every scenario
//! on a requirements table and write `<out>/requirements.csv`; `--require` makes a miss exit
//! status 3; a bad table is one line and nothing runs. The values are checked against the
//! result files they come from (summary.csv, run.json), read independently here.

mod master_support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use master_support::*;

fn run(ssd: &Path, sc: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["run", "--no-fmu-cache", "--no-plots", "--threads", "2"];
    args.extend(extra);
    cradle_flags(
        &args,
        &[("--system", ssd), ("--scenarios", sc), ("--out", out)],
    )
}

/// Requirements that pass, fail and do not apply to smoke.csv's scenarios.
const TABLE: &str = "# a test table\n\
id,text,quantity,statistic,iteration,threshold,source\n\
R-rot,after alignment,rotation_error_deg,p95,last,100,test\n\
R-tra,after one correction,translation_error_mm,median,1,0,test\n\
R-fix,fixation,fixation_rotation_deg,rms,,5,test\n\
R-fail,failed trials,failed_trials,share,,0.5,test\n";

/// The rows of a CSV file without its `#` lines, split at commas outside quotes.
fn rows(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut r = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .has_headers(false)
        .from_reader(text.as_bytes());
    r.records()
        .map(|x| x.unwrap().iter().map(str::to_string).collect())
        .collect()
}

fn column(header: &[String], name: &str) -> usize {
    header.iter().position(|h| h == name).unwrap()
}

#[test]
fn every_scenario_is_judged_on_every_requirement_from_its_result_files() {
    let d = tempfile::tempdir().unwrap();
    let ssd = real_system(d.path());
    let req = d.path().join("req.csv");
    std::fs::write(&req, TABLE).unwrap();
    let out = d.path().join("out");
    let o = run(
        &ssd,
        &smoke_csv(),
        &out,
        &["--requirements", req.to_str().unwrap()],
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let verdicts = rows(&out.join("requirements.csv"));
    let scenarios = [
        "smoke_fc_ob",
        "smoke_nofc_noob",
        "smoke_fixation",
        "smoke_fractions",
    ];
    assert_eq!(verdicts.len(), 1 + scenarios.len() * 4);
    for s in scenarios {
        check_verdicts_of(&verdicts, &out, s, &stdout);
    }

    // --require: the same files, exit status 3, one line naming the scenarios.
    let strict = d.path().join("strict");
    let o = run(
        &ssd,
        &smoke_csv(),
        &strict,
        &["--requirements", req.to_str().unwrap(), "--require"],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err
        .trim_end()
        .lines()
        .last()
        .unwrap()
        .contains("requirements not met (--require): smoke_fc_ob"));
    assert_eq!(
        std::fs::read(strict.join("requirements.csv")).unwrap(),
        std::fs::read(out.join("requirements.csv")).unwrap()
    );

    // The same verdicts from --processes 2, and from the merge of two shards.
    same_verdicts_from_processes_and_merge(d.path(), &ssd, &req, &out);

    // By default, requirements.csv beside the scenario table.
    let beside = d.path().join("beside");
    std::fs::create_dir(&beside).unwrap();
    let table = beside.join("t.csv");
    std::fs::copy(smoke_csv(), &table).unwrap();
    std::fs::write(beside.join("requirements.csv"), TABLE).unwrap();
    let o = run(
        &ssd,
        &table,
        &beside.join("out"),
        &["--only", "smoke_fc_ob"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(rows(&beside.join("out/requirements.csv")).len(), 1 + 4);
}

/// Scenario `s`'s verdicts in requirements.csv (`verdicts`), each against the result file
/// its value comes from, read here from `out`.
fn check_verdicts_of(verdicts: &[Vec<String>], out: &Path, s: &str, stdout: &str) {
    let h = &verdicts[0];
    let (sc, id, value, verdict, at) = (
        column(h, "scenario"),
        column(h, "requirement"),
        column(h, "value"),
        column(h, "verdict"),
        column(h, "at"),
    );
    let of = |r: &str| {
        verdicts
            .iter()
            .find(|v| v[sc] == s && v[id] == r)
            .unwrap_or_else(|| panic!("no row for {s} {r}"))
    };
    // R-rot: the worst fraction's p95 after the last iteration, as summary.csv has it.
    let summary = rows(&out.join(s).join("summary.csv"));
    let sh = &summary[0];
    let last = summary[1..]
        .iter()
        .map(|r| r[column(sh, "iteration")].parse::<u32>().unwrap())
        .max()
        .unwrap();
    let worst = |col: &str, it: u32| {
        summary[1..]
            .iter()
            .filter(|r| r[column(sh, "iteration")].parse::<u32>().unwrap() == it)
            .map(|r| r[column(sh, col)].parse::<f64>().unwrap())
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let rot = of("R-rot");
    assert_eq!(
        rot[value].parse::<f64>().unwrap(),
        worst("rotation_p95_deg", last)
    );
    assert!(rot[at].ends_with(&format!("iteration {last}")), "{rot:?}");
    assert_eq!(rot[verdict], "pass");
    // R-tra: a threshold of 0 on a median of noisy errors fails.
    let tra = of("R-tra");
    assert_eq!(
        tra[value].parse::<f64>().unwrap(),
        worst("translation_median_mm", 1)
    );
    assert_eq!(tra[verdict], "fail");
    // R-fix: only the scenario with a fixation moment has it, as run.json's fixation.
    let fix = of("R-fix");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(s).join("run.json")).unwrap())
            .unwrap();
    if s == "smoke_fixation" {
        let want = json["fixation"]["rotation_1d_rms_deg"].as_f64().unwrap();
        assert_eq!(fix[value].parse::<f64>().unwrap(), want);
        assert_eq!(fix[verdict], if want <= 5.0 { "pass" } else { "fail" });
    } else {
        assert_eq!((fix[value].as_str(), fix[verdict].as_str()), ("", "n/a"));
    }
    // R-fail: the failed share of run.json's trials.
    let failed = json["failed_trials"].as_array().unwrap().len() as f64;
    let total = json["trials"].as_f64().unwrap();
    assert_eq!(of("R-fail")[value].parse::<f64>().unwrap(), failed / total);
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with(&format!("requirements: {s}: FAIL")) && l.contains("R-tra")),
        "{stdout}"
    );
}

/// The verdicts of `cradle run --processes 2` and of `cradle merge` of two shards are those
/// of the run into `out`.
fn same_verdicts_from_processes_and_merge(d: &Path, ssd: &Path, req: &Path, out: &Path) {
    let two = d.join("two");
    let o = run(
        ssd,
        &smoke_csv(),
        &two,
        &["--requirements", req.to_str().unwrap(), "--processes", "2"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read(two.join("requirements.csv")).unwrap(),
        std::fs::read(out.join("requirements.csv")).unwrap()
    );
    let shards: Vec<PathBuf> = (1..=2).map(|k| d.join(format!("s{k}"))).collect();
    for (k, s) in shards.iter().enumerate() {
        let o = cradle_flags(
            &[
                "run",
                "--no-fmu-cache",
                "--threads",
                "1",
                "--shard",
                &format!("{}/2", k + 1),
            ],
            &[
                ("--system", ssd),
                ("--scenarios", &smoke_csv()),
                ("--out", s),
            ],
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        // A shard is not judged.
        assert!(!s.join("requirements.csv").exists());
    }
    let merged = d.join("merged");
    let o = Command::new(env!("CARGO_BIN_EXE_cradle"))
        .arg("merge")
        .args(&shards)
        .args(["--no-plots", "--requirements"])
        .arg(req)
        .arg("--out")
        .arg(&merged)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read(merged.join("requirements.csv")).unwrap(),
        std::fs::read(out.join("requirements.csv")).unwrap()
    );
}

#[test]
fn a_bad_requirements_table_is_one_line_and_nothing_runs() {
    let d = tempfile::tempdir().unwrap();
    let ssd = real_system(d.path());
    let req = d.path().join("req.csv");
    std::fs::write(
        &req,
        "id,text,quantity,statistic,iteration,threshold,source\nR1,x,speed_mm_s,p95,last,1,T\n",
    )
    .unwrap();
    let out = d.path().join("out");
    // A table with no requirements.csv beside it: --require has nothing to judge on.
    let alone = d.path().join("alone.csv");
    std::fs::copy(smoke_csv(), &alone).unwrap();
    for (table, extra) in [
        (smoke_csv(), vec!["--requirements", req.to_str().unwrap()]),
        (alone, vec!["--require"]),
        (
            smoke_csv(),
            vec!["--shard", "1/2", "--requirements", req.to_str().unwrap()],
        ),
    ] {
        let o = run(&ssd, &table, &out, &extra);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{extra:?}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(!out.exists(), "{extra:?} wrote {}", out.display());
    }
    let o = run(
        &ssd,
        &smoke_csv(),
        &out,
        &["--requirements", req.to_str().unwrap()],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("req.csv:2: column `quantity`: unknown quantity `speed_mm_s`"),
        "{err}"
    );
}

#[test]
fn the_thesis_table_is_judged_on_the_thesis_requirements() {
    // scenarios/requirements.csv (Table 3-1) beside scenarios/thesis.csv is the default: every
    // scenario gets the alignment verdicts, the fixation scenarios the fixation ones.
    let d = tempfile::tempdir().unwrap();
    let ssd = real_system(d.path());
    let table = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/thesis.csv");
    let out = d.path().join("out");
    let o = run(&ssd, &table, &out, &["--trials", "2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let verdicts = rows(&out.join("requirements.csv"));
    let h = &verdicts[0];
    let names: Vec<String> = rows(&table)[1..].iter().map(|r| r[0].clone()).collect();
    assert_eq!(verdicts.len(), 1 + names.len() * 4);
    for v in &verdicts[1..] {
        let (s, id, verdict) = (
            &v[column(h, "scenario")],
            &v[column(h, "requirement")],
            &v[column(h, "verdict")],
        );
        assert!(names.contains(s));
        let fixation = s.starts_with("fixation_");
        match id.as_str() {
            "A-rot" | "A-tra" => assert!(verdict == "pass" || verdict == "fail", "{v:?}"),
            "F-rot" | "F-tra" if fixation => {
                assert!(verdict == "pass" || verdict == "fail", "{v:?}")
            }
            "F-rot" | "F-tra" => assert_eq!(verdict, "n/a"),
            other => panic!("unknown requirement {other}"),
        }
        assert_eq!(
            v[column(h, "threshold")],
            match id.as_str() {
                "A-rot" => "1.1",
                "A-tra" => "1.9",
                "F-rot" => "0.3",
                _ => "0.6",
            }
        );
    }
}
