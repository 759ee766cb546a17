//! Between numpy and the library: input arrays borrowed in place when they
//! are already C-contiguous of the right type (otherwise converted once by
//! `numpy.ascontiguousarray`, the one copy), shapes checked with the
//! argument's name in the message, outputs handed to numpy without a copy
//! (the `Vec` becomes the array's buffer), and the library's errors raised
//! as the package's exceptions with the command line's messages.

use matchfuse::geometry::{Intrinsics, Pose};
use nalgebra::Matrix4;
use numpy::ndarray::{Array, Dimension};
use numpy::{Element, IntoPyArray, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyType};

/// The package's exception classes live in `matchfuse/_errors.py` (so that
/// `InputError` can be a `ValueError` and `FileError` an `OSError` too).
fn exception(py: Python<'_>, name: &str, msg: String) -> PyErr {
    match py.import("matchfuse._errors").and_then(|m| m.getattr(name)) {
        Ok(cls) => match cls.cast_into::<PyType>() {
            Ok(t) => PyErr::from_type(t, msg),
            Err(_) => PyException::new_err(msg),
        },
        Err(_) => PyException::new_err(msg),
    }
}

/// A bad argument (shape, type, value): `matchfuse.InputError`.
pub fn input_error(msg: impl Into<String>) -> PyErr {
    Python::attach(|py| exception(py, "InputError", msg.into()))
}

/// The library's error as the exception the command line's exit code
/// stands for, with its message.
pub fn lib_error(e: matchfuse::Error) -> PyErr {
    let name = match &e {
        matchfuse::Error::Input { .. } | matchfuse::Error::Config(_) | matchfuse::Error::Usage(_) => "InputError",
        matchfuse::Error::Io { .. } => "FileError",
        matchfuse::Error::Internal(_) => "MatchfuseError",
    };
    let msg = matchfuse_cli::cli::error_message(&anyhow::Error::new(e));
    Python::attach(|py| exception(py, name, msg))
}

/// An application error (the pipeline's `anyhow` chain).
pub fn app_error(e: anyhow::Error) -> PyErr {
    match e.downcast::<matchfuse::Error>() {
        Ok(lib) => lib_error(lib),
        Err(other) => {
            let msg = matchfuse_cli::cli::error_message(&other);
            Python::attach(|py| exception(py, "MatchfuseError", msg))
        }
    }
}

/// An input array as the library sees it: C-contiguous, element type `T`.
pub struct Borrowed<'py, T: Element> {
    array: PyReadonlyArrayDyn<'py, T>,
    /// Whether `numpy.ascontiguousarray` had to make a new array.
    pub copied: bool,
}

impl<'py, T: Element> Borrowed<'py, T> {
    pub fn shape(&self) -> &[usize] {
        self.array.shape()
    }

    pub fn slice(&self) -> &[T] {
        self.array.as_slice().expect("C-contiguous by construction")
    }
}

/// `obj` as a C-contiguous array of `T` (`dtype` is numpy's name for it):
/// borrowed when it already is one, else converted once.
pub fn borrow<'py, T: Element>(obj: &Bound<'py, PyAny>, dtype: &str, name: &str) -> PyResult<Borrowed<'py, T>> {
    if let Ok(a) = obj.cast::<PyArrayDyn<T>>() {
        if a.is_c_contiguous() {
            return Ok(Borrowed { array: a.try_readonly()?, copied: false });
        }
    }
    let py = obj.py();
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", dtype)?;
    let converted = py
        .import("numpy")?
        .call_method("ascontiguousarray", (obj,), Some(&kwargs))
        .map_err(|e| input_error(format!("{name}: expected an array of numbers convertible to {dtype} ({e})")))?;
    let a =
        converted.cast_into::<PyArrayDyn<T>>().map_err(|_| input_error(format!("{name}: expected a {dtype} array")))?;
    Ok(Borrowed { array: a.try_readonly()?, copied: true })
}

fn shape_text(s: &[usize]) -> String {
    match s {
        [n] => format!("({n},)"),
        _ => format!("({})", s.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    }
}

/// Points: an (N, 3) array of finite coordinates, N ≥ `min`.
pub fn cloud_arg<'py>(obj: &Bound<'py, PyAny>, name: &str, min: usize) -> PyResult<Borrowed<'py, f32>> {
    let b = borrow::<f32>(obj, "float32", name)?;
    match b.shape() {
        [n, 3] if *n >= min => {}
        [n, 3] => return Err(input_error(format!("{name}: {n} points, expected at least {min}"))),
        s => {
            return Err(input_error(format!(
                "{name}: expected an (N, 3) array of coordinates, got shape {}",
                shape_text(s)
            )))
        }
    }
    if let Some(k) = b.slice().iter().position(|v| !v.is_finite()) {
        return Err(input_error(format!("{name}: point {} has a non-finite coordinate", k / 3)));
    }
    Ok(b)
}

/// The rows of an (N, 3) borrowed array, without a copy.
pub fn rows3<'a>(b: &'a Borrowed<'_, f32>) -> &'a [[f32; 3]] {
    let (rows, rest) = b.slice().as_chunks::<3>();
    debug_assert!(rest.is_empty());
    rows
}

/// A 4×4 rigid transform (the nearest rotation is taken, as the readers do).
pub fn pose_of(m: &[f64], name: &str) -> PyResult<Pose> {
    let m = Matrix4::from_row_slice(m);
    matchfuse::geometry::pose::pose_from_matrix(&m)
        .map_err(|e| input_error(format!("{name}: not a rigid transform ({e})")))
}

/// Poses: an (N, 4, 4) (or one (4, 4)) array of camera-to-world transforms.
pub fn poses(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<Pose>> {
    let b = borrow::<f64>(obj, "float64", name)?;
    let n = match b.shape() {
        [n, 4, 4] => *n,
        [4, 4] => 1,
        s => {
            return Err(input_error(format!(
                "{name}: expected an (N, 4, 4) array of poses, got shape {}",
                shape_text(s)
            )))
        }
    };
    (0..n).map(|k| pose_of(&b.slice()[16 * k..16 * (k + 1)], &format!("{name}[{k}]"))).collect()
}

/// The 4×4 matrix of `pose`, row-major.
pub fn matrix_rows(pose: &Pose) -> Vec<f64> {
    let m = pose.to_homogeneous();
    (0..16).map(|k| m[(k / 4, k % 4)]).collect()
}

/// Intrinsics from a 3×3 matrix K (with the image size given) or a dict
/// `{fx, fy, cx, cy[, width, height]}` (what `Dataset.intrinsics` returns).
pub fn intrinsics(obj: &Bound<'_, PyAny>, size: Option<(u32, u32)>, name: &str) -> PyResult<Intrinsics> {
    let (mut w, mut h) = size.unwrap_or((0, 0));
    let (fx, fy, cx, cy) = if let Ok(d) = obj.cast::<PyDict>() {
        let get = |k: &str| -> PyResult<f64> {
            d.get_item(k)?
                .ok_or_else(|| input_error(format!("{name}: expected the key `{k}`")))?
                .extract::<f64>()
                .map_err(|_| input_error(format!("{name}[{k:?}]: expected a number")))
        };
        if size.is_none() {
            w = get("width")? as u32;
            h = get("height")? as u32;
        }
        (get("fx")?, get("fy")?, get("cx")?, get("cy")?)
    } else {
        let b = borrow::<f64>(obj, "float64", name)?;
        if b.shape() != [3, 3] {
            return Err(input_error(format!(
                "{name}: expected a 3x3 camera matrix or a dict with fx, fy, cx, cy, got shape {}",
                shape_text(b.shape())
            )));
        }
        let k = b.slice();
        (k[0], k[4], k[2], k[5])
    };
    if !(fx > 0.0 && fy > 0.0 && cx.is_finite() && cy.is_finite() && w > 0 && h > 0) {
        return Err(input_error(format!(
            "{name}: expected fx, fy > 0 and a positive image size, got fx {fx}, fy {fy}, {w}x{h}"
        )));
    }
    Ok(Intrinsics { width: w, height: h, fx, fy, cx, cy })
}

/// A Python dict of intrinsics.
pub fn intrinsics_dict<'py>(py: Python<'py>, k: &Intrinsics) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("width", k.width)?;
    d.set_item("height", k.height)?;
    d.set_item("fx", k.fx)?;
    d.set_item("fy", k.fy)?;
    d.set_item("cx", k.cx)?;
    d.set_item("cy", k.cy)?;
    Ok(d)
}

/// A `Vec` handed to numpy as an array of `shape` (no copy).
pub fn array<'py, T: Element, D: Dimension>(
    py: Python<'py>,
    shape: impl numpy::ndarray::ShapeBuilder<Dim = D>,
    data: Vec<T>,
) -> PyResult<Bound<'py, PyAny>> {
    let a = Array::from_shape_vec(shape, data).map_err(|e| PyException::new_err(format!("internal: {e}")))?;
    Ok(a.into_pyarray(py).into_any())
}

/// A serde value as the Python object `json.loads` would make.
pub fn to_py<'py>(py: Python<'py>, v: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(v).map_err(|e| PyException::new_err(format!("internal: {e}")))?;
    py.import("json")?.call_method1("loads", (text,))
}
