//! Features of fragments: per fragment, geometric keypoints with their
//! descriptors (3DMatch by default) and SIFT features of its keyframes
//! lifted to 3-D, both in fragment coordinates, each with a measurement σ.
//! Written as one small binary file per fragment and modality
//! (`features/geometry_K.bin`, `features/colour_K.bin`), so fragments are
//! independent keys (a shard can compute any subset).
//!
//! Cost: geometry O(keypoints · ConvNet) per fragment (≈ 0.4 ms per patch
//! with the shipped model on 2 cores, its construction and forward: 2.1 s
//! for 5 000 keypoints of a dense real fragment, `matchfuse bench
//! describe`); colour O(keyframes · SIFT) (≈ 40 ms of SIFT per 640×480
//! keyframe, `tools/bench_sift`, plus reading and lifting the frame).

use crate::ba::depth_sigma;
use crate::config::pipeline::{ColourConfig, FeaturesConfig, IngestConfig, PipelineConfig};
use crate::config::Scene;
use crate::datasets::Dataset;
use crate::error::{Error, Result};
use crate::fragments::FragmentSet;
use crate::nn::Network;
use crate::registration::pair::{describe, sample_keypoints};
use crate::sift::{detect_and_describe, lift, Plane, SiftParams};
use crate::util::atomic::write_bytes;
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Points (fragment coordinates), their σ, the frame each came from (colour; 0 for geometry) and descriptors.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FragmentFeatures {
    pub points: Vec<[f32; 3]>,
    pub sigma: Vec<f32>,
    pub frames: Vec<u32>,
    pub dim: usize,
    pub descriptors: Vec<f32>,
}

const MAGIC: &[u8; 8] = b"MFFEAT1\n";

impl FragmentFeatures {
    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    pub fn point(&self, i: usize) -> Vector3<f64> {
        let p = self.points[i];
        Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    }
    pub fn descriptor(&self, i: usize) -> &[f32] {
        &self.descriptors[i * self.dim..(i + 1) * self.dim]
    }

    /// Little-endian: magic, u32 count, u32 dim, count×3 f32 points,
    /// count f32 σ, count u32 frames, count×dim f32 descriptors.
    pub fn to_bytes(&self) -> Vec<u8> {
        let n = self.len();
        let mut b = Vec::with_capacity(16 + n * (20 + 4 * self.dim));
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&(n as u32).to_le_bytes());
        b.extend_from_slice(&(self.dim as u32).to_le_bytes());
        for p in &self.points {
            for v in p {
                b.extend_from_slice(&v.to_le_bytes());
            }
        }
        for v in &self.sigma {
            b.extend_from_slice(&v.to_le_bytes());
        }
        for v in &self.frames {
            b.extend_from_slice(&v.to_le_bytes());
        }
        for v in &self.descriptors {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b
    }

    pub fn from_bytes(b: &[u8], path: &Path) -> Result<Self> {
        let bad = |what: &str| Error::input(path, format!("not a matchfuse features file: {what}"));
        if b.len() < 16 || &b[..8] != MAGIC {
            return Err(bad("bad magic"));
        }
        let n = u32::from_le_bytes(b[8..12].try_into().unwrap()) as usize;
        let dim = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
        let expected = dim.checked_mul(4).and_then(|d| d.checked_add(20)).and_then(|r| r.checked_mul(n));
        if expected.and_then(|e| e.checked_add(16)) != Some(b.len()) {
            return Err(bad(&format!("{} bytes for {n} features of {dim} dimensions", b.len())));
        }
        let f32s = |off: usize, count: usize| -> Vec<f32> {
            b[off..off + 4 * count].chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()
        };
        let pts = f32s(16, 3 * n);
        let sigma = f32s(16 + 12 * n, n);
        let frames: Vec<u32> =
            b[16 + 16 * n..16 + 20 * n].chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect();
        let descriptors = f32s(16 + 20 * n, n * dim);
        Ok(FragmentFeatures {
            points: pts.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            sigma,
            frames,
            dim,
            descriptors,
        })
    }
}

/// The features section of report.json: what each modality computed.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct FeaturesSection {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub geometry: Option<GeometryFeaturesSummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub colour: Option<ColourFeaturesSummary>,
}

/// Geometric features: the descriptor, keypoints a fragment, seconds a fragment.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GeometryFeaturesSummary {
    pub descriptor: crate::descriptor::Method,
    pub keypoints: usize,
    pub seconds_per_fragment: Vec<f64>,
}

/// Colour features: how many a fragment, seconds a fragment.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ColourFeaturesSummary {
    pub features_per_fragment: Vec<usize>,
    pub seconds_per_fragment: Vec<f64>,
}

/// `geometry_K.bin` of a features folder.
pub fn geometry_path(dir: &Path, k: usize) -> PathBuf {
    dir.join(format!("geometry_{k}.bin"))
}
/// `colour_K.bin` of a features folder.
pub fn colour_path(dir: &Path, k: usize) -> PathBuf {
    dir.join(format!("colour_{k}.bin"))
}

pub fn read(path: &Path) -> Result<FragmentFeatures> {
    let b = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    FragmentFeatures::from_bytes(&b, path)
}

/// Median distance from each point to its nearest other point (a sample of up to 2000).
pub fn spacing(points: &[Vector3<f64>]) -> f64 {
    if points.len() < 2 {
        return 0.0;
    }
    let pts: Vec<[f32; 3]> = points.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
    let tree: kiddo::ImmutableKdTree<f32, 3> = kiddo::ImmutableKdTree::new_from_slice(&pts).expect("finite");
    crate::descriptor::handcrafted::spacing_of(&tree, &pts, 2000)
}

/// Geometric features of fragment `k`: random keypoints on its cloud, the
/// configured descriptor; σ combines the depth noise at the keypoint's
/// distance from the fragment's first camera and half the keypoint spacing
/// (two matched keypoints are independent samples of nearby surface).
pub fn geometry(
    f: &FeaturesConfig,
    fragments: &FragmentSet,
    k: usize,
    net: &Network,
    orientation: &nalgebra::UnitQuaternion<f64>,
) -> Result<(FragmentFeatures, f64)> {
    let t0 = Instant::now();
    let cloud = fragments.read_cloud(k)?;
    let method = f.descriptor;
    let kps = sample_keypoints(&cloud, f.keypoints, f.seed ^ (k as u64).wrapping_mul(0x9e37_79b9));
    let half_spacing = 0.5 * spacing(&kps);
    // Describe in the common orientation (the first fragment's camera axes
    // through the odometry), so patches of different fragments are aligned
    // up to drift, not up to the camera's heading.
    let r = orientation.to_rotation_matrix();
    let rf = r.cast::<f32>();
    let rotated: Vec<[f32; 3]> = cloud.iter().map(|p| (rf * Vector3::from(*p)).into()).collect();
    let rk: Vec<Vector3<f64>> = kps.iter().map(|p| r * p).collect();
    let mut feats = describe(&rotated, rk, method, net);
    feats.keypoints = kps;
    let out = FragmentFeatures {
        sigma: feats
            .keypoints
            .iter()
            .map(|p| (depth_sigma(p.norm()).powi(2) + half_spacing * half_spacing).sqrt() as f32)
            .collect(),
        points: feats.keypoints.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(),
        frames: vec![0; feats.keypoints.len()],
        dim: feats.dim,
        descriptors: feats.descriptors,
    };
    Ok((out, t0.elapsed().as_secs_f64()))
}

pub fn sift_params(c: &ColourConfig) -> SiftParams {
    SiftParams {
        max_features: c.max_features,
        contrast_threshold: c.contrast_threshold,
        edge_threshold: c.edge_threshold,
        upsample: c.upsample,
        ..Default::default()
    }
}

/// What colour features read of the pipeline config, and all they read
/// (the colour features' key hashes it whole).
#[derive(Debug, Clone, Serialize)]
pub struct ColourInput {
    pub colour: ColourConfig,
    /// The depth range a keypoint's depth must fall in.
    pub ingest: IngestConfig,
}

impl ColourInput {
    pub fn of(p: &PipelineConfig) -> Self {
        Self { colour: p.colour.clone(), ingest: p.ingest.clone() }
    }
}

/// Colour features of fragment `k`: SIFT on every `keyframe_every`-th frame,
/// lifted with depth and moved into fragment coordinates with the frame's
/// pose from `fragment_K.log`. σ: depth noise plus one pixel laterally.
pub fn colour(cfg: &ColourInput, ds: &Dataset, fragments: &FragmentSet, k: usize) -> Result<(FragmentFeatures, f64)> {
    let t0 = Instant::now();
    let c = &cfg.colour;
    let (frames, poses) = fragments.read_frames(k)?;
    let params = sift_params(c);
    let mut out = FragmentFeatures { dim: crate::sift::DESCRIPTOR_DIM, ..Default::default() };
    let range = (cfg.ingest.depth_min_m as f32, cfg.ingest.depth_max_m as f32);
    for (n, (&frame_index, pose)) in frames.iter().zip(&poses).enumerate() {
        if n % c.keyframe_every != 0 {
            continue;
        }
        let frame = ds.read_frame(frame_index)?;
        if frame.color.is_empty() {
            continue;
        }
        let img = Plane::from_rgb(frame.width as usize, frame.height as usize, &frame.color);
        let f = detect_and_describe(&img, &params);
        let lifted = lift(&f.keypoints, &frame.depth_m, &ds.intrinsics, range, c.depth_edge_fraction as f32);
        for (i, p) in lifted.iter().enumerate() {
            let Some(p) = p else { continue };
            let q = pose * Point3::from(*p);
            let lateral = p.z / ds.intrinsics.fx;
            out.points.push([q.x as f32, q.y as f32, q.z as f32]);
            out.sigma.push((depth_sigma(p.z).powi(2) + lateral * lateral).sqrt() as f32);
            out.frames.push(frame_index as u32);
            out.descriptors.extend_from_slice(&f.descriptors[i * out.dim..(i + 1) * out.dim]);
        }
    }
    Ok((out, t0.elapsed().as_secs_f64()))
}

pub fn write(path: &Path, f: &FragmentFeatures) -> Result<()> {
    write_bytes(path, &f.to_bytes())
}

/// The descriptor network a scene asks for: `features.weights` (relative to
/// the pipeline file), or the shipped model.
pub fn load_network(scene: &Scene) -> Result<crate::nn::Network> {
    let w = &scene.pipeline.features.weights;
    if w.is_empty() {
        crate::nn::shipped()
    } else {
        let base = scene.pipeline_file.parent().map(Path::to_path_buf).unwrap_or_default();
        crate::nn::weights::load(&base.join(w))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn features_round_trip_and_reject_truncation() {
        let f = FragmentFeatures {
            points: vec![[1.0, 2.0, 3.0], [-1.0, 0.5, 2.0]],
            sigma: vec![0.01, 0.02],
            frames: vec![3, 7],
            dim: 4,
            descriptors: (0..8).map(|i| i as f32 * 0.5).collect(),
        };
        let b = f.to_bytes();
        assert_eq!(FragmentFeatures::from_bytes(&b, Path::new("x.bin")).unwrap(), f);
        let e = FragmentFeatures::from_bytes(&b[..b.len() - 4], Path::new("x.bin")).unwrap_err();
        assert!(e.to_string().contains("x.bin"), "{e}");
    }
}
