//! End-to-end protection in the manner of AUTOSAR E2E profile 1, written down exactly so a
//! rig-side implementer can match it bit for bit:
//!
//! - **CRC**: CRC-8/SAE-J1850 — polynomial 0x1D, initial value 0xFF, final XOR 0xFF, no bit
//!   reflection (check value 0x4B over ASCII `123456789`).
//! - **Data ID first**: an 11-bit frame ID as two bytes, low byte then high byte (profile 1's
//!   data ID mode "both"), so 0x100 feeds `00 01`; a 29-bit frame ID as four bytes,
//!   little-endian, with bit 31 set as the DBC writes it, so 0x10580000 feeds
//!   `00 00 58 90`. The two can never collide.
//! - **Then the payload**: every byte of the message's DLC in order, skipping the CRC byte
//!   itself (the alive counter's bits are included).
//! - **Alive counter**: 4 bits, counting 0, 1, …, 14, 0 (15 is never sent and is rejected).
//! - **Rejected before any signal is decoded** (no partial update): a bad CRC, counter 15, a
//!   repeated counter (stale frame), a step larger than `max_counter_jump` (frames lost).

use crc::{CRC_8_SAE_J1850, Crc};

const CRC8: Crc<u8> = Crc::<u8>::new(&CRC_8_SAE_J1850);

/// Counter values run 0..=14; 15 is never sent (profile 1).
pub const COUNTER_MODULO: u8 = 15;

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
            let b = (id as u16).to_le_bytes();
            Self {
                bytes: [b[0], b[1], 0, 0],
                len: 2,
            }
        }
    }

    pub fn bytes(&self) -> &[u8] {
        &self.bytes[..self.len as usize]
    }
}

/// CRC over the data ID bytes and the payload without the CRC byte.
pub fn crc8(data_id: &DataId, payload: &[u8], crc_byte: usize) -> u8 {
    let mut d = CRC8.digest();
    d.update(data_id.bytes());
    for (i, b) in payload.iter().enumerate() {
        if i != crc_byte {
            d.update(std::slice::from_ref(b));
        }
    }
    d.finalize()
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Ok,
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
/// - A frame is accepted only as the second of two frames *in a row* (no frame of this
///   message with a bad CRC between them) whose counters step by 1…`max_delta`; so the
///   first frame after start-up or a timeout is never accepted, and one lucky random frame
///   cannot be.
/// - Synchronised: a step of 1…`max_delta` from the last accepted counter is accepted; 0 is
///   [`Verdict::Repeated`]; more is [`Verdict::WrongSequence`] and is kept as a candidate —
///   if the next frame continues the candidate (a real gap, or a rig that restarted), the
///   checker resynchronises on that next frame, which is accepted; if the next frame
///   continues the old reference instead (a stray frame), the stray is forgotten.
#[derive(Debug, Clone, Copy)]
pub struct Checker {
    /// Last accepted counter.
    last: Option<u8>,
    /// The previous frame's counter, if it had a good CRC but was not accepted.
    candidate: Option<u8>,
    /// Largest accepted counter step (1 = no frame may be lost).
    pub max_delta: u8,
}

impl Checker {
    pub fn new(max_delta: u8) -> Self {
        Self {
            last: None,
            candidate: None,
            max_delta: max_delta.clamp(1, COUNTER_MODULO - 1),
        }
    }

    /// Back to start-up: the next two frames in sequence are needed again.
    pub fn reset(&mut self) {
        self.last = None;
        self.candidate = None;
    }

    pub fn synchronised(&self) -> bool {
        self.last.is_some()
    }

    /// Takes `counter` as the last accepted one (for decoding a recorded log, where the
    /// first frame is as trustworthy as the rest).
    pub fn adopt(&mut self, counter: u8) {
        self.last = Some(counter);
        self.candidate = None;
    }

    pub fn check(
        &mut self,
        data_id: &DataId,
        payload: &[u8],
        crc_byte: usize,
        crc: u8,
        counter: u8,
    ) -> Verdict {
        if crc8(data_id, payload, crc_byte) != crc {
            // A bad frame breaks a sequence that was being started.
            self.candidate = None;
            return Verdict::BadCrc;
        }
        self.check_counter(counter)
    }

    fn in_step(&self, from: u8, to: u8) -> bool {
        let d = (to + COUNTER_MODULO - from) % COUNTER_MODULO;
        (1..=self.max_delta).contains(&d)
    }

    /// The alive-counter rules alone (a message with a counter but no CRC).
    pub fn check_counter(&mut self, counter: u8) -> Verdict {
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
pub struct Counter(u8);

impl Counter {
    pub fn advance(&mut self) -> u8 {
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
        let mut c = Checker::new(2);
        let p = [0u8, 1, 2, 3];
        let id = DataId::of_frame(0x100, false);
        let crc = crc8(&id, &p, 0);
        assert_eq!(c.check(&id, &p, 0, crc, 13), Verdict::NoSequence);
        assert_eq!(c.check(&id, &p, 0, crc, 14), Verdict::Ok, "two in a row");
        assert_eq!(c.check(&id, &p, 0, crc, 14), Verdict::Repeated);
        assert_eq!(c.check(&id, &p, 0, crc, 0), Verdict::Ok); // wraps 14 → 0
        assert_eq!(c.check(&id, &p, 0, crc, 2), Verdict::Ok); // one lost
        // A stray frame out of sequence: rejected, and the genuine next one still fits.
        assert_eq!(c.check(&id, &p, 0, crc, 9), Verdict::WrongSequence);
        assert_eq!(c.check(&id, &p, 0, crc, 3), Verdict::Ok);
        // A real gap (or a restarted rig): the second frame of the new run is accepted.
        assert_eq!(c.check(&id, &p, 0, crc, 10), Verdict::WrongSequence);
        assert_eq!(c.check(&id, &p, 0, crc, 11), Verdict::Ok, "resynchronised");
        // A bad CRC between two frames breaks the sequence they would start.
        c.reset();
        assert_eq!(c.check(&id, &p, 0, crc, 4), Verdict::NoSequence);
        assert_eq!(c.check(&id, &p, 0, crc ^ 1, 5), Verdict::BadCrc);
        assert_eq!(c.check(&id, &p, 0, crc, 6), Verdict::NoSequence);
        assert_eq!(c.check(&id, &p, 0, crc, 7), Verdict::Ok);
        assert_eq!(c.check(&id, &p, 0, crc ^ 1, 8), Verdict::BadCrc);
        assert_eq!(c.check(&id, &p, 0, crc, 15), Verdict::BadCounter);
        assert_eq!(
            c.check(&DataId::of_frame(0x101, false), &p, 0, crc, 8),
            Verdict::BadCrc,
            "the data ID is in the CRC"
        );
    }
}
