//! Test harness: a master's side of the FMI calls for the `Lag` test model, with the C logger
//! of `tests/c/test_logger.c` recording every message.
#![allow(dead_code)]

use crate::model::Lag;
use fmu_runtime::ffi;
use fmu_runtime::fmi2::*;
use fmu_runtime::instance::{Instance, State};
use std::ffi::{c_int, CString};

pub use fmu_runtime::testing::Entry;
use fmu_runtime::testing::Logger;

// Value references of LagVars, in declaration order.
pub const U: u32 = 0;
pub const TAU: u32 = 1;
pub const OFFSET: u32 = 2;
pub const Y: u32 = 3;
pub const SUM: u32 = 4;
pub const RATE: u32 = 5;
pub const STEPS: u32 = 6;
pub const MODE: u32 = 7;
pub const PANIC_NEXT: u32 = 8;
pub const DISCARD_NEXT: u32 = 9;
pub const LABEL: u32 = 10;
pub const ECHO: u32 = 11;
pub const CALLS: u32 = 12;

pub use fmi2Status::*;

/// One master with its logger; owns the environment the instances log into.
pub struct Master {
    logger: Logger,
    pub callbacks: fmi2CallbackFunctions,
}

impl Master {
    pub fn new() -> Master {
        let logger = Logger::new();
        let callbacks = logger.callbacks;
        Master { logger, callbacks }
    }

    pub fn guid() -> String {
        fmu_runtime::guid::<Lag>()
    }

    /// fmi2Instantiate with the given GUID (None: the right one) and resource URI.
    pub fn instantiate_with(
        &self,
        name: &str,
        fmu_type: c_int,
        guid: Option<&str>,
        resources: Option<&str>,
        logging_on: bool,
    ) -> fmi2Component {
        let name = CString::new(name).unwrap();
        let guid = CString::new(guid.map(str::to_string).unwrap_or_else(Self::guid)).unwrap();
        let res = resources.map(|r| CString::new(r).unwrap());
        unsafe {
            ffi::instantiate::<Lag>(
                name.as_ptr(),
                fmu_type,
                guid.as_ptr(),
                res.as_ref().map_or(std::ptr::null(), |r| r.as_ptr()),
                &self.callbacks,
                fmi2False,
                logging_on as c_int,
            )
        }
    }

    pub fn instantiate(&self, name: &str) -> fmi2Component {
        let c = self.instantiate_with(name, 1, None, None, false);
        assert!(!c.is_null(), "instantiate failed: {:?}", self.entries());
        c
    }

    /// Instantiated, set up at t = 0 without stop time, initialized.
    pub fn ready(&self, name: &str) -> fmi2Component {
        let c = self.instantiate(name);
        unsafe {
            assert_eq!(ffi::setup_experiment::<Lag>(c, 0, 0.0, 0.0, 0, 0.0), fmi2OK);
            assert_eq!(ffi::enter_initialization_mode::<Lag>(c), fmi2OK);
            assert_eq!(
                ffi::exit_initialization_mode::<Lag>(c),
                fmi2OK,
                "{:?}",
                self.entries()
            );
        }
        c
    }

    pub fn entries(&self) -> Vec<Entry> {
        self.logger.entries()
    }

    pub fn messages(&self) -> Vec<String> {
        self.logger.messages()
    }

    pub fn last(&self) -> Entry {
        self.logger.entries().pop().expect("no log entry")
    }

    pub fn clear(&self) {
        self.logger.clear();
    }

    /// Asserts that some logged message contains all of `parts`.
    pub fn assert_logged(&self, parts: &[&str]) {
        let m = self.messages();
        assert!(
            m.iter().any(|x| parts.iter().all(|p| x.contains(p))),
            "no message with {parts:?} in {m:#?}"
        );
    }
}

pub fn state(c: fmi2Component) -> State {
    unsafe { &*(c as *const Instance<Lag>) }.state()
}

pub fn inst<'a>(c: fmi2Component) -> &'a Instance<Lag> {
    unsafe { &*(c as *const Instance<Lag>) }
}

pub fn get_r(c: fmi2Component, vr: u32) -> (fmi2Status, f64) {
    let mut v = f64::NAN;
    let s = unsafe { ffi::get_real::<Lag>(c, &vr, 1, &mut v) };
    (s, v)
}

pub fn real(c: fmi2Component, vr: u32) -> f64 {
    let (s, v) = get_r(c, vr);
    assert_eq!(s, fmi2OK, "getReal({vr})");
    v
}

pub fn get_i(c: fmi2Component, vr: u32) -> (fmi2Status, i32) {
    let mut v = -1;
    let s = unsafe { ffi::get_integer::<Lag>(c, &vr, 1, &mut v) };
    (s, v)
}

pub fn set_r(c: fmi2Component, vr: u32, v: f64) -> fmi2Status {
    unsafe { ffi::set_real::<Lag>(c, &vr, 1, &v) }
}

pub fn set_i(c: fmi2Component, vr: u32, v: i32) -> fmi2Status {
    unsafe { ffi::set_integer::<Lag>(c, &vr, 1, &v) }
}

pub fn set_b(c: fmi2Component, vr: u32, v: bool) -> fmi2Status {
    let v = v as c_int;
    unsafe { ffi::set_boolean::<Lag>(c, &vr, 1, &v) }
}

pub fn step(c: fmi2Component, t: f64, h: f64) -> fmi2Status {
    unsafe { ffi::do_step::<Lag>(c, t, h, fmi2True) }
}

pub fn free(c: fmi2Component) {
    unsafe { ffi::free_instance::<Lag>(c) }
}
