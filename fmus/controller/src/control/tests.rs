//! The controllers against their closed forms and Clarabel, the KKT conditions of every
//! solution, the fallbacks and the outcomes.

use super::*;
use crate::linear::{force_sensitivity, Linearisation};
use crate::model::NominalModel;
use crate::params::Settings;
use crate::safety::Limits;
use crate::synthetic::LinearModel;
use crate::testutil::*;
use crate::{input, Pose, State};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Tolerance of the comparisons: the solver runs with gap and feasibility tolerances
/// `TOL = 1e-10`; 1e-6 relative leaves a wide margin for the flat null-space directions.
const QP_TOL: f64 = 1e-6;

struct Case {
    model: LinearModel,
    x: State,
    u: Input,
    problem: TrackingProblem,
}

/// A misaligned configuration: body offset of Eq. (7-39) scaled by `scale`, pistons off
/// their reference by `0.01 N(0,1)`; the model is affine, so `M`, `N` are exact.
fn case(seed: u64, scale: f64, limits: &Limits, f_min: f64, f_max: f64) -> Case {
    let model = LinearModel::two_roi(11);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pistons = model.u_ref + Pistons::from_fn(|_, _| 0.01 * n(&mut rng));
    let u = input(&Pose::zeros(), &pistons);
    let x = true_state(&model, &u, &body_offset(&mut rng, scale));
    let lin = Linearisation::at(&model, &x, &u).unwrap();
    let eq = model
        .equilibrium(&crate::couch_command_of(&u), &crate::body_of(&x), &pistons)
        .unwrap();
    let f = model.forces(&eq.q, &pistons).unwrap();
    let settings = Settings::thesis(2);
    let (lo, hi) = limits.step_box(&u);
    let problem = TrackingProblem {
        gain: lin.steady_state_gain_structured(),
        weights: settings.tracking_weights(),
        error: model.reference() - model.output(&x, &u),
        force: f.force,
        sensitivity: force_sensitivity(&eq, &f),
        lo,
        hi,
        f_min,
        f_max,
        lambda: settings.lambda,
        sigma: settings.sigma,
    };
    Case {
        model,
        x,
        u,
        problem,
    }
}

fn wide() -> Limits {
    Limits {
        max_couch_step: nalgebra::Vector6::repeat(0.1),
        max_piston_step: 0.45,
        force_tolerance: 1e-6,
    }
}

/// Output after applying `du` to the true (noise-free) system, Eq. (7-4).
fn output_after(c: &Case, du: &Input) -> DVector<f64> {
    let u1 = c.u + du;
    let x1 = true_state(&c.model, &u1, &crate::body_of(&c.x));
    c.model.output(&x1, &u1)
}

/// The test problems of both QPs for seeds `0..n`: small and large (saturating)
/// offsets, F_min > F_max every fifth seed (the default limits).
fn problem_set(n: u64) -> Vec<[QpSolution; 2]> {
    (0..n)
        .map(|seed| {
            let scale = [0.5, 1.0, 3.0, 6.0][seed as usize % 4];
            let (f_min, f_max) = if seed % 5 == 0 {
                (30.0, 25.0)
            } else {
                (15.0, 40.0)
            };
            let c = case(100 + seed, scale, &Limits::default(), f_min, f_max);
            [
                force_correction(&c.problem),
                bounded_least_squares(&c.problem, 1e-3, 1e-9),
            ]
        })
        .collect()
}

#[test]
fn dense_interior_point_agrees_with_clarabel() {
    // Expected: the same QP solved by Clarabel (an independent solver) gives the same
    // step, for both QPs, small and large (saturating) offsets, and F_min > F_max.
    let mut worst: f64 = 0.0;
    for problems in problem_set(20) {
        for dense in problems {
            assert!(dense.outcome.usable(), "{:?}", dense.outcome);
            let reference = clarabel(
                QpSolution {
                    outcome: QpOutcome::NumericalError,
                    delta_u: Input::zeros(),
                    primal: DVector::zeros(dense.p.nrows()),
                    dual: DVector::zeros(dense.a.nrows()),
                    slack: DVector::zeros(dense.a.nrows()),
                    iterations: 0,
                    ..dense.clone()
                },
                0,
            );
            assert!(reference.outcome.usable());
            let d = (dense.delta_u - reference.delta_u).amax() / reference.delta_u.amax().max(1e-6);
            worst = worst.max(d);
        }
    }
    eprintln!("dense IPM vs Clarabel: worst relative step difference {worst:e}");
    assert!(worst < QP_TOL, "{worst:e}");
}

#[test]
fn one_unconstrained_correction_removes_the_misalignment() {
    // Expected: zero residual (the error is in range M and the model is exact), to 1e-6 of
    // the initial misalignment.
    let c = case(1, 1.0, &wide(), 15.0, 40.0);
    let e0 = c.problem.error.amax();
    let du = minimum_norm_correction(&c.problem.gain, &c.problem.weights, &c.problem.error, 1e-9);
    let e1 = (c.model.reference() - output_after(&c, &du)).amax();
    eprintln!("misalignment {e0:.3e} -> {e1:.3e} after one unconstrained correction");
    assert!(e0 > 1e-4);
    assert!(e1 <= 1e-6 * e0, "{e1}");
    // Minimum norm: no component along the null space of L^-1 M (the pair directions).
    for pair in 0..3 {
        let v = du[6 + 2 * pair] + du[7 + 2 * pair];
        assert!(v.abs() < 1e-10 * du.amax(), "pair {pair}: {v}");
    }
}

#[test]
fn bounded_least_squares_equals_the_minimum_norm_step_when_no_bound_is_active() {
    // Expected: Eq. (7-26), within the QP tolerance.
    let c = case(2, 1.0, &wide(), 15.0, 40.0);
    let mn = minimum_norm_correction(&c.problem.gain, &c.problem.weights, &c.problem.error, 1e-9);
    let qp = bounded_least_squares(&c.problem, 1e-3, 1e-9);
    assert_eq!(qp.outcome, QpOutcome::Solved);
    assert!(!qp.limit_active(1e-7));
    let d = (qp.delta_u - mn).amax() / mn.amax();
    eprintln!(
        "bounded LS vs Eq. (7-26): relative difference {d:.2e}, {} iterations",
        qp.iterations
    );
    assert!(d < QP_TOL, "{d}");
    let e1 = (c.model.reference() - output_after(&c, &qp.delta_u)).amax();
    assert!(e1 <= 1e-6 * c.problem.error.amax(), "{e1}");
}

#[test]
fn force_correction_equals_the_closed_form_when_no_hard_constraint_is_active() {
    // Expected: with no hard limit active, the optimum of Table 7-1 solves the linear system
    // H du = -c of Eq. (7-29) extended by the penalty terms of the side actuators that end
    // below F_min (the active set of the max() term), solved here by Cholesky; and the
    // active set is consistent (below F_min <=> penalised).
    for seed in [3u64, 13, 23] {
        // F_min = 19 N near the forces (~20 N) keeps the force regularisation's squeeze of
        // the pairs inside the step limits.
        let c = case(seed, 1.0, &wide(), 19.0, 40.0);
        let pb = &c.problem;
        let qp = force_correction(pb);
        assert_eq!(qp.outcome, QpOutcome::Solved);
        assert!(!qp.limit_active(1e-7), "no hard limit active");
        let after = pb.force + pb.sensitivity * qp.delta_u;
        let sn_n = pb.sensitivity.fixed_rows::<6>(0).into_owned();
        let w = DMatrix::from_diagonal(&pb.weights);
        let mut h = pb.gain.transpose() * &w * &pb.gain * 2.0;
        let mut cvec = -(pb.gain.transpose() * &w * &pb.error) * 2.0;
        let mut penalised = 0;
        for k in 0..6 {
            let nk = DVector::from_iterator(14, sn_n.row(k).iter().copied());
            let mut weight = pb.lambda;
            if after[k] < pb.f_min {
                weight += pb.sigma;
                penalised += 1;
            }
            let g = 2.0 * weight / pb.f_min.powi(2);
            h += &nk * nk.transpose() * g;
            cvec -= &nk * (g * (pb.f_min - pb.force[k]));
        }
        let closed = h
            .cholesky()
            .expect("H positive definite (Section 7-3-2)")
            .solve(&(-cvec));
        let closed_after = pb.force + pb.sensitivity * Input::from_iterator(closed.iter().copied());
        for k in 0..6 {
            assert_eq!(
                closed_after[k] < pb.f_min,
                after[k] < pb.f_min,
                "active set, seed {seed}"
            );
        }
        let d =
            (DVector::from_column_slice(qp.delta_u.as_slice()) - &closed).amax() / closed.amax();
        eprintln!("seed {seed}: QP vs closed form relative difference {d:.2e}, {penalised} side actuators penalised");
        // Near the kink of the max() term the interior-point solution is accurate to
        // O(sqrt(TOL / sigma)) only (see the slack test), hence 1e-5 here.
        assert!(d < 1e-5, "{d}");
        // The correction nearly removes the misalignment (lambda, sigma trade a little of it).
        let e1 = (c.model.reference() - output_after(&c, &qp.delta_u)).amax();
        eprintln!(
            "misalignment {:.3e} -> {e1:.3e} with force correction",
            pb.error.amax()
        );
        assert!(e1 < 0.05 * pb.error.amax());
    }
}

fn check_kkt(qp: &QpSolution) {
    let k = qp.kkt_residuals();
    assert!(k.stationarity < QP_TOL, "{k:?}");
    assert!(k.primal < QP_TOL, "{k:?}");
    assert!(k.dual < QP_TOL, "{k:?}");
    assert!(k.complementarity < QP_TOL, "{k:?}");
}

#[test]
fn every_solution_satisfies_the_kkt_conditions() {
    // Expected: KKT residuals within the solver tolerance, with and without active limits.
    let mut worst = [0.0f64; 4];
    let mut active = 0;
    for seed in 0..40u64 {
        let tight = seed % 2 == 1;
        let limits = if tight {
            Limits {
                max_couch_step: nalgebra::Vector6::repeat(2e-3),
                max_piston_step: 0.01,
                force_tolerance: 1e-6,
            }
        } else {
            wide()
        };
        let f_min = if seed % 3 == 0 { 25.0 } else { 15.0 };
        let mut c = case(100 + seed, 2.0, &limits, f_min, 40.0);
        if seed % 4 == 3 {
            // F_max just above the current clamping forces: the force limit becomes active.
            c.problem.f_max = c.problem.force.fixed_rows::<SIDE_ACTUATORS>(0).max() + 0.5;
        }
        for qp in [
            force_correction(&c.problem),
            bounded_least_squares(&c.problem, 1e-3, 1e-9),
        ] {
            assert_eq!(qp.outcome, QpOutcome::Solved, "seed {seed}");
            check_kkt(&qp);
            let k = qp.kkt_residuals();
            for (w, v) in
                worst
                    .iter_mut()
                    .zip([k.stationarity, k.primal, k.dual, k.complementarity])
            {
                *w = w.max(v);
            }
            active += qp.limit_active(1e-7) as usize;
        }
    }
    eprintln!(
        "worst KKT residuals (stat, prim, dual, compl) = {worst:?}; {active}/80 with active limits"
    );
    assert!(
        active > 10,
        "the tight cases must exercise active constraints"
    );
}

#[test]
fn penalty_slacks_equal_the_max_term_exactly() {
    // Expected: s = max(0, 1 - S_N (F + N du) / F_min) at the optimum (docs/controller-qp.md).
    let mut positive = 0;
    // Piston steps of 0.02 cannot raise the forces (~20 N) to F_min = 25 N: penalties active.
    let limits = Limits {
        max_piston_step: 0.02,
        ..wide()
    };
    for seed in 0..10u64 {
        let c = case(200 + seed, 1.0, &limits, 25.0, 40.0);
        let qp = force_correction(&c.problem);
        assert_eq!(qp.outcome, QpOutcome::Solved);
        let after = c.problem.force + c.problem.sensitivity * qp.delta_u;
        for k in 0..6 {
            let expected = (1.0 - after[k] / c.problem.f_min).max(0.0);
            let s = qp.primal[14 + k];
            positive += (expected > 1e-3) as usize;
            // Slack units are fractions of F_min. An interior-point solution approaches the
            // bound s >= 0 only to O(sqrt(TOL / sigma)) ~ 1e-6 (s z ~ TOL with z = 2 sigma s),
            // so the tolerance is 1e-5 (0.25 mN).
            assert!(
                (s - expected).abs() < 1e-5,
                "seed {seed} k {k}: {s} vs {expected}"
            );
        }
    }
    assert!(positive > 0, "some penalties must be active");
}

#[test]
fn f_min_above_f_max_keeps_the_maximum_force() {
    // Fig. 7-8 case 3, F_min = 25 N > F_max = 20 N: the soft minimum yields to the hard
    // maximum; the solve succeeds and the clamping force (S_N F, the side actuators)
    // reaches F_max. The back pair (22 N each in the synthetic model, as F_g / 2 = 21.4 N
    // in the thesis) is above F_max and not bounded by it (docs/controller-qp.md).
    for seed in [4u64, 14, 24] {
        let c = case(seed, 1.0, &wide(), 25.0, 20.0);
        let back = c.problem.force.fixed_rows::<2>(SIDE_ACTUATORS).min();
        assert!(back > 20.0, "the back pair carries more than F_max: {back}");
        for qp in [
            force_correction(&c.problem),
            bounded_least_squares(&c.problem, 1e-3, 1e-9),
        ] {
            assert_eq!(qp.outcome, QpOutcome::Solved, "seed {seed}");
            check_kkt(&qp);
            let after = c.problem.force + c.problem.sensitivity * qp.delta_u;
            eprintln!(
                "seed {seed}: forces after the F_min > F_max step: {:.3?}",
                after.as_slice()
            );
            let clamping = after.fixed_rows::<SIDE_ACTUATORS>(0);
            assert!(clamping.max() <= 20.0 + 1e-6, "{}", clamping.max());
            if qp.p.nrows() > INPUT_DIM {
                // With force correction the penalty pushes towards F_min = 25 N, so the
                // clamping force ends at F_max.
                assert!(clamping.max() > 20.0 - 1e-4, "reaches F_max");
            }
        }
    }
}

/// Current forces above F_max and pistons that may move only 1e-4: no feasible step.
fn infeasible_case() -> Case {
    let limits = Limits {
        max_couch_step: nalgebra::Vector6::repeat(1e-3),
        max_piston_step: 1e-4,
        force_tolerance: 1e-6,
    };
    case(5, 1.0, &limits, 15.0, 10.0)
}

#[test]
fn an_infeasible_force_limit_is_reported_as_an_outcome() {
    let c = infeasible_case();
    let qp = force_correction(&c.problem);
    assert_eq!(qp.outcome, QpOutcome::PrimalInfeasible);
    assert!(!qp.outcome.usable());
    assert_eq!(qp.delta_u, Input::zeros());
}

/// `sol`'s problem solved by Clarabel alone, with rows `-s_N,k <= 0` appended when it has
/// penalty slacks: the formulation with the bounds `s_N >= 0` (docs/controller-qp.md), an
/// independent reference for both the solver and the rows it leaves out.
fn clarabel_with_slack_bounds(sol: &QpSolution) -> QpSolution {
    let (n, m) = (sol.p.nrows(), sol.a.nrows());
    let ns = n.saturating_sub(INPUT_DIM);
    let mut a = sol.a.clone().resize_vertically(m + ns, 0.0);
    for k in 0..ns {
        a[(m + k, INPUT_DIM + k)] = -1.0;
    }
    clarabel(
        QpSolution {
            outcome: QpOutcome::NumericalError,
            delta_u: Input::zeros(),
            primal: DVector::zeros(n),
            dual: DVector::zeros(m + ns),
            slack: DVector::zeros(m + ns),
            iterations: 0,
            a,
            b: sol.b.clone().resize_vertically(m + ns, 0.0),
            ..sol.clone()
        },
        0,
    )
}

fn objective(sol: &QpSolution, v: &DVector<f64>) -> f64 {
    0.5 * v.dot(&(&sol.p * v)) + sol.q.dot(v)
}

/// The case a CI run's proptest found (shrunk): sigma = 0, where Clarabel on the
/// formulation with the `s_N >= 0` rows stops without a certificate. The structured
/// interior point's step must still satisfy its problem's KKT conditions.
#[test]
fn a_case_where_the_reference_gives_up_still_has_a_kkt_step() {
    let limits = Limits {
        max_couch_step: nalgebra::Vector6::repeat(0.007933446245821171),
        max_piston_step: 0.3572247137290158,
        force_tolerance: 1e-6,
    };
    let mut c = case(170887, 0.2, &limits, 10.0, 20.581884599163843);
    c.problem.lambda = 0.01;
    c.problem.sigma = 0.0;
    for fast in [
        force_correction(&c.problem),
        bounded_least_squares(&c.problem, 1e-3, 1e-9),
    ] {
        let reference = clarabel_with_slack_bounds(&fast);
        println!("fast {:?}, reference {:?}", fast.outcome, reference.outcome);
        assert!(fast.outcome.usable(), "{:?}", fast.outcome);
        check_kkt(&fast);
    }
}

/// The checks of the proptest below for one problem.
#[allow(clippy::too_many_arguments)]
fn agrees_with_clarabel(
    seed: u64,
    scale: f64,
    piston_step: f64,
    couch_step: f64,
    f_min: f64,
    f_max: f64,
    lambda: f64,
    sigma_choice: usize,
) -> Result<(), proptest::test_runner::TestCaseError> {
    let limits = Limits {
        max_couch_step: nalgebra::Vector6::repeat(couch_step),
        max_piston_step: piston_step,
        force_tolerance: 1e-6,
    };
    let mut c = case(seed, scale, &limits, f_min, f_max);
    c.problem.lambda = lambda;
    c.problem.sigma = [0.0, 1.0, 100.0, 1000.0][sigma_choice];
    for fast in [
        force_correction(&c.problem),
        bounded_least_squares(&c.problem, 1e-3, 1e-9),
    ] {
        let reference = clarabel_with_slack_bounds(&fast);
        if matches!(
            reference.outcome,
            QpOutcome::PrimalInfeasible | QpOutcome::DualInfeasible
        ) {
            proptest::prop_assert!(
                !fast.outcome.usable(),
                "{:?} vs {:?}",
                fast.outcome,
                reference.outcome
            );
            proptest::prop_assert_eq!(fast.delta_u, Input::zeros());
            continue;
        }
        if !reference.outcome.usable() {
            // The reference gave up without a certificate (lack of progress, e.g. with
            // sigma = 0, where the slacks have no cost; seen once in a CI run): there is
            // nothing to compare with, so a step, if any, must carry its own optimality
            // certificate, the KKT conditions of its convex problem.
            if fast.outcome.usable() {
                check_kkt(&fast);
            }
            continue;
        }
        proptest::prop_assert!(fast.outcome.usable(), "{:?}", fast.outcome);
        check_kkt(&fast);
        let n = fast.p.nrows();
        if reference.outcome == QpOutcome::AlmostSolved {
            // Clarabel stopped at its reduced accuracy (defaults reduced_tol_gap_rel =
            // 5e-5, reduced_tol_feas = 1e-4), not at TOL: its point may lie off the
            // feasible set by that much, and its objective below the optimum (seen in a
            // run: 1.2e-5 of the scale, seed 743665, sigma = 0, with our method's KKT
            // conditions met). Compared at that accuracy only; the step carries its own
            // certificate (the KKT conditions, checked above).
            let v_ref = reference.primal.rows(0, n).into_owned();
            let scale = 1.0 + objective(&fast, &v_ref).abs();
            let f_diff = (objective(&fast, &fast.primal) - objective(&fast, &v_ref)).abs();
            proptest::prop_assert!(
                f_diff <= 1e-4 * scale,
                "objective differs from Clarabel's AlmostSolved by {f_diff:e} ({scale:e})"
            );
            continue;
        }
        // Same minimiser: for a convex QP and a feasible v, f(v) - f(v*) >=
        // 1/2 |v - v*|_P^2, so the objective and the P-norm distance are the measures
        // that do not depend on how flat the objective is along M's null space
        // (curvature lambda only). Tolerances: both solvers stop at gap and
        // feasibility TOL = 1e-10 relative; 1e-8 relative to the objective's scale.
        let v_ref = reference.primal.rows(0, n).into_owned();
        let scale = 1.0 + objective(&fast, &v_ref).abs();
        let f_diff = (objective(&fast, &fast.primal) - objective(&fast, &v_ref)).abs();
        let dv = &fast.primal - &v_ref;
        let p_dist = 0.5 * dv.dot(&(&fast.p * &dv));
        proptest::prop_assert!(
            f_diff <= 1e-8 * scale,
            "objective differs by {f_diff:e} ({scale:e})"
        );
        proptest::prop_assert!(
            p_dist <= 1e-8 * scale,
            "1/2 |dv|_P^2 = {p_dist:e} ({scale:e})"
        );
        // And the step itself, to 1e-3 of its size (1e-9 absolute for zero steps), plus
        // what the P-distance tolerance above allows along the flattest direction of the
        // step: P is block diagonal (inputs, slacks), so 1/2 |dv|_P^2 >= 1/2 mu |du|^2
        // with mu the least eigenvalue of the input block (lambda N^T N where M is flat),
        // i.e. |du| <= sqrt(2e-8 scale / mu). (A CI run's proptest found a step 4.9e-3
        // apart, relative, with lambda = 0.01 and sigma = 0, both objectives equal to
        // the tolerance: a flat direction, not a wrong step.)
        let mu = fast
            .p
            .view((0, 0), (INPUT_DIM, INPUT_DIM))
            .into_owned()
            .symmetric_eigenvalues()
            .min()
            .max(f64::MIN_POSITIVE);
        let flat = (2e-8 * scale / mu).sqrt();
        let d = (fast.delta_u - reference.delta_u).amax();
        proptest::prop_assert!(
            d <= 1e-3 * reference.delta_u.amax() + flat + 1e-9,
            "step differs by {d:e} (|du| = {:e}, flat-direction allowance {flat:e})",
            reference.delta_u.amax()
        );
    }
    Ok(())
}

#[test]
fn the_active_set_method_finds_the_interior_point_optimum() {
    // Expected: on the problems of `dense_interior_point_agrees_with_clarabel` (small and
    // saturating offsets, F_min > F_max, both QPs) the active-set method's KKT point and
    // the interior-point method's solution are the same optimum (strictly convex, P
    // positive definite): equal objectives and P-distance 1/2 |dv|_P^2 (the measures of
    // `agrees_with_clarabel`, which do not depend on how flat the objective is along M's
    // null space) to the interior-point method's tolerance (1e-10; allowed 1e-10
    // relative to the objective's scale), and complementary exactly; and the active-set
    // method answers on all of them.
    let (mut worst, mut answered, mut total): (f64, usize, usize) = (0.0, 0, 0);
    for problems in problem_set(40) {
        for qp in problems {
            total += 1;
            let ipm = dense_interior_point(&qp.p, &qp.q, &qp.a, &qp.b).expect("converges");
            let Some(active) = active_set(&qp.p, &qp.q, &qp.a, &qp.b) else {
                continue;
            };
            answered += 1;
            let scale = 1.0 + objective(&qp, &ipm.0).abs();
            let f_diff = (objective(&qp, &active.0) - objective(&qp, &ipm.0)).abs();
            let dv = &active.0 - &ipm.0;
            let p_dist = 0.5 * dv.dot(&(&qp.p * &dv));
            worst = worst.max(f_diff.max(p_dist) / scale);
            // Complementary exactly: no multiplier off the working set.
            assert!(active
                .1
                .iter()
                .zip(active.2.iter())
                .all(|(z, s)| *z == 0.0 || s.abs() <= 1e-9));
        }
    }
    eprintln!(
        "active set vs interior point: {answered} of {total} answered, objective and \
         P-distance within {worst:e} of the objective's scale"
    );
    assert_eq!(answered, total);
    assert!(worst < 1e-10, "{worst:e}");
}

/// The case a CI run's proptest found (shrunk): lambda = 0.01, sigma = 0; the two steps
/// 4.9e-3 apart (relative) along a flat direction with equal objectives.
#[test]
fn a_flat_direction_case_agrees_within_its_tolerance() {
    agrees_with_clarabel(
        853662,
        3.738107692612665,
        0.08149078804120889,
        0.04110987514867584,
        21.158741779937582,
        38.000287239342235,
        0.01,
        0,
    )
    .unwrap();
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig {
        cases: 256,
        failure_persistence: None,
        ..Default::default()
    })]

    /// Random problems of both QPs (offsets, step limits, F_min, F_max, lambda, sigma,
    /// including sigma = 0 and F_min > F_max; lambda > 0, which with M's null space makes
    /// the minimiser unique, Section 7-3-2): the structured interior-point method gives
    /// the step and the objective of Clarabel (an independent solver) on the formulation
    /// with the `s_N >= 0` rows, and satisfies the KKT conditions of its own problem; when
    /// Clarabel finds the problem infeasible, no step is returned.
    #[test]
    fn structured_interior_point_agrees_with_clarabel_on_random_problems(
        seed in 0u64..1_000_000,
        scale in 0.2f64..6.0,
        piston_step in 0.005f64..0.45,
        couch_step in 5e-4f64..0.1,
        f_min in 10.0f64..30.0,
        f_max in 15.0f64..45.0,
        lambda in 0.01f64..1.0,
        sigma_choice in 0usize..4,
    ) {
        agrees_with_clarabel(seed, scale, piston_step, couch_step, f_min, f_max, lambda, sigma_choice)?;
    }
}

#[test]
fn an_infeasible_problem_falls_back_to_clarabel() {
    // The infeasible case above: the interior-point method does not return a point
    // (it has no infeasibility certificate), Clarabel then reports PrimalInfeasible.
    let c = infeasible_case();
    let qp = force_correction(&c.problem);
    assert!(dense_interior_point(&qp.p, &qp.q, &qp.a, &qp.b).is_none());
    assert_eq!(qp.outcome, QpOutcome::PrimalInfeasible);
    assert!(qp.iterations > 0, "Clarabel ran");
    assert_eq!(qp.delta_u, Input::zeros());
}

#[test]
fn a_non_finite_problem_is_a_numerical_error() {
    // A NaN in the model (a failed linearisation) reaches neither solver.
    let mut c = case(6, 1.0, &wide(), 15.0, 40.0);
    c.problem.sensitivity[(2, 7)] = f64::NAN;
    for qp in [
        force_correction(&c.problem),
        bounded_least_squares(&c.problem, 1e-3, 1e-9),
    ] {
        assert_eq!(qp.outcome, QpOutcome::NumericalError);
        assert_eq!((qp.delta_u, qp.iterations), (Input::zeros(), 0));
    }
}

#[test]
fn a_zero_width_box_gives_the_zero_step() {
    // Degenerate: lo = hi = 0 for every input (both rows of each box pair active, the
    // feasible set of du is one point), forces within F_max. Expected: du = 0 (the only
    // feasible step), to the solver tolerance, with the KKT conditions met.
    let limits = Limits {
        max_couch_step: nalgebra::Vector6::zeros(),
        max_piston_step: 0.0,
        force_tolerance: 1e-6,
    };
    let c = case(7, 1.0, &limits, 25.0, 40.0);
    assert_eq!(
        (c.problem.lo, c.problem.hi),
        (Input::zeros(), Input::zeros())
    );
    for qp in [
        force_correction(&c.problem),
        bounded_least_squares(&c.problem, 1e-3, 1e-9),
    ] {
        assert_eq!(qp.outcome, QpOutcome::Solved);
        check_kkt(&qp);
        assert!(qp.delta_u.amax() < 1e-9, "{}", qp.delta_u.amax());
        assert!(qp.limit_active(1e-7));
    }
}

#[test]
fn the_solution_is_bit_identical_on_repetition() {
    // Determinism: no state, threads or clocks in the solvers.
    for seed in [8u64, 9] {
        let c = case(seed, 3.0, &Limits::default(), 25.0, 20.0);
        assert_eq!(force_correction(&c.problem), force_correction(&c.problem));
        assert_eq!(
            bounded_least_squares(&c.problem, 1e-3, 1e-9),
            bounded_least_squares(&c.problem, 1e-3, 1e-9)
        );
    }
}
