//! The Jacobians of the nominal model's equilibrium: `d q_eq / d u^m` by the implicit
//! function theorem, `d q_eq / d u^c` through the rotated gravity, and `d q_eq / d p^b` by
//! differences of the gradient through the head placement (to first order) and the ray cast
//! on the current facets ([`Patient::configure_near`]).

use controller::{Equilibrium, Joints, Pistons, Pose};
use nalgebra::{Matrix5, Matrix5x6, Vector3, Vector5};

use anatomy::actuator::COUNT;
use anatomy::chain::ChainState;
use anatomy::contact::StuckPatch;
use anatomy::lower_neck::roi_output;
use anatomy::mesh::{geometry, Contact, FastMesh};
use anatomy::neck::Link;
use anatomy::placement::{place_head, skull_in_device};
use anatomy::pose::transform_from_pose;
use anatomy::Coordinates;

use crate::model::{Configuration, Patient};
use crate::PatientError;

use super::wrap_angle;

impl Patient {
    /// The ROI poses `c_i(q)` (body frame) in the order of [`Patient::rois`].
    pub fn roi_poses(&self, q: &Joints) -> Result<Vec<Pose>, PatientError> {
        self.rois
            .iter()
            .map(|r| Ok(roi_output(&self.model, &self.lower, q, *r)?.pose))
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
                Contact::on_axis(base, axis, (link, contact), point, normal)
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
    pub(super) fn jacobians_with(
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
    pub(super) fn jacobians_at(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        law: &crate::law::MembraneLaw,
        sol: &crate::model::Solution,
        with_body: bool,
    ) -> Result<Equilibrium, PatientError> {
        let zero = Vector3::zeros();
        let eq = &sol.equilibrium;
        let p = self.problem(cfg, law, sol.loads, sol.contact());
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
            let p = self.problem(&c, &linear, self.loads(couch, b, &zero), contact);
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
