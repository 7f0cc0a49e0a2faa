//! FMU face of the head-neck anatomy (thesis Ch. 6): `Anatomy.fmu`.
//!
//! The anatomy-membrane algebraic loop is solved across the FMU boundary: in `fmi2DoStep` the
//! eight reported membrane points become the springs of one try ([`anatomy::membrane_spring`],
//! trusted within [`TRUST_BAND`]), the minimum of the total potential (Eq. 6-24;
//! [`Problem::minimise`]) gives the new compressions, and the master restores the saved state
//! between tries. At `exit_initialization` the head is placed and the contacts ray cast
//! (Section 7-5-1 step 2, [`patient::model::fitted_layout`]). Derivation, the choices and what
//! is refused: `docs/coupling.md`.

use anatomy::actuator::{Actuator as Slot, ActuatorGeometry, ActuatorLaw, PerActuator, COUNT};
use anatomy::back::BackShape;
use anatomy::contact::{ContactKind, ContactLaw, StuckPatch, POINT};
use anatomy::equilibrium::{Loads, Problem, Settings};
use anatomy::lower_neck::{roi_output, LowerNeck};
use anatomy::placement::CcPlacement;
use anatomy::pose::compose;
use anatomy::{Coordinates, Pose, Roi};
use fmu_runtime::{Kept, ModelError, ModelInfo};
use nalgebra::{Vector3, Vector5};
use patient::model::Parameters;
use serde::{Deserialize, Serialize};

fmu_runtime::variables! {
    /// The variables of the anatomy FMU (SI units; display units for people). Frame of Fig. 6-2
    /// (x LR, y CC, z AP); poses `[rx ry rz tx ty tz]`, extrinsic XYZ (Eq. 6-8).
    /// Start values of the membrane inputs: the Table 5-7 membranes at the reference
    /// configuration (Eq. 7-38: 15 N side, the back pair carrying the head), 6 digits.
    pub struct AnatomyVars {
        /// Couch pose, rotation about x (LR): rotates gravity in the body frame (Eq. 6-26).
        couch_rx: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Couch pose, rotation about y (CC): rotates gravity in the body frame (Eq. 6-26).
        couch_ry: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Couch pose, rotation about z (AP): rotates gravity in the body frame (Eq. 6-26).
        couch_rz: f64 = 0.0 => input().unit("rad").display("deg"),
        /// Couch pose, translation along x (LR): rotates gravity in the body frame (Eq. 6-26).
        couch_tx: f64 = 0.0 => input().unit("m").display("mm"),
        /// Couch pose, translation along y (CC): rotates gravity in the body frame (Eq. 6-26).
        couch_ty: f64 = 0.0 => input().unit("m").display("mm"),
        /// Couch pose, translation along z (AP): rotates gravity in the body frame (Eq. 6-26).
        couch_tz: f64 = 0.0 => input().unit("m").display("mm"),
        /// Force F of membrane 1 (A1-) at evaluated_compression_1 (Eq. 5-13).
        force_1: f64 = 15.0 => input().unit("N"),
        /// Stiffness k = dF/dx of membrane 1 (A1-) at evaluated_compression_1 (Eq. 5-14).
        stiffness_1: f64 = 9001.73 => input().unit("N/m").display("kN/m"),
        /// Free-inflation deflection delta of membrane 1 (A1-).
        free_deflection_1: f64 = 0.0168458 => input().unit("m").display("mm"),
        /// Curvature kappa = 1/R0 of the free-inflation sphere of membrane 1 (A1-) (Eq. 5-9); 0 for a flat membrane.
        sphere_curvature_1: f64 = 18.4281 => input().unit("1/m"),
        /// Compression at which force_1 and stiffness_1 were evaluated; negative (the start value): this FMU's own last compression_1.
        evaluated_compression_1: f64 = -1.0 => input().unit("m").display("mm"),
        /// Force F of membrane 2 (A2-) at evaluated_compression_2 (Eq. 5-13).
        force_2: f64 = 15.0 => input().unit("N"),
        /// Stiffness k = dF/dx of membrane 2 (A2-) at evaluated_compression_2 (Eq. 5-14).
        stiffness_2: f64 = 9001.73 => input().unit("N/m").display("kN/m"),
        /// Free-inflation deflection delta of membrane 2 (A2-).
        free_deflection_2: f64 = 0.0168458 => input().unit("m").display("mm"),
        /// Curvature kappa = 1/R0 of the free-inflation sphere of membrane 2 (A2-) (Eq. 5-9); 0 for a flat membrane.
        sphere_curvature_2: f64 = 18.4281 => input().unit("1/m"),
        /// Compression at which force_2 and stiffness_2 were evaluated; negative (the start value): this FMU's own last compression_2.
        evaluated_compression_2: f64 = -1.0 => input().unit("m").display("mm"),
        /// Force F of membrane 3 (A3-) at evaluated_compression_3 (Eq. 5-13).
        force_3: f64 = 15.0 => input().unit("N"),
        /// Stiffness k = dF/dx of membrane 3 (A3-) at evaluated_compression_3 (Eq. 5-14).
        stiffness_3: f64 = 9001.73 => input().unit("N/m").display("kN/m"),
        /// Free-inflation deflection delta of membrane 3 (A3-).
        free_deflection_3: f64 = 0.0168458 => input().unit("m").display("mm"),
        /// Curvature kappa = 1/R0 of the free-inflation sphere of membrane 3 (A3-) (Eq. 5-9); 0 for a flat membrane.
        sphere_curvature_3: f64 = 18.4281 => input().unit("1/m"),
        /// Compression at which force_3 and stiffness_3 were evaluated; negative (the start value): this FMU's own last compression_3.
        evaluated_compression_3: f64 = -1.0 => input().unit("m").display("mm"),
        /// Force F of membrane 4 (A1+) at evaluated_compression_4 (Eq. 5-13).
        force_4: f64 = 15.0 => input().unit("N"),
        /// Stiffness k = dF/dx of membrane 4 (A1+) at evaluated_compression_4 (Eq. 5-14).
        stiffness_4: f64 = 9001.73 => input().unit("N/m").display("kN/m"),
        /// Free-inflation deflection delta of membrane 4 (A1+).
        free_deflection_4: f64 = 0.0168458 => input().unit("m").display("mm"),
        /// Curvature kappa = 1/R0 of the free-inflation sphere of membrane 4 (A1+) (Eq. 5-9); 0 for a flat membrane.
        sphere_curvature_4: f64 = 18.4281 => input().unit("1/m"),
        /// Compression at which force_4 and stiffness_4 were evaluated; negative (the start value): this FMU's own last compression_4.
        evaluated_compression_4: f64 = -1.0 => input().unit("m").display("mm"),
        /// Force F of membrane 5 (A2+) at evaluated_compression_5 (Eq. 5-13).
        force_5: f64 = 15.0 => input().unit("N"),
        /// Stiffness k = dF/dx of membrane 5 (A2+) at evaluated_compression_5 (Eq. 5-14).
        stiffness_5: f64 = 9001.73 => input().unit("N/m").display("kN/m"),
        /// Free-inflation deflection delta of membrane 5 (A2+).
        free_deflection_5: f64 = 0.0168458 => input().unit("m").display("mm"),
        /// Curvature kappa = 1/R0 of the free-inflation sphere of membrane 5 (A2+) (Eq. 5-9); 0 for a flat membrane.
        sphere_curvature_5: f64 = 18.4281 => input().unit("1/m"),
        /// Compression at which force_5 and stiffness_5 were evaluated; negative (the start value): this FMU's own last compression_5.
        evaluated_compression_5: f64 = -1.0 => input().unit("m").display("mm"),
        /// Force F of membrane 6 (A3+) at evaluated_compression_6 (Eq. 5-13).
        force_6: f64 = 15.0 => input().unit("N"),
        /// Stiffness k = dF/dx of membrane 6 (A3+) at evaluated_compression_6 (Eq. 5-14).
        stiffness_6: f64 = 9001.73 => input().unit("N/m").display("kN/m"),
        /// Free-inflation deflection delta of membrane 6 (A3+).
        free_deflection_6: f64 = 0.0168458 => input().unit("m").display("mm"),
        /// Curvature kappa = 1/R0 of the free-inflation sphere of membrane 6 (A3+) (Eq. 5-9); 0 for a flat membrane.
        sphere_curvature_6: f64 = 18.4281 => input().unit("1/m"),
        /// Compression at which force_6 and stiffness_6 were evaluated; negative (the start value): this FMU's own last compression_6.
        evaluated_compression_6: f64 = -1.0 => input().unit("m").display("mm"),
        /// Force F of membrane 7 (A4) at evaluated_compression_7 (Eq. 5-13).
        force_7: f64 = 22.5715 => input().unit("N"),
        /// Stiffness k = dF/dx of membrane 7 (A4) at evaluated_compression_7 (Eq. 5-14).
        stiffness_7: f64 = 19761.4 => input().unit("N/m").display("kN/m"),
        /// Free-inflation deflection delta of membrane 7 (A4).
        free_deflection_7: f64 = 0.0171591 => input().unit("m").display("mm"),
        /// Curvature kappa = 1/R0 of the free-inflation sphere of membrane 7 (A4) (Eq. 5-9); 0 for a flat membrane.
        sphere_curvature_7: f64 = 9.26269 => input().unit("1/m"),
        /// Compression at which force_7 and stiffness_7 were evaluated; negative (the start value): this FMU's own last compression_7.
        evaluated_compression_7: f64 = -1.0 => input().unit("m").display("mm"),
        /// Force F of membrane 8 (A5) at evaluated_compression_8 (Eq. 5-13).
        force_8: f64 = 20.2001 => input().unit("N"),
        /// Stiffness k = dF/dx of membrane 8 (A5) at evaluated_compression_8 (Eq. 5-14).
        stiffness_8: f64 = 18073.6 => input().unit("N/m").display("kN/m"),
        /// Free-inflation deflection delta of membrane 8 (A5).
        free_deflection_8: f64 = 0.016977 => input().unit("m").display("mm"),
        /// Curvature kappa = 1/R0 of the free-inflation sphere of membrane 8 (A5) (Eq. 5-9); 0 for a flat membrane.
        sphere_curvature_8: f64 = 9.17979 => input().unit("1/m"),
        /// Compression at which force_8 and stiffness_8 were evaluated; negative (the start value): this FMU's own last compression_8.
        evaluated_compression_8: f64 = -1.0 => input().unit("m").display("mm"),
        /// Tangential stiffness k_t of membrane 1 (A1-)'s contact patch at evaluated_compression_1 (contact = 1, the stuck patch; docs/contact.md).
        tangential_stiffness_1: f64 = 1214.11 => input().unit("N/m").display("kN/m"),
        /// Tangential stiffness k_t of membrane 2 (A2-)'s contact patch at evaluated_compression_2 (contact = 1, the stuck patch; docs/contact.md).
        tangential_stiffness_2: f64 = 1214.11 => input().unit("N/m").display("kN/m"),
        /// Tangential stiffness k_t of membrane 3 (A3-)'s contact patch at evaluated_compression_3 (contact = 1, the stuck patch; docs/contact.md).
        tangential_stiffness_3: f64 = 1214.11 => input().unit("N/m").display("kN/m"),
        /// Tangential stiffness k_t of membrane 4 (A1+)'s contact patch at evaluated_compression_4 (contact = 1, the stuck patch; docs/contact.md).
        tangential_stiffness_4: f64 = 1214.11 => input().unit("N/m").display("kN/m"),
        /// Tangential stiffness k_t of membrane 5 (A2+)'s contact patch at evaluated_compression_5 (contact = 1, the stuck patch; docs/contact.md).
        tangential_stiffness_5: f64 = 1214.11 => input().unit("N/m").display("kN/m"),
        /// Tangential stiffness k_t of membrane 6 (A3+)'s contact patch at evaluated_compression_6 (contact = 1, the stuck patch; docs/contact.md).
        tangential_stiffness_6: f64 = 1214.11 => input().unit("N/m").display("kN/m"),
        /// Tangential stiffness k_t of membrane 7 (A4)'s contact patch at evaluated_compression_7 (contact = 1, the stuck patch; docs/contact.md).
        tangential_stiffness_7: f64 = 1295.37 => input().unit("N/m").display("kN/m"),
        /// Tangential stiffness k_t of membrane 8 (A5)'s contact patch at evaluated_compression_8 (contact = 1, the stuck patch; docs/contact.md).
        tangential_stiffness_8: f64 = 1204.6 => input().unit("N/m").display("kN/m"),
        /// External moment on the skull about x (LR), body frame (fixation studies, Table 7-4).
        moment_x: f64 = 0.0 => input().unit("N.m"),
        /// External moment on the skull about y (CC), body frame (fixation studies, Table 7-4).
        moment_y: f64 = 0.0 => input().unit("N.m"),
        /// External moment on the skull about z (AP), body frame (fixation studies, Table 7-4).
        moment_z: f64 = 0.0 => input().unit("N.m"),
        /// Joint coordinate q_1: LR translation (prismatic), at equilibrium (Table 6-4).
        q_1: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Joint coordinate q_2: AP translation (prismatic), at equilibrium (Table 6-4).
        q_2: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Joint coordinate q_3: lateral bending (C3-C2), at equilibrium (Table 6-4).
        q_3: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Joint coordinate q_4: axial rotation (C2-C1), at equilibrium (Table 6-4).
        q_4: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Joint coordinate q_5: extension-flexion (C1-skull), at equilibrium (Table 6-4).
        q_5: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Pose of the body (T1) in the treatment room, rotation about x (LR) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        body_rx: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Pose of the body (T1) in the treatment room, rotation about y (CC) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        body_ry: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Pose of the body (T1) in the treatment room, rotation about z (AP) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        body_rz: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Pose of the body (T1) in the treatment room, translation along x (LR) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        body_tx: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Pose of the body (T1) in the treatment room, translation along y (CC) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        body_ty: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Pose of the body (T1) in the treatment room, translation along z (AP) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        body_tz: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Pose of the vertebra C5 in the treatment room, rotation about x (LR) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        c5_rx: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Pose of the vertebra C5 in the treatment room, rotation about y (CC) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        c5_ry: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Pose of the vertebra C5 in the treatment room, rotation about z (AP) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        c5_rz: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Pose of the vertebra C5 in the treatment room, translation along x (LR) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        c5_tx: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Pose of the vertebra C5 in the treatment room, translation along y (CC) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        c5_ty: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Pose of the vertebra C5 in the treatment room, translation along z (AP) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        c5_tz: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Pose of the vertebra C2 in the treatment room, rotation about x (LR) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        c2_rx: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Pose of the vertebra C2 in the treatment room, rotation about y (CC) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        c2_ry: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Pose of the vertebra C2 in the treatment room, rotation about z (AP) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        c2_rz: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Pose of the vertebra C2 in the treatment room, translation along x (LR) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        c2_tx: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Pose of the vertebra C2 in the treatment room, translation along y (CC) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        c2_ty: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Pose of the vertebra C2 in the treatment room, translation along z (AP) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        c2_tz: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Pose of the skull (head CoG) in the treatment room, rotation about x (LR) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        skull_rx: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Pose of the skull (head CoG) in the treatment room, rotation about y (CC) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        skull_ry: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Pose of the skull (head CoG) in the treatment room, rotation about z (AP) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        skull_rz: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Pose of the skull (head CoG) in the treatment room, translation along x (LR) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        skull_tx: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Pose of the skull (head CoG) in the treatment room, translation along y (CC) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        skull_ty: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Pose of the skull (head CoG) in the treatment room, translation along z (AP) (p^c + p^b + c(q), Eq. 7-3); 0 when the ROI is not selected.
        skull_tz: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Compression x of membrane 1 (A1-) at the equilibrium (Eq. 6-32); 0 without contact.
        compression_1: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Gap delta - x of membrane 1 (A1-): contact surface to clamp plane.
        gap_1: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Compression x of membrane 2 (A2-) at the equilibrium (Eq. 6-32); 0 without contact.
        compression_2: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Gap delta - x of membrane 2 (A2-): contact surface to clamp plane.
        gap_2: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Compression x of membrane 3 (A3-) at the equilibrium (Eq. 6-32); 0 without contact.
        compression_3: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Gap delta - x of membrane 3 (A3-): contact surface to clamp plane.
        gap_3: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Compression x of membrane 4 (A1+) at the equilibrium (Eq. 6-32); 0 without contact.
        compression_4: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Gap delta - x of membrane 4 (A1+): contact surface to clamp plane.
        gap_4: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Compression x of membrane 5 (A2+) at the equilibrium (Eq. 6-32); 0 without contact.
        compression_5: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Gap delta - x of membrane 5 (A2+): contact surface to clamp plane.
        gap_5: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Compression x of membrane 6 (A3+) at the equilibrium (Eq. 6-32); 0 without contact.
        compression_6: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Gap delta - x of membrane 6 (A3+): contact surface to clamp plane.
        gap_6: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Compression x of membrane 7 (A4) at the equilibrium (Eq. 6-32); 0 without contact.
        compression_7: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Gap delta - x of membrane 7 (A4): contact surface to clamp plane.
        gap_7: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Compression x of membrane 8 (A5) at the equilibrium (Eq. 6-32); 0 without contact.
        compression_8: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Gap delta - x of membrane 8 (A5): contact surface to clamp plane.
        gap_8: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Largest component of grad Pi at the solution (N or N m).
        equilibrium_residual: f64 = 0.0 => output().discrete(),
        /// Smallest eigenvalue of the symmetric part of the Hessian of the total potential at the equilibrium (N/m, N m/rad mixed: q in m and rad); positive: a strict minimum (a stable equilibrium).
        stability_margin: f64 = 0.0 => output().discrete(),
        /// Number of contact patches sliding at the equilibrium (their Coulomb bound mu F_n active; contact = 1).
        sliding_patches: i32 = 0 => output().discrete(),
        /// Why the last fmi2ExitInitializationMode or fmi2DoStep was refused (AnatomyStatus): 0 not refused, 1 invalid parameter, 2 no feasible placement, 3 invalid membrane input, 4 no equilibrium, 5 no equilibrium in front of the base plates, 6 head behind a base plate, 7 head off the device (outside the tested range), 8 C5 not stitched, 9 other. Set before the call returns; readable after fmi2Discard, and after fmi2Error as the FMI 2.0 state table allows (for diagnosis).
        status: i32 = 0 => output().min(0.0).max(9.0),
        /// Head mass (Table 6-1: 4.36 kg; Eq. 7-40).
        head_mass: f64 = anatomy::neck::HEAD_MASS => parameter().unit("kg").min(0.0),
        /// Neck length scale s: the neck length C7 to the head's CoG is s x 0.194 m (Eq. 7-40); a patient whose neck differs lies with his body shifted so that his skull at q = 0 is at the device centre (the seat, see the patient crate).
        neck_length_scale: f64 = 1.0 => parameter().min(0.5).max(1.5),
        /// Joint stiffness K_11, LR translation (Eq. 6-28: 87.49).
        joint_stiffness_1: f64 = 87.49 => parameter().unit("N/m").min(0.0),
        /// Joint stiffness K_22, AP translation (Eq. 6-28: 51.87).
        joint_stiffness_2: f64 = 51.87 => parameter().unit("N/m").min(0.0),
        /// Joint stiffness K_33, lateral bending (Eq. 6-28: 1.06).
        joint_stiffness_3: f64 = 1.06 => parameter().unit("N.m/rad").min(0.0),
        /// Joint stiffness K_44, axial rotation (Eq. 6-28: 1.63).
        joint_stiffness_4: f64 = 1.63 => parameter().unit("N.m/rad").min(0.0),
        /// Joint stiffness K_55, extension-flexion (Eq. 6-28: 0.68).
        joint_stiffness_5: f64 = 0.68 => parameter().unit("N.m/rad").min(0.0),
        /// Body offset p^b from the seated body, rotation about x (LR) (Section 7-5-1 step 2; Eq. 7-39).
        body_offset_rx: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Body offset p^b, rotation about y (CC) (Section 7-5-1 step 2; Eq. 7-39).
        body_offset_ry: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Body offset p^b, rotation about z (AP) (Section 7-5-1 step 2; Eq. 7-39).
        body_offset_rz: f64 = 0.0 => parameter().unit("rad").display("deg"),
        /// Body offset p^b, translation along x (LR) (Section 7-5-1 step 2; Eq. 7-39).
        body_offset_tx: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Body offset p^b, translation along y (CC) (Section 7-5-1 step 2; Eq. 7-39).
        body_offset_ty: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Body offset p^b, translation along z (AP) (Section 7-5-1 step 2; Eq. 7-39).
        body_offset_tz: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// ROIs computed: bit mask 1 body, 2 C5, 4 C2, 8 skull (15: all).
        rois: i32 = 15 => parameter().min(0.0).max(15.0),
        /// Contact law of the membranes on the head (anatomy::contact): 0 the thesis' frictionless point contact (Eq. 6-32), 1 the stuck patch (no-slip, normal force along the axis, tangential k_t bounded by Coulomb friction; docs/contact.md).
        contact: i32 = 1 => parameter().min(0.0).max(1.0),
        /// Head placement of Eq. (6-20): 0 the CC location weighted like the other translations (the nodding placement), 1 the CC location left out, the head goes where the body takes it along CC (docs/cc_offset.md).
        placement: i32 = 1 => parameter().min(0.0).max(1.0),
        /// Back of the head: 0 the generated head at Table 5-2's heights, 1 the thesis' back (Fig. 5-3: A4, A5 at 41.3 / 59.5 mm from the CoG on an occiput inclined 12.5 / 18.8 deg; anatomy::back).
        back: i32 = 1 => parameter().min(0.0).max(1.0),
        /// The patient's own head-and-neck surface in place of the generated head: a closed mesh file (.stl, .ply or .obj; an absolute path or relative to the working directory), scaled to the generated head's breadth (Table 6-1) and registered to its box (docs/surface.md); empty: the generated head.
        surface: String = String::new() => parameter(),
        /// Axes of the surface file: 0 the model frame (x LR, y CC, z AP), 1 RAS (x right, y anterior, z superior: FreeSurfer, MNE).
        surface_axes: i32 = 0 => parameter().min(0.0).max(1.0),
        /// Coulomb friction coefficient mu of skin on the membrane (contact = 1): in-vivo silicone on skin 0.61 +- 0.21, dry skin about 0.5.
        friction_coefficient: f64 = anatomy::contact::DEFAULT_FRICTION => parameter().min(0.0),
        /// Factor on the membranes' reported tangential stiffness k_t (contact = 1; 1 as reported, a sensitivity knob).
        tangential_stiffness_scale: f64 = 1.0 => parameter().min(0.0),
    }
}

/// Largest `|q_i - q_placed,i|` of an accepted equilibrium (the head's move from where it was
/// placed in the device at initialization): the range of the anatomy crate's kinematic
/// tests (`neck::tests::random_q`: +-20 mm on the prismatic joints, +-30 deg on the revolute
/// ones). Beyond it the eight point contacts no longer describe a head in the device: with the
/// head resting on a base plate, the extension moment of Table 7-4 swung it by 171 deg about
/// A5's contact in 8 of 100 fixation trials (the back of the head passes through the plate
/// between the contact points, which the model does not see). No thesis number.
const TESTED_RANGE: [f64; 5] = [
    0.02,
    0.02,
    std::f64::consts::FRAC_PI_6,
    std::f64::consts::FRAC_PI_6,
    std::f64::consts::FRAC_PI_6,
];

/// How one try models the membranes: the anatomy crate's ([`anatomy::membrane_spring`]),
/// on the Membrane FMU's base plates (`membrane::BASE_PLATE_STIFFNESS`).
pub use anatomy::membrane_spring::{PowerSpring, Tangent, TangentLaw, TRUST_BAND};

mod vars;
use vars::*;

/// What the anatomy keeps between steps (serialised as the FMU state).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Core {
    pub parameters: Parameters,
    /// The body's pose in the device: the seat of a patient whose neck differs from nominal
    /// plus the body offset parameters (`patient::Patient::seated`).
    pub body_in_device: Pose,
    pub geometry: [ActuatorGeometry; COUNT],
    /// The last equilibrium (start of the next solve).
    pub q: Coordinates,
    /// The placed head (Eq. 6-20): the second start when a solve from `q` fails.
    pub placed: Coordinates,
    /// The last compressions output.
    pub compression: [f64; COUNT],
    /// Per membrane, the spring of the last step (or of initialization) in which it reported a
    /// contact force ([`TangentLaw`]).
    pub prior: [Option<PowerSpring>; COUNT],
    /// The contact law (parameter `contact`).
    pub contact: ContactKind,
    /// Coulomb friction coefficient `mu` of the stuck patches.
    pub friction: f64,
    /// Factor on the reported tangential stiffnesses.
    pub tangential_scale: f64,
    /// Anchors `p*` of the stuck patches, body frame (where each patch sticks; moved by the
    /// return mapping after each accepted step, [`StuckPatch::slid_anchors`]).
    pub anchors: [Vector3<f64>; COUNT],
}

/// The anatomy model behind `Anatomy.fmu`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AnatomyFmu {
    pub core: Option<Core>,
    /// The patient crate's patient for the last parameters (chain, mesh and its ray-cast
    /// hierarchy: a pure function of the parameters, compared bit for bit), kept across
    /// fmi2Reset so that a trial with the same parameters only places the head and casts the
    /// rays for its body offset. Not serialized.
    #[serde(skip)]
    patient: Kept<patient::Patient>,
}

/// The values of the `status` output: why the anatomy refused its last
/// `fmi2ExitInitializationMode` (fmi2Error) or `fmi2DoStep` (fmi2Discard; fmi2Error only
/// before initialisation). The FMU sets it before returning; after a good call it is `Ok`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(i32)]
pub enum AnatomyStatus {
    /// The last call was not refused.
    Ok = 0,
    /// A parameter is invalid (initialisation).
    InvalidParameter = 1,
    /// No feasible head placement or contact for the body offset (initialisation).
    NoPlacement = 2,
    /// A membrane input is invalid (negative force, stiffness, ...).
    InvalidInput = 3,
    /// No equilibrium: the minimisation gives up (or a value is not finite).
    NoEquilibrium = 4,
    /// No equilibrium in front of the base plates: the potential falls towards a base plate.
    BasePlates = 5,
    /// An actuator loses contact: the head is behind its base plate (stroke < 0).
    BehindBasePlate = 6,
    /// The equilibrium lies outside the tested range (+-20 mm, +-30 deg from the placed head):
    /// the head has turned away from the device's contact points.
    HeadOffDevice = 7,
    /// The lower neck cannot be stitched for C5.
    NotStitched = 8,
    /// Anything else (a call out of order).
    Other = 9,
}

impl AnatomyStatus {
    /// The status of an equilibrium the minimisation refused.
    fn of_equilibrium(e: &anatomy::equilibrium::EquilibriumError) -> AnatomyStatus {
        use anatomy::equilibrium::EquilibriumError as E;
        match e {
            E::AgainstBasePlate { .. } => AnatomyStatus::BasePlates,
            E::InfeasibleContact { .. } => AnatomyStatus::BehindBasePlate,
            E::NotFinite { .. } | E::NoConvergence { .. } | E::Singular => {
                AnatomyStatus::NoEquilibrium
            }
        }
    }
}

/// A refused call: its `status` and its error.
type Refused = (AnatomyStatus, ModelError);

/// `map_err` for a refusal with status `s`.
fn refused(s: AnatomyStatus) -> impl FnOnce(ModelError) -> Refused {
    move |e| (s, e)
}

fn param_error(variable: &str, e: impl std::fmt::Display) -> ModelError {
    ModelError::Error(format!("parameter {variable}: {e}"))
}

impl Core {
    /// The stuck patches of this step for the membrane inputs `tangents` and tangential
    /// stiffnesses `kt` (contact = 1): anchored where the last accepted step left them, with
    /// `k_t` and the Coulomb bound `mu F_e` of each membrane at the compression it was
    /// evaluated at (at the master's fixed point, its own compression).
    fn patches(&self, tangents: &[Tangent; COUNT], kt: &PerActuator) -> Option<StuckPatch> {
        (self.contact == ContactKind::Stuck).then(|| {
            let f = PerActuator::from_fn(|i, _| tangents[i].force);
            StuckPatch::at(self.anchors).with_coefficients(
                &(kt * self.tangential_scale),
                &f,
                self.friction,
            )
        })
    }

    /// Compressions and gaps at `q` for `law` under the contact law `contact` (Eq. 6-32 for
    /// the point contact, its axial form Eq. 6-33 for the stuck patch).
    fn actuators(
        &self,
        q: &Coordinates,
        law: &TangentLaw,
        contact: &dyn ContactLaw,
    ) -> ([f64; COUNT], [f64; COUNT]) {
        let m = self.parameters.head_neck();
        let s = m.forward(q);
        let mut x = [0.0; COUNT];
        let mut gap = [0.0; COUNT];
        for (i, a) in Slot::ALL.into_iter().enumerate() {
            let c = contact.normal(
                &s,
                &self.geometry[i],
                law.free_deflection(a),
                law.sphere_curvature(a),
            );
            // A membrane without contact has compression 0 (its FMU refuses x < 0); one pressed
            // flat against its base plate has x = delta (the plate takes the rest, see
            // `TangentLaw::base_plate_stiffness`); the gap keeps the true distance of the
            // contact point from the clamp plane (negative behind it).
            x[i] = c.compression.min(law.free_deflection(a)).max(0.0);
            gap[i] = law.free_deflection(a) - c.compression;
        }
        (x, gap)
    }

    /// Outputs at `q` (ROIs in the treatment room: p^c + p^b + c(q), Eq. 7-3, with the couch
    /// pose of `vars`' inputs).
    fn write(
        &self,
        vars: &mut AnatomyVars,
        q: &Coordinates,
        x: &[f64; COUNT],
        gap: &[f64; COUNT],
        residual: f64,
    ) -> Result<(), ModelError> {
        let m = self.parameters.head_neck();
        let lower = LowerNeck::thesis();
        let couch = vars.couch();
        let mut poses = Vec::new();
        for roi in Roi::ALL {
            if vars.rois & (1 << roi.index()) == 0 {
                poses.push((roi, Pose::zeros()));
                continue;
            }
            let c = roi_output(&m, &lower, q, roi)
                .map_err(|e| ModelError::Discard(format!("ROI {}: {e}", roi.name())))?;
            // Eq. (7-3): the X-ray system sees the ROI in the room, where the couch pose
            // p^c carries the seated body (seat + p^b), which carries the ROI's pose c(q) in
            // the body frame.
            poses.push((
                roi,
                compose(&couch, &compose(&self.body_in_device, &c.pose)),
            ));
        }
        vars.set_q(q);
        for (roi, p) in poses {
            vars.set_roi(roi, &p);
        }
        vars.set_actuators(x, gap);
        vars.equilibrium_residual = residual;
        Ok(())
    }
}

impl fmu_runtime::Model for AnatomyFmu {
    type Vars = AnatomyVars;
    const INFO: ModelInfo = ModelInfo {
        model_name: "Anatomy",
        model_identifier: "Anatomy",
        description: "Head-neck anatomy (thesis Ch. 6): static equilibrium of the five-joint neck \
                      under gravity and eight membrane actuators, each taken as the power-law \
                      spring with the force and stiffness its membrane reported at the \
                      compression it was evaluated at; ROI poses and new compressions. Head \
                      placed by inverse kinematics and contacts by ray casting for the body \
                      offset at initialization.",
        default_step: 1.0,
        default_stop: 3.0,
    };

    fn new(_vars: &AnatomyVars, _resources: Option<&std::path::Path>) -> Result<Self, ModelError> {
        Ok(AnatomyFmu {
            core: None,
            patient: Kept::default(),
        })
    }

    /// A fresh model that keeps the patient of the last parameters.
    fn reset(
        &mut self,
        vars: &AnatomyVars,
        resources: Option<&std::path::Path>,
    ) -> Result<(), ModelError> {
        let patient = std::mem::take(&mut self.patient);
        *self = Self::new(vars, resources)?;
        self.patient = patient;
        Ok(())
    }

    /// A decoded FMU state: after initialization there is a core; its patient parameters
    /// pass the patient crate's checks and, with the contact law, friction and tangential
    /// scale, are those of the parameters; every pose, coordinate, geometry vector and
    /// anchor is finite (each actuation axis nonzero); the compressions are finite and
    /// >= 0; each kept spring has a finite force > 0, reference > 0 and exponent >= 1.
    fn validate(&self, vars: &AnatomyVars, initialized: bool) -> Result<(), String> {
        let Some(core) = &self.core else {
            return if initialized {
                Err("anatomy: an initialized state without the anatomy".into())
            } else {
                Ok(())
            };
        };
        let bad = |what: &str| Err(format!("anatomy: {what}"));
        core.parameters
            .validate()
            .map_err(|e| format!("anatomy: parameters: {e}"))?;
        if core.parameters != vars.parameters() {
            return bad("patient parameters are not those of the parameters");
        }
        if ContactKind::from_code(vars.contact) != Some(core.contact)
            || core.friction.to_bits() != vars.friction_coefficient.to_bits()
            || core.tangential_scale.to_bits() != vars.tangential_stiffness_scale.to_bits()
        {
            return bad("contact law is not that of the parameters");
        }
        if !(core.friction.is_finite() && core.friction >= 0.0) {
            return bad(&format!(
                "friction {} must be finite and >= 0",
                core.friction
            ));
        }
        if !(core.tangential_scale.is_finite() && core.tangential_scale > 0.0) {
            return bad(&format!(
                "tangential scale {} must be finite and > 0",
                core.tangential_scale
            ));
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !finite(core.body_in_device.as_slice()) {
            return bad("body pose in the device is not finite");
        }
        if !finite(core.q.as_slice()) || !finite(core.placed.as_slice()) {
            return bad("coordinates q or the placed head are not finite");
        }
        for (i, g) in core.geometry.iter().enumerate() {
            let ok = finite(g.base.as_slice())
                && finite(g.axis.as_slice())
                && finite(g.contact.as_slice())
                && g.axis.norm() > 0.0;
            if !ok {
                return bad(&format!("geometry of actuator {} is not finite", i + 1));
            }
        }
        for (i, a) in core.anchors.iter().enumerate() {
            if !finite(a.as_slice()) {
                return bad(&format!("anchor of actuator {} is not finite", i + 1));
            }
        }
        for (i, &x) in core.compression.iter().enumerate() {
            if !(x.is_finite() && x >= 0.0) {
                return bad(&format!(
                    "compression {x} of actuator {} must be finite and >= 0",
                    i + 1
                ));
            }
        }
        for (i, s) in core.prior.iter().enumerate() {
            if let Some(s) = s {
                let ok = s.force.is_finite()
                    && s.force > 0.0
                    && s.reference.is_finite()
                    && s.reference > 0.0
                    && s.exponent.is_finite()
                    && s.exponent >= 1.0;
                if !ok {
                    return bad(&format!(
                        "kept spring {s:?} of actuator {} is invalid",
                        i + 1
                    ));
                }
            }
        }
        Ok(())
    }

    /// A deserialized state keeps (shares) this instance's patient for later resets.
    fn deserialized(
        &mut self,
        instance: &Self,
        _resources: Option<&std::path::Path>,
    ) -> Result<(), ModelError> {
        self.patient = instance.patient.clone();
        Ok(())
    }

    fn exit_initialization(&mut self, vars: &mut AnatomyVars) -> Result<(), ModelError> {
        let r = self.initialise(vars);
        vars.status = r.as_ref().map_or_else(|(s, _)| *s, |_| AnatomyStatus::Ok) as i32;
        r.map_err(|(_, e)| e)
    }

    fn do_step(&mut self, _t: f64, _h: f64, vars: &mut AnatomyVars) -> Result<(), ModelError> {
        let r = self.step(vars);
        vars.status = r.as_ref().map_or_else(|(s, _)| *s, |_| AnatomyStatus::Ok) as i32;
        r.map_err(|(_, e)| e)
    }
}

impl AnatomyFmu {
    fn initialise(&mut self, vars: &mut AnatomyVars) -> Result<(), Refused> {
        let Checked {
            parameters,
            contact,
            cc,
            axes,
        } = vars
            .checked()
            .map_err(refused(AnatomyStatus::InvalidParameter))?;
        let body_offset = vars.body_offset();
        // The patient crate's configuration (placement + ray cast on its fitted device); the
        // membrane model inside it is not used here.
        let key = (&parameters, cc, vars.surface.as_str(), vars.surface_axes);
        let p = self
            .patient
            .get_or_try_insert(&key, || {
                let mut p = patient::Patient::new(
                    patient::Membranes::table_5_7(&patient::MembraneModel::Geometric)
                        .map_err(|e| ModelError::Error(e.to_string()))?,
                    parameters,
                )
                .map_err(|e| ModelError::Error(e.to_string()))?;
                p.placement.cc = cc;
                if !vars.surface.is_empty() {
                    p = p.with_surface(read_surface(&vars.surface, axes)?);
                }
                Ok::<_, ModelError>(p)
            })
            .map_err(refused(AnatomyStatus::InvalidParameter))?;
        let cfg = p.configure(&body_offset).map_err(|e| {
            let s = match e {
                patient::PatientError::Stitch(_) => AnatomyStatus::NotStitched,
                _ => AnatomyStatus::NoPlacement,
            };
            (
                s,
                param_error(
                    "body_offset_*",
                    format!("no feasible placement/contact for this body offset: {e}"),
                ),
            )
        })?;
        let mut core = Core {
            parameters,
            body_in_device: p.seated(&body_offset),
            geometry: cfg.geometry,
            q: cfg.placed,
            placed: cfg.placed,
            compression: [0.0; COUNT],
            prior: [None; COUNT],
            contact,
            friction: vars.friction_coefficient,
            tangential_scale: vars.tangential_stiffness_scale,
            // The membranes stick where they touch the placed head.
            anchors: p.patches_at(&cfg).anchors,
        };
        // Initial outputs: the placed head; compressions from the membrane inputs if they are
        // usable (else 0).
        let (x, gap) = match vars.tangents(&core.compression) {
            Ok(t) => {
                let law = TangentLaw::new(t, &core.prior, membrane::BASE_PLATE_STIFFNESS);
                core.prior = law.spring;
                let contact: &dyn ContactLaw = match contact {
                    ContactKind::Point => &POINT,
                    ContactKind::Stuck => &StuckPatch::at(core.anchors),
                };
                core.actuators(&core.q, &law, contact)
            }
            Err(_) => ([0.0; COUNT], [0.0; COUNT]),
        };
        let q = core.q;
        core.write(vars, &q, &x, &gap, 0.0)
            .map_err(refused(AnatomyStatus::NotStitched))?;
        self.core = Some(Core {
            compression: x,
            ..core
        });
        Ok(())
    }

    fn step(&mut self, vars: &mut AnatomyVars) -> Result<(), Refused> {
        let core = self
            .core
            .as_ref()
            .ok_or_else(|| ModelError::Error("anatomy: do_step before initialization".into()))
            .map_err(refused(AnatomyStatus::Other))?;
        let tangents = vars
            .tangents(&core.compression)
            .map_err(refused(AnatomyStatus::InvalidInput))?;
        let kt = vars
            .tangential_stiffnesses()
            .map_err(refused(AnatomyStatus::InvalidInput))?;
        let patches = core.patches(&tangents, &kt);
        let contact: &dyn ContactLaw = match &patches {
            Some(p) => p,
            None => &POINT,
        };
        let law = TangentLaw::new(tangents, &core.prior, membrane::BASE_PLATE_STIFFNESS);
        let m = core.parameters.head_neck();
        let total = compose(&vars.couch(), &core.body_in_device);
        let r = anatomy::pose::rotation_from_angles(&Vector3::new(total[0], total[1], total[2]));
        let loads = Loads {
            moment: vars.moment(),
            ..Loads::rotated(&m, &r.inverse())
        };
        let problem = Problem {
            model: &m,
            actuators: &core.geometry,
            law: &law,
            loads,
            contact,
        };
        // Tolerance 1e-9 N (N m): a contact resting on a base plate (1e6 N/m) puts the
        // round-off of grad Pi at K_p |p| eps = 1e6 * 0.25 m * 2.2e-16 = 5.5e-11 N, above the
        // library's default 1e-11 (where 22 of the fixation trials then stopped one step short);
        // 1e-9 N moves a contact by at most 1e-9 / 7.75e3 N/m = 1.3e-13 m, below the master's
        // loop tolerance of 1e-12 m.
        let settings = Settings {
            max_iterations: 200,
            tolerance: 1e-9,
            ..Settings::default()
        };
        let eq = problem
            .minimise(&core.q, &settings)
            .or_else(|_| problem.minimise(&core.placed, &settings))
            .map_err(|e| {
                (
                    AnatomyStatus::of_equilibrium(&e),
                    ModelError::Discard(format!("equilibrium: {e}")),
                )
            })?;
        let moved = eq.q - core.placed;
        if let Some(i) = (0..5).find(|&i| moved[i].abs() > TESTED_RANGE[i]) {
            return Err(refused(AnatomyStatus::HeadOffDevice)(ModelError::Discard(
                format!(
                "equilibrium: q_{} = {} is {} from the placed head, outside the range in which \
                 the chain and its point contacts are tested (+-20 mm, +-30 deg): the head has \
                 turned away from the device's eight contact points (a minimum of this model, \
                 not of a head in the device)",
                i + 1,
                eq.q[i],
                moved[i]
            ),
            )));
        }
        let (x, gap) = core.actuators(&eq.q, &law, contact);
        let mut next = core.clone();
        next.q = eq.q;
        next.compression = x;
        next.prior = law.spring;
        if let Some(p) = &patches {
            // The return mapping: sliding patches move their anchors (StuckPatch::slid_anchors).
            let contacts = std::array::from_fn(|i| eq.actuators[i].contact);
            next.anchors = p.slid_anchors(&core.geometry, &contacts);
        }
        // Compute every output before changing anything (a Discard leaves the variables).
        let mut out = vars.clone();
        next.write(&mut out, &eq.q, &x, &gap, eq.residual.amax())
            .map_err(refused(AnatomyStatus::NotStitched))?;
        out.stability_margin = eq.stability_margin();
        out.sliding_patches = eq.actuators.iter().filter(|a| a.sliding).count() as i32;
        *vars = out;
        self.core = Some(next);
        Ok(())
    }
}

// The C entry points are exported by `cdylib/` (Anatomy.fmu) and, with the membranes, by `fmus/plant` (Plant.fmu).

#[cfg(test)]
mod tests;
