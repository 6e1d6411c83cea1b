//! The spring's ports and tuning: the input and output tables, the step's reading of the
//! rig's targets and writing of the state, the [`Model`] implementation over the solve, and
//! the live-tuning parameters with their bounds.

use nalgebra::Vector6;

use crate::ports::port_table;
use crate::units::MM;
use crate::{AxisMode, Model, Port, StepStatus};

use super::kinematics::preload_of;
use super::solve::MAX_OUTER;
use super::{AX_Z, AXES, LeafSpring, SpringState};

const MODE_DOC: &str = "axis control mode: 0 displacement-driven, 1 force-driven";
const POS_IN_DOC: &str = "displacement setpoint (used when displacement-driven)";
const FORCE_IN_DOC: &str = "force setpoint (used when force-driven)";
const POS_OUT_DOC: &str = "axis displacement";
const FORCE_OUT_DOC: &str = "axis force (rig on spring)";

port_table! {
    /// Input ports: per axis its mode, displacement and force setpoint.
    pub mod inp {
        BRAKE_MODE = "brake.mode", "", super::MODE_DOC;
        BRAKE_X = "brake.x_mm", "mm", super::POS_IN_DOC;
        BRAKE_FX = "brake.fx_n", "N", super::FORCE_IN_DOC;
        Y_MODE = "y.mode", "", super::MODE_DOC;
        Y_Y = "y.y_mm", "mm", super::POS_IN_DOC;
        Y_FY = "y.fy_n", "N", super::FORCE_IN_DOC;
        Z_MODE = "z.mode", "", super::MODE_DOC;
        Z_Z = "z.z_mm", "mm", super::POS_IN_DOC;
        Z_FZ = "z.fz_n", "N", super::FORCE_IN_DOC;
        ROLL_MODE = "roll.mode", "", super::MODE_DOC;
        ROLL_ANGLE = "roll.angle_mrad", "mrad", super::POS_IN_DOC;
        ROLL_MX = "roll.mx_nm", "N·m", super::FORCE_IN_DOC;
        WINDUP_MODE = "windup.mode", "", super::MODE_DOC;
        WINDUP_ANGLE = "windup.angle_mrad", "mrad", super::POS_IN_DOC;
        WINDUP_MY = "windup.my_nm", "N·m", super::FORCE_IN_DOC;
        YAW_MODE = "yaw.mode", "", super::MODE_DOC;
        YAW_ANGLE = "yaw.angle_mrad", "mrad", super::POS_IN_DOC;
        YAW_MZ = "yaw.mz_nm", "N·m", super::FORCE_IN_DOC;
    }
}

port_table! {
    /// Output ports: per axis its displacement and force, then seat, eyes, contacts,
    /// friction, damper and the solver's own figures.
    pub mod out {
        BRAKE_X = "brake.x_mm", "mm", super::POS_OUT_DOC;
        BRAKE_FX = "brake.fx_n", "N", super::FORCE_OUT_DOC;
        Y_Y = "y.y_mm", "mm", super::POS_OUT_DOC;
        Y_FY = "y.fy_n", "N", super::FORCE_OUT_DOC;
        Z_Z = "z.z_mm", "mm", super::POS_OUT_DOC;
        Z_FZ = "z.fz_n", "N", super::FORCE_OUT_DOC;
        ROLL_ANGLE = "roll.angle_mrad", "mrad", super::POS_OUT_DOC;
        ROLL_MX = "roll.mx_nm", "N·m", super::FORCE_OUT_DOC;
        WINDUP_ANGLE = "windup.angle_mrad", "mrad", super::POS_OUT_DOC;
        WINDUP_MY = "windup.my_nm", "N·m", super::FORCE_OUT_DOC;
        YAW_ANGLE = "yaw.angle_mrad", "mrad", super::POS_OUT_DOC;
        YAW_MZ = "yaw.mz_nm", "N·m", super::FORCE_OUT_DOC;
        SEAT_FX = "seat.fx_n", "N", "longitudinal seat force";
        SEAT_FY = "seat.fy_n", "N", "lateral seat force";
        SEAT_FZ = "seat.fz_n", "N", "vertical seat force incl. friction and damper";
        SEAT_MX = "seat.mx_nm", "N·m", "roll moment at the seat";
        SEAT_MY = "seat.my_nm", "N·m", "wind-up moment at the seat";
        SEAT_MZ = "seat.mz_nm", "N·m", "yaw moment at the seat";
        SEAT_X = "seat.x_mm", "mm", "longitudinal seat displacement";
        FRONT_EYE_FX = "front_eye.fx_n", "N", "front eye pin force x";
        FRONT_EYE_FY = "front_eye.fy_n", "N", "front eye pin force y";
        FRONT_EYE_FZ = "front_eye.fz_n", "N", "front eye pin force z";
        REAR_EYE_FX = "rear_eye.fx_n", "N", "rear eye pin force x";
        REAR_EYE_FY = "rear_eye.fy_n", "N", "rear eye pin force y";
        REAR_EYE_FZ = "rear_eye.fz_n", "N", "rear eye pin force z";
        FRONT_EYE_SWING = "front_eye.swing_mm", "mm", "front shackle swing along the half";
        REAR_EYE_SWING = "rear_eye.swing_mm", "mm", "rear shackle swing along the half";
        FRONT_CONTACT = "front.sbump_n", "N", "front S-bump contact force";
        REAR_CONTACT = "rear.sbump_n", "N", "rear S-bump contact force";
        FRONT_SHORT = "front.shortening_mm", "mm", "front half shortening";
        REAR_SHORT = "rear.shortening_mm", "mm", "rear half shortening";
        FRICTION = "friction_n", "N", "leaf friction force (vertical)";
        DAMPER = "damper_n", "N", "damper force (vertical)";
        ITER = "solver.iterations", "", "Newton iterations of the last step";
        CONVERGED = "solver.converged", "", "1 if the last step converged";
    }
}

/// Seat forces and moments in `f_seat` order, and each eye's three force ports.
const SEAT_OUT: [usize; 6] = [
    out::SEAT_FX,
    out::SEAT_FY,
    out::SEAT_FZ,
    out::SEAT_MX,
    out::SEAT_MY,
    out::SEAT_MZ,
];
const EYE_OUT: [[usize; 3]; 2] = [
    [out::FRONT_EYE_FX, out::FRONT_EYE_FY, out::FRONT_EYE_FZ],
    [out::REAR_EYE_FX, out::REAR_EYE_FY, out::REAR_EYE_FZ],
];

/// A spring's live-tuning parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Tune {
    DesignLoad { configured: f64 },
    FrictionScale,
    DamperScale,
    SbumpGap(usize),
    SbumpStiffness(usize),
}

/// How far live tuning may take a value: a factor of the configured one either way, or a
/// fixed bracket.
const TUNE_SCALE_MAX: f64 = 10.0;
/// The largest S-bump gap a change may set [m].
const TUNE_GAP_MAX: f64 = 0.2;

impl LeafSpring {
    pub(super) fn with_tunables(mut self) -> Self {
        let mut t = vec![Tune::DesignLoad {
            configured: self.design_load(),
        }];
        if self.friction.is_some() {
            t.push(Tune::FrictionScale);
        }
        if self.damper.is_some() {
            t.push(Tune::DamperScale);
        }
        for i in 0..2 {
            if self.halves[i].sbump_gap().is_some() {
                t.push(Tune::SbumpGap(i));
                t.push(Tune::SbumpStiffness(i));
            }
        }
        self.tune = t;
        self
    }

    fn read_targets(input: &[f64]) -> Option<[(AxisMode, f64); 6]> {
        let mut t = [(AxisMode::Displacement, 0.0); 6];
        for (k, a) in AXES.iter().enumerate() {
            let mode = AxisMode::from_code(input[a.mode])?;
            let v = match mode {
                AxisMode::Displacement => input[a.pos_in] * a.pos_scale,
                AxisMode::Force => input[a.force_in],
            };
            if !v.is_finite() {
                return None;
            }
            t[k] = (mode, v);
        }
        Some(t)
    }

    /// Each leaf's stress after the table's outputs, front half then rear, in MPa: from each
    /// half's last solve, which is the committed state's.
    fn write_leaf_stresses(&mut self, o: &mut [f64]) {
        if !self.leaf_outputs {
            return;
        }
        let mut at = out::COUNT;
        for i in 0..2 {
            let n = self.halves[i].leaf_count();
            if let Some(slot) = o.get_mut(at..at + n) {
                self.halves[i].leaf_stresses_now(self.preload[i], slot);
                for s in slot.iter_mut() {
                    *s /= 1e6;
                }
            }
            at += n;
        }
    }

    /// The table's outputs: a fixed-size array, so no write needs a bounds check.
    fn write_outputs(st: &SpringState, o: &mut [f64; out::COUNT]) {
        for (k, a) in AXES.iter().enumerate() {
            // Divided, not multiplied by 1000: a command of 20.26 mm then echoes as 20.26, not
            // 20.260000000000005.
            o[a.pos_out] = st.rig_pose[k] / a.pos_scale;
            o[a.force_out] = st.f_rig[k];
        }
        for (k, &i) in SEAT_OUT.iter().enumerate() {
            o[i] = st.f_seat[k];
        }
        o[out::SEAT_X] = st.seat_pose[0] / MM;
        for (eye, ports) in EYE_OUT.iter().enumerate() {
            for (axis, &i) in ports.iter().enumerate() {
                o[i] = st.eye_force[eye][axis];
            }
        }
        o[out::FRONT_EYE_SWING] = st.eye_swing[0] / MM;
        o[out::REAR_EYE_SWING] = st.eye_swing[1] / MM;
        o[out::FRONT_CONTACT] = st.contact[0];
        o[out::REAR_CONTACT] = st.contact[1];
        o[out::FRONT_SHORT] = st.shortening[0] / MM;
        o[out::REAR_SHORT] = st.shortening[1] / MM;
        o[out::FRICTION] = st.friction;
        o[out::DAMPER] = st.damper;
        o[out::ITER] = st.iterations as f64;
        o[out::CONVERGED] = 1.0;
    }
}

impl Model for LeafSpring {
    fn inputs(&self) -> &[Port] {
        &self.inputs
    }
    fn outputs(&self) -> &[Port] {
        &self.outputs
    }
    fn step(&mut self, input: &[f64], output: &mut [f64]) -> StepStatus {
        if input.len() != inp::COUNT || output.len() != self.outputs.len() {
            return StepStatus {
                invalid_input: true,
                ..StepStatus::default()
            };
        }
        let Some(targets) = Self::read_targets(input) else {
            return StepStatus {
                invalid_input: true,
                ..StepStatus::default()
            };
        };
        let table = output.split_at_mut_checked(out::COUNT).map(|(t, _)| t);
        let Some(Ok(table)) = table.map(<&mut [f64; out::COUNT]>::try_from) else {
            return StepStatus {
                invalid_input: true,
                ..StepStatus::default()
            };
        };
        let written = self.solve_then(&targets, true, |st| {
            Self::write_outputs(st, table);
            st.iterations
        });
        match written {
            Some(iterations) => {
                self.write_leaf_stresses(output);
                StepStatus {
                    converged: true,
                    iterations,
                    invalid_input: false,
                }
            }
            None => {
                output[out::CONVERGED] = 0.0;
                StepStatus {
                    converged: false,
                    iterations: MAX_OUTER,
                    invalid_input: false,
                }
            }
        }
    }
    fn step_ns(&self) -> u64 {
        crate::num::saturating_u64((self.dt * 1e9).round())
    }
    fn tunables(&self) -> Vec<crate::Tunable> {
        self.tune
            .iter()
            .map(|t| {
                let (name, unit, min, max, value, doc) = match *t {
                    Tune::DesignLoad { configured } => (
                        "design_load_n".to_string(),
                        "N",
                        0.0,
                        TUNE_SCALE_MAX * configured.max(1.0),
                        self.design_load(),
                        "vertical seat load at the design position (the preload)",
                    ),
                    Tune::FrictionScale => (
                        "friction.coulomb_scale".to_string(),
                        "",
                        0.0,
                        TUNE_SCALE_MAX,
                        self.friction.as_ref().map_or(1.0, |f| f.coulomb_scale),
                        "factor on the configured Coulomb friction",
                    ),
                    Tune::DamperScale => (
                        "damper.scale".to_string(),
                        "",
                        0.0,
                        TUNE_SCALE_MAX,
                        self.damper.as_ref().map_or(1.0, |d| d.scale),
                        "factor on the configured damper force",
                    ),
                    Tune::SbumpGap(i) => (
                        format!("{}.sbump.gap_mm", ["front", "rear"][i]),
                        "mm",
                        0.0,
                        TUNE_GAP_MAX / MM,
                        self.halves[i].sbump_gap().unwrap_or(0.0) / MM,
                        "free gap between leaf and S-bump at the design position",
                    ),
                    Tune::SbumpStiffness(i) => (
                        format!("{}.sbump.stiffness_scale", ["front", "rear"][i]),
                        "",
                        0.0,
                        TUNE_SCALE_MAX,
                        self.halves[i].sbump_scale(),
                        "factor on the configured S-bump contact law",
                    ),
                };
                crate::Tunable {
                    name,
                    unit,
                    min,
                    max,
                    value,
                    doc,
                }
            })
            .collect()
    }

    fn set_tunable(&mut self, index: usize, value: f64) -> Result<f64, crate::TuneError> {
        use crate::{TuneError, tune_range};
        match self.tune.get(index).copied() {
            None => Err(TuneError::Unknown),
            Some(Tune::DesignLoad { configured }) => {
                let v = tune_range(value, 0.0, TUNE_SCALE_MAX * configured.max(1.0))?;
                let old = self.design_load();
                self.preload = preload_of(v, self.lengths);
                self.f_rest[AX_Z] = v;
                Ok(old)
            }
            Some(Tune::FrictionScale) => {
                let v = tune_range(value, 0.0, TUNE_SCALE_MAX)?;
                let f = self.friction.as_mut().ok_or(TuneError::Unknown)?;
                Ok(std::mem::replace(&mut f.coulomb_scale, v))
            }
            Some(Tune::DamperScale) => {
                let v = tune_range(value, 0.0, TUNE_SCALE_MAX)?;
                let d = self.damper.as_mut().ok_or(TuneError::Unknown)?;
                Ok(std::mem::replace(&mut d.scale, v))
            }
            Some(Tune::SbumpStiffness(i)) => {
                let v = tune_range(value, 0.0, TUNE_SCALE_MAX)?;
                Ok(self.halves[i].set_sbump_scale(v))
            }
            Some(Tune::SbumpGap(i)) => {
                let v = tune_range(value, 0.0, TUNE_GAP_MAX / MM)?;
                let old = self.halves[i]
                    .set_sbump_gap(v * MM)
                    .ok_or(TuneError::Unknown)?;
                Ok(old / MM)
            }
        }
    }

    fn reset(&mut self) {
        self.warm_pose = Vector6::zeros();
        self.warm_swing = [0.0; 2];
        self.last_force = self.f_rest;
        self.memo = None;
        self.shackle_residual = [0.0; 2];
        for h in &mut self.halves {
            h.reset();
        }
        if let Some(f) = &mut self.friction {
            f.reset();
        }
        if let Some(d) = &mut self.damper {
            d.reset();
        }
    }
}
