//! Test support for the master algorithm: stand-in Anatomy, Membrane and Controller FMUs
//! (compiled from master_support/standin.c with the system C compiler) and a system `.ssd`
//! wiring them with the real Couch and XRay FMUs as scenarios/system.ssd does, plus the
//! `evaluated_compression` echo of each membrane.
//!
//! One list of variables per model drives both the C header (`V_<name>` = value reference,
//! `LIST_<family>`) and the modelDescription.xml, so they cannot disagree.
#![allow(dead_code)]

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

pub const AXES: [&str; 6] = ["rx", "ry", "rz", "tx", "ty", "tz"];
pub const ROIS: [&str; 4] = ["body", "c5", "c2", "skull"];

#[derive(Clone, Copy, PartialEq)]
pub enum Ty {
    Real,
    Integer,
    Boolean,
}

#[derive(Clone, Copy, PartialEq)]
pub enum Cz {
    Input,
    Output,
    Parameter,
}

pub struct Var {
    pub name: String,
    pub ty: Ty,
    pub cz: Cz,
    pub unit: Option<&'static str>,
    pub start: String,
    /// Family for `LIST_<family>` (e.g. `force` for force_1..8).
    pub family: Option<String>,
}

fn v(
    name: impl Into<String>,
    ty: Ty,
    cz: Cz,
    unit: Option<&'static str>,
    start: &str,
    family: Option<&str>,
) -> Var {
    Var {
        name: name.into(),
        ty,
        cz,
        unit,
        start: start.into(),
        family: family.map(str::to_string),
    }
}

fn pose(prefix: &str, cz: Cz, family: &str, out: &mut Vec<Var>) {
    for (i, a) in AXES.iter().enumerate() {
        let unit = if i < 3 { "rad" } else { "m" };
        let start = if cz == Cz::Output { "" } else { "0" };
        out.push(v(
            format!("{prefix}{a}"),
            Ty::Real,
            cz,
            Some(unit),
            start,
            Some(family),
        ));
    }
}

pub fn anatomy_vars() -> Vec<Var> {
    let mut o = Vec::new();
    pose("couch_", Cz::Input, "couch", &mut o);
    for i in 1..=8 {
        o.push(v(
            format!("force_{i}"),
            Ty::Real,
            Cz::Input,
            Some("N"),
            "0",
            Some("force"),
        ));
        o.push(v(
            format!("stiffness_{i}"),
            Ty::Real,
            Cz::Input,
            Some("N/m"),
            "0",
            Some("stiffness"),
        ));
        o.push(v(
            format!("free_deflection_{i}"),
            Ty::Real,
            Cz::Input,
            Some("m"),
            "0",
            Some("free_deflection"),
        ));
        o.push(v(
            format!("sphere_curvature_{i}"),
            Ty::Real,
            Cz::Input,
            Some("1/m"),
            "0",
            Some("sphere_curvature"),
        ));
        o.push(v(
            format!("evaluated_compression_{i}"),
            Ty::Real,
            Cz::Input,
            Some("m"),
            "0",
            Some("evaluated_compression"),
        ));
    }
    for a in ["x", "y", "z"] {
        o.push(v(
            format!("moment_{a}"),
            Ty::Real,
            Cz::Input,
            Some("N.m"),
            "0",
            Some("moment"),
        ));
    }
    pose("body_offset_", Cz::Parameter, "body_offset", &mut o);
    o.push(v(
        "neck_length_scale",
        Ty::Real,
        Cz::Parameter,
        None,
        "1",
        None,
    ));
    o.push(v(
        "head_mass",
        Ty::Real,
        Cz::Parameter,
        Some("kg"),
        "4.36",
        None,
    ));
    for j in 1..=5 {
        o.push(v(
            format!("q_{j}"),
            Ty::Real,
            Cz::Output,
            Some("rad"),
            "",
            Some("q"),
        ));
    }
    for r in ROIS {
        pose(&format!("{r}_"), Cz::Output, r, &mut o);
    }
    for i in 1..=8 {
        o.push(v(
            format!("compression_{i}"),
            Ty::Real,
            Cz::Output,
            Some("m"),
            "",
            Some("compression"),
        ));
        o.push(v(
            format!("gap_{i}"),
            Ty::Real,
            Cz::Output,
            Some("m"),
            "",
            Some("gap"),
        ));
    }
    o.push(v(
        "equilibrium_residual",
        Ty::Real,
        Cz::Output,
        Some("N"),
        "",
        None,
    ));
    o
}

pub fn membrane_vars() -> Vec<Var> {
    vec![
        v("piston", Ty::Real, Cz::Input, None, "0.5", None),
        v("compression", Ty::Real, Cz::Input, Some("m"), "0", None),
        v("force", Ty::Real, Cz::Output, Some("N"), "", None),
        v("stiffness", Ty::Real, Cz::Output, Some("N/m"), "", None),
        v("free_deflection", Ty::Real, Cz::Output, Some("m"), "", None),
        v(
            "sphere_curvature",
            Ty::Real,
            Cz::Output,
            Some("1/m"),
            "",
            None,
        ),
        v(
            "evaluated_compression",
            Ty::Real,
            Cz::Output,
            Some("m"),
            "",
            None,
        ),
        v("set", Ty::Integer, Cz::Parameter, None, "1", None),
    ]
}

pub fn controller_vars() -> Vec<Var> {
    let mut o = Vec::new();
    for r in ROIS {
        pose(
            &format!("measured_{r}_"),
            Cz::Input,
            &format!("measured_{r}"),
            &mut o,
        );
    }
    for r in ROIS {
        o.push(v(
            format!("valid_{r}"),
            Ty::Boolean,
            Cz::Input,
            None,
            "false",
            None,
        ));
    }
    for i in 1..=8 {
        o.push(v(
            format!("force_{i}"),
            Ty::Real,
            Cz::Input,
            Some("N"),
            "0",
            Some("force"),
        ));
    }
    pose("couch_", Cz::Input, "couch", &mut o);
    o.push(v(
        "kill_switch",
        Ty::Boolean,
        Cz::Input,
        None,
        "false",
        None,
    ));
    pose("couch_command_", Cz::Output, "couch_command", &mut o);
    for i in 1..=8 {
        o.push(v(
            format!("piston_{i}"),
            Ty::Real,
            Cz::Output,
            None,
            "",
            Some("piston"),
        ));
    }
    o.push(v("status", Ty::Integer, Cz::Output, None, "", None));
    o.push(v("seed", Ty::Integer, Cz::Parameter, None, "3", None));
    o.push(v("gain", Ty::Real, Cz::Parameter, None, "1", None));
    o.push(v("piston_ref", Ty::Real, Cz::Parameter, None, "0.5", None));
    o
}

/// Value references: index within the variable's type.
fn vrs(vars: &[Var]) -> Vec<u32> {
    let mut n = [0u32; 3];
    vars.iter()
        .map(|x| {
            let k = x.ty as usize;
            n[k] += 1;
            n[k] - 1
        })
        .collect()
}

fn header(vars: &[Var], guid: &str) -> String {
    let vr = vrs(vars);
    let mut h = String::new();
    let count = |t: Ty| vars.iter().filter(|x| x.ty == t).count();
    let _ = writeln!(
        h,
        "#define NR {}\n#define NI {}\n#define NB {}",
        count(Ty::Real),
        count(Ty::Integer),
        count(Ty::Boolean)
    );
    let _ = writeln!(h, "#define GUID \"{guid}\"");
    for (x, r) in vars.iter().zip(&vr) {
        let _ = writeln!(h, "#define V_{} {}", x.name, r);
    }
    let mut families: Vec<String> = vars.iter().filter_map(|x| x.family.clone()).collect();
    families.dedup();
    families.sort();
    families.dedup();
    for f in families {
        let members: Vec<String> = vars
            .iter()
            .zip(&vr)
            .filter(|(x, _)| x.family.as_deref() == Some(&f))
            .map(|(_, r)| r.to_string())
            .collect();
        let _ = writeln!(h, "#define LIST_{f} {{{}}}", members.join(", "));
    }
    let mut sv = String::new();
    for (x, r) in vars.iter().zip(&vr) {
        if x.start.is_empty() {
            continue;
        }
        let (arr, val) = match x.ty {
            Ty::Real => ("r", x.start.clone()),
            Ty::Integer => ("i", x.start.clone()),
            Ty::Boolean => (
                "b",
                if x.start == "true" {
                    "1".into()
                } else {
                    "0".into()
                },
            ),
        };
        let _ = write!(sv, "d->{arr}[{r}] = {val}; ");
    }
    let _ = writeln!(h, "#define START_VALUES {sv}");
    h
}

fn model_description(model: &str, vars: &[Var], guid: &str) -> String {
    let vr = vrs(vars);
    let mut units: Vec<&str> = vars.iter().filter_map(|x| x.unit).collect();
    units.sort();
    units.dedup();
    let mut x = String::new();
    let _ = writeln!(x, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>");
    let _ = writeln!(x, "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"{model}\" guid=\"{guid}\" variableNamingConvention=\"flat\">");
    let _ = writeln!(x, "  <CoSimulation modelIdentifier=\"{model}\" canGetAndSetFMUstate=\"true\" canSerializeFMUstate=\"true\" canHandleVariableCommunicationStepSize=\"true\"/>");
    let _ = writeln!(x, "  <UnitDefinitions>");
    for u in &units {
        let _ = writeln!(x, "    <Unit name=\"{u}\"/>");
    }
    let _ = writeln!(x, "  </UnitDefinitions>");
    let _ = writeln!(x, "  <ModelVariables>");
    let mut outputs = Vec::new();
    for (i, (var, r)) in vars.iter().zip(&vr).enumerate() {
        let (cz, extra) = match var.cz {
            Cz::Input if var.ty != Ty::Real => ("input", " variability=\"discrete\""),
            Cz::Input => ("input", ""),
            Cz::Output => ("output", " variability=\"discrete\""),
            Cz::Parameter => ("parameter", " variability=\"fixed\""),
        };
        if var.cz == Cz::Output {
            outputs.push(i + 1);
        }
        let unit = var
            .unit
            .map(|u| format!(" unit=\"{u}\""))
            .unwrap_or_default();
        let start = if var.start.is_empty() {
            String::new()
        } else {
            format!(" start=\"{}\"", var.start)
        };
        let ty = match var.ty {
            Ty::Real => format!("<Real{unit}{start}/>"),
            Ty::Integer => format!("<Integer{start}/>"),
            Ty::Boolean => format!("<Boolean{start}/>"),
        };
        let _ = writeln!(x, "    <ScalarVariable name=\"{}\" valueReference=\"{r}\" causality=\"{cz}\"{extra}>{ty}</ScalarVariable>", var.name);
    }
    let _ = writeln!(x, "  </ModelVariables>\n  <ModelStructure>\n    <Outputs>");
    for o in &outputs {
        let _ = writeln!(x, "      <Unknown index=\"{o}\"/>");
    }
    let _ = writeln!(x, "    </Outputs>\n    <InitialUnknowns>");
    for o in &outputs {
        let _ = writeln!(x, "      <Unknown index=\"{o}\"/>");
    }
    let _ = writeln!(
        x,
        "    </InitialUnknowns>\n  </ModelStructure>\n</fmiModelDescription>"
    );
    x
}

/// Compiles one stand-in model and packs it as `<dir>/<model>.fmu`.
pub fn build_standin(dir: &Path, model: &str, define: &str, vars: &[Var]) -> PathBuf {
    let guid = format!("{{cradle-standin-{model}}}");
    let work = dir.join(format!("{model}-build"));
    std::fs::create_dir_all(&work).unwrap();
    std::fs::write(work.join("vars.h"), header(vars, &guid)).unwrap();
    let so = work.join(format!("{model}.so"));
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/master_support/standin.c");
    let status = Command::new("cc")
        .args([
            "-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Werror", "-o",
        ])
        .arg(&so)
        .arg(format!("-D{define}"))
        .arg("-I")
        .arg(&work)
        .arg(&src)
        .arg("-lm")
        .status()
        .expect("the system C compiler `cc` is needed for these tests");
    assert!(status.success(), "cc failed on {}", src.display());
    let fmu = dir.join(format!("{model}.fmu"));
    let f = std::fs::File::create(&fmu).unwrap();
    let mut zip = zip::ZipWriter::new(f);
    let opts = zip::write::SimpleFileOptions::default();
    zip.start_file("modelDescription.xml", opts).unwrap();
    zip.write_all(model_description(model, vars, &guid).as_bytes())
        .unwrap();
    zip.start_file(format!("binaries/linux64/{model}.so"), opts)
        .unwrap();
    zip.write_all(&std::fs::read(&so).unwrap()).unwrap();
    zip.finish().unwrap();
    fmu
}

/// Where the real FMUs are: $CRADLE_FMU_DIR, else <workspace>/target/fmus (`make fmus`).
pub fn real_fmu_dir() -> PathBuf {
    std::env::var_os("CRADLE_FMU_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/fmus"))
}

/// The components of `scenarios/system.ssd` with every FMU taken from `dir` (the packed
/// FMUs, [`real_fmu_dir`]), as `SystemModel::load` takes them.
pub fn packed_sources(dir: &Path) -> Vec<(String, PathBuf)> {
    let file = |c: &str| match c {
        "couch" => "Couch.fmu",
        "xray" => "XRay.fmu",
        "anatomy" => "Anatomy.fmu",
        "controller" => "Controller.fmu",
        _ => "Membrane.fmu",
    };
    ["couch", "xray", "anatomy", "controller"]
        .map(String::from)
        .into_iter()
        .chain((1..=8).map(|i| format!("membrane_{i}")))
        .map(|n| {
            let p = dir.join(file(&n));
            assert!(
                p.is_file(),
                "{} is missing: run `make fmus` or set CRADLE_FMU_DIR",
                p.display()
            );
            (n, p)
        })
        .collect()
}

fn component(name: &str, source: &str, params: &str) -> String {
    format!("      <ssd:Component name=\"{name}\" type=\"application/x-fmu-sharedlibrary\" source=\"{source}\">{params}</ssd:Component>\n")
}

/// A stand-in system in `dir`: real couch and X-ray, stand-in anatomy, controller and eight
/// membranes, wired like scenarios/system.ssd (plus the compression echo). Returns the .ssd.
pub fn standin_system(dir: &Path) -> PathBuf {
    let real = real_fmu_dir();
    for f in ["Couch.fmu", "XRay.fmu"] {
        let src = real.join(f);
        assert!(
            src.is_file(),
            "{} is missing: run `make fmus` or set CRADLE_FMU_DIR",
            src.display()
        );
        std::fs::copy(&src, dir.join(f)).unwrap();
    }
    build_standin(dir, "Anatomy", "MODEL_ANATOMY", &anatomy_vars());
    build_standin(dir, "Membrane", "MODEL_MEMBRANE", &membrane_vars());
    build_standin(dir, "Controller", "MODEL_CONTROLLER", &controller_vars());
    let ssd = dir.join("system.ssd");
    std::fs::write(&ssd, standin_ssd(&[])).unwrap();
    ssd
}

/// The stand-in `.ssd` text; `extra` connections (start, end) are appended (for error tests).
pub fn standin_ssd(extra: &[(&str, &str)]) -> String {
    let mut c = String::new();
    c += &component("couch", "Couch.fmu", "");
    // The X-ray's `measure` and the controller's `kill_switch` inputs are not connected:
    // bound to their start values, as scenarios/system.ssd does (an input neither connected
    // nor bound is an error).
    c += &component("xray", "XRay.fmu", "<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version=\"1.0\" name=\"imaging\"><ssv:Parameters><ssv:Parameter name=\"measure\"><ssv:Boolean value=\"true\"/></ssv:Parameter></ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>");
    c += &component("anatomy", "Anatomy.fmu", "");
    c += &component("controller", "Controller.fmu", "<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version=\"1.0\" name=\"operator\"><ssv:Parameters><ssv:Parameter name=\"kill_switch\"><ssv:Boolean value=\"false\"/></ssv:Parameter></ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>");
    for i in 1..=8 {
        let set = if i <= 6 { 1 } else { 2 };
        let p = format!("<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version=\"1.0\" name=\"p\"><ssv:Parameters><ssv:Parameter name=\"set\"><ssv:Integer value=\"{set}\"/></ssv:Parameter></ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>");
        c += &component(&format!("membrane_{i}"), "Membrane.fmu", &p);
    }
    let mut k: Vec<(String, String)> = Vec::new();
    let mut link = |a: String, b: String| k.push((a, b));
    for a in AXES {
        link(
            format!("controller.couch_command_{a}"),
            format!("couch.command_{a}"),
        );
        link(format!("couch.achieved_{a}"), format!("anatomy.couch_{a}"));
        link(
            format!("couch.achieved_{a}"),
            format!("controller.couch_{a}"),
        );
        for r in ROIS {
            link(format!("anatomy.{r}_{a}"), format!("xray.true_{r}_{a}"));
            link(
                format!("xray.measured_{r}_{a}"),
                format!("controller.measured_{r}_{a}"),
            );
        }
    }
    for r in ROIS {
        link(format!("xray.valid_{r}"), format!("controller.valid_{r}"));
    }
    for i in 1..=8 {
        let m = format!("membrane_{i}");
        link(format!("controller.piston_{i}"), format!("{m}.piston"));
        link(
            format!("anatomy.compression_{i}"),
            format!("{m}.compression"),
        );
        for (o, inp) in [
            ("force", "force"),
            ("stiffness", "stiffness"),
            ("free_deflection", "free_deflection"),
            ("sphere_curvature", "sphere_curvature"),
            ("evaluated_compression", "evaluated_compression"),
        ] {
            link(format!("{m}.{o}"), format!("anatomy.{inp}_{i}"));
        }
        link(format!("{m}.force"), format!("controller.force_{i}"));
    }
    for (a, b) in extra {
        link(a.to_string(), b.to_string());
    }
    let mut conns = String::new();
    for (a, b) in &k {
        let (se, sc) = a.split_once('.').unwrap();
        let (ee, ec) = b.split_once('.').unwrap();
        let _ = writeln!(conns, "      <ssd:Connection startElement=\"{se}\" startConnector=\"{sc}\" endElement=\"{ee}\" endConnector=\"{ec}\"/>");
    }
    format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<ssd:SystemStructureDescription xmlns:ssd=\"http://ssp-standard.org/SSP1/SystemStructureDescription\" xmlns:ssc=\"http://ssp-standard.org/SSP1/SystemStructureCommon\" xmlns:ssv=\"http://ssp-standard.org/SSP1/SystemStructureParameterValues\" version=\"1.0\" name=\"standin\">\n  <ssd:System name=\"standin\">\n    <ssd:Elements>\n{c}    </ssd:Elements>\n    <ssd:Connections>\n{conns}    </ssd:Connections>\n  </ssd:System>\n</ssd:SystemStructureDescription>\n"
    )
}

/// A scenario table in `dir` (header + rows).
pub fn write_scenarios(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("scenarios.csv");
    std::fs::write(&p, text).unwrap();
    p
}

/// scenarios/system.ssd, with its FMU sources pointing at the real FMUs ([`real_fmu_dir`]),
/// written into `dir`.
pub fn real_system(dir: &Path) -> PathBuf {
    let real = real_fmu_dir();
    assert!(
        real.join("Anatomy.fmu").is_file(),
        "{} has no FMUs: run `make fmus` or set CRADLE_FMU_DIR",
        real.display()
    );
    let ssd = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/system.ssd");
    let text = std::fs::read_to_string(ssd).unwrap();
    let moved = text.replace(
        "source=\"../target/fmus/",
        &format!("source=\"{}/", real.canonicalize().unwrap().display()),
    );
    assert_ne!(
        moved, text,
        "system.ssd names its FMUs as ../target/fmus/*.fmu"
    );
    let out = dir.join("system.ssd");
    std::fs::write(&out, moved).unwrap();
    out
}

/// Every file under `out` but run.json and index.html (which record how a run was made: a
/// resume, shards, the command line), by path relative to it, with its bytes; hidden entries
/// included, so that a left-over staging folder or journal is a difference.
pub fn result_files(out: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files = Vec::new();
    let mut todo = vec![out.to_path_buf()];
    while let Some(dir) = todo.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                todo.push(p);
            } else if !["run.json", "index.html"]
                .contains(&p.file_name().unwrap().to_str().unwrap())
            {
                let rel = p.strip_prefix(out).unwrap().to_string_lossy().into_owned();
                files.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    files.sort();
    files
}

/// `cradle run --system ssd --scenarios scenarios --out out` on `threads` threads, without
/// plots or the FMU cache.
pub fn run_cradle(ssd: &Path, scenarios: &Path, out: &Path, threads: u32) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_cradle"))
        .args(["run", "--no-plots", "--no-fmu-cache", "--threads"])
        .arg(threads.to_string())
        .arg("--system")
        .arg(ssd)
        .arg("--scenarios")
        .arg(scenarios)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// The data rows of a results CSV (the `#` provenance lines name the FMUs, which differ).
pub fn data_rows(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(str::to_string)
        .collect()
}

/// scenarios/smoke.csv.
pub fn smoke_csv() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/smoke.csv")
}

/// `cradle <args>` with each (flag, path) pair appended, run to its end.
pub fn cradle_flags(args: &[&str], paths: &[(&str, &Path)]) -> std::process::Output {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_cradle"));
    c.args(args);
    for (flag, p) in paths {
        c.arg(flag).arg(p);
    }
    c.output().unwrap()
}
