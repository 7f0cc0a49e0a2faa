//! The monolithic patient model: the head-neck anatomy of Chapter 6 clamped by the eight
//! membrane actuators of Chapter 5, linked directly (no co-simulation), and the controller's
//! nominal model (Eq. 7-4) built on it.
//!
//! * [`law`]: the eight closed-volume membrane actuators (Table 5-7 side and back sets) as the
//!   anatomy's [`anatomy::actuator::ActuatorLaw`];
//! * [`model`]: [`Patient`]: patient parameters (neck length scale, head mass, joint
//!   stiffness; Section 7-4, Eq. 7-40), a configuration for a body offset (head placement by
//!   inverse kinematics, Section 7-5-1 step 2a, and contacts by ray casting, step 2b), the
//!   coupled equilibrium `q_eq(u^c, p^b, u^m)` (Eq. 6-24 with Eq. 6-26's rotated gravity), the
//!   reference input of Eq. (7-38) and the fixation study of Table 7-4;
//! * [`nominal`]: [`controller::NominalModel`] and [`controller::ParametricModel`] for
//!   [`Patient`].
//!
//! Pure: no I/O, no global state. SI units.
//!
//! Readings and choices (the device fitted to the median patient, the membranes' `u`-derivatives,
//! the reference input, the fixation figures) and the model's derivations: `docs/patient.md`.

#![forbid(unsafe_code)]

pub mod law;
pub mod model;
pub mod nominal;

pub use anatomy::back::BackShape;
pub use anatomy::contact::{ContactKind, DEFAULT_FRICTION};
pub use anatomy::placement::CcPlacement;
pub use law::{MembraneLaw, MembraneModel, Membranes};
pub use model::{Configuration, ContactSettings, Parameters, Patient, Reference, Solution};

/// What went wrong in the patient model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PatientError {
    #[error("membrane: {0}")]
    Membrane(#[from] membrane::MembraneError),
    #[error("equilibrium: {0}")]
    Equilibrium(#[from] anatomy::equilibrium::EquilibriumError),
    #[error("head placement: {0}")]
    Placement(#[from] anatomy::placement::PlacementError),
    #[error("contacts: {0}")]
    Mesh(#[from] anatomy::mesh::MeshError),
    #[error("C5 stitch: {0}")]
    Stitch(#[from] anatomy::lower_neck::StitchError),
    #[error("actuator {actuator} cannot press with {force} N on a contact {gap} m from its clamp plane even at u = 1")]
    Unreachable {
        actuator: &'static str,
        force: f64,
        gap: f64,
    },
    #[error("reference input (Eq. 7-38), step {step} of Patient::reference_at: {reason}")]
    Reference { step: u8, reason: &'static str },
    #[error("{name} = {value} is invalid: {reason}")]
    Invalid {
        name: &'static str,
        value: f64,
        reason: &'static str,
    },
}
