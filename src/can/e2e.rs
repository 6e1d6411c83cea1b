//! End-to-end protection in the manner of AUTOSAR E2E profile 1: a 4-bit alive counter that
//! counts 0…14 and a CRC-8/SAE-J1850 over the 16-bit data ID and every payload byte but the
//! CRC byte. A frame with a bad CRC, a repeated (stale) counter or a counter jump beyond the
//! allowed loss is rejected before a single signal is decoded: no partial update.

use crc::{CRC_8_SAE_J1850, Crc};

const CRC8: Crc<u8> = Crc::<u8>::new(&CRC_8_SAE_J1850);

/// Counter values run 0..=14; 15 is never sent (profile 1).
pub const COUNTER_MODULO: u8 = 15;

/// CRC over the data ID (low byte, high byte) and the payload without the CRC byte.
pub fn crc8(data_id: u16, payload: &[u8], crc_byte: usize) -> u8 {
    let mut d = CRC8.digest();
    d.update(&data_id.to_le_bytes());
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
    /// More frames lost than allowed; the checker resynchronises on this frame.
    WrongSequence,
}

/// Receive-side state of one protected message.
#[derive(Debug, Clone, Copy)]
pub struct Checker {
    last: Option<u8>,
    /// Largest accepted counter step (1 = no frame may be lost).
    pub max_delta: u8,
}

impl Checker {
    pub fn new(max_delta: u8) -> Self {
        Self {
            last: None,
            max_delta: max_delta.clamp(1, COUNTER_MODULO - 1),
        }
    }

    pub fn reset(&mut self) {
        self.last = None;
    }

    pub fn check(
        &mut self,
        data_id: u16,
        payload: &[u8],
        crc_byte: usize,
        crc: u8,
        counter: u8,
    ) -> Verdict {
        if crc8(data_id, payload, crc_byte) != crc {
            return Verdict::BadCrc;
        }
        self.check_counter(counter)
    }

    /// The alive-counter rules alone (a message with a counter but no CRC).
    pub fn check_counter(&mut self, counter: u8) -> Verdict {
        if counter >= COUNTER_MODULO {
            return Verdict::BadCounter;
        }
        let verdict = match self.last {
            None => Verdict::Ok,
            Some(l) => {
                let delta = (counter + COUNTER_MODULO - l) % COUNTER_MODULO;
                if delta == 0 {
                    return Verdict::Repeated;
                } else if delta <= self.max_delta {
                    Verdict::Ok
                } else {
                    Verdict::WrongSequence
                }
            }
        };
        self.last = Some(counter);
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
    fn counter_sequence_rules() {
        let mut c = Checker::new(2);
        let p = [0u8, 1, 2, 3];
        let crc = crc8(0x100, &p, 0);
        assert_eq!(c.check(0x100, &p, 0, crc, 14), Verdict::Ok);
        assert_eq!(c.check(0x100, &p, 0, crc, 14), Verdict::Repeated);
        assert_eq!(c.check(0x100, &p, 0, crc, 0), Verdict::Ok); // wraps 14 → 0
        assert_eq!(c.check(0x100, &p, 0, crc, 2), Verdict::Ok); // one lost
        assert_eq!(c.check(0x100, &p, 0, crc, 6), Verdict::WrongSequence);
        assert_eq!(c.check(0x100, &p, 0, crc, 7), Verdict::Ok); // resynchronised
        assert_eq!(c.check(0x100, &p, 0, crc ^ 1, 8), Verdict::BadCrc);
        assert_eq!(c.check(0x100, &p, 0, crc, 15), Verdict::BadCounter);
        assert_eq!(
            c.check(0x101, &p, 0, crc, 8),
            Verdict::BadCrc,
            "the data ID is in the CRC"
        );
    }
}
