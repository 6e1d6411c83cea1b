//! Massless 3-D Euler–Bernoulli beam elements (seed 001): element stiffness and the
//! shortening form of one element.
//!
//! Owns the 12-DOF element matrices in the half-spring frame (x from the clamp to the eye,
//! z up, y lateral) with nodal DOFs `[u, v, w, θx, θy, θz]`. Sections may vary along an
//! element (parabolic leaves): the bending stiffness is the exact inverse of the element's
//! integrated flexibility, so a tapered or stepped leaf needs no extra elements to be exact
//! at its nodes. Runs only at construction; it may allocate, it never sees a clock or a bus.

use nalgebra::{DMatrix, Matrix2, Matrix4, SMatrix};

/// Stiffness properties of one cross-section, SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Section {
    /// Axial stiffness E·A \[N\].
    pub ea: f64,
    /// Torsional stiffness G·J [N·m²].
    pub gj: f64,
    /// Vertical bending stiffness E·I_y (bending in the x–z plane) [N·m²].
    pub ei_y: f64,
    /// Lateral bending stiffness E·I_z (bending in the x–y plane) [N·m²].
    pub ei_z: f64,
}

/// One rectangular leaf of width `b` and thickness `h` \[m\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leaf {
    /// Width \[m\].
    pub width: f64,
    /// Thickness \[m\].
    pub thickness: f64,
}

/// Saint-Venant torsion constant of a b × h rectangle (Roark's approximation, b ≥ h).
pub fn torsion_constant(b: f64, h: f64) -> f64 {
    let (b, h) = if b >= h { (b, h) } else { (h, b) };
    // Plain products: no intrinsic whose lowering could differ between builds.
    let (h3, b2) = (h * h * h, b * b);
    b * h3 * (1.0 / 3.0 - 0.21 * (h / b) * (1.0 - h3 * h / (12.0 * b2 * b2)))
}

/// Section of a stack of leaves without shear transfer between them: leaves bend about their
/// own neutral axes, so second moments of area add (the issue's "stacked leaves add their
/// second moments of area"), and so do areas and torsion constants.
pub fn stack_section<I: IntoIterator<Item = Leaf>>(leaves: I, e: f64, g: f64) -> Section {
    let mut s = Section {
        ea: 0.0,
        gj: 0.0,
        ei_y: 0.0,
        ei_z: 0.0,
    };
    for l in leaves {
        let (b, h) = (l.width, l.thickness);
        s.ea += e * b * h;
        s.ei_y += e * b * (h * h * h) / 12.0;
        s.ei_z += e * h * (b * b * b) / 12.0;
        s.gj += g * torsion_constant(b, h);
    }
    s
}

/// Gauss–Legendre points and weights on [-1, 1], 8 points (exact to degree 15).
const GAUSS8: [(f64, f64); 8] = [
    (-0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
    (-0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (-0.525_532_409_916_329, 0.313_706_645_877_887_3),
    (-0.183_434_642_495_65, 0.362_683_783_378_362),
    (0.183_434_642_495_65, 0.362_683_783_378_362),
    (0.525_532_409_916_329, 0.313_706_645_877_887_3),
    (0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
];

/// The 4×4 bending stiffness of a planar element with DOFs `(d1, s1, d2, s2)` (s = dd/dx),
/// from its exact flexibility for a stiffness `ei(ξ)` varying along the element.
fn planar_bending(len: f64, ei: &dyn Fn(f64) -> f64) -> Matrix4<f64> {
    let (mut f11, mut f12, mut f22) = (0.0, 0.0, 0.0);
    for (p, w) in GAUSS8 {
        let xi = 0.5 * len * (p + 1.0);
        let wt = 0.5 * len * w / ei(xi);
        let arm = len - xi;
        f11 += wt * arm * arm;
        f12 += wt * arm;
        f22 += wt;
    }
    let flex = Matrix2::new(f11, f12, f12, f22);
    // Flexibility of a positive-stiffness element is SPD; the inverse exists.
    let k22 = flex.try_inverse().unwrap_or_else(Matrix2::zeros);
    // Relative tip motion of a cantilever clamped at node 1: r = B q.
    let b = SMatrix::<f64, 2, 4>::new(-1.0, -len, 1.0, 0.0, 0.0, -1.0, 0.0, 1.0);
    b.transpose() * k22 * b
}

/// `∫ d'² dξ = qᵀ H q` for the Hermite cubic through `(d1, s1, d2, s2)`.
fn planar_shortening(len: f64) -> Matrix4<f64> {
    let l = len;
    Matrix4::new(
        36.0,
        3.0 * l,
        -36.0,
        3.0 * l,
        3.0 * l,
        4.0 * l * l,
        -3.0 * l,
        -l * l,
        -36.0,
        -3.0 * l,
        36.0,
        -3.0 * l,
        3.0 * l,
        -l * l,
        -3.0 * l,
        4.0 * l * l,
    ) / (30.0 * l)
}

fn integrate_inverse(len: f64, f: &dyn Fn(f64) -> f64) -> f64 {
    GAUSS8
        .iter()
        .map(|(p, w)| 0.5 * len * w / f(0.5 * len * (p + 1.0)))
        .sum()
}

/// Planar DOF indices inside a 12-DOF element and the sign of the slope DOF.
/// x–z plane: w and θy = −w′; x–y plane: v and θz = +v′.
const XZ: ([usize; 4], [f64; 4]) = ([2, 4, 8, 10], [1.0, -1.0, 1.0, -1.0]);
const XY: ([usize; 4], [f64; 4]) = ([1, 5, 7, 11], [1.0, 1.0, 1.0, 1.0]);

fn scatter(dst: &mut SMatrix<f64, 12, 12>, k: &Matrix4<f64>, map: ([usize; 4], [f64; 4])) {
    let (idx, sgn) = map;
    for i in 0..4 {
        for j in 0..4 {
            dst[(idx[i], idx[j])] += sgn[i] * sgn[j] * k[(i, j)];
        }
    }
}

/// Element stiffness for a section varying along the element; `section(ξ)` for ξ ∈ [0, len].
pub fn element_stiffness(len: f64, section: &dyn Fn(f64) -> Section) -> SMatrix<f64, 12, 12> {
    let mut k = SMatrix::<f64, 12, 12>::zeros();
    let ka = 1.0 / integrate_inverse(len, &|x| section(x).ea);
    let kt = 1.0 / integrate_inverse(len, &|x| section(x).gj);
    for (a, b, kk) in [(0, 6, ka), (3, 9, kt)] {
        k[(a, a)] += kk;
        k[(b, b)] += kk;
        k[(a, b)] -= kk;
        k[(b, a)] -= kk;
    }
    scatter(&mut k, &planar_bending(len, &|x| section(x).ei_y), XZ);
    scatter(&mut k, &planar_bending(len, &|x| section(x).ei_z), XY);
    k
}

/// Shortening form of one element: ½∫(w′² + v′²) dξ = ½ qᵀ H q.
pub fn element_shortening(len: f64) -> SMatrix<f64, 12, 12> {
    let mut h = SMatrix::<f64, 12, 12>::zeros();
    let hp = planar_shortening(len);
    scatter(&mut h, &hp, XZ);
    scatter(&mut h, &hp, XY);
    h
}

/// Adds a 12×12 element matrix between nodes `a` and `a + 1` of a cantilever whose node 0 is
/// clamped (its DOFs are dropped); global DOF of node n ≥ 1, local dof d is `6(n−1)+d`.
pub fn assemble_cantilever(dst: &mut DMatrix<f64>, elem: &SMatrix<f64, 12, 12>, a: usize) {
    let map = |i: usize| -> Option<usize> {
        let node = a + i / 6;
        (node >= 1).then(|| 6 * (node - 1) + i % 6)
    };
    for i in 0..12 {
        let Some(gi) = map(i) else { continue };
        for j in 0..12 {
            let Some(gj) = map(j) else { continue };
            dst[(gi, gj)] += elem[(i, j)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uniform(ei: f64) -> Section {
        Section {
            ea: 1e9,
            gj: 1e4,
            ei_y: ei,
            ei_z: 2.0 * ei,
        }
    }

    #[test]
    fn prismatic_element_matches_textbook_matrix() {
        let (l, ei) = (0.7, 3.0e4);
        let k = element_stiffness(l, &|_| uniform(ei));
        let rel = |a: f64, b: f64| ((a - b) / b).abs();
        assert!(rel(k[(2, 2)], 12.0 * ei / l.powi(3)) < 1e-12);
        assert!(rel(k[(4, 4)], 4.0 * ei / l) < 1e-12);
        assert!(rel(k[(4, 10)], 2.0 * ei / l) < 1e-12);
        // θy = −w′: the w–θy coupling is negative at node 1.
        assert!(rel(k[(2, 4)], -6.0 * ei / l.powi(2)) < 1e-12);
        assert!(rel(k[(1, 5)], 6.0 * 2.0 * ei / l.powi(2)) < 1e-12);
        assert!(rel(k[(0, 0)], 1e9 / l) < 1e-12);
        assert!((k - k.transpose()).abs().max() < 1e-6);
    }

    #[test]
    fn rigid_body_motion_is_stress_free() {
        let k = element_stiffness(0.5, &|x| uniform(1e4 * (1.0 + x)));
        // Rigid rotation about y by 1 rad: w = −x, θy = 1 at both nodes.
        let mut q = SMatrix::<f64, 12, 1>::zeros();
        q[4] = 1.0;
        q[10] = 1.0;
        q[8] = -0.5;
        assert!((k * q).abs().max() < 1e-6);
    }

    #[test]
    fn shortening_of_rigid_rotation_is_half_angle_squared() {
        // A rigid rotation by slope s shortens the chord by ½ s² L (to second order).
        let (l, s) = (0.4, 0.01);
        let h = element_shortening(l);
        let mut q = SMatrix::<f64, 12, 1>::zeros();
        q[8] = s * l;
        q[4] = -s;
        q[10] = -s;
        let d = 0.5 * (q.transpose() * h * q)[0];
        assert!((d - 0.5 * s * s * l).abs() < 1e-15);
    }
}
