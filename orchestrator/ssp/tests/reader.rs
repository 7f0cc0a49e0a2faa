//! Reading `.ssd` files: what is modelled, what is tolerated, and the messages (file, line,
//! column, element) for what is refused.

use ssp::{ConnectorKind, DataType, ParameterValue, SsdError, SystemStructure};

const NS: &str = r#"xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues""#;

fn parse(body: &str) -> Result<SystemStructure, SsdError> {
    SystemStructure::parse(&document(body), "dir/t.ssd")
}

/// The full text `parse` sees for `body`.
fn document(body: &str) -> String {
    format!(
        "<?xml version=\"1.0\"?>\n<ssd:SystemStructureDescription {NS}\n    version=\"1.0\" name=\"t\">\n{body}</ssd:SystemStructureDescription>\n"
    )
}

/// `line:column` (1-based) of the `nth` (0-based) occurrence of `needle` in the document,
/// counted here with `str::match_indices`, independently of the reader's byte offsets.
fn at(body: &str, needle: &str, nth: usize) -> String {
    let text = document(body);
    let offset = text
        .match_indices(needle)
        .nth(nth)
        .expect("needle in document")
        .0;
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = offset - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    format!("{line}:{column}")
}

/// The one-line message of a document that must be refused.
fn error(body: &str) -> String {
    let msg = parse(body)
        .expect_err("the document must be refused")
        .to_string();
    assert!(!msg.contains('\n'), "one line: {msg}");
    msg
}

const FULL: &str = r#"  <ssd:System name="sys" vendor:extra="ignored" xmlns:vendor="urn:vendor">
    <ssd:Elements>
      <ssd:Component name="m1" source="file:Membrane.fmu" implementation="CoSimulation">
        <ssd:Connectors>
          <ssd:Connector name="force" kind="output"><ssc:Real unit="N"/><ssd:ConnectorGeometry x="0" y="0.5"/></ssd:Connector>
          <ssd:Connector name="piston" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="set" kind="parameter"><ssc:Integer/></ssd:Connector>
          <ssd:Connector name="on" kind="input"><ssc:Boolean/></ssd:Connector>
          <ssd:Connector name="any" kind="calculatedParameter"/>
        </ssd:Connectors>
        <ssd:ElementGeometry x1="0" y1="0" x2="1" y2="1"/>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding prefix="p.">
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="set">
                <ssv:Parameters>
                  <ssv:Parameter name="r"><ssv:Real value="2.5e-2" unit="m"/></ssv:Parameter>
                  <ssv:Parameter name="n"><ssv:Integer value="-3"/></ssv:Parameter>
                  <ssv:Parameter name="b"><ssv:Boolean value="true"/></ssv:Parameter>
                  <ssv:Parameter name="s"><ssv:String value="side &amp; back"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
        <ssc:Annotations>
          <ssc:Annotation type="com.example.layout"><vendor:Layout colour="red"/></ssc:Annotation>
        </ssc:Annotations>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="m1" startConnector="force" endElement="m1" endConnector="piston"
          suppressUnitConversion="false"/>
    </ssd:Connections>
    <ssd:SystemGeometry x1="0" y1="0" x2="1" y2="1"/>
  </ssd:System>
  <ssd:Units><ssc:Unit name="N"><ssc:BaseUnit kg="1" m="1" s="-2"/></ssc:Unit></ssd:Units>
  <ssd:DefaultExperiment startTime="0" stopTime="4.5"><ssc:Annotations/></ssd:DefaultExperiment>
  <ssc:Annotations><ssc:Annotation type="x"/></ssc:Annotations>
"#;

#[test]
fn reads_components_connectors_bindings_and_tolerates_the_rest() {
    let sys = parse(FULL).unwrap();
    assert_eq!(
        (
            sys.name.as_str(),
            sys.description_name.as_str(),
            sys.version.as_str()
        ),
        ("sys", "t", "1.0")
    );
    let m1 = &sys.components[0];
    assert_eq!(m1.name, "m1");
    assert_eq!(sys.fmu_path(m1), std::path::Path::new("dir/Membrane.fmu"));
    let kinds: Vec<(&str, ConnectorKind, Option<DataType>)> = m1
        .connectors
        .iter()
        .map(|c| (c.name.as_str(), c.kind, c.data_type.clone()))
        .collect();
    assert_eq!(
        kinds,
        [
            (
                "force",
                ConnectorKind::Output,
                Some(DataType::Real {
                    unit: Some("N".into())
                })
            ),
            (
                "piston",
                ConnectorKind::Input,
                Some(DataType::Real { unit: None })
            ),
            ("set", ConnectorKind::Parameter, Some(DataType::Integer)),
            ("on", ConnectorKind::Input, Some(DataType::Boolean)),
            ("any", ConnectorKind::CalculatedParameter, None),
        ]
    );
    // Binding prefix applied; values typed; entity unescaped.
    assert_eq!(
        m1.parameter("p.r"),
        Some(&ParameterValue::Real {
            value: 0.025,
            unit: Some("m".into())
        })
    );
    assert_eq!(m1.parameter("p.n"), Some(&ParameterValue::Integer(-3)));
    assert_eq!(m1.parameter("p.b"), Some(&ParameterValue::Boolean(true)));
    assert_eq!(
        m1.parameter("p.s"),
        Some(&ParameterValue::String("side & back".into()))
    );
    let c = &sys.connections[0];
    assert_eq!(
        (c.start(), c.end()),
        ("m1.force".to_string(), "m1.piston".to_string())
    );
    assert_eq!(c.line.to_string() + ":7", at(FULL, "<ssd:Connection ", 0));
    let de = sys.default_experiment.unwrap();
    assert_eq!((de.start_time, de.stop_time), (Some(0.0), Some(4.5)));
}

#[test]
fn other_prefixes_for_the_same_namespaces_are_fine() {
    let text = r#"<a:SystemStructureDescription xmlns:a="http://ssp-standard.org/SSP1/SystemStructureDescription"
        xmlns:b="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0" name="t">
      <a:System name="s"><a:Elements><a:Component name="c" source="C.fmu">
        <a:Connectors><a:Connector name="y" kind="output"><b:Real unit="m"/></a:Connector></a:Connectors>
      </a:Component></a:Elements></a:System>
    </a:SystemStructureDescription>"#;
    let sys = SystemStructure::parse(text, "t.ssd").unwrap();
    assert_eq!(
        sys.components[0].connectors[0].data_type,
        Some(DataType::Real {
            unit: Some("m".into())
        })
    );
}

#[test]
fn wrong_root_namespace_is_refused() {
    let text = "<ssd:SystemStructureDescription xmlns:ssd=\"http://ssp-standard.org/SSP2/SystemStructureDescription\" version=\"2.0\" name=\"t\"/>";
    let msg = SystemStructure::parse(text, "t.ssd")
        .unwrap_err()
        .to_string();
    assert_eq!(
        msg,
        "t.ssd:1:1: <ssd:SystemStructureDescription>: namespace is http://ssp-standard.org/SSP2/SystemStructureDescription; SSP 1.0 requires http://ssp-standard.org/SSP1/SystemStructureDescription"
    );
}

#[test]
fn connector_type_in_the_wrong_namespace_is_refused() {
    let body = "  <ssd:System name=\"s\"><ssd:Elements><ssd:Component name=\"c\" source=\"C.fmu\">\n    <ssd:Connectors><ssd:Connector name=\"y\" kind=\"output\"><ssd:Real/></ssd:Connector></ssd:Connectors>\n  </ssd:Component></ssd:Elements></ssd:System>\n";
    assert_eq!(
        error(body),
        format!("dir/t.ssd:{}: <ssd:Real>: namespace is http://ssp-standard.org/SSP1/SystemStructureDescription; SSP 1.0 requires http://ssp-standard.org/SSP1/SystemStructureCommon", at(body, "<ssd:Real", 0))
    );
}

#[test]
fn missing_attribute_names_line_column_and_element() {
    let body = "  <ssd:System name=\"s\">\n    <ssd:Connections>\n      <ssd:Connection startElement=\"a\" startConnector=\"y\" endElement=\"b\"/>\n    </ssd:Connections>\n  </ssd:System>\n";
    assert_eq!(
        error(body),
        format!(
            "dir/t.ssd:{}: <ssd:Connection>: missing attribute `endConnector`",
            at(body, "<ssd:Connection ", 0)
        )
    );
}

#[test]
fn unknown_connector_kind_is_refused() {
    let body = "  <ssd:System name=\"s\"><ssd:Elements><ssd:Component name=\"c\" source=\"C.fmu\"><ssd:Connectors>\n    <ssd:Connector name=\"y\" kind=\"out\"/>\n  </ssd:Connectors></ssd:Component></ssd:Elements></ssd:System>\n";
    assert_eq!(
        error(body),
        format!("dir/t.ssd:{}: <ssd:Connector>: kind `out` is not one of input, output, inout, parameter, calculatedParameter", at(body, "<ssd:Connector ", 0))
    );
}

#[test]
fn malformed_xml_names_the_position() {
    let body = "  <ssd:System name=\"s\">\n    <ssd:Elements>\n  </ssd:System>\n";
    let msg = error(body);
    // quick-xml reports the mismatched end tag.
    let expected = format!("dir/t.ssd:{}: malformed XML:", at(body, "</ssd:System>", 0));
    assert!(msg.starts_with(&expected), "{msg}");
    assert!(msg.contains("malformed XML"), "{msg}");
}

#[test]
fn bad_parameter_value_is_refused() {
    let body = r#"  <ssd:System name="s"><ssd:Elements><ssd:Component name="c" source="C.fmu">
    <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" name="p"><ssv:Parameters>
      <ssv:Parameter name="k"><ssv:Real value="fast"/></ssv:Parameter>
    </ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
  </ssd:Component></ssd:Elements></ssd:System>
"#;
    assert_eq!(
        error(body),
        format!(
            "dir/t.ssd:{}: <ssv:Real>: parameter `k`: `fast` is not a number",
            at(body, "<ssv:Real", 0)
        )
    );
}

#[test]
fn external_parameter_files_are_read_and_named_in_messages() {
    // SSP 1.0 section 5.3.5: ssd:ParameterBinding source="p.ssv", relative to the .ssd.
    let body = "  <ssd:System name=\"s\"><ssd:Elements><ssd:Component name=\"c\" source=\"C.fmu\">\n    <ssd:ParameterBindings><ssd:ParameterBinding source=\"p.ssv\" prefix=\"sub.\"/></ssd:ParameterBindings>\n  </ssd:Component></ssd:Elements></ssd:System>\n";
    // Without the file: the binding is named where it is.
    let e = error(body);
    assert!(
        e.starts_with(&format!(
            "dir/t.ssd:{}: <ssd:ParameterBinding>: cannot read the parameter set `p.ssv`: ",
            at(body, "<ssd:ParameterBinding ", 0)
        )),
        "{e}"
    );
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("t.ssd"), document(body)).unwrap();
    let ssv = |params: &str| {
        format!(
            "<?xml version=\"1.0\"?>\n<ssv:ParameterSet xmlns:ssv=\"http://ssp-standard.org/SSP1/SystemStructureParameterValues\" version=\"1.0\" name=\"p\">\n  <ssv:Parameters>\n{params}  </ssv:Parameters>\n</ssv:ParameterSet>\n"
        )
    };
    std::fs::write(
        d.path().join("p.ssv"),
        ssv("    <ssv:Parameter name=\"k\"><ssv:Real value=\"2.5\" unit=\"m\"/></ssv:Parameter>\n    <ssv:Parameter name=\"on\"><ssv:Boolean value=\"true\"/></ssv:Parameter>\n"),
    )
    .unwrap();
    let s = SystemStructure::load(d.path().join("t.ssd")).unwrap();
    let c = &s.components[0];
    assert_eq!(c.parameters.len(), 2);
    assert_eq!(c.parameters[0].name, "sub.k");
    assert_eq!(
        c.parameters[0].value,
        ParameterValue::Real {
            value: 2.5,
            unit: Some("m".into())
        }
    );
    assert_eq!(c.parameter("sub.on"), Some(&ParameterValue::Boolean(true)));
    // Its line in the .ssv, and the file.
    assert_eq!(c.parameters[1].line, 5);
    assert_eq!(
        c.parameters[1].file.as_deref(),
        Some(d.path().join("p.ssv").as_path())
    );
    // A bad value in it is named by the .ssv's line.
    std::fs::write(
        d.path().join("p.ssv"),
        ssv("    <ssv:Parameter name=\"k\"><ssv:Real value=\"fast\"/></ssv:Parameter>\n"),
    )
    .unwrap();
    let e = SystemStructure::load(d.path().join("t.ssd"))
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with(&format!("{}:4:", d.path().join("p.ssv").display()))
            && e.contains("parameter `sub.k`: `fast` is not a number"),
        "{e}"
    );
    // Not a parameter set.
    std::fs::write(d.path().join("p.ssv"), "<x/>").unwrap();
    let e = SystemStructure::load(d.path().join("t.ssd"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("root element must be ssv:ParameterSet"), "{e}");
}

#[test]
fn nested_systems_are_refused() {
    let body = "  <ssd:System name=\"s\"><ssd:Elements>\n    <ssd:System name=\"inner\"/>\n  </ssd:Elements></ssd:System>\n";
    assert_eq!(
        error(body),
        format!(
            "dir/t.ssd:{}: <ssd:System>: nested systems are not supported; flatten the system",
            at(body, "<ssd:System name=\"inner\"", 0)
        )
    );
}

#[test]
fn duplicate_component_names_are_refused() {
    let body = "  <ssd:System name=\"s\"><ssd:Elements>\n    <ssd:Component name=\"c\" source=\"A.fmu\"/>\n    <ssd:Component name=\"c\" source=\"B.fmu\"/>\n  </ssd:Elements></ssd:System>\n";
    assert_eq!(
        error(body),
        format!(
            "dir/t.ssd:{}: <ssd:Component>: a second component called `c`",
            at(body, "<ssd:Component", 1)
        )
    );
}

#[test]
fn missing_file_names_the_file() {
    let msg = SystemStructure::load("/nonexistent/x.ssd")
        .unwrap_err()
        .to_string();
    assert!(
        msg.starts_with("/nonexistent/x.ssd: cannot read the system structure:"),
        "{msg}"
    );
}
