//! FMU face of the membrane actuator: the variables of `Membrane.fmu` and their mapping onto the
//! [`membrane`] physics crate (thesis Chapter 5). The interface contract is written out in
//! `fmus/membrane/fmu/README.md`.
//!
//! One model serves all eight actuators (the parameter `set` picks the Table 5-7 side or back
//! actuator). The tables are read at `fmi2ExitInitializationMode`; the outputs are a function of
//! (u, x) and the air charge (direct feedthrough, no stepping); only `fmi2DoStep` changes the
//! charge (relief valve, leak); the force sensor's noise (Section 7-5-1, step 4) is drawn once
//! per communication point. Data flow per call, the cost and the tables' sharing (see
//! `Core`): `docs/membrane.md`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use fmu_runtime::{Kept, ModelError, ModelInfo};
use membrane::params::TABLE_5_7_TUBE_VOLUME;
use membrane::pneumatic::AIR_DENSITY_ATM;
use membrane::{
    table_file, Actuator, ActuatorParams, ActuatorState, Contact, MechanicsTables, MembraneError,
    PneumaticActuator, TableSpec,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// The resource files of the contact tables: no-slip (`model` = 1) and frictionless
/// (`model` = 2), each as text (for people and other readers of the packaged FMU) and in the
/// binary form the instances read (`membrane::table_file`).
pub use membrane::table_file::{
    FRICTIONLESS_TABLES, FRICTIONLESS_TABLES_BINARY, NO_SLIP_TABLES, NO_SLIP_TABLES_BINARY,
};

mod params;
mod tables;
use params::*;
use tables::*;

/// Default force limit the relief valve is set for [N]: the controller's F_max (Table 7-1;
/// the thesis gives no value, 40 N is this project's, as the scenario column `f_max_N`).
/// The master binds each scenario's F_max.
pub const DEFAULT_RELIEF_FORCE: f64 = 40.0;

/// Default force the side set's relief valve must let the membrane press with at the far end
/// of the working range, 15 mm [N]: the largest F_min of the thesis' cases (Fig. 7-8 case 2,
/// 25 N; the controller's F_min bounds the six side actuators, Table 7-1).
pub const DEFAULT_SIDE_HOLD_FORCE: f64 = 25.0;

/// Default force the back set's relief valve must let the membrane press with at the far end
/// of the working range, 15 mm [N]: F_max, 40 N, so that the valve is the one that bounds F_max
/// over 5-15 mm (P_F(5 mm) = 5.02 kPa, the cap of `membrane::design::relief_design`). Not its
/// preload F_g / 2 = 21.4 N (Section 5-4-2), which gives 4.34 kPa: the back pair carries the
/// head's weight (F_g = 42.8 N) and the posterior part of the side membranes' forces, and with
/// the lower valve a correction in `three_roi_double_offset` (trial 72, body offset -13.3 mm CC)
/// pressed the head through A4 onto its shell (342 N on the base plate), where 5.02 kPa holds
/// it on the membrane at 49.1 N (`docs/actuator.md`, relief valve).
pub const DEFAULT_BACK_HOLD_FORCE: f64 = 40.0;

/// The outputs that depend directly on both inputs.
const BOTH: &[&str] = &["piston", "compression"];
/// The outputs of free inflation depend on the piston only.
const PISTON: &[&str] = &["piston"];
/// The echo of the compression input depends on it alone.
const COMPRESSION: &[&str] = &["compression"];

fmu_runtime::variables! {
    /// The variables of the membrane FMU (SI units; display units for people).
    pub struct MembraneVars {
        /// Actuator input u: piston position, 0 retracted .. 1 fully in (Section 5-5), held over the step.
        piston: f64 = 0.5 => input().min(0.0).max(1.0),
        /// Compression x of the membrane by the contact surface, from the free-inflation apex (Fig. 6-4).
        compression: f64 = 0.0 => input().unit("m").display("mm").min(0.0),

        /// Gauge pressure P of the closed system (Eq. 5-12).
        pressure: f64 = 0.0 => output().unit("Pa").display("kPa").depends_on(BOTH),
        /// Clamping force F = P pi a^2 (Eq. 5-13).
        force: f64 = 0.0 => output().unit("N").depends_on(BOTH),
        /// Actuator stiffness k = dF/dx (Eq. 5-14).
        stiffness: f64 = 0.0 => output().unit("N/m").display("kN/m").depends_on(BOTH),
        /// Tangential stiffness k_t of the stuck contact patch (membrane::tangential; docs/contact.md); 0 without contact.
        tangential_stiffness: f64 = 0.0 => output().unit("N/m").display("kN/m").depends_on(BOTH),
        /// Free-inflation deflection delta(u) of the membrane apex with the current air charge.
        free_deflection: f64 = 0.0 => output().unit("m").display("mm").depends_on(PISTON),
        /// Curvature kappa(u) = 1/R0(u) of the free-inflation sphere (Eq. 5-9); 0 for a flat membrane.
        sphere_curvature: f64 = 0.0 => output().unit("1/m").depends_on(PISTON),
        /// Radius a of the contact area with the contact surface (0 without contact).
        contact_radius: f64 = 0.0 => output().unit("m").display("mm").depends_on(BOTH),
        /// Volume V_mem enclosed by the membrane.
        membrane_volume: f64 = 0.0 => output().unit("m3").display("mL").depends_on(BOTH),
        /// Distance d = delta(u) - x of the contact surface from the clamp plane.
        gap: f64 = 0.0 => output().unit("m").display("mm").depends_on(BOTH),
        /// Distance of the contact surface estimated from input and pressure (Section 5-7-4), nominal air charge.
        estimated_gap: f64 = 0.0 => output().unit("m").display("mm").depends_on(BOTH),
        /// True while the pressure would exceed relief_pressure: the valve is open and holds it there.
        relief_valve_open: bool = false => output().depends_on(BOTH),
        /// Air charge of the closed system as volume at atmospheric pressure; changes only in a step.
        air_charge: f64 = 0.0 => output().discrete().unit("m3").display("mL"),

        /// Actuator set of Table 5-7: 1 side (R side_radius, V side_piston_volume), 2 back (back_*).
        set: i32 = 1 => parameter().min(1.0).max(2.0),
        /// Membrane model: 0 geometric (Section 5-5-2), 1 physical no-slip, 2 physical frictionless (5-5-3).
        model: i32 = 1 => parameter().min(0.0).max(2.0),
        /// Initial membrane thickness h0 (Table 5-7: 0.23 mm, both sets).
        thickness: f64 = ActuatorParams::side_optimal().thickness => parameter().unit("m").display("mm").min(0.0),
        /// Membrane radius R of the side set (Table 5-7: 39.3 mm); used when set = 1.
        side_radius: f64 = ActuatorParams::side_optimal().radius => parameter().unit("m").display("mm").min(0.0),
        /// Membrane radius R of the back set (Table 5-7: 58.4 mm); used when set = 2.
        back_radius: f64 = ActuatorParams::back_optimal().radius => parameter().unit("m").display("mm").min(0.0),
        /// Piston volume V_piston of the side set (Table 5-7: 73.1 mL); used when set = 1.
        side_piston_volume: f64 = ActuatorParams::side_optimal().piston_volume => parameter().unit("m3").display("mL").min(0.0),
        /// Piston volume V_piston of the back set (Table 5-7: 144.5 mL); used when set = 2.
        back_piston_volume: f64 = ActuatorParams::back_optimal().piston_volume => parameter().unit("m3").display("mL").min(0.0),
        /// Tube (dead) volume V_tube (Table 5-7's value is lost; Table 5-8's 12.6 mL).
        tube_volume: f64 = TABLE_5_7_TUBE_VOLUME => parameter().unit("m3").display("mL").min(0.0),
        /// Young's modulus E of the latex (Table 5-7: 1.4 MPa).
        youngs_modulus: f64 = ActuatorParams::side_optimal().youngs_modulus => parameter().unit("Pa").min(0.0),
        /// Input offset u_off (Table 5-8): the effective input is u + u_off, in [0, 1).
        input_offset: f64 = 0.0 => parameter().min(0.0).max(1.0),
        /// Whether a relief valve is fitted (Section 5-4-4; fitted by default, false: the thesis' simulated system).
        relief_valve: bool = true => parameter(),
        /// Gauge opening pressure P_r of the relief valve (Section 5-4-4, Eq. 5-13): the lowest at which the membrane presses with 1.05 times the set's hold force (side_hold_force, back_hold_force) at 15 mm, the far end of the working range, but at least relief_force / (pi R^2) and at most the pressure at which the valve-open force P A(d, P) reaches relief_force at 5 mm (membrane::design::relief_design, docs/actuator.md); 0 without a valve.
        relief_pressure: f64 = 0.0 => calculated_parameter().unit("Pa").display("kPa"),
        /// Air leak for fault studies, as volume at atmospheric pressure per second; tunable.
        leak_rate: f64 = 0.0 => parameter().tunable().unit("m3/s").display("mL/s").min(0.0),

        /// Membrane radius R in use (side_radius or back_radius, by set).
        radius: f64 = 0.0 => calculated_parameter().unit("m").display("mm"),
        /// Piston volume V_piston in use (side_piston_volume or back_piston_volume, by set).
        piston_volume: f64 = 0.0 => calculated_parameter().unit("m3").display("mL"),
        /// Free deflection at the limit point of free inflation of the chosen model (Section 5-5-4).
        limit_deflection: f64 = 0.0 => calculated_parameter().unit("m").display("mm"),
        /// Gauge pressure at the limit point of free inflation of the chosen model (Section 5-5-4).
        limit_pressure: f64 = 0.0 => calculated_parameter().unit("Pa").display("kPa"),

        // Later additions, declared last so that the value references above stay as they were.
        /// The compression input x at which force and stiffness were evaluated (an echo): the
        /// linearised spring is F(x') = force + stiffness (x' - evaluated_compression).
        evaluated_compression: f64 = 0.0 => output().unit("m").display("mm").depends_on(COMPRESSION),
        /// Whether estimated_gap is computed (Section 5-7-4 estimator, most of the cost of a physical-model read); false: estimated_gap is 0.
        gap_estimate: bool = true => parameter(),
        /// Force as the sensor measures it: force + v_F, v_F ~ N(0, force_noise_sd^2) drawn once per communication point (Section 7-5-1, step 4).
        measured_force: f64 = 0.0 => output().unit("N").depends_on(BOTH),
        /// Standard deviation of the force sensor noise v_F (the thesis' simulations: 1 N); 0: measured_force = force.
        force_noise_sd: f64 = 0.0 => parameter().unit("N").min(0.0),
        /// Seed of the force-noise generator (ChaCha8); equal seeds give identical noise, so give each membrane instance its own.
        seed: i32 = 1 => parameter(),
        /// Why the last fmi2ExitInitializationMode, fmi2DoStep or update of the direct-feedthrough outputs was refused (MembraneStatus): 0 not refused, 1 invalid parameter or missing tables, 2 compression outside [0, delta(u)], 3 beyond the tables' range, 4 no state at these inputs (limit point, shooting, integration, not finite), 5 other. Set before the call returns; it depends on no input, so it can be read after the refusal (after fmi2Discard, and after fmi2Error as the FMI 2.0 state table allows, for diagnosis).
        status: i32 = 0 => output().min(0.0).max(5.0),
        /// Force limit F_max the relief valve is set for (Section 5-4-4): the valve-open force P_r A(d, P_r) (Eq. 5-13) stays within it at every gap d from where P_F(d) = relief_pressure up (5 mm at the latest, at every gap down to pressed flat if relief_pressure <= relief_force / (pi R^2)).
        relief_force: f64 = DEFAULT_RELIEF_FORCE => parameter().unit("N").min(0.0),
        /// The part of force carried by the base plate behind a membrane pressed flat (compression beyond free_deflection); force - base_plate_force is the membrane's own P A (Eq. 5-13), which the relief valve limits.
        base_plate_force: f64 = 0.0 => output().unit("N").depends_on(BOTH),
        /// Force the side set's relief valve must let the membrane press with at 15 mm, the far end of the working range (the largest F_min of the thesis' cases, Fig. 7-8 case 2); used when set = 1 (relief_pressure).
        side_hold_force: f64 = DEFAULT_SIDE_HOLD_FORCE => parameter().unit("N").min(0.0),
        /// Force the back set's relief valve must let the membrane press with at 15 mm, the far end of the working range: F_max, 40 N, so that the back valve is the one bounding F_max over 5-15 mm (a valve set for the back preload F_g / 2 = 21.4 N lets the head through onto the shell under a large offset, docs/actuator.md); used when set = 2 (relief_pressure).
        back_hold_force: f64 = DEFAULT_BACK_HOLD_FORCE => parameter().unit("N").min(0.0),
    }
}

/// The membrane model behind `Membrane.fmu`. Before initialization there is only the resource
/// folder; the actuator is built from the parameters at the end of initialization.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MembraneFmu {
    resources: Option<PathBuf>,
    core: Option<Core>,
    /// The tables and the library's actuator for the last (parameters, model), kept across
    /// fmi2Reset: a trial with the same parameters does not read and parse the tables nor
    /// build the actuator again. Both are pure functions of the parameters and the resource
    /// file (compared bit for bit); not serialized.
    #[serde(skip)]
    built: Kept<(Option<TableRef>, Actuator)>,
}

/// The initialized actuator: its parameters, the tables of its model, its air charge, and the
/// library's [`Actuator`] built from them.
///
/// Serialized (fmi2SerializeFMUstate) are the parameters, the air bookkeeping, the force
/// sensor's generator and a [`TableRef`] naming the tables; the actuator and the tables
/// themselves are derived data and skipped. On deserialization into an instance
/// ([`fmu_runtime::Model::deserialized`]) the tables are taken from that instance if it holds
/// the same ones (same fingerprint), else read from that instance's resource folder (the file
/// must have the recorded fingerprint); the actuator is rebuilt at the first use. Both are
/// deterministic functions of what was serialized, so a restored state continues
/// bit-identically.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Core {
    params: ActuatorParams,
    /// The tables of a physical model (`None`: geometric model).
    tables: Option<TableRef>,
    /// Air charge [m^3 at P_atm]; V_atm at initialization (Eq. 5-12).
    gas: f64,
    /// Air vented by the relief valve so far [m^3 at P_atm].
    vented: f64,
    /// Air lost by the leak so far [m^3 at P_atm].
    leaked: f64,
    /// Parameter `gap_estimate`: compute `estimated_gap` (Section 5-7-4).
    gap_estimate: bool,
    /// The force sensor's noise: generator and the sample of the current communication point.
    sensor: ForceSensor,
    /// The library's actuator for `params` and the tables, built once (`None` only after
    /// deserialization, until the first use).
    #[serde(skip)]
    actuator: Option<Actuator>,
    /// The last successful evaluation and its inputs: the same (u, x, air charge) is not
    /// evaluated twice (a step after a read at the same inputs, repeated reads). A pure
    /// function of them and of the actuator, so a cache only; emptied with the actuator.
    #[serde(skip)]
    memo: Option<Memo>,
}

/// The force sensor of Section 7-5-1 (step 4): additive Gaussian noise v_F ~ N(0, sd^2) on the
/// measured force, one sample per communication point. `Serialize` captures the generator's
/// exact position, so a restored FMU state continues the same noise sequence.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct ForceSensor {
    /// Standard deviation sd \[N\] (parameter `force_noise_sd`).
    sd: f64,
    rng: ChaCha8Rng,
    /// v_F of the current communication point \[N\].
    noise: f64,
}

/// ChaCha stream of the force-noise generator: keeps it independent of the Couch and XRay
/// generators when the same seed number is given to several FMUs.
const NOISE_STREAM: u64 = 0x6d65_6d62_7261_6e65; // "membrane"

impl ForceSensor {
    /// A sensor seeded with `seed` (the Integer parameter, as the Couch and XRay FMUs take it),
    /// with the sample of the first communication point drawn.
    fn new(sd: f64, seed: i32) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(u64::from(seed as u32));
        rng.set_stream(NOISE_STREAM);
        let mut s = ForceSensor {
            sd,
            rng,
            noise: 0.0,
        };
        s.draw();
        s
    }

    /// Draws v_F for the next communication point (one standard normal per call, whatever sd).
    fn draw(&mut self) {
        let z: f64 = self.rng.sample(StandardNormal);
        self.noise = self.sd * z;
    }
}

/// An evaluation and the (u, x, air charge) it was made at, bit patterns.
#[derive(Debug, Clone, Copy)]
struct Memo {
    key: [u64; 3],
    eval: Evaluation,
}

fn memo_key(u: f64, x: f64, gas: f64) -> [u64; 3] {
    [u.to_bits(), x.to_bits(), gas.to_bits()]
}

/// Everything one evaluation at (u, x) gives the outputs.
#[derive(Debug, Clone, Copy)]
struct Evaluation {
    state: ActuatorState,
    estimated_gap: f64,
    /// k_t of a stuck patch in `state` (`membrane::tangential_stiffness`).
    tangential_stiffness: f64,
}

/// The values of the `status` output: why the membrane refused its last call. The FMU sets
/// it before returning; after a good call it is `Ok`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(i32)]
pub enum MembraneStatus {
    /// The last call was not refused.
    Ok = 0,
    /// A parameter is invalid or the tables it needs are missing (initialisation).
    InvalidParameter = 1,
    /// The compression is outside `[0, delta(u)]` (beyond the free deflection).
    Compression = 2,
    /// The state is beyond the precomputed tables' range.
    TableRange = 3,
    /// No state at these inputs: past the limit point, no convergence, not finite.
    NoState = 4,
    /// Anything else (a call out of order, the leak).
    Other = 5,
}

impl MembraneStatus {
    fn of(e: &MembraneError) -> MembraneStatus {
        match e {
            MembraneError::InvalidParameter { name, .. } if name.starts_with("x ") => {
                MembraneStatus::Compression
            }
            MembraneError::OutOfTableRange { .. } | MembraneError::ContactBeyondTable { .. } => {
                MembraneStatus::TableRange
            }
            _ => MembraneStatus::NoState,
        }
    }
}

/// A refused call: its `status` and its error.
#[derive(Debug)]
struct Refusal {
    status: MembraneStatus,
    error: ModelError,
}

impl From<ModelError> for Refusal {
    fn from(error: ModelError) -> Refusal {
        Refusal {
            status: MembraneStatus::Other,
            error,
        }
    }
}

/// `status` after a call that returned `r`, and its error.
fn settle<T>(vars: &mut MembraneVars, r: Result<T, Refusal>) -> Result<T, ModelError> {
    vars.status = r.as_ref().map_or_else(|e| e.status, |_| MembraneStatus::Ok) as i32;
    r.map_err(|e| e.error)
}

/// A physics refusal at an input point: the master may retry with other inputs (fmi2Discard).
fn input_error(u: f64, x: f64, e: MembraneError) -> Refusal {
    Refusal {
        status: MembraneStatus::of(&e),
        error: ModelError::Discard(format!(
            "inputs piston = {u}, compression = {x} m: {e}; outputs keep their previous values"
        )),
    }
}

impl Core {
    /// The library's actuator for `params` (built once: see [`Core::ready`]).
    fn build(
        params: &ActuatorParams,
        tables: Option<Arc<MechanicsTables>>,
    ) -> Result<Actuator, ModelError> {
        let built = match tables {
            None => Actuator::geometric(params.clone()),
            Some(t) => Actuator::physical(params.clone(), t),
        };
        built.map_err(|e| ModelError::Error(format!("parameters: {e}")))
    }

    /// Builds the actuator if it is missing (after deserialization).
    fn ready(&mut self, resources: Option<&Path>) -> Result<(), ModelError> {
        if self.actuator.is_none() {
            let tables = match &mut self.tables {
                None => None,
                Some(t) => Some(t.attach(None, resources)?),
            };
            self.actuator = Some(Self::build(&self.params, tables)?);
            self.memo = None;
        }
        Ok(())
    }

    /// [`evaluate`] with this core's actuator, through the memo of the last evaluation.
    fn evaluate(&mut self, u: f64, x: f64, gas: f64) -> Result<Evaluation, Refusal> {
        let key = memo_key(u, x, gas);
        if let Some(m) = self.memo.filter(|m| m.key == key) {
            return Ok(m.eval);
        }
        let eval = evaluate(self.act(), u, x, gas, self.gap_estimate)?;
        self.memo = Some(Memo { key, eval });
        Ok(eval)
    }

    /// The actuator; [`Core::ready`] has built it.
    fn act(&self) -> &Actuator {
        self.actuator.as_ref().expect("built by Core::ready")
    }
}

/// The state at input u and compression x with air charge `gas`; every refusal of the physics
/// (beyond the limit point, a contact radius beyond the tables, an invalid input) and every
/// non-finite result is a Discard naming the inputs. A compression beyond delta(u) or past the
/// tables' smallest plate distance is answered by [`membrane::InflatedMembrane::state_extended`]. Without `gap_estimate` the estimated gap is 0.
fn evaluate(
    act: &Actuator,
    u: f64,
    x: f64,
    gas: f64,
    gap_estimate: bool,
) -> Result<Evaluation, Refusal> {
    // Beyond what the model covers (x past delta(u), or a plate closer to the clamp plane than
    // the tables reach) the library's documented contact law answers instead of a refusal:
    // first-order continuation, then the base plate (`membrane::BASE_PLATE_STIFFNESS`).
    let state = act
        .at_input_with_gas(u, gas)
        .and_then(|m| m.state_extended(x))
        .map_err(|e| input_error(u, x, e))?;
    // What a controller would estimate from u and this pressure (Section 5-7-4). A pressure
    // that the estimator's tables cannot place (plate closer than they reach) reports the
    // smallest gap they can: the estimate is bounded there, not refused.
    let estimated_gap = if gap_estimate {
        match act.estimate_gap(u, state.pressure) {
            Err(MembraneError::OutOfTableRange { value, .. }) => value * act.params().radius,
            r => r.map_err(|e| input_error(u, x, e))?,
        }
    } else {
        0.0
    };
    let s = &state;
    let finite = [
        s.pressure,
        s.force,
        s.stiffness,
        s.free_deflection,
        s.sphere_curvature,
        s.contact_radius,
        s.membrane_volume,
        s.gap,
        s.gas_volume,
        estimated_gap,
    ]
    .iter()
    .all(|v| v.is_finite());
    if !finite {
        return Err(input_error(
            u,
            x,
            MembraneError::Integration {
                what: "actuator state",
                detail: format!("non-finite result {state:?}"),
            },
        ));
    }
    Ok(Evaluation {
        tangential_stiffness: membrane::tangential_stiffness(act, &state),
        state,
        estimated_gap,
    })
}

impl MembraneFmu {
    /// The initialized core with its actuator built.
    fn ready(&mut self) -> Result<&mut Core, ModelError> {
        let core = self
            .core
            .as_mut()
            .ok_or_else(|| ModelError::Error("membrane: used before initialization".into()))?;
        core.ready(self.resources.as_deref())?;
        Ok(core)
    }
}

impl fmu_runtime::Model for MembraneFmu {
    type Vars = MembraneVars;
    const INFO: ModelInfo = ModelInfo {
        model_name: "Membrane",
        model_identifier: "Membrane",
        description:
            "Closed-volume pneumatic membrane actuator (thesis Ch. 5): pressure, clamping \
                      force and stiffness at piston input u and compression x (direct \
                      feedthrough), Table 5-7 side or back set, geometric or physical model \
                      (precomputed tables), relief valve and leak.",
        default_step: 1.0,
        default_stop: 6.0,
    };

    fn new(_vars: &MembraneVars, resources: Option<&Path>) -> Result<Self, ModelError> {
        Ok(MembraneFmu {
            resources: resources.map(Path::to_path_buf),
            core: None,
            built: Kept::default(),
        })
    }

    /// A fresh model that keeps the tables and actuator of the last parameters.
    fn reset(&mut self, vars: &MembraneVars, resources: Option<&Path>) -> Result<(), ModelError> {
        let built = std::mem::take(&mut self.built);
        *self = Self::new(vars, resources)?;
        self.built = built;
        Ok(())
    }

    fn exit_initialization(&mut self, vars: &mut MembraneVars) -> Result<(), ModelError> {
        let r = self.initialise(vars);
        settle(vars, r)
    }

    fn update_outputs(&mut self, vars: &mut MembraneVars) -> Result<(), ModelError> {
        let r = self.update(vars);
        settle(vars, r)
    }

    fn do_step(&mut self, _t: f64, h: f64, vars: &mut MembraneVars) -> Result<(), ModelError> {
        let r = self.step(h, vars);
        settle(vars, r)
    }

    /// A decoded FMU state: after initialization there is a core; its actuator parameters
    /// pass the library's checks and are those of the parameters (the relief valve as
    /// `relief_valve` says; `leak_rate` is tunable, so only checked to be >= 0); the air
    /// bookkeeping and the force sensor are finite numbers >= 0 (the noise sample finite);
    /// the tables are those of `model`, by their file name (never another path).
    fn validate(&self, vars: &MembraneVars, initialized: bool) -> Result<(), String> {
        let Some(core) = &self.core else {
            return if initialized {
                Err("membrane: an initialized state without the actuator".into())
            } else {
                Ok(())
            };
        };
        let p = &core.params;
        p.validate()
            .map_err(|e| format!("membrane: parameters: {e}"))?;
        let base = vars
            .actuator_params()
            .map_err(|e| format!("membrane: {e}"))?;
        let same = [
            (p.thickness, base.thickness),
            (p.radius, base.radius),
            (p.youngs_modulus, base.youngs_modulus),
            (p.piston_volume, base.piston_volume),
            (p.tube_volume, base.tube_volume),
            (p.input_offset, base.input_offset),
        ]
        .iter()
        .all(|(a, b)| a.to_bits() == b.to_bits());
        if !same || p.relief_pressure.is_some() != vars.relief_valve {
            return Err(format!(
                "membrane: actuator parameters {p:?} are not those of the parameters"
            ));
        }
        for (name, v) in [
            ("air charge", core.gas),
            ("vented air", core.vented),
            ("leaked air", core.leaked),
            ("force noise sd", core.sensor.sd),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("membrane: {name} = {v} must be finite and >= 0"));
            }
        }
        if !core.sensor.noise.is_finite() {
            return Err(format!(
                "membrane: force noise sample {} is not finite",
                core.sensor.noise
            ));
        }
        let wanted = contact_of(vars.model).map_err(|e| format!("membrane: {e}"))?;
        match (&core.tables, wanted) {
            (None, None) => Ok(()),
            (Some(t), Some((_, file))) if t.key.model == vars.model && t.key.file == file => Ok(()),
            (t, _) => Err(format!(
                "membrane: tables {:?} are not those of model = {}",
                t.as_ref().map(|t| &t.key),
                vars.model
            )),
        }
    }

    /// A deserialized FMU state takes this instance's tables (same fingerprint) or reads them
    /// from this instance's resource folder, and belongs to this instance's folder from now on.
    fn deserialized(
        &mut self,
        instance: &Self,
        resources: Option<&Path>,
    ) -> Result<(), ModelError> {
        self.resources = resources.map(Path::to_path_buf);
        self.built = instance.built.clone();
        if let Some(core) = &mut self.core {
            if let Some(t) = &mut core.tables {
                let own = instance.core.as_ref().and_then(|c| c.tables.as_ref());
                t.attach(own, resources)?;
            }
        }
        Ok(())
    }

    /// Writes the no-slip and the frictionless tables on the default grid of
    /// [`TableSpec::default`]. Deterministic: pure arithmetic, single-threaded, printed with
    /// shortest round-trip formatting, so the packaged FMU is byte-reproducible.
    fn write_resources(dir: &Path) -> Result<(), String> {
        write_tables(dir, &TableSpec::default())
    }
}

impl MembraneFmu {
    fn initialise(&mut self, vars: &mut MembraneVars) -> Result<(), Refusal> {
        let invalid = |error| Refusal {
            status: MembraneStatus::InvalidParameter,
            error,
        };
        let base = vars.actuator_params().map_err(invalid)?;
        let hold = if vars.set == 1 {
            vars.side_hold_force
        } else {
            vars.back_hold_force
        };
        let relief = vars.relief_valve.then_some((vars.relief_force, hold));
        let resources = self.resources.as_deref();
        let built = self
            .built
            .get_or_try_insert(
                &(
                    &base,
                    relief.map(|(f, h)| (f.to_bits(), h.to_bits())),
                    vars.model,
                ),
                || {
                    let tables = match contact_of(vars.model)? {
                        None => None,
                        Some((contact, file)) => {
                            Some(load_tables(resources, vars.model, contact, file)?)
                        }
                    };
                    let data = tables.as_ref().and_then(|t| t.data.clone());
                    let mut actuator = Core::build(&base, data.clone())?;
                    if let Some((force, hold)) = relief {
                        let mut params = base.clone();
                        params.relief_pressure = Some(opening_pressure(&actuator, force, hold)?);
                        actuator = Core::build(&params, data)?;
                    }
                    Ok::<_, ModelError>((tables, actuator))
                },
            )
            .map_err(invalid)?;
        let (tables, actuator) = (built.0.clone(), built.1.clone());
        let params = actuator.params().clone();
        vars.relief_pressure = params.relief_pressure.unwrap_or(0.0);
        let gas = params.atmospheric_volume();
        let (limit_deflection, limit_pressure) = actuator.limit_point();
        let (u, x) = (vars.piston, vars.compression);
        let e = evaluate(&actuator, u, x, gas, vars.gap_estimate).map_err(|r| {
            // Initialization cannot be completed at these start inputs.
            Refusal {
                status: r.status,
                error: ModelError::Error(format!("initialization: {}", r.error)),
            }
        })?;
        vars.radius = params.radius;
        vars.piston_volume = params.piston_volume;
        vars.limit_deflection = limit_deflection;
        vars.limit_pressure = limit_pressure;
        // The sample of the first communication point is drawn here.
        let sensor = ForceSensor::new(vars.force_noise_sd, vars.seed);
        vars.set_outputs(&e, gas, sensor.noise);
        self.core = Some(Core {
            params,
            tables,
            gas,
            vented: 0.0,
            leaked: 0.0,
            gap_estimate: vars.gap_estimate,
            sensor,
            actuator: Some(actuator),
            memo: Some(Memo {
                key: memo_key(u, x, gas),
                eval: e,
            }),
        });
        Ok(())
    }

    fn update(&mut self, vars: &mut MembraneVars) -> Result<(), Refusal> {
        let core = self.ready()?;
        let e = core.evaluate(vars.piston, vars.compression, core.gas)?;
        vars.set_outputs(&e, core.gas, core.sensor.noise);
        Ok(())
    }

    fn step(&mut self, h: f64, vars: &mut MembraneVars) -> Result<(), Refusal> {
        let (u, x) = (vars.piston, vars.compression);
        let core = self.ready()?;
        // Nothing in `core` changes until the step has succeeded (a discard changes nothing).
        let now = core.evaluate(u, x, core.gas)?;
        let (mut gas, mut vented) = (core.gas, core.vented);
        // Relief valve (Section 5-4-4): the air above the charge that holds the opening
        // pressure at this plate position is vented.
        if now.state.relief_open {
            vented += gas - now.state.gas_volume;
            gas = now.state.gas_volume;
        }
        // Leak over the step, through the library's bookkeeping. leak_rate is tunable: a new
        // value needs an actuator built with it (kept only if the step succeeds).
        let rate = leak_mass_rate(vars.leak_rate);
        let changed = rate.to_bits() != core.params.leak_rate.to_bits();
        let actuator = if changed {
            let mut params = core.params.clone();
            params.leak_rate = rate;
            let tables = core.tables.as_ref().and_then(|t| t.data.clone());
            Core::build(&params, tables)?
        } else {
            // Lent to the library's bookkeeping and put back below: no clone, no rebuild.
            core.actuator.take().expect("built by Core::ready")
        };
        let mut pa = PneumaticActuator {
            actuator,
            gas_volume: gas,
            vented,
            leaked: core.leaked,
        };
        let leak = pa.leak(h);
        let PneumaticActuator {
            actuator,
            gas_volume: gas,
            leaked,
            ..
        } = pa;
        let fresh = if changed {
            Some(actuator)
        } else {
            core.actuator = Some(actuator);
            None
        };
        leak.map_err(|e| ModelError::Error(format!("leak over h = {h}: {e}")))?;
        // Outputs at t + h; nothing but the memo has changed yet if this is refused.
        let after = match &fresh {
            Some(a) => evaluate(a, u, x, gas, core.gap_estimate)?,
            None => core.evaluate(u, x, gas)?,
        };
        core.gas = gas;
        core.vented = vented;
        core.leaked = leaked;
        if let Some(a) = fresh {
            core.params.leak_rate = rate;
            core.actuator = Some(a);
            core.memo = Some(Memo {
                key: memo_key(u, x, gas),
                eval: after,
            });
        }
        // The step has succeeded: the sensor's sample for the new communication point.
        core.sensor.draw();
        vars.set_outputs(&after, core.gas, core.sensor.noise);
        Ok(())
    }
}

/// Generates both tables for grid `spec` and writes each in both forms into `dir`: the text
/// form (the format other readers of the FMU use) and the binary form the instances read.
pub fn write_tables(dir: &Path, spec: &TableSpec) -> Result<(), String> {
    for (contact, text, binary) in [
        (Contact::NoSlip, NO_SLIP_TABLES, NO_SLIP_TABLES_BINARY),
        (
            Contact::Frictionless,
            FRICTIONLESS_TABLES,
            FRICTIONLESS_TABLES_BINARY,
        ),
    ] {
        let tables = MechanicsTables::generate(contact, spec)
            .map_err(|e| format!("generating the {contact:?} tables: {e}"))?;
        table_file::save(&tables, &dir.join(text)).map_err(|e| e.to_string())?;
        let path = dir.join(binary);
        let mut bytes = Vec::new();
        table_file::write_tables_binary(&tables, &mut bytes).map_err(|e| e.to_string())?;
        std::fs::write(&path, bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}

// The C entry points are exported by `cdylib/` (Membrane.fmu) and, with the anatomy, by `fmus/plant` (Plant.fmu).

#[cfg(test)]
mod tests;
