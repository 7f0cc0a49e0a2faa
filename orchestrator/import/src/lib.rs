//! The FMI 2.0 Co-Simulation importer: from an `.fmu` file to running instances.
//!
//! Data flows in three steps. [`Fmu::load`] unzips the archive safely into a fresh temporary
//! directory (module `archive`), reads and validates `modelDescription.xml` (with `modeldesc`),
//! opens `binaries/linux64/<modelIdentifier>.so` and resolves every FMI 2.0 CS function into
//! a table of function pointers (module `ffi`). [`Fmu::instantiate`] then creates an [`Instance`]
//! that owns one `fmi2Component`, routes the FMU's log messages to its own log buffer (and to
//! a caller-given sink), and offers typed, checked access to variables by name plus raw
//! value-reference paths for hot loops.
//!
//! [`simulate`] steps one FMU with FMPy's input and recording semantics, and [`csvio`] reads
//! and writes the CSV files of that cross-check. The crate knows nothing of the system it is
//! used in; `examples/run_fmu.rs` runs any FMU from the command line.
//!
//! All `unsafe` code of cradle's master side lives in `ffi`, `instance`, `breadcrumb` and the
//! few C-string helpers here.

pub mod archive;
pub mod breadcrumb;
#[deny(unsafe_code)]
pub mod csvio;
mod ffi;
mod instance;
#[deny(unsafe_code)]
pub mod simulate;

use std::collections::HashMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use modeldesc::{
    Causality, Initial, ModelDescription, ScalarVariable, TypeKind, Variability, VariableType,
};

pub use archive::ExtractLimits;
pub use breadcrumb::Breadcrumb;
pub use instance::{FmuState, Instance, InstanceOptions, LogRecord, LogSink, Mode};

/// The names of every FMI 2.0 CS function the importer requires an FMU binary to export.
pub fn required_symbols() -> &'static [&'static str] {
    ffi::Fmi2Functions::SYMBOLS
}

/// Why an `.fmu` could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("cannot read '{}': {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("'{}' is not a valid zip archive (an FMU must be one): {reason}", path.display())]
    NotAZip { path: PathBuf, reason: String },
    #[error("the FMU has {count} zip entries, more than the limit of {limit}")]
    TooManyEntries { count: usize, limit: usize },
    #[error("the FMU unpacks to more than {limit} bytes; refusing to extract it")]
    TooLarge { limit: u64 },
    #[error("unsafe zip entry '{entry}': {reason}; refusing to extract the FMU")]
    UnsafeEntry { entry: String, reason: String },
    #[error("the FMU has no modelDescription.xml at the top level of its archive")]
    NoModelDescription,
    #[error("modelDescription.xml is not valid XML at {}: {message}", position(*.line, *.column))]
    Xml {
        line: Option<usize>,
        column: Option<usize>,
        message: String,
    },
    #[error("modelDescription.xml has fmiVersion \"{found}\"; only FMI 2.0 FMUs are supported")]
    FmiVersion { found: String },
    #[error("FMU '{model_name}' is Model Exchange only (no <CoSimulation> element); only Co-Simulation FMUs are supported")]
    ModelExchangeOnly { model_name: String },
    #[error("FMU '{model_name}' declares no <CoSimulation> element")]
    NotCoSimulation { model_name: String },
    #[error("modelDescription.xml violates FMI 2.0 ({count} problem(s)); first: {first}")]
    Invalid { count: usize, first: String },
    #[error("the FMU has no Linux binary: '{relative}' is missing from the archive")]
    MissingBinary { relative: String },
    #[error("cannot open the FMU binary '{}': {reason}", path.display())]
    Library { path: PathBuf, reason: String },
    #[error("the FMU binary does not export the required FMI 2.0 function '{symbol}'")]
    MissingSymbol { symbol: &'static str },
    #[error("the FMU binary reports {what} \"{found}\", expected \"{expected}\"")]
    BinaryMismatch {
        what: &'static str,
        found: String,
        expected: &'static str,
    },
}

fn position(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!("line {l}, column {c}"),
        (Some(l), None) => format!("line {l}"),
        _ => "an unknown position".into(),
    }
}

/// The base type of a variable, as a word for messages and tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BaseType {
    Real,
    Integer,
    Boolean,
    String,
    Enumeration,
}

impl BaseType {
    pub fn of(var: &ScalarVariable) -> BaseType {
        match var.var_type {
            VariableType::Real { .. } => BaseType::Real,
            VariableType::Integer { .. } => BaseType::Integer,
            VariableType::Boolean { .. } => BaseType::Boolean,
            VariableType::String { .. } => BaseType::String,
            VariableType::Enumeration { .. } => BaseType::Enumeration,
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            BaseType::Real => "Real",
            BaseType::Integer => "Integer",
            BaseType::Boolean => "Boolean",
            BaseType::String => "String",
            BaseType::Enumeration => "Enumeration",
        }
    }
}

/// The FMI 2.0 attribute spelling of a causality.
pub fn causality_str(c: Causality) -> &'static str {
    match c {
        Causality::Parameter => "parameter",
        Causality::CalculatedParameter => "calculatedParameter",
        Causality::Input => "input",
        Causality::Output => "output",
        Causality::Local => "local",
        Causality::Independent => "independent",
    }
}

/// The FMI 2.0 attribute spelling of a variability.
pub fn variability_str(v: Variability) -> &'static str {
    match v {
        Variability::Constant => "constant",
        Variability::Fixed => "fixed",
        Variability::Tunable => "tunable",
        Variability::Discrete => "discrete",
        Variability::Continuous => "continuous",
    }
}

/// `initial`, or its default from the FMI 2.0 table (section 2.2.7) when absent.
pub fn effective_initial(var: &ScalarVariable) -> Option<Initial> {
    if var.initial.is_some() {
        return var.initial;
    }
    use Causality as C;
    use Variability as V;
    match (var.variability, var.causality) {
        (V::Constant, C::Output | C::Local) => Some(Initial::Exact),
        (V::Fixed | V::Tunable, C::Parameter) => Some(Initial::Exact),
        (V::Fixed | V::Tunable, C::CalculatedParameter | C::Local) => Some(Initial::Calculated),
        (V::Discrete | V::Continuous, C::Input) => Some(Initial::Exact),
        (V::Discrete | V::Continuous, C::Output | C::Local) => Some(Initial::Calculated),
        _ => None,
    }
}

/// The unit of a Real variable: its own `unit`, else that of its declared type.
pub fn real_unit<'a>(md: &'a ModelDescription, var: &'a ScalarVariable) -> Option<&'a str> {
    real_attribute(md, var, |a| a.unit.as_deref())
}

/// The display unit of a Real variable (its own, else its declared type's), if any.
pub fn real_display_unit<'a>(md: &'a ModelDescription, var: &'a ScalarVariable) -> Option<&'a str> {
    real_attribute(md, var, |a| a.display_unit.as_deref())
}

/// Attribute `pick` of a Real variable: the variable's own, else its declared type's.
fn real_attribute<'a>(
    md: &'a ModelDescription,
    var: &'a ScalarVariable,
    pick: impl Fn(&'a modeldesc::RealAttributes) -> Option<&'a str>,
) -> Option<&'a str> {
    let VariableType::Real {
        attrs,
        declared_type,
        ..
    } = &var.var_type
    else {
        return None;
    };
    if let Some(u) = pick(attrs) {
        return Some(u);
    }
    let dt = declared_type.as_deref()?;
    md.type_definitions
        .iter()
        .find(|t| t.name == dt)
        .and_then(|t| match &t.kind {
            TypeKind::Real(a) => pick(a),
            _ => None,
        })
}

/// What an `Fmu` and all its instances share: the library must outlive every instance, and
/// the extracted directory (the FMU's resources) must outlive the library.
pub(crate) struct Shared {
    pub(crate) fns: ffi::Fmi2Functions,
    // Field order is drop order: the library is unloaded before the directory is removed.
    _library: libloading::Library,
    pub(crate) md: ModelDescription,
    pub(crate) index: HashMap<String, usize>,
    pub(crate) resource_uri: String,
    /// SHA-256 of the `.fmu` file's bytes, lower-case hex: the bytes that were unpacked.
    pub(crate) sha256: String,
    /// The call that returned fmi2Fatal, if one did ("fmi2DoStep of instance 'couch'"): FMI
    /// 2.0 (section 2.1.3) then allows no further call to any instance of the FMU, so every
    /// later call is refused here ([`FmiError::AfterFatal`]) and no instance is freed.
    pub(crate) fatal: std::sync::Mutex<Option<String>>,
    /// Whether `fatal` is set: read before every call, without taking the lock.
    pub(crate) fatal_seen: std::sync::atomic::AtomicBool,
    dir: Dir,
}

impl Shared {
    pub(crate) fn fatal(&self) -> Option<String> {
        if !self.fatal_seen.load(std::sync::atomic::Ordering::Acquire) {
            return None;
        }
        self.fatal.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// Records the call that returned fmi2Fatal (the first one).
    pub(crate) fn set_fatal(&self, call: impl FnOnce() -> String) {
        self.fatal
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get_or_insert_with(call);
        self.fatal_seen
            .store(true, std::sync::atomic::Ordering::Release);
    }
}

/// Where [`Fmu::load_with_options`] unpacks an archive.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum Unpack {
    /// A fresh private temporary folder, removed when the `Fmu` and its last instance are
    /// dropped.
    #[default]
    Temporary,
    /// `<folder>/<SHA-256 of the .fmu>/`: unpacked once (into a private temporary folder
    /// next to it, then renamed into place, so a reader never sees a half-written tree and
    /// concurrent processes do not clash) and reused by every later load of the same bytes,
    /// after checking that every file of the archive is there with its size. Saves writing
    /// and deleting the unpacked files on every load (most of `cradle`'s loading time once
    /// the bytes are hashed). Trees not used for [`CACHE_MAX_AGE_DAYS`] days are removed
    /// when a new one is added, and the least recently used beyond [`CACHE_MAX_ENTRIES`]. The folder is created private (0700): what is in it is
    /// loaded as code.
    Cache(PathBuf),
}

/// Cached unpacked trees not used for this many days are removed (see [`Unpack::Cache`]).
pub const CACHE_MAX_AGE_DAYS: u64 = 30;

/// At most this many cached trees are kept (one per FMU file: our five take ~6.3 MB together,
/// so about twelve builds, ~80 MB): when one is added beyond it, the least recently used go
/// (see [`Unpack::Cache`]).
pub const CACHE_MAX_ENTRIES: usize = 64;

/// How [`Fmu::load_with_options`] loads an archive.
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    pub limits: ExtractLimits,
    pub unpack: Unpack,
}

/// The folder an FMU is unpacked in: owned (removed on drop) or a cache entry (kept).
enum Dir {
    Temporary(tempfile::TempDir),
    Cached(PathBuf),
}

impl Dir {
    fn path(&self) -> &Path {
        match self {
            Dir::Temporary(d) => d.path(),
            Dir::Cached(p) => p,
        }
    }
}

/// The default cache folder of unpacked FMUs: `$CRADLE_FMU_CACHE` if set and not empty,
/// else `$XDG_CACHE_HOME/cradle/fmus`, else `$HOME/.cache/cradle/fmus`; `None` without any.
pub fn default_cache_dir() -> Option<PathBuf> {
    let var = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    var("CRADLE_FMU_CACHE")
        .or_else(|| var("XDG_CACHE_HOME").map(|d| d.join("cradle").join("fmus")))
        .or_else(|| var("HOME").map(|d| d.join(".cache").join("cradle").join("fmus")))
}

/// Creates the cache folder `root` (private, 0700, when created here).
pub fn create_cache_dir(root: &Path) -> std::io::Result<()> {
    use std::os::unix::fs::DirBuilderExt;
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(root)
}

/// A fresh private temporary folder to unpack an FMU into.
fn private_temp_dir() -> Result<tempfile::TempDir, ImportError> {
    tempfile::Builder::new()
        .prefix("cradle-fmu-")
        .tempdir()
        .map_err(|source| ImportError::Io {
            path: std::env::temp_dir(),
            source,
        })
}

fn hex_sha256(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Reads and checks `dir/modelDescription.xml` (FMI 2.0 only).
fn read_description(dir: &Path) -> Result<ModelDescription, ImportError> {
    let md_path = dir.join("modelDescription.xml");
    if !md_path.is_file() {
        return Err(ImportError::NoModelDescription);
    }
    let bytes = std::fs::read(&md_path).map_err(|source| ImportError::Io {
        path: md_path.clone(),
        source,
    })?;
    let xml = String::from_utf8(bytes).map_err(|e| ImportError::Xml {
        line: None,
        column: None,
        message: format!("not UTF-8 ({e})"),
    })?;
    // FMI 3.0 (or 1.0) descriptions have another schema: say which version it is before
    // the 2.0 reader trips over it.
    if let Some(found) = sniff_fmi_version(&xml) {
        if found != "2.0" {
            return Err(ImportError::FmiVersion { found });
        }
    }
    let md = ModelDescription::from_xml(&xml).map_err(|e| ImportError::Xml {
        line: e.line,
        column: e.column,
        message: e.message.clone(),
    })?;
    if md.fmi_version != "2.0" {
        return Err(ImportError::FmiVersion {
            found: md.fmi_version.clone(),
        });
    }
    Ok(md)
}

/// SHA-256 of the file `path`, lower-case hex, read in blocks.
fn sha256_of_file(path: &Path) -> Result<String, ImportError> {
    use sha2::{Digest, Sha256};
    use std::io::Read;
    let io = |source| ImportError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 18];
    loop {
        let n = f.read(&mut buf).map_err(io)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

/// The complete cache entry `root/sha` of the archive `fmu`, if there is one (and its time
/// of last use set to now, best effort, for [`prune_cache`]).
fn cache_hit(fmu: &Path, sha: &str, root: &Path) -> Result<Option<PathBuf>, ImportError> {
    let target = root.join(sha);
    if !target.is_dir() || !archive::matches_file(fmu, &target)? {
        return Ok(None);
    }
    if let Ok(d) = std::fs::File::open(&target) {
        let _ = d.set_modified(std::time::SystemTime::now());
    }
    Ok(Some(target))
}

/// Unpacks the archive `bytes` (the content of `fmu`, SHA-256 `sha`) into its cache entry
/// under `root` after [`cache_hit`] found none complete (see [`Unpack::Cache`]); an entry that
/// appears meanwhile (another process) is used if complete, replaced if not.
fn unpack_cached(
    fmu: &Path,
    bytes: &[u8],
    sha: &str,
    root: &Path,
    limits: ExtractLimits,
) -> Result<PathBuf, ImportError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ImportError::Io { path, source }
    };
    let target = root.join(sha);
    create_cache_dir(root).map_err(io(root))?;
    let tmp = tempfile::Builder::new()
        .prefix(".unpack-")
        .tempdir_in(root)
        .map_err(io(root))?;
    archive::extract_bytes(fmu, bytes, tmp.path(), limits)?;
    if std::fs::rename(tmp.path(), &target).is_err() {
        // Another process put a tree there first (then use it), or an incomplete one is in
        // the way (then move it aside, to be removed, and put ours in its place).
        if target.is_dir() && archive::matches(fmu, Cursor::new(bytes), &target)? {
            return Ok(target);
        }
        let aside = tempfile::Builder::new()
            .prefix(".stale-")
            .tempdir_in(root)
            .map_err(io(root))?;
        std::fs::rename(&target, aside.path().join("tree")).map_err(io(&target))?;
        std::fs::rename(tmp.path(), &target).map_err(io(&target))?;
    }
    let _ = tmp.keep();
    prune_cache(root, sha);
    Ok(target)
}

/// Removes, best effort, the cache entries under `root` other than `keep` not used for
/// [`CACHE_MAX_AGE_DAYS`] days, and leftovers of interrupted unpacking older than a day.
fn prune_cache(root: &Path, keep: &str) {
    let now = std::time::SystemTime::now();
    let Ok(entries) = std::fs::read_dir(root) else {
        return;
    };
    let day = 24 * 3600;
    // The other entries that remain, with their age (s), for the count cap below.
    let mut kept: Vec<(u64, PathBuf)> = Vec::new();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let age = e
            .metadata()
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| now.duration_since(t).ok())
            .unwrap_or_default()
            .as_secs();
        let stale = if name.starts_with('.') {
            age > day
        } else if name != keep && name.len() == 64 && name.bytes().all(|b| b.is_ascii_hexdigit()) {
            if age <= CACHE_MAX_AGE_DAYS * day {
                kept.push((age, e.path()));
                false
            } else {
                true
            }
        } else {
            false
        };
        if stale {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
    // At most CACHE_MAX_ENTRIES entries, `keep` included: the least recently used go first.
    if kept.len() + 1 > CACHE_MAX_ENTRIES {
        kept.sort_by(|a, b| b.0.cmp(&a.0).then_with(|| a.1.cmp(&b.1)));
        let excess = kept.len() + 1 - CACHE_MAX_ENTRIES;
        for (_, path) in kept.iter().take(excess) {
            let _ = std::fs::remove_dir_all(path);
        }
    }
}

/// An extracted FMU whose description was read, without loading its binary (for `inspect`).
pub struct Extracted {
    dir: tempfile::TempDir,
    pub model_description: ModelDescription,
}

impl Extracted {
    /// Unzips `path` and parses `modelDescription.xml`; refuses anything but FMI 2.0.
    pub fn open(path: &Path, limits: ExtractLimits) -> Result<Extracted, ImportError> {
        let dir = private_temp_dir()?;
        archive::extract(path, dir.path(), limits)?;
        let md = read_description(dir.path())?;
        Ok(Extracted {
            dir,
            model_description: md,
        })
    }

    /// The directory the FMU was unpacked into.
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }

    /// Platforms the archive carries binaries (or C sources) for, named as FMPy names them.
    pub fn platforms(&self) -> Vec<String> {
        let mut out = Vec::new();
        let has = |sub: &str, ext: &str| {
            std::fs::read_dir(self.dir.path().join(sub))
                .map(|rd| {
                    rd.flatten()
                        .any(|e| e.file_name().to_string_lossy().ends_with(ext))
                })
                .unwrap_or(false)
        };
        if has("sources", ".c") {
            out.push("c-code".to_string());
        }
        for (sub, ext, name) in [
            ("binaries/darwin64", ".dylib", "darwin64"),
            ("binaries/linux32", ".so", "linux32"),
            ("binaries/linux64", ".so", "linux64"),
            ("binaries/win32", ".dll", "win32"),
            ("binaries/win64", ".dll", "win64"),
        ] {
            if has(sub, ext) {
                out.push(name.to_string());
            }
        }
        out
    }
}

/// A loaded FMI 2.0 Co-Simulation FMU, ready to be instantiated any number of times.
#[derive(Clone)]
pub struct Fmu {
    shared: Arc<Shared>,
}

impl std::fmt::Debug for Fmu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Fmu")
            .field("model_name", &self.shared.md.model_name)
            .finish()
    }
}

impl Fmu {
    /// Loads an `.fmu` with the default extraction limits.
    pub fn load(path: impl AsRef<Path>) -> Result<Fmu, ImportError> {
        Fmu::load_with(path.as_ref(), ExtractLimits::default())
    }

    /// Loads an `.fmu`: unzip, read and validate the description, open the binary, resolve
    /// every FMI 2.0 CS function.
    pub fn load_with(path: &Path, limits: ExtractLimits) -> Result<Fmu, ImportError> {
        Fmu::load_with_options(
            path,
            &LoadOptions {
                limits,
                unpack: Unpack::Temporary,
            },
        )
    }

    /// Loads an `.fmu` as [`Fmu::load_with`] does, unpacked where `options.unpack` says. The
    /// file is read once: its SHA-256 ([`Fmu::sha256`]) is of the bytes that were unpacked.
    pub fn load_with_options(path: &Path, options: &LoadOptions) -> Result<Fmu, ImportError> {
        let read = || {
            std::fs::read(path).map_err(|source| ImportError::Io {
                path: path.to_path_buf(),
                source,
            })
        };
        let (sha256, dir) = match &options.unpack {
            Unpack::Temporary => {
                let bytes = read()?;
                let dir = private_temp_dir()?;
                archive::extract_bytes(path, &bytes, dir.path(), options.limits)?;
                (hex_sha256(&bytes), Dir::Temporary(dir))
            }
            Unpack::Cache(root) => {
                // A hit needs only the hash (streamed, no copy of the file in memory) and the
                // archive's central directory; a miss reads the file and hashes what it
                // unpacks.
                let streamed = sha256_of_file(path)?;
                match cache_hit(path, &streamed, root)? {
                    Some(dir) => (streamed, Dir::Cached(dir)),
                    None => {
                        let bytes = read()?;
                        let sha = hex_sha256(&bytes);
                        let dir = unpack_cached(path, &bytes, &sha, root, options.limits)?;
                        (sha, Dir::Cached(dir))
                    }
                }
            }
        };
        let md = read_description(dir.path())?;
        let Some(cs) = &md.co_simulation else {
            return Err(if md.has_model_exchange {
                ImportError::ModelExchangeOnly {
                    model_name: md.model_name.clone(),
                }
            } else {
                ImportError::NotCoSimulation {
                    model_name: md.model_name.clone(),
                }
            });
        };
        let violations = modeldesc::validate(&md);
        if let Some(v) = violations.first() {
            return Err(ImportError::Invalid {
                count: violations.len(),
                first: format!("{}: {}", v.subject, v.message),
            });
        }
        let relative = format!("binaries/linux64/{}.so", cs.model_identifier);
        let so = dir.path().join(&relative);
        if !so.is_file() {
            return Err(ImportError::MissingBinary { relative });
        }
        // SAFETY: loading a shared library runs its initialisers. That is inherent to
        // importing an FMU; the binary is the FMU's own, extracted by us into a private dir.
        let library =
            unsafe { libloading::Library::new(&so) }.map_err(|e| ImportError::Library {
                path: so.clone(),
                reason: e.to_string(),
            })?;
        // SAFETY: the library claims to be an FMI 2.0 CS binary (its description says so);
        // the pointers are kept next to the library in `Shared`, which unloads it last.
        let fns = unsafe { ffi::Fmi2Functions::resolve(&library) }
            .map_err(|(symbol, _)| ImportError::MissingSymbol { symbol })?;
        // SAFETY: both functions take no arguments and return a static C string (FMI 2.0 2.1.4).
        let version = unsafe { cstr_to_string((fns.get_version)()) };
        if version != "2.0" {
            return Err(ImportError::BinaryMismatch {
                what: "fmi2GetVersion",
                found: version,
                expected: "2.0",
            });
        }
        let platform = unsafe { cstr_to_string((fns.get_types_platform)()) };
        if platform != "default" {
            return Err(ImportError::BinaryMismatch {
                what: "fmi2GetTypesPlatform",
                found: platform,
                expected: "default",
            });
        }
        let index = md
            .model_variables
            .iter()
            .enumerate()
            .map(|(i, v)| (v.name.clone(), i))
            .collect();
        let resource_uri = file_uri(&dir.path().join("resources"));
        Ok(Fmu {
            shared: Arc::new(Shared {
                fns,
                _library: library,
                md,
                index,
                resource_uri,
                sha256,
                fatal: std::sync::Mutex::new(None),
                fatal_seen: std::sync::atomic::AtomicBool::new(false),
                dir,
            }),
        })
    }

    /// The call that returned fmi2Fatal on an instance of this FMU, if one did (no further
    /// call to the FMU is made then).
    pub fn fatal(&self) -> Option<String> {
        self.shared.fatal()
    }

    pub fn model_description(&self) -> &ModelDescription {
        &self.shared.md
    }

    /// SHA-256 of the `.fmu` file as it was read and unpacked, lower-case hex.
    pub fn sha256(&self) -> &str {
        &self.shared.sha256
    }

    /// The folder the FMU is unpacked in (a temporary folder, or its cache entry).
    pub fn unpacked_dir(&self) -> &Path {
        self.shared.dir.path()
    }

    /// The `CoSimulation` element (always present in a loaded FMU).
    pub fn co_simulation(&self) -> &modeldesc::CoSimulation {
        self.shared
            .md
            .co_simulation
            .as_ref()
            .expect("checked at load")
    }

    /// `file:///…/resources` of the extracted FMU, as passed to `fmi2Instantiate`.
    pub fn resource_uri(&self) -> &str {
        &self.shared.resource_uri
    }

    /// The variable called `name`.
    pub fn variable(&self, name: &str) -> Option<&ScalarVariable> {
        self.shared
            .index
            .get(name)
            .map(|&i| &self.shared.md.model_variables[i])
    }

    /// The value reference of the Real variable `name`, checking its unit when `unit` is given
    /// (for preparing hot-loop value-reference lists).
    pub fn real_vr(&self, name: &str, unit: Option<&str>) -> Result<u32, FmiError> {
        lookup_real(&self.shared, name, unit).map(|v| v.value_reference)
    }

    /// Creates a Co-Simulation instance.
    pub fn instantiate(
        &self,
        instance_name: &str,
        options: InstanceOptions,
    ) -> Result<Instance, FmiError> {
        Instance::new(self.shared.clone(), instance_name, options)
    }
}

pub(crate) fn lookup<'a>(
    shared: &'a Shared,
    name: &str,
    expected: BaseType,
) -> Result<&'a ScalarVariable, FmiError> {
    let var = shared
        .index
        .get(name)
        .map(|&i| &shared.md.model_variables[i])
        .ok_or_else(|| FmiError::UnknownVariable {
            name: name.to_string(),
        })?;
    let actual = BaseType::of(var);
    let compatible =
        actual == expected || (expected == BaseType::Integer && actual == BaseType::Enumeration);
    if !compatible {
        return Err(FmiError::WrongType {
            name: name.to_string(),
            expected: expected.as_str(),
            actual: actual.as_str(),
        });
    }
    Ok(var)
}

pub(crate) fn lookup_real<'a>(
    shared: &'a Shared,
    name: &str,
    unit: Option<&str>,
) -> Result<&'a ScalarVariable, FmiError> {
    let var = lookup(shared, name, BaseType::Real)?;
    if let Some(expected) = unit {
        let actual = real_unit(&shared.md, var);
        if actual != Some(expected) {
            return Err(FmiError::UnitMismatch {
                name: name.to_string(),
                expected: expected.to_string(),
                actual: actual.unwrap_or("(none)").to_string(),
            });
        }
    }
    Ok(var)
}

/// The `fmiVersion` attribute of the root element, found by a plain text scan.
fn sniff_fmi_version(xml: &str) -> Option<String> {
    let start = xml.find("<fmiModelDescription")?;
    let tag = &xml[start..start + xml[start..].find('>')?];
    let at = tag.find("fmiVersion")? + "fmiVersion".len();
    let rest = tag[at..].trim_start().strip_prefix('=')?.trim_start();
    let quote = rest.chars().next().filter(|c| *c == '"' || *c == '\'')?;
    let body = &rest[1..];
    Some(body[..body.find(quote)?].to_string())
}

/// `file:///` URI of `path` made absolute (against the working directory: a relative cache
/// folder must not become a URI host, `file://cache/...`), percent-encoding what is not
/// unreserved.
fn file_uri(path: &Path) -> String {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut uri = String::from("file://");
    for b in absolute.to_string_lossy().bytes() {
        match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'.' | b'_' | b'~' | b'/' => {
                uri.push(b as char)
            }
            _ => uri.push_str(&format!("%{b:02X}")),
        }
    }
    uri
}

/// # Safety
/// `p` must be NULL or a NUL-terminated string valid for the duration of the call.
unsafe fn cstr_to_string(p: *const std::ffi::c_char) -> String {
    if p.is_null() {
        return String::new();
    }
    std::ffi::CStr::from_ptr(p).to_string_lossy().into_owned()
}

/// An `fmi2Status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    Ok,
    Warning,
    Discard,
    Error,
    Fatal,
    Pending,
    Unknown(i32),
}

impl Status {
    pub fn from_raw(s: i32) -> Status {
        match s {
            0 => Status::Ok,
            1 => Status::Warning,
            2 => Status::Discard,
            3 => Status::Error,
            4 => Status::Fatal,
            5 => Status::Pending,
            n => Status::Unknown(n),
        }
    }
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Status::Ok => f.write_str("fmi2OK"),
            Status::Warning => f.write_str("fmi2Warning"),
            Status::Discard => f.write_str("fmi2Discard"),
            Status::Error => f.write_str("fmi2Error"),
            Status::Fatal => f.write_str("fmi2Fatal"),
            Status::Pending => f.write_str("fmi2Pending"),
            Status::Unknown(n) => write!(f, "unknown status {n}"),
        }
    }
}

/// A failed call into an FMU instance, or a refused variable access.
#[derive(Debug, thiserror::Error)]
pub enum FmiError {
    #[error("{function} returned {status} for instance '{instance}'{}", last(.last_message))]
    Call {
        function: &'static str,
        status: Status,
        instance: String,
        last_message: Option<String>,
    },
    #[error("fmi2Instantiate returned NULL for instance '{instance}'{}", last(.last_message))]
    Instantiate {
        instance: String,
        last_message: Option<String>,
    },
    #[error("no variable named '{name}' in the FMU")]
    UnknownVariable { name: String },
    #[error("variable '{name}' is {actual}, not {expected}")]
    WrongType {
        name: String,
        expected: &'static str,
        actual: &'static str,
    },
    #[error("variable '{name}' ({causality}, {variability}) cannot be set {when}")]
    NotSettable {
        name: String,
        causality: &'static str,
        variability: &'static str,
        when: &'static str,
    },
    #[error("variable '{name}' has unit '{actual}', expected '{expected}'")]
    UnitMismatch {
        name: String,
        expected: String,
        actual: String,
    },
    #[error("the FMU does not support {what} (its {flag} is false)")]
    Unsupported {
        what: &'static str,
        flag: &'static str,
    },
    #[error("{function}: {vrs} value references but {values} values")]
    LengthMismatch {
        function: &'static str,
        vrs: usize,
        values: usize,
    },
    #[error("the string for variable '{name}' contains a NUL byte")]
    NulInString { name: String },
    #[error("the FMU state belongs to another instance")]
    ForeignState,
    #[error("instance '{instance}' not called: {earlier} returned fmi2Fatal, after which FMI 2.0 allows no call to the FMU in this process")]
    AfterFatal { instance: String, earlier: String },
    #[error("{earlier} returned fmi2Fatal in trial {trial}, after which FMI 2.0 allows no call to the FMU in this process; the trials that finished (this one, failed) are journaled: `cradle run --resume` continues in a new process, and `cradle run --isolate` replaces its worker processes by itself")]
    FatalStop { earlier: String, trial: u32 },
}

impl FmiError {
    /// The FMI status, for a failed call.
    pub fn status(&self) -> Option<Status> {
        match self {
            FmiError::Call { status, .. } => Some(*status),
            FmiError::AfterFatal { .. } | FmiError::FatalStop { .. } => Some(Status::Fatal),
            _ => None,
        }
    }
}

fn last(m: &Option<String>) -> String {
    match m {
        Some(m) => format!(" (last FMU log message: {m})"),
        None => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fmi_version_is_sniffed_from_the_root_tag() {
        let x =
            "<?xml version=\"1.0\"?>\n<fmiModelDescription\n  fmiVersion = '3.0' modelName=\"m\">";
        assert_eq!(sniff_fmi_version(x).as_deref(), Some("3.0"));
        assert_eq!(
            sniff_fmi_version("<fmiModelDescription fmiVersion=\"2.0\"/>").as_deref(),
            Some("2.0")
        );
        assert_eq!(sniff_fmi_version("<other/>"), None);
    }

    #[test]
    fn file_uris_percent_encode_unsafe_bytes() {
        assert_eq!(
            file_uri(Path::new("/tmp/a b/resources")),
            "file:///tmp/a%20b/resources"
        );
    }

    #[test]
    fn a_relative_path_gives_an_absolute_file_uri() {
        // RFC 8089: file://cache3/x names the host `cache3`; a relative cache folder
        // (`--fmu-cache cache3`) must give file:///<working directory>/cache3/x.
        let cwd = std::env::current_dir().unwrap();
        assert_eq!(
            file_uri(Path::new("cache3/resources")),
            file_uri(&cwd.join("cache3/resources"))
        );
        assert!(file_uri(Path::new("cache3/resources")).starts_with("file:///"));
    }
}
