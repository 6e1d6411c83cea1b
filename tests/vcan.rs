//! The SocketCAN suite on a real `vcan0` (`--features vcan`; `tools/vcan-vm` provides one
//! where the kernel has no CAN). can-utils is the outside peer. Without vcan0 these fail:
//! they never pass silently.
#![cfg(feature = "vcan")]

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use leafhil::can::socket::SocketCanBus;
use leafhil::can::{Bus, Frame};
use leafhil::rt::hil::State;

/// The suite's one vcan0, held by one test at a time whatever the test runner's thread count
/// (a script flag is not enough to rely on). It is handed over quiet — a frame from a process
/// an earlier test left behind would be read as this test's — and put back in the suite's
/// state when the test ends, however it ends: link up, MTU 72 (CAN FD), no queueing
/// discipline, the transmit queue length it had.
struct Vcan0 {
    _lock: std::sync::MutexGuard<'static, ()>,
    txqueuelen: Option<u32>,
}

/// How long the bus must stay silent before a test may start on it.
const QUIET_MS: u64 = 50;

fn vcan0() -> Vcan0 {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let lock = LOCK.lock().unwrap_or_else(|p| p.into_inner());
    let info = leafhil::can::link::query("vcan0").expect("vcan0 must exist for the vcan suite");
    let guard = Vcan0 {
        _lock: lock,
        txqueuelen: info.txqueuelen,
    };
    let mut listen = open();
    if let Some(f) = recv_within(&mut listen, QUIET_MS) {
        let hex: String = f.data().iter().map(|b| format!("{b:02X}")).collect();
        panic!(
            "vcan0 is not quiet before the test: a frame {:X}#{hex} arrived within {QUIET_MS} ms \
             (a process of an earlier test, or another sender, is still on the bus)",
            f.raw_id()
        );
    }
    guard
}

impl Drop for Vcan0 {
    fn drop(&mut self) {
        let quiet = |args: &[&str], tool: &str| {
            let _ = Command::new(tool)
                .args(args)
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status();
        };
        quiet(&["qdisc", "del", "dev", "vcan0", "root"], "tc");
        if let Ok(i) = leafhil::can::link::query("vcan0") {
            if i.mtu != Some(72) {
                quiet(&["link", "set", "vcan0", "down"], "ip");
                quiet(&["link", "set", "vcan0", "mtu", "72"], "ip");
            }
            if let Some(q) = self.txqueuelen.filter(|q| i.txqueuelen != Some(*q)) {
                quiet(
                    &["link", "set", "vcan0", "txqueuelen", &q.to_string()],
                    "ip",
                );
            }
        }
        quiet(&["link", "set", "vcan0", "up"], "ip");
    }
}

fn open() -> SocketCanBus {
    SocketCanBus::open("vcan0").expect("vcan0 must exist for the vcan suite")
}

/// Polls for a frame, giving up after about `ms` of 200 µs naps — a bound on waiting (no
/// clock is read, nothing is timed), generous so a loaded VM does not fail it.
fn recv_within(bus: &mut SocketCanBus, ms: u64) -> Option<Frame> {
    for _ in 0..ms * 5 {
        if let Some(f) = bus.try_recv().unwrap() {
            return Some(f);
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    None
}

#[test]
fn two_sockets_see_each_other_with_kernel_timestamps() {
    let _vcan = vcan0();
    let mut a = open();
    let mut b = open();
    let f = Frame::new(0x123, false, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
    a.send(&f).unwrap();
    let got = recv_within(&mut b, 5000).expect("frame on vcan0");
    assert_eq!(got.data(), f.data());
    assert_eq!(got.raw_id(), 0x123);
    assert!(
        got.timestamp_ns > 1_600_000_000_000_000_000,
        "kernel receive timestamp {}",
        got.timestamp_ns
    );
    assert_eq!(recv_within(&mut a, 50), None, "no echo of our own frame");
}

#[test]
fn cansend_reaches_the_emulator() {
    let _vcan = vcan0();
    let mut b = common::bench_on(Box::new(open()), Box::new(open()));
    // Two RIG_CMD_As with good CRCs, alive 0 then 1 (E2E accepts the second of two in
    // sequence), all displacement-driven, z = 25.00 mm (raw 2500).
    for alive in 0u8..2 {
        let mut d = [0u8; 8];
        d[1] = alive;
        d[2..4].copy_from_slice(&2500i16.to_le_bytes());
        d[0] = leafhil::can::e2e::crc8(&leafhil::can::e2e::DataId::of_frame(0x100, false), &d, 0);
        let hex: String = d.iter().map(|x| format!("{x:02X}")).collect();
        let st = Command::new("cansend")
            .args(["vcan0", &format!("100#{hex}")])
            .status()
            .expect("cansend (can-utils)");
        assert!(st.success());
    }
    let zi = b.hil.model().input_index("z.z_mm").unwrap();
    for _ in 0..20_000 {
        if b.hil.inputs()[zi] == 25.0 {
            break;
        }
        b.hil.cycle();
        std::thread::sleep(Duration::from_micros(500));
    }
    assert_eq!(b.hil.inputs()[zi], 25.0);
    assert_eq!(b.hil.counters().bad_frames, 0);
}

#[test]
fn candump_sees_what_the_emulator_publishes() {
    let _vcan = vcan0();
    // candump prints no "ready": it is ready once it shows a probe frame (ID 7F0) sent
    // after it started, however slowly a loaded machine started it (no sleep-and-hope).
    let mut dump = common::ChildGuard::spawn(
        Command::new("candump")
            .args(["-L", "vcan0,200:7FF,7F0:7FF"])
            .stdout(Stdio::piped()),
    );
    let (tx, rx) = crossbeam_channel::unbounded::<String>();
    let stdout = dump.child().stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufRead::lines(std::io::BufReader::new(stdout)).map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let mut probe = open();
    let ping = Frame::new(0x7F0, false, &[0x55]).unwrap();
    let ready = (0..600).any(|_| {
        probe.send(&ping).unwrap();
        rx.recv_timeout(Duration::from_millis(100))
            .is_ok_and(|l| l.contains(" vcan0 7F0#"))
    });
    assert!(ready, "candump showed no probe frame within a minute");
    let mut b = common::bench_on(Box::new(open()), Box::new(open()));
    for _ in 0..40 {
        b.hil.cycle();
    }
    let mut lines = Vec::new();
    while lines.len() < 20 {
        match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(l) if l.contains(" vcan0 200#") => lines.push(l),
            Ok(_) => {}
            Err(e) => panic!("candump: {} of 20 force frames, then {e}", lines.len()),
        }
    }
    drop(dump);
    // candump -L: "(sec.usec) vcan0 200#DATA", the format canplayer reads back.
    let data = lines[0].split('#').nth(1).unwrap();
    let fz = i16::from_le_bytes([
        u8::from_str_radix(&data[0..2], 16).unwrap(),
        u8::from_str_radix(&data[2..4], 16).unwrap(),
    ]);
    assert_eq!(fz as f64 * 5.0, 50_000.0, "design load at rest");
}

#[test]
fn rig_and_emulator_run_over_vcan0() {
    let _vcan = vcan0();
    let mut b = common::bench_on(Box::new(open()), Box::new(open()));
    for k in 0..400 {
        b.rig.set("z.z_mm", 20.0 * (k as f64 * 0.01).sin());
        b.step();
        // The kernel delivers asynchronously: give each frame a moment, like a 1 kHz rig.
        std::thread::sleep(Duration::from_micros(300));
    }
    assert_eq!(b.hil.state(), State::Run);
    let fz = b.hil.sent()[b.hil.model().output_index("z.fz_n").unwrap()];
    assert!(
        (b.rig.get("z.fz_n") - fz).abs() < 2_000.0,
        "{} vs {fz}",
        b.rig.get("z.fz_n")
    );
    assert_eq!(b.hil.counters().bad_frames, 0);
}

#[test]
fn interface_down_is_reported_and_reopened() {
    let _vcan = vcan0();
    let mut b = common::bench_on(Box::new(open()), Box::new(open()));
    for _ in 0..10 {
        b.hil.cycle();
    }
    let ip = |s: &str| {
        Command::new("ip")
            .args(["link", "set", s, "vcan0"])
            .status()
            .unwrap()
            .success()
    };
    assert!(ip("down"));
    for _ in 0..10 {
        b.hil.cycle();
    }
    assert!(ip("up"));
    let errors = b.hil.counters().bus_errors;
    assert!(errors > 0, "sending on a down interface is reported");
    // The helper thread reopens (the loop never opens a socket itself); the loop takes the
    // new socket within a few of its 100 ms reopen checks.
    for _ in 0..5_000 {
        if b.hil.bus_stats().reopens > 0 {
            break;
        }
        b.hil.cycle();
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(b.hil.bus_stats().reopens > 0, "reopened");
    for _ in 0..10 {
        b.hil.cycle();
    }
    let s = b.hil.summary();
    assert!(s.bus.tx_frames > 0);
    assert!(
        s.bus.reopens > 0 || b.hil.counters().bus_errors == errors,
        "reopened or never lost the socket"
    );
}

/// A replay of `case` through `hil_path` over vcan0 in lock step (rig tick, a moment for the
/// kernel, emulator cycle), recorded and verified bit for bit; returns the rig's last
/// feedback and the emulator's last sent outputs by port name.
fn run_over_vcan0_verifies(hil_path: &str, case: &str, cycles: u64) -> Vec<(String, f64, f64)> {
    use leafhil::replay::loadcase::LoadCase;
    use leafhil::replay::record;
    use leafhil::replay::rig::{RigPlayer, Stimulus};
    use leafhil::replay::trace::CsvTrace;
    let hil = leafhil::config::hil::load(std::path::Path::new(hil_path)).unwrap();
    let text = leafhil::config::record_text(&hil.model_path).unwrap();
    let model = leafhil::config::parse(&hil.model_path, &text)
        .unwrap()
        .into_model();
    let dir = std::env::temp_dir().join(format!(
        "leafhil-vcan-rec-{}-{}",
        std::process::id(),
        cycles
    ));
    let (rec, writer) =
        record::start_loop(&dir, &text, model.as_ref(), record::Delivery::Block).unwrap();
    let mut stim: Box<dyn Stimulus> = if case.ends_with(".csv") {
        let units: Vec<(&str, &str)> = model
            .inputs()
            .iter()
            .map(|p| (p.name.as_str(), p.unit))
            .collect();
        Box::new(CsvTrace::load(std::path::Path::new(case), &units, 1e-3).unwrap())
    } else {
        Box::new(LoadCase::load(std::path::Path::new(case), &model.input_defaults(), 1e-3).unwrap())
    };
    let rig_map = hil.rig_map(model.as_ref(), model.step_ns()).unwrap();
    let fd = rig_map.needs_fd();
    let sock = || {
        if fd {
            SocketCanBus::open_fd("vcan0").expect("vcan0 with CAN FD (mtu 72)")
        } else {
            open()
        }
    };
    let mut rig = RigPlayer::new(
        rig_map,
        Box::new(sock()),
        model.default_inputs(),
        model.outputs().len(),
    );
    let emu_map = hil.emulator_map(model.as_ref(), model.step_ns()).unwrap();
    let clock = leafhil::rt::MockClock::new(1_000_000_000);
    let names: Vec<String> = model.output_names().into_iter().map(String::from).collect();
    let mut emu = leafhil::rt::hil::Hil::new(
        model,
        emu_map,
        Box::new(sock()),
        Box::new(clock.clone()),
        hil.loop_settings(1_000_000),
    )
    .with_observer(Box::new(rec));
    // A true lock step: after each side sends, wait until a third socket has seen every
    // frame sent so far. vcan hands a frame to all its sockets at once, so the other side's
    // queue then holds it too, however late a loaded kernel ran its receive work (a fixed
    // nap is a bound that holds only on a quiet machine).
    let mut witness = sock();
    let mut seen = 0u64;
    let mut settle = |want: u64| {
        for _ in 0..200_000 {
            if seen >= want {
                return;
            }
            match witness.try_recv().unwrap() {
                Some(_) => seen += 1,
                None => std::thread::sleep(Duration::from_micros(50)),
            }
        }
        panic!("vcan0 delivered {seen} of {want} frames sent");
    };
    for _ in 0..cycles {
        rig.tick(stim.as_mut(), 0);
        settle(rig.bus.stats().tx_frames + emu.bus_stats().tx_frames);
        emu.cycle();
        settle(rig.bus.stats().tx_frames + emu.bus_stats().tx_frames);
    }
    // One more rig tick reads what the emulator sent last.
    rig.tick(stim.as_mut(), 0);
    assert_eq!(emu.state(), State::Run);
    assert_eq!(emu.counters().bad_frames, 0);
    let sent = emu.sent().to_vec();
    drop(emu.take_observer());
    assert_eq!(writer.finish().unwrap().rows, cycles);
    let v = record::verify(&dir).unwrap();
    assert_eq!(v.first_mismatch, None);
    assert_eq!(v.cycles, cycles);
    let _ = std::fs::remove_dir_all(&dir);
    names
        .into_iter()
        .zip(sent)
        .zip(rig.fb.clone())
        .map(|((n, s), f)| (n, s, f))
        .collect()
}

#[test]
fn a_run_over_vcan0_verifies_bit_for_bit() {
    let _vcan = vcan0();
    run_over_vcan0_verifies("config/hil.toml", "config/loadcases/K2.toml", 1500);
}

/// The triple-axle truck on CAN FD over vcan0 (issue 10): the road trace's first 3 s in
/// 20-byte frames with CRC-16 both ways, the record verified, and the axle-end forces the
/// rig decodes are the emulator's within the DBC's 5 N resolution.
#[test]
fn the_truck_runs_over_vcan0_on_can_fd_and_verifies() {
    let _vcan = vcan0();
    let ports = run_over_vcan0_verifies(
        "config/hil_truck.toml",
        "config/loadcases/road_iso8608_D_15kmh.csv",
        3000,
    );
    let mut checked = 0;
    for (name, sent, fb) in &ports {
        if name.ends_with("fz_n") && (name.contains("axle") || name.ends_with("z.fz_n")) {
            if name.ends_with("axle2.fz_n") || name.ends_with("axle3.fz_n") {
                continue; // axle totals: not on the bus
            }
            assert!(*sent > 20_000.0, "{name} = {sent} N: a loaded axle end");
            assert!(
                (sent - fb).abs() <= 2.5 + 1e-9,
                "{name}: sent {sent}, rig read {fb}"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 6, "{ports:?}");
}

#[test]
fn can_fd_frames_cross_vcan0() {
    let _vcan = vcan0();
    let mut a = SocketCanBus::open_fd("vcan0").expect("vcan0 with CAN FD (mtu 72)");
    let mut b = SocketCanBus::open_fd("vcan0").unwrap();
    let payload: Vec<u8> = (0..12).collect();
    a.send(&Frame::new(0x321, false, &payload).unwrap())
        .unwrap();
    a.send(&Frame::new(0x322, false, &[7, 7]).unwrap()).unwrap();
    let fd = recv_within(&mut b, 5000).expect("the FD frame");
    assert!(fd.is_fd() && fd.data() == &payload[..]);
    let classic = recv_within(&mut b, 5000).expect("the classic frame");
    assert!(!classic.is_fd() && classic.data() == [7, 7]);
}

#[test]
fn canplayer_plays_an_exported_rig_log_into_leafhil_run() {
    let _vcan = vcan0();
    use leafhil::replay::export::Format;
    use leafhil::replay::record::Side;
    use leafhil::replay::session::{self, Case, RecordTo};
    let (hil, model, text, mut lc) = common::model_and_case("config/hil.toml", "K1");
    let root = std::env::temp_dir().join(format!("leafhil-vcan-play-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let made = root.join("made");
    session::run_sim(
        &hil,
        model,
        &text,
        Case {
            name: "K1",
            stim: &mut lc,
            ticks: 1500,
            record: Some(RecordTo {
                dir: &made,
                log_iface: "vcan0",
                epoch_ns: session::wall_clock_ns(),
            }),
        },
        |_, _| {},
    )
    .unwrap();
    let (log, n) = common::export_text(&made, Side::Rig, None, Format::Log);
    let log_path = root.join("rig.log");
    std::fs::write(&log_path, log).unwrap();
    let played = root.join("played");
    let run = common::spawn_run_on_vcan0("config/hil.toml", &played);
    let st = Command::new("canplayer")
        .arg("-I")
        .arg(&log_path)
        .status()
        .expect("canplayer (can-utils)");
    assert!(st.success(), "canplayer");
    // Let the loop read the last frames, then stop it.
    std::thread::sleep(Duration::from_millis(500));
    run.stop();
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(played.join("timing.json")).unwrap())
            .unwrap();
    let c = &timing["summary"]["counters"];
    // The played frames pass E2E as recorded. On a loaded machine the loop can fall behind
    // and the kernel's receive queue drop a few (their counter gaps then cost a frame or
    // two each); the exact counts belong to the soak's figures, not to this test.
    let rx = timing["summary"]["bus"]["rx_frames"].as_u64().unwrap();
    let bad = c["bad_frames"].as_u64().unwrap();
    let accepted = rx - bad - c["unsequenced_frames"].as_u64().unwrap();
    assert!(rx <= n as u64, "{rx} of {n}");
    assert!(
        accepted * 10 >= 9 * n as u64,
        "{accepted} of {n} accepted: {c}"
    );
    assert!(bad * 50 <= n as u64, "{bad} bad of {n}: {c}");
    // The emulator's inputs followed the log: K1's vertical sine reached the loop.
    let rec = std::fs::read_to_string(played.join("loop.csv")).unwrap();
    let mut lines = rec.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let zi = head.iter().position(|h| *h == "in:z.z_mm").unwrap();
    let zmax = lines
        .map(|l| l.split(',').nth(zi).unwrap().parse::<f64>().unwrap())
        .fold(0.0f64, f64::max);
    assert!(zmax > 5.0, "z.z_mm reached {zmax} mm");
    let _ = std::fs::remove_dir_all(&root);
}

/// The truck from the command line on both sides of vcan0 (issue 10): `leafhil run` with the
/// truck's HIL config (its CAN FD link check passes on vcan0's MTU 72), `leafhil replay
/// --iface vcan0` playing a 3 s road from `leafhil road` in real time as the rig; the
/// emulator's record shows the road at every axle end and verifies.
#[test]
fn the_truck_runs_from_the_command_line_with_a_rig_on_vcan0() {
    let _vcan = vcan0();
    let root = std::env::temp_dir().join(format!("leafhil-vcan-truck-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let road = root.join("road.csv");
    let bin = env!("CARGO_BIN_EXE_leafhil");
    let st = Command::new(bin)
        .args(["road", "--duration-s", "3", "--out"])
        .arg(&road)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let rec = root.join("emu");
    let run = common::spawn_run_on_vcan0("config/hil_truck.toml", &rec);
    let out = common::output_within(
        Command::new(bin)
            .args([
                "replay",
                "--config",
                "config/hil_truck.toml",
                "--iface",
                "vcan0",
                "--quiet",
                "--ui",
                "127.0.0.1:0",
            ])
            .arg(&road),
    );
    assert!(out.status.success(), "{}{}", out.stdout, out.stderr);
    assert!(
        out.stderr.contains("leafhil ui: http://127.0.0.1:"),
        "the rig side's console was served"
    );
    std::thread::sleep(Duration::from_millis(300));
    run.stop();
    let text = std::fs::read_to_string(rec.join("loop.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let cols: Vec<usize> = [
        "in:front.left.z.z_mm",
        "in:rear.axle2.left.z_mm",
        "in:rear.axle3.right.z_mm",
    ]
    .iter()
    .map(|c| head.iter().position(|h| h == c).unwrap())
    .collect();
    let mut max = [0.0f64; 3];
    for l in lines {
        let v: Vec<&str> = l.split(',').collect();
        for (m, &c) in max.iter_mut().zip(&cols) {
            *m = m.max(v[c].parse::<f64>().unwrap().abs());
        }
    }
    assert!(
        max.iter().all(|m| *m > 3.0),
        "the road reached every axle: {max:?}"
    );
    let v = leafhil::replay::record::verify(&rec).unwrap();
    assert_eq!(v.first_mismatch, None);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_full_receive_queue_is_counted_as_kernel_drops() {
    let _vcan = vcan0();
    let mut a = open();
    let mut b = open();
    // b reads nothing while a floods: b's receive queue (a few hundred frames) overflows.
    let f = Frame::new(0x123, false, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
    for _ in 0..20_000 {
        a.send(&f).unwrap();
    }
    let mut got = 0u64;
    while recv_within(&mut b, 200).is_some() {
        got += 1;
    }
    // The kernel stamps its drop count on frames queued after the drops: one more frame
    // (as a live rig always sends) brings the figure.
    a.send(&f).unwrap();
    assert!(recv_within(&mut b, 5000).is_some());
    got += 1;
    let sent = a.stats().tx_frames;
    let drops = b.stats().kernel_drops;
    assert!(
        drops > 0,
        "SO_RXQ_OVFL reported no drops ({got} of {sent} read)"
    );
    assert_eq!(
        got + drops,
        sent,
        "every frame sent was either read or counted as dropped"
    );
}

#[test]
fn remote_and_error_frames_are_read_and_counted() {
    let _vcan = vcan0();
    let mut b = open();
    for args in [["vcan0", "123#R"], ["vcan0", "12345678#R4"]] {
        assert!(
            Command::new("cansend")
                .args(args)
                .status()
                .unwrap()
                .success()
        );
    }
    assert!(
        Command::new("cansend")
            .args(["vcan0", "100#0102"])
            .status()
            .unwrap()
            .success()
    );
    let d = recv_within(&mut b, 5000).expect("the data frame after two remote frames");
    assert_eq!((d.raw_id(), d.data()), (0x100, &[1u8, 2][..]));
    assert_eq!(b.stats().rx_remote, 2);
}

fn ip(args: &[&str]) -> bool {
    Command::new("ip").args(args).status().unwrap().success()
}

#[test]
fn the_link_is_read_over_netlink_and_checked() {
    let _vcan = vcan0();
    use leafhil::can::link::{self, Need};
    let i = link::query("vcan0").unwrap();
    assert_eq!(
        (i.name.as_str(), i.kind.as_deref()),
        ("vcan0", Some("vcan"))
    );
    assert!(i.up && i.is_virtual() && i.can.is_none(), "{i:?}");
    assert_eq!(i.mtu, Some(72), "vcan carries CAN FD");
    let need = Need {
        bitrate: 500_000,
        data_bitrate: None,
        fd: false,
        tx_frames_per_s: 1120.0,
        tx_burst: 5,
    };
    assert_eq!(link::check(&i, &need).errors(), 0);
    // txqueuelen as the kernel holds it, set by `ip` and read back.
    let before = i.txqueuelen.unwrap();
    assert!(ip(&["link", "set", "vcan0", "txqueuelen", "7"]));
    assert_eq!(link::query("vcan0").unwrap().txqueuelen, Some(7));
    assert!(ip(&[
        "link",
        "set",
        "vcan0",
        "txqueuelen",
        &before.to_string()
    ]));
    // Down: an error with its fix; CAN FD on a classic-MTU link: another.
    assert!(ip(&["link", "set", "vcan0", "down"]));
    let v = link::check(&link::query("vcan0").unwrap(), &need);
    assert!(ip(&["link", "set", "vcan0", "up"]));
    assert_eq!(v.errors(), 1, "{v:?}");
    assert_eq!(v.fix_line().as_deref(), Some("ip link set vcan0 up"));
    // (The MTU changes only while the link is down.)
    assert!(ip(&["link", "set", "vcan0", "down"]) && ip(&["link", "set", "vcan0", "mtu", "16"]));
    assert!(ip(&["link", "set", "vcan0", "up"]));
    let fd = Need { fd: true, ..need };
    let v = link::check(&link::query("vcan0").unwrap(), &fd);
    assert_eq!(
        v.fix_line().as_deref(),
        Some("ip link set vcan0 down && ip link set vcan0 mtu 72 up"),
        "{v:?}"
    );
    // The fix works as printed: applied, the link passes.
    for args in &v.fix {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        assert!(ip(&a), "ip {a:?}");
    }
    let after = link::query("vcan0").unwrap();
    assert_eq!((after.up, after.mtu), (true, Some(72)));
    assert_eq!(link::check(&after, &fd).errors(), 0);
}

#[test]
fn run_refuses_a_down_link_with_the_fix_and_setup_link_brings_it_up() {
    let _vcan = vcan0();
    let run = |extra: &[&str]| {
        let out = common::output_within(
            Command::new(env!("CARGO_BIN_EXE_leafhil"))
                .args([
                    "run",
                    "--iface",
                    "vcan0",
                    "--no-rt",
                    "--quiet",
                    "--duration",
                    "0.2",
                ])
                .args(extra),
        );
        (out.status.success(), out.stderr)
    };
    assert!(ip(&["link", "set", "vcan0", "down"]));
    let (ok, err) = run(&[]);
    assert!(!ok, "{err}");
    assert!(
        err.contains("vcan0 is down") && err.contains("fix: ip link set vcan0 up"),
        "{err}"
    );
    assert!(
        !err.contains("leafhil run:"),
        "refused before the loop started: {err}"
    );
    let (_, err) = run(&["--force-link"]);
    assert!(err.contains("starting anyway (--force-link)"), "{err}");
    let (_, err) = run(&["--setup-link"]);
    assert!(err.contains("--setup-link: ip link set vcan0 up"), "{err}");
    assert!(err.contains("leafhil run:"), "started after the fix: {err}");
    let up = leafhil::can::link::query("vcan0").unwrap().up;
    if !up {
        ip(&["link", "set", "vcan0", "up"]);
    }
    assert!(up, "--setup-link brought vcan0 up");
}

#[test]
fn a_full_transmit_queue_is_counted_per_message_and_never_blocks() {
    let _vcan = vcan0();
    // A slow "bus": a token bucket of 10 kbit/s (some 80 frames a second) holding about six
    // frames, so the loop's 1 kHz force frame alone overfills it.
    let tc = |args: &[&str]| Command::new("tc").args(args).status().unwrap().success();
    assert!(
        tc(&[
            "qdisc", "add", "dev", "vcan0", "root", "tbf", "rate", "10kbit", "burst", "200",
            "limit", "100"
        ]),
        "tc tbf (sch_tbf) on vcan0"
    );
    let mut b = common::bench_on(Box::new(open()), Box::new(open()));
    for _ in 0..2000 {
        b.step();
    }
    assert!(tc(&["qdisc", "del", "dev", "vcan0", "root"]));
    let bus = b.hil.bus_stats();
    let drops = b.hil.map().tx_drops();
    eprintln!("full queue: {bus:?}\n  per message: {drops:?}");
    assert!(bus.tx_dropped > 0, "ENOBUFS counted");
    assert!(bus.tx_frames > 0, "some frames still went");
    assert_eq!(
        b.hil.counters().cycles,
        2000,
        "every cycle ran: no send blocked"
    );
    assert_eq!(
        b.hil.counters().bus_errors,
        0,
        "a full queue is not a bus error"
    );
    // Every frame due went out or is counted against its message: nothing vanishes. (Which
    // message wins a short queue is timing here; tests/suite/link.rs shows it deterministically.)
    let h = leafhil::config::hil::load(std::path::Path::new("config/hil.toml")).unwrap();
    let model = common::model();
    let mut map = h.emulator_map(model.as_ref(), model.step_ns()).unwrap();
    let mut due = 0u64;
    for c in 0..2000 {
        map.encode_due(c, &vec![0.0; model.outputs().len()], &[0.0; 64], |_| {
            due += 1
        });
    }
    let counted: u64 = drops.iter().map(|d| d.1).sum();
    assert_eq!(counted + bus.tx_frames, due, "{drops:?}");
}

#[test]
fn error_frames_set_the_controller_state() {
    let _vcan = vcan0();
    use leafhil::can::link::CanState;
    let mut b = open();
    let send = |f: &str| {
        assert!(
            Command::new("cansend")
                .args(["vcan0", f])
                .status()
                .unwrap()
                .success(),
            "{f}"
        );
    };
    // CAN_ERR_CRTL with CAN_ERR_CRTL_TX_PASSIVE in data[1], then CAN_ERR_CRTL_ACTIVE.
    send("20000004#0020000000000000");
    send("100#01");
    recv_within(&mut b, 5000).expect("the data frame after the error frame");
    assert_eq!(b.stats().controller, Some(CanState::ErrorPassive));
    send("20000004#0040000000000000");
    send("100#02");
    recv_within(&mut b, 5000).expect("the second data frame");
    let s = b.stats();
    assert_eq!(
        (s.controller, s.controller_changes),
        (Some(CanState::ErrorActive), 1)
    );
    assert_eq!(s.rx_error_frames, 2);
}

/// Records verify on another CPU (issue 17): this suite runs, where the host kernel has no
/// CAN, inside a VM whose emulated CPU has no AVX or FMA, and the checked-in record was made
/// on an AVX2/FMA machine. The model's construction must not depend on which SIMD kernels a
/// CPU offers (matrixmultiply's runtime dispatch made it depend on them: this record failed
/// at cycle 1 there), nor its step on the platform's math library.
#[test]
fn a_record_made_on_another_cpu_verifies_here() {
    let v = leafhil::replay::record::verify(std::path::Path::new(
        "tests/fixtures/records/mixed_x86_64",
    ))
    .unwrap();
    assert_eq!((v.cycles, v.first_mismatch), (600, None));
}

/// XCP on CAN on a real vcan0 with pyxcp's own CAN transport (python-can on SocketCAN),
/// someone else's master: CONNECT over classic frames (MAX_CTO 8), a float64 tunable written
/// with pyxcp's `push` — two DOWNLOADs of 6 and 2 bytes — and read back with `fetch`, the
/// change an `xcp` event in the record; then a DAQ list of two ports on the every-tenth event
/// for 2 s (each float64 as two 32-bit entries: an 8-byte entry does not fit a classic
/// frame's 7-byte ODT), every sample equal to `loop.csv` bit for bit at its row's `t_ns`,
/// none missing.
#[test]
fn pyxcp_measures_and_calibrates_over_xcp_on_can_on_vcan0() {
    xcp_on_can_with_pyxcp(false);
}

/// The same on CAN FD frames of up to 64 bytes (MAX_CTO and MAX_DTO 64): the float64s
/// whole, the tunable in one DOWNLOAD.
#[test]
fn pyxcp_measures_and_calibrates_over_xcp_on_can_fd_on_vcan0() {
    xcp_on_can_with_pyxcp(true);
}

fn xcp_on_can_with_pyxcp(fd: bool) {
    let _vcan = vcan0();
    let root = std::env::temp_dir().join(format!("leafhil-vcan-xcp-{}-{fd}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let hil = common::hil_config_with(
        &root,
        "hil_xcp_can.toml",
        &format!(
            "[xcp.can]\nmaster_id = 0x7F0\nslave_id = 0x7F1\nbroadcast_id = 0x7F2\n{}",
            if fd { "fd = true\nmax_dlc = 64" } else { "" }
        ),
    );
    let rec = root.join("rec");
    let (mut child, line, summary) = common::spawn_until_line_with_rest(
        Command::new(env!("CARGO_BIN_EXE_leafhil"))
            .args([
                "run",
                "--iface",
                "vcan0",
                "--no-rt",
                "--quiet",
                "--duration",
                "120",
            ])
            .args(["--xcp", "can", "--config"])
            .arg(&hil)
            .arg("--record")
            .arg(&rec)
            .stdout(Stdio::null()),
        "leafhil xcp:",
        5,
    );
    assert!(
        line.starts_with("leafhil xcp: can://vcan0 (master 0x7F0, slave 0x7F1"),
        "{line}"
    );
    let m = common::model();
    let t = m.tunables();
    let ti = t
        .iter()
        .position(|t| t.name.ends_with("design_load_n"))
        .unwrap();
    let new = t[ti].value + 777.25;
    let (zi, fz) = (
        m.input_index("z.z_mm").unwrap(),
        m.output_index("z.fz_n").unwrap(),
    );
    let cycle = leafhil::rt::status::RUNTIME
        .iter()
        .position(|n| *n == "cycle")
        .unwrap();
    let json = root.join("daq.json");
    let spec = serde_json::json!({
        "target": if fd { "canfd:vcan0:0x7F0:0x7F1" } else { "can:vcan0:0x7F0:0x7F1" },
        "event": 1, "seconds": 2, "out": json, "inputs": [zi], "outputs": [fz], "cycle": cycle,
        "download": {"index": ti, "value": new}, "halves": !fd,
    });
    let out = Command::new("python3")
        .args(["tools/xcp_daq.py", &spec.to_string()])
        .output()
        .expect("python3 with pyxcp (pip install pyxcp)");
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let ended = child.interrupt_or_kill(Duration::from_secs(30));
    // What the slave sent and the bus did not take, for a failure below to say where a
    // sample went missing (its stderr is closed once it has ended).
    if ended.is_some() {
        eprintln!("leafhil's summary:\n{}", summary.join().unwrap_or_default());
    }
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let max = if fd { 64 } else { 8 };
    assert_eq!(
        (v["max_cto"].as_u64(), v["max_dto"].as_u64()),
        (Some(max), Some(max)),
        "MAX_CTO and MAX_DTO: a frame's payload"
    );
    assert_eq!(v["daq"], true);
    assert_eq!(
        v["tunable_after"].as_f64(),
        Some(new),
        "pushed in parts, fetched back"
    );
    assert_eq!(v["events"], serde_json::json!([]), "no EV_DAQ_OVERLOAD");
    // The row's columns are the inputs, then the outputs.
    v["columns"] = serde_json::json!([zi, m.inputs().len() + fz]);
    let n = common::daq_matches_record(&v, &rec, 10);
    assert!(n > 20, "{n} samples in 2 s at 100 Hz");
    let events = std::fs::read_to_string(rec.join("events.csv")).unwrap();
    assert!(
        events
            .lines()
            .any(|l| l.ends_with(",xcp") && l.contains(&format!("{new:?}"))),
        "{events}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// The plant closes the loop over SocketCAN: `leafhil run --config config/hil_closed_loop.toml`
/// on vcan0 against `leafhil replay config/plant/heavy_mass.toml` (400 kg, a 2 ms actuator, a
/// load cell) on vcan0, in real time. The emulator estimates the loop's delay from the load
/// cell and predicts over it: the motion stays bounded, the rig times the round trip, the
/// emulator times its half (`timing.json`), and its record — the measured and predicted
/// inputs, every estimate — verifies bit for bit. (The energy share and the amplitude are
/// printed and bounded loosely: a shared VM's scheduling moves them.)
#[test]
fn the_plant_closes_the_loop_over_vcan0_and_the_emulator_estimates_its_delay() {
    let _vcan = vcan0();
    let root = std::env::temp_dir().join(format!("leafhil-vcan-plant-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let rec = root.join("emu");
    let run = common::spawn_run_on_vcan0("config/hil_closed_loop.toml", &rec);
    let bin = env!("CARGO_BIN_EXE_leafhil");
    let out = common::output_within(
        Command::new(bin)
            .args([
                "replay",
                "config/plant/heavy_mass.toml",
                "--config",
                "config/hil_closed_loop.toml",
                "--iface",
                "vcan0",
                "--quiet",
                "--record",
            ])
            .arg(root.join("rig")),
    );
    std::thread::sleep(Duration::from_millis(300));
    run.stop();
    assert!(out.status.success(), "{}{}", out.stdout, out.stderr);
    eprintln!("{}", out.stdout);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("rig/summary.json")).unwrap())
            .unwrap();
    let e = &summary[0]["closed_loop"];
    assert!(e["diverged_at_s"].is_null(), "{}", out.stdout);
    let last_peak = e["peak_mm"][1].as_f64().unwrap();
    assert!(
        last_peak < 60.0,
        "the motion grew to {last_peak} mm: {}",
        out.stdout
    );
    assert!(summary[0]["round_trip"]["count"].as_u64().unwrap() > 1000);
    // The emulator's half of the round trip, timed from the kernel's receive timestamps.
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rec.join("timing.json")).unwrap()).unwrap();
    let answer = &timing["summary"]["command_to_answer"];
    eprintln!("the emulator's command→answer: {answer}");
    assert!(answer["count"].as_u64().unwrap() > 1000, "{answer}");
    let rows = common::loop_columns(
        &rec,
        &["out:compensation.delay_ms", "out:compensation.adapted"],
    );
    let on = rows.iter().filter(|r| r[1] == 1.0).count();
    let last = rows.last().unwrap();
    eprintln!(
        "the emulator's delay estimate at the end: {:.3} ms; on the estimate {on} of {} cycles",
        last[0],
        rows.len()
    );
    assert!(
        on > rows.len() / 2,
        "on the estimate {on} of {} cycles",
        rows.len()
    );
    let v = leafhil::replay::record::verify(&rec).unwrap();
    assert_eq!(v.first_mismatch, None);
    let _ = std::fs::remove_dir_all(&root);
}

/// Every frame on vcan0 with one of `ids`, in order, from the call until `stop` is set: what
/// candump beside the rig would have logged of it.
fn sniff(
    ids: &'static [(u32, bool)],
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<Vec<Frame>> {
    let mut bus = open();
    std::thread::spawn(move || {
        let mut seen = Vec::new();
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            match bus.try_recv().unwrap() {
                Some(f) if ids.contains(&(f.raw_id(), f.is_extended())) => seen.push(f),
                Some(_) => {}
                None => std::thread::sleep(Duration::from_micros(100)),
            }
        }
        seen
    })
}

/// What the rig sends (dbc/leafhil.dbc): RIG_CMD_A every 1 ms, RIG_CMD_B every 100 ms.
static RIG: [(u32, bool); 2] = [(0x100, false), (0x101, false)];

/// A real-time `replay` of K1 recording into `rec`, SIGKILLed `ms` after its case began (its
/// record created: the VM may take a while to load the binary and build the model). Returns
/// every rig frame a socket beside it saw on vcan0, and the case's record folder.
fn kill_replay(rec: &Path, err: &Path, ms: u64) -> (Vec<Frame>, PathBuf) {
    use std::sync::{Arc, atomic::AtomicBool};
    let stop = Arc::new(AtomicBool::new(false));
    let sniffer = sniff(&RIG, stop.clone());
    let mut replay = common::ChildGuard::spawn(
        Command::new(env!("CARGO_BIN_EXE_leafhil"))
            .args(["replay", "config/loadcases/K1.toml", "--iface", "vcan0"])
            .args(["--quiet", "--record"])
            .arg(rec)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(err).unwrap()),
    );
    let case = rec.join("K1");
    for _ in 0..3000 {
        if case.join("rig.json").exists() {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(ms));
    replay.signal(libc::SIGKILL);
    let status = replay.wait_within(Duration::from_secs(10));
    assert!(!status.success(), "killed at {ms} ms");
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    (sniffer.join().unwrap(), case)
}

/// The rig frames a rig record's `bus.log` holds, in order; its last line must be whole.
fn rig_frames_logged(case: &Path) -> Vec<Frame> {
    let log = std::fs::read_to_string(case.join("bus.log")).unwrap();
    assert!(log.is_empty() || log.ends_with('\n'), "a whole last line");
    log.lines()
        .enumerate()
        .filter_map(|(i, l)| {
            match leafhil::replay::trace::parse_candump_line(case, i + 1, l).unwrap() {
                Some(leafhil::replay::trace::CandumpItem::Data { frame, .. })
                    if RIG.contains(&(frame.raw_id(), frame.is_extended())) =>
                {
                    Some(frame)
                }
                _ => None,
            }
        })
        .collect()
}

/// A real-time `replay` killed (SIGKILL, the rig's PC gone) at three moments of K1 while
/// `leafhil run` emulates on vcan0. Each record the rig left is evidence to its last flush:
/// every frame its `bus.log` holds is, in order, a frame the rig put on the bus (a socket
/// beside it saw them all), it lost at most its flush interval's worth, `leafhil export`
/// takes it and says it was cut short. The emulator lived through all three and its own
/// record verifies bit for bit.
#[test]
fn a_replay_killed_in_real_time_leaves_a_rig_record_true_to_its_last_flush() {
    use leafhil::replay::record::RIG_FLUSH_S;
    let _vcan = vcan0();
    // The VM's temporary directory: the build's tree is mounted read-only there.
    let root =
        std::env::temp_dir().join(format!("leafhil-vcan-replay-kill-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let emu = root.join("emu");
    let run = common::spawn_run_on_vcan0("config/hil.toml", &emu);
    for (k, ms) in [1300u64, 2500, 4100].into_iter().enumerate() {
        let err = root.join(format!("rig{k}.err"));
        let (sent, case) = kill_replay(&root.join(format!("rig{k}")), &err, ms);
        let meta = std::fs::read_to_string(case.join("rig.json")).unwrap_or_else(|e| {
            let said = std::fs::read_to_string(&err).unwrap_or_default();
            panic!("killed at {ms} ms: {e}; it said: {said}")
        });
        let meta: serde_json::Value = serde_json::from_str(&meta).unwrap();
        assert_eq!(meta["finished"], false, "killed at {ms} ms: {meta}");
        let logged = rig_frames_logged(&case);
        assert!(!logged.is_empty(), "killed at {ms} ms, after a flush");
        let same = |a: &Frame, b: &Frame| a.raw_id() == b.raw_id() && a.data() == b.data();
        assert!(
            logged.len() <= sent.len() && logged.iter().zip(&sent).all(|(a, b)| same(a, b)),
            "killed at {ms} ms: the record's {} rig frames are not the first of the {} on the bus",
            logged.len(),
            sent.len()
        );
        // 1 010 rig frames a second: at most a flush interval's worth lost, and a generous
        // second more for a loaded VM's scheduling.
        let lost = sent.len() - logged.len();
        assert!(
            lost as f64 <= 1010.0 * (RIG_FLUSH_S + 1.0),
            "killed at {ms} ms: {lost} frames lost"
        );
        let out = common::output_within(
            Command::new(env!("CARGO_BIN_EXE_leafhil"))
                .args(["export", "--format", "log", "--side", "rig", "--out"])
                .arg(root.join(format!("rig{k}.log")))
                .arg(&case),
        );
        assert!(out.status.success(), "{}{}", out.stdout, out.stderr);
        assert!(
            out.stdout
                .contains(&format!("{} frames the rig sent", logged.len()))
                && out.stdout.contains("CUT SHORT: the replay never finished"),
            "{}",
            out.stdout
        );
        eprintln!(
            "killed at {ms} ms: {} of {} rig frames on the record ({lost} lost)",
            logged.len(),
            sent.len()
        );
    }
    run.stop();
    let v = leafhil::replay::record::verify(&emu).unwrap();
    assert_eq!(v.first_mismatch, None);
    assert!(v.cycles > 5000, "{} cycles", v.cycles);
    let _ = std::fs::remove_dir_all(&root);
}
