//! The pipeline config (`configs/*.yaml`): one section per stage, every field
//! documented with its default. Scenes pick a pipeline file and override
//! fields under `overrides:`. Later stages add their sections here.

use super::validate::Checker;
use serde::{Deserialize, Serialize};

/// The built-in pipeline config, used when a scene names none.
pub const DEFAULT_PIPELINE_YAML: &str = include_str!("../../configs/default.yaml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelineConfig {
    pub ingest: IngestConfig,
    pub fragment: FragmentConfig,
    pub tsdf: TsdfConfig,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            ingest: IngestConfig::default(),
            fragment: FragmentConfig::default(),
            tsdf: TsdfConfig::default(),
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
    }
}
