//! ModelStructure (spec 2.2.8): Outputs, Derivatives and InitialUnknowns against
//! the variables.

use super::{Checker, LISTS};
use crate::model::*;
use std::collections::HashSet;

impl Checker<'_> {
    pub(super) fn model_structure(&mut self) {
        let ms = &self.md.model_structure;
        let lists: [&Vec<Unknown>; 3] = [&ms.outputs, &ms.derivatives, &ms.initial_unknowns];
        for (name, list) in LISTS.iter().zip(lists) {
            let element = format!("ModelStructure/{name}");
            self.unknowns(&element, list);
            self.list_order(&element, list);
        }
        self.outputs_listed();
        self.derivatives_listed();
        self.initial_unknowns();
    }

    /// Indices must refer to variables (FMPy fails with an IndexError otherwise), and so
    /// must the dependencies, given with their kinds.
    fn unknowns(&mut self, element: &str, list: &[Unknown]) {
        let md = self.md;
        let n = md.model_variables.len();
        for u in list {
            let Some(v) = md.variable_at(u.index) else {
                self.report(
                    element,
                    format!(
                        "Unknown index=\"{}\" does not refer to a variable (there are {n})",
                        u.index
                    ),
                );
                continue;
            };
            for &d in u.dependencies.iter().flatten() {
                if md.variable_at(d).is_none() {
                    self.report(
                        &v.name,
                        format!("dependency {d} in {element} does not refer to a variable (there are {n})"),
                    );
                }
            }
            // FMPy: dependencies and dependenciesKind come together and have equal length.
            match (&u.dependencies, &u.dependencies_kind) {
                (None, Some(_)) => self.report(
                    &v.name,
                    format!("in {element}, dependenciesKind is given without dependencies"),
                ),
                (Some(d), Some(k)) if d.len() != k.len() => self.report(
                    &v.name,
                    format!(
                        "in {element}, dependencies has {} entries but dependenciesKind has {}",
                        d.len(),
                        k.len()
                    ),
                ),
                _ => {}
            }
            // Schema: the allowed kinds.
            for k in u.dependencies_kind.iter().flatten() {
                if !matches!(
                    k.as_str(),
                    "dependent" | "constant" | "fixed" | "tunable" | "discrete"
                ) {
                    self.report(
                        &v.name,
                        format!("in {element}, dependenciesKind \"{k}\" is not allowed"),
                    );
                }
            }
        }
    }

    fn list_order(&mut self, element: &str, list: &[Unknown]) {
        let md = self.md;
        // Each variable once per list; listed in ModelVariables order (spec 2.2.8: "ordered
        // list"; for InitialUnknowns the order by index is explicit).
        let mut seen = HashSet::new();
        for u in list.iter().filter(|u| md.variable_at(u.index).is_some()) {
            if !seen.insert(u.index) {
                let v = md.variable_at(u.index).expect("filtered");
                self.report(&v.name, format!("is listed more than once in {element}"));
            }
        }
        for pair in list.windows(2) {
            if pair[1].index < pair[0].index {
                let name_of = |i: u32| md.variable_at(i).map_or("?", |v| v.name.as_str());
                self.report(
                    element,
                    format!(
                        "is not in ModelVariables order: \"{}\" (index {}) is listed before \"{}\" (index {})",
                        name_of(pair[0].index),
                        pair[0].index,
                        name_of(pair[1].index),
                        pair[1].index
                    ),
                );
                break;
            }
        }
    }

    fn outputs_listed(&mut self) {
        let md = self.md;
        let ms = &md.model_structure;
        // FMPy: Outputs has exactly one entry for each variable with causality="output".
        let listed: HashSet<u32> = ms.outputs.iter().map(|u| u.index).collect();
        for (i, v) in md.model_variables.iter().enumerate() {
            let index = i as u32 + 1;
            if v.causality == Causality::Output && !listed.contains(&index) {
                self.report(
                    &v.name,
                    "has causality=\"output\" but is not listed in ModelStructure/Outputs",
                );
            }
            if v.causality != Causality::Output && listed.contains(&index) {
                self.report(
                    &v.name,
                    format!(
                        "is listed in ModelStructure/Outputs but has causality=\"{}\"",
                        v.causality
                    ),
                );
            }
        }
    }

    fn derivatives_listed(&mut self) {
        let md = self.md;
        let ms = &md.model_structure;
        // FMPy: each state derivative has the attribute "derivative". Spec 2.2.8: and is a
        // continuous Real.
        for u in &ms.derivatives {
            let Some(v) = md.variable_at(u.index) else {
                continue;
            };
            match &v.var_type {
                VariableType::Real {
                    derivative: None, ..
                } => self.report(
                    &v.name,
                    "is listed in ModelStructure/Derivatives but has no attribute \"derivative\"",
                ),
                VariableType::Real { .. } => {}
                other => self.report(
                    &v.name,
                    format!(
                        "is listed in ModelStructure/Derivatives but is of type {}",
                        other.type_name()
                    ),
                ),
            }
        }
    }

    fn initial_unknowns(&mut self) {
        let md = self.md;
        let ms = &md.model_structure;
        // FMPy: InitialUnknowns is exactly the set of spec 2.2.8: (1) outputs with
        // initial="approx" or "calculated", (2) calculated parameters, (3) states and state
        // derivatives (from Derivatives) with initial="approx" or "calculated".
        let unknown_initial = |v: &ScalarVariable| {
            matches!(
                v.effective_initial(),
                Some(Initial::Approx | Initial::Calculated)
            )
        };
        let mut expected: Vec<(u32, &'static str)> = Vec::new();
        for (i, v) in md.model_variables.iter().enumerate() {
            let index = i as u32 + 1;
            if v.causality == Causality::Output && unknown_initial(v) {
                expected.push((index, "an output with initial=\"approx\" or \"calculated\""));
            } else if v.causality == Causality::CalculatedParameter {
                expected.push((index, "a calculated parameter"));
            }
        }
        for u in &ms.derivatives {
            let Some(der) = md.variable_at(u.index) else {
                continue;
            };
            if unknown_initial(der) {
                expected.push((
                    u.index,
                    "a state derivative with initial=\"approx\" or \"calculated\"",
                ));
            }
            if let VariableType::Real {
                derivative: Some(si),
                ..
            } = der.var_type
            {
                if md.variable_at(si).is_some_and(unknown_initial) {
                    expected.push((
                        si,
                        "a continuous state with initial=\"approx\" or \"calculated\"",
                    ));
                }
            }
        }
        let actual: HashSet<u32> = ms.initial_unknowns.iter().map(|u| u.index).collect();
        let mut reported = HashSet::new();
        for (index, why) in &expected {
            if !actual.contains(index) && reported.insert(*index) {
                let v = md.variable_at(*index).expect("expected indices are valid");
                self.report(
                    &v.name,
                    format!("is {why} but is not listed in ModelStructure/InitialUnknowns"),
                );
            }
        }
        let expected: HashSet<u32> = expected.iter().map(|(i, _)| *i).collect();
        let mut reported = HashSet::new();
        for u in &ms.initial_unknowns {
            let Some(v) = md.variable_at(u.index) else {
                continue;
            };
            if !expected.contains(&u.index) && reported.insert(u.index) {
                self.report(
                    &v.name,
                    "is listed in ModelStructure/InitialUnknowns but is not an initial unknown \
                     (only outputs and states/derivatives with initial=\"approx\" or \"calculated\" \
                     and calculated parameters are)",
                );
            }
        }
    }
}
