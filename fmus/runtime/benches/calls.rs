//! Cost of the runtime's per-call work (checks, catch_unwind, state machine) around a
//! trivial model: one fmi2SetReal + fmi2DoStep + fmi2GetReal round, and an FMU state
//! get/serialize/deserialize/set round.
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

#[path = "../tests/harness/mod.rs"]
mod harness;
#[path = "../tests/model/mod.rs"]
mod model;

use fmu_runtime::ffi;
use fmu_runtime::fmi2::*;
use harness::*;
use model::Lag;

fn calls(c: &mut Criterion) {
    let m = Master::new();
    let inst = m.ready("bench");
    let mut t = 0.0;
    c.bench_function("set_real+do_step+get_real", |b| {
        b.iter(|| {
            set_r(inst, U, black_box(1.0));
            step(inst, t, 1e-3);
            t += 1e-3;
            black_box(real(inst, SUM))
        })
    });
    c.bench_function("fmu_state_serialize_round_trip", |b| {
        b.iter(|| unsafe {
            let mut s: fmi2FMUstate = std::ptr::null_mut();
            ffi::get_fmu_state::<Lag>(inst, &mut s);
            let mut n = 0usize;
            ffi::serialized_fmu_state_size::<Lag>(inst, s, &mut n);
            let mut buf = vec![0 as fmi2Byte; n];
            ffi::serialize_fmu_state::<Lag>(inst, s, buf.as_mut_ptr(), n);
            let mut s2: fmi2FMUstate = std::ptr::null_mut();
            ffi::deserialize_fmu_state::<Lag>(inst, buf.as_ptr(), n, &mut s2);
            ffi::set_fmu_state::<Lag>(inst, s2);
            ffi::free_fmu_state::<Lag>(inst, &mut s);
            ffi::free_fmu_state::<Lag>(inst, &mut s2);
        })
    });
    free(inst);
}

criterion_group!(benches, calls);
criterion_main!(benches);
