//! A spec bound to a DBC and the model's ports: every name resolved to an index, every unit
//! and range checked, once, so the per-frame code never looks anything up. An error names
//! the config key it came from.

use super::{
    BindError, CanMap, E2e, MAX_DELAY, MAX_RX, MapError, PortTable, Rx, RxSpec, Tx, TxFault,
    TxSpec, ValueSource, arbitration_key, same_unit,
};
use crate::can::dbc::{Database, Message, Mux};
use crate::can::e2e::{self, Checker, Counter, DataId};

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
                crate::can::dbc::ByteOrder::Intel => cs.start_bit % 8 == 0,
                crate::can::dbc::ByteOrder::Motorola => cs.start_bit % 8 == 7,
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
        (None, crate::can::dbc::Cycle::Ms(c)) => c as f64,
        (None, crate::can::dbc::Cycle::Event) => {
            return Err(MapError::NoPeriod {
                message: m.name.clone(),
                why: "GenMsgCycleTime 0 (an event message)",
            });
        }
        (None, crate::can::dbc::Cycle::Unset) => {
            return Err(MapError::NoPeriod {
                message: m.name.clone(),
                why: "no GenMsgCycleTime",
            });
        }
    };
    let max = crate::can::dbc::MAX_PERIOD_MS as f64;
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

/// A map error at config key `key`.
fn at(key: String) -> impl FnOnce(MapError) -> BindError {
    move |error| BindError {
        key,
        error: Box::new(error),
    }
}

/// What a map binds to: the model's ports, the loop's runtime fields, its cycle.
pub struct MapPorts<'a> {
    /// The ports received signals write (the model's inputs).
    pub inputs: &'a PortTable<'a>,
    /// The ports sent signals read (the model's outputs).
    pub outputs: &'a PortTable<'a>,
    /// The `@fields` a sent signal may carry.
    pub runtime: &'a [&'a str],
    /// The loop's cycle \[ns\]: every sent period is a whole number of them.
    pub cycle_ns: u64,
}

/// One received message's spec compiled (`rx[i]`, the config key `key[i]`): the message, its
/// E2E check, its bindings, period and timeout; and its name.
fn compile_rx(
    db: &Database,
    (key, i): (&str, usize),
    spec: &RxSpec,
    ports: &MapPorts<'_>,
    seen: &mut Vec<(u32, bool)>,
) -> Result<(Rx, String), BindError> {
    let k = |field: &str| format!("{key}[{i}].{field}");
    let (mi, m) = find_message(db, &spec.message).map_err(at(k("message")))?;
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
            bind_port(m, sig, port, ports.inputs).map_err(at(k(&format!("bind.{sig}"))))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let period_ms = period_of(m, spec.period_ms).map_err(at(k("period_ms")))?;
    let timeout_ms = spec.timeout_ms.unwrap_or(20.0 * period_ms);
    if !(timeout_ms.is_finite()
        && timeout_ms > 0.0
        && timeout_ms <= 20.0 * crate::can::dbc::MAX_PERIOD_MS as f64)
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
    let crc = e2e.as_ref().and_then(|e| e.crc).map(|(_, _, kind)| kind);
    Ok((
        Rx {
            msg: mi,
            period_ms,
            e2e,
            checker: Checker::new(spec.max_counter_jump, crc),
            binds,
            timeout_ns: crate::num::saturating_u64(timeout_ms * 1e6),
            last_ok_ns: None,
        },
        m.name.clone(),
    ))
}

/// One sent message's spec compiled (`tx[i]`, the config key `key[i]`).
fn compile_tx(
    db: &Database,
    (key, i): (&str, usize),
    spec: &TxSpec,
    ports: &MapPorts<'_>,
) -> Result<Tx, BindError> {
    let k = |field: &str| format!("{key}[{i}].{field}");
    let (mi, m) = find_message(db, &spec.message).map_err(at(k("message")))?;
    let e2e = e2e_spec(m, &spec.crc, &spec.alive).map_err(at(k("crc")))?;
    let mut binds = Vec::new();
    let mut mux_values = Vec::new();
    for (sig, port) in &spec.bind {
        let key = k(&format!("bind.{sig}"));
        let (si, src) = tx_bind(m, sig, port, ports, key)?;
        if let Some(v) = m.signals[si].tx_mux_value()
            && !mux_values.contains(&v)
        {
            mux_values.push(v);
        }
        binds.push((si, src));
    }
    mux_values.sort_unstable();
    let period_ms = period_of(m, spec.period_ms).map_err(at(k("period_ms")))?;
    let period = (period_ms * 1e6 / ports.cycle_ns as f64).round();
    if !(period >= 1.0 && (period * ports.cycle_ns as f64 - period_ms * 1e6).abs() < 1.0) {
        return Err(BindError {
            key: k("period_ms"),
            error: Box::new(MapError::Invalid {
                message: m.name.clone(),
                reason: format!(
                    "period {period_ms} ms is not a whole number of {} µs cycles",
                    ports.cycle_ns / 1000
                ),
            }),
        });
    }
    Ok(Tx {
        msg: mi,
        dropped: 0,
        period: crate::num::saturating_u64(period),
        e2e,
        counter: Counter::default(),
        binds,
        mux_values,
        mux_pos: 0,
        fault: TxFault::default(),
        ring: vec![None; MAX_DELAY + 1],
        ring_pos: 0,
        ring_filled: 0,
    })
}

/// What a sent signal `sig` of `m` carries: an output port, or a runtime `@field`.
fn tx_bind(
    m: &Message,
    sig: &str,
    port: &str,
    ports: &MapPorts<'_>,
    key: String,
) -> Result<(usize, ValueSource), BindError> {
    Ok(match port.strip_prefix('@') {
        Some(field) => {
            let (si, s) = m.signal(sig).ok_or_else(|| BindError {
                key: key.clone(),
                error: Box::new(MapError::NoSignal {
                    message: m.name.clone(),
                    signal: sig.to_string(),
                }),
            })?;
            if s.mux == Mux::Multiplexor {
                return Err(BindError {
                    key,
                    error: Box::new(MapError::BoundMultiplexor {
                        message: m.name.clone(),
                        signal: sig.to_string(),
                    }),
                });
            }
            let ri = ports
                .runtime
                .iter()
                .position(|f| *f == field)
                .ok_or_else(|| BindError {
                    key: key.clone(),
                    error: Box::new(MapError::NoPort {
                        message: m.name.clone(),
                        signal: sig.to_string(),
                        port: port.to_string(),
                        known: ports
                            .runtime
                            .iter()
                            .map(|f| format!("@{f}"))
                            .collect::<Vec<_>>()
                            .join(", "),
                    }),
                })?;
            (si, ValueSource::Runtime(ri))
        }
        None => {
            let (si, pi) = bind_port(m, sig, port, ports.outputs).map_err(at(key))?;
            (si, ValueSource::Port(pi))
        }
    })
}

impl CanMap {
    /// Compiles the map: `rx` writes `ports.inputs`, `tx` reads `ports.outputs` (and the
    /// runtime fields). `keys` names the config arrays the specs came from (`("rx", "tx")`,
    /// mirrored for the rig's side), so an error points at `rx[2].bind.SIGNAL`.
    pub fn new(
        db: Database,
        rx: &[RxSpec],
        tx: &[TxSpec],
        ports: &MapPorts<'_>,
        keys: (&str, &str),
    ) -> Result<Self, BindError> {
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
            let (r, name) = compile_rx(&db, (keys.0, i), spec, ports, &mut seen)?;
            rxs.push(r);
            rx_names.push(name);
        }
        let mut txs = tx
            .iter()
            .enumerate()
            .map(|(i, spec)| compile_tx(&db, (keys.1, i), spec, ports))
            .collect::<Result<Vec<_>, _>>()?;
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
            foreign: Vec::new(),
        })
    }

    /// Whether any bound message is longer than 8 bytes (it needs a CAN FD socket).
    pub fn needs_fd(&self) -> bool {
        let dlc = |m: usize| self.db.messages[m].dlc > 8;
        self.rx.iter().any(|r| dlc(r.msg)) || self.tx.iter().any(|t| dlc(t.msg))
    }
}
