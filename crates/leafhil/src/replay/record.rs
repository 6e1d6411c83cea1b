//! Records of runs. The loop's record holds, per cycle, its deadline time (`t_ns`), the inputs
//! the loop used and the outputs the model produced (bit-exact: Rust's shortest round-trip float text), with the
//! model config copied beside it, so `verify` can recompute the run offline. Rows leave the
//! loop over a bounded channel of fixed-size rows (no allocation; a full channel counts a
//! drop and marks the record incomplete) to a writer thread that polls and flushes on exit.
//!
//! The rig's record is a candump log of the session (`(sec.usec) iface id#data`, what
//! `canplayer`, `candump` tools and python-can read), the decoded signals per tick as CSV, and
//! the commands as a CSV trace that `leafhil replay` reads back.

use std::fmt::Write as _;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

use crossbeam_channel::{Sender, TryRecvError, bounded};
use sha2::{Digest, Sha256};
use thiserror::Error;

use crate::can::Frame;
use crate::model::{Model, Port};
use crate::rt::hil::CycleObserver;

pub const MAX_PORTS: usize = 8192;
/// Values one channel message carries: a cycle of a wide model (an assembly) goes as several
/// messages of fixed size, so rows never allocate and the channel's memory stays bounded.
const CHUNK: usize = 128;
/// `Row::first` of a live-tuning event (`v` = index, old, new, who) rather than a piece of a
/// cycle.
const EVENT: u32 = u32::MAX;
/// `Row::first` of a fault-injection event (`v` = kind code, message, value, who, cycles).
const FAULT_EVENT: u32 = u32::MAX - 1;
/// `Row::first` of a model swap (`v` = id, who).
const SWAP_EVENT: u32 = u32::MAX - 2;
/// The code of a clear-all in a [`FAULT_EVENT`] row (after the kinds' own codes).
const CLEAR_ALL: usize = crate::rt::fault::KIND_NAMES.len();

/// The name of a [`crate::rt::requests::WHO`] code carried in a row.
fn who_name(code: f64) -> &'static str {
    crate::rt::requests::WHO
        .get(code as usize)
        .copied()
        .unwrap_or("?")
}
/// Channel messages held for the writer at most (some 17 MB of rows).
const MAX_QUEUED: usize = 16_384;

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

/// A piece of one cycle's row: values `first..first + n` of its inputs followed by outputs.
#[derive(Clone, Copy)]
struct Row {
    cycle: u64,
    t_ns: u64,
    first: u32,
    n: u32,
    v: [f64; CHUNK],
}

/// How the loop hands rows to the writer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Virtual time (a `sim` replay): wait for room — the loop's clock waits too, so nothing
    /// is ever dropped.
    Block,
    /// Real time: never wait; a full channel drops the row, counted, and the record is then
    /// marked incomplete for `verify`.
    DropCounted,
}

/// The loop-side half: hand it to [`crate::rt::hil::Hil::with_observer`].
pub struct LoopRecorder {
    tx: Sender<Row>,
    delivery: Delivery,
    dropped: Arc<AtomicU64>,
}

impl LoopRecorder {
    /// Hands an event (`first` = [`EVENT`] or [`FAULT_EVENT`], its numbers in `vals`) to the
    /// writer; a lost event makes the record unverifiable, so it is counted like a lost row.
    fn event(&mut self, cycle: u64, first: u32, vals: &[f64]) {
        let mut row = Row {
            cycle,
            t_ns: 0,
            first,
            n: vals.len() as u32,
            v: [0.0; CHUNK],
        };
        row.v[..vals.len()].copy_from_slice(vals);
        let sent = match self.delivery {
            Delivery::Block => self.tx.send(row).is_ok(),
            Delivery::DropCounted => self.tx.try_send(row).is_ok(),
        };
        if !sent {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

impl CycleObserver for LoopRecorder {
    fn on_swap(&mut self, cycle: u64, id: u32, who: u8) {
        self.event(cycle, SWAP_EVENT, &[f64::from(id), f64::from(who)]);
    }

    fn on_fault(&mut self, cycle: u64, cmd: &crate::rt::fault::FaultCommand) {
        use crate::rt::fault::FaultCommand;
        let (code, tx, value, who, cycles) = match cmd {
            FaultCommand::ClearAll => (CLEAR_ALL, 0, 0.0, 0, 0.0),
            FaultCommand::Inject(r) => (
                r.kind.code(),
                r.tx,
                r.kind.value(),
                r.who,
                r.cycles.map_or(-1.0, |c| c as f64),
            ),
        };
        let vals = [code as f64, tx as f64, value, f64::from(who), cycles];
        self.event(cycle, FAULT_EVENT, &vals);
    }

    fn on_tune(&mut self, cycle: u64, index: usize, old: f64, new: f64, who: u8) {
        self.event(cycle, EVENT, &[index as f64, old, new, f64::from(who)]);
    }

    fn on_cycle(&mut self, cycle: u64, t_ns: u64, inputs: &[f64], outputs: &[f64]) {
        let width = inputs.len() + outputs.len();
        let mut first = 0;
        while first < width {
            let n = CHUNK.min(width - first);
            let mut row = Row {
                cycle,
                t_ns,
                first: first as u32,
                n: n as u32,
                v: [0.0; CHUNK],
            };
            for (j, slot) in row.v[..n].iter_mut().enumerate() {
                let k = first + j;
                *slot = if k < inputs.len() {
                    inputs[k]
                } else {
                    outputs[k - inputs.len()]
                };
            }
            let sent = match self.delivery {
                Delivery::Block => self.tx.send(row).is_ok(),
                Delivery::DropCounted => self.tx.try_send(row).is_ok(),
            };
            if !sent {
                // The cycle is lost (the writer discards what came of it): one drop.
                self.dropped.fetch_add(1, Ordering::Relaxed);
                return;
            }
            first += n;
        }
    }
}

/// What the writer thread saw: rows written, the cycle range, the digest, the first error.
struct Written {
    rows: u64,
    events: u64,
    first_cycle: Option<u64>,
    last_cycle: Option<u64>,
    sha256: String,
    error: Option<String>,
}

/// The writer-side half.
pub struct LoopRecordWriter {
    dir: PathBuf,
    handle: JoinHandle<Written>,
    dropped: Arc<AtomicU64>,
    failed: Arc<AtomicBool>,
}

/// How a finished loop record came out.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct RecordOutcome {
    pub rows: u64,
    pub dropped: u64,
    /// The first write error, if the disk refused (the rows after it are not on disk).
    pub write_error: Option<String>,
    pub complete: bool,
}

fn names(ports: &[Port]) -> Vec<String> {
    ports.iter().map(|p| p.name.clone()).collect()
}

/// `loop.csv`'s format tag in `meta.json`.
pub const LOOP_FORMAT: &str = "leafhil loop record 3";

/// Starts a loop record in `dir`: `model.toml` (the config text), `loop.csv`, `meta.json`
/// (written now with `"complete": false`, finalised by [`LoopRecordWriter::finish`] with the
/// row count, the cycle range and the SHA-256 of `loop.csv` — a killed run's record says so).
pub fn start_loop(
    dir: &Path,
    model_config: &str,
    model: &dyn Model,
    delivery: Delivery,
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
    let mut header = String::from("cycle,t_ns");
    for n in names(model.inputs()) {
        let _ = write!(header, ",in:{n}");
    }
    for n in names(model.outputs()) {
        let _ = write!(header, ",out:{n}");
    }
    header.push('\n');
    w.write_all(header.as_bytes()).map_err(io(&lp))?;
    let meta = serde_json::json!({
        "format": LOOP_FORMAT,
        "step_ns": model.step_ns(),
        "inputs": names(model.inputs()),
        "outputs": names(model.outputs()),
        "complete": false,
    });
    let metap = dir.join("meta.json");
    write_json(&metap, &meta)?;
    // Live-tuning events, one line each: the cycle whose step first saw the new value.
    let ep = dir.join("events.csv");
    let mut ev = BufWriter::new(std::fs::File::create(&ep).map_err(io(&ep))?);
    ev.write_all(b"cycle,name,old,new,who\n").map_err(io(&ep))?;
    let tunables: Vec<String> = model.tunables().into_iter().map(|t| t.name).collect();
    let width = model.inputs().len() + model.outputs().len();
    let (tx, rx) = bounded::<Row>((4096 * width.div_ceil(CHUNK)).clamp(1, MAX_QUEUED));
    let dropped = Arc::new(AtomicU64::new(0));
    let failed = Arc::new(AtomicBool::new(false));
    let failed2 = failed.clone();
    let lp2 = lp.clone();
    let handle = std::thread::Builder::new()
        .name("leafhil-record".into())
        .spawn(move || -> Written {
            let mut out = Written {
                rows: 0,
                events: 0,
                first_cycle: None,
                last_cycle: None,
                sha256: String::new(),
                error: None,
            };
            let mut digest = Sha256::new();
            digest.update(header.as_bytes());
            let mut line = String::with_capacity(4096);
            // The cycle being assembled from its pieces, and how much of it has come.
            let mut cur = vec![0.0f64; width];
            let (mut cur_cycle, mut filled) = (None, 0usize);
            let fail = |e: std::io::Error, out: &mut Written| {
                if out.error.is_none() {
                    let msg = format!("{}: {e}", lp2.display());
                    // Said at once, not at the end: the run goes on, the record is lost.
                    eprintln!(
                        "leafhil: record write failed: {msg}; the loop keeps serving the rig, \
                         the record is marked incomplete"
                    );
                    out.error = Some(msg);
                    failed2.store(true, Ordering::Relaxed);
                }
            };
            loop {
                // Polled, so the loop never has to wake this thread (a futex wake would cost
                // the real-time thread a syscall per row).
                match rx.try_recv() {
                    Ok(r) => {
                        if out.error.is_some() {
                            continue; // keep draining so the loop never waits on a dead disk
                        }
                        let event = match r.first {
                            SWAP_EVENT => Some(format!(
                                "{},model.swap,{},0,{}\n",
                                r.cycle,
                                r.v[0] as u32,
                                who_name(r.v[1])
                            )),
                            // For the reader: the model never sees a fault, `verify` skips it.
                            FAULT_EVENT => Some(format!(
                                "{},fault.{}.tx{},{:?},{:?},{}\n",
                                r.cycle,
                                crate::rt::fault::KIND_NAMES
                                    .get(r.v[0] as usize)
                                    .copied()
                                    .unwrap_or("clear_all"),
                                r.v[1] as usize,
                                r.v[4],
                                r.v[2],
                                who_name(r.v[3])
                            )),
                            EVENT => Some(format!(
                                "{},{},{:?},{:?},{}\n",
                                r.cycle,
                                tunables.get(r.v[0] as usize).map_or("?", String::as_str),
                                r.v[1],
                                r.v[2],
                                who_name(r.v[3])
                            )),
                            _ => None,
                        };
                        if let Some(l) = event {
                            match ev.write_all(l.as_bytes()) {
                                Ok(()) => out.events += 1,
                                Err(e) => fail(e, &mut out),
                            }
                            continue;
                        }
                        let (first, n) = (r.first as usize, r.n as usize);
                        if first == 0 {
                            (cur_cycle, filled) = (Some(r.cycle), 0);
                        } else if cur_cycle != Some(r.cycle) || filled != first {
                            // The rest of a cycle whose start was dropped: counted there.
                            continue;
                        }
                        if first + n > width {
                            continue;
                        }
                        cur[first..first + n].copy_from_slice(&r.v[..n]);
                        filled = first + n;
                        if filled < width {
                            continue;
                        }
                        line.clear();
                        let _ = write!(line, "{},{}", r.cycle, r.t_ns);
                        for v in &cur {
                            let _ = write!(line, ",{v:?}");
                        }
                        line.push('\n');
                        match w.write_all(line.as_bytes()) {
                            Ok(()) => {
                                digest.update(line.as_bytes());
                                out.rows += 1;
                                out.first_cycle.get_or_insert(r.cycle);
                                out.last_cycle = Some(r.cycle);
                            }
                            Err(e) => fail(e, &mut out),
                        }
                    }
                    Err(TryRecvError::Empty) => {
                        std::thread::sleep(std::time::Duration::from_millis(2))
                    }
                    Err(TryRecvError::Disconnected) => break,
                }
            }
            if let Err(e) = w.flush().and_then(|()| w.get_ref().sync_all()) {
                fail(e, &mut out);
            }
            if let Err(e) = ev.flush().and_then(|()| ev.get_ref().sync_all()) {
                fail(e, &mut out);
            }
            out.sha256 = hex(&digest.finalize());
            out
        })
        .map_err(io(dir))?;
    Ok((
        LoopRecorder {
            tx,
            delivery,
            dropped: dropped.clone(),
        },
        LoopRecordWriter {
            dir: dir.to_path_buf(),
            handle,
            dropped,
            failed,
        },
    ))
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn write_json(p: &Path, v: &serde_json::Value) -> Result<(), RecordError> {
    let text = serde_json::to_string_pretty(v).unwrap_or_default() + "\n";
    std::fs::write(p, text).map_err(io(p))
}

impl LoopRecordWriter {
    /// Whether a write has failed (the record is already incomplete).
    pub fn failed(&self) -> bool {
        self.failed.load(Ordering::Relaxed)
    }

    /// Waits for every row to be written (the recorder must have been dropped) and finalises
    /// `meta.json`: rows, cycle range, digest, drops, the write error, `complete`. An
    /// incomplete record is an outcome, not an error: the caller reports it; an error here
    /// means `meta.json` itself could not be written.
    pub fn finish(self) -> Result<RecordOutcome, RecordError> {
        let w = self
            .handle
            .join()
            .map_err(|_| RecordError::Model("record writer panicked".into()))?;
        let dropped = self.dropped.load(Ordering::Relaxed);
        let complete = dropped == 0 && w.error.is_none();
        let metap = self.dir.join("meta.json");
        let text = std::fs::read_to_string(&metap).map_err(io(&metap))?;
        let mut meta: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
        meta["rows"] = w.rows.into();
        meta["events"] = w.events.into();
        meta["first_cycle"] = w.first_cycle.into();
        meta["last_cycle"] = w.last_cycle.into();
        meta["sha256"] = w.sha256.into();
        meta["dropped"] = dropped.into();
        meta["write_error"] = w.error.clone().into();
        meta["complete"] = complete.into();
        write_json(&metap, &meta)?;
        Ok(RecordOutcome {
            rows: w.rows,
            dropped,
            write_error: w.error,
            complete,
        })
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
/// Before a single step it checks that the record is whole: `meta.json` finalised and
/// complete (no drops, no write error), `loop.csv`'s SHA-256, row count and cycle range as
/// `meta.json` says, every row's cycle one after the last and its width the header's.
pub fn verify(dir: &Path) -> Result<Verified, RecordError> {
    let metap = dir.join("meta.json");
    let meta_text = std::fs::read_to_string(&metap).map_err(io(&metap))?;
    let meta: serde_json::Value =
        serde_json::from_str(&meta_text).map_err(|e| RecordError::Format {
            file: metap.clone(),
            line: e.line(),
            reason: e.to_string(),
        })?;
    let meta_err = |reason: String| RecordError::Format {
        file: metap.clone(),
        line: 1,
        reason,
    };
    if meta["format"] != LOOP_FORMAT {
        return Err(meta_err(format!(
            "format {}: this leafhil reads \"{LOOP_FORMAT}\"",
            meta["format"]
        )));
    }
    let lp = dir.join("loop.csv");
    let uint = |k: &str| -> Result<u64, RecordError> {
        meta[k]
            .as_u64()
            .ok_or_else(|| meta_err(format!("`{k}` = {}: must be a whole number ≥ 0", meta[k])))
    };
    let finalised = meta.get("rows").is_some();
    if finalised {
        let dropped = uint("dropped")?;
        if dropped > 0 {
            return Err(meta_err(format!(
                "incomplete: {dropped} rows were dropped while recording (the real-time \
                 recorder could not keep up); this record cannot be verified"
            )));
        }
        if let Some(e) = meta["write_error"].as_str() {
            return Err(meta_err(format!(
                "incomplete: a write failed while recording: {e}"
            )));
        }
        if meta["complete"] != true {
            return Err(meta_err(format!(
                "`complete` = {}: the record is incomplete",
                meta["complete"]
            )));
        }
    }
    // Only a regular file is read whole (a loop.csv that is a device would never end).
    if !std::fs::metadata(&lp).map_err(io(&lp))?.is_file() {
        return Err(RecordError::Format {
            file: lp,
            line: 1,
            reason: "not a regular file".into(),
        });
    }
    let bytes = std::fs::read(&lp).map_err(io(&lp))?;
    let text = String::from_utf8_lossy(&bytes);
    let counted = text.lines().count().saturating_sub(1);
    let last_in_file = text
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').next()?.parse::<u64>().ok())
        .last();
    if !finalised {
        return Err(meta_err(format!(
            "the record was never finalised (a killed run): truncated at cycle {} after {counted} rows",
            last_in_file.map_or("-".to_string(), |c| c.to_string())
        )));
    }
    let rows = uint("rows")?;
    if meta["sha256"].as_str() != Some(hex(&Sha256::digest(&bytes)).as_str()) {
        return Err(RecordError::Format {
            file: lp.clone(),
            line: 1,
            reason: format!(
                "SHA-256 differs from meta.json: loop.csv was changed or cut after recording \
                 ({counted} rows on disk, {rows} recorded{})",
                last_in_file.map_or(String::new(), |c| format!(", the last at cycle {c}"))
            ),
        });
    }
    if counted as u64 != rows {
        return Err(meta_err(format!(
            "{rows} rows recorded, {counted} in loop.csv"
        )));
    }
    if rows == 0 {
        return Err(meta_err(
            "the record holds no cycles: there is nothing to verify".into(),
        ));
    }
    let first = uint("first_cycle")?;
    let mp = dir.join("model.toml");
    let mut model = crate::config::load(&mp)
        .map_err(|e| RecordError::Model(e.to_string()))?
        .into_model();
    let events = read_events(dir, model.as_ref(), &meta)?;
    let mut next_event = 0;
    let (ni, no) = (model.inputs().len(), model.outputs().len());
    let mut out = vec![0.0; no];
    let mut inp = vec![0.0; ni];
    let mut rec = vec![0.0; no];
    let mut cycles = 0u64;
    let mut expect_cycle = first;
    let mut last_t: Option<u64> = None;
    for (li, line) in text.lines().enumerate() {
        if li == 0 {
            let cols: Vec<&str> = line.split(',').collect();
            let expect = 2 + ni + no;
            let same = cols.len() == expect
                && cols[..2] == ["cycle", "t_ns"]
                && cols[2..2 + ni]
                    .iter()
                    .zip(model.inputs())
                    .all(|(c, p)| c.strip_prefix("in:") == Some(&p.name))
                && cols[2 + ni..]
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
        let bad = |reason: String| RecordError::Format {
            file: lp.clone(),
            line: li + 1,
            reason,
        };
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != 2 + ni + no {
            return Err(bad(format!(
                "{} values, the header has {}",
                fields.len(),
                2 + ni + no
            )));
        }
        let cycle: u64 = fields[0]
            .parse()
            .map_err(|_| bad(format!("bad cycle number `{}`", fields[0])))?;
        if cycle != expect_cycle {
            return Err(bad(format!(
                "cycle {cycle} where cycle {expect_cycle} follows"
            )));
        }
        expect_cycle += 1;
        let t_ns: u64 = fields[1]
            .parse()
            .map_err(|_| bad(format!("bad deadline time `{}`", fields[1])))?;
        if last_t.is_some_and(|p| t_ns <= p) {
            return Err(bad(format!(
                "deadline {t_ns} ns does not follow {} ns",
                last_t.unwrap_or(0)
            )));
        }
        last_t = Some(t_ns);
        for (slot, t) in inp.iter_mut().chain(rec.iter_mut()).zip(&fields[2..]) {
            *slot = t
                .parse()
                .map_err(|_| bad(format!("`{t}` is not a number")))?;
        }
        // The live-tuning changes this cycle's step first saw, as the loop applied them.
        while let Some(e) = events.get(next_event).filter(|e| e.cycle == cycle) {
            if e.index == usize::MAX {
                // A rebuilt model took over at this cycle: the record keeps its config.
                let mp = dir.join(format!("model_{}.toml", e.old as u32));
                let next = crate::config::load(&mp)
                    .map_err(|e| RecordError::Model(e.to_string()))?
                    .into_model();
                let same = |a: &[Port], b: &[Port]| {
                    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.name == y.name)
                };
                if !same(next.inputs(), model.inputs()) || !same(next.outputs(), model.outputs()) {
                    return Err(RecordError::Format {
                        file: mp,
                        line: 1,
                        reason: "its ports are not the recorded model's".into(),
                    });
                }
                model = next;
                next_event += 1;
                continue;
            }
            let old = model
                .set_tunable(e.index, e.new)
                .map_err(|why| RecordError::Format {
                    file: dir.join("events.csv"),
                    line: e.line,
                    reason: format!("`{}` = {}: the model refuses it ({why:?})", e.name, e.new),
                })?;
            if old.to_bits() != e.old.to_bits() {
                return Err(RecordError::Format {
                    file: dir.join("events.csv"),
                    line: e.line,
                    reason: format!(
                        "`{}` was {old} before cycle {cycle} when replayed, {} when recorded",
                        e.name, e.old
                    ),
                });
            }
            next_event += 1;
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
    if rows > 0 && meta["last_cycle"].as_u64() != Some(expect_cycle - 1) {
        return Err(meta_err(format!(
            "`last_cycle` = {}, loop.csv ends at cycle {}",
            meta["last_cycle"],
            expect_cycle - 1
        )));
    }
    Ok(Verified {
        cycles,
        first_mismatch: None,
    })
}

/// One live-tuning event of a record.
struct Event {
    line: usize,
    cycle: u64,
    name: String,
    index: usize,
    old: f64,
    new: f64,
}

/// `events.csv` (absent in records made before live tuning: no events), in cycle order, each
/// name one of the model's tunables; as many as `meta.json` counts.
fn read_events(
    dir: &Path,
    model: &dyn Model,
    meta: &serde_json::Value,
) -> Result<Vec<Event>, RecordError> {
    let ep = dir.join("events.csv");
    let want = meta["events"].as_u64().unwrap_or(0);
    if !ep.exists() {
        return if want == 0 {
            Ok(Vec::new())
        } else {
            Err(RecordError::Format {
                file: ep,
                line: 1,
                reason: format!("missing: meta.json counts {want} live-tuning events"),
            })
        };
    }
    let text =
        crate::files::read_text_bounded(&ep, crate::files::MAX_TRACE_BYTES).map_err(io(&ep))?;
    let names: Vec<String> = model.tunables().into_iter().map(|t| t.name).collect();
    let mut out: Vec<Event> = Vec::new();
    for (li, line) in text.lines().enumerate().skip(1) {
        let bad = |reason: String| RecordError::Format {
            file: ep.clone(),
            line: li + 1,
            reason,
        };
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 5 {
            return Err(bad(format!(
                "{} fields, `cycle,name,old,new,who` has 5",
                f.len()
            )));
        }
        let cycle: u64 = f[0]
            .parse()
            .map_err(|_| bad(format!("bad cycle `{}`", f[0])))?;
        if f[1].starts_with("fault.") {
            // A fault acted on the frames, never on the model: nothing to replay.
            continue;
        }
        if f[1] == "model.swap" {
            let id: u32 = f[2]
                .parse()
                .map_err(|_| bad(format!("bad model id `{}`", f[2])))?;
            out.push(Event {
                line: li + 1,
                cycle,
                name: f[1].to_string(),
                index: usize::MAX,
                old: f64::from(id),
                new: 0.0,
            });
            continue;
        }
        let index = names
            .iter()
            .position(|n| n == f[1])
            .ok_or_else(|| bad(format!("`{}` is not one of the model's tunables", f[1])))?;
        let num = |t: &str| {
            t.parse::<f64>()
                .map_err(|_| bad(format!("`{t}` is not a number")))
        };
        let (old, new) = (num(f[2])?, num(f[3])?);
        if out.last().is_some_and(|e| e.cycle > cycle) {
            return Err(bad(format!("cycle {cycle} comes after a later one")));
        }
        out.push(Event {
            line: li + 1,
            cycle,
            name: f[1].to_string(),
            index,
            old,
            new,
        });
    }
    let faults = text
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(1).is_some_and(|n| n.starts_with("fault.")))
        .count();
    if (out.len() + faults) as u64 != want {
        return Err(RecordError::Format {
            file: ep,
            line: 1,
            reason: format!("{} events, meta.json counts {want}", out.len() + faults),
        });
    }
    Ok(out)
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
        let r = self.bus.flush();
        self.keep(r, "bus.log");
        let r = self.signals.flush();
        self.keep(r, "signals.csv");
        let r = self.commands.flush();
        self.keep(r, "commands.csv");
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
