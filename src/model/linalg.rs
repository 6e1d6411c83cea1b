//! Small dense solves on the stack for the step: Gaussian elimination with partial pivoting
//! over the leading `n × n` block of a fixed array, so a rig with four free axes pays for a
//! 4 × 4 system, not the 8 × 8 it could have. No allocation, no panic.

/// Solves `a x = b` in place (`b` becomes `x`) over the leading `n × n` block.
/// Returns `false` for a singular or non-finite system, leaving `b` unspecified.
#[allow(clippy::needless_range_loop)] // index arithmetic is the algorithm here
pub fn solve_in_place<const N: usize>(a: &mut [[f64; N]; N], b: &mut [f64; N], n: usize) -> bool {
    let n = n.min(N);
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
            b.swap(p, c);
        }
        let inv = 1.0 / a[c][c];
        for r in c + 1..n {
            let f = a[r][c] * inv;
            if f != 0.0 {
                for k in c..n {
                    a[r][k] -= f * a[c][k];
                }
                b[r] -= f * b[c];
            }
        }
    }
    for c in (0..n).rev() {
        let mut s = b[c];
        for k in c + 1..n {
            s -= a[c][k] * b[k];
        }
        b[c] = s / a[c][c];
    }
    b[..n].iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_leading_block_and_ignores_the_rest() {
        let mut a = [[0.0, 2.0, 9.0], [1.0, 1.0, 9.0], [9.0, 9.0, 9.0]];
        let mut b = [4.0, 3.0, 7.0];
        assert!(solve_in_place(&mut a, &mut b, 2));
        assert_eq!(&b[..2], &[1.0, 2.0]);
    }

    #[test]
    fn reports_singular() {
        let mut a = [[1.0, 2.0], [2.0, 4.0]];
        let mut b = [1.0, 2.0];
        assert!(!solve_in_place(&mut a, &mut b, 2));
    }
}
