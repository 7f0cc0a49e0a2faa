//! One `fmi2Component` with its log environment.
//!
//! Call sequence (FMI 2.0 CS state machine): `new` (instantiated) → `setup_experiment` →
//! `enter_initialization_mode` → set start values/inputs → `exit_initialization_mode` →
//! (`set_*`/`do_step`/`get_*`)* → `terminate`; `reset` returns to instantiated. `Drop` calls
//! `fmi2FreeInstance`. What the FMU logs goes through [`log`] into the instance's buffer.

mod log;

use std::ffi::{c_char, c_int, c_void, CString};
use std::sync::{Arc, Mutex};

use modeldesc::{Causality, Initial, ScalarVariable, Variability};

use log::{log_sink, LogBuffer, LogEnv};
pub use log::{LogRecord, LogSink};

use super::ffi::{self, Fmi2Component, Fmi2FmuState};
use super::{
    causality_str, effective_initial, lookup, lookup_real, variability_str, BaseType, FmiError,
    Shared, Status,
};

/// How to instantiate.
#[derive(Clone, Default)]
pub struct InstanceOptions {
    /// `loggingOn` of `fmi2Instantiate`: whether the FMU should log at all.
    pub logging_on: bool,
    /// Also print every record to stderr, prefixed with the instance name.
    pub verbose: bool,
    /// Forward every record here as it arrives.
    pub sink: Option<LogSink>,
    /// Record every FMI call (function, instance) here ([`super::Breadcrumb`]).
    pub breadcrumb: Option<std::sync::Arc<super::Breadcrumb>>,
}

impl std::fmt::Debug for InstanceOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InstanceOptions")
            .field("logging_on", &self.logging_on)
            .field("verbose", &self.verbose)
            .field("sink", &self.sink.as_ref().map(|_| "<fn>"))
            .finish()
    }
}

/// Where an instance is in the FMI 2.0 CS state machine (as far as this importer tracks it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Instantiated,
    Initialization,
    Step,
    Terminated,
    /// An FMI call returned fmi2Error.
    Failed,
    /// An FMI call returned fmi2Fatal: no further call is made to the FMU.
    Fatal,
}

/// A saved FMU state (`fmi2FMUstate`), valid for the instance that made it.
#[derive(Debug)]
pub struct FmuState {
    ptr: Fmi2FmuState,
    owner: Fmi2Component,
}

/// One FMI 2.0 Co-Simulation instance.
pub struct Instance {
    component: Fmi2Component,
    name: String,
    mode: Mode,
    env: Box<LogEnv>,
    // The FMU may keep the pointer to the callback struct, so it lives as long as we do.
    _callbacks: Box<ffi::Fmi2CallbackFunctions>,
    shared: Arc<Shared>,
    /// Time spent inside the FMU's functions since [`Instance::enable_timing`] (None: not
    /// measured, the default).
    fmu_time: Option<std::time::Duration>,
    /// Where each FMI call is recorded, and this instance's slot there.
    breadcrumb: Option<(Arc<super::Breadcrumb>, u32)>,
}

/// Evaluates a call into the FMU, adding its duration to the instance's `fmu_time` when
/// timing is on (two clock reads per call; nothing else when it is off).
macro_rules! timed {
    ($self:ident, $call:expr) => {{
        if $self.fmu_time.is_some() {
            let t0 = std::time::Instant::now();
            let r = $call;
            if let Some(t) = $self.fmu_time.as_mut() {
                *t += t0.elapsed();
            }
            r
        } else {
            $call
        }
    }};
}

// SAFETY: FMI 2.0 (section 2.1.4) requires no thread affinity of an instance: its functions may
// be called from any thread as long as calls on one instance are not concurrent. `Instance`
// is Send but not Sync (the raw component pointer keeps it !Sync), so all calls go through one
// owner at a time. The log environment is behind a Mutex and the sink is Send + Sync, in case
// the FMU logs from threads of its own; `Shared` (library handle, fn pointers, description)
// is immutable.
unsafe impl Send for Instance {}

impl Drop for Instance {
    fn drop(&mut self) {
        // After fmi2Fatal not even fmi2FreeInstance may be called (FMI 2.0 section 2.1.3):
        // the instance's memory is left to the process's end.
        if self.shared.fatal().is_some() {
            return;
        }
        // SAFETY: the component came from fmi2Instantiate of this library and is freed once.
        unsafe { (self.shared.fns.free_instance)(self.component) };
    }
}

impl std::fmt::Debug for Instance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Instance")
            .field("name", &self.name)
            .field("mode", &self.mode)
            .finish()
    }
}

impl Instance {
    pub(crate) fn new(
        shared: Arc<Shared>,
        name: &str,
        options: InstanceOptions,
    ) -> Result<Instance, FmiError> {
        let env = Box::new(LogEnv {
            sink: log_sink,
            instance_name: name.to_string(),
            verbose: options.verbose,
            forward: options.sink,
            records: Mutex::new(LogBuffer::default()),
        });
        let callbacks = Box::new(ffi::Fmi2CallbackFunctions {
            logger: ffi::cradle_fmi2_logger,
            allocate_memory: ffi::calloc,
            free_memory: ffi::free,
            step_finished: None,
            component_environment: &*env as *const LogEnv as *mut c_void,
        });
        if let Some(earlier) = shared.fatal() {
            return Err(FmiError::AfterFatal {
                instance: name.to_string(),
                earlier,
            });
        }
        let c_name = CString::new(name).map_err(|_| FmiError::NulInString { name: name.into() })?;
        let guid = CString::new(shared.md.guid.as_str()).map_err(|_| FmiError::NulInString {
            name: "guid".into(),
        })?;
        let uri =
            CString::new(shared.resource_uri.as_str()).map_err(|_| FmiError::NulInString {
                name: "resource URI".into(),
            })?;
        // SAFETY: all strings are NUL-terminated and live across the call; `callbacks` and the
        // environment it points to are boxed and owned by the returned Instance.
        let component = unsafe {
            (shared.fns.instantiate)(
                c_name.as_ptr(),
                ffi::FMI2_CO_SIMULATION,
                guid.as_ptr(),
                uri.as_ptr(),
                &*callbacks,
                ffi::FMI2_FALSE,
                if options.logging_on {
                    ffi::FMI2_TRUE
                } else {
                    ffi::FMI2_FALSE
                },
            )
        };
        if component.is_null() {
            let last_message = env
                .records
                .lock()
                .ok()
                .and_then(|r| r.back().map(|r| r.message.clone()));
            return Err(FmiError::Instantiate {
                instance: name.to_string(),
                last_message,
            });
        }
        Ok(Instance {
            component,
            name: name.to_string(),
            mode: Mode::Instantiated,
            env,
            _callbacks: callbacks,
            shared,
            fmu_time: None,
            breadcrumb: options.breadcrumb.map(|b| {
                let slot = b.register(name);
                (b, slot)
            }),
        })
    }

    /// Starts measuring the time spent inside the FMU's functions (from zero). Covers every
    /// call the master makes after instantiation: setup, initialisation, steps, reset, FMU
    /// states and the typed get/set calls.
    pub fn enable_timing(&mut self) {
        self.fmu_time = Some(std::time::Duration::ZERO);
    }

    /// The time measured since [`Instance::enable_timing`] (None if never enabled).
    pub fn fmu_time(&self) -> Option<std::time::Duration> {
        self.fmu_time
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    pub fn model_description(&self) -> &modeldesc::ModelDescription {
        &self.shared.md
    }

    /// All log records kept so far: the newest 10 000, at most 4 MiB of text (a message is
    /// cut at 64 KiB).
    pub fn log_records(&self) -> Vec<LogRecord> {
        self.env
            .records
            .lock()
            .map(|r| r.records.iter().cloned().collect())
            .unwrap_or_default()
    }

    /// The text of the newest log record.
    pub fn last_log_message(&self) -> Option<String> {
        self.env
            .records
            .lock()
            .ok()
            .and_then(|r| r.back().map(|r| r.message.clone()))
    }

    /// Before each call of `function` into the FMU: refuses it once the FMU returned
    /// fmi2Fatal (on any of its instances), and records it in the breadcrumb.
    fn alive(&self, function: &'static str) -> Result<(), FmiError> {
        if let Some((b, slot)) = &self.breadcrumb {
            b.call(*slot, function);
        }
        match self.shared.fatal() {
            None => Ok(()),
            Some(earlier) => Err(FmiError::AfterFatal {
                instance: self.name.clone(),
                earlier,
            }),
        }
    }

    fn check(&mut self, function: &'static str, raw: c_int) -> Result<Status, FmiError> {
        let status = Status::from_raw(raw);
        match status {
            Status::Ok | Status::Warning => Ok(status),
            _ => {
                if status == Status::Error {
                    self.mode = Mode::Failed;
                }
                if status == Status::Fatal {
                    self.mode = Mode::Fatal;
                    let name = &self.name;
                    self.shared
                        .set_fatal(|| format!("{function} of instance '{name}'"));
                }
                Err(FmiError::Call {
                    function,
                    status,
                    instance: self.name.clone(),
                    last_message: self.last_log_message(),
                })
            }
        }
    }

    // ---- life cycle ----

    /// `fmi2SetDebugLogging` for the given categories (all categories if empty).
    pub fn set_debug_logging(&mut self, on: bool, categories: &[&str]) -> Result<(), FmiError> {
        self.alive("fmi2SetDebugLogging")?;
        let owned: Vec<CString> = categories
            .iter()
            .map(|c| CString::new(*c).map_err(|_| FmiError::NulInString { name: (*c).into() }))
            .collect::<Result<_, _>>()?;
        let ptrs: Vec<*const c_char> = owned.iter().map(|c| c.as_ptr()).collect();
        // SAFETY: `ptrs` holds `ptrs.len()` valid C strings for the call's duration.
        let s = unsafe {
            (self.shared.fns.set_debug_logging)(
                self.component,
                on as c_int,
                ptrs.len(),
                ptrs.as_ptr(),
            )
        };
        self.check("fmi2SetDebugLogging", s).map(drop)
    }

    /// `fmi2SetupExperiment`.
    pub fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start_time: f64,
        stop_time: Option<f64>,
    ) -> Result<(), FmiError> {
        self.alive("fmi2SetupExperiment")?;
        // SAFETY: plain values into a live component.
        let s = timed!(self, unsafe {
            (self.shared.fns.setup_experiment)(
                self.component,
                tolerance.is_some() as c_int,
                tolerance.unwrap_or(0.0),
                start_time,
                stop_time.is_some() as c_int,
                stop_time.unwrap_or(0.0),
            )
        });
        self.check("fmi2SetupExperiment", s).map(drop)
    }

    /// `fmi2EnterInitializationMode`.
    pub fn enter_initialization_mode(&mut self) -> Result<(), FmiError> {
        self.alive("fmi2EnterInitializationMode")?;
        // SAFETY: live component.
        let s = timed!(self, unsafe {
            (self.shared.fns.enter_initialization_mode)(self.component)
        });
        self.check("fmi2EnterInitializationMode", s)?;
        self.mode = Mode::Initialization;
        Ok(())
    }

    /// `fmi2ExitInitializationMode`; the instance is then in step mode.
    pub fn exit_initialization_mode(&mut self) -> Result<(), FmiError> {
        self.alive("fmi2ExitInitializationMode")?;
        // SAFETY: live component.
        let s = timed!(self, unsafe {
            (self.shared.fns.exit_initialization_mode)(self.component)
        });
        self.check("fmi2ExitInitializationMode", s)?;
        self.mode = Mode::Step;
        Ok(())
    }

    /// `fmi2DoStep(t, h, noSetFMUStatePriorToCurrentPoint = true)`. fmi2Discard comes back as
    /// `Err` with `status() == Some(Status::Discard)`.
    pub fn do_step(&mut self, current_time: f64, step_size: f64) -> Result<Status, FmiError> {
        self.alive("fmi2DoStep")?;
        // SAFETY: live component.
        let s = timed!(self, unsafe {
            (self.shared.fns.do_step)(self.component, current_time, step_size, ffi::FMI2_TRUE)
        });
        self.check("fmi2DoStep", s)
    }

    /// `fmi2CancelStep`.
    pub fn cancel_step(&mut self) -> Result<(), FmiError> {
        self.alive("fmi2CancelStep")?;
        // SAFETY: live component.
        let s = unsafe { (self.shared.fns.cancel_step)(self.component) };
        self.check("fmi2CancelStep", s).map(drop)
    }

    /// `fmi2Terminate`.
    pub fn terminate(&mut self) -> Result<(), FmiError> {
        self.alive("fmi2Terminate")?;
        // SAFETY: live component.
        let s = unsafe { (self.shared.fns.terminate)(self.component) };
        self.check("fmi2Terminate", s)?;
        self.mode = Mode::Terminated;
        Ok(())
    }

    /// `fmi2Reset`: back to the instantiated state with start values.
    pub fn reset(&mut self) -> Result<(), FmiError> {
        self.alive("fmi2Reset")?;
        // SAFETY: live component.
        let s = timed!(self, unsafe { (self.shared.fns.reset)(self.component) });
        self.check("fmi2Reset", s)?;
        self.mode = Mode::Instantiated;
        Ok(())
    }

    /// `fmi2GetBooleanStatus(fmi2Terminated)`: whether the FMU asks to end the simulation.
    pub fn terminated_status(&mut self) -> Result<bool, FmiError> {
        self.alive("fmi2GetBooleanStatus")?;
        let mut v: ffi::Fmi2Boolean = 0;
        // SAFETY: one out-value.
        let s = unsafe {
            (self.shared.fns.get_boolean_status)(self.component, ffi::FMI2_TERMINATED, &mut v)
        };
        self.check("fmi2GetBooleanStatus", s)?;
        Ok(v != 0)
    }

    /// `fmi2GetRealStatus(fmi2LastSuccessfulTime)`.
    pub fn last_successful_time(&mut self) -> Result<f64, FmiError> {
        self.alive("fmi2GetRealStatus")?;
        let mut v = 0.0;
        // SAFETY: one out-value.
        let s = unsafe {
            (self.shared.fns.get_real_status)(
                self.component,
                ffi::FMI2_LAST_SUCCESSFUL_TIME,
                &mut v,
            )
        };
        self.check("fmi2GetRealStatus", s)?;
        Ok(v)
    }

    /// `fmi2GetStatus(fmi2DoStepStatus)` (for asynchronous steps).
    pub fn do_step_status(&mut self) -> Result<Status, FmiError> {
        self.alive("fmi2GetStatus")?;
        let mut v: ffi::Fmi2Status = 0;
        // SAFETY: one out-value; kind 0 is fmi2DoStepStatus.
        let s = unsafe { (self.shared.fns.get_status)(self.component, 0, &mut v) };
        self.check("fmi2GetStatus", s)?;
        Ok(Status::from_raw(v))
    }

    /// `fmi2SetRealInputDerivatives`: derivatives of `order` for the inputs `vrs`.
    pub fn set_real_input_derivatives(
        &mut self,
        vrs: &[u32],
        orders: &[i32],
        values: &[f64],
    ) -> Result<(), FmiError> {
        self.alive("fmi2SetRealInputDerivatives")?;
        Self::lengths("fmi2SetRealInputDerivatives", vrs.len(), orders.len())?;
        Self::lengths("fmi2SetRealInputDerivatives", vrs.len(), values.len())?;
        // SAFETY: three slices of vrs.len() elements.
        let s = unsafe {
            (self.shared.fns.set_real_input_derivatives)(
                self.component,
                vrs.as_ptr(),
                vrs.len(),
                orders.as_ptr(),
                values.as_ptr(),
            )
        };
        self.check("fmi2SetRealInputDerivatives", s).map(drop)
    }

    /// `fmi2GetRealOutputDerivatives`.
    pub fn get_real_output_derivatives(
        &mut self,
        vrs: &[u32],
        orders: &[i32],
        values: &mut [f64],
    ) -> Result<(), FmiError> {
        self.alive("fmi2GetRealOutputDerivatives")?;
        Self::lengths("fmi2GetRealOutputDerivatives", vrs.len(), orders.len())?;
        Self::lengths("fmi2GetRealOutputDerivatives", vrs.len(), values.len())?;
        // SAFETY: three slices of vrs.len() elements.
        let s = unsafe {
            (self.shared.fns.get_real_output_derivatives)(
                self.component,
                vrs.as_ptr(),
                vrs.len(),
                orders.as_ptr(),
                values.as_mut_ptr(),
            )
        };
        self.check("fmi2GetRealOutputDerivatives", s).map(drop)
    }

    /// `fmi2GetDirectionalDerivative`: `d_unknown = J * d_known`.
    pub fn get_directional_derivative(
        &mut self,
        unknowns: &[u32],
        knowns: &[u32],
        d_known: &[f64],
        d_unknown: &mut [f64],
    ) -> Result<(), FmiError> {
        self.alive("fmi2GetDirectionalDerivative")?;
        Self::lengths("fmi2GetDirectionalDerivative", knowns.len(), d_known.len())?;
        Self::lengths(
            "fmi2GetDirectionalDerivative",
            unknowns.len(),
            d_unknown.len(),
        )?;
        // SAFETY: slices match the counts passed.
        let s = unsafe {
            (self.shared.fns.get_directional_derivative)(
                self.component,
                unknowns.as_ptr(),
                unknowns.len(),
                knowns.as_ptr(),
                knowns.len(),
                d_known.as_ptr(),
                d_unknown.as_mut_ptr(),
            )
        };
        self.check("fmi2GetDirectionalDerivative", s).map(drop)
    }

    // `fmi2GetIntegerStatus` / `fmi2GetStringStatus` have no status kind defined for them
    // in FMI 2.0 CS that a master needs; they are resolved (as required) but not wrapped.

    // ---- FMU state ----

    fn require_state_support(&self, serialize: bool) -> Result<(), FmiError> {
        let cs = self
            .shared
            .md
            .co_simulation
            .as_ref()
            .expect("checked at load");
        if !cs.can_get_and_set_fmu_state {
            return Err(FmiError::Unsupported {
                what: "getting and setting the FMU state",
                flag: "canGetAndSetFMUstate",
            });
        }
        if serialize && !cs.can_serialize_fmu_state {
            return Err(FmiError::Unsupported {
                what: "serializing the FMU state",
                flag: "canSerializeFMUstate",
            });
        }
        Ok(())
    }

    fn own(&self, state: &FmuState) -> Result<(), FmiError> {
        if state.owner == self.component {
            Ok(())
        } else {
            Err(FmiError::ForeignState)
        }
    }

    /// `fmi2GetFMUstate` into a new state.
    pub fn get_fmu_state(&mut self) -> Result<FmuState, FmiError> {
        self.alive("fmi2GetFMUstate")?;
        self.require_state_support(false)?;
        let mut ptr: Fmi2FmuState = std::ptr::null_mut();
        // SAFETY: NULL in-pointer asks the FMU to allocate a new state.
        let s = timed!(self, unsafe {
            (self.shared.fns.get_fmu_state)(self.component, &mut ptr)
        });
        self.check("fmi2GetFMUstate", s)?;
        Ok(FmuState {
            ptr,
            owner: self.component,
        })
    }

    /// `fmi2GetFMUstate` overwriting an existing state.
    pub fn update_fmu_state(&mut self, state: &mut FmuState) -> Result<(), FmiError> {
        self.alive("fmi2GetFMUstate")?;
        self.own(state)?;
        // SAFETY: the state came from this instance.
        let s = timed!(self, unsafe {
            (self.shared.fns.get_fmu_state)(self.component, &mut state.ptr)
        });
        self.check("fmi2GetFMUstate", s).map(drop)
    }

    /// `fmi2SetFMUstate`.
    pub fn set_fmu_state(&mut self, state: &FmuState) -> Result<(), FmiError> {
        self.alive("fmi2SetFMUstate")?;
        self.own(state)?;
        // SAFETY: the state came from this instance.
        let s = timed!(self, unsafe {
            (self.shared.fns.set_fmu_state)(self.component, state.ptr)
        });
        self.check("fmi2SetFMUstate", s).map(drop)
    }

    /// `fmi2FreeFMUstate`.
    pub fn free_fmu_state(&mut self, mut state: FmuState) -> Result<(), FmiError> {
        self.alive("fmi2FreeFMUstate")?;
        self.own(&state)?;
        // SAFETY: the state came from this instance and is consumed here.
        let s = timed!(self, unsafe {
            (self.shared.fns.free_fmu_state)(self.component, &mut state.ptr)
        });
        self.check("fmi2FreeFMUstate", s).map(drop)
    }

    /// `fmi2SerializedFMUstateSize` + `fmi2SerializeFMUstate`.
    pub fn serialize_fmu_state(&mut self, state: &FmuState) -> Result<Vec<u8>, FmiError> {
        self.alive("fmi2SerializeFMUstate")?;
        self.require_state_support(true)?;
        self.own(state)?;
        let mut size = 0usize;
        // SAFETY: one out-value.
        let s = unsafe {
            (self.shared.fns.serialized_fmu_state_size)(self.component, state.ptr, &mut size)
        };
        self.check("fmi2SerializedFMUstateSize", s)?;
        let mut bytes = vec![0u8; size];
        // SAFETY: `bytes` has exactly `size` bytes.
        let s = unsafe {
            (self.shared.fns.serialize_fmu_state)(
                self.component,
                state.ptr,
                bytes.as_mut_ptr() as *mut c_char,
                size,
            )
        };
        self.check("fmi2SerializeFMUstate", s)?;
        Ok(bytes)
    }

    /// `fmi2DeSerializeFMUstate` into a new state.
    pub fn deserialize_fmu_state(&mut self, bytes: &[u8]) -> Result<FmuState, FmiError> {
        self.alive("fmi2DeSerializeFMUstate")?;
        self.require_state_support(true)?;
        let mut ptr: Fmi2FmuState = std::ptr::null_mut();
        // SAFETY: `bytes` is valid for its length during the call.
        let s = unsafe {
            (self.shared.fns.deserialize_fmu_state)(
                self.component,
                bytes.as_ptr() as *const c_char,
                bytes.len(),
                &mut ptr,
            )
        };
        self.check("fmi2DeSerializeFMUstate", s)?;
        Ok(FmuState {
            ptr,
            owner: self.component,
        })
    }

    // ---- raw value-reference access (hot loop) ----

    fn lengths(function: &'static str, vrs: usize, values: usize) -> Result<(), FmiError> {
        if vrs == values {
            Ok(())
        } else {
            Err(FmiError::LengthMismatch {
                function,
                vrs,
                values,
            })
        }
    }

    /// `fmi2GetReal` by value references.
    pub fn get_real_vr(&mut self, vrs: &[u32], values: &mut [f64]) -> Result<(), FmiError> {
        self.alive("fmi2GetReal")?;
        Self::lengths("fmi2GetReal", vrs.len(), values.len())?;
        // SAFETY: both slices have vrs.len() elements.
        let s = timed!(self, unsafe {
            (self.shared.fns.get_real)(self.component, vrs.as_ptr(), vrs.len(), values.as_mut_ptr())
        });
        self.check("fmi2GetReal", s).map(drop)
    }

    /// `fmi2SetReal` by value references.
    pub fn set_real_vr(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), FmiError> {
        self.alive("fmi2SetReal")?;
        Self::lengths("fmi2SetReal", vrs.len(), values.len())?;
        // SAFETY: both slices have vrs.len() elements.
        let s = timed!(self, unsafe {
            (self.shared.fns.set_real)(self.component, vrs.as_ptr(), vrs.len(), values.as_ptr())
        });
        self.check("fmi2SetReal", s).map(drop)
    }

    /// `fmi2GetInteger` by value references.
    pub fn get_integer_vr(&mut self, vrs: &[u32], values: &mut [i32]) -> Result<(), FmiError> {
        self.alive("fmi2GetInteger")?;
        Self::lengths("fmi2GetInteger", vrs.len(), values.len())?;
        // SAFETY: both slices have vrs.len() elements; fmi2Integer is c_int = i32.
        let s = timed!(self, unsafe {
            (self.shared.fns.get_integer)(
                self.component,
                vrs.as_ptr(),
                vrs.len(),
                values.as_mut_ptr(),
            )
        });
        self.check("fmi2GetInteger", s).map(drop)
    }

    /// `fmi2SetInteger` by value references.
    pub fn set_integer_vr(&mut self, vrs: &[u32], values: &[i32]) -> Result<(), FmiError> {
        self.alive("fmi2SetInteger")?;
        Self::lengths("fmi2SetInteger", vrs.len(), values.len())?;
        // SAFETY: both slices have vrs.len() elements.
        let s = timed!(self, unsafe {
            (self.shared.fns.set_integer)(self.component, vrs.as_ptr(), vrs.len(), values.as_ptr())
        });
        self.check("fmi2SetInteger", s).map(drop)
    }

    /// `fmi2GetBoolean` by value references.
    pub fn get_boolean_vr(&mut self, vrs: &[u32], values: &mut [bool]) -> Result<(), FmiError> {
        self.alive("fmi2GetBoolean")?;
        Self::lengths("fmi2GetBoolean", vrs.len(), values.len())?;
        // Chunks through a stack buffer: fmi2Boolean is a C int, not a Rust bool.
        let mut buf = [0 as ffi::Fmi2Boolean; 64];
        for (vr, out) in vrs.chunks(64).zip(values.chunks_mut(64)) {
            // SAFETY: `buf` has room for vr.len() <= 64 values.
            let s = timed!(self, unsafe {
                (self.shared.fns.get_boolean)(
                    self.component,
                    vr.as_ptr(),
                    vr.len(),
                    buf.as_mut_ptr(),
                )
            });
            self.check("fmi2GetBoolean", s)?;
            for (o, b) in out.iter_mut().zip(buf.iter()) {
                *o = *b != 0;
            }
        }
        Ok(())
    }

    /// `fmi2SetBoolean` by value references.
    pub fn set_boolean_vr(&mut self, vrs: &[u32], values: &[bool]) -> Result<(), FmiError> {
        self.alive("fmi2SetBoolean")?;
        Self::lengths("fmi2SetBoolean", vrs.len(), values.len())?;
        let mut buf = [0 as ffi::Fmi2Boolean; 64];
        for (vr, vals) in vrs.chunks(64).zip(values.chunks(64)) {
            for (b, v) in buf.iter_mut().zip(vals.iter()) {
                *b = *v as ffi::Fmi2Boolean;
            }
            // SAFETY: `buf` holds vr.len() <= 64 values.
            let s = timed!(self, unsafe {
                (self.shared.fns.set_boolean)(self.component, vr.as_ptr(), vr.len(), buf.as_ptr())
            });
            self.check("fmi2SetBoolean", s)?;
        }
        Ok(())
    }

    // ---- typed access by name ----

    fn settable(&self, var: &ScalarVariable) -> Result<(), FmiError> {
        let initial = effective_initial(var);
        let input = var.causality == Causality::Input;
        let ok = var.variability != Variability::Constant
            && match self.mode {
                // FMI 2.0 CS state machine, section 4.2.4 (same rule as FMPy's
                // settable_in_instantiated / settable_in_initialization_mode).
                Mode::Instantiated => {
                    input || matches!(initial, Some(Initial::Exact | Initial::Approx))
                }
                Mode::Initialization => {
                    input
                        || initial == Some(Initial::Exact)
                        || (var.causality != Causality::Parameter
                            && var.variability == Variability::Tunable)
                }
                Mode::Step => {
                    input
                        || (var.causality == Causality::Parameter
                            && var.variability == Variability::Tunable)
                }
                Mode::Terminated | Mode::Failed | Mode::Fatal => false,
            };
        if ok {
            Ok(())
        } else {
            Err(FmiError::NotSettable {
                name: var.name.clone(),
                causality: causality_str(var.causality),
                variability: variability_str(var.variability),
                when: match self.mode {
                    Mode::Instantiated => "before initialization",
                    Mode::Initialization => "in initialization mode",
                    Mode::Step => "during stepping",
                    Mode::Terminated => "after termination",
                    Mode::Failed => "after a failed call",
                    Mode::Fatal => "after fmi2Fatal",
                },
            })
        }
    }

    /// Whether `var` may be set in the current mode (FMI 2.0 CS state machine).
    pub fn is_settable(&self, var: &ScalarVariable) -> bool {
        self.settable(var).is_ok()
    }

    /// Value reference of the Real `name`, checking the unit if one is expected.
    pub fn real_vr(&self, name: &str, unit: Option<&str>) -> Result<u32, FmiError> {
        lookup_real(&self.shared, name, unit).map(|v| v.value_reference)
    }

    /// Reads the Real variable `name`.
    pub fn get_real(&mut self, name: &str) -> Result<f64, FmiError> {
        let vr = lookup(&self.shared, name, BaseType::Real)?.value_reference;
        let mut v = [0.0];
        self.get_real_vr(&[vr], &mut v)?;
        Ok(v[0])
    }

    /// Reads the Real `name`, refusing if its unit is not `unit`.
    pub fn get_real_in(&mut self, name: &str, unit: &str) -> Result<f64, FmiError> {
        let vr = lookup_real(&self.shared, name, Some(unit))?.value_reference;
        let mut v = [0.0];
        self.get_real_vr(&[vr], &mut v)?;
        Ok(v[0])
    }

    /// Sets the Real `name`, refusing variables that cannot be set now (e.g. outputs).
    pub fn set_real(&mut self, name: &str, value: f64) -> Result<(), FmiError> {
        let shared = self.shared.clone();
        let var = lookup(&shared, name, BaseType::Real)?;
        self.settable(var)?;
        self.set_real_vr(&[var.value_reference], &[value])
    }

    /// Sets the Real `name` given in `unit`, which must be the variable's unit.
    pub fn set_real_in(&mut self, name: &str, value: f64, unit: &str) -> Result<(), FmiError> {
        lookup_real(&self.shared, name, Some(unit))?;
        self.set_real(name, value)
    }

    /// Reads the Integer (or Enumeration) `name`.
    pub fn get_integer(&mut self, name: &str) -> Result<i32, FmiError> {
        let vr = lookup(&self.shared, name, BaseType::Integer)?.value_reference;
        let mut v = [0];
        self.get_integer_vr(&[vr], &mut v)?;
        Ok(v[0])
    }

    /// Sets the Integer (or Enumeration) `name`.
    pub fn set_integer(&mut self, name: &str, value: i32) -> Result<(), FmiError> {
        let shared = self.shared.clone();
        let var = lookup(&shared, name, BaseType::Integer)?;
        self.settable(var)?;
        self.set_integer_vr(&[var.value_reference], &[value])
    }

    /// Reads the Boolean `name`.
    pub fn get_boolean(&mut self, name: &str) -> Result<bool, FmiError> {
        let vr = lookup(&self.shared, name, BaseType::Boolean)?.value_reference;
        let mut v = [false];
        self.get_boolean_vr(&[vr], &mut v)?;
        Ok(v[0])
    }

    /// Sets the Boolean `name`.
    pub fn set_boolean(&mut self, name: &str, value: bool) -> Result<(), FmiError> {
        let shared = self.shared.clone();
        let var = lookup(&shared, name, BaseType::Boolean)?;
        self.settable(var)?;
        self.set_boolean_vr(&[var.value_reference], &[value])
    }

    /// Reads the String `name`.
    pub fn get_string(&mut self, name: &str) -> Result<String, FmiError> {
        self.alive("fmi2GetString")?;
        let vr = lookup(&self.shared, name, BaseType::String)?.value_reference;
        let mut p: ffi::Fmi2String = std::ptr::null();
        // SAFETY: one value reference, one out-pointer.
        let s = unsafe { (self.shared.fns.get_string)(self.component, &vr, 1, &mut p) };
        self.check("fmi2GetString", s)?;
        // SAFETY: the FMU returns a string valid until its next call; we copy it at once.
        Ok(unsafe { super::cstr_to_string(p) })
    }

    /// Sets the String `name`.
    pub fn set_string(&mut self, name: &str, value: &str) -> Result<(), FmiError> {
        self.alive("fmi2SetString")?;
        let shared = self.shared.clone();
        let var = lookup(&shared, name, BaseType::String)?;
        self.settable(var)?;
        let c = CString::new(value).map_err(|_| FmiError::NulInString { name: name.into() })?;
        let p = c.as_ptr();
        // SAFETY: one value reference, one valid C string for the call's duration.
        let s =
            unsafe { (self.shared.fns.set_string)(self.component, &var.value_reference, 1, &p) };
        self.check("fmi2SetString", s).map(drop)
    }
}
