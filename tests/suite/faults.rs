//! Fault injection (issue 11): every kind injected into the truck's emulator on the in-process
//! bus, and the rig player's watch detecting each within its expected number of cycles; the
//! faulted run's record still verifies (the model never sees a fault), the faults are events
//! in it.

use crate::common;

use std::path::Path;

use leafhil::replay::record;
use leafhil::replay::rig::{MISSING_PERIODS, RigPlayer, Sine, Watch};
use leafhil::rt::fault::{FaultCommand, FaultKind, FaultRequest, fault_channel};
use leafhil::rt::hil::Hil;

struct Bench {
    emu: Hil,
    rig: RigPlayer,
    stim: Sine,
    faults: crossbeam_channel::Sender<FaultCommand>,
    tx_names: Vec<String>,
    sent_log: Vec<Vec<f64>>,
}

fn bench(record_to: Option<&Path>) -> (Bench, Option<record::LoopRecordWriter>) {
    let hil = leafhil::config::hil::load(Path::new("config/hil_truck.toml")).unwrap();
    let text = leafhil::config::record_text(&hil.model_path).unwrap();
    let model = leafhil::config::parse(&hil.model_path, &text)
        .unwrap()
        .into_model();
    let period = model.step_ns();
    let mut nodes = leafhil::can::sim::bus(2, 4096);
    let rig_node = nodes.pop().unwrap();
    let emu_node = nodes.pop().unwrap();
    let rig_map = hil.rig_map(model.as_ref(), period).unwrap();
    let watch = Watch::new(&rig_map, 1e-3, hil.state_signals());
    let mut rig = RigPlayer::new(
        rig_map,
        Box::new(rig_node),
        model.default_inputs(),
        model.outputs().len(),
    );
    rig.watch = watch;
    let stim = Sine {
        ports: Sine::vertical_ports(model.inputs()),
        amplitude: 10.0,
        frequency_hz: 1.5,
        dt: 1e-3,
    };
    let map = hil.emulator_map(model.as_ref(), period).unwrap();
    let tx_names = map.tx_names();
    let (tx, rx) = fault_channel();
    let mut writer = None;
    let rec = record_to.map(|d| {
        let (r, w) = record::start_loop(d, &text, model.as_ref(), record::Delivery::Block).unwrap();
        writer = Some(w);
        r
    });
    let mut emu = Hil::new(
        model,
        map,
        Box::new(emu_node),
        Box::new(leafhil::rt::MockClock::new(1_000_000_000)),
        hil.loop_settings(period),
    )
    .with_faults(rx);
    if let Some(r) = rec {
        emu = emu.with_observer(Box::new(r));
    }
    (
        Bench {
            emu,
            rig,
            stim,
            faults: tx,
            tx_names,
            sent_log: Vec::new(),
        },
        writer,
    )
}

impl Bench {
    fn cycles(&mut self, n: u64) {
        for _ in 0..n {
            self.rig.tick(&mut self.stim, 0);
            self.emu.cycle();
            self.sent_log.push(self.emu.sent().to_vec());
        }
    }
    fn tx(&self, name: &str) -> usize {
        self.tx_names.iter().position(|n| n == name).unwrap()
    }
    fn inject(&self, kind: FaultKind, msg: &str, cycles: u64) {
        let tx = if kind.per_message() { self.tx(msg) } else { 0 };
        self.faults
            .send(FaultCommand::Inject(FaultRequest {
                kind,
                tx,
                cycles: Some(cycles),
                who: 0,
            }))
            .unwrap();
    }
    fn watch(&self, msg: &str) -> &leafhil::replay::rig::MessageWatch {
        self.rig
            .watch
            .messages
            .iter()
            .find(|w| w.name == msg)
            .unwrap()
    }
    /// Lets the last fault's after-effects pass (a counter jump when a frozen or delayed
    /// sequence resumes, the loop leaving FAULT), then starts a new episode of findings;
    /// returns the tick the next fault is injected at.
    fn settle(&mut self) -> u64 {
        self.cycles(200);
        self.rig.watch.clear_findings();
        self.rig.tick
    }
}

/// Within `limit` ticks after `from`.
fn within(at: Option<u64>, from: u64, limit: u64, what: &str) {
    let at = at.unwrap_or_else(|| panic!("{what}: not detected"));
    assert!(
        at >= from && at <= from + limit,
        "{what}: at {at}, injected at {from}, limit {limit}"
    );
}

#[test]
fn the_rig_detects_every_injected_fault_in_time() {
    let (mut b, _) = bench(None);
    b.cycles(500);
    assert_eq!(b.emu.state(), leafhil::rt::hil::State::Run);
    assert!(
        b.rig.watch.findings().is_empty(),
        "{:?}",
        b.rig.watch.findings()
    );

    // A corrupted CRC: the very next TRUCK_FORCE frame is rejected.
    let t = b.settle();
    b.inject(FaultKind::CorruptCrc, "TRUCK_FORCE", 20);
    b.cycles(60);
    within(b.watch("TRUCK_FORCE").bad_crc_at, t, 2, "bad CRC");
    assert_eq!(
        b.watch("TRUCK_FORCE").bad_crc,
        20,
        "one rejected frame per faulted cycle"
    );

    // A frozen alive counter: the repeated counter is rejected at once.
    let t = b.settle();
    b.inject(FaultKind::FreezeAlive, "TRUCK_FORCE", 20);
    b.cycles(60);
    within(
        b.watch("TRUCK_FORCE").bad_counter_at,
        t,
        2,
        "frozen counter",
    );

    // A dropped message: missing after MISSING_PERIODS of its 1 ms period.
    let t = b.settle();
    b.inject(FaultKind::Drop, "TRUCK_FORCE", 30);
    b.cycles(60);
    within(
        b.watch("TRUCK_FORCE").missing_at,
        t,
        MISSING_PERIODS + 2,
        "dropped message",
    );

    // A stuck signal: the rig reads the stuck value at the next frame and calls it flat after
    // FLAT_FRAMES frames.
    let t = b.settle();
    let si = b
        .emu
        .map()
        .tx_signal(b.tx("TRUCK_FORCE"), "FL_FZ_N")
        .unwrap();
    b.inject(
        FaultKind::Stick {
            signal: si,
            value: 12_345.0,
        },
        "TRUCK_FORCE",
        200,
    );
    b.cycles(3);
    let fb = b.rig.fb[b.emu.model().output_index("front.left.z.fz_n").unwrap()];
    assert!((fb - 12_345.0).abs() <= 2.5, "the rig reads {fb}");
    b.cycles(100);
    let (flat, sig) = b.watch("TRUCK_FORCE").flat().expect("flat signal");
    assert_eq!(sig, "FL_FZ_N");
    within(
        Some(flat),
        t,
        u64::from(leafhil::replay::rig::FLAT_FRAMES) + 2,
        "stuck signal",
    );
    b.cycles(150);

    // A delay: the sequence stays intact; the content is that many cycles old — the rig's
    // feedback is the emulator's output from 7 cycles before.
    b.inject(FaultKind::Delay(7), "TRUCK_FORCE", 100);
    b.cycles(50);
    let port = b.emu.model().output_index("rear.axle2.left.fz_n").unwrap();
    let n = b.sent_log.len();
    let fb = b.rig.fb[port];
    // The rig's last read came from the frame sent at cycle n − 2 (read one tick later),
    // encoded at n − 2 − 7.
    let then = b.sent_log[n - 2 - 7][port];
    assert!(
        (fb - then).abs() <= 2.5,
        "rig {fb}, emulator 7 cycles earlier {then}"
    );
    let now = b.sent_log[n - 2][port];
    assert!(
        (now - then).abs() > 2.5,
        "the delay is visible: {now} vs {then}"
    );
    b.cycles(100);

    // Added execution time: overruns, which the emulator's state message reports.
    let t = b.settle();
    b.inject(FaultKind::AddExecUs(1_500), "", 30);
    b.cycles(100);
    within(b.rig.watch.overruns_grew_at, t, 45, "overruns");

    // Forced FAULT: STATE = 3 with reason 4 within one state period (20 ms).
    b.cycles(1_500); // the loop recovers from the overruns first
    let t = b.settle();
    b.inject(FaultKind::ForceFault, "", 100);
    b.cycles(60);
    within(b.rig.watch.fault_at, t, 22, "forced FAULT");
    assert_eq!(b.rig.watch.fault_reason, Some(4));

    // Stop transmitting: every message missing.
    let t = b.settle();
    b.inject(FaultKind::StopTx, "", 400);
    b.cycles(400);
    for w in &b.rig.watch.messages {
        within(w.missing_at, t, MISSING_PERIODS * w.period + 2, &w.name);
    }
    eprintln!("{}", b.rig.watch.findings().join("\n"));
}

#[test]
fn a_faulted_run_still_verifies_and_records_its_faults() {
    let dir = std::env::temp_dir().join(format!("leafhil-faults-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (mut b, writer) = bench(Some(&dir));
    b.cycles(300);
    b.inject(FaultKind::CorruptCrc, "TRUCK_FORCE", 50);
    b.inject(FaultKind::ForceFault, "", 50);
    b.cycles(300);
    b.faults.send(FaultCommand::ClearAll).unwrap();
    b.cycles(10);
    drop(b.emu.take_observer());
    writer.unwrap().finish().unwrap();
    let ev = std::fs::read_to_string(dir.join("events.csv")).unwrap();
    assert!(ev.contains(",fault.corrupt_crc.tx"), "{ev}");
    assert!(ev.contains(",fault.force_fault.tx0,50.0,0.0,api"), "{ev}");
    assert!(ev.contains(",fault.clear_all."), "{ev}");
    let v = record::verify(&dir).unwrap();
    assert_eq!((v.cycles, v.first_mismatch), (610, None));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A scenario file plays its faults by the loop's own cycle count, each an event in the
/// record; a bad one is refused by file, line and key before the loop starts.
#[test]
fn a_scenario_file_injects_on_time_and_bad_ones_are_refused() {
    let dir = std::env::temp_dir().join(format!("leafhil-scenario-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scen = dir.join("faults.toml");
    std::fs::write(
        &scen,
        "[[fault]]\nkind = \"force_fault\"\nat_s = 0.8\nfor_s = 0.2\n\n[[fault]]\nkind = \
         \"drop\"\nmessage = \"EMU_AUX\"\nat_s = 1.0\nfor_s = 0.1\n",
    )
    .unwrap();
    let rec = dir.join("rec");
    let (scen_s, rec_s) = (scen.to_str().unwrap(), rec.to_str().unwrap());
    let run = |extra: &[&str]| {
        let mut args = vec!["run", "--no-rt", "--quiet", "--faults", scen_s];
        args.extend_from_slice(extra);
        common::leafhil(&args)
    };
    let (ok, _, err) = run(&["--rig", "sine", "--duration", "1.5", "--record", rec_s]);
    assert!(ok, "{err}");
    let ev = std::fs::read_to_string(rec.join("events.csv")).unwrap();
    let lines: Vec<&str> = ev.lines().collect();
    assert!(
        lines[1].starts_with("800,fault.force_fault.tx0,200.0,0.0,scenario"),
        "{ev}"
    );
    assert!(lines[2].starts_with("1000,fault.drop.tx"), "{ev}");
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rec.join("timing.json")).unwrap()).unwrap();
    assert!(
        timing["summary"]["counters"]["fault_entries"]
            .as_u64()
            .unwrap()
            >= 1
    );
    std::fs::write(&scen, "[[fault]]\nkind = \"drop\"\nmessage = \"NOPE\"\n").unwrap();
    let (ok, _, err) = run(&["--duration", "0.1"]);
    assert!(!ok);
    assert!(
        err.contains("faults.toml:3")
            && err.contains("fault[0].message")
            && err.contains("EMU_FORCE"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
