//! Table 7-2's 1D errors of one scenario taken apart ([`AxisBreakdown`]): from the successful
//! trials' records of the first fraction, before and after the first correction, per ROI, by
//! what the controller did with the first correction, and where the error comes from.

use master::observer::TrialRecord;

use super::super::status_code;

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
pub(crate) fn display(a: usize, v: f64) -> f64 {
    if a < 3 {
        v.to_degrees()
    } else {
        v * 1e3
    }
}

/// Straight-line fit `y = a + b x`: (b, R^2); `None` if `x` has no variance.
pub(crate) fn line_fit(x: &[f64], y: &[f64]) -> Option<(f64, f64)> {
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
    // The share of the squared error after the first correction that the trials `sel` carry.
    let share = |sel: &dyn Fn(&TrialRecord) -> bool, a: usize| {
        let total = sumsq(&comp(&all, 1, a));
        if total > 0.0 {
            sumsq(&comp(sel, 1, a)) / total
        } else {
            f64::NAN
        }
    };
    let rois: Vec<master::scenario::Roi> = ok[0].iterations[0].rois.iter().map(|r| r.roi).collect();
    let by_roi = after_by_roi(&ok, &rois);
    let origin = origin(&ok, &rois);
    let registration = registration(&ok);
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
        share_not_whole: std::array::from_fn(|a| share(&not_whole, a)),
        share_released: std::array::from_fn(|a| share(&released, a)),
        after_not_released: std::array::from_fn(|a| rms(&comp(&kept, 1, a))),
        by_roi,
        origin,
        registration,
    })
}

/// After the first correction, per ROI of `rois`: 1D RMS over the trials `ok`.
fn after_by_roi(
    ok: &[&TrialRecord],
    rois: &[master::scenario::Roi],
) -> Vec<(master::scenario::Roi, [f64; 6])> {
    use master::observer::rms;
    rois.iter()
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
        .collect()
}

/// [`AxisBreakdown::origin`] of the trials `ok`, per component.
fn origin(
    ok: &[&TrialRecord],
    rois: &[master::scenario::Roi],
) -> [Option<(master::scenario::Roi, usize, f64, f64)>; 6] {
    use master::observer::rms;
    std::array::from_fn(|a| {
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
    })
}

/// [`AxisBreakdown::registration`] of the trials `ok`, per component.
fn registration(ok: &[&TrialRecord]) -> [f64; 6] {
    use master::observer::rms;
    std::array::from_fn(|a| {
        let v: Vec<f64> = ok
            .iter()
            .flat_map(|t| t.iterations.iter().filter(|r| r.fraction == 0))
            .flat_map(|r| r.rois.iter())
            .filter(|roi| roi.valid)
            .map(|roi| display(a, roi.measured[a] - roi.truth[a]))
            .collect();
        rms(&v)
    })
}
