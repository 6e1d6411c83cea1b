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

/// Lagrange weights that extrapolate samples at steps 0, −1, …, −`order` to step `s` ≥ 0.
fn weights(order: usize, s: f64) -> [f64; MAX_ORDER + 1] {
    let mut w = [0.0; MAX_ORDER + 1];
    for (j, wj) in w.iter_mut().enumerate().take(order + 1) {
        let tj = -(j as f64);
        let mut p = 1.0;
        for m in 0..=order {
            if m != j {
                let tm = -(m as f64);
                p *= (s - tm) / (tj - tm);
            }
        }
        *wj = p;
    }
    w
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
    /// Extrapolation weights over the newest sample first.
    w: [f64; MAX_ORDER + 1],
    /// Per predicted port its last samples, newest first.
    history: Vec<[f64; MAX_ORDER + 1]>,
    /// Samples seen since the start (saturating at `order + 1`).
    seen: usize,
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
}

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
            history: vec![[0.0; MAX_ORDER + 1]; ports.len()],
            inner,
            ports,
            order: def.order,
            dt,
            delay_s: def.delay_s,
            max_lead: def.max_lead,
            w: [0.0; MAX_ORDER + 1],
            seen: 0,
            inputs,
            outputs,
            adapt,
            used_delay_s: def.delay_s,
        };
        c.w = weights(c.order, c.delay_s / c.dt);
        Ok(c)
    }

    /// The delay to predict over this step: the estimate from the measured force where it can
    /// be trusted, else the configured one; the weights follow it. Returns whether the
    /// estimate is used.
    fn adapt_delay(&mut self, input: &[f64]) -> bool {
        let Some(a) = self.adapt.as_mut() else {
            return false;
        };
        let est = a.est.update(input[a.measured_in]);
        let d = est.unwrap_or(self.delay_s);
        if d.to_bits() != self.used_delay_s.to_bits() {
            self.used_delay_s = d;
            self.w = weights(self.order, d / self.dt);
        }
        est.is_some()
    }

    /// The model it wraps, as it is now.
    pub fn into_inner(self) -> Box<dyn Model> {
        self.inner
    }

    /// The prediction from a port's history `h` (newest first), and whether it was limited.
    fn predict(&self, h: &[f64; MAX_ORDER + 1]) -> (f64, bool) {
        // Until the history is full the sample itself: a start from rest predicts nothing.
        if self.seen <= self.order {
            return (h[0], false);
        }
        let mut p = 0.0;
        for (w, x) in self.w.iter().zip(h).take(self.order + 1) {
            p += w * x;
        }
        let lead = p - h[0];
        if lead.abs() > self.max_lead {
            (h[0] + self.max_lead.copysign(lead), true)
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
        self.seen = (self.seen + 1).min(self.order + 1);
        let n_in = self.scratch.len();
        self.scratch.copy_from_slice(&input[..n_in]);
        let n_inner = self.inner_out.len();
        let mut limited = false;
        for k in 0..self.ports.len() {
            let x = input[self.ports[k]];
            let h = &mut self.history[k];
            h.copy_within(0..MAX_ORDER, 1);
            h[0] = x;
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
        self.seen = 0;
        if let Some(a) = self.adapt.as_mut() {
            a.est.reset();
        }
        self.used_delay_s = self.delay_s;
        self.w = weights(self.order, self.delay_s / self.dt);
        for h in &mut self.history {
            *h = [0.0; MAX_ORDER + 1];
        }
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
            self.used_delay_s = self.delay_s;
            self.w = weights(self.order, self.delay_s / self.dt);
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
}
