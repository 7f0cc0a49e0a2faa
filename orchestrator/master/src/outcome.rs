//! The typed cause of a failed trial or fraction: where it failed and, when an FMU refused a
//! call, that FMU's own word for why, its Integer output `status` read after the refusal
//! ([`Execution::refusal`](crate::execution::Execution::refusal)). The values are those the
//! FMUs document (Anatomy.fmu's `AnatomyStatus`, Membrane.fmu's `MembraneStatus`, the
//! controller's `status` table); no log text is parsed.

use crate::algorithm::TrialFailure;
use crate::execution::{Call, Refusal};

/// Where a trial or fraction failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Phase {
    /// An FMU's initialisation (fmi2ExitInitializationMode).
    Initialisation,
    /// A correction step (the algebraic loop, an fmi2DoStep).
    Step,
    /// The fixation test.
    Fixation,
}

/// Why, as the refusing FMU's `status` says, or as the master saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Cause {
    /// A parameter is invalid (any FMU's initialisation).
    InvalidParameter,
    /// Anatomy: no feasible head placement or contact for the body offset.
    NoPlacement,
    /// Anatomy: a membrane input is invalid.
    InvalidInput,
    /// Anatomy: no equilibrium (the minimisation gives up).
    NoEquilibrium,
    /// Anatomy: no equilibrium in front of the base plates.
    BasePlates,
    /// Anatomy: an actuator loses contact (the head behind its base plate).
    BehindBasePlate,
    /// Anatomy: the equilibrium lies outside the tested range, the head off the device.
    HeadOffDevice,
    /// Anatomy: the lower neck cannot be stitched for C5.
    NotStitched,
    /// Membrane: the compression is outside `[0, delta(u)]`.
    MembraneCompression,
    /// Membrane: beyond the precomputed tables' range.
    MembraneTableRange,
    /// Membrane: no state at its inputs.
    MembraneNoState,
    /// The controller's nominal model failed (its status 6).
    ControllerModelFailure,
    /// The controller refused its initialisation (its status 7): a parameter, or no Eq.
    /// (7-38) reference input for them.
    ControllerRefused,
    /// The controller released every membrane (its status 5).
    Released,
    /// The master's algebraic loop did not converge (or its values are not finite).
    LoopNotConverged,
    /// Another refused FMI call: the component's model and `status` (if it has one).
    Fmi {
        model: ModelKind,
        status: Option<i32>,
    },
}

/// The FMUs whose `status` values the master knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ModelKind {
    Anatomy,
    Membrane,
    Controller,
    Other,
}

impl ModelKind {
    /// By the `modelName` of the FMU's model description.
    pub fn of(model_name: &str) -> ModelKind {
        match model_name {
            "Anatomy" => ModelKind::Anatomy,
            "Membrane" => ModelKind::Membrane,
            "Controller" => ModelKind::Controller,
            _ => ModelKind::Other,
        }
    }
}

/// A failure, typed: phase, the refusing component (none: the master's own), cause.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Failure {
    pub phase: Phase,
    pub component: Option<String>,
    pub cause: Cause,
}

/// The cause that `status` value `s` of an FMU of kind `m` documents.
pub fn cause_of_status(m: ModelKind, s: Option<i32>) -> Cause {
    use Cause::*;
    match (m, s) {
        (ModelKind::Anatomy, Some(1)) | (ModelKind::Membrane, Some(1)) => InvalidParameter,
        (ModelKind::Anatomy, Some(2)) => NoPlacement,
        (ModelKind::Anatomy, Some(3)) => InvalidInput,
        (ModelKind::Anatomy, Some(4)) => NoEquilibrium,
        (ModelKind::Anatomy, Some(5)) => BasePlates,
        (ModelKind::Anatomy, Some(6)) => BehindBasePlate,
        (ModelKind::Anatomy, Some(7)) => HeadOffDevice,
        (ModelKind::Anatomy, Some(8)) => NotStitched,
        (ModelKind::Membrane, Some(2)) => MembraneCompression,
        (ModelKind::Membrane, Some(3)) => MembraneTableRange,
        (ModelKind::Membrane, Some(4)) => MembraneNoState,
        (ModelKind::Controller, Some(5)) => Released,
        (ModelKind::Controller, Some(6)) => ControllerModelFailure,
        (ModelKind::Controller, Some(7)) => ControllerRefused,
        (model, status) => Fmi { model, status },
    }
}

/// Classifies `f` with the refusal the execution recorded when the trial or fraction
/// failed ([`crate::execution::Execution::refusal`]): the phase from the refused call (the
/// fixation test's own), the cause from the refusing FMU's `status`.
pub fn classify(f: &TrialFailure, refusal: Option<Refusal<'_>>) -> Failure {
    let refusal = match f {
        TrialFailure::Fmi(e) => refusal.filter(|r| r.component == e.component),
        TrialFailure::Fixation(_) | TrialFailure::Planning(_) => refusal,
        TrialFailure::Loop(_) | TrialFailure::Released(_) => None,
    };
    let phase = match (f, &refusal) {
        (TrialFailure::Fixation(_), _) => Phase::Fixation,
        (_, Some(r)) if r.call == Call::Initialisation => Phase::Initialisation,
        _ => Phase::Step,
    };
    let (component, cause) = match (f, refusal) {
        (TrialFailure::Released(_), _) => (None, Cause::Released),
        (_, Some(r)) => (
            Some(r.component.to_string()),
            cause_of_status(r.model, r.status),
        ),
        (TrialFailure::Fmi(e), None) => (
            Some(e.component.clone()),
            Cause::Fmi {
                model: ModelKind::Other,
                status: None,
            },
        ),
        _ => (None, Cause::LoopNotConverged),
    };
    Failure {
        phase,
        component,
        cause,
    }
}

/// One word for a record file (shard records, run.json): `phase/component/cause`, `-` for
/// no component; [`Failure::parse`] reads it back.
impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let cause = match self.cause {
            Cause::Fmi { model, status } => format!(
                "Fmi:{model:?}:{}",
                status.map_or("-".to_string(), |s| s.to_string())
            ),
            c => format!("{c:?}"),
        };
        write!(
            f,
            "{:?}/{}/{cause}",
            self.phase,
            self.component.as_deref().unwrap_or("-")
        )
    }
}

impl Failure {
    /// Reads [`Failure`]'s `Display` form back; `None` if `word` is not one.
    pub fn parse(word: &str) -> Option<Failure> {
        use Cause::*;
        let mut parts = word.splitn(3, '/');
        let phase = match parts.next()? {
            "Initialisation" => Phase::Initialisation,
            "Step" => Phase::Step,
            "Fixation" => Phase::Fixation,
            _ => return None,
        };
        let component = match parts.next()? {
            "" => return None,
            "-" => None,
            c => Some(c.to_string()),
        };
        let cause = parts.next()?;
        let cause = if let Some(rest) = cause.strip_prefix("Fmi:") {
            let (m, s) = rest.split_once(':')?;
            let model = match m {
                "Anatomy" => ModelKind::Anatomy,
                "Membrane" => ModelKind::Membrane,
                "Controller" => ModelKind::Controller,
                "Other" => ModelKind::Other,
                _ => return None,
            };
            let status = match s {
                "-" => None,
                s => Some(s.parse().ok()?),
            };
            Fmi { model, status }
        } else {
            [
                InvalidParameter,
                NoPlacement,
                InvalidInput,
                NoEquilibrium,
                BasePlates,
                BehindBasePlate,
                HeadOffDevice,
                NotStitched,
                MembraneCompression,
                MembraneTableRange,
                MembraneNoState,
                ControllerModelFailure,
                ControllerRefused,
                Released,
                LoopNotConverged,
            ]
            .into_iter()
            .find(|c| format!("{c:?}") == cause)?
        };
        Some(Failure {
            phase,
            component,
            cause,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statuses_map_to_causes() {
        assert_eq!(
            cause_of_status(ModelKind::Anatomy, Some(7)),
            Cause::HeadOffDevice
        );
        assert_eq!(
            cause_of_status(ModelKind::Membrane, Some(3)),
            Cause::MembraneTableRange
        );
        assert_eq!(
            cause_of_status(ModelKind::Other, Some(3)),
            Cause::Fmi {
                model: ModelKind::Other,
                status: Some(3)
            }
        );
        let loop_failure = TrialFailure::Loop("step 3: did not converge".into());
        let f = classify(&loop_failure, None);
        assert_eq!((f.component, f.cause), (None, Cause::LoopNotConverged));
        let refusal = Refusal {
            component: "anatomy",
            model: ModelKind::Anatomy,
            call: Call::DoStep,
            status: Some(4),
        };
        let f = classify(&TrialFailure::Fixation("x".into()), Some(refusal));
        assert_eq!(f.phase, Phase::Fixation);
        assert_eq!(f.cause, Cause::NoEquilibrium);
        for f in [
            f,
            Failure {
                phase: Phase::Initialisation,
                component: None,
                cause: Cause::Fmi {
                    model: ModelKind::Other,
                    status: None,
                },
            },
            Failure {
                phase: Phase::Step,
                component: Some("membrane_3".into()),
                cause: Cause::Fmi {
                    model: ModelKind::Membrane,
                    status: Some(5),
                },
            },
        ] {
            assert_eq!(Failure::parse(&f.to_string()), Some(f.clone()), "{f}");
        }
        assert_eq!(Failure::parse("anatomy:"), None);
    }
}
