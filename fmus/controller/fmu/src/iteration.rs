//! The initialized controller ([`Core`]): the nominal model, the library's controller and
//! the journal of every observation stepped. [`Core::build`] starts it at the Eq. (7-38)
//! reference input, [`Core::step`] runs one correction iteration on an [`Entry`] of the
//! inputs and returns the [`Outcome`] for the outputs; a serialized state is the
//! configuration and the journal ([`Journal`]), replayed to rebuild the core.

use super::*;

/// One observation as stepped, in plain arrays (the journal of a serialized state).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Entry {
    pub(crate) poses: Vec<[f64; 6]>,
    pub(crate) valid: Vec<bool>,
    pub(crate) forces: [f64; ACTUATORS],
    pub(crate) couch: [f64; 6],
    pub(crate) kill: bool,
    /// The step between fractions (input `new_fraction`).
    #[serde(default)]
    pub(crate) new_fraction: bool,
}

impl Entry {
    pub(crate) fn observation(&self) -> Observation {
        Observation {
            poses: self
                .poses
                .iter()
                .map(|p| Pose::from_column_slice(p))
                .collect(),
            valid: self.valid.clone(),
            forces: Pistons::from_column_slice(&self.forces),
            couch_pose: Pose::from_column_slice(&self.couch),
            kill: self.kill,
        }
    }
}

/// What one iteration gave the outputs.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Outcome {
    pub(crate) command: controller::Input,
    pub(crate) predicted_force: Pistons,
    pub(crate) status: i32,
    pub(crate) repeat: bool,
    pub(crate) text: String,
}

/// The initialized controller: the nominal model, the library's controller, the journal.
#[derive(Debug, Clone)]
pub(crate) struct Core {
    pub(crate) config: Config,
    pub(crate) journal: Vec<Entry>,
    /// The nominal model (the patient with fast, remembered configurations).
    pub(crate) nominal: Nominal,
    pub(crate) controller: Controller,
    /// The reference input of Eq. (7-38) and its forces (the initial outputs).
    pub(crate) reference_input: Pistons,
    pub(crate) reference_forces: Pistons,
    pub(crate) reference_residual: f64,
    /// Reference poses of all four ROIs (body, c5, c2, skull), used or not.
    pub(crate) reference_poses: [[f64; 6]; 4],
    /// The reference output `r` of the ROIs in use (fixed at treatment planning: kept when
    /// the nominal model is personalised).
    pub(crate) reference_output: nalgebra::DVector<f64>,
    /// Parameter EKF of Section 7-4 (with `parameter_estimation`).
    pub(crate) parameters: Option<controller::ParameterEstimator>,
    /// The last valid registration of the fraction with the estimate after it and the input
    /// under which it was taken (Eq. 7-37's `x_hat_l`, `u_l`, `y_l`).
    pub(crate) last_registration:
        Option<(controller::State, controller::Input, Vec<Pose>, Vec<bool>)>,
    /// `measurement_latency` and the steps left to hold the last correction before a
    /// registration is used again (rebuilt by the journal's replay).
    pub(crate) latency: face::MeasurementLatency,
}

impl Core {
    /// Build the nominal model, solve the reference (Eq. 7-38) and start the controller there.
    pub(crate) fn build(config: Config) -> Result<Self, ModelError> {
        let theta = (config.neck_length_scale, config.head_mass);
        let mut core = Self::start(config, theta, None)?;
        if core.config.parameter_estimation {
            let (pn, pm) = core.config.theta_prior;
            let (wn, wm) = core.config.theta_walk;
            let diag = |a: f64, b: f64| {
                nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![a * a, b * b]))
            };
            let mut est = controller::ParameterEstimator::new(
                nalgebra::DVector::from_vec(vec![theta.0, theta.1]),
                diag(pn, pm),
                diag(wn, wm),
                pose_covariance(
                    core.config.tuning.r.rotation,
                    core.config.tuning.r.translation,
                ),
            );
            // Iterated update: the outputs are far from linear in the neck length.
            est.iterations = 10;
            core.parameters = Some(est);
        }
        Ok(core)
    }

    /// The nominal model with parameters `theta` (neck length scale, head mass), its reference
    /// input (Eq. 7-38) and the controller started there; the reference output `r` is the
    /// model's own unless given.
    pub(crate) fn start(
        config: Config,
        theta: (f64, f64),
        reference_output: Option<nalgebra::DVector<f64>>,
    ) -> Result<Self, ModelError> {
        Self::start_with(config, theta, reference_output, None)
    }

    /// [`Core::start`] with the membranes given if `membranes` is `Some` (those of an earlier
    /// start with the same configuration: a pure function of it, so the same actuators,
    /// without reading the tables again).
    pub(crate) fn start_with(
        config: Config,
        theta: (f64, f64),
        reference_output: Option<nalgebra::DVector<f64>>,
        membranes: Option<Membranes>,
    ) -> Result<Self, ModelError> {
        let membranes = match membranes {
            Some(m) => m,
            None => Membranes::table_5_7(&config.membranes()?)
                .map_err(|e| ModelError::Error(format!("nominal model: membranes: {e}")))?,
        };
        let parameters = Parameters {
            neck_length_scale: theta.0,
            head_mass: theta.1,
            back: config.back,
            ..Parameters::default()
        };
        let mut patient = Patient::new(membranes, parameters)
            .map_err(|e| ModelError::Error(format!("nominal model: {e}")))?;
        patient.contact = config.contact;
        patient.placement.cc = config.placement;
        let started = face::start(
            patient,
            face::StartUp {
                rois: &config.rois,
                settings: config.settings(),
                exact_output_jacobian: config.exact_output_jacobian,
                planned: config.planned.as_ref(),
                reference_output,
            },
        )
        .map_err(|e| match e {
            StartError::Reference(e) => ModelError::Error(format!(
                "reference input (Eq. 7-38) with f_min = {} N: {e}",
                config.tuning.f_min
            )),
            StartError::Controller(e) => ModelError::Error(format!("controller: {e}")),
        })?;
        let latency = face::MeasurementLatency::new(config.latency).ok_or_else(|| {
            ModelError::Error(format!(
                "measurement_latency = {} must be at least 1",
                config.latency
            ))
        })?;
        Ok(Core {
            config,
            journal: Vec::new(),
            nominal: started.nominal,
            controller: started.controller,
            reference_input: started.reference.input,
            reference_forces: started.reference.forces,
            reference_residual: started.reference.residual,
            reference_poses: started.reference_poses,
            reference_output: started.reference_output,
            parameters: None,
            last_registration: None,
            latency,
        })
    }

    /// The step between fractions (input `new_fraction`): with parameter estimation, update
    /// the estimate with the fraction's last registration (Eqs. 7-36, 7-37) and rebuild the
    /// nominal model with it; then restart the controller at the model's Eq. (7-38) input
    /// (a fresh EKF: the next fraction has a new body offset), keeping the reference output
    /// `r` and the reference poses of the first fraction.
    pub(crate) fn next_fraction(&mut self) -> Outcome {
        let mut text = String::from("new fraction: reference input of Eq. (7-38)");
        let mut theta = (
            self.nominal.patient.parameters.neck_length_scale,
            self.nominal.patient.parameters.head_mass,
        );
        let mut estimator = self.parameters.clone();
        if let (Some(est), Some((x, u, z, valid))) =
            (estimator.as_mut(), self.last_registration.as_ref())
        {
            match est.update_fraction(&self.nominal.patient, x, u, z, valid) {
                Ok(_) if est.theta[0] > 0.5 && est.theta[0] < 1.5 && est.theta[1] > 0.0 => {
                    theta = (est.theta[0], est.theta[1]);
                    text = format!(
                        "new fraction: parameters estimated (neck length scale {:.4}, head mass {:.3} kg)",
                        theta.0, theta.1
                    );
                }
                Ok(_) => {
                    text = format!(
                        "new fraction: parameter estimate out of range ({:?}) discarded",
                        est.theta.as_slice()
                    );
                    estimator = self.parameters.clone();
                }
                Err(e) => {
                    text = format!("new fraction: parameter update failed ({e}), kept");
                    estimator = self.parameters.clone();
                }
            }
        }
        self.restart(theta, estimator, text)
    }

    /// The second half of [`Core::next_fraction`]: the nominal model with `theta`, its Eq.
    /// (7-38) input and a fresh controller, carrying the journal, `estimator` and the reference
    /// poses over. If the nominal model refuses `theta` (an estimate), the estimate is
    /// discarded and the parameters of the fraction just ended are kept.
    pub(crate) fn restart(
        &mut self,
        mut theta: (f64, f64),
        mut estimator: Option<controller::ParameterEstimator>,
        mut text: String,
    ) -> Outcome {
        let poses = self.reference_poses;
        let kept = (
            self.nominal.patient.parameters.neck_length_scale,
            self.nominal.patient.parameters.head_mass,
        );
        // The membranes depend on the configuration only, which a new fraction keeps.
        let membranes = || Some(self.nominal.patient.membranes.clone());
        let started = match Core::start_with(
            self.config.clone(),
            theta,
            Some(self.reference_output.clone()),
            membranes(),
        ) {
            // The estimate passed the range check but the nominal model refuses it (e.g. no
            // Eq. 7-38 input within the force bounds for that head mass): discard it and
            // restart with the parameters of the fraction just ended, which the nominal model
            // accepted, rather than hold the last command (after a release: every membrane
            // deflated, for the whole next fraction).
            Err(e) if theta != kept => {
                text = format!(
                    "new fraction: nominal model with the estimate {theta:?} refused ({e}); estimate discarded, parameters {kept:?} kept"
                );
                estimator = self.parameters.clone();
                theta = kept;
                Core::start_with(
                    self.config.clone(),
                    kept,
                    Some(self.reference_output.clone()),
                    membranes(),
                )
            }
            other => other,
        };
        match started {
            Ok(mut core) => {
                core.journal = std::mem::take(&mut self.journal);
                core.parameters = estimator;
                core.reference_poses = poses;
                *self = core;
                Outcome {
                    command: controller::input(&Pose::zeros(), &self.reference_input),
                    predicted_force: self.reference_forces,
                    status: STATUS_INITIALIZED,
                    repeat: false,
                    text,
                }
            }
            Err(e) => Outcome {
                command: *self.controller.input(),
                predicted_force: Pistons::repeat(f64::NAN),
                status: STATUS_MODEL_FAILURE,
                repeat: true,
                text: format!("new fraction: nominal model with {theta:?} refused ({e}); kept"),
            },
        }
    }

    /// One correction iteration. On a nominal-model failure the controller is rolled back and
    /// the command held (status 6).
    pub(crate) fn step(&mut self, entry: Entry) -> Outcome {
        let obs = entry.observation();
        let new_fraction = entry.new_fraction;
        self.journal.push(entry);
        if new_fraction {
            self.latency.clear();
            return self.next_fraction();
        }
        let u = *self.controller.input();
        if self.latency.hold(obs.kill) {
            return Outcome {
                command: u,
                predicted_force: Pistons::repeat(f64::NAN),
                status: status_code(controller::Status::RepeatMeasurement),
                repeat: true,
                text: format!(
                    "waiting for the registration after the last correction (measurement_latency \
                     {}: {} more step(s))",
                    self.latency.steps(),
                    self.latency.waiting()
                ),
            };
        }
        let model = Memo::new(&self.nominal, self.config.exact_output_jacobian);
        match face::step_or_roll_back(&mut self.controller, &model, &obs) {
            Ok(out) => {
                self.latency.stepped(out.command != u, obs.kill);
                // Eq. (7-37): the last registration of the fraction, with the estimate after
                // it and the input it was taken under.
                if let Some(x) = out.estimate {
                    if obs.valid.iter().any(|&v| v) && !obs.kill {
                        self.last_registration = Some((x, u, obs.poses.clone(), obs.valid.clone()));
                    }
                }
                Outcome {
                    command: out.command,
                    predicted_force: out.predicted_force,
                    status: status_code(out.status),
                    repeat: out.repeat_measurement,
                    text: status_text(out.status).to_string(),
                }
            }
            Err(e) => Outcome {
                command: u,
                predicted_force: Pistons::repeat(f64::NAN),
                status: STATUS_MODEL_FAILURE,
                repeat: true,
                text: format!("model failure, command held: {e}"),
            },
        }
    }

    /// Rebuild from the configuration and replay the journal (deserialization).
    pub(crate) fn replay(config: Config, journal: Vec<Entry>) -> Result<Self, ModelError> {
        let mut core = Core::build(config)?;
        for e in journal {
            core.step(e);
        }
        Ok(core)
    }
}

/// The nominal model with its last equilibrium remembered, for one iteration, and `C_k` by
/// `exact_output_jacobian` ([`face::Remembered`], shared with `cradle`'s monolithic runner).
pub(crate) type Memo<'a> = face::Remembered<'a, Nominal>;

/// Serialized form of [`Core`]: the configuration and the journal (see the crate docs).
#[derive(Serialize, Deserialize)]
pub(crate) struct Journal {
    pub(crate) config: Config,
    pub(crate) journal: Vec<Entry>,
}

impl Serialize for Core {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        Journal {
            config: self.config.clone(),
            journal: self.journal.clone(),
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for Core {
    /// Checks the journal ([`Journal::validate`]) before it is replayed: a damaged state is
    /// an error naming what is wrong, never a panic inside the replay.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let j = Journal::deserialize(d)?;
        j.validate().map_err(fmu_runtime::ffi::invalid_state)?;
        Core::replay(j.config, j.journal).map_err(fmu_runtime::ffi::invalid_state)
    }
}

impl Journal {
    /// What [`Core::replay`] relies on: a configuration that [`Config::from_vars`] could
    /// have made ([`Config::validate`]) and entries with one pose and one validity flag per
    /// ROI in use, every number finite (the runtime refuses non-finite inputs).
    pub(crate) fn validate(&self) -> Result<(), String> {
        self.config
            .validate()
            .map_err(|e| format!("controller configuration: {e}"))?;
        let n = self.config.rois.len();
        for (k, e) in self.journal.iter().enumerate() {
            let bad = |what: String| Err(format!("controller journal entry {k}: {what}"));
            if e.poses.len() != n || e.valid.len() != n {
                return bad(format!(
                    "{} poses and {} validity flags for {n} ROIs in use",
                    e.poses.len(),
                    e.valid.len()
                ));
            }
            let finite = e.poses.iter().flatten().all(|v| v.is_finite())
                && e.forces.iter().all(|v| v.is_finite())
                && e.couch.iter().all(|v| v.is_finite());
            if !finite {
                return bad("a pose, force or couch pose is not finite".into());
            }
        }
        Ok(())
    }
}
