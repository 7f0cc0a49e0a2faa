//! The linearised system of Eq. (7-5), its controllability normal form (Eq. 7-19), the
//! steady-state correction gain `M_k` (Eq. 7-25), the force sensitivity `N_k` (Eq. 7-27) and
//! the observability test of Eqs. (7-9), (7-10).
//!
//! `A_k` is singular (`I - A_k` is not invertible, Eq. 7-6), so `M_k` is computed on the
//! controllable subsystem. `T` comes from an SVD of `[B AB]` (Eq. 7-17): its left singular
//! vectors with non-zero singular value span the controllable subspace. The structure is
//! known (range `B` = all `p^c` and `q` directions when `rank dq/du^m = 5`, and `AB = 0`, so
//! `A_11 = 0` and `M_k = C_k B_k + D_k`); [`Linearisation::steady_state_gain_structured`]
//! evaluates that closed form, and a test checks the SVD route against it.

use nalgebra::{DMatrix, SMatrix};

use crate::model::{Equilibrium, Forces, ModelError, NominalModel};
use crate::{Input, State, ACTUATORS, INPUT_DIM, STATE_DIM};

/// `A_k, B_k, C_k, D_k` of Eqs. (7-5), (7-23).
#[derive(Debug, Clone, PartialEq)]
pub struct Linearisation {
    /// `df/dx` (17x17): `[0 0 0; 0 I 0; 0 dq_eq/dp^b 0]`.
    pub a: SMatrix<f64, STATE_DIM, STATE_DIM>,
    /// `df/du` (17x14): `[I 0; 0 0; dq_eq/du^c dq_eq/du^m]`.
    pub b: SMatrix<f64, STATE_DIM, INPUT_DIM>,
    /// `dg/dx` (6n x 17).
    pub c: DMatrix<f64>,
    /// `dg/du` (6n x 14), zero in Eq. (7-5).
    pub d: DMatrix<f64>,
}

/// The controllability normal form `dz = T dx`, Eqs. (7-19), (7-20).
#[derive(Debug, Clone, PartialEq)]
pub struct NormalForm {
    /// Orthogonal `T` (17x17); its first `rank` rows span the controllable subspace.
    pub t: SMatrix<f64, STATE_DIM, STATE_DIM>,
    /// Number of controllable modes (11 for the thesis' structure).
    pub rank: usize,
    pub a11: DMatrix<f64>,
    pub a12: DMatrix<f64>,
    pub a21: DMatrix<f64>,
    pub a22: DMatrix<f64>,
    pub b1: DMatrix<f64>,
    pub b2: DMatrix<f64>,
    pub c1: DMatrix<f64>,
    pub c2: DMatrix<f64>,
}

impl Linearisation {
    /// Eq. (7-5) from the equilibrium Jacobians and the output Jacobian `C_k`.
    pub fn from_jacobians(eq: &Equilibrium, c: DMatrix<f64>) -> Self {
        let mut a = SMatrix::<f64, STATE_DIM, STATE_DIM>::zeros();
        for i in 0..6 {
            a[(6 + i, 6 + i)] = 1.0;
        }
        a.fixed_view_mut::<5, 6>(12, 6).copy_from(&eq.d_body);
        let mut b = SMatrix::<f64, STATE_DIM, INPUT_DIM>::zeros();
        for i in 0..6 {
            b[(i, i)] = 1.0;
        }
        b.fixed_view_mut::<5, 6>(12, 0).copy_from(&eq.d_couch);
        b.fixed_view_mut::<5, 8>(12, 6).copy_from(&eq.d_pistons);
        let d = DMatrix::zeros(c.nrows(), INPUT_DIM);
        Self { a, b, c, d }
    }

    /// Linearise the model at `(x, u)`, Eq. (7-5). The equilibrium Jacobians are evaluated at
    /// `(u^c, p^b, u^m)` (the equilibrium reached from `x`'s `q`) and `C_k` at `x`.
    pub fn at<M: NominalModel + ?Sized>(
        model: &M,
        x: &State,
        u: &Input,
    ) -> Result<Self, ModelError> {
        let eq = model.equilibrium_near(
            &crate::couch_command_of(u),
            &crate::body_of(x),
            &crate::pistons_of(u),
            &crate::joints_of(x),
        )?;
        let c = model.output_jacobian(x, u);
        Self::checked(eq, c)
    }

    /// [`Linearisation::from_jacobians`] after refusing non-finite model data: model data
    /// enters the controller here, once, rather than reaching the SVDs and the QP downstream.
    pub fn checked(eq: Equilibrium, c: DMatrix<f64>) -> Result<Self, ModelError> {
        let finite = |m: &[f64]| m.iter().all(|v| v.is_finite());
        if !(finite(eq.q.as_slice())
            && finite(eq.d_couch.as_slice())
            && finite(eq.d_body.as_slice())
            && finite(eq.d_pistons.as_slice())
            && finite(c.as_slice()))
        {
            return Err(ModelError(
                "nominal model returned a non-finite equilibrium or Jacobian".into(),
            ));
        }
        Ok(Self::from_jacobians(&eq, c))
    }

    /// The controllability normal form from an SVD of `[B AB]` (Eq. 7-17): singular values
    /// below `rank_tol * sigma_max` count as zero.
    pub fn normal_form(&self, rank_tol: f64) -> NormalForm {
        let ab = self.a * self.b;
        let mut k = DMatrix::zeros(STATE_DIM, 2 * INPUT_DIM);
        k.view_mut((0, 0), (STATE_DIM, INPUT_DIM))
            .copy_from(&self.b);
        k.view_mut((0, INPUT_DIM), (STATE_DIM, INPUT_DIM))
            .copy_from(&ab);
        // 17x28: U is 17x17 (all left singular vectors).
        let svd = k.svd(true, false);
        let u = svd.u.expect("u computed");
        let sv = &svd.singular_values;
        let mut order: Vec<usize> = (0..STATE_DIM).collect();
        order.sort_by(|&i, &j| sv[j].total_cmp(&sv[i]));
        let s_max = sv[order[0]];
        let rank = order.iter().filter(|&&i| sv[i] > rank_tol * s_max).count();
        let mut t = SMatrix::<f64, STATE_DIM, STATE_DIM>::zeros();
        for (row, &i) in order.iter().enumerate() {
            t.set_row(row, &u.column(i).transpose());
        }
        let td = DMatrix::from_column_slice(STATE_DIM, STATE_DIM, t.as_slice());
        let ad = DMatrix::from_column_slice(STATE_DIM, STATE_DIM, self.a.as_slice());
        let bd = DMatrix::from_column_slice(STATE_DIM, INPUT_DIM, self.b.as_slice());
        let a_bar = &td * ad * td.transpose(); // T A T^-1 with T orthogonal
        let b_bar = &td * bd;
        let c_bar = &self.c * td.transpose();
        let r = rank;
        let nu = STATE_DIM - r;
        NormalForm {
            t,
            rank,
            a11: a_bar.view((0, 0), (r, r)).into_owned(),
            a12: a_bar.view((0, r), (r, nu)).into_owned(),
            a21: a_bar.view((r, 0), (nu, r)).into_owned(),
            a22: a_bar.view((r, r), (nu, nu)).into_owned(),
            b1: b_bar.view((0, 0), (r, INPUT_DIM)).into_owned(),
            b2: b_bar.view((r, 0), (nu, INPUT_DIM)).into_owned(),
            c1: c_bar.columns(0, r).into_owned(),
            c2: c_bar.columns(r, nu).into_owned(),
        }
    }

    /// `M_k = C_1 (I - A_11)^-1 B_1 + D_k`, Eq. (7-25), via the normal form. `None` if
    /// `I - A_11` is singular.
    pub fn steady_state_gain(&self, rank_tol: f64) -> Option<DMatrix<f64>> {
        let nf = self.normal_form(rank_tol);
        let i_a = DMatrix::identity(nf.rank, nf.rank) - &nf.a11;
        let x = i_a.lu().solve(&nf.b1)?;
        Some(&nf.c1 * x + &self.d)
    }

    /// `M_k` from the known structure: `A_11 = 0` on range `B`, so `M_k = C_k B_k + D_k`
    /// = `[I + J_i dq/du^c, J_i dq/du^m]` per ROI block (Eqs. 7-5, 7-25).
    pub fn steady_state_gain_structured(&self) -> DMatrix<f64> {
        let bd = DMatrix::from_column_slice(STATE_DIM, INPUT_DIM, self.b.as_slice());
        &self.c * bd + &self.d
    }
}

/// Force sensitivity `N_k = dF/dq dq_eq/du + dF/du` (8x14), Eq. (7-27). The forces depend on
/// the couch input only through `q`.
pub fn force_sensitivity(eq: &Equilibrium, f: &Forces) -> SMatrix<f64, ACTUATORS, INPUT_DIM> {
    let mut n = SMatrix::<f64, ACTUATORS, INPUT_DIM>::zeros();
    n.fixed_view_mut::<8, 6>(0, 0)
        .copy_from(&(f.d_joints * eq.d_couch));
    n.fixed_view_mut::<8, 8>(0, 6)
        .copy_from(&(f.d_joints * eq.d_pistons + f.d_pistons));
    n
}

/// Numerical rank of a matrix: singular values above `rank_tol * sigma_max`.
pub fn numerical_rank(m: &DMatrix<f64>, rank_tol: f64) -> usize {
    // nalgebra's SVD does not terminate on NaN/inf entries; a matrix that is not finite
    // carries no usable direction, so it has rank 0 here (the caller then asks for a repeat).
    if m.is_empty() || !m.iter().all(|v| v.is_finite()) {
        return 0;
    }
    let s = m.clone().svd(false, false).singular_values;
    let smax = s.max();
    if smax <= 0.0 {
        return 0;
    }
    s.iter().filter(|&&v| v > rank_tol * smax).count()
}

/// Observability condition of Eq. (7-10): more than one ROI observed and the stacked geometric
/// Jacobians of the observed ROIs of rank 5 (which, for a kinematic chain, needs the skull,
/// Eq. 7-11).
pub fn thesis_observable(
    jacobians: &[nalgebra::Matrix6x5<f64>],
    observed: &[bool],
    rank_tol: f64,
) -> bool {
    let rows: Vec<_> = jacobians
        .iter()
        .zip(observed)
        .filter(|(_, &o)| o)
        .map(|(j, _)| j)
        .collect();
    if rows.len() < 2 {
        return false;
    }
    let mut stacked = DMatrix::zeros(6 * rows.len(), 5);
    for (i, j) in rows.iter().enumerate() {
        stacked.view_mut((6 * i, 0), (6, 5)).copy_from(*j);
    }
    numerical_rank(&stacked, rank_tol) == 5
}

/// Rank of the observability matrix `[C; CA]` of Eq. (7-9) restricted to the observed ROIs
/// (`A^m = A` for m > 0 in Eq. 7-6, so two blocks suffice for the simplified system; for the
/// full `A_k` of Eq. (7-5) the test uses `[C; CA; CA^2]`).
pub fn observability_rank(lin: &Linearisation, observed: &[bool], rank_tol: f64) -> usize {
    let rows: Vec<usize> = observed
        .iter()
        .enumerate()
        .filter(|(_, &o)| o)
        .flat_map(|(i, _)| 6 * i..6 * i + 6)
        .collect();
    if rows.is_empty() {
        return 0;
    }
    let c = lin.c.select_rows(&rows);
    let ad = DMatrix::from_column_slice(STATE_DIM, STATE_DIM, lin.a.as_slice());
    let ca = &c * &ad;
    let ca2 = &ca * &ad;
    let mut o = DMatrix::zeros(3 * c.nrows(), STATE_DIM);
    o.rows_mut(0, c.nrows()).copy_from(&c);
    o.rows_mut(c.nrows(), c.nrows()).copy_from(&ca);
    o.rows_mut(2 * c.nrows(), c.nrows()).copy_from(&ca2);
    numerical_rank(&o, rank_tol)
}

#[cfg(test)]
mod tests {
    #[test]
    fn numerical_rank_of_a_non_finite_matrix_is_zero_and_terminates() {
        // Regression: nalgebra's SVD loops forever on NaN; a 100-trial run hung here.
        let mut m = DMatrix::<f64>::identity(6, 5);
        assert_eq!(numerical_rank(&m, 1e-9), 5);
        m[(2, 3)] = f64::NAN;
        assert_eq!(numerical_rank(&m, 1e-9), 0);
        m[(2, 3)] = f64::INFINITY;
        assert_eq!(numerical_rank(&m, 1e-9), 0);
    }

    use super::*;
    use crate::model::Roi;
    use crate::synthetic::LinearModel;
    use crate::testutil::*;
    use crate::{input, Pistons, Pose};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn lin_at(model: &LinearModel, seed: u64) -> (Linearisation, State, Input) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let pistons = model.u_ref.map(|v| v) + Pistons::from_fn(|_, _| 0.05 * n(&mut rng));
        let u = input(&Pose::from_fn(|_, _| 1e-3 * n(&mut rng)), &pistons);
        let x = true_state(model, &u, &body_offset(&mut rng, 1.0));
        (Linearisation::at(model, &x, &u).unwrap(), x, u)
    }

    /// f(x, u) of Eq. (7-4) evaluated through the model.
    fn f(model: &LinearModel, x: &State, u: &Input) -> State {
        let eq = model
            .equilibrium(
                &crate::couch_command_of(u),
                &crate::body_of(x),
                &crate::pistons_of(u),
            )
            .unwrap();
        crate::state(&crate::couch_command_of(u), &crate::body_of(x), &eq.q)
    }

    #[test]
    fn a_b_c_match_central_differences_of_f_and_g() {
        // Expected: central differences of Eq. (7-4) (exact up to round-off for the affine model).
        let model = LinearModel::two_roi(1);
        let (lin, x, u) = lin_at(&model, 2);
        let h = 1e-6;
        for j in 0..STATE_DIM {
            let mut xp = x;
            let mut xm = x;
            xp[j] += h;
            xm[j] -= h;
            let da = (f(&model, &xp, &u) - f(&model, &xm, &u)) / (2.0 * h);
            let dc = (model.output(&xp, &u) - model.output(&xm, &u)) / (2.0 * h);
            assert!((da - lin.a.column(j)).amax() < 1e-8, "A column {j}");
            assert!((dc - lin.c.column(j)).amax() < 1e-8, "C column {j}");
        }
        for j in 0..INPUT_DIM {
            let mut up = u;
            let mut um = u;
            up[j] += h;
            um[j] -= h;
            let db = (f(&model, &x, &up) - f(&model, &x, &um)) / (2.0 * h);
            assert!((db - lin.b.column(j)).amax() < 1e-8, "B column {j}");
        }
        assert_eq!(lin.d.amax(), 0.0, "D = 0 in Eq. (7-5)");
    }

    #[test]
    fn normal_form_separates_eleven_controllable_modes_and_gives_the_structured_m() {
        // Expected: rank K = 6 + 5 = 11 (Section 7-2-3); A_21 = 0, B_2 = 0 (Eq. 7-19);
        // M via Eq. (7-25) equals the closed form C B (A_11 = 0, module docs).
        let model = LinearModel::two_roi(3);
        let (lin, _, _) = lin_at(&model, 4);
        let nf = lin.normal_form(1e-9);
        assert_eq!(nf.rank, 11);
        assert!(nf.a21.amax() < 1e-12, "A_21 = {}", nf.a21.amax());
        assert!(nf.b2.amax() < 1e-12, "B_2 = {}", nf.b2.amax());
        assert!(nf.a11.amax() < 1e-12, "A_11 = {}", nf.a11.amax());
        let tt = nf.t * nf.t.transpose();
        assert!((tt - SMatrix::<f64, 17, 17>::identity()).amax() < 1e-12);
        // The uncontrollable modes are the body offset: eigenvalues of A_22 are 1 (Eq. 7-6).
        let eig = nf.a22.clone().symmetric_eigenvalues();
        assert!(eig.iter().all(|&e| (e - 1.0).abs() < 1e-9), "{eig}");
        let m = lin.steady_state_gain(1e-9).unwrap();
        let ms = lin.steady_state_gain_structured();
        assert!(
            (&m - &ms).amax() < 1e-12 * ms.amax(),
            "{}",
            (&m - &ms).amax()
        );
    }

    #[test]
    fn m_has_three_zero_singular_values_from_the_opposing_pairs() {
        // Expected: "M_k has three singular values that are zero ... opposing actuators"
        // (Section 7-3-1); null vectors e_(2i-1) + e_2i of the pistons (synthetic model docs).
        let model = LinearModel::two_roi(5);
        let (lin, _, _) = lin_at(&model, 6);
        let m = lin.steady_state_gain_structured();
        let s = m.clone().svd(false, false).singular_values;
        let smax = s.max();
        let zero = s.iter().filter(|&&v| v < 1e-12 * smax).count();
        // 12 rows: rank 11 leaves 14 - 11 = 3 zero singular values of the 14 inputs.
        assert_eq!(numerical_rank(&m, 1e-9), 11);
        assert_eq!(zero + (14 - s.len()), 3, "{s}");
        for pair in 0..3 {
            let mut v = DMatrix::zeros(14, 1);
            v[(6 + 2 * pair, 0)] = 1.0;
            v[(7 + 2 * pair, 0)] = 1.0;
            assert!((&m * v).amax() < 1e-12 * smax);
        }
    }

    #[test]
    fn n_matches_finite_differences_of_the_equilibrium_force() {
        // Expected: central differences of F(q_eq(u), u^m), Eq. (7-27).
        let model = LinearModel::two_roi(7);
        let (_, x, u) = lin_at(&model, 8);
        let force_at = |u: &Input| {
            let eq = model
                .equilibrium(
                    &crate::couch_command_of(u),
                    &crate::body_of(&x),
                    &crate::pistons_of(u),
                )
                .unwrap();
            model.forces(&eq.q, &crate::pistons_of(u)).unwrap().force
        };
        let eq = model
            .equilibrium(
                &crate::couch_command_of(&u),
                &crate::body_of(&x),
                &crate::pistons_of(&u),
            )
            .unwrap();
        let n = force_sensitivity(&eq, &model.forces(&eq.q, &crate::pistons_of(&u)).unwrap());
        let h = 1e-6;
        for j in 0..INPUT_DIM {
            let mut up = u;
            let mut um = u;
            up[j] += h;
            um[j] -= h;
            let d = (force_at(&up) - force_at(&um)) / (2.0 * h);
            assert!((d - n.column(j)).amax() < 1e-5 * n.amax(), "column {j}");
        }
        let nd = DMatrix::from_column_slice(8, 14, n.as_slice());
        // The spring model: rank 8 (synthetic module docs); the paired variant: rank 5 as in
        // Section 7-3-2.
        let s = nd.clone().svd(false, false).singular_values;
        eprintln!(
            "singular values of N_k (spring model): {:.3?}",
            s.as_slice()
        );
        assert_eq!(numerical_rank(&nd, 1e-9), 8);
        let paired = LinearModel::two_roi(7).with_paired_forces();
        let f = paired.forces(&eq.q, &crate::pistons_of(&u)).unwrap();
        let np = force_sensitivity(&eq, &f);
        let npd = DMatrix::from_column_slice(8, 14, np.as_slice());
        eprintln!(
            "singular values of N_k (paired): {:.3?}",
            npd.clone().svd(false, false).singular_values.as_slice()
        );
        assert_eq!(numerical_rank(&npd, 1e-9), 5);
        // The side forces of a pair move together.
        for p in 0..3 {
            assert!((np.row(2 * p) - np.row(2 * p + 1)).amax() < 1e-12);
        }
    }

    #[test]
    fn thesis_observability_rule_equals_rank_of_the_observability_matrix() {
        // Expected: Eq. (7-10) <=> rank [C; CA; CA^2] = 17 (Eq. 7-9), for every ROI subset.
        let model = LinearModel::new(&[Roi::Body, Roi::C5, Roi::C2, Roi::Skull], 9);
        let (lin, x, _) = lin_at(&model, 10);
        let jac = model.kinematic_jacobians(&crate::joints_of(&x));
        assert_eq!(
            numerical_rank(&DMatrix::from_column_slice(6, 5, jac[3].as_slice()), 1e-9),
            5
        );
        let mut observable_sets = 0;
        for mask in 0u32..16 {
            let obs: Vec<bool> = (0..4).map(|i| mask & (1 << i) != 0).collect();
            let rule = thesis_observable(&jac, &obs, 1e-9);
            let full = observability_rank(&lin, &obs, 1e-9) == 17;
            assert_eq!(rule, full, "mask {obs:?}");
            // Without the skull (end-effector) never observable, Eq. (7-11).
            if !obs[3] {
                assert!(!rule);
            }
            observable_sets += rule as usize;
        }
        // The skull with any of the 7 non-empty subsets of the others.
        assert_eq!(observable_sets, 7);
    }
}
