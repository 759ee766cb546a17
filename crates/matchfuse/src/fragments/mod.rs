//! Fragments (3DMatch §3, Open3D's `make_fragments`): split the
//! sequence into fragments of N frames, get each frame's pose inside its
//! fragment (frame-to-model tracking, or the dataset's poses exactly as
//! 3DMatch built its benchmark), fuse each fragment into a TSDF and write
//! `cloud_bin_K.ply` (3DMatch surface points), `mesh_K.ply`, the frame poses
//! relative to the fragment (`fragment_K.log`) and all fragments' base poses
//! (`fragments.log`, world_from_fragment). Fragments run in parallel.
//!
//! Cost: tracking is O(frames · pixels · ICP iterations) plus one raycast per
//! frame; fusion O(frames · touched blocks · 512). Memory: one TSDF per
//! fragment in flight (≈ 100–250 MiB at 6 mm for 50 indoor frames).

pub mod set;

pub use set::FragmentSet;

use crate::config::pipeline::{
    FragmentConfig, FragmentPoses, IngestConfig, PipelineConfig, TrackingConfig, TsdfConfig,
};
use crate::datasets::Dataset;
use crate::error::{Error, Result};
use crate::geometry::Pose;
use crate::io::ply::{write_mesh, PlyFormat};
use crate::io::trajectory::{write_frame_log, write_log, LogEntry};
use crate::tracking::{FrameTrack, Tracker};
use crate::tsdf::{marching_cubes, points, TsdfParams, TsdfVolume};
use crate::util::atomic::{write_bytes, write_dir, write_file};
use indicatif::ParallelProgressIterator;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// Memory the fragments in flight may use together (their TSDF budgets).
pub const FRAGMENT_MEMORY_BYTES: usize = 12 << 30;

/// Frame index lists of each fragment: `frames` long, consecutive ones
/// sharing `overlap` frames; a short remainder joins the last fragment.
pub fn plan(n: usize, frames: usize, overlap: usize) -> Vec<Vec<usize>> {
    let step = frames - overlap;
    let mut out: Vec<Vec<usize>> = Vec::new();
    let mut s = 0;
    while s < n {
        let e = (s + frames).min(n);
        if e - s < frames.div_ceil(2) && !out.is_empty() {
            let last = out.last_mut().unwrap();
            for i in s..e {
                if !last.contains(&i) {
                    last.push(i);
                }
            }
            break;
        }
        out.push((s..e).collect());
        if e == n {
            break;
        }
        s += step;
    }
    out
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FragmentSummary {
    pub index: usize,
    pub first_frame: String,
    pub last_frame: String,
    pub frames: usize,
    pub tracked: usize,
    pub failed: Vec<FrameTrack>,
    pub points: usize,
    pub mesh_vertices: usize,
    pub blocks: usize,
    pub seconds: f64,
    /// With poses in the dataset and `poses: track`: tracked vs given,
    /// after aligning the fragments' first frames.
    pub ate_vs_given_mean_m: Option<f64>,
    pub ate_vs_given_max_m: Option<f64>,
    /// Whether the link to the next fragment (its first frame aligned to this model) succeeded.
    pub link_ok: Option<bool>,
}

/// The fragment build: one summary a fragment (the `fragments` section of report.json).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FragmentsReport {
    pub fragments: Vec<FragmentSummary>,
    pub frames_per_fragment: usize,
    pub poses: FragmentPoses,
    pub seconds: f64,
    pub failed_frames: usize,
}

struct Built {
    summary: FragmentSummary,
    /// The next fragment's first frame in this fragment's coordinates.
    link: Option<Pose>,
    given_first: Option<Pose>,
}

/// A pose as its exact parts (quaternion i, j, k, w; translation), so that
/// a fragment built as a unit hands the gather the very same bits.
type PoseParts = [f64; 7];

fn pose_parts(p: &Pose) -> PoseParts {
    let (q, t) = (p.rotation.coords, p.translation.vector);
    [q[0], q[1], q[2], q[3], t.x, t.y, t.z]
}

fn pose_of_parts(v: &PoseParts) -> Pose {
    Pose::from_parts(
        nalgebra::Translation3::new(v[4], v[5], v[6]),
        nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(v[3], v[0], v[1], v[2])),
    )
}

/// What a fragment built alone leaves beside its files (`part.json`).
#[derive(Serialize, Deserialize)]
struct BuiltPart {
    summary: FragmentSummary,
    link: Option<PoseParts>,
    given_first: Option<PoseParts>,
}

const PART_FILE: &str = "part.json";

/// The folder of fragment `k`'s unit under `units`.
pub fn unit_dir(units: &Path, k: usize) -> std::path::PathBuf {
    units.join(k.to_string())
}

/// How many fragments `build` makes of `ds`.
pub fn fragment_count(cfg: &BuildConfig, ds: &Dataset) -> usize {
    plan(ds.len(), cfg.fragment.frames, cfg.fragment.overlap).len()
}

fn check_poses(cfg: &BuildConfig, ds: &Dataset, config_file: &Path) -> Result<()> {
    if cfg.fragment.poses == FragmentPoses::Given && !ds.has_poses() {
        return Err(Error::input(config_file, format!("fragment.poses = given: {} (use `track`)", ds.missing_poses())));
    }
    Ok(())
}

/// Build fragment `k` alone (a workflow unit) into `unit_dir(units, k)`,
/// replaced atomically: its cloud, mesh and frame log, and the summary and
/// link the gather (`build` with these `units`) takes instead of building it.
pub fn build_unit(
    cfg: &BuildConfig,
    ds: &Dataset,
    k: usize,
    units: &Path,
    config_file: &Path,
) -> Result<FragmentSummary> {
    check_poses(cfg, ds, config_file)?;
    let plan = plan(ds.len(), cfg.fragment.frames, cfg.fragment.overlap);
    if k >= plan.len() {
        return Err(Error::Usage(format!(
            "--fragment {k}: the scene has {} fragments (0..{})",
            plan.len(),
            plan.len()
        )));
    }
    let params = TsdfParams::from_config(&cfg.tsdf, &cfg.ingest);
    let next = plan.get(k + 1).map(|f| f[0]);
    write_dir(&unit_dir(units, k), |tmp| {
        let b = build_one(ds, k, &plan[k], next, cfg, params, tmp)?;
        let part = BuiltPart {
            summary: b.summary.clone(),
            link: b.link.as_ref().map(pose_parts),
            given_first: b.given_first.as_ref().map(pose_parts),
        };
        write_bytes(&tmp.join(PART_FILE), serde_json::to_string(&part).expect("json").as_bytes())?;
        Ok(b.summary)
    })
}

/// Fragment `k` as its unit left it: its files copied into `dir`.
fn take_unit(units: &Path, k: usize, dir: &Path) -> Result<Option<Built>> {
    let u = unit_dir(units, k);
    let part_path = u.join(PART_FILE);
    let Ok(text) = std::fs::read_to_string(&part_path) else {
        return Ok(None);
    };
    let part: BuiltPart =
        serde_json::from_str(&text).map_err(|e| Error::input(&part_path, format!("a fragment unit's part: {e}")))?;
    let (from, to) = (FragmentSet::new(&u), FragmentSet::new(dir));
    for (a, b) in [
        (from.cloud_path(k), to.cloud_path(k)),
        (from.mesh_path(k), to.mesh_path(k)),
        (from.frames_path(k), to.frames_path(k)),
    ] {
        crate::util::atomic::link_or_copy(&a, &b)?;
    }
    Ok(Some(Built {
        summary: part.summary,
        link: part.link.as_ref().map(pose_of_parts),
        given_first: part.given_first.as_ref().map(pose_of_parts),
    }))
}

fn build_one(
    ds: &Dataset,
    k: usize,
    frames: &[usize],
    next_first: Option<usize>,
    cfg: &BuildConfig,
    params: TsdfParams,
    dir: &Path,
) -> Result<Built> {
    let t0 = Instant::now();
    let mode = cfg.fragment.poses;
    let mut tracker = Tracker::new(ds.intrinsics, params, cfg.tracking.clone());
    let mut poses = Vec::with_capacity(frames.len());
    let mut failed = Vec::new();
    let mut given: Vec<Option<Pose>> = Vec::new();
    for (n, &i) in frames.iter().enumerate() {
        let f = ds.read_frame(i)?;
        given.push(f.world_from_camera);
        match mode {
            FragmentPoses::Given => {
                let g0 = given[0].expect("checked: dataset has poses");
                let p = g0.inverse() * f.world_from_camera.expect("checked: dataset has poses");
                if n == 0 {
                    tracker.start(&f.depth_m, &f.color, p)?;
                } else {
                    tracker.volume.integrate(&f.depth_m, &f.color, &ds.intrinsics, &p)?;
                }
                poses.push(p);
            }
            FragmentPoses::Track => {
                if n == 0 {
                    tracker.start(&f.depth_m, &f.color, Pose::identity())?;
                    poses.push(Pose::identity());
                } else {
                    let (p, ft) = tracker.track(i, &f.depth_m, &f.color)?;
                    if !ft.ok {
                        failed.push(ft);
                    }
                    poses.push(p);
                }
            }
        }
    }
    // Link to the next fragment: align its first frame to this model.
    let (link, link_ok) = match (mode, next_first) {
        (FragmentPoses::Track, Some(j)) => {
            let f = ds.read_frame(j)?;
            let (p, _, reason) = tracker.align(&f.depth_m, &f.color);
            (Some(if reason.is_none() { p } else { *poses.last().unwrap() }), Some(reason.is_none()))
        }
        _ => (None, None),
    };
    let vol: &TsdfVolume = &tracker.volume;
    let cloud = points::surface_points(vol, 0.2, 1.0);
    let mesh = marching_cubes::extract_checked(vol)?;
    let set = FragmentSet::new(dir);
    let cloud_path = set.cloud_path(k);
    write_file(&cloud_path, |w| {
        write_mesh(w, &cloud, PlyFormat::BinaryLittleEndian).map_err(|e| Error::io(&cloud_path, e))
    })?;
    let mesh_path = set.mesh_path(k);
    write_file(&mesh_path, |w| {
        write_mesh(w, &mesh, PlyFormat::BinaryLittleEndian).map_err(|e| Error::io(&mesh_path, e))
    })?;
    let log_path = set.frames_path(k);
    write_frame_log(&log_path, frames, &poses, ds.len())?;
    // Tracked against given poses, when the dataset has them.
    let drift = if mode == FragmentPoses::Track { crate::tracking::drift_vs_given(&poses, &given) } else { None };
    let (ate_mean, ate_max) = (drift.map(|d| d.0), drift.map(|d| d.1));
    let summary = FragmentSummary {
        index: k,
        first_frame: ds.frames[frames[0]].name.clone(),
        last_frame: ds.frames[*frames.last().unwrap()].name.clone(),
        frames: frames.len(),
        tracked: frames.len() - failed.len(),
        failed,
        points: cloud.vertices.len(),
        mesh_vertices: mesh.vertices.len(),
        blocks: vol.block_count(),
        seconds: t0.elapsed().as_secs_f64(),
        ate_vs_given_mean_m: ate_mean,
        ate_vs_given_max_m: ate_max,
        link_ok,
    };
    Ok(Built { summary, link, given_first: given[0] })
}

/// What building fragments reads of the pipeline config, and all it reads
/// (the fragments stage's key hashes it whole).
#[derive(Debug, Clone, Serialize)]
pub struct BuildConfig {
    pub fragment: FragmentConfig,
    pub tsdf: TsdfConfig,
    pub tracking: TrackingConfig,
    pub ingest: IngestConfig,
}

impl BuildConfig {
    pub fn of(p: &PipelineConfig) -> Self {
        Self {
            fragment: p.fragment.clone(),
            tsdf: p.tsdf.clone(),
            tracking: p.tracking.clone(),
            ingest: p.ingest.clone(),
        }
    }
}

/// Build all fragments of `ds` into the fragment set at `dir` (replaced
/// atomically). `config_file` names the file a refused setting came from.
/// A fragment that a unit already built into `units` ([`build_unit`]) is
/// taken from there instead of built again.
pub fn build(
    cfg: &BuildConfig,
    ds: &Dataset,
    dir: &Path,
    config_file: &Path,
    units: Option<&Path>,
) -> Result<FragmentsReport> {
    let t0 = Instant::now();
    let fc = &cfg.fragment;
    check_poses(cfg, ds, config_file)?;
    let params = TsdfParams::from_config(&cfg.tsdf, &cfg.ingest);
    let plan = plan(ds.len(), fc.frames, fc.overlap);
    let pb = crate::util::progress_bar(plan.len() as u64, "fragments");
    let built: Vec<Built> = write_dir(dir, |tmp| {
        // As many fragments in flight as their TSDF budgets fit in
        // FRAGMENT_MEMORY_BYTES (each TSDF stops at its own budget).
        let in_flight =
            (FRAGMENT_MEMORY_BYTES / params.memory_budget_bytes.max(1)).clamp(1, rayon::current_num_threads().max(1));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(in_flight)
            .build()
            .map_err(|e| Error::Internal(e.to_string()))?;
        let built: Vec<Built> = pool.install(|| {
            (0..plan.len())
                .into_par_iter()
                .progress_with(pb.clone())
                .map(|k| {
                    if let Some(b) = units.map(|u| take_unit(u, k, tmp)).transpose()?.flatten() {
                        return Ok(b);
                    }
                    let next = plan.get(k + 1).map(|f| f[0]);
                    build_one(ds, k, &plan[k], next, cfg, params, tmp)
                })
                .collect::<Result<_>>()
        })?;
        // Base poses: the dataset's (given) or chained links (track; the first fragment at its given pose or the origin).
        let mut bases: Vec<Pose> = Vec::with_capacity(built.len());
        for (k, b) in built.iter().enumerate() {
            let base = match fc.poses {
                FragmentPoses::Given => b.given_first.expect("has poses"),
                FragmentPoses::Track => {
                    if k == 0 {
                        b.given_first.unwrap_or_else(Pose::identity)
                    } else {
                        bases[k - 1] * built[k - 1].link.expect("every fragment but the last has a link")
                    }
                }
            };
            bases.push(base);
        }
        let n = bases.len();
        let entries: Vec<LogEntry> =
            bases.iter().enumerate().map(|(k, p)| LogEntry { i: k, j: k, n, matrix: p.to_homogeneous() }).collect();
        let set = FragmentSet::new(tmp);
        let p = set.bases_path();
        write_file(&p, |w| write_log(w, &entries).map_err(|e| Error::io(&p, e)))?;
        // The sensor travels with the fragments (the verifier's free-space check).
        let c = set.camera_path();
        write_file(&c, |w| crate::io::camera::write_camera(w, &ds.intrinsics).map_err(|e| Error::io(&c, e)))?;
        let summaries: Vec<&FragmentSummary> = built.iter().map(|b| &b.summary).collect();
        write_bytes(&set.summaries_path(), serde_json::to_string_pretty(&summaries).expect("json").as_bytes())?;
        Ok(built)
    })?;
    pb.finish_and_clear();
    let fragments: Vec<FragmentSummary> = built.into_iter().map(|b| b.summary).collect();
    let failed_frames = fragments.iter().map(|f| f.failed.len()).sum();
    Ok(FragmentsReport {
        fragments,
        frames_per_fragment: fc.frames,
        poses: fc.poses,
        seconds: t0.elapsed().as_secs_f64(),
        failed_frames,
    })
}

/// One line per fragment for the terminal.
pub fn summary_lines(r: &FragmentsReport) -> Vec<String> {
    r.fragments
        .iter()
        .map(|f| {
            let mut s = format!(
                "fragment {:>3}: {}..{} ({} frames), {} tracked, {} failed, {} points, {:.1} s",
                f.index,
                f.first_frame,
                f.last_frame,
                f.frames,
                f.tracked,
                f.failed.len(),
                f.points,
                f.seconds
            );
            if let (Some(m), Some(x)) = (f.ate_vs_given_mean_m, f.ate_vs_given_max_m) {
                s.push_str(&format!(", vs given poses mean {:.2} cm max {:.2} cm", 100.0 * m, 100.0 * x));
            }
            for ft in &f.failed {
                s.push_str(&format!(
                    "\n    frame {} failed: {}",
                    ft.frame,
                    ft.reason.map_or("?".to_string(), |r| r.to_string())
                ));
            }
            s
        })
        .collect()
}

/// Every frame's world pose, world_from_fragment · fragment_from_frame,
/// from each fragment's `fragment_K.log` (a frame two fragments share takes
/// the first's): the frame indices and their poses.
pub fn frame_poses(set: &FragmentSet, fragment_poses: &[Pose]) -> Result<FramePoses> {
    let mut out = FramePoses::default();
    for (k, base) in fragment_poses.iter().enumerate() {
        let (frames, local) = set.read_frames(k)?;
        for (i, local) in frames.into_iter().zip(local) {
            if out.frames.last().is_some_and(|&f| f >= i) {
                continue; // shared with the previous fragment
            }
            out.frames.push(i);
            out.poses.push(base * local);
            out.fragment.push(k);
        }
    }
    Ok(out)
}
/// Every frame of the run at its final pose.
#[derive(Debug, Clone, Default)]
pub struct FramePoses {
    /// Frame indices, increasing.
    pub frames: Vec<usize>,
    /// world_from_camera of each frame.
    pub poses: Vec<Pose>,
    /// The fragment each frame's pose comes from.
    pub fragment: Vec<usize>,
}

/// True world_from_fragment of each fragment (its first frame's given pose).
pub fn fragment_truth(ds: &Dataset, set: &FragmentSet, n: usize) -> Result<Option<Vec<Pose>>> {
    let firsts = (0..n).map(|k| set.first_frame(k)).collect::<Result<Vec<_>>>()?;
    crate::eval::given_poses(ds, &firsts)
}

#[cfg(test)]
mod tests {
    use super::plan;

    #[test]
    fn plans_fragments() {
        assert_eq!(plan(100, 50, 0), vec![(0..50).collect::<Vec<_>>(), (50..100).collect()]);
        let p = plan(120, 50, 0);
        assert_eq!(p.len(), 2);
        assert_eq!(p[1], (50..120).collect::<Vec<_>>(), "a short remainder joins the last fragment");
        let p = plan(130, 50, 10);
        assert_eq!(p[0][0], 0);
        assert_eq!(p[1][0], 40);
        assert_eq!(p[2][0], 80);
        assert_eq!(plan(10, 50, 0), vec![(0..10).collect::<Vec<_>>()]);
    }
}
