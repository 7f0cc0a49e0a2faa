//! The membranes as springs within one try of the anatomy-membrane loop solved across the FMU
//! boundary (`Anatomy.fmu`): each membrane reports its force `F_e` and stiffness `k_e` at the
//! compression `x_e` it was evaluated at ([`Tangent`]), and the try takes it as the power spring
//! `F(x) = F_e (x / x_e)^n` through that point with that slope ([`PowerSpring`]), trusted within
//! [`TRUST_BAND`] of `x_e` and walled off by a stiff penalty beyond. [`TangentLaw`] is the eight
//! of them as the [`ActuatorLaw`] and [`ActuatorEnergy`] that [`crate::equilibrium::Problem`]
//! minimises. Data flow: membrane outputs -> `[Tangent; 8]` -> [`TangentLaw::new`] (with the
//! springs kept from earlier steps) -> `Problem::minimise` -> the try's compressions. Named for
//! what it models (a membrane's force inside a try), not for the FMU that uses it; why a power
//! law and why the band: `docs/coupling.md`.

use serde::{Deserialize, Serialize};

use crate::actuator::{
    Actuator, ActuatorLaw, InputSensitivity, COUNT, MIN_STIFFNESS, SIDE_PRELOAD,
};
use crate::equilibrium::ActuatorEnergy;

/// Half-width of the band of compressions around the evaluated one, `x_e +- TRUST_BAND`, m, in
/// which a try trusts its spring model of a membrane ([`TangentLaw`]): beyond it the try's
/// potential adds the penalty `K_wall (|x - x_e| - TRUST_BAND)^2 / 2`
/// ([`TangentLaw::plate_stiffness`]), so one try moves no compression much more than this and
/// the next try re-evaluates the membrane there. Zero inside the band, so the loop's fixed
/// point (every compression at its `x_e`) is unchanged. 3 mm: see `docs/coupling.md` (the
/// 1.1-neck patient of Eq. 7-40 at the nominal Eq. 7-38 input). No thesis number.
pub const TRUST_BAND: f64 = 3e-3;

/// One membrane as its FMU reported it: force and stiffness at the compression it was
/// evaluated at, and its free inflation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tangent {
    pub force: f64,
    pub stiffness: f64,
    pub free_deflection: f64,
    /// Curvature `kappa = 1/R0` of the free-inflation sphere (Eq. 5-9), 1/m; 0 when flat.
    pub sphere_curvature: f64,
    pub evaluated_compression: f64,
}

/// The spring of one actuator inside a try: a power law through the evaluated point,
/// `F(x) = F_e (x / x_e)^n` for `x > 0` (0 otherwise), `n = max(k_e x_e / F_e, 1)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PowerSpring {
    /// Force at `reference`, N.
    pub force: f64,
    /// Compression `x_e` of the reference point, m.
    pub reference: f64,
    /// Exponent `n >= 1`.
    pub exponent: f64,
}

impl PowerSpring {
    /// The power law with force `F_e` and slope `k_e` at `x_e` (`k_e x_e / F_e < 1` gives the
    /// straight line through the origin and the point); `None` without a contact force.
    pub fn through(t: &Tangent) -> Option<Self> {
        let (f, k, x) = (t.force, t.stiffness, t.evaluated_compression);
        (x > 0.0 && f > 0.0).then(|| PowerSpring {
            force: f,
            reference: x,
            exponent: (k * x / f).max(1.0),
        })
    }

    /// The stand-in before a membrane has reported a contact force: the Section 5-4-2 design
    /// point, 15 N preload at the minimum stiffness 7.75 kN/m, with exponent 4 (the Table 5-7
    /// membranes near their working point have `k x / F` = 3 to 6.5: no-slip tables, u = 0.4
    /// to 0.9, x = 5 to 9 mm). It only shapes the iteration: a loop's fixed point has every
    /// membrane evaluated at its own compression.
    pub fn stand_in() -> Self {
        let exponent = 4.0;
        PowerSpring {
            force: SIDE_PRELOAD,
            reference: exponent * SIDE_PRELOAD / MIN_STIFFNESS,
            exponent,
        }
    }

    /// Force at compression `x`, N.
    pub fn force(&self, x: f64) -> f64 {
        if x <= 0.0 {
            0.0
        } else {
            self.force * (x / self.reference).powf(self.exponent)
        }
    }

    /// Stiffness `dF/dx` at compression `x`, N/m.
    pub fn stiffness(&self, x: f64) -> f64 {
        if x <= 0.0 {
            0.0
        } else {
            self.exponent * self.force(x) / x
        }
    }

    /// Energy `int_0^x F`, J.
    pub fn energy(&self, x: f64) -> f64 {
        if x <= 0.0 {
            0.0
        } else {
            self.force(x) * x / (self.exponent + 1.0)
        }
    }
}

/// The eight membranes inside one try of the master's loop, as an [`ActuatorLaw`]: each a
/// [`PowerSpring`] through the force and stiffness its FMU reported. Where the membrane reported
/// no contact force (evaluated at `x_e = 0`, where a membrane has `F = k = 0`), the spring kept
/// from the last step in which that membrane was in contact (`prior`) stands in, so that an
/// actuator which lost contact in one try still pushes in the next; without one,
/// [`PowerSpring::stand_in`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TangentLaw {
    pub tangent: [Tangent; COUNT],
    pub spring: [Option<PowerSpring>; COUNT],
    /// Stiffness `K_p` of the base plates behind the membranes, N/m, which is also the
    /// stiffness of the trust band's walls (stiff against any membrane of Table 5-7): the
    /// Membrane FMU's penalty stiffness, given by the face (this crate does not know the
    /// membrane model).
    pub plate_stiffness: f64,
}

impl TangentLaw {
    /// The law for the membrane inputs `tangent`, with the springs `prior` where a membrane
    /// reports no contact force (and [`PowerSpring::stand_in`] where there is no prior), on
    /// base plates of stiffness `plate_stiffness` (N/m).
    pub fn new(
        tangent: [Tangent; COUNT],
        prior: &[Option<PowerSpring>; COUNT],
        plate_stiffness: f64,
    ) -> Self {
        let spring = std::array::from_fn(|i| {
            Some(
                PowerSpring::through(&tangent[i])
                    .or(prior[i])
                    .unwrap_or_else(PowerSpring::stand_in),
            )
        });
        TangentLaw {
            tangent,
            spring,
            plate_stiffness,
        }
    }

    /// How far `x` lies outside the trusted band `[x_e - TRUST_BAND, x_e + TRUST_BAND]` of
    /// actuator `i` (positive above, negative below, 0 inside). No band for a membrane
    /// evaluated out of contact (`x_e = 0`): it reported no tangent to trust (its spring is
    /// the prior or the stand-in), and it may be out of contact by any distance at a fixed
    /// point (the FMU outputs compression 0 for a gap). No lower wall where
    /// `x_e - TRUST_BAND <= 0` either: it would pull the head towards a membrane that has left
    /// contact.
    fn outside(&self, i: usize, x: f64) -> f64 {
        let e = self.tangent[i].evaluated_compression;
        if e <= 0.0 {
            0.0
        } else if x > e + TRUST_BAND {
            x - e - TRUST_BAND
        } else if e > TRUST_BAND && x < e - TRUST_BAND {
            x - e + TRUST_BAND
        } else {
            0.0
        }
    }
}

impl ActuatorLaw for TangentLaw {
    fn force(&self, a: Actuator, x: f64) -> f64 {
        let i = a.index();
        let spring = match &self.spring[i] {
            Some(s) => s.force(x),
            None => self.tangent[i].stiffness * x.max(0.0),
        };
        spring + self.plate_stiffness * self.outside(i, x)
    }
    fn stiffness(&self, a: Actuator, x: f64) -> f64 {
        let i = a.index();
        let spring = match &self.spring[i] {
            Some(s) => s.stiffness(x),
            None if x > 0.0 => self.tangent[i].stiffness,
            None => 0.0,
        };
        spring
            + if self.outside(i, x) != 0.0 {
                self.plate_stiffness
            } else {
                0.0
            }
    }
    fn free_deflection(&self, a: Actuator) -> f64 {
        self.tangent[a.index()].free_deflection
    }
    fn sphere_curvature(&self, a: Actuator) -> f64 {
        self.tangent[a.index()].sphere_curvature
    }
    fn input_sensitivity(&self, _a: Actuator, _x: f64) -> InputSensitivity {
        // The membranes own the piston inputs, not this law.
        InputSensitivity::default()
    }
    fn base_plate_stiffness(&self, _a: Actuator) -> Option<f64> {
        // The head may rest on a base plate (the membrane pressed flat against it), the plane
        // behind the membrane; the caller evaluates the membrane itself at most at x = delta,
        // so that the membrane model's own plate term is not counted twice.
        Some(self.plate_stiffness)
    }
}

impl ActuatorEnergy for TangentLaw {
    fn energy(&self, a: Actuator, x: f64) -> f64 {
        let i = a.index();
        let spring = match &self.spring[i] {
            Some(s) => s.energy(x),
            None => 0.5 * self.tangent[i].stiffness * x.max(0.0).powi(2),
        };
        spring + 0.5 * self.plate_stiffness * self.outside(i, x).powi(2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Stiffness of the tests' base plates, N/m (the membrane model's value, 1e6 N/m).
    const PLATE: f64 = 1e6;

    #[test]
    fn power_spring_matches_the_reported_tangent_and_derives_from_its_energy() {
        // Expected: F(x_e) = F_e and dF/dx(x_e) = k_e (the tangent the membrane reported; it
        // makes the loop's fixed point the equilibrium with the true law, and Newton-like near
        // it); k = dF/dx and F = dU/dx by central differences (h = 1e-9 m).
        let cases = [
            // (F_e, k_e, x_e): Table 5-7 membranes near their working point (n = 4.2, 5.4) and
            // a softening tangent (k x / F < 1: the straight line through the origin).
            (18.1, 10.7e3, 7.16e-3),
            (116.1, 66.8e3, 9.39e-3),
            (10.0, 500.0, 5e-3),
        ];
        for (f, k, x) in cases {
            let t = Tangent {
                force: f,
                stiffness: k,
                free_deflection: 0.017,
                sphere_curvature: 1.0 / 0.054,
                evaluated_compression: x,
            };
            let s = PowerSpring::through(&t).unwrap();
            assert!((s.force(x) - f).abs() < 1e-12 * f);
            if k * x >= f {
                assert!((s.stiffness(x) - k).abs() < 1e-9 * k);
            } else {
                assert!((s.stiffness(x) - f / x).abs() < 1e-9 * k);
            }
            let h = 1e-9;
            for xi in [0.3 * x, x, 2.0 * x] {
                let dk = (s.force(xi + h) - s.force(xi - h)) / (2.0 * h);
                let du = (s.energy(xi + h) - s.energy(xi - h)) / (2.0 * h);
                assert!(
                    (dk - s.stiffness(xi)).abs() < 1e-5 * s.stiffness(xi),
                    "{dk}"
                );
                assert!((du - s.force(xi)).abs() < 1e-5 * s.force(xi), "{du}");
            }
            assert_eq!(s.force(0.0), 0.0);
            assert_eq!(s.energy(-1e-3), 0.0);
        }
        // No contact force reported (x_e = 0, where a membrane has F = k = 0): no spring of its
        // own; the law falls back on the prior, then on the stand-in.
        let none = Tangent {
            force: 0.0,
            stiffness: 0.0,
            free_deflection: 0.017,
            sphere_curvature: 1.0 / 0.054,
            evaluated_compression: 0.0,
        };
        assert!(PowerSpring::through(&none).is_none());
        let law = TangentLaw::new([none; COUNT], &[None; COUNT], PLATE);
        assert_eq!(law.spring[0], Some(PowerSpring::stand_in()));
        // The stand-in is the Section 5-4-2 design point: 15 N at 7.75 kN/m.
        let s = PowerSpring::stand_in();
        assert!((s.force(s.reference) - 15.0).abs() < 1e-12);
        assert!((s.stiffness(s.reference) - 7.75e3).abs() < 1e-9);
    }

    #[test]
    fn the_trust_band_walls_are_zero_inside_and_derive_from_their_energy() {
        // Expected: inside x_e +- TRUST_BAND the law is the power spring alone; beyond the
        // upper wall the force gains K_p (x - x_e - TRUST_BAND), the stiffness K_p, and the
        // energy's derivative is the force; no wall for a membrane evaluated at x_e = 0.
        let t = Tangent {
            force: 18.1,
            stiffness: 10.7e3,
            free_deflection: 0.017,
            sphere_curvature: 1.0 / 0.054,
            evaluated_compression: 7.16e-3,
        };
        let law = TangentLaw::new([t; COUNT], &[None; COUNT], PLATE);
        let s = PowerSpring::through(&t).unwrap();
        let a = Actuator::ALL[0];
        for x in [
            t.evaluated_compression - 2e-3,
            t.evaluated_compression + 2e-3,
        ] {
            assert_eq!(law.force(a, x), s.force(x));
            assert_eq!(law.stiffness(a, x), s.stiffness(x));
        }
        let x = t.evaluated_compression + TRUST_BAND + 1e-4;
        assert!((law.force(a, x) - s.force(x) - PLATE * 1e-4).abs() < 1e-9);
        assert_eq!(law.stiffness(a, x), s.stiffness(x) + PLATE);
        let h = 1e-9;
        let du = (law.energy(a, x + h) - law.energy(a, x - h)) / (2.0 * h);
        assert!(
            (du - law.force(a, x)).abs() < 1e-5 * law.force(a, x),
            "{du}"
        );
        let off = TangentLaw::new(
            [Tangent {
                evaluated_compression: 0.0,
                force: 0.0,
                stiffness: 0.0,
                ..t
            }; COUNT],
            &[None; COUNT],
            PLATE,
        );
        assert_eq!(off.outside(0, 0.02), 0.0);
        assert_eq!(law.base_plate_stiffness(a), Some(PLATE));
    }
}
