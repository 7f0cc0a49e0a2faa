//! Geometric membrane model, Section 5-5-2: the membrane is a spherical cap during free
//! inflation (pressure Eq. 5-15 from \[55\]) and a cap cut flat by the plate under compression
//! (Eqs. 5-16, 5-17), the sphere keeping the radius R0(u) of free inflation (Eq. 5-9).
//!
//! Functions take and return dimensionless quantities: eta = delta / R, lengths / R,
//! pressure P R / (E h0), volume / R^3.

use std::f64::consts::PI;

/// Free-inflation pressure P R / (E h0) at deflection eta = delta / R, Eq. (5-15).
pub fn free_pressure(eta: f64) -> f64 {
    let q = 1.0 + eta * eta;
    4.0 / 3.0 * (eta / q) * (1.0 - 1.0 / q.powi(3))
}

/// d P_free / d eta of Eq. (5-15) (analytic).
pub fn free_pressure_slope(eta: f64) -> f64 {
    let q = 1.0 + eta * eta;
    let f = eta / q;
    let df = (1.0 - eta * eta) / (q * q);
    let g = 1.0 - q.powi(-3);
    let dg = 3.0 * q.powi(-4) * 2.0 * eta;
    4.0 / 3.0 * (df * g + f * dg)
}

/// Sphere radius R0 / R of a cap with deflection eta, Eq. (5-9).
pub fn sphere_radius(eta: f64) -> f64 {
    0.5 * (eta + 1.0 / eta)
}

/// Curvature R / R0 of a cap with deflection eta, Eq. (5-9): 2 eta / (1 + eta^2); 0 for a
/// flat membrane (eta = 0), where [`sphere_radius`] is infinite.
pub fn sphere_curvature(eta: f64) -> f64 {
    2.0 * eta / (1.0 + eta * eta)
}

/// Free (uncompressed) spherical-cap volume / R^3: Eq. (5-17) at x = 0,
/// pi R0 delta^2 - pi delta^3 / 3 = pi eta (3 + eta^2) / 6.
pub fn free_volume(eta: f64) -> f64 {
    PI * eta * (3.0 + eta * eta) / 6.0
}

/// Contact radius a / R at compression x / R, Eq. (5-16).
pub fn contact_radius(eta: f64, x: f64) -> f64 {
    let r0 = sphere_radius(eta);
    (x * (2.0 * r0 - x)).max(0.0).sqrt()
}

/// d(pi a^2)/dx / R = 2 pi (R0 - x) (Table E-1).
pub fn contact_area_slope(eta: f64, x: f64) -> f64 {
    2.0 * PI * (sphere_radius(eta) - x)
}

/// Compressed membrane volume / R^3, Eq. (5-17).
pub fn compressed_volume(eta: f64, x: f64) -> f64 {
    let r0 = sphere_radius(eta);
    PI * r0 * (eta * eta - x * x) - PI / 3.0 * (eta.powi(3) - x.powi(3))
}

/// The maximum of Eq. (5-15): `(eta_limit, p_limit)`, found as the root of the analytic slope
/// by bisection (the slope is positive below and negative above the single maximum in (0.5, 2)).
pub fn limit_point() -> (f64, f64) {
    let (mut lo, mut hi) = (0.5, 2.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if free_pressure_slope(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let eta = 0.5 * (lo + hi);
    (eta, free_pressure(eta))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_of_the_spherical_cap_pressure() {
        // Issue acceptance item: P R/(E h0) = 0.6118 at eta = 1.2588 (the "1.26" of Eq. 5-27).
        let (eta, p) = limit_point();
        assert!((eta - 1.2588).abs() < 1e-4, "eta_limit = {eta}");
        assert!((p - 0.6118).abs() < 1e-4, "p_limit = {p}");
    }

    #[test]
    fn curvature_is_the_inverse_sphere_radius_and_zero_when_flat() {
        // Eq. (5-9): R0/R = (eta + 1/eta)/2, so R/R0 = 2 eta/(1 + eta^2); a flat cap has none.
        for &eta in &[1e-9, 0.1, 0.5, 1.0, 1.3] {
            assert!((sphere_curvature(eta) * sphere_radius(eta) - 1.0).abs() < 1e-15);
        }
        assert_eq!(sphere_curvature(0.0), 0.0);
    }

    #[test]
    fn slope_matches_finite_difference() {
        for &eta in &[0.1, 0.5, 1.0, 1.3] {
            let h = 1e-6;
            let fd = (free_pressure(eta + h) - free_pressure(eta - h)) / (2.0 * h);
            assert!((fd - free_pressure_slope(eta)).abs() < 1e-8);
        }
    }

    #[test]
    fn compressed_volume_is_free_volume_minus_cut_cap() {
        // Eq. (5-10): V_mem = V_free - int_0^x A dx', with A = pi a^2 from Eq. (5-16).
        let eta = 0.7;
        let x = 0.3;
        let n = 2000;
        let mut cut = 0.0;
        for i in 0..n {
            let xm = (i as f64 + 0.5) * x / n as f64;
            cut += PI * contact_radius(eta, xm).powi(2) * x / n as f64;
        }
        let v = compressed_volume(eta, x);
        assert!((v - (free_volume(eta) - cut)).abs() < 1e-7);
        assert!((compressed_volume(eta, 0.0) - free_volume(eta)).abs() < 1e-14);
    }
}
