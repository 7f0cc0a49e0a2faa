//! The reference poses of a scenario: [`planned_reference`] plans the patient once per
//! worker (zero body offset at the controller's reference input), and
//! [`reference_bindings`] gives the same values as bindings for a master that does not
//! compute them (`cradle ssp export`).

use super::*;

/// The reference parameters this master sets at the start of every trial of `s` (the same
/// in each: the planning step uses trial 0's seed and no body offset, and the controller's
/// own reference is its nominal model's), as bindings for a master that does not set them
/// (`cradle ssp export`'s parameter sets): the X-ray's registration reference
/// `reference_<roi>_<axis>`, with a planned reference the controller's
/// [`USE_PLANNED_REFERENCE`] and `planned_<roi>_<axis>`, and the controller's initial command
/// as the start values of the loop members' inputs it feeds (their pistons: what this master
/// propagates into them at the first step). Starts trial 0 as [`check_start`] does.
pub fn reference_bindings(
    model: &SystemModel,
    plan: &Plan,
    s: &Scenario,
) -> Result<Vec<Binding>, String> {
    let mut ex = Execution::new(model).map_err(|e| error_chain(&e))?;
    let mut scratch = Scratch::default();
    let seed = s.trial_seed(0);
    let offsets = draw_body_offsets(seed, &s.body_offset_sd, s.fractions);
    let started = start_fraction(&mut ex, plan, &mut scratch, s, seed, 0, &offsets[0]);
    // The controller's initial command into the loop members (their piston inputs), which
    // this master propagates at the first step: read before the instances are freed.
    let mut out = Vec::new();
    if started.is_ok() {
        let controller = &model.components[plan.controller].name;
        for k in &model.structure.connections {
            let (Some(from), Some(to)) = (&k.start_element, &k.end_element) else {
                continue;
            };
            if from != controller || !plan.member_names.contains(to) {
                continue;
            }
            let value = ex
                .instance(plan.controller)
                .get_real(&k.start_connector)
                .map_err(|e| format!("{controller}.{}: {e}", k.start_connector))?;
            out.push(bind(
                to.clone(),
                k.end_connector.clone(),
                Value::Real(value),
                true,
            ));
        }
    }
    scratch.release(&mut ex, plan);
    started.map_err(|e| error_chain(&e))?;
    let has = |c: usize, v: &str| model.has_variable(c, v);
    let planned = scratch.reference_source == Some(ReferenceSource::Planned);
    let (controller, xray) = (
        &model.components[plan.controller].name,
        &model.components[plan.xray].name,
    );
    if planned {
        out.push(bind(
            controller,
            USE_PLANNED_REFERENCE,
            Value::Boolean(true),
            true,
        ));
    }
    for (i, roi) in Roi::ALL.iter().enumerate() {
        for (a, axis) in AXES.iter().enumerate() {
            let value = Value::Real(scratch.reference[i][a]);
            let name = format!("planned_{}_{axis}", roi.as_str());
            if planned && has(plan.controller, &name) {
                out.push(bind(controller, name, value.clone(), true));
            }
            let name = format!("reference_{}_{axis}", roi.as_str());
            if has(plan.xray, &name) {
                out.push(bind(xray, name, value, true));
            }
        }
    }
    Ok(out)
}

/// Fills `scratch.inits` with what the scenario sets in each component for trial seed
/// `seed`, fraction `fraction`, body offset `offset` (resolved once, see [`Resolved`]).
#[allow(clippy::too_many_arguments)]
pub(super) fn fill_inits(
    model: &SystemModel,
    plan: &Plan,
    scratch: &mut Scratch,
    s: &Scenario,
    seed: u64,
    fraction: u32,
    offset: &[f64; 6],
) -> Result<(), StepError> {
    let Scratch {
        resolved, inits, ..
    } = scratch;
    inits.resize_with(model.components.len(), InitValues::default);
    inits.iter_mut().for_each(InitValues::clear);
    resolved.begin(model);
    let mut failure = None;
    let mut add = |c: &str, v: std::fmt::Arguments<'_>, value: Value, _required: bool| {
        if failure.is_some() {
            return;
        }
        match resolved.target(model, plan.sequence.rename(c), v, &value) {
            Ok(Some((ci, vr))) => inits[ci].push(vr, &value),
            Ok(None) => {}
            Err(e) => failure = Some(e),
        }
    };
    visit_bindings(s, seed, fraction, offset, &mut add);
    visit_member_bindings(s, seed, &plan.member_names, &mut add);
    for (c, variable, value) in string_bindings(s) {
        if let Ok(ci) = model.index(plan.sequence.rename(c)) {
            inits[ci].strings.push((variable, value));
        }
    }
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// The couch parameters the planning step sets to zero (no execution error), if the couch
/// has them.
pub const PLANNING_COUCH_ZERO: [&str; 2] = ["sigma_rotation", "sigma_translation"];

/// The planned reference of scenario `s`: the pose of each ROI of Roi::ALL (zero for a ROI
/// the scenario does not measure) of the scenario's patient lying in the device at the
/// controller's reference configuration, as the planning CT of this patient shows it (thesis
/// Sec. 7-5-1 step 1, Algorithm 1: "generating a reference configuration with a
/// corresponding reference pose"; the reference pose is the patient's, not the controller's
/// nominal model's, which differ when the patient does, e.g. Eq. 7-40's longer neck).
///
/// Computed as one iteration's first half on the worker's own instances: the controller is
/// initialised with the scenario's fraction-0 bindings and its initial outputs (the Eq. 7-38
/// input, couch command 0) are the reference configuration; the plant (couch, anatomy,
/// membranes) is initialised with the fraction-0 bindings but a zero body offset and a
/// couch without execution error ([`PLANNING_COUCH_ZERO`], when the couch has them); the
/// controller's outputs go to the couch, which steps, and the anatomy-membrane loop is solved
/// as in [`iterate`]; the anatomy's ROI poses are the planned reference. The bindings are
/// those of trial 0's seed, but nothing random reaches the poses (the X-ray is not used, the
/// membranes' force noise is only on `measured_force`), so the result does not depend on the
/// trial, and every worker computes the same bits. Remembered per worker ([`Scratch`]) for
/// the scenario; every instance is re-initialised by the trial afterwards.
pub fn planned_reference(
    ex: &mut Execution<'_>,
    plan: &Plan,
    scratch: &mut Scratch,
    s: &Scenario,
) -> Result<[[f64; 6]; 4], TrialFailure> {
    let model = ex.model;
    let id = model as *const SystemModel as usize;
    let seed = s.trial_seed(0);
    let zero = [0.0; 6];
    // The planning bindings are those of trial 0's seed, fraction 0 and a zero body offset:
    // a function of the system and the scenario row alone, so those are the cache's key
    // (compared, not formatted: this runs at the start of every trial).
    if let Some((m, k, poses)) = &scratch.planned {
        if *m == id && **k == *s {
            return Ok(*poses);
        }
    }
    scratch.release(ex, plan);
    fill_inits(model, plan, scratch, s, seed, 0, &zero)?;
    for name in PLANNING_COUCH_ZERO {
        let value = Value::Real(0.0);
        let target = model
            .init_target(plan.couch, name, &value)
            .map_err(|source| StepError {
                component: model.components[plan.couch].name.clone(),
                source,
            })?;
        if let Some(vr) = target {
            scratch.inits[plan.couch].push(vr, &value);
        }
    }
    ex.initialise_with(plan.controller, &scratch.inits[plan.controller])?;
    let plant: Vec<usize> = [plan.couch, plan.anatomy]
        .into_iter()
        .chain(plan.loop_members.iter().copied())
        .collect();
    for &c in &plant {
        ex.initialise_with(c, &scratch.inits[c])?;
    }
    ex.propagate_into(plan.couch)?;
    ex.step(plan.couch, 0, STEP)?;
    solve_loop(ex, plan, scratch, 0)?;
    let mut poses = [[0.0; 6]; 4];
    for (i, roi) in Roi::ALL.iter().enumerate() {
        if !s.rois.contains(roi) {
            continue;
        }
        let Some(slots) = &plan.true_pose[i] else {
            continue;
        };
        poses[i] = pose_of(ex, slots);
        if !poses[i].iter().all(|v| v.is_finite()) {
            return Err(TrialFailure::Loop(format!(
                "the anatomy's {} pose at the reference configuration is not finite: {:?}",
                roi.as_str(),
                poses[i]
            )));
        }
    }
    scratch.release(ex, plan);
    scratch.planned = Some((id, Box::new(s.clone()), poses));
    Ok(poses)
}
