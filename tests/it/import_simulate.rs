//! `fmi_import::simulate` on the C test FMU, against references computed here:
//! the explicit-Euler recursion of the lag (tests/cfmu/lag.c),
//!     x_{n+1} = x_n + (t_{n+1} - t_n) (gain k u(t_n) - x_n) / tau,
//! with u(t_n) the input as FMPy 0.3.32 applies it before each doStep (right-hand value at a
//! discontinuity, linear interpolation between rows, discrete columns held), and the time
//! grid of FMPy's `simulateCS` (t = start + n h, extra points at input events when the FMU
//! can vary its step). One test also compares against FMPy itself (the workspace .venv,
//! `make venv`), and fails without it.

#[path = "import_support.rs"]
mod support;

use fmi_import::csvio::read_signals;
use fmi_import::simulate::{simulate, SimulateError, SimulationOptions, SimulationResult};
use fmi_import::Fmu;
use support::*;

fn run(
    fmu: &std::path::Path,
    csv: Option<&str>,
    stop: f64,
    h: f64,
    params: &[(&str, &str)],
) -> Result<SimulationResult, SimulateError> {
    let dir = tempfile::tempdir().unwrap();
    let input = csv.map(|c| read_signals(&write_csv(dir.path(), "in.csv", c)).unwrap());
    let fmu = Fmu::load(fmu).unwrap();
    let options = SimulationOptions {
        start_time: Some(0.0),
        stop_time: Some(stop),
        output_interval: Some(h),
        start_values: params
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect(),
        input,
        ..Default::default()
    };
    simulate(&fmu, &options)
}

/// Euler recursion over the given communication points, with `u(t)`, `k(t)` as applied at
/// the start of each step; returns x at every point.
fn euler(
    times: &[f64],
    x0: f64,
    tau: f64,
    u: impl Fn(f64) -> f64,
    k: impl Fn(f64) -> f64,
) -> Vec<f64> {
    let mut x = vec![x0];
    for w in times.windows(2) {
        let xn = *x.last().unwrap();
        x.push(xn + (w[1] - w[0]) * (k(w[0]) * u(w[0]) - xn) / tau);
    }
    x
}

fn assert_close(actual: &[f64], expected: &[f64], what: &str) {
    assert_eq!(
        actual.len(),
        expected.len(),
        "{what}: {actual:?} vs {expected:?}"
    );
    for (i, (a, e)) in actual.iter().zip(expected).enumerate() {
        assert!(
            (a - e).abs() <= 1e-12 * (1.0 + e.abs()),
            "{what}[{i}]: {a} vs {e}"
        );
    }
}

#[test]
fn grid_aligned_inputs_follow_the_euler_recursion() {
    let lag = lag_fmu();
    // u: ramp 0 -> 1 on [0, 1], a jump to 2 at t = 1 (repeated time), then held.
    // k: 1, switching to 2 at t = 0.5 (a discrete column is held between rows).
    let csv = "\"time\",\"u\",\"k\"\n0,0,1\n0.5,0.5,2\n1,1,2\n1,2,2\n1.5,2,2\n";
    let r = run(&lag.fmu, Some(csv), 1.5, 0.125, &[]).unwrap();
    assert_eq!(r.names, ["x", "steps", "positive"]); // Reals, then Integers, then Booleans
                                                     // 0.125 is exact in binary, so the grid n * 0.125 is exact: 13 rows, 0 .. 1.5.
    let times: Vec<f64> = (0..=12).map(|n| n as f64 * 0.125).collect();
    assert_eq!(r.times(), times);
    // Applied before the step from t: u = t below 1, the right-hand value 2 from t = 1 on;
    // k = 2 from t = 0.5 on (after_event: the row at t itself counts).
    let u = |t: f64| if t < 1.0 { t } else { 2.0 };
    let k = |t: f64| if t < 0.5 { 1.0 } else { 2.0 };
    assert_close(&r.column("x").unwrap(), &euler(&times, 0.0, 0.5, u, k), "x");
    let steps: Vec<f64> = (0..=12).map(|n| n as f64).collect();
    assert_eq!(r.column("steps").unwrap(), steps);
    // positive = x > 0: x stays 0 through the first step (u(0) = 0), then grows.
    let positive = r.column("positive").unwrap();
    assert_eq!(positive[..2], [0.0, 0.0]);
    assert!(positive[2..].iter().all(|&p| p == 1.0));
}

#[test]
fn an_off_grid_discontinuity_adds_a_communication_point() {
    let lag = lag_fmu();
    // u jumps from 1 to 3 at t = 0.3, between the grid points 0.25 and 0.375.
    let csv = "time,u\n0,1\n0.3,1\n0.3,3\n1,3\n";
    let r = run(&lag.fmu, Some(csv), 0.5, 0.125, &[]).unwrap();
    // canHandleVariableCommunicationStepSize = true: FMPy steps to the event, then resumes
    // the regular grid (the next regular point is start + (n+1) h, n not counting events).
    let times = [0.0, 0.125, 0.25, 0.3, 0.375, 0.5];
    assert_eq!(r.times(), times);
    let u = |t: f64| if t < 0.3 { 1.0 } else { 3.0 };
    assert_close(
        &r.column("x").unwrap(),
        &euler(&times, 0.0, 0.5, u, |_| 1.0),
        "x",
    );
}

#[test]
fn without_variable_steps_events_are_skipped_and_the_run_stops_on_the_grid() {
    let lag = lag_fmu();
    let xml = lag_xml().replacen(
        "canHandleVariableCommunicationStepSize=\"true\"",
        "canHandleVariableCommunicationStepSize=\"false\"",
        1,
    );
    let p = fmu_from(
        lag.dir.path(),
        "fixed.fmu",
        &lag_entries(&xml, Some(&lag.so), vec![]),
    );
    let csv = "time,u\n0,1\n0.3,1\n0.3,3\n1,3\n";
    // Stop at 0.3: the grid point 0.375 is past it and the step cannot be shortened, so the
    // last row is at 0.25 (FMPy `simulateCS`: break).
    let r = run(&p, Some(csv), 0.3, 0.125, &[]).unwrap();
    assert_eq!(r.times(), [0.0, 0.125, 0.25]);
    // With variable steps, the last step is shortened to end exactly at the stop time.
    let r = run(&lag.fmu, Some(csv), 0.3, 0.125, &[]).unwrap();
    assert_eq!(r.times(), [0.0, 0.125, 0.25, 0.3]);
}

#[test]
fn a_discontinuity_at_the_start_time_uses_the_first_row() {
    let lag = lag_fmu();
    // FMPy's interpolate() returns the first row whenever time <= t[0] (searchsorted gives
    // 0 before any event check), so u = 5, not 7, drives the first step.
    let csv = "time,u\n0,5\n0,7\n1,7\n";
    let r = run(&lag.fmu, Some(csv), 0.25, 0.125, &[]).unwrap();
    let x = r.column("x").unwrap();
    assert_eq!(x[1], 0.125 * 5.0 / 0.5);
    // From t = 0.125 on, u interpolates between (0, 7) and (1, 7): 7.
    assert_eq!(x[2], x[1] + 0.125 * (7.0 - x[1]) / 0.5);
}

#[test]
fn discrete_columns_truncate_and_tunable_parameters_are_held() {
    let lag = lag_fmu();
    // k = 2.7 is cast like NumPy's float -> c_int (toward zero): 2. gain is a tunable
    // parameter: FMPy treats it as discrete (held, not interpolated), 1 then 3 from t = 0.25.
    let csv = "time,u,k,gain\n0,1,2.7,1\n0.25,1,2.7,3\n1,1,2.7,3\n";
    let r = run(&lag.fmu, Some(csv), 0.5, 0.125, &[]).unwrap();
    let times = [0.0, 0.125, 0.25, 0.375, 0.5];
    let gk = |t: f64| 2.0 * if t < 0.25 { 1.0 } else { 3.0 };
    assert_close(
        &r.column("x").unwrap(),
        &euler(&times, 0.0, 0.5, |_| 1.0, gk),
        "x",
    );
}

#[test]
fn boolean_input_gates_the_integration() {
    let lag = lag_fmu();
    let csv = "time,u,enable\n0,1,1\n0.25,1,0\n0.5,1,1\n1,1,1\n";
    let r = run(&lag.fmu, Some(csv), 0.75, 0.125, &[]).unwrap();
    // enable is false for the steps starting at 0.25 and 0.375: steps stays at 2 there.
    assert_eq!(
        r.column("steps").unwrap(),
        [0.0, 1.0, 2.0, 2.0, 2.0, 3.0, 4.0]
    );
}

#[test]
fn start_values_are_applied_by_type_and_refused_clearly() {
    let lag = lag_fmu();
    let r = run(
        &lag.fmu,
        None,
        0.25,
        0.125,
        &[("tau", "0.25"), ("x0", "0.5"), ("k", "3")],
    )
    .unwrap();
    // No input file: u keeps its start value 0. x1 = 0.5 + 0.125 (0 - 0.5) / 0.25 = 0.25.
    assert_eq!(r.column("x").unwrap(), [0.5, 0.25, 0.125]);
    // A display unit converts: x0 = 250 mm is 0.25 m (cfmu: mm has factor 1000 to m).
    let r = run(&lag.fmu, None, 0.125, 0.125, &[("x0", "250 mm")]).unwrap();
    assert_eq!(r.column("x").unwrap()[0], 0.25);
    let e = run(&lag.fmu, None, 0.25, 0.125, &[("x0", "2 cm")])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("'cm'") && e.contains("'m'") && e.contains("(mm)"),
        "{e}"
    );
    let e = run(&lag.fmu, None, 0.25, 0.125, &[("enable", "maybe")])
        .unwrap_err()
        .to_string();
    assert!(e.contains("'enable'") && e.contains("'maybe'"), "{e}");
    let e = run(&lag.fmu, None, 0.25, 0.125, &[("nope", "1")])
        .unwrap_err()
        .to_string();
    assert!(e.contains("'nope'"), "{e}");
    let e = run(&lag.fmu, None, 0.25, 0.125, &[("x", "1")])
        .unwrap_err()
        .to_string();
    assert!(e.contains("could not be set: x"), "{e}");
}

#[test]
fn early_termination_records_the_last_successful_time() {
    // Built with LAG_TERMINATE_AT=1.0: the step from 1.0 returns fmi2Discard and
    // fmi2Terminated. FMPy then samples at fmi2LastSuccessfulTime (1.0) and stops, so 1.0
    // appears twice.
    let lag = lag_fmu_with(&["LAG_TERMINATE_AT=1.0"]);
    let r = run(&lag.fmu, None, 2.0, 0.25, &[]).unwrap();
    assert_eq!(r.times(), [0.0, 0.25, 0.5, 0.75, 1.0, 1.0]);
}

#[test]
fn a_discarded_step_is_reported_as_the_step_not_as_the_status_query() {
    // Built with LAG_DISCARD_AT=0.5, fmi2DoStep from 0.5 returns
    // fmi2Discard and fmi2GetBooleanStatus(fmi2Terminated) returns fmi2Discard (not
    // available). The error must name the step, its time and the FMU's message, not only
    // "fmi2GetBooleanStatus returned fmi2Discard".
    let lag = lag_fmu_with(&["LAG_DISCARD_AT=0.5"]);
    let e = run(&lag.fmu, None, 2.0, 0.25, &[]).unwrap_err().to_string();
    assert!(
        e.starts_with("fmi2DoStep returned fmi2Discard")
            && e.contains("step from t = 0.5 refused")
            && e.contains("in the step from t = 0.5")
            && !e.contains("GetBooleanStatus"),
        "{e}"
    );
}

#[test]
fn input_columns_that_are_not_inputs_are_named() {
    let lag = lag_fmu();
    let fmu = Fmu::load(&lag.fmu).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for (csv, needle) in [
        ("time,u,speed\n0,1,2\n", "'speed' is not a variable"),
        ("time,x\n0,1\n", "'x' is output"),
    ] {
        let input = Some(read_signals(&write_csv(dir.path(), "in.csv", csv)).unwrap());
        let e = simulate(
            &fmu,
            &SimulationOptions {
                input,
                ..Default::default()
            },
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains(needle), "{e}");
    }
}

#[test]
fn malformed_input_csv_names_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let e = read_signals(&write_csv(dir.path(), "a.csv", "time,u\n0,1\n0.5,abc\n")).unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("line 3") && m.contains("column 2 ('u')") && m.contains("'abc'"),
        "{m}"
    );
    let e = read_signals(&write_csv(
        dir.path(),
        "b.csv",
        "time,u\n0,1\n0.5,1\n0.4,1\n",
    ))
    .unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("line 4") && m.contains("0.4") && m.contains("must not decrease"),
        "{m}"
    );
    let e = read_signals(&write_csv(dir.path(), "c.csv", "time,u\n0,1,2\n")).unwrap_err();
    assert!(e.to_string().contains("line 2: 3 cells"), "{e}");
}

/// FMPy itself, from the project's venv; panics with a one-line reason without it.
fn fmpy() -> std::path::PathBuf {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap();
    let p = root.join(".venv/bin/fmpy");
    assert!(
        p.is_file(),
        "FMPy is missing: this test needs the workspace venv with FMPy 0.3.32 at {}: run `make venv`",
        p.display()
    );
    p
}

#[test]
fn output_is_byte_identical_to_fmpy_on_events_discrete_changes_and_tunables() {
    let fmpy = fmpy();
    let lag = lag_fmu();
    // Off-grid jump at 0.55, discrete changes of k/enable/gain, a jump at a grid point 0.3.
    let csv = "\"time\",\"u\",\"k\",\"enable\",\"gain\"\n0,0,1,1,1\n0.3,1,1,1,1\n0.3,2,1,1,1\n\
               0.55,2,2,1,1\n0.55,-1,2,1,2\n1.0,0.5,3,0,2\n1.25,0.5,3,1,2\n";
    let input = write_csv(lag.dir.path(), "in.csv", csv);
    let reference = lag.dir.path().join("fmpy.csv");
    let status = std::process::Command::new(&fmpy)
        .args(["simulate"])
        .arg(&lag.fmu)
        .args([
            "--stop-time",
            "1.7",
            "--output-interval",
            "0.1",
            "--input-file",
        ])
        .arg(&input)
        .arg("--output-file")
        .arg(&reference)
        .status()
        .unwrap();
    assert!(status.success());
    let ours = run(&lag.fmu, Some(csv), 1.7, 0.1, &[]).unwrap();
    let mut buf = Vec::new();
    fmi_import::csvio::write_result(&mut buf, &ours).unwrap();
    let ours = String::from_utf8(buf).unwrap();
    let theirs = std::fs::read_to_string(&reference).unwrap();
    // Same grid, same interpolation, same Euler steps, same number spelling: the files are
    // byte-for-byte equal.
    assert_eq!(ours, theirs, "ours:\n{ours}\nFMPy:\n{theirs}");
}
