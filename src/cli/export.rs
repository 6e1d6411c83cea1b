//! `leafhil export RECORD --format log|asc|blf --side rig|emulator [--iface NAME] [--out FILE]`:
//! one side of a rig record as a log `canplayer -I` (or a Vector tool) plays as it is;
//! `leafhil export RECORD --format rpc3 [--ports P,…] [--rpc-data float|int16]`: a loop
//! record's ports as an RPC-III time history; `leafhil export RECORD --format mf4`: the
//! record as ASAM MDF 4. All stream, with a progress bar.

use std::path::PathBuf;

use anyhow::bail;
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use leafhil::replay::export::rpc3::export_rpc3;
use leafhil::replay::export::{Format, export};
use leafhil::replay::record::Side;
use leafhil_formats::rpc3::DataType;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SideArg {
    /// The rig controller's commands (play them into `leafhil run`).
    Rig,
    /// The emulator's forces and state (play them into a rig controller).
    Emulator,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum FormatArg {
    /// candump `-L` log (a rig record's side).
    Log,
    /// Vector ASC (a rig record's side).
    Asc,
    /// Vector BLF (a rig record's side).
    Blf,
    /// MTS RPC-III time history of a loop record's ports.
    Rpc3,
    /// ASAM MDF 4 of a record: the loop, its events, the rig's bus log (bus logging).
    Mf4,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum RpcData {
    /// IEEE float32 (`FLOATING_POINT`).
    Float,
    /// int16 scaled to each channel's range (`SHORT_INTEGER`).
    Int16,
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// A record folder: a rig record's (bus.log, rig.json) for log, asc and blf; a loop
    /// record's (loop.csv, meta.json, model.toml) for rpc3 and mf4 (with the bus log where
    /// it has one).
    pub record: PathBuf,
    /// Whose frames (log, asc, blf).
    #[arg(long, value_enum)]
    pub side: Option<SideArg>,
    /// Interface name in a candump log (default: the one recorded).
    #[arg(long)]
    pub iface: Option<String>,
    #[arg(long, value_enum, default_value = "log")]
    pub format: FormatArg,
    /// rpc3: the ports, as loop.csv names them (`out:z.fz_n`) or bare (an output before an
    /// input); default every output.
    #[arg(long, value_delimiter = ',')]
    pub ports: Vec<String>,
    /// rpc3: how the samples are stored.
    #[arg(long, value_enum, default_value = "float")]
    pub rpc_data: RpcData,
    /// Output file (default: RECORD/<side>.log, .asc or .blf; RECORD/responses.rsp;
    /// RECORD/record.mf4).
    #[arg(long, short = 'o')]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

fn bar(quiet: bool, what: &str) -> ProgressBar {
    let b = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(0)
    };
    b.set_style(
        ProgressStyle::with_template("{prefix} [{bar:40}] {bytes}/{total_bytes} {bytes_per_sec}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    b.set_prefix(what.to_string());
    b
}

pub fn run(a: ExportArgs) -> anyhow::Result<()> {
    let (format, ext) = match a.format {
        FormatArg::Log => (Some(Format::Log), "log"),
        FormatArg::Asc => (Some(Format::Asc), "asc"),
        FormatArg::Blf => (Some(Format::Blf), "blf"),
        FormatArg::Rpc3 => (None, "rsp"),
        FormatArg::Mf4 => {
            let out = a.out.unwrap_or_else(|| a.record.join("record.mf4"));
            let b = bar(a.quiet, "mf4");
            let mut progress = |done: u64, total: u64| {
                b.set_length(total);
                b.set_position(done);
            };
            let e = leafhil::replay::export::mf4::export_mf4(&a.record, &out, &mut progress)?;
            b.finish_and_clear();
            println!(
                "{}: {} cycles, {} events, {} frames of the bus log (MDF 4.10)",
                out.display(),
                e.cycles,
                e.events,
                e.frames
            );
            if let Some(c) = e.cut {
                println!("  {} (the file comment says so)", c.note());
            }
            return Ok(());
        }
    };
    let Some(format) = format else {
        let data = match a.rpc_data {
            RpcData::Float => DataType::Float32,
            RpcData::Int16 => DataType::Int16,
        };
        let out = a
            .out
            .unwrap_or_else(|| a.record.join(format!("responses.{ext}")));
        let b = bar(a.quiet, "rpc3");
        let mut progress = |done: u64, total: u64| {
            b.set_length(total);
            b.set_position(done);
        };
        let e = export_rpc3(&a.record, &a.ports, data, &out, &mut progress)?;
        b.finish_and_clear();
        println!(
            "{}: {} channels × {} samples (RPC-III {})",
            out.display(),
            e.channels.len(),
            e.samples,
            match data {
                DataType::Float32 => "float32",
                DataType::Int16 => "int16",
            }
        );
        if let Some(c) = &e.cut {
            println!("  {} (its header's LEAFHIL_RECORD says so)", c.note());
        }
        if e.held > 0 {
            println!(
                "  {} cycles the record skipped (overruns) hold the cycle before",
                e.held
            );
        }
        return Ok(());
    };
    let Some(side) = a.side else {
        bail!(
            "--format {ext} exports one side of a rig record: give --side rig or --side emulator"
        );
    };
    let (side, side_name) = match side {
        SideArg::Rig => (Side::Rig, "rig"),
        SideArg::Emulator => (Side::Emulator, "emulator"),
    };
    let out = a
        .out
        .unwrap_or_else(|| a.record.join(format!("{side_name}.{ext}")));
    let b = bar(a.quiet, ext);
    let mut progress = |done: u64, total: u64| {
        b.set_length(total);
        b.set_position(done);
    };
    let e = export(
        &a.record,
        side,
        a.iface.as_deref(),
        format,
        &out,
        &mut progress,
    )?;
    b.finish_and_clear();
    println!(
        "{}: {} frames the {side_name} sent",
        out.display(),
        e.frames
    );
    if let Some(c) = &e.cut {
        println!("  {}", c.note());
    }
    Ok(())
}
