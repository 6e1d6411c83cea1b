//! A loop record's ports as an MTS RPC-III time history (what RPC Pro, nCode and the
//! `rpc3-file` package read): one channel per port, named as `loop.csv` names it
//! (`out:z.fz_n`), with the model port's unit, `DELTA_T` the loop's step.
//!
//! RPC-III has no time channel: samples are uniform. A cycle an overrun skipped (a gap in
//! `t_ns`) is filled by holding the last row — what the rig saw on the bus — and counted, so
//! the caller says so. Two streaming passes over `loop.csv`: the first finds the length and
//! each channel's range (the int16 scale must be in the header before the data), the second
//! writes; one data group in memory.

use std::fs::File;
use std::io::{BufReader, Seek, SeekFrom};
use std::path::Path;

use leafhil_formats::rpc3::{self, Channel, DataType, Spec};

use super::{ExportError, LoopCsv, Output, Progress, each_line, loop_meta, open_loop_csv};

/// What an RPC-III export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Rpc3Export {
    /// Samples per channel written.
    pub samples: u64,
    /// Of those, cycles the record skipped (overruns) that hold the last row.
    pub held: u64,
    /// The channels, as `loop.csv` names them, with their units.
    pub channels: Vec<(String, String)>,
    /// The run was never finalised: exported to its last whole row (the header's
    /// `LEAFHIL_RECORD` says so).
    pub cut: Option<super::CutShort>,
}

/// The columns `wanted` names, as (column index, name, unit): a `loop.csv` column name
/// (`out:z.fz_n`, `in:z.z_mm`) or a bare port name, an output before an input; none given
/// means every output.
fn columns(
    header: &[String],
    wanted: &[String],
    model: &dyn crate::model::Model,
    file: &Path,
) -> Result<Vec<(usize, String, String)>, ExportError> {
    let unit_of = |col: &str| -> Option<String> {
        let (side, name) = col.split_once(':')?;
        let ports = match side {
            "in" => model.inputs(),
            "out" => model.outputs(),
            _ => return None,
        };
        ports
            .iter()
            .find(|p| p.name == name)
            .map(|p| p.unit.to_string())
    };
    let names: Vec<String> = if wanted.is_empty() {
        header
            .iter()
            .filter(|h| h.starts_with("out:"))
            .cloned()
            .collect()
    } else {
        wanted
            .iter()
            .map(|w| {
                if w.contains(':') {
                    w.clone()
                } else if header.contains(&format!("out:{w}")) {
                    format!("out:{w}")
                } else {
                    format!("in:{w}")
                }
            })
            .collect()
    };
    names
        .into_iter()
        .map(|n| {
            let i =
                header
                    .iter()
                    .position(|h| *h == n)
                    .ok_or_else(|| ExportError::Unsupported {
                        file: file.to_path_buf(),
                        line: 1,
                        reason: format!(
                            "no column `{n}` (the record's ports are {})",
                            header[2..].join(", ")
                        ),
                    })?;
            let unit = unit_of(&n).unwrap_or_default();
            Ok((i, n, unit))
        })
        .collect()
}

/// Parses the fields `cols` (and `t_ns`, field 1) of one `loop.csv` row into `vals`.
fn parse_row(
    line: &str,
    width: usize,
    cols: &[(usize, String, String)],
    vals: &mut [f64],
    (file, li): (&Path, usize),
) -> Result<u64, ExportError> {
    let bad = |reason: String| ExportError::Unsupported {
        file: file.to_path_buf(),
        line: li,
        reason,
    };
    let f: Vec<&str> = line.trim_end().split(',').collect();
    if f.len() != width {
        return Err(bad(format!("{} fields, the header has {width}", f.len())));
    }
    let t = f[1]
        .parse::<u64>()
        .map_err(|_| bad(format!("t_ns `{}` is not a whole number", f[1])))?;
    for (v, (i, name, _)) in vals.iter_mut().zip(cols) {
        *v = f[*i]
            .parse::<f64>()
            .map_err(|_| bad(format!("`{name}` = `{}` is not a number", f[*i])))?;
    }
    Ok(t)
}

/// What pass 1 over `loop.csv` found: the first and last cycle's `t_ns`, the cycles missing
/// between (held over in the file), each channel's range.
struct Span {
    first: u64,
    last: u64,
    held: u64,
    lo: Vec<f64>,
    hi: Vec<f64>,
}

/// Pass 1 over `loop.csv` (`r` after its header of `hlen` of `total` bytes, file `lp`):
/// the span, the gaps, each channel's range; every row a later cycle of the `step_ns` step.
fn span(
    r: &mut BufReader<File>,
    lp: &Path,
    (width, cols): (usize, &[(usize, String, String)]),
    (hlen, total): (u64, u64),
    step_ns: u64,
    progress: Progress,
) -> Result<Span, ExportError> {
    // Pass 1: the span, the gaps, each channel's range.
    let mut vals = vec![0.0; cols.len()];
    let mut lo = vec![f64::INFINITY; cols.len()];
    let mut hi = vec![f64::NEG_INFINITY; cols.len()];
    let (mut first, mut last) = (None::<u64>, 0u64);
    let mut held = 0u64;
    let mut rows = 0usize;
    each_line(
        &mut LoopCsv::rows(r, hlen, total),
        lp,
        1,
        |read| progress(hlen + read, 2 * total),
        |li, line| {
            rows = li;
            let t = parse_row(line, width, cols, &mut vals, (lp, li))?;
            if let Some(f) = first {
                if t <= last || (t - f) % step_ns != 0 {
                    return Err(ExportError::Unsupported {
                        file: lp.to_path_buf(),
                        line: li,
                        reason: format!(
                            "t_ns {t} after {last}: not a later cycle of the {step_ns} ns step"
                        ),
                    });
                }
                held += (t - last) / step_ns - 1;
            } else {
                first = Some(t);
            }
            last = t;
            for ((v, l), h) in vals.iter().zip(&mut lo).zip(&mut hi) {
                *l = l.min(*v);
                *h = h.max(*v);
            }
            Ok(())
        },
    )?;
    let Some(first) = first else {
        return Err(ExportError::Unsupported {
            file: lp.to_path_buf(),
            line: rows.max(1),
            reason: "the record holds no cycles".into(),
        });
    };
    Ok(Span {
        first,
        last,
        held,
        lo,
        hi,
    })
}

/// The header of an export of `cols` (their ranges `lo`, `hi`), `samples` at `step_ns`: the
/// channels with their scales, the date, the exporter, and a cut-short run's note.
fn spec(
    cols: &[(usize, String, String)],
    (lo, hi): (&[f64], &[f64]),
    (step_ns, samples): (u64, u64),
    data: DataType,
    cut: Option<&super::CutShort>,
) -> Spec {
    let channels: Vec<Channel> = cols
        .iter()
        .zip(lo.iter().zip(hi))
        .map(|((_, name, unit), (&l, &h))| Channel {
            name: name.clone(),
            unit: unit.clone(),
            scale: rpc3::int16_scale(l.abs().max(h.abs())),
            limits: (l, h),
        })
        .collect();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    Spec {
        delta_t: step_ns as f64 * 1e-9,
        data_type: data,
        time_type: "RESPONSE",
        channels,
        samples,
        extra: vec![
            ("DATE".into(), leafhil_formats::time::iso8601(now)),
            (
                "OPERATION".into(),
                format!("leafhil {} export", env!("CARGO_PKG_VERSION")),
            ),
        ]
        .into_iter()
        .chain(cut.map(|c| ("LEAFHIL_RECORD".into(), c.note())))
        .collect(),
    }
}

/// The loop record in `dir` written to `out` as an RPC-III time history of the ports
/// `ports` (every output when empty), stored as `data`.
pub fn export_rpc3(
    dir: &Path,
    ports: &[String],
    data: DataType,
    out: &Path,
    progress: Progress,
) -> Result<Rpc3Export, ExportError> {
    let (step_ns, model) = loop_meta(dir)?;
    let LoopCsv {
        path: lp,
        mut r,
        head,
        head_bytes: hlen,
        size: total,
        cut,
    } = open_loop_csv(dir)?;
    let io = |cause| ExportError::Io {
        file: lp.clone(),
        cause,
    };
    let cols = columns(&head, ports, model.as_ref(), &lp)?;
    let width = head.len();
    let Span {
        first,
        last,
        held,
        lo,
        hi,
    } = span(
        &mut r,
        &lp,
        (width, &cols),
        (hlen, total),
        step_ns,
        progress,
    )?;
    let mut vals = vec![0.0; cols.len()];
    let samples = (last - first) / step_ns + 1;
    let spec = spec(&cols, (&lo, &hi), (step_ns, samples), data, cut.as_ref());
    // Pass 2: write, holding the last row over gaps.
    r.seek(SeekFrom::Start(hlen)).map_err(io)?;
    let (output, w) = Output::create(out)?;
    let refused = |e: rpc3::Rpc3Error| ExportError::Write {
        file: out.to_path_buf(),
        reason: e.to_string(),
    };
    let mut wr = rpc3::Writer::new(w, spec).map_err(refused)?;
    let mut prev: Option<u64> = None;
    let mut row = vec![0.0; cols.len()];
    each_line(
        &mut LoopCsv::rows(&mut r, hlen, total),
        &lp,
        1,
        |read| progress(total + hlen + read, 2 * total),
        |li, line| {
            let t = parse_row(line, width, &cols, &mut vals, (&lp, li))?;
            if let Some(p) = prev {
                for _ in 1..(t - p) / step_ns {
                    wr.push(&row).map_err(refused)?;
                }
            }
            row.copy_from_slice(&vals);
            wr.push(&row).map_err(refused)?;
            prev = Some(t);
            Ok(())
        },
    )?;
    let w = wr.finish().map_err(refused)?;
    output.commit(w)?;
    Ok(Rpc3Export {
        samples,
        held,
        channels: cols.into_iter().map(|(_, n, u)| (n, u)).collect(),
        cut,
    })
}
