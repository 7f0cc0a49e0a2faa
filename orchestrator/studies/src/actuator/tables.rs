//! Tables 5-4 and 5-7: the stiffness rows and the optimised design, printed next to the
//! thesis' values.

use std::time::Instant;

use membrane::design::{self, NeckDimensions, Requirement};
use membrane::{Actuator, ActuatorParams};

use super::plot::{mm, PRELOAD_BACK, PRELOAD_SIDE};
use super::{ActuatorError, Tables};

/// One row of Table 5-4.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StiffnessRow {
    /// Loading mode.
    pub mode: &'static str,
    /// Subconscious moment of Table 5-3 \[N m\].
    pub moment: f64,
    /// Value printed in Table 5-4 \[N/m\].
    pub thesis: f64,
    /// Value of `membrane::design::minimum_stiffness` \[N/m\].
    pub computed: f64,
}

/// Maximum errors of Table 3-1 used by Table 5-4: 0.6 mm, 0.3 deg.
pub const DELTA_MAX: f64 = 0.6e-3;
/// See [`DELTA_MAX`] \[rad\].
pub fn theta_max() -> f64 {
    0.3f64.to_radians()
}

/// Table 5-4 with the Fig. 5-2 dimensions, beside the thesis' 11.4, 1.5 and 5.9 kN/m.
pub fn table_5_4() -> [StiffnessRow; 3] {
    let k = design::minimum_stiffness(&NeckDimensions::default(), DELTA_MAX, theta_max());
    [
        StiffnessRow {
            mode: "extension",
            moment: 1.30,
            thesis: 11.4e3,
            computed: k[0],
        },
        StiffnessRow {
            mode: "lateral bending",
            moment: 0.64,
            thesis: 1.5e3,
            computed: k[1],
        },
        StiffnessRow {
            mode: "axial rotation",
            moment: 0.43,
            thesis: 5.9e3,
            computed: k[2],
        },
    ]
}

/// The lever arm L1 + L2 \[m\] (L1 kept at 65 mm) at which the extension formula of Table 5-4
/// gives `target` \[N/m\]: bisection, the formula falls with the arm beyond L1.
pub fn extension_lever_arm_for(target: f64) -> f64 {
    let l1 = NeckDimensions::default().l1;
    let k = |s: f64| {
        let d = NeckDimensions {
            l2: s - l1,
            ..NeckDimensions::default()
        };
        design::minimum_stiffness(&d, DELTA_MAX, theta_max())[0]
    };
    let (mut lo, mut hi) = (l1, 1.0);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if k(mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Table 5-4 as text.
pub fn format_table_5_4(rows: &[StiffnessRow]) -> String {
    let d = NeckDimensions::default();
    let mut s = format!(
        "Table 5-4: minimum actuator stiffness (delta_max 0.6 mm, theta_max 0.3 deg; \
         L1 {:.0} mm, L2 {:.0} mm, L3 {:.0} mm, L4 {:.0} mm)\n",
        mm(d.l1),
        mm(d.l2),
        mm(d.l3),
        mm(d.l4)
    );
    s += &format!(
        "{:<16} {:>12} {:>16} {:>16} {:>12} {:>8}\n",
        "mode", "moment [N m]", "computed [kN/m]", "thesis [kN/m]", "diff [kN/m]", "diff %"
    );
    for r in rows {
        s += &format!(
            "{:<16} {:>12.2} {:>16.2} {:>16.1} {:>+12.2} {:>+8.1}\n",
            r.mode,
            r.moment,
            r.computed * 1e-3,
            r.thesis * 1e-3,
            (r.computed - r.thesis) * 1e-3,
            (r.computed / r.thesis - 1.0) * 100.0
        );
    }
    let arm = extension_lever_arm_for(11.4e3);
    let k = design::minimum_stiffness(
        &NeckDimensions {
            l2: arm - d.l1,
            ..d
        },
        DELTA_MAX,
        theta_max(),
    );
    s += &format!(
        "The extension value 11.4 kN/m needs a lever arm L1 + L2 = {:.1} mm (Fig. 5-2: {:.0} mm); \
         with that arm the formulas give extension {:.2} and lateral bending {:.2} kN/m.\n",
        mm(arm),
        mm(d.l1 + d.l2),
        k[0] * 1e-3,
        k[1] * 1e-3
    );
    s
}

/// Table 5-7: the thesis' optimum (h0, R_side, R_back, V_side, V_back) in SI units.
pub const TABLE_5_7: [f64; 5] = [0.23e-3, 39.3e-3, 58.4e-3, 73.1e-6, 144.5e-6];

/// Result of the Section 5-6 optimisation.
#[derive(Debug, Clone, PartialEq)]
pub struct Optimum {
    /// Membrane thickness h0 \[m\].
    pub thickness: f64,
    /// Side design.
    pub side: design::Design,
    /// Back design.
    pub back: design::Design,
    /// Objective of Eq. (5-32).
    pub objective: f64,
    /// Per grid thickness: (h0, objective or None when infeasible).
    pub scan: Vec<(f64, Option<f64>)>,
}

/// Requirements of Section 5-4: preload, k_min (Table 5-4) and R bound (Table 5-7), side.
pub fn side_requirement() -> Requirement {
    Requirement {
        preload: PRELOAD_SIDE,
        min_stiffness: 5.9e3,
        max_radius: 40e-3,
    }
}

/// See [`side_requirement`]; back actuator.
pub fn back_requirement() -> Requirement {
    Requirement {
        preload: PRELOAD_BACK,
        min_stiffness: 11.4e3,
        max_radius: 60e-3,
    }
}

/// Section 5-6, Eq. (5-32): at each thickness of `thicknesses` \[m\] design both actuators with
/// `membrane::design::optimise` (smallest feasible R and V) and keep the lowest objective.
/// `log` receives one progress line per thickness.
/// `tube_volume` \[m^3\] is V_tube of both actuators (Table 5-7's caption lost its value).
pub fn optimise(
    tables: &Tables,
    thicknesses: &[f64],
    tube_volume: f64,
    log: &mut dyn FnMut(&str),
) -> Result<Optimum, ActuatorError> {
    let make = |p: ActuatorParams| Actuator::physical(p, tables.no_slip.clone());
    let base = ActuatorParams {
        tube_volume,
        ..ActuatorParams::side_optimal()
    };
    let (side, back) = (side_requirement(), back_requirement());
    let mut best: Option<Optimum> = None;
    let mut scan = Vec::new();
    let t0 = Instant::now();
    for (i, &h0) in thicknesses.iter().enumerate() {
        let t = Instant::now();
        let r = design::optimise(&base, &side, &back, &[h0], &make);
        let line = match &r {
            Some((_, s, b, j)) => format!(
                "R_side {:.2} mm, R_back {:.2} mm, V_side {:.1} mL, V_back {:.1} mL, objective {j:.5}",
                mm(s.radius),
                mm(b.radius),
                s.piston_volume * 1e6,
                b.piston_volume * 1e6
            ),
            None => "infeasible".to_string(),
        };
        log(&format!(
            "[{}/{}] h0 {:.3} mm: {line} ({:.1} s, total {:.0} s)",
            i + 1,
            thicknesses.len(),
            mm(h0),
            t.elapsed().as_secs_f64(),
            t0.elapsed().as_secs_f64()
        ));
        scan.push((h0, r.as_ref().map(|x| x.3)));
        if let Some((h, s, b, j)) = r {
            if best.as_ref().is_none_or(|o| j < o.objective) {
                best = Some(Optimum {
                    thickness: h,
                    side: s,
                    back: b,
                    objective: j,
                    scan: Vec::new(),
                });
            }
        }
    }
    let mut best = best.ok_or_else(|| {
        ActuatorError::Infeasible(
            thicknesses
                .iter()
                .map(|h| format!("{:.3}", mm(*h)))
                .collect::<Vec<_>>()
                .join(", ")
                + " mm",
        )
    })?;
    best.scan = scan;
    Ok(best)
}

/// The range of h0 outside which no design can beat `objective`: the radius terms of Eq. (5-32)
/// are at least 2 lambda (R >= 20 mm), so (h0 / 0.25 mm - 1)^2 <= objective - 0.02 \[m, m\].
pub fn thickness_bound(objective: f64) -> (f64, f64) {
    let w = (objective - 0.02).max(0.0).sqrt();
    (0.25e-3 * (1.0 - w), 0.25e-3 * (1.0 + w))
}

/// The optimum as text beside Table 5-7.
pub fn format_table_5_7(o: &Optimum) -> String {
    let got = [
        o.thickness,
        o.side.radius,
        o.back.radius,
        o.side.piston_volume,
        o.back.piston_volume,
    ];
    let names = [
        ("h0", "mm", 1e3, 3),
        ("R_side", "mm", 1e3, 2),
        ("R_back", "mm", 1e3, 2),
        ("V_side", "mL", 1e6, 2),
        ("V_back", "mL", 1e6, 2),
    ];
    let mut s = String::from("Table 5-7: optimised actuator parameters (Section 5-6, Eq. 5-32)\n");
    s += &format!(
        "{:<8} {:>5} {:>10} {:>10} {:>10} {:>8}\n",
        "param", "unit", "computed", "thesis", "diff", "diff %"
    );
    for ((n, u, f, d), (g, t)) in names.iter().zip(got.iter().zip(TABLE_5_7.iter())) {
        s += &format!(
            "{:<8} {:>5} {:>10.d$} {:>10.d$} {:>+10.d$} {:>+8.1}\n",
            n,
            u,
            g * f,
            t * f,
            (g - t) * f,
            (g / t - 1.0) * 100.0
        );
    }
    s += &format!(
        "objective (Eq. 5-32): computed {:.5}, at the Table 5-7 values {:.5}\n",
        o.objective,
        design::objective(TABLE_5_7[0], TABLE_5_7[1], TABLE_5_7[2])
    );
    s += &format!(
        "lowest stiffness at the preload over 5-15 mm: side {:.2} kN/m (>= 5.9), back {:.2} kN/m (>= 11.4)\n",
        o.side.min_stiffness * 1e-3,
        o.back.min_stiffness * 1e-3
    );
    let (lo, hi) = thickness_bound(o.objective);
    s += &format!(
        "any h0 outside [{:.3}, {:.3}] mm has a larger objective (R >= 20 mm bound)\n",
        mm(lo),
        mm(hi)
    );
    s
}
