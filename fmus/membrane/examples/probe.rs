use membrane::*;
use std::sync::Arc;
fn main() {
    println!(
        "Table 5-4 {:?}",
        design::minimum_stiffness(&Default::default(), 0.6e-3, 0.3f64.to_radians())
    );
    for c in [Contact::NoSlip, Contact::Frictionless] {
        let tab = Arc::new(MechanicsTables::generate(c, &TableSpec::default()).unwrap());
        for (prm, f) in [
            (ActuatorParams::side_optimal(), 15.0),
            (ActuatorParams::back_optimal(), 21.4),
        ] {
            let act = Actuator::physical(prm.clone(), tab.clone()).unwrap();
            let gaps: Vec<f64> = (5..=15).map(|g| g as f64 * 1e-3).collect();
            let curve = design::stiffness_at_preload(&act, f, &gaps);
            match curve {
                Ok(c2) => {
                    for (g, u, k) in c2 {
                        print!("{:.0}mm u={:.3} k={:.0}; ", g * 1e3, u, k);
                    }
                    println!(" [{c:?} R={}]", prm.radius);
                }
                Err(e) => println!("{e}"),
            }
        }
        let gact = Actuator::geometric(ActuatorParams::side_optimal()).unwrap();
        let gaps: Vec<f64> = (5..=15).map(|g| g as f64 * 1e-3).collect();
        if let Ok(c2) = design::stiffness_at_preload(&gact, 15.0, &gaps) {
            for (g, u, k) in c2 {
                print!("{:.0}mm u={:.3} k={:.0}; ", g * 1e3, u, k);
            }
            println!(" [geometric side]");
        }
        let gact = Actuator::geometric(ActuatorParams::back_optimal()).unwrap();
        if let Ok(c2) = design::stiffness_at_preload(&gact, 21.4, &gaps) {
            for (g, u, k) in c2 {
                print!("{:.0}mm u={:.3} k={:.0}; ", g * 1e3, u, k);
            }
            println!(" [geometric back]");
        }
    }
}
