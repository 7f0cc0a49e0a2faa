//! What the result files of a run show, for the rows and the cause column: the summaries of
//! a scenario, its failures, the sensitivity table, the stability of the equilibria and the
//! survivors' body offsets. Table 7-2 taken apart is [`breakdown`], the typed causes of the
//! failures [`failures`], and the monolithic re-runs (the same models without FMI)
//! [`monolithic`].

pub mod breakdown;
pub mod failures;
pub mod monolithic;

use master::observer::{fixation_summary, IterationSummary, TrialRecord};
use master::report::ScenarioResult;
use master::scenario::FixationMoment;

/// One variant of the contact model (a pair of rows `align_<variant>`, `fix_<variant>` of
/// the sensitivity table): the headline figures of the contact model.
#[derive(Debug, Clone, PartialEq)]
pub struct SensitivityRow {
    pub variant: String,
    /// The contact law, friction coefficient mu, k_t scale, CC-free placement, thesis' back.
    pub contact: &'static str,
    pub friction: f64,
    pub stiffness_scale: f64,
    pub cc_free: bool,
    pub thesis_back: bool,
    /// Table 7-2 w/ FC after one correction (the `align_` row): 1D RMS rotation LR (deg) and
    /// translation CC (mm); Fig. 7-3's 95th percentiles of the 3D errors (deg, mm).
    pub lr_rotation: f64,
    pub cc_translation: f64,
    pub p95_rotation: f64,
    pub p95_translation: f64,
    /// Table 7-4 extension (the `fix_` row): rotation deg, translation mm; NaN if no trial
    /// completed the test.
    pub extension_rotation: f64,
    pub extension_translation: f64,
    /// Failed trials over both rows, and trials run.
    pub failed: usize,
    pub trials: usize,
}

/// The rows of the sensitivity table: every `align_<variant>` scenario of `results` with its
/// `fix_<variant>` (if any), in table order.
pub fn sensitivity_rows(results: &[ScenarioResult]) -> Vec<SensitivityRow> {
    results
        .iter()
        .filter_map(|a| {
            let variant = a.scenario.name.strip_prefix("align_")?;
            let fix = results
                .iter()
                .find(|r| r.scenario.name == format!("fix_{variant}"));
            let after = summary(std::slice::from_ref(a), &a.scenario.name, 1);
            let (ext_rot, ext_tra) = fix.map_or((f64::NAN, f64::NAN), |f| {
                let (rot, tra, n) = fixation_summary(&f.trials, &f.extras);
                if n == 0 {
                    (f64::NAN, f64::NAN)
                } else {
                    (rot, tra)
                }
            });
            let rows = std::iter::once(a).chain(fix);
            let failed = rows
                .clone()
                .map(|r| r.trials.iter().filter(|t| !t.ok()).count())
                .sum();
            let trials = rows.map(|r| r.trials.len()).sum();
            let s = &a.scenario;
            Some(SensitivityRow {
                variant: variant.to_string(),
                contact: s.contact.law.as_str(),
                friction: s.contact.friction,
                stiffness_scale: s.contact.stiffness_scale,
                cc_free: s.anatomy.cc_free,
                thesis_back: s.anatomy.thesis_back,
                lr_rotation: after.map_or(f64::NAN, |x| x.rotation_rms_1d_deg[0]),
                cc_translation: after.map_or(f64::NAN, |x| x.translation_rms_1d_mm[1]),
                p95_rotation: after.map_or(f64::NAN, |x| x.rotation_p95_deg),
                p95_translation: after.map_or(f64::NAN, |x| x.translation_p95_mm),
                extension_rotation: ext_rot,
                extension_translation: ext_tra,
                failed,
                trials,
            })
        })
        .collect()
}

pub(crate) fn summary<'a>(
    results: &'a [ScenarioResult],
    name: &str,
    iteration: u32,
) -> Option<&'a IterationSummary> {
    results
        .iter()
        .find(|r| r.scenario.name == name)?
        .summary
        .iter()
        .find(|s| {
            s.iteration == iteration
                && s.fraction + 1
                    == results
                        .iter()
                        .find(|r| r.scenario.name == name)
                        .map_or(1, |r| r.scenario.fractions)
        })
}

/// Table 7-2's six 1D RMS components of a summary row: rotation LR CC AP (deg), translation
/// LR CC AP (mm).
pub fn components_1d(s: &IterationSummary) -> [f64; 6] {
    let (a, b) = (s.rotation_rms_1d_deg, s.translation_rms_1d_mm);
    [a[0], a[1], a[2], b[0], b[1], b[2]]
}

/// Relative difference |ours - thesis| / |thesis|.
pub fn relative_difference(thesis: f64, ours: f64) -> f64 {
    (ours - thesis).abs() / thesis.abs()
}

/// (failed, trials) of scenario `name`, if it ran.
pub(crate) fn failures(results: &[ScenarioResult], name: &str) -> Option<(usize, usize)> {
    let r = results.iter().find(|r| r.scenario.name == name)?;
    Some((r.trials.iter().filter(|t| !t.ok()).count(), r.trials.len()))
}

/// Mean over fractions of the 3D RMS errors (deg, mm) after the last iteration of each.
pub(crate) fn mean_last_iteration(r: &ScenarioResult) -> Option<(f64, f64)> {
    let last: Vec<&IterationSummary> = r
        .summary
        .iter()
        .filter(|s| s.iteration + 1 == r.scenario.iterations && s.trials > 0)
        .collect();
    if last.len() < r.scenario.fractions as usize || last.is_empty() {
        return None;
    }
    let n = last.len() as f64;
    Some((
        last.iter().map(|s| s.rotation_rms_deg).sum::<f64>() / n,
        last.iter().map(|s| s.translation_rms_mm).sum::<f64>() / n,
    ))
}

/// RMS of `f` over the successful (`ok`) or failed trials' first-fraction body offsets.
pub(crate) fn offset_rms(
    trials: &[TrialRecord],
    ok: bool,
    f: impl Fn(&[f64; 6]) -> f64,
) -> (f64, usize) {
    let v: Vec<f64> = trials
        .iter()
        .filter(|t| t.ok() == ok)
        .filter_map(|t| t.body_offsets.first().map(&f))
        .collect();
    (master::observer::rms(&v), v.len())
}

/// Stability of the plant's equilibria: per scenario, how many of the equilibria
/// recorded (the start of each fraction and after each correction, every trial; the
/// anatomy's `stability_margin`, the smallest Hessian eigenvalue of the total potential) are
/// strict minima (margin > 0): (scenario, minima, recorded, smallest margin). Scenarios
/// whose anatomy has no `stability_margin` are left out.
pub fn stability(results: &[ScenarioResult]) -> Vec<(String, usize, usize, f64)> {
    results
        .iter()
        .filter_map(|r| {
            let margins: Vec<f64> = r
                .trials
                .iter()
                .flat_map(|t| t.iterations.iter().filter_map(|it| it.stability_margin))
                .collect();
            if margins.is_empty() {
                return None;
            }
            let minima = margins.iter().filter(|m| **m > 0.0).count();
            let smallest = margins.iter().copied().fold(f64::INFINITY, f64::min);
            Some((r.scenario.name.clone(), minima, margins.len(), smallest))
        })
        .collect()
}

/// The moment types and magnitudes of the fixation scenarios among `results`.
pub fn fixation_moments(results: &[ScenarioResult]) -> Vec<(FixationMoment, f64)> {
    results
        .iter()
        .filter_map(|r| r.scenario.fixation.map(|f| (f.moment, f.magnitude)))
        .collect()
}
