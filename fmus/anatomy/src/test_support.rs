//! Helpers shared by the crate's unit tests: the central difference of a function of a
//! vector, and the analytic ray-ellipsoid intersection the mesh and the back are checked
//! against.

use crate::mesh::Ellipsoid;
use nalgebra::Vector3;

/// The central difference (step `h`) of `f` along component `i` of `x`.
pub(crate) fn central<X, T>(x: &X, i: usize, h: f64, f: impl Fn(&X) -> T) -> T
where
    X: Copy + std::ops::IndexMut<usize, Output = f64>,
    T: std::ops::Sub<Output = T> + std::ops::Div<f64, Output = T>,
{
    let mut xp = *x;
    let mut xm = *x;
    xp[i] += h;
    xm[i] -= h;
    (f(&xp) - f(&xm)) / (2.0 * h)
}

/// Analytic intersection of the ray `o + t d` with the ellipsoid `e` (smallest positive root).
pub(crate) fn ellipsoid_hit(e: &Ellipsoid, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
    let oo = (o - e.centre).component_div(&e.semi_axes);
    let dd = d.component_div(&e.semi_axes);
    let (a, b, c) = (dd.dot(&dd), 2.0 * oo.dot(&dd), oo.dot(&oo) - 1.0);
    let disc = b * b - 4.0 * a * c;
    (disc >= 0.0).then(|| (-b - disc.sqrt()) / (2.0 * a))
}
