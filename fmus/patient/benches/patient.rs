//! One monolithic equilibrium solve (anatomy + eight membranes linked directly), physical
//! no-slip membranes from tables and the geometric model; goal <= 20 us with tables (issue
//! #4). Also the same solve started at a nearby equilibrium (the repeated solves of the
//! controller and the master) and the solve with its Jacobians (the controller's nominal
//! model).

use std::sync::Arc;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use membrane::{Contact, MechanicsTables, TableSpec};
use nalgebra::Vector3;
use patient::{MembraneModel, Membranes, Parameters, Patient};

fn bench(c: &mut Criterion) {
    let tables =
        Arc::new(MechanicsTables::generate(Contact::NoSlip, &TableSpec::default()).unwrap());
    for (name, model) in [
        ("physical no-slip (tables)", MembraneModel::Physical(tables)),
        ("geometric", MembraneModel::Geometric),
    ] {
        let p = Patient::new(Membranes::table_5_7(&model).unwrap(), Parameters::default()).unwrap();
        let r = p.reference().unwrap();
        // Inputs off the reference: the solve moves the head (5-7 Newton/LM steps).
        let mut u = r.input;
        for (i, d) in [0.01, -0.02, 0.015, -0.01, 0.02, -0.005, 0.01, -0.01]
            .iter()
            .enumerate()
        {
            u[i] += d;
        }
        let zero = Vector3::zeros();
        // The equilibrium at inputs 2e-3 off `u` (about 0.1 mm of free deflection): the start
        // of a warm-started solve, as the controller's and the master's repeated solves are.
        let nearby = {
            let mut v = u;
            for (i, x) in v.iter_mut().enumerate() {
                *x += if i % 2 == 0 { 2e-3 } else { -2e-3 };
            }
            p.solve(&r.configuration, &Default::default(), &v, &zero)
                .unwrap()
                .equilibrium
                .q
        };
        c.bench_function(&format!("equilibrium solve, {name}"), |b| {
            b.iter(|| {
                p.solve(&r.configuration, &Default::default(), black_box(&u), &zero)
                    .unwrap()
            })
        });
        c.bench_function(
            &format!("equilibrium solve from a nearby equilibrium, {name}"),
            |b| {
                b.iter(|| {
                    p.solve_from(
                        &r.configuration,
                        &Default::default(),
                        black_box(&u),
                        &zero,
                        &nearby,
                    )
                    .unwrap()
                })
            },
        );
        c.bench_function(
            &format!("equilibrium + Jacobians (NominalModel), {name}"),
            |b| {
                b.iter(|| {
                    p.equilibrium_with_jacobians(
                        &r.configuration,
                        &Default::default(),
                        black_box(&u),
                    )
                    .unwrap()
                })
            },
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
