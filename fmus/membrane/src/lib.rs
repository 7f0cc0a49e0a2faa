//! Closed-volume pneumatic membrane actuator, thesis Chapter 5: a latex membrane inflated by a
//! piston through a tube, a closed air charge, so the input u and the pressure P tell where the
//! membrane is (Section 5-3). SI at the surface of [`actuator`] and [`params`], dimensionless
//! inside. Modelling decisions: `docs/membrane.md`. Modules:
//! * [`geometric`]: the spherical-cap approximation, Eqs. (5-9), (5-15)..(5-17);
//! * [`physical`]: the neo-Hookean membrane, Eqs. (5-18)..(5-25), free and in contact;
//! * [`tables`]: dimensionless tables of the physical model and their interpolants;
//! * [`table_file`]: the tables as files (the only module doing I/O);
//! * [`pneumatic`]: Boyle's law of the closed system, Eqs. (5-11), (5-12);
//! * [`actuator`]: pressure, force (Eq. 5-13), stiffness (Eq. 5-14), relief valve, leak;
//! * [`params`]: parameters and the thesis' parameter sets (Tables 5-7, 5-8);
//! * [`tangential`]: the tangential stiffness k_t of a stuck patch (`docs/contact.md`).

#![forbid(unsafe_code)]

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
pub mod tangential;

pub use actuator::{
    Actuator, ActuatorState, InflatedMembrane, PneumaticActuator, BASE_PLATE_STIFFNESS,
};
pub use error::MembraneError;
pub use params::{ActuatorParams, Model};
pub use physical::Contact;
pub use tables::{MechanicsTables, TableSpec};
pub use tangential::{
    mode1_stiffness, strip_parts, strip_stiffness, tangential_parts, tangential_stiffness,
    TangentialStiffness,
};
