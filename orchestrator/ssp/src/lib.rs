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
pub mod ssv;

pub use archive::{is_archive, open, Opened, SspError};

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fmt;
use std::path::{Path, PathBuf};

use modeldesc::{Causality, ModelDescription, ScalarVariable, VariableType};
use quick_xml::events::{BytesStart, Event};
use quick_xml::name::ResolveResult;
use quick_xml::NsReader;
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
        let ctx = Ctx {
            file,
            text,
            base,
            label,
        };
        let root = ctx.tree()?;
        ctx.system_structure(&root)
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

/// A parsed XML element, namespaces resolved. Only unprefixed attributes are kept
/// (SSP attributes are unqualified; `xmlns:*`, `xsi:*` and vendor attributes are skipped).
struct Node {
    qname: String,
    ns: Option<String>,
    local: String,
    attrs: Vec<(String, String)>,
    children: Vec<Node>,
    offset: usize,
}

impl Node {
    fn attr(&self, name: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }
}

struct Ctx<'a> {
    file: &'a Path,
    text: &'a str,
    /// The folder that sources (FMUs, parameter sets) resolve against.
    base: &'a Path,
    /// How that folder is named in messages (an archive's unpacked folder by the archive).
    label: &'a Path,
}

impl<'a> Ctx<'a> {
    /// 1-based line and column (in characters) of a byte offset.
    fn line_col(&self, offset: usize) -> (usize, usize) {
        let before = &self.text[..offset.min(self.text.len())];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        (line, before[line_start..].chars().count() + 1)
    }

    fn line(&self, node: &Node) -> usize {
        self.line_col(node.offset).0
    }

    fn invalid(&self, node: &Node, message: impl Into<String>) -> SsdError {
        let (line, column) = self.line_col(node.offset);
        SsdError::Invalid {
            file: self.file.to_path_buf(),
            line,
            column,
            element: node.qname.clone(),
            message: message.into(),
        }
    }

    fn xml_error(&self, offset: u64, message: impl fmt::Display) -> SsdError {
        let (line, column) = self.line_col(offset as usize);
        SsdError::Xml {
            file: self.file.to_path_buf(),
            line,
            column,
            message: message.to_string(),
        }
    }

    /// Parses the whole document into a tree of [`Node`]s.
    fn tree(&self) -> Result<Node, SsdError> {
        let mut reader = NsReader::from_str(self.text);
        let mut stack: Vec<Node> = Vec::new();
        let mut root: Option<Node> = None;
        loop {
            // Whitespace is not trimmed, so the reader sits on the '<' of the next tag here.
            let offset = reader.buffer_position() as usize;
            let event = reader.read_resolved_event();
            let (ns, event) = match event {
                Ok((ns, event)) => (namespace(ns), event),
                Err(e) => return Err(self.xml_error(reader.error_position(), e)),
            };
            let (start, empty) = match event {
                Event::Start(e) => (e, false),
                Event::Empty(e) => (e, true),
                Event::End(_) => {
                    let node = stack.pop().expect("quick-xml checks end tags");
                    self.attach(&mut stack, &mut root, node)?;
                    continue;
                }
                Event::Eof => break,
                _ => continue,
            };
            let node = self.node(&reader, &start, ns, offset)?;
            if empty {
                self.attach(&mut stack, &mut root, node)?;
            } else {
                stack.push(node);
            }
        }
        if let Some(open) = stack.last() {
            return Err(self.invalid(open, "element is not closed"));
        }
        root.ok_or_else(|| self.xml_error(0, "no root element"))
    }

    fn attach(
        &self,
        stack: &mut [Node],
        root: &mut Option<Node>,
        node: Node,
    ) -> Result<(), SsdError> {
        match stack.last_mut() {
            Some(parent) => parent.children.push(node),
            None if root.is_none() => *root = Some(node),
            None => return Err(self.invalid(&node, "a second root element")),
        }
        Ok(())
    }

    fn node(
        &self,
        reader: &NsReader<&[u8]>,
        start: &BytesStart,
        ns: Result<Option<String>, String>,
        offset: usize,
    ) -> Result<Node, SsdError> {
        let qname = String::from_utf8_lossy(start.name().as_ref()).into_owned();
        let local = String::from_utf8_lossy(start.local_name().as_ref()).into_owned();
        let mut node = Node {
            qname,
            ns: None,
            local,
            attrs: Vec::new(),
            children: Vec::new(),
            offset,
        };
        node.ns = match ns {
            Ok(ns) => ns,
            Err(prefix) => {
                return Err(self.invalid(
                    &node,
                    format!("namespace prefix `{prefix}` is not declared"),
                ))
            }
        };
        for attr in start.attributes() {
            let attr =
                attr.map_err(|e| self.invalid(&node, format!("malformed attribute: {e}")))?;
            let (attr_ns, _) = reader.resolve_attribute(attr.key);
            let key = String::from_utf8_lossy(attr.key.as_ref()).into_owned();
            if !matches!(attr_ns, ResolveResult::Unbound) || key.starts_with("xmlns") {
                continue;
            }
            let value = attr
                .unescape_value()
                .map_err(|e| self.invalid(&node, format!("attribute `{key}`: {e}")))?
                .into_owned();
            node.attrs.push((key, value));
        }
        Ok(node)
    }

    // --- helpers on nodes -------------------------------------------------------------

    /// Children of `node` called `local` in namespace `ns`. A child with that local name in
    /// another namespace is an error (most likely a wrong namespace declaration), not skipped.
    fn kids<'n>(&self, node: &'n Node, ns: &str, local: &str) -> Result<Vec<&'n Node>, SsdError> {
        let mut found = Vec::new();
        for child in node.children.iter().filter(|c| c.local == local) {
            if child.ns.as_deref() != Some(ns) {
                return Err(self.wrong_ns(child, ns));
            }
            found.push(child);
        }
        Ok(found)
    }

    /// The one optional child `local` in `ns`.
    fn kid<'n>(&self, node: &'n Node, ns: &str, local: &str) -> Result<Option<&'n Node>, SsdError> {
        let found = self.kids(node, ns, local)?;
        match found.as_slice() {
            [] => Ok(None),
            [one] => Ok(Some(one)),
            [_, second, ..] => Err(self.invalid(
                second,
                format!("more than one <{local}> in <{}>", node.qname),
            )),
        }
    }

    fn wrong_ns(&self, node: &Node, expected: &str) -> SsdError {
        let found = node.ns.as_deref().unwrap_or("no namespace");
        self.invalid(
            node,
            format!("namespace is {found}; SSP 1.0 requires {expected}"),
        )
    }

    fn req_attr<'n>(&self, node: &'n Node, name: &str) -> Result<&'n str, SsdError> {
        node.attr(name)
            .ok_or_else(|| self.invalid(node, format!("missing attribute `{name}`")))
    }

    fn f64_attr(&self, node: &Node, name: &str) -> Result<Option<f64>, SsdError> {
        node.attr(name)
            .map(|v| {
                parse_xs_double(v).ok_or_else(|| {
                    self.invalid(node, format!("attribute `{name}`: `{v}` is not a number"))
                })
            })
            .transpose()
    }

    // --- the SSP elements -------------------------------------------------------------

    fn system_structure(&self, root: &Node) -> Result<SystemStructure, SsdError> {
        if root.local != "SystemStructureDescription" {
            return Err(self.invalid(root, "root element must be ssd:SystemStructureDescription"));
        }
        if root.ns.as_deref() != Some(NS_SSD) {
            return Err(self.wrong_ns(root, NS_SSD));
        }
        let version = self.req_attr(root, "version")?.to_string();
        let description_name = self.req_attr(root, "name")?.to_string();
        let system = self
            .kid(root, NS_SSD, "System")?
            .ok_or_else(|| self.invalid(root, "missing <ssd:System>"))?;
        let default_experiment = self
            .kid(root, NS_SSD, "DefaultExperiment")?
            .map(|n| {
                Ok::<_, SsdError>(DefaultExperiment {
                    start_time: self.f64_attr(n, "startTime")?,
                    stop_time: self.f64_attr(n, "stopTime")?,
                })
            })
            .transpose()?;

        let name = self.req_attr(system, "name")?.to_string();
        let connectors = self.connectors(system)?;
        if let Some(b) = self.kid(system, NS_SSD, "ParameterBindings")? {
            if !b.children.is_empty() {
                return Err(self.invalid(b, "system-level parameter bindings are not supported; bind values on the components"));
            }
        }
        let mut components = Vec::new();
        if let Some(elements) = self.kid(system, NS_SSD, "Elements")? {
            if let Some(nested) = self.kids(elements, NS_SSD, "System")?.first() {
                return Err(self.invalid(
                    nested,
                    "nested systems are not supported; flatten the system",
                ));
            }
            if let Some(sig) = self
                .kids(elements, NS_SSD, "SignalDictionaryReference")?
                .first()
            {
                return Err(self.invalid(sig, "signal dictionaries are not supported"));
            }
            let mut seen = HashSet::new();
            for c in self.kids(elements, NS_SSD, "Component")? {
                let component = self.component(c)?;
                if !seen.insert(component.name.clone()) {
                    return Err(
                        self.invalid(c, format!("a second component called `{}`", component.name))
                    );
                }
                components.push(component);
            }
        }
        let mut connections = Vec::new();
        if let Some(list) = self.kid(system, NS_SSD, "Connections")? {
            for c in self.kids(list, NS_SSD, "Connection")? {
                connections.push(self.connection(c)?);
            }
        }
        let annotations = self.annotations(system)?;
        Ok(SystemStructure {
            name,
            description_name,
            version,
            file: self.file.to_path_buf(),
            base_dir: self.base.to_path_buf(),
            connectors,
            components,
            connections,
            default_experiment,
            annotations,
        })
    }

    /// The `ssc:Annotation`s of `node`'s `ssd:Annotations` (an `Annotations` element in
    /// another namespace is skipped, as other unknown elements are). Two of one type are an
    /// error: a reader could not tell which one holds.
    fn annotations(&self, node: &Node) -> Result<Vec<Annotation>, SsdError> {
        let mut out: Vec<Annotation> = Vec::new();
        let lists = node
            .children
            .iter()
            .filter(|c| c.local == "Annotations" && c.ns.as_deref() == Some(NS_SSD));
        for list in lists {
            for a in self.kids(list, NS_SSC, "Annotation")? {
                let kind = self.req_attr(a, "type")?.to_string();
                if let Some(first) = out.iter().find(|o| o.kind == kind) {
                    return Err(self.invalid(
                        a,
                        format!(
                            "a second annotation of type `{kind}` (the first is on line {})",
                            first.line
                        ),
                    ));
                }
                let content =
                    match a.children.as_slice() {
                        [] => None,
                        [one] => Some(self.element(one)),
                        [_, second, ..] => return Err(self.invalid(
                            second,
                            "an annotation holds at most one element (SSP 1.0); wrap them in one",
                        )),
                    };
                out.push(Annotation {
                    kind,
                    content,
                    line: self.line(a),
                });
            }
        }
        Ok(out)
    }

    fn element(&self, node: &Node) -> Element {
        let (line, column) = self.line_col(node.offset);
        Element {
            qname: node.qname.clone(),
            namespace: node.ns.clone(),
            local: node.local.clone(),
            attributes: node.attrs.clone(),
            children: node.children.iter().map(|c| self.element(c)).collect(),
            line,
            column,
        }
    }

    fn component(&self, node: &Node) -> Result<Component, SsdError> {
        let name = self.req_attr(node, "name")?.to_string();
        let source = self.req_attr(node, "source")?.to_string();
        if let Some(t) = node.attr("type") {
            if t != FMU_MIME_TYPE {
                return Err(self.invalid(
                    node,
                    format!("component type `{t}` is not supported; only FMUs ({FMU_MIME_TYPE})"),
                ));
            }
        }
        let connectors = self.connectors(node)?;
        let mut parameters = Vec::new();
        if let Some(bindings) = self.kid(node, NS_SSD, "ParameterBindings")? {
            for b in self.kids(bindings, NS_SSD, "ParameterBinding")? {
                self.binding(b, &mut parameters)?;
            }
        }
        Ok(Component {
            name,
            source,
            connectors,
            parameters,
            line: self.line(node),
        })
    }

    fn connectors(&self, node: &Node) -> Result<Vec<Connector>, SsdError> {
        let mut out: Vec<Connector> = Vec::new();
        let Some(list) = self.kid(node, NS_SSD, "Connectors")? else {
            return Ok(out);
        };
        for c in self.kids(list, NS_SSD, "Connector")? {
            let name = self.req_attr(c, "name")?.to_string();
            let kind_s = self.req_attr(c, "kind")?;
            let kind = ConnectorKind::from_ssp(kind_s).ok_or_else(|| {
                self.invalid(c, format!("kind `{kind_s}` is not one of input, output, inout, parameter, calculatedParameter"))
            })?;
            let mut data_type = None;
            for t in &c.children {
                let dt = match t.local.as_str() {
                    "Real" => DataType::Real {
                        unit: t.attr("unit").map(str::to_string),
                    },
                    "Integer" => DataType::Integer,
                    "Boolean" => DataType::Boolean,
                    "String" => DataType::String,
                    "Enumeration" => DataType::Enumeration {
                        name: t.attr("name").map(str::to_string),
                    },
                    "Binary" => DataType::Binary,
                    _ => continue,
                };
                if t.ns.as_deref() != Some(NS_SSC) {
                    return Err(self.wrong_ns(t, NS_SSC));
                }
                if data_type.is_some() {
                    return Err(
                        self.invalid(t, format!("connector `{name}` has more than one type"))
                    );
                }
                data_type = Some(dt);
            }
            if out.iter().any(|o| o.name == name) {
                return Err(self.invalid(c, format!("a second connector called `{name}`")));
            }
            out.push(Connector {
                name,
                kind,
                data_type,
            });
        }
        Ok(out)
    }

    fn connection(&self, node: &Node) -> Result<Connection, SsdError> {
        if let Some(t) = node
            .children
            .iter()
            .find(|t| t.local.ends_with("Transformation"))
        {
            return Err(self.invalid(t, "connection transformations are not supported"));
        }
        Ok(Connection {
            start_element: node.attr("startElement").map(str::to_string),
            start_connector: self.req_attr(node, "startConnector")?.to_string(),
            end_element: node.attr("endElement").map(str::to_string),
            end_connector: self.req_attr(node, "endConnector")?.to_string(),
            line: self.line(node),
        })
    }

    fn binding(&self, node: &Node, out: &mut Vec<Parameter>) -> Result<(), SsdError> {
        if let Some(m) = self.kid(node, NS_SSD, "ParameterMapping")? {
            return Err(self.invalid(m, "parameter mappings are not supported"));
        }
        let prefix = node.attr("prefix").unwrap_or("");
        if let Some(src) = node.attr("source") {
            // A parameter set in a file of its own (SSP 1.0 section 5.3.5), relative to the
            // .ssd's folder (an archive's resources/).
            if self.kid(node, NS_SSD, "ParameterValues")?.is_some() {
                return Err(self.invalid(
                    node,
                    "a parameter binding has either a source or ssd:ParameterValues, not both",
                ));
            }
            let path = self.base.join(src);
            let label = self.label.join(src);
            let text = std::fs::read_to_string(&path).map_err(|e| {
                self.invalid(node, format!("cannot read the parameter set `{src}`: {e}"))
            })?;
            let ssv = Ctx {
                file: &label,
                text: &text,
                base: self.base,
                label: self.label,
            };
            let root = ssv.tree()?;
            if root.local != "ParameterSet" {
                return Err(ssv.invalid(&root, "root element must be ssv:ParameterSet"));
            }
            if root.ns.as_deref() != Some(NS_SSV) {
                return Err(ssv.wrong_ns(&root, NS_SSV));
            }
            return ssv.parameter_set(&root, prefix, Some(&label), out);
        }
        let values = self
            .kid(node, NS_SSD, "ParameterValues")?
            .ok_or_else(|| self.invalid(node, "missing <ssd:ParameterValues> (or a source)"))?;
        for set in self.kids(values, NS_SSV, "ParameterSet")? {
            self.parameter_set(set, prefix, None, out)?;
        }
        Ok(())
    }

    /// The parameters of an `ssv:ParameterSet`; `file` is the `.ssv` it is in, if not inline.
    fn parameter_set(
        &self,
        set: &Node,
        prefix: &str,
        file: Option<&Path>,
        out: &mut Vec<Parameter>,
    ) -> Result<(), SsdError> {
        let Some(params) = self.kid(set, NS_SSV, "Parameters")? else {
            return Ok(());
        };
        for p in self.kids(params, NS_SSV, "Parameter")? {
            let name = format!("{prefix}{}", self.req_attr(p, "name")?);
            let value = self.parameter_value(p, &name)?;
            out.push(Parameter {
                name,
                value,
                line: self.line(p),
                file: file.map(Path::to_path_buf),
            });
        }
        Ok(())
    }

    fn parameter_value(&self, p: &Node, name: &str) -> Result<ParameterValue, SsdError> {
        let mut value = None;
        for v in &p.children {
            if !matches!(
                v.local.as_str(),
                "Real" | "Integer" | "Boolean" | "String" | "Enumeration" | "Binary"
            ) {
                continue;
            }
            if v.ns.as_deref() != Some(NS_SSV) {
                return Err(self.wrong_ns(v, NS_SSV));
            }
            if value.is_some() {
                return Err(self.invalid(v, format!("parameter `{name}` has more than one value")));
            }
            let raw = self.req_attr(v, "value")?;
            let bad =
                |what: &str| self.invalid(v, format!("parameter `{name}`: `{raw}` is not {what}"));
            value = Some(match v.local.as_str() {
                "Real" => ParameterValue::Real {
                    value: parse_xs_double(raw).ok_or_else(|| bad("a number"))?,
                    unit: v.attr("unit").map(str::to_string),
                },
                "Integer" => {
                    ParameterValue::Integer(raw.trim().parse().map_err(|_| bad("an integer"))?)
                }
                "Boolean" => ParameterValue::Boolean(match raw.trim() {
                    "true" | "1" => true,
                    "false" | "0" => false,
                    _ => return Err(bad("true or false")),
                }),
                "String" => ParameterValue::String(raw.to_string()),
                other => {
                    return Err(self.invalid(
                        v,
                        format!("parameter `{name}`: ssv:{other} values are not supported"),
                    ))
                }
            });
        }
        value.ok_or_else(|| {
            self.invalid(
                p,
                format!("parameter `{name}` has no ssv:Real/Integer/Boolean/String value"),
            )
        })
    }
}

fn namespace(ns: ResolveResult<'_>) -> Result<Option<String>, String> {
    match ns {
        ResolveResult::Bound(ns) => Ok(Some(String::from_utf8_lossy(ns.as_ref()).into_owned())),
        ResolveResult::Unbound => Ok(None),
        ResolveResult::Unknown(prefix) => Err(String::from_utf8_lossy(&prefix).into_owned()),
    }
}

/// xs:double: a decimal or scientific number, or INF, -INF, NaN.
fn parse_xs_double(s: &str) -> Option<f64> {
    match s.trim() {
        "INF" | "+INF" => Some(f64::INFINITY),
        "-INF" => Some(f64::NEG_INFINITY),
        "NaN" => Some(f64::NAN),
        t if t.eq_ignore_ascii_case("inf")
            || t.eq_ignore_ascii_case("nan")
            || t.contains("inity") =>
        {
            None
        }
        t => t.parse().ok(),
    }
}

// ---------------------------------------------------------------------------------------
// Checking the wiring against the FMUs' model descriptions.
// ---------------------------------------------------------------------------------------

/// One end of a connection, with what the FMU says about that variable, for messages:
/// `couch.achieved_rx (output, Real, rad)`.
#[derive(Debug, Clone, PartialEq)]
pub struct End {
    /// Component name; `None` for a connector of the system itself.
    pub element: Option<String>,
    pub connector: String,
    /// The FMU variable of that name; `None` if unknown (no such component, no such
    /// variable, or a system connector).
    pub variable: Option<VariableInfo>,
}

/// What a message needs to know about an FMU variable.
#[derive(Debug, Clone, PartialEq)]
pub struct VariableInfo {
    pub causality: Causality,
    /// "Real", "Integer", "Boolean", "String" or "Enumeration".
    pub type_name: &'static str,
    pub unit: Option<String>,
}

impl VariableInfo {
    fn of(md: &ModelDescription, v: &ScalarVariable) -> VariableInfo {
        VariableInfo {
            causality: v.causality,
            type_name: v.var_type.type_name(),
            unit: md.unit_of(v).map(str::to_string),
        }
    }
}

impl fmt::Display for VariableInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}, {}", self.causality, self.type_name)?;
        if let Some(u) = &self.unit {
            write!(f, ", {u}")?;
        }
        Ok(())
    }
}

impl fmt::Display for End {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&end_name(self.element.as_deref(), &self.connector))?;
        match &self.variable {
            Some(v) => write!(f, " ({v})"),
            None if self.element.is_none() => write!(f, " (system connector)"),
            None => write!(f, " (?)"),
        }
    }
}

/// What is wrong with one connection.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkProblem {
    /// The start or end names a component the system does not have.
    UnknownComponent {
        element: String,
    },
    /// The start or end names a variable the component's FMU does not have.
    UnknownVariable {
        element: String,
        variable: String,
    },
    /// The start or end is not declared in the component's `ssd:Connectors`.
    UndeclaredConnector {
        element: String,
        connector: String,
    },
    /// A system-level end names a connector the system does not declare.
    UnknownSystemConnector {
        connector: String,
    },
    /// The start is not an output, parameter or calculated parameter.
    StartNotOutput,
    /// The end is not an input or parameter.
    EndNotInput,
    TypeMismatch,
    UnitMismatch,
}

impl fmt::Display for LinkProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LinkProblem::UnknownComponent { element } => {
                write!(f, "the system has no component `{element}`")
            }
            LinkProblem::UnknownVariable { element, variable } => {
                write!(f, "the FMU of `{element}` has no variable `{variable}`")
            }
            LinkProblem::UndeclaredConnector { element, connector } => {
                write!(
                    f,
                    "`{connector}` is not declared in the ssd:Connectors of `{element}`"
                )
            }
            LinkProblem::UnknownSystemConnector { connector } => {
                write!(f, "the system declares no connector `{connector}`")
            }
            LinkProblem::StartNotOutput => {
                f.write_str("start must be an output, parameter or calculatedParameter")
            }
            LinkProblem::EndNotInput => f.write_str("end must be an input or parameter"),
            LinkProblem::TypeMismatch => f.write_str("type mismatch"),
            LinkProblem::UnitMismatch => f.write_str("unit mismatch"),
        }
    }
}

/// What is wrong with a parameter binding.
#[derive(Debug, Clone, PartialEq)]
pub enum BindingProblem {
    UnknownVariable,
    /// The variable exists but is neither a parameter nor an input (its causality is given).
    NotAParameter(Causality),
    /// The value's type differs from the variable's (value type, variable type).
    TypeMismatch(&'static str, &'static str),
    /// The value's unit differs from the variable's (value unit, variable unit).
    UnitMismatch(String, Option<String>),
}

impl fmt::Display for BindingProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BindingProblem::UnknownVariable => f.write_str("the FMU has no such variable"),
            BindingProblem::NotAParameter(c) => {
                write!(
                    f,
                    "the variable is neither a parameter nor an input (causality {c})"
                )
            }
            BindingProblem::TypeMismatch(value, var) => {
                write!(f, "a {value} value for a {var} variable")
            }
            BindingProblem::UnitMismatch(value, var) => {
                write!(
                    f,
                    "value in {value}, variable in {}",
                    var.as_deref().unwrap_or("no unit")
                )
            }
        }
    }
}

/// One problem found by [`check`].
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ConnectionError {
    #[error("component `{component}`: missing FMU file {}", path.display())]
    MissingFmu { component: String, path: PathBuf },
    #[error("component `{component}`: no model description was loaded for it")]
    NoModelDescription { component: String },
    #[error("{start} -> {end}: {problem}")]
    Link {
        start: End,
        end: End,
        problem: LinkProblem,
        line: usize,
    },
    #[error("input {input} is fed by {} connections: from {}", sources.len(), sources.join(", "))]
    InputFedTwice { input: String, sources: Vec<String> },
    #[error("component `{component}` (line {line}): input `{input}` is fed by no connection and set by no parameter binding, so it would silently keep the FMU's start value; connect it, or bind its value in the component's ssd:ParameterBindings")]
    UnfedInput {
        component: String,
        input: String,
        /// Line of the component in the `.ssd`.
        line: usize,
    },
    #[error("component `{component}`: connector `{connector}` is declared ({declared}) but the FMU has it as ({actual})")]
    ConnectorMismatch {
        component: String,
        connector: String,
        declared: String,
        actual: VariableInfo,
    },
    #[error("component `{component}`: connector `{connector}` is declared but the FMU has no such variable")]
    ConnectorNotInFmu {
        component: String,
        connector: String,
    },
    #[error(
        "component `{component}`: parameter binding `{parameter}` = {value}{origin}: {problem}"
    )]
    Binding {
        /// Where the binding is, if in a parameter set file: ` (file:line)`.
        origin: String,
        component: String,
        parameter: String,
        value: ParameterValue,
        problem: BindingProblem,
    },
}

/// Checks the system against the model descriptions of its FMUs (keyed by component name)
/// and returns every problem found, in the order: FMU files, declared connectors, parameter
/// bindings, connections, inputs fed twice.
pub fn check(
    system: &SystemStructure,
    fmus: &HashMap<String, ModelDescription>,
) -> Result<(), Vec<ConnectionError>> {
    let mut errors = Vec::new();

    for c in &system.components {
        let path = system.fmu_path(c);
        if !path.is_file() {
            errors.push(ConnectionError::MissingFmu {
                component: c.name.clone(),
                path,
            });
        } else if !fmus.contains_key(&c.name) {
            errors.push(ConnectionError::NoModelDescription {
                component: c.name.clone(),
            });
        }
    }

    for c in &system.components {
        let Some(md) = fmus.get(&c.name) else {
            continue;
        };
        for conn in &c.connectors {
            match md.variable_by_name(&conn.name) {
                None => errors.push(ConnectionError::ConnectorNotInFmu {
                    component: c.name.clone(),
                    connector: conn.name.clone(),
                }),
                Some(v) => {
                    let actual = VariableInfo::of(md, v);
                    if let Some(declared) = connector_disagrees(conn, &actual) {
                        errors.push(ConnectionError::ConnectorMismatch {
                            component: c.name.clone(),
                            connector: conn.name.clone(),
                            declared,
                            actual,
                        });
                    }
                }
            }
        }
        for p in &c.parameters {
            if let Some(problem) = binding_problem(md, p) {
                errors.push(ConnectionError::Binding {
                    origin: p
                        .file
                        .as_ref()
                        .map_or(String::new(), |f| format!(" ({}:{})", f.display(), p.line)),
                    component: c.name.clone(),
                    parameter: p.name.clone(),
                    value: p.value.clone(),
                    problem,
                });
            }
        }
    }

    for conn in &system.connections {
        let (start, start_problems) = resolve_end(
            system,
            fmus,
            conn.start_element.as_deref(),
            &conn.start_connector,
        );
        let (end, end_problems) = resolve_end(
            system,
            fmus,
            conn.end_element.as_deref(),
            &conn.end_connector,
        );
        let mut problems: Vec<LinkProblem> =
            start_problems.into_iter().chain(end_problems).collect();
        if let Some(s) = &start.variable {
            if !matches!(
                s.causality,
                Causality::Output | Causality::Parameter | Causality::CalculatedParameter
            ) {
                problems.push(LinkProblem::StartNotOutput);
            }
        }
        if let Some(e) = &end.variable {
            if !matches!(e.causality, Causality::Input | Causality::Parameter) {
                problems.push(LinkProblem::EndNotInput);
            }
        }
        if let (Some(s), Some(e)) = (&start.variable, &end.variable) {
            if s.type_name != e.type_name {
                problems.push(LinkProblem::TypeMismatch);
            } else if s.unit != e.unit {
                problems.push(LinkProblem::UnitMismatch);
            }
        }
        for problem in problems {
            errors.push(ConnectionError::Link {
                start: start.clone(),
                end: end.clone(),
                problem,
                line: conn.line,
            });
        }
    }

    let mut feeds: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for conn in &system.connections {
        feeds.entry(conn.end()).or_default().push(conn.start());
    }
    for (input, sources) in feeds {
        if sources.len() > 1 {
            errors.push(ConnectionError::InputFedTwice { input, sources });
        }
    }

    if errors.is_empty() {
        Ok(())
    } else {
        Err(errors)
    }
}

/// The inputs of the system's FMUs (`md_of` gives a component's model description) that no
/// connection feeds and no parameter binding of the `.ssd` sets, but for the `driven` ones
/// (component, variable) that the master sets itself: such an input would silently keep the
/// FMU's start value (issue #17, item 8). In component order, then the FMU's.
pub fn unfed_inputs<'a>(
    system: &SystemStructure,
    md_of: impl Fn(&str) -> Option<&'a ModelDescription>,
    driven: &[(&str, &str)],
) -> Vec<ConnectionError> {
    let fed: std::collections::HashSet<String> =
        system.connections.iter().map(Connection::end).collect();
    let mut unfed = Vec::new();
    for c in &system.components {
        let Some(md) = md_of(&c.name) else {
            continue;
        };
        for v in md.variables_with(Causality::Input) {
            let ok = fed.contains(&end_name(Some(&c.name), &v.name))
                || c.parameters.iter().any(|p| p.name == v.name)
                || driven.contains(&(c.name.as_str(), v.name.as_str()));
            if !ok {
                unfed.push(ConnectionError::UnfedInput {
                    component: c.name.clone(),
                    input: v.name.clone(),
                    line: c.line,
                });
            }
        }
    }
    unfed
}

/// The end's description and what is wrong with it by itself.
fn resolve_end(
    system: &SystemStructure,
    fmus: &HashMap<String, ModelDescription>,
    element: Option<&str>,
    connector: &str,
) -> (End, Vec<LinkProblem>) {
    let mut end = End {
        element: element.map(str::to_string),
        connector: connector.to_string(),
        variable: None,
    };
    let mut problems = Vec::new();
    match element {
        None => {
            if !system.connectors.iter().any(|c| c.name == connector) {
                problems.push(LinkProblem::UnknownSystemConnector {
                    connector: connector.to_string(),
                });
            }
        }
        Some(element) => match system.component(element) {
            None => problems.push(LinkProblem::UnknownComponent {
                element: element.to_string(),
            }),
            Some(component) => {
                if let Some(md) = fmus.get(element) {
                    match md.variable_by_name(connector) {
                        Some(v) => end.variable = Some(VariableInfo::of(md, v)),
                        None => problems.push(LinkProblem::UnknownVariable {
                            element: element.to_string(),
                            variable: connector.to_string(),
                        }),
                    }
                }
                // Only worth saying when the FMU does have the variable; otherwise the
                // missing variable is the one thing to fix.
                if end.variable.is_some()
                    && !component.connectors.is_empty()
                    && component.connector(connector).is_none()
                {
                    problems.push(LinkProblem::UndeclaredConnector {
                        element: element.to_string(),
                        connector: connector.to_string(),
                    });
                }
            }
        },
    }
    (end, problems)
}

/// `Some(declared description)` if the `.ssd`'s connector declaration contradicts the FMU.
fn connector_disagrees(conn: &Connector, actual: &VariableInfo) -> Option<String> {
    let kind_ok = conn.kind.causality().is_none_or(|c| c == actual.causality);
    let (type_ok, unit_ok) = match &conn.data_type {
        None => (true, true),
        Some(dt) => (
            dt.type_name() == actual.type_name,
            dt.type_name() != "Real" || dt.unit() == actual.unit.as_deref(),
        ),
    };
    if kind_ok && type_ok && unit_ok {
        return None;
    }
    let mut declared = conn.kind.as_str().to_string();
    if let Some(dt) = &conn.data_type {
        declared.push_str(", ");
        declared.push_str(dt.type_name());
        if let Some(u) = dt.unit() {
            declared.push_str(", ");
            declared.push_str(u);
        }
    }
    Some(declared)
}

fn binding_problem(md: &ModelDescription, p: &Parameter) -> Option<BindingProblem> {
    let Some(v) = md.variable_by_name(&p.name) else {
        return Some(BindingProblem::UnknownVariable);
    };
    // A binding sets a parameter, or an input's value before initialisation (FMI 2.0 allows
    // fmi2Set* on inputs in Instantiated and Initialization Mode): its start value.
    if !matches!(v.causality, Causality::Parameter | Causality::Input) {
        return Some(BindingProblem::NotAParameter(v.causality));
    }
    let var_type = v.var_type.type_name();
    // An ssv:Integer may set an FMI Enumeration (its value is the item's integer).
    let type_ok = p.value.type_name() == var_type
        || (matches!(p.value, ParameterValue::Integer(_))
            && matches!(v.var_type, VariableType::Enumeration { .. }));
    if !type_ok {
        return Some(BindingProblem::TypeMismatch(p.value.type_name(), var_type));
    }
    if let ParameterValue::Real { unit: Some(u), .. } = &p.value {
        let var_unit = md.unit_of(v);
        if var_unit != Some(u.as_str()) {
            return Some(BindingProblem::UnitMismatch(
                u.clone(),
                var_unit.map(str::to_string),
            ));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_and_column_of_offsets() {
        // Expected by counting by hand: offset 4 is the 'c' on line 2, column 2.
        let ctx = Ctx {
            file: Path::new("x.ssd"),
            text: "ab\nxcd\n",
            base: Path::new(""),
            label: Path::new(""),
        };
        assert_eq!(ctx.line_col(0), (1, 1));
        assert_eq!(ctx.line_col(4), (2, 2));
    }

    #[test]
    fn xs_double_spellings() {
        // XML Schema 1.0 Part 2, section 3.2.5: INF, -INF, NaN and decimal/scientific forms.
        assert_eq!(parse_xs_double("1.5e3"), Some(1500.0));
        assert_eq!(parse_xs_double("-INF"), Some(f64::NEG_INFINITY));
        assert!(parse_xs_double("NaN").unwrap().is_nan());
        assert_eq!(parse_xs_double("inf"), None);
        assert_eq!(parse_xs_double("1,5"), None);
    }
}
