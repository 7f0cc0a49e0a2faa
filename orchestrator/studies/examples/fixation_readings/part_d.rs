//! Part (d) stiffness and lever arms.

use anatomy::equilibrium::Problem;
use anatomy::neck::{C1_SKULL_POINT, C2_C1_AXIS_Z, C3_C2_POINT};
use anatomy::Pose;
use master::scenario::DEG;
use nalgebra::Vector3;
use patient::Patient;

use crate::{fmt, skull_jacobians, Reference, MODES, THESIS};

pub(crate) fn part_d(p: &Patient, r: &Reference) {
    println!("\n## (d) implied stiffness, lever arms, 1D vs 3D");
    let h = r.hessian;
    // Schur complement of the rotational block on the translations q1, q2, and the diagonal.
    let (jw, j_roi) = skull_jacobians(p, &r.q);
    let c = h.try_inverse().expect("regular Hessian");
    for (i, (mode, m)) in MODES.iter().enumerate() {
        let m = Vector3::from(*m);
        let (tr, tt) = THESIS[i];
        let implied = m.norm() / (tr * DEG);
        let dy = j_roi * (c * (jw.transpose() * m));
        let rot = dy.fixed_rows::<3>(0).amax();
        let tra = dy.fixed_rows::<3>(3).amax();
        let joint = match i {
            0 => 4,
            1 => 2,
            _ => 3,
        };
        println!(
            "{mode}: thesis M/theta = {implied:.0} N m/rad, lever t/theta = {:.0} mm;\n\
             ours (linear, pistons held): M/theta = {:.1} N m/rad, t/theta = {:.1} mm, H_{}{} = {:.1} N m/rad",
            tt * 1e-3 / (tr * DEG) * 1e3,
            m.norm() / rot,
            tra / rot * 1e3,
            joint + 1,
            joint + 1,
            h[(joint, joint)]
        );
    }
    tangential_what_if(p, r);
    constant_force(p, r);
    lever_arms(p);
    table_5_2_cog(p);
}

/// A tangential stiffness at every contact, as a no-slip patch would give: the errors.
fn tangential_what_if(p: &Patient, r: &Reference) {
    let h = r.hessian;
    let s0 = p.model.forward(&r.q);
    let (jw, j_roi) = skull_jacobians(p, &r.q);
    // What-if (not the thesis' model: Eq. 6-32 is a frictionless point contact): a tangential
    // stiffness at every contact, `ratio` times the actuator's normal stiffness, as a no-slip
    // patch gripping the head would give; linear, pistons held.
    println!(
        "what-if, tangential contact stiffness k_t = ratio x k at every contact (linear; Eq. 6-32 has none):"
    );
    for ratio in [0.25, 0.5, 1.0, 2.0] {
        let mut ht = h;
        for (i, g) in r.cfg.geometry.iter().enumerate() {
            let j = s0
                .jacobian(g.link.index(), &g.contact)
                .fixed_rows::<3>(3)
                .into_owned();
            let n = r.cfg.geometry[i].axis;
            let t = nalgebra::Matrix3::identity() - n * n.transpose();
            ht += ratio * r.stiffness[i] * j.transpose() * t * j;
        }
        let ct = ht.try_inverse().expect("regular");
        let cells: Vec<String> = MODES
            .iter()
            .map(|(mode, m)| {
                let dy = j_roi * (ct * (jw.transpose() * Vector3::from(*m)));
                format!(
                    "{mode} {:.3}/{:.3}",
                    dy.fixed_rows::<3>(0).amax() / DEG,
                    dy.fixed_rows::<3>(3).amax() * 1e3
                )
            })
            .collect();
        println!("   ratio {ratio}: {}", cells.join(", "));
    }
}

/// The Hessian left with constant clamping forces (every actuator's k = 0).
fn constant_force(p: &Patient, r: &Reference) {
    let h = r.hessian;
    // Constant clamping force (every actuator's k = 0: a force-controlled actuator): what is left
    // of the Hessian is the joints, gravity and the point contacts' geometric terms.
    let e = {
        let law = p.law(&r.u).expect("law");
        Problem {
            model: &p.model,
            actuators: &r.cfg.geometry,
            law: &law,
            loads: p.loads(&Pose::zeros(), &Pose::zeros(), &Vector3::zeros()),
            contact: &anatomy::contact::POINT,
        }
        .evaluate(&r.q)
    };
    let mut h0 = h;
    for a in e.actuators.iter() {
        h0 -= a.stiffness * a.gradient * a.gradient.transpose();
    }
    let eig = (0.5 * (h0 + h0.transpose())).symmetric_eigenvalues();
    println!(
        "constant clamping forces (all k = 0): Hessian eigenvalues {:.2?} (N/m, N m/rad mixed):\n\
         {}",
        eig.as_slice(),
        if eig.min() <= 0.0 {
            "not positive definite: no stable fixation at all"
        } else {
            "positive definite"
        }
    );
}

/// The skull ROI's (CoG's) lever arm about points of the chain.
fn lever_arms(p: &Patient) {
    // Distance of the skull ROI (CoG) from points of the chain, per rotation axis: the largest
    // translation component of the CoG for a unit rotation about an axis through the point.
    let cog = p.model.cog_reference();
    let points = [
        ("T1 (origin)", Vector3::zeros()),
        ("C4 (y = 70 mm, assumed)", Vector3::new(0.0, 0.070, 0.0)),
        ("C3-C2 joint", C3_C2_POINT),
        ("A1 height (y = 100 mm)", Vector3::new(0.0, 0.100, 0.0)),
        ("C2 (axial axis)", Vector3::new(0.0, 0.11214, C2_C1_AXIS_Z)),
        ("C1-skull (condyle)", C1_SKULL_POINT),
        ("A4 contact", p.layout[6].point),
        ("A5 contact", p.layout[7].point),
        ("A2 contact", p.layout[1].point),
        ("A3 contact", p.layout[2].point),
    ];
    println!("CoG lever arm (largest translation component per unit rotation, mm) about x | z | y through:");
    for (name, pt) in points {
        let d = cog - pt;
        let arm = |axis: Vector3<f64>| axis.cross(&d).amax() * 1e3;
        println!(
            "   {name:<26} {:6.1} | {:6.1} | {:6.1}",
            arm(Vector3::x()),
            arm(Vector3::z()),
            arm(Vector3::y())
        );
    }
}

/// Table 5-2's CoG in place of Section 6-3-3's.
fn table_5_2_cog(p: &Patient) {
    // Table 5-2's CoG ([0 176 27] mm) instead of Section 6-3-3's (the skull ROI moves with it).
    let mut p2 = p.clone();
    p2.model.cog_offset = Vector3::new(0.0, 0.176, 0.027) - C1_SKULL_POINT;
    // The same head in the same place: the placement target follows the ROI.
    p2.device_centre = anatomy::placement::device_centre(&p2.model);
    match p2.reference() {
        Ok(r2) => {
            let cells: Vec<String> = MODES
                .iter()
                .map(|(mode, m)| {
                    match p2.fixation(&r2.configuration, &r2.input, &Vector3::from(*m)) {
                        Ok((_, d)) => format!("{mode} {}", fmt(&d)),
                        Err(e) => format!("{mode}: {e}"),
                    }
                })
                .collect();
            println!(
                "Table 5-2's CoG [0 176 27] mm (back forces {:.2} / {:.2} N): {}",
                r2.forces[6],
                r2.forces[7],
                cells.join(", ")
            );
        }
        Err(e) => println!("Table 5-2's CoG: no reference: {e}"),
    }
    println!(
        "Table 7-2's metric (1D RMS pooled over the registered ROIs, body + skull; the body does\n\
         not move with the pistons held): skull / sqrt(2); pooled over the three directions as\n\
         well: skull / sqrt(6): extension {:.3} / {:.3} deg",
        1.181 / 2f64.sqrt(),
        1.181 / 6f64.sqrt()
    );
    println!(
        "1D vs 3D (Eq. B-1/B-2): one non-zero component makes the 3D error equal to the 1D one;\n\
         read as 3D/1.60 (mu' = 1.60 sigma) our extension would be {:.3} deg, as 3D/sqrt(3) {:.3} deg",
        1.181 / 1.60,
        1.181 / 3f64.sqrt()
    );
}
