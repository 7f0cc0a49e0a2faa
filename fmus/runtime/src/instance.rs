//! One FMU instance: the FMI 2.0 Co-Simulation state machine, the checks on every value that
//! crosses the boundary, lazy direct feedthrough and logging. Safe Rust only; the C entry
//! points in [`crate::ffi`] turn pointers into slices and call in here.
//!
//! The part of an instance that an FMU state captures is [`Core`] (state machine, variables,
//! model, time, dirty flag); everything else (logger, name, enabled log categories, returned
//! strings) belongs to the instance that the master created and is never copied.

use crate::decl::{Kind, VarDecl, Variables};
use crate::describe::{effective_initial, LOG_CATEGORIES};
use crate::fmi2::*;
use crate::{Model, ModelError};
use modeldesc::{Causality, Initial, Variability};
use serde::{Deserialize, Serialize};
use std::ffi::CString;
use std::fmt;
use std::path::PathBuf;

/// The states of FMI 2.0 section 4.2.4 (Co-Simulation) that a synchronous slave can be in.
/// `StepInProgress`/`StepCanceled` do not occur: `fmi2DoStep` never returns `fmi2Pending`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum State {
    Instantiated,
    InitializationMode,
    /// `slaveInitialized` / `stepComplete`: after initialization and after each good step.
    StepComplete,
    /// `fmi2DoStep` returned `fmi2Discard`; the master may read values, restore a saved
    /// FMU state, terminate or reset.
    StepFailed,
    Terminated,
    /// A call returned `fmi2Error`: reset, restore an FMU state, read values or free.
    Error,
    /// A call returned `fmi2Fatal` (e.g. a panic inside the model): free only.
    Fatal,
}

impl State {
    pub(crate) const fn bit(self) -> u16 {
        1 << self as u16
    }
}

impl fmt::Display for State {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self, f)
    }
}

/// A set of states, as a bit mask (the columns of the FMI 2.0 state table).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct States(pub u16);

impl States {
    pub const fn of(list: &[State]) -> States {
        let mut m = 0;
        let mut i = 0;
        while i < list.len() {
            m |= list[i].bit();
            i += 1;
        }
        States(m)
    }
    pub const fn contains(self, s: State) -> bool {
        self.0 & s.bit() != 0
    }
}

use State::*;
/// Which calls are allowed where (FMI 2.0 section 4.2.4, as in the Modelica Reference-FMUs;
/// `fmi2FreeInstance` is also allowed in `Fatal` so that nothing leaks).
pub mod allowed {
    use super::*;
    pub const ANY_BUT_FATAL: States = States::of(&[
        Instantiated,
        InitializationMode,
        StepComplete,
        StepFailed,
        Terminated,
        Error,
    ]);
    pub const SET_DEBUG_LOGGING: States = ANY_BUT_FATAL;
    pub const FREE_INSTANCE: States = States::of(&[
        Instantiated,
        InitializationMode,
        StepComplete,
        StepFailed,
        Terminated,
        Error,
        Fatal,
    ]);
    pub const SETUP_EXPERIMENT: States = States::of(&[Instantiated]);
    pub const ENTER_INITIALIZATION_MODE: States = States::of(&[Instantiated]);
    pub const EXIT_INITIALIZATION_MODE: States = States::of(&[InitializationMode]);
    pub const TERMINATE: States = States::of(&[StepComplete, StepFailed]);
    pub const RESET: States = ANY_BUT_FATAL;
    pub const GET: States = States::of(&[
        InitializationMode,
        StepComplete,
        StepFailed,
        Terminated,
        Error,
    ]);
    pub const SET: States = States::of(&[Instantiated, InitializationMode, StepComplete]);
    pub const FMU_STATE: States = ANY_BUT_FATAL;
    pub const DIRECTIONAL_DERIVATIVE: States = GET;
    pub const SET_INPUT_DERIVATIVES: States = SET;
    pub const GET_OUTPUT_DERIVATIVES: States =
        States::of(&[StepComplete, StepFailed, Terminated, Error]);
    pub const DO_STEP: States = States::of(&[StepComplete]);
    /// `StepInProgress` only, which never happens.
    pub const CANCEL_STEP: States = States(0);
    pub const GET_STATUS: States = States::of(&[StepComplete, StepFailed, Terminated]);
}

/// The standard log categories, in the order of [`LOG_CATEGORIES`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Category {
    Events = 0,
    StatusWarning = 1,
    StatusDiscard = 2,
    StatusError = 3,
    StatusFatal = 4,
    All = 5,
    Calls = 6,
}

const CATEGORY_CSTR: [&std::ffi::CStr; 7] = [
    c"logEvents",
    c"logStatusWarning",
    c"logStatusDiscard",
    c"logStatusError",
    c"logStatusFatal",
    c"logAll",
    c"logCalls",
];

impl Category {
    pub(crate) fn for_status(s: fmi2Status) -> Category {
        match s {
            fmi2Status::fmi2Warning => Category::StatusWarning,
            fmi2Status::fmi2Discard => Category::StatusDiscard,
            fmi2Status::fmi2Error => Category::StatusError,
            fmi2Status::fmi2Fatal => Category::StatusFatal,
            _ => Category::All,
        }
    }
    const fn bit(self) -> u8 {
        1 << self as u8
    }
}

/// A refused or failed call: the status to return and the message to log.
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    pub status: fmi2Status,
    pub message: String,
}

impl Failure {
    pub fn error(message: impl Into<String>) -> Failure {
        Failure {
            status: fmi2Status::fmi2Error,
            message: message.into(),
        }
    }
    pub fn discard(message: impl Into<String>) -> Failure {
        Failure {
            status: fmi2Status::fmi2Discard,
            message: message.into(),
        }
    }
}

impl From<ModelError> for Failure {
    fn from(e: ModelError) -> Failure {
        match e {
            ModelError::Discard(m) => Failure {
                status: fmi2Status::fmi2Discard,
                message: m,
            },
            ModelError::Error(m) => Failure {
                status: fmi2Status::fmi2Error,
                message: m,
            },
            ModelError::Fatal(m) => Failure {
                status: fmi2Status::fmi2Fatal,
                message: m,
            },
        }
    }
}

/// The failure is boxed so that a `CallResult` (16 bytes) comes back in registers: every call
/// returns one, and failures are rare.
pub type CallResult = Result<fmi2Status, Box<Failure>>;

/// What an FMU state holds: everything that determines the instance's future behaviour.
#[derive(Clone, Serialize, Deserialize)]
#[serde(bound = "")]
pub struct Core<M: Model> {
    pub state: State,
    pub vars: M::Vars,
    pub model: M,
    /// The instance's current communication point.
    pub time: f64,
    pub start_time: f64,
    pub stop_time: Option<f64>,
    /// An input (or tunable parameter) was set since outputs were last computed.
    pub dirty: bool,
    pub last_successful_time: f64,
    pub last_step_status: i32,
}

/// Non-null logger of the master.
pub type Logger = unsafe extern "C" fn(
    fmi2ComponentEnvironment,
    fmi2String,
    fmi2Status,
    fmi2String,
    fmi2String,
    ...
);

/// An instance, behind the `fmi2Component` pointer.
pub struct Instance<M: Model> {
    pub(crate) name: CString,
    pub(crate) env: fmi2ComponentEnvironment,
    pub(crate) logger: Logger,
    pub(crate) guid: String,
    pub(crate) decls: Vec<VarDecl>,
    pub(crate) resources: Option<PathBuf>,
    /// Bit i: category i of [`LOG_CATEGORIES`] is enabled.
    pub(crate) enabled: u8,
    pub(crate) core: Core<M>,
    /// Strings returned by the last `fmi2GetString`; valid until the next `fmi2GetString`.
    pub(crate) strings: Vec<CString>,
}

/// Calls `logger` the only way the runtime ever does: format `"%s"`, message as argument.
///
/// # Safety
/// `logger` must be a valid FMI 2.0 logger and `name` a valid C string or null.
pub unsafe fn call_logger(
    logger: Logger,
    env: fmi2ComponentEnvironment,
    name: fmi2String,
    status: fmi2Status,
    category: Category,
    message: &str,
) {
    let msg = CString::new(message.replace('\0', "\\0")).unwrap_or_default();
    logger(
        env,
        name,
        status,
        CATEGORY_CSTR[category as usize].as_ptr(),
        c"%s".as_ptr(),
        msg.as_ptr(),
    );
}

pub(crate) const DEFAULT_CATEGORIES: u8 =
    Category::StatusWarning.bit() | Category::StatusDiscard.bit();
pub(crate) const ALL_CATEGORIES: u8 = 0x7f;

fn kind_name(k: Kind) -> &'static str {
    match k {
        Kind::Real => "Real",
        Kind::Integer => "Integer",
        Kind::Boolean => "Boolean",
        Kind::String => "String",
    }
}

/// The hint appended to a refusal of `function` in `state`: what the master should do.
fn hint(function: &str, state: State) -> &'static str {
    let before_init = matches!(
        function,
        "fmi2SetupExperiment" | "fmi2EnterInitializationMode"
    );
    match (function, state) {
        ("fmi2CancelStep", _) => {
            "fmi2DoStep never runs asynchronously here, so there is no step to cancel"
        }
        (_, Fatal) => "an earlier call failed fatally; only fmi2FreeInstance is possible",
        (_, Error) => "an earlier call failed; call fmi2SetFMUstate, fmi2Reset or fmi2FreeInstance",
        ("fmi2ExitInitializationMode", Instantiated) => "call fmi2EnterInitializationMode first",
        (_, Instantiated) => {
            "call fmi2EnterInitializationMode and fmi2ExitInitializationMode first"
        }
        (_, InitializationMode) if before_init => "already in initialization mode",
        (_, InitializationMode) => "call fmi2ExitInitializationMode first",
        (_, StepComplete | StepFailed)
            if before_init || function == "fmi2ExitInitializationMode" =>
        {
            "the instance is already initialized; call fmi2Reset to start over"
        }
        (_, StepFailed) => {
            "the last fmi2DoStep was discarded; call fmi2SetFMUstate, fmi2Terminate or fmi2Reset"
        }
        (_, StepComplete) => "not available after initialization",
        (_, Terminated) => "the instance is terminated; call fmi2Reset to simulate again",
    }
}

impl<M: Model> Instance<M> {
    /// A fresh `Core` with start values and a new model.
    pub(crate) fn fresh_core(resources: Option<&std::path::Path>) -> Result<Core<M>, ModelError> {
        let vars = M::Vars::default();
        let model = M::new(&vars, resources)?;
        Ok(Core {
            state: Instantiated,
            vars,
            model,
            time: 0.0,
            start_time: 0.0,
            stop_time: None,
            dirty: false,
            last_successful_time: 0.0,
            last_step_status: fmi2Status::fmi2OK as i32,
        })
    }

    pub fn state(&self) -> State {
        self.core.state
    }

    pub fn time(&self) -> f64 {
        self.core.time
    }

    /// The model behind the instance (for tests and diagnostics).
    pub fn model(&self) -> &M {
        &self.core.model
    }

    /// The current variable values (for tests and diagnostics).
    pub fn vars(&self) -> &M::Vars {
        &self.core.vars
    }

    #[inline]
    pub(crate) fn enabled(&self, c: Category) -> bool {
        self.enabled & c.bit() != 0
    }

    /// Logs through the master's logger. Errors and fatal errors are always logged.
    pub fn log(&self, status: fmi2Status, category: Category, message: &str) {
        let always = matches!(category, Category::StatusError | Category::StatusFatal);
        if always || self.enabled(category) {
            // SAFETY: logger and name were checked in fmi2Instantiate and live as long as `self`.
            unsafe {
                call_logger(
                    self.logger,
                    self.env,
                    self.name.as_ptr(),
                    status,
                    category,
                    message,
                )
            }
        }
    }

    /// Traces a call under `logCalls`; `args` is only formatted when that category is on.
    pub fn trace(&self, args: impl FnOnce() -> String) {
        if self.enabled(Category::Calls) {
            self.log(fmi2Status::fmi2OK, Category::Calls, &args());
        }
    }

    pub fn event(&self, message: &str) {
        self.log(fmi2Status::fmi2OK, Category::Events, message);
    }

    /// Refuses the call unless the instance is in one of `allowed`.
    #[inline]
    pub fn require(&self, function: &str, allowed: States) -> Result<(), Failure> {
        if allowed.contains(self.core.state) {
            Ok(())
        } else {
            Err(self.refusal(function))
        }
    }

    #[cold]
    #[inline(never)]
    fn refusal(&self, function: &str) -> Failure {
        Failure::error(format!(
            "{function}: not allowed in state {} ({})",
            self.core.state,
            hint(function, self.core.state)
        ))
    }

    /// Logs a failure and applies its state transition: `fmi2Error` -> Error (FMI 2.0
    /// section 2.1.3: the simulation cannot be continued with this instance until it is
    /// reset or restored), `fmi2Fatal` -> Fatal; a discard changes nothing here.
    pub fn fail(&mut self, f: Failure) -> fmi2Status {
        match f.status {
            fmi2Status::fmi2Error if self.core.state != Fatal => self.core.state = Error,
            fmi2Status::fmi2Fatal => self.core.state = Fatal,
            _ => {}
        }
        self.log(f.status, Category::for_status(f.status), &f.message);
        f.status
    }

    #[cold]
    #[inline(never)]
    fn unknown_vr(&self, function: &str, vr: u32) -> Failure {
        Failure::error(format!(
            "{function}: unknown value reference {vr} (this FMU has {} variables, 0..{})",
            self.decls.len(),
            self.decls.len().saturating_sub(1)
        ))
    }

    #[inline]
    fn typed_decl(&self, function: &str, vr: u32, kind: Kind) -> Result<&VarDecl, Failure> {
        match self.decls.get(vr as usize) {
            Some(d) if d.kind == kind => Ok(d),
            Some(d) => Err(Self::wrong_kind(function, vr, d, kind)),
            None => Err(self.unknown_vr(function, vr)),
        }
    }

    #[cold]
    #[inline(never)]
    fn wrong_kind(function: &str, vr: u32, d: &VarDecl, kind: Kind) -> Failure {
        Failure::error(format!(
            "{function}: variable `{}` (vr {vr}) is {} {}, not {} {}",
            d.name,
            article(d.kind),
            kind_name(d.kind),
            article(kind),
            kind_name(kind)
        ))
    }

    /// Checks the value references of a get and brings direct-feedthrough outputs up to date
    /// (calls `M::update_outputs` once if an input changed and an output that depends on an
    /// input is read; an output without direct feedthrough, such as a `status`, reads as it
    /// stands).
    #[inline(always)]
    fn prepare_get(&mut self, function: &str, vrs: &[u32], kind: Kind) -> Result<(), Failure> {
        let mut reads_output = false;
        for &vr in vrs {
            let spec = &self.typed_decl(function, vr, kind)?.spec;
            reads_output |= spec.causality == Causality::Output && !spec.depends_on.is_empty();
        }
        // Before exit_initialization the model has not computed anything yet; values read in
        // initialization mode are the current ones (start values or values set).
        let computed = matches!(self.core.state, StepComplete | StepFailed | Terminated);
        if reads_output && self.core.dirty && computed {
            let Core { model, vars, .. } = &mut self.core;
            model
                .update_outputs(vars)
                .map_err(|e| prefix(function, "update_outputs", e))?;
            self.core.dirty = false;
        }
        Ok(())
    }

    /// `fmi2Get*` of one type: state and value-reference checks, the outputs brought up to
    /// date, then `read` of each variable into `out`.
    #[inline(always)]
    fn get_values<T>(
        &mut self,
        f: &'static str,
        kind: Kind,
        vrs: &[u32],
        out: &mut [T],
        read: impl Fn(&M::Vars, u32) -> T,
    ) -> CallResult {
        self.require(f, allowed::GET)?;
        self.prepare_get(f, vrs, kind)?;
        for (o, &vr) in out.iter_mut().zip(vrs) {
            *o = read(&self.core.vars, vr);
        }
        Ok(fmi2Status::fmi2OK)
    }

    #[inline(always)]
    pub fn get_real(&mut self, vrs: &[u32], out: &mut [f64]) -> CallResult {
        self.get_values("fmi2GetReal", Kind::Real, vrs, out, |v, vr| {
            v.get_real(vr).expect("kind checked")
        })
    }

    #[inline(always)]
    pub fn get_integer(&mut self, vrs: &[u32], out: &mut [i32]) -> CallResult {
        self.get_values("fmi2GetInteger", Kind::Integer, vrs, out, |v, vr| {
            v.get_integer(vr).expect("kind checked")
        })
    }

    #[inline(always)]
    pub fn get_boolean(&mut self, vrs: &[u32], out: &mut [fmi2Boolean]) -> CallResult {
        self.get_values("fmi2GetBoolean", Kind::Boolean, vrs, out, |v, vr| {
            if v.get_boolean(vr).expect("kind checked") {
                fmi2True
            } else {
                fmi2False
            }
        })
    }

    /// Fills `out` with pointers to C strings owned by the instance; they stay valid until
    /// the next `fmi2GetString` on this instance (or its reset/free).
    pub fn get_string(&mut self, vrs: &[u32], out: &mut [fmi2String]) -> CallResult {
        let f = "fmi2GetString";
        self.require(f, allowed::GET)?;
        self.prepare_get(f, vrs, Kind::String)?;
        let mut strings = Vec::with_capacity(vrs.len());
        for &vr in vrs {
            let s = self.core.vars.get_string(vr).expect("kind checked");
            // A NUL cannot cross the C boundary: the C string ends there.
            let s = s.split('\0').next().unwrap_or("");
            strings.push(CString::new(s).expect("no NUL left"));
        }
        for (o, s) in out.iter_mut().zip(&strings) {
            *o = s.as_ptr();
        }
        self.strings = strings;
        Ok(fmi2Status::fmi2OK)
    }

    /// Whether `d` may be set in the current state (FMI 2.0 section 4.2.4, table footnotes).
    /// The common cases (an input, a tunable parameter, a fixed parameter before the end of
    /// initialization) are answered inline; every other case, and every refusal, is decided
    /// by [`Self::settable_in_detail`].
    #[inline]
    fn check_settable(&self, function: &str, d: &VarDecl) -> Result<(), Failure> {
        let setting_state = matches!(
            self.core.state,
            Instantiated | InitializationMode | StepComplete
        );
        let common = match d.spec.causality {
            Causality::Input => d.variability() != Variability::Constant,
            Causality::Parameter => match d.variability() {
                Variability::Tunable => true,
                Variability::Fixed => self.core.state != StepComplete,
                _ => false,
            },
            _ => false,
        };
        if setting_state && common {
            Ok(())
        } else {
            self.settable_in_detail(function, d)
        }
    }

    #[cold]
    #[inline(never)]
    fn settable_in_detail(&self, function: &str, d: &VarDecl) -> Result<(), Failure> {
        let (c, v) = (d.spec.causality, d.variability());
        let n = d.name;
        let refuse = |why: String| {
            Err(Failure::error(format!(
                "{function}: cannot set `{n}` (vr {}): {why}",
                d.value_reference
            )))
        };
        match c {
            Causality::Output => return refuse("it is an output, computed by the model".into()),
            Causality::CalculatedParameter => {
                return refuse("it is a calculated parameter, computed by the model".into())
            }
            _ => {}
        }
        if v == Variability::Constant {
            return refuse("it is a constant".into());
        }
        match self.core.state {
            Instantiated | InitializationMode => {
                let ok = c == Causality::Input
                    || (c == Causality::Parameter
                        && matches!(v, Variability::Fixed | Variability::Tunable))
                    || matches!(effective_initial(d), Some(Initial::Exact | Initial::Approx));
                if ok {
                    Ok(())
                } else {
                    refuse(format!("it is a {c:?} with initial calculated"))
                }
            }
            StepComplete => {
                if c == Causality::Input || (c == Causality::Parameter && v == Variability::Tunable)
                {
                    Ok(())
                } else if c == Causality::Parameter {
                    refuse(
                        "it is a fixed parameter, settable only before fmi2ExitInitializationMode"
                            .into(),
                    )
                } else {
                    refuse(format!("only inputs and tunable parameters can be set after initialization, it is a {c:?}"))
                }
            }
            s => refuse(format!("not settable in state {s}")),
        }
    }

    /// `v` within the declared min/max; the message (cold) shows the value as `shown`.
    #[inline]
    fn check_range(
        function: &str,
        d: &VarDecl,
        v: f64,
        shown: &dyn fmt::Display,
    ) -> Result<(), Failure> {
        let below = matches!(d.spec.min, Some(lo) if v < lo);
        let above = matches!(d.spec.max, Some(hi) if v > hi);
        if below || above {
            Self::out_of_range(function, d, v, shown)
        } else {
            Ok(())
        }
    }

    #[cold]
    #[inline(never)]
    fn out_of_range(
        function: &str,
        d: &VarDecl,
        v: f64,
        shown: &dyn fmt::Display,
    ) -> Result<(), Failure> {
        let n = d.name;
        let vr = d.value_reference;
        if let Some(lo) = d.spec.min {
            if v < lo {
                return Err(Failure::error(format!(
                    "{function}: `{n}` (vr {vr}) = {shown} is below its min {lo}"
                )));
            }
        }
        if let Some(hi) = d.spec.max {
            if v > hi {
                return Err(Failure::error(format!(
                    "{function}: `{n}` (vr {vr}) = {shown} is above its max {hi}"
                )));
            }
        }
        Ok(())
    }

    /// Checks every (vr, value) pair before setting any, so a refused call changes nothing.
    #[inline(always)]
    fn prepare_set<T>(
        &self,
        function: &str,
        kind: Kind,
        vrs: &[u32],
        values: &[T],
        check: impl Fn(&VarDecl, &T) -> Result<(), Failure>,
    ) -> Result<bool, Failure> {
        self.require(function, allowed::SET)?;
        let mut feeds_through = false;
        for (&vr, v) in vrs.iter().zip(values) {
            let d = self.typed_decl(function, vr, kind)?;
            self.check_settable(function, d)?;
            check(d, v)?;
            feeds_through |= matches!(d.spec.causality, Causality::Input | Causality::Parameter);
        }
        Ok(feeds_through)
    }

    fn after_set(&mut self, feeds_through: bool) {
        if feeds_through {
            self.core.dirty = true;
        }
    }

    #[inline(always)]
    pub fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> CallResult {
        let f = "fmi2SetReal";
        let dirty = self.prepare_set(f, Kind::Real, vrs, values, |d, &v| {
            if !v.is_finite() {
                return Err(not_finite(f, d, v));
            }
            Self::check_range(f, d, v, &v)
        })?;
        for (&vr, &v) in vrs.iter().zip(values) {
            self.core.vars.set_real(vr, v);
        }
        self.after_set(dirty);
        Ok(fmi2Status::fmi2OK)
    }

    #[inline(always)]
    pub fn set_integer(&mut self, vrs: &[u32], values: &[i32]) -> CallResult {
        let f = "fmi2SetInteger";
        let dirty = self.prepare_set(f, Kind::Integer, vrs, values, |d, &v| {
            Self::check_range(f, d, v as f64, &v)
        })?;
        for (&vr, &v) in vrs.iter().zip(values) {
            self.core.vars.set_integer(vr, v);
        }
        self.after_set(dirty);
        Ok(fmi2Status::fmi2OK)
    }

    #[inline(always)]
    pub fn set_boolean(&mut self, vrs: &[u32], values: &[fmi2Boolean]) -> CallResult {
        let f = "fmi2SetBoolean";
        let dirty = self.prepare_set(f, Kind::Boolean, vrs, values, |_, _| Ok(()))?;
        for (&vr, &v) in vrs.iter().zip(values) {
            self.core.vars.set_boolean(vr, v != fmi2False);
        }
        self.after_set(dirty);
        Ok(fmi2Status::fmi2OK)
    }

    /// `values[i]` is `None` for a NULL pointer, `Err` for text that is not UTF-8.
    pub fn set_string(
        &mut self,
        vrs: &[u32],
        values: &[Option<Result<&str, Vec<u8>>>],
    ) -> CallResult {
        let f = "fmi2SetString";
        let dirty = self.prepare_set(f, Kind::String, vrs, values, |d, v| match v {
            None => Err(Failure::error(format!(
                "{f}: `{}` (vr {}) = NULL is not a string",
                d.name, d.value_reference
            ))),
            Some(Err(bytes)) => Err(Failure::error(format!(
                "{f}: `{}` (vr {}) = {:?} is not valid UTF-8",
                d.name,
                d.value_reference,
                String::from_utf8_lossy(bytes)
            ))),
            Some(Ok(_)) => Ok(()),
        })?;
        for (&vr, v) in vrs.iter().zip(values) {
            if let Some(Ok(s)) = v {
                self.core.vars.set_string(vr, s);
            }
        }
        self.after_set(dirty);
        Ok(fmi2Status::fmi2OK)
    }

    pub fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start: f64,
        stop: Option<f64>,
    ) -> CallResult {
        let f = "fmi2SetupExperiment";
        self.require(f, allowed::SETUP_EXPERIMENT)?;
        if !start.is_finite() {
            return Err(Failure::error(format!("{f}: startTime = {start} is not finite")).into());
        }
        if let Some(stop) = stop {
            if stop.is_nan() || stop < start {
                return Err(Failure::error(format!(
                    "{f}: stopTime = {stop} is before startTime = {start}"
                ))
                .into());
            }
        }
        let _ = tolerance; // no error-controlled integration inside: the tolerance is not used
        self.core.start_time = start;
        self.core.time = start;
        self.core.last_successful_time = start;
        self.core.stop_time = stop;
        Ok(fmi2Status::fmi2OK)
    }

    pub fn enter_initialization_mode(&mut self) -> CallResult {
        self.require(
            "fmi2EnterInitializationMode",
            allowed::ENTER_INITIALIZATION_MODE,
        )?;
        self.core.state = InitializationMode;
        self.event("entered initialization mode");
        Ok(fmi2Status::fmi2OK)
    }

    pub fn exit_initialization_mode(&mut self) -> CallResult {
        let f = "fmi2ExitInitializationMode";
        self.require(f, allowed::EXIT_INITIALIZATION_MODE)?;
        let Core { model, vars, .. } = &mut self.core;
        model
            .exit_initialization(vars)
            .map_err(|e| prefix(f, "initialization refused", e))?;
        self.core.dirty = false;
        self.core.time = self.core.start_time;
        self.core.state = StepComplete;
        self.event(&format!("initialized at t = {}", self.core.time));
        Ok(fmi2Status::fmi2OK)
    }

    pub fn terminate(&mut self) -> CallResult {
        self.require("fmi2Terminate", allowed::TERMINATE)?;
        self.core.state = Terminated;
        self.event(&format!("terminated at t = {}", self.core.time));
        Ok(fmi2Status::fmi2OK)
    }

    pub fn reset(&mut self) -> CallResult {
        let f = "fmi2Reset";
        self.require(f, allowed::RESET)?;
        self.strings.clear();
        let vars = M::Vars::default();
        match self.core.model.reset(&vars, self.resources.as_deref()) {
            Ok(()) => {
                // Everything but the model as `fresh_core` makes it (the pattern names every
                // field, so a new one cannot be forgotten here).
                let Core {
                    state,
                    vars: v,
                    model: _,
                    time,
                    start_time,
                    stop_time,
                    dirty,
                    last_successful_time,
                    last_step_status,
                } = &mut self.core;
                *state = Instantiated;
                *v = vars;
                *time = 0.0;
                *start_time = 0.0;
                *stop_time = None;
                *dirty = false;
                *last_successful_time = 0.0;
                *last_step_status = fmi2Status::fmi2OK as i32;
                self.event("reset to start values");
                Ok(fmi2Status::fmi2OK)
            }
            Err(e) => Err(prefix(f, "model could not be created again", e).into()),
        }
    }

    #[inline(always)]
    pub fn do_step(&mut self, t: f64, h: f64) -> CallResult {
        self.require("fmi2DoStep", allowed::DO_STEP)?;
        // Positive and finite (a NaN fails both comparisons).
        if !(h > 0.0 && h < f64::INFINITY) {
            return Err(step_refused(StepRefusal::Size, t, h, 0.0, 0.0).into());
        }
        let now = self.core.time;
        let tol = 1e-9 * now.abs().max(1.0);
        if t.is_nan() || (t - now).abs() > tol {
            return Err(step_refused(StepRefusal::Time, t, h, now, tol).into());
        }
        if let Some(stop) = self.core.stop_time {
            if now + h > stop + 1e-9 * stop.abs().max(1.0) {
                return Err(step_refused(StepRefusal::Stop, t, h, now, stop).into());
            }
        }
        let Core { model, vars, .. } = &mut self.core;
        match model.do_step(now, h, vars) {
            Ok(()) => {
                self.core.time = now + h;
                self.core.last_successful_time = self.core.time;
                self.core.last_step_status = fmi2Status::fmi2OK as i32;
                Ok(fmi2Status::fmi2OK)
            }
            Err(e) => Err(self.step_failed(now, h, e).into()),
        }
    }

    /// The model refused or failed the step from `now` by `h`.
    #[cold]
    #[inline(never)]
    fn step_failed(&mut self, now: f64, h: f64, e: ModelError) -> Failure {
        let f = "fmi2DoStep";
        match e {
            ModelError::Discard(m) => {
                self.core.state = StepFailed;
                self.core.last_step_status = fmi2Status::fmi2Discard as i32;
                Failure::discard(format!(
                    "{f}: step from t = {now} by h = {h} discarded: {m}"
                ))
            }
            e => prefix(f, &format!("step from t = {now} by h = {h} failed"), e),
        }
    }

    /// `fmi2SetDebugLogging`: `categories` empty means all.
    pub fn set_debug_logging(
        &mut self,
        on: bool,
        categories: &[Option<Result<&str, Vec<u8>>>],
    ) -> CallResult {
        let f = "fmi2SetDebugLogging";
        self.require(f, allowed::SET_DEBUG_LOGGING)?;
        let known = || {
            LOG_CATEGORIES
                .iter()
                .map(|(n, _)| *n)
                .collect::<Vec<_>>()
                .join(", ")
        };
        let mut mask = 0u8;
        for c in categories {
            let name = match c {
                None => {
                    return Err(
                        Failure::error(format!("{f}: category NULL (known: {})", known())).into(),
                    )
                }
                Some(Err(b)) => String::from_utf8_lossy(b).into_owned(),
                Some(Ok(s)) => s.to_string(),
            };
            match LOG_CATEGORIES.iter().position(|(n, _)| *n == name) {
                Some(i) => mask |= 1 << i,
                None => {
                    return Err(Failure::error(format!(
                        "{f}: unknown log category `{name}` (known: {})",
                        known()
                    ))
                    .into())
                }
            }
        }
        if categories.is_empty() {
            mask = ALL_CATEGORIES;
        }
        if on {
            self.enabled |= mask;
        } else {
            self.enabled &= !mask;
        }
        Ok(fmi2Status::fmi2OK)
    }
}

#[cold]
#[inline(never)]
fn not_finite(function: &str, d: &VarDecl, v: f64) -> Failure {
    Failure::error(format!(
        "{function}: `{}` (vr {}) = {v} is not a finite number",
        d.name, d.value_reference
    ))
}

/// Why `fmi2DoStep` refused its arguments.
enum StepRefusal {
    /// `h` is not positive and finite.
    Size,
    /// `t` is not the instance's time `now` within `tol` (the last two arguments).
    Time,
    /// The step from `now` by `h` passes the stop time (the last argument).
    Stop,
}

#[cold]
#[inline(never)]
fn step_refused(why: StepRefusal, t: f64, h: f64, now: f64, x: f64) -> Failure {
    let f = "fmi2DoStep";
    Failure::error(match why {
        StepRefusal::Size => {
            format!("{f}: communicationStepSize = {h} must be positive and finite")
        }
        StepRefusal::Time => format!(
            "{f}: currentCommunicationPoint = {t} does not match the instance's time {now} (tolerance {x:e})"
        ),
        StepRefusal::Stop => format!(
            "{f}: step from {now} by {h} ends after stopTime = {x} given to fmi2SetupExperiment"
        ),
    })
}

fn article(k: Kind) -> &'static str {
    match k {
        Kind::Integer => "an",
        _ => "a",
    }
}

fn prefix(function: &str, what: &str, e: ModelError) -> Failure {
    let mut f = Failure::from(e);
    f.message = format!("{function}: {what}: {}", f.message);
    f
}
