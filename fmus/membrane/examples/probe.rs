use membrane::physical::*;
fn main() {
    for &c in &[Contact::Frictionless, Contact::NoSlip] {
        for &d in &[0.1, 0.3, 0.6, 1.0] {
            let t = std::time::Instant::now();
            let radii: Vec<f64> = (0..=10).map(|i| i as f64 * 0.06).collect();
            match contact_path(c, d, &radii, 2) {
                Ok(v) => {
                    for p in v.iter().step_by(2) {
                        println!("{c:?} D {d} a {:.3} p {:.5} rho* {:.5} s {:.5} V {:.5} eq {:.2e}", p.a, p.p, p.rho_star, p.stretch, p.volume(), (p.plate_force()+p.ring_reaction()-p.p*std::f64::consts::PI)/(p.p*std::f64::consts::PI));
                    }
                }
                Err(e) => println!("{c:?} D {d}: {e}"),
            }
            println!("  {:?}", t.elapsed());
        }
    }
}
