//! Binding DBC signals to named ports: which frames the node receives (with E2E and a receive
//! watchdog) and which it sends (period, alive counter, CRC, multiplexing), compiled once from
//! config so that per frame it is index arithmetic only — no lookups by name, no allocation.
//!
//! The map is symmetric: the emulator receives the rig's commands and sends forces; the
//! replayer playing the rig does the opposite with the same code.
//!
//! Rooms: `spec` (the config's view of a message), `binding` (a spec bound to a DBC and
//! the ports, checked once), `rx` (received frames into ports, E2E and watchdog), `tx`
//! (ports into frames, periods, counters, injected faults), `load` (what the map puts on
//! the wire). This module holds the compiled map's data, which all of them share.

mod binding;
mod load;
mod rx;
mod spec;
mod tx;

pub use binding::MapPorts;
pub use load::arbitration_key;
pub use rx::RxOutcome;
pub use spec::{RxSpec, TxSpec};
pub use tx::{MAX_DELAY, TxFault, TxMessage, ValueSource};

use thiserror::Error;

use super::e2e::{self, Checker, Counter, DataId};
use super::frame::Frame;
use crate::can::dbc::Database;

/// Why a binding is refused; [`BindError`] says where.
#[derive(Debug, Error, PartialEq)]
pub enum MapError {
    /// No message of that name in the DBC (the name it was given).
    #[error("message `{0}` is not in the DBC")]
    NoMessage(String),
    /// The DBC's definition of the message has a defect (overlapping signals, a signal past
    /// the frame's end, …) that would make frames wrong on the bus.
    #[error("message {message} (DBC line {line}): {text}{more}")]
    Defective {
        /// The message.
        message: String,
        /// DBC line of the first defect.
        line: usize,
        /// The first defect.
        text: String,
        /// ` (and N more defects)`, or empty.
        more: String,
    },
    /// The config binds a multiplexor signal, which the map writes itself.
    #[error(
        "message {message}, signal {signal}: the multiplexor belongs to the map (it is written \
         from the bound multiplexed signals), so it cannot be bound"
    )]
    BoundMultiplexor {
        /// The message.
        message: String,
        /// The multiplexor signal.
        signal: String,
    },
    /// Neither the DBC nor the config gives the message a period.
    #[error("message {message} has no period: the DBC gives {why}; set `period_ms` in its entry")]
    NoPeriod {
        /// The message.
        message: String,
        /// What the DBC gives instead (`no GenMsgCycleTime`, `an event message`).
        why: &'static str,
    },
    /// More receive messages than [`MAX_RX`].
    #[error("{count} receive messages: at most {max} (one timeout flag bit each)")]
    TooManyRx {
        /// Receive messages configured.
        count: usize,
        /// [`MAX_RX`].
        max: usize,
    },
    /// A bound signal the message does not have.
    #[error("message {message}: no signal `{signal}` in the DBC")]
    NoSignal {
        /// The message.
        message: String,
        /// The signal asked for.
        signal: String,
    },
    /// A signal bound to a port the model does not have.
    #[error("message {message}, signal {signal}: no port `{port}` (known: {known})")]
    NoPort {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// The port asked for.
        port: String,
        /// The ports there are, comma-separated.
        known: String,
    },
    /// The signal's DBC unit is not the port's unit (compared by [`same_unit`]).
    #[error(
        "message {message}, signal {signal}: unit `{dbc}` in the DBC but `{port_unit}` on port {port}"
    )]
    Unit {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// The port.
        port: String,
        /// The signal's unit in the DBC.
        dbc: String,
        /// The port's unit.
        port_unit: String,
    },
    /// Any other refusal of the message (E2E signals of the wrong width, a bad period, …).
    #[error("message {message}: {reason}")]
    Invalid {
        /// The message.
        message: String,
        /// Why, with the values.
        reason: String,
    },
}

pub use leafhil_model::units::same_unit;

/// A refused binding and the config key it came from (`rx[0].bind.VERT_Z_MM_SP`).
#[derive(Debug, Error, PartialEq)]
#[error("key `{key}`: {error}")]
pub struct BindError {
    /// The config key (`rx[0].bind.VERT_Z_MM_SP`, `tx[1].period_ms`).
    pub key: String,
    /// What is wrong there.
    pub error: Box<MapError>,
}

/// The most receive messages a map takes: the width of the timeout bit masks.
pub const MAX_RX: usize = 32;

#[derive(Clone)]
struct E2e {
    /// CRC signal, the first byte it occupies and its kind (by width); `None` for a message
    /// with an alive counter only.
    crc: Option<(usize, usize, e2e::Crc)>,
    alive: usize,
    data_id: DataId,
}

#[derive(Clone)]
struct Rx {
    msg: usize,
    period_ms: f64,
    e2e: Option<E2e>,
    checker: Checker,
    binds: Vec<(usize, usize)>,
    timeout_ns: u64,
    last_ok_ns: Option<u64>,
}

#[derive(Clone)]
struct Tx {
    msg: usize,
    /// Frames of this message the bus did not take (full queue, bus error).
    dropped: u64,
    period: u64,
    e2e: Option<E2e>,
    counter: Counter,
    binds: Vec<(usize, ValueSource)>,
    mux_values: Vec<u64>,
    mux_pos: usize,
    /// Injected faults on this message (the operator's console), none normally.
    fault: TxFault,
    /// The frames of the last [`MAX_DELAY`] periods, for a delay fault (allocated once).
    ring: Vec<Option<Frame>>,
    ring_pos: usize,
    /// Frames in the ring since the delay began.
    ring_filled: usize,
}

/// the E2E (CRC, alive counter) of each message. One side encodes the ports it sends, the
/// other decodes them into its own — the emulator's map and the rig's are the two ends.
///
/// ```
/// use leafhil::config;
/// use std::path::Path;
///
/// let h = config::hil::load(Path::new("../../config/hil.toml")).unwrap();
/// let model = config::load(&h.model_path).unwrap().into_model();
/// let mut emu = h.emulator_map(model.as_ref(), model.step_ns()).unwrap();
/// let mut rig = h.rig_map(model.as_ref(), model.step_ns()).unwrap();
/// let fz = model.output_index("z.fz_n").unwrap();
/// let mut out = vec![0.0; model.outputs().len()];
/// out[fz] = 12_345.0;
/// let mut frames = Vec::new();
/// emu.encode_due(0, &out, &[0.0; 64], |f| frames.push(*f));
/// // The rig decodes what the emulator sent, to the DBC's 5 N resolution.
/// let mut got = vec![f64::NAN; model.outputs().len()];
/// for f in &frames {
///     let _ = rig.on_frame(f, 0, &mut got);
/// }
/// assert_eq!(got[fz], 12_345.0);
/// ```
///
/// A clone is the map as it stands, counters and all: a fresh copy of a freshly bound map
/// costs no second binding.
#[derive(Clone)]
pub struct CanMap {
    /// The DBC the map was bound from.
    pub db: Database,
    rx: Vec<Rx>,
    tx: Vec<Tx>,
    /// Receive message index by (id, extended), kept sorted for a binary search.
    rx_index: Vec<(u32, bool, usize)>,
    rx_names: Vec<String>,
    /// Accept the first frame of a sequence (decoding a recorded log, not a live bus).
    trust_first: bool,
    /// IDs another protocol on the bus uses ([`CanMap::share_bus_with`]).
    foreign: Vec<(u32, bool)>,
}

/// Port lookup for binding: name → (index, unit).
pub struct PortTable<'a> {
    /// (name, unit) of each port, in port order.
    pub names: Vec<(&'a str, &'a str)>,
}

impl<'a> PortTable<'a> {
    /// The table of a model's ports (its `inputs()` or `outputs()`): the one place a port
    /// list becomes names and units.
    pub fn of(ports: &'a [crate::model::Port]) -> Self {
        Self {
            names: ports.iter().map(|p| (p.name.as_str(), p.unit)).collect(),
        }
    }
}

impl PortTable<'_> {
    fn find(&self, name: &str) -> Option<(usize, &str)> {
        self.names
            .iter()
            .position(|(n, _)| *n == name)
            .map(|i| (i, self.names[i].1))
    }
    fn known(&self) -> String {
        let v: Vec<&str> = self.names.iter().map(|(n, _)| *n).collect();
        v.join(", ")
    }
}
