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

mod journal;

pub use journal::{
    journal_chunk, journal_file, journal_header, lost_trial, JournalIndex, JOURNAL_END,
};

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
            iterations.push(read_iteration(lines)?);
        }
        let mut extras = TrialExtras::default();
        for _ in 0..n_fixations {
            extras.fixation.push(read_fixation(lines)?);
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

/// One `iteration` line and its `roi` lines.
fn read_iteration(lines: &mut Lines<'_>) -> Result<IterationRecord, RecordsError> {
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
        rois.push(read_roi(lines)?);
    }
    Ok(IterationRecord {
        fraction,
        iteration,
        rois,
        forces,
        loop_iterations,
        status,
        stability_margin,
    })
}

/// One `roi` line of an iteration.
fn read_roi(lines: &mut Lines<'_>) -> Result<RoiRecord, RecordsError> {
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
    Ok(RoiRecord {
        roi,
        truth,
        measured,
        valid,
    })
}

/// One `fixation` line.
fn read_fixation(lines: &mut Lines<'_>) -> Result<FixationRecord, RecordsError> {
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
    Ok(FixationRecord {
        fraction,
        moment,
        sense,
        vector,
        skull_base,
        skull_loaded,
        body,
        forces,
        loop_iterations,
    })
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
mod tests;
