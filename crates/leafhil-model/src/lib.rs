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

#![forbid(unsafe_code)]

pub mod assembly;
pub mod beam;
pub mod bench;
pub mod closed_loop;
pub mod compensate;
pub mod config;
pub mod detmath;
pub mod equalizer;
pub mod friction;
pub mod half;
pub mod leaves;
pub mod linalg;
pub mod num;
pub mod param;
pub mod ports;
pub mod spring;
pub mod stack;
pub mod table;

use thiserror::Error;

/// Errors while building a model. Steps never return errors: they report in [`StepStatus`].
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    #[error("table {what}: {reason}")]
    /// A table (friction, damper, contact) is not usable.
    Table {
        /// Which table.
        what: String,
        /// Why not.
        reason: String,
    },
    #[error("geometry: {0}")]
    /// The geometry cannot be built (elements, leaf ends, sections).
    Geometry(String),
    #[error("parameter {name} = {value}: {reason}")]
    /// A parameter is outside what the model can take.
    Parameter {
        /// The parameter.
        name: String,
        /// Its value, in SI.
        value: f64,
        /// Why it is refused.
        reason: String,
    },
    #[error("stiffness target not reachable: {0}")]
    /// A stiffness-based parameterization cannot reach its target rate.
    Unreachable(String),
}

/// Whether a port is read or written by the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Read by the model: a command from the rig.
    Input,
    /// Written by the model: a response.
    Output,
}

/// The names of `ports`, in port order: the one place a port list becomes names (tables of
/// names and units: `leafhil::can::map::PortTable::of`).
pub fn port_names(ports: &[Port]) -> Vec<&str> {
    ports.iter().map(|p| p.name.as_str()).collect()
}

/// A named model port: `axle2.left.fz_n`, unit `N`.
#[derive(Debug, Clone, PartialEq)]
pub struct Port {
    /// Dotted name, unique in its model: `z.fz_n`, `axle2.left.fz_n`.
    pub name: String,
    /// Unit as written in configs and DBCs (`mm`, `N`, `N·m`, `mrad`; `""` for a mode).
    pub unit: &'static str,
    /// Input or output.
    pub direction: Direction,
    /// Value before the first frame arrives (inputs) or before the first step (outputs).
    pub default: f64,
    /// One line for a person: what the port carries.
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
    /// The solve converged within its tolerance.
    pub converged: bool,
    /// Newton iterations of the outer (rig) solve.
    pub iterations: u32,
    /// An input was NaN, infinite, a mode other than 0/1, or the slices had the wrong length.
    pub invalid_input: bool,
}

impl StepStatus {
    /// Converged, on valid input: the outputs are this step's.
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
    /// The code an input port carries: 0 displacement, 1 force.
    pub fn code(self) -> f64 {
        match self {
            AxisMode::Displacement => 0.0,
            AxisMode::Force => 1.0,
        }
    }
    /// The mode of a received code (exactly 0 or 1), if any.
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
    /// Dotted name: `spring.design_load_n`, `front.left.friction_scale`.
    pub name: String,
    /// Unit of its value.
    pub unit: &'static str,
    /// Smallest value it takes.
    pub min: f64,
    /// Largest value it takes.
    pub max: f64,
    /// The value now (the configured one until changed).
    pub value: f64,
    /// One line for a person: what it changes.
    pub doc: &'static str,
}

/// Why a change was refused (`Copy`: it is made in the loop, which never allocates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TuneError {
    /// No tunable of that index.
    Unknown,
    /// Outside the tunable's range (or not a finite number).
    OutOfRange {
        /// Smallest allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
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

/// A model the loop can run: a fixed step over preallocated input and output slices, whose
/// meaning the named, unit-carrying [`Port`]s give. The loop never knows which spring it runs.
///
/// ```
/// use leafhil_model::config::{self, NoFiles};
/// use std::path::Path;
///
/// let path = Path::new("../../config/rig_spring.toml");
/// let text = std::fs::read_to_string(path).unwrap();
/// let mut m = config::parse(&NoFiles, path, &text).unwrap().into_model();
/// let (z, fz) = (m.input_index("z.z_mm").unwrap(), m.output_index("z.fz_n").unwrap());
/// let mut input = m.default_inputs();
/// let mut output = vec![0.0; m.outputs().len()];
/// m.step(&input, &mut output); // at the design position: the design load
/// let at_rest = output[fz];
/// input[z] = 10.0; // 10 mm up (compression)
/// assert!(m.step(&input, &mut output).ok());
/// assert!(output[fz] > at_rest, "{} N at +10 mm against {at_rest} N", output[fz]);
/// ```
pub trait Model: Send {
    /// The input ports, in the order `step` reads them.
    fn inputs(&self) -> &[Port];
    /// The output ports, in the order `step` writes them.
    fn outputs(&self) -> &[Port];
    /// One fixed step. `input.len()` and `output.len()` must match the port lists.
    /// Must not allocate, block or panic.
    fn step(&mut self, input: &[f64], output: &mut [f64]) -> StepStatus;
    /// Back to the state right after construction.
    fn reset(&mut self);
    /// The fixed step the model was built for \[ns\]: the loop's cycle.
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

    /// Index of the input port `name`, if the model has it.
    fn input_index(&self, name: &str) -> Option<usize> {
        self.inputs().iter().position(|p| p.name == name)
    }
    /// Index of the output port `name`, if the model has it.
    fn output_index(&self, name: &str) -> Option<usize> {
        self.outputs().iter().position(|p| p.name == name)
    }
    /// Every input at its default, in port order: a ready input slice.
    fn default_inputs(&self) -> Vec<f64> {
        self.inputs().iter().map(|p| p.default).collect()
    }
    /// Input port names, in port order.
    fn input_names(&self) -> Vec<&str> {
        port_names(self.inputs())
    }
    /// Output port names, in port order.
    fn output_names(&self) -> Vec<&str> {
        port_names(self.outputs())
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
    /// Millimetres to metres.
    pub const MM: f64 = 1e-3;
    /// Milliradians to radians.
    pub const MRAD: f64 = 1e-3;
    /// N/mm to N/m.
    pub const N_PER_MM: f64 = 1e3;
    /// MPa to Pa.
    pub const MPA: f64 = 1e6;

    /// Whether two unit spellings name the same unit: `N·m`, `N.m`, `N*m`, `Nm` and `n m`
    /// are one (case, spaces and the product dot do not count).
    pub fn same_unit(a: &str, b: &str) -> bool {
        let norm = |s: &str| -> String {
            s.chars()
                .filter(|c| !matches!(c, '·' | '.' | ' ' | '*'))
                .flat_map(char::to_lowercase)
                .collect()
        };
        norm(a) == norm(b)
    }
}
