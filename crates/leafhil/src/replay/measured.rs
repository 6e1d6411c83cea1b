//! Measured runs for `leafhil fit`: a rig's CSV log (the trace format, its columns named as
//! the model's ports, with or without `in:`/`out:`), a leafhil record's `loop.csv`, or an
//! RPC-III file through a channel map — each read into a [`Measured`] of sampled columns; and
//! synthetic ones (a model driven by a stimulus, its responses delayed, noisy and quantised as
//! a DBC carries them), for studies and the fit's own proof.
//!
//! Owns reading and writing those files; the binding to the model and the fit are
//! [`crate::fit`]'s. Every error names the file and, where there is one, the line.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};
use thiserror::Error;

use super::columns::{ColumnsError, LoopData};
use super::rig::Stimulus;
use super::road::SplitMix;
use super::trace::{CsvTrace, TraceError};
use crate::fit::{Column, Measured};
use crate::model::Model;

/// Why a measured run cannot be read.
#[derive(Debug, Error)]
pub enum MeasuredError {
    /// A CSV or RPC-III file that does not read (file and line, or byte offset).
    #[error(transparent)]
    Trace(#[from] TraceError),
    /// A record's `loop.csv` that does not read.
    #[error(transparent)]
    Record(#[from] ColumnsError),
    /// Samples that cannot be fitted as they stand.
    #[error("{file}: {reason}")]
    Bad {
        /// The file.
        file: PathBuf,
        /// What is wrong, with the value.
        reason: String,
    },
}

/// A time step longer than this many times the run's median step is a gap in the data.
pub(crate) const GAP_FACTOR: f64 = 10.0;

/// Every name a measured column may have for `model`: its ports bare, and `in:`/`out:` ones,
/// each with its unit.
fn names(model: &dyn Model) -> Vec<(String, &'static str)> {
    let mut v: Vec<(String, &'static str)> = Vec::new();
    for p in model.inputs().iter().chain(model.outputs()) {
        if !v.iter().any(|(n, _)| *n == p.name) {
            v.push((p.name.clone(), p.unit));
        }
    }
    v.extend(
        model
            .inputs()
            .iter()
            .map(|p| (format!("in:{}", p.name), p.unit)),
    );
    v.extend(
        model
            .outputs()
            .iter()
            .map(|p| (format!("out:{}", p.name), p.unit)),
    );
    v
}

fn digest(path: &Path) -> Result<String, MeasuredError> {
    let bytes =
        crate::files::read_bounded(path, crate::files::MAX_TRACE_BYTES).map_err(|cause| {
            TraceError::Read {
                file: path.to_path_buf(),
                cause,
            }
        })?;
    Ok(super::record::hex(&Sha256::digest(&bytes)))
}

fn is_record(path: &Path) -> bool {
    path.file_name().is_some_and(|n| n == "loop.csv")
}

fn is_rpc3(path: &Path) -> bool {
    path.extension().and_then(|e| e.to_str()).is_some_and(|e| {
        matches!(
            e.to_ascii_lowercase().as_str(),
            "rsp" | "drv" | "tim" | "rpc"
        )
    })
}

/// Reads a measured run for `model`: a record's `loop.csv` (one row a model step), an
/// RPC-III file (`.rsp`, `.drv`, `.tim`, `.rpc`; `rpc_map` binds its channels, else their
/// names do), or a CSV trace.
pub fn read(
    path: &Path,
    model: &dyn Model,
    rpc_map: Option<&Path>,
) -> Result<Measured, MeasuredError> {
    let names = names(model);
    let ports: Vec<(&str, &str)> = names.iter().map(|(n, u)| (n.as_str(), *u)).collect();
    #[allow(clippy::cast_precision_loss)]
    let dt = model.step_ns() as f64 * 1e-9;
    let sha256 = digest(path)?;
    let name = path.display().to_string();
    let (times, columns) = if is_record(path) {
        record_columns(path, &names, dt)?
    } else {
        let trace = if is_rpc3(path) {
            super::rpc::load_rpc3(path, rpc_map, &ports, dt)?.0
        } else {
            CsvTrace::load(path, &ports, dt)?
        };
        let (times, cols) = trace.into_columns();
        let columns = cols
            .into_iter()
            .map(|(i, values)| Column {
                name: names[i].0.clone(),
                unit: Some(names[i].1.to_string()),
                values,
            })
            .collect();
        (times, columns)
    };
    check_gaps(path, &times)?;
    Ok(Measured {
        name,
        sha256,
        times,
        columns,
    })
}

/// A record's columns: every `in:` and `out:` one, a row a step of `dt`.
fn record_columns(
    path: &Path,
    names: &[(String, &'static str)],
    dt: f64,
) -> Result<(Vec<f64>, Vec<Column>), MeasuredError> {
    let data = LoopData::load(path)?;
    #[allow(clippy::cast_precision_loss)]
    let times = (0..data.rows.len()).map(|k| k as f64 * dt).collect();
    let mut columns = Vec::new();
    for (c, h) in data.header.iter().enumerate() {
        if !(h.starts_with("in:") || h.starts_with("out:")) {
            continue;
        }
        let unit = names
            .iter()
            .find(|(n, _)| n == h)
            .map(|(_, u)| u.to_string());
        columns.push(Column {
            name: h.clone(),
            unit,
            values: data.rows.iter().map(|r| r[c]).collect(),
        });
    }
    Ok((times, columns))
}

/// Refuses a gap: a step over [`GAP_FACTOR`] times the median (the fit would interpolate
/// across what was never measured).
fn check_gaps(path: &Path, times: &[f64]) -> Result<(), MeasuredError> {
    if times.len() < 3 {
        return Ok(());
    }
    let mut steps: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    let at = steps.clone();
    steps.sort_by(f64::total_cmp);
    let median = steps[steps.len() / 2];
    if let Some(k) = at.iter().position(|s| *s > GAP_FACTOR * median) {
        return Err(MeasuredError::Bad {
            file: path.to_path_buf(),
            reason: format!(
                "a gap of {:.4} s after t = {:.4} s (sample {}; samples every {median:.4} s): \
                 the fit interpolates nothing that was not measured — split the run there",
                at[k],
                times[k],
                k + 1
            ),
        });
    }
    Ok(())
}

/// How a synthetic measurement is taken.
#[derive(Debug, Clone, PartialEq)]
pub struct Synth {
    /// The ports written, in order: the driving inputs as commanded, the responses as
    /// measured.
    pub ports: Vec<String>,
    /// Gaussian noise on a response: (port, σ in its unit).
    pub noise: Vec<(String, f64)>,
    /// Quantisation of a column (the DBC's factor): (port, step in its unit).
    pub quantum: Vec<(String, f64)>,
    /// The responses' lag behind the inputs, in model steps.
    pub delay_steps: usize,
    /// The noise's seed.
    pub seed: u64,
}

impl Synth {
    /// The rig of seed 001 Fig. 5 measuring a spring through `dbc/leafhil.dbc`: the vertical,
    /// brake and lateral axes' modes, setpoints and responses; the setpoints as the DBC carries
    /// them (0.01 mm, 5 N), the responses `delay_steps` late with Gaussian noise (40 N on the
    /// vertical force, 0.01 mm on the displacements) and quantised likewise.
    pub fn rig_dbc(delay_steps: usize, seed: u64) -> Self {
        let s = |v: &[&str]| v.iter().map(|p| p.to_string()).collect::<Vec<_>>();
        let mm = s(&["z.z_mm", "brake.x_mm", "y.y_mm"]);
        let n = s(&["z.fz_n", "brake.fx_n", "y.fy_n"]);
        Self {
            ports: s(&[
                "z.mode",
                "brake.mode",
                "y.mode",
                "z.z_mm",
                "z.fz_n",
                "brake.x_mm",
                "brake.fx_n",
                "y.y_mm",
                "y.fy_n",
            ]),
            noise: vec![
                ("z.fz_n".into(), 40.0),
                ("brake.x_mm".into(), 0.01),
                ("y.y_mm".into(), 0.01),
            ],
            quantum: mm
                .into_iter()
                .map(|p| (p, 0.01))
                .chain(n.into_iter().map(|p| (p, 5.0)))
                .collect(),
            delay_steps,
            seed,
        }
    }
}

/// A standard normal value (Box–Muller) from the road's generator. Both uniforms are taken
/// in (0, 1] (one grid step up, exactly), so the logarithm is finite.
fn normal(rng: &mut SplitMix) -> f64 {
    const STEP: f64 = f64::EPSILON / 2.0; // 2⁻⁵³
    let (a, b) = (rng.unit() + STEP, rng.unit() + STEP);
    (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
}

/// Runs `model` over `ticks` steps of `stim` and measures `synth.ports` as a rig would:
/// inputs as commanded, responses (the outputs) `delay_steps` late, with noise, each column
/// quantised. Names the run `name`. Also returns each response's true measurement error
/// (measured − the model's delayed output, noise and quantisation together) as an RMS per
/// port, in `synth.ports` order (0 for inputs).
pub fn synthesize(
    name: &str,
    model: &mut dyn Model,
    stim: &mut dyn Stimulus,
    ticks: u64,
    synth: &Synth,
) -> (Measured, Vec<f64>) {
    let n_in = model.inputs().len();
    let mut input = model.default_inputs();
    let mut output = vec![0.0; model.outputs().len()];
    let mut rng = SplitMix(synth.seed);
    let idx: Vec<(Option<usize>, Option<usize>)> = synth
        .ports
        .iter()
        .map(|p| (model.input_index(p), model.output_index(p)))
        .collect();
    let mut rows_in: Vec<Vec<f64>> = Vec::new();
    let mut rows_out: Vec<Vec<f64>> = Vec::new();
    let defaults = model.default_inputs();
    for k in 0..ticks {
        input.copy_from_slice(&defaults[..n_in]);
        stim.at(k, &mut input);
        model.step(&input, &mut output);
        rows_in.push(input.clone());
        rows_out.push(output.clone());
    }
    let drives = rows_in
        .first()
        .map(|r| crate::fit::data::driving(model, r))
        .unwrap_or_default();
    let quantum = |p: &str, v: f64| {
        synth
            .quantum
            .iter()
            .find(|(q, _)| q == p)
            .map_or(v, |(_, q)| (v / q).round() * q)
    };
    let mut columns: Vec<Column> = Vec::new();
    let mut err_rms = Vec::new();
    for (p, (i, o)) in synth.ports.iter().zip(&idx) {
        let driving = i.is_some_and(|i| drives[i]);
        let sigma = synth
            .noise
            .iter()
            .find(|(q, _)| q == p)
            .map_or(0.0, |n| n.1);
        let (unit, values, err) = match (driving, i, o) {
            (true, Some(i), _) | (false, Some(i), None) => (
                model.inputs()[*i].unit,
                rows_in
                    .iter()
                    .map(|r| quantum(p, r[*i]))
                    .collect::<Vec<_>>(),
                0.0,
            ),
            (false, _, Some(o)) => {
                let mut sq = 0.0;
                let vals: Vec<f64> = (0..rows_out.len())
                    .map(|k| {
                        let truth = rows_out[k.saturating_sub(synth.delay_steps)][*o];
                        let m = quantum(p, truth + sigma * normal(&mut rng));
                        sq += (m - truth) * (m - truth);
                        m
                    })
                    .collect();
                #[allow(clippy::cast_precision_loss)]
                let rms = (sq / vals.len().max(1) as f64).sqrt();
                (model.outputs()[*o].unit, vals, rms)
            }
            _ => continue,
        };
        err_rms.push(err);
        columns.push(Column {
            name: p.clone(),
            unit: Some(unit.to_string()),
            values,
        });
    }
    #[allow(clippy::cast_precision_loss)]
    let dt = model.step_ns() as f64 * 1e-9;
    #[allow(clippy::cast_precision_loss)]
    let times = (0..rows_in.len()).map(|k| k as f64 * dt).collect();
    (
        Measured {
            name: name.to_string(),
            sha256: String::new(),
            times,
            columns,
        },
        err_rms,
    )
}

/// `m` as a CSV trace `read` takes back: `time [s]`, then `port [unit]` columns; the numbers
/// as shortest round-trip floats.
pub fn write_csv(m: &Measured) -> String {
    let mut s = String::from("time [s]");
    for c in &m.columns {
        s.push_str(&format!(
            ",{} [{}]",
            c.name,
            c.unit.as_deref().unwrap_or("")
        ));
    }
    s.push('\n');
    for (k, t) in m.times.iter().enumerate() {
        s.push_str(&t.to_string());
        for c in &m.columns {
            s.push(',');
            s.push_str(&c.values[k].to_string());
        }
        s.push('\n');
    }
    s
}
