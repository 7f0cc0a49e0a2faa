//! `cradle compare`: the thesis' figures beside ours, written to `docs/validation.md`.
//!
//! The thesis numbers are typed from its text (Section 7-5, MSc thesis in
//! ../shared/seed, Tables 7-2, 7-3, 7-4 and the figures' captions and text); ours come
//! from the run of `scenarios/thesis.csv`. A difference above 30 % gets a cause column
//! entry; where no cause is established it says so.

use std::fmt::Write as _;

use master::observer::{fixation_summary, IterationSummary, TrialRecord};
use master::outcome::{Cause, Failure, Phase};
use master::report::ScenarioResult;
use master::scenario::FixationMoment;

/// One compared quantity.
pub struct Row {
    pub what: String,
    pub thesis: Option<f64>,
    pub ours: Option<f64>,
    pub source: &'static str,
    /// The cause of a difference above 30 %, with its evidence; `None`: not established.
    pub cause: Option<String>,
    /// What a row within 30 % of the thesis should still say (e.g. that ours is the X-ray's
    /// noise floor), shown in the cause column as a note.
    pub note: Option<String>,
}

/// Evidence computed outside the co-simulated run, for the cause column.
#[derive(Debug, Clone, Default)]
pub struct Evidence {
    /// The monolithic model's fixation errors at the reference configuration, per moment
    /// type: (type, rotation deg, translation mm); [`monolithic_fixation`]. `Err`: why it
    /// could not be computed.
    pub monolithic_fixation: Option<Result<Vec<MonolithicFixation>, String>>,
    /// The Table 7-2 scenarios' first correction re-run monolithically
    /// ([`monolithic_first_correction`]).
    pub monolithic_first_correction: Option<Result<Vec<MonolithicFirstCorrection>, String>>,
    /// The contact model's sensitivity and the contribution of each decision of issue #15
    /// ([`sensitivity_rows`] of the run of `scenarios/contact_sensitivity.csv`). `Err`: why
    /// it was not run.
    pub sensitivity: Option<Result<Vec<SensitivityRow>, String>>,
}

/// One variant of the contact model (a pair of rows `align_<variant>`, `fix_<variant>` of
/// the sensitivity table): the headline figures of issue #15.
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

/// The section of [`sensitivity_rows`]: the figures beside the thesis'.
fn sensitivity_section(evidence: &Evidence) -> String {
    let mut md = String::new();
    let rows = match &evidence.sensitivity {
        None => return md,
        Some(Err(e)) => {
            let _ = writeln!(
                md,
                "## Sensitivity to the contact model (issue #15)\n\nNot run: {e}\n"
            );
            return md;
        }
        Some(Ok(rows)) => rows,
    };
    let _ = writeln!(
        md,
        "## Sensitivity to the contact model and the contribution of each decision (issue #15)\n"
    );
    let _ = writeln!(md, "Each variant is a pair of rows of `scenarios/contact_sensitivity.csv`: `align_<variant>` is `two_roi_fc_ob` (Table 7-2 w/ FC, Fig. 7-3) and `fix_<variant>` is `fixation_extension` (Table 7-4), same seeds, with the contact law (`stuck`: the patch sticks, k_t and Coulomb bound mu F_n, `docs/contact.md`; `point`: Eq. 6-32), mu, the k_t scale, the head placement (`cc_free`: Eq. 6-20 without its CC term; `cc_weighted`: as Eq. 6-20) and the back (`thesis`: Sec. 5-2's A4/A5 contacts; `generated`: the generated head's) varied. `stuck`, mu 0.5, k_t x1, `cc_free`, `thesis` is the default system (the rows of thesis.csv). Figures after one correction; failures over both rows.\n");
    let _ = writeln!(md, "| variant | contact | mu | k_t scale | placement | back | Table 7-2 rot. LR [deg] | Table 7-2 transl. CC [mm] | Fig. 7-3 p95 rot. [deg] | p95 transl. [mm] | Table 7-4 extension rot. [deg] | transl. [mm] | failed |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let (t72, t74) = (TABLE_7_2[0].2, TABLE_7_4[0]);
    let _ = writeln!(
        md,
        "| thesis | point | - | - | Eq. 6-20 | - | {:.2} | {:.2} | near 1.1 | below 1.9 | {:.2} | {:.2} | - |",
        t72[0], t72[4], t74.3, t74.4
    );
    for r in rows {
        let _ = writeln!(
            md,
            "| `{}` | {} | {} | {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {} of {} |",
            r.variant,
            r.contact,
            r.friction,
            r.stiffness_scale,
            if r.cc_free { "cc_free" } else { "cc_weighted" },
            if r.thesis_back { "thesis" } else { "generated" },
            r.lr_rotation,
            r.cc_translation,
            r.p95_rotation,
            r.p95_translation,
            r.extension_rotation,
            r.extension_translation,
            r.failed,
            r.trials
        );
    }
    let _ = writeln!(md);
    md
}

pub use master::algorithm::status_code;

/// Table 7-2's 1D errors of one scenario taken apart, from its successful co-simulated
/// trials (first fraction): before and after the first correction, per ROI, by what the
/// controller did with the first correction (its status after iteration 0), and where the
/// error to be corrected comes from. Components `[rx, ry, rz, tx, ty, tz]` = rotation about
/// LR, CC, AP (deg) and translation along LR, CC, AP (mm), as Table 7-2 (Fig. 6-2 axes).
#[derive(Debug, Clone, PartialEq)]
pub struct AxisBreakdown {
    pub trials: usize,
    /// Trials whose first correction was applied whole ([`status_code::CORRECTING`]),
    /// shortened or limited ([`status_code::SATURATED`]), held ([`status_code::MODEL_FAILURE`]),
    /// not needed ([`status_code::ALIGNED`]).
    pub whole: usize,
    pub saturated: usize,
    pub held: usize,
    pub aligned: usize,
    /// Trials whose first correction released every membrane ([`status_code::RELEASED`]), and
    /// the largest membrane force measured before it in them (N).
    pub released: usize,
    pub released_max_force: f64,
    /// 1D RMS over trials and ROIs before the first correction (iteration 0) and after it
    /// (iteration 1; what Table 7-2 and `summary.csv` report).
    pub before: [f64; 6],
    pub after: [f64; 6],
    /// After, over the trials whose first correction was applied whole only (NaN if none).
    pub after_whole: [f64; 6],
    /// Before, over those same trials (they may have started smaller).
    pub before_whole: [f64; 6],
    /// Share of the squared error after the first correction that the saturated, held and
    /// released trials carry (0..1).
    pub share_not_whole: [f64; 6],
    /// Share the released trials carry, and the 1D RMS after without them.
    pub share_released: [f64; 6],
    pub after_not_released: [f64; 6],
    /// After, per ROI of the scenario.
    pub by_roi: Vec<(master::scenario::Roi, [f64; 6])>,
    /// Before, the largest single linear dependence on the body offset: the ROI with the
    /// larger error in this component, the body-offset component (index as above) that
    /// explains it best, the slope (this component's unit per the offset component's unit) and
    /// R^2 of the straight-line fit. `None` without offset variance.
    pub origin: [Option<(master::scenario::Roi, usize, f64, f64)>; 6],
    /// The X-ray's registration error (measured - true), RMS over every valid registration of
    /// the first fraction.
    pub registration: [f64; 6],
}

/// Display unit of component `a` (deg for rotations, mm for translations).
fn display(a: usize, v: f64) -> f64 {
    if a < 3 {
        v.to_degrees()
    } else {
        v * 1e3
    }
}

/// Straight-line fit `y = a + b x`: (b, R^2); `None` if `x` has no variance.
fn line_fit(x: &[f64], y: &[f64]) -> Option<(f64, f64)> {
    let n = x.len() as f64;
    if x.len() < 3 {
        return None;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxx: f64 = x.iter().map(|v| (v - mx).powi(2)).sum();
    let syy: f64 = y.iter().map(|v| (v - my).powi(2)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    if sxx <= 0.0 || syy <= 0.0 {
        return None;
    }
    Some((sxy / sxx, sxy * sxy / (sxx * syy)))
}

/// [`AxisBreakdown`] of `trials` (the successful ones; first fraction, iterations 0 and 1).
/// `None` if no successful trial has both iterations.
pub fn axis_breakdown(trials: &[TrialRecord]) -> Option<AxisBreakdown> {
    use master::observer::rms;
    let ok: Vec<&TrialRecord> = trials
        .iter()
        .filter(|t| t.ok() && t.at(0, 0).is_some() && t.at(0, 1).is_some())
        .collect();
    if ok.is_empty() {
        return None;
    }
    let status = |t: &TrialRecord| t.at(0, 0).and_then(|r| r.status);
    let count = |code: i64| ok.iter().filter(|t| status(t) == Some(code)).count();
    let comp = |sel: &dyn Fn(&TrialRecord) -> bool, it: u32, a: usize| -> Vec<f64> {
        ok.iter()
            .filter(|t| sel(t))
            .flat_map(|t| t.at(0, it).map(|r| r.rois.clone()).unwrap_or_default())
            .map(|roi| display(a, roi.truth[a]))
            .collect()
    };
    let all = |_: &TrialRecord| true;
    let whole = |t: &TrialRecord| status(t) == Some(status_code::CORRECTING);
    let not_whole = |t: &TrialRecord| {
        matches!(
            status(t),
            Some(status_code::SATURATED)
                | Some(status_code::MODEL_FAILURE)
                | Some(status_code::RELEASED)
        )
    };
    let released = |t: &TrialRecord| status(t) == Some(status_code::RELEASED);
    let kept = |t: &TrialRecord| status(t) != Some(status_code::RELEASED);
    let sumsq = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>();
    let rois: Vec<master::scenario::Roi> = ok[0].iterations[0].rois.iter().map(|r| r.roi).collect();
    let by_roi: Vec<(master::scenario::Roi, [f64; 6])> = rois
        .iter()
        .map(|&roi| {
            let is = move |t: &TrialRecord, a: usize| -> Option<f64> {
                t.at(0, 1)?
                    .rois
                    .iter()
                    .find(|r| r.roi == roi)
                    .map(|r| display(a, r.truth[a]))
            };
            (
                roi,
                std::array::from_fn(|a| {
                    rms(&ok.iter().filter_map(|t| is(t, a)).collect::<Vec<_>>())
                }),
            )
        })
        .collect();
    let origin = std::array::from_fn(|a| {
        // The ROI with the larger error in this component before the correction.
        let before_of = |roi: master::scenario::Roi| -> Vec<(f64, [f64; 6])> {
            ok.iter()
                .filter_map(|t| {
                    let r = t.at(0, 0)?.rois.iter().find(|r| r.roi == roi)?;
                    let off = t.body_offsets.first()?;
                    Some((
                        display(a, r.truth[a]),
                        std::array::from_fn(|b| display(b, off[b])),
                    ))
                })
                .collect()
        };
        let roi = *rois.iter().max_by(|x, y| {
            let r = |roi| rms(&before_of(roi).iter().map(|v| v.0).collect::<Vec<_>>());
            r(**x).total_cmp(&r(**y))
        })?;
        let data = before_of(roi);
        let y: Vec<f64> = data.iter().map(|v| v.0).collect();
        (0..6)
            .filter_map(|b| {
                let x: Vec<f64> = data.iter().map(|v| v.1[b]).collect();
                line_fit(&x, &y).map(|(slope, r2)| (roi, b, slope, r2))
            })
            .max_by(|p, q| p.3.total_cmp(&q.3))
    });
    let registration = std::array::from_fn(|a| {
        let v: Vec<f64> = ok
            .iter()
            .flat_map(|t| t.iterations.iter().filter(|r| r.fraction == 0))
            .flat_map(|r| r.rois.iter())
            .filter(|roi| roi.valid)
            .map(|roi| display(a, roi.measured[a] - roi.truth[a]))
            .collect();
        rms(&v)
    });
    Some(AxisBreakdown {
        trials: ok.len(),
        whole: count(status_code::CORRECTING),
        saturated: count(status_code::SATURATED),
        held: count(status_code::MODEL_FAILURE),
        aligned: count(status_code::ALIGNED),
        released: count(status_code::RELEASED),
        released_max_force: ok
            .iter()
            .filter(|t| released(t))
            .filter_map(|t| t.at(0, 0))
            .flat_map(|r| r.forces.iter().copied())
            .fold(f64::NAN, f64::max),
        before: std::array::from_fn(|a| rms(&comp(&all, 0, a))),
        after: std::array::from_fn(|a| rms(&comp(&all, 1, a))),
        after_whole: std::array::from_fn(|a| rms(&comp(&whole, 1, a))),
        before_whole: std::array::from_fn(|a| rms(&comp(&whole, 0, a))),
        share_not_whole: std::array::from_fn(|a| {
            let total = sumsq(&comp(&all, 1, a));
            if total > 0.0 {
                sumsq(&comp(&not_whole, 1, a)) / total
            } else {
                f64::NAN
            }
        }),
        share_released: std::array::from_fn(|a| {
            let total = sumsq(&comp(&all, 1, a));
            if total > 0.0 {
                sumsq(&comp(&released, 1, a)) / total
            } else {
                f64::NAN
            }
        }),
        after_not_released: std::array::from_fn(|a| rms(&comp(&kept, 1, a))),
        by_roi,
        origin,
        registration,
    })
}

/// Table 7-2's components: name, unit, and the body offset's component in words.
const COMPONENTS: [(&str, &str, &str); 6] = [
    ("rotation about LR", "deg", "rotation about LR"),
    ("rotation about CC", "deg", "rotation about CC"),
    ("rotation about AP", "deg", "rotation about AP"),
    ("translation along LR", "mm", "LR"),
    ("translation along CC", "mm", "CC"),
    ("translation along AP", "mm", "AP"),
];

/// The cause of a difference above 30 % in component `a` of Table 7-2 (thesis figure
/// `thesis`), written from the run's [`AxisBreakdown`] and the monolithic re-run. A cause is
/// stated as established only when the numbers show it:
/// * ours above the thesis: the trials whose first correction was shortened, limited or held
///   carry at least half of the squared error, and the trials with a whole first correction
///   are not above the thesis by more than 30 %; then the difference is that the first
///   correction is incomplete;
/// * ours below the thesis: without measurement noise the component's square falls to half
///   of ours or less (measurement noise, propagated through the correction, carries at least
///   half of it), and before the correction the component is already below the thesis.
///
/// Otherwise the figures are given under "not established".
pub fn table_7_2_cause(
    a: usize,
    thesis: f64,
    b: &AxisBreakdown,
    mono: Option<&MonolithicFirstCorrection>,
    f_max: f64,
) -> String {
    let (_, u, _) = COMPONENTS[a];
    let ours = b.after[a];
    let rois: Vec<String> = b
        .by_roi
        .iter()
        .map(|(r, v)| format!("{} {:.3}", r.as_str(), v[a]))
        .collect();
    let noise_free = mono.map(|m| m.noise_free[a]).filter(|v| v.is_finite());
    let mut facts = Vec::new();
    let established;
    let released = (b.released > 0).then(|| {
        format!(
            "in {} of {} trials the first correction released every membrane (status Released: the safety layer's last resort when a measured force above F_max = {f_max} N cannot be relieved within one piston step; up to {:.1} N before it) and the head dropped towards the base plates; these carry {:.0} % of the squared error, without them {:.3} {u}",
            b.released,
            b.trials,
            b.released_max_force,
            100.0 * b.share_released[a],
            b.after_not_released[a]
        )
    });
    if ours > thesis && b.share_released[a] >= 0.5 {
        return format!(
            "membranes released by the safety layer: {}",
            released.unwrap_or_default()
        );
    }
    if let Some(r) = released {
        facts.push(r);
    }
    if ours > thesis {
        facts.push(format!(
            "after the first correction {} (it leaves {:.0} % of the {:.3} {u} before it)",
            rois.join(", "),
            100.0 * ours / b.before[a],
            b.before[a]
        ));
        if let Some((roi, k, slope, r2)) = b.origin[a] {
            if r2 >= 0.9 {
                facts.push(format!(
                    "before it the {}'s {} is {slope:.2} {u} per {} of the body offset's {} (R^2 {r2:.2}; Eq. 7-39)",
                    roi.as_str(),
                    COMPONENTS[a].0,
                    COMPONENTS[k].1,
                    COMPONENTS[k].0
                ));
            }
            if let Some(v) = mono.and_then(|m| m.without_offset[k]) {
                facts.push(format!(
                    "without the body offset's {} (its SD set to 0, the other components drawn as before; monolithic, with noise) {:.3} {u}",
                    COMPONENTS[k].0, v[a]
                ));
            }
        }
        facts.push(format!(
            "the controller shortened or limited the first correction (status Saturated) in {} and held it (its nominal model failed) in {} of {} trials; these and the released ones carry {:.0} % of the squared error",
            b.saturated,
            b.held,
            b.trials,
            100.0 * b.share_not_whole[a]
        ));
        if let Some(m) = mono {
            if m.shortened > 0 {
                facts.push(format!(
                    "of these, in the monolithic re-run, {} were shortened by the controller's step check (to {:.2} of the step on average), and in {} of them its own nominal model has no stable equilibrium at the whole step; {} were applied whole but end on a hard limit",
                    m.shortened, m.shortened_scale, m.unstable_at_whole_step, m.limited
                ));
                let body = b
                    .by_roi
                    .iter()
                    .find(|(r, _)| *r == master::scenario::Roi::Body);
                if body
                    .is_some_and(|(_, v)| v[a] * v[a] >= 0.5 * ours * ours * b.by_roi.len() as f64)
                {
                    facts.push(
                        "the body carries most of it: its pose is the couch's to correct (Eq. 7-3, p^c + p^b), which the controller's model does exactly, but the step check scales the couch's part of the step with the pistons'"
                            .to_string(),
                    );
                }
            }
            if m.whole_steps[a].is_finite() {
                facts.push(format!(
                    "with the step check off (every step whole, as the thesis' Sec. 7-5-1 step 7; monolithic) {:.3} {u}, and {} of {} trials fail",
                    m.whole_steps[a], m.whole_steps_failed, m.runs
                ));
            }
        }
        facts.push(format!(
            "the {} trials with a whole first correction give {:.3} (they started at {:.3})",
            b.whole, b.after_whole[a], b.before_whole[a]
        ));
        if let Some(v) = noise_free {
            facts.push(format!(
                "without X-ray and force noise {v:.3} (monolithic){}",
                if v >= 0.8 * ours {
                    ", so not measurement noise"
                } else {
                    ""
                }
            ));
        }
        established = b.share_not_whole[a] >= 0.5 && b.after_whole[a] <= 1.3 * thesis;
        if established {
            return format!(
                "incomplete first correction (a model difference: where our anatomy and membranes lose a stable equilibrium within the correction, which part of the model makes it so is not established): {}",
                facts.join("; ")
            );
        }
    } else {
        facts.push(format!(
            "the X-ray's registration error in this component is {:.3} {u} RMS (Table 3-1: 0.3 deg, 0.4 mm)",
            b.registration[a]
        ));
        if let Some(v) = noise_free {
            facts.push(format!("without X-ray and force noise {v:.3} (monolithic)"));
        }
        facts.push(format!(
            "before the correction {:.3} {u} (the body offset of Eq. 7-39 has {} in this component)",
            b.before[a],
            if b.before[a] < thesis { "little" } else { "more" }
        ));
        // Noise carries at least half of the squared error: noise_free^2 <= ours^2 / 2.
        established =
            noise_free.is_some_and(|v| v * v <= 0.5 * ours * ours) && b.before[a] < thesis;
        if established {
            return format!(
                "ours is measurement noise: {}; what makes the thesis' figure larger is not established",
                facts.join("; ")
            );
        }
    }
    format!("not established; measured: {}", facts.join("; "))
}

/// What the monolithic model (the same models linked directly, [`crate::monolithic`]) says
/// about the first correction of a Table 7-2 scenario, for the cause column.
#[derive(Debug, Clone, PartialEq)]
pub struct MonolithicFirstCorrection {
    pub scenario: String,
    /// Successful trials of each run below.
    pub trials: usize,
    /// 1D RMS after one correction of the same trials without X-ray and force-sensor noise
    /// (the couch's execution error kept), components as [`AxisBreakdown`].
    pub noise_free: [f64; 6],
    pub noise_free_trials: usize,
    /// With noise (the co-simulation's trial): first corrections the controller's step check
    /// shortened, and among them those at whose whole step the controller's own nominal model
    /// has no stable equilibrium reached from the current one (so the check halves the step
    /// until it has one, whatever its linearity tolerance).
    pub shortened: usize,
    pub unstable_at_whole_step: usize,
    /// Mean step scale (alpha) of the shortened first corrections.
    pub shortened_scale: f64,
    /// First corrections applied whole but ending on a hard limit (status Saturated, step
    /// scale 1), with noise.
    pub limited: usize,
    /// The same trials with noise and the controller's step check switched off (the QP's
    /// step applied whole, as Sec. 7-5-1 step 7 describes): 1D RMS after one correction, and
    /// how many trials fail.
    pub whole_steps: [f64; 6],
    pub whole_steps_failed: usize,
    /// Trials run in each variant (the scenario's).
    pub runs: usize,
    /// Per body-offset component with a non-zero SD: the 1D RMS after one correction with
    /// that component's SD set to 0 (the others drawn as before: the same standard normals),
    /// with noise.
    pub without_offset: [Option<[f64; 6]>; 6],
}

/// Does the controller's nominal model have a stable equilibrium at `u + du` (the first
/// correction's whole QP step, pistons clamped to [0, 1]), reached from its equilibrium at `u`
/// and the estimated body offset? The question of `controller::Controller`'s step check at
/// alpha = 1. `None` when the step has no QP or estimate.
fn stable_at_whole_step(
    nominal: &patient::nominal::Nominal,
    u: &controller::Input,
    out: &controller::StepOutput,
) -> Option<bool> {
    use controller::NominalModel;
    let x = out.estimate?;
    let du = out.qp.as_ref()?.delta_u;
    let body = controller::body_of(&x);
    let q0 = nominal
        .equilibrium_for_correction_near(
            &controller::couch_command_of(u),
            &body,
            &controller::pistons_of(u),
            &controller::joints_of(&x),
        )
        .ok()?
        .q;
    let mut u1 = u + du;
    for i in 0..controller::ACTUATORS {
        u1[6 + i] = u1[6 + i].clamp(0.0, 1.0);
    }
    Some(
        nominal
            .equilibrium_point_near(
                &controller::couch_command_of(&u1),
                &body,
                &controller::pistons_of(&u1),
                &q0,
            )
            .is_ok(),
    )
}

/// [`MonolithicFirstCorrection`] of each scenario in `scenarios`, on the plant tables of
/// `membrane_fmu` and the nominal model's of `controller_fmu` (the co-simulation's).
pub fn monolithic_first_correction(
    membrane_fmu: &std::path::Path,
    controller_fmu: &std::path::Path,
    scenarios: &[master::scenario::Scenario],
) -> Result<Vec<MonolithicFirstCorrection>, String> {
    use crate::monolithic::{run_trial, Models, System};
    use rayon::prelude::*;
    let models = Models::from_fmus(membrane_fmu, controller_fmu).map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    for s in scenarios {
        let mut quiet = s.clone();
        quiet.measurement_noise = false;
        let records: Vec<TrialRecord> = (0..quiet.trials)
            .into_par_iter()
            .map(|t| run_trial(&models, &quiet, t))
            .collect();
        let after_one = |s: &master::scenario::Scenario, records: &[TrialRecord]| {
            let summary = master::observer::summarise(s, records);
            summary
                .iter()
                .find(|r| r.fraction == 0 && r.iteration == 1)
                .map_or([f64::NAN; 6], |r| {
                    let (a, b) = (r.rotation_rms_1d_deg, r.translation_rms_1d_mm);
                    [a[0], a[1], a[2], b[0], b[1], b[2]]
                })
        };
        let noise_free = after_one(&quiet, &records);
        // The QP's step applied whole: the step check off.
        fn no_step_check(st: &mut controller::Settings) {
            st.step_check = false;
        }
        let mut whole = models.clone();
        whole.controller_settings = Some(no_step_check);
        let whole_records: Vec<TrialRecord> = (0..s.trials)
            .into_par_iter()
            .map(|t| run_trial(&whole, s, t))
            .collect();
        // One body-offset component at a time switched off.
        let without_offset: [Option<[f64; 6]>; 6] = std::array::from_fn(|k| {
            if s.body_offset_sd[k] <= 0.0 {
                return None;
            }
            let mut sk = s.clone();
            sk.body_offset_sd[k] = 0.0;
            let records: Vec<TrialRecord> = (0..sk.trials)
                .into_par_iter()
                .map(|t| run_trial(&models, &sk, t))
                .collect();
            Some(after_one(&sk, &records))
        });
        // The first correction with noise: shortened, and stable at the whole step?
        // Per trial: shortened, stable at the whole step (when shortened), applied whole,
        // and the step scale.
        type FirstStep = (bool, Option<bool>, bool, f64);
        let first: Vec<Option<FirstStep>> = (0..s.trials)
            .into_par_iter()
            .map(|t| {
                let seed = s.trial_seed(u64::from(t));
                let offset = master::algorithm::draw_body_offsets(seed, &s.body_offset_sd, 1)[0];
                let mut sys = System::new(&models);
                sys.start_fraction(s, seed, 0, &offset).ok()?;
                let (c, p) = sys.command()?;
                let u0 = controller::input(
                    &controller::Pose::from_column_slice(&c),
                    &controller::Pistons::from_column_slice(&p),
                );
                sys.iterate(0).ok()?;
                let step = match sys.last_step()? {
                    Ok(out) if out.step_scale < 1.0 => (
                        true,
                        stable_at_whole_step(sys.nominal()?, &u0, out),
                        false,
                        out.step_scale,
                    ),
                    Ok(out) => (
                        false,
                        None,
                        out.status == controller::Status::Saturated,
                        1.0,
                    ),
                    Err(_) => (false, None, false, f64::NAN),
                };
                // Counted only if the trial completes, as the statistics it explains.
                for k in 1..s.iterations {
                    sys.iterate(u64::from(k)).ok()?;
                }
                Some(step)
            })
            .collect();
        out.push(MonolithicFirstCorrection {
            scenario: s.name.clone(),
            trials: first.iter().flatten().count(),
            noise_free,
            noise_free_trials: records.iter().filter(|t| t.ok()).count(),
            shortened: first.iter().flatten().filter(|f| f.0).count(),
            unstable_at_whole_step: first
                .iter()
                .flatten()
                .filter(|f| f.1 == Some(false))
                .count(),
            limited: first.iter().flatten().filter(|f| f.2).count(),
            shortened_scale: {
                let v: Vec<f64> = first
                    .iter()
                    .flatten()
                    .filter(|f| f.0)
                    .map(|f| f.3)
                    .collect();
                v.iter().sum::<f64>() / v.len().max(1) as f64
            },
            whole_steps: after_one(s, &whole_records),
            whole_steps_failed: whole_records.iter().filter(|t| !t.ok()).count(),
            runs: s.trials as usize,
            without_offset,
        });
    }
    Ok(out)
}

/// One moment type of [`monolithic_fixation`]: (rotation deg, translation mm), or why the
/// monolithic equilibrium under the moment could not be found.
#[derive(Debug, Clone, PartialEq)]
pub struct MonolithicFixation {
    pub moment: FixationMoment,
    pub errors: Result<(f64, f64), String>,
}

/// Table 7-4 with the same anatomy and membranes solved monolithically (the `patient` crate,
/// no FMI): the Eq. (7-38) reference configuration and input, each moment applied in its
/// senses ([`master::scenario::Fixation::senses`]) with the pistons held ([`patient::Patient::fixation`]), the worst absolute rotation
/// and translation component of the skull's pose change, as for the co-simulated test. The
/// membranes use the no-slip tables packed in `membrane_fmu` (the co-simulation's).
pub fn monolithic_fixation(
    membrane_fmu: &std::path::Path,
    moments: &[(FixationMoment, f64)],
    like: Option<&master::scenario::Scenario>,
) -> Result<Vec<MonolithicFixation>, String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", membrane_fmu.display());
    let tables = crate::monolithic::tables_in_fmu(membrane_fmu).map_err(|e| e.to_string())?;
    let model = patient::MembraneModel::Physical(std::sync::Arc::new(tables));
    let membranes = patient::Membranes::table_5_7(&model).map_err(|e| err(&e))?;
    // The contact law, head placement and back of the scenarios' system (`like`; the patient
    // crate's defaults, the thesis' model, without one).
    let parameters = patient::Parameters {
        back: like.map_or(
            patient::Parameters::default().back,
            crate::monolithic::back_shape,
        ),
        ..patient::Parameters::default()
    };
    let mut p = patient::Patient::new(membranes, parameters).map_err(|e| err(&e))?;
    if let Some(s) = like {
        p.contact = crate::monolithic::contact_settings(s);
        p.placement.cc = crate::monolithic::cc_placement(s);
    }
    let r = p.reference().map_err(|e| err(&e))?;
    let mut out = Vec::new();
    for &(kind, magnitude) in moments {
        let f = master::scenario::Fixation {
            moment: kind,
            magnitude,
        };
        let errors = (|| {
            let (mut rot, mut tra) = (0.0f64, 0.0f64);
            for &sense in f.senses() {
                let v = f.vector(sense);
                let m = nalgebra::Vector3::new(v[0], v[1], v[2]);
                let (_, dy) = p
                    .fixation(&r.configuration, &r.input, &m)
                    .map_err(|e| format!("sense {sense:+}: {e}"))?;
                rot = rot.max(dy.fixed_rows::<3>(0).amax());
                tra = tra.max(dy.fixed_rows::<3>(3).amax());
            }
            Ok((rot.to_degrees(), tra * 1e3))
        })();
        out.push(MonolithicFixation {
            moment: kind,
            errors,
        });
    }
    Ok(out)
}

/// The moment types and magnitudes of the fixation scenarios among `results`.
pub fn fixation_moments(results: &[ScenarioResult]) -> Vec<(FixationMoment, f64)> {
    results
        .iter()
        .filter_map(|r| r.scenario.fixation.map(|f| (f.moment, f.magnitude)))
        .collect()
}

/// Where and why a trial failed, from its typed failure ([`master::outcome::Failure`]): the
/// phase (initialisation, a correction step, the fixation test), the component, and what went
/// wrong in words.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct FailureCause {
    pub phase: &'static str,
    pub component: String,
    pub what: String,
}

/// Classifies a failed trial or fraction by its typed failure; one recorded without (a
/// monolithic run, an older record) is `other`, with the start of its `message`.
pub fn failure_cause(failure: Option<&Failure>, message: &str) -> FailureCause {
    let Some(f) = failure else {
        let short: String = message.chars().take(100).collect();
        return FailureCause {
            phase: "unrecorded",
            component: "-".to_string(),
            what: format!("other: {short}"),
        };
    };
    let phase = match f.phase {
        Phase::Initialisation => "initialisation",
        Phase::Step => "correction step",
        Phase::Fixation => "fixation test",
    };
    let component = match f.component.as_deref() {
        // The eight membranes are one cause.
        Some(c) => match c.strip_prefix("membrane_") {
            Some(n) if n.chars().all(|d| d.is_ascii_digit()) => "membrane_i".to_string(),
            _ => c.to_string(),
        },
        None => "master".to_string(),
    };
    let what = match f.cause {
        Cause::BasePlates => "no equilibrium in front of the base plates: the potential falls towards an actuator's base plate (the actuators cannot hold the head)".to_string(),
        Cause::NoEquilibrium => "no equilibrium: the membranes, linearised at the loop's compressions, hold no equilibrium (Newton gives up)".to_string(),
        Cause::BehindBasePlate => "an actuator loses contact: the head is behind its base plate (stroke < 0)".to_string(),
        Cause::NotStitched => "the lower neck cannot be stitched for C5 (Sec. 6-2-2 inverse kinematics)".to_string(),
        Cause::ControllerRefused => "the controller refused its initialisation: a parameter, or the Eq. (7-38) reference input for this F_min / F_max".to_string(),
        Cause::MembraneCompression => "a membrane's compression is outside [0, its free deflection]".to_string(),
        Cause::MembraneTableRange => "a membrane's state is outside its precomputed table range".to_string(),
        Cause::MembraneNoState => "a membrane has no state at its inputs (past its limit point, no convergence)".to_string(),
        Cause::NoPlacement => "no feasible head placement for the body offset".to_string(),
        Cause::InvalidParameter => "an FMU refused a parameter".to_string(),
        Cause::InvalidInput => "the anatomy refused a membrane input".to_string(),
        Cause::LoopNotConverged => "the algebraic loop did not converge (or its values are not finite)".to_string(),
        Cause::HeadOffDevice => "the equilibrium lies beyond the Anatomy FMU's tested range (+-20 mm, +-30 deg from the placed head): the head has turned away from the device's contact points".to_string(),
        Cause::Released => "released: the controller released every membrane (status 5), the head rests on the base plates".to_string(),
        Cause::ControllerModelFailure => "the controller's nominal model failed".to_string(),
        Cause::Fmi { model, status } => format!(
            "other: the {model:?} FMU refused a call ({})",
            status.map_or("no status".to_string(), |s| format!("status {s}"))
        ),
    };
    FailureCause {
        phase,
        component,
        what,
    }
}

fn summary<'a>(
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

/// Relative difference |ours - thesis| / |thesis|.
pub fn relative_difference(thesis: f64, ours: f64) -> f64 {
    (ours - thesis).abs() / thesis.abs()
}

/// (failed, trials) of scenario `name`, if it ran.
fn failures(results: &[ScenarioResult], name: &str) -> Option<(usize, usize)> {
    let r = results.iter().find(|r| r.scenario.name == name)?;
    Some((r.trials.iter().filter(|t| !t.ok()).count(), r.trials.len()))
}

/// Above this share of failed trials a scenario's statistics are over a biased set of survivors.
const SURVIVOR_LIMIT: f64 = 0.1;
/// Above this share the survivors are no longer even indicative of the scenario.
const SEVERE_LIMIT: f64 = 0.3;

/// "not established" with the failure share of the scenarios a row comes from, when above
/// [`SURVIVOR_LIMIT`].
fn not_established(results: &[ScenarioResult], names: &[&str]) -> Option<String> {
    let notes: Vec<String> = names
        .iter()
        .filter_map(|n| {
            let (f, t) = failures(results, n)?;
            (t > 0 && f as f64 / t as f64 > SURVIVOR_LIMIT)
                .then(|| format!("{f} of {t} trials of `{n}` failed"))
        })
        .collect();
    if notes.is_empty() {
        None
    } else {
        Some(format!(
            "not established ({}; survivors only, see the status section)",
            notes.join(", ")
        ))
    }
}

/// Table 7-2 of the thesis: (row, scenario, 1D errors rotation LR CC AP deg, translation LR
/// CC AP mm). Row labels are lost in the thesis text extraction; the text ("the rotational
/// error in AP-direction has doubled" with force correction) identifies the row with AP
/// rotation 0.74 as w/ FC and 0.34 as w/o FC.
pub const TABLE_7_2: [(&str, &str, [f64; 6]); 2] = [
    (
        "w/ FC",
        "two_roi_fc_ob",
        [0.27, 0.36, 0.74, 0.72, 0.29, 0.40],
    ),
    (
        "w/o FC",
        "two_roi_nofc_ob",
        [0.31, 0.33, 0.34, 0.64, 0.27, 0.38],
    ),
];

/// Table 7-2's AP rotation with force correction, where ours is below the thesis by more than
/// 30 %: the thesis' own rows show its force correction doubling this component (w/o FC 0.34,
/// w/ FC 0.74 deg; "the rotational error in AP-direction has doubled", Sec. 7-5-2, which it
/// ascribes to the back actuators being left out of the force correction). When ours without
/// force correction is within 30 % of the thesis' and our force correction raises it by less,
/// the difference is that inflation, and the row says so with the figures. `rows` holds the
/// w/ FC components then the w/o FC ones, in [`TABLE_7_2`]'s order.
fn fc_inflation_cause(rows: &mut [Row]) {
    const AP: usize = 2;
    let (with, without) = (AP, 6 + AP);
    if rows.len() < 12 {
        return;
    }
    let (Some(t_on), Some(o_on), Some(t_off), Some(o_off)) = (
        rows[with].thesis,
        rows[with].ours,
        rows[without].thesis,
        rows[without].ours,
    ) else {
        return;
    };
    let below = o_on < t_on && relative_difference(t_on, o_on) > 0.3;
    let off_agrees = relative_difference(t_off, o_off) <= 0.3;
    let ours_inflates_less = o_on / o_off < t_on / t_off;
    if !(below && off_agrees && ours_inflates_less) {
        return;
    }
    let cause = format!(
        "below the thesis because the thesis' force correction inflates this component and ours does not as much: the thesis' rows give {t_off:.2} deg without and {t_on:.2} deg with force correction (x{:.2}, \"the rotational error in AP-direction has doubled\", Sec. 7-5-2, ascribed there to the back actuators being left out of the force correction, as they are here); ours without force correction is {o_off:.3} deg ({:+.0} % of the thesis'), and ours with it {o_on:.3} deg (x{:.2}); why the thesis' correction doubles it is not established",
        t_on / t_off,
        100.0 * (o_off - t_off) / t_off,
        o_on / o_off
    );
    let measured = rows[with].cause.take();
    rows[with].cause = Some(match measured {
        Some(m) => format!("{cause}. {}", m.trim_start_matches("not established; ")),
        None => cause,
    });
}

/// Table 7-3 of the thesis: (row, rotations deg, translations mm).
pub const TABLE_7_3: [(&str, f64, f64); 3] = [
    ("state of the art", 2.1, 3.5),
    ("requirements", 1.2, 2.1),
    ("simulation results", 1.7, 1.5),
];

/// The 1D figures Table 7-3's first two rows compare with: the current rigid-body correction
/// errors (Sec. 3-3, Table 3-1's caption: 0.7 deg, 1.2 mm) and the requirement for the
/// controller (Table 3-1, sigma_total: 0.4 deg, 0.7 mm).
pub const TABLE_7_3_1D: [(f64, f64); 2] = [(0.7, 1.2), (0.4, 0.7)];

/// The 3D RMS of a Table 7-2 row by Eq. (B-1) with independent components: the square root
/// of the sum of the squared 1D RMS, (rotation, translation).
pub fn rms_3d_of_1d(v: &[f64; 6]) -> (f64, f64) {
    (
        (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt(),
        (v[3] * v[3] + v[4] * v[4] + v[5] * v[5]).sqrt(),
    )
}

/// Table 7-4 of the thesis: (scenario, type, moment N m, rotation deg, translation mm).
pub const TABLE_7_4: [(&str, FixationMoment, f64, f64, f64); 3] = [
    (
        "fixation_extension",
        FixationMoment::Extension,
        1.30,
        0.14,
        0.10,
    ),
    (
        "fixation_lateral_bending",
        FixationMoment::LateralBending,
        0.64,
        0.06,
        0.09,
    ),
    (
        "fixation_axial_rotation",
        FixationMoment::AxialRotation,
        0.43,
        0.14,
        0.48,
    ),
];

/// The twin of the parameter-estimation scenario without the estimation (same seed, so the
/// same body offsets): Fig. 7-9's gain is the difference of the two runs.
pub const PE_ON: &str = "parameter_estimation";
pub const PE_OFF: &str = "parameter_estimation_off";

/// Mean over fractions of the 3D RMS errors (deg, mm) after the last iteration of each.
fn mean_last_iteration(r: &ScenarioResult) -> Option<(f64, f64)> {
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

/// The rows of every table compared.
pub fn rows(results: &[ScenarioResult], evidence: &Evidence) -> Vec<(&'static str, Vec<Row>)> {
    let mut tables = Vec::new();
    // Table 7-2: 1D RMS errors after one correction. Row labels are lost in the thesis text
    // extraction; the text ("the rotational error in AP-direction has doubled" with force
    // correction) identifies the row with AP rotation 0.74 as w/ FC and 0.34 as w/o FC.
    let t72 = TABLE_7_2;
    let mut r72 = Vec::new();
    let mono72 = match &evidence.monolithic_first_correction {
        Some(Ok(v)) => v.clone(),
        _ => Vec::new(),
    };
    for (label, name, thesis) in t72 {
        let s = summary(results, name, 1);
        let breakdown = results
            .iter()
            .find(|r| r.scenario.name == name)
            .and_then(|r| axis_breakdown(&r.trials));
        let mono = mono72.iter().find(|m| m.scenario == name);
        let f_max = results
            .iter()
            .find(|r| r.scenario.name == name)
            .map_or(f64::NAN, |r| r.scenario.f_max);
        let ours = s.map(|s| {
            [
                s.rotation_rms_1d_deg[0],
                s.rotation_rms_1d_deg[1],
                s.rotation_rms_1d_deg[2],
                s.translation_rms_1d_mm[0],
                s.translation_rms_1d_mm[1],
                s.translation_rms_1d_mm[2],
            ]
        });
        for (i, axis) in [
            "rotation LR [deg]",
            "rotation CC [deg]",
            "rotation AP [deg]",
            "translation LR [mm]",
            "translation CC [mm]",
            "translation AP [mm]",
        ]
        .iter()
        .enumerate()
        {
            // The survivors' note, if the scenario lost many trials, follows the cause.
            let survivors = not_established(results, &[name]);
            let cause = breakdown.as_ref().map(|b| {
                let c = table_7_2_cause(i, thesis[i], b, mono, f_max);
                match &survivors {
                    Some(n) => format!(
                        "{c} ({})",
                        n.trim_start_matches("not established (")
                            .trim_end_matches(')')
                    ),
                    None => c,
                }
            });
            // Ours at or below one registration's error in this component: the X-ray's noise
            // floor (Table 3-1), which the row says even when it is within 30 %.
            let note = match (&breakdown, ours) {
                (Some(b), Some(o)) if b.registration[i] > 0.0 && o[i] <= b.registration[i] => {
                    Some(format!(
                        "at the X-ray's noise floor: below one registration's error in this component, {:.3} {} RMS (Table 3-1: 0.3 deg, 0.4 mm)",
                        b.registration[i],
                        COMPONENTS[i].1
                    ))
                }
                _ => None,
            };
            r72.push(Row {
                what: format!("{label}, {axis}"),
                thesis: Some(thesis[i]),
                ours: ours.map(|o| o[i]),
                source: "Table 7-2",
                cause: cause.or(survivors),
                note,
            });
        }
    }
    fc_inflation_cause(&mut r72);
    tables.push((
        "Table 7-2: 1D RMS alignment errors after one correction (body + skull)",
        r72,
    ));
    // Table 7-3: 3D RMS errors after a single iteration, two ROIs, w/ FC and observer.
    let s = summary(results, "two_roi_fc_ob", 1);
    let cause = not_established(results, &["two_roi_fc_ob"]);
    tables.push((
        "Table 7-3: 3D RMS alignment errors after a single iteration",
        vec![
            Row {
                what: "rotations [deg]".into(),
                thesis: Some(1.7),
                ours: s.map(|s| s.rotation_rms_deg),
                source: "Table 7-3",
                cause: cause.clone(),
                note: None,
            },
            Row {
                what: "translations [mm]".into(),
                thesis: Some(1.5),
                ours: s.map(|s| s.translation_rms_mm),
                source: "Table 7-3",
                cause,
                note: None,
            },
        ],
    ));
    // Table 7-4: fixation errors under an applied moment (1D): per trial the worst component
    // over both senses, RMS over the successful trials.
    let mono = match &evidence.monolithic_fixation {
        Some(Ok(v)) => v.clone(),
        _ => Vec::new(),
    };
    let mut r74 = Vec::new();
    for (name, kind, moment, rot_t, tra_t) in TABLE_7_4 {
        let r = results.iter().find(|r| r.scenario.name == name);
        let ours = r.map(|r| fixation_summary(&r.trials, &r.extras));
        let magnitude = r
            .and_then(|r| r.scenario.fixation)
            .map_or(moment, |f| f.magnitude);
        let m = mono
            .iter()
            .find(|m| m.moment == kind)
            .and_then(|m| m.errors.clone().ok());
        for (i, (unit, thesis)) in [("rotation [deg]", rot_t), ("translation [mm]", tra_t)]
            .into_iter()
            .enumerate()
        {
            let value = ours.map(|(rot, tra, n)| {
                if n == 0 {
                    f64::NAN
                } else if i == 0 {
                    rot
                } else {
                    tra
                }
            });
            let cause = match (m, value) {
                (Some((mr, mt)), Some(v)) if v.is_finite() => {
                    let mv = if i == 0 { mr } else { mt };
                    if relative_difference(mv, v) <= 0.3 {
                        Some(format!(
                            "model, not co-simulation: the same anatomy and membranes solved monolithically (patient crate, reference configuration) give {mv:.3}; which part of the model differs from the thesis' is not established (docs/fixation.md: the readings tested and ruled out, e.g. a corrected fixation, joint torques, Table 5-4's working point and rigid levers)"
                        ))
                    } else {
                        Some(format!(
                            "not established (the monolithic model at the reference configuration gives {mv:.3})"
                        ))
                    }
                }
                _ => not_established(results, &[name]),
            };
            r74.push(Row {
                what: format!(
                    "{} {magnitude:.2} N m, {unit}",
                    kind.as_str().replace('_', " ")
                ),
                thesis: Some(thesis),
                ours: value,
                source: "Table 7-4",
                cause,
                note: None,
            });
        }
    }
    tables.push((
        "Table 7-4: 1D fixation errors under an applied moment (RMS over trials of the worst component and sense; extension -M_x only)",
        r74,
    ));
    // Fig. 7-3: with FC the rotational requirement is not met after one iteration, the
    // translational is (text of Sec. 7-5-2); we report the 95th percentiles against 1.1 / 1.9.
    let fc = summary(results, "two_roi_fc_ob", 1);
    let nofc = summary(results, "two_roi_nofc_ob", 1);
    let row = |what: &str, ours: Option<f64>| Row {
        what: what.into(),
        thesis: None,
        ours,
        source: "Fig. 7-3",
        cause: None,
        note: None,
    };
    tables.push((
        "Fig. 7-3: 95th percentile of the 3D errors after one correction (requirements 1.1 deg, 1.9 mm)",
        vec![
            row("w/ FC, rotation p95 [deg] (thesis: above 1.1)", fc.map(|s| s.rotation_p95_deg)),
            row("w/ FC, translation p95 [mm] (thesis: below 1.9)", fc.map(|s| s.translation_p95_mm)),
            row("w/o FC, rotation p95 [deg] (thesis: below 1.1)", nofc.map(|s| s.rotation_p95_deg)),
            row("w/o FC, translation p95 [mm] (thesis: below 1.9)", nofc.map(|s| s.translation_p95_mm)),
        ],
    ));
    // Fig. 7-6: (a) four ROIs: upper whisker of the translational error after one iteration
    // at 6.5 mm; (b) doubled offset: rotational error doubles (ratio to the two-ROI case 2).
    let three = summary(results, "three_roi_double_offset", 1);
    let ratio = match (three, fc) {
        (Some(a), Some(b)) => Some(a.rotation_rms_deg / b.rotation_rms_deg),
        _ => None,
    };
    let whisker = results
        .iter()
        .find(|r| r.scenario.name == "four_roi")
        .map(|r| {
            let v: Vec<f64> = r
                .trials
                .iter()
                .filter(|t| t.ok())
                .filter_map(|t| t.at(0, 1))
                .flat_map(|it| it.rois.iter().map(|roi| roi.translation_error() * 1e3))
                .collect();
            master::observer::percentile(&v, 99.3)
        });
    tables.push((
        "Fig. 7-6: more than two ROIs",
        vec![
            Row { what: "(a) four ROIs: upper whisker (99.3 %) of the translational error after one iteration [mm]".into(), thesis: Some(6.5), ours: whisker, source: "Fig. 7-6a caption", cause: not_established(results, &["four_roi"]),
 note: None, },
            Row { what: "(b) doubled offset: rotational RMS over the two-ROI case".into(), thesis: Some(2.0), ours: ratio, source: "Fig. 7-6b caption", cause: not_established(results, &["three_roi_double_offset", "two_roi_fc_ob"]),
 note: None, },
        ],
    ));
    // Fig. 7-9: the gain of parameter estimation: the same patient and body offsets with and
    // without it (our reading of "the performance gain", ~4e-3 deg and 0.015 mm): the mean
    // over the fractions of the 3D RMS error after the last iteration, without minus with.
    let on = results.iter().find(|r| r.scenario.name == PE_ON);
    let off = results.iter().find(|r| r.scenario.name == PE_OFF);
    let gain = match (
        on.and_then(mean_last_iteration),
        off.and_then(mean_last_iteration),
    ) {
        (Some(a), Some(b)) => Some((b.0 - a.0, b.1 - a.1)),
        _ if on.is_some() && off.is_some() => Some((f64::NAN, f64::NAN)),
        _ => None,
    };
    let cause = not_established(results, &[PE_ON, PE_OFF]);
    tables.push((
        "Fig. 7-9: gain of parameter estimation over ten fractions (mean 3D RMS after the last iteration, without minus with)",
        vec![
            Row { what: "rotation gain [deg]".into(), thesis: Some(4e-3), ours: gain.map(|g| g.0), source: "Fig. 7-9 caption", cause: cause.clone(),
 note: None, },
            Row { what: "translation gain [mm]".into(), thesis: Some(0.015), ours: gain.map(|g| g.1), source: "Fig. 7-9 caption", cause,
 note: None, },
        ],
    ));
    tables
}

fn num(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:.3}"),
        Some(_) => "n/a".into(),
        None => "not run".into(),
    }
}

/// RMS of `f` over the successful (`ok`) or failed trials' first-fraction body offsets.
fn offset_rms(trials: &[TrialRecord], ok: bool, f: impl Fn(&[f64; 6]) -> f64) -> (f64, usize) {
    let v: Vec<f64> = trials
        .iter()
        .filter(|t| t.ok() == ok)
        .filter_map(|t| t.body_offsets.first().map(&f))
        .collect();
    (master::observer::rms(&v), v.len())
}

/// Stability of the plant's equilibria (issue #15): per scenario, how many of the equilibria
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

/// The status bullet of [`stability`]: the two-ROI rows' share of strict minima against the
/// issue's >= 99 %, and every scenario with a saddle.
fn stability_status(results: &[ScenarioResult]) -> String {
    let all = stability(results);
    if all.is_empty() {
        return "- **Stability of the equilibria**: not recorded (the anatomy has no `stability_margin` output).\n".into();
    }
    let two_roi = |name: &str| {
        results
            .iter()
            .any(|r| r.scenario.name == name && r.scenario.rois.len() == 2)
    };
    let (mut minima, mut recorded) = (0, 0);
    for (n, m, k, _) in &all {
        if two_roi(n) {
            minima += m;
            recorded += k;
        }
    }
    let saddles: Vec<String> = all
        .iter()
        .filter(|(_, m, k, _)| m < k)
        .map(|(n, m, k, s)| format!("`{n}` {} of {k} (smallest margin {s:.3e})", k - m))
        .collect();
    let smallest = all.iter().map(|a| a.3).fold(f64::INFINITY, f64::min);
    format!(
        "- **Stability of the equilibria** (`stability_margin` of `trials.csv`: the smallest eigenvalue of the Hessian of the total potential at the plant's equilibrium, at the start of each fraction and after each correction): in the two-ROI rows {minima} of {recorded} equilibria ({:.2} %) are strict minima (issue #15 asks for >= 99 %); {}; smallest margin over every row {smallest:.3e}.\n",
        100.0 * minima as f64 / recorded.max(1) as f64,
        if saddles.is_empty() {
            "no row has a saddle".to_string()
        } else {
            format!("saddles or flat directions (margin <= 0): {}", saddles.join(", "))
        }
    )
}

/// The status bullet on how whole the first corrections were (issue #15: >= 90 % applied
/// whole, the controller's nominal model stable at the whole step in >= 90 %), from the
/// monolithic re-run of the Table 7-2 scenarios ([`monolithic_first_correction`]).
fn first_correction_status(evidence: &Evidence) -> String {
    match &evidence.monolithic_first_correction {
        None => String::new(),
        Some(Err(e)) => {
            format!("- **First corrections**: the monolithic re-run was not computed: {e}.\n")
        }
        Some(Ok(v)) => {
            let parts: Vec<String> = v
                .iter()
                .map(|m| {
                    let whole = m.runs.saturating_sub(m.shortened);
                    format!(
                        "`{}`: {whole} of {} applied whole ({:.0} %; {} shortened by the step check, at {} of which the nominal model has no stable equilibrium at the whole step; {} of the whole ones end on a hard limit: piston range, step limit or F_max)",
                        m.scenario,
                        m.runs,
                        100.0 * whole as f64 / m.runs.max(1) as f64,
                        m.shortened,
                        m.unstable_at_whole_step,
                        m.limited
                    )
                })
                .collect();
            format!(
                "- **First corrections** (the monolithic re-run of the Table 7-2 scenarios with noise, as the co-simulated trials; issue #15 asks for >= 90 % applied whole and the nominal model stable at the whole step in >= 90 %): {}.\n",
                parts.join("; ")
            )
        }
    }
}

/// The status bullets on Tables 7-2 and 7-3: the thesis' two tables against each other under
/// Eq. (B-1), ours likewise, and Table 7-2 of `two_roi_fc_ob` taken apart.
fn tables_7_2_7_3_status(results: &[ScenarioResult]) -> String {
    let mut md = String::new();
    let (_, _, fc) = TABLE_7_2[0];
    let (r3, t3) = rms_3d_of_1d(&fc);
    let (_, sim_r, sim_t) = TABLE_7_3[2];
    let ratios: Vec<String> = TABLE_7_3[..2]
        .iter()
        .zip(TABLE_7_3_1D)
        .map(|((name, r, t), (r1, t1))| {
            format!(
                "{name} {r} deg = {:.2} x {r1}, {t} mm = {:.2} x {t1}",
                r / r1,
                t / t1
            )
        })
        .collect();
    let qm = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let ours = summary(results, "two_roi_fc_ob", 1).map(|s| {
        let v = [
            s.rotation_rms_1d_deg[0],
            s.rotation_rms_1d_deg[1],
            s.rotation_rms_1d_deg[2],
            s.translation_rms_1d_mm[0],
            s.translation_rms_1d_mm[1],
            s.translation_rms_1d_mm[2],
        ];
        let (a, b) = rms_3d_of_1d(&v);
        format!(
            " Ours (`two_roi_fc_ob`, iteration 1): sqrt of the sum of our squared 1D RMS is {a:.3} deg / {b:.3} mm, our 3D RMS {:.3} deg / {:.3} mm (the same records: 1D RMS per component pooled over trials and ROIs, room frame minus reference, Sec. 7-5-2), so our two tables agree with each other; our Table 7-3 agreeing with the thesis' is a comparison across the thesis' inconsistency and does not validate Table 7-2.",
            s.rotation_rms_deg, s.translation_rms_mm
        )
    });
    let _ = writeln!(
        md,
        "- **The thesis' Tables 7-2 and 7-3 against each other**: with independent components, Eq. (B-1) gives 3D RMS^2 = the sum of the 1D RMS^2; Table 7-2 (w/ FC) then gives {r3:.2} deg / {t3:.2} mm against Table 7-3's {sim_r} / {sim_t} (factor {:.2} / {:.2}). Table 7-3's other rows are 3 x the 1D figures they stand for ({}), not sqrt(3) x as Eq. (B-1) would make them, and 3 x the quadratic mean of Table 7-2 (w/ FC) is {:.2} deg / {:.2} mm; so Table 7-3 is not on Table 7-2's scale under Eq. (B-1), and Appendix B-3 defines no other.{}",
        sim_r / r3,
        sim_t / t3,
        ratios.join("; "),
        3.0 * qm(&fc[..3]),
        3.0 * qm(&fc[3..]),
        ours.unwrap_or_default()
    );
    if let Some(b) = results
        .iter()
        .find(|r| r.scenario.name == "two_roi_fc_ob")
        .and_then(|r| axis_breakdown(&r.trials))
    {
        let comps = |v: &[f64; 6]| {
            format!(
                "{:.3} {:.3} {:.3} deg, {:.3} {:.3} {:.3} mm",
                v[0], v[1], v[2], v[3], v[4], v[5]
            )
        };
        let offsets: Vec<String> = results
            .iter()
            .find(|r| r.scenario.name == "two_roi_fc_ob")
            .map(|r| {
                let ok: Vec<&TrialRecord> = r.trials.iter().filter(|t| t.ok()).collect();
                (0..6)
                    .filter(|&a| r.scenario.body_offset_sd[a] > 0.0)
                    .map(|a| {
                        let v: Vec<f64> = ok
                            .iter()
                            .filter_map(|t| t.body_offsets.first().map(|o| display(a, o[a])))
                            .collect();
                        format!(
                            "{} {:.2} {} (SD {:.2})",
                            COMPONENTS[a].2,
                            master::observer::rms(&v),
                            COMPONENTS[a].1,
                            display(a, r.scenario.body_offset_sd[a])
                        )
                    })
                    .collect()
            })
            .unwrap_or_default();
        let _ = writeln!(
            md,
            "- **Table 7-2 taken apart** (`two_roi_fc_ob`, {} trials, components LR CC AP): the first correction was applied whole in {}, shortened or limited (Saturated) in {}, held (nominal-model failure) in {}, not needed (aligned) in {}, released every membrane in {}. 1D RMS before it {}; after it {}; after a whole first correction {}. The X-ray's registration error {} (Table 3-1: 0.3 deg, 0.4 mm per component). Body offsets of these trials, RMS: {} (Eq. 7-39).",
            b.trials,
            b.whole,
            b.saturated,
            b.held,
            b.aligned,
            b.released,
            comps(&b.before),
            comps(&b.after),
            comps(&b.after_whole),
            comps(&b.registration),
            offsets.join(", ")
        );
    }
    md
}

/// The status section, written from the run: failures by cause, the survivors' bias, the
/// closed loop over the iterations, what the comparison establishes and what is missing.
pub fn status(results: &[ScenarioResult], evidence: &Evidence) -> String {
    use std::collections::BTreeMap;
    let mut md = String::new();
    let _ = writeln!(
        md,
        "## Status of this comparison (generated from this run)\n"
    );
    if results.is_empty() {
        let _ = writeln!(md, "Nothing was run.");
        return md;
    }
    let total: usize = results.iter().map(|r| r.trials.len()).sum();
    let failed: usize = results
        .iter()
        .map(|r| r.trials.iter().filter(|t| !t.ok()).count())
        .sum();
    let _ = writeln!(
        md,
        "**{failed} of {total} trials failed ({:.0} %)** and are excluded from every statistic above. By cause (each failed trial's typed cause, and each discarded fraction's in multi-fraction scenarios; `run.json` has the messages and causes in full):\n",
        100.0 * failed as f64 / total.max(1) as f64
    );
    let mut by: BTreeMap<FailureCause, BTreeMap<String, usize>> = BTreeMap::new();
    let mut add = |f: Option<&Failure>, m: &str, scenario: String| {
        *by.entry(failure_cause(f, m))
            .or_default()
            .entry(scenario)
            .or_default() += 1;
    };
    for r in results {
        for (t, e) in r.trials.iter().zip(&r.extras) {
            // Multi-fraction trials discard failed fractions and go on: count those too.
            for (_, m, f) in &e.failed_fractions {
                add(f.as_ref(), m, format!("{} (fractions)", r.scenario.name));
            }
            if let master::observer::TrialOutcome::Failed(m) = &t.outcome {
                if e.failed_fractions.last().map(|(_, x, _)| x) != Some(m) {
                    add(e.failure.as_ref(), m, r.scenario.name.clone());
                }
            }
        }
    }
    let mut causes: Vec<(usize, FailureCause, BTreeMap<String, usize>)> = by
        .into_iter()
        .map(|(c, m)| (m.values().sum(), c, m))
        .collect();
    causes.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
    let _ = writeln!(
        md,
        "| count | phase | component | what | scenarios (trials; fractions where marked) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|");
    for (n, c, m) in &causes {
        let scen: Vec<String> = m.iter().map(|(s, k)| format!("{s} {k}")).collect();
        let _ = writeln!(
            md,
            "| {n} | {} | {} | {} | {} |",
            c.phase,
            c.component,
            c.what.replace('|', "/"),
            scen.join(", ")
        );
    }
    let _ = writeln!(md);
    // Survivors' bias: body offsets of surviving vs failed trials of the default scenario.
    if let Some(r) = results.iter().find(|r| r.scenario.name == "two_roi_fc_ob") {
        let (rz_ok, n_ok) = offset_rms(&r.trials, true, |p| p[2].to_degrees());
        let (rz_bad, n_bad) = offset_rms(&r.trials, false, |p| p[2].to_degrees());
        let (t_ok, _) = offset_rms(&r.trials, true, |p| {
            (p[3] * p[3] + p[4] * p[4]).sqrt() * 1e3
        });
        let (t_bad, _) = offset_rms(&r.trials, false, |p| {
            (p[3] * p[3] + p[4] * p[4]).sqrt() * 1e3
        });
        if n_ok > 0 && n_bad > 0 {
            let _ = writeln!(
                md,
                "- **Survivors' bias** (`two_roi_fc_ob`): the RMS body offset of the {n_ok} surviving trials is {rz_ok:.2} deg (rz) and {t_ok:.2} mm (|t|, LR-CC), of the {n_bad} failed ones {rz_bad:.2} deg and {t_bad:.2} mm (Eq. 7-39 asks for 1 deg and {:.2} mm). {}",
                10f64.sqrt(),
                if t_ok < t_bad || rz_ok < rz_bad {
                    "The survivors are the smaller offsets: their statistics are not those of Eq. (7-39)."
                } else {
                    "The survivors' offsets are not smaller than the failed ones'."
                }
            );
        }
        // The closed loop over the iterations.
        let rows: Vec<&IterationSummary> = r.summary.iter().filter(|s| s.fraction == 0).collect();
        if rows.len() >= 2 && rows.iter().all(|s| s.trials > 0) {
            let rot: Vec<String> = rows
                .iter()
                .map(|s| format!("{:.3}", s.rotation_rms_deg))
                .collect();
            let tra: Vec<String> = rows
                .iter()
                .map(|s| format!("{:.3}", s.translation_rms_mm))
                .collect();
            let (first, last) = (rows[1], rows[rows.len() - 1]);
            let grows = |a: f64, b: f64| b > a * 1.05;
            let trend = match (
                grows(first.rotation_rms_deg, last.rotation_rms_deg),
                grows(first.translation_rms_mm, last.translation_rms_mm),
            ) {
                (true, true) => "both errors grow after the first correction (cause not established)",
                (true, false) => "the rotational error grows after the first correction (cause not established)",
                (false, true) => "the translational error grows after the first correction (cause not established)",
                (false, false) => "neither error grows after the first correction",
            };
            let _ = writeln!(
                md,
                "- **Over the iterations** (`two_roi_fc_ob`, survivors, `summary.csv`): 3D RMS rotation {} deg, translation {} mm for iterations 0..{}; {trend}.",
                rot.join(" / "),
                tra.join(" / "),
                rows.len() - 1
            );
        }
    }
    md.push_str(&tables_7_2_7_3_status(results));
    md.push_str(&stability_status(results));
    md.push_str(&first_correction_status(evidence));
    // What the comparison establishes.
    let aligned: Vec<&str> = ["two_roi_fc_ob", "two_roi_nofc_ob"].to_vec();
    let biased: Vec<String> = aligned
        .iter()
        .filter_map(|n| {
            let (f, t) = failures(results, n)?;
            (t > 0 && f as f64 / t as f64 > SURVIVOR_LIMIT).then(|| format!("`{n}` {f} of {t}"))
        })
        .collect();
    let worst = aligned
        .iter()
        .filter_map(|n| failures(results, n))
        .map(|(f, t)| f as f64 / t.max(1) as f64)
        .fold(0.0, f64::max);
    if !biased.is_empty() && worst <= SEVERE_LIMIT {
        let _ = writeln!(md, "- **What this establishes**: {} of the trials of the Table 7-2 / 7-3 scenarios fail ({}) and the failed ones have the larger offsets (above), so the statistics are over a somewhat biased set of survivors: **the figures of Tables 7-2, 7-3 and Figs. 7-3, 7-6 are indicative, not yet a valid comparison**; where they differ from the thesis by more than 30 % the cause is not established (no model difference has been shown to produce them). Table 7-4 is different: where the monolithic model, solved without FMI, gives the co-simulated figure (its cause column), that difference lies in the model, not in the co-simulation.", if worst > SURVIVOR_LIMIT { "up to ".to_string() + &format!("{:.0} %", 100.0 * worst) } else { String::new() }, biased.join(", "));
    } else if biased.is_empty() {
        let _ = writeln!(md, "- **What this establishes**: the Table 7-2 / 7-3 scenarios lose at most {:.0} % of their trials, so their statistics are over (nearly) the thesis' distribution of body offsets; causes of the differences are listed where shown, \"not established\" otherwise.", 100.0 * SURVIVOR_LIMIT);
    } else {
        let _ = writeln!(md, "- **What this establishes**: too many trials of the Table 7-2 / 7-3 scenarios fail ({}), so their statistics are over a biased set of survivors and **no figure of Tables 7-2, 7-3 or Figs. 7-3, 7-6 is yet a valid comparison with the thesis**; the differences are listed, their causes are not established. What the run does establish: the co-simulated system runs the thesis' procedure end to end, with the failures above as the open problem.", biased.join(", "));
    }
    // Table 7-4.
    let mono = match &evidence.monolithic_fixation {
        Some(Ok(v)) => Some(v),
        Some(Err(e)) => {
            let _ = writeln!(md, "- Table 7-4, monolithic cross-check not computed: {e}");
            None
        }
        None => None,
    };
    let mut fix = Vec::new();
    for (name, kind, _, rot_t, tra_t) in TABLE_7_4 {
        let Some(r) = results.iter().find(|r| r.scenario.name == name) else {
            continue;
        };
        let (rot, tra, n) = fixation_summary(&r.trials, &r.extras);
        let m = match mono.and_then(|v| v.iter().find(|m| m.moment == kind)) {
            Some(MonolithicFixation {
                errors: Ok((a, b)), ..
            }) => format!("; monolithic at the reference configuration {a:.3} deg / {b:.3} mm"),
            Some(MonolithicFixation { errors: Err(e), .. }) => {
                format!("; the monolithic model at the reference configuration finds no equilibrium under this moment ({e})")
            }
            None => String::new(),
        };
        fix.push(if n == 0 {
            format!(
                "{}: no trial completed the test{m} (thesis {rot_t} deg / {tra_t} mm)",
                kind.as_str()
            )
        } else {
            format!(
                "{}: {rot:.3} deg / {tra:.3} mm over {n} trials{m} (thesis {rot_t} / {tra_t})",
                kind.as_str()
            )
        });
    }
    if !fix.is_empty() {
        let _ = writeln!(
            md,
            "- **Table 7-4** (fixation after alignment, the moment on the anatomy with couch and pistons held; extension -M_x, the others both senses; `fixation.csv`): {}. Requirement (Table 3-1): 0.3 deg / 0.6 mm.",
            fix.join("; ")
        );
    }
    // Fig. 7-9 and the options the FMUs lack.
    for name in [PE_ON, PE_OFF] {
        let Some(r) = results.iter().find(|r| r.scenario.name == name) else {
            continue;
        };
        let lost: usize = r.extras.iter().map(|e| e.failed_fractions.len()).sum();
        let run: usize = r
            .extras
            .iter()
            .map(|e| e.estimates.len().max(e.failed_fractions.len()))
            .sum();
        let total = r.trials.len() * r.scenario.fractions as usize;
        let last = r
            .extras
            .iter()
            .flat_map(|e| {
                e.estimates.iter().filter(|est| {
                    !e.failed_fractions
                        .iter()
                        .any(|(f, _, _)| *f == est.fraction)
                })
            })
            .last();
        let est = match last {
            Some(l) if !r.estimate_names.is_empty() => {
                let v: Vec<String> = r
                    .estimate_names
                    .iter()
                    .zip(&l.values)
                    .map(|(n, v)| format!("`{n}` {v:.4}"))
                    .collect();
                format!(
                    "; estimates used in the last completed fraction ({}): {} (true neck length scale {}, head mass {:.3} kg)",
                    l.fraction,
                    v.join(", "),
                    r.scenario.patient.neck_length_scale,
                    r.scenario.patient.head_mass_at(l.fraction)
                )
            }
            _ => String::new(),
        };
        let _ = writeln!(
            md,
            "- **`{name}`** (Fig. 7-9): {} of {total} fractions completed ({lost} discarded, {} not reached){est}.",
            run.saturating_sub(lost),
            total.saturating_sub(run)
        );
    }
    if let Some(r) = results.iter().find(|r| r.scenario.name == PE_ON) {
        if r.estimate_names.is_empty() {
            let _ = writeln!(md, "- **Fig. 7-9 not reproduced**: the Controller FMU has no `estimated_*` outputs, so the parameter estimates (Sec. 7-4, Eq. 7-40) cannot be read.");
        } else if r
            .skipped
            .iter()
            .any(|(c, v)| c == "controller" && v == "parameter_estimation")
        {
            let _ = writeln!(md, "- **Fig. 7-9 not reproduced**: the Controller FMU has no `parameter_estimation` parameter.");
        }
    }
    let mut skipped: Vec<String> = results
        .iter()
        .flat_map(|r| r.skipped.iter().map(|(c, v)| format!("`{c}.{v}`")))
        .collect();
    skipped.sort();
    skipped.dedup();
    let noise = results.iter().any(|r| {
        r.scenario.measurement_noise
            && r.skipped
                .iter()
                .any(|(c, v)| c.starts_with("membrane") && v == "force_noise_sd")
    });
    if noise {
        let _ = writeln!(md, "- **Force measurement noise** (Sec. 7-5-1 step 4, v_F ~ N(0, I)) is not modelled: the Membrane FMU has no `force_noise_sd`.");
    } else {
        let _ = writeln!(md, "- **Force measurement noise** (Sec. 7-5-1 step 4): each membrane's `measured_force` (what the controller reads) carries N(0, ({} N)^2) noise where the scenario has measurement noise.", results.first().map_or(1.0, |r| r.scenario.force_noise_sd));
    }
    if !skipped.is_empty() {
        let _ = writeln!(
            md,
            "- Optional bindings the FMUs lack (skipped): {}.",
            skipped.join(", ")
        );
    }
    md
}

/// docs/validation.md: the tables, a cause for each difference above 30 % ("not
/// established" where none is shown), and the status section, all from `results`.
pub fn markdown(results: &[ScenarioResult], evidence: &Evidence, header: &str) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Validation: thesis Section 7-5 beside cradle\n");
    let _ = writeln!(md, "{header}\n");
    let _ = writeln!(md, "Thesis figures are typed from the thesis text (Section 7-5: Tables 7-2, 7-3, 7-4 and the captions of Figs. 7-3, 7-6, 7-9). Ours are from `cradle compare` (the run of `scenarios/thesis.csv`; per-scenario results in `results/`). A difference above 30 % carries a cause where one is shown by evidence, \"not established\" otherwise. Every part of this file, the status section included, is written by `cradle compare`.\n");
    if !results.is_empty() {
        let _ = writeln!(md, "## Trials per scenario\n");
        let _ = writeln!(md, "Failed trials (an FMU refused a step or a value, or the algebraic loop did not converge) are excluded from every statistic, as the thesis discards trials whose equilibrium fails (Sec. 7-5-1, 2c). Their causes are counted in the status section at the end.\n");
        let _ = writeln!(md, "| scenario | trials | failed |");
        let _ = writeln!(md, "|---|---|---|");
        for r in results {
            let failed = r.trials.iter().filter(|t| !t.ok()).count();
            let _ = writeln!(
                md,
                "| {} | {} | {} |",
                r.scenario.name,
                r.trials.len(),
                failed
            );
        }
        let _ = writeln!(md);
    }
    for (title, rows) in rows(results, evidence) {
        let _ = writeln!(md, "## {title}\n");
        let _ = writeln!(
            md,
            "| quantity | thesis | ours | difference | cause (> 30 %) | source |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|");
        for r in rows {
            let (diff, cause) = match (r.thesis, r.ours) {
                (Some(t), Some(o)) if o.is_finite() => {
                    let d = relative_difference(t, o);
                    let cause = if d > 0.3 {
                        r.cause.as_deref().unwrap_or("not established").to_string()
                    } else {
                        r.note
                            .as_deref()
                            .map_or(String::new(), |n| format!("(within 30 %) {n}"))
                    };
                    (format!("{:+.0} %", 100.0 * (o - t) / t), cause)
                }
                _ => ("-".to_string(), String::new()),
            };
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} |",
                r.what,
                num(r.thesis),
                num(r.ours),
                diff,
                cause,
                r.source
            );
        }
        let _ = writeln!(md);
    }
    md.push_str(&estimates_section(results));
    md.push_str(&sensitivity_section(evidence));
    md.push_str(&status(results, evidence));
    md
}

/// Fig. 7-9's estimates per fraction (the parameter-estimation scenario's `estimates.csv`),
/// beside the true values of Eq. (7-40), with the errors after the last iteration.
fn estimates_section(results: &[ScenarioResult]) -> String {
    let mut md = String::new();
    let Some(r) = results.iter().find(|r| r.scenario.name == PE_ON) else {
        return md;
    };
    if r.estimate_names.is_empty() {
        return md;
    }
    let _ = writeln!(
        md,
        "## Fig. 7-9: the controller's estimates per fraction (`{PE_ON}`, trial 0)\n"
    );
    let mut h = vec![
        "fraction".to_string(),
        "true neck length scale".into(),
        "true head mass [kg]".into(),
    ];
    h.extend(r.estimate_names.iter().map(|n| format!("`{n}`")));
    h.push("rotation RMS after the last iteration [deg]".into());
    h.push("translation RMS [mm]".into());
    let _ = writeln!(md, "| {} |", h.join(" | "));
    let _ = writeln!(md, "|{}", "---|".repeat(h.len()));
    if let (Some(t), Some(e)) = (r.trials.first(), r.extras.first()) {
        for est in &e.estimates {
            let last = r
                .summary
                .iter()
                .find(|s| s.fraction == est.fraction && s.iteration + 1 == r.scenario.iterations);
            let mut row = vec![
                est.fraction.to_string(),
                format!("{:.3}", r.scenario.patient.neck_length_scale),
                format!("{:.4}", r.scenario.patient.head_mass_at(est.fraction)),
            ];
            row.extend(est.values.iter().map(|v| format!("{v:.4}")));
            row.push(last.map_or("-".into(), |s| format!("{:.3}", s.rotation_rms_deg)));
            row.push(last.map_or("-".into(), |s| format!("{:.3}", s.translation_rms_mm)));
            let _ = writeln!(md, "| {} |", row.join(" | "));
        }
        if !t.ok() {
            let _ = writeln!(md, "\nThe trial failed after the fractions listed.");
        }
    }
    let _ = writeln!(md);
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_over_30_percent_get_a_cause_column_entry() {
        // With no results every "ours" is "not run" and no difference is computed; the
        // thesis numbers are there as typed (Table 7-3: 1.7 deg, 1.5 mm).
        let md = markdown(&[], &Evidence::default(), "header");
        assert!(
            md.contains("| rotations [deg] | 1.700 | not run | - |"),
            "{md}"
        );
        assert!(md.contains("| translations [mm] | 1.500 | not run | - |"));
        assert!((relative_difference(1.7, 2.21) - 0.3).abs() < 1e-12);
        assert!(md.contains("## Status of this comparison"), "{md}");
    }

    use master::observer::{IterationRecord, RoiRecord, TrialOutcome};
    use master::scenario::Roi;

    #[test]
    fn ap_rotation_below_the_thesis_is_explained_by_the_thesis_force_correction_inflation() {
        // Thesis Table 7-2: AP rotation 0.74 w/ FC, 0.34 w/o FC. Ours 0.45 / 0.42: below the
        // thesis w/ FC by 39 %, within 30 % w/o FC, and our FC raises it x1.07 < x2.18.
        let row = |thesis: f64, ours: f64| Row {
            what: String::new(),
            thesis: Some(thesis),
            ours: Some(ours),
            source: "Table 7-2",
            cause: Some("not established; measured: noise".into()),
            note: None,
        };
        let table = |ap_on: f64, ap_off: f64| -> Vec<Row> {
            (0..12)
                .map(|i| match i {
                    2 => row(TABLE_7_2[0].2[2], ap_on),
                    8 => row(TABLE_7_2[1].2[2], ap_off),
                    _ => row(1.0, 1.0),
                })
                .collect()
        };
        let mut rows = table(0.452, 0.418);
        fc_inflation_cause(&mut rows);
        let c = rows[2].cause.as_deref().unwrap();
        assert!(c.starts_with("below the thesis because"), "{c}");
        assert!(
            c.contains("x2.18") && c.contains("x1.08") && c.ends_with("measured: noise"),
            "{c}"
        );
        // Ours w/o FC far from the thesis': no such cause is claimed.
        let mut rows = table(0.452, 0.9);
        fc_inflation_cause(&mut rows);
        assert_eq!(
            rows[2].cause.as_deref(),
            Some("not established; measured: noise")
        );
    }

    #[test]
    fn the_failure_gate_names_scenarios_above_the_share_or_with_every_trial_failed() {
        // `cradle run`'s exit rule: 2 of 4 failed is within 0.5, 3 of 4 is not; 1 of 1 failed
        // is an error at any share.
        let scenarios = master::scenario::parse("name,seed\na,1\nb,2\nc,3\n", "t.csv").unwrap();
        let trial = |k: u32, ok: bool| TrialRecord {
            trial: k,
            seed: 0,
            body_offsets: vec![[0.0; 6]],
            iterations: vec![],
            outcome: if ok {
                TrialOutcome::Ok
            } else {
                TrialOutcome::Failed("x".into())
            },
        };
        let result = |s: &master::scenario::Scenario, oks: &[bool]| {
            ScenarioResult::of_records(
                s.clone(),
                oks.iter()
                    .enumerate()
                    .map(|(k, &ok)| trial(k as u32, ok))
                    .collect(),
                vec![Default::default(); oks.len()],
                vec![],
            )
        };
        let half = result(&scenarios[0], &[true, false, true, false]);
        let most = result(&scenarios[1], &[false, false, true, false]);
        let all = result(&scenarios[2], &[false]);
        let gate = master::report::failure_gate;
        assert_eq!(gate(std::slice::from_ref(&half), 0.5), Ok(()));
        let e = gate(&[half.clone(), most.clone()], 0.5).unwrap_err();
        assert!(
            e.contains("`b` 3 of 4 trials (75 %)") && !e.contains("`a`"),
            "{e}"
        );
        assert_eq!(gate(std::slice::from_ref(&most), 0.75), Ok(()));
        let e = gate(&[all], 1.0).unwrap_err();
        assert!(e.contains("`c` 1 of 1 trials (100 %)"), "{e}");
    }

    #[test]
    fn stability_counts_strict_minima_per_scenario_and_names_the_saddles() {
        // Four recorded equilibria, one a saddle (margin < 0) and one flat (margin 0, not a
        // strict minimum); an iteration without the output (a vendor's anatomy) is not counted.
        let scenario = master::scenario::parse("name,seed\ntwo,1\n", "t.csv").unwrap()[0].clone();
        assert_eq!(scenario.rois.len(), 2);
        let with = |m: Option<f64>| IterationRecord {
            stability_margin: m,
            ..iteration(0, 0, [0.0; 6], [0.0; 6])
        };
        let trial = |k: u32, its: Vec<IterationRecord>| TrialRecord {
            trial: k,
            seed: 0,
            body_offsets: vec![[0.0; 6]],
            iterations: its,
            outcome: TrialOutcome::Ok,
        };
        let result = ScenarioResult::of_records(
            scenario,
            vec![
                trial(0, vec![with(Some(2.0)), with(Some(-0.5))]),
                trial(1, vec![with(Some(0.0)), with(Some(7.0)), with(None)]),
            ],
            vec![Default::default(), Default::default()],
            vec![],
        );
        let results = [result];
        assert_eq!(stability(&results), vec![("two".to_string(), 2, 4, -0.5)]);
        let line = stability_status(&results);
        assert!(line.contains("2 of 4 equilibria (50.00 %)"), "{line}");
        assert!(
            line.contains("`two` 2 of 4 (smallest margin -5.000e-1)"),
            "{line}"
        );
    }

    /// A pose with rotation about LR `rx_deg` and translation along CC `ty_mm`, in rad and m.
    fn pose(rx_deg: f64, ty_mm: f64) -> [f64; 6] {
        [rx_deg.to_radians(), 0.0, 0.0, 0.0, ty_mm * 1e-3, 0.0]
    }

    /// Iteration `i` with body and skull at the given true poses; every registration is off by
    /// +0.3 deg about LR.
    fn iteration(i: u32, status: i64, body: [f64; 6], skull: [f64; 6]) -> IterationRecord {
        let roi = |roi, truth: [f64; 6]| {
            let mut measured = truth;
            measured[0] += 0.3f64.to_radians();
            RoiRecord {
                roi,
                truth,
                measured,
                valid: true,
            }
        };
        IterationRecord {
            fraction: 0,
            iteration: i,
            rois: vec![roi(Roi::Body, body), roi(Roi::Skull, skull)],
            forces: vec![15.0; 8],
            loop_iterations: 1,
            status: Some(status),
            stability_margin: Some(1.0),
        }
    }

    /// Three successful trials with CC body offsets 1, -2, 3 mm: before the correction the body
    /// sits at its offset and the skull nods by 1 deg per mm of it; after it the skull is at
    /// 0.1, -1, 2 deg and the body aligned. The first correction was whole, saturated, held.
    /// A fourth trial failed and must be ignored.
    fn records() -> Vec<TrialRecord> {
        let mut v: Vec<TrialRecord> = [(1.0, 0.1, 2), (-2.0, -1.0, 4), (3.0, 2.0, 6)]
            .into_iter()
            .enumerate()
            .map(|(k, (ty, after, status))| TrialRecord {
                trial: k as u32,
                seed: k as u64,
                body_offsets: vec![pose(0.0, ty)],
                iterations: vec![
                    iteration(0, status, pose(0.0, ty), pose(ty, 0.0)),
                    iteration(1, 2, pose(0.0, 0.0), pose(after, 0.0)),
                ],
                outcome: TrialOutcome::Ok,
            })
            .collect();
        v.push(TrialRecord {
            trial: 3,
            seed: 3,
            body_offsets: vec![pose(0.0, 50.0)],
            iterations: vec![iteration(0, 2, pose(9.0, 9.0), pose(9.0, 9.0))],
            outcome: TrialOutcome::Failed("x".into()),
        });
        v
    }

    #[test]
    fn table_7_2_rows_at_the_noise_floor_say_so_within_30_percent() {
        // Three trials of `two_roi_fc_ob`: after the first correction the body is aligned and
        // the skull off by +-0.3536 deg about LR, so the LR rotation RMS over both ROIs is
        // 0.3536 / sqrt 2 = 0.250 deg (thesis 0.27: -7 %); every registration is off by 0.3 deg
        // about LR (`iteration`), so one registration's error is 0.300 deg RMS, above ours: the
        // row notes the noise floor. CC translation is exact (0) and so is its registration:
        // no note there.
        let a = 0.5f64.sqrt() * 0.5;
        let trials: Vec<TrialRecord> = [a, -a, a]
            .into_iter()
            .enumerate()
            .map(|(k, after)| TrialRecord {
                trial: k as u32,
                seed: k as u64,
                body_offsets: vec![pose(0.0, 1.0)],
                iterations: vec![
                    iteration(0, 2, pose(0.0, 1.0), pose(1.0, 0.0)),
                    iteration(1, 2, pose(0.0, 0.0), pose(after, 0.0)),
                ],
                outcome: TrialOutcome::Ok,
            })
            .collect();
        let scenario =
            master::scenario::parse("name,seed\ntwo_roi_fc_ob,1\n", "t.csv").unwrap()[0].clone();
        let summary = master::observer::summarise(&scenario, &trials);
        let extras = vec![Default::default(); trials.len()];
        let result = ScenarioResult::of_records(scenario, trials, extras, summary);
        let md = markdown(&[result], &Evidence::default(), "header");
        let row = md
            .lines()
            .find(|l| l.starts_with("| w/ FC, rotation LR [deg]"))
            .unwrap();
        assert!(
            row.contains("| 0.270 | 0.250 | -7 % | (within 30 %) at the X-ray's noise floor: below one registration's error in this component, 0.300 deg RMS"),
            "{row}"
        );
        let cc = md
            .lines()
            .find(|l| l.starts_with("| w/ FC, translation CC [mm]"))
            .unwrap();
        assert!(!cc.contains("noise floor"), "{cc}");
    }

    #[test]
    fn axis_breakdown_by_hand() {
        let b = axis_breakdown(&records()).unwrap();
        assert_eq!(
            (b.trials, b.whole, b.saturated, b.held, b.aligned),
            (3, 1, 1, 1, 0)
        );
        let close = |x: f64, y: f64| (x - y).abs() < 1e-12;
        // Rotation about LR, pooled over 3 trials x 2 ROIs (the body's are 0):
        // before sqrt((1 + 4 + 9) / 6), after sqrt((0.01 + 1 + 4) / 6), deg.
        assert!(close(b.before[0], (14.0f64 / 6.0).sqrt()), "{b:?}");
        assert!(close(b.after[0], (5.01f64 / 6.0).sqrt()));
        // The whole-step trial alone: after sqrt(0.01 / 2), before sqrt(1 / 2).
        assert!(close(b.after_whole[0], (0.005f64).sqrt()));
        assert!(close(b.before_whole[0], (0.5f64).sqrt()));
        // Saturated and held carry (1 + 4) / 5.01 of the squared error after.
        assert!(close(b.share_not_whole[0], 5.0 / 5.01));
        // Per ROI after: skull sqrt(5.01 / 3), body 0.
        let skull = b.by_roi.iter().find(|(r, _)| *r == Roi::Skull).unwrap().1;
        let body = b.by_roi.iter().find(|(r, _)| *r == Roi::Body).unwrap().1;
        assert!(close(skull[0], (5.01f64 / 3.0).sqrt()) && body[0] == 0.0);
        // Translation along CC before: body 1, -2, 3 mm, skull 0.
        assert!(close(b.before[4], (14.0f64 / 6.0).sqrt()));
        // Origin of the skull's nod: 1 deg per mm of the CC offset (index 4), exactly linear.
        let (roi, k, slope, r2) = b.origin[0].unwrap();
        assert_eq!((roi, k), (Roi::Skull, 4));
        assert!(close(slope, 1.0) && close(r2, 1.0), "{slope} {r2}");
        // The body's CC translation follows its own offset one to one.
        let (roi, k, slope, _) = b.origin[4].unwrap();
        assert_eq!((roi, k), (Roi::Body, 4));
        assert!(close(slope, 1.0));
        // Registration error: +0.3 deg about LR on every valid registration, 0 elsewhere.
        assert!(close(b.registration[0], 0.3) && b.registration[4] == 0.0);
    }

    #[test]
    fn released_trials_are_counted_apart() {
        // The held trial of `records` released instead: its skull at 2 deg after is 4 of the
        // 5.01 deg^2 summed; without it sqrt((0.01 + 1) / 4).
        let mut v = records();
        v[2].iterations[0].status = Some(status_code::RELEASED);
        let b = axis_breakdown(&v).unwrap();
        assert_eq!((b.held, b.released, b.saturated), (0, 1, 1));
        assert!((b.share_released[0] - 4.0 / 5.01).abs() < 1e-12);
        assert!((b.after_not_released[0] - (1.01f64 / 4.0).sqrt()).abs() < 1e-12);
        assert_eq!(b.released_max_force, 15.0);
        assert!((b.share_not_whole[0] - 5.0 / 5.01).abs() < 1e-12);
        let c = table_7_2_cause(0, 0.27, &b, None, 40.0);
        assert!(
            c.starts_with("membranes released by the safety layer"),
            "{c}"
        );
        assert!(c.contains("carry 80 %"), "{c}");
    }

    #[test]
    fn eq_b_1_on_table_7_2() {
        // sqrt(0.27^2 + 0.36^2 + 0.74^2) = sqrt(0.7501), sqrt(0.72^2 + 0.29^2 + 0.40^2) =
        // sqrt(0.7625) (by hand): the thesis' 3D RMS implied by Table 7-2 w/ FC.
        let (r, t) = rms_3d_of_1d(&TABLE_7_2[0].2);
        assert!((r - 0.7501f64.sqrt()).abs() < 1e-12 && (t - 0.7625f64.sqrt()).abs() < 1e-12);
    }

    fn breakdown(after: f64, after_whole: f64, share: f64) -> AxisBreakdown {
        AxisBreakdown {
            trials: 10,
            whole: 3,
            saturated: 6,
            held: 1,
            aligned: 0,
            released: 0,
            released_max_force: f64::NAN,
            before: [2.0; 6],
            after: [after; 6],
            after_whole: [after_whole; 6],
            before_whole: [1.0; 6],
            share_not_whole: [share; 6],
            share_released: [0.0; 6],
            after_not_released: [after; 6],
            by_roi: vec![(Roi::Skull, [after; 6])],
            origin: [None; 6],
            registration: [0.3; 6],
        }
    }

    #[test]
    fn table_7_2_cause_only_when_the_numbers_show_it() {
        // Ours 1.0 against 0.27: the whole-step trials give 0.3 (within 30 % of 0.27) and the
        // others carry 90 % of the squared error: incomplete first correction.
        let c = table_7_2_cause(0, 0.27, &breakdown(1.0, 0.3, 0.9), None, 40.0);
        assert!(c.starts_with("incomplete first correction"), "{c}");
        assert!(c.contains("give 0.300") && c.contains("carry 90 %"), "{c}");
        // The whole-step trials as large as the thesis x 1.5: not established.
        let c = table_7_2_cause(0, 0.27, &breakdown(1.0, 0.41, 0.9), None, 40.0);
        assert!(c.starts_with("not established"), "{c}");
        // Ours 0.19 below 0.36; before the correction 2.0 > 0.36, so not established even
        // though without noise only 0.1 is left.
        let mono = MonolithicFirstCorrection {
            scenario: "s".into(),
            trials: 10,
            noise_free: [0.1; 6],
            noise_free_trials: 10,
            shortened: 0,
            unstable_at_whole_step: 0,
            shortened_scale: f64::NAN,
            limited: 0,
            whole_steps: [f64::NAN; 6],
            whole_steps_failed: 0,
            runs: 10,
            without_offset: [None; 6],
        };
        let c = table_7_2_cause(1, 0.36, &breakdown(0.19, 0.2, 0.5), Some(&mono), 40.0);
        assert!(c.starts_with("not established"), "{c}");
        // With little to correct (before 0.06) it is measurement noise: 0.1^2 <= 0.19^2 / 2.
        let mut b = breakdown(0.19, 0.2, 0.5);
        b.before = [0.06; 6];
        let c = table_7_2_cause(1, 0.36, &b, Some(&mono), 40.0);
        assert!(c.starts_with("ours is measurement noise"), "{c}");
        // Without the monolithic noise-free figure the noise share is not shown.
        let c = table_7_2_cause(1, 0.36, &b, None, 40.0);
        assert!(c.starts_with("not established"), "{c}");
    }

    #[test]
    fn failures_are_classified_by_phase_component_and_cause() {
        let f = |phase, component: Option<&str>, cause| Failure {
            phase,
            component: component.map(str::to_string),
            cause,
        };
        let step = f(Phase::Step, Some("anatomy"), Cause::NoEquilibrium);
        let c = failure_cause(Some(&step), "");
        assert_eq!(
            (c.phase, c.component.as_str()),
            ("correction step", "anatomy")
        );
        assert!(c.what.starts_with("no equilibrium"), "{c:?}");
        let init = f(
            Phase::Initialisation,
            Some("controller"),
            Cause::ControllerRefused,
        );
        let c = failure_cause(Some(&init), "");
        assert_eq!(
            (c.phase, c.component.as_str()),
            ("initialisation", "controller")
        );
        assert!(c.what.contains("7-38"), "{c:?}");
        let fix = f(
            Phase::Fixation,
            Some("membrane_7"),
            Cause::MembraneTableRange,
        );
        let c = failure_cause(Some(&fix), "");
        assert_eq!(
            (c.phase, c.component.as_str()),
            ("fixation test", "membrane_i")
        );
        let other = f(
            Phase::Step,
            Some("xray"),
            Cause::Fmi {
                model: master::outcome::ModelKind::Other,
                status: None,
            },
        );
        assert!(failure_cause(Some(&other), "").what.starts_with("other:"));
        let lp = f(Phase::Step, None, Cause::LoopNotConverged);
        assert_eq!(failure_cause(Some(&lp), "").component, "master");
        // The message does not take part: two that differ in their numbers are one cause.
        let guard = f(Phase::Fixation, Some("anatomy"), Cause::HeadOffDevice);
        assert_eq!(
            failure_cause(Some(&guard), "q_2 = 0.0160"),
            failure_cause(Some(&guard), "q_2 = 0.0225")
        );
        assert!(failure_cause(Some(&guard), "")
            .what
            .contains("tested range"));
        let released = f(Phase::Step, None, Cause::Released);
        assert!(failure_cause(Some(&released), "")
            .what
            .starts_with("released"));
        // Without a typed failure: other, with the message's start.
        assert_eq!(
            failure_cause(None, "something new").what,
            "other: something new"
        );
    }
}
