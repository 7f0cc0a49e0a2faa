//! The packager run as a user runs it, on the example libraries of this crate
//! (`examples/*.rs`, built as cdylibs by `cargo test`).
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;

/// `target/<profile>/examples/lib<name>.so`, next to this test's `deps/` folder.
fn example(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let p = exe
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("examples")
        .join(format!("lib{name}.so"));
    assert!(
        p.is_file(),
        "{} missing: run `cargo test -p fmu-pack` (which builds the examples)",
        p.display()
    );
    p
}

fn run(lib: &Path, out: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_fmu-pack"))
        .arg("--lib")
        .arg(lib)
        .arg("--out-dir")
        .arg(out)
        .output()
        .unwrap()
}

/// (name, content, unix mode, modification time, compression) of an archive entry.
type Entry = (
    String,
    Vec<u8>,
    Option<u32>,
    zip::DateTime,
    zip::CompressionMethod,
);

fn entries(fmu: &Path) -> Vec<Entry> {
    let mut z = zip::ZipArchive::new(std::fs::File::open(fmu).unwrap()).unwrap();
    (0..z.len())
        .map(|i| {
            let mut f = z.by_index(i).unwrap();
            let mut data = Vec::new();
            f.read_to_end(&mut data).unwrap();
            (
                f.name().to_string(),
                data,
                f.unix_mode(),
                f.last_modified().unwrap(),
                f.compression(),
            )
        })
        .collect()
}

#[test]
fn packs_the_expected_entries_sorted_with_fixed_metadata() {
    let lib = example("tiny_fmu");
    let out = tempfile::tempdir().unwrap();
    let o = run(&lib, out.path());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let fmu = out.path().join("Gain.fmu");
    let e = entries(&fmu);
    let names: Vec<&str> = e.iter().map(|x| x.0.as_str()).collect();
    assert_eq!(
        names,
        [
            "binaries/",
            "binaries/linux64/",
            "binaries/linux64/gain.so",
            "documentation/",
            "documentation/index.html",
            "modelDescription.xml",
            "resources/",
            "resources/README.txt",
            "resources/tables/",
            "resources/tables/gain.csv",
        ]
    );
    for (name, _, mode, time, method) in &e {
        let dir = name.ends_with('/');
        assert_eq!(*mode, Some(if dir { 0o40755 } else { 0o100644 }), "{name}");
        assert_eq!(
            (
                time.year(),
                time.month(),
                time.day(),
                time.hour(),
                time.minute()
            ),
            (1980, 1, 1, 0, 0),
            "{name}"
        );
        if !dir {
            // The binary stored (unpacked on every load without inflating), the rest
            // deflated.
            let expected = if name.starts_with("binaries/") {
                zip::CompressionMethod::Stored
            } else {
                zip::CompressionMethod::Deflated
            };
            assert_eq!(*method, expected, "{name}");
        }
    }
    let get = |n: &str| e.iter().find(|x| x.0 == n).unwrap().1.clone();
    assert_eq!(
        get("binaries/linux64/gain.so"),
        std::fs::read(&lib).unwrap()
    );
    assert_eq!(get("resources/tables/gain.csv"), b"k\n2\n");
    let xml = String::from_utf8(get("modelDescription.xml")).unwrap();
    let md = modeldesc::ModelDescription::from_xml(&xml).unwrap();
    assert_eq!(md.model_name, "Gain");
    assert!(modeldesc::validate(&md).is_empty());
    let html = String::from_utf8(get("documentation/index.html")).unwrap();
    assert!(html.contains("<h1>Gain</h1>"));
    assert!(html.contains(&md.guid));
    // The description of u is escaped, and its row names unit rad and display unit deg.
    assert!(
        html.contains("Input &lt;u&gt; &amp; &quot;quotes&quot;"),
        "{html}"
    );
    assert!(html.contains("<td><code>u</code></td><td class=\"n\">0</td><td>input</td><td>continuous</td><td>Real</td><td>rad</td><td>deg</td><td class=\"n\">0</td>"), "{html}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("Gain.fmu"));
    // Nothing else (no temporary file) is left in the output folder.
    let left: Vec<_> = std::fs::read_dir(out.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left, [std::ffi::OsString::from("Gain.fmu")]);
    use std::os::unix::fs::PermissionsExt;
    assert_eq!(
        std::fs::metadata(&fmu).unwrap().permissions().mode() & 0o777,
        0o644
    );
}

#[test]
fn packing_twice_gives_identical_bytes() {
    let lib = example("tiny_fmu");
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    assert!(run(&lib, a.path()).status.success());
    assert!(run(&lib, b.path()).status.success());
    let first = std::fs::read(a.path().join("Gain.fmu")).unwrap();
    assert_eq!(first, std::fs::read(b.path().join("Gain.fmu")).unwrap());
    // Overwriting in place (atomic rename over the old archive) gives the same bytes again.
    assert!(run(&lib, a.path()).status.success());
    assert_eq!(first, std::fs::read(a.path().join("Gain.fmu")).unwrap());
}

fn fails_with(lib: &Path, needle: &str) {
    let out = tempfile::tempdir().unwrap();
    let o = run(lib, out.path());
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("fmu-pack:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].contains(needle), "{err}");
    assert_eq!(
        std::fs::read_dir(out.path()).unwrap().count(),
        0,
        "nothing written on error"
    );
}

#[test]
fn missing_library_is_one_clear_line() {
    fails_with(
        Path::new("/nonexistent/libnothing.so"),
        "library /nonexistent/libnothing.so does not exist",
    );
}

#[test]
fn library_without_the_cradle_symbol_is_refused() {
    fails_with(
        &example("not_an_fmu"),
        "does not export cradle_model_description",
    );
}

#[test]
fn invalid_description_is_refused() {
    fails_with(&example("broken_fmu"), "modelDescription.xml is invalid");
}

#[test]
fn help_explains_the_options() {
    let o = Command::new(env!("CARGO_BIN_EXE_fmu-pack"))
        .arg("--help")
        .output()
        .unwrap();
    assert!(o.status.success());
    let s = String::from_utf8_lossy(&o.stdout);
    for w in ["--lib", "--out-dir", "reproducible", "binaries/linux64"] {
        assert!(s.contains(w), "{w} not in {s}");
    }
}
