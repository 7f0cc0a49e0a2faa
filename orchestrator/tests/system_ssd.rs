//! The shipped default system, `scenarios/system.ssd` (thesis Fig. 7-1): its structure, and
//! that it passes `check` against model descriptions that have exactly its connectors.

use std::collections::{HashMap, HashSet};
use std::path::PathBuf;

use modeldesc::{
    Causality, IntegerAttributes, ModelDescription, RealAttributes, ScalarVariable, Variability,
    VariableType,
};
use ssp::{self, ConnectionError, ConnectorKind, DataType, ParameterValue, SystemStructure};

fn ssd_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios/system.ssd")
}

fn default_system() -> SystemStructure {
    SystemStructure::load(ssd_path()).unwrap()
}

#[test]
fn twelve_components_with_their_fmus() {
    let sys = default_system();
    assert_eq!(sys.name, "cradle");
    let names: Vec<&str> = sys.components.iter().map(|c| c.name.as_str()).collect();
    let mut expected = vec!["couch", "xray", "anatomy", "controller"];
    let membranes: Vec<String> = (1..=8).map(|i| format!("membrane_{i}")).collect();
    expected.extend(membranes.iter().map(String::as_str));
    assert_eq!(names, expected);
    assert_eq!(sys.components.len(), 12);
    let couch = sys.component("couch").unwrap();
    assert_eq!(couch.source, "../target/fmus/Couch.fmu");
    assert_eq!(
        sys.fmu_path(couch),
        ssd_path()
            .parent()
            .unwrap()
            .join("../target/fmus/Couch.fmu")
    );
    for m in &membranes {
        assert_eq!(
            sys.component(m).unwrap().source,
            "../target/fmus/Membrane.fmu"
        );
    }
    let de = sys.default_experiment.unwrap();
    assert_eq!((de.start_time, de.stop_time), (Some(0.0), Some(5.0)));
}

#[test]
fn membranes_bind_side_and_back_sets() {
    // Sec. 7-3-2: S_N = [I6 0] selects the six side actuators; the last two are the back ones.
    let sys = default_system();
    for i in 1..=8 {
        let m = sys.component(&format!("membrane_{i}")).unwrap();
        let expected = if i <= 6 { 1 } else { 2 };
        assert_eq!(
            m.parameter("set"),
            Some(&ParameterValue::Integer(expected)),
            "membrane_{i}"
        );
    }
}

#[test]
fn every_connection_joins_declared_connectors_of_matching_kind_type_and_unit() {
    let sys = default_system();
    // Fig. 7-1 wiring: 6 + 6 + 6 couch poses, 8 pistons, 8 compressions, 8 x 6 membrane
    // outputs into the anatomy (force, stiffness, free deflection, sphere curvature, the
    // evaluated compression and the stuck patch's tangential stiffness), 4 x 6 true ROI poses,
    // 4 x 6 + 4 measurements, 8 forces.
    assert_eq!(sys.connections.len(), 6 + 6 + 6 + 8 + 8 + 48 + 24 + 28 + 8);
    for c in &sys.connections {
        let start = sys
            .component(c.start_element.as_deref().unwrap())
            .expect("start component");
        let end = sys
            .component(c.end_element.as_deref().unwrap())
            .expect("end component");
        let s = start
            .connector(&c.start_connector)
            .unwrap_or_else(|| panic!("{} not declared", c.start()));
        let e = end
            .connector(&c.end_connector)
            .unwrap_or_else(|| panic!("{} not declared", c.end()));
        assert_eq!(s.kind, ConnectorKind::Output, "{}", c.start());
        assert_eq!(e.kind, ConnectorKind::Input, "{}", c.end());
        assert_eq!(s.data_type, e.data_type, "{} -> {}", c.start(), c.end());
    }
}

#[test]
fn every_input_but_two_bound_ones_is_fed_exactly_once() {
    let sys = default_system();
    let mut fed: HashMap<String, usize> = HashMap::new();
    for c in &sys.connections {
        *fed.entry(c.end()).or_default() += 1;
    }
    let mut unfed = HashSet::new();
    for comp in &sys.components {
        for conn in comp
            .connectors
            .iter()
            .filter(|c| c.kind == ConnectorKind::Input)
        {
            match fed.get(&format!("{}.{}", comp.name, conn.name)) {
                None => {
                    unfed.insert(format!("{}.{}", comp.name, conn.name));
                }
                Some(n) => assert_eq!(*n, 1, "{}.{}", comp.name, conn.name),
            }
        }
    }
    // The kill switch (not pressed) and the X-ray's `measure` (image every iteration) are
    // bound in the .ssd, not fed by another FMU: an input neither fed nor bound is an error.
    assert_eq!(
        unfed,
        HashSet::from([
            "controller.kill_switch".to_string(),
            "xray.measure".to_string()
        ])
    );
    for input in &unfed {
        let (c, v) = input.split_once('.').unwrap();
        assert!(
            sys.component(c).unwrap().parameter(v).is_some(),
            "{input} is bound in the .ssd"
        );
    }
}

/// A model description whose variables are exactly the component's declared connectors.
fn description_from_connectors(comp: &ssp::Component) -> ModelDescription {
    let mut md = ModelDescription {
        fmi_version: "2.0".into(),
        model_name: comp.name.clone(),
        ..Default::default()
    };
    for (vr, c) in comp.connectors.iter().enumerate() {
        let var_type = match &c.data_type {
            Some(DataType::Real { unit }) => VariableType::Real {
                attrs: RealAttributes {
                    unit: unit.clone(),
                    ..Default::default()
                },
                declared_type: None,
                start: None,
                derivative: None,
                reinit: false,
            },
            Some(DataType::Integer) => VariableType::Integer {
                attrs: IntegerAttributes::default(),
                declared_type: None,
                start: None,
            },
            Some(DataType::Boolean) => VariableType::Boolean {
                declared_type: None,
                start: None,
            },
            other => panic!("{}: unexpected connector type {other:?}", c.name),
        };
        let mut v = ScalarVariable::new(c.name.clone(), vr as u32, var_type);
        v.causality = c.kind.causality().unwrap();
        if v.causality == Causality::Parameter {
            v.variability = Variability::Fixed;
        }
        md.model_variables.push(v);
    }
    md
}

/// The shipped .ssd copied to `<tmp>/scenarios/system.ssd`, with empty FMU files at the
/// sources it names (`<tmp>/target/fmus/*.fmu`).
fn system_in_tempdir() -> (tempfile::TempDir, SystemStructure) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("scenarios")).unwrap();
    std::fs::create_dir_all(dir.path().join("target/fmus")).unwrap();
    let ssd = dir.path().join("scenarios/system.ssd");
    std::fs::copy(ssd_path(), &ssd).unwrap();
    let sys = SystemStructure::load(&ssd).unwrap();
    for c in &sys.components {
        std::fs::write(sys.fmu_path(c), b"").unwrap();
    }
    (dir, sys)
}

#[test]
fn default_system_passes_the_check() {
    let (_dir, sys) = system_in_tempdir();
    let fmus: HashMap<String, ModelDescription> = sys
        .components
        .iter()
        .map(|c| (c.name.clone(), description_from_connectors(c)))
        .collect();
    assert_eq!(ssp::check(&sys, &fmus), Ok(()));
}

#[test]
fn a_vendor_couch_in_other_units_is_reported_on_every_connection() {
    let (dir, mut sys) = system_in_tempdir();
    // The vendor's couch reports its achieved rx in degrees.
    std::fs::write(dir.path().join("VendorCouch.fmu"), b"").unwrap();
    assert_eq!(
        sys.replace_source("couch", "../VendorCouch.fmu").as_deref(),
        Some("../target/fmus/Couch.fmu")
    );
    let mut fmus: HashMap<String, ModelDescription> = sys
        .components
        .iter()
        .map(|c| (c.name.clone(), description_from_connectors(c)))
        .collect();
    let couch = fmus.get_mut("couch").unwrap();
    let rx = couch
        .model_variables
        .iter_mut()
        .find(|v| v.name == "achieved_rx")
        .unwrap();
    if let VariableType::Real { attrs, .. } = &mut rx.var_type {
        attrs.unit = Some("deg".into());
    }
    let errors = ssp::check(&sys, &fmus).unwrap_err();
    let lines: Vec<String> = errors.iter().map(ToString::to_string).collect();
    assert_eq!(
        lines,
        vec![
            "component `couch`: connector `achieved_rx` is declared (output, Real, rad) but the FMU has it as (output, Real, deg)",
            "couch.achieved_rx (output, Real, deg) -> anatomy.couch_rx (input, Real, rad): unit mismatch",
            "couch.achieved_rx (output, Real, deg) -> controller.couch_rx (input, Real, rad): unit mismatch",
        ]
    );
    assert!(errors
        .iter()
        .all(|e| !matches!(e, ConnectionError::MissingFmu { .. })));
}
