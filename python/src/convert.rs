//! numpy arguments checked with messages naming the argument and the expected shape, numpy
//! results built from the library's row-major vectors, and serde values handed to Python.

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyAny;

use crate::bad;

/// What an array argument must look like: `(P, L)` (`rows` None) or `(L,)`.
pub(crate) enum Shape {
    /// Any number of rows of `cols` values.
    Rows { cols: usize },
    /// One vector of `len` values.
    Vector { len: usize },
}

impl Shape {
    fn text(&self) -> String {
        match self {
            Shape::Rows { cols } => format!("(P, {cols})"),
            Shape::Vector { len } => format!("({len},)"),
        }
    }
}

/// A copy of the float64 array `obj` (argument `name`), checked against `shape`; returns the
/// values (row-major) and the number of rows. `what` explains L in messages (e.g.
/// `L = M × C = 6 × 20 genes`).
pub(crate) fn f64_array(
    obj: &Bound<'_, PyAny>,
    name: &str,
    shape: Shape,
    what: &str,
) -> PyResult<(Vec<f64>, usize)> {
    let expected = shape.text();
    let Ok(untyped) = obj.downcast::<PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!(
            "{name} must be a numpy array of shape {expected} and dtype float64 ({what}), not \
             {} (use np.asarray({name}, dtype=np.float64))",
            obj.get_type().name()?
        )));
    };
    let dims = untyped.shape().to_vec();
    let dims_text = format!(
        "({})",
        dims.iter()
            .map(usize::to_string)
            .collect::<Vec<_>>()
            .join(", ")
            + if dims.len() == 1 { "," } else { "" }
    );
    let Ok(array) = obj.downcast::<PyArrayDyn<f64>>() else {
        return Err(PyTypeError::new_err(format!(
            "{name} has dtype {}; expected float64, shape {expected} ({what}) (use \
             {name}.astype(np.float64))",
            untyped.dtype()
        )));
    };
    let rows = match (&shape, dims.as_slice()) {
        (Shape::Rows { cols }, [p, l]) if l == cols => *p,
        (Shape::Rows { cols }, [_, l]) => {
            return Err(bad(format!(
                "{name} has shape {dims_text}: {l} columns, but this problem has {cols} genes \
                 per genome ({what}); expected shape {expected}"
            )))
        }
        (Shape::Vector { len }, [l]) if l == len => 1,
        (Shape::Vector { len }, [l]) => {
            return Err(bad(format!(
                "{name} has shape {dims_text}: {l} values, but this problem has {len} genes \
                 ({what}); expected shape {expected}"
            )))
        }
        _ => {
            return Err(bad(format!(
                "{name} has {} dimension(s), shape {dims_text}; expected shape {expected} \
                 ({what}){}",
                dims.len(),
                match shape {
                    Shape::Rows { .. } if dims.len() == 1 => {
                        format!(" — one genome is {name}[None, :] or {name}.reshape(1, -1)")
                    }
                    _ => String::new(),
                }
            )))
        }
    };
    if !array.is_c_contiguous() {
        return Err(bad(format!(
            "{name} is not C-contiguous (a transposed or strided view, shape {dims_text}); pass \
             np.ascontiguousarray({name})"
        )));
    }
    let ro = array.readonly();
    let values = ro.as_slice().map_err(|e| bad(format!("{name}: {e}")))?;
    if let Some(k) = values.iter().position(|v| !v.is_finite()) {
        let at = match shape {
            Shape::Rows { cols } => format!("[{}, {}]", k / cols, k % cols),
            Shape::Vector { .. } => format!("[{k}]"),
        };
        return Err(bad(format!(
            "{name}{at} = {} is not finite; every gene must be a finite number",
            values[k]
        )));
    }
    Ok((values.to_vec(), rows))
}

/// A 1-D float64 array of `v`.
pub(crate) fn vec1(py: Python<'_>, v: Vec<f64>) -> PyObject {
    PyArray1::from_vec(py, v).into_any().unbind()
}

/// A C-order float64 array of shape `dims` holding `v` (row-major).
pub(crate) fn array(py: Python<'_>, v: Vec<f64>, dims: &[usize]) -> PyResult<PyObject> {
    let flat = PyArray1::from_vec(py, v);
    Ok(flat.reshape(dims.to_vec())?.into_any().unbind())
}

/// `[x, y, z]` points, `count × per` of them in row-major order, as an array
/// `(count, per, 3)`.
pub(crate) fn points(
    py: Python<'_>,
    p: &[[f64; 3]],
    count: usize,
    per: usize,
) -> PyResult<PyObject> {
    let flat: Vec<f64> = p.iter().flatten().copied().collect();
    array(py, flat, &[count, per, 3])
}

/// Any serde value as the Python object `json.loads` makes of its JSON (dicts, lists,
/// floats; non-finite numbers as the library's files spell them).
pub(crate) fn to_py<T: serde::Serialize>(py: Python<'_>, value: &T) -> PyResult<PyObject> {
    let text = serde_json::to_string(value).map_err(|e| bad(format!("serialising: {e}")))?;
    Ok(py.import("json")?.call_method1("loads", (text,))?.unbind())
}
