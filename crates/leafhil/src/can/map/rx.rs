//! Received frames into ports: the ID looked up by binary search, E2E checked before a
//! signal is touched, each message's receive watchdog. No allocation, no lookup by name.

use super::CanMap;
use crate::can::e2e::Verdict;
use crate::can::frame::Frame;

/// What happened to a received frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RxOutcome {
    /// Decoded into the inputs; `clamped` if a value was outside its DBC range.
    Accepted {
        /// Index of the receive message (config order).
        rx: usize,
        /// A decoded value was outside the signal's DBC range and was clamped to it.
        clamped: bool,
    },
    /// Rejected by E2E; no signal changed.
    Rejected {
        /// Index of the receive message (config order).
        rx: usize,
        /// What the E2E check found.
        verdict: Verdict,
    },
    /// An ID the map does not receive.
    Unknown,
    /// An ID another protocol on the same bus uses, as the config says (XCP on CAN): not the
    /// map's, and not unknown.
    Foreign,
}

impl CanMap {
    /// For decoding a recorded log: the first frame of each message is accepted rather than
    /// taken as the start of a sequence (every later rule stays).
    pub(crate) fn trust_first_frames(&mut self) {
        self.trust_first = true;
    }

    /// IDs (id, 29-bit) another protocol shares the bus with: their frames are
    /// [`RxOutcome::Foreign`], not counted as unknown.
    pub(crate) fn share_bus_with(&mut self, ids: &[(u32, bool)]) {
        self.foreign = ids.to_vec();
    }

    /// The receive messages' names, in config order (the `rx` of [`RxOutcome`]).
    pub fn rx_names(&self) -> &[String] {
        &self.rx_names
    }

    /// How many messages the map receives.
    pub fn rx_count(&self) -> usize {
        self.rx.len()
    }

    /// The alive counter of receive message `i`'s last accepted frame, if it has a counter and
    /// a frame was accepted.
    pub(crate) fn last_alive(&self, i: usize) -> Option<u8> {
        let rx = self.rx.get(i)?;
        rx.e2e.as_ref()?;
        rx.checker.last_counter()
    }

    /// The received frame's E2E check and, if it passes, its bound signals into `inputs`.
    pub fn on_frame(&mut self, f: &Frame, now_ns: u64, inputs: &mut [f64]) -> RxOutcome {
        let key = (f.raw_id(), f.is_extended());
        let Ok(pos) = self
            .rx_index
            .binary_search_by(|(id, ext, _)| (*id, *ext).cmp(&key))
        else {
            if self.foreign.contains(&key) {
                return RxOutcome::Foreign;
            }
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
            // A 4-bit signal (the map refuses another width): always in range.
            let counter = u8::try_from(m.signals[e.alive].get_raw(data)).unwrap_or(u8::MAX);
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
    pub(crate) fn never_seen(&self) -> u32 {
        self.rx.iter().enumerate().fold(0, |b, (i, r)| {
            if r.last_ok_ns.is_none() && i < 32 {
                b | 1 << i
            } else {
                b
            }
        })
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
}
