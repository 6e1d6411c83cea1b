//! One half of a leaf spring (seed 001, Fig. 3): a cantilever of massless beam elements from
//! the rigid clamp to the eye, Guyan-reduced onto the eye.
//!
//! Owns construction (non-equidistant nodes, element assembly, the eye transformation T(r),
//! the eye bushing in series, the reduction) and the per-step static solve of the reduced
//! system with the shortening effect and the S-bump contact. At construction it allocates
//! freely; `solve` works on fixed-size matrices only and never allocates, never panics, and
//! its iteration count is bounded.
//!
//! Frame: x from the seat centre to the eye, z up, y lateral. Masters are the eye pin's
//! x, y, z, its twist α about x and its yaw ψ about z (seed 001 keeps the first four; the
//! yaw is leafhil's, for the bushing's conical rate). The beam end's slope β about the pin
//! axis is a moment-free slave (the eye turns on its pin). The bushing's twist and yaw rates
//! sit in series between the beam end and the pin; without them the twist is rigid and the
//! yaw free, as in seed 001. The S-bump node's vertical DOF is kept as an extra master so
//! that contact is a scalar law on the reduced system (its force is zero while it is open).
//!
//! Shortening: bending shortens the chord by Δ = ½∫(w′² + v′²) ds, a quadratic form
//! Δ = ½ pᵀ D p of the reduced coordinates p (the second reduction). The eye pin then sits at
//! x_pin = x_b − Δ, where x_b is the arc coordinate of the reduced model. The solve is the
//! stationary point of ½ pᵀ K p under that constraint; its multiplier is the axial pin force,
//! so a shackle (free pin) moves while a fixed eye takes the shortening as force.

use nalgebra::{DMatrix, Matrix3, SMatrix, Vector3};

use super::ModelError;
use super::beam;
pub use super::leaves::SectionLaw;
use super::leaves::{self, LeafShape, StressSample};
pub use super::stack::Stack;
use super::stack::{self as tied, TiedDef};
use super::table::Table;

/// Reduced coordinates: x_b, y, z, α, ψ, c (S-bump node vertical displacement).
pub const NR: usize = 6;
/// Index of c in the reduced coordinates.
const C: usize = 5;
/// Pin coordinates handed to a solve: x_pin, y, z, α, ψ.
pub const NE: usize = 5;
/// The reduced coordinates in the half's x–z plane (x_b, z, c) and out of it (y, α, ψ). A
/// straight half bends in the two planes apart and its eye offset couples x with the slope and
/// y with the twist, so K and D have no entry between the two sets: they meet only through the
/// axial force λ and the shortening. [`HalfSpring::new`] checks it.
const IN_PLANE: [usize; 3] = [0, 2, C];
/// See [`IN_PLANE`].
const OUT_OF_PLANE: [usize; 3] = [1, 3, 4];
/// A matrix over the reduced coordinates.
pub type MatR = SMatrix<f64, NR, NR>;
/// A vector over the reduced coordinates.
pub type VecR = SMatrix<f64, NR, 1>;
/// Pin displacement (x, y, z \[m\], α, ψ \[rad\]) and the holding force on it (N, N·m).
pub type Pin = SMatrix<f64, NE, 1>;
/// The tangent of the pin force over the pin coordinates.
pub type PinMat = SMatrix<f64, NE, NE>;

/// Maximum number of elements in one half (seed 001: "up to 10").
pub const MAX_ELEMENTS: usize = 10;

/// An S-bump (wind-up stop) fixed to the seat, acting on one node.
#[derive(Debug, Clone)]
pub struct SBumpDef {
    /// Position from the seat centre \[m\].
    pub x: f64,
    /// Free gap between leaf and stop \[m\].
    pub gap: f64,
    /// +1: the stop is above the leaf; −1: below.
    pub direction: f64,
    /// Contact force \[N\] against penetration \[m\]; zero at zero penetration.
    pub law: Table,
}

/// The eye bushing in series with the beam end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bushing {
    /// Radial stiffness (x and z) [N/m].
    pub radial: f64,
    /// Axial stiffness (y) [N/m].
    pub axial: f64,
    /// Conical rate about the leaf's x axis (the eye's twist) [N·m/rad]; `None`: rigid.
    pub twist: Option<f64>,
    /// Conical rate about the vertical z axis (the eye's yaw) [N·m/rad]; `None`: free.
    pub yaw: Option<f64>,
}

/// Everything needed to build one half, SI units.
pub struct HalfDef {
    /// Seat centre to eye centre \[m\].
    pub length: f64,
    /// Rigid length from the seat centre (half of the U-bolt seat) \[m\].
    pub clamp: f64,
    /// Number of beam elements over the flexible part.
    pub elements: usize,
    /// Eye centre above the beam axis \[m\] (negative: below).
    pub eye_radius: f64,
    /// Eye bushing; `None`: the pin is rigid to the beam end.
    pub bushing: Option<Bushing>,
    /// The S-bump contact, if the half has one.
    pub s_bump: Option<SBumpDef>,
    /// The leaves' sections along the half.
    pub sections: Box<dyn SectionLaw>,
    /// How the leaves share the load.
    pub stack: Stack,
}

/// The reduced half spring, ready to step.
#[derive(Debug, Clone)]
pub struct HalfSpring {
    /// Reduced stiffness over p = (x_b, y, z, α, c) \[SI\].
    pub k: MatR,
    /// Shortening form: Δ = ½ pᵀ D p [1/m].
    pub d: MatR,
    /// Node positions from the seat centre \[m\], clamp root first (a tied stack's stations).
    pub nodes: Vec<f64>,
    /// Index of the S-bump node, if any.
    pub contact_node: Option<usize>,
    s_bump: Option<SBumpDef>,
    /// Warm start (x_b, c, λ) from the previous solve.
    state: Vector3<f64>,
    /// Factor on the S-bump's contact law (live tuning; 1 as configured).
    sbump_scale: f64,
    /// Reduced coordinates of the last converged solve, for [`Self::tangent`].
    last_p: VecR,
    /// The pin displacement of the last converged solve and dw/de (taken there, or at an
    /// earlier solve whose prediction was as good): the next solve starts from the unknowns
    /// moved with the pin, so a smooth rig motion converges in one Newton step instead of two
    /// (state: a replay rebuilds it identically).
    predictor: Option<(Pin, SMatrix<f64, 3, NE>)>,
    /// Full (unreduced) system kept for verification: stiffness, shortening, master indices.
    pub full: FullSystem,
    /// What the half is built from, leaf by leaf.
    pub geometry: HalfGeometry,
    /// Each leaf's stress at the half's nodes over the reduced coordinates.
    leaf_stress: LeafStress,
}

/// Each leaf's outer-fibre bending stress at the half's nodes, linear in the reduced
/// coordinates about the design position plus the design load's share: σ = R p + F_N,i·s
/// [Pa]. Linear: the axial force's second-order moment at large deflection is left out.
///
/// Stored for the step: R column by column, only its in-plane columns (x_b, z, c: a moment
/// about y does not see the out-of-plane coordinates, whose columns are exact zeros), the
/// samples leaf by leaf, and the design load's share kept until the load is retuned; so a
/// step is three sweeps over the samples and one max per leaf over a slice.
#[derive(Debug, Clone)]
struct LeafStress {
    /// R's in-plane columns, column-major: `rows` samples each [Pa per unit coordinate].
    r: Vec<f64>,
    /// s: each sample's stress per unit eye load [Pa/N].
    per_load: Vec<f64>,
    /// The eye load `base` is for \[N\], and F·s per sample \[Pa\].
    load: f64,
    base: Vec<f64>,
    /// Each leaf's samples, `start..end` into the columns.
    ranges: Vec<(usize, usize)>,
    /// The step's σ per sample (scratch, sized at construction).
    sigma: Vec<f64>,
}

impl LeafStress {
    /// From the reduction's basis `phi`, the assembled DOFs under a unit eye load `unit` and
    /// the samples over the assembled DOFs.
    fn new(
        phi: &DMatrix<f64>,
        unit: &[f64],
        mut samples: Vec<StressSample>,
    ) -> Result<Self, ModelError> {
        samples.sort_by_key(|s| s.leaf);
        let leaves = samples.iter().map(|s| s.leaf + 1).max().unwrap_or(0);
        let rows = samples.len();
        let mut r = vec![0.0; rows * IN_PLANE.len()];
        let mut per_load = vec![0.0; rows];
        for (row, s) in samples.iter().enumerate() {
            for &(i, c) in &s.form {
                for (col, &j) in IN_PLANE.iter().enumerate() {
                    if j < phi.ncols() {
                        r[col * rows + row] += c * phi[(i, j)];
                    }
                }
                for &j in &OUT_OF_PLANE {
                    if j < phi.ncols() && phi[(i, j)] != 0.0 {
                        return Err(ModelError::Geometry(
                            "internal: a leaf's bending stress sees an out-of-plane coordinate"
                                .into(),
                        ));
                    }
                }
            }
            per_load[row] = s.eval(unit);
        }
        let ranges = (0..leaves)
            .map(|l| {
                let start = samples.partition_point(|s| s.leaf < l);
                (start, samples.partition_point(|s| s.leaf <= l))
            })
            .collect();
        Ok(Self {
            r,
            per_load,
            load: 0.0,
            base: vec![0.0; rows],
            ranges,
            sigma: vec![0.0; rows],
        })
    }

    /// Each leaf's peak |σ| \[Pa\] over its samples at reduced coordinates `p` and an eye load
    /// `preload` \[N\], into `out[..leaves]`. No allocation.
    fn peaks(&mut self, p: &VecR, preload: f64, out: &mut [f64]) {
        let rows = self.sigma.len();
        if preload.to_bits() != self.load.to_bits() {
            self.load = preload;
            for (b, s) in self.base.iter_mut().zip(&self.per_load) {
                *b = preload * s;
            }
        }
        self.sigma.copy_from_slice(&self.base);
        for (col, j) in self.r.chunks_exact(rows.max(1)).zip(IN_PLANE) {
            let pj = p[j];
            for (o, rj) in self.sigma.iter_mut().zip(col) {
                *o += rj * pj;
            }
        }
        for (o, &(a, b)) in out.iter_mut().zip(&self.ranges) {
            *o = self.sigma.get(a..b).map_or(0.0, peak);
        }
    }
}

/// The largest |x| of `xs`, in four independent lanes (a single running max is a chain of
/// dependent comparisons as long as the slice). A plain comparison, not `f64::max`'s care for
/// NaN: the stresses of a converged solve are finite.
fn peak(xs: &[f64]) -> f64 {
    let mut m = [0.0f64; 4];
    let mut chunks = xs.chunks_exact(4);
    for c in &mut chunks {
        for (mk, x) in m.iter_mut().zip(c) {
            let a = x.abs();
            *mk = if a > *mk { a } else { *mk };
        }
    }
    for (mk, x) in m.iter_mut().zip(chunks.remainder()) {
        let a = x.abs();
        *mk = if a > *mk { a } else { *mk };
    }
    m.into_iter().fold(0.0, |a, b| if b > a { b } else { a })
}

/// Every assembled DOF under a unit vertical force on the eye, the pin's other in-plane
/// coordinates (x_b, the S-bump's c) force-free: the in-plane block of the reduced stiffness
/// `kr` solved, then Φ p. The out-of-plane coordinates stay at zero: a vertical force does not
/// move them. (A unit upward force, the design load's shape: the bushing passes it on whole.)
fn unit_eye_load(kr: &MatR, phi: &DMatrix<f64>) -> Result<Vec<f64>, ModelError> {
    let idx: Vec<usize> = IN_PLANE.into_iter().filter(|&i| i < phi.ncols()).collect();
    let block = DMatrix::from_fn(idx.len(), idx.len(), |a, b| kr[(idx[a], idx[b])]);
    let mut f = nalgebra::DVector::<f64>::zeros(idx.len());
    f[1] = 1.0; // z, IN_PLANE's second
    let pb = block
        .lu()
        .solve(&f)
        .ok_or_else(|| ModelError::Geometry("the half takes no vertical load".into()))?;
    let mut p = nalgebra::DVector::<f64>::zeros(phi.ncols());
    for (a, &i) in idx.iter().enumerate() {
        p[i] = pb[a];
    }
    Ok((phi * p).iter().copied().collect())
}

/// What a half is built from, as its definition resolved it (SI): for the bench's report and
/// for a solid model of the same spring.
#[derive(Debug, Clone, PartialEq)]
pub struct HalfGeometry {
    /// Seat centre to eye centre \[m\].
    pub length: f64,
    /// Rigid length from the seat centre \[m\].
    pub clamp: f64,
    /// Eye centre above the beam axis \[m\].
    pub eye_radius: f64,
    /// The eye bushing; `None`: rigid.
    pub bushing: Option<Bushing>,
    /// Young's modulus \[Pa\].
    pub youngs_modulus: f64,
    /// Shear modulus \[Pa\].
    pub shear_modulus: f64,
    /// The leaves, main leaf first.
    pub leaves: Vec<LeafShape>,
    /// How they share the load.
    pub stack: Stack,
}

/// The unreduced system after the eye transformation, for tests and the bench.
#[derive(Debug, Clone)]
pub struct FullSystem {
    /// Stiffness over every DOF \[SI\].
    pub k: DMatrix<f64>,
    /// Shortening form over every DOF \[1/m\].
    pub h: DMatrix<f64>,
    /// DOF index of each reduced coordinate (x_b, y, z, α, ψ, c); c absent without S-bump.
    pub masters: Vec<usize>,
}

/// Result of one half solve, forces only ([`HalfSpring::solve_force`]): small, as the rig
/// solve copies one per half per iteration.
#[derive(Debug, Clone, Copy, Default)]
pub struct HalfForce {
    /// Holding force on the pin (Fx, Fy, Fz \[N\], Mα, Mψ [N·m]) in the half frame.
    pub force: Pin,
    /// Force of the S-bump on the leaf \[N\], ≥ 0.
    pub contact_force: f64,
    /// Shortening Δ \[m\].
    pub shortening: f64,
    /// Newton iterations of the half solve.
    pub iterations: u32,
    /// The solve converged.
    pub converged: bool,
}

/// Result of one half solve with its tangent ([`HalfSpring::solve`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct HalfSolution {
    /// Holding force on the pin (Fx, Fy, Fz \[N\], Mα, Mψ [N·m]) in the half frame.
    pub force: Pin,
    /// d force / d (x_pin, y, z, α, ψ); zero if the solve did not converge.
    pub tangent: PinMat,
    /// Force of the S-bump on the leaf \[N\], ≥ 0.
    pub contact_force: f64,
    /// Shortening Δ \[m\].
    pub shortening: f64,
    /// Newton iterations of the half solve.
    pub iterations: u32,
    /// The solve converged.
    pub converged: bool,
}

const MAX_ITER: u32 = 30;
/// A Newton step in x_b and c below this [m] ends the half solve (see `solve_force`).
const CONVERGED_STEP: f64 = 1e-6;

/// K p and D p split into the part the pin sets (y, z, α, ψ: fixed through a half's solve)
/// and the part its unknowns x_b and c move, so an iteration costs a few scalars: the
/// shortening ½ pᵀ D p is the pin's share `q_e` plus terms in x_b and c.
///
/// K and D are planar (see `IN_PLANE`): the in-plane rows feel only the pin's z, the
/// out-of-plane rows only its y, α and ψ. The terms left out are exact zeros, so the sums
/// are a dense product's, bit for bit.
#[derive(Debug, Clone, Copy)]
struct PinShare {
    /// The pin's share of K p [N, N·m].
    kp_e: [f64; NR],
    /// The pin's share of D p [m].
    dp_e: [f64; NR],
    /// The pin's share of pᵀ D p [m²].
    q_e: f64,
}

impl PinShare {
    fn new(k: &MatR, d: &MatR, e: &Pin) -> Self {
        let (mut kp_e, mut dp_e) = ([0.0; NR], [0.0; NR]);
        for i in IN_PLANE {
            kp_e[i] += k[(i, 2)] * e[2];
            dp_e[i] += d[(i, 2)] * e[2];
        }
        for i in OUT_OF_PLANE {
            for j in OUT_OF_PLANE {
                kp_e[i] += k[(i, j)] * e[j];
                dp_e[i] += d[(i, j)] * e[j];
            }
        }
        let q_e: f64 = (1..NE).map(|j| e[j] * dp_e[j]).sum();
        Self { kp_e, dp_e, q_e }
    }

    /// (D p)_i at the unknowns w = (x_b, c, ·).
    fn dp_at(&self, d: &MatR, i: usize, w: &[f64; 3]) -> f64 {
        self.dp_e[i] + d[(i, 0)] * w[0] + d[(i, C)] * w[1]
    }

    /// (K p)_i at the unknowns w = (x_b, c, ·).
    fn kp_at(&self, k: &MatR, i: usize, w: &[f64; 3]) -> f64 {
        self.kp_e[i] + k[(i, 0)] * w[0] + k[(i, C)] * w[1]
    }

    /// The shortening ½ pᵀ D p at the unknowns, with (D p)_0 = `dp0` and (D p)_c = `dpc`.
    fn short_at(&self, w: &[f64; 3], dp0: f64, dpc: f64) -> f64 {
        0.5 * (self.q_e + w[0] * (self.dp_e[0] + dp0) + w[1] * (self.dp_e[C] + dpc))
    }
}

/// Where a half's Newton iteration ended.
#[derive(Debug, Clone, Copy)]
struct Iterated {
    /// The unknowns (x_b, c, λ).
    w: [f64; 3],
    iterations: u32,
    converged: bool,
    /// The last iteration's inverse Jacobian, for the predictor's sensitivity.
    last_inv: [[f64; 3]; 3],
    /// The last step's size in x_b and c [m].
    last_dw: f64,
}

/// The cantilever's stiffness and shortening matrices over the half's `nodes` [m] (node 0
/// clamped), the end's translations moved to the eye's offset point; and the end node's
/// first DOF.
fn beam_system(
    def: &HalfDef,
    nodes: &[f64],
) -> Result<(DMatrix<f64>, DMatrix<f64>, usize), ModelError> {
    let n = nodes.len() - 1; // free nodes 1..=n
    let nd = 6 * n;
    let mut kb = DMatrix::<f64>::zeros(nd, nd);
    let mut hb = DMatrix::<f64>::zeros(nd, nd);
    for e in 0..n {
        let (xa, xb) = (nodes[e], nodes[e + 1]);
        let len = xb - xa;
        let ke = beam::element_stiffness(len, &|xi| def.sections.section(xa + xi));
        for i in 0..12 {
            if !ke[(i, i)].is_finite() || ke[(i, i)] < 0.0 {
                return Err(ModelError::Geometry(format!(
                    "element {} ({:.1}..{:.1} mm) has a non-physical section",
                    e + 1,
                    xa * 1e3,
                    xb * 1e3
                )));
            }
        }
        beam::assemble_cantilever(&mut kb, &ke, e);
        beam::assemble_cantilever(&mut hb, &beam::element_shortening(len), e);
    }
    // T(r): replace the end translations by those of the offset point P = end + θ × (0,0,r).
    let end = 6 * (n - 1);
    let r = def.eye_radius;
    let mut t = DMatrix::<f64>::identity(nd, nd);
    t[(end, end + 4)] = -r; // u_end = P_x − r θy
    t[(end + 1, end + 3)] = r; // v_end = P_y + r θx
    let k = t.transpose() * &kb * &t;
    let h = t.transpose() * &hb * &t;
    Ok((k, h, end))
}

/// The eye's pin DOFs appended to the beam's stiffness `k` and shortening `h` after its end
/// DOF `end`: the bushing's translations, then its twist and yaw where it has rates for them.
/// Returns the grown matrices and the pin's five master DOFs.
fn attach_pin(
    k: DMatrix<f64>,
    h: DMatrix<f64>,
    def: &HalfDef,
    end: usize,
) -> (DMatrix<f64>, DMatrix<f64>, Vec<usize>) {
    // A rate of zero leaves the pin's DOF disconnected
    // (a zero row the reduction keeps as a master): the end is free in that direction.
    let mut pin = [end, end + 1, end + 2];
    let mut twist = end + 3;
    let mut m = k.nrows();
    let mut springs: Vec<(usize, usize, f64)> = Vec::new();
    if let Some(b) = def.bushing {
        for (i, kk) in [b.radial, b.axial, b.radial].into_iter().enumerate() {
            springs.push((end + i, m + i, kk));
        }
        pin = [m, m + 1, m + 2];
        m += 3;
        if let Some(kt) = b.twist {
            springs.push((end + 3, m, kt));
            twist = m;
            m += 1;
        }
    }
    springs.push((end + 5, m, def.bushing.and_then(|b| b.yaw).unwrap_or(0.0)));
    let yaw = m;
    m += 1;
    let mut k = k.resize(m, m, 0.0);
    let h = h.resize(m, m, 0.0);
    for (p, q, kk) in springs {
        k[(p, p)] += kk;
        k[(q, q)] += kk;
        k[(p, q)] -= kk;
        k[(q, p)] -= kk;
    }
    (k, h, vec![pin[0], pin[1], pin[2], twist, yaw])
}

/// The half's stiffness K and shortening D reduced to its `masters` (Guyan), refused where
/// they couple the planes the solve keeps apart.
fn reduced(
    k: &DMatrix<f64>,
    h: &DMatrix<f64>,
    masters: &[usize],
) -> Result<(MatR, MatR, DMatrix<f64>), ModelError> {
    let (kr, dr, phi) = reduce_with_basis(k, h, masters)?;
    let mut kk = MatR::zeros();
    let mut dd = MatR::zeros();
    for i in 0..masters.len() {
        for j in 0..masters.len() {
            kk[(i, j)] = kr[(i, j)];
            dd[(i, j)] = dr[(i, j)];
        }
    }
    // The solve leaves the entries between the planes out: they must be exact zeros.
    for i in IN_PLANE {
        for j in OUT_OF_PLANE {
            if [kk[(i, j)], kk[(j, i)], dd[(i, j)], dd[(j, i)]] != [0.0; 4] {
                return Err(ModelError::Geometry(format!(
                    "internal: the reduced half couples coordinates {i} and {j} across its planes"
                )));
            }
        }
    }
    Ok((kk, dd, phi))
}

fn place_nodes(def: &HalfDef) -> Result<(Vec<f64>, Option<usize>), ModelError> {
    let (x0, x1) = (def.clamp, def.length);
    let mut pts: Vec<f64> = def
        .sections
        .breakpoints()
        .into_iter()
        .filter(|&x| x > x0 + 1e-9 && x < x1 - 1e-9)
        .collect();
    if let Some(sb) = &def.s_bump {
        if !(sb.x > x0 && sb.x < x1) {
            return Err(ModelError::Geometry(format!(
                "S-bump at {:.1} mm lies outside the flexible part {:.1}..{:.1} mm",
                sb.x * 1e3,
                x0 * 1e3,
                x1 * 1e3
            )));
        }
        pts.push(sb.x);
    }
    pts.push(x0);
    pts.push(x1);
    pts.sort_by(f64::total_cmp);
    pts.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    let needed = pts.len() - 1;
    if needed > def.elements {
        return Err(ModelError::Geometry(format!(
            "{} elements requested but the leaf ends and S-bump need {needed}",
            def.elements
        )));
    }
    // Split the longest element until the count is reached: nodes stay where they must be.
    while pts.len() - 1 < def.elements {
        let (i, _) = pts
            .windows(2)
            .enumerate()
            .map(|(i, w)| (i, w[1] - w[0]))
            .fold((0, 0.0), |acc, (i, l)| if l > acc.1 { (i, l) } else { acc });
        let mid = 0.5 * (pts[i] + pts[i + 1]);
        pts.insert(i + 1, mid);
    }
    let contact = def
        .s_bump
        .as_ref()
        .and_then(|sb| pts.iter().position(|&x| (x - sb.x).abs() < 1e-9));
    Ok((pts, contact))
}

/// The half's beams before the pin: stiffness and shortening over their DOFs, the beam end's
/// first DOF, the S-bump's DOF, the nodes (or stations) and the S-bump's node among them.
struct Assembled {
    k: DMatrix<f64>,
    h: DMatrix<f64>,
    end: usize,
    contact_dof: Option<usize>,
    nodes: Vec<f64>,
    contact_node: Option<usize>,
    /// Each leaf's stress at the half's nodes (the step's outputs).
    samples: Vec<StressSample>,
    /// A tied stack's stress along each leaf (the bench's), over the DOFs; a summed stack's
    /// comes from the statics (`leaves`).
    profile: Option<Vec<StressSample>>,
}

/// Each leaf's stress in the summed stack at the start of each element: the stack's moment
/// M = −(the element's end force on θy), σ_i = M·E·(h_i/2)/E·I_y where leaf i is.
fn summed_samples(def: &HalfDef, nodes: &[f64]) -> Vec<StressSample> {
    let law = def.sections.as_ref();
    let e = law.youngs_modulus();
    let mut out = Vec::new();
    for a in 0..nodes.len() - 1 {
        let (xa, xb) = (nodes[a], nodes[a + 1]);
        let ke = beam::element_stiffness(xb - xa, &|xi| law.section(xa + xi));
        let inside = xa + 1e-9 * (xb - xa);
        let ei = law.section(inside).ei_y;
        // Node 0 is the clamp: its DOFs are not the system's.
        let moment: Vec<(usize, f64)> = (0..12)
            .filter(|&j| ke[(4, j)] != 0.0 && a + j / 6 >= 1)
            .map(|j| (6 * (a + j / 6 - 1) + j % 6, -ke[(4, j)]))
            .collect();
        for leaf in 0..law.leaf_count() {
            if law.leaf_extent(leaf) <= inside {
                continue;
            }
            let f = 0.5 * e * law.leaf(leaf, inside).thickness / ei;
            let form = moment.iter().map(|&(i, c)| (i, f * c)).collect();
            out.push(StressSample { leaf, x: xa, form });
        }
    }
    out
}

/// The half's leaves as its stack has them: one summed beam on the half's `nodes`, or each
/// leaf its own beam.
fn assemble(
    def: &HalfDef,
    nodes: Vec<f64>,
    contact_node: Option<usize>,
) -> Result<Assembled, ModelError> {
    match def.stack {
        Stack::Summed => {
            let (k, h, end) = beam_system(def, &nodes)?;
            Ok(Assembled {
                k,
                h,
                end,
                contact_dof: contact_node.map(|cn| 6 * (cn - 1) + 2),
                samples: summed_samples(def, &nodes),
                profile: None,
                nodes,
                contact_node,
            })
        }
        Stack::Tied { liner } => {
            let t = tied::assemble(&TiedDef {
                law: def.sections.as_ref(),
                clamp: def.clamp,
                length: def.length,
                eye_radius: def.eye_radius,
                liner,
                nodes: &nodes,
                s_bump: def.s_bump.as_ref().map(|s| (s.x, s.direction > 0.0)),
            })?;
            let at = |x: f64| t.stations.iter().position(|&p| (p - x).abs() < 1e-9);
            Ok(Assembled {
                k: t.k,
                h: t.h,
                end: t.end,
                contact_dof: t.contact,
                contact_node: def.s_bump.as_ref().and_then(|s| at(s.x)),
                nodes: t.stations,
                samples: t.samples,
                profile: Some(t.profile),
            })
        }
    }
}

impl HalfSpring {
    /// Builds and reduces the half: beam elements, the eye transformation and bushing, the Guyan reduction onto the pin (and the S-bump node).
    pub fn new(def: HalfDef) -> Result<Self, ModelError> {
        if def.elements == 0 || def.elements > MAX_ELEMENTS {
            return Err(ModelError::Geometry(format!(
                "elements = {}: must be 1..={MAX_ELEMENTS}",
                def.elements
            )));
        }
        let (nodes, contact_node) = place_nodes(&def)?;
        let mut geometry = HalfGeometry {
            length: def.length,
            clamp: def.clamp,
            eye_radius: def.eye_radius,
            bushing: def.bushing,
            youngs_modulus: def.sections.youngs_modulus(),
            shear_modulus: def.sections.shear_modulus(),
            leaves: leaves::shapes(def.sections.as_ref(), def.clamp, def.length),
            stack: def.stack,
        };
        let Assembled {
            k,
            h,
            end,
            contact_dof,
            nodes,
            contact_node,
            samples,
            profile,
        } = assemble(&def, nodes, contact_node)?;
        let (k, h, mut masters) = attach_pin(k, h, &def, end);
        if let Some(c) = contact_dof {
            masters.push(c);
        }
        let (kk, dd, phi) = reduced(&k, &h, &masters)?;
        let unit = unit_eye_load(&kk, &phi)?;
        if let Some(profile) = profile {
            // A tied stack's leaves carry their own moments, not the summed statics.
            for leaf in &mut geometry.leaves {
                leaf.stress_per_load.clear();
            }
            for sample in profile {
                if let Some(leaf) = geometry.leaves.get_mut(sample.leaf) {
                    leaf.stress_per_load.push((sample.x, sample.eval(&unit)));
                }
            }
        }
        let leaf_stress = LeafStress::new(&phi, &unit, samples)?;
        Ok(Self {
            k: kk,
            d: dd,
            nodes,
            contact_node,
            s_bump: def.s_bump,
            state: Vector3::zeros(),
            sbump_scale: 1.0,
            last_p: VecR::zeros(),
            predictor: None,
            full: FullSystem { k, h, masters },
            geometry,
            leaf_stress,
        })
    }

    /// How many leaves the per-leaf stresses cover.
    pub fn leaf_count(&self) -> usize {
        self.leaf_stress.ranges.len()
    }

    /// Each leaf's peak outer-fibre bending stress \[Pa\] over the half's nodes at the last
    /// converged solve with the eye load `preload` \[N\] of the design position on top, into
    /// `out` (one per leaf, main leaf first). Never allocates.
    pub fn leaf_stresses_now(&mut self, preload: f64, out: &mut [f64]) {
        self.leaf_stress.peaks(&self.last_p, preload, out);
    }

    /// Back to the state right after construction.
    pub fn reset(&mut self) {
        self.state = Vector3::zeros();
        self.predictor = None;
    }

    /// The S-bump's free gap \[m\], if there is one.
    pub fn sbump_gap(&self) -> Option<f64> {
        self.s_bump.as_ref().map(|s| s.gap)
    }

    /// The factor on the S-bump's contact law.
    pub fn sbump_scale(&self) -> f64 {
        self.sbump_scale
    }

    /// Sets the factor on the S-bump's contact law (live tuning); returns the old one.
    pub fn set_sbump_scale(&mut self, k: f64) -> f64 {
        std::mem::replace(&mut self.sbump_scale, k)
    }

    /// Sets the S-bump's free gap \[m\] (live tuning; the contact law is unchanged).
    pub fn set_sbump_gap(&mut self, gap: f64) -> Option<f64> {
        self.s_bump
            .as_mut()
            .map(|s| std::mem::replace(&mut s.gap, gap))
    }

    /// Contact potential derivative and curvature at node displacement `c`.
    #[inline]
    fn contact(&self, c: f64) -> (f64, f64, f64) {
        match &self.s_bump {
            Some(sb) => {
                let pen = sb.direction * c - sb.gap;
                if pen > 0.0 {
                    let (f, k) = sb.law.eval(pen);
                    let (f, k) = (f * self.sbump_scale, k * self.sbump_scale);
                    let f = f.max(0.0);
                    (sb.direction * f, k.max(0.0), f)
                } else {
                    (0.0, 0.0, 0.0)
                }
            }
            None => (0.0, 0.0, 0.0),
        }
    }

    /// Inverse of the Jacobian of the stationarity conditions in w = (x_b, c, λ), given
    /// D p's x_b and c entries at the point: a symmetric saddle system
    /// [[a, b, g], [b, cc, h], [g, h, 0]] (without S-bump the c row is the identity), inverted
    /// by its cofactors. `None` if it is singular or not finite.
    #[inline]
    fn jacobian_inv(&self, dp0: f64, dpc: f64, lam: f64, phi2: f64) -> Option<[[f64; 3]; 3]> {
        let (k, d) = (&self.k, &self.d);
        let a = k[(0, 0)] + lam * d[(0, 0)];
        let g = -(1.0 - dp0);
        let (b, cc, h) = if self.s_bump.is_some() {
            (
                k[(0, C)] + lam * d[(0, C)],
                k[(C, C)] + phi2 + lam * d[(C, C)],
                dpc,
            )
        } else {
            (0.0, 1.0, 0.0)
        };
        let (i00, i01, i02) = (-h * h, g * h, b * h - cc * g);
        let (i11, i12, i22) = (-g * g, b * g - a * h, a * cc - b * b);
        let det = a * i00 + b * i01 + g * i02;
        if !(det != 0.0 && det.is_finite()) {
            return None;
        }
        let r = 1.0 / det;
        let inv = [
            [i00 * r, i01 * r, i02 * r],
            [i01 * r, i11 * r, i12 * r],
            [i02 * r, i12 * r, i22 * r],
        ];
        inv.iter().flatten().all(|v| v.is_finite()).then_some(inv)
    }

    /// Static solve with its tangent, for pin displacement `e = (x_pin, y, z, α, ψ)` [m, rad].
    pub fn solve(&mut self, e: &Pin) -> HalfSolution {
        let f = self.solve_force(e);
        HalfSolution {
            force: f.force,
            tangent: if f.converged {
                self.tangent()
            } else {
                PinMat::zeros()
            },
            contact_force: f.contact_force,
            shortening: f.shortening,
            iterations: f.iterations,
            converged: f.converged,
        }
    }

    /// Static solve for pin displacement `e = (x_pin, y, z, α, ψ)` [m, rad] in the half frame,
    /// forces only; [`Self::tangent`] then gives the tangent at this solution. The rig solve
    /// asks for tangents only when it takes another Newton step.
    pub fn solve_force(&mut self, e: &Pin) -> HalfForce {
        let share = PinShare::new(&self.k, &self.d, e);
        let start = self.predicted_start(e);
        let it = self.iterate(e, &share, start);
        if !it.converged {
            // Keep the last good warm start; report, never hide.
            return HalfForce {
                iterations: it.iterations,
                converged: false,
                ..HalfForce::default()
            };
        }
        let w = it.w;
        self.state = Vector3::new(w[0], w[1], w[2]);
        let lam = w[2];
        let (_, _, fc) = self.contact(w[1]);
        // The out-of-plane rows do not feel x_b and c: their K p and D p are the pin's share.
        let mut dp = share.dp_e;
        for j in IN_PLANE {
            dp[j] = share.dp_at(&self.d, j, &w);
        }
        let mut force = Pin::zeros();
        force[0] = lam;
        force[2] = share.kp_at(&self.k, 2, &w) + lam * dp[2];
        for j in OUT_OF_PLANE {
            force[j] = share.kp_e[j] + lam * dp[j];
        }
        self.last_p = VecR::new(w[0], e[1], e[2], e[3], e[4], w[1]);
        let solved = HalfForce {
            force,
            contact_force: fc,
            shortening: share.short_at(&w, dp[0], dp[C]),
            iterations: it.iterations,
            converged: true,
        };
        // The predictor moves on from here. A prediction that was off by less than a tenth of
        // the convergence bound keeps its sensitivity, which changes only as slowly as the
        // axial force and the geometry do: a drift shows as a larger correction, a contact
        // changing segment as a second iteration, and either refreshes it.
        if let Some((e0, _)) = &mut self.predictor
            && it.iterations == 1
            && it.last_dw < 0.1 * CONVERGED_STEP
        {
            *e0 = *e;
            return solved;
        }
        self.predictor = Some((*e, self.sensitivity(lam, &dp, &it.last_inv)));
        solved
    }

    /// The unknowns (x_b, c, λ) a solve at pin displacement `e` starts from: the last
    /// solution moved along the predictor's sensitivity, where it has one and the move is
    /// finite.
    fn predicted_start(&self, e: &Pin) -> [f64; 3] {
        let mut w = [self.state[0], self.state[1], self.state[2]];
        if let Some((e0, sens)) = &self.predictor {
            let mut moved = w;
            for (i, m) in moved.iter_mut().enumerate() {
                for j in 0..NE {
                    *m += sens[(i, j)] * (e[j] - e0[j]);
                }
            }
            if moved.iter().all(|v| v.is_finite()) {
                w = moved;
            }
        }
        w
    }

    /// Newton's iteration on the unknowns w = (x_b, c, λ) from `w`: the axial balance, the
    /// contact's and the shortening's conditions at pin displacement `e`, at most
    /// [`MAX_ITER`] steps.
    fn iterate(&self, e: &Pin, share: &PinShare, mut w: [f64; 3]) -> Iterated {
        let has_c = self.s_bump.is_some();
        let (k, d) = (&self.k, &self.d);
        let mut converged = false;
        let mut iterations = 0;
        let mut last_inv = [[0.0; 3]; 3];
        let mut last_dw = 0.0f64;
        for it in 1..=MAX_ITER {
            iterations = it;
            let (dp0, dpc) = (share.dp_at(d, 0, &w), share.dp_at(d, C, &w));
            let lam = w[2];
            let (phi1, phi2, _) = self.contact(w[1]);
            let r = [
                share.kp_at(k, 0, &w) - lam * (1.0 - dp0),
                if has_c {
                    share.kp_at(k, C, &w) + phi1 + lam * dpc
                } else {
                    w[1]
                },
                -(w[0] - share.short_at(&w, dp0, dpc) - e[0]),
            ];
            let Some(inv) = self.jacobian_inv(dp0, dpc, lam, phi2) else {
                break;
            };
            let mut dw = [0.0; 3];
            for (i, v) in dw.iter_mut().enumerate() {
                *v = -(inv[i][0] * r[0] + inv[i][1] * r[1] + inv[i][2] * r[2]);
            }
            last_inv = inv;
            last_dw = dw[0].abs().max(dw[1].abs());
            for (wi, di) in w.iter_mut().zip(&dw) {
                *wi += di;
            }
            if !w.iter().all(|v| v.is_finite()) {
                break;
            }
            // The conditions are quadratic in w (the shortening) and piecewise linear in c (the
            // contact table): after a Newton step of |dw| < 1 µm that stayed on one contact
            // segment, what is left is of order D·|dw|² < 1e-11 m — far below anything a rig
            // resolves — so one step from a warm start is enough.
            let same_segment = self.contact(w[1]).1 == phi2;
            if same_segment && last_dw < CONVERGED_STEP {
                converged = true;
                break;
            }
        }
        Iterated {
            w,
            iterations,
            converged,
            last_inv,
            last_dw,
        }
    }

    /// The predictor's sensitivity dw/de = −A⁻¹ ∂R/∂e at axial force `lam` and D p `dp`, with
    /// the last iteration's A⁻¹ `last_inv` (a step of under a micrometre away): the
    /// predictor's, not the tangent's, so it need not be exact. ∂R/∂e's first column is
    /// (0, 0, 1).
    fn sensitivity(
        &self,
        lam: f64,
        dp: &[f64; NR],
        last_inv: &[[f64; 3]; 3],
    ) -> SMatrix<f64, 3, NE> {
        let has_c = self.s_bump.is_some();
        let (k, d) = (&self.k, &self.d);
        let mut sens = SMatrix::<f64, 3, NE>::zeros();
        for i in 0..3 {
            sens[(i, 0)] = -last_inv[i][2];
        }
        for j in 1..NE {
            let r0 = k[(0, j)] + lam * d[(0, j)];
            let r1 = if has_c {
                k[(C, j)] + lam * d[(C, j)]
            } else {
                0.0
            };
            for i in 0..3 {
                sens[(i, j)] =
                    -(last_inv[i][0] * r0 + last_inv[i][1] * r1 + last_inv[i][2] * dp[j]);
            }
        }
        sens
    }

    /// Tangent d force / d (x_pin, y, z, α, ψ) at the last converged solve.
    pub fn tangent(&self) -> PinMat {
        let has_c = self.s_bump.is_some();
        let (k, d) = (&self.k, &self.d);
        let p = self.last_p;
        let dp = d * p;
        let lam = self.state[2];
        let (_, phi2, _) = self.contact(self.state[1]);
        // A at the converged point, not at the last iterate: with the contact closed the
        // difference costs the outer Newton an iteration.
        let a_inv = self
            .jacobian_inv(dp[0], dp[C], lam, phi2)
            .map_or_else(Matrix3::zeros, |i| Matrix3::from_fn(|r, c| i[r][c]));
        // Implicit tangent: dF/de = ∂F/∂e − ∂F/∂w · A⁻¹ · ∂R/∂e.
        let mut re = SMatrix::<f64, 3, NE>::zeros();
        let mut fw = SMatrix::<f64, NE, 3>::zeros();
        let mut fe = PinMat::zeros();
        re[(2, 0)] = 1.0;
        fw[(0, 2)] = 1.0;
        for j in 1..NE {
            re[(0, j)] = k[(0, j)] + lam * d[(0, j)];
            if has_c {
                re[(1, j)] = k[(C, j)] + lam * d[(C, j)];
                fw[(j, 1)] = k[(j, C)] + lam * d[(j, C)];
            }
            re[(2, j)] = dp[j];
            fw[(j, 0)] = k[(j, 0)] + lam * d[(j, 0)];
            fw[(j, 2)] = dp[j];
            for m in 1..NE {
                fe[(j, m)] = k[(j, m)] + lam * d[(j, m)];
            }
        }
        fe - fw * (a_inv * re)
    }
}

/// Guyan reduction of (K, H) onto `masters`: K_red = K_mm − K_ms K_ss⁻¹ K_sm, and the slave
/// recovery u_s = −K_ss⁻¹ K_sm u_m carried into the shortening form.
pub fn reduce(
    k: &DMatrix<f64>,
    h: &DMatrix<f64>,
    masters: &[usize],
) -> Result<(DMatrix<f64>, DMatrix<f64>), ModelError> {
    reduce_with_basis(k, h, masters).map(|(kr, dr, _)| (kr, dr))
}

/// The reduced stiffness, the reduced shortening form and the reduction's basis Φ.
type Reduction = (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>);

/// [`reduce`], and the reduction's basis Φ (every DOF for a unit value of each master).
fn reduce_with_basis(
    k: &DMatrix<f64>,
    h: &DMatrix<f64>,
    masters: &[usize],
) -> Result<Reduction, ModelError> {
    let n = k.nrows();
    let slaves: Vec<usize> = (0..n).filter(|i| !masters.contains(i)).collect();
    let (nm, ns) = (masters.len(), slaves.len());
    let sub = |m: &DMatrix<f64>, r: &[usize], c: &[usize]| {
        DMatrix::from_fn(r.len(), c.len(), |i, j| m[(r[i], c[j])])
    };
    let kss = sub(k, &slaves, &slaves);
    let ksm = sub(k, &slaves, masters);
    let chol = kss.cholesky().ok_or_else(|| {
        ModelError::Geometry("slave stiffness is not positive definite".to_string())
    })?;
    let g = -chol.solve(&ksm); // ns × nm
    // Full displacement for unit masters: rows in original DOF order.
    let mut phi = DMatrix::<f64>::zeros(n, nm);
    for (j, &m) in masters.iter().enumerate() {
        phi[(m, j)] = 1.0;
    }
    for (i, &s) in slaves.iter().enumerate() {
        for j in 0..nm {
            phi[(s, j)] = g[(i, j)];
        }
    }
    let _ = ns;
    let kr = phi.transpose() * k * &phi;
    let dr = phi.transpose() * h * &phi;
    // Symmetrise away round-off so the tangent stays exactly symmetric.
    let kr = (&kr + kr.transpose()) * 0.5;
    let dr = (&dr + dr.transpose()) * 0.5;
    Ok((kr, dr, phi))
}
