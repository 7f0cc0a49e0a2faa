//! Scenario tables: the shipped tables parse to the thesis' cases, every kind of bad input
//! gives one line naming file, line and column, and the default of a column bound to an FMU
//! parameter is that parameter's start value in target/fmus (`make fmus`).

use std::path::{Path, PathBuf};

use master::scenario::{self, CouchVariant, FixationMoment, Roi, Scenario, StopRule};

fn scenarios_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios")
}

fn by_name<'a>(all: &'a [Scenario], name: &str) -> &'a Scenario {
    all.iter()
        .find(|s| s.name == name)
        .unwrap_or_else(|| panic!("thesis.csv has no row {name}"))
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * b.abs().max(1e-9)
}

/// Eq. (7-39): SD rz = 1 deg, SD tx = SD ty = sqrt(5) mm, the others 0; in rad and m.
fn eq_7_39_sd() -> [f64; 6] {
    [
        0.0,
        0.0,
        1f64.to_radians(),
        5f64.sqrt() * 1e-3,
        5f64.sqrt() * 1e-3,
        0.0,
    ]
}

fn assert_sd(s: &Scenario, expected: [f64; 6]) {
    for (axis, (a, e)) in s.body_offset_sd.iter().zip(expected).enumerate() {
        assert!(
            close(*a, e),
            "{}: axis {axis}: SD {a}, expected {e}",
            s.name
        );
    }
}

#[test]
fn thesis_table_has_the_section_7_5_cases() {
    let all = scenario::load(scenarios_dir().join("thesis.csv")).unwrap();
    assert_eq!(all.len(), 14);

    // Figs. 7-3/7-4/7-5: body+skull with and without force correction x observer.
    let mut combos: Vec<(bool, bool)> = [
        "two_roi_fc_ob",
        "two_roi_nofc_ob",
        "two_roi_fc_noob",
        "two_roi_nofc_noob",
    ]
    .iter()
    .map(|n| by_name(&all, n))
    .inspect(|s| assert_eq!(s.rois, vec![Roi::Body, Roi::Skull]))
    .map(|s| (s.force_correction, s.observer))
    .collect();
    combos.sort();
    assert_eq!(
        combos,
        vec![(false, false), (false, true), (true, false), (true, true)]
    );

    // Fig. 7-6a and 7-6b, Fig. 7-7: the ROI sets.
    assert_eq!(by_name(&all, "four_roi").rois, Roi::ALL.to_vec());
    let doubled = by_name(&all, "three_roi_double_offset");
    assert_eq!(doubled.rois, vec![Roi::C5, Roi::C2, Roi::Skull]);
    let (r2, t5) = (2f64.to_radians(), 5e-3);
    assert_sd(doubled, [r2, r2, r2, t5, t5, t5]);
    assert_eq!(by_name(&all, "skull_only").rois, vec![Roi::Skull]);

    // Fig. 7-8 cases 2 and 3: F_min = 25 N; F_min = 25 N above F_max = 20 N.
    let fmin = by_name(&all, "fmin_25");
    assert_eq!(fmin.f_min, 25.0);
    assert!(fmin.f_max > 25.0);
    let conflict = by_name(&all, "fmin_25_fmax_20");
    assert_eq!((conflict.f_min, conflict.f_max), (25.0, 20.0));

    // Table 7-4: one moment type at a time.
    for (name, moment, magnitude) in [
        ("fixation_extension", FixationMoment::Extension, 1.30),
        (
            "fixation_lateral_bending",
            FixationMoment::LateralBending,
            0.64,
        ),
        (
            "fixation_axial_rotation",
            FixationMoment::AxialRotation,
            0.43,
        ),
    ] {
        let f = by_name(&all, name).fixation.expect("a fixation moment");
        assert_eq!((f.moment, f.magnitude), (moment, magnitude), "{name}");
    }

    // Eq. (7-40), Fig. 7-9: 10 fractions, neck x 1.1, 4.36 kg, mass x 0.95 per 10 fractions, no noise.
    let pe = by_name(&all, "parameter_estimation");
    assert!(pe.parameter_estimation && !pe.measurement_noise);
    assert_eq!(pe.fractions, 10);
    assert_eq!(pe.patient.neck_length_scale, 1.1);
    assert!(close(pe.patient.neck_length(), 0.194 * 1.1));
    assert_eq!(pe.patient.head_mass, 4.36);
    assert!(close(pe.patient.head_mass_at(10), 4.36 * 0.95));
    // Its twin without the estimation: the same row but for that option (the gain of Fig. 7-9
    // is their difference).
    let off = by_name(&all, "parameter_estimation_off");
    assert!(!off.parameter_estimation);
    assert_eq!(
        (
            off.seed,
            off.trials,
            off.fractions,
            off.patient,
            off.measurement_noise
        ),
        (
            pe.seed,
            pe.trials,
            pe.fractions,
            pe.patient,
            pe.measurement_noise
        )
    );

    // Every row except the doubled one uses Eq. (7-39); alignment rows 100 trials x 5 iterations
    // (Algorithm 1); every row F_min 15 N unless Fig. 7-8 says otherwise.
    for s in &all {
        if s.name != "three_roi_double_offset" {
            assert_sd(s, eq_7_39_sd());
        }
        if !s.name.starts_with("parameter_estimation") {
            assert_eq!(
                (s.trials, s.iterations, s.fractions),
                (100, 5, 1),
                "{}",
                s.name
            );
        }
        if !s.name.starts_with("fmin_25") {
            assert_eq!(s.f_min, 15.0, "{}", s.name);
        }
        assert_eq!(s.stop_rule, StopRule::Fixed);
        assert_eq!(s.couch, CouchVariant::Default);
    }
}

#[test]
fn rows_remember_their_line_and_raw_cells() {
    let all = scenario::load(scenarios_dir().join("thesis.csv")).unwrap();
    // thesis.csv: 4 comment lines, the header on line 5, the first row on line 6.
    assert_eq!(all[0].origin.line, 6);
    assert_eq!(all[1].origin.line, 7);
    assert_eq!(
        all[0].raw[0],
        ("name".to_string(), "two_roi_fc_ob".to_string())
    );
    assert_eq!(
        all[0]
            .raw
            .iter()
            .find(|(c, _)| c == "offset_sd_tx_mm")
            .unwrap()
            .1,
        "2.23606797749979"
    );
}

#[test]
fn smoke_table_is_small() {
    let all = scenario::load(scenarios_dir().join("smoke.csv")).unwrap();
    assert!(!all.is_empty());
    // At most 7 trials of at most 3 iterations each (make test runs them twice: cradle and
    // the FMPy master); the single-fraction alignment rows have exactly 7 x 3 (the FMPy
    // acceptance needs 5 x 3 that succeed; 2 spare for trials the plant fails).
    for s in &all {
        assert!(s.trials <= 7 && s.iterations <= 3, "{}", s.name);
        if s.fixation.is_none() && s.fractions == 1 {
            assert_eq!((s.trials, s.iterations), (7, 3), "{}", s.name);
        }
    }
}

#[test]
fn values_are_converted_to_si() {
    let s = &scenario::parse(
        "name,seed,offset_sd_rx_deg,offset_sd_tz_mm,align_tol_rot_deg,align_tol_trans_mm,couch\n\
         a,3,2,5,1.1,1.9,vendor/Couch.fmu\n",
        Path::new("dir/t.csv"),
    )
    .unwrap()[0];
    // 2 deg = 2 pi / 180 rad; 5 mm = 0.005 m; Table 3-1 requirements 1.1 deg and 1.9 mm.
    assert!(close(
        s.body_offset_sd[0],
        2.0 * std::f64::consts::PI / 180.0
    ));
    assert!(close(s.body_offset_sd[5], 0.005));
    assert!(close(
        s.rotation_tolerance,
        1.1 * std::f64::consts::PI / 180.0
    ));
    assert!(close(s.translation_tolerance, 0.0019));
    assert_eq!(
        s.couch,
        // Resolved against the CSV's folder and made absolute.
        CouchVariant::Fmu(
            std::env::current_dir()
                .unwrap()
                .join("dir/vendor/Couch.fmu")
        )
    );
}

#[test]
fn empty_cells_take_the_default() {
    let s = &scenario::parse("name,seed,trials,rois\na,3,,\n", "t.csv").unwrap()[0];
    assert_eq!(s.trials, 100);
    assert_eq!(s.rois, vec![Roi::Body, Roi::Skull]);
}

#[test]
fn trial_seeds_follow_the_documented_function() {
    let s = &scenario::parse("name,seed\na,1234567\n", "t.csv").unwrap()[0];
    // README: trial_seed(s, 0) = splitmix64(s), the first SplitMix64 output for state s;
    // for s = 1234567 that is 6457827717110365317 (Rosetta Code, Splitmix64).
    assert_eq!(s.trial_seed(0), 6457827717110365317);
    // trial_seed(s, i) = splitmix64(s ^ (i * gamma)), computed here by the formula.
    assert_eq!(
        s.trial_seed(3),
        scenario::splitmix64(1234567 ^ 3u64.wrapping_mul(0x9E37_79B9_7F4A_7C15))
    );
}

/// The one-line message of a table that must fail.
fn error(text: &str) -> String {
    let e = scenario::parse(text, "t.csv").expect_err("the table must be refused");
    let msg = e.to_string();
    assert!(!msg.contains('\n'), "one line: {msg}");
    msg
}

#[test]
fn unknown_column_is_named() {
    assert_eq!(
        error("name,seed,trails\na,1,5\n"),
        "t.csv:1: unknown column `trails` (see scenarios/README.md for the known columns)"
    );
}

#[test]
fn missing_required_column_is_named() {
    assert_eq!(
        error("name,trials\na,5\n"),
        "t.csv:1: missing required column `seed`"
    );
}

#[test]
fn required_cell_may_not_be_empty() {
    assert_eq!(
        error("name,seed\na,\n"),
        "t.csv:2: column `seed`: a value is required"
    );
}

#[test]
fn negative_trials_name_row_and_column() {
    // A comment line and a good row first: the bad row is on line 4 of the file.
    assert_eq!(
        error("name,seed,trials\n# a comment\nok,1,5\nbad,1,-5\n"),
        "t.csv:4: column `trials`: `-5` is not an integer >= 1"
    );
}

#[test]
fn zero_iterations_are_refused() {
    assert_eq!(
        error("name,seed,iterations\na,1,0\n"),
        "t.csv:2: column `iterations`: `0` is not an integer >= 1"
    );
}

#[test]
fn counts_above_their_documented_limits_are_refused() {
    // Issue #17 item 9: `fractions = 1000000000` allocated 48 GB and aborted, `iterations =
    // 1000000000` ran until killed. The limits are scenario::MAX_* (scenarios/README.md).
    assert_eq!(
        error("name,seed,fractions\na,1,1000000000\n"),
        "t.csv:2: column `fractions`: `1000000000` is above the limit 1000 (see scenarios/README.md)"
    );
    assert_eq!(
        error("name,seed,iterations\na,1,1000000000\n"),
        "t.csv:2: column `iterations`: `1000000000` is above the limit 1000 (see scenarios/README.md)"
    );
    // Beyond u32 as well: still "above the limit", not "not an integer".
    assert_eq!(
        error("name,seed,trials\na,1,4294967296\n"),
        "t.csv:2: column `trials`: `4294967296` is above the limit 1000000 (see scenarios/README.md)"
    );
    // The limits themselves are accepted.
    let s = &scenario::parse(
        "name,seed,trials,iterations,fractions\na,1,1000000,1000,1000\n",
        "t.csv",
    )
    .unwrap()[0];
    assert_eq!(
        (s.trials, s.iterations, s.fractions),
        (1_000_000, 1000, 1000)
    );
}

#[test]
fn f_min_must_be_a_number() {
    assert_eq!(
        error("name,seed,f_min_N\na,1,abc\n"),
        "t.csv:2: column `f_min_N`: `abc` is not a number > 0"
    );
}

#[test]
fn negative_sd_is_refused() {
    assert_eq!(
        error("name,seed,offset_sd_tx_mm\na,1,-1\n"),
        "t.csv:2: column `offset_sd_tx_mm`: `-1` is not a number >= 0"
    );
}

#[test]
fn unknown_roi_is_refused() {
    assert_eq!(
        error("name,seed,rois\na,1,body+c3\n"),
        "t.csv:2: column `rois`: `c3` in `body+c3` is not one of body, c5, c2, skull"
    );
}

#[test]
fn fixation_mode_needs_a_magnitude() {
    assert_eq!(
        error("name,seed,fixation_moment\na,1,extension\n"),
        "t.csv:2: column `fixation_moment_Nm`: must be > 0 when fixation_moment is set"
    );
}

#[test]
fn duplicate_names_are_refused() {
    assert_eq!(
        error("name,seed\na,1\na,2\n"),
        "t.csv:3: column `name`: a second scenario called `a`"
    );
}

#[test]
fn ragged_rows_are_refused() {
    let msg = error("name,seed\na,1,2\n");
    assert!(msg.starts_with("t.csv:2: malformed CSV:"), "{msg}");
}

/// Where a bound column's default may differ from the FMU's start value, and why.
const START_DIFFERS: &[(&str, &str)] = &[(
    "controller.hold_when_aligned",
    "the table's false is Algorithm 1's correction at every iteration; the FMU's true the stop heuristic Sec. 7-5-1 step 3 says is used in practice",
)];

/// Bound variables an FMU of target/fmus may lack (each binding is optional).
const ABSENT: &[(&str, &str)] = &[(
    "controller.measurement_noise",
    "Controller.fmu has no noise of its own",
)];

#[test]
fn a_bound_columns_default_is_the_fmus_start_value() {
    use master::execution::Value;
    use modeldesc::VariableType;
    let dir = std::env::var_os("CRADLE_FMU_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/fmus"));
    let file = |component: &str| match component {
        "anatomy" => "Anatomy.fmu",
        "controller" => "Controller.fmu",
        c => panic!("no FMU for component {c}"),
    };
    let mut checked = 0;
    for c in scenario::COLUMNS.iter().filter(|c| c.value.is_some()) {
        let default = c.kind.si_value(c.default.unwrap()).unwrap();
        for target in c.targets {
            let (component, variable) = target.split_once('.').unwrap();
            let path = dir.join(file(component));
            let fmu = fmi_import::Fmu::load(&path).unwrap_or_else(|e| {
                panic!("{}: {e} (build the FMUs with `make fmus`)", path.display())
            });
            let Some(v) = fmu.model_description().variable_by_name(variable) else {
                assert!(
                    ABSENT.iter().any(|(t, _)| t == target),
                    "{}: {} has no {variable}",
                    c.name,
                    path.display()
                );
                continue;
            };
            let start = match &v.var_type {
                VariableType::Real { start, .. } => start.map(Value::Real),
                VariableType::Integer { start, .. } | VariableType::Enumeration { start, .. } => {
                    start.map(Value::Integer)
                }
                VariableType::Boolean { start, .. } => start.map(Value::Boolean),
                VariableType::String { .. } => None,
            };
            let agree = match (&start, &default) {
                (Some(Value::Real(a)), Value::Real(b)) => close(*a, *b),
                (Some(a), b) => a == b,
                (None, _) => false,
            };
            let excused = START_DIFFERS.iter().any(|(t, _)| t == target);
            assert!(
                agree != excused,
                "{}: default {default:?}, {target} starts at {start:?}{}",
                c.name,
                if excused {
                    " (listed as differing)"
                } else {
                    ""
                }
            );
            checked += 1;
        }
    }
    assert!(checked >= 15, "{checked} targets checked");
}
