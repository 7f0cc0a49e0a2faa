//! One iteration of the alignment procedure (Fig. 7-1, Section 7-5-1 steps 4-7).
//!
//! [`Controller::step`] takes the registration of the current configuration and returns the
//! next command and a [`Status`]:
//! 1. kill switch: release every membrane and hold the couch, in this step ([`Safety::release`]);
//! 2. registrations that are flagged invalid or contain a non-finite value are dropped; the valid
//!    ones are fused with earlier repeats of the same configuration (Eqs. 7-12..7-15) and, with
//!    the observer, fed to the EKF (after the prediction with the last command);
//! 3. if the ROIs registered since the last correction do not make the system observable
//!    (Eq. 7-10: at least two ROIs and a stacked Jacobian of rank 5), or the measured forces are
//!    not finite: `RepeatMeasurement`, command held;
//! 4. if every registered ROI is within 1.1 deg / 1.9 mm (3D, Table 3-1, App. B-3): `Aligned`,
//!    command held (the stop heuristic of step 3, which the thesis leaves open);
//! 5. linearise at the estimate (observer) or use `M`, `N` of the initial state (no observer);
//! 6. QP (force correction) or bounded least squares; 7. the safety layer; 8. command.
//!
//! Without the observer the tracking error uses only the rows of registered ROIs, so a ROI that
//! is no longer observed never drives a correction. With the observer all ROIs are estimated
//! from the (observable) state.

use nalgebra::{DMatrix, DVector, Matrix6x5, SMatrix};

use crate::control::{bounded_least_squares, force_correction, QpSolution, TrackingProblem};
use crate::fusion::RegistrationFusion;
use crate::linear::{force_sensitivity, thesis_observable, Linearisation};
use crate::model::{ModelError, NominalModel};
use crate::observer::StateEstimator;
use crate::params::{ParameterError, Settings};
use crate::safety::{Safety, Status};
use crate::{Input, Pistons, Pose, State, ACTUATORS, INPUT_DIM};

/// Why the controller could not be built or stepped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    #[error(transparent)]
    Parameter(#[from] ParameterError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("reference has {got} values, expected 6 per ROI = {expected}; pass one pose per ROI of the model")]
    ReferenceLength { got: usize, expected: usize },
    #[error("{what} is not finite or out of range; the initial input needs a finite couch pose and pistons in [0, 1]")]
    InvalidInitial { what: &'static str },
    #[error("observation has {got} poses or flags, expected one per ROI ({expected})")]
    ObservationLength { got: usize, expected: usize },
}

/// What the controller receives each iteration.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Registered pose per ROI (model order); non-finite values make the ROI invalid.
    pub poses: Vec<Pose>,
    /// Registration succeeded per ROI (`O_k`, Eq. 7-13).
    pub valid: Vec<bool>,
    /// Measured actuator forces, N (Section 7-5-1 step 4).
    pub forces: Pistons,
    /// Current couch pose (for holding it when the kill switch is pressed).
    pub couch_pose: Pose,
    /// Kill switch.
    pub kill: bool,
}

/// What the controller commands.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutput {
    /// Next input `u_{k+1} = [u^c, u^m]`.
    pub command: Input,
    /// `u_{k+1} - u_k`.
    pub delta_u: Input,
    pub status: Status,
    /// Ask the radiographer for a repeat measurement (status `RepeatMeasurement`).
    pub repeat_measurement: bool,
    /// Predicted forces after the command, `F + N du` (zero when released).
    pub predicted_force: Pistons,
    /// The QP that produced the step, if one was solved.
    pub qp: Option<QpSolution>,
    /// State estimate after the update (observer only).
    pub estimate: Option<State>,
    /// ROIs registered since the last correction.
    pub observed: Vec<bool>,
}

/// `M`, `N` and the Jacobians held without observer (Section 7-5-1 step 6).
#[derive(Debug, Clone, PartialEq)]
struct Held {
    gain: DMatrix<f64>,
    sensitivity: SMatrix<f64, ACTUATORS, INPUT_DIM>,
    jacobians: Vec<Matrix6x5<f64>>,
}

/// The intrafraction controller (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct Controller {
    settings: Settings,
    reference: DVector<f64>,
    n_rois: usize,
    u: Input,
    estimator: Option<StateEstimator>,
    held: Option<Held>,
    fusion: RegistrationFusion,
    predict_pending: bool,
    safety: Safety,
    weights: DVector<f64>,
}

impl Controller {
    /// Validate the settings and start from input `u0` (in equilibrium, Section 7-5-1 step 1)
    /// with reference output `reference` (6 per ROI).
    pub fn new<M: NominalModel + ?Sized>(
        model: &M,
        settings: Settings,
        reference: DVector<f64>,
        u0: Input,
    ) -> Result<Self, ControllerError> {
        let n = model.rois().len();
        settings.validate(n)?;
        if reference.len() != 6 * n {
            return Err(ControllerError::ReferenceLength {
                got: reference.len(),
                expected: 6 * n,
            });
        }
        if !reference.iter().all(|v| v.is_finite()) {
            return Err(ControllerError::InvalidInitial { what: "reference" });
        }
        if !u0.iter().all(|v| v.is_finite())
            || !(0..ACTUATORS).all(|i| (0.0..=1.0).contains(&u0[6 + i]))
        {
            return Err(ControllerError::InvalidInitial { what: "u0" });
        }
        let couch = crate::couch_command_of(&u0);
        let eq = model.equilibrium(&couch, &Pose::zeros(), &crate::pistons_of(&u0))?;
        let x0 = crate::state(&couch, &Pose::zeros(), &eq.q);
        let (estimator, held) = if settings.options.observer {
            (
                Some(StateEstimator::new(
                    x0,
                    settings.p0,
                    settings.q,
                    settings.r_xray,
                )),
                None,
            )
        } else {
            let lin = Linearisation::at(model, &x0, &u0)?;
            let f = model.forces(&eq.q, &crate::pistons_of(&u0))?;
            let held = Held {
                gain: lin.steady_state_gain_structured(),
                sensitivity: force_sensitivity(&eq, &f),
                jacobians: model.kinematic_jacobians(&eq.q),
            };
            (None, Some(held))
        };
        let safety = Safety {
            limits: settings.limits.clone(),
            f_max: settings.f_max,
        };
        let weights = settings.tracking_weights();
        Ok(Self {
            reference,
            n_rois: n,
            u: u0,
            estimator,
            held,
            fusion: RegistrationFusion::new(n),
            predict_pending: false,
            safety,
            weights,
            settings,
        })
    }

    /// The input currently applied, `u_k`.
    pub fn input(&self) -> &Input {
        &self.u
    }

    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The state estimate, with the observer.
    pub fn estimate(&self) -> Option<&StateEstimator> {
        self.estimator.as_ref()
    }

    fn hold(&self, status: Status, force: &Pistons, observed: Vec<bool>) -> StepOutput {
        StepOutput {
            command: self.u,
            delta_u: Input::zeros(),
            status,
            repeat_measurement: status == Status::RepeatMeasurement,
            predicted_force: if force.iter().all(|f| f.is_finite()) {
                *force
            } else {
                Pistons::repeat(f64::NAN)
            },
            qp: None,
            estimate: self.estimator.as_ref().map(|e| e.x),
            observed,
        }
    }

    /// One iteration (see the module documentation).
    pub fn step<M: NominalModel + ?Sized>(
        &mut self,
        model: &M,
        obs: &Observation,
    ) -> Result<StepOutput, ControllerError> {
        let n = self.n_rois;
        if obs.poses.len() != n || obs.valid.len() != n {
            return Err(ControllerError::ObservationLength {
                got: obs.poses.len().min(obs.valid.len()),
                expected: n,
            });
        }
        if obs.kill {
            let before = self.u;
            self.u = Safety::release(&self.u, &obs.couch_pose);
            self.predict_pending = true;
            self.fusion.clear();
            return Ok(StepOutput {
                command: self.u,
                delta_u: self.u - before,
                status: Status::Released,
                repeat_measurement: false,
                predicted_force: Pistons::zeros(),
                qp: None,
                estimate: self.estimator.as_ref().map(|e| e.x),
                observed: vec![false; n],
            });
        }
        let valid: Vec<bool> = (0..n)
            .map(|i| obs.valid[i] && obs.poses[i].iter().all(|v| v.is_finite()))
            .collect();
        if let Some(est) = self.estimator.as_mut() {
            if self.predict_pending {
                est.predict(model, &self.u)?;
                self.predict_pending = false;
            }
            est.update(model, &self.u, &obs.poses, &valid)?;
        }
        self.fusion.push(&obs.poses, &valid);
        let observed = self.fusion.covered();

        // Linearisation point (observer) or held matrices.
        let (gain, sensitivity, jacobians, y_hat) = match (&self.estimator, &self.held) {
            (Some(est), _) => {
                let lin = Linearisation::at(model, &est.x, &self.u)?;
                let q = crate::joints_of(&est.x);
                let eq = model.equilibrium(
                    &crate::couch_command_of(&self.u),
                    &crate::body_of(&est.x),
                    &crate::pistons_of(&self.u),
                )?;
                let f = model.forces(&q, &crate::pistons_of(&self.u))?;
                (
                    lin.steady_state_gain_structured(),
                    force_sensitivity(&eq, &f),
                    model.kinematic_jacobians(&q),
                    model.output(&est.x, &self.u),
                )
            }
            (None, Some(h)) => (
                h.gain.clone(),
                h.sensitivity,
                h.jacobians.clone(),
                self.fusion.estimate(),
            ),
            (None, None) => unreachable!("either observer or held matrices"),
        };

        if !thesis_observable(&jacobians, &observed, self.settings.rank_tol)
            || !obs.forces.iter().all(|f| f.is_finite())
        {
            return Ok(self.hold(Status::RepeatMeasurement, &obs.forces, observed));
        }

        // Aligned: every registered ROI's 3D errors below the thresholds.
        let z = self.fusion.estimate();
        let aligned = (0..n).filter(|&i| observed[i]).all(|i| {
            let e = self.reference.rows(6 * i, 6) - z.rows(6 * i, 6);
            e.rows(0, 3).norm() < self.settings.aligned_rotation
                && e.rows(3, 3).norm() < self.settings.aligned_translation
        });
        if aligned {
            return Ok(self.hold(Status::Aligned, &obs.forces, observed));
        }

        // Tracking rows: all ROIs with the observer, registered ones without.
        let rows: Vec<usize> = (0..n)
            .filter(|&i| self.estimator.is_some() || observed[i])
            .flat_map(|i| 6 * i..6 * i + 6)
            .collect();
        let error = (&self.reference - &y_hat).select_rows(&rows);
        let (lo, hi) = self.settings.limits.step_box(&self.u);
        let problem = TrackingProblem {
            gain: gain.select_rows(&rows),
            weights: self.weights.select_rows(&rows),
            error,
            force: obs.forces,
            sensitivity,
            lo,
            hi,
            f_min: self.settings.f_min,
            f_max: self.settings.f_max,
            lambda: self.settings.lambda,
            sigma: self.settings.sigma,
        };
        let qp = if self.settings.options.force_correction {
            force_correction(&problem)
        } else {
            bounded_least_squares(&problem, self.settings.tikhonov, self.settings.rank_tol)
        };
        let report = self
            .safety
            .enforce(&self.u, &obs.forces, &sensitivity, &qp.delta_u);
        let status = if report.released {
            Status::Released
        } else if !qp.outcome.usable() || report.modified || qp.limit_active(1e-7) {
            Status::Saturated
        } else {
            Status::Correcting
        };
        let before = self.u;
        self.u += report.delta_u;
        // Round-off must not leave the box [0, 1].
        for i in 0..ACTUATORS {
            self.u[6 + i] = self.u[6 + i].clamp(0.0, 1.0);
        }
        self.predict_pending = true;
        self.fusion.clear();
        Ok(StepOutput {
            command: self.u,
            delta_u: self.u - before,
            status,
            repeat_measurement: false,
            predicted_force: report.predicted_force,
            qp: Some(qp),
            estimate: self.estimator.as_ref().map(|e| e.x),
            observed,
        })
    }
}
