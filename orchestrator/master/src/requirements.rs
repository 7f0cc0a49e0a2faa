//! Requirement verdicts: a table of requirements (`scenarios/requirements.csv`, the device's
//! requirements of thesis Table 3-1) evaluated on every scenario of a run, written to
//! `<out>/requirements.csv` (scenario, requirement, value, threshold, verdict) with a one-line
//! verdict per scenario on stdout.
//!
//! Every requirement is an upper bound: a statistic of a quantity must not exceed its
//! threshold. The quantities are those the results report, in their display units:
//!
//! | quantity | statistics | from |
//! |---|---|---|
//! | `rotation_error_deg`, `translation_error_mm` | `median`, `rms`, `p95` | summary.csv: the 3D errors over the successful trials and ROIs after iteration `iteration` |
//! | `fixation_rotation_deg`, `fixation_translation_mm` | `rms` | run.json's fixation: Table 7-4's 1D RMS under the scenario's moment |
//! | `failed_trials` | `share` | the share of the trials that failed |
//!
//! `iteration` is `last` (after alignment: the last correction) or an iteration index (1: after
//! one correction); in a scenario of several fractions the worst fraction counts. A requirement
//! a scenario cannot be judged on (a fixation requirement without a fixation moment, an
//! iteration beyond the scenario's) is `n/a` for it; one without a value (no trial completed)
//! fails.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::observer::IterationSummary;
use crate::report::ScenarioResult;

/// The name of `x` in a table of (value, name) pairs that names every value.
fn name_in<T: PartialEq + Copy>(all: &[(T, &'static str)], x: T) -> &'static str {
    all.iter()
        .find(|(v, _)| *v == x)
        .map(|(_, n)| *n)
        .expect("every value has a name")
}

/// What a requirement bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    RotationError,
    TranslationError,
    FixationRotation,
    FixationTranslation,
    FailedTrials,
}

impl Quantity {
    const ALL: [(Quantity, &'static str); 5] = [
        (Quantity::RotationError, "rotation_error_deg"),
        (Quantity::TranslationError, "translation_error_mm"),
        (Quantity::FixationRotation, "fixation_rotation_deg"),
        (Quantity::FixationTranslation, "fixation_translation_mm"),
        (Quantity::FailedTrials, "failed_trials"),
    ];

    pub fn as_str(self) -> &'static str {
        name_in(&Quantity::ALL, self)
    }

    /// The statistics it has.
    fn statistics(self) -> &'static [Statistic] {
        match self {
            Quantity::RotationError | Quantity::TranslationError => {
                &[Statistic::Median, Statistic::Rms, Statistic::P95]
            }
            Quantity::FixationRotation | Quantity::FixationTranslation => &[Statistic::Rms],
            Quantity::FailedTrials => &[Statistic::Share],
        }
    }

    fn per_iteration(self) -> bool {
        matches!(self, Quantity::RotationError | Quantity::TranslationError)
    }
}

/// How the quantity is summarised over trials.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Statistic {
    Median,
    Rms,
    P95,
    Share,
}

impl Statistic {
    const ALL: [(Statistic, &'static str); 4] = [
        (Statistic::Median, "median"),
        (Statistic::Rms, "rms"),
        (Statistic::P95, "p95"),
        (Statistic::Share, "share"),
    ];

    pub fn as_str(self) -> &'static str {
        name_in(&Statistic::ALL, self)
    }
}

/// After which iteration an error is judged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Iteration {
    Last,
    Index(u32),
}

/// One row of a requirements table.
#[derive(Debug, Clone, PartialEq)]
pub struct Requirement {
    pub id: String,
    pub text: String,
    pub quantity: Quantity,
    pub statistic: Statistic,
    /// None for the quantities that are not per iteration.
    pub iteration: Option<Iteration>,
    /// The largest value that passes, in the quantity's unit.
    pub threshold: f64,
    pub source: String,
}

/// A requirements table.
#[derive(Debug, Clone, PartialEq)]
pub struct Requirements {
    pub file: PathBuf,
    pub rows: Vec<Requirement>,
}

/// A requirements table that cannot be used: one line naming the file, line and column.
#[derive(Debug, thiserror::Error)]
#[error("{}:{line}: {message}", file.display())]
pub struct RequirementsError {
    pub file: PathBuf,
    pub line: u64,
    pub message: String,
}

const COLUMNS: [&str; 7] = [
    "id",
    "text",
    "quantity",
    "statistic",
    "iteration",
    "threshold",
    "source",
];

impl Requirements {
    pub fn load(path: &Path) -> Result<Requirements, RequirementsError> {
        let text = std::fs::read_to_string(path).map_err(|e| RequirementsError {
            file: path.to_path_buf(),
            line: 0,
            message: format!("cannot read the requirements table: {e}"),
        })?;
        Requirements::parse(&text, path)
    }

    pub fn parse(text: &str, file: &Path) -> Result<Requirements, RequirementsError> {
        let err = |line: u64, message: String| RequirementsError {
            file: file.to_path_buf(),
            line,
            message,
        };
        let mut reader = csv::ReaderBuilder::new()
            .comment(Some(b'#'))
            .from_reader(text.as_bytes());
        let header: Vec<String> = reader
            .headers()
            .map_err(|e| err(1, format!("malformed CSV: {e}")))?
            .iter()
            .map(str::to_string)
            .collect();
        // The header is the first line that is not a comment.
        let header_line = text
            .lines()
            .position(|l| !l.trim_start().starts_with('#'))
            .map_or(1, |i| i as u64 + 1);
        check_header(&header, header_line, err)?;
        let col = |name: &str| header.iter().position(|h| h == name).expect("checked");
        let mut rows: Vec<Requirement> = Vec::new();
        for record in reader.records() {
            let record = record.map_err(|e| {
                err(
                    e.position().map_or(0, |p| p.line()),
                    format!("malformed CSV: {e}"),
                )
            })?;
            let line = record.position().map_or(0, |p| p.line());
            let cell = |name: &str| record.get(col(name)).unwrap_or("").trim();
            let bad =
                |name: &str, message: String| err(line, format!("column `{name}`: {message}"));
            rows.push(read_row(cell, bad, &rows)?);
        }
        if rows.is_empty() {
            return Err(err(header_line + 1, "the table has no requirement".into()));
        }
        Ok(Requirements {
            file: file.to_path_buf(),
            rows,
        })
    }
}

/// One requirement from its row: `cell` gives a column's cell, `bad` an error at that column;
/// the ids of `rows` before it are taken.
fn read_row<'r>(
    cell: impl Fn(&str) -> &'r str,
    bad: impl Fn(&str, String) -> RequirementsError,
    rows: &[Requirement],
) -> Result<Requirement, RequirementsError> {
    let id = cell("id").to_string();
    if id.is_empty() {
        return Err(bad("id", "empty".into()));
    }
    if rows.iter().any(|r| r.id == id) {
        return Err(bad("id", format!("`{id}` appears twice")));
    }
    let q = cell("quantity");
    let quantity = Quantity::ALL
        .iter()
        .find(|(_, n)| *n == q)
        .map(|(q, _)| *q)
        .ok_or_else(|| {
            let known: Vec<&str> = Quantity::ALL.iter().map(|(_, n)| *n).collect();
            bad(
                "quantity",
                format!("unknown quantity `{q}` (known: {})", known.join(", ")),
            )
        })?;
    let st = cell("statistic");
    let statistic = quantity
        .statistics()
        .iter()
        .find(|s| s.as_str() == st)
        .copied()
        .ok_or_else(|| {
            let known: Vec<&str> = quantity.statistics().iter().map(|s| s.as_str()).collect();
            bad(
                "statistic",
                format!(
                    "`{st}` is not a statistic of {} (it has: {})",
                    quantity.as_str(),
                    known.join(", ")
                ),
            )
        })?;
    let it = cell("iteration");
    let iteration = match (quantity.per_iteration(), it) {
        (false, "") => None,
        (false, other) => {
            return Err(bad(
                "iteration",
                format!(
                    "{} is not per iteration: leave it empty, not `{other}`",
                    quantity.as_str()
                ),
            ))
        }
        (true, "last") => Some(Iteration::Last),
        (true, n) => Some(Iteration::Index(n.parse().map_err(|_| {
            bad(
                "iteration",
                format!("`{n}` is neither `last` nor an iteration index (0, 1, ...)"),
            )
        })?)),
    };
    let t = cell("threshold");
    let threshold: f64 = t
        .parse()
        .ok()
        .filter(|x: &f64| x.is_finite() && *x >= 0.0)
        .ok_or_else(|| bad("threshold", format!("`{t}` is not a number >= 0")))?;
    Ok(Requirement {
        id,
        text: cell("text").to_string(),
        quantity,
        statistic,
        iteration,
        threshold,
        source: cell("source").to_string(),
    })
}

/// The header names every column of [`COLUMNS`] once and no other (`err` at `line`).
fn check_header(
    header: &[String],
    line: u64,
    err: impl Fn(u64, String) -> RequirementsError,
) -> Result<(), RequirementsError> {
    for c in header {
        if !COLUMNS.contains(&c.as_str()) {
            return Err(err(
                line,
                format!("unknown column `{c}` (the columns: {})", COLUMNS.join(", ")),
            ));
        }
    }
    for c in COLUMNS {
        if !header.iter().any(|h| h == c) {
            return Err(err(line, format!("missing column `{c}`")));
        }
    }
    Ok(())
}

/// How a scenario fares on a requirement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Pass,
    Fail,
    NotApplicable,
}

impl Verdict {
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Pass => "pass",
            Verdict::Fail => "fail",
            Verdict::NotApplicable => "n/a",
        }
    }
}

/// One scenario on one requirement: the value (NaN if none), where it was taken, the verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct Judgement {
    pub scenario: String,
    pub id: String,
    pub value: f64,
    pub at: String,
    pub verdict: Verdict,
}

fn statistic_of(r: &IterationSummary, q: Quantity, s: Statistic) -> f64 {
    match (q, s) {
        (Quantity::RotationError, Statistic::Median) => r.rotation_median_deg,
        (Quantity::RotationError, Statistic::Rms) => r.rotation_rms_deg,
        (Quantity::RotationError, _) => r.rotation_p95_deg,
        (_, Statistic::Median) => r.translation_median_mm,
        (_, Statistic::Rms) => r.translation_rms_mm,
        _ => r.translation_p95_mm,
    }
}

/// Judges one scenario's results on one requirement.
pub fn judge(result: &ScenarioResult, req: &Requirement) -> Judgement {
    let s = &result.scenario;
    let (value, at) = match req.quantity {
        Quantity::RotationError | Quantity::TranslationError => {
            let i = match req.iteration.expect("per iteration") {
                Iteration::Last => Some(s.iterations - 1),
                Iteration::Index(i) => (i < s.iterations).then_some(i),
            };
            match i {
                None => (
                    None,
                    format!("the scenario has {} iterations", s.iterations),
                ),
                Some(i) => {
                    // The worst fraction; a fraction without a completed trial has no value.
                    let rows: Vec<&IterationSummary> =
                        result.summary.iter().filter(|r| r.iteration == i).collect();
                    let worst = rows.iter().max_by(|a, b| {
                        let (x, y) = (
                            statistic_of(a, req.quantity, req.statistic),
                            statistic_of(b, req.quantity, req.statistic),
                        );
                        // NaN (no trial) counts as the worst.
                        match (x.is_nan(), y.is_nan()) {
                            (true, false) => std::cmp::Ordering::Greater,
                            (false, true) => std::cmp::Ordering::Less,
                            _ => x.total_cmp(&y),
                        }
                    });
                    match worst {
                        None => (Some(f64::NAN), format!("iteration {i}")),
                        Some(r) => (
                            Some(statistic_of(r, req.quantity, req.statistic)),
                            format!("fraction {} iteration {i}", r.fraction),
                        ),
                    }
                }
            }
        }
        Quantity::FixationRotation | Quantity::FixationTranslation => match &s.fixation {
            None => (None, "no fixation moment".to_string()),
            Some(f) => {
                let (rot, tra, _) = result.tally.fixation();
                let v = if req.quantity == Quantity::FixationRotation {
                    rot
                } else {
                    tra
                };
                (
                    Some(v),
                    format!("{} {:.2} N m", f.moment.as_str(), f.magnitude),
                )
            }
        },
        Quantity::FailedTrials => (
            Some(result.tally.failed as f64 / result.tally.total.max(1) as f64),
            format!("{} of {} trials", result.tally.failed, result.tally.total),
        ),
    };
    let verdict = match value {
        None => Verdict::NotApplicable,
        Some(v) if v <= req.threshold => Verdict::Pass,
        Some(_) => Verdict::Fail,
    };
    Judgement {
        scenario: s.name.clone(),
        id: req.id.clone(),
        value: value.unwrap_or(f64::NAN),
        at,
        verdict,
    }
}

/// Every scenario on every requirement, in the order of the results and of the table.
pub fn judge_all(results: &[ScenarioResult], reqs: &Requirements) -> Vec<Judgement> {
    results
        .iter()
        .flat_map(|r| reqs.rows.iter().map(move |q| judge(r, q)))
        .collect()
}

/// `cradle run --require` when a scenario failed a requirement (exit status 3).
#[derive(Debug, thiserror::Error)]
#[error("requirements not met (--require): {}; the verdicts are in {}", scenarios.join(", "), file.display())]
pub struct RequirementsMissed {
    pub scenarios: Vec<String>,
    pub file: PathBuf,
}

/// The name of the verdicts file in the output folder.
pub const VERDICTS: &str = "requirements.csv";

/// What [`write_verdicts`] found: the stdout lines, the scenarios that failed a requirement,
/// every judgement.
pub type Verdicts = (String, Vec<String>, Vec<Judgement>);

/// Judges `results` on `reqs`, writes `<out>/requirements.csv` (atomically: a temporary file
/// renamed) and returns the stdout lines, the scenarios that failed a requirement and the
/// judgements.
pub fn write_verdicts(
    results: &[ScenarioResult],
    reqs: &Requirements,
    out: &Path,
) -> std::io::Result<Verdicts> {
    let judgements = judge_all(results, reqs);
    let mut tmp = tempfile::Builder::new()
        .prefix(&format!(".{VERDICTS}.partial-{}-", std::process::id()))
        .tempfile_in(out)?;
    std::io::Write::write_all(&mut tmp, csv_text(reqs, &judgements).as_bytes())?;
    fmi_import::csvio::persist_readable(tmp, &out.join(VERDICTS))?;
    let mut failed: Vec<String> = Vec::new();
    for j in judgements.iter().filter(|j| j.verdict == Verdict::Fail) {
        if !failed.contains(&j.scenario) {
            failed.push(j.scenario.clone());
        }
    }
    Ok((verdict_lines(reqs, &judgements), failed, judgements))
}

/// `<out>/requirements.csv`.
pub fn csv_text(reqs: &Requirements, judgements: &[Judgement]) -> String {
    let mut out = Vec::new();
    {
        let mut w = csv::Writer::from_writer(&mut out);
        let _ = w.write_record([
            "scenario",
            "requirement",
            "text",
            "quantity",
            "statistic",
            "at",
            "value",
            "threshold",
            "verdict",
            "source",
        ]);
        for j in judgements {
            let r = reqs.rows.iter().find(|r| r.id == j.id).expect("judged");
            let value = if j.value.is_nan() {
                String::new()
            } else {
                fmi_import::csvio::py_repr(j.value)
            };
            let _ = w.write_record([
                j.scenario.as_str(),
                r.id.as_str(),
                r.text.as_str(),
                r.quantity.as_str(),
                r.statistic.as_str(),
                j.at.as_str(),
                value.as_str(),
                fmi_import::csvio::py_repr(r.threshold).as_str(),
                j.verdict.as_str(),
                r.source.as_str(),
            ]);
        }
        let _ = w.flush();
    }
    String::from_utf8(out).expect("UTF-8 CSV")
}

/// One line per scenario: how many requirements it passes and which it fails, with the value.
pub fn verdict_lines(reqs: &Requirements, judgements: &[Judgement]) -> String {
    let mut out = String::new();
    let mut scenarios: Vec<&str> = Vec::new();
    for j in judgements {
        if !scenarios.contains(&j.scenario.as_str()) {
            scenarios.push(&j.scenario);
        }
    }
    for name in scenarios {
        let of: Vec<&Judgement> = judgements.iter().filter(|j| j.scenario == name).collect();
        let count = |v: Verdict| of.iter().filter(|j| j.verdict == v).count();
        let failed: Vec<String> = of
            .iter()
            .filter(|j| j.verdict == Verdict::Fail)
            .map(|j| {
                let r = reqs.rows.iter().find(|r| r.id == j.id).expect("judged");
                format!(
                    "{} {} {} = {:.3} > {}",
                    r.id,
                    r.statistic.as_str(),
                    r.quantity.as_str(),
                    j.value,
                    r.threshold
                )
            })
            .collect();
        let _ = writeln!(
            out,
            "requirements: {name}: {} {} pass, {} fail, {} n/a{}",
            if failed.is_empty() { "PASS" } else { "FAIL" },
            count(Verdict::Pass),
            count(Verdict::Fail),
            count(Verdict::NotApplicable),
            if failed.is_empty() {
                String::new()
            } else {
                format!(" ({})", failed.join("; "))
            }
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Requirements, RequirementsError> {
        Requirements::parse(text, Path::new("req.csv"))
    }

    const HEADER: &str = "id,text,quantity,statistic,iteration,threshold,source\n";

    #[test]
    fn the_shipped_table_parses() {
        let file = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../scenarios/requirements.csv"
        );
        let r = Requirements::load(Path::new(file)).unwrap();
        // Table 3-1: alignment 1.1 deg / 1.9 mm, fixation 0.3 deg / 0.6 mm.
        let threshold = |q: Quantity| {
            r.rows
                .iter()
                .find(|x| x.quantity == q)
                .map(|x| x.threshold)
                .unwrap()
        };
        assert_eq!(threshold(Quantity::RotationError), 1.1);
        assert_eq!(threshold(Quantity::TranslationError), 1.9);
        assert_eq!(threshold(Quantity::FixationRotation), 0.3);
        assert_eq!(threshold(Quantity::FixationTranslation), 0.6);
    }

    #[test]
    fn a_bad_table_is_one_line_naming_line_and_column() {
        let cases = [
            (
                format!("{HEADER}R1,x,speed,p95,last,1,T\n"),
                "req.csv:2: column `quantity`: unknown quantity `speed` (known: rotation_error_deg",
            ),
            (
                format!("{HEADER}R1,x,failed_trials,p95,,1,T\n"),
                "req.csv:2: column `statistic`: `p95` is not a statistic of failed_trials (it has: share)",
            ),
            (
                format!("{HEADER}R1,x,rotation_error_deg,p95,first,1,T\n"),
                "req.csv:2: column `iteration`: `first` is neither `last` nor an iteration index",
            ),
            (
                format!("{HEADER}R1,x,rotation_error_deg,p95,last,-1,T\n"),
                "req.csv:2: column `threshold`: `-1` is not a number >= 0",
            ),
            (
                format!("{HEADER}R1,x,failed_trials,share,,0.1,T\nR1,y,failed_trials,share,,0.1,T\n"),
                "req.csv:3: column `id`: `R1` appears twice",
            ),
            (HEADER.to_string(), "req.csv:2: the table has no requirement"),
            (
                "id,text,quantity\n".to_string(),
                "req.csv:1: missing column `statistic`",
            ),
        ];
        for (text, want) in cases {
            let e = parse(&text).unwrap_err().to_string();
            assert!(e.starts_with(want), "{e}\nwanted: {want}");
            assert_eq!(e.lines().count(), 1);
        }
    }
}
