//! The data model. Field names follow the FMI 2.0 attribute names in snake case.

/// `fmiModelDescription`, the root element.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ModelDescription {
    pub fmi_version: String,
    pub model_name: String,
    pub guid: String,
    pub description: Option<String>,
    pub author: Option<String>,
    pub version: Option<String>,
    pub copyright: Option<String>,
    pub license: Option<String>,
    pub generation_tool: Option<String>,
    pub generation_date_and_time: Option<String>,
    pub variable_naming_convention: Option<String>,
    pub number_of_event_indicators: Option<u32>,
    /// `CoSimulation` element, if present.
    pub co_simulation: Option<CoSimulation>,
    /// Whether a `ModelExchange` element is present (its content is not modelled).
    pub has_model_exchange: bool,
    pub unit_definitions: Vec<Unit>,
    pub type_definitions: Vec<SimpleType>,
    pub log_categories: Vec<LogCategory>,
    pub default_experiment: Option<DefaultExperiment>,
    pub model_variables: Vec<ScalarVariable>,
    pub model_structure: ModelStructure,
}

/// `CoSimulation` capability flags (FMI 2.0 section 4.3.1).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CoSimulation {
    pub model_identifier: String,
    pub needs_execution_tool: bool,
    pub can_handle_variable_communication_step_size: bool,
    pub can_interpolate_inputs: bool,
    pub max_output_derivative_order: u32,
    pub can_run_asynchronuously: bool,
    pub can_be_instantiated_only_once_per_process: bool,
    pub can_not_use_memory_management_functions: bool,
    pub can_get_and_set_fmu_state: bool,
    pub can_serialize_fmu_state: bool,
    pub provides_directional_derivative: bool,
}

/// `Unit` with its SI base-unit exponents and display units.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Unit {
    pub name: String,
    pub base_unit: Option<BaseUnit>,
    pub display_units: Vec<DisplayUnit>,
}

/// `BaseUnit`: exponents of the SI base units, plus factor and offset.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseUnit {
    pub kg: i32,
    pub m: i32,
    pub s: i32,
    pub a: i32,
    pub k: i32,
    pub mol: i32,
    pub cd: i32,
    pub rad: i32,
    pub factor: f64,
    pub offset: f64,
}

impl Default for BaseUnit {
    fn default() -> Self {
        BaseUnit {
            kg: 0,
            m: 0,
            s: 0,
            a: 0,
            k: 0,
            mol: 0,
            cd: 0,
            rad: 0,
            factor: 1.0,
            offset: 0.0,
        }
    }
}

/// `DisplayUnit`: value_display = factor * value_unit + offset.
#[derive(Debug, Clone, PartialEq)]
pub struct DisplayUnit {
    pub name: String,
    pub factor: f64,
    pub offset: f64,
}

/// `SimpleType` of `TypeDefinitions`.
#[derive(Debug, Clone, PartialEq)]
pub struct SimpleType {
    pub name: String,
    pub description: Option<String>,
    pub kind: TypeKind,
}

/// The attributes a type definition (or a variable) carries, by base type.
#[derive(Debug, Clone, PartialEq)]
pub enum TypeKind {
    Real(RealAttributes),
    Integer(IntegerAttributes),
    Boolean,
    String,
    Enumeration {
        quantity: Option<String>,
        items: Vec<EnumItem>,
    },
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct RealAttributes {
    pub quantity: Option<String>,
    pub unit: Option<String>,
    pub display_unit: Option<String>,
    pub relative_quantity: bool,
    pub min: Option<f64>,
    pub max: Option<f64>,
    pub nominal: Option<f64>,
    pub unbounded: bool,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct IntegerAttributes {
    pub quantity: Option<String>,
    pub min: Option<i32>,
    pub max: Option<i32>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct EnumItem {
    pub name: String,
    pub value: i32,
    pub description: Option<String>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct LogCategory {
    pub name: String,
    pub description: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct DefaultExperiment {
    pub start_time: Option<f64>,
    pub stop_time: Option<f64>,
    pub tolerance: Option<f64>,
    pub step_size: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Causality {
    Parameter,
    CalculatedParameter,
    Input,
    Output,
    Local,
    Independent,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Variability {
    Constant,
    Fixed,
    Tunable,
    Discrete,
    Continuous,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Initial {
    Exact,
    Approx,
    Calculated,
}

/// The typed part of a `ScalarVariable`: which of Real/Integer/Boolean/String/Enumeration,
/// with its attributes and start value.
#[derive(Debug, Clone, PartialEq)]
pub enum VariableType {
    Real {
        attrs: RealAttributes,
        declared_type: Option<String>,
        start: Option<f64>,
        derivative: Option<u32>,
        reinit: bool,
    },
    Integer {
        attrs: IntegerAttributes,
        declared_type: Option<String>,
        start: Option<i32>,
    },
    Boolean {
        declared_type: Option<String>,
        start: Option<bool>,
    },
    String {
        declared_type: Option<String>,
        start: Option<String>,
    },
    Enumeration {
        declared_type: String,
        quantity: Option<String>,
        min: Option<i32>,
        max: Option<i32>,
        start: Option<i32>,
    },
}

/// `ScalarVariable`.
#[derive(Debug, Clone, PartialEq)]
pub struct ScalarVariable {
    pub name: String,
    pub value_reference: u32,
    pub description: Option<String>,
    pub causality: Causality,
    pub variability: Variability,
    pub initial: Option<Initial>,
    pub can_handle_multiple_set_per_time_instant: Option<bool>,
    pub var_type: VariableType,
}

/// One `Unknown` of `ModelStructure`: a 1-based index into `model_variables`, and
/// the 1-based indices it depends on (`None`: dependencies not given, i.e. all).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Unknown {
    pub index: u32,
    pub dependencies: Option<Vec<u32>>,
    pub dependencies_kind: Option<Vec<String>>,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct ModelStructure {
    pub outputs: Vec<Unknown>,
    pub derivatives: Vec<Unknown>,
    pub initial_unknowns: Vec<Unknown>,
}

// ---------------------------------------------------------------------------------------
// Attribute spellings and spec defaults.
// ---------------------------------------------------------------------------------------

impl Causality {
    /// All values, in the order of the FMI 2.0 schema.
    pub const ALL: [Causality; 6] = [
        Causality::Parameter,
        Causality::CalculatedParameter,
        Causality::Input,
        Causality::Output,
        Causality::Local,
        Causality::Independent,
    ];

    /// The attribute value as written in modelDescription.xml.
    pub fn as_str(self) -> &'static str {
        match self {
            Causality::Parameter => "parameter",
            Causality::CalculatedParameter => "calculatedParameter",
            Causality::Input => "input",
            Causality::Output => "output",
            Causality::Local => "local",
            Causality::Independent => "independent",
        }
    }

    /// Parses the attribute value; `None` for anything the FMI 2.0 schema does not allow.
    pub fn from_fmi(s: &str) -> Option<Causality> {
        Causality::ALL.into_iter().find(|c| c.as_str() == s)
    }
}

impl Default for Causality {
    /// FMI 2.0 section 2.2.7: `causality` defaults to "local".
    fn default() -> Self {
        Causality::Local
    }
}

impl std::fmt::Display for Causality {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Variability {
    /// All values, in the order of the FMI 2.0 schema.
    pub const ALL: [Variability; 5] = [
        Variability::Constant,
        Variability::Fixed,
        Variability::Tunable,
        Variability::Discrete,
        Variability::Continuous,
    ];

    /// The attribute value as written in modelDescription.xml.
    pub fn as_str(self) -> &'static str {
        match self {
            Variability::Constant => "constant",
            Variability::Fixed => "fixed",
            Variability::Tunable => "tunable",
            Variability::Discrete => "discrete",
            Variability::Continuous => "continuous",
        }
    }

    /// Parses the attribute value; `None` for anything the FMI 2.0 schema does not allow.
    pub fn from_fmi(s: &str) -> Option<Variability> {
        Variability::ALL.into_iter().find(|v| v.as_str() == s)
    }
}

impl Default for Variability {
    /// FMI 2.0 section 2.2.7: `variability` defaults to "continuous".
    fn default() -> Self {
        Variability::Continuous
    }
}

impl std::fmt::Display for Variability {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Initial {
    /// All values, in the order of the FMI 2.0 schema.
    pub const ALL: [Initial; 3] = [Initial::Exact, Initial::Approx, Initial::Calculated];

    /// The attribute value as written in modelDescription.xml.
    pub fn as_str(self) -> &'static str {
        match self {
            Initial::Exact => "exact",
            Initial::Approx => "approx",
            Initial::Calculated => "calculated",
        }
    }

    /// Parses the attribute value; `None` for anything the FMI 2.0 schema does not allow.
    pub fn from_fmi(s: &str) -> Option<Initial> {
        Initial::ALL.into_iter().find(|i| i.as_str() == s)
    }

    /// The default of `initial` when the attribute is absent, from the table in FMI 2.0
    /// section 2.2.7 (p. 50). The outer `None` means the causality/variability pair is not
    /// allowed at all; `Some(None)` means the pair is allowed but takes no `initial`
    /// (only causality="independent").
    ///
    /// Inputs get `exact`, as FMPy does: the spec forbids the attribute on inputs but
    /// requires their start value, which is what "exact" means for the other checks.
    pub fn default_for(causality: Causality, variability: Variability) -> Option<Option<Initial>> {
        use Causality as C;
        use Variability as V;
        match (variability, causality) {
            (V::Constant, C::Output | C::Local) => Some(Some(Initial::Exact)),
            (V::Fixed | V::Tunable, C::Parameter) => Some(Some(Initial::Exact)),
            (V::Fixed | V::Tunable, C::CalculatedParameter | C::Local) => {
                Some(Some(Initial::Calculated))
            }
            (V::Discrete | V::Continuous, C::Input) => Some(Some(Initial::Exact)),
            (V::Discrete | V::Continuous, C::Output | C::Local) => Some(Some(Initial::Calculated)),
            (V::Continuous, C::Independent) => Some(None),
            _ => None,
        }
    }

    /// The values of `initial` that may be given explicitly for a causality/variability
    /// pair (FMI 2.0 section 2.2.7, cases A to E of the table; the same set FMPy 0.3.32
    /// accepts in `validation.py`). Empty for pairs that are not allowed, and for
    /// causality="independent", which takes no `initial`.
    pub fn allowed_for(causality: Causality, variability: Variability) -> &'static [Initial] {
        use Causality as C;
        use Initial as I;
        use Variability as V;
        match (variability, causality) {
            (V::Constant, C::Output | C::Local) => &[I::Exact],
            (V::Fixed | V::Tunable, C::Parameter) => &[I::Exact],
            (V::Fixed | V::Tunable, C::CalculatedParameter | C::Local) => {
                &[I::Calculated, I::Approx]
            }
            (V::Discrete | V::Continuous, C::Input) => &[I::Exact],
            (V::Discrete | V::Continuous, C::Output | C::Local) => {
                &[I::Calculated, I::Exact, I::Approx]
            }
            _ => &[],
        }
    }
}

impl std::fmt::Display for Initial {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

// ---------------------------------------------------------------------------------------
// Units.
// ---------------------------------------------------------------------------------------

impl Unit {
    /// A unit with no base-unit definition and no display units.
    pub fn new(name: impl Into<String>) -> Unit {
        Unit {
            name: name.into(),
            base_unit: None,
            display_units: Vec::new(),
        }
    }

    /// The display unit called `name`, if this unit defines it.
    pub fn display_unit(&self, name: &str) -> Option<&DisplayUnit> {
        self.display_units.iter().find(|d| d.name == name)
    }
}

impl BaseUnit {
    /// A value in this unit expressed in the SI base units:
    /// value_SI = factor * value_unit + offset (FMI 2.0 section 2.2.2).
    pub fn to_si(&self, value: f64) -> f64 {
        self.factor * value + self.offset
    }

    /// Inverse of [`BaseUnit::to_si`].
    pub fn from_si(&self, value_si: f64) -> f64 {
        (value_si - self.offset) / self.factor
    }
}

impl DisplayUnit {
    /// A display unit without offset, e.g. `DisplayUnit::new("deg", 57.29577951308232)` for rad.
    pub fn new(name: impl Into<String>, factor: f64) -> DisplayUnit {
        DisplayUnit {
            name: name.into(),
            factor,
            offset: 0.0,
        }
    }

    /// A value of the unit shown in this display unit:
    /// value_display = factor * value_unit + offset (FMI 2.0 section 2.2.2).
    pub fn to_display(&self, value: f64) -> f64 {
        self.factor * value + self.offset
    }

    /// Inverse of [`DisplayUnit::to_display`].
    pub fn from_display(&self, value_display: f64) -> f64 {
        (value_display - self.offset) / self.factor
    }
}

// ---------------------------------------------------------------------------------------
// Types and variables.
// ---------------------------------------------------------------------------------------

impl TypeKind {
    /// The element name of this base type: "Real", "Integer", "Boolean", "String" or "Enumeration".
    pub fn type_name(&self) -> &'static str {
        match self {
            TypeKind::Real(_) => "Real",
            TypeKind::Integer(_) => "Integer",
            TypeKind::Boolean => "Boolean",
            TypeKind::String => "String",
            TypeKind::Enumeration { .. } => "Enumeration",
        }
    }
}

impl VariableType {
    /// The element name of this base type: "Real", "Integer", "Boolean", "String" or "Enumeration".
    pub fn type_name(&self) -> &'static str {
        match self {
            VariableType::Real { .. } => "Real",
            VariableType::Integer { .. } => "Integer",
            VariableType::Boolean { .. } => "Boolean",
            VariableType::String { .. } => "String",
            VariableType::Enumeration { .. } => "Enumeration",
        }
    }

    /// The `declaredType` attribute, if any.
    pub fn declared_type(&self) -> Option<&str> {
        match self {
            VariableType::Real { declared_type, .. }
            | VariableType::Integer { declared_type, .. }
            | VariableType::Boolean { declared_type, .. }
            | VariableType::String { declared_type, .. } => declared_type.as_deref(),
            VariableType::Enumeration { declared_type, .. } => Some(declared_type),
        }
    }

    /// Whether a `start` attribute is given.
    pub fn has_start(&self) -> bool {
        match self {
            VariableType::Real { start, .. } => start.is_some(),
            VariableType::Integer { start, .. } => start.is_some(),
            VariableType::Boolean { start, .. } => start.is_some(),
            VariableType::String { start, .. } => start.is_some(),
            VariableType::Enumeration { start, .. } => start.is_some(),
        }
    }

    /// A plain Real with no attributes, start value, declared type or derivative.
    pub fn real() -> VariableType {
        VariableType::Real {
            attrs: RealAttributes::default(),
            declared_type: None,
            start: None,
            derivative: None,
            reinit: false,
        }
    }
}

impl ScalarVariable {
    /// A local continuous Real without start value: the spec defaults for every optional attribute.
    pub fn new(
        name: impl Into<String>,
        value_reference: u32,
        var_type: VariableType,
    ) -> ScalarVariable {
        ScalarVariable {
            name: name.into(),
            value_reference,
            description: None,
            causality: Causality::Local,
            variability: Variability::Continuous,
            initial: None,
            can_handle_multiple_set_per_time_instant: None,
            var_type,
        }
    }

    /// `initial` as given, or its default for this causality and variability
    /// ([`Initial::default_for`]); `None` for causality="independent" and for illegal pairs.
    pub fn effective_initial(&self) -> Option<Initial> {
        self.initial
            .or_else(|| Initial::default_for(self.causality, self.variability).flatten())
    }

    /// The `unit` attribute given on the variable itself (Real only; see
    /// [`ModelDescription::unit_of`] for the one inherited from a declared type).
    pub fn own_unit(&self) -> Option<&str> {
        match &self.var_type {
            VariableType::Real { attrs, .. } => attrs.unit.as_deref(),
            _ => None,
        }
    }

    /// The Real start value, if this is a Real with a start value.
    pub fn real_start(&self) -> Option<f64> {
        match &self.var_type {
            VariableType::Real { start, .. } => *start,
            _ => None,
        }
    }
}

impl ModelDescription {
    /// The variable called `name`.
    pub fn variable_by_name(&self, name: &str) -> Option<&ScalarVariable> {
        self.model_variables.iter().find(|v| v.name == name)
    }

    /// The 1-based ScalarVariable index of the variable called `name`, as used by
    /// `ModelStructure` and the `derivative` attribute.
    pub fn variable_index(&self, name: &str) -> Option<u32> {
        self.model_variables
            .iter()
            .position(|v| v.name == name)
            .map(|i| i as u32 + 1)
    }

    /// The variable at 1-based ScalarVariable `index`.
    pub fn variable_at(&self, index: u32) -> Option<&ScalarVariable> {
        (index as usize)
            .checked_sub(1)
            .and_then(|i| self.model_variables.get(i))
    }

    /// The first variable with value reference `vr` and base type `type_name` ("Real", ...).
    /// (In FMI 2.0 aliases share a value reference, so the reference alone is not unique.)
    pub fn variable_by_vr(&self, type_name: &str, vr: u32) -> Option<&ScalarVariable> {
        self.model_variables
            .iter()
            .find(|v| v.value_reference == vr && v.var_type.type_name() == type_name)
    }

    /// Variables with causality="output", in ModelVariables order.
    pub fn outputs(&self) -> impl Iterator<Item = &ScalarVariable> {
        self.variables_with(Causality::Output)
    }

    /// Variables with causality="input", in ModelVariables order.
    pub fn inputs(&self) -> impl Iterator<Item = &ScalarVariable> {
        self.variables_with(Causality::Input)
    }

    /// Variables with causality="parameter", in ModelVariables order.
    pub fn parameters(&self) -> impl Iterator<Item = &ScalarVariable> {
        self.variables_with(Causality::Parameter)
    }

    /// Variables of one causality, in ModelVariables order.
    pub fn variables_with(&self, causality: Causality) -> impl Iterator<Item = &ScalarVariable> {
        self.model_variables
            .iter()
            .filter(move |v| v.causality == causality)
    }

    /// The unit definition called `name`.
    pub fn unit(&self, name: &str) -> Option<&Unit> {
        self.unit_definitions.iter().find(|u| u.name == name)
    }

    /// The type definition called `name`.
    pub fn simple_type(&self, name: &str) -> Option<&SimpleType> {
        self.type_definitions.iter().find(|t| t.name == name)
    }

    /// The unit of a Real variable: its own `unit`, else that of its declared type.
    pub fn unit_of<'a>(&'a self, variable: &'a ScalarVariable) -> Option<&'a str> {
        match &variable.var_type {
            VariableType::Real {
                attrs,
                declared_type,
                ..
            } => attrs.unit.as_deref().or_else(|| {
                match declared_type
                    .as_deref()
                    .and_then(|t| self.simple_type(t))
                    .map(|t| &t.kind)
                {
                    Some(TypeKind::Real(ta)) => ta.unit.as_deref(),
                    _ => None,
                }
            }),
            _ => None,
        }
    }

    /// The display unit of a Real variable: its own `displayUnit`, else that of its declared type.
    pub fn display_unit_of<'a>(&'a self, variable: &'a ScalarVariable) -> Option<&'a str> {
        match &variable.var_type {
            VariableType::Real {
                attrs,
                declared_type,
                ..
            } => attrs.display_unit.as_deref().or_else(|| {
                match declared_type
                    .as_deref()
                    .and_then(|t| self.simple_type(t))
                    .map(|t| &t.kind)
                {
                    Some(TypeKind::Real(ta)) => ta.display_unit.as_deref(),
                    _ => None,
                }
            }),
            _ => None,
        }
    }
}
