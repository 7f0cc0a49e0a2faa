//! The parameters as the library takes them: [`MembraneVars::actuator_params`] checks the
//! variables (an error names the variable) and makes the actuator's parameters; the
//! outputs are written from one evaluation ([`MembraneVars::set_outputs`]).

use super::*;

impl MembraneVars {
    /// The actuator parameters these variables describe, or an error naming the variable.
    pub(crate) fn actuator_params(&self) -> Result<ActuatorParams, ModelError> {
        let (radius, piston_volume) = match self.set {
            1 => (self.side_radius, self.side_piston_volume),
            2 => (self.back_radius, self.back_piston_volume),
            s => {
                return Err(param_error(
                    "set",
                    s,
                    "must be 1 (side actuator) or 2 (back actuator), Table 5-7",
                ))
            }
        };
        positive("thickness", self.thickness, "membrane thickness h0")?;
        positive("side_radius", self.side_radius, "membrane radius R")?;
        positive("back_radius", self.back_radius, "membrane radius R")?;
        positive("youngs_modulus", self.youngs_modulus, "Young's modulus E")?;
        non_negative("side_piston_volume", self.side_piston_volume, "V_piston")?;
        non_negative("back_piston_volume", self.back_piston_volume, "V_piston")?;
        non_negative("tube_volume", self.tube_volume, "V_tube")?;
        if piston_volume + self.tube_volume <= 0.0 {
            let name = if self.set == 1 {
                "side_piston_volume"
            } else {
                "back_piston_volume"
            };
            return Err(param_error(
                name,
                piston_volume,
                "with tube_volume = 0 the system holds no air; V_piston + V_tube must be > 0",
            ));
        }
        if !(0.0..1.0).contains(&self.input_offset) {
            return Err(param_error(
                "input_offset",
                self.input_offset,
                "the input offset u_off must lie in [0, 1)",
            ));
        }
        if self.relief_valve {
            positive(
                "relief_force",
                self.relief_force,
                "force limit of the relief valve",
            )?;
            positive(
                "side_hold_force",
                self.side_hold_force,
                "force the relief valve must hold at 15 mm",
            )?;
            positive(
                "back_hold_force",
                self.back_hold_force,
                "force the relief valve must hold at 15 mm",
            )?;
        }
        non_negative("leak_rate", self.leak_rate, "leak rate")?;
        non_negative(
            "force_noise_sd",
            self.force_noise_sd,
            "standard deviation of the force noise",
        )?;
        let params = ActuatorParams {
            thickness: self.thickness,
            radius,
            youngs_modulus: self.youngs_modulus,
            piston_volume,
            tube_volume: self.tube_volume,
            input_offset: self.input_offset,
            // Chosen from relief_force at initialization (`with_relief_valve`).
            relief_pressure: None,
            leak_rate: leak_mass_rate(self.leak_rate),
        };
        // The library checks the same domain; a refusal here would be a gap in the checks above.
        params
            .validate()
            .map_err(|e| ModelError::Error(format!("parameters: {e}")))?;
        Ok(params)
    }

    pub(crate) fn set_outputs(&mut self, e: &Evaluation, gas: f64, noise: f64) {
        let s = &e.state;
        self.pressure = s.pressure;
        self.force = s.force;
        self.base_plate_force = s.base_plate_force;
        self.measured_force = s.force + noise;
        self.stiffness = s.stiffness;
        self.tangential_stiffness = e.tangential_stiffness;
        self.free_deflection = s.free_deflection;
        self.sphere_curvature = s.sphere_curvature;
        self.contact_radius = s.contact_radius;
        self.membrane_volume = s.membrane_volume;
        self.gap = s.gap;
        self.estimated_gap = e.estimated_gap;
        self.relief_valve_open = s.relief_open;
        self.air_charge = gas;
        self.evaluated_compression = s.compression;
    }
}

/// The opening pressure of a valve set for the force limit `force` [N] that must hold `hold`
/// [N] at the far end of the working range (Section 5-4-4;
/// [`membrane::design::relief_opening_pressure`]; `docs/actuator.md`, relief valve).
pub(crate) fn opening_pressure(
    actuator: &Actuator,
    force: f64,
    hold: f64,
) -> Result<f64, ModelError> {
    membrane::design::relief_opening_pressure(actuator, force, hold)
        .map_err(|e| param_error("relief_force", force, &format!("no opening pressure: {e}")))
}

/// The leak as the library takes it: mass flow [kg/s] of air (volume at P_atm times density).
pub(crate) fn leak_mass_rate(volume_rate: f64) -> f64 {
    volume_rate * AIR_DENSITY_ATM
}

pub(crate) fn param_error(name: &str, value: impl std::fmt::Display, why: &str) -> ModelError {
    ModelError::Error(format!("parameter {name} = {value}: {why}"))
}

pub(crate) fn positive(name: &str, v: f64, what: &str) -> Result<(), ModelError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(param_error(
            name,
            v,
            &format!("{what} must be finite and > 0"),
        ))
    }
}

pub(crate) fn non_negative(name: &str, v: f64, what: &str) -> Result<(), ModelError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(param_error(
            name,
            v,
            &format!("{what} must be finite and >= 0"),
        ))
    }
}
