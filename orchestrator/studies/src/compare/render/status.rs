//! The status section of docs/validation.md, written from the run: failures by cause, the
//! survivors' bias, the closed loop over the iterations, Tables 7-2 and 7-3 against each
//! other, the stability of the equilibria, the first corrections, what the comparison
//! establishes, and what the FMUs lack.

use std::fmt::Write as _;

use master::observer::{fixation_summary, IterationSummary, TrialRecord};
use master::outcome::Failure;
use master::report::ScenarioResult;

use super::super::causes::{SEVERE_LIMIT, SURVIVOR_LIMIT};
use super::super::evidence::breakdown::{axis_breakdown, display};
use super::super::evidence::failures::{failure_cause, FailureCause};
use super::super::evidence::monolithic::MonolithicFixation;
use super::super::evidence::{components_1d, failures, offset_rms, stability, summary};
use super::super::thesis::{
    rms_3d_of_1d, COMPONENTS, PE_OFF, PE_ON, TABLE_7_2, TABLE_7_3, TABLE_7_3_1D, TABLE_7_4,
};
use super::super::Evidence;

/// The status bullet of [`stability`]: the two-ROI rows' share of strict minima against the
/// issue's >= 99 %, and every scenario with a saddle.
pub(crate) fn stability_status(results: &[ScenarioResult]) -> String {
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

/// The status bullet on how whole the first corrections were (>= 90 % applied
/// whole, the controller's nominal model stable at the whole step in >= 90 %), from the
/// monolithic re-run of the Table 7-2 scenarios ([`monolithic_first_correction`]).
pub(crate) fn first_correction_status(evidence: &Evidence) -> String {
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
pub(crate) fn tables_7_2_7_3_status(results: &[ScenarioResult]) -> String {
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
        let (a, b) = rms_3d_of_1d(&components_1d(s));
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
    let mut md = String::new();
    let _ = writeln!(
        md,
        "## Status of this comparison (generated from this run)\n"
    );
    if results.is_empty() {
        let _ = writeln!(md, "Nothing was run.");
        return md;
    }
    failure_table(results, &mut md);
    // Survivors' bias and the closed loop, of the default scenario.
    if let Some(r) = results.iter().find(|r| r.scenario.name == "two_roi_fc_ob") {
        survivors_bias(r, &mut md);
        over_the_iterations(r, &mut md);
    }
    md.push_str(&tables_7_2_7_3_status(results));
    md.push_str(&stability_status(results));
    md.push_str(&first_correction_status(evidence));
    what_this_establishes(results, &mut md);
    table_7_4_status(results, evidence, &mut md);
    fig_7_9_status(results, &mut md);
    not_modelled(results, &mut md);
    md
}

/// The failed trials, and a table of them by typed cause ([`failure_cause`]) and scenario.
fn failure_table(results: &[ScenarioResult], md: &mut String) {
    use std::collections::BTreeMap;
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
}

/// Survivors' bias: the body offsets of the surviving against the failed trials of `r`.
fn survivors_bias(r: &ScenarioResult, md: &mut String) {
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
}

/// The closed loop over the iterations of `r`: the 3D RMS errors of each, and whether they grow.
fn over_the_iterations(r: &ScenarioResult, md: &mut String) {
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
            (true, false) => {
                "the rotational error grows after the first correction (cause not established)"
            }
            (false, true) => {
                "the translational error grows after the first correction (cause not established)"
            }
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

/// What the comparison establishes, by the failure share of the Table 7-2 / 7-3 scenarios.
fn what_this_establishes(results: &[ScenarioResult], md: &mut String) {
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
}

/// Table 7-4: the co-simulated fixation errors beside the monolithic model's and the thesis'.
fn table_7_4_status(results: &[ScenarioResult], evidence: &Evidence, md: &mut String) {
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
}

/// Fig. 7-9: the fractions completed and the estimates of the parameter-estimation twins,
/// or why the figure is not reproduced.
fn fig_7_9_status(results: &[ScenarioResult], md: &mut String) {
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
}

/// The force measurement noise, and the optional bindings the FMUs lack.
fn not_modelled(results: &[ScenarioResult], md: &mut String) {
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
}
