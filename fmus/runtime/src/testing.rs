//! A master's side of the FMI calls for the tests of the FMU face crates (feature
//! `c-test-logger`, never in an FMU build): instances of any [`Model`] created through the
//! C entry points of [`crate::ffi`], with the variadic C logger of `tests/c/test_logger.c`
//! recording every message, and the FMU-state calls as byte vectors.
//!
//! Everything here goes through the same `unsafe` entry points a C master calls; the
//! component pointers handed out are valid until [`Master::free`] (or the end of the test).
//!
//! The checks of issue #17 item 11 that every FMU crate runs on its model, seeded and
//! bounded: [`forged_state_is_refused`] (one specific damage inside a valid envelope),
//! [`damaged_states_are_refused`] (systematic damage of the envelope), [`fuzz_states`]
//! (random mutations of a serialized state) and [`fuzz_calls`] (random call sequences with
//! random arguments and mutated states).

#![allow(clippy::missing_safety_doc)]
// The functions take the components this module's master handed out (live until
// Master::free) as a test's handles; the contract is the module's, not each call's.
#![allow(clippy::not_unsafe_ptr_arg_deref)]

use crate::decl::Variables;
use crate::ffi;
use crate::fmi2::*;
use crate::instance::{Instance, State};
use crate::Model;
use std::cell::RefCell;
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::marker::PhantomData;

extern "C" {
    fn cradle_test_logger(
        env: fmi2ComponentEnvironment,
        instance: fmi2String,
        status: fmi2Status,
        category: fmi2String,
        fmt: fmi2String,
        ...
    );
}

#[repr(C)]
struct CEnv {
    sink: extern "C" fn(*mut c_void, *const c_char, c_int, *const c_char, *const c_char),
    user: *mut c_void,
}

/// One logged message.
#[derive(Debug, Clone)]
pub struct Entry {
    pub instance: String,
    pub status: i32,
    pub category: String,
    pub message: String,
}

extern "C" fn sink(
    user: *mut c_void,
    inst: *const c_char,
    status: c_int,
    cat: *const c_char,
    msg: *const c_char,
) {
    // SAFETY: `user` is the master's log (it outlives its instances); the strings are the C
    // logger's NUL-terminated arguments.
    let log = unsafe { &*(user as *const RefCell<Vec<Entry>>) };
    let s = |p: *const c_char| unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned();
    log.borrow_mut().push(Entry {
        instance: s(inst),
        status,
        category: s(cat),
        message: s(msg),
    });
}

/// A master of instances of `M` with its logger.
pub struct Master<M: Model> {
    log: Box<RefCell<Vec<Entry>>>,
    _env: Box<CEnv>,
    callbacks: fmi2CallbackFunctions,
    _model: PhantomData<M>,
}

impl<M: Model> Default for Master<M> {
    fn default() -> Self {
        Self::new()
    }
}

impl<M: Model> Master<M> {
    pub fn new() -> Self {
        let log = Box::new(RefCell::new(Vec::new()));
        let mut env = Box::new(CEnv {
            sink,
            user: &*log as *const _ as *mut c_void,
        });
        let callbacks = fmi2CallbackFunctions {
            logger: Some(cradle_test_logger),
            allocateMemory: None,
            freeMemory: None,
            stepFinished: None,
            componentEnvironment: &mut *env as *mut CEnv as *mut c_void,
        };
        Master {
            log,
            _env: env,
            callbacks,
            _model: PhantomData,
        }
    }

    /// fmi2Instantiate (Co-Simulation) with the model's GUID and `resources` as a `file:` URI.
    pub fn instantiate(&self, name: &str, resources: Option<&std::path::Path>) -> fmi2Component {
        let name = CString::new(name).unwrap();
        let guid = CString::new(crate::guid::<M>()).unwrap();
        let uri = resources.map(|p| CString::new(format!("file://{}", p.display())).unwrap());
        let c = unsafe {
            ffi::instantiate::<M>(
                name.as_ptr(),
                fmi2Type::fmi2CoSimulation as c_int,
                guid.as_ptr(),
                uri.as_ref().map_or(std::ptr::null(), |r| r.as_ptr()),
                &self.callbacks,
                fmi2False,
                fmi2False,
            )
        };
        assert!(
            !c.is_null(),
            "fmi2Instantiate failed: {:#?}",
            self.messages()
        );
        c
    }

    /// Instantiated, the Real/Integer/Boolean parameters `set` (by name) applied, set up at
    /// t = 0 without stop time and initialized.
    pub fn ready(
        &self,
        name: &str,
        resources: Option<&std::path::Path>,
        set: &[(&str, f64)],
    ) -> fmi2Component {
        let c = self.instantiate(name, resources);
        unsafe {
            assert_eq!(
                ffi::setup_experiment::<M>(c, fmi2False, 0.0, 0.0, fmi2False, 0.0),
                fmi2Status::fmi2OK
            );
            assert_eq!(ffi::enter_initialization_mode::<M>(c), fmi2Status::fmi2OK);
        }
        for &(n, v) in set {
            let s = self.set(c, n, v);
            assert_eq!(
                s,
                fmi2Status::fmi2OK,
                "set {n} = {v}: {:#?}",
                self.messages()
            );
        }
        let s = unsafe { ffi::exit_initialization_mode::<M>(c) };
        assert_eq!(s, fmi2Status::fmi2OK, "{:#?}", self.messages());
        c
    }

    /// Instantiated, set up at t = 0 without stop time and in initialization mode, for
    /// parameters the caller sets before [`Master::exit_initialization`].
    pub fn initializing(&self, name: &str, resources: Option<&std::path::Path>) -> fmi2Component {
        let c = self.instantiate(name, resources);
        unsafe {
            assert_eq!(
                ffi::setup_experiment::<M>(c, fmi2False, 0.0, 0.0, fmi2False, 0.0),
                fmi2Status::fmi2OK
            );
            assert_eq!(ffi::enter_initialization_mode::<M>(c), fmi2Status::fmi2OK);
        }
        c
    }

    /// fmi2ExitInitializationMode.
    pub fn exit_initialization(&self, c: fmi2Component) -> fmi2Status {
        unsafe { ffi::exit_initialization_mode::<M>(c) }
    }

    /// Sets the String variable `name` (fmi2SetString).
    pub fn set_string(&self, c: fmi2Component, name: &str, v: &str) -> fmi2Status {
        let d = vr_decl::<M>(name);
        assert!(matches!(d.kind, crate::Kind::String), "{name} is no String");
        let text = std::ffi::CString::new(v).expect("no NUL in a test string");
        let p = text.as_ptr();
        // SAFETY: one value reference and one NUL-terminated string, alive across the call.
        unsafe { ffi::set_string::<M>(c, &d.value_reference, 1, &p) }
    }

    /// Sets the variable `name` (Real, Integer or Boolean: `v != 0`).
    pub fn set(&self, c: fmi2Component, name: &str, v: f64) -> fmi2Status {
        let d = vr_decl::<M>(name);
        let vr = d.value_reference;
        unsafe {
            match d.kind {
                crate::Kind::Real => ffi::set_real::<M>(c, &vr, 1, &v),
                crate::Kind::Integer => ffi::set_integer::<M>(c, &vr, 1, &(v as i32)),
                crate::Kind::Boolean => {
                    let b = if v != 0.0 { fmi2True } else { fmi2False };
                    ffi::set_boolean::<M>(c, &vr, 1, &b)
                }
                crate::Kind::String => panic!("{name} is a String"),
            }
        }
    }

    /// The bit patterns of every Real output and the value of every Integer and Boolean
    /// output (fmi2Get*), with the statuses of the calls.
    pub fn outputs(&self, c: fmi2Component) -> (Vec<fmi2Status>, Vec<u64>) {
        let decls = M::Vars::decls();
        let outs: Vec<_> = decls
            .iter()
            .filter(|d| d.spec.causality == modeldesc::Causality::Output)
            .collect();
        let mut status = Vec::new();
        let mut values = Vec::new();
        for d in outs {
            let vr = d.value_reference;
            unsafe {
                match d.kind {
                    crate::Kind::Real => {
                        let mut v = 0.0;
                        status.push(ffi::get_real::<M>(c, &vr, 1, &mut v));
                        values.push(v.to_bits());
                    }
                    crate::Kind::Integer => {
                        let mut v = 0;
                        status.push(ffi::get_integer::<M>(c, &vr, 1, &mut v));
                        values.push(v as u64);
                    }
                    crate::Kind::Boolean => {
                        let mut v = 0;
                        status.push(ffi::get_boolean::<M>(c, &vr, 1, &mut v));
                        values.push(v as u64);
                    }
                    crate::Kind::String => {}
                }
            }
        }
        (status, values)
    }

    /// fmi2DoStep from the instance's time by `h`.
    pub fn step(&self, c: fmi2Component, h: f64) -> fmi2Status {
        let t = instance::<M>(c).time();
        unsafe { ffi::do_step::<M>(c, t, h, fmi2True) }
    }

    /// fmi2GetFMUstate + fmi2SerializedFMUstateSize + fmi2SerializeFMUstate + fmi2FreeFMUstate.
    pub fn serialize(&self, c: fmi2Component) -> Vec<u8> {
        let mut s: fmi2FMUstate = std::ptr::null_mut();
        unsafe {
            assert_eq!(ffi::get_fmu_state::<M>(c, &mut s), fmi2Status::fmi2OK);
            let mut n = 0usize;
            assert_eq!(
                ffi::serialized_fmu_state_size::<M>(c, s, &mut n),
                fmi2Status::fmi2OK
            );
            let mut buf = vec![0u8; n];
            assert_eq!(
                ffi::serialize_fmu_state::<M>(c, s, buf.as_mut_ptr() as *mut fmi2Byte, n),
                fmi2Status::fmi2OK
            );
            assert_eq!(ffi::free_fmu_state::<M>(c, &mut s), fmi2Status::fmi2OK);
            buf
        }
    }

    /// fmi2DeSerializeFMUstate of `bytes` into instance `c`: the status and the new state
    /// (NULL unless fmi2OK).
    pub fn deserialize(&self, c: fmi2Component, bytes: &[u8]) -> (fmi2Status, fmi2FMUstate) {
        let mut s: fmi2FMUstate = std::ptr::null_mut();
        let st = unsafe {
            ffi::deserialize_fmu_state::<M>(
                c,
                bytes.as_ptr() as *const fmi2Byte,
                bytes.len(),
                &mut s,
            )
        };
        (st, s)
    }

    /// fmi2SetFMUstate then fmi2FreeFMUstate of a state from [`Master::deserialize`].
    pub fn restore(&self, c: fmi2Component, mut s: fmi2FMUstate) -> fmi2Status {
        unsafe {
            let st = ffi::set_fmu_state::<M>(c, s);
            assert_eq!(ffi::free_fmu_state::<M>(c, &mut s), fmi2Status::fmi2OK);
            st
        }
    }

    pub fn free(&self, c: fmi2Component) {
        unsafe { ffi::free_instance::<M>(c) }
    }

    pub fn entries(&self) -> Vec<Entry> {
        self.log.borrow().clone()
    }

    pub fn messages(&self) -> Vec<String> {
        self.log
            .borrow()
            .iter()
            .map(|e| e.message.clone())
            .collect()
    }

    /// The last logged message (empty if none).
    pub fn last(&self) -> String {
        self.log
            .borrow()
            .last()
            .map(|e| e.message.clone())
            .unwrap_or_default()
    }

    pub fn clear(&self) {
        self.log.borrow_mut().clear();
    }
}

/// The instance behind a component of this master.
pub fn instance<'a, M: Model>(c: fmi2Component) -> &'a Instance<M> {
    // SAFETY: a live component of model M (the caller's contract, as for every ffi call).
    unsafe { &*(c as *const Instance<M>) }
}

/// The instance's FMI state-machine state.
pub fn state<M: Model>(c: fmi2Component) -> State {
    instance::<M>(c).state()
}

fn vr_decl<M: Model>(name: &str) -> crate::VarDecl {
    M::Vars::decls()
        .into_iter()
        .find(|d| d.name == name)
        .unwrap_or_else(|| panic!("no variable {name}"))
}

impl<M: Model> Master<M> {
    /// fmi2GetReal of the variable `name`.
    pub fn get(&self, c: fmi2Component, name: &str) -> (fmi2Status, f64) {
        let vr = vr_decl::<M>(name).value_reference;
        let mut v = f64::NAN;
        let s = unsafe { ffi::get_real::<M>(c, &vr, 1, &mut v) };
        (s, v)
    }
}

/// How a test creates an initialized instance (parameters, resources) of its model.
pub type Ready<'a, M> = &'a dyn Fn(&Master<M>, &str) -> fmi2Component;
/// How a test sets the inputs of an instance before its step `k`.
pub type Inputs<'a, M> = &'a dyn Fn(&Master<M>, fmi2Component, usize);

/// A run of an FMU for the damaged-state checks: how an instance is made ready, its inputs
/// per step, the step size, and how many steps come before the state is serialized.
pub struct Run<'a, M: Model> {
    pub ready: Ready<'a, M>,
    pub inputs: Inputs<'a, M>,
    pub h: f64,
    pub warmup: usize,
}

impl<M: Model> Run<'_, M> {
    /// Sets the inputs of step `k`, steps, and returns the status and all outputs.
    fn advance(
        &self,
        m: &Master<M>,
        c: fmi2Component,
        k: usize,
    ) -> (fmi2Status, Vec<fmi2Status>, Vec<u64>) {
        (self.inputs)(m, c, k);
        let s = m.step(c, self.h);
        let (st, v) = m.outputs(c);
        (s, st, v)
    }
}

/// The message part that names each damage of [`damage`]: which check of
/// [`ffi::open_state`] a change of each part of the envelope must fail.
fn named_for(byte: usize) -> &'static str {
    let magic = ffi::SERIAL_MAGIC.len();
    if byte < magic - 1 {
        "wrong magic"
    } else if byte == magic - 1 {
        "format version"
    } else if byte < magic + 8 {
        "truncated or extended"
    } else {
        // The CRC field or the payload it covers.
        "CRC-32"
    }
}

/// The damage a serialized state gets in [`damaged_states_are_refused`], each with the part
/// of the message that must name it: every bit of the header flipped (magic, format version,
/// length, CRC-32), `payload_bits` single bits spread over the payload flipped (a CRC detects
/// every single-bit error), truncations to 0, 1, the header less one byte, the header, half
/// and all but one byte, and extensions by 1 and 16 bytes.
pub fn damage(good: &[u8], payload_bits: usize) -> Vec<(String, Vec<u8>, &'static str)> {
    let mut out = Vec::new();
    let header_bits = 8 * ffi::SERIAL_HEADER.min(good.len());
    let total = 8 * good.len();
    let stride = ((total - header_bits) / payload_bits.max(1)).max(1);
    let bits = (0..header_bits).chain((header_bits..total).step_by(stride));
    for bit in bits {
        let mut v = good.to_vec();
        v[bit / 8] ^= 1 << (bit % 8);
        out.push((format!("bit {bit} flipped"), v, named_for(bit / 8)));
    }
    for n in [
        0,
        1,
        ffi::SERIAL_HEADER - 1,
        ffi::SERIAL_HEADER,
        good.len() / 2,
        good.len() - 1,
    ] {
        let named = if n < ffi::SERIAL_HEADER {
            "too few"
        } else {
            "truncated or extended"
        };
        out.push((format!("truncated to {n} bytes"), good[..n].to_vec(), named));
    }
    let mut one = good.to_vec();
    one.push(0);
    out.push(("extended by 1 byte".into(), one, "truncated or extended"));
    let mut more = good.to_vec();
    more.extend((0..16u8).map(|b| b.wrapping_mul(37)));
    out.push(("extended by 16 bytes".into(), more, "truncated or extended"));
    out
}

/// `good` (a serialized state of `M`) with its GUID replaced by another one in a valid
/// envelope: the state of another model (or another build of this one).
pub fn foreign<M: Model>(good: &[u8]) -> Vec<u8> {
    let payload = ffi::open_state(good).expect("own state");
    let (guid, rest): (String, &[u8]) = postcard::take_from_bytes(payload).expect("own GUID");
    assert_eq!(guid, crate::guid::<M>());
    let other: String = guid
        .chars()
        .map(|c| if c == '0' { '1' } else { '0' })
        .collect();
    let mut p = postcard::to_stdvec(&other).unwrap();
    p.extend_from_slice(rest);
    ffi::seal_state(&p)
}

/// Test 1 of issue #17 item 11: a state serialized mid-run, damaged ([`damage`], and the
/// state of a model with another GUID, [`foreign`]) and deserialized into the running
/// instance `a`, is refused every time with fmi2Error and a logged error that names the
/// call and the damage, and never accepted: `a` keeps its state and FMI state and afterwards
/// steps bit for bit as an instance `b` that never saw a damaged state, and as an instance
/// `c` restored from the undamaged bytes. Returns the number of damaged states tried.
pub fn damaged_states_are_refused<M: Model>(run: &Run<'_, M>, payload_bits: usize) -> usize {
    let m = Master::<M>::new();
    let a = (run.ready)(&m, "a");
    let b = (run.ready)(&m, "b");
    for k in 0..run.warmup {
        let (sa, sb) = (run.advance(&m, a, k), run.advance(&m, b, k));
        assert_eq!(sa, sb, "warm-up step {k}");
        assert_ne!(
            sa.0,
            fmi2Status::fmi2Fatal,
            "warm-up step {k}: {:#?}",
            m.messages()
        );
    }
    let good = m.serialize(a);
    let (st, s) = m.deserialize(a, &good);
    assert_eq!(
        st,
        fmi2Status::fmi2OK,
        "the undamaged state: {:#?}",
        m.messages()
    );
    let c = m.instantiate("c", None);
    assert_eq!(m.restore(c, s), fmi2Status::fmi2OK, "{:#?}", m.messages());
    let before = state::<M>(a);
    let mut cases = damage(&good, payload_bits);
    cases.push(("another model's GUID".into(), foreign::<M>(&good), "GUID"));
    for (what, bytes, named) in &cases {
        m.clear();
        let (st, s) = m.deserialize(a, bytes);
        assert_eq!(st, fmi2Status::fmi2Error, "{what}: accepted");
        assert!(s.is_null(), "{what}");
        let e = m.entries();
        let e = e.last().unwrap_or_else(|| panic!("{what}: nothing logged"));
        assert_eq!(e.status, fmi2Status::fmi2Error as i32, "{what}");
        assert!(
            e.message.starts_with("fmi2DeSerializeFMUstate: ")
                && e.message.contains(named)
                && e.message.contains("state refused")
                && !e.message.contains("panic"),
            "{what} (must name `{named}`): {}",
            e.message
        );
        assert_eq!(
            state::<M>(a),
            before,
            "{what}: the instance's state changed"
        );
    }
    for k in run.warmup..run.warmup + 2 {
        let (sa, sb, sc) = (
            run.advance(&m, a, k),
            run.advance(&m, b, k),
            run.advance(&m, c, k),
        );
        assert_eq!(sa, sb, "step {k} after the damaged states");
        assert_eq!(
            sa, sc,
            "step {k} of the instance restored from the undamaged state"
        );
        assert_ne!(sa.0, fmi2Status::fmi2Fatal, "{:#?}", m.messages());
    }
    for x in [a, b, c] {
        m.free(x);
    }
    cases.len()
}

/// `payload` (of a serialized state) with the last 8 bytes that are `old` (little endian)
/// replaced by `new`: a number of the model, which is serialized after the variables (the
/// field order of [`crate::instance::Core`]), forged. Panics if `old` is not there.
pub fn replace_last(payload: &mut [u8], old: f64, new: f64) {
    let at = payload
        .windows(8)
        .rposition(|w| w == old.to_le_bytes())
        .unwrap_or_else(|| panic!("{old} is not in the serialized state"));
    payload[at..at + 8].copy_from_slice(&new.to_le_bytes());
}

/// The test of one specific damage of issue #17 item 11: the state of `a` serialized after
/// the warm-up, its payload changed by `forge` inside a valid envelope (length and CRC-32
/// recomputed, so only the FMU's own checks can refuse it), is refused by
/// fmi2DeSerializeFMUstate with fmi2Error and a logged error naming `named`; `a` keeps its
/// state and then steps bit for bit as an instance `b` that never saw the forged state
/// (no fmi2Fatal). Returns the message.
pub fn forged_state_is_refused<M: Model>(
    run: &Run<'_, M>,
    forge: &dyn Fn(&mut Vec<u8>),
    named: &str,
) -> String {
    let m = Master::<M>::new();
    let a = (run.ready)(&m, "a");
    let b = (run.ready)(&m, "b");
    for k in 0..run.warmup {
        assert_eq!(
            run.advance(&m, a, k),
            run.advance(&m, b, k),
            "warm-up step {k}"
        );
    }
    let good = m.serialize(a);
    let mut payload = ffi::open_state(&good).expect("own state").to_vec();
    forge(&mut payload);
    let before = state::<M>(a);
    m.clear();
    let (st, s) = m.deserialize(a, &ffi::seal_state(&payload));
    let msg = m.last();
    assert_eq!(
        st,
        fmi2Status::fmi2Error,
        "the forged state was not refused: {msg}"
    );
    assert!(s.is_null());
    assert!(
        msg.starts_with("fmi2DeSerializeFMUstate: ")
            && msg.contains(named)
            && msg.contains("state refused")
            && !msg.contains("panic"),
        "must name `{named}`: {msg}"
    );
    assert_eq!(state::<M>(a), before, "the instance's state changed");
    for k in run.warmup..run.warmup + 2 {
        let (sa, sb) = (run.advance(&m, a, k), run.advance(&m, b, k));
        assert_eq!(sa, sb, "step {k} after the forged state");
        assert_ne!(sa.0, fmi2Status::fmi2Fatal, "{:#?}", m.messages());
    }
    m.free(a);
    m.free(b);
    msg
}

/// What [`fuzz_states`] saw.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Fuzzed {
    /// Mutated states tried.
    pub tried: usize,
    /// Of those, damaged envelopes (kinds 0-2: a burst of flipped bits, a truncation, an
    /// extension), each of which must be refused.
    pub envelope: usize,
    /// Refused with fmi2Error (and a log message).
    pub refused: usize,
    /// Of those, refused past the envelope (decoding or semantic checks).
    pub refused_inside: usize,
    /// Accepted (a mutation that left a valid state), restored, re-serialized and stepped.
    pub accepted: usize,
    /// fmi2Fatal (or another status than OK/Error) from a deserialization, a restore, a step
    /// or a read after an accepted one.
    pub fatal: usize,
    /// Refusals by the panic guard of fmi2DeSerializeFMUstate (a gap in the checks).
    pub panics: usize,
}

/// Values written over 8-byte words of a payload by [`mutate`] (kind 5 and 6), and given to
/// Real variables by [`fuzz_calls`]: the numbers a model's checks must expect.
const EXTREME: [f64; 10] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    -1.0,
    0.0,
    -0.0,
    1e300,
    -1e300,
    f64::MIN_POSITIVE,
    1e-300,
];

/// One random mutation of the serialized state `good` from the random words of `next`, and
/// its kind, one of nine. Kinds 0-2 damage the envelope and must always be refused: 0 XORs a
/// random nonzero pattern into one header field, or into a burst of at most 32 consecutive
/// payload bits (a 32-bit CRC detects every burst error of at most 32 bits); 1 truncates to
/// a random shorter length; 2 appends 1-32 random bytes. Kinds 3-8 put a valid envelope
/// around a changed payload (so the decoding and the semantic checks are what must refuse
/// it): bit flips, random bytes, extreme numbers ([`EXTREME`]) written over 8-byte words,
/// truncation or extension of the payload, and random payloads.
pub fn mutate(good: &[u8], next: &mut dyn FnMut() -> u64) -> (usize, Vec<u8>) {
    let mut below = |k: usize| (next() % k.max(1) as u64) as usize;
    let payload = ffi::open_state(good).expect("own state");
    // The header fields as byte ranges: magic and version, length, CRC-32.
    let magic = ffi::SERIAL_MAGIC.len();
    let fields = [
        (0, magic),
        (magic, magic + 8),
        (magic + 8, ffi::SERIAL_HEADER),
    ];
    let kind = below(9);
    let mut p = payload.to_vec();
    let bytes = match kind {
        0 => {
            let mut v = good.to_vec();
            if below(2) == 0 || payload.is_empty() {
                let (lo, hi) = fields[below(fields.len())];
                let at = lo + below(hi - lo);
                v[at] ^= 1 + below(255) as u8;
                // Maybe more bytes of the same field (`at` keeps its nonzero change).
                for j in (lo..hi).filter(|&j| j != at) {
                    if below(2) == 0 {
                        v[j] ^= below(256) as u8;
                    }
                }
            } else {
                // A burst: bits `start` and `start + len - 1` flipped, any in between.
                let payload_bits = 8 * payload.len();
                let start = 8 * ffi::SERIAL_HEADER + below(payload_bits);
                let len = (1 + below(32)).min(8 * v.len() - start);
                for bit in start..start + len {
                    if bit == start || bit == start + len - 1 || below(2) == 0 {
                        v[bit / 8] ^= 1 << (bit % 8);
                    }
                }
            }
            v
        }
        1 => good[..below(good.len())].to_vec(),
        2 => {
            let mut v = good.to_vec();
            for _ in 0..1 + below(32) {
                v.push(below(256) as u8);
            }
            v
        }
        3 => {
            for _ in 0..1 + below(3) {
                let bit = below(8 * p.len());
                p[bit / 8] ^= 1 << (bit % 8);
            }
            ffi::seal_state(&p)
        }
        4 => {
            let at = below(p.len());
            let end = (at + 1 + below(8)).min(p.len());
            for b in &mut p[at..end] {
                *b = below(256) as u8;
            }
            ffi::seal_state(&p)
        }
        5 | 6 if p.len() >= 8 => {
            let at = below(p.len() - 7);
            let x = EXTREME[below(EXTREME.len())];
            p[at..at + 8].copy_from_slice(&x.to_le_bytes());
            ffi::seal_state(&p)
        }
        5..=7 => {
            if below(2) == 0 {
                p.truncate(below(p.len()));
            } else {
                for _ in 0..1 + below(16) {
                    p.push(below(256) as u8);
                }
            }
            ffi::seal_state(&p)
        }
        _ => {
            let len = below(2 * p.len());
            ffi::seal_state(&(0..len).map(|_| below(256) as u8).collect::<Vec<_>>())
        }
    };
    (kind, bytes)
}

/// Test 2 of issue #17 item 11: `n` random mutations ([`mutate`]) of a state serialized
/// mid-run, from the random words of `next`. Each is deserialized into the running instance
/// `a` and must return fmi2Error (with an error message naming the call) or fmi2OK, a
/// damaged envelope (kinds 0-2) always fmi2Error, and `a` must be untouched. An accepted one
/// is restored into a scratch instance, which is serialized again (those bytes must
/// deserialize again), then steps and is read three times (any status but fmi2Fatal).
/// Afterwards `a` steps bit for bit as an instance that saw no mutation.
pub fn fuzz_states<M: Model>(run: &Run<'_, M>, n: usize, next: &mut dyn FnMut() -> u64) -> Fuzzed {
    use fmi2Status::{fmi2Error, fmi2Fatal, fmi2OK};
    let m = Master::<M>::new();
    let a = (run.ready)(&m, "a");
    let b = (run.ready)(&m, "b");
    for k in 0..run.warmup {
        assert_eq!(
            run.advance(&m, a, k),
            run.advance(&m, b, k),
            "warm-up step {k}"
        );
    }
    let good = m.serialize(a);
    let before = state::<M>(a);
    let mut report = Fuzzed::default();
    for i in 0..n {
        let (kind, bytes) = mutate(&good, next);
        report.tried += 1;
        if kind <= 2 {
            report.envelope += 1;
            assert_ne!(bytes, good, "mutation {i} (kind {kind}) changed nothing");
        }
        m.clear();
        let (st, s) = m.deserialize(a, &bytes);
        let msg = m.last();
        match st {
            fmi2Error => {
                report.refused += 1;
                if kind >= 3 {
                    report.refused_inside += 1;
                }
                assert!(s.is_null(), "mutation {i}");
                assert!(
                    msg.starts_with("fmi2DeSerializeFMUstate: ") && msg.contains("state refused"),
                    "mutation {i} (kind {kind}) refused without a message: {:#?}",
                    m.messages()
                );
                if msg.contains("panic") {
                    eprintln!("mutation {i} (kind {kind}): {msg}");
                    report.panics += 1;
                }
            }
            fmi2OK => {
                assert!(
                    kind > 2,
                    "mutation {i} (kind {kind}): a damaged envelope was accepted"
                );
                assert!(!s.is_null(), "mutation {i}: fmi2OK without a state");
                report.accepted += 1;
                let x = m.instantiate("scratch", None);
                let r = m.restore(x, s);
                match r {
                    fmi2OK => {
                        // The restored instance serializes to bytes that are accepted again.
                        let again = m.serialize(x);
                        let (st2, s2) = m.deserialize(a, &again);
                        assert_eq!(
                            st2,
                            fmi2OK,
                            "mutation {i} (kind {kind}): the re-serialized state is refused: {}",
                            m.last()
                        );
                        let mut s2 = s2;
                        assert_eq!(unsafe { ffi::free_fmu_state::<M>(a, &mut s2) }, fmi2OK);
                    }
                    fmi2Error => {}
                    _ => {
                        eprintln!("mutation {i} (kind {kind}): restore {r:?}: {}", m.last());
                        report.fatal += 1;
                    }
                }
                for k in 0..3 {
                    (run.inputs)(&m, x, run.warmup + k);
                    let (step, reads) = (m.step(x, run.h), m.outputs(x).0);
                    if step == fmi2Fatal || reads.contains(&fmi2Fatal) {
                        eprintln!(
                            "mutation {i} (kind {kind}): fatal after an accepted state: {:#?}",
                            m.messages()
                        );
                        report.fatal += 1;
                        break;
                    }
                }
                m.free(x);
            }
            other => {
                eprintln!("mutation {i} (kind {kind}): {other:?}: {msg}");
                report.fatal += 1;
            }
        }
        assert_eq!(
            state::<M>(a),
            before,
            "mutation {i} changed the instance's state"
        );
    }
    for k in run.warmup..run.warmup + 2 {
        let (sa, sb) = (run.advance(&m, a, k), run.advance(&m, b, k));
        assert_eq!(sa, sb, "step {k} after the mutated states");
    }
    m.free(a);
    m.free(b);
    report
}

/// What [`fuzz_calls`] saw.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Called {
    /// FMI calls made.
    pub calls: usize,
    /// Of those, by returned status: fmi2OK, fmi2Warning, fmi2Discard, fmi2Error.
    pub ok: usize,
    pub warning: usize,
    pub discard: usize,
    pub error: usize,
    /// fmi2DoStep calls that returned fmi2OK.
    pub steps: usize,
    /// Mutated serialized states ([`mutate`]) given to fmi2DeSerializeFMUstate, and of
    /// those accepted (a mutation that left a valid state; later set into the instance).
    pub mutated: usize,
    pub mutated_accepted: usize,
    /// Unmutated serialized states refused by fmi2DeSerializeFMUstate (must be 0: every
    /// state the model serialized, in any FMI state, is one it accepts).
    pub own_refused: usize,
    /// Instances in Error or Terminated restored to their initialized state.
    pub restarts: usize,
    /// The fmi2Error returns by function.
    pub errors_by_call: std::collections::BTreeMap<&'static str, usize>,
    /// Calls that returned fmi2Fatal (or a status that is not one of fmi2Status), and
    /// calls after which the instance was in the Fatal state: a panic of the FMU or a
    /// fatal error, each printed with its log.
    pub fatal: usize,
}

/// Test 3 of issue #17 item 11: `sequences` random sequences of `len` FMI calls each, from
/// the random words of `next`, on one instance per sequence (initialized by `run.ready`, a
/// third of them reset to before initialization): fmi2SetReal/Integer/Boolean of a random
/// variable, mostly an input (or a value reference that does not exist), to a random value
/// (mostly its start value, scaled a little or not; else its min or max, one beyond them,
/// the numbers of [`EXTREME`], a random integer), fmi2GetReal/Integer/
/// Boolean of random variables, fmi2DoStep at the current or another time by the run's step,
/// a fraction of it, 0, a negative, NaN or infinite size (after the run's inputs), the
/// calls of the state machine (fmi2SetupExperiment with random times, fmi2Enter/
/// ExitInitializationMode, fmi2Terminate, fmi2Reset), fmi2Get/Set/FreeFMUstate, the
/// serialization of a state and the deserialization of a mutated one ([`mutate`]; an
/// accepted one is kept and may be set later), fmi2CancelStep, fmi2Get*Status of a random
/// kind and fmi2SetDebugLogging. Every call in any state must return fmi2OK, fmi2Warning,
/// fmi2Discard or fmi2Error, never fmi2Fatal: the runtime turns a panic of the model into
/// fmi2Fatal, so this counts the panics that reach the caller. Counted in [`Called::fatal`]
/// (each printed with the log); the instance is then freed and the sequence ends. An
/// instance in Error or Terminated is mostly restored (fmi2SetFMUstate) to the state it had
/// after `run.ready` ([`Called::restarts`]).
pub fn fuzz_calls<M: Model>(
    run: &Run<'_, M>,
    sequences: usize,
    len: usize,
    next: &mut dyn FnMut() -> u64,
) -> Called {
    use crate::Kind;
    use fmi2Status::*;
    let decls = M::Vars::decls();
    let of = |k: Kind| decls.iter().filter(|d| d.kind == k).collect::<Vec<_>>();
    let (reals, ints, bools) = (of(Kind::Real), of(Kind::Integer), of(Kind::Boolean));
    let bogus_vr = decls.len() as u32 + 1000;
    let mut report = Called::default();
    for seq in 0..sequences {
        let m = Master::<M>::new();
        let mut below = |k: usize| (next() % k.max(1) as u64) as usize;
        let c = (run.ready)(&m, "fuzz");
        // The initialized instance's state, to restart from (fmi2SetFMUstate is allowed in
        // every state but Fatal; much cheaper than a new instance of the heavier models).
        let mut initial: fmi2FMUstate = std::ptr::null_mut();
        assert_eq!(unsafe { ffi::get_fmu_state::<M>(c, &mut initial) }, fmi2OK);
        if below(3) == 0 {
            // A third of the sequences start before initialization.
            assert_eq!(unsafe { ffi::reset::<M>(c) }, fmi2OK, "{}", m.last());
        }
        // States got or deserialized in this sequence (live until freed here) and bytes
        // serialized from them.
        let mut held: Vec<fmi2FMUstate> = Vec::new();
        let mut saved: Vec<Vec<u8>> = Vec::new();
        let mut k = run.warmup;
        for call in 0..len {
            // An instance in Error or Terminated can only be reset or restored: most of the
            // time it is restored to its initialized state, so that the sequence goes on
            // stepping.
            if matches!(state::<M>(c), State::Error | State::Terminated) && below(3) != 0 {
                let st = unsafe { ffi::set_fmu_state::<M>(c, initial) };
                assert_eq!(st, fmi2OK, "sequence {seq}: restart: {}", m.last());
                k = run.warmup;
                report.restarts += 1;
            }
            // A Real value for `d`: mostly its start value (scaled a little or not), else
            // its bounds, just beyond them, or an extreme number.
            let real_for = |d: &crate::VarDecl, below: &mut dyn FnMut(usize) -> usize| {
                let start: f64 = d.start.parse().unwrap_or(0.0);
                match below(10) {
                    0..=5 => start * [1.0, 0.99, 1.01, 0.5, 2.0, 0.0][below(6)],
                    6 => d.spec.min.unwrap_or(-1.0),
                    7 => d.spec.max.unwrap_or(1.0),
                    8 => d.spec.min.map_or(-1e6, |x| x - 1e-3) * [1.0, -1.0][below(2)],
                    _ => EXTREME[below(EXTREME.len())],
                }
            };
            let what = below(40);
            let (name, st): (&'static str, fmi2Status) = unsafe {
                match what {
                    0..=5 => {
                        let (vr, v) = if below(20) == 0 || reals.is_empty() {
                            (bogus_vr, 1.0)
                        } else {
                            let d = pick(&reals, &mut below);
                            (d.value_reference, real_for(d, &mut below))
                        };
                        ("fmi2SetReal", ffi::set_real::<M>(c, &vr, 1, &v))
                    }
                    6 => {
                        let (vr, v) = if below(20) == 0 || ints.is_empty() {
                            (bogus_vr, 0)
                        } else {
                            let d = pick(&ints, &mut below);
                            let start: i32 = d.start.parse().unwrap_or(0);
                            let lo = d.spec.min.unwrap_or(-10.0) as i32;
                            let hi = d.spec.max.unwrap_or(10.0) as i32;
                            let v = match below(8) {
                                0..=3 => start,
                                4 => lo + below((hi - lo).max(0) as usize + 1) as i32,
                                5 => lo.saturating_sub(1),
                                6 => hi.saturating_add(1),
                                _ => next_i32(&mut below),
                            };
                            (d.value_reference, v)
                        };
                        ("fmi2SetInteger", ffi::set_integer::<M>(c, &vr, 1, &v))
                    }
                    7 => {
                        let vr = if below(20) == 0 || bools.is_empty() {
                            bogus_vr
                        } else {
                            pick(&bools, &mut below).value_reference
                        };
                        let v = [fmi2False, fmi2True, fmi2False, fmi2True, 7][below(5)];
                        ("fmi2SetBoolean", ffi::set_boolean::<M>(c, &vr, 1, &v))
                    }
                    8..=10 => {
                        let n = 1 + below(4);
                        let vrs: Vec<u32> = (0..n)
                            .map(|_| match below(20) {
                                0 => bogus_vr,
                                _ => decls[below(decls.len())].value_reference,
                            })
                            .collect();
                        // The kind of the first one (a mixed list is an error by name).
                        let kind = decls
                            .iter()
                            .find(|d| d.value_reference == vrs[0])
                            .map_or(Kind::Real, |d| d.kind);
                        match kind {
                            Kind::Integer => {
                                let mut out = vec![0; n];
                                (
                                    "fmi2GetInteger",
                                    ffi::get_integer::<M>(c, vrs.as_ptr(), n, out.as_mut_ptr()),
                                )
                            }
                            Kind::Boolean => {
                                let mut out = vec![0; n];
                                (
                                    "fmi2GetBoolean",
                                    ffi::get_boolean::<M>(c, vrs.as_ptr(), n, out.as_mut_ptr()),
                                )
                            }
                            _ => {
                                let mut out = vec![0.0; n];
                                (
                                    "fmi2GetReal",
                                    ffi::get_real::<M>(c, vrs.as_ptr(), n, out.as_mut_ptr()),
                                )
                            }
                        }
                    }
                    11..=20 => {
                        if below(2) == 0 {
                            (run.inputs)(&m, c, k);
                            k += 1;
                        }
                        let now = instance::<M>(c).time();
                        let t = if below(20) == 0 { now + run.h } else { now };
                        let h = match below(20) {
                            0 => 0.5 * run.h,
                            1 => 0.0,
                            2 => -run.h,
                            3 => f64::NAN,
                            4 => f64::INFINITY,
                            _ => run.h,
                        };
                        let st = ffi::do_step::<M>(c, t, h, fmi2True);
                        if st == fmi2OK {
                            report.steps += 1;
                        }
                        ("fmi2DoStep", st)
                    }
                    21 => {
                        let start = [0.0, 1.0, -1.0, f64::NAN][below(4)];
                        let stop = [10.0, 0.5, -5.0, f64::INFINITY][below(4)];
                        let st = ffi::setup_experiment::<M>(
                            c,
                            below(2) as fmi2Boolean,
                            [1e-6, -1.0, f64::NAN][below(3)],
                            start,
                            below(2) as fmi2Boolean,
                            stop,
                        );
                        ("fmi2SetupExperiment", st)
                    }
                    22 => match below(4) {
                        0 => (
                            "fmi2EnterInitializationMode",
                            ffi::enter_initialization_mode::<M>(c),
                        ),
                        1 => (
                            "fmi2ExitInitializationMode",
                            ffi::exit_initialization_mode::<M>(c),
                        ),
                        2 => ("fmi2Terminate", ffi::terminate::<M>(c)),
                        _ => ("fmi2Reset", ffi::reset::<M>(c)),
                    },
                    23..=26 => match below(16) {
                        0 => (
                            "fmi2SetFMUstate",
                            ffi::set_fmu_state::<M>(c, std::ptr::null_mut()),
                        ),
                        1..=5 if !held.is_empty() => {
                            let s = held[below(held.len())];
                            ("fmi2SetFMUstate", ffi::set_fmu_state::<M>(c, s))
                        }
                        6..=9 if !held.is_empty() => {
                            let mut s = held.swap_remove(below(held.len()));
                            ("fmi2FreeFMUstate", ffi::free_fmu_state::<M>(c, &mut s))
                        }
                        _ => {
                            let mut s: fmi2FMUstate = std::ptr::null_mut();
                            let st = ffi::get_fmu_state::<M>(c, &mut s);
                            if !s.is_null() {
                                held.push(s);
                            }
                            ("fmi2GetFMUstate", st)
                        }
                    },
                    27..=32 if saved.is_empty() || below(3) == 0 => {
                        // Serialize a held state, or the instance's (got and held first).
                        let mut got = fmi2OK;
                        if held.is_empty() || below(2) == 0 {
                            let mut s: fmi2FMUstate = std::ptr::null_mut();
                            got = ffi::get_fmu_state::<M>(c, &mut s);
                            if !s.is_null() {
                                held.push(s);
                            }
                        }
                        if got != fmi2OK {
                            ("fmi2GetFMUstate", got)
                        } else {
                            let s = held[below(held.len())];
                            let mut size = 0usize;
                            let st = ffi::serialized_fmu_state_size::<M>(c, s, &mut size);
                            if st != fmi2OK {
                                ("fmi2SerializedFMUstateSize", st)
                            } else {
                                // Sometimes a buffer too small.
                                let n = if below(8) == 0 { size / 2 } else { size };
                                let mut buf = vec![0u8; n];
                                let p = buf.as_mut_ptr() as *mut fmi2Byte;
                                let st = ffi::serialize_fmu_state::<M>(c, s, p, n);
                                if st == fmi2OK {
                                    saved.push(buf);
                                }
                                ("fmi2SerializeFMUstate", st)
                            }
                        }
                    }
                    27..=32 => {
                        // Deserialize a serialized state, mutated 3 times in 4.
                        let good = &saved[below(saved.len())];
                        let bytes = if below(4) == 0 {
                            good.clone()
                        } else {
                            report.mutated += 1;
                            mutate(good, &mut || below(usize::MAX) as u64).1
                        };
                        let mutated = &bytes != good;
                        let (st, s) = m.deserialize(c, &bytes);
                        if !mutated && st != fmi2OK {
                            // A state this model serialized must be accepted, in any state.
                            eprintln!(
                                "sequence {seq}, call {call}: own state refused: {}",
                                m.last()
                            );
                            report.own_refused += 1;
                        }
                        if !s.is_null() {
                            if mutated {
                                report.mutated_accepted += 1;
                            }
                            held.push(s);
                        }
                        ("fmi2DeSerializeFMUstate", st)
                    }
                    33 => ("fmi2CancelStep", ffi::cancel_step::<M>(c)),
                    34..=36 => {
                        let kind = below(6) as c_int - 1;
                        match below(3) {
                            0 => {
                                let mut v = 0;
                                ("fmi2GetStatus", ffi::get_status::<M>(c, kind, &mut v))
                            }
                            1 => {
                                let mut v = 0.0;
                                (
                                    "fmi2GetRealStatus",
                                    ffi::get_real_status::<M>(c, kind, &mut v),
                                )
                            }
                            _ => {
                                let mut v = 0;
                                (
                                    "fmi2GetBooleanStatus",
                                    ffi::get_boolean_status::<M>(c, kind, &mut v),
                                )
                            }
                        }
                    }
                    _ => {
                        let on = below(2) as fmi2Boolean;
                        let cat = CString::new(
                            ["logStatusError", "logCalls", "logEvents", "noSuchCategory"][below(4)],
                        )
                        .unwrap();
                        let cats = [cat.as_ptr()];
                        let n = below(2);
                        (
                            "fmi2SetDebugLogging",
                            ffi::set_debug_logging::<M>(c, on, n, cats.as_ptr()),
                        )
                    }
                }
            };
            report.calls += 1;
            match st {
                fmi2OK => report.ok += 1,
                fmi2Warning => report.warning += 1,
                fmi2Discard => report.discard += 1,
                fmi2Error => {
                    report.error += 1;
                    *report.errors_by_call.entry(name).or_default() += 1;
                }
                _ => {}
            }
            if !matches!(st, fmi2OK | fmi2Warning | fmi2Discard | fmi2Error)
                || state::<M>(c) == State::Fatal
            {
                eprintln!(
                    "sequence {seq}, call {call}: {name} returned {st:?}, instance {:?}: {:#?}",
                    state::<M>(c),
                    m.messages()
                );
                report.fatal += 1;
                break;
            }
            // The log is kept short (the recent part of it is printed on a fatal).
            if m.log.borrow().len() > 200 {
                m.clear();
            }
        }
        if state::<M>(c) != State::Fatal {
            held.push(initial);
            for mut s in held {
                let st = unsafe { ffi::free_fmu_state::<M>(c, &mut s) };
                assert_eq!(st, fmi2OK, "sequence {seq}: fmi2FreeFMUstate: {}", m.last());
            }
        }
        // (In Fatal the held states leak: fmi2FreeFMUstate is not allowed there.)
        m.free(c);
    }
    report
}

/// Mostly (3 in 4) one of the inputs among `of` (settable in every state but Error and
/// Terminated), else any of them.
fn pick<'a>(
    of: &[&'a crate::VarDecl],
    below: &mut dyn FnMut(usize) -> usize,
) -> &'a crate::VarDecl {
    let inputs: Vec<_> = of
        .iter()
        .filter(|d| d.spec.causality == modeldesc::Causality::Input)
        .collect();
    if !inputs.is_empty() && below(4) != 0 {
        inputs[below(inputs.len())]
    } else {
        of[below(of.len())]
    }
}

fn next_i32(below: &mut dyn FnMut(usize) -> usize) -> i32 {
    (below(1 << 16) as u32 | (below(1 << 16) as u32) << 16) as i32
}
