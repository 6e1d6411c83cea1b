//! The tandem equalizer bogie of a triple-axle truck (seed 000, eq. 5, 7, 8).
//!
//! Per side j an equalizer leaf spring of length l_b sits on a trunnion fixed to the frame,
//! its ends on axles 2 and 3. The trunnion is free to rock, so a differential axle motion
//! costs nothing and both ends always carry the same spring force (the equalizing). Bending
//! is what the angular bending stiffness C_M resists (eq. 8):
//! Δφ_j = φ_2j + φ_3j with φ_ij = h_ij / (0.5·l_b) the chord angle of each arm, and
//! ΔF_bj = C_M·Δφ_j / (0.5·l_b) onto both axles. Roll moments use the spring track B1
//! (eq. 7). Leaf friction (UMTRI) acts per side on the arms' mean deflection; a damper table
//! acts per axle end (eq. 5).
//!
//! All axes are displacement-driven: with a free trunnion the two end forces of a side are
//! equal by statics, so a rig cannot prescribe them independently. The step is explicit, does
//! not allocate and cannot fail but for invalid input.

use super::friction::{Damper, Umtri, UmtriParams};
use super::ports::port_table;
use super::table::Table;
use super::units::{MM, MRAD};
use super::{Direction, Model, ModelError, Port, StepStatus};

/// What a tandem equalizer is built from (SI units).
pub struct BogieDef {
    /// Spring track B1 \[m\].
    pub spring_track: f64,
    /// Equalizer spring length l_b \[m\].
    pub length: f64,
    /// Angular bending stiffness C_M [N·m/rad].
    pub c_m: f64,
    /// Frame load per side on the trunnion at the design position \[N\].
    pub design_load_per_side: f64,
    /// UMTRI leaf friction per axle end, if the spring has it.
    pub friction: Option<UmtriParams>,
    /// Damper force \[N\] against deflection rate [m/s], per axle end.
    pub damper: Option<Table>,
    /// Fixed step \[s\].
    pub dt: f64,
}

/// The tandem equalizer of seed 000 (eq. 5–8): a free trunnion, the equalizer spring's angular bending stiffness C_M, axle loads and roll moments.
pub struct Bogie {
    def_track: f64,
    arm: f64,
    c_m: f64,
    preload_end: f64,
    friction: [Option<Umtri>; 2],
    damper: [[Option<Damper>; 2]; 2],
    inputs: Vec<Port>,
    outputs: Vec<Port>,
    dt: f64,
    /// The configured C_M and end preload: the live-tuning ranges are factors of them.
    configured: (f64, f64),
}

/// Live tuning takes C_M and the design load to at most this factor of the configured ones.
const TUNE_SCALE_MAX: f64 = 10.0;

const Z_DOC: &str = "axle end vertical deflection from the design position, up positive";
const END_DOC: &str = "vertical force on the axle end";
const AXLE_FZ_DOC: &str = "axle vertical force";
const AXLE_MX_DOC: &str = "axle roll moment (eq. 7)";
const ANGLE_DOC: &str = "equalizer bending angle Δφ";
const MOMENT_DOC: &str = "equalizer bending moment C_M·Δφ";
const FRICTION_DOC: &str = "leaf friction force per end";
const TRUNNION_DOC: &str = "load on the trunnion";

port_table! {
    /// Input ports: the deflection of each axle end (`[axle][side]` in `END_IN`).
    pub mod inp {
        AXLE2_LEFT_Z = "axle2.left.z_mm", "mm", super::Z_DOC;
        AXLE2_RIGHT_Z = "axle2.right.z_mm", "mm", super::Z_DOC;
        AXLE3_LEFT_Z = "axle3.left.z_mm", "mm", super::Z_DOC;
        AXLE3_RIGHT_Z = "axle3.right.z_mm", "mm", super::Z_DOC;
    }
}

port_table! {
    /// Output ports: per axle end its force, per axle force and roll moment, per side the
    /// equalizer angle, moment, friction and trunnion load, then the step's validity.
    pub mod out {
        AXLE2_LEFT_FZ = "axle2.left.fz_n", "N", super::END_DOC;
        AXLE2_RIGHT_FZ = "axle2.right.fz_n", "N", super::END_DOC;
        AXLE3_LEFT_FZ = "axle3.left.fz_n", "N", super::END_DOC;
        AXLE3_RIGHT_FZ = "axle3.right.fz_n", "N", super::END_DOC;
        AXLE2_FZ = "axle2.fz_n", "N", super::AXLE_FZ_DOC;
        AXLE2_MX = "axle2.mx_nm", "N·m", super::AXLE_MX_DOC;
        AXLE3_FZ = "axle3.fz_n", "N", super::AXLE_FZ_DOC;
        AXLE3_MX = "axle3.mx_nm", "N·m", super::AXLE_MX_DOC;
        LEFT_ANGLE = "left.equalizer_angle_mrad", "mrad", super::ANGLE_DOC;
        LEFT_MOMENT = "left.equalizer_moment_nm", "N·m", super::MOMENT_DOC;
        LEFT_FRICTION = "left.friction_n", "N", super::FRICTION_DOC;
        LEFT_TRUNNION = "left.trunnion_fz_n", "N", super::TRUNNION_DOC;
        RIGHT_ANGLE = "right.equalizer_angle_mrad", "mrad", super::ANGLE_DOC;
        RIGHT_MOMENT = "right.equalizer_moment_nm", "N·m", super::MOMENT_DOC;
        RIGHT_FRICTION = "right.friction_n", "N", super::FRICTION_DOC;
        RIGHT_TRUNNION = "right.trunnion_fz_n", "N", super::TRUNNION_DOC;
        CONVERGED = "solver.converged", "", "1 if the last step was valid";
    }
}

/// Per-side output ports, `[side]`: left, right.
struct SidePorts {
    angle: usize,
    moment: usize,
    friction: usize,
    trunnion: usize,
}
const SIDE_OUT: [SidePorts; 2] = [
    SidePorts {
        angle: out::LEFT_ANGLE,
        moment: out::LEFT_MOMENT,
        friction: out::LEFT_FRICTION,
        trunnion: out::LEFT_TRUNNION,
    },
    SidePorts {
        angle: out::RIGHT_ANGLE,
        moment: out::RIGHT_MOMENT,
        friction: out::RIGHT_FRICTION,
        trunnion: out::RIGHT_TRUNNION,
    },
];
/// Axle-end input and output ports, `[axle][side]`; axle force and roll moment `[axle]`.
pub const END_IN: [[usize; 2]; 2] = [
    [inp::AXLE2_LEFT_Z, inp::AXLE2_RIGHT_Z],
    [inp::AXLE3_LEFT_Z, inp::AXLE3_RIGHT_Z],
];
/// Axle-end force outputs, `[axle][side]`.
pub const END_OUT: [[usize; 2]; 2] = [
    [out::AXLE2_LEFT_FZ, out::AXLE2_RIGHT_FZ],
    [out::AXLE3_LEFT_FZ, out::AXLE3_RIGHT_FZ],
];
/// Axle force and roll-moment outputs, `[axle]`.
pub const AXLE_OUT: [(usize, usize); 2] = [
    (out::AXLE2_FZ, out::AXLE2_MX),
    (out::AXLE3_FZ, out::AXLE3_MX),
];

impl Bogie {
    /// Builds the bogie, refusing a non-physical definition with the parameter named.
    pub fn new(def: BogieDef) -> Result<Self, ModelError> {
        for (name, v) in [
            ("spring_track", def.spring_track),
            ("length", def.length),
            ("dt", def.dt),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ModelError::Parameter {
                    name: name.into(),
                    value: v,
                    reason: "must be > 0".into(),
                });
            }
        }
        if !(def.c_m.is_finite() && def.c_m >= 0.0) {
            return Err(ModelError::Parameter {
                name: "c_m".into(),
                value: def.c_m,
                reason: "must be ≥ 0".into(),
            });
        }
        let inputs = Port::from_table(&inp::TABLE, Direction::Input);
        let outputs = Port::from_table(&out::TABLE, Direction::Output);
        let umtri = || def.friction.clone().map(|p| Umtri::new(p, def.dt));
        let damper = || def.damper.clone().map(|t| Damper::new(t, def.dt));
        Ok(Self {
            def_track: def.spring_track,
            arm: 0.5 * def.length,
            c_m: def.c_m,
            preload_end: 0.5 * def.design_load_per_side,
            friction: [umtri(), umtri()],
            damper: [[damper(), damper()], [damper(), damper()]],
            inputs,
            outputs,
            dt: def.dt,
            configured: (def.c_m, 0.5 * def.design_load_per_side),
        })
    }
}

impl Bogie {
    /// The same bogie without leaf friction and dampers: what a bench measures rates on
    /// (its steps then have no history).
    pub fn elastic_copy(&self) -> Bogie {
        Bogie {
            def_track: self.def_track,
            arm: self.arm,
            c_m: self.c_m,
            preload_end: self.preload_end,
            friction: [None, None],
            damper: [[None, None], [None, None]],
            inputs: self.inputs.clone(),
            outputs: self.outputs.clone(),
            dt: self.dt,
            configured: self.configured,
        }
    }
    /// Angular bending stiffness C_M [N·m/rad].
    pub fn c_m(&self) -> f64 {
        self.c_m
    }
    /// Spring track B1 \[m\].
    pub fn spring_track(&self) -> f64 {
        self.def_track
    }
    /// Half the equalizer spring's length, the arm from trunnion to axle \[m\].
    pub fn arm(&self) -> f64 {
        self.arm
    }
}

/// The bogie's tunables, in [`Model::tunables`] order.
const TUNABLES: [(&str, &str, &str); 4] = [
    (
        "c_m_nm_per_rad",
        "N·m/rad",
        "angular bending stiffness C_M of both equalizers",
    ),
    (
        "design_load_per_side_n",
        "N",
        "trunnion load per side at the design position",
    ),
    (
        "friction.coulomb_scale",
        "",
        "factor on the configured leaf friction",
    ),
    ("damper.scale", "", "factor on the configured dampers"),
];

impl Model for Bogie {
    fn tunables(&self) -> Vec<super::Tunable> {
        let (c_m0, pre0) = self.configured;
        let fr = self.friction[0].as_ref().map_or(1.0, |f| f.coulomb_scale);
        let dp = self.damper[0][0].as_ref().map_or(1.0, |d| d.scale);
        let values = [
            (self.c_m, TUNE_SCALE_MAX * c_m0.max(1.0)),
            (2.0 * self.preload_end, TUNE_SCALE_MAX * 2.0 * pre0.max(1.0)),
            (fr, TUNE_SCALE_MAX),
            (dp, TUNE_SCALE_MAX),
        ];
        TUNABLES
            .iter()
            .zip(values)
            .map(|(&(name, unit, doc), (value, max))| super::Tunable {
                name: name.to_string(),
                unit,
                min: 0.0,
                max,
                value,
                doc,
            })
            .collect()
    }

    fn set_tunable(&mut self, index: usize, value: f64) -> Result<f64, super::TuneError> {
        use super::tune_range;
        let (c_m0, pre0) = self.configured;
        match index {
            0 => {
                let v = tune_range(value, 0.0, TUNE_SCALE_MAX * c_m0.max(1.0))?;
                Ok(std::mem::replace(&mut self.c_m, v))
            }
            1 => {
                let v = tune_range(value, 0.0, TUNE_SCALE_MAX * 2.0 * pre0.max(1.0))?;
                Ok(2.0 * std::mem::replace(&mut self.preload_end, 0.5 * v))
            }
            2 => {
                let v = tune_range(value, 0.0, TUNE_SCALE_MAX)?;
                let mut old = 1.0;
                for f in self.friction.iter_mut().flatten() {
                    old = std::mem::replace(&mut f.coulomb_scale, v);
                }
                Ok(old)
            }
            3 => {
                let v = tune_range(value, 0.0, TUNE_SCALE_MAX)?;
                let mut old = 1.0;
                for d in self.damper.iter_mut().flatten().flatten() {
                    old = std::mem::replace(&mut d.scale, v);
                }
                Ok(old)
            }
            _ => Err(super::TuneError::Unknown),
        }
    }

    fn inputs(&self) -> &[Port] {
        &self.inputs
    }
    fn outputs(&self) -> &[Port] {
        &self.outputs
    }
    fn step(&mut self, input: &[f64], o: &mut [f64]) -> StepStatus {
        let bad = StepStatus {
            invalid_input: true,
            ..StepStatus::default()
        };
        if input.len() != inp::COUNT
            || o.len() != out::COUNT
            || !input.iter().all(|v| v.is_finite())
        {
            return bad;
        }
        // h[axle][side]
        let h = END_IN.map(|axle| axle.map(|i| input[i] * MM));
        let mut end_force = [0.0; 2];
        // One division for the arm; the rest multiplies.
        let per_arm = 1.0 / self.arm;
        // dF/dh̄ with h̄ the mean arm deflection: F = C_M·2h̄/a².
        let k_el = 2.0 * self.c_m * per_arm * per_arm;
        for j in 0..2 {
            let dphi = (h[0][j] + h[1][j]) * per_arm;
            let moment = self.c_m * dphi;
            let f_el = self.preload_end + moment * per_arm;
            let mean = 0.5 * (h[0][j] + h[1][j]);
            let f = match &self.friction[j] {
                Some(fr) => fr.eval(mean, f_el, k_el).force,
                None => f_el,
            };
            end_force[j] = f;
            let p = &SIDE_OUT[j];
            o[p.angle] = dphi / MRAD;
            o[p.moment] = moment;
            o[p.friction] = f - f_el;
            o[p.trunnion] = 2.0 * f;
        }
        for (i, hi) in h.iter().enumerate() {
            let mut fs = [0.0; 2];
            for j in 0..2 {
                let fd = self.damper[i][j].as_ref().map_or(0.0, |d| d.eval(hi[j]).0);
                fs[j] = end_force[j] + fd;
                o[END_OUT[i][j]] = fs[j];
            }
            let (fz, mx) = AXLE_OUT[i];
            o[fz] = fs[0] + fs[1];
            o[mx] = 0.5 * self.def_track * (fs[0] - fs[1]);
        }
        // Commit only after every output is written: nothing above can fail.
        for j in 0..2 {
            if let Some(fr) = &mut self.friction[j] {
                fr.commit(0.5 * (h[0][j] + h[1][j]), o[SIDE_OUT[j].friction]);
            }
            for (i, hi) in h.iter().enumerate() {
                if let Some(d) = &mut self.damper[i][j] {
                    d.commit(hi[j]);
                }
            }
        }
        o[out::CONVERGED] = 1.0;
        StepStatus {
            converged: true,
            iterations: 1,
            invalid_input: false,
        }
    }
    fn step_ns(&self) -> u64 {
        crate::num::saturating_u64((self.dt * 1e9).round())
    }
    fn reset(&mut self) {
        for f in self.friction.iter_mut().flatten() {
            f.reset();
        }
        for d in self.damper.iter_mut().flatten().flatten() {
            d.reset();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::ports::names_unique;
    use super::*;

    #[test]
    fn port_tables_are_consistent() {
        assert!(names_unique(&inp::TABLE));
        assert!(names_unique(&out::TABLE));
        for (axle, ends) in END_IN.iter().enumerate() {
            for (side, &i) in ends.iter().enumerate() {
                let end = inp::TABLE[i].name.trim_end_matches(".z_mm");
                assert_eq!(out::TABLE[END_OUT[axle][side]].name, format!("{end}.fz_n"));
                let axle_name = end.split('.').next().unwrap();
                let (fz, mx) = AXLE_OUT[axle];
                assert_eq!(out::TABLE[fz].name, format!("{axle_name}.fz_n"));
                assert_eq!(out::TABLE[mx].name, format!("{axle_name}.mx_nm"));
                let side_name = end.split('.').nth(1).unwrap();
                let p = &SIDE_OUT[side];
                for k in [p.angle, p.moment, p.friction, p.trunnion] {
                    assert!(out::TABLE[k].name.starts_with(&format!("{side_name}.")));
                }
            }
        }
    }
}
