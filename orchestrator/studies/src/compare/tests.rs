//! The tests of `cradle compare`: the rows and causes on hand-made records, Table 7-2 taken
//! apart, and the failures' classification.

use master::observer::{IterationRecord, RoiRecord, TrialOutcome, TrialRecord};
use master::outcome::{Cause, Failure, Phase};
use master::report::ScenarioResult;
use master::scenario::Roi;

use super::causes::fc_inflation_cause;
use super::render::status::stability_status;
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
