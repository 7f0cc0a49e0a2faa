//! The typed cause of a failed trial or fraction ([`FailureCause`]), as the status section
//! counts them.

use master::outcome::{Cause, Failure, Phase};

/// Where and why a trial failed, from its typed failure ([`master::outcome::Failure`]): the
/// phase (initialisation, a correction step, the fixation test), the component, and what went
/// wrong in words.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct FailureCause {
    pub phase: &'static str,
    pub component: String,
    pub what: String,
}

/// Classifies a failed trial or fraction by its typed failure; one recorded without (a
/// monolithic run, an older record) is `other`, with the start of its `message`.
pub fn failure_cause(failure: Option<&Failure>, message: &str) -> FailureCause {
    let Some(f) = failure else {
        let short: String = message.chars().take(100).collect();
        return FailureCause {
            phase: "unrecorded",
            component: "-".to_string(),
            what: format!("other: {short}"),
        };
    };
    let phase = match f.phase {
        Phase::Initialisation => "initialisation",
        Phase::Step => "correction step",
        Phase::Fixation => "fixation test",
    };
    let component = match f.component.as_deref() {
        // The eight membranes are one cause.
        Some(c) => match c.strip_prefix("membrane_") {
            Some(n) if n.chars().all(|d| d.is_ascii_digit()) => "membrane_i".to_string(),
            _ => c.to_string(),
        },
        None => "master".to_string(),
    };
    let what = match f.cause {
        Cause::BasePlates => "no equilibrium in front of the base plates: the potential falls towards an actuator's base plate (the actuators cannot hold the head)".to_string(),
        Cause::NoEquilibrium => "no equilibrium: the membranes, linearised at the loop's compressions, hold no equilibrium (Newton gives up)".to_string(),
        Cause::BehindBasePlate => "an actuator loses contact: the head is behind its base plate (stroke < 0)".to_string(),
        Cause::NotStitched => "the lower neck cannot be stitched for C5 (Sec. 6-2-2 inverse kinematics)".to_string(),
        Cause::ControllerRefused => "the controller refused its initialisation: a parameter, or the Eq. (7-38) reference input for this F_min / F_max".to_string(),
        Cause::MembraneCompression => "a membrane's compression is outside [0, its free deflection]".to_string(),
        Cause::MembraneTableRange => "a membrane's state is outside its precomputed table range".to_string(),
        Cause::MembraneNoState => "a membrane has no state at its inputs (past its limit point, no convergence)".to_string(),
        Cause::NoPlacement => "no feasible head placement for the body offset".to_string(),
        Cause::InvalidParameter => "an FMU refused a parameter".to_string(),
        Cause::InvalidInput => "the anatomy refused a membrane input".to_string(),
        Cause::LoopNotConverged => "the algebraic loop did not converge (or its values are not finite)".to_string(),
        Cause::HeadOffDevice => "the equilibrium lies beyond the Anatomy FMU's tested range (+-20 mm, +-30 deg from the placed head): the head has turned away from the device's contact points".to_string(),
        Cause::Released => "released: the controller released every membrane (status 5), the head rests on the base plates".to_string(),
        Cause::ControllerModelFailure => "the controller's nominal model failed".to_string(),
        Cause::Fmi { model, status } => format!(
            "other: the {model:?} FMU refused a call ({})",
            status.map_or("no status".to_string(), |s| format!("status {s}"))
        ),
    };
    FailureCause {
        phase,
        component,
        what,
    }
}
