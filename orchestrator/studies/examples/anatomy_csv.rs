//! Prints `tests/fmpy/inputs/Anatomy.csv`: constant membrane inputs (Table 5-7 membranes at the
//! reference configuration of Eq. 7-38, evaluated at the monolithic equilibrium) with small couch
//! rotations and skull moments over four rows. `cargo run --release -p studies --example anatomy_csv`.

fn main() {
    use std::sync::Arc;
    let t = Arc::new(
        membrane::MechanicsTables::generate(membrane::Contact::NoSlip, &Default::default())
            .unwrap(),
    );
    let m = patient::Membranes::table_5_7(&patient::MembraneModel::Physical(t)).unwrap();
    let p = patient::Patient::new(m.clone(), Default::default()).unwrap();
    let r = p.reference().unwrap();
    let sol = p
        .solve(
            &r.configuration,
            &Default::default(),
            &r.input,
            &nalgebra::Vector3::zeros(),
        )
        .unwrap();
    let mut head = vec!["\"time\"".to_string()];
    for a in ["rx", "ry", "rz", "tx", "ty", "tz"] {
        head.push(format!("\"couch_{a}\""));
    }
    for i in 1..=8 {
        for n in [
            "force",
            "stiffness",
            "free_deflection",
            "sphere_curvature",
            "evaluated_compression",
        ] {
            head.push(format!("\"{n}_{i}\""));
        }
    }
    for a in ["x", "y", "z"] {
        head.push(format!("\"moment_{a}\""));
    }
    println!("{}", head.join(","));
    let rows: [(f64, [f64; 6], [f64; 3]); 4] = [
        (0.0, [0.0; 6], [0.0; 3]),
        (1.0, [0.0, 0.0, 0.01, 0.001, 0.0, 0.0], [0.0; 3]),
        (2.0, [0.005, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.2]),
        (3.0, [0.0; 6], [0.3, 0.1, 0.0]),
    ];
    for (t, c, mo) in rows {
        let mut v = vec![format!("{t:?}")];
        for x in c {
            v.push(format!("{x:?}"));
        }
        for i in 0..8 {
            let x = sol.equilibrium.actuators[i].compression;
            let s = m.actuators[i].state(r.input[i], x).unwrap();
            for y in [
                s.force,
                s.stiffness,
                s.free_deflection,
                s.sphere_curvature,
                x,
            ] {
                v.push(format!("{y:?}"));
            }
        }
        for x in mo {
            v.push(format!("{x:?}"));
        }
        println!("{}", v.join(","));
    }
}
