//! The thesis' figures, typed from its text (Section 7-5: Tables 7-2, 7-3, 7-4 and the
//! captions of Figs. 7-3, 7-6, 7-9), with the component names of Table 7-2. Nothing here is
//! computed from a run: [`super::rows`] sets these beside the evidence.

use master::scenario::FixationMoment;

/// Table 7-2's components: name, unit, and the body offset's component in words.
pub(crate) const COMPONENTS: [(&str, &str, &str); 6] = [
    ("rotation about LR", "deg", "rotation about LR"),
    ("rotation about CC", "deg", "rotation about CC"),
    ("rotation about AP", "deg", "rotation about AP"),
    ("translation along LR", "mm", "LR"),
    ("translation along CC", "mm", "CC"),
    ("translation along AP", "mm", "AP"),
];

/// Table 7-2 of the thesis: (row, scenario, 1D errors rotation LR CC AP deg, translation LR
/// CC AP mm). Row labels are lost in the thesis text extraction; the text ("the rotational
/// error in AP-direction has doubled" with force correction) identifies the row with AP
/// rotation 0.74 as w/ FC and 0.34 as w/o FC.
pub const TABLE_7_2: [(&str, &str, [f64; 6]); 2] = [
    (
        "w/ FC",
        "two_roi_fc_ob",
        [0.27, 0.36, 0.74, 0.72, 0.29, 0.40],
    ),
    (
        "w/o FC",
        "two_roi_nofc_ob",
        [0.31, 0.33, 0.34, 0.64, 0.27, 0.38],
    ),
];

/// Table 7-3 of the thesis: (row, rotations deg, translations mm).
pub const TABLE_7_3: [(&str, f64, f64); 3] = [
    ("state of the art", 2.1, 3.5),
    ("requirements", 1.2, 2.1),
    ("simulation results", 1.7, 1.5),
];

/// The 1D figures Table 7-3's first two rows compare with: the current rigid-body correction
/// errors (Sec. 3-3, Table 3-1's caption: 0.7 deg, 1.2 mm) and the requirement for the
/// controller (Table 3-1, sigma_total: 0.4 deg, 0.7 mm).
pub const TABLE_7_3_1D: [(f64, f64); 2] = [(0.7, 1.2), (0.4, 0.7)];

/// The 3D RMS of a Table 7-2 row by Eq. (B-1) with independent components: the square root
/// of the sum of the squared 1D RMS, (rotation, translation).
pub fn rms_3d_of_1d(v: &[f64; 6]) -> (f64, f64) {
    (
        (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt(),
        (v[3] * v[3] + v[4] * v[4] + v[5] * v[5]).sqrt(),
    )
}

/// Table 7-4 of the thesis: (scenario, type, moment N m, rotation deg, translation mm).
pub const TABLE_7_4: [(&str, FixationMoment, f64, f64, f64); 3] = [
    (
        "fixation_extension",
        FixationMoment::Extension,
        1.30,
        0.14,
        0.10,
    ),
    (
        "fixation_lateral_bending",
        FixationMoment::LateralBending,
        0.64,
        0.06,
        0.09,
    ),
    (
        "fixation_axial_rotation",
        FixationMoment::AxialRotation,
        0.43,
        0.14,
        0.48,
    ),
];

/// The twin of the parameter-estimation scenario without the estimation (same seed, so the
/// same body offsets): Fig. 7-9's gain is the difference of the two runs.
pub const PE_ON: &str = "parameter_estimation";

pub const PE_OFF: &str = "parameter_estimation_off";
