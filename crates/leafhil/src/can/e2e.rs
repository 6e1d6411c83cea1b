//! End-to-end protection in the manner of AUTOSAR E2E profile 1, written down exactly so a
//! rig-side implementer can match it bit for bit:
//!
//! - **CRC**: CRC-8/SAE-J1850 — polynomial 0x1D, initial value 0xFF, final XOR 0xFF, no bit
//!   reflection (check value 0x4B over ASCII `123456789`) — for an 8-bit CRC signal. A 16-bit
//!   CRC signal gets CRC-16/CCITT-FALSE (AUTOSAR profile 5's CRC: polynomial 0x1021, initial
//!   value 0xFFFF, no final XOR, no reflection, check value 0x29B1), stored as the signal's
//!   raw value in its own byte order. The width follows the DBC: a rig that has the room for
//!   16 bits gets 256 times fewer random frames through (see [`Crc::escape_rate`]).
//! - **Data ID first**: an 11-bit frame ID as two bytes, low byte then high byte (profile 1's
//!   data ID mode "both"), so 0x100 feeds `00 01`; a 29-bit frame ID as four bytes,
//!   little-endian, with bit 31 set as the DBC writes it, so 0x10580000 feeds
//!   `00 00 58 90`. The two can never collide.
//! - **Then the payload**: every byte of the message's DLC in order, skipping the CRC's own
//!   byte or bytes (the alive counter's bits are included).
//! - **Alive counter**: 4 bits, counting 0, 1, …, 14, 0 (15 is never sent and is rejected).
//! - **Rejected before any signal is decoded** (no partial update): a bad CRC, counter 15, a
//!   repeated counter (stale frame), a step larger than `max_counter_jump` (frames lost).

use crc::{CRC_8_SAE_J1850, CRC_16_IBM_3740};

const CRC8: crc::Crc<u8> = crc::Crc::<u8>::new(&CRC_8_SAE_J1850);
/// CRC-16/IBM-3740 is the catalogue's name for CRC-16/CCITT-FALSE.
const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&CRC_16_IBM_3740);

/// Which CRC protects a message: chosen by the width of its CRC signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Crc {
    /// CRC-8/SAE-J1850 over an 8-bit, byte-aligned signal.
    Crc8,
    /// CRC-16/CCITT-FALSE over a 16-bit signal on two whole bytes.
    Crc16,
}

impl Crc {
    /// The CRC for a signal of `bits`, if there is one.
    pub(crate) fn for_width(bits: u8) -> Option<Self> {
        match bits {
            8 => Some(Crc::Crc8),
            16 => Some(Crc::Crc16),
            _ => None,
        }
    }

    /// Bytes the CRC occupies in the payload.
    pub fn bytes(self) -> usize {
        match self {
            Crc::Crc8 => 1,
            Crc::Crc16 => 2,
        }
    }

    /// The chance that one random frame, arriving between two genuine ones, is accepted:
    /// it must pass the CRC (2⁻ⁿ) and carry a counter 1…`max_delta` ahead of the last
    /// accepted one (`max_delta`/15).
    pub fn escape_rate(self, max_delta: u8) -> f64 {
        let pass = match self {
            Crc::Crc8 => 1.0 / 256.0,
            Crc::Crc16 => 1.0 / 65536.0,
        };
        pass * f64::from(max_delta) / f64::from(COUNTER_MODULO)
    }

    /// The CRC over the data ID and `payload` without the bytes `at..at + self.bytes()`.
    pub fn compute(self, data_id: &DataId, payload: &[u8], at: usize) -> u16 {
        let skip = at..at + self.bytes();
        let rest = payload
            .iter()
            .enumerate()
            .filter(|(i, _)| !skip.contains(i))
            .map(|(_, b)| b);
        match self {
            Crc::Crc8 => {
                let mut d = CRC8.digest();
                d.update(data_id.bytes());
                for b in rest {
                    d.update(std::slice::from_ref(b));
                }
                u16::from(d.finalize())
            }
            Crc::Crc16 => {
                let mut d = CRC16.digest();
                d.update(data_id.bytes());
                for b in rest {
                    d.update(std::slice::from_ref(b));
                }
                d.finalize()
            }
        }
    }
}

/// Counter values run 0..=14; 15 is never sent (profile 1).
pub(crate) const COUNTER_MODULO: u8 = 15;

/// The bytes a message's CRC starts with: see the module header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DataId {
    bytes: [u8; 4],
    len: u8,
}

impl DataId {
    /// The data ID of the frame with CAN ID `id` (`extended`: 29 bits).
    pub fn of_frame(id: u32, extended: bool) -> Self {
        if extended {
            Self {
                bytes: (id | 0x8000_0000).to_le_bytes(),
                len: 4,
            }
        } else {
            let b = id.to_le_bytes();
            Self {
                bytes: [b[0], b[1], 0, 0],
                len: 2,
            }
        }
    }

    /// The bytes that go into the CRC ahead of the payload.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes[..self.len as usize]
    }
}

/// CRC-8 over the data ID bytes and the payload without the CRC byte.
pub fn crc8(data_id: &DataId, payload: &[u8], crc_byte: usize) -> u8 {
    // An 8-bit CRC fits its type; only the u16 carrier's zero high byte is dropped.
    Crc::Crc8.compute(data_id, payload, crc_byte).to_le_bytes()[0]
}

/// What the E2E check says of a received frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// CRC right, counter in sequence.
    Ok,
    /// The CRC does not match: no signal of the frame is used.
    BadCrc,
    /// Counter out of range (15).
    BadCounter,
    /// Same counter as the last accepted frame: a stale or repeated frame.
    Repeated,
    /// A step larger than allowed from the last accepted frame: rejected, and the reference
    /// stays where it was (a stray frame cannot move it).
    WrongSequence,
    /// No valid sequence yet (start-up, or after a loss of sequence): this frame may start
    /// one, but is not accepted itself.
    NoSequence,
}

/// Receive-side state of one protected message, after AUTOSAR E2E profile 1's states
/// (INITIAL / VALID / WRONG SEQUENCE) with one change: a frame out of sequence never moves
/// the reference by itself. The rules:
///
/// - A frame is accepted only as the second of two frames whose counters step by
///   1…`max_delta`; so the first frame after start-up or a timeout is never accepted, and
///   one lucky random frame cannot be. Under CRC-8 the two must also be *in a row* (no frame
///   of this message with a bad CRC between them): otherwise, on pure garbage, the next
///   CRC-valid frame after a lucky one would be in step 2 times in 15 and RUN would be
///   reached on noise. Under CRC-16 that costs 2⁻¹⁶·2/15 ≈ 2·10⁻⁶ a frame, so bad frames in
///   between are tolerated, and a slow message still synchronises on a bus where every one
///   of its frames is surrounded by corrupted ones.
/// - Synchronised: a step of 1…`max_delta` from the last accepted counter is accepted; 0 is
///   [`Verdict::Repeated`]; more is [`Verdict::WrongSequence`] and is kept as a candidate —
///   if the next frame continues the candidate (a real gap, or a rig that restarted), the
///   checker resynchronises on that next frame, which is accepted; if the next frame
///   continues the old reference instead (a stray frame), the stray is forgotten.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Checker {
    /// Last accepted counter.
    last: Option<u8>,
    /// The previous frame's counter, if it had a good CRC but was not accepted.
    candidate: Option<u8>,
    /// Largest accepted counter step (1 = no frame may be lost).
    pub max_delta: u8,
    /// A bad CRC clears the candidate (CRC-8; see the rules above).
    bad_breaks_start: bool,
}

impl Checker {
    /// A checker for a message protected by `crc` (`None`: an alive counter alone).
    pub(crate) fn new(max_delta: u8, crc: Option<Crc>) -> Self {
        Self {
            last: None,
            candidate: None,
            max_delta: max_delta.clamp(1, COUNTER_MODULO - 1),
            bad_breaks_start: crc != Some(Crc::Crc16),
        }
    }

    /// The last accepted frame's alive counter, if one was.
    pub(crate) fn last_counter(&self) -> Option<u8> {
        self.last
    }

    /// A frame in sequence has been seen since start-up.
    pub(crate) fn synchronised(&self) -> bool {
        self.last.is_some()
    }

    /// Takes `counter` as the last accepted one (for decoding a recorded log, where the
    /// first frame is as trustworthy as the rest).
    pub(crate) fn adopt(&mut self, counter: u8) {
        self.last = Some(counter);
        self.candidate = None;
    }

    /// `crc_ok`: the received CRC matched the one computed over the frame.
    pub fn check(&mut self, crc_ok: bool, counter: u8) -> Verdict {
        if !crc_ok {
            if self.bad_breaks_start {
                self.candidate = None;
            }
            return Verdict::BadCrc;
        }
        self.check_counter(counter)
    }

    fn in_step(&self, from: u8, to: u8) -> bool {
        let d = (to + COUNTER_MODULO - from) % COUNTER_MODULO;
        (1..=self.max_delta).contains(&d)
    }

    /// The alive-counter rules alone (a message with a counter but no CRC).
    pub(crate) fn check_counter(&mut self, counter: u8) -> Verdict {
        if counter >= COUNTER_MODULO {
            self.candidate = None;
            return Verdict::BadCounter;
        }
        let follows_candidate = self.candidate.is_some_and(|c| self.in_step(c, counter));
        let verdict = match self.last {
            Some(l) if l == counter => return Verdict::Repeated,
            Some(l) if self.in_step(l, counter) => Verdict::Ok,
            _ if follows_candidate => Verdict::Ok,
            Some(_) => Verdict::WrongSequence,
            None => Verdict::NoSequence,
        };
        if verdict == Verdict::Ok {
            self.last = Some(counter);
            self.candidate = None;
        } else {
            self.candidate = Some(counter);
        }
        verdict
    }
}

/// Send-side counter.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Counter(u8);

impl Counter {
    /// The value the last frame carried (a frozen counter repeats it).
    pub(crate) fn current(&self) -> u8 {
        (self.0 + COUNTER_MODULO - 1) % COUNTER_MODULO
    }

    /// The value for the next frame, then one step on (modulo 15).
    pub(crate) fn advance(&mut self) -> u8 {
        let c = self.0;
        self.0 = (self.0 + 1) % COUNTER_MODULO;
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc8_sae_j1850_check_value() {
        // The catalogue check value of CRC-8/SAE-J1850 over "123456789".
        assert_eq!(CRC8.checksum(b"123456789"), 0x4B);
    }

    #[test]
    fn autosar_crc_library_reference_values() {
        // AUTOSAR SWS CRC Library, CRC8 (SAE J1850) examples: data → result.
        let cases: [(&[u8], u8); 7] = [
            (&[0x00, 0x00, 0x00, 0x00], 0x59),
            (&[0xF2, 0x01, 0x83], 0x37),
            (&[0x0F, 0xAA, 0x00, 0x55], 0x79),
            (&[0x00, 0xFF, 0x55, 0x11], 0xB8),
            (
                &[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF],
                0xCB,
            ),
            (&[0x92, 0x6B, 0x55], 0x8C),
            (&[0xFF, 0xFF, 0xFF, 0xFF], 0x74),
        ];
        for (data, want) in cases {
            assert_eq!(CRC8.checksum(data), want, "{data:02X?}");
        }
    }

    #[test]
    fn data_id_bytes() {
        assert_eq!(DataId::of_frame(0x100, false).bytes(), &[0x00, 0x01]);
        assert_eq!(
            DataId::of_frame(0x1058_0000, true).bytes(),
            &[0x00, 0x00, 0x58, 0x90]
        );
        // Data ID then payload without the CRC byte, as one checksum.
        let p = [0xAAu8, 0x05, 0x10, 0x20];
        let want = CRC8.checksum(&[0x00, 0x01, 0x05, 0x10, 0x20]);
        assert_eq!(crc8(&DataId::of_frame(0x100, false), &p, 0), want);
        assert_ne!(
            crc8(&DataId::of_frame(0x100, true), &p, 0),
            want,
            "an extended 0x100 is another data ID"
        );
    }

    #[test]
    fn counter_sequence_rules() {
        let mut c = Checker::new(2, Some(Crc::Crc8));
        assert_eq!(c.check(true, 13), Verdict::NoSequence);
        assert_eq!(c.check(true, 14), Verdict::Ok, "two in a row");
        assert_eq!(c.check(true, 14), Verdict::Repeated);
        assert_eq!(c.check(true, 0), Verdict::Ok); // wraps 14 → 0
        assert_eq!(c.check(true, 2), Verdict::Ok); // one lost
        // A stray frame out of sequence: rejected, and the genuine next one still fits.
        assert_eq!(c.check(true, 9), Verdict::WrongSequence);
        assert_eq!(c.check(true, 3), Verdict::Ok);
        // A real gap (or a restarted rig): the second frame of the new run is accepted.
        assert_eq!(c.check(true, 10), Verdict::WrongSequence);
        assert_eq!(c.check(true, 11), Verdict::Ok, "resynchronised");
        // A bad CRC between two frames breaks the sequence they would start.
        let mut c = Checker::new(2, Some(Crc::Crc8));
        assert_eq!(c.check(true, 4), Verdict::NoSequence);
        assert_eq!(c.check(false, 5), Verdict::BadCrc);
        assert_eq!(c.check(true, 6), Verdict::NoSequence);
        assert_eq!(c.check(true, 7), Verdict::Ok);
        assert_eq!(c.check(false, 8), Verdict::BadCrc);
        assert_eq!(c.check(true, 15), Verdict::BadCounter);
    }

    #[test]
    fn under_crc16_a_sequence_starts_across_bad_frames() {
        let mut c = Checker::new(2, Some(Crc::Crc16));
        assert_eq!(c.check(true, 4), Verdict::NoSequence);
        for _ in 0..100 {
            assert_eq!(c.check(false, 9), Verdict::BadCrc);
        }
        assert_eq!(c.check(true, 5), Verdict::Ok);
        // Everything else is as under CRC-8.
        assert_eq!(c.check(true, 5), Verdict::Repeated);
        assert_eq!(c.check(true, 12), Verdict::WrongSequence);
        assert_eq!(c.check(true, 6), Verdict::Ok);
    }

    #[test]
    fn the_data_id_is_in_the_crc() {
        let p = [0u8, 1, 2, 3];
        for kind in [Crc::Crc8, Crc::Crc16] {
            let a = kind.compute(&DataId::of_frame(0x100, false), &p, 0);
            assert_ne!(a, kind.compute(&DataId::of_frame(0x101, false), &p, 0));
            assert_ne!(a, kind.compute(&DataId::of_frame(0x100, true), &p, 0));
        }
    }

    #[test]
    fn crc16_ccitt_false_reference_values() {
        // Catalogue check value of CRC-16/CCITT-FALSE, and the AUTOSAR SWS CRC Library's
        // CRC16 examples (CCITT-FALSE, 0x1021, init 0xFFFF).
        assert_eq!(CRC16.checksum(b"123456789"), 0x29B1);
        let cases: [(&[u8], u16); 7] = [
            (&[0x00, 0x00, 0x00, 0x00], 0x84C0),
            (&[0xF2, 0x01, 0x83], 0xD374),
            (&[0x0F, 0xAA, 0x00, 0x55], 0x2023),
            (&[0x00, 0xFF, 0x55, 0x11], 0xB8F9),
            (
                &[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF],
                0xF53F,
            ),
            (&[0x92, 0x6B, 0x55], 0x0745),
            (&[0xFF, 0xFF, 0xFF, 0xFF], 0x1D0F),
        ];
        for (data, want) in cases {
            assert_eq!(CRC16.checksum(data), want, "{data:02X?}");
        }
        // Both CRC bytes are skipped, wherever they sit.
        let p = [0x11u8, 0xAA, 0xBB, 0x22];
        let want = CRC16.checksum(&[0x00, 0x01, 0x11, 0x22]);
        assert_eq!(
            Crc::Crc16.compute(&DataId::of_frame(0x100, false), &p, 1),
            want
        );
    }
}
