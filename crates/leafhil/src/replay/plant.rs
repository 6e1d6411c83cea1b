//! A rig that closes the loop: a mass on the emulated spring, moved by the force the emulator
//! answers with (through the bus, then a servo actuator's delay and bandwidth, read back by a
//! noisy load cell), driven by a sinusoidal load case on the mass. It commands the deflection
//! the mass has, so the emulator's force shapes the motion it is next asked about — the loop a
//! real rig closes, before a rig is at hand.
//!
//! The plant's dynamics and energy bookkeeping are `leafhil_model::closed_loop`'s; this module
//! owns the plant file (`[plant]`), binding it to the rig's ports, and the reference spring: an
//! uncompensated instance of the same model stepped on the true motion, whose ∮ F dz is the
//! hysteresis energy the rig should have recorded. Must not touch the bus: the rig player
//! carries the frames.

use std::path::Path;

use serde::Deserialize;

use super::rig::Stimulus;
use crate::config::{ConfigError, Source};
use crate::model::Model;
use leafhil_model::closed_loop::{LoopEnergy, LoopError, Plant, PlantState};

/// A plant file: a name and its `[plant]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlantFile {
    /// Short name. Required.
    name: String,
    /// What it studies, for reports.
    #[serde(default)]
    description: String,
    plant: PlantTable,
}

/// `[plant]`: the rig around the spring (see [`Plant`]).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlantTable {
    /// The mass on the spring \[kg\]. Required.
    mass_kg: f64,
    /// The actuator's pure delay, on top of the loop's own (the bus and the emulator's
    /// cycle) \[ms\]. Default 0.
    #[serde(default)]
    delay_ms: f64,
    /// The servo's bandwidth \[Hz\]; 0 (the default) for an ideal actuator.
    #[serde(default)]
    servo_hz: f64,
    /// The load cell's noise, a standard deviation \[N\]. Default 0.
    #[serde(default)]
    noise_n: f64,
    /// The load case: a force on the mass of this amplitude \[N\]… Required.
    amplitude_n: f64,
    /// …at this frequency \[Hz\]. Required.
    frequency_hz: f64,
    /// How long \[s\]. Required.
    duration_s: f64,
    /// The noise's seed. Default 1.
    #[serde(default = "one")]
    seed: u64,
}

fn one() -> u64 {
    1
}

/// Whether `text` is a plant file (it has a top-level `[plant]` table), not a load case.
pub fn is_plant_file(text: &str) -> bool {
    text.parse::<toml::Table>()
        .is_ok_and(|t| t.get("plant").is_some_and(toml::Value::is_table))
}

/// The closed-loop rig, as a [`Stimulus`]: each tick it takes the emulator's last force, steps
/// the plant and commands the deflection the mass then has.
pub struct PlantRig {
    /// The plant file's name.
    pub name: String,
    /// What it studies, in words.
    pub description: String,
    state: PlantState,
    reference: Box<dyn Model>,
    /// The reference's inputs and outputs.
    rinp: Vec<f64>,
    rout: Vec<f64>,
    /// The reference's `z.z_mm` input and `z.fz_n` output.
    rzi: usize,
    rfo: usize,
    /// The rig's `z.z_mm` command and `z.fz_n` feedback ports.
    zi: usize,
    fo: usize,
    /// The rig's `measured.z.fz_n` command port, where the emulator estimates its delay
    /// from the load cell (`[compensation.adapt]`).
    cell: Option<usize>,
    /// The emulator's force as last received \[N\] (the design load before its first frame).
    f: f64,
    /// The force the actuator takes as its command this tick: the answer received by the
    /// last one (an answer acts from when it arrives, not before).
    f_applied: f64,
    /// Whether the reference's step on the commanded deflection succeeded.
    ref_ok: bool,
}

impl PlantRig {
    /// The plant of the file at `path` (text `text`), bound to the rig's ports (`emulator`:
    /// the model the emulator runs, whose inputs the rig commands and whose outputs it
    /// reads), with `reference` the spring uncompensated.
    pub fn parse(
        path: &Path,
        text: &str,
        emulator: &dyn Model,
        mut reference: Box<dyn Model>,
    ) -> Result<Self, ConfigError> {
        let f: PlantFile = crate::config::from_toml(path, text)?;
        let src = crate::config::source(path, text);
        let p = f.plant;
        let plant = Plant {
            mass_kg: p.mass_kg,
            delay_s: p.delay_ms * 1e-3,
            servo_hz: p.servo_hz,
            noise_n: p.noise_n,
            amplitude_n: p.amplitude_n,
            frequency_hz: p.frequency_hz,
            duration_s: p.duration_s,
            seed: p.seed,
        };
        let port = |m: &dyn Model, name: &str, input: bool| {
            let i = if input {
                m.input_index(name)
            } else {
                m.output_index(name)
            };
            i.ok_or_else(|| {
                src.err(
                    "plant",
                    name,
                    "the plant moves one spring vertically: the model needs `z.z_mm` and `z.fz_n`",
                )
            })
        };
        let (rzi, rfo) = (
            port(reference.as_ref(), "z.z_mm", true)?,
            port(reference.as_ref(), "z.fz_n", false)?,
        );
        let (zi, fo) = (
            port(emulator, "z.z_mm", true)?,
            port(emulator, "z.fz_n", false)?,
        );
        let rinp = reference.default_inputs();
        let mut rout = vec![0.0; reference.outputs().len()];
        // The design load: the reference at the design position (the emulator, stepped on
        // the same defaults, answers with it until the mass moves).
        reference.step(&rinp, &mut rout);
        let dt = reference.step_ns() as f64 * 1e-9;
        let state = PlantState::new(&plant, dt, rout[rfo]).map_err(|e| plant_error(&src, &p, e))?;
        Ok(Self {
            name: f.name,
            description: f.description,
            f: state.design_load_n(),
            f_applied: state.design_load_n(),
            cell: emulator.input_index("measured.z.fz_n"),
            state,
            reference,
            rinp,
            rout,
            rzi,
            rfo,
            zi,
            fo,
            ref_ok: true,
        })
    }

    /// Ticks the case lasts: every plant step, and one for the last answer.
    pub fn ticks(&self) -> u64 {
        u64::try_from(self.state.steps()).map_or(u64::MAX, |n| n.saturating_add(1))
    }

    /// What the loop did so far (see [`LoopEnergy`]).
    pub fn energy(&self) -> LoopEnergy {
        self.state.energy()
    }
}

/// A plant parameter out of range, at its key in the file.
fn plant_error(src: &Source, p: &PlantTable, e: LoopError) -> ConfigError {
    match e {
        LoopError::Parameter {
            name: "delay_s", ..
        } => src.err("plant.delay_ms", p.delay_ms, "must be 0 … 1000 ms"),
        LoopError::Parameter {
            name,
            value,
            reason,
        } => src.err(&format!("plant.{name}"), value, reason),
        other => src.err("plant", "", other.to_string()),
    }
}

impl Stimulus for PlantRig {
    fn feedback(&mut self, fb: &[f64]) {
        if let Some(&f) = fb.get(self.fo).filter(|f| f.is_finite()) {
            self.f = f;
        }
    }

    fn at(&mut self, k: u64, cmd: &mut [f64]) -> bool {
        // The mass moved over the last tick under the answer that had arrived by its start;
        // the one received since acts from now. Then the deflection it has is commanded (the
        // reference spring stepped on it) with the load cell's reading.
        if k > 0
            && !self
                .state
                .step(self.f_applied, self.rout[self.rfo], self.ref_ok)
        {
            return false;
        }
        self.f_applied = self.f;
        if self.state.done() {
            return false;
        }
        let z = self.state.z_mm();
        self.rinp[self.rzi] = z;
        self.ref_ok = self.reference.step(&self.rinp, &mut self.rout).ok();
        if let Some(c) = cmd.get_mut(self.zi) {
            *c = z;
        }
        if let Some(c) = self.cell.and_then(|i| cmd.get_mut(i)) {
            *c = self.state.cell_n();
        }
        true
    }

    fn closed_loop(&self) -> Option<LoopEnergy> {
        Some(self.energy())
    }
}
