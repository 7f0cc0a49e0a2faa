//! `<out>/index.html`: one page per run with every scenario's summary
//! table, plots, requirement verdicts, failed trials with their causes and provenance; opened
//! in headless Chromium (Debian's `chromium`, which `make deps` installs) it loads every image
//! with no console message, and its screenshot is not blank.

mod master_support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use master_support::*;

fn run(ssd: &Path, table: &Path, out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cradle"))
        .args(["run", "--no-fmu-cache", "--threads", "2"])
        .args(extra)
        .arg("--system")
        .arg(ssd)
        .arg("--scenarios")
        .arg(table)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn scenarios_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios")
}

/// The `src` of every `<img>` of a page.
fn images(page: &str) -> Vec<String> {
    page.split("<img src=\"")
        .skip(1)
        .map(|rest| rest.split('"').next().unwrap().to_string())
        .collect()
}

/// The page and what it links, in bytes.
fn weight(out: &Path, page: &str) -> u64 {
    page.len() as u64
        + images(page)
            .iter()
            .map(|i| std::fs::metadata(out.join(i)).unwrap().len())
            .sum::<u64>()
}

#[test]
fn the_page_shows_every_scenario_its_plots_verdicts_failures_and_provenance() {
    let d = tempfile::tempdir().unwrap();
    let ssd = real_system(d.path());
    let out = d.path().join("out");
    let o = run(&ssd, &scenarios_dir().join("smoke.csv"), &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let page = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(page.contains(&format!("cradle {}", env!("CARGO_PKG_VERSION"))));
    for s in [
        "smoke_fc_ob",
        "smoke_nofc_noob",
        "smoke_fixation",
        "smoke_fractions",
    ] {
        assert!(page.contains(&format!("<section id=\"{s}\">")), "{s}");
        // Its three plots, by a path that exists.
        for fig in [
            "fig7-3_boxplots.png",
            "fig7-4_exceedance.png",
            "fig7-8_clamping_force.png",
        ] {
            assert!(
                page.contains(&format!("<img src=\"{s}/{fig}\"")),
                "{s} {fig}"
            );
        }
        // Every FMU's SHA-256 and GUID as its run.json has them.
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join(s).join("run.json")).unwrap())
                .unwrap();
        for f in json["fmus"].as_array().unwrap() {
            assert!(page.contains(f["sha256"].as_str().unwrap()));
            assert!(page.contains(f["guid"].as_str().unwrap()));
        }
    }
    for i in images(&page) {
        assert!(out.join(&i).is_file(), "{i}");
    }
    // The verdicts of scenarios/requirements.csv, beside the table.
    assert!(page.contains("<td class=\"l\">A-rot</td>"));
    assert!(page.contains("Fixation test (Table 7-4): axial_rotation 0.43 N m"));

    // Failed trials with their causes (one try per loop step: every trial fails; the stand-in
    // system), and the page is written although the run exits with status 1.
    let standin = standin_system(d.path());
    let table = write_scenarios(
        d.path(),
        "name,seed,trials,iterations,rois\nsa,1,3,2,body+skull\n",
    );
    let bad = d.path().join("bad");
    let o = run(
        &standin,
        &table,
        &bad,
        &["--loop-max-iterations", "1", "--no-plots"],
    );
    assert_eq!(o.status.code(), Some(1));
    let page = std::fs::read_to_string(bad.join("index.html")).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(bad.join("sa/run.json")).unwrap()).unwrap();
    let failed = json["failed_trials"].as_array().unwrap();
    assert_eq!(failed.len(), 3);
    assert!(page.contains("<h3>Failed trials (3)</h3>"));
    let reason = failed[0]["reason"].as_str().unwrap();
    let escaped = reason
        .replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;");
    assert!(
        page.contains(&format!("<li>trial 0: {escaped}</li>")),
        "{reason}"
    );
    assert!(images(&page).is_empty(), "--no-plots: no image");
}

#[test]
fn the_thesis_page_with_its_images_stays_under_5_mb() {
    let d = tempfile::tempdir().unwrap();
    let ssd = real_system(d.path());
    let out = d.path().join("out");
    let o = run(
        &ssd,
        &scenarios_dir().join("thesis.csv"),
        &out,
        &["--trials", "3"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let page = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert_eq!(images(&page).len(), 14 * 3);
    let bytes = weight(&out, &page);
    assert!(bytes < 5_000_000, "{bytes} bytes");
}

fn chromium() -> PathBuf {
    ["chromium", "chromium-browser"]
        .iter()
        .find_map(|n| master::slurm::find_on_path(n))
        .expect("headless Chromium is needed for this test and is missing: `make deps` installs Debian's chromium")
}

#[test]
fn headless_chromium_loads_every_image_with_no_console_message() {
    let d = tempfile::tempdir().unwrap();
    let ssd = real_system(d.path());
    let out = d.path().join("out");
    let o = run(
        &ssd,
        &scenarios_dir().join("smoke.csv"),
        &out,
        &["--only", "smoke_fc_ob,smoke_fixation"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let page = out.join("index.html");
    let url = format!("file://{}", page.display());
    let browser = chromium();
    let headless = |extra: &[&str]| {
        Command::new(&browser)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                "--enable-logging=stderr",
                "--v=0",
                "--virtual-time-budget=10000",
            ])
            .args(extra)
            .arg(&url)
            .env("HOME", d.path())
            .output()
            .unwrap()
    };
    // The page's own check, after load: every image complete with a width.
    let o = headless(&["--dump-dom"]);
    let dom = String::from_utf8_lossy(&o.stdout);
    let n = images(&std::fs::read_to_string(&page).unwrap()).len();
    assert_eq!(n, 6);
    assert!(
        dom.contains(&format!("data-images=\"ok {n}\"")),
        "{}",
        dom.lines()
            .find(|l| l.contains("data-images"))
            .unwrap_or("no body")
    );
    let log = String::from_utf8_lossy(&o.stderr);
    let console: Vec<&str> = log.lines().filter(|l| l.contains(":CONSOLE")).collect();
    assert!(console.is_empty(), "{console:?}");
    // A screenshot that is not blank: more than 2 % of its pixels are not white.
    let shot = d.path().join("shot.png");
    let o = headless(&[
        "--window-size=1280,1600",
        &format!("--screenshot={}", shot.display()),
    ]);
    assert!(shot.is_file(), "{}", String::from_utf8_lossy(&o.stderr));
    let decoder = png::Decoder::new(std::fs::File::open(&shot).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (1280, 1600));
    let channels = info.color_type.samples();
    let pixels = &buf[..info.buffer_size()];
    let ink = pixels
        .chunks_exact(channels)
        .filter(|p| p[..3].iter().any(|&c| c < 200))
        .count();
    let share = ink as f64 / (info.width * info.height) as f64;
    assert!(share > 0.02, "{:.4} of the screenshot is not white", share);
}
