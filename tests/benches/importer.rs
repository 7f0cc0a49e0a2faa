//! Importer hot path: one `fmi2DoStep` plus one `fmi2GetReal` of a single variable, through
//! `cradle`'s importer, on the Couch FMU (issue goal <= 50 ns per pair; rust-fmi measures about
//! 19 ns on a C FMU, FMPy about 3 us).
//!
//! Two references are measured in the same run so that ratios, not absolute times, are
//! reported: the couch model's own compute per step (the `couch` crate called directly:
//! limit + six ChaCha8 normal deviates), and the same pair on the C lag FMU of `tests/cfmu`
//! (a trivial model, so its time is the FFI and runtime floor of a C-written FMU).

use couch::{Couch, CouchSettings, Pose};
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use fmi_import::{Fmu, InstanceOptions};

#[path = "../it/import_support.rs"]
mod support;

fn step_and_get(c: &mut Criterion, label: &str, path: &std::path::Path, output: &str) {
    let fmu = Fmu::load(path).expect("load");
    let vr = fmu.real_vr(output, None).expect("output vr");
    let mut inst = fmu
        .instantiate("bench", InstanceOptions::default())
        .expect("instantiate");
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    let vrs = [vr];
    let mut out = [0.0];
    let mut t = 0.0;
    // A communication step that is a power of two keeps t exact over many steps.
    let h = 0.5;
    c.bench_function(label, |b| {
        b.iter(|| {
            inst.do_step(t, h).unwrap();
            t += h;
            inst.get_real_vr(&vrs, &mut out).unwrap();
            black_box(out[0])
        })
    });
}

fn benches(c: &mut Criterion) {
    step_and_get(
        c,
        "importer/couch_fmu/do_step+get_real",
        &support::built_fmu("Couch"),
        "achieved_rx",
    );

    let lag = support::lag_fmu();
    step_and_get(c, "importer/c_lag_fmu/do_step+get_real", &lag.fmu, "x");

    let mut couch = Couch::new(CouchSettings::default(), 1).unwrap();
    let cmd = Pose::zeros();
    c.bench_function("direct/couch_library/execute", |b| {
        b.iter(|| black_box(couch.execute(black_box(&cmd)).unwrap().achieved[0]))
    });
}

criterion_group!(importer, benches);
criterion_main!(importer);
