//! `leafhil tune ADDR NAME=VALUE…` and `leafhil inject ADDR KIND …`: live tuning and fault
//! injection from the command line, through a running console's `POST /api/params` and
//! `POST /api/faults` (see `ui/control.rs`).

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::Args;

#[derive(Debug, Args)]
pub struct TuneArgs {
    /// The console's address, as `leafhil run --ui` printed it (`127.0.0.1:8080`).
    pub addr: String,
    /// Changes, `name=value` (`design_load_n=60000`, `rear.c_m_nm_per_rad=50000`).
    #[arg(required = true)]
    pub changes: Vec<String>,
    /// The control token `leafhil run` printed (default: `$LEAFHIL_TOKEN`).
    #[arg(long, env = "LEAFHIL_TOKEN", hide_env_values = true)]
    pub token: String,
}

#[derive(Debug, Args)]
pub struct InjectArgs {
    /// The console's address, as `leafhil run --ui` printed it.
    pub addr: String,
    /// drop, delay, freeze_alive, corrupt_crc, stick, stop_tx, add_exec, force_fault, or
    /// clear (ends every active fault).
    pub kind: String,
    /// The sent message (drop, delay, freeze_alive, corrupt_crc, stick).
    #[arg(long)]
    pub message: Option<String>,
    /// The signal a stick holds.
    #[arg(long)]
    pub signal: Option<String>,
    /// delay: periods; add_exec: µs; stick: the physical value.
    #[arg(long)]
    pub value: Option<f64>,
    /// How long [s] (default: until cleared).
    #[arg(long)]
    pub for_s: Option<f64>,
    /// The control token `leafhil run` printed (default: `$LEAFHIL_TOKEN`).
    #[arg(long, env = "LEAFHIL_TOKEN", hide_env_values = true)]
    pub token: String,
}

pub fn inject(a: InjectArgs) -> anyhow::Result<()> {
    let addr = a
        .addr
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .to_string();
    let body = serde_json::json!({
        "kind": a.kind, "message": a.message, "signal": a.signal, "value": a.value,
        "duration_s": a.for_s,
    })
    .to_string();
    let (status, reply) = post(&addr, "/api/faults", &a.token, &body)?;
    let j: serde_json::Value = serde_json::from_str(&reply).unwrap_or_default();
    if status != 202 {
        bail!(
            "{}: refused ({status}): {}",
            a.kind,
            j["error"].as_str().unwrap_or(&reply)
        );
    }
    println!(
        "{}{}: injected ({})",
        a.kind,
        a.message.map_or(String::new(), |m| format!(" on {m}")),
        j["applied"].as_str().unwrap_or("")
    );
    Ok(())
}

/// One HTTP/1.1 POST of a JSON body: (status, body).
fn post(addr: &str, path: &str, token: &str, body: &str) -> anyhow::Result<(u16, String)> {
    let mut s = TcpStream::connect(addr).with_context(|| format!("connecting to {addr}"))?;
    s.set_read_timeout(Some(Duration::from_secs(10)))?;
    write!(
        s,
        "POST {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nAuthorization: Bearer \
         {token}\r\nX-Leafhil-Who: cli\r\nContent-Type: application/json\r\nContent-Length: \
         {}\r\n\r\n{body}",
        body.len()
    )?;
    let mut resp = String::new();
    s.read_to_string(&mut resp)?;
    let status = resp
        .get(9..12)
        .and_then(|c| c.parse().ok())
        .with_context(|| format!("{addr} did not answer HTTP: {resp:.80}"))?;
    let body = resp.split_once("\r\n\r\n").map_or("", |x| x.1).to_string();
    Ok((status, body))
}

pub fn run(a: TuneArgs) -> anyhow::Result<()> {
    let addr = a
        .addr
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .to_string();
    for c in &a.changes {
        let Some((name, value)) = c.split_once('=') else {
            bail!("`{c}`: a change is name=value");
        };
        let v: f64 = value
            .trim()
            .parse()
            .with_context(|| format!("`{c}`: `{value}` is not a number"))?;
        let body = serde_json::json!({ "name": name.trim(), "value": v }).to_string();
        let (status, reply) = post(&addr, "/api/params", &a.token, &body)?;
        let j: serde_json::Value = serde_json::from_str(&reply).unwrap_or_default();
        if status != 202 {
            bail!(
                "{name}: refused ({status}): {}",
                j["error"].as_str().unwrap_or(&reply)
            );
        }
        println!(
            "{name}: {} → {} {} ({})",
            j["old"],
            j["value"],
            j["unit"].as_str().unwrap_or(""),
            j["applied"].as_str().unwrap_or("")
        );
    }
    Ok(())
}
