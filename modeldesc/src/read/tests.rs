use super::*;

const VENDOR: &str = include_str!("../../tests/fixtures/vendor_bouncing_ball.xml");
const DAHLQUIST: &str = include_str!("../../tests/fixtures/dahlquist.xml");
const MISMATCHED: &str = include_str!("../../tests/fixtures/malformed_mismatched_tag.xml");

/// A minimal document with `vars` as the content of ModelVariables.
fn doc(vars: &str) -> String {
    format!(
        "<?xml version=\"1.0\"?>\n<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\">\n\
         <CoSimulation modelIdentifier=\"M\"/>\n<ModelVariables>\n{vars}\n</ModelVariables>\n\
         <ModelStructure/>\n</fmiModelDescription>\n"
    )
}

fn err(xml: &str) -> ParseError {
    ModelDescription::from_xml(xml).expect_err("document should be rejected")
}

#[test]
fn vendor_description_root_and_capabilities() {
    // Expected values: the attributes written in the fixture.
    let md = ModelDescription::from_xml(VENDOR).unwrap();
    assert_eq!(md.fmi_version, "2.0");
    assert_eq!(md.model_name, "BouncingBall");
    assert_eq!(md.guid, "{1AE5E10D-9521-4DE3-80B9-D0EAAA7D5AF1}");
    assert_eq!(md.author.as_deref(), Some("A. Vendor & Co.")); // &amp; unescaped
    assert_eq!(md.version.as_deref(), Some("1.0.1"));
    assert_eq!(md.license.as_deref(), Some("BSD-2-Clause"));
    assert_eq!(
        md.generation_date_and_time.as_deref(),
        Some("2026-12-13T21:00:00Z")
    );
    assert_eq!(md.variable_naming_convention.as_deref(), Some("structured"));
    assert_eq!(md.number_of_event_indicators, Some(1));
    assert!(md.has_model_exchange);
    let cs = md.co_simulation.as_ref().unwrap();
    assert_eq!(cs.model_identifier, "BouncingBall");
    assert!(cs.can_handle_variable_communication_step_size);
    assert!(!cs.can_interpolate_inputs); // given as "false"
    assert_eq!(cs.max_output_derivative_order, 1);
    assert!(cs.can_not_use_memory_management_functions); // given as "1"
    assert!(cs.can_get_and_set_fmu_state && cs.can_serialize_fmu_state);
    assert!(!cs.provides_directional_derivative);
    // Absent flags default to false (FMI 2.0 schema).
    assert!(!cs.needs_execution_tool && !cs.can_run_asynchronuously);
    assert!(!cs.can_be_instantiated_only_once_per_process);
}

#[test]
fn vendor_description_units_types_categories_experiment() {
    let md = ModelDescription::from_xml(VENDOR).unwrap();
    let names: Vec<&str> = md
        .unit_definitions
        .iter()
        .map(|u| u.name.as_str())
        .collect();
    assert_eq!(names, ["s", "m", "m/s", "m/s2", "rad", "degC"]);
    let m = md.unit("m").unwrap();
    assert_eq!(
        m.base_unit,
        Some(BaseUnit {
            m: 1,
            ..BaseUnit::default()
        })
    );
    assert_eq!(m.display_units, [DisplayUnit::new("mm", 1000.0)]);
    let ms2 = md.unit("m/s2").unwrap().base_unit.clone().unwrap();
    assert_eq!((ms2.m, ms2.s, ms2.factor, ms2.offset), (1, -2, 1.0, 0.0));
    let deg = md.unit("rad").unwrap().display_unit("deg").unwrap();
    assert_eq!(deg.factor, 57.29577951308232);
    assert_eq!(deg.offset, 0.0);
    // 180/pi within one rounding: the factor is the one from the fixture, not recomputed.
    assert!((deg.to_display(std::f64::consts::PI) - 180.0).abs() < 1e-12);
    let deg_c = md.unit("degC").unwrap();
    assert_eq!(deg_c.base_unit.as_ref().unwrap().k, 1);
    assert_eq!(deg_c.base_unit.as_ref().unwrap().offset, 273.15);
    // 20 degC is 68 degF: 1.8 * 20 + 32.
    assert_eq!(deg_c.display_unit("degF").unwrap().to_display(20.0), 68.0);

    assert_eq!(md.type_definitions.len(), 6);
    let angle = md.simple_type("Modelica.SIunits.Angle").unwrap();
    assert_eq!(angle.description.as_deref(), Some("Plane angle"));
    let TypeKind::Real(r) = &angle.kind else {
        panic!("Angle is a Real type")
    };
    assert_eq!(r.unit.as_deref(), Some("rad"));
    assert_eq!(r.display_unit.as_deref(), Some("deg"));
    // The fixture writes 2*pi to 16 digits, which is exactly the f64 TAU.
    assert_eq!(r.min, Some(-std::f64::consts::TAU));
    assert_eq!(r.max, Some(std::f64::consts::TAU));
    let TypeKind::Enumeration { items, quantity } =
        &md.simple_type("Modelica.Blocks.Types.Init").unwrap().kind
    else {
        panic!("Init is an enumeration")
    };
    assert_eq!(quantity, &None);
    assert_eq!(items.len(), 3);
    assert_eq!(items[0].name, "NoInit");
    assert_eq!(items[0].description.as_deref(), Some("No initialization"));
    assert_eq!(items[2].value, 3);
    let TypeKind::Integer(i) = &md.simple_type("Counter").unwrap().kind else {
        panic!()
    };
    assert_eq!((i.min, i.max), (Some(0), Some(1000)));

    assert_eq!(md.log_categories.len(), 2);
    assert_eq!(
        md.log_categories[1],
        LogCategory {
            name: "logStatusError".into(),
            description: None
        }
    );
    let de = md.default_experiment.as_ref().unwrap();
    // "1E-4" (capital exponent) and "1e-2" are both xs:double.
    assert_eq!(
        (de.start_time, de.stop_time, de.tolerance, de.step_size),
        (Some(0.0), Some(3.0), Some(1e-4), Some(1e-2))
    );
}

#[test]
fn vendor_description_variables() {
    let md = ModelDescription::from_xml(VENDOR).unwrap();
    // 14 ScalarVariables; the dymola:Alias element among them is skipped.
    assert_eq!(md.model_variables.len(), 14);
    vendor_reals(&md);
    vendor_other_types(&md);

    assert_eq!(
        md.outputs().map(|v| v.name.as_str()).collect::<Vec<_>>(),
        ["h", "v", "bounces", "ground.contact"]
    );
    assert_eq!(
        md.inputs().map(|v| v.name.as_str()).collect::<Vec<_>>(),
        ["tilt"]
    );
    assert_eq!(md.variable_index("tilt"), Some(9));
    assert_eq!(md.variable_at(9).unwrap().name, "tilt");
    assert_eq!(
        md.variable_by_vr("Boolean", 0).unwrap().name,
        "ground.contact"
    );
}

/// The Reals of the vendor fixture: defaults, declared types, units, derivatives.
fn vendor_reals(md: &ModelDescription) {
    let time = &md.model_variables[0];
    assert_eq!(
        (time.causality, time.variability, time.initial),
        (Causality::Independent, Variability::Continuous, None)
    );
    assert_eq!(time.description.as_deref(), Some("Simulation time"));

    let h = md.variable_by_name("h").unwrap();
    assert_eq!(h.value_reference, 1);
    assert_eq!(
        (h.causality, h.variability, h.initial),
        (
            Causality::Output,
            Variability::Continuous,
            Some(Initial::Exact)
        )
    );
    let VariableType::Real {
        attrs,
        declared_type,
        start,
        derivative,
        reinit,
    } = &h.var_type
    else {
        panic!()
    };
    assert_eq!(declared_type.as_deref(), Some("Modelica.SIunits.Position"));
    assert_eq!(
        (*start, attrs.min, attrs.max, attrs.nominal),
        (Some(1.0), Some(0.0), None, Some(1.0))
    );
    assert_eq!((*derivative, *reinit), (None, false));
    assert_eq!(md.unit_of(h), Some("m")); // inherited from the declared type
    assert_eq!(md.display_unit_of(h), Some("mm"));

    let der_h = md.variable_by_name("der(h)").unwrap();
    // variability absent: "continuous"; causality given.
    assert_eq!(
        (der_h.causality, der_h.variability),
        (Causality::Local, Variability::Continuous)
    );
    let VariableType::Real { derivative, .. } = &der_h.var_type else {
        panic!()
    };
    assert_eq!(*derivative, Some(2));

    let v = md.variable_by_name("v").unwrap();
    let VariableType::Real { attrs, reinit, .. } = &v.var_type else {
        panic!()
    };
    assert!(*reinit && attrs.unbounded && !attrs.relative_quantity);

    // causality absent: "local" (FMI 2.0 schema default).
    let der_v = md.variable_by_name("der(v)").unwrap();
    assert_eq!(der_v.causality, Causality::Local);

    let e = md.variable_by_name("e").unwrap();
    assert_eq!(
        (e.causality, e.variability, e.initial),
        (Causality::Parameter, Variability::Tunable, None)
    );
    assert_eq!(e.effective_initial(), Some(Initial::Exact));
    let VariableType::Real { attrs, start, .. } = &e.var_type else {
        panic!()
    };
    assert_eq!(
        (attrs.min, attrs.max, *start),
        (Some(0.5), Some(1.0), Some(0.7))
    );

    let v_min = md.variable_by_name("v_min").unwrap();
    assert_eq!(
        (v_min.causality, v_min.variability),
        (Causality::Local, Variability::Constant)
    );

    let tilt = md.variable_by_name("tilt").unwrap();
    let VariableType::Real { attrs, .. } = &tilt.var_type else {
        panic!()
    };
    assert_eq!(attrs.display_unit.as_deref(), Some("deg"));
    assert_eq!(attrs.unit, None);
    assert_eq!(md.unit_of(tilt), Some("rad"));
}

/// The Integer, Boolean, Enumeration and String variables of the vendor fixture.
fn vendor_other_types(md: &ModelDescription) {
    let bounces = md.variable_by_name("bounces").unwrap();
    assert_eq!(
        bounces.var_type,
        VariableType::Integer {
            attrs: IntegerAttributes::default(),
            declared_type: Some("Counter".into()),
            start: None
        }
    );
    let contact = md.variable_by_name("ground.contact").unwrap();
    assert_eq!(
        contact.can_handle_multiple_set_per_time_instant,
        Some(false)
    );
    assert_eq!(
        contact.var_type,
        VariableType::Boolean {
            declared_type: None,
            start: None
        }
    );

    let init = md.variable_by_name("initType").unwrap();
    assert_eq!(
        init.var_type,
        VariableType::Enumeration {
            declared_type: "Modelica.Blocks.Types.Init".into(),
            quantity: None,
            min: None,
            max: None,
            start: Some(3)
        }
    );
    let label = md.variable_by_name("label").unwrap();
    assert_eq!(
        label.var_type,
        VariableType::String {
            declared_type: None,
            start: Some("ball \"A\"".into())
        }
    );
}

#[test]
fn vendor_description_model_structure() {
    let ms = ModelDescription::from_xml(VENDOR).unwrap().model_structure;
    let idx = |l: &[Unknown]| l.iter().map(|u| u.index).collect::<Vec<_>>();
    assert_eq!(idx(&ms.outputs), [2, 4, 10, 11]);
    assert_eq!(idx(&ms.derivatives), [3, 5]);
    assert_eq!(idx(&ms.initial_unknowns), [3, 5, 10, 11]);
    // Absent, empty and given dependency lists are three different things.
    assert_eq!(ms.outputs[0].dependencies, None);
    assert_eq!(ms.outputs[2].dependencies, Some(vec![]));
    assert_eq!(ms.outputs[3].dependencies, Some(vec![2, 4]));
    assert_eq!(
        ms.outputs[3].dependencies_kind,
        Some(vec!["dependent".to_string(), "dependent".to_string()])
    );
    assert_eq!(
        ms.derivatives[0].dependencies_kind,
        Some(vec!["constant".to_string()])
    );
    assert_eq!(ms.initial_unknowns[1].dependencies, Some(vec![6]));
}

#[test]
fn dahlquist_reads() {
    let md = ModelDescription::from_xml(DAHLQUIST).unwrap();
    assert_eq!(md.model_name, "Dahlquist");
    assert!(!md.has_model_exchange);
    assert!(md.unit_definitions.is_empty() && md.type_definitions.is_empty());
    assert_eq!(md.model_variables.len(), 4);
    assert_eq!(md.variable_by_name("k").unwrap().real_start(), Some(1.0));
}

#[test]
fn mismatched_end_tag_reports_line_and_column() {
    // Line 10 of the fixture is "    </ScalarVarable>": the bad tag starts in column 5.
    let e = err(MISMATCHED);
    assert_eq!((e.line, e.column), (Some(10), Some(5)));
    assert!(
        e.message
            .starts_with("malformed XML at line 10, column 5: "),
        "message: {}",
        e.message
    );
    assert!(
        e.message.contains("ScalarVarable"),
        "message: {}",
        e.message
    );
}

#[test]
fn unclosed_element_reports_where_it_was_opened() {
    let xml =
        "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\">\n  <ModelVariables>\n";
    let e = err(xml);
    // End of input: line 3, column 1 (after the final newline).
    assert_eq!((e.line, e.column), (Some(3), Some(1)));
    assert_eq!(
        e.message,
        "malformed XML at line 3, column 1: unexpected end of document: \
         <ModelVariables> opened at line 2, column 3 is not closed"
    );
}

#[test]
fn broken_attribute_syntax_reports_the_tag() {
    // Missing closing quote: quick-xml reports the `<` of the unterminated tag.
    let xml = "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\">\n\n\
               \x20 <CoSimulation modelIdentifier=\"M/>\n</fmiModelDescription>\n";
    let e = err(xml);
    assert_eq!((e.line, e.column), (Some(3), Some(3)), "{}", e.message);
    assert!(
        e.message.starts_with("malformed XML at line 3, column 3: "),
        "{}",
        e.message
    );
}

#[test]
fn unknown_entity_is_malformed() {
    let xml =
        doc("<ScalarVariable name=\"a&nbsp;b\" valueReference=\"0\"><Real/></ScalarVariable>");
    let e = err(&xml);
    // The ScalarVariable tag is on line 5 of `doc`, column 1.
    assert_eq!((e.line, e.column), (Some(5), Some(1)), "{}", e.message);
    assert!(
        e.message.contains("attribute name of <ScalarVariable>"),
        "{}",
        e.message
    );
}

#[test]
fn content_after_root_and_empty_documents_are_rejected() {
    let e = err("<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\"/>\n<extra/>");
    assert_eq!(
        e.message,
        "malformed XML at line 2, column 1: element <extra> after the end of the root element"
    );
    let e = err("  \n");
    assert_eq!(
        e.message,
        "malformed XML at line 2, column 1: the document has no root element"
    );
    let e = err("<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\"/>trailing");
    assert!(
        e.message.contains("text outside the root element"),
        "{}",
        e.message
    );
}

#[test]
fn wrong_root_element() {
    let e = err("<?xml version=\"1.0\"?>\n<fmiSystemStructureDescription/>");
    assert_eq!(
        e.message,
        "root element at line 2, column 1: expected <fmiModelDescription>, found <fmiSystemStructureDescription>"
    );
}

#[test]
fn missing_value_reference_names_the_variable() {
    let e = err(&doc(
        "<ScalarVariable name=\"ball.h\"><Real/></ScalarVariable>",
    ));
    assert_eq!(
        e.message,
        "ScalarVariable \"ball.h\" at line 5, column 1: missing required attribute \"valueReference\""
    );
    assert_eq!((e.line, e.column), (Some(5), Some(1)));
}

#[test]
fn missing_variable_name_gives_the_index() {
    let e = err(&doc(
        "<ScalarVariable name=\"a\" valueReference=\"0\"><Real/></ScalarVariable>\n\
         <ScalarVariable valueReference=\"1\"><Real/></ScalarVariable>",
    ));
    assert_eq!(
        e.message,
        "ScalarVariable (index 2) at line 6, column 1: missing required attribute \"name\""
    );
}

#[test]
fn missing_root_and_co_simulation_attributes() {
    let e = err("<fmiModelDescription fmiVersion=\"2.0\" guid=\"g\"/>");
    assert_eq!(
        e.message,
        "fmiModelDescription at line 1, column 1: missing required attribute \"modelName\""
    );
    let e = err("<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\">\n  <CoSimulation/>\n</fmiModelDescription>");
    assert_eq!(
        e.message,
        "CoSimulation at line 2, column 3: missing required attribute \"modelIdentifier\""
    );
}

#[test]
fn missing_unknown_index_and_enumeration_declared_type() {
    let xml = "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\">\n\
               <ModelStructure><Outputs><Unknown dependencies=\"1\"/></Outputs></ModelStructure>\n\
               </fmiModelDescription>";
    assert_eq!(
        err(xml).message,
        "ModelStructure/Outputs/Unknown at line 2, column 26: missing required attribute \"index\""
    );
    let e = err(&doc("<ScalarVariable name=\"mode\" valueReference=\"0\" variability=\"discrete\">\n  <Enumeration start=\"1\"/></ScalarVariable>"));
    assert_eq!(
        e.message,
        "ScalarVariable \"mode\" at line 6, column 3: missing required attribute \"declaredType\" of <Enumeration>"
    );
}

#[test]
fn unparsable_values_name_variable_and_attribute() {
    let e = err(&doc(
        "<ScalarVariable name=\"x\" valueReference=\"0\">\n<Real start=\"abc\"/></ScalarVariable>",
    ));
    assert_eq!(
        e.message,
        "ScalarVariable \"x\" at line 6, column 1: attribute start=\"abc\" is not a valid number (xs:double)"
    );
    let e = err(&doc(
        "<ScalarVariable name=\"n\" valueReference=\"-1\"><Integer/></ScalarVariable>",
    ));
    assert_eq!(
        e.message,
        "ScalarVariable \"n\" at line 5, column 1: attribute valueReference=\"-1\" is not a valid unsigned integer (xs:unsignedInt)"
    );
    let e = err(&doc("<ScalarVariable name=\"n\" valueReference=\"1\" causality=\"state\"><Integer/></ScalarVariable>"));
    assert_eq!(
        e.message,
        "ScalarVariable \"n\" at line 5, column 1: attribute causality=\"state\" is not a valid causality"
    );
    let e = err(&doc(
        "<ScalarVariable name=\"b\" valueReference=\"1\"><Boolean start=\"yes\"/></ScalarVariable>",
    ));
    assert!(
        e.message
            .ends_with("attribute start=\"yes\" is not a valid boolean (true, false, 1 or 0)"),
        "{}",
        e.message
    );
    let e = err(&doc(
        "<ScalarVariable name=\"i\" valueReference=\"1\"><Integer max=\"2.5\"/></ScalarVariable>",
    ));
    assert!(
        e.message
            .ends_with("attribute max=\"2.5\" is not a valid integer (xs:int)"),
        "{}",
        e.message
    );
}

#[test]
fn variable_without_type_element() {
    let e = err(&doc(
        "<ScalarVariable name=\"x\" valueReference=\"0\"><Annotations/></ScalarVariable>",
    ));
    assert_eq!(
        e.message,
        "ScalarVariable \"x\" at line 5, column 1: no type element (Real, Integer, Boolean, String or Enumeration)"
    );
}

#[test]
fn xsd_number_and_boolean_spellings() {
    // xs:double allows surrounding whitespace, a leading '+', INF and NaN; xs:boolean 1/0.
    let md = ModelDescription::from_xml(&doc(
        "<ScalarVariable name=\"a\" valueReference=\"0\"><Real start=\" +1.5E3 \" max=\"INF\" min=\"-INF\" unbounded=\"1\"/></ScalarVariable>",
    ))
    .unwrap();
    let VariableType::Real { attrs, start, .. } = &md.model_variables[0].var_type else {
        panic!()
    };
    assert_eq!(*start, Some(1500.0));
    assert_eq!(
        (attrs.min, attrs.max),
        (Some(f64::NEG_INFINITY), Some(f64::INFINITY))
    );
    assert!(attrs.unbounded);
}

#[test]
fn positions_with_byte_order_mark_and_crlf() {
    // The ScalarVariable without valueReference starts line 4, column 1.
    let xml = "\u{FEFF}<?xml version=\"1.0\"?>\r\n\
               <fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\">\r\n\
               <ModelVariables>\r\n\
               <ScalarVariable name=\"x\"><Real/></ScalarVariable>\r\n\
               </ModelVariables></fmiModelDescription>";
    let e = err(xml);
    assert_eq!((e.line, e.column), (Some(4), Some(1)), "{}", e.message);
    // And a syntax error after the BOM: the unclosed tag on line 2.
    let e = err("\u{FEFF}<?xml version=\"1.0\"?>\r\n<fmiModelDescription fmiVersion=\"2.0");
    assert_eq!((e.line, e.column), (Some(2), Some(1)), "{}", e.message);
}

#[test]
fn other_fmi_versions_are_refused_up_front() {
    let e =
        err("<fmiModelDescription fmiVersion=\"3.0\" modelName=\"M\" instantiationToken=\"t\"/>");
    assert_eq!(
        e.message,
        "fmiModelDescription at line 1, column 1: fmiVersion=\"3.0\" is not supported: this reader reads FMI 2.0"
    );
    assert!(
        err("<fmiModelDescription fmiVersion=\"1.0\" modelName=\"M\" guid=\"g\"/>")
            .message
            .contains("fmiVersion=\"1.0\" is not supported")
    );
}

#[test]
fn duplicate_attribute_is_malformed() {
    let e = err(&doc(
        "<ScalarVariable name=\"a\" name=\"b\" valueReference=\"0\"><Real/></ScalarVariable>",
    ));
    assert_eq!((e.line, e.column), (Some(5), Some(1)), "{}", e.message);
    assert!(
        e.message
            .starts_with("malformed XML at line 5, column 1: in <ScalarVariable>: "),
        "{}",
        e.message
    );
}

#[test]
fn unknown_elements_and_annotations_in_every_container_are_skipped() {
    // The same description twice: plain, and with foreign elements, attributes,
    // annotations, comments, CDATA and text in every container FMI 2.0 defines.
    let plain = "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\">\
        <CoSimulation modelIdentifier=\"M\"/>\
        <UnitDefinitions><Unit name=\"m\"><BaseUnit m=\"1\"/><DisplayUnit name=\"mm\" factor=\"1000\"/></Unit></UnitDefinitions>\
        <TypeDefinitions><SimpleType name=\"E\"><Enumeration><Item name=\"a\" value=\"1\"/><Item name=\"b\" value=\"2\"/></Enumeration></SimpleType></TypeDefinitions>\
        <LogCategories><Category name=\"c\"/></LogCategories>\
        <DefaultExperiment stopTime=\"1\"/>\
        <ModelVariables><ScalarVariable name=\"y\" valueReference=\"0\" causality=\"output\"><Real unit=\"m\"/></ScalarVariable></ModelVariables>\
        <ModelStructure><Outputs><Unknown index=\"1\"/></Outputs><InitialUnknowns><Unknown index=\"1\"/></InitialUnknowns></ModelStructure>\
        </fmiModelDescription>";
    let noisy = "<fmiModelDescription x:a=\"1\" fmiVersion=\"2.0\" modelName=\"M\" guid=\"g\" xmlns:x=\"urn:x\">\
        <x:Before/><!-- comment -->\
        <CoSimulation modelIdentifier=\"M\" x:b=\"2\"><x:In/></CoSimulation>\
        <UnitDefinitions><x:U/><Unit name=\"m\" x:c=\"3\"><x:V/><BaseUnit m=\"1\" x:d=\"\"/><x:W>text</x:W><DisplayUnit name=\"mm\" factor=\"1000\"><x:X/></DisplayUnit></Unit></UnitDefinitions>\
        <TypeDefinitions><SimpleType name=\"E\"><Annotations/><Enumeration><Item name=\"a\" value=\"1\"/><x:Item name=\"z\" value=\"9\"/><Item name=\"b\" value=\"2\"/></Enumeration></SimpleType><x:SimpleType name=\"F\"/></TypeDefinitions>\
        <LogCategories><Category name=\"c\"><x:Y/></Category><x:Category name=\"d\"/></LogCategories>\
        <DefaultExperiment stopTime=\"1\" x:solver=\"dassl\"/>\
        <VendorAnnotations><Tool name=\"T\"><x:Anything deep=\"yes\"><![CDATA[<not xml>]]></x:Anything></Tool></VendorAnnotations>\
        <ModelVariables><x:Alias/><ScalarVariable name=\"y\" valueReference=\"0\" causality=\"output\" x:e=\"4\"><Annotations><Tool name=\"T\"/></Annotations><Real unit=\"m\" x:f=\"5\"><x:Z/></Real><x:After/></ScalarVariable></ModelVariables>\
        <ModelStructure><x:First/><Outputs><x:O/><Unknown index=\"1\" x:g=\"6\"/></Outputs><InitialUnknowns><Unknown index=\"1\"/><x:I/></InitialUnknowns><x:Last/></ModelStructure>\
        <x:AfterAll/>\
        </fmiModelDescription>";
    let plain = ModelDescription::from_xml(plain).unwrap();
    assert_eq!(ModelDescription::from_xml(noisy).unwrap(), plain);
    assert_eq!(crate::validate(&plain), vec![]);
}

#[test]
fn line_column_counts_characters_not_bytes() {
    // "ä" is two bytes in UTF-8 but one column.
    let text = "ab\nä<x";
    assert_eq!(line_column(text, text.find('<').unwrap()), (2, 2));
    assert_eq!(line_column(text, 0), (1, 1));
}
