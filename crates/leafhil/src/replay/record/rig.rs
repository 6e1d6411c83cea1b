//! The rig's record: the bus log both ways (candump `-L`), the decoded signals and the
//! commands as a replayable trace, written by the rig player's side of a session.

use std::fmt::Write as _;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use super::{RecordError, io};
use crate::can::Frame;

/// Which side sent a frame on the rig's bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The rig controller (leafhil's rig player): commands.
    Rig,
    /// The emulator: forces and state.
    Emulator,
}

/// The rig's record: `bus.log` (candump `-L`, both directions, wall-clock epoch timestamps,
/// the interface name the user gave), `rig.json` (which IDs each side sent, so `leafhil
/// export` can split the log), `signals.csv`, `commands.csv` (a replayable trace). A write
/// error is kept and returned by [`RigRecorder::finish`], never dropped.
pub struct RigRecorder {
    bus: BufWriter<std::fs::File>,
    signals: BufWriter<std::fs::File>,
    commands: BufWriter<std::fs::File>,
    iface: String,
    epoch_ns: u64,
    dir: PathBuf,
    line: String,
    /// (id, extended) each side sent, in first-seen order.
    ids: [Vec<(u32, bool)>; 2],
    frames: [u64; 2],
    /// The rig's clock at which the files are next handed to the kernel \[s\].
    next_flush_s: f64,
    error: Option<RecordError>,
}

/// How often the rig's record hands what it buffered to the kernel, on the rig's clock \[s\]:
/// a killed `replay` loses at most this much of its record. (A flush is a write, not a sync:
/// the rig's player never waits for the disk, and its record is the log beside the
/// emulator's, which is the evidence.)
pub const RIG_FLUSH_S: f64 = 1.0;

impl RigRecorder {
    /// `iface` names the interface in `bus.log`; `epoch_ns` is the wall-clock time of tick 0
    /// [ns since the Unix epoch].
    pub fn create(
        dir: &Path,
        iface: &str,
        epoch_ns: u64,
        cmd: &[(&str, &str)],
        fb: &[(&str, &str)],
    ) -> Result<Self, RecordError> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let open = |n: &str| -> Result<BufWriter<std::fs::File>, RecordError> {
            let p = dir.join(n);
            Ok(BufWriter::new(std::fs::File::create(&p).map_err(io(&p))?))
        };
        let mut s = Self {
            bus: open("bus.log")?,
            signals: open("signals.csv")?,
            commands: open("commands.csv")?,
            iface: iface.into(),
            epoch_ns,
            dir: dir.into(),
            line: String::new(),
            ids: [Vec::new(), Vec::new()],
            frames: [0; 2],
            next_flush_s: RIG_FLUSH_S,
            error: None,
        };
        let mut h = String::from("time [s]");
        for (n, u) in cmd.iter().chain(fb) {
            let _ = write!(h, ",{n} [{u}]");
        }
        writeln!(s.signals, "{h}").map_err(io(dir))?;
        let mut h = String::from("time [s]");
        for (n, u) in cmd {
            let _ = write!(h, ",{n} [{u}]");
        }
        writeln!(s.commands, "{h}").map_err(io(dir))?;
        // A record the run never finishes still says what it is from the start.
        s.write_meta(false)?;
        Ok(s)
    }

    /// Keeps the session's first write error (of `file`), for [`RigRecorder::finish`].
    fn keep(&mut self, r: std::io::Result<()>, file: &str) {
        let r = r.map_err(io(&self.dir.join(file)));
        self.keep_err(r);
    }

    fn keep_err(&mut self, r: Result<(), RecordError>) {
        if let (Err(e), None) = (r, &self.error) {
            self.error = Some(e);
        }
    }

    /// One frame `side` put on the bus at `t_s` after tick 0, in candump's log format.
    pub fn frame(&mut self, t_s: f64, f: &Frame, side: Side) {
        let k = side as usize;
        let key = (f.raw_id(), f.is_extended());
        if !self.ids[k].contains(&key) {
            self.ids[k].push(key);
            // A new ID is on the record at once (a handful a run, all in its first
            // moments): a killed replay's log is split by what `rig.json` lists.
            let r = self.write_meta(false);
            self.keep_err(r);
        }
        self.frames[k] += 1;
        let us =
            (self.epoch_ns / 1000).saturating_add(crate::num::saturating_u64((t_s * 1e6).round()));
        // Formatted whole, then written in one piece: a kill between two flushes leaves whole
        // lines, never the front of one.
        self.line.clear();
        let _ = writeln!(
            self.line,
            "({}.{:06}) {} {}",
            us / 1_000_000,
            us % 1_000_000,
            self.iface,
            crate::can::frame::candump_text(f)
        );
        let r = self.bus.write_all(self.line.as_bytes());
        self.keep(r, "bus.log");
    }

    /// Appends tick `t_s` \[s\]: the commands to `commands.csv`, commands and feedback to
    /// `signals.csv`; every [`RIG_FLUSH_S`] of the rig's clock, hands the files to the kernel.
    pub fn tick(&mut self, t_s: f64, cmd: &[f64], fb: &[f64]) {
        self.line.clear();
        let _ = write!(self.line, "{t_s:?}");
        for v in cmd {
            let _ = write!(self.line, ",{v:?}");
        }
        self.line.push('\n');
        let r = self.commands.write_all(self.line.as_bytes());
        self.keep(r, "commands.csv");
        self.line.pop();
        for v in fb {
            let _ = write!(self.line, ",{v:?}");
        }
        self.line.push('\n');
        let r = self.signals.write_all(self.line.as_bytes());
        self.keep(r, "signals.csv");
        if t_s >= self.next_flush_s {
            self.next_flush_s = t_s + RIG_FLUSH_S;
            self.flush_files();
        }
    }

    /// Hands every buffered line to the kernel.
    fn flush_files(&mut self) {
        for (r, file) in [
            (self.bus.flush(), "bus.log"),
            (self.signals.flush(), "signals.csv"),
            (self.commands.flush(), "commands.csv"),
        ] {
            self.keep(r, file);
        }
    }

    /// `rig.json`, replaced whole (a new file renamed over the old: a kill leaves one or the
    /// other); `finished` is false until [`RigRecorder::finish`].
    fn write_meta(&self, finished: bool) -> Result<(), RecordError> {
        let ids = |v: &[(u32, bool)]| -> Vec<String> {
            v.iter()
                .map(|&(id, ext)| {
                    if ext {
                        format!("{id:08X}")
                    } else {
                        format!("{id:03X}")
                    }
                })
                .collect()
        };
        let meta = serde_json::json!({
            "format": RIG_FORMAT,
            "iface": self.iface,
            "epoch_ns": self.epoch_ns,
            "rig_tx_ids": ids(&self.ids[Side::Rig as usize]),
            "emulator_tx_ids": ids(&self.ids[Side::Emulator as usize]),
            "rig_frames": self.frames[Side::Rig as usize],
            "emulator_frames": self.frames[Side::Emulator as usize],
            "finished": finished,
        });
        let p = self.dir.join("rig.json");
        let tmp = self.dir.join("rig.json.tmp");
        let text = serde_json::to_string_pretty(&meta).unwrap_or_default();
        std::fs::write(&tmp, text + "\n").map_err(io(&tmp))?;
        std::fs::rename(&tmp, &p).map_err(io(&p))
    }

    /// Flushes every file and writes `rig.json` as finished; the first write error of the
    /// session, if any.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.flush_files();
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        self.write_meta(true)
    }
}

/// `rig.json`'s format tag.
pub const RIG_FORMAT: &str = "leafhil rig record 1";
