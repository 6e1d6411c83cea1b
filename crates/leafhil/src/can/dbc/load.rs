//! Reading a DBC: bytes → text (UTF-8, else cp1252), `can-dbc` for the grammar, and a line
//! scan of our own for what `can-dbc` does not keep — the line of every `BO_`, `SG_` and
//! attribute, and the message ID exactly as written (`can-dbc` keeps 16 bits of an 11-bit ID,
//! so `BO_ 65792` would read as 0x100). Every number is range-checked before it is narrowed.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use thiserror::Error;

use super::{ByteOrder, Cycle, Database, Defect, FD_LENGTHS, Message, Mux, Signal, ValueType};

/// Errors that refuse a whole file: it cannot be read or is not DBC syntax. Everything else
/// is a [`Defect`] of one message.
#[derive(Debug, Error)]
pub enum DbcError {
    /// The file could not be read.
    #[error("{}: cannot read: {cause}", file.display())]
    Read {
        /// The DBC file.
        file: PathBuf,
        /// The operating system's error.
        cause: std::io::Error,
    },
    /// The text is not DBC syntax.
    #[error("{}:{line}: DBC syntax: {reason}", file.display())]
    Parse {
        /// The DBC file.
        file: PathBuf,
        /// 1-based line (1 where the parser gives none).
        line: usize,
        /// What the parser expected.
        reason: String,
    },
}

/// The pseudo-message CANdb++ writes to hold signals assigned to no frame; not a frame.
const INDEPENDENT_SIGNALS: &str = "VECTOR__INDEPENDENT_SIG_MSG";

/// The longest period leafhil accepts from a DBC or a config \[ms\]: one hour.
pub const MAX_PERIOD_MS: u32 = 3_600_000;

pub(super) fn load(path: &Path) -> Result<Database, DbcError> {
    let bytes =
        crate::files::read_bounded(path, crate::files::MAX_CONFIG_BYTES).map_err(|source| {
            DbcError::Read {
                file: path.to_path_buf(),
                cause: source,
            }
        })?;
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(&bytes);
    match std::str::from_utf8(bytes) {
        Ok(text) => parse(path, text, "UTF-8"),
        Err(_) => {
            // CANdb++ writes cp1252 (`°`, `µ` in units); every byte maps, and line breaks stay
            // where they were, so line numbers hold.
            let (text, _, _) = encoding_rs::WINDOWS_1252.decode(bytes);
            parse(path, &text, "windows-1252")
        }
    }
}

/// Where things are in the text, by line.
#[derive(Default)]
struct Lines {
    /// Per `BO_` in file order: (line, raw ID text value, name).
    messages: Vec<(usize, Option<u64>, String)>,
    /// (message index in `messages`, signal name) → line.
    signals: HashMap<(usize, String), usize>,
    /// (raw ID, keyword, signal or attribute) → line of `BA_ "…" BO_`, `SIG_VALTYPE_`,
    /// `SG_MUL_VAL_`.
    extras: HashMap<(u64, &'static str, String), usize>,
    /// Line of `BA_DEF_DEF_ "GenMsgCycleTime"`.
    cycle_default: Option<usize>,
}

fn scan(text: &str) -> Lines {
    let mut out = Lines::default();
    for (i, raw) in text.lines().enumerate() {
        let n = i + 1;
        let t: Vec<&str> = raw.split_whitespace().collect();
        match t.first().copied() {
            Some("BO_") => {
                let id = t.get(1).and_then(|s| s.parse::<u64>().ok());
                let name = t
                    .get(2)
                    .map(|s| s.trim_end_matches(':').to_string())
                    .unwrap_or_default();
                out.messages.push((n, id, name));
            }
            Some("SG_") if !out.messages.is_empty() => {
                if let Some(name) = t.get(1) {
                    out.signals
                        .insert((out.messages.len() - 1, name.to_string()), n);
                }
            }
            Some("BA_") if t.get(2) == Some(&"BO_") => {
                if let (Some(a), Some(id)) = (t.get(1), t.get(3).and_then(|s| s.parse().ok()))
                    && *a == "\"GenMsgCycleTime\""
                {
                    out.extras.insert((id, "cycle", String::new()), n);
                }
            }
            Some(kw @ ("SIG_VALTYPE_" | "SG_MUL_VAL_")) => {
                if let (Some(id), Some(sig)) = (t.get(1).and_then(|s| s.parse().ok()), t.get(2)) {
                    let k = if kw == "SIG_VALTYPE_" {
                        "valtype"
                    } else {
                        "mulval"
                    };
                    out.extras.insert((id, k, sig.to_string()), n);
                }
            }
            Some("BA_DEF_DEF_") if t.get(1) == Some(&"\"GenMsgCycleTime\"") => {
                out.cycle_default = Some(n);
            }
            _ => {}
        }
    }
    out
}

fn num(v: &can_dbc::NumericValue) -> f64 {
    match *v {
        can_dbc::NumericValue::Uint(u) => u as f64,
        can_dbc::NumericValue::Int(i) => i as f64,
        can_dbc::NumericValue::Double(d) => d,
    }
}

fn syntax_line(e: &can_dbc::DbcError, text: &str) -> usize {
    match e {
        can_dbc::DbcError::Pest(p) => match p.line_col {
            pest::error::LineColLocation::Pos((l, _))
            | pest::error::LineColLocation::Span((l, _), _) => l,
        },
        // can-dbc refuses an ID over 32 bits for the whole file: at least say where it is.
        can_dbc::DbcError::MessageIdOutOfRange(id) => scan(text)
            .messages
            .iter()
            .find(|m| m.1 == Some(*id))
            .map_or(1, |m| m.0),
        _ => 1,
    }
}

/// A cycle time attribute value → [`Cycle`], or why it is unusable.
fn cycle_of(v: &can_dbc::AttributeValue) -> Result<Cycle, String> {
    let ms: f64 = match v {
        can_dbc::AttributeValue::Uint(u) => *u as f64,
        can_dbc::AttributeValue::Int(i) => *i as f64,
        can_dbc::AttributeValue::Double(d) => *d,
        can_dbc::AttributeValue::String(s) => {
            return Err(format!("GenMsgCycleTime = \"{s}\": not a number"));
        }
    };
    if ms == 0.0 {
        Ok(Cycle::Event)
    } else if !(ms.is_finite() && ms > 0.0 && ms.fract() == 0.0 && ms <= MAX_PERIOD_MS as f64) {
        Err(format!(
            "GenMsgCycleTime = {ms}: must be a whole number of ms in 1..={MAX_PERIOD_MS} \
             (0 marks an event message)"
        ))
    } else {
        // A whole number of ms in 1..=MAX_PERIOD_MS (checked above).
        Ok(Cycle::Ms(
            u32::try_from(crate::num::saturating_u64(ms)).unwrap_or(MAX_PERIOD_MS),
        ))
    }
}

pub(super) fn parse(path: &Path, text: &str, encoding: &'static str) -> Result<Database, DbcError> {
    let file = path.to_path_buf();
    let dbc = can_dbc::Dbc::try_from(text).map_err(|e| DbcError::Parse {
        file: file.clone(),
        line: syntax_line(&e, text),
        reason: match &e {
            can_dbc::DbcError::Pest(p) => p.variant.message().to_string(),
            other => other.to_string(),
        },
    })?;
    let lines = scan(text);
    let cycle_default = dbc
        .attribute_defaults
        .iter()
        .find(|a| a.name == "GenMsgCycleTime")
        .map(|a| cycle_of(&a.value));
    // How many messages share each of can-dbc's (possibly truncated) IDs: attributes are keyed
    // by that ID, so a shared one cannot be attributed.
    let mut id_uses: HashMap<can_dbc::MessageId, usize> = HashMap::new();
    for m in &dbc.messages {
        *id_uses.entry(m.id).or_default() += 1;
    }
    let ctx = Context {
        dbc: &dbc,
        lines: &lines,
        id_uses: &id_uses,
        cycle_default: &cycle_default,
    };
    let mut messages = Vec::new();
    for (mi, m) in dbc.messages.iter().enumerate() {
        if m.name != INDEPENDENT_SIGNALS {
            messages.push(ctx.message(mi, m));
        }
    }
    Ok(Database {
        file,
        encoding,
        messages,
    })
}

/// What every message of a parse looks things up in.
struct Context<'a> {
    dbc: &'a can_dbc::Dbc,
    lines: &'a Lines,
    /// How many messages share each of can-dbc's IDs.
    id_uses: &'a HashMap<can_dbc::MessageId, usize>,
    /// The database's default cycle time, if it has one.
    cycle_default: &'a Option<Result<Cycle, String>>,
}

impl Context<'_> {
    /// Message `m` (the `mi`-th `BO_`) checked and narrowed, with its defects.
    fn message(&self, mi: usize, m: &can_dbc::Message) -> Message {
        // can-dbc and the scan see the same BO_ lines in the same order; fall back to the name.
        let li = if self.lines.messages.get(mi).is_some_and(|l| l.2 == m.name) {
            Some(mi)
        } else {
            self.lines.messages.iter().position(|l| l.2 == m.name)
        };
        let (line, raw_id) = li
            .map(|i| (self.lines.messages[i].0, self.lines.messages[i].1))
            .unwrap_or((0, None));
        let raw_id = raw_id.unwrap_or(m.id.raw() as u64);
        let mut defects = Vec::new();
        let mut defect = |line: usize, text: String| defects.push(Defect { line, text });

        let (id, extended) = frame_id(raw_id, line, &mut defect);
        if self.id_uses.get(&m.id).copied().unwrap_or(0) > 1 {
            defect(
                line,
                format!("ID {raw_id} is used by more than one message"),
            );
        }
        let dlc = match u8::try_from(m.size) {
            Ok(n) if n <= 8 || FD_LENGTHS.contains(&n) => n,
            _ => {
                defect(
                    line,
                    format!(
                        "length {} bytes: a frame carries 0…8 bytes, CAN FD also {:?}",
                        m.size, FD_LENGTHS
                    ),
                );
                0
            }
        };
        let cycle = self.cycle(m, raw_id, line, &mut defect);
        let signals = self.signals(m, li, line, raw_id, dlc, &mut defects);
        let mut msg = Message {
            name: m.name.clone(),
            line,
            id,
            extended,
            dlc,
            signals,
            cycle,
            comment: self.dbc.message_comment(m.id).map(str::to_string),
            transmitter: m.transmitter.clone(),
            defects,
        };
        multiplexing(self.dbc, m, self.lines, raw_id, &mut msg);
        if let Some((a, b)) = msg.overlap() {
            let d = Defect {
                line: b.line.max(a.line),
                text: format!("signals {} and {} share bits", a.name, b.name),
            };
            msg.defects.push(d);
        }
        msg
    }

    /// Message `m`'s cycle time: its own `GenMsgCycleTime`, else the default.
    fn cycle(
        &self,
        m: &can_dbc::Message,
        raw_id: u64,
        line: usize,
        defect: &mut impl FnMut(usize, String),
    ) -> Cycle {
        match self
            .dbc
            .attribute_values_message
            .iter()
            .find(|a| a.name == "GenMsgCycleTime" && a.message_id == m.id)
        {
            Some(a) => cycle_of(&a.value).unwrap_or_else(|e| {
                let at = self
                    .lines
                    .extras
                    .get(&(raw_id, "cycle", String::new()))
                    .copied()
                    .unwrap_or(line);
                defect(at, e);
                Cycle::Unset
            }),
            None => match self.cycle_default {
                None => Cycle::Unset,
                Some(Ok(c)) => *c,
                Some(Err(e)) => {
                    defect(
                        self.lines.cycle_default.unwrap_or(line),
                        format!("default {e}"),
                    );
                    Cycle::Unset
                }
            },
        }
    }

    /// Message `m`'s signals (its `li`-th `BO_` at `line`), each checked against the frame's
    /// `dlc` bytes; a signal that cannot be used is a defect in `defects` instead.
    fn signals(
        &self,
        m: &can_dbc::Message,
        li: Option<usize>,
        line: usize,
        raw_id: u64,
        dlc: u8,
        defects: &mut Vec<Defect>,
    ) -> Vec<Signal> {
        let mut signals = Vec::new();
        for s in &m.signals {
            let sline = li
                .and_then(|i| self.lines.signals.get(&(i, s.name.clone())))
                .copied()
                .unwrap_or(line);
            let vt_line = self
                .lines
                .extras
                .get(&(raw_id, "valtype", s.name.clone()))
                .copied()
                .unwrap_or(sline);
            match signal(self.dbc, m, s, sline, vt_line, dlc) {
                Ok(sig) => signals.push(sig),
                Err(d) => defects.push(d),
            }
        }
        signals
    }
}

/// The frame ID of raw DBC ID `raw_id` (at `line`) and whether it is 29-bit: bit 31 marks
/// 29 bits; without it the ID must fit 11.
fn frame_id(raw_id: u64, line: usize, defect: &mut impl FnMut(usize, String)) -> (u32, bool) {
    let raw32 = u32::try_from(raw_id);
    if raw32.is_err() {
        defect(line, format!("ID {raw_id} does not fit 32 bits"));
        (0, false)
    } else if raw_id & 0x8000_0000 != 0 {
        let id = raw32.unwrap_or(0) & 0x7FFF_FFFF;
        if id > 0x1FFF_FFFF {
            defect(
                line,
                format!("ID {raw_id} (0x{raw_id:X}): extended ID 0x{id:X} does not fit 29 bits"),
            );
        }
        (id & 0x1FFF_FFFF, true)
    } else if raw_id > 0x7FF {
        defect(
            line,
            format!(
                "ID {raw_id} (0x{raw_id:X}) does not fit 11 bits and has no extended flag \
             (bit 31: a 29-bit ID 0x{raw_id:X} is written {})",
                raw_id | 0x8000_0000
            ),
        );
        (0, false)
    } else {
        (raw32.unwrap_or(0), false)
    }
}

/// Signal `s`'s value type: a `SIG_VALTYPE_` float where the DBC declares one, else its sign.
fn value_type_of(dbc: &can_dbc::Dbc, m: &can_dbc::Message, s: &can_dbc::Signal) -> ValueType {
    let declared = dbc
        .signal_extended_value_type_list
        .iter()
        .find(|v| v.message_id == m.id && v.signal_name == s.name)
        .map(|v| v.signal_extended_value_type);
    match declared {
        Some(can_dbc::SignalExtendedValueType::IEEEfloat32Bit) => ValueType::Float32,
        Some(can_dbc::SignalExtendedValueType::IEEEdouble64bit) => ValueType::Float64,
        _ if s.value_type == can_dbc::ValueType::Signed => ValueType::Signed,
        _ => ValueType::Unsigned,
    }
}

/// One `SG_` checked and narrowed, or the defect that keeps it out.
fn signal(
    dbc: &can_dbc::Dbc,
    m: &can_dbc::Message,
    s: &can_dbc::Signal,
    line: usize,
    vt_line: usize,
    dlc: u8,
) -> Result<Signal, Defect> {
    let bad = |line: usize, text: String| Defect {
        line,
        text: format!("signal {}: {text}", s.name),
    };
    let size = match u8::try_from(s.size) {
        Ok(n @ 1..=64) => n,
        _ => return Err(bad(line, format!("length {} bits: must be 1…64", s.size))),
    };
    let start_bit = match u16::try_from(s.start_bit) {
        Ok(b) if b < 512 => b,
        _ => {
            return Err(bad(
                line,
                format!(
                    "start bit {}: a payload has bits 0…511 at most",
                    s.start_bit
                ),
            ));
        }
    };
    let value_type = value_type_of(dbc, m, s);
    let need = match value_type {
        ValueType::Float32 => Some(32),
        ValueType::Float64 => Some(64),
        _ => None,
    };
    if let Some(bits) = need
        && size != bits
    {
        return Err(bad(
            vt_line,
            format!("{value_type:?} needs {bits} bits, the signal has {size}"),
        ));
    }
    if !(s.factor.is_finite() && s.factor != 0.0) {
        return Err(bad(
            line,
            format!("factor {}: must be finite and not 0", s.factor),
        ));
    }
    let (min, max) = (num(&s.min), num(&s.max));
    for (what, v) in [("offset", s.offset), ("minimum", min), ("maximum", max)] {
        if !v.is_finite() {
            return Err(bad(line, format!("{what} {v}: must be finite")));
        }
    }
    let sig = Signal {
        name: s.name.clone(),
        line,
        start_bit,
        size,
        order: match s.byte_order {
            can_dbc::ByteOrder::LittleEndian => ByteOrder::Intel,
            can_dbc::ByteOrder::BigEndian => ByteOrder::Motorola,
        },
        value_type,
        factor: s.factor,
        offset: s.offset,
        min,
        max,
        unit: s.unit.clone(),
        mux: match s.multiplexer_indicator {
            can_dbc::MultiplexIndicator::Plain => Mux::Plain,
            can_dbc::MultiplexIndicator::Multiplexor
            | can_dbc::MultiplexIndicator::MultiplexorAndMultiplexedSignal(_) => Mux::Multiplexor,
            can_dbc::MultiplexIndicator::MultiplexedSignal(v) => Mux::Multiplexed(v),
        },
        mux_ranges: Vec::new(),
        comment: dbc.signal_comment(m.id, &s.name).map(str::to_string),
    };
    // Positions stay below 512 + 64·15 for any start bit < 512, so this cannot overflow; a
    // Motorola signal that walks off the payload lands past the last byte here.
    let last = sig.last_byte();
    if last >= dlc as usize {
        return Err(bad(
            line,
            format!(
                "reaches byte {} (counting from 1), but the message is {dlc} bytes long",
                last + 1
            ),
        ));
    }
    Ok(sig)
}

/// Plain multiplexing as is; `SG_MUL_VAL_` ranges of a single multiplexor applied; anything
/// more (several multiplexors, a multiplexed multiplexor) a defect by name.
fn multiplexing(
    dbc: &can_dbc::Dbc,
    m: &can_dbc::Message,
    lines: &Lines,
    raw_id: u64,
    msg: &mut Message,
) {
    let muxors: Vec<&can_dbc::Signal> = m
        .signals
        .iter()
        .filter(|s| {
            matches!(
                s.multiplexer_indicator,
                can_dbc::MultiplexIndicator::Multiplexor
                    | can_dbc::MultiplexIndicator::MultiplexorAndMultiplexedSignal(_)
            )
        })
        .collect();
    let cascaded = muxors.iter().any(|s| {
        matches!(
            s.multiplexer_indicator,
            can_dbc::MultiplexIndicator::MultiplexorAndMultiplexedSignal(_)
        )
    });
    if muxors.len() > 1 || cascaded {
        let names: Vec<&str> = muxors.iter().map(|s| s.name.as_str()).collect();
        msg.defects.push(Defect {
            line: msg.line,
            text: format!(
                "extended multiplexing with {} multiplexors ({}){} is not supported",
                muxors.len(),
                names.join(", "),
                if cascaded {
                    ", one of them multiplexed itself"
                } else {
                    ""
                }
            ),
        });
        return;
    }
    let has_muxed = m.signals.iter().any(|s| {
        matches!(
            s.multiplexer_indicator,
            can_dbc::MultiplexIndicator::MultiplexedSignal(_)
        )
    });
    if has_muxed && muxors.is_empty() {
        msg.defects.push(Defect {
            line: msg.line,
            text: "multiplexed signals but no multiplexor (`M`)".into(),
        });
    }
    for e in dbc
        .extended_multiplex
        .iter()
        .filter(|e| e.message_id == m.id)
    {
        mux_ranges(e, muxors.first(), lines, raw_id, msg);
    }
}

/// `SG_MUL_VAL_` `e`'s ranges applied to its signal in `msg`, switched by `mux` (the message's
/// one multiplexor); a defect where they cannot be.
fn mux_ranges(
    e: &can_dbc::ExtendedMultiplex,
    mux: Option<&&can_dbc::Signal>,
    lines: &Lines,
    raw_id: u64,
    msg: &mut Message,
) {
    let at = lines
        .extras
        .get(&(raw_id, "mulval", e.signal_name.clone()))
        .copied()
        .unwrap_or(msg.line);
    let Some(mux) = mux else {
        msg.defects.push(Defect {
            line: at,
            text: format!("SG_MUL_VAL_ for {} but no multiplexor", e.signal_name),
        });
        return;
    };
    if e.multiplexor_signal_name != mux.name {
        msg.defects.push(Defect {
            line: at,
            text: format!(
                "SG_MUL_VAL_: {} switched by {}, which is not the multiplexor {}",
                e.signal_name, e.multiplexor_signal_name, mux.name
            ),
        });
        return;
    }
    let Some(s) = msg
        .signals
        .iter_mut()
        .find(|s| s.name == e.signal_name && matches!(s.mux, Mux::Multiplexed(_)))
    else {
        msg.defects.push(Defect {
            line: at,
            text: format!(
                "SG_MUL_VAL_ names {}, not a multiplexed signal",
                e.signal_name
            ),
        });
        return;
    };
    if let Some(r) = e.mappings.iter().find(|r| r.min_value > r.max_value) {
        msg.defects.push(Defect {
            line: at,
            text: format!("SG_MUL_VAL_ range {}-{} is empty", r.min_value, r.max_value),
        });
        return;
    }
    s.mux_ranges = e
        .mappings
        .iter()
        .map(|r| (r.min_value, r.max_value))
        .collect();
}
