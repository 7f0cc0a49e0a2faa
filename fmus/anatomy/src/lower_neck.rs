//! Vertebra C5 by stitching a lower-neck chain to the five-joint model (Section 6-2-2, "Neck
//! trunk", Fig. 6-3): five spherical joints (15 coordinates `theta`) from T1 to the C3-C2 joint,
//! found by regularised inverse kinematics so that C3 meets the standard model's C3-C2 frame.
//! `q` stays five-dimensional; C5 is a pure output with a numerical Jacobian. Derivation and
//! choices (spacing, lordotic arc, target, weights): `docs/anatomy.md`.

use crate::chain::{Chain, Twist};
use crate::neck::{Coordinates, HeadNeck, Jacobian, Link, C3_C2_POINT};
use crate::pose::{pose_from_transform, skew, Pose, Transform};
use nalgebra::{Matrix3, SMatrix, SVector, Translation3, Vector3};

/// Number of lower-neck coordinates.
pub const DOF: usize = 15;
/// Anterior bow of the lower neck at mid-height (cervical lordosis; assumption).
pub const LORDOSIS: f64 = 0.006;
/// Lower-neck coordinates `theta` (rad).
pub type Angles = SVector<f64, DOF>;

/// The lower-neck chain and its stitching settings.
#[derive(Debug, Clone, PartialEq)]
pub struct LowerNeck {
    pub chain: Chain<DOF>,
    /// C5's reference frame (on link 9).
    pub c5: Transform,
    /// C3's reference frame at the top (link 15), at the C3-C2 point.
    pub top: Transform,
    /// Orientation and position weights (standard deviations, rad and m).
    pub sigma: (f64, f64),
    /// Regularisation `lambda` (`K = I_15`).
    pub lambda: f64,
}

impl Default for LowerNeck {
    fn default() -> Self {
        Self::thesis()
    }
}

/// The stitched lower neck.
#[derive(Debug, Clone, PartialEq)]
pub struct Stitch {
    pub theta: Angles,
    /// Pose of C5 in the body frame.
    pub c5_pose: Pose,
    /// Rotation mismatch (rad, rotation vector of `R_t R^T`) and position mismatch (m) at C3.
    pub rotation_mismatch: f64,
    pub position_mismatch: f64,
    pub iterations: usize,
}

/// Why the stitch failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StitchError {
    #[error("q is not finite")]
    NotFinite,
    #[error("the lower neck could not be stitched in {0} iterations")]
    NoConvergence(usize),
}

impl LowerNeck {
    /// The model of the module note.
    pub fn thesis() -> Self {
        let h = C3_C2_POINT.y / 5.0;
        let bow = |y: f64| LORDOSIS * (std::f64::consts::PI * y / C3_C2_POINT.y).sin();
        let mut twists = [Twist::prismatic(Vector3::x()); DOF];
        for j in 0..5 {
            let y = j as f64 * h;
            let p = Vector3::new(0.0, y, bow(y));
            twists[3 * j] = Twist::revolute(Vector3::x(), p);
            twists[3 * j + 1] = Twist::revolute(Vector3::y(), p);
            twists[3 * j + 2] = Twist::revolute(Vector3::z(), p);
        }
        let at =
            |y: f64| Transform::from_parts(Translation3::new(0.0, y, bow(y)), Default::default());
        LowerNeck {
            chain: Chain { twists },
            c5: at(2.5 * h),
            top: at(C3_C2_POINT.y),
            sigma: (0.05f64.to_radians(), 0.05e-3),
            lambda: 1e-2,
        }
    }

    /// The C3-C2 joint frame of the standard model at `q` (the stitching target).
    pub fn target(&self, model: &HeadNeck, q: &Coordinates) -> Transform {
        let s = model.forward(q);
        s.frame(Link::C2.index(), &self.top)
    }

    /// Stacked residual `[chordal rotation / (sigma_r sqrt 2); position / sigma_p; sqrt(lambda) theta]`
    /// and its Jacobian.
    fn residual(&self, t: &Transform, theta: &Angles) -> (SVector<f64, 27>, SMatrix<f64, 27, DOF>) {
        let s = self.chain.forward(theta);
        let f = s.frame(DOF, &self.top);
        let j = s.jacobian_at(DOF, &f.translation.vector);
        let (sr, sp) = self.sigma;
        let wr = 1.0 / (sr * std::f64::consts::SQRT_2);
        let wp = 1.0 / sp;
        let sl = self.lambda.sqrt();
        let mut r = SVector::<f64, 27>::zeros();
        let mut a = SMatrix::<f64, 27, DOF>::zeros();
        let dr: Matrix3<f64> = f.rotation.matrix() - t.rotation.matrix();
        for c in 0..3 {
            for rr in 0..3 {
                r[3 * c + rr] = wr * dr[(rr, c)];
            }
        }
        let dp = f.translation.vector - t.translation.vector;
        r.fixed_rows_mut::<3>(9).copy_from(&(wp * dp));
        r.fixed_rows_mut::<DOF>(12).copy_from(&(sl * theta));
        for i in 0..DOF {
            let w: Vector3<f64> = j.fixed_view::<3, 1>(0, i).into_owned();
            let d = skew(&w) * f.rotation.matrix();
            for c in 0..3 {
                for rr in 0..3 {
                    a[(3 * c + rr, i)] = wr * d[(rr, c)];
                }
            }
            for k in 0..3 {
                a[(9 + k, i)] = wp * j[(3 + k, i)];
            }
            a[(12 + i, i)] = sl;
        }
        (r, a)
    }

    /// The stitching objective at `theta` for the standard model at `q`.
    pub fn cost(&self, model: &HeadNeck, q: &Coordinates, theta: &Angles) -> f64 {
        self.residual(&self.target(model, q), theta)
            .0
            .norm_squared()
    }

    /// `d(A^T r)/d theta`, the exact Hessian of half the objective, by central differences
    /// (`h = 1e-7`) of the analytic gradient `A^T r`.
    fn newton_hessian(&self, t: &Transform, theta: &Angles) -> SMatrix<f64, DOF, DOF> {
        let h = 1e-7;
        let mut hm = SMatrix::<f64, DOF, DOF>::zeros();
        for i in 0..DOF {
            let mut tp = *theta;
            let mut tm = *theta;
            tp[i] += h;
            tm[i] -= h;
            let (rp, ap) = self.residual(t, &tp);
            let (rm, am) = self.residual(t, &tm);
            hm.set_column(
                i,
                &((ap.transpose() * rp - am.transpose() * rm) / (2.0 * h)),
            );
        }
        0.5 * (hm + hm.transpose())
    }

    /// Stitch the lower neck to the model at `q` from `start` (or zero): Gauss-Newton with
    /// Marquardt damping, switched to Newton's method (the exact Hessian,
    /// [`LowerNeck::newton_hessian`], with the same damping) once Gauss-Newton slows down.
    ///
    /// The switch matters when the target is out of the chain's reach (lateral or AP
    /// translations `q1`, `q2` of about 1 cm: the lower neck cannot stretch): the optimum then
    /// keeps a residual (a mismatch of about 0.1 mm, below the X-ray noise), and Gauss-Newton,
    /// which drops the residual's curvature, converges only linearly there (cost still
    /// creeping after 100 iterations, the "could not be stitched" failures of the thesis
    /// scenarios with the doubled body offset). Converged when the gradient of the objective is
    /// below `1e-9`, when no step lowers it any more (round-off), or when a step is below
    /// `1e-13` rad.
    pub fn stitch(
        &self,
        model: &HeadNeck,
        q: &Coordinates,
        start: Option<&Angles>,
    ) -> Result<Stitch, StitchError> {
        if !q.iter().all(|x| x.is_finite()) {
            return Err(StitchError::NotFinite);
        }
        let t = self.target(model, q);
        let mut theta = start.copied().unwrap_or_else(Angles::zeros);
        let (mut r, mut a) = self.residual(&t, &theta);
        let mut mu = 1e-9;
        let max_it = 200;
        let mut iterations = 0;
        let mut newton = false;
        loop {
            let n = a.transpose() * a;
            let g = a.transpose() * r;
            if g.amax() < 1e-9 {
                break;
            }
            if iterations >= max_it {
                return Err(StitchError::NoConvergence(max_it));
            }
            let cost = r.norm_squared();
            let hess = if newton {
                self.newton_hessian(&t, &theta)
            } else {
                n
            };
            let mut accepted = None;
            while mu < 1e12 {
                let mut d = hess;
                for i in 0..DOF {
                    d[(i, i)] += mu * n[(i, i)];
                }
                if let Some(c) = d.cholesky() {
                    let step = -c.solve(&g);
                    let tn = theta + step;
                    let (rn, an) = self.residual(&t, &tn);
                    if rn.norm_squared() <= cost {
                        accepted = Some((step, tn, rn, an));
                        mu = (mu * 0.1).max(1e-15);
                        break;
                    }
                }
                mu *= 10.0;
            }
            iterations += 1;
            let Some((step, tn, rn, an)) = accepted else {
                break; // no decrease possible: converged to machine precision
            };
            // Gauss-Newton gained less than 10 % of the cost: a residual problem, go Newton.
            newton |= cost - rn.norm_squared() < 0.1 * cost;
            theta = tn;
            r = rn;
            a = an;
            if step.amax() < 1e-13 {
                break;
            }
        }
        let s = self.chain.forward(&theta);
        let f = s.frame(DOF, &self.top);
        let rot =
            crate::pose::rotation_vector(&(t.rotation.matrix() * f.rotation.matrix().transpose()));
        Ok(Stitch {
            theta,
            c5_pose: pose_from_transform(&s.frame(9, &self.c5)),
            rotation_mismatch: rot.norm(),
            position_mismatch: (t.translation.vector - f.translation.vector).norm(),
            iterations,
        })
    }

    /// Pose-vector Jacobian of C5 with respect to `q`, by central differences (`h = 1e-6`) of
    /// warm-started stitches.
    pub fn c5_jacobian(&self, model: &HeadNeck, q: &Coordinates) -> Result<Jacobian, StitchError> {
        let base = self.stitch(model, q, None)?;
        let h = 1e-6;
        let mut j = Jacobian::zeros();
        for i in 0..5 {
            let mut qp = *q;
            let mut qm = *q;
            qp[i] += h;
            qm[i] -= h;
            let p = self.stitch(model, &qp, Some(&base.theta))?.c5_pose;
            let m = self.stitch(model, &qm, Some(&base.theta))?.c5_pose;
            j.set_column(i, &((p - m) / (2.0 * h)));
        }
        Ok(j)
    }
}

/// Pose and Jacobians of one ROI, whichever model carries it.
#[derive(Debug, Clone, PartialEq)]
pub struct RoiOutput {
    /// Pose in the body frame (Eq. 6-12).
    pub pose: Pose,
    /// Pose-vector Jacobian `d c / d q` (Euler-angle rates in the angular rows).
    pub pose_jacobian: Jacobian,
    /// Geometric Jacobian `[omega; p']` (Eq. 6-15), the `J_i` of Eq. (7-5).
    pub jacobian: Jacobian,
}

/// Pose and Jacobians of an ROI at `q`: analytic for body, C2 and skull; for C5 by the stitch
/// and central differences (its geometric Jacobian is mapped from the pose-vector one,
/// `omega = E(angles) d(angles)/dq`).
pub fn roi_output(
    model: &HeadNeck,
    lower: &LowerNeck,
    q: &Coordinates,
    roi: crate::neck::Roi,
) -> Result<RoiOutput, StitchError> {
    if !q.iter().all(|x| x.is_finite()) {
        return Err(StitchError::NotFinite);
    }
    let s = model.forward(q);
    if let Some(pose) = model.roi_pose(&s, roi) {
        return Ok(RoiOutput {
            pose,
            pose_jacobian: model.roi_pose_jacobian(&s, roi).expect("on the chain"),
            jacobian: model.roi_jacobian(&s, roi).expect("on the chain"),
        });
    }
    let st = lower.stitch(model, q, None)?;
    let pj = lower.c5_jacobian(model, q)?;
    let e = crate::pose::angular_velocity_map(&st.c5_pose.fixed_rows::<3>(0).into_owned());
    let mut j = pj;
    j.fixed_rows_mut::<3>(0)
        .copy_from(&(e * pj.fixed_rows::<3>(0)));
    Ok(RoiOutput {
        pose: st.c5_pose,
        pose_jacobian: pj,
        jacobian: j,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::central;

    #[test]
    fn at_rest_c5_is_on_the_spine() {
        let ln = LowerNeck::thesis();
        let st = ln
            .stitch(&HeadNeck::thesis(), &Coordinates::zeros(), None)
            .unwrap();
        assert!(st.theta.amax() < 1e-15);
        // 2.5 of 5 equal segments up to 79.6 mm (module note).
        assert!((st.c5_pose - Pose::new(0.0, 0.0, 0.0, 0.0, 0.0398, LORDOSIS)).amax() < 1e-15);
    }

    #[test]
    fn stitch_is_tight_and_stationary_and_c5_moves_with_the_neck() {
        let m = HeadNeck::thesis();
        let ln = LowerNeck::thesis();
        let q = Coordinates::new(0.004, -0.003, 3f64.to_radians(), 0.05, -0.08);
        let st = ln.stitch(&m, &q, None).unwrap();
        eprintln!(
            "stitch: {} iterations, mismatch {:.2e} rad, {:.2e} m; C5 {:?}",
            st.iterations,
            st.rotation_mismatch,
            st.position_mismatch,
            st.c5_pose.as_slice()
        );
        // Tight: mismatch well below the X-ray noise (0.3 deg, 0.4 mm, Table 3-1).
        assert!(st.rotation_mismatch < 0.01f64.to_radians());
        assert!(st.position_mismatch < 0.02e-3);
        // Stationary: central differences (h = 1e-7) of the objective vanish at theta*.
        let h = 1e-7;
        for i in 0..DOF {
            let g = central(&st.theta, i, h, |t| ln.cost(&m, &q, t));
            assert!(g.abs() < 1e-4, "d cost / d theta{i} = {g}");
        }
        // C5 sits between T1 and C3: part of the LR and AP translation and of the bending
        // (q1 = 4 mm, q2 = -3 mm, q3 = 3 deg).
        let c = st.c5_pose;
        assert!(c[3] > 0.0 && c[3] < q[0], "x {}", c[3]);
        assert!(
            c[5] - LORDOSIS < 0.0 && c[5] - LORDOSIS > q[1],
            "z {}",
            c[5]
        );
    }

    #[test]
    fn stitch_out_of_reach_converges_to_the_least_squares_optimum() {
        // A placed head of the doubled-offset scenario (Fig. 7-6b: SD 2 deg, 5 mm; q1 = 10 mm
        // LR): the C3-C2 point is out of the lower neck's reach, so the optimum keeps a
        // residual. Gauss-Newton alone stopped after 100 iterations with the cost still
        // creeping. Expected: a stationary point of the objective (central differences,
        // h = 1e-7, relative to the size of the objective) with a mismatch below the X-ray
        // noise (0.3 deg, 0.4 mm, Table 3-1); the C5 Jacobian then exists as well.
        let m = HeadNeck::thesis();
        let ln = LowerNeck::thesis();
        let q = Coordinates::new(0.0102, -0.00297, -0.01388, 0.0113, 0.05115);
        let st = ln.stitch(&m, &q, None).unwrap();
        let cost = ln.cost(&m, &q, &st.theta);
        eprintln!(
            "out of reach: {} iterations, cost {cost:.6}, mismatch {:.2e} rad, {:.2e} m",
            st.iterations, st.rotation_mismatch, st.position_mismatch
        );
        assert!(st.position_mismatch > 1e-5, "the target was reachable");
        assert!(st.rotation_mismatch < 0.3f64.to_radians() && st.position_mismatch < 0.4e-3);
        let h = 1e-7;
        for i in 0..DOF {
            let g = central(&st.theta, i, h, |t| ln.cost(&m, &q, t));
            assert!(g.abs() < 1e-4 * (1.0 + cost), "d cost / d theta{i} = {g}");
        }
        assert!(ln.c5_jacobian(&m, &q).is_ok());
    }

    #[test]
    fn roi_outputs_of_all_four_rois() {
        // The chain ROIs come out of the analytic path, C5 out of the stitch; the stacked
        // geometric Jacobian of all four has rank 5 (Eq. 7-10).
        let m = HeadNeck::thesis();
        let ln = LowerNeck::thesis();
        let q = Coordinates::new(0.001, -0.002, 0.01, 0.02, 0.03);
        let mut stacked = SMatrix::<f64, 24, 5>::zeros();
        for roi in crate::neck::Roi::ALL {
            let o = roi_output(&m, &ln, &q, roi).unwrap();
            stacked
                .fixed_rows_mut::<6>(6 * roi.index())
                .copy_from(&o.jacobian);
        }
        let sv = stacked.svd(false, false).singular_values;
        assert_eq!(sv.iter().filter(|x| **x > 1e-9 * sv.max()).count(), 5);
    }

    #[test]
    fn c5_jacobian_is_finite_and_does_not_see_the_upper_joints() {
        // C5 hangs below the C3-C2 joint: q4 and q5 (C2-C1, C1-skull) cannot move it.
        let m = HeadNeck::thesis();
        let ln = LowerNeck::thesis();
        let q = Coordinates::new(0.002, 0.001, 0.02, 0.1, -0.05);
        let j = ln.c5_jacobian(&m, &q).unwrap();
        assert!(j.column(3).amax() < 1e-8 && j.column(4).amax() < 1e-8);
        eprintln!("C5 pose Jacobian {j:.4}");
        for i in 0..3 {
            assert!(j.column(i).amax() > 0.1, "column {i}: {j}");
        }
    }
}
