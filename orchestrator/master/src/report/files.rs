//! The contents of the result files: the CSV headers and rows of one trial
//! (`trials.csv`, `fixation.csv`, `estimates.csv`), `summary.csv`, `run.json` and the
//! summary table for stdout, each written from the records in the internal SI units and
//! shown in degrees and millimetres.

use super::*;

fn deg(x: f64) -> f64 {
    x.to_degrees()
}
fn mm(x: f64) -> f64 {
    x * 1e3
}

/// Pose columns with their display unit: `rx_deg, ..., tz_mm`.
fn pose_columns(prefix: &str) -> Vec<String> {
    AXES.iter()
        .enumerate()
        .map(|(i, a)| format!("{prefix}{a}_{}", if i < 3 { "deg" } else { "mm" }))
        .collect()
}

fn pose_display(p: &[f64; 6]) -> [f64; 6] {
    [
        deg(p[0]),
        deg(p[1]),
        deg(p[2]),
        mm(p[3]),
        mm(p[4]),
        mm(p[5]),
    ]
}

/// The '#' header lines of every CSV file.
pub fn provenance_lines(s: &Scenario, model: &SystemModel) -> String {
    let mut h = String::new();
    let _ = writeln!(
        h,
        "# cradle {VERSION}; scenario `{}` from {} line {}",
        s.name,
        s.origin.file.display(),
        s.origin.line
    );
    let row: Vec<String> = s.raw.iter().map(|(k, v)| format!("{k}={v}")).collect();
    let _ = writeln!(h, "# scenario row: {}", row.join(", "));
    if let Some(f) = &s.surface {
        let _ = writeln!(h, "# surface: {} sha256={}", f.path.display(), f.sha256);
    }
    for c in &model.components {
        let _ = writeln!(
            h,
            "# fmu {}: {} sha256={} guid={}",
            c.name,
            c.path.display(),
            c.sha256,
            c.guid
        );
    }
    h
}

/// The header of trials.csv.
pub fn trials_header(n_forces: usize) -> Vec<String> {
    let mut h: Vec<String> = ["trial", "seed", "fraction", "iteration", "roi", "status"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    h.extend(pose_columns("offset_"));
    h.push("rotation_error_deg".into());
    h.push("translation_error_mm".into());
    h.extend(pose_columns("true_"));
    h.extend(pose_columns("measured_"));
    h.push("valid".into());
    for i in 1..=n_forces {
        h.push(format!("force_{i}_N"));
    }
    h.push("mean_force_N".into());
    h.push("loop_iterations".into());
    h.push("controller_status".into());
    h.push("stability_margin".into());
    h
}

/// trials.csv's rows of one trial: one per (fraction, iteration, ROI); a failed trial
/// without iterations gets one row with its status and no values.
pub fn trial_rows(out: &mut String, t: &TrialRecord, n_forces: usize) {
    let status = status_cell(t);
    let push_row = |out: &mut String, row: &[String]| {
        out.push_str(&row.join(","));
        out.push('\n');
    };
    for it in &t.iterations {
        let offset = pose_display(&t.body_offsets[it.fraction as usize]);
        for r in &it.rois {
            let mut row = vec![
                t.trial.to_string(),
                t.seed.to_string(),
                it.fraction.to_string(),
                it.iteration.to_string(),
                r.roi.as_str().to_string(),
                status.clone(),
            ];
            row.extend(offset.iter().map(|x| py_repr(*x)));
            row.push(py_repr(deg(r.rotation_error())));
            row.push(py_repr(mm(r.translation_error())));
            row.extend(pose_display(&r.truth).iter().map(|x| py_repr(*x)));
            row.extend(pose_display(&r.measured).iter().map(|x| py_repr(*x)));
            row.push((r.valid as u8).to_string());
            for i in 0..n_forces {
                row.push(it.forces.get(i).map_or(String::new(), |f| py_repr(*f)));
            }
            row.push(py_repr(it.mean_force()));
            row.push(it.loop_iterations.to_string());
            row.push(it.status.map_or(String::new(), |s| s.to_string()));
            row.push(it.stability_margin.map_or(String::new(), py_repr));
            push_row(out, &row);
        }
    }
    if t.iterations.is_empty() && !t.ok() {
        let mut row = vec![
            t.trial.to_string(),
            t.seed.to_string(),
            String::new(),
            String::new(),
            String::new(),
            status,
        ];
        row.resize(trials_header(n_forces).len(), String::new());
        push_row(out, &row);
    }
}

/// The header of fixation.csv.
pub fn fixation_header(n_forces: usize) -> Vec<String> {
    let mut h: Vec<String> = [
        "trial",
        "seed",
        "fraction",
        "status",
        "moment",
        "sense",
        "moment_x_Nm",
        "moment_y_Nm",
        "moment_z_Nm",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    h.extend(pose_columns("skull_change_"));
    h.push("rotation_1d_deg".into());
    h.push("translation_1d_mm".into());
    h.extend(pose_columns("skull_base_"));
    for i in 1..=n_forces {
        h.push(format!("force_{i}_N"));
    }
    h.push("loop_iterations".into());
    h
}

fn status_cell(t: &TrialRecord) -> String {
    match &t.outcome {
        TrialOutcome::Ok => "ok".to_string(),
        TrialOutcome::Failed(m) => format!("\"failed: {}\"", m.replace('"', "'")),
    }
}

/// fixation.csv's rows of one trial (Table 7-4): one per (fraction, sense of the moment) of
/// the fixation test; the skull's pose change under the moment and its largest rotation and
/// translation components (the 1D fixation errors).
pub fn fixation_rows(out: &mut String, t: &TrialRecord, e: &TrialExtras, n_forces: usize) {
    let status = status_cell(t);
    for f in &e.fixation {
        let mut row = vec![
            t.trial.to_string(),
            t.seed.to_string(),
            f.fraction.to_string(),
            status.clone(),
            f.moment.as_str().to_string(),
            f.sense.to_string(),
        ];
        row.extend(f.vector.iter().map(|x| py_repr(*x)));
        row.extend(pose_display(&f.change()).iter().map(|x| py_repr(*x)));
        row.push(py_repr(deg(f.rotation_1d())));
        row.push(py_repr(mm(f.translation_1d())));
        row.extend(pose_display(&f.skull_base).iter().map(|x| py_repr(*x)));
        for i in 0..n_forces {
            row.push(f.forces.get(i).map_or(String::new(), |v| py_repr(*v)));
        }
        row.push(f.loop_iterations.to_string());
        out.push_str(&row.join(","));
        out.push('\n');
    }
}

/// The header of estimates.csv: the controller's `estimated_*` outputs after the trial's
/// columns.
pub fn estimates_header(names: &[String]) -> Vec<String> {
    let mut h = vec![
        "trial".to_string(),
        "seed".into(),
        "fraction".into(),
        "status".into(),
        "true_neck_length_scale".into(),
        "true_head_mass_kg".into(),
        "fraction_status".into(),
    ];
    h.extend(names.iter().cloned());
    h
}

/// estimates.csv's rows of one trial (Fig. 7-9): one per fraction with the controller's
/// `estimated_*` outputs at the end of the fraction, and the patient's true neck length scale
/// and head mass of that fraction (Eq. 7-40).
pub fn estimate_rows(out: &mut String, s: &Scenario, t: &TrialRecord, e: &TrialExtras) {
    let status = status_cell(t);
    for r in &e.estimates {
        let mut row = vec![
            t.trial.to_string(),
            t.seed.to_string(),
            r.fraction.to_string(),
            status.clone(),
            py_repr(s.patient.neck_length_scale),
            py_repr(s.patient.head_mass_at(r.fraction)),
            match e.failed_fractions.iter().find(|(f, _, _)| *f == r.fraction) {
                Some((_, m, _)) => format!("\"failed: {}\"", m.replace('"', "'")),
                None => "ok".to_string(),
            },
        ];
        row.extend(r.values.iter().map(|x| py_repr(*x)));
        out.push_str(&row.join(","));
        out.push('\n');
    }
}

/// summary.csv: one row per (fraction, iteration).
pub fn write_summary(
    out: &mut impl Write,
    header: &str,
    rows: &[IterationSummary],
) -> std::io::Result<()> {
    out.write_all(header.as_bytes())?;
    writeln!(
        out,
        "fraction,iteration,trials,rotation_median_deg,rotation_rms_deg,rotation_p95_deg,\
translation_median_mm,translation_rms_mm,translation_p95_mm,\
rotation_rms_lr_deg,rotation_rms_cc_deg,rotation_rms_ap_deg,\
translation_rms_lr_mm,translation_rms_cc_mm,translation_rms_ap_mm,\
success_share,mean_force_N,mean_loop_iterations,max_loop_iterations"
    )?;
    for r in rows {
        let v = [
            r.rotation_median_deg,
            r.rotation_rms_deg,
            r.rotation_p95_deg,
            r.translation_median_mm,
            r.translation_rms_mm,
            r.translation_p95_mm,
            r.rotation_rms_1d_deg[0],
            r.rotation_rms_1d_deg[1],
            r.rotation_rms_1d_deg[2],
            r.translation_rms_1d_mm[0],
            r.translation_rms_1d_mm[1],
            r.translation_rms_1d_mm[2],
            r.success_share,
            r.mean_force_n,
            r.mean_loop_iterations,
        ];
        let cells: Vec<String> = v.iter().map(|x| py_repr(*x)).collect();
        writeln!(
            out,
            "{},{},{},{},{}",
            r.fraction,
            r.iteration,
            r.trials,
            cells.join(","),
            r.max_loop_iterations
        )?;
    }
    Ok(())
}

/// run.json: provenance of one scenario's results.
pub fn run_json(
    s: &Scenario,
    model: &SystemModel,
    plan: &Plan,
    settings: &LoopSettings,
    threads: usize,
    n_trials: usize,
) -> serde_json::Value {
    let fmus: Vec<serde_json::Value> = model
        .components
        .iter()
        .map(|c| {
            serde_json::json!({
                "component": c.name,
                "file": c.path.display().to_string(),
                "sha256": c.sha256,
                "guid": c.guid,
                "model_name": c.fmu.model_description().model_name,
            })
        })
        .collect();
    let row: serde_json::Map<String, serde_json::Value> = s
        .raw
        .iter()
        .map(|(k, v)| (k.clone(), serde_json::Value::String(v.clone())))
        .collect();
    let json = serde_json::json!({
        "program": "cradle",
        "version": VERSION,
        "scenario": s.name,
        "scenario_file": s.origin.file.display().to_string(),
        "scenario_line": s.origin.line,
        "scenario_row": row,
        "system": model.structure.file.display().to_string(),
        "fmus": fmus,
        "step_size_s": crate::algorithm::STEP,
        "loop_tolerance_m": settings.tolerance,
        "loop_max_iterations": settings.max_iterations,
        "threads": threads,
        // The workers that ran (one if an FMU can be instantiated only once per process).
        "workers": model.workers(threads, n_trials),
        "once_per_process": model.once_per_process(),
        "optional_bindings_skipped": plan.skipped.iter().map(|(c, v)| format!("{c}.{v}")).collect::<Vec<_>>(),
    });
    let mut json = json;
    if let Some(f) = &s.surface {
        json["surface"] = serde_json::json!({
            "file": f.path.display().to_string(),
            "sha256": f.sha256,
            "axes": if f.ras { "ras" } else { "model" },
            "scale": f.registration.map(|r| r.scale),
        });
    }
    json
}

/// run.json's `reference_poses`: the reference pose of each ROI (the X-ray's registration
/// reference and the zero of the errors; with `source` "planned" also the controller's `r`,
/// from the planning step of [`crate::algorithm::planned_reference`]; "controller": the
/// controller's own `reference_<roi>_<axis>`), rotations in deg and translations in mm, axes
/// `[rx, ry, rz, tx, ty, tz]`; null if no trial got that far.
pub fn reference_json(reference: Option<&crate::algorithm::RunReference>) -> serde_json::Value {
    let Some((source, poses)) = reference else {
        return serde_json::Value::Null;
    };
    let mut m = serde_json::Map::new();
    m.insert("source".into(), source.as_str().into());
    m.insert(
        "axes".into(),
        serde_json::json!(["rx_deg", "ry_deg", "rz_deg", "tx_mm", "ty_mm", "tz_mm"]),
    );
    for (roi, p) in crate::scenario::Roi::ALL.iter().zip(poses) {
        let display: Vec<f64> = (0..6)
            .map(|a| if a < 3 { p[a].to_degrees() } else { p[a] * 1e3 })
            .collect();
        m.insert(roi.as_str().into(), serde_json::json!(display));
    }
    serde_json::Value::Object(m)
}

/// The table printed on stdout for one scenario.
pub fn summary_table(s: &Scenario, rows: &[IterationSummary], failed: usize) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "{} ({} trials{}): 3D errors over trials and ROIs",
        s.name,
        s.trials,
        if failed > 0 {
            format!(", {failed} failed and excluded")
        } else {
            String::new()
        }
    );
    let _ = writeln!(t, "  frac iter | rot median  rms   p95 [deg] | trans median  rms   p95 [mm] | aligned | force [N] | loop");
    if rows.iter().all(|r| r.trials == 0) {
        let _ = writeln!(
            t,
            "  no trial completed: nothing to summarise (see run.json)"
        );
        return t;
    }
    for r in rows.iter().filter(|r| r.trials > 0) {
        let _ = writeln!(
            t,
            "  {:>4} {:>4} | {:>10.3} {:>5.3} {:>5.3}       | {:>12.3} {:>5.3} {:>5.3}      | {:>6.0}% | {:>9.2} | {:>4.1}",
            r.fraction, r.iteration, r.rotation_median_deg, r.rotation_rms_deg, r.rotation_p95_deg,
            r.translation_median_mm, r.translation_rms_mm, r.translation_p95_mm,
            100.0 * r.success_share, r.mean_force_n, r.mean_loop_iterations
        );
    }
    t
}
