//! Ports into frames: what is due this cycle, its alive counter and CRC, the multiplexer's
//! turn, and the faults the console injects (drop, delay, freeze, corrupt, stick). Only a
//! frame the bus took counts as sent.

use super::CanMap;
use crate::can::Sent;
use crate::can::dbc::Mux;
use crate::can::frame::Frame;

/// Where a sent signal's value comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueSource {
    /// Index into the model's outputs.
    Port(usize),
    /// Index into the runtime values handed to [`CanMap::encode_due`].
    Runtime(usize),
}

/// A sent message as fault injection sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct TxMessage {
    /// DBC message name.
    pub name: String,
    /// Its bound signals, in the order a stick fault indexes them.
    pub signals: Vec<String>,
    /// It carries a CRC (a corrupt-CRC fault applies).
    pub crc: bool,
    /// It carries an alive counter (a freeze fault applies).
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

impl CanMap {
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
    pub(crate) fn transmit_due(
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
    pub(crate) fn set_tx_faults(&mut self, faults: &[TxFault]) {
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

    /// Number of sent messages: the most frames one cycle can send.
    pub fn tx_count(&self) -> usize {
        self.tx.len()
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
}
