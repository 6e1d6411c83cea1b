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

/// What `dbc check` found, to print.
struct Check<'a> {
    hil: &'a config::hil::HilConfig,
    map: &'a leafhil::can::map::CanMap,
    /// (message, direction, period \[ms\], bytes), tx first.
    rows: Vec<(String, &'static str, f64, usize)>,
    /// Defects of messages the config does not bind.
    warnings: Vec<String>,
    /// Worst-case bus load \[%\].
    load: f64,
    /// Within the config's limit.
    ok: bool,
    /// XCP on CAN's DAQ on the rig's bus: its table, a DTO's wire time \[s\], its load \[%\].
    xcp: Option<(&'a config::hil::XcpCanConfig, f64, f64)>,
    /// The nominal and CAN FD data bitrates \[bit/s\].
    nominal: f64,
    data: Option<f64>,
}

impl Check<'_> {
    /// The check as JSON on standard output.
    fn print_json(&self) -> anyhow::Result<()> {
        let msgs: Vec<_> = self
            .rows
            .iter()
            .map(|(n, d, p, b)| {
                let wire = self
                    .map
                    .wire_time_s(n, self.nominal, self.data)
                    .unwrap_or(0.0);
                serde_json::json!({"message": n, "direction": d, "period_ms": p, "bytes": b,
                "wire_us": wire * 1e6, "worst_case_bits": (wire * self.nominal).round()})
            })
            .collect();
        let messages = self.map.db.messages.len();
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "dbc": self.hil.dbc_path, "bound": true, "bitrate": self.hil.spec.bitrate,
                "data_bitrate": self.hil.spec.data_bitrate,
                "bus_load_percent": self.load, "max_bus_load_percent": self.hil.spec.max_bus_load_percent,
                "ok": self.ok, "messages": msgs, "encoding": self.map.db.encoding,
                "dbc_messages": messages, "warnings": self.warnings,
                "xcp_daq": self.xcp.map(|(c, wire, pct)| serde_json::json!({
                    "frames_per_s": c.daq_frames_per_s, "bytes": c.max_dlc, "wire_us": wire * 1e6,
                    "load_percent": pct
                }))
            }))?
        );
        Ok(())
    }

    /// The check as a table on standard output, `config` named.
    fn print_text(&self, config: &std::path::Path) {
        println!(
            "{}: binds to {} ({} rx, {} tx of its {} messages; read as {})",
            config.display(),
            self.hil.dbc_path.display(),
            self.hil.spec.rx.len(),
            self.hil.spec.tx.len(),
            self.map.db.messages.len(),
            self.map.db.encoding
        );
        println!(
            "  {:<12} {:>3} {:>10} {:>6} {:>10} {:>8}",
            "message", "dir", "period ms", "bytes", "wire µs", "load %"
        );
        for (n, d, p, b) in &self.rows {
            let wire = self
                .map
                .wire_time_s(n, self.nominal, self.data)
                .unwrap_or(0.0);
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
        if let Some((c, wire, pct)) = self.xcp {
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
        let rate = match self.data {
            Some(d) => format!(
                "{} kbit/s, CAN FD data phase at {} kbit/s",
                self.hil.spec.bitrate / 1000,
                d / 1e3
            ),
            None => format!("{} kbit/s", self.hil.spec.bitrate / 1000),
        };
        println!(
            "  bus load {:.1} % of {rate} (worst-case bit stuffing; limit {} %)",
            self.load, self.hil.spec.max_bus_load_percent
        );
        for w in &self.warnings {
            println!("  warning: {w}");
        }
        if !self.warnings.is_empty() {
            println!(
                "  {} warning(s) in messages the config does not bind",
                self.warnings.len()
            );
        }
    }
}

pub fn run(c: DbcCommand) -> anyhow::Result<()> {
    let DbcCommand::Check(a) = c;
    let mut hil = config::hil::load(&a.config)?;
    if let Some(d) = a.dbc {
        hil.dbc_path = d;
    }
    let model = hil.model()?;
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
    let check = Check {
        hil: &hil,
        map: &map,
        rows,
        warnings,
        load,
        ok,
        xcp,
        nominal,
        data,
    };
    if a.json {
        check.print_json()?;
    } else {
        check.print_text(&a.config);
    }
    if !ok {
        bail!(
            "bus load {load:.1} % exceeds {} %",
            hil.spec.max_bus_load_percent
        );
    }
    Ok(())
}
