//! The `cradle actuator` subcommands and their run.

use std::path::PathBuf;
use std::time::Instant;

use super::plot::{mm, plots, PlotOptions};
use super::tables::{format_table_5_4, format_table_5_7, optimise, table_5_4};
use super::{ActuatorError, Grid, Tables};

/// `cradle actuator ...` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum ActuatorCommand {
    /// Write the figures of thesis Chapter 5 as PNGs: Fig. 5-9 (pressure vs input, free and
    /// constrained inflation), Fig. 5-7 (stiffness at the nominal preload vs gap) and Fig. 5-14
    /// (contact distance estimated from input and pressure).
    #[command(after_help = "Example:\n  cradle actuator plots --out docs/figures")]
    Plots {
        /// Output directory (created if missing).
        #[arg(long, default_value = "docs/figures")]
        out: PathBuf,
        /// Resolution of the physical model's tables.
        #[arg(long, value_enum, default_value_t = Grid::Full)]
        grid: Grid,
        /// Inputs u per curve (Figs. 5-9, 5-14).
        #[arg(long, default_value_t = 101)]
        n_u: usize,
        /// Gaps per stiffness curve over 5-15 mm (Fig. 5-7).
        #[arg(long, default_value_t = 41)]
        n_gap: usize,
    },
    /// Print Table 5-4 (minimum stiffness per loading mode, Section 5-4-2) beside the thesis'
    /// values, with the difference.
    #[command(after_help = "Example:\n  cradle actuator stiffness")]
    Stiffness,
    /// Run the parameter optimisation of Section 5-6 (Eq. 5-32) on the no-slip physical model
    /// and print the optimum beside Table 5-7. Progress goes to stderr.
    #[command(
        after_help = "Example:\n  cradle actuator optimise\n  cradle actuator optimise --h0 0.23,0.25"
    )]
    Optimise {
        /// Membrane thicknesses to scan [mm], comma-separated (default: 0.17 to 0.33 in 0.01
        /// steps, then 0.001 steps around the best; the printed bound shows that the scan covers
        /// every h0 that could do better).
        #[arg(long, value_delimiter = ',')]
        h0: Option<Vec<f64>>,
        /// Resolution of the physical model's tables.
        #[arg(long, value_enum, default_value_t = Grid::Full)]
        grid: Grid,
        /// Tube volume V_tube of both actuators [mL]. Table 5-7's caption lost its value; the
        /// default is the initial value of Table 5-8, 12.6 mL.
        #[arg(long, default_value_t = membrane::params::TABLE_5_7_TUBE_VOLUME * 1e6)]
        tube_ml: f64,
    },
}

/// Run one `cradle actuator` subcommand, printing results to stdout and progress to stderr.
pub fn run(cmd: &ActuatorCommand) -> Result<(), ActuatorError> {
    let mut log = |s: &str| eprintln!("{s}");
    match cmd {
        ActuatorCommand::Plots {
            out,
            grid,
            n_u,
            n_gap,
        } => {
            let opts = PlotOptions {
                out: out.clone(),
                grid: *grid,
                n_u: *n_u,
                n_gap: *n_gap,
            };
            for p in plots(&opts, &mut log)? {
                println!("{}", p.display());
            }
        }
        ActuatorCommand::Stiffness => print!("{}", format_table_5_4(&table_5_4())),
        ActuatorCommand::Optimise { h0, grid, tube_ml } => {
            if !(tube_ml.is_finite() && *tube_ml >= 0.0) {
                return Err(ActuatorError::Usage(format!(
                    "--tube-ml {tube_ml} must be a volume >= 0 mL"
                )));
            }
            let tube = tube_ml * 1e-6;
            let hs: Vec<f64> = match h0 {
                Some(v) if !v.is_empty() => v.iter().map(|h| h * 1e-3).collect(),
                Some(_) => return Err(ActuatorError::Usage("--h0 needs a value".into())),
                None => (0..=16).map(|i| 0.17e-3 + 0.01e-3 * i as f64).collect(),
            };
            if let Some(h) = hs.iter().find(|h| !(0.1e-3..=5e-3).contains(*h)) {
                return Err(ActuatorError::Usage(format!(
                    "--h0 {} mm is outside the Table 5-7 bounds 0.1-5 mm",
                    mm(*h)
                )));
            }
            let t = Instant::now();
            log(&format!(
                "generating the no-slip tables ({grid:?} grid) ..."
            ));
            let tables = Tables::generate(*grid, false)?;
            log(&format!(
                "tables ready ({:.1} s)",
                t.elapsed().as_secs_f64()
            ));
            let mut o = optimise(&tables, &hs, tube, &mut log)?;
            if h0.is_none() {
                // Refine: 0.001 mm steps within one coarse step of the best thickness.
                let fine: Vec<f64> = (-9..=9)
                    .map(|i| o.thickness + 1e-6 * i as f64)
                    .filter(|h| *h != o.thickness)
                    .collect();
                log("refining around the best thickness ...");
                let f = optimise(&tables, &fine, tube, &mut log)?;
                let mut scan = std::mem::take(&mut o.scan);
                scan.extend(f.scan.iter().copied());
                if f.objective < o.objective {
                    o = f;
                }
                o.scan = scan;
            }
            println!("V_tube {:.2} mL (both actuators)", tube_ml);
            print!("{}", format_table_5_7(&o));
        }
    }
    Ok(())
}
