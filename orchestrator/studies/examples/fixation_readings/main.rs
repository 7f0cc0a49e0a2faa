//! Readings of Table 7-4 (Section 7-5-3) that `fixation_study` does not cover, each measured on
//! the `patient` crate's reference (Table 5-7 membranes on the no-slip tables, 10 mm gaps, the
//! median patient, no body offset). Nothing here changes the physics; every variant is a
//! different load, a different measurement of the error or a different membrane law put
//! beside the reference. The evidence is written up in `docs/fixation.md`.
//!
//! ```text
//! cargo run --release -p studies --example fixation_readings [-- OPTIONS]
//!   --parts abcd     which readings (default all)
//!   --iterations N   corrections of the closed loop, part (a) (default 4)
//!   --trials N       noisy closed-loop trials per moment, part (a) (default 40)
//! ```
//!
//! * (a) Table 7-4 after the controller has acted: the moment on the plant's skull from the
//!   start, the controller (observer and force correction, Section 7-5-2's default, body +
//!   skull ROIs) correcting it; the skull's 1D error before each correction, noise-free and with
//!   the X-ray (0.3 deg, 0.4 mm, Table 3-1) and force (1 N) noise.
//! * (b) what the moment acts on: external on the skull (reaction on the trunk, the reference
//!   reading); the same as constant joint torques; between skull and C2, skull and C1, C2 and
//!   the trunk; a force at the CoG whose moment about C4 is the Table 5-3 moment.
//! * (c) the membranes at Table 5-4's working point (no-slip physical model, 15 N side,
//!   `F_g / 2 = 21.4 N` back) over the 5-15 mm working range, against the reference; the
//!   extension error with the back pair at Table 5-4's minimum 11.4 kN/m; Table 5-4's
//!   rigid-lever formulas re-evaluated with Fig. 5-2's dimensions.
//! * (d) the rotational stiffness each thesis figure implies (`M / theta`) against ours; the
//!   lever arm `translation / rotation` of each thesis figure and the distances of the chain's
//!   points from the skull ROI (the CoG); the 1D/3D reading of Eq. (B-1).

mod part_a;
mod part_b;
mod part_c;
mod part_d;

use part_a::part_a;
use part_b::part_b;
use part_c::part_c;
use part_d::part_d;

use std::sync::Arc;

use anatomy::actuator::{Actuator, ActuatorLaw, InputSensitivity, PerActuator};
use anatomy::equilibrium::{Loads, Problem};
use anatomy::neck::Link;
use anatomy::{Coordinates, Pose, Roi};
use master::scenario::DEG;
use membrane::{Contact, MechanicsTables, TableSpec};
use nalgebra::{Matrix5, Vector3, Vector5};
use patient::{Configuration, MembraneModel, Membranes, Parameters, Patient};

/// Table 5-3's subconscious moments in the body frame (`x = y x z`: `+M_x` is flexion, so
/// extension is `-M_x`; lateral bending about z, axial rotation about y), N m. Table 5-3's
/// flexion moment (0.52 N m) is smaller than extension's; Table 5-4 uses 1.30.
const MODES: [(&str, [f64; 3]); 3] = [
    ("extension 1.30", [-1.30, 0.0, 0.0]),
    ("lateral bending 0.64", [0.0, 0.0, 0.64]),
    ("axial rotation 0.43", [0.0, 0.43, 0.0]),
];
/// Table 7-4, rotation deg / translation mm, in the order of [`MODES`].
const THESIS: [(f64, f64); 3] = [(0.14, 0.10), (0.06, 0.09), (0.14, 0.48)];

/// Worst rotation component (deg) and translation component (mm) of a pose difference: the
/// 1D errors as `Patient::fixation` and the co-simulation's fixation summary report them.
fn one_d(d: &Pose) -> (f64, f64) {
    (
        d.fixed_rows::<3>(0).amax() / DEG,
        d.fixed_rows::<3>(3).amax() * 1e3,
    )
}

fn fmt(d: &Pose) -> String {
    let (r, t) = one_d(d);
    format!("{r:.3} deg / {t:.3} mm")
}

/// The skull ROI's pose at `q`.
fn skull(p: &Patient, q: &Coordinates) -> Pose {
    p.model
        .roi_pose(&p.model.forward(q), Roi::Skull)
        .expect("skull is on the chain")
}

/// The reference of the `patient` crate (Eq. 7-38 at the placed head).
struct Reference {
    cfg: Configuration,
    u: PerActuator,
    /// The equilibrium at `u` without load.
    q: Coordinates,
    hessian: Matrix5<f64>,
    forces: PerActuator,
    stiffness: PerActuator,
}

fn reference(p: &Patient) -> Reference {
    let r = p.reference().expect("reference input (Eq. 7-38)");
    let sol = p
        .solve(
            &r.configuration,
            &Pose::zeros(),
            &r.input,
            &Vector3::zeros(),
        )
        .expect("equilibrium at the reference input");
    let e = &sol.equilibrium;
    Reference {
        forces: PerActuator::from_fn(|i, _| e.actuators[i].force),
        stiffness: PerActuator::from_fn(|i, _| e.actuators[i].stiffness),
        q: e.q,
        hessian: e.hessian,
        cfg: r.configuration,
        u: r.input,
    }
}

/// The skull's rotational Jacobian (a moment `M` on the skull is the generalised force
/// `J_w^T M`) and the skull ROI's pose Jacobian, at `q`.
fn skull_jacobians(
    p: &Patient,
    q: &Coordinates,
) -> (nalgebra::Matrix3x5<f64>, anatomy::neck::Jacobian) {
    let s = p.model.forward(q);
    let jw = s
        .jacobian(Link::Skull.index(), &Vector3::zeros())
        .fixed_rows::<3>(0)
        .into_owned();
    let j_roi = p.model.roi_jacobian(&s, Roi::Skull).expect("skull ROI");
    (jw, j_roi)
}

/// `grad Pi(q) + diag(hold) (q - start) = tau` solved by Newton's method with a backtracking
/// line search on the residual, from `start`: the equilibrium under a constant generalised
/// force `tau` (constant joint torques are conservative, their potential is `-tau . q`), with
/// `loads` (gravity and a skull moment), the law `law`, and optional penalty springs `hold`
/// about `start` (N/m, N m/rad; zero at `start`, so they do not move the unloaded equilibrium).
fn solve_with_torques<L: ActuatorLaw>(
    p: &Patient,
    cfg: &Configuration,
    law: &L,
    loads: Loads,
    tau: &Vector5<f64>,
    start: &Coordinates,
    hold: &Vector5<f64>,
) -> Result<Coordinates, String> {
    let prob = Problem {
        model: &p.model,
        actuators: &cfg.geometry,
        law,
        loads,
        contact: &anatomy::contact::POINT,
    };
    let pen = Matrix5::from_diagonal(hold);
    let mut q = *start;
    let mut e = prob.evaluate(&q);
    let mut r = e.gradient - tau;
    for _ in 0..60 {
        if r.amax() < 1e-11 {
            return Ok(q);
        }
        let step = (e.hessian + pen)
            .lu()
            .solve(&(-r))
            .ok_or("singular Hessian".to_string())?;
        let mut t = 1.0;
        loop {
            let qn = q + t * step;
            let en = prob.evaluate(&qn);
            let rn = en.gradient - tau + pen * (qn - start);
            if rn.iter().all(|v| v.is_finite()) && rn.norm() < r.norm() {
                q = qn;
                e = en;
                r = rn;
                break;
            }
            t *= 0.5;
            if t < 1e-6 {
                return Err(format!("line search failed, residual {:e}", r.amax()));
            }
        }
    }
    Err(format!("no convergence, residual {:e}", r.amax()))
}

/// The membranes, except that the actuators in `linear` are linear springs through their
/// reference state: `F = F0 + k (x - x0)` (Table 5-4's picture of an actuator with stiffness
/// `k` at its preload).
struct LinearisedBack<'a, L: ActuatorLaw> {
    inner: &'a L,
    linear: [Option<(f64, f64, f64)>; 8],
}

impl<L: ActuatorLaw> ActuatorLaw for LinearisedBack<'_, L> {
    fn force(&self, a: Actuator, x: f64) -> f64 {
        match self.linear[a.index()] {
            Some((x0, f0, k)) if x > 0.0 => (f0 + k * (x - x0)).max(0.0),
            Some(_) => 0.0,
            None => self.inner.force(a, x),
        }
    }
    fn stiffness(&self, a: Actuator, x: f64) -> f64 {
        match self.linear[a.index()] {
            Some((x0, f0, k)) if x > 0.0 && f0 + k * (x - x0) > 0.0 => k,
            Some(_) => 0.0,
            None => self.inner.stiffness(a, x),
        }
    }
    fn free_deflection(&self, a: Actuator) -> f64 {
        self.inner.free_deflection(a)
    }
    fn sphere_curvature(&self, a: Actuator) -> f64 {
        self.inner.sphere_curvature(a)
    }
    fn input_sensitivity(&self, a: Actuator, x: f64) -> InputSensitivity {
        self.inner.input_sensitivity(a, x)
    }
    fn base_plate_stiffness(&self, a: Actuator) -> Option<f64> {
        self.inner.base_plate_stiffness(a)
    }
}

/// A pose error as `[rx ry rz] deg [tx ty tz] mm`.
fn components(d: &Pose) -> String {
    format!(
        "[{:+.3} {:+.3} {:+.3}] deg [{:+.3} {:+.3} {:+.3}] mm",
        d[0] / DEG,
        d[1] / DEG,
        d[2] / DEG,
        d[3] * 1e3,
        d[4] * 1e3,
        d[5] * 1e3
    )
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |name: &str, default: usize| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .map(|v| v.parse().expect("a whole number after the option"))
            .unwrap_or(default)
    };
    let parts = args
        .iter()
        .position(|a| a == "--parts")
        .and_then(|i| args.get(i + 1))
        .cloned()
        .unwrap_or_else(|| "abcd".into());
    let iterations = value("--iterations", 4);
    let trials = value("--trials", 40);
    let t = Arc::new(MechanicsTables::generate(Contact::NoSlip, &TableSpec::default()).unwrap());
    let m = Membranes::table_5_7(&MembraneModel::Physical(t)).unwrap();
    let mut p = Patient::new(m, Parameters::default()).unwrap();
    p.rois = vec![controller::Roi::Body, controller::Roi::Skull];
    let r = reference(&p);
    println!(
        "# Table 7-4 readings on the patient reference; thesis: extension 0.14/0.10, lateral \
         bending 0.06/0.09, axial rotation 0.14/0.48 (deg/mm); requirement 0.3/0.6"
    );
    if parts.contains('b') {
        part_b(&p, &r);
    }
    if parts.contains('c') {
        part_c(&p, &r);
    }
    if parts.contains('d') {
        part_d(&p, &r);
    }
    if parts.contains('a') {
        part_a(&p, iterations, trials);
    }
}
