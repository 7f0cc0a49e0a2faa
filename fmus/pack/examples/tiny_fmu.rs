//! A tiny FMU for the packager's tests: a gain `y = k u` with one resource file.
use fmu_runtime::{Model, ModelError, ModelInfo};
use std::path::Path;

fmu_runtime::variables! {
    pub struct GainVars {
        /// Input <u> & "quotes"
        u: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Gain k
        k: f64 = 2.0 => parameter().min(0.0),
        /// Output y = k u
        y: f64 = 0.0 => output().unit("rad").depends_on(&["u"]),
    }
}

#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub struct Gain;

impl Model for Gain {
    type Vars = GainVars;
    const INFO: ModelInfo = ModelInfo {
        model_name: "Gain",
        model_identifier: "gain",
        description: "y = k u",
        default_step: 0.01,
        default_stop: 1.0,
    };
    fn new(_: &GainVars, _: Option<&Path>) -> Result<Self, ModelError> {
        Ok(Gain)
    }
    fn exit_initialization(&mut self, v: &mut GainVars) -> Result<(), ModelError> {
        self.update_outputs(v)
    }
    fn update_outputs(&mut self, v: &mut GainVars) -> Result<(), ModelError> {
        v.y = v.k * v.u;
        Ok(())
    }
    fn do_step(&mut self, _: f64, _: f64, v: &mut GainVars) -> Result<(), ModelError> {
        self.update_outputs(v)
    }
    fn write_resources(dir: &Path) -> Result<(), String> {
        std::fs::create_dir_all(dir.join("tables")).map_err(|e| e.to_string())?;
        std::fs::write(dir.join("tables/gain.csv"), "k\n2\n").map_err(|e| e.to_string())?;
        std::fs::write(dir.join("README.txt"), "resources of Gain\n").map_err(|e| e.to_string())
    }
}

fmu_runtime::export_fmu!(Gain);
