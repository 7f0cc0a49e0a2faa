//! How the first correction of a scenario went, in the monolithic re-run of `cradle compare`
//! (`studies::compare::monolithic_first_correction`): how many first corrections the
//! controller's step check shortened, at how many of those its own nominal model has no stable
//! equilibrium at the QP's whole step, and how many were applied whole but ended on a hard limit.
//!
//! ```text
//! cargo run --release -p studies --example first_correction -- [TABLE [ROW ...]]
//! ```
//! (default: `scenarios/thesis.csv`, row `two_roi_fc_ob`; the FMUs of `target/fmus`).

use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let table = args.first().map_or("scenarios/thesis.csv", String::as_str);
    let rows: Vec<&str> = if args.len() > 1 {
        args[1..].iter().map(String::as_str).collect()
    } else {
        vec!["two_roi_fc_ob"]
    };
    let all = master::scenario::load(Path::new(table)).unwrap_or_else(|e| {
        eprintln!("error: {e}");
        std::process::exit(1)
    });
    let chosen: Vec<_> = all
        .into_iter()
        .filter(|s| rows.contains(&s.name.as_str()))
        .collect();
    let fmus = Path::new("target/fmus");
    let out = studies::compare::monolithic_first_correction(
        &fmus.join("Membrane.fmu"),
        &fmus.join("Controller.fmu"),
        &chosen,
    )
    .unwrap_or_else(|e| {
        eprintln!("error: {e}");
        std::process::exit(1)
    });
    println!("| scenario | trials | first corrections shortened | of them unstable at the whole step | whole but on a hard limit | mean step scale when shortened |");
    println!("|---|---|---|---|---|---|");
    for r in out {
        println!(
            "| {} | {} | {} | {} | {} | {:.2} |",
            r.scenario,
            r.trials,
            r.shortened,
            r.unstable_at_whole_step,
            r.limited,
            r.shortened_scale
        );
    }
}
