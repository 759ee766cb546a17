//! The export step (`export.formats` at the end of `run`, and `matchfuse
//! export` on a finished run; not a cached stage): the result folder in the formats other
//! tools read ([`matchfuse::export`]). The cameras are the run's frames at
//! their final poses (`trajectory.log`) with the dataset's image and depth
//! files; the points are the fused mesh's vertices (`mesh.ply`, every k-th
//! so at most `MAX_POINTS`); the Open3D graphs are the fragments (nodes at
//! `fragments_optimised.log`, odometry edges between consecutive fragments
//! and the pairs BA kept as loop closures) and the frames (consecutive
//! frames as odometry).

use matchfuse::datasets::colour_align::{ColourMapping, ColourRegistration};
use matchfuse::datasets::Dataset;
use matchfuse::error::{Error, Result};
use matchfuse::export::open3d::{information, GraphEdge};
use matchfuse::export::tracks::{colour_tracks as colour_tracks_of, TrackInput};
use matchfuse::export::{colmap, nerfstudio, open3d, ExportFormat, ExportFrame, ExportScene, Track};
use matchfuse::fragments::FragmentSet;
use matchfuse::geometry::Pose;
use matchfuse::io::trajectory::{log_to_trajectory, read_log};
use matchfuse::mapping::BaSection;
use matchfuse::registration::fragment_pairs::PairRecord;
use matchfuse::registration::fragment_pairs::{from_array, read_pairs};
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::Deserialize;
use std::collections::HashMap;
use std::path::Path;

/// Export the finished run of `scene` (results in `result`, default the
/// scene's output folder) in `formats`, each into `<out>/<format>` (default
/// `<result>/export`); returns the folders written.
pub fn export_run(
    scene: &matchfuse::config::Scene,
    formats: &[ExportFormat],
    result: Option<std::path::PathBuf>,
    out: Option<std::path::PathBuf>,
) -> Result<Vec<(ExportFormat, std::path::PathBuf)>> {
    let mut ds = matchfuse::datasets::scene::open_dataset(scene)?;
    let result = result.unwrap_or_else(|| scene.output.clone());
    if !result.join("trajectory.log").is_file() {
        return Err(Error::input(&result, "no finished run here (no trajectory.log): run the scene first"));
    }
    // The run's images are colour resampled onto the depth pixels when it found them unregistered.
    ds.colour_mapping = applied_colour_mapping(&result)?;
    let frags = FragmentSet::new(scene.output.join("fragments"));
    let out = out.unwrap_or_else(|| result.join("export"));
    let mut written = Vec::with_capacity(formats.len());
    for &f in formats {
        let dir = out.join(f.name());
        export(&ds, &frags, &result, f, &dir, &out.join("images"), &scene.output.join("features"))?;
        written.push((f, dir));
    }
    Ok(written)
}

/// Points exported at most (every k-th mesh vertex).
pub const MAX_POINTS: usize = 200_000;

/// The colour mapping the run applied (its report's `colour_registration`),
/// if it resampled colour onto the depth pixels.
pub fn applied_colour_mapping(result_dir: &Path) -> Result<Option<ColourMapping>> {
    let path = result_dir.join("report.json");
    let text = matchfuse::io::text::read_text(&path)?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::input(&path, e.to_string()))?;
    match v.get("colour_registration") {
        None | Some(serde_json::Value::Null) => Ok(None),
        Some(c) => {
            let r = ColourRegistration::deserialize(c)
                .map_err(|e| Error::input(&path, format!("colour_registration: {e}")))?;
            Ok(r.applied.then_some(r.mapping))
        }
    }
}

/// The run's frames, cameras and points. When the run resampled colour
/// onto the depth pixels (`ds.colour_mapping`), the images the cameras
/// describe are those resampled ones, written into `images_dir` (JPEG,
/// quality 95); otherwise they are the dataset's own files.
pub fn scene_of_run(ds: &Dataset, result_dir: &Path, images_dir: &Path) -> Result<ExportScene> {
    let path = result_dir.join("trajectory.log");
    let log = read_log(&path)?;
    let poses = log_to_trajectory(&log, &path)?;
    if let Some(e) = log.iter().find(|e| e.i >= ds.frames.len()) {
        return Err(Error::input(
            &path,
            format!("frame {} is not among the dataset's {} frames", e.i, ds.frames.len()),
        ));
    }
    let resample = ds.colour_mapping.is_some();
    let absolute = |p: &Path| std::path::absolute(p).map_err(|e| Error::io(p, e));
    let image_root = if resample {
        std::fs::create_dir_all(images_dir).map_err(|e| Error::io(images_dir, e))?;
        absolute(images_dir)?
    } else {
        absolute(&ds.root)?
    };
    let frames = log
        .par_iter()
        .zip(poses)
        .map(|(e, pose)| {
            let f = &ds.frames[e.i];
            let image = match (&f.color, resample) {
                (Some(_), true) => {
                    let frame = ds.read_frame(e.i)?;
                    let p = images_dir.join(format!("{}.jpg", f.name));
                    let img = image::RgbImage::from_raw(frame.width, frame.height, frame.color)
                        .ok_or_else(|| Error::Internal(format!("frame {}: colour size", e.i)))?;
                    let mut bytes = Vec::new();
                    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 95)
                        .encode_image(&img)
                        .map_err(|err| Error::Internal(format!("{}: {err}", p.display())))?;
                    matchfuse::util::atomic::write_bytes(&p, &bytes)?;
                    absolute(&p)?
                }
                (Some(c), false) => absolute(c)?,
                (None, _) => absolute(&f.depth)?,
            };
            let depth = match ds.depth_encoding.plain_metres_per_unit() {
                Some(_) => Some(absolute(&f.depth)?),
                None => None,
            };
            Ok(ExportFrame { image, depth, pose })
        })
        .collect::<Result<Vec<_>>>()?;
    let mesh = matchfuse::io::mesh::read_mesh_file(&result_dir.join("mesh.ply"))?;
    let step = mesh.vertices.len().div_ceil(MAX_POINTS).max(1);
    let points = mesh.vertices.iter().step_by(step).copied().collect();
    let colours = if mesh.colors.len() == mesh.vertices.len() {
        mesh.colors.iter().step_by(step).copied().collect()
    } else {
        Vec::new()
    };
    Ok(ExportScene {
        tracks: Vec::new(),
        intrinsics: ds.intrinsics,
        image_root,
        frames,
        depth_metres_per_unit: ds.depth_encoding.plain_metres_per_unit(),
        points,
        colours,
    })
}

/// Write `format` of the run in `result_dir` into `out`.
pub fn export(
    ds: &Dataset,
    frags: &FragmentSet,
    result_dir: &Path,
    format: ExportFormat,
    out: &Path,
    images_dir: &Path,
    feat_dir: &Path,
) -> Result<()> {
    match format {
        ExportFormat::Colmap => {
            let mut scene = scene_of_run(ds, result_dir, images_dir)?;
            scene.tracks = colour_tracks(ds, frags, feat_dir, result_dir)?;
            colmap::write(out, &scene)
        }
        ExportFormat::Nerfstudio => nerfstudio::write(out, &scene_of_run(ds, result_dir, images_dir)?),
        ExportFormat::Open3d => {
            std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
            let (nodes, edges) = fragment_graph(frags, result_dir)?;
            open3d::write(&out.join("pose_graph_fragments.json"), &nodes, &edges)?;
            let path = result_dir.join("trajectory.log");
            let poses = log_to_trajectory(&read_log(&path)?, &path)?;
            let edges: Vec<GraphEdge> = (1..poses.len())
                .map(|k| GraphEdge {
                    source: k - 1,
                    target: k,
                    target_from_source: poses[k].inverse() * poses[k - 1],
                    information: nalgebra::Matrix6::identity(),
                    uncertain: false,
                })
                .collect();
            open3d::write(&out.join("pose_graph_frames.json"), &poses, &edges)
        }
    }
}

/// The colour features' landmark tracks of a finished run ([`colour_tracks_of`]).
fn colour_tracks(ds: &Dataset, frags: &FragmentSet, feat_dir: &Path, result_dir: &Path) -> Result<Vec<Track>> {
    let opt = result_dir.join("fragments_optimised.log");
    let nodes = log_to_trajectory(&read_log(&opt)?, &opt)?;
    let mut features = Vec::with_capacity(nodes.len());
    let mut local_poses: Vec<HashMap<usize, Pose>> = Vec::with_capacity(nodes.len());
    for k in 0..nodes.len() {
        let p = matchfuse::features::colour_path(feat_dir, k);
        features.push(if p.is_file() { Some(matchfuse::features::read(&p)?) } else { None });
        let (frames, poses) = frags.read_frames(k)?;
        local_poses.push(frames.into_iter().zip(poses).collect());
    }
    let dropped = dropped_pairs(result_dir)?;
    let records = read_pairs(&result_dir.join("pairs.json"))?;
    let pairs: Vec<&PairRecord> = records.iter().filter(|r| r.verified && !dropped.contains(&[r.a, r.b])).collect();
    let path = result_dir.join("trajectory.log");
    let image_of: HashMap<usize, usize> = read_log(&path)?.iter().enumerate().map(|(n, e)| (e.i, n)).collect();
    Ok(colour_tracks_of(&TrackInput {
        features: &features,
        pairs: &pairs,
        fragment_poses: &nodes,
        local_poses: &local_poses,
        image_of: &image_of,
        intrinsics: &ds.intrinsics,
    }))
}

/// The verified pairs the map does not use: rejected by BA, switched off
/// by the line process, left out by the depth check.
fn dropped_pairs(result_dir: &Path) -> Result<Vec<[usize; 2]>> {
    let ba_path = result_dir.join("ba.json");
    let text = matchfuse::io::text::read_text(&ba_path)?;
    let ba: BaSection = serde_json::from_str(&text).map_err(|e| Error::input(&ba_path, format!("BA section: {e}")))?;
    let mut dropped = ba.rejected();
    dropped.extend(ba.switched_off());
    dropped.extend(&ba.depth_contradicted);
    Ok(dropped)
}

/// The fragments' pose graph: nodes at the optimised poses, odometry edges
/// at the fragment stage's chain, and the verified pairs BA kept (neither
/// switched off, rejected nor contradicted by the depth) as loop closures;
/// information from every 50th point of the target fragment's cloud.
fn fragment_graph(frags: &FragmentSet, result_dir: &Path) -> Result<(Vec<Pose>, Vec<GraphEdge>)> {
    let opt = result_dir.join("fragments_optimised.log");
    let nodes = log_to_trajectory(&read_log(&opt)?, &opt)?;
    let bases = frags.read_bases()?;
    let dropped = dropped_pairs(result_dir)?;
    let info = |k: usize| -> Result<nalgebra::Matrix6<f64>> {
        let pts: Vec<Vector3<f64>> = frags
            .read_cloud(k)?
            .iter()
            .step_by(50)
            .map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .collect();
        Ok(information(&pts))
    };
    let mut edges = Vec::new();
    for k in 1..bases.len().min(nodes.len()) {
        edges.push(GraphEdge {
            source: k,
            target: k - 1,
            target_from_source: bases[k - 1].inverse() * bases[k],
            information: info(k - 1)?,
            uncertain: false,
        });
    }
    for r in read_pairs(&result_dir.join("pairs.json"))? {
        if !r.verified || r.b == r.a + 1 || dropped.contains(&[r.a, r.b]) {
            continue;
        }
        // `transform` takes b's coordinates to a's.
        let t = r.refined.as_ref().map(from_array).unwrap_or_else(|| from_array(&r.transform));
        edges.push(GraphEdge {
            source: r.b,
            target: r.a,
            target_from_source: t,
            information: info(r.a)?,
            uncertain: true,
        });
    }
    Ok((nodes, edges))
}
