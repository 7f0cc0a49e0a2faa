//! An affine nominal model with the thesis' structure, for tests and benchmarks. Not physics.
//!
//! The neck is a linear spring `K_neck` (5x5) held by eight linear membrane springs `k_i`
//! acting along the joint-space directions `g_i` (rows of `G`, 8x5): the compression of
//! actuator i is `s u_i - g_i^T (q - q_ref)`, its force `F_i = F0_i + k_i (s (u_i - u_ref) - g_i^T dq)`.
//! Static equilibrium `K_neck dq = G^T dF` gives
//! `dq/du^m = (K_neck + G^T K G)^-1 G^T K s`. The side actuators come in opposing pairs
//! (1,2), (3,4), (5,6) with `g_2 = -g_1` etc. and equal stiffness, so their columns of
//! `dq/du^m` are equal and opposite: rank 5 with a 3-dimensional null space (Eq. 7-18, and
//! "it is possible to change the clamping force without changing its position", Section 7-3-1).
//! The couch and the body offset act on `q` through small fixed matrices (Section 6-3: "the
//! influence ... is small"). The ROI poses are `p^c + p^b + c_i0 + J_i dq` (a linear pose
//! sum). The body ROI is the base of the chain (`J = 0`); C2 does not depend on the last
//! coordinate (rank 4); the skull's random `J` has rank 5 (Eq. 7-11).
//!
//! Parameters (Section 7-5-4): neck length `L` moves the skull along the neck (CC axis) one to
//! one; head mass `m` adds a gravity load `tau_g (m - m_0)` to the equilibrium.
//!
//! Force rank: the spring model gives `rank N_k = 8` (all singular values clearly non-zero).
//! The thesis states `rank N_k = 5`, "the two back actuators and three independent side
//! actuators" (Section 7-3-2): the forces of an opposing pair change together. That is the limit
//! of a laterally free, antero-posteriorly rigid neck; [`LinearModel::with_paired_forces`] builds
//! it directly by replacing the two rows of each pair of `dF/dq` and `dF/du^m` by their mean,
//! which gives `rank N_k = 5` exactly.
//!
//! Random entries come from a fixed-seed SplitMix64, so the model is the same on every run.

use nalgebra::{DMatrix, DVector, Matrix5, Matrix5x6, Matrix6x5, SMatrix, Vector5};

use crate::model::{Equilibrium, Forces, ModelError, NominalModel, ParametricModel, Roi};
use crate::{Input, Joints, Pistons, Pose, State, ACTUATORS, JOINTS};

struct SplitMix(u64);
impl SplitMix {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        // uniform in [-1, 1)
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// The affine test model (see the module documentation).
#[derive(Debug, Clone)]
pub struct LinearModel {
    pub rois: Vec<Roi>,
    /// ROI poses at the reference configuration, `c_i(q_ref)`.
    pub c0: Vec<Pose>,
    /// Geometric Jacobians `J_i` (constant).
    pub jacobians: Vec<Matrix6x5<f64>>,
    pub q_ref: Joints,
    pub u_ref: Pistons,
    /// Actuator directions in joint space, rows `g_i^T` (m per unit of q).
    pub g: SMatrix<f64, ACTUATORS, JOINTS>,
    /// Membrane stiffness per actuator, N/m.
    pub k: Pistons,
    /// Piston stroke scale: compression per unit input, m.
    pub stroke: f64,
    pub k_neck: Matrix5<f64>,
    pub d_couch: Matrix5x6<f64>,
    pub d_body: Matrix5x6<f64>,
    /// Actuator forces at the reference, N.
    pub f0: Pistons,
    /// Nominal parameters `[neck length m, head mass kg]` (Eq. 7-40).
    pub theta0: [f64; 2],
    /// Joint load per kg of head mass, `tau_g` (N or N m per kg).
    pub tau_g: Joints,
    /// Pair rows of the force Jacobians averaged (`rank N_k = 5`, module docs).
    pub paired_forces: bool,
}

impl LinearModel {
    /// The thesis' simulated system: two ROIs, the body and the skull (Section 7-5-2).
    pub fn two_roi(seed: u64) -> Self {
        Self::new(&[Roi::Body, Roi::Skull], seed)
    }

    /// A model measuring `rois` (any of body, C5, C2, skull).
    pub fn new(rois: &[Roi], seed: u64) -> Self {
        let mut rng = SplitMix(seed);
        // Joint units: q1, q2 prismatic (m), q3..q5 revolute (rad).
        let lever = 0.1; // m, head-sized lever arm
        let mut skull = Matrix6x5::zeros();
        for c in 0..5 {
            for r in 0..6 {
                let v = rng.next();
                skull[(r, c)] = if c < 2 {
                    if r < 3 {
                        0.0
                    } else {
                        v
                    } // prismatic: translation only
                } else if r < 3 {
                    v
                } else {
                    lever * v
                };
            }
            // keep every column clearly non-zero
            skull[(if c < 2 { 3 + c } else { c - 2 }, c)] += 1.0;
        }
        let mut jacobians = Vec::new();
        let mut c0 = Vec::new();
        for roi in rois {
            let (j, c) = match roi {
                Roi::Body => (Matrix6x5::zeros(), Pose::zeros()),
                Roi::Skull => (skull, Pose::new(0.0, 0.0, 0.0, 0.0, 0.25, 0.05)),
                Roi::C2 => {
                    let mut j = skull * 0.6;
                    j.set_column(4, &nalgebra::Vector6::zeros());
                    (j, Pose::new(0.0, 0.0, 0.0, 0.0, 0.15, 0.04))
                }
                Roi::C5 => {
                    let mut j = skull * 0.3;
                    j.set_column(4, &nalgebra::Vector6::zeros());
                    j.set_column(3, &nalgebra::Vector6::zeros());
                    (j, Pose::new(0.0, 0.0, 0.0, 0.0, 0.08, 0.04))
                }
            };
            jacobians.push(j);
            c0.push(c);
        }
        // Actuator directions: pairs (1,2), (3,4), (5,6) opposite, back actuators 7, 8.
        let mut g = SMatrix::<f64, ACTUATORS, JOINTS>::zeros();
        let dir = |rng: &mut SplitMix, main: usize| {
            let mut v = Vector5::zeros();
            for i in 0..5 {
                v[i] = 0.3 * rng.next() * if i < 2 { 1.0 } else { lever };
            }
            v[main] += if main < 2 { 1.0 } else { lever };
            v
        };
        let mains = [0usize, 2, 3, 1, 4];
        for (pair, &main) in mains.iter().take(3).enumerate() {
            let v = dir(&mut rng, main);
            g.set_row(2 * pair, &v.transpose());
            g.set_row(2 * pair + 1, &(-v).transpose());
        }
        for (b, &main) in mains.iter().skip(3).enumerate() {
            let v = dir(&mut rng, main);
            g.set_row(6 + b, &v.transpose());
        }
        let mut k = Pistons::zeros();
        for pair in 0..3 {
            let kp = 1500.0 * (1.0 + 0.2 * rng.next());
            k[2 * pair] = kp;
            k[2 * pair + 1] = kp;
        }
        k[6] = 2000.0 * (1.0 + 0.2 * rng.next());
        k[7] = 2000.0 * (1.0 + 0.2 * rng.next());
        // Neck: translational ~ 2e3 N/m, bending ~ 1 N m/rad (Table 6-3 order of magnitude).
        let k_neck = Matrix5::from_diagonal(&Vector5::new(2000.0, 2000.0, 1.06, 1.06, 1.0));
        let mut d_couch = Matrix5x6::zeros();
        let mut d_body = Matrix5x6::zeros();
        for r in 0..5 {
            for c in 0..6 {
                d_couch[(r, c)] = 0.02 * rng.next();
                d_body[(r, c)] = 0.02 * rng.next();
            }
        }
        let mut f0 = Pistons::zeros();
        for pair in 0..3 {
            let f = 20.0 + 2.0 * rng.next();
            f0[2 * pair] = f;
            f0[2 * pair + 1] = f;
        }
        f0[6] = 22.0;
        f0[7] = 22.0;
        let tau_g = Vector5::new(0.0, 9.81 * 0.01, 9.81 * 0.02, 0.0, 9.81 * 0.01);
        Self {
            rois: rois.to_vec(),
            c0,
            jacobians,
            q_ref: Joints::zeros(),
            u_ref: Pistons::repeat(0.5),
            g,
            k,
            stroke: 0.01,
            k_neck,
            d_couch,
            d_body,
            f0,
            theta0: [0.194, 4.36],
            tau_g,
            paired_forces: false,
        }
    }

    /// The same model with `rank N_k = 5` (module docs).
    pub fn with_paired_forces(mut self) -> Self {
        self.paired_forces = true;
        self
    }

    /// Force Jacobians `(dF/dq, dF/du^m)`; with paired forces the rows of each opposing pair are
    /// replaced by `P` = their mean, applied to `dF/dq` and to `N_m = dF/dq dq/du^m + dF/du^m`.
    fn force_jacobians(
        &self,
    ) -> (
        SMatrix<f64, ACTUATORS, JOINTS>,
        SMatrix<f64, ACTUATORS, ACTUATORS>,
    ) {
        let kc = SMatrix::<f64, ACTUATORS, ACTUATORS>::from_diagonal(&self.k);
        let dq = -(kc * self.g);
        let du = kc * self.stroke;
        if !self.paired_forces {
            return (dq, du);
        }
        let mut pair = SMatrix::<f64, ACTUATORS, ACTUATORS>::identity();
        for p in 0..3 {
            for (r, c) in [
                (2 * p, 2 * p),
                (2 * p, 2 * p + 1),
                (2 * p + 1, 2 * p),
                (2 * p + 1, 2 * p + 1),
            ] {
                pair[(r, c)] = 0.5;
            }
        }
        let dq_p = pair * dq;
        let nm = pair * (dq * self.d_pistons() + du);
        (dq_p, nm - dq_p * self.d_pistons())
    }

    /// `(K_neck + G^T K G)`, the stiffness of the clamped neck.
    fn clamped_stiffness(&self) -> Matrix5<f64> {
        let kc = SMatrix::<f64, ACTUATORS, ACTUATORS>::from_diagonal(&self.k);
        self.k_neck + self.g.transpose() * kc * self.g
    }

    /// `dq/du^m = (K_neck + G^T K G)^-1 G^T K s`.
    pub fn d_pistons(&self) -> SMatrix<f64, JOINTS, ACTUATORS> {
        let kc = SMatrix::<f64, ACTUATORS, ACTUATORS>::from_diagonal(&self.k);
        let inv = self
            .clamped_stiffness()
            .try_inverse()
            .expect("clamped stiffness is SPD");
        inv * self.g.transpose() * kc * self.stroke
    }

    fn q_eq(&self, couch: &Pose, body: &Pose, pistons: &Pistons, mass: f64) -> Joints {
        let inv = self
            .clamped_stiffness()
            .try_inverse()
            .expect("clamped stiffness is SPD");
        self.q_ref
            + self.d_pistons() * (pistons - self.u_ref)
            + self.d_couch * couch
            + self.d_body * body
            + inv * self.tau_g * (mass - self.theta0[1])
    }

    fn output_at(&self, x: &State, q: &Joints, length: f64) -> DVector<f64> {
        let pc = crate::couch_of(x);
        let pb = crate::body_of(x);
        let mut y = DVector::zeros(6 * self.rois.len());
        for (i, roi) in self.rois.iter().enumerate() {
            let mut yi = pc + pb + self.c0[i] + self.jacobians[i] * (q - self.q_ref);
            if *roi == Roi::Skull {
                yi[4] += length - self.theta0[0]; // CC translation along the neck
            }
            y.rows_mut(6 * i, 6).copy_from(&yi);
        }
        y
    }

    /// The reference output `r`: all ROIs at `p^c = p^b = 0`, `q = q_ref` (Section 7-5-1 step 1).
    pub fn reference(&self) -> DVector<f64> {
        let x = crate::state(&Pose::zeros(), &Pose::zeros(), &self.q_ref);
        self.output_at(&x, &self.q_ref, self.theta0[0])
    }
}

impl NominalModel for LinearModel {
    fn rois(&self) -> &[Roi] {
        &self.rois
    }

    fn output(&self, x: &State, _u: &Input) -> DVector<f64> {
        self.output_at(x, &crate::joints_of(x), self.theta0[0])
    }

    fn kinematic_jacobians(&self, _q: &Joints) -> Vec<Matrix6x5<f64>> {
        self.jacobians.clone()
    }

    fn equilibrium(
        &self,
        couch: &Pose,
        body: &Pose,
        pistons: &Pistons,
    ) -> Result<Equilibrium, ModelError> {
        if !(couch
            .iter()
            .chain(body.iter())
            .chain(pistons.iter())
            .all(|v| v.is_finite()))
        {
            return Err(ModelError("non-finite argument to the equilibrium".into()));
        }
        Ok(Equilibrium {
            q: self.q_eq(couch, body, pistons, self.theta0[1]),
            d_couch: self.d_couch,
            d_body: self.d_body,
            d_pistons: self.d_pistons(),
        })
    }

    fn forces(&self, q: &Joints, pistons: &Pistons) -> Result<Forces, ModelError> {
        // Affine: F = F0 + dF/dq (q - q_ref) + dF/du^m (u^m - u_ref) (= k (s du - g^T dq)).
        let (d_joints, d_pistons) = self.force_jacobians();
        Ok(Forces {
            force: self.f0 + d_joints * (q - self.q_ref) + d_pistons * (pistons - self.u_ref),
            d_joints,
            d_pistons,
        })
    }
}

impl ParametricModel for LinearModel {
    fn parameter_names(&self) -> Vec<String> {
        vec!["neck_length [m]".into(), "head_mass [kg]".into()]
    }

    fn nominal_parameters(&self) -> DVector<f64> {
        DVector::from_row_slice(&self.theta0)
    }

    fn output_with_parameters(
        &self,
        x: &State,
        u: &Input,
        theta: &DVector<f64>,
    ) -> Result<DVector<f64>, ModelError> {
        if theta.len() != 2 {
            return Err(ModelError(format!(
                "expected 2 parameters, got {}",
                theta.len()
            )));
        }
        let q = self.q_eq(
            &crate::couch_command_of(u),
            &crate::body_of(x),
            &crate::pistons_of(u),
            theta[1],
        );
        Ok(self.output_at(x, &q, theta[0]))
    }
}

/// `d y / d theta` of [`LinearModel`] in closed form, for checking the finite differences.
pub fn analytic_parameter_jacobian(model: &LinearModel) -> DMatrix<f64> {
    let inv = model.clamped_stiffness().try_inverse().unwrap();
    let dq_dm = inv * model.tau_g;
    let mut h = DMatrix::zeros(6 * model.rois.len(), 2);
    for (i, roi) in model.rois.iter().enumerate() {
        if *roi == Roi::Skull {
            h[(6 * i + 4, 0)] = 1.0;
        }
        h.view_mut((6 * i, 1), (6, 1))
            .copy_from(&(model.jacobians[i] * dq_dm));
    }
    h
}
