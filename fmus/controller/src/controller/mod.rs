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
//!    command held (the stop heuristic "in practice" of step 3, which the thesis leaves open;
//!    [`Settings::hold_when_aligned`], off for Algorithm 1's fixed iterations);
//! 5. linearise at the estimate (observer) or use `M`, `N` of the initial state (no observer);
//! 6. QP (force correction) or bounded least squares, in [`crate::Limits::correction_box`] (the
//!    side pistons may deflate to `u^m = 0` when the measured clamping force is above `F_max`,
//!    the relief rule of [`crate::safety`]); 7. the step check on the nonlinear
//!    nominal model (see [`Controller::step`]'s `check_step`); 8. the safety layer; 9. command.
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
use crate::{Input, Joints, Pistons, Pose, State, ACTUATORS, INPUT_DIM};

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
    /// Predicted forces after the command, `F + N du` (zero when released; the last finite
    /// prediction while the measured forces are not finite).
    pub predicted_force: Pistons,
    /// The QP that produced the step, if one was solved.
    pub qp: Option<QpSolution>,
    /// State estimate after the update (observer only).
    pub estimate: Option<State>,
    /// ROIs registered since the last correction.
    pub observed: Vec<bool>,
    /// Fraction of the QP's step kept by the step check (1 without a check or when the
    /// linearisation held; 0 when no fraction agreed with the nominal model).
    pub step_scale: f64,
}

/// The base of the step check: the body offset and the nominal `q_eq` the output change is
/// predicted from.
type StepBase = (Pose, Joints);

/// `M`, `N` and the Jacobians held without observer (Section 7-5-1 step 6).
#[derive(Debug, Clone, PartialEq)]
struct Held {
    gain: DMatrix<f64>,
    sensitivity: SMatrix<f64, ACTUATORS, INPUT_DIM>,
    jacobians: Vec<Matrix6x5<f64>>,
    /// The nominal model's `q_eq` at the current input without body offset: the base of the
    /// step check (updated with each checked step).
    q: Joints,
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
    /// Last finite predicted force (reported while the forces are unknown).
    last_force: Pistons,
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
            // N_k at the configuration of `q_eq`: zero body offset (Section 7-5-1 step 6).
            let f = model.forces_at(&Pose::zeros(), &eq.q, &crate::pistons_of(&u0))?;
            let held = Held {
                gain: lin.steady_state_gain_structured(),
                sensitivity: force_sensitivity(&eq, &f),
                jacobians: model.kinematic_jacobians(&eq.q),
                q: eq.q,
            };
            (None, Some(held))
        };
        let last_force = model
            .forces_at(&Pose::zeros(), &eq.q, &crate::pistons_of(&u0))?
            .force;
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
            // The first registration shows the equilibrium `u0` reached from an unknown body
            // offset: predicting once with `u0` turns the prior of `p^b` into the matching
            // prior of `q` (`P <- A P A^T + Q`, `A` with `d q_eq / d p^b`), so that the first
            // update attributes a measured offset to the body and the neck consistently.
            predict_pending: true,
            safety,
            weights,
            last_force,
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

    /// Hold the command. With known forces the zero step still passes the safety layer, so a
    /// measured clamping force above `F_max` is relieved (deflate, or release) even without a
    /// correction.
    fn hold(
        &mut self,
        status: Status,
        force: &Pistons,
        sensitivity: Option<&SMatrix<f64, ACTUATORS, INPUT_DIM>>,
        observed: Vec<bool>,
    ) -> StepOutput {
        let mut status = status;
        let mut delta_u = Input::zeros();
        match sensitivity {
            Some(n) if force.iter().all(|f| f.is_finite()) => {
                let report = self.safety.enforce(&self.u, force, n, &Input::zeros());
                if report.modified {
                    status = if report.released {
                        Status::Released
                    } else {
                        Status::Saturated
                    };
                    delta_u = report.delta_u;
                    self.apply(&delta_u);
                }
                self.last_force = report.predicted_force;
            }
            _ => {}
        }
        StepOutput {
            command: self.u,
            delta_u,
            status,
            repeat_measurement: status == Status::RepeatMeasurement,
            predicted_force: self.last_force,
            qp: None,
            estimate: self.estimator.as_ref().map(|e| e.x),
            observed,
            step_scale: 1.0,
        }
    }

    /// `u <- u + du` with the pistons kept in [0, 1] against round-off; the configuration changes,
    /// so the next step predicts and the fused registrations are dropped.
    fn apply(&mut self, du: &Input) {
        self.u += du;
        for i in 0..ACTUATORS {
            self.u[6 + i] = self.u[6 + i].clamp(0.0, 1.0);
        }
        self.predict_pending = true;
        self.fusion.clear();
    }

    /// The linearisation at the estimate (observer): `M_k` (structured steady-state gain),
    /// `N_k` and the base of the step check (body offset of the estimate, `q_eq`).
    #[allow(clippy::type_complexity)]
    fn linearise<M: NominalModel + ?Sized>(
        &self,
        model: &M,
    ) -> Result<
        (
            DMatrix<f64>,
            SMatrix<f64, ACTUATORS, INPUT_DIM>,
            (Pose, Joints),
        ),
        ControllerError,
    > {
        let est = self.estimator.as_ref().expect("observer");
        let q = crate::joints_of(&est.x);
        // M_k = C_k B_k and N_k need only d q_eq / d u (the A_k block d q_eq / d p^b is the
        // EKF's, in its prediction).
        let eq = model.equilibrium_for_correction_near(
            &crate::couch_command_of(&self.u),
            &crate::body_of(&est.x),
            &crate::pistons_of(&self.u),
            &q,
        )?;
        let lin = Linearisation::checked(eq.clone(), model.output_jacobian(&est.x, &self.u))?;
        // F and dF/dq, dF/du^m with the contacts at the estimated body offset, the one of
        // `eq` (not a body offset from an earlier estimate).
        let f = model.forces_at(&crate::body_of(&est.x), &q, &crate::pistons_of(&self.u))?;
        Ok((
            lin.steady_state_gain_structured(),
            force_sensitivity(&eq, &f),
            (crate::body_of(&est.x), eq.q),
        ))
    }

    /// `N_k` for [`Controller::hold`]: the held one without observer. With the observer the
    /// linearisation (an equilibrium search) is made only when the safety layer uses it: the
    /// held (zero) step passes [`Safety::enforce`], which with the measured clamping force
    /// not above `F_max` accepts it unchanged with the predicted force `F + N 0 = F` whatever
    /// `N` is; so then a zero `N` gives the same report. `None` when the forces are not
    /// finite (the hold does not use `N`).
    fn hold_sensitivity<M: NominalModel + ?Sized>(
        &self,
        model: &M,
        force: &Pistons,
    ) -> Result<Option<SMatrix<f64, ACTUATORS, INPUT_DIM>>, ControllerError> {
        if let Some(h) = &self.held {
            return Ok(Some(h.sensitivity));
        }
        if !force.iter().all(|f| f.is_finite()) {
            return Ok(None);
        }
        if self.safety.limits.clamping_over(force, self.safety.f_max) {
            Ok(Some(self.linearise(model)?.1))
        } else {
            Ok(Some(SMatrix::zeros()))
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
            return Ok(self.release(&obs.couch_pose));
        }
        let observed = self.register(model, obs)?;
        if !self.observable(model, &observed) || !obs.forces.iter().all(|f| f.is_finite()) {
            let n = self.hold_sensitivity(model, &obs.forces)?;
            return Ok(self.hold(Status::RepeatMeasurement, &obs.forces, n.as_ref(), observed));
        }
        if self.aligned(&observed) && self.settings.hold_when_aligned {
            let n = self.hold_sensitivity(model, &obs.forces)?;
            return Ok(self.hold(Status::Aligned, &obs.forces, n.as_ref(), observed));
        }
        let (problem, rows, base) = self.tracking_problem(model, &obs.forces, &observed)?;
        Ok(self.correct(model, problem, &rows, &base, observed))
    }

    /// Step 1, the kill switch: release every membrane and hold the couch at `couch_pose`.
    fn release(&mut self, couch_pose: &Pose) -> StepOutput {
        let before = self.u;
        self.u = Safety::release(&self.u, couch_pose);
        self.predict_pending = true;
        self.fusion.clear();
        self.last_force = Pistons::zeros();
        StepOutput {
            command: self.u,
            delta_u: self.u - before,
            status: Status::Released,
            repeat_measurement: false,
            predicted_force: Pistons::zeros(),
            qp: None,
            estimate: self.estimator.as_ref().map(|e| e.x),
            observed: vec![false; self.n_rois],
            step_scale: 1.0,
        }
    }

    /// Step 2: drop the invalid and non-finite registrations, feed the valid ones to the EKF
    /// (after the prediction with the last command) and to the fusion of repeats. Returns the
    /// ROIs registered since the last correction.
    fn register<M: NominalModel + ?Sized>(
        &mut self,
        model: &M,
        obs: &Observation,
    ) -> Result<Vec<bool>, ControllerError> {
        let valid: Vec<bool> = (0..self.n_rois)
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
        Ok(self.fusion.covered())
    }

    /// Step 3: the `observed` ROIs make the system observable (Eq. 7-10), tested on the ROIs'
    /// kinematic Jacobians at the estimate (observer) or the held ones.
    fn observable<M: NominalModel + ?Sized>(&self, model: &M, observed: &[bool]) -> bool {
        let jacobians = match (&self.estimator, &self.held) {
            (Some(est), _) => model.kinematic_jacobians(&crate::joints_of(&est.x)),
            (None, Some(h)) => h.jacobians.clone(),
            (None, None) => unreachable!("either observer or held matrices"),
        };
        if self.settings.require_observability {
            thesis_observable(&jacobians, observed, self.settings.rank_tol)
        } else {
            observed.iter().any(|&o| o)
        }
    }

    /// Step 4: every registered ROI's 3D errors are below the thresholds.
    fn aligned(&self, observed: &[bool]) -> bool {
        let z = self.fusion.estimate();
        (0..self.n_rois).filter(|&i| observed[i]).all(|i| {
            let e = self.reference.rows(6 * i, 6) - z.rows(6 * i, 6);
            e.rows(0, 3).norm() < self.settings.aligned_rotation
                && e.rows(3, 3).norm() < self.settings.aligned_translation
        })
    }

    /// Step 5 and the data of step 6: `M`, `N` at the linearisation point (observer) or the
    /// held ones, the tracking rows (all ROIs with the observer, the registered ones without),
    /// and the box of the step. Returns the problem, its rows and the base of the step check.
    fn tracking_problem<M: NominalModel + ?Sized>(
        &self,
        model: &M,
        force: &Pistons,
        observed: &[bool],
    ) -> Result<(TrackingProblem, Vec<usize>, StepBase), ControllerError> {
        let (gain, sensitivity, y_hat, base) = match &self.held {
            None => {
                let (gain, sensitivity, base) = self.linearise(model)?;
                let est = self.estimator.as_ref().expect("observer");
                (gain, sensitivity, model.output(&est.x, &self.u), base)
            }
            Some(h) => (
                h.gain.clone(),
                h.sensitivity,
                self.fusion.estimate(),
                (Pose::zeros(), h.q),
            ),
        };
        let rows: Vec<usize> = (0..self.n_rois)
            .filter(|&i| self.estimator.is_some() || observed[i])
            .flat_map(|i| 6 * i..6 * i + 6)
            .collect();
        let error = (&self.reference - &y_hat).select_rows(&rows);
        // With S_N F above F_max the side pistons may deflate beyond the step limit
        // (the relief rule of crate::safety).
        let (lo, hi) = self
            .settings
            .limits
            .correction_box(&self.u, force, self.settings.f_max);
        let problem = TrackingProblem {
            gain: gain.select_rows(&rows),
            weights: self.weights.select_rows(&rows),
            error,
            force: *force,
            sensitivity,
            lo,
            hi,
            f_min: self.settings.f_min,
            f_max: self.settings.f_max,
            lambda: self.settings.lambda,
            sigma: self.settings.sigma,
        };
        Ok((problem, rows, base))
    }

    /// Steps 6 to 9: the QP (force correction) or the bounded least squares, the step check
    /// on the nonlinear nominal model, the safety layer and the command.
    fn correct<M: NominalModel + ?Sized>(
        &mut self,
        model: &M,
        problem: TrackingProblem,
        rows: &[usize],
        base: &StepBase,
        observed: Vec<bool>,
    ) -> StepOutput {
        let qp = if self.settings.options.force_correction {
            force_correction(&problem)
        } else {
            bounded_least_squares(&problem, self.settings.tikhonov, self.settings.rank_tol)
        };
        let (proposal, step_scale, q_next) = if self.settings.step_check && qp.outcome.usable() {
            self.check_step(
                model,
                base,
                &problem.gain,
                &problem.weights,
                rows,
                &qp.delta_u,
            )
        } else {
            (qp.delta_u, 1.0, None)
        };
        let report = self
            .safety
            .enforce(&self.u, &problem.force, &problem.sensitivity, &proposal);
        if let (Some(h), Some(q)) = (self.held.as_mut(), q_next) {
            // A good start for the next check (it re-solves at the commanded input).
            h.q = q;
        }
        let status = if report.released {
            Status::Released
        } else if !qp.outcome.usable()
            || report.modified
            || step_scale < 1.0
            || qp.limit_active(1e-7)
        {
            Status::Saturated
        } else {
            Status::Correcting
        };
        let before = self.u;
        self.apply(&report.delta_u);
        self.last_force = report.predicted_force;
        StepOutput {
            command: self.u,
            delta_u: self.u - before,
            status,
            repeat_measurement: false,
            predicted_force: report.predicted_force,
            qp: Some(qp),
            estimate: self.estimator.as_ref().map(|e| e.x),
            observed,
            step_scale,
        }
    }

    /// The step check (a trust region on the linearisation): the output change the nominal
    /// model predicts for `alpha du`, `g(u + alpha du, q_eq(u + alpha du)) - g(u, q_eq(u))` at
    /// the base body offset and `q` (the estimate, or zero offset without observer), must
    /// agree with the linear prediction `M alpha du` to `linearity_tolerance` in the weighted
    /// norm `||W^1/2 .||` of Eq. (7-22) (relative to the larger of `||W^1/2 M alpha du||` and
    /// 1, one standard deviation of `L_0`, so that a pure clamping-force step with almost no
    /// predicted motion is judged absolutely). `alpha` starts at 1 and is halved. Scaling the
    /// QP's solution keeps it inside the piston range, the step box and the `F_max` rows
    /// (all convex and satisfied by `du = 0`). Returns the step, `alpha` (0 if no fraction
    /// agreed: no correction) and the nominal `q_eq` at the accepted input.
    fn check_step<M: NominalModel + ?Sized>(
        &self,
        model: &M,
        base: &(Pose, Joints),
        gain: &DMatrix<f64>,
        weights: &DVector<f64>,
        rows: &[usize],
        du: &Input,
    ) -> (Input, f64, Option<Joints>) {
        let (body, q_start) = base;
        // The base equilibrium at the current input (the held one may be from an earlier
        // input without observer).
        let q0 = &match self.estimator {
            Some(_) => *q_start,
            None => match model.equilibrium_point_near(
                &crate::couch_command_of(&self.u),
                body,
                &crate::pistons_of(&self.u),
                q_start,
            ) {
                Ok(q) => q,
                Err(_) => return (Input::zeros(), 0.0, None),
            },
        };
        let output = |u: &Input, q: &Joints| {
            model
                .output(&crate::state(&crate::couch_command_of(u), body, q), u)
                .select_rows(rows)
        };
        let norm = |v: &DVector<f64>| {
            v.iter()
                .zip(weights.iter())
                .map(|(e, w)| w * e * e)
                .sum::<f64>()
                .sqrt()
        };
        let y0 = output(&self.u, q0);
        let mut alpha = 1.0;
        for _ in 0..=self.settings.max_step_halvings {
            let step = du * alpha;
            let mut u1 = self.u + step;
            for i in 0..ACTUATORS {
                u1[6 + i] = u1[6 + i].clamp(0.0, 1.0);
            }
            if let Ok(q1) = model.equilibrium_point_near(
                &crate::couch_command_of(&u1),
                body,
                &crate::pistons_of(&u1),
                q0,
            ) {
                let nonlinear = output(&u1, &q1) - &y0;
                let linear = gain * DVector::from_column_slice(step.as_slice());
                let deviation = norm(&(&nonlinear - &linear));
                if deviation <= self.settings.linearity_tolerance * norm(&linear).max(1.0) {
                    return (step, alpha, Some(q1));
                }
            }
            alpha *= 0.5;
        }
        (Input::zeros(), 0.0, None)
    }
}

#[cfg(test)]
mod tests;
