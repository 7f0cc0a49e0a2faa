//! The head-neck model of Section 6-2-1: five joints (Table 6-4) between the body (vertebra
//! T1) and the skull, the joint stiffness of Eq. (6-28), the head's mass and centre of gravity
//! (Section 6-3-3), and the regions of interest (ROIs) attached to its links. Frame (Fig. 6-2):
//! x LR, y CC (+ cranial), z AP (+ anterior), origin at T1. The reading of Table 6-4, the links
//! and the CoG choice (Section 6-3-3 against Table 5-2): `docs/anatomy.md`.

use crate::chain::{Chain, ChainState, Twist};
use crate::pose::{Pose, Transform};
use nalgebra::{Matrix5, SMatrix, Translation3, Vector3, Vector5};
use serde::{Deserialize, Serialize};

/// Generalised coordinates `q = [x, z, lateral bending, axial rotation, extension]` in m, m,
/// rad, rad, rad (Table 6-4).
pub type Coordinates = Vector5<f64>;
/// A geometric Jacobian `[omega; p']` with respect to `q` (Eq. 6-14).
pub type Jacobian = SMatrix<f64, 6, 5>;

/// Links of the head-neck chain, numbered as in [`crate::chain`] (link `k` is moved by joints
/// `1..=k`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Link {
    /// Vertebra T1 and the trunk: the base, fixed to the couch.
    Body = 0,
    /// Massless slider between the two prismatic joints.
    Slider = 1,
    /// The lower neck (C7-C3), below the C3-C2 joint: moved by the translations q1, q2.
    LowerNeck = 2,
    /// Vertebra C2 (axis) and the upper neck above the C3-C2 joint.
    C2 = 3,
    /// Vertebra C1 (atlas).
    C1 = 4,
    /// The skull: the end-effector.
    Skull = 5,
}

impl Link {
    /// Link number in the chain.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Regions of interest (Section 7-5-2, Fig. 7-6): the one definition the X-ray imager and the
/// controller use too.
pub use common::Roi;

/// A set of ROIs (bit `i` = `Roi::ALL[i]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct RoiSet(pub u8);

impl RoiSet {
    /// The empty set.
    pub const EMPTY: RoiSet = RoiSet(0);
    /// All four ROIs.
    pub const ALL: RoiSet = RoiSet(0b1111);

    /// The set with `roi` added.
    pub fn with(self, roi: Roi) -> Self {
        RoiSet(self.0 | (1 << roi.index()))
    }
    /// True when `roi` is in the set.
    pub fn contains(self, roi: Roi) -> bool {
        self.0 & (1 << roi.index()) != 0
    }
    /// Number of ROIs in the set.
    pub fn len(self) -> usize {
        self.0.count_ones() as usize
    }
    /// True for the empty set.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }
    /// The members in the order of [`Roi::ALL`].
    pub fn iter(self) -> impl Iterator<Item = Roi> {
        Roi::ALL.into_iter().filter(move |r| self.contains(*r))
    }
}

impl FromIterator<Roi> for RoiSet {
    fn from_iter<I: IntoIterator<Item = Roi>>(iter: I) -> Self {
        iter.into_iter().fold(RoiSet::EMPTY, RoiSet::with)
    }
}

/// Lateral-bending (C3-C2) rotation point, Table 6-4 (see the module note).
pub const C3_C2_POINT: Vector3<f64> = Vector3::new(0.0, 0.0796, 0.0);
/// AP offset of the axial-rotation (C2-C1) axis, Table 6-4.
pub const C2_C1_AXIS_Z: f64 = 0.0139;
/// Extension-flexion (C1-skull) rotation point = occipital condyle, Table 6-4.
pub const C1_SKULL_POINT: Vector3<f64> = Vector3::new(0.0, 0.1235, 0.0148);
/// T1 to C2, `L1 = 113.0 mm` (Table 6-1).
pub const T1_TO_C2: f64 = 0.1130;
/// Head mass, 4.36 kg (Table 6-1, Section 6-3-3).
pub const HEAD_MASS: f64 = 4.36;
/// Gravitational acceleration, 9.81 m/s^2 (Section 6-3-3).
pub const GRAVITY: f64 = 9.81;
/// Centre of gravity offset from the occipital condyle, `[0 59.2 18.0] mm` (Section 6-3-3).
pub const COG_OFFSET: Vector3<f64> = Vector3::new(0.0, 0.0592, 0.0180);
/// Head breadth, 152 mm (Table 6-1).
pub const HEAD_BREADTH: f64 = 0.152;

/// Joint stiffness `diag(K)` of Eq. (6-28): N/m, N/m, N m/rad, N m/rad, N m/rad.
pub fn thesis_stiffness() -> Vector5<f64> {
    Vector5::new(87.49, 51.87, 1.06, 1.63, 0.68)
}

/// The head-neck model: chain, stiffness, mass and ROI frames.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadNeck {
    /// The five joints of Table 6-4.
    pub chain: Chain<5>,
    /// Diagonal of the joint stiffness `K` (Eq. 6-28).
    pub stiffness: Vector5<f64>,
    /// Head mass `m` in kg.
    pub head_mass: f64,
    /// Centre of gravity offset `p_off` from the occipital condyle (skull link, reference
    /// coordinates), in m.
    pub cog_offset: Vector3<f64>,
}

impl Default for HeadNeck {
    fn default() -> Self {
        Self::thesis()
    }
}

impl HeadNeck {
    /// The median male of Tables 6-1, 6-4 and Eq. (6-28).
    pub fn thesis() -> Self {
        HeadNeck {
            chain: Chain {
                twists: [
                    Twist::prismatic(Vector3::x()),
                    Twist::prismatic(Vector3::z()),
                    Twist::revolute(Vector3::z(), C3_C2_POINT),
                    Twist::revolute(Vector3::y(), Vector3::new(0.0, 0.0, C2_C1_AXIS_Z)),
                    Twist::revolute(Vector3::x(), C1_SKULL_POINT),
                ],
            },
            stiffness: thesis_stiffness(),
            head_mass: HEAD_MASS,
            cog_offset: COG_OFFSET,
        }
    }

    /// The stiffness matrix `K` (Eq. 6-28).
    pub fn stiffness_matrix(&self) -> Matrix5<f64> {
        Matrix5::from_diagonal(&self.stiffness)
    }

    /// Gravity on the head for a supine patient on a level couch, `f_g = [0 0 -m g]`
    /// (Eq. 6-36), in N.
    pub fn gravity_force(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, -self.head_mass * GRAVITY)
    }

    /// Centre of gravity of the head, reference coordinates (skull link).
    pub fn cog_reference(&self) -> Vector3<f64> {
        C1_SKULL_POINT + self.cog_offset
    }

    /// Forward kinematics (Eq. 6-5).
    pub fn forward(&self, q: &Coordinates) -> ChainState<5> {
        self.chain.forward(q)
    }

    /// Reference frame (at `q = 0`) and link of an ROI carried by the five-joint chain; `None`
    /// for C5, which lives on the lower-neck model ([`crate::lower_neck`]).
    /// * body: T1, the origin, identity rotation;
    /// * C2: the vertebral body of C2 at `(0, 112.14, 13.9) mm` (see the module note);
    /// * skull: the head's centre of gravity (the thesis' end-effector, caption of Table 6-4).
    pub fn roi_frame(&self, roi: Roi) -> Option<(Link, Transform)> {
        let at = |p: Vector3<f64>| Transform::from_parts(Translation3::from(p), Default::default());
        match roi {
            Roi::Body => Some((Link::Body, Transform::identity())),
            Roi::C2 => {
                let y = (T1_TO_C2 * T1_TO_C2 - C2_C1_AXIS_Z * C2_C1_AXIS_Z).sqrt();
                Some((Link::C2, at(Vector3::new(0.0, y, C2_C1_AXIS_Z))))
            }
            Roi::Skull => Some((Link::Skull, at(self.cog_reference()))),
            Roi::C5 => None,
        }
    }

    /// Pose `c_i(q)` of an ROI of the five-joint chain (Eq. 6-12); `None` for C5.
    pub fn roi_pose(&self, state: &ChainState<5>, roi: Roi) -> Option<Pose> {
        self.roi_frame(roi)
            .map(|(link, h0)| state.pose(link.index(), &h0))
    }

    /// Geometric Jacobian of an ROI (Eq. 6-15); `None` for C5.
    pub fn roi_jacobian(&self, state: &ChainState<5>, roi: Roi) -> Option<Jacobian> {
        self.roi_frame(roi).map(|(link, h0)| {
            state.jacobian_at(
                link.index(),
                &state.frame(link.index(), &h0).translation.vector,
            )
        })
    }

    /// Pose-vector Jacobian `d c_i / d q` of an ROI (Euler-angle rates in the angular rows);
    /// `None` for C5.
    pub fn roi_pose_jacobian(&self, state: &ChainState<5>, roi: Roi) -> Option<Jacobian> {
        self.roi_frame(roi)
            .map(|(link, h0)| state.pose_jacobian(link.index(), &h0))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::pose::vee;
    use nalgebra::Matrix3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Random configuration: +-20 mm translations, +-30 deg rotations.
    pub(crate) fn random_q(rng: &mut ChaCha8Rng) -> Coordinates {
        let t = 0.02;
        let r = 30f64.to_radians();
        Coordinates::new(
            rng.gen_range(-t..t),
            rng.gen_range(-t..t),
            rng.gen_range(-r..r),
            rng.gen_range(-r..r),
            rng.gen_range(-r..r),
        )
    }

    #[test]
    fn table_6_4_reading_reproduces_table_6_1_lengths() {
        // |u5| = L1 + L2 = 124.4 mm and |C2 - C1| = L2 = 11.4 mm (Table 6-1), to 0.1 mm.
        assert!((C1_SKULL_POINT.norm() - 0.1244).abs() < 1e-4);
        let m = HeadNeck::thesis();
        let (_, c2) = m.roi_frame(Roi::C2).unwrap();
        assert!(((c2.translation.vector - C1_SKULL_POINT).norm() - 0.0114).abs() < 1e-4);
        // The printed twists (Table 6-4) are reproduced from the rotation points.
        let t = &m.chain.twists;
        assert!((t[2].v - Vector3::new(0.0796, 0.0, 0.0)).norm() < 1e-15);
        assert!((t[3].v - Vector3::new(-0.0139, 0.0, 0.0)).norm() < 1e-15);
        assert!((t[4].v - Vector3::new(0.0, 0.0148, -0.1235)).norm() < 1e-15);
    }

    #[test]
    fn gravity_is_42_8_n() {
        // Section 6-3-3: F_g = 4.36 * 9.81 = 42.8 N.
        assert!((HeadNeck::thesis().gravity_force().norm() - 42.8).abs() < 0.05);
    }

    #[test]
    fn lateral_bending_moves_the_skull_about_the_c3_c2_point() {
        // Analytic: a rotation q3 about z through (0, 0.0796, 0) moves the occipital condyle
        // (0, 0.1235, 0.0148) to (-0.0439 sin q3, 0.0796 + 0.0439 cos q3, 0.0148).
        let m = HeadNeck::thesis();
        let q3 = 0.2;
        let s = m.forward(&Coordinates::new(0.0, 0.0, q3, 0.0, 0.0));
        let p = s.point(Link::Skull.index(), &C1_SKULL_POINT);
        let l = 0.1235 - 0.0796;
        let e = Vector3::new(-l * q3.sin(), 0.0796 + l * q3.cos(), 0.0148);
        assert!((p - e).norm() < 1e-15);
    }

    fn rot_fd(
        m: &HeadNeck,
        q: &Coordinates,
        k: usize,
        roi: Roi,
        h: f64,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let (link, h0) = m.roi_frame(roi).unwrap();
        let f = |qq: &Coordinates| m.forward(qq).frame(link.index(), &h0);
        let mut qp = *q;
        let mut qm = *q;
        qp[k] += h;
        qm[k] -= h;
        let (fp, fm, f0) = (f(&qp), f(&qm), f(q));
        let dr: Matrix3<f64> = (fp.rotation.matrix() - fm.rotation.matrix()) / (2.0 * h);
        let w = vee(&(dr * f0.rotation.matrix().transpose()));
        let v = (fp.translation.vector - fm.translation.vector) / (2.0 * h);
        (w, v)
    }

    #[test]
    fn jacobians_match_central_differences_at_100_random_configurations() {
        // Expected values: central finite differences (h = 1e-6) of the forward kinematics.
        let m = HeadNeck::thesis();
        let mut rng = ChaCha8Rng::seed_from_u64(61415);
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for _ in 0..100 {
            let q = random_q(&mut rng);
            let s = m.forward(&q);
            for roi in [Roi::Body, Roi::C2, Roi::Skull] {
                let j = m.roi_jacobian(&s, roi).unwrap();
                let jp = m.roi_pose_jacobian(&s, roi).unwrap();
                let (link, h0) = m.roi_frame(roi).unwrap();
                for k in 0..5 {
                    let (w, v) = rot_fd(&m, &q, k, roi, h);
                    let col = j.column(k);
                    worst = worst.max((col.fixed_rows::<3>(0) - w).abs().max());
                    worst = worst.max((col.fixed_rows::<3>(3) - v).abs().max());
                    // Pose vector: difference of the angles directly.
                    let mut qp = q;
                    let mut qm = q;
                    qp[k] += h;
                    qm[k] -= h;
                    let dy = (m.forward(&qp).pose(link.index(), &h0)
                        - m.forward(&qm).pose(link.index(), &h0))
                        / (2.0 * h);
                    worst = worst.max((jp.column(k) - dy).abs().max());
                }
            }
        }
        eprintln!("largest Jacobian deviation from central differences: {worst:e}");
        assert!(worst < 1e-7, "largest Jacobian deviation {worst:e}");
    }

    #[test]
    fn hessians_match_central_differences_of_the_jacobian_at_100_random_configurations() {
        // Expected: central differences (h = 1e-6) of the analytic Jacobian, d J_j / d q_i.
        // Points: the ROIs and an offset point on each link (Eqs. 6-17..6-19).
        let m = HeadNeck::thesis();
        let mut rng = ChaCha8Rng::seed_from_u64(2718);
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for _ in 0..100 {
            let q = random_q(&mut rng);
            let s = m.forward(&q);
            let p0 = Vector3::new(
                rng.gen_range(-0.1..0.1),
                rng.gen_range(0.0..0.3),
                rng.gen_range(-0.1..0.1),
            );
            for link in 0..=5 {
                let hess = s.hessian_from_jacobian(&s.jacobian(link, &p0));
                for i in 0..5 {
                    let mut qp = q;
                    let mut qm = q;
                    qp[i] += h;
                    qm[i] -= h;
                    let dj = (m.forward(&qp).jacobian(link, &p0)
                        - m.forward(&qm).jacobian(link, &p0))
                        / (2.0 * h);
                    for jj in 0..5 {
                        let fd = dj.column(jj);
                        // Position rows: the true, symmetric second derivative.
                        worst =
                            worst.max((hess.position(i, jj) - fd.fixed_rows::<3>(3)).abs().max());
                        // Angular rows: d omega_j / d q_i.
                        worst = worst.max(
                            (hess.angular_derivative(i, jj) - fd.fixed_rows::<3>(0))
                                .abs()
                                .max(),
                        );
                        if i <= jj {
                            // Eq. (6-16) as printed, for i <= j, includes the angular rows.
                            worst = worst.max((hess.h[i][jj] - fd).abs().max());
                        }
                    }
                }
            }
        }
        eprintln!("largest Hessian deviation from central differences: {worst:e}");
        assert!(worst < 1e-7, "largest Hessian deviation {worst:e}");
    }

    #[test]
    fn skull_jacobian_has_rank_5() {
        // Eq. (7-11). Threshold: singular values below 1e-9 * sigma_max count as zero (the
        // columns mix m and rad; all singular values are O(0.01..1), far above it).
        let m = HeadNeck::thesis();
        let mut rng = ChaCha8Rng::seed_from_u64(711);
        for n in 0..101 {
            let q = if n == 0 {
                Coordinates::zeros()
            } else {
                random_q(&mut rng)
            };
            let j = m.roi_jacobian(&m.forward(&q), Roi::Skull).unwrap();
            let sv = j.svd(false, false).singular_values;
            let tol = 1e-9 * sv.max();
            let rank = sv.iter().filter(|s| **s > tol).count();
            assert_eq!(rank, 5, "q = {q:?}, singular values {sv:?}");
            if n == 0 {
                assert!(
                    sv.min() > 1e-2,
                    "smallest singular value at q = 0: {}",
                    sv.min()
                );
            }
        }
    }

    #[test]
    fn roi_pose_at_zero_is_the_reference_and_body_does_not_move() {
        let m = HeadNeck::thesis();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let s = m.forward(&random_q(&mut rng));
        assert_eq!(m.roi_pose(&s, Roi::Body).unwrap(), Pose::zeros());
        let s0 = m.forward(&Coordinates::zeros());
        let y = m.roi_pose(&s0, Roi::Skull).unwrap();
        let c = m.cog_reference();
        assert!((y - Pose::new(0.0, 0.0, 0.0, c.x, c.y, c.z)).norm() < 1e-15);
    }

    #[test]
    fn roi_set_operations() {
        let s: RoiSet = [Roi::Skull, Roi::Body].into_iter().collect();
        assert!(s.contains(Roi::Body) && s.contains(Roi::Skull) && !s.contains(Roi::C5));
        assert_eq!(s.len(), 2);
        assert_eq!(s.iter().collect::<Vec<_>>(), vec![Roi::Body, Roi::Skull]);
        assert_eq!(RoiSet::ALL.len(), 4);
    }
}
