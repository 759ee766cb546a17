//! Scene files (`scenes/*.yaml`): what to reconstruct (a dataset folder or a
//! synthetic scene spec), camera override, frame range, output folder and the
//! pipeline config with per-scene overrides. Relative paths are relative to
//! the scene file's folder.

use super::validate::Checker;
use crate::datasets::Layout;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// A scene file as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// Scene name (default: the file stem).
    #[serde(default)]
    pub name: Option<String>,
    pub source: SourceSpec,
    /// Override the dataset's intrinsics (fx, fy, cx, cy in pixels).
    #[serde(default)]
    pub intrinsics: Option<IntrinsicsSpec>,
    #[serde(default)]
    pub frames: FrameRange,
    /// Output folder (default `out/<name>` in the current directory).
    #[serde(default)]
    pub output: Option<PathBuf>,
    /// Pipeline config file (default: the built-in `configs/default.yaml`).
    #[serde(default)]
    pub pipeline: Option<PathBuf>,
    /// Per-scene changes to the pipeline config, same shape as the file.
    #[serde(default)]
    pub overrides: Option<super::yaml::Value>,
}

/// Exactly one of `dataset:` or `synthetic:`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceSpec {
    #[serde(default)]
    pub dataset: Option<DatasetSpec>,
    #[serde(default)]
    pub synthetic: Option<SynthSpec>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetSpec {
    pub path: PathBuf,
    /// Auto-detected when omitted.
    #[serde(default)]
    pub layout: Option<Layout>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsSpec {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrameRange {
    /// First frame (0-based). Default 0.
    pub start: usize,
    /// One past the last frame; default: all.
    pub end: Option<usize>,
    /// Take every `stride`-th frame. Default 1.
    pub stride: usize,
}

impl Default for FrameRange {
    fn default() -> Self {
        FrameRange { start: 0, end: None, stride: 1 }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NoiseKind {
    /// Exact ray-cast depth.
    None,
    /// Kinect-style noise (REFERENCE.md): pixel jitter, disparity noise with
    /// 1/8 px quantisation, dropouts at grazing angles and depth edges.
    Kinect,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Surface {
    /// Procedural texture rich in blobs and edges (good for SIFT).
    Textured,
    /// Plain albedo with only shading (colour features fail here).
    Textureless,
}

/// A synthetic SUN3D-style sequence, fully determined by its fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynthSpec {
    pub seed: u64,
    /// Number of frames. Default 300.
    #[serde(default = "default_frames")]
    pub frames: usize,
    #[serde(default)]
    pub camera: CameraSpec,
    #[serde(default = "default_noise")]
    pub noise: NoiseKind,
    #[serde(default)]
    pub room: RoomSpec,
    #[serde(default)]
    pub trajectory: TrajectorySpec,
    /// A building of rooms of `room`'s size in a row, walked through and
    /// back (instead of one room and a loop in it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub building: Option<BuildingSpec>,
    /// Where the sequence is written (default `<output>/sequence`).
    #[serde(default)]
    pub out: Option<PathBuf>,
}

fn default_frames() -> usize {
    300
}
fn default_noise() -> NoiseKind {
    NoiseKind::Kinect
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraSpec {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Valid depth range of the simulated sensor (metres).
    pub depth_min_m: f64,
    pub depth_max_m: f64,
}

impl Default for CameraSpec {
    fn default() -> Self {
        CameraSpec {
            width: 640,
            height: 480,
            fx: 525.0,
            fy: 525.0,
            cx: 319.5,
            cy: 239.5,
            depth_min_m: 0.4,
            depth_max_m: 6.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoomSpec {
    pub width_m: f64,
    pub length_m: f64,
    pub height_m: f64,
    /// Furniture pieces: a number drawn from [min, max].
    pub furniture_min: usize,
    pub furniture_max: usize,
    /// Small objects placed on tables and shelves.
    pub clutter: bool,
    pub door: bool,
    pub window: bool,
    pub walls: Surface,
    pub floor: Surface,
    pub furniture: Surface,
}

impl Default for RoomSpec {
    fn default() -> Self {
        RoomSpec {
            width_m: 5.0,
            length_m: 4.0,
            height_m: 2.7,
            furniture_min: 8,
            furniture_max: 14,
            clutter: true,
            door: true,
            window: true,
            walls: Surface::Textured,
            floor: Surface::Textured,
            furniture: Surface::Textured,
        }
    }
}

/// A multi-room building whose size follows the sequence's length.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BuildingSpec {
    /// Frames per room: the building has `frames / frames_per_room` rooms (at least 1).
    pub frames_per_room: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectorySpec {
    /// Laps around the room over the whole sequence (> 1 revisits places).
    pub loops: f64,
    /// Camera height above the floor (metres).
    pub height_m: f64,
    /// Fraction of the room's half-extent the loop spans (0..1).
    pub radius_fraction: f64,
    /// Amplitude of the look-around yaw swing (degrees).
    pub look_around_deg: f64,
    /// Mean pitch (negative looks down), degrees.
    pub pitch_deg: f64,
}

impl Default for TrajectorySpec {
    fn default() -> Self {
        TrajectorySpec { loops: 1.0, height_m: 1.5, radius_fraction: 0.35, look_around_deg: 15.0, pitch_deg: -15.0 }
    }
}

impl SynthSpec {
    pub fn check(&self, c: &mut Checker) {
        // 100 000 frames of 640×480 are about 90 GB of PNGs.
        c.in_range("frames", self.frames, 2, 100_000);
        c.section("camera", |c| {
            let k = &self.camera;
            c.in_range("width", k.width, 16, 4096);
            c.in_range("height", k.height, 16, 4096);
            c.positive("fx", k.fx);
            c.positive("fy", k.fy);
            c.rule(
                k.cx >= 0.0 && k.cx <= k.width as f64,
                "cx",
                k.cx,
                format!("must be in [0, camera.width = {}]", k.width),
            );
            c.rule(
                k.cy >= 0.0 && k.cy <= k.height as f64,
                "cy",
                k.cy,
                format!("must be in [0, camera.height = {}]", k.height),
            );
            c.positive("depth_min_m", k.depth_min_m);
            c.below("depth_min_m", k.depth_min_m, "depth_max_m", k.depth_max_m);
            c.rule(k.depth_max_m <= 65.0, "depth_max_m", k.depth_max_m, "must be <= 65 (uint16 millimetres)");
        });
        c.section("room", |c| {
            let r = &self.room;
            c.in_range("width_m", r.width_m, 2.5, 30.0);
            c.in_range("length_m", r.length_m, 2.5, 30.0);
            c.in_range("height_m", r.height_m, 2.0, 10.0);
            c.in_range("furniture_max", r.furniture_max, 0, 40);
            c.rule(
                r.furniture_min <= r.furniture_max,
                "furniture_min",
                r.furniture_min,
                format!("must be <= room.furniture_max ({})", r.furniture_max),
            );
        });
        c.section("trajectory", |c| {
            let t = &self.trajectory;
            c.rule(t.loops > 0.0 && t.loops <= 20.0, "loops", t.loops, "must be in (0, 20]");
            c.rule(
                t.height_m > 0.2 && t.height_m < self.room.height_m - 0.2,
                "height_m",
                t.height_m,
                format!("must be in (0.2, room.height_m - 0.2 = {:.2})", self.room.height_m - 0.2),
            );
            c.rule(
                t.radius_fraction > 0.0 && t.radius_fraction < 0.8,
                "radius_fraction",
                t.radius_fraction,
                "must be in (0, 0.8)",
            );
            c.in_range("look_around_deg", t.look_around_deg, 0.0, 90.0);
            c.in_range("pitch_deg", t.pitch_deg, -60.0, 60.0);
        });
        if let Some(b) = &self.building {
            c.section("building", |c| {
                c.in_range("frames_per_room", b.frames_per_room, 50, 100_000);
                // Material indices are 16-bit: a few hundred rooms at most.
                c.rule(
                    self.frames / b.frames_per_room.max(1) <= 400,
                    "frames_per_room",
                    b.frames_per_room,
                    format!("must be >= frames / 400 = {} (at most 400 rooms)", self.frames.div_ceil(400)),
                );
            });
        }
    }
}

impl SceneFile {
    /// Rules on the scene itself (the pipeline has its own).
    pub fn check(&self, c: &mut Checker) {
        if let Some(n) = &self.name {
            c.rule(
                !n.trim().is_empty() && !n.contains(['/', '\\']),
                "name",
                format!("{n:?}"),
                "must be non-empty without path separators",
            );
        }
        match (&self.source.dataset, &self.source.synthetic) {
            (None, Some(s)) => c.section("source.synthetic", |c| s.check(c)),
            (Some(d), None) => {
                c.rule(!d.path.as_os_str().is_empty(), "source.dataset.path", "\"\"", "must name a dataset folder");
            }
            (Some(_), Some(_)) => {
                c.rule(false, "source", "dataset + synthetic", "must have exactly one of `dataset:` or `synthetic:`")
            }
            (None, None) => c.rule(false, "source", "{}", "must have exactly one of `dataset:` or `synthetic:`"),
        }
        if let Some(k) = &self.intrinsics {
            c.section("intrinsics", |c| {
                c.positive("fx", k.fx);
                c.positive("fy", k.fy);
                c.rule(k.cx >= 0.0, "cx", k.cx, "must be >= 0");
                c.rule(k.cy >= 0.0, "cy", k.cy, "must be >= 0");
            });
        }
        c.section("frames", |c| {
            let f = &self.frames;
            c.at_least("stride", f.stride, 1);
            if let Some(end) = f.end {
                c.rule(end > f.start, "end", end, format!("must be > frames.start ({})", f.start));
            }
        });
    }
}
