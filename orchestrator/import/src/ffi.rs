//! The FMI 2.0 C types and the table of every function a Co-Simulation FMU must export.
//!
//! `Fmi2Functions::resolve` looks each symbol up in the opened shared library; the first one
//! that is missing is named in the error. The pointers stay valid for as long as the `Library`
//! they came from is loaded, which `super::Shared` guarantees by owning both.

use std::ffi::{c_char, c_int, c_void};

pub type Fmi2Component = *mut c_void;
pub type Fmi2ComponentEnvironment = *mut c_void;
pub type Fmi2FmuState = *mut c_void;
pub type Fmi2ValueReference = u32;
pub type Fmi2Real = f64;
pub type Fmi2Integer = c_int;
pub type Fmi2Boolean = c_int;
pub type Fmi2String = *const c_char;
pub type Fmi2Byte = c_char;
pub type Fmi2Status = c_int;
pub type Fmi2Type = c_int;
pub type Fmi2StatusKind = c_int;

pub const FMI2_TRUE: Fmi2Boolean = 1;
pub const FMI2_FALSE: Fmi2Boolean = 0;
pub const FMI2_CO_SIMULATION: Fmi2Type = 1;
pub const FMI2_LAST_SUCCESSFUL_TIME: Fmi2StatusKind = 2;
pub const FMI2_TERMINATED: Fmi2StatusKind = 3;

/// The FMI 2.0 logger: `void logger(env, instanceName, status, category, message, ...)`.
pub type Fmi2CallbackLogger = unsafe extern "C" fn(
    Fmi2ComponentEnvironment,
    Fmi2String,
    Fmi2Status,
    Fmi2String,
    Fmi2String,
    ...
);
pub type Fmi2CallbackAllocateMemory = unsafe extern "C" fn(usize, usize) -> *mut c_void;
pub type Fmi2CallbackFreeMemory = unsafe extern "C" fn(*mut c_void);
pub type Fmi2StepFinished = unsafe extern "C" fn(Fmi2ComponentEnvironment, Fmi2Status);

/// `fmi2CallbackFunctions` (FMI 2.0 section 2.1.5).
#[repr(C)]
pub struct Fmi2CallbackFunctions {
    pub logger: Fmi2CallbackLogger,
    pub allocate_memory: Fmi2CallbackAllocateMemory,
    pub free_memory: Fmi2CallbackFreeMemory,
    pub step_finished: Option<Fmi2StepFinished>,
    pub component_environment: Fmi2ComponentEnvironment,
}

extern "C" {
    /// The C shim of `src/logger.c`.
    pub fn cradle_fmi2_logger(
        env: Fmi2ComponentEnvironment,
        instance_name: Fmi2String,
        status: Fmi2Status,
        category: Fmi2String,
        message: Fmi2String,
        ...
    );
    pub fn calloc(n: usize, size: usize) -> *mut c_void;
    pub fn free(p: *mut c_void);
}

macro_rules! fmi2_functions {
    ($($field:ident = $sym:literal : fn($($arg:ty),*) $(-> $ret:ty)?;)*) => {
        /// Every FMI 2.0 Co-Simulation function, as resolved from the FMU's shared library.
        /// (fmi2GetIntegerStatus and fmi2GetStringStatus are required exports but FMI 2.0
        /// defines no status kind a master needs from them, so they are resolved, not called.)
        #[allow(clippy::type_complexity, dead_code)]
        pub struct Fmi2Functions {
            $(pub $field: unsafe extern "C" fn($($arg),*) $(-> $ret)?,)*
        }

        impl Fmi2Functions {
            /// The names of all required symbols, in the order they are resolved.
            pub const SYMBOLS: &'static [&'static str] = &[$($sym),*];

            /// Resolves every symbol.
            ///
            /// # Safety
            /// `lib` must be an FMI 2.0 FMU binary, so that each symbol has the signature of
            /// the FMI 2.0 standard header; the returned pointers must not outlive `lib`.
            pub unsafe fn resolve(
                lib: &libloading::Library,
            ) -> Result<Fmi2Functions, (&'static str, libloading::Error)> {
                Ok(Fmi2Functions {
                    $($field: *lib
                        .get::<unsafe extern "C" fn($($arg),*) $(-> $ret)?>(concat!($sym, "\0").as_bytes())
                        .map_err(|e| ($sym, e))?,)*
                })
            }
        }
    };
}

fmi2_functions! {
    get_types_platform = "fmi2GetTypesPlatform": fn() -> *const c_char;
    get_version = "fmi2GetVersion": fn() -> *const c_char;
    set_debug_logging = "fmi2SetDebugLogging": fn(Fmi2Component, Fmi2Boolean, usize, *const Fmi2String) -> Fmi2Status;
    instantiate = "fmi2Instantiate": fn(Fmi2String, Fmi2Type, Fmi2String, Fmi2String, *const Fmi2CallbackFunctions, Fmi2Boolean, Fmi2Boolean) -> Fmi2Component;
    free_instance = "fmi2FreeInstance": fn(Fmi2Component);
    setup_experiment = "fmi2SetupExperiment": fn(Fmi2Component, Fmi2Boolean, Fmi2Real, Fmi2Real, Fmi2Boolean, Fmi2Real) -> Fmi2Status;
    enter_initialization_mode = "fmi2EnterInitializationMode": fn(Fmi2Component) -> Fmi2Status;
    exit_initialization_mode = "fmi2ExitInitializationMode": fn(Fmi2Component) -> Fmi2Status;
    terminate = "fmi2Terminate": fn(Fmi2Component) -> Fmi2Status;
    reset = "fmi2Reset": fn(Fmi2Component) -> Fmi2Status;
    get_real = "fmi2GetReal": fn(Fmi2Component, *const Fmi2ValueReference, usize, *mut Fmi2Real) -> Fmi2Status;
    get_integer = "fmi2GetInteger": fn(Fmi2Component, *const Fmi2ValueReference, usize, *mut Fmi2Integer) -> Fmi2Status;
    get_boolean = "fmi2GetBoolean": fn(Fmi2Component, *const Fmi2ValueReference, usize, *mut Fmi2Boolean) -> Fmi2Status;
    get_string = "fmi2GetString": fn(Fmi2Component, *const Fmi2ValueReference, usize, *mut Fmi2String) -> Fmi2Status;
    set_real = "fmi2SetReal": fn(Fmi2Component, *const Fmi2ValueReference, usize, *const Fmi2Real) -> Fmi2Status;
    set_integer = "fmi2SetInteger": fn(Fmi2Component, *const Fmi2ValueReference, usize, *const Fmi2Integer) -> Fmi2Status;
    set_boolean = "fmi2SetBoolean": fn(Fmi2Component, *const Fmi2ValueReference, usize, *const Fmi2Boolean) -> Fmi2Status;
    set_string = "fmi2SetString": fn(Fmi2Component, *const Fmi2ValueReference, usize, *const Fmi2String) -> Fmi2Status;
    get_fmu_state = "fmi2GetFMUstate": fn(Fmi2Component, *mut Fmi2FmuState) -> Fmi2Status;
    set_fmu_state = "fmi2SetFMUstate": fn(Fmi2Component, Fmi2FmuState) -> Fmi2Status;
    free_fmu_state = "fmi2FreeFMUstate": fn(Fmi2Component, *mut Fmi2FmuState) -> Fmi2Status;
    serialized_fmu_state_size = "fmi2SerializedFMUstateSize": fn(Fmi2Component, Fmi2FmuState, *mut usize) -> Fmi2Status;
    serialize_fmu_state = "fmi2SerializeFMUstate": fn(Fmi2Component, Fmi2FmuState, *mut Fmi2Byte, usize) -> Fmi2Status;
    deserialize_fmu_state = "fmi2DeSerializeFMUstate": fn(Fmi2Component, *const Fmi2Byte, usize, *mut Fmi2FmuState) -> Fmi2Status;
    get_directional_derivative = "fmi2GetDirectionalDerivative": fn(Fmi2Component, *const Fmi2ValueReference, usize, *const Fmi2ValueReference, usize, *const Fmi2Real, *mut Fmi2Real) -> Fmi2Status;
    set_real_input_derivatives = "fmi2SetRealInputDerivatives": fn(Fmi2Component, *const Fmi2ValueReference, usize, *const Fmi2Integer, *const Fmi2Real) -> Fmi2Status;
    get_real_output_derivatives = "fmi2GetRealOutputDerivatives": fn(Fmi2Component, *const Fmi2ValueReference, usize, *const Fmi2Integer, *mut Fmi2Real) -> Fmi2Status;
    do_step = "fmi2DoStep": fn(Fmi2Component, Fmi2Real, Fmi2Real, Fmi2Boolean) -> Fmi2Status;
    cancel_step = "fmi2CancelStep": fn(Fmi2Component) -> Fmi2Status;
    get_status = "fmi2GetStatus": fn(Fmi2Component, Fmi2StatusKind, *mut Fmi2Status) -> Fmi2Status;
    get_real_status = "fmi2GetRealStatus": fn(Fmi2Component, Fmi2StatusKind, *mut Fmi2Real) -> Fmi2Status;
    get_integer_status = "fmi2GetIntegerStatus": fn(Fmi2Component, Fmi2StatusKind, *mut Fmi2Integer) -> Fmi2Status;
    get_boolean_status = "fmi2GetBooleanStatus": fn(Fmi2Component, Fmi2StatusKind, *mut Fmi2Boolean) -> Fmi2Status;
    get_string_status = "fmi2GetStringStatus": fn(Fmi2Component, Fmi2StatusKind, *mut Fmi2String) -> Fmi2Status;
}
