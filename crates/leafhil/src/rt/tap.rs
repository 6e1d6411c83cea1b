//! The live tap: what the operator's console shows, handed out of the loop without costing it
//! anything it cannot afford.
//!
//! Owns the hand-over only. Every `every`-th cycle the loop copies its ports, runtime values,
//! counters and the head of its wake-latency histogram into the back buffer of a triple buffer
//! (`triple_buffer`: wait-free, fixed buffers allocated once) and publishes it; a reader on
//! another thread takes the newest whole snapshot whenever it likes. The loop never waits,
//! never locks, never allocates for it, and a slow reader only misses snapshots — each one
//! carries its cycle number, so a gap is visible. What the reader does with a snapshot (HTTP,
//! JSON) lives in the binary, never here.

use triple_buffer::{Input, Output, triple_buffer};

use super::status::{Counters, FaultReason, State};
use crate::can::BusStats;

/// Wake-latency bins the snapshot carries: 1 µs each up to 1 ms (the rest counted above).
pub const LATENCY_BINS: usize = 1000;

/// One published view of the loop.
#[derive(Clone, Debug)]
pub struct Snapshot {
    /// Snapshots published before this one (0: none yet).
    pub seq: u64,
    /// The loop cycle it shows.
    pub cycle: u64,
    /// The cycle's deadline since the loop started \[ns\].
    pub t_ns: u64,
    /// The loop's state.
    pub state: State,
    /// Why it is in FAULT ([`FaultReason::None`] outside it).
    pub fault_reason: FaultReason,
    /// That cycle's wake latency \[ns\].
    pub latency_ns: u64,
    /// That cycle's execution, wake to the last frame out \[ns\].
    pub exec_ns: u64,
    /// The loop's counters.
    pub counters: Counters,
    /// The bus's counters.
    pub bus: BusStats,
    /// The model's inputs as the loop used them, its outputs as the model produced them.
    pub inputs: Vec<f64>,
    /// The outputs, in port order.
    pub outputs: Vec<f64>,
    /// [`super::hil::runtime_names`] values (`@state` … and `timeout.<message>`).
    pub runtime: Vec<f64>,
    /// Wake latency, 1 µs bins from 0; `latency_over`: samples at 1 ms or more.
    pub latency_hist: Vec<u32>,
    /// Wake-latency samples past the bins.
    pub latency_over: u64,
}

impl Snapshot {
    fn sized(inputs: usize, outputs: usize, runtime: usize) -> Self {
        Self {
            seq: 0,
            cycle: 0,
            t_ns: 0,
            state: State::Init,
            fault_reason: FaultReason::None,
            latency_ns: 0,
            exec_ns: 0,
            counters: Counters::default(),
            bus: BusStats::default(),
            inputs: vec![0.0; inputs],
            outputs: vec![0.0; outputs],
            runtime: vec![0.0; runtime],
            latency_hist: vec![0; LATENCY_BINS],
            latency_over: 0,
        }
    }
}

/// The loop's end.
pub struct TapWriter {
    input: Input<Snapshot>,
    every: u64,
    seq: u64,
}

/// The reader's end: one reader (the console server keeps it behind its own lock).
pub struct TapReader {
    output: Output<Snapshot>,
}

/// A tap for a loop with these port and runtime counts, publishing every `every` cycles
/// (at least 1).
pub fn tap(inputs: usize, outputs: usize, runtime: usize, every: u64) -> (TapWriter, TapReader) {
    let (input, output) = triple_buffer(&Snapshot::sized(inputs, outputs, runtime));
    (
        TapWriter {
            input,
            every: every.max(1),
            seq: 0,
        },
        TapReader { output },
    )
}

impl TapWriter {
    /// Whether `cycle` publishes.
    #[inline]
    pub fn due(&self, cycle: u64) -> bool {
        cycle.is_multiple_of(self.every)
    }

    /// Fills the back buffer through `fill` and publishes it. Slices of other lengths than
    /// the tap was made for are copied as far as both reach (never a panic in the loop).
    #[inline]
    pub fn publish(&mut self, fill: impl FnOnce(&mut Snapshot)) {
        self.seq += 1;
        let s = self.input.input_buffer_mut();
        fill(s);
        s.seq = self.seq;
        self.input.publish();
    }
}

/// Copies `src` into `dst` as far as both reach.
#[inline]
pub fn copy_into(dst: &mut [f64], src: &[f64]) {
    let n = dst.len().min(src.len());
    dst[..n].copy_from_slice(&src[..n]);
}

impl TapReader {
    /// The newest published snapshot (`seq` 0 before the first).
    pub fn latest(&mut self) -> &Snapshot {
        self.output.read()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reader_sees_the_newest_whole_snapshot() {
        let (mut w, mut r) = tap(2, 3, 1, 20);
        assert_eq!(r.latest().seq, 0);
        assert!(w.due(0) && !w.due(19) && w.due(40));
        for k in 1..=5u64 {
            w.publish(|s| {
                s.cycle = k * 20;
                copy_into(&mut s.outputs, &[k as f64, k as f64, k as f64, 99.0]);
            });
        }
        let s = r.latest();
        assert_eq!((s.seq, s.cycle), (5, 100));
        assert_eq!(s.outputs, vec![5.0; 3]);
        assert_eq!(s.inputs.len(), 2);
    }
}
