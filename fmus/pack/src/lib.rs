//! Packages a built FMU shared library into a `.fmu` archive.
//!
//! Flow: dlopen the library -> ask it for its modelDescription.xml
//! (`cradle_model_description`) -> parse and validate it -> check that every FMI 2.0 CS
//! function is exported -> let it write its resources (`cradle_write_resources`) into a
//! temporary folder -> generate `documentation/index.html` from the description -> write the
//! zip. The archive is reproducible: entries sorted by name, timestamps 1980-01-01 00:00,
//! permissions 0644 (files) / 0755 (folders), deflate; the same inputs give the same bytes.
//! It is written to a temporary file in the output folder and renamed into place.

use anyhow::{bail, Context, Result};
use modeldesc::{ModelDescription, ScalarVariable, VariableType};
use std::collections::BTreeMap;
use std::ffi::{c_char, c_int, CString};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Every function a FMI 2.0 Co-Simulation FMU must export.
pub const FMI2_CS_FUNCTIONS: &[&str] = &[
    "fmi2GetTypesPlatform",
    "fmi2GetVersion",
    "fmi2SetDebugLogging",
    "fmi2Instantiate",
    "fmi2FreeInstance",
    "fmi2SetupExperiment",
    "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode",
    "fmi2Terminate",
    "fmi2Reset",
    "fmi2GetReal",
    "fmi2GetInteger",
    "fmi2GetBoolean",
    "fmi2GetString",
    "fmi2SetReal",
    "fmi2SetInteger",
    "fmi2SetBoolean",
    "fmi2SetString",
    "fmi2GetFMUstate",
    "fmi2SetFMUstate",
    "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize",
    "fmi2SerializeFMUstate",
    "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative",
    "fmi2SetRealInputDerivatives",
    "fmi2GetRealOutputDerivatives",
    "fmi2DoStep",
    "fmi2CancelStep",
    "fmi2GetStatus",
    "fmi2GetRealStatus",
    "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus",
    "fmi2GetStringStatus",
];

/// FMI 2.0 platform folder of the binary.
pub const PLATFORM: &str = "linux64";

/// What [`pack`] produced.
#[derive(Debug, Clone)]
pub struct Packed {
    pub path: PathBuf,
    pub model_name: String,
    pub model_identifier: String,
    pub entries: Vec<String>,
    pub bytes: u64,
}

type DescribeFn = unsafe extern "C" fn(*mut c_char, usize) -> usize;
type ResourcesFn = unsafe extern "C" fn(*const c_char) -> c_int;

/// The library's modelDescription.xml, parsed and checked, and its resources written to `resources`.
fn query_library(lib_path: &Path, resources: &Path) -> Result<(String, ModelDescription)> {
    if !lib_path.is_file() {
        bail!("library {} does not exist (build the FMU crate first, e.g. cargo build --release -p couch-fmu)", lib_path.display());
    }
    // SAFETY: loading runs the library's initializers; a cradle FMU has none beyond Rust's.
    let lib = unsafe { libloading::Library::new(lib_path) }
        .with_context(|| format!("cannot load library {}", lib_path.display()))?;
    let sym = |name: &str| -> Result<()> {
        // SAFETY: only looked up, not called.
        unsafe { lib.get::<*const ()>(name.as_bytes()) }.map(|_| ()).map_err(|_| {
            anyhow::anyhow!(
                "{} does not export {name}: is it a cradle FMU built with fmu_runtime::export_fmu!?",
                lib_path.display()
            )
        })
    };
    sym("cradle_model_description")?;
    // SAFETY: the symbol is the runtime's `cradle_model_description(buf, len) -> usize`.
    let xml = unsafe {
        let describe: libloading::Symbol<DescribeFn> = lib.get(b"cradle_model_description")?;
        let n = describe(std::ptr::null_mut(), 0);
        if n == 0 {
            bail!("{}: cradle_model_description returned no XML (the model's description could not be generated; see the message above)", lib_path.display());
        }
        let mut buf = vec![0u8; n + 1];
        let m = describe(buf.as_mut_ptr() as *mut c_char, buf.len());
        if m != n {
            bail!(
                "{}: cradle_model_description changed its length between calls ({n}, then {m})",
                lib_path.display()
            );
        }
        buf.truncate(n);
        String::from_utf8(buf)
            .with_context(|| format!("{}: modelDescription.xml is not UTF-8", lib_path.display()))?
    };
    let md = ModelDescription::from_xml(&xml).map_err(|e| {
        anyhow::anyhow!(
            "{}: modelDescription.xml is invalid: {e}",
            lib_path.display()
        )
    })?;
    let violations = modeldesc::validate(&md);
    if !violations.is_empty() {
        let list: Vec<String> = violations.iter().map(|v| v.to_string()).collect();
        bail!(
            "{}: modelDescription.xml breaks FMI 2.0 ({} problems): {}",
            lib_path.display(),
            list.len(),
            list.join("; ")
        );
    }
    if md.co_simulation.is_none() {
        bail!(
            "{}: modelDescription.xml has no CoSimulation element",
            lib_path.display()
        );
    }
    let missing: Vec<&str> = FMI2_CS_FUNCTIONS
        .iter()
        .copied()
        .filter(|f| sym(f).is_err())
        .collect();
    if !missing.is_empty() {
        bail!(
            "{} does not export {} FMI 2.0 functions: {}",
            lib_path.display(),
            missing.len(),
            missing.join(", ")
        );
    }
    sym("cradle_write_resources")?;
    let dir = CString::new(
        resources
            .to_str()
            .context("temporary folder path is not UTF-8")?,
    )?;
    // SAFETY: the runtime's `cradle_write_resources(dir) -> int`.
    let rc = unsafe {
        let write: libloading::Symbol<ResourcesFn> = lib.get(b"cradle_write_resources")?;
        write(dir.as_ptr())
    };
    if rc != 0 {
        bail!(
            "{}: cradle_write_resources failed with code {rc} (see the message above)",
            lib_path.display()
        );
    }
    Ok((xml, md))
}

fn collect_files(root: &Path, prefix: &str, out: &mut BTreeMap<String, Vec<u8>>) -> Result<()> {
    let mut entries: Vec<_> = std::fs::read_dir(root)
        .with_context(|| format!("cannot read {}", root.display()))?
        .collect::<std::io::Result<_>>()?;
    entries.sort_by_key(|e| e.file_name());
    for e in entries {
        let name = e
            .file_name()
            .into_string()
            .map_err(|n| anyhow::anyhow!("resource file name {n:?} is not UTF-8"))?;
        let path = e.path();
        let rel = format!("{prefix}{name}");
        if e.file_type()?.is_dir() {
            collect_files(&path, &format!("{rel}/"), out)?;
        } else {
            out.insert(
                rel,
                std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?,
            );
        }
    }
    Ok(())
}

/// How an archive entry is stored: the shared library uncompressed ("stored"), everything
/// else deflated (the two methods FMI 2.0 section 2.3 allows). The binary is what every
/// importer unpacks on every load, and it is most of the archive (2.8 MB of the Controller
/// FMU's 3.0 MB); inflating it was the largest part of `cradle`'s loading time (about 22 ms
/// of the five FMUs' ~35 ms, perf, session 6). Stored, it costs a copy; the archive grows
/// from ~1.2 MB to ~3.2 MB, which no one reads more than once.
pub fn compression_of(name: &str) -> zip::CompressionMethod {
    if name.starts_with("binaries/") {
        zip::CompressionMethod::Stored
    } else {
        zip::CompressionMethod::Deflated
    }
}

/// Packs `lib_path` into `<out_dir>/<modelName>.fmu`.
pub fn pack(lib_path: &Path, out_dir: &Path) -> Result<Packed> {
    let res_dir =
        tempfile::tempdir().context("cannot create a temporary folder for the resources")?;
    let (xml, md) = query_library(lib_path, res_dir.path())?;
    let id = md
        .co_simulation
        .as_ref()
        .expect("checked")
        .model_identifier
        .clone();

    let mut files: BTreeMap<String, Vec<u8>> = BTreeMap::new();
    files.insert("modelDescription.xml".into(), xml.into_bytes());
    let binary =
        std::fs::read(lib_path).with_context(|| format!("cannot read {}", lib_path.display()))?;
    files.insert(format!("binaries/{PLATFORM}/{id}.so"), binary);
    collect_files(res_dir.path(), "resources/", &mut files)?;
    files.insert(
        "documentation/index.html".into(),
        documentation(&md).into_bytes(),
    );

    // Every parent folder gets its own entry; folders sort before their content ("a/" < "a/b").
    let mut entries: BTreeMap<String, Option<&[u8]>> = BTreeMap::new();
    for (name, data) in &files {
        let mut end = 0;
        while let Some(i) = name[end..].find('/') {
            end += i + 1;
            entries.insert(name[..end].to_string(), None);
        }
        entries.insert(name.clone(), Some(data));
    }

    std::fs::create_dir_all(out_dir)
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    let target = out_dir.join(format!("{}.fmu", md.model_name));
    let tmp = tempfile::Builder::new()
        .prefix(".fmu-pack-")
        .tempfile_in(out_dir)
        .with_context(|| format!("cannot create a temporary file in {}", out_dir.display()))?;
    {
        let mut zip = zip::ZipWriter::new(tmp.as_file());
        let base = zip::write::SimpleFileOptions::default()
            .last_modified_time(zip::DateTime::default())
            .large_file(false);
        for (name, data) in &entries {
            match data {
                None => zip.add_directory(name.as_str(), base.unix_permissions(0o755))?,
                Some(d) => {
                    zip.start_file(
                        name.as_str(),
                        base.compression_method(compression_of(name))
                            .unix_permissions(0o644),
                    )?;
                    zip.write_all(d)?;
                }
            }
        }
        zip.finish().context("cannot finish the zip archive")?;
    }
    tmp.as_file().sync_all()?;
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(tmp.path(), std::fs::Permissions::from_mode(0o644))?;
    let bytes = tmp.as_file().metadata()?.len();
    tmp.persist(&target)
        .with_context(|| format!("cannot move the archive to {}", target.display()))?;
    Ok(Packed {
        path: target,
        model_name: md.model_name.clone(),
        model_identifier: id,
        entries: entries.into_keys().collect(),
        bytes,
    })
}

fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

fn num(v: Option<f64>) -> String {
    v.map(|x| format!("{x}")).unwrap_or_default()
}

/// (type, unit, display unit, start, min, max) of a variable, as text.
fn columns(v: &ScalarVariable) -> [String; 6] {
    match &v.var_type {
        VariableType::Real { attrs, start, .. } => [
            "Real".into(),
            attrs.unit.clone().unwrap_or_default(),
            attrs.display_unit.clone().unwrap_or_default(),
            num(*start),
            num(attrs.min),
            num(attrs.max),
        ],
        VariableType::Integer { attrs, start, .. } => [
            "Integer".into(),
            String::new(),
            String::new(),
            start.map(|x| x.to_string()).unwrap_or_default(),
            attrs.min.map(|x| x.to_string()).unwrap_or_default(),
            attrs.max.map(|x| x.to_string()).unwrap_or_default(),
        ],
        VariableType::Boolean { start, .. } => [
            "Boolean".into(),
            String::new(),
            String::new(),
            start.map(|x| x.to_string()).unwrap_or_default(),
            String::new(),
            String::new(),
        ],
        VariableType::String { start, .. } => [
            "String".into(),
            String::new(),
            String::new(),
            start.clone().unwrap_or_default(),
            String::new(),
            String::new(),
        ],
        VariableType::Enumeration {
            start,
            min,
            max,
            declared_type,
            ..
        } => [
            format!("Enumeration {declared_type}"),
            String::new(),
            String::new(),
            start.map(|x| x.to_string()).unwrap_or_default(),
            min.map(|x| x.to_string()).unwrap_or_default(),
            max.map(|x| x.to_string()).unwrap_or_default(),
        ],
    }
}

/// `documentation/index.html`: the description as a page (no dates: reproducible).
pub fn documentation(md: &ModelDescription) -> String {
    let mut h = String::new();
    let name = esc(&md.model_name);
    h.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    h.push_str(&format!("<title>{name}</title>\n"));
    h.push_str("<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:.25em .5em;text-align:left;vertical-align:top}th{background:#eee}td.n{text-align:right;font-family:monospace}</style>\n");
    h.push_str("</head>\n<body>\n");
    h.push_str(&format!("<h1>{name}</h1>\n"));
    if let Some(d) = &md.description {
        h.push_str(&format!("<p>{}</p>\n", esc(d)));
    }
    h.push_str("<table>\n");
    let cs = md.co_simulation.as_ref();
    let mut row =
        |k: &str, v: String| h.push_str(&format!("<tr><th>{k}</th><td>{}</td></tr>\n", esc(&v)));
    row("FMI version", format!("{} Co-Simulation", md.fmi_version));
    row(
        "modelIdentifier",
        cs.map(|c| c.model_identifier.clone()).unwrap_or_default(),
    );
    row("GUID", md.guid.clone());
    if let Some(t) = &md.generation_tool {
        row("Generated by", t.clone());
    }
    if let Some(de) = &md.default_experiment {
        row(
            "Default experiment",
            format!(
                "start {} s, stop {} s, step {} s",
                num(de.start_time),
                num(de.stop_time),
                num(de.step_size)
            ),
        );
    }
    h.push_str("</table>\n<h2>Variables</h2>\n<table>\n");
    h.push_str("<tr><th>Name</th><th>Value reference</th><th>Causality</th><th>Variability</th><th>Type</th><th>Unit</th><th>Display unit</th><th>Start</th><th>Min</th><th>Max</th><th>Description</th></tr>\n");
    for v in &md.model_variables {
        let [ty, unit, display, start, min, max] = columns(v);
        h.push_str(&format!(
            "<tr><td><code>{}</code></td><td class=\"n\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td>{}</td></tr>\n",
            esc(&v.name),
            v.value_reference,
            v.causality.as_str(),
            v.variability.as_str(),
            esc(&ty),
            esc(&unit),
            esc(&display),
            esc(&start),
            esc(&min),
            esc(&max),
            esc(v.description.as_deref().unwrap_or(""))
        ));
    }
    h.push_str("</table>\n");
    if !md.unit_definitions.is_empty() {
        h.push_str("<h2>Units</h2>\n<table>\n<tr><th>Unit</th><th>Display units (value<sub>display</sub> = factor &times; value + offset)</th></tr>\n");
        for u in &md.unit_definitions {
            let d: Vec<String> = u
                .display_units
                .iter()
                .map(|d| {
                    if d.offset == 0.0 {
                        format!("{}: factor {}", d.name, d.factor)
                    } else {
                        format!("{}: factor {}, offset {}", d.name, d.factor, d.offset)
                    }
                })
                .collect();
            h.push_str(&format!(
                "<tr><td>{}</td><td>{}</td></tr>\n",
                esc(&u.name),
                esc(&d.join("; "))
            ));
        }
        h.push_str("</table>\n");
    }
    h.push_str("</body>\n</html>\n");
    h
}
