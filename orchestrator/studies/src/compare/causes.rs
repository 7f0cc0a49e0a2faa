//! The cause column: what the evidence establishes about a difference above 30 %, and when a
//! row only says "not established" with the scenarios' failure share.

use master::report::ScenarioResult;

use super::evidence::breakdown::AxisBreakdown;
use super::evidence::monolithic::MonolithicFirstCorrection;
use super::evidence::{failures, relative_difference};
use super::thesis::COMPONENTS;
use super::Row;

/// Above this share of failed trials a scenario's statistics are over a biased set of survivors.
pub(crate) const SURVIVOR_LIMIT: f64 = 0.1;

/// Above this share the survivors are no longer even indicative of the scenario.
pub(crate) const SEVERE_LIMIT: f64 = 0.3;

/// "not established" with the failure share of the scenarios a row comes from, when above
/// [`SURVIVOR_LIMIT`].
pub(crate) fn not_established(results: &[ScenarioResult], names: &[&str]) -> Option<String> {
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
    let ours = b.after[a];
    let noise_free = mono.map(|m| m.noise_free[a]).filter(|v| v.is_finite());
    let mut facts = Vec::new();
    let released = released_fact(a, b, f_max);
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
        facts.extend(above_the_thesis(a, b, mono, noise_free));
        if b.share_not_whole[a] >= 0.5 && b.after_whole[a] <= 1.3 * thesis {
            return format!(
            "incomplete first correction (a model difference: where our anatomy and membranes lose a stable equilibrium within the correction, which part of the model makes it so is not established): {}",
            facts.join("; ")
        );
        }
    } else {
        facts.extend(below_the_thesis(a, thesis, b, noise_free));
        // Noise carries at least half of the squared error: noise_free^2 <= ours^2 / 2.
        if noise_free.is_some_and(|v| v * v <= 0.5 * ours * ours) && b.before[a] < thesis {
            return format!(
            "ours is measurement noise: {}; what makes the thesis' figure larger is not established",
            facts.join("; ")
        );
        }
    }
    format!("not established; measured: {}", facts.join("; "))
}

/// The fact of the trials whose first correction released every membrane, if any.
fn released_fact(a: usize, b: &AxisBreakdown, f_max: f64) -> Option<String> {
    let (_, u, _) = COMPONENTS[a];
    (b.released > 0).then(|| {
        format!(
            "in {} of {} trials the first correction released every membrane (status Released: the safety layer's last resort when a measured force above F_max = {f_max} N cannot be relieved within one piston step; up to {:.1} N before it) and the head dropped towards the base plates; these carry {:.0} % of the squared error, without them {:.3} {u}",
            b.released,
            b.trials,
            b.released_max_force,
            100.0 * b.share_released[a],
            b.after_not_released[a]
        )
    })
}

/// The facts of component `a` when ours is above the thesis: what is left after the first
/// correction, where it comes from, how whole the first corrections were, and the monolithic
/// re-run without the step check and without noise.
fn above_the_thesis(
    a: usize,
    b: &AxisBreakdown,
    mono: Option<&MonolithicFirstCorrection>,
    noise_free: Option<f64>,
) -> Vec<String> {
    let (_, u, _) = COMPONENTS[a];
    let ours = b.after[a];
    let rois: Vec<String> = b
        .by_roi
        .iter()
        .map(|(r, v)| format!("{} {:.3}", r.as_str(), v[a]))
        .collect();
    let mut facts = Vec::new();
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
            if body.is_some_and(|(_, v)| v[a] * v[a] >= 0.5 * ours * ours * b.by_roi.len() as f64) {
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
    facts
}

/// The facts of component `a` when ours is at or below the thesis: the X-ray's registration
/// error, ours without noise, and what there was to correct.
fn below_the_thesis(
    a: usize,
    thesis: f64,
    b: &AxisBreakdown,
    noise_free: Option<f64>,
) -> Vec<String> {
    let (_, u, _) = COMPONENTS[a];
    let mut facts = Vec::new();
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
        if b.before[a] < thesis {
            "little"
        } else {
            "more"
        }
    ));
    facts
}

/// Table 7-2's AP rotation with force correction, where ours is below the thesis by more than
/// 30 %: the thesis' own rows show its force correction doubling this component (w/o FC 0.34,
/// w/ FC 0.74 deg; "the rotational error in AP-direction has doubled", Sec. 7-5-2, which it
/// ascribes to the back actuators being left out of the force correction). When ours without
/// force correction is within 30 % of the thesis' and our force correction raises it by less,
/// the difference is that inflation, and the row says so with the figures. `rows` holds the
/// w/ FC components then the w/o FC ones, in [`TABLE_7_2`]'s order.
pub(crate) fn fc_inflation_cause(rows: &mut [Row]) {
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
