//! Prints the outputs of the membrane FMU's model over a grid of inputs (u, gap), for both
//! sets and the chosen model, by calling the `Model` impl directly with tables written to a
//! temporary folder: `cargo run --release -p membrane-fmu --example sweep [model]`.
use fmu_runtime::Model;
use membrane_fmu::{MembraneFmu, MembraneVars};

fn main() {
    let model: i32 = std::env::args().nth(1).map_or(1, |s| s.parse().unwrap());
    let dir = tempfile::tempdir().unwrap();
    membrane_fmu::write_tables(dir.path(), &membrane::TableSpec::default()).unwrap();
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
                    "  u {u:.1}: delta {:.2} mm, R0 {:.1} mm, P_free {:.2} kPa",
                    v.free_deflection * 1e3,
                    v.sphere_radius * 1e3,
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
