//! `GET /api/stream`: one server-sent event per new snapshot, at most [`super::MAX_STREAMS`] at
//! once; a slow client misses snapshots (counted in the event), it never holds the loop.

use std::io::Write;
use std::sync::atomic::Ordering;

use serde_json::json;

use super::{STREAM_POLL, Shared, finite};

/// One server-sent event per new snapshot until the client goes or the run ends.
pub(super) fn stream(sh: &Shared, req: tiny_http::Request) {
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
