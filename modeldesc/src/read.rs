//! Reading modelDescription.xml.
//!
//! Two passes: quick-xml's event reader builds a small element tree (names, unescaped
//! attributes, children, byte offset of each start tag), then the tree is converted into
//! the data model. Elements and attributes the converter does not ask for — vendor
//! extensions, `VendorAnnotations`, `Annotations`, `SourceFiles`, FMI 3 leftovers — are
//! simply never looked at, so they cannot make reading fail. Only well-formedness and
//! the attributes FMI 2.0 requires are enforced here; everything else is left to
//! [`crate::validate`].

use crate::model::*;
use quick_xml::events::{BytesStart, Event};
use quick_xml::Reader;

/// A modelDescription.xml that could not be read; the message names line and column.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct ParseError {
    pub message: String,
    pub line: Option<usize>,
    pub column: Option<usize>,
}

impl ParseError {
    /// An error at byte `offset` of `xml`; `what` is prefixed to "at line L, column C: ".
    fn at(xml: &str, offset: usize, what: &str, detail: impl std::fmt::Display) -> ParseError {
        let (line, column) = line_column(xml, offset);
        ParseError {
            message: format!("{what} at line {line}, column {column}: {detail}"),
            line: Some(line),
            column: Some(column),
        }
    }
}

/// 1-based line and column (in characters) of byte `offset` in `text`.
pub(crate) fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

impl ModelDescription {
    /// Parses an FMI 2.0 modelDescription.xml.
    ///
    /// Absent optional attributes take their FMI 2.0 defaults (causality="local",
    /// variability="continuous", capability flags false, ...). Fails on malformed XML
    /// (with line and column), on a missing required attribute (naming the element and,
    /// when known, the variable) and on attribute values that do not parse (naming the
    /// variable and the attribute). Does not check the spec's consistency rules; run
    /// [`crate::validate`] for those.
    pub fn from_xml(xml: &str) -> Result<ModelDescription, ParseError> {
        let root = parse_tree(xml)?;
        Converter { xml }.model_description(&root)
    }
}

// ---------------------------------------------------------------------------------------
// Pass 1: XML text -> element tree.
// ---------------------------------------------------------------------------------------

/// One element: its name, unescaped attributes in document order, child elements and the
/// byte offset of its `<`. Text content is dropped: FMI 2.0 has none.
#[derive(Debug)]
struct Element {
    name: String,
    attrs: Vec<(String, String)>,
    children: Vec<Element>,
    offset: usize,
}

impl Element {
    fn attr(&self, name: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }

    fn child(&self, name: &str) -> Option<&Element> {
        self.children.iter().find(|c| c.name == name)
    }

    fn children_named<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a Element> + 'a {
        self.children.iter().filter(move |c| c.name == name)
    }
}

fn parse_tree(xml: &str) -> Result<Element, ParseError> {
    // quick-xml skips a byte-order mark without counting it in its positions; strip it
    // here and add its length back, so that offsets stay offsets into `xml`.
    let (body, bom) = match xml.strip_prefix('\u{FEFF}') {
        Some(body) => (body, '\u{FEFF}'.len_utf8() as u64),
        None => (xml, 0),
    };
    let malformed = |offset: u64, detail: &dyn std::fmt::Display| {
        ParseError::at(xml, offset as usize, "malformed XML", detail)
    };
    let mut reader = Reader::from_str(body);
    // Start and end tag names must match (quick-xml's default, stated because we rely on it).
    reader.config_mut().check_end_names = true;

    let mut stack: Vec<Element> = Vec::new();
    let mut root: Option<Element> = None;
    loop {
        // With text left untrimmed, the position before an event is the `<` of its markup.
        let offset = reader.buffer_position() + bom;
        let event = reader
            .read_event()
            .map_err(|e| malformed(reader.error_position() + bom, &e))?;
        match event {
            Event::Start(start) | Event::Empty(start) if root.is_some() && stack.is_empty() => {
                let name = String::from_utf8_lossy(start.name().as_ref()).into_owned();
                return Err(malformed(
                    offset,
                    &format!("element <{name}> after the end of the root element"),
                ));
            }
            Event::Start(start) => {
                stack.push(element(xml, &start, offset as usize)?);
            }
            Event::Empty(start) => {
                let el = element(xml, &start, offset as usize)?;
                match stack.last_mut() {
                    Some(parent) => parent.children.push(el),
                    None => root = Some(el),
                }
            }
            Event::End(_) => {
                // quick-xml has checked that the name matches the open element.
                let el = stack.pop().expect("quick-xml reports unmatched end tags");
                match stack.last_mut() {
                    Some(parent) => parent.children.push(el),
                    None => root = Some(el),
                }
            }
            Event::Text(text)
                if stack.is_empty() && !text.iter().all(|b| b.is_ascii_whitespace()) =>
            {
                return Err(malformed(offset, &"text outside the root element"));
            }
            Event::Eof => break,
            // Text, CDATA, comments, declarations, processing instructions, DOCTYPE,
            // entity references in text: FMI 2.0 gives them no meaning.
            _ => {}
        }
    }
    if let Some(open) = stack.last() {
        let (line, column) = line_column(xml, open.offset);
        return Err(malformed(
            xml.len() as u64,
            &format!("unexpected end of document: <{}> opened at line {line}, column {column} is not closed", open.name),
        ));
    }
    root.ok_or_else(|| malformed(xml.len() as u64, &"the document has no root element"))
}

fn element(xml: &str, start: &BytesStart, offset: usize) -> Result<Element, ParseError> {
    let name = String::from_utf8_lossy(start.name().as_ref()).into_owned();
    let mut attrs = Vec::new();
    for attr in start.attributes() {
        let attr = attr.map_err(|e| {
            ParseError::at(
                xml,
                offset,
                "malformed XML",
                format_args!("in <{name}>: {e}"),
            )
        })?;
        let key = String::from_utf8_lossy(attr.key.as_ref()).into_owned();
        let value = attr.unescape_value().map_err(|e| {
            ParseError::at(
                xml,
                offset,
                "malformed XML",
                format_args!("in attribute {key} of <{name}>: {e}"),
            )
        })?;
        attrs.push((key, value.into_owned()));
    }
    Ok(Element {
        name,
        attrs,
        children: Vec::new(),
        offset,
    })
}

// ---------------------------------------------------------------------------------------
// Pass 2: element tree -> data model.
// ---------------------------------------------------------------------------------------

struct Converter<'x> {
    xml: &'x str,
}

/// What an error is about: the element, and the variable (or unit, type) name when known.
/// `ScalarVariable "h"`, `CoSimulation`, `DisplayUnit "deg" of Unit "rad"`.
type Subject = String;

impl Converter<'_> {
    fn error(&self, el: &Element, subject: &str, detail: impl std::fmt::Display) -> ParseError {
        ParseError::at(self.xml, el.offset, subject, detail)
    }

    fn required<'e>(
        &self,
        el: &'e Element,
        subject: &str,
        attr: &str,
    ) -> Result<&'e str, ParseError> {
        el.attr(attr).ok_or_else(|| {
            self.error(
                el,
                subject,
                format_args!("missing required attribute \"{attr}\""),
            )
        })
    }

    /// Parses an optional attribute with `parse`; `kind` names the expected type in errors.
    fn opt<T>(
        &self,
        el: &Element,
        subject: &str,
        attr: &str,
        kind: &str,
        parse: impl Fn(&str) -> Option<T>,
    ) -> Result<Option<T>, ParseError> {
        match el.attr(attr) {
            None => Ok(None),
            Some(raw) => parse(raw).map(Some).ok_or_else(|| {
                self.error(
                    el,
                    subject,
                    format_args!("attribute {attr}=\"{raw}\" is not a valid {kind}"),
                )
            }),
        }
    }

    fn opt_f64(&self, el: &Element, subject: &str, attr: &str) -> Result<Option<f64>, ParseError> {
        self.opt(el, subject, attr, "number (xs:double)", parse_f64)
    }

    fn opt_i32(&self, el: &Element, subject: &str, attr: &str) -> Result<Option<i32>, ParseError> {
        self.opt(el, subject, attr, "integer (xs:int)", |s| {
            s.trim().parse().ok()
        })
    }

    fn opt_u32(&self, el: &Element, subject: &str, attr: &str) -> Result<Option<u32>, ParseError> {
        self.opt(
            el,
            subject,
            attr,
            "unsigned integer (xs:unsignedInt)",
            |s| s.trim().parse().ok(),
        )
    }

    fn opt_bool(
        &self,
        el: &Element,
        subject: &str,
        attr: &str,
    ) -> Result<Option<bool>, ParseError> {
        self.opt(
            el,
            subject,
            attr,
            "boolean (true, false, 1 or 0)",
            parse_bool,
        )
    }

    /// A boolean attribute whose absence means false (every FMI 2.0 flag).
    fn flag(&self, el: &Element, subject: &str, attr: &str) -> Result<bool, ParseError> {
        Ok(self.opt_bool(el, subject, attr)?.unwrap_or(false))
    }

    fn string(el: &Element, attr: &str) -> Option<String> {
        el.attr(attr).map(str::to_owned)
    }

    fn model_description(&self, root: &Element) -> Result<ModelDescription, ParseError> {
        let s = "fmiModelDescription";
        if root.name != s {
            return Err(self.error(
                root,
                "root element",
                format_args!("expected <fmiModelDescription>, found <{}>", root.name),
            ));
        }
        let fmi_version = self.required(root, s, "fmiVersion")?;
        // FMI 1.0 and 3.0 use other element and attribute names; reading them as 2.0 would
        // only produce misleading errors.
        if !fmi_version.starts_with("2.") {
            return Err(self.error(
                root,
                s,
                format_args!(
                    "fmiVersion=\"{fmi_version}\" is not supported: this reader reads FMI 2.0"
                ),
            ));
        }
        let mut md = ModelDescription {
            fmi_version: fmi_version.to_owned(),
            model_name: self.required(root, s, "modelName")?.to_owned(),
            guid: self.required(root, s, "guid")?.to_owned(),
            description: Self::string(root, "description"),
            author: Self::string(root, "author"),
            version: Self::string(root, "version"),
            copyright: Self::string(root, "copyright"),
            license: Self::string(root, "license"),
            generation_tool: Self::string(root, "generationTool"),
            generation_date_and_time: Self::string(root, "generationDateAndTime"),
            variable_naming_convention: Self::string(root, "variableNamingConvention"),
            number_of_event_indicators: self.opt_u32(root, s, "numberOfEventIndicators")?,
            has_model_exchange: root.child("ModelExchange").is_some(),
            ..ModelDescription::default()
        };
        if let Some(cs) = root.child("CoSimulation") {
            md.co_simulation = Some(self.co_simulation(cs)?);
        }
        for units in root.children_named("UnitDefinitions") {
            for unit in units.children_named("Unit") {
                md.unit_definitions.push(self.unit(unit)?);
            }
        }
        for types in root.children_named("TypeDefinitions") {
            for t in types.children_named("SimpleType") {
                md.type_definitions.push(self.simple_type(t)?);
            }
        }
        for categories in root.children_named("LogCategories") {
            for c in categories.children_named("Category") {
                let name = self
                    .required(c, "LogCategories/Category", "name")?
                    .to_owned();
                md.log_categories.push(LogCategory {
                    name,
                    description: Self::string(c, "description"),
                });
            }
        }
        if let Some(de) = root.child("DefaultExperiment") {
            let s = "DefaultExperiment";
            md.default_experiment = Some(DefaultExperiment {
                start_time: self.opt_f64(de, s, "startTime")?,
                stop_time: self.opt_f64(de, s, "stopTime")?,
                tolerance: self.opt_f64(de, s, "tolerance")?,
                step_size: self.opt_f64(de, s, "stepSize")?,
            });
        }
        for vars in root.children_named("ModelVariables") {
            for sv in vars.children_named("ScalarVariable") {
                let index = md.model_variables.len() + 1;
                md.model_variables.push(self.scalar_variable(sv, index)?);
            }
        }
        if let Some(ms) = root.child("ModelStructure") {
            md.model_structure = self.model_structure(ms)?;
        }
        Ok(md)
    }

    fn co_simulation(&self, cs: &Element) -> Result<CoSimulation, ParseError> {
        let s = "CoSimulation";
        Ok(CoSimulation {
            model_identifier: self.required(cs, s, "modelIdentifier")?.to_owned(),
            needs_execution_tool: self.flag(cs, s, "needsExecutionTool")?,
            can_handle_variable_communication_step_size: self.flag(
                cs,
                s,
                "canHandleVariableCommunicationStepSize",
            )?,
            can_interpolate_inputs: self.flag(cs, s, "canInterpolateInputs")?,
            max_output_derivative_order: self
                .opt_u32(cs, s, "maxOutputDerivativeOrder")?
                .unwrap_or(0),
            // Sic: the FMI 2.0 schema spells it "Asynchronuously".
            can_run_asynchronuously: self.flag(cs, s, "canRunAsynchronuously")?,
            can_be_instantiated_only_once_per_process: self.flag(
                cs,
                s,
                "canBeInstantiatedOnlyOncePerProcess",
            )?,
            can_not_use_memory_management_functions: self.flag(
                cs,
                s,
                "canNotUseMemoryManagementFunctions",
            )?,
            can_get_and_set_fmu_state: self.flag(cs, s, "canGetAndSetFMUstate")?,
            can_serialize_fmu_state: self.flag(cs, s, "canSerializeFMUstate")?,
            provides_directional_derivative: self.flag(cs, s, "providesDirectionalDerivative")?,
        })
    }

    fn unit(&self, el: &Element) -> Result<Unit, ParseError> {
        let name = self
            .required(el, "UnitDefinitions/Unit", "name")?
            .to_owned();
        let s: Subject = format!("Unit \"{name}\"");
        let base_unit = match el.child("BaseUnit") {
            None => None,
            Some(b) => {
                let s = format!("BaseUnit of {s}");
                let exp = |attr| Ok::<_, ParseError>(self.opt_i32(b, &s, attr)?.unwrap_or(0));
                Some(BaseUnit {
                    kg: exp("kg")?,
                    m: exp("m")?,
                    s: exp("s")?,
                    a: exp("A")?,
                    k: exp("K")?,
                    mol: exp("mol")?,
                    cd: exp("cd")?,
                    rad: exp("rad")?,
                    factor: self.opt_f64(b, &s, "factor")?.unwrap_or(1.0),
                    offset: self.opt_f64(b, &s, "offset")?.unwrap_or(0.0),
                })
            }
        };
        let mut display_units = Vec::new();
        for d in el.children_named("DisplayUnit") {
            let dname = self
                .required(d, &format!("DisplayUnit of {s}"), "name")?
                .to_owned();
            let ds = format!("DisplayUnit \"{dname}\" of {s}");
            display_units.push(DisplayUnit {
                factor: self.opt_f64(d, &ds, "factor")?.unwrap_or(1.0),
                offset: self.opt_f64(d, &ds, "offset")?.unwrap_or(0.0),
                name: dname,
            });
        }
        Ok(Unit {
            name,
            base_unit,
            display_units,
        })
    }

    fn real_attributes(&self, el: &Element, s: &str) -> Result<RealAttributes, ParseError> {
        Ok(RealAttributes {
            quantity: Self::string(el, "quantity"),
            unit: Self::string(el, "unit"),
            display_unit: Self::string(el, "displayUnit"),
            relative_quantity: self.flag(el, s, "relativeQuantity")?,
            min: self.opt_f64(el, s, "min")?,
            max: self.opt_f64(el, s, "max")?,
            nominal: self.opt_f64(el, s, "nominal")?,
            unbounded: self.flag(el, s, "unbounded")?,
        })
    }

    fn integer_attributes(&self, el: &Element, s: &str) -> Result<IntegerAttributes, ParseError> {
        Ok(IntegerAttributes {
            quantity: Self::string(el, "quantity"),
            min: self.opt_i32(el, s, "min")?,
            max: self.opt_i32(el, s, "max")?,
        })
    }

    fn simple_type(&self, el: &Element) -> Result<SimpleType, ParseError> {
        let name = self
            .required(el, "TypeDefinitions/SimpleType", "name")?
            .to_owned();
        let s: Subject = format!("SimpleType \"{name}\"");
        let Some(t) = el.children.iter().find(|c| is_type_element(&c.name)) else {
            return Err(self.error(
                el,
                &s,
                "no type element (Real, Integer, Boolean, String or Enumeration)",
            ));
        };
        let kind = match t.name.as_str() {
            "Real" => TypeKind::Real(self.real_attributes(t, &s)?),
            "Integer" => TypeKind::Integer(self.integer_attributes(t, &s)?),
            "Boolean" => TypeKind::Boolean,
            "String" => TypeKind::String,
            _ => {
                let mut items = Vec::new();
                for item in t.children_named("Item") {
                    let iname = self
                        .required(item, &format!("Item of {s}"), "name")?
                        .to_owned();
                    let is = format!("Item \"{iname}\" of {s}");
                    let value = self.opt_i32(item, &is, "value")?.ok_or_else(|| {
                        self.error(item, &is, "missing required attribute \"value\"")
                    })?;
                    items.push(EnumItem {
                        name: iname,
                        value,
                        description: Self::string(item, "description"),
                    });
                }
                TypeKind::Enumeration {
                    quantity: Self::string(t, "quantity"),
                    items,
                }
            }
        };
        Ok(SimpleType {
            name,
            description: Self::string(el, "description"),
            kind,
        })
    }

    fn scalar_variable(&self, el: &Element, index: usize) -> Result<ScalarVariable, ParseError> {
        let name = self
            .required(el, &format!("ScalarVariable (index {index})"), "name")?
            .to_owned();
        let s: Subject = format!("ScalarVariable \"{name}\"");
        let value_reference = self
            .opt_u32(el, &s, "valueReference")?
            .ok_or_else(|| self.error(el, &s, "missing required attribute \"valueReference\""))?;
        let causality = self
            .opt(el, &s, "causality", "causality", Causality::from_fmi)?
            .unwrap_or_default();
        let variability = self
            .opt(el, &s, "variability", "variability", Variability::from_fmi)?
            .unwrap_or_default();
        let initial = self.opt(el, &s, "initial", "initial", Initial::from_fmi)?;
        let can_handle_multiple_set_per_time_instant =
            self.opt_bool(el, &s, "canHandleMultipleSetPerTimeInstant")?;

        let Some(t) = el.children.iter().find(|c| is_type_element(&c.name)) else {
            return Err(self.error(
                el,
                &s,
                "no type element (Real, Integer, Boolean, String or Enumeration)",
            ));
        };
        let declared_type = Self::string(t, "declaredType");
        let var_type = match t.name.as_str() {
            "Real" => VariableType::Real {
                attrs: self.real_attributes(t, &s)?,
                declared_type,
                start: self.opt_f64(t, &s, "start")?,
                derivative: self.opt_u32(t, &s, "derivative")?,
                reinit: self.flag(t, &s, "reinit")?,
            },
            "Integer" => VariableType::Integer {
                attrs: self.integer_attributes(t, &s)?,
                declared_type,
                start: self.opt_i32(t, &s, "start")?,
            },
            "Boolean" => VariableType::Boolean {
                declared_type,
                start: self.opt_bool(t, &s, "start")?,
            },
            "String" => VariableType::String {
                declared_type,
                start: Self::string(t, "start"),
            },
            _ => VariableType::Enumeration {
                declared_type: declared_type.ok_or_else(|| {
                    self.error(
                        t,
                        &s,
                        "missing required attribute \"declaredType\" of <Enumeration>",
                    )
                })?,
                quantity: Self::string(t, "quantity"),
                min: self.opt_i32(t, &s, "min")?,
                max: self.opt_i32(t, &s, "max")?,
                start: self.opt_i32(t, &s, "start")?,
            },
        };
        Ok(ScalarVariable {
            name,
            value_reference,
            description: Self::string(el, "description"),
            causality,
            variability,
            initial,
            can_handle_multiple_set_per_time_instant,
            var_type,
        })
    }

    fn model_structure(&self, el: &Element) -> Result<ModelStructure, ParseError> {
        let list = |name: &str| -> Result<Vec<Unknown>, ParseError> {
            let mut out = Vec::new();
            for group in el.children_named(name) {
                for u in group.children_named("Unknown") {
                    out.push(self.unknown(u, &format!("ModelStructure/{name}/Unknown"))?);
                }
            }
            Ok(out)
        };
        Ok(ModelStructure {
            outputs: list("Outputs")?,
            derivatives: list("Derivatives")?,
            initial_unknowns: list("InitialUnknowns")?,
        })
    }

    fn unknown(&self, el: &Element, s: &str) -> Result<Unknown, ParseError> {
        let index = self
            .opt_u32(el, s, "index")?
            .ok_or_else(|| self.error(el, s, "missing required attribute \"index\""))?;
        let dependencies = self.opt(el, s, "dependencies", "list of variable indices", |raw| {
            raw.split_whitespace()
                .map(|t| t.parse::<u32>().ok())
                .collect::<Option<Vec<u32>>>()
        })?;
        let dependencies_kind = el
            .attr("dependenciesKind")
            .map(|raw| raw.split_whitespace().map(str::to_owned).collect());
        Ok(Unknown {
            index,
            dependencies,
            dependencies_kind,
        })
    }
}

fn is_type_element(name: &str) -> bool {
    matches!(
        name,
        "Real" | "Integer" | "Boolean" | "String" | "Enumeration"
    )
}

/// xs:double: decimal or scientific notation, plus "INF", "-INF" and "NaN" (which Rust's
/// parser also accepts, case-insensitively). Surrounding whitespace is collapsed by XSD.
fn parse_f64(s: &str) -> Option<f64> {
    s.trim().parse().ok()
}

/// xs:boolean: "true", "false", "1", "0".
fn parse_bool(s: &str) -> Option<bool> {
    match s.trim() {
        "true" | "1" => Some(true),
        "false" | "0" => Some(false),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const VENDOR: &str = include_str!("../tests/fixtures/vendor_bouncing_ball.xml");
    const DAHLQUIST: &str = include_str!("../tests/fixtures/dahlquist.xml");
    const MISMATCHED: &str = include_str!("../tests/fixtures/malformed_mismatched_tag.xml");

    /// A minimal document with `vars` as the content of ModelVariables.
    fn doc(vars: &str) -> String {
        format!(
            "<?xml version=\"1.0\"?>\n<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\">\n\
             <CoSimulation modelIdentifier=\"M\"/>\n<ModelVariables>\n{vars}\n</ModelVariables>\n\
             <ModelStructure/>\n</fmiModelDescription>\n"
        )
    }

    fn err(xml: &str) -> ParseError {
        ModelDescription::from_xml(xml).expect_err("document should be rejected")
    }

    #[test]
    fn vendor_description_root_and_capabilities() {
        // Expected values: the attributes written in the fixture.
        let md = ModelDescription::from_xml(VENDOR).unwrap();
        assert_eq!(md.fmi_version, "2.0");
        assert_eq!(md.model_name, "BouncingBall");
        assert_eq!(md.guid, "{1AE5E10D-9521-4DE3-80B9-D0EAAA7D5AF1}");
        assert_eq!(md.author.as_deref(), Some("A. Vendor & Co.")); // &amp; unescaped
        assert_eq!(md.version.as_deref(), Some("1.0.1"));
        assert_eq!(md.license.as_deref(), Some("BSD-2-Clause"));
        assert_eq!(
            md.generation_date_and_time.as_deref(),
            Some("2026-12-13T21:00:00Z")
        );
        assert_eq!(md.variable_naming_convention.as_deref(), Some("structured"));
        assert_eq!(md.number_of_event_indicators, Some(1));
        assert!(md.has_model_exchange);
        let cs = md.co_simulation.as_ref().unwrap();
        assert_eq!(cs.model_identifier, "BouncingBall");
        assert!(cs.can_handle_variable_communication_step_size);
        assert!(!cs.can_interpolate_inputs); // given as "false"
        assert_eq!(cs.max_output_derivative_order, 1);
        assert!(cs.can_not_use_memory_management_functions); // given as "1"
        assert!(cs.can_get_and_set_fmu_state && cs.can_serialize_fmu_state);
        assert!(!cs.provides_directional_derivative);
        // Absent flags default to false (FMI 2.0 schema).
        assert!(!cs.needs_execution_tool && !cs.can_run_asynchronuously);
        assert!(!cs.can_be_instantiated_only_once_per_process);
    }

    #[test]
    fn vendor_description_units_types_categories_experiment() {
        let md = ModelDescription::from_xml(VENDOR).unwrap();
        let names: Vec<&str> = md
            .unit_definitions
            .iter()
            .map(|u| u.name.as_str())
            .collect();
        assert_eq!(names, ["s", "m", "m/s", "m/s2", "rad", "degC"]);
        let m = md.unit("m").unwrap();
        assert_eq!(
            m.base_unit,
            Some(BaseUnit {
                m: 1,
                ..BaseUnit::default()
            })
        );
        assert_eq!(m.display_units, [DisplayUnit::new("mm", 1000.0)]);
        let ms2 = md.unit("m/s2").unwrap().base_unit.clone().unwrap();
        assert_eq!((ms2.m, ms2.s, ms2.factor, ms2.offset), (1, -2, 1.0, 0.0));
        let deg = md.unit("rad").unwrap().display_unit("deg").unwrap();
        assert_eq!(deg.factor, 57.29577951308232);
        assert_eq!(deg.offset, 0.0);
        // 180/pi within one rounding: the factor is the one from the fixture, not recomputed.
        assert!((deg.to_display(std::f64::consts::PI) - 180.0).abs() < 1e-12);
        let deg_c = md.unit("degC").unwrap();
        assert_eq!(deg_c.base_unit.as_ref().unwrap().k, 1);
        assert_eq!(deg_c.base_unit.as_ref().unwrap().offset, 273.15);
        // 20 degC is 68 degF: 1.8 * 20 + 32.
        assert_eq!(deg_c.display_unit("degF").unwrap().to_display(20.0), 68.0);

        assert_eq!(md.type_definitions.len(), 6);
        let angle = md.simple_type("Modelica.SIunits.Angle").unwrap();
        assert_eq!(angle.description.as_deref(), Some("Plane angle"));
        let TypeKind::Real(r) = &angle.kind else {
            panic!("Angle is a Real type")
        };
        assert_eq!(r.unit.as_deref(), Some("rad"));
        assert_eq!(r.display_unit.as_deref(), Some("deg"));
        // The fixture writes 2*pi to 16 digits, which is exactly the f64 TAU.
        assert_eq!(r.min, Some(-std::f64::consts::TAU));
        assert_eq!(r.max, Some(std::f64::consts::TAU));
        let TypeKind::Enumeration { items, quantity } =
            &md.simple_type("Modelica.Blocks.Types.Init").unwrap().kind
        else {
            panic!("Init is an enumeration")
        };
        assert_eq!(quantity, &None);
        assert_eq!(items.len(), 3);
        assert_eq!(items[0].name, "NoInit");
        assert_eq!(items[0].description.as_deref(), Some("No initialization"));
        assert_eq!(items[2].value, 3);
        let TypeKind::Integer(i) = &md.simple_type("Counter").unwrap().kind else {
            panic!()
        };
        assert_eq!((i.min, i.max), (Some(0), Some(1000)));

        assert_eq!(md.log_categories.len(), 2);
        assert_eq!(
            md.log_categories[1],
            LogCategory {
                name: "logStatusError".into(),
                description: None
            }
        );
        let de = md.default_experiment.as_ref().unwrap();
        // "1E-4" (capital exponent) and "1e-2" are both xs:double.
        assert_eq!(
            (de.start_time, de.stop_time, de.tolerance, de.step_size),
            (Some(0.0), Some(3.0), Some(1e-4), Some(1e-2))
        );
    }

    #[test]
    fn vendor_description_variables() {
        let md = ModelDescription::from_xml(VENDOR).unwrap();
        // 14 ScalarVariables; the dymola:Alias element among them is skipped.
        assert_eq!(md.model_variables.len(), 14);

        let time = &md.model_variables[0];
        assert_eq!(
            (time.causality, time.variability, time.initial),
            (Causality::Independent, Variability::Continuous, None)
        );
        assert_eq!(time.description.as_deref(), Some("Simulation time"));

        let h = md.variable_by_name("h").unwrap();
        assert_eq!(h.value_reference, 1);
        assert_eq!(
            (h.causality, h.variability, h.initial),
            (
                Causality::Output,
                Variability::Continuous,
                Some(Initial::Exact)
            )
        );
        let VariableType::Real {
            attrs,
            declared_type,
            start,
            derivative,
            reinit,
        } = &h.var_type
        else {
            panic!()
        };
        assert_eq!(declared_type.as_deref(), Some("Modelica.SIunits.Position"));
        assert_eq!(
            (*start, attrs.min, attrs.max, attrs.nominal),
            (Some(1.0), Some(0.0), None, Some(1.0))
        );
        assert_eq!((*derivative, *reinit), (None, false));
        assert_eq!(md.unit_of(h), Some("m")); // inherited from the declared type
        assert_eq!(md.display_unit_of(h), Some("mm"));

        let der_h = md.variable_by_name("der(h)").unwrap();
        // variability absent: "continuous"; causality given.
        assert_eq!(
            (der_h.causality, der_h.variability),
            (Causality::Local, Variability::Continuous)
        );
        let VariableType::Real { derivative, .. } = &der_h.var_type else {
            panic!()
        };
        assert_eq!(*derivative, Some(2));

        let v = md.variable_by_name("v").unwrap();
        let VariableType::Real { attrs, reinit, .. } = &v.var_type else {
            panic!()
        };
        assert!(*reinit && attrs.unbounded && !attrs.relative_quantity);

        // causality absent: "local" (FMI 2.0 schema default).
        let der_v = md.variable_by_name("der(v)").unwrap();
        assert_eq!(der_v.causality, Causality::Local);

        let e = md.variable_by_name("e").unwrap();
        assert_eq!(
            (e.causality, e.variability, e.initial),
            (Causality::Parameter, Variability::Tunable, None)
        );
        assert_eq!(e.effective_initial(), Some(Initial::Exact));
        let VariableType::Real { attrs, start, .. } = &e.var_type else {
            panic!()
        };
        assert_eq!(
            (attrs.min, attrs.max, *start),
            (Some(0.5), Some(1.0), Some(0.7))
        );

        let v_min = md.variable_by_name("v_min").unwrap();
        assert_eq!(
            (v_min.causality, v_min.variability),
            (Causality::Local, Variability::Constant)
        );

        let tilt = md.variable_by_name("tilt").unwrap();
        let VariableType::Real { attrs, .. } = &tilt.var_type else {
            panic!()
        };
        assert_eq!(attrs.display_unit.as_deref(), Some("deg"));
        assert_eq!(attrs.unit, None);
        assert_eq!(md.unit_of(tilt), Some("rad"));

        let bounces = md.variable_by_name("bounces").unwrap();
        assert_eq!(
            bounces.var_type,
            VariableType::Integer {
                attrs: IntegerAttributes::default(),
                declared_type: Some("Counter".into()),
                start: None
            }
        );
        let contact = md.variable_by_name("ground.contact").unwrap();
        assert_eq!(
            contact.can_handle_multiple_set_per_time_instant,
            Some(false)
        );
        assert_eq!(
            contact.var_type,
            VariableType::Boolean {
                declared_type: None,
                start: None
            }
        );

        let init = md.variable_by_name("initType").unwrap();
        assert_eq!(
            init.var_type,
            VariableType::Enumeration {
                declared_type: "Modelica.Blocks.Types.Init".into(),
                quantity: None,
                min: None,
                max: None,
                start: Some(3)
            }
        );
        let label = md.variable_by_name("label").unwrap();
        assert_eq!(
            label.var_type,
            VariableType::String {
                declared_type: None,
                start: Some("ball \"A\"".into())
            }
        );

        assert_eq!(
            md.outputs().map(|v| v.name.as_str()).collect::<Vec<_>>(),
            ["h", "v", "bounces", "ground.contact"]
        );
        assert_eq!(
            md.inputs().map(|v| v.name.as_str()).collect::<Vec<_>>(),
            ["tilt"]
        );
        assert_eq!(md.variable_index("tilt"), Some(9));
        assert_eq!(md.variable_at(9).unwrap().name, "tilt");
        assert_eq!(
            md.variable_by_vr("Boolean", 0).unwrap().name,
            "ground.contact"
        );
    }

    #[test]
    fn vendor_description_model_structure() {
        let ms = ModelDescription::from_xml(VENDOR).unwrap().model_structure;
        let idx = |l: &[Unknown]| l.iter().map(|u| u.index).collect::<Vec<_>>();
        assert_eq!(idx(&ms.outputs), [2, 4, 10, 11]);
        assert_eq!(idx(&ms.derivatives), [3, 5]);
        assert_eq!(idx(&ms.initial_unknowns), [3, 5, 10, 11]);
        // Absent, empty and given dependency lists are three different things.
        assert_eq!(ms.outputs[0].dependencies, None);
        assert_eq!(ms.outputs[2].dependencies, Some(vec![]));
        assert_eq!(ms.outputs[3].dependencies, Some(vec![2, 4]));
        assert_eq!(
            ms.outputs[3].dependencies_kind,
            Some(vec!["dependent".to_string(), "dependent".to_string()])
        );
        assert_eq!(
            ms.derivatives[0].dependencies_kind,
            Some(vec!["constant".to_string()])
        );
        assert_eq!(ms.initial_unknowns[1].dependencies, Some(vec![6]));
    }

    #[test]
    fn dahlquist_reads() {
        let md = ModelDescription::from_xml(DAHLQUIST).unwrap();
        assert_eq!(md.model_name, "Dahlquist");
        assert!(!md.has_model_exchange);
        assert!(md.unit_definitions.is_empty() && md.type_definitions.is_empty());
        assert_eq!(md.model_variables.len(), 4);
        assert_eq!(md.variable_by_name("k").unwrap().real_start(), Some(1.0));
    }

    #[test]
    fn mismatched_end_tag_reports_line_and_column() {
        // Line 10 of the fixture is "    </ScalarVarable>": the bad tag starts in column 5.
        let e = err(MISMATCHED);
        assert_eq!((e.line, e.column), (Some(10), Some(5)));
        assert!(
            e.message
                .starts_with("malformed XML at line 10, column 5: "),
            "message: {}",
            e.message
        );
        assert!(
            e.message.contains("ScalarVarable"),
            "message: {}",
            e.message
        );
    }

    #[test]
    fn unclosed_element_reports_where_it_was_opened() {
        let xml = "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\">\n  <ModelVariables>\n";
        let e = err(xml);
        // End of input: line 3, column 1 (after the final newline).
        assert_eq!((e.line, e.column), (Some(3), Some(1)));
        assert_eq!(
            e.message,
            "malformed XML at line 3, column 1: unexpected end of document: \
             <ModelVariables> opened at line 2, column 3 is not closed"
        );
    }

    #[test]
    fn broken_attribute_syntax_reports_the_tag() {
        // Missing closing quote: quick-xml reports the `<` of the unterminated tag.
        let xml = "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\">\n\n\
                   \x20 <CoSimulation modelIdentifier=\"M/>\n</fmiModelDescription>\n";
        let e = err(xml);
        assert_eq!((e.line, e.column), (Some(3), Some(3)), "{}", e.message);
        assert!(
            e.message.starts_with("malformed XML at line 3, column 3: "),
            "{}",
            e.message
        );
    }

    #[test]
    fn unknown_entity_is_malformed() {
        let xml =
            doc("<ScalarVariable name=\"a&nbsp;b\" valueReference=\"0\"><Real/></ScalarVariable>");
        let e = err(&xml);
        // The ScalarVariable tag is on line 5 of `doc`, column 1.
        assert_eq!((e.line, e.column), (Some(5), Some(1)), "{}", e.message);
        assert!(
            e.message.contains("attribute name of <ScalarVariable>"),
            "{}",
            e.message
        );
    }

    #[test]
    fn content_after_root_and_empty_documents_are_rejected() {
        let e =
            err("<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\"/>\n<extra/>");
        assert_eq!(
            e.message,
            "malformed XML at line 2, column 1: element <extra> after the end of the root element"
        );
        let e = err("  \n");
        assert_eq!(
            e.message,
            "malformed XML at line 2, column 1: the document has no root element"
        );
        let e = err("<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\"/>trailing");
        assert!(
            e.message.contains("text outside the root element"),
            "{}",
            e.message
        );
    }

    #[test]
    fn wrong_root_element() {
        let e = err("<?xml version=\"1.0\"?>\n<fmiSystemStructureDescription/>");
        assert_eq!(
            e.message,
            "root element at line 2, column 1: expected <fmiModelDescription>, found <fmiSystemStructureDescription>"
        );
    }

    #[test]
    fn missing_value_reference_names_the_variable() {
        let e = err(&doc(
            "<ScalarVariable name=\"ball.h\"><Real/></ScalarVariable>",
        ));
        assert_eq!(
            e.message,
            "ScalarVariable \"ball.h\" at line 5, column 1: missing required attribute \"valueReference\""
        );
        assert_eq!((e.line, e.column), (Some(5), Some(1)));
    }

    #[test]
    fn missing_variable_name_gives_the_index() {
        let e = err(&doc(
            "<ScalarVariable name=\"a\" valueReference=\"0\"><Real/></ScalarVariable>\n\
             <ScalarVariable valueReference=\"1\"><Real/></ScalarVariable>",
        ));
        assert_eq!(
            e.message,
            "ScalarVariable (index 2) at line 6, column 1: missing required attribute \"name\""
        );
    }

    #[test]
    fn missing_root_and_co_simulation_attributes() {
        let e = err("<fmiModelDescription fmiVersion=\"2.0\" guid=\"g\"/>");
        assert_eq!(
            e.message,
            "fmiModelDescription at line 1, column 1: missing required attribute \"modelName\""
        );
        let e = err("<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\">\n  <CoSimulation/>\n</fmiModelDescription>");
        assert_eq!(
            e.message,
            "CoSimulation at line 2, column 3: missing required attribute \"modelIdentifier\""
        );
    }

    #[test]
    fn missing_unknown_index_and_enumeration_declared_type() {
        let xml = "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\">\n\
                   <ModelStructure><Outputs><Unknown dependencies=\"1\"/></Outputs></ModelStructure>\n\
                   </fmiModelDescription>";
        assert_eq!(
            err(xml).message,
            "ModelStructure/Outputs/Unknown at line 2, column 26: missing required attribute \"index\""
        );
        let e = err(&doc("<ScalarVariable name=\"mode\" valueReference=\"0\" variability=\"discrete\">\n  <Enumeration start=\"1\"/></ScalarVariable>"));
        assert_eq!(
            e.message,
            "ScalarVariable \"mode\" at line 6, column 3: missing required attribute \"declaredType\" of <Enumeration>"
        );
    }

    #[test]
    fn unparsable_values_name_variable_and_attribute() {
        let e = err(&doc("<ScalarVariable name=\"x\" valueReference=\"0\">\n<Real start=\"abc\"/></ScalarVariable>"));
        assert_eq!(
            e.message,
            "ScalarVariable \"x\" at line 6, column 1: attribute start=\"abc\" is not a valid number (xs:double)"
        );
        let e = err(&doc(
            "<ScalarVariable name=\"n\" valueReference=\"-1\"><Integer/></ScalarVariable>",
        ));
        assert_eq!(
            e.message,
            "ScalarVariable \"n\" at line 5, column 1: attribute valueReference=\"-1\" is not a valid unsigned integer (xs:unsignedInt)"
        );
        let e = err(&doc("<ScalarVariable name=\"n\" valueReference=\"1\" causality=\"state\"><Integer/></ScalarVariable>"));
        assert_eq!(
            e.message,
            "ScalarVariable \"n\" at line 5, column 1: attribute causality=\"state\" is not a valid causality"
        );
        let e = err(&doc("<ScalarVariable name=\"b\" valueReference=\"1\"><Boolean start=\"yes\"/></ScalarVariable>"));
        assert!(
            e.message
                .ends_with("attribute start=\"yes\" is not a valid boolean (true, false, 1 or 0)"),
            "{}",
            e.message
        );
        let e = err(&doc("<ScalarVariable name=\"i\" valueReference=\"1\"><Integer max=\"2.5\"/></ScalarVariable>"));
        assert!(
            e.message
                .ends_with("attribute max=\"2.5\" is not a valid integer (xs:int)"),
            "{}",
            e.message
        );
    }

    #[test]
    fn variable_without_type_element() {
        let e = err(&doc(
            "<ScalarVariable name=\"x\" valueReference=\"0\"><Annotations/></ScalarVariable>",
        ));
        assert_eq!(
            e.message,
            "ScalarVariable \"x\" at line 5, column 1: no type element (Real, Integer, Boolean, String or Enumeration)"
        );
    }

    #[test]
    fn xsd_number_and_boolean_spellings() {
        // xs:double allows surrounding whitespace, a leading '+', INF and NaN; xs:boolean 1/0.
        let md = ModelDescription::from_xml(&doc(
            "<ScalarVariable name=\"a\" valueReference=\"0\"><Real start=\" +1.5E3 \" max=\"INF\" min=\"-INF\" unbounded=\"1\"/></ScalarVariable>",
        ))
        .unwrap();
        let VariableType::Real { attrs, start, .. } = &md.model_variables[0].var_type else {
            panic!()
        };
        assert_eq!(*start, Some(1500.0));
        assert_eq!(
            (attrs.min, attrs.max),
            (Some(f64::NEG_INFINITY), Some(f64::INFINITY))
        );
        assert!(attrs.unbounded);
    }

    #[test]
    fn positions_with_byte_order_mark_and_crlf() {
        // The ScalarVariable without valueReference starts line 4, column 1.
        let xml = "\u{FEFF}<?xml version=\"1.0\"?>\r\n\
                   <fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\">\r\n\
                   <ModelVariables>\r\n\
                   <ScalarVariable name=\"x\"><Real/></ScalarVariable>\r\n\
                   </ModelVariables></fmiModelDescription>";
        let e = err(xml);
        assert_eq!((e.line, e.column), (Some(4), Some(1)), "{}", e.message);
        // And a syntax error after the BOM: the unclosed tag on line 2.
        let e = err("\u{FEFF}<?xml version=\"1.0\"?>\r\n<fmiModelDescription fmiVersion=\"2.0");
        assert_eq!((e.line, e.column), (Some(2), Some(1)), "{}", e.message);
    }

    #[test]
    fn other_fmi_versions_are_refused_up_front() {
        let e = err(
            "<fmiModelDescription fmiVersion=\"3.0\" modelName=\"M\" instantiationToken=\"t\"/>",
        );
        assert_eq!(
            e.message,
            "fmiModelDescription at line 1, column 1: fmiVersion=\"3.0\" is not supported: this reader reads FMI 2.0"
        );
        assert!(
            err("<fmiModelDescription fmiVersion=\"1.0\" modelName=\"M\" guid=\"g\"/>")
                .message
                .contains("fmiVersion=\"1.0\" is not supported")
        );
    }

    #[test]
    fn duplicate_attribute_is_malformed() {
        let e = err(&doc(
            "<ScalarVariable name=\"a\" name=\"b\" valueReference=\"0\"><Real/></ScalarVariable>",
        ));
        assert_eq!((e.line, e.column), (Some(5), Some(1)), "{}", e.message);
        assert!(
            e.message
                .starts_with("malformed XML at line 5, column 1: in <ScalarVariable>: "),
            "{}",
            e.message
        );
    }

    #[test]
    fn unknown_elements_and_annotations_in_every_container_are_skipped() {
        // The same description twice: plain, and with foreign elements, attributes,
        // annotations, comments, CDATA and text in every container FMI 2.0 defines.
        let plain = "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\">\
            <CoSimulation modelIdentifier=\"M\"/>\
            <UnitDefinitions><Unit name=\"m\"><BaseUnit m=\"1\"/><DisplayUnit name=\"mm\" factor=\"1000\"/></Unit></UnitDefinitions>\
            <TypeDefinitions><SimpleType name=\"E\"><Enumeration><Item name=\"a\" value=\"1\"/><Item name=\"b\" value=\"2\"/></Enumeration></SimpleType></TypeDefinitions>\
            <LogCategories><Category name=\"c\"/></LogCategories>\
            <DefaultExperiment stopTime=\"1\"/>\
            <ModelVariables><ScalarVariable name=\"y\" valueReference=\"0\" causality=\"output\"><Real unit=\"m\"/></ScalarVariable></ModelVariables>\
            <ModelStructure><Outputs><Unknown index=\"1\"/></Outputs><InitialUnknowns><Unknown index=\"1\"/></InitialUnknowns></ModelStructure>\
            </fmiModelDescription>";
        let noisy = "<fmiModelDescription x:a=\"1\" fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\" xmlns:x=\"urn:x\">\
            <x:Before/><!-- comment -->\
            <CoSimulation modelIdentifier=\"M\" x:b=\"2\"><x:In/></CoSimulation>\
            <UnitDefinitions><x:U/><Unit name=\"m\" x:c=\"3\"><x:V/><BaseUnit m=\"1\" x:d=\"\"/><x:W>text</x:W><DisplayUnit name=\"mm\" factor=\"1000\"><x:X/></DisplayUnit></Unit></UnitDefinitions>\
            <TypeDefinitions><SimpleType name=\"E\"><Annotations/><Enumeration><Item name=\"a\" value=\"1\"/><x:Item name=\"z\" value=\"9\"/><Item name=\"b\" value=\"2\"/></Enumeration></SimpleType><x:SimpleType name=\"F\"/></TypeDefinitions>\
            <LogCategories><Category name=\"c\"><x:Y/></Category><x:Category name=\"d\"/></LogCategories>\
            <DefaultExperiment stopTime=\"1\" x:solver=\"dassl\"/>\
            <VendorAnnotations><Tool name=\"T\"><x:Anything deep=\"yes\"><![CDATA[<not xml>]]></x:Anything></Tool></VendorAnnotations>\
            <ModelVariables><x:Alias/><ScalarVariable name=\"y\" valueReference=\"0\" causality=\"output\" x:e=\"4\"><Annotations><Tool name=\"T\"/></Annotations><Real unit=\"m\" x:f=\"5\"><x:Z/></Real><x:After/></ScalarVariable></ModelVariables>\
            <ModelStructure><x:First/><Outputs><x:O/><Unknown index=\"1\" x:g=\"6\"/></Outputs><InitialUnknowns><Unknown index=\"1\"/><x:I/></InitialUnknowns><x:Last/></ModelStructure>\
            <x:AfterAll/>\
            </fmiModelDescription>";
        let plain = ModelDescription::from_xml(plain).unwrap();
        assert_eq!(ModelDescription::from_xml(noisy).unwrap(), plain);
        assert_eq!(crate::validate(&plain), vec![]);
    }

    #[test]
    fn line_column_counts_characters_not_bytes() {
        // "ä" is two bytes in UTF-8 but one column.
        let text = "ab\nä<x";
        assert_eq!(line_column(text, text.find('<').unwrap()), (2, 2));
        assert_eq!(line_column(text, 0), (1, 1));
    }
}
