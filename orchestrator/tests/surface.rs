//! The patient's own surface (docs/surface.md): the `surface` column with
//! the generated head and neck written to a file at test time gives the built-in head's
//! results; `cradle check` reports per actuator where its axis meets the surface; a file
//! that is no closed mesh is one line naming it, with nothing written.
//!
//! Needs the packed FMUs (`make fmus`): the system is scenarios/system.ssd.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use anatomy::mesh::HeadNeckMesh;
use anatomy::surface::{joined, write_obj, write_ply, write_stl};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn cradle() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cradle"))
}

/// A table of thesis.csv's row `two_roi_fc_ob` with 3 trials on the generated head
/// (`back = generated`: the built-in mesh written out is the generated one) and `surface`.
fn table(dir: &Path, name: &str, surface: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join("scenarios/thesis.csv")).unwrap();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header = lines.next().unwrap();
    let row = lines.find(|l| l.starts_with("two_roi_fc_ob,")).unwrap();
    let path = dir.join(name);
    std::fs::write(
        &path,
        format!("{header},back,surface,surface_axes\n{row},generated,{surface},model\n"),
    )
    .unwrap();
    path
}

fn run(table: &Path, out: &Path) -> Output {
    cradle()
        .args(["run", "--threads", "2", "--no-plots", "--trials", "3"])
        .arg("--system")
        .arg(root().join("scenarios/system.ssd"))
        .arg("--scenarios")
        .arg(table)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn check(table: &Path) -> Output {
    cradle()
        .arg("check")
        .arg("--system")
        .arg(root().join("scenarios/system.ssd"))
        .arg("--scenarios")
        .arg(table)
        .output()
        .unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The data rows of a result file (its `#` lines name the FMUs and the row as written).
fn data(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(str::to_string)
        .collect()
}

#[test]
fn the_generated_head_read_from_a_file_gives_the_built_in_results() {
    // Written in f64 (PLY, OBJ) or f32 (binary STL: the generated head's vertices lie on the
    // f32 grid) the file is the built-in mesh (registered by the identity, split into the same
    // two parts: anatomy::surface's unit tests), so every data row of trials.csv and
    // summary.csv equals the run without the column.
    let dir = tempfile::tempdir().unwrap();
    let g = joined(&HeadNeckMesh::thesis());
    std::fs::write(dir.path().join("head.ply"), write_ply(&g)).unwrap();
    std::fs::write(dir.path().join("head.obj"), write_obj(&g)).unwrap();
    std::fs::write(dir.path().join("head.stl"), write_stl(&g)).unwrap();
    let base = dir.path().join("base");
    let r = run(&table(dir.path(), "base.csv", ""), &base);
    assert!(r.status.success(), "{}", text(&r.stderr));
    for file in ["head.ply", "head.obj", "head.stl"] {
        let out = dir.path().join(file.replace('.', "_"));
        let r = run(&table(dir.path(), &format!("{file}.csv"), file), &out);
        assert!(r.status.success(), "{}", text(&r.stderr));
        for f in ["trials.csv", "summary.csv"] {
            let (a, b) = (
                data(&base.join("two_roi_fc_ob").join(f)),
                data(&out.join("two_roi_fc_ob").join(f)),
            );
            assert!(a.len() > 3, "{f}: {} rows", a.len());
            assert_eq!(a, b, "{file}: {f}");
        }
        // The file is in the provenance: trials.csv's `#` lines and run.json, by SHA-256.
        let trials = std::fs::read_to_string(out.join("two_roi_fc_ob/trials.csv")).unwrap();
        assert!(trials.contains(&format!("/{file} sha256=")), "{file}");
        let json: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join("two_roi_fc_ob/run.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(json["surface"]["sha256"].as_str().unwrap().len(), 64);
    }
}

#[test]
fn check_reports_where_each_axis_meets_the_surface() {
    // The generated head written to binary STL (exact: its vertices lie on the f32 grid):
    // every actuator meets it where it meets the built-in head, and 8 of 8 meet it.
    let dir = tempfile::tempdir().unwrap();
    let g = joined(&HeadNeckMesh::thesis());
    std::fs::write(dir.path().join("head.stl"), write_stl(&g)).unwrap();
    let r = check(&table(dir.path(), "stl.csv", "head.stl"));
    let out = text(&r.stdout);
    assert!(r.status.success(), "{}{}", out, text(&r.stderr));
    let lines: Vec<&str> = out.lines().filter(|l| l.contains("meets the")).collect();
    assert_eq!(lines.len(), 8, "{out}");
    for l in &lines {
        // "  a1_neg: meets the neck (C2) at (x, y, z) mm, ...; nominal head: (x, y, z) mm, ..."
        let own = l.split(" at ").nth(1).unwrap().split(" mm").next().unwrap();
        let nominal = l
            .split("nominal head: ")
            .nth(1)
            .unwrap()
            .split(" mm")
            .next()
            .unwrap();
        assert_eq!(own, nominal, "{l}");
        assert!(
            l.contains("+0.0 mm beyond the nominal 10 mm gap") || l.contains("-0.0 mm"),
            "{l}"
        );
    }
    assert!(out.contains("8 of 8 actuators meet the surface"), "{out}");
}

#[test]
fn a_file_that_is_no_closed_mesh_is_one_line_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let g = joined(&HeadNeckMesh::thesis());
    // No triangles: the vertices alone.
    let mut empty = g.clone();
    empty.triangles.clear();
    std::fs::write(dir.path().join("empty.ply"), write_ply(&empty)).unwrap();
    // Open: one triangle removed (its three edges then belong to one triangle each).
    let mut open = g.clone();
    open.triangles.remove(0);
    std::fs::write(dir.path().join("open.obj"), write_obj(&open)).unwrap();
    std::fs::write(dir.path().join("junk.stl"), b"solid x\nnot a facet\n").unwrap();
    for (file, needle) in [
        ("empty.ply", "it has no triangles"),
        ("open.obj", "it is not closed: 3 edges"),
        ("junk.stl", "not a readable Stl file"),
        ("missing.ply", "No such file"),
        ("head.vtk", "not a mesh file name"),
    ] {
        let t = table(dir.path(), &format!("{file}.csv"), file);
        let out = dir.path().join(format!("out_{file}"));
        for o in [run(&t, &out), check(&t)] {
            assert!(!o.status.success(), "{file}");
            let err = text(&o.stderr);
            assert_eq!(err.trim_end().lines().count(), 1, "{file}: {err}");
            assert!(err.contains(file) && err.contains(needle), "{file}: {err}");
            assert!(err.contains("column `surface`"), "{err}");
        }
        assert!(!out.exists(), "{file}: {} was written", out.display());
    }
}

#[test]
fn ssp_export_refuses_a_row_with_its_own_surface() {
    // The surface's path is a String set by name, which the .ssv export does not write yet:
    // refused in one line rather than exported without it; no archive written.
    let dir = tempfile::tempdir().unwrap();
    let g = joined(&HeadNeckMesh::thesis());
    std::fs::write(dir.path().join("head.ply"), write_ply(&g)).unwrap();
    let out = dir.path().join("x.ssp");
    let o = cradle()
        .args(["ssp", "export", "--system"])
        .arg(root().join("scenarios/system.ssd"))
        .arg("--scenarios")
        .arg(table(dir.path(), "t.csv", "head.ply"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(
        err.contains("surface") && err.contains("two_roi_fc_ob"),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn check_says_which_base_plates_are_inside_a_surface_that_does_not_fit() {
    // A closed box 152 mm broad, 230 mm tall and 190 mm deep (the generated head's box):
    // registered by the identity to x in +-76 mm, y 75..305 mm, z -85..105 mm. The side
    // plates sit within 76 mm of the midline (A1 69 mm, A2 75.9 mm, A3 64.2 mm) and A4's at
    // z = -83.4 mm, so they are inside it; A5's, at z = -87.0 mm and Table 5-2's 236 mm, is
    // behind its back face (z = -85 mm), 2 mm from it (patient::model::device_layout, the
    // generated back of the table's rows).
    let dir = tempfile::tempdir().unwrap();
    let (x, y0, y1, z0, z1) = (0.076, 0.075, 0.305, -0.085, 0.105);
    let c = |i: u32| {
        format!(
            "v {:?} {:?} {:?}\n",
            if i & 1 == 0 { -x } else { x },
            if i & 2 == 0 { y0 } else { y1 },
            if i & 4 == 0 { z0 } else { z1 }
        )
    };
    let mut obj: String = (0..8).map(c).collect();
    // Faces (1-based OBJ indices), each a quad of outward winding, fanned by the reader.
    for f in [
        "1 3 4 2", "5 6 8 7", "1 2 6 5", "3 7 8 4", "1 5 7 3", "2 4 8 6",
    ] {
        obj.push_str(&format!("f {f}\n"));
    }
    std::fs::write(dir.path().join("box.obj"), obj).unwrap();
    let t = table(dir.path(), "box.csv", "box.obj");
    let r = check(&t);
    let out = text(&r.stdout);
    let line = |name: &str| {
        out.lines()
            .find(|l| l.starts_with(&format!("  {name}: ")))
            .unwrap_or_else(|| panic!("{name}: {out}"))
            .to_string()
    };
    for name in [
        "a1_neg", "a2_neg", "a3_neg", "a1_pos", "a2_pos", "a3_pos", "a4",
    ] {
        assert!(
            line(name).contains("its base plate is inside the surface"),
            "{}",
            line(name)
        );
    }
    assert!(
        line("a5")
            .contains("meets the skull at (0.0, 236.0, -85.0) mm, 2.0 mm from its base plate"),
        "{out}"
    );
    assert!(out.contains("1 of 8 actuators meet the surface"), "{out}");
    // The FMU check then fails on the first of them, in one line.
    assert!(!r.status.success());
    let err = text(&r.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("is inside the head and neck"), "{err}");
}
