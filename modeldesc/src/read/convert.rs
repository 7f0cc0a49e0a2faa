//! Pass 2: the element tree of pass 1 becomes the data model, one converter method per
//! element, with the spec's defaults for absent attributes.

use super::{Element, ParseError};
use crate::model::*;

pub(super) struct Converter<'x> {
    pub(super) xml: &'x str,
}

/// What an error is about: the element, and the variable (or unit, type) name when known.
/// `ScalarVariable "h"`, `CoSimulation`, `DisplayUnit "deg" of Unit "rad"`.
type Subject = String;

impl Converter<'_> {
    fn error(&self, el: &Element, subject: &str, detail: impl std::fmt::Display) -> ParseError {
        ParseError::at(self.xml, el.offset, subject, detail)
    }

    fn required<'e>(
        &self,
        el: &'e Element,
        subject: &str,
        attr: &str,
    ) -> Result<&'e str, ParseError> {
        el.attr(attr).ok_or_else(|| {
            self.error(
                el,
                subject,
                format_args!("missing required attribute \"{attr}\""),
            )
        })
    }

    /// Parses an optional attribute with `parse`; `kind` names the expected type in errors.
    fn opt<T>(
        &self,
        el: &Element,
        subject: &str,
        attr: &str,
        kind: &str,
        parse: impl Fn(&str) -> Option<T>,
    ) -> Result<Option<T>, ParseError> {
        match el.attr(attr) {
            None => Ok(None),
            Some(raw) => parse(raw).map(Some).ok_or_else(|| {
                self.error(
                    el,
                    subject,
                    format_args!("attribute {attr}=\"{raw}\" is not a valid {kind}"),
                )
            }),
        }
    }

    fn opt_f64(&self, el: &Element, subject: &str, attr: &str) -> Result<Option<f64>, ParseError> {
        self.opt(el, subject, attr, "number (xs:double)", parse_f64)
    }

    fn opt_i32(&self, el: &Element, subject: &str, attr: &str) -> Result<Option<i32>, ParseError> {
        self.opt(el, subject, attr, "integer (xs:int)", |s| {
            s.trim().parse().ok()
        })
    }

    fn opt_u32(&self, el: &Element, subject: &str, attr: &str) -> Result<Option<u32>, ParseError> {
        self.opt(
            el,
            subject,
            attr,
            "unsigned integer (xs:unsignedInt)",
            |s| s.trim().parse().ok(),
        )
    }

    fn opt_bool(
        &self,
        el: &Element,
        subject: &str,
        attr: &str,
    ) -> Result<Option<bool>, ParseError> {
        self.opt(
            el,
            subject,
            attr,
            "boolean (true, false, 1 or 0)",
            parse_bool,
        )
    }

    /// A boolean attribute whose absence means false (every FMI 2.0 flag).
    fn flag(&self, el: &Element, subject: &str, attr: &str) -> Result<bool, ParseError> {
        Ok(self.opt_bool(el, subject, attr)?.unwrap_or(false))
    }

    fn string(el: &Element, attr: &str) -> Option<String> {
        el.attr(attr).map(str::to_owned)
    }

    pub(super) fn model_description(&self, root: &Element) -> Result<ModelDescription, ParseError> {
        let s = "fmiModelDescription";
        if root.name != s {
            return Err(self.error(
                root,
                "root element",
                format_args!("expected <fmiModelDescription>, found <{}>", root.name),
            ));
        }
        let fmi_version = self.required(root, s, "fmiVersion")?;
        // FMI 1.0 and 3.0 use other element and attribute names; reading them as 2.0 would
        // only produce misleading errors.
        if !fmi_version.starts_with("2.") {
            return Err(self.error(
                root,
                s,
                format_args!(
                    "fmiVersion=\"{fmi_version}\" is not supported: this reader reads FMI 2.0"
                ),
            ));
        }
        let mut md = ModelDescription {
            fmi_version: fmi_version.to_owned(),
            model_name: self.required(root, s, "modelName")?.to_owned(),
            guid: self.required(root, s, "guid")?.to_owned(),
            description: Self::string(root, "description"),
            author: Self::string(root, "author"),
            version: Self::string(root, "version"),
            copyright: Self::string(root, "copyright"),
            license: Self::string(root, "license"),
            generation_tool: Self::string(root, "generationTool"),
            generation_date_and_time: Self::string(root, "generationDateAndTime"),
            variable_naming_convention: Self::string(root, "variableNamingConvention"),
            number_of_event_indicators: self.opt_u32(root, s, "numberOfEventIndicators")?,
            has_model_exchange: root.child("ModelExchange").is_some(),
            ..ModelDescription::default()
        };
        if let Some(cs) = root.child("CoSimulation") {
            md.co_simulation = Some(self.co_simulation(cs)?);
        }
        for units in root.children_named("UnitDefinitions") {
            for unit in units.children_named("Unit") {
                md.unit_definitions.push(self.unit(unit)?);
            }
        }
        for types in root.children_named("TypeDefinitions") {
            for t in types.children_named("SimpleType") {
                md.type_definitions.push(self.simple_type(t)?);
            }
        }
        for categories in root.children_named("LogCategories") {
            for c in categories.children_named("Category") {
                let name = self
                    .required(c, "LogCategories/Category", "name")?
                    .to_owned();
                md.log_categories.push(LogCategory {
                    name,
                    description: Self::string(c, "description"),
                });
            }
        }
        if let Some(de) = root.child("DefaultExperiment") {
            let s = "DefaultExperiment";
            md.default_experiment = Some(DefaultExperiment {
                start_time: self.opt_f64(de, s, "startTime")?,
                stop_time: self.opt_f64(de, s, "stopTime")?,
                tolerance: self.opt_f64(de, s, "tolerance")?,
                step_size: self.opt_f64(de, s, "stepSize")?,
            });
        }
        for vars in root.children_named("ModelVariables") {
            for sv in vars.children_named("ScalarVariable") {
                let index = md.model_variables.len() + 1;
                md.model_variables.push(self.scalar_variable(sv, index)?);
            }
        }
        if let Some(ms) = root.child("ModelStructure") {
            md.model_structure = self.model_structure(ms)?;
        }
        Ok(md)
    }

    fn co_simulation(&self, cs: &Element) -> Result<CoSimulation, ParseError> {
        let s = "CoSimulation";
        Ok(CoSimulation {
            model_identifier: self.required(cs, s, "modelIdentifier")?.to_owned(),
            needs_execution_tool: self.flag(cs, s, "needsExecutionTool")?,
            can_handle_variable_communication_step_size: self.flag(
                cs,
                s,
                "canHandleVariableCommunicationStepSize",
            )?,
            can_interpolate_inputs: self.flag(cs, s, "canInterpolateInputs")?,
            max_output_derivative_order: self
                .opt_u32(cs, s, "maxOutputDerivativeOrder")?
                .unwrap_or(0),
            // Sic: the FMI 2.0 schema spells it "Asynchronuously".
            can_run_asynchronuously: self.flag(cs, s, "canRunAsynchronuously")?,
            can_be_instantiated_only_once_per_process: self.flag(
                cs,
                s,
                "canBeInstantiatedOnlyOncePerProcess",
            )?,
            can_not_use_memory_management_functions: self.flag(
                cs,
                s,
                "canNotUseMemoryManagementFunctions",
            )?,
            can_get_and_set_fmu_state: self.flag(cs, s, "canGetAndSetFMUstate")?,
            can_serialize_fmu_state: self.flag(cs, s, "canSerializeFMUstate")?,
            provides_directional_derivative: self.flag(cs, s, "providesDirectionalDerivative")?,
        })
    }

    fn unit(&self, el: &Element) -> Result<Unit, ParseError> {
        let name = self
            .required(el, "UnitDefinitions/Unit", "name")?
            .to_owned();
        let s: Subject = format!("Unit \"{name}\"");
        let base_unit = match el.child("BaseUnit") {
            None => None,
            Some(b) => {
                let s = format!("BaseUnit of {s}");
                let exp = |attr| Ok::<_, ParseError>(self.opt_i32(b, &s, attr)?.unwrap_or(0));
                Some(BaseUnit {
                    kg: exp("kg")?,
                    m: exp("m")?,
                    s: exp("s")?,
                    a: exp("A")?,
                    k: exp("K")?,
                    mol: exp("mol")?,
                    cd: exp("cd")?,
                    rad: exp("rad")?,
                    factor: self.opt_f64(b, &s, "factor")?.unwrap_or(1.0),
                    offset: self.opt_f64(b, &s, "offset")?.unwrap_or(0.0),
                })
            }
        };
        let mut display_units = Vec::new();
        for d in el.children_named("DisplayUnit") {
            let dname = self
                .required(d, &format!("DisplayUnit of {s}"), "name")?
                .to_owned();
            let ds = format!("DisplayUnit \"{dname}\" of {s}");
            display_units.push(DisplayUnit {
                factor: self.opt_f64(d, &ds, "factor")?.unwrap_or(1.0),
                offset: self.opt_f64(d, &ds, "offset")?.unwrap_or(0.0),
                name: dname,
            });
        }
        Ok(Unit {
            name,
            base_unit,
            display_units,
        })
    }

    fn real_attributes(&self, el: &Element, s: &str) -> Result<RealAttributes, ParseError> {
        Ok(RealAttributes {
            quantity: Self::string(el, "quantity"),
            unit: Self::string(el, "unit"),
            display_unit: Self::string(el, "displayUnit"),
            relative_quantity: self.flag(el, s, "relativeQuantity")?,
            min: self.opt_f64(el, s, "min")?,
            max: self.opt_f64(el, s, "max")?,
            nominal: self.opt_f64(el, s, "nominal")?,
            unbounded: self.flag(el, s, "unbounded")?,
        })
    }

    fn integer_attributes(&self, el: &Element, s: &str) -> Result<IntegerAttributes, ParseError> {
        Ok(IntegerAttributes {
            quantity: Self::string(el, "quantity"),
            min: self.opt_i32(el, s, "min")?,
            max: self.opt_i32(el, s, "max")?,
        })
    }

    fn simple_type(&self, el: &Element) -> Result<SimpleType, ParseError> {
        let name = self
            .required(el, "TypeDefinitions/SimpleType", "name")?
            .to_owned();
        let s: Subject = format!("SimpleType \"{name}\"");
        let Some(t) = el.children.iter().find(|c| is_type_element(&c.name)) else {
            return Err(self.error(
                el,
                &s,
                "no type element (Real, Integer, Boolean, String or Enumeration)",
            ));
        };
        let kind = match t.name.as_str() {
            "Real" => TypeKind::Real(self.real_attributes(t, &s)?),
            "Integer" => TypeKind::Integer(self.integer_attributes(t, &s)?),
            "Boolean" => TypeKind::Boolean,
            "String" => TypeKind::String,
            _ => {
                let mut items = Vec::new();
                for item in t.children_named("Item") {
                    let iname = self
                        .required(item, &format!("Item of {s}"), "name")?
                        .to_owned();
                    let is = format!("Item \"{iname}\" of {s}");
                    let value = self.opt_i32(item, &is, "value")?.ok_or_else(|| {
                        self.error(item, &is, "missing required attribute \"value\"")
                    })?;
                    items.push(EnumItem {
                        name: iname,
                        value,
                        description: Self::string(item, "description"),
                    });
                }
                TypeKind::Enumeration {
                    quantity: Self::string(t, "quantity"),
                    items,
                }
            }
        };
        Ok(SimpleType {
            name,
            description: Self::string(el, "description"),
            kind,
        })
    }

    fn scalar_variable(&self, el: &Element, index: usize) -> Result<ScalarVariable, ParseError> {
        let name = self
            .required(el, &format!("ScalarVariable (index {index})"), "name")?
            .to_owned();
        let s: Subject = format!("ScalarVariable \"{name}\"");
        let value_reference = self
            .opt_u32(el, &s, "valueReference")?
            .ok_or_else(|| self.error(el, &s, "missing required attribute \"valueReference\""))?;
        let causality = self
            .opt(el, &s, "causality", "causality", Causality::from_fmi)?
            .unwrap_or_default();
        let variability = self
            .opt(el, &s, "variability", "variability", Variability::from_fmi)?
            .unwrap_or_default();
        let initial = self.opt(el, &s, "initial", "initial", Initial::from_fmi)?;
        let can_handle_multiple_set_per_time_instant =
            self.opt_bool(el, &s, "canHandleMultipleSetPerTimeInstant")?;

        let Some(t) = el.children.iter().find(|c| is_type_element(&c.name)) else {
            return Err(self.error(
                el,
                &s,
                "no type element (Real, Integer, Boolean, String or Enumeration)",
            ));
        };
        let declared_type = Self::string(t, "declaredType");
        let var_type = match t.name.as_str() {
            "Real" => VariableType::Real {
                attrs: self.real_attributes(t, &s)?,
                declared_type,
                start: self.opt_f64(t, &s, "start")?,
                derivative: self.opt_u32(t, &s, "derivative")?,
                reinit: self.flag(t, &s, "reinit")?,
            },
            "Integer" => VariableType::Integer {
                attrs: self.integer_attributes(t, &s)?,
                declared_type,
                start: self.opt_i32(t, &s, "start")?,
            },
            "Boolean" => VariableType::Boolean {
                declared_type,
                start: self.opt_bool(t, &s, "start")?,
            },
            "String" => VariableType::String {
                declared_type,
                start: Self::string(t, "start"),
            },
            _ => VariableType::Enumeration {
                declared_type: declared_type.ok_or_else(|| {
                    self.error(
                        t,
                        &s,
                        "missing required attribute \"declaredType\" of <Enumeration>",
                    )
                })?,
                quantity: Self::string(t, "quantity"),
                min: self.opt_i32(t, &s, "min")?,
                max: self.opt_i32(t, &s, "max")?,
                start: self.opt_i32(t, &s, "start")?,
            },
        };
        Ok(ScalarVariable {
            name,
            value_reference,
            description: Self::string(el, "description"),
            causality,
            variability,
            initial,
            can_handle_multiple_set_per_time_instant,
            var_type,
        })
    }

    fn model_structure(&self, el: &Element) -> Result<ModelStructure, ParseError> {
        let list = |name: &str| -> Result<Vec<Unknown>, ParseError> {
            let mut out = Vec::new();
            for group in el.children_named(name) {
                for u in group.children_named("Unknown") {
                    out.push(self.unknown(u, &format!("ModelStructure/{name}/Unknown"))?);
                }
            }
            Ok(out)
        };
        Ok(ModelStructure {
            outputs: list("Outputs")?,
            derivatives: list("Derivatives")?,
            initial_unknowns: list("InitialUnknowns")?,
        })
    }

    fn unknown(&self, el: &Element, s: &str) -> Result<Unknown, ParseError> {
        let index = self
            .opt_u32(el, s, "index")?
            .ok_or_else(|| self.error(el, s, "missing required attribute \"index\""))?;
        let dependencies = self.opt(el, s, "dependencies", "list of variable indices", |raw| {
            raw.split_whitespace()
                .map(|t| t.parse::<u32>().ok())
                .collect::<Option<Vec<u32>>>()
        })?;
        let dependencies_kind = el
            .attr("dependenciesKind")
            .map(|raw| raw.split_whitespace().map(str::to_owned).collect());
        Ok(Unknown {
            index,
            dependencies,
            dependencies_kind,
        })
    }
}

fn is_type_element(name: &str) -> bool {
    matches!(
        name,
        "Real" | "Integer" | "Boolean" | "String" | "Enumeration"
    )
}

/// xs:double: decimal or scientific notation, plus "INF", "-INF" and "NaN" (which Rust's
/// parser also accepts, case-insensitively). Surrounding whitespace is collapsed by XSD.
fn parse_f64(s: &str) -> Option<f64> {
    s.trim().parse().ok()
}

/// xs:boolean: "true", "false", "1", "0".
fn parse_bool(s: &str) -> Option<bool> {
    match s.trim() {
        "true" | "1" => Some(true),
        "false" | "0" => Some(false),
        _ => None,
    }
}
