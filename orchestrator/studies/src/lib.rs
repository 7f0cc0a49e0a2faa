//! What cradle compares against the thesis, with the models linked directly: the monolithic
//! re-run of a scenario's trials ([`monolithic`]), the evidence and tables of `cradle compare`
//! ([`compare`]), the Chapter 5 actuator design commands ([`actuator`]) and the check of a
//! patient's own surface ([`surface`]). The research examples under `examples/` use the same
//! models. The co-simulation itself is the `master` crate's, which links none of this.
#![forbid(unsafe_code)]

pub mod actuator;
pub mod compare;
pub mod monolithic;
pub mod surface;
