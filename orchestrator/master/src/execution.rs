//! The execution: the loaded system (every FMU of the `.ssd`, its connections resolved to
//! value references once, at load time) and one worker's instances of it.
//!
//! Data flows in two steps. [`SystemModel::load`] reads the `.ssd`, loads each component's
//! FMU (once: workers share the loaded libraries), runs [`ssp::check`] on the
//! wiring, and turns every connection into a [`Link`] from a source slot (a value reference
//! in a component's output cache) to a destination value reference. Variables the observer
//! wants to read are added to the same caches with [`SystemModel::probe`]. Then each worker
//! makes an [`Execution`]: one instance per component. The algorithm drives it through a
//! few verbs: [`Execution::refresh`] (read a component's cached outputs),
//! [`Execution::propagate_into`] (set a component's inputs from the caches of their
//! sources, one `fmi2Set*` call per type), [`Execution::step`], and save/restore of FMU
//! states for the algebraic loop. Names are looked up only here, before the hot loop.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use thiserror::Error;

use fmi_import::{
    BaseType, FmiError, Fmu, FmuState, ImportError, Instance, InstanceOptions, LoadOptions,
};
use ssp::{self as system, ParameterValue, SsdError, SystemStructure};

/// What can go wrong while loading the system.
#[derive(Debug, Error)]
pub enum LoadError {
    #[error(transparent)]
    Ssd(#[from] SsdError),
    #[error("component `{component}`: missing FMU file {}", path.display())]
    MissingFmu { component: String, path: PathBuf },
    #[error("component `{component}`: cannot load FMU {}", path.display())]
    Fmu {
        component: String,
        path: PathBuf,
        source: ImportError,
    },
    #[error("{} ({} problem{} in all)", first, count, if *count == 1 { "" } else { "s" })]
    Wiring { first: String, count: usize },
    #[error("component `{component}`: {message}")]
    Unsupported { component: String, message: String },
    #[error("the system has no component `{0}`, which the master algorithm needs")]
    MissingComponent(String),
    /// An SSP archive that cannot be read.
    #[error("{0}")]
    Archive(String),
}

/// The FMI type of a linked or probed variable (Enumeration is moved as Integer).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Real,
    Integer,
    Boolean,
}

impl Kind {
    fn of(base: BaseType) -> Option<Kind> {
        match base {
            BaseType::Real => Some(Kind::Real),
            BaseType::Integer | BaseType::Enumeration => Some(Kind::Integer),
            BaseType::Boolean => Some(Kind::Boolean),
            BaseType::String => None,
        }
    }
}

/// A place in a component's output cache.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slot {
    pub component: usize,
    pub kind: Kind,
    pub index: usize,
}

/// One connection, resolved: the value in `from` is set into `to_vr` of component `to`.
#[derive(Debug, Clone, Copy)]
pub struct Link {
    pub from: Slot,
    pub to: usize,
    pub to_vr: u32,
}

/// The value references a component's cache holds, per type.
#[derive(Debug, Clone, Default)]
struct Cache<T> {
    vrs: Vec<u32>,
    values: Vec<T>,
}

/// The inputs of a component: destination value references and their source slots.
#[derive(Debug, Clone, Default)]
struct Inputs {
    real_vrs: Vec<u32>,
    real_src: Vec<(usize, usize)>,
    int_vrs: Vec<u32>,
    int_src: Vec<(usize, usize)>,
    bool_vrs: Vec<u32>,
    bool_src: Vec<(usize, usize)>,
}

/// A component of the loaded system.
#[derive(Debug, Clone)]
pub struct ComponentModel {
    pub name: String,
    pub path: PathBuf,
    pub fmu: Fmu,
    /// SHA-256 of the `.fmu` file, lower-case hex.
    pub sha256: String,
    pub guid: String,
    /// Parameter bindings from the `.ssd` (applied at every initialisation).
    pub ssd_parameters: Vec<(String, ParameterValue)>,
    /// The `.ssd` bindings resolved to value references at load time; `ssd_by_name` holds
    /// those set by name (Strings, and any the FMU does not take, so that the initialisation
    /// reports them as setting by name would).
    ssd_init: InitValues,
    ssd_by_name: Vec<(String, ParameterValue)>,
    real: Vec<u32>,
    int: Vec<u32>,
    boolean: Vec<u32>,
    inputs: Inputs,
}

/// The system of the `.ssd` with every FMU loaded and every connection resolved.
#[derive(Debug, Clone)]
pub struct SystemModel {
    pub structure: SystemStructure,
    pub components: Vec<ComponentModel>,
    pub links: Vec<Link>,
    /// Where the instances record each FMI call (a worker of `cradle run --isolate`, so that
    /// its supervisor can say what was running when it died).
    pub breadcrumb: Option<std::sync::Arc<fmi_import::Breadcrumb>>,
}

/// A value to set before initialisation (a parameter, or an input's start value).
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Real(f64),
    Integer(i32),
    Boolean(bool),
}

/// Values to set at initialisation by value reference, one `fmi2Set*` call per type
/// ([`Execution::initialise_with`]). Filled anew for each initialisation, without allocating
/// once the vectors have grown.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct InitValues {
    pub real_vrs: Vec<u32>,
    pub reals: Vec<f64>,
    pub int_vrs: Vec<u32>,
    pub ints: Vec<i32>,
    pub bool_vrs: Vec<u32>,
    pub bools: Vec<bool>,
    /// String values by variable name (the Anatomy FMU's `surface`): set one by one, by name.
    pub strings: Vec<(&'static str, String)>,
}

impl InitValues {
    pub fn clear(&mut self) {
        self.real_vrs.clear();
        self.reals.clear();
        self.int_vrs.clear();
        self.ints.clear();
        self.bool_vrs.clear();
        self.bools.clear();
        self.strings.clear();
    }

    /// Adds `value` for value reference `vr` (its type chooses the list).
    pub fn push(&mut self, vr: u32, value: &Value) {
        match *value {
            Value::Real(v) => {
                self.real_vrs.push(vr);
                self.reals.push(v);
            }
            Value::Integer(v) => {
                self.int_vrs.push(vr);
                self.ints.push(v);
            }
            Value::Boolean(v) => {
                self.bool_vrs.push(vr);
                self.bools.push(v);
            }
        }
    }
}

/// Whether `fmu` declares `canBeInstantiatedOnlyOncePerProcess="true"`.
fn once_per_process(fmu: &Fmu) -> bool {
    fmu.model_description()
        .co_simulation
        .as_ref()
        .is_some_and(|cs| cs.can_be_instantiated_only_once_per_process)
}

impl SystemModel {
    /// Loads the system of `ssd`; `sources` replaces the FMU of named components first
    /// (e.g. a scenario's couch). Every wiring problem is found; the message names the first.
    pub fn load(ssd: &Path, sources: &[(String, PathBuf)]) -> Result<SystemModel, LoadError> {
        Self::load_with(ssd, sources, &LoadOptions::default())
    }

    /// As [`SystemModel::load`], each FMU loaded with `options` (e.g. unpacked into a cache,
    /// [`fmi_import::Unpack::Cache`]).
    pub fn load_with(
        ssd: &Path,
        sources: &[(String, PathBuf)],
        options: &LoadOptions,
    ) -> Result<SystemModel, LoadError> {
        // An SSP archive is unpacked while its FMUs are loaded (they are unpacked again, into
        // the cache or their own folders).
        let (mut structure, archive) = if ssp::is_archive(ssd) {
            let opened = ssp::open(ssd).map_err(|e| match e {
                ssp::SspError::Ssd(e) => LoadError::Ssd(e),
                other => LoadError::Archive(other.to_string()),
            })?;
            (opened.structure.clone(), Some(opened))
        } else {
            (SystemStructure::load(ssd)?, None)
        };
        for (component, path) in sources {
            if structure
                .replace_source(component, path.to_string_lossy().into_owned())
                .is_none()
            {
                return Err(LoadError::MissingComponent(component.clone()));
            }
        }
        // Files of an archive are named as inside it: `X.ssp/resources/Couch.fmu`.
        let inside = |path: &mut PathBuf| {
            if let Some(opened) = &archive {
                if let Ok(rel) = path.strip_prefix(opened.dir()) {
                    *path = ssd.join(rel);
                }
            }
        };
        let mut model = Self::from_structure_with(structure, options).map_err(|mut e| {
            if let LoadError::MissingFmu { path, .. } | LoadError::Fmu { path, .. } = &mut e {
                inside(path);
            }
            e
        })?;
        if archive.is_some() {
            for c in &mut model.components {
                inside(&mut c.path);
            }
            model.structure.base_dir = ssd.to_path_buf();
        }
        Ok(model)
    }

    /// As [`SystemModel::load`], from a structure already read.
    pub fn from_structure(structure: SystemStructure) -> Result<SystemModel, LoadError> {
        Self::from_structure_with(structure, &LoadOptions::default())
    }

    /// As [`SystemModel::load_with`], from a structure already read.
    pub fn from_structure_with(
        structure: SystemStructure,
        options: &LoadOptions,
    ) -> Result<SystemModel, LoadError> {
        let mut components = load_components(&structure, options)?;
        check_once_per_process(&components)?;
        let descriptions: HashMap<String, modeldesc::ModelDescription> = components
            .iter()
            .map(|c| (c.name.clone(), c.fmu.model_description().clone()))
            .collect();
        if let Err(errors) = system::check(&structure, &descriptions) {
            return Err(LoadError::Wiring {
                first: errors[0].to_string(),
                count: errors.len(),
            });
        }
        resolve_ssd_parameters(&mut components);
        let mut model = SystemModel {
            structure,
            components,
            links: Vec::new(),
            breadcrumb: None,
        };
        link(&mut model)?;
        Ok(model)
    }

    /// The index of the component called `name`.
    /// The components whose FMU declares `canBeInstantiatedOnlyOncePerProcess="true"`: while
    /// there is one, the master runs a single worker (one instance of each component in the
    /// process), whatever thread count was asked for. Results do not depend on the count.
    pub fn once_per_process(&self) -> Vec<&str> {
        self.components
            .iter()
            .filter(|c| once_per_process(&c.fmu))
            .map(|c| c.name.as_str())
            .collect()
    }

    /// The number of workers that run `trials` trials of this system in one process when
    /// `requested` are asked for: 1 if any component can be instantiated only once per
    /// process ([`SystemModel::once_per_process`]), else `requested`, at least 1 and at most
    /// one per trial.
    pub fn workers(&self, requested: usize, trials: usize) -> usize {
        if self.once_per_process().is_empty() {
            requested.clamp(1, trials.max(1))
        } else {
            1
        }
    }

    pub fn index(&self, name: &str) -> Result<usize, LoadError> {
        self.components
            .iter()
            .position(|c| c.name == name)
            .ok_or_else(|| LoadError::MissingComponent(name.to_string()))
    }

    /// The value reference `value` is set into when bound to `variable` of component
    /// `component` at initialisation: None if the FMU has no such variable, an error if the
    /// variable's type does not take the value (as setting it by name would report).
    pub fn init_target(
        &self,
        component: usize,
        variable: &str,
        value: &Value,
    ) -> Result<Option<u32>, FmiError> {
        init_target(&self.components[component].fmu, variable, value)
    }

    /// Whether component `name` has a variable `variable`.
    pub fn has_variable(&self, component: usize, variable: &str) -> bool {
        self.components[component].fmu.variable(variable).is_some()
    }

    /// The cache slot of variable `variable` of component `component` (added if new).
    pub fn probe(&mut self, component: &str, variable: &str) -> Result<Slot, LoadError> {
        let ci = self.index(component)?;
        let c = &mut self.components[ci];
        let var = c
            .fmu
            .variable(variable)
            .ok_or_else(|| LoadError::Unsupported {
                component: component.to_string(),
                message: format!("the FMU has no variable `{variable}`"),
            })?;
        let kind = Kind::of(BaseType::of(var)).ok_or_else(|| LoadError::Unsupported {
            component: component.to_string(),
            message: format!("String variable `{variable}` cannot be moved or observed"),
        })?;
        let vr = var.value_reference;
        let list = match kind {
            Kind::Real => &mut c.real,
            Kind::Integer => &mut c.int,
            Kind::Boolean => &mut c.boolean,
        };
        let index = match list.iter().position(|&v| v == vr) {
            Some(i) => i,
            None => {
                list.push(vr);
                list.len() - 1
            }
        };
        Ok(Slot {
            component: ci,
            kind,
            index,
        })
    }

    /// The components that feed `component` and that it feeds (by the connections).
    pub fn neighbours(&self, component: usize) -> (Vec<usize>, Vec<usize>) {
        let mut feeds_it = Vec::new();
        let mut fed_by_it = Vec::new();
        for l in &self.links {
            if l.to == component && !feeds_it.contains(&l.from.component) {
                feeds_it.push(l.from.component);
            }
            if l.from.component == component && !fed_by_it.contains(&l.to) {
                fed_by_it.push(l.to);
            }
        }
        (feeds_it, fed_by_it)
    }
}

/// Loads the FMU of every component of `structure`, once per file.
fn load_components(
    structure: &SystemStructure,
    options: &LoadOptions,
) -> Result<Vec<ComponentModel>, LoadError> {
    let mut fmus: HashMap<String, (Fmu, String)> = HashMap::new();
    let mut components = Vec::new();
    for c in &structure.components {
        let path = structure.fmu_path(c);
        if !path.is_file() {
            return Err(LoadError::MissingFmu {
                component: c.name.clone(),
                path,
            });
        }
        // One load (and one SHA-256) per file: membranes 1..8 share one library.
        let (fmu, sha256) = match fmus.get(&path.to_string_lossy().into_owned()) {
            Some(f) => f.clone(),
            None => {
                let f =
                    Fmu::load_with_options(&path, options).map_err(|source| LoadError::Fmu {
                        component: c.name.clone(),
                        path: path.clone(),
                        source,
                    })?;
                // Of the bytes that were unpacked (read once).
                let sha256 = f.sha256().to_string();
                fmus.insert(
                    path.to_string_lossy().into_owned(),
                    (f.clone(), sha256.clone()),
                );
                (f, sha256)
            }
        };
        components.push(ComponentModel {
            name: c.name.clone(),
            guid: fmu.model_description().guid.clone(),
            path,
            fmu,
            sha256,
            ssd_parameters: c
                .parameters
                .iter()
                .map(|p| (p.name.clone(), p.value.clone()))
                .collect(),
            ssd_init: InitValues::default(),
            ssd_by_name: Vec::new(),
            real: Vec::new(),
            int: Vec::new(),
            boolean: Vec::new(),
            inputs: Inputs::default(),
        });
    }
    Ok(components)
}

/// An FMU that can be instantiated only once per process serves one component only.
fn check_once_per_process(components: &[ComponentModel]) -> Result<(), LoadError> {
    // An FMU that can be instantiated only once per process (FMI 2.0 section 4.3.1: it
    // keeps process-wide state) can serve one component only: a worker instantiates every
    // component at once. [`SystemModel::once_per_process`] limits the workers to one.
    // Compared by content: equal files unpack to one cached folder and one library.
    for (i, c) in components.iter().enumerate() {
        if !once_per_process(&c.fmu) {
            continue;
        }
        if let Some(first) = components[..i].iter().find(|o| o.sha256 == c.sha256) {
            return Err(LoadError::Unsupported {
                component: c.name.clone(),
                message: format!(
                    "its FMU {} declares canBeInstantiatedOnlyOncePerProcess=\"true\" and \
                     component `{}` uses the same FMU: one process cannot hold both instances",
                    c.path.display(),
                    first.name
                ),
            });
        }
    }
    Ok(())
}

/// Each component's `.ssd` parameter values: by value reference where the FMU has a settable
/// variable of that name and type, else by name (strings, and what is reported later).
fn resolve_ssd_parameters(components: &mut [ComponentModel]) {
    for comp in components.iter_mut() {
        for (name, value) in &comp.ssd_parameters {
            let value_of = match value {
                ParameterValue::Real { value, .. } => Some(Value::Real(*value)),
                ParameterValue::Integer(v) => i32::try_from(*v).ok().map(Value::Integer),
                ParameterValue::Boolean(v) => Some(Value::Boolean(*v)),
                ParameterValue::String(_) => None,
            };
            match value_of.and_then(|v| Some((init_target(&comp.fmu, name, &v).ok()??, v))) {
                Some((vr, v)) => comp.ssd_init.push(vr, &v),
                None => comp.ssd_by_name.push((name.clone(), value.clone())),
            }
        }
    }
}

/// The model's links: each connection of its structure as a source slot and the input it
/// feeds.
fn link(model: &mut SystemModel) -> Result<(), LoadError> {
    let connections = model.structure.connections.clone();
    for conn in &connections {
        let (Some(se), Some(ee)) = (&conn.start_element, &conn.end_element) else {
            return Err(LoadError::Unsupported {
                component: conn.start(),
                message: "connections to system connectors are not supported by the master".into(),
            });
        };
        let from = model.probe(se, &conn.start_connector)?;
        let to = model.index(ee)?;
        let var = model.components[to]
            .fmu
            .variable(&conn.end_connector)
            .expect("checked by system::check");
        let to_vr = var.value_reference;
        let ins = &mut model.components[to].inputs;
        let src = (from.component, from.index);
        match from.kind {
            Kind::Real => {
                ins.real_vrs.push(to_vr);
                ins.real_src.push(src)
            }
            Kind::Integer => {
                ins.int_vrs.push(to_vr);
                ins.int_src.push(src)
            }
            Kind::Boolean => {
                ins.bool_vrs.push(to_vr);
                ins.bool_src.push(src)
            }
        }
        model.links.push(Link { from, to, to_vr });
    }
    Ok(())
}

fn init_target(fmu: &Fmu, variable: &str, value: &Value) -> Result<Option<u32>, FmiError> {
    let Some(var) = fmu.variable(variable) else {
        return Ok(None);
    };
    let actual = BaseType::of(var);
    let (ok, expected) = match value {
        Value::Real(_) => (actual == BaseType::Real, BaseType::Real),
        Value::Integer(_) => (
            matches!(actual, BaseType::Integer | BaseType::Enumeration),
            BaseType::Integer,
        ),
        Value::Boolean(_) => (actual == BaseType::Boolean, BaseType::Boolean),
    };
    if !ok {
        return Err(FmiError::WrongType {
            name: variable.to_string(),
            expected: expected.as_str(),
            actual: actual.as_str(),
        });
    }
    Ok(Some(var.value_reference))
}

/// One live instance with its caches.
struct Live {
    instance: Instance,
    real: Cache<f64>,
    int: Cache<i32>,
    boolean: Cache<bool>,
}

/// One worker's instances of the system, instantiated once and reset between trials.
pub struct Execution<'m> {
    pub model: &'m SystemModel,
    live: Vec<Live>,
    buf_real: Vec<f64>,
    buf_int: Vec<i32>,
    buf_bool: Vec<bool>,
    /// The component whose last call was refused and its `status` output read after the
    /// refusal ([`Execution::refusal`]).
    refused: Option<(usize, Call, Option<i32>)>,
}

/// The call of a component that was refused ([`Execution::refusal`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Call {
    /// One of the initialisation's calls (reset to fmi2ExitInitializationMode).
    Initialisation,
    /// fmi2DoStep.
    DoStep,
    /// Reading the outputs (fmi2Get*, the direct-feedthrough update).
    GetOutputs,
}

/// A refused call: the component, the FMU's kind, the call and its `status` output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Refusal<'m> {
    pub component: &'m str,
    pub model: crate::outcome::ModelKind,
    pub call: Call,
    pub status: Option<i32>,
}

/// A failed FMI call, naming the component.
#[derive(Debug, Error)]
#[error("component `{component}`")]
pub struct StepError {
    pub component: String,
    #[source]
    pub source: FmiError,
}

impl SystemModel {
    /// The first component whose FMU returned fmi2Fatal, with the call ("fmi2DoStep of
    /// instance 'couch'"): no further call to it may be made in this process.
    pub fn fatal(&self) -> Option<(String, String)> {
        self.components
            .iter()
            .find_map(|c| c.fmu.fatal().map(|call| (c.name.clone(), call)))
    }
}

impl<'m> Execution<'m> {
    /// Whether one of this execution's own instances returned fmi2Fatal.
    pub fn saw_fatal(&self) -> bool {
        self.live
            .iter()
            .any(|l| l.instance.mode() == fmi_import::Mode::Fatal)
    }

    /// Instantiates every component (instance name = component name).
    pub fn new(model: &'m SystemModel) -> Result<Execution<'m>, StepError> {
        let mut live = Vec::with_capacity(model.components.len());
        for c in &model.components {
            let instance = c
                .fmu
                .instantiate(
                    &c.name,
                    InstanceOptions {
                        breadcrumb: model.breadcrumb.clone(),
                        ..InstanceOptions::default()
                    },
                )
                .map_err(|source| StepError {
                    component: c.name.clone(),
                    source,
                })?;
            live.push(Live {
                instance,
                real: Cache {
                    vrs: c.real.clone(),
                    values: vec![0.0; c.real.len()],
                },
                int: Cache {
                    vrs: c.int.clone(),
                    values: vec![0; c.int.len()],
                },
                boolean: Cache {
                    vrs: c.boolean.clone(),
                    values: vec![false; c.boolean.len()],
                },
            });
        }
        Ok(Execution {
            model,
            live,
            buf_real: Vec::new(),
            buf_int: Vec::new(),
            buf_bool: Vec::new(),
            refused: None,
        })
    }

    /// The component whose last fmi2ExitInitializationMode, fmi2DoStep or read of outputs
    /// was refused, with the value of its Integer output `status` read right after the refusal
    /// (`None` if it has none or it cannot be read): the FMU's own word for why (cradle's FMUs
    /// document the values). FMI 2.0 allows reading values after fmi2Discard and, for
    /// diagnosis, after fmi2Error. Taken: the next call returns `None` until another refusal.
    pub fn refusal(&mut self) -> Option<Refusal<'m>> {
        let model = self.model;
        self.refused.take().map(|(c, call, status)| {
            let comp = &model.components[c];
            Refusal {
                component: comp.name.as_str(),
                model: crate::outcome::ModelKind::of(&comp.fmu.model_description().model_name),
                call,
                status,
            }
        })
    }

    /// Records that component `c`'s `call` was refused, with its `status` output.
    #[cold]
    fn refused(&mut self, c: usize, call: Call) {
        let inst = &mut self.live[c].instance;
        let status = match inst.mode() {
            fmi_import::Mode::Fatal => None,
            _ => inst.get_integer("status").ok(),
        };
        self.refused = Some((c, call, status));
    }

    fn err(&self, c: usize) -> impl Fn(FmiError) -> StepError + '_ {
        move |source| StepError {
            component: self.model.components[c].name.clone(),
            source,
        }
    }

    /// Starts measuring the time spent inside FMU code, on every instance (see
    /// [`Instance::enable_timing`]): the master's own time is the rest.
    pub fn enable_timing(&mut self) {
        for l in &mut self.live {
            l.instance.enable_timing();
        }
    }

    /// The time spent inside FMU code since [`Execution::enable_timing`], over all instances.
    pub fn fmu_time(&self) -> std::time::Duration {
        self.live.iter().filter_map(|l| l.instance.fmu_time()).sum()
    }

    /// The instance of component `c` (for by-name access outside the hot loop).
    pub fn instance(&mut self, c: usize) -> &mut Instance {
        &mut self.live[c].instance
    }

    /// Initialises component `c`: setup (start 0, no stop time), enter initialisation, the
    /// `.ssd`'s bindings (resolved at load time), then `values` by value reference
    /// ([`InitValues`]; one `fmi2Set*` call per type for each), exit initialisation; then
    /// reads its cache. A component that has run before is reset first. The `.ssd`'s
    /// bindings are set first, so a value of `values` for the same variable wins.
    pub fn initialise_with(&mut self, c: usize, values: &InitValues) -> Result<(), StepError> {
        let r = self.initialise_inner(c, values);
        if r.is_err() {
            self.refused(c, Call::Initialisation);
        }
        r
    }

    fn initialise_inner(&mut self, c: usize, values: &InitValues) -> Result<(), StepError> {
        let model = self.model;
        let comp = &model.components[c];
        let e = |source| StepError {
            component: comp.name.clone(),
            source,
        };
        let inst = &mut self.live[c].instance;
        if inst.mode() != fmi_import::Mode::Instantiated {
            inst.reset().map_err(e)?;
        }
        inst.setup_experiment(None, 0.0, None).map_err(e)?;
        inst.enter_initialization_mode().map_err(e)?;
        let set = |inst: &mut Instance, v: &InitValues| -> Result<(), FmiError> {
            if !v.real_vrs.is_empty() {
                inst.set_real_vr(&v.real_vrs, &v.reals)?;
            }
            if !v.int_vrs.is_empty() {
                inst.set_integer_vr(&v.int_vrs, &v.ints)?;
            }
            if !v.bool_vrs.is_empty() {
                inst.set_boolean_vr(&v.bool_vrs, &v.bools)?;
            }
            for (name, value) in &v.strings {
                inst.set_string(name, value)?;
            }
            Ok(())
        };
        set(inst, &comp.ssd_init).map_err(e)?;
        for (name, value) in &comp.ssd_by_name {
            match value {
                ParameterValue::Real { value, .. } => inst.set_real(name, *value),
                ParameterValue::Integer(v) => inst.set_integer(name, *v as i32),
                ParameterValue::Boolean(v) => inst.set_boolean(name, *v),
                ParameterValue::String(v) => inst.set_string(name, v),
            }
            .map_err(e)?;
        }
        set(inst, values).map_err(e)?;
        inst.exit_initialization_mode().map_err(e)?;
        self.refresh(c)
    }

    /// Reads component `c`'s cached outputs (one `fmi2Get*` call per type).
    pub fn refresh(&mut self, c: usize) -> Result<(), StepError> {
        let l = &mut self.live[c];
        let r = (|| {
            if !l.real.vrs.is_empty() {
                l.instance.get_real_vr(&l.real.vrs, &mut l.real.values)?;
            }
            if !l.int.vrs.is_empty() {
                l.instance.get_integer_vr(&l.int.vrs, &mut l.int.values)?;
            }
            if !l.boolean.vrs.is_empty() {
                l.instance
                    .get_boolean_vr(&l.boolean.vrs, &mut l.boolean.values)?;
            }
            Ok(())
        })();
        if r.is_err() {
            self.refused(c, Call::GetOutputs);
        }
        r.map_err(self.err(c))
    }

    /// Sets component `c`'s connected inputs from the caches of their sources.
    pub fn propagate_into(&mut self, c: usize) -> Result<(), StepError> {
        let ins = &self.model.components[c].inputs;
        self.buf_real.clear();
        for &(s, i) in &ins.real_src {
            self.buf_real.push(self.live[s].real.values[i]);
        }
        self.buf_int.clear();
        for &(s, i) in &ins.int_src {
            self.buf_int.push(self.live[s].int.values[i]);
        }
        self.buf_bool.clear();
        for &(s, i) in &ins.bool_src {
            self.buf_bool.push(self.live[s].boolean.values[i]);
        }
        let inst = &mut self.live[c].instance;
        let r = (|| {
            if !ins.real_vrs.is_empty() {
                inst.set_real_vr(&ins.real_vrs, &self.buf_real)?;
            }
            if !ins.int_vrs.is_empty() {
                inst.set_integer_vr(&ins.int_vrs, &self.buf_int)?;
            }
            if !ins.bool_vrs.is_empty() {
                inst.set_boolean_vr(&ins.bool_vrs, &self.buf_bool)?;
            }
            Ok(())
        })();
        r.map_err(self.err(c))
    }

    /// `fmi2DoStep(t, h)` on component `c`, then reads its cache. Time is given as an integer
    /// step count `k` of step `h`, so that `t = k * h` carries no accumulated rounding.
    pub fn step(&mut self, c: usize, k: u64, h: f64) -> Result<(), StepError> {
        let t = k as f64 * h;
        let status = match self.live[c].instance.do_step(t, h) {
            Ok(s) => s,
            Err(e) => {
                self.refused(c, Call::DoStep);
                return Err(self.err(c)(e));
            }
        };
        if status != fmi_import::Status::Ok && status != fmi_import::Status::Warning {
            self.refused(c, Call::DoStep);
            return Err(StepError {
                component: self.model.components[c].name.clone(),
                source: FmiError::Call {
                    function: "fmi2DoStep",
                    status,
                    instance: self.model.components[c].name.clone(),
                    last_message: self.live[c].instance.last_log_message(),
                },
            });
        }
        self.refresh(c)
    }

    /// `fmi2GetFMUstate` of component `c`, reusing `slot` when given (fmi2GetFMUstate with a
    /// non-NULL state updates it in place).
    pub fn save(&mut self, c: usize, slot: &mut Option<FmuState>) -> Result<(), StepError> {
        let inst = &mut self.live[c].instance;
        let r = match slot {
            Some(s) => inst.update_fmu_state(s),
            None => inst.get_fmu_state().map(|s| *slot = Some(s)),
        };
        r.map_err(self.err(c))
    }

    /// `fmi2SetFMUstate` of component `c`.
    pub fn restore(&mut self, c: usize, state: &FmuState) -> Result<(), StepError> {
        self.live[c]
            .instance
            .set_fmu_state(state)
            .map_err(self.err(c))
    }

    /// Frees a saved state.
    pub fn free(&mut self, c: usize, state: FmuState) -> Result<(), StepError> {
        self.live[c]
            .instance
            .free_fmu_state(state)
            .map_err(self.err(c))
    }

    /// The cached value of a Real slot.
    pub fn real(&self, s: Slot) -> f64 {
        debug_assert_eq!(s.kind, Kind::Real);
        self.live[s.component].real.values[s.index]
    }

    /// Overwrites the cached value of a Real slot (what [`Execution::propagate_into`] sends on);
    /// the component itself is not touched.
    pub fn set_cached_real(&mut self, s: Slot, v: f64) {
        debug_assert_eq!(s.kind, Kind::Real);
        self.live[s.component].real.values[s.index] = v;
    }

    /// The cached value of an Integer slot.
    pub fn integer(&self, s: Slot) -> i32 {
        debug_assert_eq!(s.kind, Kind::Integer);
        self.live[s.component].int.values[s.index]
    }

    /// The cached value of a Boolean slot.
    pub fn boolean(&self, s: Slot) -> bool {
        debug_assert_eq!(s.kind, Kind::Boolean);
        self.live[s.component].boolean.values[s.index]
    }

    /// A slot's value as f64 (Booleans as 0/1), for records.
    pub fn value(&self, s: Slot) -> f64 {
        match s.kind {
            Kind::Real => self.real(s),
            Kind::Integer => self.integer(s) as f64,
            Kind::Boolean => self.boolean(s) as u8 as f64,
        }
    }
}
