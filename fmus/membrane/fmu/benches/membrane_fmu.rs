//! Cost of the calls the master makes per anatomy-membrane iteration: set `compression`, read
//! the outputs (`update_outputs`), and one `do_step`, on the packaged (default-grid) tables.
use criterion::{criterion_group, criterion_main, Criterion};
use fmu_runtime::Model;
use membrane_fmu::{MembraneFmu, MembraneVars};

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    MembraneFmu::write_resources(dir.path()).unwrap();
    let mut g = c.benchmark_group("membrane-fmu");
    for (model, name) in [(0, "geometric"), (1, "no-slip"), (2, "frictionless")] {
        let mut v = MembraneVars {
            model,
            piston: 0.7,
            ..Default::default()
        };
        let mut m = MembraneFmu::new(&v, Some(dir.path())).unwrap();
        m.exit_initialization(&mut v).unwrap();
        let x = v.free_deflection - 10e-3;
        g.bench_function(format!("update_outputs {name}"), |b| {
            b.iter(|| {
                v.compression = x;
                m.update_outputs(&mut v).unwrap();
                v.force
            })
        });
        g.bench_function(format!("do_step {name}"), |b| {
            b.iter(|| m.do_step(0.0, 1.0, &mut v).unwrap())
        });
    }
    g.bench_function("exit_initialization no-slip (reads the table file)", |b| {
        b.iter(|| {
            let mut v = MembraneVars::default();
            let mut m = MembraneFmu::new(&v, Some(dir.path())).unwrap();
            m.exit_initialization(&mut v).unwrap();
            v.pressure
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
