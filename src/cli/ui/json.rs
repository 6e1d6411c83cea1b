//! The snapshot as the page and `GET /api/snapshot` read it: every port by name with unit and
//! value, counters, watchdogs, the wake-latency histogram. JSON has no NaN: a non-finite value
//! is `null`.

use leafhil::rt::tap::{LATENCY_BINS, Snapshot};
use serde_json::{Value, json};

use super::UiMeta;

pub(super) fn finite(v: f64) -> Value {
    // JSON has no NaN: a non-finite value reads as null.
    serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number)
}

pub(super) fn snapshot_json(m: &UiMeta, s: &Snapshot) -> Value {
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
