//! One correction iteration monolithic vs co-simulated (placeholder, being written).
fn main() {}
