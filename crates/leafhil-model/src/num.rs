//! Parsed numbers into integers, in one place. A float becomes a count (ticks, nanoseconds,
//! periods) only through [`saturating_u64`], whose every case is written down: negative or NaN
//! gives 0, past `u64::MAX` gives `u64::MAX` — the same as Rust's own float-to-integer `as`, so a
//! call in place of one keeps its bits. The workspace denies clippy's cast lints, so a bare `as`
//! cannot creep back in where a wrapped number would be a wrong frame or a wrong time; where a
//! narrowing cast is proven in range it says why in an `expect`.

/// `x` rounded towards zero as a `u64`: 0 for NaN and anything ≤ 0, `u64::MAX` from 2⁶⁴ on.
/// Callers range-check what they parse first; this only keeps the conversion itself total.
pub fn saturating_u64(x: f64) -> u64 {
    if x.is_nan() || x <= 0.0 {
        0
    } else if x >= 18_446_744_073_709_551_615.0 {
        u64::MAX
    } else {
        #[expect(
            clippy::cast_possible_truncation,
            clippy::cast_sign_loss,
            reason = "in range by the two checks above: the cast neither wraps nor loses the sign"
        )]
        let v = x as u64;
        v
    }
}

/// `x` rounded towards zero as a `usize`, saturating as [`saturating_u64`] does.
pub fn saturating_usize(x: f64) -> usize {
    usize::try_from(saturating_u64(x)).unwrap_or(usize::MAX)
}

/// `x` rounded towards zero as a `u32`, saturating as [`saturating_u64`] does.
pub fn saturating_u32(x: f64) -> u32 {
    u32::try_from(saturating_u64(x)).unwrap_or(u32::MAX)
}

/// `n` as a `u32`, `u32::MAX` past it: a count that a format stores in 32 bits.
pub fn clamp_u32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

/// A `timespec`'s seconds and nanoseconds as nanoseconds, saturating; a negative part is 0
/// (a monotonic or a receive time is never negative; a wrapped one would be a wrong time).
pub fn ns_of_timespec(sec: i64, nsec: i64) -> u64 {
    let s = u64::try_from(sec).unwrap_or(0);
    let n = u64::try_from(nsec).unwrap_or(0);
    s.saturating_mul(1_000_000_000).saturating_add(n)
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
        assert_eq!(saturating_u32(5e9), u32::MAX);
        assert_eq!(saturating_usize(-1.0), 0);
        assert_eq!(clamp_u32(usize::MAX), u32::MAX);
        assert_eq!(ns_of_timespec(2, 5), 2_000_000_005);
        assert_eq!(ns_of_timespec(-1, -1), 0);
        assert_eq!(ns_of_timespec(i64::MAX, 0), u64::MAX);
        for x in [f64::NAN, -1.0, 0.5, 7.9, 1e19, 1e30, f64::INFINITY] {
            // The same bits as Rust's own saturating cast, which a call replaces.
            #[expect(
                clippy::cast_possible_truncation,
                clippy::cast_sign_loss,
                reason = "the reference"
            )]
            let want = x as u64;
            assert_eq!(saturating_u64(x), want, "{x}");
        }
    }
}
