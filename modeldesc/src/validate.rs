//! Spec checks on a model description.
use crate::ModelDescription;

/// One violation of the FMI 2.0 rules, naming the variable or element at fault.
#[derive(Debug, Clone, PartialEq)]
pub struct Violation {
    pub subject: String,
    pub message: String,
}

pub fn validate(_md: &ModelDescription) -> Vec<Violation> {
    todo!("modeldesc validate")
}
