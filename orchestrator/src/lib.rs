//! cradle: the FMI 2.0 importer and master algorithm.
//!
//! Modules (one noun each): `system` (the SSP system structure: components, connections,
//! parameters), `scenario` (scenario tables read from CSV).

pub mod scenario;
pub mod system;
