//! The FMI 2.0 `modelDescription.xml` as Rust data.
//!
//! Every FMU carries a modelDescription.xml that says what the binary inside can do and
//! which variables it exposes. In cradle this file is met twice: the export runtime
//! (`fmu-runtime`) and the packager (`fmu-pack`) *write* one for each of our FMUs from a
//! single Rust declaration of its variables, and the orchestrator *reads* the files of the
//! FMUs it imports (ours or a vendor's) to learn value references, causalities, units and
//! start values. This crate is that file and nothing else: no FFI, no file I/O, no ZIP.
//!
//! Data flows one way in each direction:
//!
//! - [`ModelDescription::from_xml`] parses a description into the types of this crate,
//!   filling in the spec's defaults for absent attributes and skipping everything it does
//!   not know (vendor elements and attributes, `VendorAnnotations`, `Annotations`,
//!   `SourceFiles`). Malformed XML, missing required attributes and values that do not
//!   parse are [`ParseError`]s that give line and column and name the variable.
//! - [`ModelDescription::to_xml`] writes a complete, deterministic document that FMPy
//!   0.3.32 accepts and validates; `from_xml(&md.to_xml()) == md`.
//! - [`validate`] reports every violation of the FMI 2.0 rules it finds, each naming the
//!   variable (or element) at fault: the checks of `fmpy validate` (unique names, naming
//!   convention, causality/variability/initial combinations, required and forbidden start
//!   values, units and display units, declared types, derivatives, the Outputs,
//!   Derivatives and InitialUnknowns of ModelStructure) plus spec rules FMPy leaves to its
//!   schema or does not check (fmiVersion "2.0", min <= start <= max, unique unit and
//!   type names, list order, at most one independent variable, ...).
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
