//! Closed-volume pneumatic membrane actuator, thesis Chapter 5.
pub mod error;
pub mod geometric;
pub mod physical;

pub use error::MembraneError;
