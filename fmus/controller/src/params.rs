//! Controller settings with the thesis' defaults, and their validation.
//!
//! Weighting (Eq. 7-22): the thesis writes `L_0 = diag((0.4 deg)^2 I_3, (0.7 mm)^2 I_3)` but
//! uses `||L^-1 e||^2` and `W = (L^T L)^-1`. With squared sigmas in `L` the quadratic form
//! would weight an error by `1/sigma^4` and not be dimensionless. We read `L_0` as the matrix
//! of standard deviations, `L_0 = diag(0.4 deg I_3, 0.7 mm I_3)`, so that
//! `||L^-1 e||^2 = sum e^2 / sigma^2` (dimensionless, like the force terms of Table 7-1) and
//! `W = (L^T L)^-1 = diag(1/sigma^2)`.

use nalgebra::{DVector, Matrix6, SMatrix, Vector6};

use crate::safety::Limits;
use crate::STATE_DIM;

/// Degrees to radians.
pub fn deg(v: f64) -> f64 {
    v.to_radians()
}
/// Millimetres to metres.
pub fn mm(v: f64) -> f64 {
    v * 1e-3
}

/// Controller variants of Fig. 7-4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Options {
    /// Constrained QP with clamping-force correction (Table 7-1); otherwise the bounded
    /// least-squares variant (Section 7-5-1 step 7).
    pub force_correction: bool,
    /// Extended Kalman filter (Section 7-3-3); otherwise `M_k`, `N_k` are computed once at the
    /// initial state and held (Section 7-5-1 step 6).
    pub observer: bool,
}

impl Options {
    /// The four controller variants of Fig. 7-4: force correction on/off, observer on/off.
    pub const ALL: [Options; 4] = [
        Options {
            force_correction: true,
            observer: true,
        },
        Options {
            force_correction: true,
            observer: false,
        },
        Options {
            force_correction: false,
            observer: true,
        },
        Options {
            force_correction: false,
            observer: false,
        },
    ];
}

impl Default for Options {
    /// "Unless otherwise specified, the controller uses an observer and includes force
    /// correction" (Section 7-5-2).
    fn default() -> Self {
        Self {
            force_correction: true,
            observer: true,
        }
    }
}

/// All controller parameters, SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    pub options: Options,
    /// Minimum clamping force `F_min` = 15 N (Section 7-3-2, Section 5-4-2).
    pub f_min: f64,
    /// Maximum clamping force `F_max`, N: a hard bound on the force of each side actuator,
    /// `S_N (F + N du) <= F_max` (the clamping force; Eq. 7-29 read with `S_N`, see
    /// [`crate::control`]: the back pair carries the head's weight and is not bounded by it).
    /// Not given numerically in the thesis; default 40 N (an assumption; Fig. 7-8 case 3 uses
    /// `F_max` = 20 N < `F_min` = 25 N).
    pub f_max: f64,
    /// Regularisation weight `lambda` of Table 7-1 (default 0.1: below the tracking term, note 1).
    pub lambda: f64,
    /// Penalty weight `sigma` of Table 7-1 (default 100: above the tracking term, note 2).
    pub sigma: f64,
    /// Standard deviations of the tracking weight `L_0`, Eq. (7-22): rotations, translations.
    pub weight_sigma_rotation: f64,
    pub weight_sigma_translation: f64,
    /// Per-ROI weights `w_i` of Eq. (7-22) (all equal in the thesis); length = number of ROIs.
    pub roi_weights: Vec<f64>,
    /// Process noise `Q`, Eq. (7-33).
    pub q: SMatrix<f64, STATE_DIM, STATE_DIM>,
    /// Measurement noise per ROI `R_X-ray`, Eq. (7-34).
    pub r_xray: Matrix6<f64>,
    /// Prior covariance of the initial state estimate.
    pub p0: SMatrix<f64, STATE_DIM, STATE_DIM>,
    /// Relative singular-value tolerance for ranks and pseudo-inverses (Eqs. 7-10, 7-26).
    pub rank_tol: f64,
    /// Relative weight of the null-space Tikhonov term of the bounded least-squares variant
    /// (times `trace(M^T W M)/14`); it does not bias the unconstrained optimum.
    pub tikhonov: f64,
    /// Aligned when every measured ROI's 3D rotation error is below this (1.1 deg, Table 3-1).
    pub aligned_rotation: f64,
    /// ... and its 3D translation error below this (1.9 mm, Table 3-1, App. B-3).
    pub aligned_translation: f64,
    /// Hold the command (status `Aligned`) when every registered ROI is within
    /// `aligned_rotation` / `aligned_translation`: the stop heuristic that Sec. 7-5-1 step 3
    /// says is used "in practice" (default). `false`: a new correction every iteration, as
    /// Algorithm 1 simulates ("Calculate and apply new control input" for every k).
    pub hold_when_aligned: bool,
    /// Refuse to correct when the registered ROIs do not make the system observable (Eq. 7-10)
    /// and ask for a repeat instead (default). `false` allows the single-ROI runs of Fig. 7-7
    /// ("a system with a single ROI is not observable"), which still need at least one ROI.
    pub require_observability: bool,
    /// Check each correction on the nonlinear nominal model before it is commanded (a trust
    /// region on the linearisation, see [`crate::controller`]): the step is halved until the
    /// nominal model's change of the outputs agrees with the linear prediction `M_k du` to
    /// `linearity_tolerance` (relative, in the weighted norm of Eq. 7-22). Default on.
    pub step_check: bool,
    /// Relative tolerance of the step check (default 0.5).
    pub linearity_tolerance: f64,
    /// Maximum number of halvings of the step check (default 6, i.e. down to 1/64); if even
    /// the smallest step disagrees, no correction is commanded (`Saturated`).
    pub max_step_halvings: u32,
    /// Safety limits.
    pub limits: Limits,
}

/// `diag((a)^2 I_3, (b)^2 I_3)`.
pub fn pose_covariance(rot: f64, trans: f64) -> Matrix6<f64> {
    Matrix6::from_diagonal(&Vector6::new(
        rot * rot,
        rot * rot,
        rot * rot,
        trans * trans,
        trans * trans,
        trans * trans,
    ))
}

/// `Q` of Eq. (7-33) with the thesis' values ([`Settings::thesis`]): `Q_couch = diag((0.05
/// deg)^2 I_3, (0.1 mm)^2 I_3)`, `Q_body = Q_couch`, `Q_device = diag((1 mm)^2 I_2, (0.5 deg)^2
/// I_3)`.
pub fn thesis_process_noise() -> SMatrix<f64, STATE_DIM, STATE_DIM> {
    Settings::thesis(0).q
}

/// `R_X-ray` of Eq. (7-34) with the thesis' values ([`Settings::thesis`]): `diag((0.3 deg)^2
/// I_3, (0.4 mm)^2 I_3)`.
pub fn thesis_measurement_noise() -> Matrix6<f64> {
    Settings::thesis(0).r_xray
}

/// Prior of the initial estimate ([`Settings::thesis`]): couch and device as `Q`, body offset
/// from Eq. (7-39) `diag(0, 0, 1 deg^2, 5 mm^2, 5 mm^2, 0)` with its zero entries raised to the
/// largest entry of their group (1 deg^2 and 5 mm^2) so that the prior is positive definite.
pub fn thesis_prior() -> SMatrix<f64, STATE_DIM, STATE_DIM> {
    Settings::thesis(0).p0
}

/// Why a parameter was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParameterError {
    #[error("parameter `{name}` = {value} must be a finite number > 0")]
    NotPositive { name: &'static str, value: f64 },
    #[error("parameter `{name}` = {value} must be a finite number >= 0")]
    Negative { name: &'static str, value: f64 },
    #[error("parameter `{name}` must be symmetric positive definite")]
    NotPositiveDefinite { name: &'static str },
    #[error("parameter `{name}` has {got} entries, expected {expected}")]
    Length {
        name: &'static str,
        got: usize,
        expected: usize,
    },
}

fn positive(name: &'static str, value: f64) -> Result<(), ParameterError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ParameterError::NotPositive { name, value })
    }
}

fn non_negative(name: &'static str, value: f64) -> Result<(), ParameterError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ParameterError::Negative { name, value })
    }
}

/// Symmetric (to 1e-12 relative) and Cholesky-factorisable.
pub(crate) fn check_spd<const N: usize>(
    name: &'static str,
    m: &SMatrix<f64, N, N>,
) -> Result<(), ParameterError> {
    let scale = m.amax().max(f64::MIN_POSITIVE);
    let sym = (m - m.transpose()).amax() <= 1e-12 * scale;
    if m.iter().all(|v| v.is_finite()) && sym && m.cholesky().is_some() {
        Ok(())
    } else {
        Err(ParameterError::NotPositiveDefinite { name })
    }
}

impl Settings {
    /// The thesis' values for `n_rois` ROIs (Table 3-1, Eqs. 7-22, 7-33, 7-34, Section 7-3-2):
    /// the Controller FMU's defaults, [`crate::face::Tuning::defaults`] (where each value is
    /// given with its source), and the settings they make.
    pub fn thesis(n_rois: usize) -> Self {
        crate::face::Tuning::defaults(n_rois).settings()
    }

    /// Refuse unusable parameters, naming the first one at fault. `F_min` must be > 0 (the
    /// objective divides by it), as must `F_max`.
    pub fn validate(&self, n_rois: usize) -> Result<(), ParameterError> {
        positive("f_min", self.f_min)?;
        positive("f_max", self.f_max)?;
        non_negative("lambda", self.lambda)?;
        non_negative("sigma", self.sigma)?;
        positive("weight_sigma_rotation", self.weight_sigma_rotation)?;
        positive("weight_sigma_translation", self.weight_sigma_translation)?;
        if self.roi_weights.len() != n_rois {
            return Err(ParameterError::Length {
                name: "roi_weights",
                got: self.roi_weights.len(),
                expected: n_rois,
            });
        }
        for &w in &self.roi_weights {
            positive("roi_weights", w)?;
        }
        check_spd("q", &self.q)?;
        check_spd("r_xray", &self.r_xray)?;
        check_spd("p0", &self.p0)?;
        positive("rank_tol", self.rank_tol)?;
        positive("tikhonov", self.tikhonov)?;
        positive("aligned_rotation", self.aligned_rotation)?;
        positive("aligned_translation", self.aligned_translation)?;
        positive("linearity_tolerance", self.linearity_tolerance)?;
        self.limits.validate()
    }

    /// Diagonal of `W = (L^T L)^-1` for `n` ROIs, Eq. (7-22) read with standard deviations.
    pub fn tracking_weights(&self) -> DVector<f64> {
        let n = self.roi_weights.len();
        DVector::from_fn(6 * n, |i, _| {
            let s = if i % 6 < 3 {
                self.weight_sigma_rotation
            } else {
                self.weight_sigma_translation
            };
            let l = self.roi_weights[i / 6] * s;
            1.0 / (l * l)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_noise_matrices_in_si_units() {
        // Expected: Eqs. (7-33), (7-34) with deg -> rad, mm -> m.
        let q = thesis_process_noise();
        assert!((q[(0, 0)] - (0.05f64 * std::f64::consts::PI / 180.0).powi(2)).abs() < 1e-20);
        assert!((q[(3, 3)] - 1e-8).abs() < 1e-20);
        assert_eq!(q[(6, 6)], q[(0, 0)]);
        assert!((q[(12, 12)] - 1e-6).abs() < 1e-20);
        assert!((q[(14, 14)] - (0.5f64.to_radians()).powi(2)).abs() < 1e-20);
        let r = thesis_measurement_noise();
        assert!((r[(2, 2)] - (0.3f64.to_radians()).powi(2)).abs() < 1e-20);
        assert!((r[(5, 5)] - 0.16e-6).abs() < 1e-20);
        let w = Settings::thesis(2).tracking_weights();
        // W = diag(1 / sigma^2) with sigma = 0.4 deg, 0.7 mm (Eq. 7-22, module docs).
        assert!((w[0] - 1.0 / 0.4f64.to_radians().powi(2)).abs() < 1e-6 * w[0]);
        assert!((w[9] - 1.0 / 0.7e-3f64.powi(2)).abs() < 1e-6 * w[9]);
        Settings::thesis(2).validate(2).unwrap();
    }

    #[test]
    fn invalid_parameters_are_refused_by_name() {
        type Edit = Box<dyn Fn(&mut Settings)>;
        let cases: Vec<(&str, Edit)> = vec![
            ("f_min", Box::new(|s| s.f_min = -1.0)),
            ("f_min", Box::new(|s| s.f_min = 0.0)),
            ("f_max", Box::new(|s| s.f_max = -5.0)),
            ("f_max", Box::new(|s| s.f_max = f64::NAN)),
            ("lambda", Box::new(|s| s.lambda = -0.1)),
            ("sigma", Box::new(|s| s.sigma = -1.0)),
            ("q", Box::new(|s| s.q[(3, 3)] = -1e-8)),
            ("q", Box::new(|s| s.q[(0, 1)] = 1.0)),
            ("r_xray", Box::new(|s| s.r_xray[(5, 5)] = 0.0)),
            ("p0", Box::new(|s| s.p0[(16, 16)] = f64::INFINITY)),
            ("roi_weights", Box::new(|s| s.roi_weights = vec![1.0])),
            (
                "max_piston_step",
                Box::new(|s| s.limits.max_piston_step = 0.0),
            ),
            (
                "max_couch_step",
                Box::new(|s| s.limits.max_couch_step[2] = -1.0),
            ),
        ];
        for (name, set) in cases {
            let mut s = Settings::thesis(2);
            set(&mut s);
            let err = s.validate(2).unwrap_err();
            assert!(
                err.to_string().contains(&format!("`{name}`")),
                "{name}: {err}"
            );
        }
        // F_min > F_max is legal (Fig. 7-8 case 3).
        let mut s = Settings::thesis(2);
        s.f_min = 30.0;
        s.f_max = 25.0;
        s.validate(2).unwrap();
    }
}
