//! Scenario tables (in progress).
