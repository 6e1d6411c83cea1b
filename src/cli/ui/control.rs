//! The console's control endpoints: `POST /api/params` (live tuning), `POST /api/faults`
//! (fault injection), `POST /api/model` (a model swap). Each is refused read-only or without
//! the token, checked in full before the loop sees it, and changes nothing when refused.

use std::sync::atomic::Ordering;

use leafhil::rt::fault::{FaultCommand, FaultRequest};
use leafhil::rt::requests::{TuneRefused, WHO};
use serde_json::{Value, json};

use super::{Shared, error, finite, respond};

/// The control endpoints: refused read-only, refused without the token; `/api/params` takes
/// `{"name": …, "value": …}`, checks it against the tunable's range and hands it to the loop;
/// `/api/faults` a fault (see [`inject`]). A refused request changes nothing.
pub(super) fn control(sh: &Shared, mut req: tiny_http::Request, path: &str) {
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
        .and_then(|i| u8::try_from(i).ok())
        .unwrap_or(0);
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
    let Some(index) = sh.tuner.index(name) else {
        let names: Vec<&str> = sh.meta.tunables.iter().map(|t| t.name.as_str()).collect();
        return error(
            req,
            404,
            &format!("no tunable `{name}`; this model has: {}", names.join(", ")),
        );
    };
    let t = &sh.meta.tunables[index];
    let old = match sh.tuner.set(index, value, who) {
        Ok(old) => old,
        Err(e @ TuneRefused::Busy) => return error(req, 503, &e.to_string()),
        Err(e) => return error(req, 400, &e.to_string()),
    };
    let n = sh.tuner.accepted();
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
pub(super) fn swap(sh: &Shared, req: tiny_http::Request, text: &str, who: u8) {
    let model = match leafhil::config::parse(std::path::Path::new("posted model"), text) {
        Ok(b) => b.into_model(),
        Err(e) => return error(req, 400, &e.to_string()),
    };
    let want_in: Vec<&str> = sh.meta.inputs.iter().map(|(n, _)| n.as_str()).collect();
    let want_out: Vec<&str> = sh.meta.outputs.iter().map(|(n, _)| n.as_str()).collect();
    if model.input_names() != want_in || model.output_names() != want_out {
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
    let id = u32::try_from(sh.next_model.fetch_add(1, Ordering::SeqCst)).unwrap_or(u32::MAX);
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
pub(super) fn inject(
    sh: &Shared,
    req: tiny_http::Request,
    body: Option<Value>,
    text: &str,
    who: u8,
) {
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
            Some(d) if d.is_finite() && d > 0.0 && d <= 1e6 => Some(
                leafhil::num::saturating_u64((d * 1e9 / sh.meta.period_ns as f64).round()).max(1),
            ),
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
