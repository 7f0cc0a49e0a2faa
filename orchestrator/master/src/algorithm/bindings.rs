//! What the master sets from the scenario at each initialisation: [`visit_bindings`] walks
//! the scenario's columns and the master's own values once, and [`bindings`],
//! [`plain_bindings`], [`member_bindings`] and the initialisation itself ([`Resolved`])
//! read the same walk, so a value has one place that says where it goes.

use super::*;

/// A value the master sets at initialisation from the scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Binding {
    pub component: String,
    pub variable: String,
    pub value: Value,
    /// A required binding whose variable the FMU lacks is a load error; an optional one is
    /// skipped (and listed as skipped in run.json).
    pub required: bool,
}

pub(super) fn bind(
    component: impl Into<String>,
    variable: impl Into<String>,
    value: Value,
    required: bool,
) -> Binding {
    Binding {
        component: component.into(),
        variable: variable.into(),
        value,
        required,
    }
}

/// Receives each binding in turn: component, variable (formatted only if the receiver
/// needs the name), value, required.
pub(super) type Emit<'e> = dyn FnMut(&str, std::fmt::Arguments<'_>, Value, bool) + 'e;

/// What the scenario sets in each FMU for trial seed `seed`, fraction `fraction`, with body
/// offset `offset`.
pub fn bindings(s: &Scenario, seed: u64, fraction: u32, offset: &[f64; 6]) -> Vec<Binding> {
    let mut b = Vec::new();
    visit_bindings(s, seed, fraction, offset, &mut |c, v, value, required| {
        b.push(bind(c, v.to_string(), value, required))
    });
    b
}

/// [`bindings`], one at a time into `emit` (no names built unless `emit` builds them).
pub(super) fn visit_bindings(
    s: &Scenario,
    seed: u64,
    fraction: u32,
    offset: &[f64; 6],
    emit: &mut Emit,
) {
    use Value::*;
    // Optional: the couch contract (fmus/couch/README.md) makes every parameter optional; a
    // vendor's deterministic couch has no seed.
    emit(
        COUCH,
        format_args!("seed"),
        Integer(component_seed(seed, COUCH_SALT)),
        false,
    );
    if !s.couch_error {
        emit(COUCH, format_args!("sigma_rotation"), Real(0.0), false);
        emit(COUCH, format_args!("sigma_translation"), Real(0.0), false);
    }
    // The X-ray's seed and ROI mask are optional too (fmus/xray/README.md): a vendor's FMU
    // may have neither (it then registers every ROI it has; the controller uses only the
    // scenario's). Its noise parameters are required when the scenario turns the noise off:
    // a noise-free run cannot be had from an FMU without them.
    emit(
        XRAY,
        format_args!("seed"),
        Integer(component_seed(seed, XRAY_SALT)),
        false,
    );
    for roi in Roi::ALL {
        emit(
            XRAY,
            format_args!("enabled_{}", roi.as_str()),
            Boolean(s.rois.contains(&roi)),
            false,
        );
    }
    if !s.measurement_noise {
        emit(XRAY, format_args!("sigma_rotation"), Real(0.0), true);
        emit(XRAY, format_args!("sigma_translation"), Real(0.0), true);
    }
    for (axis, v) in AXES.iter().zip(offset) {
        emit(ANATOMY, format_args!("body_offset_{axis}"), Real(*v), true);
    }
    emit(
        ANATOMY,
        format_args!("head_mass"),
        Real(s.patient.head_mass_at(fraction)),
        false,
    );
    let mask: i32 = s
        .rois
        .iter()
        .map(|r| match r {
            Roi::Body => 1,
            Roi::C5 => 2,
            Roi::C2 => 4,
            Roi::Skull => 8,
        })
        .sum();
    emit(ANATOMY, format_args!("rois"), Integer(mask), false);
    // The plain parameters (the contact law and placement the same for the plant and the
    // nominal model).
    for (component, variable, value) in plain_bindings(s) {
        emit(component, format_args!("{variable}"), value, false);
    }
    // The patient's own surface, in the plant only (the nominal model keeps the generated
    // head, as it keeps the nominal neck): its axes here, its path by name
    // ([`string_bindings`]).
    if let Some(surface) = &s.surface {
        emit(
            ANATOMY,
            format_args!("{SURFACE_AXES}"),
            Integer(surface.axes_code()),
            true,
        );
    }
    emit(
        CONTROLLER,
        format_args!("seed"),
        Integer(component_seed(seed, CONTROLLER_SALT)),
        false,
    );
    // One ROI is not observable (Sec. 7-2-2); the thesis still runs it (Fig. 7-7).
    emit(
        CONTROLLER,
        format_args!("require_observability"),
        Boolean(s.rois.len() > 1),
        false,
    );
    for roi in Roi::ALL {
        emit(
            CONTROLLER,
            format_args!("use_{}", roi.as_str()),
            Boolean(s.rois.contains(&roi)),
            false,
        );
    }
}

/// The plain parameters of scenario `s`: (component, variable, value) for each target of
/// each column of the table that has a value ([`crate::scenario::Column::value`]), in the
/// table's order. Optional bindings, part of [`bindings`].
pub fn plain_bindings(
    s: &Scenario,
) -> impl Iterator<Item = (&'static str, &'static str, Value)> + '_ {
    COLUMNS.iter().flat_map(move |column| {
        let value = column.value;
        column.targets.iter().filter_map(move |target| {
            let (component, variable) = target
                .split_once('.')
                .expect("a target is component.variable");
            value.map(|get| (component, variable, get(s)))
        })
    })
}

/// The Anatomy FMU's String parameter: the patient's own surface file.
pub const SURFACE: &str = "surface";
/// The Anatomy FMU's parameter: the axes of the surface file (0 model, 1 RAS).
pub const SURFACE_AXES: &str = "surface_axes";

/// The String parameters the scenario sets (component, variable, value), by name at each
/// initialisation: the surface file's absolute path, when the scenario has one. Required.
pub fn string_bindings(s: &Scenario) -> Vec<(&'static str, &'static str, String)> {
    s.surface
        .iter()
        .map(|f| (ANATOMY, SURFACE, f.path.to_string_lossy().into_owned()))
        .collect()
}

/// What the scenario sets in each loop member (membrane) `members[i]` for trial seed `seed`:
/// the force measurement noise (`force_noise_sd`, N, [`force_noise_sd`]) and its seed
/// (`seed`, [`component_seed`] with salt [`MEMBRANE_SALT`] + i), optional (a membrane FMU
/// without them is listed as skipped in run.json); the relief valve (Sec. 5-4-4):
/// `relief_valve` (required when false: a run without the valve cannot be had from an FMU
/// that cannot leave it out) and, with the valve, `relief_force` = F_max (optional) on the
/// first [`SIDE_MEMBRANES`] members, the side actuators whose clamping force F_max bounds.
pub fn member_bindings(s: &Scenario, seed: u64, members: &[String]) -> Vec<Binding> {
    let mut b = Vec::new();
    visit_member_bindings(s, seed, members, &mut |c, v, value, required| {
        b.push(bind(c, v.to_string(), value, required))
    });
    b
}

/// [`member_bindings`], one at a time into `emit`.
pub(super) fn visit_member_bindings(s: &Scenario, seed: u64, members: &[String], emit: &mut Emit) {
    for (i, m) in members.iter().enumerate() {
        emit(
            m,
            format_args!("force_noise_sd"),
            Value::Real(force_noise_sd(s)),
            false,
        );
        emit(
            m,
            format_args!("seed"),
            Value::Integer(component_seed(seed, MEMBRANE_SALT + i as u64)),
            false,
        );
        emit(
            m,
            format_args!("relief_valve"),
            Value::Boolean(s.relief_valve),
            !s.relief_valve,
        );
        // F_max bounds the six side actuators' clamping force (S_N = [I_6 0], the
        // controller's safety layer); the back pair carries the head's weight (21.4 N each,
        // above Fig. 7-8 case 3's F_max = 20 N) and keeps the FMU's default valve.
        if s.relief_valve && i < SIDE_MEMBRANES {
            emit(m, format_args!("relief_force"), Value::Real(s.f_max), false);
        }
    }
}

/// The bindings of the last initialisation resolved to value references, so that the next
/// one looks up no name: each binding is recognised by its component and variable name
/// (formatted into one reused buffer and compared) and resolved only when it differs.
#[derive(Debug, Default)]
pub(super) struct Resolved {
    /// The model the targets belong to (its address).
    model: usize,
    /// Per binding, in the order of the last pass: component, variable, and where its value
    /// goes (component index and value reference; None: not set, as `Plan::check_bindings`
    /// reports).
    names: Vec<(String, String, Option<Target>)>,
    next: usize,
    buf: String,
}

/// Where a binding's value goes: component index and value reference.
pub(super) type Target = (usize, u32);

impl Resolved {
    pub(super) fn begin(&mut self, model: &SystemModel) {
        let id = model as *const SystemModel as usize;
        if self.model != id {
            self.model = id;
            self.names.clear();
        }
        self.next = 0;
    }

    /// Where binding number `self.next` goes.
    pub(super) fn target(
        &mut self,
        model: &SystemModel,
        component: &str,
        variable: std::fmt::Arguments<'_>,
        value: &Value,
    ) -> Result<Option<Target>, StepError> {
        use std::fmt::Write as _;
        self.buf.clear();
        let _ = self.buf.write_fmt(variable);
        let i = self.next;
        self.next += 1;
        if let Some((c, v, t)) = self.names.get(i) {
            if c == component && *v == self.buf {
                return Ok(*t);
            }
        }
        let target = match model.index(component) {
            Ok(ci) => model
                .init_target(ci, &self.buf, value)
                .map_err(|source| StepError {
                    component: component.to_string(),
                    source,
                })?
                .map(|vr| (ci, vr)),
            Err(_) => None,
        };
        self.names.truncate(i);
        self.names
            .push((component.to_string(), self.buf.clone(), target));
        Ok(target)
    }
}
