//! The patient as the controller's nominal model (Eq. 7-4) and its parametric form (Section 7-4).
//!
//! * `output`: `y_i = p^c + p^b + c_i(q)` with the pose sum of Eq. (7-3).
//! * `equilibrium(u^c, p^b, u^m)`: [`Patient::configure`] for `p^b` (placement + ray cast),
//!   then the coupled equilibrium. Jacobians:
//!   - `d q_eq / d u^m`: implicit function theorem, `-H^-1 d2Pi/dq du` (Eq. 7-18), from the
//!     anatomy's analytic mixed Hessian with the membranes' `u`-derivatives;
//!   - `d q_eq / d u^c`: the couch rotation turns gravity (Eq. 6-26):
//!     `H^-1 J_cog^T d f_g'/d u^c`, with `d f_g'/d u^c` by central differences of the rotation
//!     (step 1e-7 rad); the couch translation does not act;
//!   - `d q_eq / d p^b`: implicit function theorem, `-H^-1 d(grad Pi)/d p^b` at fixed `q`,
//!     the partial derivative by central differences (step 1e-6 rad / m) of the gradient
//!     through placement (to first order, by the placement's own implicit function theorem)
//!     and ray cast. The ray cast is piecewise linear over the mesh facets, so this is the
//!     derivative on the current facets.
//! * `forces_at(p^b, q, u^m)`: at the contacts of the configuration for `p^b`
//!   ([`Patient::configure`]); `forces(q, u^m)` at those of [`Patient::body_offset`].
//!   `dF/dq = k dx/dq` and the diagonal `dF/du = dF/du|_x + k dx/du`.

use controller::{
    Equilibrium, Forces, Input, Joints, ModelError, NominalModel, ParametricModel, Pistons, Pose,
    Roi, State,
};
use nalgebra::{
    DMatrix, DVector, Matrix3, Matrix5, Matrix5x6, Matrix6, Matrix6x5, SMatrix, Vector3, Vector5,
};

use anatomy::actuator::{ActuatorGeometry, COUNT};
use anatomy::chain::ChainState;
use anatomy::contact::StuckPatch;
use anatomy::equilibrium::Problem;
use anatomy::lower_neck::roi_output;
use anatomy::mesh::{geometry, Contact};
use anatomy::neck::Link;
use anatomy::placement::{place_head, skull_in_device};
use anatomy::pose::transform_from_pose;
use anatomy::pose::{angle_rate_map, angular_velocity_map, compose, rotation_from_angles, skew};
use anatomy::Coordinates;

use crate::model::{anatomy_roi, forces_at, Configuration, Parameters, Patient};
use crate::PatientError;

fn err(e: PatientError) -> ModelError {
    ModelError(e.to_string())
}

/// An angle wrapped to `(-pi, pi]` (as the placement residual of Eq. 6-20).
fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a.rem_euclid(t);
    if r > std::f64::consts::PI {
        r - t
    } else {
        r
    }
}

impl Patient {
    /// The ROI poses `c_i(q)` (body frame) in the order of [`Patient::rois`].
    pub fn roi_poses(&self, q: &Joints) -> Result<Vec<Pose>, PatientError> {
        self.rois
            .iter()
            .map(|r| Ok(roi_output(&self.model, &self.lower, q, anatomy_roi(*r))?.pose))
            .collect()
    }

    /// The configuration for a body offset `body` close to that of `cfg`: the head placed by
    /// Eq. (6-20) from `cfg`'s placed head, and each actuator's axis intersected with the
    /// plane of the facet it hits in `cfg` (the ray cast's surface is piecewise flat, so for
    /// a small change this is the ray cast itself, without searching the mesh). For the
    /// derivatives with respect to the body offset.
    pub fn configure_near(
        &self,
        cfg: &Configuration,
        body: &Pose,
    ) -> Result<Configuration, PatientError> {
        let placed = place_head(
            &self.model,
            &self.device_centre,
            &self.seated(body),
            &cfg.placed,
            &self.placement,
        )?;
        Ok(self.configure_placed(cfg, body, &placed.q))
    }

    /// [`Patient::configure_near`] with the head placed at `placed` instead of by Eq. (6-20)
    /// (the derivatives with respect to the body offset take the placement to first order,
    /// [`Patient::placement_sensitivity`]).
    pub fn configure_placed(
        &self,
        cfg: &Configuration,
        body: &Pose,
        placed: &Coordinates,
    ) -> Configuration {
        self.configure_placed_from(cfg, &self.model.forward(&cfg.placed), body, placed)
    }

    /// [`Patient::configure_placed`] with the chain state at `cfg.placed` given (`old`, the
    /// same for every difference of one derivative).
    fn configure_placed_from(
        &self,
        cfg: &Configuration,
        old: &ChainState<5>,
        body: &Pose,
        placed: &Coordinates,
    ) -> Configuration {
        let new = self.model.forward(placed);
        let hb_inv = transform_from_pose(&self.seated(body)).inverse();
        let contacts: Vec<Contact> = (0..COUNT)
            .map(|i| {
                let c0 = &cfg.contacts[i];
                // The part the ray was cast on: the head mesh moves with the skull, the neck
                // mesh with C2 (anatomy::mesh::contacts).
                let cast = if c0.geometry.link == Link::Skull {
                    Link::Skull
                } else {
                    Link::C2
                };
                let g0 = old.link_motion(cast.index());
                let g = new.link_motion(cast.index());
                let p_ref = g0.inverse_transform_point(&c0.point.into()).coords;
                let n_ref = g0.rotation.inverse() * c0.normal;
                let pl = &self.layout[i];
                let base = hb_inv.transform_point(&pl.base.into()).coords;
                let axis = hb_inv.rotation * pl.axis;
                let o = g.inverse_transform_point(&base.into()).coords;
                let d = g.rotation.inverse() * axis;
                let t = n_ref.dot(&(p_ref - o)) / n_ref.dot(&d);
                let hit = o + t * d;
                let point = g.transform_point(&hit.into()).coords;
                let normal = g.rotation * n_ref;
                let (link, contact) = if c0.geometry.link == Link::LowerNeck {
                    let g_low = new.link_motion(Link::LowerNeck.index());
                    (
                        Link::LowerNeck,
                        g_low.inverse_transform_point(&point.into()).coords,
                    )
                } else {
                    (cast, hit)
                };
                Contact {
                    geometry: ActuatorGeometry {
                        base,
                        axis,
                        link,
                        contact,
                    },
                    point,
                    normal,
                    stroke: (point - base).dot(&axis),
                    inclination: (-normal.dot(&axis)).clamp(-1.0, 1.0).acos(),
                }
            })
            .collect();
        let contacts: [Contact; COUNT] = contacts.try_into().expect("one per actuator");
        Configuration {
            body_offset: *body,
            placed: *placed,
            geometry: geometry(&contacts),
            contacts,
        }
    }

    /// `d q* / d p^b` (5x6) of the head placement of Eq. (6-20) at `cfg` (whose `placed`
    /// solves it for `cfg.body_offset`), by the implicit function theorem on its stationarity
    /// `G(q, p^b) = A^T r = 0` (`r` the stacked residual, `A = dr/dq`, half the objective's
    /// gradient): `-(dG/dq)^-1 dG/dp^b`, both partial derivatives by central differences of
    /// the analytic `G` (step 1e-7 rad / m, as the placement's own Newton Hessian).
    pub fn placement_sensitivity(
        &self,
        cfg: &Configuration,
    ) -> Result<Matrix5x6<f64>, PatientError> {
        let s = &self.placement;
        let sqrt_l = s.lambda.sqrt();
        // G = A^T r with r = [L^-1 (r0 - c(q)); sqrt(lambda) K q] and A = [-L^-1 J; sqrt(lambda) K]
        // (anatomy::placement: the pose-vector Jacobian J, angles wrapped to (-pi, pi]).
        let g = |q: &Coordinates, b: &Pose| -> Vector5<f64> {
            let (y, j) = skull_in_device(&self.model, &self.seated(b), q);
            let mut e = self.device_centre - y;
            for i in 0..3 {
                e[i] = wrap_angle(e[i]);
            }
            let mut out = Vector5::zeros();
            for k in 0..5 {
                let mut v = 0.0;
                for row in 0..6 {
                    v += s.weighted(row, -j[(row, k)]) * s.weighted(row, e[row]);
                }
                let kk = sqrt_l * self.model.stiffness[k];
                out[k] = v + kk * (self.model.stiffness[k] * q[k] * sqrt_l);
            }
            out
        };
        let h = 1e-7;
        let (q0, b0) = (cfg.placed, cfg.body_offset);
        let mut gq = Matrix5::zeros();
        for i in 0..5 {
            let (mut qp, mut qm) = (q0, q0);
            qp[i] += h;
            qm[i] -= h;
            gq.set_column(i, &((g(&qp, &b0) - g(&qm, &b0)) / (2.0 * h)));
        }
        let gq = 0.5 * (gq + gq.transpose());
        let mut gb = Matrix5x6::zeros();
        for i in 0..6 {
            let (mut bp, mut bm) = (b0, b0);
            bp[i] += h;
            bm[i] -= h;
            gb.set_column(i, &((g(&q0, &bp) - g(&q0, &bm)) / (2.0 * h)));
        }
        gq.lu()
            .solve(&(-gb))
            .ok_or(anatomy::equilibrium::EquilibriumError::Singular.into())
    }

    /// [`Patient::configure`] with the ray cast through `mesh` (built for [`Patient::mesh`]:
    /// [`Patient::configure`] itself casts through the patient's own, [`Patient::fast_mesh`]);
    /// the same contacts bit for bit (tested).
    pub fn configure_fast(
        &self,
        mesh: &FastMesh,
        body: &Pose,
    ) -> Result<Configuration, PatientError> {
        self.configure_by(body, |in_device, q| {
            mesh.contacts(&self.model, &self.mesh, &self.layout, in_device, q)
        })
    }

    /// The equilibrium and its Jacobians for a configuration already made (see the module
    /// note); `start` is the first guess of `q`.
    pub fn equilibrium_with_jacobians(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        pistons: &Pistons,
    ) -> Result<Equilibrium, PatientError> {
        self.equilibrium_with_jacobians_from(cfg, couch, pistons, None)
    }

    /// [`Patient::equilibrium_with_jacobians`] with the search started at `start` (falling
    /// back to the placed head if the search from `start` fails), see
    /// [`controller::NominalModel::equilibrium_near`].
    pub fn equilibrium_with_jacobians_from(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        pistons: &Pistons,
        start: Option<&Joints>,
    ) -> Result<Equilibrium, PatientError> {
        self.jacobians(cfg, couch, pistons, start, true)
    }

    /// [`Patient::equilibrium_with_jacobians_from`] without `d q_eq / d p^b` (zeros), see
    /// [`controller::NominalModel::equilibrium_for_correction_near`].
    pub fn equilibrium_with_input_jacobians_from(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        pistons: &Pistons,
        start: Option<&Joints>,
    ) -> Result<Equilibrium, PatientError> {
        self.jacobians(cfg, couch, pistons, start, false)
    }

    fn jacobians(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        pistons: &Pistons,
        start: Option<&Joints>,
        with_body: bool,
    ) -> Result<Equilibrium, PatientError> {
        // One law for the search and the Jacobians: its free inflations are solved once, and
        // the derivatives start from the contact states the search ended in.
        self.jacobians_with(cfg, couch, &self.law(pistons)?, start, with_body)
    }

    /// [`Patient::jacobians`] with the membrane law at the inputs given.
    fn jacobians_with(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        law: &crate::law::MembraneLaw,
        start: Option<&Joints>,
        with_body: bool,
    ) -> Result<Equilibrium, PatientError> {
        let sol = match start {
            Some(q) => self.stable_solution_with(cfg, couch, law, q)?,
            None => self.solve_with(cfg, couch, law, &cfg.placed)?,
        };
        self.jacobians_at(cfg, couch, law, &sol, with_body)
    }

    /// The Jacobians of [`Patient::jacobians_with`] at the solution `sol` found with `law`.
    fn jacobians_at(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        law: &crate::law::MembraneLaw,
        sol: &crate::model::Solution,
        with_body: bool,
    ) -> Result<Equilibrium, PatientError> {
        let zero = Vector3::zeros();
        let eq = &sol.equilibrium;
        let p = Problem {
            model: &self.model,
            actuators: &cfg.geometry,
            law,
            loads: sol.loads,
            contact: sol.contact(),
        };
        let d_pistons = p.input_sensitivity(eq)?;
        let h_lu = eq.hessian.lu();
        let s = self.model.forward(&eq.q);
        let jc = s.jacobian(
            anatomy::neck::Link::Skull.index(),
            &self.model.cog_reference(),
        );
        let jt = jc.fixed_rows::<3>(3).transpose();
        let mut d_couch = Matrix5x6::zeros();
        let h = 1e-7;
        for j in 0..3 {
            let (mut cp, mut cm) = (*couch, *couch);
            cp[j] += h;
            cm[j] -= h;
            let dg = (self.loads(&cp, &cfg.body_offset, &zero).gravity
                - self.loads(&cm, &cfg.body_offset, &zero).gravity)
                / (2.0 * h);
            let col = h_lu
                .solve(&(jt * dg))
                .ok_or(anatomy::equilibrium::EquilibriumError::Singular)?;
            d_couch.set_column(j, &col);
        }
        // d q_eq / d p^b by the implicit function theorem on grad Pi(q, p^b) = 0:
        // -H^-1 d(grad Pi)/d p^b at fixed q, the partial derivative by central differences
        // (step 1e-6) of the gradient with the configuration of the perturbed body offset:
        // the head placed to first order (Eq. 6-20 by its own implicit function theorem,
        // `placement_sensitivity`; in a central difference the second-order term of the
        // placement cancels, so this is the central difference of the re-placed head to
        // O(h^2)), contacts on the facets hit now (`configure_placed`), gravity (Eq. 6-26).
        // (Re-placing the head for each difference cost 7 placements per call; the forward
        // differences used with it carried a truncation error of ~1e-5 relative in the
        // controller's commands on the closed-loop tests, see the tests.)
        let mut d_body = Matrix5x6::zeros();
        let hb = 1e-6;
        let d_placed = if with_body {
            self.placement_sensitivity(cfg)?
        } else {
            Matrix5x6::zeros()
        };
        if !with_body {
            return Ok(Equilibrium {
                q: eq.q,
                d_couch,
                d_body,
                d_pistons,
            });
        }
        let old = self.model.forward(&cfg.placed);
        // The gradient alone (no Hessian), at the fixed `q` whose chain state `s` all
        // differences share, with the membranes linearised about their compressions at the
        // equilibrium (`F(x) ~ F(x0) + k(x0) (x - x0)`, [`Linearised`]): the perturbed
        // compressions differ from `x0` by `O(hb)`, and the central difference of the dropped
        // `F''/2 (x - x0)^2` is `O(hb^2)` (~1e-12 relative), far below its round-off (~1e-9
        // relative at hb = 1e-6), so the contact solves of the membrane law are not repeated.
        let linear = Linearised::at(law, &eq.actuators);
        let gradient = |b: &Pose| -> Vector5<f64> {
            let placed = cfg.placed + d_placed * (b - cfg.body_offset);
            let c = self.configure_placed_from(cfg, &old, b, &placed);
            // Stuck patches stick where the ray cast finds the contacts on the head placed
            // for this body offset, with the coefficients of the solution.
            let patches = sol.patches.map(|p| StuckPatch {
                anchors: self.patches_at(&c).anchors,
                ..p
            });
            let contact: &dyn anatomy::contact::ContactLaw = match &patches {
                Some(p) => p,
                None => &anatomy::contact::POINT,
            };
            let p = Problem {
                model: &self.model,
                actuators: &c.geometry,
                law: &linear,
                loads: self.loads(couch, b, &zero),
                contact,
            };
            p.gradient_in(&s, &eq.q)
        };
        for j in 0..6 {
            let (mut bp, mut bm) = (cfg.body_offset, cfg.body_offset);
            bp[j] += hb;
            bm[j] -= hb;
            let dg = (gradient(&bp) - gradient(&bm)) / (2.0 * hb);
            let col = h_lu
                .solve(&(-dg))
                .ok_or(anatomy::equilibrium::EquilibriumError::Singular)?;
            d_body.set_column(j, &col);
        }
        Ok(Equilibrium {
            q: eq.q,
            d_couch,
            d_body,
            d_pistons,
        })
    }
}

/// A law linearised in the compression about `x0` per actuator: `F(x0) + k(x0) (x - x0)`
/// with force and stiffness taken from `law` at `x0`; everything else (free inflation, input
/// derivatives, base plate) is `law`'s. An actuator without contact at `x0` keeps `law`'s own
/// force. For the differences in the body offset of `d q_eq / d p^b` ([`Patient::jacobians`]),
/// which move the compressions only by the difference step.
struct Linearised<'a, L: anatomy::actuator::ActuatorLaw> {
    law: &'a L,
    /// `(x0, F(x0), k(x0))` per actuator.
    at: [(f64, f64, f64); COUNT],
}

impl<'a, L: anatomy::actuator::ActuatorLaw> Linearised<'a, L> {
    /// About the compressions of the actuator states `states` (an equilibrium's).
    fn at(law: &'a L, states: &[anatomy::equilibrium::ActuatorState; COUNT]) -> Self {
        let at = std::array::from_fn(|i| {
            let (a, x) = (anatomy::actuator::Actuator::ALL[i], states[i].compression);
            (x, law.force(a, x), law.stiffness(a, x))
        });
        Linearised { law, at }
    }
}

impl<L: anatomy::actuator::ActuatorLaw> anatomy::actuator::ActuatorLaw for Linearised<'_, L> {
    fn force(&self, a: anatomy::actuator::Actuator, x: f64) -> f64 {
        let (x0, f0, k0) = self.at[a.index()];
        if x0 > 0.0 && x > 0.0 {
            f0 + k0 * (x - x0)
        } else {
            self.law.force(a, x)
        }
    }
    fn stiffness(&self, a: anatomy::actuator::Actuator, x: f64) -> f64 {
        let (x0, _, k0) = self.at[a.index()];
        if x0 > 0.0 && x > 0.0 {
            k0
        } else {
            self.law.stiffness(a, x)
        }
    }
    fn free_deflection(&self, a: anatomy::actuator::Actuator) -> f64 {
        self.law.free_deflection(a)
    }
    fn sphere_curvature(&self, a: anatomy::actuator::Actuator) -> f64 {
        self.law.sphere_curvature(a)
    }
    fn input_sensitivity(
        &self,
        a: anatomy::actuator::Actuator,
        x: f64,
    ) -> anatomy::actuator::InputSensitivity {
        self.law.input_sensitivity(a, x)
    }
    fn base_plate_stiffness(&self, a: anatomy::actuator::Actuator) -> Option<f64> {
        self.law.base_plate_stiffness(a)
    }
}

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
    fn stable_solution(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<crate::model::Solution, PatientError> {
        self.stable_solution_with(cfg, couch, &self.law(pistons)?, start)
    }

    /// [`Patient::stable_solution`] with the membrane law given ([`Patient::solve_with`]).
    fn stable_solution_with(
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
        let from_start = self.solve_with(cfg, couch, law, start);
        match &from_start {
            Ok(s) if stable(s) => return from_start,
            Ok(s) => {
                if let Some(e) = escape(s) {
                    return Ok(e);
                }
            }
            Err(_) => {}
        }
        let placed = self.solve_with(cfg, couch, law, &cfg.placed);
        match &placed {
            Ok(p) if stable(p) => return placed,
            Ok(p) => {
                if let Some(e) = escape(p) {
                    return Ok(e);
                }
            }
            Err(_) => {}
        }
        from_start.or(placed)
    }

    /// [`Patient::solve_from`] without an external moment, with the membrane law at the
    /// inputs given (`law`, [`Patient::law`]), so that several solves and the Jacobians at
    /// one input share its free inflations and contact states (the result depends on the
    /// contact states it starts from only at the round-off of the contact solve).
    fn solve_with(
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
    fn forces_with(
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

/// The head and neck meshes prepared for fast ray casting (a bounding-volume hierarchy each,
/// now in the anatomy crate, which casts through it for every [`Patient::configure`]).
pub use anatomy::mesh::FastMesh;

/// The Jacobians of the pose sum `p = p1 + p2` of Eq. (7-3) with respect to `p1` and `p2`
/// (6x6 each, pose vectors `[angles, translation]`).
///
/// With `R = R1 R2`, `t = R1 t2 + t1` and the angular velocities `w = E(a) a'` of the angle
/// rates (`E` = [`angular_velocity_map`], fixed frame): a change of `p1` turns the sum by
/// `w1` and moves its translation by `w1 x (R1 t2) + t1'`; a change of `p2` turns it by
/// `R1 w2` and moves it by `R1 t2'`. The angle rates of the sum are `E(a)^-1 w`.
pub fn pose_sum_jacobians(p1: &Pose, p2: &Pose) -> (Matrix6<f64>, Matrix6<f64>) {
    let angles = |p: &Pose| p.fixed_rows::<3>(0).into_owned();
    let sum = compose(p1, p2);
    let e_inv = angle_rate_map(&angles(&sum));
    let e1 = angular_velocity_map(&angles(p1));
    let e2 = angular_velocity_map(&angles(p2));
    let r1: Matrix3<f64> = *rotation_from_angles(&angles(p1)).matrix();
    let t2 = p2.fixed_rows::<3>(3).into_owned();
    let mut d1 = Matrix6::zeros();
    d1.fixed_view_mut::<3, 3>(0, 0).copy_from(&(e_inv * e1));
    d1.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(-skew(&(r1 * t2)) * e1));
    d1.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&Matrix3::identity());
    let mut d2 = Matrix6::zeros();
    d2.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(e_inv * r1 * e2));
    d2.fixed_view_mut::<3, 3>(3, 3).copy_from(&r1);
    (d1, d2)
}

impl NominalModel for Patient {
    fn rois(&self) -> &[Roi] {
        &self.rois
    }

    /// `C_k = dg/dx` of Eq. (7-5), differentiating the pose sum `p^c + p^b + c_i(q)` of
    /// Eq. (7-3) exactly ([`pose_sum_jacobians`], and the pose-vector Jacobian `d c_i/dq`):
    /// a couch or body rotation also moves each ROI's translation by its lever arm, which
    /// the block form `[I I J_i]` of Eq. (7-5) leaves out (the skull is ~0.18 m from the body
    /// origin). At zero couch and body pose the joint columns are the block form's up to
    /// the difference between angle rates and angular velocity of `c_i`.
    fn output_jacobian(&self, x: &State, _u: &Input) -> DMatrix<f64> {
        let q = controller::joints_of(x);
        // The body in the room: couch, then the seated body (Patient::seated, a translation
        // added to p^b, so d(seat + p^b)/d p^b = I).
        let (pc, pb) = (
            controller::couch_of(x),
            self.seated(&controller::body_of(x)),
        );
        let base = compose(&pc, &pb);
        let (db_c, db_b) = pose_sum_jacobians(&pc, &pb);
        let n = self.rois.len();
        let mut c = DMatrix::from_element(6 * n, controller::STATE_DIM, f64::NAN);
        for (i, r) in self.rois.iter().enumerate() {
            let Ok(o) = roi_output(&self.model, &self.lower, &q, anatomy_roi(*r)) else {
                continue;
            };
            let (dy_b, dy_c) = pose_sum_jacobians(&base, &o.pose);
            c.view_mut((6 * i, 0), (6, 6)).copy_from(&(dy_b * db_c));
            c.view_mut((6 * i, 6), (6, 6)).copy_from(&(dy_b * db_b));
            c.view_mut((6 * i, 12), (6, 5))
                .copy_from(&(dy_c * o.pose_jacobian));
        }
        c
    }

    fn output(&self, x: &State, _u: &Input) -> DVector<f64> {
        let q = controller::joints_of(x);
        let base = compose(
            &controller::couch_of(x),
            &self.seated(&controller::body_of(x)),
        );
        let mut y = DVector::from_element(6 * self.rois.len(), f64::NAN);
        if let Ok(poses) = self.roi_poses(&q) {
            for (i, c) in poses.iter().enumerate() {
                y.rows_mut(6 * i, 6).copy_from(&compose(&base, c));
            }
        }
        y
    }

    fn kinematic_jacobians(&self, q: &Joints) -> Vec<Matrix6x5<f64>> {
        self.rois
            .iter()
            .map(|r| {
                roi_output(&self.model, &self.lower, q, anatomy_roi(*r))
                    .map(|o| o.jacobian)
                    .unwrap_or_else(|_| Matrix6x5::from_element(f64::NAN))
            })
            .collect()
    }

    fn equilibrium(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
    ) -> Result<Equilibrium, ModelError> {
        let cfg = self.configure(body).map_err(err)?;
        self.equilibrium_with_jacobians(&cfg, couch, pistons)
            .map_err(err)
    }

    fn equilibrium_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Equilibrium, ModelError> {
        let cfg = self.configure(body).map_err(err)?;
        self.equilibrium_with_jacobians_from(&cfg, couch, pistons, Some(start))
            .map_err(err)
    }

    fn equilibrium_for_correction_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Equilibrium, ModelError> {
        let cfg = self.configure(body).map_err(err)?;
        self.equilibrium_with_input_jacobians_from(&cfg, couch, pistons, Some(start))
            .map_err(err)
    }

    fn equilibrium_point_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Joints, ModelError> {
        let cfg = self.configure(body).map_err(err)?;
        self.equilibrium_point_in(&cfg, couch, pistons, start)
    }

    fn forces(&self, q: &Joints, pistons: &Pistons) -> Result<Forces, ModelError> {
        self.forces_at(&self.body_offset, q, pistons)
    }

    fn forces_at(&self, body: &Pose, q: &Joints, pistons: &Pistons) -> Result<Forces, ModelError> {
        let cfg = self.configure(body).map_err(err)?;
        self.forces_in(&cfg, q, pistons)
    }
}

/// The patient as the controller's nominal model with the configurations (placement and ray
/// cast, Section 7-5-1 steps 2a, 2b) made fast: the ray cast accelerated (the patient's
/// [`FastMesh`]) and the last few configurations remembered (the controller asks several
/// times per iteration at the same body offset). Same results as [`Patient`]'s own
/// [`NominalModel`] (tested),
/// except that the forces after a correction linearisation share its membrane law (equal
/// to the round-off of the contact solve).
#[derive(Debug, Clone)]
pub struct Nominal {
    pub patient: Patient,
    cache: std::cell::RefCell<Vec<Configuration>>,
    /// The forces at the start of the last correction linearisation (see
    /// [`NominalModel::equilibrium_for_correction_near`] below), keyed by body offset, `q` and
    /// inputs bit for bit.
    forces: std::cell::RefCell<Option<(ForcesKey, Forces)>>,
    /// The last [`NominalModel::equilibrium`] (searched from the placed head), keyed by couch
    /// pose, body offset and inputs bit for bit, if it is stable (see `equilibrium_near`).
    last: std::cell::RefCell<Option<(EquilibriumKey, Equilibrium)>>,
}

/// Couch pose, body offset and piston inputs, bit for bit.
type EquilibriumKey = [u64; 20];

fn equilibrium_key(couch: &Pose, body: &Pose, pistons: &Pistons) -> EquilibriumKey {
    let mut k = [0; 20];
    let all = couch.iter().chain(body.iter()).chain(pistons.iter());
    for (slot, v) in k.iter_mut().zip(all) {
        *slot = v.to_bits();
    }
    k
}

/// Body offset, joints and piston inputs, bit for bit.
type ForcesKey = [u64; 19];

fn forces_key(body: &Pose, q: &Joints, pistons: &Pistons) -> ForcesKey {
    let mut k = [0; 19];
    let all = body.iter().chain(q.iter()).chain(pistons.iter());
    for (slot, v) in k.iter_mut().zip(all) {
        *slot = v.to_bits();
    }
    k
}

impl Nominal {
    /// Remembered configurations.
    const CACHE: usize = 4;

    pub fn new(patient: Patient) -> Self {
        Nominal {
            patient,
            cache: Default::default(),
            forces: Default::default(),
            last: Default::default(),
        }
    }

    /// The configuration for body offset `body` (remembered, or made).
    pub fn configuration(&self, body: &Pose) -> Result<Configuration, ModelError> {
        let same = |c: &Configuration| {
            c.body_offset
                .iter()
                .zip(body.iter())
                .all(|(a, b)| a.to_bits() == b.to_bits())
        };
        if let Some(c) = self.cache.borrow().iter().find(|c| same(c)) {
            return Ok(c.clone());
        }
        let c = self.patient.configure(body).map_err(err)?;
        let mut cache = self.cache.borrow_mut();
        if cache.len() == Self::CACHE {
            cache.remove(0);
        }
        cache.push(c.clone());
        Ok(c)
    }
}

/// The patient as the controller's start-up needs it ([`controller::face::start`]): its ROIs,
/// the force bounds of [`Patient::reference`] (Eq. 7-38) and the solve itself; the controller
/// then iterates on [`Nominal`].
impl controller::face::StartModel for Patient {
    type Iterated = Nominal;
    type Error = PatientError;
    fn set_rois(&mut self, rois: Vec<Roi>) {
        self.rois = rois;
    }
    fn set_force_bounds(&mut self, f_min: f64, f_max: f64) {
        self.f_min = f_min;
        self.f_max = f_max;
    }
    fn reference_input(&self) -> Result<controller::face::ReferenceInput, PatientError> {
        let r = self.reference()?;
        Ok(controller::face::ReferenceInput {
            input: r.input,
            q: r.q,
            forces: r.forces,
            residual: r.residual,
        })
    }
    fn iterated(self) -> Nominal {
        Nominal::new(self)
    }
}

impl NominalModel for Nominal {
    fn rois(&self) -> &[Roi] {
        self.patient.rois()
    }
    fn output(&self, x: &State, u: &Input) -> DVector<f64> {
        self.patient.output(x, u)
    }
    fn output_jacobian(&self, x: &State, u: &Input) -> DMatrix<f64> {
        self.patient.output_jacobian(x, u)
    }
    fn kinematic_jacobians(&self, q: &Joints) -> Vec<Matrix6x5<f64>> {
        self.patient.kinematic_jacobians(q)
    }
    fn equilibrium(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
    ) -> Result<Equilibrium, ModelError> {
        let cfg = self.configuration(body)?;
        let law = self.patient.law(pistons).map_err(err)?;
        let sol = self
            .patient
            .solve_with(&cfg, couch, &law, &cfg.placed)
            .map_err(err)?;
        let eq = self
            .patient
            .jacobians_at(&cfg, couch, &law, &sol, true)
            .map_err(err)?;
        let stable = sol.equilibrium.stability_margin() > 0.0;
        *self.last.borrow_mut() =
            stable.then(|| (equilibrium_key(couch, body, pistons), eq.clone()));
        Ok(eq)
    }
    /// Searched from a `start` that is the remembered stable equilibrium at the same
    /// arguments (the controller's first prediction after `Controller::new`, from the
    /// equilibrium it started at): the remembered result, which the search would return
    /// again (it starts converged, and the Jacobians are the same ones) up to the round-off
    /// of the membrane law's contact solves.
    fn equilibrium_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Equilibrium, ModelError> {
        if let Some((k, eq)) = self.last.borrow().as_ref() {
            let same_start =
                eq.q.iter()
                    .zip(start.iter())
                    .all(|(a, b)| a.to_bits() == b.to_bits());
            if same_start && *k == equilibrium_key(couch, body, pistons) {
                return Ok(eq.clone());
            }
        }
        let cfg = self.configuration(body)?;
        self.patient
            .equilibrium_with_jacobians_from(&cfg, couch, pistons, Some(start))
            .map_err(err)
    }
    fn equilibrium_for_correction_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Equilibrium, ModelError> {
        // The controller asks next for the forces at `start` with the same body offset and
        // inputs (`forces_at`, for N_k and F): they are made here with the same membrane law
        // (free inflations at u and u +- 1e-6 and contact states shared; the same forces to the
        // round-off of the contact solve) and remembered.
        let cfg = self.configuration(body)?;
        let law = self.patient.law(pistons).map_err(err)?;
        let eq = self
            .patient
            .jacobians_with(&cfg, couch, &law, Some(start), false)
            .map_err(err)?;
        *self.forces.borrow_mut() = self
            .patient
            .forces_with(&cfg, &law, start)
            .ok()
            .map(|f| (forces_key(body, start, pistons), f));
        Ok(eq)
    }
    fn equilibrium_point_near(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
        start: &Joints,
    ) -> Result<Joints, ModelError> {
        let cfg = self.configuration(body)?;
        self.patient
            .equilibrium_point_in(&cfg, couch, pistons, start)
    }
    fn forces(&self, q: &Joints, pistons: &Pistons) -> Result<Forces, ModelError> {
        self.forces_at(&self.patient.body_offset, q, pistons)
    }
    fn forces_at(&self, body: &Pose, q: &Joints, pistons: &Pistons) -> Result<Forces, ModelError> {
        if let Some((k, f)) = self.forces.borrow().as_ref() {
            if *k == forces_key(body, q, pistons) {
                return Ok(f.clone());
            }
        }
        let cfg = self.configuration(body)?;
        self.patient.forces_in(&cfg, q, pistons)
    }
}

impl ParametricModel for Nominal {
    fn parameter_names(&self) -> Vec<String> {
        self.patient.parameter_names()
    }
    fn nominal_parameters(&self) -> DVector<f64> {
        self.patient.nominal_parameters()
    }
    fn output_with_parameters(
        &self,
        x: &State,
        u: &Input,
        theta: &DVector<f64>,
    ) -> Result<DVector<f64>, ModelError> {
        self.patient.output_with_parameters(x, u, theta)
    }
}

impl ParametricModel for Patient {
    fn parameter_names(&self) -> Vec<String> {
        vec!["neck_length_scale [-]".into(), "head_mass [kg]".into()]
    }

    fn nominal_parameters(&self) -> DVector<f64> {
        DVector::from_vec(vec![
            self.parameters.neck_length_scale,
            self.parameters.head_mass,
        ])
    }

    fn output_with_parameters(
        &self,
        x: &State,
        u: &Input,
        theta: &DVector<f64>,
    ) -> Result<DVector<f64>, ModelError> {
        if theta.len() != 2 {
            return Err(ModelError(format!(
                "expected 2 parameters (neck_length_scale, head_mass), got {}",
                theta.len()
            )));
        }
        let p = self
            .with_parameters(Parameters {
                neck_length_scale: theta[0],
                head_mass: theta[1],
                ..self.parameters
            })
            .map_err(err)?;
        let body = controller::body_of(x);
        let cfg = p.configure(&body).map_err(err)?;
        // The stable equilibrium from x's q (the equilibrium the head is in, see
        // `equilibrium_near`), else from the placed head (`Patient::stable_solution`): the
        // refit must not explain the registration by a saddle of the potential.
        let (couch, pistons) = (controller::couch_command_of(u), controller::pistons_of(u));
        let sol = p
            .stable_solution(&cfg, &couch, &pistons, &controller::joints_of(x))
            .map_err(err)?;
        let xe = controller::state(&controller::couch_of(x), &body, &sol.equilibrium.q);
        Ok(p.output(&xe, u))
    }
}

#[cfg(test)]
mod tests {
    //! Derivatives of the nominal model against re-evaluation (central differences), with the
    //! geometric membranes (no tables: fast in debug builds).
    use super::*;
    use crate::{MembraneModel, Membranes};
    use anatomy::placement::CcPlacement;

    fn patient() -> Patient {
        Patient::new(
            Membranes::table_5_7(&MembraneModel::Geometric).unwrap(),
            Parameters::default(),
        )
        .unwrap()
    }

    fn off_reference(p: &Patient) -> Pistons {
        let mut u = p.reference().unwrap().input;
        for (i, d) in [0.01, -0.02, 0.015, -0.01, 0.02, -0.005, 0.01, -0.01]
            .iter()
            .enumerate()
        {
            u[i] += d;
        }
        u
    }

    #[test]
    fn the_linearisation_and_the_refit_take_a_stable_equilibrium_not_a_saddle() {
        // The nominal (neck scale 1) patient under the pistons of Eq. (7-38) fitted to a neck
        // 10 % longer (the first fraction of Eq. 7-40), searched from the head bent 0.25 rad
        // in the last joint (where that longer-necked plant holds it, roughly): the solver
        // converges to a saddle (precondition, asserted). Expected: `equilibrium_near`
        // (linearisation) and `output_with_parameters` (refit) answer with a stable
        // equilibrium (smallest Hessian eigenvalue > 0, and a search started there stays
        // there to 1e-9); the step check's `equilibrium_point_near` still refuses the saddle
        // start (it asks for a continuous path, unchanged).
        let p = patient();
        let longer = p
            .with_parameters(Parameters {
                neck_length_scale: 1.1,
                ..p.parameters
            })
            .unwrap();
        let u = longer.reference().unwrap().input;
        let cfg = p.configure(&Pose::zeros()).unwrap();
        let zero = Vector3::zeros();
        let start = Joints::new(0.0, -0.01, -0.01, 0.0, 0.25);
        let saddle = p
            .solve_from(&cfg, &Pose::zeros(), &u, &zero, &start)
            .unwrap()
            .equilibrium;
        assert!(saddle.stability_margin() < 0.0, "precondition: a saddle");
        let eq = p
            .equilibrium_near(&Pose::zeros(), &Pose::zeros(), &u, &start)
            .unwrap();
        let again = p
            .solve_from(&cfg, &Pose::zeros(), &u, &zero, &eq.q)
            .unwrap()
            .equilibrium;
        eprintln!(
            "saddle {:.4?} (margin {:.2}); linearised at {:.4?} (margin {:.2})",
            saddle.q.as_slice(),
            saddle.stability_margin(),
            eq.q.as_slice(),
            again.stability_margin()
        );
        assert!(again.stability_margin() > 0.0);
        assert!((again.q - eq.q).amax() < 1e-9);
        let nominal = Nominal::new(p.clone());
        let eq_n = nominal
            .equilibrium_near(&Pose::zeros(), &Pose::zeros(), &u, &start)
            .unwrap();
        assert!((eq_n.q - eq.q).amax() < 1e-12);
        let ui = controller::input(&Pose::zeros(), &u);
        let x_start = controller::state(&Pose::zeros(), &Pose::zeros(), &start);
        let y = p
            .output_with_parameters(&x_start, &ui, &p.nominal_parameters())
            .unwrap();
        let y_stable = p.output(
            &controller::state(&Pose::zeros(), &Pose::zeros(), &eq.q),
            &ui,
        );
        assert!((y - y_stable).amax() < 1e-9);
        assert!(p
            .equilibrium_point_near(&Pose::zeros(), &Pose::zeros(), &u, &start)
            .is_err());
    }

    #[test]
    fn equilibrium_jacobians_match_re_solving() {
        let p = patient();
        let u = off_reference(&p);
        let couch = Pose::new(0.01, -0.02, 0.015, 0.0, 0.0, 0.0);
        let body = Pose::new(0.0, 0.0, 0.01, 0.001, -0.001, 0.0);
        let eq = p.equilibrium(&couch, &body, &u).unwrap();
        let q = |c: &Pose, b: &Pose, u: &Pistons| p.equilibrium(c, b, u).unwrap().q;
        // d q / d u^m: step 1e-5 in u.
        let h = 1e-5;
        let mut worst: f64 = 0.0;
        for j in 0..COUNT {
            let (mut up, mut um) = (u, u);
            up[j] += h;
            um[j] -= h;
            let fd = (q(&couch, &body, &up) - q(&couch, &body, &um)) / (2.0 * h);
            worst = worst.max((eq.d_pistons.column(j) - fd).amax() / eq.d_pistons.amax());
        }
        eprintln!("d q/d u^m: relative deviation {worst:e}");
        assert!(worst < 1e-4, "{worst:e}");
        // d q / d u^c (rotations only act, through gravity): step 1e-5 rad.
        let mut worst: f64 = 0.0;
        for j in 0..6 {
            let (mut cp, mut cm) = (couch, couch);
            cp[j] += h;
            cm[j] -= h;
            let fd = (q(&cp, &body, &u) - q(&cm, &body, &u)) / (2.0 * h);
            worst = worst.max((eq.d_couch.column(j) - fd).amax() / eq.d_couch.amax());
        }
        eprintln!("d q/d u^c: relative deviation {worst:e}");
        assert!(worst < 1e-4, "{worst:e}");
        assert_eq!(eq.d_couch.columns(3, 3).amax(), 0.0);
        // d q / d p^b (implicit function theorem with the facet-plane re-cast) against
        // re-solving with the full placement and ray cast: step 1e-6 rad / m (within the
        // facets hit at this offset), with the CC location of Eq. (6-20) weighted and free.
        // Both differences carry the placement's convergence noise: solved from different
        // starts the placed head agrees to ~1e-15 (anatomy::placement's warm-start test),
        // ~1e-9 in a difference quotient; measured 7e-10 (Weighted). (Before the placement's
        // convergence test was made independent of its damping: 7e-5.)
        for cc in [CcPlacement::Weighted, CcPlacement::Free] {
            let mut p = p.clone();
            p.placement.cc = cc;
            let eq = p.equilibrium(&couch, &body, &u).unwrap();
            let q = |c: &Pose, b: &Pose, u: &Pistons| p.equilibrium(c, b, u).unwrap().q;
            let mut worst: f64 = 0.0;
            let h = 1e-6;
            for j in 0..6 {
                let (mut bp, mut bm) = (body, body);
                bp[j] += h;
                bm[j] -= h;
                let fd = (q(&couch, &bp, &u) - q(&couch, &bm, &u)) / (2.0 * h);
                worst = worst.max((eq.d_body.column(j) - fd).amax() / eq.d_body.amax());
            }
            eprintln!("{cc:?}: d q/d p^b: relative deviation {worst:e}");
            assert!(worst < 1e-7, "{cc:?}: {worst:e}");
        }
    }

    #[test]
    fn fast_configuration_is_the_ray_cast_bit_for_bit() {
        // Expected: anatomy::mesh::contacts (brute force over all triangles) through
        // Patient::configure_exhaustive, identical to the accelerated cast (Patient::configure
        // with the patient's own FastMesh, configure_fast with another built for the same
        // mesh), at body offsets up to three standard deviations of Eq. (7-39) and beyond, for
        // the nominal neck and a longer one; and the Nominal wrapper's equilibrium and forces
        // identical to the patient's own.
        let p = patient();
        let longer = p
            .with_parameters(Parameters {
                neck_length_scale: 1.1,
                ..p.parameters
            })
            .unwrap();
        for p in [&p, &longer] {
            let fast = FastMesh::new(&p.mesh);
            for pb in [
                Pose::zeros(),
                Pose::new(0.0, 0.0, 0.01, 0.002, -0.002, 0.0),
                Pose::new(0.01, -0.01, -0.05, -0.007, 0.006, 0.002),
                Pose::new(-0.02, 0.03, 0.03, 0.004, 0.008, -0.003),
            ] {
                let a = p.configure_exhaustive(&pb).unwrap();
                assert_eq!(a, p.configure(&pb).unwrap(), "{pb:?}");
                assert_eq!(a, p.configure_fast(&fast, &pb).unwrap(), "{pb:?}");
            }
        }
        let mut nominal = Nominal::new(p.clone());
        let mut p = p;
        let pb = Pose::new(0.0, 0.0, 0.01, 0.002, -0.002, 0.0);
        nominal.patient.body_offset = pb;
        p.body_offset = pb;
        let u = off_reference(&p);
        let a = p.equilibrium(&Pose::zeros(), &pb, &u).unwrap();
        let b = nominal.equilibrium(&Pose::zeros(), &pb, &u).unwrap();
        assert_eq!(a, b);
        assert_eq!(
            p.forces(&a.q, &u).unwrap(),
            nominal.forces(&a.q, &u).unwrap()
        );
    }

    #[test]
    fn placement_sensitivity_matches_re_placing() {
        // Expected: central differences (step 1e-6 rad / m) of the placed head of Eq. (6-20)
        // re-solved by anatomy::placement::place_head, at the reference body offset and at an
        // Eq. (7-39)-sized one. Both carry the placement's convergence noise (step tolerance
        // 1e-12 -> ~1e-6 in a difference quotient with h = 1e-6).
        for cc in [CcPlacement::Weighted, CcPlacement::Free] {
            let mut p = patient();
            p.placement.cc = cc;
            for body in [
                Pose::zeros(),
                Pose::new(0.01, -0.005, 0.02, 0.003, -0.004, 0.001),
            ] {
                let cfg = p.configure(&body).unwrap();
                let d = p.placement_sensitivity(&cfg).unwrap();
                let placed = |b: &Pose| {
                    place_head(&p.model, &p.device_centre, b, &cfg.placed, &p.placement)
                        .unwrap()
                        .q
                };
                let h = 1e-6;
                let mut worst: f64 = 0.0;
                for j in 0..6 {
                    let (mut bp, mut bm) = (body, body);
                    bp[j] += h;
                    bm[j] -= h;
                    let fd = (placed(&bp) - placed(&bm)) / (2.0 * h);
                    worst = worst.max((d.column(j) - fd).amax() / d.amax());
                }
                eprintln!(
                    "{cc:?}: d q*/d p^b at {body:?}: relative deviation from re-placing {worst:e}"
                );
                assert!(worst < 1e-7, "{cc:?}: {worst:e}");
            }
        }
    }

    #[test]
    fn body_jacobian_equals_central_differences_with_the_head_re_placed() {
        // Expected: the same implicit-function-theorem formula with the head re-placed by
        // Eq. (6-20) for each difference (`configure_near`, the placement solved again)
        // instead of placed to first order: in a central difference the placement's
        // second-order term cancels, so the two agree up to the placement's convergence
        // noise (step tolerance 1e-12, i.e. ~1e-7 relative in a quotient with h = 1e-6).
        // With the CC location weighted and free (Free once failed at 3.1e-6: the placement
        // stopped on a step shrunk by its damping, anatomy::placement's warm-start test).
        for cc in [CcPlacement::Weighted, CcPlacement::Free] {
            let mut p = patient();
            p.placement.cc = cc;
            let u = off_reference(&p);
            let couch = Pose::new(0.01, -0.02, 0.015, 0.0, 0.0, 0.0);
            let body = Pose::new(0.0, 0.0, 0.01, 0.001, -0.001, 0.0);
            let cfg = p.configure(&body).unwrap();
            let eq = p.equilibrium_with_jacobians(&cfg, &couch, &u).unwrap();
            let law = p.law(&u).unwrap();
            let zero = Vector3::zeros();
            let gradient = |b: &Pose| {
                let c = p.configure_near(&cfg, b).unwrap();
                Problem {
                    model: &p.model,
                    actuators: &c.geometry,
                    law: &law,
                    loads: p.loads(&couch, b, &zero),
                    contact: &anatomy::contact::POINT,
                }
                .evaluate(&eq.q)
            };
            let hessian = gradient(&body).hessian;
            let h = 1e-6;
            let mut worst: f64 = 0.0;
            for j in 0..6 {
                let (mut bp, mut bm) = (body, body);
                bp[j] += h;
                bm[j] -= h;
                let dg = (gradient(&bp).gradient - gradient(&bm).gradient) / (2.0 * h);
                let col = hessian.lu().solve(&(-dg)).unwrap();
                worst = worst.max((eq.d_body.column(j) - col).amax() / eq.d_body.amax());
            }
            eprintln!(
                "{cc:?}: d q/d p^b vs central differences with the head re-placed: {worst:e}"
            );
            assert!(worst < 1e-7, "{cc:?}: {worst:e}");
        }
    }

    #[test]
    fn output_jacobian_is_the_derivative_of_the_pose_sum() {
        // Expected: central differences (h = 1e-6) of g(x) = p^c + p^b + c_i(q) (Eq. 7-4) at
        // a state with couch, body and neck all away from zero, for the four ROIs.
        let mut p = patient();
        p.rois = vec![Roi::Body, Roi::C5, Roi::C2, Roi::Skull];
        let x = controller::state(
            &Pose::new(0.02, -0.015, 0.03, 0.004, -0.003, 0.002),
            &Pose::new(-0.01, 0.02, 0.025, 0.003, 0.002, -0.001),
            &Joints::new(0.0015, -0.001, 0.03, -0.02, 0.04),
        );
        let u = controller::input(&Pose::zeros(), &p.reference().unwrap().input);
        let c = p.output_jacobian(&x, &u);
        let h = 1e-6;
        let (mut worst, mut worst_c5): (f64, f64) = (0.0, 0.0);
        for j in 0..controller::STATE_DIM {
            let (mut xp, mut xm) = (x, x);
            xp[j] += h;
            xm[j] -= h;
            let d = c.column(j) - (p.output(&xp, &u) - p.output(&xm, &u)) / (2.0 * h);
            for i in 0..4 {
                let e = d.rows(6 * i, 6).amax();
                if i == 1 {
                    worst_c5 = worst_c5.max(e);
                } else {
                    worst = worst.max(e);
                }
            }
        }
        eprintln!(
            "output Jacobian vs central differences: body, C2, skull {worst:e}; C5 {worst_c5:e}"
        );
        // Truncation ~h^2 = 1e-12 on O(1) functions, round-off ~1e-10.
        assert!(worst < 1e-7, "{worst:e}");
        // C5's pose Jacobian is the anatomy crate's own central difference of the stitch
        // (Section 6-2-2 IK, solved iteratively): measured 8e-5, allowed 1e-3.
        assert!(worst_c5 < 1e-3, "{worst_c5:e}");
        // The block form [I I J] misses the lever arm of rotations: not within 1e-3.
        let block = controller::block_output_jacobian(&p, &x);
        assert!((&block - &c).amax() > 1e-3);
    }

    #[test]
    fn force_derivatives_match_differences() {
        let p = patient();
        let u = off_reference(&p);
        let q = Joints::new(0.0005, -0.0003, 0.004, -0.003, 0.005);
        let f = p.forces(&q, &u).unwrap();
        let h = 1e-7;
        let mut worst: f64 = 0.0;
        for j in 0..5 {
            let (mut qp, mut qm) = (q, q);
            qp[j] += h;
            qm[j] -= h;
            let fd =
                (p.forces(&qp, &u).unwrap().force - p.forces(&qm, &u).unwrap().force) / (2.0 * h);
            worst = worst.max((f.d_joints.column(j) - fd).amax() / f.d_joints.amax());
        }
        let h = 1e-5;
        for j in 0..COUNT {
            let (mut up, mut um) = (u, u);
            up[j] += h;
            um[j] -= h;
            let fd =
                (p.forces(&q, &up).unwrap().force - p.forces(&q, &um).unwrap().force) / (2.0 * h);
            worst = worst.max((f.d_pistons.column(j) - fd).amax() / f.d_pistons.amax());
        }
        eprintln!("dF/dq, dF/du: relative deviation {worst:e}");
        assert!(worst < 1e-4, "{worst:e}");
    }

    #[test]
    fn longer_neck_moves_the_skull_cranially_and_heavier_head_sinks() {
        // Expected by construction (module note of `model`): s = 1.1 makes the neck length
        // (C7 to the CoG, 0.194 m, Eq. 7-40) 10 % longer, so the rigid head moves by
        // 0.1 x 0.194 m along y in the body frame; a heavier head is pushed further into the
        // back membranes (q2, the AP translation, decreases).
        let p = patient();
        let u = p.reference().unwrap().input;
        let x = controller::state(&Pose::zeros(), &Pose::zeros(), &Joints::zeros());
        let inp = controller::input(&Pose::zeros(), &u);
        let y0 = p
            .output_with_parameters(&x, &inp, &p.nominal_parameters())
            .unwrap();
        let y1 = p
            .output_with_parameters(&x, &inp, &DVector::from_vec(vec![1.1, 4.36]))
            .unwrap();
        // At q = 0 the skull ROI moves by exactly (s - 1) L in the body frame.
        let long = p
            .with_parameters(Parameters {
                neck_length_scale: 1.1,
                ..p.parameters
            })
            .unwrap();
        let skull = |m: &anatomy::HeadNeck| {
            m.roi_pose(&m.forward(&Joints::zeros()), anatomy::Roi::Skull)
                .unwrap()
        };
        let d = skull(&long.model) - skull(&p.model);
        assert!(
            (d[4] - 0.1 * crate::model::NECK_LENGTH).abs() < 1e-15
                && d.fixed_rows::<3>(0).amax() == 0.0
        );
        // In the room the seat (Patient::seated) puts the body that much towards the feet, so
        // the skull (first ROI, ty = row 4) stays at the device centre: the head rests on the
        // same membranes at the same compressions and its CoG keeps its lever about the
        // condyle (it moves with it), so at the reference input the equilibrium stays q = 0
        // (seen: to the bit). Bound: far less than the 19.4 mm. The body ROI (third) moves by
        // the seat exactly.
        let dy = y1[4] - y0[4];
        eprintln!(
            "skull ty shift in equilibrium for s = 1.1: {dy} m ({} -> {}); skull {:?} -> {:?}",
            y0[4],
            y1[4],
            y0.rows(0, 6).as_slice(),
            y1.rows(0, 6).as_slice()
        );
        assert!(dy.abs() < 0.1 * 0.1 * crate::model::NECK_LENGTH, "{dy}");
        assert!((y1[12 + 4] - y0[12 + 4] - long.seat.y).abs() < 1e-15);
        let heavy = p
            .with_parameters(Parameters {
                head_mass: 5.0,
                ..p.parameters
            })
            .unwrap();
        let q0 = p.equilibrium(&Pose::zeros(), &Pose::zeros(), &u).unwrap().q;
        let q1 = heavy
            .equilibrium(&Pose::zeros(), &Pose::zeros(), &u)
            .unwrap()
            .q;
        assert!(q1[1] < q0[1], "{} {}", q1[1], q0[1]);
        let j = p
            .parameter_jacobian(&x, &inp, &p.nominal_parameters())
            .unwrap();
        assert!(j.iter().all(|v| v.is_finite()) && j.column(0).amax() > 0.0);
    }
}
