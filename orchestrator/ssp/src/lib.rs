//! The system structure: which FMUs take part, how their variables are wired, and which
//! parameter values they get, read from an SSP 1.0 SystemStructureDescription (`.ssd`).
//!
//! Data flows in two steps. [`SystemStructure::load`] reads the `.ssd` (XML, with quick-xml)
//! into plain data: components (each an FMU file named by a path relative to the `.ssd`'s
//! folder, with its declared connectors and inline parameter values) and connections
//! (start element/connector -> end element/connector), and the system's annotations
//! (`ssc:Annotation`, kept whole for the tool that knows their `type`). Elements and
//! attributes the model does not need are skipped; the three SSP 1.0 namespaces are checked. Then, once the importer has read each FMU's modelDescription, [`check`] verifies
//! the wiring against them — every end exists, causalities, types and units agree, no input
//! is fed twice, parameter bindings name parameters, every FMU file exists — and returns
//! all problems at once, so that a user who swaps the couch for a vendor's FMU (by editing
//! that one component's `source`) sees every mismatch in one run.
//!
//! Only what the master algorithm needs is supported: one flat `ssd:System` of FMU
//! components; parameter sets inline or in `.ssv` files of their own. Nested systems,
//! parameter mappings and connection transformations are refused with a message rather than
//! silently ignored,
//! because ignoring them would change what the system computes.
//!
//! [`archive`] reads and [`ssv`] writes the other files of SSP: `.ssp` archives and parameter
//! sets. The crate knows the FMI model description (`modeldesc`), not the system it describes.
#![forbid(unsafe_code)]

pub mod archive;
mod check;
mod read;
pub mod ssv;

pub use archive::{is_archive, open, Opened, SspError};
pub use check::{
    check, unfed_inputs, BindingProblem, ConnectionError, End, LinkProblem, VariableInfo,
};

use std::fmt;
use std::path::{Path, PathBuf};

use modeldesc::Causality;
use thiserror::Error;

/// Namespace of `ssd:` elements (SSP 1.0, section 5.3).
pub const NS_SSD: &str = "http://ssp-standard.org/SSP1/SystemStructureDescription";
/// Namespace of `ssc:` elements (SSP 1.0, section 5.1).
pub const NS_SSC: &str = "http://ssp-standard.org/SSP1/SystemStructureCommon";
/// Namespace of `ssv:` elements (SSP 1.0, section 6).
pub const NS_SSV: &str = "http://ssp-standard.org/SSP1/SystemStructureParameterValues";

/// The MIME type SSP 1.0 gives to FMU components (the default of `ssd:Component/@type`).
pub const FMU_MIME_TYPE: &str = "application/x-fmu-sharedlibrary";

// ---------------------------------------------------------------------------------------
// Data model.
// ---------------------------------------------------------------------------------------

/// A system read from an `.ssd`: the `ssd:System` element and the `ssd:DefaultExperiment`.
#[derive(Debug, Clone, PartialEq)]
pub struct SystemStructure {
    /// `ssd:System/@name`.
    pub name: String,
    /// `ssd:SystemStructureDescription/@name`.
    pub description_name: String,
    /// `ssd:SystemStructureDescription/@version` (SSP version, "1.0").
    pub version: String,
    /// The `.ssd` file this was read from (used in messages).
    pub file: PathBuf,
    /// Folder against which component sources are resolved: the `.ssd`'s folder.
    pub base_dir: PathBuf,
    /// Connectors of the system itself (`ssd:System/ssd:Connectors`).
    pub connectors: Vec<Connector>,
    pub components: Vec<Component>,
    pub connections: Vec<Connection>,
    pub default_experiment: Option<DefaultExperiment>,
    /// `ssd:System/ssd:Annotations/ssc:Annotation`, in file order: kept whole for the tool
    /// that knows the annotation's `type` (e.g. a master's sequence of steps).
    pub annotations: Vec<Annotation>,
}

/// `ssc:Annotation` (SSP 1.0 section 5.1): a `type` in reverse domain name notation and at
/// most one element of content, in any namespace.
#[derive(Debug, Clone, PartialEq)]
pub struct Annotation {
    /// `type`.
    pub kind: String,
    /// The content element, if any.
    pub content: Option<Element>,
    /// Line of the `ssc:Annotation` start tag in the `.ssd`.
    pub line: usize,
}

/// An XML element of an annotation's content: names resolved, unprefixed attributes only.
#[derive(Debug, Clone, PartialEq)]
pub struct Element {
    /// The name as written (`seq:Step`).
    pub qname: String,
    pub namespace: Option<String>,
    pub local: String,
    pub attributes: Vec<(String, String)>,
    pub children: Vec<Element>,
    /// 1-based line and column of the start tag in the `.ssd`.
    pub line: usize,
    pub column: usize,
}

impl Element {
    /// The value of attribute `name`.
    pub fn attr(&self, name: &str) -> Option<&str> {
        self.attributes
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }
}

/// `ssd:Component`: one FMU instance.
#[derive(Debug, Clone, PartialEq)]
pub struct Component {
    /// Instance name, unique in the system (`name`).
    pub name: String,
    /// The FMU file as written in `source`, relative to the `.ssd`'s folder.
    pub source: String,
    /// `ssd:Connectors/ssd:Connector`.
    pub connectors: Vec<Connector>,
    /// Values of `ssd:ParameterBindings` (inline `ssv:ParameterSet`s), in file order,
    /// with any binding `prefix` already applied to the names.
    pub parameters: Vec<Parameter>,
    /// Line of the `ssd:Component` start tag in the `.ssd`.
    pub line: usize,
}

/// `ssd:Connector`.
#[derive(Debug, Clone, PartialEq)]
pub struct Connector {
    pub name: String,
    pub kind: ConnectorKind,
    /// The `ssc:Real`/`ssc:Integer`/... child; `None` if the connector gives no type.
    pub data_type: Option<DataType>,
}

/// `ssd:Connector/@kind` (SSP 1.0 section 5.3.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ConnectorKind {
    Input,
    Output,
    Inout,
    Parameter,
    CalculatedParameter,
}

/// The type element of a connector (`ssc:Real unit="rad"`, `ssc:Boolean`, ...).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DataType {
    Real { unit: Option<String> },
    Integer,
    Boolean,
    String,
    Enumeration { name: Option<String> },
    Binary,
}

/// `ssd:Connection`. An absent element means a connector of the system itself.
#[derive(Debug, Clone, PartialEq)]
pub struct Connection {
    pub start_element: Option<String>,
    pub start_connector: String,
    pub end_element: Option<String>,
    pub end_connector: String,
    /// Line of the `ssd:Connection` element in the `.ssd`.
    pub line: usize,
}

/// `ssv:Parameter`: a name and a typed value.
#[derive(Debug, Clone, PartialEq)]
pub struct Parameter {
    pub name: String,
    pub value: ParameterValue,
    /// Line of the `ssv:Parameter` element in the `.ssd`, or in `file`.
    pub line: usize,
    /// The parameter set file (`.ssv`) it was read from; None: inline in the `.ssd`.
    pub file: Option<PathBuf>,
}

/// The value child of `ssv:Parameter`.
#[derive(Debug, Clone, PartialEq)]
pub enum ParameterValue {
    Real { value: f64, unit: Option<String> },
    Integer(i64),
    Boolean(bool),
    String(String),
}

/// `ssd:DefaultExperiment` (times in s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DefaultExperiment {
    pub start_time: Option<f64>,
    pub stop_time: Option<f64>,
}

impl ConnectorKind {
    /// The attribute value as written in the `.ssd`.
    pub fn as_str(self) -> &'static str {
        match self {
            ConnectorKind::Input => "input",
            ConnectorKind::Output => "output",
            ConnectorKind::Inout => "inout",
            ConnectorKind::Parameter => "parameter",
            ConnectorKind::CalculatedParameter => "calculatedParameter",
        }
    }

    fn from_ssp(s: &str) -> Option<ConnectorKind> {
        [
            ConnectorKind::Input,
            ConnectorKind::Output,
            ConnectorKind::Inout,
            ConnectorKind::Parameter,
            ConnectorKind::CalculatedParameter,
        ]
        .into_iter()
        .find(|k| k.as_str() == s)
    }

    /// The FMI 2.0 causality a connector of this kind stands for (`inout` has none).
    pub fn causality(self) -> Option<Causality> {
        match self {
            ConnectorKind::Input => Some(Causality::Input),
            ConnectorKind::Output => Some(Causality::Output),
            ConnectorKind::Parameter => Some(Causality::Parameter),
            ConnectorKind::CalculatedParameter => Some(Causality::CalculatedParameter),
            ConnectorKind::Inout => None,
        }
    }
}

impl DataType {
    /// "Real", "Integer", ... (the FMI 2.0 base type name).
    pub fn type_name(&self) -> &'static str {
        match self {
            DataType::Real { .. } => "Real",
            DataType::Integer => "Integer",
            DataType::Boolean => "Boolean",
            DataType::String => "String",
            DataType::Enumeration { .. } => "Enumeration",
            DataType::Binary => "Binary",
        }
    }

    /// The unit of a Real; `None` for other types.
    pub fn unit(&self) -> Option<&str> {
        match self {
            DataType::Real { unit } => unit.as_deref(),
            _ => None,
        }
    }
}

impl ParameterValue {
    /// "Real", "Integer", "Boolean" or "String" (the FMI 2.0 base type it sets).
    pub fn type_name(&self) -> &'static str {
        match self {
            ParameterValue::Real { .. } => "Real",
            ParameterValue::Integer(_) => "Integer",
            ParameterValue::Boolean(_) => "Boolean",
            ParameterValue::String(_) => "String",
        }
    }
}

impl fmt::Display for ParameterValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParameterValue::Real {
                value,
                unit: Some(u),
            } => write!(f, "{value} {u}"),
            ParameterValue::Real { value, unit: None } => write!(f, "{value}"),
            ParameterValue::Integer(v) => write!(f, "{v}"),
            ParameterValue::Boolean(v) => write!(f, "{v}"),
            ParameterValue::String(v) => write!(f, "{v:?}"),
        }
    }
}

impl SystemStructure {
    /// Reads and parses an `.ssd` file; component sources resolve against its folder.
    pub fn load(path: impl AsRef<Path>) -> Result<SystemStructure, SsdError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| SsdError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        SystemStructure::parse(&text, path)
    }

    /// Parses `.ssd` text. `file` is the path it came from: it names the file in error
    /// messages, and component sources resolve against its folder.
    pub fn parse(text: &str, file: impl AsRef<Path>) -> Result<SystemStructure, SsdError> {
        let file = file.as_ref();
        let base = file.parent().unwrap_or(Path::new(""));
        SystemStructure::parse_in(text, file, base, base)
    }

    /// [`SystemStructure::parse`] with sources resolving against `base` (an SSP archive's
    /// unpacked folder), named `label` in messages (the archive).
    pub fn parse_in(
        text: &str,
        file: &Path,
        base: &Path,
        label: &Path,
    ) -> Result<SystemStructure, SsdError> {
        read::system_structure(text, file, base, label)
    }

    /// The component called `name`.
    /// The annotation of the system with type `kind`, if any.
    pub fn annotation(&self, kind: &str) -> Option<&Annotation> {
        self.annotations.iter().find(|a| a.kind == kind)
    }

    /// An error at `element` of one of this system's annotations (for the tool that reads
    /// it): `file:line:column: <element>: message`.
    pub fn invalid(&self, element: &Element, message: impl Into<String>) -> SsdError {
        SsdError::Invalid {
            file: self.file.clone(),
            line: element.line,
            column: element.column,
            element: element.qname.clone(),
            message: message.into(),
        }
    }

    pub fn component(&self, name: &str) -> Option<&Component> {
        self.components.iter().find(|c| c.name == name)
    }

    /// The FMU file of a component: its `source` resolved against the `.ssd`'s folder.
    pub fn fmu_path(&self, component: &Component) -> PathBuf {
        let source = component
            .source
            .strip_prefix("file:")
            .unwrap_or(&component.source);
        self.base_dir.join(source)
    }

    /// Replaces the FMU of one component (e.g. the couch by a vendor's couch FMU).
    /// `source` is taken relative to the `.ssd`'s folder unless it is absolute.
    /// Returns the old source, or `None` (and changes nothing) if there is no such component.
    pub fn replace_source(&mut self, component: &str, source: impl Into<String>) -> Option<String> {
        let c = self.components.iter_mut().find(|c| c.name == component)?;
        Some(std::mem::replace(&mut c.source, source.into()))
    }
}

impl Component {
    /// The declared connector called `name`.
    pub fn connector(&self, name: &str) -> Option<&Connector> {
        self.connectors.iter().find(|c| c.name == name)
    }

    /// The bound value of parameter `name` (the last binding wins, as in SSP).
    pub fn parameter(&self, name: &str) -> Option<&ParameterValue> {
        self.parameters
            .iter()
            .rev()
            .find(|p| p.name == name)
            .map(|p| &p.value)
    }
}

impl Connection {
    /// `element.connector` of the start (`connector` alone for a system connector).
    pub fn start(&self) -> String {
        end_name(self.start_element.as_deref(), &self.start_connector)
    }

    /// `element.connector` of the end (`connector` alone for a system connector).
    pub fn end(&self) -> String {
        end_name(self.end_element.as_deref(), &self.end_connector)
    }
}

fn end_name(element: Option<&str>, connector: &str) -> String {
    match element {
        Some(e) => format!("{e}.{connector}"),
        None => connector.to_string(),
    }
}

// ---------------------------------------------------------------------------------------
// Reading errors.
// ---------------------------------------------------------------------------------------

/// Why an `.ssd` could not be read. Each message names the file, line and column, and the
/// element at fault.
#[derive(Debug, Error)]
pub enum SsdError {
    #[error("{}: cannot read the system structure: {source}", file.display())]
    Io {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{}:{line}:{column}: malformed XML: {message}", file.display())]
    Xml {
        file: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{}:{line}:{column}: <{element}>: {message}", file.display())]
    Invalid {
        file: PathBuf,
        line: usize,
        column: usize,
        element: String,
        message: String,
    },
}
