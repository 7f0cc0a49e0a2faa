//! A sixth FMU that nobody here wrote, added by editing only the `.ssd`: `tests/cfmu/monitor.c`,
//! a C monitor that appends the skull pose it is given to a file at each step. The test writes
//! scenarios/system.ssd plus the monitor's component (its `log` file an ssv:String binding),
//! its six connections from the anatomy and its step in the sequence annotation
//! (`org.cradle.sequence`, after the X-ray), runs `cradle run`, and checks that the monitor saw
//! in each iteration the skull pose trials.csv reports, and that every result equals that of
//! the same table on the system without it. Needs the real FMUs (`make fmus`).

mod master_support;

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use master_support::{data_rows, real_system, run_cradle};

const AXES: [&str; 6] = ["rx", "ry", "rz", "tx", "ty", "tz"];

/// Compiles and zips the monitor into `dir/Monitor.fmu`.
fn monitor_fmu(dir: &Path) -> PathBuf {
    let cfmu = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/cfmu");
    let so = dir.join("monitor.so");
    let status = Command::new("cc")
        .args(["-shared", "-fPIC", "-O1", "-Wall", "-Werror", "-o"])
        .arg(&so)
        .arg(cfmu.join("monitor.c"))
        .arg("-lm")
        .status()
        .expect("the system C compiler `cc` is needed for this test");
    assert!(status.success(), "cc failed on tests/cfmu/monitor.c");
    let fmu = dir.join("Monitor.fmu");
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&fmu).unwrap());
    let opts = zip::write::SimpleFileOptions::default();
    zip.start_file("modelDescription.xml", opts).unwrap();
    zip.write_all(&std::fs::read(cfmu.join("monitor.xml")).unwrap())
        .unwrap();
    zip.start_file("binaries/linux64/monitor.so", opts).unwrap();
    zip.write_all(&std::fs::read(&so).unwrap()).unwrap();
    zip.finish().unwrap();
    fmu
}

/// `system` (scenarios/system.ssd) with the monitor added: its component, its connections and
/// its step, `step` (the annotation's line for it).
fn with_monitor(system: &str, fmu: &Path, log: &Path, step: &str) -> String {
    let connectors: String = AXES
        .iter()
        .map(|a| {
            let unit = if a.starts_with('r') { "rad" } else { "m" };
            format!(
                "          <ssd:Connector name=\"skull_{a}\" kind=\"input\"><ssc:Real unit=\"{unit}\"/></ssd:Connector>\n"
            )
        })
        .collect();
    let component = format!(
        r#"      <ssd:Component name="monitor" type="application/x-fmu-sharedlibrary" source="{}">
        <ssd:Connectors>
{connectors}        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="monitor">
                <ssv:Parameters>
                  <ssv:Parameter name="log"><ssv:String value="{}"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>"#,
        fmu.display(),
        log.display()
    );
    let connections: String = AXES
        .iter()
        .map(|a| {
            format!(
                "      <ssd:Connection startElement=\"anatomy\" startConnector=\"skull_{a}\" endElement=\"monitor\" endConnector=\"skull_{a}\"/>\n"
            )
        })
        .collect();
    let controller = r#"          <seq:Step component="controller" role="controller"/>"#;
    let edits = [
        ("    </ssd:Elements>", component),
        (
            "    </ssd:Connections>",
            format!("{connections}    </ssd:Connections>"),
        ),
        (controller, format!("          {step}\n{controller}")),
    ];
    let mut text = system.to_string();
    for (at, new) in edits {
        assert_eq!(text.matches(at).count(), 1, "system.ssd has one `{at}`");
        text = text.replace(at, &new);
    }
    text
}

#[test]
fn a_monitor_added_in_the_ssd_sees_the_skull_pose_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let plain = real_system(dir.path());
    let system = std::fs::read_to_string(&plain).unwrap();
    let fmu = monitor_fmu(dir.path());
    let log = dir.path().join("monitor.log");
    let ssd = dir.path().join("monitored.ssd");
    let step = r#"<seq:Step component="monitor"/>"#;
    std::fs::write(&ssd, with_monitor(&system, &fmu, &log, step)).unwrap();
    // Two trials of three iterations, on one worker (the log is in trial order).
    let table = "name,seed,trials,iterations,rois\nmonitored,11,2,3,body+skull\n";
    let sc = dir.path().join("scenarios.csv");
    std::fs::write(&sc, table).unwrap();
    let (with, without) = (dir.path().join("with"), dir.path().join("without"));
    for (system, out) in [(&ssd, &with), (&plain, &without)] {
        let r = run_cradle(system, &sc, out, 1);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    }
    // Nothing moved: every result file's data rows are those of the run without the monitor.
    for f in ["trials.csv", "summary.csv"] {
        let (a, b) = (
            data_rows(&with.join("monitored").join(f)),
            data_rows(&without.join("monitored").join(f)),
        );
        assert!(a.len() > 1, "{f} has data");
        assert!(a == b, "{f}: the monitor changed the results");
    }
    // What the monitor saw, one line per step: t and the absolute skull pose (rad, m).
    let seen: Vec<Vec<f64>> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(|l| l.split(' ').map(|x| x.parse().unwrap()).collect())
        .collect();
    // trials.csv's skull rows: the pose minus the reference of run.json, in deg and mm.
    let run_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(with.join("monitored/run.json")).unwrap())
            .unwrap();
    let reference: Vec<f64> = run_json["reference_poses"]["skull"]
        .as_array()
        .expect("run.json has the skull's reference pose")
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let rows = data_rows(&with.join("monitored/trials.csv"));
    let header: Vec<&str> = rows[0].split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (roi, iteration) = (col("roi"), col("iteration"));
    let truth: Vec<usize> = AXES
        .iter()
        .enumerate()
        .map(|(i, a)| col(&format!("true_{a}_{}", if i < 3 { "deg" } else { "mm" })))
        .collect();
    let skull: Vec<Vec<&str>> = rows[1..]
        .iter()
        .map(|r| r.split(',').collect::<Vec<_>>())
        .filter(|r| r[roi] == "skull")
        .collect();
    assert_eq!(skull.len(), 6, "two trials of three iterations");
    assert_eq!(seen.len(), skull.len(), "one monitor line per iteration");
    for (row, line) in skull.iter().zip(&seen) {
        let k: f64 = row[iteration].parse().unwrap();
        assert_eq!(
            line[0], k,
            "the monitor steps at the plant's clock, t = k h"
        );
        for a in 0..6 {
            let display = if a < 3 {
                line[1 + a].to_degrees()
            } else {
                line[1 + a] * 1e3
            };
            let reported: f64 = row[truth[a]].parse().unwrap();
            assert!(
                (display - reference[a] - reported).abs() <= 1e-9,
                "iteration {k} axis {}: the monitor saw {display} - {} , trials.csv says {reported}",
                AXES[a],
                reference[a]
            );
        }
    }
}

#[test]
fn a_bad_step_is_a_one_line_error_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let system = std::fs::read_to_string(real_system(dir.path())).unwrap();
    let fmu = monitor_fmu(dir.path());
    let log = dir.path().join("monitor.log");
    let sc = dir.path().join("scenarios.csv");
    std::fs::write(&sc, "name,seed,trials,iterations\nx,1,1,1\n").unwrap();
    let cases = [
        (
            r#"<seq:Step component="monitr"/>"#,
            "attribute `component`: the system has no component `monitr`",
        ),
        (
            r#"<seq:Step component="monitor" role="imager"/>"#,
            "attribute `role`: `imager` is `xray`'s already",
        ),
        (
            r#"<seq:Step component="monitor" role="logger"/>"#,
            "attribute `role`: unknown role `logger`",
        ),
    ];
    for (step, expected) in cases {
        let ssd = dir.path().join("bad.ssd");
        let text = with_monitor(&system, &fmu, &log, step);
        let line = text.lines().position(|l| l.contains(step)).unwrap() + 1;
        std::fs::write(&ssd, text).unwrap();
        let out = dir.path().join("out");
        let r = run_cradle(&ssd, &sc, &out, 1);
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{step} was accepted");
        let at = format!("bad.ssd:{line}:");
        let msg = stderr
            .lines()
            .find(|l| l.contains(expected))
            .unwrap_or_else(|| panic!("no `{expected}` in: {stderr}"));
        assert!(msg.contains(&at) && msg.contains("<seq:Step>"), "{msg}");
        assert!(!out.exists(), "{step}: the run wrote {}", out.display());
    }
    // Without a step, the monitor would never run: refused too.
    let ssd = dir.path().join("bad.ssd");
    let text = with_monitor(&system, &fmu, &log, "");
    std::fs::write(&ssd, text).unwrap();
    let r = run_cradle(&ssd, &sc, &dir.path().join("out"), 1);
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success() && stderr.contains("component `monitor` has no step in the sequence"),
        "{stderr}"
    );
}
