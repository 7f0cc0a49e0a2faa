//! Speed of the two inner loops: forward kinematics plus the skull Jacobian (goal <= 1 us), and
//! one equilibrium solve with the linear test law (goal <= 20 us); and of what an FMU
//! initialization makes once per mesh: the mesh, its ray-cast hierarchy, and the eight
//! contacts by brute force and through the hierarchy.

use anatomy::actuator::thesis_layout;
use anatomy::actuator::{nominal_geometry, LinearSpring};
use anatomy::equilibrium::{Problem, Settings};
use anatomy::mesh::{contacts, FastMesh, HeadNeckMesh};
use anatomy::Pose;
use anatomy::{Coordinates, HeadNeck, Roi};
use criterion::{black_box, criterion_group, criterion_main, Criterion};

fn kinematics(c: &mut Criterion) {
    let m = HeadNeck::thesis();
    let q = Coordinates::new(0.003, -0.002, 0.05, -0.04, 0.1);
    c.bench_function("forward kinematics + skull Jacobian", |b| {
        b.iter(|| {
            let s = m.forward(black_box(&q));
            m.roi_jacobian(&s, Roi::Skull)
        })
    });
}

fn equilibrium(c: &mut Criterion) {
    let m = HeadNeck::thesis();
    let geom = nominal_geometry();
    let mut law = LinearSpring::nominal();
    law.input[2] += 0.01;
    law.input[7] -= 0.005;
    let p = Problem::supine(&m, &geom, &law);
    let settings = Settings::default();
    c.bench_function("equilibrium solve (linear test law, from q = 0)", |b| {
        b.iter(|| {
            p.solve(black_box(&Coordinates::zeros()), &settings)
                .unwrap()
        })
    });
}

fn mesh(c: &mut Criterion) {
    let m = HeadNeck::thesis();
    let layout = thesis_layout();
    let (pb, q) = (Pose::zeros(), Coordinates::zeros());
    c.bench_function("mesh: HeadNeckMesh::thesis", |b| {
        b.iter(HeadNeckMesh::thesis)
    });
    let mesh = HeadNeckMesh::thesis();
    c.bench_function("mesh: FastMesh::new (head and neck BVH)", |b| {
        b.iter(|| FastMesh::new(black_box(&mesh)))
    });
    let fast = FastMesh::new(&mesh);
    c.bench_function("mesh: eight contacts, brute force", |b| {
        b.iter(|| contacts(&m, &mesh, &layout, black_box(&pb), &q).unwrap())
    });
    c.bench_function("mesh: eight contacts, BVH", |b| {
        b.iter(|| {
            fast.contacts(&m, &mesh, &layout, black_box(&pb), &q)
                .unwrap()
        })
    });
}

criterion_group!(benches, kinematics, equilibrium, mesh);
criterion_main!(benches);
