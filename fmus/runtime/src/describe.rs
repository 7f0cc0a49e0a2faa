//! modelDescription.xml, generated from a model's variable declaration.
//!
//! Flow: [`Variables::decls`] (the one source of truth) -> [`describe_unsigned`] builds a
//! [`ModelDescription`] with an empty GUID -> its XML is hashed (SHA-256) into the GUID ->
//! [`describe`] returns the description with that GUID. The GUID therefore changes exactly
//! when the interface changes, and `fmi2Instantiate` can refuse a description of another
//! build. [`check`] lists declaration mistakes (unknown units, unknown `depends_on` names,
//! start outside min/max, ...); face crates assert in a unit test that it is empty, so such
//! bugs never reach FMU run time, where [`describe`] silently leaves the bad part out.

use crate::decl::{Kind, VarDecl, Variables};
use crate::{units, Model};
use modeldesc::{
    BaseUnit, Causality, CoSimulation, DefaultExperiment, DisplayUnit, Initial, IntegerAttributes,
    LogCategory, ModelDescription, ModelStructure, RealAttributes, ScalarVariable, Unit, Unknown,
    Variability, VariableType,
};
use sha2::{Digest, Sha256};

/// The log categories every cradle FMU understands (FMI 2.0 section 2.2.4 standard names).
pub const LOG_CATEGORIES: &[(&str, &str)] = &[
    (
        "logEvents",
        "Initialization, steps, resets and state changes",
    ),
    ("logStatusWarning", "Calls that returned fmi2Warning"),
    ("logStatusDiscard", "Calls that returned fmi2Discard"),
    ("logStatusError", "Calls that returned fmi2Error"),
    ("logStatusFatal", "Calls that returned fmi2Fatal"),
    ("logAll", "Everything else the model reports"),
    ("logCalls", "Every FMI function call with its arguments"),
];

/// `generationTool` attribute.
pub const GENERATION_TOOL: &str = concat!("cradle fmu-runtime ", env!("CARGO_PKG_VERSION"));

/// The effective `initial` of a declared variable: the explicit one, or the FMI 2.0 default
/// for its causality and variability (FMI 2.0 section 2.2.7, table of `initial`). Inputs and
/// the independent variable have none.
pub fn effective_initial(d: &VarDecl) -> Option<Initial> {
    match d.spec.causality {
        Causality::Input | Causality::Independent => None,
        _ if d.spec.initial.is_some() => d.spec.initial,
        Causality::Parameter => Some(Initial::Exact),
        Causality::CalculatedParameter => Some(Initial::Calculated),
        Causality::Output | Causality::Local => {
            if d.variability() == Variability::Constant {
                Some(Initial::Exact)
            } else {
                Some(Initial::Calculated)
            }
        }
    }
}

/// Whether the description carries a `start` value for `d` (FMI 2.0: required for inputs
/// and for `initial` exact/approx, forbidden for `calculated`).
pub fn has_start(d: &VarDecl) -> bool {
    d.spec.causality == Causality::Input
        || matches!(effective_initial(d), Some(Initial::Exact | Initial::Approx))
}

/// Declaration mistakes of `V`, one sentence each naming the variable. Empty when fine.
pub fn check<V: Variables>() -> Vec<String> {
    let decls = V::decls();
    let start = V::default();
    let mut out = Vec::new();
    for (i, d) in decls.iter().enumerate() {
        let n = d.name;
        if d.value_reference != i as u32 {
            out.push(format!(
                "{n}: value reference {} is not its position {i}",
                d.value_reference
            ));
        }
        check_unit(d, &mut out);
        check_range(d, &mut out);
        check_start(d, &start, &mut out);
        check_roles(d, &mut out);
        check_depends_on(d, &decls, &mut out);
    }
    out
}

/// The unit and display unit of `d`: known to [`units::KNOWN`], a display unit only with its unit.
fn check_unit(d: &VarDecl, out: &mut Vec<String>) {
    let n = d.name;
    if let Some(u) = d.spec.unit {
        match units::find(u) {
            None => out.push(format!("{n}: unit `{u}` is not in units::KNOWN")),
            Some(def) => {
                if let Some(du) = d.spec.display_unit {
                    if !def.displays.iter().any(|x| x.name == du) {
                        out.push(format!("{n}: display unit `{du}` is not defined for unit `{u}` in units::KNOWN"));
                    }
                }
            }
        }
    } else if let Some(du) = d.spec.display_unit {
        out.push(format!("{n}: display unit `{du}` without a unit"));
    }
}

/// Unit, nominal, min and max only where they apply to `d`'s type, and min <= max.
fn check_range(d: &VarDecl, out: &mut Vec<String>) {
    let n = d.name;
    if d.kind != Kind::Real && (d.spec.unit.is_some() || d.spec.nominal.is_some()) {
        out.push(format!(
            "{n}: unit/nominal only apply to Real variables, this is {:?}",
            d.kind
        ));
    }
    if matches!(d.kind, Kind::Boolean | Kind::String)
        && (d.spec.min.is_some() || d.spec.max.is_some())
    {
        out.push(format!(
            "{n}: min/max do not apply to {:?} variables",
            d.kind
        ));
    }
    if let (Some(lo), Some(hi)) = (d.spec.min, d.spec.max) {
        if lo.partial_cmp(&hi).is_none_or(|o| o.is_gt()) {
            out.push(format!("{n}: min {lo} is not <= max {hi}"));
        }
    }
    if d.kind == Kind::Integer {
        for (what, v) in [("min", d.spec.min), ("max", d.spec.max)] {
            if let Some(v) = v {
                if v.fract() != 0.0 || v < i32::MIN as f64 || v > i32::MAX as f64 {
                    out.push(format!("{n}: {what} {v} is not an fmi2Integer"));
                }
            }
        }
    }
}

/// A start value `d` carries is finite and within its min/max.
fn check_start<V: Variables>(d: &VarDecl, start: &V, out: &mut Vec<String>) {
    let n = d.name;
    if has_start(d) {
        let s = match d.kind {
            Kind::Real => start.get_real(d.value_reference),
            Kind::Integer => start.get_integer(d.value_reference).map(f64::from),
            _ => None,
        };
        if let Some(s) = s {
            if !s.is_finite() {
                out.push(format!("{n}: start value {s} is not finite"));
            }
            if d.spec.min.is_some_and(|lo| s < lo) || d.spec.max.is_some_and(|hi| s > hi) {
                out.push(format!(
                    "{n}: start value {s} is outside [{:?}, {:?}]",
                    d.spec.min, d.spec.max
                ));
            }
        }
    }
}

/// The variability and `initial` that `d`'s causality allows.
fn check_roles(d: &VarDecl, out: &mut Vec<String>) {
    let n = d.name;
    let var = d.variability();
    if d.kind != Kind::Real && var == Variability::Continuous {
        out.push(format!(
            "{n}: only Real variables can be continuous, this is {:?}",
            d.kind
        ));
    }
    match (d.spec.causality, var) {
        (
            Causality::Parameter | Causality::CalculatedParameter,
            Variability::Fixed | Variability::Tunable,
        ) => {}
        (Causality::Parameter | Causality::CalculatedParameter, v) => out.push(format!(
            "{n}: a {:?} must be fixed or tunable, not {v:?}",
            d.spec.causality
        )),
        (Causality::Input, Variability::Constant | Variability::Fixed | Variability::Tunable) => {
            out.push(format!(
                "{n}: an input must be discrete or continuous, not {var:?}"
            ))
        }
        _ => {}
    }
    match (d.spec.causality, d.spec.initial) {
        (Causality::Input, Some(i)) => {
            out.push(format!("{n}: an input must not have initial (got {i:?})"))
        }
        (Causality::Parameter, Some(i)) if i != Initial::Exact => out.push(format!(
            "{n}: a parameter's initial must be exact, not {i:?}"
        )),
        (Causality::CalculatedParameter, Some(Initial::Exact)) => out.push(format!(
            "{n}: a calculated parameter's initial must be calculated or approx"
        )),
        _ => {}
    }
}

/// `depends_on` only for outputs, naming inputs among `decls`.
fn check_depends_on(d: &VarDecl, decls: &[VarDecl], out: &mut Vec<String>) {
    let n = d.name;
    if !d.spec.depends_on.is_empty() && d.spec.causality != Causality::Output {
        out.push(format!("{n}: depends_on is only meaningful for outputs"));
    }
    for dep in d.spec.depends_on {
        match decls.iter().find(|x| x.name == *dep) {
            None => out.push(format!(
                "{n}: depends_on names `{dep}`, which is not a variable"
            )),
            Some(x) if x.spec.causality != Causality::Input => out.push(format!(
                "{n}: depends_on names `{dep}`, which is a {:?}, not an input",
                x.spec.causality
            )),
            _ => {}
        }
    }
}

fn scalar_variable<V: Variables>(d: &VarDecl, start: &V) -> ScalarVariable {
    let vr = d.value_reference;
    let with_start = has_start(d);
    let var_type = match d.kind {
        Kind::Real => {
            let unit_ok = d.spec.unit.and_then(units::find);
            let display_ok = match (unit_ok, d.spec.display_unit) {
                (Some(u), Some(du)) if u.displays.iter().any(|x| x.name == du) => {
                    Some(du.to_string())
                }
                _ => None,
            };
            VariableType::Real {
                attrs: RealAttributes {
                    unit: unit_ok.map(|u| u.name.to_string()),
                    display_unit: display_ok,
                    min: d.spec.min,
                    max: d.spec.max,
                    nominal: d.spec.nominal,
                    ..RealAttributes::default()
                },
                declared_type: None,
                start: if with_start { start.get_real(vr) } else { None },
                derivative: None,
                reinit: false,
            }
        }
        Kind::Integer => VariableType::Integer {
            attrs: IntegerAttributes {
                quantity: None,
                min: d.spec.min.map(|v| v as i32),
                max: d.spec.max.map(|v| v as i32),
            },
            declared_type: None,
            start: if with_start {
                start.get_integer(vr)
            } else {
                None
            },
        },
        Kind::Boolean => VariableType::Boolean {
            declared_type: None,
            start: if with_start {
                start.get_boolean(vr)
            } else {
                None
            },
        },
        Kind::String => VariableType::String {
            declared_type: None,
            start: if with_start {
                start.get_string(vr).map(str::to_string)
            } else {
                None
            },
        },
    };
    ScalarVariable {
        name: d.name.to_string(),
        value_reference: vr,
        description: (!d.description.is_empty()).then(|| d.description.clone()),
        causality: d.spec.causality,
        variability: d.variability(),
        // Written only when declared; otherwise the FMI default applies (same value as
        // `effective_initial`), which keeps the XML short.
        initial: if d.spec.causality == Causality::Input {
            None
        } else {
            d.spec.initial
        },
        can_handle_multiple_set_per_time_instant: None,
        var_type,
    }
}

fn unit_definitions(decls: &[VarDecl]) -> Vec<Unit> {
    let mut out: Vec<Unit> = Vec::new();
    // In the order of units::KNOWN, so the XML does not depend on declaration order.
    for def in units::KNOWN {
        let users: Vec<&VarDecl> = decls
            .iter()
            .filter(|d| d.kind == Kind::Real && d.spec.unit == Some(def.name))
            .collect();
        if users.is_empty() {
            continue;
        }
        let b = def.base;
        out.push(Unit {
            name: def.name.to_string(),
            base_unit: Some(BaseUnit {
                kg: b.kg,
                m: b.m,
                s: b.s,
                a: b.a,
                k: b.k,
                mol: b.mol,
                cd: b.cd,
                rad: b.rad,
                factor: 1.0,
                offset: 0.0,
            }),
            display_units: def
                .displays
                .iter()
                .filter(|x| users.iter().any(|d| d.spec.display_unit == Some(x.name)))
                .map(|x| DisplayUnit {
                    name: x.name.to_string(),
                    factor: x.factor,
                    offset: x.offset,
                })
                .collect(),
        });
    }
    out
}

fn model_structure(decls: &[VarDecl]) -> ModelStructure {
    let index_of = |name: &str| {
        decls
            .iter()
            .position(|d| d.name == name)
            .map(|i| i as u32 + 1)
    };
    let outputs = decls
        .iter()
        .enumerate()
        .filter(|(_, d)| d.spec.causality == Causality::Output)
        .map(|(i, d)| {
            let mut deps: Vec<u32> = d
                .spec
                .depends_on
                .iter()
                .filter_map(|n| index_of(n))
                .filter(|&j| decls[j as usize - 1].spec.causality == Causality::Input)
                .collect();
            deps.sort_unstable();
            deps.dedup();
            Unknown {
                index: i as u32 + 1,
                dependencies: Some(deps),
                dependencies_kind: None,
            }
        })
        .collect();
    // FMI 2.0 section 2.2.8: outputs with initial approx/calculated and calculated parameters
    // (no continuous states in Co-Simulation). Dependencies not given: all knowns.
    let initial_unknowns = decls
        .iter()
        .enumerate()
        .filter(|(_, d)| match d.spec.causality {
            Causality::Output => matches!(
                effective_initial(d),
                Some(Initial::Approx | Initial::Calculated)
            ),
            Causality::CalculatedParameter => true,
            _ => false,
        })
        .map(|(i, _)| Unknown {
            index: i as u32 + 1,
            dependencies: None,
            dependencies_kind: None,
        })
        .collect();
    ModelStructure {
        outputs,
        derivatives: Vec::new(),
        initial_unknowns,
    }
}

/// The description of `M` with an empty GUID (the input of the GUID hash).
pub fn describe_unsigned<M: Model>() -> ModelDescription {
    let info = M::INFO;
    let decls = <M::Vars as Variables>::decls();
    let start = <M::Vars as Default>::default();
    ModelDescription {
        fmi_version: "2.0".into(),
        model_name: info.model_name.into(),
        guid: String::new(),
        description: (!info.description.is_empty()).then(|| info.description.to_string()),
        generation_tool: Some(GENERATION_TOOL.into()),
        variable_naming_convention: Some("flat".into()),
        number_of_event_indicators: Some(0),
        co_simulation: Some(CoSimulation {
            model_identifier: info.model_identifier.into(),
            needs_execution_tool: false,
            can_handle_variable_communication_step_size: true,
            can_interpolate_inputs: false,
            max_output_derivative_order: 0,
            can_run_asynchronuously: false,
            can_be_instantiated_only_once_per_process: false,
            can_not_use_memory_management_functions: true,
            can_get_and_set_fmu_state: true,
            can_serialize_fmu_state: true,
            provides_directional_derivative: false,
        }),
        has_model_exchange: false,
        unit_definitions: unit_definitions(&decls),
        type_definitions: Vec::new(),
        log_categories: LOG_CATEGORIES
            .iter()
            .map(|(n, d)| LogCategory {
                name: n.to_string(),
                description: Some(d.to_string()),
            })
            .collect(),
        default_experiment: Some(DefaultExperiment {
            start_time: Some(0.0),
            stop_time: Some(info.default_stop),
            tolerance: None,
            step_size: Some(info.default_step),
        }),
        model_variables: decls.iter().map(|d| scalar_variable(d, &start)).collect(),
        model_structure: model_structure(&decls),
        ..ModelDescription::default()
    }
}

/// `{8-4-4-4-12}` hex of the first 16 bytes of SHA-256(`xml`).
pub fn guid_of(xml: &str) -> String {
    let h = Sha256::digest(xml.as_bytes());
    let x: String = h[..16].iter().map(|b| format!("{b:02x}")).collect();
    format!(
        "{{{}-{}-{}-{}-{}}}",
        &x[0..8],
        &x[8..12],
        &x[12..16],
        &x[16..20],
        &x[20..32]
    )
}

/// The complete description of `M`, GUID included.
pub fn describe<M: Model>() -> ModelDescription {
    let mut md = describe_unsigned::<M>();
    md.guid = guid_of(&md.to_xml());
    md
}

/// The GUID of `M`: hash of its description written with an empty GUID.
pub fn guid<M: Model>() -> String {
    guid_of(&describe_unsigned::<M>().to_xml())
}

/// modelDescription.xml of `M`, as shipped in the FMU.
pub fn model_description_xml<M: Model>() -> String {
    describe::<M>().to_xml()
}
