use membrane::*;
use std::sync::Arc;
fn main() {
    for c in [Contact::Frictionless, Contact::NoSlip] {
        let tab = Arc::new(MechanicsTables::generate(c, &TableSpec::default()).unwrap());
        for prm in [ActuatorParams::side_optimal(), ActuatorParams::back_optimal()] {
            let act = Actuator::physical(prm.clone(), tab.clone()).unwrap();
            for &u in &[0.5, 0.8, 1.0] {
                let delta = act.free_deflection(u).unwrap();
                for &gap in &[5e-3, 10e-3, 15e-3] {
                    if gap >= delta { continue; }
                    let x = delta - gap;
                    let st = match act.state(u, x) { Ok(s) => s, Err(e) => { println!("{c:?} R {} u {u} gap {gap}: {e}", prm.radius); continue; } };
                    let t = std::time::Instant::now();
                    let d = membrane::direct::closed_state(&prm, c, u, x, 0.01).unwrap();
                    println!("{c:?} R {} u {u} gap {gap} P {:.2} F {:.3} k {:.0} (p {:.0} a {:.0}) | direct P {:.2} F {:.3} relP {:.1e} relF {:.1e} ({:?})",
                        prm.radius, st.pressure, st.force, st.stiffness, st.stiffness_pressure, st.stiffness_area, d.pressure, d.force,
                        st.pressure/d.pressure-1.0, st.force/d.force-1.0, t.elapsed());
                }
            }
        }
    }
}
