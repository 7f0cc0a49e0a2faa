//! FMU face of the treatment couch: the variables of `Couch.fmu` and their mapping onto the
//! [`couch`] physics crate. The interface contract is written out in `fmus/couch/README.md`.
//!
//! Per communication step (one correction iteration of Section 7-2): the master sets the
//! commanded pose, `fmi2DoStep` executes it once (travel range, missing axes, execution error)
//! and the achieved pose is readable afterwards. At initialization the achieved pose is the
//! limited command without execution error.

use couch::{Couch, CouchError, CouchSettings, Dof, Pose};
use fmu_runtime::{ModelError, ModelInfo};
use serde::{Deserialize, Serialize};

fmu_runtime::variables! {
    /// The variables of the couch FMU. Poses: Tait-Bryan XYZ, active, extrinsic; frame of
    /// Fig. 6-2 (x LR, y CC, z AP).
    pub struct CouchVars {
        /// Commanded pitch: rotation about x (LR), held over the step.
        command_rx: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Commanded roll: rotation about y (CC), held over the step.
        command_ry: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Commanded yaw: rotation about z (AP, vertical for a supine patient), held over the step.
        command_rz: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Commanded translation along x (LR), held over the step.
        command_tx: f64 = 0.0 => input().unit("m").display("mm"),
        /// Commanded translation along y (CC), held over the step.
        command_ty: f64 = 0.0 => input().unit("m").display("mm"),
        /// Commanded translation along z (AP), held over the step.
        command_tz: f64 = 0.0 => input().unit("m").display("mm"),

        /// Achieved pitch (about x, LR) after the step: limited command plus execution error.
        achieved_rx: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Achieved roll (about y, CC) after the step: limited command plus execution error.
        achieved_ry: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Achieved yaw (about z, AP) after the step: limited command plus execution error.
        achieved_rz: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Achieved translation along x (LR) after the step: limited command plus execution error.
        achieved_tx: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Achieved translation along y (CC) after the step: limited command plus execution error.
        achieved_ty: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Achieved translation along z (AP) after the step: limited command plus execution error.
        achieved_tz: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// True when the last command was limited on any axis: outside the travel range, or a
        /// nonzero pitch/roll for a 4-DOF couch.
        saturated: bool = false => output(),

        /// Seed of the execution-error generator (ChaCha8); equal seeds give identical runs.
        seed: i32 = 1 => parameter(),
        /// Degrees of freedom: 6, or 4 (translations and yaw; pitch rx and roll ry held at 0).
        dof: i32 = 6 => parameter().min(4.0).max(6.0),
        /// Standard deviation of the execution error per rotation axis (Table 3-1: 0.05 deg).
        sigma_rotation: f64 = couch::DEFAULT_SIGMA_ROTATION => parameter().unit("rad").display("deg").min(0.0),
        /// Standard deviation of the execution error per translation axis (Table 3-1: 0.1 mm).
        sigma_translation: f64 = couch::DEFAULT_SIGMA_TRANSLATION => parameter().unit("m").display("mm").min(0.0),
        /// Half travel range of the pitch (about x, LR): the couch reaches -limit..limit.
        limit_rx: f64 = couch::DEFAULT_LIMIT_ROTATION => parameter().unit("rad").display("deg").min(0.0),
        /// Half travel range of the roll (about y, CC).
        limit_ry: f64 = couch::DEFAULT_LIMIT_ROTATION => parameter().unit("rad").display("deg").min(0.0),
        /// Half travel range of the yaw (about z, AP).
        limit_rz: f64 = couch::DEFAULT_LIMIT_ROTATION => parameter().unit("rad").display("deg").min(0.0),
        /// Half travel range along x (LR).
        limit_tx: f64 = couch::DEFAULT_LIMIT_TRANSLATION => parameter().unit("m").display("mm").min(0.0),
        /// Half travel range along y (CC).
        limit_ty: f64 = couch::DEFAULT_LIMIT_TRANSLATION => parameter().unit("m").display("mm").min(0.0),
        /// Half travel range along z (AP).
        limit_tz: f64 = couch::DEFAULT_LIMIT_TRANSLATION => parameter().unit("m").display("mm").min(0.0),
    }
}

/// The couch model behind `Couch.fmu`. The physics object is built from the parameters at
/// the end of initialization; before that there is none.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CouchFmu {
    couch: Option<Couch>,
}

impl CouchVars {
    fn command(&self) -> Pose {
        Pose::new(
            self.command_rx,
            self.command_ry,
            self.command_rz,
            self.command_tx,
            self.command_ty,
            self.command_tz,
        )
    }

    fn set_achieved(&mut self, p: &Pose, saturated: bool) {
        let out = [
            &mut self.achieved_rx,
            &mut self.achieved_ry,
            &mut self.achieved_rz,
            &mut self.achieved_tx,
            &mut self.achieved_ty,
            &mut self.achieved_tz,
        ];
        for (o, v) in out.into_iter().zip(p.iter()) {
            *o = *v;
        }
        self.saturated = saturated;
    }

    /// The physics settings these parameters describe, or an error naming the variable.
    fn settings(&self) -> Result<CouchSettings, ModelError> {
        let dof = Dof::from_count(self.dof).map_err(|e| param_error("dof", &e))?;
        let (sr, st) = (self.sigma_rotation, self.sigma_translation);
        let settings = CouchSettings {
            dof,
            limit: Pose::new(
                self.limit_rx,
                self.limit_ry,
                self.limit_rz,
                self.limit_tx,
                self.limit_ty,
                self.limit_tz,
            ),
            sigma: Pose::new(sr, sr, sr, st, st, st),
        };
        settings.validate().map_err(|e| match &e {
            CouchError::Sigma { axis, .. } if axis.starts_with('r') => {
                param_error("sigma_rotation", &e)
            }
            CouchError::Sigma { .. } => param_error("sigma_translation", &e),
            CouchError::Limit { axis, .. } => param_error(&format!("limit_{axis}"), &e),
            _ => ModelError::Error(e.to_string()),
        })?;
        Ok(settings)
    }
}

fn param_error(variable: &str, e: &CouchError) -> ModelError {
    ModelError::Error(format!("parameter {variable}: {e}"))
}

fn command_error(e: CouchError) -> ModelError {
    match e {
        CouchError::Command { axis, value } => ModelError::Discard(format!(
            "input command_{axis} = {value}: a command must be finite"
        )),
        other => ModelError::Error(other.to_string()),
    }
}

impl fmu_runtime::Model for CouchFmu {
    type Vars = CouchVars;
    const INFO: ModelInfo = ModelInfo {
        model_name: "Couch",
        model_identifier: "Couch",
        description: "Treatment couch (6 or 4 DOF): executes the commanded pose within its travel range, \
                      with Gaussian execution error (Table 3-1). One step = one correction iteration.",
        default_step: 1.0,
        default_stop: 3.0,
    };

    fn new(_vars: &CouchVars, _resources: Option<&std::path::Path>) -> Result<Self, ModelError> {
        Ok(CouchFmu { couch: None })
    }

    fn exit_initialization(&mut self, vars: &mut CouchVars) -> Result<(), ModelError> {
        let couch = Couch::new(vars.settings()?, u64::from(vars.seed as u32))
            .map_err(|e| ModelError::Error(e.to_string()))?;
        // At initialization the couch is where it was told to be, without execution error.
        let limited = couch.limit(&vars.command()).map_err(command_error)?;
        vars.set_achieved(&limited.pose, limited.saturated());
        self.couch = Some(couch);
        Ok(())
    }

    /// A decoded FMU state: after initialization there is a couch, and its settings pass
    /// the checks of [`Couch::new`] (finite limits > 0, finite sigmas >= 0: `clamp` needs
    /// `-limit <= limit`) and are the ones the parameters describe.
    fn validate(&self, vars: &CouchVars, initialized: bool) -> Result<(), String> {
        let Some(couch) = &self.couch else {
            return if initialized {
                Err("couch: an initialized state without the couch".into())
            } else {
                Ok(())
            };
        };
        couch
            .settings()
            .validate()
            .map_err(|e| format!("couch: {e}"))?;
        let described = vars.settings().map_err(|e| format!("couch: {e}"))?;
        if &described != couch.settings() {
            return Err(format!(
                "couch: settings {:?} are not those of the parameters {described:?}",
                couch.settings()
            ));
        }
        Ok(())
    }

    fn do_step(&mut self, _t: f64, _h: f64, vars: &mut CouchVars) -> Result<(), ModelError> {
        let couch = self
            .couch
            .as_mut()
            .ok_or_else(|| ModelError::Error("couch: do_step before initialization".into()))?;
        // Matched in place: moving the Execution out of the Result copies it twice.
        match couch.execute(&vars.command()) {
            Ok(ref e) => {
                vars.set_achieved(&e.achieved, e.limited.saturated());
                Ok(())
            }
            Err(e) => Err(command_error(e)),
        }
    }
}

fmu_runtime::export_fmu!(CouchFmu);

#[cfg(test)]
mod tests {
    use super::*;
    use fmu_runtime::modeldesc::Causality;
    use fmu_runtime::{Kind, Model, Variables};

    fn initialized(vars: &mut CouchVars) -> Result<CouchFmu, ModelError> {
        fmu_runtime::testing::initialized(vars, None)
    }

    fn achieved(v: &CouchVars) -> Pose {
        Pose::new(
            v.achieved_rx,
            v.achieved_ry,
            v.achieved_rz,
            v.achieved_tx,
            v.achieved_ty,
            v.achieved_tz,
        )
    }

    #[test]
    fn declaration_passes_the_runtime_checks_and_describes() {
        assert_eq!(fmu_runtime::check::<CouchVars>(), Vec::<String>::new());
        let xml = fmu_runtime::model_description_xml::<CouchFmu>();
        assert!(xml.contains("modelIdentifier=\"Couch\""), "{xml}");
        assert!(xml.contains("DisplayUnit name=\"deg\""), "{xml}");
    }

    #[test]
    fn declared_interface_is_the_readme_contract() {
        let d = CouchVars::decls();
        let names: Vec<_> = d.iter().map(|v| v.name).collect();
        for axis in couch::AXES {
            for (prefix, causality) in [
                ("command", Causality::Input),
                ("achieved", Causality::Output),
            ] {
                let n = format!("{prefix}_{axis}");
                let v = d
                    .iter()
                    .find(|v| v.name == n)
                    .unwrap_or_else(|| panic!("{n} missing"));
                assert_eq!(v.spec.causality, causality, "{n}");
                assert_eq!(v.kind, Kind::Real);
                let (u, du) = if axis.starts_with('r') {
                    ("rad", "deg")
                } else {
                    ("m", "mm")
                };
                assert_eq!(
                    (v.spec.unit, v.spec.display_unit),
                    (Some(u), Some(du)),
                    "{n}"
                );
            }
        }
        assert!(names.contains(&"saturated") && names.contains(&"seed") && names.contains(&"dof"));
        // Every variable has a description, value references are positions.
        for (i, v) in d.iter().enumerate() {
            assert!(!v.description.is_empty(), "{} has no description", v.name);
            assert_eq!(v.value_reference as usize, i);
        }
    }

    #[test]
    fn initialization_gives_the_limited_command_without_noise() {
        let mut v = CouchVars {
            command_rz: 1.0_f64.to_radians(),
            command_ty: 0.08,
            ..Default::default()
        };
        initialized(&mut v).unwrap();
        // +-50 mm default travel: 80 mm is limited to 50 mm; yaw 1 deg is reachable. No noise.
        assert_eq!(
            achieved(&v),
            Pose::new(0.0, 0.0, 1.0_f64.to_radians(), 0.0, 0.05, 0.0)
        );
        assert!(v.saturated);
    }

    #[test]
    fn step_executes_the_command_with_execution_error() {
        let mut v = CouchVars {
            command_tx: 0.01,
            ..Default::default()
        };
        let mut m = initialized(&mut v).unwrap();
        m.do_step(0.0, 1.0, &mut v).unwrap();
        let a = achieved(&v);
        assert!(!v.saturated);
        // Each axis is off by the execution error: nonzero, and (for 0.1 mm / 0.05 deg sigma)
        // well below 1 mm / 1 deg (a 10-sigma event would be needed to exceed it).
        assert!(a[3] != 0.01 && (a[3] - 0.01).abs() < 1e-3, "{a}");
        assert!(a[0] != 0.0 && a[0].abs() < 1.0_f64.to_radians());
        // It equals the physics crate's first draw for the same seed.
        let mut c = Couch::new(CouchSettings::default(), 1).unwrap();
        assert_eq!(a, c.execute(&v.command()).unwrap().achieved);
    }

    #[test]
    fn four_dof_via_parameter() {
        let mut v = CouchVars {
            dof: 4,
            command_rx: 0.5_f64.to_radians(),
            command_rz: 0.5_f64.to_radians(),
            ..Default::default()
        };
        let mut m = initialized(&mut v).unwrap();
        m.do_step(0.0, 1.0, &mut v).unwrap();
        assert_eq!(v.achieved_rx, 0.0);
        assert_eq!(v.achieved_ry, 0.0);
        assert!(v.saturated);
    }

    #[test]
    fn bad_parameters_are_refused_naming_the_variable() {
        fmu_runtime::testing::bad_parameters_are_refused(
            CouchVars::default,
            &[
                ("dof", |v| v.dof = 5),
                ("sigma_rotation", |v| v.sigma_rotation = -0.1),
                ("sigma_translation", |v| v.sigma_translation = -1e-4),
                ("limit_ry", |v| v.limit_ry = 0.0),
                ("limit_tz", |v| v.limit_tz = -0.01),
            ],
            initialized,
        );
    }

    #[test]
    fn model_state_round_trip_resumes_the_stream() {
        let mut v = CouchVars {
            command_ty: 0.02,
            ..Default::default()
        };
        let mut m = initialized(&mut v).unwrap();
        m.do_step(0.0, 1.0, &mut v).unwrap();
        fmu_runtime::testing::round_trip_resumes(&mut m, &mut v, 1..10, |_, _| {});
    }

    // ------------------------------------------ damaged FMU states and random call sequences

    use fmu_runtime::testing::{check_damaged_states, check_fuzz_calls, check_fuzz_states};
    use fmu_runtime::testing::{Master, Run};
    use rand_chacha::rand_core::{RngCore, SeedableRng};

    fn ready(m: &Master<CouchFmu>, name: &str) -> fmu_runtime::fmi2::fmi2Component {
        m.ready(name, None, &[("seed", 7.0)])
    }

    /// Commands that move every axis, one of them beyond its travel range.
    fn inputs(m: &Master<CouchFmu>, c: fmu_runtime::fmi2::fmi2Component, k: usize) {
        let s = (k as f64 + 1.0).sin();
        for (n, v) in [
            ("command_rx", 0.5_f64.to_radians() * s),
            ("command_ry", -0.3_f64.to_radians()),
            ("command_rz", 4.0_f64.to_radians() * s),
            ("command_tx", 0.01 * s),
            ("command_ty", 0.08),
            ("command_tz", -0.002 * k as f64),
        ] {
            m.set(c, n, v);
        }
    }

    fn run() -> Run<'static, CouchFmu> {
        Run::new(&ready, &inputs, 1.0, 3)
    }

    #[test]
    fn a_damaged_serialized_state_is_refused_and_the_instance_stays_usable() {
        let n = check_damaged_states(&run());
        eprintln!("couch: {n} damaged states refused");
    }

    #[test]
    fn fuzzed_serialized_states_never_reach_a_panic() {
        // The reported failure: a limit made negative (min > max in `clamp`) inside a valid
        // envelope is refused by name.
        let m = Master::<CouchFmu>::new();
        let a = ready(&m, "a");
        let good = m.serialize(a);
        let mut payload = fmu_runtime::ffi::open_state(&good).unwrap().to_vec();
        // The last +-3 deg in the bytes is the couch's own limit of rz (the parameters
        // limit_rx..rz come before the model, the couch's limits rx, ry, rz before its
        // translations and its generator).
        let l = couch::DEFAULT_LIMIT_ROTATION.to_le_bytes();
        let at = payload.windows(8).rposition(|w| w == l).unwrap();
        payload[at..at + 8].copy_from_slice(&(-couch::DEFAULT_LIMIT_ROTATION).to_le_bytes());
        let (st, s) = m.deserialize(a, &fmu_runtime::ffi::seal_state(&payload));
        assert_eq!(st, fmu_runtime::fmi2::fmi2Status::fmi2Error);
        assert!(s.is_null());
        assert!(m.last().contains("travel limit of axis rz"), "{}", m.last());
        assert_eq!(m.step(a, 1.0), fmu_runtime::fmi2::fmi2Status::fmi2OK);
        m.free(a);

        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x17_11);
        let r = check_fuzz_states("couch", &run(), 3000, &mut || rng.next_u64());
        assert!(r.refused_inside > 100, "{r:?}");
    }

    #[test]
    fn random_call_sequences_never_return_fatal() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x17_11_03);
        let r = check_fuzz_calls("couch", &run(), 200, 50, &mut || rng.next_u64());
        // The sequences reach the parts they are for (counts of this seed, with margin).
        assert!(r.steps > 500 && r.error > 1000 && r.mutated > 300, "{r:?}");
    }
}
