//! The vocabulary the physics crates share, so that each word has one definition: the pose
//! vector of the couch, the X-ray imager, the anatomy and the controller ([`Pose`]), the
//! regions of interest the imager registers and the controller observes ([`Roi`]), the degree
//! ([`DEG`]), and the statistics their noise tests check samples against ([`stats`]).
//!
//! A leaf crate: it depends on nalgebra only, and every physics crate may depend on it (the
//! master may not, see `docs/architecture.md`).

#![forbid(unsafe_code)]

pub mod stats;

pub use stats::{assert_normal, chi2_quantile};

use nalgebra::Vector6;

/// A pose `[rx, ry, rz, tx, ty, tz]` in rad and m: the thesis' `y = [alpha beta gamma x y z]`
/// (Eq. 6-8) in the frame of Fig. 6-2 (x left-right, y cranial-caudal, z anterior-posterior),
/// the angles Tait-Bryan 'XYZ', active and extrinsic (Section 6-2).
pub type Pose = Vector6<f64>;

/// The regions of interest the thesis registers (Section 7-5-2, Fig. 7-6): the body, vertebrae
/// C5 and C2, and the skull, in the fixed order of the X-ray crate's random draws and of the
/// FMU variables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Roi {
    Body,
    C5,
    C2,
    /// The end-effector of the kinematic chain; with it the Jacobian has rank 5 (Eq. 7-11).
    Skull,
}

impl Roi {
    /// All ROIs, in their fixed order.
    pub const ALL: [Roi; 4] = [Roi::Body, Roi::C5, Roi::C2, Roi::Skull];

    /// Lower-case name, as in the FMU variables (`measured_skull_rx`).
    pub fn name(self) -> &'static str {
        match self {
            Roi::Body => "body",
            Roi::C5 => "c5",
            Roi::C2 => "c2",
            Roi::Skull => "skull",
        }
    }

    /// Position in [`Roi::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// One degree in radians, `PI / 180`: `x * DEG` is bit-identical to `x.to_radians()`.
pub const DEG: f64 = std::f64::consts::PI / 180.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deg_is_the_factor_of_to_radians() {
        for x in [0.05, 0.3, 1.0, -2.0, 45.0, 180.0] {
            assert_eq!((x * DEG).to_bits(), f64::to_radians(x).to_bits(), "{x}");
        }
    }

    #[test]
    fn rois_are_in_their_fixed_order_with_their_variable_names() {
        let names: Vec<_> = Roi::ALL.iter().map(|r| (r.index(), r.name())).collect();
        assert_eq!(names, [(0, "body"), (1, "c5"), (2, "c2"), (3, "skull")]);
    }
}
