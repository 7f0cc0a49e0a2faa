//! Closed-volume pneumatic membrane actuator, thesis Chapter 5.
//!
//! A latex membrane clamped on a circle of radius R is inflated by a piston through a tube; the
//! air is a closed charge, so the piston input u and the measured pressure P tell where the
//! membrane is (Section 5-3). The crate models:
//! * [`geometric`]: the spherical-cap approximation, Eqs. (5-9), (5-15)..(5-17);
//! * [`physical`]: the neo-Hookean large-deformation membrane, Eqs. (5-18)..(5-25), solved by
//!   shooting for free inflation and for frictionless or no-slip contact with a flat plate;
//! * [`tables`]: precomputed dimensionless tables of the physical model and their interpolants,
//!   stored and read by [`table_file`] (the only module doing I/O);
//! * [`pneumatic`]: Boyle's law of the closed system, Eqs. (5-11), (5-12);
//! * [`actuator`]: both composed into pressure, force (Eq. 5-13) and analytic stiffness
//!   (Eq. 5-14) at an input u and compression x, the relief valve, a leak, and the contact
//!   distance estimate of Section 5-7-4;
//! * [`params`]: parameters and the thesis' parameter sets (Tables 5-7, 5-8).
//!
//! Units are SI at the public surface of [`actuator`] and [`params`]; the model modules are
//! dimensionless (lengths / R, pressure / (E h0 / R)).

pub mod actuator;
pub mod design;
pub mod direct;
pub mod error;
pub mod geometric;
pub mod interp;
pub mod params;
pub mod physical;
pub mod pneumatic;
pub mod table_file;
pub mod tables;

pub use actuator::{Actuator, ActuatorState, PneumaticActuator};
pub use error::MembraneError;
pub use params::{ActuatorParams, Model};
pub use physical::Contact;
pub use tables::{MechanicsTables, TableSpec};
