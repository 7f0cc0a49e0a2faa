//! Writing modelDescription.xml.
//!
//! The output is a pure function of the data: elements in the order the FMI 2.0 schema
//! demands, attributes in a fixed order, two-space indentation, `\n` line ends. Optional
//! attributes are written only when they differ from the spec default (flags only when
//! true, `initial` only when given), except `causality` and `variability`, which are
//! always written because readers of the file look for them. Reals use Rust's shortest
//! round-trip formatting (`{:?}`), so `from_xml(to_xml(md)) == md`.

use crate::model::*;
use std::fmt::Write as _;

impl ModelDescription {
    /// The complete modelDescription.xml document, UTF-8, ending in a newline.
    pub fn to_xml(&self) -> String {
        let mut w = Writer { out: String::new() };
        w.out
            .push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");

        let mut a = Attrs::default();
        a.str("fmiVersion", &self.fmi_version);
        a.str("modelName", &self.model_name);
        a.str("guid", &self.guid);
        a.opt_str("description", &self.description);
        a.opt_str("author", &self.author);
        a.opt_str("version", &self.version);
        a.opt_str("copyright", &self.copyright);
        a.opt_str("license", &self.license);
        a.opt_str("generationTool", &self.generation_tool);
        a.opt_str("generationDateAndTime", &self.generation_date_and_time);
        a.opt_str("variableNamingConvention", &self.variable_naming_convention);
        if let Some(n) = self.number_of_event_indicators {
            a.num("numberOfEventIndicators", n);
        }
        w.open_multiline(0, "fmiModelDescription", &a);

        if self.has_model_exchange {
            // The data model keeps no ModelExchange details; the schema requires an
            // identifier, so reuse the Co-Simulation one (or the model name).
            let id = self
                .co_simulation
                .as_ref()
                .map_or(&self.model_name, |cs| &cs.model_identifier);
            let mut a = Attrs::default();
            a.str("modelIdentifier", id);
            w.empty(1, "ModelExchange", &a);
        }
        if let Some(cs) = &self.co_simulation {
            w.empty_multiline(1, "CoSimulation", &co_simulation_attrs(cs));
        }

        if !self.unit_definitions.is_empty() {
            w.open(1, "UnitDefinitions", &Attrs::default());
            for unit in &self.unit_definitions {
                w.unit(unit);
            }
            w.close(1, "UnitDefinitions");
        }

        if !self.type_definitions.is_empty() {
            w.open(1, "TypeDefinitions", &Attrs::default());
            for t in &self.type_definitions {
                w.simple_type(t);
            }
            w.close(1, "TypeDefinitions");
        }

        if !self.log_categories.is_empty() {
            w.open(1, "LogCategories", &Attrs::default());
            for c in &self.log_categories {
                let mut a = Attrs::default();
                a.str("name", &c.name);
                a.opt_str("description", &c.description);
                w.empty(2, "Category", &a);
            }
            w.close(1, "LogCategories");
        }

        if let Some(de) = &self.default_experiment {
            let mut a = Attrs::default();
            a.opt_real("startTime", de.start_time);
            a.opt_real("stopTime", de.stop_time);
            a.opt_real("tolerance", de.tolerance);
            a.opt_real("stepSize", de.step_size);
            w.empty(1, "DefaultExperiment", &a);
        }

        if self.model_variables.is_empty() {
            w.empty(1, "ModelVariables", &Attrs::default());
        } else {
            w.open(1, "ModelVariables", &Attrs::default());
            for (i, v) in self.model_variables.iter().enumerate() {
                // The 1-based index that ModelStructure refers to, as the Reference-FMUs do.
                w.line(2, &format!("<!-- {} -->", i + 1));
                w.scalar_variable(v);
            }
            w.close(1, "ModelVariables");
        }

        let ms = &self.model_structure;
        if ms.outputs.is_empty() && ms.derivatives.is_empty() && ms.initial_unknowns.is_empty() {
            w.empty(1, "ModelStructure", &Attrs::default());
        } else {
            w.open(1, "ModelStructure", &Attrs::default());
            for (name, list) in [
                ("Outputs", &ms.outputs),
                ("Derivatives", &ms.derivatives),
                ("InitialUnknowns", &ms.initial_unknowns),
            ] {
                if list.is_empty() {
                    continue; // the schema requires at least one Unknown in each list present
                }
                w.open(2, name, &Attrs::default());
                for u in list {
                    let mut a = Attrs::default();
                    a.num("index", u.index);
                    if let Some(deps) = &u.dependencies {
                        a.list("dependencies", deps.iter().map(u32::to_string));
                    }
                    if let Some(kinds) = &u.dependencies_kind {
                        a.list("dependenciesKind", kinds.iter().cloned());
                    }
                    w.empty(3, "Unknown", &a);
                }
                w.close(2, name);
            }
            w.close(1, "ModelStructure");
        }

        w.close(0, "fmiModelDescription");
        w.out
    }
}

fn co_simulation_attrs(cs: &CoSimulation) -> Attrs {
    let mut a = Attrs::default();
    a.str("modelIdentifier", &cs.model_identifier);
    a.flag("needsExecutionTool", cs.needs_execution_tool);
    a.flag(
        "canHandleVariableCommunicationStepSize",
        cs.can_handle_variable_communication_step_size,
    );
    a.flag("canInterpolateInputs", cs.can_interpolate_inputs);
    if cs.max_output_derivative_order != 0 {
        a.num("maxOutputDerivativeOrder", cs.max_output_derivative_order);
    }
    a.flag("canRunAsynchronuously", cs.can_run_asynchronuously);
    a.flag(
        "canBeInstantiatedOnlyOncePerProcess",
        cs.can_be_instantiated_only_once_per_process,
    );
    a.flag(
        "canNotUseMemoryManagementFunctions",
        cs.can_not_use_memory_management_functions,
    );
    a.flag("canGetAndSetFMUstate", cs.can_get_and_set_fmu_state);
    a.flag("canSerializeFMUstate", cs.can_serialize_fmu_state);
    a.flag(
        "providesDirectionalDerivative",
        cs.provides_directional_derivative,
    );
    a
}

fn real_attrs(a: &mut Attrs, r: &RealAttributes) {
    a.opt_str("quantity", &r.quantity);
    a.opt_str("unit", &r.unit);
    a.opt_str("displayUnit", &r.display_unit);
    a.flag("relativeQuantity", r.relative_quantity);
    a.opt_real("min", r.min);
    a.opt_real("max", r.max);
    a.opt_real("nominal", r.nominal);
    a.flag("unbounded", r.unbounded);
}

fn integer_attrs(a: &mut Attrs, i: &IntegerAttributes) {
    a.opt_str("quantity", &i.quantity);
    a.opt_num("min", i.min);
    a.opt_num("max", i.max);
}

/// Attributes of one element, already escaped and formatted, in writing order.
#[derive(Default)]
struct Attrs(Vec<(&'static str, String)>);

impl Attrs {
    fn str(&mut self, name: &'static str, value: &str) {
        self.0.push((name, escape(value)));
    }
    fn opt_str(&mut self, name: &'static str, value: &Option<String>) {
        if let Some(v) = value {
            self.str(name, v);
        }
    }
    fn num(&mut self, name: &'static str, value: impl std::fmt::Display) {
        self.0.push((name, value.to_string()));
    }
    fn opt_num(&mut self, name: &'static str, value: Option<impl std::fmt::Display>) {
        if let Some(v) = value {
            self.num(name, v);
        }
    }
    fn real(&mut self, name: &'static str, value: f64) {
        self.0.push((name, format_f64(value)));
    }
    fn opt_real(&mut self, name: &'static str, value: Option<f64>) {
        if let Some(v) = value {
            self.real(name, v);
        }
    }
    fn flag(&mut self, name: &'static str, value: bool) {
        if value {
            self.0.push((name, "true".to_owned()));
        }
    }
    fn list(&mut self, name: &'static str, items: impl Iterator<Item = String>) {
        let joined = items.collect::<Vec<_>>().join(" ");
        self.str(name, &joined);
    }
}

struct Writer {
    out: String,
}

impl Writer {
    fn line(&mut self, indent: usize, text: &str) {
        for _ in 0..indent {
            self.out.push_str("  ");
        }
        self.out.push_str(text);
        self.out.push('\n');
    }

    fn tag(&mut self, indent: usize, name: &str, attrs: &Attrs, end: &str) {
        let mut s = format!("<{name}");
        for (k, v) in &attrs.0 {
            let _ = write!(s, " {k}=\"{v}\"");
        }
        s.push_str(end);
        self.line(indent, &s);
    }

    /// A start tag with one attribute per line, for the elements that carry many.
    fn tag_multiline(&mut self, indent: usize, name: &str, attrs: &Attrs, end: &str) {
        self.line(indent, &format!("<{name}"));
        for (i, (k, v)) in attrs.0.iter().enumerate() {
            let close = if i + 1 == attrs.0.len() { end } else { "" };
            self.line(indent + 1, &format!("{k}=\"{v}\"{close}"));
        }
        if attrs.0.is_empty() {
            self.line(indent, end);
        }
    }

    fn open_multiline(&mut self, indent: usize, name: &str, attrs: &Attrs) {
        self.tag_multiline(indent, name, attrs, ">");
    }

    fn empty_multiline(&mut self, indent: usize, name: &str, attrs: &Attrs) {
        self.tag_multiline(indent, name, attrs, "/>");
    }

    fn open(&mut self, indent: usize, name: &str, attrs: &Attrs) {
        self.tag(indent, name, attrs, ">");
    }

    fn empty(&mut self, indent: usize, name: &str, attrs: &Attrs) {
        self.tag(indent, name, attrs, "/>");
    }

    fn close(&mut self, indent: usize, name: &str) {
        self.line(indent, &format!("</{name}>"));
    }

    fn unit(&mut self, unit: &Unit) {
        let mut a = Attrs::default();
        a.str("name", &unit.name);
        if unit.base_unit.is_none() && unit.display_units.is_empty() {
            self.empty(2, "Unit", &a);
            return;
        }
        self.open(2, "Unit", &a);
        if let Some(b) = &unit.base_unit {
            let mut a = Attrs::default();
            for (name, exp) in [
                ("kg", b.kg),
                ("m", b.m),
                ("s", b.s),
                ("A", b.a),
                ("K", b.k),
                ("mol", b.mol),
                ("cd", b.cd),
                ("rad", b.rad),
            ] {
                if exp != 0 {
                    a.num(name, exp);
                }
            }
            if b.factor != 1.0 {
                a.real("factor", b.factor);
            }
            if b.offset != 0.0 {
                a.real("offset", b.offset);
            }
            self.empty(3, "BaseUnit", &a);
        }
        for d in &unit.display_units {
            let mut a = Attrs::default();
            a.str("name", &d.name);
            if d.factor != 1.0 {
                a.real("factor", d.factor);
            }
            if d.offset != 0.0 {
                a.real("offset", d.offset);
            }
            self.empty(3, "DisplayUnit", &a);
        }
        self.close(2, "Unit");
    }

    fn simple_type(&mut self, t: &SimpleType) {
        let mut a = Attrs::default();
        a.str("name", &t.name);
        a.opt_str("description", &t.description);
        self.open(2, "SimpleType", &a);
        let mut a = Attrs::default();
        match &t.kind {
            TypeKind::Real(r) => {
                real_attrs(&mut a, r);
                self.empty(3, "Real", &a);
            }
            TypeKind::Integer(i) => {
                integer_attrs(&mut a, i);
                self.empty(3, "Integer", &a);
            }
            TypeKind::Boolean => self.empty(3, "Boolean", &a),
            TypeKind::String => self.empty(3, "String", &a),
            TypeKind::Enumeration { quantity, items } => {
                a.opt_str("quantity", quantity);
                if items.is_empty() {
                    self.empty(3, "Enumeration", &a);
                } else {
                    self.open(3, "Enumeration", &a);
                    for item in items {
                        let mut a = Attrs::default();
                        a.str("name", &item.name);
                        a.num("value", item.value);
                        a.opt_str("description", &item.description);
                        self.empty(4, "Item", &a);
                    }
                    self.close(3, "Enumeration");
                }
            }
        }
        self.close(2, "SimpleType");
    }

    fn scalar_variable(&mut self, v: &ScalarVariable) {
        let mut a = Attrs::default();
        a.str("name", &v.name);
        a.num("valueReference", v.value_reference);
        a.opt_str("description", &v.description);
        a.str("causality", v.causality.as_str());
        a.str("variability", v.variability.as_str());
        if let Some(i) = v.initial {
            a.str("initial", i.as_str());
        }
        if let Some(b) = v.can_handle_multiple_set_per_time_instant {
            a.num("canHandleMultipleSetPerTimeInstant", b);
        }
        self.open(2, "ScalarVariable", &a);

        let mut a = Attrs::default();
        match &v.var_type {
            VariableType::Real {
                attrs,
                declared_type,
                start,
                derivative,
                reinit,
            } => {
                a.opt_str("declaredType", declared_type);
                real_attrs(&mut a, attrs);
                a.opt_real("start", *start);
                a.opt_num("derivative", *derivative);
                a.flag("reinit", *reinit);
            }
            VariableType::Integer {
                attrs,
                declared_type,
                start,
            } => {
                a.opt_str("declaredType", declared_type);
                integer_attrs(&mut a, attrs);
                a.opt_num("start", *start);
            }
            VariableType::Boolean {
                declared_type,
                start,
            } => {
                a.opt_str("declaredType", declared_type);
                a.opt_num("start", *start);
            }
            VariableType::String {
                declared_type,
                start,
            } => {
                a.opt_str("declaredType", declared_type);
                a.opt_str("start", start);
            }
            VariableType::Enumeration {
                declared_type,
                quantity,
                min,
                max,
                start,
            } => {
                a.str("declaredType", declared_type);
                a.opt_str("quantity", quantity);
                a.opt_num("min", *min);
                a.opt_num("max", *max);
                a.opt_num("start", *start);
            }
        }
        self.empty(3, v.var_type.type_name(), &a);
        self.close(2, "ScalarVariable");
    }
}

/// xs:double in Rust's shortest round-trip form (`1.0`, `0.001`, `1e-7`, `6.02214076e23`);
/// the infinities and NaN in their XSD spelling.
pub(crate) fn format_f64(x: f64) -> String {
    if x.is_nan() {
        "NaN".to_owned()
    } else if x == f64::INFINITY {
        "INF".to_owned()
    } else if x == f64::NEG_INFINITY {
        "-INF".to_owned()
    } else {
        format!("{x:?}")
    }
}

/// Escapes an attribute value. Tabs and line breaks become character references, since a
/// conforming XML parser would otherwise normalise them to spaces. Characters that XML 1.0
/// cannot represent at all (other C0 controls, U+FFFE, U+FFFF) become U+FFFD, so that the
/// document stays well-formed; such strings are the one case that does not round-trip.
fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '\u{0}'..='\u{8}'
            | '\u{B}'
            | '\u{C}'
            | '\u{E}'..='\u{1F}'
            | '\u{FFFE}'
            | '\u{FFFF}' => out.push('\u{FFFD}'),
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\n' => out.push_str("&#10;"),
            '\r' => out.push_str("&#13;"),
            '\t' => out.push_str("&#9;"),
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{fmpy_python, run_fmpy};
    use crate::validate;

    const VENDOR: &str = include_str!("../tests/fixtures/vendor_bouncing_ball.xml");
    const DAHLQUIST: &str = include_str!("../tests/fixtures/dahlquist.xml");

    /// A description that uses every attribute the data model has, with awkward strings and
    /// numbers, and that is nevertheless valid FMI 2.0.
    pub(crate) fn everything() -> ModelDescription {
        let real = |attrs: RealAttributes, start: Option<f64>, derivative: Option<u32>| {
            VariableType::Real {
                attrs,
                declared_type: None,
                start,
                derivative,
                reinit: false,
            }
        };
        let mut vars = vec![
            ScalarVariable {
                causality: Causality::Independent,
                description: Some("time, in s".into()),
                ..ScalarVariable::new(
                    "time",
                    0,
                    real(
                        RealAttributes {
                            unit: Some("s".into()),
                            ..Default::default()
                        },
                        None,
                        None,
                    ),
                )
            },
            ScalarVariable {
                causality: Causality::Parameter,
                variability: Variability::Fixed,
                initial: Some(Initial::Exact),
                description: Some(
                    "quotes \" & <angles> 'apostrophes'\n\ttab, newline, ümlaut, 角度".into(),
                ),
                ..ScalarVariable::new(
                    "angle",
                    1,
                    VariableType::Real {
                        attrs: RealAttributes {
                            quantity: Some("Angle".into()),
                            unit: Some("rad".into()),
                            display_unit: Some("deg".into()),
                            relative_quantity: true,
                            min: Some(-std::f64::consts::PI),
                            max: Some(std::f64::consts::PI),
                            nominal: Some(1e-300),
                            unbounded: true,
                        },
                        declared_type: Some("Angle".into()),
                        start: Some(0.1),
                        derivative: None,
                        reinit: false,
                    },
                )
            },
            ScalarVariable {
                causality: Causality::Output,
                initial: Some(Initial::Exact),
                can_handle_multiple_set_per_time_instant: Some(true),
                ..ScalarVariable::new(
                    "x",
                    2,
                    real(
                        RealAttributes {
                            min: Some(f64::NEG_INFINITY),
                            max: Some(f64::INFINITY),
                            ..Default::default()
                        },
                        Some(-0.0),
                        None,
                    ),
                )
            },
            ScalarVariable {
                initial: Some(Initial::Approx),
                ..ScalarVariable::new(
                    "der(x)",
                    3,
                    VariableType::Real {
                        attrs: RealAttributes {
                            nominal: Some(5e-324),
                            ..Default::default()
                        },
                        declared_type: None,
                        start: Some(1.7976931348623157e308),
                        derivative: Some(3),
                        reinit: true,
                    },
                )
            },
            ScalarVariable {
                causality: Causality::CalculatedParameter,
                variability: Variability::Tunable,
                initial: Some(Initial::Calculated),
                ..ScalarVariable::new(
                    "count",
                    0,
                    VariableType::Integer {
                        attrs: IntegerAttributes {
                            quantity: Some("Count".into()),
                            min: Some(i32::MIN),
                            max: Some(i32::MAX),
                        },
                        declared_type: Some("Count".into()),
                        start: None,
                    },
                )
            },
            ScalarVariable {
                causality: Causality::Input,
                variability: Variability::Discrete,
                ..ScalarVariable::new(
                    "enable",
                    0,
                    VariableType::Boolean {
                        declared_type: None,
                        start: Some(true),
                    },
                )
            },
            ScalarVariable {
                causality: Causality::Parameter,
                variability: Variability::Fixed,
                ..ScalarVariable::new(
                    "file",
                    0,
                    VariableType::String {
                        declared_type: None,
                        start: Some(String::new()),
                    },
                )
            },
            ScalarVariable {
                causality: Causality::Output,
                variability: Variability::Discrete,
                initial: Some(Initial::Exact),
                ..ScalarVariable::new(
                    "mode",
                    4,
                    VariableType::Enumeration {
                        declared_type: "Mode".into(),
                        quantity: Some("Mode".into()),
                        min: Some(-1),
                        max: Some(2),
                        start: Some(2),
                    },
                )
            },
        ];
        vars[2].description = Some(String::new());
        ModelDescription {
            fmi_version: "2.0".into(),
            model_name: "Every & all".into(),
            guid: "{00000000-0000-0000-0000-000000000001}".into(),
            description: Some("All attributes <at once>".into()),
            author: Some("modeldesc tests".into()),
            version: Some("0.1".into()),
            copyright: Some("none".into()),
            license: Some("MIT OR Apache-2.0".into()),
            generation_tool: Some("modeldesc".into()),
            generation_date_and_time: Some("2026-12-13T21:00:00.5+01:00".into()),
            variable_naming_convention: Some("structured".into()),
            number_of_event_indicators: Some(0),
            co_simulation: Some(CoSimulation {
                model_identifier: "every_all".into(),
                needs_execution_tool: true,
                can_handle_variable_communication_step_size: true,
                can_interpolate_inputs: true,
                max_output_derivative_order: 2,
                can_run_asynchronuously: true,
                can_be_instantiated_only_once_per_process: true,
                can_not_use_memory_management_functions: true,
                can_get_and_set_fmu_state: true,
                can_serialize_fmu_state: true,
                provides_directional_derivative: true,
            }),
            has_model_exchange: true,
            unit_definitions: vec![
                Unit {
                    name: "rad".into(),
                    base_unit: Some(BaseUnit {
                        rad: 1,
                        ..BaseUnit::default()
                    }),
                    display_units: vec![DisplayUnit::new("deg", 57.29577951308232)],
                },
                Unit {
                    name: "s".into(),
                    base_unit: None,
                    display_units: vec![],
                },
                Unit {
                    name: "weird".into(),
                    base_unit: Some(BaseUnit {
                        kg: 1,
                        m: -2,
                        s: 3,
                        a: -4,
                        k: 5,
                        mol: -6,
                        cd: 7,
                        rad: -8,
                        factor: 1e-3,
                        offset: -273.15,
                    }),
                    display_units: vec![
                        DisplayUnit {
                            name: "w1".into(),
                            factor: 0.5,
                            offset: 1.25,
                        },
                        DisplayUnit {
                            name: "w2".into(),
                            factor: 1.0,
                            offset: 0.0,
                        },
                    ],
                },
            ],
            type_definitions: vec![
                SimpleType {
                    name: "Angle".into(),
                    description: Some("plane angle".into()),
                    kind: TypeKind::Real(RealAttributes {
                        quantity: Some("Angle".into()),
                        unit: Some("rad".into()),
                        ..Default::default()
                    }),
                },
                SimpleType {
                    name: "Count".into(),
                    description: None,
                    kind: TypeKind::Integer(IntegerAttributes {
                        quantity: None,
                        min: Some(0),
                        max: None,
                    }),
                },
                SimpleType {
                    name: "Flag".into(),
                    description: None,
                    kind: TypeKind::Boolean,
                },
                SimpleType {
                    name: "Text".into(),
                    description: None,
                    kind: TypeKind::String,
                },
                SimpleType {
                    name: "Mode".into(),
                    description: None,
                    kind: TypeKind::Enumeration {
                        quantity: Some("Mode".into()),
                        items: vec![
                            EnumItem {
                                name: "off".into(),
                                value: -1,
                                description: Some("switched off".into()),
                            },
                            EnumItem {
                                name: "on".into(),
                                value: 2,
                                description: None,
                            },
                        ],
                    },
                },
            ],
            log_categories: vec![
                LogCategory {
                    name: "logAll".into(),
                    description: Some("everything".into()),
                },
                LogCategory {
                    name: "logNone".into(),
                    description: None,
                },
            ],
            default_experiment: Some(DefaultExperiment {
                start_time: Some(0.0),
                stop_time: Some(1e21),
                tolerance: Some(1e-7),
                step_size: None,
            }),
            model_variables: vars,
            model_structure: ModelStructure {
                outputs: vec![
                    Unknown {
                        index: 3,
                        dependencies: Some(vec![]),
                        dependencies_kind: Some(vec![]),
                    },
                    Unknown {
                        index: 8,
                        dependencies: Some(vec![3, 6]),
                        dependencies_kind: Some(vec!["dependent".into(), "discrete".into()]),
                    },
                ],
                derivatives: vec![Unknown {
                    index: 4,
                    dependencies: Some(vec![3]),
                    dependencies_kind: None,
                }],
                initial_unknowns: vec![
                    Unknown {
                        index: 4,
                        dependencies: None,
                        dependencies_kind: None,
                    },
                    Unknown {
                        index: 5,
                        dependencies: Some(vec![2]),
                        dependencies_kind: Some(vec!["fixed".into()]),
                    },
                ],
            },
        }
    }

    fn round_trip(md: &ModelDescription) {
        let xml = md.to_xml();
        let back = ModelDescription::from_xml(&xml).unwrap_or_else(|e| panic!("{e}\n{xml}"));
        assert_eq!(&back, md, "round trip changed the description; XML:\n{xml}");
        // Deterministic and a fixed point: writing what was read gives the same bytes.
        assert_eq!(back.to_xml(), xml);
    }

    #[test]
    fn round_trip_vendor_fixture() {
        round_trip(&ModelDescription::from_xml(VENDOR).unwrap());
    }

    #[test]
    fn round_trip_dahlquist_fixture() {
        round_trip(&ModelDescription::from_xml(DAHLQUIST).unwrap());
    }

    #[test]
    fn round_trip_every_attribute() {
        let md = everything();
        assert_eq!(
            validate(&md),
            vec![],
            "the test description itself should be valid"
        );
        round_trip(&md);
    }

    #[test]
    fn round_trip_default_description() {
        // Not valid FMI (no variables), but writing and reading must still agree.
        round_trip(&ModelDescription {
            fmi_version: "2.0".into(),
            ..Default::default()
        });
    }

    #[test]
    fn same_input_gives_identical_bytes() {
        let a = everything().to_xml();
        let b = everything().clone().to_xml();
        assert_eq!(a, b);
        assert!(a.ends_with("</fmiModelDescription>\n"));
        assert!(a.starts_with("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<fmiModelDescription\n"));
    }

    #[test]
    fn reals_use_shortest_round_trip_form() {
        // Expected strings: Rust's `{:?}` (shortest representation that parses back to the
        // same f64), and the XSD spellings INF/-INF/NaN.
        assert_eq!(format_f64(1.0), "1.0");
        assert_eq!(format_f64(0.1), "0.1");
        assert_eq!(format_f64(57.29577951308232), "57.29577951308232");
        assert_eq!(format_f64(1e-7), "1e-7");
        assert_eq!(format_f64(-9.81), "-9.81");
        assert_eq!(format_f64(1e21), "1e21");
        assert_eq!(format_f64(f64::INFINITY), "INF");
        assert_eq!(format_f64(f64::NEG_INFINITY), "-INF");
        assert_eq!(format_f64(f64::NAN), "NaN");
        for x in [0.1 + 0.2, 1.0 / 3.0, 5e-324, f64::MAX, -0.0, 6.02214076e23] {
            assert_eq!(
                format_f64(x).parse::<f64>().unwrap().to_bits(),
                x.to_bits(),
                "{x:?}"
            );
        }
    }

    #[test]
    fn nan_start_survives_the_round_trip() {
        // NaN != NaN, so this cannot go through round_trip(); compare the bits instead.
        let mut md = everything();
        let VariableType::Real { start, .. } = &mut md.model_variables[3].var_type else {
            panic!()
        };
        *start = Some(f64::NAN);
        let back = ModelDescription::from_xml(&md.to_xml()).unwrap();
        assert!(back.model_variables[3].real_start().unwrap().is_nan());
    }

    #[test]
    fn characters_xml_cannot_carry_are_replaced() {
        let mut md = everything();
        md.description = Some("bell\u{7} nul\u{0} ok\u{FFFF}".into());
        let xml = md.to_xml();
        assert!(xml.contains("description=\"bell\u{FFFD} nul\u{FFFD} ok\u{FFFD}\""));
        let back = ModelDescription::from_xml(&xml).unwrap();
        assert_eq!(
            back.description.as_deref(),
            Some("bell\u{FFFD} nul\u{FFFD} ok\u{FFFD}")
        );
    }

    #[test]
    fn small_description_is_written_exactly() {
        // Expected document written by hand following the element order of
        // fmi2ModelDescription.xsd and the writer's documented conventions.
        let md = ModelDescription {
            fmi_version: "2.0".into(),
            model_name: "Tiny".into(),
            guid: "g".into(),
            co_simulation: Some(CoSimulation {
                model_identifier: "Tiny".into(),
                ..Default::default()
            }),
            model_variables: vec![ScalarVariable {
                causality: Causality::Output,
                ..ScalarVariable::new("y", 7, VariableType::real())
            }],
            model_structure: ModelStructure {
                outputs: vec![Unknown {
                    index: 1,
                    ..Default::default()
                }],
                derivatives: vec![],
                initial_unknowns: vec![Unknown {
                    index: 1,
                    ..Default::default()
                }],
            },
            ..Default::default()
        };
        let expected = "\
<?xml version=\"1.0\" encoding=\"UTF-8\"?>
<fmiModelDescription
  fmiVersion=\"2.0\"
  modelName=\"Tiny\"
  guid=\"g\">
  <CoSimulation
    modelIdentifier=\"Tiny\"/>
  <ModelVariables>
    <!-- 1 -->
    <ScalarVariable name=\"y\" valueReference=\"7\" causality=\"output\" variability=\"continuous\">
      <Real/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index=\"1\"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index=\"1\"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
";
        assert_eq!(md.to_xml(), expected);
        assert_eq!(validate(&md), vec![]);
    }

    #[test]
    fn fmpy_accepts_what_we_write() {
        let python = fmpy_python();
        // Everything-description: FMPy must see the same numbers and strings we wrote.
        let ok = |name, md: &ModelDescription, probe| {
            run_fmpy(&python, name, md, probe)
                .unwrap_or_else(|p| panic!("FMPy rejected {name}:\n{}", p.join("\n")))
        };
        let out = ok(
            "everything",
            &everything(),
            "a = md.modelVariables[1]\n\
             print(md.modelName, md.coSimulation.modelIdentifier, md.coSimulation.maxOutputDerivativeOrder)\n\
             print(repr(a.description))\n\
             print(a.min, a.max, a.nominal, a.start, a.unit, a.displayUnit)\n\
             print([(d.name, d.factor) for d in md.unitDefinitions[0].displayUnits])\n\
             print([v.name for v in md.modelVariables])\n\
             print([u.variable.name for u in md.initialUnknowns], md.modelVariables[3].derivative.name)",
        );
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines[0], "Every & all every_all 2");
        assert_eq!(
            lines[1],
            "'quotes \" & <angles> \\'apostrophes\\'\\n\\ttab, newline, ümlaut, 角度'"
        );
        assert_eq!(
            lines[2],
            "-3.141592653589793 3.141592653589793 1e-300 0.1 rad deg"
        );
        assert_eq!(lines[3], "[('deg', 57.29577951308232)]");
        assert_eq!(
            lines[4],
            "['time', 'angle', 'x', 'der(x)', 'count', 'enable', 'file', 'mode']"
        );
        // InitialUnknowns resolved by FMPy; der(x) has derivative="3", i.e. it is d/dt of x.
        assert_eq!(lines[5], "['der(x)', 'count'] x");

        for (name, xml) in [("vendor", VENDOR), ("dahlquist", DAHLQUIST)] {
            let md = ModelDescription::from_xml(xml).unwrap();
            let out = ok(name, &md, "print(len(md.modelVariables))");
            assert_eq!(out.trim(), md.model_variables.len().to_string());
        }
    }
}
