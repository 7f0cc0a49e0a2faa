//! Reading modelDescription.xml.
use crate::ModelDescription;

/// A modelDescription.xml that could not be read; the message names line and column.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct ParseError {
    pub message: String,
    pub line: Option<usize>,
    pub column: Option<usize>,
}

impl ModelDescription {
    pub fn from_xml(_xml: &str) -> Result<ModelDescription, ParseError> {
        todo!("modeldesc reader")
    }
}
