//! Cost of one correction iteration through the `Model` impl: `do_step` with a registration
//! of body and skull (EKF update, linearisation of the anatomy + membrane nominal model at the
//! estimate, QP, safety layer), geometric and physical no-slip membranes (packaged tables).
//! The goal in the controller issue is 200 us per step. Also the nominal model's parts of a
//! step (configuration, equilibrium with and without d q_eq / d p^b, equilibrium point).
//! `CONTROLLER_BENCH_CLOCK=cpu` measures the benchmarking thread's CPU time instead of wall
//! time (on a machine shared with other jobs).
use std::hint::black_box;

use controller::{NominalModel, Pose};
use controller_fmu::{ControllerFmu, ControllerVars};

use criterion::measurement::Measurement;
use criterion::Criterion;
use fmu_runtime::Model;
use patient::nominal::{FastMesh, Nominal};

#[path = "../../benches/support/thread_cpu.rs"]
mod thread_cpu;
use thread_cpu::ThreadCpu;

fn bench<M: Measurement>(c: &mut Criterion<M>) {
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
        // The nominal model's parts of one step (Section 7-5-1 steps 2a-2c) at the same
        // point: the configuration of a new body offset (placement Eq. 6-20 + ray cast), the
        // equilibrium with all Jacobians (EKF prediction, d q_eq / d p^b included), with the
        // input Jacobians only (M_k, N_k), and the equilibrium point alone (step check).
        let nominal = Nominal::new(p.clone());
        let mesh = FastMesh::new(&p.mesh);
        let pistons = controller::pistons_of(&u);
        // From the controller's initial estimate of q (as in its first iteration).
        let q0 = controller::joints_of(&m.controller().unwrap().estimate().unwrap().x);
        g.bench_function(
            format!("nominal {name}: configuration (placement + ray cast)"),
            |b| b.iter(|| black_box(p.configure_fast(&mesh, black_box(&pb)).unwrap())),
        );
        g.bench_function(
            format!("nominal {name}: equilibrium + d/du + d/dp^b"),
            |b| {
                b.iter(|| {
                    black_box(
                        nominal
                            .equilibrium_near(&Pose::zeros(), black_box(&pb), &pistons, &q0)
                            .unwrap(),
                    )
                })
            },
        );
        g.bench_function(format!("nominal {name}: equilibrium + d/du"), |b| {
            b.iter(|| {
                black_box(
                    nominal
                        .equilibrium_for_correction_near(
                            &Pose::zeros(),
                            black_box(&pb),
                            &pistons,
                            &q0,
                        )
                        .unwrap(),
                )
            })
        });
        g.bench_function(format!("nominal {name}: equilibrium point"), |b| {
            b.iter(|| {
                black_box(
                    nominal
                        .equilibrium_point_near(&Pose::zeros(), black_box(&pb), &pistons, &q0)
                        .unwrap(),
                )
            })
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

/// Wall time (criterion's default), or with `CONTROLLER_BENCH_CLOCK=cpu` the thread's CPU time.
fn main() {
    if std::env::var("CONTROLLER_BENCH_CLOCK").as_deref() == Ok("cpu") {
        let mut c = Criterion::default()
            .with_measurement(ThreadCpu)
            .configure_from_args();
        bench(&mut c);
        c.final_summary();
    } else {
        let mut c = Criterion::default().configure_from_args();
        bench(&mut c);
        c.final_summary();
    }
}
