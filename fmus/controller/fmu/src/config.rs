//! The checked parameters of `Controller.fmu`: [`Config::from_vars`] reads the FMU's
//! variables at fmi2ExitInitializationMode, refuses a bad one by name, and makes the
//! library's settings and the nominal model's membranes from them; [`Config::validate`]
//! checks a configuration decoded from a serialized state the same way.

use super::*;

/// Everything the controller is built from: the checked parameters, and where the tables are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Config {
    pub(crate) resources: Option<PathBuf>,
    /// Indices into [`ROIS`] of the ROIs used, in output order.
    pub(crate) rois: Vec<usize>,
    pub(crate) membrane_model: i32,
    pub(crate) neck_length_scale: f64,
    pub(crate) head_mass: f64,
    /// What the library's [`Settings`] are made from ([`Tuning::settings`]).
    pub(crate) tuning: Tuning,
    pub(crate) exact_output_jacobian: bool,
    pub(crate) parameter_estimation: bool,
    /// Prior and random-walk standard deviations of (neck length scale, head mass).
    pub(crate) theta_prior: (f64, f64),
    pub(crate) theta_walk: (f64, f64),
    /// With `use_planned_reference`: the planned poses of all four ROIs (body, c5, c2,
    /// skull), which replace the nominal model's reference poses as `r` (Eq. 7-22).
    #[serde(default)]
    pub(crate) planned: Option<[[f64; 6]; 4]>,
    /// The nominal model's contact law.
    pub(crate) contact: ContactSettings,
    /// The nominal model's head placement (Eq. 6-20) and back of the head.
    pub(crate) placement: patient::CcPlacement,
    pub(crate) back: patient::BackShape,
    /// `measurement_latency` (>= 1).
    #[serde(default = "one")]
    pub(crate) latency: u32,
}

pub(crate) fn one() -> u32 {
    face::MEASUREMENT_LATENCY
}

impl Config {
    pub(crate) fn from_vars(
        v: &ControllerVars,
        resources: Option<&Path>,
    ) -> Result<Self, ModelError> {
        let rois = check_tuning(v)?;
        let (contact, cc, back) = patient_choices(v)?;
        check_theta(v)?;
        let planned = planned(v, &rois)?;
        if !(0..=1).contains(&v.membrane_model) {
            return Err(param_error(
                "membrane_model",
                v.membrane_model,
                "must be 0 (geometric) or 1 (physical, no-slip)",
            ));
        }
        let tuning = tuning(v, &rois);
        Ok(Config {
            resources: resources.map(Path::to_path_buf),
            rois,
            membrane_model: v.membrane_model,
            neck_length_scale: v.neck_length_scale,
            head_mass: v.head_mass,
            tuning,
            exact_output_jacobian: v.exact_output_jacobian,
            parameter_estimation: v.parameter_estimation,
            theta_prior: (v.theta_prior_neck_length_scale, v.theta_prior_head_mass),
            theta_walk: (v.theta_walk_neck_length_scale, v.theta_walk_head_mass),
            planned,
            contact: ContactSettings {
                kind: contact,
                friction: v.friction_coefficient,
                stiffness_scale: v.tangential_stiffness_scale,
            },
            placement: cc,
            back,
            latency: u32::try_from(v.measurement_latency)
                .ok()
                .filter(|&l| l >= 1)
                .ok_or_else(|| {
                    ModelError::Error(format!(
                        "measurement_latency = {} must be at least 1",
                        v.measurement_latency
                    ))
                })?,
        })
    }

    /// The checks of [`Config::from_vars`] on a configuration that was not made by it (a
    /// deserialized one): ROI indices in range, increasing and not empty, one weight per
    /// ROI, every tuning value in its domain, the planned poses of the ROIs in use finite.
    pub(crate) fn validate(&self) -> Result<(), ModelError> {
        let r = &self.rois;
        if r.is_empty() || r.iter().any(|&i| i >= ROIS.len()) || r.windows(2).any(|w| w[0] >= w[1])
        {
            return Err(ModelError::Error(format!(
                "ROIs in use {r:?} must be distinct increasing indices into the {} ROIs, at least one",
                ROIS.len()
            )));
        }
        let t = &self.tuning;
        if t.roi_weights.len() != r.len() {
            return Err(ModelError::Error(format!(
                "{} ROI weights for {} ROIs in use",
                t.roi_weights.len(),
                r.len()
            )));
        }
        for (&i, &w) in r.iter().zip(&t.roi_weights) {
            positive(&format!("weight_{}", ROI_NAMES[i]), w)?;
        }
        positive("f_min", t.f_min)?;
        positive("f_max", t.f_max)?;
        non_negative("lambda", t.lambda)?;
        non_negative("sigma", t.sigma)?;
        positive("weight_sigma_rotation", t.weight_sigma.rotation)?;
        positive("weight_sigma_translation", t.weight_sigma.translation)?;
        let q = &t.q;
        for (name, v) in [
            ("q_couch_rotation", q.couch.rotation),
            ("q_couch_translation", q.couch.translation),
            ("q_body_rotation", q.body.rotation),
            ("q_body_translation", q.body.translation),
            ("q_device_translation", q.device_translation),
            ("q_device_rotation", q.device_rotation),
        ] {
            sigma_positive(name, "Q (Eq. 7-33)", v)?;
        }
        sigma_positive("r_rotation", "R_X-ray (Eq. 7-34)", t.r.rotation)?;
        sigma_positive("r_translation", "R_X-ray (Eq. 7-34)", t.r.translation)?;
        sigma_positive("prior_body_rotation", "P_0", t.prior.rotation)?;
        sigma_positive("prior_body_translation", "P_0", t.prior.translation)?;
        positive("max_couch_step_rotation", t.couch_step.rotation)?;
        positive("max_couch_step_translation", t.couch_step.translation)?;
        positive("max_piston_step", t.piston_step)?;
        positive("aligned_rotation", t.aligned.rotation)?;
        positive("aligned_translation", t.aligned.translation)?;
        if !(self.neck_length_scale > 0.5 && self.neck_length_scale < 1.5) {
            return Err(param_error(
                "neck_length_scale",
                self.neck_length_scale,
                "must lie in (0.5, 1.5)",
            ));
        }
        positive("head_mass", self.head_mass)?;
        self.contact
            .validate()
            .map_err(|e| ModelError::Error(format!("contact: {e}")))?;
        let (pn, pm) = self.theta_prior;
        let (wn, wm) = self.theta_walk;
        sigma_positive("theta_prior_neck_length_scale", "P_theta", pn)?;
        sigma_positive("theta_prior_head_mass", "P_theta", pm)?;
        sigma_positive("theta_walk_neck_length_scale", "Q_theta (Eq. 7-36)", wn)?;
        sigma_positive("theta_walk_head_mass", "Q_theta (Eq. 7-36)", wm)?;
        if let Some(p) = &self.planned {
            for &i in r {
                if !p[i].iter().all(|v| v.is_finite()) {
                    return Err(ModelError::Error(format!(
                        "planned pose of {} is not finite",
                        ROI_NAMES[i]
                    )));
                }
            }
        }
        if !(0..=1).contains(&self.membrane_model) {
            return Err(param_error(
                "membrane_model",
                self.membrane_model,
                "must be 0 (geometric) or 1 (physical, no-slip)",
            ));
        }
        Ok(())
    }

    /// The library's settings: `Q` (Eq. 7-33), `R` (Eq. 7-34) and the prior from the sigmas
    /// ([`Tuning::settings`]).
    pub(crate) fn settings(&self) -> Settings {
        self.tuning.settings()
    }

    /// The membrane model of the nominal patient: the geometric model, or the physical no-slip
    /// model from the packaged tables.
    pub(crate) fn membranes(&self) -> Result<MembraneModel, ModelError> {
        if self.membrane_model == 0 {
            return Ok(MembraneModel::Geometric);
        }
        let advice = "repackage the FMU with fmu-pack (it writes the tables into resources/), \
                      or set membrane_model = 0 (geometric), which needs no tables";
        let dir = self.resources.as_deref().ok_or_else(|| {
            ModelError::Error(format!(
                "parameter membrane_model = 1 needs resources/{NO_SLIP_TABLES}, but the importer \
                 gave no usable fmuResourceLocation; {advice}"
            ))
        })?;
        // The binary form if the FMU has it (packed by this version), else the text.
        let binary = dir.join(NO_SLIP_TABLES_BINARY);
        let (path, tables) = match std::fs::read(&binary) {
            Ok(bytes) => (binary, table_file::read_tables_binary(&bytes)),
            Err(_) => {
                let path = dir.join(NO_SLIP_TABLES);
                let tables = table_file::load(&path);
                (path, tables)
            }
        };
        let tables = tables.map_err(|e| {
            ModelError::Error(format!(
                "parameter membrane_model = 1 needs {}: {e}; {advice}",
                path.display()
            ))
        })?;
        if tables.contact.contact != Contact::NoSlip {
            return Err(ModelError::Error(format!(
                "{} holds {:?} tables, membrane_model = 1 needs no-slip ones; {advice}",
                path.display(),
                tables.contact.contact
            )));
        }
        Ok(MembraneModel::Physical(Arc::new(tables)))
    }
}

/// `weight_<roi>` of the four ROIs (body, c5, c2, skull), with their names.
fn roi_weights(v: &ControllerVars) -> [(&'static str, f64); 4] {
    [
        ("weight_body", v.weight_body),
        ("weight_c5", v.weight_c5),
        ("weight_c2", v.weight_c2),
        ("weight_skull", v.weight_skull),
    ]
}

/// The checks of the tuning parameters (Table 7-1, Eq. 7-33/7-34), in declaration order;
/// the indices of the ROIs in use.
fn check_tuning(v: &ControllerVars) -> Result<Vec<usize>, ModelError> {
    positive("f_min", v.f_min)?;
    // F_max bounds the clamping force S_N F (side actuators only, controller::control).
    positive("f_max", v.f_max)?;
    non_negative("lambda", v.lambda)?;
    non_negative("sigma", v.sigma)?;
    positive("weight_sigma_rotation", v.weight_sigma_rotation)?;
    positive("weight_sigma_translation", v.weight_sigma_translation)?;
    let uses = [v.use_body, v.use_c5, v.use_c2, v.use_skull];
    let weights = roi_weights(v);
    let rois: Vec<usize> = (0..4).filter(|&i| uses[i]).collect();
    if rois.is_empty() {
        return Err(ModelError::Error(
            "parameters use_body, use_c5, use_c2, use_skull are all false: the controller \
             needs at least one ROI (two, e.g. body and skull, for observability, Eq. 7-10)"
                .into(),
        ));
    }
    for &i in &rois {
        positive(weights[i].0, weights[i].1)?;
    }
    let q = [
        ("q_couch_rotation", v.q_couch_rotation),
        ("q_couch_translation", v.q_couch_translation),
        ("q_body_rotation", v.q_body_rotation),
        ("q_body_translation", v.q_body_translation),
        ("q_device_translation", v.q_device_translation),
        ("q_device_rotation", v.q_device_rotation),
    ];
    for (name, s) in q {
        sigma_positive(name, "Q (Eq. 7-33)", s)?;
    }
    sigma_positive("r_rotation", "R_X-ray (Eq. 7-34)", v.r_rotation)?;
    sigma_positive("r_translation", "R_X-ray (Eq. 7-34)", v.r_translation)?;
    sigma_positive("prior_body_rotation", "P_0", v.prior_body_rotation)?;
    sigma_positive("prior_body_translation", "P_0", v.prior_body_translation)?;
    positive("max_couch_step_rotation", v.max_couch_step_rotation)?;
    positive("max_couch_step_translation", v.max_couch_step_translation)?;
    positive("max_piston_step", v.max_piston_step)?;
    positive("aligned_rotation", v.aligned_rotation)?;
    positive("aligned_translation", v.aligned_translation)?;
    Ok(rois)
}

/// The nominal model's parameters: neck length, head mass, contact law, head placement and
/// back of the head.
fn patient_choices(
    v: &ControllerVars,
) -> Result<
    (
        patient::ContactKind,
        patient::CcPlacement,
        patient::BackShape,
    ),
    ModelError,
> {
    if !(v.neck_length_scale > 0.5 && v.neck_length_scale < 1.5) {
        return Err(param_error(
            "neck_length_scale",
            v.neck_length_scale,
            "must lie in (0.5, 1.5)",
        ));
    }
    positive("head_mass", v.head_mass)?;
    let contact = patient::ContactKind::from_code(v.contact)
        .ok_or_else(|| param_error("contact", v.contact, "is no contact law (0 point, 1 stuck)"))?;
    if !(v.friction_coefficient.is_finite() && v.friction_coefficient >= 0.0) {
        return Err(param_error(
            "friction_coefficient",
            v.friction_coefficient,
            "must be finite and >= 0",
        ));
    }
    positive("tangential_stiffness_scale", v.tangential_stiffness_scale)?;
    let cc = match v.placement {
        0 => patient::CcPlacement::Weighted,
        1 => patient::CcPlacement::Free,
        other => {
            return Err(param_error(
                "placement",
                other,
                "is no head placement (0 CC weighted, 1 CC free)",
            ))
        }
    };
    let back = match v.back {
        0 => patient::BackShape::Generated,
        1 => patient::BackShape::Thesis,
        other => {
            return Err(param_error(
                "back",
                other,
                "is no back of the head (0 generated, 1 the thesis')",
            ))
        }
    };
    Ok((contact, cc, back))
}

/// The prior and random-walk standard deviations of the parameter EKF (Section 7-4).
fn check_theta(v: &ControllerVars) -> Result<(), ModelError> {
    sigma_positive(
        "theta_prior_neck_length_scale",
        "P_theta",
        v.theta_prior_neck_length_scale,
    )?;
    sigma_positive("theta_prior_head_mass", "P_theta", v.theta_prior_head_mass)?;
    sigma_positive(
        "theta_walk_neck_length_scale",
        "Q_theta (Eq. 7-36)",
        v.theta_walk_neck_length_scale,
    )?;
    sigma_positive(
        "theta_walk_head_mass",
        "Q_theta (Eq. 7-36)",
        v.theta_walk_head_mass,
    )?;
    Ok(())
}

/// With `use_planned_reference`, the planned poses of all four ROIs, each finite for the
/// ROIs in use.
fn planned(v: &ControllerVars, rois: &[usize]) -> Result<Option<[[f64; 6]; 4]>, ModelError> {
    let planned = if v.use_planned_reference {
        let all = v.planned();
        for &i in rois {
            for (a, axis) in AXES.iter().enumerate() {
                if !all[i][a].is_finite() {
                    return Err(param_error(
                        &format!("planned_{}_{axis}", ROI_NAMES[i]),
                        all[i][a],
                        "must be finite: use_planned_reference is true and the ROI is in use",
                    ));
                }
            }
        }
        Some(all)
    } else {
        None
    };
    Ok(planned)
}

/// What the library's settings are made from: the checked tuning parameters.
fn tuning(v: &ControllerVars, rois: &[usize]) -> Tuning {
    let weights = roi_weights(v);
    let pair = |rotation, translation| RotationTranslation {
        rotation,
        translation,
    };
    Tuning {
        options: controller::Options {
            force_correction: v.force_correction,
            observer: v.observer,
        },
        f_min: v.f_min,
        f_max: v.f_max,
        lambda: v.lambda,
        sigma: v.sigma,
        weight_sigma: pair(v.weight_sigma_rotation, v.weight_sigma_translation),
        roi_weights: rois.iter().map(|&i| weights[i].1).collect(),
        q: ProcessNoise {
            couch: pair(v.q_couch_rotation, v.q_couch_translation),
            body: pair(v.q_body_rotation, v.q_body_translation),
            device_translation: v.q_device_translation,
            device_rotation: v.q_device_rotation,
        },
        r: pair(v.r_rotation, v.r_translation),
        prior: pair(v.prior_body_rotation, v.prior_body_translation),
        couch_step: pair(v.max_couch_step_rotation, v.max_couch_step_translation),
        piston_step: v.max_piston_step,
        aligned: pair(v.aligned_rotation, v.aligned_translation),
        hold_when_aligned: v.hold_when_aligned,
        require_observability: v.require_observability,
    }
}

pub(crate) fn param_error(name: &str, value: impl std::fmt::Display, why: &str) -> ModelError {
    ModelError::Error(format!("parameter {name} = {value}: {why}"))
}

pub(crate) fn positive(name: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(param_error(name, v, "must be finite and > 0"))
    }
}

pub(crate) fn non_negative(name: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(param_error(name, v, "must be finite and >= 0"))
    }
}

/// A standard deviation of a covariance: > 0 makes the matrix positive definite.
pub(crate) fn sigma_positive(name: &str, matrix: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(param_error(
            name,
            v,
            &format!("a standard deviation of {matrix} must be finite and > 0 (the covariance must be positive definite)"),
        ))
    }
}
