//! `leafhil dbc check [DBC] [--config C] [--json]`: the map binds, and the bus load fits.

use std::path::PathBuf;

use anyhow::bail;
use clap::{Args, Subcommand};

use crate::config;

#[derive(Debug, Subcommand)]
pub enum DbcCommand {
    /// Check that the HIL config binds to the DBC and that the bus load fits.
    Check(CheckArgs),
}

#[derive(Debug, Args)]
pub struct CheckArgs {
    /// DBC to check (default: the one the config names).
    pub dbc: Option<PathBuf>,
    #[arg(long, default_value = "config/hil.toml")]
    pub config: PathBuf,
    #[arg(long)]
    pub json: bool,
}

pub fn run(c: DbcCommand) -> anyhow::Result<()> {
    let DbcCommand::Check(a) = c;
    let mut hil = config::hil::load(&a.config)?;
    if let Some(d) = a.dbc {
        hil.dbc_path = d;
    }
    let model = config::load(&hil.model_path)?.into_model();
    let period = model.step_ns();
    let map = hil.emulator_map(model.as_ref(), period)?;
    // Received messages come at their DBC cycle time (the rig's promise); 1 ms without one.
    let rx_periods: Vec<f64> = hil
        .spec
        .rx
        .iter()
        .map(|r| {
            map.db
                .message(&r.message)
                .and_then(|m| m.cycle_ms)
                .map_or(1.0, |c| c as f64)
        })
        .collect();
    let bits = map.bus_bits_per_s(period, &rx_periods);
    let load = 100.0 * bits / hil.spec.bitrate as f64;
    let mut rows: Vec<(String, &str, f64, u32)> = map
        .tx_table(period)
        .into_iter()
        .map(|(n, p, b)| (n, "tx", p, b))
        .collect();
    for (r, p) in hil.spec.rx.iter().zip(&rx_periods) {
        let bits = map
            .db
            .message(&r.message)
            .map_or(0, |m| m.worst_case_bits());
        rows.push((r.message.clone(), "rx", *p, bits));
    }
    let ok = load <= hil.spec.max_bus_load_percent;
    if a.json {
        let msgs: Vec<_> = rows
            .iter()
            .map(|(n, d, p, b)| serde_json::json!({"message": n, "direction": d, "period_ms": p, "worst_case_bits": b}))
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "dbc": hil.dbc_path, "bound": true, "bitrate": hil.spec.bitrate,
                "bus_load_percent": load, "max_bus_load_percent": hil.spec.max_bus_load_percent,
                "ok": ok, "messages": msgs
            }))?
        );
    } else {
        println!(
            "{}: binds to {} ({} rx, {} tx messages)",
            a.config.display(),
            hil.dbc_path.display(),
            hil.spec.rx.len(),
            hil.spec.tx.len()
        );
        println!(
            "  {:<12} {:>3} {:>10} {:>10} {:>12}",
            "message", "dir", "period ms", "bits", "kbit/s"
        );
        for (n, d, p, b) in &rows {
            println!(
                "  {:<12} {:>3} {:>10.1} {:>10} {:>12.2}",
                n,
                d,
                p,
                b,
                *b as f64 / p
            );
        }
        println!(
            "  bus load {:.1} % of {} kbit/s (worst-case bit stuffing; limit {} %)",
            load,
            hil.spec.bitrate / 1000,
            hil.spec.max_bus_load_percent
        );
    }
    if !ok {
        bail!(
            "bus load {load:.1} % exceeds {} %",
            hil.spec.max_bus_load_percent
        );
    }
    Ok(())
}
