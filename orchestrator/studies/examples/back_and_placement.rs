//! Issue #15 decisions 2 and 3 measured together: the four combinations of the head placement
//! (Eq. 6-20 with the CC location weighted or left out, `anatomy::placement::CcPlacement`)
//! and the back of the head (the generated head or Fig. 5-3's, `anatomy::back::BackShape`),
//! on the monolithic `patient` crate with the point contact of Eq. (6-32), Table 5-7
//! membranes on the no-slip tables, the median patient and the pistons held at each
//! variant's own reference input (Eq. 7-38). The write-up is the last section of
//! `docs/cc_offset.md`.
//!
//! ```text
//! cargo run --release -p studies --example back_and_placement
//! ```
//!
//! Per variant:
//! * the skull's rotation about LR per mm of a CC body offset (least-squares slope through the
//!   origin over `t_y` = +-0.5, 1, 2 mm; the head placed and the contacts cast by
//!   `Patient::configure`, then the equilibrium at the reference input from the placed head:
//!   what the co-simulation does);
//! * the reference forces of the back pair and the smallest eigenvalue of the Hessian of the
//!   potential at the reference equilibrium;
//! * Table 7-4's fixation (`Patient::fixation`, Table 5-3's moments, pistons held; the worst
//!   rotation and translation component of the skull, deg / mm);
//! * which whole-mm CC offsets from -8 to +8 mm the reference input holds (an equilibrium
//!   found from the placed head, and stable), and at some of them the smallest Hessian
//!   eigenvalue and the back forces (a second table).

use std::sync::Arc;

use anatomy::back::BackShape;
use anatomy::placement::skull_in_device;
use anatomy::placement::CcPlacement;
use anatomy::Pose;
use master::scenario::DEG;
use membrane::{Contact, MechanicsTables, TableSpec};
use nalgebra::Vector3;
use patient::{MembraneModel, Membranes, Parameters, Patient, Reference};

/// A body offset along CC (`t_y`), mm.
fn cc(mm: f64) -> Pose {
    let mut b = Pose::zeros();
    b[4] = mm * 1e-3;
    b
}

/// The equilibrium at the reference input for body offset `body` (placed and cast by
/// `Patient::configure`), from the placed head: its joints and smallest Hessian eigenvalue.
fn held(p: &Patient, r: &Reference, body: &Pose) -> Result<(anatomy::Coordinates, f64), String> {
    let cfg = p.configure(body).map_err(|e| e.to_string())?;
    let s = p
        .solve(&cfg, &Pose::zeros(), &r.input, &Vector3::zeros())
        .map_err(|e| e.to_string())?;
    Ok((s.equilibrium.q, s.equilibrium.stability_margin()))
}

/// The smallest Hessian eigenvalue and the back forces A4 / A5 at the reference input per
/// CC offset, or why there is no equilibrium.
fn detail(p: &Patient, r: &Reference, mm: f64) -> String {
    let body = cc(mm);
    let run = || -> Result<String, String> {
        let cfg = p.configure(&body).map_err(|e| e.to_string())?;
        let s = p
            .solve(&cfg, &Pose::zeros(), &r.input, &Vector3::zeros())
            .map_err(|e| e.to_string())?;
        let f = s.equilibrium.forces();
        Ok(format!(
            "{:.1}; {:.1} / {:.1} N",
            s.equilibrium.stability_margin(),
            f[6],
            f[7]
        ))
    };
    run().unwrap_or_else(|e| format!("none ({e})"))
}

fn main() {
    let t = Arc::new(MechanicsTables::generate(Contact::NoSlip, &TableSpec::default()).unwrap());
    let m = Membranes::table_5_7(&MembraneModel::Physical(t)).unwrap();
    let mut details = Vec::new();
    println!(
        "| placement | back | rx per mm CC (deg/mm) | reference A4 / A5 (N) | smallest Hessian eigenvalue at the reference | \
         extension 1.30 N m (deg / mm) | lateral bending 0.64 N m | axial rotation 0.43 N m | CC offsets held (mm) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for cc_placement in [CcPlacement::Weighted, CcPlacement::Free] {
        for back in [BackShape::Generated, BackShape::Thesis] {
            let mut p = Patient::new(
                m.clone(),
                Parameters {
                    back,
                    ..Parameters::default()
                },
            )
            .unwrap();
            p.placement.cc = cc_placement;
            let r = p.reference().unwrap();
            let (q0, margin0) = held(&p, &r, &Pose::zeros()).unwrap();
            let pose0 = skull_in_device(&p.model, &p.seated(&Pose::zeros()), &q0).0;
            // rx per mm of CC offset.
            let (mut sxy, mut sxx) = (0.0, 0.0);
            for mm in [-2.0, -1.0, -0.5, 0.5, 1.0, 2.0] {
                let body = cc(mm);
                match held(&p, &r, &body) {
                    Ok((q, _)) => {
                        let d = skull_in_device(&p.model, &p.seated(&body), &q).0 - pose0;
                        sxy += mm * d[0] / DEG;
                        sxx += mm * mm;
                    }
                    Err(e) => eprintln!("{cc_placement:?} {back:?} t_y {mm} mm: {e}"),
                }
            }
            let fixation: Vec<String> = [
                Vector3::new(-1.30, 0.0, 0.0),
                Vector3::new(0.0, 0.0, 0.64),
                Vector3::new(0.0, 0.43, 0.0),
            ]
            .iter()
            .map(
                |moment| match p.fixation(&r.configuration, &r.input, moment) {
                    Ok((_, d)) => format!(
                        "{:.3} / {:.3}",
                        d.fixed_rows::<3>(0).amax() / DEG,
                        d.fixed_rows::<3>(3).amax() * 1e3
                    ),
                    Err(e) => format!("fails: {e}"),
                },
            )
            .collect();
            let held_mm: Vec<i32> = (-8..=8)
                .filter(|&k| held(&p, &r, &cc(k as f64)).is_ok_and(|(_, m)| m > 0.0))
                .collect();
            details.push((
                format!("{cc_placement:?}, {back:?}"),
                [-8.0, -6.0, -5.0, -4.0, 4.0, 5.0, 6.0, 8.0].map(|mm| detail(&p, &r, mm)),
            ));
            println!(
                "| {cc_placement:?} | {back:?} | {:+.3} | {:.2} / {:.2} | {:.1} | {} | {} | {} | {} |",
                sxy / sxx,
                r.forces[6],
                r.forces[7],
                margin0,
                fixation[0],
                fixation[1],
                fixation[2],
                ranges(&held_mm)
            );
        }
    }
    println!("\nSmallest Hessian eigenvalue; back forces A4 / A5 at the reference input, per CC offset:\n");
    println!("| placement, back | -8 mm | -6 mm | -5 mm | -4 mm | +4 mm | +5 mm | +6 mm | +8 mm |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for (name, d) in details {
        println!("| {name} | {} |", d.join(" | "));
    }
}

/// Whole numbers as runs: `-8..+7`, or `-5, -3..+4`.
fn ranges(v: &[i32]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < v.len() {
        let mut j = i;
        while j + 1 < v.len() && v[j + 1] == v[j] + 1 {
            j += 1;
        }
        out.push(if i == j {
            format!("{:+}", v[i])
        } else {
            format!("{:+}..{:+}", v[i], v[j])
        });
        i = j + 1;
    }
    if out.is_empty() {
        "none".into()
    } else {
        out.join(", ")
    }
}
