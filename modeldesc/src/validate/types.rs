//! Units, display units and simple types (spec 2.2.2, 2.2.3), and the range check
//! that types and variables share.

use super::Checker;
use crate::model::*;
use std::collections::HashSet;

impl Checker<'_> {
    pub(super) fn units_and_types(&mut self) {
        let md = self.md;
        // Spec 2.2.2: unit names are unique in UnitDefinitions, display unit names in their unit.
        let mut seen = HashSet::new();
        for unit in &md.unit_definitions {
            let s = format!("Unit \"{}\"", unit.name);
            if !seen.insert(unit.name.as_str()) {
                self.report(&s, "is defined more than once in UnitDefinitions");
            }
            let mut dseen = HashSet::new();
            for d in &unit.display_units {
                if !dseen.insert(d.name.as_str()) {
                    self.report(
                        &s,
                        format!("defines display unit \"{}\" more than once", d.name),
                    );
                }
                // Spec 2.2.2: value_unit = (value_display - offset) / factor needs factor != 0.
                if d.factor == 0.0 || !d.factor.is_finite() {
                    self.report(
                        &s,
                        format!("display unit \"{}\" has factor {}", d.name, d.factor),
                    );
                }
            }
        }

        // Spec 2.2.3: SimpleType names are unique and differ from all variable names.
        let var_names: HashSet<&str> = md.model_variables.iter().map(|v| v.name.as_str()).collect();
        let mut seen = HashSet::new();
        for t in &md.type_definitions {
            let s = format!("SimpleType \"{}\"", t.name);
            if !seen.insert(t.name.as_str()) {
                self.report(&s, "is defined more than once in TypeDefinitions");
            }
            if var_names.contains(t.name.as_str()) {
                self.report(&s, "has the same name as a variable");
            }
            match &t.kind {
                TypeKind::Real(r) => {
                    // FMPy checks the units of variables; the type's unit is checked here too.
                    self.check_units(&s, r.unit.as_deref(), r.display_unit.as_deref());
                    self.check_range(&s, r.min, r.max, None);
                }
                TypeKind::Integer(i) => self.check_range(&s, i.min, i.max, None),
                TypeKind::Enumeration { items, .. } => {
                    // Schema: at least one Item. Spec 2.2.3: item values are unique.
                    if items.is_empty() {
                        self.report(&s, "Enumeration has no Item");
                    }
                    let mut values = HashSet::new();
                    let mut names = HashSet::new();
                    for item in items {
                        if !values.insert(item.value) {
                            self.report(
                                &s,
                                format!(
                                    "Enumeration value {} is used by more than one Item",
                                    item.value
                                ),
                            );
                        }
                        if !names.insert(item.name.as_str()) {
                            self.report(
                                &s,
                                format!("Enumeration Item name \"{}\" is not unique", item.name),
                            );
                        }
                    }
                }
                TypeKind::Boolean | TypeKind::String => {}
            }
        }
    }

    /// FMPy: a unit must be defined in UnitDefinitions, a display unit among the display
    /// units of that unit.
    pub(super) fn check_units(
        &mut self,
        subject: &str,
        unit: Option<&str>,
        display_unit: Option<&str>,
    ) {
        let md = self.md;
        match (unit, display_unit) {
            (Some(u), du) => match md.unit(u) {
                None => self.report(
                    subject,
                    format!("unit \"{u}\" is not defined in UnitDefinitions"),
                ),
                Some(def) => {
                    if let Some(du) = du {
                        if def.display_unit(du).is_none() {
                            self.report(
                                subject,
                                format!("display unit \"{du}\" is not defined for unit \"{u}\""),
                            );
                        }
                    }
                }
            },
            // (FMPy crashes with a KeyError here.)
            (None, Some(du)) => {
                self.report(subject, format!("has display unit \"{du}\" but no unit"));
            }
            (None, None) => {}
        }
    }

    /// min <= max and min <= start <= max (spec 2.2.7, attribute `start`).
    pub(super) fn check_range<T: PartialOrd + std::fmt::Display + Copy>(
        &mut self,
        subject: &str,
        min: Option<T>,
        max: Option<T>,
        start: Option<T>,
    ) {
        if let (Some(lo), Some(hi)) = (min, max) {
            if lo > hi {
                self.report(subject, format!("min={lo} is greater than max={hi}"));
                return;
            }
        }
        if let Some(x) = start {
            if let Some(lo) = min {
                if x < lo {
                    self.report(subject, format!("start={x} is less than min={lo}"));
                }
            }
            if let Some(hi) = max {
                if x > hi {
                    self.report(subject, format!("start={x} is greater than max={hi}"));
                }
            }
        }
    }
}
