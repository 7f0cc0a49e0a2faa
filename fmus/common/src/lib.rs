//! The vocabulary the physics crates share, so that each word has one definition: the pose
//! vector of the couch, the X-ray imager, the anatomy and the controller ([`Pose`]), the degree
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
}
