//! Binding DBC signals to named ports: which frames the node receives (with E2E and a receive
//! watchdog) and which it sends (period, alive counter, CRC, multiplexing), compiled once from
//! config so that per frame it is index arithmetic only — no lookups by name, no allocation.
//!
//! The map is symmetric: the emulator receives the rig's commands and sends forces; the
//! replayer playing the rig does the opposite with the same code.

use std::collections::BTreeMap;

use serde::Deserialize;
use thiserror::Error;

use super::Sent;
use super::dbc::{Database, Message, Mux};
use super::e2e::{self, Checker, Counter, DataId, Verdict};
use super::frame::Frame;

/// One received message as config writes it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RxSpec {
    /// DBC message name. Required.
    pub message: String,
    /// The period the rig sends this message at \[ms\]: overrides the DBC's `GenMsgCycleTime`,
    /// and is required where the DBC gives none (or marks an event message). The rig player
    /// sends at it, the bus load counts it, the watchdog's default follows it.
    pub period_ms: Option<f64>,
    /// Receive watchdog \[ms\]: no valid frame for this long flags a timeout. Default: 20× the
    /// period.
    pub timeout_ms: Option<f64>,
    /// Name of the CRC signal: 8 bits (CRC-8/SAE-J1850) or 16 bits (CRC-16/CCITT-FALSE), on
    /// whole bytes. Default: none (no E2E).
    pub crc: Option<String>,
    /// Name of the 4-bit alive counter signal; required with `crc`.
    pub alive: Option<String>,
    /// Largest accepted alive-counter step (frames lost + 1). Default 2.
    #[serde(default = "two")]
    pub max_counter_jump: u8,
    /// Signal name → port name.
    #[serde(default)]
    pub bind: BTreeMap<String, String>,
}

/// One sent message as config writes it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TxSpec {
    /// DBC message name. Required.
    pub message: String,
    /// Send period \[ms\], a whole number of cycles: overrides the DBC's `GenMsgCycleTime`,
    /// required where the DBC gives none (or marks an event message).
    pub period_ms: Option<f64>,
    /// CRC signal to fill (see [`RxSpec::crc`]). Default: none.
    pub crc: Option<String>,
    /// Alive counter signal to count. Default: none.
    pub alive: Option<String>,
    /// Signal name → port name, or `@field` for a runtime value (`@state`, `@cycle`, …).
    #[serde(default)]
    pub bind: BTreeMap<String, String>,
}

fn two() -> u8 {
    2
}

/// Why a binding is refused; [`BindError`] says where.
#[derive(Debug, Error, PartialEq)]
pub enum MapError {
    #[error("message `{0}` is not in the DBC")]
    NoMessage(String),
    #[error("message {message} (DBC line {line}): {text}{more}")]
    Defective {
        message: String,
        line: usize,
        text: String,
        /// ` (and N more defects)`, or empty.
        more: String,
    },
    #[error(
        "message {message}, signal {signal}: the multiplexor belongs to the map (it is written \
         from the bound multiplexed signals), so it cannot be bound"
    )]
    BoundMultiplexor { message: String, signal: String },
    #[error("message {message} has no period: the DBC gives {why}; set `period_ms` in its entry")]
    NoPeriod { message: String, why: &'static str },
    #[error("{count} receive messages: at most {max} (one timeout flag bit each)")]
    TooManyRx { count: usize, max: usize },
    #[error("message {message}: no signal `{signal}` in the DBC")]
    NoSignal { message: String, signal: String },
    #[error("message {message}, signal {signal}: no port `{port}` (known: {known})")]
    NoPort {
        message: String,
        signal: String,
        port: String,
        known: String,
    },
    #[error(
        "message {message}, signal {signal}: unit `{dbc}` in the DBC but `{port_unit}` on port {port}"
    )]
    Unit {
        message: String,
        signal: String,
        port: String,
        dbc: String,
        port_unit: String,
    },
    #[error("message {message}: {reason}")]
    Invalid { message: String, reason: String },
}

/// Compares units loosely: `N·m` = `Nm` = `N.m`, case-insensitive.
pub fn same_unit(a: &str, b: &str) -> bool {
    let norm = |s: &str| -> String {
        s.chars()
            .filter(|c| !matches!(c, '·' | '.' | ' ' | '*'))
            .flat_map(char::to_lowercase)
            .collect()
    };
    norm(a) == norm(b)
}

/// A refused binding and the config key it came from (`rx[0].bind.VERT_Z_MM_SP`).
#[derive(Debug, Error, PartialEq)]
#[error("key `{key}`: {error}")]
pub struct BindError {
    pub key: String,
    pub error: Box<MapError>,
}

/// The most receive messages a map takes: the width of the timeout bit masks.
pub const MAX_RX: usize = 32;

struct E2e {
    /// CRC signal, the first byte it occupies and its kind (by width); `None` for a message
    /// with an alive counter only.
    crc: Option<(usize, usize, e2e::Crc)>,
    alive: usize,
    data_id: DataId,
}

struct Rx {
    msg: usize,
    period_ms: f64,
    e2e: Option<E2e>,
    checker: Checker,
    binds: Vec<(usize, usize)>,
    timeout_ns: u64,
    last_ok_ns: Option<u64>,
}

/// Where a sent signal's value comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueSource {
    /// Index into the model's outputs.
    Port(usize),
    /// Index into the runtime values handed to [`CanMap::encode_due`].
    Runtime(usize),
}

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

/// A sent message as fault injection sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct TxMessage {
    pub name: String,
    pub signals: Vec<String>,
    pub crc: bool,
    pub alive: bool,
}

/// The most periods a delay fault may hold a message back.
pub const MAX_DELAY: usize = 64;

/// Faults injected into one sent message, set by the loop each cycle. `Copy`, so setting it
/// never allocates.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TxFault {
    /// Not sent at all.
    pub drop: bool,
    /// Each frame goes out this many of its periods late (0: on time), at most [`MAX_DELAY`].
    pub delay: u16,
    /// The alive counter does not advance.
    pub freeze_alive: bool,
    /// The CRC goes out wrong (one bit flipped).
    pub corrupt_crc: bool,
    /// A signal (by name index in the message) goes out at this physical value.
    pub stick: Option<(usize, f64)>,
}

/// What happened to a received frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RxOutcome {
    /// Decoded into the inputs; `clamped` if a value was outside its DBC range.
    Accepted { rx: usize, clamped: bool },
    /// Rejected by E2E; no signal changed.
    Rejected { rx: usize, verdict: Verdict },
    /// An ID the map does not receive.
    Unknown,
}

/// A DBC bound to a model's ports: which signals of which messages carry which port, with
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
}

fn e2e_spec(
    m: &Message,
    crc: &Option<String>,
    alive: &Option<String>,
) -> Result<Option<E2e>, MapError> {
    let invalid = |reason: String| MapError::Invalid {
        message: m.name.clone(),
        reason,
    };
    let alive_sig = |a: &String| -> Result<usize, MapError> {
        let (ai, asg) = m.signal(a).ok_or_else(|| MapError::NoSignal {
            message: m.name.clone(),
            signal: a.clone(),
        })?;
        if asg.size != 4 {
            return Err(invalid(format!("alive counter {a} must be 4 bits")));
        }
        Ok(ai)
    };
    match (crc, alive) {
        (None, None) => Ok(None),
        (None, Some(a)) => Ok(Some(E2e {
            crc: None,
            alive: alive_sig(a)?,
            data_id: DataId::of_frame(m.id, m.extended),
        })),
        (Some(c), Some(a)) => {
            let (ci, cs) = m.signal(c).ok_or_else(|| MapError::NoSignal {
                message: m.name.clone(),
                signal: c.clone(),
            })?;
            // Both widths occupy whole bytes: Intel starts at a byte's bit 0 and runs up,
            // Motorola starts at a byte's bit 7 (its MSB) and runs into the next byte.
            let aligned = match cs.order {
                super::dbc::ByteOrder::Intel => cs.start_bit % 8 == 0,
                super::dbc::ByteOrder::Motorola => cs.start_bit % 8 == 7,
            };
            let kind = e2e::Crc::for_width(cs.size)
                .filter(|_| aligned)
                .ok_or_else(|| {
                    invalid(format!(
                        "CRC signal {c} must be 8 bits (CRC-8/SAE-J1850) or 16 bits \
                     (CRC-16/CCITT-FALSE) on whole bytes"
                    ))
                })?;
            Ok(Some(E2e {
                crc: Some((ci, cs.start_bit as usize / 8, kind)),
                alive: alive_sig(a)?,
                data_id: DataId::of_frame(m.id, m.extended),
            }))
        }
        (Some(_), None) => Err(invalid("a CRC needs an alive counter (`alive`)".into())),
    }
}

/// The order CAN arbitration gives frames, lowest first: the 11-bit base ID decides, a
/// standard frame beats an extended one with the same base (its RTR bit is dominant where
/// the extended frame's SRR is recessive), then the extended ID's other 18 bits.
pub fn arbitration_key(id: u32, extended: bool) -> (u32, bool, u32) {
    if extended {
        (id >> 18, true, id & 0x3_FFFF)
    } else {
        (id, false, 0)
    }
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

/// The bound message: it must exist and be free of defects.
fn find_message<'a>(db: &'a Database, name: &str) -> Result<(usize, &'a Message), MapError> {
    let (i, m) = db
        .messages
        .iter()
        .enumerate()
        .find(|(_, m)| m.name == name)
        .ok_or_else(|| MapError::NoMessage(name.to_string()))?;
    if let Some(d) = m.defects.first() {
        return Err(MapError::Defective {
            message: m.name.clone(),
            line: d.line,
            text: d.text.clone(),
            more: match m.defects.len() {
                1 => String::new(),
                n => format!(" (and {} more defects)", n - 1),
            },
        });
    }
    Ok((i, m))
}

/// The message's period [ms]: the config's, else the DBC's cycle time; range-checked.
fn period_of(m: &Message, configured: Option<f64>) -> Result<f64, MapError> {
    let ms = match (configured, m.cycle) {
        (Some(p), _) => p,
        (None, super::dbc::Cycle::Ms(c)) => c as f64,
        (None, super::dbc::Cycle::Event) => {
            return Err(MapError::NoPeriod {
                message: m.name.clone(),
                why: "GenMsgCycleTime 0 (an event message)",
            });
        }
        (None, super::dbc::Cycle::Unset) => {
            return Err(MapError::NoPeriod {
                message: m.name.clone(),
                why: "no GenMsgCycleTime",
            });
        }
    };
    let max = super::dbc::MAX_PERIOD_MS as f64;
    if !(ms.is_finite() && ms > 0.0 && ms <= max) {
        return Err(MapError::Invalid {
            message: m.name.clone(),
            reason: format!("period_ms = {ms}: must be > 0 and at most {max} (one hour)"),
        });
    }
    Ok(ms)
}

/// Resolves `sig` in `m` and `port` in `ports`, checking that their units agree.
fn bind_port(
    m: &Message,
    sig: &str,
    port: &str,
    ports: &PortTable,
) -> Result<(usize, usize), MapError> {
    let (si, s) = m.signal(sig).ok_or_else(|| MapError::NoSignal {
        message: m.name.clone(),
        signal: sig.to_string(),
    })?;
    if s.mux == Mux::Multiplexor {
        return Err(MapError::BoundMultiplexor {
            message: m.name.clone(),
            signal: sig.to_string(),
        });
    }
    let (pi, unit) = ports.find(port).ok_or_else(|| MapError::NoPort {
        message: m.name.clone(),
        signal: sig.to_string(),
        port: port.to_string(),
        known: ports.known(),
    })?;
    if !same_unit(&s.unit, unit) {
        return Err(MapError::Unit {
            message: m.name.clone(),
            signal: sig.to_string(),
            port: port.to_string(),
            dbc: s.unit.clone(),
            port_unit: unit.to_string(),
        });
    }
    Ok((si, pi))
}

impl CanMap {
    /// Compiles the map. `inputs` are the ports received signals write, `outputs` those sent
    /// signals read; `runtime` names the `@fields` a sent signal may carry. `keys` names the
    /// config arrays the specs came from (`("rx", "tx")`, mirrored for the rig's side), so an
    /// error points at `rx[2].bind.SIGNAL`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        db: Database,
        rx: &[RxSpec],
        tx: &[TxSpec],
        inputs: &PortTable,
        outputs: &PortTable,
        runtime: &[&str],
        cycle_ns: u64,
        keys: (&str, &str),
    ) -> Result<Self, BindError> {
        let at = |key: String| {
            move |error: MapError| BindError {
                key,
                error: Box::new(error),
            }
        };
        if rx.len() > MAX_RX {
            return Err(BindError {
                key: keys.0.to_string(),
                error: Box::new(MapError::TooManyRx {
                    count: rx.len(),
                    max: MAX_RX,
                }),
            });
        }
        let mut rxs = Vec::new();
        let mut rx_names = Vec::new();
        let mut seen: Vec<(u32, bool)> = Vec::new();
        for (i, spec) in rx.iter().enumerate() {
            let k = |field: &str| format!("{}[{i}].{field}", keys.0);
            let (mi, m) = find_message(&db, &spec.message).map_err(at(k("message")))?;
            if seen.contains(&(m.id, m.extended)) {
                return Err(BindError {
                    key: k("message"),
                    error: Box::new(MapError::Invalid {
                        message: m.name.clone(),
                        reason: "received twice: each message may appear once".into(),
                    }),
                });
            }
            seen.push((m.id, m.extended));
            let e2e = e2e_spec(m, &spec.crc, &spec.alive).map_err(at(k("crc")))?;
            let binds = spec
                .bind
                .iter()
                .map(|(sig, port)| {
                    bind_port(m, sig, port, inputs).map_err(at(k(&format!("bind.{sig}"))))
                })
                .collect::<Result<Vec<_>, _>>()?;
            let period_ms = period_of(m, spec.period_ms).map_err(at(k("period_ms")))?;
            let timeout_ms = spec.timeout_ms.unwrap_or(20.0 * period_ms);
            if !(timeout_ms.is_finite()
                && timeout_ms > 0.0
                && timeout_ms <= 20.0 * super::dbc::MAX_PERIOD_MS as f64)
            {
                return Err(BindError {
                    key: k("timeout_ms"),
                    error: Box::new(MapError::Invalid {
                        message: m.name.clone(),
                        reason: format!("timeout_ms = {timeout_ms}: must be > 0 and finite"),
                    }),
                });
            }
            if !(1..=14).contains(&spec.max_counter_jump) {
                return Err(BindError {
                    key: k("max_counter_jump"),
                    error: Box::new(MapError::Invalid {
                        message: m.name.clone(),
                        reason: format!(
                            "max_counter_jump = {}: must be 1…14 (the counter counts 0…14)",
                            spec.max_counter_jump
                        ),
                    }),
                });
            }
            rx_names.push(m.name.clone());
            let crc = e2e.as_ref().and_then(|e| e.crc).map(|(_, _, kind)| kind);
            rxs.push(Rx {
                msg: mi,
                period_ms,
                e2e,
                checker: Checker::new(spec.max_counter_jump, crc),
                binds,
                timeout_ns: (timeout_ms * 1e6) as u64,
                last_ok_ns: None,
            });
        }
        let mut txs = Vec::new();
        for (i, spec) in tx.iter().enumerate() {
            let k = |field: &str| format!("{}[{i}].{field}", keys.1);
            let (mi, m) = find_message(&db, &spec.message).map_err(at(k("message")))?;
            let e2e = e2e_spec(m, &spec.crc, &spec.alive).map_err(at(k("crc")))?;
            let mut binds = Vec::new();
            let mut mux_values = Vec::new();
            for (sig, port) in &spec.bind {
                let key = k(&format!("bind.{sig}"));
                let (si, src) =
                    match port.strip_prefix('@') {
                        Some(field) => {
                            let (si, s) = m.signal(sig).ok_or_else(|| BindError {
                                key: key.clone(),
                                error: Box::new(MapError::NoSignal {
                                    message: m.name.clone(),
                                    signal: sig.clone(),
                                }),
                            })?;
                            if s.mux == Mux::Multiplexor {
                                return Err(BindError {
                                    key,
                                    error: Box::new(MapError::BoundMultiplexor {
                                        message: m.name.clone(),
                                        signal: sig.clone(),
                                    }),
                                });
                            }
                            let ri = runtime.iter().position(|f| *f == field).ok_or_else(|| {
                                BindError {
                                    key: key.clone(),
                                    error: Box::new(MapError::NoPort {
                                        message: m.name.clone(),
                                        signal: sig.clone(),
                                        port: port.clone(),
                                        known: runtime
                                            .iter()
                                            .map(|f| format!("@{f}"))
                                            .collect::<Vec<_>>()
                                            .join(", "),
                                    }),
                                }
                            })?;
                            (si, ValueSource::Runtime(ri))
                        }
                        None => {
                            let (si, pi) = bind_port(m, sig, port, outputs).map_err(at(key))?;
                            (si, ValueSource::Port(pi))
                        }
                    };
                if let Some(v) = m.signals[si].tx_mux_value()
                    && !mux_values.contains(&v)
                {
                    mux_values.push(v);
                }
                binds.push((si, src));
            }
            mux_values.sort_unstable();
            let period_ms = period_of(m, spec.period_ms).map_err(at(k("period_ms")))?;
            let period = (period_ms * 1e6 / cycle_ns as f64).round();
            if !(period >= 1.0 && (period * cycle_ns as f64 - period_ms * 1e6).abs() < 1.0) {
                return Err(BindError {
                    key: k("period_ms"),
                    error: Box::new(MapError::Invalid {
                        message: m.name.clone(),
                        reason: format!(
                            "period {period_ms} ms is not a whole number of {} µs cycles",
                            cycle_ns / 1000
                        ),
                    }),
                });
            }
            txs.push(Tx {
                msg: mi,
                dropped: 0,
                period: period as u64,
                e2e,
                counter: Counter::default(),
                binds,
                mux_values,
                mux_pos: 0,
                fault: TxFault::default(),
                ring: vec![None; MAX_DELAY + 1],
                ring_pos: 0,
                ring_filled: 0,
            });
        }
        txs.sort_by_key(|t| arbitration_key(db.messages[t.msg].id, db.messages[t.msg].extended));
        let mut rx_index: Vec<(u32, bool, usize)> = rxs
            .iter()
            .enumerate()
            .map(|(i, r)| (db.messages[r.msg].id, db.messages[r.msg].extended, i))
            .collect();
        rx_index.sort_unstable();
        Ok(Self {
            db,
            rx: rxs,
            tx: txs,
            rx_index,
            rx_names,
            trust_first: false,
        })
    }

    /// Whether any bound message is longer than 8 bytes (it needs a CAN FD socket).
    pub fn needs_fd(&self) -> bool {
        let dlc = |m: usize| self.db.messages[m].dlc > 8;
        self.rx.iter().any(|r| dlc(r.msg)) || self.tx.iter().any(|t| dlc(t.msg))
    }

    /// For decoding a recorded log: the first frame of each message is accepted rather than
    /// taken as the start of a sequence (every later rule stays).
    pub fn trust_first_frames(&mut self) {
        self.trust_first = true;
    }

    pub fn rx_names(&self) -> &[String] {
        &self.rx_names
    }

    pub fn rx_count(&self) -> usize {
        self.rx.len()
    }

    /// The received frame's E2E check and, if it passes, its bound signals into `inputs`.
    pub fn on_frame(&mut self, f: &Frame, now_ns: u64, inputs: &mut [f64]) -> RxOutcome {
        let key = (f.raw_id(), f.is_extended());
        let Ok(pos) = self
            .rx_index
            .binary_search_by(|(id, ext, _)| (*id, *ext).cmp(&key))
        else {
            return RxOutcome::Unknown;
        };
        let ri = self.rx_index[pos].2;
        let rx = &mut self.rx[ri];
        let m = &self.db.messages[rx.msg];
        let data = f.data();
        if data.len() < m.dlc as usize {
            return RxOutcome::Rejected {
                rx: ri,
                verdict: Verdict::BadCrc,
            };
        }
        if let Some(e) = &rx.e2e {
            let counter = m.signals[e.alive].get_raw(data) as u8;
            let v = match e.crc {
                Some((ci, byte, kind)) => {
                    let sent = m.signals[ci].get_raw(data);
                    let computed = kind.compute(&e.data_id, &data[..m.dlc as usize], byte);
                    rx.checker.check(sent == u64::from(computed), counter)
                }
                None => rx.checker.check_counter(counter),
            };
            if v == Verdict::NoSequence && self.trust_first && !rx.checker.synchronised() {
                rx.checker.adopt(counter);
            } else if v != Verdict::Ok {
                return RxOutcome::Rejected { rx: ri, verdict: v };
            }
        }
        let mut clamped = false;
        for &(si, pi) in &rx.binds {
            let s = &m.signals[si];
            if !m.present(s, data) {
                continue;
            }
            let (v, c) = s.decode(data);
            clamped |= c;
            if let Some(slot) = inputs.get_mut(pi) {
                *slot = v;
            }
        }
        rx.last_ok_ns = Some(now_ns);
        RxOutcome::Accepted { rx: ri, clamped }
    }

    /// Bit i set: receive message i has had no valid frame within its timeout (or never).
    pub fn timeouts(&self, now_ns: u64) -> u32 {
        let mut bits = 0;
        for (i, r) in self.rx.iter().enumerate() {
            let stale = match r.last_ok_ns {
                None => true,
                Some(t) => now_ns.saturating_sub(t) > r.timeout_ns,
            };
            if stale && i < 32 {
                bits |= 1 << i;
            }
        }
        bits
    }

    /// Bit i set: receive message i has never been valid.
    pub fn never_seen(&self) -> u32 {
        self.rx.iter().enumerate().fold(0, |b, (i, r)| {
            if r.last_ok_ns.is_none() && i < 32 {
                b | 1 << i
            } else {
                b
            }
        })
    }

    pub fn reset_rx(&mut self) {
        for r in &mut self.rx {
            r.last_ok_ns = None;
            r.checker.reset();
        }
    }

    /// Encodes every message due in `cycle` and hands each frame to `send`, which takes them
    /// all (a recorder, a test). Returns whether a value had to be clamped to its signal
    /// range.
    pub fn encode_due(
        &mut self,
        cycle: u64,
        outputs: &[f64],
        runtime: &[f64],
        mut send: impl FnMut(&Frame),
    ) -> bool {
        self.transmit_due(cycle, outputs, runtime, |f| {
            send(f);
            Sent::Queued
        })
    }

    /// As [`Self::encode_due`] onto a bus that may refuse: messages go in CAN arbitration
    /// order (the highest-priority ID first, so the fast force frame is queued before any
    /// slower message of the cycle), and once `send` returns [`Sent::Dropped`] the rest of
    /// the cycle's messages are not tried — the queue is full, they are counted as dropped
    /// per message ([`Self::tx_drops`]) and go at their next period.
    pub fn transmit_due(
        &mut self,
        cycle: u64,
        outputs: &[f64],
        runtime: &[f64],
        mut send: impl FnMut(&Frame) -> Sent,
    ) -> bool {
        let mut clamped = false;
        let mut full = false;
        for tx in &mut self.tx {
            if !cycle.is_multiple_of(tx.period) {
                continue;
            }
            if tx.fault.drop {
                continue;
            }
            if full {
                tx.dropped += 1;
                continue;
            }
            let m = &self.db.messages[tx.msg];
            let Ok(mut f) = Frame::new(m.id, m.extended, &[0u8; 64][..m.dlc as usize]) else {
                continue;
            };
            let data = f.data_mut();
            let mux = if tx.mux_values.is_empty() {
                None
            } else {
                let v = tx.mux_values[tx.mux_pos % tx.mux_values.len()];
                tx.mux_pos = tx.mux_pos.wrapping_add(1);
                if let Some(ms) = m.multiplexor() {
                    ms.set_raw(data, v);
                }
                Some(v)
            };
            for &(si, src) in &tx.binds {
                let s = &m.signals[si];
                if let (Mux::Multiplexed(_), Some(cur)) = (s.mux, mux)
                    && s.tx_mux_value() != Some(cur)
                {
                    continue;
                }
                let v = match src {
                    // Bound against the model's own port table; a slice that does not
                    // match (a drift) goes out as "not available", never as a plausible 0.
                    ValueSource::Port(i) => outputs.get(i).copied().unwrap_or(f64::NAN),
                    ValueSource::Runtime(i) => runtime.get(i).copied().unwrap_or(f64::NAN),
                };
                clamped |= s.encode(data, v);
            }
            if let Some((si, v)) = tx.fault.stick
                && let Some(s) = m.signals.get(si)
            {
                s.encode(data, v);
            }
            if let Some(e) = &tx.e2e {
                let c = if tx.fault.freeze_alive {
                    tx.counter.current()
                } else {
                    tx.counter.advance()
                };
                m.signals[e.alive].set_raw(data, c as u64);
                if let Some((ci, byte, kind)) = e.crc {
                    let mut crc = kind.compute(&e.data_id, data, byte);
                    if tx.fault.corrupt_crc {
                        crc ^= 1;
                    }
                    m.signals[ci].set_raw(data, u64::from(crc));
                }
            }
            // A delayed message sends what it encoded `delay` periods ago (nothing until the
            // ring has it): its sequence intact, its content late. Without a delay the ring
            // is left alone (and forgotten, so a new delay starts empty).
            let f = if tx.fault.delay == 0 {
                tx.ring_filled = 0;
                f
            } else {
                let slots = tx.ring.len();
                tx.ring[tx.ring_pos] = Some(f);
                tx.ring_filled = (tx.ring_filled + 1).min(slots);
                let due = usize::from(tx.fault.delay).min(slots - 1);
                let out = tx.ring[(tx.ring_pos + slots - due) % slots];
                tx.ring_pos = (tx.ring_pos + 1) % slots;
                match out.filter(|_| tx.ring_filled > due) {
                    Some(f) => f,
                    None => continue,
                }
            };
            if send(&f) == Sent::Dropped {
                tx.dropped += 1;
                full = true;
            }
        }
        clamped
    }

    /// Sets the injected faults of every sent message, in [`Self::tx_names`] order (a slice
    /// of another length sets as far as both reach).
    pub fn set_tx_faults(&mut self, faults: &[TxFault]) {
        for (tx, f) in self.tx.iter_mut().zip(faults) {
            tx.fault = *f;
        }
    }

    /// The sent messages in send order: name, signals, and whether they carry a CRC and an
    /// alive counter (what a fault may act on).
    pub fn tx_messages(&self) -> Vec<TxMessage> {
        self.tx
            .iter()
            .map(|t| {
                let m = &self.db.messages[t.msg];
                TxMessage {
                    name: m.name.clone(),
                    signals: m.signals.iter().map(|s| s.name.clone()).collect(),
                    crc: t.e2e.as_ref().is_some_and(|e| e.crc.is_some()),
                    alive: t.e2e.is_some(),
                }
            })
            .collect()
    }

    /// The sent messages' names, in send (arbitration) order.
    pub fn tx_names(&self) -> Vec<String> {
        self.tx
            .iter()
            .map(|t| self.db.messages[t.msg].name.clone())
            .collect()
    }

    /// The index of signal `name` in sent message `tx` (send order), if it has it.
    pub fn tx_signal(&self, tx: usize, name: &str) -> Option<usize> {
        let t = self.tx.get(tx)?;
        self.db.messages[t.msg]
            .signals
            .iter()
            .position(|s| s.name == name)
    }

    /// (message name, frames the bus did not take) of every sent message, in send order.
    pub fn tx_drops(&self) -> Vec<(String, u64)> {
        self.tx
            .iter()
            .map(|t| (self.db.messages[t.msg].name.clone(), t.dropped))
            .collect()
    }

    /// Bus load (a fraction of the time) of the sent and received messages at their periods,
    /// at `nominal` bit/s and a CAN FD data phase at `data` bit/s where given.
    pub fn bus_load(&self, cycle_ns: u64, nominal: f64, data: Option<f64>) -> f64 {
        let per_s = 1e9 / cycle_ns as f64;
        let time = |msg: usize| self.db.messages[msg].wire_time_s(nominal, data);
        let tx: f64 = self
            .tx
            .iter()
            .map(|t| time(t.msg) * per_s / t.period as f64)
            .sum();
        let rx: f64 = self
            .rx
            .iter()
            .map(|r| time(r.msg) * 1000.0 / r.period_ms)
            .sum();
        tx + rx
    }

    /// Frames sent per second, every message at its period.
    pub fn tx_frames_per_s(&self, cycle_ns: u64) -> f64 {
        let per_s = 1e9 / cycle_ns as f64;
        self.tx.iter().map(|t| per_s / t.period as f64).sum()
    }

    /// Number of sent messages: the most frames one cycle can send.
    pub fn tx_count(&self) -> usize {
        self.tx.len()
    }

    /// (message name, period \[ms\], payload bytes) of every received message.
    pub fn rx_table(&self) -> Vec<(String, f64, usize)> {
        self.rx
            .iter()
            .map(|r| {
                let m = &self.db.messages[r.msg];
                (m.name.clone(), r.period_ms, usize::from(m.dlc))
            })
            .collect()
    }

    /// (message name, period \[ms\], payload bytes) of every sent message.
    pub fn tx_table(&self, cycle_ns: u64) -> Vec<(String, f64, usize)> {
        self.tx
            .iter()
            .map(|t| {
                let m = &self.db.messages[t.msg];
                (
                    m.name.clone(),
                    t.period as f64 * cycle_ns as f64 / 1e6,
                    usize::from(m.dlc),
                )
            })
            .collect()
    }

    /// The worst-case wire time \[s\] of message `name` (see [`crate::can::dbc::Message::wire_time_s`]).
    pub fn wire_time_s(&self, name: &str, nominal: f64, data: Option<f64>) -> Option<f64> {
        self.db
            .messages
            .iter()
            .find(|m| m.name == name)
            .map(|m| m.wire_time_s(nominal, data))
    }
}
