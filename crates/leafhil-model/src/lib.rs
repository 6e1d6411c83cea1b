//! leafhil-model: the physics of leafhil — pure, deterministic, no I/O, no clock, no CAN,
//! no thread, no allocation per step. The crate boundary holds it: this crate depends on
//! nothing that could read a socket or a clock.
//!
//! Owns the massless leaf-spring model (seed 001), the tandem equalizer (seed 000), the UMTRI
//! leaf friction (seed 004), the damper table, the two parameterizations and the virtual test
//! bench. Everything here is a function of its inputs and its own state: it must not import
//! the CAN layer, the runtime or anything that reads time; the step size is a number handed
//! in at construction.
//!
//! [`config`] turns model config files (TOML text) into models; the files they name are read
//! through the caller's [`config::Files`], never by this crate.
//!
//! The seam to the rest of leafhil is [`Model`]: a step function over preallocated input
//! and output slices whose meaning is given by named, unit-carrying [`Port`]s, so a DBC map
//! can bind signals to ports from config without code changes.

pub mod assembly;
pub mod beam;
pub mod bench;
pub mod config;
pub mod equalizer;
pub mod friction;
pub mod half;
pub mod linalg;
pub mod param;
pub mod ports;
pub mod spring;
pub mod table;

use thiserror::Error;

/// Errors while building a model. Steps never return errors: they report in [`StepStatus`].
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    #[error("table {what}: {reason}")]
    Table { what: String, reason: String },
    #[error("geometry: {0}")]
    Geometry(String),
    #[error("parameter {name} = {value}: {reason}")]
    Parameter {
        name: String,
        value: f64,
        reason: String,
    },
    #[error("stiffness target not reachable: {0}")]
    Unreachable(String),
}

/// Whether a port is read or written by the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    Input,
    Output,
}

/// A named model port: `axle2.left.fz_n`, unit `N`.
#[derive(Debug, Clone, PartialEq)]
pub struct Port {
    pub name: String,
    pub unit: &'static str,
    pub direction: Direction,
    /// Value before the first frame arrives (inputs) or before the first step (outputs).
    pub default: f64,
    pub doc: &'static str,
}

impl Port {
    /// The ports of a declared table, all inputs with default 0 or all outputs.
    pub fn from_table(table: &[ports::PortDecl], direction: Direction) -> Vec<Self> {
        table
            .iter()
            .map(|d| Self {
                name: d.name.to_string(),
                unit: d.unit,
                direction,
                default: 0.0,
                doc: d.doc,
            })
            .collect()
    }
}

/// What one step did. A step that did not converge or saw invalid input leaves its outputs at
/// the last good values and its state untouched, and says so here.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StepStatus {
    pub converged: bool,
    /// Newton iterations of the outer (rig) solve.
    pub iterations: u32,
    /// An input was NaN, infinite, a mode other than 0/1, or the slices had the wrong length.
    pub invalid_input: bool,
}

impl StepStatus {
    pub fn ok(&self) -> bool {
        self.converged && !self.invalid_input
    }
}

/// Axis control mode, carried on an input port as 0 (displacement) or 1 (force).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AxisMode {
    /// The rig prescribes the displacement; the model returns the force.
    Displacement,
    /// The rig prescribes the force; the model returns the displacement.
    Force,
}

impl AxisMode {
    pub fn code(self) -> f64 {
        match self {
            AxisMode::Displacement => 0.0,
            AxisMode::Force => 1.0,
        }
    }
    pub fn from_code(v: f64) -> Option<Self> {
        if v == 0.0 {
            Some(AxisMode::Displacement)
        } else if v == 1.0 {
            Some(AxisMode::Force)
        } else {
            None
        }
    }
}

/// A steppable model over named ports. The loop drives it without knowing which spring it is.
/// A parameter a model lets an operator change while it runs (the console's live tuning):
/// applied at a cycle boundary, never needing the model rebuilt.
#[derive(Debug, Clone, PartialEq)]
pub struct Tunable {
    pub name: String,
    pub unit: &'static str,
    pub min: f64,
    pub max: f64,
    /// The value now (the configured one until changed).
    pub value: f64,
    pub doc: &'static str,
}

/// Why a change was refused (`Copy`: it is made in the loop, which never allocates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TuneError {
    /// No tunable of that index.
    Unknown,
    /// Outside the tunable's range (or not a finite number).
    OutOfRange { min: f64, max: f64 },
}

/// Checks `v` against `[min, max]`.
#[inline]
pub fn tune_range(v: f64, min: f64, max: f64) -> Result<f64, TuneError> {
    if v.is_finite() && v >= min && v <= max {
        Ok(v)
    } else {
        Err(TuneError::OutOfRange { min, max })
    }
}

/// Whether `b` has `a`'s ports, by name and in order (what lets one take the other's place in
/// a running loop or a record).
pub fn same_ports(a: &dyn Model, b: &dyn Model) -> bool {
    let same = |x: &[Port], y: &[Port]| {
        x.len() == y.len() && x.iter().zip(y).all(|(p, q)| p.name == q.name)
    };
    same(a.inputs(), b.inputs()) && same(a.outputs(), b.outputs())
}

pub trait Model: Send {
    fn inputs(&self) -> &[Port];
    fn outputs(&self) -> &[Port];
    /// One fixed step. `input.len()` and `output.len()` must match the port lists.
    /// Must not allocate, block or panic.
    fn step(&mut self, input: &[f64], output: &mut [f64]) -> StepStatus;
    /// Back to the state right after construction.
    fn reset(&mut self);
    /// The fixed step the model was built for [ns]: the loop's cycle.
    fn step_ns(&self) -> u64;

    /// What can be changed while running (built off the loop: it may allocate).
    fn tunables(&self) -> Vec<Tunable> {
        Vec::new()
    }
    /// Sets tunable `index` to `value` and returns the old value. Runs in the loop between
    /// steps: must not allocate, block or panic.
    fn set_tunable(&mut self, index: usize, value: f64) -> Result<f64, TuneError> {
        let _ = (index, value);
        Err(TuneError::Unknown)
    }

    fn input_index(&self, name: &str) -> Option<usize> {
        self.inputs().iter().position(|p| p.name == name)
    }
    fn output_index(&self, name: &str) -> Option<usize> {
        self.outputs().iter().position(|p| p.name == name)
    }
    fn default_inputs(&self) -> Vec<f64> {
        self.inputs().iter().map(|p| p.default).collect()
    }
    /// Input port names with their defaults, in port order (what a load case binds to).
    fn input_defaults(&self) -> Vec<(&str, f64)> {
        self.inputs()
            .iter()
            .map(|p| (p.name.as_str(), p.default))
            .collect()
    }
}

/// Millimetres to metres, and the other unit conversions at the port boundary.
pub mod units {
    pub const MM: f64 = 1e-3;
    pub const MRAD: f64 = 1e-3;
    /// N/mm to N/m.
    pub const N_PER_MM: f64 = 1e3;
    /// MPa to Pa.
    pub const MPA: f64 = 1e6;
}
