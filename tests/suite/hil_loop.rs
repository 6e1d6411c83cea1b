//! The loop end to end on the in-process bus, faster than real time through the mock clock.

use crate::common;

use common::{bench, bench_with, model};
use leafhil::can::Frame;
use leafhil::can::e2e::{DataId, crc8};
use leafhil::model::{Model, Port, StepStatus};
use leafhil::rt::MockClock;
use leafhil::rt::hil::{OutputPolicy, State};

fn out(b: &common::Bench, port: &str) -> f64 {
    let i = b.hil.model().output_index(port).unwrap();
    b.hil.sent()[i]
}

#[test]
fn waits_for_the_rig_then_runs_and_answers() {
    let mut b = bench();
    // No rig yet: WAIT_RIG with both receive timeouts flagged.
    for _ in 0..50 {
        let r = b.hil.cycle();
        assert_eq!(r.timeouts, 0b11);
    }
    assert_eq!(b.hil.state(), State::WaitRig);
    b.rig.recv();
    assert_eq!(b.rig.get("state"), 1.0, "EMU_STATE says WAIT_RIG");
    // (How much faster than real time this runs is measured in `cargo bench`, not here.)
    for k in 0..2000 {
        b.rig.set(
            "z.z_mm",
            40.0 * (k as f64 * 2e-3 * std::f64::consts::PI).sin(),
        );
        b.rig.set("brake.fx_n", 8000.0);
        b.step();
    }
    assert_eq!(b.hil.state(), State::Run);
    assert_eq!(b.rig.get("state"), 2.0);
    // The rig decodes the model's force to the DBC resolution (5 N).
    let fz = out(&b, "z.fz_n");
    assert!(
        (b.rig.get("z.fz_n") - fz).abs() <= 2.5,
        "{} vs {fz}",
        b.rig.get("z.fz_n")
    );
    assert!(fz > 40_000.0);
    let c = b.hil.counters();
    assert_eq!((c.bad_frames, c.overruns, c.model_faults), (0, 0, 0));
    // The loop used the rig's vertical setpoint to the DBC resolution (0.01 mm).
    let zi = b.hil.model().input_index("z.z_mm").unwrap();
    let expect = 40.0 * (1999.0 * 2e-3 * std::f64::consts::PI).sin();
    assert!((b.hil.inputs()[zi] - expect).abs() <= 0.005 + 1e-9);
}

#[test]
fn receive_timeout_faults_holds_outputs_and_recovers() {
    let mut b = bench();
    for _ in 0..200 {
        b.rig.set("z.z_mm", 30.0);
        b.step();
    }
    assert_eq!(b.hil.state(), State::Run);
    // The rig goes silent: 20 ms later the watchdog trips.
    let mut held = f64::NAN;
    for k in 0..25 {
        b.hil.cycle();
        if k < 19 {
            assert_eq!(b.hil.state(), State::Run, "cycle {k}");
        }
        if b.hil.state() == State::Run {
            held = out(&b, "z.fz_n");
        }
    }
    assert_eq!(b.hil.state(), State::Fault);
    assert_eq!(
        b.hil.fault_reason(),
        leafhil::rt::hil::FaultReason::RxTimeout
    );
    b.rig.recv();
    assert!(b.rig.frames_seen() > 0);
    let s = b.hil.summary();
    assert!(
        s.fault_reason.starts_with("rx timeout (RIG_CMD_A"),
        "{}",
        s.fault_reason
    );
    assert_eq!(
        out(&b, "z.fz_n"),
        held,
        "hold policy: the last value sent in RUN"
    );
    // It comes back by itself when valid frames return.
    b.rig.set("z.z_mm", -10.0);
    for _ in 0..3 {
        b.step();
    }
    assert_eq!(b.hil.state(), State::Run);
    assert!(out(&b, "z.fz_n") < held);
    assert_eq!(b.hil.counters().fault_entries, 1);
}

#[test]
fn ramp_policy_ramps_outputs_to_zero() {
    let mut b = bench_with(model(), |s| {
        s.policy = OutputPolicy::Ramp;
        s.ramp_ns = 100_000_000;
    });
    for _ in 0..200 {
        b.step();
    }
    let held = out(&b, "z.fz_n");
    for _ in 0..23 {
        b.hil.cycle();
    }
    assert_eq!(b.hil.state(), State::Fault);
    let mid = out(&b, "z.fz_n");
    assert!(mid < held && mid > 0.9 * held, "ramping: {mid} of {held}");
    for _ in 0..50 {
        b.hil.cycle();
    }
    let half = out(&b, "z.fz_n");
    assert!((half / held - 0.49).abs() < 0.02, "{half} of {held}");
    for _ in 0..60 {
        b.hil.cycle();
    }
    assert_eq!(out(&b, "z.fz_n"), 0.0);
}

fn cmd_a(counter: u8, z_raw: i16, corrupt: bool) -> Frame {
    let mut d = [0u8; 8];
    d[1] = counter & 0x0F; // modes 0: all displacement-driven
    d[2..4].copy_from_slice(&z_raw.to_le_bytes());
    d[0] = crc8(&DataId::of_frame(0x100, false), &d, 0) ^ corrupt as u8;
    Frame::new(0x100, false, &d).unwrap()
}

#[test]
fn bad_crc_and_stale_counter_change_no_signal() {
    let mut b = bench();
    for _ in 0..100 {
        b.rig.set("z.z_mm", 12.0);
        b.step();
    }
    let zi = b.hil.model().input_index("z.z_mm").unwrap();
    let mi = b.hil.model().input_index("brake.mode").unwrap();
    let before = b.hil.inputs().to_vec();
    assert_eq!(before[zi], 12.0);
    // A frame with a bad CRC that would set z = 99 mm and every mode to displacement.
    b.rig.send_raw(&cmd_a(3, 9900, true));
    b.hil.cycle();
    assert_eq!(b.hil.inputs(), &before[..], "no partial update");
    assert_eq!(b.hil.counters().bad_frames, 1);
    // The rig's own next frame is fine; then a repeat of its counter is stale.
    b.step();
    let good = b.hil.inputs().to_vec();
    let last_counter = ((b.rig.cycle() - 1) % 15) as u8;
    b.rig.send_raw(&cmd_a(last_counter, 9900, false));
    b.hil.cycle();
    assert_eq!(b.hil.inputs(), &good[..]);
    assert_eq!(b.hil.counters().bad_frames, 2);
    assert_eq!(b.hil.inputs()[mi], 1.0);
}

#[test]
fn out_of_range_input_is_clamped_and_flagged_unknown_ids_counted() {
    let mut b = bench();
    for _ in 0..50 {
        b.step();
    }
    // 320 mm is inside the raw range but outside the DBC's [-300, 300].
    let next = (b.rig.cycle() % 15) as u8;
    b.rig.send_raw(&cmd_a(next, 32000, false));
    b.rig
        .send_raw(&Frame::new(0x7AB, false, &[1, 2, 3]).unwrap());
    b.hil.cycle();
    let zi = b.hil.model().input_index("z.z_mm").unwrap();
    assert_eq!(b.hil.inputs()[zi], 300.0);
    assert_eq!(b.hil.counters().clamped_inputs, 1);
    assert_eq!(b.hil.counters().unknown_ids, 1);
}

/// A model that takes `cost_ns` of mock time per step when `slow` says so.
struct Slow {
    inner: Box<dyn Model>,
    clock: MockClock,
    cost: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl Model for Slow {
    fn inputs(&self) -> &[Port] {
        self.inner.inputs()
    }
    fn outputs(&self) -> &[Port] {
        self.inner.outputs()
    }
    fn step(&mut self, i: &[f64], o: &mut [f64]) -> StepStatus {
        self.clock
            .advance(self.cost.load(std::sync::atomic::Ordering::SeqCst));
        self.inner.step(i, o)
    }
    fn reset(&mut self) {
        self.inner.reset()
    }
    fn step_ns(&self) -> u64 {
        self.inner.step_ns()
    }
}

/// A bench whose model takes `cost` ns of mock time per step.
fn slow_bench(
    cost: u64,
    tweak: impl FnOnce(&mut leafhil::rt::hil::LoopSettings),
) -> (common::Bench, std::sync::Arc<std::sync::atomic::AtomicU64>) {
    let cost = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(cost));
    let c2 = cost.clone();
    let b = common::bench_clocked(
        |clock| {
            Box::new(Slow {
                inner: model(),
                clock: clock.clone(),
                cost: c2,
            })
        },
        tweak,
    );
    (b, cost)
}

#[test]
fn overruns_skip_deadlines_fault_after_grace_and_recover() {
    let (mut b, cost) = slow_bench(0, |s| {
        s.grace_ns = 50_000_000;
        s.overrun_fault_after = 5;
        s.recover_ns = 20_000_000;
    });
    // Inside the grace period overruns are counted but do not fault.
    cost.store(2_500_000, std::sync::atomic::Ordering::SeqCst);
    let mut deadlines = Vec::new();
    for _ in 0..10 {
        let r = b.step();
        deadlines.push(r.deadline_ns);
        assert!(r.overrun);
    }
    // 2.5 ms of work on a 1 ms cycle: each next deadline is the first one still ahead.
    for w in deadlines.windows(2) {
        assert_eq!(
            w[1] - w[0],
            3_000_000,
            "no burst to catch up: {deadlines:?}"
        );
    }
    assert_ne!(b.hil.state(), State::Fault);
    cost.store(0, std::sync::atomic::Ordering::SeqCst);
    // RUN once E2E has seen two frames in sequence of each message: RIG_CMD_B comes every
    // 100 rig cycles.
    for _ in 0..110 {
        b.step();
    }
    assert_eq!(b.hil.state(), State::Run);
    // Past the grace period, five in a row fault the loop.
    cost.store(1_500_000, std::sync::atomic::Ordering::SeqCst);
    for _ in 0..6 {
        b.step();
    }
    assert_eq!(b.hil.state(), State::Fault);
    assert_eq!(b.hil.fault_reason(), leafhil::rt::hil::FaultReason::Overrun);
    assert_eq!(b.hil.summary().fault_reason, "overruns");
    assert_eq!(b.hil.counters().max_consecutive_overruns, 10);
    cost.store(0, std::sync::atomic::Ordering::SeqCst);
    for _ in 0..25 {
        b.step();
    }
    assert_eq!(b.hil.state(), State::Run, "recovered after 20 ms on time");
    assert_eq!(b.hil.counters().overruns, 16);
}

#[test]
fn a_cycle_that_ends_on_the_next_deadline_is_an_overrun() {
    let (mut b, cost) = slow_bench(1_000_000, |_| {});
    // Exactly one period of work: the next deadline is already here, so it is missed.
    let r = b.step();
    assert!(r.overrun);
    let r2 = b.step();
    assert_eq!(
        r2.deadline_ns - r.deadline_ns,
        2_000_000,
        "skipped, not burst"
    );
    assert_eq!(b.hil.counters().overruns, 2);
    cost.store(999_999, std::sync::atomic::Ordering::SeqCst);
    assert!(!b.step().overrun, "a nanosecond early is on time");
}

/// The emulator's end of the in-process bus, failing on demand like an unplugged adapter.
struct Flaky {
    inner: Box<dyn leafhil::can::Bus>,
    fail: std::sync::Arc<std::sync::atomic::AtomicBool>,
    /// Only sends fail (reads keep working), as with a full or dead transmit path.
    send_only: bool,
    reopens: u64,
}

impl leafhil::can::Bus for Flaky {
    fn send(
        &mut self,
        f: &leafhil::can::Frame,
    ) -> Result<leafhil::can::Sent, leafhil::can::BusError> {
        if self.fail.load(std::sync::atomic::Ordering::SeqCst) {
            return Err(leafhil::can::BusError::Down {
                iface: "flaky".into(),
                cause: std::io::Error::from_raw_os_error(100),
            });
        }
        self.inner.send(f)
    }
    fn recv(&mut self) -> Result<Option<leafhil::can::Received>, leafhil::can::BusError> {
        if !self.send_only && self.fail.load(std::sync::atomic::Ordering::SeqCst) {
            return Err(leafhil::can::BusError::Down {
                iface: "flaky".into(),
                cause: std::io::Error::from_raw_os_error(100),
            });
        }
        self.inner.recv()
    }
    fn stats(&self) -> leafhil::can::BusStats {
        let mut s = self.inner.stats();
        s.reopens = self.reopens;
        s
    }
    fn reopen(&mut self) -> Result<bool, leafhil::can::BusError> {
        self.reopens += 1;
        Ok(!self.fail.load(std::sync::atomic::Ordering::SeqCst))
    }
    fn name(&self) -> &str {
        "flaky"
    }
}

fn flaky_bench(send_only: bool) -> (common::Bench, std::sync::Arc<std::sync::atomic::AtomicBool>) {
    let fail = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let mut nodes = leafhil::can::sim::bus(2, 4096);
    let rig = nodes.pop().unwrap();
    let emu = Flaky {
        inner: Box::new(nodes.pop().unwrap()),
        fail: fail.clone(),
        send_only,
        reopens: 0,
    };
    (common::bench_on(Box::new(emu), Box::new(rig)), fail)
}

#[test]
fn a_bus_that_only_fails_to_send_faults_too() {
    let (mut b, fail) = flaky_bench(true);
    for _ in 0..300 {
        b.step();
    }
    assert_eq!(b.hil.state(), State::Run);
    fail.store(true, std::sync::atomic::Ordering::SeqCst);
    for _ in 0..3 {
        b.step();
    }
    assert_eq!(
        b.hil.state(),
        State::Fault,
        "frames that cannot go out are a fault"
    );
    assert_eq!(b.hil.fault_reason(), leafhil::rt::hil::FaultReason::Bus);
}

#[test]
fn a_failed_bus_faults_with_its_reason_reopens_and_recovers() {
    let (mut b, fail) = flaky_bench(false);
    for _ in 0..300 {
        b.step();
    }
    assert_eq!(b.hil.state(), State::Run);
    fail.store(true, std::sync::atomic::Ordering::SeqCst);
    for _ in 0..250 {
        b.step();
    }
    assert_eq!(b.hil.state(), State::Fault);
    assert_eq!(b.hil.fault_reason(), leafhil::rt::hil::FaultReason::Bus);
    assert_eq!(b.hil.summary().fault_reason, "bus");
    let r = b.hil.bus_stats().reopens;
    assert!(
        (2..=4).contains(&r),
        "reopen tried every 100 ms, not every cycle: {r}"
    );
    fail.store(false, std::sync::atomic::Ordering::SeqCst);
    for _ in 0..300 {
        b.step();
    }
    assert_eq!(
        b.hil.state(),
        State::Run,
        "back by itself once the bus works"
    );
    assert_eq!(b.hil.summary().last_fault_reason, "bus");
}
