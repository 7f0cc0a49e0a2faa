//! Runs any FMI 2.0 Co-Simulation FMU with fixed communication steps and prints its Real
//! outputs as CSV: the smallest complete use of `fmi-import`.
//!
//! ```text
//! cargo run --release -p fmi-import --example run_fmu -- lag.fmu --stop 1 --step 0.1 --set u=0.5
//! ```
//! `--set name=value` sets a Real, Integer, Boolean (`true`/`false`) or String variable
//! before initialisation. Errors are one line on stderr and exit status 1.

use std::process::ExitCode;

use fmi_import::{BaseType, Fmu, InstanceOptions};
use modeldesc::Causality;

struct Args {
    fmu: String,
    stop: f64,
    step: f64,
    set: Vec<(String, String)>,
}

fn parse(mut args: impl Iterator<Item = String>) -> Result<Args, String> {
    const USAGE: &str = "usage: run_fmu FMU [--stop T] [--step H] [--set name=value]...";
    let mut a = Args {
        fmu: String::new(),
        stop: 1.0,
        step: 0.1,
        set: Vec::new(),
    };
    while let Some(arg) = args.next() {
        let mut value = |what: &str| args.next().ok_or(format!("{what} needs a value; {USAGE}"));
        match arg.as_str() {
            "--stop" => {
                a.stop = value("--stop")?
                    .parse()
                    .map_err(|e| format!("--stop: {e}"))?
            }
            "--step" => {
                a.step = value("--step")?
                    .parse()
                    .map_err(|e| format!("--step: {e}"))?
            }
            "--set" => {
                let s = value("--set")?;
                let (n, v) = s
                    .split_once('=')
                    .ok_or(format!("--set {s}: not name=value"))?;
                a.set.push((n.to_string(), v.to_string()));
            }
            "-h" | "--help" => return Err(USAGE.to_string()),
            _ if a.fmu.is_empty() && !arg.starts_with('-') => a.fmu = arg,
            _ => return Err(format!("unexpected argument `{arg}`; {USAGE}")),
        }
    }
    if a.fmu.is_empty() {
        return Err(USAGE.to_string());
    }
    if !(a.step > 0.0 && a.stop >= 0.0) {
        return Err("--step must be > 0 and --stop >= 0".to_string());
    }
    Ok(a)
}

fn run(a: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let fmu = Fmu::load(&a.fmu)?;
    let mut instance = fmu.instantiate("run_fmu", InstanceOptions::default())?;
    instance.setup_experiment(None, 0.0, Some(a.stop))?;
    for (name, value) in &a.set {
        let var = fmu
            .variable(name)
            .ok_or(format!("{}: no variable `{name}`", a.fmu))?;
        match BaseType::of(var) {
            BaseType::Real => instance.set_real(name, value.parse()?)?,
            BaseType::Integer | BaseType::Enumeration => {
                instance.set_integer(name, value.parse()?)?
            }
            BaseType::Boolean => instance.set_boolean(name, value.parse()?)?,
            BaseType::String => instance.set_string(name, value)?,
        }
    }
    instance.enter_initialization_mode()?;
    instance.exit_initialization_mode()?;

    let md = fmu.model_description();
    let outputs: Vec<&str> = md
        .model_variables
        .iter()
        .filter(|v| v.causality == Causality::Output && BaseType::of(v) == BaseType::Real)
        .map(|v| v.name.as_str())
        .collect();
    println!("time,{}", outputs.join(","));
    let steps = (a.stop / a.step).round() as u64;
    for k in 0..=steps {
        let t = k as f64 * a.step;
        let values: Vec<String> = outputs
            .iter()
            .map(|n| instance.get_real(n).map(|v| v.to_string()))
            .collect::<Result<_, _>>()?;
        println!("{t},{}", values.join(","));
        if k < steps {
            instance.do_step(t, a.step)?;
        }
    }
    instance.terminate()?;
    Ok(())
}

fn main() -> ExitCode {
    let result = parse(std::env::args().skip(1))
        .map_err(Into::into)
        .and_then(|a| run(&a));
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
