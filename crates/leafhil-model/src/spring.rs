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

use nalgebra::{Matrix3, SMatrix, Vector6};

use super::friction::{Damper, Umtri, UmtriParams};
use super::half::{HalfDef, HalfForce, HalfSpring, NE};
use super::linalg::{Inverse, Pattern, Sparse};
use super::ports::port_table;
use super::table::Table;
use super::units::{MM, MRAD};
use super::{AxisMode, Direction, Model, ModelError, Port, StepStatus};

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

/// A converged static state of the spring on the rig.
#[derive(Debug, Clone, Copy, Default)]
pub struct SpringState {
    /// Rig coordinates (brake x, y, z \[m\]; roll, windup, yaw \[rad\]).
    pub r: Vector6<f64>,
    /// Seat motion (x, y, z, α, β, γ).
    pub u: Vector6<f64>,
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

/// Pin motion (x, y, z, α, ψ) of one half from the six seat or rig coordinates.
type J56 = SMatrix<f64, NE, 6>;

/// Where a half's kinematic map can be non-zero. Each half's frame is the seat's turned about
/// z (by 0 or π) and its pin lies in the x–z plane, so the map is planar: the pin's in-plane
/// motion (x, z) follows x, z and the wind-up β, its out-of-plane motion (y, twist α, yaw ψ)
/// follows y, roll and yaw. Nine entries of thirty.
#[derive(Debug, Clone, Copy)]
struct PinPattern;
impl Pattern<NE, 6, 9> for PinPattern {
    const AT: [(usize, usize); 9] = [
        (0, 0),
        (0, AX_WINDUP),
        (1, AX_Y),
        (1, AX_ROLL),
        (1, AX_YAW),
        (2, AX_Z),
        (2, AX_WINDUP),
        (3, AX_ROLL),
        (4, AX_YAW),
    ];
}
/// A half's kinematic map from the seat or rig coordinates to its pin.
type PinMap = Sparse<PinPattern, NE, 6, 9>;

/// Where the seat motion from the rig coordinates can be non-zero: the identity, and the
/// brake lever carrying the wind-up into the seat's x.
#[derive(Debug, Clone, Copy)]
struct SeatPattern;
impl Pattern<6, 6, 7> for SeatPattern {
    const AT: [(usize, usize); 7] = [
        (0, AX_BRAKE),
        (0, AX_WINDUP),
        (1, 1),
        (2, 2),
        (3, 3),
        (4, 4),
        (5, 5),
    ];
}

/// A half's frame in the global one: a turn about z by 0 or π, diagonal.
#[derive(Debug, Clone, Copy)]
struct DiagonalPattern;
impl Pattern<3, 3, 3> for DiagonalPattern {
    const AT: [(usize, usize); 3] = [(0, 0), (1, 1), (2, 2)];
}

const MAX_OUTER: u32 = 25;
/// Outer iterations that may use the remembered Jacobian before Newton proper.
const CHORD_STEPS: u32 = 2;
const MAX_SUBSTEPS: u32 = 16;
/// Secant updates the remembered inverse follows by Sherman–Morrison before it is inverted
/// afresh from the Jacobian (about once a second at 1 kHz).
const RESYNC_UPDATES: u32 = 1024;
/// The largest residual [N, N·m] the predictor's curvature term may take off or learn from,
/// whatever the move: ten times the force tolerance, what a small smooth 1 kHz move leaves (a
/// few tenths of a newton).
const CURVATURE_MAX: f64 = 10.0 * FORCE_TOL;
/// And beyond it, the share of the largest residual change a prediction cancels: a fast
/// smooth move (±30 mm at 2 Hz) misses by a few newtons, a few per cent of what it changes.
/// One bound for every row: a shackle's balance hardly changes to first order, so its own
/// change says nothing about how large its curvature may be.
const CURVATURE_SHARE: f64 = 0.1;

/// The smallest squared move [m², rad²] the predictor learns from, its secant and its
/// curvature (1 µm or 1 µrad): below, a change of force over it is the solve's tolerance
/// and round-off, not the spring.
const LEARN_MIN_MOVE: f64 = 1e-12;
/// Residual tolerance for forces [N] and moments [N·m]: 4 ppm of a 50 kN design load, a
/// fiftieth of the 5 N resolution the DBC carries and far below any rig load cell. Newton
/// converges quadratically, so a tighter bound would buy one more evaluation per step for
/// digits nobody can measure.
const FORCE_TOL: f64 = 0.2;

/// What a prediction learns from: its q = d·(d + p) (see [`LeafSpring::predict`]) and the
/// largest curvature term or first residual [N, N·m] it may take off or learn from.
#[derive(Debug, Clone, Copy)]
struct Predicted {
    q: f64,
    bound: f64,
    /// Whether the curvature term was taken off (else the first residual is all of the miss).
    curved: bool,
}

/// The massless leaf spring of seed 001 on its test rig: two reduced halves, the eyes (fixed or shackled), six rig axes each displacement- or force-driven, friction and damper on the vertical axis.
pub struct LeafSpring {
    halves: [HalfSpring; 2],
    ends: [EndKind; 2],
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

/// A spring's live-tuning parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Tune {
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

/// A rig Jacobian over the eight possible unknowns (six axes, two shackle swings), the
/// inverse of its block over the unknowns it was solved for, those unknowns, and the targets'
/// modes then.
#[derive(Debug, Clone, Copy)]
struct JacobianMemo {
    jm: [[f64; 8]; 8],
    inv: Inverse<8>,
    active: [usize; 8],
    n: usize,
    modes: [AxisMode; 6],
    /// Per row: what a linear prediction misses per unit squared move (the curvature the
    /// Jacobian cannot carry), learnt from each prediction's first residual.
    curv: [f64; 8],
    /// Secant updates since the inverse was last taken from `jm` itself.
    updates: u32,
    /// The move [m, rad] along which `jm` was last made a secant (zero for a tangent).
    last_move: [f64; 8],
}

impl JacobianMemo {
    /// Adds a solved correction `x` (in `active` order) to the axes and swings.
    fn apply(&self, x: &[f64; 8], r: &mut Vector6<f64>, s: &mut [f64; 2]) {
        for (p, &ip) in self.active[..self.n].iter().enumerate() {
            if ip < 6 {
                r[ip] += x[p];
            } else {
                s[ip - 6] += x[p];
            }
        }
    }
}

/// The design load's holding force on each pin [N]: the seat load shared by the halves'
/// lever arms, each eye taking the share of the other half's length.
fn preload_of(load: f64, [lf, lr]: [f64; 2]) -> [f64; 2] {
    let total = lf + lr;
    [-load * lr / total, -load * lf / total]
}

fn skew(r: &nalgebra::Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -r.z, r.y, r.z, 0.0, -r.x, -r.y, r.x, 0.0)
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
        let rot = [
            Matrix3::identity(),
            Matrix3::from_diagonal(&nalgebra::Vector3::new(-1.0, -1.0, 1.0)),
        ];
        let mut jac = [J56::zeros(); 2];
        for i in 0..2 {
            let len = [lf, lr][i];
            let r = rot[i] * nalgebra::Vector3::new(len, 0.0, radii[i]);
            let rt = rot[i].transpose();
            let trans = rt * (-Matrix3::identity());
            let rotp = rt * skew(&r);
            for a in 0..3 {
                for b in 0..3 {
                    jac[i][(a, b)] = trans[(a, b)];
                    jac[i][(a, 3 + b)] = rotp[(a, b)];
                }
            }
            // The pin keeps its orientation in the frame: in the half's frame it twists and
            // yaws against the seat's rotation.
            for b in 0..3 {
                jac[i][(3, 3 + b)] = -rt[(0, b)];
                jac[i][(4, 3 + b)] = -rt[(2, b)];
            }
        }
        let mut t = SMatrix::<f64, 6, 6>::identity();
        t[(0, AX_WINDUP)] = def.brake_lever; // x_seat = x_brake + h_b β
        let preload = preload_of(def.design_load, [lf, lr]);
        let front = HalfSpring::new(def.front)?;
        let rear = HalfSpring::new(def.rear)?;
        let mut inputs = Port::from_table(&inp::TABLE, Direction::Input);
        for (a, mode) in AXES.iter().zip(def.modes) {
            inputs[a.mode].default = mode.code();
        }
        let outputs = Port::from_table(&out::TABLE, Direction::Output);
        let jac_t = [jac[0] * t, jac[1] * t];
        // The maps are planar by construction; a map that were not would be a bug here, and
        // is refused rather than stepped with entries left out.
        let off_plane = |what: &str, (r, c): (usize, usize)| {
            ModelError::Geometry(format!(
                "internal: the {what} has a non-zero entry ({r}, {c}) off its pattern"
            ))
        };
        let pin_map = |m: &J56| {
            PinMap::from_fn(|r, c| m[(r, c)]).map_err(|at| off_plane("kinematic map", at))
        };
        let frame = |m: &Matrix3<f64>| {
            Sparse::from_fn(|r, c| m[(r, c)]).map_err(|at| off_plane("half's frame", at))
        };
        Ok(Self {
            halves: [front, rear],
            ends: [def.front_end, def.rear_end],
            jac: [pin_map(&jac[0])?, pin_map(&jac[1])?],
            jac_t: [pin_map(&jac_t[0])?, pin_map(&jac_t[1])?],
            rot: [frame(&rot[0])?, frame(&rot[1])?],
            preload,
            seat_map: Sparse::from_fn(|r, c| t[(r, c)]).map_err(|at| off_plane("seat map", at))?,
            friction: def.friction.map(|p| Umtri::new(p, def.dt)),
            damper: def.damper.map(|t| Damper::new(t, def.dt)),
            warm_pose: Vector6::zeros(),
            warm_swing: [0.0; 2],
            last_force: Vector6::new(0.0, 0.0, def.design_load, 0.0, 0.0, 0.0),
            f_rest: Vector6::new(0.0, 0.0, def.design_load, 0.0, 0.0, 0.0),
            inputs,
            outputs,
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

    fn with_tunables(mut self) -> Self {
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

    /// Solves the rig for `(mode, target)` per axis (SI) and commits friction/damper state if
    /// `commit`. Returns `None` if the solve did not converge (state untouched).
    ///
    /// Newton from the last state first; if that fails (a large jump: a cold start, a rig
    /// step), the same targets are approached from the last committed state in 2, 4, … 16
    /// increments (continuation), so the worst case stays bounded.
    pub fn solve(&mut self, targets: &[(AxisMode, f64); 6], commit: bool) -> Option<SpringState> {
        self.solve_then(targets, commit, |st| *st)
    }

    /// [`Self::solve`], handing the state to `then` where it lies: the state is a third of a
    /// kilobyte, and the step's copy of it out of an `Option` cost a tenth of its bookkeeping.
    fn solve_then<T>(
        &mut self,
        targets: &[(AxisMode, f64); 6],
        commit: bool,
        then: impl FnOnce(&SpringState) -> T,
    ) -> Option<T> {
        let (r0, s0, moved) = self.predict(targets);
        let mut found = self.newton(targets, r0, s0);
        let predicted = moved.filter(|_| found.is_some());
        if found.is_none() && self.memo.is_some() {
            // A prediction that led astray (a contact closing, a mode change): from the last
            // state, as without one.
            self.memo = None;
            found = self.newton(targets, self.warm_pose, self.warm_swing);
        }
        let mut n = 2;
        if found.is_none() {
            self.continuations += 1;
        }
        while found.is_none() && n <= MAX_SUBSTEPS {
            found = self.continuation(targets, n);
            n *= 2;
        }
        let st = found.as_ref()?;
        if commit {
            if let Some(pred) = &predicted {
                self.learn_curvature(targets, pred);
            }
            self.secant_update(targets, st);
            self.warm_pose = st.r;
            self.warm_swing = st.eye_swing;
            self.last_force = st.f_rig;
            self.shackle_residual = st.shackle_residual;
            let z = st.r[AX_Z];
            if let Some(fr) = &mut self.friction {
                fr.commit(z, st.friction);
            }
            if let Some(d) = &mut self.damper {
                d.commit(z);
            }
        }
        Some(then(st))
    }

    /// Broyden's update of the remembered Jacobian along the step from the committed state
    /// to `st`: the rows of the free unknowns then give exactly the change of force the step
    /// made. Without it the Jacobian is the one of the last Newton proper, and the prediction
    /// drifts as the rig moves away from where it was taken — by a newton a step for the
    /// shipped spring's shackle under a vertical ripple, five times the force tolerance — so
    /// every step paid a chord correction and a second evaluation.
    fn secant_update(&mut self, targets: &[(AxisMode, f64); 6], st: &SpringState) {
        let Some(m) = self.memo.as_mut() else {
            return;
        };
        if m.modes != targets.map(|t| t.0) {
            return;
        }
        let mut dx = [0.0; 8];
        for (k, d) in dx.iter_mut().take(6).enumerate() {
            *d = st.r[k] - self.warm_pose[k];
        }
        for i in 0..2 {
            dx[6 + i] = st.eye_swing[i] - self.warm_swing[i];
        }
        let nn: f64 = dx.iter().map(|v| v * v).sum();
        // A move below a micrometre (or microradian) changes the forces by less than the
        // solve's own tolerance band: the secant of such a step is that noise over a tiny
        // move, and it would wreck the Jacobian (a held input at 10 kHz is nine such steps
        // in ten, and one of them once predicted a brake axis 360 mm away).
        if !(nn >= LEARN_MIN_MOVE && nn.is_finite()) {
            return;
        }
        // Each free row changes by c_p dxᵀ: over the solved block a rank-one change
        // c vᵀ (v the unknowns' part of dx), which the inverse follows.
        let (mut c, mut v) = ([0.0; 8], [0.0; 8]);
        let per_nn = 1.0 / nn;
        for (p, &ip) in m.active[..m.n].iter().enumerate() {
            let df = if ip < 6 {
                st.f_rig[ip] - self.last_force[ip]
            } else {
                st.shackle_residual[ip - 6] - self.shackle_residual[ip - 6]
            };
            let row = &mut m.jm[ip];
            let pred: f64 = row.iter().zip(&dx).map(|(j, d)| j * d).sum();
            c[p] = (df - pred) * per_nn;
            for (j, d) in row.iter_mut().zip(&dx) {
                *j += c[p] * d;
            }
            v[p] = dx[ip];
        }
        m.updates += 1;
        m.last_move = dx;
        let ok = if m.updates >= RESYNC_UPDATES {
            // Each update rounds: an hour at 1 kHz would pile 3.6 million of them onto the
            // inverse. Now and then it is taken from the Jacobian it follows instead.
            m.updates = 0;
            let (jm, active) = (&m.jm, &m.active);
            Inverse::new(m.n, |p, q| jm[active[p]][active[q]])
                .map(|inv| m.inv = inv)
                .is_some()
        } else {
            m.inv.rank_one_update(&c, &v)
        };
        if !ok {
            // An update that made it singular: Newton proper refreshes it next time.
            self.memo = None;
        }
    }

    /// The start of the next Newton solve: the last state moved along the last Jacobian so
    /// that, to first order, the force-driven axes meet their new targets and the shackles
    /// stay balanced after the displacement-driven axes moved. A rig ripple of a fraction of
    /// a millimetre a cycle is then met within the force tolerance by the first evaluation,
    /// which needs neither the halves' tangents nor a second evaluation. Without a memo (the
    /// first step, after a reset, a mode change) the last state itself.
    ///
    /// A linear prediction misses the curvature. With the Jacobian a secant along the last
    /// move p, a quadratic residual misses by ½ H(d, d + p) for the move d (not ½ H(d, d): the
    /// secant's slope is the one halfway along p), which the memo's `curv` carries per row
    /// as a multiple of q = d·(d + p): learnt at constant speed, it then predicts a turn
    /// (d = −p, no miss) as well. That is taken off too. Returns what the curvature learns
    /// from once the step is solved (`None`: no prediction).
    fn predict(
        &self,
        targets: &[(AxisMode, f64); 6],
    ) -> (Vector6<f64>, [f64; 2], Option<Predicted>) {
        let (mut r, mut s) = (self.warm_pose, self.warm_swing);
        let Some(m) = &self.memo else {
            return (r, s, None);
        };
        if targets.iter().zip(&m.modes).any(|((a, _), b)| a != b) {
            return (r, s, None);
        }
        // How far each displacement-driven axis moves (zero for the others), so that every
        // loop below runs over all six without a branch.
        let dr: [f64; 6] = std::array::from_fn(|k| match targets[k] {
            (AxisMode::Displacement, v) => v - self.warm_pose[k],
            (AxisMode::Force, _) => 0.0,
        });
        let mut b = [0.0; 8];
        let mut scale = 0.0f64;
        for (p, &ip) in m.active[..m.n].iter().enumerate() {
            // Residual change to cancel: the new target less the last force (force rows; a
            // shackle's balance target is zero), less what the moved displacement axes add.
            let mut rhs = if ip < 6 {
                targets[ip].1 - self.last_force[ip]
            } else {
                -self.shackle_residual[ip - 6]
            };
            for (j, d) in m.jm[ip][..6].iter().zip(&dr) {
                rhs -= j * d;
            }
            b[p] = rhs;
            scale = scale.max(rhs.abs());
        }
        if !m.inv.solve(&mut b) {
            return (r, s, None);
        }
        let mut d = [0.0; 8];
        d[..6].copy_from_slice(&dr);
        for (p, &ip) in m.active[..m.n].iter().enumerate() {
            d[ip] = b[p];
        }
        let q: f64 = d.iter().zip(&m.last_move).map(|(a, p)| a * (a + p)).sum();
        let bound = CURVATURE_MAX.max(CURVATURE_SHARE * scale);
        let mut c = [0.0; 8];
        for (p, &ip) in m.active[..m.n].iter().enumerate() {
            c[p] = -m.curv[ip] * q;
        }
        // Only the small remainder of a smooth move: anything larger is not curvature.
        let small = c.iter().all(|v| v.abs() <= bound);
        let curved = small && m.inv.solve(&mut c);
        if curved {
            for (bp, cp) in b[..m.n].iter_mut().zip(&c) {
                *bp += cp;
            }
        }
        m.apply(&b, &mut r, &mut s);
        (r, s, Some(Predicted { q, bound, curved }))
    }

    /// Adds what the last prediction missed (its first residual, per unit of its `q`) to the
    /// memo's curvature.
    fn learn_curvature(&mut self, targets: &[(AxisMode, f64); 6], pred: &Predicted) {
        let Some(m) = self.memo.as_mut() else {
            return;
        };
        let q = pred.q;
        if m.modes != targets.map(|t| t.0) || !(q.is_finite() && q.abs() >= LEARN_MIN_MOVE) {
            return;
        }
        // A first residual past the bound is a contact closing, friction turning, a jump in
        // the input: nothing a smooth move's curvature predicts. Keep what the smooth move
        // before it taught, rather than learn from it: the motion after a jump in the rig's
        // command is most often the smooth one again.
        let regular = m.active[..m.n]
            .iter()
            .all(|&ip| self.first_res[ip].abs() <= pred.bound);
        if !regular {
            return;
        }
        // What the prediction took off, plus what it still missed. A curvature too large to
        // take off is replaced by what this move shows.
        let per_q = 1.0 / q;
        for &ip in &m.active[..m.n] {
            let took = if pred.curved { m.curv[ip] } else { 0.0 };
            let c = took + self.first_res[ip] * per_q;
            m.curv[ip] = if c.is_finite() { c } else { 0.0 };
        }
    }

    fn continuation(&mut self, targets: &[(AxisMode, f64); 6], n: u32) -> Option<SpringState> {
        let (mut r, mut s) = (self.warm_pose, self.warm_swing);
        let mut last = None;
        for k in 1..=n {
            let w = k as f64 / n as f64;
            let mut t = *targets;
            for (j, (m, v)) in t.iter_mut().enumerate() {
                let from = match m {
                    AxisMode::Displacement => self.warm_pose[j],
                    AxisMode::Force => self.last_force[j],
                };
                *v = from + w * (*v - from);
            }
            let st = self.newton(&t, r, s)?;
            r = st.r;
            s = st.eye_swing;
            last = Some(st);
        }
        last
    }

    fn newton(
        &mut self,
        targets: &[(AxisMode, f64); 6],
        mut r: Vector6<f64>,
        mut s: [f64; 2],
    ) -> Option<SpringState> {
        // Unknowns: the force-driven axes and the shackle swings; displacement-driven axes are
        // set outright, so the Newton system is only as large as the rig leaves free.
        let mut active = [0usize; 8];
        let mut n = 0;
        for (k, (m, v)) in targets.iter().enumerate() {
            match m {
                AxisMode::Displacement => r[k] = *v,
                AxisMode::Force => {
                    active[n] = k;
                    n += 1;
                }
            }
        }
        for (i, end) in self.ends.iter().enumerate() {
            match end {
                EndKind::Shackle { .. } => {
                    active[n] = 6 + i;
                    n += 1;
                }
                EndKind::Fixed => s[i] = 0.0,
            }
        }
        for it in 1..=MAX_OUTER {
            // Forces first: the tangents are only needed if another Newton step follows.
            let mut sols = [HalfForce::default(); 2];
            let mut f_ra = [0.0; 6];
            let ra: [f64; 6] = r.into();
            for i in 0..2 {
                let jt = &self.jac_t[i];
                let mut e = jt.mul(&ra);
                e[0] += s[i];
                let sol = self.halves[i].solve_force(&e.into());
                if !sol.converged {
                    return None;
                }
                let mut f: [f64; NE] = sol.force.into();
                f[2] += self.preload[i];
                jt.tr_mul_add(&f, &mut f_ra);
                sols[i] = sol;
            }
            let mut f_r = Vector6::from(f_ra);
            let fz_el = f_r[AX_Z];
            let z = r[AX_Z];
            // Friction and damper on the vertical axis; their slopes are kept for the Jacobian.
            let (mut fz, mut kz_extra) = (fz_el, 0.0);
            if let Some(fr) = &self.friction {
                let ev = fr.eval(z, fz_el, 0.0);
                fz = ev.force;
                kz_extra = ev.slope;
            }
            let mut fd = 0.0;
            if let Some(d) = &self.damper {
                let (f, k) = d.eval(z);
                fd = f;
                fz += f;
                kz_extra += k;
            }
            f_r[AX_Z] = fz;

            let mut res = [0.0; 8];
            for (k, (m, v)) in targets.iter().enumerate() {
                if *m == AxisMode::Force {
                    res[k] = f_r[k] - v;
                }
            }
            let mut kap = [0.0; 2];
            for i in 0..2 {
                let EndKind::Shackle { length, hanging } = self.ends[i] else {
                    continue;
                };
                let sg = if hanging { 1.0 } else { -1.0 };
                kap[i] = sg * (sols[i].force[2] + self.preload[i]) / length;
                res[6 + i] = sols[i].force[0] + kap[i] * s[i];
            }
            if it == 1 {
                self.first_res = res;
            }
            if active[..n].iter().all(|&k| res[k].abs() < FORCE_TOL) {
                let mut st = self.state(r, s, &sols, f_r, fz_el, fd, it);
                st.shackle_residual = [res[6], res[7]];
                return Some(st);
            }

            // The first corrections use the remembered Jacobian (a chord step: no tangents of
            // the halves, which cost as much as an evaluation); if they do not converge, Newton
            // proper takes over and refreshes the memo.
            if it <= CHORD_STEPS
                && let Some(m) = self
                    .memo
                    .as_ref()
                    .filter(|m| m.modes == targets.map(|t| t.0))
            {
                let mut b = [0.0; 8];
                for (p, &ip) in m.active[..m.n].iter().enumerate() {
                    b[p] = -res[ip];
                }
                if m.inv.solve(&mut b) {
                    m.apply(&b, &mut r, &mut s);
                    continue;
                }
            }
            let jm = self.rig_jacobian(&s, &kap, kz_extra);
            let mut b = [0.0; 8];
            for (p, &ip) in active[..n].iter().enumerate() {
                b[p] = -res[ip];
            }
            let Some(inv) = Inverse::new(n, |p, q| jm[active[p]][active[q]]) else {
                self.memo = None;
                return None;
            };
            let modes = targets.map(|t| t.0);
            let curv = match &self.memo {
                Some(old) if old.modes == modes => old.curv,
                _ => [0.0; 8],
            };
            let m = JacobianMemo {
                jm,
                inv,
                active,
                n,
                modes,
                curv,
                updates: 0,
                last_move: [0.0; 8],
            };
            if !m.inv.solve(&mut b) {
                return None;
            }
            m.apply(&b, &mut r, &mut s);
            self.memo = Some(m);
        }
        None
    }

    /// The rig Jacobian over all eight unknowns at the halves' last solves: row k < 6 the
    /// derivative of rig force k, rows 6, 7 the shackle balances, columns the six axes and
    /// the two swings. `kap` is each shackle's pendulum stiffness, `kz_extra` what friction
    /// and damper add on the vertical axis.
    fn rig_jacobian(&self, s: &[f64; 2], kap: &[f64; 2], kz_extra: f64) -> [[f64; 8]; 8] {
        let tangents = [self.halves[0].tangent(), self.halves[1].tangent()];
        // Dense here: matrix products, at a Newton step proper only.
        let jac_t = self.jac_t.map(|m| {
            let a = m.to_dense();
            J56::from_fn(|r, c| a[r][c])
        });
        let mut k_r = SMatrix::<f64, 6, 6>::zeros();
        for (jt, t) in jac_t.iter().zip(&tangents) {
            k_r += jt.transpose() * (t * jt);
        }
        k_r[(AX_Z, AX_Z)] += kz_extra;
        let mut jm = [[0.0; 8]; 8];
        for (k, row) in jm.iter_mut().enumerate().take(6) {
            for j in 0..6 {
                row[j] = k_r[(k, j)];
            }
        }
        for i in 0..2 {
            let EndKind::Shackle { length, hanging } = self.ends[i] else {
                continue;
            };
            let row = 6 + i;
            let sg = if hanging { 1.0 } else { -1.0 };
            let g: SMatrix<f64, 1, NE> =
                tangents[i].row(0) + tangents[i].row(2) * (sg * s[i] / length);
            let gr = g * jac_t[i];
            jm[row][..6].copy_from_slice(gr.as_slice());
            jm[row][row] = g[0] + kap[i];
            // The rig rows feel the swing through the pin's x force.
            let col = jac_t[i].transpose() * tangents[i].column(0);
            for (k, r) in jm.iter_mut().enumerate().take(6) {
                r[row] = col[k];
            }
        }
        jm
    }

    /// The elastic tangent stiffness of the rig at `targets` (SI): solves without
    /// committing, then returns the Jacobian of `rig_jacobian` (friction and damper
    /// left out) and the state. `None` if the solve does not converge.
    pub fn tangent_at(
        &mut self,
        targets: &[(AxisMode, f64); 6],
    ) -> Option<([[f64; 8]; 8], SpringState)> {
        let st = self.solve(targets, false)?;
        let mut kap = [0.0; 2];
        for (i, k) in kap.iter_mut().enumerate() {
            if let EndKind::Shackle { length, hanging } = self.ends[i] {
                let sg = if hanging { 1.0 } else { -1.0 };
                *k = sg * st.eye_force[i][2] / length;
            }
        }
        Some((self.rig_jacobian(&st.eye_swing, &kap, 0.0), st))
    }

    /// The main leaf's peak bending stress at the design load \[Pa\] and its place [m from the
    /// seat centre, negative on the rear half].
    pub fn main_leaf_stress(&self) -> (f64, f64) {
        let mut best = (0.0, 0.0);
        for i in 0..2 {
            let (sigma, x) = self.halves[i].main_leaf_stress(self.preload[i], self.lengths[i]);
            if sigma > best.0 {
                best = (sigma, if i == 0 { x } else { -x });
            }
        }
        best
    }

    /// Whether eye `i` (0 front, 1 rear) hangs on a shackle.
    pub fn is_shackle(&self, i: usize) -> bool {
        matches!(self.ends[i], EndKind::Shackle { .. })
    }

    #[allow(clippy::too_many_arguments)]
    fn state(
        &self,
        r: Vector6<f64>,
        s: [f64; 2],
        sols: &[HalfForce; 2],
        f_r: Vector6<f64>,
        fz_el: f64,
        fd: f64,
        iterations: u32,
    ) -> SpringState {
        let u = Vector6::from(self.seat_map.mul(&r.into()));
        let mut st = SpringState {
            r,
            u,
            f_rig: f_r,
            fz_elastic: fz_el,
            friction: f_r[AX_Z] - fd - fz_el,
            damper: fd,
            iterations,
            ..SpringState::default()
        };
        let mut f_seat = [0.0; 6];
        for i in 0..2 {
            let mut f: [f64; NE] = sols[i].force.into();
            f[2] += self.preload[i];
            self.jac[i].tr_mul_add(&f, &mut f_seat);
            st.eye_force[i] = self.rot[i].mul(&[f[0], f[1], f[2]]);
            st.eye_swing[i] = s[i];
            st.contact[i] = sols[i].contact_force;
            st.shortening[i] = sols[i].shortening;
        }
        st.f_seat = Vector6::from(f_seat);
        st.f_seat[2] += f_r[AX_Z] - fz_el;
        st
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

    fn write_outputs(st: &SpringState, o: &mut [f64]) {
        for (k, a) in AXES.iter().enumerate() {
            // Divided, not multiplied by 1000: a command of 20.26 mm then echoes as 20.26, not
            // 20.260000000000005.
            o[a.pos_out] = st.r[k] / a.pos_scale;
            o[a.force_out] = st.f_rig[k];
        }
        for (k, &i) in SEAT_OUT.iter().enumerate() {
            o[i] = st.f_seat[k];
        }
        o[out::SEAT_X] = st.u[0] / MM;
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
        if input.len() != inp::COUNT || output.len() != out::COUNT {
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
        let written = self.solve_then(&targets, true, |st| {
            Self::write_outputs(st, output);
            st.iterations
        });
        match written {
            Some(iterations) => StepStatus {
                converged: true,
                iterations,
                invalid_input: false,
            },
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
    fn tunables(&self) -> Vec<super::Tunable> {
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
                super::Tunable {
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

    fn set_tunable(&mut self, index: usize, value: f64) -> Result<f64, super::TuneError> {
        use super::{TuneError, tune_range};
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

#[cfg(test)]
mod tests {
    use super::super::ports::names_unique;
    use super::*;

    #[test]
    fn port_tables_are_consistent() {
        assert!(names_unique(&inp::TABLE));
        assert!(names_unique(&out::TABLE));
        // Each axis reads and writes ports of its own name, in the unit its scale converts.
        for a in &AXES {
            let axis = inp::TABLE[a.mode].name.trim_end_matches(".mode");
            for (table, i) in [
                (&inp::TABLE[..], a.pos_in),
                (&inp::TABLE[..], a.force_in),
                (&out::TABLE[..], a.pos_out),
                (&out::TABLE[..], a.force_out),
            ] {
                assert!(table[i].name.starts_with(&format!("{axis}.")), "{axis}");
            }
            assert_eq!(inp::TABLE[a.pos_in].name, out::TABLE[a.pos_out].name);
            assert_eq!(inp::TABLE[a.force_in].name, out::TABLE[a.force_out].name);
            let unit = inp::TABLE[a.pos_in].unit;
            assert_eq!(a.pos_scale, if unit == "mm" { MM } else { MRAD }, "{axis}");
        }
    }
}
