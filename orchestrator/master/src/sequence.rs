//! The order of one correction iteration and who plays which part in it, read from the
//! system's annotation of type [`ANNOTATION_TYPE`] (SSP 1.0 `ssc:Annotation` in
//! `ssd:System/ssd:Annotations`):
//!
//! ```xml
//! <ssc:Annotation type="org.cradle.sequence">
//!   <seq:Sequence xmlns:seq="urn:org.cradle:sequence">
//!     <seq:Step component="couch" role="couch"/>
//!     <seq:Step component="anatomy" role="loop"/>
//!     <seq:Step component="xray" role="imager"/>
//!     <seq:Step component="monitor"/>
//!     <seq:Step component="controller" role="controller"/>
//!   </seq:Sequence>
//! </ssc:Annotation>
//! ```
//!
//! Each step sets the component's inputs from their connections and steps it, in the order
//! written. The four roles ([`Role`]) are each given to one step; `loop` is the anatomy of
//! the algebraic loop, whose members are the components connected both to and from it that
//! have no step of their own. A step without a role (a monitor) is stepped at the plant's
//! clock, in the correction iterations only (not in the planning step or the fixation
//! test). Without the annotation the sequence is [`Sequence::default`], the four names of
//! Fig. 7-1 in the order above without the monitor.

use ssp::{Element, SsdError, SystemStructure};

/// The annotation's `type`.
pub const ANNOTATION_TYPE: &str = "org.cradle.sequence";
/// The namespace of the annotation's elements.
pub const NAMESPACE: &str = "urn:org.cradle:sequence";

/// The part a component plays in a correction iteration (Fig. 7-1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Executes the controller's command.
    Couch,
    /// The anatomy of the anatomy-membrane algebraic loop.
    Loop,
    /// Measures the ROIs (the X-ray).
    Imager,
    /// Computes the next command, on its own clock across fractions.
    Controller,
}

impl Role {
    pub const ALL: [Role; 4] = [Role::Couch, Role::Loop, Role::Imager, Role::Controller];

    pub fn as_str(self) -> &'static str {
        match self {
            Role::Couch => "couch",
            Role::Loop => "loop",
            Role::Imager => "imager",
            Role::Controller => "controller",
        }
    }

    /// The component name of the role in the system of Fig. 7-1 (and in the scenario's
    /// bindings).
    pub fn default_component(self) -> &'static str {
        use crate::algorithm::{ANATOMY, CONTROLLER, COUCH, XRAY};
        match self {
            Role::Couch => COUCH,
            Role::Loop => ANATOMY,
            Role::Imager => XRAY,
            Role::Controller => CONTROLLER,
        }
    }
}

/// One step of a correction iteration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Step {
    pub component: String,
    pub role: Option<Role>,
}

/// The steps of one correction iteration, in order; every role in exactly one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sequence {
    pub steps: Vec<Step>,
    /// Whether it was read from the system's annotation (else it is the default).
    pub declared: bool,
}

impl Default for Sequence {
    /// couch, loop (anatomy), imager (xray), controller.
    fn default() -> Self {
        Sequence {
            steps: Role::ALL
                .iter()
                .map(|&r| Step {
                    component: r.default_component().to_string(),
                    role: Some(r),
                })
                .collect(),
            declared: false,
        }
    }
}

impl Sequence {
    /// The sequence of `structure`: its annotation, or the default. Every fault is a one-line
    /// error naming the `.ssd`, the line and the element or attribute.
    pub fn of(structure: &SystemStructure) -> Result<Sequence, SsdError> {
        let Some(a) = structure.annotation(ANNOTATION_TYPE) else {
            return Ok(Sequence::default());
        };
        let bad = |e: &Element, m: String| structure.invalid(e, m);
        let Some(seq) = &a.content else {
            return Err(SsdError::Invalid {
                file: structure.file.clone(),
                line: a.line,
                column: 1,
                element: "ssc:Annotation".into(),
                message: format!("the annotation `{ANNOTATION_TYPE}` holds no <Sequence>"),
            });
        };
        let in_ns = |e: &Element, local: &str| -> Result<(), SsdError> {
            if e.local != local {
                return Err(bad(
                    e,
                    format!("expected <{local}> of namespace {NAMESPACE}"),
                ));
            }
            if e.namespace.as_deref() != Some(NAMESPACE) {
                let found = e.namespace.as_deref().unwrap_or("no namespace");
                return Err(bad(
                    e,
                    format!("namespace is {found}; expected {NAMESPACE}"),
                ));
            }
            Ok(())
        };
        in_ns(seq, "Sequence")?;
        let mut steps: Vec<(Step, usize)> = Vec::new();
        for e in &seq.children {
            in_ns(e, "Step")?;
            if let Some((k, _)) = e
                .attributes
                .iter()
                .find(|(k, _)| k != "component" && k != "role")
            {
                return Err(bad(
                    e,
                    format!("unknown attribute `{k}`; a step has `component` and `role`"),
                ));
            }
            let component = e
                .attr("component")
                .ok_or_else(|| bad(e, "missing attribute `component`".into()))?;
            if structure.component(component).is_none() {
                return Err(bad(
                    e,
                    format!("attribute `component`: the system has no component `{component}`"),
                ));
            }
            if let Some((_, line)) = steps.iter().find(|(s, _)| s.component == component) {
                return Err(bad(
                    e,
                    format!(
                        "attribute `component`: `{component}` has a step already (line {line}); \
                         a component is stepped once, in one role"
                    ),
                ));
            }
            let role = match e.attr("role") {
                None => None,
                Some(r) => {
                    let role =
                        Role::ALL
                            .into_iter()
                            .find(|x| x.as_str() == r)
                            .ok_or_else(|| {
                                bad(
                                    e,
                                    format!(
                                        "attribute `role`: unknown role `{r}`; the roles are {}",
                                        names()
                                    ),
                                )
                            })?;
                    if let Some((s, line)) = steps.iter().find(|(s, _)| s.role == Some(role)) {
                        return Err(bad(
                            e,
                            format!(
                                "attribute `role`: `{r}` is `{}`'s already (line {line}); each \
                                 role is one component's",
                                s.component
                            ),
                        ));
                    }
                    Some(role)
                }
            };
            steps.push((
                Step {
                    component: component.to_string(),
                    role,
                },
                e.line,
            ));
        }
        if let Some(missing) = Role::ALL
            .into_iter()
            .find(|r| !steps.iter().any(|(s, _)| s.role == Some(*r)))
        {
            return Err(bad(
                seq,
                format!(
                    "no step has the role `{}`; each of {} is required",
                    missing.as_str(),
                    names()
                ),
            ));
        }
        Ok(Sequence {
            steps: steps.into_iter().map(|(s, _)| s).collect(),
            declared: true,
        })
    }

    /// The component of role `role`.
    pub fn component(&self, role: Role) -> &str {
        self.steps
            .iter()
            .find(|s| s.role == Some(role))
            .map(|s| s.component.as_str())
            .expect("every role has a step")
    }

    /// The component a scenario binding addressed to `name` goes to: the component of the
    /// role whose default component is `name`, else `name`.
    pub fn rename<'a>(&'a self, name: &'a str) -> &'a str {
        Role::ALL
            .into_iter()
            .find(|r| r.default_component() == name)
            .map_or(name, |r| self.component(r))
    }
}

fn names() -> String {
    Role::ALL.map(|r| format!("`{}`", r.as_str())).join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    const COMPONENTS: &str = r#"<ssd:Elements>
      <ssd:Component name="couch" source="C.fmu"/>
      <ssd:Component name="anatomy" source="A.fmu"/>
      <ssd:Component name="xray" source="X.fmu"/>
      <ssd:Component name="controller" source="K.fmu"/>
      <ssd:Component name="monitor" source="M.fmu"/>
    </ssd:Elements>"#;

    fn system(annotation: &str) -> SystemStructure {
        let text = format!(
            r#"<?xml version="1.0"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0" name="t">
  <ssd:System name="s">
    {COMPONENTS}
    <ssd:Annotations>
      <ssc:Annotation type="org.cradle.sequence">
        <seq:Sequence xmlns:seq="urn:org.cradle:sequence">
{annotation}
        </seq:Sequence>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:System>
</ssd:SystemStructureDescription>
"#
        );
        SystemStructure::parse(&text, "sys.ssd").unwrap()
    }

    fn err(steps: &str) -> String {
        let e = Sequence::of(&system(steps)).unwrap_err().to_string();
        assert!(!e.contains('\n'), "one line: {e}");
        e
    }

    const FULL: &str = r#"<seq:Step component="couch" role="couch"/>
<seq:Step component="anatomy" role="loop"/>
<seq:Step component="xray" role="imager"/>
<seq:Step component="monitor"/>
<seq:Step component="controller" role="controller"/>"#;

    #[test]
    fn reads_the_steps_in_order_and_defaults_without_the_annotation() {
        let s = Sequence::of(&system(FULL)).unwrap();
        let names: Vec<&str> = s.steps.iter().map(|s| s.component.as_str()).collect();
        assert_eq!(names, ["couch", "anatomy", "xray", "monitor", "controller"]);
        assert_eq!(s.steps[3].role, None);
        assert_eq!(s.component(Role::Imager), "xray");
        let d = Sequence::default();
        let without: Vec<&str> = d.steps.iter().map(|s| s.component.as_str()).collect();
        assert_eq!(without, ["couch", "anatomy", "xray", "controller"]);
    }

    #[test]
    fn bad_annotations_are_one_line_errors_at_the_element() {
        // Lines: the sequence is on line 14 of the file, its steps on lines 15..=19.
        let e = err(&FULL.replace(r#"component="monitor""#, r#"component="nobody""#));
        assert!(
            e.starts_with("sys.ssd:18:")
                && e.contains(
                    "<seq:Step>: attribute `component`: the system has no component `nobody`"
                ),
            "{e}"
        );
        let e = err(&FULL.replace(r#"component="monitor""#, r#"component="xray""#));
        assert!(e.contains("`xray` has a step already (line 17)"), "{e}");
        let e = err(&FULL.replace(r#"role="imager""#, r#"role="camera""#));
        assert!(
            e.starts_with("sys.ssd:17:") && e.contains("unknown role `camera`"),
            "{e}"
        );
        let e = err(&FULL.replace(
            r#"<seq:Step component="monitor"/>"#,
            r#"<seq:Step component="monitor" role="couch"/>"#,
        ));
        assert!(e.contains("`couch` is `couch`'s already (line 15)"), "{e}");
        let e = err(&FULL.replace(r#" role="imager""#, ""));
        assert!(
            e.starts_with("sys.ssd:14:")
                && e.contains("<seq:Sequence>: no step has the role `imager`"),
            "{e}"
        );
        let e = err(&FULL.replace(
            "seq:Step component=\"couch\"",
            "seq:Stop component=\"couch\"",
        ));
        assert!(e.contains("<seq:Stop>: expected <Step>"), "{e}");
    }
}
