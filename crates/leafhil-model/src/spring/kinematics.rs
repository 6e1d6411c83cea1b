//! The rig kinematics of the spring: each half's pin motion from the seat's (its sparse
//! pattern), the seat's motion from the rig coordinates through the brake lever, each half's
//! frame, and the design load's preload on the pins. Geometry only: no force, no solve.

use nalgebra::{Matrix3, SMatrix};

use crate::ModelError;
use crate::half::NE;
use crate::linalg::{Pattern, Sparse};

use super::{AX_BRAKE, AX_ROLL, AX_WINDUP, AX_Y, AX_YAW, AX_Z};

/// Pin motion (x, y, z, α, ψ) of one half from the six seat or rig coordinates.
pub(super) type J56 = SMatrix<f64, NE, 6>;

/// Where a half's kinematic map can be non-zero. Each half's frame is the seat's turned about
/// z (by 0 or π) and its pin lies in the x–z plane, so the map is planar: the pin's in-plane
/// motion (x, z) follows x, z and the wind-up β, its out-of-plane motion (y, twist α, yaw ψ)
/// follows y, roll and yaw. Nine entries of thirty.
#[derive(Debug, Clone, Copy)]
pub(super) struct PinPattern;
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
pub(super) type PinMap = Sparse<PinPattern, NE, 6, 9>;

/// Where the seat motion from the rig coordinates can be non-zero: the identity, and the
/// brake lever carrying the wind-up into the seat's x.
#[derive(Debug, Clone, Copy)]
pub(super) struct SeatPattern;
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
pub(super) struct DiagonalPattern;
impl Pattern<3, 3, 3> for DiagonalPattern {
    const AT: [(usize, usize); 3] = [(0, 0), (1, 1), (2, 2)];
}

/// The design load's holding force on each pin [N]: the seat load shared by the halves'
/// lever arms, each eye taking the share of the other half's length.
pub(super) fn preload_of(load: f64, [lf, lr]: [f64; 2]) -> [f64; 2] {
    let total = lf + lr;
    [-load * lr / total, -load * lf / total]
}

fn skew(r: &nalgebra::Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -r.z, r.y, r.z, 0.0, -r.x, -r.y, r.x, 0.0)
}

/// The spring's kinematic maps, each on its sparse pattern.
pub(super) struct Maps {
    /// e_i = J_i u: each half's pin motion from the seat's.
    pub(super) jac: [PinMap; 2],
    /// J_i T: each half's pin motion straight from the rig coordinates.
    pub(super) jac_t: [PinMap; 2],
    /// Each half's frame in the global one.
    pub(super) rot: [Sparse<DiagonalPattern, 3, 3, 3>; 2],
    /// u = T r: the seat's motion from the rig coordinates.
    pub(super) seat_map: Sparse<SeatPattern, 6, 6, 7>,
}

impl Maps {
    /// The maps of halves `lengths` \[m\] long with eyes of `radii` \[m\], the brake force
    /// line `brake_lever` \[m\] below the seat.
    pub(super) fn new(
        [lf, lr]: [f64; 2],
        radii: [f64; 2],
        brake_lever: f64,
    ) -> Result<Self, ModelError> {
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
        t[(0, AX_WINDUP)] = brake_lever; // x_seat = x_brake + h_b β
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
            jac: [pin_map(&jac[0])?, pin_map(&jac[1])?],
            jac_t: [pin_map(&jac_t[0])?, pin_map(&jac_t[1])?],
            rot: [frame(&rot[0])?, frame(&rot[1])?],
            seat_map: Sparse::from_fn(|r, c| t[(r, c)]).map_err(|at| off_plane("seat map", at))?,
        })
    }
}
