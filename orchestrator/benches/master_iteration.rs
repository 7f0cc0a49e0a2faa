//! Correction iterations of the co-simulated system on one core (issue item 6: goal <= 0.5 ms
//! per iteration): couch step, the algebraic loop with rollback (anatomy + 8 membranes), X-ray
//! step, controller step, with every value moved along the `.ssd`'s connections. Measured as
//! (trial of 5 iterations - initialisation) / 5, since a trial is what can be repeated.
//!
//! Systems: `scenarios/system.ssd` (its FMUs: `make fmus`; without them the bench panics with
//! a one-line reason, it does not skip the real system), and the
//! stand-in system of tests/master_support (real Couch and XRay, C stand-ins for Anatomy,
//! Membrane and Controller whose own work is a few hundred flops: that figure is the
//! master's own cost plus the FMI calls, i.e. the co-simulation overhead).
//!
//! Before criterion, on the real system: [`breakdown`], where an iteration's time goes (per
//! phase and FMU, the master's own time, the loop's tries and convergence, the FMI calls'
//! costs) under both loop stop rules in one run. Environment: `CRADLE_MASTER_SYSTEM` (the
//! `.ssd`), `CRADLE_FMU_DIR` (the stand-in system's Couch and XRay), `CRADLE_BREAKDOWN_*`.
//! Only the breakdown: `cargo bench --bench master_iteration -- no-such-bench`.

#[path = "../tests/master_support/mod.rs"]
mod master_support;

use std::path::Path;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};

use fmi_import::FmuState;
use master::algorithm::{
    draw_body_offsets, iterate, solve_loop, start_fraction, LoopSettings, LoopStop, Plan, Scratch,
    STEP,
};
use master::execution::{Execution, Kind, SystemModel};

fn bench_system(c: &mut Criterion, label: &str, ssd: &Path) {
    let scenarios = master::scenario::load(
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
    // $CRADLE_MASTER_SYSTEM names another .ssd (e.g. one whose sources point at a private build).
    let real = std::env::var_os("CRADLE_MASTER_SYSTEM")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/system.ssd"));
    if let Err(e) = SystemModel::load(&real, &[]) {
        panic!("master_iteration: the system does not load: {e} (make fmus, or set CRADLE_MASTER_SYSTEM)");
    }
    let dir = tempfile::tempdir().unwrap();
    let standin = master_support::standin_system(dir.path());
    bench_system(c, "stand-in system", &standin);
    breakdown(&real);
    bench_system(c, "real FMUs", &real)
}

/// Time inside each component's FMU code so far (instance timing on).
fn fmu_times(ex: &mut Execution<'_>) -> Vec<Duration> {
    (0..ex.model.components.len())
        .map(|c| ex.instance(c).fmu_time().unwrap_or_default())
        .collect()
}

/// The mean of `n` calls of `f`, in microseconds.
fn micro(n: u32, mut f: impl FnMut()) -> f64 {
    let t = Instant::now();
    for _ in 0..n {
        f();
    }
    t.elapsed().as_secs_f64() / f64::from(n) * 1e6
}

/// What one stop rule's run of the breakdown measured.
#[derive(Default)]
struct Stats {
    /// Per phase (couch, loop, X-ray, controller): wall time, and FMU time per component.
    wall: [Duration; 4],
    fmu: Vec<[Duration; 4]>,
    init_wall: Duration,
    init_fmu: Duration,
    inits: u32,
    iterations: u64,
    failed: u32,
    /// Steps by their number of tries.
    tries: Vec<u64>,
    /// log10 of the loop's largest change at try i, summed, and the number of steps summed.
    change_log: Vec<(f64, u64)>,
    /// Per completed iteration (trial, k): the loop values (compressions) and the true ROI
    /// poses after it.
    values: Vec<Record>,
}

/// One completed iteration: (trial, k), the loop values, the true ROI poses and the
/// controller's outputs.
type Record = ((u64, u64), Vec<f64>, Vec<f64>);

/// One trial of `s` (fraction 0, `s.iterations` iterations) replayed phase by phase with
/// exactly `master::algorithm::iterate`'s calls, into `st` if it completes.
fn timed_trial(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    s: &master::scenario::Scenario,
    trial: u64,
    st: &mut Stats,
    trace: bool,
) {
    let n_comp = ex.model.components.len();
    st.fmu.resize(n_comp, [Duration::ZERO; 4]);
    if st.change_log.is_empty() {
        st.change_log = vec![(0.0, 0); 51];
        st.tries = vec![0; 51];
    }
    let seed = s.trial_seed(trial);
    let offset = draw_body_offsets(seed, &s.body_offset_sd, 1)[0];
    let f0: Duration = fmu_times(ex).iter().sum();
    let t0 = Instant::now();
    let started = start_fraction(ex, plan, scratch, s, seed, 0, &offset);
    st.init_wall += t0.elapsed();
    st.init_fmu += fmu_times(ex).iter().sum::<Duration>() - f0;
    st.inits += 1;
    if started.is_err() {
        st.failed += 1;
        return;
    }
    let mut tw = [Duration::ZERO; 4];
    let mut tf = vec![[Duration::ZERO; 4]; n_comp];
    let mut hist = [0u64; 51];
    let mut logs = vec![(0.0f64, 0u64); 51];
    let mut values = Vec::new();
    for k in 0..u64::from(s.iterations) {
        let mut marks = vec![fmu_times(ex)];
        let t0 = Instant::now();
        let r = (|| -> Result<u32, master::algorithm::TrialFailure> {
            ex.propagate_into(plan.couch)?;
            ex.step(plan.couch, k, STEP)?;
            Ok(0)
        })();
        let t1 = Instant::now();
        marks.push(fmu_times(ex));
        let t1b = Instant::now();
        let tries = r.and_then(|_| solve_loop(ex, plan, scratch, k));
        let t2 = Instant::now();
        marks.push(fmu_times(ex));
        let t2b = Instant::now();
        let r = tries.and_then(|tries| {
            ex.propagate_into(plan.xray)?;
            ex.step(plan.xray, k, STEP)?;
            Ok(tries)
        });
        let t3 = Instant::now();
        marks.push(fmu_times(ex));
        let t3b = Instant::now();
        let r = r.and_then(|tries| {
            ex.propagate_into(plan.controller)?;
            ex.step(plan.controller, scratch.controller_step, STEP)?;
            Ok(tries)
        });
        scratch.controller_step += 1;
        let t4 = Instant::now();
        marks.push(fmu_times(ex));
        let Ok(tries) = r else {
            st.failed += 1;
            return;
        };
        for (w, d) in tw.iter_mut().zip([t1 - t0, t2 - t1b, t3 - t2b, t4 - t3b]) {
            *w += d;
        }
        for (c, f) in tf.iter_mut().enumerate() {
            for p in 0..4 {
                f[p] += marks[p + 1][c] - marks[p][c];
            }
        }
        hist[tries as usize] += 1;
        for (i, ch) in scratch.loop_changes().iter().enumerate() {
            // A change of exactly 0 (nothing moved: the step changed no input) has no log.
            if *ch > 0.0 {
                logs[i].0 += ch.log10();
                logs[i].1 += 1;
            }
        }
        if trace {
            print_loop_changes(plan, scratch, trial, k);
        }
        let (x, poses) = iteration_values(ex, plan);
        values.push(((trial, k), x, poses));
    }
    st.iterations += u64::from(s.iterations);
    for p in 0..4 {
        st.wall[p] += tw[p];
        for (total, f) in st.fmu.iter_mut().zip(&tf) {
            total[p] += f[p];
        }
    }
    for i in 0..51 {
        st.tries[i] += hist[i];
        st.change_log[i].0 += logs[i].0;
        st.change_log[i].1 += logs[i].1;
    }
    st.values.extend(values);
}

/// The loop's changes of iteration `k` of `trial`, one line.
fn print_loop_changes(plan: &Plan, scratch: &Scratch, trial: u64, k: u64) {
    let t: Vec<String> = scratch
        .loop_changes()
        .iter()
        .map(|c| format!("{c:.1e}"))
        .collect();
    println!(
        "  {:?} trial {trial} step {k}: {}",
        plan.loop_stop,
        t.join(" ")
    );
}

/// After an iteration: the loop values, and the true ROI poses followed by the controller's
/// outputs (its next command), as they leave along the links.
fn iteration_values(ex: &Execution<'_>, plan: &Plan) -> (Vec<f64>, Vec<f64>) {
    let x: Vec<f64> = plan.tear.iter().map(|(slot, _)| ex.real(*slot)).collect();
    let mut poses: Vec<f64> = plan
        .true_pose
        .iter()
        .flatten()
        .flat_map(|p| p.map(|slot| ex.real(slot)))
        .collect();
    poses.extend(
        ex.model
            .links
            .iter()
            .filter(|l| l.from.component == plan.controller && l.from.kind == Kind::Real)
            .map(|l| ex.real(l.from)),
    );
    (x, poses)
}

fn print_stats(label: &str, model: &SystemModel, plan: &Plan, st: &Stats) {
    let n_comp = model.components.len();
    let per = |d: Duration| d.as_secs_f64() / st.iterations.max(1) as f64 * 1e3;
    let name = |c: usize| model.components[c].name.as_str();
    println!(
        "{label}: {} iterations of completed trials ({} trials failed and skipped); ms per iteration",
        st.iterations, st.failed
    );
    let phases = ["couch", "anatomy-membrane loop", "X-ray", "controller"];
    let mut total_wall = 0.0;
    let mut total_fmu = 0.0;
    for (p, phase) in phases.iter().enumerate() {
        let w = per(st.wall[p]);
        let f: f64 = (0..n_comp).map(|c| per(st.fmu[c][p])).sum();
        total_wall += w;
        total_fmu += f;
        let mut parts: Vec<String> = Vec::new();
        let members: f64 = plan.loop_members.iter().map(|&m| per(st.fmu[m][p])).sum();
        for c in 0..n_comp {
            if !plan.loop_members.contains(&c) && per(st.fmu[c][p]) > 0.0 {
                parts.push(format!("{} {:.4}", name(c), per(st.fmu[c][p])));
            }
        }
        if members > 0.0 {
            parts.push(format!(
                "{} membranes {members:.4}",
                plan.loop_members.len()
            ));
        }
        println!(
            "  {phase}: wall {w:.4}, in FMU code {f:.4} ({}), master's own {:.4}",
            parts.join(", "),
            w - f
        );
    }
    println!(
        "  total: wall {total_wall:.4}, in FMU code {total_fmu:.4}, master's own {:.4} ({:.1} %)",
        total_wall - total_fmu,
        100.0 * (total_wall - total_fmu) / total_wall
    );
    println!(
        "  initialisation of a trial (start_fraction, every component): wall {:.4}, in FMU code {:.4}, master's own {:.4} ms per trial",
        st.init_wall.as_secs_f64() / f64::from(st.inits) * 1e3,
        st.init_fmu.as_secs_f64() / f64::from(st.inits) * 1e3,
        (st.init_wall - st.init_fmu).as_secs_f64() / f64::from(st.inits) * 1e3
    );
    let steps: u64 = st.tries.iter().sum();
    let tries: u64 = st.tries.iter().enumerate().map(|(i, n)| i as u64 * n).sum();
    let hist: Vec<String> = st
        .tries
        .iter()
        .enumerate()
        .filter(|(_, n)| **n > 0)
        .map(|(i, n)| format!("{i}: {n}"))
        .collect();
    println!(
        "  loop tries per step: mean {:.2} over {steps} steps (tries: steps {}); one fmi2GetFMUstate per step, fmi2SetFMUstate per try after the first",
        tries as f64 / steps.max(1) as f64,
        hist.join(", ")
    );
    let conv: Vec<String> = st
        .change_log
        .iter()
        .take_while(|(_, n)| *n > 0)
        .map(|(l, n)| format!("{:.1}", l / *n as f64))
        .collect();
    println!(
        "  mean log10 of the largest compression change (m, changes of 0 left out) at try 1, 2, ...: {}",
        conv.join(", ")
    );
}

/// The same fixed point: the largest differences of the iterations both loop stop rules
/// completed, `sp` (Predicted) against `sm` (Measured).
fn compare_stop_rules(s: &master::scenario::Scenario, predicted: &Plan, sm: &Stats, sp: &Stats) {
    let (mut dx, mut dp, mut n) = (0.0f64, 0.0f64, 0);
    let mut by_k = vec![(0.0f64, 0.0f64, 0.0f64); 64];
    let n_pose = predicted.true_pose.iter().flatten().count() * 6;
    for (key, x, p) in &sp.values {
        if let Some((_, xm, pm)) = sm.values.iter().find(|(k, _, _)| k == key) {
            n += 1;
            let e = &mut by_k[key.1 as usize];
            for (a, b) in x.iter().zip(xm) {
                dx = dx.max((a - b).abs());
                e.0 = e.0.max((a - b).abs());
            }
            for (a, b) in p[..n_pose].iter().zip(&pm[..n_pose]) {
                dp = dp.max((a - b).abs());
                e.1 = e.1.max((a - b).abs());
            }
            for (a, b) in p[n_pose..].iter().zip(&pm[n_pose..]) {
                e.2 = e.2.max((a - b).abs() / a.abs().max(1e-3));
            }
        }
    }
    let per_k: Vec<String> = by_k
        .iter()
        .take(s.iterations as usize)
        .map(|(x, p, c)| format!("{x:.1e}/{p:.1e}/{c:.1e}"))
        .collect();
    println!(
        "  largest difference by iteration 0, 1, ...: compression (m) / true ROI pose (rad, m) / controller output after it (relative, or absolute below 1e-3): {}",
        per_k.join(", ")
    );
    println!(
        "  Predicted against Measured over {n} iterations: largest difference of a compression {dx:.1e} m (tolerance {:.0e} m), of a true ROI pose component {dp:.1e} (rad or m)",
        predicted.settings.tolerance
    );
}

/// One anatomy try (restore, inputs, fmi2DoStep) at the start of a step, and at its fixed
/// point (the confirming try of `LoopStop::Measured`): trial 0's step 2 replayed; its state saved in
/// `st`.
fn anatomy_try(
    ex: &mut Execution<'_>,
    predicted: &Plan,
    scratch: &mut Scratch,
    s: &master::scenario::Scenario,
    st: &mut Option<FmuState>,
) {
    let a = predicted.anatomy;
    let seed = s.trial_seed(0);
    let offset = draw_body_offsets(seed, &s.body_offset_sd, 1)[0];
    start_fraction(ex, predicted, scratch, s, seed, 0, &offset).unwrap();
    for k in 0..2 {
        iterate(ex, predicted, scratch, k).unwrap();
    }
    ex.propagate_into(predicted.couch).unwrap();
    ex.step(predicted.couch, 2, STEP).unwrap();
    ex.save(a, st).unwrap();
    for &m in &predicted.loop_members {
        ex.propagate_into(m).unwrap();
        ex.refresh(m).unwrap();
    }
    let first = micro(200, || {
        ex.restore(a, st.as_ref().unwrap()).unwrap();
        ex.propagate_into(a).unwrap();
        ex.step(a, 2, STEP).unwrap();
    });
    // Converge by hand, then time the try at the fixed point.
    for _ in 0..12 {
        for &m in &predicted.loop_members {
            ex.propagate_into(m).unwrap();
            ex.refresh(m).unwrap();
        }
        ex.restore(a, st.as_ref().unwrap()).unwrap();
        ex.propagate_into(a).unwrap();
        ex.step(a, 2, STEP).unwrap();
    }
    let fixed = micro(200, || {
        ex.restore(a, st.as_ref().unwrap()).unwrap();
        ex.propagate_into(a).unwrap();
        ex.step(a, 2, STEP).unwrap();
    });
    println!(
            "  one anatomy try (restore, inputs, step; us): first try of a step {first:.1}, at the fixed point {fixed:.1}"
        );
}

/// Where one correction iteration's time goes, on `$CRADLE_BREAKDOWN_SCENARIO` (default
/// `two_roi_fc_ob`, the first row of scenarios/thesis.csv): `$CRADLE_BREAKDOWN_TRIALS` trials
/// (default 20) of its iterations, one core, every call into FMU code timed per instance
/// ([`master::execution::Execution::enable_timing`]). The iteration is replayed phase by phase
/// with exactly `master::algorithm::iterate`'s calls; the master's own time of a phase is its
/// wall time minus the FMU time in it (the clock reads around each FMU call count as the
/// master's). Each trial runs with both loop stop rules, one after the other (the same machine
/// load), and their compressions and ROI poses are compared iteration by iteration. Failed
/// trials are skipped. Then the per-call costs of the loop's FMI traffic, measured alone.
/// `$CRADLE_BREAKDOWN_TRACE` set: every step's changes per try.
fn breakdown(ssd: &Path) {
    let scenarios = master::scenario::load(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/thesis.csv"),
    )
    .unwrap();
    let name =
        std::env::var("CRADLE_BREAKDOWN_SCENARIO").unwrap_or_else(|_| "two_roi_fc_ob".into());
    let s = scenarios
        .iter()
        .find(|s| s.name == name)
        .unwrap_or_else(|| panic!("no scenario {name} in scenarios/thesis.csv"));
    let trials: u64 = std::env::var("CRADLE_BREAKDOWN_TRIALS")
        .ok()
        .and_then(|t| t.parse().ok())
        .unwrap_or(20);
    let trace = std::env::var_os("CRADLE_BREAKDOWN_TRACE").is_some();
    let mut model = SystemModel::load(ssd, &[]).unwrap();
    let mut predicted = Plan::new(&mut model, LoopSettings::default()).unwrap();
    predicted.check_bindings(&model, s).unwrap();
    let mut measured = predicted.clone();
    measured.loop_stop = LoopStop::Measured;
    let mut ex = Execution::new(&model).unwrap();
    ex.enable_timing();
    let mut scratch = Scratch::default();
    let (mut sm, mut sp) = (Stats::default(), Stats::default());
    for trial in 0..trials {
        timed_trial(&mut ex, &measured, &mut scratch, s, trial, &mut sm, trace);
        timed_trial(&mut ex, &predicted, &mut scratch, s, trial, &mut sp, trace);
    }
    println!(
        "breakdown of one correction iteration: {} ({trials} trials), one core",
        s.name
    );
    print_stats(
        "loop stop Measured (one confirming try more)",
        &model,
        &measured,
        &sm,
    );
    print_stats("loop stop Predicted (the default)", &model, &predicted, &sp);
    // The same fixed point: compare the iterations both rules completed.
    compare_stop_rules(s, &predicted, &sm, &sp);
    // Per-call costs of the loop's FMI traffic, alone (state as after the last trial).
    let a = predicted.anatomy;
    let m0 = predicted.loop_members[0];
    let n = 2000;
    let mut st = None;
    // One anatomy try (restore, inputs, fmi2DoStep) at the start of a step, and at its fixed
    // point (the confirming try of `LoopStop::Measured`): trial 0's step 2 replayed.
    anatomy_try(&mut ex, &predicted, &mut scratch, s, &mut st);
    let save = micro(n, || ex.save(a, &mut st).unwrap());
    let restore = micro(n, || ex.restore(a, st.as_ref().unwrap()).unwrap());
    let set_a = micro(n, || ex.propagate_into(a).unwrap());
    let get_a = micro(n, || ex.refresh(a).unwrap());
    let set_m = micro(n, || ex.propagate_into(m0).unwrap());
    let get_m = micro(n, || ex.refresh(m0).unwrap());
    println!(
        "  per call (us, timing on): anatomy fmi2GetFMUstate (in place) {save:.2}, fmi2SetFMUstate {restore:.2}, \
         inputs set {set_a:.2}, outputs get {get_a:.2}; one membrane: inputs set {set_m:.2}, \
         outputs get (evaluates it) {get_m:.2}"
    );
    if let Some(st) = st {
        ex.free(a, st).unwrap();
    }
    scratch.release(&mut ex, &predicted);
    let seed = s.trial_seed(0);
    let offset = draw_body_offsets(seed, &s.body_offset_sd, 1)[0];
    // The master's own time of start_fraction, repeated on one trial: median and least of
    // 50 (the least is the one least disturbed by other processes on the machine).
    let mut own: Vec<f64> = (0..50)
        .map(|_| {
            let f0: Duration = fmu_times(&mut ex).iter().sum();
            let t0 = Instant::now();
            start_fraction(&mut ex, &predicted, &mut scratch, s, seed, 0, &offset).unwrap();
            let wall = t0.elapsed();
            (wall - (fmu_times(&mut ex).iter().sum::<Duration>() - f0)).as_secs_f64() * 1e6
        })
        .collect();
    own.sort_by(f64::total_cmp);
    println!(
        "  start_fraction, the master's own time (us): median {:.1}, least {:.1} of 50",
        own[25], own[0]
    );
    scratch.release(&mut ex, &predicted);
    let b = micro(n, || {
        let mut all = master::algorithm::bindings(s, seed, 0, &offset);
        all.extend(master::algorithm::member_bindings(
            s,
            seed,
            &predicted.member_names,
        ));
        std::hint::black_box(all);
    });
    println!("  the scenario's bindings of a trial, as values by name: {b:.2} us");
}

criterion_group!(benches, iteration);
criterion_main!(benches);
