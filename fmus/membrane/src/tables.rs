//! Precomputed tables of the physical model (Section 5-5-3: "the results are precomputed ...
//! later the precomputed values are interpolated").
//!
//! The tables hold the dimensionless mechanics only, so one set serves every actuator size,
//! thickness and modulus; Boyle's law (closed system, Eq. 5-12) is composed with them at run time
//! by a one-dimensional Newton solve. Contents:
//! * free inflation over eta = delta / R in \[eta_min, eta_max\]: p / eta^3 and v / eta, which are
//!   smooth and finite as eta -> 0 (p ~ eta^3, v ~ eta, Foppl-Hencky), plus the limit point;
//! * constrained inflation (one contact model) over (ln D, a), D = plate distance / R,
//!   a = contact radius / R: ln p and v. ln D makes the D^3 growth of the touch pressure linear
//!   and ln p keeps relative accuracy where p grows by decades as the contact edge nears the clamp.
//!   The row a = 0 is free inflation with delta = D (first touch). For no-slip contact each D row
//!   is one inflation at a fixed plate (the thesis' iteration path), integrated by RK4 in a;
//!   with it K = k_t / (E h0), the stuck patch's tangential stiffness, from the same solutions
//!   ([`crate::tangential::mode1_stiffness`]; 0 for frictionless contact, whose patch slides).

use serde::{Deserialize, Serialize};

use crate::error::MembraneError;
use crate::interp::{Bicubic, Cubic1, PairRow};
use crate::physical::{self, Contact};

/// Grid of the tables. Defaults cover gaps 5-15 mm for membranes of radius 20-60 mm with room to
/// spare: D/R in \[0.05, 0.8\], a/R in \[0, 1\].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableSpec {
    /// Smallest plate distance D/R.
    pub depth_min: f64,
    /// Largest plate distance D/R.
    pub depth_max: f64,
    /// Number of nodes in ln D.
    pub n_depth: usize,
    /// Largest contact radius a/R (the grid starts at 0).
    pub radius_max: f64,
    /// Number of nodes in a.
    pub n_radius: usize,
    /// Smallest tabulated free deflection eta (cubic extrapolation below).
    pub eta_min: f64,
    /// Largest tabulated free deflection eta (must exceed the limit point, ~1.17).
    pub eta_max: f64,
    /// Number of free-inflation nodes.
    pub n_eta: usize,
    /// RK4 steps per a-interval for the no-slip rho*(a) integration.
    pub substeps: usize,
}

impl Default for TableSpec {
    fn default() -> Self {
        Self {
            depth_min: 0.05,
            depth_max: 0.8,
            n_depth: 41,
            radius_max: 1.0,
            n_radius: 41,
            eta_min: 0.005,
            eta_max: 1.3,
            n_eta: 260,
            substeps: 1,
        }
    }
}

impl TableSpec {
    /// A coarse grid over D/R in \[0.1, 0.5\] (the 5-15 mm gaps of a side actuator are
    /// 0.13-0.38; the 10 mm working gaps of the Table 5-7 designs 0.25 side, 0.17 back), cheap
    /// to generate in an unoptimised build.
    pub fn coarse() -> Self {
        Self {
            depth_min: 0.1,
            depth_max: 0.5,
            n_depth: 9,
            radius_max: 1.0,
            n_radius: 11,
            eta_min: 0.005,
            eta_max: 1.3,
            n_eta: 40,
            substeps: 1,
        }
    }

    /// The grid of the tests that need the physical tables: [`TableSpec::default`] in an
    /// optimised build, [`TableSpec::coarse`] in a debug build (where the default grid takes
    /// minutes to generate).
    pub fn for_tests() -> Self {
        if cfg!(debug_assertions) {
            Self::coarse()
        } else {
            Self::default()
        }
    }
}

/// Free inflation (physical model) as interpolants in eta.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FreeTable {
    /// p / eta^3 over eta.
    pub(crate) p_over_eta3: Cubic1,
    /// v / eta over eta.
    pub(crate) v_over_eta: Cubic1,
    /// Deflection of the limit point.
    pub eta_limit: f64,
    /// Pressure of the limit point P R / (E h0).
    pub p_limit: f64,
}

impl FreeTable {
    /// `(p, dp/deta, v, dv/deta)` at deflection eta (eta >= 0).
    pub fn eval(&self, eta: f64) -> (f64, f64, f64, f64) {
        let (f, df) = self.p_over_eta3.eval(eta);
        let (g, dg) = self.v_over_eta.eval(eta);
        let e3 = eta * eta * eta;
        (f * e3, df * e3 + 3.0 * f * eta * eta, g * eta, dg * eta + g)
    }
}

/// Constrained inflation (one contact model) as interpolants over (ln D, a).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactTable {
    /// Contact model the table was generated for.
    pub contact: Contact,
    pub(crate) ln_p: Bicubic,
    pub(crate) v: Bicubic,
    /// K = k_t / (E h0) of a stuck patch over (ln D, a) (zero at a = 0 and for frictionless
    /// contact).
    pub(crate) kt: Bicubic,
}

/// Value and derivatives of the contact mechanics at one (D, a).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactPoint {
    /// Pressure P R / (E h0).
    pub p: f64,
    /// dp/dD at fixed a.
    pub p_d: f64,
    /// dp/da at fixed D.
    pub p_a: f64,
    /// Volume / R^3.
    pub v: f64,
    /// dv/dD at fixed a.
    pub v_d: f64,
    /// dv/da at fixed D.
    pub v_a: f64,
}

impl ContactTable {
    /// Range of plate distances D/R covered.
    pub fn depth_range(&self) -> (f64, f64) {
        let ((l0, l1), _) = self.ln_p.extent();
        (l0.exp(), l1.exp())
    }
    /// Range of contact radii a/R covered.
    pub fn radius_range(&self) -> (f64, f64) {
        self.ln_p.extent().1
    }
    /// Interpolated mechanics at plate distance D/R and contact radius a/R.
    pub fn eval(&self, depth: f64, a: f64) -> ContactPoint {
        self.at_depth(depth).eval(a)
    }

    /// K = k_t / (E h0) of a stuck contact patch at plate distance D/R and contact radius a/R
    /// ([`crate::tangential::mode1_stiffness`] interpolated), the coordinates clamped to the
    /// table and the value to K >= 0.
    pub fn tangential(&self, depth: f64, a: f64) -> f64 {
        let ((l0, l1), (a0, a1)) = self.kt.extent();
        let ln_depth = if depth > 0.0 { depth.ln() } else { l0 };
        let k = self.kt.eval(ln_depth.clamp(l0, l1), a.clamp(a0, a1)).0;
        if k.is_finite() {
            k.max(0.0)
        } else {
            0.0
        }
    }

    /// The table at one plate distance D/R, for many contact radii (the contact solve at a
    /// fixed plate): ln D and its grid cell are found once.
    pub fn at_depth(&self, depth: f64) -> ContactRow<'_> {
        self.row(depth, depth.ln())
    }

    /// [`ContactTable::at_depth`] if D/R lies in [`ContactTable::depth_range`], else `None`
    /// (also for a NaN or non-positive D/R). The test is made on ln D, the grid's own
    /// coordinate: one logarithm, where the range in D costs two exponentials.
    pub fn at_depth_in_range(&self, depth: f64) -> Option<ContactRow<'_>> {
        let ((l0, l1), _) = self.ln_p.extent();
        let ln_depth = depth.ln();
        (l0..=l1)
            .contains(&ln_depth)
            .then(|| self.row(depth, ln_depth))
    }

    fn row(&self, depth: f64, ln_depth: f64) -> ContactRow<'_> {
        ContactRow {
            row: PairRow::new(&self.ln_p, &self.v, ln_depth),
            depth,
        }
    }
}

/// [`ContactTable`] at a fixed plate distance; [`ContactRow::eval`] equals
/// [`ContactTable::eval`] at that distance bit for bit.
#[derive(Debug, Clone, Copy)]
pub struct ContactRow<'a> {
    row: PairRow<'a>,
    depth: f64,
}

impl ContactRow<'_> {
    /// Interpolated mechanics at contact radius a/R.
    pub fn eval(&self, a: f64) -> ContactPoint {
        let [(lp, lp_l, lp_a), (v, v_l, v_a)] = self.row.eval(a);
        let depth = self.depth;
        let p = lp.exp();
        ContactPoint {
            p,
            p_d: p * lp_l / depth,
            p_a: p * lp_a,
            v,
            v_d: v_l / depth,
            v_a,
        }
    }

    /// `(p, dp/da, v, dv/da)` at contact radius a/R: [`ContactRow::eval`] without the
    /// D-derivatives (the same values, bit for bit), for Newton solves in `a`.
    pub fn eval_radius(&self, a: f64) -> (f64, f64, f64, f64) {
        let [(lp, lp_a), (v, v_a)] = self.row.eval_y(a);
        let p = lp.exp();
        (p, p * lp_a, v, v_a)
    }
}

/// Free-inflation table plus one contact table: everything the physical actuator needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MechanicsTables {
    /// Free inflation.
    pub free: FreeTable,
    /// Constrained inflation.
    pub contact: ContactTable,
    /// Grid used.
    pub spec: TableSpec,
}

/// Limit point of physical free inflation (Section 5-5-4): maximum of p(eta), found by golden
/// section search on direct solves. Returns `(eta_limit, p_limit)`.
pub fn physical_limit_point() -> Result<(f64, f64), MembraneError> {
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut lo, mut hi) = (0.9, 1.45);
    let mut guess = None;
    let mut p_at = |eta: f64| -> Result<f64, MembraneError> {
        let prof = match guess {
            Some(g) => physical::free_inflation_from(eta, g)?,
            None => physical::free_inflation(eta)?,
        };
        guess = Some((prof.stretch, prof.p));
        Ok(prof.p)
    };
    let mut x1 = hi - g * (hi - lo);
    let mut x2 = lo + g * (hi - lo);
    let mut f1 = p_at(x1)?;
    let mut f2 = p_at(x2)?;
    while hi - lo > 1e-7 {
        if f1 > f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - g * (hi - lo);
            f1 = p_at(x1)?;
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + g * (hi - lo);
            f2 = p_at(x2)?;
        }
    }
    let eta = 0.5 * (lo + hi);
    Ok((eta, p_at(eta)?))
}

impl MechanicsTables {
    /// Solve the physical model on the grid of `spec` for the contact model `contact`.
    /// Used at FMU packaging time; see [`crate::table_file`] to store the result.
    pub fn generate(contact: Contact, spec: &TableSpec) -> Result<Self, MembraneError> {
        if spec.n_depth < 5 || spec.n_radius < 5 || spec.n_eta < 5 {
            return Err(MembraneError::InvalidParameter {
                name: "table size",
                value: spec.n_depth.min(spec.n_radius).min(spec.n_eta) as f64,
                reason: "every table axis needs at least 5 nodes",
            });
        }
        crate::error::positive("depth_min", spec.depth_min)?;
        crate::error::positive("radius_max", spec.radius_max)?;
        crate::error::positive("eta_min", spec.eta_min)?;
        // Free inflation by continuation in eta.
        let h_eta = (spec.eta_max - spec.eta_min) / (spec.n_eta - 1) as f64;
        let mut f = Vec::with_capacity(spec.n_eta);
        let mut g = Vec::with_capacity(spec.n_eta);
        let mut guess = None;
        for i in 0..spec.n_eta {
            let eta = spec.eta_min + h_eta * i as f64;
            let prof = match guess {
                Some(gs) => physical::free_inflation_from(eta, gs)?,
                None => physical::free_inflation(eta)?,
            };
            guess = Some((prof.stretch, prof.p));
            f.push(prof.p / eta.powi(3));
            g.push(prof.volume() / eta);
        }
        let (eta_limit, p_limit) = physical_limit_point()?;
        let free = FreeTable {
            p_over_eta3: Cubic1::new(spec.eta_min, h_eta, f),
            v_over_eta: Cubic1::new(spec.eta_min, h_eta, g),
            eta_limit,
            p_limit,
        };
        // Constrained inflation, one D row at a time.
        let l0 = spec.depth_min.ln();
        let hl = (spec.depth_max.ln() - l0) / (spec.n_depth - 1) as f64;
        let ha = spec.radius_max / (spec.n_radius - 1) as f64;
        let radii: Vec<f64> = (0..spec.n_radius).map(|j| ha * j as f64).collect();
        let mut ln_p = Vec::with_capacity(spec.n_depth * spec.n_radius);
        let mut v = Vec::with_capacity(spec.n_depth * spec.n_radius);
        let mut kt = Vec::with_capacity(spec.n_depth * spec.n_radius);
        for i in 0..spec.n_depth {
            let depth = (l0 + hl * i as f64).exp();
            let row = physical::contact_path(contact, depth, &radii, spec.substeps)?;
            for prof in row {
                ln_p.push(prof.p.ln());
                v.push(prof.volume());
                kt.push(match contact {
                    Contact::NoSlip => crate::tangential::mode1_stiffness(&prof)?,
                    Contact::Frictionless => 0.0,
                });
            }
        }
        let contact_table = ContactTable {
            contact,
            ln_p: Bicubic::new(l0, hl, spec.n_depth, 0.0, ha, spec.n_radius, ln_p),
            v: Bicubic::new(l0, hl, spec.n_depth, 0.0, ha, spec.n_radius, v),
            kt: Bicubic::new(l0, hl, spec.n_depth, 0.0, ha, spec.n_radius, kt),
        };
        Ok(Self {
            free,
            contact: contact_table,
            spec: spec.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_checked_rows_are_the_rows_inside_the_table() {
        // A small table (no physics needed: the rows are read, not solved): at_depth_in_range
        // gives the row of at_depth (same numbers) inside depth_range and nothing outside it,
        // nor for D <= 0 or NaN.
        let (l0, hl, nd, na) = (0.1f64.ln(), 0.2, 6, 7);
        let f: Vec<f64> = (0..nd * na).map(|k| (k as f64 * 0.37).sin()).collect();
        let table = ContactTable {
            contact: Contact::NoSlip,
            ln_p: Bicubic::new(l0, hl, nd, 0.0, 0.15, na, f.clone()),
            v: Bicubic::new(
                l0,
                hl,
                nd,
                0.0,
                0.15,
                na,
                f.iter().map(|v| 2.0 * v).collect(),
            ),
            kt: Bicubic::new(l0, hl, nd, 0.0, 0.15, na, f.clone()),
        };
        let (lo, hi) = table.depth_range();
        for d in [lo * (1.0 + 1e-12), 0.13, 0.2, 0.25, hi * (1.0 - 1e-12)] {
            let row = table.at_depth_in_range(d).expect("inside");
            for a in [0.0, 0.3, 0.71] {
                assert_eq!(row.eval(a), table.at_depth(d).eval(a));
                let c = row.eval(a);
                assert_eq!(row.eval_radius(a), (c.p, c.p_a, c.v, c.v_a));
            }
        }
        for d in [lo * (1.0 - 1e-9), hi * (1.0 + 1e-9), 0.0, -0.1, f64::NAN] {
            assert!(table.at_depth_in_range(d).is_none(), "{d}");
        }
    }

    #[test]
    fn physical_free_inflation_limit_point() {
        // Issue acceptance item: the limit point of free inflation lies at
        // P R/(E h0) = 0.626 +- 0.002 and delta/R = 1.17 +- 0.01 (Section 5-5-4; the thesis'
        // Eq. 5-27 gives 0.63).
        let (eta, p) = physical_limit_point().unwrap();
        assert!((p - 0.626).abs() < 0.002, "p_limit = {p}");
        assert!((eta - 1.17).abs() < 0.01, "eta_limit = {eta}");
    }
}
