//! Recorded traces: CSV time series (`time [s]`, then `port [unit]` columns of the model's
//! command ports) and CAN logs — candump (`(sec.usec) iface id#data`, what `canplayer`
//! plays), Vector ASC and BLF — decoded through the DBC. Both become a [`Stimulus`] indexed by tick. Every error names the
//! file and the line.

use std::path::{Path, PathBuf};

use thiserror::Error;

use super::loadcase::MAX_DURATION_S;
use super::rig::Stimulus;
use crate::can::Frame;
use crate::can::map::same_unit;
use crate::can::map::{CanMap, RxOutcome};

/// Why a trace cannot be played; `Bad` names the line.
#[derive(Debug, Error)]
pub enum TraceError {
    /// The file could not be read.
    #[error("{file}: cannot read: {cause}")]
    Read {
        /// The trace file.
        file: PathBuf,
        /// The operating system's error.
        cause: std::io::Error,
    },
    /// A binary file (BLF, RPC-III) that does not read: the reason names the byte offset or
    /// the object.
    #[error("{file}: {reason}")]
    Binary {
        /// The trace file.
        file: PathBuf,
        /// What is wrong and where.
        reason: String,
    },
    /// A trace's side file (an RPC-III channel map) is wrong: file, line, key and value.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A line that does not parse, or a trace that cannot be played (too short, time going back).
    #[error("{file}:{line}: {reason}")]
    Bad {
        /// The trace file.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong, with the value.
        reason: String,
    },
}

fn bad(file: &Path, line: usize, reason: impl Into<String>) -> TraceError {
    TraceError::Bad {
        file: file.to_path_buf(),
        line,
        reason: reason.into(),
    }
}

/// A binary trace opened for streaming (size-bounded, regular files only), and its length
/// \[bytes\].
pub(crate) fn open_binary(path: &Path) -> Result<(std::fs::File, u64), TraceError> {
    let file =
        crate::files::open_bounded(path, crate::files::MAX_TRACE_BYTES).map_err(|cause| {
            TraceError::Read {
                file: path.to_path_buf(),
                cause,
            }
        })?;
    let len = file.metadata().map(|m| m.len()).unwrap_or(0);
    Ok((file, len))
}

pub(crate) fn read(path: &Path) -> Result<String, TraceError> {
    crate::files::read_text_bounded(path, crate::files::MAX_TRACE_BYTES).map_err(|source| {
        TraceError::Read {
            file: path.to_path_buf(),
            cause: source,
        }
    })
}

/// A CSV trace resampled per tick by linear interpolation.
pub struct CsvTrace {
    times: Vec<f64>,
    cols: Vec<(usize, Vec<f64>)>,
    dt: f64,
    cursor: usize,
}

/// `name [unit]` → (name, unit).
fn split_header(h: &str) -> Option<(&str, &str)> {
    let h = h.trim();
    let open = h.rfind('[')?;
    let unit = h[open + 1..].strip_suffix(']')?;
    Some((h[..open].trim(), unit.trim()))
}

/// The command port (index into `ports`) trace column header `h` (on line `hl`) names, its
/// unit the port's.
fn column_port(
    path: &Path,
    hl: usize,
    h: &str,
    ports: &[(&str, &str)],
) -> Result<usize, TraceError> {
    let (name, unit) = split_header(h).ok_or_else(|| {
        bad(
            path,
            hl,
            format!("column `{}` has no unit: write `name [unit]`", h.trim()),
        )
    })?;
    let (pi, pu) = ports
        .iter()
        .enumerate()
        .find(|(_, (n, _))| *n == name)
        .map(|(i, (_, u))| (i, *u))
        .ok_or_else(|| {
            let known: Vec<&str> = ports.iter().map(|(n, _)| *n).collect();
            bad(
                path,
                hl,
                format!(
                    "unknown column `{name}`: not a command port ({})",
                    known.join(", ")
                ),
            )
        })?;
    if !same_unit(unit, pu) {
        return Err(bad(
            path,
            hl,
            format!("column `{name}` in `{unit}`, but the port is in `{pu}`"),
        ));
    }
    Ok(pi)
}

impl CsvTrace {
    /// Parses a CSV trace against the model's command ports `(name, unit)`.
    pub fn parse(
        path: &Path,
        text: &str,
        ports: &[(&str, &str)],
        dt: f64,
    ) -> Result<Self, TraceError> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'));
        let (hl, header) = lines.next().ok_or_else(|| bad(path, 1, "empty trace"))?;
        let heads: Vec<&str> = header.split(',').collect();
        let (tname, tunit) = split_header(heads[0]).ok_or_else(|| {
            bad(
                path,
                hl + 1,
                format!("column `{}` has no unit: write `time [s]`", heads[0].trim()),
            )
        })?;
        if tname != "time" || tunit != "s" {
            return Err(bad(
                path,
                hl + 1,
                format!(
                    "the first column must be `time [s]`, not `{}`",
                    heads[0].trim()
                ),
            ));
        }
        let mut cols = Vec::new();
        for h in &heads[1..] {
            cols.push((column_port(path, hl + 1, h, ports)?, Vec::new()));
        }
        let mut times: Vec<f64> = Vec::new();
        let mut last_line = hl + 1;
        for (li, l) in lines {
            last_line = li + 1;
            let f: Vec<&str> = l.split(',').collect();
            if f.len() != heads.len() {
                return Err(bad(
                    path,
                    li + 1,
                    format!("truncated line: {} of {} fields", f.len(), heads.len()),
                ));
            }
            let num = |s: &str| -> Result<f64, TraceError> {
                s.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        bad(
                            path,
                            li + 1,
                            format!("`{}` is not a finite number", s.trim()),
                        )
                    })
            };
            let t = num(f[0])?;
            if let Some(&prev) = times.last()
                && t <= prev
            {
                return Err(bad(
                    path,
                    li + 1,
                    format!("time goes backwards: {t} s after {prev} s"),
                ));
            }
            times.push(t);
            for (c, s) in cols.iter_mut().zip(&f[1..]) {
                c.1.push(num(s)?);
            }
        }
        if times.is_empty() {
            return Err(bad(path, hl + 1, "no samples after the header"));
        }
        let span = times[times.len() - 1] - times[0];
        if span > MAX_DURATION_S {
            return Err(bad(
                path,
                last_line,
                format!("the trace spans {span} s: at most {MAX_DURATION_S} s (24 h)"),
            ));
        }
        Ok(Self {
            times,
            cols,
            dt,
            cursor: 0,
        })
    }

    /// A trace of uniformly or irregularly spaced samples already bound to ports: `times`
    /// \[s\] increasing, each column `(port index, values)` as long as `times`. Played like a
    /// CSV trace (linear interpolation to the tick).
    pub(crate) fn from_columns(times: Vec<f64>, cols: Vec<(usize, Vec<f64>)>, dt: f64) -> Self {
        Self {
            times,
            cols,
            dt,
            cursor: 0,
        }
    }

    /// A CSV trace from `path`, its columns bound to the model's `(port, unit)` inputs, played at a
    /// tick of `dt` \[s\].
    pub fn load(path: &Path, ports: &[(&str, &str)], dt: f64) -> Result<Self, TraceError> {
        Self::parse(path, &read(path)?, ports, dt)
    }

    /// Its sample times \[s\] and its columns (port index, values), as read.
    pub(crate) fn into_columns(self) -> (Vec<f64>, Vec<(usize, Vec<f64>)>) {
        (self.times, self.cols)
    }

    /// Its length in loop ticks, first sample to last.
    pub fn ticks(&self) -> u64 {
        let span = self.times.last().copied().unwrap_or(0.0) - self.times[0];
        crate::num::ticks(span, self.dt) + 1
    }
}

impl Stimulus for CsvTrace {
    fn at(&mut self, k: u64, cmd: &mut [f64]) -> bool {
        let t = self.times[0] + k as f64 * self.dt;
        while self.cursor + 1 < self.times.len() && self.times[self.cursor + 1] <= t {
            self.cursor += 1;
        }
        let i = self.cursor;
        for (p, v) in &self.cols {
            cmd[*p] = if i + 1 < self.times.len() {
                let w = ((t - self.times[i]) / (self.times[i + 1] - self.times[i])).clamp(0.0, 1.0);
                v[i] + w * (v[i + 1] - v[i])
            } else {
                v[i]
            };
        }
        k + 1 < self.ticks()
    }
}

/// One parsed candump log line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogLine {
    /// Time stamp \[s\] as the log gives it.
    pub t_s: f64,
    /// The frame.
    pub frame: Frame,
}

/// Appends one logged frame: its ID must be known, time may not go backwards.
fn push_frame(
    out: &mut Vec<LogLine>,
    path: &Path,
    n: usize,
    t: f64,
    frame: Frame,
    id_text: &str,
    known: &impl Fn(u32, bool) -> bool,
) -> Result<(), TraceError> {
    if !known(frame.raw_id(), frame.is_extended()) {
        return Err(bad(path, n, format!("CAN ID {id_text} is not in the DBC")));
    }
    if let Some(prev) = out.last().map(|x| x.t_s)
        && t < prev
    {
        return Err(bad(
            path,
            n,
            format!("time goes backwards: {t} s after {prev} s"),
        ));
    }
    out.push(LogLine { t_s: t, frame });
    Ok(())
}

fn finish_log(path: &Path, out: Vec<LogLine>) -> Result<Vec<LogLine>, TraceError> {
    let (Some(first), Some(last)) = (out.first(), out.last()) else {
        return Err(bad(path, 1, "no frames"));
    };
    let span = last.t_s - first.t_s;
    if span > MAX_DURATION_S {
        return Err(bad(
            path,
            1,
            format!("the log spans {span:.0} s: at most {MAX_DURATION_S} s (24 h)"),
        ));
    }
    Ok(out)
}

/// What a log held besides the data frames a trace replays.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LogSkips {
    /// Remote (RTR) frames: they carry no signals.
    pub remote: u64,
    /// Error frames (the bus's, not the rig's).
    pub error: u64,
    /// Other objects a binary log holds (BLF markers, texts, statistics, other buses).
    pub other: u64,
}

/// The candump text of a frame field, cut short for a message.
fn shown(s: &str) -> String {
    match s.char_indices().nth(40) {
        Some((i, _)) => format!("{}…", &s[..i]),
        None => s.to_string(),
    }
}

/// One candump log line as the `socketcan` crate's reader reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CandumpItem {
    /// A data frame (classic or FD) at its time stamp \[µs\] as the log writes it.
    Data {
        /// The log's time stamp \[µs\].
        t_us: u64,
        /// The frame.
        frame: Frame,
    },
    /// A remote (RTR) frame: it carries no signals.
    Remote,
    /// An error frame.
    Error,
}

/// Parses one candump `-L` line (data, FD `##`, remote `#R` and error frames, with an
/// optional `candump -x` direction) with the `socketcan` crate's reader; `n` is its 1-based
/// line number for messages. `None` for a blank line.
pub fn parse_candump_line(
    path: &Path,
    n: usize,
    line: &str,
) -> Result<Option<CandumpItem>, TraceError> {
    use socketcan::{CanAnyFrame, EmbeddedFrame, Frame as _};
    let l = line.trim();
    if l.is_empty() {
        return Ok(None);
    }
    let fields: Vec<&str> = l.split_whitespace().collect();
    if fields.len() < 3 {
        return Err(bad(
            path,
            n,
            format!(
                "truncated line `{}`: expected `(sec.usec) iface id#data`",
                shown(l)
            ),
        ));
    }
    // One space between fields, as candump writes them: the reader splits on single spaces.
    let canonical = fields.join(" ");
    let rec = socketcan::dump::Reader::from_reader(canonical.as_bytes())
        .next_record()
        .map_err(|e| {
            let what = match e {
                socketcan::dump::ParseError::InvalidTimestamp => format!(
                    "bad timestamp `{}`: candump writes (seconds.microseconds), six digits",
                    shown(fields[0])
                ),
                socketcan::dump::ParseError::InvalidFrameDirection => format!(
                    "bad direction `{}`: `R` or `T` (candump -x)",
                    shown(fields.get(3).copied().unwrap_or(""))
                ),
                _ => format!(
                    "bad frame `{}`: expected id#data, id##flags data, id#R or an error \
                     frame, with a 3-digit (11-bit) or 8-digit (29-bit) ID",
                    shown(fields[2])
                ),
            };
            bad(path, n, what)
        })?
        .ok_or_else(|| bad(path, n, "empty line"))?;
    // A CAN FD frame stays FD however short: `##` says so, whatever its length.
    let frame = match &rec.frame {
        CanAnyFrame::Remote(_) => return Ok(Some(CandumpItem::Remote)),
        CanAnyFrame::Error(_) => return Ok(Some(CandumpItem::Error)),
        CanAnyFrame::Normal(f) => Frame::new(f.raw_id(), f.is_extended(), f.data()),
        CanAnyFrame::Fd(f) => Frame::new_fd(f.raw_id(), f.is_extended(), f.data()),
    }
    .map_err(|e| bad(path, n, e.to_string()))?;
    Ok(Some(CandumpItem::Data {
        t_us: rec.t_us,
        frame,
    }))
}

/// Parses a candump log (`candump -L`) line by line ([`parse_candump_line`]), so that an
/// error names its line; data frames' IDs must be in `known`, remote and error frames are
/// counted and skipped.
pub fn parse_candump(
    path: &Path,
    text: &str,
    known: impl Fn(u32, bool) -> bool,
) -> Result<(Vec<LogLine>, LogSkips), TraceError> {
    let mut out = Vec::new();
    let mut skips = LogSkips::default();
    for (li, l) in text.lines().enumerate() {
        let n = li + 1;
        match parse_candump_line(path, n, l)? {
            None => {}
            Some(CandumpItem::Remote) => skips.remote += 1,
            Some(CandumpItem::Error) => skips.error += 1,
            Some(CandumpItem::Data { t_us, frame }) => {
                let t = t_us as f64 * 1e-6;
                let id_text = l.split_whitespace().nth(2).unwrap_or("");
                push_frame(&mut out, path, n, t, frame, id_text, &known)?;
            }
        }
    }
    Ok((finish_log(path, out)?, skips))
}

/// Parses a Vector BLF log with [`leafhil_formats::blf`]: CAN and CAN FD messages of every
/// channel as one bus, their time since the file's start; remote and error frames counted
/// and skipped, other objects (markers, texts, other buses) counted in `other`. Every data
/// frame's ID must be in `known`; an error names the byte offset, or the message's number and
/// time.
pub fn parse_blf(
    path: &Path,
    known: impl Fn(u32, bool) -> bool,
) -> Result<(Vec<LogLine>, LogSkips), TraceError> {
    use leafhil_formats::blf::{Object, Reader};
    let (file, len) = open_binary(path)?;
    let blf = |e: leafhil_formats::blf::BlfError| TraceError::Binary {
        file: path.to_path_buf(),
        reason: e.to_string(),
    };
    let r = Reader::new(std::io::BufReader::with_capacity(1 << 16, file)).map_err(blf)?;
    if r.header.file_size > len {
        return Err(TraceError::Binary {
            file: path.to_path_buf(),
            reason: format!(
                "byte 16: truncated: the header says the file is {} bytes, it is {len}",
                r.header.file_size
            ),
        });
    }
    let mut out = Vec::new();
    let mut skips = LogSkips::default();
    for (i, o) in r.enumerate() {
        let n = i + 1;
        match o.map_err(blf)? {
            Object::Can(m) if m.remote => skips.remote += 1,
            Object::Can(m) => {
                let at = |reason: String| TraceError::Binary {
                    file: path.to_path_buf(),
                    reason: format!("object {n} (t = {:.6} s): {reason}", m.t_ns as f64 * 1e-9),
                };
                let frame = if m.fd {
                    Frame::new_fd(m.id, m.extended, m.data())
                } else {
                    Frame::new(m.id, m.extended, m.data())
                }
                .map_err(|e| at(e.to_string()))?;
                if !known(m.id, m.extended) {
                    let id = if m.extended {
                        format!("{:08X}", m.id)
                    } else {
                        format!("{:03X}", m.id)
                    };
                    return Err(at(format!("CAN ID {id} is not in the DBC")));
                }
                let t = m.t_ns as f64 * 1e-9;
                if let Some(prev) = out.last().map(|x: &LogLine| x.t_s)
                    && t < prev
                {
                    return Err(at(format!("time goes backwards: {t} s after {prev} s")));
                }
                out.push(LogLine { t_s: t, frame });
            }
            Object::Error { .. } => skips.error += 1,
            Object::Other { .. } => skips.other += 1,
        }
    }
    Ok((finish_log(path, out)?, skips))
}

/// Parses a Vector ASC log (`timestamps absolute` or relative; data frames
/// `<time> <channel> <id>[x] Rx|Tx d <dlc> <bytes…>`); header, trigger-block, error and
/// comment lines are skipped, every data frame's ID must be in `known`.
pub fn parse_asc(
    path: &Path,
    text: &str,
    known: impl Fn(u32, bool) -> bool,
) -> Result<(Vec<LogLine>, LogSkips), TraceError> {
    let mut out: Vec<LogLine> = Vec::new();
    let mut skips = LogSkips::default();
    for (li, l) in text.lines().enumerate() {
        let n = li + 1;
        let f: Vec<&str> = l.split_whitespace().collect();
        // Only lines that start with a timestamp and carry "d <dlc>" are data frames.
        let Some(t) = f.first().and_then(|t| t.parse::<f64>().ok()) else {
            continue;
        };
        if !t.is_finite() {
            return Err(bad(path, n, format!("bad timestamp `{}`", shown(f[0]))));
        }
        if f.get(1) == Some(&"CANFD") {
            return Err(bad(
                path,
                n,
                "CAN FD frames in ASC logs are not supported: convert the log to candump \
                 (`log`) format",
            ));
        }
        if f.iter().any(|x| x.eq_ignore_ascii_case("ErrorFrame")) {
            skips.error += 1;
            continue;
        }
        if f.len() >= 5 && f[4] == "r" {
            skips.remote += 1;
            continue;
        }
        let Some(dpos) = f.iter().position(|x| *x == "d") else {
            continue;
        };
        if f.len() < 4 || dpos < 3 {
            return Err(bad(path, n, format!("truncated frame line `{}`", l.trim())));
        }
        let id_text = f[2];
        let ext = id_text.ends_with(['x', 'X']);
        let raw = u32::from_str_radix(id_text.trim_end_matches(['x', 'X']), 16)
            .map_err(|_| bad(path, n, format!("bad CAN ID `{id_text}`")))?;
        let dlc: usize = f
            .get(dpos + 1)
            .and_then(|d| d.parse().ok())
            .ok_or_else(|| bad(path, n, "missing DLC after `d`"))?;
        let bytes: Result<Vec<u8>, _> = f
            .iter()
            .skip(dpos + 2)
            .take(dlc)
            .map(|b| u8::from_str_radix(b, 16))
            .collect();
        let bytes = bytes.map_err(|_| bad(path, n, "bad data byte"))?;
        if bytes.len() != dlc {
            return Err(bad(
                path,
                n,
                format!("truncated data: {} of {dlc} bytes", bytes.len()),
            ));
        }
        let frame = Frame::new(raw, ext, &bytes).map_err(|e| bad(path, n, e.to_string()))?;
        push_frame(&mut out, path, n, t, frame, id_text, &known)?;
    }
    Ok((finish_log(path, out)?, skips))
}

/// A candump trace of rig commands, decoded through the emulator-side map into command ports
/// and held between frames; the player re-encodes them with fresh counters and CRCs.
pub struct CandumpTrace {
    lines: Vec<LogLine>,
    decoder: CanMap,
    dt: f64,
    cursor: usize,
    /// Frames the decoder rejected (bad CRC or counter in the log).
    pub rejected: u64,
    /// Remote and error frames the log held (skipped).
    pub skipped: LogSkips,
}

impl CandumpTrace {
    /// A candump (`-L`), Vector ASC (`.asc`) or Vector BLF (`.blf`) log from `path`, decoded with the
    /// rig's-eye `decoder` (a map that receives the rig's messages), played at a tick of `dt`
    /// \[s\].
    pub fn load(path: &Path, mut decoder: CanMap, dt: f64) -> Result<Self, TraceError> {
        decoder.trust_first_frames();
        let known = |id, ext| decoder.db.by_id(id, ext).is_some();
        let ext = |x: &str| path.extension().is_some_and(|e| e.eq_ignore_ascii_case(x));
        let (lines, skipped) = if ext("blf") {
            parse_blf(path, known)?
        } else if ext("asc") {
            parse_asc(path, &read(path)?, known)?
        } else {
            parse_candump(path, &read(path)?, known)?
        };
        Ok(Self {
            lines,
            decoder,
            dt,
            cursor: 0,
            rejected: 0,
            skipped,
        })
    }

    /// Its length in loop ticks, first frame to last.
    pub fn ticks(&self) -> u64 {
        let span = self.lines.last().map_or(0.0, |l| l.t_s) - self.lines[0].t_s;
        crate::num::ticks(span, self.dt) + 1
    }
}

impl Stimulus for CandumpTrace {
    fn at(&mut self, k: u64, cmd: &mut [f64]) -> bool {
        let t = self.lines[0].t_s + k as f64 * self.dt;
        while self.cursor < self.lines.len() && self.lines[self.cursor].t_s <= t + 0.5 * self.dt {
            let f = self.lines[self.cursor].frame;
            if let RxOutcome::Rejected { .. } =
                self.decoder.on_frame(&f, crate::num::ns_of_s(t), cmd)
            {
                self.rejected += 1;
            }
            self.cursor += 1;
        }
        self.cursor < self.lines.len()
    }
}
