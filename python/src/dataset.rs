//! `read_dataset`: a dataset folder indexed once (layout detected as
//! `matchfuse info` does), its frames decoded only when asked for.

use crate::convert::{array, input_error, intrinsics_dict, lib_error, matrix_rows, to_py};
use matchfuse::datasets::{Dataset as Lib, Layout};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// An indexed RGB-D dataset; `len(ds)` frames, `ds[i]` decodes frame i.
#[pyclass(module = "matchfuse._native", frozen)]
pub struct Dataset {
    inner: Lib,
}

/// One decoded frame: depth in metres (H, W) float32 (0 = no depth),
/// colour (H, W, 3) uint8 or None, camera-to-world pose (4, 4) or None.
#[pyclass(module = "matchfuse._native", frozen, get_all)]
pub struct Frame {
    pub index: usize,
    pub name: String,
    pub depth: Py<PyAny>,
    pub colour: Py<PyAny>,
    pub pose: Py<PyAny>,
    pub timestamp: Option<f64>,
}

#[pymethods]
impl Frame {
    fn __repr__(&self) -> String {
        format!("Frame(index={}, name={:?})", self.index, self.name)
    }
}

#[pyfunction]
#[pyo3(signature = (path, layout=None))]
pub fn read_dataset(py: Python<'_>, path: PathBuf, layout: Option<&str>) -> PyResult<Dataset> {
    let layout = match layout {
        None => None,
        Some(l) => Some(Layout::parse(l).ok_or_else(|| {
            let names: Vec<&str> = Layout::ALL.iter().map(|l| l.name()).collect();
            input_error(format!("layout {l:?}: expected one of {}", names.join(", ")))
        })?),
    };
    let inner = py.detach(|| Lib::open(&path, layout, None)).map_err(lib_error)?;
    Ok(Dataset { inner })
}

#[pymethods]
impl Dataset {
    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __getitem__(&self, py: Python<'_>, index: isize) -> PyResult<Frame> {
        let n = self.inner.len() as isize;
        let i = if index < 0 { index + n } else { index };
        if !(0..n).contains(&i) {
            return Err(pyo3::exceptions::PyIndexError::new_err(format!("frame {index}: the dataset has {n} frames")));
        }
        let f = py.detach(|| self.inner.read_frame(i as usize)).map_err(lib_error)?;
        let (w, h) = (f.width as usize, f.height as usize);
        let colour = if f.color.is_empty() { py.None() } else { array(py, (h, w, 3), f.color)?.unbind() };
        let pose = match &f.world_from_camera {
            Some(p) => array(py, (4, 4), matrix_rows(p))?.unbind(),
            None => py.None(),
        };
        Ok(Frame {
            index: f.index,
            name: f.name,
            depth: array(py, (h, w), f.depth_m)?.unbind(),
            colour,
            pose,
            timestamp: f.timestamp,
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "Dataset({:?}, layout={:?}, frames={})",
            self.inner.root.display().to_string(),
            self.inner.layout.name(),
            self.inner.len()
        )
    }

    /// The layout detected (or given): "3dmatch", "sun3d", "tum", "redwood", "apc", "tum-pairs".
    #[getter]
    fn layout(&self) -> &'static str {
        self.inner.layout.name()
    }

    #[getter]
    fn root(&self) -> PathBuf {
        self.inner.root.clone()
    }

    /// {width, height, fx, fy, cx, cy} of the depth camera.
    #[getter]
    fn intrinsics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        intrinsics_dict(py, &self.inner.intrinsics)
    }

    /// The 3×3 camera matrix K.
    #[getter]
    #[pyo3(name = "K")]
    fn k<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let k = &self.inner.intrinsics;
        array(py, (3, 3), vec![k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0])
    }

    #[getter]
    fn has_poses(&self) -> bool {
        self.inner.has_poses()
    }

    #[getter]
    fn names(&self) -> Vec<String> {
        self.inner.frames.iter().map(|f| f.name.clone()).collect()
    }

    /// Every frame's camera-to-world pose, (N, 4, 4), without decoding
    /// images; None when some frame has none.
    fn poses<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        if !self.inner.has_poses() {
            return Ok(py.None().into_bound(py));
        }
        let n = self.inner.len();
        let poses = py
            .detach(|| (0..n).map(|i| self.inner.pose(i).map(|p| p.expect("has poses"))).collect::<Result<Vec<_>, _>>())
            .map_err(lib_error)?;
        array(py, (n, 4, 4), poses.iter().flat_map(matrix_rows).collect::<Vec<f64>>())
    }

    /// What `matchfuse info --json` prints for this dataset.
    fn summary<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.inner.summary())
    }
}
