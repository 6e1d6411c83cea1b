//! The DBC map at run time: messages and signals as a rig's DBC declares them, packed and
//! unpacked here (Intel and Motorola byte order, unsigned, signed, IEEE float32 and float64,
//! factor/offset, min/max clamping, plain multiplexing and one multiplexor with value ranges),
//! so a user can load their rig controller's DBC with no rebuild.
//!
//! Loading (`load.rs`) reads the text (UTF-8 or cp1252), parses it with `can-dbc`, and checks
//! every number it keeps against what a frame can carry. A defect is attached to its message
//! with the file line, never a refusal of the whole file: only a message the config binds must
//! be clean (the map refuses it by name). Per-frame packing never allocates and never panics.

mod load;

use std::path::PathBuf;

pub use load::{DbcError, MAX_PERIOD_MS};

/// The order of a signal's bits in the payload (`@1` Intel, `@0` Motorola).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ByteOrder {
    /// Little endian; the start bit is the LSB.
    Intel,
    /// Big endian; the start bit is the MSB in DBC sawtooth numbering.
    Motorola,
}

/// How the raw bits of a signal read as a number (`@1+`/`@1-`, `SIG_VALTYPE_ … : 1|2;`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueType {
    /// Plain binary.
    Unsigned,
    /// Two's complement.
    Signed,
    /// IEEE 754 binary32 (`SIG_VALTYPE_ … : 1;`), 32 bits.
    Float32,
    /// IEEE 754 binary64 (`SIG_VALTYPE_ … : 2;`), 64 bits.
    Float64,
}

/// A signal's part in multiplexing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mux {
    /// Always present.
    Plain,
    /// The message's multiplexor (`M`): says which multiplexed signals a frame carries.
    Multiplexor,
    /// Present when the message's multiplexor reads this value (`mN`).
    Multiplexed(u64),
}

/// A signal as packed on the wire: where its bits are and how they read as a physical value.
#[derive(Debug, Clone)]
pub struct Signal {
    /// Signal name.
    pub name: String,
    /// 1-based line of the `SG_` in the DBC (0 for signals built in code).
    pub line: usize,
    /// Start bit in the DBC's numbering (Intel: the LSB; Motorola: the MSB, sawtooth).
    pub start_bit: u16,
    /// Width \[bits\], 1…64.
    pub size: u8,
    /// Byte order.
    pub order: ByteOrder,
    /// How the raw bits read as a number.
    pub value_type: ValueType,
    /// Physical = raw · factor + offset.
    pub factor: f64,
    /// Physical = raw · factor + offset.
    pub offset: f64,
    /// Smallest physical value; values are clamped to it where min < max (else: no range).
    pub min: f64,
    /// Largest physical value; values are clamped to it where min < max (else: no range).
    pub max: f64,
    /// Unit as the DBC writes it (`mm`, `N`).
    pub unit: String,
    /// Its part in multiplexing.
    pub mux: Mux,
    /// `SG_MUL_VAL_` ranges of multiplexor values (inclusive) for which a multiplexed signal is
    /// present; empty means the `mN` value alone.
    pub mux_ranges: Vec<(u64, u64)>,
    /// `CM_ SG_` comment.
    pub comment: Option<String>,
}

/// `GenMsgCycleTime` as the DBC gives it (or its `BA_DEF_DEF_` default).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cycle {
    /// No cycle time in the DBC.
    Unset,
    /// `GenMsgCycleTime 0`: an event message, no period.
    Event,
    /// A period \[ms\].
    Ms(u32),
}

impl Cycle {
    /// The period \[ms\], if the DBC gives one.
    pub fn ms(self) -> Option<u32> {
        match self {
            Cycle::Ms(ms) => Some(ms),
            _ => None,
        }
    }
}

/// Something in a message that leafhil cannot put on the wire exactly.
#[derive(Debug, Clone, PartialEq)]
pub struct Defect {
    /// 1-based DBC line.
    pub line: usize,
    /// What is wrong, with the values.
    pub text: String,
}

/// A message: its frame's ID and length, its signals, its period.
#[derive(Debug, Clone)]
pub struct Message {
    /// Message name.
    pub name: String,
    /// 1-based line of the `BO_`.
    pub line: usize,
    /// The frame's CAN ID: 11 bits, or 29 bits when `extended` (bit 31 of the DBC's ID).
    pub id: u32,
    /// A 29-bit ID.
    pub extended: bool,
    /// Payload length \[bytes\]: 0…8, or a CAN FD length 12…64.
    pub dlc: u8,
    /// The signals that passed the checks (a defective one is left out, with a defect).
    pub signals: Vec<Signal>,
    /// Its `GenMsgCycleTime`.
    pub cycle: Cycle,
    /// `CM_ BO_` comment.
    pub comment: Option<String>,
    /// The sending node (`BO_ … NODE`), unless `Vector__XXX`.
    pub transmitter: Option<String>,
    /// Why this message cannot be bound, if anything; empty for a clean message.
    pub defects: Vec<Defect>,
}

/// A DBC as leafhil uses it: every message, each with the defects that keep it from being bound.
#[derive(Debug, Clone)]
pub struct Database {
    /// The file it was loaded from.
    pub file: PathBuf,
    /// `"UTF-8"` or `"windows-1252"`: how the file's bytes were read.
    pub encoding: &'static str,
    /// Every message in file order, defective ones included (with their defects).
    pub messages: Vec<Message>,
}

pub use super::frame::FD_LENGTHS;

impl Signal {
    /// A plain signal with unit factor, no range and no comment (for code-built layouts).
    pub fn new(
        name: &str,
        start_bit: u16,
        size: u8,
        order: ByteOrder,
        value_type: ValueType,
    ) -> Self {
        Self {
            name: name.into(),
            line: 0,
            start_bit,
            size,
            order,
            value_type,
            factor: 1.0,
            offset: 0.0,
            min: 0.0,
            max: 0.0,
            unit: String::new(),
            mux: Mux::Plain,
            mux_ranges: Vec::new(),
            comment: None,
        }
    }

    /// A float signal (IEEE 754): its raw bits are the value, never scaled to an integer.
    pub fn is_float(&self) -> bool {
        matches!(self.value_type, ValueType::Float32 | ValueType::Float64)
    }

    /// Bit positions (byte·8 + bit, LSB = 0) from the value's LSB upwards.
    #[inline]
    fn position(&self, i: u8) -> u16 {
        match self.order {
            ByteOrder::Intel => self.start_bit + i as u16,
            ByteOrder::Motorola => {
                // Walk from the MSB (start bit) down i' = size−1−i steps in sawtooth order.
                let mut pos = self.start_bit;
                for _ in 0..(self.size - 1 - i) {
                    pos = if pos.is_multiple_of(8) {
                        pos + 15
                    } else {
                        pos - 1
                    };
                }
                pos
            }
        }
    }

    /// Highest byte index (0-based) the signal touches.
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

    /// The signal's raw bits from a payload; bits beyond the payload read as 0.
    pub fn get_raw(&self, data: &[u8]) -> u64 {
        let mut raw = 0u64;
        for i in 0..self.size {
            let p = self.position(i) as usize;
            let bit = data.get(p / 8).map_or(0, |b| (b >> (p % 8)) & 1);
            raw |= (bit as u64) << i;
        }
        raw
    }

    /// Writes the signal's raw bits into a payload; bits beyond it are left out.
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

    /// Raw integer range of an integer signal.
    pub fn raw_range(&self) -> (i128, i128) {
        let n = self.size as u32;
        if self.value_type == ValueType::Signed {
            (-(1i128 << (n - 1)), (1i128 << (n - 1)) - 1)
        } else {
            (0, (1i128 << n) - 1)
        }
    }

    /// The raw value as a signed integer (sign-extended if signed).
    pub fn raw_value(&self, data: &[u8]) -> i64 {
        let raw = self.get_raw(data);
        if self.value_type == ValueType::Signed
            && self.size < 64
            && (raw >> (self.size - 1)) & 1 == 1
        {
            (raw | (!0u64 << self.size)) as i64
        } else {
            raw as i64
        }
    }

    /// The raw value as a number before factor and offset: the integer, or the IEEE value.
    pub(crate) fn raw_number(&self, data: &[u8]) -> f64 {
        match self.value_type {
            // A float32 signal is 32 bits wide (load checks it): the mask loses nothing.
            ValueType::Float32 => f64::from(f32::from_bits(
                u32::try_from(self.get_raw(data) & 0xFFFF_FFFF).unwrap_or(0),
            )),
            ValueType::Float64 => f64::from_bits(self.get_raw(data)),
            ValueType::Unsigned => self.get_raw(data) as f64,
            ValueType::Signed => self.raw_value(data) as f64,
        }
    }

    /// Physical value, and whether it lay outside [min, max] (then clamped). A non-finite
    /// float on the wire decodes as the range midpoint (0 without a range), flagged.
    pub fn decode(&self, data: &[u8]) -> (f64, bool) {
        let v = self.raw_number(data) * self.factor + self.offset;
        if !v.is_finite() {
            let mid = if self.min < self.max {
                0.5 * (self.min + self.max)
            } else {
                0.0
            };
            return (mid, true);
        }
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
    /// width). A non-finite value never goes out as a number: NaN writes an integer signal's
    /// largest raw value (the "not available" pattern, all ones when unsigned) and a float
    /// signal's NaN; ±inf the range's limit. Both count as clamped.
    pub fn encode(&self, data: &mut [u8], v: f64) -> bool {
        let (v, mut clamped) = self.clamp(v);
        let x = (v - self.offset) / self.factor;
        match self.value_type {
            ValueType::Float32 => {
                #[expect(
                    clippy::cast_possible_truncation,
                    reason = "rounding to the DBC's binary32 is the encoding; an overflow to ±inf is caught below"
                )]
                let mut f = x as f32;
                if x.is_nan() {
                    f = f32::NAN;
                    clamped = true;
                } else if f.is_infinite() {
                    f = f32::MAX.copysign(f);
                    clamped = true;
                }
                self.set_raw(data, u64::from(f.to_bits()));
            }
            ValueType::Float64 => {
                let mut f = x;
                if x.is_nan() {
                    f = f64::NAN;
                    clamped = true;
                } else if f.is_infinite() {
                    f = f64::MAX.copysign(f);
                    clamped = true;
                }
                self.set_raw(data, f.to_bits());
            }
            ValueType::Unsigned | ValueType::Signed => {
                let (lo, hi) = self.raw_range();
                let mut raw = x.round();
                if raw.is_nan() {
                    raw = hi as f64;
                    clamped = true;
                }
                let r = if raw < lo as f64 {
                    clamped = true;
                    lo
                } else if raw > hi as f64 {
                    clamped = true;
                    hi
                } else {
                    #[expect(
                        clippy::cast_possible_truncation,
                        reason = "raw is a whole number within [lo, hi], which i128 holds"
                    )]
                    let r = raw as i128;
                    r
                };
                // Two's complement in the low 64 bits; set_raw keeps the signal's width of them.
                let bits = u64::try_from(r & i128::from(u64::MAX)).unwrap_or(0);
                self.set_raw(data, bits);
            }
        }
        clamped
    }

    /// Whether this multiplexed signal is present for multiplexor value `v`.
    pub(crate) fn present_for(&self, v: u64) -> bool {
        match self.mux {
            Mux::Multiplexed(m) if self.mux_ranges.is_empty() => m == v,
            Mux::Multiplexed(_) => self.mux_ranges.iter().any(|&(a, b)| a <= v && v <= b),
            _ => true,
        }
    }

    /// The multiplexor value a sender writes for this signal: its `mN`, or with `SG_MUL_VAL_`
    /// ranges the first value of the first range.
    pub fn tx_mux_value(&self) -> Option<u64> {
        match self.mux {
            Mux::Multiplexed(m) => Some(self.mux_ranges.first().map_or(m, |r| r.0)),
            _ => None,
        }
    }

    /// The multiplexor values (inclusive ranges) this signal is present for; `None` if it is
    /// not multiplexed.
    fn presence(&self) -> Option<Vec<(u64, u64)>> {
        match self.mux {
            Mux::Multiplexed(m) if self.mux_ranges.is_empty() => Some(vec![(m, m)]),
            Mux::Multiplexed(_) => Some(self.mux_ranges.clone()),
            _ => None,
        }
    }
}

impl Database {
    /// Reads and checks a DBC file (UTF-8, or cp1252 as CANdb++ writes it).
    pub fn load(path: &std::path::Path) -> Result<Self, DbcError> {
        load::load(path)
    }

    /// Checks DBC text; `path` is used in messages only.
    pub fn parse(path: &std::path::Path, text: &str) -> Result<Self, DbcError> {
        load::parse(path, text, "UTF-8")
    }

    /// The message of that name.
    pub fn message(&self, name: &str) -> Option<&Message> {
        self.messages.iter().find(|m| m.name == name)
    }

    /// The clean message with that ID (index, message); a defective one is never matched.
    pub fn by_id(&self, id: u32, extended: bool) -> Option<(usize, &Message)> {
        self.messages
            .iter()
            .enumerate()
            .find(|(_, m)| m.id == id && m.extended == extended && m.defects.is_empty())
    }

    /// Every defect, as `(message, defect)`, in file order.
    pub fn defects(&self) -> impl Iterator<Item = (&Message, &Defect)> {
        self.messages
            .iter()
            .flat_map(|m| m.defects.iter().map(move |d| (m, d)))
    }
}

impl Message {
    /// The signal of that name (index, signal).
    pub fn signal(&self, name: &str) -> Option<(usize, &Signal)> {
        self.signals
            .iter()
            .enumerate()
            .find(|(_, s)| s.name == name)
    }

    /// The multiplexor signal, if the message is multiplexed.
    pub fn multiplexor(&self) -> Option<&Signal> {
        self.signals.iter().find(|s| s.mux == Mux::Multiplexor)
    }

    /// The ID as a DBC writes it (bit 31 set for a 29-bit ID).
    pub fn dbc_id(&self) -> u32 {
        if self.extended {
            self.id | 0x8000_0000
        } else {
            self.id
        }
    }

    /// The ID as can-utils writes it: `123` or `12345678`.
    pub fn id_text(&self) -> String {
        if self.extended {
            format!("{:08X}", self.id)
        } else {
            format!("{:03X}", self.id)
        }
    }

    /// Whether signal `s` is present in `data` (multiplexed signals only for their value).
    pub fn present(&self, s: &Signal, data: &[u8]) -> bool {
        match s.mux {
            Mux::Multiplexed(_) => self
                .multiplexor()
                .is_some_and(|m| s.present_for(m.get_raw(data))),
            _ => true,
        }
    }

    /// Two signals that can be present together and share a bit, if any.
    pub(crate) fn overlap(&self) -> Option<(&Signal, &Signal)> {
        for (i, a) in self.signals.iter().enumerate() {
            for b in &self.signals[i + 1..] {
                let together = match (a.presence(), b.presence()) {
                    (Some(x), Some(y)) => x
                        .iter()
                        .any(|&(a0, a1)| y.iter().any(|&(b0, b1)| a0 <= b1 && b0 <= a1)),
                    _ => true,
                };
                if together && a.mask().iter().zip(b.mask()).any(|(x, y)| x & y != 0) {
                    return Some((a, b));
                }
            }
        }
        None
    }

    /// Worst-case time of one frame on the wire \[s\] at `nominal` bit/s. A CAN FD frame (more
    /// than 8 bytes) sends its data phase at `data` bit/s (bit-rate switch) when given, else
    /// at the nominal rate.
    ///
    /// Classic: [`Self::worst_case_bits`]. FD (ISO 11898-1:2015): at the nominal rate the
    /// arbitration field up to BRS (17 bits, 36 with a 29-bit ID) with its worst-case stuff
    /// bits, then CRC delimiter, ACK, ACK delimiter, EOF and interframe space (13 bits); at
    /// the data rate ESI, DLC and the payload (5 + 8n bits) with a stuff bit every 4, the
    /// stuff count (4), the CRC (17 bits up to 16 bytes, else 21) and its fixed stuff bits
    /// (one per 4 CRC bits and one before the stuff count: 5 or 6).
    pub fn wire_time_s(&self, nominal: f64, data: Option<f64>) -> f64 {
        wire_time_s(self.dlc, self.extended, nominal, data)
    }

    /// Worst-case frame length on the wire \[bits\] with bit stuffing and the interframe space:
    /// 47 + 8n (+ 18 for a 29-bit ID) plus ⌊(34 + 8n − 1)/4⌋ stuff bits (54 with a 29-bit ID).
    /// For a CAN FD frame this is the same formula at the nominal rate, an upper bound.
    pub fn worst_case_bits(&self) -> u32 {
        worst_case_bits(self.dlc, self.extended)
    }
}

/// Worst-case time on the wire \[s\] of a frame of `dlc` bytes: up to 8 bytes a classic
/// frame at `nominal` bit/s ([`Message::worst_case_bits`]); longer, a CAN FD frame with its
/// arbitration phase at `nominal` and its data phase at `data` (or `nominal`).
pub fn wire_time_s(dlc: u8, extended: bool, nominal: f64, data: Option<f64>) -> f64 {
    let n = u32::from(dlc);
    if n <= 8 {
        return worst_case_bits(dlc, extended) as f64 / nominal;
    }
    let arb = if extended { 36 } else { 17 };
    let nominal_bits = arb + (arb - 1) / 4 + 13;
    let payload = 5 + 8 * n;
    let crc = if n <= 16 { 17 } else { 21 };
    let data_bits = payload + payload / 4 + 4 + crc + crc / 4 + 1;
    nominal_bits as f64 / nominal + data_bits as f64 / data.unwrap_or(nominal)
}

/// Worst-case frame length on the wire \[bits\] (see [`Message::worst_case_bits`]).
pub fn worst_case_bits(dlc: u8, extended: bool) -> u32 {
    let n = u32::from(dlc);
    if extended {
        67 + 8 * n + (54 + 8 * n - 1) / 4
    } else {
        47 + 8 * n + (34 + 8 * n - 1) / 4
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sig(start: u16, size: u8, order: ByteOrder, signed: bool) -> Signal {
        let vt = if signed {
            ValueType::Signed
        } else {
            ValueType::Unsigned
        };
        Signal::new("s", start, size, order, vt)
    }

    #[test]
    fn fd_frames_spend_their_payload_at_the_data_rate() {
        let mut m = Message {
            name: "M".into(),
            line: 1,
            id: 0x10,
            extended: false,
            dlc: 8,
            signals: Vec::new(),
            cycle: Cycle::Unset,
            comment: None,
            transmitter: None,
            defects: Vec::new(),
        };
        // Classic 8 bytes, 11-bit: 47 + 64 + 24 stuff bits = 135 bits = 270 µs at 500 kbit/s.
        assert_eq!(m.worst_case_bits(), 135);
        assert!((m.wire_time_s(500e3, Some(2e6)) - 270e-6).abs() < 1e-12);
        // 64 bytes at 500 k / 2 M: 34 nominal bits (68 µs) and 517 + 129 + 4 + 21 + 6 = 677
        // data bits (338.5 µs).
        m.dlc = 64;
        assert!((m.wire_time_s(500e3, Some(2e6)) - (68e-6 + 338.5e-6)).abs() < 1e-12);
        // Without a bit-rate switch every bit goes at the nominal rate.
        assert!((m.wire_time_s(500e3, None) - 711.0 / 500e3).abs() < 1e-12);
        // 20 bytes, 29-bit ID: 36 + 8 + 13 = 57 nominal; 165 + 41 + 4 + 21 + 6 = 237 data.
        m.dlc = 20;
        m.extended = true;
        assert!((m.wire_time_s(500e3, Some(2e6)) - (57.0 / 500e3 + 237.0 / 2e6)).abs() < 1e-12);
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

    #[test]
    fn floats_are_ieee_bits_in_both_orders() {
        // 1.0f32 is 0x3F800000: Intel puts the LSB first, Motorola the MSB.
        let mut d = [0u8; 8];
        Signal::new("f", 0, 32, ByteOrder::Intel, ValueType::Float32).encode(&mut d, 1.0);
        assert_eq!(&d[..4], &[0x00, 0x00, 0x80, 0x3F]);
        let mut d = [0u8; 8];
        Signal::new("f", 7, 32, ByteOrder::Motorola, ValueType::Float32).encode(&mut d, 1.0);
        assert_eq!(&d[..4], &[0x3F, 0x80, 0x00, 0x00]);
        let mut d = [0u8; 8];
        let s = Signal::new("d", 0, 64, ByteOrder::Intel, ValueType::Float64);
        s.encode(&mut d, -2.5);
        assert_eq!(d, (-2.5f64).to_le_bytes());
        assert_eq!(s.decode(&d), (-2.5, false));
    }
}
