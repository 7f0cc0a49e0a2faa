//! Correction iterations of the co-simulated system on one core (issue item 6: goal <= 0.5 ms
//! per iteration): couch step, the algebraic loop with rollback (anatomy + 8 membranes), X-ray
//! step, controller step, with every value moved along the `.ssd`'s connections. Measured as
//! (trial of 5 iterations - initialisation) / 5, since a trial is what can be repeated.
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
    // The first trial of the scenario that runs its five iterations (the real FMUs refuse
    // some body offsets, see docs/validation.md).
    let mut chosen = None;
    for trial in 0..100u64 {
        let seed = s.trial_seed(trial);
        let offset = draw_body_offsets(seed, &s.body_offset_sd, 1)[0];
        let ok = start_fraction(&mut ex, &plan, &mut scratch, s, seed, 0, &offset).is_ok()
            && (0..5u64).all(|k| iterate(&mut ex, &plan, &mut scratch, k).is_ok());
        if ok {
            chosen = Some((seed, offset));
            break;
        }
        for comp in 0..model.components.len() {
            let _ = ex.instance(comp).reset();
        }
    }
    let (seed, offset) = chosen.expect("a trial that runs");
    let mut tries = 0u64;
    let mut n = 0u64;
    c.bench_function(&format!("{label}: initialisation of a trial"), |b| {
        b.iter(|| start_fraction(&mut ex, &plan, &mut scratch, s, seed, 0, &offset).unwrap())
    });
    c.bench_function(
        &format!("{label}: trial of 5 correction iterations (with initialisation)"),
        |b| {
            b.iter(|| {
                start_fraction(&mut ex, &plan, &mut scratch, s, seed, 0, &offset).unwrap();
                for k in 0..5u64 {
                    tries += u64::from(iterate(&mut ex, &plan, &mut scratch, k).unwrap());
                    n += 1;
                }
            })
        },
    );
    println!(
        "{label}: mean loop tries per iteration {:.2}",
        tries as f64 / n.max(1) as f64
    );
    scratch.release(&mut ex, &plan);
}

fn iteration(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let standin = master_support::standin_system(dir.path());
    bench_system(c, "stand-in system", &standin);
    // $CRADLE_MASTER_SYSTEM names another .ssd (e.g. one whose sources point at a private build).
    let real = std::env::var_os("CRADLE_MASTER_SYSTEM")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/system.ssd"));
    match SystemModel::load(&real, &[]) {
        Ok(_) => bench_system(c, "real FMUs", &real),
        Err(e) => eprintln!("scenarios/system.ssd not benchmarked: {e}"),
    }
}

criterion_group!(benches, iteration);
criterion_main!(benches);
