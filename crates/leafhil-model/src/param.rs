//! The two parameterizations of seed 001: geometry-based (a leaf stack, or tables of width
//! and thickness along the half) and stiffness-based (a parabolic, constant-stress profile
//! from C_z0, width, σ_B, F_N and h_max/h_min, adjusted until the rate meets C_z0, Fig. 2).
//!
//! Owns the section laws handed to the beam assembly and the fitting iteration. Pure, runs at
//! construction only.

use super::ModelError;
use super::beam::{Leaf, Section, stack_section};
use super::leaves::SectionLaw;
use super::table::Table;

/// A stack of leaves; each leaf reaches `extent` \[m\] from the seat centre.
pub struct LeafStack {
    /// The leaves, main leaf first.
    pub leaves: Vec<StackLeaf>,
    /// Young's modulus \[Pa\].
    pub e: f64,
    /// Shear modulus \[Pa\].
    pub g: f64,
}

/// One leaf of a [`LeafStack`].
#[derive(Debug, Clone, Copy)]
pub struct StackLeaf {
    /// Its cross-section.
    pub leaf: Leaf,
    /// Reach from the seat centre \[m\].
    pub extent: f64,
    /// It carries the eye's axial force: it reaches the eye or wraps it.
    pub axial: bool,
}

impl SectionLaw for LeafStack {
    /// Bending and torsion from every leaf present at `x`; the axial stiffness only from the
    /// leaves the eye's force enters — the others are held to the main leaf by the clamp and
    /// by friction, not pinned to the eye, so they do not stretch with it.
    fn section(&self, x: f64) -> Section {
        let here = || self.leaves.iter().filter(move |l| l.extent > x);
        let mut s = stack_section(here().map(|l| l.leaf), self.e, self.g);
        s.ea = self.e
            * here()
                .filter(|l| l.axial)
                .map(|l| l.leaf.width * l.leaf.thickness)
                .sum::<f64>();
        s
    }
    fn breakpoints(&self) -> Vec<f64> {
        self.leaves.iter().map(|l| l.extent).collect()
    }
    fn leaf_count(&self) -> usize {
        self.leaves.len()
    }
    fn leaf_extent(&self, i: usize) -> f64 {
        self.leaves.get(i).map_or(0.0, |l| l.extent)
    }
    fn leaf(&self, i: usize, _x: f64) -> Leaf {
        self.leaves.get(i).map_or(
            Leaf {
                width: 0.0,
                thickness: 0.0,
            },
            |l| l.leaf,
        )
    }
    fn carries_eye_force(&self, i: usize) -> bool {
        self.leaves.get(i).is_some_and(|l| l.axial)
    }
    fn youngs_modulus(&self) -> f64 {
        self.e
    }
    fn shear_modulus(&self) -> f64 {
        self.g
    }
}

/// Width and thickness as tables over the distance from the seat centre, `count` equal leaves.
pub struct Profile {
    /// Width \[m\] over the distance from the seat centre \[m\].
    pub width: Table,
    /// Thickness \[m\] over the distance from the seat centre \[m\].
    pub thickness: Table,
    /// Number of equal leaves.
    pub count: usize,
    /// Leaves that carry the eye's axial force, 1…count.
    pub eye_leaves: usize,
    /// Young's modulus \[Pa\].
    pub e: f64,
    /// Shear modulus \[Pa\].
    pub g: f64,
}

/// A stack of `count` equal leaves of which `eye_leaves` carry the axial force.
fn equal_leaves(leaf: Leaf, count: usize, eye_leaves: usize, e: f64, g: f64) -> Section {
    let mut s = stack_section(std::iter::repeat_n(leaf, count), e, g);
    s.ea = e * leaf.width * leaf.thickness * eye_leaves.min(count) as f64;
    s
}

impl SectionLaw for Profile {
    fn section(&self, x: f64) -> Section {
        let leaf = Leaf {
            width: self.width.eval(x).0,
            thickness: self.thickness.eval(x).0,
        };
        equal_leaves(leaf, self.count, self.eye_leaves, self.e, self.g)
    }
    fn breakpoints(&self) -> Vec<f64> {
        Vec::new()
    }
    fn leaf_count(&self) -> usize {
        self.count
    }
    fn leaf_extent(&self, _i: usize) -> f64 {
        f64::INFINITY
    }
    fn leaf(&self, _i: usize, x: f64) -> Leaf {
        Leaf {
            width: self.width.eval(x).0,
            thickness: self.thickness.eval(x).0,
        }
    }
    fn carries_eye_force(&self, i: usize) -> bool {
        i < self.eye_leaves
    }
    fn youngs_modulus(&self) -> f64 {
        self.e
    }
    fn shear_modulus(&self) -> f64 {
        self.g
    }
}

/// Constant-stress (parabolic) leaves: h(ξ) = √(6 F ξ / (n b σ)), ξ the distance from the eye,
/// never thinner than h_max / ratio, with h_max taken at the clamp edge.
#[derive(Debug, Clone, Copy)]
pub struct Parabolic {
    /// Seat centre to eye \[m\].
    pub length: f64,
    /// Clamp edge from the seat centre \[m\].
    pub clamp: f64,
    /// Eye load at the design load \[N\].
    pub eye_load: f64,
    /// Leaf width \[m\].
    pub width: f64,
    /// Number of equal leaves.
    pub count: usize,
    /// Leaves that carry the eye's axial force, 1…count.
    pub eye_leaves: usize,
    /// Bending stress at the design load \[Pa\].
    pub sigma: f64,
    /// h_max / h_min.
    pub ratio: f64,
    /// Young's modulus \[Pa\].
    pub e: f64,
    /// Shear modulus \[Pa\].
    pub g: f64,
}

impl Parabolic {
    fn raw(&self, xi: f64) -> f64 {
        (6.0 * self.eye_load * xi.max(0.0) / (self.count as f64 * self.width * self.sigma)).sqrt()
    }
    /// Thickness at the clamp edge \[m\].
    pub fn h_max(&self) -> f64 {
        self.raw(self.length - self.clamp)
    }
    /// Thickness at the eye end \[m\]: h_max / ratio.
    pub fn h_min(&self) -> f64 {
        self.h_max() / self.ratio
    }
    /// Thickness at `x` from the seat centre \[m\].
    pub fn thickness(&self, x: f64) -> f64 {
        self.raw(self.length - x).max(self.h_min())
    }
    /// Where the parabola meets h_min, as distance from the seat centre \[m\].
    pub fn transition(&self) -> f64 {
        let h = self.h_min();
        let xi0 = h * h * self.count as f64 * self.width * self.sigma / (6.0 * self.eye_load);
        self.length - xi0
    }
}

impl SectionLaw for Parabolic {
    fn section(&self, x: f64) -> Section {
        let leaf = Leaf {
            width: self.width,
            thickness: self.thickness(x),
        };
        equal_leaves(leaf, self.count, self.eye_leaves, self.e, self.g)
    }
    fn breakpoints(&self) -> Vec<f64> {
        vec![self.transition()]
    }
    fn leaf_count(&self) -> usize {
        self.count
    }
    fn leaf_extent(&self, _i: usize) -> f64 {
        self.length
    }
    fn leaf(&self, _i: usize, x: f64) -> Leaf {
        Leaf {
            width: self.width,
            thickness: self.thickness(x),
        }
    }
    fn carries_eye_force(&self, i: usize) -> bool {
        i < self.eye_leaves
    }
    fn youngs_modulus(&self) -> f64 {
        self.e
    }
    fn shear_modulus(&self) -> f64 {
        self.g
    }
}

/// Result of the stiffness-based fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    /// Bending stress at F_N that meets the target \[Pa\].
    pub sigma: f64,
    /// Achieved vertical rate [N/m].
    pub rate: f64,
    /// Iterations the fit took.
    pub iterations: u32,
}

/// Adjusts σ (Fig. 2 of seed 001) until `rate_of(σ)` is within `tol` (relative) of `target`.
/// The rate of a parabolic spring scales as σ^(−3/2), so σ ← σ·(C/C_z0)^(2/3) converges in a
/// few steps. σ may not exceed `sigma_max`: a softer spring would be overstressed at F_N.
pub fn fit_stiffness(
    target: f64,
    sigma_max: f64,
    tol: f64,
    mut rate_of: impl FnMut(f64) -> Result<f64, ModelError>,
) -> Result<Fit, ModelError> {
    let mut sigma = sigma_max;
    for it in 1..=60 {
        let rate = rate_of(sigma)?;
        if !rate.is_finite() || rate <= 0.0 {
            return Err(ModelError::Unreachable(format!(
                "rate {rate} N/m at σ = {:.1} MPa",
                sigma / 1e6
            )));
        }
        if ((rate - target) / target).abs() <= tol {
            return Ok(Fit {
                sigma,
                rate,
                iterations: it,
            });
        }
        let next = sigma * libm::pow(rate / target, 2.0 / 3.0);
        if next > sigma_max * (1.0 + 1e-12) {
            if sigma >= sigma_max * (1.0 - 1e-12) {
                return Err(ModelError::Unreachable(format!(
                    "C_z0 = {:.1} N/mm needs a bending stress above sigma_b = {:.0} MPa at the \
                     design load (at sigma_b the rate is already {:.1} N/mm); raise the target, \
                     lower the load or allow a higher stress",
                    target / 1e3,
                    sigma_max / 1e6,
                    rate / 1e3
                )));
            }
            sigma = sigma_max;
        } else {
            sigma = next;
        }
    }
    Err(ModelError::Unreachable(format!(
        "C_z0 = {:.1} N/mm not met within 60 iterations",
        target / 1e3
    )))
}
