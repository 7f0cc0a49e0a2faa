//! SSP archives: `cradle ssp export` writes the system, its FMUs and a
//! parameter set per scenario row into one `.ssp`; `cradle run --system X.ssp` on it gives the
//! results of the `.ssd` it was made from (every data row; the `#` provenance lines name the
//! archive's files), with the same FMU SHA-256 in run.json; bad archives and bad exports are
//! one line, nothing written. (FMPy validates the archive: tests/fmpy/test_ssp.py.)

mod master_support;

use std::io::Write as _;
use std::path::Path;
use std::process::Output;

use master_support::*;

fn run(system: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["run", "--no-fmu-cache", "--no-plots", "--threads", "2"];
    args.extend(extra);
    cradle_flags(
        &args,
        &[
            ("--system", system),
            ("--scenarios", &smoke_csv()),
            ("--out", out),
        ],
    )
}

/// A CSV file's rows without its `#` provenance lines.
fn data_rows(p: &Path) -> String {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| format!("{l}\n"))
        .collect()
}

fn one_line_error(o: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "accepted, expected `{needle}`");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains(needle), "expected `{needle}` in: {err}");
}

#[test]
fn a_run_on_the_exported_archive_is_the_run_on_its_system() {
    let d = tempfile::tempdir().unwrap();
    let ssd = real_system(d.path());
    let ssp = d.path().join("cradle.ssp");
    let o = cradle_flags(
        &[
            "ssp",
            "export",
            "--only",
            "smoke_fc_ob,smoke_fixation,smoke_fractions",
        ],
        &[
            ("--system", &ssd),
            ("--scenarios", &smoke_csv()),
            ("--out", &ssp),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut zip = zip::ZipArchive::new(std::fs::File::open(&ssp).unwrap()).unwrap();
    let mut names: Vec<String> = zip.file_names().map(str::to_string).collect();
    names.sort();
    assert_eq!(
        names,
        [
            "SystemStructure.ssd",
            "resources/Anatomy.fmu",
            "resources/Controller.fmu",
            "resources/Couch.fmu",
            "resources/Membrane.fmu",
            "resources/XRay.fmu",
            "resources/smoke_fc_ob.ssv",
            "resources/smoke_fixation.ssv",
            "resources/smoke_fractions.ssv",
        ]
    );
    // The row's parameters, not the trial's: no seed, no body offset.
    let mut ssv = String::new();
    std::io::Read::read_to_string(
        &mut zip.by_name("resources/smoke_fc_ob.ssv").unwrap(),
        &mut ssv,
    )
    .unwrap();
    assert!(ssv.contains(
        "<ssv:Parameter name=\"controller.force_correction\"><ssv:Boolean value=\"true\"/>"
    ));
    assert!(ssv.contains("<ssv:Parameter name=\"membrane_1.relief_valve\">"));
    assert!(
        !ssv.contains(".seed\"") && !ssv.contains("body_offset"),
        "{ssv}"
    );

    let (a, b) = (d.path().join("from_ssd"), d.path().join("from_ssp"));
    for (system, out) in [(&ssd, &a), (&ssp, &b)] {
        let o = run(
            system,
            out,
            &["--only", "smoke_fc_ob,smoke_fixation,smoke_fractions"],
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    for (name, _) in result_files(&a) {
        if name.ends_with(".csv") {
            assert_eq!(
                data_rows(&b.join(&name)),
                data_rows(&a.join(&name)),
                "{name}"
            );
        }
    }
    let fmus = |out: &Path| -> Vec<(String, String)> {
        let json: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join("smoke_fc_ob/run.json")).unwrap(),
        )
        .unwrap();
        json["fmus"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| {
                (
                    f["sha256"].as_str().unwrap().to_string(),
                    f["file"].as_str().unwrap().to_string(),
                )
            })
            .collect()
    };
    let (x, y) = (fmus(&a), fmus(&b));
    assert_eq!(x.len(), 12);
    for ((sha_a, _), (sha_b, file_b)) in x.iter().zip(&y) {
        assert_eq!(sha_a, sha_b, "the FMU in the archive is the system's");
        assert!(
            file_b.starts_with(&format!("{}/resources/", ssp.display())),
            "{file_b}"
        );
    }
    // The same archive in two worker processes.
    let c = d.path().join("processes");
    let o = run(&ssp, &c, &["--only", "smoke_fc_ob", "--processes", "2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        data_rows(&c.join("smoke_fc_ob/trials.csv")),
        data_rows(&a.join("smoke_fc_ob/trials.csv"))
    );
}

#[test]
fn bad_archives_and_exports_are_one_line_and_write_nothing() {
    let d = tempfile::tempdir().unwrap();
    let ssd = real_system(d.path());
    let out = d.path().join("out");
    // An archive without SystemStructure.ssd.
    let empty = d.path().join("empty.ssp");
    {
        let mut z = zip::ZipWriter::new(std::fs::File::create(&empty).unwrap());
        z.start_file(
            "resources/readme.txt",
            zip::write::SimpleFileOptions::default(),
        )
        .unwrap();
        z.write_all(b"no system here").unwrap();
        z.finish().unwrap();
    }
    one_line_error(
        &run(&empty, &out, &[]),
        "no SystemStructure.ssd at the root",
    );
    // Not a zip.
    let text = d.path().join("text.ssp");
    std::fs::write(&text, "<ssd/>").unwrap();
    one_line_error(&run(&text, &out, &[]), "not a usable SSP archive");
    // An entry that escapes the archive's folder.
    let slip = d.path().join("slip.ssp");
    {
        let mut z = zip::ZipWriter::new(std::fs::File::create(&slip).unwrap());
        z.start_file(
            "../SystemStructure.ssd",
            zip::write::SimpleFileOptions::default(),
        )
        .unwrap();
        z.write_all(b"x").unwrap();
        z.finish().unwrap();
    }
    one_line_error(&run(&slip, &out, &[]), "slip.ssp: not a usable SSP archive");
    assert!(!out.exists());
    // An archive whose system names an FMU it lacks.
    let lacking = d.path().join("lacking.ssp");
    let good = d.path().join("good.ssp");
    let o = cradle_flags(
        &["ssp", "export", "--only", "smoke_fc_ob"],
        &[
            ("--system", &ssd),
            ("--scenarios", &smoke_csv()),
            ("--out", &good),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    {
        let mut src = zip::ZipArchive::new(std::fs::File::open(&good).unwrap()).unwrap();
        let mut z = zip::ZipWriter::new(std::fs::File::create(&lacking).unwrap());
        for i in 0..src.len() {
            let f = src.by_index(i).unwrap();
            if f.name() != "resources/Couch.fmu" {
                z.raw_copy_file(f).unwrap();
            }
        }
        z.finish().unwrap();
    }
    one_line_error(
        &run(&lacking, &out, &[]),
        &format!(
            "component `couch`: missing FMU file {}/resources/Couch.fmu",
            lacking.display()
        ),
    );
    assert!(!out.exists());
    // Exports refused: an unknown row; nothing written.
    let x = d.path().join("x.ssp");
    one_line_error(
        &cradle_flags(
            &["ssp", "export", "--only", "nope"],
            &[
                ("--system", &ssd),
                ("--scenarios", &smoke_csv()),
                ("--out", &x),
            ],
        ),
        "no scenario named `nope`",
    );
    assert!(!x.exists());
    assert_eq!(
        std::fs::read_dir(d.path())
            .unwrap()
            .filter(|e| e
                .as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .contains("partial"))
            .count(),
        0
    );
}

/// `ssp` with its SystemStructure.ssd changed by `edit` and `extra` entries added.
fn rewrite(ssp: &Path, to: &Path, edit: impl Fn(&str) -> String, extra: &[(&str, String)]) {
    let mut src = zip::ZipArchive::new(std::fs::File::open(ssp).unwrap()).unwrap();
    let mut z = zip::ZipWriter::new(std::fs::File::create(to).unwrap());
    let options = zip::write::SimpleFileOptions::default();
    for i in 0..src.len() {
        let mut f = src.by_index(i).unwrap();
        if f.name() == "SystemStructure.ssd" {
            let mut text = String::new();
            std::io::Read::read_to_string(&mut f, &mut text).unwrap();
            z.start_file("SystemStructure.ssd", options).unwrap();
            z.write_all(edit(&text).as_bytes()).unwrap();
        } else {
            z.raw_copy_file(f).unwrap();
        }
    }
    for (name, text) in extra {
        z.start_file(*name, options).unwrap();
        z.write_all(text.as_bytes()).unwrap();
    }
    z.finish().unwrap();
}

/// The couch component's end in system.ssd, where its parameter bindings go.
const COUCH_END: &str =
    "        </ssd:Connectors>\n      </ssd:Component>\n      <!-- Stereoscopic X-ray";

fn couch_ssv(params: &str) -> String {
    format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<ssv:ParameterSet xmlns:ssv=\"http://ssp-standard.org/SSP1/SystemStructureParameterValues\" version=\"1.0\" name=\"couch\">\n  <ssv:Parameters>\n{params}  </ssv:Parameters>\n</ssv:ParameterSet>\n"
    )
}

#[test]
fn a_parameter_set_file_the_system_binds_is_applied_as_an_inline_one() {
    // The couch without its positioning error: bound from resources/couch.ssv in an archive,
    // and inline in an .ssd; the two runs agree, and differ from the run without it.
    let d = tempfile::tempdir().unwrap();
    let ssd = real_system(d.path());
    let ssp = d.path().join("cradle.ssp");
    let o = cradle_flags(
        &["ssp", "export", "--only", "smoke_fc_ob"],
        &[
            ("--system", &ssd),
            ("--scenarios", &smoke_csv()),
            ("--out", &ssp),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let params = "    <ssv:Parameter name=\"sigma_rotation\"><ssv:Real value=\"0\"/></ssv:Parameter>\n    <ssv:Parameter name=\"sigma_translation\"><ssv:Real value=\"0\"/></ssv:Parameter>\n";
    let bound = d.path().join("bound.ssp");
    let binding = "        </ssd:Connectors>\n        <ssd:ParameterBindings><ssd:ParameterBinding source=\"resources/couch.ssv\"/></ssd:ParameterBindings>\n      </ssd:Component>\n      <!-- Stereoscopic X-ray";
    rewrite(
        &ssp,
        &bound,
        |t| {
            assert!(t.contains(COUCH_END));
            t.replacen(COUCH_END, binding, 1)
        },
        &[("resources/couch.ssv", couch_ssv(params))],
    );
    let inline = d.path().join("inline.ssd");
    let text = std::fs::read_to_string(&ssd).unwrap();
    std::fs::write(
        &inline,
        text.replacen(
            COUCH_END,
            &format!(
                "        </ssd:Connectors>\n        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version=\"1.0\" name=\"couch\"><ssv:Parameters>\n{params}</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>\n      </ssd:Component>\n      <!-- Stereoscopic X-ray"
            ),
            1,
        ),
    )
    .unwrap();
    let trials = |system: &Path, name: &str| {
        let out = d.path().join(name);
        let o = run(system, &out, &["--only", "smoke_fc_ob"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        data_rows(&out.join("smoke_fc_ob/trials.csv"))
    };
    let (from_file, from_inline, plain) = (
        trials(&bound, "file"),
        trials(&inline, "inline"),
        trials(&ssd, "plain"),
    );
    assert_eq!(from_file, from_inline);
    assert_ne!(from_file, plain);
    // A parameter the couch lacks: one line naming the file and line in the archive.
    let bad = d.path().join("bad.ssp");
    rewrite(
        &ssp,
        &bad,
        |t| t.replacen(COUCH_END, binding, 1),
        &[(
            "resources/couch.ssv",
            couch_ssv("    <ssv:Parameter name=\"nope\"><ssv:Real value=\"1\"/></ssv:Parameter>\n"),
        )],
    );
    let out = d.path().join("never");
    one_line_error(
        &run(&bad, &out, &[]),
        &format!(
            "component `couch`: parameter binding `nope` = 1 ({}/resources/couch.ssv:4): the FMU has no such variable",
            bad.display()
        ),
    );
    assert!(!out.exists());
}

/// Issue #20 item 2: the plant variant. `cradle ssp export --plant` writes the system with
/// Plant.fmu (found beside the anatomy's FMU) in place of the anatomy and the eight membranes:
/// the parts' connections to the rest re-attached to `plant` under the plant's names, the
/// connections among them dropped, the rows' parameters renamed (anatomy.V -> plant.V,
/// membrane_i.V -> plant.V_i) with what a generic master needs added (the controller's
/// initial pistons as the plant's start values, held for one step; the controller's latency
/// 4, the longest path controller -> couch -> plant -> X-ray -> controller). cradle's own
/// master refuses the variant in one line; a missing Plant.fmu is one line, nothing written.
/// (FMPy runs it: tests/fmpy/test_ssp.py.)
#[test]
fn the_plant_variant_replaces_the_anatomy_and_its_membranes_by_plant_fmu() {
    let d = tempfile::tempdir().unwrap();
    let ssd = real_system(d.path());
    let out = d.path().join("plant.ssp");
    let o = cradle_flags(
        &["ssp", "export", "--plant", "--only", "smoke_fc_ob"],
        &[
            ("--system", &ssd),
            ("--scenarios", &smoke_csv()),
            ("--out", &out),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut z = zip::ZipArchive::new(std::fs::File::open(&out).unwrap()).unwrap();
    let mut names: Vec<String> = (0..z.len())
        .map(|i| z.by_index(i).unwrap().name().to_string())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "SystemStructure.ssd",
            "resources/Controller.fmu",
            "resources/Couch.fmu",
            "resources/Plant.fmu",
            "resources/XRay.fmu",
            "resources/smoke_fc_ob.ssv"
        ]
    );
    let read = |z: &mut zip::ZipArchive<std::fs::File>, n: &str| {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut z.by_name(n).unwrap(), &mut s).unwrap();
        s
    };
    let system = read(&mut z, "SystemStructure.ssd");
    let original = std::fs::read_to_string(&ssd).unwrap();
    let count = |t: &str, n: &str| t.matches(n).count();
    // Every connection with a part at one end, re-attached; none among the parts.
    assert!(!system.contains("\"anatomy\"") && !system.contains("membrane_"));
    assert!(system.contains(
        "startElement=\"controller\" startConnector=\"piston_7\" endElement=\"plant\" endConnector=\"piston_7\""
    ));
    assert!(system.contains(
        "startElement=\"plant\" startConnector=\"measured_force_3\" endElement=\"controller\" endConnector=\"force_3\""
    ));
    assert!(system.contains(
        "startElement=\"plant\" startConnector=\"skull_rz\" endElement=\"xray\" endConnector=\"true_skull_rz\""
    ));
    let inside = |t: &str| {
        t.lines()
            .filter(|l| l.contains("<ssd:Connection "))
            .filter(|l| {
                let ends = ["startElement=\"", "endElement=\""].map(|k| {
                    let i = l.find(k).unwrap() + k.len();
                    l[i..].split('"').next().unwrap().to_string()
                });
                ends.iter()
                    .all(|e| e == "anatomy" || e.starts_with("membrane_"))
            })
            .count()
    };
    assert_eq!(
        count(&system, "<ssd:Connection "),
        count(&original, "<ssd:Connection ") - inside(&original)
    );
    // The X-ray's unconnected `measure` input is left out (a generic master would set it 0).
    assert!(!system.contains("<ssd:Connector name=\"measure\""));
    // The membranes' .ssd bindings, renamed onto the plant.
    assert!(system.contains("<ssv:Parameter name=\"set_7\"><ssv:Integer value=\"2\"/>"));
    assert!(
        system.contains("<ssv:Parameter name=\"gap_estimate_1\"><ssv:Boolean value=\"false\"/>")
    );
    let set = read(&mut z, "resources/smoke_fc_ob.ssv");
    assert!(
        !set.contains("\"anatomy.") && !set.contains("\"membrane_"),
        "{set}"
    );
    for p in [
        "plant.relief_force_1",
        "plant.force_noise_sd_8",
        "plant.rois",
        "plant.piston_8",
        "xray.reference_skull_ty",
        "controller.planned_skull_ty",
    ] {
        assert!(set.contains(&format!("name=\"{p}\"")), "{p} not in {set}");
    }
    assert!(
        set.contains("<ssv:Parameter name=\"plant.pistons_from_time\"><ssv:Real value=\"1.0\"/>")
    );
    assert!(set.contains(
        "<ssv:Parameter name=\"controller.measurement_latency\"><ssv:Integer value=\"4\"/>"
    ));
    // cradle's master refuses it in one line.
    let o = run(&out, &d.path().join("results"), &[]);
    one_line_error(&o, "plant variant");
    assert!(!d.path().join("results").exists());
    // No Plant.fmu: one line, nothing written.
    let x = d.path().join("x.ssp");
    let o = cradle_flags(
        &["ssp", "export", "--plant"],
        &[
            ("--system", &ssd),
            ("--scenarios", &smoke_csv()),
            ("--out", &x),
            ("--plant-fmu", &d.path().join("nowhere/Plant.fmu")),
        ],
    );
    one_line_error(&o, "nowhere/Plant.fmu: cannot load the plant FMU");
    assert!(!x.exists());
}
