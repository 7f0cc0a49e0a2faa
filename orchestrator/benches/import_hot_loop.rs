//! The importer's hot path on the C test FMU (tests/cfmu): one communication step as a master
//! does it (set input by value reference, doStep, get output), and typed by-name access for
//! comparison.

#[path = "../../tests/it/import_support.rs"]
mod support;

use criterion::{black_box, criterion_group, criterion_main, Criterion};

use fmi_import::{Fmu, InstanceOptions};

fn hot_loop(c: &mut Criterion) {
    let lag = support::lag_fmu();
    let fmu = Fmu::load(&lag.fmu).unwrap();
    let mut inst = fmu
        .instantiate("bench", InstanceOptions::default())
        .unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    let u = fmu.real_vr("u", Some("m")).unwrap();
    let x = fmu.real_vr("x", Some("m")).unwrap();
    let mut t = 0.0;
    let mut out = [0.0];
    c.bench_function("set_real_vr + do_step + get_real_vr", |b| {
        b.iter(|| {
            inst.set_real_vr(&[u], &[black_box(1.0)]).unwrap();
            inst.do_step(t, 1e-3).unwrap();
            t += 1e-3;
            inst.get_real_vr(&[x], &mut out).unwrap();
            black_box(out[0])
        })
    });
    c.bench_function("get_real by name", |b| {
        b.iter(|| black_box(inst.get_real("x").unwrap()))
    });
}

criterion_group!(benches, hot_loop);
criterion_main!(benches);
