//! The compared rows of every table: each thesis figure ([`super::thesis`]) beside ours from
//! the run, with its cause ([`super::causes`]) from the evidence.

use master::observer::fixation_summary;
use master::report::ScenarioResult;

use super::causes::{fc_inflation_cause, not_established, table_7_2_cause};
use super::evidence::breakdown::axis_breakdown;
use super::evidence::{components_1d, mean_last_iteration, relative_difference, summary};
use super::thesis::{COMPONENTS, PE_OFF, PE_ON, TABLE_7_2, TABLE_7_4};
use super::{Evidence, Row};

/// A compared table: its title and rows.
pub type Table = (&'static str, Vec<Row>);

/// The rows of every table compared.
pub fn rows(results: &[ScenarioResult], evidence: &Evidence) -> Vec<Table> {
    vec![
        table_7_2(results, evidence),
        table_7_3(results),
        table_7_4(results, evidence),
        fig_7_3(results),
        fig_7_6(results),
        fig_7_9(results),
    ]
}

fn table_7_2(results: &[ScenarioResult], evidence: &Evidence) -> Table {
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
        let ours = s.map(components_1d);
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
    (
        "Table 7-2: 1D RMS alignment errors after one correction (body + skull)",
        r72,
    )
}

fn table_7_3(results: &[ScenarioResult]) -> Table {
    // Table 7-3: 3D RMS errors after a single iteration, two ROIs, w/ FC and observer.
    let s = summary(results, "two_roi_fc_ob", 1);
    let cause = not_established(results, &["two_roi_fc_ob"]);
    (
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
    )
}

fn table_7_4(results: &[ScenarioResult], evidence: &Evidence) -> Table {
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
    (
        "Table 7-4: 1D fixation errors under an applied moment (RMS over trials of the worst component and sense; extension -M_x only)",
        r74,
    )
}

fn fig_7_3(results: &[ScenarioResult]) -> Table {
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
    (
        "Fig. 7-3: 95th percentile of the 3D errors after one correction (requirements 1.1 deg, 1.9 mm)",
        vec![
            row("w/ FC, rotation p95 [deg] (thesis: above 1.1)", fc.map(|s| s.rotation_p95_deg)),
            row("w/ FC, translation p95 [mm] (thesis: below 1.9)", fc.map(|s| s.translation_p95_mm)),
            row("w/o FC, rotation p95 [deg] (thesis: below 1.1)", nofc.map(|s| s.rotation_p95_deg)),
            row("w/o FC, translation p95 [mm] (thesis: below 1.9)", nofc.map(|s| s.translation_p95_mm)),
        ],
    )
}

fn fig_7_6(results: &[ScenarioResult]) -> Table {
    // Fig. 7-6: (a) four ROIs: upper whisker of the translational error after one iteration
    // at 6.5 mm; (b) doubled offset: rotational error doubles (ratio to the two-ROI case 2).
    let fc = summary(results, "two_roi_fc_ob", 1);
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
    (
        "Fig. 7-6: more than two ROIs",
        vec![
            Row { what: "(a) four ROIs: upper whisker (99.3 %) of the translational error after one iteration [mm]".into(), thesis: Some(6.5), ours: whisker, source: "Fig. 7-6a caption", cause: not_established(results, &["four_roi"]),
 note: None, },
            Row { what: "(b) doubled offset: rotational RMS over the two-ROI case".into(), thesis: Some(2.0), ours: ratio, source: "Fig. 7-6b caption", cause: not_established(results, &["three_roi_double_offset", "two_roi_fc_ob"]),
 note: None, },
        ],
    )
}

fn fig_7_9(results: &[ScenarioResult]) -> Table {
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
    (
        "Fig. 7-9: gain of parameter estimation over ten fractions (mean 3D RMS after the last iteration, without minus with)",
        vec![
            Row { what: "rotation gain [deg]".into(), thesis: Some(4e-3), ours: gain.map(|g| g.0), source: "Fig. 7-9 caption", cause: cause.clone(),
 note: None, },
            Row { what: "translation gain [mm]".into(), thesis: Some(0.015), ours: gain.map(|g| g.1), source: "Fig. 7-9 caption", cause,
 note: None, },
        ],
    )
}
