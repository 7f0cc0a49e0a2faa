//! The safety layer every command passes through (Section 3-3-3): [`Safety::enforce`] makes a
//! proposed step finite, within the per-iteration step limits and the piston range, and keeps
//! the predicted clamping force `S_N (F + N du) <= F_max`, relieving a measured excess by
//! deflating (QP, then [`crate::control::deflation_step`], release only as the last resort);
//! [`Safety::release`] is the kill switch. Rules and reasons: `docs/safety.md`.

use crate::control::deflation_step;
use crate::{Input, Pistons, Pose, ACTUATORS, INPUT_DIM, SIDE_ACTUATORS};
use nalgebra::SMatrix;
use nalgebra::Vector6;

/// What the radiographer sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Status {
    /// Every measured ROI within 1.1 deg / 1.9 mm (3D); no correction commanded.
    Aligned,
    /// A correction was commanded.
    Correcting,
    /// The system is not observable from the valid registrations (Eq. 7-10) or the forces are
    /// unknown: repeat the measurement; the command is held.
    RepeatMeasurement,
    /// A correction was commanded but a limit is active or the solver did not converge.
    Saturated,
    /// Kill switch or force fallback: all membranes released.
    Released,
}

/// Per-iteration limits of the safety layer.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Limits {
    /// Maximum couch change per iteration per axis, rad (rx, ry, rz) and m (tx, ty, tz).
    /// Default 2 deg and 10 mm (an assumption: larger than the body offsets of Eq. 7-39).
    pub max_couch_step: Vector6<f64>,
    /// Maximum piston change per iteration per actuator (fraction of stroke), default 0.25.
    pub max_piston_step: f64,
    /// Tolerance on `S_N (F + N du) <= F_max`, N (the QP's feasibility tolerance is ~1e-8).
    pub force_tolerance: f64,
}

impl Default for Limits {
    /// Those of [`crate::Settings::thesis`] (from [`crate::face::Tuning::defaults`]).
    fn default() -> Self {
        crate::Settings::thesis(0).limits
    }
}

impl Limits {
    pub fn validate(&self) -> Result<(), crate::ParameterError> {
        for &v in self.max_couch_step.iter() {
            if !(v.is_finite() && v > 0.0) {
                return Err(crate::ParameterError::NotPositive {
                    name: "max_couch_step",
                    value: v,
                });
            }
        }
        let p = self.max_piston_step;
        if !(p.is_finite() && p > 0.0) {
            return Err(crate::ParameterError::NotPositive {
                name: "max_piston_step",
                value: p,
            });
        }
        let t = self.force_tolerance;
        if !(t.is_finite() && t >= 0.0) {
            return Err(crate::ParameterError::Negative {
                name: "force_tolerance",
                value: t,
            });
        }
        Ok(())
    }

    /// Bounds `lo <= du <= hi` from the step limits and `0 <= u^m + du^m <= 1`.
    pub fn step_box(&self, u: &Input) -> (Input, Input) {
        let mut lo = Input::zeros();
        let mut hi = Input::zeros();
        for i in 0..6 {
            lo[i] = -self.max_couch_step[i];
            hi[i] = self.max_couch_step[i];
        }
        for i in 0..ACTUATORS {
            let um = u[6 + i].clamp(0.0, 1.0);
            lo[6 + i] = (-self.max_piston_step).max(-um).min(0.0);
            hi[6 + i] = self.max_piston_step.min(1.0 - um).max(0.0);
        }
        (lo, hi)
    }

    /// The measured clamping force `S_N F` is above `F_max` (beyond the tolerance).
    pub fn clamping_over(&self, force: &Pistons, f_max: f64) -> bool {
        let limit = f_max + self.force_tolerance;
        force
            .fixed_rows::<SIDE_ACTUATORS>(0)
            .iter()
            .any(|&f| f > limit)
    }

    /// The box of one correction: [`Limits::step_box`], except that with the measured clamping
    /// force above `F_max` the six side pistons may deflate to `u^m = 0` (lower bounds
    /// `-u^m`), the relief rule of the module docs. A non-finite force gives the step box.
    pub fn correction_box(&self, u: &Input, force: &Pistons, f_max: f64) -> (Input, Input) {
        let (mut lo, hi) = self.step_box(u);
        if self.clamping_over(force, f_max) {
            for i in 0..SIDE_ACTUATORS {
                lo[6 + i] = -u[6 + i].clamp(0.0, 1.0);
            }
        }
        (lo, hi)
    }
}

/// What the safety layer did to a proposal.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyReport {
    /// The step actually commanded.
    pub delta_u: Input,
    /// Predicted forces after the step, `F + N du`, all eight (zero when released); `F_max`
    /// bounds the first six (the clamping force `S_N F`).
    pub predicted_force: Pistons,
    /// The proposal was changed (clamped, scaled or replaced).
    pub modified: bool,
    /// The membranes were released (`u^m = 0`) as the last force fallback.
    pub released: bool,
}

/// The safety layer (stateless; see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct Safety {
    pub limits: Limits,
    pub f_max: f64,
}

impl Safety {
    /// Kill switch: release every membrane and hold the couch at `couch_pose` (falls back to the
    /// current couch command if the pose is not finite).
    pub fn release(u: &Input, couch_pose: &Pose) -> Input {
        let couch = if couch_pose.iter().all(|v| v.is_finite()) {
            *couch_pose
        } else {
            crate::couch_command_of(u)
        };
        crate::input(&couch, &Pistons::zeros())
    }

    /// Make `proposal` safe for the current input `u`, forces `force` and sensitivity `n`
    /// (module docs: clamp to [`Limits::correction_box`], then scale back, relieve by the
    /// minimum-norm deflation, or release).
    pub fn enforce(
        &self,
        u: &Input,
        force: &Pistons,
        n: &SMatrix<f64, ACTUATORS, INPUT_DIM>,
        proposal: &Input,
    ) -> SafetyReport {
        let (lo, hi) = self.limits.correction_box(u, force, self.f_max);
        let mut modified = false;
        let mut du = if proposal.iter().all(|v| v.is_finite()) {
            *proposal
        } else {
            modified = true;
            Input::zeros()
        };
        for i in 0..INPUT_DIM {
            let c = du[i].clamp(lo[i], hi[i]);
            // 1e-9 absorbs the solver's feasibility tolerance without flagging it
            if (c - du[i]).abs() > 1e-9 * (1.0 + du[i].abs()) {
                modified = true;
            }
            du[i] = c;
        }
        // F_max bounds the clamping force S_N F (the side actuators), module docs.
        let over = |du: &Input| self.limits.clamping_over(&(force + n * du), self.f_max);
        let accept = |du: Input, modified: bool| SafetyReport {
            delta_u: du,
            predicted_force: force + n * du,
            modified,
            released: false,
        };
        if !over(&du) {
            return accept(du, modified);
        }
        if !self.limits.clamping_over(force, self.f_max) {
            // S_N (F + a N du) is affine in a and feasible at a = 0: largest feasible a.
            let nd = n * du;
            let mut a = 1.0f64;
            for i in 0..SIDE_ACTUATORS {
                if nd[i] > 0.0 {
                    a = a.min((self.f_max - force[i]) / nd[i]);
                }
            }
            return accept(du * a.clamp(0.0, 1.0), true);
        }
        // Above F_max already: the minimum-norm deflation of the side pistons that satisfies
        // the bound through N (the neighbours' forces included).
        let relief = deflation_step(force, n, u, self.f_max);
        if relief.outcome.usable() {
            let mut d = relief.delta_u;
            for i in 0..SIDE_ACTUATORS {
                d[6 + i] = d[6 + i].clamp(lo[6 + i], 0.0);
            }
            if !over(&d) {
                return accept(d, true);
            }
        }
        // No deflation in [-u^m, 0] relieves the clamping force: release (Eq. 5-12).
        let mut released = Self::release(u, &crate::couch_command_of(u)) - u;
        released.fixed_rows_mut::<6>(0).fill(0.0);
        SafetyReport {
            delta_u: released,
            predicted_force: Pistons::zeros(),
            modified: true,
            released: true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sensitivity where each piston raises its own force by 30 N per unit input (the order
    /// of `k s` of the synthetic model) and nothing else.
    fn diagonal_n() -> SMatrix<f64, ACTUATORS, INPUT_DIM> {
        let mut n = SMatrix::zeros();
        for i in 0..ACTUATORS {
            n[(i, 6 + i)] = 30.0;
        }
        n
    }

    fn safety() -> Safety {
        Safety {
            limits: Limits::default(),
            f_max: 40.0,
        }
    }

    #[test]
    fn steps_are_clamped_and_non_finite_proposals_replaced() {
        let u = crate::input(&Pose::zeros(), &Pistons::repeat(0.9));
        let f = Pistons::repeat(20.0);
        let mut p = Input::zeros();
        p[0] = 1.0; // 57 deg: far beyond 2 deg
        p[6] = 0.5; // beyond the 0.25 step and the piston's upper bound 1 - 0.9
        p[7] = -0.5; // beyond the step
        let r = safety().enforce(&u, &f, &diagonal_n(), &p);
        assert!(r.modified && !r.released);
        assert!((r.delta_u[0] - 2f64.to_radians()).abs() < 1e-15);
        assert!((r.delta_u[6] - 0.1).abs() < 1e-12, "{}", r.delta_u[6]);
        assert!((r.delta_u[7] + 0.25).abs() < 1e-15);
        p[3] = f64::NAN;
        let r = safety().enforce(&u, &f, &diagonal_n(), &p);
        assert_eq!(r.delta_u, Input::zeros());
        assert!(r.modified);
    }

    #[test]
    fn force_above_f_max_is_prevented_deflated_or_released() {
        let s = safety();
        let u = crate::input(&Pose::zeros(), &Pistons::repeat(0.5));
        // 1) A step that would push a force from 35 N to 35 + 30 * 0.25 = 42.5 N is scaled
        //    back to reach exactly F_max = 40 N (a = 5 / 7.5).
        let mut f = Pistons::repeat(20.0);
        f[2] = 35.0;
        let mut p = Input::zeros();
        p[6 + 2] = 0.25;
        p[6 + 3] = 0.2;
        let r = s.enforce(&u, &f, &diagonal_n(), &p);
        assert!((r.predicted_force[2] - 40.0).abs() < 1e-12);
        assert!(
            (r.delta_u[6 + 3] - 0.2 * 5.0 / 7.5).abs() < 1e-12,
            "same direction"
        );
        // 2) Already 45 N: the minimum-norm deflation that meets F_max deflates A3 alone by
        //    (45 - 40) / 30 = 1/6 (diagonal N); the back pair, which holds the head, and the
        //    other side pistons keep their inputs.
        f[2] = 45.0;
        let r = s.enforce(&u, &f, &diagonal_n(), &Input::zeros());
        assert!(r.modified && !r.released);
        assert!((r.predicted_force[2] - 40.0).abs() < 1e-6);
        assert!((r.delta_u[6 + 2] + 1.0 / 6.0).abs() < 1e-6);
        // The other pistons sit on their bound du = 0 with a zero multiplier (degenerate), which
        // an interior-point solution approaches to O(sqrt(TOL)) ~ 1e-5 only.
        for i in (0..ACTUATORS).filter(|&i| i != 2) {
            assert!(r.delta_u[6 + i].abs() < 3e-5, "{i}: {}", r.delta_u[6 + i]);
        }
        // 3) 50 N needs (50 - 40) / 30 = 1/3, beyond the step limit 0.25 but within u^m = 0.5:
        //    deflated, not released (the relief rule, module docs).
        f[2] = 50.0;
        let r = s.enforce(&u, &f, &diagonal_n(), &Input::zeros());
        assert!(!r.released);
        assert!((r.delta_u[6 + 2] + 1.0 / 3.0).abs() < 1e-6);
        assert!(r.predicted_force[2] <= 40.0 + 1e-6);
        // 4) 60 N needs 2/3 > u^m = 0.5: no deflation relieves it; release, u^m = 0, force 0
        //    (Eq. 5-12).
        f[2] = 60.0;
        let r = s.enforce(&u, &f, &diagonal_n(), &Input::zeros());
        assert!(r.released);
        assert_eq!(crate::pistons_of(&(u + r.delta_u)), Pistons::zeros());
        assert_eq!(crate::couch_command_of(&r.delta_u), Pose::zeros());
    }

    #[test]
    fn relief_accounts_for_the_neighbours_through_n() {
        // A1 at 45 N, its same-side neighbour A3 at 39 N; deflating either raises the other by
        // 10 N per unit (the head moves towards the deflated one). A blind rule deflating A1 by
        // 5 / 30 would put A3 at 39 + 10 / 6 = 40.67 N > F_max. The minimum-norm deflation has
        // both bounds active: 30 x - 10 y = 5, -10 x + 30 y = -1, so x = 140 / 800 = 0.175,
        // y = 20 / 800 = 0.025 (KKT multipliers 0.01375, 0.00625 > 0: solved by hand).
        let s = safety();
        let u = crate::input(&Pose::zeros(), &Pistons::repeat(0.5));
        let mut n = diagonal_n();
        n[(0, 6 + 2)] = -10.0;
        n[(2, 6)] = -10.0;
        let mut f = Pistons::repeat(20.0);
        f[0] = 45.0;
        f[2] = 39.0;
        let r = s.enforce(&u, &f, &n, &Input::zeros());
        assert!(!r.released);
        assert!((r.delta_u[6] + 0.175).abs() < 1e-6, "{}", r.delta_u[6]);
        assert!(
            (r.delta_u[6 + 2] + 0.025).abs() < 1e-6,
            "{}",
            r.delta_u[6 + 2]
        );
        assert!((r.predicted_force[0] - 40.0).abs() < 1e-5);
        assert!((r.predicted_force[2] - 40.0).abs() < 1e-5);
        // A feasible proposal (here deflating A1 by 0.4 and A3 by 0.2, beyond the step limit)
        // is accepted although du = 0 is infeasible: 45 - 12 + 2 = 35, 39 + 4 - 6 = 37 N.
        let mut p = Input::zeros();
        p[6] = -0.4;
        p[6 + 2] = -0.2;
        let r = s.enforce(&u, &f, &n, &p);
        assert!(!r.modified && !r.released);
        assert_eq!(r.delta_u, p);
        // Inflating beyond the step limit is still clamped, and the back pair keeps its box.
        p[6 + 1] = 0.4;
        p[6 + 6] = -0.4;
        let r = s.enforce(&u, &f, &n, &p);
        assert!(r.modified);
        assert!(r.delta_u[6 + 1] <= 0.25 && r.delta_u[6 + 6] >= -0.25);
    }

    /// Independent check of "no deflation relieves the force": the LP
    /// `min t  s.t.  (S_N (F + N du))_i - F_max <= t,  -u^m_s <= du_s <= 0`, solved with
    /// Clarabel directly (variables `[du_s (6); t]`); the minimum `t*` is <= 0 iff a relieving
    /// deflation exists.
    fn least_excess(
        u: &Input,
        f: &Pistons,
        n: &SMatrix<f64, ACTUATORS, INPUT_DIM>,
        f_max: f64,
    ) -> f64 {
        use clarabel::algebra::CscMatrix;
        use clarabel::solver::{
            DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
        };
        let ns = SIDE_ACTUATORS;
        let nv = ns + 1;
        let rows = 3 * ns;
        let mut a = nalgebra::DMatrix::<f64>::zeros(rows, nv);
        let mut b = vec![0.0; rows];
        for i in 0..ns {
            for j in 0..ns {
                a[(i, j)] = n[(i, 6 + j)];
            }
            a[(i, ns)] = -1.0;
            b[i] = f_max - f[i];
            a[(ns + i, i)] = 1.0;
            a[(2 * ns + i, i)] = -1.0;
            b[2 * ns + i] = u[6 + i].clamp(0.0, 1.0);
        }
        let mut colptr = vec![0];
        let mut rowval = Vec::new();
        let mut nzval = Vec::new();
        for j in 0..nv {
            for i in 0..rows {
                if a[(i, j)] != 0.0 {
                    rowval.push(i);
                    nzval.push(a[(i, j)]);
                }
            }
            colptr.push(rowval.len());
        }
        let ac = CscMatrix::new(rows, nv, colptr, rowval, nzval);
        let pc = CscMatrix::zeros((nv, nv));
        let mut q = vec![0.0; nv];
        q[ns] = 1.0;
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .build()
            .unwrap();
        let mut solver =
            DefaultSolver::new(&pc, &q, &ac, &b, &[NonnegativeConeT(rows)], settings).unwrap();
        solver.solve();
        assert_eq!(solver.solution.status, SolverStatus::Solved);
        solver.solution.x[ns]
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 300, ..Default::default() })]

        /// Starts above and below F_max, random coupled sensitivities and proposals: the
        /// command keeps 0 <= u <= 1 and the couch and back step limits; side pistons step
        /// beyond the limit only downwards and only when S_N F > F_max; the predicted
        /// clamping force is within F_max unless released, and release happens only when the
        /// independent LP finds no relieving deflation.
        #[test]
        fn relief_is_safe_and_releases_only_when_nothing_else_can(
            pistons in proptest::collection::vec(0.0f64..=1.0, 8),
            forces in proptest::collection::vec(0.0f64..70.0, 6),
            diagonal in proptest::collection::vec(10.0f64..50.0, 6),
            coupling in proptest::collection::vec(-15.0f64..15.0, 36),
            couch_coupling in proptest::collection::vec(-200.0f64..200.0, 36),
            proposal in proptest::collection::vec(-0.6f64..0.6, 14),
        ) {
            let s = safety();
            let u = crate::input(&Pose::zeros(), &Pistons::from_column_slice(&pistons));
            let mut n = SMatrix::<f64, ACTUATORS, INPUT_DIM>::zeros();
            for i in 0..SIDE_ACTUATORS {
                for j in 0..SIDE_ACTUATORS {
                    n[(i, 6 + j)] = if i == j { diagonal[i] } else { coupling[6 * i + j] };
                    n[(i, j)] = couch_coupling[6 * i + j];
                }
            }
            for i in 0..ACTUATORS {
                n[(i, 6 + i)] = n[(i, 6 + i)].max(10.0);
            }
            let mut f = Pistons::repeat(21.4);
            for i in 0..SIDE_ACTUATORS {
                f[i] = forces[i];
            }
            let mut p = Input::from_column_slice(&proposal);
            for i in 0..6 {
                p[i] *= 0.05; // rad, m: around the couch step limits
            }
            let r = s.enforce(&u, &f, &n, &p);
            let u1 = u + r.delta_u;
            let um = crate::pistons_of(&u1);
            proptest::prop_assert!(um.iter().all(|&v| (-1e-12..=1.0 + 1e-12).contains(&v)), "{:?}", um);
            for i in 0..6 {
                proptest::prop_assert!(r.delta_u[i].abs() <= s.limits.max_couch_step[i] * (1.0 + 1e-12));
            }
            let over = s.limits.clamping_over(&f, s.f_max);
            let excess = least_excess(&u, &f, &n, s.f_max);
            if r.released {
                proptest::prop_assert!(over, "released from a force within F_max");
                proptest::prop_assert_eq!(um, Pistons::zeros());
                proptest::prop_assert!(excess > -1e-6, "a relieving deflation existed: t* = {}", excess);
            } else {
                let step = s.limits.max_piston_step * (1.0 + 1e-12);
                for i in 0..ACTUATORS {
                    proptest::prop_assert!(r.delta_u[6 + i] <= step);
                    if !(over && i < SIDE_ACTUATORS) {
                        proptest::prop_assert!(r.delta_u[6 + i] >= -step);
                    }
                }
                let predicted = f + n * r.delta_u;
                proptest::prop_assert_eq!(predicted, r.predicted_force);
                let clamping = predicted.fixed_rows::<SIDE_ACTUATORS>(0).max();
                proptest::prop_assert!(clamping <= s.f_max + s.limits.force_tolerance, "{}", clamping);
            }
            if over && excess < -1e-6 {
                proptest::prop_assert!(!r.released, "relievable (t* = {}) but released", excess);
            }
        }
    }

    #[test]
    fn f_max_bounds_the_clamping_force_not_the_back_pair() {
        // Fig. 7-8 case 3 (F_max = 20 N): the back pair carries the head's weight, about
        // F_g / 2 = 21.4 N each (Section 5-4-2), above F_max; F_max applies to S_N F only.
        let s = Safety {
            limits: Limits::default(),
            f_max: 20.0,
        };
        let u = crate::input(&Pose::zeros(), &Pistons::repeat(0.5));
        let mut f = Pistons::repeat(15.0);
        f[6] = 21.4;
        f[7] = 21.4;
        // A back step raising A7 to 21.4 + 30 * 0.1 = 24.4 N passes unchanged.
        let mut p = Input::zeros();
        p[6 + 6] = 0.1;
        let r = s.enforce(&u, &f, &diagonal_n(), &p);
        assert!(!r.modified && !r.released);
        assert_eq!(r.delta_u, p);
        assert!((r.predicted_force[6] - 24.4).abs() < 1e-12);
        // A side step to 15 + 30 * 0.25 = 22.5 N is scaled back to F_max (a = 5 / 7.5), the
        // back step with it (same direction).
        p[6] = 0.25;
        let r = s.enforce(&u, &f, &diagonal_n(), &p);
        assert!(r.modified && !r.released);
        assert!((r.predicted_force[0] - 20.0).abs() < 1e-12);
        assert!((r.delta_u[6 + 6] - 0.1 * 5.0 / 7.5).abs() < 1e-12);
    }

    #[test]
    fn kill_switch_holds_the_couch_and_releases() {
        let u = crate::input(&Pose::repeat(0.01), &Pistons::repeat(0.7));
        let pose = Pose::new(0.0, 0.0, 0.02, 0.0, 0.0, 0.003);
        let r = Safety::release(&u, &pose);
        assert_eq!(crate::couch_command_of(&r), pose);
        assert_eq!(crate::pistons_of(&r), Pistons::zeros());
        // An unknown couch pose keeps the current couch command.
        let r = Safety::release(&u, &Pose::repeat(f64::NAN));
        assert_eq!(crate::couch_command_of(&r), Pose::repeat(0.01));
    }
}
