//! The equilibrium on stuck contact patches ([`Patient::solve_stuck`]): the patches anchored
//! where the membranes touch, solved with their coefficients fixed, then again with the
//! coefficients at the solution until they stop changing, then the return mapping.

use anatomy::actuator::{Actuator as Slot, ActuatorLaw, PerActuator, COUNT};
use anatomy::contact::StuckPatch;
use anatomy::{Coordinates, Pose};
use nalgebra::Vector3;

use crate::law::MembraneLaw;
use crate::PatientError;

use super::{Configuration, Patient, Solution, StuckSolution};

impl Patient {
    /// The stuck patches of `cfg` anchored where the ray cast found the contacts on the placed
    /// head (the membranes stick where they touch), without coefficients yet.
    pub fn patches_at(&self, cfg: &Configuration) -> StuckPatch {
        let s = self.model.forward(&cfg.placed);
        StuckPatch::at(std::array::from_fn(|i| {
            let g = &cfg.geometry[i];
            s.point(g.link.index(), &g.contact)
        }))
    }

    /// The coefficients of the stuck patches at the equilibrium `eq` for the law `law`:
    /// `k_t` (scaled by [`ContactSettings::stiffness_scale`]) and the normal forces.
    fn patch_coefficients(
        &self,
        law: &MembraneLaw,
        states: &[anatomy::equilibrium::ActuatorState; COUNT],
    ) -> (PerActuator, PerActuator) {
        let mut kt = PerActuator::zeros();
        let mut f = PerActuator::zeros();
        for (i, a) in Slot::ALL.into_iter().enumerate() {
            let x = states[i].compression;
            f[i] = states[i].force;
            kt[i] = self.contact.stiffness_scale * law.tangential_stiffness(a, x);
        }
        (kt, f)
    }

    /// The equilibrium on stuck patches anchored at `anchors`, from `start`: solved with the
    /// patches' coefficients (`k_t`, `mu F_n`) fixed, then again with the coefficients at the
    /// solution until they no longer change (the monolithic counterpart of the master's
    /// algebraic loop, in which the Membrane FMUs report them), then the return mapping
    /// ([`StuckPatch::slid_anchors`]).
    pub fn solve_stuck(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        law: &MembraneLaw,
        moment: &Vector3<f64>,
        start: &Coordinates,
        anchors: &[Vector3<f64>; COUNT],
    ) -> Result<StuckSolution, PatientError> {
        self.solve_stuck_until(cfg, couch, law, moment, start, anchors, |_, _, _| false)
    }

    /// [`Patient::solve_stuck`] whose inner solves give up when `give_up` says so
    /// ([`Problem::solve_until`]).
    #[allow(clippy::too_many_arguments)]
    pub fn solve_stuck_until(
        &self,
        cfg: &Configuration,
        couch: &Pose,
        law: &MembraneLaw,
        moment: &Vector3<f64>,
        start: &Coordinates,
        anchors: &[Vector3<f64>; COUNT],
        mut give_up: impl FnMut(usize, &Coordinates, &anatomy::equilibrium::Evaluation) -> bool,
    ) -> Result<StuckSolution, PatientError> {
        self.contact.validate()?;
        let loads = self.loads(couch, &cfg.body_offset, moment);
        let mu = self.contact.friction;
        let mut patches = StuckPatch::at(*anchors);
        // Coefficients at the start.
        let start_states = self
            .problem(cfg, law, loads, &patches)
            .evaluate(start)
            .actuators;
        let (mut kt, mut f) = self.patch_coefficients(law, &start_states);
        let mut q = *start;
        for outer in 1..=OUTER_ITERATIONS {
            patches = patches.with_coefficients(&kt, &f, mu);
            let p = self.problem(cfg, law, loads, &patches);
            let eq = p.solve_until(&q, &self.settings, &mut give_up)?;
            let (kt1, f1) = self.patch_coefficients(law, &eq.actuators);
            let change = (kt1 - kt).amax() * 1e-3 + (f1 - f).amax();
            q = eq.q;
            kt = kt1;
            f = f1;
            if change < OUTER_TOLERANCE {
                let contacts = std::array::from_fn(|i| eq.actuators[i].contact);
                let anchors = patches.slid_anchors(&cfg.geometry, &contacts);
                return Ok(StuckSolution {
                    solution: Solution {
                        equilibrium: eq,
                        loads,
                        patches: Some(patches),
                    },
                    patches,
                    anchors,
                    outer_iterations: outer,
                });
            }
        }
        Err(anatomy::equilibrium::EquilibriumError::NoConvergence {
            iterations: OUTER_ITERATIONS,
            residual: f64::NAN,
        }
        .into())
    }
}

/// Outer iterations of [`Patient::solve_stuck`] on the patch coefficients.
const OUTER_ITERATIONS: usize = 30;
/// Converged when the normal forces change by less than this (N) and the tangential
/// stiffnesses by less than 1000 x this (N/m) from one outer iteration to the next.
const OUTER_TOLERANCE: f64 = 1e-10;
