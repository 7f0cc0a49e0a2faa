//! Placing the head inside the device by inverse kinematics after a body offset (Section
//! 6-2-2, Eq. 6-20; Section 7-5-1a):
//!
//! `q* = argmin_q || L^-1 (r - c(q)) ||^2 + lambda || K q ||^2`
//!
//! where `r` is the reference pose of the skull in the device (its centre), `c(q)` the skull's
//! pose in the device frame for the given body offset (`c = p^b + c_skull(q)`, Eq. 7-3), `L` a
//! diagonal weighting of the pose components (location heavier than orientation) and `K` the
//! joint stiffness (Eq. 6-28) against unnatural solutions. [`CcPlacement`] selects whether
//! `L` weighs the CC location at all (the chain cannot translate along CC).
//!
//! The residual is in pose-vector coordinates, so its Jacobian uses the pose-vector Jacobian
//! (Euler-angle rates in the angular rows, [`crate::chain::ChainState::pose_jacobian`]), not the
//! geometric one. Solved by Levenberg-Marquardt on the stacked residual
//! `[L^-1 (r - c(q)); sqrt(lambda) K q]`, with the exact Hessian (central differences of the
//! analytic gradient) in place of Gauss-Newton's `A^T A` once Gauss-Newton slows down: with a
//! large body offset the five joints cannot bring the skull to the centre, the optimum keeps a
//! residual, and Gauss-Newton then converges only linearly (the "did not converge in 100
//! iterations" of the doubled-offset scenario). Near the minimum the cost changes by less than
//! its round-off; there the gradient decides whether a step is taken, and convergence is
//! judged on the undamped step, not on one that the damping has shrunk.

use crate::neck::{Coordinates, HeadNeck, Roi};
use crate::pose::{angle_rate_map, pose_from_transform, transform_from_pose, Pose, Transform};
use nalgebra::{Matrix5, SMatrix, SVector, Vector5};

/// Whether Eq. (6-20) weighs the skull's CC location (the `ty` component of the pose error).
///
/// The chain has no CC joint (Table 6-4), and no actuator acts along CC (Table 5-2), so a CC
/// error does not take the head "from between the actuators" (Section 6-2-2). The only way
/// the five joints can reduce it is by nodding the head about the condyle (the CoG is 18 mm
/// in front of it), and the contacts ray cast on the nodded head keep most of that nod in the
/// equilibrium: with `Weighted` a CC body offset turns the skull by 1.1 deg/mm about LR, with
/// `Free` by 0.5 deg/mm (the slopes of the back surface alone). The price of `Free`: the back
/// strokes then follow the surface slopes, and the reference input holds smaller CC offsets
/// (`docs/cc_offset.md`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
pub enum CcPlacement {
    /// The CC location weighted by `L`'s `ty` entry like the other translations.
    #[default]
    Weighted,
    /// The CC location left out of Eq. (6-20) (`L^-1 = 0` for `ty`): the head goes where the
    /// body takes it along CC.
    Free,
}

/// Settings of the head placement. Defaults: `L = diag(2 deg x3, 1 mm x3)` (a 2 deg rotation
/// error costs as much as a 1 mm translation error; the thesis only says location is
/// weighted heavier, Section 6-2-2), the CC location weighted ([`CcPlacement::Weighted`]),
/// `lambda = 1 N^-2` (a 1 N joint spring load costs as much as `L`'s unit error), 100
/// iterations, tolerance `1e-12` on the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacementSettings {
    /// Diagonal of `L` (rad, rad, rad, m, m, m).
    pub scale: Pose,
    /// Whether the CC location (`ty`) is weighted at all; with [`CcPlacement::Free`] `L`'s
    /// `ty` entry is not used.
    pub cc: CcPlacement,
    /// `lambda` (units such that `lambda |K q|^2` is dimensionless).
    pub lambda: f64,
    pub max_iterations: usize,
    /// Converged when the step `|dq|` is below this.
    pub tolerance: f64,
}

impl Default for PlacementSettings {
    fn default() -> Self {
        let r = 2f64.to_radians();
        PlacementSettings {
            scale: Pose::new(r, r, r, 1e-3, 1e-3, 1e-3),
            cc: CcPlacement::Weighted,
            lambda: 1.0,
            max_iterations: 100,
            tolerance: 1e-12,
        }
    }
}

impl PlacementSettings {
    /// Component `row` of a pose-error vector `v` weighted by `L^-1` (Eq. 6-20): `v / scale`,
    /// or 0 for the CC location (`row` 4) with [`CcPlacement::Free`].
    pub fn weighted(&self, row: usize, v: f64) -> f64 {
        if row == 4 && self.cc == CcPlacement::Free {
            0.0
        } else {
            v / self.scale[row]
        }
    }
}

/// The head placed.
#[derive(Debug, Clone, PartialEq)]
pub struct Placed {
    /// `q*`.
    pub q: Coordinates,
    /// Skull pose in the device frame, `c(q*)`.
    pub pose: Pose,
    /// Remaining pose error `r - c(q*)` (angles wrapped to `(-pi, pi]`).
    pub error: Pose,
    /// Objective value.
    pub cost: f64,
    pub iterations: usize,
}

/// Why the placement failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlacementError {
    #[error("target, body offset or start q is not finite")]
    NotFinite,
    #[error("head placement did not converge in {0} iterations; the body offset may be too large for the neck to compensate")]
    NoConvergence(usize),
}

fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a.rem_euclid(t);
    if r > std::f64::consts::PI {
        r - t
    } else {
        r
    }
}

/// Skull pose in the device frame for a body offset, and its pose-vector Jacobian.
pub fn skull_in_device(
    model: &HeadNeck,
    body_offset: &Pose,
    q: &Coordinates,
) -> (Pose, SMatrix<f64, 6, 5>) {
    skull_in_device_from(model, &transform_from_pose(body_offset), q)
}

/// [`skull_in_device`] with the body offset given as its transform `hb` (the same numbers;
/// for many evaluations at one body offset, as in [`place_head`]).
fn skull_in_device_from(
    model: &HeadNeck,
    hb: &Transform,
    q: &Coordinates,
) -> (Pose, SMatrix<f64, 6, 5>) {
    let s = model.forward(q);
    let (link, h0) = model.roi_frame(Roi::Skull).expect("skull is on the chain");
    let frame = s.frame(link.index(), &h0);
    let f = hb * frame;
    let y = pose_from_transform(&f);
    let j = s.jacobian_at(link.index(), &frame.translation.vector);
    let rb = hb.rotation.matrix();
    let e_inv = angle_rate_map(&y.fixed_rows::<3>(0).into_owned());
    let mut jd = SMatrix::<f64, 6, 5>::zeros();
    jd.fixed_rows_mut::<3>(0)
        .copy_from(&(e_inv * rb * j.fixed_rows::<3>(0)));
    jd.fixed_rows_mut::<3>(3)
        .copy_from(&(rb * j.fixed_rows::<3>(3)));
    (y, jd)
}

/// Objective of Eq. (6-20) at `q`.
pub fn placement_cost(
    model: &HeadNeck,
    target: &Pose,
    body_offset: &Pose,
    q: &Coordinates,
    settings: &PlacementSettings,
) -> f64 {
    let (y, _) = skull_in_device(model, body_offset, q);
    residual(model, target, &y, q, settings).norm_squared()
}

fn residual(
    model: &HeadNeck,
    target: &Pose,
    y: &Pose,
    q: &Coordinates,
    settings: &PlacementSettings,
) -> SVector<f64, 11> {
    let mut e = target - y;
    for i in 0..3 {
        e[i] = wrap(e[i]);
    }
    let mut r = SVector::<f64, 11>::zeros();
    for row in 0..6 {
        r[row] = settings.weighted(row, e[row]);
    }
    let kq = model.stiffness.component_mul(q) * settings.lambda.sqrt();
    r.fixed_rows_mut::<5>(6).copy_from(&kq);
    r
}

/// Solve Eq. (6-20) from `q0`.
pub fn place_head(
    model: &HeadNeck,
    target: &Pose,
    body_offset: &Pose,
    q0: &Coordinates,
    settings: &PlacementSettings,
) -> Result<Placed, PlacementError> {
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !(finite(target.as_slice()) && finite(body_offset.as_slice()) && finite(q0.as_slice())) {
        return Err(PlacementError::NotFinite);
    }
    let objective = Objective {
        model,
        target,
        hb: transform_from_pose(body_offset),
        settings,
        sqrt_l: settings.lambda.sqrt(),
    };
    let build = |q: &Coordinates| objective.build(q);
    let mut q = *q0;
    let (mut y, mut r, mut a) = build(&q);
    let mut mu = 1e-6;
    let mut newton = false;
    for it in 0..settings.max_iterations {
        let n: Matrix5<f64> = a.transpose() * a;
        let g: Vector5<f64> = a.transpose() * r;
        let cost = r.norm_squared();
        let hess = if newton {
            objective.newton_hessian(&q)
        } else {
            n
        };
        let noise = objective.cost_noise(&y, &r);
        // Converged when the undamped step to the model's stationary point is below the
        // tolerance: it is taken (unless it raises the cost beyond round-off) and the search
        // ends. (At the round-off floor of the gradient the damped steps below creep on by
        // tiny amounts that a test on them alone would count either way.)
        if let Some(c) = hess.cholesky() {
            let dq = -c.solve(&g);
            if dq.norm() < settings.tolerance {
                let qn = q + dq;
                let (yn, rn, _) = build(&qn);
                let cn = rn.norm_squared();
                return Ok(if cn <= cost + noise {
                    finish(qn, yn, target, cn, it + 1)
                } else {
                    finish(q, y, target, cost, it)
                });
            }
        }
        let mut step = None;
        while mu < 1e12 {
            let mut d = hess;
            for i in 0..5 {
                d[(i, i)] += mu * n[(i, i)];
            }
            if let Some(c) = d.cholesky() {
                let dq = -c.solve(&g);
                let qn = q + dq;
                let (yn, rn, an) = build(&qn);
                // A step that lowers the cost, or, where the cost cannot tell (a change within
                // its round-off, near the minimum), one that lowers the gradient.
                let cn = rn.norm_squared();
                let better =
                    cn <= cost || (cn - cost <= noise && (an.transpose() * rn).norm() < g.norm());
                if better {
                    step = Some((dq, mu, qn, yn, rn, an));
                    mu = (mu * 0.1).max(1e-15);
                    break;
                }
            }
            mu *= 10.0;
        }
        let Some((dq, damping, qn, yn, rn, an)) = step else {
            // No decrease possible: at the minimum to machine precision.
            return Ok(finish(q, y, target, r.norm_squared(), it));
        };
        // Gauss-Newton gained less than 10 % of the cost: the offset cannot be compensated
        // fully (a residual problem, where Gauss-Newton converges only linearly): go Newton.
        newton |= cost - rn.norm_squared() < 0.1 * cost;
        q = qn;
        y = yn;
        r = rn;
        a = an;
        // Converged when the step is small and not merely held small by the damping (with
        // `mu <= 1` it is at least about half the undamped step): a step shrunk by a large
        // `mu` after rejections says nothing about the distance to the minimum.
        if dq.norm() < settings.tolerance && damping <= 1.0 {
            return Ok(finish(q, y, target, r.norm_squared(), it + 1));
        }
    }
    Err(PlacementError::NoConvergence(settings.max_iterations))
}

/// The objective of Eq. (6-20) for one body offset: the weighted residual, its Jacobian and
/// the Newton Hessian of [`place_head`].
struct Objective<'a> {
    model: &'a HeadNeck,
    target: &'a Pose,
    /// The body's transform, from `body_offset`.
    hb: Transform,
    settings: &'a PlacementSettings,
    /// `sqrt(lambda)`, the weight of the joint rows.
    sqrt_l: f64,
}

impl Objective<'_> {
    /// The skull pose `y`, the residual `r` and its Jacobian `A = dr/dq` at `q`.
    fn build(&self, q: &Coordinates) -> (Pose, SVector<f64, 11>, SMatrix<f64, 11, 5>) {
        let (model, settings) = (self.model, self.settings);
        let (y, j) = skull_in_device_from(model, &self.hb, q);
        let r = residual(model, self.target, &y, q, settings);
        let mut a = SMatrix::<f64, 11, 5>::zeros();
        for row in 0..6 {
            for col in 0..5 {
                a[(row, col)] = settings.weighted(row, -j[(row, col)]);
            }
        }
        for k in 0..5 {
            a[(6 + k, k)] = self.sqrt_l * model.stiffness[k];
        }
        (y, r, a)
    }

    /// How far the computed cost can be off by round-off, so that a smaller cost change says
    /// nothing about a step: each weighted pose row carries the round-off of the pose it
    /// weighs, a few eps of the size of what it is computed from (pi for an angle; for a
    /// translation the skull's distance from the device origin, ~0.2 m, not the translation
    /// error itself), and changes the cost by `2 |r_i|` times that (16 eps per row, a bound:
    /// measured about 1/10 of it).
    fn cost_noise(&self, y: &Pose, r: &SVector<f64, 11>) -> f64 {
        let reach = self.target.fixed_rows::<3>(3).norm() + y.fixed_rows::<3>(3).norm();
        (0..6)
            .map(|row| {
                let size = if row < 3 { std::f64::consts::PI } else { reach };
                2.0 * r[row].abs() * 16.0 * f64::EPSILON * self.settings.weighted(row, size).abs()
            })
            .sum::<f64>()
    }

    /// The exact Hessian of half the objective, d(A^T r)/dq, by central differences
    /// (h = 1e-7) of the analytic gradient.
    fn newton_hessian(&self, q: &Coordinates) -> Matrix5<f64> {
        let h = 1e-7;
        let mut hm = Matrix5::<f64>::zeros();
        for i in 0..5 {
            let mut qp = *q;
            let mut qm = *q;
            qp[i] += h;
            qm[i] -= h;
            let (_, rp, ap) = self.build(&qp);
            let (_, rm, am) = self.build(&qm);
            hm.set_column(
                i,
                &((ap.transpose() * rp - am.transpose() * rm) / (2.0 * h)),
            );
        }
        0.5 * (hm + hm.transpose())
    }
}

fn finish(q: Coordinates, y: Pose, target: &Pose, cost: f64, iterations: usize) -> Placed {
    let mut error = target - y;
    for i in 0..3 {
        error[i] = wrap(error[i]);
    }
    Placed {
        q,
        pose: y,
        error,
        cost,
        iterations,
    }
}

/// The device centre used as the reference: the skull's pose at `q = 0` with no body offset.
pub fn device_centre(model: &HeadNeck) -> Pose {
    skull_in_device(model, &Pose::zeros(), &Coordinates::zeros()).0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::central;

    #[test]
    fn without_offset_the_head_stays_at_the_centre() {
        let m = HeadNeck::thesis();
        let r = device_centre(&m);
        let p = place_head(
            &m,
            &r,
            &Pose::zeros(),
            &Coordinates::zeros(),
            &Default::default(),
        )
        .unwrap();
        assert!(p.q.norm() < 1e-15 && p.cost < 1e-30);
    }

    #[test]
    fn body_offset_is_compensated_by_the_neck_at_a_stationary_cost() {
        // Eq. (7-39)-sized offset: 1 deg about z (AP), 5 mm LR, 5 mm CC.
        let m = HeadNeck::thesis();
        let r = device_centre(&m);
        let off = Pose::new(0.0, 0.0, 1f64.to_radians(), 0.005, 0.005, 0.0);
        let s = PlacementSettings::default();
        let p = place_head(&m, &r, &off, &Coordinates::zeros(), &s).unwrap();
        eprintln!(
            "placed q = {:?}, error {:?}, iterations {}",
            p.q.as_slice(),
            p.error.as_slice(),
            p.iterations
        );
        // Expected: a stationary point of the objective (central differences, h = 1e-7).
        let h = 1e-7;
        for i in 0..5 {
            let g = central(&p.q, i, h, |q| placement_cost(&m, &r, &off, q, &s));
            assert!(g.abs() < 1e-5, "d cost / d q{} = {g}", i + 1);
        }
        // The LR offset is mostly taken out by the neck translation q1. (The CC offset has no
        // joint of its own; with the default weights the optimum trades some extension q5 for
        // a smaller CC error.)
        assert!(p.error[3].abs() < 0.5e-3, "LR error {}", p.error[3]);
        assert!(
            placement_cost(&m, &r, &off, &p.q, &s)
                < placement_cost(&m, &r, &off, &Coordinates::zeros(), &s)
        );
    }

    #[test]
    fn large_offset_converges_to_a_stationary_cost() {
        // A draw of the doubled-offset scenario (Fig. 7-6b: SD 2 deg and 5 mm on every axis)
        // that Gauss-Newton alone did not finish in 100 iterations (the optimum keeps a large
        // residual: 3 deg about y, 11 mm AP). Expected: a stationary point of the objective
        // (central differences, h = 1e-7, relative to the objective) in few iterations.
        let m = HeadNeck::thesis();
        let r = device_centre(&m);
        let off = Pose::new(0.015085, 0.053106, 0.003146, -0.004578, -0.009450, 0.011052);
        let s = PlacementSettings::default();
        let p = place_head(&m, &r, &off, &Coordinates::zeros(), &s).unwrap();
        let cost = placement_cost(&m, &r, &off, &p.q, &s);
        eprintln!("{} iterations, cost {cost}", p.iterations);
        assert!(p.iterations < 30);
        let h = 1e-7;
        for i in 0..5 {
            let g = central(&p.q, i, h, |q| placement_cost(&m, &r, &off, q, &s));
            assert!(g.abs() < 1e-5 * (1.0 + cost), "d cost / d q{} = {g}", i + 1);
        }
    }

    #[test]
    fn without_the_cc_location_a_cc_offset_leaves_the_head_with_the_body() {
        // Analytic: with CcPlacement::Free a pure CC body offset changes only the skull's CC
        // location, which is not weighted, so q = 0 has zero cost and is the placement. With
        // the CC location weighted the chain nods the head (q5) to bring the CoG back along
        // CC (docs/cc_offset.md: 0.9 deg per mm).
        let m = HeadNeck::thesis();
        let r = device_centre(&m);
        let off = Pose::new(0.0, 0.0, 0.0, 0.0, 0.002, 0.0);
        let free = PlacementSettings {
            cc: CcPlacement::Free,
            ..Default::default()
        };
        let p = place_head(&m, &r, &off, &Coordinates::zeros(), &free).unwrap();
        assert!(p.q.amax() < 1e-15 && p.cost < 1e-30, "{:?}", p.q);
        assert!((p.error[4] + 0.002).abs() < 1e-15);
        let weighted = PlacementSettings::default();
        let p = place_head(&m, &r, &off, &Coordinates::zeros(), &weighted).unwrap();
        eprintln!("weighted: q5 = {:.3} deg for 2 mm", p.q[4].to_degrees());
        assert!(p.q[4].to_degrees().abs() > 1.0);
        // The other components are still placed: an LR offset is taken out by q1 as in
        // `body_offset_is_compensated_by_the_neck_at_a_stationary_cost`.
        let off = Pose::new(0.0, 0.0, 1f64.to_radians(), 0.005, 0.005, 0.0);
        let p = place_head(&m, &r, &off, &Coordinates::zeros(), &free).unwrap();
        assert!(p.error[3].abs() < 0.5e-3, "LR error {}", p.error[3]);
    }

    #[test]
    fn a_warm_start_converges_to_the_same_placement() {
        // The placement at a body offset 1e-6 from one already solved, started from that
        // solution (as `patient` re-places the head for a difference quotient) and from
        // q = 0. Expected: the same minimum. Near it the cost changes by less than its
        // round-off, and steps shrunk by the damping after rejections once ended the search
        // early as "converged" (with the step test alone: 3.9e-9 apart here, with the CC
        // location weighted; in `patient`'s body Jacobian test, a difference quotient off by
        // 3e-6 relative with it free). Both weightings checked.
        let m = HeadNeck::thesis();
        let r = device_centre(&m);
        let body = Pose::new(0.0, 0.0, 0.01, 0.001, -0.001, 0.0);
        for cc in [CcPlacement::Weighted, CcPlacement::Free] {
            let s = PlacementSettings {
                cc,
                ..Default::default()
            };
            let q0 = place_head(&m, &r, &body, &Coordinates::zeros(), &s)
                .unwrap()
                .q;
            let mut worst: f64 = 0.0;
            for j in 0..6 {
                for h in [1e-6, -1e-6] {
                    let mut b = body;
                    b[j] += h;
                    let warm = place_head(&m, &r, &b, &q0, &s).unwrap().q;
                    let cold = place_head(&m, &r, &b, &Coordinates::zeros(), &s).unwrap().q;
                    worst = worst.max((warm - cold).amax());
                }
            }
            eprintln!("{cc:?}: warm vs cold start, largest difference {worst:e}");
            assert!(worst < 1e-13, "{cc:?}: {worst:e}");
        }
    }

    #[test]
    fn device_pose_jacobian_matches_differences() {
        let m = HeadNeck::thesis();
        let off = Pose::new(0.02, -0.01, 0.03, 0.005, 0.002, -0.004);
        let q = Coordinates::new(0.003, -0.002, 0.05, -0.04, 0.1);
        let (_, j) = skull_in_device(&m, &off, &q);
        let h = 1e-6;
        for i in 0..5 {
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            let d =
                (skull_in_device(&m, &off, &qp).0 - skull_in_device(&m, &off, &qm).0) / (2.0 * h);
            assert!((j.column(i) - d).amax() < 1e-8);
        }
    }
}
