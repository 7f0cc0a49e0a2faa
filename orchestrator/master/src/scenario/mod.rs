//! Scenario tables: what to simulate, one CSV row per scenario.
//!
//! A row says how many trials (random body offsets, Algorithm 1 of the thesis) and
//! correction iterations to run, which ROIs the X-ray system measures, how the body offset
//! is distributed (Eq. 7-39), which controller options are on (force correction, observer,
//! parameter estimation), the clamping force limits, which couch FMU to use, when to stop,
//! and the patient: neck length, head mass and its change over fractions (Eq. 7-40), and an
//! applied fixation moment (Table 7-4).
//!
//! Data flows one way: [`load`] ([`read`]) reads the file, checks the header against
//! [`COLUMNS`] ([`columns`], the one table of columns, from which `scenarios/README.md` is
//! generated), fills absent optional cells from their defaults, checks every value against
//! its column's [`Kind`] and converts to SI; `algorithm::bindings` sets the FMU parameters
//! a column names. The first problem stops reading and names the file, line and column.
//! Each [`Scenario`] keeps its raw row so result files can record exactly what was asked.
//!
//! Column names carry their unit (`f_min_N`, `offset_sd_rz_deg`, `offset_sd_tx_mm`); inside
//! the program everything is SI (rad, m, N, N m, kg).

use std::path::{Path, PathBuf};

use serde::Serialize;
use thiserror::Error;

pub mod columns;
pub mod read;

pub use columns::{
    column, columns_json, columns_markdown, Bound, Column, Kind, COLUMNS, DEG, MAX_FRACTIONS,
    MAX_ITERATIONS, MAX_TRIALS, MM,
};
pub use read::{load, parse};

use crate::execution::Value;

// ---------------------------------------------------------------------------------------
// The parsed scenario.
// ---------------------------------------------------------------------------------------

/// A region of interest measured by the X-ray system, in the thesis' cranial order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Roi {
    Body,
    C5,
    C2,
    Skull,
}

impl Roi {
    pub const ALL: [Roi; 4] = [Roi::Body, Roi::C5, Roi::C2, Roi::Skull];

    /// The spelling in scenario tables and FMU variable names (`body`, `c5`, `c2`, `skull`).
    pub fn as_str(self) -> &'static str {
        match self {
            Roi::Body => "body",
            Roi::C5 => "c5",
            Roi::C2 => "c2",
            Roi::Skull => "skull",
        }
    }
}

/// Which couch FMU to use.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub enum CouchVariant {
    /// The couch component's `source` in the `.ssd`.
    Default,
    /// This FMU instead: the cell resolved against the CSV file's folder, made absolute
    /// (hand it to `SystemStructure::replace_source`).
    Fmu(PathBuf),
}

/// When a trial stops correcting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopRule {
    /// Always run the given number of iterations (Sec. 7-5-1 step 3).
    Fixed,
    /// Stop once every measured ROI is within the alignment tolerances.
    Aligned,
}

/// The type of moment applied in the fixation test (Table 7-4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FixationMoment {
    Extension,
    LateralBending,
    AxialRotation,
}

impl FixationMoment {
    /// The spelling in scenario tables (`extension`, `lateral_bending`, `axial_rotation`).
    pub fn as_str(self) -> &'static str {
        match self {
            FixationMoment::Extension => "extension",
            FixationMoment::LateralBending => "lateral_bending",
            FixationMoment::AxialRotation => "axial_rotation",
        }
    }

    /// The axis of the anatomy frame (Fig. 6-2: x LR, y CC, z AP) the moment acts about:
    /// extension (and flexion) about x, the C1-skull joint; axial rotation about y, the
    /// C2-C1 joint; lateral bending about z, the C3-C2 joint (Table 6-4). The same mapping
    /// as the monolithic `patient` crate's fixation test (`fmus/patient/tests/acceptance.rs`).
    pub fn axis(self) -> usize {
        match self {
            FixationMoment::Extension => 0,
            FixationMoment::AxialRotation => 1,
            FixationMoment::LateralBending => 2,
        }
    }
}

/// A moment applied to the head after alignment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Fixation {
    pub moment: FixationMoment,
    /// Magnitude in N m.
    pub magnitude: f64,
}

impl Fixation {
    /// The senses the moment is applied in, one at a time. The frame is right-handed
    /// (`x = y x z`), so `+M_x` turns the crown (+y) towards the face (+z): flexion.
    /// Extension is therefore `-M_x` only (Table 5-3 gives flexion its own, smaller 0.52 N m;
    /// the same convention as `fmus/patient/tests/acceptance.rs`). Lateral bending and axial
    /// rotation have no preferred sense: both.
    pub fn senses(&self) -> &'static [f64] {
        match self.moment {
            FixationMoment::Extension => &[-1.0],
            FixationMoment::LateralBending | FixationMoment::AxialRotation => &[1.0, -1.0],
        }
    }

    /// The moment vector `[M_x, M_y, M_z]` (N m, anatomy frame) of sense `sense` (+1 or -1).
    pub fn vector(&self, sense: f64) -> [f64; 3] {
        let mut m = [0.0; 3];
        m[self.moment.axis()] = sense * self.magnitude;
        m
    }
}

/// The patient's true parameters (the controller's model keeps the nominal ones).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Patient {
    /// True neck length over the model's (Eq. 7-40: 1.1).
    pub neck_length_scale: f64,
    /// Head mass at the first fraction, kg.
    pub head_mass: f64,
    /// Head mass ratio over ten fractions (Eq. 7-40: 0.95).
    pub head_mass_factor_per_10_fractions: f64,
}

/// The neck length of the nominal model, m: the distance from C7 to the head's centre of
/// gravity, theta_0 of Eq. (7-40).
pub const NOMINAL_NECK_LENGTH: f64 = 0.194;

impl Patient {
    /// The patient's true neck length, m: `neck_length_scale` x 0.194 m (Eq. 7-40).
    pub fn neck_length(&self) -> f64 {
        self.neck_length_scale * NOMINAL_NECK_LENGTH
    }

    /// Head mass in fraction `fraction` (0-based): m_0 * factor^(l/10), the mass row of
    /// Eq. (7-40) (theta_{l+1} = 0.95^0.1 theta_l).
    pub fn head_mass_at(&self, fraction: u32) -> f64 {
        self.head_mass
            * self
                .head_mass_factor_per_10_fractions
                .powf(f64::from(fraction) / 10.0)
    }
}

/// The contact law of the membranes on the head (`contact`, `friction_coefficient`,
/// `tangential_stiffness_scale` columns).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Contact {
    /// `point` (Eq. 6-32) or `stuck`.
    pub law: ContactLaw,
    /// Coulomb friction coefficient mu (stuck).
    pub friction: f64,
    /// Factor on the membranes' tangential stiffness (stuck).
    pub stiffness_scale: f64,
}

/// The anatomy a scenario runs (`placement` and `back` columns; the Anatomy and Controller
/// FMUs' `placement` and `back`, 0 or 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Anatomy {
    /// The CC location left out of the head placement of Eq. (6-20).
    pub cc_free: bool,
    /// The thesis' back of the head (Fig. 5-3) instead of the generated one.
    pub thesis_back: bool,
}

/// The patient's own surface (`surface`, `surface_axes` columns; Anatomy.fmu's `surface`,
/// `surface_axes`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Surface {
    /// The mesh file, absolute.
    pub path: PathBuf,
    /// RAS axes (else the model frame).
    pub ras: bool,
    /// The file's SHA-256 (hex) as read when the table was read: recorded in the results'
    /// provenance, so a journal of a run on another file is refused on resume.
    pub sha256: String,
    /// What reading the mesh found ([`check_surfaces`]); `None` until it is read.
    pub registration: Option<SurfaceInfo>,
}

/// What reading and registering a surface file found, for the provenance and `cradle check`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SurfaceInfo {
    /// Model m per file unit.
    pub scale: f64,
    /// Triangles of the parts (head, neck).
    pub triangles: (usize, usize),
}

/// Reads and registers a surface file (`path`, RAS axes or not): the anatomy's reader, which
/// the master does not link; the error is one line naming the file.
pub type ReadSurface = fn(&Path, bool) -> Result<SurfaceInfo, String>;

impl Surface {
    /// The axes as Anatomy.fmu's `surface_axes` code (0 model, 1 RAS).
    pub fn axes_code(&self) -> i32 {
        i32::from(self.ras)
    }
}

/// Reads every scenario's surface with `read`, recording what it found; the first file that
/// cannot be read is an error naming the table's line and the `surface` column.
pub fn check_surfaces(scenarios: &mut [Scenario], read: ReadSurface) -> Result<(), ScenarioError> {
    for s in scenarios {
        let origin = s.origin.clone();
        if let Some(f) = &mut s.surface {
            let info = read(&f.path, f.ras).map_err(|message| ScenarioError::Value {
                file: origin.file.clone(),
                line: origin.line,
                column: "surface".to_string(),
                message,
            })?;
            f.registration = Some(info);
        }
    }
    Ok(())
}

/// The SHA-256 (hex) of the file `path`, after checking that its name is a mesh file's; the
/// error names it.
fn surface_sha256(path: &Path) -> Result<String, String> {
    use sha2::Digest as _;
    let shown = path.display();
    let name = path.to_string_lossy().to_ascii_lowercase();
    if ![".stl", ".ply", ".obj"].iter().any(|e| name.ends_with(e)) {
        return Err(format!(
            "{shown}: not a mesh file name (.stl, .ply or .obj)"
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| format!("{shown}: {e}"))?;
    Ok(sha2::Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

/// The contact laws a scenario can ask for (the Anatomy and Controller FMUs' `contact`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactLaw {
    Point,
    Stuck,
}

impl ContactLaw {
    /// The spelling in scenario tables.
    pub fn as_str(self) -> &'static str {
        match self {
            ContactLaw::Point => "point",
            ContactLaw::Stuck => "stuck",
        }
    }

    /// The FMU parameter `contact` (0 point, 1 stuck).
    pub fn code(self) -> i32 {
        match self {
            ContactLaw::Point => 0,
            ContactLaw::Stuck => 1,
        }
    }
}

/// Where a scenario came from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Origin {
    pub file: PathBuf,
    /// 1-based line of the row in the file.
    pub line: u64,
}

/// One row of a scenario table, in SI units.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    pub seed: u64,
    pub trials: u32,
    pub iterations: u32,
    /// Measured ROIs, in [`Roi::ALL`] order, at least one.
    pub rois: Vec<Roi>,
    /// Standard deviation of the body offset per pose axis `[rx, ry, rz, tx, ty, tz]`,
    /// rad and m: the square roots of the diagonal of P^b (Eq. 7-39).
    pub body_offset_sd: [f64; 6],
    pub force_correction: bool,
    pub observer: bool,
    pub parameter_estimation: bool,
    pub measurement_noise: bool,
    /// Force measurement noise SD, N.
    pub force_noise_sd: f64,
    /// Minimum clamping force F_min, N (`f_min_N`; the controller's `f_min`).
    pub f_min: f64,
    /// Maximum clamping force F_max, N (`f_max_N`; the controller's `f_max`).
    pub f_max: f64,
    pub couch: CouchVariant,
    /// The couch's execution error on (its `sigma_*` parameters left as they are).
    pub couch_error: bool,
    /// The membranes' relief valve fitted (Sec. 5-4-4), set for `f_max`.
    pub relief_valve: bool,
    pub stop_rule: StopRule,
    /// The controller holds its command while aligned (its `hold_when_aligned`).
    pub hold_when_aligned: bool,
    /// Rotational alignment requirement, rad.
    pub rotation_tolerance: f64,
    /// Translational alignment requirement, m.
    pub translation_tolerance: f64,
    pub fractions: u32,
    pub patient: Patient,
    pub fixation: Option<Fixation>,
    /// The contact law of the plant and the nominal model, and its parameters.
    pub contact: Contact,
    /// Head placement and back of the head of the plant and the nominal model.
    pub anatomy: Anatomy,
    /// The patient's own surface in the plant; `None`: the generated head.
    pub surface: Option<Surface>,
    pub origin: Origin,
    /// The row as written: (column, cell) for every column of the file, in file order.
    pub raw: Vec<(String, String)>,
}

impl Scenario {
    /// The seed of trial `trial` (0-based): [`trial_seed`] of this scenario's seed.
    pub fn trial_seed(&self, trial: u64) -> u64 {
        trial_seed(self.seed, trial)
    }

    /// The diagonal of the body-offset covariance P^b (Eq. 7-39), rad^2 and m^2.
    pub fn body_offset_variance(&self) -> [f64; 6] {
        self.body_offset_sd.map(|s| s * s)
    }
}

/// The golden-ratio increment of SplitMix64: 2^64 / phi, rounded to odd.
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// One step of SplitMix64 (Steele, Lea and Flood 2014; Vigna's `splitmix64.c`): the first
/// output of the generator whose state is `state`.
pub fn splitmix64(state: u64) -> u64 {
    let mut z = state.wrapping_add(GOLDEN_GAMMA);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of trial `trial` (0-based) of a scenario seeded with `seed`:
/// `splitmix64(seed ^ (trial * GOLDEN_GAMMA))` (wrapping multiplication).
///
/// It depends only on the two numbers, so results do not depend on thread count or on the
/// order trials run in. The same function derives further streams (e.g. per fraction:
/// `trial_seed(trial_seed(seed, trial), fraction)`).
pub fn trial_seed(seed: u64, trial: u64) -> u64 {
    splitmix64(seed ^ trial.wrapping_mul(GOLDEN_GAMMA))
}

// ---------------------------------------------------------------------------------------
// Errors.
// ---------------------------------------------------------------------------------------

/// Why a scenario table could not be read. Every message names the file and line, and
/// the column where there is one.
#[derive(Debug, Error)]
pub enum ScenarioError {
    #[error("{}: cannot read the scenario table: {source}", file.display())]
    Io {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{}:{line}: malformed CSV: {message}", file.display())]
    Csv {
        file: PathBuf,
        line: u64,
        message: String,
    },
    #[error("{}:1: the file has no header row", file.display())]
    Empty { file: PathBuf },
    #[error("{}:2: the table has a header but no scenario row", file.display())]
    NoRows { file: PathBuf },
    #[error("{}:1: unknown column `{column}` (see scenarios/README.md for the known columns)", file.display())]
    UnknownColumn { file: PathBuf, column: String },
    #[error("{}:1: column `{column}` appears twice", file.display())]
    DuplicateColumn { file: PathBuf, column: String },
    #[error("{}:1: missing required column `{column}`", file.display())]
    MissingColumn { file: PathBuf, column: String },
    #[error("{}:{line}: column `{column}`: {message}", file.display())]
    Value {
        file: PathBuf,
        line: u64,
        column: String,
        message: String,
    },
}

/// A row of scenarios/thesis.csv, for the unit tests of what summarises records.
#[cfg(test)]
pub(crate) fn thesis_row(name: &str) -> Scenario {
    load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scenarios/thesis.csv"
    ))
    .expect("scenarios/thesis.csv")
    .into_iter()
    .find(|s| s.name == name)
    .expect("the row")
}

#[cfg(test)]
mod tests;
