//! The module's functions past the model: the bench, a replay, a record's verification and
//! ports, the fit, a study's design. Each calls the library and turns its result into Python
//! values; none computes a figure of its own.

use std::path::{Path, PathBuf};

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyString};
use serde::Serialize;

use leafhil::config::{self, Built, DiskFiles};
use leafhil::fit::path::Setting;
use leafhil::fit::{self, FitResult, FreeSpec, Options, Problem, Progress, TargetSpec};
use leafhil::model::bench::{self, BenchReport, BogieReport};
use leafhil::replay::record::Verified;
use leafhil::replay::session::{self, CaseStats};
use leafhil::study::{Metric, StudyError};

use crate::{LeafhilError, config_err, record_err};

/// One part's bench, as `leafhil bench --json` prints it.
#[derive(Serialize)]
#[serde(untagged)]
pub(crate) enum Report {
    /// A spring's report.
    Spring(Box<BenchReport>),
    /// A bogie's.
    Bogie(BogieReport),
    /// An assembly's parts by prefix.
    Parts {
        /// Each part's report.
        parts: std::collections::BTreeMap<String, Report>,
    },
}

/// The bench of the config `text` (`path` names it).
pub(crate) fn bench(path: &Path, text: &str) -> PyResult<Report> {
    let parts = config::parse_parts(path, text).map_err(config_err)?;
    let whole = parts.len() == 1 && parts[0].0.is_empty();
    let mut reports = std::collections::BTreeMap::new();
    for (name, built) in parts {
        let rep = match built {
            Built::Spring {
                mut model,
                design_load,
                bench: set,
                ..
            } => Report::Spring(Box::new(
                bench::run(&mut model, design_load, &set)
                    .map_err(|e| config_err(format!("{}: bench: {e}", path.display())))?,
            )),
            Built::Bogie(b) => Report::Bogie(bench::bogie(&b)),
            Built::Assembly(_) | Built::Compensated(_) => {
                return Err(config_err(format!(
                    "{}: part `{name}`: the bench measures springs and bogies (an assembly inside \
                     an assembly, or a [compensation] table, is not one)",
                    path.display()
                )));
            }
        };
        if whole {
            return Ok(rep);
        }
        reports.insert(name, rep);
    }
    Ok(Report::Parts { parts: reports })
}

/// One case replayed in virtual time through the whole stack under the HIL config `config`,
/// recorded into `record` and verified. A case that fails as `leafhil replay` would fail it
/// (not RUN at its end, a model fault, a record not bit-identical) is an error.
pub(crate) fn replay(
    case: &Path,
    config: &Path,
    record: &Path,
    rpc_map: Option<&Path>,
) -> PyResult<CaseStats> {
    let hil = config::hil::load(config).map_err(config_err)?;
    let text = hil.model_text().map_err(config_err)?;
    let model = config::parse(&hil.model_path, &text)
        .map_err(config_err)?
        .into_model();
    let mut o = leafhil::replay::stimulus::open(case, &hil, model.as_ref(), &text, rpc_map)
        .map_err(config_err)?;
    let name = case
        .file_stem()
        .map_or("case".into(), |s| s.to_string_lossy().to_string());
    let c = session::Case {
        name: &name,
        stim: o.stim.as_mut(),
        ticks: o.ticks,
        record: Some(session::RecordTo::new(record)),
    };
    let s = session::run_sim(&hil, model, &text, c, |_, _| {}).map_err(record_err)?;
    match s.failure() {
        Some(why) => Err(LeafhilError::new_err(why)),
        None => Ok(s),
    }
}

/// What `verify` found, as a dict.
pub(crate) fn verified_dict<'py>(
    py: Python<'py>,
    record: &Path,
    v: &Verified,
) -> PyResult<Bound<'py, PyAny>> {
    let d = PyDict::new(py);
    d.set_item("record", record.display().to_string())?;
    d.set_item("cycles", v.cycles)?;
    d.set_item("ok", v.first_mismatch.is_none())?;
    let m = v.first_mismatch.as_ref().map(|m| {
        let d = PyDict::new(py);
        let _ = d.set_item("cycle", m.cycle);
        let _ = d.set_item("output", &m.output);
        let _ = d.set_item("recorded", m.recorded);
        let _ = d.set_item("recomputed", m.recomputed);
        d
    });
    d.set_item("first_mismatch", m)?;
    let k = v.killed.as_ref().map(|k| {
        let d = PyDict::new(py);
        let _ = d.set_item("last_cycle", k.last_cycle);
        let torn = k
            .torn
            .as_ref()
            .map(|t| (t.line, t.reason.clone()).into_pyobject(py).ok());
        let _ = d.set_item("torn", torn.flatten());
        d
    });
    d.set_item("killed", k)?;
    Ok(d.into_any())
}

/// A record's model's inputs and outputs, `(name, unit)` each, in `loop.csv`'s column order:
/// its `model.toml` built with the defaults of the record's `format` (as `verify` builds it).
pub(crate) fn record_ports(
    record: &Path,
    format: &str,
) -> PyResult<(crate::model::Ports, crate::model::Ports)> {
    let p = record.join("model.toml");
    let formats = leafhil::replay::record::LOOP_FORMATS;
    let Some(&(_, defaults)) = formats.iter().find(|(f, _)| *f == format) else {
        let known: Vec<&str> = formats.iter().map(|(f, _)| *f).collect();
        return Err(record_err(format!(
            "{}: format {format:?}: not one this leafhil reads ({})",
            record.join("meta.json").display(),
            known.join(", ")
        )));
    };
    let model = config::load_with(&p, defaults)
        .map_err(record_err)?
        .into_model();
    let of = |ports: &[leafhil::model::Port]| {
        ports
            .iter()
            .map(|p| (p.name.clone(), p.unit.to_string()))
            .collect()
    };
    Ok((of(model.inputs()), of(model.outputs())))
}

/// A fit's arguments, as `leafhil fit` takes them.
pub(crate) struct FitJob {
    pub measured: Vec<PathBuf>,
    pub config: PathBuf,
    pub free: Vec<String>,
    pub targets: Vec<String>,
    pub starts: usize,
    pub threads: Option<usize>,
    pub rpc_map: Option<PathBuf>,
}

/// Stops the search at Ctrl-C: Python's signal handlers run between evaluations.
struct Signals {
    raised: Option<PyErr>,
}

impl fit::Observer for Signals {
    fn progress(&mut self, _: &Progress) -> fit::Control {
        if let Err(e) = Python::attach(|py| py.check_signals()) {
            self.raised = Some(e);
            return fit::Control::Stop;
        }
        fit::Control::Continue
    }
}

/// Runs the fit (the lock released) and returns its result as a dict.
pub(crate) fn fit<'py>(py: Python<'py>, job: &FitJob) -> PyResult<Bound<'py, PyAny>> {
    let text = config::read_text(&job.config).map_err(config_err)?;
    let model = config::parse(&job.config, &text)
        .map_err(config_err)?
        .into_model();
    let measured = job
        .measured
        .iter()
        .map(|m| leafhil::replay::measured::read(m, model.as_ref(), job.rpc_map.as_deref()))
        .collect::<Result<Vec<_>, _>>()
        .map_err(config_err)?;
    let specs = job
        .free
        .iter()
        .map(|f| FreeSpec::parse(f))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let targets = job
        .targets
        .iter()
        .map(|t| TargetSpec::parse(t))
        .collect::<Result<Vec<_>, _>>()
        .map_err(PyValueError::new_err)?;
    let chosen = (!targets.is_empty()).then_some(targets.as_slice());
    let problem = Problem::new(&DiskFiles, &job.config, &text, specs, &measured, chosen)
        .map_err(|e| config_err(e.to_string()))?;
    let options = Options {
        starts: job.starts.max(1),
        threads: job
            .threads
            .unwrap_or_else(|| Options::default().threads)
            .max(1),
        ..Options::default()
    };
    let mut signals = Signals { raised: None };
    let result = py.detach(|| fit::fit(&problem, options, &mut signals));
    if let Some(e) = signals.raised {
        return Err(e);
    }
    let fitted = fit::fitted_text(&problem, &result, &job.config.display().to_string());
    fit_dict(py, &result, fitted)
}

/// A fit's result: its parameters, targets, cost and the fitted config's text.
fn fit_dict<'py>(py: Python<'py>, r: &FitResult, fitted: String) -> PyResult<Bound<'py, PyAny>> {
    let d = PyDict::new(py);
    let params = r
        .params
        .iter()
        .map(|p| {
            let e = PyDict::new(py);
            e.set_item("key", &p.key)?;
            e.set_item("arg", &p.arg)?;
            e.set_item("kind", format!("{:?}", p.kind).to_lowercase())?;
            e.set_item("lo", p.lo)?;
            e.set_item("hi", p.hi)?;
            e.set_item("start", p.start)?;
            e.set_item("value", p.value)?;
            e.set_item("se", p.se)?;
            e.set_item("identifiable", p.identifiable)?;
            Ok(e)
        })
        .collect::<PyResult<Vec<_>>>()?;
    let targets = r
        .targets
        .iter()
        .map(|t| {
            let e = PyDict::new(py);
            e.set_item("port", &t.port)?;
            e.set_item("unit", t.unit)?;
            e.set_item("weight", t.weight)?;
            e.set_item("rms", t.rms)?;
            e.set_item("rms_start", t.rms_start)?;
            Ok(e)
        })
        .collect::<PyResult<Vec<_>>>()?;
    d.set_item("params", params)?;
    d.set_item("targets", targets)?;
    d.set_item("correlation", r.correlation.clone())?;
    d.set_item("cost", r.cost)?;
    d.set_item("start_cost", r.start_cost)?;
    d.set_item("residuals", r.residuals)?;
    d.set_item("evaluations", r.evaluations)?;
    d.set_item("failures", r.failures)?;
    d.set_item("searches", r.searches)?;
    d.set_item("termination", &r.termination)?;
    d.set_item("stopped", r.stopped)?;
    d.set_item("x", r.x.clone())?;
    d.set_item("fitted_text", fitted)?;
    Ok(d.into_any())
}

/// A design's value for `key`: a bool, an int, a float or a str, as TOML writes each.
pub(crate) fn setting(key: &str, v: &Bound<'_, PyAny>) -> PyResult<Setting> {
    // A bool is an int to Python: asked first.
    if v.is_instance_of::<PyBool>() {
        return Ok(Setting::Bool(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        return v.extract::<i64>().map(Setting::Integer).map_err(|_| {
            PyValueError::new_err(format!("design key {key}: {v} does not fit a TOML integer"))
        });
    }
    if v.is_instance_of::<PyFloat>() {
        let x: f64 = v.extract()?;
        if !x.is_finite() {
            return Err(PyValueError::new_err(format!(
                "design key {key}: {x} is not a finite number"
            )));
        }
        return Ok(Setting::Number(x));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(Setting::Text(v.extract()?));
    }
    // numpy's scalars and anything else with __float__.
    match v.extract::<f64>() {
        Ok(x) if x.is_finite() => Ok(Setting::Number(x)),
        _ => Err(PyTypeError::new_err(format!(
            "design key {key}: a number, a bool or a str, not {}",
            v.get_type().name().map_or("?".into(), |n| n.to_string())
        ))),
    }
}

/// A design's `(key path, value)` pairs as settings.
pub(crate) fn settings(pairs: &[(String, Bound<'_, PyAny>)]) -> PyResult<Vec<(String, Setting)>> {
    pairs
        .iter()
        .map(|(k, v)| Ok((k.clone(), setting(k, v)?)))
        .collect()
}

/// Each case's metrics as a dict, or its error as a str.
pub(crate) fn rows<'py>(
    py: Python<'py>,
    out: Vec<Result<Vec<Metric>, StudyError>>,
) -> PyResult<Vec<Bound<'py, PyAny>>> {
    out.into_iter()
        .map(|r| match r {
            Ok(metrics) => {
                let d = PyDict::new(py);
                for (k, v) in metrics {
                    d.set_item(k, v)?;
                }
                Ok(d.into_any())
            }
            Err(e) => Ok(PyString::new(py, &e.to_string()).into_any()),
        })
        .collect()
}
