//! Small dense solves on the stack for the step: LU factors with partial pivoting of the
//! leading `n × n` block of a fixed array, so a rig with four free axes pays for a 4 × 4
//! system, not the 8 × 8 it could have, and one factorisation serves several right-hand
//! sides. No allocation, no panic.

/// An LU factorisation with partial pivoting of the leading `n × n` block, kept so that one
/// Jacobian serves several right-hand sides (the rig solve's predictor and chord steps).
#[derive(Debug, Clone, Copy)]
pub struct Lu<const N: usize> {
    /// U on and above the diagonal, L's multipliers below (unit diagonal implied).
    a: [[f64; N]; N],
    /// Row `i` of the factors is row `perm[i]` of the matrix.
    perm: [usize; N],
    n: usize,
}

impl<const N: usize> Lu<N> {
    /// Factorises the leading `n × n` block; `None` if it is singular or not finite.
    pub fn new(a: [[f64; N]; N], n: usize) -> Option<Self> {
        let mut lu = Self {
            a: [[0.0; N]; N],
            perm: [0; N],
            n: 0,
        };
        lu.refactor(n, |i, j| a[i][j]).then_some(lu)
    }

    /// Factorises, in place, the `n × n` matrix whose entry (i, j) is `get(i, j)`: the rig
    /// solve refreshes its factors every step, and a kilobyte copied in and out would cost
    /// as much as the factorisation. `false` (the factors then unusable) if it is singular or
    /// not finite.
    #[allow(clippy::needless_range_loop)] // index arithmetic is the algorithm here
    pub fn refactor(&mut self, n: usize, get: impl Fn(usize, usize) -> f64) -> bool {
        let n = n.min(N);
        self.n = n;
        let a = &mut self.a;
        for i in 0..n {
            for j in 0..n {
                a[i][j] = get(i, j);
            }
        }
        for (i, p) in self.perm.iter_mut().enumerate() {
            *p = i;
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
                return false;
            }
            if p != c {
                a.swap(p, c);
                self.perm.swap(p, c);
            }
            let inv = 1.0 / a[c][c];
            for r in c + 1..n {
                let f = a[r][c] * inv;
                a[r][c] = f;
                if f != 0.0 {
                    for k in c + 1..n {
                        a[r][k] -= f * a[c][k];
                    }
                }
            }
        }
        true
    }

    /// `x` with `A x = b` over the leading block; `false` if the result is not finite.
    #[allow(clippy::needless_range_loop)]
    pub fn solve(&self, b: &mut [f64; N]) -> bool {
        let n = self.n.min(N);
        let mut y = [0.0; N];
        for i in 0..n {
            let mut s = b[self.perm[i]];
            for k in 0..i {
                s -= self.a[i][k] * y[k];
            }
            y[i] = s;
        }
        for i in (0..n).rev() {
            let mut s = y[i];
            for k in i + 1..n {
                s -= self.a[i][k] * y[k];
            }
            y[i] = s / self.a[i][i];
        }
        b[..n].copy_from_slice(&y[..n]);
        b[..n].iter().all(|v| v.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_the_leading_block_and_ignores_the_rest() {
        let lu = Lu::new([[0.0, 2.0, 9.0], [1.0, 1.0, 9.0], [9.0, 9.0, 9.0]], 2).unwrap();
        let mut b = [4.0, 3.0, 7.0];
        assert!(lu.solve(&mut b));
        assert_eq!(&b[..2], &[1.0, 2.0]);
    }

    #[test]
    fn one_factorisation_serves_several_right_hand_sides() {
        let a = [
            [4.0, -2.0, 1.0, 9.0],
            [-2.0, 4.0, -2.0, 9.0],
            [1.0, -2.0, 4.0, 9.0],
            [9.0, 9.0, 9.0, 9.0],
        ];
        let lu = Lu::new(a, 3).unwrap();
        for b0 in [
            [11.0, -16.0, 17.0, 5.0],
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 2.0, -1.0, 0.0],
        ] {
            let mut y = b0;
            assert!(lu.solve(&mut y));
            for i in 0..3 {
                let r: f64 = (0..3).map(|j| a[i][j] * y[j]).sum();
                assert!((r - b0[i]).abs() < 1e-12, "{y:?}");
            }
        }
        // Pivoting: a zero on the diagonal.
        let lu = Lu::new([[0.0, 1.0], [1.0, 0.0]], 2).unwrap();
        let mut b = [2.0, 3.0];
        assert!(lu.solve(&mut b));
        assert_eq!(b, [3.0, 2.0]);
    }

    #[test]
    fn reports_singular() {
        assert!(Lu::new([[1.0, 2.0], [2.0, 4.0]], 2).is_none());
        assert!(Lu::new([[f64::NAN, 0.0], [0.0, 1.0]], 2).is_none());
    }
}
