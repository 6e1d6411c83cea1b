//! Delay compensation for a model inside a closed loop: the displacement inputs predicted over
//! the loop's delay by polynomial extrapolation (Horiuchi, Inoue, Konno and Namita, "Real-time
//! hybrid experimental system with actuator delay compensation and its application to a
//! piping system with energy absorber", EESD 1999), so that the force the rig applies a delay
//! later answers the displacement it will then have, not the one it had.
//!
//! A [`Compensated`] model wraps any [`Model`]: it reads the measured inputs, predicts the
//! configured ones from their last `order + 1` samples, steps the inner model on the
//! predictions and writes the inner outputs followed by each prediction
//! (`predicted.<port>`) and whether a prediction was limited (`predicted.limited`). A record
//! of it therefore holds the measured inputs and the predicted ones, and replaying it steps
//! the same predictions bit for bit. The delay is a tunable (`compensation.delay_ms`), so an
//! estimator outside the model may adapt it while the test runs, each change an event of the
//! record.
//!
//! Owns the extrapolation and its limit. Must not know the loop, the clock or CAN: the delay
//! is counted in model steps.

use crate::{Direction, Model, Port, StepStatus, Tunable, TuneError, tune_range};

mod estimate;

pub use estimate::AdaptDef;
use estimate::DelayEstimator;

/// The highest extrapolation order (a cubic through the last four samples).
pub const MAX_ORDER: usize = 3;
/// The longest delay a compensator predicts over \[s\]: past it the extrapolation of a rig's
/// motion is a guess, not a prediction.
pub const MAX_DELAY_S: f64 = 0.05;

/// What a compensator is built from.
#[derive(Debug, Clone, PartialEq)]
pub struct CompensationDef {
    /// The inner model's input ports to predict (displacement commands), by name.
    pub ports: Vec<String>,
    /// The extrapolation's order, 1 (linear) … [`MAX_ORDER`].
    pub order: usize,
    /// The delay predicted over \[s\], 0 … [`MAX_DELAY_S`].
    pub delay_s: f64,
    /// The largest prediction, in each port's own unit (mm, mrad): a prediction further
    /// from the measured value is held at this distance and reported.
    pub max_lead: f64,
    /// Estimate the delay while the test runs from the force the rig measured (`None`: the
    /// configured delay, always). The configured delay is then the fallback, used until the
    /// estimate can be trusted and whenever it cannot.
    pub adapt: Option<AdaptDef>,
}

/// The adaptive part of a compensator: the estimator, and where its measurement comes from.
struct Adapt {
    est: DelayEstimator,
    /// The measured force: an input of the compensated model, after the inner model's.
    measured_in: usize,
    /// The inner model's output it measures.
    measured_out: usize,
}

/// Lagrange weights that extrapolate samples taken `ago[j]` steps ago (distinct, newest
/// first) to `s` ≥ 0 steps ahead.
fn weights_at(order: usize, s: f64, ago: &[f64; MAX_ORDER + 1]) -> [f64; MAX_ORDER + 1] {
    let mut w = [0.0; MAX_ORDER + 1];
    for (j, wj) in w.iter_mut().enumerate().take(order + 1) {
        let tj = -ago[j];
        let mut p = 1.0;
        for (m, am) in ago.iter().enumerate().take(order + 1) {
            if m != j {
                let tm = -am;
                p *= (s - tm) / (tj - tm);
            }
        }
        *wj = p;
    }
    w
}

/// Lagrange weights over samples at steps 0, −1, …, −`order`, to step `s` ≥ 0.
#[cfg(test)]
fn weights(order: usize, s: f64) -> [f64; MAX_ORDER + 1] {
    weights_at(order, s, &UNIFORM)
}

/// One predicted port's samples: the last distinct arrivals, newest first, and how many
/// steps ago each came. A value that repeats for one step is a frame that did not come (the
/// rig's and the loop's cycles drift against each other, so now and then a cycle reads no new
/// command and the next reads one a step further on), not a sample: extrapolating it as one
/// doubles the slope at the next and throws the prediction about by the whole lead. A value
/// that repeats a second step is the signal at rest, and a sample again.
#[derive(Debug, Clone, Copy)]
struct Track {
    x: [f64; MAX_ORDER + 1],
    ago: [f64; MAX_ORDER + 1],
    /// Samples held (saturating at `MAX_ORDER + 1`).
    n: usize,
    /// The newest value was read again once already.
    repeated: bool,
}

impl Track {
    const EMPTY: Self = Self {
        x: [0.0; MAX_ORDER + 1],
        ago: [0.0; MAX_ORDER + 1],
        n: 0,
        repeated: false,
    };

    /// This step's value.
    fn take(&mut self, v: f64) {
        for a in &mut self.ago {
            *a += 1.0;
        }
        if self.n > 0 && v.to_bits() == self.x[0].to_bits() && !self.repeated {
            self.repeated = true;
            return;
        }
        self.repeated = false;
        self.x.copy_within(0..MAX_ORDER, 1);
        self.ago.copy_within(0..MAX_ORDER, 1);
        (self.x[0], self.ago[0]) = (v, 0.0);
        self.n = (self.n + 1).min(MAX_ORDER + 1);
    }
}

/// A model whose displacement inputs are predicted over the loop's delay.
pub struct Compensated {
    inner: Box<dyn Model>,
    /// The inner model's input indices that are predicted.
    ports: Vec<usize>,
    order: usize,
    /// The model's step \[s\].
    dt: f64,
    delay_s: f64,
    max_lead: f64,
    /// Per predicted port its last samples (see [`Track`]).
    history: Vec<Track>,
    /// The inputs the inner model steps on.
    scratch: Vec<f64>,
    /// Inner outputs written here, then copied out ahead of the predictions.
    inner_out: Vec<f64>,
    inputs: Vec<Port>,
    outputs: Vec<Port>,
    /// The inner model's tunables: the delay comes after them.
    inner_tunables: usize,
    adapt: Option<Adapt>,
    /// The delay predicted over this step \[s\]: the estimate, or the configured one.
    used_delay_s: f64,
    /// The weights over samples one step apart for `used_delay_s`: every cycle's case on the
    /// in-process bus, and most on a real one, so they are computed when the delay changes,
    /// not every step.
    uniform_w: [f64; MAX_ORDER + 1],
}

/// Samples one step apart, the newest this step.
const UNIFORM: [f64; MAX_ORDER + 1] = [0.0, 1.0, 2.0, 3.0];

impl Compensated {
    /// Wraps `inner` with compensator `def`, refusing a port it does not have, an order or a
    /// delay out of range with the reason.
    pub fn new(inner: Box<dyn Model>, def: &CompensationDef) -> Result<Self, String> {
        if !(1..=MAX_ORDER).contains(&def.order) {
            return Err(format!("order {}: 1 … {MAX_ORDER}", def.order));
        }
        if !(def.delay_s.is_finite() && (0.0..=MAX_DELAY_S).contains(&def.delay_s)) {
            return Err(format!(
                "delay {} ms: 0 … {} ms",
                def.delay_s * 1e3,
                MAX_DELAY_S * 1e3
            ));
        }
        if !(def.max_lead.is_finite() && def.max_lead > 0.0) {
            return Err(format!("max lead {}: a finite number > 0", def.max_lead));
        }
        if def.ports.is_empty() {
            return Err("no port to predict".into());
        }
        let mut ports = Vec::new();
        for name in &def.ports {
            let i = inner.input_index(name).ok_or_else(|| {
                format!(
                    "`{name}` is not an input of the model (one of: {})",
                    inner.input_names().join(", ")
                )
            })?;
            if ports.contains(&i) {
                return Err(format!("`{name}` is named twice"));
            }
            ports.push(i);
        }
        let mut inputs = inner.inputs().to_vec();
        let mut outputs = inner.outputs().to_vec();
        let dt = inner.step_ns() as f64 * 1e-9;
        let adapt = match &def.adapt {
            None => None,
            Some(a) => Some(adapt_ports(inner.as_ref(), a, dt, &mut inputs)?),
        };
        for &i in &ports {
            let p = &inner.inputs()[i];
            outputs.push(Port {
                name: format!("predicted.{}", p.name),
                unit: p.unit,
                direction: Direction::Output,
                default: p.default,
                doc: "the input predicted over the compensated delay (what the model stepped on)",
            });
        }
        outputs.push(Port {
            name: "predicted.limited".into(),
            unit: "",
            direction: Direction::Output,
            default: 0.0,
            doc: "1 if a prediction was held at the largest lead this step",
        });
        if adapt.is_some() {
            adapt_outputs(&mut outputs);
        }
        let mut c = Self {
            scratch: inner.default_inputs(),
            inner_out: vec![0.0; inner.outputs().len()],
            inner_tunables: inner.tunables().len(),
            history: vec![Track::EMPTY; ports.len()],
            inner,
            ports,
            order: def.order,
            dt,
            delay_s: def.delay_s,
            max_lead: def.max_lead,
            inputs,
            outputs,
            adapt,
            used_delay_s: def.delay_s,
            uniform_w: [0.0; MAX_ORDER + 1],
        };
        c.use_delay(def.delay_s);
        Ok(c)
    }

    /// The delay to predict over this step: the estimate from the measured force where it can
    /// be trusted, else the configured one. Returns whether the estimate is used.
    fn adapt_delay(&mut self, input: &[f64]) -> bool {
        let Some(a) = self.adapt.as_mut() else {
            return false;
        };
        let est = a.est.update(input[a.measured_in]);
        let d = est.unwrap_or(self.delay_s);
        if d.to_bits() != self.used_delay_s.to_bits() {
            self.use_delay(d);
        }
        est.is_some()
    }

    /// Predicts over `delay_s` from this step on.
    fn use_delay(&mut self, delay_s: f64) {
        self.used_delay_s = delay_s;
        self.uniform_w = weights_at(self.order, delay_s / self.dt, &UNIFORM);
    }

    /// The model it wraps, as it is now.
    pub fn into_inner(self) -> Box<dyn Model> {
        self.inner
    }

    /// The prediction from a port's samples, `used_delay_s` ahead of this step, and whether
    /// it was limited.
    fn predict(&self, h: &Track) -> (f64, bool) {
        // Until the history is full the sample itself: a start from rest predicts nothing.
        if h.n <= self.order {
            return (h.x[0], false);
        }
        let w = if h.ago == UNIFORM {
            self.uniform_w
        } else {
            weights_at(self.order, self.used_delay_s / self.dt, &h.ago)
        };
        let mut p = 0.0;
        for (w, x) in w.iter().zip(&h.x).take(self.order + 1) {
            p += w * x;
        }
        let lead = p - h.x[0];
        if lead.abs() > self.max_lead {
            (h.x[0] + self.max_lead.copysign(lead), true)
        } else {
            (p, false)
        }
    }
}

impl Model for Compensated {
    fn inputs(&self) -> &[Port] {
        &self.inputs
    }

    fn outputs(&self) -> &[Port] {
        &self.outputs
    }

    fn step(&mut self, input: &[f64], output: &mut [f64]) -> StepStatus {
        if input.len() != self.inputs.len() || output.len() != self.outputs.len() {
            return StepStatus {
                invalid_input: true,
                ..StepStatus::default()
            };
        }
        let adapted = self.adapt_delay(input);
        let n_in = self.scratch.len();
        self.scratch.copy_from_slice(&input[..n_in]);
        let n_inner = self.inner_out.len();
        let mut limited = false;
        for k in 0..self.ports.len() {
            self.history[k].take(input[self.ports[k]]);
            let (p, l) = self.predict(&self.history[k]);
            limited |= l;
            self.scratch[self.ports[k]] = p;
            output[n_inner + k] = p;
        }
        output[n_inner + self.ports.len()] = if limited { 1.0 } else { 0.0 };
        let st = self.inner.step(&self.scratch, &mut self.inner_out);
        output[..n_inner].copy_from_slice(&self.inner_out);
        if let Some(a) = self.adapt.as_mut() {
            a.est.sent(self.inner_out[a.measured_out]);
            let at = n_inner + self.ports.len() + 1;
            output[at] = self.used_delay_s * 1e3;
            output[at + 1] = if adapted { 1.0 } else { 0.0 };
        }
        st
    }

    fn reset(&mut self) {
        self.inner.reset();
        if let Some(a) = self.adapt.as_mut() {
            a.est.reset();
        }
        self.use_delay(self.delay_s);
        self.history.fill(Track::EMPTY);
    }

    fn step_ns(&self) -> u64 {
        self.inner.step_ns()
    }

    fn tunables(&self) -> Vec<Tunable> {
        let mut t = self.inner.tunables();
        t.push(Tunable {
            name: "compensation.delay_ms".into(),
            unit: "ms",
            min: 0.0,
            max: MAX_DELAY_S * 1e3,
            value: self.delay_s * 1e3,
            doc: "the delay the displacement inputs are predicted over",
        });
        t
    }

    fn set_tunable(&mut self, index: usize, value: f64) -> Result<f64, TuneError> {
        if index < self.inner_tunables {
            return self.inner.set_tunable(index, value);
        }
        if index > self.inner_tunables {
            return Err(TuneError::Unknown);
        }
        let v = tune_range(value, 0.0, MAX_DELAY_S * 1e3)?;
        let old = self.delay_s * 1e3;
        self.delay_s = v * 1e-3;
        // Adaptive: the configured delay is the fallback; the next step chooses.
        if self.adapt.is_none() {
            self.use_delay(self.delay_s);
        }
        Ok(old)
    }
}

/// An adaptive compensator's input: the measured force after the inner model's inputs
/// (`measured.<port>`); and its estimator.
fn adapt_ports(
    inner: &dyn Model,
    a: &AdaptDef,
    dt: f64,
    inputs: &mut Vec<Port>,
) -> Result<Adapt, String> {
    let measured_out = inner.output_index(&a.measured).ok_or_else(|| {
        format!(
            "`{}` is not an output of the model (one of: {})",
            a.measured,
            inner.output_names().join(", ")
        )
    })?;
    let unit = inner.outputs()[measured_out].unit;
    inputs.push(Port {
        name: format!("measured.{}", a.measured),
        unit,
        direction: Direction::Input,
        default: 0.0,
        doc: "the rig's measurement of the force the model sent (its load cell), for the delay estimate",
    });
    Ok(Adapt {
        est: DelayEstimator::new(dt, a)?,
        measured_in: inputs.len() - 1,
        measured_out,
    })
}

/// The adaptive outputs, after the predictions: the delay used (`compensation.delay_ms`) and
/// whether it is the estimate (`compensation.adapted`).
fn adapt_outputs(outputs: &mut Vec<Port>) {
    outputs.push(Port {
        name: "compensation.delay_ms".into(),
        unit: "ms",
        direction: Direction::Output,
        default: 0.0,
        doc: "the delay predicted over this step: the estimate, or the configured one",
    });
    outputs.push(Port {
        name: "compensation.adapted".into(),
        unit: "",
        direction: Direction::Output,
        default: 0.0,
        doc: "1 while the delay is the estimate from the measured force, 0 on the configured one",
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_weights_extrapolate_a_polynomial_of_their_order_exactly() {
        // p(t) = 2 + 3t − t² + 0.5t³ sampled at 0, −1, −2, −3, extrapolated to s.
        let p = |t: f64| 2.0 + 3.0 * t - t * t + 0.5 * t * t * t;
        for s in [0.0, 0.5, 1.0, 3.0, 7.25] {
            let w = weights(3, s);
            let got: f64 = (0..4).map(|j| w[j] * p(-(j as f64))).sum();
            assert!(
                (got - p(s)).abs() < 1e-9 * p(s).abs().max(1.0),
                "s {s}: {got}"
            );
        }
        // Order 1 is the line through the last two samples: 1 + s and −s.
        assert_eq!(weights(1, 2.0)[..2], [3.0, -2.0]);
        // A zero delay predicts the sample itself.
        assert_eq!(weights(2, 0.0)[..3], [1.0, 0.0, 0.0]);
    }

    /// The rig samples a ramp every step; the loop's cycles drift against the rig's, so one
    /// cycle reads the same command again and the next one a step further on. Each cycle's
    /// prediction is still the ramp's value a delay ahead of it.
    #[test]
    fn a_frame_that_did_not_come_is_not_a_sample() {
        let mut t = Track::EMPTY;
        let ramp = |k: f64| 0.5 * k;
        // Cycle 4 reads cycle 3's command again; cycle 5 reads the rig's sample 5.
        for (cycle, read) in [
            (0, 0.0),
            (1, 1.0),
            (2, 2.0),
            (3, 3.0),
            (4, 3.0),
            (5, 5.0),
            (6, 6.0),
        ] {
            t.take(ramp(read));
            if cycle < 2 {
                continue;
            }
            let w = weights_at(1, 3.0, &t.ago);
            let p = w[0] * t.x[0] + w[1] * t.x[1];
            assert!(
                (p - ramp(f64::from(cycle) + 3.0)).abs() < 1e-12,
                "cycle {cycle}: {p}"
            );
        }
        // At rest, a value read a second time is a sample again: the prediction stays put.
        let mut t = Track::EMPTY;
        for _ in 0..6 {
            t.take(2.0);
        }
        assert_eq!((t.n, t.x[0], t.x[1]), (3, 2.0, 2.0));
    }
}
