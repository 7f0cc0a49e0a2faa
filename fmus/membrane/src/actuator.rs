//! The actuator: a membrane model composed with the closed pneumatic system (Section 5-5-1).
//!
//! Data flow of one evaluation `state(u, x)`:
//! 1. free inflation: find eta = delta(u)/R on the stable branch (0, eta_limit] where the
//!    membrane pressure of the model equals Boyle's pressure of the closed system (Eq. 5-12).
//!    This depends on u (and the air charge) only: [`Actuator::at_input`] does it once and
//!    returns an [`InflatedMembrane`] that runs steps 2-4 for any x;
//! 2. contact: the plate sits at D = delta(u) - x from the clamp plane. Geometric model: the
//!    free sphere is cut at x (Eqs. 5-16, 5-17). Physical model: find the contact radius a at
//!    which the tabulated pressure p(D, a) equals Boyle's pressure of the tabulated volume v(D, a);
//! 3. force F = P pi a^2 (Eq. 5-13) and stiffness k = dF/dx (Eq. 5-14) from the derivatives of the
//!    interpolants (no finite differences): pressure-change term A dP/dx and area-change term
//!    P dA/dx, with dP/dx and dA/dx the exact total derivatives along the closed system;
//! 4. relief valve (Section 5-4-4): if P exceeds the opening pressure the valve vents air; the
//!    state is then the one at the opening pressure at the same plate position and the reduced
//!    air charge is returned so the caller can carry it on ([`PneumaticActuator`] does).

use std::f64::consts::PI;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::error::{non_negative, unit_interval, MembraneError};
use crate::geometric;
use crate::params::{ActuatorParams, Model};
use crate::physical::Contact;
use crate::pneumatic::{boyle_pressure, boyle_slope, gas_volume_at, total_volume, AIR_DENSITY_ATM};
use crate::tables::{ContactTable, MechanicsTables};

/// Penalty stiffness \[N/m\] of the base plate behind a membrane pressed flat (compression
/// beyond the free deflection delta(u), see [`InflatedMembrane::state_extended`]). No thesis
/// value: the plate is rigid. 1e6 N/m is over ten times the stiffest state the membrane model
/// covers (72.5 kN/m for the side set at u = 0.7 at the coarse test tables' edge D/R = 0.1,
/// printed by the FMU test `plate_closer_than_the_tables_continues_the_edge_state`), so a
/// 20 N load presses 0.02 mm into it, while the anatomy-membrane loop still sees a finite
/// spring.
pub const BASE_PLATE_STIFFNESS: f64 = 1e6;

/// Everything about the actuator at one (u, x), SI units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActuatorState {
    /// Gauge pressure P \[Pa\] (Eq. 5-12).
    pub pressure: f64,
    /// Clamping force F = P A \[N\] (Eq. 5-13).
    pub force: f64,
    /// Stiffness k = dF/dx \[N/m\] (Eq. 5-14).
    pub stiffness: f64,
    /// Pressure-change part of k, A dP/dx \[N/m\].
    pub stiffness_pressure: f64,
    /// Area-change part of k, P dA/dx \[N/m\].
    pub stiffness_area: f64,
    /// Free-inflation deflection delta(u) \[m\].
    pub free_deflection: f64,
    /// Curvature kappa(u) = 1/R0(u) of the free-inflation sphere \[1/m\] (Eq. 5-9); 0 for a
    /// flat membrane.
    pub sphere_curvature: f64,
    /// Contact radius a \[m\].
    pub contact_radius: f64,
    /// Contact area A = pi a^2 \[m^2\].
    pub contact_area: f64,
    /// Compression x \[m\].
    pub compression: f64,
    /// Distance of the contact surface from the clamp plane d = delta(u) - x \[m\].
    pub gap: f64,
    /// Membrane volume V_mem \[m^3\].
    pub membrane_volume: f64,
    /// Total volume V of the closed system \[m^3\] (Eq. 5-11).
    pub total_volume: f64,
    /// Air charge after this evaluation, as volume at atmospheric pressure \[m^3\].
    pub gas_volume: f64,
    /// True when the relief valve is open (pressure held at the opening pressure).
    pub relief_open: bool,
    /// The part of `force` carried by the base plate behind a membrane pressed flat
    /// ([`InflatedMembrane::state_extended`] beyond delta(u)) \[N\]; 0 otherwise. The membrane's
    /// own force, P A (Eq. 5-13), is `force - base_plate_force`.
    pub base_plate_force: f64,
}

impl ActuatorState {
    /// The state at compression `x` of a membrane with free deflection `delta` and sphere
    /// curvature `curvature`, air charge `gas`, before its pressure, contact and volumes are
    /// known (all zero).
    fn unloaded(delta: f64, curvature: f64, x: f64, gas: f64) -> Self {
        ActuatorState {
            pressure: 0.0,
            force: 0.0,
            stiffness: 0.0,
            stiffness_pressure: 0.0,
            stiffness_area: 0.0,
            free_deflection: delta,
            sphere_curvature: curvature,
            contact_radius: 0.0,
            contact_area: 0.0,
            compression: x,
            gap: delta - x,
            membrane_volume: 0.0,
            total_volume: 0.0,
            gas_volume: gas,
            relief_open: false,
            base_plate_force: 0.0,
        }
    }
}

/// A membrane actuator: parameters, model choice and (for the physical models) the tables.
#[derive(Debug, Clone)]
pub struct Actuator {
    params: ActuatorParams,
    model: Model,
    tables: Option<Arc<MechanicsTables>>,
    /// Limit point of the free-inflation curve of the chosen model (eta, p).
    limit: (f64, f64),
    /// eta(u) at the nominal air charge on a u grid: only a Newton starting point.
    eta_guess: Option<crate::interp::Cubic1>,
}

/// Safeguarded Newton on \[lo, hi\] for an increasing function with f(lo) <= 0 <= f(hi),
/// starting at `start` (midpoint if outside the bracket).
fn newton_from(
    mut f: impl FnMut(f64) -> (f64, f64),
    mut lo: f64,
    mut hi: f64,
    start: f64,
    tol: f64,
) -> f64 {
    let mut x = if start > lo && start < hi {
        start
    } else {
        0.5 * (lo + hi)
    };
    for _ in 0..100 {
        let (r, dr) = f(x);
        if r == 0.0 {
            return x;
        }
        if r < 0.0 {
            lo = x;
        } else {
            hi = x;
        }
        let step = -r / dr;
        // Converged on the Newton step itself, before the bracket test: near the root the step
        // can be below half an ulp of x, so x + step == x == lo (or hi) and a bracket test
        // first would throw away a converged iterate for bisection steps that then stop up to
        // `tol` away from the root (noise of ~1e-12 relative in the force, seen by the
        // equilibrium solver as a non-smooth residual).
        if step.abs() < tol {
            return (x + step).clamp(lo, hi);
        }
        let mut next = x + step;
        if !(next > lo && next < hi && next.is_finite()) {
            next = 0.5 * (lo + hi);
        }
        if hi - lo < tol {
            return next;
        }
        x = next;
    }
    x
}

/// [`newton_from`] started at the midpoint.
fn newton_bracketed(f: impl FnMut(f64) -> (f64, f64), lo: f64, hi: f64, tol: f64) -> f64 {
    newton_from(f, lo, hi, 0.5 * (lo + hi), tol)
}

impl Actuator {
    /// Actuator evaluated with the geometric model (no tables needed).
    pub fn geometric(params: ActuatorParams) -> Result<Self, MembraneError> {
        params.validate()?;
        Ok(Self {
            params,
            model: Model::Geometric,
            tables: None,
            limit: geometric::limit_point(),
            eta_guess: None,
        }
        .with_guess())
    }

    /// Tabulate eta(u) at the nominal charge as a Newton starting point (65 nodes in u).
    fn with_guess(mut self) -> Self {
        let n = 65;
        let gas = self.nominal_gas();
        let etas = (0..n)
            .map(|i| {
                self.free_eta(i as f64 / (n - 1) as f64, gas)
                    .unwrap_or(self.limit.0)
            })
            .collect();
        self.eta_guess = Some(crate::interp::Cubic1::new(0.0, 1.0 / (n - 1) as f64, etas));
        self
    }

    /// Actuator evaluated with the physical model; the contact model is the one of the tables.
    pub fn physical(
        params: ActuatorParams,
        tables: Arc<MechanicsTables>,
    ) -> Result<Self, MembraneError> {
        params.validate()?;
        let model = match tables.contact.contact {
            Contact::NoSlip => Model::PhysicalNoSlip,
            Contact::Frictionless => Model::PhysicalFrictionless,
        };
        let limit = (tables.free.eta_limit, tables.free.p_limit);
        Ok(Self {
            params,
            model,
            tables: Some(tables),
            limit,
            eta_guess: None,
        }
        .with_guess())
    }

    /// Parameters.
    pub fn params(&self) -> &ActuatorParams {
        &self.params
    }

    /// Model choice.
    pub fn model(&self) -> Model {
        self.model
    }

    /// The precomputed tables of the physical models (None for the geometric model).
    pub fn tables(&self) -> Option<&MechanicsTables> {
        self.tables.as_deref()
    }

    /// Limit point of free inflation in SI: (deflection \[m\], gauge pressure \[Pa\]).
    pub fn limit_point(&self) -> (f64, f64) {
        (
            self.limit.0 * self.params.radius,
            self.limit.1 * self.params.pressure_scale(),
        )
    }

    /// Nominal air charge: V_atm of Eq. (5-12) (flat membrane at atmospheric pressure).
    pub fn nominal_gas(&self) -> f64 {
        self.params.atmospheric_volume()
    }

    /// Volume outside the membrane (piston and tube) at input u \[m^3\].
    fn rest_volume(&self, u: f64) -> f64 {
        let u_eff = u + self.params.input_offset;
        total_volume(
            0.0,
            u_eff,
            self.params.piston_volume,
            self.params.tube_volume,
        )
    }

    /// Free-inflation curve of the model: (p, dp/deta, v, dv/deta), dimensionless.
    fn free_curve(&self, eta: f64) -> (f64, f64, f64, f64) {
        match &self.tables {
            None => {
                let p = geometric::free_pressure(eta);
                let dp = geometric::free_pressure_slope(eta);
                let v = geometric::free_volume(eta);
                let dv = PI * (3.0 + 3.0 * eta * eta) / 6.0;
                (p, dp, v, dv)
            }
            Some(t) => t.free.eval(eta),
        }
    }

    /// Free deflection eta = delta/R for input u and air charge `gas`, on the stable branch.
    /// Returns 0 (flat) when the air is not above atmospheric pressure at a flat membrane.
    fn free_eta(&self, u: f64, gas: f64) -> Result<f64, MembraneError> {
        let s = self.params.pressure_scale();
        let r3 = self.params.radius.powi(3);
        let rest = self.rest_volume(u);
        if boyle_pressure(gas, rest) <= 0.0 {
            return Ok(0.0);
        }
        let res = |eta: f64| {
            let (p, dp, v, dv) = self.free_curve(eta);
            let vt = rest + v * r3;
            (
                p * s - boyle_pressure(gas, vt),
                dp * s - boyle_slope(gas, vt) * dv * r3,
            )
        };
        let eta_lim = self.limit.0;
        if res(eta_lim).0 < 0.0 {
            return Err(MembraneError::BeyondLimitPoint {
                u,
                eta_limit: eta_lim,
            });
        }
        let start = match &self.eta_guess {
            Some(g) if gas == self.nominal_gas() => g.eval(u).0,
            _ => 0.5 * eta_lim,
        };
        Ok(newton_from(res, 0.0, eta_lim, start, 1e-12))
    }

    /// Free deflection delta(u) \[m\] with the nominal air charge.
    pub fn free_deflection(&self, u: f64) -> Result<f64, MembraneError> {
        unit_interval("u", u)?;
        Ok(self.free_eta(u, self.nominal_gas())? * self.params.radius)
    }

    /// Free-inflation gauge pressure \[Pa\] at input u with the nominal air charge.
    pub fn free_pressure(&self, u: f64) -> Result<f64, MembraneError> {
        unit_interval("u", u)?;
        let eta = self.free_eta(u, self.nominal_gas())?;
        Ok(self.free_curve(eta).0 * self.params.pressure_scale())
    }

    /// The actuator at input u with the nominal air charge: free inflation solved once, then
    /// [`InflatedMembrane::state`] evaluates any compression without re-solving it.
    pub fn at_input(&self, u: f64) -> Result<InflatedMembrane<'_>, MembraneError> {
        self.at_input_with_gas(u, self.nominal_gas())
    }

    /// The actuator at input u with air charge `gas` \[m^3 at P_atm\] (see [`Actuator::at_input`]).
    pub fn at_input_with_gas(
        &self,
        u: f64,
        gas: f64,
    ) -> Result<InflatedMembrane<'_>, MembraneError> {
        unit_interval("u", u)?;
        crate::error::positive("gas volume", gas)?;
        let eta = self.free_eta(u, gas)?;
        Ok(InflatedMembrane {
            actuator: self,
            input: u,
            gas,
            eta,
            rest: self.rest_volume(u),
        })
    }

    /// State at input u and compression x \[m\] with the nominal air charge.
    pub fn state(&self, u: f64, x: f64) -> Result<ActuatorState, MembraneError> {
        self.state_with_gas(u, x, self.nominal_gas())
    }

    /// State at input u and compression x \[m\] with air charge `gas` \[m^3 at P_atm\].
    /// Solves free inflation at u on every call: to evaluate many compressions at one input,
    /// use [`Actuator::at_input_with_gas`] once (same results, bit for bit).
    pub fn state_with_gas(&self, u: f64, x: f64, gas: f64) -> Result<ActuatorState, MembraneError> {
        unit_interval("u", u)?;
        non_negative("x (compression)", x)?;
        self.at_input_with_gas(u, gas)?.state(x)
    }

    /// State at input u with the contact surface at distance `gap` \[m\] from the clamp plane
    /// (no contact if `gap` >= delta(u)); air charge `gas`.
    pub fn state_at_gap(&self, u: f64, gap: f64, gas: f64) -> Result<ActuatorState, MembraneError> {
        unit_interval("u", u)?;
        non_negative("gap", gap)?;
        self.at_input_with_gas(u, gas)?.state_at_gap(gap)
    }

    /// Step 2-4 of the module's data flow at a solved free inflation: `rest` is the volume
    /// outside the membrane at the input, `eta` the free deflection there; `start` a first
    /// guess of the contact radius a/R for the physical models (the cut sphere without one).
    fn evaluate(
        &self,
        rest: f64,
        eta: f64,
        x: f64,
        gas: f64,
        start: Option<f64>,
    ) -> Result<ActuatorState, MembraneError> {
        let prm = &self.params;
        let (rr, s) = (prm.radius, prm.pressure_scale());
        let r3 = rr.powi(3);
        let delta = eta * rr;
        let curvature = geometric::sphere_curvature(eta) / rr;
        let mut st = ActuatorState::unloaded(delta, curvature, x, gas);
        if eta == 0.0 {
            // Flat membrane (air not above atmospheric at a flat membrane): no force.
            st.total_volume = rest;
            st.pressure = boyle_pressure(gas, rest);
            return Ok(st);
        }
        let xh = x / rr;
        match &self.tables {
            None => {
                self.cut_sphere(&mut st, rest, eta, xh, gas);
                Ok(st)
            }
            Some(t) => {
                let tab = &t.contact;
                let depth = eta - xh;
                let (_, a_hi) = tab.radius_range();
                if xh == 0.0 {
                    let (p, _, v, _) = t.free.eval(eta);
                    st.membrane_volume = v * r3;
                    st.total_volume = rest + st.membrane_volume;
                    st.pressure = p * s;
                    return Ok(st);
                }
                let Some(row) = tab.at_depth_in_range(depth) else {
                    let (d_lo, d_hi) = tab.depth_range();
                    return Err(MembraneError::OutOfTableRange {
                        name: "D/R (gap over radius)",
                        value: depth,
                        min: d_lo,
                        max: d_hi,
                    });
                };
                // The residual and its a-derivative for the Newton solve (the D-derivatives are
                // needed only at the root, from `g` below).
                let residual = |a: f64| {
                    let (p, p_a, v, v_a) = row.eval_radius(a);
                    let vt = rest + v * r3;
                    (
                        p * s - boyle_pressure(gas, vt),
                        p_a * s - boyle_slope(gas, vt) * v_a * r3,
                    )
                };
                let g = |a: f64| {
                    let c = row.eval(a);
                    let vt = rest + c.v * r3;
                    let bs = boyle_slope(gas, vt);
                    (
                        c.p * s - boyle_pressure(gas, vt),
                        c.p_a * s - bs * c.v_a * r3,
                        c,
                        bs,
                    )
                };
                // Start from the caller's guess if it lies inside the table, else from the cut
                // sphere of the geometric model (Eq. 5-16), which is smaller than the root (by
                // up to ~20 % at half the stroke; Newton then needs 5-10 steps).
                let start = match start {
                    Some(a) if a > 0.0 && a < a_hi => a,
                    _ => geometric::contact_radius(eta, xh),
                };
                let a = newton_from(residual, 0.0, a_hi, start, 1e-13);
                if a >= a_hi * (1.0 - 1e-12) && g(a_hi).0 < 0.0 {
                    return Err(MembraneError::ContactBeyondTable { a_max: a_hi });
                }
                // Stiffness: implicit differentiation of G(D, a) = 0 with dD/dx_hat = -1.
                // At a = 0 (just touching) G_a = 0 and a ~ sqrt(x); evaluate the one-sided limit
                // at a vanishing compression instead.
                let a_eval = a.max(1e-6);
                let (_, g_a, c, bs) = g(a_eval);
                let g_d = c.p_d * s - bs * c.v_d * r3;
                let da = g_d / g_a; // da/dx_hat
                let dp = s * (-c.p_d + c.p_a * da); // dP/dx_hat
                let area_slope = 2.0 * PI * a_eval * rr * rr * da; // dA/dx_hat
                let c = if a_eval == a { c } else { row.eval(a) };
                let (p, vm) = (c.p * s, c.v * r3);
                let area = PI * (a * rr).powi(2);
                st.contact_radius = a * rr;
                st.contact_area = area;
                st.membrane_volume = vm;
                st.total_volume = rest + vm;
                st.pressure = p;
                st.force = p * area;
                st.stiffness_pressure = area * dp / rr;
                st.stiffness_area = p * area_slope / rr;
                st.stiffness = st.stiffness_pressure + st.stiffness_area;
                if let Some(pr) = prm.relief_pressure {
                    if p > pr {
                        self.relieve_on_table(tab, depth, rest, pr, &mut st);
                    }
                }
                Ok(st)
            }
        }
    }

    /// The geometric model's state at `xh = x / R`: the free sphere of inflation cut by the
    /// plate (Eqs. 5-16, 5-17), `rest` and `gas` as in [`Actuator::evaluate`].
    fn cut_sphere(&self, st: &mut ActuatorState, rest: f64, eta: f64, xh: f64, gas: f64) {
        let prm = &self.params;
        let rr = prm.radius;
        let r3 = rr.powi(3);
        // Geometric model: the free sphere cut at x (Eqs. 5-16, 5-17).
        let a = geometric::contact_radius(eta, xh) * rr;
        let area = PI * a * a;
        let vm = geometric::compressed_volume(eta, xh) * r3;
        let vt = rest + vm;
        let p = boyle_pressure(gas, vt);
        st.contact_radius = a;
        st.contact_area = area;
        st.membrane_volume = vm;
        st.total_volume = vt;
        st.pressure = p;
        st.force = p * area;
        // Eq. (5-14): dV/dx = -A exactly for the cut sphere, dA/dx = 2 pi (R0 - x).
        st.stiffness_pressure = -boyle_slope(gas, vt) * area * area;
        st.stiffness_area = p * geometric::contact_area_slope(eta, xh) * rr;
        st.stiffness = st.stiffness_pressure + st.stiffness_area;
        if let Some(pr) = prm.relief_pressure {
            if p > pr {
                // Geometry kept (sphere of free inflation), pressure held at the opening
                // pressure; the air above that charge is vented. Stiffness at constant P.
                st.relief_open = true;
                st.pressure = pr;
                st.force = pr * area;
                st.gas_volume = gas_volume_at(pr, vt);
                st.stiffness_pressure = 0.0;
                st.stiffness_area = pr * geometric::contact_area_slope(eta, xh) * rr;
                st.stiffness = st.stiffness_area;
            }
        }
    }

    /// The state on the contact table with the relief valve open (`pr`, Pa): the pressure held
    /// at the opening pressure at the same plate position (`depth = D/R`), the contact radius
    /// from `p(D, a) = P_relief`, the excess air vented.
    fn relieve_on_table(
        &self,
        tab: &ContactTable,
        depth: f64,
        rest: f64,
        pr: f64,
        st: &mut ActuatorState,
    ) {
        let prm = &self.params;
        let (rr, s) = (prm.radius, prm.pressure_scale());
        let r3 = rr.powi(3);
        // Hold P at the opening pressure at the same plate position: the contact
        // radius follows from p(D, a) = P_relief; the excess air is vented.
        let target = (pr / s).ln();
        let h = |a: f64| {
            let c = tab.eval(depth, a);
            (c.p.ln() - target, c.p_a / c.p)
        };
        let a = newton_bracketed(h, 0.0, st.contact_radius / rr, 1e-14);
        let c = tab.eval(depth, a.max(1e-6));
        let area = PI * (a * rr).powi(2);
        let vm = tab.eval(depth, a).v * r3;
        st.relief_open = true;
        st.pressure = pr;
        st.contact_radius = a * rr;
        st.contact_area = area;
        st.force = pr * area;
        st.membrane_volume = vm;
        st.total_volume = rest + vm;
        st.gas_volume = gas_volume_at(pr, rest + vm);
        // Constant pressure: da/dx_hat = p_D / p_a.
        let da = c.p_d / c.p_a;
        st.stiffness_pressure = 0.0;
        st.stiffness_area = pr * 2.0 * PI * a.max(1e-6) * rr * rr * da / rr;
        st.stiffness = st.stiffness_area;
    }

    /// The largest clamping force \[N\] the membrane can exert on a surface at `gap` \[m\] from
    /// the clamp plane while the relief valve holds the gauge pressure at `pressure` \[Pa\]:
    /// F = P A (Eq. 5-13) with A the contact area at that pressure and plate position.
    /// * Physical models: the contact radius a with p(D, a) = P from the contact table. It
    ///   depends on the membrane mechanics only, not on u or the air charge (with the valve
    ///   open the air charge is whatever holds P). 0 if P is below the pressure at which the
    ///   membrane just reaches the plate (p(D, 0)): no contact at that pressure.
    /// * Geometric model: the valve-open state keeps the free sphere of inflation at u
    ///   (Section 5-5-2), so the area depends on u; the bound over every u is the whole
    ///   membrane, A = pi R^2.
    ///
    /// Used to choose the opening pressure ([`crate::design::relief_opening_pressure`]).
    pub fn valve_open_force(&self, gap: f64, pressure: f64) -> Result<f64, MembraneError> {
        crate::error::positive("gap", gap)?;
        crate::error::positive("pressure", pressure)?;
        let rr = self.params.radius;
        let Some(t) = &self.tables else {
            return Ok(pressure * PI * rr * rr);
        };
        let tab = &t.contact;
        let depth = gap / rr;
        let Some(row) = tab.at_depth_in_range(depth) else {
            let (d_lo, d_hi) = tab.depth_range();
            return Err(MembraneError::OutOfTableRange {
                name: "D/R (gap over radius)",
                value: depth,
                min: d_lo,
                max: d_hi,
            });
        };
        let target = (pressure / self.params.pressure_scale()).ln();
        let (_, a_hi) = tab.radius_range();
        let h = |a: f64| {
            let (p, p_a, _, _) = row.eval_radius(a);
            (p.ln() - target, p_a / p)
        };
        if h(0.0).0 >= 0.0 {
            return Ok(0.0);
        }
        if h(a_hi).0 < 0.0 {
            return Err(MembraneError::ContactBeyondTable { a_max: a_hi });
        }
        let a = newton_bracketed(h, 0.0, a_hi, 1e-14);
        Ok(pressure * PI * (a * rr).powi(2))
    }

    /// The range of D/R (plate distance over membrane radius) the contact tables of a physical
    /// model cover (0.05-0.8 by default); `None` for the geometric model. Below it a state is
    /// the first-order continuation of [`InflatedMembrane::state_extended`].
    pub fn contact_depth_range(&self) -> Option<(f64, f64)> {
        self.tables.as_ref().map(|t| t.contact.depth_range())
    }

    /// Estimate the distance d of the contact surface from the clamp plane from the input u and
    /// the measured gauge pressure P (Section 5-7-4, Fig. 5-14), nominal air charge. Never larger
    /// than the free deflection delta(u): a pressure at or below the free-inflation pressure means
    /// no contact and returns delta(u).
    pub fn estimate_gap(&self, u: f64, pressure: f64) -> Result<f64, MembraneError> {
        unit_interval("u", u)?;
        if !pressure.is_finite() {
            return Err(MembraneError::InvalidParameter {
                name: "pressure",
                value: pressure,
                reason: "must be finite",
            });
        }
        let gas = self.nominal_gas();
        let eta = self.free_eta(u, gas)?;
        let rr = self.params.radius;
        let delta = eta * rr;
        let (p_free, _, _, _) = self.free_curve(eta);
        let s = self.params.pressure_scale();
        if pressure <= p_free * s || eta == 0.0 {
            return Ok(delta);
        }
        // Boyle fixes the membrane volume for this pressure.
        let vt = gas * crate::pneumatic::P_ATM / (pressure + crate::pneumatic::P_ATM);
        let vm = (vt - self.rest_volume(u)) / rr.powi(3);
        match &self.tables {
            None => {
                // Cut sphere of free inflation: find x with V_mem(x) = vm (decreasing in x).
                let f = |x: f64| {
                    let a2 = geometric::contact_radius(eta, x).powi(2);
                    (vm - geometric::compressed_volume(eta, x), PI * a2)
                };
                let x = newton_bracketed(f, 0.0, eta, 1e-14);
                Ok(((eta - x) * rr).min(delta))
            }
            Some(t) => {
                let tab = &t.contact;
                let (d_lo, _) = tab.depth_range();
                let (_, a_hi) = tab.radius_range();
                let target = (pressure / s).ln();
                // At fixed D: contact radius with p(D, a) = P; then the volume misfit in D.
                let a_at = |d: f64| {
                    let h = |a: f64| {
                        let c = tab.eval(d, a);
                        (c.p.ln() - target, c.p_a / c.p)
                    };
                    if h(a_hi).0 < 0.0 {
                        a_hi
                    } else {
                        newton_bracketed(h, 0.0, a_hi, 1e-13)
                    }
                };
                let misfit = |d: f64| tab.eval(d, a_at(d)).v - vm;
                let (mut lo, mut hi) = (d_lo, eta);
                if misfit(lo) > 0.0 {
                    return Err(MembraneError::OutOfTableRange {
                        name: "D/R (estimated gap over radius)",
                        value: lo,
                        min: d_lo,
                        max: eta,
                    });
                }
                for _ in 0..80 {
                    let mid = 0.5 * (lo + hi);
                    if misfit(mid) > 0.0 {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                Ok((0.5 * (lo + hi) * rr).min(delta))
            }
        }
    }
}

/// An actuator at one fixed piston input u and air charge: what depends only on u (the free
/// deflection delta(u) of step 1, the volume outside the membrane) is solved once by
/// [`Actuator::at_input`], so that evaluating many compressions at that input, as the
/// equilibrium of the anatomy does, costs only the contact solve (steps 2-4) each.
/// [`InflatedMembrane::state`] equals [`Actuator::state_with_gas`] at the same (u, x, gas) bit
/// for bit (both run the same code).
#[derive(Debug, Clone, Copy)]
pub struct InflatedMembrane<'a> {
    actuator: &'a Actuator,
    input: f64,
    gas: f64,
    /// Free deflection delta(u)/R.
    eta: f64,
    /// Volume outside the membrane at u (piston and tube) \[m^3\].
    rest: f64,
}

impl<'a> InflatedMembrane<'a> {
    /// The actuator.
    pub fn actuator(&self) -> &'a Actuator {
        self.actuator
    }

    /// Piston input u.
    pub fn input(&self) -> f64 {
        self.input
    }

    /// Air charge \[m^3 at P_atm\].
    pub fn gas_volume(&self) -> f64 {
        self.gas
    }

    /// Free-inflation deflection delta(u) \[m\].
    pub fn free_deflection(&self) -> f64 {
        self.eta * self.actuator.params.radius
    }

    /// Curvature kappa(u) = 1/R0(u) of the free-inflation sphere \[1/m\] (Eq. 5-9); 0 for a
    /// flat membrane.
    pub fn sphere_curvature(&self) -> f64 {
        geometric::sphere_curvature(self.eta) / self.actuator.params.radius
    }

    /// Free-inflation gauge pressure \[Pa\].
    pub fn free_pressure(&self) -> f64 {
        self.actuator.free_curve(self.eta).0 * self.actuator.params.pressure_scale()
    }

    /// 0 <= x <= delta(u).
    fn check_compression(&self, x: f64) -> Result<(), MembraneError> {
        non_negative("x (compression)", x)?;
        if x > self.free_deflection() {
            return Err(MembraneError::InvalidParameter {
                name: "x (compression)",
                value: x,
                reason: "exceeds the free deflection delta(u): the plate would be behind the clamp plane",
            });
        }
        Ok(())
    }

    /// State at compression x \[m\] (0 <= x <= delta(u)).
    pub fn state(&self, x: f64) -> Result<ActuatorState, MembraneError> {
        self.check_compression(x)?;
        self.actuator
            .evaluate(self.rest, self.eta, x, self.gas, None)
    }

    /// [`InflatedMembrane::state`] with the contact solve started from `near`, an earlier state
    /// of this membrane (same actuator and input), extrapolated to x with its own dA/dx
    /// (`stiffness_area = P dA/dx`). Meant for a sequence of nearby compressions, as in the
    /// iterations of an equilibrium: the contact Newton then needs one or two steps instead of
    /// five to ten. The start changes only the path, not the root: the state agrees with
    /// [`InflatedMembrane::state`] to the round-off of the solve (about 1e-15 relative).
    /// A `near` without contact (or from elsewhere) falls back to the usual start.
    pub fn state_near(&self, x: f64, near: &ActuatorState) -> Result<ActuatorState, MembraneError> {
        self.check_compression(x)?;
        let rr = self.actuator.params.radius;
        let (a0, p0) = (near.contact_radius, near.pressure);
        // dA/dx = 2 pi a da/dx, so da/dx = (P dA/dx) / (2 pi a P).
        let slope = near.stiffness_area / (2.0 * PI * a0 * p0);
        let guess = (a0 + slope * (x - near.compression)) / rr;
        let start = (a0 > 0.0 && guess.is_finite()).then_some(guess);
        self.actuator
            .evaluate(self.rest, self.eta, x, self.gas, start)
    }

    /// Largest compression the model itself covers: delta(u) for the geometric model (the cut
    /// sphere holds down to the clamp plane), delta(u) - D_min for a physical model whose
    /// contact tables end at the plate distance D_min (a hair inside, so that the depth lies in
    /// the table after round-off); never below 0.
    pub fn model_compression_limit(&self) -> f64 {
        let delta = self.free_deflection();
        match &self.actuator.tables {
            None => delta,
            Some(t) => {
                let d_min = t.contact.depth_range().0 * self.actuator.params.radius;
                (delta - d_min * (1.0 + 1e-9)).max(0.0)
            }
        }
    }

    /// State at any compression x >= 0, also beyond what the model covers, with a documented
    /// contact law instead of a refusal (no thesis equation: the thesis never presses a
    /// membrane that far):
    /// * x <= x_m = [`InflatedMembrane::model_compression_limit`]: [`InflatedMembrane::state`];
    /// * x_m < x <= delta(u) (a physical model's plate closer to the clamp plane than its
    ///   tables reach): first-order continuation from the state at x_m: force, pressure
    ///   (slope `stiffness_pressure / A`) and membrane volume (slope -A, exact for the cut
    ///   sphere, Eq. 5-14) linear in x, stiffness and its parts held at their values at x_m;
    ///   the contact area is F / P (capped at pi R^2);
    /// * x > delta(u): the contact surface is pressed through the flattened membrane onto the
    ///   base plate (gap = delta(u) - x < 0): the membrane keeps its state at delta(u) and the
    ///   plate adds the penalty spring `BASE_PLATE_STIFFNESS * (x - delta(u))`, so the force
    ///   is continuous and the stiffness is `BASE_PLATE_STIFFNESS`.
    ///
    /// Force is continuous in x and the reported stiffness is its one-sided derivative
    /// everywhere, so the anatomy-membrane fixed point with these outputs is an equilibrium of
    /// this extended model. A refusal remains only for an invalid x (negative or NaN) and for
    /// what [`InflatedMembrane::state`] refuses at x_m (e.g. a contact radius beyond the table).
    pub fn state_extended(&self, x: f64) -> Result<ActuatorState, MembraneError> {
        non_negative("x (compression)", x)?;
        let x_m = self.model_compression_limit();
        if x <= x_m {
            return self.state(x);
        }
        let rr = self.actuator.params.radius;
        let delta = self.free_deflection();
        let e = self.state(x_m)?;
        let mut st = e;
        // Continuation over the uncovered stretch (zero length for the geometric model).
        let s = x.min(delta) - x_m;
        if s > 0.0 {
            let dp_dx = if e.contact_area > 0.0 {
                e.stiffness_pressure / e.contact_area
            } else {
                0.0
            };
            st.force = e.force + e.stiffness * s;
            st.pressure = e.pressure + dp_dx * s;
            let full = PI * rr * rr;
            st.contact_area = if st.pressure > 0.0 {
                (st.force / st.pressure).min(full)
            } else {
                e.contact_area
            };
            st.contact_radius = (st.contact_area / PI).sqrt();
            st.membrane_volume = (e.membrane_volume - e.contact_area * s).max(0.0);
            st.total_volume = e.total_volume - (e.membrane_volume - st.membrane_volume);
        }
        st.compression = x;
        st.gap = delta - x;
        if x > delta {
            // Base-plate contact: the membrane part is frozen at delta(u).
            st.base_plate_force = BASE_PLATE_STIFFNESS * (x - delta);
            st.force += st.base_plate_force;
            st.stiffness = BASE_PLATE_STIFFNESS;
            st.stiffness_pressure = 0.0;
            st.stiffness_area = 0.0;
        }
        Ok(st)
    }

    /// State with the contact surface at distance `gap` \[m\] from the clamp plane (no contact
    /// if `gap` >= delta(u)).
    pub fn state_at_gap(&self, gap: f64) -> Result<ActuatorState, MembraneError> {
        non_negative("gap", gap)?;
        let x = (self.free_deflection() - gap).max(0.0);
        self.actuator
            .evaluate(self.rest, self.eta, x, self.gas, None)
    }
}

/// An actuator with its air charge: carries the relief-valve venting and the leak over time.
#[derive(Debug, Clone)]
pub struct PneumaticActuator {
    /// The actuator.
    pub actuator: Actuator,
    /// Current air charge \[m^3 at P_atm\]; starts at V_atm.
    pub gas_volume: f64,
    /// Total air vented by the relief valve so far \[m^3 at P_atm\].
    pub vented: f64,
    /// Total air lost by leaking so far \[m^3 at P_atm\].
    pub leaked: f64,
}

impl PneumaticActuator {
    /// Fresh actuator with the nominal charge.
    pub fn new(actuator: Actuator) -> Self {
        let gas_volume = actuator.nominal_gas();
        Self {
            actuator,
            gas_volume,
            vented: 0.0,
            leaked: 0.0,
        }
    }

    /// Lose air through the leak for `dt` seconds (leak rate in kg/s, Section 5-4-4 fault study).
    pub fn leak(&mut self, dt: f64) -> Result<(), MembraneError> {
        non_negative("dt", dt)?;
        let lost =
            (self.actuator.params.leak_rate * dt / AIR_DENSITY_ATM).min(self.gas_volume * 0.999);
        self.gas_volume -= lost;
        self.leaked += lost;
        Ok(())
    }

    /// Evaluate at input u with the contact surface `gap` \[m\] from the clamp plane; if the relief
    /// valve opens the vented air is removed from the charge.
    pub fn update(&mut self, u: f64, gap: f64) -> Result<ActuatorState, MembraneError> {
        let st = self.actuator.state_at_gap(u, gap, self.gas_volume)?;
        if st.relief_open {
            self.vented += self.gas_volume - st.gas_volume;
            self.gas_volume = st.gas_volume;
        }
        Ok(st)
    }
}
