//! The figures' data, computed from the actuator model before anything is drawn: inflation
//! curves, preload stiffness, the sensor reading and the gap estimates.

use membrane::design::{self};
use membrane::{Actuator, ActuatorParams};

use super::{membrane_err, ActuatorError, Tables};

/// One curve: a label and its points in SI units (x, y).
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// Legend text.
    pub label: String,
    /// Points (x, y).
    pub points: Vec<(f64, f64)>,
}

/// Fig. 5-9 data: gauge pressure \[Pa\] against input u for free inflation and, per gap, for
/// constrained inflation with each contact model.
#[derive(Debug, Clone, PartialEq)]
pub struct InflationCurves {
    /// Free inflation P(u).
    pub free: Vec<(f64, f64)>,
    /// Per gap \[m\]: the no-slip isoline P(u) against a plate at that gap.
    pub no_slip: Vec<(f64, Vec<(f64, f64)>)>,
    /// Per gap \[m\]: the frictionless isoline.
    pub frictionless: Vec<(f64, Vec<(f64, f64)>)>,
}

/// Inputs 0, 1/(n-1), ..., 1.
fn inputs(n: usize) -> Vec<f64> {
    (0..n).map(|i| i as f64 / (n - 1) as f64).collect()
}

/// Pressure along inflation (u from 0 to 1) against a plate at `gap`. A state the model cannot
/// give (past the free-inflation limit point, contact radius beyond the table) ends the curve:
/// the isoline is drawn as far as the model is valid.
fn isoline(act: &Actuator, gap: f64, us: &[f64]) -> Vec<(f64, f64)> {
    let gas = act.nominal_gas();
    us.iter()
        .map_while(|&u| act.state_at_gap(u, gap, gas).ok().map(|s| (u, s.pressure)))
        .collect()
}

/// Fig. 5-9 for the parameter set `params`: free inflation and the isolines at `gaps` \[m\],
/// `n_u` inputs from 0 to 1.
pub fn inflation_curves(
    params: &ActuatorParams,
    tables: &Tables,
    gaps: &[f64],
    n_u: usize,
) -> Result<InflationCurves, ActuatorError> {
    let us = inputs(n_u);
    let ns = Actuator::physical(params.clone(), tables.no_slip.clone())
        .map_err(membrane_err("building the no-slip actuator"))?;
    let free = us
        .iter()
        .map_while(|&u| ns.free_pressure(u).ok().map(|p| (u, p)))
        .collect();
    let no_slip = gaps.iter().map(|&g| (g, isoline(&ns, g, &us))).collect();
    let frictionless = match &tables.frictionless {
        Some(t) => {
            let fr = Actuator::physical(params.clone(), t.clone())
                .map_err(membrane_err("building the frictionless actuator"))?;
            gaps.iter().map(|&g| (g, isoline(&fr, g, &us))).collect()
        }
        None => Vec::new(),
    };
    Ok(InflationCurves {
        free,
        no_slip,
        frictionless,
    })
}

/// Fig. 5-7 data: stiffness \[N/m\] at the preload `force` \[N\] for each gap \[m\]: (gap, k).
pub fn preload_stiffness(
    act: &Actuator,
    force: f64,
    gaps: &[f64],
) -> Result<Vec<(f64, f64)>, ActuatorError> {
    let curve = design::stiffness_at_preload(act, force, gaps).map_err(membrane_err(format!(
        "stiffness at the {force} N preload (R {:.1} mm)",
        act.params().radius * 1e3
    )))?;
    Ok(curve.into_iter().map(|(g, _, k)| (g, k)).collect())
}

/// Full scale of the pressure sensor of the test setup, Fig. 5-10 item 3: 1.2 MPa.
pub const SENSOR_FULL_SCALE: f64 = 1.2e6;
/// Counts of the 10-bit ADC of the ATmega328P micro-controller of Fig. 5-10 item 2.
pub const SENSOR_COUNTS: f64 = 1024.0;

/// A pressure as read by the test setup's sensor: rounded to its resolution full scale / counts
/// (1.17 kPa). Assumption: the sensor spans its full scale over the ADC's full range.
pub fn sensor_reading(pressure: f64) -> f64 {
    let q = SENSOR_FULL_SCALE / SENSOR_COUNTS;
    (pressure / q).round() * q
}

/// Fig. 5-14 data for one true gap: along inflation, the gap estimated from (u, P) with the
/// pressure of the model as read by the sensor ([`sensor_reading`]).
#[derive(Debug, Clone, PartialEq)]
pub struct GapEstimate {
    /// True distance of the contact surface from the clamp plane \[m\].
    pub true_gap: f64,
    /// (u, estimated gap \[m\]).
    pub estimated: Vec<(f64, f64)>,
}

/// Fig. 5-14: for each true gap \[m\], inflate from u = 0 to 1 against the plate, read the
/// pressure through `read` and estimate the gap with [`Actuator::estimate_gap`]. Also returns
/// the free-inflation deflection delta(u) (the estimate's upper bound).
pub fn gap_estimates(
    act: &Actuator,
    true_gaps: &[f64],
    n_u: usize,
    read: impl Fn(f64) -> f64,
) -> (Vec<GapEstimate>, Vec<(f64, f64)>) {
    let us = inputs(n_u);
    let gas = act.nominal_gas();
    let est = true_gaps
        .iter()
        .map(|&g| GapEstimate {
            true_gap: g,
            estimated: us
                .iter()
                .map_while(|&u| {
                    let st = act.state_at_gap(u, g, gas).ok()?;
                    Some((u, st.pressure))
                })
                .filter_map(|(u, p)| act.estimate_gap(u, read(p)).ok().map(|d| (u, d)))
                .collect(),
        })
        .collect();
    let free = us
        .iter()
        .filter_map(|&u| act.free_deflection(u).ok().map(|d| (u, d)))
        .collect();
    (est, free)
}
