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
//!
//! Rooms: this module is the server (start-up, the token, routing); [`control`] the
//! endpoints that change the run (parameters, faults, model swaps); [`json`] the snapshot as
//! the page reads it; [`stream`] the server-sent events.

mod control;
mod json;
mod stream;

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context;
use leafhil::rt::LoopClients;
use leafhil::rt::fault::FaultCommand;
use leafhil::rt::requests::Tuner;
use leafhil::rt::tap::TapReader;
use serde_json::{Value, json};

use control::control;
use json::{finite, snapshot_json};
use stream::stream;

/// The page: HTML, CSS and plain-canvas charts in one file, no CDN (a bench PC may have no
/// network).
const PAGE: &str = include_str!("page.html");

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
    /// The loop's snapshots, shared with any other reader (an XCP slave).
    reader: Arc<Mutex<TapReader>>,
    meta: UiMeta,
    /// Changes into the loop, and the values as last asked for by any client (the loop
    /// applies them at its next cycle boundary; `counters.tunes_applied` counts them in).
    tuner: Tuner,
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
pub fn start(
    (addr, readonly): (&str, bool),
    clients: LoopClients,
    faults: crossbeam_channel::Sender<FaultCommand>,
    swaps: Swaps,
    meta: UiMeta,
) -> anyhow::Result<Console> {
    let LoopClients {
        reader,
        tuner,
        loop_cpu,
        stop,
    } = clients;
    let server = tiny_http::Server::http(addr)
        .map_err(|e| anyhow::anyhow!("--ui {addr}: cannot listen: {e}"))?;
    let addr = server
        .server_addr()
        .to_ip()
        .context("the console listens on an IP address")?;
    let token = new_token().context("making the console's token")?;
    let shared = Arc::new(Shared {
        reader,
        tuner,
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
            let values = sh.tuner.values();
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
            body["params_accepted"] = sh.tuner.accepted().into();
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
