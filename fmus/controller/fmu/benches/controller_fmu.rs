//! Cost of one correction iteration through the `Model` impl: `do_step` with a registration
//! of body and skull (EKF update, linearisation of the anatomy + membrane nominal model at the
//! estimate, QP, safety layer), geometric and physical no-slip membranes (packaged tables).
//! The goal in the controller issue is 200 us per step.
use std::hint::black_box;

use controller::{NominalModel, Pose};
use controller_fmu::{ControllerFmu, ControllerVars};
use criterion::{criterion_group, criterion_main, Criterion};
use fmu_runtime::Model;

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    ControllerFmu::write_resources(dir.path()).unwrap();
    let mut g = c.benchmark_group("controller-fmu");
    g.sample_size(10);
    for (model, name) in [(0, "geometric"), (1, "no-slip")] {
        let mut v = ControllerVars {
            membrane_model: model,
            ..Default::default()
        };
        let mut m = ControllerFmu::new(&v, Some(dir.path())).unwrap();
        m.exit_initialization(&mut v).unwrap();
        // A registration 0.5 deg / 1 mm off the reference: measured = reference output plus
        // a body offset, forces at the reference (the misalignment keeps the controller
        // correcting on every call, so every call linearises and solves the QP).
        let p = m.nominal_model().unwrap().clone();
        let u = m.command().unwrap();
        let pb = Pose::new(0.0, 0.0, 0.5f64.to_radians(), 1e-3, -1e-3, 0.0);
        let q = p
            .equilibrium(&Pose::zeros(), &pb, &controller::pistons_of(&u))
            .unwrap()
            .q;
        let y = p.output(&controller::state(&Pose::zeros(), &pb, &q), &u);
        let f = p.forces(&q, &controller::pistons_of(&u)).unwrap().force;
        v.valid_body = true;
        v.valid_skull = true;
        let set = |v: &mut ControllerVars| {
            (v.measured_body_rx, v.measured_body_ry, v.measured_body_rz) = (y[0], y[1], y[2]);
            (v.measured_body_tx, v.measured_body_ty, v.measured_body_tz) = (y[3], y[4], y[5]);
            (
                v.measured_skull_rx,
                v.measured_skull_ry,
                v.measured_skull_rz,
            ) = (y[6], y[7], y[8]);
            (
                v.measured_skull_tx,
                v.measured_skull_ty,
                v.measured_skull_tz,
            ) = (y[9], y[10], y[11]);
            (v.force_1, v.force_2, v.force_3, v.force_4) = (f[0], f[1], f[2], f[3]);
            (v.force_5, v.force_6, v.force_7, v.force_8) = (f[4], f[5], f[6], f[7]);
        };
        set(&mut v);
        let start = (m.clone(), v.clone());
        g.bench_function(format!("do_step {name} (first iteration)"), |b| {
            b.iter_batched(
                || start.clone(),
                |(mut m, mut v)| {
                    m.do_step(0.0, 1.0, &mut v).unwrap();
                    black_box(v.status)
                },
                criterion::BatchSize::SmallInput,
            )
        });
        g.bench_function(format!("exit_initialization {name}"), |b| {
            b.iter(|| {
                let mut v = ControllerVars {
                    membrane_model: model,
                    ..Default::default()
                };
                let mut m = ControllerFmu::new(&v, Some(dir.path())).unwrap();
                m.exit_initialization(&mut v).unwrap();
                black_box(v.piston_1)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
