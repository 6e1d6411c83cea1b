//! leafhil-fit: a model config's keys fitted to measured rig runs (seed 004 §1.5: the model
//! on a test-rig model, its parameters fitted to the test results).
//!
//! A [`Problem`] is a start config, its free parameters ([`FreeSpec`]: a key by its TOML
//! path, a group's scale, or the responses' delay, each with bounds) and the measured runs
//! ([`Measured`]: columns named as the model's ports). [`fit`] replays the measured inputs
//! through the model exactly as `verify` replays a record, takes weighted least squares of
//! the targets (each scaled by its measured range), searches the bounded space with
//! Levenberg–Marquardt from several starts, and reports each parameter's standard error and
//! correlations — and a parameter the data does not determine as such, left at its start.
//!
//! Owns the fit. Pure and deterministic: no I/O (files arrive as numbers and text, nested
//! configs through the caller's [`Files`]), no clock; threads only for a Jacobian's columns,
//! whose results do not depend on how many run. Reading the files is the `leafhil` library's.

#![forbid(unsafe_code)]

pub mod data;
pub mod free;
mod objective;
pub mod path;
mod solve;
mod stats;

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use leafhil_model::config::{self, Files};

pub use data::{Column, DataError, MAX_STEPS, Measured, Target, TargetSpec};
pub use free::{DELAY, Free, FreeError, FreeSpec, Kind};
pub use objective::EvalError;
pub use stats::SE_SHARE;

use data::Run;
use free::Space;
use objective::Objective;
use solve::{Search, State};

/// Why a fit cannot start, or could not end with a result.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// A `--free` argument that cannot be taken.
    #[error(transparent)]
    Free(#[from] FreeError),
    /// The start config is refused by the model.
    #[error("{0}")]
    Config(#[from] config::ConfigError),
    /// A measured run that cannot be fitted.
    #[error(transparent)]
    Data(#[from] DataError),
    /// No free parameter, or no start.
    #[error("{0}")]
    Usage(String),
    /// The model cannot replay the measured runs at the start values.
    #[error("at the start values: {0}")]
    Start(EvalError),
}

/// How the search runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Options {
    /// Local searches: the start values, then points spread over the bounds (a Halton
    /// sequence), the best kept. At least 1.
    pub starts: usize,
    /// Threads for a Jacobian's columns (1: this thread only).
    pub threads: usize,
    /// Each local search may take `patience · (free parameters + 1)` evaluations.
    pub patience: usize,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            starts: 3,
            threads: std::thread::available_parallelism().map_or(1, usize::from),
            patience: 20,
        }
    }
}

/// Where the search is, after each evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Which local search (from 1), of `starts` (a refit without an undetermined parameter
    /// counts on).
    pub start: usize,
    /// Local searches planned.
    pub starts: usize,
    /// Model evaluations so far (each a replay of every run).
    pub evaluations: usize,
    /// This evaluation's cost (NaN where the model failed there).
    pub cost: f64,
    /// The best cost so far.
    pub best: f64,
}

/// Whether the search goes on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// Go on.
    Continue,
    /// Stop now and keep the best point so far (Ctrl-C).
    Stop,
}

/// Sees the search's progress; may stop it.
pub trait Observer {
    /// Called after every evaluation.
    fn progress(&mut self, p: &Progress) -> Control;
}

/// An observer that watches nothing.
pub struct Quiet;

impl Observer for Quiet {
    fn progress(&mut self, _: &Progress) -> Control {
        Control::Continue
    }
}

/// A fit ready to run: the start config, its free parameters, the runs bound to the model.
pub struct Problem<'f> {
    path: PathBuf,
    files: &'f (dyn Files + Sync),
    space: Space,
    runs: Vec<Run>,
    targets: Vec<Target>,
    dropped: Vec<String>,
    start_residuals: Vec<f64>,
}

impl<'f> Problem<'f> {
    /// Binds `free` to the start config `text` (from `path`; the files it names are read
    /// through `files`), checks that the model takes each parameter at both its bounds, and
    /// binds the measured runs. `chosen` names the targets and their weights; `None`: every
    /// measured output that does not drive the model, weight 1.
    pub fn new(
        files: &'f (dyn Files + Sync),
        path: &Path,
        text: &str,
        free: Vec<FreeSpec>,
        measured: &[Measured],
        chosen: Option<&[TargetSpec]>,
    ) -> Result<Self, FitError> {
        if free.is_empty() {
            return Err(FitError::Usage(
                "nothing to fit: give at least one --free KEY=LO..HI".into(),
            ));
        }
        if measured.is_empty() {
            return Err(FitError::Usage("no measured run to fit to".into()));
        }
        let space = Space::new(text, free)?;
        let model = config::parse(files, path, text)?.into_model();
        check_bounds(files, path, &space)?;
        #[allow(clippy::cast_precision_loss)]
        let dt = model.step_ns() as f64 * 1e-9;
        let delay = space
            .free
            .iter()
            .find(|f| f.spec.kind == Kind::Delay)
            .map_or((0.0, 0.0), |f| (f.spec.lo * 1e-3, f.spec.hi * 1e-3));
        let mut targets = Vec::new();
        let mut runs = Vec::new();
        for m in measured {
            runs.push(data::bind(
                model.as_ref(),
                m,
                dt,
                delay,
                chosen,
                &mut targets,
            )?);
        }
        if let Some(ch) = chosen
            && let Some(t) = ch
                .iter()
                .find(|t| !targets.iter().any(|g| g.port == t.port))
        {
            return Err(FitError::Usage(format!(
                "--target {}: no measured run has this output (or it is not an output port)",
                t.port
            )));
        }
        let dropped = data::scale_targets(&mut runs, &mut targets, chosen.is_some())?;
        let mut p = Self {
            path: path.to_path_buf(),
            files,
            space,
            runs,
            targets,
            dropped,
            start_residuals: Vec::new(),
        };
        let start = p.space.start();
        let mut r = Vec::new();
        p.objective()
            .residuals(&start, &mut r)
            .map_err(FitError::Start)?;
        p.start_residuals = r;
        Ok(p)
    }

    fn objective(&self) -> Objective<'_> {
        Objective {
            space: &self.space,
            files: self.files,
            path: &self.path,
            runs: &self.runs,
            targets: &self.targets,
        }
    }

    /// The free parameters, bound.
    pub fn free(&self) -> &[Free] {
        &self.space.free
    }

    /// The targets, with their scales.
    pub fn targets(&self) -> &[Target] {
        &self.targets
    }

    /// Per run (its file), the inputs that drive the model but the run does not measure,
    /// held at their defaults (port, value): a rig axis held still needs no column, one that
    /// moved without being logged makes the fit wrong.
    pub fn held(&self) -> Vec<(&str, &[(String, f64)])> {
        self.runs
            .iter()
            .filter(|r| !r.held.is_empty())
            .map(|r| (r.name.as_str(), r.held.as_slice()))
            .collect()
    }

    /// Default targets dropped because they never move in the data.
    pub fn dropped(&self) -> &[String] {
        &self.dropped
    }

    /// How many residuals the objective has (targets × compared steps over every run).
    pub fn residual_count(&self) -> usize {
        self.objective().len()
    }

    /// The residuals at `x` (one value per free parameter): what the optimizer minimises
    /// half the sum of squares of. Public so a referee can compare.
    pub fn residuals(&self, x: &[f64]) -> Result<Vec<f64>, EvalError> {
        let mut r = Vec::new();
        self.objective().residuals(x, &mut r)?;
        Ok(r)
    }

    /// The config text at `x`, without a header.
    pub fn text_at(&self, x: &[f64]) -> String {
        self.space.text_at(x)
    }

    /// Each run's targets, measured and modelled at `x`, at each compared sample, for plots.
    pub fn series(&self, x: &[f64]) -> Result<Vec<RunSeries>, EvalError> {
        let r = self.residuals(x)?;
        let delay = self.space.delay_s(x);
        let mut at = 0;
        let mut out = Vec::new();
        for run in &self.runs {
            let (i0, i1) = run.window;
            let width = run.inputs.len() / run.ticks.max(1);
            let mut targets = Vec::new();
            for rt in &run.targets {
                let tg = &self.targets[rt.target];
                let measured = rt.values[i0..i1].to_vec();
                let model = measured
                    .iter()
                    .zip(&r[at..at + (i1 - i0)])
                    .map(|(y, e)| y + e * tg.scale / tg.weight)
                    .collect();
                at += i1 - i0;
                targets.push((tg.port.clone(), measured, model));
            }
            // The inputs that caused each sample: the model's step at τ − delay.
            let inputs = run.times[i0..i1]
                .iter()
                .map(|t| {
                    let k = data::steps_floor(((t - delay) / run.dt).round()).min(run.ticks - 1);
                    run.inputs[k * width..(k + 1) * width].to_vec()
                })
                .collect();
            out.push(RunSeries {
                name: run.name.clone(),
                times: run.times[i0..i1].to_vec(),
                inputs,
                targets,
            });
        }
        Ok(out)
    }
}

/// Each parameter at each of its bounds (the others at their start): the model must take it.
fn check_bounds(files: &(dyn Files + Sync), path: &Path, space: &Space) -> Result<(), FitError> {
    let start = space.start();
    for (i, f) in space.free.iter().enumerate() {
        if f.spec.kind == Kind::Delay {
            continue;
        }
        for (which, v) in [("lower", f.spec.lo), ("upper", f.spec.hi)] {
            let mut x = start.clone();
            x[i] = v;
            if let Err(e) = config::parse(files, path, &space.text_at(&x)) {
                return Err(FitError::Free(FreeError {
                    arg: f.spec.arg.clone(),
                    reason: format!("the model refuses the {which} bound {v}: {}", e.reason),
                }));
            }
        }
    }
    Ok(())
}

/// One run's targets as measured and as modelled, for plots.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSeries {
    /// The file.
    pub name: String,
    /// The compared samples' times \[s from the run's first\].
    pub times: Vec<f64>,
    /// The model's input row that each compared sample answers.
    pub inputs: Vec<Vec<f64>>,
    /// (output port, measured, modelled), one value per compared sample.
    pub targets: Vec<(String, Vec<f64>, Vec<f64>)>,
}

/// One free parameter's result.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamResult {
    /// The key path (or `delay_ms`).
    pub key: String,
    /// The argument as given.
    pub arg: String,
    /// Value, scale or delay.
    pub kind: Kind,
    /// Bounds.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
    /// Start value.
    pub start: f64,
    /// Fitted value (the start value where not identifiable).
    pub value: f64,
    /// Standard error from the Jacobian at the optimum (`None` where not identifiable).
    pub se: Option<f64>,
    /// Whether the data determines it.
    pub identifiable: bool,
}

/// One target's result.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetResult {
    /// The output port.
    pub port: String,
    /// Its unit.
    pub unit: &'static str,
    /// Its weight.
    pub weight: f64,
    /// Its scale (measured range).
    pub scale: f64,
    /// RMS of model − measured at the start, in its unit.
    pub rms_start: f64,
    /// RMS of model − measured at the fit, in its unit.
    pub rms: f64,
}

/// What a fit found.
#[derive(Debug, Clone, PartialEq)]
pub struct FitResult {
    /// Each free parameter, in argument order.
    pub params: Vec<ParamResult>,
    /// Each target.
    pub targets: Vec<TargetResult>,
    /// Correlations between the identifiable parameters (argument order; 0 where either is
    /// not identifiable).
    pub correlation: Vec<Vec<f64>>,
    /// ½ Σ r² at the start.
    pub start_cost: f64,
    /// ½ Σ r² at the fit.
    pub cost: f64,
    /// Residuals (targets × compared steps).
    pub residuals: usize,
    /// Model evaluations (each a replay of every run), Jacobians included.
    pub evaluations: usize,
    /// Evaluations at which the model failed (stepped back from).
    pub failures: usize,
    /// The first failure, with its point, where there was one.
    pub first_failure: Option<(Vec<f64>, String)>,
    /// Local searches run.
    pub searches: usize,
    /// Stopped by the observer before the end: the best point so far.
    pub stopped: bool,
    /// Why the last local search ended.
    pub termination: String,
    /// The fitted values, one per free parameter.
    pub x: Vec<f64>,
}

/// Fits `problem`: local searches from the start and from spread points, the best kept; then
/// a parameter the data does not determine is set back to its start and the rest refitted,
/// until every one left is determined.
pub fn fit(problem: &Problem<'_>, options: Options, observer: &mut dyn Observer) -> FitResult {
    let obj = problem.objective();
    let bounds: Vec<(f64, f64)> = problem
        .space
        .free
        .iter()
        .map(|f| (f.spec.lo, f.spec.hi))
        .collect();
    let ranges: Vec<f64> = bounds.iter().map(|(lo, hi)| hi - lo).collect();
    let n = bounds.len();
    let starts = options.starts.max(1);
    let search = Search {
        obj: &obj,
        bounds: &bounds,
        threads: options.threads.max(1),
        state: RefCell::new(State {
            evaluations: 0,
            failures: 0,
            first_failure: None,
            best: None,
            stop: false,
            start: 1,
            starts,
            observer,
        }),
    };
    let x_start = problem.space.start();
    let patience = options.patience.max(1);
    let mut active: Vec<usize> = (0..n).collect();
    let mut termination = String::new();
    let mut best: Option<(f64, Vec<f64>)> = None;
    let mut searches = 0;
    for s in 0..starts {
        searches += 1;
        search.state.borrow_mut().start = s + 1;
        let x0 = if s == 0 {
            x_start.clone()
        } else {
            solve::halton(s, n)
                .iter()
                .zip(&bounds)
                .map(|(h, (lo, hi))| lo + (hi - lo) * (0.05 + 0.9 * h))
                .collect()
        };
        let (x, why) = solve::local(&search, &x0, &active, patience);
        termination = format!("{why:?}");
        let c = search.eval(&x);
        if c.1 && best.as_ref().is_none_or(|b| solve::cost(&c.0) < b.0) {
            best = Some((solve::cost(&c.0), x));
        }
        if search.state.borrow().stop {
            break;
        }
    }
    let mut x = pick_best(&search, best, &x_start);
    let mut identifiable = vec![true; n];
    let st = loop {
        let (r, _) = search.eval(&x);
        let j = search.jacobian(&x, &r, &active);
        let act_ranges: Vec<f64> = active.iter().map(|&i| ranges[i]).collect();
        let st = stats::stats(&j, &r, &act_ranges);
        let stop = search.state.borrow().stop;
        match st.worst {
            Some(w) if !stop && active.len() > 1 => {
                let i = active[w];
                identifiable[i] = false;
                x[i] = x_start[i];
                active.remove(w);
                // The best point so far had it away from its start: not a candidate now.
                search.state.borrow_mut().best = None;
                searches += 1;
                search.state.borrow_mut().start = searches;
                search.state.borrow_mut().starts = searches;
                let (xn, why) = solve::local(&search, &x, &active, patience);
                termination = format!("{why:?}");
                x = pick_best(&search, Some((f64::INFINITY, xn)), &x);
            }
            Some(w) => {
                identifiable[active[w]] = false;
                x[active[w]] = x_start[active[w]];
                break (st, active.clone());
            }
            None => break (st, active.clone()),
        }
    };
    finish(problem, &search, x, identifiable, st, searches, termination)
}

/// The best point the search saw among the evaluated ones that stepped (the searches' ends
/// and anything better seen on the way); the start if none did.
fn pick_best(search: &Search<'_>, end: Option<(f64, Vec<f64>)>, fallback: &[f64]) -> Vec<f64> {
    let seen = search.state.borrow().best.clone();
    match (end, seen) {
        (Some(e), Some(s)) if s.0 < e.0 => s.1,
        (Some(e), _) => e.1,
        (None, Some(s)) => s.1,
        (None, None) => fallback.to_vec(),
    }
}

fn finish(
    problem: &Problem<'_>,
    search: &Search<'_>,
    x: Vec<f64>,
    identifiable: Vec<bool>,
    (st, active): (stats::Stats, Vec<usize>),
    searches: usize,
    termination: String,
) -> FitResult {
    let n = x.len();
    let (r, _) = search.eval(&x);
    let mut se = vec![None; n];
    let mut correlation = vec![vec![0.0; n]; n];
    for (a, &i) in active.iter().enumerate() {
        if identifiable[i] {
            se[i] = st.se[a];
        }
        for (b, &k) in active.iter().enumerate() {
            if identifiable[i] && identifiable[k] {
                correlation[i][k] = st.corr[a][b];
            }
        }
        correlation[i][i] = 1.0;
    }
    let params = problem
        .space
        .free
        .iter()
        .enumerate()
        .map(|(i, f)| ParamResult {
            key: f.spec.key.clone(),
            arg: f.spec.arg.clone(),
            kind: f.spec.kind,
            lo: f.spec.lo,
            hi: f.spec.hi,
            start: f.start,
            value: x[i],
            se: se[i],
            identifiable: identifiable[i] && se[i].is_some(),
        })
        .collect();
    let targets = target_rms(problem, &problem.start_residuals, &r);
    let state = search.state.borrow();
    FitResult {
        params,
        targets,
        correlation,
        start_cost: solve::cost(&problem.start_residuals),
        cost: solve::cost(&r),
        residuals: r.len(),
        evaluations: state.evaluations,
        failures: state.failures,
        first_failure: state
            .first_failure
            .as_ref()
            .map(|(x, e)| (x.clone(), e.to_string())),
        searches,
        stopped: state.stop,
        termination,
        x,
    }
}

/// Each target's RMS residual in its unit, at the start and at the fit.
fn target_rms(problem: &Problem<'_>, r0: &[f64], r: &[f64]) -> Vec<TargetResult> {
    let mut sums = vec![(0.0, 0.0, 0usize); problem.targets.len()];
    let mut at = 0;
    for run in &problem.runs {
        let n = run.window.1 - run.window.0;
        for rt in &run.targets {
            let s = &mut sums[rt.target];
            for k in at..at + n {
                s.0 += r0[k] * r0[k];
                s.1 += r[k] * r[k];
            }
            s.2 += n;
            at += n;
        }
    }
    problem
        .targets
        .iter()
        .zip(sums)
        .map(|(t, (s0, s1, cnt))| {
            #[allow(clippy::cast_precision_loss)]
            let c = cnt.max(1) as f64;
            let unit = t.scale / t.weight;
            TargetResult {
                port: t.port.clone(),
                unit: t.unit,
                weight: t.weight,
                scale: t.scale,
                rms_start: (s0 / c).sqrt() * unit,
                rms: (s1 / c).sqrt() * unit,
            }
        })
        .collect()
}

/// The marker lines around a fitted config's header; a header between them is replaced when
/// a fitted config is fitted again.
pub const HEADER_OPEN: &str = "# ── leafhil fit ──";
/// The header's last line.
pub const HEADER_CLOSE: &str = "# ── end of leafhil fit ──";

/// The fitted config: `text_at(result.x)` under a header saying which keys were fitted, from
/// which files (their SHA-256), the final cost and each target's RMS residual. `start` names
/// the start config in it.
pub fn fitted_text(problem: &Problem<'_>, result: &FitResult, start: &str) -> String {
    let mut h = vec![
        HEADER_OPEN.to_string(),
        format!("# Fitted by `leafhil fit` from {start}, to:"),
    ];
    for run in &problem.runs {
        h.push(format!("#   {} (sha256 {})", run.name, run.sha256));
    }
    for p in &result.params {
        let v = if p.identifiable {
            format!(
                "{} ± {} (start {}, bounds {}..{})",
                p.value,
                p.se.map_or_else(|| "?".into(), |s| format!("{s:.3e}")),
                p.start,
                p.lo,
                p.hi
            )
        } else {
            format!(
                "not identifiable from these runs: left at its start {}",
                p.start
            )
        };
        let what = match p.kind {
            Kind::Scale => format!("{} (scale)", p.key),
            Kind::Delay => "delay_ms (the responses' lag; not a config key)".into(),
            Kind::Value => p.key.clone(),
        };
        h.push(format!("# fitted {what} = {v}"));
    }
    h.push(format!(
        "# cost ½Σr² = {:.6e} (start {:.6e}), {} residuals, {} evaluations{}",
        result.cost,
        result.start_cost,
        result.residuals,
        result.evaluations,
        if result.stopped {
            "; STOPPED before the end: the best point so far"
        } else {
            ""
        }
    ));
    for t in &result.targets {
        h.push(format!(
            "# RMS residual {} = {:.6} {} (start {:.6})",
            t.port, t.rms, t.unit, t.rms_start
        ));
    }
    h.push(HEADER_CLOSE.to_string());
    let body = problem.text_at(&result.x);
    let body = strip_header(&body);
    format!("{}\n{}", h.join("\n"), body)
}

/// `text` without a fit header at its top.
fn strip_header(text: &str) -> &str {
    if let Some(rest) = text.strip_prefix(HEADER_OPEN)
        && let Some(end) = rest.find(HEADER_CLOSE)
    {
        return rest[end + HEADER_CLOSE.len()..].trim_start_matches('\n');
    }
    text
}
