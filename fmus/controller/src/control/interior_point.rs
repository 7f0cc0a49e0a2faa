//! The interior-point method that exploits the structure of the QPs (bounds on the diagonal,
//! the penalty slacks eliminated, one 14 x 14 Cholesky factorisation per iteration), the second
//! solver of `solve`: [`Structure`] is found from the problem data, [`Newton`] factors and
//! solves its Newton system, [`dense_interior_point`] iterates.

use nalgebra::{DMatrix, DVector};

use super::TOL;

/// Primal `v`, dual `z`, slack `s` and iterations of [`dense_interior_point`].
pub(super) type IpmSolution = (DVector<f64>, DVector<f64>, DVector<f64>, u32);

/// The structure of `A` and `P` that the Newton system of [`dense_interior_point`] exploits.
///
/// * Rows with one nonzero are bounds (the step box): they add to the diagonal of
///   `P + A^T (Z/S) A` only.
/// * "Separable" variables (the penalty slacks `s_N`) have no off-diagonal entry in `P`, and
///   each appears in at most one general row, which holds no other separable variable. Their
///   block of the Newton matrix is diagonal and is eliminated (Schur complement): a general
///   row `r` holding slack `k` then acts on the dense variables with the weight
///   `w_r D'_k / (D'_k + w_r a_rk^2)`, `D'_k` being the slack's own diagonal (`P_kk` and its
///   bounds), and the Cholesky factorisation is of the 14 x 14 block of `du` only.
/// * General rows whose dense parts are multiples of one another (the `F_max` and penalty
///   rows of an actuator) share one rank-one term of the Newton matrix ([`Self::direction`]).
///
/// The structure is found from the numbers (exact zeros), not assumed, so any problem in
/// this form is solved; one without it only costs more. Variables are held in the order `[dense; separable]` inside the solver.
struct Structure {
    /// Original index of each internal variable (dense first).
    order: Vec<usize>,
    dense: usize,
    /// Dense block of `P` (row-major, `dense x dense`) and its packed lower triangle.
    p_dense: Vec<f64>,
    p_lower: Vec<f64>,
    /// Diagonal of `P` on the separable variables.
    p_sep: Vec<f64>,
    /// Bound rows: (row, internal variable, coefficient).
    bounds: Vec<(usize, usize, f64)>,
    /// General rows: the row index, their dense part (`dense` entries each, in `coef`) and
    /// the separable variable (internal index minus `dense`) with its coefficient.
    general: Vec<(usize, Option<(usize, f64)>)>,
    coef: Vec<f64>,
    /// For each general row, its direction (the general row whose dense part it is a multiple
    /// of, itself if none earlier) and the multiple: the `F_max` row and the penalty row of an
    /// actuator share `(S_N N)_k`. Used for the Newton matrix only (one rank-one term per
    /// direction); the residuals use the rows as they are.
    direction: Vec<(usize, f64)>,
}

impl Structure {
    fn of(p: &DMatrix<f64>, a: &DMatrix<f64>) -> Self {
        let (m, n) = (a.nrows(), a.ncols());
        let col = |j: usize| &a.as_slice()[j * m..(j + 1) * m];
        // Nonzeros and the last nonzero column of each row (the column of a bound).
        let mut row_nnz = vec![0usize; m];
        let mut last = vec![0usize; m];
        for j in 0..n {
            for ((c, l), &x) in row_nnz.iter_mut().zip(&mut last).zip(col(j)) {
                if x != 0.0 {
                    *c += 1;
                    *l = j;
                }
            }
        }
        // Separable candidates in index order; a general row may take one of them.
        let mut row_taken = vec![false; m];
        let mut separable = vec![false; n];
        for j in 0..n {
            let pj = &p.as_slice()[j * n..(j + 1) * n];
            let diagonal_p = (0..n).all(|i| i == j || (pj[i] == 0.0 && p[(j, i)] == 0.0));
            if !diagonal_p {
                continue;
            }
            let mut general = col(j)
                .iter()
                .enumerate()
                .filter(|&(i, &x)| x != 0.0 && row_nnz[i] > 1);
            match (general.next(), general.next()) {
                (None, _) => separable[j] = true,
                (Some((i, _)), None) if !row_taken[i] => {
                    separable[j] = true;
                    row_taken[i] = true;
                }
                _ => {}
            }
        }
        let order: Vec<usize> = (0..n)
            .filter(|&j| !separable[j])
            .chain((0..n).filter(|&j| separable[j]))
            .collect();
        let dense = order.iter().filter(|&&j| !separable[j]).count();
        let mut internal = vec![0; n];
        for (k, &j) in order.iter().enumerate() {
            internal[j] = k;
        }
        // (Column-major slices: P is symmetric up to rounding; entry (i, j) is pc(j)[i].)
        let pc = |j: usize| &p.as_slice()[j * n..(j + 1) * n];
        let mut p_dense = Vec::with_capacity(dense * dense);
        let mut p_lower = Vec::with_capacity(dense * (dense + 1) / 2);
        for (r, &i) in order[..dense].iter().enumerate() {
            for (c, &j) in order[..dense].iter().enumerate() {
                p_dense.push(pc(j)[i]);
                if c <= r {
                    p_lower.push(pc(j)[i]);
                }
            }
        }
        let p_sep = order[dense..].iter().map(|&j| pc(j)[j]).collect();
        let mut bounds = Vec::with_capacity(m);
        let mut general = Vec::with_capacity(m);
        let mut coef = Vec::with_capacity(m * dense);
        for i in 0..m {
            if row_nnz[i] <= 1 {
                // (A row of zeros is kept as a bound with coefficient 0.)
                let j = last[i];
                bounds.push((i, internal[j], col(j)[i]));
                continue;
            }
            coef.extend(order[..dense].iter().map(|&j| col(j)[i]));
            let sep = order[dense..]
                .iter()
                .find(|&&j| col(j)[i] != 0.0)
                .map(|&j| (internal[j] - dense, col(j)[i]));
            general.push((i, sep));
        }
        let row = |g: usize| &coef[g * dense..(g + 1) * dense];
        // Largest entry of each row: (index, value).
        let peak: Vec<(usize, f64)> = (0..general.len())
            .map(|g| {
                row(g)
                    .iter()
                    .enumerate()
                    .fold((0, 0.0f64), |best, (j, &x)| {
                        if x.abs() > best.1.abs() {
                            (j, x)
                        } else {
                            best
                        }
                    })
            })
            .collect();
        let mut direction: Vec<(usize, f64)> = Vec::with_capacity(general.len());
        for g in 0..general.len() {
            // Row g = c row h to 1e-13 of its largest entry, c fixed at h's largest entry.
            let tol = 1e-13 * peak[g].1.abs();
            let d = (0..g)
                .filter(|&h| direction[h].0 == h && peak[h].1 != 0.0)
                .find_map(|h| {
                    let c = row(g)[peak[h].0] / peak[h].1;
                    row(g)
                        .iter()
                        .zip(row(h))
                        .all(|(x, y)| (x - c * y).abs() <= tol)
                        .then_some((h, c))
                })
                .unwrap_or((g, 1.0));
            direction.push(d);
        }
        Self {
            order,
            dense,
            p_dense,
            p_lower,
            p_sep,
            bounds,
            general,
            coef,
            direction,
        }
    }

    fn row(&self, g: usize) -> &[f64] {
        &self.coef[g * self.dense..(g + 1) * self.dense]
    }

    /// `out = A x` (`x` internal).
    fn mul(&self, x: &[f64], out: &mut [f64]) {
        for &(i, j, c) in &self.bounds {
            out[i] = c * x[j];
        }
        for (g, &(i, sep)) in self.general.iter().enumerate() {
            let mut y = dot(self.row(g), &x[..self.dense]);
            if let Some((k, c)) = sep {
                y += c * x[self.dense + k];
            }
            out[i] = y;
        }
    }

    /// `out += A^T y` (`out` internal).
    fn mul_transpose_add(&self, y: &[f64], out: &mut [f64]) {
        for &(i, j, c) in &self.bounds {
            out[j] += c * y[i];
        }
        let (out_dense, out_sep) = out.split_at_mut(self.dense);
        for (g, &(i, sep)) in self.general.iter().enumerate() {
            let yi = y[i];
            for (o, a) in out_dense.iter_mut().zip(self.row(g)) {
                *o += a * yi;
            }
            if let Some((k, c)) = sep {
                out_sep[k] += c * yi;
            }
        }
    }
}

/// In-place Cholesky factorisation `H = L L^T` of the packed lower triangle `h` (row-major,
/// row `i` at `i (i + 1) / 2`); `inv_diag` receives `1 / L_ii`. `false` if `H` is not
/// (numerically) positive definite.
fn cholesky_packed(h: &mut [f64], inv_diag: &mut [f64]) -> bool {
    for i in 0..inv_diag.len() {
        // Rows before i (factored) and row i.
        let (done, rest) = h.split_at_mut(i * (i + 1) / 2);
        let row = &mut rest[..=i];
        for j in 0..i {
            let rj = &done[j * (j + 1) / 2..][..j];
            row[j] = (row[j] - dot(&row[..j], rj)) * inv_diag[j];
        }
        let x = row[i] - dot(&row[..i], &row[..i]);
        if !(x > 0.0 && x.is_finite()) {
            return false;
        }
        let d = x.sqrt();
        row[i] = d;
        inv_diag[i] = 1.0 / d;
    }
    true
}

/// Solve `L L^T x = x` in place with the factor of [`cholesky_packed`].
fn cholesky_solve_packed(l: &[f64], inv_diag: &[f64], x: &mut [f64]) {
    let n = inv_diag.len();
    for i in 0..n {
        let ri = i * (i + 1) / 2;
        x[i] = (x[i] - dot(&l[ri..ri + i], &x[..i])) * inv_diag[i];
    }
    for i in (0..n).rev() {
        let ri = i * (i + 1) / 2;
        let xi = x[i] * inv_diag[i];
        x[i] = xi;
        for (xk, lik) in x[..i].iter_mut().zip(&l[ri..ri + i]) {
            *xk -= lik * xi;
        }
    }
}

/// Largest step in (0, 1] keeping `x + alpha dx > 0`.
fn max_step(x: &[f64], dx: &[f64]) -> f64 {
    x.iter()
        .zip(dx)
        .filter(|(_, d)| **d < 0.0)
        .map(|(xi, d)| -xi / d)
        .fold(1.0f64, f64::min)
}

fn amax(x: &[f64]) -> f64 {
    x.iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

/// The Newton matrix `P + A^T W A` (`W = diag(w)`, `w = z / s`) of one interior-point
/// iteration, factorised through [`Structure`]: the Cholesky factor of the dense block's
/// Schur complement and the diagonal of the separable block.
struct Newton {
    /// Packed lower triangle of the Schur complement, then its factor `L`.
    l: Vec<f64>,
    /// `1 / L_ii`.
    inv_diag: Vec<f64>,
    /// The separable variables' diagonal without (`own`) and with (`sep`) their general row.
    d_own: Vec<f64>,
    d_sep: Vec<f64>,
    /// `w` of the factorisation.
    w: Vec<f64>,
    /// Weight of each direction's rank-one term ([`Structure::direction`]).
    dir_w: Vec<f64>,
}

impl Newton {
    fn new(st: &Structure, m: usize) -> Self {
        let ns = st.p_sep.len();
        Self {
            l: vec![0.0; st.p_lower.len()],
            inv_diag: vec![0.0; st.dense],
            d_own: vec![0.0; ns],
            d_sep: vec![0.0; ns],
            w: vec![0.0; m],
            dir_w: vec![0.0; st.general.len()],
        }
    }

    /// Assemble and factorise the matrix for the row weights `self.w`; `false` if it is not
    /// (numerically) positive definite.
    fn factor(&mut self, st: &Structure) -> bool {
        let nd = st.dense;
        let (h, w) = (&mut self.l, &self.w);
        h.copy_from_slice(&st.p_lower);
        self.d_own.copy_from_slice(&st.p_sep);
        for &(i, j, c) in &st.bounds {
            let x = w[i] * c * c;
            if j < nd {
                h[j * (j + 3) / 2] += x;
            } else {
                self.d_own[j - nd] += x;
            }
        }
        self.d_sep.copy_from_slice(&self.d_own);
        self.dir_w.fill(0.0);
        for (g, &(i, sep)) in st.general.iter().enumerate() {
            // A general row holding separable variable k acts on the dense block with the
            // weight w_r D'_k / (D'_k + w_r a_rk^2) once k is eliminated.
            let mut wg = w[i];
            if let Some((k, c)) = sep {
                let wc2 = w[i] * c * c;
                self.d_sep[k] += wc2;
                wg *= self.d_own[k] / (self.d_own[k] + wc2);
            }
            let (d, c) = st.direction[g];
            self.dir_w[d] += wg * c * c;
        }
        for (g, &wg) in self.dir_w.iter().enumerate() {
            if wg == 0.0 {
                continue;
            }
            let row = st.row(g);
            for (r, &ar) in row.iter().enumerate() {
                let f = wg * ar;
                if f != 0.0 {
                    let start = r * (r + 1) / 2;
                    for (x, &ac) in h[start..start + r + 1].iter_mut().zip(&row[..=r]) {
                        *x += f * ac;
                    }
                }
            }
        }
        self.d_sep.iter().all(|d| *d > 0.0 && d.is_finite())
            && cholesky_packed(&mut self.l, &mut self.inv_diag)
    }

    /// Solve `(P + A^T W A) x = x` in place (internal variable order).
    fn solve(&self, st: &Structure, x: &mut [f64]) {
        let (x_dense, x_sep) = x.split_at_mut(st.dense);
        // Eliminate the separable variables: rhs_d -= H_ds D^-1 rhs_s, column k of H_ds being
        // w_r a_rk a_r,dense for the general row r holding k.
        for (g, &(i, sep)) in st.general.iter().enumerate() {
            if let Some((k, c)) = sep {
                let f = self.w[i] * c * x_sep[k] / self.d_sep[k];
                for (o, a) in x_dense.iter_mut().zip(st.row(g)) {
                    *o -= a * f;
                }
            }
        }
        cholesky_solve_packed(&self.l, &self.inv_diag, x_dense);
        // Back-substitute: x_k = (rhs_k - H_kd x_d) / D_k.
        for (g, &(i, sep)) in st.general.iter().enumerate() {
            if let Some((k, c)) = sep {
                x_sep[k] -= self.w[i] * c * dot(st.row(g), x_dense);
            }
        }
        for (x, d) in x_sep.iter_mut().zip(&self.d_sep) {
            *x /= d;
        }
    }
}

/// Mehrotra predictor-corrector interior-point method for the dense convex QP
/// `min 1/2 v^T P v + q^T v  s.t.  A v + s = b, s >= 0` (the form handed to Clarabel), from an
/// infeasible start. Each iteration solves the reduced Newton system
/// `(P + A^T (Z/S) A) dv = -r_d - A^T S^-1 (r_c + Z r_p)`, by Cholesky of its dense block
/// after eliminating the bounds and the penalty slacks ([`Structure`], [`Newton`]; 6 or 14
/// variables), all buffers allocated before the first iteration. Stops when the primal and
/// dual residuals are below `TOL (1 + ||b||)`, `TOL (1 + ||q||)` and the mean
/// complementarity below `TOL`; `None` after 60 iterations or on a failed factorisation (the
/// caller then uses Clarabel).
pub(super) fn dense_interior_point(
    p: &DMatrix<f64>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
) -> Option<IpmSolution> {
    let (m, n) = (a.nrows(), a.ncols());
    let st = Structure::of(p, a);
    let nd = st.dense;
    let b = b.as_slice();
    let q: Vec<f64> = st.order.iter().map(|&j| q[j]).collect();
    let bn = 1.0 + amax(b);
    let qn = 1.0 + amax(&q);
    let mut newton = Newton::new(&st, m);
    let (mut v, mut rd, mut dv) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let [mut s, mut z, mut rp, mut inv_s, mut rc, mut ds_a, mut dz_a, mut ds, mut dz, mut t] =
        std::array::from_fn(|_| vec![0.0; m]);
    // Start (as CVXOPT's coneqp): the solution of the Newton system with W = I,
    // (P + A^T A) v = A^T b - q, s = b - A v, z = -s, both shifted to be >= 1.
    newton.w.fill(1.0);
    if !newton.factor(&st) {
        return None;
    }
    v.iter_mut().zip(&q).for_each(|(x, qi)| *x = -qi);
    st.mul_transpose_add(b, &mut v);
    newton.solve(&st, &mut v);
    st.mul(&v, &mut s);
    for i in 0..m {
        s[i] = b[i] - s[i];
        z[i] = -s[i];
    }
    for x in [&mut s, &mut z] {
        let shift = -x.iter().fold(f64::INFINITY, |m, v| m.min(*v));
        if shift >= 0.0 {
            x.iter_mut().for_each(|xi| *xi += 1.0 + shift);
        }
    }
    for it in 0..60u32 {
        // r_d = P v + q + A^T z
        for i in 0..nd {
            rd[i] = dot(&st.p_dense[i * nd..(i + 1) * nd], &v[..nd]) + q[i];
        }
        for (k, &pk) in st.p_sep.iter().enumerate() {
            rd[nd + k] = pk * v[nd + k] + q[nd + k];
        }
        st.mul_transpose_add(&z, &mut rd);
        // r_p = A v + s - b
        st.mul(&v, &mut rp);
        for i in 0..m {
            rp[i] += s[i] - b[i];
        }
        let mu = dot(&s, &z) / m as f64;
        if amax(&rp) <= TOL * bn && amax(&rd) <= TOL * qn && mu <= TOL {
            let mut primal = DVector::zeros(n);
            for (k, &j) in st.order.iter().enumerate() {
                primal[j] = v[k];
            }
            return Some((primal, DVector::from_vec(z), DVector::from_vec(s), it));
        }
        for i in 0..m {
            inv_s[i] = 1.0 / s[i];
            newton.w[i] = z[i] * inv_s[i];
        }
        if !newton.factor(&st) {
            return None;
        }
        // Newton direction for a complementarity target rc (rows of Z ds + S dz = rc):
        // dv = (P + A^T W A)^-1 (-r_d - A^T S^-1 (rc + Z r_p)), ds = -r_p - A dv,
        // dz = S^-1 (rc - Z ds).
        let direction =
            |rc: &[f64], t: &mut [f64], dv: &mut [f64], ds: &mut [f64], dz: &mut [f64]| {
                for i in 0..m {
                    t[i] = -(rc[i] + z[i] * rp[i]) * inv_s[i];
                }
                dv.iter_mut().zip(&rd).for_each(|(d, r)| *d = -r);
                st.mul_transpose_add(t, dv);
                newton.solve(&st, dv);
                st.mul(dv, ds);
                for i in 0..m {
                    ds[i] = -rp[i] - ds[i];
                    dz[i] = (rc[i] - z[i] * ds[i]) * inv_s[i];
                }
            };
        // Predictor (affine scaling), then the centred corrector.
        for i in 0..m {
            rc[i] = -s[i] * z[i];
        }
        direction(&rc, &mut t, &mut dv, &mut ds_a, &mut dz_a);
        let alpha_a = max_step(&s, &ds_a).min(max_step(&z, &dz_a));
        let mu_aff = (0..m)
            .map(|i| (s[i] + ds_a[i] * alpha_a) * (z[i] + dz_a[i] * alpha_a))
            .sum::<f64>()
            / m as f64;
        let sigma = (mu_aff / mu).powi(3).clamp(0.0, 1.0);
        for i in 0..m {
            rc[i] += sigma * mu - ds_a[i] * dz_a[i];
        }
        direction(&rc, &mut t, &mut dv, &mut ds, &mut dz);
        let alpha = (0.999 * max_step(&s, &ds).min(max_step(&z, &dz))).min(1.0);
        for i in 0..n {
            v[i] += dv[i] * alpha;
        }
        for i in 0..m {
            s[i] += ds[i] * alpha;
            z[i] += dz[i] * alpha;
        }
        let finite = |x: &[f64]| x.iter().fold(true, |ok, v| ok & v.is_finite());
        if !(finite(&v) && finite(&s) && finite(&z)) {
            return None;
        }
    }
    None
}
