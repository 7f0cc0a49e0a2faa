//! The FMU variables read and written around one equilibrium: the inputs as the library
//! takes them (couch pose, body offset, parameters, the membranes' outputs as tangent laws),
//! the parameters an initialization checks ([`AnatomyVars::checked`]), and the outputs
//! (coordinates, actuators, ROI poses).

use super::*;

impl AnatomyVars {
    pub fn couch(&self) -> Pose {
        Pose::new(
            self.couch_rx,
            self.couch_ry,
            self.couch_rz,
            self.couch_tx,
            self.couch_ty,
            self.couch_tz,
        )
    }

    pub(crate) fn body_offset(&self) -> Pose {
        Pose::new(
            self.body_offset_rx,
            self.body_offset_ry,
            self.body_offset_rz,
            self.body_offset_tx,
            self.body_offset_ty,
            self.body_offset_tz,
        )
    }

    pub(crate) fn parameters(&self) -> Parameters {
        Parameters {
            neck_length_scale: self.neck_length_scale,
            head_mass: self.head_mass,
            stiffness: Vector5::new(
                self.joint_stiffness_1,
                self.joint_stiffness_2,
                self.joint_stiffness_3,
                self.joint_stiffness_4,
                self.joint_stiffness_5,
            ),
            back: match self.back {
                0 => BackShape::Generated,
                _ => BackShape::Thesis,
            },
        }
    }

    /// `(force, stiffness, free_deflection, sphere_curvature, evaluated_compression)` per actuator.
    pub(crate) fn membrane_inputs(&self) -> [[f64; 5]; COUNT] {
        [
            [
                self.force_1,
                self.stiffness_1,
                self.free_deflection_1,
                self.sphere_curvature_1,
                self.evaluated_compression_1,
            ],
            [
                self.force_2,
                self.stiffness_2,
                self.free_deflection_2,
                self.sphere_curvature_2,
                self.evaluated_compression_2,
            ],
            [
                self.force_3,
                self.stiffness_3,
                self.free_deflection_3,
                self.sphere_curvature_3,
                self.evaluated_compression_3,
            ],
            [
                self.force_4,
                self.stiffness_4,
                self.free_deflection_4,
                self.sphere_curvature_4,
                self.evaluated_compression_4,
            ],
            [
                self.force_5,
                self.stiffness_5,
                self.free_deflection_5,
                self.sphere_curvature_5,
                self.evaluated_compression_5,
            ],
            [
                self.force_6,
                self.stiffness_6,
                self.free_deflection_6,
                self.sphere_curvature_6,
                self.evaluated_compression_6,
            ],
            [
                self.force_7,
                self.stiffness_7,
                self.free_deflection_7,
                self.sphere_curvature_7,
                self.evaluated_compression_7,
            ],
            [
                self.force_8,
                self.stiffness_8,
                self.free_deflection_8,
                self.sphere_curvature_8,
                self.evaluated_compression_8,
            ],
        ]
    }

    /// The membranes as reported, or a Discard naming the first bad input. `own` are this
    /// FMU's last compressions (used where evaluated_compression_i < 0).
    pub fn tangents(&self, own: &[f64; COUNT]) -> Result<[Tangent; COUNT], ModelError> {
        let inp = self.membrane_inputs();
        let mut out = [Tangent {
            force: 0.0,
            stiffness: 0.0,
            free_deflection: 0.0,
            sphere_curvature: 0.0,
            evaluated_compression: 0.0,
        }; COUNT];
        for i in 0..COUNT {
            let [f, k, d, kappa, x] = inp[i];
            let n = i + 1;
            let bad = |name: &str, v: f64, why: &str| {
                Err(ModelError::Discard(format!(
                    "input {name}_{n} = {v}: {why}; the step is refused and nothing changed"
                )))
            };
            if f < 0.0 {
                return bad("force", f, "a membrane force cannot be negative");
            }
            if k < 0.0 {
                return bad("stiffness", k, "a membrane stiffness cannot be negative");
            }
            // A flat membrane (u = 0) has delta = kappa = 0: a valid state (Table 7-1).
            if !(d.is_finite() && d >= 0.0) {
                return bad(
                    "free_deflection",
                    d,
                    "must be finite and non-negative (0: a flat membrane)",
                );
            }
            if !(kappa.is_finite() && kappa >= 0.0) {
                return bad(
                    "sphere_curvature",
                    kappa,
                    "must be finite and non-negative (0: a flat membrane)",
                );
            }
            out[i] = Tangent {
                force: f,
                stiffness: k,
                free_deflection: d,
                sphere_curvature: kappa,
                evaluated_compression: if x < 0.0 { own[i] } else { x },
            };
        }
        Ok(out)
    }

    /// The tangential stiffnesses `tangential_stiffness_i`, or a Discard naming the first bad
    /// one.
    pub fn tangential_stiffnesses(&self) -> Result<PerActuator, ModelError> {
        let k = [
            self.tangential_stiffness_1,
            self.tangential_stiffness_2,
            self.tangential_stiffness_3,
            self.tangential_stiffness_4,
            self.tangential_stiffness_5,
            self.tangential_stiffness_6,
            self.tangential_stiffness_7,
            self.tangential_stiffness_8,
        ];
        for (i, v) in k.iter().enumerate() {
            if !(v.is_finite() && *v >= 0.0) {
                return Err(ModelError::Discard(format!(
                    "input tangential_stiffness_{} = {v}: a tangential stiffness must be finite \
                     and non-negative; the step is refused and nothing changed",
                    i + 1
                )));
            }
        }
        Ok(PerActuator::from_column_slice(&k))
    }

    pub fn moment(&self) -> Vector3<f64> {
        Vector3::new(self.moment_x, self.moment_y, self.moment_z)
    }

    pub(crate) fn set_q(&mut self, q: &Coordinates) {
        self.q_1 = q[0];
        self.q_2 = q[1];
        self.q_3 = q[2];
        self.q_4 = q[3];
        self.q_5 = q[4];
    }

    pub(crate) fn set_actuators(&mut self, x: &[f64; COUNT], gap: &[f64; COUNT]) {
        let xs = [
            &mut self.compression_1,
            &mut self.compression_2,
            &mut self.compression_3,
            &mut self.compression_4,
            &mut self.compression_5,
            &mut self.compression_6,
            &mut self.compression_7,
            &mut self.compression_8,
        ];
        for (o, v) in xs.into_iter().zip(x) {
            *o = *v;
        }
        let gs = [
            &mut self.gap_1,
            &mut self.gap_2,
            &mut self.gap_3,
            &mut self.gap_4,
            &mut self.gap_5,
            &mut self.gap_6,
            &mut self.gap_7,
            &mut self.gap_8,
        ];
        for (o, v) in gs.into_iter().zip(gap) {
            *o = *v;
        }
    }

    pub(crate) fn set_roi(&mut self, roi: Roi, p: &Pose) {
        let o = match roi {
            Roi::Body => [
                &mut self.body_rx,
                &mut self.body_ry,
                &mut self.body_rz,
                &mut self.body_tx,
                &mut self.body_ty,
                &mut self.body_tz,
            ],
            Roi::C5 => [
                &mut self.c5_rx,
                &mut self.c5_ry,
                &mut self.c5_rz,
                &mut self.c5_tx,
                &mut self.c5_ty,
                &mut self.c5_tz,
            ],
            Roi::C2 => [
                &mut self.c2_rx,
                &mut self.c2_ry,
                &mut self.c2_rz,
                &mut self.c2_tx,
                &mut self.c2_ty,
                &mut self.c2_tz,
            ],
            Roi::Skull => [
                &mut self.skull_rx,
                &mut self.skull_ry,
                &mut self.skull_rz,
                &mut self.skull_tx,
                &mut self.skull_ty,
                &mut self.skull_tz,
            ],
        };
        for (o, v) in o.into_iter().zip(p.iter()) {
            *o = *v;
        }
    }

    /// The parameters an initialization needs, checked in declaration order; an error names
    /// the bad one.
    pub(crate) fn checked(&self) -> Result<Checked, ModelError> {
        let parameters = self.parameters();
        parameters.validate().map_err(|e| match e {
            patient::PatientError::Invalid { name, .. } => param_error(
                if name == "joint stiffness" {
                    "joint_stiffness_*"
                } else {
                    name
                },
                e,
            ),
            other => ModelError::Error(other.to_string()),
        })?;
        if !(0..=1).contains(&self.back) {
            return Err(param_error(
                "back",
                format!(
                    "{} is no back of the head (0 generated, 1 the thesis')",
                    self.back
                ),
            ));
        }
        let contact = ContactKind::from_code(self.contact).ok_or_else(|| {
            param_error(
                "contact",
                format!("{} is no contact law (0 point, 1 stuck)", self.contact),
            )
        })?;
        if !(self.friction_coefficient.is_finite() && self.friction_coefficient >= 0.0) {
            return Err(param_error(
                "friction_coefficient",
                format!("{} must be finite and >= 0", self.friction_coefficient),
            ));
        }
        if !(self.tangential_stiffness_scale.is_finite() && self.tangential_stiffness_scale > 0.0) {
            return Err(param_error(
                "tangential_stiffness_scale",
                format!("{} must be finite and > 0", self.tangential_stiffness_scale),
            ));
        }
        let cc = cc_placement(self.placement)?;
        let axes = anatomy::surface::Axes::from_code(self.surface_axes).ok_or_else(|| {
            param_error(
                "surface_axes",
                format!("{} is no axes (0 model, 1 RAS)", self.surface_axes),
            )
        })?;
        Ok(Checked {
            parameters,
            contact,
            cc,
            axes,
        })
    }
}

/// The checked parameters of an initialization ([`AnatomyVars::checked`]).
pub(crate) struct Checked {
    pub(crate) parameters: Parameters,
    pub(crate) contact: ContactKind,
    pub(crate) cc: CcPlacement,
    pub(crate) axes: anatomy::surface::Axes,
}

/// The head placement of Eq. (6-20) for the parameter `placement` (0 the CC location
/// weighted, 1 left out).
pub(crate) fn cc_placement(code: i32) -> Result<CcPlacement, ModelError> {
    match code {
        0 => Ok(CcPlacement::Weighted),
        1 => Ok(CcPlacement::Free),
        other => Err(param_error(
            "placement",
            format!("{other} is no head placement (0 CC weighted, 1 CC free)"),
        )),
    }
}

/// The registered surface of the mesh file `path` (the `surface` parameter); the error names
/// the file.
pub(crate) fn read_surface(
    path: &str,
    axes: anatomy::surface::Axes,
) -> Result<anatomy::mesh::HeadNeckMesh, ModelError> {
    let bad = |e: &dyn std::fmt::Display| param_error("surface", format!("{path}: {e}"));
    let format = anatomy::surface::Format::of(path)
        .ok_or_else(|| bad(&"not a mesh file name (.stl, .ply or .obj)"))?;
    let bytes = std::fs::read(path).map_err(|e| bad(&e))?;
    anatomy::surface::load(&bytes, format, axes)
        .map(|(mesh, _)| mesh)
        .map_err(|e| bad(&e))
}
