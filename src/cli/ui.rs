//! `leafhil run --ui [ADDR]`: the operator's console — a page and a small JSON API served
//! beside the loop.
//!
//! Owns HTTP and JSON only. The loop hands snapshots out through the wait-free tap
//! ([`leafhil::rt::tap`]); this server takes the newest under its own lock (the loop never
//! sees it), on threads kept off the loop's CPU. Nothing here can slow the loop: a slow page
//! only misses snapshots, and each stream counts what it missed.
//!
//! API: `GET /` (the page, self-contained), `GET /api/snapshot` (state, reason, counters, every
//! port by name with unit and last value, the watchdogs, the wake-latency histogram),
//! `GET /api/stream` (server-sent events, one per snapshot), `POST /api/params` and
//! `POST /api/faults` (the control endpoints: token required, refused in read-only mode).

use std::io::Write;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context;
use leafhil::rt::fault::{FaultCommand, FaultRequest};
use leafhil::rt::requests::{TuneRequest, WHO};
use leafhil::rt::tap::{LATENCY_BINS, Snapshot, TapReader};
use serde_json::{Value, json};

/// The page: HTML, CSS and plain-canvas charts in one file, no CDN (a bench PC may have no
/// network).
const PAGE: &str = include_str!("ui.html");

/// Streams served at once; more get 503.
const MAX_STREAMS: usize = 8;
/// How often a stream looks for a new snapshot.
const STREAM_POLL: Duration = Duration::from_millis(10);

/// What the page needs to know once: names, units, the set-up.
pub struct UiMeta {
    pub model: String,
    pub iface: String,
    pub period_ns: u64,
    pub every: u64,
    pub inputs: Vec<(String, String)>,
    pub outputs: Vec<(String, String)>,
    pub runtime: Vec<String>,
    pub rx_names: Vec<String>,
    pub bus_load_percent: f64,
    /// The model's tunables as built (their values then).
    pub tunables: Vec<leafhil::model::Tunable>,
    /// The emulator's sent messages in send order, with their signals' names (what a fault
    /// can act on).
    pub tx_messages: Vec<leafhil::can::map::TxMessage>,
    /// The run's record folder, where a rebuilt model's config is kept for `verify`.
    pub record_dir: Option<std::path::PathBuf>,
}

impl UiMeta {
    /// The model's ports and tunables under `label`, the bus load of `map` at the HIL
    /// config's bitrates; the runtime, watchdog, fault and record fields empty until set.
    pub fn of(
        label: String,
        model: &dyn leafhil::model::Model,
        map: &leafhil::can::map::CanMap,
        hil: &leafhil::config::hil::HilConfig,
        every: u64,
    ) -> Self {
        let period_ns = model.step_ns();
        let ports = |ps: &[leafhil::model::Port]| -> Vec<(String, String)> {
            ps.iter()
                .map(|p| (p.name.clone(), p.unit.to_string()))
                .collect()
        };
        Self {
            model: label,
            iface: String::new(),
            period_ns,
            every,
            inputs: ports(model.inputs()),
            outputs: ports(model.outputs()),
            runtime: Vec::new(),
            rx_names: Vec::new(),
            bus_load_percent: 100.0
                * map.bus_load(
                    period_ns,
                    f64::from(hil.spec.bitrate),
                    hil.spec.data_bitrate.map(f64::from),
                ),
            tunables: model.tunables(),
            tx_messages: Vec::new(),
            record_dir: None,
        }
    }
}

/// The model hand-over: rebuilt models in, replaced ones back out (dropped here).
pub struct Swaps {
    pub tx: crossbeam_channel::Sender<leafhil::rt::requests::ModelSwap>,
    pub retired: crossbeam_channel::Receiver<Box<dyn leafhil::model::Model>>,
}

pub struct Console {
    pub addr: SocketAddr,
    pub token: String,
    handle: std::thread::JoinHandle<()>,
}

struct Shared {
    reader: Mutex<TapReader>,
    meta: UiMeta,
    /// Changes into the loop, and the values as last accepted (the loop applies them at
    /// its next cycle boundary; `counters.tunes_applied` counts them in).
    tunes: crossbeam_channel::Sender<TuneRequest>,
    values: Mutex<Vec<f64>>,
    accepted: AtomicUsize,
    faults: crossbeam_channel::Sender<FaultCommand>,
    swaps: Swaps,
    /// The next rebuilt model's id (`model_<id>.toml` in the record).
    next_model: AtomicUsize,
    token: String,
    readonly: bool,
    streams: AtomicUsize,
    stop: Arc<AtomicBool>,
}

/// A token for the control endpoints: 128 bits from the kernel.
fn new_token() -> anyhow::Result<String> {
    let mut b = [0u8; 16];
    std::io::Read::read_exact(&mut std::fs::File::open("/dev/urandom")?, &mut b)?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}

/// Whether `addr` only listens on this machine.
pub fn is_loopback(addr: &SocketAddr) -> bool {
    addr.ip().is_loopback()
}

/// Starts the server on `addr` (`127.0.0.1:8080`, `0.0.0.0:9000`, port 0 for any).
#[allow(clippy::too_many_arguments)]
pub fn start(
    addr: &str,
    reader: TapReader,
    tunes: crossbeam_channel::Sender<TuneRequest>,
    faults: crossbeam_channel::Sender<FaultCommand>,
    swaps: Swaps,
    meta: UiMeta,
    readonly: bool,
    loop_cpu: Option<usize>,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<Console> {
    let server = tiny_http::Server::http(addr)
        .map_err(|e| anyhow::anyhow!("--ui {addr}: cannot listen: {e}"))?;
    let addr = server
        .server_addr()
        .to_ip()
        .context("the console listens on an IP address")?;
    let token = new_token().context("making the console's token")?;
    let values = meta.tunables.iter().map(|t| t.value).collect();
    let shared = Arc::new(Shared {
        reader: Mutex::new(reader),
        tunes,
        values: Mutex::new(values),
        accepted: AtomicUsize::new(0),
        faults,
        swaps,
        next_model: AtomicUsize::new(1),
        meta,
        token: token.clone(),
        readonly,
        streams: AtomicUsize::new(0),
        stop,
    });
    let handle = std::thread::Builder::new()
        .name("leafhil-ui".into())
        .spawn(move || {
            if let Some(cpu) = loop_cpu {
                leafhil::rt::sched::keep_off(cpu);
            }
            while !shared.stop.load(Ordering::Relaxed) {
                // Models the loop let go are freed here, never on the loop's thread.
                while shared.swaps.retired.try_recv().is_ok() {}
                match server.recv_timeout(Duration::from_millis(100)) {
                    Ok(Some(req)) => route(&shared, req, loop_cpu),
                    Ok(None) => {}
                    Err(_) => break,
                }
            }
        })?;
    Ok(Console {
        addr,
        token,
        handle,
    })
}

impl Console {
    /// Waits for the server thread (it ends with the run's stop flag).
    pub fn join(self) {
        let _ = self.handle.join();
    }
}

fn respond(req: tiny_http::Request, code: u16, body: Value) {
    let h = tiny_http::Header::from_bytes("Content-Type", "application/json").ok();
    let mut r = tiny_http::Response::from_string(body.to_string()).with_status_code(code);
    if let Some(h) = h {
        r = r.with_header(h);
    }
    let _ = req.respond(r);
}

fn error(req: tiny_http::Request, code: u16, msg: &str) {
    respond(req, code, json!({ "error": msg }));
}

fn route(sh: &Arc<Shared>, req: tiny_http::Request, loop_cpu: Option<usize>) {
    let path = req.url().split('?').next().unwrap_or("").to_string();
    let method = req.method().clone();
    use tiny_http::Method::{Get, Post};
    match (method, path.as_str()) {
        (Get, "/") | (Get, "/index.html") => {
            let mut r = tiny_http::Response::from_string(PAGE);
            if let Ok(h) = tiny_http::Header::from_bytes("Content-Type", "text/html; charset=utf-8")
            {
                r = r.with_header(h);
            }
            let _ = req.respond(r);
        }
        (Get, "/api/snapshot") => {
            let mut body = {
                let mut r = sh.reader.lock().unwrap_or_else(|p| p.into_inner());
                snapshot_json(&sh.meta, r.latest())
            };
            let values = sh.values.lock().unwrap_or_else(|p| p.into_inner()).clone();
            body["params"] = sh
                .meta
                .tunables
                .iter()
                .zip(values)
                .map(|(t, v)| {
                    json!({ "name": t.name, "unit": t.unit, "min": t.min, "max": t.max,
                            "value": finite(v), "doc": t.doc })
                })
                .collect();
            body["params_accepted"] = sh.accepted.load(Ordering::Relaxed).into();
            respond(req, 200, body);
        }
        (Get, "/api/stream") => {
            if sh.streams.fetch_add(1, Ordering::SeqCst) >= MAX_STREAMS {
                sh.streams.fetch_sub(1, Ordering::SeqCst);
                return error(req, 503, "too many streams open");
            }
            let sh = sh.clone();
            let spawned = std::thread::Builder::new()
                .name("leafhil-ui-stream".into())
                .spawn(move || {
                    if let Some(cpu) = loop_cpu {
                        leafhil::rt::sched::keep_off(cpu);
                    }
                    stream(&sh, req);
                    sh.streams.fetch_sub(1, Ordering::SeqCst);
                });
            if spawned.is_err() {
                eprintln!("leafhil ui: could not start a stream thread");
            }
        }
        (Post, "/api/params") | (Post, "/api/faults") | (Post, "/api/model") => {
            control(sh, req, &path)
        }
        (Get, _) | (Post, _) => error(req, 404, &format!("no such endpoint: {path}")),
        (m, _) => error(req, 405, &format!("method {m} not allowed")),
    }
}

/// The control endpoints: refused read-only, refused without the token; `/api/params` takes
/// `{"name": …, "value": …}`, checks it against the tunable's range and hands it to the loop;
/// `/api/faults` a fault (see [`inject`]). A refused request changes nothing.
fn control(sh: &Shared, mut req: tiny_http::Request, path: &str) {
    if sh.readonly {
        return error(
            req,
            403,
            "read-only console (--ui-readonly): control is off",
        );
    }
    let bearer = format!("Bearer {}", sh.token);
    let ok = req.headers().iter().any(|h| {
        h.field.equiv("Authorization") && h.value.as_str() == bearer
            || h.field.equiv("X-Leafhil-Token") && h.value.as_str() == sh.token
    });
    if !ok {
        return error(
            req,
            401,
            "this endpoint needs the token leafhil run printed at start-up \
             (header `Authorization: Bearer TOKEN`)",
        );
    }
    let who = req
        .headers()
        .iter()
        .find(|h| h.field.equiv("X-Leafhil-Who"))
        .and_then(|h| WHO.iter().position(|w| *w == h.value.as_str()))
        .unwrap_or(0) as u8;
    let mut body = String::new();
    let limit = if path == "/api/model" { 1 << 20 } else { 4096 };
    if std::io::Read::read_to_string(&mut std::io::Read::take(req.as_reader(), limit), &mut body)
        .is_err()
    {
        return error(req, 400, "the body is not UTF-8 text");
    }
    if path == "/api/model" {
        return swap(sh, req, &body, who);
    }
    let parsed: Result<Value, _> = serde_json::from_str(&body);
    if path == "/api/faults" {
        return inject(sh, req, parsed.ok(), &body, who);
    }
    let (name, value) = match &parsed {
        Ok(v) => (v["name"].as_str(), v["value"].as_f64()),
        Err(_) => (None, None),
    };
    let (Some(name), Some(value)) = (name, value) else {
        return error(
            req,
            400,
            &format!("the body must be {{\"name\": \"…\", \"value\": number}}, not `{body}`"),
        );
    };
    let Some(index) = sh.meta.tunables.iter().position(|t| t.name == name) else {
        let names: Vec<&str> = sh.meta.tunables.iter().map(|t| t.name.as_str()).collect();
        return error(
            req,
            404,
            &format!("no tunable `{name}`; this model has: {}", names.join(", ")),
        );
    };
    let t = &sh.meta.tunables[index];
    if !(value.is_finite() && value >= t.min && value <= t.max) {
        return error(
            req,
            400,
            &format!(
                "`{name}` = {value}: must be within {}…{} {}",
                t.min, t.max, t.unit
            ),
        );
    }
    if sh
        .tunes
        .try_send(TuneRequest { index, value, who })
        .is_err()
    {
        return error(req, 503, "the loop has changes waiting: try again");
    }
    let old = {
        let mut v = sh.values.lock().unwrap_or_else(|p| p.into_inner());
        std::mem::replace(&mut v[index], value)
    };
    let n = sh.accepted.fetch_add(1, Ordering::SeqCst) + 1;
    respond(
        req,
        202,
        json!({ "name": name, "old": finite(old), "value": value, "unit": t.unit,
                "accepted": n, "applied": "at the loop's next cycle boundary (counters.tunes_applied)" }),
    );
}

/// `POST /api/model`: a model config (TOML, self-contained: an assembly's parts inline) built
/// here, off the loop; refused unless it has the running model's ports and step; kept in the
/// record as `model_<id>.toml`; taken by the loop at a cycle boundary.
fn swap(sh: &Shared, req: tiny_http::Request, text: &str, who: u8) {
    let model = match leafhil::config::parse(std::path::Path::new("posted model"), text) {
        Ok(b) => b.into_model(),
        Err(e) => return error(req, 400, &e.to_string()),
    };
    let names = |ps: &[leafhil::model::Port]| ps.iter().map(|p| p.name.clone()).collect::<Vec<_>>();
    let want_in: Vec<String> = sh.meta.inputs.iter().map(|(n, _)| n.clone()).collect();
    let want_out: Vec<String> = sh.meta.outputs.iter().map(|(n, _)| n.clone()).collect();
    if names(model.inputs()) != want_in || names(model.outputs()) != want_out {
        return error(
            req,
            409,
            "the posted model's ports are not the running model's: only a model of the same \
             kind and parts can take over (a geometry change, not another model)",
        );
    }
    if model.step_ns() != sh.meta.period_ns {
        return error(
            req,
            409,
            &format!(
                "the posted model steps every {} µs, the loop every {} µs",
                model.step_ns() / 1000,
                sh.meta.period_ns / 1000
            ),
        );
    }
    let id = sh.next_model.fetch_add(1, Ordering::SeqCst) as u32;
    if let Some(dir) = &sh.meta.record_dir {
        let p = dir.join(format!("model_{id}.toml"));
        if let Err(e) = std::fs::write(&p, text) {
            return error(
                req,
                500,
                &format!("{}: {e}: the record could not keep it", p.display()),
            );
        }
    }
    let swap = leafhil::rt::requests::ModelSwap { model, id, who };
    if sh.swaps.tx.try_send(swap).is_err() {
        return error(
            req,
            503,
            "a model is already waiting for the loop: try again",
        );
    }
    respond(
        req,
        202,
        json!({ "model": id, "applied": "at the loop's next cycle boundary (counters.model_swaps)" }),
    );
}

/// `POST /api/faults`: `{"kind": …, "message": …, "signal": …, "value": …, "duration_s": …}`
/// or `{"kind": "clear"}`, checked against the emulator's messages, handed to the loop.
fn inject(sh: &Shared, req: tiny_http::Request, body: Option<Value>, text: &str, who: u8) {
    let Some(b) = body.filter(|b| b["kind"].is_string()) else {
        return error(
            req,
            400,
            &format!("the body must be {{\"kind\": …, \"message\": …}}, not `{text}`"),
        );
    };
    let kind_name = b["kind"].as_str().unwrap_or("");
    let cmd = if kind_name == "clear" {
        FaultCommand::ClearAll
    } else {
        let (tx, msg) = match b["message"].as_str() {
            Some(m) => match sh.meta.tx_messages.iter().position(|x| x.name == m) {
                Some(t) => (t, Some(&sh.meta.tx_messages[t])),
                None => {
                    let names: Vec<&str> = sh
                        .meta
                        .tx_messages
                        .iter()
                        .map(|x| x.name.as_str())
                        .collect();
                    return error(
                        req,
                        404,
                        &format!(
                            "the emulator does not send `{m}`; it sends: {}",
                            names.join(", ")
                        ),
                    );
                }
            },
            None => (0, None),
        };
        let kind = match leafhil::config::faults::fault_kind(
            kind_name,
            msg,
            b["signal"].as_str(),
            b["value"].as_f64(),
        ) {
            Ok(k) => k,
            Err(e) => return error(req, 400, &e),
        };
        if kind.per_message() && b["message"].as_str().is_none() {
            return error(req, 400, &format!("a `{kind_name}` fault needs `message`"));
        }
        let cycles = match b["duration_s"].as_f64() {
            None => None,
            Some(d) if d.is_finite() && d > 0.0 && d <= 1e6 => {
                Some(((d * 1e9 / sh.meta.period_ns as f64).round() as u64).max(1))
            }
            Some(d) => {
                return error(
                    req,
                    400,
                    &format!("`duration_s` = {d}: must be > 0 and ≤ 1e6"),
                );
            }
        };
        FaultCommand::Inject(FaultRequest {
            kind,
            tx,
            cycles,
            who,
        })
    };
    if sh.faults.try_send(cmd).is_err() {
        return error(req, 503, "the loop has commands waiting: try again");
    }
    respond(
        req,
        202,
        json!({ "kind": kind_name, "message": b["message"], "applied": "at the loop's next cycle boundary" }),
    );
}

fn finite(v: f64) -> Value {
    // JSON has no NaN: a non-finite value reads as null.
    serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number)
}

fn snapshot_json(m: &UiMeta, s: &Snapshot) -> Value {
    let ports = |names: &[(String, String)], v: &[f64]| -> Vec<Value> {
        names
            .iter()
            .zip(v)
            .map(|((n, u), x)| json!({ "name": n, "unit": u, "value": finite(*x) }))
            .collect()
    };
    let runtime: serde_json::Map<String, Value> = m
        .runtime
        .iter()
        .zip(&s.runtime)
        .map(|(n, v)| (n.clone(), finite(*v)))
        .collect();
    let watchdogs: serde_json::Map<String, Value> = m
        .rx_names
        .iter()
        .map(|n| {
            let expired = runtime
                .get(&format!("timeout.{n}"))
                .and_then(Value::as_f64)
                .is_some_and(|v| v != 0.0);
            (n.clone(), json!({ "expired": expired }))
        })
        .collect();
    // The histogram up to its last filled bin (the page draws what is there).
    let last = s
        .latency_hist
        .iter()
        .rposition(|&c| c > 0)
        .map_or(0, |i| i + 1);
    json!({
        "seq": s.seq,
        "cycle": s.cycle,
        "t_s": s.t_ns as f64 * 1e-9,
        "state": s.state.name(),
        "fault_reason": s.fault_reason.label(),
        "model": m.model,
        "iface": m.iface,
        "rate_hz": 1e9 / m.period_ns as f64,
        "snapshot_hz": 1e9 / (m.period_ns * m.every) as f64,
        "bus_load_percent": m.bus_load_percent,
        "last_latency_us": s.latency_ns as f64 * 1e-3,
        "last_exec_us": s.exec_ns as f64 * 1e-3,
        "counters": s.counters,
        "bus": s.bus,
        "inputs": ports(&m.inputs, &s.inputs),
        "outputs": ports(&m.outputs, &s.outputs),
        "runtime": runtime,
        "watchdogs": watchdogs,
        "latency_histogram": {
            "bin_us": 1,
            "counts": &s.latency_hist[..last.min(LATENCY_BINS)],
            "at_or_over_1ms": s.latency_over,
        },
        "control": "token",
        "tx_messages": m.tx_messages.iter().map(|x| json!({ "name": x.name, "signals": x.signals,
            "crc": x.crc, "alive": x.alive })).collect::<Vec<_>>(),
    })
}

/// One server-sent event per new snapshot until the client goes or the run ends.
fn stream(sh: &Shared, req: tiny_http::Request) {
    let mut w = req.into_writer();
    let head = "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-cache\r\n\
                Connection: close\r\nX-Accel-Buffering: no\r\n\r\n";
    if w.write_all(head.as_bytes())
        .and_then(|_| w.flush())
        .is_err()
    {
        return;
    }
    let (mut last, mut missed) = (0u64, 0u64);
    while !sh.stop.load(Ordering::Relaxed) {
        let event = {
            let mut r = sh.reader.lock().unwrap_or_else(|p| p.into_inner());
            let s = r.latest();
            if s.seq == last {
                None
            } else {
                if last != 0 && s.seq > last + 1 {
                    missed += s.seq - last - 1;
                }
                last = s.seq;
                Some(json!({
                    "seq": s.seq,
                    "missed": missed,
                    "cycle": s.cycle,
                    "t_s": s.t_ns as f64 * 1e-9,
                    "state": s.state.name(),
                    "fault_reason": s.fault_reason.label(),
                    "latency_us": s.latency_ns as f64 * 1e-3,
                    "exec_us": s.exec_ns as f64 * 1e-3,
                    "bad_frames": s.counters.bad_frames,
                    "overruns": s.counters.overruns,
                    "o": s.outputs.iter().map(|v| finite(*v)).collect::<Vec<_>>(),
                    "i": s.inputs.iter().map(|v| finite(*v)).collect::<Vec<_>>(),
                    "rt": s.runtime.iter().map(|v| finite(*v)).collect::<Vec<_>>(),
                }))
            }
        };
        match event {
            Some(e) => {
                if write!(w, "data: {e}\n\n").and_then(|_| w.flush()).is_err() {
                    return; // the client went
                }
            }
            None => std::thread::sleep(STREAM_POLL),
        }
    }
}
