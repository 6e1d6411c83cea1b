//! The operator's console over HTTP (issue 11, the live view): a real TCP client against
//! `leafhil run --ui 127.0.0.1:0` with its in-process rig — the snapshot, the event stream,
//! the control endpoints' refusals. Waiting is bounded by counts of attempts and reads, never
//! by timed assertions.

use crate::common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::Duration;

struct Ui {
    child: common::ChildGuard,
    addr: String,
    token: Option<String>,
}

impl Drop for Ui {
    fn drop(&mut self) {
        self.child
            .interrupt_or_kill(std::time::Duration::from_secs(10));
    }
}

/// `leafhil run --rig sine --ui 127.0.0.1:0 …`, returned once it printed its console line.
fn start(extra: &[&str]) -> Ui {
    let (child, line) = common::spawn_until_line(
        Command::new(env!("CARGO_BIN_EXE_leafhil"))
            .args([
                "run",
                "--rig",
                "sine",
                "--no-rt",
                "--quiet",
                "--duration",
                "120",
                "--ui",
                "127.0.0.1:0",
            ])
            .args(extra)
            .stdout(Stdio::null()),
        "leafhil ui:",
        5,
    );
    assert!(line.starts_with("leafhil ui: http://127.0.0.1:"), "{line}");
    let addr = line["leafhil ui: http://".len()..]
        .split('/')
        .next()
        .unwrap()
        .to_string();
    let token = line
        .split("control token: ")
        .nth(1)
        .and_then(|t| t.split(';').next())
        .map(|t| t.trim().to_string());
    Ui { child, addr, token }
}

/// One HTTP/1.1 request: (status, body).
fn http(
    addr: &str,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &str,
) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let mut req = format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n");
    for (k, v) in headers {
        req += &format!("{k}: {v}\r\n");
    }
    req += &format!("Content-Length: {}\r\n\r\n{body}", body.len());
    s.write_all(req.as_bytes()).unwrap();
    let mut resp = String::new();
    s.read_to_string(&mut resp).unwrap();
    let status = resp[9..12].parse().unwrap();
    let body = resp.split_once("\r\n\r\n").map_or("", |x| x.1);
    // tiny_http answers small bodies with a length; a chunked one is not expected here.
    (status, body.to_string())
}

fn snapshot(ui: &Ui) -> serde_json::Value {
    let (st, body) = http(&ui.addr, "GET", "/api/snapshot", &[], "");
    assert_eq!(st, 200, "{body}");
    serde_json::from_str(&body).unwrap()
}

/// The snapshot names every port with its unit and last value; the loop reaches RUN with the
/// rig; the vertical force moves between snapshots (the rig drives a sine).
#[test]
fn the_snapshot_shows_state_ports_watchdogs_and_latency() {
    let ui = start(&[]);
    let mut s = snapshot(&ui);
    for _ in 0..200 {
        if s["state"] == "RUN" && s["cycle"].as_u64().unwrap() > 300 {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
        s = snapshot(&ui);
    }
    assert_eq!(s["state"], "RUN", "{s}");
    assert_eq!(s["fault_reason"], "-");
    let out = s["outputs"].as_array().unwrap();
    let fz = out.iter().find(|p| p["name"] == "z.fz_n").unwrap();
    assert_eq!(fz["unit"], "N");
    assert!(
        s["inputs"]
            .as_array()
            .unwrap()
            .iter()
            .any(|p| p["name"] == "z.z_mm" && p["unit"] == "mm")
    );
    assert_eq!(s["watchdogs"]["RIG_CMD_A"]["expired"], false, "{s}");
    assert!(s["counters"]["cycles"].as_u64().unwrap() > 0);
    let hist: u64 = s["latency_histogram"]["counts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_u64().unwrap())
        .sum::<u64>()
        + s["latency_histogram"]["at_or_over_1ms"].as_u64().unwrap();
    assert!(
        hist >= s["cycle"].as_u64().unwrap(),
        "every cycle in the histogram"
    );
    assert_eq!(s["snapshot_hz"], 50.0);
    // The force moves: a later snapshot, another value.
    let f0 = fz["value"].as_f64().unwrap();
    let mut moved = false;
    for _ in 0..100 {
        std::thread::sleep(Duration::from_millis(30));
        let s2 = snapshot(&ui);
        let f1 = s2["outputs"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == "z.fz_n")
            .unwrap()["value"]
            .as_f64()
            .unwrap();
        if (f1 - f0).abs() > 10.0 {
            moved = true;
            break;
        }
    }
    assert!(moved, "the vertical force follows the rig's sine");
    let (st, page) = http(&ui.addr, "GET", "/", &[], "");
    assert_eq!(st, 200);
    assert!(page.contains("<canvas id=\"chart\"") && page.contains("/api/stream"));
    assert!(
        !page.contains("http://") && !page.contains("https://"),
        "no CDN: self-contained"
    );
}

/// The stream: one event per snapshot, cycles rising by the decimation (20 at 1 kHz), with
/// every output by index and a count of what it missed.
#[test]
fn the_stream_sends_snapshots_as_server_sent_events() {
    let ui = start(&[]);
    let mut s = TcpStream::connect(&ui.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    write!(s, "GET /api/stream HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    let mut r = BufReader::new(s);
    let mut line = String::new();
    r.read_line(&mut line).unwrap();
    assert!(line.starts_with("HTTP/1.1 200"), "{line}");
    let mut events = Vec::new();
    while events.len() < 20 {
        line.clear();
        assert!(r.read_line(&mut line).unwrap() > 0, "stream ended");
        if let Some(d) = line.strip_prefix("data: ") {
            events.push(serde_json::from_str::<serde_json::Value>(d).unwrap());
        } else if line.starts_with("Content-Type") {
            assert!(line.contains("text/event-stream"), "{line}");
        }
    }
    let outputs = snapshot(&ui)["outputs"].as_array().unwrap().len();
    for w in events.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        assert!(b["seq"].as_u64() > a["seq"].as_u64());
        let step = b["cycle"].as_u64().unwrap() - a["cycle"].as_u64().unwrap();
        assert_eq!(step % 20, 0, "snapshots every 20 cycles: {a} {b}");
        assert_eq!(b["o"].as_array().unwrap().len(), outputs);
        let missed = b["missed"].as_u64().unwrap();
        assert_eq!(
            missed - a["missed"].as_u64().unwrap(),
            b["seq"].as_u64().unwrap() - a["seq"].as_u64().unwrap() - 1,
            "what it skipped it counts"
        );
    }
}

/// The vertical force at zero deflection: a least-squares line Fz = a + k·z through 40
/// snapshots (whatever phase of the rig's sine they fall on), its intercept a.
fn force_at_zero(ui: &Ui) -> f64 {
    let (mut n, mut sz, mut sf, mut szz, mut szf) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let pick = |list: &serde_json::Value, name: &str| {
        list.as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == name)
            .unwrap()["value"]
            .as_f64()
            .unwrap()
    };
    for _ in 0..40 {
        let s = snapshot(ui);
        let (z, f) = (pick(&s["outputs"], "z.z_mm"), pick(&s["outputs"], "z.fz_n"));
        n += 1.0;
        sz += z;
        sf += f;
        szz += z * z;
        szf += z * f;
        std::thread::sleep(Duration::from_millis(17));
    }
    let k = (n * szf - sz * sf) / (n * szz - sz * sz);
    (sf - k * sz) / n
}

/// Control: without the token 401; with it a change within range is accepted (202), applied
/// at a cycle boundary (the applied counter), and moves the published force — the design load
/// up 10 kN raises the force at zero deflection by about that; out of range 400, unknown 404,
/// faults 501 (not built); read-only 403. Refusals change nothing.
#[test]
fn control_needs_the_token_and_a_change_reaches_the_force() {
    let ui = start(&[]);
    let token = ui.token.clone().expect("a token is printed");
    assert_eq!(token.len(), 32);
    for _ in 0..200 {
        if snapshot(&ui)["state"] == "RUN" {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let set = |body: &str, auth: Option<&str>| {
        let h = auth.map(|a| ("Authorization", a));
        http(&ui.addr, "POST", "/api/params", h.as_slice(), body)
    };
    let change = "{\"name\":\"design_load_n\",\"value\":60000}";
    let (st, body) = set(change, None);
    assert_eq!(st, 401, "{body}");
    assert!(body.contains("token"), "{body}");
    let (st, _) = set(change, Some("Bearer 00000000000000000000000000000000"));
    assert_eq!(st, 401);
    let bearer = format!("Bearer {token}");
    let (st, body) = set("{}", Some(&bearer));
    assert_eq!(st, 400, "{body}");
    let (st, body) = set("{\"name\":\"design_load_n\",\"value\":1e9}", Some(&bearer));
    assert_eq!(st, 400, "{body}");
    assert!(body.contains("must be within 0…500000 N"), "{body}");
    let (st, body) = set("{\"name\":\"nothing\",\"value\":1}", Some(&bearer));
    assert_eq!(st, 404, "{body}");
    assert!(body.contains("friction.coulomb_scale"), "{body}");
    let s = snapshot(&ui);
    assert_eq!(
        s["counters"]["tunes_applied"], 0,
        "refusals changed nothing"
    );
    let p = s["params"].as_array().unwrap();
    assert!(
        p.iter()
            .any(|p| p["name"] == "design_load_n" && p["value"] == 50000.0),
        "{s}"
    );
    let before = force_at_zero(&ui);
    let (st, body) = set(change, Some(&bearer));
    assert_eq!(st, 202, "{body}");
    for _ in 0..100 {
        if snapshot(&ui)["counters"]["tunes_applied"] == 1 {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let s = snapshot(&ui);
    assert_eq!(s["counters"]["tunes_applied"], 1, "{s}");
    assert!(
        s["params"]
            .as_array()
            .unwrap()
            .iter()
            .any(|p| p["name"] == "design_load_n" && p["value"] == 60000.0)
    );
    let after = force_at_zero(&ui);
    eprintln!("force at z = 0: {before:.0} → {after:.0} N");
    assert!(
        (after - before - 10_000.0).abs() < 2_500.0,
        "force at z = 0: {before} → {after} N"
    );
    // Faults: a bad request says why; a forced FAULT shows in the state with its reason and
    // ends with its window.
    let auth = [("Authorization", bearer.as_str())];
    let fault =
        |body: &str, auth: &[(&str, &str)]| http(&ui.addr, "POST", "/api/faults", auth, body);
    let (st, body) = fault("{}", &auth);
    assert_eq!(st, 400, "{body}");
    let (st, body) = fault("{\"kind\":\"drop\",\"message\":\"NOPE\"}", &auth);
    assert_eq!(st, 404, "{body}");
    assert!(body.contains("EMU_FORCE"), "{body}");
    let (st, body) = fault("{\"kind\":\"melt\"}", &auth);
    assert_eq!(st, 400, "{body}");
    assert!(body.contains("no fault kind `melt`"), "{body}");
    let (st, body) = fault("{\"kind\":\"force_fault\"}", &[]);
    assert_eq!(st, 401, "{body}");
    let (st, body) = fault("{\"kind\":\"force_fault\",\"duration_s\":0.3}", &auth);
    assert_eq!(st, 202, "{body}");
    let mut seen = None;
    for _ in 0..200 {
        let s = snapshot(&ui);
        if s["state"] == "FAULT" {
            seen = Some(s);
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let s = seen.expect("the forced FAULT shows");
    assert_eq!(s["fault_reason"], "injected", "{s}");
    let mut back = false;
    for _ in 0..300 {
        if snapshot(&ui)["state"] == "RUN" {
            back = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(back, "the window ends, the loop runs again");
    let (st, _) = http(&ui.addr, "GET", "/api/nothing", &[], "");
    assert_eq!(st, 404);
    let (st, _) = http(&ui.addr, "DELETE", "/api/params", &[], "");
    assert_eq!(st, 405);
    // The command line's way in: `leafhil tune`.
    let tune =
        |change: &str| common::leafhil(&["tune", &ui.addr, change, "--token", token.as_str()]);
    let (ok, said, err) = tune("friction.coulomb_scale=2");
    assert!(ok, "{err}");
    assert!(said.contains("friction.coulomb_scale: 1.0 → 2.0"), "{said}");
    let (ok, _, err) = tune("friction.coulomb_scale=20");
    assert!(!ok);
    assert!(err.contains("must be within 0…10"), "{err}");
    let (ok, said, err) = common::leafhil(&[
        "inject",
        &ui.addr,
        "corrupt_crc",
        "--message",
        "EMU_AUX",
        "--for-s",
        "0.1",
        "--token",
        token.as_str(),
    ]);
    assert!(!ok, "{said}");
    assert!(err.contains("EMU_AUX carries no CRC"), "{err}");
    let (ok, said, err) = common::leafhil(&[
        "inject",
        &ui.addr,
        "drop",
        "--message",
        "EMU_AUX",
        "--for-s",
        "0.05",
        "--token",
        token.as_str(),
    ]);
    assert!(ok, "{err}");
    assert!(said.contains("drop on EMU_AUX: injected"), "{said}");
    // A geometry change: the rig spring with a thicker third leaf, rebuilt by the server and
    // taken by the loop; a bogie (other ports) and broken text refused.
    let text = std::fs::read_to_string("config/rig_spring.toml").unwrap();
    let stiffer = text.replace(
        "thickness_mm = 15, length_mm = 620",
        "thickness_mm = 17, length_mm = 620",
    );
    let model = |body: &str| http(&ui.addr, "POST", "/api/model", &auth, body);
    let (st, body) = model(&stiffer);
    assert_eq!(st, 202, "{body}");
    let bogie = std::fs::read_to_string("config/bogie_multi_leaf_12.toml").unwrap();
    let (st, body) = model(&bogie);
    assert_eq!(st, 409, "{body}");
    assert!(body.contains("ports"), "{body}");
    let (st, body) = model("kind = \"spring\"\n[spring]\nelements = 0\n");
    assert_eq!(st, 400, "{body}");
    let mut swapped = false;
    for _ in 0..100 {
        if snapshot(&ui)["counters"]["model_swaps"] == 1 {
            swapped = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(swapped, "the loop took the rebuilt model");
    drop(ui);
    let ro = start(&["--ui-readonly"]);
    assert!(ro.token.is_none(), "no token in read-only mode");
    let (st, body) = http(&ro.addr, "POST", "/api/params", &[], change);
    assert_eq!(st, 403, "{body}");
    assert!(body.contains("read-only"), "{body}");
}

/// The rig side's console needs a real-time rig: with `sim` it is refused, saying why.
#[test]
fn a_rig_console_needs_a_real_time_replay() {
    let (ok, _, err) =
        common::leafhil(&["replay", "config/loadcases/K1.toml", "--ui", "127.0.0.1:0"]);
    assert!(!ok);
    assert!(err.contains("--ui watches a real-time rig"), "{err}");
}

/// A console on a wider address than this machine says so.
#[test]
fn a_non_loopback_console_is_warned_about() {
    let out = common::output_within(Command::new(env!("CARGO_BIN_EXE_leafhil")).args([
        "run",
        "--no-rt",
        "--quiet",
        "--duration",
        "0.3",
        "--ui",
        "0.0.0.0:0",
    ]));
    let err = out.stderr;
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("warning: the console listens on 0.0.0.0:"),
        "{err}"
    );
}
