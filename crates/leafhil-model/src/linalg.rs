//! Small sparse products and solves on the stack for the step: the inverse of the leading
//! `n × n` block of a fixed array, kept and updated by rank one (Sherman–Morrison) as the rig
//! solve's secant update changes its Jacobian, and fixed-size matrices kept as their entries on
//! a pattern known at compile time, for the rig's kinematic maps. Plain IEEE loops in a fixed
//! order: the same bits on every CPU. No allocation, no panic.

/// Where a fixed-size `R × C` matrix's entries may be non-zero: `NZ` places, row-major, each
/// once. A constant, so that a product over them unrolls into `NZ` multiplications with every
/// index an immediate: no index loads, no bounds checks, no multiplications by zero.
pub trait Pattern<const R: usize, const C: usize, const NZ: usize> {
    /// The (row, column) places, in row-major order.
    const AT: [(usize, usize); NZ];
}

/// A fixed-size `R × C` matrix kept as its entries on the pattern `P`, all others zero.
///
/// Its products give the same bits as a dense product summed in the same order (for finite
/// operands): a sum that starts at +0.0 never becomes −0.0, so the dense product's terms that
/// are a zero times a finite number change none of its partial sums.
#[derive(Debug, Clone, Copy)]
pub struct Sparse<P, const R: usize, const C: usize, const NZ: usize> {
    vals: [f64; NZ],
    pattern: std::marker::PhantomData<P>,
}

impl<P: Pattern<R, C, NZ>, const R: usize, const C: usize, const NZ: usize> Sparse<P, R, C, NZ> {
    /// The matrix of `entry(row, column)`; `Err((row, column))` names an entry off the
    /// pattern that is not zero (or a pattern not row-major and in range).
    pub fn from_fn(entry: impl Fn(usize, usize) -> f64) -> Result<Self, (usize, usize)> {
        for (k, &(r, c)) in P::AT.iter().enumerate() {
            let ordered = k == 0 || P::AT[k - 1] < (r, c);
            if !(ordered && r < R && c < C) {
                return Err((r, c));
            }
        }
        for r in 0..R {
            for c in 0..C {
                if !P::AT.contains(&(r, c)) && entry(r, c) != 0.0 {
                    return Err((r, c));
                }
            }
        }
        Ok(Self {
            vals: P::AT.map(|(r, c)| entry(r, c)),
            pattern: std::marker::PhantomData,
        })
    }

    /// The matrix written out, row by row.
    pub fn to_dense(&self) -> [[f64; C]; R] {
        let mut a = [[0.0; C]; R];
        for (v, &(r, c)) in self.vals.iter().zip(&P::AT) {
            a[r][c] = *v;
        }
        a
    }

    /// A x.
    #[inline(always)]
    pub fn mul(&self, x: &[f64; C]) -> [f64; R] {
        let mut y = [0.0; R];
        for (v, &(r, c)) in self.vals.iter().zip(&P::AT) {
            y[r] += v * x[c];
        }
        y
    }

    /// out += Aᵀ y.
    #[inline(always)]
    pub fn tr_mul_add(&self, y: &[f64; R], out: &mut [f64; C]) {
        for (v, &(r, c)) in self.vals.iter().zip(&P::AT) {
            out[c] += v * y[r];
        }
    }
}

/// Calls `$f::<M>($args)` for the block size `$n` in 1 ..= 8 (else `$else`): each size gets
/// its own fully unrolled loops, where a loop over a size known only at run time does not
/// unroll.
macro_rules! by_size {
    ($n:expr, $else:expr, $f:ident($($arg:expr),*)) => {
        match $n {
            1 => $f::<N, 1>($($arg),*),
            2 => $f::<N, 2>($($arg),*),
            3 => $f::<N, 3>($($arg),*),
            4 => $f::<N, 4>($($arg),*),
            5 => $f::<N, 5>($($arg),*),
            6 => $f::<N, 6>($($arg),*),
            7 => $f::<N, 7>($($arg),*),
            8 => $f::<N, 8>($($arg),*),
            _ => $else,
        }
    };
}

/// The inverse of the leading `n × n` block of an `N × N` array, kept so that one Jacobian
/// serves several right-hand sides (the rig solve's predictor and chord steps) at n² each,
/// and follows a rank-one change of the matrix at 3 n² instead of a new factorisation.
#[derive(Debug, Clone, Copy)]
pub struct Inverse<const N: usize> {
    h: [[f64; N]; N],
    n: usize,
}

impl<const N: usize> Inverse<N> {
    /// Inverts the `n × n` matrix whose entry (i, j) is `get(i, j)` by Gauss–Jordan
    /// elimination with partial pivoting; `None` if it is singular or not finite.
    #[allow(clippy::needless_range_loop)] // index arithmetic is the algorithm here
    pub fn new(n: usize, get: impl Fn(usize, usize) -> f64) -> Option<Self> {
        let n = n.min(N);
        let mut a = [[0.0; N]; N];
        let mut h = [[0.0; N]; N];
        for i in 0..n {
            for j in 0..n {
                a[i][j] = get(i, j);
            }
            h[i][i] = 1.0;
        }
        for c in 0..n {
            let mut p = c;
            let mut best = a[c][c].abs();
            for r in c + 1..n {
                if a[r][c].abs() > best {
                    best = a[r][c].abs();
                    p = r;
                }
            }
            if !(best > 0.0 && best.is_finite()) {
                return None;
            }
            a.swap(p, c);
            h.swap(p, c);
            let inv = 1.0 / a[c][c];
            for k in 0..n {
                a[c][k] *= inv;
                h[c][k] *= inv;
            }
            for r in 0..n {
                let f = a[r][c];
                if r != c && f != 0.0 {
                    for k in 0..n {
                        a[r][k] -= f * a[c][k];
                        h[r][k] -= f * h[c][k];
                    }
                }
            }
        }
        let out = Self { h, n };
        out.is_finite().then_some(out)
    }

    fn is_finite(&self) -> bool {
        self.h[..self.n]
            .iter()
            .all(|row| row[..self.n].iter().all(|v| v.is_finite()))
    }

    /// `x = A⁻¹ b` over the leading block, in place; `false` if the result is not finite.
    #[inline]
    pub fn solve(&self, b: &mut [f64; N]) -> bool {
        by_size!(self.n, false, solve_m(&self.h, b))
    }

    /// Follows the change A ← A + u vᵀ (Sherman–Morrison). `false` (the inverse then
    /// unusable) if the changed matrix is singular to working precision: 1 + vᵀ A⁻¹ u within
    /// 1e-8 of zero, or anything not finite.
    pub fn rank_one_update(&mut self, u: &[f64; N], v: &[f64; N]) -> bool {
        by_size!(self.n, false, rank_one_m(&mut self.h, u, v))
    }
}

/// [`Inverse::solve`] for a block of size M ≤ N.
#[inline]
fn solve_m<const N: usize, const M: usize>(h: &[[f64; N]; N], b: &mut [f64; N]) -> bool {
    if M > N {
        return false;
    }
    let mut x = [0.0; M];
    for (xi, row) in x.iter_mut().zip(h) {
        for (hk, bk) in row[..M].iter().zip(&b[..M]) {
            *xi += hk * bk;
        }
    }
    b[..M].copy_from_slice(&x);
    x.iter().all(|v| v.is_finite())
}

/// [`Inverse::rank_one_update`] for a block of size M ≤ N.
fn rank_one_m<const N: usize, const M: usize>(
    h: &mut [[f64; N]; N],
    u: &[f64; N],
    v: &[f64; N],
) -> bool {
    if M > N {
        return false;
    }
    let (mut hu, mut vh) = ([0.0; M], [0.0; M]);
    for (i, row) in h[..M].iter().enumerate() {
        for k in 0..M {
            hu[i] += row[k] * u[k];
            vh[k] += v[i] * row[k];
        }
    }
    let mut den = 1.0;
    for k in 0..M {
        den += v[k] * hu[k];
    }
    if !(den.abs() > 1e-8 && den.is_finite()) {
        return false;
    }
    let s = 1.0 / den;
    let mut finite = true;
    for (row, hui) in h[..M].iter_mut().zip(&hu) {
        let f = hui * s;
        for (hk, vk) in row[..M].iter_mut().zip(&vh) {
            *hk -= f * vk;
            finite &= hk.is_finite();
        }
    }
    finite
}

#[cfg(test)]
mod tests {
    use super::*;

    fn times<const N: usize>(a: &[[f64; N]; N], x: &[f64; N], n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| (0..n).map(|j| a[i][j] * x[j]).sum())
            .collect()
    }

    #[test]
    fn solves_the_leading_block_and_ignores_the_rest() {
        let a = [[0.0, 2.0, 9.0], [1.0, 1.0, 9.0], [9.0, 9.0, 9.0]];
        let inv = Inverse::<3>::new(2, |i, j| a[i][j]).unwrap();
        let mut b = [4.0, 3.0, 7.0];
        assert!(inv.solve(&mut b));
        assert_eq!(&b[..2], &[1.0, 2.0]);
        assert_eq!(b[2], 7.0);
    }

    #[test]
    fn one_inverse_serves_several_right_hand_sides() {
        let a = [
            [4.0, -2.0, 1.0, 9.0],
            [-2.0, 4.0, -2.0, 9.0],
            [1.0, -2.0, 4.0, 9.0],
            [9.0, 9.0, 9.0, 9.0],
        ];
        let inv = Inverse::<4>::new(3, |i, j| a[i][j]).unwrap();
        for b0 in [
            [11.0, -16.0, 17.0, 5.0],
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 2.0, -1.0, 0.0],
        ] {
            let mut y = b0;
            assert!(inv.solve(&mut y));
            for (r, b) in times(&a, &y, 3).iter().zip(b0) {
                assert!((r - b).abs() < 1e-12, "{y:?}");
            }
        }
        // Pivoting: a zero on the diagonal.
        let p = [[0.0, 1.0], [1.0, 0.0]];
        let inv = Inverse::<2>::new(2, |i, j| p[i][j]).unwrap();
        let mut b = [2.0, 3.0];
        assert!(inv.solve(&mut b));
        assert_eq!(b, [3.0, 2.0]);
    }

    #[test]
    fn reports_singular() {
        let s = [[1.0, 2.0], [2.0, 4.0]];
        assert!(Inverse::<2>::new(2, |i, j| s[i][j]).is_none());
        assert!(Inverse::<2>::new(2, |i, j| if i + j == 0 { f64::NAN } else { 1.0 }).is_none());
    }

    #[test]
    fn a_rank_one_update_gives_the_inverse_of_the_changed_matrix() {
        let mut a = [[5.0, 1.0, 0.5], [1.0, 4.0, -1.0], [0.5, -1.0, 3.0]];
        let mut inv = Inverse::<3>::new(3, |i, j| a[i][j]).unwrap();
        let (u, v) = ([0.3, -0.2, 0.7], [1.0, 0.5, -0.4]);
        assert!(inv.rank_one_update(&u, &v));
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] += u[i] * v[j];
            }
        }
        let b0 = [1.0, -2.0, 0.5];
        let mut x = b0;
        assert!(inv.solve(&mut x));
        for (r, b) in times(&a, &x, 3).iter().zip(b0) {
            assert!((r - b).abs() < 1e-12, "{x:?}");
        }
        // A change that makes it singular is refused: u vᵀ = −A for a rank-one A.
        let mut one = Inverse::<1>::new(1, |_, _| 2.0).unwrap();
        assert!(!one.rank_one_update(&[-2.0], &[1.0]));
    }

    #[test]
    fn a_thousand_rank_one_updates_keep_the_inverse_of_their_matrix() {
        // What the rig solve's secant update does between two fresh inversions: small
        // changes of every row, followed by Sherman–Morrison alone.
        let mut a = [
            [4.0e8, 1.0e7, -2.0e6, 5.0e5],
            [1.0e7, 3.0e8, 4.0e6, -1.0e6],
            [-2.0e6, 4.0e6, 2.0e5, 1.0e3],
            [5.0e5, -1.0e6, 1.0e3, 1.0e5],
        ];
        let mut inv = Inverse::<4>::new(4, |i, j| a[i][j]).unwrap();
        let mut seed = 1u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for _ in 0..1024 {
            let u: [f64; 4] = std::array::from_fn(|i| next() * 1e-3 * a[i][i]);
            let v: [f64; 4] = std::array::from_fn(|_| next());
            assert!(inv.rank_one_update(&u, &v));
            for i in 0..4 {
                for j in 0..4 {
                    a[i][j] += u[i] * v[j];
                }
            }
        }
        let fresh = Inverse::<4>::new(4, |i, j| a[i][j]).unwrap();
        for i in 0..4 {
            for j in 0..4 {
                let (x, y) = (inv.h[i][j], fresh.h[i][j]);
                assert!(
                    (x - y).abs() <= 1e-9 * y.abs().max(1e-12),
                    "{i},{j}: {x} vs {y}"
                );
            }
        }
    }

    #[derive(Debug, Clone, Copy)]
    struct Corners;
    impl Pattern<2, 3, 3> for Corners {
        const AT: [(usize, usize); 3] = [(0, 1), (1, 0), (1, 2)];
    }
    #[derive(Debug, Clone, Copy)]
    struct Unordered;
    impl Pattern<2, 3, 2> for Unordered {
        const AT: [(usize, usize); 2] = [(1, 0), (0, 1)];
    }

    #[test]
    fn products_and_transposed_products() {
        let a = [[0.0, 2.0, 0.0], [-1.0, 0.0, 3.0]];
        let s = Sparse::<Corners, 2, 3, 3>::from_fn(|r, c| a[r][c]).unwrap();
        assert_eq!(s.mul(&[1.0, 2.0, 3.0]), [4.0, 8.0]);
        let mut out = [1.0, 1.0, 1.0];
        s.tr_mul_add(&[1.0, 2.0], &mut out);
        assert_eq!(out, [-1.0, 3.0, 7.0]);
        assert_eq!(s.to_dense(), a);
    }

    #[test]
    fn an_entry_off_the_pattern_or_a_pattern_out_of_order_is_refused() {
        let a = [[0.0, 2.0, 5.0], [-1.0, 0.0, 3.0]];
        let s = Sparse::<Corners, 2, 3, 3>::from_fn(|r, c| a[r][c]);
        assert_eq!(s.err(), Some((0, 2)));
        // A negative zero is a zero.
        assert!(
            Sparse::<Corners, 2, 3, 3>::from_fn(|r, c| if r == c { -0.0 } else { 1.0 }).is_err()
        );
        assert!(
            Sparse::<Corners, 2, 3, 3>::from_fn(|r, c| if (r, c) == (0, 0) { -0.0 } else { 0.0 })
                .is_ok()
        );
        assert_eq!(
            Sparse::<Unordered, 2, 3, 2>::from_fn(|_, _| 0.0).err(),
            Some((0, 1))
        );
    }

    #[test]
    fn sparse_products_give_the_dense_products_bits() {
        // Summed in the dense order with the zero terms left out: the same bits, signed zeros
        // included, for operands of every sign and size.
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let m = (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            if (seed >> 40).is_multiple_of(7) {
                0.0
            } else if (seed >> 40).is_multiple_of(11) {
                -0.0
            } else {
                m * 1e3
            }
        };
        for _ in 0..10_000 {
            let a = [[0.0, next(), 0.0], [next(), -0.0, next()]];
            let x = [next(), next(), next()];
            let y = [next(), next()];
            let s = Sparse::<Corners, 2, 3, 3>::from_fn(|r, c| a[r][c]).unwrap();
            let mut dense = [0.0; 2];
            for c in 0..3 {
                for r in 0..2 {
                    dense[r] += a[r][c] * x[c];
                }
            }
            let mut dense_t = [0.0; 3];
            let mut sparse_t = [0.0; 3];
            for r in 0..2 {
                for c in 0..3 {
                    dense_t[c] += a[r][c] * y[r];
                }
            }
            s.tr_mul_add(&y, &mut sparse_t);
            assert_eq!(s.mul(&x).map(f64::to_bits), dense.map(f64::to_bits));
            assert_eq!(sparse_t.map(f64::to_bits), dense_t.map(f64::to_bits));
        }
    }
}
