//! One FMU instance in safe Rust: the model, its input and output slices, the tunables'
//! values, time, and the state machine both standards share (instantiated → initialisation →
//! stepping → terminated; any failure → error, until a reset). The C shells in `fmi2` and
//! `fmi3` translate to and from it; every refusal comes back as an [`Refusal`] the shell logs
//! with the status its standard names.

use std::path::Path;

use leafhil_model::Model;
use leafhil_model::config::{self, NoFiles};

use crate::{Layout, Role};

/// The instance's phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// After instantiation: parameters and inputs may be set.
    Instantiated,
    /// In initialisation mode.
    Initializing,
    /// Stepping.
    Stepping,
    /// Terminated: only reset or free.
    Terminated,
    /// A step or a call failed: only reset, terminate or free.
    Failed,
}

/// Why a call was refused: `error` calls leave the instance usable, `fatal` ones do not.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// What went wrong, for the logger.
    pub message: String,
    /// The instance is now [`Phase::Failed`].
    pub failed: bool,
}

/// A refusal that leaves the instance usable.
pub fn refusal(message: impl Into<String>) -> Refusal {
    Refusal {
        message: message.into(),
        failed: false,
    }
}

/// One instance.
pub struct Instance {
    model: Box<dyn Model>,
    /// The variables.
    pub layout: Layout,
    input: Vec<f64>,
    output: Vec<f64>,
    tunables: Vec<f64>,
    /// Model steps taken since the start.
    steps: u64,
    start_s: f64,
    step_ns: u64,
    /// The phase.
    pub phase: Phase,
}

/// The model text under `resources` and the token it must match.
pub fn load_model(resources: &Path, token: &str) -> Result<Box<dyn Model>, String> {
    let p = resources.join("model.toml");
    let text = std::fs::read_to_string(&p)
        .map_err(|e| format!("{}: cannot read the FMU's model: {e}", p.display()))?;
    let own = crate::token(&text);
    if !token.is_empty() && own != token {
        return Err(format!(
            "{}: its token {own} is not the FMU's {token}: the resources are not this FMU's",
            p.display()
        ));
    }
    config::parse(&NoFiles, &p, &text)
        .map(config::Built::into_model)
        .map_err(|e| e.to_string())
}

impl Instance {
    /// An instance of `model`, at its defaults.
    pub fn new(model: Box<dyn Model>) -> Self {
        let layout = Layout::of(model.as_ref());
        let input = model.default_inputs();
        let output = model.outputs().iter().map(|p| p.default).collect();
        let tunables = model.tunables().iter().map(|t| t.value).collect();
        let step_ns = model.step_ns();
        Self {
            model,
            layout,
            input,
            output,
            tunables,
            steps: 0,
            start_s: 0.0,
            step_ns,
            phase: Phase::Instantiated,
        }
    }

    /// Back to the state right after instantiation: the model reset, every value at its start.
    pub fn reset(&mut self) {
        self.model.reset();
        self.input = self.model.default_inputs();
        self.output = self.model.outputs().iter().map(|p| p.default).collect();
        for v in &self.layout.vars {
            if let Role::Parameter(i) = v.role {
                self.tunables[i] = v.start;
                // The model's own reset may keep a tuned value: set every one back.
                let _ = self.model.set_tunable(i, v.start);
            }
        }
        self.steps = 0;
        self.start_s = 0.0;
        self.phase = Phase::Instantiated;
    }

    /// Refuses every call but reset, terminate and free once failed or terminated.
    pub fn usable(&self, what: &str) -> Result<(), Refusal> {
        match self.phase {
            Phase::Failed => Err(refusal(format!(
                "{what}: an earlier call failed; reset the instance first"
            ))),
            Phase::Terminated => Err(refusal(format!("{what}: the instance is terminated"))),
            _ => Ok(()),
        }
    }

    /// Sets the start time \[s\] (before initialisation).
    pub fn set_start(&mut self, start_s: f64) -> Result<(), Refusal> {
        self.usable("set up the experiment")?;
        if self.phase != Phase::Instantiated {
            return Err(refusal("the start time is set before initialization"));
        }
        if !start_s.is_finite() {
            return Err(refusal(format!(
                "start time {start_s}: not a finite number"
            )));
        }
        self.start_s = start_s;
        Ok(())
    }

    /// Enters initialisation, at `start_s` if given (else the start set before, or 0).
    pub fn enter_init(&mut self, start_s: Option<f64>) -> Result<(), Refusal> {
        self.usable("enter initialization mode")?;
        if self.phase != Phase::Instantiated {
            return Err(refusal(
                "enter initialization mode: only right after instantiation",
            ));
        }
        if let Some(s) = start_s {
            self.set_start(s)?;
        }
        self.phase = Phase::Initializing;
        Ok(())
    }

    /// Leaves initialisation for stepping.
    pub fn exit_init(&mut self) -> Result<(), Refusal> {
        self.usable("exit initialization mode")?;
        if self.phase != Phase::Initializing {
            return Err(refusal(
                "exit initialization mode: not in initialization mode",
            ));
        }
        self.phase = Phase::Stepping;
        Ok(())
    }

    /// Terminates.
    pub fn terminate(&mut self) {
        self.phase = Phase::Terminated;
    }

    /// The time now \[s\].
    pub fn time(&self) -> f64 {
        self.start_s + self.steps as f64 * self.step_ns as f64 * 1e-9
    }

    /// The value of `vr` as a float (an integer variable's too).
    pub fn get(&self, vr: u32) -> Result<f64, Refusal> {
        let v = self
            .layout
            .var(vr)
            .ok_or_else(|| refusal(format!("no variable has value reference {vr}")))?;
        Ok(match v.role {
            Role::Time => self.time(),
            Role::Input(i) => self.input[i],
            Role::Output(i) => self.output[i],
            Role::Parameter(i) => self.tunables[i],
        })
    }

    /// Reads each of `vrs` into `out` through `conv`; every one must be of the type `integer`
    /// says (`type_name` names it in the refusal: `an Int32`, `a Real`).
    pub fn get_many<T>(
        &self,
        vrs: &[u32],
        out: &mut [T],
        (integer, type_name): (bool, &str),
        conv: impl Fn(f64) -> T,
    ) -> Result<(), Refusal> {
        for (r, v) in vrs.iter().zip(out.iter_mut()) {
            self.check_type(*r, integer, type_name)?;
            *v = conv(self.get(*r)?);
        }
        Ok(())
    }

    /// Sets each of `vrs` from `values` through `conv`, as [`Self::set`]; the first refusal
    /// stops it.
    pub fn set_many<T: Copy>(
        &mut self,
        vrs: &[u32],
        values: &[T],
        (integer, type_name): (bool, &str),
        conv: impl Fn(T) -> f64,
    ) -> Result<(), Refusal> {
        for (r, v) in vrs.iter().zip(values) {
            self.check_type(*r, integer, type_name)?;
            self.set(*r, conv(*v))?;
        }
        Ok(())
    }

    fn check_type(&self, vr: u32, integer: bool, type_name: &str) -> Result<(), Refusal> {
        if self.is_integer(vr) == Some(integer) {
            Ok(())
        } else {
            Err(refusal(format!("value reference {vr} is not {type_name}")))
        }
    }

    /// Whether `vr` is an integer variable (`Some(true)`), a float (`Some(false)`) or none.
    pub fn is_integer(&self, vr: u32) -> Option<bool> {
        self.layout.var(vr).map(|v| v.integer)
    }

    /// Sets `vr` to `x`: inputs any time but after failure, tunables within their range.
    pub fn set(&mut self, vr: u32, x: f64) -> Result<(), Refusal> {
        self.usable("set a value")?;
        let v = self
            .layout
            .var(vr)
            .ok_or_else(|| refusal(format!("no variable has value reference {vr}")))?;
        match v.role {
            Role::Input(i) => {
                if v.integer && x != 0.0 && x != 1.0 {
                    return Err(refusal(format!(
                        "input `{}` = {x}: an axis mode is 0 (displacement) or 1 (force)",
                        v.name
                    )));
                }
                if !x.is_finite() {
                    return Err(refusal(format!(
                        "input `{}` = {x}: not a finite number",
                        v.name
                    )));
                }
                self.input[i] = x;
                Ok(())
            }
            Role::Parameter(i) => match self.model.set_tunable(i, x) {
                Ok(_) => {
                    self.tunables[i] = x;
                    Ok(())
                }
                Err(_) => {
                    let (lo, hi) = v.range.unwrap_or((f64::NAN, f64::NAN));
                    Err(refusal(format!(
                        "parameter `{}` = {x}: outside [{lo}, {hi}] {}",
                        v.name, v.unit
                    )))
                }
            },
            Role::Output(_) | Role::Time => Err(refusal(format!(
                "`{}` is not an input or a parameter: it cannot be set",
                v.name
            ))),
        }
    }

    /// Advances from `t` by `h` seconds: whole model steps (`h` a multiple of the model's
    /// step). A step that does not converge, or an input the model refuses, fails the instance.
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), Refusal> {
        self.usable("do step")?;
        if self.phase != Phase::Stepping {
            return Err(refusal("do step: initialization mode was not left"));
        }
        let dt = self.step_ns as f64 * 1e-9;
        let n = (h / dt).round();
        if !h.is_finite() || h <= 0.0 || n < 1.0 || (n * dt - h).abs() > 1e-9 * h.max(dt) {
            return Err(refusal(format!(
                "communication step {h} s: a whole multiple of the model's step {dt} s"
            )));
        }
        let now = self.time();
        if (t - now).abs() > 1e-9 * now.abs().max(dt) {
            return Err(refusal(format!(
                "do step from {t} s: the instance is at {now} s"
            )));
        }
        // At most 2^32 steps per call: a bound on one call's work, far past any real step.
        let n = u64::from(leafhil_model::num::saturating_u32(n));
        for _ in 0..n {
            let st = self.model.step(&self.input, &mut self.output);
            self.steps += 1;
            if !st.ok() {
                self.phase = Phase::Failed;
                return Err(Refusal {
                    message: format!(
                        "the model step at {} s {}",
                        self.time(),
                        if st.invalid_input {
                            "refused its inputs (NaN, infinite, or a mode not 0/1)"
                        } else {
                            "did not converge"
                        }
                    ),
                    failed: true,
                });
            }
        }
        Ok(())
    }
}
