//! Piecewise-linear characteristic curves (S-bump force, Coulomb friction, damper force).
//!
//! Owns interpolation with linear extrapolation past both ends, the way the UMTRI splines of
//! seed 004 are extended. Construction validates (finite, strictly increasing abscissae) so a
//! lookup can never fail; lookups do not allocate.

use super::ModelError;

/// A strictly monotonic piecewise-linear table `y(x)`, extrapolated linearly beyond its ends.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    x: Vec<f64>,
    y: Vec<f64>,
    /// Each segment's slope, divided once here rather than in every lookup (the same
    /// division, so the same bits).
    k: Vec<f64>,
}

impl Table {
    /// Builds a table; `what` names the table in an error (for example `friction.coulomb`).
    pub fn new(what: &str, x: Vec<f64>, y: Vec<f64>) -> Result<Self, ModelError> {
        if x.len() != y.len() {
            return Err(ModelError::Table {
                what: what.to_string(),
                reason: format!("{} abscissae but {} values", x.len(), y.len()),
            });
        }
        if x.len() < 2 {
            return Err(ModelError::Table {
                what: what.to_string(),
                reason: "needs at least two points".to_string(),
            });
        }
        for (i, (xi, yi)) in x.iter().zip(&y).enumerate() {
            if !xi.is_finite() || !yi.is_finite() {
                return Err(ModelError::Table {
                    what: what.to_string(),
                    reason: format!("point {i} is not finite ({xi}, {yi})"),
                });
            }
        }
        for i in 1..x.len() {
            if x[i] <= x[i - 1] {
                return Err(ModelError::Table {
                    what: what.to_string(),
                    reason: format!(
                        "abscissae must increase strictly: point {} ({}) <= point {} ({})",
                        i,
                        x[i],
                        i - 1,
                        x[i - 1]
                    ),
                });
            }
        }
        Ok(Self::with_slopes(x, y))
    }

    fn with_slopes(x: Vec<f64>, y: Vec<f64>) -> Self {
        let k = x
            .windows(2)
            .zip(y.windows(2))
            .map(|(x, y)| (y[1] - y[0]) / (x[1] - x[0]))
            .collect();
        Self { x, y, k }
    }

    /// A straight line through the origin with slope `k`, for a constant characteristic.
    pub fn linear(k: f64) -> Self {
        Self::with_slopes(vec![0.0, 1.0], vec![0.0, k])
    }

    /// A constant characteristic.
    pub fn constant(c: f64) -> Self {
        Self::with_slopes(vec![0.0, 1.0], vec![c, c])
    }

    /// Value and slope at `x`.
    #[inline]
    pub fn eval(&self, x: f64) -> (f64, f64) {
        let n = self.x.len();
        // The segment is the number of inner breakpoints at or below x, found by bisection
        // (`partition_point`: no equal-or-not branch), in the total order so that −0.0 sits
        // left of a breakpoint at +0.0. A straight line (a constant rate, the common case)
        // has one segment to look in.
        let inner = self.x.get(1..n.saturating_sub(1)).unwrap_or(&[]);
        let i = inner.partition_point(|p| p.total_cmp(&x).is_le());
        let (Some(&x0), Some(&y0), Some(&k)) = (self.x.get(i), self.y.get(i), self.k.get(i)) else {
            return (0.0, 0.0); // unreachable: construction keeps n ≥ 2
        };
        (y0 + k * (x - x0), k)
    }

    /// `true` if the values never decrease (a physical force-penetration curve).
    pub fn is_nondecreasing(&self) -> bool {
        self.y.windows(2).all(|w| w[1] >= w[0])
    }

    /// The breakpoints.
    pub fn xs(&self) -> &[f64] {
        &self.x
    }

    /// The values at the breakpoints.
    pub fn ys(&self) -> &[f64] {
        &self.y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picks_the_segment_a_binary_search_over_every_point_picks() {
        // The lookup as it was written first: a segment's value and slope at its left
        // breakpoint, the last segment at the last point, −0.0 left of +0.0.
        fn by_search(t: &Table, x: f64) -> (f64, f64) {
            let n = t.x.len();
            let i = match t.x.binary_search_by(|p| p.total_cmp(&x)) {
                Ok(i) => i.min(n - 2),
                Err(0) => 0,
                Err(i) => (i - 1).min(n - 2),
            };
            (t.y[i] + t.k[i] * (x - t.x[i]), t.k[i])
        }
        let tables = [
            Table::new("t", vec![-0.5, 0.0, 0.5], vec![-6000.0, 0.0, 9000.0]).unwrap(),
            Table::new(
                "t",
                vec![0.0, 1.0, 3.0, 4.0, 7.0],
                vec![0.0, 2.0, 3.0, 8.0, 8.5],
            )
            .unwrap(),
            Table::linear(3.0),
        ];
        for t in &tables {
            let mut xs = vec![-0.0, 0.0, -100.0, 100.0, f64::MIN, f64::MAX];
            for w in t.x.windows(2) {
                xs.extend([
                    w[0],
                    w[1],
                    0.5 * (w[0] + w[1]),
                    w[0].next_up(),
                    w[1].next_down(),
                ]);
            }
            for x in xs {
                let (a, b) = (t.eval(x), by_search(t, x));
                assert_eq!(
                    (a.0.to_bits(), a.1.to_bits()),
                    (b.0.to_bits(), b.1.to_bits()),
                    "{x}"
                );
            }
        }
    }

    #[test]
    fn interpolates_and_extrapolates_linearly() {
        let t = Table::new("t", vec![0.0, 1.0, 3.0], vec![0.0, 2.0, 3.0]).unwrap();
        assert_eq!(t.eval(0.5), (1.0, 2.0));
        assert_eq!(t.eval(2.0), (2.5, 0.5));
        assert_eq!(t.eval(5.0), (4.0, 0.5));
        assert_eq!(t.eval(-1.0), (-2.0, 2.0));
        assert_eq!(t.eval(1.0).0, 2.0);
    }

    #[test]
    fn rejects_non_monotonic_abscissae() {
        let e = Table::new("damper", vec![0.0, 2.0, 1.0], vec![0.0, 1.0, 2.0]).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("damper") && msg.contains("increase"), "{msg}");
    }

    #[test]
    fn rejects_nan_and_length_mismatch() {
        assert!(Table::new("t", vec![0.0, f64::NAN], vec![0.0, 1.0]).is_err());
        assert!(Table::new("t", vec![0.0, 1.0], vec![0.0]).is_err());
    }
}
