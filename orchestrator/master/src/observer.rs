//! The observer: what the master records of each trial, and the error measures of thesis
//! Section 7-5-2 computed from it.
//!
//! A [`TrialRecord`] holds, per correction iteration, each aligned ROI's true pose (the
//! anatomy's output: the ROI's deviation from its planned pose) and measured pose (the
//! X-ray's output), the clamping forces, the loop iterations used and the controller's
//! status. The alignment error of a ROI is its true pose: the 3D rotational error is the
//! norm of the rotation components, the 3D translational error that of the translation
//! components (Appendix B-3, Eq. B-1), the 1D errors are the components themselves.

use crate::scenario::{FixationMoment, Roi, Scenario};

/// One ROI in one iteration. Poses `[rx, ry, rz, tx, ty, tz]` in rad and m.
#[derive(Debug, Clone, PartialEq)]
pub struct RoiRecord {
    pub roi: Roi,
    pub truth: [f64; 6],
    pub measured: [f64; 6],
    pub valid: bool,
}

/// The norm of three components.
pub fn norm3(v: &[f64]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

impl RoiRecord {
    /// 3D rotational alignment error, rad (Eq. B-1 on the rotation components).
    pub fn rotation_error(&self) -> f64 {
        norm3(&self.truth[0..3])
    }

    /// 3D translational alignment error, m (Eq. B-1 on the translation components).
    pub fn translation_error(&self) -> f64 {
        norm3(&self.truth[3..6])
    }

    /// Whether the measured pose is within the scenario's tolerances (the `aligned` stop
    /// rule: it sees only what the X-ray shows).
    pub fn measured_within(&self, s: &Scenario) -> bool {
        self.valid
            && norm3(&self.measured[0..3]) <= s.rotation_tolerance
            && norm3(&self.measured[3..6]) <= s.translation_tolerance
    }

    /// Whether the true pose is within the tolerances (the success share of Fig. 7-3).
    pub fn within(&self, s: &Scenario) -> bool {
        self.rotation_error() <= s.rotation_tolerance
            && self.translation_error() <= s.translation_tolerance
    }
}

/// One correction iteration of a trial.
#[derive(Debug, Clone, PartialEq)]
pub struct IterationRecord {
    pub fraction: u32,
    pub iteration: u32,
    pub rois: Vec<RoiRecord>,
    /// Force of each membrane (loop member), N, after the step.
    pub forces: Vec<f64>,
    /// Tries the algebraic loop needed in this step.
    pub loop_iterations: u32,
    /// The controller's `status` output, if it has one.
    pub status: Option<i64>,
    /// The anatomy's `stability_margin` output, if it has one: the smallest eigenvalue of
    /// the Hessian of the total potential at the equilibrium after the step (N/m and N m/rad
    /// mixed, as the coordinates q are m and rad). Positive: a strict minimum.
    pub stability_margin: Option<f64>,
}

impl IterationRecord {
    /// Mean clamping force of the membranes, N (Fig. 7-8's clamping force).
    pub fn mean_force(&self) -> f64 {
        if self.forces.is_empty() {
            return f64::NAN;
        }
        self.forces.iter().sum::<f64>() / self.forces.len() as f64
    }
}

/// How a trial ended.
#[derive(Debug, Clone, PartialEq)]
pub enum TrialOutcome {
    Ok,
    /// An FMU call failed or the loop did not converge; the thesis discards such trials
    /// (Sec. 7-5-1, 2c). The iterations before the failure are kept.
    Failed(String),
}

/// Everything recorded of one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRecord {
    pub trial: u32,
    pub seed: u64,
    /// Body offset of each fraction (rad, m).
    pub body_offsets: Vec<[f64; 6]>,
    pub iterations: Vec<IterationRecord>,
    pub outcome: TrialOutcome,
}

impl TrialRecord {
    pub fn ok(&self) -> bool {
        self.outcome == TrialOutcome::Ok
    }

    /// The record of iteration `i` of the last fraction, carrying the last one forward when
    /// the `aligned` stop rule ended the trial earlier (the patient stays where it was).
    pub fn at(&self, fraction: u32, i: u32) -> Option<&IterationRecord> {
        let of_fraction: Vec<&IterationRecord> = self
            .iterations
            .iter()
            .filter(|r| r.fraction == fraction)
            .collect();
        of_fraction
            .iter()
            .find(|r| r.iteration == i)
            .or_else(|| of_fraction.last())
            .copied()
    }
}

/// One sense of the fixation test of a fraction (Table 7-4, [`crate::algorithm::fixate`]).
/// Poses `[rx, ry, rz, tx, ty, tz]` relative to the reference, rad and m.
#[derive(Debug, Clone, PartialEq)]
pub struct FixationRecord {
    pub fraction: u32,
    pub moment: FixationMoment,
    /// +1 or -1.
    pub sense: i8,
    /// The applied moment `[M_x, M_y, M_z]`, N m, anatomy frame.
    pub vector: [f64; 3],
    /// The skull pose at the aligned state (before the moment) and under the moment.
    pub skull_base: [f64; 6],
    pub skull_loaded: [f64; 6],
    /// The body pose (the moment does not move it: couch held); NaN without a body ROI.
    pub body: [f64; 6],
    /// Membrane forces under the moment, N.
    pub forces: Vec<f64>,
    pub loop_iterations: u32,
}

impl FixationRecord {
    /// The skull's pose change under the moment, component by component.
    pub fn change(&self) -> [f64; 6] {
        std::array::from_fn(|a| self.skull_loaded[a] - self.skull_base[a])
    }

    /// 1D rotational fixation error, rad: the largest rotation component of the change
    /// (as the monolithic `patient` crate's fixation test reports it).
    pub fn rotation_1d(&self) -> f64 {
        let d = self.change();
        d[0].abs().max(d[1].abs()).max(d[2].abs())
    }

    /// 1D translational fixation error, m: the largest translation component of the change.
    pub fn translation_1d(&self) -> f64 {
        let d = self.change();
        d[3].abs().max(d[4].abs()).max(d[5].abs())
    }
}

/// The controller's parameter estimates (its `estimated_*` outputs, Sec. 7-4) at the end of
/// a fraction, in the order of [`crate::algorithm::Plan::estimates`].
#[derive(Debug, Clone, PartialEq)]
pub struct EstimateRecord {
    pub fraction: u32,
    pub values: Vec<f64>,
}

/// What a trial recorded besides its iterations.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrialExtras {
    /// One record per sense of the moment per fraction when the scenario has a fixation
    /// moment ([`crate::scenario::Fixation::senses`]).
    pub fixation: Vec<FixationRecord>,
    /// One record per fraction run (discarded ones included).
    pub estimates: Vec<EstimateRecord>,
    /// Fractions discarded because a plant FMU failed in them (multi-fraction scenarios),
    /// with the failure in words and typed (none where it was not recorded).
    pub failed_fractions: Vec<(u32, String, Option<crate::outcome::Failure>)>,
    /// The typed cause of the trial's failure ([`TrialOutcome::Failed`] has it in words).
    pub failure: Option<crate::outcome::Failure>,
}

/// Table 7-4 from the fixation records of the successful trials: per trial the worst of its
/// senses, then the RMS over trials (as Table 7-2's 1D RMS). Returns (rotation deg,
/// translation mm, trials).
pub fn fixation_summary(trials: &[TrialRecord], extras: &[TrialExtras]) -> (f64, f64, usize) {
    crate::report::Tally::of(trials, extras).fixation()
}

/// Percentile `p` (0..=100) of `v` by linear interpolation between order statistics
/// (numpy's default, "linear" method).
pub fn percentile(v: &[f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let h = (s.len() - 1) as f64 * p / 100.0;
    let lo = h.floor() as usize;
    let hi = h.ceil() as usize;
    s[lo] + (h - lo as f64) * (s[hi] - s[lo])
}

/// Root mean square.
pub fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// The statistics of one iteration over all successful trials (Fig. 7-3, Table 7-2).
#[derive(Debug, Clone, PartialEq)]
pub struct IterationSummary {
    pub fraction: u32,
    pub iteration: u32,
    pub trials: usize,
    /// Of the 3D rotational errors (deg) of every trial and ROI: median, RMS, 95th percentile.
    pub rotation_median_deg: f64,
    pub rotation_rms_deg: f64,
    pub rotation_p95_deg: f64,
    pub translation_median_mm: f64,
    pub translation_rms_mm: f64,
    pub translation_p95_mm: f64,
    /// 1D RMS per axis (LR, CC, AP) of rotations (deg) and translations (mm), Table 7-2.
    pub rotation_rms_1d_deg: [f64; 3],
    pub translation_rms_1d_mm: [f64; 3],
    /// Share of trials in which every ROI meets both tolerances.
    pub success_share: f64,
    /// Mean over trials of the mean membrane force, N (Fig. 7-8).
    pub mean_force_n: f64,
    pub mean_loop_iterations: f64,
    pub max_loop_iterations: u32,
}

/// Summaries per (fraction, iteration) of the successful trials: what
/// [`crate::report::stream::SummaryAcc`] gathers as the trials of a run come, here from a slice.
pub fn summarise(s: &Scenario, trials: &[TrialRecord]) -> Vec<IterationSummary> {
    let mut acc = crate::report::stream::SummaryAcc::in_memory(s);
    for t in trials {
        acc.push(s, t).expect("in memory: no I/O");
    }
    acc.summary().expect("in memory: no I/O")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_matches_numpy_linear() {
        // numpy.percentile([1, 2, 3, 4], 95) = 3.85 (linear: 3 + 0.85 * (4 - 3)); median 2.5.
        assert!((percentile(&[4.0, 1.0, 3.0, 2.0], 95.0) - 3.85).abs() < 1e-12);
        assert_eq!(percentile(&[4.0, 1.0, 3.0, 2.0], 50.0), 2.5);
    }

    /// Table 7-2's 1D RMS as `summarise` computes it (the thesis' Sec. 7-5-2 reading: per ROI
    /// the error is its pose minus the reference in the room frame; the RMS pools trials and
    /// ROIs), on a hand-made iteration: two trials, body and skull.
    #[test]
    fn one_d_rms_pools_trials_and_rois_and_adds_up_to_the_3d_rms() {
        let mut s = crate::scenario::thesis_row("two_roi_fc_ob");
        s.iterations = 1;
        s.fractions = 1;
        // deg about LR, CC, AP, then mm along LR, CC, AP.
        let roi = |roi, v: [f64; 6]| RoiRecord {
            roi,
            truth: std::array::from_fn(|a| {
                if a < 3 {
                    v[a].to_radians()
                } else {
                    v[a] * 1e-3
                }
            }),
            measured: [0.0; 6],
            valid: true,
        };
        let trial = |k: u32, body: [f64; 6], skull: [f64; 6]| TrialRecord {
            trial: k,
            seed: 0,
            body_offsets: vec![[0.0; 6]],
            iterations: vec![IterationRecord {
                fraction: 0,
                iteration: 0,
                rois: vec![roi(Roi::Body, body), roi(Roi::Skull, skull)],
                forces: vec![],
                loop_iterations: 1,
                status: None,
                stability_margin: None,
            }],
            outcome: TrialOutcome::Ok,
        };
        let trials = [
            trial(
                0,
                [0.0, 0.0, 1.0, 2.0, 0.0, 0.0],
                [2.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            ),
            trial(
                1,
                [0.0, 0.0, -1.0, 0.0, 2.0, 0.0],
                [-2.0, 1.0, 0.0, 0.0, 0.0, 3.0],
            ),
        ];
        let r = &summarise(&s, &trials)[0];
        // By hand over the four ROI records: LR rotation (4 + 4) / 4, CC (1) / 4, AP (1 + 1) / 4;
        // LR translation 4 / 4, CC (1 + 4) / 4, AP 9 / 4.
        let want = [2.0f64, 0.25, 0.5, 1.0, 1.25, 2.25].map(f64::sqrt);
        for a in 0..3 {
            assert!((r.rotation_rms_1d_deg[a] - want[a]).abs() < 1e-12, "{r:?}");
            assert!(
                (r.translation_rms_1d_mm[a] - want[3 + a]).abs() < 1e-12,
                "{r:?}"
            );
        }
        // Eq. (B-1) over the same records: 3D RMS^2 = the sum of the 1D RMS^2.
        let sum = |v: &[f64; 3]| v.iter().map(|x| x * x).sum::<f64>();
        assert!((r.rotation_rms_deg.powi(2) - sum(&r.rotation_rms_1d_deg)).abs() < 1e-12);
        assert!((r.translation_rms_mm.powi(2) - sum(&r.translation_rms_1d_mm)).abs() < 1e-12);
    }

    #[test]
    fn rms_and_norm_by_hand() {
        // sqrt((9 + 16) / 2) and the 3-4-0 triangle.
        assert!((rms(&[3.0, 4.0]) - (12.5f64).sqrt()).abs() < 1e-15);
        assert_eq!(norm3(&[3.0, 4.0, 0.0]), 5.0);
    }
}
