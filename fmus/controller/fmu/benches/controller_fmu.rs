//! Cost of one correction iteration through the `Model` impl: `do_step` with a registration
//! of body and skull (EKF update, linearisation of the anatomy + membrane nominal model at the
//! estimate, QP, safety layer), geometric and physical no-slip membranes (packaged tables).
//! The goal in the controller issue is 200 us per step. Also the nominal model's parts of a
//! step (configuration, equilibrium with and without d q_eq / d p^b, equilibrium point), and
//! the second and third iterations with the plant's response fed back (the second predicts
//! with d q_eq / d p^b after the first one's correction).
//! `CONTROLLER_BENCH_CLOCK=cpu` measures the benchmarking thread's CPU time instead of wall
//! time (on a machine shared with other jobs). `CONTROLLER_BENCH_BREAKDOWN=1` prints, before
//! criterion, the nominal-model calls of four library `Controller::step`s from the bench point
//! (plant response fed back) with the CPU time of each (least of 15 repetitions; the
//! configurations remembered from the first repetition, so a new body offset's placement and
//! ray cast, ~25 us, is missing from these figures). `CONTROLLER_BENCH_COMMANDS=1` prints the
//! FMU's commands after the first three iterations (to compare builds).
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
        set_measured(&mut v, &y, &f);
        let start = (m.clone(), v.clone());
        if std::env::var("CONTROLLER_BENCH_BREAKDOWN").is_ok() {
            breakdown(name, &p, &m, &u, &pb);
        }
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
        later_iterations(&mut g, name, &start, &p, &pb, q);
        nominal_parts(&mut g, name, &p, &m, &u, &pb);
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

/// The nominal-model calls of five library `Controller::step`s from the bench point (the
/// plant's response fed back), each with its CPU time: the least of 15 repetitions.
fn breakdown(
    name: &str,
    p: &patient::Patient,
    m: &ControllerFmu,
    u: &controller::Input,
    pb: &Pose,
) {
    let (p, u, pb) = (p, *u, *pb);
    let nominal = Nominal::new(p.clone());
    nominal.configuration(&Pose::zeros()).unwrap();
    let mut c = m.controller().unwrap().clone();
    // The true body offset: the bench point, or CONTROLLER_BENCH_BREAKDOWN_OFFSET
    // ("rx,ry,rz,tx,ty,tz" in deg and mm).
    let pb = match std::env::var("CONTROLLER_BENCH_BREAKDOWN_OFFSET") {
        Ok(text) => {
            let v: Vec<f64> = text.split(',').map(|x| x.trim().parse().unwrap()).collect();
            let (r, t) = (
                v[0..3].iter().map(|d| d.to_radians()),
                v[3..6].iter().map(|m| m * 1e-3),
            );
            Pose::from_iterator(r.chain(t))
        }
        Err(_) => pb,
    };
    let q = p
        .equilibrium(&Pose::zeros(), &pb, &controller::pistons_of(&u))
        .unwrap()
        .q;
    let y = p.output(&controller::state(&Pose::zeros(), &pb, &q), &u);
    let f = p
        .forces_at(&pb, &q, &controller::pistons_of(&u))
        .unwrap()
        .force;
    let obs = controller::Observation {
        poses: vec![
            y.fixed_rows::<6>(0).into_owned(),
            y.fixed_rows::<6>(6).into_owned(),
        ],
        valid: vec![true, true],
        forces: f,
        couch_pose: Pose::zeros(),
        kill: false,
    };
    let mut q_plant = q;
    let mut obs = obs;
    for k in 0..5 {
        // The least of 15 repetitions from the same state, per call.
        let mut best: Option<(f64, Vec<(String, f64)>)> = None;
        let mut out = None;
        for _ in 0..15 {
            let mut cc = c.clone();
            let t = Timed {
                inner: &nominal,
                log: Default::default(),
            };
            let t0 = ThreadCpu.start();
            let o = cc.step(&t, &obs).unwrap();
            let total = ThreadCpu.end(t0).as_secs_f64() * 1e6;
            let log = t.log.into_inner();
            best = Some(match best {
                None => (total, log),
                Some((bt, bl)) => (
                    bt.min(total),
                    bl.into_iter()
                        .zip(log)
                        .map(|(a, b)| (a.0, a.1.min(b.1)))
                        .collect(),
                ),
            });
            out = Some((cc, o));
        }
        let (total, log) = best.unwrap();
        let (cc, out) = out.unwrap();
        c = cc;
        let sum: f64 = log.iter().map(|e| e.1).sum();
        eprintln!(
            "{name} step {k}: {:?} total {total:.1} us, model calls {sum:.1} us",
            out.status
        );
        for (n, d) in log.iter() {
            eprintln!("    {d:8.1} us  {n}");
        }
        let u = out.command;
        q_plant = p
            .equilibrium_near(&Pose::zeros(), &pb, &controller::pistons_of(&u), &q_plant)
            .unwrap()
            .q;
        let y = p.output(&controller::state(&Pose::zeros(), &pb, &q_plant), &u);
        obs.poses = vec![
            y.fixed_rows::<6>(0).into_owned(),
            y.fixed_rows::<6>(6).into_owned(),
        ];
        obs.forces = p
            .forces_at(&pb, &q_plant, &controller::pistons_of(&u))
            .unwrap()
            .force;
    }
}

/// Later iterations: the plant (the nominal patient itself at the true body offset,
/// its equilibrium followed from the last one) answers each command, and the next
/// call starts from that state. The second iteration predicts (EKF, with
/// d q_eq / d p^b) after the first one's correction; the third holds (aligned) here.
fn later_iterations<M: Measurement>(
    g: &mut criterion::BenchmarkGroup<'_, M>,
    name: &str,
    start: &(ControllerFmu, ControllerVars),
    p: &patient::Patient,
    pb: &Pose,
    q: controller::Joints,
) {
    let pb = *pb;
    let (mut m, mut v) = start.clone();
    let mut q_plant = q;
    for k in 2..=3 {
        m.do_step(0.0, 1.0, &mut v).unwrap();
        let u = m.command().unwrap();
        if std::env::var("CONTROLLER_BENCH_COMMANDS").is_ok() {
            eprintln!(
                "{name}: command after iteration {}: {:?}",
                k - 1,
                u.as_slice()
            );
        }
        let pistons = controller::pistons_of(&u);
        q_plant = p
            .equilibrium_near(&Pose::zeros(), &pb, &pistons, &q_plant)
            .unwrap()
            .q;
        let y = p.output(&controller::state(&Pose::zeros(), &pb, &q_plant), &u);
        let f = p.forces_at(&pb, &q_plant, &pistons).unwrap().force;
        set_measured(&mut v, &y, &f);
        let later = (m.clone(), v.clone());
        let mut probe = later.clone();
        probe.0.do_step(0.0, 1.0, &mut probe.1).unwrap();
        if std::env::var("CONTROLLER_BENCH_COMMANDS").is_ok() {
            let u = probe.0.command().unwrap();
            eprintln!("{name}: command after iteration {k}: {:?}", u.as_slice());
        }
        let nth = if k == 2 { "second" } else { "third" };
        eprintln!("{name}: the {nth} iteration's status: {}", probe.1.status);
        g.bench_function(format!("do_step {name} ({nth} iteration)"), |b| {
            b.iter_batched(
                || later.clone(),
                |(mut m, mut v)| {
                    m.do_step(0.0, 1.0, &mut v).unwrap();
                    black_box(v.status)
                },
                criterion::BatchSize::SmallInput,
            )
        });
    }
}

/// The nominal model's parts of one step (Section 7-5-1 steps 2a-2c) at the same
/// point: the configuration of a new body offset (placement Eq. 6-20 + ray cast), the
/// equilibrium with all Jacobians (EKF prediction, d q_eq / d p^b included), with the
/// input Jacobians only (M_k, N_k), and the equilibrium point alone (step check).
fn nominal_parts<M: Measurement>(
    g: &mut criterion::BenchmarkGroup<'_, M>,
    name: &str,
    p: &patient::Patient,
    m: &ControllerFmu,
    u: &controller::Input,
    pb: &Pose,
) {
    let pb = *pb;
    let nominal = Nominal::new(p.clone());
    let mesh = FastMesh::new(&p.mesh);
    let pistons = controller::pistons_of(u);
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
                    .equilibrium_for_correction_near(&Pose::zeros(), black_box(&pb), &pistons, &q0)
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
}

/// The registration (body and skull ROIs) `y` and the forces `f` as the FMU's inputs.
fn set_measured(v: &mut ControllerVars, y: &nalgebra::DVector<f64>, f: &controller::Pistons) {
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
}

/// The nominal model with each call's thread CPU time logged (`CONTROLLER_BENCH_BREAKDOWN=1`):
/// which calls one `Controller::step` makes and what each costs.
struct Timed<'a> {
    inner: &'a Nominal,
    log: std::cell::RefCell<Vec<(String, f64)>>,
}

impl Timed<'_> {
    fn time<T>(&self, name: &str, f: impl FnOnce() -> T) -> T {
        let t = ThreadCpu.start();
        let r = f();
        let d = ThreadCpu.end(t).as_secs_f64() * 1e6;
        self.log.borrow_mut().push((name.to_string(), d));
        r
    }
}

fn bits(p: &[f64]) -> u64 {
    p.iter().fold(0u64, |h, v| h.rotate_left(7) ^ v.to_bits())
}

/// A call's label: its name and the low bits of its body offset, inputs and start.
fn tag(name: &str, b: &Pose, p: &controller::Pistons, s: &controller::Joints) -> String {
    format!(
        "{name} b{:x} u{:x} s{:x}",
        bits(b.as_slice()) & 0xffff,
        bits(p.as_slice()) & 0xffff,
        bits(s.as_slice()) & 0xffff
    )
}

impl NominalModel for Timed<'_> {
    fn rois(&self) -> &[controller::Roi] {
        self.inner.rois()
    }
    fn output(&self, x: &controller::State, u: &controller::Input) -> nalgebra::DVector<f64> {
        self.time("output", || self.inner.output(x, u))
    }
    fn output_jacobian(
        &self,
        x: &controller::State,
        u: &controller::Input,
    ) -> nalgebra::DMatrix<f64> {
        self.time("output_jacobian", || self.inner.output_jacobian(x, u))
    }
    fn kinematic_jacobians(&self, q: &controller::Joints) -> Vec<nalgebra::Matrix6x5<f64>> {
        self.time("kinematic_jacobians", || self.inner.kinematic_jacobians(q))
    }
    fn equilibrium(
        &self,
        c: &Pose,
        b: &Pose,
        p: &controller::Pistons,
    ) -> Result<controller::Equilibrium, controller::ModelError> {
        self.time(
            &format!("equilibrium b{:x}", bits(b.as_slice()) & 0xffff),
            || self.inner.equilibrium(c, b, p),
        )
    }
    fn equilibrium_near(
        &self,
        c: &Pose,
        b: &Pose,
        p: &controller::Pistons,
        s: &controller::Joints,
    ) -> Result<controller::Equilibrium, controller::ModelError> {
        self.time(&tag("equilibrium_near", b, p, s), || {
            self.inner.equilibrium_near(c, b, p, s)
        })
    }
    fn equilibrium_for_correction_near(
        &self,
        c: &Pose,
        b: &Pose,
        p: &controller::Pistons,
        s: &controller::Joints,
    ) -> Result<controller::Equilibrium, controller::ModelError> {
        self.time(&tag("equilibrium_for_correction_near", b, p, s), || {
            self.inner.equilibrium_for_correction_near(c, b, p, s)
        })
    }
    fn equilibrium_point_near(
        &self,
        c: &Pose,
        b: &Pose,
        p: &controller::Pistons,
        s: &controller::Joints,
    ) -> Result<controller::Joints, controller::ModelError> {
        self.time(&tag("equilibrium_point_near", b, p, s), || {
            self.inner.equilibrium_point_near(c, b, p, s)
        })
    }
    fn forces(
        &self,
        q: &controller::Joints,
        p: &controller::Pistons,
    ) -> Result<controller::Forces, controller::ModelError> {
        self.time("forces", || self.inner.forces(q, p))
    }
    fn forces_at(
        &self,
        b: &Pose,
        q: &controller::Joints,
        p: &controller::Pistons,
    ) -> Result<controller::Forces, controller::ModelError> {
        self.time(
            &format!("forces_at b{:x}", bits(b.as_slice()) & 0xffff),
            || self.inner.forces_at(b, q, p),
        )
    }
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
