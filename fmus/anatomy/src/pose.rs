//! Poses: the map `h` from a rigid transform to the pose vector `y = [alpha beta gamma x y z]`
//! (Eqs. 6-8..6-11), its inverse `h^-1`, the pose sum of Eq. (7-3) and the map between the
//! angular velocity and the rates of the angles (needed for the pose-vector Jacobian).
//!
//! # Convention
//! Tait-Bryan angles, rotation order 'XYZ', active and extrinsic (Section 6-2-1): the body is
//! first rotated by `alpha` about the fixed x-axis, then by `beta` about the fixed y-axis, then
//! by `gamma` about the fixed z-axis, so `R = Rz(gamma) Ry(beta) Rx(alpha)`.
//!
//! Note: the thesis' Eq. (6-10) (`beta = asin(R13)`, `alpha` from `R33`, `gamma` from `R11`) is
//! the extraction for `R = Rx Ry Rz` (intrinsic XYZ), which contradicts the words "extrinsic" in
//! the same section; it also loses the signs of `alpha` and `gamma` (acos). We follow the stated
//! convention (extrinsic XYZ, shared with the couch and X-ray crates) and extract with `atan2`.
//! The two conventions agree to first order, so for the small angles of this application the
//! difference is second order (< 0.01 deg for 1 deg rotations).
//!
//! `h` is invertible for `|beta| < 90 deg` (gimbal lock at `|beta| = 90 deg`, Section 6-2-1);
//! `alpha` and `gamma` are returned in `(-180, 180] deg`.

use nalgebra::{IsometryMatrix3, Matrix3, Matrix4, Rotation3, Translation3, Vector3};

/// A pose `[alpha, beta, gamma, x, y, z]` in rad and m (Eq. 6-8, frame of Fig. 6-2).
pub use common::Pose;

/// A rigid transform `H` (Eq. 6-6) with its rotation stored as a matrix.
pub type Transform = IsometryMatrix3<f64>;

/// Skew-symmetric matrix `a~` with `a~ b = a x b` (Section 6-2-1).
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Inverse of [`skew`]: the vector of the skew-symmetric part of `m`.
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    0.5 * Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    )
}

/// Rotation `R = Rz(gamma) Ry(beta) Rx(alpha)` of the angles `[alpha, beta, gamma]`.
pub fn rotation_from_angles(angles: &Vector3<f64>) -> Rotation3<f64> {
    let (sa, ca) = angles.x.sin_cos();
    let (sb, cb) = angles.y.sin_cos();
    let (sg, cg) = angles.z.sin_cos();
    Rotation3::from_matrix_unchecked(Matrix3::new(
        cg * cb,
        cg * sb * sa - sg * ca,
        cg * sb * ca + sg * sa,
        sg * cb,
        sg * sb * sa + cg * ca,
        sg * sb * ca - cg * sa,
        -sb,
        cb * sa,
        cb * ca,
    ))
}

/// Angles `[alpha, beta, gamma]` of a rotation matrix (Eq. 6-10, with `atan2`; see the module
/// note). Valid for `|beta| < 90 deg`.
pub fn angles_from_rotation(r: &Matrix3<f64>) -> Vector3<f64> {
    let alpha = r[(2, 1)].atan2(r[(2, 2)]);
    let beta = (-r[(2, 0)]).atan2((r[(0, 0)] * r[(0, 0)] + r[(1, 0)] * r[(1, 0)]).sqrt());
    let gamma = r[(1, 0)].atan2(r[(0, 0)]);
    Vector3::new(alpha, beta, gamma)
}

/// `h`: transform to pose (Eqs. 6-9..6-11).
pub fn pose_from_transform(h: &Transform) -> Pose {
    let a = angles_from_rotation(h.rotation.matrix());
    let p = h.translation.vector;
    Pose::new(a.x, a.y, a.z, p.x, p.y, p.z)
}

/// `h^-1`: pose to transform.
pub fn transform_from_pose(y: &Pose) -> Transform {
    let r = rotation_from_angles(&y.fixed_rows::<3>(0).into_owned());
    Transform::from_parts(Translation3::new(y[3], y[4], y[5]), r)
}

/// `h` for a homogeneous matrix (Eq. 6-6). The matrix is assumed rigid; it is not checked.
pub fn pose_from_matrix(m: &Matrix4<f64>) -> Pose {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let a = angles_from_rotation(&r);
    Pose::new(a.x, a.y, a.z, m[(0, 3)], m[(1, 3)], m[(2, 3)])
}

/// `h^-1` as a homogeneous matrix (Eq. 6-6).
pub fn matrix_from_pose(y: &Pose) -> Matrix4<f64> {
    transform_from_pose(y).to_homogeneous()
}

/// Sum of two poses, `p1 + p2 = h(h^-1(p1) h^-1(p2))` (Eq. 7-3). Not commutative.
pub fn compose(p1: &Pose, p2: &Pose) -> Pose {
    pose_from_transform(&(transform_from_pose(p1) * transform_from_pose(p2)))
}

/// The matrix `E(alpha, beta, gamma)` with `omega = E [alpha', beta', gamma']`: the angular
/// velocity (fixed frame) of a body whose angles change at the given rates.
/// Columns: `Rz Ry x`, `Rz y`, `z` (the extrinsic axes after the later rotations).
pub fn angular_velocity_map(angles: &Vector3<f64>) -> Matrix3<f64> {
    let (sb, cb) = angles.y.sin_cos();
    let (sg, cg) = angles.z.sin_cos();
    Matrix3::new(cg * cb, -sg, 0.0, sg * cb, cg, 0.0, -sb, 0.0, 1.0)
}

/// `E^-1`: the rates of the angles from the angular velocity. Singular at `|beta| = 90 deg`
/// (returns non-finite entries there).
pub fn angle_rate_map(angles: &Vector3<f64>) -> Matrix3<f64> {
    // Rz^T omega = alpha' [cb, 0, -sb] + beta' y + gamma' z, solved row by row.
    let (sb, cb) = angles.y.sin_cos();
    let (sg, cg) = angles.z.sin_cos();
    let rz_t = Matrix3::new(cg, sg, 0.0, -sg, cg, 0.0, 0.0, 0.0, 1.0);
    let s = Matrix3::new(1.0 / cb, 0.0, 0.0, 0.0, 1.0, 0.0, sb / cb, 0.0, 1.0);
    s * rz_t
}

/// Rotation vector (axis times angle, rad) of a rotation matrix: the log map. Used for
/// orientation errors in the inverse kinematics.
pub fn rotation_vector(r: &Matrix3<f64>) -> Vector3<f64> {
    Rotation3::from_matrix_unchecked(*r).scaled_axis()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn rotation_is_extrinsic_xyz() {
        // Independent construction: nalgebra's axis-angle rotations composed as
        // "first x, then y, then z about the fixed axes" = Rz * Ry * Rx.
        let a = Vector3::new(0.3, -0.5, 1.1);
        let expected = Rotation3::from_axis_angle(&Vector3::z_axis(), a.z)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), a.y)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), a.x);
        let r = rotation_from_angles(&a);
        assert!((r.matrix() - expected.matrix()).abs().max() < 1e-15);
    }

    #[test]
    fn h_and_its_inverse_round_trip_for_beta_below_90_deg() {
        for &(a, b, g) in &[
            (0.1, 0.2, 0.3),
            (-3.0, 1.5, 2.9),
            (2.5, -1.55, -3.1),
            (0.0, 0.0, 0.0),
        ] {
            let y = Pose::new(a, b, g, 0.01, -0.2, 0.3);
            let back = pose_from_transform(&transform_from_pose(&y));
            assert!((back - y).abs().max() < 1e-12, "{y:?} -> {back:?}");
            let back_m = pose_from_matrix(&matrix_from_pose(&y));
            assert!((back_m - y).abs().max() < 1e-12);
        }
    }

    #[test]
    fn composition_is_the_product_of_transforms_and_not_commutative() {
        let p1 = Pose::new(0.1, 0.0, 0.0, 0.0, 0.0, 0.0);
        let p2 = Pose::new(0.0, 0.0, 0.0, 0.0, 1.0, 0.0);
        // Rotating by 0.1 rad about x after translating 1 m along y moves the point to
        // (0, cos 0.1, sin 0.1): Eq. (7-3) with h^-1(p1) applied last.
        let p = compose(&p1, &p2);
        assert!(close(p[4], 0.1f64.cos(), 1e-15) && close(p[5], 0.1f64.sin(), 1e-15));
        let q = compose(&p2, &p1);
        assert!(close(q[4], 1.0, 1e-15) && close(q[5], 0.0, 1e-15));
    }

    #[test]
    fn angle_rate_map_inverts_the_angular_velocity_map_and_matches_differences() {
        let a = Vector3::new(0.4, -0.7, 2.0);
        let e = angular_velocity_map(&a);
        let ei = angle_rate_map(&a);
        assert!((e * ei - Matrix3::identity()).abs().max() < 1e-14);
        // Finite differences: omega~ = R' R^T for R(a + t e_k).
        let h = 1e-6;
        for k in 0..3 {
            let mut ap = a;
            let mut am = a;
            ap[k] += h;
            am[k] -= h;
            let dr = (rotation_from_angles(&ap).matrix() - rotation_from_angles(&am).matrix())
                / (2.0 * h);
            let w = vee(&(dr * rotation_from_angles(&a).matrix().transpose()));
            assert!((w - e.column(k)).abs().max() < 1e-9, "column {k}");
        }
    }
}
