//! Writing modelDescription.xml.
//!
//! The output is a pure function of the data: elements in the order the FMI 2.0 schema
//! demands, attributes in a fixed order, two-space indentation, `\n` line ends. Optional
//! attributes are written only when they differ from the spec default (flags only when
//! true, `initial` only when given), except `causality` and `variability`, which are
//! always written because readers of the file look for them. Reals use Rust's shortest
//! round-trip formatting (`{:?}`), so `from_xml(to_xml(md)) == md`.

#[cfg(test)]
mod tests;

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
