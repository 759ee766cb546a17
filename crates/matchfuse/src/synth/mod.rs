//! `matchfuse synth`: realistic synthetic SUN3D-style RGB-D sequences with
//! exact ground truth, written in the 3DMatch RGB-D layout
//! (`camera-intrinsics.txt`, `seq-01/frame-XXXXXX.{color,depth}.png|pose.txt`)
//! plus `gt_mesh.ply` (world frame), `gt_trajectory.log` and `synth.json`.
//! Same spec and seed → same bytes; frames render in parallel.

pub mod building;
pub mod noise;
pub mod render;
pub mod room;
pub mod shapes;
pub mod texture;
pub mod trajectory;

use crate::config::scene::{NoiseKind, SynthSpec};
use crate::datasets::writer::{depth_to_mm, sequence_dir, write_frame, write_intrinsics};
use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Pose};
use crate::io::ply::{write_mesh, Mesh, PlyFormat};
use crate::io::trajectory::{trajectory_to_log, write_log};
use crate::util::atomic::{write_bytes, write_dir, write_file};
use crate::util::rng::Rng;
use indicatif::ParallelProgressIterator;
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// A synthetic scene ready to render: room, camera path, intrinsics.
pub struct SynthScene {
    pub spec: SynthSpec,
    pub room: room::Room,
    pub intrinsics: Intrinsics,
    /// `world_from_camera` per frame.
    pub poses: Vec<Pose>,
}

/// One frame's outputs.
pub struct SynthFrame {
    pub exact_depth_m: Vec<f32>,
    pub depth_m: Vec<f32>,
    pub color: Vec<u8>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SynthReport {
    pub frames: usize,
    pub triangles: usize,
    pub furniture: Vec<&'static str>,
    pub seconds: f64,
    pub frames_per_second: f64,
    pub render_ms_per_frame_one_core: f64,
}

impl SynthScene {
    pub fn new(spec: &SynthSpec) -> Self {
        let c = &spec.camera;
        let intrinsics = Intrinsics { width: c.width, height: c.height, fx: c.fx, fy: c.fy, cx: c.cx, cy: c.cy };
        let (room, poses) = match &spec.building {
            Some(b) => building::generate(spec, b),
            None => {
                let room = room::generate(&spec.room, &spec.trajectory, spec.seed);
                let centre = (room.width / 2.0, room.length / 2.0);
                let poses = trajectory::generate(&spec.trajectory, centre, room.loop_axes, spec.frames, spec.seed);
                (room, poses)
            }
        };
        SynthScene { spec: spec.clone(), room, intrinsics, poses }
    }

    /// Render frame `i`: exact depth, noisy depth (per `noise`), colour.
    pub fn render_frame(&self, renderer: &render::Renderer, i: usize) -> SynthFrame {
        let view = renderer.render(&self.intrinsics, &self.poses[i]);
        let range = (self.spec.camera.depth_min_m, self.spec.camera.depth_max_m);
        let mut rng = Rng::substream(self.spec.seed, 1 + i as u64);
        let mut color = view.color;
        let depth_m = match self.spec.noise {
            NoiseKind::None => noise::clip_range(&view.depth_m, range),
            NoiseKind::Kinect => {
                let d = noise::kinect(&view.depth_m, &view.cos_incidence, &self.intrinsics, range, &mut rng);
                noise::color_noise(&mut color, 2.0, &mut rng);
                d
            }
        };
        SynthFrame { exact_depth_m: view.depth_m, depth_m, color }
    }

    /// The scene surface as a coloured mesh in the world frame.
    pub fn gt_mesh(&self) -> Mesh {
        let m = &self.room.mesh;
        let vertices = m.vertices.iter().map(|v| [v.x as f32, v.y as f32, v.z as f32]).collect();
        // Colour each vertex by the albedo of the first triangle using it.
        let mut colors = vec![[128u8; 3]; m.vertices.len()];
        for (t, tri) in m.triangles.iter().enumerate() {
            let mat = &self.room.materials[m.material[t] as usize];
            for &vi in tri {
                let a = mat.albedo(&m.vertices[vi as usize]);
                colors[vi as usize] = [(a[0] * 255.0) as u8, (a[1] * 255.0) as u8, (a[2] * 255.0) as u8];
            }
        }
        Mesh { vertices, colors, normals: Vec::new(), triangles: m.triangles.clone() }
    }
}

/// Write the whole sequence to `dir` (atomically: a temp folder renamed at the end).
pub fn synthesize(spec: &SynthSpec, dir: &Path) -> Result<SynthReport> {
    let start = Instant::now();
    let scene = SynthScene::new(spec);
    // Rooms of a building beyond the sensor's range are not drawn (their depth would be dropped).
    let renderer = render::Renderer::with_cull(&scene.room, spec.camera.depth_max_m);
    let k = scene.intrinsics;
    let report = write_dir(dir, |tmp| {
        write_intrinsics(tmp, &k)?;
        let seq = sequence_dir(tmp, 1);
        std::fs::create_dir_all(&seq).map_err(|e| Error::io(&seq, e))?;
        let pb = crate::util::progress_bar(spec.frames as u64, "synth");
        let render_ns = std::sync::atomic::AtomicU64::new(0);
        (0..spec.frames).into_par_iter().progress_with(pb.clone()).try_for_each(|i| -> Result<()> {
            let t = Instant::now();
            let f = scene.render_frame(&renderer, i);
            render_ns.fetch_add(t.elapsed().as_nanos() as u64, std::sync::atomic::Ordering::Relaxed);
            write_frame(&seq, i, &k, &depth_to_mm(&f.depth_m), &f.color, Some(&scene.poses[i]))
        })?;
        pb.finish_and_clear();
        let gt = scene.gt_mesh();
        write_file(&tmp.join("gt_mesh.ply"), |w| {
            write_mesh(w, &gt, PlyFormat::BinaryLittleEndian).map_err(|e| Error::io(tmp.join("gt_mesh.ply"), e))
        })?;
        write_file(&tmp.join("gt_trajectory.log"), |w| {
            write_log(w, &trajectory_to_log(&scene.poses)).map_err(|e| Error::io(tmp.join("gt_trajectory.log"), e))
        })?;
        let secs = start.elapsed().as_secs_f64();
        let report = SynthReport {
            frames: spec.frames,
            triangles: scene.room.mesh.triangles.len(),
            furniture: scene.room.furniture.clone(),
            seconds: secs,
            frames_per_second: spec.frames as f64 / secs,
            render_ms_per_frame_one_core: render_ns.load(std::sync::atomic::Ordering::Relaxed) as f64
                / 1e6
                / spec.frames as f64,
        };
        let meta = serde_json::json!({ "generator": concat!("matchfuse ", env!("CARGO_PKG_VERSION")), "spec": spec });
        write_bytes(&tmp.join("synth.json"), serde_json::to_string_pretty(&meta).expect("json").as_bytes())?;
        Ok(report)
    })?;
    Ok(report)
}

/// Synthesise `spec` into `dir` unless it is already there; the report when
/// this call wrote it (`None` when it was already there).
pub fn ensure(spec: &SynthSpec, dir: &Path) -> Result<Option<SynthReport>> {
    crate::util::atomic::sweep_stale(dir, 2);
    if let Some(parent) = dir.parent() {
        crate::util::atomic::sweep_stale(parent, 0);
    }
    if is_synthesized(spec, dir) {
        return Ok(None);
    }
    synthesize(spec, dir).map(Some)
}

/// Whether `dir` already holds a complete sequence for `spec`.
pub fn is_synthesized(spec: &SynthSpec, dir: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(dir.join("synth.json")) else { return false };
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else { return false };
    v.get("spec") == serde_json::to_value(spec).ok().as_ref()
}
