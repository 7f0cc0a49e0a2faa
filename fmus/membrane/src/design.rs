//! Actuator design computations, Section 5-4-2 and Fig. 5-7: minimum stiffness from the
//! subconscious neck moments (Table 5-4) and the actuator stiffness at the nominal preload.

use crate::actuator::{Actuator, ActuatorState};
use crate::error::{positive, MembraneError};

/// Head-and-neck dimensions of Fig. 5-2 [m] (median male, [49]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeckDimensions {
    /// L1 [m].
    pub l1: f64,
    /// L2 [m].
    pub l2: f64,
    /// L3 [m].
    pub l3: f64,
    /// L4 [m].
    pub l4: f64,
}

impl Default for NeckDimensions {
    /// Fig. 5-2: L1 = 65 mm, L2 = 59 mm, L3 = 43 mm, L4 = 57 mm.
    fn default() -> Self {
        Self {
            l1: 0.065,
            l2: 0.059,
            l3: 0.043,
            l4: 0.057,
        }
    }
}

/// Minimum actuator stiffnesses [N/m] of Table 5-4 for extension, lateral bending and axial
/// rotation, from the subconscious moments of Table 5-3 (1.30, 0.64, 0.43 N m), the maximum
/// translation `delta_max` [m] and rotation `theta_max` [rad] (Table 3-1: 0.6 mm, 0.3 deg).
pub fn minimum_stiffness(dim: &NeckDimensions, delta_max: f64, theta_max: f64) -> [f64; 3] {
    let (m_ext, m_lat, m_ax) = (1.30, 0.64, 0.43);
    let s = dim.l1 + dim.l2;
    let extension = m_ext / (dim.l1.powi(2) + s * s) * s / delta_max;
    let lateral = 0.5 * m_lat / (dim.l1.powi(2) + 2.0 * s * s) * s / delta_max;
    let axial = 0.5 * m_ax / (dim.l4.powi(2) + 2.0 * dim.l3.powi(2)) / theta_max;
    [extension, lateral, axial]
}

/// The input u at which the actuator presses with `force` [N] on a surface at `gap` [m]
/// (nominal air charge), and the state there. The force grows with u, so bisection on [0, 1].
pub fn preload_state(
    act: &Actuator,
    gap: f64,
    force: f64,
) -> Result<(f64, ActuatorState), MembraneError> {
    positive("gap", gap)?;
    positive("force", force)?;
    let gas = act.nominal_gas();
    // A contact radius beyond the table means far more force than any preload: count it as
    // "above" so the bisection moves down.
    let f = |u: f64| -> Result<f64, MembraneError> {
        match act.state_at_gap(u, gap, gas) {
            Ok(st) => Ok(st.force - force),
            Err(MembraneError::OutOfTableRange { name, .. }) if name.starts_with("a/R") => {
                Ok(f64::INFINITY)
            }
            Err(e) => Err(e),
        }
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    if f(hi)? < 0.0 {
        return Err(MembraneError::InvalidParameter {
            name: "force",
            value: force,
            reason: "not reached at this gap even at full input u = 1",
        });
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if f(mid)? < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let u = 0.5 * (lo + hi);
    Ok((u, act.state_at_gap(u, gap, gas)?))
}

/// Fig. 5-7: stiffness [N/m] at the preload `force` for each gap [m]: `(gap, u, k)`.
pub fn stiffness_at_preload(
    act: &Actuator,
    force: f64,
    gaps: &[f64],
) -> Result<Vec<(f64, f64, f64)>, MembraneError> {
    gaps.iter()
        .map(|&g| preload_state(act, g, force).map(|(u, st)| (g, u, st.stiffness)))
        .collect()
}
