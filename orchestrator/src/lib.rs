//! cradle: the orchestrator of the adaptive head-and-neck immobilisation co-simulation.
//!
//! The importer is the crate `fmi-import`; [`inspect`] describes an FMU like `fmpy info`.
#![forbid(unsafe_code)]

pub mod inspect;

// Owned by the "system" engineer: SSP system structure and scenario tables.
pub mod scenario;
pub mod shard;
pub mod slurm;
pub mod ssp_export;
pub mod surface;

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
