//! Where the skull's rotation about LR per mm of a CC body offset comes from (the "1.10 deg per
//! mm of the body offset's translation along CC" of `docs/validation.md`), measured on the
//! monolithic `patient` crate with the pistons held at the reference input (Eq. 7-38), and
//! decomposed. Nothing here changes the library; every variant is built in this file. The
//! write-up is `docs/cc_offset.md`.
//!
//! ```text
//! cargo run --release -p studies --example cc_offset_sensitivity [-- OPTIONS]
//!   --parts abcde   which parts (default all)
//!   --trials N      closed-loop first corrections per variant, part (e) (default 40)
//! ```
//!
//! * (a) the skull's pose change per mm of a CC body offset `t_y` (+-0.5, 1, 2 mm): after the
//!   head placement (Eq. 6-20, Section 7-5-1 step 2a), at the equilibrium (the placed head's
//!   ray-cast contacts, step 2b, the reference input held), and three reference cases: the
//!   head kept rigid with the body (no placement; contacts cast there), the contacts re-cast at
//!   the equilibrium until they stop moving, and rigid kinematics (the head moved by the chain's
//!   q2, q5 so that A4 and A5 keep their reference strokes on the surface).
//! * (b) first-order estimates from the back contacts' surface slopes (Fig. 5-3's
//!   inclinations), ours and the thesis'.
//! * (c) the placement weighting `L` of Eq. (6-20) (an assumption: the thesis says only that
//!   location weighs more than orientation): its rotation scale, and the CC location left out;
//!   with the CC offsets at which the reference input still holds the placed head.
//! * (d) other back surfaces for the back pair (the side actuators keep the generated head):
//!   our ellipsoid on a finer mesh, and one with the thesis' inclinations (12.5 deg at A4,
//!   18.8 deg at A5), with its reference, Table 7-4 fixation and part (a).
//! * (e) the first correction of the closed loop (controller crate on `patient::nominal`,
//!   Section 7-5-2 defaults, body + skull, X-ray and force noise) on Eq. (7-39) draws (or
//!   their CC part only / without it): how often the step check shortens it and whether the
//!   nominal model has a stable equilibrium at the whole step (the question `cradle compare`
//!   asks), for the default placement and two variants. The thesis-inclination back cannot be
//!   run here: `Patient` takes no other mesh (its ray-cast hierarchy is private).

use std::sync::Arc;

use anatomy::actuator::{PerActuator, COUNT};
use anatomy::mesh::{contacts, geometry, Contact as MeshContact, HeadNeckMesh, Shape};
use anatomy::neck::C1_SKULL_POINT;
use anatomy::placement::{place_head, skull_in_device, PlacementSettings};
use anatomy::{Coordinates, Pose};
use controller::{Controller, NominalModel, Observation, Settings};
use master::scenario::DEG;
use membrane::{Contact, MechanicsTables, TableSpec};
use nalgebra::{Matrix2, Vector2, Vector3};
use patient::nominal::Nominal;
use patient::{Configuration, MembraneModel, Membranes, Parameters, Patient};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use studies::compare::StepTrial;
const A4: usize = 6;
const A5: usize = 7;
/// CC body offsets, mm.
const OFFSETS: [f64; 6] = [-2.0, -1.0, -0.5, 0.5, 1.0, 2.0];

/// A body offset along CC (`t_y`), mm.
fn cc(mm: f64) -> Pose {
    let mut b = Pose::zeros();
    b[4] = mm * 1e-3;
    b
}

/// The skull ROI's pose in the device frame for body offset `body` and joints `q`.
fn skull(p: &Patient, body: &Pose, q: &Coordinates) -> Pose {
    skull_in_device(&p.model, &p.seated(body), q).0
}

/// `[rx ry rz] deg [tx ty tz] mm` of a pose difference divided by `per` (mm of offset).
fn per_mm(d: &Pose, per: f64) -> String {
    format!(
        "[{:+.3} {:+.3} {:+.3}] deg/mm [{:+.3} {:+.3} {:+.3}] mm/mm",
        d[0] / DEG / per,
        d[1] / DEG / per,
        d[2] / DEG / per,
        d[3] * 1e3 / per,
        d[4] * 1e3 / per,
        d[5] * 1e3 / per
    )
}

/// The ray-cast contacts at body offset `body` and joints `q`, with the back pair's taken from
/// `back` instead of the patient's mesh when given.
fn contacts_at(
    p: &Patient,
    back: Option<&HeadNeckMesh>,
    body: &Pose,
    q: &Coordinates,
) -> Result<[MeshContact; COUNT], String> {
    let in_device = p.seated(body);
    let mut c = contacts(&p.model, &p.mesh, &p.layout, &in_device, q).map_err(|e| e.to_string())?;
    if let Some(m) = back {
        let b = contacts(&p.model, m, &p.layout, &in_device, q).map_err(|e| e.to_string())?;
        c[A4] = b[A4];
        c[A5] = b[A5];
    }
    Ok(c)
}

/// A configuration whose contacts are cast at `q` (what `Patient::configure` does at the placed
/// head), with `placed = q`.
fn configuration_at(
    p: &Patient,
    back: Option<&HeadNeckMesh>,
    body: &Pose,
    q: &Coordinates,
) -> Result<Configuration, String> {
    let c = contacts_at(p, back, body, q)?;
    Ok(Configuration {
        body_offset: *body,
        placed: *q,
        geometry: geometry(&c),
        contacts: c,
    })
}

/// The head placed by Eq. (6-20) with `p.placement`.
fn placed(p: &Patient, body: &Pose) -> Result<Coordinates, String> {
    place_head(
        &p.model,
        &p.device_centre,
        &p.seated(body),
        &Coordinates::zeros(),
        &p.placement,
    )
    .map(|r| r.q)
    .map_err(|e| e.to_string())
}

/// The equilibrium at input `u` (level couch, no moment) of `cfg`, from `start`.
fn equilibrium(
    p: &Patient,
    cfg: &Configuration,
    u: &PerActuator,
    start: &Coordinates,
) -> Result<(Coordinates, f64), String> {
    p.solve_from(cfg, &Pose::zeros(), u, &Vector3::zeros(), start)
        .map(|s| (s.equilibrium.q, s.equilibrium.stability_margin()))
        .map_err(|e| e.to_string())
}

/// The contacts re-cast at the equilibrium until they stop moving: the fixed point
/// `q* = q_eq(contacts(q*))` from the placed head. Returns `q*` and the iterations.
fn recast_fixed_point(
    p: &Patient,
    back: Option<&HeadNeckMesh>,
    body: &Pose,
    u: &PerActuator,
    start: &Coordinates,
) -> Result<(Coordinates, usize), String> {
    let mut q = *start;
    for k in 0..200 {
        let cfg = configuration_at(p, back, body, &q)?;
        let (qn, _) = equilibrium(p, &cfg, u, &q)?;
        let step = (qn - q).amax();
        q = qn;
        if step < 1e-10 {
            return Ok((q, k + 1));
        }
    }
    Err("re-cast contacts did not settle in 200 iterations".into())
}

/// Rigid kinematics: from `q_ref`, the chain's AP translation q2 and extension q5 (the others
/// held) such that A4's and A5's ray-cast strokes at body offset `body` equal `strokes`
/// (Newton, central-difference Jacobian).
fn keep_back_strokes(
    p: &Patient,
    back: Option<&HeadNeckMesh>,
    body: &Pose,
    q_ref: &Coordinates,
    strokes: &Vector2<f64>,
) -> Result<Coordinates, String> {
    let f = |q: &Coordinates| -> Result<Vector2<f64>, String> {
        let c = contacts_at(p, back, body, q)?;
        Ok(Vector2::new(c[A4].stroke, c[A5].stroke) - strokes)
    };
    let mut q = *q_ref;
    for _ in 0..50 {
        let r = f(&q)?;
        if r.amax() < 1e-12 {
            return Ok(q);
        }
        let mut j = Matrix2::zeros();
        for (col, idx) in [1usize, 4].into_iter().enumerate() {
            let h = 1e-7;
            let (mut qp, mut qm) = (q, q);
            qp[idx] += h;
            qm[idx] -= h;
            j.set_column(col, &((f(&qp)? - f(&qm)?) / (2.0 * h)));
        }
        let d = j.lu().solve(&(-r)).ok_or("singular stroke Jacobian")?;
        q[1] += d[0];
        q[4] += d[1];
    }
    Err("rigid kinematics did not converge".into())
}

/// Surface slope `dz/dy` (the back surface's AP coordinate along CC) from the outward normal.
fn slope(c: &MeshContact) -> f64 {
    -c.normal.y / c.normal.z
}

/// The back pair's contact geometry at rest: (y, z, slope dz/dy) of A4 and A5, m.
struct Back {
    y: [f64; 2],
    z: [f64; 2],
    s: [f64; 2],
}

impl Back {
    fn from(c: &[MeshContact; COUNT]) -> Self {
        Back {
            y: [c[A4].point.y, c[A5].point.y],
            z: [c[A4].point.z, c[A5].point.z],
            s: [slope(&c[A4]), slope(&c[A5])],
        }
    }

    /// First-order rotation about x per unit of CC offset, rad/m, of three rigid pictures:
    /// * `spacing`: the head translated by `t_y` with the body and turned (and moved in z)
    ///   until both contacts are back on the surface, the CC slide free: `(s5 - s4) / (y5 - y4)`;
    /// * `chain`: the same with the chain's constraint (no CC joint: the head's CC motion is
    ///   `t_y` minus its rotation about the condyle times the contact's depth below it),
    ///   `(s5 - s4) / ((y5 - y4) + s5 (z5 - zc) - s4 (z4 - zc))`;
    /// * `material(a)`: the point contacts of Eq. (6-32), cast at a head placed with rotation
    ///   `a` (rad per m of offset) about the condyle and kept at those material points by the
    ///   equilibrium (strokes restored by a rotation across the spacing):
    ///   `((s5 - s4) - a (s5 (z5 - zc) - s4 (z4 - zc))) / (y5 - y4)`.
    fn spacing(&self) -> f64 {
        (self.s[1] - self.s[0]) / (self.y[1] - self.y[0])
    }
    fn lever(&self) -> f64 {
        let zc = C1_SKULL_POINT.z;
        self.s[1] * (self.z[1] - zc) - self.s[0] * (self.z[0] - zc)
    }
    fn chain(&self) -> f64 {
        (self.s[1] - self.s[0]) / ((self.y[1] - self.y[0]) + self.lever())
    }
    fn material(&self, a: f64) -> f64 {
        ((self.s[1] - self.s[0]) - a * self.lever()) / (self.y[1] - self.y[0])
    }
}

/// The reference: input of Eq. (7-38) at the placed head, its equilibrium and the skull pose.
struct Reference {
    u: PerActuator,
    q: Coordinates,
    pose: Pose,
    strokes: Vector2<f64>,
    contacts: [MeshContact; COUNT],
    forces: PerActuator,
    cfg: Configuration,
}

/// Table 7-4's fixation (Table 5-3 moments, pistons held at the reference input; worst
/// component, deg / mm) on `r`, as `Patient::fixation` measures it.
fn fixation(p: &Patient, r: &Reference) -> String {
    let modes = [
        ("extension 1.30", Vector3::new(-1.30, 0.0, 0.0)),
        ("lateral bending 0.64", Vector3::new(0.0, 0.0, 0.64)),
        ("axial rotation 0.43", Vector3::new(0.0, 0.43, 0.0)),
    ];
    modes
        .iter()
        .map(|(name, m)| match p.fixation(&r.cfg, &r.u, m) {
            Ok((_, d)) => format!(
                "{name} {:.3} / {:.3}",
                d.fixed_rows::<3>(0).amax() / DEG,
                d.fixed_rows::<3>(3).amax() * 1e3
            ),
            Err(e) => format!("{name}: {e}"),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

fn reference(p: &Patient, back: Option<&HeadNeckMesh>) -> Result<Reference, String> {
    let q0 = placed(p, &Pose::zeros())?;
    let cfg = configuration_at(p, back, &Pose::zeros(), &q0)?;
    let c = cfg.contacts;
    let r = p.reference_at(cfg).map_err(|e| e.to_string())?;
    let (q, _) = equilibrium(p, &r.configuration, &r.input, &r.q)?;
    Ok(Reference {
        cfg: r.configuration.clone(),
        u: r.input,
        q,
        pose: skull(p, &Pose::zeros(), &q),
        strokes: Vector2::new(c[A4].stroke, c[A5].stroke),
        contacts: c,
        forces: r.forces,
    })
}

/// Part (a) for one patient / back surface: the table of pose changes per mm, and the fitted
/// rotation about x per mm of each reading (least squares through the origin over OFFSETS).
fn part_a(p: &Patient, back: Option<&HeadNeckMesh>, r: &Reference, verbose: bool) -> [f64; 5] {
    let names = [
        "placed (Eq. 6-20)",
        "equilibrium (placed contacts)",
        "head rigid with the body",
        "contacts re-cast at eq.",
        "rigid kinematics (strokes kept)",
    ];
    let mut sxy = [0.0; 5];
    let mut sxx = [0.0; 5];
    for &mm in &OFFSETS {
        let body = cc(mm);
        // Each reading on its own: a failure of one (named) leaves the others.
        let at = |what: &'static str| move |e: String| format!("{what}: {e}");
        let qp = placed(p, &body).map_err(at("placement"));
        let main = qp.clone().and_then(|qp| {
            let cfg = configuration_at(p, back, &body, &qp).map_err(at("placed contacts"))?;
            let (qe, margin) = equilibrium(p, &cfg, &r.u, &qp).map_err(at("equilibrium"))?;
            Ok((qp, cfg.strokes(), qe, margin))
        });
        let rigid_cfg = configuration_at(p, back, &body, &r.q).map_err(at("rigid contacts"));
        if verbose {
            if let Ok(c) = &rigid_cfg {
                let st = c.strokes();
                println!(
                    "  t_y {mm:+.1} mm: strokes with the head rigid with the body A4 {:.3} A5 {:.3} mm",
                    st[A4] * 1e3,
                    st[A5] * 1e3
                );
            }
        }
        let rigid = rigid_cfg.and_then(|c| {
            equilibrium(p, &c, &r.u, &r.q)
                .map(|e| e.0)
                .map_err(at("rigid-head equilibrium"))
        });
        let fixed = main.clone().and_then(|(_, _, qe, _)| {
            recast_fixed_point(p, back, &body, &r.u, &qe).map_err(at("re-cast fixed point"))
        });
        let kept =
            keep_back_strokes(p, back, &body, &r.q, &r.strokes).map_err(at("rigid kinematics"));
        if verbose {
            match (&main, &fixed) {
                (Ok((qp, st, _, margin)), f) => println!(
                    "  t_y {mm:+.1} mm: placed q = [{:+.3} mm {:+.3} mm {:+.3} {:+.3} {:+.3} deg]; \
                     strokes at the placed head A4 {:.3} A5 {:.3} mm (ref {:.3} / {:.3}); \
                     eq. stability margin {:.1}; re-cast fixed point {}",
                    qp[0] * 1e3,
                    qp[1] * 1e3,
                    qp[2] / DEG,
                    qp[3] / DEG,
                    qp[4] / DEG,
                    st[A4] * 1e3,
                    st[A5] * 1e3,
                    r.strokes[0] * 1e3,
                    r.strokes[1] * 1e3,
                    margin,
                    match f {
                        Ok((_, its)) => format!("in {its} iterations"),
                        Err(_) => "failed".into(),
                    }
                ),
                (Err(e), _) => println!("  t_y {mm:+.1} mm: {e}"),
            }
        }
        let readings: [Result<Coordinates, String>; 5] =
            [qp, main.map(|m| m.2), rigid, fixed.map(|f| f.0), kept];
        for (k, q) in readings.iter().enumerate() {
            match q {
                Ok(q) => {
                    let d = skull(p, &body, q) - r.pose;
                    if verbose {
                        println!("    {:<32} {}", names[k], per_mm(&d, mm));
                    }
                    sxy[k] += mm * d[0] / DEG;
                    sxx[k] += mm * mm;
                }
                Err(e) => println!("  t_y {mm:+.1} mm, {}: {e}", names[k]),
            }
        }
    }
    let fit: [f64; 5] = std::array::from_fn(|k| sxy[k] / sxx[k]);
    println!("  rotation about x (LR), least-squares slope over t_y = +-0.5, 1, 2 mm:");
    for k in 0..5 {
        println!("    {:<32} {:+.3} deg/mm", names[k], fit[k]);
    }
    fit
}

/// Part (b): the first-order estimates with the contact slopes of `b`.
fn part_b(label: &str, b: &Back, placement_rotation: f64) {
    let d = |v: f64| v / DEG * 1e-3; // rad/m -> deg/mm
    println!(
        "  {label}: inclinations A4 {:.1} deg, A5 {:.1} deg (slopes dz/dy {:+.4} / {:+.4}); \
         contacts y {:.1} / {:.1} mm, z {:.1} / {:.1} mm; lever term s5 (z5 - zc) - s4 (z4 - zc) \
         = {:+.1} mm",
        b.s[0].atan().abs() / DEG,
        b.s[1].atan().abs() / DEG,
        b.s[0],
        b.s[1],
        b.y[0] * 1e3,
        b.y[1] * 1e3,
        b.z[0] * 1e3,
        b.z[1] * 1e3,
        b.lever() * 1e3
    );
    println!(
        "    slopes over the spacing (CC slide free)        {:+.3} deg/mm",
        d(b.spacing())
    );
    println!(
        "    rigid, the chain's CC constraint               {:+.3} deg/mm",
        d(b.chain())
    );
    println!(
        "    point contacts cast at the placed head ({:+.3} deg/mm placement rotation) {:+.3} deg/mm",
        d(placement_rotation),
        d(b.material(placement_rotation))
    );
}

/// The thesis' Fig. 5-3 inclinations put on our contact points: A4 (theta2 = 12.5 deg, below
/// the most posterior point: the surface rises anteriorly going caudally, dz/dy < 0), A5
/// (theta1 = 18.8 deg, dz/dy > 0).
fn thesis_back(ours: &Back) -> Back {
    Back {
        y: ours.y,
        z: ours.z,
        s: [-(12.5 * DEG).tan(), (18.8 * DEG).tan()],
    }
}

/// What part (e) counts over the trials.
#[derive(Default)]
struct FirstCorrection {
    /// Trials whose first correction ran.
    ran: usize,
    /// Shortened by the step check; of them with no stable nominal equilibrium at the whole
    /// step; the sum of their step scales.
    shortened: usize,
    unstable: usize,
    scale: f64,
    /// Sums of the skull's rx^2 before and after the first correction (rad^2), and the trials
    /// after which the plant has an equilibrium.
    before: f64,
    after: f64,
    after_n: usize,
    /// What failed, per trial.
    failures: Vec<String>,
}

/// Part (e): the first correction of the closed loop on `trials` draws of Eq. (7-39) (seeds
/// 3900..; the standard normals of `(rz, tx, ty)` scaled by `sd`, Eq. 7-39's SDs by default).
fn part_e(plant: &Patient, trials: usize, sd: [f64; 3]) -> FirstCorrection {
    let mut p = plant.clone();
    p.rois = vec![controller::Roi::Body, controller::Roi::Skull];
    let mut settings = Settings::thesis(2);
    settings.require_observability = true;
    let mut fc = FirstCorrection::default();
    for t in 0..trials {
        let mut rng = ChaCha8Rng::seed_from_u64(3900 + t as u64);
        let mut pb = Pose::zeros();
        let z: [f64; 3] = std::array::from_fn(|_| rng.sample(StandardNormal));
        pb[2] = z[0] * sd[0];
        pb[3] = z[1] * sd[1];
        pb[4] = z[2] * sd[2];
        let fail = |fc: &mut FirstCorrection, what: &str| {
            fc.failures.push(format!(
                "trial {t} (rz {:+.2} deg, tx {:+.2}, ty {:+.2} mm): {what}",
                pb[2] / DEG,
                pb[3] * 1e3,
                pb[4] * 1e3
            ))
        };
        let mut nominal = Nominal::new(p.clone());
        let Ok(r0) = nominal.patient.reference() else {
            fail(&mut fc, "reference");
            continue;
        };
        let u0 = controller::input(&Pose::zeros(), &r0.input);
        let x0 = controller::state(&Pose::zeros(), &Pose::zeros(), &r0.q);
        let reference = NominalModel::output(&nominal.patient, &x0, &u0);
        let Ok(mut c) = Controller::new(&nominal, settings.clone(), reference.clone(), u0) else {
            fail(&mut fc, "controller");
            continue;
        };
        let mut truth = p.clone();
        truth.body_offset = pb;
        let Ok(cfg) = truth.configure(&pb) else {
            fail(&mut fc, "plant placement");
            continue;
        };
        let Ok(sol) = truth.solve(&cfg, &Pose::zeros(), &r0.input, &Vector3::zeros()) else {
            fail(&mut fc, "plant equilibrium before");
            continue;
        };
        let q = sol.equilibrium.q;
        let u = *c.input();
        let (couch, um) = (controller::couch_command_of(&u), controller::pistons_of(&u));
        let x = controller::state(&couch, &pb, &q);
        let y = NominalModel::output(&truth, &x, &u);
        let rx0 = y[6] - reference[6];
        let mut meas = y.clone();
        for i in 0..meas.len() {
            let sd = if i % 6 < 3 { 0.3 * DEG } else { 0.4e-3 };
            let z: f64 = rng.sample(StandardNormal);
            meas[i] += sd * z;
        }
        let Ok(f) = NominalModel::forces(&truth, &q, &um) else {
            fail(&mut fc, "plant forces");
            continue;
        };
        let mut forces = f.force;
        for f in forces.iter_mut() {
            let z: f64 = rng.sample(StandardNormal);
            *f += z;
        }
        nominal.patient.body_offset = controller::body_of(&c.estimate().expect("observer on").x);
        let obs = Observation {
            poses: (0..2)
                .map(|i| meas.fixed_rows::<6>(6 * i).into_owned())
                .collect(),
            valid: vec![true; 2],
            forces,
            couch_pose: couch,
            kill: false,
        };
        let Ok(out) = c.step(&nominal, &obs) else {
            fail(&mut fc, "controller step");
            continue;
        };
        fc.ran += 1;
        fc.before += rx0 * rx0;
        // The plant after the first correction (from its last equilibrium).
        let u1 = *c.input();
        let (couch1, um1) = (
            controller::couch_command_of(&u1),
            controller::pistons_of(&u1),
        );
        match truth.solve_from(&cfg, &couch1, &um1, &Vector3::zeros(), &q) {
            Ok(s1) => {
                let x1 = controller::state(&couch1, &pb, &s1.equilibrium.q);
                let y1 = NominalModel::output(&truth, &x1, &u1);
                fc.after += (y1[6] - reference[6]).powi(2);
                fc.after_n += 1;
            }
            Err(_) => fail(&mut fc, "plant equilibrium after"),
        }
        if out.step_scale < 1.0 {
            shortened(&mut fc, &nominal, &u, &out, (t, &pb, rx0));
        }
    }
    fc
}

/// Which CC offsets (-8..8 mm) the placed head's equilibrium at the reference input holds
/// (found and stable).
/// A first correction the step check shortened, counted in `fc`; asked again at alpha = 1
/// (as `cradle compare` asks it, [`StepTrial`]), and the first three with no stable nominal
/// equilibrium at the whole step printed with trial `t`'s body offset `pb` and skull `rx0`.
fn shortened(
    fc: &mut FirstCorrection,
    nominal: &Nominal,
    u: &controller::Input,
    out: &controller::StepOutput,
    (t, pb, rx0): (usize, &Pose, f64),
) {
    fc.shortened += 1;
    fc.scale += out.step_scale;
    let Some(step) = StepTrial::new(nominal, u, out) else {
        return;
    };
    if let Err(e) = step.at(1.0) {
        fc.unstable += 1;
        if fc.unstable <= 3 {
            let du = step.du;
            println!(
                "    trial {t}: body offset [rz {:+.2} deg, tx {:+.2}, ty {:+.2} mm]; skull rx before {:+.2} deg; \
                 whole step: couch [{:+.2} {:+.2} {:+.2}] deg [{:+.2} {:+.2} {:+.2}] mm, pistons {:+.3?}; \
                 kept {:.2}; the nominal model at the whole step: {e}",
                pb[2] / DEG,
                pb[3] * 1e3,
                pb[4] * 1e3,
                rx0 / DEG,
                du[0] / DEG,
                du[1] / DEG,
                du[2] / DEG,
                du[3] * 1e3,
                du[4] * 1e3,
                du[5] * 1e3,
                du.fixed_rows::<8>(6).as_slice(),
                out.step_scale
            );
        }
    }
}

fn held_range(p: &Patient, back: Option<&HeadNeckMesh>, r: &Reference) -> String {
    let held: Vec<String> = (-8..=8)
        .map(|k| {
            let body = cc(k as f64);
            let ok = placed(p, &body)
                .and_then(|q| {
                    let c = configuration_at(p, back, &body, &q)?;
                    equilibrium(p, &c, &r.u, &q)
                })
                .is_ok_and(|(_, margin)| margin > 0.0);
            format!("{k:+}{}", if ok { "" } else { " FAILS" })
        })
        .collect();
    format!("stable equilibrium at t_y (mm): {}", held.join(", "))
}

/// Part (d) for one back surface `back`: the device refitted for the back pair (base plates
/// 10 mm behind the new contacts, as `patient::model::fitted_layout`), its reference, part (a)
/// and the first-order estimates.
fn back_variant(p: &Patient, back: &HeadNeckMesh) {
    let mut v = p.clone();
    let c0 = contacts_at(p, Some(back), &Pose::zeros(), &Coordinates::zeros()).unwrap();
    for i in [A4, A5] {
        v.layout[i].point = c0[i].point;
        v.layout[i].base = c0[i].point - patient::model::BASE_GAP * v.layout[i].axis;
        v.layout[i].link = c0[i].geometry.link;
    }
    match reference(&v, Some(back)) {
        Ok(rv) => {
            let bv = Back::from(&rv.contacts);
            println!(
                "  reference forces A4 {:.2} N, A5 {:.2} N; contacts A4 {:.1?} A5 {:.1?} mm on {:?} / {:?}",
                rv.forces[A4],
                rv.forces[A5],
                (rv.contacts[A4].point * 1e3).as_slice(),
                (rv.contacts[A5].point * 1e3).as_slice(),
                rv.contacts[A4].geometry.link,
                rv.contacts[A5].geometry.link
            );
            println!("  fixation (Table 7-4, deg / mm): {}", fixation(&v, &rv));
            println!("  {}", held_range(&v, Some(back), &rv));
            let f = part_a(&v, Some(back), &rv, false);
            part_b("this back surface", &bv, f[0] * DEG * 1e3);
        }
        Err(e) => println!("  no reference: {e}"),
    }
}

/// (b) First-order estimates from the back contacts' slopes, with the placement's own
/// rotation per mm (measured in (a) if it ran).
fn section_b(p: &Patient, r: &Reference, ours: &Back, fit: &[f64; 5]) {
    println!("\n## (b) first-order estimates from the back contacts' slopes");
    // The placement's own rotation per mm (measured in (a), else measured here).
    let a_p = if fit[0].is_finite() {
        fit[0] * DEG * 1e3
    } else {
        let q = placed(p, &cc(1.0)).unwrap();
        (skull(p, &cc(1.0), &q) - r.pose)[0] * 1e3
    };
    part_b("ours (generated mesh)", ours, a_p);
    part_b(
        "thesis' inclinations (Fig. 5-3) at our contacts",
        &thesis_back(ours),
        a_p,
    );
    part_b(
        "thesis' inclinations, head kept level by the placement",
        &thesis_back(ours),
        0.0,
    );
    part_b("ours, head kept level by the placement", ours, 0.0);
}

/// (c) The placement weighting L of Eq. (6-20): its rotation scale.
fn section_c(p: &Patient, r: &Reference, ours: &Back) {
    println!(
        "\n## (c) the placement weighting L of Eq. (6-20): rotation scale (default 2 deg per 1 mm)"
    );
    for rot_deg in [0.25, 0.5, 1.0, 2.0, 4.0] {
        let mut v = p.clone();
        v.placement = PlacementSettings {
            scale: Pose::new(
                rot_deg * DEG,
                rot_deg * DEG,
                rot_deg * DEG,
                1e-3,
                1e-3,
                1e-3,
            ),
            ..PlacementSettings::default()
        };
        println!("L rotations {rot_deg} deg:");
        println!("  {}", held_range(&v, None, r));
        let f = part_a(&v, None, r, false);
        println!(
            "    first-order (point contacts at the placed head) {:+.3} deg/mm",
            ours.material(f[0] * DEG * 1e3) / DEG * 1e-3
        );
    }
}

/// (c) The CC location left out of Eq. (6-20).
fn section_c_cc(p: &Patient, r: &Reference, ours: &Back) {
    // The CC location left out of Eq. (6-20) (no actuator acts along CC, so a CC error
    // does not take the head from between the actuators): L's CC entry 1 km.
    let mut v = p.clone();
    v.placement.scale[4] = 1e3;
    println!("L = 2 deg : 1 mm, CC location not weighted (L_y = 1 km):");
    println!("  {}", held_range(&v, None, r));
    let f = part_a(&v, None, r, false);
    println!(
        "    first-order (point contacts at the placed head) {:+.3} deg/mm",
        ours.material(f[0] * DEG * 1e3) / DEG * 1e-3
    );
}

/// (d) Other back surfaces for the back pair.
fn section_d(p: &Patient) {
    println!("\n## (d) other back surfaces for the back pair (the side actuators keep the generated head)");
    // Our shape on a finer mesh (the analytic ellipsoid's slopes, not the 64-segment
    // facets'); and an ellipsoid through the Table 5-2 heights with the thesis' Fig. 5-3
    // inclinations and this head's AP semi-axis (the anatomy::actuator note: centre
    // y = 176 mm, height 272 mm). Used for the back pair only: on the thesis-shaped head
    // A1's axis would meet the head instead of the neck.
    let thesis_shape = Shape {
        head_centre: Vector3::new(0.0, 0.176, 0.010),
        head_semi_axes: Vector3::new(0.076, 0.136, 0.095),
        ..Shape::default()
    };
    let mut level = p.clone();
    let rl = 0.25 * DEG;
    level.placement.scale = Pose::new(rl, rl, rl, 1e-3, 1e-3, 1e-3);
    for (label, shape, base) in [
        (
            "our shape, 256 segments (analytic slopes)",
            Shape::default(),
            p,
        ),
        (
            "thesis' inclinations (12.5 deg at A4, 18.8 deg at A5)",
            thesis_shape,
            p,
        ),
        (
            "thesis' inclinations, placement L = 0.25 deg : 1 mm",
            thesis_shape,
            &level,
        ),
    ] {
        println!("### {label}");
        back_variant(base, &HeadNeckMesh::generate(shape, 256));
    }
}

/// (e) The first correction in the closed loop, per placement and body-offset SD.
fn section_e(p: &Patient, trials: usize) {
    println!("\n## (e) first correction, closed loop (FC on, observer, body + skull, noise), {trials} draws of Eq. (7-39)");
    let mut level = p.clone();
    let r = 0.25 * DEG;
    level.placement.scale = Pose::new(r, r, r, 1e-3, 1e-3, 1e-3);
    let mut no_cc_l = p.clone();
    no_cc_l.placement.scale[4] = 1e3;
    let eq = [DEG, 5f64.sqrt() * 1e-3, 5f64.sqrt() * 1e-3];
    let no_cc = [eq[0], eq[1], 0.0];
    let cc_only = [0.0, 0.0, eq[2]];
    for (name, v, sd) in [
        ("default placement (L = 2 deg : 1 mm), Eq. 7-39", p, eq),
        ("placement L = 0.25 deg : 1 mm, Eq. 7-39", &level, eq),
        (
            "placement without the CC location (L_y = 1 km), Eq. 7-39",
            &no_cc_l,
            eq,
        ),
        ("default placement, CC SD 0", p, no_cc),
        ("default placement, CC only", p, cc_only),
        ("placement L = 0.25 deg : 1 mm, CC only", &level, cc_only),
        (
            "placement without the CC location, CC only",
            &no_cc_l,
            cc_only,
        ),
    ] {
        println!("  {name}:");
        let f = part_e(v, trials, sd);
        println!(
            "    {} of {trials} trials ran; skull rx RMS before {:.3} deg, after the first correction {:.3} deg ({} trials); \
             shortened {} (mean step scale {:.2}), no stable nominal equilibrium at the whole step in {}{}",
            f.ran,
            (f.before / f.ran.max(1) as f64).sqrt() / DEG,
            (f.after / f.after_n.max(1) as f64).sqrt() / DEG,
            f.after_n,
            f.shortened,
            f.scale / f.shortened.max(1) as f64,
            f.unstable,
            if f.failures.is_empty() {
                String::new()
            } else {
                format!("; failed: {}", f.failures.join(", "))
            }
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let parts = args
        .iter()
        .position(|a| a == "--parts")
        .and_then(|i| args.get(i + 1))
        .cloned()
        .unwrap_or_else(|| "abcde".into());
    let trials: usize = args
        .iter()
        .position(|a| a == "--trials")
        .and_then(|i| args.get(i + 1))
        .map(|v| v.parse().expect("a whole number after --trials"))
        .unwrap_or(40);
    let t = Arc::new(MechanicsTables::generate(Contact::NoSlip, &TableSpec::default()).unwrap());
    let m = Membranes::table_5_7(&MembraneModel::Physical(t)).unwrap();
    let p = Patient::new(m, Parameters::default()).unwrap();
    let r = reference(&p, None).expect("reference");
    let ours = Back::from(&r.contacts);
    println!(
        "# CC body offset sensitivity; reference forces A4 {:.2} N, A5 {:.2} N; strokes {:.3} / {:.3} mm",
        r.forces[A4],
        r.forces[A5],
        r.strokes[0] * 1e3,
        r.strokes[1] * 1e3
    );
    println!("  fixation (Table 7-4, deg / mm): {}", fixation(&p, &r));
    let mut fit = [f64::NAN; 5];
    if parts.contains('a') {
        println!(
            "\n## (a) skull pose change per mm of CC body offset, pistons at the reference input"
        );
        fit = part_a(&p, None, &r, true);
    }
    if parts.contains('b') {
        section_b(&p, &r, &ours, &fit);
    }
    if parts.contains('c') {
        section_c(&p, &r, &ours);
    }
    if parts.contains('c') {
        section_c_cc(&p, &r, &ours);
    }
    if parts.contains('d') {
        section_d(&p);
    }
    if parts.contains('e') {
        section_e(&p, trials);
    }
}
