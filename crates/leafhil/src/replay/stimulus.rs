//! A file a rig plays, opened by its kind: a load case or a plant (`.toml`), a CSV trace, a
//! CAN log (candump `.log`, Vector `.asc` and `.blf`) or an RPC-III time history. The one
//! place a path becomes a [`Stimulus`], for `leafhil replay` and the Python package alike.
//!
//! Reads the file and parses it; it does not play it, and prints nothing: what a person should
//! hear about (objects skipped, channels bound) comes back as notes.

use std::path::{Path, PathBuf};

use crate::config::hil::{HilConfig, HilError};
use crate::config::{self, ConfigError};
use crate::model::Model;
use crate::replay::loadcase::LoadCase;
use crate::replay::rig::Stimulus;
use crate::replay::trace::{CandumpTrace, CsvTrace, TraceError};

/// Why a file cannot be played: the file, and the line, key or byte where it is wrong.
#[derive(Debug, thiserror::Error)]
pub enum StimulusError {
    /// A load case or plant file the model refuses.
    #[error(transparent)]
    Config(#[from] Box<ConfigError>),
    /// A trace that does not read.
    #[error(transparent)]
    Trace(#[from] TraceError),
    /// The HIL config's map does not bind (a CAN log is decoded through it).
    #[error(transparent)]
    Hil(#[from] HilError),
    /// A file of no kind a rig plays.
    #[error(
        "{0}: a load case is .toml, a CSV trace .csv, a CAN log .log (candump), .asc or .blf \
         (Vector), an RPC-III time history .rsp, .drv, .tim or .rpc"
    )]
    Kind(PathBuf),
}

impl From<ConfigError> for StimulusError {
    fn from(e: ConfigError) -> Self {
        Self::Config(Box::new(e))
    }
}

/// A stimulus ready to play.
pub struct Opened {
    /// What the rig commands, tick by tick.
    pub stim: Box<dyn Stimulus>,
    /// Its length in loop ticks.
    pub ticks: u64,
    /// What a person should be told (objects skipped, channels bound, channels left out).
    pub notes: Vec<String>,
}

/// Opens `path` for the model `model` (built from `model_text` under `hil`); `rpc_map` binds an
/// RPC-III file's channels to ports.
pub fn open(
    path: &Path,
    hil: &HilConfig,
    model: &dyn Model,
    model_text: &str,
    rpc_map: Option<&Path>,
) -> Result<Opened, StimulusError> {
    let dt = model.step_ns() as f64 * 1e-9;
    let units = crate::can::map::PortTable::of(model.inputs()).names;
    let plain = |stim: Box<dyn Stimulus>, ticks| Opened {
        stim,
        ticks,
        notes: Vec::new(),
    };
    match path.extension().and_then(|e| e.to_str()) {
        Some("toml") => {
            let text = config::read_text(path)?;
            if crate::replay::plant::is_plant_file(&text) {
                // The reference: the same spring without the emulator's compensation.
                let reference = config::parse(&hil.model_path, model_text)?.uncompensated();
                let p = crate::replay::plant::PlantRig::parse(path, &text, model, reference)?;
                let n = p.ticks();
                return Ok(plain(Box::new(p), n));
            }
            let (stim, ticks) = from_text(path, &text, model)?;
            Ok(plain(stim, ticks))
        }
        Some("csv") => {
            let (stim, ticks) = from_text(path, &crate::replay::trace::read(path)?, model)?;
            Ok(plain(stim, ticks))
        }
        Some("log") | Some("asc") | Some("blf") => {
            let t = CandumpTrace::load(path, hil.emulator_map(model, model.step_ns())?, dt)?;
            let mut notes = Vec::new();
            if t.skipped.other > 0 {
                notes.push(format!(
                    "{}: {} objects that are not CAN frames (markers, texts, other buses) skipped",
                    path.display(),
                    t.skipped.other
                ));
            }
            let ticks = t.ticks();
            Ok(Opened {
                stim: Box::new(t),
                ticks,
                notes,
            })
        }
        Some("rsp") | Some("drv") | Some("tim") | Some("rpc") => {
            let (t, info) = crate::replay::rpc::load_rpc3(path, rpc_map, &units, dt)?;
            let ticks = t.ticks();
            Ok(Opened {
                stim: Box::new(t),
                ticks,
                notes: rpc_notes(path, &info),
            })
        }
        _ => Err(StimulusError::Kind(path.to_path_buf())),
    }
}

/// A load case (`.toml`) or a CSV trace (`.csv`) from its text, `path` naming it and saying
/// its kind, bound to `model`'s inputs: the kinds that need no file but their own (a
/// design study's cases arrive so). A plant is not one of them: it needs the rig.
pub fn from_text(
    path: &Path,
    text: &str,
    model: &dyn Model,
) -> Result<(Box<dyn Stimulus>, u64), StimulusError> {
    let dt = model.step_ns() as f64 * 1e-9;
    match path.extension().and_then(|e| e.to_str()) {
        Some("toml") => {
            let lc = LoadCase::parse(path, text, &model.input_defaults(), dt)?;
            let n = lc.ticks();
            Ok((Box::new(lc), n))
        }
        Some("csv") => {
            let units = crate::can::map::PortTable::of(model.inputs()).names;
            let t = CsvTrace::parse(path, text, &units, dt)?;
            let n = t.ticks();
            Ok((Box::new(t), n))
        }
        _ => Err(StimulusError::Kind(path.to_path_buf())),
    }
}

/// What an RPC-III file's channels were bound to, and which were left out.
fn rpc_notes(path: &Path, info: &crate::replay::rpc::Rpc3Info) -> Vec<String> {
    let bound: Vec<String> = info
        .bound
        .iter()
        .map(|b| {
            let mut s = format!("{} `{}` → {}", b.channel, b.name, b.port);
            if b.scale != 1.0 {
                s += &format!(" ×{}", b.scale);
            }
            if b.offset != 0.0 {
                s += &format!(" {:+}", b.offset);
            }
            s
        })
        .collect();
    let mut notes = vec![format!(
        "{}: RPC-III, {} channels × {} samples at {} s; {}",
        path.display(),
        info.channels,
        info.samples,
        info.delta_t,
        bound.join(", ")
    )];
    if !info.unbound.is_empty() {
        let u: Vec<String> = info
            .unbound
            .iter()
            .map(|(n, name)| format!("{n} `{name}`"))
            .collect();
        notes.push(format!(
            "  not played (no port of that name): {}",
            u.join(", ")
        ));
    }
    notes
}
