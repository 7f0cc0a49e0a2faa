//! Cubic Hermite interpolation on uniform grids, 1-D and 2-D (bicubic), for the precomputed
//! membrane tables. Node derivatives are estimated with fourth-order finite differences
//! (five-point stencils, one-sided at the ends), so the interpolant is C1 and its error is
//! O(h^4) for smooth data. Evaluation returns the value and its partial derivatives, which the
//! actuator uses for Newton iterations and for the analytic stiffness.

use serde::{Deserialize, Serialize};

/// Fourth-order finite-difference derivatives of uniformly spaced samples `y` (spacing `h`).
fn node_slopes(y: &[f64], h: f64) -> Vec<f64> {
    let n = y.len();
    assert!(
        n >= 5,
        "at least 5 nodes are needed for the 5-point stencils"
    );
    (0..n)
        .map(|i| {
            let d = if i >= 2 && i + 2 < n {
                (y[i - 2] - 8.0 * y[i - 1] + 8.0 * y[i + 1] - y[i + 2]) / 12.0
            } else if i < 2 {
                // One-sided stencils anchored at the left end (exact for quartics).
                let s = &y[0..5];
                match i {
                    0 => {
                        (-25.0 * s[0] + 48.0 * s[1] - 36.0 * s[2] + 16.0 * s[3] - 3.0 * s[4]) / 12.0
                    }
                    _ => (-3.0 * s[0] - 10.0 * s[1] + 18.0 * s[2] - 6.0 * s[3] + s[4]) / 12.0,
                }
            } else {
                let s = &y[n - 5..n];
                match n - 1 - i {
                    0 => {
                        (25.0 * s[4] - 48.0 * s[3] + 36.0 * s[2] - 16.0 * s[1] + 3.0 * s[0]) / 12.0
                    }
                    _ => (3.0 * s[4] + 10.0 * s[3] - 18.0 * s[2] + 6.0 * s[1] - s[0]) / 12.0,
                }
            };
            d / h
        })
        .collect()
}

/// Cubic Hermite on the unit interval: value and d/dt.
#[inline]
fn hermite(f0: f64, f1: f64, d0: f64, d1: f64, t: f64) -> (f64, f64) {
    let t2 = t * t;
    let t3 = t2 * t;
    let v = (2.0 * t3 - 3.0 * t2 + 1.0) * f0
        + (t3 - 2.0 * t2 + t) * d0
        + (-2.0 * t3 + 3.0 * t2) * f1
        + (t3 - t2) * d1;
    let dv = (6.0 * t2 - 6.0 * t) * f0
        + (3.0 * t2 - 4.0 * t + 1.0) * d0
        + (-6.0 * t2 + 6.0 * t) * f1
        + (3.0 * t2 - 2.0 * t) * d1;
    (v, dv)
}

/// Locate `x` on the grid `x0 + i h`, i in 0..n: returns (cell index, local coordinate in \[0, 1\]).
#[inline]
fn locate(x: f64, x0: f64, h: f64, n: usize) -> (usize, f64) {
    let s = (x - x0) / h;
    // Truncation of a non-negative number is its floor (and NaN.max(0) is 0, as
    // NaN.floor().max(0) was): no libm call on the hot path.
    let i = (s.max(0.0) as usize).min(n - 2);
    (i, s - i as f64)
}

/// A uniform 1-D cubic Hermite interpolant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cubic1 {
    x0: f64,
    h: f64,
    y: Vec<f64>,
    dy: Vec<f64>,
}

impl Cubic1 {
    /// Interpolant through samples `y` at `x0 + i h`.
    pub fn new(x0: f64, h: f64, y: Vec<f64>) -> Self {
        let dy = node_slopes(&y, h);
        Self { x0, h, y, dy }
    }

    /// First grid point.
    pub fn x_min(&self) -> f64 {
        self.x0
    }

    /// Last grid point.
    pub fn x_max(&self) -> f64 {
        self.x0 + self.h * (self.y.len() - 1) as f64
    }

    /// Samples.
    pub fn samples(&self) -> &[f64] {
        &self.y
    }

    /// Value and derivative at `x` (cubic extrapolation outside the grid).
    pub fn eval(&self, x: f64) -> (f64, f64) {
        let (i, t) = locate(x, self.x0, self.h, self.y.len());
        let (v, dv) = hermite(
            self.y[i],
            self.y[i + 1],
            self.dy[i] * self.h,
            self.dy[i + 1] * self.h,
            t,
        );
        (v, dv / self.h)
    }
}

/// A uniform 2-D bicubic Hermite interpolant; samples stored row-major, `f\[i * ny + j\]` at
/// `(x0 + i hx, y0 + j hy)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bicubic {
    x0: f64,
    hx: f64,
    nx: usize,
    y0: f64,
    hy: f64,
    ny: usize,
    f: Vec<f64>,
    fx: Vec<f64>,
    fy: Vec<f64>,
    fxy: Vec<f64>,
    /// Per node `[f, fx hx, fy hy, fxy hx hy]` (the Hermite data of a unit cell) in one place:
    /// what [`Bicubic::eval_pair`] reads, four loads from one cache line per corner.
    nodes: Vec<[f64; 4]>,
}

impl Bicubic {
    /// Interpolant through samples `f` (row-major, `nx` rows of `ny`).
    pub fn new(x0: f64, hx: f64, nx: usize, y0: f64, hy: f64, ny: usize, f: Vec<f64>) -> Self {
        assert_eq!(f.len(), nx * ny, "sample count must be nx * ny");
        let mut fx = vec![0.0; nx * ny];
        let mut fy = vec![0.0; nx * ny];
        let mut fxy = vec![0.0; nx * ny];
        for i in 0..nx {
            let row: Vec<f64> = (0..ny).map(|j| f[i * ny + j]).collect();
            for (j, d) in node_slopes(&row, hy).into_iter().enumerate() {
                fy[i * ny + j] = d;
            }
        }
        for j in 0..ny {
            let col: Vec<f64> = (0..nx).map(|i| f[i * ny + j]).collect();
            for (i, d) in node_slopes(&col, hx).into_iter().enumerate() {
                fx[i * ny + j] = d;
            }
            let col: Vec<f64> = (0..nx).map(|i| fy[i * ny + j]).collect();
            for (i, d) in node_slopes(&col, hx).into_iter().enumerate() {
                fxy[i * ny + j] = d;
            }
        }
        let nodes = (0..nx * ny)
            .map(|k| [f[k], fx[k] * hx, fy[k] * hy, fxy[k] * hx * hy])
            .collect();
        Self {
            x0,
            hx,
            nx,
            y0,
            hy,
            ny,
            f,
            fx,
            fy,
            fxy,
            nodes,
        }
    }

    /// Grid extent: `((x_min, x_max), (y_min, y_max))`.
    pub fn extent(&self) -> ((f64, f64), (f64, f64)) {
        (
            (self.x0, self.x0 + self.hx * (self.nx - 1) as f64),
            (self.y0, self.y0 + self.hy * (self.ny - 1) as f64),
        )
    }

    /// Grid shape `(nx, ny)` and the samples.
    pub fn samples(&self) -> (usize, usize, &[f64]) {
        (self.nx, self.ny, &self.f)
    }

    /// Value and partial derivatives `(f, df/dx, df/dy)` at `(x, y)`.
    pub fn eval(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let (i, t) = locate(x, self.x0, self.hx, self.nx);
        let (j, s) = locate(y, self.y0, self.hy, self.ny);
        let (hx, hy, ny) = (self.hx, self.hy, self.ny);
        let k00 = i * ny + j;
        let k01 = k00 + 1;
        let k10 = k00 + ny;
        let k11 = k10 + 1;
        // Along x at both y-nodes: the value and the y-slope.
        let (g0, dg0) = hermite(
            self.f[k00],
            self.f[k10],
            self.fx[k00] * hx,
            self.fx[k10] * hx,
            t,
        );
        let (g1, dg1) = hermite(
            self.f[k01],
            self.f[k11],
            self.fx[k01] * hx,
            self.fx[k11] * hx,
            t,
        );
        let (q0, dq0) = hermite(
            self.fy[k00] * hy,
            self.fy[k10] * hy,
            self.fxy[k00] * hx * hy,
            self.fxy[k10] * hx * hy,
            t,
        );
        let (q1, dq1) = hermite(
            self.fy[k01] * hy,
            self.fy[k11] * hy,
            self.fxy[k01] * hx * hy,
            self.fxy[k11] * hx * hy,
            t,
        );
        let (v, dv_ds) = hermite(g0, g1, q0, q1, s);
        let (dv_dt, _) = hermite(dg0, dg1, dq0, dq1, s);
        (v, dv_dt / hx, dv_ds / hy)
    }
}

/// Hermite basis on the unit interval: values `\[h00, h10, h01, h11\]` and their d/dt.
#[inline]
fn basis(t: f64) -> ([f64; 4], [f64; 4]) {
    let t2 = t * t;
    let t3 = t2 * t;
    (
        [
            2.0 * t3 - 3.0 * t2 + 1.0,
            t3 - 2.0 * t2 + t,
            -2.0 * t3 + 3.0 * t2,
            t3 - t2,
        ],
        [
            6.0 * t2 - 6.0 * t,
            3.0 * t2 - 4.0 * t + 1.0,
            -6.0 * t2 + 6.0 * t,
            3.0 * t2 - 2.0 * t,
        ],
    )
}

impl Bicubic {
    /// Evaluate two interpolants that share one grid at `(x, y)`, computing the cell and the
    /// basis once (the run-time hot path evaluates ln p and v together).
    pub fn eval_pair(first: &Bicubic, second: &Bicubic, x: f64, y: f64) -> [(f64, f64, f64); 2] {
        PairRow::new(first, second, x).eval(y)
    }
}

/// Two interpolants that share one grid, at a fixed `x`: the x-cell and its Hermite basis are
/// computed once for many `y` (a Newton solve in y at fixed x). [`PairRow::eval`] is exactly
/// [`Bicubic::eval_pair`] at that x.
#[derive(Debug, Clone, Copy)]
pub struct PairRow<'a> {
    first: &'a Bicubic,
    second: &'a Bicubic,
    i: usize,
    bt: [f64; 4],
    dbt: [f64; 4],
}

impl<'a> PairRow<'a> {
    /// The row of `first` and `second` (same grid) at `x`.
    pub fn new(first: &'a Bicubic, second: &'a Bicubic, x: f64) -> Self {
        debug_assert!(first.nx == second.nx && first.ny == second.ny);
        let (i, t) = locate(x, first.x0, first.hx, first.nx);
        let (bt, dbt) = basis(t);
        Self {
            first,
            second,
            i,
            bt,
            dbt,
        }
    }

    /// Values and partial derivatives `(f, df/dx, df/dy)` of both interpolants at `y`.
    pub fn eval(&self, y: f64) -> [(f64, f64, f64); 2] {
        let first = self.first;
        let (j, s) = locate(y, first.y0, first.hy, first.ny);
        let (hx, hy, ny) = (first.hx, first.hy, first.ny);
        let (bt, dbt) = (&self.bt, &self.dbt);
        let (bs, dbs) = basis(s);
        // The tensor product reduced in t first: at each of the two y-nodes j + dj, the
        // x-Hermite interpolants of the value column `(f, fx)` and of the y-slope column
        // `(fy, fxy)` and their t-derivatives; then one Hermite combination in s each for the
        // value and the two partials (a third of the products of the corner-by-corner sum).
        let k0 = self.i * ny + j;
        let mut out = [(0.0, 0.0, 0.0); 2];
        for (o, tab) in out.iter_mut().zip([first, self.second]) {
            let (mut v, mut vx, mut vy) = (0.0, 0.0, 0.0);
            for dj in 0..2 {
                let [f0, fx0, fy0, fxy0] = tab.nodes[k0 + dj];
                let [f1, fx1, fy1, fxy1] = tab.nodes[k0 + ny + dj];
                let g = bt[0] * f0 + bt[1] * fx0 + bt[2] * f1 + bt[3] * fx1;
                let q = bt[0] * fy0 + bt[1] * fxy0 + bt[2] * fy1 + bt[3] * fxy1;
                let gd = dbt[0] * f0 + dbt[1] * fx0 + dbt[2] * f1 + dbt[3] * fx1;
                let qd = dbt[0] * fy0 + dbt[1] * fxy0 + dbt[2] * fy1 + dbt[3] * fxy1;
                let (sv, ssl) = (bs[2 * dj], bs[2 * dj + 1]);
                v += sv * g + ssl * q;
                vx += sv * gd + ssl * qd;
                vy += dbs[2 * dj] * g + dbs[2 * dj + 1] * q;
            }
            *o = (v, vx / hx, vy / hy);
        }
        out
    }

    /// Values and y-derivatives `(f, df/dy)` of both interpolants at `y`: [`PairRow::eval`]
    /// without the x-derivatives (the same two numbers, bit for bit).
    pub fn eval_y(&self, y: f64) -> [(f64, f64); 2] {
        let first = self.first;
        let (j, s) = locate(y, first.y0, first.hy, first.ny);
        let (hy, ny) = (first.hy, first.ny);
        let bt = &self.bt;
        let (bs, dbs) = basis(s);
        let k0 = self.i * ny + j;
        let mut out = [(0.0, 0.0); 2];
        for (o, tab) in out.iter_mut().zip([first, self.second]) {
            let (mut v, mut vy) = (0.0, 0.0);
            for dj in 0..2 {
                let [f0, fx0, fy0, fxy0] = tab.nodes[k0 + dj];
                let [f1, fx1, fy1, fxy1] = tab.nodes[k0 + ny + dj];
                let g = bt[0] * f0 + bt[1] * fx0 + bt[2] * f1 + bt[3] * fx1;
                let q = bt[0] * fy0 + bt[1] * fxy0 + bt[2] * fy1 + bt[3] * fxy1;
                v += bs[2 * dj] * g + bs[2 * dj + 1] * q;
                vy += dbs[2 * dj] * g + dbs[2 * dj + 1] * q;
            }
            *o = (v, vy / hy);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproduces_cubics_exactly() {
        // Cubic Hermite with exact (4th-order FD) slopes reproduces cubic polynomials.
        let f = |x: f64| 1.0 - 2.0 * x + 0.5 * x * x * x;
        let c = Cubic1::new(
            -1.0,
            0.25,
            (0..11).map(|i| f(-1.0 + 0.25 * i as f64)).collect(),
        );
        for &x in &[-0.9, -0.3, 0.1, 1.37] {
            let (v, d) = c.eval(x);
            assert!((v - f(x)).abs() < 1e-13);
            assert!((d - (-2.0 + 1.5 * x * x)).abs() < 1e-12);
        }
        let g = |x: f64, y: f64| x * x * y - y * y * y + 2.0 * x * y * y * x;
        let (nx, ny) = (7, 9);
        let vals = (0..nx)
            .flat_map(|i| (0..ny).map(move |j| g(0.1 * i as f64, 0.2 * j as f64)))
            .collect();
        let b = Bicubic::new(0.0, 0.1, nx, 0.0, 0.2, ny, vals);
        let (x, y) = (0.33, 1.17);
        let (v, gx, gy) = b.eval(x, y);
        assert!((v - g(x, y)).abs() < 1e-12);
        assert!((gx - (2.0 * x * y + 4.0 * x * y * y)).abs() < 1e-11);
        assert!((gy - (x * x - 3.0 * y * y + 4.0 * x * x * y)).abs() < 1e-11);
        // The fused evaluation agrees with the single one.
        let [(v2, gx2, gy2), _] = Bicubic::eval_pair(&b, &b, x, y);
        assert!((v2 - v).abs() < 1e-13 && (gx2 - gx).abs() < 1e-12 && (gy2 - gy).abs() < 1e-12);
    }

    #[test]
    fn row_evaluations_agree_with_the_single_interpolants() {
        // PairRow (the tensor product reduced in x first) against Bicubic::eval (the four
        // x-Hermites, then y) on two different smooth surfaces, at points in many cells and
        // outside the grid (extrapolation): the same interpolant summed in another order,
        // so equal to round-off; eval_y is eval without the x-derivative, bit for bit.
        let (nx, ny) = (9, 11);
        let grid = |f: &dyn Fn(f64, f64) -> f64| -> Vec<f64> {
            (0..nx)
                .flat_map(|i| (0..ny).map(move |j| (i, j)))
                .map(|(i, j)| f(-0.5 + 0.15 * i as f64, 0.1 * j as f64))
                .collect()
        };
        let a = Bicubic::new(
            -0.5,
            0.15,
            nx,
            0.0,
            0.1,
            ny,
            grid(&|x, y| (x * y).sin() + x),
        );
        let b = Bicubic::new(-0.5, 0.15, nx, 0.0, 0.1, ny, grid(&|x, y| (x - y).exp()));
        let mut worst: f64 = 0.0;
        for k in 0..40 {
            let x = -0.6 + 0.037 * k as f64;
            let row = PairRow::new(&a, &b, x);
            for l in 0..30 {
                let y = -0.05 + 0.039 * l as f64;
                let got = row.eval(y);
                for (g, tab) in got.iter().zip([&a, &b]) {
                    let e = tab.eval(x, y);
                    for (u, v) in [(g.0, e.0), (g.1, e.1), (g.2, e.2)] {
                        worst = worst.max((u - v).abs() / (1.0 + v.abs()));
                    }
                }
                let slim = row.eval_y(y);
                for (s, g) in slim.iter().zip(got.iter()) {
                    assert_eq!(*s, (g.0, g.2), "x {x} y {y}");
                }
            }
        }
        assert!(worst < 1e-13, "{worst:e}");
    }
}
