//! `cradle actuator ...` end to end: the commands run, write PNGs of the expected size
//! atomically, and print Table 5-4 / Table 5-7 beside the thesis' values.
//!
//! The physical model's tables take ~2 minutes each to generate in a debug build and seconds in
//! release, so the debug run uses the coarse grid and few points; the default (full-grid)
//! paths run in release builds (`make test` runs `cargo test --workspace --release`).

use std::path::Path;
use std::process::{Command, Output};

use membrane::design::{self, NeckDimensions};

fn cradle(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cradle"))
        .args(args)
        .output()
        .unwrap()
}

fn stdout(o: &Output) -> String {
    assert!(
        o.status.success(),
        "exit {:?}\nstderr: {}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout.clone()).unwrap()
}

/// PNG signature and the IHDR size (big-endian width and height at bytes 16..24).
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        b.len() > 10_000,
        "{}: only {} bytes",
        path.display(),
        b.len()
    );
    assert_eq!(
        &b[..8],
        b"\x89PNG\r\n\x1a\n",
        "{}: not a PNG",
        path.display()
    );
    assert_eq!(&b[12..16], b"IHDR");
    let w = u32::from_be_bytes(b[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(b[20..24].try_into().unwrap());
    (w, h)
}

const FIGURES: [&str; 3] = [
    "fig5-9_inflation.png",
    "fig5-7_stiffness.png",
    "fig5-14_estimation.png",
];

/// Runs `plots` into a fresh directory and checks the three PNGs and that no temporary file is
/// left behind (they are written to a temporary file, then renamed).
fn check_plots(extra: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("figures");
    let mut args = vec!["actuator", "plots", "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    let text = stdout(&cradle(&args));
    for f in FIGURES {
        let p = out.join(f);
        assert!(
            text.contains(p.to_str().unwrap()),
            "path not printed: {text}"
        );
        // 1000 x 700: the size the figures are drawn at (SIZE in the studies crate's actuator/plot.rs).
        assert_eq!(png_size(&p), (1000, 700), "{f}");
    }
    let names: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(names.len(), 3, "unexpected files: {names:?}");
}

#[test]
fn help_texts_exist() {
    for (args, needle) in [
        (&["actuator", "--help"][..], "optimise"),
        (&["actuator", "plots", "--help"][..], "Fig. 5-9"),
        (&["actuator", "stiffness", "--help"][..], "Table 5-4"),
        (&["actuator", "optimise", "--help"][..], "Eq. 5-32"),
    ] {
        let text = stdout(&cradle(args));
        assert!(text.contains(needle), "{args:?}: no '{needle}' in\n{text}");
        assert!(text.contains("Usage: cradle actuator"), "{args:?}");
    }
}

/// The computed column of a Table 5-4 row as printed.
fn printed_row(text: &str, mode: &str) -> (f64, f64) {
    let line = text
        .lines()
        .find(|l| l.starts_with(mode))
        .unwrap_or_else(|| panic!("no row '{mode}' in\n{text}"));
    let nums: Vec<f64> = line[mode.len()..]
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    // moment, computed, thesis, diff, diff %
    assert_eq!(nums.len(), 5, "{line}");
    (nums[1], nums[2])
}

#[test]
fn stiffness_prints_table_5_4_beside_the_thesis() {
    let text = stdout(&cradle(&["actuator", "stiffness"]));
    let lib = design::minimum_stiffness(&NeckDimensions::default(), 0.6e-3, 0.3f64.to_radians());
    // Each printed value is the library's (printed to 0.01 kN/m) beside the thesis' Table 5-4.
    for (i, (mode, thesis)) in [
        ("extension", 11.4),
        ("lateral bending", 1.5),
        ("axial rotation", 5.9),
    ]
    .into_iter()
    .enumerate()
    {
        let (computed, printed_thesis) = printed_row(&text, mode);
        assert!(
            (computed - lib[i] * 1e-3).abs() <= 0.005,
            "{mode}: {computed}"
        );
        assert_eq!(printed_thesis, thesis, "{mode}");
    }
    // Table 5-4: axial rotation 5.9 kN/m, reproduced to 0.1 kN/m.
    let (axial, _) = printed_row(&text, "axial rotation");
    assert!((axial - 5.9).abs() <= 0.1, "axial {axial}");
}

#[test]
fn plots_on_the_coarse_grid() {
    check_plots(&["--grid", "coarse", "--n-u", "21", "--n-gap", "5"]);
}

#[test]
fn plots_into_a_file_fail_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("not-a-dir");
    std::fs::write(&file, "x").unwrap();
    let o = cradle(&["actuator", "plots", "--out", file.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    let last = err.lines().last().unwrap_or("");
    assert!(
        last.starts_with("error: ") && last.contains("not-a-dir"),
        "{err}"
    );
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "needs --release: full tables take minutes in debug (make test runs it)"
)]
fn plots_on_the_full_grid() {
    check_plots(&[]);
}

/// A number after `key` in `text`.
fn number_after(text: &str, key: &str) -> f64 {
    let i = text
        .find(key)
        .unwrap_or_else(|| panic!("no '{key}' in\n{text}"))
        + key.len();
    text[i..]
        .split_whitespace()
        .next()
        .unwrap()
        .trim_end_matches(',')
        .parse()
        .unwrap()
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "needs --release: full tables take minutes in debug (make test runs it)"
)]
fn optimise_prints_table_5_7() {
    let o = cradle(&["actuator", "optimise", "--h0", "0.23,0.25"]);
    let text = stdout(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("[1/2] h0 0.230 mm") && err.contains("[2/2] h0 0.250 mm"),
        "{err}"
    );
    for p in ["h0", "R_side", "R_back", "V_side", "V_back"] {
        assert!(
            text.lines().any(|l| l.starts_with(p)),
            "no row {p}:\n{text}"
        );
    }
    // The Table 5-7 design (h0 0.23 mm) meets the constraints in this model (membrane acceptance
    // test stiffness_at_preload_meets_table_5_4), so the smallest feasible radii at 0.23 mm are no
    // larger and the optimum's objective (Eq. 5-32) can be no worse than the thesis' point.
    let computed = number_after(&text, "objective (Eq. 5-32): computed");
    let thesis = number_after(&text, "at the Table 5-7 values");
    // Eq. (5-32) at Table 5-7: (0.23/0.25 - 1)^2 + 1e-2 ((39.3/20)^2 + (58.4/20)^2) = 0.13028.
    assert!((thesis - 0.13028).abs() < 1e-5, "{thesis}");
    assert!(computed <= thesis, "{computed} > {thesis}");
    // The constraints hold at the optimum: lowest stiffness >= k_min (Table 5-4).
    let ks = number_after(&text, "over 5-15 mm: side");
    let kb = number_after(&text, "(>= 5.9), back");
    assert!(ks >= 5.9 - 0.005 && kb >= 11.4 - 0.005, "{ks} {kb}");
}
