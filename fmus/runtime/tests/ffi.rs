//! The exported C symbols of `export_fmu!`, called through `extern "C"` declarations as a
//! C master would link them (they are defined in this test binary by the macro).
mod model;
use model::Lag;

fmu_runtime::export_fmu!(Lag);

use fmu_runtime::fmi2::*;
use std::ffi::{c_char, c_int, CStr, CString};

extern "C" {
    fn fmi2GetVersion() -> fmi2String;
    fn fmi2GetTypesPlatform() -> fmi2String;
    fn fmi2Instantiate(
        name: fmi2String,
        t: c_int,
        guid: fmi2String,
        res: fmi2String,
        f: *const fmi2CallbackFunctions,
        visible: fmi2Boolean,
        logging: fmi2Boolean,
    ) -> fmi2Component;
    fn fmi2SetupExperiment(
        c: fmi2Component,
        td: fmi2Boolean,
        tol: f64,
        t0: f64,
        sd: fmi2Boolean,
        t1: f64,
    ) -> fmi2Status;
    fn fmi2EnterInitializationMode(c: fmi2Component) -> fmi2Status;
    fn fmi2ExitInitializationMode(c: fmi2Component) -> fmi2Status;
    fn fmi2SetReal(c: fmi2Component, vr: *const u32, n: usize, v: *const f64) -> fmi2Status;
    fn fmi2GetReal(c: fmi2Component, vr: *const u32, n: usize, v: *mut f64) -> fmi2Status;
    fn fmi2DoStep(c: fmi2Component, t: f64, h: f64, no_prior: fmi2Boolean) -> fmi2Status;
    fn fmi2Terminate(c: fmi2Component) -> fmi2Status;
    fn fmi2FreeInstance(c: fmi2Component);
    fn cradle_model_description(buf: *mut c_char, len: usize) -> usize;
    fn cradle_write_resources(dir: *const c_char) -> c_int;
    fn cradle_test_logger(
        env: fmi2ComponentEnvironment,
        i: fmi2String,
        s: fmi2Status,
        c: fmi2String,
        f: fmi2String,
        ...
    );
}

#[test]
fn version_and_platform() {
    unsafe {
        assert_eq!(CStr::from_ptr(fmi2GetVersion()).to_str().unwrap(), "2.0");
        assert_eq!(
            CStr::from_ptr(fmi2GetTypesPlatform()).to_str().unwrap(),
            "default"
        );
    }
}

extern "C" fn ignore(
    _: *mut std::ffi::c_void,
    _: *const c_char,
    _: c_int,
    _: *const c_char,
    _: *const c_char,
) {
}

#[repr(C)]
struct CEnv {
    sink: extern "C" fn(*mut std::ffi::c_void, *const c_char, c_int, *const c_char, *const c_char),
    user: *mut std::ffi::c_void,
}

#[test]
fn a_simulation_through_the_exported_symbols() {
    let mut env = CEnv {
        sink: ignore,
        user: std::ptr::null_mut(),
    };
    let cb = fmi2CallbackFunctions {
        logger: Some(cradle_test_logger),
        allocateMemory: None,
        freeMemory: None,
        stepFinished: None,
        componentEnvironment: &mut env as *mut CEnv as *mut _,
    };
    let name = CString::new("sym").unwrap();
    let guid = CString::new(fmu_runtime::guid::<Lag>()).unwrap();
    unsafe {
        let c = fmi2Instantiate(name.as_ptr(), 1, guid.as_ptr(), std::ptr::null(), &cb, 0, 0);
        assert!(!c.is_null());
        assert_eq!(
            fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0),
            fmi2Status::fmi2OK
        );
        assert_eq!(fmi2EnterInitializationMode(c), fmi2Status::fmi2OK);
        assert_eq!(fmi2ExitInitializationMode(c), fmi2Status::fmi2OK);
        let (u, y) = (0u32, 3u32);
        assert_eq!(fmi2SetReal(c, &u, 1, &1.0), fmi2Status::fmi2OK);
        assert_eq!(fmi2DoStep(c, 0.0, 1.0, 1), fmi2Status::fmi2OK);
        let mut v = 0.0;
        assert_eq!(fmi2GetReal(c, &y, 1, &mut v), fmi2Status::fmi2OK);
        // One exact step of the lag from 0 towards 1 with tau = 1, h = 1: 1 - e^-1.
        assert!((v - (1.0 - (-1.0f64).exp())).abs() < 1e-15, "{v}");
        assert_eq!(fmi2Terminate(c), fmi2Status::fmi2OK);
        fmi2FreeInstance(c);
    }
}

#[test]
fn model_description_symbol_reports_size_then_writes_the_xml() {
    let xml = fmu_runtime::model_description_xml::<Lag>();
    unsafe {
        let n = cradle_model_description(std::ptr::null_mut(), 0);
        assert_eq!(n, xml.len());
        let mut buf = vec![0 as c_char; n + 1];
        assert_eq!(cradle_model_description(buf.as_mut_ptr(), n + 1), n);
        assert_eq!(CStr::from_ptr(buf.as_ptr()).to_str().unwrap(), xml);
        // A short buffer gets a prefix and the full length back.
        let mut short = vec![0 as c_char; 10];
        assert_eq!(cradle_model_description(short.as_mut_ptr(), 10), n);
        let bytes: Vec<u8> = short.iter().map(|&b| b as u8).collect();
        assert_eq!(&bytes[..], &xml.as_bytes()[..10]);
    }
}

#[test]
fn write_resources_symbol() {
    let dir = tempfile::tempdir().unwrap();
    let d = CString::new(dir.path().to_str().unwrap()).unwrap();
    assert_eq!(unsafe { cradle_write_resources(d.as_ptr()) }, 0);
    assert_eq!(
        std::fs::read_to_string(dir.path().join("table.txt")).unwrap(),
        "1 2 3\n"
    );
    assert_eq!(unsafe { cradle_write_resources(std::ptr::null()) }, 1);
    let missing = CString::new(dir.path().join("no/such/dir").to_str().unwrap()).unwrap();
    assert_eq!(unsafe { cradle_write_resources(missing.as_ptr()) }, 2);
}
