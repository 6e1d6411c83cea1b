//! The loop's record, loop side and disk side: [`LoopRecorder`] (a [`CycleObserver`] that
//! copies each cycle into fixed-size rows, never allocating, never waiting in real time) and
//! the writer thread behind [`LoopRecordWriter`] that writes `loop.csv`, `events.csv` and
//! `meta.json`.

use std::fmt::Write as _;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

use crossbeam_channel::{Sender, TryRecvError, bounded};
use sha2::{Digest, Sha256};

use super::{
    CHUNK, CLEAR_ALL, EVENT, FAULT_EVENT, MAX_PORTS, MAX_QUEUED, RecordError, SWAP_EVENT, hex, io,
    who_name, write_json,
};
use crate::model::Model;
use crate::rt::hil::CycleObserver;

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
            n: crate::num::clamp_u32(vals.len()),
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
                first: crate::num::clamp_u32(first),
                n: crate::num::clamp_u32(n),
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

/// The writer thread's state: the two files, the digest of `loop.csv`, the cycle being
/// assembled from its pieces and how much of it has come.
struct RowWriter {
    w: BufWriter<std::fs::File>,
    ev: BufWriter<std::fs::File>,
    /// `loop.csv`, for the error's message.
    lp: PathBuf,
    digest: Sha256,
    line: String,
    cur: Vec<f64>,
    cur_cycle: Option<u64>,
    filled: usize,
    /// The model's tunables' names, by index.
    tunables: Vec<String>,
    failed: Arc<AtomicBool>,
    out: Written,
    /// `loop.csv`'s bytes so far, its header included.
    bytes: u64,
    /// The durability policy: what is written reaches the disk at most this long after.
    sync: Checkpoints,
}

/// The writer's periodic sync: both files to the disk, then `meta.json`'s checkpoint (rows,
/// bytes and the digest of what is now on the disk), so a power loss costs at most one
/// interval and `verify` can tell a killed run's record from a cut copy of one.
struct Checkpoints {
    every: std::time::Duration,
    last: std::time::Instant,
    meta_path: PathBuf,
    meta: serde_json::Value,
}

impl RowWriter {
    /// The first write error: said at once, not at the end (the run goes on, the record is
    /// lost), and kept.
    fn fail(&mut self, e: &std::io::Error) {
        if self.out.error.is_none() {
            let msg = format!("{}: {e}", self.lp.display());
            eprintln!(
                "leafhil: record write failed: {msg}; the loop keeps serving the rig, \
                 the record is marked incomplete"
            );
            self.out.error = Some(msg);
            self.failed.store(true, Ordering::Relaxed);
        }
    }

    /// Syncs and checkpoints if an interval has passed since the last (see [`Checkpoints`]).
    fn maybe_sync(&mut self) {
        if self.out.error.is_some() || self.sync.last.elapsed() < self.sync.every {
            return;
        }
        self.sync.last = std::time::Instant::now();
        let synced = self
            .w
            .flush()
            .and_then(|()| self.w.get_ref().sync_data())
            .and_then(|()| self.ev.flush())
            .and_then(|()| self.ev.get_ref().sync_data());
        if let Err(e) = synced {
            return self.fail(&e);
        }
        let mut meta = self.sync.meta.clone();
        meta["checkpoint"] = serde_json::json!({
            "rows": self.out.rows,
            "bytes": self.bytes,
            "last_cycle": self.out.last_cycle,
            "events": self.out.events,
            "sha256": hex(&self.digest.clone().finalize()),
        });
        if let Err(e) = replace_synced(&self.sync.meta_path, &meta) {
            self.fail(&e);
        }
    }

    /// `events.csv`'s line of row `r`, if it is an event.
    fn event_line(&self, r: &Row) -> Option<String> {
        match r.first {
            SWAP_EVENT => Some(format!(
                "{},model.swap,{},0,{}\n",
                r.cycle,
                crate::num::saturating_u32(r.v[0]),
                who_name(r.v[1])
            )),
            // For the reader: the model never sees a fault, `verify` skips it.
            FAULT_EVENT => Some(format!(
                "{},fault.{}.tx{},{:?},{:?},{}\n",
                r.cycle,
                crate::rt::fault::KIND_NAMES
                    .get(crate::num::saturating_usize(r.v[0]))
                    .copied()
                    .unwrap_or("clear_all"),
                crate::num::saturating_usize(r.v[1]),
                r.v[4],
                r.v[2],
                who_name(r.v[3])
            )),
            EVENT => Some(format!(
                "{},{},{:?},{:?},{}\n",
                r.cycle,
                self.tunables
                    .get(crate::num::saturating_usize(r.v[0]))
                    .map_or("?", String::as_str),
                r.v[1],
                r.v[2],
                who_name(r.v[3])
            )),
            _ => None,
        }
    }

    /// Takes one piece of a cycle (or an event) and writes what is whole.
    fn take(&mut self, r: &Row) {
        if self.out.error.is_some() {
            return; // keep draining so the loop never waits on a dead disk
        }
        if let Some(l) = self.event_line(r) {
            match self.ev.write_all(l.as_bytes()) {
                Ok(()) => self.out.events += 1,
                Err(e) => self.fail(&e),
            }
            return;
        }
        let (first, n) = (r.first as usize, r.n as usize);
        let width = self.cur.len();
        if first == 0 {
            (self.cur_cycle, self.filled) = (Some(r.cycle), 0);
        } else if self.cur_cycle != Some(r.cycle) || self.filled != first {
            // The rest of a cycle whose start was dropped: counted there.
            return;
        }
        if first + n > width {
            return;
        }
        self.cur[first..first + n].copy_from_slice(&r.v[..n]);
        self.filled = first + n;
        if self.filled < width {
            return;
        }
        self.line.clear();
        let _ = write!(self.line, "{},{}", r.cycle, r.t_ns);
        for v in &self.cur {
            let _ = write!(self.line, ",{v:?}");
        }
        self.line.push('\n');
        match self.w.write_all(self.line.as_bytes()) {
            Ok(()) => {
                self.digest.update(self.line.as_bytes());
                self.bytes += self.line.len() as u64;
                self.out.rows += 1;
                self.out.first_cycle.get_or_insert(r.cycle);
                self.out.last_cycle = Some(r.cycle);
            }
            Err(e) => self.fail(&e),
        }
    }

    /// Flushes and syncs both files; what was written.
    fn finish(mut self) -> Written {
        if let Err(e) = self.w.flush().and_then(|()| self.w.get_ref().sync_all()) {
            self.fail(&e);
        }
        if let Err(e) = self.ev.flush().and_then(|()| self.ev.get_ref().sync_all()) {
            self.fail(&e);
        }
        self.out.sha256 = hex(&self.digest.finalize());
        self.out
    }
}

/// Writes `value` to `path` so that a power loss leaves the old file or the new one, never
/// half of either: a temporary file beside it, synced, renamed over it, the folder synced.
fn replace_synced(path: &Path, value: &serde_json::Value) -> std::io::Result<()> {
    let tmp = path.with_extension("json.tmp");
    let text = serde_json::to_vec_pretty(value).map_err(std::io::Error::other)?;
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&text)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)?;
    if let Some(dir) = path.parent() {
        std::fs::File::open(dir)?.sync_all()?;
    }
    Ok(())
}

/// How often the writer syncs a record to the disk by default \[ms\]: a power loss costs at
/// most this much of a run (`leafhil run --record-sync-ms`).
pub const DEFAULT_SYNC_MS: u64 = 1000;

/// The shortest and the longest sync interval a run takes \[ms\].
pub const SYNC_MS_RANGE: (u64, u64) = (10, 600_000);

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
    /// Rows on disk (cycles and events).
    pub rows: u64,
    /// Cycles the loop could not hand over (real time, the channel full).
    pub dropped: u64,
    /// The first write error, if the disk refused (the rows after it are not on disk).
    pub write_error: Option<String>,
    /// No drop and no write error: `verify` can check every cycle.
    pub complete: bool,
}

/// `loop.csv`'s format tag in `meta.json`. Format 4 is format 3's files with today's config
/// defaults (a spring's stack tied); `verify` reads both, each with its own defaults.
pub const LOOP_FORMAT: &str = "leafhil loop record 4";

/// The formats `verify` reads, and the meaning each gives the keys a record's config leaves
/// out.
pub const LOOP_FORMATS: [(&str, crate::config::Defaults); 2] = [
    (LOOP_FORMAT, crate::config::Defaults::TODAY),
    ("leafhil loop record 3", crate::config::Defaults::RECORD_3),
];

/// Starts a loop record in `dir`: `model.toml` (the config text), `loop.csv`, `meta.json`
/// (written now with `"complete": false`, finalised by [`LoopRecordWriter::finish`] with the
/// row count, the cycle range and the SHA-256 of `loop.csv` — a killed run's record says so).
pub fn start_loop(
    dir: &Path,
    model_config: &str,
    model: &dyn Model,
    delivery: Delivery,
) -> Result<(LoopRecorder, LoopRecordWriter), RecordError> {
    start_loop_synced(
        dir,
        model_config,
        model,
        delivery,
        std::time::Duration::from_millis(DEFAULT_SYNC_MS),
    )
}

/// [`start_loop`] whose writer syncs what it wrote to the disk every `sync_every` (and
/// checkpoints `meta.json`): the writer thread does it, the loop never waits for the disk.
pub fn start_loop_synced(
    dir: &Path,
    model_config: &str,
    model: &dyn Model,
    delivery: Delivery,
    sync_every: std::time::Duration,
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
    for n in model.input_names() {
        let _ = write!(header, ",in:{n}");
    }
    for n in model.output_names() {
        let _ = write!(header, ",out:{n}");
    }
    header.push('\n');
    w.write_all(header.as_bytes()).map_err(io(&lp))?;
    let meta = serde_json::json!({
        "format": LOOP_FORMAT,
        "step_ns": model.step_ns(),
        "inputs": model.input_names(),
        "outputs": model.output_names(),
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
    let mut digest = Sha256::new();
    digest.update(header.as_bytes());
    let rows = RowWriter {
        w,
        ev,
        lp: lp.clone(),
        digest,
        line: String::with_capacity(4096),
        cur: vec![0.0f64; width],
        cur_cycle: None,
        filled: 0,
        tunables,
        failed: failed.clone(),
        bytes: header.len() as u64,
        sync: Checkpoints {
            every: sync_every,
            last: std::time::Instant::now(),
            meta_path: metap.clone(),
            meta: meta.clone(),
        },
        out: Written {
            rows: 0,
            events: 0,
            first_cycle: None,
            last_cycle: None,
            sha256: String::new(),
            error: None,
        },
    };
    let handle = spawn_writer(rows, rx).map_err(io(dir))?;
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

/// The writer thread: takes the loop's rows as they come, syncs at its interval, and at the
/// end (the recorder dropped) flushes and syncs what is left.
fn spawn_writer(
    mut rows: RowWriter,
    rx: crossbeam_channel::Receiver<Row>,
) -> std::io::Result<JoinHandle<Written>> {
    std::thread::Builder::new()
        .name("leafhil-record".into())
        .spawn(move || -> Written {
            loop {
                // Polled, so the loop never has to wake this thread (a futex wake would cost
                // the real-time thread a syscall per row).
                match rx.try_recv() {
                    Ok(r) => rows.take(&r),
                    Err(TryRecvError::Empty) => {
                        std::thread::sleep(std::time::Duration::from_millis(2))
                    }
                    Err(TryRecvError::Disconnected) => break,
                }
                rows.maybe_sync();
            }
            rows.finish()
        })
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
        // Finalised, the record says all a checkpoint said and more.
        if let Some(m) = meta.as_object_mut() {
            m.remove("checkpoint");
        }
        replace_synced(&metap, &meta).map_err(io(&metap))?;
        Ok(RecordOutcome {
            rows: w.rows,
            dropped,
            write_error: w.error,
            complete,
        })
    }
}
