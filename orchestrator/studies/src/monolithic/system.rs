//! One worker's system of Fig. 7-1 linked directly ([`System`]), and the trial run on it
//! ([`run_trial`]).

use anatomy::actuator::COUNT;
use controller::{Observation, Pistons, Pose};
use nalgebra::Vector3;
use patient::nominal::Nominal;

use master::algorithm::{
    component_seed, draw_body_offsets, force_noise_sd, COUCH_SALT, MEMBRANE_SALT, XRAY_SALT,
};
use master::observer::{IterationRecord, RoiRecord, TrialOutcome, TrialRecord};
use master::scenario::{Roi, Scenario, StopRule};

use super::controller_unit::ControllerUnit;
use super::plant::{ForceSensor, Plant};

use super::models::Models;
use super::{fail, Failure};

/// The X-ray's outputs after a measurement.
#[derive(Debug, Clone, Copy, Default)]
struct Measured {
    pub(super) poses: [[f64; 6]; 4],
    pub(super) valid: [bool; 4],
}

/// One worker's system: the components of Fig. 7-1 linked directly. `Clone` copies the whole
/// state (random generators included), so an iteration can be repeated from a saved state.
#[derive(Debug, Clone)]
pub struct System<'m> {
    models: &'m Models,
    controller: Option<ControllerUnit>,
    couch: Option<couch::Couch>,
    xray: Option<xray::XRay>,
    plant: Option<Plant>,
    sensors: Vec<ForceSensor>,
    couch_pose: [f64; 6],
    measured: Measured,
    /// Wall time of the four parts of the last [`System::iterate`] (couch, anatomy and
    /// membranes, X-ray, controller), s: where an iteration's time goes.
    pub last_timing: [f64; 4],
    /// The planned reference of the last scenario planned ([`System::planned_reference`]),
    /// with what it was planned from (the planning bindings, formatted).
    planned: Option<(String, [[f64; 6]; 4])>,
}

fn not_initialised(component: &'static str) -> Failure {
    Failure::Component {
        component,
        message: "step before initialisation".into(),
    }
}

impl<'m> System<'m> {
    pub fn new(models: &'m Models) -> System<'m> {
        System {
            models,
            controller: None,
            couch: None,
            xray: None,
            plant: None,
            sensors: Vec::new(),
            couch_pose: [0.0; 6],
            measured: Measured::default(),
            last_timing: [0.0; 4],
            planned: None,
        }
    }

    /// The planned reference of scenario `s`, as [`master::algorithm::planned_reference`]:
    /// the controller initialised on the scenario (its Eq. 7-38 input, couch command 0), the
    /// couch without execution error executing that command, the plant with the fraction-0
    /// patient and a zero body offset at its equilibrium under that input; its ROI poses
    /// (zero for a ROI the scenario does not measure). Remembered for the scenario.
    pub fn planned_reference(&mut self, s: &Scenario) -> Result<[[f64; 6]; 4], Failure> {
        let seed = s.trial_seed(0);
        let zero = [0.0; 6];
        let key = format!("{:?}", master::algorithm::bindings(s, seed, 0, &zero));
        if let Some((k, p)) = &self.planned {
            if *k == key {
                return Ok(*p);
            }
        }
        let ctl = ControllerUnit::initialise(self.models, s, None)?;
        let cs = couch::CouchSettings {
            sigma: Pose::zeros(),
            ..Default::default()
        };
        let mut c = couch::Couch::new(cs, u64::from(component_seed(seed, COUCH_SALT) as u32))
            .map_err(|e| fail("couch")(e.to_string()))?;
        let e = c
            .execute(&Pose::from_column_slice(&ctl.couch_command))
            .map_err(|e| fail("couch")(e.to_string()))?;
        let mut plant = Plant::initialise(self.models, s, 0, &zero)?;
        plant.step(&e.achieved, &ctl.pistons)?;
        self.planned = Some((key, plant.rois));
        Ok(plant.rois)
    }

    /// The reference pose of each ROI of [`Roi::ALL`] (zero of the errors).
    pub fn reference(&self) -> [[f64; 6]; 4] {
        self.controller
            .as_ref()
            .map_or([[0.0; 6]; 4], |c| c.reference)
    }

    /// The couch command and pistons the controller outputs now (`u^c`, `u^m`).
    pub fn command(&self) -> Option<([f64; 6], [f64; COUNT])> {
        self.controller
            .as_ref()
            .map(|c| (c.couch_command, c.pistons))
    }

    /// What the controller's last step returned (`Err`: the nominal-model failure that made it
    /// hold the command, status 6), for diagnosis.
    pub fn last_step(&self) -> Option<&Result<controller::StepOutput, String>> {
        self.controller.as_ref().and_then(|c| c.last.as_ref())
    }

    /// The controller's nominal model (the patient crate, with the body offset of its last
    /// estimate), for diagnosis.
    pub fn nominal(&self) -> Option<&Nominal> {
        self.controller.as_ref().map(|c| &c.nominal)
    }

    /// The true ROI poses of the plant now (room frame, order of [`Roi::ALL`]) and its `q`.
    pub fn plant_state(&self) -> Option<([[f64; 6]; 4], [f64; 5])> {
        self.plant
            .as_ref()
            .map(|p| (p.rois, std::array::from_fn(|i| p.q[i])))
    }

    /// As [`master::algorithm::start_fraction`]: every component (re-)initialised, the
    /// controller only at the first fraction.
    pub fn start_fraction(
        &mut self,
        s: &Scenario,
        seed: u64,
        fraction: u32,
        offset: &[f64; 6],
    ) -> Result<(), Failure> {
        if fraction == 0 {
            // The co-simulation's planning step (Controller.fmu has use_planned_reference).
            let planned = self.planned_reference(s)?;
            self.controller = Some(ControllerUnit::initialise(self.models, s, Some(&planned))?);
        }
        let reference = self.reference();
        // Couch: Couch.fmu's parameters are its defaults; initialised with command 0.
        let mut cs = couch::CouchSettings::default();
        // The scenario's couch_error = false sets the co-simulation's sigma_* to 0 as well.
        if self.models.variant.exact_couch || !s.couch_error {
            cs.sigma = Pose::zeros();
        }
        let couch_seed = component_seed(seed, COUCH_SALT);
        let c = couch::Couch::new(cs, u64::from(couch_seed as u32))
            .map_err(|e| fail("couch")(e.to_string()))?;
        let limited = c
            .limit(&Pose::zeros())
            .map_err(|e| fail("couch")(e.to_string()))?;
        self.couch_pose = std::array::from_fn(|a| limited.pose[a]);
        self.couch = Some(c);
        // X-ray.
        let mut xs = xray::XRaySettings::default();
        if !s.measurement_noise {
            xs.sigma = Pose::zeros();
        }
        for (i, roi) in Roi::ALL.iter().enumerate() {
            xs.rois[i] = xray::RoiSettings {
                enabled: s.rois.contains(roi),
                dropout: 0.0,
                reference: Vector3::new(reference[i][3], reference[i][4], reference[i][5]),
            };
        }
        let xray_seed = component_seed(seed, XRAY_SALT);
        self.xray = Some(
            xray::XRay::new(xs, u64::from(xray_seed as u32))
                .map_err(|e| fail("xray")(e.to_string()))?,
        );
        self.measured = Measured::default();
        // Anatomy and membranes, with the membranes' force sensors.
        self.plant = Some(Plant::initialise(self.models, s, fraction, offset)?);
        let sd = force_noise_sd(s);
        self.sensors = (0..COUNT as u64)
            .map(|i| ForceSensor::new(sd, component_seed(seed, MEMBRANE_SALT + i)))
            .collect();
        Ok(())
    }

    /// One correction iteration, step `k` (Fig. 7-1): controller -> couch -> anatomy and
    /// membranes -> X-ray -> controller. Returns the equilibrium solver's accepted steps.
    pub fn iterate(&mut self, _k: u64) -> Result<u32, Failure> {
        let t0 = std::time::Instant::now();
        let ctl = self
            .controller
            .as_mut()
            .ok_or(not_initialised("controller"))?;
        // 1. controller -> couch.
        let couch = self.couch.as_mut().ok_or(not_initialised("couch"))?;
        let e = couch
            .execute(&Pose::from_column_slice(&ctl.couch_command))
            .map_err(|e| fail("couch")(e.to_string()))?;
        self.couch_pose = std::array::from_fn(|a| e.achieved[a]);
        let t1 = std::time::Instant::now();
        // 2. anatomy and membranes (the loop's fixed point).
        let plant = self.plant.as_mut().ok_or(not_initialised("anatomy"))?;
        plant.step(&e.achieved, &ctl.pistons)?;
        for sensor in &mut self.sensors {
            sensor.draw(); // the membranes' step: the sample of the new communication point
        }
        let iterations = 1;
        let t2 = std::time::Instant::now();
        // 3. anatomy -> X-ray.
        let xr = self.xray.as_mut().ok_or(not_initialised("xray"))?;
        let truth: [xray::Pose; 4] =
            std::array::from_fn(|i| xray::Pose::from_column_slice(&plant.rois[i]));
        let m = xr
            .measure(&truth)
            .map_err(|e| fail("xray")(e.to_string()))?;
        for (i, reg) in m.rois.iter().enumerate() {
            let p = reg.pose().unwrap_or_else(xray::Pose::zeros);
            self.measured.poses[i] = std::array::from_fn(|a| p[a]);
            self.measured.valid[i] = reg.is_valid();
        }
        let t3 = std::time::Instant::now();
        // 4. X-ray, membranes, couch -> controller.
        let rois = &ctl.config.rois;
        let obs = Observation {
            poses: rois
                .iter()
                .map(|&i| Pose::from_column_slice(&self.measured.poses[i]))
                .collect(),
            valid: rois.iter().map(|&i| self.measured.valid[i]).collect(),
            forces: Pistons::from_iterator(
                (0..COUNT).map(|i| plant.forces[i] + self.sensors[i].noise),
            ),
            couch_pose: Pose::from_column_slice(&self.couch_pose),
            kill: false,
        };
        let true_body = self
            .models
            .force_model_at_true_body
            .then_some(&plant.cfg.body_offset);
        ctl.step(&obs, true_body);
        let t4 = std::time::Instant::now();
        self.last_timing = [t1 - t0, t2 - t1, t3 - t2, t4 - t3].map(|d| d.as_secs_f64());
        Ok(iterations)
    }

    /// The record of the iteration just done (as the co-simulation's observer).
    fn observe(
        &self,
        s: &Scenario,
        fraction: u32,
        iteration: u32,
        loop_iterations: u32,
    ) -> IterationRecord {
        let reference = self.reference();
        let plant = self.plant.as_ref().expect("initialised");
        let mut rois = Vec::new();
        for (i, roi) in Roi::ALL.iter().enumerate() {
            if !s.rois.contains(roi) {
                continue;
            }
            let rel = |p: &[f64; 6]| std::array::from_fn::<f64, 6, _>(|a| p[a] - reference[i][a]);
            rois.push(RoiRecord {
                roi: *roi,
                truth: rel(&plant.rois[i]),
                measured: rel(&self.measured.poses[i]),
                valid: self.measured.valid[i],
            });
        }
        IterationRecord {
            fraction,
            iteration,
            rois,
            forces: plant.forces.to_vec(),
            loop_iterations,
            status: self.controller.as_ref().map(|c| i64::from(c.status)),
            stability_margin: Some(plant.stability_margin),
        }
    }
}

/// Trial `trial` (0-based) of scenario `s`, as [`master::algorithm::run_trial`].
pub fn run_trial(models: &Models, s: &Scenario, trial: u32) -> TrialRecord {
    run_trial_with_commands(models, s, trial).0
}

/// The controller's commands after one iteration: couch `u^c` and pistons `u^m`.
pub type Commands = ([f64; 6], [f64; COUNT]);

/// The commands the controller gave after each iteration of a trial (`u^c`, `u^m`), with the
/// trial's record: for comparisons of the commands themselves.
pub fn run_trial_with_commands(
    models: &Models,
    s: &Scenario,
    trial: u32,
) -> (TrialRecord, Vec<Commands>) {
    let seed = s.trial_seed(u64::from(trial));
    let offsets = draw_body_offsets(seed, &s.body_offset_sd, s.fractions);
    let mut record = TrialRecord {
        trial,
        seed,
        body_offsets: offsets.clone(),
        iterations: Vec::new(),
        outcome: TrialOutcome::Ok,
    };
    let mut commands = Vec::new();
    let mut sys = System::new(models);
    let mut k: u64 = 0;
    let r = (|| -> Result<(), Failure> {
        for (fraction, offset) in offsets.iter().enumerate() {
            let fraction = fraction as u32;
            sys.start_fraction(s, seed, fraction, offset)?;
            for iteration in 0..s.iterations {
                let n = sys.iterate(k)?;
                let it = sys.observe(s, fraction, iteration, n);
                let aligned = it.rois.iter().all(|r| r.measured_within(s));
                let released = it.status == Some(master::algorithm::status_code::RELEASED);
                record.iterations.push(it);
                commands.push(sys.command().expect("initialised"));
                k += 1;
                if released {
                    // As the co-simulation's master (run_fraction): the alignment ends.
                    return Err(master::algorithm::Released { iteration }.into());
                }
                if s.stop_rule == StopRule::Aligned && aligned {
                    break;
                }
            }
        }
        Ok(())
    })();
    if let Err(e) = r {
        record.outcome = TrialOutcome::Failed(e.to_string());
    }
    (record, commands)
}
