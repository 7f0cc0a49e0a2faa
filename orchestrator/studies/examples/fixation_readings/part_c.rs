//! Part (c) membranes and working point.

use anatomy::equilibrium::Problem;
use anatomy::Pose;
use master::scenario::DEG;
use nalgebra::{Matrix5, Vector3, Vector5};
use patient::Patient;

use crate::{fmt, one_d, skull, skull_jacobians, solve_with_torques, LinearisedBack, Reference};

pub(crate) fn part_c(p: &Patient, r: &Reference) {
    println!("\n## (c) membrane model and working point");
    println!(
        "Reference (Table 5-7 membranes, no-slip physical model, 10 mm gaps): forces {:.2?} N,\n\
         stiffness {:.2?} kN/m (order A1- A2- A3- A1+ A2+ A3+ A4 A5)",
        r.forces.as_slice(),
        (r.stiffness / 1e3).as_slice()
    );
    let working = working_point(p);
    // The extension error with the back pair as linear springs of a given stiffness through
    // their reference state (the side membranes unchanged), and the Hessian-based linear one.
    let law = p.law(&r.u).expect("law");
    let gravity = p.loads(&Pose::zeros(), &Pose::zeros(), &Vector3::zeros());
    let base = skull(p, &r.q);
    let ext = Vector3::new(-1.30, 0.0, 0.0);
    let (jw, j_roi) = skull_jacobians(p, &r.q);
    let e0 = Problem {
        model: &p.model,
        actuators: &r.cfg.geometry,
        law: &law,
        loads: gravity,
        contact: &anatomy::contact::POINT,
    }
    .evaluate(&r.q);
    println!("Extension 1.30 N m with the back pair as linear springs k (F0 = reference force):");
    for k in [11.4e3, r.stiffness[6], 2.0 * 11.4e3, 40e3, 80e3] {
        for held in [false, true] {
            let hold = if held {
                Vector5::new(1e7, 1e7, 0.0, 0.0, 0.0)
            } else {
                Vector5::zeros()
            };
            let lin = LinearisedBack {
                inner: &law,
                linear: std::array::from_fn(|i| {
                    (i >= 6).then(|| (e0.actuators[i].compression, e0.actuators[i].force, k))
                }),
            };
            let mut h = r.hessian + Matrix5::from_diagonal(&hold);
            for i in 6..8 {
                let g = e0.actuators[i].gradient;
                h += (k - e0.actuators[i].stiffness) * g * g.transpose();
            }
            let lin_d = j_roi * (h.try_inverse().expect("regular") * (jw.transpose() * ext));
            let mut loads = gravity;
            loads.moment = ext;
            let nonlinear =
                solve_with_torques(p, &r.cfg, &lin, loads, &Vector5::zeros(), &r.q, &hold)
                    .map(|q| fmt(&(skull(p, &q) - base)))
                    .unwrap_or_else(|e| format!("no equilibrium: {e}"));
            println!(
                "   k_back = {:.1} kN/m{}: linear {} | nonlinear {}",
                k / 1e3,
                if held { ", q1 q2 held" } else { "" },
                fmt(&Pose::from_iterator(lin_d.iter().copied())),
                nonlinear
            );
        }
    }
    rigid_levers(r, &working);
    // The back stiffness our chain needs for a given extension rotation (bisection in log k,
    // nonlinear equilibrium with the back pair as linear springs through the reference state).
    let extension_at = |k: f64, hold: &Vector5<f64>| -> Option<f64> {
        let lin = LinearisedBack {
            inner: &law,
            linear: std::array::from_fn(|i| {
                (i >= 6).then(|| (e0.actuators[i].compression, e0.actuators[i].force, k))
            }),
        };
        let mut loads = gravity;
        loads.moment = ext;
        solve_with_torques(p, &r.cfg, &lin, loads, &Vector5::zeros(), &r.q, hold)
            .ok()
            .map(|q| one_d(&(skull(p, &q) - base)).0)
    };
    for held in [false, true] {
        let hold = if held {
            Vector5::new(1e7, 1e7, 0.0, 0.0, 0.0)
        } else {
            Vector5::zeros()
        };
        for target in [0.3, 0.14] {
            let (mut lo, mut hi) = (1e3f64, 1e6f64);
            for _ in 0..40 {
                let mid = (lo * hi).sqrt();
                match extension_at(mid, &hold) {
                    Some(t) if t <= target => hi = mid,
                    _ => lo = mid,
                }
            }
            println!(
                "   k_back for an extension rotation of {target} deg in our chain{}: {:.1} kN/m",
                if held { " (q1 q2 held)" } else { "" },
                hi / 1e3
            );
        }
    }
}

/// A side and a back actuator's stiffness at Table 5-4's working point (15 N side, 21.4 N
/// back) over the 5-15 mm gaps: (gap, side, back).
type WorkingPoint = Vec<(f64, Option<f64>, Option<f64>)>;

/// [`WorkingPoint`] of `p`'s membranes, printed.
fn working_point(p: &Patient) -> WorkingPoint {
    println!(
        "Table 5-4's working point (Section 5-4-2: no-slip physical model, constant preload):"
    );
    let m = &p.membranes;
    let stiffness_at = |i: usize, gap: f64, force: f64| -> Option<f64> {
        let u = m.input_for_force(i, gap, force).ok()?;
        let a = &m.actuators[i];
        a.state_at_gap(u, gap, a.nominal_gas())
            .ok()
            .map(|s| s.stiffness)
    };
    let gaps = [0.005, 0.0075, 0.010, 0.0125, 0.015];
    let working: Vec<(f64, Option<f64>, Option<f64>)> = gaps
        .iter()
        .map(|&g| (g, stiffness_at(0, g, 15.0), stiffness_at(6, g, 21.4)))
        .collect();
    for (g, ks, kb) in &working {
        let show = |k: &Option<f64>| k.map(|k| format!("{:.2}", k / 1e3)).unwrap_or("-".into());
        println!(
            "   gap {:>4.1} mm: side at 15 N {} kN/m, back at 21.4 N {} kN/m",
            g * 1e3,
            show(ks),
            show(kb)
        );
    }
    working
}

/// Table 5-4's rigid-lever formulas with Fig. 5-2's dimensions, and the rigid levers with our
/// stiffness at the reference and at the working point.
fn rigid_levers(r: &Reference, working: &WorkingPoint) {
    // Table 5-4 as printed, with Fig. 5-2's dimensions (L1 = 65, L2 = 59, L3 = 43, L4 = 57 mm).
    let (l1, l2, l3, l4): (f64, f64, f64, f64) = (0.065, 0.059, 0.043, 0.057);
    let (theta, delta) = (0.3 * DEG, 0.6e-3);
    let ext_k = 1.30 / (l1 * l1 + (l1 + l2).powi(2)) * (l1 + l2) / delta;
    let lat_k = 0.5 * 0.64 / (l1 * l1 + 2.0 * (l1 + l2).powi(2)) * (l1 + l2) / delta;
    let ax_k = 0.5 * 0.43 / (l4 * l4 + 2.0 * l3 * l3) / theta;
    println!(
        "Table 5-4's formulas with Fig. 5-2's dimensions: extension {:.1} kN/m (printed 11.4),\n\
         lateral bending {:.2} kN/m (printed 1.5), axial rotation {:.2} kN/m (printed 5.9)",
        ext_k / 1e3,
        lat_k / 1e3,
        ax_k / 1e3
    );
    // The rigid-lever picture of Table 5-4 (rotation about a fixed C4, arms of Fig. 5-2) with
    // our membranes' stiffness: at the reference and at Table 5-4's working point per gap.
    let lever = |kb: f64, ks: f64| {
        let th_e = 1.30 / (kb * (l1 * l1 + (l1 + l2).powi(2)));
        let th_l = 0.64 / (2.0 * ks * (l1 * l1 + 2.0 * (l1 + l2).powi(2)));
        let th_a = 0.43 / (2.0 * ks * (l4 * l4 + 2.0 * l3 * l3));
        format!(
            "extension {:.3} deg / {:.3} mm, lateral bending {:.3} / {:.3}, axial rotation {:.3} / {:.3}",
            th_e / DEG,
            th_e * (l1 + l2) * 1e3,
            th_l / DEG,
            th_l * (l1 + l2) * 1e3,
            th_a / DEG,
            th_a * l4 * 1e3
        )
    };
    println!(
        "Table 5-4's rigid levers about C4 (translation at L1 + L2, at L4 for axial rotation):"
    );
    println!(
        "   our reference stiffness (back {:.1}, side {:.1} kN/m): {}",
        0.5 * (r.stiffness[6] + r.stiffness[7]) / 1e3,
        r.stiffness[1] / 1e3,
        lever(0.5 * (r.stiffness[6] + r.stiffness[7]), r.stiffness[1])
    );
    for (g, ks, kb) in working {
        if let (Some(ks), Some(kb)) = (ks, kb) {
            println!(
                "   working point, gap {:.1} mm: {}",
                g * 1e3,
                lever(*kb, *ks)
            );
        }
    }
    println!(
        "   Table 5-4's minima (back 11.4, side 5.9 kN/m): {}",
        lever(11.4e3, 5.9e3)
    );
}
