//! What the map puts on the wire: bus load, frames per second, a frame's time on the wire at
//! the link's bitrates, and the order arbitration gives frames.

use super::CanMap;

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

impl CanMap {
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

    /// The worst-case wire time \[s\] of message `name` (see [`crate::can::dbc::Message::wire_time_s`]).
    pub fn wire_time_s(&self, name: &str, nominal: f64, data: Option<f64>) -> Option<f64> {
        self.db
            .messages
            .iter()
            .find(|m| m.name == name)
            .map(|m| m.wire_time_s(nominal, data))
    }
}
