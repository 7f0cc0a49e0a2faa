//! Part (b) what the moment acts on.

use anatomy::equilibrium::Problem;
use anatomy::neck::{Link, C1_SKULL_POINT};
use anatomy::Pose;
use nalgebra::{Vector3, Vector5};
use patient::Patient;

use crate::{components, fmt, skull, solve_with_torques, Reference, MODES, THESIS};

pub(crate) fn part_b(p: &Patient, r: &Reference) {
    println!("\n## (b) what the moment acts on (pistons held, nonlinear equilibrium)");
    let law = p.law(&r.u).expect("law");
    let gravity = p.loads(&Pose::zeros(), &Pose::zeros(), &Vector3::zeros());
    let s0 = p.model.forward(&r.q);
    let j_w = |link: Link| {
        s0.jacobian(link.index(), &Vector3::zeros())
            .fixed_rows::<3>(0)
            .into_owned()
    };
    let base = skull(p, &r.q);
    // C4 for the "moment about C4" reading: Fig. 5-2 puts the lower back actuator L1 = 65 mm
    // above C4; our A4 is at y = 135 mm, so C4 at y = 70 mm on the neck's axis (an assumption:
    // the chain has no C4).
    let c4 = Vector3::new(0.0, 0.135 - 0.065, 0.0);
    let cog = p.model.cog_reference();
    println!(
        "(C4 taken at y = {:.0} mm, z = 0; CoG {:?} mm)",
        c4.y * 1e3,
        (cog * 1e3).as_slice()
    );
    for (i, (mode, m)) in MODES.iter().enumerate() {
        let m = Vector3::from(*m);
        println!(
            "{mode} N m (thesis {:.2} deg / {:.2} mm):",
            THESIS[i].0, THESIS[i].1
        );
        // 1. External moment on the skull, reaction on the trunk (Patient::fixation).
        match p.fixation(&r.cfg, &r.u, &m) {
            Ok((_, d)) => println!(
                "   external moment on the skull (reference reading): {}",
                fmt(&d)
            ),
            Err(e) => println!("   external moment on the skull: no equilibrium: {e}"),
        }
        let variants: [(&str, Vector5<f64>); 4] = [
            (
                "constant joint torques J_w,skull^T M (trunk <-> skull)",
                j_w(Link::Skull).transpose() * m,
            ),
            (
                "between skull and C2 ((J_w,skull - J_w,C2)^T M)",
                (j_w(Link::Skull) - j_w(Link::C2)).transpose() * m,
            ),
            (
                "between skull and C1 (the C1-skull joint only)",
                (j_w(Link::Skull) - j_w(Link::C1)).transpose() * m,
            ),
            (
                "between C2 and the trunk (J_w,C2^T M)",
                j_w(Link::C2).transpose() * m,
            ),
        ];
        for (name, tau) in variants {
            if tau.amax() < 1e-12 {
                println!("   {name}: generalised force zero (no joint spans it): 0 deg / 0 mm");
                continue;
            }
            match solve_with_torques(p, &r.cfg, &law, gravity, &tau, &r.q, &Vector5::zeros()) {
                Ok(q) => println!(
                    "   {name}: tau {:.3?} -> {}",
                    tau.as_slice(),
                    fmt(&(skull(p, &q) - base))
                ),
                Err(e) => println!("   {name}: {e}"),
            }
        }
        // A force F at the CoG, perpendicular to the lever from C4, with moment M about C4.
        let lever = cog - c4;
        let axis = m.normalize();
        let perp = lever - axis * axis.dot(&lever);
        let f = m.cross(&perp) / perp.norm_squared();
        let mut loads = gravity;
        loads.gravity += f;
        let prob = Problem {
            model: &p.model,
            actuators: &r.cfg.geometry,
            law: &law,
            loads,
            contact: &anatomy::contact::POINT,
        };
        match prob.solve(&r.q, &p.settings) {
            Ok(e) => println!(
                "   force {:.2?} N at the CoG (its moment about C4 {:.3?}, about the condyle {:.3?} N m): {}\n      {}",
                f.as_slice(),
                lever.cross(&f).as_slice(),
                ((cog - C1_SKULL_POINT).cross(&f)).as_slice(),
                fmt(&(skull(p, &e.q) - base)),
                components(&(skull(p, &e.q) - base))
            ),
            Err(e) => println!("   force at the CoG: {e}"),
        }
    }
}
