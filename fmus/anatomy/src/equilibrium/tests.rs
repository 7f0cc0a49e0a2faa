//! Tests of the equilibrium: stationarity, balance by statics, the minimisation, the base
//! plates, and the input sensitivities against re-solving.

use super::*;
use crate::actuator::{nominal_geometry, LinearSpring};
use crate::test_support::central;

fn law() -> LinearSpring {
    // Section 5-4-2's preloads (15 N side, 21.4 N back) with the inputs perturbed per
    // actuator (+-0.01 in u = +-0.5 mm of free deflection, about +-4 N), so that the head
    // is pushed off-centre in every direction.
    let mut l = LinearSpring::nominal();
    let d = [0.004, -0.006, 0.009, -0.01, 0.007, -0.003, 0.002, 0.008];
    for (u, du) in l.input.iter_mut().zip(d) {
        *u += du;
    }
    l
}

/// The thesis' head and neck, the nominal actuator geometry and the test law.
struct Fixture {
    m: HeadNeck,
    geom: [ActuatorGeometry; COUNT],
    law: LinearSpring,
}

fn fixture() -> Fixture {
    Fixture {
        m: HeadNeck::thesis(),
        geom: nominal_geometry(),
        law: law(),
    }
}

/// A gravity off the couch's axes with the moment `moment`, for the derivative checks at
/// random `q`.
fn tilted(moment: Vector3<f64>) -> Loads {
    Loads {
        gravity: Vector3::new(3.0, -5.0, -42.0),
        moment,
    }
}

/// The largest `deviation(q)` over 20 random `q` (0.2 of [`crate::neck::tests::random_q`])
/// drawn from `seed`.
fn worst_over_random_q(seed: u64, mut deviation: impl FnMut(&Coordinates) -> f64) -> f64 {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut worst: f64 = 0.0;
    for _ in 0..20 {
        let q = crate::neck::tests::random_q(&mut rng) * 0.2;
        worst = worst.max(deviation(&q));
    }
    worst
}

/// The point-contact problem of `law` on `geom` under `loads`.
fn problem<'a, L: ActuatorLaw>(
    m: &'a HeadNeck,
    geom: &'a [ActuatorGeometry; COUNT],
    law: &'a L,
    loads: Loads,
) -> Problem<'a, L> {
    Problem {
        model: m,
        actuators: geom,
        law,
        loads,
        contact: &crate::contact::POINT,
    }
}

/// The supine loads with the applied moment `moment`.
fn with_moment(m: &HeadNeck, moment: Vector3<f64>) -> Loads {
    Loads {
        moment,
        ..Loads::supine(m)
    }
}

#[test]
fn equilibrium_with_the_test_law_is_stationary_positive_definite_and_balanced() {
    let Fixture { m, geom, law } = fixture();
    let p = Problem::supine(&m, &geom, &law);
    let eq = p
        .solve(&Coordinates::zeros(), &Settings::default())
        .unwrap();
    eprintln!(
        "q_eq = {:?}, residual {:e}, iterations {}",
        eq.q.as_slice(),
        eq.residual.amax(),
        eq.iterations
    );
    assert!(eq.residual.amax() < 1e-9);
    // Hessian of Pi positive definite (symmetric here: no applied moment).
    assert!((eq.hessian - eq.hessian.transpose()).amax() < 1e-9);
    let ev = eq.hessian.symmetric_eigenvalues();
    eprintln!("Hessian eigenvalues {:?}", ev.as_slice());
    assert!(ev.min() > 0.0, "{ev:?}");
    // Independent statics: every joint transmits exactly its spring load (to 1e-9 N / N m).
    let b = p.load_balance(&eq.q);
    eprintln!("joint balance residual {:e}", b.joint_residual.amax());
    assert!(b.joint_residual.amax() < 1e-9, "{:?}", b.joint_residual);
    // The actuators carry gravity, F_g = 4.36 * 9.81 = 42.8 N (Section 6-3-3), less what the
    // neck's AP spring takes (K22 q2); no AP force is left over.
    let fg = 4.36 * 9.81;
    let f_act: Vector3<f64> = eq.actuators.iter().map(|a| a.force * a.direction).sum();
    eprintln!(
        "actuator force sum {:?} N, K22 q2 = {} N",
        f_act.as_slice(),
        m.stiffness[1] * eq.q[1]
    );
    assert!((f_act.z - fg - m.stiffness[1] * eq.q[1]).abs() < 1e-9);
    assert!((b.total_force.x - m.stiffness[0] * eq.q[0]).abs() < 1e-9);
    for a in &eq.actuators {
        assert!(a.compression > 0.0 && a.stroke > 0.0);
    }
}

#[test]
fn solve_until_is_solve_unless_it_gives_up_and_then_where_asked() {
    // Never giving up: the same iterates as `solve` (bit for bit). Giving up at the third
    // iterate: NoConvergence after two accepted steps, asked with the iterate `solve`
    // reached there (its q after two steps is asked as the third call's q).
    let Fixture { m, geom, law } = fixture();
    let p = Problem::supine(&m, &geom, &law);
    let s = Settings::default();
    let q0 = Coordinates::new(1e-3, -1e-3, 0.02, -0.03, 0.05);
    let eq = p.solve(&q0, &s).unwrap();
    assert!(eq.iterations >= 3, "{} iterations", eq.iterations);
    let mut asked = Vec::new();
    let same = p
        .solve_until(&q0, &s, |n, q, e| {
            asked.push((n, *q, e.gradient));
            false
        })
        .unwrap();
    assert_eq!(same, eq);
    assert_eq!(asked.len(), eq.iterations);
    assert!(asked.iter().enumerate().all(|(i, a)| a.0 == i));
    assert_eq!(asked[0].1, q0);
    let r = p.solve_until(&q0, &s, |n, _, _| n == 2);
    match r {
        Err(EquilibriumError::NoConvergence {
            iterations,
            residual,
        }) => {
            assert_eq!(iterations, 2);
            assert_eq!(residual, asked[2].2.amax());
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn equilibrium_with_an_applied_moment_is_balanced() {
    // Table 7-4's moments, one at a time and in both senses: lateral bending 0.64 N m
    // (about z), axial rotation 0.43 N m (about y); extension/flexion (about x) at 0.4 N m
    // instead of Table 7-4's 1.30 N m: with the stand-in law (7.75 kN/m, 15/21.4 N
    // preload, perturbed inputs) a back actuator loses contact from about 0.6 N m on and
    // the head is then no longer held.
    let Fixture { m, geom, law } = fixture();
    for mo in [
        Vector3::new(0.4, 0.0, 0.0),
        Vector3::new(-0.4, 0.0, 0.0),
        Vector3::new(0.0, 0.0, 0.64),
        Vector3::new(0.0, 0.0, -0.64),
        Vector3::new(0.0, 0.43, 0.0),
        Vector3::new(0.0, -0.43, 0.0),
    ] {
        let p = problem(&m, &geom, &law, with_moment(&m, mo));
        let eq = match p.solve(&Coordinates::zeros(), &Settings::default()) {
            Ok(eq) => eq,
            Err(e) => panic!("moment {mo:?}: {e}"),
        };
        eprintln!("moment {:?}: q_eq {:?}", mo.as_slice(), eq.q.as_slice());
        assert!(eq.residual.amax() < 1e-9);
        let b = p.load_balance(&eq.q);
        assert!(
            b.joint_residual.amax() < 1e-9,
            "{mo:?}: {:?}",
            b.joint_residual
        );
        // The residual Jacobian matches central differences of the residual.
        let h = 1e-7;
        for i in 0..5 {
            let d = central(&eq.q, i, h, |q| p.evaluate(q).gradient);
            assert!((eq.hessian.column(i) - d).amax() < 1e-6 * (1.0 + d.amax()));
        }
    }
}

#[test]
fn potential_gradient_matches_differences_of_the_potential() {
    // Expected: central differences (h = 1e-6) of Pi_c; grad Pi from evaluate (no moment).
    let Fixture { m, geom, law } = fixture();
    let p = problem(&m, &geom, &law, tilted(Vector3::zeros()));
    let worst = worst_over_random_q(11, |q| {
        let g = p.evaluate(q).gradient;
        let h = 1e-6;
        (0..5)
            .map(|i| {
                let d = central(q, i, h, |q| p.potential(q));
                (g[i] - d).abs() / (1.0 + d.abs())
            })
            .fold(0.0, f64::max)
    });
    assert!(worst < 1e-6, "{worst:e}");
}

#[test]
fn minimise_finds_the_stationary_point_of_solve_and_it_is_a_minimum() {
    // Expected: the Levenberg-Marquardt solution of the same problem (an independent
    // method), here a minimum (positive definite Hessian), with and without a moment.
    let Fixture { m, geom, law } = fixture();
    for mo in [Vector3::zeros(), Vector3::new(0.3, 0.2, -0.4)] {
        let p = problem(&m, &geom, &law, with_moment(&m, mo));
        let s = Settings {
            tolerance: 1e-12,
            ..Settings::default()
        };
        let a = p.solve(&Coordinates::zeros(), &s).unwrap();
        let b = p.minimise(&Coordinates::zeros(), &s).unwrap();
        eprintln!(
            "moment {:?}: minimise {} iterations, LM {}; |q - q_LM| = {:e}",
            mo.as_slice(),
            b.iterations,
            a.iterations,
            (a.q - b.q).amax()
        );
        assert!((a.q - b.q).amax() < 1e-10);
        assert!(b.residual.amax() < 1e-12);
        assert!(b.stability_margin() > 0.0);
        // Statics (no Jacobian) agree.
        assert!(p.load_balance(&b.q).joint_residual.amax() < 1e-9);
    }
}

#[test]
fn minimise_leaves_a_saddle_for_the_minimum() {
    // Levenberg-Marquardt on grad Pi finds stationary points, saddles included: with the
    // test law it ends on a saddle from the seventh random start of seed 5 (scaled 0.1;
    // margin -17.3 when this test was written; the point contact's transverse -F/|d|,
    // Eq. 6-32). Started exactly there, minimise must leave along the negative curvature
    // and reach the minimum. Expected: the equilibrium that solve finds from q = 0 (a
    // minimum, see the first test), an independent method and start.
    use rand::SeedableRng;
    let Fixture { m, geom, law } = fixture();
    let p = Problem::supine(&m, &geom, &law);
    let s = Settings::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let q0 = (0..7)
        .map(|_| crate::neck::tests::random_q(&mut rng) * 0.1)
        .last()
        .unwrap();
    let saddle = p.solve(&q0, &s).unwrap();
    assert!(
        saddle.stability_margin() < 0.0,
        "no saddle from this start any more ({}); pick another",
        saddle.stability_margin()
    );
    let minimum = p.solve(&Coordinates::zeros(), &s).unwrap();
    assert!(minimum.stability_margin() > 0.0);
    let b = p.minimise(&saddle.q, &s).unwrap();
    eprintln!(
        "saddle margin {}, minimise: margin {}, {} iterations, potential {} -> {}; |q - q_min| {:e}",
        saddle.stability_margin(),
        b.stability_margin(),
        b.iterations,
        p.potential(&saddle.q),
        p.potential(&b.q),
        (b.q - minimum.q).amax()
    );
    assert!(b.stability_margin() > 0.0);
    assert!(b.residual.amax() < 1e-9);
    assert!(p.potential(&b.q) < p.potential(&saddle.q));
    assert!((b.q - minimum.q).amax() < 1e-9);
}

#[test]
fn minimise_reports_a_head_held_against_a_back_plate() {
    // Deflated membranes (u = 0.3: delta = 15 mm, less than the 25 mm standoff of the base
    // plates) touch nothing, so gravity (posterior, -z) takes the head back until a contact
    // reaches a base plate of the back pair (A4 or A5): the potential falls all the way.
    let m = HeadNeck::thesis();
    let geom = nominal_geometry();
    let weak = LinearSpring::uniform(0.3);
    let p = Problem::supine(&m, &geom, &weak);
    let r = p.minimise(&Coordinates::zeros(), &Settings::default());
    eprintln!("{r:?}");
    assert!(
        matches!(
            r,
            Err(EquilibriumError::AgainstBasePlate { actuator, .. }) if actuator == "a4" || actuator == "a5"
        ),
        "{r:?}"
    );
}

/// The test law with a base plate of `K_p = 1e6 N/m` (the value of
/// `membrane::BASE_PLATE_STIFFNESS`, repeated: no dependency here).
struct OnPlate(LinearSpring);

const PLATE: f64 = 1e6;

impl ActuatorLaw for OnPlate {
    fn force(&self, a: Actuator, x: f64) -> f64 {
        self.0.force(a, x)
    }
    fn stiffness(&self, a: Actuator, x: f64) -> f64 {
        self.0.stiffness(a, x)
    }
    fn free_deflection(&self, a: Actuator) -> f64 {
        self.0.free_deflection(a)
    }
    fn sphere_curvature(&self, a: Actuator) -> f64 {
        self.0.sphere_curvature(a)
    }
    fn input_sensitivity(&self, a: Actuator, x: f64) -> crate::actuator::InputSensitivity {
        self.0.input_sensitivity(a, x)
    }
    fn base_plate_stiffness(&self, _a: Actuator) -> Option<f64> {
        Some(PLATE)
    }
}

impl ActuatorEnergy for OnPlate {
    fn energy(&self, a: Actuator, x: f64) -> f64 {
        self.0.energy(a, x)
    }
}

#[test]
fn gradient_alone_is_the_evaluation_s_gradient_bit_for_bit() {
    // Expected: Problem::gradient repeats evaluate's operations for grad Pi, so the same
    // bits, at random configurations, with and without an applied moment, and with a law
    // that has a base plate, the back plates put where some contacts lie behind them
    // (the plate's terms).
    use rand::SeedableRng;
    let m = HeadNeck::thesis();
    let geom = nominal_geometry();
    let mut behind = nominal_geometry();
    for g in &mut behind[6..] {
        g.base = g.contact - 0.0005 * g.axis;
    }
    let spring = law();
    let plate = OnPlate(spring);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
    let (mut checked, mut plates) = (0, 0);
    for moment in [Vector3::zeros(), Vector3::new(0.3, -0.2, 0.5)] {
        let loads = tilted(moment);
        for _ in 0..20 {
            let q = crate::neck::tests::random_q(&mut rng) * 0.2;
            let a = problem(&m, &geom, &spring, loads);
            let b = problem(&m, &behind, &plate, loads);
            assert_eq!(a.gradient(&q), a.evaluate(&q).gradient, "{q:?}");
            let e = b.evaluate(&q);
            assert_eq!(b.gradient(&q), e.gradient, "{q:?}");
            plates += e.actuators.iter().filter(|s| s.plate_force != 0.0).count();
            checked += 2;
        }
    }
    eprintln!("{checked} gradients, {plates} plate contacts");
    assert!(plates > 0);
}

#[test]
fn a_law_with_the_base_plate_holds_the_head_on_the_plate() {
    // The back plates moved up to 3 mm behind their contacts and the back membranes at
    // u = 0.04 (delta = 2 mm: flat at 15.5 N, less than the 21.4 N each must carry), the
    // side actuators at their preloads (they keep the head centred), with a law that has a
    // base plate: gravity takes the head 3 mm back onto the back plates, which hold it.
    // Expected: a minimum balanced by statics (joint residual < 1e-9, independent of the
    // Jacobians; the plate forces included), the actuators and plates carrying gravity less
    // the neck's AP spring (Section 6-3-3's F_g = 4.36 * 9.81 N), the back contacts pressed
    // into their plates by only F_plate / K_p (< 0.05 mm), the back membranes flat against
    // them at F(delta) = 7750 N/m * 2 mm.
    let m = HeadNeck::thesis();
    let mut geom = nominal_geometry();
    for g in &mut geom[6..] {
        g.base = g.contact - 0.003 * g.axis;
    }
    let mut spring = law();
    spring.input[6] = 0.04;
    spring.input[7] = 0.04;
    let law = OnPlate(spring);
    let p = Problem::supine(&m, &geom, &law);
    let eq = p
        .minimise(
            &Coordinates::zeros(),
            &Settings {
                max_iterations: 2000,
                ..Settings::default()
            },
        )
        .unwrap_or_else(|e| panic!("{e}"));
    let b = p.load_balance(&eq.q);
    let strokes: Vec<f64> = eq.actuators.iter().map(|a| a.stroke).collect();
    eprintln!(
        "on the plate: q {:?}, strokes {strokes:?}, forces {:?}, margin {}, balance {:e}",
        eq.q.as_slice(),
        eq.forces().as_slice(),
        eq.stability_margin(),
        b.joint_residual.amax()
    );
    assert!(eq.stability_margin() > 0.0);
    assert!(b.joint_residual.amax() < 1e-9, "{:?}", b.joint_residual);
    let fg = 4.36 * 9.81;
    let f_act: Vector3<f64> = eq
        .actuators
        .iter()
        .zip(&geom)
        .map(|(a, g)| a.force * a.direction + a.plate_force * g.axis)
        .sum();
    assert!((f_act.z - fg - m.stiffness[1] * eq.q[1]).abs() < 1e-9);
    let mut on_plate = 0;
    for (a, g) in eq.actuators.iter().zip(&geom) {
        if a.stroke < 0.0 {
            on_plate += 1;
            assert!(a.stroke > -5e-5, "{a:?}");
            assert!((a.plate_force + PLATE * a.stroke).abs() < 1e-9);
            assert_eq!(g.axis, Vector3::z(), "only the back plates hold the head");
        } else {
            assert_eq!(a.plate_force, 0.0);
        }
    }
    assert!(on_plate == 2);
    for a in &eq.actuators[6..] {
        assert!((a.force - 7750.0 * 0.002).abs() < 1e-9, "{a:?}");
    }
}

#[test]
fn minimise_reports_a_head_tipped_onto_a_plate_by_a_moment() {
    // Table 7-4's extension moment (1.30 N m about x, both senses) with the stand-in law:
    // a back actuator loses contact from about 0.6 N m on (see the moment test above) and
    // the head then rotates until a contact reaches a base plate. Expected: minimise stops
    // there and names the plate, or, if the remaining actuators do hold the head, a
    // minimum balanced by statics.
    let Fixture { m, geom, law } = fixture();
    for mo in [Vector3::new(1.3, 0.0, 0.0), Vector3::new(-1.3, 0.0, 0.0)] {
        let p = problem(&m, &geom, &law, with_moment(&m, mo));
        match p.minimise(&Coordinates::zeros(), &Settings::default()) {
            Err(EquilibriumError::AgainstBasePlate {
                actuator,
                iterations,
                ..
            }) => eprintln!("moment {mo:?}: against {actuator} after {iterations}"),
            Ok(eq) => {
                eprintln!("moment {mo:?}: held, margin {}", eq.stability_margin());
                assert!(eq.stability_margin() > 0.0);
                assert!(p.load_balance(&eq.q).joint_residual.amax() < 1e-9);
            }
            Err(e) => panic!("moment {mo:?}: {e}"),
        }
    }
}

#[test]
fn potential_hessian_matches_differences_of_the_gradient() {
    // Expected: central differences (h = 1e-7) of the analytic gradient, random q.
    let Fixture { m, geom, law } = fixture();
    let p = problem(&m, &geom, &law, tilted(Vector3::zeros()));
    let worst = worst_over_random_q(9, |q| {
        let e = p.evaluate(q);
        let h = 1e-7;
        (0..5)
            .map(|i| {
                let d = central(q, i, h, |q| p.evaluate(q).gradient);
                (e.hessian.column(i) - d).amax() / (1.0 + d.amax())
            })
            .fold(0.0, f64::max)
    });
    assert!(worst < 1e-6, "{worst:e}");
}

#[test]
fn input_sensitivity_matches_resolving_at_perturbed_inputs() {
    // Expected: central differences of q_eq(u) by re-solving (h = 1e-4 in u).
    let m = HeadNeck::thesis();
    let geom = nominal_geometry();
    let law0 = law();
    let settings = Settings {
        tolerance: 1e-12,
        ..Settings::default()
    };
    let solve = |l: &LinearSpring| {
        problem(&m, &geom, l, Loads::supine(&m))
            .solve(&Coordinates::zeros(), &settings)
            .unwrap_or_else(|e| panic!("{e}"))
    };
    let eq = solve(&law0);
    let p = Problem::supine(&m, &geom, &law0);
    let dq = p.input_sensitivity(&eq).unwrap();
    let n = p.force_sensitivity(&eq, &dq);
    let h = 1e-4;
    let mut worst: f64 = 0.0;
    let mut worst_n: f64 = 0.0;
    for j in 0..COUNT {
        let mut lp = law0;
        let mut lm = law0;
        lp.input[j] += h;
        lm.input[j] -= h;
        let (ep, em) = (solve(&lp), solve(&lm));
        let fd = (ep.q - em.q) / (2.0 * h);
        worst = worst.max((dq.column(j) - fd).amax());
        let fdn = (ep.forces() - em.forces()) / (2.0 * h);
        worst_n = worst_n.max((n.column(j) - fdn).amax());
    }
    // Relative to the largest entry (the re-solves are converged to 1e-12).
    let (worst, worst_n) = (worst / dq.amax(), worst_n / n.amax());
    eprintln!("relative deviation: dq/du {worst:e}, N {worst_n:e}");
    assert!(worst < 1e-5, "{worst:e}");
    assert!(worst_n < 1e-5, "{worst_n:e}");
    // Eq. (7-18): rank(d q_eq / d u) = 5 (also with this stand-in law).
    let sv = dq.svd(false, false).singular_values;
    assert_eq!(
        sv.iter().filter(|s| **s > 1e-9 * sv.max()).count(),
        5,
        "{sv:?}"
    );
}

#[test]
fn small_moment_response_is_the_linearised_one() {
    // Expected (independent, first order): dq = H^-1 J_omega^T M for a small moment, and
    // the skull's pose change J_pose dq. M = 0.01 N m about each axis: the second-order
    // remainder is below 2 % of the response.
    let Fixture { m, geom, law } = fixture();
    let p = Problem::supine(&m, &geom, &law);
    let eq0 = p
        .solve(&Coordinates::zeros(), &Settings::default())
        .unwrap();
    let s = m.forward(&eq0.q);
    let j = m.roi_jacobian(&s, crate::neck::Roi::Skull).unwrap();
    let jp = m.roi_pose_jacobian(&s, crate::neck::Roi::Skull).unwrap();
    for k in 0..3 {
        let mut mo = Vector3::zeros();
        mo[k] = 0.01;
        let (eq, dy) = p
            .fixation_response(&eq0, &mo, &Settings::default())
            .unwrap();
        let dq_lin = eq0
            .hessian
            .lu()
            .solve(&(j.fixed_rows::<3>(0).transpose() * mo))
            .unwrap();
        let dy_lin = jp * dq_lin;
        assert!(
            (eq.q - eq0.q - dq_lin).amax() < 0.02 * dq_lin.amax(),
            "axis {k}"
        );
        assert!((dy - dy_lin).amax() < 0.02 * dy_lin.amax(), "axis {k}");
    }
}

#[test]
fn clamping_modes_span_three_dimensions_on_the_side_actuators() {
    // Section 7-3-1: three input directions do not move the head (the two sets of three
    // opposing side actuators): rank(d q_eq / d u) = 5 leaves a 3-dimensional null space.
    // With this layout it lies (almost) entirely on the side actuators.
    let Fixture { m, geom, law } = fixture();
    let p = Problem::supine(&m, &geom, &law);
    let eq = p
        .solve(&Coordinates::zeros(), &Settings::default())
        .unwrap();
    assert!(eq.stability_margin() > 0.0);
    let dq = p.input_sensitivity(&eq).unwrap();
    let svd = dq.transpose().svd(true, false);
    let u = svd.u.unwrap(); // 8 x 5: the row space of dq/du
    let projector = SMatrix::<f64, COUNT, COUNT>::identity() - u * u.transpose();
    // Null-space projector: rank 3; its back-actuator block is small.
    let ev = projector.symmetric_eigenvalues();
    assert_eq!(ev.iter().filter(|e| **e > 0.5).count(), 3, "{ev:?}");
    let back = projector.fixed_view::<2, 2>(6, 6).amax();
    eprintln!("null-space projector, back block {back:e}");
    assert!(back < 1e-2, "{back}");
}

#[test]
fn bad_inputs_are_refused_with_the_reason() {
    let Fixture { m, geom, law } = fixture();
    let p = Problem::supine(&m, &geom, &law);
    let mut q = Coordinates::zeros();
    q[2] = f64::NAN;
    assert!(matches!(
        p.solve(&q, &Settings::default()),
        Err(EquilibriumError::NotFinite { .. })
    ));
    // Deflated membranes (u = 0.3: delta = 15 mm < 25 mm standoff) cannot hold the head:
    // gravity pushes it back until it passes the back base plates.
    let weak = LinearSpring::uniform(0.3);
    let p = Problem::supine(&m, &geom, &weak);
    let r = p.solve(&Coordinates::zeros(), &Settings::default());
    assert!(
        matches!(
            r,
            Err(EquilibriumError::InfeasibleContact { .. })
                | Err(EquilibriumError::NoConvergence { .. })
        ),
        "{r:?}"
    );
}
