//! Variable declarations: the one source of truth of an FMU's interface.
//!
//! A model declares its variables once, with [`variables!`](crate::variables): a plain Rust
//! struct whose fields *are* the FMI variables. The macro derives from that single list
//!   * the struct with its start values (`Default`),
//!   * the value references (the field's position, unique across all types),
//!   * typed getters and setters by value reference, used by the C entry points,
//!   * the [`VarSpec`] list from which `modelDescription.xml` is generated.
//!
//! The doc comment of a field becomes the variable's `description`.

use modeldesc::{Causality, Initial, Variability};

/// The FMI base type of a variable, taken from the field's Rust type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Real,
    Integer,
    Boolean,
    String,
}

/// A Rust field type that can be an FMI variable: `f64`, `i32`, `bool` or `String`.
pub trait FmiValue {
    const KIND: Kind;
    fn as_real(&self) -> Option<f64> {
        None
    }
    fn as_integer(&self) -> Option<i32> {
        None
    }
    fn as_boolean(&self) -> Option<bool> {
        None
    }
    fn as_str(&self) -> Option<&str> {
        None
    }
    /// Sets from a real; `false` if the field is not Real.
    fn set_real(&mut self, _v: f64) -> bool {
        false
    }
    fn set_integer(&mut self, _v: i32) -> bool {
        false
    }
    fn set_boolean(&mut self, _v: bool) -> bool {
        false
    }
    fn set_str(&mut self, _v: &str) -> bool {
        false
    }
    /// The start value as it is written into modelDescription.xml.
    fn start_attr(&self) -> String;
}

impl FmiValue for f64 {
    const KIND: Kind = Kind::Real;
    fn as_real(&self) -> Option<f64> {
        Some(*self)
    }
    fn set_real(&mut self, v: f64) -> bool {
        *self = v;
        true
    }
    fn start_attr(&self) -> String {
        // `{:?}` of f64 is the shortest string that round-trips exactly.
        format!("{:?}", self)
    }
}

impl FmiValue for i32 {
    const KIND: Kind = Kind::Integer;
    fn as_integer(&self) -> Option<i32> {
        Some(*self)
    }
    fn set_integer(&mut self, v: i32) -> bool {
        *self = v;
        true
    }
    fn start_attr(&self) -> String {
        self.to_string()
    }
}

impl FmiValue for bool {
    const KIND: Kind = Kind::Boolean;
    fn as_boolean(&self) -> Option<bool> {
        Some(*self)
    }
    fn set_boolean(&mut self, v: bool) -> bool {
        *self = v;
        true
    }
    fn start_attr(&self) -> String {
        self.to_string()
    }
}

impl FmiValue for String {
    const KIND: Kind = Kind::String;
    fn as_str(&self) -> Option<&str> {
        Some(self)
    }
    fn set_str(&mut self, v: &str) -> bool {
        self.clear();
        self.push_str(v);
        true
    }
    fn start_attr(&self) -> String {
        self.clone()
    }
}

/// Everything about one variable except its name, kind, value reference, start and
/// description, which the macro fills in. Built with the `const fn` constructors below.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spec {
    pub causality: Causality,
    /// `None`: the default for the causality and kind (parameters `fixed`, reals
    /// `continuous`, other kinds `discrete`).
    pub variability: Option<Variability>,
    pub initial: Option<Initial>,
    /// SI unit name, one of [`crate::units::KNOWN`].
    pub unit: Option<&'static str>,
    /// Display unit name (e.g. `deg` for `rad`, `mm` for `m`).
    pub display_unit: Option<&'static str>,
    pub min: Option<f64>,
    pub max: Option<f64>,
    pub nominal: Option<f64>,
    /// For outputs: names of the inputs it depends on directly (direct feedthrough).
    /// Empty: no direct feedthrough (it changes only in fmi2DoStep / initialization).
    pub depends_on: &'static [&'static str],
}

const fn base(causality: Causality) -> Spec {
    Spec {
        causality,
        variability: None,
        initial: None,
        unit: None,
        display_unit: None,
        min: None,
        max: None,
        nominal: None,
        depends_on: &[],
    }
}

/// An input: set by the master before each step.
pub const fn input() -> Spec {
    base(Causality::Input)
}
/// An output: read by the master after each step.
pub const fn output() -> Spec {
    base(Causality::Output)
}
/// A parameter: fixed after initialization unless made `tunable()`.
pub const fn parameter() -> Spec {
    base(Causality::Parameter)
}
/// A calculated parameter: computed in initialization from parameters.
pub const fn calculated_parameter() -> Spec {
    base(Causality::CalculatedParameter)
}
/// A local variable, visible to the master for inspection only.
pub const fn local() -> Spec {
    base(Causality::Local)
}

impl Spec {
    pub const fn unit(mut self, unit: &'static str) -> Self {
        self.unit = Some(unit);
        self
    }
    pub const fn display(mut self, display_unit: &'static str) -> Self {
        self.display_unit = Some(display_unit);
        self
    }
    pub const fn min(mut self, v: f64) -> Self {
        self.min = Some(v);
        self
    }
    pub const fn max(mut self, v: f64) -> Self {
        self.max = Some(v);
        self
    }
    pub const fn nominal(mut self, v: f64) -> Self {
        self.nominal = Some(v);
        self
    }
    pub const fn variability(mut self, v: Variability) -> Self {
        self.variability = Some(v);
        self
    }
    pub const fn tunable(self) -> Self {
        self.variability(Variability::Tunable)
    }
    pub const fn discrete(self) -> Self {
        self.variability(Variability::Discrete)
    }
    pub const fn initial(mut self, i: Initial) -> Self {
        self.initial = Some(i);
        self
    }
    pub const fn depends_on(mut self, inputs: &'static [&'static str]) -> Self {
        self.depends_on = inputs;
        self
    }
}

/// A fully resolved variable declaration, as produced by [`variables!`](crate::variables).
#[derive(Debug, Clone, PartialEq)]
pub struct VarDecl {
    pub name: &'static str,
    pub value_reference: u32,
    pub kind: Kind,
    pub spec: Spec,
    /// Start value as written into the XML (from the field's initializer).
    pub start: String,
    pub description: String,
}

impl VarDecl {
    /// The effective variability (explicit, or the default for causality and kind).
    pub fn variability(&self) -> Variability {
        match (self.spec.variability, self.spec.causality, self.kind) {
            (Some(v), _, _) => v,
            (None, Causality::Parameter | Causality::CalculatedParameter, _) => Variability::Fixed,
            (None, _, Kind::Real) => Variability::Continuous,
            (None, _, _) => Variability::Discrete,
        }
    }
}

/// Implemented by the struct [`variables!`](crate::variables) generates.
pub trait Variables:
    Clone + Default + Send + serde::Serialize + serde::de::DeserializeOwned + 'static
{
    /// All variables in declaration order; `decls()[i].value_reference == i`.
    fn decls() -> Vec<VarDecl>;
    fn get_real(&self, vr: u32) -> Option<f64>;
    fn get_integer(&self, vr: u32) -> Option<i32>;
    fn get_boolean(&self, vr: u32) -> Option<bool>;
    fn get_string(&self, vr: u32) -> Option<&str>;
    /// `false` if `vr` is unknown or not of that type.
    fn set_real(&mut self, vr: u32, v: f64) -> bool;
    fn set_integer(&mut self, vr: u32, v: i32) -> bool;
    fn set_boolean(&mut self, vr: u32, v: bool) -> bool;
    fn set_string(&mut self, vr: u32, v: &str) -> bool;
}

/// Declares an FMU's variables once. See the [module docs](crate::decl).
///
/// ```ignore
/// fmu_runtime::variables! {
///     pub struct CouchVars {
///         /// Commanded rotation about x (LR axis)
///         command_rx: f64 = 0.0 => input().unit("rad").display("deg"),
///         /// Seed of the execution-error generator
///         seed: i32 = 1 => parameter(),
///     }
/// }
/// ```
#[macro_export]
macro_rules! variables {
    (
        $(#[$smeta:meta])*
        $vis:vis struct $name:ident {
            $(
                $(#[doc = $doc:expr])*
                $field:ident : $ty:ty = $start:expr => $spec:expr
            ),* $(,)?
        }
    ) => {
        $(#[$smeta])*
        #[derive(Debug, Clone, PartialEq, ::serde::Serialize, ::serde::Deserialize)]
        #[allow(non_snake_case)]
        $vis struct $name {
            $( $(#[doc = $doc])* pub $field: $ty, )*
        }

        impl ::core::default::Default for $name {
            fn default() -> Self {
                Self { $( $field: $start, )* }
            }
        }

        #[allow(unused_assignments, unused_mut, unused_imports)]
        impl $crate::decl::Variables for $name {
            fn decls() -> ::std::vec::Vec<$crate::decl::VarDecl> {
                use $crate::decl::*;
                let d = <Self as ::core::default::Default>::default();
                let mut out = ::std::vec::Vec::new();
                let mut vr: u32 = 0;
                $(
                    let lines: &[&str] = &[$($doc),*];
                    out.push(VarDecl {
                        name: stringify!($field),
                        value_reference: vr,
                        kind: <$ty as FmiValue>::KIND,
                        spec: $spec,
                        start: FmiValue::start_attr(&d.$field),
                        description: lines.iter().map(|l| l.trim()).collect::<::std::vec::Vec<_>>().join(" "),
                    });
                    vr += 1;
                )*
                out
            }
            #[inline(never)]
            fn get_real(&self, vr: u32) -> Option<f64> {
                let mut i: u32 = 0;
                $( if vr == i { return $crate::decl::FmiValue::as_real(&self.$field); } i += 1; )*
                None
            }
            #[inline(never)]
            fn get_integer(&self, vr: u32) -> Option<i32> {
                let mut i: u32 = 0;
                $( if vr == i { return $crate::decl::FmiValue::as_integer(&self.$field); } i += 1; )*
                None
            }
            #[inline(never)]
            fn get_boolean(&self, vr: u32) -> Option<bool> {
                let mut i: u32 = 0;
                $( if vr == i { return $crate::decl::FmiValue::as_boolean(&self.$field); } i += 1; )*
                None
            }
            #[inline(never)]
            fn get_string(&self, vr: u32) -> Option<&str> {
                let mut i: u32 = 0;
                $( if vr == i { return $crate::decl::FmiValue::as_str(&self.$field); } i += 1; )*
                None
            }
            #[inline(never)]
            fn set_real(&mut self, vr: u32, v: f64) -> bool {
                let mut i: u32 = 0;
                $( if vr == i { return $crate::decl::FmiValue::set_real(&mut self.$field, v); } i += 1; )*
                false
            }
            #[inline(never)]
            fn set_integer(&mut self, vr: u32, v: i32) -> bool {
                let mut i: u32 = 0;
                $( if vr == i { return $crate::decl::FmiValue::set_integer(&mut self.$field, v); } i += 1; )*
                false
            }
            #[inline(never)]
            fn set_boolean(&mut self, vr: u32, v: bool) -> bool {
                let mut i: u32 = 0;
                $( if vr == i { return $crate::decl::FmiValue::set_boolean(&mut self.$field, v); } i += 1; )*
                false
            }
            #[inline(never)]
            fn set_string(&mut self, vr: u32, v: &str) -> bool {
                let mut i: u32 = 0;
                $( if vr == i { return $crate::decl::FmiValue::set_str(&mut self.$field, v); } i += 1; )*
                false
            }
        }
    };
}
