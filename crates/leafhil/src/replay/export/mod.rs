//! Exporting records in the formats other tools read. [`export`]: one side of a rig record
//! (the frames the rig or the emulator sent, from `bus.log` and `rig.json`) as a candump log
//! `canplayer -I` plays as it is, a Vector ASC log or a Vector BLF log. [`rpc3`]: a loop
//! record's ports as an RPC-III time history. [`mod@mf4`]: a whole record (loop, events, the
//! rig's bus log) as ASAM MDF 4.
//!
//! Every export streams: the record is read line by line and the output written as it goes
//! (an hour of a 1 kHz record never sits in memory), into a temporary file beside the
//! target that is renamed over it only when the export succeeded — a failed export leaves
//! no half file behind.

pub mod mf4;
pub mod rpc3;

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use thiserror::Error;

use super::record::{RIG_FORMAT, Side};
use super::trace::{CandumpItem, TraceError, parse_candump_line};
use crate::can::Frame;

/// Why a record could not be exported.
#[derive(Debug, Error)]
pub enum ExportError {
    /// A file of the record could not be read, or the output written.
    #[error("{}: {cause}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The operating system's error.
        cause: std::io::Error,
    },
    /// `rig.json` or `meta.json` is missing what the export needs, or is not the record's.
    #[error("{}: {reason}", file.display())]
    Meta {
        /// The file.
        file: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// `bus.log` does not read as a candump log.
    #[error(transparent)]
    Log(#[from] TraceError),
    /// A line of the record the target format cannot carry, or that is not a record's.
    #[error("{}:{line}: {reason}", file.display())]
    Unsupported {
        /// The record's file.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// Why.
        reason: String,
    },
    /// The output format's writer refused (a value it cannot hold).
    #[error("{}: {reason}", file.display())]
    Write {
        /// The output file.
        file: PathBuf,
        /// What it refused.
        reason: String,
    },
}

/// The log formats a rig record exports to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// candump `-L` (`(sec.usec) iface id#data`).
    Log,
    /// Vector ASC, `timestamps absolute` from the record's start.
    Asc,
    /// Vector BLF: classic frames as CAN messages (type 1), FD frames as CAN FD messages
    /// (type 100), Tx on channel 1, 1 ns time stamps from the record's start.
    Blf,
}

/// Reports how far an export has come: (bytes of the record read, its total).
pub type Progress<'a> = &'a mut dyn FnMut(u64, u64);

/// The output, written to `<out>.part` and renamed over `out` by [`Output::commit`].
pub(crate) struct Output {
    out: PathBuf,
    part: PathBuf,
    done: bool,
}

impl Output {
    pub fn create(out: &Path) -> Result<(Self, BufWriter<File>), ExportError> {
        let mut name = out.file_name().unwrap_or_default().to_os_string();
        name.push(".part");
        let part = out.with_file_name(name);
        let f = File::create(&part).map_err(|cause| ExportError::Io {
            file: part.clone(),
            cause,
        })?;
        Ok((
            Self {
                out: out.to_path_buf(),
                part,
                done: false,
            },
            BufWriter::with_capacity(1 << 20, f),
        ))
    }

    pub(crate) fn io(&self) -> impl Fn(std::io::Error) -> ExportError + '_ {
        |cause| ExportError::Io {
            file: self.out.clone(),
            cause,
        }
    }

    pub(crate) fn commit(mut self, mut w: BufWriter<File>) -> Result<(), ExportError> {
        w.flush().map_err(self.io())?;
        let f = w.into_inner().map_err(|e| ExportError::Io {
            file: self.out.clone(),
            cause: e.into_error(),
        })?;
        f.sync_all().map_err(self.io())?;
        std::fs::rename(&self.part, &self.out).map_err(self.io())?;
        self.done = true;
        Ok(())
    }
}

impl Drop for Output {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_file(&self.part);
        }
    }
}

/// Reads `r` to its end line by line, numbering from `first` + 1: `f(n, line)` for each;
/// `report(bytes read)` every 65 536 lines and at the end. Returns the bytes read.
pub(crate) fn each_line(
    r: &mut impl BufRead,
    file: &Path,
    first: usize,
    mut report: impl FnMut(u64),
    mut f: impl FnMut(usize, &str) -> Result<(), ExportError>,
) -> Result<u64, ExportError> {
    let mut line = String::new();
    let (mut n, mut read) = (first, 0u64);
    loop {
        line.clear();
        let got = r.read_line(&mut line).map_err(|cause| ExportError::Io {
            file: file.to_path_buf(),
            cause,
        })?;
        if got == 0 {
            break;
        }
        n += 1;
        read += got as u64;
        if n % 65_536 == 0 {
            report(read);
        }
        f(n, &line)?;
    }
    report(read);
    Ok(read)
}

/// A loop record's `loop.csv`, open after its header.
pub(crate) struct LoopCsv {
    /// The file.
    pub path: PathBuf,
    /// Reading on from the first row. Read its rows through [`LoopCsv::rows`]: a cut-short
    /// record's torn last row is past them.
    pub r: BufReader<File>,
    /// The header's column names (`cycle`, `t_ns`, `in:…`, `out:…`).
    pub head: Vec<String>,
    /// The header line's length \[bytes\]: where the rows start.
    pub head_bytes: u64,
    /// Where the whole rows end \[bytes\]: the file's size, or before a killed run's torn
    /// last row.
    pub size: u64,
    /// The run was never finalised (see [`CutShort`]).
    pub cut: Option<CutShort>,
}

impl LoopCsv {
    /// The whole rows from where `r` is (after the header) on: a reader that ends before a
    /// torn last row.
    pub fn rows(r: &mut BufReader<File>, head_bytes: u64, size: u64) -> impl BufRead + '_ {
        std::io::Read::take(r, size.saturating_sub(head_bytes))
    }
}

/// A record whose run was never finalised (killed, an emergency stop, a power loss): its
/// whole rows are exported, a torn last row (cut off inside, or of the wrong width) left out,
/// and every export says so where its readers look.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CutShort {
    /// The torn last row's line in `loop.csv`, if there was one.
    pub torn_line: Option<usize>,
}

impl CutShort {
    /// What an export's comment says of it (at most 96 characters: an RPC-III value).
    pub fn note(&self) -> String {
        match self.torn_line {
            Some(_) => {
                "CUT SHORT: run never finalised (killed); to its last whole row, torn row left out"
                    .into()
            }
            None => "CUT SHORT: run never finalised (killed); every row it wrote is here".into(),
        }
    }
}

/// Where the whole rows of an unfinalised `loop.csv` of `size` bytes and `width` columns end,
/// and the torn last row's line if one is left out: the end of the last complete line, one
/// line less if that line has the wrong width. Reads only the file's tail.
fn whole_end(
    file: &mut File,
    path: &Path,
    (head_bytes, size, width): (u64, u64, usize),
) -> Result<(u64, Option<usize>), ExportError> {
    use std::io::{Read, Seek, SeekFrom};
    let io = |cause| ExportError::Io {
        file: path.to_path_buf(),
        cause,
    };
    // A row is a few kB; 4 MiB holds the last two of any record leafhil writes.
    let from = size.saturating_sub(4 << 20).max(head_bytes);
    file.seek(SeekFrom::Start(from)).map_err(io)?;
    let mut tail = Vec::new();
    Read::take(&mut *file, size - from)
        .read_to_end(&mut tail)
        .map_err(io)?;
    let mut lines_before = || -> Result<usize, ExportError> {
        // Only for the message: the torn row's line, counted over the whole file once.
        let mut n = 0usize;
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        let mut buf = vec![0u8; 1 << 20];
        loop {
            let got = file.read(&mut buf).map_err(io)?;
            if got == 0 {
                return Ok(n);
            }
            n += buf[..got].iter().filter(|&&b| b == b'\n').count();
        }
    };
    let end = tail.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    if end < tail.len() {
        // A partial row with no end of line.
        return Ok((from + end as u64, Some(lines_before()? + 1)));
    }
    let body = &tail[..end.saturating_sub(1)];
    let start = body.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let last = &body[start..];
    let cols = last.iter().filter(|&&b| b == b',').count() + 1;
    if from + (start as u64) >= head_bytes && !last.is_empty() && cols != width {
        return Ok((from + start as u64, Some(lines_before()?)));
    }
    Ok((size, None))
}

/// Opens `dir/loop.csv` (size-bounded) and reads its header, which must be a loop record's.
pub(crate) fn open_loop_csv(dir: &Path) -> Result<LoopCsv, ExportError> {
    let path = dir.join("loop.csv");
    let io = |cause| ExportError::Io {
        file: path.clone(),
        cause,
    };
    let file = crate::files::open_bounded(&path, crate::files::MAX_TRACE_BYTES).map_err(io)?;
    let size = file.metadata().map(|m| m.len()).unwrap_or(0);
    let mut r = BufReader::with_capacity(1 << 20, file);
    let mut header = String::new();
    r.read_line(&mut header).map_err(io)?;
    let head: Vec<String> = header.trim_end().split(',').map(String::from).collect();
    if head.len() < 2 || head[0] != "cycle" || head[1] != "t_ns" {
        return Err(ExportError::Unsupported {
            file: path,
            line: 1,
            reason: "not a loop record's header (`cycle,t_ns,…`)".into(),
        });
    }
    let head_bytes = header.len() as u64;
    let finalised = read_json(&dir.join("meta.json"))?.get("rows").is_some();
    let (size, cut) = if finalised {
        (size, None)
    } else {
        let (end, torn_line) = whole_end(r.get_mut(), &path, (head_bytes, size, head.len()))?;
        // Back to the first row: the tail's reads moved the file, not the buffer.
        let mut file = r.into_inner();
        std::io::Seek::seek(&mut file, std::io::SeekFrom::Start(head_bytes)).map_err(io)?;
        r = BufReader::with_capacity(1 << 20, file);
        (end, Some(CutShort { torn_line }))
    };
    Ok(LoopCsv {
        path,
        r,
        head,
        head_bytes,
        size,
        cut,
    })
}

/// A JSON file of a record (`meta.json`, `rig.json`), size-bounded.
pub(crate) fn read_json(p: &Path) -> Result<serde_json::Value, ExportError> {
    let t =
        crate::files::read_text_bounded(p, crate::files::MAX_CONFIG_BYTES).map_err(|cause| {
            ExportError::Io {
                file: p.to_path_buf(),
                cause,
            }
        })?;
    serde_json::from_str(&t).map_err(|e| ExportError::Meta {
        file: p.to_path_buf(),
        reason: format!("not JSON: {e}"),
    })
}

/// A loop record's step \[ns\] (`meta.json`) and its model (`model.toml`), whose ports name
/// the units.
pub(crate) fn loop_meta(dir: &Path) -> Result<(u64, Box<dyn crate::model::Model>), ExportError> {
    let mp = dir.join("meta.json");
    let meta = read_json(&mp)?;
    let step_ns = meta["step_ns"]
        .as_u64()
        .filter(|&s| s > 0)
        .ok_or_else(|| ExportError::Meta {
            file: mp.clone(),
            reason: "no `step_ns` (a whole number of ns > 0): not a loop record".into(),
        })?;
    // The model as the record's format built it (a format-3 spring is summed, without
    // per-leaf outputs): its ports are loop.csv's columns.
    let defaults = super::record::LOOP_FORMATS
        .iter()
        .find(|(f, _)| meta["format"] == *f)
        .map(|&(_, d)| d)
        .ok_or_else(|| ExportError::Meta {
            file: mp.clone(),
            reason: format!(
                "format {}: not a loop record format this leafhil reads",
                meta["format"]
            ),
        })?;
    let model_path = dir.join("model.toml");
    let model = crate::config::load_with(&model_path, defaults)
        .map_err(|e| ExportError::Meta {
            file: model_path.clone(),
            reason: e.to_string(),
        })?
        .into_model();
    Ok((step_ns, model))
}

/// What `rig.json` says.
pub(crate) struct RigMeta {
    /// The IDs (and 29-bit flags) the side asked for sent.
    pub ids: Vec<(u32, bool)>,
    /// The record's start \[ns since the Unix epoch\].
    pub epoch_ns: u64,
    /// The interface its log names.
    pub iface: String,
    /// The replay finished; false for one that was killed (its log may end in a torn line).
    /// A record from before the flag was written was always finished.
    pub finished: bool,
}

/// A rig record's `rig.json`, read for one side.
pub(crate) fn rig_meta(dir: &Path, side: Side) -> Result<RigMeta, ExportError> {
    let mp = dir.join("rig.json");
    let meta = read_json(&mp)?;
    let bad = |reason: String| ExportError::Meta {
        file: mp.clone(),
        reason,
    };
    if meta["format"] != RIG_FORMAT {
        return Err(bad(format!(
            "format {}: expected \"{RIG_FORMAT}\"",
            meta["format"]
        )));
    }
    let key = match side {
        Side::Rig => "rig_tx_ids",
        Side::Emulator => "emulator_tx_ids",
    };
    let ids: Vec<(u32, bool)> = meta[key]
        .as_array()
        .ok_or_else(|| bad(format!("no `{key}` list")))?
        .iter()
        .map(|v| {
            let s = v.as_str().unwrap_or("");
            u32::from_str_radix(s, 16)
                .ok()
                .filter(|_| s.len() == 3 || s.len() == 8)
                .map(|id| (id, s.len() == 8))
                .ok_or_else(|| bad(format!("`{key}`: `{v}` is not a candump ID")))
        })
        .collect::<Result<_, _>>()?;
    let epoch_ns = meta["epoch_ns"]
        .as_u64()
        .ok_or_else(|| bad("no `epoch_ns`".into()))?;
    let iface = meta["iface"]
        .as_str()
        .ok_or_else(|| bad("no `iface`".into()))?
        .to_string();
    let finished = match &meta["finished"] {
        serde_json::Value::Null => true,
        v => v
            .as_bool()
            .ok_or_else(|| bad(format!("`finished`: `{v}` is not true or false")))?,
    };
    Ok(RigMeta {
        ids,
        epoch_ns,
        iface,
        finished,
    })
}

/// A rig record's `bus.log` line by line, as [`each_line`]. A replay that never finished
/// (killed) may have left its last line torn, with no end of line: that line is left out,
/// never read as a frame, and its number returned.
pub(crate) fn each_log_line(
    r: &mut impl BufRead,
    file: &Path,
    finished: bool,
    report: impl FnMut(u64),
    mut f: impl FnMut(usize, &str) -> Result<(), ExportError>,
) -> Result<Option<usize>, ExportError> {
    let mut torn = None;
    each_line(r, file, 0, report, |li, line| {
        if !finished && !line.ends_with('\n') {
            torn = Some(li);
            return Ok(());
        }
        f(li, line)
    })?;
    Ok(torn)
}

/// What a side's export wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SideExport {
    /// Frames written.
    pub frames: usize,
    /// The replay never finished (killed): exported to its log's last whole line.
    pub cut: Option<ReplayCutShort>,
}

/// A rig record whose replay was killed: its `rig.json` was never finished.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReplayCutShort {
    /// The torn last line of `bus.log`, left out, if there was one.
    pub torn_line: Option<usize>,
}

impl ReplayCutShort {
    /// What the command line says of it.
    pub fn note(&self) -> String {
        match self.torn_line {
            Some(l) => format!(
                "CUT SHORT: the replay never finished (killed); bus.log to its last whole line, \
                 line {l} torn and left out"
            ),
            None => {
                "CUT SHORT: the replay never finished (killed); every line its bus.log holds".into()
            }
        }
    }
}

/// One side of the rig record in `dir` written to `out` in `format`; `iface` renames the
/// interface of a candump log (default: the one the record names). A killed replay's record
/// is exported to its log's last whole line, and says so.
pub fn export(
    dir: &Path,
    side: Side,
    iface: Option<&str>,
    format: Format,
    out: &Path,
    progress: Progress,
) -> Result<SideExport, ExportError> {
    let RigMeta {
        ids,
        epoch_ns,
        iface: rec_iface,
        finished,
    } = rig_meta(dir, side)?;
    let iface = iface.unwrap_or(&rec_iface);
    let lp = dir.join("bus.log");
    let log = crate::files::open_bounded(&lp, crate::files::MAX_TRACE_BYTES).map_err(|cause| {
        ExportError::Io {
            file: lp.clone(),
            cause,
        }
    })?;
    let total = log.metadata().map(|m| m.len()).unwrap_or(0);
    let mut log = BufReader::with_capacity(1 << 20, log);
    let (output, w) = Output::create(out)?;
    let io = output.io();
    let t0_us = epoch_ns / 1000;
    let mut sink = match format {
        Format::Log => Sink::Log(w),
        Format::Asc => {
            let mut w = w;
            let date = asc_date(epoch_ns);
            write!(
                w,
                "date {date}\nbase hex  timestamps absolute\ninternal events logged\n\
                 // version 9.0.0\nBegin Triggerblock {date}\n   0.000000 Start of measurement\n"
            )
            .map_err(&io)?;
            Sink::Asc(w)
        }
        Format::Blf => Sink::Blf(
            leafhil_formats::blf::Writer::new(w, epoch_ns / 1_000_000).map_err(|e| {
                ExportError::Write {
                    file: out.to_path_buf(),
                    reason: e.to_string(),
                }
            })?,
        ),
    };
    let start_ms_ns = (epoch_ns / 1_000_000) * 1_000_000;
    let mut n = 0;
    let torn = each_log_line(
        &mut log,
        &lp,
        finished,
        |read| progress(read, total),
        |li, line| {
            let Some(CandumpItem::Data { t_us, frame: f }) = parse_candump_line(&lp, li, line)?
            else {
                return Ok(());
            };
            if !ids.contains(&(f.raw_id(), f.is_extended())) {
                return Ok(());
            }
            n += 1;
            sink.frame(&lp, li, iface, (t_us, t0_us, start_ms_ns), &f, out)
        },
    )?;
    let w = match sink {
        Sink::Log(w) => w,
        Sink::Asc(mut w) => {
            w.write_all(b"End TriggerBlock\n").map_err(&io)?;
            w
        }
        Sink::Blf(b) => {
            b.finish()
                .map_err(|e| ExportError::Write {
                    file: out.to_path_buf(),
                    reason: e.to_string(),
                })?
                .0
        }
    };
    drop(io);
    output.commit(w)?;
    Ok(SideExport {
        frames: n,
        cut: (!finished).then_some(ReplayCutShort { torn_line: torn }),
    })
}

enum Sink {
    Log(BufWriter<File>),
    Asc(BufWriter<File>),
    Blf(leafhil_formats::blf::Writer<BufWriter<File>>),
}

impl Sink {
    /// Writes one frame; `t` is (its time, the record's start in µs, the start's whole ms in
    /// ns).
    fn frame(
        &mut self,
        lp: &Path,
        li: usize,
        iface: &str,
        (t_us, t0_us, start_ms_ns): (u64, u64, u64),
        f: &Frame,
        out: &Path,
    ) -> Result<(), ExportError> {
        let io = |cause| ExportError::Io {
            file: out.to_path_buf(),
            cause,
        };
        match self {
            Sink::Log(w) => writeln!(
                w,
                "({}.{:06}) {iface} {}",
                t_us / 1_000_000,
                t_us % 1_000_000,
                crate::can::frame::candump_text(f)
            )
            .map_err(io),
            Sink::Asc(w) => {
                if f.is_fd() {
                    return Err(ExportError::Unsupported {
                        file: lp.to_path_buf(),
                        line: li,
                        reason: "CAN FD frames are not exported to ASC: use --format log or blf"
                            .into(),
                    });
                }
                let id = if f.is_extended() {
                    format!("{:X}x", f.raw_id())
                } else {
                    format!("{:X}", f.raw_id())
                };
                let rel = t_us.saturating_sub(t0_us);
                write!(
                    w,
                    "{:>4}.{:06} 1  {id:<15} Tx   d {}",
                    rel / 1_000_000,
                    rel % 1_000_000,
                    f.data().len()
                )
                .map_err(io)?;
                for b in f.data() {
                    write!(w, " {b:02X}").map_err(io)?;
                }
                writeln!(w).map_err(io)
            }
            Sink::Blf(b) => {
                let t_ns = t_us.saturating_mul(1000).saturating_sub(start_ms_ns);
                let m = leafhil_formats::blf::CanMessage::new(
                    t_ns,
                    1,
                    (f.raw_id(), f.is_extended()),
                    f.is_fd(),
                    f.data(),
                )
                .and_then(|m| b.push(&m));
                m.map_err(|e| ExportError::Write {
                    file: out.to_path_buf(),
                    reason: format!("{}:{li}: {e}", lp.display()),
                })
            }
        }
    }
}

/// `Mon Dec 14 10:00:00.000 pm 2026` (UTC), the ASC header's date.
fn asc_date(epoch_ns: u64) -> String {
    let secs = epoch_ns / 1_000_000_000;
    let ms = (epoch_ns / 1_000_000) % 1000;
    let days = (secs / 86_400) as i64;
    let sod = secs % 86_400;
    let (y, m, d) = leafhil_formats::time::civil_of_days(days);
    const WD: [&str; 7] = ["Thu", "Fri", "Sat", "Sun", "Mon", "Tue", "Wed"];
    const MON: [&str; 12] = [
        "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
    ];
    let (h, mi, s) = (sod / 3600, (sod / 60) % 60, sod % 60);
    let (h12, ampm) = match h {
        0 => (12, "am"),
        1..=11 => (h, "am"),
        12 => (12, "pm"),
        _ => (h - 12, "pm"),
    };
    format!(
        "{} {} {d:02} {h12:02}:{mi:02}:{s:02}.{ms:03} {ampm} {y}",
        WD[usize::try_from(days.rem_euclid(7)).unwrap_or(0)],
        MON[(m as usize).clamp(1, 12) - 1]
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn asc_date_is_the_calendar_date() {
        // 2026-12-14 22:03:26.5 UTC, a Monday.
        let ns = 1_797_285_806_500_000_000u64;
        assert_eq!(super::asc_date(ns), "Mon Dec 14 10:03:26.500 pm 2026");
        assert_eq!(super::asc_date(0), "Thu Jan 01 12:00:00.000 am 1970");
    }
}
