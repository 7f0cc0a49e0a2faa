//! A serial chain of prismatic and revolute joints described by unit twists (Eq. 6-4), with
//! Brockett's product of exponentials (Eqs. 6-5, 6-7), the geometric Jacobian of a point
//! attached to any link (Eqs. 6-14, 6-15, 6-17, 6-18) and its Hessian (Eqs. 6-16, 6-19).
//!
//! Data flow: `q` -> [`Chain::forward`] -> [`ChainState`] (the transform of every link and the
//! current joint axes) -> positions, Jacobians and Hessians of points on any link. Links are
//! numbered `0..=N`: link 0 is the base, link `k` is moved by joints `1..=k` (0-based: joints
//! `0..k`). Points and frames are given by their *reference* coordinates, i.e. their place in
//! the base frame at `q = 0` (Eq. 6-5 with `H(q_0)` the reference transform).
//!
//! # Which Jacobian
//! The geometric Jacobian (as in the thesis) stacks the angular velocity of the link and the
//! velocity of the point, `[omega; p']`. It is what the potential energy needs (forces and
//! moments do work on `p'` and `omega`). The derivative of the pose *vector* (Euler angles) has
//! different angular rows, `E^-1 omega` ([`crate::pose::angle_rate_map`]); it is provided by
//! [`ChainState::pose_jacobian`] and is what a least-squares fit of pose vectors needs.

use crate::pose::{pose_from_transform, Pose, Transform};
use nalgebra::{Matrix3, Rotation3, SMatrix, Translation3, Vector3, Vector6};

/// A unit twist `T = [omega; v]` (Eq. 6-4): `omega = 0` and `|v| = 1` for a prismatic joint,
/// `|omega| = 1` and `v = u x omega` (with `u` a point on the axis) for a revolute joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Twist {
    pub omega: Vector3<f64>,
    pub v: Vector3<f64>,
}

impl Twist {
    /// Prismatic joint along `axis` (normalised).
    pub fn prismatic(axis: Vector3<f64>) -> Self {
        Twist {
            omega: Vector3::zeros(),
            v: axis.normalize(),
        }
    }

    /// Revolute joint about `axis` (normalised) through `point`: `v = u x omega` (Eq. 6-4).
    pub fn revolute(axis: Vector3<f64>, point: Vector3<f64>) -> Self {
        let omega = axis.normalize();
        Twist {
            omega,
            v: point.cross(&omega),
        }
    }

    /// True for a revolute joint (`omega != 0`).
    pub fn is_revolute(&self) -> bool {
        self.omega.norm_squared() > 0.0
    }

    /// The point of the rotation axis closest to the origin, `omega x v` (revolute only).
    pub fn axis_point(&self) -> Vector3<f64> {
        self.omega.cross(&self.v)
    }

    /// The twist exponential `e^{T theta}` (Eq. 6-7). Eq. (6-7) as printed puts the pitch term
    /// `omega^T v omega theta` inside the factor `(I - e^{omega~ theta})`; the standard form
    /// (Murray, Li and Sastry, Eq. 2.36) has it outside. Both agree for the zero-pitch
    /// revolute joints used here.
    pub fn exp(&self, theta: f64) -> Transform {
        if !self.is_revolute() {
            return Transform::from_parts(
                Translation3::from(self.v * theta),
                Rotation3::identity(),
            );
        }
        let w = skew(&self.omega);
        let (s, c) = theta.sin_cos();
        // Rodrigues' formula, I + s w~ + (1 - c) w~^2, with w~^2 = w w^T - I for the unit axis.
        let r = Matrix3::identity() * c + w * s + self.omega * self.omega.transpose() * (1.0 - c);
        let p = (Matrix3::identity() - r) * self.omega.cross(&self.v)
            + self.omega * self.omega.dot(&self.v) * theta;
        Transform::from_parts(Translation3::from(p), Rotation3::from_matrix_unchecked(r))
    }
}

fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    crate::pose::skew(a)
}

/// A serial chain of `N` joints.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain<const N: usize> {
    pub twists: [Twist; N],
}

/// The evaluated chain at one `q`: link transforms and the current joint axes.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainState<const N: usize> {
    /// `G_k = e^{T_1 q_1} ... e^{T_k q_k}` for `k = 1..=N` (stored at index `k - 1`). A point of
    /// link `k` with reference position `p0` is at `G_k p0`.
    pub motion: [Transform; N],
    /// Current direction of joint `i`: `a_i = R(G_{i-1}) omega_i` for a revolute joint (Eq. 6-16),
    /// `R(G_{i-1}) v_i` for a prismatic joint (Eq. 6-15).
    pub direction: [Vector3<f64>; N],
    /// Current point on the axis of joint `i` (revolute joints; zero for prismatic joints).
    pub axis_point: [Vector3<f64>; N],
    /// Joint kinds, copied from the chain.
    pub revolute: [bool; N],
}

impl<const N: usize> Chain<N> {
    /// Forward kinematics by Brockett's product of exponentials (Eq. 6-5).
    pub fn forward(&self, q: &SMatrix<f64, N, 1>) -> ChainState<N> {
        let mut motion = [Transform::identity(); N];
        let mut direction = [Vector3::zeros(); N];
        let mut axis_point = [Vector3::zeros(); N];
        let mut revolute = [false; N];
        let mut g = Transform::identity();
        for i in 0..N {
            let t = &self.twists[i];
            revolute[i] = t.is_revolute();
            if revolute[i] {
                direction[i] = g.rotation * t.omega;
                axis_point[i] = g.transform_point(&t.axis_point().into()).coords;
                g *= t.exp(q[i]);
            } else {
                // g e^{T q} = (R, p + R v q) for a pure translation: no rotation product.
                direction[i] = g.rotation * t.v;
                g.translation.vector += direction[i] * q[i];
            }
            motion[i] = g;
        }
        ChainState {
            motion,
            direction,
            axis_point,
            revolute,
        }
    }
}

/// The Hessian of a point (Eqs. 6-16, 6-19): `h[i][j] = d J_j / d q_i` for `i <= j`, mirrored
/// for `i > j`. Its lower three rows are the true second derivatives `d2 p / dq_i dq_j`
/// (symmetric). Its upper three rows are `d omega_j / d q_i` for `i <= j` as in Eq. (6-16); the
/// angular velocity is not the gradient of anything, so no symmetric second derivative exists
/// for them, and for `i > j` the true `d omega_j / d q_i` is zero (use
/// [`PointHessian::angular_derivative`] for that).
#[derive(Debug, Clone, PartialEq)]
pub struct PointHessian<const N: usize> {
    pub h: [[Vector6<f64>; N]; N],
}

impl<const N: usize> PointHessian<N> {
    /// `d2 p / dq_i dq_j` (symmetric).
    pub fn position(&self, i: usize, j: usize) -> Vector3<f64> {
        self.h[i][j].fixed_rows::<3>(3).into_owned()
    }

    /// `d omega_j / d q_i` (the derivative of column `j` of the angular rows), zero for
    /// `i >= j` since `a_j` only depends on the joints before it.
    pub fn angular_derivative(&self, i: usize, j: usize) -> Vector3<f64> {
        if i < j {
            self.h[i][j].fixed_rows::<3>(0).into_owned()
        } else {
            Vector3::zeros()
        }
    }
}

impl<const N: usize> ChainState<N> {
    /// Transform of link `k` (`0..=N`); link 0 is the base.
    pub fn link_motion(&self, k: usize) -> Transform {
        if k == 0 {
            Transform::identity()
        } else {
            self.motion[k - 1]
        }
    }

    /// Current position of a point of link `k` with reference position `p0`.
    pub fn point(&self, k: usize, p0: &Vector3<f64>) -> Vector3<f64> {
        self.link_motion(k).transform_point(&(*p0).into()).coords
    }

    /// Current transform of a frame of link `k` with reference transform `h0` (Eq. 6-5).
    pub fn frame(&self, k: usize, h0: &Transform) -> Transform {
        self.link_motion(k) * h0
    }

    /// Pose `c(q) = h(H(q))` of a frame of link `k` (Eq. 6-12).
    pub fn pose(&self, k: usize, h0: &Transform) -> Pose {
        pose_from_transform(&self.frame(k, h0))
    }

    /// Geometric Jacobian `[omega; p']` of the point at current position `p` on link `k`
    /// (Eq. 6-15; an offset point is handled by passing its own position, which is Eq. (6-18)).
    pub fn jacobian_at(&self, k: usize, p: &Vector3<f64>) -> SMatrix<f64, 6, N> {
        let mut j = SMatrix::<f64, 6, N>::zeros();
        for i in 0..k.min(N) {
            let d = self.direction[i];
            if self.revolute[i] {
                let v = d.cross(&(p - self.axis_point[i]));
                j.fixed_view_mut::<3, 1>(0, i).copy_from(&d);
                j.fixed_view_mut::<3, 1>(3, i).copy_from(&v);
            } else {
                j.fixed_view_mut::<3, 1>(3, i).copy_from(&d);
            }
        }
        j
    }

    /// Jacobian of a point offset by `b = R_e p_0` from the point whose Jacobian is `j`
    /// (Eqs. 6-17, 6-18): `J' = [I 0; -b~ I] J`.
    pub fn offset_jacobian(j: &SMatrix<f64, 6, N>, b: &Vector3<f64>) -> SMatrix<f64, 6, N> {
        let mut out = *j;
        let w = j.fixed_rows::<3>(0);
        let shift = -skew(b) * w;
        let v = j.fixed_rows::<3>(3) + shift;
        out.fixed_rows_mut::<3>(3).copy_from(&v);
        out
    }

    /// Geometric Jacobian of the point of link `k` with reference position `p0`.
    pub fn jacobian(&self, k: usize, p0: &Vector3<f64>) -> SMatrix<f64, 6, N> {
        self.jacobian_at(k, &self.point(k, p0))
    }

    /// Hessian of a point from its Jacobian (Eqs. 6-16, 6-19):
    /// `H_ij = diag(a_i~, a_i~) J_j` for `i <= j`, `H_ji = H_ij`; `a_i = 0` for prismatic joints.
    #[allow(clippy::needless_range_loop)] // h[i][jj] and h[jj][i] are written together
    pub fn hessian_from_jacobian(&self, j: &SMatrix<f64, 6, N>) -> PointHessian<N> {
        let mut h = [[Vector6::zeros(); N]; N];
        for i in 0..N {
            if !self.revolute[i] {
                continue; // a_i = 0: the whole row (and mirrored column) is zero.
            }
            let a = self.direction[i];
            for jj in i..N {
                let col = j.column(jj);
                let w: Vector3<f64> = col.fixed_rows::<3>(0).into_owned();
                let v: Vector3<f64> = col.fixed_rows::<3>(3).into_owned();
                let mut e = Vector6::zeros();
                e.fixed_rows_mut::<3>(0).copy_from(&a.cross(&w));
                e.fixed_rows_mut::<3>(3).copy_from(&a.cross(&v));
                h[i][jj] = e;
                h[jj][i] = e;
            }
        }
        PointHessian { h }
    }

    /// The position Hessian contracted with a vector, `sum_c w_c d2p_c / dq_i dq_j`
    /// `= w . (a_min(i,j) x v_max(i,j))` (Eqs. 6-16, 6-19), from the point's Jacobian: the fast
    /// path of [`ChainState::hessian_from_jacobian`] for potentials `w . p`.
    pub fn contracted_position_hessian(
        &self,
        j: &SMatrix<f64, 6, N>,
        w: &Vector3<f64>,
    ) -> SMatrix<f64, N, N> {
        let mut h = SMatrix::<f64, N, N>::zeros();
        for i in 0..N {
            if !self.revolute[i] {
                continue;
            }
            // w . (a_i x v) = v . (w x a_i)
            let wa = w.cross(&self.direction[i]);
            for jj in i..N {
                let v = j.fixed_view::<3, 1>(3, jj);
                let e = wa.x * v[0] + wa.y * v[1] + wa.z * v[2];
                h[(i, jj)] = e;
                h[(jj, i)] = e;
            }
        }
        h
    }

    /// Jacobian of the pose vector `d c / d q` of a frame of link `k` (reference transform
    /// `h0`): the angular rows are mapped from the angular velocity to the rates of the
    /// Tait-Bryan angles, `E^-1 J_omega` (valid for `|beta| < 90 deg`).
    pub fn pose_jacobian(&self, k: usize, h0: &Transform) -> SMatrix<f64, 6, N> {
        let f = self.frame(k, h0);
        let mut j = self.jacobian_at(k, &f.translation.vector);
        let y = pose_from_transform(&f);
        let e_inv = crate::pose::angle_rate_map(&y.fixed_rows::<3>(0).into_owned());
        let w = e_inv * j.fixed_rows::<3>(0);
        j.fixed_rows_mut::<3>(0).copy_from(&w);
        j
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn revolute_exponential_rotates_about_its_point() {
        // Analytic: rotating (1, 0, 0) by 90 deg about z through (0.5, 0, 0) gives (0.5, 0.5, 0).
        let t = Twist::revolute(Vector3::z(), Vector3::new(0.5, 0.0, 0.0));
        let p = t
            .exp(std::f64::consts::FRAC_PI_2)
            .transform_point(&Point3::new(1.0, 0.0, 0.0));
        assert!((p.coords - Vector3::new(0.5, 0.5, 0.0)).norm() < 1e-15);
        assert!((t.axis_point() - Vector3::new(0.5, 0.0, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn offset_jacobian_is_the_jacobian_of_the_offset_point() {
        // Eq. (6-18) against Eq. (6-15) evaluated directly at the offset point.
        let chain = Chain {
            twists: [
                Twist::prismatic(Vector3::x()),
                Twist::revolute(Vector3::z(), Vector3::new(0.0, 0.1, 0.0)),
                Twist::revolute(Vector3::new(1.0, 1.0, 0.0), Vector3::new(0.0, 0.2, 0.05)),
            ],
        };
        let s = chain.forward(&Vector3::new(0.01, 0.3, -0.2));
        let p = s.point(3, &Vector3::new(0.0, 0.25, 0.0));
        let b = Vector3::new(0.03, 0.04, -0.02);
        let j = ChainState::offset_jacobian(&s.jacobian_at(3, &p), &b);
        assert!((j - s.jacobian_at(3, &(p + b))).amax() < 1e-15);
    }

    #[test]
    fn prismatic_exponential_translates() {
        let t = Twist::prismatic(Vector3::new(0.0, 0.0, 2.0));
        let g = t.exp(0.3);
        assert!((g.translation.vector - Vector3::new(0.0, 0.0, 0.3)).norm() < 1e-15);
    }
}
