//! Reads a modelDescription.xml, prints every FMI 2.0 violation and, with `--write`, the
//! description as this crate writes it.
//!
//! ```text
//! cargo run -p modeldesc --example check -- path/to/modelDescription.xml [--write]
//! ```

use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(path) = args.iter().find(|a| !a.starts_with("--")) else {
        eprintln!("usage: check <modelDescription.xml> [--write]");
        return ExitCode::from(2);
    };
    let xml = match std::fs::read_to_string(path) {
        Ok(xml) => xml,
        Err(e) => {
            eprintln!("{path}: {e}");
            return ExitCode::from(2);
        }
    };
    let md = match modeldesc::ModelDescription::from_xml(&xml) {
        Ok(md) => md,
        Err(e) => {
            eprintln!("{path}: {e}");
            return ExitCode::FAILURE;
        }
    };
    if args.iter().any(|a| a == "--write") {
        print!("{}", md.to_xml());
    }
    let violations = modeldesc::validate(&md);
    for v in &violations {
        eprintln!("{path}: {v}");
    }
    eprintln!(
        "{path}: {} variables, {} violations",
        md.model_variables.len(),
        violations.len()
    );
    if violations.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
