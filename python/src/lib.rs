//! `matchfuse._native`: the library's functions on numpy arrays. Every call
//! checks its arguments while it holds the GIL, then releases it for the
//! work (`Python::detach`), so other Python threads run meanwhile. The
//! Python package (`python/matchfuse/__init__.py`) wraps these in its
//! documented API (`Mesh`, defaults, docstrings); the stubs are
//! `python/matchfuse/_native.pyi`.

mod convert;
mod dataset;

use convert::{app_error, array, cloud_arg, input_error, lib_error, matrix_rows, rows3, to_py};
use matchfuse::descriptor::Method;
use matchfuse::geometry::{Intrinsics, Pose};
use matchfuse::io::ply::Mesh;
use matchfuse::nn::Network;
use matchfuse::registration::pair::{self, Correspondences, KeypointSampling};
use nalgebra::Vector3;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, OnceLock};

/// mimalloc, as the command line: large buffers are reused instead of
/// page-faulted back in on every call.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Networks loaded once per weights file (`None`: the shipped model).
fn network(weights: Option<PathBuf>) -> Result<Arc<Network>, matchfuse::Error> {
    static CACHE: OnceLock<Mutex<HashMap<Option<PathBuf>, Arc<Network>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    if let Some(n) = cache.lock().expect("network cache").get(&weights) {
        return Ok(n.clone());
    }
    let net = Arc::new(matchfuse::nn::load_or_shipped(weights.as_deref())?);
    cache.lock().expect("network cache").insert(weights, net.clone());
    Ok(net)
}

fn method_of(name: &str) -> PyResult<Method> {
    match name {
        "3dmatch" => Ok(Method::ThreeDMatch),
        "fpfh" => Ok(Method::Fpfh),
        "spin" => Ok(Method::Spin),
        _ => Err(input_error(format!("method {name:?}: expected \"3dmatch\", \"fpfh\" or \"spin\""))),
    }
}

/// Keypoints as the library takes them (f64 positions; a K×24-byte copy).
fn keypoints_of(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Vector3<f64>>> {
    let k = cloud_arg(obj, "keypoints", 0)?;
    Ok(rows3(&k).iter().map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect())
}

/// (address of the first element, whether it was copied): what every
/// function's conversion of a points argument does, for the zero-copy test.
#[pyfunction]
fn _borrow_probe(obj: &Bound<'_, PyAny>) -> PyResult<(usize, bool)> {
    let b = cloud_arg(obj, "points", 0)?;
    Ok((b.slice().as_ptr() as usize, b.copied))
}

#[pyfunction]
#[pyo3(signature = (points, count, seed=1))]
fn sample_keypoints<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    count: usize,
    seed: u64,
) -> PyResult<Bound<'py, PyAny>> {
    let p = cloud_arg(points, "points", 1)?;
    let cloud = rows3(&p);
    let k = py.detach(|| matchfuse::descriptor::sample_keypoints(cloud, count, seed));
    let n = k.len();
    array(py, (n, 3), k.iter().flat_map(|v| [v.x as f32, v.y as f32, v.z as f32]).collect())
}

#[pyfunction]
#[pyo3(signature = (points, keypoints, method="3dmatch", weights=None))]
fn describe<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    keypoints: &Bound<'py, PyAny>,
    method: &str,
    weights: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let method = method_of(method)?;
    let p = cloud_arg(points, "points", 1)?;
    let kp = keypoints_of(keypoints)?;
    let cloud = rows3(&p);
    let f = py.detach(|| -> Result<pair::Features, matchfuse::Error> {
        let net = network(weights)?;
        Ok(pair::describe(cloud, kp, method, &net))
    });
    let f = f.map_err(lib_error)?;
    array(py, (f.keypoints.len(), f.dim), f.descriptors)
}

/// One side of `register`: a PLY path (cameras and sensor from beside it,
/// as `matchfuse register` reads it) or an (N, 3) array with optional cameras.
enum Side<'py> {
    File(matchfuse::registration::compose::FragmentCloud),
    Array(convert::Borrowed<'py, f32>, pair::Surface),
}

impl Side<'_> {
    fn cloud(&self) -> &[[f32; 3]] {
        match self {
            Side::File(f) => &f.cloud,
            Side::Array(b, _) => rows3(b),
        }
    }

    fn surface(&self) -> &pair::Surface {
        match self {
            Side::File(f) => &f.surface,
            Side::Array(_, s) => s,
        }
    }
}

fn side<'py>(
    py: Python<'py>,
    obj: &Bound<'py, PyAny>,
    name: &str,
    cameras: Option<&Bound<'py, PyAny>>,
    camera: Option<Intrinsics>,
) -> PyResult<Side<'py>> {
    if let Ok(path) = obj.extract::<PathBuf>() {
        if cameras.is_some() {
            return Err(input_error(format!("cameras_{name}: given with a file; its cameras come from beside it")));
        }
        let f =
            py.detach(|| matchfuse::registration::compose::FragmentCloud::load(&path, camera)).map_err(lib_error)?;
        return Ok(Side::File(f));
    }
    let b = cloud_arg(obj, name, 3)?;
    let cams = match cameras {
        Some(c) => convert::poses(c, &format!("cameras_{name}"))?,
        None => Vec::new(),
    };
    let k = camera.unwrap_or(Intrinsics::KINECT_V1);
    let s = {
        let cloud = rows3(&b);
        py.detach(|| pair::Surface::with_cameras(cloud, &cams, &k))
    };
    Ok(Side::Array(b, s))
}

#[pyfunction]
#[pyo3(signature = (a, b, method="3dmatch", keypoints=5000, seed=1, sampling="random", correspondences="both", cameras_a=None, cameras_b=None, intrinsics=None, weights=None))]
#[allow(clippy::too_many_arguments)]
fn register<'py>(
    py: Python<'py>,
    a: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    method: &str,
    keypoints: usize,
    seed: u64,
    sampling: &str,
    correspondences: &str,
    cameras_a: Option<&Bound<'py, PyAny>>,
    cameras_b: Option<&Bound<'py, PyAny>>,
    intrinsics: Option<&Bound<'py, PyAny>>,
    weights: Option<PathBuf>,
) -> PyResult<Bound<'py, PyTuple>> {
    let method = method_of(method)?;
    if keypoints < 3 {
        return Err(input_error("keypoints: must be at least 3"));
    }
    let sampling = match sampling {
        "random" => KeypointSampling::Random,
        "salient" => KeypointSampling::Salient,
        s => return Err(input_error(format!("sampling {s:?}: expected \"random\" or \"salient\""))),
    };
    let correspondences = match correspondences {
        "both" => Correspondences::Both,
        "mutual" => Correspondences::Mutual,
        s => return Err(input_error(format!("correspondences {s:?}: expected \"both\" or \"mutual\""))),
    };
    let camera = intrinsics.map(|k| convert::intrinsics(k, None, "intrinsics")).transpose()?;
    let t0 = std::time::Instant::now();
    let (sa, sb) = (side(py, a, "a", cameras_a, camera)?, side(py, b, "b", cameras_b, camera)?);
    let params = pair::RegisterParams { seed, correspondences, ..Default::default() };
    let (ca, cb, fa, fb) = (sa.cloud(), sb.cloud(), sa.surface(), sb.surface());
    let out = py.detach(|| -> Result<_, matchfuse::Error> {
        let net = network(weights)?;
        let da = pair::describe(ca, pair::keypoints(ca, fa, keypoints, sampling, seed), method, &net);
        let db = pair::describe(cb, pair::keypoints(cb, fb, keypoints, sampling, seed + 1), method, &net);
        let r = pair::register(&da, &db, fa, fb, &params);
        Ok((r, da.seconds, db.seconds))
    });
    let (r, desc_a, desc_b) = out.map_err(lib_error)?;
    let v = &r.verification;
    let report = PyDict::new(py);
    report.set_item("accepted", r.accepted())?;
    report.set_item("verdict", v.verdict.reason())?;
    report.set_item("matches", r.matches)?;
    report.set_item("correspondences", r.correspondences)?;
    report.set_item("inliers", r.inliers)?;
    report.set_item("trials", r.trials)?;
    report.set_item("overlap", v.overlap)?;
    report.set_item("overlap_either", v.overlap_either)?;
    report.set_item("inlier_rmse_m", v.inlier_rmse_m)?;
    report.set_item("free_space", v.free_space)?;
    let times = PyDict::new(py);
    times.set_item("describe_a", desc_a)?;
    times.set_item("describe_b", desc_b)?;
    times.set_item("matching", r.matching_seconds)?;
    times.set_item("ransac", r.ransac_seconds)?;
    times.set_item("verify", r.verify_seconds)?;
    times.set_item("total", t0.elapsed().as_secs_f64())?;
    report.set_item("seconds", times)?;
    let t = array(py, (4, 4), matrix_rows(&r.transform))?;
    PyTuple::new(py, [t, report.into_any()])
}

/// A mesh as (vertices, faces, colours or None, normals or None).
fn mesh_tuple<'py>(py: Python<'py>, m: Mesh) -> PyResult<Bound<'py, PyTuple>> {
    let nv = m.vertices.len();
    let v = array(py, (nv, 3), m.vertices.into_iter().flatten().collect::<Vec<f32>>())?;
    let nf = m.triangles.len();
    let f = array(py, (nf, 3), m.triangles.into_iter().flatten().map(|i| i as i64).collect::<Vec<i64>>())?;
    let c = if m.colors.is_empty() {
        py.None().into_bound(py)
    } else {
        array(py, (nv, 3), m.colors.into_iter().flatten().collect::<Vec<u8>>())?
    };
    let n = if m.normals.is_empty() {
        py.None().into_bound(py)
    } else {
        array(py, (nv, 3), m.normals.into_iter().flatten().collect::<Vec<f32>>())?
    };
    PyTuple::new(py, [v, f, c, n])
}

#[pyfunction]
fn read_ply<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyTuple>> {
    let m = py.detach(|| matchfuse::io::mesh::read_mesh_file(&path)).map_err(lib_error)?;
    mesh_tuple(py, m)
}

#[pyfunction]
#[pyo3(signature = (path, vertices, faces=None, colours=None, normals=None, ascii=false))]
fn write_ply(
    py: Python<'_>,
    path: PathBuf,
    vertices: &Bound<'_, PyAny>,
    faces: Option<&Bound<'_, PyAny>>,
    colours: Option<&Bound<'_, PyAny>>,
    normals: Option<&Bound<'_, PyAny>>,
    ascii: bool,
) -> PyResult<()> {
    let v = cloud_arg(vertices, "vertices", 0)?;
    let n = v.shape()[0];
    let mut mesh = Mesh { vertices: rows3(&v).to_vec(), ..Default::default() };
    if let Some(f) = faces {
        let f = convert::borrow::<i64>(f, "int64", "faces")?;
        if !matches!(f.shape(), [_, 3]) {
            return Err(input_error(format!("faces: expected an (M, 3) array of vertex indices, got {:?}", f.shape())));
        }
        if let Some(bad) = f.slice().iter().find(|&&i| i < 0 || i as usize >= n) {
            return Err(input_error(format!("faces: index {bad} is not a vertex (0..{n})")));
        }
        mesh.triangles = f.slice().as_chunks::<3>().0.iter().map(|t| t.map(|i| i as u32)).collect();
    }
    if let Some(c) = colours {
        let c = convert::borrow::<u8>(c, "uint8", "colours")?;
        if c.shape() != [n, 3] {
            return Err(input_error(format!(
                "colours: expected ({n}, 3) uint8 like the vertices, got {:?}",
                c.shape()
            )));
        }
        mesh.colors = c.slice().as_chunks::<3>().0.to_vec();
    }
    if let Some(nn) = normals {
        let nn = cloud_arg(nn, "normals", 0)?;
        if nn.shape()[0] != n {
            return Err(input_error(format!("normals: expected ({n}, 3) like the vertices, got {:?}", nn.shape())));
        }
        mesh.normals = rows3(&nn).to_vec();
    }
    let format =
        if ascii { matchfuse::io::ply::PlyFormat::Ascii } else { matchfuse::io::ply::PlyFormat::BinaryLittleEndian };
    py.detach(|| {
        matchfuse::util::atomic::write_file(&path, |w| {
            matchfuse::io::ply::write_mesh(w, &mesh, format).map_err(|e| matchfuse::Error::io(&path, e))
        })
    })
    .map_err(lib_error)
}

/// One frame's depth as given: metres (float32) or sensor units (uint16).
enum DepthView<'a> {
    Metres(&'a [f32]),
    Units(&'a [u16]),
}

enum DepthArray<'py> {
    Metres(convert::Borrowed<'py, f32>),
    Units(convert::Borrowed<'py, u16>),
}

impl DepthArray<'_> {
    fn shape(&self) -> &[usize] {
        match self {
            DepthArray::Metres(b) => b.shape(),
            DepthArray::Units(b) => b.shape(),
        }
    }
    fn view(&self) -> DepthView<'_> {
        match self {
            DepthArray::Metres(b) => DepthView::Metres(b.slice()),
            DepthArray::Units(b) => DepthView::Units(b.slice()),
        }
    }
}

fn depth_array<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<DepthArray<'py>> {
    Ok(if obj.cast::<numpy::PyArrayDyn<u16>>().is_ok() {
        DepthArray::Units(convert::borrow::<u16>(obj, "uint16", name)?)
    } else {
        DepthArray::Metres(convert::borrow::<f32>(obj, "float32", name)?)
    })
}

/// `depths` and `colours` as per-frame arrays: an (N, H, W[, 3]) array or a sequence of (H, W[, 3]) ones.
fn frames_of<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Vec<Bound<'py, PyAny>>> {
    if obj.hasattr("ndim")? {
        let n: usize = obj.len()?;
        (0..n).map(|k| obj.get_item(k)).collect()
    } else if obj.cast::<PyList>().is_ok() || obj.cast::<PyTuple>().is_ok() {
        obj.try_iter()?.collect()
    } else {
        Err(input_error("expected an array with one frame per row, or a list of frames"))
    }
}

#[pyfunction]
#[pyo3(signature = (depths, colours, poses, intrinsics, voxel=None, trunc=None, depth_scale=1000.0, depth_min=None, depth_max=None))]
#[allow(clippy::too_many_arguments)]
fn fuse<'py>(
    py: Python<'py>,
    depths: &Bound<'py, PyAny>,
    colours: Option<&Bound<'py, PyAny>>,
    poses: &Bound<'py, PyAny>,
    intrinsics: &Bound<'py, PyAny>,
    voxel: Option<f64>,
    trunc: Option<f64>,
    depth_scale: f64,
    depth_min: Option<f64>,
    depth_max: Option<f64>,
) -> PyResult<Bound<'py, PyTuple>> {
    let defaults = matchfuse::config::PipelineConfig::default();
    let mut tsdf = defaults.tsdf.clone();
    let mut ingest = defaults.ingest.clone();
    tsdf.voxel_size_m = voxel.unwrap_or(tsdf.voxel_size_m);
    tsdf.truncation_m = trunc.unwrap_or(tsdf.truncation_m);
    ingest.depth_min_m = depth_min.unwrap_or(ingest.depth_min_m);
    ingest.depth_max_m = depth_max.unwrap_or(ingest.depth_max_m);
    if !(tsdf.voxel_size_m > 0.0 && tsdf.truncation_m > tsdf.voxel_size_m) {
        return Err(input_error(format!(
            "voxel {} trunc {}: need voxel > 0 and trunc > voxel",
            tsdf.voxel_size_m, tsdf.truncation_m
        )));
    }
    if !(depth_scale > 0.0 && depth_scale.is_finite()) {
        return Err(input_error(format!(
            "depth_scale {depth_scale}: expected units per metre > 0 (1000 for millimetres)"
        )));
    }
    let depth_frames = frames_of(depths).map_err(|e| input_error(format!("depths: {e}")))?;
    let poses = convert::poses(poses, "poses")?;
    if poses.len() != depth_frames.len() {
        return Err(input_error(format!("poses: {} poses for {} depth frames", poses.len(), depth_frames.len())));
    }
    if depth_frames.is_empty() {
        return Err(input_error("depths: no frames"));
    }
    let depth: Vec<DepthArray> = depth_frames
        .iter()
        .enumerate()
        .map(|(k, d)| depth_array(d, &format!("depths[{k}]")))
        .collect::<PyResult<_>>()?;
    let (h, w) = match depth[0].shape() {
        [h, w] => (*h, *w),
        s => return Err(input_error(format!("depths[0]: expected an (H, W) image, got shape {s:?}"))),
    };
    for (k, d) in depth.iter().enumerate() {
        if d.shape() != [h, w] {
            return Err(input_error(format!("depths[{k}]: shape {:?}, expected ({h}, {w}) like depths[0]", d.shape())));
        }
    }
    let colour: Vec<convert::Borrowed<u8>> = match colours {
        None => Vec::new(),
        Some(c) => {
            let frames = frames_of(c).map_err(|e| input_error(format!("colours: {e}")))?;
            if frames.len() != depth.len() {
                return Err(input_error(format!("colours: {} frames for {} depth frames", frames.len(), depth.len())));
            }
            let mut out = Vec::with_capacity(frames.len());
            for (k, f) in frames.iter().enumerate() {
                let b = convert::borrow::<u8>(f, "uint8", &format!("colours[{k}]"))?;
                if b.shape() != [h, w, 3] {
                    return Err(input_error(format!(
                        "colours[{k}]: shape {:?}, expected ({h}, {w}, 3) RGB like the depth",
                        b.shape()
                    )));
                }
                out.push(b);
            }
            out
        }
    };
    let k = convert::intrinsics(intrinsics, Some((w as u32, h as u32)), "intrinsics")?;
    let params = matchfuse::tsdf::TsdfParams::from_config(&tsdf, &ingest);
    let views: Vec<DepthView> = depth.iter().map(|d| d.view()).collect();
    let rgb: Vec<&[u8]> = colour.iter().map(|c| c.slice()).collect();
    let result = py.detach(|| -> Result<(Mesh, Mesh), matchfuse::Error> {
        let mut vol = matchfuse::tsdf::TsdfVolume::new(params);
        let mut metres = vec![0f32; w * h];
        for (f, (view, pose)) in views.iter().zip(&poses).enumerate() {
            let d: &[f32] = match view {
                DepthView::Metres(m) => m,
                DepthView::Units(u) => {
                    for (o, &v) in metres.iter_mut().zip(u.iter()) {
                        *o = (v as f64 / depth_scale) as f32;
                    }
                    &metres
                }
            };
            vol.integrate(d, rgb.get(f).copied().unwrap_or(&[]), &k, pose)?;
        }
        let mesh = matchfuse::tsdf::marching_cubes::extract_checked(&vol)?;
        let surface = matchfuse::tsdf::points::surface_points(&vol, 0.2, 1.0);
        Ok((mesh, surface))
    });
    let (mesh, surface) = result.map_err(lib_error)?;
    let m = mesh_tuple(py, mesh)?;
    let np = surface.vertices.len();
    let p = array(py, (np, 3), surface.vertices.into_iter().flatten().collect::<Vec<f32>>())?;
    PyTuple::new(py, [m.into_any(), p])
}

/// A trajectory argument of `ate`: a TUM file, an (N, 4, 4) array (the
/// index as timestamp), or (timestamps, poses).
fn stamped(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<matchfuse::io::trajectory::Stamped>> {
    use matchfuse::io::trajectory::{parse_tum, Stamped};
    if let Ok(path) = obj.extract::<PathBuf>() {
        let text = matchfuse::io::text::read_text(&path).map_err(lib_error)?;
        return parse_tum(&text, &path, true).map_err(lib_error);
    }
    if let Ok(t) = obj.cast::<PyTuple>() {
        if t.len() == 2 {
            let ts = convert::borrow::<f64>(&t.get_item(0)?, "float64", &format!("{name}[0]"))?;
            let p = convert::poses(&t.get_item(1)?, &format!("{name}[1]"))?;
            if ts.shape() != [p.len()] {
                return Err(input_error(format!("{name}: {} timestamps for {} poses", ts.slice().len(), p.len())));
            }
            return Ok(ts.slice().iter().zip(p).map(|(&timestamp, pose)| Stamped { timestamp, pose }).collect());
        }
    }
    let p: Vec<Pose> = convert::poses(obj, name)?;
    Ok(p.into_iter().enumerate().map(|(k, pose)| Stamped { timestamp: k as f64, pose }).collect())
}

#[pyfunction]
#[pyo3(signature = (estimated, reference, offset=0.0, max_difference=matchfuse::eval::tum::MAX_DT_S))]
fn ate<'py>(
    py: Python<'py>,
    estimated: &Bound<'py, PyAny>,
    reference: &Bound<'py, PyAny>,
    offset: f64,
    max_difference: f64,
) -> PyResult<Bound<'py, PyAny>> {
    if !(max_difference >= 0.0 && max_difference.is_finite() && offset.is_finite()) {
        return Err(input_error(format!(
            "max_difference {max_difference} offset {offset}: expected finite seconds, the difference not negative"
        )));
    }
    let (est, reference) = (stamped(estimated, "estimated")?, stamped(reference, "reference")?);
    let r = py.detach(|| matchfuse::eval::tum::evaluate(&est, &reference, offset, max_difference));
    match r {
        Some(r) => to_py(py, &r),
        None => Err(input_error(format!(
            "estimated: fewer than 3 of its {} poses lie within {max_difference} s of a reference pose ({} poses): nothing to score",
            est.len(),
            reference.len()
        ))),
    }
}

#[pyfunction]
fn evaluate_registration<'py>(
    py: Python<'py>,
    result: &Bound<'py, PyAny>,
    ground_truth: PathBuf,
) -> PyResult<Bound<'py, PyAny>> {
    use matchfuse::eval::registration as ev;
    use matchfuse::io::trajectory::{parse_log_lines, LogEntry};
    let gt = ev::read_ground_truth(&ground_truth).map_err(lib_error)?;
    let n = gt.log[0].n;
    let entries: Vec<LogEntry> = if let Ok(path) = result.extract::<PathBuf>() {
        let text = matchfuse::io::text::read_text(&path).map_err(lib_error)?;
        let blocks = parse_log_lines(&text, &path).map_err(lib_error)?;
        ev::check_pair_log(&blocks, Some(n), &path).map_err(lib_error)?;
        blocks.into_iter().map(|(_, e)| e).collect()
    } else if let Ok(d) = result.cast::<PyDict>() {
        let mut out = Vec::with_capacity(d.len());
        for (key, value) in d.iter() {
            let (i, j): (usize, usize) =
                key.extract().map_err(|_| input_error(format!("result: key {key}: expected a pair (i, j)")))?;
            if !(i < j && j < n) {
                return Err(input_error(format!("result[({i}, {j})]: expected fragment indices i < j < {n}")));
            }
            let p = convert::poses(&value, &format!("result[({i}, {j})]"))?;
            if p.len() != 1 {
                return Err(input_error(format!("result[({i}, {j})]: expected one 4x4 transform")));
            }
            out.push(LogEntry { i, j, n, matrix: p[0].to_homogeneous() });
        }
        out
    } else {
        return Err(input_error("result: expected a .log path or a dict {(i, j): 4x4 transform}"));
    };
    let scene = ev::scene_name(&ground_truth);
    let s = py.detach(|| ev::score(&scene, &gt.log, &gt.info, &entries));
    to_py(py, &s)
}

#[pyfunction]
#[pyo3(signature = (scene, mode=None))]
fn run(py: Python<'_>, scene: PathBuf, mode: Option<&str>) -> PyResult<(String, String)> {
    use matchfuse::config::pipeline::MatchingMode;
    let mode = match mode {
        None => None,
        Some("geometry") => Some(MatchingMode::Geometry),
        Some("colour") | Some("color") => Some(MatchingMode::Colour),
        Some("both") => Some(MatchingMode::Both),
        Some(m) => return Err(input_error(format!("mode {m:?}: expected \"geometry\", \"colour\" or \"both\""))),
    };
    let s = py
        .detach(|| -> anyhow::Result<_> {
            let scene = matchfuse::config::load_scene(&scene)?;
            let opts = matchfuse_cli::pipeline::RunOptions { result_dir: None, mode, stop_after: None };
            Ok(matchfuse_cli::pipeline::run(&scene, &opts)?)
        })
        .map_err(app_error)?;
    let report = serde_json::to_string(&s.report.to_json()).map_err(|e| input_error(format!("internal: {e}")))?;
    Ok((report, s.line))
}

#[pyfunction]
#[pyo3(signature = (scene, formats=None, result=None, out=None))]
fn export(
    py: Python<'_>,
    scene: PathBuf,
    formats: Option<Vec<String>>,
    result: Option<PathBuf>,
    out: Option<PathBuf>,
) -> PyResult<Vec<(String, PathBuf)>> {
    use matchfuse::config::pipeline::ExportFormat;
    let formats = match formats {
        None => vec![ExportFormat::Colmap, ExportFormat::Nerfstudio, ExportFormat::Open3d],
        Some(names) => names
            .iter()
            .map(|n| match n.as_str() {
                "colmap" => Ok(ExportFormat::Colmap),
                "nerfstudio" => Ok(ExportFormat::Nerfstudio),
                "open3d" => Ok(ExportFormat::Open3d),
                _ => Err(input_error(format!("formats: {n:?}: expected \"colmap\", \"nerfstudio\" or \"open3d\""))),
            })
            .collect::<PyResult<_>>()?,
    };
    let written = py
        .detach(|| -> anyhow::Result<_> {
            let scene = matchfuse::config::load_scene(&scene)?;
            Ok(matchfuse_cli::export::export_run(&scene, &formats, result, out)?)
        })
        .map_err(app_error)?;
    Ok(written.into_iter().map(|(f, d)| (f.name().to_string(), d)).collect())
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(_borrow_probe, m)?)?;
    m.add_function(wrap_pyfunction!(sample_keypoints, m)?)?;
    m.add_function(wrap_pyfunction!(describe, m)?)?;
    m.add_function(wrap_pyfunction!(register, m)?)?;
    m.add_function(wrap_pyfunction!(read_ply, m)?)?;
    m.add_function(wrap_pyfunction!(write_ply, m)?)?;
    m.add_function(wrap_pyfunction!(fuse, m)?)?;
    m.add_function(wrap_pyfunction!(ate, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_registration, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(export, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::read_dataset, m)?)?;
    m.add_class::<dataset::Dataset>()?;
    m.add_class::<dataset::Frame>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
