//! Cost of the calls the master makes per anatomy-membrane iteration: set `compression`, read
//! the outputs (`update_outputs`), and one `do_step`, on the packaged (default-grid) tables.
//!
//! The FMU keeps its last evaluation (same u, x and air charge are not evaluated twice), so
//! the first two benches of each model, which repeat the same input, measure that reuse;
//! the "new x" benches alternate between two compressions so that every call evaluates.
use criterion::{criterion_group, criterion_main, Criterion};
use fmu_runtime::Model;
use membrane_fmu::{MembraneFmu, MembraneVars};

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    MembraneFmu::write_resources(dir.path()).unwrap();
    let mut g = c.benchmark_group("membrane-fmu");
    for (model, name) in [(0, "geometric"), (1, "no-slip"), (2, "frictionless")] {
        for gap_estimate in [true, false] {
            let mut v = MembraneVars {
                model,
                piston: 0.7,
                gap_estimate,
                ..Default::default()
            };
            let mut m = MembraneFmu::new(&v, Some(dir.path())).unwrap();
            m.exit_initialization(&mut v).unwrap();
            let x = v.free_deflection - 10e-3;
            let xs = [x, x + 1e-6];
            let mut k = 0;
            if gap_estimate {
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
            let off = if gap_estimate {
                ""
            } else {
                ", gap_estimate off"
            };
            g.bench_function(format!("update_outputs {name}, new x{off}"), |b| {
                b.iter(|| {
                    k += 1;
                    v.compression = xs[k % 2];
                    m.update_outputs(&mut v).unwrap();
                    v.force
                })
            });
            g.bench_function(format!("do_step {name}, new x{off}"), |b| {
                b.iter(|| {
                    k += 1;
                    v.compression = xs[k % 2];
                    m.do_step(0.0, 1.0, &mut v).unwrap()
                })
            });
        }
    }
    // The master's case: eight instances alive at once (six side, two back), each
    // instantiated and initialized; every instance reads its own tables.
    g.bench_function("8 instances new + exit_initialization no-slip", |b| {
        b.iter(|| {
            let ms: Vec<_> = (0..8)
                .map(|i| {
                    let mut v = MembraneVars {
                        set: if i < 6 { 1 } else { 2 },
                        ..Default::default()
                    };
                    let mut m = MembraneFmu::new(&v, Some(dir.path())).unwrap();
                    m.exit_initialization(&mut v).unwrap();
                    (m, v.pressure)
                })
                .collect();
            ms.len()
        })
    });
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
