//! The FMU variables read and written around one iteration: the inputs gathered into an
//! [`Entry`], the planned and reference poses, and the [`Outcome`] written to the outputs.

use super::*;

impl ControllerVars {
    pub(crate) fn entry(&self, rois: &[usize]) -> Entry {
        let all = [
            [
                self.measured_body_rx,
                self.measured_body_ry,
                self.measured_body_rz,
                self.measured_body_tx,
                self.measured_body_ty,
                self.measured_body_tz,
            ],
            [
                self.measured_c5_rx,
                self.measured_c5_ry,
                self.measured_c5_rz,
                self.measured_c5_tx,
                self.measured_c5_ty,
                self.measured_c5_tz,
            ],
            [
                self.measured_c2_rx,
                self.measured_c2_ry,
                self.measured_c2_rz,
                self.measured_c2_tx,
                self.measured_c2_ty,
                self.measured_c2_tz,
            ],
            [
                self.measured_skull_rx,
                self.measured_skull_ry,
                self.measured_skull_rz,
                self.measured_skull_tx,
                self.measured_skull_ty,
                self.measured_skull_tz,
            ],
        ];
        let valid = [
            self.valid_body,
            self.valid_c5,
            self.valid_c2,
            self.valid_skull,
        ];
        Entry {
            poses: rois.iter().map(|&i| all[i]).collect(),
            valid: rois.iter().map(|&i| valid[i]).collect(),
            forces: [
                self.force_1,
                self.force_2,
                self.force_3,
                self.force_4,
                self.force_5,
                self.force_6,
                self.force_7,
                self.force_8,
            ],
            couch: self.couch_pose(),
            kill: self.kill_switch,
            new_fraction: self.new_fraction,
        }
    }

    /// The planned poses `planned_<roi>_<axis>` of all four ROIs (body, c5, c2, skull).
    pub(crate) fn planned(&self) -> [[f64; 6]; 4] {
        [
            [
                self.planned_body_rx,
                self.planned_body_ry,
                self.planned_body_rz,
                self.planned_body_tx,
                self.planned_body_ty,
                self.planned_body_tz,
            ],
            [
                self.planned_c5_rx,
                self.planned_c5_ry,
                self.planned_c5_rz,
                self.planned_c5_tx,
                self.planned_c5_ty,
                self.planned_c5_tz,
            ],
            [
                self.planned_c2_rx,
                self.planned_c2_ry,
                self.planned_c2_rz,
                self.planned_c2_tx,
                self.planned_c2_ty,
                self.planned_c2_tz,
            ],
            [
                self.planned_skull_rx,
                self.planned_skull_ry,
                self.planned_skull_rz,
                self.planned_skull_tx,
                self.planned_skull_ty,
                self.planned_skull_tz,
            ],
        ]
    }

    /// The reference poses of all four ROIs (body, c5, c2, skull).
    pub(crate) fn set_reference(&mut self, r: &[[f64; 6]; 4]) {
        [
            &mut self.reference_body_rx,
            &mut self.reference_body_ry,
            &mut self.reference_body_rz,
            &mut self.reference_body_tx,
            &mut self.reference_body_ty,
            &mut self.reference_body_tz,
        ]
        .into_iter()
        .zip(r[0])
        .for_each(|(o, v)| *o = v);
        [
            &mut self.reference_c5_rx,
            &mut self.reference_c5_ry,
            &mut self.reference_c5_rz,
            &mut self.reference_c5_tx,
            &mut self.reference_c5_ty,
            &mut self.reference_c5_tz,
        ]
        .into_iter()
        .zip(r[1])
        .for_each(|(o, v)| *o = v);
        [
            &mut self.reference_c2_rx,
            &mut self.reference_c2_ry,
            &mut self.reference_c2_rz,
            &mut self.reference_c2_tx,
            &mut self.reference_c2_ty,
            &mut self.reference_c2_tz,
        ]
        .into_iter()
        .zip(r[2])
        .for_each(|(o, v)| *o = v);
        [
            &mut self.reference_skull_rx,
            &mut self.reference_skull_ry,
            &mut self.reference_skull_rz,
            &mut self.reference_skull_tx,
            &mut self.reference_skull_ty,
            &mut self.reference_skull_tz,
        ]
        .into_iter()
        .zip(r[3])
        .for_each(|(o, v)| *o = v);
    }

    pub(crate) fn couch_pose(&self) -> [f64; 6] {
        [
            self.couch_rx,
            self.couch_ry,
            self.couch_rz,
            self.couch_tx,
            self.couch_ty,
            self.couch_tz,
        ]
    }

    pub(crate) fn pistons(&self) -> [f64; ACTUATORS] {
        [
            self.piston_1,
            self.piston_2,
            self.piston_3,
            self.piston_4,
            self.piston_5,
            self.piston_6,
            self.piston_7,
            self.piston_8,
        ]
    }

    pub(crate) fn couch_command(&self) -> [f64; 6] {
        [
            self.couch_command_rx,
            self.couch_command_ry,
            self.couch_command_rz,
            self.couch_command_tx,
            self.couch_command_ty,
            self.couch_command_tz,
        ]
    }

    pub(crate) fn predicted_forces(&self) -> [f64; ACTUATORS] {
        [
            self.predicted_force_1,
            self.predicted_force_2,
            self.predicted_force_3,
            self.predicted_force_4,
            self.predicted_force_5,
            self.predicted_force_6,
            self.predicted_force_7,
            self.predicted_force_8,
        ]
    }

    /// Write an outcome, with the face's own safety net: every output finite (a non-finite
    /// value keeps the previous output), pistons in [0, 1] ([`face::safe_command`]), and with
    /// the kill switch pistons 0 and the couch commanded to its current pose (if that is
    /// finite).
    pub(crate) fn set_outputs(&mut self, o: &Outcome) {
        let previous = controller::input(
            &Pose::from(self.couch_command()),
            &Pistons::from(self.pistons()),
        );
        let command = face::safe_command(&previous, &o.command);
        let mut couch: [f64; 6] = controller::couch_command_of(&command).into();
        let mut pistons: [f64; ACTUATORS] = controller::pistons_of(&command).into();
        let mut forces: [f64; ACTUATORS] =
            face::finite_or_previous(&Pistons::from(self.predicted_forces()), &o.predicted_force)
                .into();
        if self.kill_switch {
            pistons = [0.0; ACTUATORS];
            forces = [0.0; ACTUATORS];
            let pose = self.couch_pose();
            if pose.iter().all(|v| v.is_finite()) {
                couch = pose;
            }
        }
        [
            &mut self.couch_command_rx,
            &mut self.couch_command_ry,
            &mut self.couch_command_rz,
            &mut self.couch_command_tx,
            &mut self.couch_command_ty,
            &mut self.couch_command_tz,
        ]
        .into_iter()
        .zip(couch)
        .for_each(|(o, v)| *o = v);
        [
            &mut self.piston_1,
            &mut self.piston_2,
            &mut self.piston_3,
            &mut self.piston_4,
            &mut self.piston_5,
            &mut self.piston_6,
            &mut self.piston_7,
            &mut self.piston_8,
        ]
        .into_iter()
        .zip(pistons)
        .for_each(|(o, v)| *o = v);
        [
            &mut self.predicted_force_1,
            &mut self.predicted_force_2,
            &mut self.predicted_force_3,
            &mut self.predicted_force_4,
            &mut self.predicted_force_5,
            &mut self.predicted_force_6,
            &mut self.predicted_force_7,
            &mut self.predicted_force_8,
        ]
        .into_iter()
        .zip(forces)
        .for_each(|(o, v)| *o = v);
        self.status = if self.kill_switch {
            status_code(Status::Released)
        } else {
            o.status
        };
        self.repeat_measurement = o.repeat && !self.kill_switch;
        self.status_text.clone_from(&o.text);
    }
}
