//! The plant: anatomy + membranes as `Anatomy.fmu` and eight `Membrane.fmu` at the loop's
//! fixed point ([`Plant`]), the scenario's contact law, back and placement, and the membranes'
//! force sensors ([`ForceSensor`]).

use anatomy::actuator::{Actuator as Slot, ActuatorLaw, COUNT};
use anatomy::contact::ContactKind;
use anatomy::lower_neck::roi_output;
use anatomy::pose::compose;
use anatomy::Coordinates;
use controller::{Pistons, Pose};
use nalgebra::Vector3;
use patient::{Configuration, ContactSettings, Parameters, Patient};

use master::scenario::{ContactLaw, Roi, Scenario};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::models::Models;
use super::{fail, Failure};

/// The scenario's contact law as the patient crate takes it (the Anatomy and Controller
/// FMUs' `contact`, `friction_coefficient`, `tangential_stiffness_scale`).
pub(crate) fn contact_settings(s: &Scenario) -> ContactSettings {
    ContactSettings {
        kind: match s.contact.law {
            ContactLaw::Point => ContactKind::Point,
            ContactLaw::Stuck => ContactKind::Stuck,
        },
        friction: s.contact.friction,
        stiffness_scale: s.contact.stiffness_scale,
    }
}

/// The scenario's back of the head (the FMUs' `back`).
pub(crate) fn back_shape(s: &Scenario) -> patient::BackShape {
    if s.anatomy.thesis_back {
        patient::BackShape::Thesis
    } else {
        patient::BackShape::Generated
    }
}

/// The scenario's head placement (the FMUs' `placement`).
pub(crate) fn cc_placement(s: &Scenario) -> patient::CcPlacement {
    if s.anatomy.cc_free {
        patient::CcPlacement::Free
    } else {
        patient::CcPlacement::Weighted
    }
}

/// The patient in the device for one fraction.
#[derive(Debug, Clone)]
pub(super) struct Plant {
    pub(super) patient: Patient,
    pub(super) cfg: Configuration,
    /// The last equilibrium (start of the next solve).
    pub(super) q: Coordinates,
    /// Anchors of the stuck patches (body frame), as Anatomy.fmu keeps them: where the
    /// membranes touched the placed head, then moved by the return mapping after each step.
    pub(super) anchors: [Vector3<f64>; COUNT],
    /// ROIs output (the Anatomy FMU's `rois` mask), order of [`Roi::ALL`].
    pub(super) mask: [bool; 4],
    /// ROI poses (order of [`Roi::ALL`]; 0 for a ROI not in the mask).
    pub(super) rois: [[f64; 6]; 4],
    /// The membranes' forces at the compressions `max(x, 0)`.
    pub(super) forces: [f64; COUNT],
    /// The last equilibrium's stability margin (Anatomy.fmu's `stability_margin`).
    pub(super) stability_margin: f64,
}

impl Plant {
    pub(super) fn initialise(
        models: &Models,
        s: &Scenario,
        fraction: u32,
        offset: &[f64; 6],
    ) -> Result<Plant, Failure> {
        let f = fail("anatomy");
        let parameters = Parameters {
            neck_length_scale: s.patient.neck_length_scale,
            head_mass: s.patient.head_mass_at(fraction),
            back: back_shape(s),
            ..Parameters::default()
        };
        let mut patient = models
            .patient(&models.plant_tables, parameters, s.surface.as_ref())
            .map_err(&f)?;
        patient.contact = contact_settings(s);
        patient.placement.cc = cc_placement(s);
        let body = Pose::from_column_slice(offset);
        let cfg = patient.configure(&body).map_err(|e| {
            f(format!(
                "no feasible placement/contact for this body offset: {e}"
            ))
        })?;
        let mask = Roi::ALL.map(|r| s.rois.contains(&r));
        Ok(Plant {
            q: cfg.placed,
            anchors: patient.patches_at(&cfg).anchors,
            patient,
            cfg,
            mask,
            rois: [[0.0; 6]; 4],
            forces: [0.0; COUNT],
            stability_margin: 0.0,
        })
    }

    /// The equilibrium at couch pose `couch` and pistons `pistons`; its outputs.
    pub(super) fn step(&mut self, couch: &Pose, pistons: &[f64; COUNT]) -> Result<(), Failure> {
        let f = fail("anatomy");
        let u = Pistons::from_column_slice(pistons);
        let zero = Vector3::zeros();
        let p = &self.patient;
        let (sol, anchors) = match p.contact.kind {
            ContactKind::Point => p
                .solve_from(&self.cfg, couch, &u, &zero, &self.q)
                .or_else(|_| p.solve_from(&self.cfg, couch, &u, &zero, &self.cfg.placed))
                .map(|s| (s, self.anchors)),
            ContactKind::Stuck => {
                // As Anatomy.fmu: the patches stuck where the last step left them, the solve
                // from the last equilibrium, else from the placed head; then the return mapping.
                let law = p.law(&u).map_err(|e| f(e.to_string()))?;
                p.solve_stuck(&self.cfg, couch, &law, &zero, &self.q, &self.anchors)
                    .or_else(|_| {
                        p.solve_stuck(
                            &self.cfg,
                            couch,
                            &law,
                            &zero,
                            &self.cfg.placed,
                            &self.anchors,
                        )
                    })
                    .map(|s| (s.solution, s.anchors))
            }
        }
        .map_err(|e| f(format!("equilibrium: {e}")))?;
        let q = sol.equilibrium.q;
        let law = p.law(&u).map_err(|e| f(e.to_string()))?;
        let state = p.model.forward(&q);
        let mut x = [0.0; COUNT];
        let mut forces = [0.0; COUNT];
        for (i, a) in Slot::ALL.into_iter().enumerate() {
            let c = sol.contact().normal(
                &state,
                &self.cfg.geometry[i],
                law.free_deflection(a),
                law.sphere_curvature(a),
            );
            x[i] = c.compression.max(0.0);
            forces[i] = law.force(a, x[i]);
            if !forces[i].is_finite() {
                return Err(Failure::Component {
                    component: "membrane",
                    message: format!(
                        "actuator {} at compression {} m: outside the membrane's range",
                        a.name(),
                        x[i]
                    ),
                });
            }
        }
        // Eq. (7-3): the ROI in the room, carried by the couch and the body, which lies in
        // the device at its seat plus the body offset (`Patient::seated`, as Anatomy.fmu).
        let base = compose(couch, &p.seated(&self.cfg.body_offset));
        let mut rois = [[0.0; 6]; 4];
        for (i, roi) in anatomy::Roi::ALL.into_iter().enumerate() {
            if !self.mask[i] {
                continue;
            }
            let c = roi_output(&p.model, &p.lower, &q, roi)
                .map_err(|e| f(format!("ROI {}: {e}", roi.name())))?;
            let pose = compose(&base, &c.pose);
            rois[i] = std::array::from_fn(|a| pose[a]);
        }
        self.q = q;
        self.anchors = anchors;
        self.forces = forces;
        self.rois = rois;
        self.stability_margin = sol.equilibrium.stability_margin();
        Ok(())
    }
}

/// ChaCha stream of `Membrane.fmu`'s force-noise generator ("membrane").
pub(super) const FORCE_NOISE_STREAM: u64 = 0x6d65_6d62_7261_6e65;

/// A membrane's force sensor as `Membrane.fmu` has it: `measured_force = force + noise`, one
/// sample per communication point (the first drawn at initialisation).
#[derive(Debug, Clone)]
pub(super) struct ForceSensor {
    pub(super) sd: f64,
    pub(super) rng: ChaCha8Rng,
    pub(super) noise: f64,
}

impl ForceSensor {
    pub(super) fn new(sd: f64, seed: i32) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(u64::from(seed as u32));
        rng.set_stream(FORCE_NOISE_STREAM);
        let mut s = ForceSensor {
            sd,
            rng,
            noise: 0.0,
        };
        s.draw();
        s
    }

    /// One standard normal per call, whatever `sd`.
    pub(super) fn draw(&mut self) {
        let z: f64 = self.rng.sample(StandardNormal);
        self.noise = self.sd * z;
    }
}
