//! One monolithic equilibrium solve (anatomy + eight membranes linked directly), physical
//! no-slip membranes from tables and the geometric model; goal <= 20 us with tables.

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
        c.bench_function(&format!("equilibrium solve, {name}"), |b| {
            b.iter(|| {
                p.solve(&r.configuration, &Default::default(), black_box(&u), &zero)
                    .unwrap()
            })
        });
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
