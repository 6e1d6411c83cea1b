//! The sample feed: every cycle's values out of the loop, each one, for a reader that must
//! not miss any (XCP DAQ, which lines its samples up with `loop.csv`). The tap
//! ([`super::tap`]) hands over the newest view; this hands over all of them.
//!
//! Owns the hand-over only. While a reader has armed it, the loop writes one sample per
//! cycle — its number, its deadline, the inputs, outputs and runtime values — into a
//! single-producer single-consumer ring of `f64` slots (`rtrb`: wait-free, allocated once).
//! Unarmed, the loop's cost is one relaxed load. A full ring drops the sample and counts it:
//! the loop never waits for a reader, and the gap shows as a missing cycle number, which the
//! reader reports (XCP's `EV_DAQ_OVERLOAD`). What the reader makes of a sample lives with it.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Slots before a sample's values: its cycle and its deadline, as `f64::from_bits`.
const HEAD: usize = 2;

/// The loop's end.
pub struct FeedWriter {
    ring: rtrb::Producer<f64>,
    armed: Arc<AtomicBool>,
    /// The newest cycle's deadline since the loop started \[ns\], for the reader's clock.
    now_ns: Arc<AtomicU64>,
    width: usize,
    /// Samples the ring had no room for.
    pub dropped: u64,
}

/// The reader's end.
pub struct FeedReader {
    ring: rtrb::Consumer<f64>,
    armed: Arc<AtomicBool>,
    now_ns: Arc<AtomicU64>,
    /// The sample's values: inputs, outputs, runtime.
    values: Vec<f64>,
    head: [f64; HEAD],
    layout: Layout,
}

/// The loop's clock as the feed last saw it, for a reader's other threads.
#[derive(Debug, Clone)]
pub struct FeedClock(Arc<AtomicU64>);

impl FeedClock {
    /// The newest cycle's deadline since the loop started \[ns\] (0 before the first).
    pub fn now_ns(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// How many values of each kind a sample carries, in this order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Input ports.
    pub inputs: usize,
    /// Output ports.
    pub outputs: usize,
    /// Runtime values ([`super::hil::runtime_names`]).
    pub runtime: usize,
}

impl Layout {
    /// Values per sample.
    pub fn width(&self) -> usize {
        self.inputs + self.outputs + self.runtime
    }
}

/// One cycle as the feed carries it.
#[derive(Debug, Clone, Copy)]
pub struct Sample<'a> {
    /// The loop's cycle number (consecutive: a gap is a dropped sample).
    pub cycle: u64,
    /// The cycle's deadline since the loop started \[ns\] (`loop.csv`'s `t_ns`).
    pub t_ns: u64,
    /// Inputs, outputs and runtime values, as [`Layout`] orders them.
    pub values: &'a [f64],
}

/// A feed of samples laid out as `layout`, holding up to `samples` of them between reads.
pub fn feed(layout: Layout, samples: usize) -> (FeedWriter, FeedReader) {
    let width = layout.width();
    let (ring, rx) = rtrb::RingBuffer::new(samples.max(1) * (HEAD + width));
    let armed = Arc::new(AtomicBool::new(false));
    let now_ns = Arc::new(AtomicU64::new(0));
    (
        FeedWriter {
            ring,
            armed: armed.clone(),
            now_ns: now_ns.clone(),
            width,
            dropped: 0,
        },
        FeedReader {
            ring: rx,
            armed,
            now_ns,
            values: vec![0.0; width],
            head: [0.0; HEAD],
            layout,
        },
    )
}

impl FeedWriter {
    /// One cycle's sample, if a reader has armed the feed. Slices of other lengths than the
    /// layout's are padded with NaN or cut (never a panic in the loop).
    #[inline]
    pub fn push(&mut self, cycle: u64, t_ns: u64, inputs: &[f64], outputs: &[f64], rt: &[f64]) {
        self.now_ns.store(t_ns, Ordering::Relaxed);
        if !self.armed.load(Ordering::Acquire) {
            return;
        }
        let Ok(chunk) = self.ring.write_chunk_uninit(HEAD + self.width) else {
            self.dropped += 1;
            return;
        };
        let head = [f64::from_bits(cycle), f64::from_bits(t_ns)];
        let values = inputs
            .iter()
            .chain(outputs)
            .chain(rt)
            .copied()
            .chain(std::iter::repeat(f64::NAN));
        chunk.fill_from_iter(head.into_iter().chain(values));
    }
}

impl FeedReader {
    /// What a sample carries.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Starts (`true`) or stops the loop's writing. Stopping discards what waits, so the next
    /// start begins with the cycle after it.
    pub fn arm(&mut self, on: bool) {
        self.armed.store(on, Ordering::Release);
        if !on {
            let n = self.ring.slots();
            if let Ok(c) = self.ring.read_chunk(n) {
                c.commit_all();
            }
        }
    }

    /// Whether the loop is writing.
    pub fn armed(&self) -> bool {
        self.armed.load(Ordering::Relaxed)
    }

    /// The newest cycle's deadline since the loop started \[ns\] (0 before the first).
    pub fn now_ns(&self) -> u64 {
        self.now_ns.load(Ordering::Relaxed)
    }

    /// A handle on that clock.
    pub fn clock(&self) -> FeedClock {
        FeedClock(self.now_ns.clone())
    }

    /// The oldest sample waiting, taken out of the ring; `None` when none waits.
    pub fn pop(&mut self) -> Option<Sample<'_>> {
        if self.ring.slots() < HEAD + self.values.len() {
            return None;
        }
        self.ring.pop_entire_slice(&mut self.head).ok()?;
        self.ring.pop_entire_slice(&mut self.values).ok()?;
        Some(Sample {
            cycle: self.head[0].to_bits(),
            t_ns: self.head[1].to_bits(),
            values: &self.values,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const L: Layout = Layout {
        inputs: 2,
        outputs: 1,
        runtime: 1,
    };

    #[test]
    fn unarmed_nothing_is_written_and_armed_every_cycle_comes_out_in_order() {
        let (mut w, mut r) = feed(L, 4);
        w.push(0, 0, &[1.0, 2.0], &[3.0], &[4.0]);
        assert!(r.pop().is_none(), "unarmed");
        assert_eq!(r.now_ns(), 0);
        r.arm(true);
        for c in 1..=3u64 {
            w.push(
                c,
                c * 1_000_000,
                &[c as f64, -0.0],
                &[f64::MIN_POSITIVE],
                &[],
            );
        }
        assert_eq!(r.now_ns(), 3_000_000);
        for c in 1..=3u64 {
            let s = r.pop().unwrap();
            assert_eq!((s.cycle, s.t_ns), (c, c * 1_000_000));
            assert_eq!(s.values[..3], [c as f64, -0.0, f64::MIN_POSITIVE]);
            assert_eq!(s.values[1].to_bits(), (-0.0f64).to_bits(), "bit for bit");
            assert!(s.values[3].is_nan(), "a short slice is padded");
        }
        assert!(r.pop().is_none());
        assert_eq!(w.dropped, 0);
    }

    #[test]
    fn a_full_ring_drops_and_counts_and_disarming_empties_it() {
        let (mut w, mut r) = feed(L, 2);
        r.arm(true);
        for c in 0..5u64 {
            w.push(c, c, &[0.0; 2], &[0.0], &[0.0, 9.0]);
        }
        assert_eq!(w.dropped, 3);
        assert_eq!(r.pop().unwrap().cycle, 0);
        assert_eq!(r.pop().unwrap().values[3], 0.0, "a long slice is cut");
        assert!(r.pop().is_none());
        w.push(7, 7, &[], &[], &[]);
        r.arm(false);
        assert!(r.pop().is_none(), "disarming discards");
        w.push(8, 8, &[], &[], &[]);
        r.arm(true);
        assert!(r.pop().is_none(), "nothing written while disarmed");
        w.push(9, 9, &[], &[], &[]);
        assert_eq!(r.pop().unwrap().cycle, 9);
    }
}
