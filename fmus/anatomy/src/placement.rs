//! Placing the head inside the device by inverse kinematics after a body offset (Section
//! 6-2-2, Eq. 6-20; Section 7-5-1a):
//!
//! `q* = argmin_q || L^-1 (r - c(q)) ||^2 + lambda || K q ||^2`
//!
//! where `r` is the reference pose of the skull in the device (its centre), `c(q)` the skull's
//! pose in the device frame for the given body offset (`c = p^b + c_skull(q)`, Eq. 7-3), `L` a
//! diagonal weighting of the pose components (location heavier than orientation) and `K` the
//! joint stiffness (Eq. 6-28) against unnatural solutions.
//!
//! The residual is in pose-vector coordinates, so its Jacobian uses the pose-vector Jacobian
//! (Euler-angle rates in the angular rows, [`crate::chain::ChainState::pose_jacobian`]), not the
//! geometric one. Solved by Levenberg-Marquardt on the stacked residual
//! `[L^-1 (r - c(q)); sqrt(lambda) K q]`, with the exact Hessian (central differences of the
//! analytic gradient) in place of Gauss-Newton's `A^T A` once Gauss-Newton slows down: with a
//! large body offset the five joints cannot bring the skull to the centre, the optimum keeps a
//! residual, and Gauss-Newton then converges only linearly (the "did not converge in 100
//! iterations" of the doubled-offset scenario).

use crate::neck::{Coordinates, HeadNeck, Roi};
use crate::pose::{angle_rate_map, pose_from_transform, transform_from_pose, Pose, Transform};
use nalgebra::{Matrix5, SMatrix, SVector, Vector5};

/// Settings of the head placement. Defaults: `L = diag(2 deg x3, 1 mm x3)` (a 2 deg rotation
/// error costs as much as a 1 mm translation error; the thesis only says location is
/// weighted heavier, Section 6-2-2), `lambda = 1 N^-2` (a 1 N joint spring load costs as much
/// as `L`'s unit error), 100 iterations, tolerance `1e-12` on the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacementSettings {
    /// Diagonal of `L` (rad, rad, rad, m, m, m).
    pub scale: Pose,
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
            lambda: 1.0,
            max_iterations: 100,
            tolerance: 1e-12,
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
    r.fixed_rows_mut::<6>(0)
        .copy_from(&e.component_div(&settings.scale));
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
    let sqrt_l = settings.lambda.sqrt();
    let hb = transform_from_pose(body_offset);
    let build = |q: &Coordinates| {
        let (y, j) = skull_in_device_from(model, &hb, q);
        let r = residual(model, target, &y, q, settings);
        let mut a = SMatrix::<f64, 11, 5>::zeros();
        for row in 0..6 {
            for col in 0..5 {
                a[(row, col)] = -j[(row, col)] / settings.scale[row];
            }
        }
        for k in 0..5 {
            a[(6 + k, k)] = sqrt_l * model.stiffness[k];
        }
        (y, r, a)
    };
    // The exact Hessian of half the objective, d(A^T r)/dq, by central differences
    // (h = 1e-7) of the analytic gradient.
    let newton_hessian = |q: &Coordinates| {
        let h = 1e-7;
        let mut hm = Matrix5::<f64>::zeros();
        for i in 0..5 {
            let mut qp = *q;
            let mut qm = *q;
            qp[i] += h;
            qm[i] -= h;
            let (_, rp, ap) = build(&qp);
            let (_, rm, am) = build(&qm);
            hm.set_column(
                i,
                &((ap.transpose() * rp - am.transpose() * rm) / (2.0 * h)),
            );
        }
        0.5 * (hm + hm.transpose())
    };
    let mut q = *q0;
    let (mut y, mut r, mut a) = build(&q);
    let mut mu = 1e-6;
    let mut newton = false;
    for it in 0..settings.max_iterations {
        let n: Matrix5<f64> = a.transpose() * a;
        let g: Vector5<f64> = a.transpose() * r;
        let cost = r.norm_squared();
        let hess = if newton { newton_hessian(&q) } else { n };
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
                if rn.norm_squared() <= cost {
                    step = Some((dq, qn, yn, rn, an));
                    mu = (mu * 0.1).max(1e-15);
                    break;
                }
            }
            mu *= 10.0;
        }
        let Some((dq, qn, yn, rn, an)) = step else {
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
        if dq.norm() < settings.tolerance {
            return Ok(finish(q, y, target, r.norm_squared(), it + 1));
        }
    }
    Err(PlacementError::NoConvergence(settings.max_iterations))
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
            let mut qp = p.q;
            let mut qm = p.q;
            qp[i] += h;
            qm[i] -= h;
            let g = (placement_cost(&m, &r, &off, &qp, &s) - placement_cost(&m, &r, &off, &qm, &s))
                / (2.0 * h);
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
            let mut qp = p.q;
            let mut qm = p.q;
            qp[i] += h;
            qm[i] -= h;
            let g = (placement_cost(&m, &r, &off, &qp, &s) - placement_cost(&m, &r, &off, &qm, &s))
                / (2.0 * h);
            assert!(g.abs() < 1e-5 * (1.0 + cost), "d cost / d q{} = {g}", i + 1);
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
