//! The fixation study behind `docs/actuator_layout.md` (Table 7-4): the skull's
//! response to the subconscious moments of Table 5-3, linear (the Hessian of `Pi` at the
//! reference) and nonlinear (the equilibrium re-solved with the pistons held), for the layout
//! and for the variants the note discusses: A3 at its alternative place, A4 on the neck, the neck
//! translations held (Table 5-4's fixed pivot) and other base-plate gaps.
//! `cargo run --release -p studies --example fixation_study`.

use std::sync::Arc;

use anatomy::actuator::{thesis_layout, Placement, COUNT};
use anatomy::mesh::{contacts, HeadNeckMesh};
use anatomy::neck::Link;
use anatomy::{Coordinates, HeadNeck, Pose, Roi};
use membrane::{Contact, MechanicsTables, TableSpec};
use nalgebra::{Vector3, Vector5};
use patient::{MembraneModel, Membranes, Parameters, Patient};

/// The device fitted to the generated head as `patient::model::fitted_layout` does, with A3 at
/// `a3` (device frame, `-` side) and every base plate `gap` behind its contact.
fn layout(a3: Vector3<f64>, gap: f64) -> [Placement; COUNT] {
    let mut l = thesis_layout();
    for (i, s) in [(2usize, 1.0), (5, -1.0)] {
        l[i].point = Vector3::new(s * a3.x, a3.y, a3.z);
        l[i].base = l[i].point - anatomy::actuator::BASE_STANDOFF * l[i].axis;
    }
    let c = contacts(
        &HeadNeck::thesis(),
        &HeadNeckMesh::thesis(),
        &l,
        &Pose::zeros(),
        &Coordinates::zeros(),
    )
    .expect("every axis meets the head");
    for (pl, ct) in l.iter_mut().zip(c.iter()) {
        pl.point = ct.point;
        pl.base = ct.point - gap * pl.axis;
        pl.link = ct.geometry.link;
    }
    l
}

fn study(name: &str, p: &Patient, links: &[(usize, Link)]) {
    let mut cfg = p
        .configure(&Pose::zeros())
        .expect("reference configuration");
    for &(i, l) in links {
        cfg.geometry[i].link = l;
    }
    let r = match p.reference_at(cfg) {
        Ok(r) => r,
        Err(e) => {
            println!("{name}: no reference input: {e}");
            return;
        }
    };
    let sol = p
        .solve(
            &r.configuration,
            &Pose::zeros(),
            &r.input,
            &Vector3::zeros(),
        )
        .expect("equilibrium at the reference input");
    let compliance = sol
        .equilibrium
        .hessian
        .try_inverse()
        .expect("regular Hessian");
    let s = p.model.forward(&r.q);
    let j_roi = p.model.roi_jacobian(&s, Roi::Skull).expect("skull ROI");
    let j_w = s
        .jacobian(Link::Skull.index(), &Vector3::zeros())
        .fixed_rows::<3>(0)
        .into_owned();
    println!(
        "== {name}\n   forces {:?} N\n   stiffness {:?} kN/m",
        r.forces.map(|f| (f * 100.0).round() / 100.0).as_slice(),
        sol.equilibrium
            .actuators
            .iter()
            .map(|a| (a.stiffness / 100.0).round() / 10.0)
            .collect::<Vec<_>>()
    );
    // Senses: x = y x z, so +M_x is flexion; extension is -M_x (Table 5-3).
    let cases = [
        ("extension 1.30", Vector3::new(-1.30, 0.0, 0.0)),
        ("flexion 0.52", Vector3::new(0.52, 0.0, 0.0)),
        ("flexion sense at 1.30", Vector3::new(1.30, 0.0, 0.0)),
        ("lateral bending 0.64", Vector3::new(0.0, 0.0, 0.64)),
        ("axial rotation 0.43", Vector3::new(0.0, 0.43, 0.0)),
    ];
    for (mode, m) in cases {
        let tau: Vector5<f64> = j_w.transpose() * m;
        let dy = j_roi * (compliance * tau);
        let nonlinear = match p.fixation(&r.configuration, &r.input, &m) {
            Ok((_, d)) => format!(
                "{:.3} deg {:.3} mm",
                d.fixed_rows::<3>(0).amax().to_degrees(),
                d.fixed_rows::<3>(3).amax() * 1e3
            ),
            Err(e) => format!("no equilibrium: {e}"),
        };
        println!(
            "   {mode} N m: linear {:.3} deg {:.3} mm | nonlinear {nonlinear}",
            dy.fixed_rows::<3>(0).amax().to_degrees(),
            dy.fixed_rows::<3>(3).amax() * 1e3
        );
    }
}

fn main() {
    let t = Arc::new(MechanicsTables::generate(Contact::NoSlip, &TableSpec::default()).unwrap());
    let m = Membranes::table_5_7(&MembraneModel::Physical(t)).unwrap();
    let base = Patient::new(m, Parameters::default()).unwrap();
    let a3 = anatomy::actuator::A3_POINT;
    study("layout (10 mm gaps)", &base, &[]);
    let mut old = base.clone();
    old.layout = layout(Vector3::new(-0.065, 0.200, 0.060), 0.010);
    study("earlier A3 [-0.065 0.200 0.060]", &old, &[]);
    study("A4 on the neck (C2)", &base, &[(6, Link::C2)]);
    let mut held = base.clone();
    held.model.stiffness[0] = 1e7;
    held.model.stiffness[1] = 1e7;
    study("neck translations held (K11 = K22 = 1e7 N/m)", &held, &[]);
    for gap in [0.0075, 0.0125, 0.015] {
        let mut g = base.clone();
        g.layout = layout(a3, gap);
        study(&format!("base plates {} mm", gap * 1e3), &g, &[]);
    }
}
