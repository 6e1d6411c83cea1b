//! The virtual spring test bench: characterises a configured spring the way a bench does.
//!
//! Owns the bench procedures (small symmetric displacements about the design position for the
//! rates, a quasi-static sweep for the shortening curve, sine cycles for the friction loop).
//! Rates are elastic (friction and damper have no history in a non-committing solve). Pure
//! computation over [`LeafSpring`], and over a tandem [`super::equalizer::Bogie`]'s elastic
//! copy ([`bogie`]); no I/O.

use serde::Serialize;

use super::AxisMode::{Displacement as D, Force as F};
use super::spring::{
    AX_BRAKE, AX_ROLL, AX_WINDUP, AX_Y, AX_YAW, AX_Z, EndKind, LeafSpring, SpringState,
};
use super::stack::Stack;
use super::units::MM;
use super::{AxisMode, Model};

#[derive(Debug, Clone, Serialize, PartialEq)]
/// One point of the bench's vertical sweep: where the seat and the eyes are at a deflection.
pub struct ShorteningPoint {
    /// Vertical seat displacement \[mm\] (up is compression).
    pub z_mm: f64,
    /// Vertical seat force there \[N\].
    pub fz_n: f64,
    /// Longitudinal seat position \[mm\] (it finds its own x).
    pub seat_x_mm: f64,
    /// Front half's shortening Δ \[mm\].
    pub front_shortening_mm: f64,
    /// Rear half's shortening Δ \[mm\].
    pub rear_shortening_mm: f64,
    /// Rear (shackle) eye's swing along x \[mm\].
    pub rear_eye_swing_mm: f64,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
/// The friction loop the bench drives: a vertical sine and the energy the leaf friction takes.
pub struct Hysteresis {
    /// Sine amplitude \[mm\].
    pub amplitude_mm: f64,
    /// Sine frequency \[Hz\].
    pub frequency_hz: f64,
    /// ∮ F dz over the second cycle \[J\].
    pub loop_area_j: f64,
    /// Force mismatch after one full cycle \[N\]: a closed loop is ~0.
    pub closure_n: f64,
}

/// The five rates of a spring (SI).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Rates {
    /// Vertical rate \[N/m\].
    pub vertical_rate_n_per_m: f64,
    /// Torsional (roll) rate \[N·m/rad\].
    pub torsional_rate_nm_per_rad: f64,
    /// Wind-up rate \[N·m/rad\].
    pub windup_rate_nm_per_rad: f64,
    /// Lateral rate \[N/m\].
    pub lateral_rate_n_per_m: f64,
    /// Longitudinal rate \[N/m\].
    pub longitudinal_rate_n_per_m: f64,
}

/// The bench's axes and the secant steps of each: ±1 mm, ±1 mrad, ±0.1 mm longitudinally
/// (the stiffest axis).
const RATE_AXES: [(usize, f64); 5] = [
    (AX_Z, 1.0 * MM),
    (AX_ROLL, 1e-3),
    (AX_WINDUP, 1e-3),
    (AX_Y, 1.0 * MM),
    (AX_BRAKE, 0.1 * MM),
];

fn rates(
    s: &mut LeafSpring,
    one: impl Fn(&mut LeafSpring, usize, f64) -> Result<f64, String>,
) -> Result<Rates, String> {
    let mut r = [0.0; 5];
    for (k, (axis, h)) in RATE_AXES.iter().enumerate() {
        r[k] = one(s, *axis, *h)?;
    }
    Ok(Rates {
        vertical_rate_n_per_m: r[0],
        torsional_rate_nm_per_rad: r[1],
        windup_rate_nm_per_rad: r[2],
        lateral_rate_n_per_m: r[3],
        longitudinal_rate_n_per_m: r[4],
    })
}

/// The rates as tangents at the design point ([`tangent_rate`]).
pub fn tangent_rates(s: &mut LeafSpring) -> Result<Rates, String> {
    rates(s, |s, axis, _| tangent_rate(s, axis))
}

/// The rates as ±step secants about the design point ([`rate`]).
pub fn secant_rates(s: &mut LeafSpring) -> Result<Rates, String> {
    rates(s, rate)
}

#[derive(Debug, Clone, Serialize, PartialEq)]
/// What `leafhil bench` reports for a spring.
pub struct BenchReport {
    /// The seat load of the design position \[N\].
    pub design_load_n: f64,
    /// The rates as tangents at the design point: the model's own stiffness there.
    #[serde(flatten)]
    pub tangent: Rates,
    /// The same rates as ±1 mm (±1 mrad; ±0.1 mm longitudinally) secants, as a bench with a
    /// finite stroke measures them.
    pub secant: Rates,
    /// The main leaf's bending stress at the design load \[MPa\] (the von Mises stress of its
    /// outer fibre, where the shear vanishes) and where it peaks.
    pub main_leaf_stress_mpa: f64,
    /// Where the main leaf's stress peaks, from the seat centre \[mm\].
    pub main_leaf_stress_at_mm: f64,
    /// Each leaf's peak bending stress at the design load, and its shape.
    pub leaves: Vec<LeafReport>,
    /// What the spring is built from, as its config resolved it.
    pub construction: Construction,
    /// The vertical sweep, `sweep_points` points over ±`travel`.
    pub shortening_curve: Vec<ShorteningPoint>,
    /// The friction loop, for a spring with friction.
    pub hysteresis: Option<Hysteresis>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
/// One leaf of one half: its peak bending stress at the design load and its shape.
pub struct LeafReport {
    /// `front` or `rear`.
    pub half: &'static str,
    /// 1 for the main leaf, counting down the stack.
    pub leaf: usize,
    /// Reach from the seat centre \[mm\].
    pub length_mm: f64,
    /// It carries the eye's axial force (reaches the eye or wraps it).
    pub carries_eye_force: bool,
    /// Peak outer-fibre bending stress at the design load \[MPa\] (the stack bending with one
    /// curvature).
    pub peak_stress_mpa: f64,
    /// Where it peaks, from the seat centre \[mm\] (negative on the rear half).
    pub peak_at_mm: f64,
    /// `[x, width, thickness]` \[mm\] from the seat centre to the leaf's end.
    pub profile_mm: Vec<[f64; 3]>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
/// What one half is built from.
pub struct HalfReport {
    /// Seat centre to eye centre \[mm\].
    pub length_mm: f64,
    /// Rigid length from the seat centre (half the U-bolt seat) \[mm\].
    pub clamp_mm: f64,
    /// Eye centre above the beam axis \[mm\].
    pub eye_radius_mm: f64,
    /// `fixed` or `shackle`.
    pub end: &'static str,
    /// The shackle's link length \[mm\], for a shackle.
    pub shackle_length_mm: Option<f64>,
    /// A hanging shackle (else standing), for a shackle.
    pub shackle_hanging: Option<bool>,
    /// The bushing's radial rate (x and z) \[N/mm\]; `None`: a rigid eye.
    pub eye_radial_n_per_mm: Option<f64>,
    /// The bushing's axial rate (y) \[N/mm\].
    pub eye_axial_n_per_mm: Option<f64>,
    /// The bushing's conical rate about x \[N·m/rad\]; `None`: rigid.
    pub eye_twist_nm_per_rad: Option<f64>,
    /// The bushing's conical rate about z \[N·m/rad\]; `None`: free.
    pub eye_yaw_nm_per_rad: Option<f64>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
/// What the spring is built from, as its config resolved it (a stiffness-based spring's
/// derived leaves included): enough to build a solid model of the same spring.
pub struct Construction {
    /// Young's modulus \[MPa\].
    pub youngs_modulus_mpa: f64,
    /// Shear modulus \[MPa\].
    pub shear_modulus_mpa: f64,
    /// The brake force line below the seat \[mm\].
    pub brake_lever_mm: f64,
    /// How the leaves share the load: `"tied"` or `"summed"` (`spring.stack`).
    pub stack: &'static str,
    /// A tied stack's tip liner between tapered leaves \[mm\]; `None` for a summed stack.
    pub tip_liner_mm: Option<f64>,
    /// Front and rear half.
    pub front: HalfReport,
    /// See `front`.
    pub rear: HalfReport,
}

const HALF_NAMES: [&str; 2] = ["front", "rear"];

fn half_report(s: &LeafSpring, i: usize) -> HalfReport {
    let g = &s.half(i).geometry;
    let (end, shackle_length_mm, shackle_hanging) = match s.end_kind(i) {
        EndKind::Fixed => ("fixed", None, None),
        EndKind::Shackle { length, hanging } => ("shackle", Some(length / MM), Some(hanging)),
    };
    let b = g.bushing;
    HalfReport {
        length_mm: g.length / MM,
        clamp_mm: g.clamp / MM,
        eye_radius_mm: g.eye_radius / MM,
        end,
        shackle_length_mm,
        shackle_hanging,
        eye_radial_n_per_mm: b.map(|b| b.radial * MM),
        eye_axial_n_per_mm: b.map(|b| b.axial * MM),
        eye_twist_nm_per_rad: b.and_then(|b| b.twist),
        eye_yaw_nm_per_rad: b.and_then(|b| b.yaw),
    }
}

/// The spring's construction and each leaf's stress at the design load.
pub fn construction(s: &LeafSpring) -> (Construction, Vec<LeafReport>) {
    let g = &s.half(0).geometry;
    let c = Construction {
        youngs_modulus_mpa: g.youngs_modulus / 1e6,
        shear_modulus_mpa: g.shear_modulus / 1e6,
        brake_lever_mm: s.brake_lever() / MM,
        stack: match g.stack {
            Stack::Summed => "summed",
            Stack::Tied { .. } => "tied",
        },
        tip_liner_mm: match g.stack {
            Stack::Summed => None,
            Stack::Tied { liner } => Some(liner / MM),
        },
        front: half_report(s, 0),
        rear: half_report(s, 1),
    };
    let stresses = s.leaf_stresses();
    let mut leaves = Vec::new();
    for (i, name) in HALF_NAMES.iter().enumerate() {
        for (k, (shape, (sigma, at))) in s
            .half(i)
            .geometry
            .leaves
            .iter()
            .zip(&stresses[i])
            .enumerate()
        {
            leaves.push(LeafReport {
                half: name,
                leaf: k + 1,
                length_mm: shape.length / MM,
                carries_eye_force: shape.carries_eye_force,
                peak_stress_mpa: sigma / 1e6,
                peak_at_mm: at / MM,
                profile_mm: shape
                    .profile
                    .iter()
                    .map(|&(x, w, h)| [x / MM, w / MM, h / MM])
                    .collect(),
            });
        }
    }
    (c, leaves)
}

/// Bench settings.
#[derive(Debug, Clone, Copy)]
pub struct BenchSettings {
    /// Vertical travel of the shortening sweep, ± \[m\].
    pub travel: f64,
    /// Points of the sweep.
    pub sweep_points: usize,
    /// Friction loop amplitude \[m\] and frequency \[Hz\].
    pub amplitude: f64,
    /// See `amplitude`.
    pub frequency: f64,
    /// The model's step \[s\].
    pub dt: f64,
}

/// Rig set-up for a rate: the measured axis displacement-driven, the vertical axis held at the
/// design position, brake and wind-up free (the seat finds its own x and wind-up), the rest as
/// a bench holds them.
fn setup(axis: usize, value: f64) -> [(AxisMode, f64); 6] {
    let mut t = [(F, 0.0); 6];
    t[AX_Z] = (D, 0.0);
    t[AX_ROLL] = (D, 0.0);
    t[AX_YAW] = (D, 0.0);
    t[axis] = (D, value);
    t
}

fn solve(s: &mut LeafSpring, t: &[(AxisMode, f64); 6]) -> Result<SpringState, String> {
    s.solve(t, false)
        .ok_or_else(|| format!("bench solve did not converge at {t:?}"))
}

/// Central-difference rate of `axis` about the design position, step `h` (SI).
pub fn rate(s: &mut LeafSpring, axis: usize, h: f64) -> Result<f64, String> {
    s.reset();
    let p = solve(s, &setup(axis, h))?;
    let m = solve(s, &setup(axis, -h))?;
    let pick = |st: &SpringState| {
        if axis == AX_Z {
            st.fz_elastic
        } else {
            st.f_rig[axis]
        }
    };
    Ok((pick(&p) - pick(&m)) / (2.0 * h))
}

/// Tangent rate of `axis` at the design position (SI): the model's own Jacobian there, with
/// the unknowns the bench leaves free (the force-driven axes, the shackle swings) condensed
/// out — K_aa − K_aU·K_UU⁻¹·K_Ua. What a bench measures with a vanishing stroke, where
/// [`rate`]'s ±1 mm secant also carries the curvature of the shortening.
pub fn tangent_rate(s: &mut LeafSpring, axis: usize) -> Result<f64, String> {
    s.reset();
    let t = setup(axis, 0.0);
    let (jm, _) = s
        .tangent_at(&t)
        .ok_or_else(|| format!("bench solve did not converge at {t:?}"))?;
    let mut free: Vec<usize> = (0..6).filter(|&k| t[k].0 == F).collect();
    free.extend((0..2).filter(|&i| s.is_shackle(i)).map(|i| 6 + i));
    let n = free.len();
    let kuu = nalgebra::DMatrix::from_fn(n, n, |i, j| jm[free[i]][free[j]]);
    let kua = nalgebra::DMatrix::from_fn(n, 1, |i, _| jm[free[i]][axis]);
    let kau = nalgebra::DMatrix::from_fn(1, n, |_, j| jm[axis][free[j]]);
    let x = kuu
        .lu()
        .solve(&kua)
        .ok_or("the bench's free axes have a singular stiffness")?;
    s.reset();
    Ok(jm[axis][axis] - (kau * x)[(0, 0)])
}

/// The vertical rate as a ±1 mm secant \[N/m\].
pub fn vertical_rate(s: &mut LeafSpring) -> Result<f64, String> {
    rate(s, AX_Z, 1.0 * MM)
}

/// The five bench rates (vertical, torsional, wind-up, lateral, longitudinal; SI), each of
/// which a physical spring has positive and finite. A config that gives anything else
/// (an overflowing modulus, an absurd design load) is refused at load with the figures.
pub fn sanity(s: &mut LeafSpring) -> Result<(), String> {
    let rates = [
        ("vertical", vertical_rate(s)?, "N/mm", 1e-3),
        ("torsional (roll)", rate(s, AX_ROLL, 1e-3)?, "N·m/rad", 1.0),
        ("wind-up", rate(s, AX_WINDUP, 1e-3)?, "N·m/rad", 1.0),
        ("lateral", rate(s, AX_Y, 1.0 * MM)?, "N/mm", 1e-3),
        ("longitudinal", rate(s, AX_BRAKE, 0.1 * MM)?, "N/mm", 1e-3),
    ];
    s.reset();
    for (name, r, unit, scale) in rates {
        if !(r.is_finite() && r > 0.0) {
            return Err(format!(
                "the {name} bench rate comes out {} {unit}: a spring's rates are positive and \
                 finite (check the moduli, the geometry and the design load)",
                r * scale
            ));
        }
    }
    Ok(())
}

/// Runs the whole bench: tangent and secant rates, the main leaf's stress, the sweep and, with friction, the loop.
pub fn run(
    s: &mut LeafSpring,
    design_load: f64,
    set: &BenchSettings,
) -> Result<BenchReport, String> {
    let tangent = tangent_rates(s)?;
    let secant = secant_rates(s)?;
    let (stress, at) = s.main_leaf_stress();
    let (construction, leaves) = construction(s);
    let mut curve = Vec::with_capacity(set.sweep_points);
    s.reset();
    let n = set.sweep_points.max(2);
    for i in 0..n {
        let z = -set.travel + 2.0 * set.travel * i as f64 / (n - 1) as f64;
        let st = solve(s, &setup(AX_Z, z))?;
        curve.push(ShorteningPoint {
            z_mm: z / MM,
            fz_n: st.fz_elastic,
            seat_x_mm: st.seat_pose[0] / MM,
            front_shortening_mm: st.shortening[0] / MM,
            rear_shortening_mm: st.shortening[1] / MM,
            rear_eye_swing_mm: st.eye_swing[1] / MM,
        });
    }
    let hysteresis = if s.has_friction() {
        Some(friction_loop(s, set.amplitude, set.frequency, set.dt)?)
    } else {
        None
    };
    s.reset();
    Ok(BenchReport {
        design_load_n: design_load,
        tangent,
        secant,
        main_leaf_stress_mpa: stress / 1e6,
        main_leaf_stress_at_mm: at / MM,
        leaves,
        construction,
        shortening_curve: curve,
        hysteresis,
    })
}

/// Drives z with a sine through the model's own step (friction committed every step) and
/// integrates the work of the vertical force over the second cycle.
pub fn friction_loop(
    s: &mut LeafSpring,
    amp: f64,
    freq: f64,
    dt: f64,
) -> Result<Hysteresis, String> {
    s.reset();
    let per = crate::num::saturating_usize((1.0 / (freq * dt)).round().max(8.0));
    let mut input = s.default_inputs();
    let mut output = vec![0.0; s.outputs().len()];
    let zi = s.input_index("z.z_mm").ok_or("no z.z_mm port")?;
    let zm = s.input_index("z.mode").ok_or("no z.mode port")?;
    let fo = s.output_index("z.fz_n").ok_or("no z.fz_n port")?;
    input[zm] = AxisMode::Displacement.code();
    let mut area = 0.0;
    let mut prev: Option<(f64, f64)> = None;
    let mut f_start = 0.0;
    let mut f_end = 0.0;
    for k in 0..=(3 * per) {
        let z = amp * libm::sin(2.0 * std::f64::consts::PI * k as f64 / per as f64);
        input[zi] = z / MM;
        let st = s.step(&input, &mut output);
        if !st.ok() {
            return Err(format!("friction loop step {k} failed: {st:?}"));
        }
        let f = output[fo];
        if k == per {
            f_start = f;
        }
        if k == 2 * per {
            f_end = f;
        }
        if k > per
            && k <= 2 * per
            && let Some((z0, f0)) = prev
        {
            area += 0.5 * (f + f0) * (z - z0);
        }
        prev = Some((z, f));
    }
    s.reset();
    Ok(Hysteresis {
        amplitude_mm: amp / MM,
        frequency_hz: freq,
        loop_area_j: area.abs(),
        closure_n: (f_end - f_start).abs(),
    })
}

/// What `leafhil bench` reports for a tandem bogie (seed 000 eq. 7–8), on its elastic part
/// (friction and dampers left out, so a rate has no history).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct BogieReport {
    /// Rate of one axle end when all four ends move together, at the design position [N/m].
    pub vertical_rate_n_per_m: f64,
    /// The configured angular bending stiffness C_M [N·m/rad].
    pub c_m_nm_per_rad: f64,
    /// C_M as the vertical rate implies it: k·a²/2 with a = l_b/2 [N·m/rad].
    pub c_m_from_rate_nm_per_rad: f64,
    /// Roll moment of both axles together per radian of roll of both (eq. 7) [N·m/rad].
    pub roll_rate_nm_per_rad: f64,
    /// Rate of an axle end when the two axles of a side move against each other [N/m]: the
    /// equalizing — a free trunnion makes it zero.
    pub differential_rate_n_per_m: f64,
    /// The differential motion costs nothing beside the common-mode rate (< 10⁻⁹ of it).
    pub equalizing: bool,
}

/// Bench of a bogie: ±1 mm and ±1 mrad about the design position, on its own step.
pub fn bogie(b: &super::equalizer::Bogie) -> BogieReport {
    use super::equalizer::{AXLE_OUT, END_IN, END_OUT};
    let mut e = b.elastic_copy();
    let mut out = vec![0.0; e.outputs().len()];
    // Outputs for deflections h[axle][side] [m] from a fresh state.
    let mut at = |h: [[f64; 2]; 2]| {
        let mut input = e.default_inputs();
        for (axle, ends) in END_IN.iter().enumerate() {
            for (side, &i) in ends.iter().enumerate() {
                input[i] = h[axle][side] / MM;
            }
        }
        e.reset();
        e.step(&input, &mut out);
        out.clone()
    };
    let d = 1.0 * MM;
    let end = |o: &[f64]| o[END_OUT[0][0]];
    let up = at([[d, d], [d, d]]);
    let down = at([[-d, -d], [-d, -d]]);
    let k = (end(&up) - end(&down)) / (2.0 * d);
    let diff_up = at([[d, d], [-d, -d]]);
    let diff_down = at([[-d, -d], [d, d]]);
    let k_diff = (end(&diff_up) - end(&diff_down)) / (2.0 * d);
    let psi = 1e-3;
    let half = 0.5 * b.spring_track() * psi;
    let roll = |o: &[f64]| AXLE_OUT.iter().map(|&(_, mx)| o[mx]).sum::<f64>();
    let r_up = at([[half, -half], [half, -half]]);
    let r_down = at([[-half, half], [-half, half]]);
    let a = b.arm();
    BogieReport {
        vertical_rate_n_per_m: k,
        c_m_nm_per_rad: b.c_m(),
        c_m_from_rate_nm_per_rad: k * a * a / 2.0,
        roll_rate_nm_per_rad: (roll(&r_up) - roll(&r_down)) / (2.0 * psi),
        differential_rate_n_per_m: k_diff,
        equalizing: k_diff.abs() <= 1e-9 * k.abs().max(1.0),
    }
}
