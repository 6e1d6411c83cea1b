//! The link as the loop sees it, without hardware: transmit order and a short queue, the
//! controller state reaching `EMU_DIAG` and the summary. (The netlink parser is tested in
//! `src/can/link.rs` against kernel-layout messages; the real vcan0 in `tests/vcan.rs`.)

use crate::common;

use std::collections::VecDeque;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};

use leafhil::can::link::CanState;
use leafhil::can::map::arbitration_key;
use leafhil::can::{Bus, BusError, BusStats, Frame, Received, Sent};
use leafhil::rt::hil::State;

#[test]
fn frames_go_out_in_arbitration_order() {
    for hil_path in ["config/hil.toml", "tests/fixtures/rig/hil_foreign.toml"] {
        let h = leafhil::config::hil::load(Path::new(hil_path)).unwrap();
        let model = leafhil::config::load(&h.model_path).unwrap().into_model();
        let mut map = h.emulator_map(model.as_ref(), model.step_ns()).unwrap();
        let mut frames = Vec::new();
        map.encode_due(0, &vec![0.0; model.outputs().len()], &[0.0; 64], |f| {
            frames.push(*f)
        });
        assert_eq!(frames.len(), map.tx_count(), "all due at cycle 0");
        let keys: Vec<_> = frames
            .iter()
            .map(|f| arbitration_key(f.raw_id(), f.is_extended()))
            .collect();
        assert!(
            keys.windows(2).all(|w| w[0] < w[1]),
            "{hil_path}: {frames:?}"
        );
    }
    // On the wire an 11-bit frame beats a 29-bit one with the same base ID, and any 29-bit
    // frame whose base ID is lower.
    assert!(arbitration_key(0x500, false) < arbitration_key(0x500 << 18, true));
    assert!(arbitration_key(0x4FF << 18 | 0x3_FFFF, true) < arbitration_key(0x500, false));
}

/// A transmit queue of `capacity` frames that the wire empties by `per_cycle` frames a
/// cycle (at the loop's first read of the cycle) into the in-process bus.
struct ShortQueue {
    inner: Box<dyn Bus>,
    queue: VecDeque<Frame>,
    capacity: usize,
    per_cycle: usize,
    new_cycle: bool,
    stats: BusStats,
}

impl Bus for ShortQueue {
    fn send(&mut self, f: &Frame) -> Result<Sent, BusError> {
        self.new_cycle = true;
        if self.queue.len() >= self.capacity {
            self.stats.tx_dropped += 1;
            return Ok(Sent::Dropped);
        }
        self.queue.push_back(*f);
        self.stats.tx_frames += 1;
        Ok(Sent::Queued)
    }
    fn recv(&mut self) -> Result<Option<Received>, BusError> {
        if std::mem::take(&mut self.new_cycle) {
            for _ in 0..self.per_cycle {
                if let Some(f) = self.queue.pop_front() {
                    self.inner.send(&f)?;
                }
            }
        }
        self.inner.recv()
    }
    fn stats(&self) -> BusStats {
        self.stats
    }
    fn reopen(&mut self) -> Result<bool, BusError> {
        Ok(true)
    }
    fn name(&self) -> &str {
        "short"
    }
}

/// config/hil.toml with its `[[tx]]` messages listed in reverse (EMU_FORCE last), so the
/// transmit order cannot come from the file.
fn reversed_tx_config() -> std::path::PathBuf {
    let text = std::fs::read_to_string("config/hil.toml").unwrap();
    let cwd = std::env::current_dir().unwrap();
    let (head, tail) = text.split_once("[[tx]]").unwrap();
    let mut blocks: Vec<&str> = tail.split("[[tx]]").collect();
    blocks.reverse();
    let head = head
        .replace(
            "model = \"rig_spring.toml\"",
            &format!("model = {:?}", cwd.join("config/rig_spring.toml")),
        )
        .replace(
            "dbc = \"../dbc/leafhil.dbc\"",
            &format!("dbc = {:?}", cwd.join("dbc/leafhil.dbc")),
        );
    let body: String = blocks.iter().map(|b| format!("[[tx]]{b}\n")).collect();
    let path = std::env::temp_dir().join(format!("leafhil-reversed-{}.toml", std::process::id()));
    std::fs::write(&path, format!("{head}{body}")).unwrap();
    path
}

#[test]
fn a_short_queue_never_starves_the_force_frame() {
    let cfg = reversed_tx_config();
    let listed = std::fs::read_to_string(&cfg).unwrap();
    assert!(
        listed.rfind("EMU_FORCE") > listed.rfind("EMU_DIAG"),
        "EMU_FORCE listed last"
    );
    let mut nodes = leafhil::can::sim::bus(2, 4096);
    let rig = nodes.pop().unwrap();
    let emu = ShortQueue {
        inner: Box::new(nodes.pop().unwrap()),
        queue: VecDeque::new(),
        capacity: 2,
        per_cycle: 2,
        new_cycle: false,
        stats: BusStats::default(),
    };
    let mut b = common::bench_on_config(&cfg, Box::new(emu), Box::new(rig));
    let _ = std::fs::remove_file(&cfg);
    for _ in 0..3000 {
        b.step();
    }
    assert_eq!(b.hil.state(), State::Run);
    let drops = b.hil.map().tx_drops();
    let of = |m: &str| drops.iter().find(|d| d.0 == m).unwrap().1;
    // EMU_FORCE (0x200) goes first in every cycle and always finds the slot the wire freed.
    assert_eq!(of("EMU_FORCE"), 0, "{drops:?}");
    // The slower messages queue behind it and lose out when the queue is full: counted,
    // per message, and never waited for.
    let others: u64 = drops.iter().map(|d| d.1).sum();
    assert!(others > 0, "{drops:?}");
    // Each refusal is one message's drop; the messages after it in that cycle were not tried
    // (the queue was full) and are counted too.
    assert!(b.hil.bus_stats().tx_dropped >= 1 && others >= b.hil.bus_stats().tx_dropped);
    let s = b.hil.summary();
    assert_eq!(s.tx_drops, drops);
}

/// The in-process bus with a controller whose state the test sets.
struct Controlled {
    inner: Box<dyn Bus>,
    state: Arc<AtomicU8>,
}

impl Bus for Controlled {
    fn send(&mut self, f: &Frame) -> Result<Sent, BusError> {
        self.inner.send(f)
    }
    fn recv(&mut self) -> Result<Option<Received>, BusError> {
        self.inner.recv()
    }
    fn stats(&self) -> BusStats {
        let mut s = self.inner.stats();
        s.controller = CanState::from_code(u32::from(self.state.load(Ordering::SeqCst)));
        s
    }
    fn reopen(&mut self) -> Result<bool, BusError> {
        Ok(true)
    }
    fn name(&self) -> &str {
        "controlled"
    }
}

#[test]
fn the_controller_state_reaches_emu_diag_and_the_summary() {
    let db = leafhil::can::dbc::Database::load(Path::new("dbc/leafhil.dbc")).unwrap();
    let (_, diag) = db.by_id(0x211, false).unwrap();
    let (_, sig) = diag.signal("CAN_STATE").unwrap();
    let state = Arc::new(AtomicU8::new(0));
    let mut nodes = leafhil::can::sim::bus(2, 4096);
    let rig = nodes.pop().unwrap();
    let emu = Controlled {
        inner: Box::new(nodes.pop().unwrap()),
        state: state.clone(),
    };
    let mut b = common::bench_on(Box::new(emu), Box::new(rig));
    let last = |b: &mut common::Bench, cycles: usize| {
        let mut seen = None;
        for _ in 0..cycles {
            b.rig.send();
            b.hil.cycle();
            while let Some(f) = b.rig.player.bus.try_recv().unwrap() {
                if f.raw_id() == 0x211 {
                    seen = Some(sig.decode(f.data()).0);
                }
            }
        }
        seen
    };
    assert_eq!(last(&mut b, 300), Some(0.0), "error-active");
    for (code, want) in [(1u8, 1.0), (2, 2.0), (3, 3.0), (4, 3.0), (0, 0.0)] {
        state.store(code, Ordering::SeqCst);
        assert_eq!(last(&mut b, 200), Some(want), "kernel state {code}");
    }
    // The loop keeps serving: a controller state is a report, not a fault by itself (bus-off
    // itself fails the socket, which the fault tests cover).
    assert_eq!(b.hil.state(), State::Run);
    assert_eq!(b.hil.summary().bus.controller, Some(CanState::ErrorActive));
}
