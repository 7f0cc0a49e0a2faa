//! The one table of scenario columns, [`COLUMNS`]: each column's name, default, kind (how a
//! cell is checked and converted to SI) and what the master sets from it. The parser reads
//! rows against it, and `scenarios/README.md` and `scenarios/columns.json` are generated
//! from it ([`columns_markdown`], [`columns_json`]).

use std::fmt::Write as _;

use super::Scenario;
use crate::execution::Value;

/// One column of a scenario table: how a cell is read, checked and converted to SI, and
/// what the master sets from it.
#[derive(Debug, Clone, Copy)]
pub struct Column {
    pub name: &'static str,
    /// Unit of the values as written in the CSV ("" for none).
    pub unit: &'static str,
    /// The value used when the column is absent or the cell empty; `None`: required.
    pub default: Option<&'static str>,
    /// The accepted values, in words.
    pub range: &'static str,
    pub meaning: &'static str,
    /// How a cell is read and checked.
    pub kind: Kind,
    /// The value [`Column::targets`] are set to, from the parsed scenario: a plain FMU
    /// parameter, set (optionally) at every initialisation. `None`: not bound as it is.
    pub value: Option<fn(&Scenario) -> Value>,
    /// The FMU variables (`component.variable`) set to [`Column::value`].
    pub targets: &'static [&'static str],
    /// What else the column sets, through code of its own (`algorithm::bindings`), in words.
    pub sets: &'static str,
}

/// How the cells of a column are read and checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// Read by code of its own (`range` says what it accepts).
    Custom,
    /// An integer `1 ..= max`.
    Count { max: u32 },
    /// `true` or `false`.
    Boolean,
    /// A finite number within `bound`; its SI value is the cell times `si`.
    Number { bound: Bound, si: f64 },
    /// One of these words; its FMU code (an fmi2Integer) is its index.
    Choice(&'static [&'static str]),
}

/// The lower bound of a [`Kind::Number`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bound {
    /// `> 0`.
    Positive,
    /// `>= 0`.
    NonNegative,
}

/// SI per degree (the factor of `f64::to_radians`).
pub const DEG: f64 = std::f64::consts::PI / 180.0;
/// SI per millimetre.
pub const MM: f64 = 1e-3;

impl Kind {
    /// The SI value of a valid cell as its targets take it: a number times its factor, a
    /// boolean, a choice's index; `None` for the other kinds or an invalid cell.
    pub fn si_value(&self, cell: &str) -> Option<Value> {
        match *self {
            Kind::Number { bound, si } => {
                let x = cell.parse::<f64>().ok()?;
                let ok = x.is_finite() && (x > 0.0 || (bound == Bound::NonNegative && x == 0.0));
                ok.then_some(Value::Real(x * si))
            }
            Kind::Boolean => match cell {
                "true" => Some(Value::Boolean(true)),
                "false" => Some(Value::Boolean(false)),
                _ => None,
            },
            Kind::Choice(words) => words
                .iter()
                .position(|w| *w == cell)
                .map(|i| Value::Integer(i as i32)),
            Kind::Custom | Kind::Count { .. } => None,
        }
    }
}

/// Every column a scenario table may have. The order is the documentation order.
/// The most trials a scenario (or `--trials`) may ask for. Every trial's record is kept in
/// memory until the scenario's files are written, so the limit bounds a run's memory;
/// larger studies are sharded (`--shard K/N`, `cradle merge`).
pub const MAX_TRIALS: u32 = 1_000_000;
/// The most correction iterations per fraction (Algorithm 1 runs 5).
pub const MAX_ITERATIONS: u32 = 1_000;
/// The most fractions per trial (Fig. 7-9 runs 10; a course has about 35).
pub const MAX_FRACTIONS: u32 = 1_000;

pub const COLUMNS: &[Column] = &[
    Column {
        name: "name",
        unit: "",
        default: None,
        range: "non-empty, unique in the file; letters, digits, `_`, `-`, `.`",
        meaning: "Scenario identifier; names the result files.",
        kind: Kind::Custom,
        value: None,
        targets: &[],
        sets: "",
    },
    Column {
        name: "description",
        unit: "",
        default: Some(""),
        range: "any text",
        meaning: "Free text: which figure or table of the thesis the row reproduces, and any choice made.",
        kind: Kind::Custom,
        value: None,
        targets: &[],
        sets: "",
    },
    Column {
        name: "seed",
        unit: "",
        default: None,
        range: "integer 0 ..= 2^64-1",
        meaning: "Scenario seed; trial i uses `trial_seed(seed, i)` (SplitMix64, see Seeds above).",
        kind: Kind::Custom,
        value: None,
        targets: &[],
        sets: "the trial seeds, and through them every component's `seed` (couch, xray, controller, membranes) and the body offsets",
    },
    Column {
        name: "trials",
        unit: "",
        default: Some("100"),
        range: "integer 1 ..= 1000000",
        meaning: "Number of simulations, each with a new random body offset (Algorithm 1: 100).",
        kind: Kind::Count { max: MAX_TRIALS },
        value: None,
        targets: &[],
        sets: "",
    },
    Column {
        name: "iterations",
        unit: "",
        default: Some("5"),
        range: "integer 1 ..= 1000",
        meaning: "Correction iterations per fraction (Algorithm 1: k = 0..4, i.e. 5); the most run with `stop_rule = aligned`.",
        kind: Kind::Count { max: MAX_ITERATIONS },
        value: None,
        targets: &[],
        sets: "",
    },
    Column {
        name: "rois",
        unit: "",
        default: Some("body+skull"),
        range: "`+`-separated, no repeats, from body, c5, c2, skull",
        meaning: "Regions of interest the X-ray system measures and the controller aligns (Sec. 7-5-2: body and skull).",
        kind: Kind::Custom,
        value: None,
        targets: &[],
        sets: "xray.enabled_<roi>; anatomy.rois (mask: body 1, c5 2, c2 4, skull 8); controller.use_<roi>, controller.require_observability (more than one ROI)",
    },
    Column {
        name: "offset_sd_rx_deg",
        unit: "deg",
        default: Some("0"),
        range: ">= 0",
        meaning: "Standard deviation of the random body offset, rotation about x (LR) (Eq. 7-39: 0).",
        kind: Kind::Number { bound: Bound::NonNegative, si: DEG },
        value: None,
        targets: &[],
        sets: "anatomy.body_offset_rx, drawn per fraction (required)",
    },
    Column {
        name: "offset_sd_ry_deg",
        unit: "deg",
        default: Some("0"),
        range: ">= 0",
        meaning: "Standard deviation of the body offset, rotation about y (CC) (Eq. 7-39: 0).",
        kind: Kind::Number { bound: Bound::NonNegative, si: DEG },
        value: None,
        targets: &[],
        sets: "anatomy.body_offset_ry, drawn per fraction (required)",
    },
    Column {
        name: "offset_sd_rz_deg",
        unit: "deg",
        default: Some("1"),
        range: ">= 0",
        meaning: "Standard deviation of the body offset, rotation about z (AP) (Eq. 7-39: 1 deg^2 variance).",
        kind: Kind::Number { bound: Bound::NonNegative, si: DEG },
        value: None,
        targets: &[],
        sets: "anatomy.body_offset_rz, drawn per fraction (required)",
    },
    Column {
        name: "offset_sd_tx_mm",
        unit: "mm",
        default: Some("2.23606797749979"),
        range: ">= 0",
        meaning: "Standard deviation of the body offset, translation along x (LR) (Eq. 7-39: 5 mm^2 variance, SD sqrt(5) mm).",
        kind: Kind::Number { bound: Bound::NonNegative, si: MM },
        value: None,
        targets: &[],
        sets: "anatomy.body_offset_tx, drawn per fraction (required)",
    },
    Column {
        name: "offset_sd_ty_mm",
        unit: "mm",
        default: Some("2.23606797749979"),
        range: ">= 0",
        meaning: "Standard deviation of the body offset, translation along y (CC) (Eq. 7-39: SD sqrt(5) mm).",
        kind: Kind::Number { bound: Bound::NonNegative, si: MM },
        value: None,
        targets: &[],
        sets: "anatomy.body_offset_ty, drawn per fraction (required)",
    },
    Column {
        name: "offset_sd_tz_mm",
        unit: "mm",
        default: Some("0"),
        range: ">= 0",
        meaning: "Standard deviation of the body offset, translation along z (AP) (Eq. 7-39: 0).",
        kind: Kind::Number { bound: Bound::NonNegative, si: MM },
        value: None,
        targets: &[],
        sets: "anatomy.body_offset_tz, drawn per fraction (required)",
    },
    Column {
        name: "force_correction",
        unit: "",
        default: Some("true"),
        range: "true or false",
        meaning: "Constrained controller with clamping-force correction, Eq. (7-28); false: bounded Eq. (7-26) (Sec. 7-5-1 step 7).",
        kind: Kind::Boolean,
        value: Some(|s| Value::Boolean(s.force_correction)),
        targets: &["controller.force_correction"],
        sets: "",
    },
    Column {
        name: "observer",
        unit: "",
        default: Some("true"),
        range: "true or false",
        meaning: "Extended Kalman filter state estimate (Sec. 7-3-3); false: M_k, N_k from the initial state, kept constant.",
        kind: Kind::Boolean,
        value: Some(|s| Value::Boolean(s.observer)),
        targets: &["controller.observer"],
        sets: "",
    },
    Column {
        name: "parameter_estimation",
        unit: "",
        default: Some("false"),
        range: "true or false",
        meaning: "Estimate neck length and head mass between fractions (Sec. 7-4, Eqs. 7-36, 7-37).",
        kind: Kind::Boolean,
        value: Some(|s| Value::Boolean(s.parameter_estimation)),
        targets: &["controller.parameter_estimation"],
        sets: "",
    },
    Column {
        name: "measurement_noise",
        unit: "",
        default: Some("true"),
        range: "true or false",
        meaning: "X-ray registration and force measurement noise; false for the noise-free Fig. 7-9 run.",
        kind: Kind::Boolean,
        value: Some(|s| Value::Boolean(s.measurement_noise)),
        targets: &["controller.measurement_noise"],
        sets: "false: xray.sigma_rotation, xray.sigma_translation = 0 (required), every membrane's force_noise_sd = 0",
    },
    Column {
        name: "force_noise_sd_N",
        unit: "N",
        default: Some("1"),
        range: ">= 0",
        meaning: "Standard deviation of the force measurement noise (Sec. 7-5-1 step 4: v_F ~ N(0, I)).",
        kind: Kind::Number { bound: Bound::NonNegative, si: 1.0 },
        value: None,
        targets: &[],
        sets: "every membrane's force_noise_sd (0 without measurement_noise)",
    },
    Column {
        name: "f_min_N",
        unit: "N",
        default: Some("15"),
        range: "> 0",
        meaning: "Minimum clamping force F_min, a soft constraint (Sec. 7-3-2, Table 7-1: 15 N).",
        kind: Kind::Number { bound: Bound::Positive, si: 1.0 },
        value: Some(|s| Value::Real(s.f_min)),
        targets: &["controller.f_min"],
        sets: "",
    },
    Column {
        name: "f_max_N",
        unit: "N",
        default: Some("40"),
        range: "> 0 (may be below f_min_N: the Fig. 7-8 conflict case)",
        meaning: "Maximum clamping force F_max, a hard constraint (Table 7-1). The thesis gives no value; 40 N is this project's choice, above the 25 N of Fig. 7-8 case 2.",
        kind: Kind::Number { bound: Bound::Positive, si: 1.0 },
        value: Some(|s| Value::Real(s.f_max)),
        targets: &["controller.f_max"],
        sets: "with relief_valve: the side membranes' (first six loop members') relief_force",
    },
    Column {
        name: "couch",
        unit: "",
        default: Some("default"),
        range: "`default` or a path to a .fmu (relative to the CSV file's folder)",
        meaning: "Couch FMU: `default` keeps the couch component's source in the .ssd; a path replaces it (a vendor's couch).",
        kind: Kind::Custom,
        value: None,
        targets: &[],
        sets: "the couch component's FMU",
    },
    Column {
        name: "couch_error",
        unit: "",
        default: Some("true"),
        range: "true or false",
        meaning: "Couch execution error v ~ N(0, Q_couch) (Eqs. 7-31, 7-33; Table 3-1: 0.05 deg, 0.1 mm); false sets the couch's `sigma_rotation` and `sigma_translation` to 0 (a couch FMU without them is left as it is).",
        kind: Kind::Boolean,
        value: None,
        targets: &[],
        sets: "false: couch.sigma_rotation, couch.sigma_translation = 0",
    },
    Column {
        name: "relief_valve",
        unit: "",
        default: Some("true"),
        range: "true or false",
        meaning: "Each membrane's relief valve (Sec. 5-4-4), opening pressure from F_max and the force the membrane must still reach at 15 mm (`membrane::design::relief_design`, docs/actuator.md): the six side membranes' set for this row's `f_max_N` (their `relief_force`), the back pair's for the Membrane FMU's default 40 N (they carry the head's weight, which F_max does not bound); false: no valve, the system the thesis simulates (a membrane FMU without `relief_valve` cannot run false).",
        kind: Kind::Boolean,
        value: None,
        targets: &[],
        sets: "every membrane's relief_valve (required when false)",
    },
    Column {
        name: "stop_rule",
        unit: "",
        default: Some("fixed"),
        range: "fixed or aligned",
        meaning: "`fixed`: always run `iterations` corrections (Sec. 7-5-1 step 3); `aligned`: stop once every measured ROI is within the alignment tolerances.",
        kind: Kind::Choice(&["fixed", "aligned"]),
        value: None,
        targets: &[],
        sets: "",
    },
    Column {
        name: "hold_when_aligned",
        unit: "",
        default: Some("false"),
        range: "true or false",
        meaning: "The Controller FMU's `hold_when_aligned`: true holds the command (status aligned) while every registered ROI is within the alignment tolerances, the stop heuristic Sec. 7-5-1 step 3 says is used in practice; false (default): a new correction at every iteration, as Algorithm 1 simulates (it leaves errors below 1.1 deg / 1.9 mm uncorrected otherwise, e.g. most of the CC translation of Eq. 7-39).",
        kind: Kind::Boolean,
        value: Some(|s| Value::Boolean(s.hold_when_aligned)),
        targets: &["controller.hold_when_aligned"],
        sets: "",
    },
    Column {
        name: "align_tol_rot_deg",
        unit: "deg",
        default: Some("1.1"),
        range: "> 0",
        meaning: "Rotational alignment requirement (Table 3-1 via Sec. 7-5-2: 1.1 deg); the `aligned` stop rule and the success rate use it.",
        kind: Kind::Number { bound: Bound::Positive, si: DEG },
        value: Some(|s| Value::Real(s.rotation_tolerance)),
        targets: &["controller.aligned_rotation"],
        sets: "",
    },
    Column {
        name: "align_tol_trans_mm",
        unit: "mm",
        default: Some("1.9"),
        range: "> 0",
        meaning: "Translational alignment requirement (Table 3-1 via Sec. 7-5-2: 1.9 mm).",
        kind: Kind::Number { bound: Bound::Positive, si: MM },
        value: Some(|s| Value::Real(s.translation_tolerance)),
        targets: &["controller.aligned_translation"],
        sets: "",
    },
    Column {
        name: "fractions",
        unit: "",
        default: Some("1"),
        range: "integer 1 ..= 1000",
        meaning: "Treatment fractions per trial, each starting with a new body offset (Fig. 7-9: 10).",
        kind: Kind::Count { max: MAX_FRACTIONS },
        value: None,
        targets: &[],
        sets: "",
    },
    Column {
        name: "neck_length_scale",
        unit: "",
        default: Some("1"),
        range: "> 0",
        meaning: "The patient's true neck length over the model's 0.194 m (Eq. 7-40: 1.1, i.e. +10 %).",
        kind: Kind::Number { bound: Bound::Positive, si: 1.0 },
        value: Some(|s| Value::Real(s.patient.neck_length_scale)),
        targets: &["anatomy.neck_length_scale"],
        sets: "",
    },
    Column {
        name: "head_mass_kg",
        unit: "kg",
        default: Some("4.36"),
        range: "> 0",
        meaning: "The patient's head mass at the first fraction (Sec. 6-3-3, Eq. 7-40: 4.36 kg).",
        kind: Kind::Number { bound: Bound::Positive, si: 1.0 },
        value: None,
        targets: &[],
        sets: "anatomy.head_mass of each fraction (with head_mass_factor_per_10_fractions)",
    },
    Column {
        name: "head_mass_factor_per_10_fractions",
        unit: "",
        default: Some("1"),
        range: "> 0",
        meaning: "Head mass ratio over ten fractions; fraction l has mass head_mass_kg * factor^(l/10) (Eq. 7-40: 0.95).",
        kind: Kind::Number { bound: Bound::Positive, si: 1.0 },
        value: None,
        targets: &[],
        sets: "anatomy.head_mass of each fraction (see head_mass_kg)",
    },
    Column {
        name: "contact",
        unit: "",
        default: Some("stuck"),
        range: "point or stuck",
        meaning: "Contact law of the membranes on the head (docs/contact.md), for the plant (Anatomy.fmu) and the controller's nominal model: `point` the thesis' frictionless point contact (Eq. 6-32); `stuck` the stuck patch (normal force along the actuation axis, tangential stiffness k_t from the membrane's state, bounded by Coulomb friction).",
        kind: Kind::Choice(&["point", "stuck"]),
        value: Some(|s| Value::Integer(s.contact.law.code())),
        targets: &["anatomy.contact", "controller.contact"],
        sets: "",
    },
    Column {
        name: "placement",
        unit: "",
        default: Some("cc_free"),
        range: "cc_weighted or cc_free",
        meaning: "Head placement of Eq. (6-20) in the plant and the nominal model (docs/cc_offset.md): `cc_weighted` weights the CC location like the other translations (the head nods to bring its CoG back along CC), `cc_free` leaves it out (the chain has no CC joint: the head goes where the body takes it).",
        kind: Kind::Choice(&["cc_weighted", "cc_free"]),
        value: Some(|s| Value::Integer(i32::from(s.anatomy.cc_free))),
        targets: &["anatomy.placement", "controller.placement"],
        sets: "",
    },
    Column {
        name: "back",
        unit: "",
        default: Some("thesis"),
        range: "generated or thesis",
        meaning: "Back of the head in the plant and the nominal model: `generated` the generated head at Table 5-2's heights; `thesis` Fig. 5-3's back (A4, A5 at 41.3 / 59.5 mm from the CoG on an occiput inclined 12.5 / 18.8 deg).",
        kind: Kind::Choice(&["generated", "thesis"]),
        value: Some(|s| Value::Integer(i32::from(s.anatomy.thesis_back))),
        targets: &["anatomy.back", "controller.back"],
        sets: "",
    },
    Column {
        name: "surface",
        unit: "",
        default: Some(""),
        range: "empty, or a path to a closed .stl, .ply or .obj mesh (relative to the CSV file's folder)",
        meaning: "The patient's own head-and-neck surface in the plant (Anatomy.fmu's `surface`; the controller's nominal model keeps the generated head): scaled to the generated head's breadth (Table 6-1), registered to its box and split at the condyle into the part the skull and the part C2 carries (docs/surface.md). Empty: the generated head. Read and checked (closed, some triangles, finite) when the table is read.",
        kind: Kind::Custom,
        value: None,
        targets: &[],
        sets: "anatomy.surface, the absolute path (String, required)",
    },
    Column {
        name: "surface_axes",
        unit: "",
        default: Some("model"),
        range: "model or ras",
        meaning: "Axes of the `surface` file: `model` the model frame (x LR, y CC, z AP, Fig. 6-2); `ras` x right, y anterior, z superior (FreeSurfer, MNE-Python).",
        kind: Kind::Choice(&["model", "ras"]),
        value: None,
        targets: &[],
        sets: "anatomy.surface_axes when surface is set (required)",
    },
    Column {
        name: "friction_coefficient",
        unit: "",
        default: Some("0.5"),
        range: ">= 0",
        meaning: "Coulomb friction coefficient mu of skin on the membrane for `contact = stuck` (in-vivo silicone on skin 0.61 +- 0.21, dry skin about 0.5).",
        kind: Kind::Number { bound: Bound::NonNegative, si: 1.0 },
        value: Some(|s| Value::Real(s.contact.friction)),
        targets: &["anatomy.friction_coefficient", "controller.friction_coefficient"],
        sets: "",
    },
    Column {
        name: "tangential_stiffness_scale",
        unit: "",
        default: Some("1"),
        range: "> 0",
        meaning: "Factor on the membranes' tangential stiffness k_t for `contact = stuck` (a sensitivity knob; 1 as the membranes report it).",
        kind: Kind::Number { bound: Bound::Positive, si: 1.0 },
        value: Some(|s| Value::Real(s.contact.stiffness_scale)),
        targets: &["anatomy.tangential_stiffness_scale", "controller.tangential_stiffness_scale"],
        sets: "",
    },
    Column {
        name: "fixation_moment",
        unit: "",
        default: Some("none"),
        range: "none, extension, lateral_bending, axial_rotation",
        meaning: "A moment applied to the head after alignment to test fixation (Sec. 7-5-3, Table 7-4), one type at a time.",
        kind: Kind::Choice(&["none", "extension", "lateral_bending", "axial_rotation"]),
        value: None,
        targets: &[],
        sets: "anatomy.moment_x, moment_y, moment_z (inputs) after the last correction of each fraction",
    },
    Column {
        name: "fixation_moment_Nm",
        unit: "N m",
        default: Some("0"),
        range: ">= 0; > 0 exactly when fixation_moment is not none",
        meaning: "Magnitude of that moment (Table 7-4: 1.30, 0.64, 0.43 N m).",
        kind: Kind::Number { bound: Bound::NonNegative, si: 1.0 },
        value: None,
        targets: &[],
        sets: "see fixation_moment",
    },
];

/// The column called `name`.
pub fn column(name: &str) -> Option<&'static Column> {
    COLUMNS.iter().find(|c| c.name == name)
}

/// The column table of `scenarios/README.md`, generated from [`COLUMNS`].
pub fn columns_markdown() -> String {
    let mut s = String::from(
        "| column | unit | default | range | meaning | sets |\n|---|---|---|---|---|---|\n",
    );
    for c in COLUMNS {
        let default = match c.default {
            None => "required".to_string(),
            Some("") => "(empty)".to_string(),
            Some(d) => format!("`{d}`"),
        };
        let unit = if c.unit.is_empty() { "-" } else { c.unit };
        let mut sets: Vec<String> = c.targets.iter().map(|t| format!("`{t}`")).collect();
        if !c.sets.is_empty() {
            sets.push(c.sets.to_string());
        }
        let sets = if sets.is_empty() {
            "-".to_string()
        } else {
            sets.join("; ")
        };
        let _ = writeln!(
            s,
            "| `{}` | {} | {} | {} | {} | {} |",
            c.name, unit, default, c.range, c.meaning, sets
        );
    }
    s
}

/// [`COLUMNS`] as JSON (`scenarios/columns.json`, for masters that do not link this crate):
/// per column its name, unit, default (null: required), range, meaning, kind (`custom`,
/// `count` with `max`, `boolean`, `number` with `bound` `>0` or `>=0` and `si`, the factor
/// from the CSV unit to SI, `choice` with `choices`, a choice's code being its index), the
/// FMI type and `targets` (`component.variable`) of a plain parameter, and `sets`.
pub fn columns_json() -> String {
    use serde_json::{json, Map, Value as Json};
    let columns: Vec<Json> = COLUMNS
        .iter()
        .map(|c| {
            let mut o = Map::new();
            o.insert("name".into(), json!(c.name));
            o.insert("unit".into(), json!(c.unit));
            o.insert("default".into(), json!(c.default));
            o.insert("range".into(), json!(c.range));
            o.insert("meaning".into(), json!(c.meaning));
            let (kind, fmi_type) = match c.kind {
                Kind::Custom => ("custom", None),
                Kind::Count { max } => {
                    o.insert("max".into(), json!(max));
                    ("count", None)
                }
                Kind::Boolean => ("boolean", Some("Boolean")),
                Kind::Number { bound, si } => {
                    let bound = match bound {
                        Bound::Positive => ">0",
                        Bound::NonNegative => ">=0",
                    };
                    o.insert("bound".into(), json!(bound));
                    o.insert("si".into(), json!(si));
                    ("number", Some("Real"))
                }
                Kind::Choice(words) => {
                    o.insert("choices".into(), json!(words));
                    ("choice", Some("Integer"))
                }
            };
            o.insert("kind".into(), json!(kind));
            if c.value.is_some() {
                o.insert("type".into(), json!(fmi_type));
            }
            o.insert("targets".into(), json!(c.targets));
            o.insert("sets".into(), json!(c.sets));
            Json::Object(o)
        })
        .collect();
    let mut s =
        serde_json::to_string_pretty(&json!({ "columns": columns })).expect("the table serialises");
    s.push('\n');
    s
}
