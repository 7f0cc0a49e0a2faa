//! `cradle merge`: check that the shards of a run belong together and write the results
//! from their record files read side by side, through the same code as `cradle run`.

use super::*;

/// What `cradle merge` does, as options.
#[derive(Debug, Clone)]
pub struct MergeOptions {
    /// The output folders of the shards' `cradle run --shard K/N`.
    pub shards: Vec<PathBuf>,
    pub out: PathBuf,
    /// Draw each scenario's figures with this.
    pub plots: Option<DrawPlots>,
}

/// One shard of one scenario: its folder, manifest and the reference poses of its records.
struct ShardPart {
    folder: PathBuf,
    manifest: serde_json::Value,
    reference: Option<crate::algorithm::RunReference>,
}

impl ShardPart {
    fn records_path(&self) -> PathBuf {
        self.folder.join(crate::shard::RECORDS)
    }

    /// Its record file, opened for reading a trial at a time (its first line read).
    fn records(
        &self,
    ) -> Result<crate::shard::RecordsReader<std::io::BufReader<fs::File>>, RunError> {
        let path = self.records_path();
        let file = fs::File::open(&path)
            .map_err(|e| RunError::Merge(format!("{}: {e}", path.display())))?;
        crate::shard::RecordsReader::new(std::io::BufReader::with_capacity(1 << 16, file), &path)
            .map_err(|e| RunError::Merge(e.to_string()))
    }
}

/// Joins the shards of `cradle run --shard K/N` ([`crate::shard`]): checks that they belong
/// together and writes each scenario's results as one unsharded run would have (the same
/// trials.csv, summary.csv, fixation.csv, estimates.csv and plots, byte for byte); run.json
/// lists the shards in `merged_from`. The shards' record files are read side by side, a trial
/// at a time, so memory stays flat in the number of trials. Nothing is written if any check
/// fails.
pub fn merge(opts: &MergeOptions) -> Result<(Vec<ScenarioResult>, String), RunError> {
    let bad = |m: String| RunError::Merge(m);
    if opts.shards.is_empty() {
        return Err(bad("no shard folders given".into()));
    }
    let names_of = shard_scenarios(opts)?;
    // Every scenario checked before anything is written.
    let mut merged = Vec::new();
    for name in &names_of[0] {
        let parts = read_parts(opts, name)?;
        merged.push(merge_scenario(name, parts)?);
    }
    // In the order of the scenario table.
    merged.sort_by_key(|m| (m.scenario.origin.line, m.scenario.name.clone()));
    let mut staging = Staging::new(&opts.out, None).map_err(io(&opts.out))?;
    let mut staged = Vec::new();
    let mut table = String::new();
    for m in merged {
        let dir = staging.folder(&m.scenario.name).map_err(io(&opts.out))?;
        let s = &m.scenario;
        let mut w =
            stream::ScenarioWriter::new(&dir, s, &m.header, m.n_forces, &m.estimate_names, false)
                .map_err(io(&dir))?;
        interleave(&m, &mut w, &dir)?;
        let written = w.finish(m.json, opts.plots)?;
        table.push_str(&scenario_table(s, &written.summary, &written.tally));
        staged.push(ScenarioResult {
            scenario: m.scenario,
            trials: Vec::new(),
            extras: Vec::new(),
            tally: written.tally,
            estimate_names: m.estimate_names,
            skipped: m.skipped,
            summary: written.summary,
            folder: PathBuf::new(),
        });
    }
    let results = commit(staging, staged).map_err(io(&opts.out))?;
    Ok((results, table))
}

/// The scenarios of the shard folders: each folder's subfolders with a shard manifest, the
/// same in every folder.
fn shard_scenarios(opts: &MergeOptions) -> Result<Vec<Vec<String>>, RunError> {
    use crate::shard::MANIFEST;
    let bad = |m: String| RunError::Merge(m);
    let mut names_of = Vec::new();
    for f in &opts.shards {
        let entries = fs::read_dir(f).map_err(|e| bad(format!("{}: {e}", f.display())))?;
        let mut names: Vec<String> = Vec::new();
        for e in entries {
            let e = e.map_err(|e| bad(format!("{}: {e}", f.display())))?;
            // Hidden folders (staging, journals) are never a shard's results.
            let hidden = e.file_name().to_string_lossy().starts_with('.');
            if !hidden && e.path().join(MANIFEST).is_file() {
                names.push(e.file_name().to_string_lossy().into_owned());
            }
        }
        names.sort();
        if names.is_empty() {
            return Err(bad(format!(
                "{}: no shard results in it (no */{MANIFEST}; write them with `cradle run --shard K/N`)",
                f.display()
            )));
        }
        names_of.push(names);
    }
    for (f, names) in opts.shards.iter().zip(&names_of).skip(1) {
        if *names != names_of[0] {
            return Err(bad(format!(
                "{} has the scenarios {} but {} has {}",
                f.display(),
                names.join(", "),
                opts.shards[0].display(),
                names_of[0].join(", ")
            )));
        }
    }
    Ok(names_of)
}

/// The parts of scenario `name`, one per shard folder: its manifest and reference poses.
fn read_parts(opts: &MergeOptions, name: &str) -> Result<Vec<ShardPart>, RunError> {
    use crate::shard::MANIFEST;
    let bad = |m: String| RunError::Merge(m);
    let mut parts = Vec::new();
    for f in &opts.shards {
        let folder = f.join(name);
        let p = folder.join(MANIFEST);
        let text = fs::read_to_string(&p).map_err(|e| bad(format!("{}: {e}", p.display())))?;
        let manifest: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| bad(format!("{}: {e}", p.display())))?;
        let mut part = ShardPart {
            folder,
            manifest,
            reference: None,
        };
        part.reference = part.records()?.reference;
        parts.push(part);
    }
    Ok(parts)
}

/// Writes the trials of merged scenario `m` through `w` in trial order, reading the shards'
/// record files side by side; a record file that holds another trial than its share, or too
/// few or too many, is an error.
fn interleave(m: &Merged, w: &mut stream::ScenarioWriter<'_>, dir: &Path) -> Result<(), RunError> {
    let s = &m.scenario;
    let fail = |message: String| RunError::Merge(format!("scenario `{}`: {message}", s.name));
    // Trial t is in shard t mod N + 1 (crate::shard), the parts are in shard order.
    let count = m.parts.len() as u32;
    let mut readers = m
        .parts
        .iter()
        .map(ShardPart::records)
        .collect::<Result<Vec<_>, _>>()?;
    for t in 0..s.trials {
        let k = (t % count) as usize;
        let shard = crate::shard::Shard {
            index: k as u32 + 1,
            count,
        };
        let path = m.parts[k].records_path();
        match readers[k]
            .next_trial()
            .map_err(|e| RunError::Merge(e.to_string()))?
        {
            Some((r, e)) if r.trial == t => w.push(&r, &e).map_err(io(dir))?,
            Some((r, _)) => {
                return Err(fail(format!(
                    "{} holds trial {} where shard {shard} of {} trials has trial {t}",
                    path.display(),
                    r.trial,
                    s.trials
                )))
            }
            None => {
                return Err(fail(format!(
                    "{} ends before trial {t}, which shard {shard} of {} trials has",
                    path.display(),
                    s.trials
                )))
            }
        }
    }
    for (k, r) in readers.iter_mut().enumerate() {
        if let Some((extra, _)) = r.next_trial().map_err(|e| RunError::Merge(e.to_string()))? {
            return Err(fail(format!(
                "{} holds trial {} beyond the share of shard {}/{count} of {} trials",
                m.parts[k].records_path().display(),
                extra.trial,
                k + 1,
                s.trials
            )));
        }
    }
    Ok(())
}

/// A scenario to merge from its shards, checked: the scenario, the CSV header, the number of
/// forces, the estimates' names, the bindings skipped, run.json without the trials' part,
/// and the shards in shard order.
struct Merged {
    scenario: Scenario,
    header: String,
    n_forces: usize,
    estimate_names: Vec<String>,
    skipped: Vec<(String, String)>,
    json: serde_json::Value,
    parts: Vec<ShardPart>,
}

/// Commits the staged folders and gives each result its folder.
pub(super) fn commit(
    staging: Staging,
    mut staged: Vec<ScenarioResult>,
) -> std::io::Result<Vec<ScenarioResult>> {
    let folders = staging.commit()?;
    for (r, folder) in staged.iter_mut().zip(folders) {
        r.folder = folder;
    }
    Ok(staged)
}

/// Checks that the shards of scenario `name` belong together: every shard once, the same
/// scenario row, system, FMUs (SHA-256), settings and reference poses. (That each holds its
/// share of the trials, in order, is checked as they are read.)
fn merge_scenario(name: &str, mut parts: Vec<ShardPart>) -> Result<Merged, RunError> {
    check_every_shard_once(name, &parts)?;
    check_same_run(name, &parts)?;
    let m0 = &parts[0].manifest;
    let s = scenario_row(name, m0)?;
    let mut json = m0["run"].clone();
    let reference = parts.iter().find_map(|p| p.reference);
    json["reference_poses"] = reference_json(reference.as_ref());
    json["threads"] = serde_json::Value::Null;
    json["workers"] = serde_json::Value::Null;
    json["merged_from"] = parts
        .iter()
        .map(|p| {
            serde_json::json!({
                "folder": p.folder.display().to_string(),
                "shard": p.manifest["shard"],
                "threads": p.manifest["run"]["threads"],
                "workers": p.manifest["run"]["workers"],
            })
        })
        .collect::<Vec<_>>()
        .into();
    let header = m0["header"].as_str().unwrap_or("").to_string();
    let n_forces = m0["n_forces"].as_u64().unwrap_or(0) as usize;
    let estimate_names: Vec<String> = m0["estimate_names"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|v| v.as_str().map(str::to_string))
                .collect()
        })
        .unwrap_or_default();
    let skipped: Vec<(String, String)> = m0["run"]["optional_bindings_skipped"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|v| v.as_str())
                .filter_map(|v| v.split_once('.'))
                .map(|(c, v)| (c.to_string(), v.to_string()))
                .collect()
        })
        .unwrap_or_default();
    parts.sort_by_key(|p| p.manifest["index"].as_u64());
    Ok(Merged {
        scenario: s,
        header,
        n_forces,
        estimate_names,
        skipped,
        json,
        parts,
    })
}

/// Every shard once: each part's index and count valid and every index of the count present.
fn check_every_shard_once(name: &str, parts: &[ShardPart]) -> Result<(), RunError> {
    let bad = |m: String| RunError::Merge(format!("scenario `{name}`: {m}"));
    let first = &parts[0];
    let m0 = &first.manifest;
    let count = m0["count"].as_u64().unwrap_or(0);
    let mut seen: Vec<Option<&Path>> = vec![None; count as usize];
    for p in parts {
        let (k, n) = (p.manifest["index"].as_u64(), p.manifest["count"].as_u64());
        let (Some(k), Some(n)) = (k, n) else {
            return Err(bad(format!(
                "{}: no shard index in {}",
                p.folder.display(),
                crate::shard::MANIFEST
            )));
        };
        if k == 0 || k > n {
            return Err(bad(format!(
                "{}: shard {k}/{n} in {} is not a shard (1 <= K <= N)",
                p.folder.display(),
                crate::shard::MANIFEST
            )));
        }
        if n != count {
            return Err(bad(format!(
                "{} is a shard of {n} but {} of {count}",
                p.folder.display(),
                first.folder.display()
            )));
        }
        let slot = &mut seen[(k - 1) as usize];
        if let Some(other) = slot {
            return Err(bad(format!(
                "{} and {} are both shard {k}/{n}",
                other.display(),
                p.folder.display()
            )));
        }
        *slot = Some(&p.folder);
    }
    let missing: Vec<String> = (1..=count)
        .filter(|k| seen[(*k - 1) as usize].is_none())
        .map(|k| format!("{k}/{count}"))
        .collect();
    if !missing.is_empty() {
        return Err(bad(format!("shard {} missing", missing.join(", "))));
    }
    Ok(())
}

/// The same scenario, system, FMUs and settings in every shard.
fn check_same_run(name: &str, parts: &[ShardPart]) -> Result<(), RunError> {
    let bad = |m: String| RunError::Merge(format!("scenario `{name}`: {m}"));
    let first = &parts[0];
    let m0 = &first.manifest;
    let fmus = |m: &serde_json::Value| -> Vec<(String, String)> {
        m["run"]["fmus"]
            .as_array()
            .map(|a| {
                a.iter()
                    .map(|f| {
                        (
                            f["component"].as_str().unwrap_or("").to_string(),
                            f["sha256"].as_str().unwrap_or("").to_string(),
                        )
                    })
                    .collect()
            })
            .unwrap_or_default()
    };
    for p in &parts[1..] {
        let m = &p.manifest;
        let differs = |what: &str| {
            bad(format!(
                "{} and {} differ in {what}",
                first.folder.display(),
                p.folder.display()
            ))
        };
        for key in [
            "scenario_columns",
            "trials_total",
            "n_forces",
            "estimate_names",
        ] {
            if m[key] != m0[key] {
                return Err(differs(key));
            }
        }
        for key in [
            "version",
            "step_size_s",
            "loop_tolerance_m",
            "loop_max_iterations",
            "optional_bindings_skipped",
        ] {
            if m["run"][key] != m0["run"][key] {
                return Err(differs(key));
            }
        }
        let (a, b) = (fmus(m0), fmus(m));
        if a != b {
            let which = a
                .iter()
                .zip(&b)
                .find(|(x, y)| x != y)
                .map_or("the list of FMUs".to_string(), |(x, _)| {
                    format!("the FMU of component `{}` (SHA-256)", x.0)
                });
            return Err(differs(&which));
        }
        if let (Some(x), Some(y)) = (&first.reference, &p.reference) {
            if format!("{x:?}") != format!("{y:?}") {
                return Err(differs("the reference poses"));
            }
        }
    }
    Ok(())
}

/// The scenario of a shard manifest `m0`, parsed from its row as the table had it, with the
/// whole run's trial count and the table line.
fn scenario_row(name: &str, m0: &serde_json::Value) -> Result<crate::scenario::Scenario, RunError> {
    let bad = |m: String| RunError::Merge(format!("scenario `{name}`: {m}"));
    let total = m0["trials_total"].as_u64().unwrap_or(0) as u32;
    let columns: Vec<(String, String)> = m0["scenario_columns"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|kv| {
                    (
                        kv[0].as_str().unwrap_or("").to_string(),
                        kv[1].as_str().unwrap_or("").to_string(),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    let mut csv_text = Vec::new();
    {
        let mut w = csv::Writer::from_writer(&mut csv_text);
        w.write_record(columns.iter().map(|(k, _)| k))
            .and_then(|_| w.write_record(columns.iter().map(|(_, v)| v)))
            .map_err(|e| bad(e.to_string()))?;
        w.flush().map_err(|e| bad(e.to_string()))?;
    }
    let file = PathBuf::from(m0["run"]["scenario_file"].as_str().unwrap_or(name));
    let mut s = crate::scenario::parse(&String::from_utf8_lossy(&csv_text), &file)
        .map_err(|e| bad(format!("its scenario row: {e}")))?
        .pop()
        .ok_or_else(|| bad("its scenario row is empty".into()))?;
    s.trials = total;
    s.origin.line = m0["run"]["scenario_line"].as_u64().unwrap_or(0);
    Ok(s)
}
