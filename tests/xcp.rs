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
        let mut d = (p.len() as u16).to_le_bytes().to_vec();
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
    python_json(&a)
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
    // GET_ID type 4: the A2L itself by upload, the same text `leafhil a2l` writes.
    let (ok, a2l, err) = common::leafhil(&["a2l"]);
    assert!(ok, "{err}");
    assert_eq!(v["a2l_text"].as_str(), Some(a2l.as_str()));
}

/// The shipped HIL config with an `[xcp]` table of `xcp` lines, written under `name`.
#[cfg(feature = "pyxcp")]
fn hil_with(name: &str, xcp: &str) -> std::path::PathBuf {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    std::fs::create_dir_all(&dir).unwrap();
    let root = std::env::current_dir().unwrap();
    let text = std::fs::read_to_string("config/hil.toml")
        .unwrap()
        .replace(
            "model = \"rig_spring.toml\"",
            &format!("model = {:?}", root.join("config/rig_spring.toml")),
        )
        .replace(
            "dbc = \"../dbc/leafhil.dbc\"",
            &format!("dbc = {:?}", root.join("dbc/leafhil.dbc")),
        )
        .replace("[watchdog]", &format!("[xcp]\n{xcp}\n\n[watchdog]"));
    assert!(text.contains("[xcp]"));
    let hil = dir.join("hil.toml");
    std::fs::write(&hil, text).unwrap();
    hil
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
    let out = Command::new("a2ltool")
        .args(["--check", file.to_str().unwrap()])
        .output()
        .expect("a2ltool (pip install a2ltool)");
    let said =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && said.contains("No problems found"),
        "{said}"
    );
    let v = python_json(&["tools/a2l_check.py", file.to_str().unwrap()]);
    let m = common::model();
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

/// `loop.csv` of a record: each row's `t_ns`, `cycle` and its input and output columns as
/// IEEE 754 bits, in port order.
#[cfg(feature = "pyxcp")]
fn loop_rows(dir: &std::path::Path) -> Vec<(u64, u64, Vec<u64>)> {
    let text = std::fs::read_to_string(dir.join("loop.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let ports: Vec<usize> = (0..head.len())
        .filter(|&i| head[i].starts_with("in:") || head[i].starts_with("out:"))
        .collect();
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let bits = ports
                .iter()
                .map(|&i| f[i].parse::<f64>().unwrap().to_bits())
                .collect();
            (f[1].parse().unwrap(), f[0].parse().unwrap(), bits)
        })
        .collect()
}

/// `tools/xcp_daq.py` for 2 s against a run recording into `dir/rec` (with `args` and the
/// key of `secret`); what it wrote.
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
    let a = [
        run.port.to_string(),
        m.inputs().len().to_string(),
        m.outputs().len().to_string(),
        runtime_index("cycle").to_string(),
        "2".to_string(),
        json.to_str().unwrap().to_string(),
    ];
    let mut py = vec!["tools/xcp_daq.py"];
    py.extend(a.iter().map(String::as_str));
    py.extend(secret);
    python_json(&py);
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
    let rows = loop_rows(&dir.join("rec"));
    let by_t: std::collections::HashMap<u64, usize> =
        rows.iter().enumerate().map(|(i, r)| (r.0, i)).collect();
    let t0 = v["first_raw_us"].as_u64().unwrap() * 1000;
    let samples = v["ports"].as_array().unwrap();
    assert!(samples.len() > 100, "{} samples", samples.len());
    let mut at = Vec::new();
    for s in samples {
        let t = t0 + s[0].as_u64().unwrap();
        let i = *by_t
            .get(&t)
            .unwrap_or_else(|| panic!("no loop.csv row at t_ns {t}"));
        let bits: Vec<u64> = s[1]
            .as_array()
            .unwrap()
            .iter()
            .map(|b| b.as_u64().unwrap())
            .collect();
        assert_eq!(bits, rows[i].2, "the sample at t_ns {t}");
        at.push(i);
    }
    let (first, last) = (at[0], *at.last().unwrap());
    assert_eq!(
        at,
        (first..=last).collect::<Vec<_>>(),
        "every cycle from the first sample to the last, once, in order"
    );
    // The decimated list: the loop's cycle counter (mod 65536) in steps of ten.
    let dec: Vec<u64> = v["decimated"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| f64::from_bits(s[1].as_u64().unwrap()) as u64)
        .collect();
    assert!(
        dec.len() >= samples.len() / 10 - 2,
        "{} of {}",
        dec.len(),
        samples.len()
    );
    assert!(dec[0].is_multiple_of(10), "{dec:?}");
    assert!(
        dec.windows(2).all(|w| (w[1] + 65536 - w[0]) % 65536 == 10),
        "{dec:?}"
    );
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
