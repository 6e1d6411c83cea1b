//! Measured runs bound to a model's ports: which columns drive the model, which are targets,
//! the inputs per model step and the targets' samples.
//!
//! Owns the binding rule. A column named as an input port is written into the model's input
//! row; an axis with a mode port (`z.mode`) reads only the setpoint its mode selects (the
//! first of its setpoints when displacement-driven, the second when force-driven), so
//! `z.z_mm` drives a displacement-driven z and `z.fz_n` is then its measured response — a
//! target, since `z.fz_n` is also an output port. A column named as an output port that does
//! not drive the model is a target. `in:`/`out:` prefixes (a record's `loop.csv`) say which
//! side a column is. Reading files is the caller's: this module takes numbers.

use leafhil_model::{Model, units};

/// One named column of a measured run.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// The name as the file writes it: a port, with or without `in:`/`out:`.
    pub name: String,
    /// Its unit, where the file gives one (a CSV trace's `name [unit]`).
    pub unit: Option<String>,
    /// One value per sample.
    pub values: Vec<f64>,
}

/// A measured run as a reader hands it over.
#[derive(Debug, Clone, PartialEq)]
pub struct Measured {
    /// The file, for messages and the fitted config's header.
    pub name: String,
    /// The file's SHA-256, in hex.
    pub sha256: String,
    /// Sample times \[s\], increasing.
    pub times: Vec<f64>,
    /// The columns, each as long as `times`.
    pub columns: Vec<Column>,
}

/// A target as the fit weighs it.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// The output port.
    pub port: String,
    /// Its unit.
    pub unit: &'static str,
    /// Its weight (1 unless `--target PORT=WEIGHT`).
    pub weight: f64,
    /// Its scale: the measured range over every run, in its unit.
    pub scale: f64,
}

/// A target chosen by the user: `PORT` or `PORT=WEIGHT`.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetSpec {
    /// The output port (an `out:` prefix is taken off).
    pub port: String,
    /// Its weight, positive and finite.
    pub weight: f64,
}

impl TargetSpec {
    /// Parses `PORT[=WEIGHT]`.
    pub fn parse(arg: &str) -> Result<Self, String> {
        let (port, w) = match arg.split_once('=') {
            Some((p, w)) => (
                p,
                w.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|w| w.is_finite() && *w > 0.0)
                    .ok_or_else(|| {
                        format!("--target {arg}: the weight `{w}` is not a positive number")
                    })?,
            ),
            None => (arg, 1.0),
        };
        let port = port.trim();
        Ok(Self {
            port: port.strip_prefix("out:").unwrap_or(port).to_string(),
            weight: w,
        })
    }
}

/// A measured target of one run: its output index and samples.
#[derive(Debug, Clone)]
pub(crate) struct RunTarget {
    /// Index into the problem's targets.
    pub target: usize,
    /// The model's output index.
    pub out: usize,
    /// The measured samples (at the run's `times`).
    pub values: Vec<f64>,
}

/// A run bound to the model: its inputs per step and its targets.
#[derive(Debug, Clone)]
pub(crate) struct Run {
    /// The file.
    pub name: String,
    /// The file's SHA-256.
    pub sha256: String,
    /// Model steps.
    pub ticks: usize,
    /// Inputs, `ticks` rows of the model's input width.
    pub inputs: Vec<f64>,
    /// Sample times from the first \[s\].
    pub times: Vec<f64>,
    /// The targets it measures.
    pub targets: Vec<RunTarget>,
    /// The samples compared: `first..last` (those the model reaches at every delay within
    /// the delay's bounds).
    pub window: (usize, usize),
    /// The model step \[s\].
    pub dt: f64,
    /// Inputs that drive the model but the run does not measure: held at their defaults
    /// (port, value).
    pub held: Vec<(String, f64)>,
}

/// A run that cannot be fitted, naming the file and the column.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {reason}")]
pub struct DataError {
    /// The file.
    pub file: String,
    /// What is wrong, with the column and value.
    pub reason: String,
}

/// Where a column goes.
enum Role {
    Input(usize),
    Output(usize),
    Both(usize, usize),
}

fn role(model: &dyn Model, name: &str) -> Option<Role> {
    let (side, port) = match name.split_once(':') {
        Some(("in", p)) => (Some(true), p),
        Some(("out", p)) => (Some(false), p),
        _ => (None, name),
    };
    let i = model.input_index(port).filter(|_| side != Some(false));
    let o = model.output_index(port).filter(|_| side != Some(true));
    match (i, o) {
        (Some(i), Some(o)) => Some(Role::Both(i, o)),
        (Some(i), None) => Some(Role::Input(i)),
        (None, Some(o)) => Some(Role::Output(o)),
        (None, None) => None,
    }
}

/// Whether input `i` is read under the modes of `row` (an axis with a mode port reads one
/// setpoint of its own: the mode's code selects it).
fn drives(model: &dyn Model, row: &[f64], i: usize) -> bool {
    let name = &model.inputs()[i].name;
    let Some((axis, _)) = name.rsplit_once('.') else {
        return true;
    };
    let Some(m) = model.input_index(&format!("{axis}.mode")) else {
        return true;
    };
    if m == i {
        return true;
    }
    let prefix = format!("{axis}.");
    let setpoints: Vec<usize> = (0..model.inputs().len())
        .filter(|&j| j != m && model.inputs()[j].name.starts_with(&prefix))
        .collect();
    let code = row[m];
    setpoints
        .iter()
        .position(|&j| j == i)
        .is_some_and(|p| (code == 0.0 && p == 0) || (code == 1.0 && p == 1))
}

/// The most model steps one run may hold (about 2.8 h at 1 kHz): the inputs are kept in
/// memory for every evaluation.
pub const MAX_STEPS: usize = 10_000_000;

/// Whole model steps in `span` \[s\] at `dt` \[s\] (rounded; 0 for a negative span).
pub(crate) fn steps(span: f64, dt: f64) -> usize {
    let n = (span / dt).round();
    if (0.0..1e15).contains(&n) {
        // In range: 0 ≤ n < 2^53, a whole number.
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let k = n as usize;
        k
    } else {
        0
    }
}

/// For each input of `model`, whether it drives the model under the modes of the input row
/// `row` (the binding rule of this module).
pub fn driving(model: &dyn Model, row: &[f64]) -> Vec<bool> {
    (0..model.inputs().len())
        .map(|i| drives(model, row, i))
        .collect()
}

/// The whole part of a non-negative `p` (0 for anything else, saturating).
pub(crate) fn steps_floor(p: f64) -> usize {
    let f = p.floor();
    if (0.0..1e15).contains(&f) {
        // In range: a whole number 0 ≤ f < 2^53.
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let k = f as usize;
        k
    } else if f >= 1e15 {
        usize::MAX
    } else {
        0
    }
}

fn resample(times: &[f64], values: &[f64], t: f64, cursor: &mut usize) -> f64 {
    while *cursor + 1 < times.len() && times[*cursor + 1] <= t {
        *cursor += 1;
    }
    let i = *cursor;
    if i + 1 < times.len() {
        let w = ((t - times[i]) / (times[i + 1] - times[i])).clamp(0.0, 1.0);
        values[i] + w * (values[i + 1] - values[i])
    } else {
        values[i]
    }
}

fn check(m: &Measured) -> Result<(), DataError> {
    let err = |reason: String| DataError {
        file: m.name.clone(),
        reason,
    };
    if m.times.len() < 2 {
        return Err(err("fewer than two samples: nothing to fit".into()));
    }
    if let Some(k) = m
        .times
        .windows(2)
        .position(|w| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater))
    {
        return Err(err(format!(
            "time does not increase at sample {}: {} s after {} s",
            k + 1,
            m.times[k + 1],
            m.times[k]
        )));
    }
    for c in &m.columns {
        if c.values.len() != m.times.len() {
            return Err(err(format!(
                "column `{}` has {} values for {} times",
                c.name,
                c.values.len(),
                m.times.len()
            )));
        }
        if let Some(k) = c.values.iter().position(|v| !v.is_finite()) {
            return Err(err(format!(
                "column `{}`: sample {k} is {}, not a finite number",
                c.name, c.values[k]
            )));
        }
    }
    Ok(())
}

/// The input row at every step, from the defaults and the input columns.
fn input_rows(
    model: &dyn Model,
    m: &Measured,
    ins: &[(usize, &Column)],
    ticks: usize,
    dt: f64,
) -> Vec<f64> {
    let width = model.inputs().len();
    let defaults = model.default_inputs();
    let t0 = m.times[0];
    let rel: Vec<f64> = m.times.iter().map(|t| t - t0).collect();
    let mut rows = Vec::with_capacity(ticks * width);
    let mut cursors = vec![0; ins.len()];
    for k in 0..ticks {
        let start = rows.len();
        rows.extend_from_slice(&defaults);
        #[allow(clippy::cast_precision_loss)]
        let t = k as f64 * dt;
        for ((i, c), cur) in ins.iter().zip(cursors.iter_mut()) {
            rows[start + i] = resample(&rel, &c.values, t, cur);
        }
    }
    rows
}

/// Input columns (input index) and output columns (output index) of `m`; a column that is no
/// port, or whose unit is not its port's, is an error.
type Split<'m> = (Vec<(usize, &'m Column)>, Vec<(usize, &'m Column)>);

fn split<'m>(model: &dyn Model, m: &'m Measured) -> Result<Split<'m>, String> {
    let mut ins = Vec::new();
    let mut outs = Vec::new();
    for c in &m.columns {
        let (i, o) = match role(model, &c.name) {
            Some(Role::Input(i)) => (Some(i), None),
            Some(Role::Output(o)) => (None, Some(o)),
            Some(Role::Both(i, o)) => (Some(i), Some(o)),
            None => {
                return Err(format!(
                    "column `{}` is not a port of the model (inputs: {}; outputs: {})",
                    c.name,
                    model.input_names().join(", "),
                    model.output_names().join(", ")
                ));
            }
        };
        let port = i.map_or_else(|| &model.outputs()[o.unwrap_or(0)], |i| &model.inputs()[i]);
        if let Some(u) = &c.unit
            && !units::same_unit(u, port.unit)
        {
            return Err(format!(
                "column `{}` is in `{u}`, but the port is in `{}`",
                c.name, port.unit
            ));
        }
        ins.extend(i.map(|i| (i, c)));
        outs.extend(o.map(|o| (o, c)));
    }
    // Modes must hold for the whole run: the targets are chosen by them.
    for (i, c) in &ins {
        if model.inputs()[*i].name.ends_with(".mode") && c.values.iter().any(|v| *v != c.values[0])
        {
            return Err(format!(
                "column `{}` changes the axis mode during the run: fit one mode per file \
                 (split the run where the mode changes)",
                c.name
            ));
        }
    }
    Ok((ins, outs))
}

/// The run's targets among its output columns `outs`, under the modes of the input row
/// `row0`; each new one is added to `targets`.
fn choose_targets(
    model: &dyn Model,
    row0: &[f64],
    outs: &[(usize, &Column)],
    chosen: Option<&[TargetSpec]>,
    targets: &mut Vec<Target>,
) -> Result<Vec<RunTarget>, String> {
    let mut run_targets = Vec::new();
    for &(o, c) in outs {
        let port = &model.outputs()[o];
        // An output whose setpoint drives the model (a displacement on a displacement-driven
        // axis) is the model's own echo of its input, never a target.
        if model
            .input_index(&port.name)
            .is_some_and(|i| drives(model, row0, i))
        {
            if chosen.is_some_and(|ch| ch.iter().any(|t| t.port == port.name)) {
                return Err(format!(
                    "`{}` drives the model in this run (its axis mode): it cannot be a target",
                    port.name
                ));
            }
            continue;
        }
        let weight = match chosen {
            None => 1.0,
            Some(ch) => match ch.iter().find(|t| t.port == port.name) {
                Some(t) => t.weight,
                None => continue,
            },
        };
        let target = targets
            .iter()
            .position(|t| t.port == port.name)
            .unwrap_or_else(|| {
                targets.push(Target {
                    port: port.name.clone(),
                    unit: port.unit,
                    weight,
                    scale: 0.0,
                });
                targets.len() - 1
            });
        run_targets.push(RunTarget {
            target,
            out: o,
            values: c.values.clone(),
        });
    }
    Ok(run_targets)
}

/// Binds `m` to `model`: its inputs per step of `dt` \[s\], and the targets (indices into
/// `targets`, which grows by each new measured output). `chosen` names the targets and their
/// weights (`None`: every measured output that does not drive the model). `delay` is the free
/// delay's bounds \[s\] (0, 0 when none is free).
pub(crate) fn bind(
    model: &dyn Model,
    m: &Measured,
    dt: f64,
    delay: (f64, f64),
    chosen: Option<&[TargetSpec]>,
    targets: &mut Vec<Target>,
) -> Result<Run, DataError> {
    check(m)?;
    let err = |reason: String| DataError {
        file: m.name.clone(),
        reason,
    };
    let (ins, outs) = split(model, m).map_err(err)?;
    let span = m.times[m.times.len() - 1] - m.times[0];
    let ticks = steps(span, dt) + 1;
    if ticks > MAX_STEPS {
        return Err(err(format!(
            "{span} s is {ticks} model steps: at most {MAX_STEPS} a run (split it)"
        )));
    }
    let inputs = input_rows(model, m, &ins, ticks, dt);
    let row0 = &inputs[..model.inputs().len()];
    let run_targets = choose_targets(model, row0, &outs, chosen, targets).map_err(err)?;
    if run_targets.is_empty() {
        return Err(err(format!(
            "no target column: the run measures no output that does not drive the model \
             (columns: {})",
            m.columns
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let t0 = m.times[0];
    let times: Vec<f64> = m.times.iter().map(|t| t - t0).collect();
    // A sample at τ compares with the model at τ − delay: inside the stepped span for every
    // delay the bounds allow.
    #[allow(clippy::cast_precision_loss)]
    let end = (ticks - 1) as f64 * dt;
    let first = times.partition_point(|&t| t - delay.1 < 0.0);
    let last = times.partition_point(|&t| t - delay.0 <= end);
    if first >= last {
        return Err(err(format!(
            "the run ({span} s) is shorter than the delay's bounds: no sample left to compare"
        )));
    }
    // What drives the model but was not measured is held at its default: say so, since a
    // fit against an axis the rig moved but did not log would be silently wrong.
    let held = driving(model, row0)
        .iter()
        .enumerate()
        .filter(|&(i, &d)| {
            d && !model.inputs()[i].name.ends_with(".mode") && !ins.iter().any(|(j, _)| *j == i)
        })
        .map(|(i, _)| (model.inputs()[i].name.clone(), row0[i]))
        .collect();
    Ok(Run {
        name: m.name.clone(),
        sha256: m.sha256.clone(),
        ticks,
        inputs,
        times,
        targets: run_targets,
        window: (first, last),
        dt,
        held,
    })
}

/// Each target's scale (its measured range over every run); a default target that never
/// moves is dropped (returned by name), a chosen one is an error.
pub(crate) fn scale_targets(
    runs: &mut [Run],
    targets: &mut Vec<Target>,
    chosen: bool,
) -> Result<Vec<String>, DataError> {
    for (j, t) in targets.iter_mut().enumerate() {
        let (lo, hi) = runs
            .iter()
            .flat_map(|r| r.targets.iter().filter(|rt| rt.target == j))
            .flat_map(|rt| rt.values.iter())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        t.scale = hi - lo;
    }
    let flat: Vec<usize> = (0..targets.len())
        .filter(|&j| targets[j].scale.is_nan() || targets[j].scale <= 0.0)
        .collect();
    if chosen && let Some(&j) = flat.first() {
        return Err(DataError {
            file: runs
                .iter()
                .map(|r| r.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            reason: format!(
                "target `{}` never moves in the measured runs: it has no scale to weigh it by",
                targets[j].port
            ),
        });
    }
    let dropped: Vec<String> = flat.iter().map(|&j| targets[j].port.clone()).collect();
    // Renumber what is kept.
    let keep: Vec<Option<usize>> = {
        let mut n = 0;
        (0..targets.len())
            .map(|j| {
                (!flat.contains(&j)).then(|| {
                    n += 1;
                    n - 1
                })
            })
            .collect()
    };
    for r in runs.iter_mut() {
        r.targets.retain_mut(|rt| match keep[rt.target] {
            Some(k) => {
                rt.target = k;
                true
            }
            None => false,
        });
    }
    let mut j = 0;
    targets.retain(|_| {
        j += 1;
        keep[j - 1].is_some()
    });
    if targets.is_empty() {
        return Err(DataError {
            file: runs
                .iter()
                .map(|r| r.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            reason: format!(
                "no measured output moves ({}): nothing to fit",
                dropped.join(", ")
            ),
        });
    }
    Ok(dropped)
}
