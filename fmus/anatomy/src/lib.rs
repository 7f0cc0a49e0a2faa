//! Head-neck anatomy: the kinematic chain and the static equilibrium of the thesis' Chapter 6.
//!
//! The head is carried by a five-joint serial chain (two translations and three rotations of
//! the neck, Table 6-4) on the body (vertebra T1). Eight membrane actuators press on the head
//! and neck (Section 5-2); gravity pulls on the head; the neck resists with a linear joint
//! stiffness. The head settles where the total potential energy is stationary (Section 6-3).
//!
//! Modules, in the order data flows through them:
//! * [`pose`]: the pose vector `y = h(H)` (Eqs. 6-8..6-11), `h^-1`, pose sum (Eq. 7-3);
//! * [`chain`]: unit twists, product of exponentials, geometric Jacobian and Hessian
//!   (Eqs. 6-4..6-7, 6-14..6-19);
//! * [`neck`]: the head-neck chain with its stiffness, mass and ROIs (Tables 6-1, 6-4);
//! * [`lower_neck`]: vertebra C5 by stitching a 15-coordinate lower neck to the chain by
//!   inverse kinematics (Section 6-2-2);
//! * [`actuator`]: actuator placement (Table 5-2, Fig. 5-3), the compression of Eq. (6-32)
//!   and the [`actuator::ActuatorLaw`] trait through which a membrane model plugs in;
//! * [`back`]: the back of the head and the back pair as Fig. 5-3 describes them (Eq. 5-8),
//!   a selectable alternative to the generated head;
//! * [`mesh`]: a parametric head-and-neck surface and ray casting of the actuator axes
//!   (Section 7-5-1b);
//! * [`surface`]: the patient's own surface from a mesh file (STL, PLY, OBJ) in place of the
//!   generated one, registered to the chain as it is (parsed from bytes: no I/O here);
//! * [`equilibrium`]: minimum total potential energy (Eqs. 6-21..6-38), Newton/LM solve,
//!   `d q_eq / d u` (Eq. 7-18) and an independent load balance;
//! * [`placement`]: head placement by inverse kinematics (Eq. 6-20);
//! * [`membrane_spring`]: the membranes as springs within one try of the anatomy-membrane loop
//!   solved across the FMU boundary (`Anatomy.fmu`, `docs/coupling.md`).
//!
//! Everything is SI (m, rad, N) and pure: no I/O, no global state.
//!
//! # Typical use (one step of Section 7-5-1)
//! body offset -> [`placement::place_head`] -> [`mesh::contacts`] (ray cast) ->
//! [`equilibrium::Problem::solve`] with an [`actuator::ActuatorLaw`] -> `q_eq`, forces,
//! [`equilibrium::Problem::input_sensitivity`] (`d q_eq / d u`) and ROI poses/Jacobians
//! ([`lower_neck::roi_output`]). See `tests/pipeline.rs`.
//!
//! # Readings and choices (each is documented in its module)
//! * Table 6-4's garbled rotation points are reconstructed from `v = u x omega` and checked
//!   against Table 6-1's lengths ([`neck`]).
//! * Poses use extrinsic XYZ (`R = Rz Ry Rx`) as the text says, extracted with `atan2`; the
//!   printed Eq. (6-10) is the intrinsic form ([`pose`]).
//! * The geometric Jacobian drives the potential; the pose-vector Jacobian drives fits of pose
//!   vectors (head placement) ([`chain`]).
//! * C5 comes from the thesis' inverse-kinematics stitch of a 15-coordinate lower neck, on a
//!   slightly lordotic arc so that the stitch is exact ([`lower_neck`]).
//! * A3's position, the back pair's reading of Fig. 5-3, the links the actuators press on and
//!   the base plates are choices ([`actuator`]).
//! * The actuator energy uses the physical sign `dU/dx = +F` (Eq. 6-31 prints `-F`); the
//!   point contact of Eq. (6-32) gives each actuator a negative transverse stiffness
//!   `-F/|p_nu - p_0|`, so equilibria are checked for stability ([`equilibrium`]).
//! * The head mesh is generated (ellipsoid and elliptic cylinder), not the thesis' mesh (ref. 74)
//!   ([`mesh`]); a patient's own closed surface from a file can replace it, scaled to the
//!   generated head's breadth and registered to its box ([`surface`], `docs/surface.md`).

#![forbid(unsafe_code)]

pub mod actuator;
pub mod back;
pub mod chain;
pub mod contact;
pub mod equilibrium;
pub mod lower_neck;
pub mod membrane_spring;
pub mod mesh;
pub mod neck;
pub mod placement;
pub mod pose;
pub mod surface;
#[cfg(test)]
mod test_support;

pub use neck::{Coordinates, HeadNeck, Jacobian, Link, Roi, RoiSet};
pub use pose::{Pose, Transform};
