//! The plant variant of an exported archive (`cradle ssp export --plant`): the system with the
//! anatomy and its loop members (the eight membranes) replaced by one `Plant.fmu`
//! (`fmus/plant`), which solves their algebraic loop inside its `fmi2DoStep`, so that a
//! generic co-simulation master (FMPy's `simulate_ssp`, most SSP tools: every component steps
//! once per communication step, no loop solving) runs the whole device.
//!
//! Names: the anatomy's connector `V` is the plant's `V`; membrane `i`'s (the `i`-th loop
//! member, actuator order) `V` is the plant's `membrane_V_i` where the plant has it (its
//! `gap`, which the anatomy has too), else `V_i`. Connections between two parts of the plant
//! are dropped (the plant solves them); one with a part at one end is re-attached to the
//! plant. The parts' parameter bindings in the `.ssd` and the rows' `.ssv` are renamed the
//! same way. The other components keep their connectors, except an input that nothing is
//! connected to: a generic master sets every input connector at every step, from 0 when
//! nothing feeds it (FMPy: `connector.value = 0.0`), which would switch the X-ray's `measure`
//! off; left out, the input keeps its start value.
//!
//! The variant carries no `org.cradle.sequence` annotation ([`crate::sequence`]): it is for
//! masters that step every component once per step in their own order, and has no loop role
//! to give (cradle's master refuses it, [`crate::algorithm::Plan::new`]). The archive written
//! without the plant option keeps the `.ssd`'s annotation as it is.

use std::fmt::Write as _;

use crate::algorithm::{Binding, Plan};
use crate::execution::SystemModel;
use fmi_import::Fmu;
use modeldesc::{Causality, VariableType};
use ssp::{Component, ConnectorKind, DataType, ParameterValue, SystemStructure};

/// The plant's name in the exported system.
pub const PLANT: &str = "plant";

/// Which part of the plant a component is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Part {
    Anatomy,
    /// The loop member with this index (0-based, actuator order).
    Member(usize),
}

/// The parts of the plant in `model`'s system: the anatomy and the loop members.
pub struct Parts<'a> {
    anatomy: &'a str,
    members: &'a [String],
    plant: &'a Fmu,
}

impl<'a> Parts<'a> {
    pub fn new(model: &'a SystemModel, plan: &'a Plan, plant: &'a Fmu) -> Self {
        Parts {
            anatomy: &model.components[plan.anatomy].name,
            members: &plan.member_names,
            plant,
        }
    }

    fn part(&self, component: &str) -> Option<Part> {
        if component == self.anatomy {
            return Some(Part::Anatomy);
        }
        self.members
            .iter()
            .position(|m| m == component)
            .map(Part::Member)
    }

    /// The plant's variable for `variable` of `component` (a part), if the plant has one.
    fn rename(&self, part: Part, variable: &str) -> Option<String> {
        let has = |n: &str| self.plant.variable(n).is_some();
        match part {
            Part::Anatomy => has(variable).then(|| variable.to_string()),
            Part::Member(i) => {
                let own = format!("membrane_{variable}_{}", i + 1);
                let plain = format!("{variable}_{}", i + 1);
                if has(&own) {
                    Some(own)
                } else {
                    has(&plain).then_some(plain)
                }
            }
        }
    }

    /// `component.variable` as the plant variant names it (unchanged outside the plant).
    fn endpoint(&self, component: &str, variable: &str) -> Result<(String, String), String> {
        match self.part(component) {
            None => Ok((component.to_string(), variable.to_string())),
            Some(p) => self
                .rename(p, variable)
                .map(|v| (PLANT.to_string(), v))
                .ok_or_else(|| {
                    format!(
                        "{component}.{variable} has no counterpart in {} (the plant's names are \
                         the anatomy's, and <name>_<i> for membrane i)",
                        self.plant.model_description().model_name
                    )
                }),
        }
    }

    /// A row's bindings renamed for the plant variant.
    pub fn bindings(&self, bindings: &[Binding]) -> Result<Vec<Binding>, String> {
        bindings
            .iter()
            .map(|b| {
                let (component, variable) = self.endpoint(&b.component, &b.variable)?;
                Ok(Binding {
                    component,
                    variable,
                    ..b.clone()
                })
            })
            .collect()
    }

    /// Whether `component` is one of the plant's parts.
    pub fn contains(&self, component: &str) -> bool {
        self.part(component).is_some()
    }

    /// What the plant variant's parameter sets add for a master that steps every component once
    /// per communication step from the others' last outputs, with connections started at 0
    /// (FMPy's `simulate_ssp`):
    ///
    /// * the plant holds its pistons at their start values (the controller's initial command, set
    ///   in the same parameter set) for the first step, which such a master gives pistons 0;
    /// * the controller's `measurement_latency` is the longest path of connections from the
    ///   controller back to it (controller -> couch -> plant -> X-ray -> controller: 4): a
    ///   command reaches the registration that sees it that many steps later, and the controller
    ///   holds it until then (where the controller has the parameter).
    pub fn generic_master_bindings(
        &self,
        structure: &SystemStructure,
        plan: &Plan,
        model: &SystemModel,
    ) -> Vec<Binding> {
        use crate::execution::Value;
        let mut out = vec![Binding {
            component: PLANT.to_string(),
            variable: "pistons_from_time".to_string(),
            value: Value::Real(crate::algorithm::STEP),
            required: true,
        }];
        let controller = &model.components[plan.controller].name;
        if model.has_variable(plan.controller, "measurement_latency") {
            // The plant variant's components: the plant's parts are one node.
            let node = |c: &str| {
                if self.contains(c) {
                    PLANT.to_string()
                } else {
                    c.to_string()
                }
            };
            let mut edges: Vec<(String, String)> = Vec::new();
            for k in &structure.connections {
                if let (Some(a), Some(b)) = (&k.start_element, &k.end_element) {
                    let e = (node(a), node(b));
                    if e.0 != e.1 && !edges.contains(&e) {
                        edges.push(e);
                    }
                }
            }
            let latency = longest_cycle(&edges, controller).max(1);
            out.push(Binding {
                component: controller.clone(),
                variable: "measurement_latency".to_string(),
                value: Value::Integer(latency as i32),
                required: true,
            });
        }
        out
    }
}

/// The number of edges of the longest simple cycle through `start` (0 if none).
fn longest_cycle(edges: &[(String, String)], start: &str) -> usize {
    fn walk(edges: &[(String, String)], start: &str, at: &str, seen: &mut Vec<String>) -> usize {
        let mut best = 0;
        for (a, b) in edges {
            if a != at {
                continue;
            }
            if b == start {
                best = best.max(seen.len());
            } else if !seen.contains(b) {
                seen.push(b.clone());
                best = best.max(walk(edges, start, b, seen));
                seen.pop();
            }
        }
        best
    }
    let mut seen = vec![start.to_string()];
    walk(edges, start, start, &mut seen)
}

fn attr(s: &str) -> String {
    quick_xml::escape::escape(s).into_owned()
}

fn write_type(out: &mut String, t: &Option<DataType>) {
    match t {
        Some(DataType::Real { unit: Some(u) }) => {
            let _ = write!(out, "<ssc:Real unit=\"{}\"/>", attr(u));
        }
        Some(DataType::Real { unit: None }) => out.push_str("<ssc:Real/>"),
        Some(DataType::Integer) => out.push_str("<ssc:Integer/>"),
        Some(DataType::Boolean) => out.push_str("<ssc:Boolean/>"),
        Some(DataType::String) => out.push_str("<ssc:String/>"),
        Some(DataType::Enumeration { name: Some(n) }) => {
            let _ = write!(out, "<ssc:Enumeration name=\"{}\"/>", attr(n));
        }
        Some(DataType::Enumeration { name: None }) => out.push_str("<ssc:Enumeration/>"),
        Some(DataType::Binary) => out.push_str("<ssc:Binary/>"),
        None => {}
    }
}

fn write_value(out: &mut String, v: &ParameterValue) {
    match v {
        ParameterValue::Real { value, unit } => {
            let _ = write!(
                out,
                "<ssv:Real value=\"{}\"",
                fmi_import::csvio::py_repr(*value)
            );
            if let Some(u) = unit {
                let _ = write!(out, " unit=\"{}\"", attr(u));
            }
            out.push_str("/>");
        }
        ParameterValue::Integer(i) => {
            let _ = write!(out, "<ssv:Integer value=\"{i}\"/>");
        }
        ParameterValue::Boolean(b) => {
            let _ = write!(out, "<ssv:Boolean value=\"{b}\"/>");
        }
        ParameterValue::String(s) => {
            let _ = write!(out, "<ssv:String value=\"{}\"/>", attr(s));
        }
    }
}

/// One component element: connectors and an inline parameter set.
fn write_component(
    out: &mut String,
    name: &str,
    source: &str,
    connectors: &[(String, ConnectorKind, Option<DataType>)],
    parameters: &[(String, ParameterValue)],
) {
    let _ = writeln!(
        out,
        "      <ssd:Component name=\"{}\" type=\"application/x-fmu-sharedlibrary\" source=\"{}\">",
        attr(name),
        attr(source)
    );
    out.push_str("        <ssd:Connectors>\n");
    for (n, kind, t) in connectors {
        let _ = write!(
            out,
            "          <ssd:Connector name=\"{}\" kind=\"{}\">",
            attr(n),
            kind.as_str()
        );
        write_type(out, t);
        out.push_str("</ssd:Connector>\n");
    }
    out.push_str("        </ssd:Connectors>\n");
    if !parameters.is_empty() {
        out.push_str(
            "        <ssd:ParameterBindings>\n          <ssd:ParameterBinding>\n            \
             <ssd:ParameterValues>\n",
        );
        let _ = writeln!(
            out,
            "              <ssv:ParameterSet version=\"1.0\" name=\"{}\">\n                <ssv:Parameters>",
            attr(name)
        );
        for (n, v) in parameters {
            let _ = write!(
                out,
                "                  <ssv:Parameter name=\"{}\">",
                attr(n)
            );
            write_value(out, v);
            out.push_str("</ssv:Parameter>\n");
        }
        out.push_str(
            "                </ssv:Parameters>\n              </ssv:ParameterSet>\n            \
             </ssd:ParameterValues>\n          </ssd:ParameterBinding>\n        \
             </ssd:ParameterBindings>\n",
        );
    }
    out.push_str("      </ssd:Component>\n");
}

/// The connector type of the plant's variable `name`.
fn plant_connector(
    plant: &Fmu,
    name: &str,
) -> Result<(String, ConnectorKind, Option<DataType>), String> {
    let v = plant
        .variable(name)
        .ok_or_else(|| format!("Plant.fmu has no variable `{name}`"))?;
    let kind = match v.causality {
        Causality::Input => ConnectorKind::Input,
        Causality::Output => ConnectorKind::Output,
        Causality::Parameter => ConnectorKind::Parameter,
        Causality::CalculatedParameter => ConnectorKind::CalculatedParameter,
        other => {
            return Err(format!(
                "Plant.fmu's `{name}` has causality {other:?}, not a connector's"
            ))
        }
    };
    let md = plant.model_description();
    let t = match &v.var_type {
        VariableType::Real { .. } => DataType::Real {
            unit: fmi_import::real_unit(md, v).map(str::to_string),
        },
        VariableType::Integer { .. } => DataType::Integer,
        VariableType::Boolean { .. } => DataType::Boolean,
        VariableType::String { .. } => DataType::String,
        VariableType::Enumeration { .. } => DataType::Enumeration { name: None },
    };
    Ok((name.to_string(), kind, Some(t)))
}

/// The plant variant's `SystemStructure.ssd`: `structure` with its plant parts replaced by the
/// component [`PLANT`] of `plant` (archive entry `plant_entry`); `sources` gives every other
/// component's archive entry.
pub fn system(
    structure: &SystemStructure,
    parts: &Parts<'_>,
    plant_entry: &str,
    sources: &[(String, String)],
) -> Result<String, String> {
    let connected = |c: &Component, n: &str| {
        structure.connections.iter().any(|k| {
            (k.start_element.as_deref() == Some(c.name.as_str()) && k.start_connector == n)
                || (k.end_element.as_deref() == Some(c.name.as_str()) && k.end_connector == n)
        })
    };
    let (connections, plant_connectors) = plant_connections(structure, parts)?;
    let plant_parameters = plant_parameters(structure, parts)?;
    let mut out = String::new();
    out.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    // (An XML comment may not hold a double hyphen: no `--plant` in it.)
    out.push_str(
        "<!--\n  The plant variant of this system (written by `cradle ssp export` with its plant \
         option):\n  the anatomy and its membranes are one Plant.fmu, which solves their algebraic loop in \
         each step, so that a\n  master that does not solve loops runs it. cradle's own master \
         runs the separate FMUs.\n-->\n",
    );
    let _ = writeln!(
        out,
        "<ssd:SystemStructureDescription\n    xmlns:ssd=\"{}\"\n    xmlns:ssc=\"{}\"\n    \
         xmlns:ssv=\"{}\"\n    version=\"1.0\" name=\"{}\">",
        ssp::NS_SSD,
        ssp::NS_SSC,
        ssp::NS_SSV,
        attr(&structure.description_name)
    );
    let _ = writeln!(
        out,
        "  <ssd:System name=\"{}\">\n    <ssd:Elements>",
        attr(&structure.name)
    );
    for c in &structure.components {
        if parts.contains(&c.name) {
            continue;
        }
        let source = sources
            .iter()
            .find(|(n, _)| *n == c.name)
            .map_or(c.source.as_str(), |(_, e)| e.as_str());
        let connectors: Vec<_> = c
            .connectors
            .iter()
            .filter(|k| k.kind != ConnectorKind::Input || connected(c, &k.name))
            .map(|k| (k.name.clone(), k.kind, k.data_type.clone()))
            .collect();
        let parameters: Vec<_> = c
            .parameters
            .iter()
            .map(|p| (p.name.clone(), p.value.clone()))
            .collect();
        write_component(&mut out, &c.name, source, &connectors, &parameters);
    }
    let connectors = plant_connectors
        .iter()
        .map(|n| plant_connector(parts.plant, n))
        .collect::<Result<Vec<_>, _>>()?;
    write_component(&mut out, PLANT, plant_entry, &connectors, &plant_parameters);
    out.push_str("    </ssd:Elements>\n    <ssd:Connections>\n");
    for ((sc, sv), (ec, ev)) in &connections {
        let _ = writeln!(
            out,
            "      <ssd:Connection startElement=\"{}\" startConnector=\"{}\" endElement=\"{}\" \
             endConnector=\"{}\"/>",
            attr(sc),
            attr(sv),
            attr(ec),
            attr(ev)
        );
    }
    out.push_str("    </ssd:Connections>\n  </ssd:System>\n");
    if let Some(d) = &structure.default_experiment {
        out.push_str("  <ssd:DefaultExperiment");
        if let Some(t) = d.start_time {
            let _ = write!(out, " startTime=\"{}\"", fmi_import::csvio::py_repr(t));
        }
        if let Some(t) = d.stop_time {
            let _ = write!(out, " stopTime=\"{}\"", fmi_import::csvio::py_repr(t));
        }
        out.push_str("/>\n");
    }
    out.push_str("</ssd:SystemStructureDescription>\n");
    Ok(out)
}

/// A connection as (component, connector) at each end.
type Ends = ((String, String), (String, String));

/// The connections, re-attached to the plant or dropped inside it, and the plant's
/// connectors they use.
fn plant_connections(
    structure: &SystemStructure,
    parts: &Parts<'_>,
) -> Result<(Vec<Ends>, Vec<String>), String> {
    let mut connections = Vec::new();
    let mut plant_connectors: Vec<String> = Vec::new();
    for k in &structure.connections {
        let (Some(s), Some(e)) = (&k.start_element, &k.end_element) else {
            return Err(format!(
                "line {}: a connection to the system's own connectors; the plant variant has \
                 components only",
                k.line
            ));
        };
        let inside = (parts.contains(s), parts.contains(e));
        if inside == (true, true) {
            continue;
        }
        let from = parts.endpoint(s, &k.start_connector)?;
        let to = parts.endpoint(e, &k.end_connector)?;
        for (c, v) in [&from, &to] {
            if c == PLANT && !plant_connectors.contains(v) {
                plant_connectors.push(v.clone());
            }
        }
        connections.push((from, to));
    }
    Ok((connections, plant_connectors))
}

/// The parts' own bindings, renamed to the plant's parameters.
fn plant_parameters(
    structure: &SystemStructure,
    parts: &Parts<'_>,
) -> Result<Vec<(String, ParameterValue)>, String> {
    let mut plant_parameters = Vec::new();
    for c in &structure.components {
        let Some(p) = parts.part(&c.name) else {
            continue;
        };
        for b in &c.parameters {
            let name = parts.rename(p, &b.name).ok_or_else(|| {
                format!(
                    "{}: {}.{} has no counterpart in the plant",
                    structure.file.display(),
                    c.name,
                    b.name
                )
            })?;
            plant_parameters.push((name, b.value.clone()));
        }
    }
    Ok(plant_parameters)
}
