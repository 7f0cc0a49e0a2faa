//! docs/validation.md in markdown: the trials per scenario, a table per compared table of
//! [`super::rows`], Fig. 7-9's estimates, the sensitivity table and the status section
//! ([`status`]).

pub mod status;

use std::fmt::Write as _;

use master::report::ScenarioResult;

use super::evidence::relative_difference;
use super::rows::rows;
use super::thesis::{PE_ON, TABLE_7_2, TABLE_7_4};
use super::Evidence;
use status::status;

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

pub(crate) fn num(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:.3}"),
        Some(_) => "n/a".into(),
        None => "not run".into(),
    }
}

/// Fig. 7-9's estimates per fraction (the parameter-estimation scenario's `estimates.csv`),
/// beside the true values of Eq. (7-40), with the errors after the last iteration.
pub(crate) fn estimates_section(results: &[ScenarioResult]) -> String {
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

/// The section of [`sensitivity_rows`]: the figures beside the thesis'.
pub(crate) fn sensitivity_section(evidence: &Evidence) -> String {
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
