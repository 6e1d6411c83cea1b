//! The operator's console over HTTP (issue 11, the live view): a real TCP client against
//! `leafhil run --ui 127.0.0.1:0` with its in-process rig — the snapshot, the event stream,
//! the control endpoints' refusals. Waiting is bounded by counts of attempts and reads, never
//! by timed assertions.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

struct Ui {
    child: Child,
    addr: String,
    token: Option<String>,
}

impl Drop for Ui {
    fn drop(&mut self) {
        // SAFETY: signalling our own child process by its PID.
        unsafe {
            libc::kill(self.child.id() as i32, libc::SIGINT);
        }
        let _ = self.child.wait();
    }
}

/// `leafhil run --rig sine --ui 127.0.0.1:0 …`, returned once it printed its console line.
fn start(extra: &[&str]) -> Ui {
    let mut child = Command::new(env!("CARGO_BIN_EXE_leafhil"))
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
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    for _ in 0..5 {
        line.clear();
        err.read_line(&mut line).unwrap();
        if line.starts_with("leafhil ui:") {
            break;
        }
    }
    assert!(line.starts_with("leafhil ui: http://127.0.0.1:"), "{line}");
    std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
    });
    let addr = line["leafhil ui: http://".len()..]
        .split('/')
        .next()
        .unwrap()
        .to_string();
    let token = line
        .split("control token: ")
        .nth(1)
        .map(|t| t.trim().trim_end_matches(')').to_string());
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

/// Control endpoints: without the token 401, with it 501 (tuning and faults are not built
/// yet, and say so), read-only 403; unknown paths 404 — all JSON, none changing the run.
#[test]
fn control_needs_the_token_and_read_only_has_none() {
    let ui = start(&[]);
    let token = ui.token.clone().expect("a token is printed");
    assert_eq!(token.len(), 32);
    let (st, body) = http(
        &ui.addr,
        "POST",
        "/api/params",
        &[],
        "{\"name\":\"x\",\"value\":1}",
    );
    assert_eq!(st, 401, "{body}");
    assert!(body.contains("token"), "{body}");
    let wrong = "Bearer 00000000000000000000000000000000";
    let (st, _) = http(
        &ui.addr,
        "POST",
        "/api/faults",
        &[("Authorization", wrong)],
        "{}",
    );
    assert_eq!(st, 401);
    let bearer = format!("Bearer {token}");
    let (st, body) = http(
        &ui.addr,
        "POST",
        "/api/params",
        &[("Authorization", &bearer)],
        "{}",
    );
    assert_eq!(st, 501, "{body}");
    assert!(body.contains("nothing was changed"), "{body}");
    let (st, _) = http(&ui.addr, "GET", "/api/nothing", &[], "");
    assert_eq!(st, 404);
    let (st, _) = http(&ui.addr, "DELETE", "/api/params", &[], "");
    assert_eq!(st, 405);
    assert_eq!(snapshot(&ui)["counters"]["model_faults"], 0);
    drop(ui);
    let ro = start(&["--ui-readonly"]);
    assert!(ro.token.is_none(), "no token in read-only mode");
    let (st, body) = http(&ro.addr, "POST", "/api/faults", &[], "{}");
    assert_eq!(st, 403, "{body}");
    assert!(body.contains("read-only"), "{body}");
}

/// A console on a wider address than this machine says so.
#[test]
fn a_non_loopback_console_is_warned_about() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_leafhil"))
        .args([
            "run",
            "--no-rt",
            "--quiet",
            "--duration",
            "0.3",
            "--ui",
            "0.0.0.0:0",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(child.wait().unwrap().success(), "{err}");
    assert!(
        err.contains("warning: the console listens on 0.0.0.0:"),
        "{err}"
    );
}
