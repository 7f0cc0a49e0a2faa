//! Physical membrane model, Section 5-5-3: large-deformation axisymmetric inflation of a
//! clamped circular neo-Hookean membrane (Long, Hyde et al. \[55\], Eqs. 5-18..5-25),
//! dimensionless. The three boundary value problems of Table 5-6 (free, frictionless and no-slip
//! contact) share one shooting routine, [`shoot`]. State, boundary conditions and the deviation
//! from Eq. (5-26): `docs/membrane.md`.

use nalgebra::SVector;
use ode_solvers::{Dopri5, OutputType, System};

use crate::error::MembraneError;

/// Relative and absolute tolerance of the Dopri5 integration of the meridian.
const ODE_TOL: f64 = 1e-12;
/// Material coordinate where the free-inflation integration starts (series below it).
const RHO_POLE: f64 = 1e-4;
/// Newton tolerance on the clamp residuals (dimensionless).
const NEWTON_TOL: f64 = 1e-11;

/// Meridian state `\[lambda_xi, alpha, lambda_phi, z, v\]`.
pub type Meridian = SVector<f64, 5>;

/// Line tension T_xi / (E h0), Eq. (5-22).
pub fn tension_xi(l_xi: f64, l_phi: f64) -> f64 {
    (l_xi / l_phi - 1.0 / (l_xi * l_phi).powi(3)) / 3.0
}

/// Line tension T_phi / (E h0), Eq. (5-23).
pub fn tension_phi(l_xi: f64, l_phi: f64) -> f64 {
    (l_phi / l_xi - 1.0 / (l_xi * l_phi).powi(3)) / 3.0
}

/// dT_xi/d lambda_xi / (E h0), Eq. (5-24).
fn dtxi_dlxi(l_xi: f64, l_phi: f64) -> f64 {
    (1.0 / (l_xi.powi(4) * l_phi * l_phi) + 1.0 / 3.0) / l_phi
}

/// dT_xi/d lambda_phi / (E h0), Eq. (5-25).
fn dtxi_dlphi(l_xi: f64, l_phi: f64) -> f64 {
    (1.0 / (l_xi.powi(3) * l_phi * l_phi) - l_xi / 3.0) / (l_phi * l_phi)
}

/// Right-hand side of Eq. (5-19) (dimensionless) plus dv/drho = pi r^2 dz/drho.
pub fn meridian_rhs(rho: f64, p: f64, y: &Meridian) -> Meridian {
    let (lx, al, lp) = (y[0], y[1], y[2]);
    let (s, c) = al.sin_cos();
    let tx = tension_xi(lx, lp);
    let tp = tension_phi(lx, lp);
    let dlx = (lx * (tp - tx) * c - lp * dtxi_dlphi(lx, lp) * (lx * c - lp))
        / (rho * lp * dtxi_dlxi(lx, lp));
    let dal = (p * rho * lp * lx - lx * tp * s) / (rho * lp * tx);
    let dlp = (lx * c - lp) / rho;
    let dz = lx * s;
    let r = rho * lp;
    let dv = std::f64::consts::PI * r * r * dz;
    Meridian::new(dlx, dal, dlp, dz, dv)
}

struct MeridianOde {
    p: f64,
    broken: bool,
}

impl System<f64, Meridian> for MeridianOde {
    fn system(&self, rho: f64, y: &Meridian, dy: &mut Meridian) {
        *dy = meridian_rhs(rho, self.p, y);
    }
    fn solout(&mut self, _rho: f64, y: &Meridian, _dy: &Meridian) -> bool {
        // Stop as soon as the state leaves the physical domain (stretches must stay > 0).
        if !(y[0] > 0.0 && y[2] > 0.0 && y.iter().all(|v| v.is_finite())) || y[0] > 50.0 {
            self.broken = true;
        }
        self.broken
    }
}

/// Integrate the meridian from `rho0` (with state `y0`) to the clamp rho = 1 at pressure `p`.
pub fn integrate_to_clamp(p: f64, rho0: f64, y0: Meridian) -> Result<Meridian, MembraneError> {
    let ode = MeridianOde { p, broken: false };
    let mut solver = Dopri5::new(ode, rho0, 1.0, 1.0 - rho0, y0, ODE_TOL, ODE_TOL);
    solver.set_output(OutputType::Sparse);
    solver.integrate().map_err(|e| MembraneError::Integration {
        what: "meridian",
        detail: e.to_string(),
    })?;
    let last = *solver.x_out().last().unwrap_or(&rho0);
    let y = *solver.y_out().last().unwrap_or(&y0);
    if (last - 1.0).abs() > 1e-9 || !y.iter().all(|v| v.is_finite()) || y[0] <= 0.0 || y[2] <= 0.0 {
        return Err(MembraneError::Integration {
            what: "meridian",
            detail: format!("state left the physical domain at rho = {last}"),
        });
    }
    Ok(y)
}

/// Series expansion of the free-inflation solution near the pole (rho -> 0), derived from Eq. (5-19):
/// lambda_xi = l0 + a2 rho^2, lambda_phi = l0 + b2 rho^2, alpha = k rho, with
/// k = p l0 / (2 T0) (from the alpha equation, T0 = T_xi(l0, l0)),
/// a2 = b2 (2 - 3 l0^-6)/(2 + 3 l0^-6) (from the lambda_xi equation) and
/// 3 b2 = a2 - l0 k^2 / 2 (from the lambda_phi equation).
pub fn pole_series(l0: f64, p: f64, rho: f64) -> Meridian {
    let t0 = tension_xi(l0, l0);
    let k = p * l0 / (2.0 * t0);
    let s = l0.powi(-6);
    let q = (2.0 - 3.0 * s) / (2.0 + 3.0 * s);
    let b2 = -l0 * k * k / (2.0 * (3.0 - q));
    let a2 = q * b2;
    let z = l0 * k * rho * rho / 2.0;
    let v = std::f64::consts::PI * l0.powi(3) * k * rho.powi(4) / 4.0;
    Meridian::new(l0 + a2 * rho * rho, k * rho, l0 + b2 * rho * rho, z, v)
}

/// Which boundary value problem (Table 5-6).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Edge {
    /// Free inflation: the shot stretch is the pole stretch lambda_0.
    Pole,
    /// Frictionless contact with contact radius `a`: the shot stretch is lambda_c,
    /// rho* = a / lambda_c, lambda_xi = lambda_phi = lambda_c at the contact edge.
    Frictionless {
        /// Contact radius a / R.
        a: f64,
    },
    /// No-slip contact: contact edge at material point `rho_star` placed at radius `a`
    /// (lambda_phi = a / rho*); the shot stretch is lambda_xi at the edge.
    NoSlip {
        /// Contact radius a / R.
        a: f64,
        /// Material coordinate of the contact edge rho* / R.
        rho_star: f64,
    },
}

/// Result of one meridian integration: the solution at the clamp and what was shot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Profile {
    /// Shot edge stretch (pole stretch, lambda_c, or lambda_xi at the no-slip edge).
    pub stretch: f64,
    /// Pressure P R / (E h0).
    pub p: f64,
    /// Contact radius a / R (0 for free inflation).
    pub a: f64,
    /// Material coordinate of the contact edge rho* / R (0 for free inflation).
    pub rho_star: f64,
    /// State at the clamp rho = 1.
    pub clamp: Meridian,
}

impl Profile {
    /// Deflection (free) or plate distance (contact) over R.
    pub fn depth(&self) -> f64 {
        self.clamp[3]
    }
    /// Membrane volume / R^3 (between the membrane and the clamp plane).
    pub fn volume(&self) -> f64 {
        self.clamp[4]
    }
    /// Vertical reaction of the clamp ring / (E h0 R): 2 pi T_xi(1) sin alpha(1) (r = 1 there).
    pub fn ring_reaction(&self) -> f64 {
        let y = &self.clamp;
        2.0 * std::f64::consts::PI * tension_xi(y[0], y[2]) * y[1].sin() * y[2]
    }
    /// Plate force / (E h0 R) = p pi a^2: the flat contact disk presses with exactly P.
    pub fn plate_force(&self) -> f64 {
        self.p * std::f64::consts::PI * self.a * self.a
    }
}

/// Integrate one meridian for the given edge, shot stretch and pressure.
pub fn shoot(edge: Edge, stretch: f64, p: f64) -> Result<Profile, MembraneError> {
    if !(stretch.is_finite() && stretch > 0.0 && p.is_finite()) {
        return Err(MembraneError::Integration {
            what: "shooting",
            detail: format!("unphysical trial stretch {stretch} or pressure {p}"),
        });
    }
    let (rho0, y0, a) = match edge {
        Edge::Pole => (RHO_POLE, pole_series(stretch, p, RHO_POLE), 0.0),
        Edge::Frictionless { a } => {
            let rho_star = a / stretch;
            if rho_star >= 1.0 {
                return Err(MembraneError::Integration {
                    what: "frictionless contact",
                    detail: format!("contact edge rho* = {rho_star} beyond the clamp"),
                });
            }
            (rho_star, Meridian::new(stretch, 0.0, stretch, 0.0, 0.0), a)
        }
        Edge::NoSlip { a, rho_star } => (
            rho_star,
            Meridian::new(stretch, 0.0, a / rho_star, 0.0, 0.0),
            a,
        ),
    };
    let clamp = integrate_to_clamp(p, rho0, y0)?;
    let rho_star = match edge {
        Edge::Pole => 0.0,
        _ => rho0,
    };
    Ok(Profile {
        stretch,
        p,
        a,
        rho_star,
        clamp,
    })
}

/// Solve the boundary value problem of `edge` for clamp depth `depth` (deflection or plate
/// distance over R), starting Newton from `(stretch, p)`.
pub fn solve(
    edge: Edge,
    depth: f64,
    guess: (f64, f64),
    what: &'static str,
) -> Result<Profile, MembraneError> {
    let residual = |s: f64, p: f64| -> Result<(Profile, [f64; 2]), MembraneError> {
        let prof = shoot(edge, s, p)?;
        let r = [prof.clamp[2] - 1.0, prof.depth() - depth];
        Ok((prof, r))
    };
    let (mut s, mut p) = guess;
    let (mut prof, mut r) = residual(s, p)?;
    let norm = |r: &[f64; 2]| r[0].hypot(r[1]);
    for it in 0..60 {
        if norm(&r) < NEWTON_TOL {
            return Ok(prof);
        }
        // Finite-difference Jacobian (forward differences, relative steps).
        let hs = 1e-7 * s.abs().max(1e-3);
        let hp = 1e-7 * p.abs().max(1e-3);
        let (_, rs) = residual(s + hs, p)?;
        let (_, rp) = residual(s, p + hp)?;
        let j = [
            [(rs[0] - r[0]) / hs, (rp[0] - r[0]) / hp],
            [(rs[1] - r[1]) / hs, (rp[1] - r[1]) / hp],
        ];
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        if det == 0.0 || !det.is_finite() {
            return Err(MembraneError::NoConvergence {
                what,
                residual: norm(&r),
                iterations: it,
            });
        }
        let ds = -(j[1][1] * r[0] - j[0][1] * r[1]) / det;
        let dp = -(-j[1][0] * r[0] + j[0][0] * r[1]) / det;
        // Damped step: halve until the residual decreases and the integration succeeds.
        let mut step = 1.0;
        loop {
            let (s1, p1) = (s + step * ds, p + step * dp);
            match residual(s1, p1) {
                Ok((prof1, r1)) if norm(&r1) < norm(&r) || step < 1e-3 => {
                    s = s1;
                    p = p1;
                    prof = prof1;
                    r = r1;
                    break;
                }
                _ if step < 1e-3 => {
                    return Err(MembraneError::NoConvergence {
                        what,
                        residual: norm(&r),
                        iterations: it,
                    })
                }
                _ => step *= 0.5,
            }
        }
    }
    if norm(&r) < 1e3 * NEWTON_TOL {
        Ok(prof)
    } else {
        Err(MembraneError::NoConvergence {
            what,
            residual: norm(&r),
            iterations: 60,
        })
    }
}

/// Starting guess for free inflation at deflection eta = delta/R from the spherical cap
/// (geometric model): pole stretch ~ arc length / R, pressure from Eq. (5-15).
fn free_guess(eta: f64) -> (f64, f64) {
    let r0 = 0.5 * (eta + 1.0 / eta); // Eq. (5-9), over R
    let half_angle = if eta <= 1.0 {
        (1.0 / r0).asin()
    } else {
        std::f64::consts::PI - (1.0 / r0).asin()
    };
    let stretch = r0 * half_angle;
    (stretch, crate::geometric::free_pressure(eta))
}

/// Free inflation to deflection eta = delta / R (Table 5-6, first column).
pub fn free_inflation(eta: f64) -> Result<Profile, MembraneError> {
    free_inflation_from(eta, free_guess(eta))
}

/// Free inflation to deflection eta starting Newton from a known nearby solution.
pub fn free_inflation_from(eta: f64, guess: (f64, f64)) -> Result<Profile, MembraneError> {
    crate::error::positive("eta", eta)?;
    // Continuation from small deflections, where the spherical guess is excellent, when a
    // direct attempt fails.
    match solve(Edge::Pole, eta, guess, "free inflation") {
        Ok(p) => Ok(p),
        Err(_) => {
            let n = 8;
            let mut g = free_guess(eta / n as f64);
            let mut last = None;
            for i in 1..=n {
                let e = eta * i as f64 / n as f64;
                let prof = solve(Edge::Pole, e, g, "free inflation")?;
                g = (prof.stretch, prof.p);
                last = Some(prof);
            }
            Ok(last.expect("n > 0"))
        }
    }
}

/// Frictionless constrained inflation: plate at distance `depth` (= D/R), contact radius `a`.
/// `guess` = (lambda_c, p).
pub fn frictionless(depth: f64, a: f64, guess: (f64, f64)) -> Result<Profile, MembraneError> {
    solve(
        Edge::Frictionless { a },
        depth,
        guess,
        "frictionless contact",
    )
}

/// No-slip constrained inflation at the edge (a, rho*). `guess` = (lambda_xi at the edge, p).
pub fn no_slip_edge(
    depth: f64,
    a: f64,
    rho_star: f64,
    guess: (f64, f64),
) -> Result<Profile, MembraneError> {
    solve(
        Edge::NoSlip { a, rho_star },
        depth,
        guess,
        "no-slip contact",
    )
}

/// Contact model of the constrained inflation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Contact {
    /// No friction between membrane and plate.
    Frictionless,
    /// Membrane sticks where it touches.
    NoSlip,
}

/// Constrained inflation at plate distance `depth`, marched in contact radius from first touch
/// (a = 0, free inflation with delta = D) to each requested radius in `radii` (ascending, >= 0).
/// For no-slip this is the path the thesis' iteration follows (inflation at a fixed plate);
/// rho*(a) is integrated with classical RK4 (`substeps` per interval), each stage a shooting solve.
/// For frictionless the state does not depend on the path; marching only supplies Newton guesses.
pub fn contact_path(
    contact: Contact,
    depth: f64,
    radii: &[f64],
    substeps: usize,
) -> Result<Vec<Profile>, MembraneError> {
    let free = free_inflation(depth)?;
    let mut out = Vec::with_capacity(radii.len());
    let mut a = 0.0;
    let mut rho = 0.0;
    // Last solution, for Newton guesses: (stretch, p).
    let mut g = (free.stretch, free.p);
    // Slope d rho*/d a at a = 0: 1 / lambda_0.
    let rate = |a: f64, rho: f64, g: (f64, f64)| -> Result<(Profile, f64), MembraneError> {
        if a <= 0.0 {
            let mut prof = free;
            prof.a = 0.0;
            return Ok((prof, 1.0 / free.stretch));
        }
        let prof = no_slip_edge(depth, a, rho.max(1e-12), g)?;
        Ok((prof, 1.0 / prof.stretch))
    };
    for &target in radii {
        if target <= 0.0 {
            let mut prof = free;
            prof.a = 0.0;
            out.push(prof);
            continue;
        }
        match contact {
            Contact::Frictionless => {
                // March in a few steps if the jump is large, to keep Newton in its basin.
                let n = (((target - a) / 0.05).ceil() as usize).max(1);
                let start = a;
                let mut prof = free;
                for i in 1..=n {
                    let ai = start + (target - start) * i as f64 / n as f64;
                    prof = frictionless(depth, ai, g)?;
                    g = (prof.stretch, prof.p);
                }
                a = target;
                out.push(prof);
            }
            Contact::NoSlip => {
                let n = substeps.max(1);
                let h = (target - a) / n as f64;
                let mut last = None;
                for _ in 0..n {
                    let (_, k1) = rate(a, rho, g)?;
                    let (p2, k2) = rate(a + 0.5 * h, rho + 0.5 * h * k1, g)?;
                    g = (p2.stretch, p2.p);
                    let (p3, k3) = rate(a + 0.5 * h, rho + 0.5 * h * k2, g)?;
                    g = (p3.stretch, p3.p);
                    let (_, k4) = rate(a + h, rho + h * k3, g)?;
                    rho += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
                    a += h;
                    let prof = no_slip_edge(depth, a, rho, g)?;
                    g = (prof.stretch, prof.p);
                    last = Some(prof);
                }
                out.push(last.expect("n >= 1"));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pole_series_is_consistent_with_the_ode() {
        // Independent check of the series: starting at rho = 1e-3 or 1e-4 must give the same
        // clamp state to well below the solver tolerance of the shooting (1e-11) if the O(rho^2)
        // coefficients are right (a wrong a2/b2 would show as a 1e-6 difference).
        let sol = free_inflation(0.5).unwrap();
        let (l0, p) = (sol.stretch, sol.p);
        let y3 = integrate_to_clamp(p, 1e-3, pole_series(l0, p, 1e-3)).unwrap();
        let y4 = integrate_to_clamp(p, 1e-4, pole_series(l0, p, 1e-4)).unwrap();
        let d = (y3 - y4).amax();
        assert!(d < 1e-9, "series start mismatch {d:e}");
    }

    #[test]
    fn small_deflections_follow_foppl_hencky() {
        // Issue acceptance item: delta/R -> 0.595 (P R/(E h0))^(1/3) for delta/R < 0.1
        // (Foppl-Hencky membrane with nu = 0.5), within 1%.
        for &eta in &[0.02, 0.05, 0.09] {
            let prof = free_inflation(eta).unwrap();
            let c = eta / prof.p.cbrt();
            assert!((c / 0.595 - 1.0).abs() < 0.01, "eta {eta}: coefficient {c}");
        }
    }

    #[test]
    fn global_vertical_equilibrium_in_contact() {
        // Issue acceptance item: the flat contact disk presses with exactly P, so F = P pi a^2,
        // and F + ring reaction 2 pi R T_xi(R) sin alpha(R) = P pi R^2 (relative 1e-6).
        for &contact in &[Contact::Frictionless, Contact::NoSlip] {
            for &depth in &[0.15, 0.4] {
                let path = contact_path(contact, depth, &[0.0, 0.2, 0.5], 4).unwrap();
                for prof in path {
                    let total = prof.p * std::f64::consts::PI;
                    let rel = (prof.plate_force() + prof.ring_reaction() - total) / total;
                    assert!(
                        rel.abs() < 1e-6,
                        "{contact:?} D {depth} a {}: {rel:e}",
                        prof.a
                    );
                }
            }
        }
    }

    #[test]
    fn frictionless_contact_conserves_energy() {
        // Independent check of the frictionless model: it is conservative, so with
        // G = U - P V (dG = -V dP - F dD) Maxwell's relation dV/dD|_P = dF/dP|_D holds, i.e.
        // v_D - v_a p_D/p_a = pi a^2 + p 2 pi a / p_a with derivatives by central differences.
        let (d, a) = (0.3, 0.4);
        let h = 1e-4;
        let sol = |d: f64, a: f64| {
            let prof = frictionless(d, a, (1.09, 0.25)).unwrap();
            (prof.p, prof.volume())
        };
        let (p, _) = sol(d, a);
        let (pdp, vdp) = sol(d + h, a);
        let (pdm, vdm) = sol(d - h, a);
        let (pap, vap) = sol(d, a + h);
        let (pam, vam) = sol(d, a - h);
        let (p_d, v_d) = ((pdp - pdm) / (2.0 * h), (vdp - vdm) / (2.0 * h));
        let (p_a, v_a) = ((pap - pam) / (2.0 * h), (vap - vam) / (2.0 * h));
        let pi = std::f64::consts::PI;
        let lhs = v_d - v_a * p_d / p_a;
        let rhs = pi * a * a + p * 2.0 * pi * a / p_a;
        assert!((lhs / rhs - 1.0).abs() < 1e-5, "Maxwell: {lhs} vs {rhs}");
    }
}
