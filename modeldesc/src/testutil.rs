//! Test helpers: FMPy 0.3.32 (in the workspace's `.venv`) as an independent reader and
//! validator. A test that uses it fails, saying so in one line, when the venv does not exist.

use crate::ModelDescription;
use std::path::{Path, PathBuf};

/// `.venv/bin/python` of the workspace. Panics with a one-line reason when it does not
/// exist: a test that needs FMPy fails without it, it does not pass unchecked.
pub fn fmpy_python() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let python = root.join(".venv/bin/python");
    assert!(
        python.exists(),
        "FMPy is missing: this test needs the workspace venv with FMPy 0.3.32 at {}: run `make venv`",
        python.display()
    );
    python
}

/// Writes `md` as modelDescription.xml into a fresh directory and runs FMPy's
/// `validate_fmu` on it (schema, variable names, model structure: what `fmpy validate`
/// runs). If FMPy finds no problem, runs `probe` with `md` bound to FMPy's
/// `read_model_description`. Returns FMPy's problems, or `Ok(stdout)` of the probe.
pub fn run_fmpy(
    python: &Path,
    name: &str,
    md: &ModelDescription,
    probe: &str,
) -> Result<String, Vec<String>> {
    let dir = std::env::temp_dir().join(format!("modeldesc-fmpy-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("modelDescription.xml"), md.to_xml()).unwrap();
    let script = format!(
        "import sys\n\
         from fmpy.validation import validate_fmu\n\
         from fmpy.model_description import read_model_description\n\
         problems = validate_fmu(sys.argv[1])\n\
         if problems:\n    print('\\n'.join(problems)); sys.exit(3)\n\
         md = read_model_description(sys.argv[1])\n\
         {probe}\n"
    );
    let out = std::process::Command::new(python)
        .arg("-c")
        .arg(&script)
        .arg(&dir)
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    match out.status.code() {
        Some(0) => Ok(stdout),
        Some(3) => Err(stdout.lines().map(str::to_owned).collect()),
        _ => panic!(
            "FMPy failed on {name}:\n{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        ),
    }
}
