//! `leafhil dbc check [DBC] [--config C] [--json]`: the map binds, and the bus load fits.

use std::path::PathBuf;

use anyhow::bail;
use clap::{Args, Subcommand};

use leafhil::config;

#[derive(Debug, Subcommand)]
pub enum DbcCommand {
    /// Check that the HIL config binds to the DBC and that the bus load fits.
    Check(DbcCheckArgs),
}

#[derive(Debug, Args)]
pub struct DbcCheckArgs {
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
    let nominal = hil.spec.bitrate as f64;
    let data = hil.spec.data_bitrate.map(f64::from);
    // XCP on CAN's DAQ budget, counted as if it shared the rig's bus (the worst case).
    let xcp = hil
        .spec
        .xcp
        .can
        .as_ref()
        .filter(|c| c.on_rig_bus())
        .map(|c| {
            let wire = c.dto_wire_time_s(nominal, data);
            (c, wire, 100.0 * c.daq_frames_per_s * wire)
        });
    let load = 100.0 * map.bus_load(period, nominal, data) + xcp.map_or(0.0, |x| x.2);
    let mut rows: Vec<(String, &str, f64, usize)> = map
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
            .map(|(n, d, p, b)| {
                let wire = map.wire_time_s(n, nominal, data).unwrap_or(0.0);
                serde_json::json!({"message": n, "direction": d, "period_ms": p, "bytes": b,
                    "wire_us": wire * 1e6, "worst_case_bits": (wire * nominal).round()})
            })
            .collect();
        let messages = map.db.messages.len();
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "dbc": hil.dbc_path, "bound": true, "bitrate": hil.spec.bitrate,
                "data_bitrate": hil.spec.data_bitrate,
                "bus_load_percent": load, "max_bus_load_percent": hil.spec.max_bus_load_percent,
                "ok": ok, "messages": msgs, "encoding": map.db.encoding,
                "dbc_messages": messages, "warnings": warnings,
                "xcp_daq": xcp.map(|(c, wire, pct)| serde_json::json!({
                    "frames_per_s": c.daq_frames_per_s, "bytes": c.max_dlc, "wire_us": wire * 1e6,
                    "load_percent": pct
                }))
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
            "  {:<12} {:>3} {:>10} {:>6} {:>10} {:>8}",
            "message", "dir", "period ms", "bytes", "wire µs", "load %"
        );
        for (n, d, p, b) in &rows {
            let wire = map.wire_time_s(n, nominal, data).unwrap_or(0.0);
            println!(
                "  {:<12} {:>3} {:>10.1} {:>6} {:>10.1} {:>8.2}",
                n,
                d,
                p,
                b,
                wire * 1e6,
                100.0 * wire * 1e3 / p
            );
        }
        if let Some((c, wire, pct)) = xcp {
            println!(
                "  {:<12} {:>3} {:>10} {:>6} {:>10.1} {:>8.2}   ({} DAQ frames/s, [xcp.can])",
                "XCP DAQ",
                "tx",
                "-",
                c.max_dlc,
                wire * 1e6,
                pct,
                c.daq_frames_per_s
            );
        }
        let rate = match data {
            Some(d) => format!(
                "{} kbit/s, CAN FD data phase at {} kbit/s",
                hil.spec.bitrate / 1000,
                d / 1e3
            ),
            None => format!("{} kbit/s", hil.spec.bitrate / 1000),
        };
        println!(
            "  bus load {load:.1} % of {rate} (worst-case bit stuffing; limit {} %)",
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
