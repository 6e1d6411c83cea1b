//! `leafhil fit MEASURED… --config START.toml --free KEY=LO..HI … -o FITTED.toml`: a model's
//! config keys fitted to measured rig runs. Reads the files (the library's
//! [`leafhil::replay::measured`]), runs the fit ([`leafhil::fit`]), writes the fitted config,
//! prints a table or JSON, and on `--report DIR` an HTML page with plots ([`report`]).
//! A progress line on stderr; Ctrl-C stops the search and keeps the best config so far.

mod report;

use std::io::{IsTerminal as _, Write as _};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use serde_json::json;

use leafhil::config::DiskFiles;
use leafhil::fit::{self, FitResult, FreeSpec, Observer, Options, Problem, Progress, TargetSpec};

#[derive(Debug, Args)]
pub struct FitArgs {
    /// Measured runs: CSV traces (columns named as the model's ports, with or without
    /// `in:`/`out:`), records' `loop.csv`, RPC-III files (with `--rpc-map`). Fitted together.
    #[arg(required = true)]
    pub measured: Vec<PathBuf>,
    /// The start config (any model config `run`, `replay`, `bench` and `fmu` take).
    #[arg(long)]
    pub config: PathBuf,
    /// A free parameter: `KEY=LO..HI` (a key by its TOML path, `[N]` or `[*]` for array
    /// elements, `*` for every key of a table: one value for all), `KEY=*LO..HI` (each key's
    /// start value times one factor), `delay_ms=LO..HI` (the responses' lag).
    #[arg(long = "free", required = true, value_name = "KEY=LO..HI")]
    pub free: Vec<String>,
    /// The fitted config to write.
    #[arg(short, long)]
    pub output: PathBuf,
    /// A target and its weight (default: every measured output that does not drive the
    /// model, weight 1, each scaled by its measured range).
    #[arg(long = "target", value_name = "PORT[=WEIGHT]")]
    pub targets: Vec<String>,
    /// The channel map of RPC-III measured files.
    #[arg(long)]
    pub rpc_map: Option<PathBuf>,
    /// Local searches: the start values, then points spread over the bounds.
    #[arg(long, default_value_t = 3)]
    pub starts: usize,
    /// Threads for the Jacobian's columns (default: the machine's cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// An HTML report with hysteresis loops, residuals and the parameter table.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Print the result as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// No progress line.
    #[arg(long)]
    pub quiet: bool,
}

/// The progress line and Ctrl-C. On a terminal one line redrawn at most five times a second;
/// into a pipe or a file a line a second.
struct Line {
    stop: Arc<AtomicBool>,
    last: Option<Instant>,
    quiet: bool,
    tty: bool,
}

impl Observer for Line {
    fn progress(&mut self, p: &Progress) -> fit::Control {
        let every = Duration::from_millis(if self.tty { 200 } else { 1000 });
        if !self.quiet && self.last.is_none_or(|t| t.elapsed() > every) {
            self.last = Some(Instant::now());
            let text = format!(
                "leafhil fit: search {}/{} · {} evaluations · cost {:.6e} · best {:.6e}",
                p.start, p.starts, p.evaluations, p.cost, p.best
            );
            if self.tty {
                eprint!("\r{text}   ");
            } else {
                eprintln!("{text}");
            }
            let _ = std::io::stderr().flush();
        }
        if self.stop.load(Ordering::SeqCst) {
            fit::Control::Stop
        } else {
            fit::Control::Continue
        }
    }
}

pub fn run(a: FitArgs) -> anyhow::Result<()> {
    let text = leafhil::config::read_text(&a.config)?;
    let model = leafhil::config::parse(&a.config, &text)?.into_model();
    let mut measured = Vec::new();
    for m in &a.measured {
        measured.push(leafhil::replay::measured::read(
            m,
            model.as_ref(),
            a.rpc_map.as_deref(),
        )?);
    }
    let specs = a
        .free
        .iter()
        .map(|f| FreeSpec::parse(f))
        .collect::<Result<Vec<_>, _>>()?;
    let targets = a
        .targets
        .iter()
        .map(|t| TargetSpec::parse(t).map_err(anyhow::Error::msg))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let chosen = (!targets.is_empty()).then_some(targets.as_slice());
    let problem = Problem::new(&DiskFiles, &a.config, &text, specs, &measured, chosen)?;
    for d in problem.dropped() {
        eprintln!("leafhil fit: `{d}` never moves in the measured runs: not a target");
    }
    if !a.json {
        for (file, held) in problem.held() {
            let list: Vec<String> = held.iter().map(|(p, v)| format!("{p} = {v}")).collect();
            eprintln!(
                "leafhil fit: {file} does not measure what also drives the model, held at its \
                 default: {}",
                list.join(", ")
            );
        }
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the Ctrl-C handler")?;
    }
    let options = Options {
        starts: a.starts.max(1),
        threads: a
            .threads
            .unwrap_or_else(|| Options::default().threads)
            .max(1),
        ..Options::default()
    };
    let mut line = Line {
        stop,
        last: None,
        quiet: a.quiet || a.json,
        tty: std::io::stderr().is_terminal(),
    };
    let started = Instant::now();
    let result = fit::fit(&problem, options, &mut line);
    if !line.quiet && line.tty {
        eprintln!();
    }
    let fitted = fit::fitted_text(&problem, &result, &a.config.display().to_string());
    std::fs::write(&a.output, &fitted)
        .with_context(|| format!("writing {}", a.output.display()))?;
    if let Some(dir) = &a.report {
        report::write(&problem, &result, &model_names(&a.config, &text)?, dir)?;
    }
    if a.json {
        println!("{}", to_json(&a, &problem, &result, started.elapsed()));
    } else {
        print_table(&a, &result, started.elapsed());
    }
    if result.stopped {
        eprintln!(
            "leafhil fit: stopped (Ctrl-C): {} holds the best point so far",
            a.output.display()
        );
    }
    Ok(())
}

/// The start model's input names, for the report's hysteresis loops.
fn model_names(path: &Path, text: &str) -> anyhow::Result<report::Ports> {
    Ok(report::Ports::of(
        leafhil::config::parse(path, text)?.into_model(),
    ))
}

fn print_table(a: &FitArgs, r: &FitResult, took: Duration) {
    println!(
        "{:<44} {:>12} {:>14} {:>12}  bounds",
        "parameter", "start", "fitted", "std. error"
    );
    for p in &r.params {
        let (v, se) = if p.identifiable {
            (
                format!("{:.6}", p.value),
                p.se.map_or_else(|| "-".into(), |s| format!("{s:.3e}")),
            )
        } else {
            ("(start)".into(), "not identifiable".into())
        };
        println!(
            "{:<44} {:>12} {:>14} {:>12}  {}..{}",
            p.key,
            format!("{:.6}", p.start),
            v,
            se,
            p.lo,
            p.hi
        );
    }
    println!();
    for t in &r.targets {
        println!(
            "RMS residual {:<24} {:>12.4} {} (start {:.4})",
            t.port, t.rms, t.unit, t.rms_start
        );
    }
    println!(
        "cost {:.6e} (start {:.6e}); {} evaluations in {:.1} s, {} searches{}; wrote {}",
        r.cost,
        r.start_cost,
        r.evaluations,
        took.as_secs_f64(),
        r.searches,
        if r.failures > 0 {
            format!(", {} points the model refused", r.failures)
        } else {
            String::new()
        },
        a.output.display()
    );
}

fn to_json(a: &FitArgs, problem: &Problem<'_>, r: &FitResult, took: Duration) -> serde_json::Value {
    json!({
        "config": a.config.display().to_string(),
        "fitted": a.output.display().to_string(),
        "stopped": r.stopped,
        "cost": r.cost,
        "start_cost": r.start_cost,
        "residuals": r.residuals,
        "evaluations": r.evaluations,
        "failures": r.failures,
        "first_failure": r.first_failure.as_ref().map(|(x, e)| json!({"x": x, "error": e})),
        "searches": r.searches,
        "termination": r.termination,
        "seconds": took.as_secs_f64(),
        "x": r.x,
        "params": r.params.iter().map(|p| json!({
            "key": p.key,
            "arg": p.arg,
            "kind": format!("{:?}", p.kind).to_lowercase(),
            "lo": p.lo,
            "hi": p.hi,
            "start": p.start,
            "value": p.value,
            "se": p.se,
            "identifiable": p.identifiable,
        })).collect::<Vec<_>>(),
        "targets": r.targets.iter().map(|t| json!({
            "port": t.port,
            "unit": t.unit,
            "weight": t.weight,
            "scale": t.scale,
            "rms": t.rms,
            "rms_start": t.rms_start,
        })).collect::<Vec<_>>(),
        "correlation": r.correlation,
        "dropped_targets": problem.dropped(),
        "runs": a.measured.iter().map(|m| m.display().to_string()).collect::<Vec<_>>(),
    })
}
