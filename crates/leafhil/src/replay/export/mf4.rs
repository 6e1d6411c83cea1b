//! A record as an ASAM MDF 4.10 file (what asammdf, CANape, INCA and DIAdem open):
//!
//! - group `loop`: the time master `t` \[s\] (the loop's `t_ns`), `cycle` and `t_ns` as
//!   integers, then every `loop.csv` column — `in:z.z_mm`, `out:z.fz_n`, … — as float64 with
//!   the model port's unit and a comment; the values are `loop.csv`'s, bit for bit;
//! - each line of `events.csv` (live tuning, faults, model swaps) as an MDF marker event at its
//!   cycle's time;
//! - where the record has the rig's bus log (`bus.log`, `rig.json`), group `CAN1` as ASAM MDF
//!   bus logging: `Timestamp` \[s\] from the rig record's start and a `CAN_DataFrame` of
//!   `.BusChannel`, `.ID`, `.IDE`, `.DLC`, `.DataLength`, `.DataBytes` (8 bytes, or 64 when the
//!   log holds CAN FD), `.Dir` (1 = sent by the rig, 0 = the emulator's), `.EDL`, `.BRS`,
//!   which a reader decodes with the DBC.
//!
//! Streams both files (one pass over `loop.csv`, two over `bus.log`: the first finds whether
//! it holds CAN FD), written to a `.part` file renamed at the end.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::Path;

use leafhil_formats::mf4::{BusSource, Channel, Group, Kind, Writer};

use super::{
    ExportError, LoopCsv, Output, Progress, RigMeta, each_line, each_log_line, loop_meta,
    open_loop_csv, rig_meta,
};
use crate::replay::record::Side;
use crate::replay::trace::{CandumpItem, parse_candump_line};

/// What an MF4 export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Mf4Export {
    /// Cycles in the loop group.
    pub cycles: u64,
    /// Frames in the bus-logging group (none without a bus log).
    pub frames: u64,
    /// Events written as markers.
    pub events: usize,
    /// The run was never finalised: exported to its last whole row (the file comment says
    /// so).
    pub cut: Option<super::CutShort>,
}

/// `events.csv` as (cycle, marker name, comment), in the file's order.
fn events(dir: &Path) -> Result<Vec<(u64, String, String)>, ExportError> {
    let ep = dir.join("events.csv");
    if !ep.exists() {
        return Ok(Vec::new());
    }
    let text =
        crate::files::read_text_bounded(&ep, crate::files::MAX_TRACE_BYTES).map_err(|cause| {
            ExportError::Io {
                file: ep.clone(),
                cause,
            }
        })?;
    let mut out = Vec::new();
    for (li, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let cycle = (f.len() == 5).then(|| f[0].parse::<u64>().ok()).flatten();
        let Some(cycle) = cycle else {
            return Err(ExportError::Unsupported {
                file: ep.clone(),
                line: li + 1,
                reason: "expected `cycle,name,old,new,who`".into(),
            });
        };
        out.push((
            cycle,
            f[1].to_string(),
            format!("cycle {cycle}: {} {} → {} by {}", f[1], f[2], f[3], f[4]),
        ));
    }
    Ok(out)
}

/// The record in `dir` written to `out` as MF4.
pub fn export_mf4(dir: &Path, out: &Path, progress: Progress) -> Result<Mf4Export, ExportError> {
    let (step_ns, model) = loop_meta(dir)?;
    let rig = if dir.join("rig.json").exists() && dir.join("bus.log").exists() {
        Some(rig_meta(dir, Side::Rig)?)
    } else {
        None
    };
    let epoch_ns = rig.as_ref().map_or(0, |r| r.epoch_ns);
    let mut lc = open_loop_csv(dir)?;
    let log_len = rig
        .as_ref()
        .and_then(|_| std::fs::metadata(dir.join("bus.log")).ok())
        .map_or(0, |m| m.len());
    let sizes = Sizes {
        loop_len: lc.size,
        log_len,
        total: lc.size + 2 * log_len,
    };
    let chans = loop_channels(&lc.head, model.as_ref(), &lc.path)?;
    let (output, w) = Output::create(out)?;
    let refused = refused(out);
    let comment = match &lc.cut {
        Some(c) => format!("leafhil record {} — {}", dir.display(), c.note()),
        None => format!("leafhil record {}", dir.display()),
    };
    let mut mw = Writer::new(w, epoch_ns, &comment).map_err(refused)?;
    mw.begin(Group {
        name: "loop".into(),
        comment: format!("the loop's record: one row per cycle, step {step_ns} ns"),
        master: "t".into(),
        channels: chans,
        bus: None,
    })
    .map_err(refused)?;
    let mut evs = events(dir)?;
    evs.sort_by_key(|e| e.0);
    let (cycles, ev_t) = loop_rows(&mut mw, &mut lc, &evs, out, sizes, progress)?;
    mw.end().map_err(refused)?;
    for (e, t) in evs.iter().zip(&ev_t) {
        let t_ns = t.unwrap_or(e.0 * step_ns);
        mw.event(t_ns as f64 * 1e-9, &e.1, &e.2);
    }
    let frames = match rig {
        Some(rig) => bus_group(&mut mw, dir, out, rig, sizes, progress)?,
        None => 0,
    };
    progress(sizes.total, sizes.total);
    let w = mw.finish().map_err(refused)?;
    output.commit(w)?;
    Ok(Mf4Export {
        cycles,
        frames,
        events: evs.len(),
        cut: lc.cut,
    })
}

/// The MF4 writer an export writes through.
type Mf4Writer = Writer<BufWriter<File>>;

/// The sizes the progress is reported against \[bytes\]: `loop.csv`, `bus.log` (read twice),
/// and all.
#[derive(Debug, Clone, Copy)]
struct Sizes {
    loop_len: u64,
    log_len: u64,
    total: u64,
}

/// The writer's refusal, as the export's error on `out`.
fn refused(out: &Path) -> impl Fn(leafhil_formats::mf4::Mf4Error) -> ExportError + Copy + '_ {
    move |e| ExportError::Write {
        file: out.to_path_buf(),
        reason: e.to_string(),
    }
}

/// The `loop` group's channels for `loop.csv`'s header `head` (file `lp`): `cycle`, `t_ns`,
/// then each column with its port's unit in `model`.
fn loop_channels(
    head: &[String],
    model: &dyn crate::model::Model,
    lp: &Path,
) -> Result<Vec<Channel>, ExportError> {
    let mut chans = vec![
        Channel::new("cycle", "", "the loop's cycle number", Kind::Uint(8)),
        Channel::new(
            "t_ns",
            "ns",
            "the cycle's deadline since the start",
            Kind::Uint(8),
        ),
    ];
    for h in &head[2..] {
        let (side, name) = h.split_once(':').unwrap_or(("", h));
        let (ports, what) = match side {
            "in" => (model.inputs(), "input: the command the loop used"),
            "out" => (model.outputs(), "output: what the model produced"),
            _ => {
                return Err(ExportError::Unsupported {
                    file: lp.to_path_buf(),
                    line: 1,
                    reason: format!("column `{h}` is neither `in:` nor `out:`"),
                });
            }
        };
        let unit = ports.iter().find(|p| p.name == name).map_or("", |p| p.unit);
        chans.push(Channel::new(
            h,
            unit,
            &format!("{what}, port {name}"),
            Kind::F64,
        ));
    }
    Ok(chans)
}

/// `loop.csv`'s rows (from `lc`) as the `loop` group's records; events `evs` (in cycle
/// order) each take the time of the first row at or after its cycle. Returns the rows
/// written and the events' times.
fn loop_rows(
    mw: &mut Mf4Writer,
    lc: &mut LoopCsv,
    evs: &[(u64, String, String)],
    out: &Path,
    sizes: Sizes,
    progress: Progress,
) -> Result<(u64, Vec<Option<u64>>), ExportError> {
    let refused = refused(out);
    let (lp, head, hlen) = (&lc.path, &lc.head, lc.head_bytes);
    let mut ev_t: Vec<Option<u64>> = vec![None; evs.len()];
    let mut next_ev = 0;
    let width = head.len();
    let mut rec = Vec::with_capacity(8 * (width + 1));
    let mut cycles = 0u64;
    let size = lc.size;
    each_line(
        &mut LoopCsv::rows(&mut lc.r, hlen, size),
        lp,
        1,
        |read| progress(hlen + read, sizes.total),
        |li, line| {
            let bad = |reason: String| ExportError::Unsupported {
                file: lp.clone(),
                line: li,
                reason,
            };
            let f: Vec<&str> = line.trim_end().split(',').collect();
            if f.len() != width {
                return Err(bad(format!("{} fields, the header has {width}", f.len())));
            }
            let cycle: u64 = f[0].parse().map_err(|_| bad(format!("cycle `{}`", f[0])))?;
            let t_ns: u64 = f[1].parse().map_err(|_| bad(format!("t_ns `{}`", f[1])))?;
            rec.clear();
            rec.extend_from_slice(&(t_ns as f64 * 1e-9).to_le_bytes());
            rec.extend_from_slice(&cycle.to_le_bytes());
            rec.extend_from_slice(&t_ns.to_le_bytes());
            for (h, v) in head[2..].iter().zip(&f[2..]) {
                let x: f64 = v
                    .parse()
                    .map_err(|_| bad(format!("`{h}` = `{v}` is not a number")))?;
                rec.extend_from_slice(&x.to_le_bytes());
            }
            mw.record(&rec).map_err(refused)?;
            cycles += 1;
            while next_ev < evs.len() && evs[next_ev].0 <= cycle {
                // An event of a cycle the record lost takes the next recorded cycle's time.
                ev_t[next_ev] = Some(t_ns);
                next_ev += 1;
            }
            Ok(())
        },
    )?;
    Ok((cycles, ev_t))
}

/// The members of ASAM MDF bus logging's `CAN_DataFrame`, its data `nbytes` wide.
fn can_frame_members(nbytes: u32) -> Vec<Channel> {
    let m = |n: &str, k: Kind, c: &str| Channel::new(&format!("CAN_DataFrame.{n}"), "", c, k);
    vec![
        m("BusChannel", Kind::Uint(1), "the bus: 1"),
        m("ID", Kind::Uint(4), "the CAN identifier"),
        m("IDE", Kind::Uint(1), "1: a 29-bit identifier"),
        m("DLC", Kind::Uint(1), "the data length code"),
        m("DataLength", Kind::Uint(1), "data bytes"),
        m("DataBytes", Kind::Bytes(nbytes), "the data, zero-padded"),
        m(
            "Dir",
            Kind::Uint(1),
            "1: sent by the rig (Tx), 0: by the emulator (Rx)",
        ),
        m("EDL", Kind::Uint(1), "1: a CAN FD frame"),
        m("BRS", Kind::Uint(1), "1: CAN FD bit-rate switch"),
    ]
}

/// The rig's bus log (`bus.log` in `dir`, the rig's `rig` meta) as group `CAN1`, ASAM MDF
/// bus logging. Returns the frames written.
fn bus_group(
    mw: &mut Mf4Writer,
    dir: &Path,
    out: &Path,
    RigMeta {
        ids: rig_ids,
        epoch_ns,
        iface,
        finished,
    }: RigMeta,
    sizes: Sizes,
    progress: Progress,
) -> Result<u64, ExportError> {
    let refused = refused(out);
    let Sizes {
        loop_len,
        log_len,
        total,
    } = sizes;
    let io = |file: &Path| {
        let file = file.to_path_buf();
        move |cause| ExportError::Io {
            file: file.clone(),
            cause,
        }
    };
    let mut frames = 0u64;
    let mut rec = Vec::with_capacity(128);
    let bp = dir.join("bus.log");
    // Pass 1: does the log hold CAN FD (the data field's width)?
    let mut fd = false;
    let open = || std::fs::File::open(&bp).map(|f| BufReader::with_capacity(1 << 20, f));
    let torn = each_log_line(
        &mut open().map_err(io(&bp))?,
        &bp,
        finished,
        |read| progress(loop_len + read, total),
        |li, line| {
            if let Some(CandumpItem::Data { frame, .. }) = parse_candump_line(&bp, li, line)? {
                fd |= frame.is_fd();
            }
            Ok(())
        },
    )?;
    let nbytes = if fd { 64 } else { 8 };
    let members = can_frame_members(nbytes);
    let frame_bytes: u32 = members.iter().map(|c| c.kind.size()).sum();
    mw.begin(Group {
        name: "CAN1".into(),
        comment: format!(
            "the rig's bus log ({iface}), as ASAM MDF bus logging{}",
            torn.map_or(String::new(), |l| format!(
                "; its replay was killed: line {l} torn, left out"
            ))
        ),
        master: "Timestamp".into(),
        channels: vec![Channel {
            members,
            ..Channel::new(
                "CAN_DataFrame",
                "",
                "a CAN data frame",
                Kind::Bytes(frame_bytes),
            )
        }],
        bus: Some(BusSource {
            name: "CAN1".into(),
            path: iface.clone(),
        }),
    })
    .map_err(refused)?;
    each_log_line(
        &mut open().map_err(io(&bp))?,
        &bp,
        finished,
        |read| progress(loop_len + log_len + read, total),
        |li, line| {
            let Some(CandumpItem::Data { t_us, frame: f }) = parse_candump_line(&bp, li, line)?
            else {
                return Ok(());
            };
            let t = (i128::from(t_us) * 1000 - i128::from(epoch_ns)) as f64 * 1e-9;
            let len = f.data().len();
            let dlc = crate::can::frame::dlc_of_len(len).unwrap_or(15);
            rec.clear();
            rec.extend_from_slice(&t.to_le_bytes());
            rec.push(1);
            rec.extend_from_slice(&f.raw_id().to_le_bytes());
            rec.push(u8::from(f.is_extended()));
            rec.push(dlc);
            rec.push(u8::try_from(len).unwrap_or(64));
            let at = rec.len();
            rec.extend_from_slice(f.data());
            rec.resize(at + nbytes as usize, 0);
            rec.push(u8::from(rig_ids.contains(&(f.raw_id(), f.is_extended()))));
            rec.push(u8::from(f.is_fd()));
            rec.push(u8::from(f.is_fd()));
            mw.record(&rec).map_err(refused)?;
            frames += 1;
            Ok(())
        },
    )?;
    mw.end().map_err(refused)?;
    Ok(frames)
}
