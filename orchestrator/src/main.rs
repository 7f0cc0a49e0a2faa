//! The `cradle` command line: inspect and simulate FMI 2.0 Co-Simulation FMUs.
//!
//! Errors are printed as one line (`error: <context>: <cause>: ...`) and exit with status 1.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};

use cradle::csvio;
use cradle::import::{ExtractLimits, Extracted, Fmu, InstanceOptions};
use cradle::simulate::{simulate, SimulationOptions};

/// cradle: FMI 2.0 Co-Simulation tools for the adaptive head-and-neck immobilisation device.
#[derive(Parser)]
#[command(
    name = "cradle",
    version,
    after_help = "Examples:\n  cradle inspect target/fmus/couch.fmu\n  cradle simulate lag.fmu --input in.csv --stop-time 2 --step 0.01 --output out.csv"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print an FMU's model information and its variables (like `fmpy info`).
    #[command(after_help = "Example:\n  cradle inspect target/fmus/couch.fmu")]
    Inspect {
        /// The .fmu file.
        fmu: PathBuf,
    },
    /// Simulate one Co-Simulation FMU with FMPy's input-CSV and recording semantics.
    ///
    /// Inputs are read from a CSV file whose first column is time; continuous Real inputs are
    /// interpolated linearly, discrete ones (Integer, Boolean, discrete Real) are held; a
    /// repeated time is a discontinuity. The communication points are start + n*step. The
    /// result has one row at the start time after initialization, then one after each step,
    /// and holds all outputs unless --record says otherwise.
    #[command(
        after_help = "Example:\n  cradle simulate lag.fmu --input in.csv --stop-time 2 --step 0.01 --output out.csv --param tau=0.5"
    )]
    Simulate {
        /// The .fmu file.
        fmu: PathBuf,
        /// Input CSV (first column time, then one column per input or tunable parameter).
        #[arg(long)]
        input: Option<PathBuf>,
        /// Start time [s] (default: the FMU's DefaultExperiment, else 0).
        #[arg(long)]
        start_time: Option<f64>,
        /// Stop time [s] (default: the FMU's DefaultExperiment, else start + 1).
        #[arg(long)]
        stop_time: Option<f64>,
        /// Communication step size [s] (FMPy's --output-interval; default as FMPy chooses).
        #[arg(long)]
        step: Option<f64>,
        /// Relative tolerance passed to fmi2SetupExperiment.
        #[arg(long)]
        relative_tolerance: Option<f64>,
        /// Result CSV (written only if the whole simulation succeeds).
        #[arg(long)]
        output: PathBuf,
        /// Start value NAME=VALUE (repeatable); a Real may carry its unit or a display unit,
        /// e.g. --param "x0=40 mm".
        #[arg(long = "param", value_name = "NAME=VALUE")]
        params: Vec<String>,
        /// Variables to record, comma-separated (default: all outputs).
        #[arg(long, value_delimiter = ',')]
        record: Option<Vec<String>>,
        /// Ask the FMU to log (loggingOn) and print its messages to stderr.
        #[arg(long)]
        verbose: bool,
    },
}

fn inspect(path: &Path) -> Result<()> {
    let ex = Extracted::open(path, ExtractLimits::default())
        .with_context(|| format!("cannot inspect FMU '{}'", path.display()))?;
    print!(
        "{}",
        cradle::inspect::fmu_info(&ex.model_description, &ex.platforms())
    );
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn run_simulate(
    path: &Path,
    input: Option<&Path>,
    start_time: Option<f64>,
    stop_time: Option<f64>,
    step: Option<f64>,
    relative_tolerance: Option<f64>,
    output: &Path,
    params: &[String],
    record: Option<Vec<String>>,
    verbose: bool,
) -> Result<()> {
    let mut start_values = Vec::new();
    for p in params {
        let Some((name, value)) = p.split_once('=') else {
            bail!("--param '{p}' is not of the form NAME=VALUE");
        };
        start_values.push((name.trim().to_string(), value.to_string()));
    }
    if let (Some(a), Some(b)) = (start_time, stop_time) {
        if b < a {
            bail!("--stop-time {b} is before --start-time {a}");
        }
    }
    let signals = match input {
        Some(p) => Some(csvio::read_signals(p).context("bad input file")?),
        None => None,
    };
    let fmu = Fmu::load(path).with_context(|| format!("cannot load FMU '{}'", path.display()))?;
    let options = SimulationOptions {
        start_time,
        stop_time,
        output_interval: step,
        relative_tolerance,
        start_values,
        input: signals,
        output: record,
        instance: InstanceOptions {
            logging_on: verbose,
            verbose,
            sink: None,
        },
    };
    let result = simulate(&fmu, &options)
        .with_context(|| format!("simulation of '{}' failed", path.display()))?;
    csvio::write_result_file(output, &result)
        .with_context(|| format!("cannot write '{}'", output.display()))?;
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome = match &cli.command {
        Command::Inspect { fmu } => inspect(fmu),
        Command::Simulate {
            fmu,
            input,
            start_time,
            stop_time,
            step,
            relative_tolerance,
            output,
            params,
            record,
            verbose,
        } => run_simulate(
            fmu,
            input.as_deref(),
            *start_time,
            *stop_time,
            *step,
            *relative_tolerance,
            output,
            params,
            record.clone(),
            *verbose,
        ),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the context chain joined by ": ", newlines in causes flattened.
            let line = format!("{e:#}").replace('\n', " ");
            eprintln!("error: {line}");
            ExitCode::FAILURE
        }
    }
}
