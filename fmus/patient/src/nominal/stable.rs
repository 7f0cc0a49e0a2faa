//! The stable equilibrium for the linearisation: the search from a start, the escapes from a
//! saddle along its direction of negative curvature, and the tests that end an escape that
//! crawls or is back at its saddle; the forces of the nominal model at a configuration.

use controller::{Forces, Joints, ModelError, Pistons, Pose};
use nalgebra::{SMatrix, Vector3};

use anatomy::actuator::COUNT;

use crate::model::{forces_at, Configuration, Patient};
use crate::PatientError;

use super::err;

/// Distances (rad / m along the unit eigenvector of the Hessian's most negative eigenvalue)
/// from a saddle at which the equilibrium search is restarted ([`Patient::stable_solution`]).
const ESCAPE_STEPS: [f64; 3] = [0.01, 0.03, 0.1];

/// An escape search ([`Patient::stable_solution`]) gives up as crawling when, after
/// [`CRAWL_AFTER`] accepted steps, the last [`CRAWL_WINDOW`] steps have not cut `||grad Pi||`
/// by [`CRAWL_FACTOR`] and the Hessian there is indefinite. Where the potential is not
/// convex (the head rolling on the back pair with one back membrane off its contact, as at
/// the saddles of the Controller FMU bench's breakdown at a 1.2 deg / 2.5 mm offset) the
/// step the damping lets through is short along the negative-curvature direction, and
/// Levenberg-Marquardt crawls (`||grad Pi||` -1..-4 % a step) back to the saddle, or stalls
/// at a side membrane's contact onset (`x = 0`, a kink of the law where `||grad Pi||` has a
/// local minimum that is no equilibrium) until the damping reaches its limit, or takes all
/// 100 steps. In that breakdown no escape search found a stable equilibrium; in the
/// parameter-estimation test every search took the same course with and without this test.
/// (A search from `start` is not cut: 2 of its 982 there crawled 25 steps to a stable one.)
/// The step check's search ([`Patient::equilibrium_point_in`]) gives up by the same test.
const CRAWL_AFTER: usize = 20;
/// See [`CRAWL_AFTER`].
const CRAWL_WINDOW: usize = 10;
/// See [`CRAWL_AFTER`].
const CRAWL_FACTOR: f64 = 0.1;

/// The crawl test of [`CRAWL_AFTER`] for one search (it keeps the residuals it was asked
/// about).
fn crawling() -> impl FnMut(usize, &Joints, &anatomy::equilibrium::Evaluation) -> bool {
    let mut norms: Vec<f64> = Vec::new();
    move |_, _, e| {
        norms.push(e.gradient.norm());
        let n = norms.len() - 1;
        n >= CRAWL_AFTER
            && norms[n] > CRAWL_FACTOR * norms[n - CRAWL_WINDOW]
            && (0.5 * (e.hessian + e.hessian.transpose()))
                .symmetric_eigenvalues()
                .min()
                < 0.0
    }
}

/// An escape search ([`Patient::stable_solution`]) is back at the saddle it left when its
/// iterate is this close to it (largest component, m or rad): there Levenberg-Marquardt
/// converges to that saddle (nondegenerate, |smallest eigenvalue| of a few N m), a result
/// the escape discards.
const BACK_AT_SADDLE: f64 = 1e-7;

impl Patient {
    /// The equilibrium searched from `start`, falling back to the placed head, for the
    /// linearisation ([`controller::NominalModel::equilibrium_near`]): a *stable* one. The
    /// solver finds stationary points of the potential (Eq. 6-24), and from a start far from
    /// the nominal model's own equilibrium (the EKF's estimate of `q` while the nominal
    /// parameters are off, e.g. the neck 10 % short at the first fraction of Eq. 7-40) Newton
    /// can converge to a saddle (seen: smallest Hessian eigenvalue -7 N m, the neck joints
    /// bent 0.34 rad against 0.08 rad at the stable equilibrium from the placed head). A
    /// saddle is no configuration the head rests in: linearised there, `M_k`, `N_k` are
    /// meaningless and the step check, which asks for a stable equilibrium reached from it
    /// ([`Patient::equilibrium_point_in`]), refuses every step, so the correction is held
    /// for good. Order: stable from `start`; stable from the placed head; else the first
    /// that converged (from `start`), as before. The escapes from a saddle give up when they
    /// are back at their saddle ([`BACK_AT_SADDLE`]) or crawl ([`CRAWL_AFTER`]); the
    /// searches from `start` and from the placed head run their 100 steps.
    pub(super) fn stable_solution(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<crate::model::Solution, PatientError> {
        self.stable_solution_with(cfg, couch, &self.law(pistons)?, start)
    }

    /// [`Patient::stable_solution`] with the membrane law given ([`Patient::solve_with`]).
    pub(super) fn stable_solution_with(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        law: &crate::law::MembraneLaw,
        start: &Joints,
    ) -> Result<crate::model::Solution, PatientError> {
        let stable = |s: &crate::model::Solution| {
            matches!(
                s.equilibrium.stability_margin().partial_cmp(&0.0),
                Some(std::cmp::Ordering::Greater)
            )
        };
        // From a saddle the head rolls off along the direction of negative curvature: search
        // again from either side of it, and keep the stable equilibrium nearest `start`.
        let escape = |saddle: &crate::model::Solution| -> Option<crate::model::Solution> {
            let h = saddle.equilibrium.hessian;
            let eig = (0.5 * (h + h.transpose())).symmetric_eigen();
            let i = eig.eigenvalues.imin();
            let v = eig.eigenvectors.column(i).into_owned();
            let qs = saddle.equilibrium.q;
            for step in ESCAPE_STEPS {
                let best = [1.0, -1.0]
                    .iter()
                    .filter_map(|sign| {
                        let q = qs + v * (sign * step);
                        let mut crawl = crawling();
                        let give_up =
                            |n: usize, q: &Joints, e: &anatomy::equilibrium::Evaluation| {
                                (q - qs).amax() < BACK_AT_SADDLE || crawl(n, q, e)
                            };
                        self.solve_until_with(cfg, couch, law, &q, give_up)
                            .ok()
                            .filter(stable)
                    })
                    .min_by(|a, b| {
                        let da = (a.equilibrium.q - start).norm();
                        let db = (b.equilibrium.q - start).norm();
                        da.total_cmp(&db)
                    });
                if best.is_some() {
                    return best;
                }
            }
            None
        };
        // A stable solution, or the stable one an escape from it finds.
        let settled = |r: &Result<crate::model::Solution, PatientError>| match r {
            Ok(s) if stable(s) => Some(s.clone()),
            Ok(s) => escape(s),
            Err(_) => None,
        };
        let from_start = self.solve_with(cfg, couch, law, start);
        if let Some(s) = settled(&from_start) {
            return Ok(s);
        }
        let placed = self.solve_with(cfg, couch, law, &cfg.placed);
        if let Some(s) = settled(&placed) {
            return Ok(s);
        }
        from_start.or(placed)
    }

    /// [`Patient::solve_from`] without an external moment, with the membrane law at the
    /// inputs given (`law`, [`Patient::law`]), so that several solves and the Jacobians at
    /// one input share its free inflations and contact states (the result depends on the
    /// contact states it starts from only at the round-off of the contact solve).
    pub(super) fn solve_with(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        law: &crate::law::MembraneLaw,
        start: &Joints,
    ) -> Result<crate::model::Solution, PatientError> {
        self.solve_until_with(cfg, couch, law, start, |_, _, _| false)
    }

    /// [`Patient::solve_with`] that gives up when `give_up` says so
    /// ([`Problem::solve_until`]).
    fn solve_until_with(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        law: &crate::law::MembraneLaw,
        start: &Joints,
        give_up: impl FnMut(usize, &Joints, &anatomy::equilibrium::Evaluation) -> bool,
    ) -> Result<crate::model::Solution, PatientError> {
        self.solve_in_law(cfg, couch, law, &Vector3::zeros(), start, give_up)
    }

    /// [`controller::NominalModel::equilibrium_point_near`] in configuration `cfg`.
    pub fn equilibrium_point_in(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Joints, ModelError> {
        // Only from `start`, without the fallback to the placed head: the controller's step
        // check asks whether the head can move continuously from where it is to a stable
        // equilibrium, as the plant (the Anatomy FMU) solves from its last equilibrium. A
        // search that crawls ([`CRAWL_AFTER`]) gives up: in the two-ROI co-simulation (40
        // trials) and the parameter-estimation test every step-check search longer than 20
        // steps ended on a saddle (26-62 steps) or failed (71-100), refused either way.
        // (`Patient::solve_in_law` without a moment, as `Patient::solve_from`.)
        let law = self.law(pistons).map_err(err)?;
        let sol = self
            .solve_until_with(cfg, couch, &law, start, crawling())
            .map_err(err)?;
        let margin = sol.equilibrium.stability_margin();
        // (NaN-safe: a non-finite margin is not stable either.)
        if !matches!(margin.partial_cmp(&0.0), Some(std::cmp::Ordering::Greater)) {
            return Err(ModelError(format!(
                "the equilibrium reached from q = {:?} is not stable (smallest Hessian eigenvalue {margin:e})",
                start.as_slice()
            )));
        }
        Ok(sol.equilibrium.q)
    }

    /// [`controller::NominalModel::forces`] at the contacts of configuration `cfg`.
    pub fn forces_in(
        &self,
        cfg: &Configuration,
        q: &Joints,
        pistons: &Pistons,
    ) -> Result<Forces, ModelError> {
        self.forces_with(cfg, &self.law(pistons).map_err(err)?, q)
    }

    /// [`Patient::forces_in`] with the membrane law at the inputs given.
    pub(super) fn forces_with(
        &self,
        cfg: &Configuration,
        law: &crate::law::MembraneLaw,
        q: &Joints,
    ) -> Result<Forces, ModelError> {
        let contact: &dyn anatomy::contact::ContactLaw = match self.contact.kind {
            anatomy::contact::ContactKind::Point => &anatomy::contact::POINT,
            // Only the normal compression is asked for: the anchors do not matter.
            anatomy::contact::ContactKind::Stuck => {
                &anatomy::contact::StuckPatch::at([Vector3::zeros(); COUNT])
            }
        };
        let (force, d_joints, du) = forces_at(&self.model, cfg, law, q, contact);
        if !force.iter().all(|f| f.is_finite()) {
            return Err(ModelError(format!(
                "actuator forces are not finite at q = {:?} (compression beyond the membrane's range)",
                q.as_slice()
            )));
        }
        Ok(Forces {
            force,
            d_joints,
            d_pistons: SMatrix::<f64, COUNT, COUNT>::from_diagonal(&du),
        })
    }
}
