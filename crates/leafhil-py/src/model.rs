//! `leafhil.Model`: one model built from a config, stepped one row at a time or over a whole
//! numpy array in Rust with the interpreter's lock released.
//!
//! The model is used by one thread at a time: pyo3's borrow of `&mut self` refuses a second
//! caller while a `run` is under way (a `RuntimeError`, never a deadlock or a torn state).

use std::path::Path;
use std::sync::Mutex;

use numpy::PyArrayMethods;
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::exceptions::{PyKeyError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use leafhil::model::{Model, StepStatus, TuneError};

use crate::{ConfigArg, arrays, config_err};

/// A port's name and unit, in port order.
pub(crate) type Ports = Vec<(String, String)>;

/// A port as Python sees it: `(name, unit, default, doc)`.
type PortDoc = (String, &'static str, f64, &'static str);

/// A leafhil model: a spring, a bogie, an assembly, as its config builds it.
#[pyclass(name = "Model", module = "leafhil")]
pub struct PyModel {
    /// The model. A `Mutex` only so the class is `Sync`: every use is under `&mut self`,
    /// which pyo3 makes exclusive, so it is reached with `get_mut` and never locked.
    model: Mutex<Box<dyn Model>>,
    source: String,
    text: String,
    input_names: Vec<String>,
    output_names: Vec<String>,
    /// The outputs as the last step left them (the ports' defaults before the first): a step
    /// that fails leaves them, as the loop's buffer does.
    out: Vec<f64>,
    /// Each tunable's value as configured: what a reset sets back (a model's own reset may
    /// keep a tuned value).
    tuned_from: Vec<f64>,
    last: StepStatus,
}

impl PyModel {
    fn model(&mut self) -> &mut Box<dyn Model> {
        self.model
            .get_mut()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn names(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }

    fn ports(&mut self, inputs: bool) -> Vec<PortDoc> {
        let m = self.model();
        let ports = if inputs { m.inputs() } else { m.outputs() };
        ports
            .iter()
            .map(|p| (p.name.clone(), p.unit, p.default, p.doc))
            .collect()
    }
}

#[pymethods]
impl PyModel {
    /// Builds the model of `config`: a path (`str` or `os.PathLike`) or the TOML text itself.
    #[new]
    fn new(py: Python<'_>, config: &Bound<'_, PyAny>) -> PyResult<Self> {
        let arg = ConfigArg::of(config)?;
        py.detach(|| {
            let (path, text) = arg.resolve()?;
            let model = leafhil::config::parse(&path, &text)
                .map_err(config_err)?
                .into_model();
            let owned = |v: Vec<&str>| v.into_iter().map(String::from).collect();
            Ok(Self {
                out: model.outputs().iter().map(|p| p.default).collect(),
                tuned_from: model.tunables().iter().map(|t| t.value).collect(),
                input_names: owned(model.input_names()),
                output_names: owned(model.output_names()),
                model: Mutex::new(model),
                source: path.display().to_string(),
                text,
                last: StepStatus::default(),
            })
        })
    }

    /// The input ports' names, in column order.
    #[getter]
    fn input_names(&self) -> Vec<String> {
        self.input_names.clone()
    }

    /// The output ports' names, in column order.
    #[getter]
    fn output_names(&self) -> Vec<String> {
        self.output_names.clone()
    }

    /// The input ports' units (`mm`, `N`, `mrad`; `""` for an axis mode).
    #[getter]
    fn input_units(&mut self) -> Vec<&'static str> {
        self.ports(true).into_iter().map(|p| p.1).collect()
    }

    /// The output ports' units.
    #[getter]
    fn output_units(&mut self) -> Vec<&'static str> {
        self.ports(false).into_iter().map(|p| p.1).collect()
    }

    /// Every port as `(name, unit, default, doc)`: inputs first, then outputs.
    #[getter]
    fn ports_doc(&mut self) -> (Vec<PortDoc>, Vec<PortDoc>) {
        (self.ports(true), self.ports(false))
    }

    /// The axis-mode inputs by axis (`{"z": "z.mode"}`): 0 the rig prescribes the axis's
    /// displacement, 1 its force.
    #[getter]
    fn axis_modes(&self) -> Vec<(String, String)> {
        self.input_names
            .iter()
            .filter_map(|n| Some((n.strip_suffix(".mode")?.to_string(), n.clone())))
            .collect()
    }

    /// What can be changed while it runs: `(name, unit, min, max, value, doc)` each.
    #[getter]
    fn tunables(&mut self) -> Vec<(String, &'static str, f64, f64, f64, &'static str)> {
        self.model()
            .tunables()
            .into_iter()
            .map(|t| (t.name, t.unit, t.min, t.max, t.value, t.doc))
            .collect()
    }

    /// The model's fixed step \[s\].
    #[getter]
    fn step_s(&mut self) -> f64 {
        self.model().step_ns() as f64 * 1e-9
    }

    /// The config's text the model was built from, every file it names inlined.
    #[getter]
    fn config_text(&self) -> String {
        self.text.clone()
    }

    /// The config's path (`<text>` for a model built from text).
    #[getter]
    fn source(&self) -> String {
        self.source.clone()
    }

    /// The last step's status: `(converged, iterations, invalid_input)`.
    #[getter]
    fn last_status(&self) -> (bool, u32, bool) {
        (
            self.last.converged,
            self.last.iterations,
            self.last.invalid_input,
        )
    }

    /// Every input at its default, in column order.
    fn default_inputs<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from(self.model().default_inputs()).into_pyarray(py)
    }

    /// One step from `inputs` (a sequence of the inputs in column order, or a dict of some of
    /// them by name, the rest at their defaults): the outputs, in column order.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        inputs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let values = self.one_row(inputs)?;
        let mut out = std::mem::take(&mut self.out);
        self.last = self.model().step(&values, &mut out);
        self.out = out;
        Ok(Array1::from(self.out.clone()).into_pyarray(py))
    }

    /// Steps every row of `inputs` (a float64 array of shape (n, inputs)) in order, from the
    /// state the model is in: the outputs, shape (n, outputs), written into `out` if given (a
    /// C-contiguous float64 array of that shape: no allocation, as numpy's `out=`). With
    /// `status`, also an array of n booleans: the step converged on valid input.
    #[pyo3(signature = (inputs, *, out=None, status=false))]
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        inputs: &Bound<'py, PyAny>,
        out: Option<Bound<'py, PyAny>>,
        status: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let names = Self::names(&self.input_names);
        let ro = arrays::checked(inputs, "inputs", &names)?;
        let data = arrays::row_major(&ro);
        arrays::finite(&data, "inputs", &names)?;
        let ni = self.input_names.len();
        let n = data.len().checked_div(ni).unwrap_or(0);
        let target = match out {
            Some(o) => arrays::output(&o, n, &Self::names(&self.output_names))?,
            None => PyArray2::zeros(py, [n, self.output_names.len()], false),
        };
        let mut rw = target
            .try_readwrite()
            .map_err(|e| PyValueError::new_err(format!("out: {e}")))?;
        let slice = rw
            .as_slice_mut()
            .map_err(|e| PyValueError::new_err(format!("out: {e}")))?;
        let mut cur = std::mem::take(&mut self.out);
        let model = self.model();
        let (ok, last) = py.detach(|| run_rows(model.as_mut(), &data, ni, &mut cur, slice));
        drop(rw);
        self.out = cur;
        self.last = last;
        if status {
            let ok = Array1::from(ok).into_pyarray(py);
            Ok((target, ok).into_pyobject(py)?.into_any())
        } else {
            Ok(target.into_any())
        }
    }

    /// Back to the state right after construction (tuned values back to the config's).
    fn reset(&mut self) {
        self.model().reset();
        for i in 0..self.tuned_from.len() {
            let v = self.tuned_from[i];
            // Each was taken from the model's own tunables: in range.
            let _ = self.model().set_tunable(i, v);
        }
        let defaults = self.model().outputs().iter().map(|p| p.default).collect();
        self.out = defaults;
        self.last = StepStatus::default();
    }

    /// Sets the tunable `name` to `value` (between steps); returns the value it had.
    fn set(&mut self, name: &str, value: f64) -> PyResult<f64> {
        let tunables = self.model().tunables();
        let Some(i) = tunables.iter().position(|t| t.name == name) else {
            let names: Vec<&str> = tunables.iter().map(|t| t.name.as_str()).collect();
            return Err(PyKeyError::new_err(format!(
                "{name}: not a tunable of this model (its tunables: {})",
                names.join(", ")
            )));
        };
        let unit = tunables[i].unit;
        self.model().set_tunable(i, value).map_err(|e| match e {
            TuneError::OutOfRange { min, max } => {
                PyValueError::new_err(format!("{name} = {value}: outside {min}…{max} {unit}"))
            }
            TuneError::Unknown => PyKeyError::new_err(format!("{name}: not a tunable")),
        })
    }

    /// The inputs a load case (`.toml`) or CSV trace (`.csv`) plays into this model, one row
    /// per step from its defaults: what a study feeds it. With `text`, the case's content
    /// (`case` then only names it and says its kind), so no file need be there.
    #[pyo3(signature = (case, text=None))]
    fn case_inputs<'py>(
        &mut self,
        py: Python<'py>,
        case: std::path::PathBuf,
        text: Option<String>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let n = self.input_names.len();
        let model = self.model();
        let rows = py.detach(move || case_rows(&**model, &case, text))?;
        Array2::from_shape_vec((rows.len() / n.max(1), n), rows)
            .map(|a| a.into_pyarray(py))
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    fn __repr__(&self) -> String {
        format!(
            "leafhil.Model({:?}: {} inputs, {} outputs)",
            self.source,
            self.input_names.len(),
            self.output_names.len()
        )
    }
}

impl PyModel {
    /// `inputs` as one row: a sequence of every input, or a dict of some by name.
    fn one_row(&mut self, inputs: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
        let defaults = self.model().default_inputs();
        let names = Self::names(&self.input_names);
        let values = if let Ok(d) = inputs.cast::<PyDict>() {
            let mut row = defaults;
            for (k, v) in d.iter() {
                let k: String = k.extract()?;
                let i = names.iter().position(|n| *n == k).ok_or_else(|| {
                    PyKeyError::new_err(format!(
                        "{k}: not an input of this model (its inputs: {})",
                        names.join(", ")
                    ))
                })?;
                row[i] = v.extract()?;
            }
            row
        } else {
            inputs.extract::<Vec<f64>>()?
        };
        arrays::row(&values, "inputs", &names)?;
        Ok(values)
    }
}

/// Steps each row of `data` (`ni` inputs each) into `cur`, the outputs as the last step left
/// them, each step's copied into its row of `out`: each step's status, the last status.
fn run_rows(
    model: &mut dyn Model,
    data: &[f64],
    ni: usize,
    cur: &mut [f64],
    out: &mut [f64],
) -> (Vec<bool>, StepStatus) {
    let n = data.len().checked_div(ni).unwrap_or(0);
    let mut ok = Vec::with_capacity(n);
    let mut last = StepStatus::default();
    let rows = data.chunks_exact(ni.max(1)).take(n);
    for (row, o) in rows.zip(out.chunks_exact_mut(cur.len().max(1))) {
        last = model.step(row, cur);
        o.copy_from_slice(cur);
        ok.push(last.ok());
    }
    (ok, last)
}

/// The rows a case plays into `model`.
fn case_rows(model: &dyn Model, case: &Path, text: Option<String>) -> PyResult<Vec<f64>> {
    let text = match text {
        Some(t) => t,
        None => leafhil::config::read_text(case).map_err(config_err)?,
    };
    let c = leafhil::study::CaseText {
        name: String::new(),
        file: case.to_path_buf(),
        text,
    };
    leafhil::study::case_inputs(&c, model).map_err(config_err)
}
