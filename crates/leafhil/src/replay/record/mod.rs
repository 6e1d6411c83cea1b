//! Records of runs. The loop's record holds, per cycle, its deadline time (`t_ns`), the inputs
//! the loop used and the outputs the model produced (bit-exact: Rust's shortest round-trip float text), with the
//! model config copied beside it, so `verify` can recompute the run offline. Rows leave the
//! loop over a bounded channel of fixed-size rows (no allocation; a full channel counts a
//! drop and marks the record incomplete) to a writer thread that polls and flushes on exit.
//!
//! The rig's record is a candump log of the session (`(sec.usec) iface id#data`, what
//! `canplayer`, `candump` tools and python-can read), the decoded signals per tick as CSV, and
//! the commands as a CSV trace that `leafhil replay` reads back.
//!
//! Rooms: `loop_record` (the loop-side recorder and its writer thread), [`mod@verify`] (the
//! offline recomputation of a loop record), `rig` (the rig's record). This module holds
//! what they share: the error, the row codes, the file helpers.

mod loop_record;
mod rig;
pub mod verify;

pub use loop_record::{
    DEFAULT_SYNC_MS, Delivery, LOOP_FORMAT, LOOP_FORMATS, LoopRecordWriter, LoopRecorder,
    RecordOutcome, SYNC_MS_RANGE, start_loop, start_loop_synced,
};
pub use rig::{RIG_FLUSH_S, RIG_FORMAT, RigRecorder, Side};
pub use verify::{Killed, Mismatch, Torn, Verified, verify};

use std::path::{Path, PathBuf};

use thiserror::Error;

/// Ports a record holds at most per side (inputs, outputs): wider than any assembly, and a
/// bound on a row's memory.
pub const MAX_PORTS: usize = 8192;
/// Values one channel message carries: a cycle of a wide model (an assembly) goes as several
/// messages of fixed size, so rows never allocate and the channel's memory stays bounded.
const CHUNK: usize = 128;
/// `Row::first` of a live-tuning event (`v` = index, old, new, who) rather than a piece of a
/// cycle.
const EVENT: u32 = u32::MAX;
/// `Row::first` of a fault-injection event (`v` = kind code, message, value, who, cycles).
const FAULT_EVENT: u32 = u32::MAX - 1;
/// `Row::first` of a model swap (`v` = id, who).
const SWAP_EVENT: u32 = u32::MAX - 2;
/// The code of a clear-all in a [`FAULT_EVENT`] row (after the kinds' own codes).
const CLEAR_ALL: usize = crate::rt::fault::KIND_NAMES.len();

/// The name of a [`crate::rt::requests::WHO`] code carried in a row.
fn who_name(code: f64) -> &'static str {
    crate::rt::requests::WHO
        .get(crate::num::saturating_usize(code))
        .copied()
        .unwrap_or("?")
}
/// Channel messages held for the writer at most (some 17 MB of rows).
const MAX_QUEUED: usize = 16_384;

/// Why a record could not be written, read or verified.
#[derive(Debug, Error)]
pub enum RecordError {
    /// A file of the record could not be created, written or read.
    #[error("{file}: {cause}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The operating system's error.
        cause: std::io::Error,
    },
    /// A file of the record is not what its format says (a bad row, a digest that differs).
    #[error("{file}:{line}: {reason}")]
    Format {
        /// The file.
        file: PathBuf,
        /// 1-based line (1 for a whole-file finding).
        line: usize,
        /// What is wrong, with the values.
        reason: String,
    },
    /// The record's `model.toml` does not build a model, or the model refused a step.
    #[error("{0}")]
    Model(String),
    /// The model has more ports per side than [`MAX_PORTS`].
    #[error("the model has {0} ports; a record holds at most {MAX_PORTS} per side")]
    TooManyPorts(usize),
}

fn io(file: &Path) -> impl Fn(std::io::Error) -> RecordError + '_ {
    move |source| RecordError::Io {
        file: file.to_path_buf(),
        cause: source,
    }
}

/// Bytes as lowercase hex (a digest as `meta.json` and a fitted config's header write it).
pub(crate) fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn write_json(p: &Path, v: &serde_json::Value) -> Result<(), RecordError> {
    let text = serde_json::to_string_pretty(v).unwrap_or_default() + "\n";
    std::fs::write(p, text).map_err(io(p))
}
