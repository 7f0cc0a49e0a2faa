//! Actuator parameters (SI units) and the parameter sets of the thesis (Tables 5-7 and 5-8).

use serde::{Deserialize, Serialize};

use crate::error::{non_negative, positive, MembraneError};

/// Which membrane model evaluates the actuator (Section 5-5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Model {
    /// Spherical-cap approximation, Section 5-5-2.
    Geometric,
    /// Physical model with no-slip contact, Section 5-5-3 (the thesis' fitted model).
    PhysicalNoSlip,
    /// Physical model with frictionless contact, Section 5-5-3.
    PhysicalFrictionless,
}

/// Parameters of one actuator module (membrane, tube, piston; Fig. 5-4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActuatorParams {
    /// Initial membrane thickness h0 \[m\].
    pub thickness: f64,
    /// Clamp radius of the membrane R \[m\].
    pub radius: f64,
    /// Young's modulus of the latex E \[Pa\].
    pub youngs_modulus: f64,
    /// Swept piston volume V_piston = L_piston pi r_piston^2 \[m^3\] (Eq. 5-11).
    pub piston_volume: f64,
    /// Tube (dead) volume V_tube = L_tube pi r_tube^2 \[m^3\] (Eq. 5-11).
    pub tube_volume: f64,
    /// Input offset u_off (Table 5-8): the effective input is u + u_off.
    pub input_offset: f64,
    /// Gauge opening pressure of the relief valve \[Pa\] (Section 5-4-4); `None`: no valve.
    pub relief_pressure: Option<f64>,
    /// Leak rate of air \[kg/s\] for fault studies; 0 for a tight system.
    pub leak_rate: f64,
}

/// Tube volume used for the Table 5-7 actuators: Table 5-7's caption lost its number
/// ("V_tube = mL (L_tube = 2 m)"), so the initial value of Table 5-8, 1.26e-5 m^3, is used.
pub const TABLE_5_7_TUBE_VOLUME: f64 = 1.26e-5;

impl ActuatorParams {
    /// Optimised side actuator, Table 5-7 (h0 0.23 mm, R 39.3 mm, V 73.1 mL, E 1.4 MPa).
    pub fn side_optimal() -> Self {
        Self {
            thickness: 0.23e-3,
            radius: 39.3e-3,
            youngs_modulus: 1.4e6,
            piston_volume: 73.1e-6,
            tube_volume: TABLE_5_7_TUBE_VOLUME,
            input_offset: 0.0,
            relief_pressure: None,
            leak_rate: 0.0,
        }
    }

    /// Optimised back actuator, Table 5-7 (h0 0.23 mm, R 58.4 mm, V 144.5 mL, E 1.4 MPa).
    pub fn back_optimal() -> Self {
        Self {
            radius: 58.4e-3,
            piston_volume: 144.5e-6,
            ..Self::side_optimal()
        }
    }

    /// The side actuator that was built and tested (Section 5-7: h0 0.26 mm, R 25.0 mm,
    /// V 21.8 mL) with the initial values of Table 5-8 (E 1.4 MPa, u_off 0, V_tube 1.26e-5 m^3).
    pub fn tested_side_initial() -> Self {
        Self {
            thickness: 0.26e-3,
            radius: 25.0e-3,
            youngs_modulus: 1.4e6,
            piston_volume: 21.8e-6,
            tube_volume: 1.26e-5,
            input_offset: 0.0,
            relief_pressure: None,
            leak_rate: 0.0,
        }
    }

    /// The tested side actuator with the fitted values of Table 5-8
    /// (E 1.57 MPa, u_off 0.05, V_tube 1.25e-5 m^3).
    pub fn tested_side_fitted() -> Self {
        Self {
            youngs_modulus: 1.57e6,
            input_offset: 0.05,
            tube_volume: 1.25e-5,
            ..Self::tested_side_initial()
        }
    }

    /// Check every parameter; the error names the first one at fault.
    pub fn validate(&self) -> Result<(), MembraneError> {
        positive("h0 (thickness)", self.thickness)?;
        positive("R (radius)", self.radius)?;
        positive("E (youngs_modulus)", self.youngs_modulus)?;
        non_negative("V_piston (piston_volume)", self.piston_volume)?;
        non_negative("V_tube (tube_volume)", self.tube_volume)?;
        positive("V_piston + V_tube", self.piston_volume + self.tube_volume)?;
        non_negative("u_off (input_offset)", self.input_offset)?;
        if self.input_offset >= 1.0 {
            return Err(MembraneError::InvalidParameter {
                name: "u_off (input_offset)",
                value: self.input_offset,
                reason: "must be < 1",
            });
        }
        if let Some(p) = self.relief_pressure {
            positive("relief_pressure", p)?;
        }
        non_negative("leak_rate", self.leak_rate)?;
        Ok(())
    }

    /// Pressure scale E h0 / R \[Pa\] of the dimensionless model.
    pub fn pressure_scale(&self) -> f64 {
        self.youngs_modulus * self.thickness / self.radius
    }

    /// V_atm of Eq. (5-12): system volume at atmospheric pressure with a flat membrane
    /// (u_eff = 0), V_piston + V_tube \[m^3\]. It is also the nominal air charge.
    pub fn atmospheric_volume(&self) -> f64 {
        self.piston_volume + self.tube_volume
    }
}
