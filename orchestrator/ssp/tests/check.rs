//! `system::check` against model descriptions built in code: each kind of problem gives one
//! line naming both ends (or the component and path), and all problems come at once.

use std::collections::HashMap;
use std::path::Path;

use modeldesc::{
    Causality, ModelDescription, RealAttributes, ScalarVariable, Variability, VariableType,
};
use ssp::{self as system, SystemStructure};

const HEAD: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="t"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
  <ssd:System name="t">
    <ssd:Elements>
      <ssd:Component name="couch" source="Couch.fmu"/>
      <ssd:Component name="anatomy" source="Anatomy.fmu"/>
"#;

fn real(name: &str, causality: Causality, unit: Option<&str>) -> ScalarVariable {
    let mut v = ScalarVariable::new(
        name,
        0,
        VariableType::Real {
            attrs: RealAttributes {
                unit: unit.map(str::to_string),
                ..Default::default()
            },
            declared_type: None,
            start: None,
            derivative: None,
            reinit: false,
        },
    );
    v.causality = causality;
    if matches!(causality, Causality::Parameter) {
        v.variability = Variability::Fixed;
    }
    v
}

fn boolean(name: &str, causality: Causality) -> ScalarVariable {
    let mut v = ScalarVariable::new(
        name,
        0,
        VariableType::Boolean {
            declared_type: None,
            start: None,
        },
    );
    v.causality = causality;
    v.variability = Variability::Discrete;
    v
}

fn md(vars: Vec<ScalarVariable>) -> ModelDescription {
    ModelDescription {
        fmi_version: "2.0".into(),
        model_variables: vars,
        ..Default::default()
    }
}

/// couch: achieved_rx (output, rad), saturated (output, Boolean), command_rx (input, rad),
/// travel (parameter, m). anatomy: couch_rx (input, m), couch_ry (input, rad),
/// flag (input, Boolean), neck_length (parameter, m), q_1 (output, rad).
fn fmus() -> HashMap<String, ModelDescription> {
    HashMap::from([
        (
            "couch".to_string(),
            md(vec![
                real("achieved_rx", Causality::Output, Some("rad")),
                boolean("saturated", Causality::Output),
                real("command_rx", Causality::Input, Some("rad")),
                real("travel", Causality::Parameter, Some("m")),
            ]),
        ),
        (
            "anatomy".to_string(),
            md(vec![
                real("couch_rx", Causality::Input, Some("m")),
                real("couch_ry", Causality::Input, Some("rad")),
                boolean("flag", Causality::Input),
                real("neck_length", Causality::Parameter, Some("m")),
                real("q_1", Causality::Output, Some("rad")),
            ]),
        ),
    ])
}

/// A system with the two components above plus `extra` elements and these connections,
/// in a temporary folder that holds Couch.fmu and Anatomy.fmu.
fn system(extra_elements: &str, connections: &str) -> (tempfile::TempDir, SystemStructure) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("Couch.fmu"), b"").unwrap();
    std::fs::write(dir.path().join("Anatomy.fmu"), b"").unwrap();
    let text = format!(
        "{HEAD}{extra_elements}    </ssd:Elements>\n    <ssd:Connections>\n{connections}    </ssd:Connections>\n  </ssd:System>\n</ssd:SystemStructureDescription>\n"
    );
    let sys = SystemStructure::parse(&text, dir.path().join("t.ssd")).unwrap();
    (dir, sys)
}

fn link(start: &str, end: &str) -> String {
    let (se, sc) = start.split_once('.').unwrap();
    let (ee, ec) = end.split_once('.').unwrap();
    format!(
        "      <ssd:Connection startElement=\"{se}\" startConnector=\"{sc}\" endElement=\"{ee}\" endConnector=\"{ec}\"/>\n"
    )
}

/// The messages of a system that must fail the check.
fn errors(sys: &SystemStructure) -> Vec<String> {
    let errors = system::check(sys, &fmus()).expect_err("the check must fail");
    let lines: Vec<String> = errors.iter().map(ToString::to_string).collect();
    for l in &lines {
        assert!(!l.contains('\n'), "one line: {l}");
    }
    lines
}

#[test]
fn matching_connections_pass() {
    let (_d, sys) = system(
        "",
        &(link("couch.achieved_rx", "anatomy.couch_ry") + &link("couch.saturated", "anatomy.flag")),
    );
    assert_eq!(system::check(&sys, &fmus()), Ok(()));
}

#[test]
fn a_parameter_may_feed_a_parameter() {
    let (_d, sys) = system("", &link("couch.travel", "anatomy.neck_length"));
    assert_eq!(system::check(&sys, &fmus()), Ok(()));
}

#[test]
fn unit_mismatch_names_both_ends() {
    let (_d, sys) = system("", &link("couch.achieved_rx", "anatomy.couch_rx"));
    assert_eq!(errors(&sys), ["couch.achieved_rx (output, Real, rad) -> anatomy.couch_rx (input, Real, m): unit mismatch"]);
}

#[test]
fn connection_to_a_variable_that_does_not_exist() {
    let (_d, sys) = system("", &link("couch.achieved_rx", "anatomy.couch_rq"));
    assert_eq!(
        errors(&sys),
        ["couch.achieved_rx (output, Real, rad) -> anatomy.couch_rq (?): the FMU of `anatomy` has no variable `couch_rq`"]
    );
}

#[test]
fn connection_to_a_component_that_does_not_exist() {
    let (_d, sys) = system("", &link("couch.achieved_rx", "antomy.couch_ry"));
    assert_eq!(
        errors(&sys),
        ["couch.achieved_rx (output, Real, rad) -> antomy.couch_ry (?): the system has no component `antomy`"]
    );
}

#[test]
fn type_mismatch() {
    let (_d, sys) = system("", &link("couch.saturated", "anatomy.couch_ry"));
    assert_eq!(errors(&sys), ["couch.saturated (output, Boolean) -> anatomy.couch_ry (input, Real, rad): type mismatch"]);
}

#[test]
fn start_must_be_an_output_and_end_an_input() {
    let (_d, sys) = system("", &link("anatomy.couch_ry", "couch.achieved_rx"));
    assert_eq!(
        errors(&sys),
        [
            "anatomy.couch_ry (input, Real, rad) -> couch.achieved_rx (output, Real, rad): start must be an output, parameter or calculatedParameter",
            "anatomy.couch_ry (input, Real, rad) -> couch.achieved_rx (output, Real, rad): end must be an input or parameter",
        ]
    );
}

#[test]
fn an_input_fed_twice() {
    let (_d, sys) = system(
        "",
        &(link("couch.achieved_rx", "anatomy.couch_ry") + &link("anatomy.q_1", "anatomy.couch_ry")),
    );
    assert_eq!(
        errors(&sys),
        ["input anatomy.couch_ry is fed by 2 connections: from couch.achieved_rx, anatomy.q_1"]
    );
}

#[test]
fn missing_fmu_file_names_component_and_path() {
    let (dir, sys) = system(
        "      <ssd:Component name=\"xray\" source=\"fmus/XRay.fmu\"/>\n",
        "",
    );
    // Resolved against the .ssd's folder.
    let path = dir.path().join("fmus/XRay.fmu");
    assert_eq!(
        errors(&sys),
        [format!(
            "component `xray`: missing FMU file {}",
            path.display()
        )]
    );
}

#[test]
fn an_fmu_without_model_description_is_reported() {
    let (dir, sys) = system(
        "      <ssd:Component name=\"xray\" source=\"XRay.fmu\"/>\n",
        "",
    );
    std::fs::write(dir.path().join("XRay.fmu"), b"").unwrap();
    assert_eq!(
        errors(&sys),
        ["component `xray`: no model description was loaded for it"]
    );
}

const BINDINGS: &str = r#"      <ssd:Component name="patient" source="Anatomy.fmu">
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="p">
                <ssv:Parameters>
                  <ssv:Parameter name="neck_length"><ssv:Real value="0.2134" unit="m"/></ssv:Parameter>
                  <ssv:Parameter name="neck_lenght"><ssv:Real value="0.2134"/></ssv:Parameter>
                  <ssv:Parameter name="couch_rx"><ssv:Real value="0"/></ssv:Parameter>
                  <ssv:Parameter name="q_1"><ssv:Real value="0"/></ssv:Parameter>
                  <ssv:Parameter name="neck_length"><ssv:Boolean value="true"/></ssv:Parameter>
                  <ssv:Parameter name="neck_length"><ssv:Real value="194" unit="mm"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>
"#;

#[test]
fn parameter_bindings_must_name_parameters_of_the_right_type_and_unit() {
    let (_d, sys) = system(BINDINGS, "");
    let mut fmus = fmus();
    fmus.insert("patient".into(), fmus["anatomy"].clone());
    let lines: Vec<String> = system::check(&sys, &fmus)
        .unwrap_err()
        .iter()
        .map(ToString::to_string)
        .collect();
    // The first binding (0.2134 m, the Eq. 7-40 length x 1.1) is valid and not listed; so is
    // the binding of the input couch_rx (its value before initialisation, FMI 2.0 4.2.4).
    assert_eq!(
        lines,
        [
            "component `patient`: parameter binding `neck_lenght` = 0.2134: the FMU has no such variable",
            "component `patient`: parameter binding `q_1` = 0: the variable is neither a parameter nor an input (causality output)",
            "component `patient`: parameter binding `neck_length` = true: a Boolean value for a Real variable",
            "component `patient`: parameter binding `neck_length` = 194 mm: value in mm, variable in m",
        ]
    );
}

#[test]
fn all_problems_are_listed_at_once() {
    let conns = link("couch.achieved_rx", "anatomy.couch_rx")
        + &link("couch.saturated", "anatomy.couch_ry")
        + &link("couch.achieved_rx", "anatomy.nope")
        + &link("couch.achieved_rx", "anatomy.couch_ry");
    let (_d, sys) = system(
        "      <ssd:Component name=\"xray\" source=\"XRay.fmu\"/>\n",
        &conns,
    );
    let lines = errors(&sys);
    // missing XRay.fmu, unit, type, unknown variable, and couch_ry fed twice.
    assert_eq!(lines.len(), 5, "{lines:#?}");
    assert!(lines[0].starts_with("component `xray`: missing FMU file"));
    assert!(lines[4].starts_with("input anatomy.couch_ry is fed by 2 connections"));
}

#[test]
fn declared_connectors_must_agree_with_the_fmu() {
    let comp = r#"      <ssd:Component name="c2" source="Couch.fmu">
        <ssd:Connectors>
          <ssd:Connector name="achieved_rx" kind="output"><ssc:Real unit="deg"/></ssd:Connector>
          <ssd:Connector name="gone" kind="output"><ssc:Real unit="rad"/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
"#;
    let (_d, sys) = system(comp, &link("c2.saturated", "anatomy.flag"));
    let mut fmus = fmus();
    fmus.insert("c2".into(), fmus["couch"].clone());
    let lines: Vec<String> = system::check(&sys, &fmus)
        .unwrap_err()
        .iter()
        .map(ToString::to_string)
        .collect();
    assert_eq!(
        lines,
        [
            "component `c2`: connector `achieved_rx` is declared (output, Real, deg) but the FMU has it as (output, Real, rad)",
            "component `c2`: connector `gone` is declared but the FMU has no such variable",
            "c2.saturated (output, Boolean) -> anatomy.flag (input, Boolean): `saturated` is not declared in the ssd:Connectors of `c2`",
        ]
    );
}

#[test]
fn sources_resolve_against_the_ssd_folder() {
    let (dir, sys) = system("", "");
    assert_eq!(sys.base_dir, dir.path());
    assert_eq!(
        sys.fmu_path(sys.component("couch").unwrap()),
        dir.path().join("Couch.fmu")
    );
    assert_eq!(Path::new(&sys.file).file_name().unwrap(), "t.ssd");
}
