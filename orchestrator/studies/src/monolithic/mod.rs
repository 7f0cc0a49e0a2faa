//! The master algorithm of [`master::algorithm`] with the models linked directly in one
//! process: no FMI, no `.ssd`, no algebraic loop across a boundary. It exists to check the
//! co-simulation against (`tests/monolithic.rs`) and to bench it against
//! (`benches/monolithic.rs`: co-simulated <= 1.3x monolithic).
//!
//! One trial ([`run_trial`] on a [`System`]) is the co-simulated trial of
//! [`master::algorithm::run_trial`] on `scenarios/system.ssd`: the same scenario row, seeds,
//! body offsets, bindings, iteration order (controller -> couch -> anatomy and membranes ->
//! X-ray -> controller, Fig. 7-1) and records. Each component is the physics library its FMU
//! wraps, called the way the FMU face calls it: the couch and X-ray in [`System`], the
//! anatomy with its eight membranes and their force sensors in `plant`, the controller in
//! `controller_unit`, the membrane tables every trial shares in [`Models`]. What each mirrors,
//! in detail: docs/monolithic.md.

mod controller_unit;
mod models;
mod plant;
mod system;

pub use models::{table_bytes_in_fmu, tables_in_fmu, Models};
pub(crate) use plant::{back_shape, cc_placement, contact_settings};
pub use system::{run_trial, run_trial_with_commands, Commands, System};

/// The no-slip tables' file in both FMUs' resources (one definition, in the membrane crate).
pub use membrane::table_file::NO_SLIP_TABLES;

/// Controller status of a nominal-model failure (`Controller.fmu`'s, [`controller::face`]).
pub use controller::face::STATUS_MODEL_FAILURE;

/// Why a monolithic trial stopped early (the co-simulation's fmi2Error / fmi2Discard).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Failure {
    #[error("component `{component}`: {message}")]
    Component {
        component: &'static str,
        message: String,
    },
    #[error("reading the membrane tables: {0}")]
    Tables(String),
    /// The controller released the patient ([`master::algorithm::Released`]).
    #[error(transparent)]
    Released(#[from] master::algorithm::Released),
}

fn fail(component: &'static str) -> impl Fn(String) -> Failure {
    move |message| Failure::Component { component, message }
}

/// Departures from the co-simulated system, for diagnosis. `Default` is the co-simulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Variant {
    /// No couch execution error (sigma 0). False (the co-simulation): Table 3-1's 0.05 deg /
    /// 0.1 mm, which the master never switches off.
    pub exact_couch: bool,
}
