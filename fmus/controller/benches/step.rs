//! One controller step on the synthetic two-ROI model (Section 7-5-2): EKF predict + update,
//! linearisation from the model's Jacobians (M_k, N_k), the force-correction QP and the safety
//! layer. Goal: <= 200 us. Also the pieces on their own.
//! `CONTROLLER_BENCH_CLOCK=cpu` measures the benchmarking thread's CPU time instead of wall
//! time (on a machine shared with other jobs).

use controller::synthetic::LinearModel;
use controller::{
    force_correction, force_sensitivity, input, Controller, Linearisation, NominalModel,
    Observation, Options, Pistons, Pose, Settings, StateEstimator, TrackingProblem,
};
use criterion::measurement::Measurement;
use criterion::{black_box, Criterion};

#[path = "support/thread_cpu.rs"]
mod thread_cpu;
use thread_cpu::ThreadCpu;

fn setup(options: Options) -> (LinearModel, Controller, Observation) {
    let model = LinearModel::two_roi(7);
    let mut s = Settings::thesis(2);
    s.options = options;
    let u0 = input(&Pose::zeros(), &model.u_ref);
    let c = Controller::new(&model, s, model.reference(), u0).unwrap();
    let pb = Pose::new(0.0, 0.0, 0.01, 2e-3, -2e-3, 0.0);
    let eq = model
        .equilibrium(&Pose::zeros(), &pb, &model.u_ref)
        .unwrap();
    let x = controller::state(&Pose::zeros(), &pb, &eq.q);
    let y = model.output(&x, &u0);
    let obs = Observation {
        poses: (0..2)
            .map(|i| y.fixed_rows::<6>(6 * i).into_owned())
            .collect(),
        valid: vec![true, true],
        forces: model.forces(&eq.q, &model.u_ref).unwrap().force,
        couch_pose: Pose::zeros(),
        kill: false,
    };
    (model, c, obs)
}

fn bench<M: Measurement + 'static>(cr: &mut Criterion<M>) {
    for (name, options) in [
        (
            "step/fc+observer",
            Options {
                force_correction: true,
                observer: true,
            },
        ),
        (
            "step/bounded+observer",
            Options {
                force_correction: false,
                observer: true,
            },
        ),
        (
            "step/fc, no observer",
            Options {
                force_correction: true,
                observer: false,
            },
        ),
    ] {
        let (model, c, obs) = setup(options);
        cr.bench_function(name, |b| {
            b.iter(|| {
                let mut c = c.clone();
                black_box(c.step(&model, black_box(&obs)).unwrap())
            })
        });
    }

    let (model, c, obs) = setup(Options::default());
    let u = *c.input();
    let x = c.estimate().unwrap().x;
    cr.bench_function("linearisation M_k, N_k", |b| {
        b.iter(|| {
            let lin = Linearisation::at(&model, black_box(&x), &u).unwrap();
            let eq = model
                .equilibrium(&Pose::zeros(), &Pose::zeros(), &model.u_ref)
                .unwrap();
            let f = model.forces(&eq.q, &model.u_ref).unwrap();
            black_box((
                lin.steady_state_gain_structured(),
                force_sensitivity(&eq, &f),
            ))
        })
    });
    cr.bench_function("normal form via SVD of [B AB]", |b| {
        let lin = Linearisation::at(&model, &x, &u).unwrap();
        b.iter(|| black_box(lin.steady_state_gain(1e-9)))
    });
    let lin = Linearisation::at(&model, &x, &u).unwrap();
    let eq = model
        .equilibrium(&Pose::zeros(), &Pose::zeros(), &model.u_ref)
        .unwrap();
    let f = model.forces(&eq.q, &model.u_ref).unwrap();
    let s = Settings::thesis(2);
    let (lo, hi) = s.limits.step_box(&u);
    let y = model.output(&x, &u);
    let pb = TrackingProblem {
        gain: lin.steady_state_gain_structured(),
        weights: s.tracking_weights(),
        error: model.reference() - y + nalgebra::DVector::from_element(12, 1e-3),
        force: obs.forces,
        sensitivity: force_sensitivity(&eq, &f),
        lo,
        hi,
        f_min: s.f_min,
        f_max: s.f_max,
        lambda: s.lambda,
        sigma: s.sigma,
    };
    let qp = force_correction(&pb);
    eprintln!(
        "force-correction QP: {:?} in {} interior-point iterations",
        qp.outcome, qp.iterations
    );
    cr.bench_function(
        "force-correction QP (dense interior point, Clarabel fallback)",
        |b| b.iter(|| black_box(force_correction(black_box(&pb)))),
    );
    let est = StateEstimator::new(x, s.p0, s.q, s.r_xray);
    cr.bench_function("EKF predict + update", |b| {
        b.iter(|| {
            let mut e = est.clone();
            e.predict(&model, &u).unwrap();
            black_box(e.update(&model, &u, &obs.poses, &obs.valid).unwrap())
        })
    });
    let _ = Pistons::zeros();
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
