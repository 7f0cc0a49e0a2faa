//! The master's [`Plan`] of a loaded system: which component plays which role of Fig. 7-1,
//! the stages of a correction iteration, the loop, and the slots the observer reads, found
//! once per run from the `.ssd` and the model descriptions.

use super::*;

/// One stage of a correction iteration ([`iterate`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Set the component's inputs from their connections, step it at the plant's clock.
    Step(usize),
    /// The algebraic loop ([`solve_loop`]).
    Loop,
    /// The controller, on its own clock.
    Controller,
}

/// The master's plan for a loaded system: the components of Fig. 7-1 by index, the loop,
/// and the slots the observer reads. Built once per run; shared by all workers.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Who plays which role, and the order of a correction iteration.
    pub sequence: Sequence,
    /// The sequence's steps by component index, in order.
    pub stages: Vec<Stage>,
    pub couch: usize,
    pub xray: usize,
    pub anatomy: usize,
    pub controller: usize,
    /// The loop members other than the anatomy (components with connections both to and
    /// from it: the membranes), in `.ssd` order.
    pub loop_members: Vec<usize>,
    /// Loop values sent from the anatomy to the members: (source slot, member).
    pub tear: Vec<(Slot, usize)>,
    pub settings: LoopSettings,
    /// When the loop counts as converged (default [`LoopStop::Predicted`]).
    pub loop_stop: LoopStop,
    /// Per ROI of Roi::ALL: the anatomy's true pose slots and the X-ray's measured pose and
    /// valid slots (None when a system lacks the ROI).
    pub true_pose: Vec<Option<[Slot; 6]>>,
    pub measured_pose: Vec<Option<[Slot; 6]>>,
    pub valid: Vec<Option<Slot>>,
    /// Force output of each loop member.
    pub forces: Vec<Slot>,
    /// Component name of each loop member (the names [`member_bindings`] binds).
    pub member_names: Vec<String>,
    /// The controller's `estimated_*` outputs (parameter estimation, Sec. 7-4), by name.
    pub estimates: Vec<(String, Slot)>,
    /// The controller's reference pose `reference_<roi>_<axis>` per ROI of Roi::ALL and axis
    /// (None where it has none).
    pub reference: [[Option<Slot>; 6]; 4],
    pub status: Option<Slot>,
    /// The anatomy's `stability_margin` output (None where it has none, e.g. a vendor's).
    pub stability_margin: Option<Slot>,
    /// Whether the controller has the Boolean input `new_fraction` (Sec. 7-4: one step
    /// between fractions updates its parameter estimate and restarts it at Eq. 7-38).
    pub has_new_fraction: bool,
    /// Whether the anatomy has the moment inputs `moment_x`, `moment_y`, `moment_z` (N m)
    /// of the fixation test.
    pub has_moment: bool,
    /// Whether the controller takes a planned reference: the Boolean parameter
    /// [`USE_PLANNED_REFERENCE`] and `planned_<roi>_<axis>` for every ROI of Roi::ALL and
    /// axis. Then the master plans each scenario ([`planned_reference`]); a controller
    /// without them (e.g. a vendor's) keeps its own reference poses.
    pub has_planned_reference: bool,
    /// Which optional bindings each component has (component index, variable).
    pub skipped: Vec<(String, String)>,
}

impl Plan {
    /// Finds the components of Fig. 7-1 and the loop in `model`, and adds the observer's
    /// probes to it (so call before making executions).
    pub fn new(model: &mut SystemModel, settings: LoopSettings) -> Result<Plan, LoadError> {
        let sequence = Sequence::of(&model.structure)?;
        let name = |r: Role| sequence.component(r).to_string();
        let (couch_name, xray_name, anatomy_name, controller_name) = (
            name(Role::Couch),
            name(Role::Imager),
            name(Role::Loop),
            name(Role::Controller),
        );
        let couch = model.index(&couch_name)?;
        let xray = model.index(&xray_name)?;
        let anatomy = anatomy_index(model, &anatomy_name)?;
        let controller = model.index(&controller_name)?;
        check_fed(model, &controller_name, &anatomy_name)?;
        // The stages in order, by index; a component with a step is no loop member.
        let mut stepped = Vec::new();
        let mut stages = Vec::new();
        for step in &sequence.steps {
            let c = model.index(&step.component)?;
            stepped.push(c);
            stages.push(match step.role {
                Some(Role::Loop) => Stage::Loop,
                Some(Role::Controller) => Stage::Controller,
                Some(Role::Couch | Role::Imager) | None => Stage::Step(c),
            });
        }
        let (into, out_of) = model.neighbours(anatomy);
        let loop_members: Vec<usize> = (0..model.components.len())
            .filter(|c| into.contains(c) && out_of.contains(c) && !stepped.contains(c))
            .collect();
        if sequence.declared {
            check_all_stepped(model, &stepped, &loop_members, &anatomy_name)?;
        }
        let tear = model
            .links
            .iter()
            .filter(|l| l.from.component == anatomy && loop_members.contains(&l.to))
            .map(|l| (l.from, l.to))
            .collect();
        let mut true_pose = Vec::new();
        let mut measured_pose = Vec::new();
        let mut valid = Vec::new();
        for roi in Roi::ALL {
            let r = roi.as_str();
            true_pose.push(pose(model, &anatomy_name, r)?);
            measured_pose.push(pose(model, &xray_name, &format!("measured_{r}"))?);
            valid.push(optional_probe(
                model,
                xray,
                &xray_name,
                &format!("valid_{r}"),
            )?);
        }
        let mut forces = Vec::new();
        let mut member_names = Vec::new();
        for &m in &loop_members {
            let name = model.components[m].name.clone();
            forces.push(model.probe(&name, "force")?);
            member_names.push(name);
        }
        let has_moment = MOMENT_INPUTS.iter().all(|v| model.has_variable(anatomy, v));
        let has_new_fraction = model.has_variable(controller, NEW_FRACTION);
        let has_planned_reference = model.has_variable(controller, USE_PLANNED_REFERENCE)
            && Roi::ALL.iter().all(|r| {
                AXES.iter()
                    .all(|a| model.has_variable(controller, &format!("planned_{}_{a}", r.as_str())))
            });
        let reference = controller_reference(model, controller, &controller_name)?;
        let estimates = controller_estimates(model, controller, &controller_name)?;
        let status = optional_probe(model, controller, &controller_name, "status")?;
        let stability_margin = optional_probe(model, anatomy, &anatomy_name, "stability_margin")?;
        Ok(Plan {
            sequence,
            stages,
            couch,
            xray,
            anatomy,
            controller,
            loop_members,
            tear,
            settings,
            loop_stop: LoopStop::default(),
            true_pose,
            measured_pose,
            valid,
            forces,
            member_names,
            estimates,
            reference,
            status,
            stability_margin,
            has_moment,
            has_new_fraction,
            has_planned_reference,
            skipped: Vec::new(),
        })
    }

    /// Checks a scenario's bindings against the FMUs: a missing required variable is an
    /// error; missing optional ones are remembered in `skipped`.
    pub fn check_bindings(&mut self, model: &SystemModel, s: &Scenario) -> Result<(), LoadError> {
        self.skipped.clear();
        if s.fixation.is_some() {
            if !self.has_moment {
                return Err(LoadError::Unsupported {
                    component: self.sequence.component(Role::Loop).to_string(),
                    message: format!(
                        "the FMU lacks the moment inputs {}, which the fixation test (Table 7-4) sets",
                        MOMENT_INPUTS.join(", ")
                    ),
                });
            }
            if self.true_pose[Roi::Skull as usize].is_none() {
                return Err(LoadError::Unsupported {
                    component: self.sequence.component(Role::Loop).to_string(),
                    message: "the FMU has no skull pose, whose change under the moment is the fixation error".into(),
                });
            }
        }
        let mut all = bindings(s, 0, 0, &[0.0; 6]);
        all.extend(member_bindings(s, 0, &self.member_names));
        for (c, variable, _) in string_bindings(s) {
            // A String set by name at initialisation: only its presence is checked here.
            all.push(bind(c, variable, Value::Integer(0), true));
        }
        for mut b in all {
            b.component = self.sequence.rename(&b.component).to_string();
            let c = model.index(&b.component)?;
            if !model.has_variable(c, &b.variable) {
                if b.required {
                    return Err(LoadError::Unsupported {
                        component: b.component.to_string(),
                        message: format!(
                            "the FMU has no variable `{}`, which the master sets from the scenario",
                            b.variable
                        ),
                    });
                }
                self.skipped.push((b.component.clone(), b.variable.clone()));
            }
        }
        Ok(())
    }
}

/// The anatomy's component index; the plant variant of `cradle ssp export --plant` (no
/// anatomy, Plant.fmu in its place) is refused with what to give instead.
fn anatomy_index(model: &SystemModel, anatomy_name: &str) -> Result<usize, LoadError> {
    model.index(anatomy_name).map_err(|e| {
        match model
            .components
            .iter()
            .find(|c| c.name == crate::ssp_export::plant::PLANT)
        {
            // The plant variant of `cradle ssp export --plant`.
            Some(_) => LoadError::Unsupported {
                component: crate::ssp_export::plant::PLANT.to_string(),
                message: "this is the plant variant for masters that do not solve \
                          algebraic loops (Plant.fmu in place of the anatomy and its \
                          membranes); cradle's master runs the separate FMUs: give it the \
                          archive written without --plant, or the .ssd"
                    .to_string(),
            },
            None => e,
        }
    })
}

/// Every input is fed by a connection, bound in the .ssd or set by this master.
fn check_fed(
    model: &SystemModel,
    controller_name: &str,
    anatomy_name: &str,
) -> Result<(), LoadError> {
    let driven: Vec<(&str, &str)> = std::iter::once((controller_name, NEW_FRACTION))
        .chain(MOMENT_INPUTS.iter().map(|m| (anatomy_name, *m)))
        .collect();
    let unfed = ssp::unfed_inputs(
        &model.structure,
        |name| {
            let c = model.components.iter().find(|c| c.name == name)?;
            Some(c.fmu.model_description())
        },
        &driven,
    );
    if let Some(first) = unfed.first() {
        return Err(LoadError::Wiring {
            first: first.to_string(),
            count: unfed.len(),
        });
    }
    Ok(())
}

/// A declared sequence steps every component (a default one keeps a vendor's system as it
/// was): each component is stepped or a member of the loop.
fn check_all_stepped(
    model: &SystemModel,
    stepped: &[usize],
    loop_members: &[usize],
    anatomy_name: &str,
) -> Result<(), LoadError> {
    if let Some(c) = model
        .components
        .iter()
        .enumerate()
        .find(|(i, _)| !stepped.contains(i) && !loop_members.contains(i))
    {
        let a = model
            .structure
            .annotation(crate::sequence::ANNOTATION_TYPE)
            .expect("declared");
        return Err(LoadError::Ssd(ssp::SsdError::Invalid {
            file: model.structure.file.clone(),
            line: a.line,
            column: 1,
            element: "ssc:Annotation".into(),
            message: format!(
                "component `{}` has no step in the sequence and is no member of the \
                 loop (connected both to and from `{anatomy_name}`); add a step for it",
                c.1.name
            ),
        }));
    }
    Ok(())
}

/// The six slots `<prefix>_<axis>` of component `comp`, probed (None unless it has all six).
fn pose(model: &mut SystemModel, comp: &str, prefix: &str) -> Result<Option<[Slot; 6]>, LoadError> {
    let ci = model.index(comp)?;
    if !AXES
        .iter()
        .all(|a| model.has_variable(ci, &format!("{prefix}_{a}")))
    {
        return Ok(None);
    }
    let mut s = Vec::new();
    for a in AXES {
        s.push(model.probe(comp, &format!("{prefix}_{a}"))?);
    }
    Ok(Some(s.try_into().expect("six axes")))
}

/// The slot of variable `var` of component `ci` (named `comp`), probed, if it has one.
fn optional_probe(
    model: &mut SystemModel,
    ci: usize,
    comp: &str,
    var: &str,
) -> Result<Option<Slot>, LoadError> {
    Ok(if model.has_variable(ci, var) {
        Some(model.probe(comp, var)?)
    } else {
        None
    })
}

/// The controller's reference pose slots `reference_<roi>_<axis>`, per ROI and axis.
fn controller_reference(
    model: &mut SystemModel,
    controller: usize,
    controller_name: &str,
) -> Result<[[Option<Slot>; 6]; 4], LoadError> {
    let mut reference = [[None; 6]; 4];
    for (i, roi) in Roi::ALL.iter().enumerate() {
        for (a, axis) in AXES.iter().enumerate() {
            let name = format!("reference_{}_{axis}", roi.as_str());
            if model.has_variable(controller, &name) {
                reference[i][a] = Some(model.probe(controller_name, &name)?);
            }
        }
    }
    Ok(reference)
}

/// The controller's parameter estimates (Sec. 7-4), read at the end of each fraction:
/// every output named `estimated_*`, probed.
fn controller_estimates(
    model: &mut SystemModel,
    controller: usize,
    controller_name: &str,
) -> Result<Vec<(String, Slot)>, LoadError> {
    let estimate_names: Vec<String> = model.components[controller]
        .fmu
        .model_description()
        .model_variables
        .iter()
        .filter(|v| v.name.starts_with("estimated_") && v.causality == modeldesc::Causality::Output)
        .map(|v| v.name.clone())
        .collect();
    let mut estimates = Vec::new();
    for n in estimate_names {
        let slot = model.probe(controller_name, &n)?;
        estimates.push((n, slot));
    }
    Ok(estimates)
}
