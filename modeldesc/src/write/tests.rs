use super::*;
use crate::testutil::{fmpy_python, run_fmpy};
use crate::validate;

const VENDOR: &str = include_str!("../../tests/fixtures/vendor_bouncing_ball.xml");
const DAHLQUIST: &str = include_str!("../../tests/fixtures/dahlquist.xml");

/// A description that uses every attribute the data model has, with awkward strings and
/// numbers, and that is nevertheless valid FMI 2.0.
fn everything() -> ModelDescription {
    let mut vars = real_variables();
    vars.extend(other_variables());
    vars[2].description = Some(String::new());
    ModelDescription {
        fmi_version: "2.0".into(),
        model_name: "Every & all".into(),
        guid: "{00000000-0000-0000-0000-000000000001}".into(),
        description: Some("All attributes <at once>".into()),
        author: Some("modeldesc tests".into()),
        version: Some("0.1".into()),
        copyright: Some("none".into()),
        license: Some("MIT OR Apache-2.0".into()),
        generation_tool: Some("modeldesc".into()),
        generation_date_and_time: Some("2026-12-13T21:00:00.5+01:00".into()),
        variable_naming_convention: Some("structured".into()),
        number_of_event_indicators: Some(0),
        co_simulation: Some(CoSimulation {
            model_identifier: "every_all".into(),
            needs_execution_tool: true,
            can_handle_variable_communication_step_size: true,
            can_interpolate_inputs: true,
            max_output_derivative_order: 2,
            can_run_asynchronuously: true,
            can_be_instantiated_only_once_per_process: true,
            can_not_use_memory_management_functions: true,
            can_get_and_set_fmu_state: true,
            can_serialize_fmu_state: true,
            provides_directional_derivative: true,
        }),
        has_model_exchange: true,
        unit_definitions: every_unit(),
        type_definitions: every_type(),
        log_categories: vec![
            LogCategory {
                name: "logAll".into(),
                description: Some("everything".into()),
            },
            LogCategory {
                name: "logNone".into(),
                description: None,
            },
        ],
        default_experiment: Some(DefaultExperiment {
            start_time: Some(0.0),
            stop_time: Some(1e21),
            tolerance: Some(1e-7),
            step_size: None,
        }),
        model_variables: vars,
        model_structure: every_structure(),
    }
}

/// The Reals of [`everything`]: the independent time, a parameter, a state and its
/// derivative.
fn real_variables() -> Vec<ScalarVariable> {
    let real =
        |attrs: RealAttributes, start: Option<f64>, derivative: Option<u32>| VariableType::Real {
            attrs,
            declared_type: None,
            start,
            derivative,
            reinit: false,
        };
    vec![
        ScalarVariable {
            causality: Causality::Independent,
            description: Some("time, in s".into()),
            ..ScalarVariable::new(
                "time",
                0,
                real(
                    RealAttributes {
                        unit: Some("s".into()),
                        ..Default::default()
                    },
                    None,
                    None,
                ),
            )
        },
        ScalarVariable {
            causality: Causality::Parameter,
            variability: Variability::Fixed,
            initial: Some(Initial::Exact),
            description: Some(
                "quotes \" & <angles> 'apostrophes'\n\ttab, newline, ümlaut, 角度".into(),
            ),
            ..ScalarVariable::new(
                "angle",
                1,
                VariableType::Real {
                    attrs: RealAttributes {
                        quantity: Some("Angle".into()),
                        unit: Some("rad".into()),
                        display_unit: Some("deg".into()),
                        relative_quantity: true,
                        min: Some(-std::f64::consts::PI),
                        max: Some(std::f64::consts::PI),
                        nominal: Some(1e-300),
                        unbounded: true,
                    },
                    declared_type: Some("Angle".into()),
                    start: Some(0.1),
                    derivative: None,
                    reinit: false,
                },
            )
        },
        ScalarVariable {
            causality: Causality::Output,
            initial: Some(Initial::Exact),
            can_handle_multiple_set_per_time_instant: Some(true),
            ..ScalarVariable::new(
                "x",
                2,
                real(
                    RealAttributes {
                        min: Some(f64::NEG_INFINITY),
                        max: Some(f64::INFINITY),
                        ..Default::default()
                    },
                    Some(-0.0),
                    None,
                ),
            )
        },
        ScalarVariable {
            initial: Some(Initial::Approx),
            ..ScalarVariable::new(
                "der(x)",
                3,
                VariableType::Real {
                    attrs: RealAttributes {
                        nominal: Some(5e-324),
                        ..Default::default()
                    },
                    declared_type: None,
                    start: Some(1.7976931348623157e308),
                    derivative: Some(3),
                    reinit: true,
                },
            )
        },
    ]
}

/// The Integer, Boolean, String and Enumeration variables of [`everything`].
fn other_variables() -> Vec<ScalarVariable> {
    vec![
        ScalarVariable {
            causality: Causality::CalculatedParameter,
            variability: Variability::Tunable,
            initial: Some(Initial::Calculated),
            ..ScalarVariable::new(
                "count",
                0,
                VariableType::Integer {
                    attrs: IntegerAttributes {
                        quantity: Some("Count".into()),
                        min: Some(i32::MIN),
                        max: Some(i32::MAX),
                    },
                    declared_type: Some("Count".into()),
                    start: None,
                },
            )
        },
        ScalarVariable {
            causality: Causality::Input,
            variability: Variability::Discrete,
            ..ScalarVariable::new(
                "enable",
                0,
                VariableType::Boolean {
                    declared_type: None,
                    start: Some(true),
                },
            )
        },
        ScalarVariable {
            causality: Causality::Parameter,
            variability: Variability::Fixed,
            ..ScalarVariable::new(
                "file",
                0,
                VariableType::String {
                    declared_type: None,
                    start: Some(String::new()),
                },
            )
        },
        ScalarVariable {
            causality: Causality::Output,
            variability: Variability::Discrete,
            initial: Some(Initial::Exact),
            ..ScalarVariable::new(
                "mode",
                4,
                VariableType::Enumeration {
                    declared_type: "Mode".into(),
                    quantity: Some("Mode".into()),
                    min: Some(-1),
                    max: Some(2),
                    start: Some(2),
                },
            )
        },
    ]
}

fn every_unit() -> Vec<Unit> {
    vec![
        Unit {
            name: "rad".into(),
            base_unit: Some(BaseUnit {
                rad: 1,
                ..BaseUnit::default()
            }),
            display_units: vec![DisplayUnit::new("deg", 57.29577951308232)],
        },
        Unit {
            name: "s".into(),
            base_unit: None,
            display_units: vec![],
        },
        Unit {
            name: "weird".into(),
            base_unit: Some(BaseUnit {
                kg: 1,
                m: -2,
                s: 3,
                a: -4,
                k: 5,
                mol: -6,
                cd: 7,
                rad: -8,
                factor: 1e-3,
                offset: -273.15,
            }),
            display_units: vec![
                DisplayUnit {
                    name: "w1".into(),
                    factor: 0.5,
                    offset: 1.25,
                },
                DisplayUnit {
                    name: "w2".into(),
                    factor: 1.0,
                    offset: 0.0,
                },
            ],
        },
    ]
}

fn every_type() -> Vec<SimpleType> {
    vec![
        SimpleType {
            name: "Angle".into(),
            description: Some("plane angle".into()),
            kind: TypeKind::Real(RealAttributes {
                quantity: Some("Angle".into()),
                unit: Some("rad".into()),
                ..Default::default()
            }),
        },
        SimpleType {
            name: "Count".into(),
            description: None,
            kind: TypeKind::Integer(IntegerAttributes {
                quantity: None,
                min: Some(0),
                max: None,
            }),
        },
        SimpleType {
            name: "Flag".into(),
            description: None,
            kind: TypeKind::Boolean,
        },
        SimpleType {
            name: "Text".into(),
            description: None,
            kind: TypeKind::String,
        },
        SimpleType {
            name: "Mode".into(),
            description: None,
            kind: TypeKind::Enumeration {
                quantity: Some("Mode".into()),
                items: vec![
                    EnumItem {
                        name: "off".into(),
                        value: -1,
                        description: Some("switched off".into()),
                    },
                    EnumItem {
                        name: "on".into(),
                        value: 2,
                        description: None,
                    },
                ],
            },
        },
    ]
}

fn every_structure() -> ModelStructure {
    ModelStructure {
        outputs: vec![
            Unknown {
                index: 3,
                dependencies: Some(vec![]),
                dependencies_kind: Some(vec![]),
            },
            Unknown {
                index: 8,
                dependencies: Some(vec![3, 6]),
                dependencies_kind: Some(vec!["dependent".into(), "discrete".into()]),
            },
        ],
        derivatives: vec![Unknown {
            index: 4,
            dependencies: Some(vec![3]),
            dependencies_kind: None,
        }],
        initial_unknowns: vec![
            Unknown {
                index: 4,
                dependencies: None,
                dependencies_kind: None,
            },
            Unknown {
                index: 5,
                dependencies: Some(vec![2]),
                dependencies_kind: Some(vec!["fixed".into()]),
            },
        ],
    }
}

fn round_trip(md: &ModelDescription) {
    let xml = md.to_xml();
    let back = ModelDescription::from_xml(&xml).unwrap_or_else(|e| panic!("{e}\n{xml}"));
    assert_eq!(&back, md, "round trip changed the description; XML:\n{xml}");
    // Deterministic and a fixed point: writing what was read gives the same bytes.
    assert_eq!(back.to_xml(), xml);
}

#[test]
fn round_trip_vendor_fixture() {
    round_trip(&ModelDescription::from_xml(VENDOR).unwrap());
}

#[test]
fn round_trip_dahlquist_fixture() {
    round_trip(&ModelDescription::from_xml(DAHLQUIST).unwrap());
}

#[test]
fn round_trip_every_attribute() {
    let md = everything();
    assert_eq!(
        validate(&md),
        vec![],
        "the test description itself should be valid"
    );
    round_trip(&md);
}

#[test]
fn round_trip_default_description() {
    // Not valid FMI (no variables), but writing and reading must still agree.
    round_trip(&ModelDescription {
        fmi_version: "2.0".into(),
        ..Default::default()
    });
}

#[test]
fn same_input_gives_identical_bytes() {
    let a = everything().to_xml();
    let b = everything().clone().to_xml();
    assert_eq!(a, b);
    assert!(a.ends_with("</fmiModelDescription>\n"));
    assert!(a.starts_with("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<fmiModelDescription\n"));
}

#[test]
fn reals_use_shortest_round_trip_form() {
    // Expected strings: Rust's `{:?}` (shortest representation that parses back to the
    // same f64), and the XSD spellings INF/-INF/NaN.
    assert_eq!(format_f64(1.0), "1.0");
    assert_eq!(format_f64(0.1), "0.1");
    assert_eq!(format_f64(57.29577951308232), "57.29577951308232");
    assert_eq!(format_f64(1e-7), "1e-7");
    assert_eq!(format_f64(-9.81), "-9.81");
    assert_eq!(format_f64(1e21), "1e21");
    assert_eq!(format_f64(f64::INFINITY), "INF");
    assert_eq!(format_f64(f64::NEG_INFINITY), "-INF");
    assert_eq!(format_f64(f64::NAN), "NaN");
    for x in [0.1 + 0.2, 1.0 / 3.0, 5e-324, f64::MAX, -0.0, 6.02214076e23] {
        assert_eq!(
            format_f64(x).parse::<f64>().unwrap().to_bits(),
            x.to_bits(),
            "{x:?}"
        );
    }
}

#[test]
fn nan_start_survives_the_round_trip() {
    // NaN != NaN, so this cannot go through round_trip(); compare the bits instead.
    let mut md = everything();
    let VariableType::Real { start, .. } = &mut md.model_variables[3].var_type else {
        panic!()
    };
    *start = Some(f64::NAN);
    let back = ModelDescription::from_xml(&md.to_xml()).unwrap();
    assert!(back.model_variables[3].real_start().unwrap().is_nan());
}

#[test]
fn characters_xml_cannot_carry_are_replaced() {
    let mut md = everything();
    md.description = Some("bell\u{7} nul\u{0} ok\u{FFFF}".into());
    let xml = md.to_xml();
    assert!(xml.contains("description=\"bell\u{FFFD} nul\u{FFFD} ok\u{FFFD}\""));
    let back = ModelDescription::from_xml(&xml).unwrap();
    assert_eq!(
        back.description.as_deref(),
        Some("bell\u{FFFD} nul\u{FFFD} ok\u{FFFD}")
    );
}

#[test]
fn small_description_is_written_exactly() {
    // Expected document written by hand following the element order of
    // fmi2ModelDescription.xsd and the writer's documented conventions.
    let md = ModelDescription {
        fmi_version: "2.0".into(),
        model_name: "Tiny".into(),
        guid: "g".into(),
        co_simulation: Some(CoSimulation {
            model_identifier: "Tiny".into(),
            ..Default::default()
        }),
        model_variables: vec![ScalarVariable {
            causality: Causality::Output,
            ..ScalarVariable::new("y", 7, VariableType::real())
        }],
        model_structure: ModelStructure {
            outputs: vec![Unknown {
                index: 1,
                ..Default::default()
            }],
            derivatives: vec![],
            initial_unknowns: vec![Unknown {
                index: 1,
                ..Default::default()
            }],
        },
        ..Default::default()
    };
    let expected = "\
<?xml version=\"1.0\" encoding=\"UTF-8\"?>
<fmiModelDescription
  fmiVersion=\"2.0\"
  modelName=\"Tiny\"
  guid=\"g\">
  <CoSimulation
    modelIdentifier=\"Tiny\"/>
  <ModelVariables>
    <!-- 1 -->
    <ScalarVariable name=\"y\" valueReference=\"7\" causality=\"output\" variability=\"continuous\">
      <Real/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index=\"1\"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index=\"1\"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
";
    assert_eq!(md.to_xml(), expected);
    assert_eq!(validate(&md), vec![]);
}

#[test]
fn fmpy_accepts_what_we_write() {
    let python = fmpy_python();
    // Everything-description: FMPy must see the same numbers and strings we wrote.
    let ok = |name, md: &ModelDescription, probe| {
        run_fmpy(&python, name, md, probe)
            .unwrap_or_else(|p| panic!("FMPy rejected {name}:\n{}", p.join("\n")))
    };
    let out = ok(
        "everything",
        &everything(),
        "a = md.modelVariables[1]\n\
         print(md.modelName, md.coSimulation.modelIdentifier, md.coSimulation.maxOutputDerivativeOrder)\n\
         print(repr(a.description))\n\
         print(a.min, a.max, a.nominal, a.start, a.unit, a.displayUnit)\n\
         print([(d.name, d.factor) for d in md.unitDefinitions[0].displayUnits])\n\
         print([v.name for v in md.modelVariables])\n\
         print([u.variable.name for u in md.initialUnknowns], md.modelVariables[3].derivative.name)",
    );
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines[0], "Every & all every_all 2");
    assert_eq!(
        lines[1],
        "'quotes \" & <angles> \\'apostrophes\\'\\n\\ttab, newline, ümlaut, 角度'"
    );
    assert_eq!(
        lines[2],
        "-3.141592653589793 3.141592653589793 1e-300 0.1 rad deg"
    );
    assert_eq!(lines[3], "[('deg', 57.29577951308232)]");
    assert_eq!(
        lines[4],
        "['time', 'angle', 'x', 'der(x)', 'count', 'enable', 'file', 'mode']"
    );
    // InitialUnknowns resolved by FMPy; der(x) has derivative="3", i.e. it is d/dt of x.
    assert_eq!(lines[5], "['der(x)', 'count'] x");

    for (name, xml) in [("vendor", VENDOR), ("dahlquist", DAHLQUIST)] {
        let md = ModelDescription::from_xml(xml).unwrap();
        let out = ok(name, &md, "print(len(md.modelVariables))");
        assert_eq!(out.trim(), md.model_variables.len().to_string());
    }
}
