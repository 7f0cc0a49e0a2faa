//! The eight membrane actuators of Chapter 5 as the anatomy's [`ActuatorLaw`].
//!
//! Six side actuators carry the side set of Table 5-7 (h0 0.23 mm, R 39.3 mm, V 73.1 mL), the
//! back pair the back set (R 58.4 mm, V 144.5 mL). Each is a closed pneumatic system (Eq. 5-12):
//! at a fixed piston input `u` the force `F(x, u)` (Eq. 5-13) and stiffness `k = dF/dx`
//! (Eq. 5-14) follow from the compression alone, so holding `u` is holding the pistons (Boyle's
//! law, the membranes act as nonlinear springs).
//!
//! The membrane library gives `F`, `k`, `delta(u)` and the sphere of free inflation but no
//! derivatives in `u`; the law takes `d delta/du` and `dF/du|_x` by central differences in `u`
//! (step `1e-6`, one-sided at the bounds) and `d kappa/du` from Eq. (5-9),
//! `kappa = 1/R0 = 2 delta/(delta^2 + R^2)`, by the chain rule. A piston at `u = 0` may leave a
//! membrane flat (`delta = kappa = 0`, Table 7-1 allows `u = 0`): the actuator then touches
//! nothing in front of its base plate, an ordinary state of the law.

use std::cell::{Cell, OnceCell};
use std::sync::Arc;

use anatomy::actuator::{
    sphere_curvature, Actuator as Slot, ActuatorLaw, InputSensitivity, PerActuator, COUNT,
};
use membrane::{Actuator, ActuatorParams, ActuatorState, InflatedMembrane, MechanicsTables};

use crate::PatientError;

/// Step in `u` of the central differences.
const DU: f64 = 1e-6;

/// Which membrane model evaluates the actuators (Section 5-5).
#[derive(Debug, Clone)]
pub enum MembraneModel {
    /// Spherical-cap approximation (Section 5-5-2): no tables, fast, less accurate.
    Geometric,
    /// Physical model (Section 5-5-3) from precomputed tables shared by all eight actuators
    /// (the tables are dimensionless, so one set serves both sizes).
    Physical(Arc<MechanicsTables>),
}

/// The eight actuators in the order of [`Slot::ALL`] (`A1-, A2-, A3-, A1+, A2+, A3+, A4, A5`).
#[derive(Debug, Clone)]
pub struct Membranes {
    pub actuators: [Actuator; COUNT],
}

impl Membranes {
    /// Table 5-7: side set for the six side actuators, back set for A4 and A5.
    pub fn table_5_7(model: &MembraneModel) -> Result<Self, PatientError> {
        let make = |p: ActuatorParams| match model {
            MembraneModel::Geometric => Actuator::geometric(p),
            MembraneModel::Physical(t) => Actuator::physical(p, t.clone()),
        };
        let side = make(ActuatorParams::side_optimal())?;
        let back = make(ActuatorParams::back_optimal())?;
        Ok(Membranes {
            actuators: std::array::from_fn(|i| if i < 6 { side.clone() } else { back.clone() }),
        })
    }

    /// Force on a contact at distance `gap` (the stroke) from the clamp plane at input `u`
    /// (0 without contact), N.
    pub fn force_at_gap(&self, i: usize, u: f64, gap: f64) -> Result<f64, PatientError> {
        let a = &self.actuators[i];
        Ok(a.state_at_gap(u, gap.max(0.0), a.nominal_gas())?.force)
    }

    /// The input `u` in `[0, 1]` at which actuator `i` presses with `force` on a contact at
    /// `gap` from its clamp plane: bisection on `u` (the force grows with `u` at a fixed gap).
    pub fn input_for_force(&self, i: usize, gap: f64, force: f64) -> Result<f64, PatientError> {
        let f = |u: f64| self.force_at_gap(i, u, gap).map(|x| x - force);
        let (lo, hi) = (0.0, 1.0);
        if f(hi)? < 0.0 {
            return Err(PatientError::Unreachable {
                actuator: Slot::ALL[i].name(),
                force,
                gap,
            });
        }
        if f(lo)? >= 0.0 {
            return Ok(0.0);
        }
        let (lo, hi) = membrane::design::bisect(f, lo, hi)?;
        // Secant polish on the final bracket.
        let (fl, fh) = (f(lo)?, f(hi)?);
        Ok(if fh != fl {
            lo - fl * (hi - lo) / (fh - fl)
        } else {
            hi
        }
        .clamp(lo, hi))
    }
}

/// The membranes at fixed inputs `u^m`, as an [`ActuatorLaw`].
///
/// Free inflation (`delta(u)`, `kappa(u)`) is solved once per actuator
/// ([`Actuator::at_input`]), so a force or stiffness costs only the contact solve, and that
/// solve starts from the actuator's last state ([`InflatedMembrane::state_near`]: one or two
/// Newton steps between the nearby compressions of an equilibrium iteration; the result
/// depends on the start only at round-off, ~1e-15 relative). The last `(x, F, k)` of each
/// actuator is cached because the equilibrium asks for force and stiffness at the same
/// compression. A membrane error (compression beyond the free deflection or the tables) gives
/// `NaN`, which the equilibrium solver rejects as a step.
pub struct MembraneLaw<'a> {
    membranes: &'a Membranes,
    input: PerActuator,
    inflated: [InflatedMembrane<'a>; COUNT],
    free: [(f64, f64); COUNT],
    cache: [Cell<(f64, f64, f64)>; COUNT],
    /// Last successful state of each actuator: the start of its next contact solve.
    last: [Cell<Option<ActuatorState>>; COUNT],
    /// Free inflation at the two inputs of the central differences in `u` (`None` where it
    /// fails, beyond the limit point), solved on first use.
    bracketed: [OnceCell<[Option<InflatedMembrane<'a>>; 2]>; COUNT],
    /// The last `(x, d/du)` of each actuator ([`ActuatorLaw::input_sensitivity`]).
    sensitivity: [Cell<(f64, InputSensitivity)>; COUNT],
}

impl<'a> MembraneLaw<'a> {
    /// The law at inputs `u` (each in `[0, 1]`).
    pub fn new(membranes: &'a Membranes, u: &PerActuator) -> Result<Self, PatientError> {
        let mut inflated = [None; COUNT];
        let mut free = [(0.0, 0.0); COUNT];
        for i in 0..COUNT {
            let m = membranes.actuators[i].at_input(u[i])?;
            let delta = m.free_deflection();
            let r = membranes.actuators[i].params().radius;
            free[i] = (delta, sphere_curvature(r, delta).0); // Eq. (5-9)
            inflated[i] = Some(m);
        }
        let inflated = inflated.map(|m| m.expect("every actuator was inflated above"));
        Ok(MembraneLaw {
            membranes,
            input: *u,
            inflated,
            free,
            cache: std::array::from_fn(|_| Cell::new((f64::NAN, 0.0, 0.0))),
            last: std::array::from_fn(|_| Cell::new(None)),
            bracketed: std::array::from_fn(|_| OnceCell::new()),
            sensitivity: std::array::from_fn(|_| Cell::new((f64::NAN, Default::default()))),
        })
    }

    /// Inputs.
    pub fn input(&self) -> &PerActuator {
        &self.input
    }

    fn eval(&self, i: usize, x: f64) -> (f64, f64) {
        if x <= 0.0 {
            return (0.0, 0.0);
        }
        let c = self.cache[i].get();
        if c.0 == x {
            return (c.1, c.2);
        }
        let m = &self.inflated[i];
        let state = match self.last[i].get() {
            Some(near) => m.state_near(x, &near),
            None => m.state(x),
        };
        let (f, k) = match state {
            Ok(s) => {
                self.last[i].set(Some(s));
                (s.force, s.stiffness)
            }
            Err(_) => (f64::NAN, f64::NAN),
        };
        self.cache[i].set((x, f, k));
        (f, k)
    }

    fn bracket(&self, i: usize) -> (f64, f64) {
        let u = self.input[i];
        ((u + DU).min(1.0), (u - DU).max(0.0))
    }
}

impl ActuatorLaw for MembraneLaw<'_> {
    fn force(&self, a: Slot, x: f64) -> f64 {
        self.eval(a.index(), x).0
    }
    fn tangential_stiffness(&self, a: Slot, x: f64) -> f64 {
        let i = a.index();
        if x <= 0.0 {
            return 0.0;
        }
        self.eval(i, x);
        match self.last[i].get().filter(|s| s.compression == x) {
            Some(s) => membrane::tangential_stiffness(&self.membranes.actuators[i], &s),
            None => f64::NAN,
        }
    }
    fn stiffness(&self, a: Slot, x: f64) -> f64 {
        self.eval(a.index(), x).1
    }
    fn free_deflection(&self, a: Slot) -> f64 {
        self.free[a.index()].0
    }
    fn sphere_curvature(&self, a: Slot) -> f64 {
        self.free[a.index()].1
    }
    fn input_sensitivity(&self, a: Slot, x: f64) -> InputSensitivity {
        let i = a.index();
        let cached = self.sensitivity[i].get();
        if cached.0 == x {
            return cached.1;
        }
        let act = &self.membranes.actuators[i];
        let (up, um) = self.bracket(i);
        let h = up - um;
        // Free inflation at both bracket inputs once per law; a failure (beyond the limit
        // point) gives NaN derivatives.
        let [mp, mm] =
            *self.bracketed[i].get_or_init(|| [act.at_input(up).ok(), act.at_input(um).ok()]);
        let d = |m: &Option<InflatedMembrane>| m.map_or(f64::NAN, |m| m.free_deflection());
        let dd = (d(&mp) - d(&mm)) / h;
        let delta = self.free[i].0;
        let r = act.params().radius;
        let dk = sphere_curvature(r, delta).1 * dd; // d/du of Eq. (5-9)
        let force = if x > 0.0 {
            // The contact solves at u +- h start from the state at (x, u) (solved here if it
            // is not the last one): the start changes only the path of the solve, not its
            // root (to the round-off of the solve, ~1e-15 relative).
            self.eval(i, x);
            let near = self.last[i].get().filter(|s| s.compression == x);
            let f = |m: &Option<InflatedMembrane>| {
                m.map_or(f64::NAN, |m| {
                    match &near {
                        Some(s) => m.state_near(x, s),
                        None => m.state(x),
                    }
                    .map_or(f64::NAN, |s| s.force)
                })
            };
            (f(&mp) - f(&mm)) / h
        } else {
            0.0
        };
        let sens = InputSensitivity {
            force,
            free_deflection: dd,
            sphere_curvature: dk,
        };
        self.sensitivity[i].set((x, sens));
        sens
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use membrane::{Contact, TableSpec};

    /// Coarse no-slip tables (D/R 0.1-0.5 covers the 5-15 mm strokes of both sizes here),
    /// cheap to generate in a debug build.
    fn coarse_tables() -> Arc<MechanicsTables> {
        Arc::new(MechanicsTables::generate(Contact::NoSlip, &TableSpec::coarse()).unwrap())
    }

    /// `check(model name, slot, actuator, u_i, law)` for each actuator of the Table 5-7
    /// membranes, geometric and coarse no-slip, with the law at the inputs `0.45 + 0.05 i`.
    fn each_actuator(mut check: impl FnMut(&str, Slot, &membrane::Actuator, f64, &MembraneLaw)) {
        for (name, model) in [
            ("geometric", MembraneModel::Geometric),
            ("no-slip", MembraneModel::Physical(coarse_tables())),
        ] {
            let m = Membranes::table_5_7(&model).unwrap();
            let u: PerActuator = PerActuator::from_fn(|i, _| 0.45 + 0.05 * i as f64);
            let law = MembraneLaw::new(&m, &u).unwrap();
            for (i, slot) in Slot::ALL.into_iter().enumerate() {
                check(name, slot, &m.actuators[i], u[i], &law);
            }
        }
    }

    #[test]
    fn law_matches_the_one_shot_membrane_states() {
        // The law solves free inflation once per input and warm-starts each contact solve from
        // the actuator's previous state; the reference is the membrane library's one-shot
        // Actuator::state(u, x), which re-solves everything from scratch. A sequence of
        // compressions converging like an equilibrium iteration (steps 1e-3 .. 1e-14 m, both
        // signs) must give the same force and stiffness to 1e-12 relative (the round-off of
        // the contact solve is ~1e-14), and delta(u), kappa(u) exactly.
        each_actuator(|name, slot, a, u, law| {
            let delta = a.free_deflection(u).unwrap();
            assert_eq!(law.free_deflection(slot), delta);
            let r = a.params().radius;
            assert_eq!(
                law.sphere_curvature(slot),
                2.0 * delta / (r * r + delta * delta)
            );
            // The contact 0.15 R from the clamp plane (inside the coarse table's D/R).
            let target = delta - 0.15 * r;
            assert!(target > 2e-3, "{name} {}: stroke {target}", slot.name());
            let mut x = target + 1e-3;
            let mut worst = 0.0f64;
            for k in 0..12 {
                let one_shot = a.state(u, x).unwrap();
                let (f, kk) = (law.force(slot, x), law.stiffness(slot, x));
                let rel = |v: f64, w: f64| ((v - w) / w).abs();
                worst = worst
                    .max(rel(f, one_shot.force))
                    .max(rel(kk, one_shot.stiffness));
                let step = 10f64.powi(-(k + 3)) * if k % 2 == 0 { -1.0 } else { 1.0 };
                x = target + step;
            }
            eprintln!(
                "{name} {}: law vs one-shot state {worst:e} relative",
                slot.name()
            );
            assert!(worst < 1e-12, "{name} {}: {worst:e}", slot.name());
            // No contact: no force.
            assert_eq!(law.force(slot, -1e-3), 0.0);
        });
    }

    #[test]
    fn input_sensitivity_matches_one_shot_central_differences() {
        // The law keeps free inflation at u +- DU per actuator and warm-starts the two contact
        // solves there from its state at (x, u); the reference is the central difference of
        // the membrane library's one-shot Actuator::state(u +- DU, x) (cold solves). Both
        // difference the same forces up to the round-off of the contact solves (~1e-15
        // relative of ~20 N over 2e-6), so dF/du agrees to 1e-6 relative; the free-inflation
        // derivatives are the same numbers. Asked twice at one x (the second answer is the
        // cached one) and at a second x.
        each_actuator(|name, slot, a, u, law| {
            let r = a.params().radius;
            let delta = a.free_deflection(u).unwrap();
            for depth in [0.15, 0.2] {
                let x = delta - depth * r;
                // Warm the law at a nearby compression first, as an equilibrium would.
                law.force(slot, x + 1e-4);
                let s1 = law.input_sensitivity(slot, x);
                let s2 = law.input_sensitivity(slot, x);
                assert_eq!(s1, s2);
                let f = |v: f64| a.state(v, x).unwrap().force;
                let d = |v: f64| a.free_deflection(v).unwrap();
                let h = (u + DU) - (u - DU);
                let fd = (f(u + DU) - f(u - DU)) / h;
                let dd = (d(u + DU) - d(u - DU)) / h;
                let rel = ((s1.force - fd) / fd).abs();
                eprintln!(
                    "{name} {} D/R {depth}: dF/du {} vs {fd}, {rel:e}",
                    slot.name(),
                    s1.force
                );
                assert!(rel < 1e-6, "{name} {}: {rel:e}", slot.name());
                assert_eq!(s1.free_deflection, dd);
            }
        });
    }
}
