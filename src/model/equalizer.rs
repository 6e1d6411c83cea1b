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
use super::table::Table;
use super::units::{MM, MRAD};
use super::{Model, ModelError, Port, StepStatus};

pub struct BogieDef {
    /// Spring track B1 [m].
    pub spring_track: f64,
    /// Equalizer spring length l_b [m].
    pub length: f64,
    /// Angular bending stiffness C_M [N·m/rad].
    pub c_m: f64,
    /// Frame load per side on the trunnion at the design position [N].
    pub design_load_per_side: f64,
    pub friction: Option<UmtriParams>,
    /// Damper force [N] against deflection rate [m/s], per axle end.
    pub damper: Option<Table>,
    pub dt: f64,
}

pub const SIDES: [&str; 2] = ["left", "right"];
pub const AXLES: [&str; 2] = ["axle2", "axle3"];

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
}

/// Output layout: per axle side fz (4), per axle fz and mx (4), per side Δφ, M_b, friction,
/// trunnion load (8), then solver.converged.
pub mod out {
    pub fn end(axle: usize, side: usize) -> usize {
        2 * axle + side
    }
    pub fn axle_fz(axle: usize) -> usize {
        4 + 2 * axle
    }
    pub fn axle_mx(axle: usize) -> usize {
        5 + 2 * axle
    }
    pub fn side(side: usize) -> usize {
        8 + 4 * side
    }
    pub const CONVERGED: usize = 16;
    pub const COUNT: usize = 17;
}

impl Bogie {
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
        let mut inputs = Vec::new();
        let mut outputs = Vec::new();
        for a in AXLES {
            for s in SIDES {
                inputs.push(Port::input(
                    format!("{a}.{s}.z_mm"),
                    "mm",
                    0.0,
                    "axle end vertical deflection from the design position, up positive",
                ));
                outputs.push(Port::output(
                    format!("{a}.{s}.fz_n"),
                    "N",
                    "vertical force on the axle end",
                ));
            }
        }
        for a in AXLES {
            outputs.push(Port::output(
                format!("{a}.fz_n"),
                "N",
                "axle vertical force",
            ));
            outputs.push(Port::output(
                format!("{a}.mx_nm"),
                "N·m",
                "axle roll moment (eq. 7)",
            ));
        }
        for s in SIDES {
            outputs.push(Port::output(
                format!("{s}.equalizer_angle_mrad"),
                "mrad",
                "equalizer bending angle Δφ",
            ));
            outputs.push(Port::output(
                format!("{s}.equalizer_moment_nm"),
                "N·m",
                "equalizer bending moment C_M·Δφ",
            ));
            outputs.push(Port::output(
                format!("{s}.friction_n"),
                "N",
                "leaf friction force per end",
            ));
            outputs.push(Port::output(
                format!("{s}.trunnion_fz_n"),
                "N",
                "load on the trunnion",
            ));
        }
        outputs.push(Port::output(
            "solver.converged",
            "",
            "1 if the last step was valid",
        ));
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
        })
    }
}

impl Model for Bogie {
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
        if input.len() != 4 || o.len() != out::COUNT || !input.iter().all(|v| v.is_finite()) {
            return bad;
        }
        // h[axle][side]
        let h = [
            [input[0] * MM, input[1] * MM],
            [input[2] * MM, input[3] * MM],
        ];
        let mut end_force = [0.0; 2];
        for j in 0..2 {
            let dphi = (h[0][j] + h[1][j]) / self.arm;
            let moment = self.c_m * dphi;
            let f_el = self.preload_end + moment / self.arm;
            // dF/dh̄ with h̄ the mean arm deflection: F = C_M·2h̄/a².
            let k_el = 2.0 * self.c_m / (self.arm * self.arm);
            let mean = 0.5 * (h[0][j] + h[1][j]);
            let f = match &self.friction[j] {
                Some(fr) => fr.eval(mean, f_el, k_el).force,
                None => f_el,
            };
            end_force[j] = f;
            let base = out::side(j);
            o[base] = dphi / MRAD;
            o[base + 1] = moment;
            o[base + 2] = f - f_el;
            o[base + 3] = 2.0 * f;
        }
        for (i, hi) in h.iter().enumerate() {
            let mut fs = [0.0; 2];
            for j in 0..2 {
                let fd = self.damper[i][j].as_ref().map_or(0.0, |d| d.eval(hi[j]).0);
                fs[j] = end_force[j] + fd;
                o[out::end(i, j)] = fs[j];
            }
            o[out::axle_fz(i)] = fs[0] + fs[1];
            o[out::axle_mx(i)] = 0.5 * self.def_track * (fs[0] - fs[1]);
        }
        // Commit only after every output is written: nothing above can fail.
        for j in 0..2 {
            if let Some(fr) = &mut self.friction[j] {
                fr.commit(0.5 * (h[0][j] + h[1][j]), o[out::side(j) + 2]);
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
        (self.dt * 1e9).round() as u64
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
