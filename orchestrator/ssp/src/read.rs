//! Reading an `.ssd`: quick-xml events become a tree of [`Node`]s (namespaces resolved,
//! offsets kept for messages), and the tree becomes the plain data of [`SystemStructure`].
//! Every error names the file, line, column and element (see [`SsdError`]).

use std::collections::HashSet;
use std::path::Path;

use quick_xml::events::{BytesStart, Event};
use quick_xml::name::ResolveResult;
use quick_xml::NsReader;

use super::*;

/// Parses `.ssd` text into a system, sources resolving against `base`, named `label`.
pub(crate) fn system_structure(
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
