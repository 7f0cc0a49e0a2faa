//! Actuator design computations, Section 5-4-2 and Fig. 5-7: minimum stiffness from the
//! subconscious neck moments (Table 5-4) and the actuator stiffness at the nominal preload;
//! Section 5-4-4: the relief valve's opening pressure ([`relief_design`]).

use crate::actuator::{Actuator, ActuatorState};
use crate::error::{positive, MembraneError};

/// Head-and-neck dimensions of Fig. 5-2 \[m\] (median male, \[49\]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeckDimensions {
    /// L1 \[m\].
    pub l1: f64,
    /// L2 \[m\].
    pub l2: f64,
    /// L3 \[m\].
    pub l3: f64,
    /// L4 \[m\].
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

/// Minimum actuator stiffnesses \[N/m\] of Table 5-4 for extension, lateral bending and axial
/// rotation, from the subconscious moments of Table 5-3 (1.30, 0.64, 0.43 N m), the maximum
/// translation `delta_max` \[m\] and rotation `theta_max` \[rad\] (Table 3-1: 0.6 mm, 0.3 deg).
pub fn minimum_stiffness(dim: &NeckDimensions, delta_max: f64, theta_max: f64) -> [f64; 3] {
    let (m_ext, m_lat, m_ax) = (1.30, 0.64, 0.43);
    let s = dim.l1 + dim.l2;
    let extension = m_ext / (dim.l1.powi(2) + s * s) * s / delta_max;
    let lateral = 0.5 * m_lat / (dim.l1.powi(2) + 2.0 * s * s) * s / delta_max;
    let axial = 0.5 * m_ax / (dim.l4.powi(2) + 2.0 * dim.l3.powi(2)) / theta_max;
    [extension, lateral, axial]
}

/// Sixty halvings of the bracket `[lo, hi]` of the root of an increasing `f` (`f < 0` below
/// it): the final bracket, as narrow as `f64` resolves on `[0, 1]`.
pub fn bisect<E>(
    f: impl Fn(f64) -> Result<f64, E>,
    mut lo: f64,
    mut hi: f64,
) -> Result<(f64, f64), E> {
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if f(mid)? < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok((lo, hi))
}

/// The input u at which the actuator presses with `force` \[N\] on a surface at `gap` \[m\]
/// (nominal air charge), and the state there. The force grows with u, so bisection on \[0, 1\].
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
            Err(MembraneError::ContactBeyondTable { .. }) => Ok(f64::INFINITY),
            // Past the free-inflation limit point: inadmissible (Section 5-5-4), treat as "above".
            Err(MembraneError::BeyondLimitPoint { .. }) => Ok(f64::INFINITY),
            Err(e) => Err(e),
        }
    };
    let (lo, hi) = (0.0, 1.0);
    if f(hi)? < 0.0 {
        return Err(MembraneError::InvalidParameter {
            name: "force",
            value: force,
            reason: "not reached at this gap even at full input u = 1",
        });
    }
    let (lo, hi) = bisect(f, lo, hi)?;
    let u = 0.5 * (lo + hi);
    let st = act.state_at_gap(u, gap, gas)?;
    if (st.force / force - 1.0).abs() > 1e-6 {
        // The bisection ended at a boundary (limit point or table edge), not at the preload.
        return Err(MembraneError::InvalidParameter {
            name: "force",
            value: force,
            reason: "not reachable at this gap before the limit point or the table edge",
        });
    }
    Ok((u, st))
}

/// Fig. 5-7: stiffness \[N/m\] at the preload `force` for each gap \[m\]: `(gap, u, k)`.
pub fn stiffness_at_preload(
    act: &Actuator,
    force: f64,
    gaps: &[f64],
) -> Result<Vec<(f64, f64, f64)>, MembraneError> {
    gaps.iter()
        .map(|&g| preload_state(act, g, force).map(|(u, st)| (g, u, st.stiffness)))
        .collect()
}

/// Far end of the working range of Section 5-4-1 \[m\].
pub const FAR_GAP: f64 = 15e-3;

/// Near end of the working range of Section 5-4-1 \[m\].
pub const NEAR_GAP: f64 = 5e-3;

/// Margin by which the relief valve stays shut at its hold force at the far end of the
/// working range ([`relief_design`]): it opens there only at (1 + margin) times the hold
/// force, so a valve that cracks up to 5 % early still lets the membrane hold it.
pub const RELIEF_HOLD_MARGIN: f64 = 0.05;

/// The relief valve's opening pressure and the three pressures it is chosen from
/// ([`relief_design`]), all gauge \[Pa\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReliefDesign {
    /// The opening pressure P_r: `hold` within \[`flat`, `working_range`\].
    pub pressure: f64,
    /// P_F(15 mm) for (1 + [`RELIEF_HOLD_MARGIN`]) times the hold force: the lowest opening
    /// pressure at which the membrane still presses with the hold force at the far end of
    /// the working range with the valve shut.
    pub hold: f64,
    /// F_max / (pi R^2): at or below it the valve-open force P A(d, P) <= P pi R^2 stays
    /// within F_max at every gap, down to the membrane pressed flat.
    pub flat: f64,
    /// min over the working range 5-15 mm of P_F(d) for F_max, = P_F(5 mm): the valve that
    /// keeps the force within F_max over the working range only (the design before).
    pub working_range: f64,
}

/// Relief valve (Section 5-4-4) for the force limit `force` \[N\] (the controller's F_max,
/// Table 7-1) that must let the membrane press with `hold` \[N\] at the far end of the working
/// range (Section 5-4-1): its opening pressure P_r and what it is chosen from.
///
/// With the valve open the pressure is held at P_r and the force is P_r A(d, P_r) (Eq. 5-13,
/// [`Actuator::valve_open_force`]); below P_r the force at the same d is smaller (the contact
/// area grows with the pressure), so P_r A(d, P_r) bounds the force at d. A(d, P) grows as
/// the gap d shrinks, up to pi R^2 for a membrane pressed flat against its shell, so with
/// P_F(d) the pressure at which P A(d, P) = F_max ([`pressure_for_force`]) the valve keeps
/// F <= F_max at every gap from d up if P_r <= P_F(d), and at every gap at all if
/// P_r <= F_max / (pi R^2). A body offset can press a membrane below the working range before
/// any command (Section 5-4-4: the patient might hit the hard shell), so the valve should be as
/// low as its function allows: P_r is the lowest pressure that lets the membrane press with
/// the hold force (plus [`RELIEF_HOLD_MARGIN`]) at the far end of the working range, 15 mm (a
/// given force needs more pressure the wider the gap, to 0.1 % on the Table 5-7 sets; whether
/// the piston reaches that force there at u <= 1 is the actuator's own design, Section 5-6:
/// the Table 5-7 side piston reaches 21.2 N at 15 mm),
///
///   P_r = max(F_max / (pi R^2), min(P_hold, P_F(5 mm))),  P_hold = P_F(15 mm) for (1 + m) hold,
///
/// never below F_max / (pi R^2) (lower would bound nothing more) and never above P_F(5 mm)
/// (the valve that bounds F_max over the working range 5-15 mm): never less protective than
/// that one at any gap. When F_max is below the hold force (Fig. 7-8 case 3) the cap wins: the
/// valve opens below the hold force at the far end. The bound F_max then holds from the gap
/// where P_F(d) = P_r up ([`relief_bound_gap`]). `docs/actuator.md` (relief valve) has the
/// figures.
pub fn relief_design(act: &Actuator, force: f64, hold: f64) -> Result<ReliefDesign, MembraneError> {
    positive("force", force)?;
    positive("hold", hold)?;
    let r = act.params().radius;
    let flat = force / (std::f64::consts::PI * r * r);
    let working_range = pressure_for_force(act, NEAR_GAP, force)?;
    let hold = pressure_for_force(act, FAR_GAP, (1.0 + RELIEF_HOLD_MARGIN) * hold)?;
    Ok(ReliefDesign {
        pressure: flat.max(hold.min(working_range)),
        hold,
        flat,
        working_range,
    })
}

/// The opening pressure \[Pa\] of [`relief_design`].
pub fn relief_opening_pressure(
    act: &Actuator,
    force: f64,
    hold: f64,
) -> Result<f64, MembraneError> {
    relief_design(act, force, hold).map(|d| d.pressure)
}

/// The smallest gap \[m\] down to which a valve opening at `pressure` \[Pa\] keeps the
/// force within `force` \[N\]: d with P_F(d) = `pressure` (bisection; P_F grows with d over
/// the contact tables), within the tables' gaps up to 15 mm. `Ok(None)`: below the tables'
/// nearest gap (D/R = 0.05 of the default tables), where [`Actuator::valve_open_force`] does
/// not reach. The geometric model's bound A = pi R^2 holds at every gap: `Some(0)` if
/// `pressure` is at most F / (pi R^2).
pub fn relief_bound_gap(
    act: &Actuator,
    force: f64,
    pressure: f64,
) -> Result<Option<f64>, MembraneError> {
    positive("pressure", pressure)?;
    let r = act.params().radius;
    let Some(depth) = act.contact_depth_range() else {
        let flat = force / (std::f64::consts::PI * r * r);
        return Ok((pressure <= flat).then_some(0.0));
    };
    let mut lo = depth.0 * r * (1.0 + 1e-9);
    let mut hi = FAR_GAP;
    if pressure_for_force(act, lo, force)? >= pressure {
        return Ok(None);
    }
    if pressure_for_force(act, hi, force)? < pressure {
        return Ok(Some(hi));
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if pressure_for_force(act, mid, force)? < pressure {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(Some(hi))
}

/// The gauge pressure P \[Pa\] at which the valve-open force P A(`gap`, P) equals `force`
/// (bisection on ln P between 1 Pa and 100 times the pressure scale E h0 / R; a contact
/// beyond the table counts as too much force).
pub fn pressure_for_force(act: &Actuator, gap: f64, force: f64) -> Result<f64, MembraneError> {
    positive("gap", gap)?;
    positive("force", force)?;
    let f = |p: f64| -> Result<f64, MembraneError> {
        match act.valve_open_force(gap, p) {
            Ok(v) => Ok(v - force),
            Err(MembraneError::ContactBeyondTable { .. }) => Ok(f64::INFINITY),
            Err(e) => Err(e),
        }
    };
    let (mut lo, mut hi) = (0.0f64, (100.0 * act.params().pressure_scale()).ln());
    if f(hi.exp())? < 0.0 {
        return Err(MembraneError::InvalidParameter {
            name: "force",
            value: force,
            reason: "not reached at this gap even at 100 times the pressure scale E h0 / R",
        });
    }
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if f(mid.exp())? < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(lo.exp())
}

/// Requirements of one actuator type in the optimisation of Section 5-6.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Requirement {
    /// Preload force F_preload \[N\] (15 N side, F_g/2 = 21.4 N back).
    pub preload: f64,
    /// Minimum stiffness k_min \[N/m\] (Table 5-4: 5.9 kN/m side, 11.4 kN/m back).
    pub min_stiffness: f64,
    /// Largest membrane radius allowed \[m\] (Table 5-7: 40 mm side, 60 mm back).
    pub max_radius: f64,
}

/// Outcome of the design for one actuator type at a given thickness.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Design {
    /// Membrane radius R \[m\].
    pub radius: f64,
    /// Piston volume V_piston \[m^3\].
    pub piston_volume: f64,
    /// Lowest stiffness at the preload over the working range \[N/m\].
    pub min_stiffness: f64,
}

/// Working range of Section 5-4-1, discretised in 10 steps as in Section 5-6: 5..15 mm.
pub fn working_range() -> Vec<f64> {
    (0..10).map(|j| 5e-3 + 10e-3 * j as f64 / 9.0).collect()
}

/// Lowest stiffness at the preload over `gaps`, or `None` if the preload is not reachable at
/// some gap with u <= 1.
fn lowest_preload_stiffness(act: &Actuator, force: f64, gaps: &[f64]) -> Option<f64> {
    let mut k = f64::INFINITY;
    for &g in gaps {
        let (_, st) = preload_state(act, g, force).ok()?;
        k = k.min(st.stiffness);
    }
    Some(k)
}

/// Smallest design for one actuator type at thickness `h0` (Section 5-6, Eq. 5-32, with the
/// constraints written out): for a radius R the smallest piston volume that reaches the preload
/// at the far end of the working range with u <= 1 is found by bisection (more volume lowers the
/// pressure stiffness, so the smallest is best); then the smallest R whose stiffness at the
/// preload stays above k_min over the working range, again by bisection (stiffness grows with R).
/// `make` builds the actuator for a parameter set (model choice, tables). `None`: infeasible.
pub fn smallest_design(
    base: &crate::params::ActuatorParams,
    h0: f64,
    req: &Requirement,
    make: &dyn Fn(crate::params::ActuatorParams) -> Result<Actuator, MembraneError>,
) -> Option<Design> {
    let gaps = working_range();
    let far = *gaps.last().expect("non-empty working range");
    let with = |r: f64, v: f64| crate::params::ActuatorParams {
        thickness: h0,
        radius: r,
        piston_volume: v,
        ..base.clone()
    };
    // Smallest V (within the Table 5-7 bound 300 mL) reaching the preload at the far gap.
    let volume_for = |r: f64| -> Option<f64> {
        let reach = |v: f64| -> bool {
            make(with(r, v))
                .ok()
                .is_some_and(|a| preload_state(&a, far, req.preload).is_ok())
        };
        let (mut lo, mut hi) = (1e-6, 300e-6);
        if !reach(hi) {
            return None;
        }
        for _ in 0..30 {
            let mid = 0.5 * (lo + hi);
            if reach(mid) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        Some(hi)
    };
    let feasible = |r: f64| -> Option<Design> {
        let v = volume_for(r)?;
        let act = make(with(r, v)).ok()?;
        let k = lowest_preload_stiffness(&act, req.preload, &gaps)?;
        (k >= req.min_stiffness).then_some(Design {
            radius: r,
            piston_volume: v,
            min_stiffness: k,
        })
    };
    let (mut lo, mut hi) = (20e-3, req.max_radius);
    let mut best = feasible(hi)?;
    for _ in 0..25 {
        let mid = 0.5 * (lo + hi);
        match feasible(mid) {
            Some(d) => {
                best = d;
                hi = mid;
            }
            None => lo = mid,
        }
    }
    Some(best)
}

/// Objective of Eq. (5-32): (h0 / 0.25 mm - 1)^2 + lambda ((R_side / 20 mm)^2 + (R_back / 20 mm)^2),
/// lambda = 1e-2, with 20 mm the lower radius bound of Table 5-7.
pub fn objective(h0: f64, r_side: f64, r_back: f64) -> f64 {
    let lambda = 1e-2;
    (h0 / 0.25e-3 - 1.0).powi(2) + lambda * ((r_side / 20e-3).powi(2) + (r_back / 20e-3).powi(2))
}

/// Parameter optimisation of Section 5-6: scan the thickness over `thicknesses` (Table 5-7 bounds
/// 0.1-5 mm), design both actuator types at each (smallest feasible R and V) and keep the
/// lowest objective of Eq. (5-32). Returns `(h0, side, back, objective)`.
pub fn optimise(
    base: &crate::params::ActuatorParams,
    side: &Requirement,
    back: &Requirement,
    thicknesses: &[f64],
    make: &dyn Fn(crate::params::ActuatorParams) -> Result<Actuator, MembraneError>,
) -> Option<(f64, Design, Design, f64)> {
    let mut best: Option<(f64, Design, Design, f64)> = None;
    for &h0 in thicknesses {
        let (Some(s), Some(b)) = (
            smallest_design(base, h0, side, make),
            smallest_design(base, h0, back, make),
        ) else {
            continue;
        };
        let j = objective(h0, s.radius, b.radius);
        if best.as_ref().is_none_or(|bb| j < bb.3) {
            best = Some((h0, s, b, j));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_5_4_axial_rotation_is_reproduced() {
        // Table 5-4, axial rotation: 1/2 M_axial / (L4^2 + 2 L3^2) / theta_y = 5.9 kN/m with
        // M_axial = 0.43 N m (Table 5-3), Fig. 5-2 dimensions and theta_max = 0.3 deg.
        let k = minimum_stiffness(&NeckDimensions::default(), 0.6e-3, 0.3f64.to_radians());
        assert!((k[2] / 5.9e3 - 1.0).abs() < 0.01, "axial {}", k[2]);
        // Extension and lateral bending do not reproduce 11.4 and 1.5 kN/m with L1 = 65 mm,
        // L2 = 59 mm (they give ~13.7 and ~1.9 kN/m); see the crate report. Only sanity here:
        assert!(k[0] > k[1] && k[0] > 0.0 && k[1] > 0.0);
    }

    #[test]
    fn working_range_has_ten_steps_from_5_to_15_mm() {
        let g = working_range();
        assert_eq!(g.len(), 10);
        assert!((g[0] - 5e-3).abs() < 1e-15 && (g[9] - 15e-3).abs() < 1e-15);
    }
}
