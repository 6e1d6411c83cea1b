//! `leafhil dbc check [DBC] [--config C] [--json]`: the map binds, and the bus load fits.

use std::path::PathBuf;

use anyhow::bail;
use clap::{Args, Subcommand};

use leafhil::config;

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
    let bits = map.bus_bits_per_s(period);
    let load = 100.0 * bits / hil.spec.bitrate as f64;
    let mut rows: Vec<(String, &str, f64, u32)> = map
        .tx_table(period)
        .into_iter()
        .map(|(n, p, b)| (n, "tx", p, b))
        .chain(map.rx_table().into_iter().map(|(n, p, b)| (n, "rx", p, b)))
        .collect();
    rows.sort_by(|a, b| a.1.cmp(b.1).reverse().then(a.0.cmp(&b.0)));
    // Defects of messages the config does not bind: listed, counted, never a refusal (a
    // bound message's defect already failed the binding above).
    let warnings: Vec<String> = map
        .db
        .defects()
        .map(|(m, d)| {
            format!(
                "{}:{}: message {}: {}",
                map.db.file.display(),
                d.line,
                m.name,
                d.text
            )
        })
        .collect();
    let ok = load <= hil.spec.max_bus_load_percent;
    if a.json {
        let msgs: Vec<_> = rows
            .iter()
            .map(|(n, d, p, b)| serde_json::json!({"message": n, "direction": d, "period_ms": p, "worst_case_bits": b}))
            .collect();
        let messages = map.db.messages.len();
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "dbc": hil.dbc_path, "bound": true, "bitrate": hil.spec.bitrate,
                "bus_load_percent": load, "max_bus_load_percent": hil.spec.max_bus_load_percent,
                "ok": ok, "messages": msgs, "encoding": map.db.encoding,
                "dbc_messages": messages, "warnings": warnings
            }))?
        );
    } else {
        println!(
            "{}: binds to {} ({} rx, {} tx of its {} messages; read as {})",
            a.config.display(),
            hil.dbc_path.display(),
            hil.spec.rx.len(),
            hil.spec.tx.len(),
            map.db.messages.len(),
            map.db.encoding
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
        for w in &warnings {
            println!("  warning: {w}");
        }
        if !warnings.is_empty() {
            println!(
                "  {} warning(s) in messages the config does not bind",
                warnings.len()
            );
        }
    }
    if !ok {
        bail!(
            "bus load {load:.1} % exceeds {} %",
            hil.spec.max_bus_load_percent
        );
    }
    Ok(())
}
