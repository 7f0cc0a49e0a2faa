//! cradle: the orchestrator of the adaptive head-and-neck immobilisation co-simulation.
//!
//! So far: [`import`] loads FMI 2.0 Co-Simulation FMUs and runs instances of them;
//! [`simulate`] steps one FMU with FMPy's input/recording semantics; [`csvio`] reads and
//! writes the FMI cross-check CSV files; [`inspect`] describes an FMU like `fmpy info`.
//!
//! All FFI lives in [`import`]; the rest of the crate is safe Rust (enforced below).
#![deny(unsafe_code)]

pub mod csvio;
#[allow(unsafe_code)]
pub mod import;
pub mod inspect;
pub mod simulate;

// Owned by the "system" engineer: SSP system structure and scenario tables.
pub mod scenario;
pub mod shard;
pub mod slurm;
pub mod ssp;
pub mod surface;
pub mod system;

// Owned by the "master" engineer: the master algorithm of thesis Sec. 7-5 (cradle run).
pub mod algebraic_loop;
pub mod algorithm;
pub mod execution;
pub mod monolithic;
pub mod observer;
pub mod report;
pub mod requirements;

// Owned by the "actuator" engineer: actuator design figures and tables (cradle actuator).
pub mod actuator;
