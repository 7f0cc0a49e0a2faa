use std::collections::HashSet;

use super::*;

fn minimal(extra_header: &str, extra_cells: &str) -> Result<Vec<Scenario>, ScenarioError> {
    parse(
        &format!("name,seed{extra_header}\ncase,7{extra_cells}\n"),
        "t.csv",
    )
}

#[test]
fn every_default_parses() {
    // A row of only the required columns takes every default; each must be in range.
    let s = &minimal("", "").unwrap()[0];
    assert_eq!((s.trials, s.iterations, s.fractions), (100, 5, 1)); // Algorithm 1
    assert_eq!(s.rois, vec![Roi::Body, Roi::Skull]); // Sec. 7-5-2
    assert_eq!(s.f_min, 15.0); // Sec. 7-3-2
    assert!(s.force_correction && s.observer && !s.parameter_estimation);
    assert_eq!(s.fixation, None);
    assert_eq!(s.couch, CouchVariant::Default);
    assert!(!s.hold_when_aligned); // Algorithm 1: a correction at every iteration
}

#[test]
fn contact_columns_default_to_issue_15s_decisions_and_refuse_bad_values() {
    // Defaults: the stuck patch with mu = 0.5 and k_t as the membranes report it, the
    // CC-free placement, the thesis' back (docs/contact.md).
    let s = &minimal("", "").unwrap()[0];
    assert_eq!(s.contact.law, ContactLaw::Stuck);
    assert_eq!((s.contact.friction, s.contact.stiffness_scale), (0.5, 1.0));
    assert!(s.anatomy.cc_free && s.anatomy.thesis_back);
    let s = &minimal(
        ",contact,friction_coefficient,placement,back",
        ",point,0,cc_weighted,generated",
    )
    .unwrap()[0];
    assert_eq!(s.contact.law, ContactLaw::Point);
    assert_eq!(s.contact.friction, 0.0); // mu = 0 is frictionless, a valid value
    assert!(!s.anatomy.cc_free && !s.anatomy.thesis_back);
    // Bad values: one line naming the file, line and column.
    for (header, cell, column) in [
        (",contact", ",sliding", "contact"),
        (",friction_coefficient", ",-0.1", "friction_coefficient"),
        (",friction_coefficient", ",NaN", "friction_coefficient"),
        (
            ",tangential_stiffness_scale",
            ",0",
            "tangential_stiffness_scale",
        ),
        (
            ",tangential_stiffness_scale",
            ",-2",
            "tangential_stiffness_scale",
        ),
        (",placement", ",nod", "placement"),
        (",back", ",round", "back"),
    ] {
        let e = minimal(header, cell).unwrap_err().to_string();
        assert!(
            e.contains(column) && e.contains("t.csv") && !e.contains('\n'),
            "{column}: {e}"
        );
    }
}

#[test]
fn default_offset_is_eq_7_39() {
    // Eq. (7-39): P^b = diag(0, 0, 1 deg^2, 5 mm^2, 5 mm^2, 0), converted to rad^2 and m^2.
    let var = minimal("", "").unwrap()[0].body_offset_variance();
    let expected = [0.0, 0.0, 1f64.to_radians().powi(2), 5e-6, 5e-6, 0.0];
    for (v, e) in var.iter().zip(expected) {
        assert!((v - e).abs() <= 1e-15 * e.max(1e-12), "{v} vs {e}");
    }
}

#[test]
fn splitmix64_reference_outputs() {
    // Rosetta Code "Pseudo-random numbers/Splitmix64": state 1234567 gives
    // 6457827717110365317, 3203168211198807973, 9817491932198370423.
    let state = 1234567u64;
    assert_eq!(splitmix64(state), 6457827717110365317);
    assert_eq!(
        splitmix64(state.wrapping_add(GOLDEN_GAMMA)),
        3203168211198807973
    );
    assert_eq!(
        splitmix64(state.wrapping_add(GOLDEN_GAMMA.wrapping_mul(2))),
        9817491932198370423
    );
}

#[test]
fn trial_seeds_are_distinct_and_stable() {
    // Trial 0 is splitmix64(seed) by definition (0 * gamma = 0).
    assert_eq!(trial_seed(1234567, 0), 6457827717110365317);
    let seeds: HashSet<u64> = (0..10_000).map(|i| trial_seed(42, i)).collect();
    assert_eq!(seeds.len(), 10_000);
    // Neighbouring scenario seeds do not share trial seeds.
    let other: HashSet<u64> = (0..10_000).map(|i| trial_seed(43, i)).collect();
    assert!(seeds.is_disjoint(&other));
}

#[test]
fn head_mass_follows_eq_7_40() {
    // Eq. (7-40): m_{l+1} = 0.95^0.1 m_l, so after 10 fractions 0.95 m_0.
    let p = Patient {
        neck_length_scale: 1.1,
        head_mass: 4.36,
        head_mass_factor_per_10_fractions: 0.95,
    };
    assert!((p.head_mass_at(10) - 4.36 * 0.95).abs() < 1e-12);
    assert!((p.head_mass_at(1) - 4.36 * 0.95f64.powf(0.1)).abs() < 1e-12);
    assert_eq!(p.head_mass_at(0), 4.36);
}

#[test]
fn fixation_moments_act_about_the_joint_axes_in_their_senses() {
    // Table 6-4 / Fig. 6-2 axes (x LR: extension-flexion, y CC: axial rotation, z AP:
    // lateral bending); right-handed, so extension is -M_x (as fmus/patient's test).
    let f = |moment, magnitude| Fixation { moment, magnitude };
    let ext = f(FixationMoment::Extension, 1.30);
    assert_eq!(ext.senses(), &[-1.0]);
    assert_eq!(ext.vector(-1.0), [-1.30, 0.0, 0.0]);
    let lat = f(FixationMoment::LateralBending, 0.64);
    assert_eq!(lat.senses(), &[1.0, -1.0]);
    assert_eq!(lat.vector(1.0), [0.0, 0.0, 0.64]);
    assert_eq!(
        f(FixationMoment::AxialRotation, 0.43).vector(-1.0),
        [0.0, -0.43, 0.0]
    );
}

#[test]
fn a_plain_columns_value_is_its_cell_in_si() {
    // The value bound to a column's targets is what its kind makes of the cell (the
    // conversion an independent master does from columns.json), for a value other than
    // the default.
    for c in COLUMNS.iter().filter(|c| c.value.is_some()) {
        let default = c.default.expect("a bound column has a default");
        let cell = match c.kind {
            Kind::Number { .. } => "0.75",
            Kind::Boolean if default == "true" => "false",
            Kind::Boolean => "true",
            Kind::Choice(words) => words.iter().find(|w| **w != default).unwrap(),
            k => panic!("{}: a {k:?} column cannot be bound as it is", c.name),
        };
        let s = &minimal(&format!(",{}", c.name), &format!(",{cell}")).unwrap()[0];
        let get = c.value.unwrap();
        assert_eq!(Some(get(s)), c.kind.si_value(cell), "{}", c.name);
        let d = &minimal("", "").unwrap()[0];
        assert_eq!(Some(get(d)), c.kind.si_value(default), "{} default", c.name);
        assert!(!c.targets.is_empty(), "{}", c.name);
        for t in c.targets {
            let (component, _) = t.split_once('.').expect("component.variable");
            assert!(
                [crate::algorithm::ANATOMY, crate::algorithm::CONTROLLER].contains(&component),
                "{}: {t}",
                c.name
            );
        }
    }
    // Targets without a value would be documentation only: they say what code sets.
    for c in COLUMNS.iter().filter(|c| c.value.is_none()) {
        assert!(c.targets.is_empty(), "{}", c.name);
    }
}

#[test]
fn a_columns_range_and_unit_agree_with_its_kind() {
    for c in COLUMNS {
        match c.kind {
            Kind::Number { bound, si } => {
                let words = match bound {
                    Bound::Positive => "> 0",
                    Bound::NonNegative => ">= 0",
                };
                assert!(c.range.starts_with(words), "{}: {}", c.name, c.range);
                let expected = match c.unit {
                    "deg" => DEG,
                    "mm" => MM,
                    _ => 1.0,
                };
                assert_eq!(si, expected, "{}", c.name);
            }
            Kind::Boolean => assert_eq!(c.range, "true or false", "{}", c.name),
            Kind::Count { max } => {
                assert_eq!(c.range, format!("integer 1 ..= {max}"), "{}", c.name)
            }
            Kind::Choice(words) => {
                for w in words {
                    assert!(c.range.contains(w), "{}: {w}", c.name);
                }
            }
            Kind::Custom => {}
        }
        if let Some(d) = c.default {
            assert!(
                matches!(c.kind, Kind::Custom | Kind::Count { .. }) || c.kind.si_value(d).is_some(),
                "{}: default {d}",
                c.name
            );
        }
    }
}

#[test]
fn every_column_has_a_unique_name_and_unit_suffix() {
    let names: HashSet<&str> = COLUMNS.iter().map(|c| c.name).collect();
    assert_eq!(names.len(), COLUMNS.len());
    for c in COLUMNS {
        let suffix = match c.unit {
            "" => continue,
            "kg" => "_kg",
            "deg" => "_deg",
            "mm" => "_mm",
            "N" => "_N",
            "N m" => "_Nm",
            u => panic!("column {}: unit {u} has no suffix rule", c.name),
        };
        assert!(
            c.name.ends_with(suffix),
            "column {} in {} must end in {suffix}",
            c.name,
            c.unit
        );
    }
}
