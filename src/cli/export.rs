//! `leafhil export RECORD --side rig|emulator [--iface NAME] [--format log|asc] [--out FILE]`:
//! one side of a rig record as a log `canplayer -I` (or a Vector tool) plays as it is.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};

use leafhil::replay::export::{Format, export};
use leafhil::replay::record::Side;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SideArg {
    /// The rig controller's commands (play them into `leafhil run`).
    Rig,
    /// The emulator's forces and state (play them into a rig controller).
    Emulator,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum FormatArg {
    /// candump `-L` log.
    Log,
    /// Vector ASC.
    Asc,
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// A rig record folder (with bus.log and rig.json).
    pub record: PathBuf,
    #[arg(long, value_enum)]
    pub side: SideArg,
    /// Interface name in the log (default: the one recorded).
    #[arg(long)]
    pub iface: Option<String>,
    #[arg(long, value_enum, default_value = "log")]
    pub format: FormatArg,
    /// Output file (default: RECORD/<side>.log or .asc).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(a: ExportArgs) -> anyhow::Result<()> {
    let (side, side_name) = match a.side {
        SideArg::Rig => (Side::Rig, "rig"),
        SideArg::Emulator => (Side::Emulator, "emulator"),
    };
    let (format, ext) = match a.format {
        FormatArg::Log => (Format::Log, "log"),
        FormatArg::Asc => (Format::Asc, "asc"),
    };
    let (text, n) = export(&a.record, side, a.iface.as_deref(), format)?;
    let out = a
        .out
        .unwrap_or_else(|| a.record.join(format!("{side_name}.{ext}")));
    std::fs::write(&out, text).with_context(|| format!("writing {}", out.display()))?;
    println!("{}: {n} frames the {side_name} sent", out.display());
    Ok(())
}
