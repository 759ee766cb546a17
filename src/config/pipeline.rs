//! The pipeline config (`configs/*.yaml`): one section per stage, every field
//! documented with its default. Scenes pick a pipeline file and override
//! fields under `overrides:`. Later stages add their sections here.

use super::validate::Checker;
use serde::{Deserialize, Serialize};

/// The built-in pipeline config, used when a scene names none.
pub const DEFAULT_PIPELINE_YAML: &str = include_str!("../../configs/default.yaml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
#[derive(Default)]
pub struct PipelineConfig {
    pub ingest: IngestConfig,
    pub fragment: FragmentConfig,
    pub tsdf: TsdfConfig,
    pub tracking: TrackingConfig,
}

/// Frame-to-model tracking inside fragments (KinectFusion-style
/// point-to-plane ICP against the TSDF raycast, coarse to fine).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackingConfig {
    /// Gauss-Newton iterations per pyramid level, finest first; its length is the number of levels. Default [6, 10, 20] (the coarsest level needs many: at 1.2°/frame, 8 left 3 cm errors).
    pub iterations: Vec<usize>,
    /// Correspondences farther apart are rejected (metres, finest level; doubled per coarser level). Default 0.05.
    pub max_distance_m: f64,
    /// Correspondences whose normals differ more are rejected (degrees). Default 30.
    pub max_normal_angle_deg: f64,
    /// A frame fails when fewer of its valid pixels find a correspondence. Default 0.25.
    pub min_inlier_fraction: f64,
    /// A frame fails when it moves farther than this from the previous one (metres). Default 0.2.
    pub max_step_m: f64,
    /// ... or turns more than this (degrees). Default 20.
    pub max_step_deg: f64,
    /// Weight of the photometric residual (intensity in [0, 1] against metres); 0 = geometry only. Default 0.3:
    /// without it, ICP slides along walls with little relief (measured on test-01 frames 50–99: 18 cm drift).
    pub photometric_weight: f64,
    /// Coarsest pyramid level (0 = finest) that uses the photometric term. Default 2 (all three levels);
    /// close-range captures with auto-exposure do better with 1.
    pub photometric_from_level: usize,
}

impl Default for TrackingConfig {
    fn default() -> Self {
        TrackingConfig {
            iterations: vec![6, 10, 20],
            max_distance_m: 0.05,
            max_normal_angle_deg: 30.0,
            min_inlier_fraction: 0.25,
            max_step_m: 0.2,
            max_step_deg: 20.0,
            photometric_weight: 0.3,
            photometric_from_level: 2,
        }
    }
}

/// Depth ingestion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IngestConfig {
    /// Depth below this is treated as invalid (metres). Default 0.3.
    pub depth_min_m: f64,
    /// Depth above this is treated as invalid (metres; 3DMatch drops > 6 m). Default 6.0.
    pub depth_max_m: f64,
}

impl Default for IngestConfig {
    fn default() -> Self {
        IngestConfig { depth_min_m: 0.3, depth_max_m: 6.0 }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FragmentPoses {
    /// Track the camera inside each fragment (frame-to-model ICP).
    Track,
    /// Use the dataset's poses, as 3DMatch built its benchmark.
    Given,
}

/// Fragment construction (3DMatch: 50 frames per fragment).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FragmentConfig {
    /// Frames fused into one fragment. Default 50.
    pub frames: usize,
    /// Frames shared by consecutive fragments. Default 0.
    pub overlap: usize,
    /// `track` or `given`. Default `track`.
    pub poses: FragmentPoses,
}

impl Default for FragmentConfig {
    fn default() -> Self {
        FragmentConfig { frames: 50, overlap: 0, poses: FragmentPoses::Track }
    }
}

/// TSDF volume (3DMatch fragments: 6 mm voxels, 3 cm truncation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TsdfConfig {
    /// Voxel edge in metres. Default 0.006.
    pub voxel_size_m: f64,
    /// Truncation distance in metres; must exceed the voxel size. Default 0.03.
    pub truncation_m: f64,
    /// Cap on the running-average weight. Default 128.
    pub max_weight: f64,
    /// Memory the volume may use before the stage stops with an error (MiB). Default 4096.
    pub memory_budget_mb: usize,
}

impl Default for TsdfConfig {
    fn default() -> Self {
        TsdfConfig { voxel_size_m: 0.006, truncation_m: 0.03, max_weight: 128.0, memory_budget_mb: 4096 }
    }
}

impl PipelineConfig {
    pub fn check(&self, c: &mut Checker) {
        c.section("ingest", |c| {
            let i = &self.ingest;
            c.positive("depth_min_m", i.depth_min_m);
            c.positive("depth_max_m", i.depth_max_m);
            c.rule(
                i.depth_min_m < i.depth_max_m,
                "depth_min_m",
                i.depth_min_m,
                format!("must be < ingest.depth_max_m ({})", i.depth_max_m),
            );
        });
        c.section("fragment", |c| {
            let f = &self.fragment;
            c.at_least("frames", f.frames, 2);
            c.rule(f.overlap < f.frames, "overlap", f.overlap, format!("must be < fragment.frames ({})", f.frames));
        });
        c.section("tsdf", |c| {
            let t = &self.tsdf;
            c.positive("voxel_size_m", t.voxel_size_m);
            c.positive("truncation_m", t.truncation_m);
            c.rule(
                t.truncation_m > t.voxel_size_m,
                "truncation_m",
                t.truncation_m,
                format!("must be > tsdf.voxel_size_m ({})", t.voxel_size_m),
            );
            c.at_least("max_weight", t.max_weight, 1.0);
            c.at_least("memory_budget_mb", t.memory_budget_mb, 16);
        });
        c.section("tracking", |c| {
            let t = &self.tracking;
            c.rule(
                (1..=5).contains(&t.iterations.len()),
                "iterations",
                format!("{:?}", t.iterations),
                "must list 1 to 5 pyramid levels",
            );
            c.rule(
                t.iterations.iter().all(|&n| (1..=100).contains(&n)),
                "iterations",
                format!("{:?}", t.iterations),
                "each level needs 1 to 100 iterations",
            );
            c.positive("max_distance_m", t.max_distance_m);
            c.rule(
                t.max_normal_angle_deg > 0.0 && t.max_normal_angle_deg <= 90.0,
                "max_normal_angle_deg",
                t.max_normal_angle_deg,
                "must be in (0, 90]",
            );
            c.rule(
                t.min_inlier_fraction > 0.0 && t.min_inlier_fraction < 1.0,
                "min_inlier_fraction",
                t.min_inlier_fraction,
                "must be in (0, 1)",
            );
            c.positive("max_step_m", t.max_step_m);
            c.positive("max_step_deg", t.max_step_deg);
            c.rule(
                t.photometric_weight >= 0.0 && t.photometric_weight.is_finite(),
                "photometric_weight",
                t.photometric_weight,
                "must be >= 0",
            );
        });
    }
}
