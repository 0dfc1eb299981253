//! The `cmflow._native` extension: thin wrappers of cmflow's library functions. Shapes, dtypes
//! and values are checked here and refused with a Python exception naming the argument; the
//! pure-Python layer (`pysrc/cmflow/__init__.py`) converts array-likes and documents the API.

use std::path::PathBuf;

use cmflow_nn::infer::TrainedRun;
use cmflow_samples::{Sample, SampleStore};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// `(rows, values)` of an `[N, width]` float32 array with N ≥ 1 and finite values.
fn cloud_rows<const W: usize>(name: &str, a: &PyReadonlyArray2<'_, f32>) -> PyResult<Vec<[f32; W]>> {
    let view = a.as_array();
    let (n, w) = view.dim();
    if w != W {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape (N, {W}), got ({n}, {w})"
        )));
    }
    if n == 0 {
        return Err(PyValueError::new_err(format!("{name}: empty (N = 0)")));
    }
    let mut rows = Vec::with_capacity(n);
    for (i, row) in view.rows().into_iter().enumerate() {
        let mut r = [0f32; W];
        for (c, v) in row.iter().enumerate() {
            if !v.is_finite() {
                return Err(PyValueError::new_err(format!(
                    "{name}: non-finite value {v} at row {i}, column {c}"
                )));
            }
            r[c] = *v;
        }
        rows.push(r);
    }
    Ok(rows)
}

fn matrix<'py>(py: Python<'py>, rows: usize, cols: usize, values: Vec<f32>) -> PyResult<Bound<'py, PyAny>> {
    let a = Array2::from_shape_vec((rows, cols), values).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py).into_any())
}

fn flat<const W: usize>(rows: &[[f32; W]]) -> Vec<f32> {
    rows.iter().flatten().copied().collect()
}

/// A trained cmflow run (`cmflow train`'s output folder), on the CPU.
///
/// Both fields are boxed: burn's tensors and devices are 64-byte aligned, more than Python's
/// object allocator guarantees (16 bytes), so held inline the object would be misaligned
/// (undefined behaviour, which debug builds catch as an abort).
#[pyclass(unsendable, module = "cmflow._native")]
struct Model {
    run: Box<TrainedRun>,
    device: Box<cmflow_nn::Device>,
}

// Python allocates the object; it guarantees 16-byte alignment and no more.
const _: () = assert!(std::mem::align_of::<Model>() <= 16);

#[pymethods]
impl Model {
    #[staticmethod]
    #[pyo3(signature = (run_dir, checkpoint = None))]
    fn load(run_dir: PathBuf, checkpoint: Option<PathBuf>) -> PyResult<Self> {
        let device = cmflow_nn::cpu_device();
        let run = cmflow_nn::infer::load_trained(&run_dir, checkpoint.as_deref(), &device)
            .map_err(|e| PyOSError::new_err(format!("{}: {e}", run_dir.display())))?;
        Ok(Self {
            run: Box::new(run),
            device: Box::new(device),
        })
    }

    /// `cmflow`, `cmflow-t` or `raflow`.
    #[getter]
    fn kind(&self) -> String {
        // The name `config.json` and the CLI use (serde's spelling).
        serde_json::to_value(self.run.train.model)
            .ok()
            .and_then(|v| v.as_str().map(str::to_owned))
            .unwrap_or_default()
    }

    #[pyo3(signature = (pc1, pc2, dt = 0.1))]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        pc1: PyReadonlyArray2<'py, f32>,
        pc2: PyReadonlyArray2<'py, f32>,
        dt: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(PyValueError::new_err(format!(
                "dt: expected a positive number of seconds, got {dt}"
            )));
        }
        let (p1, p2) = (cloud_rows::<5>("pc1", &pc1)?, cloud_rows::<5>("pc2", &pc2)?);
        let p = cmflow_nn::infer::infer(&self.run.net, &self.run.model, &p1, &p2, dt as f32, None, &self.device)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let out = PyDict::new(py);
        out.set_item("flow", matrix(py, p1.len(), 3, flat(&p.flow))?)?;
        match p.static_prob {
            Some(prob) => out.set_item("static_prob", PyArray1::from_vec(py, prob))?,
            None => out.set_item("static_prob", py.None())?,
        }
        out.set_item("static_mask", PyArray1::from_vec(py, p.static_mask))?;
        out.set_item("transform", matrix(py, 4, 4, p.radar2_from_radar1.to_vec())?)?;
        Ok(out)
    }
}

/// The arrays of one sample under the store's own names.
fn sample_dict<'py>(py: Python<'py>, s: &Sample) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("id", &s.info.id)?;
    d.set_item("clip", &s.info.clip)?;
    d.set_item("frame1", s.info.frame1)?;
    d.set_item("frame2", s.info.frame2)?;
    d.set_item("dt", s.info.dt)?;
    d.set_item("pose_filled", s.info.pose_filled)?;
    d.set_item("pc1", matrix(py, s.pc1.len(), 5, flat(&s.pc1))?)?;
    d.set_item("pc2", matrix(py, s.pc2.len(), 5, flat(&s.pc2))?)?;
    d.set_item("radar2_from_radar1", matrix(py, 4, 4, s.radar2_from_radar1.to_vec())?)?;
    for (name, rows) in [("gt_flow", &s.gt_flow), ("fg_flow", &s.fg_flow)] {
        if let Some(rows) = rows {
            d.set_item(name, matrix(py, rows.len(), 3, flat(rows))?)?;
        }
    }
    for (name, rows) in [("radar_uv", &s.radar_uv), ("opt_flow", &s.opt_flow)] {
        if let Some(rows) = rows {
            d.set_item(name, matrix(py, rows.len(), 2, flat(rows))?)?;
        }
    }
    let masks = [
        ("gt_static", &s.gt_static),
        ("fg_mask", &s.fg_mask),
        ("gt_fg", &s.gt_fg),
        ("gt_class", &s.gt_class),
        ("opt_valid", &s.opt_valid),
    ];
    for (name, values) in masks {
        if let Some(values) = values {
            d.set_item(name, PyArray1::from_vec(py, values.clone()))?;
        }
    }
    if let Some(score) = &s.fg_score {
        d.set_item("fg_score", PyArray1::from_vec(py, score.clone()))?;
    }
    Ok(d)
}

/// A sample store (`cmflow prepare`'s output).
#[pyclass(module = "cmflow._native")]
struct Store {
    path: PathBuf,
}

#[pymethods]
impl Store {
    #[new]
    fn new(path: PathBuf) -> PyResult<Self> {
        if SampleStore::new(&path).splits().is_empty() {
            return Err(PyOSError::new_err(format!(
                "{}: no split manifest found (is this a sample store made by `cmflow prepare`?)",
                path.display()
            )));
        }
        Ok(Self { path })
    }

    fn splits(&self) -> Vec<String> {
        SampleStore::new(&self.path)
            .splits()
            .iter()
            .map(ToString::to_string)
            .collect()
    }

    fn split<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let split: cmflow_vod::Split = name
            .parse()
            .map_err(|e| PyValueError::new_err(format!("split {name:?}: {e}")))?;
        let samples = SampleStore::new(&self.path)
            .load_split(split, None)
            .map_err(|e| PyOSError::new_err(format!("{}: {e}", self.path.display())))?;
        samples.iter().map(|s| sample_dict(py, s)).collect()
    }
}

/// Every per-frame metric of `cmflow eval` for one frame, as JSON (the Python layer decodes it).
#[pyfunction]
#[pyo3(signature = (points, pred_flow, gt_flow, gt_static, pred_static = None, pred_transform = None, gt_transform = None, gt_fg = None, dt = 0.1))]
#[allow(clippy::too_many_arguments)]
fn metrics_json(
    points: PyReadonlyArray2<'_, f32>,
    pred_flow: PyReadonlyArray2<'_, f32>,
    gt_flow: PyReadonlyArray2<'_, f32>,
    gt_static: PyReadonlyArray1<'_, u8>,
    pred_static: Option<PyReadonlyArray1<'_, bool>>,
    pred_transform: Option<PyReadonlyArray2<'_, f32>>,
    gt_transform: Option<PyReadonlyArray2<'_, f32>>,
    gt_fg: Option<PyReadonlyArray1<'_, u8>>,
    dt: f64,
) -> PyResult<String> {
    let points = cloud_rows::<3>("points", &points)?;
    let pred_flow = cloud_rows::<3>("pred_flow", &pred_flow)?;
    let gt_flow = cloud_rows::<3>("gt_flow", &gt_flow)?;
    let gt_static = gt_static
        .as_slice()
        .map_err(|e| PyValueError::new_err(format!("gt_static: {e}")))?;
    let pred_static = pred_static
        .as_ref()
        .map(|p| p.as_slice())
        .transpose()
        .map_err(|e| PyValueError::new_err(format!("pred_static: {e}")))?;
    let gt_fg = gt_fg
        .as_ref()
        .map(|p| p.as_slice())
        .transpose()
        .map_err(|e| PyValueError::new_err(format!("gt_fg: {e}")))?;
    let transform = |name: &str, t: Option<PyReadonlyArray2<'_, f32>>| -> PyResult<Option<[f32; 16]>> {
        t.map(|t| {
            let rows = cloud_rows::<4>(name, &t)?;
            if rows.len() != 4 {
                return Err(PyValueError::new_err(format!(
                    "{name}: expected shape (4, 4), got ({}, 4)",
                    rows.len()
                )));
            }
            let mut m = [0f32; 16];
            m.copy_from_slice(&flat(&rows));
            Ok(m)
        })
        .transpose()
    };
    let identity = [
        1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
    ];
    let input = cmflow_eval::FrameInput {
        points: &points,
        pred_flow: &pred_flow,
        gt_flow: &gt_flow,
        pred_static,
        gt_static,
        gt_fg,
        gt_class: None,
        pred_transform: transform("pred_transform", pred_transform)?,
        gt_transform: transform("gt_transform", gt_transform)?.unwrap_or(identity),
        dt,
        ego_trusted: true,
    };
    let frame = cmflow_eval::evaluate_frame("frame", &input).map_err(|e| PyValueError::new_err(e.to_string()))?;
    serde_json::to_string(&frame).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// `(velocity [3], inliers [N], residual σ)` of a Doppler fit.
type DopplerFit<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<bool>>, f64);

/// The radar's ego velocity from its own Doppler: `(velocity [3], inliers [N], residual σ)`.
#[pyfunction]
fn doppler_ego_velocity<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f32>,
    v_r: PyReadonlyArray1<'py, f32>,
) -> PyResult<DopplerFit<'py>> {
    let points = cloud_rows::<3>("points", &points)?;
    let v_r = v_r.as_slice().map_err(|e| PyValueError::new_err(format!("v_r: {e}")))?;
    if v_r.len() != points.len() {
        return Err(PyValueError::new_err(format!(
            "v_r: {} values for {} points",
            v_r.len(),
            points.len()
        )));
    }
    let xyz: Vec<cmflow_geometry::Vec3> = points
        .iter()
        .map(|p| cmflow_geometry::Vec3::new(p[0].into(), p[1].into(), p[2].into()))
        .collect();
    let v: Vec<f64> = v_r.iter().map(|v| f64::from(*v)).collect();
    let fit = cmflow_geometry::fit_ego_velocity(&xyz, &v, &cmflow_geometry::DopplerFitConfig::default())
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let velocity = vec![fit.velocity.x, fit.velocity.y, fit.velocity.z];
    Ok((
        PyArray1::from_vec(py, velocity),
        PyArray1::from_vec(py, fit.inliers),
        fit.residual_sigma_mps,
    ))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Model>()?;
    m.add_class::<Store>()?;
    m.add_function(wrap_pyfunction!(metrics_json, m)?)?;
    m.add_function(wrap_pyfunction!(doppler_ego_velocity, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
