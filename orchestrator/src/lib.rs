//! cradle: the command line of the adaptive head-and-neck immobilisation co-simulation, and
//! the rendering of its results ([`plots`], [`html`], [`inspect`]). The master algorithm is
//! the crate `master`, the importer `fmi-import`, the system structure `ssp`.
//!
//! Still here until they move to a studies crate: the monolithic runner ([`monolithic`]), the
//! thesis comparison ([`compare`]), the actuator design commands ([`actuator`]) and the check of
//! a patient's own surface ([`surface`]).
#![forbid(unsafe_code)]

pub mod actuator;
pub mod compare;
pub mod html;
pub mod inspect;
pub mod monolithic;
pub mod plots;
pub mod surface;
