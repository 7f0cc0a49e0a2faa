//! The FMI 2.0 `modelDescription.xml` as Rust data.
//!
//! Data flows one way in each direction: [`ModelDescription::from_xml`] parses a vendor's
//! (or our own) description into these types, tolerating elements, attributes and
//! annotations it does not know; [`ModelDescription::to_xml`] writes a description that
//! `fmpy validate` accepts; [`validate`] reports every spec violation it finds, each naming
//! the variable (or element) at fault.
//!
//! Only the Co-Simulation side of FMI 2.0 is modelled in depth; a `ModelExchange` element is
//! recorded as present so that importers can refuse ME-only FMUs with a clear message.

mod model;
mod read;
#[cfg(test)]
mod testutil;
mod validate;
mod write;

pub use model::*;
pub use read::ParseError;
pub use validate::{validate, Violation};
