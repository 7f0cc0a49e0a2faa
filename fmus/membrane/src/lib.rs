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
//!   distance estimate of Section 5-7-4; [`Actuator::at_input`] solves the free inflation of
//!   one input once ([`InflatedMembrane`]) for the many compressions of an equilibrium;
//! * [`params`]: parameters and the thesis' parameter sets (Tables 5-7, 5-8);
//! * [`tangential`]: the tangential stiffness k_t of a stuck contact patch
//!   (`docs/contact.md`): the mode-1 linearisation of the no-slip state, tabulated with the
//!   contact tables, read at an actuator state.
//!
//! Units are SI at the public surface of [`actuator`] and [`params`]; the model modules are
//! dimensionless (lengths / R, pressure / (E h0 / R)).
//!
//! # Modelling decisions (where the thesis leaves room)
//! * Input offset: the effective input is u + u_off, so the fitted u_off = 0.05 starts the
//!   membrane "already slightly inflated" (Section 5-7-2). V_atm = V_piston + V_tube is the
//!   volume at atmospheric pressure with a flat membrane (u + u_off = 0). See [`pneumatic`].
//! * Frictionless contact is integrated in the material coordinate from rho* = a / lambda_c
//!   rather than in r after Eq. (5-26): same boundary value problem, no division by cos(alpha).
//! * No-slip contact: the thesis' iteration Delta a = lambda_xi Delta rho* is integrated as the
//!   ODE d rho*/d a = 1 / lambda_xi(rho*+) (RK4 in a) along inflation at a fixed plate; each
//!   stage is a two-parameter shooting solve. The no-slip state therefore is the one reached by
//!   inflating against a fixed plate (Test 1 of Section 5-7-2), as in the thesis' tables.
//! * Tables are dimensionless and generic (any R, h0, E); Boyle's law is applied at run time by
//!   a one-dimensional Newton solve, and the stiffness is the exact total derivative of F along
//!   the closed system, obtained from the interpolants' derivatives by implicit differentiation.
//! * Relief valve: when the pressure would exceed the opening pressure, the state at the same
//!   plate position with P held at the opening pressure is returned, with the air charge that
//!   Boyle's law then requires (the excess is vented). Leak: air mass per second, converted to
//!   volume at P_atm with the density of air at 20 degC. Both act on the air charge carried by
//!   [`PneumaticActuator`]; [`Actuator::state`] uses the nominal charge.
//! * Only the stable branch of free inflation (eta <= eta_limit) is admitted: a state whose
//!   free deflection delta(u) would pass the limit point is an error, even if a plate would stop
//!   the membrane earlier (x is measured from delta(u), Section 5-5).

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
