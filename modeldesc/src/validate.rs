//! Spec checks on a model description.
//!
//! [`validate`] runs every check and returns all violations, in a fixed order (document,
//! units and types, variables, model structure, default experiment). It mirrors what
//! `fmpy validate` (FMPy 0.3.32, `fmpy/validation.py` and the checks that
//! `fmpy/model_description.py` makes while reading) reports, plus rules of the FMI 2.0
//! specification that FMPy leaves to its XML schema or does not check. Each check says
//! where it comes from in a comment: "FMPy" for the ones FMPy makes, "spec" (with the
//! section) or "schema" for the rest.

use crate::model::*;
use std::collections::{HashMap, HashSet};

/// One violation of the FMI 2.0 rules, naming the variable or element at fault.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Violation {
    /// The variable name, or the element (e.g. `fmiModelDescription`, `Unit "m"`,
    /// `ModelStructure/Outputs`) at fault.
    pub subject: String,
    pub message: String,
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.subject, self.message)
    }
}

/// Every FMI 2.0 rule the description breaks; empty if it is valid.
pub fn validate(md: &ModelDescription) -> Vec<Violation> {
    let mut c = Checker {
        md,
        out: Vec::new(),
    };
    c.document();
    c.units_and_types();
    c.variables();
    c.model_structure();
    c.default_experiment();
    c.out
}

struct Checker<'a> {
    md: &'a ModelDescription,
    out: Vec<Violation>,
}

/// The three lists of ModelStructure, by element name.
const LISTS: [&str; 3] = ["Outputs", "Derivatives", "InitialUnknowns"];

impl<'a> Checker<'a> {
    fn report(&mut self, subject: impl Into<String>, message: impl Into<String>) {
        self.out.push(Violation {
            subject: subject.into(),
            message: message.into(),
        });
    }

    fn document(&mut self) {
        let md = self.md;
        let s = "fmiModelDescription";
        // FMPy: read_model_description refuses other versions; we read FMI 2.0 only.
        if md.fmi_version != "2.0" {
            self.report(
                s,
                format!("fmiVersion is \"{}\" but must be \"2.0\"", md.fmi_version),
            );
        }
        // Spec 2.2.1: an FMU implements at least one of the two interface types.
        if md.co_simulation.is_none() && !md.has_model_exchange {
            self.report(s, "has neither a CoSimulation nor a ModelExchange element");
        }
        // Spec 4.3.1: modelIdentifier prefixes the C function names and names the binary.
        if let Some(cs) = &md.co_simulation {
            if !is_c_identifier(&cs.model_identifier) {
                self.report(
                    "CoSimulation",
                    format!(
                        "modelIdentifier \"{}\" is not a valid C identifier",
                        cs.model_identifier
                    ),
                );
            }
        }
        // Schema: the two allowed values.
        if let Some(conv) = &md.variable_naming_convention {
            if conv != "flat" && conv != "structured" {
                self.report(
                    s,
                    format!("variableNamingConvention is \"{conv}\" but must be \"flat\" or \"structured\""),
                );
            }
        }
        // Schema: generationDateAndTime is an xs:dateTime.
        if let Some(dt) = &md.generation_date_and_time {
            if !is_xs_date_time(dt) {
                self.report(
                    s,
                    format!(
                        "generationDateAndTime \"{dt}\" is not an xs:dateTime such as \"2026-01-31T12:00:00Z\""
                    ),
                );
            }
        }
        // Schema: ModelVariables holds at least one ScalarVariable.
        if md.model_variables.is_empty() {
            self.report("ModelVariables", "must contain at least one ScalarVariable");
        }
    }

    fn units_and_types(&mut self) {
        let md = self.md;
        // Spec 2.2.2: unit names are unique in UnitDefinitions, display unit names in their unit.
        let mut seen = HashSet::new();
        for unit in &md.unit_definitions {
            let s = format!("Unit \"{}\"", unit.name);
            if !seen.insert(unit.name.as_str()) {
                self.report(&s, "is defined more than once in UnitDefinitions");
            }
            let mut dseen = HashSet::new();
            for d in &unit.display_units {
                if !dseen.insert(d.name.as_str()) {
                    self.report(
                        &s,
                        format!("defines display unit \"{}\" more than once", d.name),
                    );
                }
                // Spec 2.2.2: value_unit = (value_display - offset) / factor needs factor != 0.
                if d.factor == 0.0 || !d.factor.is_finite() {
                    self.report(
                        &s,
                        format!("display unit \"{}\" has factor {}", d.name, d.factor),
                    );
                }
            }
        }

        // Spec 2.2.3: SimpleType names are unique and differ from all variable names.
        let var_names: HashSet<&str> = md.model_variables.iter().map(|v| v.name.as_str()).collect();
        let mut seen = HashSet::new();
        for t in &md.type_definitions {
            let s = format!("SimpleType \"{}\"", t.name);
            if !seen.insert(t.name.as_str()) {
                self.report(&s, "is defined more than once in TypeDefinitions");
            }
            if var_names.contains(t.name.as_str()) {
                self.report(&s, "has the same name as a variable");
            }
            match &t.kind {
                TypeKind::Real(r) => {
                    // FMPy checks the units of variables; the type's unit is checked here too.
                    self.check_units(&s, r.unit.as_deref(), r.display_unit.as_deref());
                    self.check_range(&s, r.min, r.max, None);
                }
                TypeKind::Integer(i) => self.check_range(&s, i.min, i.max, None),
                TypeKind::Enumeration { items, .. } => {
                    // Schema: at least one Item. Spec 2.2.3: item values are unique.
                    if items.is_empty() {
                        self.report(&s, "Enumeration has no Item");
                    }
                    let mut values = HashSet::new();
                    let mut names = HashSet::new();
                    for item in items {
                        if !values.insert(item.value) {
                            self.report(
                                &s,
                                format!(
                                    "Enumeration value {} is used by more than one Item",
                                    item.value
                                ),
                            );
                        }
                        if !names.insert(item.name.as_str()) {
                            self.report(
                                &s,
                                format!("Enumeration Item name \"{}\" is not unique", item.name),
                            );
                        }
                    }
                }
                TypeKind::Boolean | TypeKind::String => {}
            }
        }
    }

    /// FMPy: a unit must be defined in UnitDefinitions, a display unit among the display
    /// units of that unit.
    fn check_units(&mut self, subject: &str, unit: Option<&str>, display_unit: Option<&str>) {
        let md = self.md;
        match (unit, display_unit) {
            (Some(u), du) => match md.unit(u) {
                None => self.report(
                    subject,
                    format!("unit \"{u}\" is not defined in UnitDefinitions"),
                ),
                Some(def) => {
                    if let Some(du) = du {
                        if def.display_unit(du).is_none() {
                            self.report(
                                subject,
                                format!("display unit \"{du}\" is not defined for unit \"{u}\""),
                            );
                        }
                    }
                }
            },
            // (FMPy crashes with a KeyError here.)
            (None, Some(du)) => {
                self.report(subject, format!("has display unit \"{du}\" but no unit"));
            }
            (None, None) => {}
        }
    }

    /// min <= max and min <= start <= max (spec 2.2.7, attribute `start`).
    fn check_range<T: PartialOrd + std::fmt::Display + Copy>(
        &mut self,
        subject: &str,
        min: Option<T>,
        max: Option<T>,
        start: Option<T>,
    ) {
        if let (Some(lo), Some(hi)) = (min, max) {
            if lo > hi {
                self.report(subject, format!("min={lo} is greater than max={hi}"));
                return;
            }
        }
        if let Some(x) = start {
            if let Some(lo) = min {
                if x < lo {
                    self.report(subject, format!("start={x} is less than min={lo}"));
                }
            }
            if let Some(hi) = max {
                if x > hi {
                    self.report(subject, format!("start={x} is greater than max={hi}"));
                }
            }
        }
    }

    fn variables(&mut self) {
        let md = self.md;
        let n = md.model_variables.len();

        // FMPy: variable names are unique (FMI 2.0 spec p. 45).
        let mut first_index: HashMap<&str, usize> = HashMap::new();
        for (i, v) in md.model_variables.iter().enumerate() {
            if let Some(&j) = first_index.get(v.name.as_str()) {
                self.report(
                    &v.name,
                    format!(
                        "variable name is not unique (variables {} and {} have it)",
                        j + 1,
                        i + 1
                    ),
                );
            } else {
                first_index.insert(&v.name, i);
            }
        }

        // FMPy (_validate_variable_names): the naming convention.
        let structured = md.variable_naming_convention.as_deref() == Some("structured");
        for v in &md.model_variables {
            if structured {
                if !is_structured_name(&v.name) {
                    self.report(
                        &v.name,
                        "is not a legal variable name for variableNamingConvention=\"structured\"",
                    );
                }
            } else {
                for (c, what) in [
                    ('\r', "carriage return"),
                    ('\n', "line feed"),
                    ('\t', "tab"),
                ] {
                    if v.name.contains(c) {
                        self.report(
                            &v.name,
                            format!("variable name contains an illegal {what} character"),
                        );
                    }
                }
            }
        }

        // Spec 2.2.7: at most one variable is independent, and it is a Real.
        let independents: Vec<&ScalarVariable> =
            md.variables_with(Causality::Independent).collect();
        if independents.len() > 1 {
            for v in &independents[1..] {
                self.report(
                    &v.name,
                    "is a second variable with causality=\"independent\"; at most one is allowed",
                );
            }
        }

        for v in &md.model_variables {
            let s = v.name.as_str();
            let type_name = v.var_type.type_name();

            // FMPy: only Reals may be continuous.
            if v.variability == Variability::Continuous && type_name != "Real" {
                self.report(
                    s,
                    format!("is of type {type_name} and must not have variability=\"continuous\""),
                );
            }
            if v.causality == Causality::Independent && type_name != "Real" {
                self.report(
                    s,
                    format!("has causality=\"independent\" but is of type {type_name}, not Real"),
                );
            }

            // FMPy: legal combinations of causality, variability and initial (spec 2.2.7 table).
            let pair_legal = Initial::default_for(v.causality, v.variability).is_some();
            if !pair_legal {
                self.report(
                    s,
                    format!(
                        "the combination causality=\"{}\" and variability=\"{}\" is not allowed",
                        v.causality, v.variability
                    ),
                );
            } else if let Some(initial) = v.initial {
                if !Initial::allowed_for(v.causality, v.variability).contains(&initial) {
                    self.report(
                        s,
                        format!(
                            "initial=\"{initial}\" is not allowed with causality=\"{}\" and variability=\"{}\"",
                            v.causality, v.variability
                        ),
                    );
                }
            }

            // FMPy: start values required (spec p. 53) ...
            let initial = v.effective_initial();
            let has_start = v.var_type.has_start();
            if !has_start && pair_legal {
                if v.causality == Causality::Input {
                    self.report(s, "has causality=\"input\" but no start value");
                } else if let Some(i @ (Initial::Exact | Initial::Approx)) = initial {
                    self.report(s, format!("has initial=\"{i}\" but no start value"));
                }
            }
            // ... and forbidden (spec 2.0.2 p. 49).
            if has_start {
                if initial == Some(Initial::Calculated) {
                    self.report(s, "has initial=\"calculated\" but provides a start value");
                }
                if v.causality == Causality::Independent {
                    self.report(
                        s,
                        "has causality=\"independent\" but provides a start value",
                    );
                }
            }

            self.variable_type(v, n);
        }
    }

    /// Checks of the typed part: declared type, units, ranges, derivative.
    fn variable_type(&mut self, v: &ScalarVariable, n: usize) {
        let md = self.md;
        let s = v.name.as_str();
        let type_name = v.var_type.type_name();

        // FMPy: the declared type must exist. Spec 2.2.3: and be of the same base type.
        let declared = match v.var_type.declared_type() {
            None => None,
            Some(name) => match md.simple_type(name) {
                None => {
                    self.report(
                        s,
                        format!("declaredType \"{name}\" is not defined in TypeDefinitions"),
                    );
                    None
                }
                Some(t) if t.kind.type_name() != type_name => {
                    self.report(
                        s,
                        format!(
                            "is of type {type_name} but its declaredType \"{name}\" is of type {}",
                            t.kind.type_name()
                        ),
                    );
                    None
                }
                Some(t) => Some(&t.kind),
            },
        };

        match &v.var_type {
            VariableType::Real {
                attrs,
                start,
                derivative,
                reinit,
                ..
            } => {
                // Spec 2.2.7: "reinit: Only for ModelExchange (if only CoSimulation FMU, this
                // attribute must not be present)".
                if *reinit && !md.has_model_exchange {
                    self.report(
                        s,
                        "has reinit=\"true\", which only a Model Exchange FMU may use",
                    );
                }
                let base = match declared {
                    Some(TypeKind::Real(r)) => Some(r),
                    _ => None,
                };
                // FMPy: the variable's unit (or its type's) and display unit are defined.
                // A unit given on the type was already checked with the type.
                let unit = attrs
                    .unit
                    .as_deref()
                    .or(base.and_then(|b| b.unit.as_deref()));
                let display = attrs.display_unit.as_deref();
                if attrs.unit.is_some() || display.is_some() {
                    self.check_units(s, unit, display);
                }
                // Variable attributes override those of the declared type (spec 2.2.3).
                let min = attrs.min.or(base.and_then(|b| b.min));
                let max = attrs.max.or(base.and_then(|b| b.max));
                self.check_range(s, min, max, *start);

                // FMPy: derivative refers to an existing variable. Spec 2.2.7: to a Real other
                // than the variable itself.
                if let Some(d) = *derivative {
                    match md.variable_at(d) {
                        None => self.report(
                            s,
                            format!(
                                "derivative=\"{d}\" does not refer to a variable (there are {n})"
                            ),
                        ),
                        Some(state) if state.var_type.type_name() != "Real" => self.report(
                            s,
                            format!(
                                "derivative=\"{d}\" refers to \"{}\", which is not a Real",
                                state.name
                            ),
                        ),
                        Some(state) if std::ptr::eq(state, v) => self.report(
                            s,
                            format!("derivative=\"{d}\" refers to the variable itself"),
                        ),
                        Some(_) => {}
                    }
                }
            }
            VariableType::Integer { attrs, start, .. } => {
                let base = match declared {
                    Some(TypeKind::Integer(i)) => Some(i),
                    _ => None,
                };
                let min = attrs.min.or(base.and_then(|b| b.min));
                let max = attrs.max.or(base.and_then(|b| b.max));
                self.check_range(s, min, max, *start);
            }
            VariableType::Enumeration {
                min, max, start, ..
            } => {
                let items = match declared {
                    Some(TypeKind::Enumeration { items, .. }) => Some(items),
                    _ => None,
                };
                // Spec 2.2.3: min/max default to the smallest/largest item value.
                let lo = min.or(items.and_then(|it| it.iter().map(|i| i.value).min()));
                let hi = max.or(items.and_then(|it| it.iter().map(|i| i.value).max()));
                self.check_range(s, lo, hi, *start);
                if let (Some(x), Some(items)) = (start, items) {
                    if !items.iter().any(|i| i.value == *x) {
                        self.report(
                            s,
                            format!("start={x} is not the value of an Item of its Enumeration"),
                        );
                    }
                }
            }
            VariableType::Boolean { .. } | VariableType::String { .. } => {}
        }
    }

    fn model_structure(&mut self) {
        let md = self.md;
        let ms = &md.model_structure;
        let n = md.model_variables.len();
        let lists: [&Vec<Unknown>; 3] = [&ms.outputs, &ms.derivatives, &ms.initial_unknowns];

        // Indices must refer to variables (FMPy fails with an IndexError otherwise).
        for (name, list) in LISTS.iter().zip(lists) {
            let element = format!("ModelStructure/{name}");
            for u in list {
                let Some(v) = md.variable_at(u.index) else {
                    self.report(
                        &element,
                        format!(
                            "Unknown index=\"{}\" does not refer to a variable (there are {n})",
                            u.index
                        ),
                    );
                    continue;
                };
                for &d in u.dependencies.iter().flatten() {
                    if md.variable_at(d).is_none() {
                        self.report(
                            &v.name,
                            format!("dependency {d} in {element} does not refer to a variable (there are {n})"),
                        );
                    }
                }
                // FMPy: dependencies and dependenciesKind come together and have equal length.
                match (&u.dependencies, &u.dependencies_kind) {
                    (None, Some(_)) => self.report(
                        &v.name,
                        format!("in {element}, dependenciesKind is given without dependencies"),
                    ),
                    (Some(d), Some(k)) if d.len() != k.len() => self.report(
                        &v.name,
                        format!(
                            "in {element}, dependencies has {} entries but dependenciesKind has {}",
                            d.len(),
                            k.len()
                        ),
                    ),
                    _ => {}
                }
                // Schema: the allowed kinds.
                for k in u.dependencies_kind.iter().flatten() {
                    if !matches!(
                        k.as_str(),
                        "dependent" | "constant" | "fixed" | "tunable" | "discrete"
                    ) {
                        self.report(
                            &v.name,
                            format!("in {element}, dependenciesKind \"{k}\" is not allowed"),
                        );
                    }
                }
            }
            // Each variable once per list; listed in ModelVariables order (spec 2.2.8: "ordered
            // list"; for InitialUnknowns the order by index is explicit).
            let mut seen = HashSet::new();
            for u in list.iter().filter(|u| md.variable_at(u.index).is_some()) {
                if !seen.insert(u.index) {
                    let v = md.variable_at(u.index).expect("filtered");
                    self.report(&v.name, format!("is listed more than once in {element}"));
                }
            }
            for pair in list.windows(2) {
                if pair[1].index < pair[0].index {
                    let name_of = |i: u32| md.variable_at(i).map_or("?", |v| v.name.as_str());
                    self.report(
                        &element,
                        format!(
                            "is not in ModelVariables order: \"{}\" (index {}) is listed before \"{}\" (index {})",
                            name_of(pair[0].index),
                            pair[0].index,
                            name_of(pair[1].index),
                            pair[1].index
                        ),
                    );
                    break;
                }
            }
        }

        // FMPy: Outputs has exactly one entry for each variable with causality="output".
        let listed: HashSet<u32> = ms.outputs.iter().map(|u| u.index).collect();
        for (i, v) in md.model_variables.iter().enumerate() {
            let index = i as u32 + 1;
            if v.causality == Causality::Output && !listed.contains(&index) {
                self.report(
                    &v.name,
                    "has causality=\"output\" but is not listed in ModelStructure/Outputs",
                );
            }
            if v.causality != Causality::Output && listed.contains(&index) {
                self.report(
                    &v.name,
                    format!(
                        "is listed in ModelStructure/Outputs but has causality=\"{}\"",
                        v.causality
                    ),
                );
            }
        }

        // FMPy: each state derivative has the attribute "derivative". Spec 2.2.8: and is a
        // continuous Real.
        for u in &ms.derivatives {
            let Some(v) = md.variable_at(u.index) else {
                continue;
            };
            match &v.var_type {
                VariableType::Real {
                    derivative: None, ..
                } => self.report(
                    &v.name,
                    "is listed in ModelStructure/Derivatives but has no attribute \"derivative\"",
                ),
                VariableType::Real { .. } => {}
                other => self.report(
                    &v.name,
                    format!(
                        "is listed in ModelStructure/Derivatives but is of type {}",
                        other.type_name()
                    ),
                ),
            }
        }

        // FMPy: InitialUnknowns is exactly the set of spec 2.2.8: (1) outputs with
        // initial="approx" or "calculated", (2) calculated parameters, (3) states and state
        // derivatives (from Derivatives) with initial="approx" or "calculated".
        let unknown_initial = |v: &ScalarVariable| {
            matches!(
                v.effective_initial(),
                Some(Initial::Approx | Initial::Calculated)
            )
        };
        let mut expected: Vec<(u32, &'static str)> = Vec::new();
        for (i, v) in md.model_variables.iter().enumerate() {
            let index = i as u32 + 1;
            if v.causality == Causality::Output && unknown_initial(v) {
                expected.push((index, "an output with initial=\"approx\" or \"calculated\""));
            } else if v.causality == Causality::CalculatedParameter {
                expected.push((index, "a calculated parameter"));
            }
        }
        for u in &ms.derivatives {
            let Some(der) = md.variable_at(u.index) else {
                continue;
            };
            if unknown_initial(der) {
                expected.push((
                    u.index,
                    "a state derivative with initial=\"approx\" or \"calculated\"",
                ));
            }
            if let VariableType::Real {
                derivative: Some(si),
                ..
            } = der.var_type
            {
                if md.variable_at(si).is_some_and(unknown_initial) {
                    expected.push((
                        si,
                        "a continuous state with initial=\"approx\" or \"calculated\"",
                    ));
                }
            }
        }
        let actual: HashSet<u32> = ms.initial_unknowns.iter().map(|u| u.index).collect();
        let mut reported = HashSet::new();
        for (index, why) in &expected {
            if !actual.contains(index) && reported.insert(*index) {
                let v = md.variable_at(*index).expect("expected indices are valid");
                self.report(
                    &v.name,
                    format!("is {why} but is not listed in ModelStructure/InitialUnknowns"),
                );
            }
        }
        let expected: HashSet<u32> = expected.iter().map(|(i, _)| *i).collect();
        let mut reported = HashSet::new();
        for u in &ms.initial_unknowns {
            let Some(v) = md.variable_at(u.index) else {
                continue;
            };
            if !expected.contains(&u.index) && reported.insert(u.index) {
                self.report(
                    &v.name,
                    "is listed in ModelStructure/InitialUnknowns but is not an initial unknown \
                     (only outputs and states/derivatives with initial=\"approx\" or \"calculated\" \
                     and calculated parameters are)",
                );
            }
        }
    }

    fn default_experiment(&mut self) {
        let Some(de) = &self.md.default_experiment else {
            return;
        };
        let s = "DefaultExperiment";
        // Not FMPy: values a master cannot use.
        if let (Some(t0), Some(t1)) = (de.start_time, de.stop_time) {
            if t1 < t0 {
                self.report(s, format!("stopTime={t1} is before startTime={t0}"));
            }
        }
        if let Some(h) = de.step_size {
            if h <= 0.0 || !h.is_finite() {
                self.report(s, format!("stepSize={h} is not a positive number"));
            }
        }
        if let Some(tol) = de.tolerance {
            if tol <= 0.0 || !tol.is_finite() {
                self.report(s, format!("tolerance={tol} is not a positive number"));
            }
        }
    }
}

/// `[A-Za-z_][A-Za-z0-9_]*`
fn is_c_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// xs:dateTime: `YYYY-MM-DDThh:mm:ss(.s+)?(Z|(+|-)hh:mm)?`, with field ranges checked
/// (not the day against the month's length).
fn is_xs_date_time(s: &str) -> bool {
    let s = s.strip_prefix('-').unwrap_or(s);
    let Some((date, time)) = s.split_once('T') else {
        return false;
    };
    let d: Vec<&str> = date.split('-').collect();
    let digits = |x: &str, n: usize| x.len() == n && x.bytes().all(|b| b.is_ascii_digit());
    let in_range =
        |x: &str, lo: u32, hi: u32| x.parse::<u32>().is_ok_and(|v| (lo..=hi).contains(&v));
    if d.len() != 3
        || d[0].len() < 4
        || !d[0].bytes().all(|b| b.is_ascii_digit())
        || !digits(d[1], 2)
        || !in_range(d[1], 1, 12)
        || !digits(d[2], 2)
        || !in_range(d[2], 1, 31)
    {
        return false;
    }
    // Split off the time zone.
    let (clock, zone) = if let Some(c) = time.strip_suffix('Z') {
        (c, None)
    } else if let Some(p) = time.rfind(['+', '-']) {
        (&time[..p], Some(&time[p + 1..]))
    } else {
        (time, None)
    };
    if let Some(z) = zone {
        let Some((h, m)) = z.split_once(':') else {
            return false;
        };
        if !digits(h, 2) || !digits(m, 2) || !in_range(h, 0, 14) || !in_range(m, 0, 59) {
            return false;
        }
    }
    let (hms, frac) = match clock.split_once('.') {
        Some((a, f)) => (a, Some(f)),
        None => (clock, None),
    };
    if let Some(f) = frac {
        if f.is_empty() || !f.bytes().all(|b| b.is_ascii_digit()) {
            return false;
        }
    }
    let t: Vec<&str> = hms.split(':').collect();
    t.len() == 3
        && t.iter().all(|x| digits(x, 2))
        && in_range(t[0], 0, 24)
        && in_range(t[1], 0, 59)
        && in_range(t[2], 0, 59)
}

/// The EBNF of FMI 2.0 section 2.2.9 for variableNamingConvention="structured", as FMPy
/// encodes it:
///
/// ```text
/// name         = identifier | "der(" identifier ["," unsignedInteger] ")"
/// identifier   = B-name [arrayIndices] {"." B-name [arrayIndices]}
/// B-name       = nondigit {digit | nondigit} | Q-name
/// Q-name       = "'" (Q-char | escape) {Q-char | escape} "'"
/// arrayIndices = "[" unsignedInteger {"," unsignedInteger} "]"
/// ```
fn is_structured_name(name: &str) -> bool {
    let b = name.as_bytes();
    if let Some(inner) = name.strip_prefix("der(").and_then(|r| r.strip_suffix(')')) {
        let ib = inner.as_bytes();
        let mut p = 0;
        if identifier(ib, &mut p) {
            if p == ib.len() {
                return true;
            }
            if ib[p] == b',' {
                p += 1;
                if unsigned(ib, &mut p) && p == ib.len() {
                    return true;
                }
            }
        }
    }
    let mut p = 0;
    identifier(b, &mut p) && p == b.len()
}

fn identifier(b: &[u8], p: &mut usize) -> bool {
    loop {
        if !b_name(b, p) {
            return false;
        }
        if b.get(*p) == Some(&b'[') && !array_indices(b, p) {
            return false;
        }
        if b.get(*p) == Some(&b'.') {
            *p += 1;
        } else {
            return true;
        }
    }
}

fn b_name(b: &[u8], p: &mut usize) -> bool {
    let nondigit = |c: u8| c == b'_' || c.is_ascii_alphabetic();
    match b.get(*p) {
        Some(&c) if nondigit(c) => {
            *p += 1;
            while b
                .get(*p)
                .is_some_and(|&c| nondigit(c) || c.is_ascii_digit())
            {
                *p += 1;
            }
            true
        }
        Some(b'\'') => {
            let start = *p;
            *p += 1;
            let mut count = 0;
            loop {
                match b.get(*p) {
                    Some(b'\'') if count > 0 => {
                        *p += 1;
                        return true;
                    }
                    Some(b'\\') => match b.get(*p + 1) {
                        Some(
                            b'\'' | b'"' | b'?' | b'\\' | b'a' | b'b' | b'f' | b'n' | b'r' | b't'
                            | b'v',
                        ) => {
                            *p += 2;
                            count += 1;
                        }
                        _ => break,
                    },
                    Some(&c)
                        if c.is_ascii_alphanumeric()
                            || b"_!#$%&()*+,-./:;<>=?@[]^{}|~ ".contains(&c) =>
                    {
                        *p += 1;
                        count += 1;
                    }
                    _ => break,
                }
            }
            *p = start;
            false
        }
        _ => false,
    }
}

fn array_indices(b: &[u8], p: &mut usize) -> bool {
    *p += 1; // '['
    loop {
        if !unsigned(b, p) {
            return false;
        }
        match b.get(*p) {
            Some(b',') => *p += 1,
            Some(b']') => {
                *p += 1;
                return true;
            }
            _ => return false,
        }
    }
}

fn unsigned(b: &[u8], p: &mut usize) -> bool {
    let start = *p;
    while b.get(*p).is_some_and(u8::is_ascii_digit) {
        *p += 1;
    }
    *p > start
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{fmpy_python, run_fmpy};

    const VENDOR: &str = include_str!("../tests/fixtures/vendor_bouncing_ball.xml");
    const DAHLQUIST: &str = include_str!("../tests/fixtures/dahlquist.xml");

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

    fn real_mut(
        v: &mut ScalarVariable,
    ) -> (&mut RealAttributes, &mut Option<f64>, &mut Option<u32>) {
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
}
