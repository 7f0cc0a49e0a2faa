//! The closed loop on the linear model in every variant, the hold and repeat rules, the
//! relief of the clamping force and the refusal of bad parameters.

use super::*;
use crate::model::Roi;
use crate::params::Options;
use crate::synthetic::LinearModel;
use crate::testutil::*;
use crate::{input, Pistons};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Noise-free observation of the true configuration `(x, u)`.
fn observe(model: &LinearModel, x: &State, u: &Input) -> Observation {
    let y = model.output(x, u);
    let n = model.rois().len();
    let f = model
        .forces(&crate::joints_of(x), &crate::pistons_of(u))
        .unwrap();
    Observation {
        poses: (0..n)
            .map(|i| y.fixed_rows::<6>(6 * i).into_owned())
            .collect(),
        valid: vec![true; n],
        forces: f.force,
        couch_pose: crate::couch_command_of(u),
        kill: false,
    }
}

fn controller(model: &LinearModel, options: Options) -> Controller {
    let mut s = Settings::thesis(model.rois().len());
    s.options = options;
    Controller::new(model, s, model.reference(), u0(model)).unwrap()
}

#[test]
fn closed_loop_aligns_a_body_offset_in_every_variant() {
    // Expected (noise-free, exact affine model): the first correction removes the body
    // offset of Eq. (7-39) and the next measurement reports Aligned (Table 3-1 thresholds).
    for options in Options::ALL {
        let model = LinearModel::two_roi(41);
        let mut c = controller(&model, options);
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let pb = body_offset(&mut rng, 1.0);
        let mut statuses = Vec::new();
        let mut errors = Vec::new();
        for _ in 0..3 {
            let u = *c.input();
            let x = true_state(&model, &u, &pb);
            errors.push((model.reference() - model.output(&x, &u)).amax());
            let out = c.step(&model, &observe(&model, &x, &u)).unwrap();
            statuses.push(out.status);
        }
        eprintln!("{options:?}: statuses {statuses:?}, max |r - y| per iteration {errors:?}");
        assert!(matches!(
            statuses[0],
            Status::Correcting | Status::Saturated
        ));
        assert_eq!(statuses[1], Status::Aligned);
        assert!(errors[1] < 0.1 * errors[0]);
    }
}

#[test]
fn without_the_hold_an_aligned_registration_is_still_corrected() {
    // Algorithm 1 (Sec. 7-5-1) computes and applies a new input at every iteration: with
    // `hold_when_aligned = false` an offset within the 1.1 deg / 1.9 mm thresholds is
    // corrected (the noise-free affine model then removes it, as in the test above), where
    // the default holds it (status Aligned, input unchanged).
    for hold in [true, false] {
        let model = LinearModel::two_roi(41);
        let mut s = Settings::thesis(model.rois().len());
        s.hold_when_aligned = hold;
        let mut c = Controller::new(&model, s, model.reference(), u0(&model)).unwrap();
        // A small body offset: 0.3 of Eq. (7-39)'s SD, inside the thresholds.
        let pb = body_offset(&mut ChaCha8Rng::seed_from_u64(42), 0.3);
        let u = *c.input();
        let x = true_state(&model, &u, &pb);
        let before = (model.reference() - model.output(&x, &u)).amax();
        let out = c.step(&model, &observe(&model, &x, &u)).unwrap();
        if hold {
            assert_eq!(out.status, Status::Aligned);
            assert_eq!(*c.input(), u);
        } else {
            assert!(matches!(out.status, Status::Correcting | Status::Saturated));
            let u1 = *c.input();
            let x1 = true_state(&model, &u1, &pb);
            let after = (model.reference() - model.output(&x1, &u1)).amax();
            assert!(after < 0.1 * before, "{before} -> {after}");
        }
    }
}

#[test]
fn unobservable_registration_asks_for_a_repeat_and_repeats_are_fused() {
    // Eq. (7-10): the body alone is not observable -> RepeatMeasurement, command held; a
    // repeat in which only the skull registers completes O' (Eq. 7-14) -> correction.
    for options in Options::ALL {
        let model = LinearModel::two_roi(43);
        let mut c = controller(&model, options);
        let pb = body_offset(&mut ChaCha8Rng::seed_from_u64(44), 1.0);
        let u = *c.input();
        let x = true_state(&model, &u, &pb);
        let mut obs = observe(&model, &x, &u);
        obs.valid = vec![true, false];
        obs.poses[1] = Pose::repeat(1.0); // garbage that must not be used
        let out = c.step(&model, &obs).unwrap();
        assert_eq!(out.status, Status::RepeatMeasurement);
        assert!(out.repeat_measurement);
        assert_eq!(out.command, u);
        let mut obs = observe(&model, &x, &u);
        obs.valid = vec![false, true];
        obs.poses[0][3] = f64::NAN;
        let out = c.step(&model, &obs).unwrap();
        assert_eq!(out.observed, vec![true, true], "{options:?}");
        assert!(
            matches!(out.status, Status::Correcting | Status::Saturated),
            "{options:?}: {:?}",
            out.status
        );
    }
}

#[test]
fn a_single_roi_corrects_only_when_observability_is_waived() {
    // Fig. 7-7: the skull alone is not observable (Eq. 7-10); by default the controller asks
    // for a repeat, with `require_observability = false` it corrects.
    let model = LinearModel::new(&[Roi::Skull], 54);
    let pb = body_offset(&mut ChaCha8Rng::seed_from_u64(55), 1.0);
    for (require, expected_correction) in [(true, false), (false, true)] {
        for options in Options::ALL {
            let mut s = Settings::thesis(1);
            s.options = options;
            s.require_observability = require;
            let mut c = Controller::new(&model, s, model.reference(), u0(&model)).unwrap();
            let u = *c.input();
            let x = true_state(&model, &u, &pb);
            let out = c.step(&model, &observe(&model, &x, &u)).unwrap();
            let corrected = matches!(out.status, Status::Correcting | Status::Saturated);
            assert_eq!(
                corrected, expected_correction,
                "{options:?} require {require}: {:?}",
                out.status
            );
            if !require && !options.observer {
                // Without observer the measured skull error is removed in one step.
                let x1 = true_state(&model, c.input(), &pb);
                let e1 = (model.reference() - model.output(&x1, c.input())).amax();
                assert!(
                    e1 < 0.1 * (model.reference() - model.output(&x, &u)).amax(),
                    "{e1}"
                );
            }
        }
    }
}

#[test]
fn an_unregistered_roi_never_drives_the_correction_without_observer() {
    // Body, C2 and skull; C2 fails: the command must not depend on C2's (absent) value.
    let model = LinearModel::new(&[Roi::Body, Roi::C2, Roi::Skull], 45);
    let options = Options {
        force_correction: true,
        observer: false,
    };
    let pb = body_offset(&mut ChaCha8Rng::seed_from_u64(46), 1.0);
    let mut commands = Vec::new();
    for garbage in [0.0, 0.3, f64::NAN] {
        let mut c = controller(&model, options);
        let u = *c.input();
        let x = true_state(&model, &u, &pb);
        let mut obs = observe(&model, &x, &u);
        obs.valid[1] = garbage.is_nan(); // NaN counts as invalid even when flagged valid
        obs.poses[1] = Pose::repeat(garbage);
        let out = c.step(&model, &obs).unwrap();
        assert_eq!(out.observed, vec![true, false, true]);
        commands.push(out.command);
    }
    assert_eq!(commands[0], commands[1]);
    assert_eq!(commands[0], commands[2]);
}

/// The synthetic model with a force sensitivity that depends on the pistons (stiffening
/// membranes), so that re-linearisation is visible in `N_k`.
struct Stiffening(LinearModel);
impl NominalModel for Stiffening {
    fn rois(&self) -> &[Roi] {
        self.0.rois()
    }
    fn output(&self, x: &State, u: &Input) -> DVector<f64> {
        self.0.output(x, u)
    }
    fn kinematic_jacobians(&self, q: &crate::Joints) -> Vec<Matrix6x5<f64>> {
        self.0.kinematic_jacobians(q)
    }
    fn equilibrium(
        &self,
        c: &Pose,
        b: &Pose,
        p: &Pistons,
    ) -> Result<crate::Equilibrium, ModelError> {
        self.0.equilibrium(c, b, p)
    }
    fn forces(&self, q: &crate::Joints, p: &Pistons) -> Result<crate::Forces, ModelError> {
        let mut f = self.0.forces(q, p)?;
        f.d_pistons *= 1.0 + p.sum();
        Ok(f)
    }
}

#[test]
fn without_observer_m_and_n_are_held_from_the_initial_state() {
    // Section 7-5-1 step 6: the F_max rows of the QP are S_N N_k / F_max (Eq. 7-29); without
    // observer they stay those of the initial state although the input changes, with the
    // observer they follow the linearisation point.
    let model = Stiffening(LinearModel::two_roi(52));
    let pb = body_offset(&mut ChaCha8Rng::seed_from_u64(53), 3.0);
    for observer in [false, true] {
        let options = Options {
            force_correction: false,
            observer,
        };
        let mut s = Settings::thesis(2);
        s.options = options;
        let mut c = Controller::new(&model, s, model.0.reference(), u0(&model.0)).unwrap();
        let mut data = Vec::new();
        for k in 0..2 {
            let u = *c.input();
            let x = true_state(&model.0, &u, &pb);
            let mut obs = observe(&model.0, &x, &u);
            obs.forces = model
                .forces(&crate::joints_of(&x), &crate::pistons_of(&u))
                .unwrap()
                .force;
            // a growing registration bias keeps a misalignment so that both steps correct
            obs.poses[1][0] += 0.02 * (k + 1) as f64;
            let out = c.step(&model, &obs).unwrap();
            let qp = out
                .qp
                .unwrap_or_else(|| panic!("a correction, got {:?}", out.status));
            data.push((qp.a.rows(0, crate::SIDE_ACTUATORS).into_owned(), u));
        }
        assert_ne!(data[0].1, data[1].1, "the input changed");
        let changed = (&data[0].0 - &data[1].0).amax();
        if observer {
            assert!(changed > 1e-6, "re-linearised: {changed}");
        } else {
            assert_eq!(changed, 0.0, "held");
        }
    }
}

/// The synthetic model with contacts that move with the body offset: `forces_at(p^b, ..)`
/// scales `dF/du^m` by `1 + 200 |p^b_t|` (per metre of body translation), `forces` is the
/// zero-offset law (what a force model left at a stale body offset would give).
struct BodyContacts(LinearModel);
impl NominalModel for BodyContacts {
    fn rois(&self) -> &[Roi] {
        self.0.rois()
    }
    fn output(&self, x: &State, u: &Input) -> DVector<f64> {
        self.0.output(x, u)
    }
    fn kinematic_jacobians(&self, q: &crate::Joints) -> Vec<Matrix6x5<f64>> {
        self.0.kinematic_jacobians(q)
    }
    fn equilibrium(
        &self,
        c: &Pose,
        b: &Pose,
        p: &Pistons,
    ) -> Result<crate::Equilibrium, ModelError> {
        self.0.equilibrium(c, b, p)
    }
    fn forces(&self, q: &crate::Joints, p: &Pistons) -> Result<crate::Forces, ModelError> {
        self.0.forces(q, p)
    }
    fn forces_at(
        &self,
        body: &Pose,
        q: &crate::Joints,
        p: &Pistons,
    ) -> Result<crate::Forces, ModelError> {
        let mut f = self.0.forces(q, p)?;
        f.d_pistons *= 1.0 + 200.0 * body.fixed_rows::<3>(3).norm();
        Ok(f)
    }
}

#[test]
fn the_correction_takes_the_forces_at_the_estimated_body_offset() {
    // Defect fixed: N_k (Eq. 7-27) was taken from a force model whose contacts were at the
    // estimate *before* the update (zero body offset at the first correction). Expected,
    // with the observer: the predicted forces F + N du equal an independent evaluation
    // with N from `force_sensitivity` of the equilibrium and `forces_at` at the body
    // offset of the estimate after the update (to round-off); N at zero offset would
    // predict differently (checked, so the comparison can fail). Without observer N is
    // held from the initial state at zero offset (Section 7-5-1 step 6).
    let model = BodyContacts(LinearModel::two_roi(63));
    let pb = Pose::new(0.0, 0.0, 0.5f64.to_radians(), 3e-3, -2e-3, 0.0);
    for force_correction in [true, false] {
        let mut s = Settings::thesis(2);
        s.options = Options {
            force_correction,
            observer: true,
        };
        let mut c = Controller::new(&model, s, model.0.reference(), u0(&model.0)).unwrap();
        let u = *c.input();
        let x = true_state(&model.0, &u, &pb);
        let mut obs = observe(&model.0, &x, &u);
        obs.forces = model
            .forces_at(&pb, &crate::joints_of(&x), &crate::pistons_of(&u))
            .unwrap()
            .force;
        let out = c.step(&model, &obs).unwrap();
        assert!(out.qp.is_some(), "a correction: {:?}", out.status);
        assert_ne!(out.status, Status::Released);
        let est = out.estimate.unwrap();
        let (body, q, um) = (
            crate::body_of(&est),
            crate::joints_of(&est),
            crate::pistons_of(&u),
        );
        assert!(
            body.fixed_rows::<3>(3).norm() > 1e-3,
            "offset estimated: {body:?}"
        );
        let eq = model
            .equilibrium(&crate::couch_command_of(&u), &body, &um)
            .unwrap();
        let n = force_sensitivity(&eq, &model.forces_at(&body, &q, &um).unwrap());
        let n_stale = force_sensitivity(&eq, &model.forces(&q, &um).unwrap());
        let expected = obs.forces + n * out.delta_u;
        let stale = obs.forces + n_stale * out.delta_u;
        let err = (out.predicted_force - expected).amax();
        let gap = (stale - expected).amax();
        eprintln!("force correction {force_correction}: |predicted - F(p^b_hat)| {err:.1e} N, stale N_k would differ by {gap:.3} N");
        assert!(err < 1e-9, "{err}");
        assert!(gap > 1e-2, "{gap}");
    }
}

#[test]
fn kill_switch_releases_and_holds_the_couch_in_the_same_step() {
    let model = LinearModel::two_roi(47);
    let mut c = controller(&model, Options::default());
    let u = *c.input();
    let x = true_state(&model, &u, &Pose::zeros());
    let mut obs = observe(&model, &x, &u);
    obs.kill = true;
    obs.couch_pose = Pose::new(0.01, 0.0, 0.0, 0.002, 0.0, 0.0);
    let out = c.step(&model, &obs).unwrap();
    assert_eq!(out.status, Status::Released);
    assert_eq!(crate::pistons_of(&out.command), Pistons::zeros());
    assert_eq!(crate::couch_command_of(&out.command), obs.couch_pose);
}

#[test]
fn a_clamping_force_above_f_max_is_relieved_by_deflating_beyond_the_step_limit() {
    // The relief rule (crate::safety): A3 measured 0.4 (N_33 + N_34) above F_max, which a
    // deflation of its pair by the step limit 0.25 cannot relieve but one of 0.4 <= u^m =
    // 0.5 can (before the rule this released the device). Expected, for every option
    // set: no release, the predicted clamping force within F_max, A3 deflated beyond the
    // step limit, the pistons in [0, 1], the couch within its step limits.
    let model = LinearModel::two_roi(61);
    let u = u0(&model);
    let x = true_state(
        &model,
        &u,
        &body_offset(&mut ChaCha8Rng::seed_from_u64(62), 1.0),
    );
    let eq = model
        .equilibrium(
            &crate::couch_command_of(&u),
            &crate::body_of(&x),
            &crate::pistons_of(&u),
        )
        .unwrap();
    let f = model.forces(&eq.q, &crate::pistons_of(&u)).unwrap();
    // In the synthetic model A3, A4 are an opposing pair: inflating either squeezes A3
    // (N_33 = 8.3, N_34 = 7.1 N per unit); the couch moves A3 by under 0.1 N per step.
    let n = force_sensitivity(&eq, &f);
    let pair = n[(2, 6 + 2)] + n[(2, 6 + 3)];
    assert!(pair > 0.0, "deflating the pair relieves A3: {pair}");
    for options in Options::ALL {
        let mut c = controller(&model, options);
        let f_max = c.settings().f_max;
        let limits = c.settings().limits.clone();
        let mut obs = observe(&model, &x, &u);
        obs.forces[2] = f_max + 0.4 * pair;
        let out = c.step(&model, &obs).unwrap();
        assert_ne!(out.status, Status::Released, "{options:?}");
        let clamping = out
            .predicted_force
            .fixed_rows::<{ crate::SIDE_ACTUATORS }>(0)
            .max();
        assert!(clamping <= f_max + limits.force_tolerance, "{clamping}");
        eprintln!(
            "{options:?}: A3 {:.1} N -> predicted {:.1} N, du_3 = {:.3}, status {:?}",
            obs.forces[2], out.predicted_force[2], out.delta_u[8], out.status
        );
        assert!(
            out.delta_u[6 + 2] < -limits.max_piston_step,
            "{}",
            out.delta_u[8]
        );
        let um = crate::pistons_of(&out.command);
        assert!(um.iter().all(|&v| (0.0..=1.0).contains(&v)));
        for i in 0..6 {
            assert!(out.delta_u[i].abs() <= limits.max_couch_step[i] * (1.0 + 1e-12));
        }
    }
}

#[test]
fn unknown_forces_ask_for_a_repeat() {
    let model = LinearModel::two_roi(48);
    let mut c = controller(&model, Options::default());
    let u = *c.input();
    let x = true_state(
        &model,
        &u,
        &body_offset(&mut ChaCha8Rng::seed_from_u64(49), 1.0),
    );
    let mut obs = observe(&model, &x, &u);
    obs.forces[3] = f64::NAN;
    let out = c.step(&model, &obs).unwrap();
    assert_eq!(out.status, Status::RepeatMeasurement);
    assert_eq!(out.command, u);
    assert!(out.predicted_force.iter().all(|f| f.is_finite()));
}

#[test]
fn construction_refuses_bad_parameters_by_name() {
    let model = LinearModel::two_roi(50);
    let mut s = Settings::thesis(2);
    s.f_max = -1.0;
    let err = Controller::new(&model, s, model.reference(), u0(&model)).unwrap_err();
    assert!(err.to_string().contains("`f_max`"), "{err}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn every_command_is_safe(
        seed in 0u64..1_000_000,
        options_index in 0usize..4,
        pistons in proptest::collection::vec(0.0f64..=1.0, 8),
        offset_scale in 0.0f64..4.0,
        force_scale in 0.2f64..2.5,
        valid in proptest::collection::vec(proptest::bool::weighted(0.8), 2),
        nan_roi in proptest::option::weighted(0.2, 0usize..2),
        nan_force in proptest::bool::weighted(0.1),
        kill in proptest::bool::weighted(0.1),
        steps in 1usize..3,
        paired in proptest::bool::ANY,
        low_f_max in proptest::bool::weighted(0.3),
    ) {
        // Both force models: rank N = 8 (springs) and rank N = 5 (thesis, paired rows).
        let model = if paired { LinearModel::two_roi(51).with_paired_forces() } else { LinearModel::two_roi(51) };
        let mut settings = Settings::thesis(2);
        settings.options = Options::ALL[options_index];
        let limits = settings.limits.clone();
        // Fig. 7-8 case 3: F_max = 20 N, below the back pair's share of the head's weight.
        if low_f_max {
            settings.f_max = 20.0;
        }
        let f_max = settings.f_max;
        let u_start = input(&Pose::zeros(), &Pistons::from_column_slice(&pistons));
        let mut c = Controller::new(&model, settings, model.reference(), u_start).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let pb = body_offset(&mut rng, offset_scale);
        for _ in 0..steps {
            let u = *c.input();
            let x = true_state(&model, &u, &pb);
            let mut obs = observe(&model, &x, &u);
            obs.valid = valid.clone();
            obs.forces *= force_scale;
            if let Some(i) = nan_roi {
                obs.poses[i][(seed % 6) as usize] = f64::NAN;
            }
            if nan_force {
                obs.forces[(seed % 8) as usize] = f64::NAN;
            }
            obs.kill = kill;
            let out = c.step(&model, &obs).unwrap();
            if let Some(qp) = out.qp.as_ref().filter(|q| q.outcome.usable()) {
                let k = qp.kkt_residuals();
                prop_assert!(
                    k.stationarity < 1e-6 && k.primal < 1e-6 && k.dual < 1e-6 && k.complementarity < 1e-6,
                    "KKT {:?}", k
                );
            }
            let cmd = out.command;
            prop_assert!(cmd.iter().all(|v| v.is_finite()), "NaN out: {:?}", cmd);
            prop_assert!(out.predicted_force.iter().all(|v| v.is_finite()));
            let um = crate::pistons_of(&cmd);
            prop_assert!(um.iter().all(|&v| (0.0..=1.0).contains(&v)), "pistons {:?}", um);
            if out.status == Status::Released {
                prop_assert_eq!(um, Pistons::zeros());
                if kill {
                    prop_assert_eq!(crate::couch_command_of(&cmd), obs.couch_pose);
                }
            } else {
                prop_assert!(!kill);
                for i in 0..6 {
                    prop_assert!(out.delta_u[i].abs() <= limits.max_couch_step[i] * (1.0 + 1e-12));
                }
                // Relief rule (crate::safety): with the measured clamping force above F_max
                // the side pistons may deflate beyond the step limit (u^m >= 0 still holds).
                let relieving = !nan_force && limits.clamping_over(&obs.forces, f_max);
                for i in 6..14 {
                    let step = limits.max_piston_step * (1.0 + 1e-12) + 1e-15;
                    prop_assert!(out.delta_u[i] <= step);
                    if !(relieving && i < 6 + crate::SIDE_ACTUATORS) {
                        prop_assert!(out.delta_u[i] >= -step);
                    }
                }
                if !nan_force {
                    // F_max bounds the clamping force S_N F (crate::control).
                    let clamping = out.predicted_force.fixed_rows::<{ crate::SIDE_ACTUATORS }>(0).max();
                    prop_assert!(
                        clamping <= f_max + limits.force_tolerance,
                        "predicted {:?} status {:?}", out.predicted_force, out.status
                    );
                }
            }
            if nan_force && !kill {
                prop_assert_eq!(out.status, Status::RepeatMeasurement);
                prop_assert_eq!(out.delta_u, Input::zeros());
            }
            if out.status == Status::RepeatMeasurement {
                prop_assert_eq!(out.delta_u, Input::zeros());
            }
        }
    }
}
