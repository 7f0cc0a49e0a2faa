//! Stereoscopic X-ray imaging with 3D-2D registration: the measurement of the ROI poses,
//! `z_k = O_k y_k + w_k` (Section 7-2-2, Eqs. 7-12, 7-34, Table 3-1), an ROI dropped when outside
//! the capture range or dropped out; dose and time are accumulated (Sections 2-4-2, 7-1).
//!
//! Data flow per measurement: true ROI poses -> per ROI, in the order body, C5, C2, skull:
//! six normal deviates and one uniform deviate are drawn (always, see [`XRay::measure`]) ->
//! enabled? inside the capture range? not dropped out? -> [`Registration`] -> dose and time
//! accumulated. The noise, the failure rules and the misalignment's definition: `docs/xray.md`.

#![forbid(unsafe_code)]

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// A pose `[rx, ry, rz, tx, ty, tz]` in rad and m (Eq. 6-8, frame of Fig. 6-2).
pub use common::Pose;

/// Names of the six pose components, in order.
pub const AXES: [&str; 6] = ["rx", "ry", "rz", "tx", "ty", "tz"];

/// ChaCha stream of the X-ray generator; differs from the couch's so that equal seeds do not
/// give correlated couch and registration errors.
const RNG_STREAM: u64 = 0x7872_6179; // "xray"

/// Registration noise, 1D standard deviation of a rotation: 0.3 deg (Table 3-1, Eq. 7-34).
pub const DEFAULT_SIGMA_ROTATION: f64 = 0.3_f64.to_radians();
/// Registration noise, 1D standard deviation of a translation: 0.4 mm (Table 3-1, Eq. 7-34).
pub const DEFAULT_SIGMA_TRANSLATION: f64 = 0.4e-3;
/// Capture range of the 3D-2D registration: 15 mm [35] (Section 7-2-2).
pub const DEFAULT_CAPTURE_RANGE: f64 = 15e-3;
/// Imaging dose per image: 0.3 mGy, the upper bound "< 0.3 mGy/image" of [34] (Section 2-4-2).
pub const DEFAULT_DOSE_PER_IMAGE: f64 = 0.3e-3;
/// Registration time per measurement: 60 s. An assumption; the thesis only says the registration
/// "can take up to several minutes" [35] (Sections 2-4-2, 7-1).
pub const DEFAULT_REGISTRATION_DURATION: f64 = 60.0;
/// A stereoscopic measurement is two orthogonal projections (Section 2-4-2).
pub const IMAGES_PER_MEASUREMENT: u32 = 2;

/// The regions of interest the thesis registers (Section 7-5-2, Fig. 7-6), in the fixed order of
/// the random draws and of the FMU variables.
pub use common::Roi;

/// What is wrong with the X-ray settings or the true poses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum XRayError {
    #[error("registration noise sigma of axis {axis} is {value}: it must be finite and >= 0")]
    Sigma { axis: &'static str, value: f64 },
    #[error("capture range is {0} m: it must be finite and > 0")]
    CaptureRange(f64),
    #[error("dropout probability of ROI {roi} is {value}: it must lie in [0, 1]")]
    Dropout { roi: &'static str, value: f64 },
    #[error("reference translation of ROI {roi} is not finite")]
    Reference { roi: &'static str },
    #[error("dose per image is {0} Gy: it must be finite and >= 0")]
    Dose(f64),
    #[error("registration duration is {0} s: it must be finite and >= 0")]
    Duration(f64),
    #[error("true pose of ROI {roi}, axis {axis}, is {value}: it must be finite")]
    TruePose {
        roi: &'static str,
        axis: &'static str,
        value: f64,
    },
}

/// Per-ROI settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RoiSettings {
    /// Whether this ROI is registered at all (the ROI mask).
    pub enabled: bool,
    /// Probability that the ROI is missing or badly visible on an image, in [0, 1].
    pub dropout: f64,
    /// Translation of the reference pose (m) from which the misalignment is measured.
    pub reference: Vector3<f64>,
}

impl Default for RoiSettings {
    fn default() -> Self {
        RoiSettings {
            enabled: true,
            dropout: 0.0,
            reference: Vector3::zeros(),
        }
    }
}

/// The imaging system's parameters. `Default`: Table 3-1 noise, 15 mm capture range, all four
/// ROIs enabled, no dropout, 0.3 mGy per image, 60 s per registration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct XRaySettings {
    /// Standard deviation of the registration noise per pose axis, rad and m (R_X-ray, Eq. 7-34).
    pub sigma: Pose,
    /// Largest misalignment (m) the registration converges from.
    pub capture_range: f64,
    /// Per ROI, in the order of [`Roi::ALL`].
    pub rois: [RoiSettings; 4],
    /// Dose of one image, Gy.
    pub dose_per_image: f64,
    /// Time one registration takes, s.
    pub registration_duration: f64,
}

impl Default for XRaySettings {
    fn default() -> Self {
        let (r, t) = (DEFAULT_SIGMA_ROTATION, DEFAULT_SIGMA_TRANSLATION);
        XRaySettings {
            sigma: Pose::new(r, r, r, t, t, t),
            capture_range: DEFAULT_CAPTURE_RANGE,
            rois: [RoiSettings::default(); 4],
            dose_per_image: DEFAULT_DOSE_PER_IMAGE,
            registration_duration: DEFAULT_REGISTRATION_DURATION,
        }
    }
}

impl XRaySettings {
    /// Checks every setting; the first offender is named.
    pub fn validate(&self) -> Result<(), XRayError> {
        for (i, axis) in AXES.iter().enumerate() {
            let s = self.sigma[i];
            if !(s.is_finite() && s >= 0.0) {
                return Err(XRayError::Sigma { axis, value: s });
            }
        }
        if !(self.capture_range.is_finite() && self.capture_range > 0.0) {
            return Err(XRayError::CaptureRange(self.capture_range));
        }
        for (roi, s) in Roi::ALL.iter().zip(&self.rois) {
            if !(0.0..=1.0).contains(&s.dropout) {
                return Err(XRayError::Dropout {
                    roi: roi.name(),
                    value: s.dropout,
                });
            }
            if !s.reference.iter().all(|v| v.is_finite()) {
                return Err(XRayError::Reference { roi: roi.name() });
            }
        }
        if !(self.dose_per_image.is_finite() && self.dose_per_image >= 0.0) {
            return Err(XRayError::Dose(self.dose_per_image));
        }
        if !(self.registration_duration.is_finite() && self.registration_duration >= 0.0) {
            return Err(XRayError::Duration(self.registration_duration));
        }
        Ok(())
    }
}

/// The outcome of registering one ROI: a measured pose, or why there is none (the zero rows of
/// `O_k`, Eq. 7-13).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Registration {
    /// Registered: `z = y + w`, `w ~ N(0, R_X-ray)` (Eq. 7-12).
    Registered { pose: Pose },
    /// The registration did not converge: misalignment (m) above the capture range.
    OutsideCaptureRange { misalignment: f64 },
    /// The ROI was missing or badly visible on the image.
    Dropout,
    /// The ROI is not registered (masked off).
    Disabled,
}

impl Registration {
    /// The measured pose, if the registration succeeded.
    pub fn pose(&self) -> Option<Pose> {
        match self {
            Registration::Registered { pose } => Some(*pose),
            _ => None,
        }
    }

    pub fn is_valid(&self) -> bool {
        matches!(self, Registration::Registered { .. })
    }
}

/// One stereoscopic measurement of all ROIs, in the order of [`Roi::ALL`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    pub rois: [Registration; 4],
}

impl Measurement {
    pub fn roi(&self, roi: Roi) -> &Registration {
        &self.rois[roi.index()]
    }
}

/// The imaging system with its seeded generator and its accumulated dose and time.
/// `Serialize` captures the generator's exact position.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct XRay {
    settings: XRaySettings,
    rng: ChaCha8Rng,
    measurements: u32,
}

/// Misalignment of an ROI: `|p - p_ref|`, the translational norm of its pose error relative to
/// the reference pose (see the crate docs for why the rotations drop out).
pub fn misalignment(true_pose: &Pose, reference: &Vector3<f64>) -> f64 {
    (true_pose.fixed_rows::<3>(3) - reference).norm()
}

impl XRay {
    /// An imaging system with validated `settings`, its noise drawn from `seed`.
    pub fn new(settings: XRaySettings, seed: u64) -> Result<Self, XRayError> {
        settings.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(RNG_STREAM);
        Ok(XRay {
            settings,
            rng,
            measurements: 0,
        })
    }

    pub fn settings(&self) -> &XRaySettings {
        &self.settings
    }

    /// Number of measurements taken so far.
    pub fn measurements(&self) -> u32 {
        self.measurements
    }

    /// Accumulated imaging dose, Gy: two images per measurement.
    pub fn dose(&self) -> f64 {
        f64::from(self.measurements * IMAGES_PER_MEASUREMENT) * self.settings.dose_per_image
    }

    /// Accumulated registration time, s.
    pub fn registration_time(&self) -> f64 {
        f64::from(self.measurements) * self.settings.registration_duration
    }

    /// Takes one stereoscopic measurement of the ROIs at their `true_poses` (order of
    /// [`Roi::ALL`]).
    ///
    /// Per ROI, in the order body, C5, C2, skull, six standard normal deviates (rx..tz) and then
    /// one uniform deviate (dropout) are drawn, 28 numbers per measurement, always: also for a
    /// disabled ROI, a zero sigma, or a failed registration. The noise of one ROI therefore does
    /// not depend on the settings or the fate of another. Only measurements draw: a step without
    /// imaging draws nothing, so the k-th measurement has the same noise however many steps
    /// without imaging came before it.
    pub fn measure(&mut self, true_poses: &[Pose; 4]) -> Result<Measurement, XRayError> {
        for (roi, pose) in Roi::ALL.iter().zip(true_poses) {
            for (i, axis) in AXES.iter().enumerate() {
                if !pose[i].is_finite() {
                    return Err(XRayError::TruePose {
                        roi: roi.name(),
                        axis,
                        value: pose[i],
                    });
                }
            }
        }
        let mut rois = [Registration::Disabled; 4];
        for (k, pose) in true_poses.iter().enumerate() {
            let mut noise = Pose::zeros();
            for i in 0..6 {
                let z: f64 = self.rng.sample(StandardNormal);
                noise[i] = self.settings.sigma[i] * z;
            }
            let u: f64 = self.rng.gen(); // uniform on [0, 1)
            let s = &self.settings.rois[k];
            let d = misalignment(pose, &s.reference);
            rois[k] = if !s.enabled {
                Registration::Disabled
            } else if d > self.settings.capture_range {
                Registration::OutsideCaptureRange { misalignment: d }
            } else if u < s.dropout {
                Registration::Dropout
            } else {
                Registration::Registered { pose: pose + noise } // Eq. (7-12)
            };
        }
        self.measurements += 1;
        Ok(Measurement { rois })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use common::{assert_normal, DEG};

    /// Two-sided z bound of the statistical tests: P(|N(0,1)| > 4) = 6.3e-5 per check.
    const Z: f64 = 4.0;
    const N: usize = 20_000;

    /// A set of true poses well inside the capture range.
    fn poses() -> [Pose; 4] {
        [
            Pose::new(0.5 * DEG, 0.0, -DEG, 0.002, -0.003, 0.001),
            Pose::new(0.0, 1.0 * DEG, 0.0, 0.004, 0.0, -0.002),
            Pose::new(-2.0 * DEG, 0.0, 0.3 * DEG, 0.0, 0.005, 0.0),
            Pose::new(1.0 * DEG, 2.0 * DEG, 3.0 * DEG, -0.006, 0.001, 0.003),
        ]
    }

    #[test]
    fn defaults_are_from_the_thesis() {
        let s = XRaySettings::default();
        assert_eq!(s.sigma[0], 0.3 * DEG); // Table 3-1
        assert_eq!(s.sigma[3], 0.4e-3); // Table 3-1
        assert_eq!(s.capture_range, 15e-3); // Section 7-2-2, [35]
        assert_eq!(s.dose_per_image, 0.3e-3); // Section 2-4-2, [34]
        assert!(s.rois.iter().all(|r| r.enabled && r.dropout == 0.0));
    }

    #[test]
    fn registration_noise_has_table_3_1_statistics() {
        let mut x = XRay::new(XRaySettings::default(), 77).unwrap();
        let truth = poses();
        let mut err: Vec<Vec<Vec<f64>>> = (0..4)
            .map(|_| (0..6).map(|_| Vec::with_capacity(N)).collect())
            .collect();
        for _ in 0..N {
            let m = x.measure(&truth).unwrap();
            for k in 0..4 {
                let z = m.rois[k].pose().expect("all ROIs inside the capture range");
                for i in 0..6 {
                    err[k][i].push(z[i] - truth[k][i]);
                }
            }
        }
        for (k, roi) in Roi::ALL.iter().enumerate() {
            for i in 0..6 {
                let sigma = if i < 3 { 0.3 * DEG } else { 0.4e-3 }; // Table 3-1, Eq. (7-34)
                assert_normal(&err[k][i], sigma, Z, &format!("{} {}", roi.name(), AXES[i]));
            }
        }
    }

    #[test]
    fn capture_range_decides_on_the_translation_norm_from_the_reference() {
        let mut s = XRaySettings::default();
        s.rois[Roi::C2.index()].reference = Vector3::new(0.0, 0.010, 0.0);
        let mut x = XRay::new(s, 1).unwrap();
        let mut t = [Pose::zeros(); 4];
        // Body: 15 mm in CC, exactly the capture range: still registered.
        t[0] = Pose::new(0.0, 0.0, 0.0, 0.0, 0.015, 0.0);
        // C5: |(9, 12, 0.1)| mm = 15.0003 mm: outside.
        t[1] = Pose::new(0.0, 0.0, 0.0, 0.009, 0.012, 0.0001);
        // C2: 20 mm in CC but its reference is at 10 mm: 10 mm misaligned, registered.
        t[2] = Pose::new(0.0, 0.0, 0.0, 0.0, 0.020, 0.0);
        // Skull: 40 deg rotation, no translation: rotations do not count.
        t[3] = Pose::new(40.0 * DEG, 0.0, 0.0, 0.0, 0.0, 0.0);
        let m = x.measure(&t).unwrap();
        assert!(m.roi(Roi::Body).is_valid());
        match m.roi(Roi::C5) {
            Registration::OutsideCaptureRange { misalignment } => {
                assert!(
                    (misalignment - (0.009f64.powi(2) + 0.012f64.powi(2) + 1e-8).sqrt()).abs()
                        < 1e-15
                )
            }
            other => panic!("C5 should be outside the capture range, is {other:?}"),
        }
        assert!(m.roi(Roi::C2).is_valid());
        assert!(m.roi(Roi::Skull).is_valid());
    }

    #[test]
    fn dropout_rate_is_within_the_binomial_band() {
        let p = [0.0, 0.1, 0.5, 1.0];
        let mut s = XRaySettings::default();
        for (roi, p) in s.rois.iter_mut().zip(p) {
            roi.dropout = p;
        }
        let mut x = XRay::new(s, 5).unwrap();
        let truth = poses();
        let mut drops = [0usize; 4];
        for _ in 0..N {
            let m = x.measure(&truth).unwrap();
            for (count, reg) in drops.iter_mut().zip(&m.rois) {
                match reg {
                    Registration::Dropout => *count += 1,
                    Registration::Registered { .. } => {}
                    other => panic!("unexpected {other:?}"),
                }
            }
        }
        eprintln!("dropouts out of {N} for p = {p:?}: {drops:?}");
        // p = 0 and p = 1 are exact: never and always.
        assert_eq!(drops[0], 0);
        assert_eq!(drops[3], N);
        // Otherwise the count is Binomial(N, p): mean N p, sd sqrt(N p (1-p)); the normal
        // approximation is excellent at N p >= 2000.
        for k in 1..3 {
            let n = N as f64;
            let (mean, sd) = (n * p[k], (n * p[k] * (1.0 - p[k])).sqrt());
            let c = drops[k] as f64;
            assert!(
                (c - mean).abs() < Z * sd,
                "ROI {k}: {c} dropouts, expected {mean} +- {}",
                Z * sd
            );
        }
    }

    #[test]
    fn disabled_roi_is_not_registered_and_does_not_shift_the_others() {
        let mut s = XRaySettings::default();
        s.rois[Roi::C5.index()].enabled = false;
        let mut a = XRay::new(XRaySettings::default(), 3).unwrap();
        let mut b = XRay::new(s, 3).unwrap();
        for _ in 0..20 {
            let (ma, mb) = (a.measure(&poses()).unwrap(), b.measure(&poses()).unwrap());
            assert_eq!(*mb.roi(Roi::C5), Registration::Disabled);
            assert_eq!(ma.roi(Roi::Skull), mb.roi(Roi::Skull));
            assert_eq!(ma.roi(Roi::Body), mb.roi(Roi::Body));
        }
    }

    #[test]
    fn dose_and_time_accumulate_per_measurement() {
        let mut x = XRay::new(XRaySettings::default(), 1).unwrap();
        assert_eq!(x.dose(), 0.0);
        for k in 1..=5u32 {
            x.measure(&poses()).unwrap();
            // Two images of 0.3 mGy per measurement (Section 2-4-2): 0.6 mGy each time.
            assert!(
                (x.dose() - f64::from(k) * 2.0 * 0.3e-3).abs() < 1e-18,
                "{}",
                x.dose()
            );
            assert_eq!(x.registration_time(), f64::from(k) * 60.0);
        }
        assert_eq!(x.measurements(), 5);
    }

    #[test]
    fn same_seed_gives_bit_identical_measurements() {
        let run = |seed| {
            let mut x = XRay::new(XRaySettings::default(), seed).unwrap();
            (0..30)
                .map(|_| x.measure(&poses()).unwrap())
                .collect::<Vec<_>>()
        };
        let (a, b, c) = (run(9), run(9), run(10));
        let bits = |m: &Vec<Measurement>| -> Vec<u64> {
            m.iter()
                .flat_map(|m| {
                    m.rois.iter().flat_map(|r| {
                        r.pose()
                            .unwrap()
                            .iter()
                            .map(|v| v.to_bits())
                            .collect::<Vec<_>>()
                    })
                })
                .collect()
        };
        assert_eq!(bits(&a), bits(&b));
        assert_ne!(bits(&a), bits(&c));
    }

    #[test]
    fn serde_round_trip_resumes_the_identical_stream() {
        let mut s = XRaySettings::default();
        s.rois[1].dropout = 0.3;
        let mut x = XRay::new(s, 21).unwrap();
        for _ in 0..7 {
            x.measure(&poses()).unwrap();
        }
        let bytes = postcard::to_allocvec(&x).unwrap();
        let mut y: XRay = postcard::from_bytes(&bytes).unwrap();
        assert_eq!(x, y);
        for _ in 0..100 {
            assert_eq!(x.measure(&poses()).unwrap(), y.measure(&poses()).unwrap());
        }
        assert_eq!(x.dose(), y.dose());
    }

    #[test]
    fn bad_settings_and_poses_are_refused_naming_the_culprit() {
        let mut s = XRaySettings::default();
        s.rois[Roi::Skull.index()].dropout = 1.5;
        let e = XRay::new(s, 1).unwrap_err();
        assert!(e.to_string().contains("skull"), "{e}");
        let mut s = XRaySettings::default();
        s.sigma[3] = -1.0;
        assert_eq!(
            XRay::new(s, 1).unwrap_err(),
            XRayError::Sigma {
                axis: "tx",
                value: -1.0
            }
        );
        let s = XRaySettings {
            capture_range: 0.0,
            ..Default::default()
        };
        assert_eq!(XRay::new(s, 1).unwrap_err(), XRayError::CaptureRange(0.0));
        let mut x = XRay::new(XRaySettings::default(), 1).unwrap();
        let mut t = poses();
        t[2][4] = f64::INFINITY;
        let e = x.measure(&t).unwrap_err();
        assert!(
            matches!(
                e,
                XRayError::TruePose {
                    roi: "c2",
                    axis: "ty",
                    ..
                }
            ),
            "{e}"
        );
        assert_eq!(x.measurements(), 0, "a refused measurement costs no dose");
    }
}
