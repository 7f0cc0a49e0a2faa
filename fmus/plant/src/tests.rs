//! The plant against its parts: its variables are the two faces' (names, units, ranges), and
//! a step of Plant.fmu is the step of Anatomy.fmu and eight Membrane.fmu driven through their C
//! entry points by a master's loop with FMU-state rollback (written here again, from
//! `orchestrator/master/src/algebraic_loop.rs`), bit for bit.

use super::*;
use fmu_runtime::decl::{Kind, Variables};
use fmu_runtime::fmi2::{fmi2Component, fmi2FMUstate, fmi2Status};
use fmu_runtime::modeldesc::Causality;
use fmu_runtime::testing::Master;
use fmu_runtime::{ffi, Spec};
use membrane::TableSpec;
use std::sync::OnceLock;

/// The membrane tables as Membrane.fmu ships them (the default grid: the back set's relief
/// valve needs D/R below the coarse test grid's), written once per test binary.
fn resources() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        membrane_fmu::write_tables(d.path(), &TableSpec::default()).unwrap();
        d
    })
    .path()
}

fn same_spec(a: &Spec, b: &Spec) -> bool {
    a.unit == b.unit && a.display_unit == b.display_unit && a.min == b.min && a.max == b.max
}

#[test]
fn the_declaration_is_complete() {
    assert!(
        fmu_runtime::check::<PlantVars>().is_empty(),
        "{:?}",
        fmu_runtime::check::<PlantVars>()
    );
    let plant = PlantVars::decls();
    let find = |n: &str| plant.iter().find(|d| d.name == n);
    // Every anatomy variable but the loop's inputs (forces, stiffnesses, ... from the
    // membranes), under its own name, with its unit, range and causality.
    for d in AnatomyVars::decls() {
        let internal = d.spec.causality == Causality::Input
            && !(d.name.starts_with("couch_") || d.name.starts_with("moment_"));
        if internal {
            // The loop's: not an input of the plant (force_i is membrane i's output there).
            assert!(
                find(d.name).is_none_or(|p| p.spec.causality != Causality::Input),
                "{} is the loop's",
                d.name
            );
            continue;
        }
        let p = find(d.name).unwrap_or_else(|| panic!("the plant lacks anatomy's {}", d.name));
        assert_eq!(p.kind, d.kind, "{}", d.name);
        assert_eq!(p.spec.causality, d.spec.causality, "{}", d.name);
        assert!(same_spec(&p.spec, &d.spec), "{}", d.name);
    }
    // Every membrane variable but the compression (the loop's), eight times.
    for d in MembraneVars::decls() {
        if d.name == "compression" {
            continue;
        }
        for i in 1..=COUNT {
            let own = format!("membrane_{}_{i}", d.name);
            let plain = format!("{}_{i}", d.name);
            let p = find(&own)
                .or_else(|| find(&plain))
                .unwrap_or_else(|| panic!("the plant lacks membrane {i}'s {}", d.name));
            assert_eq!(p.kind, d.kind, "{}", p.name);
            assert_eq!(p.spec.causality, d.spec.causality, "{}", p.name);
            assert!(same_spec(&p.spec, &d.spec), "{}", p.name);
        }
    }
}

/// `scenarios/system.ssd`'s membrane bindings (`set` 1 for the six side membranes, 2 for the
/// back pair, no gap estimate) with `extra`, by membrane index 0..8.
fn membrane_parameters(i: usize) -> Vec<(&'static str, f64)> {
    vec![
        ("set", if i < 6 { 1.0 } else { 2.0 }),
        ("gap_estimate", 0.0),
        ("seed", (i + 11) as f64),
        ("force_noise_sd", 1.0),
    ]
}

/// The anatomy parameters of the comparison: the thesis' back, a body offset of one sigma of
/// Eq. (7-39) in rz, tx, ty.
const ANATOMY: [(&str, f64); 6] = [
    ("back", 1.0),
    ("contact", 1.0),
    ("body_offset_rz", 0.017453292519943295),
    ("body_offset_tx", 2.2360679774997896e-3),
    ("body_offset_ty", -2.2360679774997896e-3),
    ("rois", 15.0),
];

fn real(d: &fmu_runtime::VarDecl) -> bool {
    d.kind == Kind::Real
}

fn get<M: Model>(c: fmi2Component, name: &str) -> f64 {
    let d = M::Vars::decls()
        .into_iter()
        .find(|d| d.name == name)
        .unwrap();
    assert!(real(&d), "{name}");
    let mut v = 0.0;
    let s = unsafe { ffi::get_real::<M>(c, &d.value_reference, 1, &mut v) };
    assert_eq!(s, fmi2Status::fmi2OK, "get {name}");
    v
}

/// The separate FMUs of `scenarios/system.ssd`'s plant, through their C entry points.
struct Separate {
    anatomy: Master<AnatomyFmu>,
    a: fmi2Component,
    membrane: Master<MembraneFmu>,
    m: Vec<fmi2Component>,
    /// The master's cached compressions (the loop values).
    cache: [f64; COUNT],
}

impl Separate {
    fn new() -> Self {
        let anatomy = Master::<AnatomyFmu>::new();
        let a = anatomy.ready("anatomy", Some(resources()), &ANATOMY);
        let membrane = Master::<MembraneFmu>::new();
        let m = (0..COUNT)
            .map(|i| {
                membrane.ready(
                    &format!("membrane_{}", i + 1),
                    Some(resources()),
                    &membrane_parameters(i),
                )
            })
            .collect();
        let cache =
            std::array::from_fn(|i| get::<AnatomyFmu>(a, &format!("compression_{}", i + 1)));
        Separate {
            anatomy,
            a,
            membrane,
            m,
            cache,
        }
    }

    /// One step `k` at `couch`, `pistons`: the master's loop (rollback of the anatomy to its
    /// state before the step at every try after the first, undamped while the changes fall).
    fn step(&mut self, couch: &[f64; 6], pistons: &[f64; COUNT]) -> u32 {
        let mut saved: fmi2FMUstate = std::ptr::null_mut();
        unsafe {
            assert_eq!(
                ffi::get_fmu_state::<AnatomyFmu>(self.a, &mut saved),
                fmi2Status::fmi2OK
            );
        }
        let mut changes: Vec<f64> = Vec::new();
        let mut omega = 1.0f64;
        for attempt in 1..=50u32 {
            if attempt > 1 {
                unsafe {
                    assert_eq!(
                        ffi::set_fmu_state::<AnatomyFmu>(self.a, saved),
                        fmi2Status::fmi2OK
                    );
                }
            }
            let sent = self.cache;
            for (i, &c) in self.m.iter().enumerate() {
                assert_eq!(
                    self.membrane.set(c, "piston", pistons[i]),
                    fmi2Status::fmi2OK
                );
                assert_eq!(
                    self.membrane.set(c, "compression", sent[i]),
                    fmi2Status::fmi2OK
                );
                for v in [
                    "force",
                    "stiffness",
                    "tangential_stiffness",
                    "free_deflection",
                    "sphere_curvature",
                    "evaluated_compression",
                ] {
                    let x = get::<MembraneFmu>(c, v);
                    assert_eq!(
                        self.anatomy.set(self.a, &format!("{v}_{}", i + 1), x),
                        fmi2Status::fmi2OK
                    );
                }
            }
            for (axis, v) in ["rx", "ry", "rz", "tx", "ty", "tz"].iter().zip(couch) {
                assert_eq!(
                    self.anatomy.set(self.a, &format!("couch_{axis}"), *v),
                    fmi2Status::fmi2OK
                );
            }
            assert_eq!(
                self.anatomy.step(self.a, 1.0),
                fmi2Status::fmi2OK,
                "{:?}",
                self.anatomy.messages()
            );
            let back: [f64; COUNT] = std::array::from_fn(|i| {
                get::<AnatomyFmu>(self.a, &format!("compression_{}", i + 1))
            });
            let change = back
                .iter()
                .zip(&sent)
                .map(|(b, s)| (b - s).abs())
                .fold(0.0, f64::max);
            changes.push(change);
            self.cache = back;
            let n = changes.len();
            let converged = change <= 1e-12
                || (n >= 2 && {
                    let rho = change / changes[n - 2];
                    rho < 1.0 && rho / (1.0 - rho) * change <= 1e-12
                });
            if converged {
                for (i, &c) in self.m.iter().enumerate() {
                    assert_eq!(
                        self.membrane.set(c, "piston", pistons[i]),
                        fmi2Status::fmi2OK
                    );
                    assert_eq!(
                        self.membrane.set(c, "compression", back[i]),
                        fmi2Status::fmi2OK
                    );
                    assert_eq!(self.membrane.step(c, 1.0), fmi2Status::fmi2OK);
                }
                unsafe {
                    ffi::free_fmu_state::<AnatomyFmu>(self.a, &mut saved);
                }
                return attempt;
            }
            if n >= 2 && change >= changes[n - 2] {
                omega *= 0.5;
            } else if omega < 1.0 {
                omega = (2.0 * omega).min(1.0);
            }
            if omega < 1.0 {
                for ((s, b), old) in self.cache.iter_mut().zip(back).zip(sent) {
                    *s = old + omega * (b - old);
                }
            }
        }
        panic!("the separate loop did not converge");
    }
}

/// The plant with the same parameters.
fn plant(m: &Master<PlantFmu>, extra: &[(&str, f64)]) -> fmi2Component {
    let mut set: Vec<(String, f64)> = ANATOMY.iter().map(|(n, v)| (n.to_string(), *v)).collect();
    for i in 0..COUNT {
        for (n, v) in membrane_parameters(i) {
            set.push((format!("{n}_{}", i + 1), v));
        }
    }
    set.extend(extra.iter().map(|(n, v)| (n.to_string(), *v)));
    let set: Vec<(&str, f64)> = set.iter().map(|(n, v)| (n.as_str(), *v)).collect();
    m.ready("plant", Some(resources()), &set)
}

/// Three steps: the start pistons, a correction of the kind the controller makes (pistons
/// moved by up to its 0.25 step, the couch turned and shifted), then the same inputs again.
fn inputs() -> Vec<([f64; 6], [f64; COUNT])> {
    let u0 = [0.64, 0.64, 0.64, 0.64, 0.64, 0.64, 0.69, 0.67];
    let u1 = [0.70, 0.55, 0.66, 0.60, 0.72, 0.64, 0.75, 0.62];
    let couch = [0.002, -0.001, 0.004, 0.5e-3, -1.0e-3, 0.2e-3];
    vec![([0.0; 6], u0), (couch, u1), (couch, u1)]
}

#[test]
fn a_step_is_the_separate_fmus_step_under_the_masters_loop() {
    let mut sep = Separate::new();
    let pm = Master::<PlantFmu>::new();
    let p = plant(&pm, &[]);
    let outputs: Vec<String> = AnatomyVars::decls()
        .into_iter()
        .filter(|d| d.spec.causality == Causality::Output && real(d))
        .map(|d| d.name.to_string())
        .collect();
    for (k, (couch, pistons)) in inputs().into_iter().enumerate() {
        let tries = sep.step(&couch, &pistons);
        for (axis, v) in ["rx", "ry", "rz", "tx", "ty", "tz"].iter().zip(&couch) {
            assert_eq!(pm.set(p, &format!("couch_{axis}"), *v), fmi2Status::fmi2OK);
        }
        for (i, u) in pistons.iter().enumerate() {
            assert_eq!(
                pm.set(p, &format!("piston_{}", i + 1), *u),
                fmi2Status::fmi2OK
            );
        }
        assert_eq!(pm.step(p, 1.0), fmi2Status::fmi2OK, "{:?}", pm.messages());
        let mut n = 0i32;
        unsafe {
            let vr = PlantVars::decls()
                .into_iter()
                .find(|d| d.name == "loop_iterations")
                .unwrap()
                .value_reference;
            ffi::get_integer::<PlantFmu>(p, &vr, 1, &mut n);
        }
        assert_eq!(n as u32, tries, "step {k}: tries");
        for name in &outputs {
            let (a, b) = (get::<AnatomyFmu>(sep.a, name), get::<PlantFmu>(p, name));
            assert_eq!(a.to_bits(), b.to_bits(), "step {k}: {name} {a} vs {b}");
        }
        for (i, &c) in sep.m.iter().enumerate() {
            for v in [
                "force",
                "measured_force",
                "pressure",
                "air_charge",
                "stiffness",
            ] {
                let (a, b) = (
                    get::<MembraneFmu>(c, v),
                    get::<PlantFmu>(p, &format!("{v}_{}", i + 1)),
                );
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "step {k}: membrane {} {v} {a} vs {b}",
                    i + 1
                );
            }
        }
    }
}

#[test]
fn pistons_are_held_until_pistons_from_time() {
    // Two plants with the same start pistons: one told to take its pistons from t = 1 and
    // given pistons 0 at the first step (what a master that starts every connection at 0
    // sends), one given its start pistons. Their first steps agree bit for bit; from t = 1
    // both follow the inputs.
    let start = [0.64, 0.64, 0.64, 0.64, 0.64, 0.64, 0.69, 0.67];
    let mut extra: Vec<(String, f64)> = start
        .iter()
        .enumerate()
        .map(|(i, u)| (format!("piston_{}", i + 1), *u))
        .collect();
    let m = Master::<PlantFmu>::new();
    let b = {
        let e: Vec<(&str, f64)> = extra.iter().map(|(n, v)| (n.as_str(), *v)).collect();
        plant(&m, &e)
    };
    extra.push(("pistons_from_time".into(), 1.0));
    let a = {
        let e: Vec<(&str, f64)> = extra.iter().map(|(n, v)| (n.as_str(), *v)).collect();
        plant(&m, &e)
    };
    for i in 1..=COUNT {
        assert_eq!(m.set(a, &format!("piston_{i}"), 0.0), fmi2Status::fmi2OK);
    }
    assert_eq!(m.step(a, 1.0), fmi2Status::fmi2OK, "{:?}", m.messages());
    assert_eq!(m.step(b, 1.0), fmi2Status::fmi2OK, "{:?}", m.messages());
    assert_eq!(m.outputs(a), m.outputs(b));
    for c in [a, b] {
        for i in 1..=COUNT {
            assert_eq!(
                m.set(c, &format!("piston_{i}"), start[i - 1] + 0.05),
                fmi2Status::fmi2OK
            );
        }
        assert_eq!(m.step(c, 1.0), fmi2Status::fmi2OK, "{:?}", m.messages());
    }
    assert_eq!(m.outputs(a), m.outputs(b));
    // And without the hold, pistons 0 release the head: no membrane touches it.
    let c = plant(&m, &[]);
    for i in 1..=COUNT {
        assert_eq!(m.set(c, &format!("piston_{i}"), 0.0), fmi2Status::fmi2OK);
    }
    assert_eq!(m.step(c, 1.0), fmi2Status::fmi2OK, "{:?}", m.messages());
    for i in 1..=COUNT {
        assert_eq!(
            get::<PlantFmu>(c, &format!("compression_{i}")),
            0.0,
            "membrane {i}"
        );
    }
}

#[test]
fn a_step_that_does_not_converge_is_discarded_with_nothing_changed() {
    // One try allowed: the step from the start compressions to the correction of `inputs`
    // needs more, so it is discarded; the plant then steps as one that never tried.
    let m = Master::<PlantFmu>::new();
    let a = plant(&m, &[("loop_max_iterations", 1.0)]);
    let b = plant(&m, &[]);
    let (couch, pistons) = inputs()[1];
    for c in [a, b] {
        for (axis, v) in ["rx", "ry", "rz", "tx", "ty", "tz"].iter().zip(&couch) {
            assert_eq!(m.set(c, &format!("couch_{axis}"), *v), fmi2Status::fmi2OK);
        }
        for (i, u) in pistons.iter().enumerate() {
            assert_eq!(
                m.set(c, &format!("piston_{}", i + 1), *u),
                fmi2Status::fmi2OK
            );
        }
    }
    let before = m.outputs(a);
    assert_eq!(m.step(a, 1.0), fmi2Status::fmi2Discard);
    assert!(
        m.last().contains("did not converge") && m.last().contains("in 1 tries"),
        "{}",
        m.last()
    );
    assert_eq!(m.outputs(a), before, "a discarded step changed the outputs");
}
