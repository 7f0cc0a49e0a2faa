//! `cradle actuator`: the actuator design figures and tables of thesis Chapter 5, computed with
//! the membrane physics library (crate `membrane`).
//!
//! Data flow: the physical model's dimensionless tables are generated once per run
//! ([`Tables::generate`], a few seconds optimised), the actuators of Table 5-7 (design) or of the
//! tested side actuator (Section 5-7, Table 5-8 fitted values) are built on them, and each figure
//! is first computed as plain data ([`inflation_curves`], [`preload_stiffness`],
//! [`gap_estimates`]) and then drawn with plotters into a PNG that is written atomically
//! (temporary file in the target directory, then rename). The tables are printed by
//! [`table_5_4`] and [`optimise`] next to the thesis' values.
//!
//! SI units inside; mm, kPa, kN/m and mL only in the printed and plotted output.

mod cli;
mod data;
mod plot;
mod tables;

#[cfg(test)]
mod tests;

use std::path::PathBuf;
use std::sync::Arc;

use membrane::{Contact, MechanicsTables, MembraneError, TableSpec};

pub use cli::{run, ActuatorCommand};
pub use data::{
    gap_estimates, inflation_curves, preload_stiffness, sensor_reading, Curve, GapEstimate,
    InflationCurves, SENSOR_COUNTS, SENSOR_FULL_SCALE,
};
pub use plot::{
    figure_gaps, plot_estimation, plot_inflation, plot_stiffness, plots, PlotOptions,
    StiffnessCurve, PRELOAD_BACK, PRELOAD_SIDE,
};
pub use tables::{
    back_requirement, extension_lever_arm_for, format_table_5_4, format_table_5_7, optimise,
    side_requirement, table_5_4, theta_max, thickness_bound, Optimum, StiffnessRow, DELTA_MAX,
    TABLE_5_7,
};

/// Errors of the actuator commands; each names what is at fault.
#[derive(Debug, thiserror::Error)]
pub enum ActuatorError {
    /// The membrane library refused an evaluation.
    #[error("{context}: {source}")]
    Membrane {
        /// What was being computed.
        context: String,
        /// The library's error.
        source: MembraneError,
    },
    /// Drawing a figure failed (fonts are the usual cause).
    #[error(
        "cannot draw '{path}': {message} (text needs a system sans-serif font found by \
         fontconfig: install fonts-dejavu-core, `make deps` does it)"
    )]
    Plot {
        /// Figure being drawn.
        path: PathBuf,
        /// plotters' message.
        message: String,
    },
    /// Creating, writing or renaming a file failed.
    #[error("cannot write '{path}': {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The optimisation found no feasible design on the thickness grid.
    #[error("no feasible design for any h0 in the grid {0}")]
    Infeasible(String),
    /// A command-line value is unusable.
    #[error("{0}")]
    Usage(String),
}

fn membrane_err(context: impl Into<String>) -> impl FnOnce(MembraneError) -> ActuatorError {
    let context = context.into();
    move |source| ActuatorError::Membrane { context, source }
}

/// Resolution of the physical model's tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Grid {
    /// The membrane library's default grid (41 x 41 contact nodes, 260 free-inflation nodes);
    /// interpolation error <= 1e-4 against direct solves. Seconds to generate in a release build.
    Full,
    /// A coarse grid (9 x 11 contact nodes, 40 free-inflation nodes) for quick looks and tests
    /// in debug builds; curves are visibly less smooth.
    Coarse,
}

impl Grid {
    /// The table specification of this grid.
    pub fn spec(self) -> TableSpec {
        match self {
            Grid::Full => TableSpec::default(),
            // D/R 0.05-0.8 covers 5-15 mm gaps for R = 25-60 mm.
            Grid::Coarse => TableSpec {
                depth_min: 0.05,
                depth_max: 0.8,
                ..TableSpec::coarse()
            },
        }
    }
}

/// The physical model's tables for both contact models.
#[derive(Debug, Clone)]
pub struct Tables {
    /// No-slip contact (the thesis' design and fitted model, Section 5-4-2).
    pub no_slip: Arc<MechanicsTables>,
    /// Frictionless contact (only Fig. 5-9 uses it).
    pub frictionless: Option<Arc<MechanicsTables>>,
}

impl Tables {
    /// Generate the no-slip tables and, if `frictionless`, the frictionless ones.
    pub fn generate(grid: Grid, frictionless: bool) -> Result<Self, ActuatorError> {
        let spec = grid.spec();
        let gen = |c: Contact| {
            MechanicsTables::generate(c, &spec)
                .map(Arc::new)
                .map_err(membrane_err(format!("generating the {c:?} tables")))
        };
        Ok(Self {
            no_slip: gen(Contact::NoSlip)?,
            frictionless: if frictionless {
                Some(gen(Contact::Frictionless)?)
            } else {
                None
            },
        })
    }
}
