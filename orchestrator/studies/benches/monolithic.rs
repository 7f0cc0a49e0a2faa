//! One correction iteration of the co-simulated system against the same models linked
//! directly in one process (issue 6: co-simulated <= 1.3x monolithic), same trial, one core.
//!
//! Co-simulated: `scenarios/system.ssd` with the FMUs of `$CRADLE_FMU_DIR` (default
//! `target/fmus`), driven by `master::algorithm::{start_fraction, iterate}`. Monolithic:
//! `studies::monolithic::System` on the membrane tables of the same packed FMUs. The trial is
//! the first of `two_roi_fc_ob` (scenarios/thesis.csv) that runs its five iterations both ways.
//! A trial is what can be repeated, so an iteration is measured as
//! (trial of 5 iterations - initialisation) / 5 for both; the monolithic iteration is also
//! measured directly, from a cloned state. After criterion, one plain timing of both (median
//! of repeated trials) prints the per-iteration times and their ratio.

use std::path::{Path, PathBuf};
use std::time::Instant;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};

use master::algorithm::{
    draw_body_offsets, iterate, solve_loop, start_fraction, LoopSettings, LoopStop, Plan, Scratch,
    STEP,
};
use master::execution::{Execution, SystemModel};
use master::scenario::Scenario;
use studies::monolithic::{Models, System};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn system(dir: &Path) -> Result<(SystemModel, Plan), String> {
    let file = |c: &str| match c {
        "couch" => "Couch.fmu",
        "xray" => "XRay.fmu",
        "anatomy" => "Anatomy.fmu",
        "controller" => "Controller.fmu",
        _ => "Membrane.fmu",
    };
    let sources: Vec<(String, PathBuf)> = ["couch", "xray", "anatomy", "controller"]
        .map(String::from)
        .into_iter()
        .chain((1..=8).map(|i| format!("membrane_{i}")))
        .map(|n| {
            let p = dir.join(file(&n));
            (n, p)
        })
        .collect();
    let mut model = SystemModel::load(&root().join("scenarios/system.ssd"), &sources)
        .map_err(|e| e.to_string())?;
    let plan = Plan::new(&mut model, LoopSettings::default()).map_err(|e| e.to_string())?;
    Ok((model, plan))
}

const ITERATIONS: u64 = 5;
/// Trials of each plain timing.
const REPS: u32 = 15;

/// The plain timings (s) of the repeated trials.
#[derive(Default)]
struct Timings {
    co_init: Vec<f64>,
    co_trial: Vec<f64>,
    co_direct: Vec<f64>,
    old_trial: Vec<f64>,
    old_direct: Vec<f64>,
    mo_init: Vec<f64>,
    mo_trial: Vec<f64>,
    mo_direct: Vec<f64>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn bench(c: &mut Criterion) {
    let dir = std::env::var_os("CRADLE_FMU_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("target/fmus"));
    let (model, mut plan) = match system(&dir) {
        Ok(x) => x,
        Err(e) => panic!(
            "monolithic: the co-simulated system does not load: {e} (make fmus, or set CRADLE_FMU_DIR)"
        ),
    };
    let models = Models::from_fmus(&dir.join("Membrane.fmu"), &dir.join("Controller.fmu"))
        .expect("membrane tables in the packed FMUs");
    let scenarios = master::scenario::load(root().join("scenarios/thesis.csv")).unwrap();
    let s = scenarios
        .iter()
        .find(|s| s.name == "two_roi_fc_ob")
        .expect("thesis row");
    plan.check_bindings(&model, s).unwrap();
    let mut ex = Execution::new(&model).unwrap();
    let mut scratch = Scratch::default();
    let mut mono = System::new(&models);
    let mut chosen = None;
    for trial in 0..100u64 {
        let seed = s.trial_seed(trial);
        let offset = draw_body_offsets(seed, &s.body_offset_sd, 1)[0];
        let co = start_fraction(&mut ex, &plan, &mut scratch, s, seed, 0, &offset).is_ok()
            && (0..ITERATIONS).all(|k| iterate(&mut ex, &plan, &mut scratch, k).is_ok());
        let mo = mono.start_fraction(s, seed, 0, &offset).is_ok()
            && (0..ITERATIONS).all(|k| mono.iterate(k).is_ok());
        if co && mo {
            chosen = Some((trial, seed, offset));
            break;
        }
    }
    let (trial, seed, offset) = chosen.expect("a trial that runs both ways");
    println!("trial {trial} of {} (seed {seed})", s.name);

    let trial = (seed, &offset);
    criterion_iterations(c, &mut ex, &plan, &mut scratch, &mut mono, s, trial);
    plain_timings(&mut ex, &plan, &mut scratch, &mut mono, s, trial);
    time_per_part(&mut ex, &plan, &mut scratch, &mut mono, s, trial);
    scratch.release(&mut ex, &plan);
}

/// Criterion's figures: an initialisation and a trial of both, and the monolithic iteration
/// from a cloned state.
fn criterion_iterations(
    c: &mut Criterion,
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    mono: &mut System<'_>,
    s: &Scenario,
    (seed, offset): (u64, &[f64; 6]),
) {
    let mut group = c.benchmark_group("one correction iteration");
    group.sample_size(10);
    group.bench_function("co-simulated: initialisation of a trial", |b| {
        b.iter(|| start_fraction(ex, plan, scratch, s, seed, 0, offset).unwrap())
    });
    group.bench_function(
        "co-simulated: trial of 5 iterations (with initialisation)",
        |b| {
            b.iter(|| {
                start_fraction(ex, plan, scratch, s, seed, 0, offset).unwrap();
                for k in 0..ITERATIONS {
                    iterate(ex, plan, scratch, k).unwrap();
                }
            })
        },
    );
    group.bench_function("monolithic: initialisation of a trial", |b| {
        b.iter(|| mono.start_fraction(s, seed, 0, offset).unwrap())
    });
    group.bench_function(
        "monolithic: trial of 5 iterations (with initialisation)",
        |b| {
            b.iter(|| {
                mono.start_fraction(s, seed, 0, offset).unwrap();
                for k in 0..ITERATIONS {
                    mono.iterate(k).unwrap();
                }
            })
        },
    );
    mono.start_fraction(s, seed, 0, offset).unwrap();
    mono.iterate(0).unwrap();
    let after_first = mono.clone();
    group.bench_function("monolithic: iteration 1 from a cloned state", |b| {
        b.iter_batched(
            || after_first.clone(),
            |mut m| m.iterate(1).unwrap(),
            BatchSize::LargeInput,
        )
    });
    group.finish();
}

/// The plain timings of both, and their ratio.
fn plain_timings(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    mono: &mut System<'_>,
    s: &Scenario,
    (seed, offset): (u64, &[f64; 6]),
) {
    // One plain timing of both, interleaved so that both see the same machine load; the
    // co-simulation also with the loop's old stop rule (LoopStop::Measured: one confirming
    // try more per step), for the before/after of the stop rule in one run. Two figures:
    // (trial - initialisation) / 5, each timed separately as criterion does above, and the
    // iterations of a trial timed directly (the sum of its `iterate` calls), which does not
    // depend on an initialisation costing the same alone as before a trial.
    let reps = REPS;
    let mut t = Timings::default();
    let mut old_plan = plan.clone();
    old_plan.loop_stop = LoopStop::Measured;
    for _ in 0..reps {
        let t0 = Instant::now();
        start_fraction(ex, plan, scratch, s, seed, 0, offset).unwrap();
        t.co_init.push(t0.elapsed().as_secs_f64());
        for (p, trial, direct) in [
            (plan, &mut t.co_trial, &mut t.co_direct),
            (&old_plan, &mut t.old_trial, &mut t.old_direct),
        ] {
            let t0 = Instant::now();
            start_fraction(ex, p, scratch, s, seed, 0, offset).unwrap();
            let mut sum = 0.0;
            for k in 0..ITERATIONS {
                let t1 = Instant::now();
                iterate(ex, p, scratch, k).unwrap();
                sum += t1.elapsed().as_secs_f64();
            }
            trial.push(t0.elapsed().as_secs_f64());
            direct.push(sum);
        }
        let t0 = Instant::now();
        mono.start_fraction(s, seed, 0, offset).unwrap();
        t.mo_init.push(t0.elapsed().as_secs_f64());
        let t0 = Instant::now();
        mono.start_fraction(s, seed, 0, offset).unwrap();
        let mut sum = 0.0;
        for k in 0..ITERATIONS {
            let t1 = Instant::now();
            mono.iterate(k).unwrap();
            sum += t1.elapsed().as_secs_f64();
        }
        t.mo_trial.push(t0.elapsed().as_secs_f64());
        t.mo_direct.push(sum);
    }
    let n = ITERATIONS as f64;
    let co_init = median(t.co_init);
    let co = (median(t.co_trial) - co_init) / n;
    let old = (median(t.old_trial) - co_init) / n;
    let mo = (median(t.mo_trial) - median(t.mo_init)) / n;
    println!(
        "per correction iteration (median of {reps} trials, (trial - initialisation) / 5): \
         co-simulated {:.3} ms, monolithic {:.3} ms, ratio {:.3} (goal <= 1.3); \
         co-simulated with the old loop stop (Measured) {:.3} ms, ratio {:.3}",
        co * 1e3,
        mo * 1e3,
        co / mo,
        old * 1e3,
        old / mo
    );
    let (co, old, mo) = (
        median(t.co_direct) / n,
        median(t.old_direct) / n,
        median(t.mo_direct) / n,
    );
    println!(
        "per correction iteration (median of {reps} trials, the iterations timed directly): \
         co-simulated {:.3} ms, monolithic {:.3} ms, ratio {:.3} (goal <= 1.3); \
         co-simulated with the old loop stop (Measured) {:.3} ms, ratio {:.3}",
        co * 1e3,
        mo * 1e3,
        co / mo,
        old * 1e3,
        old / mo
    );
}

/// Where an iteration's time goes, part by part.
fn time_per_part(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    mono: &mut System<'_>,
    s: &Scenario,
    (seed, offset): (u64, &[f64; 6]),
) {
    let reps = REPS;
    // Where an iteration's time goes: the co-simulated iteration replayed part by part
    // (exactly `master::algorithm::iterate`'s calls), the monolithic one from its own timer.
    let mut co_parts = [0.0; 4];
    let mut mo_parts = [0.0; 4];
    let mut tries = 0u32;
    for _ in 0..reps {
        start_fraction(ex, plan, scratch, s, seed, 0, offset).unwrap();
        mono.start_fraction(s, seed, 0, offset).unwrap();
        for k in 0..ITERATIONS {
            let t0 = Instant::now();
            ex.propagate_into(plan.couch).unwrap();
            ex.step(plan.couch, k, STEP).unwrap();
            let t1 = Instant::now();
            tries += solve_loop(ex, plan, scratch, k).unwrap();
            let t2 = Instant::now();
            ex.propagate_into(plan.xray).unwrap();
            ex.step(plan.xray, k, STEP).unwrap();
            let t3 = Instant::now();
            ex.propagate_into(plan.controller).unwrap();
            ex.step(plan.controller, scratch.controller_step, STEP)
                .unwrap();
            scratch.controller_step += 1;
            let t4 = Instant::now();
            for (p, d) in co_parts
                .iter_mut()
                .zip([t1 - t0, t2 - t1, t3 - t2, t4 - t3])
            {
                *p += d.as_secs_f64();
            }
            mono.iterate(k).unwrap();
            for (p, d) in mo_parts.iter_mut().zip(mono.last_timing) {
                *p += d;
            }
        }
    }
    let per = (reps as u64 * ITERATIONS) as f64;
    let names = ["couch", "anatomy + membranes", "X-ray", "controller"];
    for (i, name) in names.iter().enumerate() {
        println!(
            "  {name}: co-simulated {:.3} ms, monolithic {:.3} ms per iteration",
            co_parts[i] / per * 1e3,
            mo_parts[i] / per * 1e3
        );
    }
    println!(
        "  algebraic loop: {:.2} tries per iteration",
        f64::from(tries) / per
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
