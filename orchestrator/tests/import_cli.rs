//! The `cradle` binary (`inspect`, `simulate`) on the C test FMU of tests/cfmu. These live in
//! the cradle package because only its own tests get `CARGO_BIN_EXE_cradle`; the FMU builder
//! is shared with tests/it via `#[path]`.

#[path = "../../tests/it/import_support.rs"]
mod support;

use std::path::Path;
use std::process::{Command, Output};

use support::*;

fn cradle(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cradle"))
        .args(args)
        .output()
        .unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Runs a simulate that must fail: non-zero exit, exactly one line on stderr containing
/// every `needle`, and no output file (nor a leftover temporary) in the directory.
fn assert_fails(fmu: &Path, input: Option<&Path>, needles: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.csv");
    let mut args = vec![
        "simulate",
        s(fmu),
        "--stop-time",
        "1",
        "--step",
        "0.1",
        "--output",
        s(&out),
    ];
    if let Some(i) = input {
        args.extend(["--input", s(i)]);
    }
    let o = cradle(&args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "should fail: {stderr}");
    assert_eq!(
        stderr.lines().count(),
        1,
        "one line on stderr, got:\n{stderr}"
    );
    for n in needles {
        assert!(stderr.contains(n), "missing '{n}' in: {stderr}");
    }
    assert!(!out.exists(), "no output file after a failure");
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "no temporary left behind"
    );
}

#[test]
fn help_explains_the_commands_with_examples() {
    let o = cradle(&["--help"]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    assert!(
        text.contains("inspect") && text.contains("simulate") && text.contains("Examples:"),
        "{text}"
    );
    let o = cradle(&["simulate", "--help"]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("--input") && text.contains("--stop-time") && text.contains("--step"),
        "{text}"
    );
    assert!(
        text.contains("Example:") && text.contains("repeated time is a discontinuity"),
        "{text}"
    );
    let o = cradle(&["inspect", "--help"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("Example:"));
}

#[test]
fn inspect_prints_model_info_and_the_variable_table() {
    let lag = lag_fmu();
    let o = cradle(&["inspect", s(&lag.fmu)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    for needle in [
        "Model Info",
        "  FMI Version        2.0",
        "  FMI Type           Co-Simulation",
        "  Model Name         Lag",
        "  Platforms          linux64",
        "  Variables          10",
        "Default Experiment",
        "  Stop Time          2",
        "Causality",
        "Start Value",
        // The capabilities, as tests/cfmu/modelDescription.xml declares them.
        "Co-Simulation Capabilities",
        "  canHandleVariableCommunicationStepSize   yes",
        "  canGetAndSetFMUstate                     yes",
        "  canBeInstantiatedOnlyOncePerProcess      no",
        "  needsExecutionTool                       no",
        "  maxOutputDerivativeOrder                 0",
    ] {
        assert!(text.contains(needle), "missing '{needle}' in:\n{text}");
    }
    let x0 = text
        .lines()
        .find(|l| l.trim_start().starts_with("x0 "))
        .unwrap();
    assert!(
        x0.contains("parameter")
            && x0.contains("Real")
            && x0.contains(" m ")
            && x0.contains("0 mm"),
        "{x0}"
    );
    let k = text
        .lines()
        .find(|l| l.trim_start().starts_with("k "))
        .unwrap();
    assert!(
        k.contains("input") && k.contains("Integer") && k.contains("integer gain"),
        "{k}"
    );
}

#[test]
fn simulate_writes_fmpy_style_csv_matching_the_euler_recursion() {
    let lag = lag_fmu();
    let input = write_csv(lag.dir.path(), "in.csv", "time,u\n0,0\n1,1\n");
    let out = lag.dir.path().join("out.csv");
    let o = cradle(&[
        "simulate",
        s(&lag.fmu),
        "--input",
        s(&input),
        "--stop-time",
        "1",
        "--step",
        "0.125",
        "--output",
        s(&out),
        "--param",
        "tau=0.25",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "\"time\",\"x\",\"steps\",\"positive\""
    );
    // x_{n+1} = x_n + h (u(t_n) - x_n) / tau with u(t) = t, h = 0.125, tau = 0.25.
    let (h, tau) = (0.125, 0.25);
    let mut x = 0.0f64;
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 9);
    for (n, row) in rows.iter().enumerate() {
        let cells: Vec<&str> = row.split(',').collect();
        let t = n as f64 * h;
        assert_eq!(cells[0].parse::<f64>().unwrap(), t);
        let xv = cells[1].parse::<f64>().unwrap();
        assert!((xv - x).abs() <= 1e-12, "row {n}: {xv} vs {x}");
        assert_eq!(cells[2], n.to_string());
        assert_eq!(cells[3], if x > 0.0 { "True" } else { "False" });
        x += h * (t - x) / tau;
    }
}

#[test]
fn an_input_column_that_is_no_variable_is_named() {
    let lag = lag_fmu();
    let input = write_csv(lag.dir.path(), "in.csv", "time,u,speed\n0,1,2\n");
    assert_fails(
        &lag.fmu,
        Some(&input),
        &["'speed' is not a variable", "lag.fmu"],
    );
}

#[test]
fn a_non_numeric_cell_is_named_by_line_and_column() {
    let lag = lag_fmu();
    let input = write_csv(lag.dir.path(), "in.csv", "time,u\n0,1\n0.5,abc\n");
    assert_fails(
        &lag.fmu,
        Some(&input),
        &["in.csv", "line 3", "column 2 ('u')", "'abc'"],
    );
}

#[test]
fn decreasing_time_is_named_by_line() {
    let lag = lag_fmu();
    let input = write_csv(lag.dir.path(), "in.csv", "time,u\n0,1\n0.5,1\n0.25,1\n");
    assert_fails(
        &lag.fmu,
        Some(&input),
        &["in.csv", "line 4", "must not decrease"],
    );
}

#[test]
fn a_file_that_is_not_a_zip_fails_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("junk.fmu");
    std::fs::write(&p, "junk").unwrap();
    assert_fails(
        &p,
        None,
        &["cannot load FMU", "junk.fmu", "not a valid zip archive"],
    );
}

#[test]
fn malformed_xml_fails_with_line_and_column() {
    let lag = lag_fmu();
    let xml = lag_xml();
    let line = xml
        .lines()
        .position(|l| l.contains("<ModelVariables>"))
        .unwrap()
        + 1;
    let broken = xml.replacen("<ModelVariables>", "<ModelVariables <>", 1);
    let p = fmu_from(
        lag.dir.path(),
        "bad.fmu",
        &lag_entries(&broken, Some(&lag.so), vec![]),
    );
    assert_fails(&p, None, &["bad.fmu", &format!("line {line}, column")]);
}

#[test]
fn a_guid_mismatch_fails_with_the_fmus_message() {
    let lag = lag_fmu();
    let xml = lag_xml().replacen(LAG_GUID, "{00000000-0000-0000-0000-000000000000}", 1);
    let p = fmu_from(
        lag.dir.path(),
        "guid.fmu",
        &lag_entries(&xml, Some(&lag.so), vec![]),
    );
    assert_fails(
        &p,
        None,
        &["fmi2Instantiate returned NULL", "GUID mismatch"],
    );
}

#[test]
fn a_missing_binary_fails_naming_the_path() {
    let lag = lag_fmu();
    let p = fmu_from(
        lag.dir.path(),
        "nobin.fmu",
        &lag_entries(&lag_xml(), None, vec![]),
    );
    assert_fails(&p, None, &["binaries/linux64/lag.so"]);
}
