//! The step's transcendental functions, deterministic and fast: plain IEEE 754 additions,
//! multiplications and a table, no platform library (glibc picks an FMA or SSE2 `exp()` at
//! run time) and no fused multiply-add (Rust never contracts `a * b + c`), so every x86-64 —
//! and any IEEE machine — gives the same bits, and a record verifies anywhere.
//!
//! Accurate to a few units in the last place, not correctly rounded: the model needs the
//! same bits everywhere, not the nearest double. Owns nothing else; no state, no I/O.

use std::f64::consts::LN_2;

/// Table entries per octave: 2^(j/64) for j = 0 … 63.
const N: usize = 64;

/// ln 2 / N in two parts (fdlibm's split of ln 2, over 64): the high part has 32 significant
/// bits, so k · HI is exact for any |k| < 2^21 (every k `exp` reaches is below 2^17), and the
/// low part carries ln 2 to 2^-85.
const LN2_N_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000) / N as f64;
const LN2_N_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76) / N as f64;

/// The 1.5 · 2^52 shift: x + SHIFT rounds x to an integer (ties to even) under the default
/// rounding mode, exactly for |x| < 2^51, and that integer is then the low bits of the sum.
const SHIFT: f64 = 6_755_399_441_055_744.0;

/// Rounds to the nearest integer (ties to even), as a float and as an integer: the integer is
/// read off the shifted sum's bits rather than converted (a saturating float-to-int
/// conversion costs a compare and a select on top of the conversion itself).
#[inline(always)]
fn round_even(x: f64) -> (f64, i64) {
    let shifted = x + SHIFT;
    // Both bit patterns are below 2^63: the difference is the integer, exactly.
    let k = shifted.to_bits() as i64 - SHIFT.to_bits() as i64;
    (shifted - SHIFT, k)
}

/// e^x by its Taylor series, for |x| ≤ 1: twenty-five terms leave less than 1e-25.
const fn exp_series(x: f64) -> f64 {
    let mut sum = 1.0;
    let mut term = 1.0;
    let mut n = 1;
    while n < 25 {
        term = term * x / n as f64;
        sum += term;
        n += 1;
    }
    sum
}

/// 2^(j/64), built at compile time from the series: the table is part of the binary, the
/// same on every machine.
const TABLE: [f64; N] = {
    let mut t = [0.0; N];
    let mut j = 0;
    while j < N {
        t[j] = exp_series(j as f64 * (LN_2 / N as f64));
        j += 1;
    }
    t
};

/// e^x. Below −708 (where e^x would be subnormal) it is 0; above 709.7 infinity; NaN stays
/// NaN.
#[inline]
pub fn exp(x: f64) -> f64 {
    if x.is_nan() {
        return x;
    }
    if x <= -708.0 {
        return 0.0;
    }
    if x > 709.7 {
        return f64::INFINITY;
    }
    // x = k · ln2/64 + r with |r| ≤ ln2/128; then e^x = 2^(k/64) · e^r.
    // |k| < 65 600.
    let (k, ki) = round_even(x * (N as f64 / LN_2));
    let r = (x - k * LN2_N_HI) - k * LN2_N_LO;
    // N is a power of two: the remainder is the low bits, the quotient a shift.
    let j = ki & (N as i64 - 1);
    let m = (ki - j) >> N.trailing_zeros();
    // e^r − 1 to degree 5: the rest is below r⁶/720 < 4e-17.
    let p = r + r * r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0))));
    #[expect(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        reason = "j = ki & 63 is in 0 … 63"
    )]
    let t = TABLE[j as usize];
    let y = t + t * p;
    // 2^m for m in −1022 … 1023: x > −708 and x ≤ 709.7 keep it there.
    #[expect(
        clippy::cast_sign_loss,
        reason = "m + 1023 is in 1 … 2046 by the bounds on x"
    )]
    let scale = f64::from_bits(((m + 1023) as u64) << 52);
    y * scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_agrees_with_libm_within_a_few_ulp_across_its_range() {
        let mut worst = 0.0f64;
        let mut x = -707.9;
        while x < 709.6 {
            let (a, b) = (exp(x), libm::exp(x));
            worst = worst.max(((a - b) / b).abs());
            x += 0.000_731;
        }
        // Small arguments, where the friction lives (−|s|/β of micrometres over millimetres).
        for i in 0..100_000 {
            let x = -(i as f64) * 1e-7;
            let (a, b) = (exp(x), libm::exp(x));
            worst = worst.max(((a - b) / b).abs());
        }
        assert!(worst < 4.0 * f64::EPSILON, "{worst:e}");
    }

    #[test]
    fn exp_at_the_edges() {
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-0.0), 1.0);
        assert_eq!(exp(-708.5), 0.0);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(800.0), f64::INFINITY);
        assert!(exp(f64::NAN).is_nan());
        let e = std::f64::consts::E;
        assert!(
            ((exp(1.0) - e) / e).abs() <= 2.0 * f64::EPSILON,
            "{}",
            exp(1.0)
        );
        assert!(exp(-707.9) > 0.0 && exp(709.6).is_finite());
    }

    #[test]
    fn the_table_is_two_to_the_j_over_64() {
        for (j, t) in TABLE.iter().enumerate() {
            let want = libm::exp2(j as f64 / 64.0);
            assert!(
                ((t - want) / want).abs() <= 2.0 * f64::EPSILON,
                "{j}: {t} {want}"
            );
        }
    }
}
