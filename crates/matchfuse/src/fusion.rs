//! Fusion of a frame sequence with known poses into one TSDF, mesh export
//! (binary PLY with colours and normals, OBJ) and PNG previews (raycasts from
//! above and from a top corner): the global model after bundle adjustment,
//! the refinement's model, the reference mesh of the dataset's poses, and
//! `matchfuse fuse`.

use crate::config::pipeline::{GlobalConfig, IngestConfig, PipelineConfig, TsdfConfig};
use crate::datasets::Dataset;
use crate::error::{Error, Result};
use crate::geometry::pose::look_at;
use crate::geometry::{Intrinsics, Pose};
use crate::io::mesh::write_mesh_file;
use crate::io::ply::Mesh;
use crate::io::trajectory::{write_frame_log, write_tum, Stamped};
use crate::tsdf::chunks::{fuse_chunk, ChunkPlan, ChunkStats};
use crate::tsdf::marching_cubes::{join_parts, MeshPart};
use crate::tsdf::{raycast, TsdfParams, TsdfVolume};
use crate::util::atomic::{write_bytes, write_file};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FuseStats {
    pub frames: usize,
    pub blocks: usize,
    pub memory_mb: f64,
    /// Integration only (decoding excluded).
    pub integrate_ms_median: f64,
    pub integrate_ms_mean: f64,
    pub frames_per_second: f64,
    pub decode_seconds: f64,
}

/// Integrate `frames` (indices into `ds`) with `world_from_camera` poses.
pub fn fuse_frames(
    ds: &Dataset,
    frames: &[usize],
    poses: &[Pose],
    params: TsdfParams,
    pb: Option<&indicatif::ProgressBar>,
) -> Result<(TsdfVolume, FuseStats)> {
    assert_eq!(frames.len(), poses.len());
    let mut vol = TsdfVolume::new(params);
    let mut times = Vec::with_capacity(frames.len());
    let mut decode = 0.0;
    for (&i, pose) in frames.iter().zip(poses) {
        let t = Instant::now();
        let f = ds.read_frame(i)?;
        decode += t.elapsed().as_secs_f64();
        let t = Instant::now();
        vol.integrate(&f.depth_m, &f.color, &ds.intrinsics, pose)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        if let Some(pb) = pb {
            pb.inc(1);
        }
    }
    let total: f64 = times.iter().sum();
    let stats = FuseStats {
        frames: frames.len(),
        blocks: vol.block_count(),
        memory_mb: vol.memory_bytes() as f64 / (1024.0 * 1024.0),
        integrate_ms_mean: total / times.len().max(1) as f64,
        integrate_ms_median: crate::util::stats::median(&mut times),
        frames_per_second: frames.len() as f64 / (total / 1e3).max(1e-9),
        decode_seconds: decode,
    };
    Ok((vol, stats))
}

/// How a chunked fusion divided the work.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ChunkedStats {
    pub chunks: usize,
    /// The axis the slabs are cut across (0 = x).
    pub axis: usize,
    /// Block-key ranges [lo, hi) along it of each chunk's core.
    pub ranges: Vec<[i32; 2]>,
    /// Blocks each chunk allocated (its core and the one slab beyond it).
    pub blocks: Vec<usize>,
    pub frames: Vec<usize>,
    /// The largest chunk volume's memory (MiB).
    pub peak_volume_mb: f64,
    /// Blocks one volume of the whole scene holds.
    pub scene_blocks: usize,
    /// What that one volume would take (MiB), and what a volume may take here.
    pub single_volume_mb: f64,
    pub limit_mb: f64,
}

impl ChunkedStats {
    /// The plan's figures with each chunk's.
    pub fn of(plan: &ChunkPlan, chunks: &[ChunkStats]) -> Self {
        ChunkedStats {
            chunks: plan.chunks(),
            axis: plan.axis,
            ranges: plan.ranges.clone(),
            blocks: chunks.iter().map(|c| c.blocks).collect(),
            frames: chunks.iter().map(|c| c.frames).collect(),
            peak_volume_mb: chunks.iter().map(|c| c.volume_mb).fold(0.0, f64::max),
            scene_blocks: plan.scene_blocks,
            single_volume_mb: plan.single_volume_mb,
            limit_mb: plan.limit_mb,
        }
    }
}

/// Integrate `frames` like [`fuse_frames`], but in `chunks` chunks of space
/// ([`crate::tsdf::chunks`]), one volume at a time; the parts' meshes join
/// on their shared edges, so the mesh is the single volume's (the same
/// vertices and triangles, in another order) at about 1/`chunks` of its
/// memory. Each frame's depth is decoded once for the plan, and the whole
/// frame once per chunk it reaches.
pub fn fuse_chunked(
    ds: &Dataset,
    frames: &[usize],
    poses: &[Pose],
    params: TsdfParams,
    chunks: usize,
) -> Result<(Mesh, ChunkedStats)> {
    let plan = crate::tsdf::chunks::plan(ds, frames, poses, params, chunks.max(1))?;
    let (parts, stats) = fuse_parts(ds, frames, poses, params, &plan, |_| Ok(None))?;
    Ok((join_parts(&parts), ChunkedStats::of(&plan, &stats)))
}

/// Every chunk's part: the one `known` has (a workflow unit's), else fused here.
fn fuse_parts(
    ds: &Dataset,
    frames: &[usize],
    poses: &[Pose],
    params: TsdfParams,
    plan: &ChunkPlan,
    known: impl Fn(usize) -> Result<Option<(MeshPart, ChunkStats)>>,
) -> Result<(Vec<MeshPart>, Vec<ChunkStats>)> {
    let pb = crate::util::progress_bar(plan.chunks() as u64, "chunks");
    let mut parts = Vec::with_capacity(plan.chunks());
    let mut stats = Vec::with_capacity(plan.chunks());
    for c in 0..plan.chunks() {
        let (part, s) = match known(c)? {
            Some(k) => k,
            None => fuse_chunk(ds, frames, poses, params, plan, c)?,
        };
        parts.push(part);
        stats.push(s);
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok((parts, stats))
}

/// Robust bounds of a mesh's vertices (1st–99th percentile per axis, so a
/// few far surfaces seen through a window do not shrink the preview).
pub fn bounds(mesh: &Mesh) -> Option<(Vector3<f64>, Vector3<f64>)> {
    if mesh.vertices.is_empty() {
        return None;
    }
    let step = (mesh.vertices.len() / 20_000).max(1);
    let mut lo = Vector3::zeros();
    let mut hi = Vector3::zeros();
    for a in 0..3 {
        let mut v: Vec<f32> = mesh.vertices.iter().step_by(step).map(|p| p[a]).collect();
        v.sort_by(|x, y| x.total_cmp(y));
        lo[a] = v[v.len() / 100] as f64;
        hi[a] = v[(v.len() * 99 / 100).min(v.len() - 1)] as f64;
    }
    Some((lo, hi))
}

/// Two raycast views side by side (from above, and from a top corner),
/// written as a PNG. `up` is the scene's up direction.
pub fn write_preview(path: &Path, vol: &TsdfVolume, mesh: &Mesh, up: Vector3<f64>) -> Result<()> {
    let Some((lo, hi)) = bounds(mesh) else {
        return Err(Error::Usage(
            "the mesh is empty: nothing to preview (no valid depth, or all frames failed)".into(),
        ));
    };
    let (w, h) = (480u32, 360u32);
    let k =
        Intrinsics { width: w, height: h, fx: 300.0, fy: 300.0, cx: w as f64 / 2.0 - 0.5, cy: h as f64 / 2.0 - 0.5 };
    let c = (lo + hi) / 2.0;
    let ext = (hi - lo).norm().max(0.1);
    // A stable horizontal direction orthogonal to up.
    let side = if up.cross(&Vector3::x()).norm() > 0.5 {
        up.cross(&Vector3::x()).normalize()
    } else {
        up.cross(&Vector3::y()).normalize()
    };
    let views =
        [look_at(c + up * ext * 1.2 + side * 1e-3 * ext, c, side), look_at(c + (hi - c) * 1.6 + up * ext * 0.3, c, up)];
    let mut canvas = vec![255u8; (2 * w * h * 3) as usize];
    for (n, pose) in views.iter().enumerate() {
        let maps = raycast::raycast(vol, &k, pose, 0.05, 4.0 * ext, None, true);
        let light = (pose.rotation * Vector3::new(-0.3, -0.5, -1.0)).normalize().cast::<f32>();
        let img = raycast::shade_normals(&maps, &light);
        for y in 0..h as usize {
            let dst = (y * 2 * w as usize + n * w as usize) * 3;
            canvas[dst..dst + 3 * w as usize].copy_from_slice(&img[y * 3 * w as usize..(y + 1) * 3 * w as usize]);
        }
    }
    write_bytes(path, &crate::io::images::encode_png_rgb(2 * w, h, &canvas)?)
}

/// Estimate the scene's up direction from camera poses: cameras' −y axes
/// (image up) averaged.
pub fn up_from_poses(poses: &[Pose]) -> Vector3<f64> {
    let s: Vector3<f64> = poses.iter().map(|p| p.rotation * -Vector3::y()).sum();
    if s.norm() < 1e-9 {
        Vector3::z()
    } else {
        s.normalize()
    }
}

/// What fusing a run's frames reads of the pipeline config, and all it
/// reads (the keys of the stages that fuse hash it whole).
#[derive(Debug, Clone, Serialize)]
pub struct FusionConfig {
    pub global: GlobalConfig,
    pub tsdf: TsdfConfig,
    /// The depth range integrated.
    pub ingest: IngestConfig,
}

impl FusionConfig {
    pub fn of(p: &PipelineConfig) -> Self {
        Self { global: p.global.clone(), tsdf: p.tsdf.clone(), ingest: p.ingest.clone() }
    }
}

/// The global TSDF of every `frame_step`-th frame at its pose, and how many frames it fused.
pub fn fuse_global(
    cfg: &FusionConfig,
    ds: &Dataset,
    frames: &[usize],
    poses: &[Pose],
    label: &str,
) -> Result<(crate::tsdf::TsdfVolume, FuseStats, usize)> {
    let g = &cfg.global;
    fuse_selected(cfg, ds, frames, poses, (g.voxel_size_m, g.truncation_m, g.frame_step), label)
}

/// [`fuse_global`] at another voxel size and truncation (metres) and frame step.
pub fn fuse_selected(
    cfg: &FusionConfig,
    ds: &Dataset,
    frames: &[usize],
    poses: &[Pose],
    (voxel_size_m, truncation_m, frame_step): (f64, f64, usize),
    label: &str,
) -> Result<(crate::tsdf::TsdfVolume, FuseStats, usize)> {
    let params = volume_params(cfg, voxel_size_m, truncation_m);
    let (f_sel, p_sel) = every(frame_step, frames, poses);
    let pb = crate::util::progress_bar(f_sel.len() as u64, label);
    let (vol, stats) = fuse_frames(ds, &f_sel, &p_sel, params, Some(&pb))?;
    pb.finish_and_clear();
    Ok((vol, stats, f_sel.len()))
}

/// The fuse stage's report section.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FuseSection {
    pub frames: usize,
    pub voxel_size_m: f64,
    pub truncation_m: f64,
    pub mesh_vertices: usize,
    pub mesh_triangles: usize,
    pub marching_cubes_seconds: f64,
    /// One volume's integration (absent when fused in chunks).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integrate: Option<FuseStats>,
    /// How the volume was divided, when it did not fit in one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chunked: Option<ChunkedStats>,
    /// The files written, relative to the result folder.
    pub outputs: Vec<String>,
}

/// Every `step`-th frame and its pose.
fn every(step: usize, frames: &[usize], poses: &[Pose]) -> (Vec<usize>, Vec<Pose>) {
    (frames.iter().copied().step_by(step).collect(), poses.iter().copied().step_by(step).collect())
}

/// The global volume's frames (every `frame_step`-th) and their poses.
fn selected(cfg: &FusionConfig, frames: &[usize], poses: &[Pose]) -> (Vec<usize>, Vec<Pose>) {
    every(cfg.global.frame_step, frames, poses)
}

/// The TSDF parameters of the config at another voxel size and truncation.
fn volume_params(cfg: &FusionConfig, voxel_size_m: f64, truncation_m: f64) -> TsdfParams {
    let mut t = cfg.tsdf.clone();
    t.voxel_size_m = voxel_size_m;
    t.truncation_m = truncation_m;
    TsdfParams::from_config(&t, &cfg.ingest)
}

fn global_params(cfg: &FusionConfig) -> TsdfParams {
    volume_params(cfg, cfg.global.voxel_size_m, cfg.global.truncation_m)
}

/// The global volume's chunk plan (`global.chunks`; 0: one volume when it fits).
pub fn plan_global(cfg: &FusionConfig, ds: &Dataset, frames: &[usize], poses: &[Pose]) -> Result<ChunkPlan> {
    let (f, p) = selected(cfg, frames, poses);
    crate::tsdf::chunks::plan(ds, &f, &p, global_params(cfg), cfg.global.chunks)
}

/// Chunk `c` of the global volume's `plan`, fused and meshed.
pub fn fuse_global_chunk(
    cfg: &FusionConfig,
    ds: &Dataset,
    frames: &[usize],
    poses: &[Pose],
    plan: &ChunkPlan,
    c: usize,
) -> Result<(MeshPart, ChunkStats)> {
    let (f, p) = selected(cfg, frames, poses);
    fuse_chunk(ds, &f, &p, global_params(cfg), plan, c)
}

/// Integrate every frame with its final pose into the global TSDF — one
/// volume, or chunks of it when one does not fit (`global.chunks`) — and
/// write the mesh (binary PLY with colours, and OBJ), a PNG preview (of a
/// volume of four times the voxel size when chunked), and the trajectory
/// as `.log` and TUM text into `dir`. A plan and chunks in the folder
/// `units` (a workflow's fuse units') are taken, not recomputed.
pub fn fuse_and_export(
    cfg: &FusionConfig,
    ds: &Dataset,
    frames: &[usize],
    poses: &[Pose],
    dir: &Path,
    units: Option<&Path>,
) -> Result<FuseSection> {
    let g = &cfg.global;
    let plan = match units.map(crate::tsdf::chunks::read_plan).transpose()?.flatten() {
        Some(p) => p,
        None => plan_global(cfg, ds, frames, poses)?,
    };
    let up = up_from_poses(poses);
    let (mesh, mc_seconds, fused, integrate, chunked) = if plan.chunks() == 1 {
        let (vol, stats, fused) = fuse_global(cfg, ds, frames, poses, "fuse")?;
        let t = Instant::now();
        let mesh = crate::tsdf::marching_cubes::extract_checked(&vol)?;
        let mc_seconds = t.elapsed().as_secs_f64();
        write_preview(&dir.join("preview.png"), &vol, &mesh, up)?;
        (mesh, mc_seconds, fused, Some(stats), None)
    } else {
        let (f, p) = selected(cfg, frames, poses);
        let params = global_params(cfg);
        let known = |c: usize| match units {
            Some(u) => crate::tsdf::chunks::read_chunk(u, c),
            None => Ok(None),
        };
        let (parts, stats) = fuse_parts(ds, &f, &p, params, &plan, known)?;
        let t = Instant::now();
        let mesh = join_parts(&parts);
        drop(parts);
        let mc_seconds = t.elapsed().as_secs_f64();
        // The preview's raycast needs a volume: a coarse one of the same frames.
        let mut coarse = cfg.clone();
        coarse.global.voxel_size_m *= 4.0;
        coarse.global.truncation_m *= 4.0;
        let (vol, _, _) = fuse_global(&coarse, ds, frames, poses, "fuse preview")?;
        write_preview(&dir.join("preview.png"), &vol, &mesh, up)?;
        (mesh, mc_seconds, f.len(), None, Some(ChunkedStats::of(&plan, &stats)))
    };
    write_mesh_file(&dir.join("mesh.ply"), &mesh)?;
    write_mesh_file(&dir.join("mesh.obj"), &mesh)?;
    write_frame_log(&dir.join("trajectory.log"), frames, poses, ds.len())?;
    let stamped: Vec<Stamped> = frames
        .iter()
        .zip(poses)
        .map(|(&i, p)| Stamped { timestamp: ds.frames[i].timestamp.unwrap_or(i as f64 / 30.0), pose: *p })
        .collect();
    let tp = dir.join("trajectory.tum");
    write_file(&tp, |w| write_tum(w, &stamped).map_err(|e| Error::io(&tp, e)))?;
    Ok(FuseSection {
        frames: fused,
        voxel_size_m: g.voxel_size_m,
        truncation_m: g.truncation_m,
        mesh_vertices: mesh.vertices.len(),
        mesh_triangles: mesh.triangles.len(),
        marching_cubes_seconds: mc_seconds,
        integrate,
        chunked,
        outputs: ["mesh.ply", "mesh.obj", "preview.png", "trajectory.log", "trajectory.tum"].map(String::from).to_vec(),
    })
}
