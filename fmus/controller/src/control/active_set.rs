//! The primal-dual active-set method, the first solver of `solve`: the exact KKT point of a
//! strictly convex QP whose optimum has few active rows.

use nalgebra::{DMatrix, DVector};

use super::interior_point::IpmSolution;
use super::TOL;

/// Most changes of the active set in [`active_set`] before it gives up.
const ACTIVE_SET_STEPS: usize = 60;

/// Primal-dual active-set method for the strictly convex QP
/// `min 1/2 v^T P v + q^T v  s.t.  A v <= b` (Clarabel's form, `s = b - A v`), for the problems
/// here whose optimum has few active rows (the penalty slacks of the clamping forces, the odd
/// bound). With `P = L L^T` (Cholesky; `None` if `P` is not positive definite, where the
/// optimum need not be unique), the equality-constrained optimum on a working set `W` of rows
/// is `v = v0 - P^-1 A_W^T z_W` with `v0 = -P^-1 q` and the multipliers from the Schur
/// complement `(Y_W^T Y_W) z_W = A_W v0 - b_W`, `Y_W = L^-1 A_W^T` (Cholesky again; `None`
/// if the rows of `W` are dependent). From `W` empty: a row with `z < -TOL (1 + ||q||)`
/// leaves `W` (the most negative), else the most violated row (`A v - b > TOL (1 + ||b||)`)
/// enters, else `v` is the KKT point: stationary by construction, primal feasible and
/// dual feasible to the interior-point method's tolerances ([`dense_interior_point`]),
/// complementary exactly (`z = 0` off `W`, `s = 0` on `W` to round-off). Strict convexity
/// makes that point the unique optimum, the one the interior-point method approaches to its
/// tolerance. `None` (the caller then runs the interior-point method) after
/// [`ACTIVE_SET_STEPS`] changes of `W` (the method can cycle on degenerate problems) or on
/// non-finite values. Returns the primal, dual, slack and the number of changes of `W`.
pub(super) fn active_set(
    p: &DMatrix<f64>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
) -> Option<IpmSolution> {
    let (m, n) = (a.nrows(), a.ncols());
    if p.nrows() != n || q.len() != n || b.len() != m {
        return None;
    }
    let chol = p.clone().cholesky()?;
    let l = chol.l();
    let v0 = chol.solve(&(-q));
    let av0 = a * &v0;
    let bn = 1.0 + b.amax();
    let qn = 1.0 + q.amax();
    let mut w: Vec<usize> = Vec::new();
    // Y_W's columns, L^-1 a_r for the rows r of W.
    let mut y: Vec<DVector<f64>> = Vec::new();
    let mut in_w = vec![false; m];
    for changes in 0..=ACTIVE_SET_STEPS {
        let k = w.len();
        let (v, z_w) = if k == 0 {
            (v0.clone(), DVector::zeros(0))
        } else {
            let g = DMatrix::from_fn(k, k, |i, j| y[i].dot(&y[j]));
            let rhs = DVector::from_fn(k, |i, _| av0[w[i]] - b[w[i]]);
            let z_w = g.cholesky()?.solve(&rhs);
            // P^-1 A_W^T z_W = L^-T (Y_W z_W).
            let mut yz = DVector::zeros(n);
            for (yi, zi) in y.iter().zip(z_w.iter()) {
                yz.axpy(*zi, yi, 1.0);
            }
            (&v0 - l.tr_solve_lower_triangular(&yz)?, z_w)
        };
        if !(v.iter().all(|x| x.is_finite()) && z_w.iter().all(|x| x.is_finite())) {
            return None;
        }
        if changes == ACTIVE_SET_STEPS {
            return None;
        }
        // A row whose multiplier has the wrong sign leaves the working set.
        if let Some((i, &zi)) = z_w.iter().enumerate().min_by(|x, y| x.1.total_cmp(y.1)) {
            if zi < -TOL * qn {
                in_w[w[i]] = false;
                w.remove(i);
                y.remove(i);
                continue;
            }
        }
        // The most violated row enters it.
        let av = a * &v;
        let worst = (0..m)
            .filter(|&r| !in_w[r])
            .map(|r| (r, av[r] - b[r]))
            .max_by(|x, y| x.1.total_cmp(&y.1));
        match worst {
            Some((r, viol)) if viol > TOL * bn => {
                let col = a.row(r).transpose();
                y.push(l.solve_lower_triangular(&col)?);
                w.push(r);
                in_w[r] = true;
            }
            _ => {
                let mut z = DVector::zeros(m);
                for (i, &r) in w.iter().enumerate() {
                    z[r] = z_w[i];
                }
                // Verified, not assumed (the working set's rows hold and the point is
                // stationary only as far as the Schur complement is well conditioned): the
                // interior-point method's stopping test on every row.
                let rd = p * &v + q + a.transpose() * &z;
                let feasible = (0..m).all(|r| av[r] - b[r] <= TOL * bn);
                if !(feasible && rd.amax() <= TOL * qn) {
                    return None;
                }
                let s = b - av;
                return Some((v, z, s, changes as u32));
            }
        }
    }
    None
}
