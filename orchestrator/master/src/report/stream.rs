//! Result files written as the trials come, in trial order, one trial at a time: memory stays
//! flat in the number of trials (100,000 trials per scenario and more), for `cradle run` (which
//! reads its trials back from its journal) and `cradle merge` (which reads the shards' record
//! files side by side).
//!
//! What a result needs of all trials at once is kept as running sums (the RMS values, means,
//! counts, in the trials' order, so their bits are those of summing a slice) or as
//! [`Samples`]: the values whose order statistics summary.csv and the plots report (medians,
//! 95th percentiles, quartiles), which move to an anonymous temporary file beyond a few
//! thousand values and are selected from it exactly.

use std::fs::File;
use std::io::{BufWriter, Read as _, Seek as _, SeekFrom, Write as _};
use std::path::{Path, PathBuf};

use crate::observer::{IterationSummary, TrialExtras, TrialOutcome, TrialRecord};
use crate::scenario::Scenario;

/// Values kept in memory before they move to a temporary file.
const SPILL: usize = 8192;

/// The values of one statistic (e.g. every 3D rotational error of one iteration, over trials
/// and ROIs), in memory up to [`SPILL`] values and then in an anonymous temporary file (in
/// the run's private TMPDIR; the system removes it when it is closed, however the process
/// ends). Their order statistics are exact: the same bits as sorting them.
pub struct Samples {
    memory: Vec<f64>,
    file: Option<BufWriter<File>>,
    spilled: usize,
    spill_at: usize,
    finite: usize,
    max_finite: f64,
}

impl Default for Samples {
    fn default() -> Self {
        Samples::spilling_at(SPILL)
    }
}

/// `x`'s place in the total order of [`f64::total_cmp`], as an unsigned integer.
fn key(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 {
        !b
    } else {
        b | 1 << 63
    }
}

fn unkey(k: u64) -> f64 {
    f64::from_bits(if k >> 63 == 1 { k & !(1 << 63) } else { !k })
}

/// Percentile `p` (0..=100) of `n` values by linear interpolation between the order
/// statistics `rank(lo)` and `rank(hi)` (numpy's "linear" method, as
/// [`crate::observer::percentile`]): the ranks it needs, and the value from them.
fn percentile_ranks(n: usize, p: f64) -> (usize, usize, f64) {
    let h = (n - 1) as f64 * p / 100.0;
    (h.floor() as usize, h.ceil() as usize, h)
}

impl Samples {
    /// Samples that move to a file once they hold `n` values.
    pub fn spilling_at(n: usize) -> Samples {
        Samples {
            memory: Vec::new(),
            file: None,
            spilled: 0,
            spill_at: n.max(1),
            finite: 0,
            max_finite: f64::NEG_INFINITY,
        }
    }

    /// Samples that never leave memory (a study that keeps its records anyway).
    pub fn in_memory() -> Samples {
        Samples::spilling_at(usize::MAX)
    }

    pub fn push(&mut self, x: f64) -> std::io::Result<()> {
        if x.is_finite() {
            self.finite += 1;
            self.max_finite = self.max_finite.max(x);
        }
        self.memory.push(x);
        if self.memory.len() >= self.spill_at {
            let file = match &mut self.file {
                Some(f) => f,
                None => self
                    .file
                    .insert(BufWriter::with_capacity(1 << 16, tempfile::tempfile()?)),
            };
            for v in &self.memory {
                file.write_all(&v.to_le_bytes())?;
            }
            self.spilled += self.memory.len();
            self.memory.clear();
        }
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.spilled + self.memory.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The largest finite value, if there is one.
    pub fn max_finite(&self) -> Option<f64> {
        (self.finite > 0).then_some(self.max_finite)
    }

    /// Calls `f` with every value, a chunk at a time, in the order they were pushed.
    fn for_each(&mut self, mut f: impl FnMut(&[f64])) -> std::io::Result<()> {
        if let Some(w) = &mut self.file {
            w.flush()?;
            let file = w.get_mut();
            file.seek(SeekFrom::Start(0))?;
            let mut bytes = vec![0u8; 8 * SPILL];
            let mut chunk = Vec::with_capacity(SPILL);
            let mut left = self.spilled * 8;
            while left > 0 {
                let n = left.min(bytes.len());
                file.read_exact(&mut bytes[..n])?;
                chunk.clear();
                chunk.extend(
                    bytes[..n]
                        .chunks_exact(8)
                        .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes"))),
                );
                f(&chunk);
                left -= n;
            }
            file.seek(SeekFrom::End(0))?;
        }
        f(&self.memory);
        Ok(())
    }

    /// The values of 0-based ranks `ranks` (each < len) in the order of [`f64::total_cmp`].
    /// In memory: sorted. From the file: a radix selection, 16 bits of the order key per pass
    /// over the file, four passes, 256 KiB of counts per rank.
    pub fn ranks(&mut self, ranks: &[usize]) -> std::io::Result<Vec<f64>> {
        if self.file.is_none() {
            let mut s = self.memory.clone();
            s.sort_by(|a, b| a.total_cmp(b));
            return Ok(ranks.iter().map(|&k| s[k]).collect());
        }
        const BINS: usize = 1 << 16;
        let mut prefix = vec![0u64; ranks.len()];
        let mut rank = ranks.to_vec();
        for pass in 0..4 {
            let shift = 48 - 16 * pass;
            // The key bits chosen by the earlier passes.
            let high = if pass == 0 { 0 } else { !0u64 << (shift + 16) };
            let mut counts = vec![0u64; BINS * ranks.len()];
            self.for_each(|chunk| {
                for &x in chunk {
                    let k = key(x);
                    for (j, p) in prefix.iter().enumerate() {
                        if k & high == *p {
                            counts[j * BINS + ((k >> shift) & 0xffff) as usize] += 1;
                        }
                    }
                }
            })?;
            for j in 0..ranks.len() {
                let c = &counts[j * BINS..(j + 1) * BINS];
                let mut d = 0;
                while rank[j] as u64 >= c[d] {
                    rank[j] -= c[d] as usize;
                    d += 1;
                }
                prefix[j] |= (d as u64) << shift;
            }
        }
        Ok(prefix.into_iter().map(unkey).collect())
    }

    /// Percentiles `ps` (0..=100), as [`crate::observer::percentile`]: NaN if there is no value.
    pub fn percentiles(&mut self, ps: &[f64]) -> std::io::Result<Vec<f64>> {
        let n = self.len();
        if n == 0 {
            return Ok(vec![f64::NAN; ps.len()]);
        }
        let at: Vec<(usize, usize, f64)> = ps.iter().map(|&p| percentile_ranks(n, p)).collect();
        let wanted: Vec<usize> = at.iter().flat_map(|&(lo, hi, _)| [lo, hi]).collect();
        let v = self.ranks(&wanted)?;
        Ok(at
            .iter()
            .enumerate()
            .map(|(j, &(lo, _, h))| {
                let (a, b) = (v[2 * j], v[2 * j + 1]);
                a + (h - lo as f64) * (b - a)
            })
            .collect())
    }

    /// The exceedance curve of the finite values, P(value > x), at `bins + 1` points evenly
    /// spaced on [0, xmax] (Fig. 7-4); empty if no value is finite.
    pub fn exceedance(&mut self, xmax: f64, bins: usize) -> std::io::Result<Vec<(f64, f64)>> {
        if self.finite == 0 {
            return Ok(Vec::new());
        }
        // above[b]: how many values exceed x_b = xmax b / bins; a value x exceeds the first
        // ceil(x bins / xmax) grid points.
        let mut step = vec![0i64; bins + 2];
        self.for_each(|chunk| {
            for &x in chunk.iter().filter(|x| x.is_finite()) {
                let c = (x * bins as f64 / xmax)
                    .ceil()
                    .clamp(0.0, (bins + 1) as f64) as usize;
                step[0] += 1;
                step[c] -= 1;
            }
        })?;
        let n = self.finite as f64;
        let mut above = 0i64;
        Ok((0..=bins)
            .map(|b| {
                above += step[b];
                (xmax * b as f64 / bins as f64, above as f64 / n)
            })
            .collect())
    }
}

/// The statistics of one (fraction, iteration) as trials come ([`crate::observer::summarise`]).
#[derive(Default)]
struct Group {
    trials: usize,
    success: usize,
    force_sum: f64,
    loop_sum: f64,
    loop_max: u32,
    rotation: Samples,
    translation: Samples,
    rotation_sq: f64,
    translation_sq: f64,
    rotation_1d_sq: [f64; 3],
    translation_1d_sq: [f64; 3],
}

impl Group {
    fn new(samples: fn() -> Samples) -> Group {
        // Sums start at -0.0, as `Iterator::sum` of f64 does.
        Group {
            force_sum: -0.0,
            loop_sum: -0.0,
            rotation: samples(),
            translation: samples(),
            rotation_sq: -0.0,
            translation_sq: -0.0,
            rotation_1d_sq: [-0.0; 3],
            translation_1d_sq: [-0.0; 3],
            ..Default::default()
        }
    }
}

fn rms_of(sum_sq: f64, n: usize) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        (sum_sq / n as f64).sqrt()
    }
}

/// summary.csv's statistics per (fraction, iteration), from the successful trials as they come.
pub struct SummaryAcc {
    fractions: u32,
    iterations: u32,
    groups: Vec<Group>,
}

/// Points (x, P(value > x)) of an exceedance curve.
pub type Curve = Vec<(f64, f64)>;

/// The box of one box plot (Fig. 7-3) and what its panel needs.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxStats {
    /// How many values.
    pub n: usize,
    /// The lower quartile, median and upper quartile.
    pub quartiles: [f64; 3],
    pub p95: f64,
    pub max_finite: Option<f64>,
}

/// What the plots of one scenario are drawn from: per iteration of the last fraction the
/// rotational and translational error boxes, and the exceedance curves of the iterations
/// Fig. 7-4 shows.
#[derive(Debug, Clone, PartialEq)]
pub struct PlotData {
    pub boxes: Vec<[BoxStats; 2]>,
    /// Per iteration shown: its rotational and translational curves.
    pub exceedance: Vec<(u32, [Curve; 2])>,
    /// The x axes' ends.
    pub xmax: [f64; 2],
}

/// Points of each exceedance curve.
const EXCEEDANCE_BINS: usize = 1000;

impl SummaryAcc {
    pub fn new(s: &Scenario) -> SummaryAcc {
        SummaryAcc::with_samples(s, Samples::default)
    }

    /// Keeping every value in memory ([`crate::observer::summarise`] of a slice).
    pub fn in_memory(s: &Scenario) -> SummaryAcc {
        SummaryAcc::with_samples(s, Samples::in_memory)
    }

    fn with_samples(s: &Scenario, samples: fn() -> Samples) -> SummaryAcc {
        SummaryAcc {
            fractions: s.fractions,
            iterations: s.iterations,
            groups: (0..s.fractions * s.iterations)
                .map(|_| Group::new(samples))
                .collect(),
        }
    }

    /// Adds a trial (the next one in trial order); a failed trial is left out.
    pub fn push(&mut self, s: &Scenario, t: &TrialRecord) -> std::io::Result<()> {
        if !t.ok() {
            return Ok(());
        }
        for fraction in 0..self.fractions {
            for i in 0..self.iterations {
                let Some(r) = t.at(fraction, i) else { continue };
                let g = &mut self.groups[(fraction * self.iterations + i) as usize];
                g.trials += 1;
                for roi in &r.rois {
                    let rot = roi.rotation_error().to_degrees();
                    let tra = roi.translation_error() * 1e3;
                    g.rotation.push(rot)?;
                    g.translation.push(tra)?;
                    g.rotation_sq += rot * rot;
                    g.translation_sq += tra * tra;
                    for a in 0..3 {
                        let (x, y) = (roi.truth[a].to_degrees(), roi.truth[3 + a] * 1e3);
                        g.rotation_1d_sq[a] += x * x;
                        g.translation_1d_sq[a] += y * y;
                    }
                }
                if r.rois.iter().all(|roi| roi.within(s)) {
                    g.success += 1;
                }
                g.force_sum += r.mean_force();
                g.loop_sum += r.loop_iterations as f64;
                g.loop_max = g.loop_max.max(r.loop_iterations);
            }
        }
        Ok(())
    }

    /// One row per (fraction, iteration).
    pub fn summary(&mut self) -> std::io::Result<Vec<IterationSummary>> {
        let mut out = Vec::with_capacity(self.groups.len());
        for (k, g) in self.groups.iter_mut().enumerate() {
            let rot = g.rotation.percentiles(&[50.0, 95.0])?;
            let tra = g.translation.percentiles(&[50.0, 95.0])?;
            let values = g.rotation.len();
            let n = g.trials;
            let per_trial = |sum: f64| if n == 0 { f64::NAN } else { sum / n as f64 };
            out.push(IterationSummary {
                fraction: k as u32 / self.iterations,
                iteration: k as u32 % self.iterations,
                trials: n,
                rotation_median_deg: rot[0],
                rotation_rms_deg: rms_of(g.rotation_sq, values),
                rotation_p95_deg: rot[1],
                translation_median_mm: tra[0],
                translation_rms_mm: rms_of(g.translation_sq, values),
                translation_p95_mm: tra[1],
                rotation_rms_1d_deg: g.rotation_1d_sq.map(|x| rms_of(x, values)),
                translation_rms_1d_mm: g.translation_1d_sq.map(|x| rms_of(x, values)),
                success_share: per_trial(g.success as f64),
                mean_force_n: per_trial(g.force_sum),
                mean_loop_iterations: per_trial(g.loop_sum),
                max_loop_iterations: g.loop_max,
            });
        }
        Ok(out)
    }

    /// The plots' data: the last fraction's iterations.
    pub fn plot_data(&mut self) -> std::io::Result<PlotData> {
        let n = self.iterations;
        let last = (self.fractions - 1) * n;
        let groups = &mut self.groups[last as usize..(last + n) as usize];
        let mut boxes = Vec::with_capacity(groups.len());
        for g in groups.iter_mut() {
            let stats = |s: &mut Samples| -> std::io::Result<BoxStats> {
                let q = s.percentiles(&[25.0, 50.0, 75.0, 95.0])?;
                Ok(BoxStats {
                    n: s.len(),
                    quartiles: [q[0], q[1], q[2]],
                    p95: q[3],
                    max_finite: s.max_finite(),
                })
            };
            boxes.push([stats(&mut g.rotation)?, stats(&mut g.translation)?]);
        }
        // Fig. 7-4: after the first correction and after the last one.
        let iters: Vec<u32> = if n > 2 { vec![1, n - 1] } else { vec![n - 1] };
        let mut xmax = [1e-3f64; 2];
        for &i in &iters {
            let g = &groups[i as usize];
            for (m, s) in xmax.iter_mut().zip([&g.rotation, &g.translation]) {
                if let Some(x) = s.max_finite() {
                    *m = m.max(x);
                }
            }
        }
        let xmax = xmax.map(|x| x * 1.05);
        let mut exceedance = Vec::new();
        for &i in &iters {
            let g = &mut groups[i as usize];
            exceedance.push((
                i,
                [
                    g.rotation.exceedance(xmax[0], EXCEEDANCE_BINS)?,
                    g.translation.exceedance(xmax[1], EXCEEDANCE_BINS)?,
                ],
            ));
        }
        Ok(PlotData {
            boxes,
            exceedance,
            xmax,
        })
    }
}

/// What run.json and the stdout table need of the trials: counts, the failed trials and
/// fractions with their causes, and the fixation test's RMS (Table 7-4).
#[derive(Debug, Clone)]
pub struct Tally {
    pub total: usize,
    pub failed: usize,
    failed_trials: Vec<serde_json::Value>,
    failed_fractions: Vec<serde_json::Value>,
    fixation_rotation_sq: f64,
    fixation_translation_sq: f64,
    fixation_trials: usize,
}

impl Default for Tally {
    fn default() -> Self {
        Tally {
            total: 0,
            failed: 0,
            failed_trials: Vec::new(),
            failed_fractions: Vec::new(),
            fixation_rotation_sq: -0.0,
            fixation_translation_sq: -0.0,
            fixation_trials: 0,
        }
    }
}

impl Tally {
    /// The tally of trials in memory.
    pub fn of(trials: &[TrialRecord], extras: &[TrialExtras]) -> Tally {
        let mut t = Tally::default();
        for (r, e) in trials.iter().zip(extras) {
            t.push(r, e);
        }
        t
    }

    pub fn push(&mut self, t: &TrialRecord, e: &TrialExtras) {
        self.total += 1;
        let cause = |f: &Option<crate::outcome::Failure>| f.as_ref().map(|f| f.to_string());
        if let TrialOutcome::Failed(m) = &t.outcome {
            self.failed += 1;
            self.failed_trials.push(
                serde_json::json!({"trial": t.trial, "reason": m, "cause": cause(&e.failure)}),
            );
        }
        for (f, m, c) in &e.failed_fractions {
            self.failed_fractions.push(
                serde_json::json!({"trial": t.trial, "fraction": f, "reason": m, "cause": cause(c)}),
            );
        }
        // Table 7-4: per successful trial the worst of its senses.
        if t.ok() && !e.fixation.is_empty() {
            let r = e
                .fixation
                .iter()
                .map(|f| f.rotation_1d())
                .fold(0.0, f64::max)
                .to_degrees();
            let x = e
                .fixation
                .iter()
                .map(|f| f.translation_1d())
                .fold(0.0, f64::max)
                * 1e3;
            self.fixation_rotation_sq += r * r;
            self.fixation_translation_sq += x * x;
            self.fixation_trials += 1;
        }
    }

    /// The failed trials: `{"trial": k, "reason": "..."}` each, as run.json lists them.
    pub fn failed_trials(&self) -> &[serde_json::Value] {
        &self.failed_trials
    }

    /// Table 7-4: the RMS over successful trials of each one's worst 1D rotation (deg) and
    /// translation (mm) under the fixation moment, and how many trials.
    pub fn fixation(&self) -> (f64, f64, usize) {
        let n = self.fixation_trials;
        (
            rms_of(self.fixation_rotation_sq, n),
            rms_of(self.fixation_translation_sq, n),
            n,
        )
    }

    /// The parts of run.json that come from the trials: their count, the failed trials and
    /// fractions, and the fixation summary.
    pub fn write_json(&self, json: &mut serde_json::Value, s: &Scenario) {
        json["trials"] = self.total.into();
        json["failed_trials"] = self.failed_trials.clone().into();
        json["failed_fractions"] = self.failed_fractions.clone().into();
        json["fixation"] = match s.fixation {
            None => serde_json::Value::Null,
            Some(f) => {
                let (rot, tra, n) = self.fixation();
                serde_json::json!({
                    "moment": f.moment.as_str(),
                    "magnitude_Nm": f.magnitude,
                    "trials": n,
                    "rotation_1d_rms_deg": rot,
                    "translation_1d_rms_mm": tra,
                })
            }
        };
    }
}

/// A CSV file being written in a staging folder.
struct Csv {
    out: BufWriter<File>,
    line: String,
}

impl Csv {
    fn create(dir: &Path, name: &str, header: &str, columns: &[String]) -> std::io::Result<Csv> {
        let mut out = BufWriter::with_capacity(1 << 16, File::create(dir.join(name))?);
        out.write_all(header.as_bytes())?;
        writeln!(out, "{}", columns.join(","))?;
        Ok(Csv {
            out,
            line: String::new(),
        })
    }

    fn finish(mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// A scenario's result files, written as its trials come in trial order: trials.csv,
/// fixation.csv and estimates.csv a row at a time; summary.csv, run.json and the plots at
/// [`ScenarioWriter::finish`].
pub struct ScenarioWriter<'a> {
    dir: PathBuf,
    s: &'a Scenario,
    header: &'a str,
    n_forces: usize,
    trials: Csv,
    fixation: Option<Csv>,
    estimates: Option<Csv>,
    summary: SummaryAcc,
    pub tally: Tally,
    kept: Option<(Vec<TrialRecord>, Vec<TrialExtras>)>,
}

/// What [`ScenarioWriter::finish`] gives back.
pub struct Written {
    pub summary: Vec<IterationSummary>,
    pub tally: Tally,
    /// The records, if the writer was asked to keep them.
    pub kept: Option<(Vec<TrialRecord>, Vec<TrialExtras>)>,
}

impl<'a> ScenarioWriter<'a> {
    /// Starts the files of scenario `s` in `dir`; `header` is the `#` provenance lines of every
    /// CSV file. With `keep`, the records are also kept (for `cradle compare`'s analyses).
    pub fn new(
        dir: &Path,
        s: &'a Scenario,
        header: &'a str,
        n_forces: usize,
        estimate_names: &[String],
        keep: bool,
    ) -> std::io::Result<ScenarioWriter<'a>> {
        let trials = Csv::create(dir, "trials.csv", header, &super::trials_header(n_forces))?;
        let fixation = match s.fixation {
            Some(_) => Some(Csv::create(
                dir,
                "fixation.csv",
                header,
                &super::fixation_header(n_forces),
            )?),
            None => None,
        };
        let estimates = if s.fractions > 1 || s.parameter_estimation {
            Some(Csv::create(
                dir,
                "estimates.csv",
                header,
                &super::estimates_header(estimate_names),
            )?)
        } else {
            None
        };
        Ok(ScenarioWriter {
            dir: dir.to_path_buf(),
            s,
            header,
            n_forces,
            trials,
            fixation,
            estimates,
            summary: if keep {
                SummaryAcc::in_memory(s)
            } else {
                SummaryAcc::new(s)
            },
            tally: Tally::default(),
            kept: keep.then(Default::default),
        })
    }

    /// Adds the next trial (in trial order).
    pub fn push(&mut self, t: &TrialRecord, e: &TrialExtras) -> std::io::Result<()> {
        let c = &mut self.trials;
        c.line.clear();
        super::trial_rows(&mut c.line, t, self.n_forces);
        c.out.write_all(c.line.as_bytes())?;
        if let Some(c) = &mut self.fixation {
            c.line.clear();
            super::fixation_rows(&mut c.line, t, e, self.n_forces);
            c.out.write_all(c.line.as_bytes())?;
        }
        if let Some(c) = &mut self.estimates {
            c.line.clear();
            super::estimate_rows(&mut c.line, self.s, t, e);
            c.out.write_all(c.line.as_bytes())?;
        }
        self.summary.push(self.s, t)?;
        self.tally.push(t, e);
        if let Some((trials, extras)) = &mut self.kept {
            trials.push(t.clone());
            extras.push(e.clone());
        }
        Ok(())
    }

    /// Writes summary.csv, run.json (`json`, completed with the tally) and, if `plots`, the
    /// plots; closes the files.
    pub fn finish(
        mut self,
        mut json: serde_json::Value,
        plots: Option<super::DrawPlots>,
    ) -> Result<Written, super::RunError> {
        let dir = self.dir.clone();
        let io = |e| super::RunError::Io {
            path: dir.clone(),
            source: e,
        };
        self.trials.finish().map_err(io)?;
        for c in [self.fixation.take(), self.estimates.take()]
            .into_iter()
            .flatten()
        {
            c.finish().map_err(io)?;
        }
        let summary = self.summary.summary().map_err(io)?;
        let mut buf = Vec::new();
        super::write_summary(&mut buf, self.header, &summary).map_err(io)?;
        super::write_file(&self.dir, "summary.csv", &buf).map_err(io)?;
        self.tally.write_json(&mut json, self.s);
        let text = serde_json::to_string_pretty(&json).expect("json") + "\n";
        super::write_file(&self.dir, "run.json", text.as_bytes()).map_err(io)?;
        if let Some(draw) = plots {
            let data = self.summary.plot_data().map_err(io)?;
            draw(&self.dir, self.s, &data, &summary).map_err(|(name, message)| {
                super::RunError::Plot {
                    scenario: self.s.name.clone(),
                    name,
                    message,
                }
            })?;
        }
        Ok(Written {
            summary,
            tally: self.tally,
            kept: self.kept,
        })
    }
}

/// A shard's record file ([`crate::shard::write_records`]), written as its trials come.
pub struct RecordsWriter {
    out: BufWriter<File>,
    text: String,
    pub tally: Tally,
}

impl RecordsWriter {
    pub fn create(
        path: &Path,
        reference: Option<&crate::algorithm::RunReference>,
    ) -> std::io::Result<RecordsWriter> {
        let mut out = BufWriter::with_capacity(1 << 16, File::create(path)?);
        out.write_all(crate::shard::reference_line(reference).as_bytes())?;
        Ok(RecordsWriter {
            out,
            text: String::new(),
            tally: Tally::default(),
        })
    }

    pub fn push(&mut self, t: &TrialRecord, e: &TrialExtras) -> std::io::Result<()> {
        self.text.clear();
        crate::shard::push_trial(&mut self.text, t, e);
        self.out.write_all(self.text.as_bytes())?;
        self.tally.push(t, e);
        Ok(())
    }

    pub fn finish(mut self) -> std::io::Result<Tally> {
        self.out.flush()?;
        Ok(self.tally)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Values with ties, both signs, zeros of both signs, infinities and NaN.
    fn awkward(n: usize, seed: u64) -> Vec<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|i| match i % 97 {
                0 => f64::NAN,
                1 => -0.0,
                2 => 0.0,
                3 => f64::INFINITY,
                4 => f64::NEG_INFINITY,
                5..=20 => (rng.gen_range(0..5) as f64) * 0.25,
                _ => rng.gen_range(-3.0..7.0f64).powi(3),
            })
            .collect()
    }

    #[test]
    fn order_statistics_from_the_file_are_those_of_sorting() {
        // The independent implementation: sort by total_cmp and index (observer::percentile).
        for (n, spill) in [(1, 1), (2, 1), (1000, 7), (20_000, 8192), (5_003, 64)] {
            let v = awkward(n, n as u64);
            let mut s = Samples::spilling_at(spill);
            for &x in &v {
                s.push(x).unwrap();
            }
            assert_eq!(s.len(), n);
            assert!(n < spill || s.file.is_some());
            let mut sorted = v.clone();
            sorted.sort_by(|a, b| a.total_cmp(b));
            let ks: Vec<usize> = [0, n / 3, n / 2, n - 1, (n * 19) / 20].to_vec();
            let got = s.ranks(&ks).unwrap();
            for (k, g) in ks.iter().zip(&got) {
                assert_eq!(g.to_bits(), sorted[*k].to_bits(), "n {n} rank {k}");
            }
            // Percentiles as observer::percentile computes them, bit for bit.
            let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
            let mut f = Samples::spilling_at(spill);
            for &x in &finite {
                f.push(x).unwrap();
            }
            let ps = [0.0, 25.0, 50.0, 75.0, 95.0, 100.0];
            let got = f.percentiles(&ps).unwrap();
            for (p, g) in ps.iter().zip(got) {
                let want = crate::observer::percentile(&finite, *p);
                assert_eq!(g.to_bits(), want.to_bits(), "n {n} p {p}");
            }
            // Values keep coming after a read.
            s.push(1.5).unwrap();
            assert_eq!(s.len(), n + 1);
        }
    }

    #[test]
    fn the_exceedance_curve_counts_the_values_above_each_point() {
        // By hand: 1, 2, 3, 4 on [0, 4] in 4 bins: P(> 0) = 1, P(> 1) = 3/4, ..., P(> 4) = 0;
        // NaN is left out, as the plot does.
        let mut s = Samples::spilling_at(2);
        for x in [3.0, 1.0, f64::NAN, 4.0, 2.0] {
            s.push(x).unwrap();
        }
        let curve = s.exceedance(4.0, 4).unwrap();
        assert_eq!(
            curve,
            vec![(0.0, 1.0), (1.0, 0.75), (2.0, 0.5), (3.0, 0.25), (4.0, 0.0)]
        );
        assert_eq!(s.max_finite(), Some(4.0));
        assert!(Samples::default().exceedance(1.0, 4).unwrap().is_empty());
    }

    /// Synthetic records of a two-fraction, three-iteration scenario: two ROIs, random poses,
    /// trial 3 failed, trial 5 stopping after its first iteration of fraction 1.
    fn records() -> (Scenario, Vec<TrialRecord>) {
        use crate::observer::{IterationRecord, RoiRecord};
        let mut s = crate::scenario::thesis_row("two_roi_fc_ob");
        s.fractions = 2;
        s.iterations = 3;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut pose = |scale: f64| -> [f64; 6] {
            std::array::from_fn(|a| {
                scale * rng.gen_range(-1.0..1.0) * if a < 3 { 0.02 } else { 0.003 }
            })
        };
        let trials = (0..300u32)
            .map(|k| {
                let mut iterations = Vec::new();
                for fraction in 0..2 {
                    let n = if k == 5 && fraction == 1 { 1 } else { 3 };
                    for iteration in 0..n {
                        let scale = 1.0 / f64::from(iteration + 1);
                        iterations.push(IterationRecord {
                            fraction,
                            iteration,
                            rois: [crate::scenario::Roi::Body, crate::scenario::Roi::Skull]
                                .into_iter()
                                .map(|roi| RoiRecord {
                                    roi,
                                    truth: pose(scale),
                                    measured: pose(scale),
                                    valid: true,
                                })
                                .collect(),
                            forces: (0..8).map(|i| 10.0 + f64::from(i) + scale).collect(),
                            loop_iterations: 1 + (k + iteration) % 5,
                            status: None,
                            stability_margin: None,
                        });
                    }
                }
                TrialRecord {
                    trial: k,
                    seed: u64::from(k),
                    body_offsets: vec![[0.0; 6]; 2],
                    iterations,
                    outcome: if k == 3 {
                        TrialOutcome::Failed("x".into())
                    } else {
                        TrialOutcome::Ok
                    },
                }
            })
            .collect();
        (s, trials)
    }

    #[test]
    fn a_summary_from_spilled_samples_is_the_summary_from_memory() {
        // The same records through samples that spill every 7 values (radix selection from
        // the file) and through samples in memory (sorting): the same bits in every
        // statistic and in the plots' data.
        let (s, trials) = records();
        let mut spilled = SummaryAcc::with_samples(&s, || Samples::spilling_at(7));
        let mut memory = SummaryAcc::in_memory(&s);
        for t in &trials {
            spilled.push(&s, t).unwrap();
            memory.push(&s, t).unwrap();
        }
        assert!(spilled.groups.iter().all(|g| g.rotation.file.is_some()));
        let (a, b) = (spilled.summary().unwrap(), memory.summary().unwrap());
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
        assert_eq!(a.len(), 6);
        // 299 successful trials in each group; trial 5's last iteration of fraction 1 stands
        // for the iterations it did not run (TrialRecord::at).
        assert!(a.iter().all(|r| r.trials == 299));
        assert_eq!(spilled.plot_data().unwrap(), memory.plot_data().unwrap());
    }
}
