//! `fmu-pack`: turns a cradle FMU shared library into `<out-dir>/<modelName>.fmu`.
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

/// Package a cradle FMU shared library (built with `fmu_runtime::export_fmu!`) into a
/// reproducible FMI 2.0 Co-Simulation archive.
///
/// The library is loaded to read its modelDescription.xml (`cradle_model_description`) and
/// to write its resources (`cradle_write_resources`); the description is validated before
/// anything is written. The archive holds modelDescription.xml,
/// binaries/linux64/<modelIdentifier>.so, resources/... and documentation/index.html, with
/// sorted entries and fixed timestamps and permissions, so rebuilding from the same library
/// gives the same bytes.
#[derive(Parser, Debug)]
#[command(name = "fmu-pack", version, about, long_about)]
struct Args {
    /// The FMU's shared library, e.g. target/release/libcouch_fmu.so
    #[arg(long, value_name = "PATH")]
    lib: PathBuf,
    /// Folder to write <modelName>.fmu into (created if missing)
    #[arg(long, value_name = "DIR", default_value = "target/fmus")]
    out_dir: PathBuf,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match fmu_pack::pack(&args.lib, &args.out_dir) {
        Ok(p) => {
            println!(
                "wrote {} ({} bytes, {} entries)",
                p.path.display(),
                p.bytes,
                p.entries.len()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("fmu-pack: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
