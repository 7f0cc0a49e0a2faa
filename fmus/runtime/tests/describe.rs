//! The generated modelDescription: valid by `modeldesc::validate`, round-trips through the
//! XML reader, and says what the declaration of the `Lag` test model says.
mod model;

use fmu_runtime::{check, describe, guid, model_description_xml, Model, ModelError, ModelInfo};
use model::{Lag, LagVars};
use modeldesc::{Causality, Initial, ModelDescription, Variability, VariableType};

#[test]
fn declaration_has_no_mistakes() {
    assert_eq!(check::<LagVars>(), Vec::<String>::new());
}

#[test]
fn description_is_valid_and_round_trips() {
    let md = describe::<Lag>();
    let v = modeldesc::validate(&md);
    assert!(v.is_empty(), "violations: {v:#?}");
    let xml = model_description_xml::<Lag>();
    let back = ModelDescription::from_xml(&xml).expect("our own XML parses");
    assert_eq!(back, md);
}

#[test]
fn header_and_capabilities() {
    let md = describe::<Lag>();
    assert_eq!(md.fmi_version, "2.0");
    assert_eq!(md.model_name, "Lag");
    assert_eq!(md.variable_naming_convention.as_deref(), Some("flat"));
    assert!(md
        .generation_tool
        .as_deref()
        .unwrap()
        .starts_with("cradle fmu-runtime "));
    let cs = md.co_simulation.unwrap();
    assert_eq!(cs.model_identifier, "lag");
    assert!(cs.can_handle_variable_communication_step_size);
    assert!(cs.can_get_and_set_fmu_state && cs.can_serialize_fmu_state);
    assert!(cs.can_not_use_memory_management_functions);
    assert!(!cs.can_be_instantiated_only_once_per_process);
    assert!(!cs.provides_directional_derivative);
    let de = md.default_experiment.unwrap();
    assert_eq!((de.step_size, de.stop_time), (Some(0.1), Some(2.0)));
    let cats: Vec<_> = md.log_categories.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(
        cats,
        [
            "logEvents",
            "logStatusWarning",
            "logStatusDiscard",
            "logStatusError",
            "logStatusFatal",
            "logAll",
            "logCalls"
        ]
    );
}

#[test]
fn guid_is_the_content_hash_and_changes_with_the_interface() {
    let g = guid::<Lag>();
    assert_eq!(describe::<Lag>().guid, g);
    // {8-4-4-4-12} lower-case hex.
    let parts: Vec<_> = g
        .trim_matches(|c| c == '{' || c == '}')
        .split('-')
        .map(str::len)
        .collect();
    assert_eq!(parts, [8, 4, 4, 4, 12]);
    assert!(g.starts_with('{') && g.ends_with('}'));
    // Recomputed independently: SHA-256 of the XML written with guid="".
    let mut unsigned = describe::<Lag>();
    unsigned.guid.clear();
    assert_eq!(fmu_runtime::describe::guid_of(&unsigned.to_xml()), g);
    // Another model with another description has another GUID.
    assert_ne!(guid::<Other>(), g);
}

#[test]
fn variables_carry_their_declaration() {
    let md = describe::<Lag>();
    let u = md.variable_by_name("u").unwrap();
    assert_eq!(u.value_reference, 0);
    assert_eq!(u.causality, Causality::Input);
    assert_eq!(u.variability, Variability::Continuous);
    assert_eq!(u.initial, None, "inputs carry no initial attribute");
    assert_eq!(u.description.as_deref(), Some("Input u"));
    match &u.var_type {
        VariableType::Real { attrs, start, .. } => {
            assert_eq!(attrs.unit.as_deref(), Some("m"));
            assert_eq!(attrs.display_unit.as_deref(), Some("mm"));
            assert_eq!((attrs.min, attrs.max), (Some(-10.0), Some(10.0)));
            assert_eq!(*start, Some(0.0));
        }
        t => panic!("{t:?}"),
    }
    // Calculated output: no start.
    let y = md.variable_by_name("y").unwrap();
    assert!(matches!(y.var_type, VariableType::Real { start: None, .. }));
    let tau = md.variable_by_name("tau").unwrap();
    assert_eq!(tau.variability, Variability::Fixed);
    assert!(matches!(
        tau.var_type,
        VariableType::Real {
            start: Some(1.0),
            ..
        }
    ));
    assert_eq!(
        md.variable_by_name("offset").unwrap().variability,
        Variability::Tunable
    );
    assert_eq!(
        md.variable_by_name("steps").unwrap().variability,
        Variability::Discrete
    );
    match &md.variable_by_name("mode").unwrap().var_type {
        VariableType::Integer { attrs, start, .. } => {
            assert_eq!((attrs.min, attrs.max, *start), (Some(0), Some(3), Some(1)));
        }
        t => panic!("{t:?}"),
    }
    assert!(
        matches!(&md.variable_by_name("label").unwrap().var_type, VariableType::String { start: Some(s), .. } if s == "lag")
    );
    assert_eq!(
        md.variable_by_name("rate").unwrap().causality,
        Causality::CalculatedParameter
    );
}

#[test]
fn units_are_those_used_with_si_exponents_and_used_display_units() {
    let md = describe::<Lag>();
    let names: Vec<_> = md
        .unit_definitions
        .iter()
        .map(|u| u.name.as_str())
        .collect();
    assert_eq!(names, ["m", "s", "1/s"]);
    let m = &md.unit_definitions[0];
    let b = m.base_unit.as_ref().unwrap();
    assert_eq!((b.m, b.kg, b.s, b.rad), (1, 0, 0, 0));
    // Only the display unit a variable uses (mm, 1 m = 1000 mm), not cm.
    assert_eq!(m.display_units.len(), 1);
    assert_eq!(
        (m.display_units[0].name.as_str(), m.display_units[0].factor),
        ("mm", 1000.0)
    );
    let per_s = md.unit_definitions[2].base_unit.as_ref().unwrap();
    assert_eq!(per_s.s, -1);
}

#[test]
fn model_structure_lists_outputs_dependencies_and_initial_unknowns() {
    let md = describe::<Lag>();
    let idx = |n: &str| md.variable_index(n).unwrap();
    let outs: Vec<_> = md.model_structure.outputs.iter().map(|u| u.index).collect();
    assert_eq!(outs, [idx("y"), idx("sum"), idx("steps"), idx("echo")]);
    let sum = md
        .model_structure
        .outputs
        .iter()
        .find(|u| u.index == idx("sum"))
        .unwrap();
    assert_eq!(sum.dependencies, Some(vec![idx("u")]));
    let y = md
        .model_structure
        .outputs
        .iter()
        .find(|u| u.index == idx("y"))
        .unwrap();
    assert_eq!(y.dependencies, Some(vec![]), "no direct feedthrough");
    let init: Vec<_> = md
        .model_structure
        .initial_unknowns
        .iter()
        .map(|u| u.index)
        .collect();
    assert_eq!(
        init,
        [idx("y"), idx("sum"), idx("rate"), idx("steps"), idx("echo")]
    );
    assert_eq!(idx("u"), 1, "indices are 1-based");
}

// A model with declaration mistakes: `check` must name each one.
fmu_runtime::variables! {
    pub struct BadVars {
        /// unknown unit
        a: f64 = 0.0 => input().unit("furlong"),
        /// display unit not defined for m
        b: f64 = 0.0 => input().unit("m").display("deg"),
        /// depends on a non-input and an unknown name
        c: f64 = 0.0 => output().depends_on(&["d", "nope"]),
        /// start outside its range
        d: f64 = 5.0 => parameter().min(0.0).max(1.0),
        /// initial given for an input
        e: f64 = 0.0 => input().initial(Initial::Exact),
        /// a fixed input
        f: i32 = 0 => input().variability(Variability::Fixed),
    }
}

#[derive(Clone, serde::Serialize, serde::Deserialize)]
struct Other;

impl Model for Other {
    type Vars = BadVars;
    const INFO: ModelInfo = ModelInfo {
        model_name: "Other",
        model_identifier: "other",
        description: "",
        default_step: 1.0,
        default_stop: 1.0,
    };
    fn new(_: &BadVars, _: Option<&std::path::Path>) -> Result<Self, ModelError> {
        Ok(Other)
    }
    fn exit_initialization(&mut self, _: &mut BadVars) -> Result<(), ModelError> {
        Ok(())
    }
    fn do_step(&mut self, _: f64, _: f64, _: &mut BadVars) -> Result<(), ModelError> {
        Ok(())
    }
}

#[test]
fn check_names_every_declaration_mistake() {
    let p = check::<BadVars>();
    let has = |s: &str| p.iter().any(|x| x.contains(s));
    assert!(has("a: unit `furlong` is not in units::KNOWN"), "{p:#?}");
    assert!(
        has("b: display unit `deg` is not defined for unit `m`"),
        "{p:#?}"
    );
    assert!(
        has("c: depends_on names `d`, which is a Parameter, not an input"),
        "{p:#?}"
    );
    assert!(
        has("c: depends_on names `nope`, which is not a variable"),
        "{p:#?}"
    );
    assert!(has("d: start value 5 is outside"), "{p:#?}");
    assert!(has("e: an input must not have initial"), "{p:#?}");
    assert!(has("f: an input must be discrete or continuous"), "{p:#?}");
    assert_eq!(p.len(), 7, "{p:#?}");
    // describe() still works on it, leaving out what it cannot express.
    let md = describe::<Other>();
    assert!(md.unit_definitions.iter().all(|u| u.name == "m"));
    let c = md
        .model_structure
        .outputs
        .iter()
        .find(|u| u.index == 3)
        .unwrap();
    assert_eq!(c.dependencies, Some(vec![]));
}
