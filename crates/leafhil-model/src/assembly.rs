//! An assembly: named parts — leaf springs, bogies — stepped together as one model.
//!
//! Owns the composition only: each part keeps its own ports under its name as a prefix
//! (`front.left` + `z.fz_n` → `front.left.z.fz_n`), its slice of the assembly's inputs and
//! outputs, and its own state. A step steps every part on its slices, in the order given:
//! no allocation, no copying, nothing shared between parts. The loop, the DBC map, records and
//! `verify` see one model with one port list, and never know it is several.

use super::{Model, ModelError, Port, StepStatus};

struct Part {
    model: Box<dyn Model>,
    ins: std::ops::Range<usize>,
    outs: std::ops::Range<usize>,
    /// Where this part's tunables start in the assembly's list.
    tune0: usize,
    tunes: usize,
}

/// Named parts (springs, bogies) stepped together as one model: each part's ports appear under its name (`front.left.z.z_mm`); the parts share nothing.
pub struct Assembly {
    parts: Vec<Part>,
    names: Vec<String>,
    inputs: Vec<Port>,
    outputs: Vec<Port>,
    step_ns: u64,
}

/// The most parts an assembly takes (a bound on what a config can make the loop do).
pub const MAX_PARTS: usize = 256;

fn valid_name(n: &str) -> bool {
    !n.is_empty()
        && !n.starts_with('.')
        && !n.ends_with('.')
        && !n.contains("..")
        && n.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '.')
}

impl Assembly {
    /// Composes `parts` (name, model), all stepping at the same rate.
    pub fn new(parts: Vec<(String, Box<dyn Model>)>) -> Result<Self, ModelError> {
        let geometry = |s: String| ModelError::Geometry(s);
        if parts.is_empty() || parts.len() > MAX_PARTS {
            return Err(geometry(format!(
                "an assembly needs 1…{MAX_PARTS} parts, not {}",
                parts.len()
            )));
        }
        let step_ns = parts[0].1.step_ns();
        let (mut inputs, mut outputs) = (Vec::new(), Vec::new());
        let mut names: Vec<String> = Vec::new();
        let mut built = Vec::with_capacity(parts.len());
        for (name, model) in parts {
            if !valid_name(&name) {
                return Err(geometry(format!(
                    "part name `{name}`: letters, digits, `_` and `.` between words only"
                )));
            }
            if names.contains(&name) {
                return Err(geometry(format!("two parts are named `{name}`")));
            }
            if model.step_ns() != step_ns {
                return Err(geometry(format!(
                    "part `{name}` steps every {} µs, part `{}` every {} µs: one assembly, \
                     one rate",
                    model.step_ns() / 1000,
                    names[0],
                    step_ns / 1000
                )));
            }
            let prefixed = |p: &Port| Port {
                name: format!("{name}.{}", p.name),
                ..p.clone()
            };
            let ins = inputs.len()..inputs.len() + model.inputs().len();
            let outs = outputs.len()..outputs.len() + model.outputs().len();
            inputs.extend(model.inputs().iter().map(prefixed));
            outputs.extend(model.outputs().iter().map(prefixed));
            names.push(name);
            let tune0 = built.last().map_or(0, |p: &Part| p.tune0 + p.tunes);
            let tunes = model.tunables().len();
            built.push(Part {
                model,
                ins,
                outs,
                tune0,
                tunes,
            });
        }
        // Prefixes can still collide (`a` + `b.x` and `a.b` + `x`): names must be unique.
        for list in [&inputs, &outputs] {
            for (i, p) in list.iter().enumerate() {
                if list[..i].iter().any(|q| q.name == p.name) {
                    return Err(geometry(format!(
                        "two parts both give a port `{}`: rename one",
                        p.name
                    )));
                }
            }
        }
        Ok(Self {
            parts: built,
            names,
            inputs,
            outputs,
            step_ns,
        })
    }

    /// The parts' names, in step order.
    pub fn part_names(&self) -> &[String] {
        &self.names
    }
}

impl Model for Assembly {
    /// Every part's, under its name (`front.left.friction.coulomb_scale`).
    fn tunables(&self) -> Vec<super::Tunable> {
        self.parts
            .iter()
            .zip(&self.names)
            .flat_map(|(p, n)| {
                p.model.tunables().into_iter().map(move |t| super::Tunable {
                    name: format!("{n}.{}", t.name),
                    ..t
                })
            })
            .collect()
    }

    fn set_tunable(&mut self, index: usize, value: f64) -> Result<f64, super::TuneError> {
        match self
            .parts
            .iter_mut()
            .find(|p| (p.tune0..p.tune0 + p.tunes).contains(&index))
        {
            Some(p) => p.model.set_tunable(index - p.tune0, value),
            None => Err(super::TuneError::Unknown),
        }
    }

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
        let mut st = StepStatus {
            converged: true,
            iterations: 0,
            invalid_input: false,
        };
        // Every part steps whatever another did: a part that fails keeps its own last good
        // outputs (the Model contract) and the assembly reports the failure.
        for p in &mut self.parts {
            let s = p
                .model
                .step(&input[p.ins.clone()], &mut output[p.outs.clone()]);
            st.converged &= s.converged;
            st.invalid_input |= s.invalid_input;
            st.iterations = st.iterations.max(s.iterations);
        }
        st
    }
    fn reset(&mut self) {
        for p in &mut self.parts {
            p.model.reset();
        }
    }
    fn step_ns(&self) -> u64 {
        self.step_ns
    }
}
