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
    let malformed = |offset: u64, detail: &dyn std::fmt::Display| {
        ParseError::at(xml, offset as usize, "malformed XML", detail)
    };
    let mut reader = Reader::from_str(xml);
    // Start and end tag names must match (quick-xml's default, stated because we rely on it).
    reader.config_mut().check_end_names = true;

    let mut stack: Vec<Element> = Vec::new();
    let mut root: Option<Element> = None;
    loop {
        // With text left untrimmed, the position before an event is the `<` of its markup.
        let offset = reader.buffer_position();
        let event = reader
            .read_event()
            .map_err(|e| malformed(reader.error_position(), &e))?;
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
            Event::Text(text) if stack.is_empty() => {
                if !text.iter().all(|b| b.is_ascii_whitespace()) {
                    return Err(malformed(offset, &"text outside the root element"));
                }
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
        let mut md = ModelDescription {
            fmi_version: self.required(root, s, "fmiVersion")?.to_owned(),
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
