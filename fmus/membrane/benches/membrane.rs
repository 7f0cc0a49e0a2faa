//! Benchmarks of the issue: one (u, x) evaluation from the tables (goal <= 1 us), the same at a
//! fixed input (`Actuator::at_input`, cold and warm-started), one direct physical solve, and
//! table generation (goal <= 10 s on the 2-core machine).

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion};
use membrane::{direct, physical, Actuator, ActuatorParams, Contact, MechanicsTables, TableSpec};

fn table_evaluation(c: &mut Criterion) {
    let tab = Arc::new(MechanicsTables::generate(Contact::NoSlip, &TableSpec::default()).unwrap());
    let act = Actuator::physical(ActuatorParams::side_optimal(), tab).unwrap();
    let delta = act.free_deflection(0.6).unwrap();
    let x = delta - 10e-3;
    c.bench_function("state(u, x) from no-slip tables", |b| {
        b.iter(|| act.state(black_box(0.6), black_box(x)).unwrap())
    });
    // At a fixed input (the equilibrium's case): free inflation solved once.
    let m = act.at_input(0.6).unwrap();
    c.bench_function("InflatedMembrane::state(x) from no-slip tables", |b| {
        b.iter(|| m.state(black_box(x)).unwrap())
    });
    // Warm start from the state 1 um away (a late equilibrium iteration).
    let near = m.state(x - 1e-6).unwrap();
    c.bench_function(
        "InflatedMembrane::state_near(x) from no-slip tables, 1 um away",
        |b| b.iter(|| m.state_near(black_box(x), &near).unwrap()),
    );
    let geo = Actuator::geometric(ActuatorParams::side_optimal()).unwrap();
    c.bench_function("state(u, x) geometric model", |b| {
        b.iter(|| geo.state(black_box(0.6), black_box(x)).unwrap())
    });
}

fn direct_solves(c: &mut Criterion) {
    let mut g = c.benchmark_group("direct");
    g.sample_size(10);
    g.bench_function("free inflation shooting solve (eta = 0.5)", |b| {
        b.iter(|| physical::free_inflation(black_box(0.5)).unwrap())
    });
    g.bench_function(
        "frictionless contact shooting solve (D = 0.3, a = 0.4)",
        |b| {
            b.iter(|| physical::frictionless(black_box(0.3), black_box(0.4), (1.09, 0.25)).unwrap())
        },
    );
    let prm = ActuatorParams::side_optimal();
    for contact in [Contact::NoSlip, Contact::Frictionless] {
        g.bench_function(
            format!("closed-system state {contact:?} (u 0.6, gap 10 mm)"),
            |b| {
                let delta = direct::free_eta(&prm, 0.6).unwrap().depth() * prm.radius;
                b.iter(|| direct::closed_state(&prm, contact, 0.6, delta - 10e-3, 0.01).unwrap())
            },
        );
    }
    g.finish();
}

fn table_generation(c: &mut Criterion) {
    let mut g = c.benchmark_group("tables");
    g.sample_size(10);
    for contact in [Contact::NoSlip, Contact::Frictionless] {
        g.bench_function(format!("generate {contact:?} (default grid)"), |b| {
            b.iter(|| MechanicsTables::generate(contact, &TableSpec::default()).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, table_evaluation, direct_solves, table_generation);
criterion_main!(benches);
