//! Spec checks on a model description.
//!
//! [`validate`] runs every check and returns all violations, in a fixed order (document,
//! units and types, variables, model structure, default experiment). It mirrors what
//! `fmpy validate` (FMPy 0.3.32, `fmpy/validation.py` and the checks that
//! `fmpy/model_description.py` makes while reading) reports, plus rules of the FMI 2.0
//! specification that FMPy leaves to its XML schema or does not check. Each check says
//! where it comes from in a comment: "FMPy" for the ones FMPy makes, "spec" (with the
//! section) or "schema" for the rest.
//!
//! A `Checker` walks the description once per part and collects the violations: the
//! document and default experiment here, units and types in `types`, each variable in
//! `variables`, ModelStructure in `structure`; the grammars they need are in `names`.

mod names;
mod structure;
#[cfg(test)]
mod tests;
mod types;
mod variables;

use crate::model::*;
use names::{is_c_identifier, is_xs_date_time};

/// One violation of the FMI 2.0 rules, naming the variable or element at fault.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Violation {
    /// The variable name, or the element (e.g. `fmiModelDescription`, `Unit "m"`,
    /// `ModelStructure/Outputs`) at fault.
    pub subject: String,
    pub message: String,
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.subject, self.message)
    }
}

/// Every FMI 2.0 rule the description breaks; empty if it is valid.
pub fn validate(md: &ModelDescription) -> Vec<Violation> {
    let mut c = Checker {
        md,
        out: Vec::new(),
    };
    c.document();
    c.units_and_types();
    c.variables();
    c.model_structure();
    c.default_experiment();
    c.out
}

struct Checker<'a> {
    md: &'a ModelDescription,
    out: Vec<Violation>,
}

/// The three lists of ModelStructure, by element name.
const LISTS: [&str; 3] = ["Outputs", "Derivatives", "InitialUnknowns"];

impl<'a> Checker<'a> {
    fn report(&mut self, subject: impl Into<String>, message: impl Into<String>) {
        self.out.push(Violation {
            subject: subject.into(),
            message: message.into(),
        });
    }

    fn document(&mut self) {
        let md = self.md;
        let s = "fmiModelDescription";
        // FMPy: read_model_description refuses other versions; we read FMI 2.0 only.
        if md.fmi_version != "2.0" {
            self.report(
                s,
                format!("fmiVersion is \"{}\" but must be \"2.0\"", md.fmi_version),
            );
        }
        // Spec 2.2.1: an FMU implements at least one of the two interface types.
        if md.co_simulation.is_none() && !md.has_model_exchange {
            self.report(s, "has neither a CoSimulation nor a ModelExchange element");
        }
        // Spec 4.3.1: modelIdentifier prefixes the C function names and names the binary.
        if let Some(cs) = &md.co_simulation {
            if !is_c_identifier(&cs.model_identifier) {
                self.report(
                    "CoSimulation",
                    format!(
                        "modelIdentifier \"{}\" is not a valid C identifier",
                        cs.model_identifier
                    ),
                );
            }
        }
        // Schema: the two allowed values.
        if let Some(conv) = &md.variable_naming_convention {
            if conv != "flat" && conv != "structured" {
                self.report(
                    s,
                    format!("variableNamingConvention is \"{conv}\" but must be \"flat\" or \"structured\""),
                );
            }
        }
        // Schema: generationDateAndTime is an xs:dateTime.
        if let Some(dt) = &md.generation_date_and_time {
            if !is_xs_date_time(dt) {
                self.report(
                    s,
                    format!(
                        "generationDateAndTime \"{dt}\" is not an xs:dateTime such as \"2026-01-31T12:00:00Z\""
                    ),
                );
            }
        }
        // Schema: ModelVariables holds at least one ScalarVariable.
        if md.model_variables.is_empty() {
            self.report("ModelVariables", "must contain at least one ScalarVariable");
        }
    }

    fn default_experiment(&mut self) {
        let Some(de) = &self.md.default_experiment else {
            return;
        };
        let s = "DefaultExperiment";
        // Not FMPy: values a master cannot use.
        if let (Some(t0), Some(t1)) = (de.start_time, de.stop_time) {
            if t1 < t0 {
                self.report(s, format!("stopTime={t1} is before startTime={t0}"));
            }
        }
        if let Some(h) = de.step_size {
            if h <= 0.0 || !h.is_finite() {
                self.report(s, format!("stepSize={h} is not a positive number"));
            }
        }
        if let Some(tol) = de.tolerance {
            if tol <= 0.0 || !tol.is_finite() {
                self.report(s, format!("tolerance={tol} is not a positive number"));
            }
        }
    }
}
