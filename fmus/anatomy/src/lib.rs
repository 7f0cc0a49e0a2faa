//! Head-neck anatomy: the kinematic chain and the static equilibrium of the thesis' Chapter 6.
//! A five-joint neck (Table 6-4) on the body carries the head; membranes, gravity and the neck's
//! stiffness meet where the total potential energy is stationary (Section 6-3). SI, pure (no
//! I/O). Typical use, readings and choices: `docs/anatomy.md`.
//!
//! Modules, in the order data flows through them:
//! * [`pose`]: the pose vector `y = h(H)` (Eqs. 6-8..6-11), `h^-1`, pose sum (Eq. 7-3);
//! * [`chain`]: twists, product of exponentials, Jacobian and Hessian (Eqs. 6-4..6-7, 6-14..6-19);
//! * [`neck`]: the head-neck chain with its stiffness, mass and ROIs (Tables 6-1, 6-4);
//! * [`lower_neck`]: vertebra C5 by an inverse-kinematics stitch (Section 6-2-2);
//! * [`actuator`]: placement (Table 5-2, Fig. 5-3), Eq. (6-32), [`actuator::ActuatorLaw`];
//! * [`back`]: the back of the head and the back pair of Fig. 5-3 (Eq. 5-8);
//! * [`mesh`]: a parametric head-and-neck surface and ray casting (Section 7-5-1b);
//! * [`surface`]: the patient's own surface from a mesh file (STL, PLY, OBJ);
//! * [`contact`]: the contact law, how a membrane's force acts on the head;
//! * [`equilibrium`]: minimum potential energy (Eqs. 6-21..6-38), `d q_eq / d u` (Eq. 7-18);
//! * [`placement`]: head placement by inverse kinematics (Eq. 6-20);
//! * [`membrane_spring`]: the membranes as springs within one try of the FMU-boundary loop.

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
