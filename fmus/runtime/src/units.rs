//! The units cradle FMUs may use, with their SI base-unit exponents and display units.
//!
//! A variable names its unit (always SI, e.g. `rad`) and optionally a display unit (e.g.
//! `deg`); [`crate::describe`] writes a `UnitDefinitions` entry for every unit that at least
//! one variable uses, with only the display units that are used. FMI 2.0 convention:
//! `value_display = factor * value_unit + offset`.

use std::f64::consts::PI;

/// Exponents of the SI base units (FMI 2.0 `BaseUnit`), all zero by default.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Exponents {
    pub kg: i32,
    pub m: i32,
    pub s: i32,
    pub a: i32,
    pub k: i32,
    pub mol: i32,
    pub cd: i32,
    pub rad: i32,
}

const fn e(kg: i32, m: i32, s: i32, rad: i32) -> Exponents {
    Exponents {
        kg,
        m,
        s,
        a: 0,
        k: 0,
        mol: 0,
        cd: 0,
        rad,
    }
}

/// A display unit: `value_display = factor * value_unit + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Display {
    pub name: &'static str,
    pub factor: f64,
    pub offset: f64,
}

const fn d(name: &'static str, factor: f64) -> Display {
    Display {
        name,
        factor,
        offset: 0.0,
    }
}

/// One known unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnitDef {
    pub name: &'static str,
    pub base: Exponents,
    pub displays: &'static [Display],
}

const DEG: f64 = 180.0 / PI;

/// Every unit a variable may name. Add a row here rather than writing a non-SI unit.
pub const KNOWN: &[UnitDef] = &[
    UnitDef {
        name: "1",
        base: e(0, 0, 0, 0),
        displays: &[d("%", 100.0)],
    },
    UnitDef {
        name: "rad",
        base: e(0, 0, 0, 1),
        displays: &[d("deg", DEG)],
    },
    UnitDef {
        name: "rad2",
        base: e(0, 0, 0, 2),
        displays: &[d("deg2", DEG * DEG)],
    },
    UnitDef {
        name: "rad/s",
        base: e(0, 0, -1, 1),
        displays: &[d("deg/s", DEG)],
    },
    UnitDef {
        name: "rad/s2",
        base: e(0, 0, -2, 1),
        displays: &[d("deg/s2", DEG)],
    },
    UnitDef {
        name: "m",
        base: e(0, 1, 0, 0),
        displays: &[d("mm", 1e3), d("cm", 1e2)],
    },
    UnitDef {
        name: "m2",
        base: e(0, 2, 0, 0),
        displays: &[d("mm2", 1e6), d("cm2", 1e4)],
    },
    UnitDef {
        name: "m3",
        base: e(0, 3, 0, 0),
        displays: &[d("mL", 1e6), d("L", 1e3)],
    },
    UnitDef {
        name: "1/m",
        base: e(0, -1, 0, 0),
        displays: &[],
    },
    UnitDef {
        name: "m/s",
        base: e(0, 1, -1, 0),
        displays: &[d("mm/s", 1e3)],
    },
    UnitDef {
        name: "m/s2",
        base: e(0, 1, -2, 0),
        displays: &[],
    },
    UnitDef {
        name: "m3/s",
        base: e(0, 3, -1, 0),
        displays: &[d("mL/s", 1e6)],
    },
    UnitDef {
        name: "s",
        base: e(0, 0, 1, 0),
        displays: &[d("ms", 1e3)],
    },
    UnitDef {
        name: "1/s",
        base: e(0, 0, -1, 0),
        displays: &[],
    },
    UnitDef {
        name: "Hz",
        base: e(0, 0, -1, 0),
        displays: &[],
    },
    UnitDef {
        name: "kg",
        base: e(1, 0, 0, 0),
        displays: &[d("g", 1e3)],
    },
    UnitDef {
        name: "kg/m3",
        base: e(1, -3, 0, 0),
        displays: &[],
    },
    UnitDef {
        name: "kg.m2",
        base: e(1, 2, 0, 0),
        displays: &[],
    },
    UnitDef {
        name: "N",
        base: e(1, 1, -2, 0),
        displays: &[d("kN", 1e-3)],
    },
    UnitDef {
        name: "N/m",
        base: e(1, 0, -2, 0),
        displays: &[d("kN/m", 1e-3), d("N/mm", 1e-3)],
    },
    UnitDef {
        name: "N.s/m",
        base: e(1, 0, -1, 0),
        displays: &[],
    },
    UnitDef {
        name: "N.m",
        base: e(1, 2, -2, 0),
        displays: &[],
    },
    UnitDef {
        name: "N.m/rad",
        base: e(1, 2, -2, -1),
        displays: &[d("N.m/deg", 1.0 / DEG)],
    },
    UnitDef {
        name: "Pa",
        base: e(1, -1, -2, 0),
        displays: &[d("kPa", 1e-3), d("mbar", 1e-2)],
    },
    UnitDef {
        name: "Pa/m3",
        base: e(1, -4, -2, 0),
        displays: &[d("kPa/mL", 1e-9)],
    },
    UnitDef {
        name: "m3/Pa",
        base: e(-1, 4, 2, 0),
        displays: &[d("mL/kPa", 1e9)],
    },
    UnitDef {
        name: "J",
        base: e(1, 2, -2, 0),
        displays: &[],
    },
    UnitDef {
        name: "W",
        base: e(1, 2, -3, 0),
        displays: &[],
    },
    UnitDef {
        name: "Gy",
        base: e(0, 2, -2, 0),
        displays: &[d("mGy", 1e3), d("cGy", 1e2)],
    },
    UnitDef {
        name: "Gy/s",
        base: e(0, 2, -3, 0),
        displays: &[d("mGy/s", 1e3)],
    },
];

/// The row for `name`, if it is known.
pub fn find(name: &str) -> Option<&'static UnitDef> {
    KNOWN.iter().find(|u| u.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_display_names_unique_per_unit() {
        for (i, u) in KNOWN.iter().enumerate() {
            assert!(
                KNOWN[i + 1..].iter().all(|o| o.name != u.name),
                "duplicate unit {}",
                u.name
            );
            for (j, dsp) in u.displays.iter().enumerate() {
                assert!(
                    u.displays[j + 1..].iter().all(|o| o.name != dsp.name),
                    "{}: duplicate {}",
                    u.name,
                    dsp.name
                );
            }
        }
    }

    #[test]
    fn display_factors_match_their_definitions() {
        // 1 deg = pi/180 rad, so 1 rad displays as 180/pi deg (definition of the degree).
        assert_eq!(find("rad").unwrap().displays[0].factor, 180.0 / PI);
        // 1 m = 1000 mm; 1 m3 = 1e6 mL; 1 Pa = 1e-3 kPa; 1 Gy = 1000 mGy (SI prefixes).
        assert_eq!(find("m").unwrap().displays[0].factor, 1000.0);
        assert_eq!(find("m3").unwrap().displays[0].factor, 1e6);
        assert_eq!(find("Pa").unwrap().displays[0].factor, 1e-3);
        assert_eq!(find("N/m").unwrap().displays[0].factor, 1e-3);
        assert_eq!(find("Gy").unwrap().displays[0].factor, 1e3);
    }

    #[test]
    fn base_exponents_are_consistent_with_newton() {
        // N = kg.m/s2 (SI definition); Pa = N/m2; N.m = N times m; Gy = J/kg = m2/s2.
        let n = find("N").unwrap().base;
        assert_eq!((n.kg, n.m, n.s), (1, 1, -2));
        let pa = find("Pa").unwrap().base;
        assert_eq!((pa.kg, pa.m, pa.s), (n.kg, n.m - 2, n.s));
        let nm = find("N.m").unwrap().base;
        assert_eq!((nm.kg, nm.m, nm.s), (n.kg, n.m + 1, n.s));
        let gy = find("Gy").unwrap().base;
        assert_eq!((gy.kg, gy.m, gy.s), (0, 2, -2));
    }
}
