//! `cradle ssp export` ([`export`]): the system's `.ssd` with every component's source
//! rewritten to `resources/<file>`, the FMUs, and one `resources/<scenario>.ssv` per scenario
//! row with the FMU parameters the row sets (SSP's system-level names, `component.variable`),
//! so that another tool can reproduce the row's parameterisation: the scenario's bindings, and
//! the reference poses this master sets at the start of each trial (the X-ray's registration
//! reference and, from the planning step, the controller's planned reference;
//! [`crate::algorithm::reference_bindings`]). The values that change from trial to trial (the
//! seeds, the body offset drawn from the row's distribution) are left out of it: they are the
//! Monte Carlo's, not the row's.
//!
//! `cradle ssp export --plant` writes the variant for masters that do not solve algebraic
//! loops ([`plant`]). Reading an archive is the `ssp` crate's ([`ssp::archive::open`]).

use std::io::Write as _;
use std::path::{Path, PathBuf};

use ssp::archive::{rewrite_sources, SSD_NAME};
use ssp::SystemStructure;

pub mod plant;

/// An SSP parameter set's entries for `bindings`.
fn ssv_parameters(bindings: &[crate::algorithm::Binding]) -> Vec<(String, ssp::ParameterValue)> {
    use crate::execution::Value;
    bindings
        .iter()
        .map(|b| {
            let value = match b.value {
                Value::Real(v) => ssp::ParameterValue::Real {
                    value: v,
                    unit: None,
                },
                Value::Integer(v) => ssp::ParameterValue::Integer(v.into()),
                Value::Boolean(v) => ssp::ParameterValue::Boolean(v),
            };
            (format!("{}.{}", b.component, b.variable), value)
        })
        .collect()
}

/// What `cradle ssp export` writes.
pub struct ExportOptions {
    pub system: PathBuf,
    pub scenarios: PathBuf,
    pub only: Vec<String>,
    pub out: PathBuf,
    /// The plant variant ([`plant`]) with this `Plant.fmu`.
    pub plant: Option<PathBuf>,
}

/// The parameters scenario `s` sets that are the same in every trial (a binding whose value
/// differs between two trials is the Monte Carlo's), and that the FMUs have.
fn row_parameters(
    s: &crate::scenario::Scenario,
    model: &crate::execution::SystemModel,
    plan: &crate::algorithm::Plan,
) -> Vec<crate::algorithm::Binding> {
    use crate::algorithm::{bindings, draw_body_offsets, member_bindings};
    let of_trial = |k: u64| {
        let seed = s.trial_seed(k);
        let offset = draw_body_offsets(seed, &s.body_offset_sd, 1)[0];
        let mut b = bindings(s, seed, 0, &offset);
        for x in &mut b {
            x.component = plan.sequence.rename(&x.component).to_string();
        }
        b.extend(member_bindings(s, seed, &plan.member_names));
        b
    };
    let (a, b) = (of_trial(0), of_trial(1));
    a.into_iter()
        .zip(b)
        // Equal in two trials, and not the body offset (drawn per trial, zero along an axis
        // whose spread is zero).
        .filter(|(x, y)| x == y && !x.variable.starts_with("body_offset_"))
        .map(|(x, _)| x)
        .filter(|x| {
            model
                .components
                .iter()
                .find(|c| c.name == x.component)
                .is_some_and(|c| c.fmu.variable(&x.variable).is_some())
        })
        .collect()
}

/// The `Plant.fmu` of `cradle ssp export --plant`: `given`, else `Plant.fmu` in the folder of
/// the FMU of the system's `anatomy` component; `None` without `--plant`.
pub fn plant_fmu_of(
    system: &Path,
    plant: bool,
    given: Option<&Path>,
) -> Result<Option<PathBuf>, crate::report::RunError> {
    use crate::report::RunError;
    if !plant {
        return Ok(None);
    }
    if let Some(p) = given {
        return Ok(Some(p.to_path_buf()));
    }
    let structure = SystemStructure::load(system).map_err(|e| RunError::Merge(e.to_string()))?;
    let anatomy = structure
        .components
        .iter()
        .find(|c| c.name == crate::algorithm::ANATOMY)
        .ok_or_else(|| {
            RunError::Merge(format!(
                "{}: no component `{}` to put Plant.fmu beside; give --plant-fmu",
                system.display(),
                crate::algorithm::ANATOMY
            ))
        })?;
    let path = structure.fmu_path(anatomy).with_file_name("Plant.fmu");
    if !path.is_file() {
        return Err(RunError::Merge(format!(
            "{}: no such file (the plant FMU beside the anatomy's; `make fmus` builds it, or give \
             --plant-fmu)",
            path.display()
        )));
    }
    Ok(Some(path))
}

/// Writes the archive (atomically: a temporary file beside `out`, renamed at the end); returns
/// what it holds, a line per entry.
pub fn export(o: &ExportOptions) -> Result<Vec<String>, crate::report::RunError> {
    use crate::report::RunError;
    let load_err = |source| RunError::Load {
        system: o.system.clone(),
        source: Box::new(source),
    };
    let scenarios = crate::report::load_only(&o.scenarios, &o.only)?;
    if let Some(s) = scenarios
        .iter()
        .find(|s| s.couch != crate::scenario::CouchVariant::Default)
    {
        return Err(RunError::Merge(format!(
            "scenario `{}` has its own couch FMU (column `couch`): an archive holds one system; \
             export it with that couch as the system's, or leave the row out (--only)",
            s.name
        )));
    }
    let mut model = crate::execution::SystemModel::load_with(&o.system, &[], &Default::default())
        .map_err(load_err)?;
    let mut plan = crate::algorithm::Plan::new(&mut model, Default::default()).map_err(load_err)?;
    for s in &scenarios {
        plan.check_bindings(&model, s).map_err(load_err)?;
    }
    let structure = &model.structure;
    let plant_fmu = match &o.plant {
        None => None,
        Some(p) => Some(fmi_import::Fmu::load(p).map_err(|e| {
            RunError::Merge(format!("{}: cannot load the plant FMU: {e}", p.display()))
        })?),
    };
    let parts = plant_fmu
        .as_ref()
        .map(|f| plant::Parts::new(&model, &plan, f));
    // What every row's parameter set of the plant variant adds (the same for each row).
    let generic = parts
        .as_ref()
        .map(|p| p.generic_master_bindings(structure, &plan, &model));
    let mut components: Vec<(String, PathBuf)> = structure
        .components
        .iter()
        .filter(|c| !parts.as_ref().is_some_and(|p| p.contains(&c.name)))
        .map(|c| (c.name.clone(), structure.fmu_path(c)))
        .collect();
    if let Some(p) = &o.plant {
        components.push((plant::PLANT.to_string(), p.clone()));
    }
    let (files, sources) = fmu_entries(&components);
    let ssd = match &parts {
        None => {
            let text = std::fs::read_to_string(&o.system).map_err(|source| RunError::Io {
                path: o.system.clone(),
                source,
            })?;
            rewrite_sources(&text, &o.system, &sources)
                .map_err(|e| RunError::Merge(e.to_string()))?
        }
        Some(parts) => {
            let entry = &sources.last().expect("the plant's entry").1;
            plant::system(structure, parts, entry, &sources)
                .map_err(|e| RunError::Merge(format!("{}: {e}", o.system.display())))?
        }
    };
    let dir = o
        .out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let io = |source| RunError::Io {
        path: o.out.clone(),
        source,
    };
    std::fs::create_dir_all(dir).map_err(io)?;
    let name = o
        .out
        .file_name()
        .map_or("system.ssp".into(), |f| f.to_string_lossy().into_owned());
    let mut tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}.partial-{}-", std::process::id()))
        .tempfile_in(dir)
        .map_err(io)?;
    let contents = Contents {
        ssd: &ssd,
        files: &files,
        scenarios: &scenarios,
        model: &model,
        plan: &plan,
        parts: parts.as_ref(),
        generic: generic.as_ref(),
    };
    let listing = write_zip(tmp.as_file_mut(), &contents, &io)?;
    fmi_import::csvio::persist_readable(tmp, &o.out).map_err(io)?;
    Ok(listing)
}

/// (file, entry) per FMU file and (component, entry) per component.
type FmuEntries = (Vec<(PathBuf, String)>, Vec<(String, String)>);

/// The archive's entries of the components' FMU files: each file once, under resources/ by
/// its name (the component's name first if two files share one); returns (file, entry) per
/// file and (component, entry) per component.
fn fmu_entries(components: &[(String, PathBuf)]) -> FmuEntries {
    let mut files: Vec<(PathBuf, String)> = Vec::new();
    let mut sources: Vec<(String, String)> = Vec::new();
    for (name, path) in components {
        let (name, path) = (name.clone(), path.clone());
        let entry = match files.iter().find(|(p, _)| *p == path) {
            Some((_, e)) => e.clone(),
            None => {
                let file = path
                    .file_name()
                    .map_or("component.fmu".into(), |f| f.to_string_lossy().into_owned());
                let mut e = format!("resources/{file}");
                if files.iter().any(|(_, x)| *x == e) {
                    e = format!("resources/{name}-{file}");
                }
                files.push((path.clone(), e.clone()));
                e
            }
        };
        sources.push((name, entry));
    }
    (files, sources)
}

/// What the archive holds: the `.ssd` text, the FMU files with their entries, the scenarios,
/// and the system and plan their parameter sets are computed on.
struct Contents<'a> {
    ssd: &'a str,
    files: &'a [(PathBuf, String)],
    scenarios: &'a [crate::scenario::Scenario],
    model: &'a crate::execution::SystemModel,
    plan: &'a crate::algorithm::Plan,
    parts: Option<&'a plant::Parts<'a>>,
    generic: Option<&'a Vec<crate::algorithm::Binding>>,
}

/// Writes the archive into `file`: the `.ssd`, the FMUs (stored: they are zips already) and
/// one `.ssv` parameter set per scenario; returns a line per entry.
fn write_zip(
    file: &mut std::fs::File,
    c: &Contents<'_>,
    io: &dyn Fn(std::io::Error) -> crate::report::RunError,
) -> Result<Vec<String>, crate::report::RunError> {
    use crate::report::RunError;
    let Contents {
        ssd,
        files,
        scenarios,
        model,
        plan,
        parts,
        generic,
    } = *c;
    let mut listing = Vec::new();
    let mut zip = zip::ZipWriter::new(file);
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    let zerr = |e: zip::result::ZipError| io(std::io::Error::other(e));
    zip.start_file(SSD_NAME, options).map_err(zerr)?;
    zip.write_all(ssd.as_bytes()).map_err(io)?;
    listing.push(format!("{SSD_NAME} (the system, sources in resources/)"));
    for (path, entry) in files {
        let bytes = std::fs::read(path).map_err(|source| RunError::Io {
            path: path.clone(),
            source,
        })?;
        // FMUs are zips already.
        zip.start_file(
            entry,
            options.compression_method(zip::CompressionMethod::Stored),
        )
        .map_err(zerr)?;
        zip.write_all(&bytes).map_err(io)?;
        listing.push(format!("{entry} ({})", path.display()));
    }
    for s in scenarios {
        let entry = format!("resources/{}.ssv", s.name);
        let mut params = row_parameters(s, model, plan);
        params.extend(
            crate::algorithm::reference_bindings(model, plan, s).map_err(|e| {
                RunError::Merge(format!(
                    "scenario `{}`: cannot find its reference poses: {e}",
                    s.name
                ))
            })?,
        );
        if let Some(parts) = parts {
            params = parts
                .bindings(&params)
                .map_err(|e| RunError::Merge(format!("scenario `{}`: {e}", s.name)))?;
            params.extend(generic.into_iter().flatten().cloned());
        }
        zip.start_file(&entry, options).map_err(zerr)?;
        zip.write_all(ssp::ssv::parameter_set(&s.name, &ssv_parameters(&params)).as_bytes())
            .map_err(io)?;
        listing.push(format!(
            "{entry} ({} parameters of scenario `{}`)",
            params.len(),
            s.name
        ));
    }
    zip.finish().map_err(zerr)?;
    Ok(listing)
}
