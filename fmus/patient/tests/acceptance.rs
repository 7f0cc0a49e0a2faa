//! Acceptance items of the anatomy issue that need the real membrane: the monolithic model
//! with the physical no-slip membranes (Table 5-7 sets) on the tables.

use std::sync::{Arc, OnceLock};

use anatomy::actuator::COUNT;
use membrane::{Contact, MechanicsTables, TableSpec};
use nalgebra::Vector3;
use patient::{MembraneModel, Membranes, Parameters, Patient};

fn tables() -> Arc<MechanicsTables> {
    static T: OnceLock<Arc<MechanicsTables>> = OnceLock::new();
    T.get_or_init(|| {
        let t0 = std::time::Instant::now();
        let t =
            Arc::new(MechanicsTables::generate(Contact::NoSlip, &TableSpec::default()).unwrap());
        eprintln!("tables generated in {:?}", t0.elapsed());
        t
    })
    .clone()
}

fn patient() -> Patient {
    let m = Membranes::table_5_7(&MembraneModel::Physical(tables())).unwrap();
    Patient::new(m, Parameters::default()).unwrap()
}

#[test]
fn scratch() {
    let p = patient();
    let r = p.reference().unwrap();
    eprintln!(
        "q0 {:?}\nu0 {:?}\nF {:?}\nres {:e} lambda {:?} mu {:?} stat {:e}",
        r.q.as_slice(),
        r.input.as_slice(),
        r.forces.as_slice(),
        r.residual,
        r.lambda.as_slice(),
        r.mu.as_slice(),
        r.stationarity
    );
    eprintln!("strokes {:?}", r.configuration.strokes().as_slice());
    let sol = p
        .solve(
            &r.configuration,
            &Default::default(),
            &r.input,
            &Vector3::zeros(),
        )
        .unwrap();
    eprintln!(
        "eq q {:?} it {} margin {}",
        sol.equilibrium.q.as_slice(),
        sol.equilibrium.iterations,
        sol.equilibrium.stability_margin()
    );
    for (name, m) in [
        ("ext", Vector3::new(1.30, 0.0, 0.0)),
        ("lat", Vector3::new(0.0, 0.0, 0.64)),
        ("ax", Vector3::new(0.0, 0.43, 0.0)),
    ] {
        match p.fixation(&r.configuration, &r.input, &m) {
            Ok((_, dy)) => eprintln!(
                "{name}: rot {:?} deg, trans {:?} mm",
                dy.fixed_rows::<3>(0).map(|v| v.to_degrees()).as_slice(),
                dy.fixed_rows::<3>(3).map(|v| v * 1e3).as_slice()
            ),
            Err(e) => eprintln!("{name}: {e}"),
        }
    }
    let _ = COUNT;
}
