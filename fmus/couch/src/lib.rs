//! The treatment couch: a 6-DOF (or 4-DOF) positioner that executes a commanded pose,
//! `p^c_{k+1} = u^c_k` (Eq. 7-4) plus the execution error of Eqs. (7-31), (7-33) (Table 3-1),
//! within a travel range per axis (Section 2-4-3).
//!
//! Data flow per correction iteration:
//! `command` -> [`Couch::limit`] (travel range, missing axes held at 0, saturation flags) ->
//! [`Couch::execute`] adds the execution error drawn from the couch's own seeded generator ->
//! achieved pose. Pose convention (yaw, pitch, roll on the axes of Fig. 6-2), the 4-DOF variant
//! and why the error is added component-wise: `docs/couch.md`.

#![forbid(unsafe_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// A pose `[rx, ry, rz, tx, ty, tz]` in rad and m (Eq. 6-8, frame of Fig. 6-2).
pub use common::Pose;

/// Names of the six pose components, in order, as used in messages and FMU variables.
pub const AXES: [&str; 6] = ["rx", "ry", "rz", "tx", "ty", "tz"];

/// Index of the pitch axis (rotation about x, LR) in a [`Pose`].
pub const PITCH: usize = 0;
/// Index of the roll axis (rotation about y, CC) in a [`Pose`].
pub const ROLL: usize = 1;
/// Index of the yaw axis (rotation about z, AP: the vertical for a supine patient).
pub const YAW: usize = 2;

/// ChaCha stream of the couch's generator. Keeps the couch's noise independent of any other
/// model seeded with the same number (the X-ray model uses another stream).
const RNG_STREAM: u64 = 0x636f_7563_6800; // "couch"

/// Couch execution error, 1D standard deviation of a rotation: 0.05 deg (Table 3-1, Eq. 7-33).
pub const DEFAULT_SIGMA_ROTATION: f64 = 0.05_f64.to_radians();
/// Couch execution error, 1D standard deviation of a translation: 0.1 mm (Table 3-1, Eq. 7-33).
pub const DEFAULT_SIGMA_TRANSLATION: f64 = 0.1e-3;
/// Default travel range of each rotation axis: +-3 deg. Not from the thesis, which only asks
/// that rotational corrections stay small (< 4.4 deg are not perceived as uncomfortable, Section
/// 2-4-3); +-3 deg is the pitch/roll range typical of 6-DOF couch tops.
pub const DEFAULT_LIMIT_ROTATION: f64 = 3.0_f64.to_radians();
/// Default travel range of each translation axis: +-50 mm, i.e. more than three times the 15 mm
/// capture range of the registration (Section 7-2-2), so a registered error is always reachable.
pub const DEFAULT_LIMIT_TRANSLATION: f64 = 50e-3;

/// The degrees of freedom of the couch (Section 2-4-3: "four or six DOF corrections").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Dof {
    /// Three translations and three rotations.
    Six,
    /// Three translations and the yaw `rz`; pitch `rx` and roll `ry` are held at 0.
    Four,
}

impl Dof {
    /// From the number of degrees of freedom, 4 or 6.
    pub fn from_count(n: i32) -> Result<Self, CouchError> {
        match n {
            6 => Ok(Dof::Six),
            4 => Ok(Dof::Four),
            other => Err(CouchError::Dof(other)),
        }
    }

    /// The number of degrees of freedom.
    pub fn count(self) -> i32 {
        match self {
            Dof::Six => 6,
            Dof::Four => 4,
        }
    }

    /// Whether the couch can move along/about axis `i` of a [`Pose`].
    pub fn has_axis(self, i: usize) -> bool {
        match self {
            Dof::Six => i < 6,
            Dof::Four => i < 6 && i != PITCH && i != ROLL,
        }
    }
}

/// What is wrong with a couch's settings or command.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CouchError {
    #[error("dof = {0}: a couch has 4 or 6 degrees of freedom")]
    Dof(i32),
    #[error("execution error sigma of axis {axis} is {value}: it must be finite and >= 0")]
    Sigma { axis: &'static str, value: f64 },
    #[error("travel limit of axis {axis} is {value}: it must be finite and > 0")]
    Limit { axis: &'static str, value: f64 },
    #[error("command of axis {axis} is {value}: it must be finite")]
    Command { axis: &'static str, value: f64 },
}

/// The couch's parameters. `Default` is the thesis' couch (Table 3-1) with +-3 deg, +-50 mm travel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CouchSettings {
    pub dof: Dof,
    /// Half travel range per axis (the couch reaches `-limit..=limit`), rad and m.
    pub limit: Pose,
    /// Standard deviation of the execution error per axis, rad and m (Q_couch, Eq. 7-33).
    pub sigma: Pose,
}

impl Default for CouchSettings {
    fn default() -> Self {
        let (r, t) = (DEFAULT_LIMIT_ROTATION, DEFAULT_LIMIT_TRANSLATION);
        let (sr, st) = (DEFAULT_SIGMA_ROTATION, DEFAULT_SIGMA_TRANSLATION);
        CouchSettings {
            dof: Dof::Six,
            limit: Pose::new(r, r, r, t, t, t),
            sigma: Pose::new(sr, sr, sr, st, st, st),
        }
    }
}

impl CouchSettings {
    /// Checks every limit (> 0) and sigma (>= 0); the first offending axis is named.
    pub fn validate(&self) -> Result<(), CouchError> {
        for (i, axis) in AXES.iter().enumerate() {
            let l = self.limit[i];
            if !(l.is_finite() && l > 0.0) {
                return Err(CouchError::Limit { axis, value: l });
            }
            let s = self.sigma[i];
            if !(s.is_finite() && s >= 0.0) {
                return Err(CouchError::Sigma { axis, value: s });
            }
        }
        Ok(())
    }
}

/// A command after the travel range and the missing axes were applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limited {
    /// The pose the couch will aim for.
    pub pose: Pose,
    /// Per axis: the command was outside the travel range, or nonzero on a missing axis.
    pub saturated_axes: [bool; 6],
}

impl Limited {
    /// Whether any axis was limited.
    pub fn saturated(&self) -> bool {
        self.saturated_axes.iter().any(|&s| s)
    }
}

/// The outcome of one executed command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Execution {
    /// The command after limiting, without execution error.
    pub limited: Limited,
    /// The pose the couch actually reached: `limited.pose + v`, `v ~ N(0, Q_couch)` (Eq. 7-31).
    pub achieved: Pose,
}

/// A couch with its own seeded random generator. `Serialize` captures the generator's exact
/// position, so a restored couch continues the identical error stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Couch {
    settings: CouchSettings,
    rng: ChaCha8Rng,
}

impl Couch {
    /// A couch with validated `settings` whose execution errors are drawn from `seed`.
    pub fn new(settings: CouchSettings, seed: u64) -> Result<Self, CouchError> {
        settings.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(RNG_STREAM);
        Ok(Couch { settings, rng })
    }

    pub fn settings(&self) -> &CouchSettings {
        &self.settings
    }

    /// Applies the travel range and the missing axes to `command`; no noise, no state change.
    /// Each axis is clamped to `[-limit, limit]`; on an axis the couch does not have, the pose is
    /// held at 0 and any nonzero command counts as saturation.
    pub fn limit(&self, command: &Pose) -> Result<Limited, CouchError> {
        let mut pose = Pose::zeros();
        let mut saturated_axes = [false; 6];
        for (i, axis) in AXES.iter().enumerate() {
            let c = command[i];
            if !c.is_finite() {
                return Err(CouchError::Command { axis, value: c });
            }
            if !self.settings.dof.has_axis(i) {
                saturated_axes[i] = c != 0.0;
                continue;
            }
            let l = self.settings.limit[i];
            pose[i] = c.clamp(-l, l);
            saturated_axes[i] = pose[i] != c;
        }
        Ok(Limited {
            pose,
            saturated_axes,
        })
    }

    /// Executes `command`: limits it and adds the execution error (Eqs. 7-4, 7-31).
    ///
    /// Six standard normal deviates are drawn per call, always, in the order rx, ry, rz, tx,
    /// ty, tz, even for a sigma of 0 or a missing axis, so that the stream of one axis does not
    /// shift when another axis' parameters change. A missing axis of a 4-DOF couch gets no error:
    /// it is not actuated, so it does not move at all.
    pub fn execute(&mut self, command: &Pose) -> Result<Execution, CouchError> {
        let limited = self.limit(command)?;
        let mut achieved = limited.pose;
        for i in 0..6 {
            let z: f64 = self.rng.sample(StandardNormal);
            if self.settings.dof.has_axis(i) {
                achieved[i] += self.settings.sigma[i] * z;
            }
        }
        Ok(Execution { limited, achieved })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use common::{assert_normal, chi2_quantile, DEG};

    /// Two-sided z bound used by the statistical tests: P(|N(0,1)| > 4) = 6.3e-5, so a correct
    /// implementation fails a single check with that probability for a random seed (the seeds
    /// here are fixed, so the tests are deterministic); a sigma that is wrong by the ~3 % the
    /// band allows at n = 20000 or more fails.
    const Z: f64 = 4.0;
    const N: usize = 20_000;

    #[test]
    fn wilson_hilferty_matches_tabulated_quantile() {
        // Tabulated chi2(100) 99.9 % quantile: 149.449 (z = 3.0902). Checks the helper itself.
        let q = chi2_quantile(100.0, 3.0902);
        assert!((q - 149.449).abs() < 0.1, "{q}");
    }

    #[test]
    fn defaults_are_table_3_1_and_travel_range() {
        let s = CouchSettings::default();
        // Table 3-1: sigma_couch = 0.05 deg and 0.1 mm.
        assert!((s.sigma[0] - 0.05 * DEG).abs() < 1e-15);
        assert!((s.sigma[5] - 0.1e-3).abs() < 1e-15);
        // Brief: +-3 deg, +-50 mm.
        assert!((s.limit[2] - 3.0 * DEG).abs() < 1e-15);
        assert!((s.limit[3] - 0.05).abs() < 1e-15);
        assert_eq!(s.dof, Dof::Six);
    }

    #[test]
    fn command_inside_range_is_not_limited() {
        let c = Couch::new(CouchSettings::default(), 1).unwrap();
        let cmd = Pose::new(1.0 * DEG, -2.0 * DEG, 2.9 * DEG, 0.01, -0.049, 0.0);
        let l = c.limit(&cmd).unwrap();
        assert_eq!(l.pose, cmd);
        assert!(!l.saturated());
    }

    #[test]
    fn command_outside_range_is_clamped_per_axis_and_flagged() {
        let c = Couch::new(CouchSettings::default(), 1).unwrap();
        let cmd = Pose::new(4.0 * DEG, 0.0, -10.0 * DEG, 0.0, 0.2, -0.06);
        let l = c.limit(&cmd).unwrap();
        let expect = Pose::new(3.0 * DEG, 0.0, -3.0 * DEG, 0.0, 0.05, -0.05);
        assert_eq!(l.pose, expect);
        assert_eq!(l.saturated_axes, [true, false, true, false, true, true]);
        assert!(l.saturated());
        // Exactly on the limit is reachable, not saturated.
        let edge = Pose::new(0.0, 0.0, 0.0, c.settings().limit[3], 0.0, 0.0);
        assert!(!c.limit(&edge).unwrap().saturated());
    }

    #[test]
    fn limits_differ_per_axis() {
        let mut s = CouchSettings::default();
        s.limit[4] = 0.2; // a long CC travel
        let c = Couch::new(s, 1).unwrap();
        let l = c.limit(&Pose::new(0.0, 0.0, 0.0, 0.1, 0.1, 0.0)).unwrap();
        assert_eq!(l.pose[3], 0.05);
        assert_eq!(l.pose[4], 0.1);
        assert_eq!(l.saturated_axes, [false, false, false, true, false, false]);
    }

    #[test]
    fn execution_without_noise_is_the_limited_command() {
        let s = CouchSettings {
            sigma: Pose::zeros(),
            ..Default::default()
        };
        let mut c = Couch::new(s, 3).unwrap();
        let cmd = Pose::new(5.0 * DEG, 0.0, 0.0, 0.01, 0.0, 0.0);
        let e = c.execute(&cmd).unwrap();
        assert_eq!(e.achieved, e.limited.pose);
        assert_eq!(e.achieved[0], 3.0 * DEG);
    }

    #[test]
    fn execution_error_has_table_3_1_statistics() {
        let mut c = Couch::new(CouchSettings::default(), 2024).unwrap();
        let cmd = Pose::new(1.0 * DEG, -DEG, 0.5 * DEG, 0.01, 0.02, -0.03);
        let mut err: Vec<Vec<f64>> = (0..6).map(|_| Vec::with_capacity(N)).collect();
        for _ in 0..N {
            let e = c.execute(&cmd).unwrap();
            for i in 0..6 {
                err[i].push(e.achieved[i] - cmd[i]);
            }
        }
        for i in 0..6 {
            let sigma = if i < 3 { 0.05 * DEG } else { 0.1e-3 }; // Table 3-1
            assert_normal(&err[i], sigma, Z, AXES[i]);
        }
        // Axes must be independent (Q_couch is diagonal, Eq. 7-33): the sample correlation of
        // independent normals has sd ~ 1/sqrt(n).
        for i in 0..6 {
            for j in (i + 1)..6 {
                let r = correlation(&err[i], &err[j]);
                assert!(
                    r.abs() < Z / (N as f64).sqrt(),
                    "corr({}, {}) = {r}",
                    AXES[i],
                    AXES[j]
                );
            }
        }
    }

    fn correlation(a: &[f64], b: &[f64]) -> f64 {
        let n = a.len() as f64;
        let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
        let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
        let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
        let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
        cov / (va * vb).sqrt()
    }

    #[test]
    fn same_seed_same_stream_other_seed_other_stream() {
        let cmd = Pose::new(0.0, 0.0, 0.0, 0.01, 0.0, 0.0);
        let run = |seed| {
            let mut c = Couch::new(CouchSettings::default(), seed).unwrap();
            (0..50)
                .map(|_| c.execute(&cmd).unwrap().achieved)
                .collect::<Vec<_>>()
        };
        let (a, b, c) = (run(7), run(7), run(8));
        // Bit-identical, not approximately equal.
        assert!(a.iter().zip(&b).all(|(x, y)| x
            .iter()
            .zip(y.iter())
            .all(|(p, q)| p.to_bits() == q.to_bits())));
        assert_ne!(a, c);
    }

    #[test]
    fn stream_of_an_axis_does_not_shift_when_another_sigma_is_zero() {
        let cmd = Pose::zeros();
        let mut a = Couch::new(CouchSettings::default(), 11).unwrap();
        let mut s = CouchSettings::default();
        s.sigma[0] = 0.0;
        s.sigma[1] = 0.0;
        let mut b = Couch::new(s, 11).unwrap();
        for _ in 0..20 {
            let (ea, eb) = (a.execute(&cmd).unwrap(), b.execute(&cmd).unwrap());
            assert_eq!(eb.achieved[0], 0.0);
            assert_eq!(
                ea.achieved.fixed_rows::<4>(2),
                eb.achieved.fixed_rows::<4>(2)
            );
        }
    }

    #[test]
    fn serde_round_trip_resumes_the_identical_stream() {
        let cmd = Pose::new(0.5 * DEG, 0.0, 0.0, 0.0, 0.01, 0.0);
        let mut c = Couch::new(CouchSettings::default(), 42).unwrap();
        for _ in 0..13 {
            c.execute(&cmd).unwrap();
        }
        let bytes = postcard::to_allocvec(&c).unwrap();
        let mut restored: Couch = postcard::from_bytes(&bytes).unwrap();
        assert_eq!(restored, c);
        for _ in 0..100 {
            assert_eq!(restored.execute(&cmd).unwrap(), c.execute(&cmd).unwrap());
        }
    }

    #[test]
    fn four_dof_holds_pitch_and_roll_at_zero() {
        let s = CouchSettings {
            dof: Dof::Four,
            ..Default::default()
        };
        let mut c = Couch::new(s, 5).unwrap();
        // Yaw and translations are available: nothing saturates.
        let ok = Pose::new(0.0, 0.0, 1.0 * DEG, 0.01, 0.02, 0.03);
        let l = c.limit(&ok).unwrap();
        assert!(!l.saturated());
        assert_eq!(l.pose, ok);
        // Pitch (rx, about LR) and roll (ry, about CC) requested: held at 0 and flagged.
        let tilt = Pose::new(1.0 * DEG, -0.5 * DEG, 1.0 * DEG, 0.0, 0.0, 0.0);
        for _ in 0..100 {
            let e = c.execute(&tilt).unwrap();
            assert_eq!(
                e.limited.saturated_axes,
                [true, true, false, false, false, false]
            );
            assert_eq!(e.achieved[PITCH], 0.0);
            assert_eq!(e.achieved[ROLL], 0.0);
            assert_ne!(e.achieved[YAW], 1.0 * DEG); // yaw still gets its execution error
        }
    }

    #[test]
    fn four_dof_draws_the_same_stream_as_six_dof() {
        // Switching dof must not shift the translation/yaw errors (fixed draw order).
        let cmd = Pose::new(0.0, 0.0, 0.0, 0.01, 0.0, 0.0);
        let mut six = Couch::new(CouchSettings::default(), 9).unwrap();
        let mut four = Couch::new(
            CouchSettings {
                dof: Dof::Four,
                ..Default::default()
            },
            9,
        )
        .unwrap();
        for _ in 0..20 {
            let (a, b) = (six.execute(&cmd).unwrap(), four.execute(&cmd).unwrap());
            assert_eq!(a.achieved.fixed_rows::<4>(2), b.achieved.fixed_rows::<4>(2));
        }
    }

    #[test]
    fn bad_settings_are_refused_naming_the_axis() {
        assert_eq!(Dof::from_count(5), Err(CouchError::Dof(5)));
        assert_eq!(Dof::from_count(4).unwrap().count(), 4);
        let mut s = CouchSettings::default();
        s.sigma[4] = -1e-4;
        let e = Couch::new(s, 1).unwrap_err();
        assert_eq!(
            e,
            CouchError::Sigma {
                axis: "ty",
                value: -1e-4
            }
        );
        let mut s = CouchSettings::default();
        s.limit[1] = 0.0;
        let e = Couch::new(s, 1).unwrap_err();
        assert!(e.to_string().contains("ry"), "{e}");
        let c = Couch::new(CouchSettings::default(), 1).unwrap();
        assert!(matches!(
            c.limit(&Pose::repeat(f64::NAN)),
            Err(CouchError::Command { axis: "rx", .. })
        ));
    }
}
