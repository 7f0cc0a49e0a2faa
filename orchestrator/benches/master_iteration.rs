//! One full correction iteration of the co-simulated system on one core (issue item 6: goal
//! <= 0.5 ms): couch step, the algebraic loop with rollback (anatomy + 8 membranes), X-ray
//! step, controller step, with every value moved along the `.ssd`'s connections.
//!
//! Systems: `scenarios/system.ssd` when all of its FMUs exist (`make fmus`), and always the
//! stand-in system of tests/master_support (real Couch and XRay, C stand-ins for Anatomy,
//! Membrane and Controller whose own work is a few hundred flops: that figure is the
//! master's own cost plus the FMI calls, i.e. the co-simulation overhead).

#[path = "../tests/master_support/mod.rs"]
mod master_support;

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};

use cradle::algorithm::{draw_body_offsets, iterate, start_fraction, LoopSettings, Plan, Scratch};
use cradle::execution::{Execution, SystemModel};

fn bench_system(c: &mut Criterion, label: &str, ssd: &Path) {
    let scenarios = cradle::scenario::load(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/thesis.csv"),
    )
    .unwrap();
    let s = &scenarios[0];
    let mut model = SystemModel::load(ssd, &[]).unwrap();
    let mut plan = Plan::new(&mut model, LoopSettings::default()).unwrap();
    plan.check_bindings(&model, s).unwrap();
    let mut ex = Execution::new(&model).unwrap();
    let mut scratch = Scratch::default();
    let seed = s.trial_seed(0);
    let offset = draw_body_offsets(seed, &s.body_offset_sd, 1)[0];
    start_fraction(&mut ex, &plan, &mut scratch, s, seed, 0, &offset).unwrap();
    let mut k = 0u64;
    let mut tries = 0u64;
    c.bench_function(&format!("{label}: one correction iteration"), |b| {
        b.iter(|| {
            // Iterations follow each other as in a long trial (time k keeps counting).
            tries += u64::from(iterate(&mut ex, &plan, &mut scratch, k).unwrap());
            k += 1;
        })
    });
    println!(
        "{label}: mean loop tries per iteration {:.2}",
        tries as f64 / k.max(1) as f64
    );
    scratch.release(&mut ex, &plan);
}

fn iteration(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let standin = master_support::standin_system(dir.path());
    bench_system(c, "stand-in system", &standin);
    let real = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/system.ssd");
    match SystemModel::load(&real, &[]) {
        Ok(_) => bench_system(c, "scenarios/system.ssd", &real),
        Err(e) => eprintln!("scenarios/system.ssd not benchmarked: {e}"),
    }
}

criterion_group!(benches, iteration);
criterion_main!(benches);
