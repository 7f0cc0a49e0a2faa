//! Writing modelDescription.xml.
use crate::ModelDescription;

impl ModelDescription {
    pub fn to_xml(&self) -> String {
        todo!("modeldesc writer")
    }
}
