//! Direct (table-free) solves of the physical model in the closed system: the reference the
//! tables are checked against, and what the "direct physical solve" benchmark measures.
//!
//! Free inflation: bisection/secant (Illinois) in eta on direct shooting solves.
//! Contact: march in contact radius a from first touch (a = 0) with step `h`, no-slip rho*(a)
//! by RK4, until Boyle's residual changes sign; refine inside the last step by Illinois, each
//! trial re-integrated from the left end of the step.

use std::f64::consts::PI;

use crate::error::{non_negative, unit_interval, MembraneError};
use crate::params::ActuatorParams;
use crate::physical::{self, Contact, Profile};
use crate::pneumatic::{boyle_pressure, total_volume};

/// Result of a direct closed-system solve (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DirectState {
    /// Free deflection delta(u) \[m\].
    pub free_deflection: f64,
    /// Gauge pressure \[Pa\].
    pub pressure: f64,
    /// Contact force P pi a^2 \[N\].
    pub force: f64,
    /// Contact radius \[m\].
    pub contact_radius: f64,
    /// Membrane volume \[m^3\].
    pub membrane_volume: f64,
}

/// Illinois (modified regula falsi) root of `f` on \[a, b\] with f(a) < 0 < f(b).
fn illinois(
    mut f: impl FnMut(f64) -> Result<f64, MembraneError>,
    mut a: f64,
    mut fa: f64,
    mut b: f64,
    mut fb: f64,
    tol: f64,
) -> Result<f64, MembraneError> {
    let mut side = 0;
    for _ in 0..200 {
        let c = (a * fb - b * fa) / (fb - fa);
        if (b - a).abs() < tol {
            return Ok(c);
        }
        let fc = f(c)?;
        if fc == 0.0 {
            return Ok(c);
        }
        if (fc < 0.0) == (fa < 0.0) {
            a = c;
            fa = fc;
            if side == -1 {
                fb *= 0.5;
            }
            side = -1;
        } else {
            b = c;
            fb = fc;
            if side == 1 {
                fa *= 0.5;
            }
            side = 1;
        }
        if fc.abs() < 1e-13 * (1.0 + fa.abs().min(fb.abs())) {
            return Ok(c);
        }
    }
    Ok(0.5 * (a + b))
}

fn rest_volume(prm: &ActuatorParams, u: f64) -> f64 {
    total_volume(
        0.0,
        u + prm.input_offset,
        prm.piston_volume,
        prm.tube_volume,
    )
}

/// Free deflection eta = delta/R of the closed system at input u (direct solves).
pub fn free_eta(prm: &ActuatorParams, u: f64) -> Result<Profile, MembraneError> {
    prm.validate()?;
    unit_interval("u", u)?;
    let (s, r3) = (prm.pressure_scale(), prm.radius.powi(3));
    let rest = rest_volume(prm, u);
    let gas = prm.atmospheric_volume();
    let mut last: Option<Profile> = None;
    let mut res = |eta: f64| -> Result<(f64, Profile), MembraneError> {
        let prof = match last {
            Some(l) => physical::free_inflation_from(eta, (l.stretch, l.p))
                .or_else(|_| physical::free_inflation(eta))?,
            None => physical::free_inflation(eta)?,
        };
        last = Some(prof);
        Ok((
            prof.p * s - boyle_pressure(gas, rest + prof.volume() * r3),
            prof,
        ))
    };
    let (eta_lim, _) = crate::tables::physical_limit_point()?;
    let (f_hi, _) = res(eta_lim)?;
    if f_hi < 0.0 {
        return Err(MembraneError::BeyondLimitPoint {
            u,
            eta_limit: eta_lim,
        });
    }
    let lo = 0.02;
    let (f_lo, _) = res(lo)?;
    let eta = illinois(|e| Ok(res(e)?.0), lo, f_lo, eta_lim, f_hi, 1e-13)?;
    Ok(res(eta)?.1)
}

/// Closed-system state at input u and compression x \[m\] by direct solves of the physical model.
/// `h` is the marching step in a/R (0.01 is plenty).
pub fn closed_state(
    prm: &ActuatorParams,
    contact: Contact,
    u: f64,
    x: f64,
    h: f64,
) -> Result<DirectState, MembraneError> {
    non_negative("x (compression)", x)?;
    let free = free_eta(prm, u)?;
    let rr = prm.radius;
    let eta = free.depth();
    let (s, r3) = (prm.pressure_scale(), rr.powi(3));
    let rest = rest_volume(prm, u);
    let gas = prm.atmospheric_volume();
    let depth = eta - x / rr;
    if x == 0.0 {
        return Ok(DirectState {
            free_deflection: eta * rr,
            pressure: free.p * s,
            force: 0.0,
            contact_radius: 0.0,
            membrane_volume: free.volume() * r3,
        });
    }
    if depth <= 0.0 {
        return Err(MembraneError::InvalidParameter {
            name: "x (compression)",
            value: x,
            reason: "exceeds the free deflection delta(u)",
        });
    }
    let touch = physical::free_inflation(depth)?;
    let resid = |p: &Profile| p.p * s - boyle_pressure(gas, rest + p.volume() * r3);
    // Marching state: contact radius, rho*, last profile.
    let mut a = 0.0;
    let mut rho = 0.0;
    let mut prof = touch;
    let mut f_prev = resid(&prof);
    // One step from (a, rho, prof) to a + step: returns (rho_new, profile).
    let step =
        |a: f64, rho: f64, prof: &Profile, hs: f64| -> Result<(f64, Profile), MembraneError> {
            let g = (prof.stretch, prof.p);
            match contact {
                Contact::Frictionless => Ok((0.0, physical::frictionless(depth, a + hs, g)?)),
                Contact::NoSlip => {
                    let rate = |aa: f64, rr: f64| -> Result<(Profile, f64), MembraneError> {
                        if aa <= 0.0 {
                            return Ok((touch, 1.0 / touch.stretch));
                        }
                        let pr = physical::no_slip_edge(depth, aa, rr.max(1e-12), g)?;
                        Ok((pr, 1.0 / pr.stretch))
                    };
                    let (_, k1) = rate(a, rho)?;
                    let (_, k2) = rate(a + 0.5 * hs, rho + 0.5 * hs * k1)?;
                    let (_, k3) = rate(a + 0.5 * hs, rho + 0.5 * hs * k2)?;
                    let (_, k4) = rate(a + hs, rho + hs * k3)?;
                    let rho1 = rho + hs / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
                    Ok((rho1, physical::no_slip_edge(depth, a + hs, rho1, g)?))
                }
            }
        };
    loop {
        if a > 1.2 {
            return Err(MembraneError::NoConvergence {
                what: "direct contact march",
                residual: f_prev,
                iterations: (a / h) as usize,
            });
        }
        let (rho1, prof1) = step(a, rho, &prof, h)?;
        let f1 = resid(&prof1);
        if f1 >= 0.0 {
            // Root inside (a, a + h].
            let (a0, rho0, prof0) = (a, rho, prof);
            let t = illinois(
                |t| Ok(resid(&step(a0, rho0, &prof0, t)?.1)),
                0.0,
                f_prev,
                h,
                f1,
                1e-13,
            )?;
            let (_, pr) = step(a0, rho0, &prof0, t)?;
            let ca = pr.a * rr;
            let p = pr.p * s;
            return Ok(DirectState {
                free_deflection: eta * rr,
                pressure: p,
                force: p * PI * ca * ca,
                contact_radius: ca,
                membrane_volume: pr.volume() * r3,
            });
        }
        a += h;
        rho = rho1;
        prof = prof1;
        f_prev = f1;
    }
}
