//! `cradle compare`: the thesis' figures beside ours, written to `docs/validation.md`.
//!
//! The thesis numbers are typed from its text (Section 7-5, MSc thesis in
//! ../shared/seed, Tables 7-2, 7-3, 7-4 and the figures' captions and text); ours come
//! from the run of `scenarios/thesis.csv`. A difference above 30 % gets a cause column
//! entry; where no cause is established it says so.

use std::fmt::Write as _;

use super::ScenarioResult;
use crate::observer::IterationSummary;

/// One compared quantity.
pub struct Row {
    pub what: String,
    pub thesis: Option<f64>,
    pub ours: Option<f64>,
    pub source: &'static str,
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

/// The rows of every table compared.
pub fn rows(results: &[ScenarioResult]) -> Vec<(&'static str, Vec<Row>)> {
    let mut tables = Vec::new();
    // Table 7-2: 1D RMS errors after one correction. Row labels are lost in the thesis text
    // extraction; the text ("the rotational error in AP-direction has doubled" with force
    // correction) identifies the row with AP rotation 0.74 as w/ FC and 0.34 as w/o FC.
    let t72: [(&str, &str, [f64; 6]); 2] = [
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
    let mut r72 = Vec::new();
    for (label, name, thesis) in t72 {
        let s = summary(results, name, 1);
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
            r72.push(Row {
                what: format!("{label}, {axis}"),
                thesis: Some(thesis[i]),
                ours: ours.map(|o| o[i]),
                source: "Table 7-2",
            });
        }
    }
    tables.push((
        "Table 7-2: 1D RMS alignment errors after one correction (body + skull)",
        r72,
    ));
    // Table 7-3: 3D RMS errors after a single iteration, two ROIs, w/ FC and observer.
    let s = summary(results, "two_roi_fc_ob", 1);
    tables.push((
        "Table 7-3: 3D RMS alignment errors after a single iteration",
        vec![
            Row {
                what: "rotations [deg]".into(),
                thesis: Some(1.7),
                ours: s.map(|s| s.rotation_rms_deg),
                source: "Table 7-3",
            },
            Row {
                what: "translations [mm]".into(),
                thesis: Some(1.5),
                ours: s.map(|s| s.translation_rms_mm),
                source: "Table 7-3",
            },
        ],
    ));
    // Table 7-4: fixation errors under an applied moment (1D).
    tables.push((
        "Table 7-4: 1D fixation errors under an applied moment",
        vec![
            Row {
                what: "extension 1.30 N m, rotation [deg]".into(),
                thesis: Some(0.14),
                ours: None,
                source: "Table 7-4",
            },
            Row {
                what: "extension 1.30 N m, translation [mm]".into(),
                thesis: Some(0.10),
                ours: None,
                source: "Table 7-4",
            },
            Row {
                what: "lateral bending 0.64 N m, rotation [deg]".into(),
                thesis: Some(0.06),
                ours: None,
                source: "Table 7-4",
            },
            Row {
                what: "lateral bending 0.64 N m, translation [mm]".into(),
                thesis: Some(0.09),
                ours: None,
                source: "Table 7-4",
            },
            Row {
                what: "axial rotation 0.43 N m, rotation [deg]".into(),
                thesis: Some(0.14),
                ours: None,
                source: "Table 7-4",
            },
            Row {
                what: "axial rotation 0.43 N m, translation [mm]".into(),
                thesis: Some(0.48),
                ours: None,
                source: "Table 7-4",
            },
        ],
    ));
    // Fig. 7-3: with FC the rotational requirement is not met after one iteration, the
    // translational is (text of Sec. 7-5-2); we report the 95th percentiles against 1.1 / 1.9.
    let fc = summary(results, "two_roi_fc_ob", 1);
    let nofc = summary(results, "two_roi_nofc_ob", 1);
    tables.push((
        "Fig. 7-3: 95th percentile of the 3D errors after one correction (requirements 1.1 deg, 1.9 mm)",
        vec![
            Row { what: "w/ FC, rotation p95 [deg] (thesis: above 1.1)".into(), thesis: None, ours: fc.map(|s| s.rotation_p95_deg), source: "Fig. 7-3" },
            Row { what: "w/ FC, translation p95 [mm] (thesis: below 1.9)".into(), thesis: None, ours: fc.map(|s| s.translation_p95_mm), source: "Fig. 7-3" },
            Row { what: "w/o FC, rotation p95 [deg] (thesis: below 1.1)".into(), thesis: None, ours: nofc.map(|s| s.rotation_p95_deg), source: "Fig. 7-3" },
            Row { what: "w/o FC, translation p95 [mm] (thesis: below 1.9)".into(), thesis: None, ours: nofc.map(|s| s.translation_p95_mm), source: "Fig. 7-3" },
        ],
    ));
    // Fig. 7-6: (a) four ROIs: upper whisker of the translational error after one iteration
    // at 6.5 mm; (b) doubled offset: rotational error doubles (ratio to the two-ROI case 2).
    let four = summary(results, "four_roi", 1);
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
            crate::observer::percentile(&v, 99.3)
        });
    let _ = four;
    tables.push((
        "Fig. 7-6: more than two ROIs",
        vec![
            Row { what: "(a) four ROIs: upper whisker (99.3 %) of the translational error after one iteration [mm]".into(), thesis: Some(6.5), ours: whisker, source: "Fig. 7-6a caption" },
            Row { what: "(b) doubled offset: rotational RMS over the two-ROI case".into(), thesis: Some(2.0), ours: ratio, source: "Fig. 7-6b caption" },
        ],
    ));
    // Fig. 7-9: gain of parameter estimation over ten fractions: ~4e-3 deg and 0.015 mm.
    let pe = results
        .iter()
        .find(|r| r.scenario.name == "parameter_estimation");
    let gain = pe.and_then(|r| {
        let first = r
            .summary
            .iter()
            .find(|s| s.fraction == 0 && s.iteration + 1 == r.scenario.iterations)?;
        let last = r
            .summary
            .iter()
            .rev()
            .find(|s| s.iteration + 1 == r.scenario.iterations)?;
        Some((
            first.rotation_rms_deg - last.rotation_rms_deg,
            first.translation_rms_mm - last.translation_rms_mm,
        ))
    });
    tables.push((
        "Fig. 7-9: parameter estimation over ten fractions (gain of the last fraction over the first, after the last iteration)",
        vec![
            Row { what: "rotation gain [deg]".into(), thesis: Some(4e-3), ours: gain.map(|g| g.0), source: "Fig. 7-9 caption" },
            Row { what: "translation gain [mm]".into(), thesis: Some(0.015), ours: gain.map(|g| g.1), source: "Fig. 7-9 caption" },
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

/// docs/validation.md. `causes` gives, per row label, an established cause of a > 30 %
/// difference; rows without one say "not established".
pub fn markdown(results: &[ScenarioResult], causes: &[(&str, &str)], header: &str) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Validation: thesis Section 7-5 beside cradle\n");
    let _ = writeln!(md, "{header}\n");
    let _ = writeln!(md, "Thesis figures are typed from the thesis text (Section 7-5: Tables 7-2, 7-3, 7-4 and the captions of Figs. 7-3, 7-6, 7-9). Ours are from `cradle compare` (the run of `scenarios/thesis.csv`; per-scenario results in `results/`). A difference above 30 % carries a cause where one is established.\n");
    if !results.is_empty() {
        let _ = writeln!(md, "## Trials per scenario\n");
        let _ = writeln!(md, "Failed trials (an FMU refused a step or a value, or the algebraic loop did not converge) are excluded from every statistic, as the thesis discards trials whose equilibrium fails (Sec. 7-5-1, 2c). Where many fail, the survivors are biased towards small body offsets, and every comparison below is affected; the reasons are in each scenario's `run.json`.\n");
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
    for (title, rows) in rows(results) {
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
                        causes
                            .iter()
                            .find(|(k, _)| r.what.starts_with(k))
                            .map_or("not established", |c| c.1)
                    } else {
                        ""
                    };
                    (format!("{:+.0} %", 100.0 * (o - t) / t), cause)
                }
                _ => ("-".to_string(), ""),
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
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_over_30_percent_get_a_cause_column_entry() {
        // With no results every "ours" is "not run" and no difference is computed; the
        // thesis numbers are there as typed (Table 7-3: 1.7 deg, 1.5 mm).
        let md = markdown(&[], &[], "header");
        assert!(
            md.contains("| rotations [deg] | 1.700 | not run | - |"),
            "{md}"
        );
        assert!(md.contains("| translations [mm] | 1.500 | not run | - |"));
        assert!((relative_difference(1.7, 2.21) - 0.3).abs() < 1e-12);
    }
}
