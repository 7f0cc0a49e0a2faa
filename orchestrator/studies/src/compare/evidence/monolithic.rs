//! Evidence from the monolithic re-run (the same models linked directly,
//! [`crate::monolithic`]): the Table 7-2 scenarios' first correction without noise, without
//! the step check and without one body-offset component at a time, and Table 7-4 at the
//! reference configuration.

use master::observer::TrialRecord;

use super::components_1d;
use master::scenario::FixationMoment;

/// What the monolithic model (the same models linked directly, [`crate::monolithic`]) says
/// about the first correction of a Table 7-2 scenario, for the cause column.
#[derive(Debug, Clone, PartialEq)]
pub struct MonolithicFirstCorrection {
    pub scenario: String,
    /// Successful trials of each run below.
    pub trials: usize,
    /// 1D RMS after one correction of the same trials without X-ray and force-sensor noise
    /// (the couch's execution error kept), components as [`AxisBreakdown`].
    pub noise_free: [f64; 6],
    pub noise_free_trials: usize,
    /// With noise (the co-simulation's trial): first corrections the controller's step check
    /// shortened, and among them those at whose whole step the controller's own nominal model
    /// has no stable equilibrium reached from the current one (so the check halves the step
    /// until it has one, whatever its linearity tolerance).
    pub shortened: usize,
    pub unstable_at_whole_step: usize,
    /// Mean step scale (alpha) of the shortened first corrections.
    pub shortened_scale: f64,
    /// First corrections applied whole but ending on a hard limit (status Saturated, step
    /// scale 1), with noise.
    pub limited: usize,
    /// The same trials with noise and the controller's step check switched off (the QP's
    /// step applied whole, as Sec. 7-5-1 step 7 describes): 1D RMS after one correction, and
    /// how many trials fail.
    pub whole_steps: [f64; 6],
    pub whole_steps_failed: usize,
    /// Trials run in each variant (the scenario's).
    pub runs: usize,
    /// Per body-offset component with a non-zero SD: the 1D RMS after one correction with
    /// that component's SD set to 0 (the others drawn as before: the same standard normals),
    /// with noise.
    pub without_offset: [Option<[f64; 6]>; 6],
}

/// The first correction's QP step tried again on the controller's nominal model, as its step
/// check does (`controller::Controller`): the equilibrium `q0` at `u` and the estimated body
/// offset, from which the equilibrium at `u + alpha du` (pistons clamped to [0, 1]) is solved.
pub struct StepTrial<'a> {
    pub nominal: &'a patient::nominal::Nominal,
    pub u: controller::Input,
    pub du: controller::Input,
    pub body: controller::Pose,
    pub q0: controller::Joints,
}

impl<'a> StepTrial<'a> {
    /// The step `out` from `u`; `None` when it has no QP or estimate, or the nominal model no
    /// equilibrium at `u`.
    pub fn new(
        nominal: &'a patient::nominal::Nominal,
        u: &controller::Input,
        out: &controller::StepOutput,
    ) -> Option<Self> {
        use controller::NominalModel;
        let x = out.estimate?;
        let du = out.qp.as_ref()?.delta_u;
        let body = controller::body_of(&x);
        let q0 = nominal
            .equilibrium_for_correction_near(
                &controller::couch_command_of(u),
                &body,
                &controller::pistons_of(u),
                &controller::joints_of(&x),
            )
            .ok()?
            .q;
        Some(Self {
            nominal,
            u: *u,
            du,
            body,
            q0,
        })
    }

    /// The nominal model's stable equilibrium at `u + alpha du`, reached from `q0`.
    pub fn at(&self, alpha: f64) -> Result<controller::Joints, controller::ModelError> {
        use controller::NominalModel;
        let mut u1 = self.u + self.du * alpha;
        for i in 0..controller::ACTUATORS {
            u1[6 + i] = u1[6 + i].clamp(0.0, 1.0);
        }
        self.nominal.equilibrium_point_near(
            &controller::couch_command_of(&u1),
            &self.body,
            &controller::pistons_of(&u1),
            &self.q0,
        )
    }
}

/// Does the controller's nominal model have a stable equilibrium at the first correction's
/// whole QP step ([`StepTrial`] at alpha = 1)? The question of the controller's step check.
/// `None` when the step has no QP or estimate.
fn stable_at_whole_step(
    nominal: &patient::nominal::Nominal,
    u: &controller::Input,
    out: &controller::StepOutput,
) -> Option<bool> {
    Some(StepTrial::new(nominal, u, out)?.at(1.0).is_ok())
}

/// [`MonolithicFirstCorrection`] of each scenario in `scenarios`, on the plant tables of
/// `membrane_fmu` and the nominal model's of `controller_fmu` (the co-simulation's).
pub fn monolithic_first_correction(
    membrane_fmu: &std::path::Path,
    controller_fmu: &std::path::Path,
    scenarios: &[master::scenario::Scenario],
) -> Result<Vec<MonolithicFirstCorrection>, String> {
    use crate::monolithic::{run_trial, Models};
    use rayon::prelude::*;
    let models = Models::from_fmus(membrane_fmu, controller_fmu).map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    for s in scenarios {
        let mut quiet = s.clone();
        quiet.measurement_noise = false;
        let records: Vec<TrialRecord> = (0..quiet.trials)
            .into_par_iter()
            .map(|t| run_trial(&models, &quiet, t))
            .collect();
        let after_one = |s: &master::scenario::Scenario, records: &[TrialRecord]| {
            let summary = master::observer::summarise(s, records);
            summary
                .iter()
                .find(|r| r.fraction == 0 && r.iteration == 1)
                .map_or([f64::NAN; 6], components_1d)
        };
        let noise_free = after_one(&quiet, &records);
        // The QP's step applied whole: the step check off.
        fn no_step_check(st: &mut controller::Settings) {
            st.step_check = false;
        }
        let mut whole = models.clone();
        whole.controller_settings = Some(no_step_check);
        let whole_records: Vec<TrialRecord> = (0..s.trials)
            .into_par_iter()
            .map(|t| run_trial(&whole, s, t))
            .collect();
        // One body-offset component at a time switched off.
        let without_offset: [Option<[f64; 6]>; 6] = std::array::from_fn(|k| {
            if s.body_offset_sd[k] <= 0.0 {
                return None;
            }
            let mut sk = s.clone();
            sk.body_offset_sd[k] = 0.0;
            let records: Vec<TrialRecord> = (0..sk.trials)
                .into_par_iter()
                .map(|t| run_trial(&models, &sk, t))
                .collect();
            Some(after_one(&sk, &records))
        });
        // The first correction with noise: shortened, and stable at the whole step?
        let first: Vec<Option<FirstStep>> = (0..s.trials)
            .into_par_iter()
            .map(|t| first_step(&models, s, t))
            .collect();
        out.push(MonolithicFirstCorrection {
            scenario: s.name.clone(),
            trials: first.iter().flatten().count(),
            noise_free,
            noise_free_trials: records.iter().filter(|t| t.ok()).count(),
            shortened: first.iter().flatten().filter(|f| f.0).count(),
            unstable_at_whole_step: first
                .iter()
                .flatten()
                .filter(|f| f.1 == Some(false))
                .count(),
            limited: first.iter().flatten().filter(|f| f.2).count(),
            shortened_scale: {
                let v: Vec<f64> = first
                    .iter()
                    .flatten()
                    .filter(|f| f.0)
                    .map(|f| f.3)
                    .collect();
                v.iter().sum::<f64>() / v.len().max(1) as f64
            },
            whole_steps: after_one(s, &whole_records),
            whole_steps_failed: whole_records.iter().filter(|t| !t.ok()).count(),
            runs: s.trials as usize,
            without_offset,
        });
    }
    Ok(out)
}

/// One moment type of [`monolithic_fixation`]: (rotation deg, translation mm), or why the
/// monolithic equilibrium under the moment could not be found.
#[derive(Debug, Clone, PartialEq)]
pub struct MonolithicFixation {
    pub moment: FixationMoment,
    pub errors: Result<(f64, f64), String>,
}

/// Table 7-4 with the same anatomy and membranes solved monolithically (the `patient` crate,
/// no FMI): the Eq. (7-38) reference configuration and input, each moment applied in its
/// senses ([`master::scenario::Fixation::senses`]) with the pistons held ([`patient::Patient::fixation`]), the worst absolute rotation
/// and translation component of the skull's pose change, as for the co-simulated test. The
/// membranes use the no-slip tables packed in `membrane_fmu` (the co-simulation's).
pub fn monolithic_fixation(
    membrane_fmu: &std::path::Path,
    moments: &[(FixationMoment, f64)],
    like: Option<&master::scenario::Scenario>,
) -> Result<Vec<MonolithicFixation>, String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", membrane_fmu.display());
    let tables = crate::monolithic::tables_in_fmu(membrane_fmu).map_err(|e| e.to_string())?;
    let model = patient::MembraneModel::Physical(std::sync::Arc::new(tables));
    let membranes = patient::Membranes::table_5_7(&model).map_err(|e| err(&e))?;
    // The contact law, head placement and back of the scenarios' system (`like`; the patient
    // crate's defaults, the thesis' model, without one).
    let parameters = patient::Parameters {
        back: like.map_or(
            patient::Parameters::default().back,
            crate::monolithic::back_shape,
        ),
        ..patient::Parameters::default()
    };
    let mut p = patient::Patient::new(membranes, parameters).map_err(|e| err(&e))?;
    if let Some(s) = like {
        p.contact = crate::monolithic::contact_settings(s);
        p.placement.cc = crate::monolithic::cc_placement(s);
    }
    let r = p.reference().map_err(|e| err(&e))?;
    let mut out = Vec::new();
    for &(kind, magnitude) in moments {
        let f = master::scenario::Fixation {
            moment: kind,
            magnitude,
        };
        let errors = (|| {
            let (mut rot, mut tra) = (0.0f64, 0.0f64);
            for &sense in f.senses() {
                let v = f.vector(sense);
                let m = nalgebra::Vector3::new(v[0], v[1], v[2]);
                let (_, dy) = p
                    .fixation(&r.configuration, &r.input, &m)
                    .map_err(|e| format!("sense {sense:+}: {e}"))?;
                rot = rot.max(dy.fixed_rows::<3>(0).amax());
                tra = tra.max(dy.fixed_rows::<3>(3).amax());
            }
            Ok((rot.to_degrees(), tra * 1e3))
        })();
        out.push(MonolithicFixation {
            moment: kind,
            errors,
        });
    }
    Ok(out)
}

/// The first correction of trial `t` of `s` with noise: (shortened by the step check, stable
/// at the whole step when shortened, applied whole but `Saturated`, the step scale); `None`
/// if the trial does not complete.
type FirstStep = (bool, Option<bool>, bool, f64);

fn first_step(
    models: &crate::monolithic::Models,
    s: &master::scenario::Scenario,
    t: u32,
) -> Option<FirstStep> {
    use crate::monolithic::System;
    let seed = s.trial_seed(u64::from(t));
    let offset = master::algorithm::draw_body_offsets(seed, &s.body_offset_sd, 1)[0];
    let mut sys = System::new(models);
    sys.start_fraction(s, seed, 0, &offset).ok()?;
    let (c, p) = sys.command()?;
    let u0 = controller::input(
        &controller::Pose::from_column_slice(&c),
        &controller::Pistons::from_column_slice(&p),
    );
    sys.iterate(0).ok()?;
    let step = match sys.last_step()? {
        Ok(out) if out.step_scale < 1.0 => (
            true,
            stable_at_whole_step(sys.nominal()?, &u0, out),
            false,
            out.step_scale,
        ),
        Ok(out) => (
            false,
            None,
            out.status == controller::Status::Saturated,
            1.0,
        ),
        Err(_) => (false, None, false, f64::NAN),
    };
    // Counted only if the trial completes, as the statistics it explains.
    for k in 1..s.iterations {
        sys.iterate(u64::from(k)).ok()?;
    }
    Some(step)
}
