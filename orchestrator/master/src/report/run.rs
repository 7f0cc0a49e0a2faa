//! `cradle run` and `cradle run --check`: select the scenarios, load each system once, run
//! the trials (in process or in worker processes that journal each trial), and write each
//! scenario's result files from its journal, a trial at a time.

use super::*;

/// The scenarios a run selects, each system they need (one per couch variant) loaded and
/// planned, and every scenario's bindings checked: everything that can fail before a trial
/// runs, so bad input fails at once.
type Loaded = (
    Vec<Scenario>,
    Vec<(
        crate::scenario::CouchVariant,
        SystemModel,
        crate::algorithm::Plan,
    )>,
);

/// The scenarios a run selects (`--only`, in the order of the table) with `--trials` applied.
fn select_scenarios(opts: &RunOptions) -> Result<Vec<Scenario>, RunError> {
    let mut scenarios = load_only(&opts.scenarios, &opts.only)?;
    if let Some(n) = opts.trials {
        for s in &mut scenarios {
            s.trials = n;
        }
    }
    if let Some(read) = opts.read_surface {
        crate::scenario::check_surfaces(&mut scenarios, read)?;
    }
    Ok(scenarios)
}

fn load_run(opts: &RunOptions) -> Result<Loaded, RunError> {
    use crate::algorithm::Plan;
    use crate::scenario::CouchVariant;
    let scenarios = select_scenarios(opts)?;
    let load_err = |source| RunError::Load {
        system: opts.system.clone(),
        source: Box::new(source),
    };
    let mut systems: Vec<(CouchVariant, SystemModel, Plan)> = Vec::new();
    for s in &scenarios {
        if !systems.iter().any(|(v, _, _)| *v == s.couch) {
            let sources = match &s.couch {
                CouchVariant::Default => vec![],
                CouchVariant::Fmu(p) => vec![(crate::algorithm::COUCH.to_string(), p.clone())],
            };
            let mut model =
                SystemModel::load_with(&opts.system, &sources, &opts.load).map_err(load_err)?;
            let plan = Plan::new(&mut model, opts.loop_settings).map_err(load_err)?;
            systems.push((s.couch.clone(), model, plan));
        }
        let (_, model, plan) = systems
            .iter_mut()
            .find(|(v, _, _)| *v == s.couch)
            .expect("loaded");
        plan.check_bindings(model, s).map_err(load_err)?;
    }
    Ok((scenarios, systems))
}

/// `cradle run --isolate`'s supervisor, after the worker process of `opts.shard` (journals in
/// `opts.journal`) died or was killed: records the trial it was running as failed with `cause`
/// in its journal, so that the next worker of the shard goes on after it, and returns the
/// scenario and trial. A worker runs on one thread, its scenarios in the order of the table and
/// each one's trials in order, appending every finished trial to the journal; the trial it was
/// running is the first one of its share that the journal lacks. `None`: the journal has every
/// trial of the share (the worker died after its last trial). A chunk the worker left half
/// written is cut off first.
pub fn record_lost_trial(
    opts: &RunOptions,
    cause: &str,
) -> Result<Option<(String, u32)>, RunError> {
    let (Some(shard), Some(dir)) = (opts.shard, opts.journal.as_ref()) else {
        return Ok(None);
    };
    for s in select_scenarios(opts)? {
        let path = crate::shard::journal_file(dir, &s.name);
        let done = if path.exists() {
            complete_journal(&path)?
        } else {
            Default::default()
        };
        let share = shard.trials(s.trials);
        if let Some(&trial) = share.iter().find(|t| !done.contains(**t)) {
            let seed = s.trial_seed(u64::from(trial));
            let offsets = crate::algorithm::draw_body_offsets(seed, &s.body_offset_sd, s.fractions);
            let record = crate::shard::lost_trial(trial, seed, offsets, cause);
            let chunk = crate::shard::journal_chunk(None, &record, &TrialExtras::default());
            fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)
                .and_then(|mut f| f.write_all(chunk.as_bytes()))
                .map_err(io(&path))?;
            return Ok(Some((s.name, trial)));
        }
    }
    Ok(None)
}

/// The index of the journal `path`, after cutting off a chunk that a kill left half-written
/// (its trial runs again), so that appending goes on after the last complete chunk.
fn complete_journal(path: &Path) -> Result<crate::shard::JournalIndex, RunError> {
    let index =
        crate::shard::JournalIndex::scan(path).map_err(|e| RunError::Merge(e.to_string()))?;
    cut_incomplete(path, &index)?;
    Ok(index)
}

/// Cuts off what follows the last complete chunk of the journal `path` (`index` its scan).
fn cut_incomplete(path: &Path, index: &crate::shard::JournalIndex) -> Result<(), RunError> {
    if index.complete_len < index.len {
        fs::OpenOptions::new()
            .write(true)
            .open(path)
            .and_then(|f| f.set_len(index.complete_len))
            .map_err(io(path))?;
    }
    Ok(())
}

/// `cradle check`: what `cradle run` would do with these options, without running a trial.
/// Loads every system the scenarios need (each FMU unpacked, its description read, the wiring
/// checked), checks each scenario's bindings, instantiates every component once (the FMUs'
/// GUID and instantiation checked) and initialises the system for each scenario's first trial
/// as a run does; returns a report: per system its components (FMU, SHA-256, capabilities that
/// change how it is run), per scenario the workers it would use and the optional parameters
/// the FMUs lack.
pub fn check(opts: &RunOptions) -> Result<String, RunError> {
    let (scenarios, mut systems) = load_run(opts)?;
    let mut out = String::new();
    for (variant, model, _) in &systems {
        let _ = writeln!(
            out,
            "system {}{}: {} components, {} connections: wiring OK",
            model.structure.file.display(),
            match variant {
                crate::scenario::CouchVariant::Default => String::new(),
                crate::scenario::CouchVariant::Fmu(p) => format!(" with couch {}", p.display()),
            },
            model.components.len(),
            model.structure.connections.len()
        );
        for c in &model.components {
            let md = c.fmu.model_description();
            let cs = md.co_simulation.as_ref();
            let mut notes = Vec::new();
            if cs.is_some_and(|cs| cs.can_be_instantiated_only_once_per_process) {
                notes.push("canBeInstantiatedOnlyOncePerProcess: one worker per process");
            }
            if cs.is_some_and(|cs| cs.needs_execution_tool) {
                notes.push("needsExecutionTool: its tool must be installed here");
            }
            let _ = writeln!(
                out,
                "  {:<12} {} ({}, sha256 {}){}",
                c.name,
                md.model_name,
                c.path.display(),
                &c.sha256[..12],
                if notes.is_empty() {
                    String::new()
                } else {
                    format!("; {}", notes.join("; "))
                }
            );
        }
    }
    for s in &scenarios {
        let (_, model, plan) = systems
            .iter_mut()
            .find(|(v, _, _)| *v == s.couch)
            .expect("loaded");
        plan.check_bindings(model, s)
            .map_err(|source| RunError::Load {
                system: opts.system.clone(),
                source: Box::new(source),
            })?;
        // Instantiate and initialise as trial 0 of the scenario starts.
        crate::algorithm::check_start(model, plan, s).map_err(|message| RunError::Check {
            scenario: s.name.clone(),
            message,
        })?;
        let workers = model.workers(opts.threads, s.trials as usize);
        let skipped: Vec<String> = plan
            .skipped
            .iter()
            .map(|(c, v)| format!("{c}.{v}"))
            .collect();
        let _ = writeln!(
            out,
            "scenario `{}`: {} trials on {workers} worker{}; bindings OK{}",
            s.name,
            s.trials,
            if workers == 1 { "" } else { "s" },
            if skipped.is_empty() {
                String::new()
            } else {
                format!("; not set (the FMUs lack them): {}", skipped.join(", "))
            }
        );
    }
    Ok(out)
}

/// A scenario's trials in trial order: read back from its journal one at a time (the last
/// complete chunk of each trial), or from the records a run without a journal kept.
struct TrialSource<'a, I> {
    which: &'a [u32],
    at: usize,
    index: Option<(&'a Path, &'a crate::shard::JournalIndex)>,
    file: Option<fs::File>,
    in_memory: I,
}

impl<I: Iterator<Item = (TrialRecord, TrialExtras)>> TrialSource<'_, I> {
    fn next(&mut self) -> Result<Option<(TrialRecord, TrialExtras)>, RunError> {
        let Some((path, index)) = self.index else {
            return Ok(self.in_memory.next());
        };
        let Some(&trial) = self.which.get(self.at) else {
            return Ok(None);
        };
        self.at += 1;
        let record = index
            .read(path, &mut self.file, trial)
            .map_err(|e| RunError::Resume(e.to_string()))?;
        match record {
            Some(r) => Ok(Some(r)),
            None => Err(RunError::Resume(format!(
                "{}: the journal has no record of trial {trial}",
                path.display()
            ))),
        }
    }
}

/// Loads, runs and writes every selected scenario; returns the results (after the folders
/// were committed) and the stdout table. With [`RunOptions::shard`], each scenario's folder
/// gets the shard's files instead ([`crate::shard`]; the results' `summary` is then empty).
pub fn run(opts: &RunOptions) -> Result<(Vec<ScenarioResult>, String), RunError> {
    let load_err = |source| RunError::Load {
        system: opts.system.clone(),
        source: Box::new(source),
    };
    let (scenarios, mut systems) = load_run(opts)?;
    if let Some(path) = &opts.breadcrumb {
        let crumb = std::sync::Arc::new(fmi_import::Breadcrumb::create(path).map_err(io(path))?);
        for (_, model, _) in &mut systems {
            model.breadcrumb = Some(crumb.clone());
        }
    }
    let mut staging = Staging::new(&opts.out, opts.cleanup.clone()).map_err(io(&opts.out))?;
    let mut staged = Vec::new();
    let mut table = String::new();
    for s in scenarios {
        let (_, model, plan) = systems
            .iter_mut()
            .find(|(v, _, _)| *v == s.couch)
            .expect("loaded");
        plan.check_bindings(model, &s).map_err(load_err)?;
        note_workers_and_couch(opts, &s, model, plan);
        let bar = progress_bar(opts, &s);
        let shard_trials = opts.shard.map(|sh| sh.trials(s.trials));
        let all: Vec<u32>;
        let which: &[u32] = match &shard_trials {
            Some(t) => t,
            None => {
                all = (0..s.trials).collect();
                &all
            }
        };
        // A worker's journal: what an earlier worker of this shard finished (or the
        // supervisor recorded as lost) is taken from it, the rest is run and appended.
        let journal_path = opts
            .journal
            .as_ref()
            .map(|d| crate::shard::journal_file(d, &s.name));
        let header = provenance_lines(&s, model);
        let fingerprint = journal_fingerprint(opts, &s, &header);
        // The trials an earlier run (or worker) of this one journaled.
        let prior = prepare_journal(opts, &s, journal_path.as_deref(), &fingerprint, which)?;
        let todo: Vec<u32> = which
            .iter()
            .copied()
            .filter(|t| !prior.contains(*t))
            .collect();
        let done_before = which.len() - todo.len();
        bar.set_length(which.len() as u64);
        bar.inc(done_before as u64);
        let (in_memory, reference) =
            run_journaled(opts, model, plan, &s, &todo, journal_path.as_deref(), &bar)?;
        let (index, reference) = read_back(journal_path.as_deref(), reference)?;
        let in_memory = in_memory.into_iter();
        let estimate_names: Vec<String> = plan.estimates.iter().map(|(n, _)| n.clone()).collect();
        let dir = staging.folder(&s.name).map_err(io(&opts.out))?;
        let n_forces = plan.forces.len();
        let json = run_json(
            &s,
            model,
            plan,
            &opts.loop_settings,
            opts.threads,
            which.len(),
        );
        // The trials in trial order, from the journal or from memory.
        let mut records = TrialSource {
            which,
            at: 0,
            index: journal_path.as_deref().zip(index.as_ref()),
            file: None,
            in_memory,
        };
        let part = ScenarioOutput {
            dir: &dir,
            header: &header,
            n_forces,
            json,
            reference: reference.as_ref(),
        };
        if let Some(shard) = opts.shard {
            let ((trials, extras), tally) =
                write_shard(opts, shard, &s, part, &estimate_names, &mut records)?;
            let _ = writeln!(
                table,
                "{} shard {shard}: {} of {} trials ({} failed); join the shards with `cradle merge`",
                s.name, tally.total, s.trials, tally.failed
            );
            staged.push(ScenarioResult {
                scenario: s,
                trials,
                extras,
                tally,
                estimate_names,
                skipped: plan.skipped.clone(),
                summary: Vec::new(),
                folder: PathBuf::new(),
            });
            continue;
        }
        let written = write_scenario(opts, &s, part, &estimate_names, &mut records)?;
        table.push_str(&scenario_table(&s, &written.summary, &written.tally));
        let (trials, extras) = written.kept.unwrap_or_default();
        staged.push(ScenarioResult {
            scenario: s,
            trials,
            extras,
            tally: written.tally,
            estimate_names,
            skipped: plan.skipped.clone(),
            summary: written.summary,
            folder: PathBuf::new(),
        });
    }
    let results = commit(staging, staged).map_err(io(&opts.out))?;
    remove_journals(opts, &results)?;
    Ok((results, table))
}

/// Tells on stderr when a system runs on fewer workers than asked (an FMU that can be
/// instantiated only once per process) and which optional couch parameters a couch FMU
/// lacks.
fn note_workers_and_couch(opts: &RunOptions, s: &Scenario, model: &SystemModel, plan: &Plan) {
    let workers = model.workers(opts.threads, s.trials as usize);
    let asked = opts.threads.min(s.trials as usize);
    if workers < asked {
        eprintln!(
            "note: scenario `{}`: {} can be instantiated only once per process \
             (canBeInstantiatedOnlyOncePerProcess); running on 1 worker instead of {} \
             (the results do not depend on it)",
            s.name,
            model
                .once_per_process()
                .iter()
                .map(|c| format!("component `{c}`"))
                .collect::<Vec<_>>()
                .join(", "),
            asked
        );
    }
    if let crate::scenario::CouchVariant::Fmu(path) = &s.couch {
        let missing: Vec<&str> = plan
            .skipped
            .iter()
            .filter(|(c, _)| c == crate::algorithm::COUCH)
            .map(|(_, v)| v.as_str())
            .collect();
        if !missing.is_empty() {
            eprintln!(
                "note: scenario `{}`: the couch FMU {} has no {}; not set (optional, see fmus/couch/README.md)",
                s.name,
                path.display(),
                missing
                    .iter()
                    .map(|v| format!("`{v}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
    }
}

/// The progress bar of a scenario's trials (hidden unless `opts.progress`).
fn progress_bar(opts: &RunOptions, s: &Scenario) -> indicatif::ProgressBar {
    let bar = if opts.progress {
        indicatif::ProgressBar::new(u64::from(s.trials))
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix:>24} [{bar:30}] {pos}/{len} trials {elapsed}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    bar.set_prefix(s.name.clone());
    bar
}

/// The fingerprint a scenario's journal starts with: the provenance `header` but its first
/// line (which names the table file and its line: a resume may read the same row from a
/// moved table) and the settings that change the results.
fn journal_fingerprint(opts: &RunOptions, s: &Scenario, header: &str) -> String {
    let provenance: String = header.split_inclusive('\n').skip(1).collect();
    crate::shard::journal_header(
        &provenance,
        &format!(
            "loop_tolerance={} loop_max_iterations={} trials={} shard={}",
            opts.loop_settings.tolerance,
            opts.loop_settings.max_iterations,
            s.trials,
            opts.shard.map_or("-".to_string(), |sh| sh.to_string())
        ),
    )
}

/// Makes the journal `path` ready for the scenario's trials: with `--resume` an existing
/// journal is checked against `fingerprint`, cut after its last complete chunk and its trials
/// returned; without, it is removed. A new journal gets the fingerprint.
fn prepare_journal(
    opts: &RunOptions,
    s: &Scenario,
    journal_path: Option<&Path>,
    fingerprint: &str,
    which: &[u32],
) -> Result<crate::shard::JournalIndex, RunError> {
    let mut prior = crate::shard::JournalIndex::default();
    if let Some(path) = journal_path.filter(|p| p.exists()) {
        if opts.resume {
            // One pass: the fingerprint checked, then the same index taken.
            let index = crate::shard::JournalIndex::scan(path)
                .map_err(|e| RunError::Resume(e.to_string()))?;
            let found = index.fingerprint.as_str();
            // A worker's journal begun by its supervisor (the worker died before it wrote
            // one) has no fingerprint yet.
            if found != fingerprint && !(found.is_empty() && opts.shard.is_some()) {
                let (line, expected) = found
                    .lines()
                    .zip(fingerprint.lines())
                    .enumerate()
                    .find(|(_, (a, b))| a != b)
                    .map_or((found.lines().count() + 1, ""), |(i, (_, b))| (i + 1, b));
                return Err(RunError::Resume(format!(
                    "{}:{line}: the journal is not of this run (expected `{}`); run without \
                     --resume to start scenario `{}` over",
                    path.display(),
                    expected.trim_start_matches("# "),
                    s.name
                )));
            }
            cut_incomplete(path, &index)?;
            prior = index;
            eprintln!(
                "note: scenario `{}`: resuming with {} of {} trials from {}",
                s.name,
                which.iter().filter(|t| prior.contains(**t)).count(),
                which.len(),
                path.display()
            );
        } else {
            let done = crate::shard::JournalIndex::scan(path).map_or(0, |index| index.chunks);
            fs::remove_file(path).map_err(io(path))?;
            eprintln!(
                "note: scenario `{}`: removed the journal of an interrupted run ({done} \
                 trials) and started over; `cradle run --resume` continues one",
                s.name
            );
        }
    }
    if let Some(path) = journal_path {
        if let Some(dir) = path.parent() {
            fs::create_dir_all(dir).map_err(io(dir))?;
        }
        if !path.exists() || fs::metadata(path).map_err(io(path))?.len() == 0 {
            fs::write(path, fingerprint.as_bytes()).map_err(io(path))?;
        }
    }
    Ok(prior)
}

/// Runs trials `todo` of scenario `s`, appending each to the journal `journal_path` as it
/// finishes. With a journal, the records are read back from it in trial order, a trial at a
/// time; without one (`cradle compare`, `cradle check`) they are returned in memory.
fn run_journaled(
    opts: &RunOptions,
    model: &SystemModel,
    plan: &Plan,
    s: &Scenario,
    todo: &[u32],
    journal_path: Option<&Path>,
    bar: &indicatif::ProgressBar,
) -> Result<crate::algorithm::RunWithReference, RunError> {
    let journal = match journal_path {
        Some(path) => Some(std::sync::Mutex::new(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .map_err(io(path))?,
        )),
        None => None,
    };
    let journal_error: std::sync::Mutex<Option<std::io::Error>> = Default::default();
    let (in_memory, reference) = crate::algorithm::run_trials_streaming(
        model,
        plan,
        s,
        todo,
        opts.threads,
        &|(trial, extras), reference| {
            if let Some(file) = &journal {
                use std::io::Write as _;
                let chunk = crate::shard::journal_chunk(reference, trial, extras);
                let mut f = file.lock().unwrap();
                if let Err(e) = f.write_all(chunk.as_bytes()).and_then(|_| f.flush()) {
                    journal_error.lock().unwrap().get_or_insert(e);
                }
            }
            bar.inc(1)
        },
        journal.is_none(),
    )
    .map_err(|source| RunError::Step {
        scenario: s.name.clone(),
        source: Box::new(source),
    })?;
    bar.finish_and_clear();
    drop(journal);
    if let (Some(e), Some(path)) = (journal_error.into_inner().unwrap(), journal_path) {
        return Err(io(path)(e));
    }
    Ok((in_memory, reference))
}

/// What a scenario's result files hold besides its records: the folder, the provenance
/// header, the forces' count, the run's JSON and the reference poses.
struct ScenarioOutput<'a> {
    dir: &'a Path,
    header: &'a str,
    n_forces: usize,
    json: serde_json::Value,
    reference: Option<&'a crate::algorithm::RunReference>,
}

/// Records of a shard's trials kept in memory (with `--keep-records`) and their tally.
type ShardWritten = ((Vec<TrialRecord>, Vec<TrialExtras>), stream::Tally);

/// Writes a shard's `records.txt` from `records` and its `shard.json`, for `cradle merge`.
fn write_shard<I: Iterator<Item = (TrialRecord, TrialExtras)>>(
    opts: &RunOptions,
    shard: crate::shard::Shard,
    s: &Scenario,
    part: ScenarioOutput<'_>,
    estimate_names: &[String],
    records: &mut TrialSource<'_, I>,
) -> Result<ShardWritten, RunError> {
    let (dir, mut json) = (part.dir, part.json);
    let mut w = stream::RecordsWriter::create(&dir.join(crate::shard::RECORDS), part.reference)
        .map_err(io(dir))?;
    let mut kept = (Vec::new(), Vec::new());
    while let Some((t, e)) = records.next()? {
        w.push(&t, &e).map_err(io(dir))?;
        if opts.keep_records {
            kept.0.push(t);
            kept.1.push(e);
        }
    }
    let tally = w.finish().map_err(io(dir))?;
    tally.write_json(&mut json, s);
    let manifest = serde_json::json!({
        "shard": shard.to_string(),
        "index": shard.index,
        "count": shard.count,
        "trials_total": s.trials,
        "scenario_columns": s.raw.iter().map(|(k, v)| [k, v]).collect::<Vec<_>>(),
        "header": part.header,
        "n_forces": part.n_forces,
        "estimate_names": estimate_names,
        "run": json,
    });
    let text = serde_json::to_string_pretty(&manifest).expect("json") + "\n";
    write_file(dir, crate::shard::MANIFEST, text.as_bytes()).map_err(io(dir))?;
    Ok((kept, tally))
}

/// The results are in place: their journals are no longer needed. (A shard process's
/// journals, elsewhere, are its supervisor's to remove after the merge.)
fn remove_journals(opts: &RunOptions, results: &[ScenarioResult]) -> Result<(), RunError> {
    if let Some(dir) = opts
        .journal
        .as_ref()
        .filter(|d| **d == opts.out.join(JOURNAL_DIR))
    {
        for r in results {
            let path = crate::shard::journal_file(dir, &r.scenario.name);
            if path.exists() {
                fs::remove_file(&path).map_err(io(&path))?;
            }
        }
        // Only if it is empty (another scenario's journal may wait for a --resume).
        let _ = fs::remove_dir(dir);
    }
    Ok(())
}

/// The journal's index and the run's reference poses (from the journal when no trial ran
/// here), once every trial is journaled.
fn read_back(
    journal_path: Option<&Path>,
    reference: Option<crate::algorithm::RunReference>,
) -> Result<
    (
        Option<crate::shard::JournalIndex>,
        Option<crate::algorithm::RunReference>,
    ),
    RunError,
> {
    let bad_journal = |e: crate::shard::RecordsError| RunError::Resume(e.to_string());
    Ok(match journal_path {
        Some(path) => {
            let index = crate::shard::JournalIndex::scan(path).map_err(bad_journal)?;
            let reference = match reference {
                Some(r) => Some(r),
                None => index.reference(path).map_err(bad_journal)?,
            };
            (Some(index), reference)
        }
        None => (None, reference),
    })
}

/// Writes a scenario's result files from `records`, in trial order.
fn write_scenario<I: Iterator<Item = (TrialRecord, TrialExtras)>>(
    opts: &RunOptions,
    s: &Scenario,
    part: ScenarioOutput<'_>,
    estimate_names: &[String],
    records: &mut TrialSource<'_, I>,
) -> Result<stream::Written, RunError> {
    let (dir, mut json) = (part.dir, part.json);
    json["reference_poses"] = reference_json(part.reference);
    let mut w = stream::ScenarioWriter::new(
        dir,
        s,
        part.header,
        part.n_forces,
        estimate_names,
        opts.keep_records,
    )
    .map_err(io(dir))?;
    while let Some((t, e)) = records.next()? {
        w.push(&t, &e).map_err(io(dir))?;
    }
    w.finish(json, opts.plots)
}
