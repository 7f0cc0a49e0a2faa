//! Journals of worker processes (`cradle run --isolate`): a worker appends each finished
//! trial as a chunk of [`write_records`] ended by [`JOURNAL_END`]; [`JournalIndex::scan`]
//! finds the last complete chunk of each trial, so a killed worker's run resumes where it
//! stopped.

use std::path::{Path, PathBuf};

use super::*;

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
