use super::names::is_structured_name;
use super::*;
use crate::testutil::{fmpy_python, run_fmpy};

const VENDOR: &str = include_str!("../../tests/fixtures/vendor_bouncing_ball.xml");
const DAHLQUIST: &str = include_str!("../../tests/fixtures/dahlquist.xml");

/// The Dahlquist fixture, which is valid: 1 time, 2 x (output, state), 3 der(x), 4 k.
fn dahlquist() -> ModelDescription {
    ModelDescription::from_xml(DAHLQUIST).unwrap()
}

fn messages(md: &ModelDescription) -> Vec<String> {
    validate(md).iter().map(ToString::to_string).collect()
}

/// Asserts that `validate` reports exactly `expected`, and, for rules taken from FMPy,
/// that FMPy 0.3.32 rejects the same description too (an independent check that the
/// rule matches FMPy's; fails without the venv).
fn assert_violations(md: &ModelDescription, expected: &[&str], fmpy_rejects: bool) {
    assert_eq!(messages(md), expected);
    if fmpy_rejects {
        let python = fmpy_python();
        let name = format!("violation-{:x}", md.to_xml().len() * 31 + expected.len());
        match run_fmpy(&python, &name, md, "") {
            Ok(_) => panic!("FMPy accepts the description that violates {expected:?}"),
            Err(problems) => println!("FMPy: {}", problems.join(" | ")),
        }
    }
}

fn real_mut(v: &mut ScalarVariable) -> (&mut RealAttributes, &mut Option<f64>, &mut Option<u32>) {
    match &mut v.var_type {
        VariableType::Real {
            attrs,
            start,
            derivative,
            ..
        } => (attrs, start, derivative),
        _ => panic!("{} is not a Real", v.name),
    }
}

#[test]
fn fixtures_are_valid() {
    assert_eq!(messages(&dahlquist()), Vec::<String>::new());
    assert_eq!(
        messages(&ModelDescription::from_xml(VENDOR).unwrap()),
        Vec::<String>::new()
    );
}

#[test]
fn display_is_subject_colon_message() {
    let v = Violation {
        subject: "x".into(),
        message: "has no start value".into(),
    };
    assert_eq!(v.to_string(), "x: has no start value");
}

// --- document -------------------------------------------------------------------

#[test]
fn fmi_version_must_be_2_0() {
    let mut md = dahlquist();
    md.fmi_version = "3.0".into();
    assert_violations(
        &md,
        &["fmiModelDescription: fmiVersion is \"3.0\" but must be \"2.0\""],
        false,
    );
}

#[test]
fn needs_an_interface_type() {
    let mut md = dahlquist();
    md.co_simulation = None;
    assert_violations(
        &md,
        &["fmiModelDescription: has neither a CoSimulation nor a ModelExchange element"],
        false,
    );
}

#[test]
fn model_identifier_is_a_c_identifier() {
    let mut md = dahlquist();
    md.co_simulation.as_mut().unwrap().model_identifier = "my-model".into();
    assert_violations(
        &md,
        &["CoSimulation: modelIdentifier \"my-model\" is not a valid C identifier"],
        false,
    );
}

#[test]
fn naming_convention_and_date_follow_the_schema() {
    let mut md = dahlquist();
    md.variable_naming_convention = Some("hierarchical".into());
    md.generation_date_and_time = Some("13.12.2026 21:00".into());
    // FMPy's XML schema rejects both.
    assert_violations(
        &md,
        &[
            "fmiModelDescription: variableNamingConvention is \"hierarchical\" but must be \"flat\" or \"structured\"",
            "fmiModelDescription: generationDateAndTime \"13.12.2026 21:00\" is not an xs:dateTime such as \"2026-01-31T12:00:00Z\"",
        ],
        true,
    );
}

#[test]
fn xs_date_time_forms() {
    for ok in [
        "2026-12-13T21:00:00Z",
        "2026-12-13T21:00:00",
        "2026-12-13T21:00:00.123+01:00",
        "-0044-03-15T12:00:00-05:30",
    ] {
        assert!(is_xs_date_time(ok), "{ok}");
    }
    for bad in [
        "2026-12-13",
        "2026-13-01T00:00:00Z",
        "2026-12-13 21:00:00",
        "2026-12-13T21:00Z",
        "2026-12-13T21:00:00+1",
    ] {
        assert!(!is_xs_date_time(bad), "{bad}");
    }
}

#[test]
fn needs_a_variable() {
    let mut md = dahlquist();
    md.model_variables.clear();
    md.model_structure = ModelStructure::default();
    assert_violations(
        &md,
        &["ModelVariables: must contain at least one ScalarVariable"],
        true,
    );
}

// --- units and types --------------------------------------------------------------

#[test]
fn unit_definitions_are_unique_and_invertible() {
    let mut md = dahlquist();
    let mut m = Unit::new("m");
    m.display_units = vec![
        DisplayUnit::new("mm", 1000.0),
        DisplayUnit::new("mm", 1000.0),
        DisplayUnit::new("zero", 0.0),
    ];
    md.unit_definitions = vec![m, Unit::new("m")];
    assert_violations(
        &md,
        &[
            "Unit \"m\": defines display unit \"mm\" more than once",
            "Unit \"m\": display unit \"zero\" has factor 0",
            "Unit \"m\": is defined more than once in UnitDefinitions",
        ],
        false,
    );
}

#[test]
fn type_definitions() {
    let mut md = dahlquist();
    let real = |unit: &str| {
        TypeKind::Real(RealAttributes {
            unit: Some(unit.into()),
            min: Some(2.0),
            max: Some(1.0),
            ..Default::default()
        })
    };
    md.type_definitions = vec![
        SimpleType {
            name: "Length".into(),
            description: None,
            kind: real("m"),
        },
        SimpleType {
            name: "Length".into(),
            description: None,
            kind: TypeKind::Boolean,
        },
        SimpleType {
            name: "k".into(),
            description: None,
            kind: TypeKind::String,
        },
        SimpleType {
            name: "E".into(),
            description: None,
            kind: TypeKind::Enumeration {
                quantity: None,
                items: vec![
                    EnumItem {
                        name: "a".into(),
                        value: 1,
                        description: None,
                    },
                    EnumItem {
                        name: "a".into(),
                        value: 1,
                        description: None,
                    },
                ],
            },
        },
        SimpleType {
            name: "Empty".into(),
            description: None,
            kind: TypeKind::Enumeration {
                quantity: None,
                items: vec![],
            },
        },
    ];
    assert_violations(
        &md,
        &[
            "SimpleType \"Length\": unit \"m\" is not defined in UnitDefinitions",
            "SimpleType \"Length\": min=2 is greater than max=1",
            "SimpleType \"Length\": is defined more than once in TypeDefinitions",
            "SimpleType \"k\": has the same name as a variable",
            "SimpleType \"E\": Enumeration value 1 is used by more than one Item",
            "SimpleType \"E\": Enumeration Item name \"a\" is not unique",
            "SimpleType \"Empty\": Enumeration has no Item",
        ],
        false,
    );
}

// --- variables --------------------------------------------------------------------

#[test]
fn variable_names_are_unique() {
    let mut md = dahlquist();
    md.model_variables[3].name = "x".into();
    assert_violations(
        &md,
        &["x: variable name is not unique (variables 2 and 4 have it)"],
        true,
    );
}

#[test]
fn flat_names_have_no_line_breaks_or_tabs() {
    let mut md = dahlquist();
    md.model_variables[3].name = "k\tgain".into();
    assert_violations(
        &md,
        &["k\tgain: variable name contains an illegal tab character"],
        true,
    );
}

#[test]
fn structured_names_follow_the_ebnf() {
    let mut md = dahlquist();
    md.variable_naming_convention = Some("structured".into());
    md.model_variables[3].name = "2k".into();
    assert_violations(
        &md,
        &["2k: is not a legal variable name for variableNamingConvention=\"structured\""],
        true,
    );
}

#[test]
fn structured_name_grammar() {
    // Examples from FMI 2.0 section 2.2.9 and its EBNF.
    for ok in [
        "x",
        "_a1",
        "a.b.c",
        "a[1]",
        "a.b[2,3].c",
        "der(x)",
        "der(a.b[1],2)",
        "'quoted name.+'",
        "'esc\\'aped'",
        "a.'b c'",
    ] {
        assert!(is_structured_name(ok), "{ok}");
    }
    for bad in [
        "",
        "1a",
        "a..b",
        "a.",
        "a[]",
        "a[1",
        "a[x]",
        "der(x",
        "der()",
        "der(x,)",
        "''",
        "'unterminated",
        "a b",
        "ä",
    ] {
        assert!(!is_structured_name(bad), "{bad}");
    }
}

#[test]
fn only_reals_are_continuous() {
    let mut md = dahlquist();
    md.model_variables.push(ScalarVariable::new(
        "n",
        4,
        VariableType::Integer {
            attrs: IntegerAttributes::default(),
            declared_type: None,
            start: None,
        },
    ));
    assert_violations(
        &md,
        &["n: is of type Integer and must not have variability=\"continuous\""],
        true,
    );
}

#[test]
fn illegal_causality_variability_pair() {
    // Spec 2.2.7 table: a parameter is fixed or tunable, never continuous.
    let mut md = dahlquist();
    md.model_variables[3].variability = Variability::Continuous;
    md.model_variables[3].initial = None;
    assert_violations(
        &md,
        &["k: the combination causality=\"parameter\" and variability=\"continuous\" is not allowed"],
        true,
    );
}

#[test]
fn illegal_initial_for_the_pair() {
    // Spec 2.2.7 table, case A: a parameter has initial="exact" only.
    let mut md = dahlquist();
    md.model_variables[3].initial = Some(Initial::Approx);
    assert_violations(
        &md,
        &["k: initial=\"approx\" is not allowed with causality=\"parameter\" and variability=\"fixed\""],
        true,
    );
}

#[test]
fn start_value_required() {
    let mut md = dahlquist();
    *real_mut(&mut md.model_variables[3]).1 = None;
    assert_violations(&md, &["k: has initial=\"exact\" but no start value"], true);

    let mut md = dahlquist();
    md.model_variables.push(ScalarVariable {
        causality: Causality::Input,
        ..ScalarVariable::new("u", 4, VariableType::real())
    });
    assert_violations(
        &md,
        &["u: has causality=\"input\" but no start value"],
        true,
    );
}

#[test]
fn start_value_forbidden() {
    let mut md = dahlquist();
    *real_mut(&mut md.model_variables[2]).1 = Some(0.0); // der(x), initial="calculated"
    assert_violations(
        &md,
        &["der(x): has initial=\"calculated\" but provides a start value"],
        true,
    );

    let mut md = dahlquist();
    *real_mut(&mut md.model_variables[0]).1 = Some(0.0); // time
    assert_violations(
        &md,
        &["time: has causality=\"independent\" but provides a start value"],
        true,
    );
}

#[test]
fn one_real_independent_variable() {
    let mut md = dahlquist();
    md.model_variables.push(ScalarVariable {
        causality: Causality::Independent,
        ..ScalarVariable::new("t2", 9, VariableType::real())
    });
    md.model_variables.push(ScalarVariable {
        causality: Causality::Independent,
        variability: Variability::Discrete,
        ..ScalarVariable::new(
            "step",
            9,
            VariableType::Boolean {
                declared_type: None,
                start: None,
            },
        )
    });
    assert_violations(
        &md,
        &[
            "t2: is a second variable with causality=\"independent\"; at most one is allowed",
            "step: is a second variable with causality=\"independent\"; at most one is allowed",
            "step: has causality=\"independent\" but is of type Boolean, not Real",
            "step: the combination causality=\"independent\" and variability=\"discrete\" is not allowed",
        ],
        false,
    );
}

#[test]
fn declared_type_must_exist_and_match() {
    let mut md = dahlquist();
    md.type_definitions.push(SimpleType {
        name: "Flag".into(),
        description: None,
        kind: TypeKind::Boolean,
    });
    if let VariableType::Real { declared_type, .. } = &mut md.model_variables[1].var_type {
        *declared_type = Some("Length".into());
    }
    if let VariableType::Real { declared_type, .. } = &mut md.model_variables[3].var_type {
        *declared_type = Some("Flag".into());
    }
    assert_violations(
        &md,
        &[
            "x: declaredType \"Length\" is not defined in TypeDefinitions",
            "k: is of type Real but its declaredType \"Flag\" is of type Boolean",
        ],
        true,
    );
}

#[test]
fn units_must_be_defined() {
    let mut md = dahlquist();
    md.unit_definitions.push(Unit::new("m"));
    real_mut(&mut md.model_variables[1]).0.unit = Some("m".into());
    real_mut(&mut md.model_variables[1]).0.display_unit = Some("mm".into());
    real_mut(&mut md.model_variables[3]).0.unit = Some("1/s".into());
    assert_violations(
        &md,
        &[
            "x: display unit \"mm\" is not defined for unit \"m\"",
            "k: unit \"1/s\" is not defined in UnitDefinitions",
        ],
        true,
    );
    let mut md = dahlquist();
    real_mut(&mut md.model_variables[3]).0.display_unit = Some("deg".into());
    assert_violations(&md, &["k: has display unit \"deg\" but no unit"], false);
}

#[test]
fn start_within_min_and_max() {
    let mut md = dahlquist();
    let (attrs, _, _) = real_mut(&mut md.model_variables[3]); // k, start 1
    attrs.min = Some(2.0);
    let (attrs, start, _) = real_mut(&mut md.model_variables[1]); // x
    attrs.min = Some(0.0);
    attrs.max = Some(0.5);
    *start = Some(0.75);
    md.model_variables.push(ScalarVariable {
        causality: Causality::Parameter,
        variability: Variability::Fixed,
        ..ScalarVariable::new(
            "bad_range",
            9,
            VariableType::Real {
                attrs: RealAttributes {
                    min: Some(1.0),
                    max: Some(-1.0),
                    ..Default::default()
                },
                declared_type: None,
                start: Some(0.0),
                derivative: None,
                reinit: false,
            },
        )
    });
    assert_violations(
        &md,
        &[
            "x: start=0.75 is greater than max=0.5",
            "k: start=1 is less than min=2",
            "bad_range: min=1 is greater than max=-1",
        ],
        false,
    );
}

#[test]
fn integer_and_enumeration_ranges_come_from_the_declared_type() {
    let mut md = dahlquist();
    md.type_definitions.push(SimpleType {
        name: "Small".into(),
        description: None,
        kind: TypeKind::Integer(IntegerAttributes {
            quantity: None,
            min: Some(0),
            max: Some(3),
        }),
    });
    md.type_definitions.push(SimpleType {
        name: "Mode".into(),
        description: None,
        kind: TypeKind::Enumeration {
            quantity: None,
            items: vec![
                EnumItem {
                    name: "a".into(),
                    value: 1,
                    description: None,
                },
                EnumItem {
                    name: "c".into(),
                    value: 3,
                    description: None,
                },
            ],
        },
    });
    let param = |name: &str, t| ScalarVariable {
        causality: Causality::Parameter,
        variability: Variability::Fixed,
        ..ScalarVariable::new(name, 9, t)
    };
    md.model_variables.push(param(
        "n",
        VariableType::Integer {
            attrs: IntegerAttributes::default(),
            declared_type: Some("Small".into()),
            start: Some(4),
        },
    ));
    md.model_variables.push(param(
        "mode",
        VariableType::Enumeration {
            declared_type: "Mode".into(),
            quantity: None,
            min: None,
            max: None,
            start: Some(2),
        },
    ));
    md.model_variables.push(param(
        "mode2",
        VariableType::Enumeration {
            declared_type: "Mode".into(),
            quantity: None,
            min: None,
            max: None,
            start: Some(7),
        },
    ));
    assert_violations(
        &md,
        &[
            "n: start=4 is greater than max=3",
            "mode: start=2 is not the value of an Item of its Enumeration",
            "mode2: start=7 is greater than max=3",
            "mode2: start=7 is not the value of an Item of its Enumeration",
        ],
        false,
    );
}

#[test]
fn derivative_must_refer_to_another_real() {
    let mut md = dahlquist();
    *real_mut(&mut md.model_variables[2]).2 = Some(9);
    assert_violations(
        &md,
        &["der(x): derivative=\"9\" does not refer to a variable (there are 4)"],
        true,
    );

    let mut md = dahlquist();
    *real_mut(&mut md.model_variables[2]).2 = Some(3);
    assert_violations(
        &md,
        &["der(x): derivative=\"3\" refers to the variable itself"],
        false,
    );
}

#[test]
fn reinit_only_with_model_exchange() {
    let mut md = dahlquist();
    if let VariableType::Real { reinit, .. } = &mut md.model_variables[1].var_type {
        *reinit = true;
    }
    assert_violations(
        &md,
        &["x: has reinit=\"true\", which only a Model Exchange FMU may use"],
        false,
    );
    md.has_model_exchange = true;
    assert_violations(&md, &[], false);
}

// --- model structure --------------------------------------------------------------

#[test]
fn unknown_indices_must_exist() {
    let mut md = dahlquist();
    md.model_structure.outputs[0].dependencies = Some(vec![5]);
    md.model_structure.initial_unknowns.push(Unknown {
        index: 7,
        ..Default::default()
    });
    assert_violations(
        &md,
        &[
            "x: dependency 5 in ModelStructure/Outputs does not refer to a variable (there are 4)",
            "ModelStructure/InitialUnknowns: Unknown index=\"7\" does not refer to a variable (there are 4)",
        ],
        true,
    );
}

#[test]
fn dependencies_and_kinds_go_together() {
    let mut md = dahlquist();
    md.model_structure.outputs[0].dependencies_kind = Some(vec!["dependent".into()]);
    md.model_structure.derivatives[0].dependencies = Some(vec![2]);
    md.model_structure.derivatives[0].dependencies_kind =
        Some(vec!["constant".into(), "fixed".into()]);
    assert_violations(
        &md,
        &[
            "x: in ModelStructure/Outputs, dependenciesKind is given without dependencies",
            "der(x): in ModelStructure/Derivatives, dependencies has 1 entries but dependenciesKind has 2",
        ],
        true,
    );
    let mut md = dahlquist();
    md.model_structure.outputs[0].dependencies = Some(vec![1]);
    md.model_structure.outputs[0].dependencies_kind = Some(vec!["linear".into()]);
    assert_violations(
        &md,
        &["x: in ModelStructure/Outputs, dependenciesKind \"linear\" is not allowed"],
        true,
    );
}

#[test]
fn every_output_in_outputs_once_and_in_order() {
    let mut md = dahlquist();
    md.model_structure.outputs.clear();
    assert_violations(
        &md,
        &["x: has causality=\"output\" but is not listed in ModelStructure/Outputs"],
        true,
    );

    let mut md = dahlquist();
    md.model_structure.outputs.push(Unknown {
        index: 1,
        ..Default::default()
    });
    assert_violations(
        &md,
        &[
            "ModelStructure/Outputs: is not in ModelVariables order: \"x\" (index 2) is listed before \"time\" (index 1)",
            "time: is listed in ModelStructure/Outputs but has causality=\"independent\"",
        ],
        true,
    );

    let mut md = dahlquist();
    md.model_structure.outputs.push(Unknown {
        index: 2,
        ..Default::default()
    });
    assert_violations(
        &md,
        &["x: is listed more than once in ModelStructure/Outputs"],
        false,
    );
}

#[test]
fn derivatives_need_the_derivative_attribute() {
    let mut md = dahlquist();
    md.model_structure.derivatives[0].index = 4; // k is no derivative
    assert_violations(
        &md,
        &[
            "k: is listed in ModelStructure/Derivatives but has no attribute \"derivative\"",
            // The derivatives no longer name der(x), so it is no initial unknown any more.
            "der(x): is listed in ModelStructure/InitialUnknowns but is not an initial unknown \
             (only outputs and states/derivatives with initial=\"approx\" or \"calculated\" and calculated parameters are)",
        ],
        true,
    );
}

#[test]
fn initial_unknowns_are_the_spec_set() {
    // Missing: der(x) is a state derivative with initial="calculated".
    let mut md = dahlquist();
    md.model_structure.initial_unknowns.clear();
    assert_violations(
        &md,
        &["der(x): is a state derivative with initial=\"approx\" or \"calculated\" but is not listed in ModelStructure/InitialUnknowns"],
        true,
    );

    // Extra: k is a parameter with initial="exact", a known.
    let mut md = dahlquist();
    md.model_structure.initial_unknowns.push(Unknown {
        index: 4,
        ..Default::default()
    });
    assert_violations(
        &md,
        &["k: is listed in ModelStructure/InitialUnknowns but is not an initial unknown \
           (only outputs and states/derivatives with initial=\"approx\" or \"calculated\" and calculated parameters are)"],
        true,
    );

    // A state with initial="approx" and a calculated parameter become initial unknowns.
    let mut md = dahlquist();
    md.model_variables[1].initial = Some(Initial::Approx);
    md.model_variables.push(ScalarVariable {
        causality: Causality::CalculatedParameter,
        variability: Variability::Fixed,
        ..ScalarVariable::new("k2", 4, VariableType::real())
    });
    assert_violations(
        &md,
        &[
            "x: is an output with initial=\"approx\" or \"calculated\" but is not listed in ModelStructure/InitialUnknowns",
            "k2: is a calculated parameter but is not listed in ModelStructure/InitialUnknowns",
        ],
        true,
    );

    // In index order (spec 2.2.8).
    let mut md = dahlquist();
    md.model_variables[1].initial = Some(Initial::Approx);
    md.model_structure.initial_unknowns.push(Unknown {
        index: 2,
        ..Default::default()
    });
    assert_violations(
        &md,
        &["ModelStructure/InitialUnknowns: is not in ModelVariables order: \"der(x)\" (index 3) is listed before \"x\" (index 2)"],
        false,
    );
}

// --- default experiment -----------------------------------------------------------

#[test]
fn default_experiment_values_are_usable() {
    let mut md = dahlquist();
    md.default_experiment = Some(DefaultExperiment {
        start_time: Some(1.0),
        stop_time: Some(0.5),
        tolerance: Some(-1e-6),
        step_size: Some(0.0),
    });
    assert_violations(
        &md,
        &[
            "DefaultExperiment: stopTime=0.5 is before startTime=1",
            "DefaultExperiment: stepSize=0 is not a positive number",
            "DefaultExperiment: tolerance=-0.000001 is not a positive number",
        ],
        false,
    );
}
