//! Prints the outputs of the membrane FMU's model over a grid of inputs (u, gap), for both
//! sets and the chosen model, by calling the `Model` impl directly with tables written to a
//! temporary folder: `cargo run --release -p membrane-fmu --example sweep [model]`.
use fmu_runtime::Model;
use membrane_fmu::{MembraneFmu, MembraneVars};

fn main() {
    let model: i32 = std::env::args().nth(1).map_or(1, |s| s.parse().unwrap());
    let dir = tempfile::tempdir().unwrap();
    membrane_fmu::write_tables(dir.path(), &membrane::TableSpec::default()).unwrap();
    // Pressure at the preload force (15 N side, 21.4 N back, Section 5-4-2) over the working
    // range: what the default relief-valve threshold is compared with.
    for (prm, f, contact) in [
        (
            membrane::ActuatorParams::side_optimal(),
            15.0,
            membrane::Contact::NoSlip,
        ),
        (
            membrane::ActuatorParams::back_optimal(),
            21.4,
            membrane::Contact::NoSlip,
        ),
    ] {
        let t = membrane::table_file::load(&dir.path().join(membrane_fmu::NO_SLIP_TABLES)).unwrap();
        assert_eq!(t.contact.contact, contact);
        let act = membrane::Actuator::physical(prm, std::sync::Arc::new(t)).unwrap();
        print!("preload {f} N:");
        for g in 5..=15 {
            match membrane::design::preload_state(&act, g as f64 * 1e-3, f) {
                Ok((u, st)) => print!(" {g} mm u {u:.3} P {:.2} kPa;", st.pressure * 1e-3),
                Err(e) => print!(" {g} mm: {e};"),
            }
        }
        println!();
    }
    for set in [1, 2] {
        let mut v = MembraneVars {
            set,
            model,
            ..Default::default()
        };
        let mut m = MembraneFmu::new(&v, Some(dir.path())).unwrap();
        m.exit_initialization(&mut v).unwrap();
        println!(
            "set {set} model {model}: R {} mm, V {} mL, limit delta {:.2} mm at {:.2} kPa",
            v.radius * 1e3,
            v.piston_volume * 1e6,
            v.limit_deflection * 1e3,
            v.limit_pressure * 1e-3
        );
        for i in 0..=10 {
            let u = i as f64 / 10.0;
            v.piston = u;
            v.compression = 0.0;
            match m.update_outputs(&mut v) {
                Ok(()) => println!(
                    "  u {u:.1}: delta {:.2} mm, kappa {:.2} 1/m, P_free {:.2} kPa",
                    v.free_deflection * 1e3,
                    v.sphere_curvature,
                    v.pressure * 1e-3
                ),
                Err(e) => println!("  u {u:.1}: {e}"),
            }
            let delta = v.free_deflection;
            for gap_mm in [5.0, 10.0, 15.0, 25.0] {
                let x = delta - gap_mm * 1e-3;
                if x <= 0.0 {
                    continue;
                }
                v.compression = x;
                match m.update_outputs(&mut v) {
                    Ok(()) => println!(
                        "    gap {gap_mm:>4} mm (x {:.2} mm): P {:.2} kPa, F {:.2} N, k {:.0} N/m, a {:.1} mm, est gap {:.3} mm",
                        x * 1e3,
                        v.pressure * 1e-3,
                        v.force,
                        v.stiffness,
                        v.contact_radius * 1e3,
                        v.estimated_gap * 1e3
                    ),
                    Err(e) => println!("    gap {gap_mm} mm: {e}"),
                }
            }
        }
    }
}
