//! `verify`: a loop record recomputed offline from its own `model.toml`, every output
//! compared bit for bit, after checking that the record is whole.

use std::path::Path;

use sha2::{Digest, Sha256};

use super::{LOOP_FORMAT, RecordError, hex, io};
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
