//! Parsed numbers into integers, in one place. A float becomes a count (ticks, nanoseconds,
//! periods) only through [`saturating_u64`], whose every case is written down: negative or NaN
//! gives 0, past `u64::MAX` gives `u64::MAX`. The parsing modules deny clippy's cast lints, so a
//! bare `as` cannot creep back in where a wrapped number would be a wrong frame or a wrong time.

/// `x` rounded towards zero as a `u64`: 0 for NaN and anything ≤ 0, `u64::MAX` from 2⁶⁴ on.
/// Callers range-check what they parse first; this only keeps the conversion itself total.
pub fn saturating_u64(x: f64) -> u64 {
    if x.is_nan() || x <= 0.0 {
        0
    } else if x >= 18_446_744_073_709_551_615.0 {
        u64::MAX
    } else {
        // In range by the two checks above: the cast neither wraps nor loses the sign.
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let v = x as u64;
        v
    }
}

/// A whole number of ticks of `dt` \[s\] in `span` \[s\], rounded to the nearest.
pub fn ticks(span: f64, dt: f64) -> u64 {
    saturating_u64((span / dt).round())
}

/// Seconds to nanoseconds, rounded towards zero (0 for a negative time).
pub fn ns_of_s(s: f64) -> u64 {
    saturating_u64(s * 1e9)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_case_of_the_conversion() {
        assert_eq!(saturating_u64(f64::NAN), 0);
        assert_eq!(saturating_u64(-3.0), 0);
        assert_eq!(saturating_u64(2.9), 2);
        assert_eq!(saturating_u64(1e30), u64::MAX);
        assert_eq!(saturating_u64(f64::INFINITY), u64::MAX);
        assert_eq!(ticks(0.7, 1e-3), 700);
        assert_eq!(ns_of_s(1.5), 1_500_000_000);
    }
}
