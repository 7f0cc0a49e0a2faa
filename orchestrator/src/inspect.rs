//! A text description of an FMU, laid out like `fmpy info` (`fmpy/util.py`, `fmu_info`):
//! a "Model Info" block, the default experiment, then a table of the variables. Unlike FMPy
//! it lists every variable (not only inputs and outputs) and adds the type, the variability
//! and, where a display unit is declared, the start value in that display unit.

use std::fmt::Write;

use modeldesc::{CoSimulation, ModelDescription, VariableType};

use fmi_import::{causality_str, real_display_unit, real_unit, variability_str, BaseType};

/// A number as it is usually spelled in a modelDescription.xml (FMPy prints the attribute
/// text): shortest round-trip digits, no `.0` on whole numbers, exponent only when far from 1.
fn py_float(x: f64) -> String {
    if x == 0.0 || (1e-4..1e15).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

fn start_text(var: &modeldesc::ScalarVariable) -> String {
    match &var.var_type {
        VariableType::Real { start, .. } => start.map(py_float).unwrap_or_default(),
        VariableType::Integer { start, .. } => start.map(|s| s.to_string()).unwrap_or_default(),
        VariableType::Enumeration { start, .. } => start.map(|s| s.to_string()).unwrap_or_default(),
        VariableType::Boolean { start, .. } => start
            .map(|b| if b { "True" } else { "False" }.to_string())
            .unwrap_or_default(),
        VariableType::String { start, .. } => start.clone().unwrap_or_default(),
    }
}

/// The start value in the display unit, e.g. "12.5 mm", when the variable declares one that
/// differs from its unit.
fn display_start(md: &ModelDescription, var: &modeldesc::ScalarVariable) -> String {
    let VariableType::Real {
        start: Some(start),
        attrs,
        ..
    } = &var.var_type
    else {
        return String::new();
    };
    let (Some(unit), Some(display)) = (real_unit(md, var), real_display_unit(md, var)) else {
        return String::new();
    };
    if unit == display {
        return String::new();
    }
    let Some(du) = md
        .unit_definitions
        .iter()
        .find(|u| u.name == unit)
        .and_then(|u| u.display_units.iter().find(|d| d.name == display))
    else {
        return String::new();
    };
    // FMI 2.0 section 2.2.2: value_display = factor * value + offset (no offset if relative).
    let offset = if attrs.relative_quantity {
        0.0
    } else {
        du.offset
    };
    // Rounded to 12 significant digits: 3 deg, not 3.0000000000000004 deg.
    let shown: f64 = format!("{:.11e}", du.factor * start + offset)
        .parse()
        .unwrap_or(f64::NAN);
    format!("{} {}", py_float(shown), display)
}

fn opt(s: &Option<String>) -> &str {
    s.as_deref().unwrap_or("None")
}

/// The report for an FMU whose description is `md`, with binaries for `platforms`.
pub fn fmu_info(md: &ModelDescription, platforms: &[String]) -> String {
    let mut s = String::new();
    model_info(&mut s, md, platforms);
    default_experiment(&mut s, md);
    if let Some(cs) = &md.co_simulation {
        capabilities(&mut s, cs);
    }
    variables(&mut s, md);
    s
}

/// `fmpy info`'s "Model Info".
fn model_info(s: &mut String, md: &ModelDescription, platforms: &[String]) {
    let mut types = Vec::new();
    if md.has_model_exchange {
        types.push("Model Exchange");
    }
    if md.co_simulation.is_some() {
        types.push("Co-Simulation");
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "Model Info");
    let _ = writeln!(s);
    let _ = writeln!(s, "  FMI Version        {}", md.fmi_version);
    let _ = writeln!(s, "  FMI Type           {}", types.join(", "));
    let _ = writeln!(s, "  Model Name         {}", md.model_name);
    let _ = writeln!(s, "  Description        {}", opt(&md.description));
    let _ = writeln!(s, "  Platforms          {}", platforms.join(", "));
    let _ = writeln!(
        s,
        "  Continuous States  {}",
        md.model_structure.derivatives.len()
    );
    let _ = writeln!(
        s,
        "  Event Indicators   {}",
        md.number_of_event_indicators
            .map(|n| n.to_string())
            .unwrap_or("None".into())
    );
    let _ = writeln!(s, "  Variables          {}", md.model_variables.len());
    let _ = writeln!(s, "  Generation Tool    {}", opt(&md.generation_tool));
    let _ = writeln!(
        s,
        "  Generation Date    {}",
        opt(&md.generation_date_and_time)
    );
    if let Some(cs) = &md.co_simulation {
        let _ = writeln!(s, "  Model Identifier   {}", cs.model_identifier);
        let _ = writeln!(s, "  GUID               {}", md.guid);
    }
}

fn default_experiment(s: &mut String, md: &ModelDescription) {
    if let Some(ex) = &md.default_experiment {
        let _ = writeln!(s);
        let _ = writeln!(s, "Default Experiment");
        let _ = writeln!(s);
        // FMPy prints each attribute that is present (its test is on the attribute text).
        for (label, v) in [
            ("Start Time", ex.start_time),
            ("Stop Time", ex.stop_time),
            ("Tolerance", ex.tolerance),
            ("Step Size", ex.step_size),
        ] {
            if let Some(v) = v {
                let _ = writeln!(s, "  {label:<18} {}", py_float(v));
            }
        }
    }
}

/// Not in `fmpy info`: the flags that decide how an importer may run the FMU (cradle's
/// master runs one worker per process for canBeInstantiatedOnlyOncePerProcess, and needs
/// canGetAndSetFMUstate of the anatomy only).
fn capabilities(s: &mut String, cs: &CoSimulation) {
    let _ = writeln!(s);
    let _ = writeln!(s, "Co-Simulation Capabilities");
    let _ = writeln!(s);
    let yes = |b: bool| if b { "yes" } else { "no" };
    for (label, v) in [
        ("needsExecutionTool", yes(cs.needs_execution_tool)),
        (
            "canBeInstantiatedOnlyOncePerProcess",
            yes(cs.can_be_instantiated_only_once_per_process),
        ),
        (
            "canHandleVariableCommunicationStepSize",
            yes(cs.can_handle_variable_communication_step_size),
        ),
        ("canInterpolateInputs", yes(cs.can_interpolate_inputs)),
        ("canRunAsynchronuously", yes(cs.can_run_asynchronuously)),
        ("canGetAndSetFMUstate", yes(cs.can_get_and_set_fmu_state)),
        ("canSerializeFMUstate", yes(cs.can_serialize_fmu_state)),
        (
            "providesDirectionalDerivative",
            yes(cs.provides_directional_derivative),
        ),
        (
            "canNotUseMemoryManagementFunctions",
            yes(cs.can_not_use_memory_management_functions),
        ),
    ] {
        let _ = writeln!(s, "  {label:<40} {v}");
    }
    let _ = writeln!(
        s,
        "  {:<40} {}",
        "maxOutputDerivativeOrder", cs.max_output_derivative_order
    );
}

/// `fmpy info`'s variable table.
fn variables(s: &mut String, md: &ModelDescription) {
    let _ = writeln!(s);
    let _ = writeln!(s, "Variables (all)");
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "  {:18} {:19} {:10} {:11} {:>23}  {:8} {:14} Description",
        "Name", "Causality", "Type", "Variability", "Start Value", "Unit", "Display"
    );
    for v in &md.model_variables {
        let name = if v.name.chars().count() > 18 {
            let tail: String = v
                .name
                .chars()
                .rev()
                .take(15)
                .collect::<Vec<_>>()
                .into_iter()
                .rev()
                .collect();
            format!("...{tail}")
        } else {
            v.name.clone()
        };
        let _ = writeln!(
            s,
            "  {:18} {:19} {:10} {:11} {:>23}  {:8} {:14} {}",
            name,
            causality_str(v.causality),
            BaseType::of(v).as_str(),
            variability_str(v.variability),
            start_text(v),
            real_unit(md, v).unwrap_or(""),
            display_start(md, v),
            v.description.as_deref().unwrap_or("")
        );
    }
}
