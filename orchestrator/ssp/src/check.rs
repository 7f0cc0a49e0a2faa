//! Checking the wiring against the FMUs' model descriptions: [`check`] resolves every end
//! of every connection and binding to an FMU variable and collects each mismatch as a
//! [`ConnectionError`], so that all of them are reported at once.

use std::collections::{BTreeMap, HashMap};
use std::fmt;

use modeldesc::{Causality, ModelDescription, ScalarVariable, VariableType};

use super::*;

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
/// FMU's start value. In component order, then the FMU's.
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
