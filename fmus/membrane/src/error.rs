//! Errors of the membrane library. Every message names the quantity at fault.

use thiserror::Error;

/// Everything that can go wrong when evaluating a membrane actuator.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MembraneError {
    /// A parameter or input is outside its physical domain (NaN included).
    #[error("invalid {name} = {value}: {reason}")]
    InvalidParameter {
        /// Name of the offending parameter (e.g. `h0`, `u`, `x`).
        name: &'static str,
        /// Its value.
        value: f64,
        /// What the allowed domain is.
        reason: &'static str,
    },
    /// The requested state lies outside what the precomputed tables cover.
    #[error("{name} = {value} is outside the table range [{min}, {max}]; regenerate the tables with a wider range")]
    OutOfTableRange {
        /// Name of the dimensionless coordinate.
        name: &'static str,
        /// Its value.
        value: f64,
        /// Lower end of the table.
        min: f64,
        /// Upper end of the table.
        max: f64,
    },
    /// The equilibrium needs a larger contact radius than the tables hold (very large force).
    #[error("the contact radius would exceed the tabulated a/R = {a_max}: the force is beyond the tables' range; regenerate them with a larger radius_max")]
    ContactBeyondTable {
        /// Largest tabulated contact radius over R.
        a_max: f64,
    },
    /// The closed system has no equilibrium on the stable branch (before the limit point).
    #[error("input u = {u}: the closed system would inflate the membrane past its limit point (eta > {eta_limit}); use a smaller piston volume or input")]
    BeyondLimitPoint {
        /// Actuator input.
        u: f64,
        /// Dimensionless deflection of the limit point.
        eta_limit: f64,
    },
    /// The shooting method did not converge.
    #[error(
        "shooting did not converge for {what}: residual {residual:e} after {iterations} iterations"
    )]
    NoConvergence {
        /// Which boundary value problem.
        what: &'static str,
        /// Final residual norm.
        residual: f64,
        /// Iterations used.
        iterations: usize,
    },
    /// The ODE integration failed (step size underflow, state left the physical domain).
    #[error("ODE integration failed in {what}: {detail}")]
    Integration {
        /// Which integration.
        what: &'static str,
        /// What happened.
        detail: String,
    },
    /// A table file could not be read or written.
    #[error("table file: {0}")]
    TableFile(String),
}

/// Check that `value` is finite and strictly positive.
pub(crate) fn positive(name: &'static str, value: f64) -> Result<f64, MembraneError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(MembraneError::InvalidParameter {
            name,
            value,
            reason: "must be finite and > 0",
        })
    }
}

/// Check that `value` is finite and non-negative.
pub(crate) fn non_negative(name: &'static str, value: f64) -> Result<f64, MembraneError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(MembraneError::InvalidParameter {
            name,
            value,
            reason: "must be finite and >= 0",
        })
    }
}

/// Check that `value` is in the closed unit interval.
pub(crate) fn unit_interval(name: &'static str, value: f64) -> Result<f64, MembraneError> {
    if value.is_finite() && (0.0..=1.0).contains(&value) {
        Ok(value)
    } else {
        Err(MembraneError::InvalidParameter {
            name,
            value,
            reason: "must lie in [0, 1]",
        })
    }
}
