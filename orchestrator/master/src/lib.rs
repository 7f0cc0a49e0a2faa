//! The master algorithm of cradle (thesis Sec. 7-5, Fig. 7-1, Algorithm 1): it loads a system
//! of FMI 2.0 Co-Simulation FMUs ([`execution`], through `fmi-import` and `ssp`), steps it once
//! per correction iteration ([`algorithm`], in the order of [`sequence`], with the
//! anatomy-membrane loop of [`algebraic_loop`]) over the trials of each scenario of a table ([`scenario`]), and writes
//! the results ([`report`], [`observer`], [`requirements`]), in shards and journals when a run
//! is split or resumed ([`shard`], [`slurm`]). [`ssp_export`] writes a scenario table as an SSP
//! archive. It links no physics: what it knows of the device, it reads from the FMUs.
#![forbid(unsafe_code)]

pub mod algebraic_loop;
pub mod algorithm;
pub mod execution;
pub mod observer;
pub mod outcome;
pub mod report;
pub mod requirements;
pub mod scenario;
pub mod sequence;
pub mod shard;
pub mod slurm;
pub mod ssp_export;
