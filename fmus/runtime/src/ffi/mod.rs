//! The C entry points, generic over the model. [`export_fmu!`](crate::export_fmu) expands to
//! one `#[no_mangle] extern "C"` function per FMI 2.0 CS function, each forwarding to the
//! function of the same role here.
//!
//! Every function here does, in order: null checks on the component and on the arrays,
//! `catch_unwind` (a panic becomes `fmi2Fatal`, the instance moves to Fatal and the panic
//! message is logged), the `logCalls` trace, then the call into [`Instance`]. A failure is
//! logged through the master's logger and applies its state transition ([`Instance::fail`]).
//! The FMU-state functions and the serialized state's envelope are in the submodule `state`.
//!
//! # Safety
//! All functions are `unsafe`: the master must pass pointers as FMI 2.0 prescribes (a
//! component returned by `fmi2Instantiate` of this model and not yet freed, arrays of at
//! least `nvr` elements, NUL-terminated strings). Null pointers are checked, not assumed.

// The safety contract of every function is the one in the module docs above.
#![allow(clippy::missing_safety_doc)]

use crate::describe;
use crate::fmi2::*;
use crate::instance::{allowed, call_logger, CallResult, Category, Failure, Instance, States};
use crate::Model;
use std::any::Any;
use std::ffi::{c_char, c_int, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

use fmi2Status::*;

mod state;
pub use state::*;

fn panic_message(p: &Box<dyn Any + Send>) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "panic with a non-string payload".to_string()
    }
}

/// Runs `body` on the instance behind `c`. A null `c` is `fmi2Error` (nothing to log to).
///
/// This is the hot path of every call, so everything that only happens when logging is on
/// or a call fails (formatting, logging, the state transition) is out of line.
#[inline(always)]
unsafe fn with<M: Model>(
    c: fmi2Component,
    function: &'static str,
    args: impl FnOnce() -> String,
    body: impl FnOnce(&mut Instance<M>) -> CallResult,
) -> fmi2Status {
    if c.is_null() {
        return fmi2Error;
    }
    let inst = c as *mut Instance<M>;
    let r = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: `c` is a live component of this model (caller's contract).
        let i = unsafe { &mut *inst };
        if i.enabled(Category::Calls) {
            trace_call(i, function, args);
        }
        body(i)
    }));
    match r {
        Ok(Ok(s)) => s,
        // SAFETY: as above; the borrow inside the closure has ended.
        Ok(Err(f)) => failed(unsafe { &mut *inst }, *f),
        Err(p) => panicked(unsafe { &mut *inst }, function, p),
    }
}

/// The `logCalls` line of a call: `function(args)`.
#[cold]
#[inline(never)]
fn trace_call<M: Model>(i: &Instance<M>, function: &str, args: impl FnOnce() -> String) {
    i.log(fmi2OK, Category::Calls, &format!("{function}({})", args()));
}

#[cold]
#[inline(never)]
fn failed<M: Model>(i: &mut Instance<M>, f: Failure) -> fmi2Status {
    i.fail(f)
}

#[cold]
#[inline(never)]
fn panicked<M: Model>(i: &mut Instance<M>, function: &str, p: Box<dyn Any + Send>) -> fmi2Status {
    i.fail(Failure {
        status: fmi2Fatal,
        message: format!("{function}: panic inside the FMU: {}", panic_message(&p)),
    })
}

/// `nvr` elements at `p`, or a failure naming the array if it is null while `nvr > 0`.
#[inline]
unsafe fn slice<'a, T>(
    function: &str,
    what: &str,
    p: *const T,
    n: usize,
) -> Result<&'a [T], Failure> {
    if n == 0 {
        Ok(&[])
    } else if p.is_null() {
        Err(null_array(function, what, n))
    } else {
        // SAFETY: caller's contract: `p` points to `n` elements.
        Ok(unsafe { std::slice::from_raw_parts(p, n) })
    }
}

#[inline]
unsafe fn slice_mut<'a, T>(
    function: &str,
    what: &str,
    p: *mut T,
    n: usize,
) -> Result<&'a mut [T], Failure> {
    if n == 0 {
        Ok(&mut [])
    } else if p.is_null() {
        Err(null_array(function, what, n))
    } else {
        // SAFETY: caller's contract.
        Ok(unsafe { std::slice::from_raw_parts_mut(p, n) })
    }
}

#[cold]
#[inline(never)]
fn null_array(function: &str, what: &str, n: usize) -> Failure {
    Failure::error(format!("{function}: {what} is NULL but nvr = {n}"))
}

/// A C string argument: `None` if NULL, `Err(bytes)` if not UTF-8.
unsafe fn c_str<'a>(p: *const c_char) -> Option<Result<&'a str, Vec<u8>>> {
    if p.is_null() {
        None
    } else {
        // SAFETY: caller's contract: NUL-terminated.
        let s = unsafe { CStr::from_ptr(p) };
        Some(s.to_str().map_err(|_| s.to_bytes().to_vec()))
    }
}

pub fn get_types_platform() -> fmi2String {
    TYPES_PLATFORM.as_ptr()
}

pub fn get_version() -> fmi2String {
    VERSION.as_ptr()
}

/// The path of an `fmuResourceLocation` URI: `file:///p`, `file://localhost/p` or `file:/p`,
/// percent-decoded. `None` for other schemes or malformed escapes.
pub fn resource_path(uri: &str) -> Option<PathBuf> {
    let rest = uri.strip_prefix("file:")?;
    let path = if let Some(r) = rest.strip_prefix("//") {
        // authority: empty or localhost
        let slash = r.find('/')?;
        let (host, p) = r.split_at(slash);
        if !(host.is_empty() || host.eq_ignore_ascii_case("localhost")) {
            return None;
        }
        p
    } else if rest.starts_with('/') {
        rest
    } else {
        return None;
    };
    let b = path.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    use std::os::unix::ffi::OsStringExt;
    Some(PathBuf::from(std::ffi::OsString::from_vec(out)))
}

/// `fmi2Instantiate`. `fmu_type` is taken as `int` (an out-of-range C enum would be UB in
/// Rust). Returns NULL, after logging why when there is a logger, if the GUID differs, the
/// type is not Co-Simulation, an argument is NULL or the model cannot be created.
pub unsafe fn instantiate<M: Model>(
    instance_name: fmi2String,
    fmu_type: c_int,
    fmu_guid: fmi2String,
    resource_location: fmi2String,
    functions: *const fmi2CallbackFunctions,
    visible: fmi2Boolean,
    logging_on: fmi2Boolean,
) -> fmi2Component {
    let guid = || std::borrow::Cow::Owned(describe::guid::<M>());
    unsafe {
        instantiate_with::<M>(
            &guid,
            instance_name,
            fmu_type,
            fmu_guid,
            resource_location,
            functions,
            visible,
            logging_on,
        )
    }
}

/// [`instantiate`] with the binary's GUID given by `binary_guid` (called once, inside the
/// panic guard). [`export_fmu!`](crate::export_fmu) passes one that computes
/// [`describe::guid`] once per loaded binary and remembers it: the GUID is a constant of the
/// binary (a hash of its model description), and computing it (writing the whole description
/// and hashing it) was most of an instantiation, e.g. 0.65 ms of the Controller FMU's.
#[allow(clippy::too_many_arguments)]
pub unsafe fn instantiate_with<M: Model>(
    binary_guid: &dyn Fn() -> std::borrow::Cow<'static, str>,
    instance_name: fmi2String,
    fmu_type: c_int,
    fmu_guid: fmi2String,
    resource_location: fmi2String,
    functions: *const fmi2CallbackFunctions,
    _visible: fmi2Boolean,
    logging_on: fmi2Boolean,
) -> fmi2Component {
    if functions.is_null() {
        return std::ptr::null_mut();
    }
    // SAFETY: non-null, caller's contract.
    let cb = unsafe { *functions };
    let Some(logger) = cb.logger else {
        return std::ptr::null_mut();
    };
    let env = cb.componentEnvironment;
    let r = catch_unwind(AssertUnwindSafe(
        || -> Result<Box<Instance<M>>, (fmi2Status, String)> {
            let refuse = |m: String| Err((fmi2Error, format!("fmi2Instantiate: {m}")));
            let name = match unsafe { c_str(instance_name) } {
                None => return refuse("instanceName is NULL".into()),
                Some(Err(b)) => String::from_utf8_lossy(&b).into_owned(),
                Some(Ok(s)) => s.to_string(),
            };
            if fmu_type != fmi2Type::fmi2CoSimulation as c_int {
                return refuse(format!(
                    "fmuType = {fmu_type}: {} supports Co-Simulation (fmi2CoSimulation = 1) only",
                    M::INFO.model_name
                ));
            }
            let guid = binary_guid().into_owned();
            match unsafe { c_str(fmu_guid) } {
            Some(Ok(g)) if g == guid => {}
            Some(Ok(g)) => {
                return refuse(format!(
                    "fmuGUID {g} does not match this binary's {guid}: modelDescription.xml and binary come from different builds"
                ))
            }
            _ => return refuse("fmuGUID is NULL or not UTF-8".into()),
        }
            let mut warning = None;
            let resources = match unsafe { c_str(resource_location) } {
                None => None,
                Some(Ok(uri)) => {
                    let p = resource_path(uri);
                    if p.is_none() {
                        warning = Some(format!(
                        "fmi2Instantiate: fmuResourceLocation `{uri}` is not a file: URI; continuing without resources"
                    ));
                    }
                    p
                }
                Some(Err(_)) => None,
            };
            let core = Instance::<M>::fresh_core(resources.as_deref()).map_err(|e| {
                let f = Failure::from(e);
                (
                    f.status,
                    format!(
                        "fmi2Instantiate: the model could not be created: {}",
                        f.message
                    ),
                )
            })?;
            let inst = Box::new(Instance {
                name: CString::new(name.replace('\0', "")).unwrap_or_default(),
                env,
                logger,
                guid,
                decls: <M::Vars as crate::Variables>::decls(),
                resources,
                enabled: if logging_on != fmi2False {
                    crate::instance::ALL_CATEGORIES
                } else {
                    crate::instance::DEFAULT_CATEGORIES
                },
                core,
                strings: Vec::new(),
            });
            if let Some(w) = warning {
                inst.log(fmi2Warning, Category::StatusWarning, &w);
            }
            inst.trace(|| format!("fmi2Instantiate(instanceName={name:?}, fmuType={fmu_type}, loggingOn={logging_on})"));
            Ok(inst)
        },
    ));
    let fail = |status: fmi2Status, msg: &str| {
        // SAFETY: the logger is non-null; the name, if any, is the master's C string.
        let name = if instance_name.is_null() {
            c"?".as_ptr()
        } else {
            instance_name
        };
        unsafe { call_logger(logger, env, name, status, Category::for_status(status), msg) }
    };
    match r {
        Ok(Ok(inst)) => Box::into_raw(inst) as fmi2Component,
        Ok(Err((status, msg))) => {
            fail(status, &msg);
            std::ptr::null_mut()
        }
        Err(p) => {
            fail(
                fmi2Fatal,
                &format!(
                    "fmi2Instantiate: panic inside the FMU: {}",
                    panic_message(&p)
                ),
            );
            std::ptr::null_mut()
        }
    }
}

/// `fmi2FreeInstance`: NULL is ignored.
pub unsafe fn free_instance<M: Model>(c: fmi2Component) {
    if c.is_null() {
        return;
    }
    // SAFETY: caller's contract: a live component of this model, not used after this call.
    let b = unsafe { Box::from_raw(c as *mut Instance<M>) };
    b.trace(|| "fmi2FreeInstance()".into());
    if !allowed::FREE_INSTANCE.contains(b.state()) {
        b.log(
            fmi2Warning,
            Category::StatusWarning,
            "fmi2FreeInstance: freeing in an unexpected state",
        );
    }
    // A panicking Drop of the model must not unwind into C.
    let _ = catch_unwind(AssertUnwindSafe(move || drop(b)));
}

pub unsafe fn set_debug_logging<M: Model>(
    c: fmi2Component,
    logging_on: fmi2Boolean,
    n_categories: usize,
    categories: *const fmi2String,
) -> fmi2Status {
    let f = "fmi2SetDebugLogging";
    with::<M>(
        c,
        f,
        || format!("loggingOn={logging_on}, nCategories={n_categories}"),
        |i| {
            let cats = unsafe { slice(f, "categories", categories, n_categories)? };
            let cats: Vec<_> = cats.iter().map(|&p| unsafe { c_str(p) }).collect();
            i.set_debug_logging(logging_on != fmi2False, &cats)
        },
    )
}

pub unsafe fn setup_experiment<M: Model>(
    c: fmi2Component,
    tolerance_defined: fmi2Boolean,
    tolerance: f64,
    start_time: f64,
    stop_time_defined: fmi2Boolean,
    stop_time: f64,
) -> fmi2Status {
    with::<M>(
        c,
        "fmi2SetupExperiment",
        || {
            format!("toleranceDefined={tolerance_defined}, tolerance={tolerance}, startTime={start_time}, stopTimeDefined={stop_time_defined}, stopTime={stop_time}")
        },
        |i| {
            i.setup_experiment(
                (tolerance_defined != fmi2False).then_some(tolerance),
                start_time,
                (stop_time_defined != fmi2False).then_some(stop_time),
            )
        },
    )
}

pub unsafe fn enter_initialization_mode<M: Model>(c: fmi2Component) -> fmi2Status {
    with::<M>(c, "fmi2EnterInitializationMode", String::new, |i| {
        i.enter_initialization_mode()
    })
}

pub unsafe fn exit_initialization_mode<M: Model>(c: fmi2Component) -> fmi2Status {
    with::<M>(c, "fmi2ExitInitializationMode", String::new, |i| {
        i.exit_initialization_mode()
    })
}

pub unsafe fn terminate<M: Model>(c: fmi2Component) -> fmi2Status {
    with::<M>(c, "fmi2Terminate", String::new, |i| i.terminate())
}

pub unsafe fn reset<M: Model>(c: fmi2Component) -> fmi2Status {
    with::<M>(c, "fmi2Reset", String::new, |i| i.reset())
}

fn vr_list(vr: *const u32, nvr: usize) -> String {
    if vr.is_null() || nvr == 0 {
        return format!("nvr={nvr}");
    }
    // SAFETY: only called inside a trace, after the caller's contract.
    let v = unsafe { std::slice::from_raw_parts(vr, nvr) };
    format!("vr={v:?}")
}

/// `fmi2Get*`/`fmi2Set*` of one type: the value references and the values as slices of
/// `nvr` elements (`$slice`: `slice_mut` for a getter's out array, `slice` for a setter's).
macro_rules! values {
    ($fn:ident, $name:literal, $values:ty, $slice:ident, $method:ident) => {
        pub unsafe fn $fn<M: Model>(
            c: fmi2Component,
            vr: *const fmi2ValueReference,
            nvr: usize,
            value: $values,
        ) -> fmi2Status {
            let f = $name;
            with::<M>(
                c,
                f,
                || vr_list(vr, nvr),
                |i| {
                    let vrs = unsafe { slice(f, "vr", vr, nvr)? };
                    let values = unsafe { $slice(f, "value", value, nvr)? };
                    i.$method(vrs, values)
                },
            )
        }
    };
}

values!(get_real, "fmi2GetReal", *mut fmi2Real, slice_mut, get_real);
values!(
    get_integer,
    "fmi2GetInteger",
    *mut fmi2Integer,
    slice_mut,
    get_integer
);
values!(
    get_boolean,
    "fmi2GetBoolean",
    *mut fmi2Boolean,
    slice_mut,
    get_boolean
);
values!(
    get_string,
    "fmi2GetString",
    *mut fmi2String,
    slice_mut,
    get_string
);
values!(set_real, "fmi2SetReal", *const fmi2Real, slice, set_real);
values!(
    set_integer,
    "fmi2SetInteger",
    *const fmi2Integer,
    slice,
    set_integer
);
values!(
    set_boolean,
    "fmi2SetBoolean",
    *const fmi2Boolean,
    slice,
    set_boolean
);

pub unsafe fn set_string<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2String,
) -> fmi2Status {
    let f = "fmi2SetString";
    with::<M>(
        c,
        f,
        || vr_list(vr, nvr),
        |i| {
            let vrs = unsafe { slice(f, "vr", vr, nvr)? };
            let vals = unsafe { slice(f, "value", value, nvr)? };
            let vals: Vec<_> = vals.iter().map(|&p| unsafe { c_str(p) }).collect();
            i.set_string(vrs, &vals)
        },
    )
}

/// A function this FMU declares it does not provide: refused with `fmi2Error` after the
/// state check, `why` naming the capability flag of modelDescription.xml.
unsafe fn unsupported<M: Model>(
    c: fmi2Component,
    f: &'static str,
    args: impl FnOnce() -> String,
    states: States,
    why: &str,
) -> fmi2Status {
    with::<M>(c, f, args, |i| {
        i.require(f, states)?;
        Err(Failure::error(format!("{f}: {why}")).into())
    })
}

pub unsafe fn get_directional_derivative<M: Model>(
    c: fmi2Component,
    _v_unknown: *const fmi2ValueReference,
    n_unknown: usize,
    _v_known: *const fmi2ValueReference,
    n_known: usize,
    _dv_known: *const fmi2Real,
    _dv_unknown: *mut fmi2Real,
) -> fmi2Status {
    unsupported::<M>(
        c,
        "fmi2GetDirectionalDerivative",
        || format!("nUnknown={n_unknown}, nKnown={n_known}"),
        allowed::DIRECTIONAL_DERIVATIVE,
        "not provided by this FMU (providesDirectionalDerivative=\"false\")",
    )
}

pub unsafe fn set_real_input_derivatives<M: Model>(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    nvr: usize,
    _order: *const fmi2Integer,
    _value: *const fmi2Real,
) -> fmi2Status {
    unsupported::<M>(
        c,
        "fmi2SetRealInputDerivatives",
        || format!("nvr={nvr}"),
        allowed::SET_INPUT_DERIVATIVES,
        "not supported by this FMU (canInterpolateInputs=\"false\")",
    )
}

pub unsafe fn get_real_output_derivatives<M: Model>(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    nvr: usize,
    _order: *const fmi2Integer,
    _value: *mut fmi2Real,
) -> fmi2Status {
    unsupported::<M>(
        c,
        "fmi2GetRealOutputDerivatives",
        || format!("nvr={nvr}"),
        allowed::GET_OUTPUT_DERIVATIVES,
        "not supported by this FMU (maxOutputDerivativeOrder=\"0\")",
    )
}

pub unsafe fn do_step<M: Model>(
    c: fmi2Component,
    current_communication_point: f64,
    communication_step_size: f64,
    no_set_prior: fmi2Boolean,
) -> fmi2Status {
    with::<M>(
        c,
        "fmi2DoStep",
        || {
            format!("currentCommunicationPoint={current_communication_point}, communicationStepSize={communication_step_size}, noSetFMUStatePriorToCurrentPoint={no_set_prior}")
        },
        |i| i.do_step(current_communication_point, communication_step_size),
    )
}

pub unsafe fn cancel_step<M: Model>(c: fmi2Component) -> fmi2Status {
    let f = "fmi2CancelStep";
    with::<M>(c, f, String::new, |i| {
        i.require(f, allowed::CANCEL_STEP)?;
        Ok(fmi2OK)
    })
}

fn status_kind_name(kind: c_int) -> String {
    match kind {
        0 => "fmi2DoStepStatus".into(),
        1 => "fmi2PendingStatus".into(),
        2 => "fmi2LastSuccessfulTime".into(),
        3 => "fmi2Terminated".into(),
        k => format!("unknown status kind {k}"),
    }
}

/// `fmi2Get*Status` share this: state check, null check, then `answer`.
unsafe fn status<M: Model, T>(
    c: fmi2Component,
    f: &'static str,
    kind: c_int,
    value: *mut T,
    answer: impl FnOnce(&Instance<M>, c_int) -> Option<T>,
) -> fmi2Status {
    with::<M>(
        c,
        f,
        || format!("s={}", status_kind_name(kind)),
        |i| {
            i.require(f, allowed::GET_STATUS)?;
            if value.is_null() {
                return Err(Failure::error(format!("{f}: value is NULL")).into());
            }
            match answer(i, kind) {
                Some(v) => {
                    unsafe { value.write(v) };
                    Ok(fmi2OK)
                }
                // FMI 2.0 section 4.2.3: a status kind not available for the function -> fmi2Discard.
                None => Err(Failure::discard(format!(
                    "{f}: {} is not available from this function",
                    status_kind_name(kind)
                ))
                .into()),
            }
        },
    )
}

pub unsafe fn get_status<M: Model>(c: fmi2Component, kind: c_int, value: *mut c_int) -> fmi2Status {
    status::<M, c_int>(c, "fmi2GetStatus", kind, value, |i, k| {
        (k == fmi2StatusKind::fmi2DoStepStatus as c_int).then_some(i.core.last_step_status)
    })
}

pub unsafe fn get_real_status<M: Model>(
    c: fmi2Component,
    kind: c_int,
    value: *mut fmi2Real,
) -> fmi2Status {
    status::<M, f64>(c, "fmi2GetRealStatus", kind, value, |i, k| {
        (k == fmi2StatusKind::fmi2LastSuccessfulTime as c_int)
            .then_some(i.core.last_successful_time)
    })
}

pub unsafe fn get_integer_status<M: Model>(
    c: fmi2Component,
    kind: c_int,
    value: *mut fmi2Integer,
) -> fmi2Status {
    status::<M, c_int>(c, "fmi2GetIntegerStatus", kind, value, |_, _| None)
}

pub unsafe fn get_boolean_status<M: Model>(
    c: fmi2Component,
    kind: c_int,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    // The slave never asks to terminate the simulation.
    status::<M, c_int>(c, "fmi2GetBooleanStatus", kind, value, |_, k| {
        (k == fmi2StatusKind::fmi2Terminated as c_int).then_some(fmi2False)
    })
}

pub unsafe fn get_string_status<M: Model>(
    c: fmi2Component,
    kind: c_int,
    value: *mut fmi2String,
) -> fmi2Status {
    status::<M, fmi2String>(c, "fmi2GetStringStatus", kind, value, |_, _| None)
}

/// `cradle_model_description(buf, len)`: writes up to `len` bytes of the XML to `buf` (and a
/// NUL if there is room) and returns the XML's full length; 0 if it cannot be generated.
pub unsafe fn model_description<M: Model>(buf: *mut c_char, len: usize) -> usize {
    let r = catch_unwind(|| describe::model_description_xml::<M>());
    match r {
        Ok(xml) => {
            if !buf.is_null() && len > 0 {
                let n = xml.len().min(len);
                // SAFETY: caller's contract: `buf` has room for `len` bytes.
                unsafe {
                    std::ptr::copy_nonoverlapping(xml.as_ptr(), buf as *mut u8, n);
                    if len > xml.len() {
                        *buf.add(xml.len()) = 0;
                    }
                }
            }
            xml.len()
        }
        Err(p) => {
            eprintln!("cradle_model_description: panic: {}", panic_message(&p));
            0
        }
    }
}

/// `cradle_write_resources(dir)`: 0 on success; 1 NULL or non-UTF-8 dir, 2 the model
/// reported an error (printed on stderr), 3 panic.
pub unsafe fn write_resources<M: Model>(dir: *const c_char) -> c_int {
    let Some(Ok(d)) = (unsafe { c_str(dir) }) else {
        eprintln!("cradle_write_resources: directory is NULL or not UTF-8");
        return 1;
    };
    match catch_unwind(|| M::write_resources(std::path::Path::new(d))) {
        Ok(Ok(())) => 0,
        Ok(Err(e)) => {
            eprintln!("cradle_write_resources: {}: {e}", M::INFO.model_name);
            2
        }
        Err(p) => {
            eprintln!("cradle_write_resources: panic: {}", panic_message(&p));
            3
        }
    }
}
