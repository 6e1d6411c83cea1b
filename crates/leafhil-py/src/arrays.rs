//! numpy arrays in: the shape, the dtype and every value checked before a step is taken, each
//! refusal naming what was expected and the first index that is wrong.

use std::borrow::Cow;

use numpy::{PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

/// `arr` as a `(n, names.len())` float64 array, or why it is not one. `names` are the
/// columns' port names, for the message.
pub(crate) fn checked<'py>(
    arr: &Bound<'py, PyAny>,
    what: &str,
    names: &[&str],
) -> PyResult<PyReadonlyArray2<'py, f64>> {
    let cols = names.len();
    let expect = || {
        format!(
            "{what}: expected a float64 array of shape (n, {cols}), one row per step, one \
             column per input ({})",
            names.join(", ")
        )
    };
    let Ok(untyped) = arr.cast::<PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!(
            "{}, not {} (numpy.asarray(x, dtype=numpy.float64) makes one)",
            expect(),
            arr.get_type().name().map_or("?".into(), |n| n.to_string())
        )));
    };
    let shape = untyped.shape().to_vec();
    if shape.len() != 2 || shape[1] != cols {
        return Err(PyValueError::new_err(format!(
            "{}, not shape {}",
            expect(),
            shape_text(&shape)
        )));
    }
    let Ok(typed) = arr.cast::<PyArray2<f64>>() else {
        return Err(PyTypeError::new_err(format!(
            "{}, not dtype {} (numpy.asarray(x, dtype=numpy.float64) converts it)",
            expect(),
            untyped.dtype()
        )));
    };
    Ok(typed.readonly())
}

/// `out` as the `(n, names.len())` float64 array a run writes its outputs into, or why it
/// cannot be one.
pub(crate) fn output<'py>(
    out: &Bound<'py, PyAny>,
    n: usize,
    names: &[&str],
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let cols = names.len();
    let want =
        format!("out: expected a C-contiguous, writeable float64 array of shape ({n}, {cols})");
    let arr = out
        .cast::<PyArray2<f64>>()
        .map_err(|_| PyTypeError::new_err(format!("{want}, not {}", type_text(out))))?;
    let shape = arr.shape().to_vec();
    if shape != [n, cols] {
        return Err(PyValueError::new_err(format!(
            "{want}, not shape {}",
            shape_text(&shape)
        )));
    }
    if !arr.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "{want}: this one is not C-contiguous"
        )));
    }
    Ok(arr.clone())
}

/// What `v` is, for a message: its dtype and shape if an array, else its type.
fn type_text(v: &Bound<'_, PyAny>) -> String {
    match v.cast::<PyUntypedArray>() {
        Ok(a) => format!("dtype {} shape {}", a.dtype(), shape_text(a.shape())),
        Err(_) => v.get_type().name().map_or("?".into(), |n| n.to_string()),
    }
}

/// A shape as numpy writes it: `(3,)`, `(2, 5)`.
fn shape_text(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// The array's values row-major: borrowed where numpy's layout already is, else copied.
pub(crate) fn row_major<'a>(ro: &'a PyReadonlyArray2<'_, f64>) -> Cow<'a, [f64]> {
    let view = ro.as_array();
    match view.to_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(view.iter().copied().collect()),
    }
}

/// Refuses the first value of `data` (row-major, `names.len()` columns) that is not finite,
/// by its index and its column's port.
pub(crate) fn finite(data: &[f64], what: &str, names: &[&str]) -> PyResult<()> {
    let cols = names.len().max(1);
    match data.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(PyValueError::new_err(format!(
            "{what}[{}, {}] ({}) is {}: every input must be a finite number",
            i / cols,
            i % cols,
            names.get(i % cols).copied().unwrap_or("?"),
            data[i]
        ))),
    }
}

/// One row of inputs: a sequence of `names.len()` finite numbers.
pub(crate) fn row(values: &[f64], what: &str, names: &[&str]) -> PyResult<()> {
    if values.len() != names.len() {
        return Err(PyValueError::new_err(format!(
            "{what}: {} values, expected {} ({})",
            values.len(),
            names.len(),
            names.join(", ")
        )));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{what}[{i}] ({}) is {}: every input must be a finite number",
            names[i], values[i]
        )));
    }
    Ok(())
}
