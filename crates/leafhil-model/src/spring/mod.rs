//! A whole leaf spring on the leaf-spring test rig of seed 001 (Fig. 5): a front and a rear
//! half clamped to the axle seat, each eye fixed or on a shackle, with optional UMTRI friction
//! and damper on the vertical axis, driven by six rig axes in mixed boundary conditions.
//!
//! Owns the rig kinematics (seat rigid-body motion → eye pin motion in each half's frame),
//! the brake lever, the shackle pendulum, the design-load preload and the bounded Newton solve
//! over the force-driven axes and shackle swings. The step is fixed-size linear algebra on the
//! stack: no allocation, no panic, a bounded iteration count.
//!
//! Frames: global x forward (towards the front eye), y left, z up, origin at the seat centre.
//! Rig axes, in port order: `brake` (x at the brake lever point, h_b below the seat: the
//! brake cylinder), `y`, `z`, `roll` (about x), `windup` (about y), `yaw` (about z).
//! Forces are those the rig applies to the spring at the seat; the seat carries +F_N at the
//! design position (z = 0, the flat spring the beam model describes).
//!
//! Its rooms: `kinematics` (the pin and seat maps, the frames, the preload), `solve` (the
//! bounded Newton solve with its predictor and continuation), `ports` (the port tables, the
//! step's reading and writing, live tuning).

use nalgebra::Vector6;

use crate::friction::{Damper, Umtri, UmtriParams};
use crate::half::{HalfDef, HalfSpring};
use crate::linalg::Sparse;
use crate::table::Table;
use crate::units::{MM, MRAD};
use crate::{AxisMode, Direction, ModelError, Port};

mod kinematics;
mod ports;
mod solve;
#[cfg(test)]
mod tests;

use kinematics::{DiagonalPattern, Maps, PinMap, SeatPattern, preload_of};
use ports::Tune;
pub use ports::{inp, out};
use solve::JacobianMemo;

/// How an eye is held by the rig frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EndKind {
    /// Pin fixed to the frame: the shortening becomes an axial force.
    Fixed,
    /// Pin on a swinging link of `length` \[m\]; `hanging` links (frame bracket above the eye)
    /// are in compression under load and destabilise, standing links are in tension.
    Shackle {
        /// Link length \[m\].
        length: f64,
        /// A hanging link (else standing).
        hanging: bool,
    },
}

/// What a leaf spring on the test rig is built from (SI units).
pub struct SpringDef {
    /// The front half, seat centre to front eye.
    pub front: HalfDef,
    /// The rear half, seat centre to rear eye.
    pub rear: HalfDef,
    /// How the front eye is held.
    pub front_end: EndKind,
    /// How the rear eye is held.
    pub rear_end: EndKind,
    /// Vertical seat load at the design position \[N\].
    pub design_load: f64,
    /// Brake lever: distance of the brake force line below the seat \[m\].
    pub brake_lever: f64,
    /// UMTRI leaf friction on the vertical axis, if the spring has it.
    pub friction: Option<UmtriParams>,
    /// Damper force \[N\] against vertical deflection rate [m/s].
    pub damper: Option<Table>,
    /// Fixed step \[s\], for deflection rates.
    pub dt: f64,
    /// Axis modes used before the rig says otherwise.
    pub modes: [AxisMode; 6],
    /// Each leaf's peak bending stress as an output port (`front.leaf1.stress_mpa`, …).
    pub leaf_stress_ports: bool,
}

/// The ports of one rig axis, as indices into [`inp`] and [`out`], and the scale from its
/// displacement port's unit to SI.
pub struct Axis {
    /// Input index of the axis's mode (0 displacement, 1 force).
    pub mode: usize,
    /// Input index of its displacement command.
    pub pos_in: usize,
    /// Input index of its force command.
    pub force_in: usize,
    /// Output index of its displacement response.
    pub pos_out: usize,
    /// Output index of its force response.
    pub force_out: usize,
    /// From the displacement port's unit to SI (1e-3 for mm and mrad).
    pub pos_scale: f64,
}

/// Rig axis: brake (longitudinal force at the lever).
pub const AX_BRAKE: usize = 0;
/// Rig axis: lateral, y.
pub const AX_Y: usize = 1;
/// Rig axis: vertical, z.
pub const AX_Z: usize = 2;
/// Rig axis: roll, about x.
pub const AX_ROLL: usize = 3;
/// Rig axis: wind-up, about y.
pub const AX_WINDUP: usize = 4;
/// Rig axis: yaw, about z.
pub const AX_YAW: usize = 5;

macro_rules! axis {
    ($m:ident, $p:ident, $f:ident, $scale:expr) => {
        Axis {
            mode: inp::$m,
            pos_in: inp::$p,
            force_in: inp::$f,
            pos_out: out::$p,
            force_out: out::$f,
            pos_scale: $scale,
        }
    };
}

/// The six rig axes in [`AX_BRAKE`]… order.
pub const AXES: [Axis; 6] = [
    axis!(BRAKE_MODE, BRAKE_X, BRAKE_FX, MM),
    axis!(Y_MODE, Y_Y, Y_FY, MM),
    axis!(Z_MODE, Z_Z, Z_FZ, MM),
    axis!(ROLL_MODE, ROLL_ANGLE, ROLL_MX, MRAD),
    axis!(WINDUP_MODE, WINDUP_ANGLE, WINDUP_MY, MRAD),
    axis!(YAW_MODE, YAW_ANGLE, YAW_MZ, MRAD),
];

/// A converged static state of the spring on the rig.
#[derive(Debug, Clone, Copy, Default)]
pub struct SpringState {
    /// Rig coordinates r (brake x, y, z \[m\]; roll, windup, yaw \[rad\]).
    pub rig_pose: Vector6<f64>,
    /// Seat motion u (x, y, z \[m\]; α, β, γ \[rad\]).
    pub seat_pose: Vector6<f64>,
    /// Generalized rig forces conjugate to `r` (N, N·m), friction and damper included.
    pub f_rig: Vector6<f64>,
    /// Seat forces and moments (Fx, Fy, Fz, Mx, My, Mz).
    pub f_seat: Vector6<f64>,
    /// Elastic vertical seat force without friction and damper \[N\].
    pub fz_elastic: f64,
    /// Friction force on the vertical axis \[N\].
    pub friction: f64,
    /// Damper force on the vertical axis \[N\].
    pub damper: f64,
    /// Eye pin holding forces in the global frame \[N\].
    pub eye_force: [[f64; 3]; 2],
    /// Shackle swing of each pin along its half's x \[m\].
    pub eye_swing: [f64; 2],
    /// S-bump contact force of each half \[N\].
    pub contact: [f64; 2],
    /// Shortening Δ of each half \[m\].
    pub shortening: [f64; 2],
    /// Newton iterations of the rig solve.
    pub iterations: u32,
    /// What is left of each shackle's balance (pin x force against the link) \[N\], within the
    /// force tolerance.
    pub shackle_residual: [f64; 2],
}

/// The per-leaf stress port's doc.
const LEAF_STRESS_DOC: &str = "peak outer-fibre bending stress of the leaf over the nodes of \
     its half (linear about the design position, the design load included)";

/// The massless leaf spring of seed 001 on its test rig: two reduced halves, the eyes (fixed or shackled), six rig axes each displacement- or force-driven, friction and damper on the vertical axis.
pub struct LeafSpring {
    halves: [HalfSpring; 2],
    ends: [EndKind; 2],
    /// Brake force line below the seat \[m\].
    brake_lever: f64,
    /// e_i = J_i u + s_i e_x, for the step's products.
    jac: [PinMap; 2],
    /// J_i T: pin motion straight from the rig coordinates.
    jac_t: [PinMap; 2],
    /// Each half's frame in the global one.
    rot: [Sparse<DiagonalPattern, 3, 3, 3>; 2],
    /// Design-load holding force on each pin, z, [N].
    preload: [f64; 2],
    /// Seat motion from the rig coordinates, u = T r, for the step's products.
    seat_map: Sparse<SeatPattern, 6, 6, 7>,
    friction: Option<Umtri>,
    damper: Option<Damper>,
    /// Warm start: the rig coordinates r \[m, rad\] of the last committed state…
    warm_pose: Vector6<f64>,
    /// …and each half's eye swing s_i along its x \[m\].
    warm_swing: [f64; 2],
    /// Rig forces of the last committed state \[N, N·m\], the start of a continuation.
    last_force: Vector6<f64>,
    /// The state at rest (design position), for `reset`.
    f_rest: Vector6<f64>,
    inputs: Vec<Port>,
    outputs: Vec<Port>,
    /// Whether each half's per-leaf stresses follow the table's outputs.
    leaf_outputs: bool,
    /// Eye-to-seat length of each half \[m\].
    pub lengths: [f64; 2],
    dt: f64,
    /// Solves that needed the continuation path (a diagnostic, not state).
    continuations: u64,
    /// The rig Jacobian of the last Newton step and its unknowns, for the next step's
    /// predictor (state: a replay rebuilds it identically).
    memo: Option<JacobianMemo>,
    /// The committed state's shackle balance residuals (see [`SpringState`]).
    shackle_residual: [f64; 2],
    /// The residuals at the last solve's first evaluation: what its prediction missed.
    first_res: [f64; 8],
    /// What [`Model::tunables`] lists, in its order.
    tune: Vec<Tune>,
}

impl LeafSpring {
    /// Builds the spring and finds its design position, refusing a definition it cannot build with the reason.
    pub fn new(def: SpringDef) -> Result<Self, ModelError> {
        if def.front_end != EndKind::Fixed && def.rear_end != EndKind::Fixed {
            return Err(ModelError::Geometry(
                "both eyes on shackles: at least one eye must be fixed".to_string(),
            ));
        }
        let (lf, lr) = (def.front.length, def.rear.length);
        let radii = [def.front.eye_radius, def.rear.eye_radius];
        let preload = preload_of(def.design_load, [lf, lr]);
        let front = HalfSpring::new(def.front)?;
        let rear = HalfSpring::new(def.rear)?;
        let mut inputs = Port::from_table(&inp::TABLE, Direction::Input);
        for (a, mode) in AXES.iter().zip(def.modes) {
            inputs[a.mode].default = mode.code();
        }
        let mut outputs = Port::from_table(&out::TABLE, Direction::Output);
        if def.leaf_stress_ports {
            for (i, half) in [&front, &rear].into_iter().enumerate() {
                outputs.extend((1..=half.leaf_count()).map(|k| Port {
                    name: format!("{}.leaf{k}.stress_mpa", ["front", "rear"][i]),
                    unit: "MPa",
                    direction: Direction::Output,
                    default: 0.0,
                    doc: LEAF_STRESS_DOC,
                }));
            }
        }
        let maps = Maps::new([lf, lr], radii, def.brake_lever)?;
        Ok(Self {
            halves: [front, rear],
            ends: [def.front_end, def.rear_end],
            brake_lever: def.brake_lever,
            jac: maps.jac,
            jac_t: maps.jac_t,
            rot: maps.rot,
            preload,
            seat_map: maps.seat_map,
            friction: def.friction.map(|p| Umtri::new(p, def.dt)),
            damper: def.damper.map(|t| Damper::new(t, def.dt)),
            warm_pose: Vector6::zeros(),
            warm_swing: [0.0; 2],
            last_force: Vector6::new(0.0, 0.0, def.design_load, 0.0, 0.0, 0.0),
            f_rest: Vector6::new(0.0, 0.0, def.design_load, 0.0, 0.0, 0.0),
            inputs,
            outputs,
            leaf_outputs: def.leaf_stress_ports,
            lengths: [lf, lr],
            dt: def.dt,
            continuations: 0,
            memo: None,
            first_res: [0.0; 8],
            shackle_residual: [0.0; 2],
            tune: Vec::new(),
        }
        .with_tunables())
    }

    /// The vertical seat load at the design position \[N\].
    pub fn design_load(&self) -> f64 {
        -(self.preload[0] + self.preload[1])
    }

    /// How many solves took the continuation path since the spring was built.
    pub fn continuations(&self) -> u64 {
        self.continuations
    }

    /// Half `i` (0 front, 1 rear).
    pub fn half(&self, i: usize) -> &HalfSpring {
        &self.halves[i]
    }

    /// Whether the spring has leaf friction.
    pub fn has_friction(&self) -> bool {
        self.friction.is_some()
    }

    /// The main leaf's peak bending stress at the design load \[Pa\] and its place [m from the
    /// seat centre, negative on the rear half].
    pub fn main_leaf_stress(&self) -> (f64, f64) {
        self.leaf_stresses()
            .iter()
            .filter_map(|half| half.first().copied())
            .fold((0.0, 0.0), |best, s| if s.0 > best.0 { s } else { best })
    }

    /// How eye `i` (0 front, 1 rear) is held.
    pub fn end_kind(&self, i: usize) -> EndKind {
        self.ends[i]
    }

    /// The brake force line below the seat \[m\].
    pub fn brake_lever(&self) -> f64 {
        self.brake_lever
    }

    /// Each leaf's peak bending stress at the design load \[Pa\] and its place [m from the
    /// seat centre, negative on the rear half], half by half, main leaf first.
    pub fn leaf_stresses(&self) -> [Vec<(f64, f64)>; 2] {
        std::array::from_fn(|i| {
            let sign = if i == 0 { 1.0 } else { -1.0 };
            self.halves[i]
                .geometry
                .leaves
                .iter()
                .map(|l| {
                    let (sigma, x) = l.peak_stress(self.preload[i]);
                    (sigma, sign * x)
                })
                .collect()
        })
    }

    /// Whether eye `i` (0 front, 1 rear) hangs on a shackle.
    pub fn is_shackle(&self, i: usize) -> bool {
        matches!(self.ends[i], EndKind::Shackle { .. })
    }
}
