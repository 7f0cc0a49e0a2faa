//! The FMI 2.0 `modelDescription.xml` as Rust data: written by the export side (`fmu-runtime`,
//! `fmu-pack`) from one declaration of an FMU's variables, read by the orchestrator for the FMUs
//! it imports. [`ModelDescription::from_xml`] parses (spec defaults filled in, unknown elements
//! skipped, [`ParseError`] with line and column), [`ModelDescription::to_xml`] writes a
//! deterministic document, [`validate`] reports every FMI 2.0 rule broken. Co-Simulation only in
//! depth. No FFI, file I/O or ZIP. What each checks: `docs/modeldesc.md`.
//!
//! ```
//! use modeldesc::{validate, ModelDescription};
//!
//! let xml = r#"<fmiModelDescription fmiVersion="2.0" modelName="Gain" guid="{1}">
//!   <CoSimulation modelIdentifier="Gain"/>
//!   <ModelVariables>
//!     <ScalarVariable name="k" valueReference="0" causality="parameter" variability="fixed">
//!       <Real/>
//!     </ScalarVariable>
//!   </ModelVariables>
//!   <ModelStructure/>
//! </fmiModelDescription>"#;
//! let md = ModelDescription::from_xml(xml).unwrap();
//! let problems: Vec<String> = validate(&md).iter().map(|v| v.to_string()).collect();
//! assert_eq!(problems, ["k: has initial=\"exact\" but no start value"]);
//! ```

mod model;
mod read;
#[cfg(test)]
mod testutil;
mod validate;
mod write;

pub use model::*;
pub use read::ParseError;
pub use validate::{validate, Violation};
