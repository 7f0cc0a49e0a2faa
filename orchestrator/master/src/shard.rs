//! Sharded runs: `cradle run --shard K/N` runs every N-th trial of each scenario, starting at
//! trial K-1, and `cradle merge` joins the N shards into the results one `cradle run` writes.
//!
//! A trial's result depends on its index alone (its seed is derived from the scenario seed
//! and the index, Seeds in `scenarios/README.md`; each worker has its own FMU instances), so
//! shards can run in separate processes or on separate machines, e.g. to run an FMU that can
//! be instantiated only once per process on several cores, or a Monte Carlo study over a
//! cluster. Trials are dealt round-robin (trial t to shard `t mod N + 1`), which spreads the
//! scenario's costly and cheap trials alike over the shards.
//!
//! A shard writes, per scenario, `shard.json` (which shard, the scenario row, the provenance
//! and the run's settings) and `records.txt`: every record of its trials in the internal
//! units, each number written with Rust's shortest round-trip formatting, so that parsing
//! gives back the same bits. `cradle merge` checks that the shards belong together (same
//! scenario row, system and FMUs by SHA-256, same settings, every shard once, every trial
//! once) and writes the results from the joined records through the same code as `cradle
//! run`: trials.csv, summary.csv, fixation.csv, estimates.csv and the plots are those of an
//! unsharded run, byte for byte; run.json says which shards it was merged from.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::algorithm::{ReferenceSource, RunReference};
use crate::observer::{
    EstimateRecord, FixationRecord, IterationRecord, RoiRecord, TrialExtras, TrialOutcome,
    TrialRecord,
};
use crate::outcome::Failure;
use crate::scenario::{FixationMoment, Roi};

/// Shard `index` (1-based) of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

impl Shard {
    /// Parses `K/N` (1 <= K <= N).
    pub fn parse(text: &str) -> Result<Shard, String> {
        if text == "slurm" {
            return Shard::from_slurm(|v| std::env::var(v).ok());
        }
        let bad =
            || format!("--shard `{text}`: expected K/N with 1 <= K <= N (e.g. 2/4), or `slurm`");
        let (k, n) = text.split_once('/').ok_or_else(bad)?;
        let index: u32 = k.trim().parse().map_err(|_| bad())?;
        let count: u32 = n.trim().parse().map_err(|_| bad())?;
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// `--shard slurm`: the shard of this Slurm array task, from `env` (the environment):
    /// K = SLURM_ARRAY_TASK_ID - SLURM_ARRAY_TASK_MIN + 1 of N = SLURM_ARRAY_TASK_COUNT; the
    /// array must be contiguous (ids MIN..=MAX, step 1).
    pub fn from_slurm(env: impl Fn(&str) -> Option<String>) -> Result<Shard, String> {
        let get = |name: &str| -> Result<u32, String> {
            let v = env(name).ok_or_else(|| {
                format!(
                    "--shard slurm: {name} is not set (run it as a task of a Slurm array job, \
                     e.g. from `cradle slurm submit`)"
                )
            })?;
            v.trim()
                .parse()
                .map_err(|_| format!("--shard slurm: {name} = `{v}` is not a task number"))
        };
        let (id, min, max, count) = (
            get("SLURM_ARRAY_TASK_ID")?,
            get("SLURM_ARRAY_TASK_MIN")?,
            get("SLURM_ARRAY_TASK_MAX")?,
            get("SLURM_ARRAY_TASK_COUNT")?,
        );
        if max < min || max - min + 1 != count || id < min || id > max {
            return Err(format!(
                "--shard slurm: the array is not contiguous (task {id} of ids {min}..={max}, \
                 {count} tasks); submit it as --array=1-N"
            ));
        }
        Ok(Shard {
            index: id - min + 1,
            count,
        })
    }

    /// The trials of a scenario with `trials` trials that this shard runs.
    pub fn trials(&self, trials: u32) -> Vec<u32> {
        (self.index - 1..trials)
            .step_by(self.count as usize)
            .collect()
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// The name of a shard's record file in its scenario folder.
pub const RECORDS: &str = "records.txt";
/// The name of a shard's manifest in its scenario folder.
pub const MANIFEST: &str = "shard.json";

/// A record file that cannot be read back.
#[derive(Debug, thiserror::Error)]
#[error("{}:{line}: {message}", file.display())]
pub struct RecordsError {
    pub file: PathBuf,
    pub line: usize,
    pub message: String,
}

fn push_f64s(out: &mut String, values: &[f64]) {
    for v in values {
        // Shortest round-trip; "NaN", "inf", "-inf" and "-0" parse back as themselves.
        let _ = write!(out, " {v}");
    }
}

/// Text without line breaks (failure messages are single lines; this makes sure).
fn one_line(text: &str) -> String {
    text.replace(['\n', '\r'], " ")
}

/// Writes the records of trials and, on the first line, the run's reference poses.
///
/// Format, one item per line, space-separated: `reference <source|-> 24 numbers`; per trial
/// `trial <index> <seed> <fractions> <iterations> <fixations> <estimates> <failed fractions>`,
/// then one `offset` line per fraction (6 numbers), per iteration `iteration <fraction>
/// <iteration> <loop iterations> <status|-> <stability margin|-> <rois> <forces> <forces...>` followed by its
/// `roi <name> <valid 0|1> <truth 6> <measured 6>` lines, then the `fixation`, `estimate` and
/// `failed_fraction` lines, and last `outcome ok` or `outcome failed <message>`.
pub fn write_records(
    reference: Option<&RunReference>,
    trials: &[TrialRecord],
    extras: &[TrialExtras],
) -> String {
    let mut out = reference_line(reference);
    for (t, e) in trials.iter().zip(extras) {
        push_trial(&mut out, t, e);
    }
    out
}

/// The first line of a record file: the run's reference poses.
pub fn reference_line(reference: Option<&RunReference>) -> String {
    let mut out = String::new();
    match reference {
        None => out.push_str("reference -\n"),
        Some((source, poses)) => {
            out.push_str("reference ");
            out.push_str(source.as_str());
            for p in poses {
                push_f64s(&mut out, p);
            }
            out.push('\n');
        }
    }
    out
}

/// Appends one trial's lines of a record file ([`write_records`]).
pub fn push_trial(out: &mut String, t: &TrialRecord, e: &TrialExtras) {
    let _ = writeln!(
        out,
        "trial {} {} {} {} {} {} {}",
        t.trial,
        t.seed,
        t.body_offsets.len(),
        t.iterations.len(),
        e.fixation.len(),
        e.estimates.len(),
        e.failed_fractions.len()
    );
    for o in &t.body_offsets {
        out.push_str("offset");
        push_f64s(out, o);
        out.push('\n');
    }
    for it in &t.iterations {
        let status = it.status.map_or("-".to_string(), |s| s.to_string());
        let margin = it
            .stability_margin
            .map_or("-".to_string(), |m| m.to_string());
        let _ = write!(
            out,
            "iteration {} {} {} {} {} {} {}",
            it.fraction,
            it.iteration,
            it.loop_iterations,
            status,
            margin,
            it.rois.len(),
            it.forces.len()
        );
        push_f64s(out, &it.forces);
        out.push('\n');
        for r in &it.rois {
            let _ = write!(out, "roi {} {}", r.roi.as_str(), u8::from(r.valid));
            push_f64s(out, &r.truth);
            push_f64s(out, &r.measured);
            out.push('\n');
        }
    }
    for f in &e.fixation {
        let _ = write!(
            out,
            "fixation {} {} {} {} {}",
            f.fraction,
            f.moment.as_str(),
            f.sense,
            f.loop_iterations,
            f.forces.len()
        );
        push_f64s(out, &f.vector);
        push_f64s(out, &f.skull_base);
        push_f64s(out, &f.skull_loaded);
        push_f64s(out, &f.body);
        push_f64s(out, &f.forces);
        out.push('\n');
    }
    for est in &e.estimates {
        let _ = write!(out, "estimate {} {}", est.fraction, est.values.len());
        push_f64s(out, &est.values);
        out.push('\n');
    }
    let cause = |f: &Option<Failure>| f.as_ref().map_or("-".to_string(), |f| f.to_string());
    for (fraction, message, failure) in &e.failed_fractions {
        let _ = writeln!(
            out,
            "failed_fraction {fraction} {} {}",
            cause(failure),
            one_line(message)
        );
    }
    match &t.outcome {
        TrialOutcome::Ok => out.push_str("outcome ok\n"),
        TrialOutcome::Failed(m) => {
            let _ = writeln!(out, "outcome failed {} {}", cause(&e.failure), one_line(m));
        }
    }
}

/// The lines of a record file, with the position of each for messages.
struct Lines<'a> {
    file: &'a Path,
    lines: std::iter::Enumerate<std::str::Lines<'a>>,
    line: usize,
    /// The line number in the file of the text's first line, less one.
    base: usize,
}

/// The words of one line.
struct Words<'a> {
    file: &'a Path,
    line: usize,
    words: std::str::SplitAsciiWhitespace<'a>,
    rest: &'a str,
}

impl<'a> Lines<'a> {
    fn next(&mut self, tag: &str) -> Result<Words<'a>, RecordsError> {
        let Some((i, text)) = self.lines.next() else {
            return Err(RecordsError {
                file: self.file.to_path_buf(),
                line: self.line.max(self.base) + 1,
                message: format!("the file ends where a `{tag}` line was expected"),
            });
        };
        self.line = self.base + i + 1;
        let mut w = Words {
            file: self.file,
            line: self.line,
            words: text.split_ascii_whitespace(),
            rest: text,
        };
        let first = w.word()?;
        if first != tag {
            return Err(w.error(format!("expected a `{tag}` line, found `{first}`")));
        }
        Ok(w)
    }
}

impl<'a> Words<'a> {
    fn error(&self, message: String) -> RecordsError {
        RecordsError {
            file: self.file.to_path_buf(),
            line: self.line,
            message,
        }
    }

    fn word(&mut self) -> Result<&'a str, RecordsError> {
        let w = self
            .words
            .next()
            .ok_or_else(|| self.error("the line ends early".into()))?;
        // What follows this word (for a message at the end of a line).
        let at = w.as_ptr() as usize - self.rest.as_ptr() as usize + w.len();
        self.rest = &self.rest[at..];
        Ok(w)
    }

    /// The rest of the line after the words read so far, without its leading space.
    fn rest(&mut self) -> String {
        self.rest.strip_prefix(' ').unwrap_or(self.rest).to_string()
    }

    fn parse<T: std::str::FromStr>(&mut self, what: &str) -> Result<T, RecordsError> {
        let w = self.word()?;
        w.parse()
            .map_err(|_| self.error(format!("`{w}` is not a valid {what}")))
    }

    fn f64s<const N: usize>(&mut self) -> Result<[f64; N], RecordsError> {
        let mut a = [0.0; N];
        for v in &mut a {
            *v = self.parse("number")?;
        }
        Ok(a)
    }

    fn vec(&mut self, n: usize) -> Result<Vec<f64>, RecordsError> {
        (0..n).map(|_| self.parse("number")).collect()
    }

    fn end(&mut self) -> Result<(), RecordsError> {
        match self.words.next() {
            None => Ok(()),
            Some(w) => Err(self.error(format!("unexpected `{w}` at the end of the line"))),
        }
    }
}

/// What a record file holds: the run's reference poses (if a trial got that far) and each
/// trial's record with its extras.
pub type Records = (Option<RunReference>, Vec<(TrialRecord, TrialExtras)>);

/// Reads what [`write_records`] wrote; `file` names the file in messages.
pub fn read_records(text: &str, file: &Path) -> Result<Records, RecordsError> {
    read_records_from(text, file, 1)
}

/// [`read_records`] of text that starts at line `first_line` of `file`.
fn read_records_from(text: &str, file: &Path, first_line: usize) -> Result<Records, RecordsError> {
    let mut lines = Lines {
        file,
        lines: text.lines().enumerate(),
        line: first_line - 1,
        base: first_line - 1,
    };
    let reference = read_reference(&mut lines)?;
    let mut records = Vec::new();
    loop {
        // Another trial, or the end of the file.
        let mut peek = lines.lines.clone();
        match peek.next() {
            None => break,
            Some((_, l)) if l.trim().is_empty() && peek.all(|(_, l)| l.trim().is_empty()) => break,
            _ => {}
        }
        records.push(read_trial(&mut lines)?);
    }
    Ok((reference, records))
}

/// The `reference` line of a record file.
fn read_reference(lines: &mut Lines<'_>) -> Result<Option<RunReference>, RecordsError> {
    let mut w = lines.next("reference")?;
    let source = w.word()?;
    let reference = match source {
        "-" => None,
        s => {
            let source = match s {
                "planned" => ReferenceSource::Planned,
                "controller" => ReferenceSource::Controller,
                other => return Err(w.error(format!("unknown reference source `{other}`"))),
            };
            let mut poses = [[0.0; 6]; 4];
            for p in &mut poses {
                *p = w.f64s()?;
            }
            Some((source, poses))
        }
    };
    w.end()?;
    Ok(reference)
}

/// One trial's lines of a record file, from its `trial` line to its `outcome` line.
fn read_trial(lines: &mut Lines<'_>) -> Result<(TrialRecord, TrialExtras), RecordsError> {
    {
        let mut w = lines.next("trial")?;
        let trial: u32 = w.parse("trial index")?;
        let seed: u64 = w.parse("seed")?;
        let counts: [usize; 5] = [
            w.parse("count")?,
            w.parse("count")?,
            w.parse("count")?,
            w.parse("count")?,
            w.parse("count")?,
        ];
        w.end()?;
        let [n_offsets, n_iterations, n_fixations, n_estimates, n_failed] = counts;
        let mut body_offsets = Vec::new();
        for _ in 0..n_offsets {
            let mut w = lines.next("offset")?;
            body_offsets.push(w.f64s()?);
            w.end()?;
        }
        let mut iterations = Vec::new();
        for _ in 0..n_iterations {
            let mut w = lines.next("iteration")?;
            let fraction = w.parse("fraction")?;
            let iteration = w.parse("iteration")?;
            let loop_iterations = w.parse("count")?;
            let status = match w.word()? {
                "-" => None,
                s => Some(
                    s.parse()
                        .map_err(|_| w.error(format!("`{s}` is not a valid status")))?,
                ),
            };
            let stability_margin = match w.word()? {
                "-" => None,
                m => Some(
                    m.parse()
                        .map_err(|_| w.error(format!("`{m}` is not a valid stability margin")))?,
                ),
            };
            let n_rois: usize = w.parse("count")?;
            let n_forces: usize = w.parse("count")?;
            let forces = w.vec(n_forces)?;
            w.end()?;
            let mut rois = Vec::new();
            for _ in 0..n_rois {
                let mut w = lines.next("roi")?;
                let name = w.word()?;
                let roi = Roi::ALL
                    .into_iter()
                    .find(|r| r.as_str() == name)
                    .ok_or_else(|| w.error(format!("unknown ROI `{name}`")))?;
                let valid = match w.word()? {
                    "0" => false,
                    "1" => true,
                    v => return Err(w.error(format!("`{v}` is not 0 or 1"))),
                };
                let truth = w.f64s()?;
                let measured = w.f64s()?;
                w.end()?;
                rois.push(RoiRecord {
                    roi,
                    truth,
                    measured,
                    valid,
                });
            }
            iterations.push(IterationRecord {
                fraction,
                iteration,
                rois,
                forces,
                loop_iterations,
                status,
                stability_margin,
            });
        }
        let mut extras = TrialExtras::default();
        for _ in 0..n_fixations {
            let mut w = lines.next("fixation")?;
            let fraction = w.parse("fraction")?;
            let name = w.word()?;
            let moment = [
                FixationMoment::Extension,
                FixationMoment::LateralBending,
                FixationMoment::AxialRotation,
            ]
            .into_iter()
            .find(|m| m.as_str() == name)
            .ok_or_else(|| w.error(format!("unknown moment `{name}`")))?;
            let sense = w.parse("sense")?;
            let loop_iterations = w.parse("count")?;
            let n_forces: usize = w.parse("count")?;
            let vector = w.f64s()?;
            let skull_base = w.f64s()?;
            let skull_loaded = w.f64s()?;
            let body = w.f64s()?;
            let forces = w.vec(n_forces)?;
            w.end()?;
            extras.fixation.push(FixationRecord {
                fraction,
                moment,
                sense,
                vector,
                skull_base,
                skull_loaded,
                body,
                forces,
                loop_iterations,
            });
        }
        for _ in 0..n_estimates {
            let mut w = lines.next("estimate")?;
            let fraction = w.parse("fraction")?;
            let n: usize = w.parse("count")?;
            let values = w.vec(n)?;
            w.end()?;
            extras.estimates.push(EstimateRecord { fraction, values });
        }
        for _ in 0..n_failed {
            let mut w = lines.next("failed_fraction")?;
            let fraction = w.parse("fraction")?;
            let (failure, message) = typed(w.rest());
            extras.failed_fractions.push((fraction, message, failure));
        }
        let mut w = lines.next("outcome")?;
        let outcome = match w.word()? {
            "ok" => {
                w.end()?;
                TrialOutcome::Ok
            }
            "failed" => {
                let (failure, message) = typed(w.rest());
                extras.failure = failure;
                TrialOutcome::Failed(message)
            }
            other => return Err(w.error(format!("unknown outcome `{other}`"))),
        };
        Ok((
            TrialRecord {
                trial,
                seed,
                body_offsets,
                iterations,
                outcome,
            },
            extras,
        ))
    }
}

// ---------------------------------------------------------------------------------------
// Journals of worker processes (`cradle run --isolate`).

/// The line that ends each chunk of a journal. A chunk without it (a worker killed while it
/// wrote) is not read: its trial is run again, with the same result.
pub const JOURNAL_END: &str = "end";

/// A worker's journal of one scenario, in its journal folder.
pub fn journal_file(dir: &Path, scenario: &str) -> PathBuf {
    dir.join(format!("{scenario}.journal"))
}

/// One finished trial as a journal chunk: [`write_records`] of that trial alone (with the
/// reference poses the worker had), then [`JOURNAL_END`].
pub fn journal_chunk(
    reference: Option<&RunReference>,
    trial: &TrialRecord,
    extras: &TrialExtras,
) -> String {
    let mut text = write_records(
        reference,
        std::slice::from_ref(trial),
        std::slice::from_ref(extras),
    );
    text.push_str(JOURNAL_END);
    text.push('\n');
    text
}

/// A failure's typed cause (`-`: none) and its message, as [`push_trial`] writes them.
fn typed(rest: String) -> (Option<Failure>, String) {
    match rest.split_once(' ') {
        Some(("-", m)) => (None, m.to_string()),
        Some((w, m)) => match Failure::parse(w) {
            Some(f) => (Some(f), m.to_string()),
            None => (None, rest),
        },
        None => (None, rest),
    }
}

/// The record of a trial that a worker process did not finish (it crashed, exited or ran
/// past the trial timeout): failed with `cause`, no iterations, the body offsets the trial
/// drew (as an in-process trial that fails has them).
pub fn lost_trial(trial: u32, seed: u64, body_offsets: Vec<[f64; 6]>, cause: &str) -> TrialRecord {
    TrialRecord {
        trial,
        seed,
        body_offsets,
        iterations: Vec::new(),
        outcome: TrialOutcome::Failed(one_line(cause)),
    }
}

/// The fingerprint a journal starts with: the cradle version, `provenance` (`#` lines of the
/// results, which name the scenario row and every FMU with its SHA-256) and a line of the
/// settings that change the results.
pub fn journal_header(provenance: &str, settings: &str) -> String {
    format!(
        "# journal of cradle {}\n{provenance}# settings: {settings}\n",
        env!("CARGO_PKG_VERSION")
    )
}

/// Where each trial's chunk is in a journal, from one pass over the file that holds one line
/// at a time (a journal of 100,000 trials is some 150 MB; only 24 bytes per trial are kept).
#[derive(Debug, Clone, Default)]
pub struct JournalIndex {
    /// The leading `#` lines: the fingerprint of the run that wrote it ([`journal_header`]).
    pub fingerprint: String,
    /// The end (in bytes) of the last complete chunk, or of the fingerprint when no chunk is
    /// complete: what is after it was cut by a kill and is dropped before the journal is
    /// appended to again (its trial runs again, with the same result).
    pub complete_len: u64,
    /// The journal's length in bytes.
    pub len: u64,
    /// The number of complete chunks (a trial may have more than one: the last one wins).
    pub chunks: usize,
    /// The last complete chunk of each trial, by trial.
    entries: Vec<JournalEntry>,
    /// The first chunk that has the run's reference poses.
    reference: Option<JournalEntry>,
}

/// A complete chunk of a journal: its trial, first line (1-based) and bytes (without the
/// [`JOURNAL_END`] line).
#[derive(Debug, Clone, Copy)]
struct JournalEntry {
    trial: u32,
    line: u32,
    offset: u64,
    len: u32,
}

impl JournalIndex {
    /// Scans the journal `path`.
    pub fn scan(path: &Path) -> Result<JournalIndex, RecordsError> {
        use std::io::BufRead as _;
        let error = |line: usize, message: String| RecordsError {
            file: path.to_path_buf(),
            line,
            message,
        };
        let file = std::fs::File::open(path).map_err(|e| error(0, e.to_string()))?;
        let mut input = std::io::BufReader::with_capacity(1 << 16, file);
        let mut index = JournalIndex::default();
        let (mut at, mut line_no) = (0u64, 0usize);
        // The chunk being read: its first byte and line, its trial, whether it has the
        // reference poses.
        let mut chunk: Option<(u64, usize)> = None;
        let (mut trial, mut has_reference) = (None, false);
        let mut line = Vec::new();
        loop {
            line.clear();
            let n = input
                .read_until(b'\n', &mut line)
                .map_err(|e| error(line_no + 1, e.to_string()))?;
            if n == 0 {
                break;
            }
            line_no += 1;
            let start = at;
            at += n as u64;
            let Some(text) = line.strip_suffix(b"\n") else {
                // A last line without its line break: cut by a kill.
                break;
            };
            if chunk.is_none() && text.starts_with(b"#") && index.complete_len == start {
                index.fingerprint.push_str(&String::from_utf8_lossy(&line));
                index.complete_len = at;
            } else if text == JOURNAL_END.as_bytes() {
                let Some((offset, first)) = chunk.take() else {
                    return Err(error(line_no, "a chunk's end without a chunk".into()));
                };
                let Some(t) = trial.take() else {
                    return Err(error(first, "a chunk without a `trial` line".into()));
                };
                let entry = JournalEntry {
                    trial: t,
                    line: first as u32,
                    offset,
                    len: (start - offset) as u32,
                };
                index.entries.push(entry);
                if std::mem::take(&mut has_reference) && index.reference.is_none() {
                    index.reference = Some(entry);
                }
                index.chunks += 1;
                index.complete_len = at;
            } else {
                if chunk.is_none() {
                    chunk = Some((start, line_no));
                    has_reference =
                        text.starts_with(b"reference ") && text != b"reference -".as_slice();
                }
                if trial.is_none() {
                    if let Some(rest) = text.strip_prefix(b"trial ") {
                        let word = String::from_utf8_lossy(rest);
                        let word = word.split(' ').next().unwrap_or("");
                        trial = Some(word.parse().map_err(|_| {
                            error(line_no, format!("`{word}` is not a valid trial index"))
                        })?);
                    }
                }
            }
        }
        index.len = at;
        // By trial; of a trial's chunks the last one in the file.
        index.entries.sort_by_key(|e| e.trial);
        let mut kept: Vec<JournalEntry> = Vec::with_capacity(index.entries.len());
        for e in index.entries.drain(..) {
            match kept.last_mut() {
                Some(last) if last.trial == e.trial => *last = e,
                _ => kept.push(e),
            }
        }
        index.entries = kept;
        Ok(index)
    }

    /// The trials that have a complete chunk, in increasing order.
    pub fn trials(&self) -> impl Iterator<Item = u32> + '_ {
        self.entries.iter().map(|e| e.trial)
    }

    /// Whether trial `trial` has a complete chunk.
    pub fn contains(&self, trial: u32) -> bool {
        self.entries
            .binary_search_by_key(&trial, |e| e.trial)
            .is_ok()
    }

    /// The reference poses of the first chunk that has them.
    pub fn reference(&self, path: &Path) -> Result<Option<RunReference>, RecordsError> {
        match self.reference {
            None => Ok(None),
            Some(e) => Ok(read_chunk(path, &mut None, e)?.0),
        }
    }

    /// Reads trial `trial`'s record back (None: the journal has no complete chunk of it);
    /// `file` keeps the journal open between calls.
    pub fn read(
        &self,
        path: &Path,
        file: &mut Option<std::fs::File>,
        trial: u32,
    ) -> Result<Option<(TrialRecord, TrialExtras)>, RecordsError> {
        let Ok(i) = self.entries.binary_search_by_key(&trial, |e| e.trial) else {
            return Ok(None);
        };
        let (_, mut records) = read_chunk(path, file, self.entries[i])?;
        Ok(records.pop())
    }
}

/// The records of one journal chunk.
fn read_chunk(
    path: &Path,
    file: &mut Option<std::fs::File>,
    e: JournalEntry,
) -> Result<Records, RecordsError> {
    use std::io::{Read as _, Seek as _};
    let error = |message: String| RecordsError {
        file: path.to_path_buf(),
        line: e.line as usize,
        message,
    };
    if file.is_none() {
        *file = Some(std::fs::File::open(path).map_err(|x| error(x.to_string()))?);
    }
    let f = file.as_mut().expect("opened");
    let mut bytes = vec![0; e.len as usize];
    f.seek(std::io::SeekFrom::Start(e.offset))
        .and_then(|_| f.read_exact(&mut bytes))
        .map_err(|x| error(x.to_string()))?;
    let text = String::from_utf8(bytes).map_err(|_| error("not UTF-8 text".into()))?;
    read_records_from(&text, path, e.line as usize)
}

/// Reads a record file ([`write_records`]) trial by trial, holding one trial's lines at a time:
/// `cradle merge` of shards of 100,000 trials in flat memory.
pub struct RecordsReader<R> {
    input: R,
    file: PathBuf,
    /// Lines read so far.
    line: usize,
    /// The run's reference poses (the file's first line).
    pub reference: Option<RunReference>,
    text: String,
}

impl<R: std::io::BufRead> RecordsReader<R> {
    /// Reads the first line; `file` names the file in messages.
    pub fn new(input: R, file: &Path) -> Result<Self, RecordsError> {
        let mut r = RecordsReader {
            input,
            file: file.to_path_buf(),
            line: 0,
            reference: None,
            text: String::new(),
        };
        if !r.read_line()? {
            r.text.clear();
        }
        let mut lines = Lines {
            file,
            lines: r.text.lines().enumerate(),
            line: 0,
            base: 0,
        };
        r.reference = read_reference(&mut lines)?;
        Ok(r)
    }

    /// Appends the next line to `text`; false at the end of the file.
    fn read_line(&mut self) -> Result<bool, RecordsError> {
        let n = self
            .input
            .read_line(&mut self.text)
            .map_err(|e| RecordsError {
                file: self.file.clone(),
                line: self.line + 1,
                message: e.to_string(),
            })?;
        self.line += usize::from(n > 0);
        Ok(n > 0)
    }

    /// The next trial, or None at the end of the file.
    pub fn next_trial(&mut self) -> Result<Option<(TrialRecord, TrialExtras)>, RecordsError> {
        self.text.clear();
        // Blank lines between trials (and at the end) are skipped.
        let mut first = self.line + 1;
        loop {
            let at = self.text.len();
            if !self.read_line()? {
                break;
            }
            let line = &self.text[at..];
            if at == 0 && line.trim().is_empty() {
                self.text.clear();
                first = self.line + 1;
                continue;
            }
            if line.starts_with("outcome") {
                break;
            }
        }
        if self.text.is_empty() {
            return Ok(None);
        }
        let mut lines = Lines {
            file: &self.file,
            lines: self.text.lines().enumerate(),
            line: first - 1,
            base: first - 1,
        };
        read_trial(&mut lines).map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slurm_array_task_is_its_shard() {
        fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
            move |name: &str| {
                vars.iter()
                    .find(|(k, _)| *k == name)
                    .map(|(_, v)| v.to_string())
            }
        }
        // --array=1-3, task 2; and --array=0-2 (Slurm's default numbering), task 0.
        let a = [
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_MAX", "3"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ];
        assert_eq!(Shard::from_slurm(env(&a)), Ok(Shard { index: 2, count: 3 }));
        let b = [
            ("SLURM_ARRAY_TASK_ID", "0"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_MAX", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ];
        assert_eq!(Shard::from_slurm(env(&b)), Ok(Shard { index: 1, count: 3 }));
        // --array=1-5:2 (ids 1, 3, 5): not one shard per id.
        let c = [
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_MAX", "5"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ];
        assert!(Shard::from_slurm(env(&c))
            .unwrap_err()
            .contains("not contiguous"));
        let e = Shard::from_slurm(env(&[])).unwrap_err();
        assert!(e.contains("SLURM_ARRAY_TASK_ID is not set"), "{e}");
    }

    #[test]
    fn shards_deal_every_trial_once() {
        for n in 1..6u32 {
            for trials in [1u32, 5, 7, 100] {
                let mut all: Vec<u32> = (1..=n)
                    .flat_map(|k| Shard { index: k, count: n }.trials(trials))
                    .collect();
                all.sort_unstable();
                assert_eq!(all, (0..trials).collect::<Vec<_>>(), "{n} shards, {trials}");
            }
        }
        assert_eq!(Shard::parse("2/3").unwrap().trials(8), vec![1, 4, 7]);
        for bad in ["0/3", "4/3", "3", "a/b", "1/0", ""] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }

    fn sample() -> Records {
        // Awkward numbers: signed zero, NaN, infinities, subnormals, a value with 17
        // significant digits, the largest and smallest normal numbers.
        let odd = [
            -0.0,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            5e-324,
            0.1 + 0.2,
        ];
        let ok = (
            TrialRecord {
                trial: 3,
                seed: u64::MAX,
                body_offsets: vec![odd, [1.0, -2.5, f64::MAX, f64::MIN_POSITIVE, 1e-300, 7.0]],
                iterations: vec![
                    IterationRecord {
                        fraction: 0,
                        iteration: 0,
                        rois: vec![
                            RoiRecord {
                                roi: Roi::Body,
                                truth: odd,
                                measured: [0.25; 6],
                                valid: true,
                            },
                            RoiRecord {
                                roi: Roi::Skull,
                                truth: [std::f64::consts::PI; 6],
                                measured: [f64::NAN; 6],
                                valid: false,
                            },
                        ],
                        forces: vec![15.000000000000002, 0.0],
                        loop_iterations: 4,
                        status: Some(-2),
                        stability_margin: Some(-0.0),
                    },
                    IterationRecord {
                        fraction: 1,
                        iteration: 2,
                        rois: vec![],
                        forces: vec![],
                        loop_iterations: 0,
                        status: None,
                        stability_margin: None,
                    },
                ],
                outcome: TrialOutcome::Ok,
            },
            TrialExtras {
                fixation: vec![FixationRecord {
                    fraction: 1,
                    moment: FixationMoment::LateralBending,
                    sense: -1,
                    vector: [0.0, 0.0, -0.64],
                    skull_base: odd,
                    skull_loaded: [1e-17; 6],
                    body: [f64::NAN; 6],
                    forces: vec![1.0; 8],
                    loop_iterations: 9,
                }],
                estimates: vec![EstimateRecord {
                    fraction: 0,
                    values: vec![1.1, 4.36],
                }],
                failed_fractions: vec![(
                    2,
                    "anatomy: the equilibrium lies  beyond ".into(),
                    Some(Failure {
                        phase: crate::outcome::Phase::Step,
                        component: Some("anatomy".into()),
                        cause: crate::outcome::Cause::HeadOffDevice,
                    }),
                )],
                failure: None,
            },
        );
        let failed = (
            TrialRecord {
                trial: 8,
                seed: 0,
                body_offsets: vec![[0.0; 6]],
                iterations: vec![],
                outcome: TrialOutcome::Failed("couch: fmi2DoStep returned fmi2Error:  x".into()),
            },
            TrialExtras {
                failure: Some(Failure {
                    phase: crate::outcome::Phase::Initialisation,
                    component: Some("couch".into()),
                    cause: crate::outcome::Cause::Fmi {
                        model: crate::outcome::ModelKind::Other,
                        status: None,
                    },
                }),
                ..TrialExtras::default()
            },
        );
        let reference = Some((
            ReferenceSource::Planned,
            [odd, [2.0; 6], [-1e-9; 6], [0.0; 6]],
        ));
        (reference, vec![ok, failed])
    }

    /// Bit-for-bit equality (NaN equal to NaN), which PartialEq on the records is not.
    fn bits(r: &Records) -> String {
        format!("{r:?}")
            + &r.1
                .iter()
                .flat_map(|(t, e)| {
                    let mut v: Vec<f64> = t.body_offsets.concat();
                    for it in &t.iterations {
                        v.extend(&it.forces);
                        for roi in &it.rois {
                            v.extend(roi.truth);
                            v.extend(roi.measured);
                        }
                    }
                    for f in &e.fixation {
                        v.extend(f.vector);
                        v.extend(f.skull_base);
                        v.extend(f.skull_loaded);
                        v.extend(f.body);
                        v.extend(&f.forces);
                    }
                    v.into_iter().map(|x| format!("{:016x}", x.to_bits()))
                })
                .collect::<String>()
    }

    fn split(r: &[(TrialRecord, TrialExtras)]) -> (Vec<TrialRecord>, Vec<TrialExtras>) {
        r.iter().cloned().unzip()
    }

    #[test]
    fn records_read_back_bit_for_bit() {
        let r = sample();
        let text = write_records(r.0.as_ref(), &split(&r.1).0, &split(&r.1).1);
        let back = read_records(&text, Path::new("r.txt")).unwrap();
        // NaN's payload is not kept (Rust prints every NaN as "NaN"); the sample's are the
        // standard quiet NaN, which is what parsing gives.
        assert_eq!(bits(&back), bits(&r));
        // And again: the text is a fixed point.
        assert_eq!(
            write_records(back.0.as_ref(), &split(&back.1).0, &split(&back.1).1),
            text
        );
        let none = read_records(&write_records(None, &[], &[]), Path::new("e.txt")).unwrap();
        assert!(none.0.is_none() && none.1.is_empty());
    }

    /// Every trial of a record file through [`RecordsReader`], one at a time.
    fn stream(text: &str, file: &str) -> Result<Records, RecordsError> {
        let mut r = RecordsReader::new(std::io::Cursor::new(text.as_bytes()), Path::new(file))?;
        let mut trials = Vec::new();
        while let Some(t) = r.next_trial()? {
            trials.push(t);
        }
        Ok((r.reference, trials))
    }

    #[test]
    fn a_record_file_read_a_trial_at_a_time_is_the_file_read_whole() {
        let r = sample();
        let text = write_records(r.0.as_ref(), &split(&r.1).0, &split(&r.1).1);
        // read_records (the whole text at once) is the reference.
        assert_eq!(bits(&stream(&text, "r.txt").unwrap()), bits(&r));
        assert_eq!(
            bits(&stream(&(text.clone() + "\n\n"), "r.txt").unwrap()),
            bits(&r)
        );
        let none = stream(&write_records(None, &[], &[]), "e.txt").unwrap();
        assert!(none.0.is_none() && none.1.is_empty());
        // The same messages, at the same lines.
        let cut: String = text
            .lines()
            .take(text.lines().count() - 1)
            .map(|l| l.to_string() + "\n")
            .collect();
        for bad in [
            cut,
            text.replacen("roi skull 0", "roi skull 2", 1),
            text.replacen("offset -0 NaN", "offset -0 x", 1),
            text.replacen("outcome failed", "outcome maybe", 1),
        ] {
            let whole = read_records(&bad, Path::new("a/records.txt")).unwrap_err();
            let streamed = stream(&bad, "a/records.txt").unwrap_err();
            assert_eq!(streamed.to_string(), whole.to_string());
        }
    }

    #[test]
    fn a_journal_index_finds_the_last_complete_chunk_of_each_trial() {
        // A fingerprint; trial 8 (no reference yet), trial 3 (with the reference), trial 8
        // again (a resumed worker ran it once more: the last one wins); then half a chunk,
        // cut by a kill.
        let r = sample();
        let (ok, failed) = (&r.1[0], &r.1[1]);
        let mut again = failed.clone();
        again.0.outcome = TrialOutcome::Failed("the second time".into());
        let fingerprint = journal_header("# fmu a: x sha256=1 guid=2\n", "trials=9");
        let chunks = [
            journal_chunk(None, &failed.0, &failed.1),
            journal_chunk(r.0.as_ref(), &ok.0, &ok.1),
            journal_chunk(r.0.as_ref(), &again.0, &again.1),
        ];
        let complete = format!("{fingerprint}{}", chunks.concat());
        let text = format!("{complete}{}", &chunks[1][..chunks[1].len() / 2]);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.journal");
        std::fs::write(&path, &text).unwrap();
        let index = JournalIndex::scan(&path).unwrap();
        assert_eq!(index.fingerprint, fingerprint);
        assert_eq!(index.complete_len, complete.len() as u64);
        assert_eq!(index.len, text.len() as u64);
        assert_eq!(index.chunks, 3);
        assert_eq!(index.trials().collect::<Vec<_>>(), vec![3, 8]);
        assert!(index.contains(3) && index.contains(8) && !index.contains(0));
        let mut file = None;
        let three = index.read(&path, &mut file, 3).unwrap().unwrap();
        let eight = index.read(&path, &mut file, 8).unwrap().unwrap();
        assert_eq!(
            bits(&(r.0, vec![three, eight])),
            bits(&(r.0, vec![ok.clone(), again]))
        );
        assert!(index.read(&path, &mut file, 0).unwrap().is_none());
        assert_eq!(
            format!("{:?}", index.reference(&path).unwrap()),
            format!("{:?}", r.0)
        );
        // A fingerprint alone: nothing complete beyond it.
        std::fs::write(&path, format!("{fingerprint}trial 1")).unwrap();
        let index = JournalIndex::scan(&path).unwrap();
        assert_eq!(index.complete_len, fingerprint.len() as u64);
        assert_eq!(index.trials().count(), 0);
        // A damaged chunk is named by its line when it is read.
        let bad = complete.replacen("roi skull 0", "roi skull 2", 1);
        std::fs::write(&path, &bad).unwrap();
        let index = JournalIndex::scan(&path).unwrap();
        let e = index.read(&path, &mut None, 3).unwrap_err().to_string();
        let line = bad
            .lines()
            .position(|l| l.starts_with("roi skull 2"))
            .unwrap()
            + 1;
        assert!(
            e.contains(&format!("a.journal:{line}: `2` is not 0 or 1")),
            "{e}"
        );
    }

    #[test]
    fn a_damaged_record_file_is_reported_by_line() {
        let r = sample();
        let text = write_records(r.0.as_ref(), &split(&r.1).0, &split(&r.1).1);
        // Cut inside the second trial: its outcome line is missing.
        let cut: String = text
            .lines()
            .take(text.lines().count() - 1)
            .map(|l| l.to_string() + "\n")
            .collect();
        let e = read_records(&cut, Path::new("a/records.txt")).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "a/records.txt:{}: the file ends where a `outcome` line was expected",
                text.lines().count()
            )
        );
        let bad = text.replacen("roi skull 0", "roi skull 2", 1);
        let e = read_records(&bad, Path::new("b.txt")).unwrap_err();
        assert!(
            e.to_string().starts_with("b.txt:7: `2` is not 0 or 1"),
            "{e}"
        );
        let bad = text.replacen("offset -0 NaN", "offset -0 x", 1);
        let e = read_records(&bad, Path::new("c.txt")).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("c.txt:3: `x` is not a valid number"),
            "{e}"
        );
    }
}
