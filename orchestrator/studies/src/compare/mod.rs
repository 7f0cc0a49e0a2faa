//! `cradle compare`: the thesis' figures beside ours, written to `docs/validation.md`.
//!
//! [`thesis`] holds the figures typed from the thesis (Section 7-5, MSc thesis in
//! ../shared/seed: Tables 7-2, 7-3, 7-4 and the captions of Figs. 7-3, 7-6, 7-9); [`evidence`]
//! computes ours from the result files of the run of `scenarios/thesis.csv` and from the
//! monolithic re-runs; [`rows`] sets each thesis figure beside ours, with a cause (`causes`)
//! for a difference above 30 % ("not established" where none is shown); `render` writes the
//! markdown ([`markdown`]).

mod causes;
pub mod evidence;
mod render;
mod rows;
pub mod thesis;

#[cfg(test)]
mod tests;

pub use master::algorithm::status_code;

pub use causes::table_7_2_cause;
pub use evidence::breakdown::{axis_breakdown, AxisBreakdown};
pub use evidence::failures::{failure_cause, FailureCause};
pub use evidence::monolithic::{
    monolithic_first_correction, monolithic_fixation, MonolithicFirstCorrection,
    MonolithicFixation, StepTrial,
};
pub use evidence::{
    fixation_moments, relative_difference, sensitivity_rows, stability, SensitivityRow,
};
pub use render::markdown;
pub use render::status::status;
pub use rows::rows;
pub use thesis::{rms_3d_of_1d, PE_OFF, PE_ON, TABLE_7_2, TABLE_7_3, TABLE_7_3_1D, TABLE_7_4};

/// One compared quantity.
pub struct Row {
    pub what: String,
    pub thesis: Option<f64>,
    pub ours: Option<f64>,
    pub source: &'static str,
    /// The cause of a difference above 30 %, with its evidence; `None`: not established.
    pub cause: Option<String>,
    /// What a row within 30 % of the thesis should still say (e.g. that ours is the X-ray's
    /// noise floor), shown in the cause column as a note.
    pub note: Option<String>,
}

/// Evidence computed outside the co-simulated run, for the cause column.
#[derive(Debug, Clone, Default)]
pub struct Evidence {
    /// The monolithic model's fixation errors at the reference configuration, per moment
    /// type: (type, rotation deg, translation mm); [`monolithic_fixation`]. `Err`: why it
    /// could not be computed.
    pub monolithic_fixation: Option<Result<Vec<MonolithicFixation>, String>>,
    /// The Table 7-2 scenarios' first correction re-run monolithically
    /// ([`monolithic_first_correction`]).
    pub monolithic_first_correction: Option<Result<Vec<MonolithicFirstCorrection>, String>>,
    /// The contact model's sensitivity and the contribution of each contact decision (docs/contact.md)
    /// ([`sensitivity_rows`] of the run of `scenarios/contact_sensitivity.csv`). `Err`: why
    /// it was not run.
    pub sensitivity: Option<Result<Vec<SensitivityRow>, String>>,
}
