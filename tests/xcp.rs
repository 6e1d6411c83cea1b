//! leafhil as an XCP slave over UDP (issue 21): raw XCP-on-Ethernet packets against a real
//! `leafhil run --xcp udp:127.0.0.1:0`, and — with `--features pyxcp`, as `.ci/run` runs it —
//! pyxcp, someone else's master. Waiting is bounded by counts of reads, never by timed
//! assertions.

mod common;

use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::Duration;

struct Run {
    child: common::ChildGuard,
    port: u16,
}

impl Drop for Run {
    fn drop(&mut self) {
        self.child.interrupt_or_kill(Duration::from_secs(10));
    }
}

/// `leafhil run --rig sine --xcp udp:127.0.0.1:0 …`, returned once it printed its address.
fn start(extra: &[&str]) -> Run {
    let (child, line) = common::spawn_until_line(
        Command::new(env!("CARGO_BIN_EXE_leafhil"))
            .args(["run", "--rig", "sine", "--no-rt", "--quiet"])
            .args(["--xcp", "udp:127.0.0.1:0"])
            .args(extra)
            .stdout(Stdio::null()),
        "leafhil xcp:",
        5,
    );
    assert!(line.starts_with("leafhil xcp: udp://127.0.0.1:"), "{line}");
    let port = line["leafhil xcp: udp://127.0.0.1:".len()..]
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    Run { child, port }
}

/// A bare XCP-on-UDP master: one command, its one response (header stripped).
struct Master {
    sock: UdpSocket,
    ctr: u16,
}

impl Master {
    fn new(port: u16) -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.connect(("127.0.0.1", port)).unwrap();
        sock.set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        Self { sock, ctr: 0 }
    }

    fn send_raw(&self, d: &[u8]) {
        self.sock.send(d).unwrap();
    }

    fn ask(&mut self, p: &[u8]) -> Vec<u8> {
        let mut d = u16::try_from(p.len()).unwrap().to_le_bytes().to_vec();
        d.extend_from_slice(&self.ctr.to_le_bytes());
        d.extend_from_slice(p);
        self.ctr += 1;
        self.send_raw(&d);
        let mut buf = [0u8; 2048];
        let n = self.sock.recv(&mut buf).expect("an answer");
        let len = usize::from(u16::from_le_bytes([buf[0], buf[1]]));
        assert_eq!(n, 4 + len, "one packet, its header's length");
        buf[4..n].to_vec()
    }

    fn short_upload_f64(&mut self, addr: u32) -> f64 {
        let a = addr.to_le_bytes();
        let r = self.ask(&[0xF4, 8, 0, 0, a[0], a[1], a[2], a[3]]);
        assert_eq!(r[0], 0xFF, "{r:?}");
        f64::from_le_bytes(r[1..9].try_into().unwrap())
    }

    fn short_download_f64(&mut self, addr: u32, v: f64) -> Vec<u8> {
        let a = addr.to_le_bytes();
        let mut p = vec![0xED, 8, 0, 0, a[0], a[1], a[2], a[3]];
        p.extend_from_slice(&v.to_le_bytes());
        self.ask(&p)
    }
}

/// (index, value as built) of the rig spring's design load, and the index of `z.fz_n`.
fn design_load() -> (usize, f64, usize) {
    let m = common::model();
    let t = m.tunables();
    let i = t
        .iter()
        .position(|t| t.name.ends_with("design_load_n"))
        .unwrap();
    (i, t[i].value, m.output_index("z.fz_n").unwrap())
}

/// Polls the float64 at `addr` until `done` holds of it (bounded by a count of reads, not by
/// time); the value it ended at.
fn wait_for(m: &mut Master, addr: u32, done: impl Fn(f64) -> bool) -> f64 {
    for _ in 0..1_000_000 {
        let v = m.short_upload_f64(addr);
        if done(v) {
            return v;
        }
    }
    panic!("the value at {addr:#x} never got there");
}

/// Index of a runtime value in the XCP map.
fn runtime_index(name: &str) -> usize {
    leafhil::rt::status::RUNTIME
        .iter()
        .position(|n| *n == name)
        .unwrap()
}

fn tunable_addr(i: usize) -> u32 {
    leafhil::xcp::memory::Region::Tunables.address(i).unwrap()
}

#[test]
fn a_read_only_slave_measures_refuses_every_write_and_survives_garbage() {
    let run = start(&["--duration", "120", "--xcp-readonly"]);
    let mut m = Master::new(run.port);
    // Before CONNECT nothing is answered; a datagram whose header lies is dropped whole.
    m.send_raw(&[0x40, 0x00, 0x00, 0x00, 0xFF, 0x00]);
    m.send_raw(&[0x01]);
    let r = m.ask(&[0xFF, 0x00]);
    assert_eq!(
        r,
        [0xFF, 0x05, 0x80, 0xFF, 0x78, 0x05, 0x01, 0x01],
        "CONNECT: CAL/PAG and DAQ, Intel, MAX_CTO 255, MAX_DTO 1400"
    );
    let (ti, built, _) = design_load();
    assert_eq!(m.short_upload_f64(tunable_addr(ti)), built);
    assert_eq!(
        m.short_download_f64(tunable_addr(ti), built + 1000.0),
        [0xFE, 0x24],
        "read-only: ERR_ACCESS_DENIED"
    );
    assert_eq!(
        m.short_upload_f64(tunable_addr(ti)),
        built,
        "nothing changed"
    );
    // DAQ beyond the slave's limits, out of sequence, an ODT entry on a tunable: the
    // standard's errors, and no list runs.
    assert_eq!(
        m.ask(&[0xD5, 0, 17, 0]),
        [0xFE, 0x30],
        "ERR_MEMORY_OVERFLOW"
    );
    assert_eq!(m.ask(&[0xD4, 0, 0, 0, 1]), [0xFE, 0x29], "ERR_SEQUENCE");
    assert_eq!(m.ask(&[0xD5, 0, 1, 0]), [0xFF]);
    assert_eq!(m.ask(&[0xD4, 0, 0, 0, 1]), [0xFF]);
    assert_eq!(m.ask(&[0xD3, 0, 0, 0, 0, 1]), [0xFF]);
    assert_eq!(m.ask(&[0xE2, 0, 0, 0, 0, 0]), [0xFF]);
    let t = tunable_addr(ti).to_le_bytes();
    assert_eq!(
        m.ask(&[0xE1, 0xFF, 8, 0, t[0], t[1], t[2], t[3]]),
        [0xFE, 0x24],
        "tunables are not measured by DAQ"
    );
    assert_eq!(
        m.ask(&[0xDE, 1, 0, 0]),
        [0xFE, 0x2A],
        "no event: ERR_DAQ_CONFIG"
    );
    assert_eq!(m.ask(&[0xFD])[1], 0, "GET_STATUS: no DAQ running");
    // An unimplemented command and a short one, then the slave still answers.
    assert_eq!(m.ask(&[0xC0, 0x01]), [0xFE, 0x20]);
    assert_eq!(m.ask(&[0xF6, 0x00]), [0xFE, 0x21]);
    assert_eq!(m.ask(&[0xFD]), [0xFF, 0, 0, 0, 0, 0]);
    assert_eq!(m.ask(&[0xFE]), [0xFF]);
}

#[test]
fn a_download_is_applied_recorded_and_replayed_by_verify() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("xcp_download");
    let _ = std::fs::remove_dir_all(&dir);
    let (ti, built, fz) = design_load();
    let new = built + 10_000.0;
    {
        let run = start(&["--duration", "120", "--record", dir.to_str().unwrap()]);
        let mut m = Master::new(run.port);
        assert_eq!(m.ask(&[0xFF, 0x00])[0], 0xFF);
        let out = leafhil::xcp::memory::Region::Outputs.address(fz).unwrap();
        // The loop's cycle as its snapshots give it: the download goes in once the loop runs,
        // and the run ends once it has run on with the new load.
        let cycle_at = leafhil::xcp::memory::Region::Runtime
            .address(runtime_index("cycle"))
            .unwrap();
        let started = wait_for(&mut m, cycle_at, |c| c > 0.0);
        // The force moves with the rig's sine: measured, it is a finite number of newtons.
        assert!(m.short_upload_f64(out).is_finite());
        assert_eq!(
            m.short_download_f64(tunable_addr(ti), 1e12),
            [0xFE, 0x22],
            "outside the tunable's limits: ERR_OUT_OF_RANGE"
        );
        assert_eq!(m.short_download_f64(tunable_addr(ti), new), [0xFF]);
        assert_eq!(m.short_upload_f64(tunable_addr(ti)), new);
        wait_for(&mut m, cycle_at, |c| c > started + 200.0);
    }
    let events = std::fs::read_to_string(dir.join("events.csv")).unwrap();
    let line = events
        .lines()
        .find(|l| l.ends_with(",xcp"))
        .unwrap_or_else(|| panic!("no xcp event in {events}"));
    assert!(line.contains(&format!("{new:?}")), "{line}");
    let (ok, out, err) = common::leafhil(&["verify", dir.to_str().unwrap()]);
    assert!(ok, "{out}{err}");
    // Undo the download in the record alone: the recorded forces no longer follow, so the
    // download really changed what the loop sent.
    let undone = events.replace(&format!(",{new:?},xcp"), &format!(",{built:?},xcp"));
    assert_ne!(undone, events);
    std::fs::write(dir.join("events.csv"), undone).unwrap();
    let (ok, out, err) = common::leafhil(&["verify", dir.to_str().unwrap()]);
    assert!(!ok, "verify must fail without the download: {out}{err}");
}

/// `leafhil a2l` names only a transport a master can use: a port the slave will bind (0 is
/// chosen at start-up, so it is refused and the upload named instead), XCP on CAN only with
/// its IDs; the default is XCP's own port on this machine.
#[test]
fn leafhil_a2l_refuses_a_transport_it_cannot_name_and_defaults_to_port_5555() {
    let (ok, _, err) = common::leafhil(&["a2l", "--xcp", "udp:127.0.0.1:0"]);
    assert!(
        !ok && err.contains("port 0") && err.contains("GET_ID"),
        "{err}"
    );
    let (ok, _, err) = common::leafhil(&["a2l", "--xcp", "can"]);
    assert!(
        !ok && err.contains("[xcp.can]") && err.contains("hil.toml"),
        "{err}"
    );
    let (ok, _, err) = common::leafhil(&["a2l", "--xcp", "tcp:127.0.0.1:5555"]);
    assert!(!ok && err.contains("tcp:127.0.0.1:5555"), "{err}");
    let (ok, a2l, err) = common::leafhil(&["a2l"]);
    assert!(ok, "{err}");
    let udp = a2l.find("/begin XCP_ON_UDP_IP").expect("XCP on UDP");
    let fields: Vec<&str> = a2l[udp..].split_whitespace().take(6).collect();
    assert_eq!(
        fields,
        [
            "/begin",
            "XCP_ON_UDP_IP",
            "0x100",
            "5555",
            "ADDRESS",
            "\"127.0.0.1\""
        ]
    );
    assert!(
        !a2l.contains("XCP_ON_CAN"),
        "the shipped config has no [xcp.can]"
    );
}

/// `python3 ARGS…`, which must succeed; its last line of stdout as JSON (pyxcp and pya2ldb
/// log to stdout too).
#[cfg(feature = "pyxcp")]
fn python_json(args: &[&str]) -> serde_json::Value {
    let out = Command::new("python3")
        .args(args)
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let last = stdout.lines().last().unwrap_or("");
    serde_json::from_str(last).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

/// `tools/xcp_check.py` against a run started with `args`: the design load downloaded as
/// `new`, with the seed and key of `secret` first if given.
#[cfg(feature = "pyxcp")]
fn xcp_check(args: &[&str], new: f64, secret: Option<&str>) -> serde_json::Value {
    let run = start(args);
    let (ti, _, fz) = design_load();
    let (port, ti, fz, new) = (
        run.port.to_string(),
        ti.to_string(),
        fz.to_string(),
        new.to_string(),
    );
    let mut a = vec!["tools/xcp_check.py", &port, &ti, &fz, &new];
    a.extend(secret);
    let mut v = python_json(&a);
    v["port"] = run.port.into();
    v
}

/// pyxcp (PyPI), someone else's master, over UDP on this machine.
#[cfg(feature = "pyxcp")]
#[test]
fn pyxcp_connects_reads_downloads_and_gets_the_standards_errors() {
    let (_, built, _) = design_load();
    let new = built + 5_000.0;
    let v = xcp_check(&["--duration", "120"], new, None);
    assert_eq!(v["max_cto"], 255, "{v}");
    assert_eq!(v["max_dto"], 1400);
    assert_eq!(v["byte_order"], "INTEL");
    assert_eq!(
        (v["calpag"].as_bool(), v["daq"].as_bool()),
        (Some(true), Some(true))
    );
    assert_eq!(v["a2l_name"], "leafhil");
    assert!(v["ascii_id"].as_str().unwrap().contains("rig_spring.toml"));
    assert_eq!(v["tunable_before"].as_f64(), Some(built));
    assert_eq!(v["tunable_after"].as_f64(), Some(new));
    assert!(v["output"].as_f64().unwrap().is_finite());
    assert_eq!(v["checksum_type"], "XCP_CRC_32");
    assert_eq!(v["err_short_download"], 0x22, "ERR_OUT_OF_RANGE");
    assert_eq!(v["err_out_of_limits"], 0x22, "ERR_OUT_OF_RANGE");
    assert_eq!(v["err_write_measurement"], 0x24, "ERR_ACCESS_DENIED");
    assert_eq!(
        v["tunable_end"].as_f64(),
        Some(new),
        "refusals changed nothing"
    );
    // GET_ID type 4: the A2L itself by upload, the same text `leafhil a2l` writes for the
    // transport the slave serves (its IF_DATA names the port it took).
    let udp = format!("udp:127.0.0.1:{}", v["port"]);
    let (ok, a2l, err) = common::leafhil(&["a2l", "--xcp", &udp]);
    assert!(ok, "{err}");
    assert_eq!(v["a2l_text"].as_str(), Some(a2l.as_str()));
}

/// The shipped HIL config with an `[xcp]` table of `xcp` lines, written under `name`.
#[cfg(feature = "pyxcp")]
fn hil_with(name: &str, xcp: &str) -> std::path::PathBuf {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    common::hil_config_with(&dir, "hil.toml", &format!("[xcp]\n{xcp}"))
}

/// Seed and key with pyxcp's own unlock: a HIL config with `[xcp] secret` locks calibration;
/// a download is refused until pyxcp's seed-and-key hook gives HMAC-SHA256(secret, seed) (in
/// Python's `hmac`, not leafhil's), a wrong key is refused and ends the session.
#[cfg(feature = "pyxcp")]
#[test]
fn pyxcp_unlocks_calibration_with_the_key_and_a_wrong_key_is_refused() {
    let secret = "a bench secret of 32 characters!";
    let hil = hil_with("xcp_locked", &format!("secret = {secret:?}"));
    let (_, built, _) = design_load();
    let new = built + 2_500.0;
    let v = xcp_check(
        &["--duration", "120", "--config", hil.to_str().unwrap()],
        new,
        Some(secret),
    );
    assert_eq!(v["locked"], true, "{v}");
    assert_eq!(v["err_locked_download"], 0x25, "ERR_ACCESS_LOCKED");
    assert_eq!(v["seed_length"], 16);
    assert_eq!(v["err_wrong_key"], 0x25, "ERR_ACCESS_LOCKED");
    assert_eq!(v["unlocked"], true);
    assert_eq!(
        v["tunable_before"].as_f64(),
        Some(built),
        "the locked download changed nothing"
    );
    assert_eq!(v["tunable_after"].as_f64(), Some(new));
}

/// The A2L of the rig spring: a2ltool's consistency check passes, and pya2ldb (a parser that
/// is not leafhil's writer) finds every port, runtime value and tunable at the slave's
/// address, with the tunable's limits.
#[cfg(feature = "pyxcp")]
#[test]
fn the_a2l_passes_a2ltool_and_pya2ldb_finds_every_value_at_the_slaves_address() {
    use leafhil::xcp::memory::Region;
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("xcp_a2l");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("leafhil.a2l");
    let (ok, _, err) = common::leafhil(&["a2l", "-o", file.to_str().unwrap()]);
    assert!(ok, "{err}");
    let said = a2ltool(&["--check", file.to_str().unwrap()]);
    assert!(said.contains("No problems found"), "{said}");
    let v = python_json(&["tools/a2l_check.py", file.to_str().unwrap()]);
    let m = common::model();
    // pya2ldb reads no IF_DATA: `a2l_ifdata_...` below checks it.
    let addr = |name: &str| v["measurements"][name]["address"].as_u64();
    for (i, p) in m.inputs().iter().enumerate() {
        let a = Region::Inputs.address(i).map(u64::from);
        assert_eq!(addr(&format!("in.{}", p.name)), a, "{}", p.name);
    }
    for (i, p) in m.outputs().iter().enumerate() {
        let name = format!("out.{}", p.name);
        assert_eq!(
            addr(&name),
            Region::Outputs.address(i).map(u64::from),
            "{name}"
        );
        assert_eq!(v["measurements"][&name]["datatype"], "FLOAT64_IEEE");
    }
    for (i, n) in leafhil::rt::status::RUNTIME.iter().enumerate() {
        let a = Region::Runtime.address(i).map(u64::from);
        assert_eq!(addr(&format!("rt.{n}")), a, "{n}");
    }
    let chars = v["characteristics"].as_object().unwrap();
    assert_eq!(chars.len(), m.tunables().len());
    for (i, t) in m.tunables().iter().enumerate() {
        let c = &v["characteristics"][format!("par.{}", t.name)];
        let a = Region::Tunables.address(i).map(u64::from);
        assert_eq!(c["address"].as_u64(), a, "{}", t.name);
        assert_eq!(
            (c["lower"].as_f64(), c["upper"].as_f64()),
            (Some(t.min), Some(t.max))
        );
        assert_eq!(c["type"], "VALUE");
    }
}

/// `a2ltool ARGS…`, which must succeed; what it said.
#[cfg(feature = "pyxcp")]
fn a2ltool(args: &[&str]) -> String {
    let out = Command::new("a2ltool")
        .args(args)
        .output()
        .expect("a2ltool (pip install a2ltool)");
    let said =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "a2ltool {args:?}: {said}");
    said
}

/// The A2L's IF_DATA XCP against the standard's AML, as a2ltool has it (not leafhil's
/// writer): with the AML inserted, `--ifdata-cleanup` keeps the block (it drops any that
/// does not match), the file still checks clean, and a2ltool reads back both transports —
/// the UDP address and port, the CAN IDs (29-bit by bit 31), the bitrates and CAN FD's
/// frame length from `[xcp.can]` and the HIL config.
#[cfg(feature = "pyxcp")]
#[test]
fn the_a2ls_if_data_xcp_matches_the_standards_aml_and_names_both_transports() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("xcp_a2l_ifdata");
    let hil = common::hil_config_with(
        &dir,
        "hil.toml",
        "[xcp.can]\nmaster_id = 0x80000700\nslave_id = 0x701\nfd = true\nmax_dlc = 64",
    );
    let text = std::fs::read_to_string(&hil).unwrap();
    std::fs::write(&hil, text.replace("bitrate = 500000", "bitrate = 1000000")).unwrap();
    let (a, b) = (dir.join("leafhil.a2l"), dir.join("with_aml.a2l"));
    let (ok, _, err) = common::leafhil(&[
        "a2l",
        "--config",
        hil.to_str().unwrap(),
        "--xcp",
        "udp:127.0.0.1:5556",
        "--xcp",
        "can",
        "-o",
        a.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let (a, b) = (a.to_str().unwrap(), b.to_str().unwrap());
    a2ltool(&[a, "--insert-a2ml", "--ifdata-cleanup", "--output", b]);
    let kept = std::fs::read_to_string(b).unwrap();
    assert_eq!(
        kept.matches("/begin IF_DATA XCP").count(),
        1,
        "a2ltool's cleanup dropped the IF_DATA: it does not match the AML"
    );
    let said = a2ltool(&[b, "--check"]);
    assert!(said.contains("No problems found"), "{said}");
    let said = a2ltool(&[b, "--show-xcp"]);
    for want in [
        "XCP on UDP/IP",
        "address: 127.0.0.1",
        "port: 5556",
        "XCP on CAN",
        "CAN id master: 0x700",
        "CAN id slave: 0x701",
        "CAN baudrate: 1000 kbps",
        "CAN-FD max DLC: 64",
    ] {
        assert!(said.contains(want), "{want:?} not in {said}");
    }
    assert!(!said.contains("not valid"), "{said}");
    // What the slave answers, as the A2L says it.
    for want in [
        "OPTIONAL_CMD GET_DAQ_EVENT_INFO",
        "UNIT_1US",
        "ADDRESS_EXTENSION_DAQ",
    ] {
        assert!(kept.contains(want), "{want:?}");
    }
}

/// `tools/xcp_daq.py` for 2 s against a run recording into `dir/rec` (with `args` and the
/// key of `secret`): every port on event 0; what it wrote.
#[cfg(feature = "pyxcp")]
fn pyxcp_daq(dir: &std::path::Path, args: &[&str], secret: Option<&str>) -> serde_json::Value {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();
    let json = dir.join("daq.json");
    let m = common::model();
    let rec = dir.join("rec");
    let mut run_args = vec!["--duration", "120", "--record", rec.to_str().unwrap()];
    run_args.extend(args);
    let run = start(&run_args);
    let spec = serde_json::json!({
        "target": run.port, "event": 0, "seconds": 2, "out": json,
        "inputs": (0..m.inputs().len()).collect::<Vec<_>>(),
        "outputs": (0..m.outputs().len()).collect::<Vec<_>>(),
        "cycle": runtime_index("cycle"), "secret": secret,
    });
    python_json(&["tools/xcp_daq.py", &spec.to_string()]);
    drop(run);
    serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
}

/// pyxcp's DAQ: it allocates two lists itself — every port on the loop's cycle with
/// timestamps, the cycle counter on the every-tenth event — and decodes 2 s of DTOs. No
/// transport counter step is lost, no overload is reported, every cycle of the loop between
/// the first sample and the last is there, its timestamp is the row's `t_ns` and every value
/// equals `loop.csv` bit for bit.
#[cfg(feature = "pyxcp")]
#[test]
fn pyxcp_daq_measures_every_cycle_equal_to_the_record_bit_for_bit() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("xcp_daq");
    let v = pyxcp_daq(&dir, &[], None);
    assert_eq!(v["daq"], true);
    assert_eq!(v["config_type"], "DYNAMIC");
    assert_eq!(v["max_event_channel"], 2);
    assert_eq!(
        v["event_cycles"],
        serde_json::json!([
            [1, "EVENT_CHANNEL_TIME_UNIT_1MS"],
            [1, "EVENT_CHANNEL_TIME_UNIT_10MS"]
        ])
    );
    assert_eq!(v["first_pids"], serde_json::json!([0, 1]));
    assert_eq!(
        v["lost_counter_steps"], 0,
        "every DTO's counter one step on"
    );
    assert_eq!(v["events"], serde_json::json!([]), "no EV_DAQ_OVERLOAD");
    let n = common::daq_matches_record(&v, &dir.join("rec"), 1);
    assert!(n > 100, "{n} samples");
}

/// `[xcp] protect_daq`: DAQ is locked with calibration; pyxcp's own `cond_unlock("DAQ")`
/// with leafhil's key unlocks it, and the lists then measure.
#[cfg(feature = "pyxcp")]
#[test]
fn pyxcp_unlocks_protected_daq_with_the_key() {
    let secret = "another bench secret, 34 of them";
    let hil = hil_with(
        "xcp_daq_locked",
        &format!("secret = {secret:?}\nprotect_daq = true"),
    );
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("xcp_daq_locked_run");
    let v = pyxcp_daq(&dir, &["--config", hil.to_str().unwrap()], Some(secret));
    assert_eq!(
        (v["daq_locked"].as_bool(), v["daq_unlocked"].as_bool()),
        (Some(true), Some(true)),
        "{v}"
    );
    assert!(v["ports"].as_array().unwrap().len() > 100);
    assert_eq!(v["lost_counter_steps"], 0);
}

/// XCP on CAN over the in-process bus, a bare master on the other node: CONNECT reports
/// MAX_CTO and MAX_DTO 8, `GET_SLAVE_ID` on the broadcast ID names the master's ID, a float64
/// tunable is written in two DOWNLOADs of 6 and 2 bytes (what fits a classic frame) and
/// reaches the loop whole, a DAQ list past the bus budget is refused, and one within it sends
/// its DTO for every sample, each one frame on the slave's ID.
#[test]
fn xcp_on_can_speaks_in_frames_and_keeps_to_its_bus_budget() {
    use leafhil::can::{Bus, Frame, sim};
    use leafhil::rt::feed::{Layout, feed};
    use leafhil::xcp::can::{CanServer, CanTransport};
    use leafhil::xcp::memory::{LoopMemory, Region};
    use leafhil::xcp::protocol::{Slave, SlaveInfo};
    let m = common::model();
    let layout = Layout {
        inputs: m.inputs().len(),
        outputs: m.outputs().len(),
        runtime: 15,
    };
    let (_tw, tr) = leafhil::rt::tap::tap(layout.inputs, layout.outputs, layout.runtime, 20);
    let (tx, tunes) = leafhil::rt::requests::tune_channel();
    let tuner = leafhil::rt::requests::Tuner::new(tx, m.tunables());
    let (mut fw, fr) = feed(layout, 64);
    let mem = LoopMemory::new(
        std::sync::Arc::new(std::sync::Mutex::new(tr)),
        tuner,
        Vec::new(),
        false,
    )
    .with_daq(layout, fr.clock())
    .with_max_write(6);
    let slave = Slave::new(
        SlaveInfo {
            ascii_id: "can".into(),
            daq_budget_per_s: Some(1000.0),
            ..SlaveInfo::plain(8, 8, leafhil::xcp::daq::loop_events(1_000_000))
        },
        Box::new(|_: &mut [u8]| true),
    );
    let t = CanTransport {
        master: (0x7F0, false),
        slave: (0x1F00_0001, true),
        broadcast: Some((0x7F2, false)),
        fd: false,
        max_dlc: 8,
        pad: false,
    };
    let mut nodes = sim::bus(2, 4096);
    let mut master = nodes.pop().unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let server = CanServer::start(
        Box::new(nodes.pop().unwrap()),
        t,
        slave,
        mem,
        Some(fr),
        None,
        stop.clone(),
    )
    .unwrap();
    // The next frame the slave sends (bounded by a count of polls).
    let next = |master: &mut sim::SimNode| {
        for _ in 0..200_000 {
            if let Some(f) = master.try_recv().unwrap() {
                assert_eq!((f.raw_id(), f.is_extended()), (0x1F00_0001, true));
                return f.data().to_vec();
            }
            std::thread::sleep(Duration::from_micros(50));
        }
        panic!("no answer from the slave");
    };
    let ask = |master: &mut sim::SimNode, id: u32, p: &[u8]| {
        master.send(&Frame::new(id, false, p).unwrap()).unwrap();
        next(master)
    };
    assert_eq!(
        ask(&mut master, 0x7F0, &[0xFF, 0]),
        [0xFF, 0x05, 0x80, 8, 8, 0, 1, 1],
        "CONNECT: MAX_CTO 8, MAX_DTO 8"
    );
    assert_eq!(
        ask(&mut master, 0x7F2, &[0xF2, 0xFF, b'X', b'C', b'P', 0]),
        [0xFF, b'X', b'C', b'P', 0xF0, 0x07, 0, 0],
        "GET_SLAVE_ID names the master's ID"
    );
    // A tunable in two DOWNLOADs: 6 bytes, then 2.
    let (ti, built, _) = design_load();
    let new = built + 1234.5;
    let a = tunable_addr(ti).to_le_bytes();
    let v = new.to_le_bytes();
    assert_eq!(
        ask(&mut master, 0x7F0, &[0xF6, 0, 0, 0, a[0], a[1], a[2], a[3]]),
        [0xFF]
    );
    let mut p = vec![0xF0, 6];
    p.extend_from_slice(&v[..6]);
    assert_eq!(ask(&mut master, 0x7F0, &p), [0xFF]);
    assert!(tunes.try_recv().is_err(), "half a float64 is no value yet");
    assert_eq!(ask(&mut master, 0x7F0, &[0xF0, 2, v[6], v[7]]), [0xFF]);
    let r = tunes.try_recv().expect("the whole value reached the loop");
    assert_eq!((r.index, r.value), (ti, new));
    // DAQ: three ODTs on the 1 kHz event is 3000 frames/s, past the budget of 1000.
    let out = Region::Outputs.address(0).unwrap().to_le_bytes();
    for p in [
        &[0xD5, 0, 1, 0][..],
        &[0xD4, 0, 0, 0, 3],
        &[0xD3, 0, 0, 0, 0, 1],
        &[0xD3, 0, 0, 0, 1, 1],
        &[0xD3, 0, 0, 0, 2, 1],
        &[0xE2, 0, 0, 0, 0, 0],
        &[0xE1, 0xFF, 3, 0, out[0], out[1], out[2], out[3]],
        &[0xE0, 0x10, 0, 0, 0, 0, 1, 0],
    ] {
        assert_eq!(ask(&mut master, 0x7F0, p), [0xFF], "{p:02X?}");
    }
    assert_eq!(
        ask(&mut master, 0x7F0, &[0xDE, 1, 0, 0]),
        [0xFE, 0x2A],
        "past the bus budget: ERR_DAQ_CONFIG"
    );
    // Prescaler 3: 1000 frames/s, within it.
    assert_eq!(
        ask(&mut master, 0x7F0, &[0xE0, 0x10, 0, 0, 0, 0, 3, 0]),
        [0xFF]
    );
    assert_eq!(ask(&mut master, 0x7F0, &[0xDE, 1, 0, 0]), [0xFF, 0]);
    // Samples as the loop writes them, until the slave has armed the feed and sent DTOs.
    let mut outputs = vec![0.0; layout.outputs];
    let mut dto = None;
    for c in 0..200_000u64 {
        outputs[0] = c as f64;
        fw.push(c, c * 1_000_000, &[0.0; 64], &outputs, &[0.0; 15]);
        if let Some(f) = master.try_recv().unwrap() {
            dto = Some(f.data().to_vec());
            break;
        }
        std::thread::sleep(Duration::from_micros(50));
    }
    let d = dto.expect("a DTO");
    assert_eq!(
        d.len(),
        8,
        "PID, a 4-byte timestamp and 3 bytes: one classic frame"
    );
    assert_eq!(d[0], 0, "ODT 0 of list 0");
    let ts = u32::from_le_bytes([d[1], d[2], d[3], d[4]]);
    // The timestamp is the sample's deadline in µs; the data its first output's first bytes.
    assert_eq!(ts % 1000, 0, "{ts}");
    let cycle = u64::from(ts) / 1000;
    assert_eq!(d[5..8], (cycle as f64).to_le_bytes()[..3]);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let (slave, stats) = server.join().unwrap();
    assert!(slave.daq().load_refusals == 1 && stats.dropped == 0);
}

/// An XCP ID that is a DBC message's: refused where the map is built, naming both.
#[test]
fn an_xcp_can_id_of_a_dbc_message_is_refused() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("xcp_can_collide");
    let p = common::hil_config_with(
        &dir,
        "hil.toml",
        "[xcp.can]\nmaster_id = 0x7F0\nslave_id = 0x200",
    );
    let hil = leafhil::config::hil::load(&p).unwrap();
    let model = leafhil::config::load(&hil.model_path).unwrap().into_model();
    let Err(e) = hil.emulator_map(model.as_ref(), model.step_ns()) else {
        panic!("the map bound an XCP ID of a DBC message");
    };
    let e = e.to_string();
    let text = std::fs::read_to_string(&p).unwrap();
    let line = text
        .lines()
        .position(|l| l.starts_with("slave_id"))
        .unwrap()
        + 1;
    assert!(e.contains(&format!("hil.toml:{line}")), "{e}");
    assert!(
        e.contains("xcp.can.slave_id") && e.contains("0x200") && e.contains("EMU_FORCE"),
        "{e}"
    );
}

/// `dbc check` counts XCP on CAN's DAQ budget on the rig's bus, and a budget that would push
/// the bus past its limit fails the check with the figure; on a bus of its own (`iface`) it
/// is not counted. The loop's map takes XCP's frames as another protocol's, not as unknown
/// IDs.
#[test]
fn dbc_check_counts_the_xcp_daq_budget_and_the_map_knows_xcps_ids() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("xcp_can_load");
    // The shipped set-up takes 51.5 % of 500 kbit/s: at 1 Mbit/s there is room for XCP.
    let with = |name: &str, xcp: &str| {
        let p = common::hil_config_with(&dir, name, &format!("[xcp.can]\n{xcp}"));
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::write(&p, text.replace("bitrate = 500000", "bitrate = 1000000")).unwrap();
        common::leafhil(&["dbc", "check", "--json", "--config", p.to_str().unwrap()])
    };
    let ids = "master_id = 0x7F0\nslave_id = 0x7F1";
    let (ok, out, err) = with("own.toml", &format!("{ids}\niface = \"can1\""));
    assert!(ok, "{err}");
    let own: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(
        own["xcp_daq"].is_null(),
        "a bus of its own is not the rig's"
    );
    let base_load = own["bus_load_percent"].as_f64().unwrap();
    let (ok, out, err) = with("hil_1000.toml", &format!("{ids}\ndaq_frames_per_s = 1000"));
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    // 1000 frames/s of 8 bytes on an 11-bit ID: 135 worst-case bits each, at 1 Mbit/s.
    let xcp = v["xcp_daq"]["load_percent"].as_f64().unwrap();
    assert!((xcp - 100.0 * 1000.0 * 135.0 / 1e6).abs() < 1e-9, "{xcp}");
    let total = v["bus_load_percent"].as_f64().unwrap();
    assert!(
        (total - base_load - xcp).abs() < 1e-9,
        "{total} {base_load} {xcp}"
    );
    let (ok, _, err) = with("hil_3000.toml", &format!("{ids}\ndaq_frames_per_s = 3000"));
    assert!(
        !ok,
        "3000 DAQ frames/s beside the rig's frames must not fit 55 %"
    );
    assert!(
        err.contains("bus load") && err.contains("exceeds 55 %"),
        "{err}"
    );
    // The loop's map: XCP's frames are another protocol's.
    let p = dir.join("hil_1000.toml");
    let hil = leafhil::config::hil::load(&p).unwrap();
    let model = leafhil::config::load(&hil.model_path).unwrap().into_model();
    let mut map = hil.emulator_map(model.as_ref(), model.step_ns()).unwrap();
    let mut inputs = model.default_inputs();
    let f = leafhil::can::Frame::new(0x7F1, false, &[0; 8]).unwrap();
    assert!(matches!(
        map.on_frame(&f, 0, &mut inputs),
        leafhil::can::map::RxOutcome::Foreign
    ));
    let f = leafhil::can::Frame::new(0x7F3, false, &[0; 8]).unwrap();
    assert!(matches!(
        map.on_frame(&f, 0, &mut inputs),
        leafhil::can::map::RxOutcome::Unknown
    ));
}
