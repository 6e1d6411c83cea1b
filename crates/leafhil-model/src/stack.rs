//! How the leaves of a half share its load: the summed stack of seed 001, or every leaf its
//! own beam on its own axis, tied to its neighbours where they touch (issue 32, from what the
//! solid referee `tools/solid-referee` showed).
//!
//! Owns the tied stack's assembly at construction: the stations along the half, which leaf
//! touches which where, each leaf's node as a combination of the system's independent degrees
//! of freedom, the element matrices scattered through those combinations, the eye's offset,
//! and each leaf's bending stress as a linear form of those DOFs. The half condenses the result onto the same reduced coordinates as the summed
//! stack, so the step never knows which stack it runs and costs the same.
//!
//! What "tied" means, the referee's interface: neighbouring leaves are pressed together and
//! free to slide along the leaf (no shear between them), held side to side along their centre
//! line. Where leaf k touches the leaf above it, its deflection w, its twist θx and its slope
//! θy are the upper leaf's, and its lateral displacement is the upper leaf's as one rigid
//! section: v_k = v_(k−1) + c·θx, c the distance of their axes (the two half-thicknesses at
//! the clamp: tapered leaves are flat, the liner rigid across the gap between them). So a
//! stack twisted about its length bends its leaves sideways about one another (the box a tied
//! stack is), and a side force on the main leaf twists the stack below it.
//!
//! Leaves of one thickness touch wherever both are; tapered leaves touch only through a liner
//! at each lower leaf's tip. The liner reaches the main leaf's end, where the referee's cannot
//! (its end face is the eye's rigid body): left free there, a beam's last few millimetres of
//! thin main leaf would twist as a strip, where the solid's short, wide end hardly twists.
//! Every leaf slides along x at its end too, a wrapper included: tied there, a wrapper and the
//! main leaf would bend as one section (the vertical rate 75 % above the referee's, which no
//! wrapped spring shows: its wrap has clearance), so the eye's force goes through the main
//! leaf alone.
//!
//! Runs at construction only; it may allocate, it never sees a clock or a bus.

use nalgebra::{DMatrix, SMatrix};

use super::ModelError;
use super::beam::{self, Leaf, Section};
use super::leaves::{SectionLaw, StressSample};

/// How the leaves of a half share its load.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stack {
    /// One beam whose bending, torsion and (eye leaves') axial stiffnesses are the leaves'
    /// sums, on the main leaf's axis (seed 001; the only stack before issue 32).
    Summed,
    /// Every leaf its own beam on its own axis, tied to its neighbours where they touch.
    Tied {
        /// Length of the liner at a tapered lower leaf's tip, along the leaf \[m\].
        liner: f64,
    },
}

/// The tip liner between tapered leaves by default \[m\]: the solid referee's.
pub const DEFAULT_LINER: f64 = 0.040;

impl Default for Stack {
    fn default() -> Self {
        Stack::Tied {
            liner: DEFAULT_LINER,
        }
    }
}

/// Stations per half at least where leaves lie face on face (the half's nodes and each leaf's
/// end besides): the side ties hold at stations, so their spacing sets how closely a tied
/// stack's twist is followed; 24 settles the rates within 0.3 % of 96 (a test holds it).
pub const STATIONS: usize = 24;

/// Stations along a tip liner besides the tip (the referee's 10 mm mesh has four on 40 mm).
const LINER_STATIONS: usize = 8;

/// One degree of freedom of a leaf's node: a combination of the system's independent ones.
type Combo = Vec<(usize, f64)>;

/// Leaf node DOFs in the beam's order `[u, v, w, θx, θy, θz]`.
const U: usize = 0;
const V: usize = 1;
const W: usize = 2;
const TX: usize = 3;
const TY: usize = 4;

/// The assembled tied stack of one half, before the eye's pin is attached.
pub(crate) struct TiedSystem {
    /// Stiffness over the independent DOFs, the main leaf's end translations moved to the
    /// eye's offset point \[SI\].
    pub k: DMatrix<f64>,
    /// Shortening form of the main leaf (the eye's chord) [1/m].
    pub h: DMatrix<f64>,
    /// The main leaf's end node's first DOF.
    pub end: usize,
    /// The S-bump's vertical DOF, if there is one.
    pub contact: Option<usize>,
    /// Stations from the seat centre \[m\], the clamp edge first.
    pub stations: Vec<f64>,
    /// Each leaf's stress along its length over the DOFs, main leaf first (for the bench).
    pub profile: Vec<StressSample>,
    /// Each leaf's stress at each of the half's nodes it reaches past, over the DOFs (for
    /// the step).
    pub samples: Vec<StressSample>,
}

/// What the tied assembly needs of a half.
pub(crate) struct TiedDef<'a> {
    /// The leaves' sections, leaf by leaf.
    pub law: &'a dyn SectionLaw,
    /// The clamp edge from the seat centre \[m\].
    pub clamp: f64,
    /// Seat centre to eye \[m\].
    pub length: f64,
    /// The eye's centre above the main leaf's axis \[m\].
    pub eye_radius: f64,
    /// A tapered lower leaf's tip liner, along the leaf \[m\].
    pub liner: f64,
    /// The half's own nodes (the clamp edge, leaf ends, the S-bump) \[m\].
    pub nodes: &'a [f64],
    /// The S-bump's position \[m\] and whether its stop is above the leaves.
    pub s_bump: Option<(f64, bool)>,
}

/// One leaf's section on its own.
fn single(leaf: Leaf, e: f64, g: f64) -> Section {
    beam::stack_section(std::iter::once(leaf), e, g)
}

/// Each leaf's reach within the half \[m\].
fn extents(d: &TiedDef) -> Vec<f64> {
    (0..d.law.leaf_count())
        .map(|i| d.law.leaf_extent(i).min(d.length))
        .collect()
}

/// A half whose leaves thin along it (a profile, a parabolic spring): its leaves are flat and
/// apart, touching at the clamp and through a liner at each lower leaf's tip.
fn tapered(d: &TiedDef, ext: &[f64]) -> bool {
    ext.iter().enumerate().any(|(i, &end)| {
        let h0 = d.law.leaf(i, d.clamp).thickness;
        (1..=16).any(|j| {
            let x = d.clamp + (end - d.clamp) * (j as f64 / 16.0) * (1.0 - 1e-9);
            (d.law.leaf(i, x).thickness - h0).abs() > 1e-9
        })
    })
}

/// The stations: the half's nodes, each leaf's end, a tapered leaf's liner; where leaves lie
/// face on face, every interval then split evenly until none is longer than the half's
/// flexible part over [`STATIONS`] (their side ties hold at stations). Tapered leaves are
/// free between the clamp and their liners, and an element with the exact flexibility of its
/// section needs no node between its ends: splitting them would only cost.
fn stations(d: &TiedDef, ext: &[f64], liners: bool, count: usize) -> Vec<f64> {
    let mut pts: Vec<f64> = d.nodes.to_vec();
    for (k, &end) in ext.iter().enumerate() {
        pts.push(end);
        if liners && k > 0 {
            pts.extend(
                (1..=LINER_STATIONS).map(|j| end - d.liner * j as f64 / LINER_STATIONS as f64),
            );
        }
    }
    pts.retain(|&x| x >= d.clamp - 1e-12 && x <= d.length + 1e-12);
    pts.sort_by(f64::total_cmp);
    pts.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    if liners {
        return pts;
    }
    let most = (d.length - d.clamp) / count as f64;
    let mut out = vec![pts[0]];
    for w in pts.windows(2) {
        let mut n = 1usize;
        while (w[1] - w[0]) / n as f64 > most * (1.0 + 1e-9) {
            n += 1;
        }
        for j in 1..=n {
            out.push(w[0] + (w[1] - w[0]) * j as f64 / n as f64);
        }
    }
    out
}

/// Numbers the independent DOFs: leaf by leaf, the main leaf's first (so its nodes are the
/// summed stack's), each tied leaf's node following the node of the leaf above it.
struct Numbering {
    /// `nodes[leaf][station]`, station 0 the clamp edge (held: empty combinations).
    nodes: Vec<Vec<[Combo; 6]>>,
    count: usize,
}

impl Numbering {
    fn free(&mut self) -> Combo {
        self.count += 1;
        vec![(self.count - 1, 1.0)]
    }

    /// `a + c·b`.
    fn shifted(a: &Combo, b: &Combo, c: f64) -> Combo {
        let mut out = a.clone();
        out.extend(b.iter().map(|&(i, x)| (i, c * x)));
        out
    }
}

/// Whether leaf `k` touches the leaf above it at station `s`.
fn touches(
    xs: &[f64],
    last: &[usize],
    ext: &[f64],
    liner: Option<f64>,
    k: usize,
    s: usize,
) -> bool {
    if k == 0 || s == 0 || s > last[k] || s > last[k - 1] {
        return false;
    }
    match liner {
        None => true,
        Some(l) => xs[s] >= ext[k] - l - 1e-9,
    }
}

fn number(d: &TiedDef, xs: &[f64], ext: &[f64], liner: Option<f64>) -> Numbering {
    let last: Vec<usize> = ext
        .iter()
        .map(|&e| xs.iter().rposition(|&x| x <= e + 1e-9).unwrap_or(0))
        .collect();
    let mut n = Numbering {
        nodes: Vec::new(),
        count: 0,
    };
    for k in 0..ext.len() {
        let mut leaf: Vec<[Combo; 6]> = vec![Default::default()];
        for s in 1..=last[k] {
            let node: [Combo; 6] = if touches(xs, &last, ext, liner, k, s) {
                let above = n.nodes[k - 1][s].clone();
                // Their axes' distance, the liner rigid across the gap between tapered leaves:
                // a rigid turn of the two leaves together must not strain the tie.
                let c =
                    0.5 * (d.law.leaf(k - 1, d.clamp).thickness + d.law.leaf(k, d.clamp).thickness);
                let u = n.free();
                let v = Numbering::shifted(&above[V], &above[TX], c);
                let tz = n.free();
                [
                    u,
                    v,
                    above[W].clone(),
                    above[TX].clone(),
                    above[TY].clone(),
                    tz,
                ]
            } else {
                std::array::from_fn(|_| n.free())
            };
            leaf.push(node);
        }
        n.nodes.push(leaf);
    }
    n
}

/// Adds `Tᵀ ke T` for an element whose 12 DOFs are the combinations `dofs`.
fn scatter(dst: &mut DMatrix<f64>, ke: &SMatrix<f64, 12, 12>, dofs: [&Combo; 12]) {
    for i in 0..12 {
        for j in 0..12 {
            let kij = ke[(i, j)];
            if kij == 0.0 {
                continue;
            }
            for &(a, ca) in dofs[i] {
                for &(b, cb) in dofs[j] {
                    dst[(a, b)] += ca * kij * cb;
                }
            }
        }
    }
}

/// The 12 DOFs of leaf `k`'s element from station `s` to `s + 1`.
fn element_dofs(n: &Numbering, k: usize, s: usize) -> [&Combo; 12] {
    let (a, b) = (&n.nodes[k][s], &n.nodes[k][s + 1]);
    std::array::from_fn(|i| if i < 6 { &a[i] } else { &b[i - 6] })
}

fn element(d: &TiedDef, k: usize, xa: f64, xb: f64) -> SMatrix<f64, 12, 12> {
    let (e, g) = (d.law.youngs_modulus(), d.law.shear_modulus());
    beam::element_stiffness(xb - xa, &|xi| single(d.law.leaf(k, xa + xi), e, g))
}

/// Replaces the end node's translations by those of the eye's point, `r` above the axis:
/// u = P_x − r θy, v = P_y + r θx (the summed stack's T(r), as row and column operations).
fn eye_offset(m: &mut DMatrix<f64>, end: usize, r: f64) {
    let n = m.nrows();
    for (p, q, a) in [(end, end + TY, -r), (end + V, end + TX, r)] {
        for i in 0..n {
            m[(i, q)] += a * m[(i, p)];
        }
        for j in 0..n {
            m[(q, j)] += a * m[(p, j)];
        }
    }
}

/// Assembles the tied stack of one half.
pub(crate) fn assemble(d: &TiedDef) -> Result<TiedSystem, ModelError> {
    let ext = extents(d);
    if ext.is_empty() || ext[0] < d.length - 1e-9 {
        return Err(ModelError::Geometry(
            "a tied stack needs a main leaf that reaches the eye".into(),
        ));
    }
    assemble_with(d, &ext, STATIONS)
}

fn assemble_with(d: &TiedDef, ext: &[f64], count: usize) -> Result<TiedSystem, ModelError> {
    let liner = tapered(d, ext).then_some(d.liner);
    let xs = stations(d, ext, liner.is_some(), count);
    let n = number(d, &xs, ext, liner);
    let mut k = DMatrix::<f64>::zeros(n.count, n.count);
    let mut h = DMatrix::<f64>::zeros(n.count, n.count);
    for (leaf, nodes) in n.nodes.iter().enumerate() {
        for s in 0..nodes.len() - 1 {
            let ke = element(d, leaf, xs[s], xs[s + 1]);
            if (0..12).any(|i| !ke[(i, i)].is_finite() || ke[(i, i)] < 0.0) {
                return Err(ModelError::Geometry(format!(
                    "leaf {} between {:.1} and {:.1} mm has a non-physical section",
                    leaf + 1,
                    xs[s] * 1e3,
                    xs[s + 1] * 1e3
                )));
            }
            scatter(&mut k, &ke, element_dofs(&n, leaf, s));
            if leaf == 0 {
                let hs = beam::element_shortening(xs[s + 1] - xs[s]);
                scatter(&mut h, &hs, element_dofs(&n, leaf, s));
            }
        }
    }
    let end = single_dof(&n.nodes[0][xs.len() - 1][U])?;
    eye_offset(&mut k, end, d.eye_radius);
    eye_offset(&mut h, end, d.eye_radius);
    let contact = d
        .s_bump
        .map(|(x, above)| contact_dof(&n, &xs, ext, x, above))
        .transpose()?;
    Ok(TiedSystem {
        profile: profile(d, &n, &xs),
        samples: samples(d, &n, &xs),
        k,
        h,
        end,
        contact,
        stations: xs,
    })
}

/// Leaf `leaf`'s outer-fibre stress in its element from station `s`, a fraction `t` along it,
/// over the independent DOFs: σ = 6 M / (b h²), the section taken at `x`, M linear between
/// the element's end moments (−its end force on θy at the start, + at the end). The eye's
/// offset does not enter: a moment about y sees only w and θy.
fn form_at(
    d: &TiedDef,
    n: &Numbering,
    xs: &[f64],
    leaf: usize,
    s: usize,
    t: f64,
    x: f64,
) -> StressSample {
    let ke = element(d, leaf, xs[s], xs[s + 1]);
    let l = d.law.leaf(leaf, x);
    let scale = 6.0 / (l.width * l.thickness * l.thickness);
    let dofs = element_dofs(n, leaf, s);
    let form = (0..12)
        .map(|j| (j, (1.0 - t) * -ke[(TY, j)] + t * ke[(6 + TY, j)]))
        .filter(|&(_, m)| m != 0.0)
        .flat_map(|(j, m)| dofs[j].iter().map(move |&(i, c)| (i, scale * m * c)))
        .collect();
    StressSample { leaf, x, form }
}

/// Each leaf's stress at the start of its element at each of the half's nodes: the step's
/// per-leaf outputs.
fn samples(d: &TiedDef, n: &Numbering, xs: &[f64]) -> Vec<StressSample> {
    let mut out = Vec::new();
    for (leaf, nodes) in n.nodes.iter().enumerate() {
        for &x in d.nodes {
            let Some(s) = xs.iter().position(|&p| (p - x).abs() < 1e-9) else {
                continue;
            };
            if s + 1 < nodes.len() {
                let inside = xs[s] + 1e-9 * (xs[s + 1] - xs[s]);
                let mut sample = form_at(d, n, xs, leaf, s, 0.0, inside);
                sample.x = x;
                out.push(sample);
            }
        }
    }
    out
}

/// Samples per element of a leaf's stress profile (the moment is linear along it, the
/// section is not).
const PROFILE_SAMPLES: usize = 8;

/// Each leaf's stress along its whole length, `PROFILE_SAMPLES + 1` places an element just
/// inside its ends: the bench's design-load stress, once the half has the unit eye load's
/// displacements.
fn profile(d: &TiedDef, n: &Numbering, xs: &[f64]) -> Vec<StressSample> {
    let mut out = Vec::new();
    for (leaf, nodes) in n.nodes.iter().enumerate() {
        for s in 0..nodes.len() - 1 {
            for j in 0..=PROFILE_SAMPLES {
                let t = (j as f64 / PROFILE_SAMPLES as f64).clamp(1e-6, 1.0 - 1e-6);
                let x = xs[s] + (xs[s + 1] - xs[s]) * t;
                out.push(form_at(d, n, xs, leaf, s, t, x));
            }
        }
    }
    out
}

fn single_dof(c: &Combo) -> Result<usize, ModelError> {
    match c.as_slice() {
        [(i, x)] if *x == 1.0 => Ok(*i),
        _ => Err(ModelError::Geometry(
            "internal: a master of the tied stack is not one of its own DOFs".into(),
        )),
    }
}

/// The S-bump's DOF: the main leaf's deflection under a stop above the stack, the lowest
/// leaf's there under a stop below it.
fn contact_dof(
    n: &Numbering,
    xs: &[f64],
    ext: &[f64],
    x: f64,
    above: bool,
) -> Result<usize, ModelError> {
    let s = xs
        .iter()
        .position(|&p| (p - x).abs() < 1e-9)
        .ok_or_else(|| ModelError::Geometry("internal: the S-bump is not a station".into()))?;
    let leaf = if above {
        0
    } else {
        (0..ext.len())
            .rev()
            .find(|&k| ext[k] >= x - 1e-9)
            .unwrap_or(0)
    };
    single_dof(&n.nodes[leaf][s][W])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::half::reduce;
    use crate::param::{LeafStack, Parabolic, StackLeaf};

    const E: f64 = 206e9;
    const G: f64 = 79.3e9;

    fn stack(leaves: &[(f64, f64)]) -> LeafStack {
        LeafStack {
            leaves: leaves
                .iter()
                .map(|&(thickness, extent)| StackLeaf {
                    leaf: Leaf {
                        width: 0.09,
                        thickness,
                    },
                    extent,
                    axial: false,
                })
                .collect(),
            e: E,
            g: G,
        }
    }

    fn def<'a>(law: &'a dyn SectionLaw, nodes: &'a [f64]) -> TiedDef<'a> {
        TiedDef {
            law,
            clamp: 0.09,
            length: 0.76,
            eye_radius: 0.0,
            liner: DEFAULT_LINER,
            nodes,
            s_bump: None,
        }
    }

    /// The end node's 6×6 stiffness, every other DOF condensed.
    fn end_stiffness(t: &TiedSystem) -> DMatrix<f64> {
        let masters: Vec<usize> = (t.end..t.end + 6).collect();
        reduce(&t.k, &t.h, &masters).unwrap().0
    }

    /// Each leaf's profile under a unit upward force on the eye, the stack clamped and free
    /// otherwise (as the half has it, without the pin): `(x, σ/F)` leaf by leaf.
    fn stress_per_load(t: &TiedSystem) -> Vec<Vec<(f64, f64)>> {
        let mut f = nalgebra::DVector::<f64>::zeros(t.k.nrows());
        f[t.end + W] = 1.0;
        let q = t.k.clone().cholesky().unwrap().solve(&f);
        let q: Vec<f64> = q.iter().copied().collect();
        let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
        for s in &t.profile {
            out.resize_with(out.len().max(s.leaf + 1), Vec::new);
            out[s.leaf].push((s.x, s.eval(&q)));
        }
        out
    }

    fn build(law: &dyn SectionLaw, count: usize) -> TiedSystem {
        let nodes = [0.09, 0.76];
        let d = def(law, &nodes);
        assemble_with(&d, &extents(&d), count).unwrap()
    }

    #[test]
    fn one_leaf_is_the_cantilever_and_its_stress_the_statics() {
        let law = stack(&[(0.015, 0.76)]);
        let t = build(&law, STATIONS);
        let k = end_stiffness(&t);
        let (l, i): (f64, f64) = (0.76 - 0.09, 0.09 * 0.015f64.powi(3) / 12.0);
        // Tip force with the tip's slope free: 3EI/L³.
        let kzz = k[(W, W)] - k[(W, TY)] * k[(TY, W)] / k[(TY, TY)];
        assert!(
            (kzz / (3.0 * E * i / l.powi(3)) - 1.0).abs() < 1e-9,
            "{kzz}"
        );
        // σ/F = (L − x)·6/(b h²) at every sample: the moment's sign at both element ends.
        for &(x, s) in &stress_per_load(&t)[0] {
            let want = (0.76 - x) * 6.0 / (0.09 * 0.015 * 0.015);
            assert!(
                (s.abs() - want).abs() < 1e-6 * want.max(1.0),
                "{x}: {s} vs {want}"
            );
        }
    }

    #[test]
    fn leaves_face_on_face_bend_as_the_sum_and_twist_as_a_box() {
        let law = stack(&[(0.015, 0.76), (0.015, 0.76)]);
        let t = build(&law, STATIONS);
        let k = end_stiffness(&t);
        let one = end_stiffness(&build(&stack(&[(0.015, 0.76)]), STATIONS));
        let kz = |k: &DMatrix<f64>| k[(W, W)] - k[(W, TY)] * k[(TY, W)] / k[(TY, TY)];
        // Free to slide: two leaves are twice one leaf, not a section twice as deep.
        assert!((kz(&k) / kz(&one) - 2.0).abs() < 1e-9);
        // Twisted, the lower leaf swings sideways about the main leaf's axis and bends near the
        // clamp that holds it: stiffer than the two leaves' GJ (the referee: 7 % on the rig
        // spring), far from a solid section's eightfold.
        let twist = k[(TX, TX)] / one[(TX, TX)];
        assert!(twist > 2.05 && twist < 2.5, "{twist}");
    }

    #[test]
    fn a_stepped_stack_settles_with_the_stations() {
        let law = stack(&[(0.015, 0.76), (0.015, 0.62), (0.012, 0.45)]);
        let (kc, kf) = (
            end_stiffness(&build(&law, STATIONS)),
            end_stiffness(&build(&law, 4 * STATIONS)),
        );
        for dof in [V, W, TX] {
            let r = kc[(dof, dof)] / kf[(dof, dof)] - 1.0;
            assert!(r.abs() < 3e-3, "dof {dof}: {r}");
        }
    }

    #[test]
    fn parabolic_leaves_share_their_tips_load_whatever_the_stations() {
        let law = Parabolic {
            length: 0.76,
            clamp: 0.09,
            eye_load: 25_000.0,
            width: 0.09,
            count: 3,
            eye_leaves: 1,
            sigma: 1.0e9,
            ratio: 2.5,
            e: E,
            g: G,
        };
        // Apart between the clamp and their liners, tapered leaves need no stations there.
        let coarse = build(&law, STATIONS);
        let fine = build(&law, 4 * STATIONS);
        assert_eq!(coarse.stations, fine.stations);
        // Three equal leaves tied at their tips: each takes a third of the clamp's moment.
        let at_clamp: Vec<f64> = stress_per_load(&coarse)
            .iter()
            .map(|s| s[0].1.abs())
            .collect();
        let h = law.h_max();
        let third = (0.76 - 0.09) * 6.0 / (0.09 * h * h) / 3.0;
        for s in at_clamp {
            assert!((s / third - 1.0).abs() < 0.02, "{s} vs {third}");
        }
    }
}
