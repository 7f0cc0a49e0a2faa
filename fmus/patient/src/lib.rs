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
//! # Readings and choices
//! * The device is fitted to the median patient ([`model::fitted_layout`]): the Table 5-2
//!   axes are ray cast onto the generated head and neck at rest and each base plate sits
//!   10 mm ([`model::BASE_GAP`]) behind the hit point, in the 5-15 mm working range of the
//!   Table 5-7 designs. The anatomy crate's nominal 25 mm stand-off from the Table 5-2 points
//!   gives ray-cast strokes of about 33 mm, beyond the ~25 mm free deflection the Table 5-7
//!   membranes reach at `u = 1`.
//! * The membranes' `u`-derivatives (`d delta/du`, `dF/du` at fixed `x`) are central
//!   differences (the membrane library has no analytic ones); `d R0/du` follows from Eq. (5-9).
//! * The reference input (Eq. 7-38) is solved in the forces (see [`Patient::reference`]) and its
//!   KKT conditions are checked numerically.
//! * `d q_eq / d p^b` is by central differences through placement, ray cast and equilibrium;
//!   `d q_eq / d u^c` and `d q_eq / d u^m` by the implicit function theorem.
//! * The reference input (Eq. 7-38) with `F_min` above what the equilibrium allows: at `q0`
//!   the back pair alone carries the weight (`F_A4 + F_A5 = F_g = 42.8 N`), so `F_min > 21.4 N`
//!   cannot hold on both; `F_min` is then soft (the least shortfall, as the thesis' controller
//!   treats it, Table 7-1) and `F_max` hard on the side actuators ([`Patient::reference_at`]).
//! * Fixation (Table 7-4): extension 1.18 deg / 0.40 mm, lateral bending 0.22 / 0.001, axial
//!   rotation 0.33 / 0.08 (thesis 0.14/0.10, 0.06/0.09, 0.14/0.48; requirement 0.3 / 0.6):
//!   only lateral bending meets it. The cause (the nearly free AP translation of Eq. 6-28
//!   turns the back pair into a couple with its 101 mm spacing; Table 5-4's fixed C4 pivot)
//!   is worked out in the module note of `anatomy::actuator`.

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
