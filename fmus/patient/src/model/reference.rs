//! The reference input of Eq. (7-38) ([`Patient::reference_at`]): the forces that hold the
//! placed head with the least clamping (two QPs by Clarabel, their active set solved
//! exactly), the inputs that give them, a Newton polish of `grad Pi(q0, u) = 0`, and the KKT
//! check of the result in `u` (non-negative least squares on the multipliers).

use anatomy::actuator::{compression, Actuator as Slot, ActuatorLaw, PerActuator, COUNT};
use anatomy::equilibrium::{Evaluation, Loads};
use anatomy::Pose;
use nalgebra::{DMatrix, DVector, SMatrix, Vector3, Vector5};

use crate::PatientError;

use super::{Configuration, Patient, Reference};

impl Patient {
    /// The reference configuration (no body offset, level couch, the head placed at the device
    /// centre) and its equilibrium input, Eq. (7-38); see [`Patient::reference_at`].
    pub fn reference(&self) -> Result<Reference, PatientError> {
        let cfg = self.configure(&Pose::zeros())?;
        self.reference_at(cfg)
    }

    /// The equilibrium input of Eq. (7-38) at the placed head of `cfg` (level couch):
    /// `min ||u||^2` s.t. `grad Pi(q0, u) = 0`, `F_i >= F_min`, stroke `>= 0`, `0 <= u <= 1`,
    /// with the side actuators' `F_i <= F_max` ([`Patient::f_max`]) added.
    ///
    /// Solved in the forces. At `q0` every contact lies on its actuator axis (the ray cast put
    /// it there), so the force directions are the axes whatever `u` is, and the equilibrium is
    /// linear in the forces: `G F = b`, `G = [dx_i/dq]` (5 x 8), `b = J_cog^T f_g - K q0`. Each
    /// force depends only on its own input and grows with it at a fixed stroke, so a smaller
    /// force is a smaller input. The null space of `G` is spanned by the three opposing side
    /// pairs (Section 7-3-1); the back pair's two forces are fixed by the equilibrium (they
    /// carry the weight: `F_A4 + F_A5 = F_g = 42.8 N`), so `F_min` can bind them only up to
    /// `F_g / 2` (Section 5-4-2's 21.4 N back preload). Beyond that the bound cannot hold for
    /// any `u`, and `F_min` is treated as the thesis' controller treats it (Table 7-1, Section
    /// 7-5-3: a soft constraint that yields to the hard `F_max`):
    /// 1. the least shortfall `t`, `min sum t_i + 1e-3 sum t_i^2 / 2` s.t. `G F = b`,
    ///    `F_i + t_i >= F_min`, `t >= 0`, `F >= 0`, `F_side <= F_max` (a QP, Clarabel);
    /// 2. the least clamping force `min sum F_i^2` s.t. `G F = b`, `F_i >= F_min - t_i`,
    ///    `F >= 0`, `F_side <= F_max` (a QP), its active set then solved exactly.
    ///
    /// With `t = 0` (the default `F_min = 15 N`) that is Eq. (7-38) as printed. `F_max` is
    /// applied to the side actuators only, the ones whose clamping force the controller
    /// corrects (`S_N = [I_6 0]`, Section 7-3-2): on the back pair it would be infeasible
    /// whenever `2 F_max < F_g`. Each input then follows from its force by bisection (`F(u)` at
    /// the stroke), and a few minimum-norm Newton steps on `grad Pi(q0, u) = 0` polish the
    /// result.
    ///
    /// The KKT conditions of step 2 in `u` (Eq. 7-38 with the bounds `F_min - t_i`) are then
    /// checked, not assumed: with `B = d grad Pi / du` the stationarity
    /// `2u = B^T lambda + sum mu_i dF_i/du - sum nu_i dF_i/du` is solved for `lambda` (free)
    /// and the multipliers of the active lower (`mu`) and upper (`nu`, `F_max`) force bounds,
    /// held non-negative (non-negative least squares), and returned with its residual: a zero
    /// residual is a KKT point.
    pub fn reference_at(&self, cfg: Configuration) -> Result<Reference, PatientError> {
        let q0 = cfg.placed;
        let loads = self.loads(&Pose::zeros(), &cfg.body_offset, &Vector3::zeros());
        let s = self.model.forward(&q0);
        // dx_i/dq at q0 for a sphere centre behind the contact (n = axis for on-axis contacts).
        let g: [Vector5<f64>; COUNT] =
            std::array::from_fn(|i| compression(&s, &cfg.geometry[i], 0.0, 1.0).gradient);
        let skull = anatomy::neck::Link::Skull.index();
        let jc = s.jacobian(skull, &self.model.cog_reference());
        // grad Pi = K q0 + sum F_i g_i - J_cog^T f_g = 0.
        let b =
            jc.fixed_rows::<3>(3).transpose() * loads.gravity - self.model.stiffness_matrix() * q0;
        let bounds = ForceBounds {
            min: self.f_min,
            max: self.f_max,
        };
        let (forces, shortfall) = reference_forces(&g, &b, &bounds)?;
        let strokes = cfg.strokes();
        let mut u = PerActuator::zeros();
        for i in 0..COUNT {
            u[i] = self.membranes.input_for_force(i, strokes[i], forces[i])?;
        }
        let (u, bm) = self.polish(&cfg, loads, u)?;
        let (e, f_at, df) = self.force_derivatives(&cfg, loads, &u)?;
        let kkt = self.kkt(&bm, &u, &f_at, &df, &shortfall, &bounds)?;
        let equilibrium_residual = e.gradient.amax();
        Ok(Reference {
            configuration: cfg,
            q: q0,
            input: u,
            forces: f_at,
            shortfall,
            residual: equilibrium_residual,
            lambda: kkt.lambda,
            mu: kkt.mu,
            nu: kkt.nu,
            stationarity: kkt.stationarity,
        })
    }

    /// The polish of [`Patient::reference_at`]: minimum-norm Newton steps on
    /// `grad Pi(q0, u) = 0` from `u`, while they lower the residual; the inputs and
    /// `B = d grad Pi / du` at them.
    fn polish(
        &self,
        cfg: &Configuration,
        loads: Loads,
        mut u: PerActuator,
    ) -> Result<(PerActuator, SMatrix<f64, 5, COUNT>), PatientError> {
        let q0 = cfg.placed;
        let residual_at =
            |u: &PerActuator| -> Result<(Vector5<f64>, SMatrix<f64, 5, COUNT>), PatientError> {
                let law = self.law(u)?;
                let p = self.problem(cfg, &law, loads, &anatomy::contact::POINT);
                Ok((p.evaluate(&q0).gradient, p.mixed_hessian(&q0)))
            };
        let (mut r, mut bm) = residual_at(&u)?;
        for _ in 0..4 {
            if r.amax() < 1e-12 {
                break;
            }
            let bbt = bm * bm.transpose();
            let Some(y) = bbt.lu().solve(&r) else { break };
            let un = u - bm.transpose() * y;
            let (rn, bn) = residual_at(&un)?;
            if rn.amax() >= r.amax() {
                break;
            }
            u = un;
            r = rn;
            bm = bn;
        }
        Ok((u, bm))
    }

    /// The evaluation at `q0` with the inputs `u`, the forces there and `dF_i/du_i` (through
    /// the law at fixed `x` and through `x(q0, delta(u), kappa(u))`, Eq. 6-32).
    fn force_derivatives(
        &self,
        cfg: &Configuration,
        loads: Loads,
        u: &PerActuator,
    ) -> Result<(Evaluation, PerActuator, PerActuator), PatientError> {
        let q0 = cfg.placed;
        // KKT of Eq. (7-38) in u: dF_i/du_i at the solution.
        let law = self.law(u)?;
        let mut df = PerActuator::zeros();
        let mut f_at = PerActuator::zeros();
        let p = self.problem(cfg, &law, loads, &anatomy::contact::POINT);
        let e = p.evaluate(&q0);
        let s0 = self.model.forward(&q0);
        for (i, slot) in Slot::ALL.into_iter().enumerate() {
            let st = &e.actuators[i];
            f_at[i] = st.force;
            let sens = law.input_sensitivity(slot, st.compression);
            // x(q0, delta(u), kappa(u)) (Eq. 6-32): dx/du through delta and kappa.
            let c = compression(
                &s0,
                &cfg.geometry[i],
                law.free_deflection(slot),
                law.sphere_curvature(slot),
            );
            let (dx_du, _) = c.input_derivatives(sens.free_deflection, sens.sphere_curvature);
            df[i] = sens.force + st.stiffness * dx_du;
        }
        Ok((e, f_at, df))
    }

    /// The KKT multipliers of step 2 of [`Patient::reference_at`] in `u` at the inputs `u`
    /// (`bm` = `d grad Pi / du`, forces `f_at`, `df` = `dF_i/du_i`) and the stationarity
    /// residual.
    fn kkt(
        &self,
        bm: &SMatrix<f64, 5, COUNT>,
        u: &PerActuator,
        f_at: &PerActuator,
        df: &PerActuator,
        shortfall: &PerActuator,
        bounds: &ForceBounds,
    ) -> Result<Kkt, PatientError> {
        // Active bounds at the solution: lower, `F_i >= F_min - t_i` (the bounds of step 2),
        // and upper, `F_i <= F_max` (side actuators at `F_max` whose lower bound is not also
        // there).
        let tol = 1e-6 * self.f_min.max(1.0);
        let lower: Vec<usize> = (0..COUNT)
            .filter(|&i| (f_at[i] - (self.f_min - shortfall[i])).abs() < tol)
            .collect();
        let upper: Vec<usize> = (0..SIDES)
            .filter(|&i| !lower.contains(&i) && (f_at[i] - bounds.max).abs() < tol)
            .collect();
        // Stationarity 2u = B^T lambda + sum mu_i dF_i/du e_i - sum nu_i dF_i/du e_i with
        // lambda free and mu, nu >= 0: the multiplier columns are projected off range(B^T)
        // and the non-negative multipliers found by non-negative least squares; lambda then
        // follows by least squares. A KKT point has a zero residual.
        let bt = DMatrix::<f64>::from_fn(COUNT, 5, |i, k| bm[(k, i)]);
        let m = lower.len() + upper.len();
        let mut d = DMatrix::<f64>::zeros(COUNT, m);
        for (c, &i) in lower.iter().enumerate() {
            d[(i, c)] = df[i];
        }
        for (c, &i) in upper.iter().enumerate() {
            d[(i, lower.len() + c)] = -df[i];
        }
        let rhs = DVector::from_iterator(COUNT, u.iter().map(|v| 2.0 * v));
        let bt_svd = bt.clone().svd(true, true);
        let project = |v: &DMatrix<f64>| -> Result<DMatrix<f64>, PatientError> {
            let c = bt_svd
                .solve(v, 1e-12)
                .map_err(|_| anatomy::equilibrium::EquilibriumError::Singular)?;
            Ok(v - &bt * c)
        };
        let pd = project(&d)?;
        let pr = project(&DMatrix::from_column_slice(COUNT, 1, rhs.as_slice()))?;
        let mult = nnls(&pd, &pr.column(0).into_owned());
        let lam = bt_svd
            .solve(&(&rhs - &d * &mult), 1e-12)
            .map_err(|_| anatomy::equilibrium::EquilibriumError::Singular)?;
        let lambda = Vector5::from_iterator(lam.iter().copied());
        let mut mu = PerActuator::zeros();
        for (c, &i) in lower.iter().enumerate() {
            mu[i] = mult[c];
        }
        let mut nu = PerActuator::zeros();
        for (c, &i) in upper.iter().enumerate() {
            nu[i] = mult[lower.len() + c];
        }
        let stationarity = (&bt * &lam + &d * &mult - rhs).norm();
        Ok(Kkt {
            lambda,
            mu,
            nu,
            stationarity,
        })
    }
}

/// Non-negative least squares `min |E m - f|`, `m >= 0` (Lawson and Hanson's active-set
/// method; the problems here have at most eight columns).
fn nnls(e: &DMatrix<f64>, f: &DVector<f64>) -> DVector<f64> {
    let n = e.ncols();
    let mut m = DVector::<f64>::zeros(n);
    let mut passive = vec![false; n];
    let scale = e.amax().max(1e-300) * f.amax().max(1e-300);
    let tol = 1e-12 * scale;
    let solve_passive = |passive: &[bool]| -> DVector<f64> {
        let cols: Vec<usize> = (0..n).filter(|&j| passive[j]).collect();
        let ep = DMatrix::<f64>::from_fn(e.nrows(), cols.len(), |r, c| e[(r, cols[c])]);
        let z = ep
            .svd(true, true)
            .solve(f, 1e-14)
            .unwrap_or_else(|_| DVector::zeros(cols.len()));
        let mut s = DVector::<f64>::zeros(n);
        for (c, &j) in cols.iter().enumerate() {
            s[j] = z[c];
        }
        s
    };
    for _ in 0..3 * n + 3 {
        let w = e.transpose() * (f - e * &m);
        let Some(j) = (0..n)
            .filter(|&j| !passive[j] && w[j] > tol)
            .max_by(|&a, &b| w[a].total_cmp(&w[b]))
        else {
            break;
        };
        passive[j] = true;
        loop {
            let s = solve_passive(&passive);
            if (0..n).filter(|&i| passive[i]).all(|i| s[i] > 0.0) {
                m = s;
                break;
            }
            let alpha = (0..n)
                .filter(|&i| passive[i] && s[i] <= 0.0)
                .map(|i| m[i] / (m[i] - s[i]))
                .fold(f64::INFINITY, f64::min);
            m += alpha * (&s - &m);
            for i in 0..n {
                if passive[i] && m[i] <= 1e-15 {
                    passive[i] = false;
                    m[i] = 0.0;
                }
            }
        }
    }
    m
}

/// The KKT multipliers of [`Patient::reference_at`] and the stationarity residual (the
/// fields of [`Reference`] of the same names).
struct Kkt {
    lambda: Vector5<f64>,
    mu: PerActuator,
    nu: PerActuator,
    stationarity: f64,
}

/// Bounds on the reference forces (see [`Patient::reference_at`]).
#[derive(Debug, Clone, Copy, PartialEq)]
struct ForceBounds {
    /// `F_min` (soft beyond what the equilibrium allows), N.
    min: f64,
    /// `F_max` of the side actuators (hard), N; may be infinite.
    max: f64,
}

/// Number of side actuators (the first six, `S_N = [I_6 0]`, Section 7-3-2).
const SIDES: usize = 6;

/// A convex QP `min 1/2 x^T P x + l^T x` s.t. `E x = e`, `A x <= c` by Clarabel; the primal
/// solution.
fn clarabel_qp(
    step: u8,
    p: &DMatrix<f64>,
    l: &DVector<f64>,
    eq: (&DMatrix<f64>, &DVector<f64>),
    ineq: (&DMatrix<f64>, &DVector<f64>),
) -> Result<DVector<f64>, PatientError> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{
        DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
        SupportedConeT, ZeroConeT,
    };
    let csc = |m: &DMatrix<f64>, upper: bool| {
        let mut colptr = vec![0];
        let mut rowval = Vec::new();
        let mut nzval = Vec::new();
        for j in 0..m.ncols() {
            let last = if upper {
                (j + 1).min(m.nrows())
            } else {
                m.nrows()
            };
            for i in 0..last {
                if m[(i, j)] != 0.0 {
                    rowval.push(i);
                    nzval.push(m[(i, j)]);
                }
            }
            colptr.push(rowval.len());
        }
        CscMatrix::new(m.nrows(), m.ncols(), colptr, rowval, nzval)
    };
    let n = p.nrows();
    let (ne, ni) = (eq.0.nrows(), ineq.0.nrows());
    let mut a = DMatrix::<f64>::zeros(ne + ni, n);
    a.rows_mut(0, ne).copy_from(eq.0);
    a.rows_mut(ne, ni).copy_from(ineq.0);
    let mut b = DVector::<f64>::zeros(ne + ni);
    b.rows_mut(0, ne).copy_from(eq.1);
    b.rows_mut(ne, ni).copy_from(ineq.1);
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .build()
        .expect("valid Clarabel settings");
    let cones: [SupportedConeT<f64>; 2] = [ZeroConeT(ne), NonnegativeConeT(ni)];
    let mut solver = DefaultSolver::new(
        &csc(p, true),
        l.as_slice(),
        &csc(&a, false),
        b.as_slice(),
        &cones,
        settings,
    )
    .map_err(|_| PatientError::Reference {
        step,
        reason: "the QP data are invalid",
    })?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            Ok(DVector::from_vec(solver.solution.x.clone()))
        }
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            Err(PatientError::Reference {
                step,
                reason: "no forces within the bounds hold the head at the reference (F >= 0, side F <= F_max)",
            })
        }
        _ => Err(PatientError::Reference {
            step,
            reason: "the QP solver did not converge",
        }),
    }
}

/// The forces of [`Patient::reference_at`] steps 1 and 2: `(F, t)` for `G F = b` (columns
/// `g`).
fn reference_forces(
    g: &[Vector5<f64>; COUNT],
    b: &Vector5<f64>,
    bounds: &ForceBounds,
) -> Result<(PerActuator, PerActuator), PatientError> {
    let n = COUNT;
    let gm = DMatrix::<f64>::from_fn(5, n, |r, c| g[c][r]);
    let bv = DVector::from_column_slice(b.as_slice());
    let sides_max = bounds.max.is_finite();
    // Step 1: x = [F, t]; min sum t_i + 1/2 eps |t|^2. The linear term makes the optimum
    // strictly complementary where no shortfall is needed (the interior-point iterates then
    // reach t = 0 to the solver's tolerance; with |t|^2 alone the multiplier of t >= 0 is
    // zero there and they stall near 1e-4 N); eps = 1e-3 /N keeps the split unique.
    let rows = 3 * n + if sides_max { SIDES } else { 0 };
    let mut a1 = DMatrix::<f64>::zeros(rows, 2 * n);
    let mut c1 = DVector::<f64>::zeros(rows);
    for i in 0..n {
        // -F_i - t_i <= -F_min; -t_i <= 0; -F_i <= 0.
        a1[(i, i)] = -1.0;
        a1[(i, n + i)] = -1.0;
        c1[i] = -bounds.min;
        a1[(n + i, n + i)] = -1.0;
        a1[(2 * n + i, i)] = -1.0;
    }
    if sides_max {
        for i in 0..SIDES {
            a1[(3 * n + i, i)] = 1.0;
            c1[3 * n + i] = bounds.max;
        }
    }
    let mut e1 = DMatrix::<f64>::zeros(5, 2 * n);
    e1.columns_mut(0, n).copy_from(&gm);
    let mut p1 = DMatrix::<f64>::zeros(2 * n, 2 * n);
    let mut l1 = DVector::<f64>::zeros(2 * n);
    for i in 0..n {
        p1[(n + i, n + i)] = 1e-3;
        l1[n + i] = 1.0;
    }
    let x1 = clarabel_qp(1, &p1, &l1, (&e1, &bv), (&a1, &c1))?;
    // Shortfalls below the solver's accuracy are zero.
    let t = PerActuator::from_fn(|i, _| {
        let v = x1[n + i];
        if v < 1e-6 {
            0.0
        } else {
            v
        }
    });
    // Step 2: min 1/2 |F|^2 with F_i >= F_min - t_i (and the same other bounds).
    let lower = PerActuator::from_fn(|i, _| (bounds.min - t[i]).max(0.0));
    let rows = n + if sides_max { SIDES } else { 0 };
    let mut a2 = DMatrix::<f64>::zeros(rows, n);
    let mut c2 = DVector::<f64>::zeros(rows);
    for i in 0..n {
        a2[(i, i)] = -1.0;
        // Below the bound by a margin: step 1's interior-point solution is accurate to ~1e-9,
        // and a force with a shortfall is pinned by the equilibrium, so a bound at exactly its
        // value would leave step 2 a feasible set of zero width. The exact active-set solve
        // below restores the bounds.
        c2[i] = -(lower[i] - if t[i] > 0.0 { 1e-4 } else { 1e-7 });
    }
    if sides_max {
        for i in 0..SIDES {
            a2[(n + i, i)] = 1.0;
            c2[n + i] = bounds.max;
        }
    }
    let x2 = clarabel_qp(
        2,
        &DMatrix::identity(n, n),
        &DVector::zeros(n),
        (&gm, &bv),
        (&a2, &c2),
    )?;
    // Active set solved exactly: forces at a bound take the bound, the others the
    // minimum-norm solution of the remaining equilibrium rows.
    let tol = 1e-5 * bounds.min.max(1.0);
    let mut f = PerActuator::from_fn(|i, _| x2[i]);
    let mut fixed = [false; COUNT];
    for i in 0..n {
        if t[i] == 0.0 && (x2[i] - lower[i]).abs() < tol {
            f[i] = lower[i];
            fixed[i] = true;
        } else if i < SIDES && sides_max && (x2[i] - bounds.max).abs() < tol {
            f[i] = bounds.max;
            fixed[i] = true;
        }
    }
    let free: Vec<usize> = (0..n).filter(|&i| !fixed[i]).collect();
    if !free.is_empty() {
        let mut r = bv.clone();
        for i in (0..n).filter(|&i| fixed[i]) {
            r -= gm.column(i) * f[i];
        }
        let gf = DMatrix::<f64>::from_fn(5, free.len(), |rr, c| gm[(rr, free[c])]);
        if let Ok(z) = gf.clone().svd(true, true).solve(&r, 1e-12) {
            let residual = (&gf * &z - &r).amax();
            let within = free.iter().enumerate().all(|(c, &i)| {
                z[c] >= lower[i] - tol && (i >= SIDES || !sides_max || z[c] <= bounds.max + tol)
            });
            if residual < 1e-10 * (1.0 + bv.amax()) && within {
                for (c, &i) in free.iter().enumerate() {
                    f[i] = z[c];
                }
            } else {
                f = PerActuator::from_fn(|i, _| x2[i]);
            }
        }
    }
    // The shortfall of the final forces (step 1's to its accuracy).
    let t = PerActuator::from_fn(|i, _| {
        if t[i] > 0.0 {
            (bounds.min - f[i]).max(0.0)
        } else {
            0.0
        }
    });
    Ok((f, t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nnls_matches_the_analytic_solution() {
        // min |E m - f|, m >= 0 with E = [1 0; 0 1; 1 1], f = [2 -1 0]: unconstrained least
        // squares gives m = (5/3, -4/3); with m2 = 0 held, (m1 - 2)^2 + 1 + m1^2 is least at
        // m1 = 1, and the gradient E^T (f - E m) = (0, -2) confirms m = (1, 0) (analytic).
        let e = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
        let f = DVector::from_column_slice(&[2.0, -1.0, 0.0]);
        let m = nnls(&e, &f);
        assert!((m[0] - 1.0).abs() < 1e-14 && m[1] == 0.0, "{m}");
        // An interior solution is the plain least-squares one: f = E (1, 2).
        let f = &e * DVector::from_column_slice(&[1.0, 2.0]);
        let m = nnls(&e, &f);
        assert!(
            (m[0] - 1.0).abs() < 1e-14 && (m[1] - 2.0).abs() < 1e-14,
            "{m}"
        );
    }
}
