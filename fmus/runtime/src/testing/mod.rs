//! A master's side of the FMI calls for the tests of the FMU face crates (feature
//! `c-test-logger`, never in an FMU build): instances of any [`Model`] created through the
//! C entry points of [`crate::ffi`], with the variadic C logger of `tests/c/test_logger.c`
//! recording every message, and the FMU-state calls as byte vectors.
//!
//! Everything here goes through the same `unsafe` entry points a C master calls; the
//! component pointers handed out are valid until [`Master::free`] (or the end of the test).
//!
//! The robustness checks that every FMU crate runs on its model, seeded and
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

mod calls;
mod checks;
mod states;
pub use calls::*;
pub use checks::*;
pub use states::*;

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

/// The C logger of `tests/c/test_logger.c` and the log it records into: `callbacks` for
/// fmi2Instantiate, valid as long as the logger lives (the log and its environment are boxed).
pub struct Logger {
    log: Box<RefCell<Vec<Entry>>>,
    _env: Box<CEnv>,
    pub callbacks: fmi2CallbackFunctions,
}

impl Default for Logger {
    fn default() -> Self {
        Self::new()
    }
}

impl Logger {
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
        Logger {
            log,
            _env: env,
            callbacks,
        }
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

    pub fn clear(&self) {
        self.log.borrow_mut().clear();
    }
}

/// A master of instances of `M` with its logger.
pub struct Master<M: Model> {
    logger: Logger,
    _model: PhantomData<M>,
}

impl<M: Model> Default for Master<M> {
    fn default() -> Self {
        Self::new()
    }
}

impl<M: Model> Master<M> {
    pub fn new() -> Self {
        Master {
            logger: Logger::new(),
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
                &self.logger.callbacks,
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
        self.logger.entries()
    }

    pub fn messages(&self) -> Vec<String> {
        self.logger.messages()
    }

    /// The last logged message (empty if none).
    pub fn last(&self) -> String {
        self.logger
            .log
            .borrow()
            .last()
            .map(|e| e.message.clone())
            .unwrap_or_default()
    }

    pub fn clear(&self) {
        self.logger.clear();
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

impl<'a, M: Model> Run<'a, M> {
    pub fn new(ready: Ready<'a, M>, inputs: Inputs<'a, M>, h: f64, warmup: usize) -> Self {
        Run {
            ready,
            inputs,
            h,
            warmup,
        }
    }

    /// The output `name` of a new instance after the warm-up steps (a value a forged state
    /// replaces).
    pub fn after_warmup(&self, name: &str) -> f64 {
        let m = Master::<M>::new();
        let a = (self.ready)(&m, "a");
        for k in 0..self.warmup {
            (self.inputs)(&m, a, k);
            assert_eq!(m.step(a, self.h), fmi2Status::fmi2OK, "{:#?}", m.messages());
        }
        let (_, x) = m.get(a, name);
        m.free(a);
        x
    }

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
