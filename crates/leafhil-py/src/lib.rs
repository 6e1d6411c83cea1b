//! leafhil in Python: the extension module `leafhil._native` that the `leafhil` package wraps.
//!
//! Owns the translation between Python and the libraries, and nothing else: a numpy array
//! into the model's input slices and its outputs back, a config path or text into a model, a
//! library error into a Python exception carrying its message (file, line, key, value). Every
//! figure is computed by the libraries (`leafhil`, `leafhil-model`, `leafhil-fit`), with the
//! interpreter's lock released while they run, so other Python threads go on. The Python side
//! (`python/leafhil`) adds what is Python's: DataFrames, the study's engines.

mod arrays;
mod model;
mod tasks;

use std::path::PathBuf;

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

create_exception!(
    leafhil,
    LeafhilError,
    PyException,
    "An error of leafhil's libraries: the message names the file, line, key and value."
);
create_exception!(
    leafhil,
    ConfigError,
    LeafhilError,
    "A config, load case or trace leafhil refuses: file, line, key, value and why."
);
create_exception!(
    leafhil,
    RecordError,
    LeafhilError,
    "A record that cannot be read, is not whole, or cannot be written."
);

/// A library error as the Python exception of its kind.
pub(crate) fn config_err(e: impl std::fmt::Display) -> PyErr {
    ConfigError::new_err(e.to_string())
}

/// A record error as `RecordError`.
pub(crate) fn record_err(e: impl std::fmt::Display) -> PyErr {
    RecordError::new_err(e.to_string())
}

/// What a `config` argument is: a path to a file, or the config's text itself.
pub(crate) enum ConfigArg {
    /// A file on disk.
    Path(PathBuf),
    /// TOML text (the files it names are read relative to the working directory).
    Text(String),
}

impl ConfigArg {
    /// An `os.PathLike` is a path; a `str` is text when it has a newline or an `=` (no config
    /// file is named so), else a path.
    pub(crate) fn of(arg: &Bound<'_, PyAny>) -> PyResult<Self> {
        if let Ok(s) = arg.extract::<String>() {
            if s.contains('\n') || s.contains('=') {
                return Ok(Self::Text(s));
            }
            return Ok(Self::Path(PathBuf::from(s)));
        }
        arg.extract::<PathBuf>().map(Self::Path).map_err(|_| {
            pyo3::exceptions::PyTypeError::new_err(format!(
                "config: a path (str or os.PathLike) or TOML text, not {}",
                arg.get_type().name().map_or("?".into(), |n| n.to_string())
            ))
        })
    }

    /// The path errors name (`<text>` for text) and the config's text, every file it names
    /// inlined (what a record stores: it builds alone, on any machine).
    pub(crate) fn resolve(&self) -> PyResult<(PathBuf, String)> {
        match self {
            Self::Path(p) => Ok((
                p.clone(),
                leafhil::config::record_text(p).map_err(config_err)?,
            )),
            Self::Text(t) => Ok((PathBuf::from("<text>"), t.clone())),
        }
    }
}

/// The config's text with every file it names inlined: what a study ships to its workers.
#[pyfunction]
fn config_text(py: Python<'_>, config: &Bound<'_, PyAny>) -> PyResult<(String, String)> {
    let arg = ConfigArg::of(config)?;
    let (p, t) = py.detach(|| arg.resolve())?;
    Ok((p.display().to_string(), t))
}

/// The virtual test bench of a spring, a bogie, or each part of an assembly by its prefix.
#[pyfunction]
#[pyo3(name = "bench")]
fn bench_of<'py>(py: Python<'py>, config: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let (path, text) = ConfigArg::of(config)?.resolve()?;
    let report = py.detach(|| tasks::bench(&path, &text))?;
    pythonize::pythonize(py, &report).map_err(|e| LeafhilError::new_err(e.to_string()))
}

/// One case replayed through the whole stack in virtual time, recorded into `record` and
/// verified: its statistics.
#[pyfunction]
#[pyo3(signature = (case, config, record, rpc_map=None))]
fn replay<'py>(
    py: Python<'py>,
    case: PathBuf,
    config: PathBuf,
    record: PathBuf,
    rpc_map: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let stats = py.detach(|| tasks::replay(&case, &config, &record, rpc_map.as_deref()))?;
    pythonize::pythonize(py, &stats).map_err(|e| LeafhilError::new_err(e.to_string()))
}

/// A loop record recomputed from its own model, every output compared bit for bit.
#[pyfunction]
fn verify<'py>(py: Python<'py>, record: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let v = py
        .detach(|| leafhil::replay::record::verify(&record))
        .map_err(record_err)?;
    tasks::verified_dict(py, &record, &v)
}

/// Model port names and units of a record's model (of the record's `format`), in
/// `loop.csv`'s column order.
#[pyfunction]
fn record_ports(
    py: Python<'_>,
    record: PathBuf,
    format: &str,
) -> PyResult<(model::Ports, model::Ports)> {
    py.detach(|| tasks::record_ports(&record, format))
}

/// The fit of a config's keys to measured runs (see `leafhil fit`).
#[pyfunction]
#[pyo3(signature = (measured, config, free, targets=None, starts=3, threads=None, rpc_map=None))]
#[allow(clippy::too_many_arguments)]
fn fit<'py>(
    py: Python<'py>,
    measured: Vec<PathBuf>,
    config: PathBuf,
    free: Vec<String>,
    targets: Option<Vec<String>>,
    starts: usize,
    threads: Option<usize>,
    rpc_map: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let job = tasks::FitJob {
        measured,
        config,
        free,
        targets: targets.unwrap_or_default(),
        starts,
        threads,
        rpc_map,
    };
    tasks::fit(py, &job)
}

/// One design over its cases: each case's metrics (a dict) or why it failed (a str).
#[pyfunction]
fn run_design<'py>(
    py: Python<'py>,
    config_name: PathBuf,
    config_text: String,
    settings: Vec<(String, Bound<'py, PyAny>)>,
    cases: Vec<(String, PathBuf, String)>,
) -> PyResult<Vec<Bound<'py, PyAny>>> {
    let settings = tasks::settings(&settings)?;
    let cases: Vec<leafhil::study::CaseText> = cases
        .into_iter()
        .map(|(name, file, text)| leafhil::study::CaseText { name, file, text })
        .collect();
    let out =
        py.detach(|| leafhil::study::run_design(&config_name, &config_text, &settings, &cases));
    tasks::rows(py, out)
}

/// The config `config_text` with each `(key path, value)` of `settings` written over it.
#[pyfunction]
fn design_text(
    config_name: PathBuf,
    config_text: &str,
    settings: Vec<(String, Bound<'_, PyAny>)>,
) -> PyResult<String> {
    let settings = tasks::settings(&settings)?;
    leafhil::study::design_text(&config_name, config_text, &settings).map_err(config_err)
}

/// The extension module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("LeafhilError", py.get_type::<LeafhilError>())?;
    m.add("ConfigError", py.get_type::<ConfigError>())?;
    m.add("RecordError", py.get_type::<RecordError>())?;
    m.add("BENCH", leafhil::study::BENCH)?;
    m.add("CASE_METRICS", leafhil::study::CASE_METRICS.to_vec())?;
    m.add("BENCH_METRICS", leafhil::study::BENCH_METRICS.to_vec())?;
    m.add_class::<model::PyModel>()?;
    m.add_function(wrap_pyfunction!(config_text, m)?)?;
    m.add_function(wrap_pyfunction!(bench_of, m)?)?;
    m.add_function(wrap_pyfunction!(replay, m)?)?;
    m.add_function(wrap_pyfunction!(verify, m)?)?;
    m.add_function(wrap_pyfunction!(record_ports, m)?)?;
    m.add_function(wrap_pyfunction!(fit, m)?)?;
    m.add_function(wrap_pyfunction!(run_design, m)?)?;
    m.add_function(wrap_pyfunction!(design_text, m)?)?;
    Ok(())
}
