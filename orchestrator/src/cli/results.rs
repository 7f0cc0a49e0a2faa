//! The commands that judge and write results: the requirement verdicts and results page of a
//! run, `cradle check`, `cradle merge` and `cradle compare`.

use crate::*;

/// The requirement verdicts of `cradle run` and `cradle merge`.
#[derive(clap::Args, Debug, Clone)]
pub(crate) struct JudgingArgs {
    /// Judge every scenario on this requirements table (columns: id, text, quantity,
    /// statistic, iteration, threshold, source; see scenarios/requirements.csv) and write
    /// <out>/requirements.csv with a verdict line per scenario on stdout. `cradle run`'s
    /// default: requirements.csv beside the scenario table, if there is one.
    #[arg(long, value_name = "FILE")]
    pub(crate) requirements: Option<PathBuf>,
    /// Exit with status 3 (after writing every result) when a scenario fails a requirement.
    #[arg(long)]
    pub(crate) require: bool,
}

/// A requirements table to judge the results on, and whether a miss is an error.
pub(crate) struct Judging {
    pub(crate) table: Option<master::requirements::Requirements>,
    pub(crate) require: bool,
}

impl JudgingArgs {
    /// The table (read and checked now, before anything runs): the one given, else for
    /// `cradle run` requirements.csv beside the scenario table.
    pub(crate) fn load(&self, beside: Option<&Path>) -> Result<Judging> {
        let path = match (&self.requirements, beside) {
            (Some(p), _) => Some(p.clone()),
            (None, Some(table)) => Some(
                table
                    .parent()
                    .unwrap_or(Path::new("."))
                    .join(master::requirements::VERDICTS),
            )
            .filter(|p| p.is_file()),
            (None, None) => None,
        };
        let table = match path {
            Some(p) => Some(master::requirements::Requirements::load(&p)?),
            None => None,
        };
        if self.require && table.is_none() {
            bail!("--require needs a requirements table (--requirements FILE)");
        }
        Ok(Judging {
            table,
            require: self.require,
        })
    }
}

/// After the results are written: the requirement verdicts (<out>/requirements.csv and stdout),
/// the page <out>/index.html, then the exit-status rules: too many failed trials (status 1), a requirement missed with
/// --require (status 3).
pub(crate) fn finish_results(
    results: &[master::report::ScenarioResult],
    out: &Path,
    judging: &Judging,
    max_failed_share: f64,
) -> Result<()> {
    let mut missed = Vec::new();
    let mut judgements = Vec::new();
    if let Some(table) = &judging.table {
        let (lines, failed, all) = master::requirements::write_verdicts(results, table, out)
            .with_context(|| {
                format!(
                    "cannot write {}",
                    out.join(master::requirements::VERDICTS).display()
                )
            })?;
        print!("{lines}");
        println!(
            "wrote {}",
            out.join(master::requirements::VERDICTS).display()
        );
        missed = failed;
        judgements = all;
    }
    // The page to open: every scenario of the run, its verdicts, plots and provenance.
    let command_line = std::env::args()
        .map(|a| {
            if !a.is_empty()
                && a.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c))
            {
                a
            } else {
                format!("'{}'", a.replace('\'', "'\\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ");
    let verdicts = judging.table.as_ref().map(|t| (t, judgements.as_slice()));
    let page = cradle::html::write(results, verdicts, &command_line, out)
        .with_context(|| format!("cannot write {}", out.join("index.html").display()))?;
    println!("wrote {}", page.display());
    master::report::failure_gate(results, max_failed_share).map_err(anyhow::Error::msg)?;
    if judging.require && !missed.is_empty() {
        return Err(master::requirements::RequirementsMissed {
            scenarios: missed,
            file: out.join(master::requirements::VERDICTS),
        }
        .into());
    }
    Ok(())
}

pub(crate) fn run_check(
    scenarios: &Path,
    system: &Path,
    only: &[String],
    threads: Option<usize>,
    cache: &CacheArgs,
) -> Result<()> {
    let threads = match threads {
        Some(0) => bail!("--threads must be at least 1"),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let opts = master::report::RunOptions {
        read_surface: Some(studies::surface::read),
        scenarios: scenarios.to_path_buf(),
        system: system.to_path_buf(),
        only: only.to_vec(),
        trials: None,
        threads,
        out: PathBuf::new(),
        loop_settings: master::algorithm::LoopSettings::default(),
        progress: false,
        plots: None,
        load: cache.load_options(),
        shard: None,
        journal: None,
        resume: false,
        cleanup: None,
        breadcrumb: None,
        keep_records: false,
    };
    // A scenario's own surface first: per actuator whether its axis meets it and where,
    // also when the check then fails on an actuator that misses it.
    let table = load_table(scenarios)?;
    for s in table
        .iter()
        .filter(|s| only.is_empty() || only.contains(&s.name))
    {
        print!(
            "{}",
            studies::surface::report(s).map_err(|e| anyhow::anyhow!(e))?
        );
    }
    print!("{}", master::report::check(&opts)?);
    println!("ok: `cradle run` can start every selected scenario");
    Ok(())
}

/// `cradle ssp export` writes the parameters a row sets as .ssv values, and the surface
/// file's path is a String set by name at initialisation, which it does not write yet: a row
/// with a `surface` is refused rather than exported without it.
pub(crate) fn refuse_surface_in_ssp(scenarios: &Path, only: &[String]) -> Result<()> {
    let table = load_table(scenarios)?;
    if let Some(s) = table
        .iter()
        .find(|s| s.surface.is_some() && (only.is_empty() || only.contains(&s.name)))
    {
        bail!(
            "{}: scenario `{}` has its own `surface`, which `cradle ssp export` does not export yet; export the rows without it",
            scenarios.display(),
            s.name
        );
    }
    Ok(())
}

/// `cradle merge`: Err if nothing was written; Ok with the outcome of the exit-status rules
/// ([`finish_results`]) once the results are in place.
pub(crate) fn run_merge(
    shards: &[PathBuf],
    out: &Path,
    no_plots: bool,
    max_failed_share: f64,
    judging: &Judging,
) -> Result<Result<()>> {
    check_share(max_failed_share)?;
    let opts = master::report::MergeOptions {
        shards: shards.to_vec(),
        out: out.to_path_buf(),
        plots: (!no_plots).then_some(cradle::plots::write_all as master::report::DrawPlots),
    };
    let (results, table) = master::report::merge(&opts)?;
    print!("{table}");
    for r in &results {
        println!("wrote {}", r.folder.display());
    }
    Ok(finish_results(&results, out, judging, max_failed_share))
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn run_compare(
    scenarios: &Path,
    system: &Path,
    trials: Option<u32>,
    threads: Option<usize>,
    out: &Path,
    doc: &Path,
    sensitivity: Option<&Path>,
    cache: &CacheArgs,
) -> Result<()> {
    use std::io::IsTerminal;
    let threads = match threads {
        Some(0) => bail!("--threads must be at least 1"),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let opts = master::report::RunOptions {
        read_surface: Some(studies::surface::read),
        scenarios: scenarios.to_path_buf(),
        system: system.to_path_buf(),
        only: Vec::new(),
        trials,
        threads,
        out: out.to_path_buf(),
        loop_settings: master::algorithm::LoopSettings::default(),
        progress: std::io::stderr().is_terminal(),
        plots: Some(cradle::plots::write_all),
        load: cache.load_options(),
        shard: None,
        journal: None,
        resume: false,
        cleanup: None,
        breadcrumb: None,
        keep_records: true,
    };
    let (results, table) = master::report::run(&opts)?;
    print!("{table}");
    // The contact model's sensitivity, same system and trials.
    let sensitivity_rows = match sensitivity {
        None => None,
        Some(table) => {
            let opts = master::report::RunOptions {
                read_surface: Some(studies::surface::read),
                scenarios: table.to_path_buf(),
                out: out.join("sensitivity"),
                ..opts.clone()
            };
            let (results, printed) = master::report::run(&opts)
                .with_context(|| format!("the sensitivity table {}", table.display()))?;
            print!("{printed}");
            Some(Ok(studies::compare::sensitivity_rows(&results)))
        }
    };
    let header = format!(
        "Generated by `cradle compare` (cradle {}) from {} on {}, {} trial(s) per scenario as in the table{}.",
        master::report::VERSION,
        scenarios.display(),
        system.display(),
        results.first().map_or(0, |r| r.scenario.trials),
        if trials.is_some() { " (overridden by --trials)" } else { "" }
    );
    // Evidence for the cause column: Table 7-4 with the same models solved monolithically,
    // on the membrane tables of the run's Membrane.fmu; Table 7-2's first correction re-run
    // monolithically on the tables of its Membrane.fmu and Controller.fmu.
    let evidence = {
        use studies::compare;
        let moments = compare::fixation_moments(&results);
        let structure = ssp::SystemStructure::load(system).ok();
        let fmu_of = |prefix: &str| {
            structure.as_ref().and_then(|st| {
                st.components
                    .iter()
                    .find(|c| c.name.starts_with(prefix))
                    .map(|c| st.fmu_path(c))
            })
        };
        let membrane_fmu = fmu_of("membrane");
        // Table 7-2's scenarios re-run monolithically (no noise; the first correction).
        let t72: Vec<master::scenario::Scenario> = compare::TABLE_7_2
            .iter()
            .filter_map(|(_, name, _)| results.iter().find(|r| r.scenario.name == *name))
            .map(|r| r.scenario.clone())
            .collect();
        compare::Evidence {
            monolithic_fixation: match (moments.is_empty(), &membrane_fmu) {
                (true, _) => None,
                (false, Some(fmu)) => Some(compare::monolithic_fixation(
                    fmu,
                    &moments,
                    results
                        .iter()
                        .map(|r| &r.scenario)
                        .find(|s| s.fixation.is_some()),
                )),
                (false, None) => Some(Err("the system has no membrane component".into())),
            },
            monolithic_first_correction: match (t72.is_empty(), &membrane_fmu, fmu_of("controller"))
            {
                (true, _, _) => None,
                (false, Some(m), Some(c)) => {
                    Some(compare::monolithic_first_correction(m, &c, &t72))
                }
                _ => Some(Err(
                    "the system has no membrane or controller component".into()
                )),
            },
            sensitivity: sensitivity_rows,
        }
    };
    let md = studies::compare::markdown(&results, &evidence, &header);
    let tmp = doc.with_extension("md.partial");
    if let Some(dir) = doc.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    std::fs::write(&tmp, md).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, doc).with_context(|| format!("cannot write {}", doc.display()))?;
    println!("wrote {}", doc.display());
    Ok(())
}
