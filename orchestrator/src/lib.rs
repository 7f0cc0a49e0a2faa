//! cradle: the command line of the adaptive head-and-neck immobilisation co-simulation, and
//! the rendering of its results ([`plots`], [`html`], [`inspect`]). The master algorithm is
//! the crate `master`, the importer `fmi-import`, the system structure `ssp`, and what is
//! compared against the thesis `studies`.
#![forbid(unsafe_code)]

pub mod html;
pub mod inspect;
pub mod plots;
