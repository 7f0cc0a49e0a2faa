//! FMU face of the stereoscopic X-ray registration: the variables of `XRay.fmu` and their
//! mapping onto the [`xray`] physics crate. The interface is described in `fmus/xray/README.md`.
//!
//! Per communication step (one correction iteration of Section 7-2): the master sets the true
//! ROI poses; if `measure` is true, `fmi2DoStep` takes one stereoscopic measurement (Eq. 7-12)
//! and the measured poses, validity flags, dose and registration time are readable afterwards.
//! A failed registration (outside the capture range, dropout, ROI masked off) sets `valid_<roi>`
//! false and the measured pose to 0 rather than NaN (FMI outputs should be numbers); a consumer
//! must look at `valid_<roi>` (the `O_k` of Eq. 7-13). At initialization nothing has been
//! measured: all `valid_<roi>` false, dose and time 0.

use fmu_runtime::{ModelError, ModelInfo};
use serde::{Deserialize, Serialize};
use xray::{Pose, Registration, RoiSettings, XRay, XRayError, XRaySettings};

fmu_runtime::variables! {
    /// The variables of the X-ray FMU. ROIs: body, c5, c2, skull. Poses: Tait-Bryan XYZ,
    /// active, extrinsic; frame of Fig. 6-2 (x LR, y CC, z AP).
    pub struct XRayVars {
        /// True pose of the body: rotation about x (LR), held over the step.
        true_body_rx: f64 = 0.0 => input().unit("rad").display("deg"),
        /// True pose of the body: rotation about y (CC), held over the step.
        true_body_ry: f64 = 0.0 => input().unit("rad").display("deg"),
        /// True pose of the body: rotation about z (AP), held over the step.
        true_body_rz: f64 = 0.0 => input().unit("rad").display("deg"),
        /// True pose of the body: translation along x (LR), held over the step.
        true_body_tx: f64 = 0.0 => input().unit("m").display("mm"),
        /// True pose of the body: translation along y (CC), held over the step.
        true_body_ty: f64 = 0.0 => input().unit("m").display("mm"),
        /// True pose of the body: translation along z (AP), held over the step.
        true_body_tz: f64 = 0.0 => input().unit("m").display("mm"),
        /// True pose of vertebra C5: rotation about x (LR), held over the step.
        true_c5_rx: f64 = 0.0 => input().unit("rad").display("deg"),
        /// True pose of vertebra C5: rotation about y (CC), held over the step.
        true_c5_ry: f64 = 0.0 => input().unit("rad").display("deg"),
        /// True pose of vertebra C5: rotation about z (AP), held over the step.
        true_c5_rz: f64 = 0.0 => input().unit("rad").display("deg"),
        /// True pose of vertebra C5: translation along x (LR), held over the step.
        true_c5_tx: f64 = 0.0 => input().unit("m").display("mm"),
        /// True pose of vertebra C5: translation along y (CC), held over the step.
        true_c5_ty: f64 = 0.0 => input().unit("m").display("mm"),
        /// True pose of vertebra C5: translation along z (AP), held over the step.
        true_c5_tz: f64 = 0.0 => input().unit("m").display("mm"),
        /// True pose of vertebra C2: rotation about x (LR), held over the step.
        true_c2_rx: f64 = 0.0 => input().unit("rad").display("deg"),
        /// True pose of vertebra C2: rotation about y (CC), held over the step.
        true_c2_ry: f64 = 0.0 => input().unit("rad").display("deg"),
        /// True pose of vertebra C2: rotation about z (AP), held over the step.
        true_c2_rz: f64 = 0.0 => input().unit("rad").display("deg"),
        /// True pose of vertebra C2: translation along x (LR), held over the step.
        true_c2_tx: f64 = 0.0 => input().unit("m").display("mm"),
        /// True pose of vertebra C2: translation along y (CC), held over the step.
        true_c2_ty: f64 = 0.0 => input().unit("m").display("mm"),
        /// True pose of vertebra C2: translation along z (AP), held over the step.
        true_c2_tz: f64 = 0.0 => input().unit("m").display("mm"),
        /// True pose of the skull: rotation about x (LR), held over the step.
        true_skull_rx: f64 = 0.0 => input().unit("rad").display("deg"),
        /// True pose of the skull: rotation about y (CC), held over the step.
        true_skull_ry: f64 = 0.0 => input().unit("rad").display("deg"),
        /// True pose of the skull: rotation about z (AP), held over the step.
        true_skull_rz: f64 = 0.0 => input().unit("rad").display("deg"),
        /// True pose of the skull: translation along x (LR), held over the step.
        true_skull_tx: f64 = 0.0 => input().unit("m").display("mm"),
        /// True pose of the skull: translation along y (CC), held over the step.
        true_skull_ty: f64 = 0.0 => input().unit("m").display("mm"),
        /// True pose of the skull: translation along z (AP), held over the step.
        true_skull_tz: f64 = 0.0 => input().unit("m").display("mm"),
        /// False: take no images in this step (no dose, no registration time, outputs held).
        measure: bool = true => input(),

        /// Registered pose of the body: rotation about x (LR); 0 when valid_body is false.
        measured_body_rx: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Registered pose of the body: rotation about y (CC); 0 when valid_body is false.
        measured_body_ry: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Registered pose of the body: rotation about z (AP); 0 when valid_body is false.
        measured_body_rz: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Registered pose of the body: translation along x (LR); 0 when valid_body is false.
        measured_body_tx: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Registered pose of the body: translation along y (CC); 0 when valid_body is false.
        measured_body_ty: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Registered pose of the body: translation along z (AP); 0 when valid_body is false.
        measured_body_tz: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Registered pose of vertebra C5: rotation about x (LR); 0 when valid_c5 is false.
        measured_c5_rx: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Registered pose of vertebra C5: rotation about y (CC); 0 when valid_c5 is false.
        measured_c5_ry: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Registered pose of vertebra C5: rotation about z (AP); 0 when valid_c5 is false.
        measured_c5_rz: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Registered pose of vertebra C5: translation along x (LR); 0 when valid_c5 is false.
        measured_c5_tx: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Registered pose of vertebra C5: translation along y (CC); 0 when valid_c5 is false.
        measured_c5_ty: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Registered pose of vertebra C5: translation along z (AP); 0 when valid_c5 is false.
        measured_c5_tz: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Registered pose of vertebra C2: rotation about x (LR); 0 when valid_c2 is false.
        measured_c2_rx: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Registered pose of vertebra C2: rotation about y (CC); 0 when valid_c2 is false.
        measured_c2_ry: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Registered pose of vertebra C2: rotation about z (AP); 0 when valid_c2 is false.
        measured_c2_rz: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Registered pose of vertebra C2: translation along x (LR); 0 when valid_c2 is false.
        measured_c2_tx: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Registered pose of vertebra C2: translation along y (CC); 0 when valid_c2 is false.
        measured_c2_ty: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Registered pose of vertebra C2: translation along z (AP); 0 when valid_c2 is false.
        measured_c2_tz: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Registered pose of the skull: rotation about x (LR); 0 when valid_skull is false.
        measured_skull_rx: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Registered pose of the skull: rotation about y (CC); 0 when valid_skull is false.
        measured_skull_ry: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Registered pose of the skull: rotation about z (AP); 0 when valid_skull is false.
        measured_skull_rz: f64 = 0.0 => output().discrete().unit("rad").display("deg"),
        /// Registered pose of the skull: translation along x (LR); 0 when valid_skull is false.
        measured_skull_tx: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Registered pose of the skull: translation along y (CC); 0 when valid_skull is false.
        measured_skull_ty: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// Registered pose of the skull: translation along z (AP); 0 when valid_skull is false.
        measured_skull_tz: f64 = 0.0 => output().discrete().unit("m").display("mm"),
        /// True when the last measurement registered the body; false before the first measurement.
        valid_body: bool = false => output(),
        /// True when the last measurement registered vertebra C5; false before the first measurement.
        valid_c5: bool = false => output(),
        /// True when the last measurement registered vertebra C2; false before the first measurement.
        valid_c2: bool = false => output(),
        /// True when the last measurement registered the skull; false before the first measurement.
        valid_skull: bool = false => output(),
        /// Cumulative imaging dose: two images per measurement.
        dose: f64 = 0.0 => output().discrete().unit("Gy").display("mGy"),
        /// Cumulative time spent in 3D-2D registration.
        registration_time: f64 = 0.0 => output().discrete().unit("s"),
        /// Number of measurements taken so far; it increases when the measured outputs are new.
        measurement_count: i32 = 0 => output(),

        /// Seed of the registration-noise generator (ChaCha8); equal seeds give identical runs.
        seed: i32 = 2 => parameter(),
        /// Standard deviation of the registration noise per rotation axis (Table 3-1: 0.3 deg).
        sigma_rotation: f64 = xray::DEFAULT_SIGMA_ROTATION => parameter().unit("rad").display("deg").min(0.0),
        /// Standard deviation of the registration noise per translation axis (Table 3-1: 0.4 mm).
        sigma_translation: f64 = xray::DEFAULT_SIGMA_TRANSLATION => parameter().unit("m").display("mm").min(0.0),
        /// Largest misalignment |p - p_ref| of an ROI from which the registration converges (15 mm [35]).
        capture_range: f64 = xray::DEFAULT_CAPTURE_RANGE => parameter().unit("m").display("mm").min(0.0),
        /// Dose of one X-ray image (< 0.3 mGy [34]).
        dose_per_image: f64 = xray::DEFAULT_DOSE_PER_IMAGE => parameter().unit("Gy").display("mGy").min(0.0),
        /// Duration of one registration ("up to several minutes" [35]; 60 s assumed).
        registration_duration: f64 = xray::DEFAULT_REGISTRATION_DURATION => parameter().unit("s").min(0.0),
        /// Whether the body is registered (ROI mask).
        enabled_body: bool = true => parameter(),
        /// Whether vertebra C5 is registered (ROI mask).
        enabled_c5: bool = true => parameter(),
        /// Whether vertebra C2 is registered (ROI mask).
        enabled_c2: bool = true => parameter(),
        /// Whether the skull is registered (ROI mask).
        enabled_skull: bool = true => parameter(),
        /// Probability that the body is missing or badly visible on an image.
        dropout_body: f64 = 0.0 => parameter().min(0.0).max(1.0),
        /// Probability that vertebra C5 is missing or badly visible on an image.
        dropout_c5: f64 = 0.0 => parameter().min(0.0).max(1.0),
        /// Probability that vertebra C2 is missing or badly visible on an image.
        dropout_c2: f64 = 0.0 => parameter().min(0.0).max(1.0),
        /// Probability that the skull is missing or badly visible on an image.
        dropout_skull: f64 = 0.0 => parameter().min(0.0).max(1.0),
        /// Reference position of the body along x (LR), from which its misalignment is measured.
        reference_body_tx: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Reference position of the body along y (CC), from which its misalignment is measured.
        reference_body_ty: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Reference position of the body along z (AP), from which its misalignment is measured.
        reference_body_tz: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Reference position of vertebra C5 along x (LR), from which its misalignment is measured.
        reference_c5_tx: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Reference position of vertebra C5 along y (CC), from which its misalignment is measured.
        reference_c5_ty: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Reference position of vertebra C5 along z (AP), from which its misalignment is measured.
        reference_c5_tz: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Reference position of vertebra C2 along x (LR), from which its misalignment is measured.
        reference_c2_tx: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Reference position of vertebra C2 along y (CC), from which its misalignment is measured.
        reference_c2_ty: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Reference position of vertebra C2 along z (AP), from which its misalignment is measured.
        reference_c2_tz: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Reference position of the skull along x (LR), from which its misalignment is measured.
        reference_skull_tx: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Reference position of the skull along y (CC), from which its misalignment is measured.
        reference_skull_ty: f64 = 0.0 => parameter().unit("m").display("mm"),
        /// Reference position of the skull along z (AP), from which its misalignment is measured.
        reference_skull_tz: f64 = 0.0 => parameter().unit("m").display("mm"),
    }
}

/// The X-ray model behind `XRay.fmu`; the physics object is built at the end of
/// initialization.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct XRayFmu {
    xray: Option<XRay>,
}

impl XRayVars {
    fn true_poses(&self) -> [Pose; 4] {
        [
            Pose::new(
                self.true_body_rx,
                self.true_body_ry,
                self.true_body_rz,
                self.true_body_tx,
                self.true_body_ty,
                self.true_body_tz,
            ),
            Pose::new(
                self.true_c5_rx,
                self.true_c5_ry,
                self.true_c5_rz,
                self.true_c5_tx,
                self.true_c5_ty,
                self.true_c5_tz,
            ),
            Pose::new(
                self.true_c2_rx,
                self.true_c2_ry,
                self.true_c2_rz,
                self.true_c2_tx,
                self.true_c2_ty,
                self.true_c2_tz,
            ),
            Pose::new(
                self.true_skull_rx,
                self.true_skull_ry,
                self.true_skull_rz,
                self.true_skull_tx,
                self.true_skull_ty,
                self.true_skull_tz,
            ),
        ]
    }

    /// The measured-pose outputs and validity flag of each ROI, in the order of [`Roi::ALL`].
    fn measured_mut(&mut self) -> [([&mut f64; 6], &mut bool); 4] {
        [
            (
                [
                    &mut self.measured_body_rx,
                    &mut self.measured_body_ry,
                    &mut self.measured_body_rz,
                    &mut self.measured_body_tx,
                    &mut self.measured_body_ty,
                    &mut self.measured_body_tz,
                ],
                &mut self.valid_body,
            ),
            (
                [
                    &mut self.measured_c5_rx,
                    &mut self.measured_c5_ry,
                    &mut self.measured_c5_rz,
                    &mut self.measured_c5_tx,
                    &mut self.measured_c5_ty,
                    &mut self.measured_c5_tz,
                ],
                &mut self.valid_c5,
            ),
            (
                [
                    &mut self.measured_c2_rx,
                    &mut self.measured_c2_ry,
                    &mut self.measured_c2_rz,
                    &mut self.measured_c2_tx,
                    &mut self.measured_c2_ty,
                    &mut self.measured_c2_tz,
                ],
                &mut self.valid_c2,
            ),
            (
                [
                    &mut self.measured_skull_rx,
                    &mut self.measured_skull_ry,
                    &mut self.measured_skull_rz,
                    &mut self.measured_skull_tx,
                    &mut self.measured_skull_ty,
                    &mut self.measured_skull_tz,
                ],
                &mut self.valid_skull,
            ),
        ]
    }

    fn roi_settings(&self) -> [RoiSettings; 4] {
        let roi = |enabled, dropout, x, y, z| RoiSettings {
            enabled,
            dropout,
            reference: [x, y, z].into(),
        };
        [
            roi(
                self.enabled_body,
                self.dropout_body,
                self.reference_body_tx,
                self.reference_body_ty,
                self.reference_body_tz,
            ),
            roi(
                self.enabled_c5,
                self.dropout_c5,
                self.reference_c5_tx,
                self.reference_c5_ty,
                self.reference_c5_tz,
            ),
            roi(
                self.enabled_c2,
                self.dropout_c2,
                self.reference_c2_tx,
                self.reference_c2_ty,
                self.reference_c2_tz,
            ),
            roi(
                self.enabled_skull,
                self.dropout_skull,
                self.reference_skull_tx,
                self.reference_skull_ty,
                self.reference_skull_tz,
            ),
        ]
    }

    /// The physics settings these parameters describe, or an error naming the variable.
    fn settings(&self) -> Result<XRaySettings, ModelError> {
        let (sr, st) = (self.sigma_rotation, self.sigma_translation);
        let settings = XRaySettings {
            sigma: Pose::new(sr, sr, sr, st, st, st),
            capture_range: self.capture_range,
            rois: self.roi_settings(),
            dose_per_image: self.dose_per_image,
            registration_duration: self.registration_duration,
        };
        settings.validate().map_err(|e| {
            let variable = match &e {
                XRayError::Sigma { axis, .. } if axis.starts_with('r') => {
                    "sigma_rotation".to_string()
                }
                XRayError::Sigma { .. } => "sigma_translation".to_string(),
                XRayError::CaptureRange(_) => "capture_range".to_string(),
                XRayError::Dropout { roi, .. } => format!("dropout_{roi}"),
                XRayError::Reference { roi } => format!("reference_{roi}_tx..tz"),
                XRayError::Dose(_) => "dose_per_image".to_string(),
                XRayError::Duration(_) => "registration_duration".to_string(),
                XRayError::TruePose { .. } => "true pose".to_string(),
            };
            ModelError::Error(format!("parameter {variable}: {e}"))
        })?;
        Ok(settings)
    }

    /// Writes a measurement's outputs; a failed registration gives pose 0 and valid false.
    fn set_outputs(&mut self, xray: &XRay, m: Option<&xray::Measurement>) {
        for (k, (pose, valid)) in self.measured_mut().into_iter().enumerate() {
            let reg = m.map_or(Registration::Disabled, |m| m.rois[k]);
            let p = reg.pose().unwrap_or_else(Pose::zeros);
            for (o, v) in pose.into_iter().zip(p.iter()) {
                *o = *v;
            }
            *valid = reg.is_valid();
        }
        self.dose = xray.dose();
        self.registration_time = xray.registration_time();
        self.measurement_count = i32::try_from(xray.measurements()).unwrap_or(i32::MAX);
    }
}

impl fmu_runtime::Model for XRayFmu {
    type Vars = XRayVars;
    const INFO: ModelInfo = ModelInfo {
        model_name: "XRay",
        model_identifier: "XRay",
        description:
            "Stereoscopic X-ray imaging with 3D-2D registration of body, C5, C2 and skull: \
                      noisy ROI poses (Eq. 7-12, Table 3-1), capture range, dropout, imaging dose. \
                      One step = one measurement.",
        default_step: 1.0,
        default_stop: 3.0,
    };

    fn new(_vars: &XRayVars, _resources: Option<&std::path::Path>) -> Result<Self, ModelError> {
        Ok(XRayFmu { xray: None })
    }

    fn exit_initialization(&mut self, vars: &mut XRayVars) -> Result<(), ModelError> {
        let xray = XRay::new(vars.settings()?, u64::from(vars.seed as u32))
            .map_err(|e| ModelError::Error(e.to_string()))?;
        vars.set_outputs(&xray, None); // no measurement yet
        self.xray = Some(xray);
        Ok(())
    }

    /// A decoded FMU state: after initialization there is an imaging system whose settings
    /// pass the checks of [`XRay::new`] and are the ones the parameters describe, and whose
    /// measurement count is one the dose bookkeeping can hold (two images per measurement
    /// in a `u32`, one more measurement to come).
    fn validate(&self, vars: &XRayVars, initialized: bool) -> Result<(), String> {
        let Some(xray) = &self.xray else {
            return if initialized {
                Err("xray: an initialized state without the imaging system".into())
            } else {
                Ok(())
            };
        };
        xray.settings()
            .validate()
            .map_err(|e| format!("xray: {e}"))?;
        let described = vars.settings().map_err(|e| format!("xray: {e}"))?;
        if &described != xray.settings() {
            return Err(format!(
                "xray: settings {:?} are not those of the parameters {described:?}",
                xray.settings()
            ));
        }
        if xray.measurements() >= u32::MAX / xray::IMAGES_PER_MEASUREMENT - 1 {
            return Err(format!(
                "xray: {} measurements is more than the dose bookkeeping counts",
                xray.measurements()
            ));
        }
        Ok(())
    }

    fn do_step(&mut self, _t: f64, _h: f64, vars: &mut XRayVars) -> Result<(), ModelError> {
        if !vars.measure {
            return Ok(()); // no images: outputs, dose and time held
        }
        let xray = self
            .xray
            .as_mut()
            .ok_or_else(|| ModelError::Error("xray: do_step before initialization".into()))?;
        let m = xray.measure(&vars.true_poses()).map_err(|e| match e {
            XRayError::TruePose { roi, axis, value } => ModelError::Discard(format!(
                "input true_{roi}_{axis} = {value}: a pose must be finite"
            )),
            other => ModelError::Error(other.to_string()),
        })?;
        vars.set_outputs(xray, Some(&m));
        Ok(())
    }
}

fmu_runtime::export_fmu!(XRayFmu);

#[cfg(test)]
mod tests {
    use super::*;
    use fmu_runtime::modeldesc::Causality;
    use fmu_runtime::{Kind, Model, Variables};
    use xray::Roi;

    fn initialized(vars: &mut XRayVars) -> Result<XRayFmu, ModelError> {
        fmu_runtime::testing::initialized(vars, None)
    }

    fn measured(v: &mut XRayVars) -> [(Pose, bool); 4] {
        v.measured_mut()
            .map(|(p, valid)| (Pose::from_iterator(p.into_iter().map(|x| *x)), *valid))
    }

    /// Some true poses inside the capture range.
    fn with_truth(mut v: XRayVars) -> XRayVars {
        v.true_body_tx = 0.003;
        v.true_c5_rz = 1.0_f64.to_radians();
        v.true_c2_ty = -0.004;
        v.true_skull_rx = 2.0_f64.to_radians();
        v.true_skull_tz = 0.006;
        v
    }

    #[test]
    fn declaration_passes_the_runtime_checks_and_describes() {
        assert_eq!(fmu_runtime::check::<XRayVars>(), Vec::<String>::new());
        let xml = fmu_runtime::model_description_xml::<XRayFmu>();
        assert!(xml.contains("modelIdentifier=\"XRay\""), "{xml}");
        assert!(xml.contains("DisplayUnit name=\"deg\""), "{xml}");
    }

    #[test]
    fn declared_interface_is_the_readme_contract() {
        let d = XRayVars::decls();
        let find = |n: &str| {
            d.iter()
                .find(|v| v.name == n)
                .unwrap_or_else(|| panic!("{n} missing"))
        };
        for roi in Roi::ALL {
            for axis in xray::AXES {
                let (u, du) = if axis.starts_with('r') {
                    ("rad", "deg")
                } else {
                    ("m", "mm")
                };
                for (prefix, causality) in
                    [("true", Causality::Input), ("measured", Causality::Output)]
                {
                    let v = find(&format!("{prefix}_{}_{axis}", roi.name()));
                    assert_eq!(
                        (v.kind, v.spec.causality),
                        (Kind::Real, causality),
                        "{}",
                        v.name
                    );
                    assert_eq!(
                        (v.spec.unit, v.spec.display_unit),
                        (Some(u), Some(du)),
                        "{}",
                        v.name
                    );
                }
            }
            assert_eq!(find(&format!("valid_{}", roi.name())).kind, Kind::Boolean);
            assert_eq!(find(&format!("dropout_{}", roi.name())).spec.max, Some(1.0));
        }
        assert_eq!(find("dose").spec.display_unit, Some("mGy"));
        assert_eq!(find("measure").spec.causality, Causality::Input);
        for (i, v) in d.iter().enumerate() {
            assert!(!v.description.is_empty(), "{} has no description", v.name);
            assert_eq!(v.value_reference as usize, i);
        }
    }

    #[test]
    fn initialization_has_no_measurement() {
        let mut v = with_truth(XRayVars::default());
        initialized(&mut v).unwrap();
        assert!(measured(&mut v)
            .iter()
            .all(|(p, valid)| !valid && *p == Pose::zeros()));
        assert_eq!(
            (v.dose, v.registration_time, v.measurement_count),
            (0.0, 0.0, 0)
        );
    }

    #[test]
    fn step_measures_truth_plus_noise_and_accumulates_dose() {
        let mut v = with_truth(XRayVars::default());
        let mut m = initialized(&mut v).unwrap();
        let truth = v.true_poses();
        // Independent reference: the physics crate with the same seed and settings.
        let mut reference = XRay::new(XRaySettings::default(), 2).unwrap();
        for k in 1..=3 {
            m.do_step(f64::from(k - 1), 1.0, &mut v).unwrap();
            let expect = reference.measure(&truth).unwrap();
            for (j, (p, valid)) in measured(&mut v).into_iter().enumerate() {
                assert!(valid);
                assert_eq!(Some(p), expect.rois[j].pose());
                // Within 6 sigma of the truth (0.3 deg, 0.4 mm, Table 3-1).
                let e = p - truth[j];
                assert!(
                    e.fixed_rows::<3>(0).amax() < (6.0 * 0.3_f64).to_radians()
                        && e.fixed_rows::<3>(3).amax() < 6.0 * 0.4e-3
                );
            }
            // 2 images x 0.3 mGy per measurement (Section 2-4-2), 60 s each.
            assert!((v.dose - f64::from(k) * 0.6e-3).abs() < 1e-18);
            assert_eq!(v.registration_time, f64::from(k) * 60.0);
            assert_eq!(v.measurement_count, k);
        }
    }

    #[test]
    fn measure_false_takes_no_images_and_holds_outputs() {
        let mut v = with_truth(XRayVars::default());
        let mut m = initialized(&mut v).unwrap();
        m.do_step(0.0, 1.0, &mut v).unwrap();
        let before = v.clone();
        v.measure = false;
        v.true_skull_tx = 0.001; // a changed input must not show while not imaging
        m.do_step(1.0, 1.0, &mut v).unwrap();
        let mut held = v.clone();
        held.measure = before.measure;
        held.true_skull_tx = before.true_skull_tx;
        assert_eq!(held, before);
        // The next measurement is the second draw of the stream: a skipped step draws nothing.
        v.measure = true;
        m.do_step(2.0, 1.0, &mut v).unwrap();
        let mut reference = XRay::new(XRaySettings::default(), 2).unwrap();
        reference.measure(&before.true_poses()).unwrap();
        let second = reference.measure(&v.true_poses()).unwrap();
        assert_eq!(
            measured(&mut v)[3].0,
            second.roi(Roi::Skull).pose().unwrap()
        );
        assert_eq!(v.measurement_count, 2);
    }

    #[test]
    fn outside_capture_range_and_masked_rois_are_invalid_with_zero_pose() {
        let mut v = with_truth(XRayVars::default());
        v.true_c5_ty = 0.016; // 16 mm > 15 mm capture range [35]
        v.enabled_c2 = false;
        let mut m = initialized(&mut v).unwrap();
        m.do_step(0.0, 1.0, &mut v).unwrap();
        let out = measured(&mut v);
        assert!(out[0].1 && out[3].1);
        for j in [1, 2] {
            assert!(!out[j].1);
            assert_eq!(out[j].0, Pose::zeros());
        }
        // The reference shifts the criterion: with reference_c5_ty = 10 mm, C5 is 6 mm off.
        let mut v2 = v.clone();
        v2.reference_c5_ty = 0.010;
        let mut m2 = initialized(&mut v2).unwrap();
        m2.do_step(0.0, 1.0, &mut v2).unwrap();
        assert!(v2.valid_c5);
    }

    #[test]
    fn bad_parameters_are_refused_naming_the_variable() {
        fmu_runtime::testing::bad_parameters_are_refused(
            XRayVars::default,
            &[
                ("sigma_rotation", |v| v.sigma_rotation = -0.1),
                ("sigma_translation", |v| v.sigma_translation = -1e-4),
                ("capture_range", |v| v.capture_range = 0.0),
                ("dropout_c2", |v| v.dropout_c2 = 1.2),
                ("dropout_skull", |v| v.dropout_skull = -0.1),
                ("dose_per_image", |v| v.dose_per_image = -1.0),
            ],
            initialized,
        );
    }

    #[test]
    fn model_state_round_trip_resumes_the_stream() {
        let mut v = with_truth(XRayVars {
            dropout_c5: 0.5,
            ..Default::default()
        });
        let mut m = initialized(&mut v).unwrap();
        m.do_step(0.0, 1.0, &mut v).unwrap();
        fmu_runtime::testing::round_trip_resumes(&mut m, &mut v, 1..20, |_, _| {});
    }

    // ------------------------------------------ damaged FMU states and random call sequences

    use fmu_runtime::fmi2::fmi2Component;
    use fmu_runtime::testing::{check_damaged_states, check_fuzz_calls, check_fuzz_states};
    use fmu_runtime::testing::{forged_state_is_refused, replace_last, Master, Run};
    use rand_chacha::rand_core::{RngCore, SeedableRng};

    fn ready(m: &Master<XRayFmu>, name: &str) -> fmi2Component {
        m.ready(name, None, &[("seed", 5.0), ("dropout_c2", 0.3)])
    }

    /// True poses that move inside the capture range, one measurement skipped.
    fn inputs(m: &Master<XRayFmu>, c: fmi2Component, k: usize) {
        let s = (k as f64 + 1.0).sin();
        for (n, v) in [
            ("true_body_tx", 0.003 * s),
            ("true_c5_rz", 1.0_f64.to_radians() * s),
            ("true_c2_ty", -0.004),
            ("true_skull_rx", 2.0_f64.to_radians() * s),
            ("true_skull_tz", 0.006 * s),
            ("measure", if k % 4 == 3 { 0.0 } else { 1.0 }),
        ] {
            m.set(c, n, v);
        }
    }

    fn run() -> Run<'static, XRayFmu> {
        Run::new(&ready, &inputs, 1.0, 3)
    }

    #[test]
    fn a_forged_capture_range_is_refused_and_the_instance_steps_on() {
        // The imaging system's own capture range (the last 15 mm in the bytes: the parameter
        // capture_range comes before the model) made negative, as XRay::new would refuse it.
        let r = xray::DEFAULT_CAPTURE_RANGE;
        let msg = forged_state_is_refused(
            &run(),
            &|p| replace_last(p, r, -r),
            "xray: capture range is -0.015 m",
        );
        eprintln!("{msg}");
        // A valid range that is not the parameter's: the state contradicts its variables.
        forged_state_is_refused(
            &run(),
            &|p| replace_last(p, r, 2.0 * r),
            "are not those of the parameters",
        );
    }

    #[test]
    fn a_damaged_serialized_state_is_refused_and_the_instance_stays_usable() {
        check_damaged_states(&run());
    }

    #[test]
    fn fuzzed_serialized_states_never_reach_a_panic() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x17_11_04);
        let r = check_fuzz_states("xray", &run(), 3000, &mut || rng.next_u64());
        // Kinds 3-8 (2/3 of the mutations) are refused past the envelope often enough that
        // the FMU's checks are exercised (a count of this seed, with margin).
        assert!(r.refused_inside > 100, "{r:?}");
    }

    #[test]
    fn random_call_sequences_never_return_fatal() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x17_11_05);
        let r = check_fuzz_calls("xray", &run(), 200, 50, &mut || rng.next_u64());
        // The sequences reach the parts they are for (counts of this seed, with margin).
        assert!(r.steps > 500 && r.error > 1000 && r.mutated > 300, "{r:?}");
    }
}
