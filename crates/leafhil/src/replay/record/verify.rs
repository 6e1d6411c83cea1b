//! `verify`: a loop record recomputed offline from its own `model.toml`, every output
//! compared bit for bit, after checking that the record is whole.

use std::path::Path;

use sha2::{Digest, Sha256};

use super::{LOOP_FORMAT, LOOP_FORMATS, RecordError, hex, io};
use crate::config::Defaults;
use crate::model::{Model, Port};

/// The first difference `verify` found.
#[derive(Debug, Clone, PartialEq)]
pub struct Mismatch {
    /// The loop cycle of the row.
    pub cycle: u64,
    /// The output port's name (`out:…` column without the prefix).
    pub output: String,
    /// The value in `loop.csv`.
    pub recorded: f64,
    /// The value the model gives now.
    pub recomputed: f64,
}

/// What `verify` found: how many cycles it recomputed and the first that differs.
#[derive(Debug, Clone, PartialEq)]
pub struct Verified {
    /// Cycles recomputed.
    pub cycles: u64,
    /// `None`: every output of every cycle equal bit for bit.
    pub first_mismatch: Option<Mismatch>,
    /// `Some`: the run was never finalised (killed, or its power lost); what was verified is
    /// every whole row it left.
    pub killed: Option<Killed>,
}

/// A record its run never finalised: the whole rows were verified; what came after them.
#[derive(Debug, Clone, PartialEq)]
pub struct Killed {
    /// The last whole row's cycle (`None`: not one whole row).
    pub last_cycle: Option<u64>,
    /// The torn last row, left out and named.
    pub torn: Option<Torn>,
    /// Rows the run's last checkpoint had synced to the disk (`None`: it made none, or its
    /// record predates checkpoints): what a power loss could not have taken.
    pub synced_rows: Option<u64>,
}

/// A killed run's last row, cut off: left out, never read as data.
#[derive(Debug, Clone, PartialEq)]
pub struct Torn {
    /// Its line of `loop.csv` (1-based, the header line 1).
    pub line: usize,
    /// What is wrong with it: a partial line with no end, a row of the wrong width.
    pub reason: String,
}

/// Recomputes a loop record offline from its own `model.toml` and compares every output bit.
/// Before a single step it checks that the record is whole: `meta.json` finalised and
/// complete (no drops, no write error), `loop.csv`'s SHA-256, row count and cycle range as
/// `meta.json` says, every row's cycle one after the last and its width the header's.
///
/// A record whose run was never finalised (killed, a power loss: `meta.json` without its
/// row count) is evidence up to its last whole row: every whole row is verified, a torn last
/// row (no end of line, or the wrong width) is named in [`Killed`] and left out, never read
/// as data; a bad row before the last is an error, as in any record.
pub fn verify(dir: &Path) -> Result<Verified, RecordError> {
    let meta = Meta::read(dir)?;
    meta.check_complete()?;
    let lp = dir.join("loop.csv");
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
    let finalised = meta.finalised();
    if finalised {
        meta.check_rows(&lp, &bytes, &text)?;
    }
    let model = load_model(&dir.join("model.toml"), meta.defaults)?;
    let events = read_events(dir, model.as_ref(), &meta)?;
    let width = 2 + model.inputs().len() + model.outputs().len();
    let (rows, torn) = if finalised {
        (text.as_ref(), None)
    } else {
        whole_rows(&lp, &text, width)?
    };
    let first = if finalised {
        meta.uint("first_cycle")?
    } else {
        // The first row's cycle, where the run began recording.
        rows.lines()
            .nth(1)
            .and_then(|l| l.split(',').next()?.parse().ok())
            .unwrap_or(0)
    };
    let mut replay = Replay::new(model, events, first, meta.defaults);
    let synced_rows = if finalised {
        None
    } else {
        meta.check_checkpoint(&lp, &bytes)?
    };
    let killed = |replay: &Replay| {
        (!finalised).then(|| Killed {
            last_cycle: (replay.cycles > 0).then(|| replay.expect_cycle - 1),
            torn: torn.clone(),
            synced_rows,
        })
    };
    for (li, line) in rows.lines().enumerate() {
        if li == 0 {
            check_header(&lp, line, replay.model.as_ref())?;
        } else if let Some(m) = replay.row(dir, &lp, li + 1, line)? {
            return Ok(Verified {
                cycles: replay.cycles,
                first_mismatch: Some(m),
                killed: killed(&replay),
            });
        }
    }
    if !finalised {
        return Ok(Verified {
            cycles: replay.cycles,
            first_mismatch: None,
            killed: killed(&replay),
        });
    }
    if meta.value["last_cycle"].as_u64() != Some(replay.expect_cycle - 1) {
        return Err(meta.err(format!(
            "`last_cycle` = {}, loop.csv ends at cycle {}",
            meta.value["last_cycle"],
            replay.expect_cycle - 1
        )));
    }
    Ok(Verified {
        cycles: replay.cycles,
        first_mismatch: None,
        killed: None,
    })
}

/// An unfinalised `loop.csv`'s whole rows (the text up to the last complete line, the header
/// first) and its torn last row, if it has one: a last line with no end of line (the writer
/// was cut off inside it), or a last line of the wrong width.
fn whole_rows<'a>(
    lp: &Path,
    text: &'a str,
    width: usize,
) -> Result<(&'a str, Option<Torn>), RecordError> {
    let lines = text.lines().count();
    if lines == 0 || (lines == 1 && !text.ends_with('\n')) {
        return Err(RecordError::Format {
            file: lp.to_path_buf(),
            line: 1,
            reason: "the run was killed before loop.csv's header was written whole".into(),
        });
    }
    if !text.ends_with('\n') {
        let cut = text.rfind('\n').map_or(0, |i| i + 1);
        let reason = format!(
            "a partial row of {} bytes with no end of line (the write was cut off)",
            text.len() - cut
        );
        return Ok((
            &text[..cut],
            Some(Torn {
                line: lines,
                reason,
            }),
        ));
    }
    let body = text.trim_end_matches('\n');
    let cut = body.rfind('\n').map_or(0, |i| i + 1);
    let last = &body[cut..];
    let n = last.split(',').count();
    if lines > 1 && n != width {
        let reason = format!("{n} values, the header has {width}");
        return Ok((
            &text[..cut],
            Some(Torn {
                line: lines,
                reason,
            }),
        ));
    }
    Ok((text, None))
}

/// A record's `meta.json`.
struct Meta {
    path: std::path::PathBuf,
    value: serde_json::Value,
    /// What the record's configs leave out means, by its format.
    defaults: Defaults,
}

impl Meta {
    fn read(dir: &Path) -> Result<Self, RecordError> {
        let path = dir.join("meta.json");
        let text = std::fs::read_to_string(&path).map_err(io(&path))?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| RecordError::Format {
                file: path.clone(),
                line: e.line(),
                reason: e.to_string(),
            })?;
        let mut meta = Self {
            path,
            value,
            defaults: Defaults::TODAY,
        };
        match LOOP_FORMATS
            .iter()
            .find(|(f, _)| meta.value["format"] == *f)
        {
            Some(&(_, d)) => meta.defaults = d,
            None => {
                return Err(meta.err(format!(
                    "format {}: this leafhil reads \"{LOOP_FORMAT}\" and older down to \"{}\"",
                    meta.value["format"],
                    LOOP_FORMATS[LOOP_FORMATS.len() - 1].0
                )));
            }
        }
        Ok(meta)
    }

    fn err(&self, reason: String) -> RecordError {
        RecordError::Format {
            file: self.path.clone(),
            line: 1,
            reason,
        }
    }

    fn uint(&self, k: &str) -> Result<u64, RecordError> {
        self.value[k].as_u64().ok_or_else(|| {
            self.err(format!(
                "`{k}` = {}: must be a whole number ≥ 0",
                self.value[k]
            ))
        })
    }

    /// An unfinalised record's last checkpoint against its `loop.csv`: the bytes it synced
    /// must all be there and be what it hashed. Fewer, or others, is not what a killed run
    /// leaves (the disk had them) but a cut or changed copy: refused. The rows it synced.
    fn check_checkpoint(&self, lp: &Path, bytes: &[u8]) -> Result<Option<u64>, RecordError> {
        let Some(cp) = self.value.get("checkpoint") else {
            return Ok(None);
        };
        let field = |k: &str| {
            cp[k].as_u64().ok_or_else(|| {
                self.err(format!(
                    "`checkpoint.{k}` = {}: must be a whole number ≥ 0",
                    cp[k]
                ))
            })
        };
        let (rows, synced) = (field("rows")?, field("bytes")?);
        let cut = |reason: String| RecordError::Format {
            file: lp.to_path_buf(),
            line: 1,
            reason,
        };
        let Some(prefix) = usize::try_from(synced).ok().and_then(|n| bytes.get(..n)) else {
            return Err(cut(format!(
                "{} bytes, fewer than the {synced} ({rows} rows) the run's last checkpoint had                  synced to the disk: not what a killed run leaves but a cut copy of one",
                bytes.len()
            )));
        };
        if hex(&Sha256::digest(prefix)) != cp["sha256"].as_str().unwrap_or_default() {
            return Err(cut(format!(
                "its first {synced} bytes ({rows} rows) are not what the run's last checkpoint                  synced (SHA-256 differs): changed after it was written"
            )));
        }
        Ok(Some(rows))
    }

    /// Finalised: `rows` is written at the end of a run.
    fn finalised(&self) -> bool {
        self.value.get("rows").is_some()
    }

    /// A finalised record that dropped rows, failed a write or is not complete is refused.
    fn check_complete(&self) -> Result<(), RecordError> {
        if !self.finalised() {
            return Ok(());
        }
        let dropped = self.uint("dropped")?;
        if dropped > 0 {
            return Err(self.err(format!(
                "incomplete: {dropped} rows were dropped while recording (the real-time \
                 recorder could not keep up); this record cannot be verified"
            )));
        }
        if let Some(e) = self.value["write_error"].as_str() {
            return Err(self.err(format!("incomplete: a write failed while recording: {e}")));
        }
        if self.value["complete"] != true {
            return Err(self.err(format!(
                "`complete` = {}: the record is incomplete",
                self.value["complete"]
            )));
        }
        Ok(())
    }

    /// `loop.csv` (its bytes and text) is what `meta.json` says was written: finalised, the
    /// digest, the row count, not empty.
    fn check_rows(&self, lp: &Path, bytes: &[u8], text: &str) -> Result<(), RecordError> {
        let counted = text.lines().count().saturating_sub(1);
        let last_in_file = text
            .lines()
            .skip(1)
            .filter_map(|l| l.split(',').next()?.parse::<u64>().ok())
            .last();
        if !self.finalised() {
            return Err(self.err(format!(
                "the record was never finalised (a killed run): truncated at cycle {} after \
                 {counted} rows",
                last_in_file.map_or("-".to_string(), |c| c.to_string())
            )));
        }
        let rows = self.uint("rows")?;
        if self.value["sha256"].as_str() != Some(hex(&Sha256::digest(bytes)).as_str()) {
            return Err(RecordError::Format {
                file: lp.to_path_buf(),
                line: 1,
                reason: format!(
                    "SHA-256 differs from meta.json: loop.csv was changed or cut after \
                     recording ({counted} rows on disk, {rows} recorded{})",
                    last_in_file.map_or(String::new(), |c| format!(", the last at cycle {c}"))
                ),
            });
        }
        if counted as u64 != rows {
            return Err(self.err(format!("{rows} rows recorded, {counted} in loop.csv")));
        }
        if rows == 0 {
            return Err(self.err("the record holds no cycles: there is nothing to verify".into()));
        }
        Ok(())
    }
}

fn load_model(path: &Path, defaults: Defaults) -> Result<Box<dyn Model>, RecordError> {
    Ok(crate::config::load_with(path, defaults)
        .map_err(|e| RecordError::Model(e.to_string()))?
        .into_model())
}

/// `loop.csv`'s header names the model's ports: `cycle,t_ns,in:…,out:…`.
fn check_header(lp: &Path, line: &str, model: &dyn Model) -> Result<(), RecordError> {
    let (ni, no) = (model.inputs().len(), model.outputs().len());
    let cols: Vec<&str> = line.split(',').collect();
    let same = cols.len() == 2 + ni + no
        && cols[..2] == ["cycle", "t_ns"]
        && cols[2..2 + ni]
            .iter()
            .zip(model.inputs())
            .all(|(c, p)| c.strip_prefix("in:") == Some(&p.name))
        && cols[2 + ni..]
            .iter()
            .zip(model.outputs())
            .all(|(c, p)| c.strip_prefix("out:") == Some(&p.name));
    if same {
        Ok(())
    } else {
        Err(RecordError::Format {
            file: lp.to_path_buf(),
            line: 1,
            reason: "columns do not match the recorded model's ports".into(),
        })
    }
}

/// The replay of a record's rows: the model, its events, the row buffers, where it is.
struct Replay {
    model: Box<dyn Model>,
    events: Vec<Event>,
    next_event: usize,
    inp: Vec<f64>,
    rec: Vec<f64>,
    out: Vec<f64>,
    cycles: u64,
    expect_cycle: u64,
    last_t: Option<u64>,
    /// For the configs of rebuilt models.
    defaults: Defaults,
}

impl Replay {
    fn new(model: Box<dyn Model>, events: Vec<Event>, first: u64, defaults: Defaults) -> Self {
        let (ni, no) = (model.inputs().len(), model.outputs().len());
        Self {
            model,
            events,
            next_event: 0,
            inp: vec![0.0; ni],
            rec: vec![0.0; no],
            out: vec![0.0; no],
            cycles: 0,
            expect_cycle: first,
            last_t: None,
            defaults,
        }
    }

    /// One row (`line` of `loop.csv`, 1-based `n`): parsed and checked, its cycle's events
    /// applied, the model stepped; the first output that differs, if one does.
    fn row(
        &mut self,
        dir: &Path,
        lp: &Path,
        n: usize,
        line: &str,
    ) -> Result<Option<Mismatch>, RecordError> {
        let cycle = self.parse(lp, n, line)?;
        self.apply_events(dir, cycle)?;
        self.model.step(&self.inp, &mut self.out);
        for (j, (a, b)) in self.rec.iter().zip(&self.out).enumerate() {
            if a.to_bits() != b.to_bits() {
                return Ok(Some(Mismatch {
                    cycle,
                    output: self.model.outputs()[j].name.clone(),
                    recorded: *a,
                    recomputed: *b,
                }));
            }
        }
        self.cycles += 1;
        Ok(None)
    }

    /// Reads a row into the input and recorded-output buffers; its cycle.
    fn parse(&mut self, lp: &Path, n: usize, line: &str) -> Result<u64, RecordError> {
        let bad = |reason: String| RecordError::Format {
            file: lp.to_path_buf(),
            line: n,
            reason,
        };
        let width = 2 + self.inp.len() + self.rec.len();
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != width {
            return Err(bad(format!(
                "{} values, the header has {width}",
                fields.len()
            )));
        }
        let cycle: u64 = fields[0]
            .parse()
            .map_err(|_| bad(format!("bad cycle number `{}`", fields[0])))?;
        if cycle != self.expect_cycle {
            return Err(bad(format!(
                "cycle {cycle} where cycle {} follows",
                self.expect_cycle
            )));
        }
        self.expect_cycle += 1;
        let t_ns: u64 = fields[1]
            .parse()
            .map_err(|_| bad(format!("bad deadline time `{}`", fields[1])))?;
        if let Some(p) = self.last_t.filter(|p| t_ns <= *p) {
            return Err(bad(format!("deadline {t_ns} ns does not follow {p} ns")));
        }
        self.last_t = Some(t_ns);
        for (slot, t) in self
            .inp
            .iter_mut()
            .chain(self.rec.iter_mut())
            .zip(&fields[2..])
        {
            *slot = t
                .parse()
                .map_err(|_| bad(format!("`{t}` is not a number")))?;
        }
        Ok(cycle)
    }

    /// The live-tuning changes and model swaps this cycle's step first saw, as the loop
    /// applied them.
    fn apply_events(&mut self, dir: &Path, cycle: u64) -> Result<(), RecordError> {
        while let Some(e) = self
            .events
            .get(self.next_event)
            .filter(|e| e.cycle == cycle)
        {
            let bad = |reason: String| RecordError::Format {
                file: dir.join("events.csv"),
                line: e.line,
                reason,
            };
            match e.change {
                Change::Swap { model } => {
                    // A rebuilt model took over at this cycle: the record keeps its config.
                    let mp = dir.join(format!("model_{model}.toml"));
                    let next = load_model(&mp, self.defaults)?;
                    let same = |a: &[Port], b: &[Port]| {
                        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.name == y.name)
                    };
                    if !same(next.inputs(), self.model.inputs())
                        || !same(next.outputs(), self.model.outputs())
                    {
                        return Err(RecordError::Format {
                            file: mp,
                            line: 1,
                            reason: "its ports are not the recorded model's".into(),
                        });
                    }
                    self.model = next;
                }
                Change::Tune { index, old, new } => {
                    let was = self.model.set_tunable(index, new).map_err(|why| {
                        bad(format!(
                            "`{}` = {new}: the model refuses it ({why:?})",
                            e.name
                        ))
                    })?;
                    if was.to_bits() != old.to_bits() {
                        return Err(bad(format!(
                            "`{}` was {was} before cycle {cycle} when replayed, {old} when \
                             recorded",
                            e.name
                        )));
                    }
                }
            }
            self.next_event += 1;
        }
        Ok(())
    }
}

/// One event of a record that the model saw: a live-tuning change or a model swap.
struct Event {
    /// Its line of `events.csv`.
    line: usize,
    /// The cycle whose step first saw it.
    cycle: u64,
    /// The tunable's name (`model.swap` for a swap).
    name: String,
    change: Change,
}

/// What an event changed.
#[derive(Clone, Copy)]
enum Change {
    /// Tunable `index` from `old` to `new`.
    Tune { index: usize, old: f64, new: f64 },
    /// A rebuilt model (its config `model_<id>.toml`) took over.
    Swap { model: u32 },
}

/// `events.csv` (absent in records made before live tuning: no events), in cycle order, each
/// name one of the model's tunables; as many as `meta.json` counts.
fn read_events(dir: &Path, model: &dyn Model, meta: &Meta) -> Result<Vec<Event>, RecordError> {
    let ep = dir.join("events.csv");
    let want = meta.value["events"].as_u64().unwrap_or(0);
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
    // A killed run's last event may be cut off inside its line: it never reached a row
    // that is whole either, so it is left out.
    let text = match text.rfind('\n') {
        Some(i) if !meta.finalised() && !text.ends_with('\n') => &text[..=i],
        _ => text.as_str(),
    };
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
                change: Change::Swap { model: id },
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
            change: Change::Tune { index, old, new },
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
