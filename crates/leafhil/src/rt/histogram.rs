//! A fixed-bucket histogram of durations at 1 µs resolution up to 20 ms (plus an overflow
//! bucket), allocated once, O(1) per sample: the loop's own exact timing record.

use serde::Serialize;

const BUCKETS: usize = 20_000;
/// The top of the histogram's range \[µs\].
pub(crate) const RANGE_US: f64 = BUCKETS as f64;

/// A quantile for a person: "> 20 ms" past the range.
pub fn show_us(v: f64) -> String {
    if v >= RANGE_US {
        "> 20 ms".into()
    } else {
        format!("{v:.1}")
    }
}

/// Durations in 1 µs buckets to 20 ms, an overflow count, the exact minimum and maximum.
#[derive(Clone)]
pub struct Histogram {
    counts: Vec<u32>,
    overflow: u64,
    n: u64,
    min_ns: u64,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

/// Percentiles of a histogram \[µs\].
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Summary {
    /// Samples.
    pub count: u64,
    /// Smallest sample \[µs\] (exact).
    pub min_us: f64,
    /// Median \[µs\] (bucket upper edge).
    pub p50_us: f64,
    /// 90th percentile \[µs\].
    pub p90_us: f64,
    /// 99th percentile \[µs\].
    pub p99_us: f64,
    /// 99.9th percentile \[µs\].
    pub p999_us: f64,
    /// Largest sample \[µs\] (exact).
    pub max_us: f64,
    /// Samples beyond the 20 ms range; a quantile among them reads as 20 000 µs and prints
    /// as "> 20 ms".
    pub over_range: u64,
}

impl Histogram {
    /// An empty histogram (its 20 000 buckets allocated here, never in the loop).
    pub fn new() -> Self {
        Self {
            counts: vec![0; BUCKETS],
            overflow: 0,
            n: 0,
            min_ns: u64::MAX,
            max_ns: 0,
        }
    }

    /// Counts one duration `ns` \[ns\]; O(1), no allocation.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        let b = (ns / 1000) as usize;
        match self.counts.get_mut(b) {
            Some(c) => *c = c.saturating_add(1),
            None => self.overflow += 1,
        }
        self.n += 1;
        self.min_ns = self.min_ns.min(ns);
        self.max_ns = self.max_ns.max(ns);
    }

    /// Copies the first `out.len()` 1 µs buckets into `out` (no allocation: the live tap
    /// calls it in the loop) and returns how many samples lie beyond them.
    pub(crate) fn copy_head(&self, out: &mut [u32]) -> u64 {
        let n = out.len().min(self.counts.len());
        out[..n].copy_from_slice(&self.counts[..n]);
        let within: u64 = out[..n].iter().map(|&c| u64::from(c)).sum();
        self.n - within
    }

    /// The value at quantile `q` \[µs\]: the upper edge of the bucket it falls in.
    pub(crate) fn quantile_us(&self, q: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let rank = crate::num::saturating_u64((q * self.n as f64).ceil()).clamp(1, self.n);
        let mut acc = 0u64;
        for (i, c) in self.counts.iter().enumerate() {
            acc += *c as u64;
            if acc >= rank {
                return ((i + 1) as f64).min(self.max_ns as f64 / 1000.0);
            }
        }
        // In the overflow bucket: all that is known is "beyond the range".
        RANGE_US
    }

    /// Count, extremes and the percentiles.
    pub fn summary(&self) -> Summary {
        if self.n == 0 {
            return Summary::default();
        }
        Summary {
            count: self.n,
            min_us: self.min_ns as f64 / 1000.0,
            p50_us: self.quantile_us(0.5),
            p90_us: self.quantile_us(0.9),
            p99_us: self.quantile_us(0.99),
            p999_us: self.quantile_us(0.999),
            max_us: self.max_ns as f64 / 1000.0,
            over_range: self.overflow,
        }
    }

    /// Non-empty buckets as (upper edge \[µs\], count), for plots and the full JSON.
    pub fn buckets(&self) -> Vec<(u32, u32)> {
        self.counts
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(i, c)| (crate::num::clamp_u32(i + 1), *c))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_known_distribution() {
        let mut h = Histogram::new();
        for us in 1..=1000u64 {
            h.record(us * 1000 - 500);
        }
        let s = h.summary();
        assert_eq!(s.count, 1000);
        assert_eq!(s.p50_us, 500.0);
        assert_eq!(s.p99_us, 990.0);
        assert_eq!(s.max_us, 999.5);
        h.record(1_000_000_000);
        assert_eq!(h.summary().max_us, 1e6);
        // Past the range, quantiles say so instead of reading as the maximum.
        let mut o = Histogram::new();
        for _ in 0..10 {
            o.record(30_000_000);
        }
        o.record(1_000);
        let s = o.summary();
        assert_eq!((s.p50_us, s.over_range), (RANGE_US, 10));
        assert_eq!(show_us(s.p50_us), "> 20 ms");
        assert_eq!(s.max_us, 30_000.0);
    }
}
