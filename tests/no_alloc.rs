//! No allocation in the hot path, proven: a counting global allocator (as copper-rs does)
//! asserts zero bytes allocated across many model steps. Counting is per thread, so tests
//! running beside this one do not disturb it.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;

mod common;

use leafhil::config;
use leafhil::model::Model;

struct Counting;

thread_local! {
    static BYTES: Cell<usize> = const { Cell::new(0) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: every call goes to the system allocator unchanged; it is only counted.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let _ = BYTES.try_with(|b| b.set(b.get() + l.size()));
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded as given: the caller keeps `GlobalAlloc`'s contract.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: forwarded as given: the caller keeps `GlobalAlloc`'s contract.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        let _ = BYTES.try_with(|b| b.set(b.get() + n));
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded as given: the caller keeps `GlobalAlloc`'s contract.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn allocated() -> (usize, usize) {
    (BYTES.with(|b| b.get()), COUNT.with(|c| c.get()))
}

/// Steps `model` `n` times over a rig-like stimulus on every port, with preallocated buffers.
fn steps(
    model: &mut dyn Model,
    n: usize,
    mut drive: impl FnMut(usize, &mut [f64]),
) -> (usize, usize, usize) {
    let mut input = model.default_inputs();
    let mut output = vec![0.0; model.outputs().len()];
    let mut ok = 0;
    let before = allocated();
    for k in 0..n {
        drive(k, &mut input);
        if model.step(&input, &mut output).ok() {
            ok += 1;
        }
    }
    let after = allocated();
    (after.0 - before.0, after.1 - before.1, ok)
}

#[test]
fn spring_steps_allocate_nothing() {
    let config::Built::Spring { model: mut m, .. } =
        config::load(Path::new("config/rig_spring.toml")).unwrap()
    else {
        panic!("a spring config")
    };
    let zi = m.input_index("z.z_mm").unwrap();
    let bi = m.input_index("brake.fx_n").unwrap();
    let yi = m.input_index("y.fy_n").unwrap();
    // Vertical sine with braking and lateral load: friction, contact and shackle all active,
    // a vertical jump at k = 5000 and a brake step at k = 6000.
    let (bytes, count, ok) = steps(m.as_mut(), 10_000, |k, inp| {
        let t = k as f64 * 1e-3;
        inp[zi] = 60.0 * (2.0 * std::f64::consts::PI * 1.5 * t).sin()
            + if k >= 5000 { -40.0 } else { 0.0 };
        // A brake step to 150 kN at k = 6000: Newton from the last state fails there, so
        // the continuation path runs (counted below).
        inp[bi] = if (6000..6010).contains(&k) {
            -150_000.0
        } else {
            20_000.0 * (2.0 * std::f64::consts::PI * 0.5 * t).sin()
        };
        inp[yi] = 5_000.0 * (2.0 * std::f64::consts::PI * 0.3 * t).cos();
    });
    assert_eq!(ok, 10_000, "every step converged");
    assert_eq!((bytes, count), (0, 0), "allocations in the step");
    assert!(
        m.continuations() >= 1,
        "the jump took the continuation path ({} times), allocation-free",
        m.continuations()
    );
}

#[test]
fn bogie_steps_with_friction_allocate_nothing() {
    let mut m = config::load(Path::new("config/bogie_multi_leaf_12.toml"))
        .unwrap()
        .into_model();
    let (bytes, count, ok) = steps(m.as_mut(), 10_000, |k, inp| {
        let t = k as f64 * 1e-3;
        for (i, v) in inp.iter_mut().enumerate() {
            *v = 30.0 * (2.0 * std::f64::consts::PI * (1.0 + i as f64) * t).sin();
        }
    });
    assert_eq!(ok, 10_000);
    assert_eq!((bytes, count), (0, 0), "allocations in the step");
}

#[test]
fn a_compensated_spring_steps_and_retunes_allocating_nothing() {
    use leafhil::model::compensate::{Compensated, CompensationDef};
    let spring = config::load(Path::new("config/rig_spring.toml"))
        .unwrap()
        .into_model();
    let def = CompensationDef {
        ports: vec!["z.z_mm".into()],
        order: 3,
        delay_s: 3e-3,
        max_lead: 5.0,
        adapt: None,
    };
    let mut m = Compensated::new(spring, &def).unwrap();
    let delay = m.tunables().len() - 1;
    let zi = m.input_index("z.z_mm").unwrap();
    let before = allocated();
    m.set_tunable(delay, 4.0).unwrap();
    let after = allocated();
    assert_eq!(after, before, "allocations in set_tunable");
    let (bytes, count, ok) = steps(&mut m, 5_000, |k, inp| {
        // A ripple with a jump: the prediction is limited at the jump.
        let t = k as f64 * 1e-3;
        inp[zi] = 20.0 * (2.0 * std::f64::consts::PI * 3.0 * t).sin()
            + if k >= 2500 { 30.0 } else { 0.0 };
    });
    assert_eq!(ok, 5_000);
    assert_eq!((bytes, count), (0, 0), "allocations in the step");
}

/// The adaptive compensator's estimate (a ring and an error per lag, allocated at
/// construction) costs the step no allocation either, trusted or not.
#[test]
fn an_adaptive_compensator_estimates_allocating_nothing() {
    use leafhil::model::compensate::{AdaptDef, Compensated, CompensationDef};
    let spring = config::load(Path::new("config/rig_spring.toml"))
        .unwrap()
        .into_model();
    let def = CompensationDef {
        ports: vec!["z.z_mm".into()],
        order: 2,
        delay_s: 1e-3,
        max_lead: 50.0,
        adapt: Some(AdaptDef {
            measured: "z.fz_n".into(),
            window_s: 0.1,
            cell_lag_s: 0.0,
            min_fit: 0.9,
            max_delay_s: 0.02,
            min_std: 100.0,
            hold_s: 1.0,
        }),
    };
    let mut m = Compensated::new(spring, &def).unwrap();
    let (zi, mi) = (
        m.input_index("z.z_mm").unwrap(),
        m.input_index("measured.z.fz_n").unwrap(),
    );
    // The load cell reads 50 kN and a sine: something the model's force explains or not.
    let (bytes, count, ok) = steps(&mut m, 5_000, |k, inp| {
        let t = k as f64 * 1e-3;
        inp[zi] = 20.0 * (2.0 * std::f64::consts::PI * 3.0 * t).sin();
        inp[mi] = 50_000.0 + 20_000.0 * (2.0 * std::f64::consts::PI * 3.0 * (t - 4e-3)).sin();
    });
    assert_eq!(ok, 5_000);
    assert_eq!((bytes, count), (0, 0), "allocations in the step");
}

#[test]
fn the_counter_counts() {
    let before = allocated();
    let v = std::hint::black_box(vec![1u8; 100]);
    assert!(allocated().0 - before.0 >= 100);
    drop(v);
}

#[test]
fn hil_loop_cycles_allocate_nothing() {
    let mut b = common::bench();
    // Warm up: the first frames of each message, the state machine into RUN.
    for _ in 0..300 {
        b.step();
    }
    let before = allocated();
    for k in 0..5000 {
        b.rig.set("z.z_mm", 50.0 * (k as f64 * 3e-3).sin());
        b.rig.set("brake.fx_n", 10_000.0 * (k as f64 * 1e-3).cos());
        b.step();
    }
    let after = allocated();
    assert_eq!(b.hil.state(), leafhil::rt::hil::State::Run);
    assert!(b.rig.frames_seen() > 5000);
    assert_eq!(
        (after.0 - before.0, after.1 - before.1),
        (0, 0),
        "allocations in the loop"
    );
}

/// The operator console's tap publishes from the loop without allocating: 5000 cycles with a
/// snapshot every 20th, the reader taking the newest between cycles, and live-tuning changes
/// applied at cycle boundaries, and every kind of injected fault.
#[test]
fn a_tapped_tuned_and_faulted_loop_allocates_nothing() {
    let mut b = common::bench();
    let (tune_tx, tune_rx) = leafhil::rt::requests::tune_channel();
    b.hil.set_tunes(tune_rx);
    let (fault_tx, fault_rx) = leafhil::rt::fault::fault_channel();
    b.hil.set_faults(fault_rx);
    use leafhil::rt::fault::{FaultCommand, FaultKind, FaultRequest};
    // Every kind once, on EMU_AUX (send order 1) where it acts on one message.
    let kinds = [
        FaultKind::Delay(5),
        FaultKind::FreezeAlive,
        FaultKind::Stick {
            signal: 1,
            value: 3.0,
        },
        FaultKind::Drop,
        FaultKind::AddExecUs(10),
        FaultKind::ForceFault,
        FaultKind::StopTx,
    ];
    let m = b.hil.model();
    let (w, mut r) = leafhil::rt::tap::tap(
        m.inputs().len(),
        m.outputs().len(),
        leafhil::rt::hil::RUNTIME.len() + b.hil.map().rx_count(),
        20,
    );
    b.hil.set_tap(w);
    for _ in 0..300 {
        b.step();
    }
    let before = allocated();
    let mut seen = 0;
    for k in 0..5000 {
        b.rig.set("z.z_mm", 50.0 * (k as f64 * 3e-3).sin());
        b.step();
        if k % 7 == 0 {
            seen = r.latest().seq;
        }
        if k % 600 == 100 {
            let kind = kinds[usize::try_from(k / 600).unwrap() % kinds.len()];
            let _ = fault_tx.try_send(FaultCommand::Inject(FaultRequest {
                kind,
                tx: 1,
                cycles: Some(50),
                who: 0,
            }));
        }
        if k % 1000 == 500 {
            // Sent from this thread between cycles (the console's side, not the loop's).
            let value = 40_000.0 + k as f64;
            let _ = tune_tx.try_send(leafhil::rt::requests::TuneRequest {
                index: 0,
                value,
                who: 0,
            });
        }
    }
    let after = allocated();
    assert_eq!(
        (after.0 - before.0, after.1 - before.1),
        (0, 0),
        "allocations in the tapped loop"
    );
    assert_eq!(b.hil.counters().tunes_applied, 5);
    assert_eq!(b.hil.counters().faults_refused, 0);
    let s = r.latest();
    assert_eq!(s.seq, 5300 / 20, "one snapshot every 20 cycles");
    assert!(
        seen > 0 && s.cycle >= 5280 && s.state == leafhil::rt::status::State::Run,
        "{} {}",
        s.cycle,
        s.state
    );
    let fz = b.hil.model().output_index("z.fz_n").unwrap();
    assert!(s.outputs[fz] > 1000.0, "{}", s.outputs[fz]);
}

/// A bus whose every call fails, as an unplugged adapter does.
struct DeadBus {
    name: std::sync::Arc<str>,
    stats: leafhil::can::BusStats,
}

impl leafhil::can::Bus for DeadBus {
    fn send(
        &mut self,
        _: &leafhil::can::Frame,
    ) -> Result<leafhil::can::Sent, leafhil::can::BusError> {
        Err(leafhil::can::BusError::Down {
            iface: self.name.clone(),
            cause: std::io::Error::from_raw_os_error(100),
        })
    }
    fn recv(&mut self) -> Result<Option<leafhil::can::Received>, leafhil::can::BusError> {
        Err(leafhil::can::BusError::Io {
            iface: self.name.clone(),
            cause: std::io::Error::from_raw_os_error(100),
        })
    }
    fn stats(&self) -> leafhil::can::BusStats {
        self.stats
    }
    fn reopen(&mut self) -> Result<bool, leafhil::can::BusError> {
        self.stats.reopens += 1;
        Ok(false)
    }
    fn name(&self) -> &str {
        &self.name
    }
}

/// A bus that reads nothing but remote and error frames (an RTR flood) and whose transmit
/// queue is always full.
struct FloodBus(leafhil::can::BusStats);

impl leafhil::can::Bus for FloodBus {
    fn send(
        &mut self,
        _: &leafhil::can::Frame,
    ) -> Result<leafhil::can::Sent, leafhil::can::BusError> {
        // A full transmit queue as well: every frame is refused without an error.
        self.0.tx_dropped += 1;
        Ok(leafhil::can::Sent::Dropped)
    }
    fn recv(&mut self) -> Result<Option<leafhil::can::Received>, leafhil::can::BusError> {
        self.0.rx_remote += 1;
        Ok(Some(leafhil::can::Received::Other))
    }
    fn stats(&self) -> leafhil::can::BusStats {
        self.0
    }
    fn reopen(&mut self) -> Result<bool, leafhil::can::BusError> {
        Ok(true)
    }
    fn name(&self) -> &str {
        "flood"
    }
}

fn hil_on(bus: Box<dyn leafhil::can::Bus>) -> (leafhil::rt::hil::Hil, leafhil::rt::MockClock) {
    let h = config::hil::load(Path::new("config/hil.toml")).unwrap();
    let model = common::model();
    let map = h.emulator_map(model.as_ref(), model.step_ns()).unwrap();
    let clock = leafhil::rt::MockClock::new(1_000_000_000);
    let mut set = h.loop_settings(model.step_ns());
    set.policy = leafhil::rt::hil::OutputPolicy::Ramp;
    let hil = leafhil::rt::hil::Hil::new(model, map, bus, Box::new(clock.clone()), set);
    (hil, clock)
}

#[test]
fn a_failing_bus_and_a_flood_allocate_nothing() {
    let (mut hil, _) = hil_on(Box::new(DeadBus {
        name: "can9".into(),
        stats: Default::default(),
    }));
    for _ in 0..10 {
        hil.cycle();
    }
    let before = allocated();
    for _ in 0..3000 {
        hil.cycle();
    }
    let after = allocated();
    assert!(
        hil.counters().bus_errors > 3000,
        "every send and read failed"
    );
    assert!(hil.bus_stats().reopens >= 29, "reopened every 100 ms");
    assert_eq!(
        (after.0 - before.0, after.1 - before.1),
        (0, 0),
        "allocations on bus errors"
    );
    let (mut hil, _) = hil_on(Box::new(FloodBus(Default::default())));
    hil.cycle();
    let before = allocated();
    for _ in 0..1000 {
        hil.cycle();
    }
    let after = allocated();
    // The budget bounds each cycle's reads: 256 a cycle, then the step runs.
    assert_eq!(hil.bus_stats().rx_remote, 1001 * 256);
    // The full queue took the first frame of each cycle, and the rest were not tried.
    let drops: u64 = hil.map().tx_drops().iter().map(|d| d.1).sum();
    assert_eq!(hil.bus_stats().tx_dropped, 1001, "one refused send a cycle");
    assert!(drops > 1001, "every due message counted: {drops}");
    assert_eq!(
        (after.0 - before.0, after.1 - before.1),
        (0, 0),
        "allocations in a flood"
    );
}

#[test]
fn fault_with_ramp_overruns_recorder_and_jitter_allocate_nothing() {
    use leafhil::rt::hil::State;
    let mut b = common::bench_with(common::model(), |s| {
        s.policy = leafhil::rt::hil::OutputPolicy::Ramp;
        s.grace_ns = 0;
        s.overrun_fault_after = 3;
    });
    let dir = std::env::temp_dir().join(format!("leafhil-noalloc-{}", std::process::id()));
    let (rec, writer) = leafhil::replay::record::start_loop(
        &dir,
        "x",
        b.hil.model(),
        leafhil::replay::record::Delivery::DropCounted,
    )
    .unwrap();
    let (jtx, jrx) = crossbeam_channel::bounded(4096);
    let mut hil = std::mem::replace(&mut b.hil, hil_on(Box::new(FloodBus(Default::default()))).0)
        .with_observer(Box::new(rec))
        .with_jitter(jtx);
    for _ in 0..300 {
        b.rig.send();
        hil.cycle();
        b.rig.recv();
    }
    assert_eq!(hil.state(), State::Run);
    let before = allocated();
    // The rig goes silent: receive timeouts, FAULT, outputs ramping to zero.
    for _ in 0..400 {
        hil.cycle();
        let _ = jrx.try_recv();
    }
    assert_eq!(hil.state(), State::Fault);
    // Overruns: the mock clock jumps past the deadline inside every cycle.
    for _ in 0..50 {
        b.clock.advance(2_500_000);
        hil.cycle();
        let _ = jrx.try_recv();
    }
    let after = allocated();
    assert!(hil.counters().overruns >= 40, "{}", hil.counters().overruns);
    assert!(hil.counters().fault_entries >= 1);
    assert_eq!(
        (after.0 - before.0, after.1 - before.1),
        (0, 0),
        "allocations in FAULT/overruns"
    );
    drop(hil.take_observer());
    let o = writer.finish().unwrap();
    assert!(o.rows + o.dropped >= 750);
}

#[test]
fn an_assembly_and_its_wide_record_allocate_nothing() {
    // Four rig springs and a bogie: 76 inputs and 157 outputs, two record pieces a cycle.
    let dir = std::env::temp_dir().join(format!("leafhil-noalloc-asm-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let here = std::env::current_dir().unwrap();
    let spring = here.join("config/rig_spring.toml").display().to_string();
    let bogie = here
        .join("config/bogie_multi_leaf_12.toml")
        .display()
        .to_string();
    let mut text = String::from("kind = \"assembly\"\n");
    for (name, file) in [
        ("a", &spring),
        ("b", &spring),
        ("c", &spring),
        ("d", &spring),
        ("rear", &bogie),
    ] {
        text += &format!("[[part]]\nname = \"{name}\"\nconfig = {file:?}\n");
    }
    let path = dir.join("asm.toml");
    std::fs::write(&path, &text).unwrap();
    let mut m = config::load(&path).unwrap().into_model();
    assert!(
        m.inputs().len() + m.outputs().len() > 128,
        "more than one record piece"
    );
    let (mut rec, writer) = leafhil::replay::record::start_loop(
        &dir.join("rec"),
        &config::record_text(&path).unwrap(),
        m.as_ref(),
        leafhil::replay::record::Delivery::DropCounted,
    )
    .unwrap();
    let zs: Vec<usize> = (0..m.inputs().len())
        .filter(|&i| m.inputs()[i].name.ends_with("z_mm"))
        .collect();
    let mut input = m.default_inputs();
    let mut out = vec![0.0; m.outputs().len()];
    use leafhil::rt::hil::CycleObserver;
    for k in 0..50 {
        m.step(&input, &mut out);
        rec.on_cycle(k, k, &input, &out);
    }
    let before = allocated();
    for k in 50..2050u64 {
        for &i in &zs {
            input[i] = 20.0 * ((k as f64) * 0.01).sin();
        }
        assert!(m.step(&input, &mut out).ok());
        rec.on_cycle(k, k, &input, &out);
    }
    let after = allocated();
    assert_eq!(
        (after.0 - before.0, after.1 - before.1),
        (0, 0),
        "allocations in assembly steps and record pieces"
    );
    drop(rec);
    let o = writer.finish().unwrap();
    assert_eq!(o.rows + o.dropped, 2050, "every cycle written or counted");
    let _ = std::fs::remove_dir_all(&dir);
}

/// XCP DAQ with a list of every output running on the cycle event: the loop writes each
/// cycle into the feed, and the XCP side — counted on this same thread — takes each sample
/// and builds its DTOs into a preallocated buffer; then the feed runs full and drops.
#[test]
fn a_running_daq_list_allocates_nothing_in_the_loop_or_per_sample() {
    use leafhil::xcp::daq::{cmd, loop_events};
    use leafhil::xcp::memory::{LoopMemory, Region};
    use leafhil::xcp::protocol::{Slave, SlaveInfo};
    let mut b = common::bench();
    let m = b.hil.model();
    let layout = leafhil::rt::feed::Layout {
        inputs: m.inputs().len(),
        outputs: m.outputs().len(),
        runtime: leafhil::rt::hil::RUNTIME.len() + b.hil.map().rx_count(),
    };
    let n_out = layout.outputs;
    let (_tw, tr) = leafhil::rt::tap::tap(layout.inputs, n_out, layout.runtime, 20);
    let (tx, _rx) = leafhil::rt::requests::tune_channel();
    let tuner = leafhil::rt::requests::Tuner::new(tx, m.tunables());
    let (fw, mut fr) = leafhil::rt::feed::feed(layout, 64);
    b.hil.set_feed(fw);
    let reader = std::sync::Arc::new(std::sync::Mutex::new(tr));
    let mut mem = LoopMemory::new(reader, tuner, Vec::new(), true).with_daq(layout, fr.clock());
    let mut slave = Slave::new(
        SlaveInfo::plain(255, 1400, loop_events(1_000_000)),
        Box::new(|_: &mut [u8]| true),
    );
    let mut res = Vec::new();
    let mut ask = |p: &[u8]| {
        assert!(
            slave.handle(p, &mut mem, &mut res) && res[0] == 0xFF,
            "{p:02X?} {res:02X?}"
        );
    };
    let out = Region::Outputs.address(0).unwrap().to_le_bytes();
    let entries = u8::try_from(n_out).unwrap();
    ask(&[0xFF, 0]);
    ask(&[cmd::ALLOC_DAQ, 0, 1, 0]);
    ask(&[cmd::ALLOC_ODT, 0, 0, 0, 1]);
    ask(&[cmd::ALLOC_ODT_ENTRY, 0, 0, 0, 0, entries]);
    ask(&[cmd::SET_DAQ_PTR, 0, 0, 0, 0, 0]);
    for i in 0..u32::from(entries) {
        let a = (u32::from_le_bytes(out) + 8 * i).to_le_bytes();
        ask(&[cmd::WRITE_DAQ, 0xFF, 8, 0, a[0], a[1], a[2], a[3]]);
    }
    ask(&[cmd::SET_DAQ_LIST_MODE, 0x10, 0, 0, 0, 0, 1, 0]);
    ask(&[cmd::START_STOP_DAQ_LIST, 1, 0, 0]);
    assert!(slave.daq_running());
    fr.arm(true);
    let mut wire = Vec::with_capacity(1 << 16);
    let mut take = |slave: &mut Slave, fr: &mut leafhil::rt::feed::FeedReader| {
        wire.clear();
        while let Some(s) = fr.pop() {
            slave.daq_sample(&s, &mut |d| wire.extend_from_slice(d));
        }
        wire.len()
    };
    for _ in 0..300 {
        b.step();
        take(&mut slave, &mut fr);
    }
    let before = allocated();
    let mut bytes = 0;
    for k in 0..3000 {
        b.rig.set("z.z_mm", 50.0 * (k as f64 * 3e-3).sin());
        b.step();
        bytes += take(&mut slave, &mut fr);
    }
    // Nobody reads for 100 cycles: the feed runs full and drops, still allocating nothing.
    for _ in 0..100 {
        b.step();
    }
    let after = allocated();
    assert_eq!(
        (after.0 - before.0, after.1 - before.1),
        (0, 0),
        "allocations with a DAQ list running"
    );
    assert_eq!(
        bytes,
        3000 * (1 + 4 + 8 * n_out),
        "one DTO a cycle, every output"
    );
    assert_eq!(slave.daq().dtos, 3300);
    assert_eq!(b.hil.counters().feed_drops, 100 - 64);
}
