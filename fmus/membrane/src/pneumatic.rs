//! Closed pneumatic system, Eqs. (5-10)..(5-14): membrane, piston and tube share one air charge.
//!
//! Reading of the thesis used here (documented because the thesis is terse):
//! * The effective piston input is u_eff = u + u_off (Table 5-8). At u_eff = 0 the membrane is
//!   flat and the air is at atmospheric pressure; the fitted u_off > 0 therefore makes "the
//!   membrane start already slightly inflated" at u = 0, as Section 5-7-2 says. (A subtraction
//!   would start it sucked in below flat, contradicting that sentence.)
//! * V_atm, the initial volume of Eq. (5-12), is the volume of the system at atmospheric pressure
//!   with a flat membrane (u_eff = 0): V_atm = V_piston + V_tube (flat membrane encloses nothing).
//! * The air charge is expressed as that volume at atmospheric pressure ("gas volume" below);
//!   venting by the relief valve or a leak lowers it, Boyle's law then reads
//!   (P + P_atm) V = P_atm V_gas, which for V_gas = V_atm is Eq. (5-12).

/// Atmospheric pressure P_atm \[Pa\] (Section 5-5-1).
pub const P_ATM: f64 = 101.3e3;

/// Density of air at P_atm and 20 degC \[kg/m^3\] (ideal gas, M = 28.96 g/mol), used to convert a
/// leak rate in kg/s into a loss of gas volume at atmospheric pressure.
pub const AIR_DENSITY_ATM: f64 = P_ATM * 0.028_964 / (8.314_462 * 293.15);

/// Gauge pressure \[Pa\] of the closed system, Eq. (5-12) with a general air charge:
/// P = P_atm (V_gas / V - 1).
pub fn boyle_pressure(gas_volume: f64, total_volume: f64) -> f64 {
    P_ATM * (gas_volume / total_volume - 1.0)
}

/// d P / d V of Eq. (5-12): -P_atm V_gas / V^2.
pub fn boyle_slope(gas_volume: f64, total_volume: f64) -> f64 {
    -P_ATM * gas_volume / (total_volume * total_volume)
}

/// Total volume of Eq. (5-11): V_mem + (1 - u_eff) V_piston + V_tube.
pub fn total_volume(membrane_volume: f64, u_eff: f64, piston_volume: f64, tube_volume: f64) -> f64 {
    membrane_volume + (1.0 - u_eff) * piston_volume + tube_volume
}

/// Air charge (volume at atmospheric pressure) that is at gauge pressure `p` in `total_volume`.
pub fn gas_volume_at(p: f64, total_volume: f64) -> f64 {
    (p + P_ATM) * total_volume / P_ATM
}
