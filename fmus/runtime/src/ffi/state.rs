//! The FMU state of the C ABI: `fmi2GetFMUstate`/`SetFMUstate`/`FreeFMUstate` hand out a
//! boxed [`Snapshot`] of the instance's [`Core`]; `fmi2SerializeFMUstate` writes the postcard
//! of (GUID, core) inside a checked envelope ([`seal_state`]), and `fmi2DeSerializeFMUstate`
//! opens it, decodes and validates it ([`deserialize_core`]) before it becomes a snapshot.

use super::{panic_message, slice, slice_mut, with};
use crate::fmi2::*;
use crate::instance::{allowed, Category, Core, Failure, Instance};
use crate::Model;
use std::panic::{catch_unwind, AssertUnwindSafe};

use fmi2Status::*;

/// What an `fmi2FMUstate` points to. The magic tells a cradle state from a foreign pointer
/// (as far as that can be told) and the GUID a state of another model.
#[repr(C)]
pub struct Snapshot<M: Model> {
    magic: u64,
    guid: String,
    core: Core<M>,
}

const SNAPSHOT_MAGIC: u64 = 0x4352_444c_5354_4154; // "CRDLSTAT"
/// Prefix of a serialized state; the last byte is the format version (2: the envelope of
/// [`seal_state`] with length and CRC-32; 1 had neither).
pub const SERIAL_MAGIC: &[u8; 8] = b"CRADLE\x00\x02";

unsafe fn snapshot_ref<'a, M: Model>(
    f: &str,
    i: &Instance<M>,
    s: fmi2FMUstate,
) -> Result<&'a mut Snapshot<M>, Failure> {
    if s.is_null() {
        return Err(Failure::error(format!("{f}: FMUstate is NULL")));
    }
    // SAFETY: caller's contract: a state from fmi2GetFMUstate/fmi2DeSerializeFMUstate of
    // this model. The magic check catches some misuse, not all.
    let snap = unsafe { &mut *(s as *mut Snapshot<M>) };
    if snap.magic != SNAPSHOT_MAGIC {
        return Err(Failure::error(format!(
            "{f}: FMUstate is not a state of a cradle FMU (or was freed)"
        )));
    }
    if snap.guid != i.guid {
        return Err(Failure::error(format!(
            "{f}: FMUstate belongs to a model with GUID {}, this is {}",
            snap.guid, i.guid
        )));
    }
    Ok(snap)
}

pub unsafe fn get_fmu_state<M: Model>(c: fmi2Component, state: *mut fmi2FMUstate) -> fmi2Status {
    let f = "fmi2GetFMUstate";
    with::<M>(c, f, String::new, |i| {
        i.require(f, allowed::FMU_STATE)?;
        if state.is_null() {
            return Err(Failure::error(format!("{f}: FMUstate* is NULL")).into());
        }
        // SAFETY: non-null out pointer.
        let slot = unsafe { &mut *state };
        if slot.is_null() {
            let b = Box::new(Snapshot {
                magic: SNAPSHOT_MAGIC,
                guid: i.guid.clone(),
                core: i.core.clone(),
            });
            *slot = Box::into_raw(b) as fmi2FMUstate;
        } else {
            // FMI 2.0: a non-NULL *FMUstate is overwritten in place.
            let snap = unsafe { snapshot_ref::<M>(f, i, *slot)? };
            snap.core = i.core.clone();
        }
        Ok(fmi2OK)
    })
}

pub unsafe fn set_fmu_state<M: Model>(c: fmi2Component, state: fmi2FMUstate) -> fmi2Status {
    let f = "fmi2SetFMUstate";
    with::<M>(c, f, String::new, |i| {
        i.require(f, allowed::FMU_STATE)?;
        let snap = unsafe { snapshot_ref::<M>(f, i, state)? };
        i.core = snap.core.clone();
        i.event(&format!(
            "FMU state restored: t = {}, state {}",
            i.core.time, i.core.state
        ));
        Ok(fmi2OK)
    })
}

pub unsafe fn free_fmu_state<M: Model>(c: fmi2Component, state: *mut fmi2FMUstate) -> fmi2Status {
    let f = "fmi2FreeFMUstate";
    with::<M>(c, f, String::new, |i| {
        i.require(f, allowed::FMU_STATE)?;
        if state.is_null() || unsafe { (*state).is_null() } {
            return Ok(fmi2OK);
        }
        let snap = unsafe { snapshot_ref::<M>(f, i, *state)? };
        snap.magic = 0;
        // SAFETY: allocated by Box::into_raw in this module (magic checked).
        drop(unsafe { Box::from_raw(snap as *mut Snapshot<M>) });
        unsafe { *state = std::ptr::null_mut() };
        Ok(fmi2OK)
    })
}

/// Length of the envelope's header: [`SERIAL_MAGIC`] (8 bytes, the last the format version),
/// the payload's length (u64, little endian) and its CRC-32 (u32, little endian).
pub const SERIAL_HEADER: usize = SERIAL_MAGIC.len() + 8 + 4;

/// The serialized form: the checked envelope ([`seal_state`]) around the postcard of
/// (GUID, [`Core`]).
pub fn serialize_core<M: Model>(guid: &str, core: &Core<M>) -> Result<Vec<u8>, String> {
    let body = postcard::to_stdvec(&(guid, core))
        .map_err(|e| format!("cannot serialize the FMU state: {e}"))?;
    Ok(seal_state(&body))
}

/// The envelope of a serialized FMU state around `payload`: [`SERIAL_MAGIC`], the payload's
/// length, its CRC-32, then the payload ([`SERIAL_HEADER`] bytes before it).
pub fn seal_state(payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(SERIAL_HEADER + payload.len());
    out.extend_from_slice(SERIAL_MAGIC);
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// The payload inside the envelope of [`seal_state`], after checking the magic, the format
/// version, the length (neither truncated nor extended) and the CRC-32; an `Err` names
/// what is wrong.
pub fn open_state(bytes: &[u8]) -> Result<&[u8], String> {
    if bytes.len() < SERIAL_HEADER {
        return Err(format!(
            "{} bytes are too few for a serialized cradle FMU state (its header alone has {SERIAL_HEADER})",
            bytes.len()
        ));
    }
    let (magic, rest) = bytes.split_at(SERIAL_MAGIC.len());
    if magic[..7] != SERIAL_MAGIC[..7] {
        return Err("the bytes are not a serialized cradle FMU state (wrong magic)".into());
    }
    if magic[7] != SERIAL_MAGIC[7] {
        return Err(format!(
            "serialized state format version {} is not supported (expected {})",
            magic[7], SERIAL_MAGIC[7]
        ));
    }
    let (len, rest) = rest.split_at(8);
    let (crc, payload) = rest.split_at(4);
    let len = u64::from_le_bytes(len.try_into().expect("8 bytes"));
    let crc = u32::from_le_bytes(crc.try_into().expect("4 bytes"));
    if len != payload.len() as u64 {
        return Err(format!(
            "the serialized state is truncated or extended: its header announces {len} bytes \
             of payload, {} are there",
            payload.len()
        ));
    }
    let actual = crc32fast::hash(payload);
    if actual != crc {
        return Err(format!(
            "the serialized state is damaged: CRC-32 of the payload is {actual:08x}, the header \
             says {crc:08x}"
        ));
    }
    Ok(payload)
}

thread_local! {
    /// The message of the last [`invalid_state`] on this thread (postcard keeps only the
    /// fact that a `Deserialize` impl failed, not its message).
    static DECODE_ERROR: std::cell::RefCell<Option<String>> = const { std::cell::RefCell::new(None) };
}

/// The error for a model's own `Deserialize` impl that checks what it decodes (e.g. before
/// it rebuilds derived data from it): `E::custom(message)`, with `message` kept so that
/// [`deserialize_core`] logs it (postcard's error would only say "Serde Deserialization
/// Error").
pub fn invalid_state<E: serde::de::Error>(message: impl std::fmt::Display) -> E {
    let m = message.to_string();
    DECODE_ERROR.with(|e| *e.borrow_mut() = Some(m.clone()));
    E::custom(m)
}

/// Inverse of [`serialize_core`]; every malformed input is an `Err` naming the problem:
/// the envelope ([`open_state`]), the decoding, the GUID, then the values themselves
/// ([`validate_core`]), so that a state accepted here is one this model can continue from.
pub fn deserialize_core<M: Model>(guid: &str, bytes: &[u8]) -> Result<Core<M>, String> {
    let body = open_state(bytes)?;
    DECODE_ERROR.with(|m| m.borrow_mut().take());
    let ((g, core), rest): ((String, Core<M>), &[u8]) =
        postcard::take_from_bytes(body).map_err(|e| {
            match DECODE_ERROR.with(|m| m.borrow_mut().take()) {
                Some(m) => format!("the serialized state is invalid: {m}"),
                None => format!("the serialized state is corrupt or truncated: {e}"),
            }
        })?;
    if g != guid {
        return Err(format!(
            "the serialized state belongs to a model with GUID {g}, this is {guid}"
        ));
    }
    if !rest.is_empty() {
        return Err(format!(
            "{} unexpected bytes after the serialized state",
            rest.len()
        ));
    }
    validate_core(&core)?;
    Ok(core)
}

/// The semantic checks of a decoded state: the runtime's part (state, times, the last step
/// status, every variable as `fmi2Set*` would check it: inputs and parameters finite, every
/// value within its declared min/max) and then the model's ([`Model::validate`]).
pub fn validate_core<M: Model>(core: &Core<M>) -> Result<(), String> {
    use crate::decl::{Kind, Variables};
    use crate::instance::State;
    use modeldesc::Causality;
    let bad = |what: String| Err(format!("the serialized state is invalid: {what}"));
    if core.state == State::Fatal {
        // fmi2GetFMUstate is not allowed in Fatal: no state of this runtime is in it.
        return bad("instance state Fatal".into());
    }
    for (name, t) in [
        ("time", core.time),
        ("start time", core.start_time),
        ("last successful time", core.last_successful_time),
    ] {
        if !t.is_finite() {
            return bad(format!("{name} = {t} is not finite"));
        }
    }
    if let Some(stop) = core.stop_time {
        if stop.is_nan() || stop < core.start_time {
            return bad(format!(
                "stop time {stop} is before start time {}",
                core.start_time
            ));
        }
    }
    let ok = fmi2OK as i32;
    let discard = fmi2Discard as i32;
    if core.last_step_status != ok && core.last_step_status != discard {
        return bad(format!(
            "last fmi2DoStep status {} is neither fmi2OK nor fmi2Discard",
            core.last_step_status
        ));
    }
    for d in M::Vars::decls() {
        let vr = d.value_reference;
        let value = match d.kind {
            Kind::Real => core.vars.get_real(vr),
            Kind::Integer => core.vars.get_integer(vr).map(f64::from),
            Kind::Boolean | Kind::String => continue,
        };
        let Some(v) = value else {
            return bad(format!("variable `{}` (vr {vr}) has no value", d.name));
        };
        let settable = matches!(d.spec.causality, Causality::Input | Causality::Parameter);
        if settable && !v.is_finite() {
            return bad(format!(
                "`{}` (vr {vr}) = {v} is not a finite number",
                d.name
            ));
        }
        let below = matches!(d.spec.min, Some(lo) if v < lo);
        let above = matches!(d.spec.max, Some(hi) if v > hi);
        if below || above {
            return bad(format!(
                "`{}` (vr {vr}) = {v} is outside its declared range [{}, {}]",
                d.name,
                d.spec.min.map_or("-inf".into(), |x| x.to_string()),
                d.spec.max.map_or("inf".into(), |x| x.to_string()),
            ));
        }
    }
    let initialized = matches!(
        core.state,
        State::StepComplete | State::StepFailed | State::Terminated
    );
    core.model.validate(&core.vars, initialized).or_else(bad)
}

pub unsafe fn serialized_fmu_state_size<M: Model>(
    c: fmi2Component,
    state: fmi2FMUstate,
    size: *mut usize,
) -> fmi2Status {
    let f = "fmi2SerializedFMUstateSize";
    with::<M>(c, f, String::new, |i| {
        i.require(f, allowed::FMU_STATE)?;
        let snap = unsafe { snapshot_ref::<M>(f, i, state)? };
        if size.is_null() {
            return Err(Failure::error(format!("{f}: size is NULL")).into());
        }
        let n = serialize_core(&snap.guid, &snap.core)
            .map_err(|e| Failure::error(format!("{f}: {e}")))?
            .len();
        unsafe { *size = n };
        Ok(fmi2OK)
    })
}

pub unsafe fn serialize_fmu_state<M: Model>(
    c: fmi2Component,
    state: fmi2FMUstate,
    buf: *mut fmi2Byte,
    size: usize,
) -> fmi2Status {
    let f = "fmi2SerializeFMUstate";
    with::<M>(
        c,
        f,
        || format!("size={size}"),
        |i| {
            i.require(f, allowed::FMU_STATE)?;
            let snap = unsafe { snapshot_ref::<M>(f, i, state)? };
            let bytes = serialize_core(&snap.guid, &snap.core)
                .map_err(|e| Failure::error(format!("{f}: {e}")))?;
            if size < bytes.len() {
                return Err(Failure::error(format!(
                "{f}: buffer of {size} bytes is too small, {} needed (ask fmi2SerializedFMUstateSize)",
                bytes.len()
            )).into());
            }
            let out = unsafe { slice_mut(f, "serializedState", buf as *mut u8, bytes.len())? };
            out.copy_from_slice(&bytes);
            Ok(fmi2OK)
        },
    )
}

/// A damaged or foreign state is refused with `fmi2Error` and a log message naming what is
/// wrong, and it is never accepted: the instance is not touched (it keeps its state and its
/// FMI state-machine state, so it stays usable), and `*state` is left as it was. A panic
/// while decoding or validating (a gap in the checks) is refused the same way.
pub unsafe fn deserialize_fmu_state<M: Model>(
    c: fmi2Component,
    buf: *const fmi2Byte,
    size: usize,
    state: *mut fmi2FMUstate,
) -> fmi2Status {
    let f = "fmi2DeSerializeFMUstate";
    with::<M>(
        c,
        f,
        || format!("size={size}"),
        |i| {
            i.require(f, allowed::FMU_STATE)?;
            if state.is_null() {
                return Err(Failure::error(format!("{f}: FMUstate* is NULL")).into());
            }
            let bytes = unsafe { slice(f, "serializedState", buf as *const u8, size)? };
            let decoded = catch_unwind(AssertUnwindSafe(|| {
                let mut core = deserialize_core::<M>(&i.guid, bytes)?;
                core.model
                    .deserialized(&i.core.model, i.resources.as_deref())
                    .map_err(|e| e.to_string())?;
                Ok::<_, String>(core)
            }))
            .unwrap_or_else(|p| {
                Err(format!(
                    "the serialized state made the FMU panic while decoding it: {}",
                    panic_message(&p)
                ))
            });
            match decoded {
                Ok(core) => {
                    let b = Box::new(Snapshot {
                        magic: SNAPSHOT_MAGIC,
                        guid: i.guid.clone(),
                        core,
                    });
                    unsafe { *state = Box::into_raw(b) as fmi2FMUstate };
                    Ok(fmi2OK)
                }
                Err(e) => Ok(refuse_state(
                    i,
                    &format!("{f}: {e}; state refused, instance unchanged"),
                )),
            }
        },
    )
}

/// Logs the refusal of a serialized state as an error without the Error transition of
/// [`Instance::fail`]: the refused bytes never reached the instance.
#[cold]
#[inline(never)]
fn refuse_state<M: Model>(i: &Instance<M>, message: &str) -> fmi2Status {
    i.log(fmi2Error, Category::StatusError, message);
    fmi2Error
}
