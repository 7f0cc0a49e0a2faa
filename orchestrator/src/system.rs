//! SSP system structure (in progress).
