//! Each leaf of a half on its own: its shape along the half (for the bench's report and for a
//! solid model built from it) and its outer-fibre bending stress under the stack's moment.
//!
//! Owns the per-leaf sampling of a [`SectionLaw`] at construction. In the summed stack the
//! leaves bend with one curvature (they slide freely, no shear between them), so leaf i's outer
//! fibre sees σ_i = M · E·h_i/2 / E·I_y(x), M = F·(L − x); a thin leaf of a stack is less
//! stressed than a thick one at the same place. A tied stack (`stack`) replaces that by each
//! leaf's own moment. Runs at construction only; it may allocate, it never sees a clock or a
//! bus.

use super::beam::{Leaf, Section};

/// The cross-section law along the flexible part of one half.
pub trait SectionLaw {
    /// Section at distance `x` \[m\] from the seat centre.
    fn section(&self, x: f64) -> Section;
    /// Positions \[m\] where the section changes abruptly (leaf ends): nodes go there.
    fn breakpoints(&self) -> Vec<f64>;
    /// How many leaves the stack has (a profile's equal leaves count one by one).
    fn leaf_count(&self) -> usize;
    /// Reach of leaf `i` (0 the main leaf) from the seat centre \[m\].
    fn leaf_extent(&self, i: usize) -> f64;
    /// Leaf `i`'s width and thickness at `x` \[m\] (inside its extent).
    fn leaf(&self, i: usize, x: f64) -> Leaf;
    /// Whether leaf `i` carries the eye's axial force.
    fn carries_eye_force(&self, i: usize) -> bool;
    /// Young's modulus of the leaves \[Pa\].
    fn youngs_modulus(&self) -> f64;
    /// Shear modulus of the leaves \[Pa\].
    fn shear_modulus(&self) -> f64;
}

/// One leaf's outer-fibre bending stress at one place as a linear form of a half's DOFs, built
/// at construction for the step's per-leaf stress outputs: σ = Σ c·q over `(dof, c)`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct StressSample {
    /// Leaf index, 0 the main leaf.
    pub leaf: usize,
    /// Where, from the seat centre \[m\].
    pub x: f64,
    /// `(DOF of the half's assembled system, coefficient [Pa per unit DOF])`.
    pub form: Vec<(usize, f64)>,
}

impl StressSample {
    /// σ \[Pa\] at the assembled DOFs `q`.
    pub fn eval(&self, q: &[f64]) -> f64 {
        self.form
            .iter()
            .map(|&(i, c)| c * q.get(i).copied().unwrap_or(0.0))
            .sum()
    }
}

/// Points per leaf at which its thickness is reported (besides the seat centre, the clamp
/// edge and every breakpoint).
const SHAPE_SAMPLES: usize = 64;
/// Points per half at which a leaf's stress per unit moment is sampled: with a point just
/// inside each leaf's end, a leaf end's step in E·I is seen from both sides within a 400th of
/// the half.
const STRESS_SAMPLES: usize = 400;

/// One leaf of a half as its section law builds it (SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct LeafShape {
    /// Reach from the seat centre \[m\].
    pub length: f64,
    /// It carries the eye's axial force (it reaches the eye or wraps it).
    pub carries_eye_force: bool,
    /// `(x [m] from the seat centre, width [m], thickness [m])` from the seat centre to the
    /// leaf's end; inside the clamp the leaf keeps its section at the clamp edge.
    pub profile: Vec<(f64, f64, f64)>,
    /// `(x [m], σ per unit vertical eye load [Pa/N])` over the flexible part.
    pub(crate) stress_per_load: Vec<(f64, f64)>,
}

impl LeafShape {
    /// The leaf's peak outer-fibre stress \[Pa\] and where it is [m from the seat centre] for
    /// a vertical load `eye_load` \[N\] at the eye of the flat half.
    pub fn peak_stress(&self, eye_load: f64) -> (f64, f64) {
        self.stress_per_load
            .iter()
            .map(|&(x, s)| ((eye_load * s).abs(), x))
            .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a })
    }
}

/// Every leaf of a half, main leaf first, from `clamp` \[m\] to the half's `length` \[m\].
pub(crate) fn shapes(law: &dyn SectionLaw, clamp: f64, length: f64) -> Vec<LeafShape> {
    (0..law.leaf_count())
        .map(|i| {
            let end = law.leaf_extent(i).min(length);
            LeafShape {
                length: end,
                carries_eye_force: law.carries_eye_force(i),
                profile: profile(law, i, clamp, end),
                stress_per_load: stress_samples(law, i, clamp, length, end),
            }
        })
        .collect()
}

/// Leaf `i`'s width and thickness at the seat centre, the clamp edge, the breakpoints inside
/// it and on a grid, ending just inside its end.
fn profile(law: &dyn SectionLaw, i: usize, clamp: f64, end: f64) -> Vec<(f64, f64, f64)> {
    let inside = end - 1e-9 * end;
    let mut xs: Vec<f64> = (0..=SHAPE_SAMPLES)
        .map(|k| clamp + (inside - clamp) * k as f64 / SHAPE_SAMPLES as f64)
        .collect();
    xs.push(0.0);
    xs.extend(
        law.breakpoints()
            .into_iter()
            .filter(|&b| b > clamp && b < end)
            .flat_map(|b| [b - 1e-9 * b, b]),
    );
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    xs.into_iter()
        .map(|x| {
            let leaf = law.leaf(i, x.max(clamp));
            (x, leaf.width, leaf.thickness)
        })
        .collect()
}

/// `(x, (L − x)·E·h_i/2 / E·I_y)` where leaf `i` is, on the half's grid and just inside its
/// end: the summed stack's stress per unit eye load.
fn stress_samples(
    law: &dyn SectionLaw,
    i: usize,
    clamp: f64,
    length: f64,
    end: f64,
) -> Vec<(f64, f64)> {
    let e = law.youngs_modulus();
    let mut xs: Vec<f64> = (0..=STRESS_SAMPLES)
        .map(|k| {
            let f = k as f64 / STRESS_SAMPLES as f64;
            clamp + (length - clamp) * f.clamp(1e-6, 1.0 - 1e-6)
        })
        .filter(|&x| x < end)
        .collect();
    xs.push(end - 1e-6 * (length - clamp));
    xs.into_iter()
        .map(|x| {
            let ei = law.section(x).ei_y;
            (x, (length - x) * 0.5 * e * law.leaf(i, x).thickness / ei)
        })
        .collect()
}
