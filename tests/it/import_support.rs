//! Shared by the `import_*` tests (included with `#[path]`): builds the C test FMU of
//! `tests/cfmu/` (compiled with the system `cc`, zipped with the `zip` crate) and bad
//! variants of it, all inside a temporary directory. No binary is committed.
#![allow(dead_code)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

pub const LAG_GUID: &str = "{8c4e810f-3df3-4a00-8276-176fa3c9f001}";

/// `tests/cfmu`, from the `cradle-tests` package or (for the CLI tests) from `orchestrator`.
pub fn cfmu_dir() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    if here.join("cfmu").is_dir() {
        here.join("cfmu")
    } else {
        here.join("../tests/cfmu")
    }
}

/// The C FMU's own modelDescription.xml.
pub fn lag_xml() -> String {
    std::fs::read_to_string(cfmu_dir().join("modelDescription.xml")).unwrap()
}

/// Compiles `cfmu/lag.c` into `dir/<name>.so` with extra `-D` flags.
pub fn compile_lag(dir: &Path, name: &str, defines: &[&str]) -> PathBuf {
    let out = dir.join(format!("{name}.so"));
    let mut cmd = Command::new("cc");
    cmd.args(["-shared", "-fPIC", "-O1", "-o"])
        .arg(&out)
        .arg(cfmu_dir().join("lag.c"));
    for d in defines {
        cmd.arg(format!("-D{d}"));
    }
    let status = cmd
        .status()
        .expect("the system C compiler `cc` is needed for these tests");
    assert!(status.success(), "cc failed on tests/cfmu/lag.c");
    out
}

/// One zip entry.
pub enum Entry {
    File(String, Vec<u8>),
    Dir(String),
    Symlink(String, String),
}

/// Writes a zip archive with the given entries.
pub fn write_zip(path: &Path, entries: &[Entry]) {
    let f = std::fs::File::create(path).unwrap();
    let mut zip = zip::ZipWriter::new(f);
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    for e in entries {
        match e {
            Entry::File(name, bytes) => {
                zip.start_file(name.as_str(), opts).unwrap();
                zip.write_all(bytes).unwrap();
            }
            Entry::Dir(name) => zip.add_directory(name.as_str(), opts).unwrap(),
            Entry::Symlink(name, target) => zip
                .add_symlink(name.as_str(), target.as_str(), opts)
                .unwrap(),
        }
    }
    zip.finish().unwrap();
}

/// The entries of a well-formed lag FMU: description `xml`, binary `so` (if any) under
/// `binaries/linux64/lag.so`, a resources/label.txt, plus `extra`.
pub fn lag_entries(xml: &str, so: Option<&Path>, extra: Vec<Entry>) -> Vec<Entry> {
    let mut entries = vec![Entry::File(
        "modelDescription.xml".into(),
        xml.as_bytes().to_vec(),
    )];
    if let Some(so) = so {
        entries.push(Entry::Dir("binaries/".into()));
        entries.push(Entry::Dir("binaries/linux64/".into()));
        entries.push(Entry::File(
            "binaries/linux64/lag.so".into(),
            std::fs::read(so).unwrap(),
        ));
    }
    entries.push(Entry::File(
        "resources/label.txt".into(),
        b"from-resources\n".to_vec(),
    ));
    entries.extend(extra);
    entries
}

/// A temp dir holding `lag.so` and `lag.fmu` built from the unmodified sources.
pub struct LagFmu {
    pub dir: tempfile::TempDir,
    pub so: PathBuf,
    pub fmu: PathBuf,
}

pub fn lag_fmu() -> LagFmu {
    lag_fmu_with(&[])
}

pub fn lag_fmu_with(defines: &[&str]) -> LagFmu {
    let dir = tempfile::tempdir().unwrap();
    let so = compile_lag(dir.path(), "lag", defines);
    let fmu = dir.path().join("lag.fmu");
    write_zip(&fmu, &lag_entries(&lag_xml(), Some(&so), vec![]));
    LagFmu { dir, so, fmu }
}

/// Writes `name` in `dir` as a zip of `entries` and returns its path.
pub fn fmu_from(dir: &Path, name: &str, entries: &[Entry]) -> PathBuf {
    let p = dir.join(name);
    write_zip(&p, entries);
    p
}

/// An input CSV in `dir`.
pub fn write_csv(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Python's math.isclose (rel_tol 1e-9), re-derived here independently of the crate.
pub fn py_isclose(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() <= 1e-9 * a.abs().max(b.abs())
}

/// One of the project's FMUs, `target/fmus/<name>.fmu` (built by `make fmus`).
pub fn built_fmu(name: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../target/fmus")
        .join(format!("{name}.fmu"));
    assert!(
        p.exists(),
        "{} is missing: run `make fmus` first",
        p.display()
    );
    p
}
