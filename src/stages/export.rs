//! The export step (`export.formats` at the end of `run`, and `matchfuse
//! export` on a finished run): the result folder in the formats other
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
use matchfuse::export::{colmap, nerfstudio, open3d, ExportFormat, ExportFrame, ExportScene, Track};
use matchfuse::fragments::FragmentSet;
use matchfuse::geometry::Pose;
use matchfuse::io::trajectory::{log_to_trajectory, read_log};
use matchfuse::mapping::BaSection;
use matchfuse::registration::fragment_pairs::{from_array, read_pairs};
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::Deserialize;
use std::path::Path;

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

/// Landmark tracks of the colour features: the colour correspondences of
/// the pairs BA kept, merged across pairs (union-find over features); a
/// track's position is the mean of its features at the optimised fragment
/// poses, and each feature is seen in the keyframe it was detected in, at
/// the pixel it was detected at (its fragment-coordinate position projected
/// back through that frame's pose in the fragment, which undoes the
/// lifting), so COLMAP's reprojection error of a track measures how well
/// the final poses agree. Tracks seen in fewer than two frames are left
/// out. (Geometric features come from fused clouds, not
/// from one frame, so they have no image to be seen in.)
fn colour_tracks(ds: &Dataset, frags: &FragmentSet, feat_dir: &Path, result_dir: &Path) -> Result<Vec<Track>> {
    let opt = result_dir.join("fragments_optimised.log");
    let nodes = log_to_trajectory(&read_log(&opt)?, &opt)?;
    let mut feats = Vec::with_capacity(nodes.len());
    for k in 0..nodes.len() {
        let p = matchfuse::features::colour_path(feat_dir, k);
        feats.push(if p.is_file() { Some(matchfuse::features::read(&p)?) } else { None });
    }
    let dropped = dropped_pairs(result_dir)?;
    // Union-find over (fragment, feature) ids.
    let offset: Vec<usize> = feats
        .iter()
        .scan(0, |acc, f| {
            let o = *acc;
            *acc += f.as_ref().map_or(0, |f| f.len());
            Some(o)
        })
        .collect();
    let total = offset.last().copied().unwrap_or(0) + feats.last().and_then(|f| f.as_ref()).map_or(0, |f| f.len());
    let mut parent: Vec<usize> = (0..total).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for r in read_pairs(&result_dir.join("pairs.json"))? {
        if !r.verified
            || dropped.contains(&[r.a, r.b])
            || feats.get(r.a).is_none_or(|f| f.is_none())
            || feats.get(r.b).is_none_or(|f| f.is_none())
        {
            continue;
        }
        let (na, nb) = (feats[r.a].as_ref().unwrap().len(), feats[r.b].as_ref().unwrap().len());
        for c in r.correspondences.iter().filter(|c| c.source == 1 && (c.a as usize) < na && (c.b as usize) < nb) {
            let (x, y) = (root(&mut parent, offset[r.a] + c.a as usize), root(&mut parent, offset[r.b] + c.b as usize));
            if x != y {
                parent[x.max(y)] = x.min(y);
            }
        }
    }
    let image_of: std::collections::HashMap<usize, usize> = {
        let path = result_dir.join("trajectory.log");
        read_log(&path)?.iter().enumerate().map(|(n, e)| (e.i, n)).collect()
    };
    let mut members: std::collections::BTreeMap<usize, Vec<(usize, usize)>> = Default::default();
    for (k, f) in feats.iter().enumerate() {
        for i in 0..f.as_ref().map_or(0, |f| f.len()) {
            let r = root(&mut parent, offset[k] + i);
            members.entry(r).or_default().push((k, i));
        }
    }
    // Each fragment's fragment_from_camera by frame index.
    let mut local_poses: Vec<std::collections::HashMap<usize, Pose>> = Vec::with_capacity(nodes.len());
    for f in 0..nodes.len() {
        let (frames, poses) = frags.read_frames(f)?;
        local_poses.push(frames.into_iter().zip(poses).collect());
    }
    let k = &ds.intrinsics;
    let mut tracks = Vec::new();
    for (_, m) in members {
        if m.len() < 2 {
            continue;
        }
        let world: Vec<Vector3<f64>> = m
            .iter()
            .map(|&(f, i)| {
                let p = feats[f].as_ref().unwrap().points[i];
                (nodes[f] * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64)).coords
            })
            .collect();
        let x = world.iter().sum::<Vector3<f64>>() / world.len() as f64;
        let mut obs: Vec<(usize, [f64; 2])> = Vec::new();
        for &(f, i) in &m {
            let feat = feats[f].as_ref().unwrap();
            let frame = feat.frames[i] as usize;
            let Some(&n) = image_of.get(&frame) else { continue };
            if obs.iter().any(|o| o.0 == n) {
                continue;
            }
            let Some(local) = local_poses[f].get(&frame) else { continue };
            let p = feat.points[i];
            let c = local.inverse() * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            if c.z <= 0.0 {
                continue;
            }
            let (u, v) = (k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy);
            if u >= -0.5 && v >= -0.5 && u < k.width as f64 - 0.5 && v < k.height as f64 - 0.5 {
                obs.push((n, [u, v]));
            }
        }
        if obs.len() >= 2 {
            tracks.push(Track { position: [x.x, x.y, x.z], observations: obs });
        }
    }
    Ok(tracks)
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
