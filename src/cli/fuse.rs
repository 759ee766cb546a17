//! `matchfuse fuse`: integrate a scene's or a dataset folder's frames with
//! given (or tracked) poses into one mesh, with a preview PNG and frames/s.

use matchfuse::config::{self, PipelineConfig};
use matchfuse::datasets::Dataset;
use matchfuse::error::{Error, Result};
use matchfuse::fusion::{fuse_frames, up_from_poses, write_preview};
use matchfuse::io::mesh::write_mesh_file;
use matchfuse::io::trajectory::write_frame_log;
use matchfuse::tsdf::{marching_cubes, TsdfParams};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Where the poses of the fused frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FusePoses {
    /// The dataset's own poses.
    Given,
    /// Our frame-to-model tracking (its trajectory is written beside the mesh).
    Track,
}

pub struct FuseOptions {
    pub frames: Option<String>,
    pub voxel: Option<f64>,
    pub trunc: Option<f64>,
    pub poses: FusePoses,
    pub out: PathBuf,
    /// Fuse in this many slabs of space (`fusion::fuse_chunked`).
    pub chunks: Option<usize>,
    pub json: bool,
}

/// Parse `A..B` (B exclusive; either side may be empty).
pub fn parse_range(s: &str, n: usize) -> Result<(usize, usize)> {
    let bad = || Error::Usage(format!("--frames {s}: expected A..B with A < B (e.g. 0..50)"));
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let a: usize = if a.is_empty() { 0 } else { a.trim().parse().map_err(|_| bad())? };
    let b: usize = if b.is_empty() { n } else { b.trim().parse().map_err(|_| bad())? };
    if a >= b {
        return Err(bad());
    }
    if a >= n {
        return Err(Error::Usage(format!("--frames {s}: the dataset has {n} frames (0..{n}); A must be below {n}")));
    }
    Ok((a, b.min(n)))
}

pub fn run(input: &Path, o: &FuseOptions) -> Result<()> {
    matchfuse::io::mesh::mesh_is_obj(&o.out)?;
    let (ds, pipeline) = if input.is_file() {
        let scene = config::load_scene(input)?;
        (matchfuse::datasets::scene::open_scene_dataset(&scene)?, scene.pipeline.clone())
    } else {
        (Dataset::open(input, None, None)?, PipelineConfig::default())
    };
    let mut tsdf = pipeline.tsdf.clone();
    if let Some(v) = o.voxel {
        tsdf.voxel_size_m = v;
    }
    if let Some(t) = o.trunc {
        tsdf.truncation_m = t;
    }
    if !(tsdf.voxel_size_m > 0.0 && tsdf.truncation_m > tsdf.voxel_size_m) {
        return Err(Error::Usage(format!(
            "--voxel {} --trunc {}: need voxel > 0 and trunc > voxel",
            tsdf.voxel_size_m, tsdf.truncation_m
        )));
    }
    let (a, b) = match &o.frames {
        Some(r) => parse_range(r, ds.len())?,
        None => (0, ds.len()),
    };
    let frames: Vec<usize> = (a..b).collect();
    let params = TsdfParams::from_config(&tsdf, &pipeline.ingest);
    let mut drift = None;
    let poses = match o.poses {
        FusePoses::Given => {
            if !ds.has_poses() {
                return Err(Error::input(
                    &ds.root,
                    format!("--poses given: {} (use --poses track)", ds.missing_poses()),
                ));
            }
            frames.iter().map(|&i| ds.pose(i).map(|p| p.expect("has poses"))).collect::<Result<Vec<_>>>()?
        }
        FusePoses::Track => {
            let tr = matchfuse::tracking::track_sequence(&ds, &frames, &pipeline.tracking, params)?;
            let given = if ds.has_poses() {
                frames.iter().map(|&i| ds.pose(i)).collect::<Result<Vec<_>>>()?
            } else {
                Vec::new()
            };
            drift = matchfuse::tracking::drift_vs_given(&tr.poses, &given);
            let vs = match drift {
                Some((mean, max)) => {
                    format!("; vs given poses: mean {:.2} cm, max {:.2} cm", 100.0 * mean, 100.0 * max)
                }
                None => String::new(),
            };
            eprintln!("tracking: {} of {} frames tracked, {} failed{vs}", tr.tracked(), frames.len(), tr.failed.len());
            tr.poses
        }
    };
    if let Some(n) = o.chunks {
        return run_chunked(&ds, &frames, &poses, params, n, o);
    }
    let pb = matchfuse::util::progress_bar(frames.len() as u64, "fuse");
    let (vol, stats) = fuse_frames(&ds, &frames, &poses, params, Some(&pb))?;
    pb.finish_and_clear();
    let t = Instant::now();
    let mesh = marching_cubes::extract_checked(&vol)?;
    let mc_seconds = t.elapsed().as_secs_f64();
    if mesh.triangles.is_empty() {
        return Err(Error::input(
            input,
            format!(
                "the fused mesh of frames {a}..{b} is empty: no frame has valid depth in {}..{} m (ingest.depth_min_m, depth_max_m) where its pose puts it; nothing written",
                pipeline.ingest.depth_min_m, pipeline.ingest.depth_max_m
            ),
        ));
    }
    write_mesh_file(&o.out, &mesh)?;
    let preview = o.out.with_extension("preview.png");
    write_preview(&preview, &vol, &mesh, up_from_poses(&poses))?;
    if o.poses == FusePoses::Track {
        // The tracked trajectory beside the mesh, block headers naming dataset frames.
        let log_path = o.out.with_extension("log");
        write_frame_log(&log_path, &frames, &poses, ds.len())?;
        eprintln!("tracked trajectory -> {}", log_path.display());
    }
    if o.json {
        let v = serde_json::json!({
            "frames": stats.frames, "voxel_size_m": tsdf.voxel_size_m, "truncation_m": tsdf.truncation_m,
            "integrate_ms_median": stats.integrate_ms_median, "integrate_ms_mean": stats.integrate_ms_mean,
            "frames_per_second": stats.frames_per_second, "marching_cubes_seconds": mc_seconds,
            "blocks": stats.blocks, "memory_mb": stats.memory_mb, "vertices": mesh.vertices.len(), "triangles": mesh.triangles.len(),
            "mesh": o.out.display().to_string(), "preview": preview.display().to_string(),
            "tracking_vs_given_mean_m": drift.map(|d| d.0), "tracking_vs_given_max_m": drift.map(|d| d.1),
        });
        println!("{v}");
    } else {
        println!(
            "fused {} frames at {:.1} frames/s (median {:.1} ms/frame, voxel {} m, trunc {} m; {} blocks, {:.0} MiB); marching cubes {:.2} s: {} vertices, {} triangles -> {} (preview {})",
            stats.frames, stats.frames_per_second, stats.integrate_ms_median, tsdf.voxel_size_m, tsdf.truncation_m, stats.blocks, stats.memory_mb, mc_seconds,
            mesh.vertices.len(), mesh.triangles.len(), o.out.display(), preview.display()
        );
    }
    Ok(())
}

/// `--chunks N`: the mesh of `fusion::fuse_chunked` (no preview: there is no one volume to raycast).
fn run_chunked(
    ds: &Dataset,
    frames: &[usize],
    poses: &[matchfuse::geometry::Pose],
    params: TsdfParams,
    n: usize,
    o: &FuseOptions,
) -> Result<()> {
    let t = Instant::now();
    let (mesh, stats) = matchfuse::fusion::fuse_chunked(ds, frames, poses, params, n)?;
    let seconds = t.elapsed().as_secs_f64();
    if mesh.triangles.is_empty() {
        return Err(Error::input(
            &ds.root,
            "the fused mesh is empty: no frame has valid depth where its pose puts it; nothing written",
        ));
    }
    write_mesh_file(&o.out, &mesh)?;
    if o.json {
        let v = serde_json::json!({
            "frames": frames.len(), "chunks": stats, "seconds": seconds,
            "vertices": mesh.vertices.len(), "triangles": mesh.triangles.len(), "mesh": o.out.display().to_string(),
        });
        println!("{v}");
    } else {
        println!(
            "fused {} frames in {} chunks ({:?} blocks, {:?} frames each; largest volume {:.0} MiB, the scene {} blocks) in {:.1} s: {} vertices, {} triangles -> {}",
            frames.len(), stats.chunks, stats.blocks, stats.frames, stats.peak_volume_mb, stats.scene_blocks, seconds,
            mesh.vertices.len(), mesh.triangles.len(), o.out.display()
        );
    }
    Ok(())
}
