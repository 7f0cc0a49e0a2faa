//! A tiny test model: a first-order lag `y' = (u - y)/tau` integrated exactly over each step
//! (y(t+h) = u + (y(t) - u) exp(-h/tau)), plus a direct-feedthrough output `sum = u + offset`
//! and variables of every type, so that each runtime check has something to bite on.
#![allow(dead_code)]

use fmu_runtime::{Model, ModelError, ModelInfo};
use std::path::{Path, PathBuf};

fmu_runtime::variables! {
    pub struct LagVars {
        /// Input u
        u: f64 = 0.0 => input().unit("m").display("mm").min(-10.0).max(10.0),
        /// Time constant tau
        tau: f64 = 1.0 => parameter().unit("s").min(1e-3),
        /// Offset added to u in `sum`
        offset: f64 = 0.5 => parameter().tunable().unit("m"),
        /// Lagged output y
        y: f64 = 0.0 => output().unit("m"),
        /// Direct feedthrough u + offset
        sum: f64 = 0.0 => output().unit("m").depends_on(&["u"]),
        /// 1/tau, computed at initialization
        rate: f64 = 0.0 => calculated_parameter().unit("1/s"),
        /// Number of steps taken
        steps: i32 = 0 => output(),
        /// Mode switch, 0..3
        mode: i32 = 1 => input().min(0.0).max(3.0),
        /// Panic in the next step (to test panic handling)
        panic_next: bool = false => input(),
        /// Discard the next step
        discard_next: bool = false => input(),
        /// A label
        label: String = "lag".to_string() => parameter(),
        /// Echo of label, in upper case
        echo: String = String::new() => output(),
        /// Internal counter
        calls: i32 = 0 => local(),
    }
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Lag {
    pub resources: Option<PathBuf>,
    pub feedthrough_calls: u32,
    /// `label` in upper case, derived data kept across fmi2Reset ([`Model::reset`]).
    #[serde(skip)]
    pub upper: fmu_runtime::Kept<String>,
    /// How often `upper` was built (kept across resets with it).
    #[serde(skip)]
    pub upper_builds: u32,
}

impl Model for Lag {
    type Vars = LagVars;
    const INFO: ModelInfo = ModelInfo {
        model_name: "Lag",
        model_identifier: "lag",
        description: "First-order lag used to test the cradle FMU runtime",
        default_step: 0.1,
        default_stop: 2.0,
    };

    fn new(_vars: &LagVars, resources: Option<&Path>) -> Result<Self, ModelError> {
        Ok(Lag {
            resources: resources.map(Path::to_path_buf),
            feedthrough_calls: 0,
            upper: Default::default(),
            upper_builds: 0,
        })
    }

    fn reset(&mut self, vars: &LagVars, resources: Option<&Path>) -> Result<(), ModelError> {
        let (upper, builds) = (std::mem::take(&mut self.upper), self.upper_builds);
        *self = Self::new(vars, resources)?;
        self.upper = upper;
        self.upper_builds = builds;
        Ok(())
    }

    fn exit_initialization(&mut self, v: &mut LagVars) -> Result<(), ModelError> {
        if v.label == "refuse" {
            return Err(ModelError::Error(
                "label `refuse` refuses initialization".into(),
            ));
        }
        if v.tau <= 0.0 {
            return Err(ModelError::Error(format!(
                "tau = {} must be positive",
                v.tau
            )));
        }
        v.rate = 1.0 / v.tau;
        v.y = v.u;
        let builds = &mut self.upper_builds;
        let upper = self.upper.get_or_try_insert(&v.label, || {
            *builds += 1;
            Ok::<_, ModelError>(v.label.to_uppercase())
        })?;
        v.echo = upper.as_ref().clone();
        self.update_outputs(v)
    }

    fn update_outputs(&mut self, v: &mut LagVars) -> Result<(), ModelError> {
        self.feedthrough_calls += 1;
        v.sum = v.u + v.offset;
        Ok(())
    }

    fn do_step(&mut self, _t: f64, h: f64, v: &mut LagVars) -> Result<(), ModelError> {
        if v.panic_next {
            panic!("model asked to panic");
        }
        if v.discard_next {
            v.discard_next = false;
            return Err(ModelError::Discard("asked to discard".into()));
        }
        // Exact solution of y' = (u - y)/tau with u held constant over the step.
        v.y = v.u + (v.y - v.u) * (-h / v.tau).exp();
        v.steps += 1;
        v.calls += 1;
        Ok(())
    }

    fn write_resources(dir: &Path) -> Result<(), String> {
        std::fs::write(dir.join("table.txt"), "1 2 3\n").map_err(|e| e.to_string())
    }
}

/// A second model over the same variables (so another GUID) whose creation fails or panics
/// on request, through the resource path: `/fail` -> `ModelError::Error`, `/panic` -> panic.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Twin(Lag);

impl Model for Twin {
    type Vars = LagVars;
    const INFO: ModelInfo = ModelInfo {
        model_name: "Twin",
        model_identifier: "twin",
        ..Lag::INFO
    };

    fn new(vars: &LagVars, resources: Option<&Path>) -> Result<Self, ModelError> {
        match resources.and_then(Path::to_str) {
            Some("/fail") => Err(ModelError::Error("cannot open /fail".into())),
            Some("/panic") => panic!("twin panics on creation"),
            _ => Ok(Twin(Lag::new(vars, resources)?)),
        }
    }
    fn exit_initialization(&mut self, v: &mut LagVars) -> Result<(), ModelError> {
        self.0.exit_initialization(v)
    }
    fn do_step(&mut self, t: f64, h: f64, v: &mut LagVars) -> Result<(), ModelError> {
        self.0.do_step(t, h, v)
    }
}
