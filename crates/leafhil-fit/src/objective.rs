//! The objective: a point of the parameter space → the config text → the model → every
//! measured run replayed through it as `verify` replays a record (one step per input row,
//! from the state right after construction) → the weighted, scaled residuals.
//!
//! Owns nothing but that function; deterministic (the same point gives the same bits on
//! every call and thread). It must not keep state between calls.

use std::path::Path;

use leafhil_model::config::{self, Files};

use crate::data::{Run, Target};
use crate::free::Space;

/// Why a point could not be evaluated.
#[derive(Debug, Clone, PartialEq)]
pub enum EvalError {
    /// The model refuses the config at this point (the message names the key and value).
    Build(String),
    /// A step failed (did not converge, or its input was refused).
    Step {
        /// The run's file.
        run: String,
        /// The model step \[0-based\].
        step: usize,
    },
}

impl std::fmt::Display for EvalError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EvalError::Build(m) => write!(f, "the model refuses the config: {m}"),
            EvalError::Step { run, step } => {
                write!(f, "{run}: the model's step failed at step {step}")
            }
        }
    }
}

/// Everything an evaluation reads; shared by the threads of a Jacobian.
pub(crate) struct Objective<'a> {
    pub space: &'a Space,
    pub files: &'a (dyn Files + Sync),
    pub path: &'a Path,
    pub runs: &'a [Run],
    pub targets: &'a [Target],
}

impl Objective<'_> {
    /// How many residuals a point has.
    pub fn len(&self) -> usize {
        self.runs
            .iter()
            .map(|r| r.targets.len() * (r.window.1 - r.window.0))
            .sum()
    }

    /// The residuals at `x`, in run, target, sample order, into `out` (cleared first). The
    /// model is stepped at its own rate; each measured sample at τ is compared with the
    /// model's output at τ − delay, interpolated between its steps: the model is noise-free,
    /// so shifting it (not the noisy data) leaves the noise as it was measured.
    pub fn residuals(&self, x: &[f64], out: &mut Vec<f64>) -> Result<(), EvalError> {
        out.clear();
        let text = self.space.text_at(x);
        let mut model = config::parse(self.files, self.path, &text)
            .map_err(|e| EvalError::Build(e.to_string()))?
            .into_model();
        let delay = self.space.delay_s(x);
        let width = model.inputs().len();
        let mut output = vec![0.0; model.outputs().len()];
        let mut traces: Vec<Vec<f64>> = Vec::new();
        for run in self.runs {
            model.reset();
            traces.resize(run.targets.len(), Vec::new());
            for t in traces.iter_mut() {
                t.clear();
            }
            for k in 0..run.ticks {
                let status = model.step(&run.inputs[k * width..(k + 1) * width], &mut output);
                if !status.ok() {
                    return Err(EvalError::Step {
                        run: run.name.clone(),
                        step: k,
                    });
                }
                for (t, rt) in traces.iter_mut().zip(&run.targets) {
                    t.push(output[rt.out]);
                }
            }
            for (rt, trace) in run.targets.iter().zip(&traces) {
                let tg = &self.targets[rt.target];
                for i in run.window.0..run.window.1 {
                    let m = at_time(trace, (run.times[i] - delay) / run.dt);
                    out.push(tg.weight * (m - rt.values[i]) / tg.scale);
                }
            }
        }
        Ok(())
    }
}

/// `trace` (one value a step) at fractional step `p`, linearly between steps, held at the
/// ends.
pub(crate) fn at_time(trace: &[f64], p: f64) -> f64 {
    let last = trace.len().saturating_sub(1);
    if p.is_nan() || p <= 0.0 {
        return trace.first().copied().unwrap_or(0.0);
    }
    let k = crate::data::steps_floor(p).min(last);
    if k >= last {
        return trace[last];
    }
    #[allow(clippy::cast_precision_loss)]
    let w = p - k as f64;
    if w == 0.0 {
        trace[k]
    } else {
        trace[k] + w * (trace[k + 1] - trace[k])
    }
}
