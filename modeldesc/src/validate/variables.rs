//! The checks of each ScalarVariable (spec 2.2.7): names, causality, variability,
//! initial, start values, and its typed part.

use super::names::is_structured_name;
use super::Checker;
use crate::model::*;
use std::collections::HashMap;

impl<'a> Checker<'a> {
    pub(super) fn variables(&mut self) {
        let md = self.md;
        let n = md.model_variables.len();
        self.variable_names();

        // Spec 2.2.7: at most one variable is independent, and it is a Real.
        let independents: Vec<&ScalarVariable> =
            md.variables_with(Causality::Independent).collect();
        if independents.len() > 1 {
            for v in &independents[1..] {
                self.report(
                    &v.name,
                    "is a second variable with causality=\"independent\"; at most one is allowed",
                );
            }
        }

        for v in &md.model_variables {
            self.causality_variability_start(v);
            self.variable_type(v, n);
        }
    }

    fn variable_names(&mut self) {
        let md = self.md;
        // FMPy: variable names are unique (FMI 2.0 spec p. 45).
        let mut first_index: HashMap<&str, usize> = HashMap::new();
        for (i, v) in md.model_variables.iter().enumerate() {
            if let Some(&j) = first_index.get(v.name.as_str()) {
                self.report(
                    &v.name,
                    format!(
                        "variable name is not unique (variables {} and {} have it)",
                        j + 1,
                        i + 1
                    ),
                );
            } else {
                first_index.insert(&v.name, i);
            }
        }

        // FMPy (_validate_variable_names): the naming convention.
        let structured = md.variable_naming_convention.as_deref() == Some("structured");
        for v in &md.model_variables {
            if structured {
                if !is_structured_name(&v.name) {
                    self.report(
                        &v.name,
                        "is not a legal variable name for variableNamingConvention=\"structured\"",
                    );
                }
            } else {
                for (c, what) in [
                    ('\r', "carriage return"),
                    ('\n', "line feed"),
                    ('\t', "tab"),
                ] {
                    if v.name.contains(c) {
                        self.report(
                            &v.name,
                            format!("variable name contains an illegal {what} character"),
                        );
                    }
                }
            }
        }
    }

    /// Type, causality, variability, initial and start value go together.
    fn causality_variability_start(&mut self, v: &ScalarVariable) {
        let s = v.name.as_str();
        let type_name = v.var_type.type_name();

        // FMPy: only Reals may be continuous.
        if v.variability == Variability::Continuous && type_name != "Real" {
            self.report(
                s,
                format!("is of type {type_name} and must not have variability=\"continuous\""),
            );
        }
        if v.causality == Causality::Independent && type_name != "Real" {
            self.report(
                s,
                format!("has causality=\"independent\" but is of type {type_name}, not Real"),
            );
        }

        // FMPy: legal combinations of causality, variability and initial (spec 2.2.7 table).
        let pair_legal = Initial::default_for(v.causality, v.variability).is_some();
        if !pair_legal {
            self.report(
                s,
                format!(
                    "the combination causality=\"{}\" and variability=\"{}\" is not allowed",
                    v.causality, v.variability
                ),
            );
        } else if let Some(initial) = v.initial {
            if !Initial::allowed_for(v.causality, v.variability).contains(&initial) {
                self.report(
                    s,
                    format!(
                        "initial=\"{initial}\" is not allowed with causality=\"{}\" and variability=\"{}\"",
                        v.causality, v.variability
                    ),
                );
            }
        }

        // FMPy: start values required (spec p. 53) ...
        let initial = v.effective_initial();
        let has_start = v.var_type.has_start();
        if !has_start && pair_legal {
            if v.causality == Causality::Input {
                self.report(s, "has causality=\"input\" but no start value");
            } else if let Some(i @ (Initial::Exact | Initial::Approx)) = initial {
                self.report(s, format!("has initial=\"{i}\" but no start value"));
            }
        }
        // ... and forbidden (spec 2.0.2 p. 49).
        if has_start {
            if initial == Some(Initial::Calculated) {
                self.report(s, "has initial=\"calculated\" but provides a start value");
            }
            if v.causality == Causality::Independent {
                self.report(
                    s,
                    "has causality=\"independent\" but provides a start value",
                );
            }
        }
    }

    /// Checks of the typed part: declared type, units, ranges, derivative.
    fn variable_type(&mut self, v: &ScalarVariable, n: usize) {
        let md = self.md;
        let s = v.name.as_str();
        let declared = self.declared_kind(v);

        match &v.var_type {
            VariableType::Real {
                attrs,
                start,
                derivative,
                reinit,
                ..
            } => {
                // Spec 2.2.7: "reinit: Only for ModelExchange (if only CoSimulation FMU, this
                // attribute must not be present)".
                if *reinit && !md.has_model_exchange {
                    self.report(
                        s,
                        "has reinit=\"true\", which only a Model Exchange FMU may use",
                    );
                }
                let base = match declared {
                    Some(TypeKind::Real(r)) => Some(r),
                    _ => None,
                };
                // FMPy: the variable's unit (or its type's) and display unit are defined.
                // A unit given on the type was already checked with the type.
                let unit = attrs
                    .unit
                    .as_deref()
                    .or(base.and_then(|b| b.unit.as_deref()));
                let display = attrs.display_unit.as_deref();
                if attrs.unit.is_some() || display.is_some() {
                    self.check_units(s, unit, display);
                }
                // Variable attributes override those of the declared type (spec 2.2.3).
                let min = attrs.min.or(base.and_then(|b| b.min));
                let max = attrs.max.or(base.and_then(|b| b.max));
                self.check_range(s, min, max, *start);

                if let Some(d) = *derivative {
                    self.derivative(v, d, n);
                }
            }
            VariableType::Integer { attrs, start, .. } => {
                let base = match declared {
                    Some(TypeKind::Integer(i)) => Some(i),
                    _ => None,
                };
                let min = attrs.min.or(base.and_then(|b| b.min));
                let max = attrs.max.or(base.and_then(|b| b.max));
                self.check_range(s, min, max, *start);
            }
            VariableType::Enumeration {
                min, max, start, ..
            } => {
                let items = match declared {
                    Some(TypeKind::Enumeration { items, .. }) => Some(items),
                    _ => None,
                };
                // Spec 2.2.3: min/max default to the smallest/largest item value.
                let lo = min.or(items.and_then(|it| it.iter().map(|i| i.value).min()));
                let hi = max.or(items.and_then(|it| it.iter().map(|i| i.value).max()));
                self.check_range(s, lo, hi, *start);
                if let (Some(x), Some(items)) = (start, items) {
                    if !items.iter().any(|i| i.value == *x) {
                        self.report(
                            s,
                            format!("start={x} is not the value of an Item of its Enumeration"),
                        );
                    }
                }
            }
            VariableType::Boolean { .. } | VariableType::String { .. } => {}
        }
    }

    /// FMPy: the declared type must exist. Spec 2.2.3: and be of the same base type.
    fn declared_kind(&mut self, v: &ScalarVariable) -> Option<&'a TypeKind> {
        let md = self.md;
        let s = v.name.as_str();
        let type_name = v.var_type.type_name();
        match v.var_type.declared_type() {
            None => None,
            Some(name) => match md.simple_type(name) {
                None => {
                    self.report(
                        s,
                        format!("declaredType \"{name}\" is not defined in TypeDefinitions"),
                    );
                    None
                }
                Some(t) if t.kind.type_name() != type_name => {
                    self.report(
                        s,
                        format!(
                            "is of type {type_name} but its declaredType \"{name}\" is of type {}",
                            t.kind.type_name()
                        ),
                    );
                    None
                }
                Some(t) => Some(&t.kind),
            },
        }
    }

    /// FMPy: derivative refers to an existing variable. Spec 2.2.7: to a Real other than
    /// the variable itself.
    fn derivative(&mut self, v: &ScalarVariable, d: u32, n: usize) {
        let md = self.md;
        let s = v.name.as_str();
        match md.variable_at(d) {
            None => self.report(
                s,
                format!("derivative=\"{d}\" does not refer to a variable (there are {n})"),
            ),
            Some(state) if state.var_type.type_name() != "Real" => self.report(
                s,
                format!(
                    "derivative=\"{d}\" refers to \"{}\", which is not a Real",
                    state.name
                ),
            ),
            Some(state) if std::ptr::eq(state, v) => self.report(
                s,
                format!("derivative=\"{d}\" refers to the variable itself"),
            ),
            Some(_) => {}
        }
    }
}
