//! The stuck-patch contact (`anatomy::contact::stuck`) beside the thesis' point contact
//! (Eq. 6-32) on the monolithic patient: Table 5-7 membranes on the no-slip tables, the median
//! patient, the device fitted 10 mm behind the generated head, the pistons at the reference
//! input of Eq. (7-38). Figures for `docs/contact.md`.
//!
//! ```text
//! cargo run --release -p studies --example contact_study [-- --parts abc]
//! ```
//! * (a) the reference equilibrium: smallest Hessian eigenvalue, each membrane's `k_t`;
//! * (b) Table 7-4: the Table 5-3 moments on the skull with the pistons held;
//! * (c) CC body offsets -8..+8 mm at the reference input, with the head placement of
//!   Eq. (6-20) weighting the CC location (default) and leaving it out: is the head held, and
//!   is the equilibrium a minimum?

use std::sync::Arc;

use anatomy::actuator::{Actuator, PerActuator};
use anatomy::contact::ContactKind;
use anatomy::{Coordinates, Pose, Roi};
use master::scenario::DEG;
use membrane::{Contact, MechanicsTables, TableSpec};
use nalgebra::Vector3;
use patient::model::ContactSettings;
use patient::{Configuration, MembraneModel, Membranes, Parameters, Patient, Reference, Solution};
/// Table 5-3's moments (body frame; extension is -M_x) and Table 7-4's figures (deg / mm).
const MODES: [(&str, [f64; 3], (f64, f64)); 3] = [
    ("extension 1.30 N m", [-1.30, 0.0, 0.0], (0.14, 0.10)),
    ("lateral bending 0.64 N m", [0.0, 0.0, 0.64], (0.06, 0.09)),
    ("axial rotation 0.43 N m", [0.0, 0.43, 0.0], (0.14, 0.48)),
];

/// The equilibrium at input `u` from `start` under `moment`, with the patient's contact law;
/// for the stuck patch with anchors `anchors` (the patches of `cfg` when `None`). Returns the
/// solution and the anchors after it.
fn solve(
    p: &Patient,
    cfg: &Configuration,
    u: &PerActuator,
    moment: &Vector3<f64>,
    start: &Coordinates,
    anchors: Option<[Vector3<f64>; 8]>,
) -> Result<(Solution, [Vector3<f64>; 8]), String> {
    match p.contact.kind {
        ContactKind::Point => p
            .solve_from(cfg, &Pose::zeros(), u, moment, start)
            .map(|s| (s, [Vector3::zeros(); 8]))
            .map_err(|e| e.to_string()),
        ContactKind::Stuck => {
            let law = p.law(u).map_err(|e| e.to_string())?;
            let a = anchors.unwrap_or_else(|| p.patches_at(cfg).anchors);
            p.solve_stuck(cfg, &Pose::zeros(), &law, moment, start, &a)
                .map(|s| (s.solution, s.anchors))
                .map_err(|e| e.to_string())
        }
    }
}

fn skull(p: &Patient, q: &Coordinates) -> Pose {
    p.model
        .roi_pose(&p.model.forward(q), Roi::Skull)
        .expect("skull is on the chain")
}

fn margin(s: &Solution) -> f64 {
    s.equilibrium.stability_margin()
}

fn label(c: &ContactSettings) -> String {
    match c.kind {
        ContactKind::Point => "point (Eq. 6-32)".into(),
        ContactKind::Stuck => format!("stuck, mu {}, k_t x{}", c.friction, c.stiffness_scale),
    }
}

/// One part of the study, on the reference patient, its reference and the contact laws.
type Part = fn(&Patient, &Reference, &[ContactSettings]);

/// (a) The reference equilibrium per contact law: its smallest Hessian eigenvalue, forces
/// and tangential stiffness.
fn part_a(base: &Patient, r: &Reference, contacts: &[ContactSettings]) {
    let zero = Vector3::zeros();
    println!("## (a) reference equilibrium (pistons at Eq. 7-38's input)\n");
    println!("| contact | smallest Hessian eigenvalue | forces A1- A2- A3- A4 A5 [N] | k_t A1- A2- A3- A4 A5 [N/m] |");
    println!("|---|---|---|---|");
    for c in &contacts[..2] {
        let mut p = base.clone();
        p.contact = *c;
        let (s, _) = solve(&p, &r.configuration, &r.input, &zero, &r.q, None).unwrap();
        let law = p.law(&r.input).unwrap();
        let f = s.equilibrium.forces();
        let kt: Vec<String> = [0usize, 1, 2, 6, 7]
            .iter()
            .map(|&i| {
                use anatomy::actuator::ActuatorLaw;
                format!(
                    "{:.0}",
                    law.tangential_stiffness(
                        Actuator::ALL[i],
                        s.equilibrium.actuators[i].compression
                    )
                )
            })
            .collect();
        println!(
            "| {} | {:.2} | {:.2} {:.2} {:.2} {:.2} {:.2} | {} |",
            label(c),
            margin(&s),
            f[0],
            f[1],
            f[2],
            f[6],
            f[7],
            kt.join(" ")
        );
    }
}

/// (b) Table 7-4 per contact law: the moment on the skull with the pistons held.
fn part_b(base: &Patient, r: &Reference, contacts: &[ContactSettings]) {
    let zero = Vector3::zeros();
    println!("\n## (b) Table 7-4: moment on the skull, pistons held (worst component, deg / mm)\n");
    println!("| contact | extension | lateral bending | axial rotation |");
    println!("|---|---|---|---|");
    println!(
        "| thesis (Table 7-4) | {:.2} / {:.2} | {:.2} / {:.2} | {:.2} / {:.2} |",
        MODES[0].2 .0, MODES[0].2 .1, MODES[1].2 .0, MODES[1].2 .1, MODES[2].2 .0, MODES[2].2 .1
    );
    for c in contacts {
        let mut p = base.clone();
        p.contact = *c;
        let (s0, a0) = solve(&p, &r.configuration, &r.input, &zero, &r.q, None).unwrap();
        let mut cells = Vec::new();
        for (_, mo, _) in MODES {
            let mo = Vector3::from(mo);
            let cell = match solve(
                &p,
                &r.configuration,
                &r.input,
                &mo,
                &s0.equilibrium.q,
                Some(a0),
            ) {
                Ok((s, _)) => {
                    let d = skull(&p, &s.equilibrium.q) - skull(&p, &s0.equilibrium.q);
                    format!(
                        "{:.3} / {:.3}",
                        d.fixed_rows::<3>(0).amax() / DEG,
                        d.fixed_rows::<3>(3).amax() * 1e3
                    )
                }
                Err(e) => format!("fails ({})", e.chars().take(40).collect::<String>()),
            };
            cells.push(cell);
        }
        println!("| {} | {} |", label(c), cells.join(" | "));
    }
}

/// (c) The smallest Hessian eigenvalue over CC body offsets, per contact law and placement.
fn part_c(base: &Patient, r: &Reference, contacts: &[ContactSettings]) {
    let zero = Vector3::zeros();
    println!("\n## (c) CC body offsets at the reference input: smallest Hessian eigenvalue (x: no equilibrium)\n");
    let offsets: Vec<f64> = (-8..=8).map(|v| v as f64).collect();
    println!(
        "| contact, placement | {} |",
        offsets
            .iter()
            .map(|o| format!("{o:+.0}"))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    println!("|---|{}", "---|".repeat(offsets.len()));
    for c in &contacts[..2] {
        for cc_free in [false, true] {
            let mut p = base.clone();
            p.contact = *c;
            if cc_free {
                p.placement.scale[4] = 1e3; // L_y = 1 km: the CC location not weighted
            }
            let cells: Vec<String> = offsets
                .iter()
                .map(|ty| {
                    let mut b = Pose::zeros();
                    b[4] = ty * 1e-3;
                    let Ok(cfg) = p.configure(&b) else {
                        return "x".into();
                    };
                    match solve(&p, &cfg, &r.input, &zero, &cfg.placed, None) {
                        Ok((s, _)) => format!("{:.1}", margin(&s)),
                        Err(_) => "x".into(),
                    }
                })
                .collect();
            println!(
                "| {}, {} | {} |",
                label(c),
                if cc_free {
                    "CC left out"
                } else {
                    "CC weighted"
                },
                cells.join(" | ")
            );
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let parts = args
        .iter()
        .position(|a| a == "--parts")
        .and_then(|i| args.get(i + 1))
        .cloned()
        .unwrap_or_else(|| "abc".into());
    let t = Arc::new(MechanicsTables::generate(Contact::NoSlip, &TableSpec::default()).unwrap());
    let m = Membranes::table_5_7(&MembraneModel::Physical(t)).unwrap();
    let base = Patient::new(m, Parameters::default()).unwrap();
    let r = base.reference().expect("reference");
    let contacts = [
        ContactSettings::default(),
        ContactSettings::stuck(),
        ContactSettings {
            friction: 0.3,
            ..ContactSettings::stuck()
        },
        ContactSettings {
            friction: 0.7,
            ..ContactSettings::stuck()
        },
        ContactSettings {
            stiffness_scale: 0.5,
            ..ContactSettings::stuck()
        },
        ContactSettings {
            stiffness_scale: 2.0,
            ..ContactSettings::stuck()
        },
    ];
    for (part, run) in [('a', part_a as Part), ('b', part_b), ('c', part_c)] {
        if parts.contains(part) {
            run(&base, &r, &contacts);
        }
    }
}
