//! The crate's example runs the C test FMU of `tests/cfmu/` (a first-order lag written in C,
//! compiled here with the system `cc`) and prints what the lag's explicit Euler step gives.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The example binary, which `cargo test` builds beside this test's binary.
fn example() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let path = dir.join("examples").join("run_fmu");
    assert!(
        path.is_file(),
        "{} missing: `cargo test -p fmi-import` builds it",
        path.display()
    );
    path
}

/// `tests/cfmu/lag.c` and its modelDescription.xml, zipped into `dir/lag.fmu`.
fn lag_fmu(dir: &Path) -> PathBuf {
    let cfmu = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/cfmu");
    let so = dir.join("lag.so");
    let status = Command::new("cc")
        .args(["-shared", "-fPIC", "-O1", "-o"])
        .arg(&so)
        .arg(cfmu.join("lag.c"))
        .status()
        .expect("the system C compiler `cc` is needed for this test");
    assert!(status.success(), "cc failed on tests/cfmu/lag.c");
    let path = dir.join("lag.fmu");
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    let opts = zip::write::SimpleFileOptions::default();
    zip.start_file("modelDescription.xml", opts).unwrap();
    zip.write_all(&std::fs::read(cfmu.join("modelDescription.xml")).unwrap())
        .unwrap();
    zip.start_file("binaries/linux64/lag.so", opts).unwrap();
    zip.write_all(&std::fs::read(&so).unwrap()).unwrap();
    zip.finish().unwrap();
    path
}

#[test]
fn the_example_runs_the_c_lag_fmu() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = lag_fmu(dir.path());
    let out = Command::new(example())
        .arg(&fmu)
        .args([
            "--stop", "1", "--step", "0.25", "--set", "u=0.5", "--set", "k=2", "--set", "tau=0.5",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("time,x"));
    // lag.c's step: x += h (gain k u - x) / tau, from x0 = 0 (an independent evaluation here).
    let (h, target, tau) = (0.25, 1.0 * 2.0 * 0.5, 0.5);
    let mut x = 0.0_f64;
    for k in 0..=4 {
        let cells: Vec<f64> = lines
            .next()
            .unwrap()
            .split(',')
            .map(|c| c.parse().unwrap())
            .collect();
        assert_eq!(cells, [k as f64 * h, x], "row {k}");
        x += h * (target - x) / tau;
    }
    assert_eq!(lines.next(), None);
}

#[test]
fn the_example_names_an_unknown_variable() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = lag_fmu(dir.path());
    let out = Command::new(example())
        .arg(&fmu)
        .args(["--set", "nope=1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("no variable `nope`"), "{err}");
}
