//! `leafhil link check`, and the check `run` and `replay` make before their first frame.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};

use leafhil::can::link::{self, LinkInfo, LinkVerdict, Need};
use leafhil::can::map::CanMap;
use leafhil::config;

#[derive(Debug, Subcommand)]
pub enum LinkCommand {
    /// Read a CAN interface over netlink and compare it with a HIL config.
    Check(LinkCheckArgs),
}

#[derive(Debug, Args)]
pub struct LinkCheckArgs {
    /// The interface (can0, vcan0).
    pub iface: String,
    /// HIL config whose bitrate, DBC and transmit rate the link must serve.
    #[arg(long, default_value = "config/hil.toml")]
    pub config: PathBuf,
    /// Print the link and the verdict as JSON.
    #[arg(long)]
    pub json: bool,
}

/// What the emulator side of `hil` needs of its link: the map's frames, and XCP's DAQ budget
/// when `[xcp.can]` shares the rig's bus.
pub fn need(hil: &config::hil::HilConfig, map: &CanMap, cycle_ns: u64) -> Need {
    let xcp = hil.spec.xcp.can.as_ref().filter(|c| c.on_rig_bus());
    let daq_per_s = xcp.map_or(0.0, |c| c.daq_frames_per_s);
    // The DAQ frames of one cycle may go out together, as the map's do.
    let daq_burst = (daq_per_s * cycle_ns as f64 / 1e9).ceil();
    Need {
        bitrate: hil.spec.bitrate,
        data_bitrate: hil.spec.data_bitrate,
        fd: map.needs_fd() || xcp.is_some_and(|c| c.fd),
        tx_frames_per_s: map.tx_frames_per_s(cycle_ns) + daq_per_s,
        tx_burst: map.tx_count()
            + usize::try_from(leafhil::num::saturating_u64(daq_burst)).unwrap_or(usize::MAX),
    }
}

pub fn run(c: LinkCommand) -> anyhow::Result<()> {
    let LinkCommand::Check(a) = c;
    let hil = config::hil::load(&a.config)?;
    let model = hil.model()?;
    let map = hil.emulator_map(model.as_ref(), model.step_ns())?;
    let need = need(&hil, &map, model.step_ns());
    let info = link::query(&a.iface)?;
    let v = link::check(&info, &need);
    if a.json {
        let j = serde_json::json!({
            "link": info,
            "need": {
                "bitrate": need.bitrate, "data_bitrate": need.data_bitrate, "fd": need.fd,
                "tx_frames_per_s": need.tx_frames_per_s, "tx_burst": need.tx_burst,
                "txqueuelen": link::queue_needed(&need),
            },
            "findings": v.findings,
            "fix": v.fix_line(),
            "ok": v.errors() == 0,
        });
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        print!("{}", link::describe(&info, &v));
    }
    if v.errors() > 0 {
        anyhow::bail!(
            "{}: {} problem(s) a run would refuse (see above)",
            a.iface,
            v.errors()
        );
    }
    Ok(())
}

/// How `run` and `replay` treat the link before their first frame.
#[derive(Debug, Clone, Copy, Default, Args)]
pub struct LinkArgs {
    /// Start even when the link check finds errors (they are printed as warnings).
    #[arg(long)]
    pub force_link: bool,
    /// Apply the link check's fix (bitrate, restart-ms, txqueuelen, up) before starting;
    /// needs CAP_NET_ADMIN.
    #[arg(long)]
    pub setup_link: bool,
}

fn apply(iface: &str, v: &LinkVerdict) -> anyhow::Result<()> {
    for args in &v.fix {
        let out = std::process::Command::new("ip")
            .args(args)
            .output()
            .with_context(|| format!("running `ip {}`", args.join(" ")))?;
        if !out.status.success() {
            let err = String::from_utf8_lossy(&out.stderr);
            let hint = if err.contains("Operation not permitted") {
                " — this process may not change links: run as root, or grant it with \
                 `sudo setcap cap_net_admin+ep $(which leafhil)`"
            } else {
                ""
            };
            anyhow::bail!(
                "--setup-link: `ip {}` failed on {iface}: {}{hint}",
                args.join(" "),
                err.trim()
            );
        }
        eprintln!("leafhil: --setup-link: ip {}", args.join(" "));
    }
    Ok(())
}

/// The check before the first frame: errors refuse the run (with the fix) unless
/// `--force-link`; `--setup-link` applies the fix first and checks again.
pub fn preflight(iface: &str, need: &Need, a: LinkArgs) -> anyhow::Result<LinkInfo> {
    let mut info = link::query(iface)?;
    let mut v = link::check(&info, need);
    if a.setup_link && !v.fix.is_empty() {
        apply(iface, &v)?;
        info = link::query(iface)?;
        v = link::check(&info, need);
    }
    for f in &v.findings {
        if f.severity != link::Severity::Ok {
            eprintln!("leafhil: link {iface}: {}", f.what);
        }
    }
    if v.errors() > 0 {
        let fix = v
            .fix_line()
            .map(|l| format!("\nfix: {l}\n(or start with --setup-link to apply it)"))
            .unwrap_or_default();
        if a.force_link {
            eprintln!(
                "leafhil: link {iface}: {} error(s), starting anyway (--force-link){fix}",
                v.errors()
            );
        } else {
            anyhow::bail!(
                "link {iface} is not fit for this config ({} error(s) above; --force-link \
                 starts anyway){fix}",
                v.errors()
            );
        }
    }
    Ok(info)
}
