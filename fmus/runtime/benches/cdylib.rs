//! The importer's hot path on a real FMU binary built with this runtime: one `fmi2DoStep`
//! plus one `fmi2GetReal` of a single output, called through `dlopen`ed symbols exactly as
//! an importer calls them (no Rust generics inlined across the boundary).
//!
//! The binary is not built by this crate (an FMU face depends on the runtime, not the other
//! way round); give it in the environment:
//!
//! ```text
//! cargo build --release -p couch-fmu
//! CRADLE_BENCH_CDYLIB=$CARGO_TARGET_DIR/release/libcouch_fmu.so \
//!   cargo bench -p fmu-runtime --bench cdylib
//! ```
//!
//! `CRADLE_BENCH_OUTPUT` names the output read (default: the first output of the model).
//! With `CRADLE_BENCH_INPUT=<name of a Real input>` each round also sets that input (to its
//! start value) before the step: `fmi2SetReal` + `fmi2DoStep` + `fmi2GetReal`.
//! A binary without `cradle_model_description` (a C FMU, as the floor to compare with) is
//! measured with `CRADLE_BENCH_GUID` and `CRADLE_BENCH_VR` given instead.
//! With `CRADLE_BENCH_PAIRS=<n>` it runs `n` pairs once and prints the last value instead of
//! running criterion, for instruction counting:
//! `valgrind --tool=callgrind <bench binary>` then the inclusive cost of `fmi2DoStep` and
//! `fmi2GetReal` divided by their call counts. Without `CRADLE_BENCH_CDYLIB` it does nothing.
use criterion::Criterion;
use fmu_runtime::fmi2::*;
use std::ffi::{c_char, c_int, c_void, CString};
use std::hint::black_box;

extern "C" {
    // The C test logger of tests/c (feature `c-test-logger`, on for this crate's dev builds).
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

extern "C" fn sink(
    _user: *mut c_void,
    _inst: *const c_char,
    status: c_int,
    _cat: *const c_char,
    msg: *const c_char,
) {
    let m = unsafe { std::ffi::CStr::from_ptr(msg) }.to_string_lossy();
    eprintln!("FMU log (status {status}): {m}");
}

type Describe = unsafe extern "C" fn(*mut c_char, usize) -> usize;
type Instantiate = unsafe extern "C" fn(
    fmi2String,
    c_int,
    fmi2String,
    fmi2String,
    *const fmi2CallbackFunctions,
    fmi2Boolean,
    fmi2Boolean,
) -> fmi2Component;
type Setup =
    unsafe extern "C" fn(fmi2Component, fmi2Boolean, f64, f64, fmi2Boolean, f64) -> fmi2Status;
type Unary = unsafe extern "C" fn(fmi2Component) -> fmi2Status;
type Free = unsafe extern "C" fn(fmi2Component);
type DoStep = unsafe extern "C" fn(fmi2Component, f64, f64, fmi2Boolean) -> fmi2Status;
type GetReal = unsafe extern "C" fn(fmi2Component, *const u32, usize, *mut f64) -> fmi2Status;
type SetReal = unsafe extern "C" fn(fmi2Component, *const u32, usize, *const f64) -> fmi2Status;

struct Fns {
    do_step: DoStep,
    get_real: GetReal,
    set_real: SetReal,
    free: Free,
}

/// What one round does: the output read and, optionally, the input set (vr, value).
#[derive(Clone, Copy)]
struct Round {
    output: u32,
    input: Option<(u32, f64)>,
}

fn load(path: &str) -> (libloading::Library, Fns, fmi2Component, Round, Box<CEnv>) {
    let lib = unsafe { libloading::Library::new(path) }.expect("dlopen");
    unsafe {
        let (guid, round) = match (
            std::env::var("CRADLE_BENCH_GUID"),
            std::env::var("CRADLE_BENCH_VR"),
        ) {
            // A binary without `cradle_model_description` (e.g. a C FMU, for reference).
            (Ok(g), Ok(vr)) => {
                let output = vr.parse().expect("CRADLE_BENCH_VR: a value reference");
                (
                    g,
                    Round {
                        output,
                        input: None,
                    },
                )
            }
            _ => {
                let describe: Describe = *lib.get(b"cradle_model_description\0").unwrap();
                let n = describe(std::ptr::null_mut(), 0);
                let mut buf = vec![0u8; n + 1];
                describe(buf.as_mut_ptr() as *mut c_char, buf.len());
                let xml = std::str::from_utf8(&buf[..n]).unwrap();
                let md = modeldesc::ModelDescription::from_xml(xml).expect("model description");
                let real = |name: &str| {
                    let v = md.variable_by_name(name).expect("no such variable");
                    assert_eq!(v.var_type.type_name(), "Real", "{name} is not a Real");
                    v
                };
                let output = match std::env::var("CRADLE_BENCH_OUTPUT") {
                    Ok(name) => real(&name),
                    Err(_) => md.outputs().next().expect("the model has no output"),
                };
                let input = std::env::var("CRADLE_BENCH_INPUT").ok().map(|name| {
                    let v = real(&name);
                    (v.value_reference, v.real_start().unwrap_or(0.0))
                });
                let round = Round {
                    output: output.value_reference,
                    input,
                };
                (md.guid.clone(), round)
            }
        };

        let instantiate: Instantiate = *lib.get(b"fmi2Instantiate\0").unwrap();
        let setup: Setup = *lib.get(b"fmi2SetupExperiment\0").unwrap();
        let enter: Unary = *lib.get(b"fmi2EnterInitializationMode\0").unwrap();
        let exit: Unary = *lib.get(b"fmi2ExitInitializationMode\0").unwrap();
        let fns = Fns {
            do_step: *lib.get(b"fmi2DoStep\0").unwrap(),
            get_real: *lib.get(b"fmi2GetReal\0").unwrap(),
            set_real: *lib.get(b"fmi2SetReal\0").unwrap(),
            free: *lib.get(b"fmi2FreeInstance\0").unwrap(),
        };
        let mut env = Box::new(CEnv {
            sink,
            user: std::ptr::null_mut(),
        });
        let cb = Box::leak(Box::new(fmi2CallbackFunctions {
            logger: Some(cradle_test_logger),
            allocateMemory: None,
            freeMemory: None,
            stepFinished: None,
            componentEnvironment: &mut *env as *mut CEnv as *mut c_void,
        }));
        let name = CString::new("bench").unwrap();
        let guid = CString::new(guid).unwrap();
        let c = instantiate(name.as_ptr(), 1, guid.as_ptr(), std::ptr::null(), cb, 0, 0);
        assert!(!c.is_null(), "fmi2Instantiate failed");
        assert_eq!(setup(c, 0, 0.0, 0.0, 0, 0.0), fmi2Status::fmi2OK);
        assert_eq!(enter(c), fmi2Status::fmi2OK);
        assert_eq!(exit(c), fmi2Status::fmi2OK);
        (lib, fns, c, round, env)
    }
}

/// One round; a communication step that is a power of two keeps `t` exact.
#[inline(always)]
fn round(fns: &Fns, c: fmi2Component, r: Round, t: &mut f64) -> f64 {
    let h = 0.5;
    let mut v = 0.0;
    unsafe {
        if let Some((vr, value)) = r.input {
            assert_eq!((fns.set_real)(c, &vr, 1, &value), fmi2Status::fmi2OK);
        }
        assert_eq!((fns.do_step)(c, *t, h, fmi2True), fmi2Status::fmi2OK);
        *t += h;
        assert_eq!((fns.get_real)(c, &r.output, 1, &mut v), fmi2Status::fmi2OK);
    }
    v
}

fn main() {
    let Ok(path) = std::env::var("CRADLE_BENCH_CDYLIB") else {
        eprintln!("CRADLE_BENCH_CDYLIB is not set: nothing to measure");
        return;
    };
    let (_lib, fns, c, r, _env) = load(&path);
    let mut t = 0.0;
    if let Ok(n) = std::env::var("CRADLE_BENCH_PAIRS") {
        let n: u64 = n.parse().expect("CRADLE_BENCH_PAIRS: a count");
        let mut last = 0.0;
        for _ in 0..n {
            last = round(&fns, c, black_box(r), &mut t);
        }
        println!("{n} rounds, last value {last:?}, t = {t}");
    } else {
        let label = if r.input.is_some() {
            "cdylib/set_real+do_step+get_real"
        } else {
            "cdylib/do_step+get_real"
        };
        let mut crit = Criterion::default().configure_from_args();
        crit.bench_function(label, |b| {
            b.iter(|| black_box(round(&fns, c, black_box(r), &mut t)))
        });
        crit.final_summary();
    }
    unsafe { (fns.free)(c) };
}
