//! One FMU, stepped exactly as FMPy 0.3.32 steps a Co-Simulation FMU
//! (`fmpy/simulation.py`: `simulate_fmu`, `simulateCS`, `Input`, `Recorder`).
//!
//! Data flow: [`Input`] binds the columns of an input CSV to the FMU's inputs and tunable
//! parameters; [`simulate`] sets up the experiment, applies start values and the inputs at the
//! start time, initializes, records the first row, and then loops: apply inputs at the current
//! time (right-hand values at discontinuities), `doStep`, advance to the next communication
//! point, record. The rules that are easy to get wrong are written where they are applied,
//! each with the FMPy line it replicates.

use std::collections::HashMap;

use modeldesc::{Causality, ModelDescription, Variability, VariableType};

use crate::csvio::Signals;
use crate::{BaseType, FmiError, Fmu, Instance, InstanceOptions, Status};

/// Python's `math.isclose(a, b)` with its defaults (rel_tol = 1e-9, abs_tol = 0).
pub fn isclose(a: f64, b: f64) -> bool {
    if a == b {
        return true; // also inf == inf
    }
    if a.is_infinite() || b.is_infinite() {
        return false;
    }
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs())
}

/// NumPy `searchsorted(t, x)` (side = 'left'): the first index with `t[i] >= x`.
fn searchsorted_left(t: &[f64], x: f64) -> usize {
    t.partition_point(|&ti| ti < x)
}

/// `Input.interpolate` for one continuous column (FMPy `discrete=False`).
pub fn interpolate_continuous(time: f64, t: &[f64], v: &[f64], after_event: bool) -> f64 {
    if t.len() < 2 {
        return v[0]; // only one sample
    }
    let mut i0 = searchsorted_left(t, time);
    if i0 == 0 {
        return v[0]; // hold first value (even if t[0] == t[1]: FMPy checks this first)
    }
    if i0 == t.len() {
        return v[t.len() - 1]; // hold last value
    }
    // A repeated time is a discontinuity. Before the event FMPy takes the first row of the
    // repeated group (searchsorted 'left'); after it, the last row of the group.
    if isclose(time, t[i0]) && i0 < t.len() - 1 && isclose(t[i0], t[i0 + 1]) {
        if after_event {
            while i0 < t.len() - 1 && isclose(t[i0], t[i0 + 1]) {
                i0 += 1;
            }
        }
        return v[i0];
    }
    let i0 = i0 - 1;
    let i1 = i0 + 1;
    let (t0, t1) = (t[i0], t[i1]);
    // Same floating-point operations as FMPy, so the values agree to the last bit.
    let w0 = (t1 - time) / (t1 - t0);
    let w1 = 1.0 - w0;
    w0 * v[i0] + w1 * v[i1]
}

/// `Input.interpolate` for a discrete column: the index of the row whose value is held.
pub fn discrete_index(time: f64, t: &[f64], after_event: bool) -> usize {
    if t.len() < 2 {
        return 0;
    }
    let i0 = searchsorted_left(t, time);
    if i0 == 0 {
        return 0;
    }
    if i0 == t.len() {
        return t.len() - 1;
    }
    // The row strictly before `time`: at a sample time exactly, the value before it...
    let mut i = i0 - 1;
    // ...unless after the event, where every row at (or within isclose of) `time` counts.
    if after_event {
        while i + 1 < t.len() && (t[i + 1] < time || isclose(time, t[i + 1])) {
            i += 1;
        }
    }
    i
}

/// Why a simulation could not run.
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    #[error(transparent)]
    Fmi(#[from] FmiError),
    #[error("input column '{column}' is not a variable of the FMU")]
    UnknownColumn { column: String },
    #[error("input column '{column}' is {causality} variable {name:?}; only inputs and tunable parameters can be driven from the input file")]
    NotAnInput {
        column: String,
        name: String,
        causality: &'static str,
    },
    #[error("input column '{column}' is a String variable; CSV input carries numbers only")]
    StringColumn { column: String },
    #[error("start value for '{name}': {reason}")]
    StartValue { name: String, reason: String },
    #[error("the start values for the following variables could not be set: {names}")]
    StartValuesNotSet { names: String },
    #[error("cannot record '{name}': no such variable in the FMU")]
    UnknownOutput { name: String },
    #[error("{what} must be a finite number > 0, got {value}")]
    BadInterval { what: &'static str, value: f64 },
    #[error("{source}, in the step from t = {time}, and the FMU did not ask to terminate")]
    Discard { time: f64, source: FmiError },
    #[error("{what} must be a finite number, got {value}")]
    BadTime { what: &'static str, value: f64 },
    #[error("the run would record {rows} output rows, more than the limit of {MAX_OUTPUT_ROWS}: use a larger --step or a shorter --stop-time")]
    TooManyRows { rows: f64 },
}

/// The most output rows [`simulate`] records (the rows are held in memory until written).
pub const MAX_OUTPUT_ROWS: usize = 1_000_000;

/// Input signals bound to an FMU's variables (FMPy class `Input`).
#[derive(Debug, Clone, Default)]
pub struct Input {
    t: Vec<f64>,
    continuous: Vec<(u32, Vec<f64>)>,
    discrete_real: Vec<(u32, Vec<f64>)>,
    discrete_integer: Vec<(u32, Vec<i32>)>,
    discrete_boolean: Vec<(u32, Vec<bool>)>,
    events: Vec<f64>,
    /// FMU inputs that have no column (FMPy prints a warning for each).
    pub missing_inputs: Vec<String>,
}

impl Input {
    /// Binds `signals` to `md`'s variables.
    ///
    /// FMPy takes every variable that is an input or tunable and has a column; it silently
    /// ignores other columns. We refuse them instead, naming the column (a typo in a column
    /// name would otherwise leave an input at its start value unnoticed).
    pub fn new(md: &ModelDescription, signals: &Signals) -> Result<Input, SimulateError> {
        let by_name: HashMap<&str, &modeldesc::ScalarVariable> = md
            .model_variables
            .iter()
            .map(|v| (v.name.as_str(), v))
            .collect();
        let mut input = Input {
            t: signals.time.clone(),
            ..Default::default()
        };
        for (column, _) in &signals.columns {
            let var = by_name
                .get(column.as_str())
                .ok_or_else(|| SimulateError::UnknownColumn {
                    column: column.clone(),
                })?;
            if var.causality != Causality::Input && var.variability != Variability::Tunable {
                return Err(SimulateError::NotAnInput {
                    column: column.clone(),
                    name: var.name.clone(),
                    causality: crate::causality_str(var.causality),
                });
            }
        }
        let columns: HashMap<&str, &Vec<f64>> = signals
            .columns
            .iter()
            .map(|(n, c)| (n.as_str(), c))
            .collect();
        // FMPy iterates the model variables in order (so does this), taking inputs and
        // tunable variables; Reals not discrete/tunable are interpolated, the rest held.
        for var in &md.model_variables {
            if var.causality != Causality::Input && var.variability != Variability::Tunable {
                continue;
            }
            let Some(col) = columns.get(var.name.as_str()) else {
                if var.causality == Causality::Input {
                    input.missing_inputs.push(var.name.clone());
                }
                continue;
            };
            let vr = var.value_reference;
            let discrete = matches!(
                var.variability,
                Variability::Discrete | Variability::Tunable
            );
            match &var.var_type {
                VariableType::Real { .. } if !discrete => input.continuous.push((vr, col.to_vec())),
                VariableType::Real { .. } => input.discrete_real.push((vr, col.to_vec())),
                // FMPy: np.asarray(table, dtype=c_int), a truncating cast toward zero.
                VariableType::Integer { .. } | VariableType::Enumeration { .. } => input
                    .discrete_integer
                    .push((vr, col.iter().map(|&x| x as i32).collect())),
                // fmi2Boolean is a C int: the same cast, nonzero is true.
                VariableType::Boolean { .. } => input
                    .discrete_boolean
                    .push((vr, col.iter().map(|&x| x as i32 != 0).collect())),
                VariableType::String { .. } => {
                    return Err(SimulateError::StringColumn {
                        column: var.name.clone(),
                    })
                }
            }
        }
        input.events = Self::find_events(md, signals);
        Ok(input)
    }

    /// `Input.findEvents`: repeated times, and times where a discrete (or tunable) column
    /// changes value, plus +inf; sorted and de-duplicated.
    fn find_events(md: &ModelDescription, signals: &Signals) -> Vec<f64> {
        let mut events = vec![f64::INFINITY];
        let t = &signals.time;
        if t.len() >= 2 {
            for i in 0..t.len() - 1 {
                if t[i + 1] - t[i] == 0.0 {
                    events.push(t[i]);
                }
            }
            for (name, y) in &signals.columns {
                let Some(var) = md.model_variables.iter().find(|v| &v.name == name) else {
                    continue;
                };
                if matches!(
                    var.variability,
                    Variability::Discrete | Variability::Tunable
                ) {
                    for i in 0..y.len() - 1 {
                        // np.flatnonzero(np.diff(y)): NaN differences count as changes.
                        if y[i + 1] - y[i] != 0.0 {
                            events.push(t[i + 1]);
                        }
                    }
                }
            }
        }
        events.sort_by(|a, b| a.total_cmp(b));
        events.dedup();
        events
    }

    /// `Input.nextEvent`: the first event strictly after `time` (and not isclose to it).
    pub fn next_event(&self, time: f64) -> f64 {
        if self.t.is_empty() {
            return f64::INFINITY;
        }
        self.events
            .iter()
            .copied()
            .find(|&e| e > time && !isclose(e, time))
            .unwrap_or(f64::INFINITY)
    }

    /// `Input.apply(time, after_event)`: sets every bound variable.
    pub fn apply(&self, inst: &mut Instance, time: f64, after_event: bool) -> Result<(), FmiError> {
        if self.t.is_empty() {
            return Ok(());
        }
        for (vr, v) in &self.continuous {
            inst.set_real_vr(
                &[*vr],
                &[interpolate_continuous(time, &self.t, v, after_event)],
            )?;
        }
        let i = discrete_index(time, &self.t, after_event);
        for (vr, v) in &self.discrete_real {
            inst.set_real_vr(&[*vr], &[v[i]])?;
        }
        for (vr, v) in &self.discrete_integer {
            inst.set_integer_vr(&[*vr], &[v[i]])?;
        }
        for (vr, v) in &self.discrete_boolean {
            inst.set_boolean_vr(&[*vr], &[v[i]])?;
        }
        Ok(())
    }
}

/// One recorded value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    Real(f64),
    Integer(i32),
    Boolean(bool),
}

impl Value {
    pub fn as_f64(self) -> f64 {
        match self {
            Value::Real(x) => x,
            Value::Integer(i) => i as f64,
            Value::Boolean(b) => b as u8 as f64,
        }
    }
}

/// One row: the time and the recorded values, in `SimulationResult::names` order.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub time: f64,
    pub values: Vec<Value>,
}

/// The recorded trajectories.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SimulationResult {
    /// Column names after `time`: Reals first, then Integers (and Enumerations), then
    /// Booleans, each group in model-variable order, as FMPy's `Recorder` orders them.
    pub names: Vec<String>,
    pub rows: Vec<Row>,
}

impl SimulationResult {
    /// The column of variable `name`, as f64.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let j = self.names.iter().position(|n| n == name)?;
        Some(self.rows.iter().map(|r| r.values[j].as_f64()).collect())
    }
    pub fn times(&self) -> Vec<f64> {
        self.rows.iter().map(|r| r.time).collect()
    }
}

/// FMPy's `_get_output_variables`: the outputs; if none, the first 5 states (the variables
/// the `Derivatives` are derivatives of); else the first 5 variables. (FMPy's "local" branch
/// tests `variability == 'local'`, which never holds, so it is skipped here too.)
pub fn default_outputs(md: &ModelDescription) -> Vec<String> {
    let outputs: Vec<String> = md
        .model_variables
        .iter()
        .filter(|v| v.causality == Causality::Output)
        .map(|v| v.name.clone())
        .collect();
    if !outputs.is_empty() {
        return outputs;
    }
    let states: Vec<String> = md
        .model_structure
        .derivatives
        .iter()
        .filter_map(|u| md.model_variables.get((u.index as usize).checked_sub(1)?))
        .filter_map(|der| match der.var_type {
            VariableType::Real {
                derivative: Some(s),
                ..
            } => md.model_variables.get((s as usize).checked_sub(1)?),
            _ => None,
        })
        .map(|v| v.name.clone())
        .take(5)
        .collect();
    if !states.is_empty() {
        return states;
    }
    md.model_variables
        .iter()
        .take(5)
        .map(|v| v.name.clone())
        .collect()
}

/// FMPy's `Recorder`.
struct Recorder {
    names: Vec<String>,
    real: Vec<u32>,
    integer: Vec<u32>,
    boolean: Vec<u32>,
    rbuf: Vec<f64>,
    ibuf: Vec<i32>,
    bbuf: Vec<bool>,
    rows: Vec<Row>,
}

impl Recorder {
    fn new(md: &ModelDescription, wanted: &[String]) -> Result<Recorder, SimulateError> {
        for w in wanted {
            if !md.model_variables.iter().any(|v| &v.name == w) {
                return Err(SimulateError::UnknownOutput { name: w.clone() });
            }
        }
        let pick = |ty: &[BaseType]| -> Vec<(String, u32)> {
            md.model_variables
                .iter()
                // "time" is reserved for the time column; String variables are never recorded.
                .filter(|v| v.name != "time" && wanted.contains(&v.name))
                .filter(|v| ty.contains(&BaseType::of(v)))
                .map(|v| (v.name.clone(), v.value_reference))
                .collect()
        };
        let real = pick(&[BaseType::Real]);
        let integer = pick(&[BaseType::Integer, BaseType::Enumeration]);
        let boolean = pick(&[BaseType::Boolean]);
        let names = real
            .iter()
            .chain(&integer)
            .chain(&boolean)
            .map(|(n, _)| n.clone())
            .collect();
        let vrs = |v: &[(String, u32)]| v.iter().map(|(_, r)| *r).collect::<Vec<_>>();
        Ok(Recorder {
            names,
            rbuf: vec![0.0; real.len()],
            ibuf: vec![0; integer.len()],
            bbuf: vec![false; boolean.len()],
            real: vrs(&real),
            integer: vrs(&integer),
            boolean: vrs(&boolean),
            rows: Vec::new(),
        })
    }

    fn sample(&mut self, inst: &mut Instance, time: f64) -> Result<(), SimulateError> {
        // Input events add rows between grid points, so the bound is kept here as well.
        if self.rows.len() >= MAX_OUTPUT_ROWS {
            return Err(SimulateError::TooManyRows {
                rows: (self.rows.len() + 1) as f64,
            });
        }
        if !self.real.is_empty() {
            inst.get_real_vr(&self.real, &mut self.rbuf)?;
        }
        if !self.integer.is_empty() {
            inst.get_integer_vr(&self.integer, &mut self.ibuf)?;
        }
        if !self.boolean.is_empty() {
            inst.get_boolean_vr(&self.boolean, &mut self.bbuf)?;
        }
        let values = self
            .rbuf
            .iter()
            .map(|&x| Value::Real(x))
            .chain(self.ibuf.iter().map(|&i| Value::Integer(i)))
            .chain(self.bbuf.iter().map(|&b| Value::Boolean(b)))
            .collect();
        self.rows.push(Row { time, values });
        Ok(())
    }
}

/// What to simulate; `None` fields take FMPy's defaults.
#[derive(Debug, Clone, Default)]
pub struct SimulationOptions {
    /// Default: DefaultExperiment startTime, else 0.
    pub start_time: Option<f64>,
    /// Default: DefaultExperiment stopTime, else start + 1.
    pub stop_time: Option<f64>,
    /// The communication step (FMPy's `output_interval`). Default: DefaultExperiment
    /// stepSize doubled until at most 1000 steps, else FMPy's `auto_interval`.
    pub output_interval: Option<f64>,
    /// Default: DefaultExperiment tolerance, else not defined.
    pub relative_tolerance: Option<f64>,
    /// Start values as text, parsed by the variable's type (FMPy `apply_start_values`).
    pub start_values: Vec<(String, String)>,
    pub input: Option<Signals>,
    /// Variables to record (default: [`default_outputs`]).
    pub output: Option<Vec<String>>,
    pub instance: InstanceOptions,
}

/// FMPy's `auto_interval(t)`: a round interval giving 500-1000 steps.
pub fn auto_interval(t: f64) -> f64 {
    let mut h = 10f64.powf(t.log10().round_ties_even() - 3.0);
    let n = t / h;
    if n >= 2500.0 {
        h *= 5.0;
    } else if n >= 2000.0 {
        h *= 4.0;
    } else if n >= 1000.0 {
        h *= 2.0;
    } else if n <= 200.0 {
        h /= 5.0;
    } else if n <= 250.0 {
        h /= 4.0;
    } else if n <= 500.0 {
        h /= 2.0;
    }
    h
}

/// The resolved experiment: FMPy's defaulting rules of `simulate_fmu`.
pub fn resolve_experiment(
    md: &ModelDescription,
    o: &SimulationOptions,
) -> (f64, f64, f64, Option<f64>) {
    let ex = md.default_experiment.as_ref();
    let start = o
        .start_time
        .or(ex.and_then(|e| e.start_time))
        .unwrap_or(0.0);
    let stop = o
        .stop_time
        .or(ex.and_then(|e| e.stop_time))
        .unwrap_or(start + 1.0);
    let tol = o.relative_tolerance.or(ex.and_then(|e| e.tolerance));
    let interval = match o.output_interval {
        Some(h) => h,
        None => match ex.and_then(|e| e.step_size) {
            Some(mut h) => {
                while (stop - start) / h > 1000.0 {
                    h *= 2.0;
                }
                h
            }
            None => auto_interval(stop - start),
        },
    };
    (start, stop, interval, tol)
}

fn apply_start_values(
    md: &ModelDescription,
    inst: &mut Instance,
    pending: &mut Vec<(String, String)>,
) -> Result<(), SimulateError> {
    let mut keep = Vec::new();
    for (name, text) in pending.drain(..) {
        let Some(var) = md.model_variables.iter().find(|v| v.name == name) else {
            return Err(SimulateError::StartValue {
                name,
                reason: "no such variable in the FMU".into(),
            });
        };
        if !inst.is_settable(var) {
            keep.push((name, text));
            continue;
        }
        let bad = |what: &str| SimulateError::StartValue {
            name: name.clone(),
            reason: format!("'{text}' is not {what}"),
        };
        match BaseType::of(var) {
            BaseType::Real => {
                let v = parse_real_start(md, var, &text).map_err(|reason| {
                    SimulateError::StartValue {
                        name: name.clone(),
                        reason,
                    }
                })?;
                inst.set_real(&name, v)?
            }
            BaseType::Integer | BaseType::Enumeration => {
                let v = text.trim().parse::<i32>().map_err(|_| bad("an integer"))?;
                inst.set_integer(&name, v)?
            }
            BaseType::Boolean => {
                // FMPy accepts the strings 'true' and 'false' in any case.
                let v = match text.trim().to_ascii_lowercase().as_str() {
                    "true" => true,
                    "false" => false,
                    _ => return Err(bad("true or false")),
                };
                inst.set_boolean(&name, v)?
            }
            BaseType::String => inst.set_string(&name, &text)?,
        }
    }
    *pending = keep;
    Ok(())
}

/// A Real start value as text: a number in the variable's unit, or a number followed by a
/// unit, which must be the variable's unit or one of its display units (converted as FMPy's
/// `apply_start_values` converts `(value, unit)` pairs: (v - offset) / factor, no offset for a
/// relative quantity). E.g. `40 mm` for a length in m, `3 deg` for an angle in rad.
pub fn parse_real_start(
    md: &ModelDescription,
    var: &modeldesc::ScalarVariable,
    text: &str,
) -> Result<f64, String> {
    let mut parts = text.split_whitespace();
    let (Some(number), unit, None) = (parts.next(), parts.next(), parts.next()) else {
        return Err(format!("'{text}' is not a number with an optional unit"));
    };
    let v: f64 = number
        .parse()
        .map_err(|_| format!("'{number}' is not a number"))?;
    let Some(unit) = unit else {
        return Ok(v);
    };
    let base = crate::real_unit(md, var);
    if base == Some(unit) {
        return Ok(v);
    }
    let Some(base) = base else {
        return Err(format!("the variable has no unit, but '{unit}' was given"));
    };
    let def = md.unit_definitions.iter().find(|u| u.name == base);
    let du = def.and_then(|d| d.display_units.iter().find(|d| d.name == unit));
    let Some(du) = du else {
        let known: Vec<&str> = def
            .map(|d| d.display_units.iter().map(|u| u.name.as_str()).collect())
            .unwrap_or_default();
        return Err(format!(
            "unit '{unit}' is neither the variable's unit '{base}' nor one of its display units ({})",
            if known.is_empty() { "none".to_string() } else { known.join(", ") }
        ));
    };
    let relative =
        matches!(&var.var_type, VariableType::Real { attrs, .. } if attrs.relative_quantity);
    Ok(if relative {
        v / du.factor
    } else {
        (v - du.offset) / du.factor
    })
}

/// Simulates one FMU with FMPy's Co-Simulation loop (`simulateCS`).
pub fn simulate(fmu: &Fmu, options: &SimulationOptions) -> Result<SimulationResult, SimulateError> {
    let md = fmu.model_description();
    let (start_time, stop_time, output_interval, tolerance) = resolve_experiment(md, options);
    for (what, value) in [("the start time", start_time), ("the stop time", stop_time)] {
        if !value.is_finite() {
            return Err(SimulateError::BadTime { what, value });
        }
    }
    if !(output_interval.is_finite() && output_interval > 0.0) {
        return Err(SimulateError::BadInterval {
            what: "the step size",
            value: output_interval,
        });
    }
    // The grid's points start + n h up to the stop time, each a row (before any FMU call).
    let grid_rows = ((stop_time - start_time) / output_interval).floor() + 1.0;
    if grid_rows > MAX_OUTPUT_ROWS as f64 {
        return Err(SimulateError::TooManyRows { rows: grid_rows });
    }
    let can_handle_variable_step_size = fmu
        .co_simulation()
        .can_handle_variable_communication_step_size;
    let input = match &options.input {
        Some(s) => Input::new(md, s)?,
        None => Input::default(),
    };
    for name in &input.missing_inputs {
        eprintln!("Warning: missing input for variable \"{name}\"");
    }
    let wanted = options
        .output
        .clone()
        .unwrap_or_else(|| default_outputs(md));
    let mut recorder = Recorder::new(md, &wanted)?;

    let mut inst = fmu.instantiate(&md.model_identifier_or_name(), options.instance.clone())?;
    let mut time = start_time;
    let mut pending = options.start_values.clone();

    inst.setup_experiment(tolerance, time, Some(stop_time))?;
    apply_start_values(md, &mut inst, &mut pending)?;
    inst.enter_initialization_mode()?;
    apply_start_values(md, &mut inst, &mut pending)?;
    // At initialization FMPy applies the inputs with after_event = False (left-hand values).
    input.apply(&mut inst, time, false)?;
    inst.exit_initialization_mode()?;
    if !pending.is_empty() {
        let names: Vec<&str> = pending.iter().map(|(n, _)| n.as_str()).collect();
        return Err(SimulateError::StartValuesNotSet {
            names: names.join(", "),
        });
    }

    recorder.sample(&mut inst, time)?;
    let mut n_steps: u64 = 0;
    loop {
        if time > stop_time || isclose(time, stop_time) {
            break;
        }
        // The grid is start + n * h (no accumulated sum), n counting regular points reached.
        let next_regular_point = start_time + (n_steps + 1) as f64 * output_interval;
        let mut next_communication_point = next_regular_point;
        let next_input_event_time = input.next_event(time);
        // An FMU that can vary its step stops at input events between grid points.
        if can_handle_variable_step_size
            && next_communication_point > next_input_event_time
            && !isclose(next_communication_point, next_input_event_time)
        {
            next_communication_point = next_input_event_time;
        }
        // Past the stop time: shorten the last step if the FMU allows, else stop before it.
        if next_communication_point > stop_time && !isclose(next_communication_point, stop_time) {
            if can_handle_variable_step_size {
                next_communication_point = stop_time;
            } else {
                break;
            }
        }
        let step_size = next_communication_point - time;
        // Inputs are applied at the start of the step, with right-hand values at events.
        input.apply(&mut inst, time, true)?;
        match inst.do_step(time, step_size) {
            Ok(_) => time = next_communication_point,
            Err(e) if e.status() == Some(Status::Discard) => {
                // fmi2GetBooleanStatus(fmi2Terminated) may itself return fmi2Discard (the
                // status is not available, FMI 2.0 section 4.2.3): then it did not ask.
                let terminated = match inst.terminated_status() {
                    Ok(t) => t,
                    Err(s) if s.status() == Some(Status::Discard) => false,
                    Err(s) => return Err(s.into()),
                };
                if terminated {
                    time = inst.last_successful_time()?;
                    recorder.sample(&mut inst, time)?;
                    break;
                }
                // FMPy would record the old time again and retry the same step forever.
                return Err(SimulateError::Discard { time, source: e });
            }
            Err(e) => return Err(e.into()),
        }
        recorder.sample(&mut inst, time)?;
        if isclose(time, next_regular_point) {
            n_steps += 1;
        }
    }
    inst.terminate()?;
    Ok(SimulationResult {
        names: recorder.names,
        rows: recorder.rows,
    })
}

/// Name used for the instance.
trait InstanceName {
    fn model_identifier_or_name(&self) -> String;
}

impl InstanceName for ModelDescription {
    fn model_identifier_or_name(&self) -> String {
        self.co_simulation
            .as_ref()
            .map(|c| c.model_identifier.clone())
            .unwrap_or_else(|| self.model_name.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Expected values below are worked by hand from FMPy 0.3.32's `Input.interpolate`.
    const T: [f64; 5] = [0.0, 1.0, 2.0, 2.0, 3.0];
    const V: [f64; 5] = [0.0, 10.0, 20.0, 50.0, 60.0];

    #[test]
    fn continuous_interpolates_and_holds_at_ends() {
        assert_eq!(interpolate_continuous(-1.0, &T, &V, true), 0.0);
        assert_eq!(interpolate_continuous(0.5, &T, &V, false), 5.0);
        assert_eq!(interpolate_continuous(2.5, &T, &V, false), 55.0);
        assert_eq!(interpolate_continuous(4.0, &T, &V, false), 60.0);
    }

    #[test]
    fn discontinuity_takes_left_before_and_right_after_the_event() {
        assert_eq!(interpolate_continuous(2.0, &T, &V, false), 20.0);
        assert_eq!(interpolate_continuous(2.0, &T, &V, true), 50.0);
        // within isclose (rel 1e-9) of the event time counts as the event
        assert_eq!(interpolate_continuous(2.0 - 1e-12, &T, &V, true), 50.0);
    }

    #[test]
    fn discrete_holds_the_previous_row_unless_after_event() {
        let t = [0.0, 1.0, 2.0];
        assert_eq!(discrete_index(0.0, &t, true), 0);
        assert_eq!(discrete_index(0.5, &t, false), 0);
        assert_eq!(discrete_index(1.0, &t, false), 0); // at a sample time: value before it
        assert_eq!(discrete_index(1.0, &t, true), 1);
        assert_eq!(discrete_index(5.0, &t, false), 2);
    }

    #[test]
    fn isclose_matches_python() {
        // math.isclose(0.30000000000000004, 0.3) is True; isclose(0.0, 1e-300) is False.
        assert!(isclose(0.1 + 0.2, 0.3));
        assert!(!isclose(0.0, 1e-300));
        assert!(isclose(f64::INFINITY, f64::INFINITY));
    }

    #[test]
    fn auto_interval_matches_fmpy() {
        // fmpy.util.auto_interval(1.0) == 0.002 (10**-3 = 0.001 gives 1000 samples -> *2);
        // auto_interval(10.0) == 0.02.
        assert!((auto_interval(1.0) - 0.002).abs() < 1e-15);
        assert!((auto_interval(10.0) - 0.02).abs() < 1e-14);
    }
}
