//! The loop's delay estimated while the test runs, from the force the rig measured: the lag at
//! which the measured force best matches the force the model sent that many steps before
//! (exponentially weighted squared error per candidate lag, the minimum refined between steps
//! by a parabola). A rig's load cell reports the force its actuator applies; the displacement
//! measured at the same instant travels back in the same frame, so that lag is the loop's
//! delay from a measurement to the force that answers it, the actuator's own lag included — the
//! one thing the bus's timing cannot see.
//!
//! Owns the estimate and when to trust it; must not know the loop, the clock or CAN. Every
//! operation is IEEE arithmetic (the weight is `detmath::exp`), so a record replays it bit for
//! bit.

use super::MAX_DELAY_S;

/// What an adaptive compensator estimates its delay from.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptDef {
    /// The model's output whose measured value the rig sends back (`z.fz_n`); the
    /// compensated model takes the measurement as the input `measured.<port>`.
    pub measured: String,
    /// The estimate's memory, the time constant of its exponential weighting \[s\], 0.05 … 60.
    pub window_s: f64,
    /// The measurement's own lag (a load cell's filter, a reading that averages over the
    /// rig's cycle), taken off the estimate \[s\], 0 … [`MAX_DELAY_S`].
    pub cell_lag_s: f64,
    /// The share of the measured force's variance the delayed force must explain for the
    /// estimate to be used, 0.5 … 1 (below it, the configured delay is).
    pub min_fit: f64,
    /// The largest delay the estimate may give \[s\], ≤ [`MAX_DELAY_S`]; beyond it the
    /// configured delay is used.
    pub max_delay_s: f64,
    /// The least standard deviation of the measured force, in the port's unit, for the
    /// estimate to be used: a rig at rest says nothing of its delay.
    pub min_std: f64,
    /// How long the last trusted estimate is held while the estimate cannot be trusted (a
    /// stretch of jitter, a pause in the motion) before the configured delay is used again
    /// \[s\], 0 … 60.
    pub hold_s: f64,
}

/// The estimator's state: a ring of the values sent, and per lag its weighted error.
#[derive(Debug, Clone)]
pub(crate) struct DelayEstimator {
    /// The last `lags` values sent, the newest at `head − 1`.
    sent: Vec<f64>,
    head: usize,
    /// Sent values in the ring (saturating at its length).
    filled: usize,
    /// Weighted mean squared error of the measurement against the value sent `L` steps
    /// before, at index `L − 1`.
    err: Vec<f64>,
    /// Weighted mean and variance of the measurement.
    mean: f64,
    var: f64,
    /// Measurements taken (for the warm-up: one window).
    taken: u64,
    /// A measurement other than the input's default (0) has come.
    started: bool,
    warmup: u64,
    /// The weight of the past, exp(−dt / window).
    lambda: f64,
    dt: f64,
    cell_lag_s: f64,
    min_fit: f64,
    max_delay_s: f64,
    min_var: f64,
    /// The last trusted estimate \[s\] and the measurements taken since.
    last: Option<(f64, u64)>,
    hold: u64,
}

impl DelayEstimator {
    /// An estimator for a model stepped every `dt` \[s\], its definition checked.
    pub(crate) fn new(dt: f64, def: &AdaptDef) -> Result<Self, String> {
        let within = |v: f64, lo: f64, hi: f64| v.is_finite() && (lo..=hi).contains(&v);
        if !within(def.window_s, 0.05, 60.0) {
            return Err(format!("window {} s: 0.05 … 60 s", def.window_s));
        }
        if !within(def.cell_lag_s, 0.0, MAX_DELAY_S) {
            return Err(format!(
                "measurement lag {} ms: 0 … {} ms",
                def.cell_lag_s * 1e3,
                MAX_DELAY_S * 1e3
            ));
        }
        if !within(def.min_fit, 0.5, 1.0) {
            return Err(format!("least fit {}: 0.5 … 1", def.min_fit));
        }
        if !(within(def.max_delay_s, 0.0, MAX_DELAY_S) && def.max_delay_s > 0.0) {
            return Err(format!(
                "largest delay {} ms: > 0, at most {} ms",
                def.max_delay_s * 1e3,
                MAX_DELAY_S * 1e3
            ));
        }
        if !(def.min_std.is_finite() && def.min_std >= 0.0) {
            return Err(format!("least standard deviation {}: ≥ 0", def.min_std));
        }
        if !within(def.hold_s, 0.0, 60.0) {
            return Err(format!("hold {} s: 0 … 60 s", def.hold_s));
        }
        // Lags up to the largest delay plus the measurement's own, and one beyond for the
        // parabola.
        let lags =
            crate::num::saturating_usize(((def.max_delay_s + def.cell_lag_s) / dt).ceil()) + 2;
        Ok(Self {
            sent: vec![0.0; lags],
            head: 0,
            filled: 0,
            err: vec![0.0; lags],
            mean: 0.0,
            var: 0.0,
            taken: 0,
            started: false,
            warmup: crate::num::saturating_u64((def.window_s / dt).ceil()),
            lambda: crate::detmath::exp(-dt / def.window_s),
            dt,
            cell_lag_s: def.cell_lag_s,
            min_fit: def.min_fit,
            max_delay_s: def.max_delay_s,
            min_var: def.min_std * def.min_std,
            last: None,
            hold: crate::num::saturating_u64((def.hold_s / dt).round()),
        })
    }

    /// Back to its state at construction.
    pub(crate) fn reset(&mut self) {
        self.sent.fill(0.0);
        self.err.fill(0.0);
        (self.head, self.filled, self.taken) = (0, 0, 0);
        self.started = false;
        self.last = None;
        (self.mean, self.var) = (0.0, 0.0);
    }

    /// The value the model sent this step (after its step).
    pub(crate) fn sent(&mut self, v: f64) {
        let n = self.sent.len();
        self.sent[self.head] = v;
        self.head = (self.head + 1) % n;
        self.filled = (self.filled + 1).min(n);
    }

    /// Takes this step's measurement (a non-finite one — no frame yet — is skipped) and
    /// returns the delay estimate \[s\] where it is to be trusted: after a window's warm-up,
    /// with the measurement moving, the best lag explaining `min_fit` of its variance, and
    /// the delay within the largest.
    pub(crate) fn update(&mut self, measured: f64) -> Option<f64> {
        // Until the rig's first measurement the input holds its default, 0: a loop that
        // starts before the rig does must not read that as a force.
        self.started |= measured != 0.0;
        if self.started && measured.is_finite() && self.filled == self.sent.len() {
            let (l, n) = (self.lambda, self.sent.len());
            for lag in 1..=n {
                let x = self.sent[(self.head + n - lag) % n];
                let e = measured - x;
                self.err[lag - 1] = l * self.err[lag - 1] + (1.0 - l) * e * e;
            }
            // The first measurement is the mean's start: a start from 0 would read as motion.
            if self.taken == 0 {
                self.mean = measured;
            }
            self.mean = l * self.mean + (1.0 - l) * measured;
            let d = measured - self.mean;
            self.var = l * self.var + (1.0 - l) * d * d;
            self.taken += 1;
        }
        match self.estimate() {
            Some(d) => {
                self.last = Some((d, 0));
                Some(d)
            }
            // Untrusted: the last trusted estimate while it is fresh enough.
            None => {
                let (d, age) = self.last?;
                let age = age + 1;
                self.last = (age <= self.hold).then_some((d, age));
                self.last.map(|(d, _)| d)
            }
        }
    }

    /// The trusted estimate from the errors as they stand.
    fn estimate(&self) -> Option<f64> {
        if self.taken < self.warmup || self.var < self.min_var || self.var <= 0.0 {
            return None;
        }
        let (mut best, mut k) = (f64::INFINITY, 0);
        for (i, &e) in self.err.iter().enumerate() {
            if e < best {
                (best, k) = (e, i);
            }
        }
        // The delayed force must explain the measurement, and one lag must do so better than
        // the others do on average: a flat error over the lags says nothing of the delay.
        let mean_err = self.err.iter().sum::<f64>() / self.err.len() as f64;
        if best > (1.0 - self.min_fit) * self.var || best > 0.5 * mean_err {
            return None;
        }
        // Between steps: the vertex of the parabola through the minimum and its neighbours.
        let frac = match (k.checked_sub(1), self.err.get(k + 1)) {
            (Some(a), Some(&c)) => {
                let (a, b) = (self.err[a], best);
                let curv = a - 2.0 * b + c;
                if curv > 0.0 {
                    (0.5 * (a - c) / curv).clamp(-0.5, 0.5)
                } else {
                    0.0
                }
            }
            _ => 0.0,
        };
        let lag = (k + 1) as f64 + frac;
        let delay = lag * self.dt - self.cell_lag_s;
        (0.0..=self.max_delay_s).contains(&delay).then_some(delay)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn def() -> AdaptDef {
        AdaptDef {
            measured: "z.fz_n".into(),
            window_s: 0.2,
            cell_lag_s: 0.0,
            min_fit: 0.9,
            max_delay_s: 0.02,
            min_std: 1.0,
            hold_s: 0.0,
        }
    }

    /// A sine measured 4.3 steps late is found 4.3 steps late; at rest (or on a constant), no
    /// delay is.
    #[test]
    fn a_delayed_sine_gives_its_delay_and_a_rig_at_rest_none() {
        let dt = 1e-3;
        let mut e = DelayEstimator::new(dt, &def()).unwrap();
        let f = |t: f64| 1000.0 * (2.0 * std::f64::consts::PI * 7.0 * t).sin();
        let mut got = None;
        for k in 0..2000 {
            let t = k as f64 * dt;
            got = e.update(f(t - 4.3e-3));
            e.sent(f(t));
        }
        let d = got.expect("trusted");
        assert!((d - 4.3e-3).abs() < 0.05e-3, "{d}");
        let mut still = DelayEstimator::new(dt, &def()).unwrap();
        for _ in 0..2000 {
            assert_eq!(still.update(5.0), None);
            still.sent(5.0);
        }
    }

    /// Before the rig's first measurement the input is 0: seconds of it, then the rig, and the
    /// delay is found within a window of the rig's start, not after the zeros have faded.
    #[test]
    fn the_zeros_before_the_rig_starts_are_not_measurements() {
        let dt = 1e-3;
        let mut e = DelayEstimator::new(dt, &def()).unwrap();
        let f = |t: f64| 50_000.0 + 5000.0 * (2.0 * std::f64::consts::PI * 7.0 * t).sin();
        for k in 0..3000 {
            assert_eq!(e.update(0.0), None);
            e.sent(f(k as f64 * dt));
        }
        let mut first = None;
        for k in 3000..4000 {
            let t = k as f64 * dt;
            if e.update(f(t - 3e-3)).is_some() && first.is_none() {
                first = Some(k - 3000);
            }
            e.sent(f(t));
        }
        let first = first.expect("trusted");
        assert!(first <= 250, "trusted {first} steps after the rig started");
    }

    /// A measurement unlike anything sent (noise alone) is not trusted.
    #[test]
    fn a_measurement_that_the_sent_force_does_not_explain_is_not_trusted() {
        let mut e = DelayEstimator::new(1e-3, &def()).unwrap();
        let mut x = 0x1234_5678_u64;
        for k in 0..3000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let noise = (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            assert_eq!(e.update(1000.0 * noise), None, "step {k}");
            e.sent((k as f64 * 0.01).sin() * 1000.0);
        }
    }
}
