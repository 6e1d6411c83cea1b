//! Records of runs. The loop's record holds, per cycle, the inputs the loop used and the
//! outputs the model produced (bit-exact: Rust's shortest round-trip float text), with the
//! model config copied beside it, so `verify` can recompute the run offline. Rows leave the
//! loop over a bounded channel of fixed-size rows (no allocation; a full channel counts a
//! drop and marks the record incomplete) to a writer thread that polls and flushes on exit.
//!
//! The rig's record is a candump log of the session (`(sec.usec) iface id#data`, what
//! `canplayer`, `candump` tools and python-can read), the decoded signals per tick as CSV, and
//! the commands as a CSV trace that `leafhil replay` reads back.

use std::fmt::Write as _;
use std::io::{BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::JoinHandle;

use crossbeam_channel::{Sender, TryRecvError, bounded};
use thiserror::Error;

use crate::can::Frame;
use crate::model::{Model, Port};
use crate::rt::hil::CycleObserver;

pub const MAX_PORTS: usize = 64;

#[derive(Debug, Error)]
pub enum RecordError {
    #[error("{file}: {cause}")]
    Io {
        file: PathBuf,
        cause: std::io::Error,
    },
    #[error("{file}:{line}: {reason}")]
    Format {
        file: PathBuf,
        line: usize,
        reason: String,
    },
    #[error("{0}")]
    Model(String),
    #[error("the model has {0} ports; a record holds at most {MAX_PORTS} per side")]
    TooManyPorts(usize),
}

fn io(file: &Path) -> impl Fn(std::io::Error) -> RecordError + '_ {
    move |source| RecordError::Io {
        file: file.to_path_buf(),
        cause: source,
    }
}

#[derive(Clone, Copy)]
struct Row {
    cycle: u64,
    n_in: u8,
    n_out: u8,
    v: [f64; 2 * MAX_PORTS],
}

/// The loop-side half: hand it to [`crate::rt::hil::Hil::with_observer`].
pub struct LoopRecorder {
    tx: Sender<Row>,
    dropped: Arc<AtomicU64>,
}

impl CycleObserver for LoopRecorder {
    fn on_cycle(&mut self, cycle: u64, inputs: &[f64], outputs: &[f64]) {
        let mut row = Row {
            cycle,
            n_in: inputs.len() as u8,
            n_out: outputs.len() as u8,
            v: [0.0; 2 * MAX_PORTS],
        };
        row.v[..inputs.len()].copy_from_slice(inputs);
        row.v[MAX_PORTS..MAX_PORTS + outputs.len()].copy_from_slice(outputs);
        if self.tx.try_send(row).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The writer-side half.
pub struct LoopRecordWriter {
    dir: PathBuf,
    handle: JoinHandle<Result<u64, RecordError>>,
    dropped: Arc<AtomicU64>,
}

fn names(ports: &[Port]) -> Vec<String> {
    ports.iter().map(|p| p.name.clone()).collect()
}

/// Starts a loop record in `dir`: `model.toml` (the config text), `loop.csv`, `meta.json`.
pub fn start_loop(
    dir: &Path,
    model_config: &str,
    model: &dyn Model,
) -> Result<(LoopRecorder, LoopRecordWriter), RecordError> {
    if model.inputs().len() > MAX_PORTS || model.outputs().len() > MAX_PORTS {
        return Err(RecordError::TooManyPorts(
            model.inputs().len().max(model.outputs().len()),
        ));
    }
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mp = dir.join("model.toml");
    std::fs::write(&mp, model_config).map_err(io(&mp))?;
    let lp = dir.join("loop.csv");
    let mut w = BufWriter::new(std::fs::File::create(&lp).map_err(io(&lp))?);
    let mut header = String::from("cycle");
    for n in names(model.inputs()) {
        let _ = write!(header, ",in:{n}");
    }
    for n in names(model.outputs()) {
        let _ = write!(header, ",out:{n}");
    }
    writeln!(w, "{header}").map_err(io(&lp))?;
    let meta = serde_json::json!({
        "format": "leafhil loop record 1",
        "step_ns": model.step_ns(),
        "inputs": names(model.inputs()),
        "outputs": names(model.outputs()),
    });
    let metap = dir.join("meta.json");
    std::fs::write(
        &metap,
        serde_json::to_string_pretty(&meta).unwrap_or_default(),
    )
    .map_err(io(&metap))?;
    let (tx, rx) = bounded::<Row>(4096);
    let dropped = Arc::new(AtomicU64::new(0));
    let lp2 = lp.clone();
    let handle = std::thread::Builder::new()
        .name("leafhil-record".into())
        .spawn(move || -> Result<u64, RecordError> {
            let mut rows = 0u64;
            let mut line = String::with_capacity(4096);
            loop {
                match rx.try_recv() {
                    Ok(r) => {
                        line.clear();
                        let _ = write!(line, "{}", r.cycle);
                        for v in r.v[..r.n_in as usize]
                            .iter()
                            .chain(&r.v[MAX_PORTS..MAX_PORTS + r.n_out as usize])
                        {
                            let _ = write!(line, ",{v:?}");
                        }
                        writeln!(w, "{line}").map_err(io(&lp2))?;
                        rows += 1;
                    }
                    Err(TryRecvError::Empty) => {
                        std::thread::sleep(std::time::Duration::from_millis(5))
                    }
                    Err(TryRecvError::Disconnected) => break,
                }
            }
            w.flush().map_err(io(&lp2))?;
            Ok(rows)
        })
        .map_err(io(dir))?;
    Ok((
        LoopRecorder {
            tx,
            dropped: dropped.clone(),
        },
        LoopRecordWriter {
            dir: dir.to_path_buf(),
            handle,
            dropped,
        },
    ))
}

impl LoopRecordWriter {
    /// Waits for every row to be written (the recorder must have been dropped) and completes
    /// `meta.json` with the row and drop counts.
    pub fn finish(self) -> Result<u64, RecordError> {
        let rows = self
            .handle
            .join()
            .map_err(|_| RecordError::Model("record writer panicked".into()))??;
        let metap = self.dir.join("meta.json");
        let text = std::fs::read_to_string(&metap).map_err(io(&metap))?;
        let mut meta: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
        meta["rows"] = rows.into();
        meta["dropped"] = self.dropped.load(Ordering::Relaxed).into();
        std::fs::write(
            &metap,
            serde_json::to_string_pretty(&meta).unwrap_or_default(),
        )
        .map_err(io(&metap))?;
        Ok(rows)
    }
}

/// The first difference `verify` found.
#[derive(Debug, Clone, PartialEq)]
pub struct Mismatch {
    pub cycle: u64,
    pub output: String,
    pub recorded: f64,
    pub recomputed: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Verified {
    pub cycles: u64,
    pub first_mismatch: Option<Mismatch>,
}

/// Recomputes a loop record offline from its own `model.toml` and compares every output bit.
pub fn verify(dir: &Path) -> Result<Verified, RecordError> {
    let metap = dir.join("meta.json");
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&metap).map_err(io(&metap))?,
    )
    .map_err(|e| RecordError::Format {
        file: metap.clone(),
        line: e.line(),
        reason: e.to_string(),
    })?;
    if meta["dropped"].as_u64().unwrap_or(0) > 0 {
        return Err(RecordError::Format {
            file: metap,
            line: 1,
            reason: format!(
                "{} rows were dropped while recording: this record cannot be verified",
                meta["dropped"]
            ),
        });
    }
    let mp = dir.join("model.toml");
    let mut model = crate::config::load(&mp)
        .map_err(|e| RecordError::Model(e.to_string()))?
        .into_model();
    let lp = dir.join("loop.csv");
    let f = std::fs::File::open(&lp).map_err(io(&lp))?;
    let (ni, no) = (model.inputs().len(), model.outputs().len());
    let mut out = vec![0.0; no];
    let mut inp = vec![0.0; ni];
    let mut rec = vec![0.0; no];
    let mut cycles = 0u64;
    for (li, line) in std::io::BufReader::new(f).lines().enumerate() {
        let line = line.map_err(io(&lp))?;
        if li == 0 {
            let cols: Vec<&str> = line.split(',').collect();
            let expect = 1 + ni + no;
            let same = cols.len() == expect
                && cols[1..=ni]
                    .iter()
                    .zip(model.inputs())
                    .all(|(c, p)| c.strip_prefix("in:") == Some(&p.name))
                && cols[1 + ni..]
                    .iter()
                    .zip(model.outputs())
                    .all(|(c, p)| c.strip_prefix("out:") == Some(&p.name));
            if !same {
                return Err(RecordError::Format {
                    file: lp,
                    line: 1,
                    reason: "columns do not match the recorded model's ports".into(),
                });
            }
            continue;
        }
        let mut it = line.split(',');
        let bad = |reason: String| RecordError::Format {
            file: lp.clone(),
            line: li + 1,
            reason,
        };
        let cycle: u64 = it
            .next()
            .and_then(|c| c.parse().ok())
            .ok_or_else(|| bad("bad cycle number".into()))?;
        for (k, slot) in inp.iter_mut().chain(rec.iter_mut()).enumerate() {
            let t = it
                .next()
                .ok_or_else(|| bad(format!("truncated line: {} of {} values", k, ni + no)))?;
            *slot = t
                .parse()
                .map_err(|_| bad(format!("`{t}` is not a number")))?;
        }
        model.step(&inp, &mut out);
        for (j, (a, b)) in rec.iter().zip(&out).enumerate() {
            if a.to_bits() != b.to_bits() {
                return Ok(Verified {
                    cycles,
                    first_mismatch: Some(Mismatch {
                        cycle,
                        output: model.outputs()[j].name.clone(),
                        recorded: *a,
                        recomputed: *b,
                    }),
                });
            }
        }
        cycles += 1;
    }
    Ok(Verified {
        cycles,
        first_mismatch: None,
    })
}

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
    error: Option<RecordError>,
}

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
        Ok(s)
    }

    fn keep(&mut self, r: std::io::Result<()>, file: &str) {
        if let (Err(e), None) = (r, &self.error) {
            self.error = Some(RecordError::Io {
                file: self.dir.join(file),
                cause: e,
            });
        }
    }

    /// One frame `side` put on the bus at `t_s` after tick 0, in candump's log format.
    pub fn frame(&mut self, t_s: f64, f: &Frame, side: Side) {
        let k = side as usize;
        let key = (f.raw_id(), f.is_extended());
        if !self.ids[k].contains(&key) {
            self.ids[k].push(key);
        }
        self.frames[k] += 1;
        let us = (self.epoch_ns / 1000).saturating_add((t_s * 1e6).round() as u64);
        let r = writeln!(
            self.bus,
            "({}.{:06}) {} {}",
            us / 1_000_000,
            us % 1_000_000,
            self.iface,
            crate::can::frame::candump_text(f)
        );
        self.keep(r, "bus.log");
    }

    pub fn tick(&mut self, t_s: f64, cmd: &[f64], fb: &[f64]) {
        self.line.clear();
        let _ = write!(self.line, "{t_s:?}");
        for v in cmd {
            let _ = write!(self.line, ",{v:?}");
        }
        let r = writeln!(self.commands, "{}", self.line);
        self.keep(r, "commands.csv");
        for v in fb {
            let _ = write!(self.line, ",{v:?}");
        }
        let r = writeln!(self.signals, "{}", self.line);
        self.keep(r, "signals.csv");
    }

    pub fn finish(mut self) -> Result<(), RecordError> {
        for (w, n) in [
            (&mut self.bus, "bus.log"),
            (&mut self.signals, "signals.csv"),
            (&mut self.commands, "commands.csv"),
        ] {
            let r = w.flush();
            if let (Err(e), None) = (r, &self.error) {
                self.error = Some(RecordError::Io {
                    file: self.dir.join(n),
                    cause: e,
                });
            }
        }
        if let Some(e) = self.error {
            return Err(e);
        }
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
        });
        let p = self.dir.join("rig.json");
        let text = serde_json::to_string_pretty(&meta).unwrap_or_default();
        std::fs::write(&p, text + "\n").map_err(io(&p))
    }
}

/// `rig.json`'s format tag.
pub const RIG_FORMAT: &str = "leafhil rig record 1";
