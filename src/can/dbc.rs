//! The DBC map at run time: messages and signals read with `can-dbc`, packed and unpacked
//! here (Intel and Motorola byte order, signed and unsigned, factor/offset, min/max clamping,
//! multiplexed signals), so a user can load their rig controller's DBC with no rebuild.
//!
//! Loading validates the layout (signals inside the DLC, no overlapping bits between signals
//! that can be present together); per-frame packing never allocates and never panics.

use std::path::{Path, PathBuf};

use thiserror::Error;

#[derive(Debug, Error)]
pub enum DbcError {
    #[error("{file}: cannot read: {source}")]
    Read {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: DBC syntax: {reason}")]
    Parse { file: PathBuf, reason: String },
    #[error("{file}: message {message}, signal {signal}: {reason}")]
    Layout {
        file: PathBuf,
        message: String,
        signal: String,
        reason: String,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ByteOrder {
    /// Little endian; the start bit is the LSB.
    Intel,
    /// Big endian; the start bit is the MSB in DBC sawtooth numbering.
    Motorola,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mux {
    Plain,
    Multiplexor,
    /// Present when the message's multiplexor reads this value.
    Multiplexed(u64),
}

#[derive(Debug, Clone)]
pub struct Signal {
    pub name: String,
    pub start_bit: u16,
    pub size: u8,
    pub order: ByteOrder,
    pub signed: bool,
    pub factor: f64,
    pub offset: f64,
    pub min: f64,
    pub max: f64,
    pub unit: String,
    pub mux: Mux,
    pub comment: Option<String>,
}

#[derive(Debug, Clone)]
pub struct Message {
    pub name: String,
    pub id: u32,
    pub extended: bool,
    pub dlc: u8,
    pub signals: Vec<Signal>,
    /// `GenMsgCycleTime` [ms], if the DBC gives one.
    pub cycle_ms: Option<u32>,
    pub comment: Option<String>,
    pub transmitter: Option<String>,
}

#[derive(Debug, Clone)]
pub struct Database {
    pub file: PathBuf,
    pub messages: Vec<Message>,
}

impl Signal {
    /// Bit positions (byte·8 + bit, LSB = 0) from the value's LSB upwards.
    #[inline]
    fn position(&self, i: u8) -> u16 {
        match self.order {
            ByteOrder::Intel => self.start_bit + i as u16,
            ByteOrder::Motorola => {
                // Walk from the MSB (start bit) down i' = size−1−i steps in sawtooth order.
                let mut pos = self.start_bit;
                for _ in 0..(self.size - 1 - i) {
                    pos = if pos % 8 == 0 { pos + 15 } else { pos - 1 };
                }
                pos
            }
        }
    }

    /// Highest byte index the signal touches, for the DLC check.
    pub fn last_byte(&self) -> usize {
        (0..self.size)
            .map(|i| self.position(i) as usize / 8)
            .max()
            .unwrap_or(0)
    }

    /// Bit mask of the signal over a 64-byte payload.
    pub fn mask(&self) -> [u64; 8] {
        let mut m = [0u64; 8];
        for i in 0..self.size {
            let p = self.position(i) as usize;
            if p < 512 {
                m[p / 64] |= 1 << (p % 64);
            }
        }
        m
    }

    pub fn get_raw(&self, data: &[u8]) -> u64 {
        let mut raw = 0u64;
        for i in 0..self.size {
            let p = self.position(i) as usize;
            let bit = data.get(p / 8).map_or(0, |b| (b >> (p % 8)) & 1);
            raw |= (bit as u64) << i;
        }
        raw
    }

    pub fn set_raw(&self, data: &mut [u8], raw: u64) {
        for i in 0..self.size {
            let p = self.position(i) as usize;
            if let Some(b) = data.get_mut(p / 8) {
                let bit = 1u8 << (p % 8);
                if (raw >> i) & 1 == 1 {
                    *b |= bit;
                } else {
                    *b &= !bit;
                }
            }
        }
    }

    /// Raw integer range of the signal.
    pub fn raw_range(&self) -> (i128, i128) {
        let n = self.size as u32;
        if self.signed {
            (-(1i128 << (n - 1)), (1i128 << (n - 1)) - 1)
        } else {
            (0, (1i128 << n) - 1)
        }
    }

    /// The raw value as a signed integer (sign-extended if signed).
    pub fn raw_value(&self, data: &[u8]) -> i64 {
        let raw = self.get_raw(data);
        if self.signed && self.size < 64 && (raw >> (self.size - 1)) & 1 == 1 {
            (raw | (!0u64 << self.size)) as i64
        } else {
            raw as i64
        }
    }

    /// Physical value, and whether it lay outside [min, max] (then clamped).
    pub fn decode(&self, data: &[u8]) -> (f64, bool) {
        let v = self.raw_value(data) as f64 * self.factor + self.offset;
        self.clamp(v)
    }

    /// Clamps to the DBC range; a [0|0] range means none is given.
    pub fn clamp(&self, v: f64) -> (f64, bool) {
        if self.min < self.max {
            if v < self.min {
                return (self.min, true);
            }
            if v > self.max {
                return (self.max, true);
            }
        }
        (v, false)
    }

    /// Writes the physical value `v`; returns `true` if it had to be clamped (range or raw
    /// width). NaN writes the raw value 0 and counts as clamped.
    pub fn encode(&self, data: &mut [u8], v: f64) -> bool {
        let (v, mut clamped) = self.clamp(v);
        let mut raw = ((v - self.offset) / self.factor).round();
        if raw.is_nan() {
            raw = 0.0;
            clamped = true;
        }
        let (lo, hi) = self.raw_range();
        let r = if raw < lo as f64 {
            clamped = true;
            lo
        } else if raw > hi as f64 {
            clamped = true;
            hi
        } else {
            raw as i128
        };
        self.set_raw(data, r as u64);
        clamped
    }
}

fn num(v: &can_dbc::NumericValue) -> f64 {
    match *v {
        can_dbc::NumericValue::Uint(u) => u as f64,
        can_dbc::NumericValue::Int(i) => i as f64,
        can_dbc::NumericValue::Double(d) => d,
    }
}

impl Database {
    pub fn load(path: &Path) -> Result<Self, DbcError> {
        let text = std::fs::read_to_string(path).map_err(|source| DbcError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text)
    }

    pub fn parse(path: &Path, text: &str) -> Result<Self, DbcError> {
        let file = path.to_path_buf();
        let dbc = can_dbc::Dbc::try_from(text).map_err(|e| DbcError::Parse {
            file: file.clone(),
            reason: e.to_string(),
        })?;
        let mut messages = Vec::new();
        for m in &dbc.messages {
            let (id, extended) = match m.id {
                can_dbc::MessageId::Standard(s) => (s as u32, false),
                can_dbc::MessageId::Extended(e) => (e, true),
            };
            let cycle_ms = dbc
                .attribute_values_message
                .iter()
                .filter(|a| a.name == "GenMsgCycleTime" && a.message_id == m.id)
                .find_map(|a| match &a.value {
                    can_dbc::AttributeValue::Uint(u) => Some(*u as u32),
                    can_dbc::AttributeValue::Int(i) => Some(*i as u32),
                    can_dbc::AttributeValue::Double(d) => Some(*d as u32),
                    _ => None,
                });
            let mut signals = Vec::new();
            for s in &m.signals {
                let bad = |reason: String| DbcError::Layout {
                    file: file.clone(),
                    message: m.name.clone(),
                    signal: s.name.clone(),
                    reason,
                };
                if s.size == 0 || s.size > 64 {
                    return Err(bad(format!("size {} bits: must be 1..=64", s.size)));
                }
                if s.factor == 0.0 || !s.factor.is_finite() || !s.offset.is_finite() {
                    return Err(bad(format!("factor {} / offset {}", s.factor, s.offset)));
                }
                let mux = match s.multiplexer_indicator {
                    can_dbc::MultiplexIndicator::Plain => Mux::Plain,
                    can_dbc::MultiplexIndicator::Multiplexor => Mux::Multiplexor,
                    can_dbc::MultiplexIndicator::MultiplexedSignal(v) => Mux::Multiplexed(v),
                    can_dbc::MultiplexIndicator::MultiplexorAndMultiplexedSignal(_) => {
                        return Err(bad("extended multiplexing is not supported".into()));
                    }
                };
                let sig = Signal {
                    name: s.name.clone(),
                    start_bit: s.start_bit as u16,
                    size: s.size as u8,
                    order: match s.byte_order {
                        can_dbc::ByteOrder::LittleEndian => ByteOrder::Intel,
                        can_dbc::ByteOrder::BigEndian => ByteOrder::Motorola,
                    },
                    signed: s.value_type == can_dbc::ValueType::Signed,
                    factor: s.factor,
                    offset: s.offset,
                    min: num(&s.min),
                    max: num(&s.max),
                    unit: s.unit.clone(),
                    mux,
                    comment: dbc.signal_comment(m.id, &s.name).map(str::to_string),
                };
                if sig.order == ByteOrder::Motorola
                    && (sig.size as u16 - 1) > sig.start_bit + 7 * 64
                {
                    return Err(bad("Motorola signal runs off the payload".into()));
                }
                if sig.last_byte() >= m.size as usize {
                    return Err(bad(format!(
                        "reaches byte {} but the DLC is {}",
                        sig.last_byte(),
                        m.size
                    )));
                }
                signals.push(sig);
            }
            let msg = Message {
                name: m.name.clone(),
                id,
                extended,
                dlc: m.size as u8,
                signals,
                cycle_ms,
                comment: dbc.message_comment(m.id).map(str::to_string),
                transmitter: m.transmitter.clone(),
            };
            if let Some((a, b)) = msg.overlap() {
                return Err(DbcError::Layout {
                    file: file.clone(),
                    message: msg.name.clone(),
                    signal: a.clone(),
                    reason: format!("overlaps signal {b}"),
                });
            }
            messages.push(msg);
        }
        Ok(Self { file, messages })
    }

    pub fn message(&self, name: &str) -> Option<&Message> {
        self.messages.iter().find(|m| m.name == name)
    }

    pub fn by_id(&self, id: u32, extended: bool) -> Option<(usize, &Message)> {
        self.messages
            .iter()
            .enumerate()
            .find(|(_, m)| m.id == id && m.extended == extended)
    }
}

impl Message {
    pub fn signal(&self, name: &str) -> Option<(usize, &Signal)> {
        self.signals
            .iter()
            .enumerate()
            .find(|(_, s)| s.name == name)
    }

    pub fn multiplexor(&self) -> Option<&Signal> {
        self.signals.iter().find(|s| s.mux == Mux::Multiplexor)
    }

    /// Whether signal `s` is present in `data` (multiplexed signals only for their value).
    pub fn present(&self, s: &Signal, data: &[u8]) -> bool {
        match s.mux {
            Mux::Multiplexed(v) => self.multiplexor().is_some_and(|m| m.get_raw(data) == v),
            _ => true,
        }
    }

    /// Two signals that can be present together and share a bit, if any.
    pub fn overlap(&self) -> Option<(String, String)> {
        for (i, a) in self.signals.iter().enumerate() {
            for b in &self.signals[i + 1..] {
                let together = match (a.mux, b.mux) {
                    (Mux::Multiplexed(x), Mux::Multiplexed(y)) => x == y,
                    _ => true,
                };
                if together && a.mask().iter().zip(b.mask()).any(|(x, y)| x & y != 0) {
                    return Some((a.name.clone(), b.name.clone()));
                }
            }
        }
        None
    }

    /// Worst-case frame length on the wire [bits] with bit stuffing and the interframe space:
    /// 47 + 8n (+ 18 for a 29-bit ID) plus ⌊(34 + 8n − 1)/4⌋ stuff bits (54 with a 29-bit ID).
    pub fn worst_case_bits(&self) -> u32 {
        let n = self.dlc as u32;
        if self.extended {
            67 + 8 * n + (54 + 8 * n - 1) / 4
        } else {
            47 + 8 * n + (34 + 8 * n - 1) / 4
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sig(start: u16, size: u8, order: ByteOrder, signed: bool) -> Signal {
        Signal {
            name: "s".into(),
            start_bit: start,
            size,
            order,
            signed,
            factor: 1.0,
            offset: 0.0,
            min: 0.0,
            max: 0.0,
            unit: String::new(),
            mux: Mux::Plain,
            comment: None,
        }
    }

    #[test]
    fn motorola_layout_matches_cantools() {
        // cantools encodes RIG_CMD_B {CRC 0xAB, ALIVE 3, VERT_FZ_N_SP −5 N (raw −1)} as ab30ffff…
        let mut d = [0u8; 8];
        sig(7, 8, ByteOrder::Motorola, false).set_raw(&mut d, 0xAB);
        sig(15, 4, ByteOrder::Motorola, false).set_raw(&mut d, 3);
        sig(23, 16, ByteOrder::Motorola, true).encode(&mut d, -1.0);
        assert_eq!(&d[..4], &[0xAB, 0x30, 0xFF, 0xFF]);
        let s = sig(39, 16, ByteOrder::Motorola, true);
        s.encode(&mut d, 123.0);
        assert_eq!(&d[4..6], &[0x00, 0x7B]);
        assert_eq!(s.raw_value(&d), 123);
    }

    #[test]
    fn intel_signed_roundtrip_and_clamp() {
        let mut s = sig(4, 12, ByteOrder::Intel, true);
        s.factor = 0.5;
        s.min = -100.0;
        s.max = 100.0;
        let mut d = [0u8; 8];
        assert!(!s.encode(&mut d, -37.5));
        assert_eq!(s.decode(&d), (-37.5, false));
        assert!(s.encode(&mut d, 1e9));
        assert_eq!(s.decode(&d).0, 100.0);
        assert_eq!(d[0] & 0x0F, 0, "bits below the start bit untouched");
    }
}
