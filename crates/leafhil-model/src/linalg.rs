//! Small dense and sparse products and solves on the stack for the step: the inverse of the
//! leading `n × n` block of a fixed array, kept and updated by rank one (Sherman–Morrison) as
//! the rig solve's secant update changes its Jacobian, and fixed-size matrices kept as their
//! non-zero entries for the rig's kinematic maps. Plain IEEE loops in a fixed order: the same
//! bits on every CPU. No allocation, no panic.

/// A fixed-size `R × C` matrix kept in both orders, so that A x and Aᵀ y each run down
/// contiguous memory with every bound known at compile time: the rig's kinematic maps are
/// applied four times an iteration, and these loops unroll and vectorise where a general
/// product's do not.
#[derive(Debug, Clone, Copy)]
pub struct Dense<const R: usize, const C: usize> {
    /// Column c is `cols[c]`.
    cols: [[f64; R]; C],
    /// Row r is `rows[r]`.
    rows: [[f64; C]; R],
}

impl<const R: usize, const C: usize> Dense<R, C> {
    /// The matrix of `entry(row, column)`.
    pub fn from_fn(entry: impl Fn(usize, usize) -> f64) -> Self {
        let mut m = Self {
            cols: [[0.0; R]; C],
            rows: [[0.0; C]; R],
        };
        for r in 0..R {
            for c in 0..C {
                m.cols[c][r] = entry(r, c);
                m.rows[r][c] = m.cols[c][r];
            }
        }
        m
    }

    /// A x.
    #[inline]
    pub fn mul(&self, x: &[f64; C]) -> [f64; R] {
        let mut y = [0.0; R];
        for (col, xc) in self.cols.iter().zip(x) {
            for (yr, a) in y.iter_mut().zip(col) {
                *yr += a * xc;
            }
        }
        y
    }

    /// out += Aᵀ y.
    #[inline]
    pub fn tr_mul_add(&self, y: &[f64; R], out: &mut [f64; C]) {
        for (row, yr) in self.rows.iter().zip(y) {
            for (oc, a) in out.iter_mut().zip(row) {
                *oc += a * yr;
            }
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

    #[test]
    fn products_and_transposed_products() {
        let a = [[0.0, 2.0, 0.0], [-1.0, 0.0, 3.0]];
        let s = Dense::<2, 3>::from_fn(|r, c| a[r][c]);
        assert_eq!(s.mul(&[1.0, 2.0, 3.0]), [4.0, 8.0]);
        let mut out = [1.0, 1.0, 1.0];
        s.tr_mul_add(&[1.0, 2.0], &mut out);
        assert_eq!(out, [-1.0, 3.0, 7.0]);
    }
}
