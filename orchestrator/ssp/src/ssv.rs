//! Writing SSP parameter sets (`.ssv`, SSP 1.0 section 6).

use crate::archive::attr;
use crate::ParameterValue;

/// One `ssv:ParameterSet` named `name`, of `parameters`: each a system-level name
/// (`component.variable`) and its value.
pub fn parameter_set(name: &str, parameters: &[(String, ParameterValue)]) -> String {
    let mut out = String::new();
    out.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    out.push_str(&format!(
        "<ssv:ParameterSet xmlns:ssv=\"{}\" version=\"1.0\" name=\"{}\">\n  <ssv:Parameters>\n",
        crate::NS_SSV,
        attr(name)
    ));
    for (p, v) in parameters {
        let value = match v {
            ParameterValue::Real { value, unit: None } => {
                format!(
                    "<ssv:Real value=\"{}\"/>",
                    fmi_import::csvio::py_repr(*value)
                )
            }
            ParameterValue::Real {
                value,
                unit: Some(u),
            } => format!(
                "<ssv:Real value=\"{}\" unit=\"{}\"/>",
                fmi_import::csvio::py_repr(*value),
                attr(u)
            ),
            ParameterValue::Integer(v) => format!("<ssv:Integer value=\"{v}\"/>"),
            ParameterValue::Boolean(v) => format!("<ssv:Boolean value=\"{v}\"/>"),
            ParameterValue::String(v) => format!("<ssv:String value=\"{}\"/>", attr(v)),
        };
        out.push_str(&format!(
            "    <ssv:Parameter name=\"{}\">{value}</ssv:Parameter>\n",
            attr(p)
        ));
    }
    out.push_str("  </ssv:Parameters>\n</ssv:ParameterSet>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_parameter_set_names_each_parameter_by_component_and_variable() {
        let text = parameter_set(
            "row <1>",
            &[
                (
                    "controller.f_max".into(),
                    ParameterValue::Real {
                        value: 40.0,
                        unit: None,
                    },
                ),
                ("anatomy.rois".into(), ParameterValue::Integer(9)),
                ("controller.observer".into(), ParameterValue::Boolean(true)),
                (
                    "anatomy.surface".into(),
                    ParameterValue::String("a&b.stl".into()),
                ),
            ],
        );
        assert!(text.contains("name=\"row &lt;1&gt;\""));
        assert!(text.contains(
            "<ssv:Parameter name=\"controller.f_max\"><ssv:Real value=\"40.0\"/></ssv:Parameter>"
        ));
        assert!(text.contains("<ssv:Parameter name=\"anatomy.rois\"><ssv:Integer value=\"9\"/>"));
        assert!(text.contains("<ssv:Boolean value=\"true\"/>"));
        assert!(text.contains("<ssv:String value=\"a&amp;b.stl\"/>"));
    }
}
