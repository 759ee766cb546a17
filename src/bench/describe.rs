//! `matchfuse bench describe CLOUD`: where describing a fragment's
//! keypoints with the 3DMatch network goes — the input density
//! normalisation, the point index, the local frames, the patches
//! (rasterisation and distance transform) and the network's forward pass —
//! each phase timed over all keypoints with every thread, and the same
//! descriptors as `registration::pair::describe`. With `--downsample V`
//! the cloud's own voxel downsample (its grid shifted by half a voxel, as
//! an independent capture's would be) is described too, with keypoints
//! drawn independently, and the two are matched: the inlier ratio of their
//! mutual matches within `FMR_DISTANCE_M` says whether a dense fragment and
//! its downsample give the same descriptors.

use matchfuse::descriptor::lrf::{FrameIndex, PatchFrame};
use matchfuse::descriptor::metric::{mutual_inlier_ratio, FMR_DISTANCE_M};
use matchfuse::descriptor::sample_keypoints;
use matchfuse::descriptor::tdf::{with_scratch, Occupancy, PATCH_VOXELS};
use matchfuse::nn::Network;
use nalgebra::Vector3;
use rayon::prelude::*;
use std::time::Instant;

/// Seconds per phase of describing one cloud's keypoints.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct DescribeProfile {
    pub points: usize,
    /// Points after the model's density normalisation.
    pub normalised_points: usize,
    pub keypoints: usize,
    pub normalise_s: f64,
    pub index_s: f64,
    /// Local reference frames (0 for camera-aligned models).
    pub frames_s: f64,
    /// Rasterisation and exact distance transform of every patch.
    pub patches_s: f64,
    pub forward_s: f64,
    /// The phases' sum (each phase over all keypoints before the next).
    pub total_s: f64,
    /// `registration::pair::describe` on the same keypoints, what every
    /// command runs: each thread builds a patch and forwards it before the
    /// next (one patch in cache, no 5 000-patch buffer).
    pub describe_s: f64,
}

/// Describe `keypoints` of `cloud` phase by phase, then time
/// `registration::pair::describe` on them; the descriptors are the same.
pub fn profile(cloud: &[[f32; 3]], keypoints: &[Vector3<f64>], net: &Network) -> (DescribeProfile, Vec<f32>) {
    let t0 = Instant::now();
    let pts = net.patch.normalise(cloud);
    let normalise_s = t0.elapsed().as_secs_f64();
    let mut patches = vec![0f32; keypoints.len() * PATCH_VOXELS];
    let (index_s, frames_s, patches_s) = match net.frame {
        PatchFrame::Camera => {
            let t = Instant::now();
            let occ = Occupancy::from_points(&pts, net.patch.voxel_m);
            let index_s = t.elapsed().as_secs_f64();
            let t = Instant::now();
            patches.par_chunks_mut(PATCH_VOXELS).zip(keypoints).for_each(|(p, k)| with_scratch(|s| occ.patch(k, s, p)));
            (index_s, 0.0, t.elapsed().as_secs_f64())
        }
        PatchFrame::Local => {
            let t = Instant::now();
            let idx = FrameIndex::new(&pts, net.patch.voxel_m);
            let index_s = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let frames: Vec<_> =
                keypoints.par_iter().map_init(Vec::new, |s, k| idx.frame(k, &Vector3::zeros(), s).rotation).collect();
            let frames_s = t.elapsed().as_secs_f64();
            let t = Instant::now();
            patches
                .par_chunks_mut(PATCH_VOXELS)
                .zip(keypoints.par_iter().zip(&frames))
                .for_each(|(p, (k, r))| with_scratch(|s| idx.patch(k, r, s, p)));
            (index_s, frames_s, t.elapsed().as_secs_f64())
        }
    };
    let t = Instant::now();
    let desc = net.describe(&patches);
    let forward_s = t.elapsed().as_secs_f64();
    let p = DescribeProfile {
        points: cloud.len(),
        normalised_points: pts.len(),
        keypoints: keypoints.len(),
        normalise_s,
        index_s,
        frames_s,
        patches_s,
        forward_s,
        total_s: t0.elapsed().as_secs_f64(),
        describe_s: {
            let t = Instant::now();
            let f = matchfuse::registration::pair::describe(
                cloud,
                keypoints.to_vec(),
                matchfuse::descriptor::Method::ThreeDMatch,
                net,
            );
            debug_assert_eq!(f.descriptors, desc);
            t.elapsed().as_secs_f64()
        },
    };
    (p, desc)
}

/// How a cloud's descriptors and those of its own downsample agree.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DensityCheck {
    pub voxel_m: f64,
    pub downsampled_points: usize,
    pub mutual_matches: usize,
    /// Share of the mutual matches within `FMR_DISTANCE_M` of each other.
    pub inlier_ratio: f64,
    /// The inlier ratio reaches the feature-match threshold (5 %).
    pub feature_match: bool,
}

/// `cloud` voxel-downsampled at `voxel` on a grid offset by half a voxel
/// (one centroid per cell).
pub fn shifted_downsample(cloud: &[[f32; 3]], voxel: f64) -> Vec<[f32; 3]> {
    let h = (0.5 * voxel) as f32;
    let moved: Vec<[f32; 3]> = cloud.iter().map(|p| [p[0] + h, p[1] + h, p[2] + h]).collect();
    matchfuse::descriptor::handcrafted::voxel_downsample(&moved, voxel)
        .iter()
        .map(|p| [p.x as f32 - h, p.y as f32 - h, p.z as f32 - h])
        .collect()
}

/// Describe `count` independent keypoints of `cloud` and of its shifted
/// downsample at `voxel` and match them (the cloud's camera at the origin).
pub fn density_check(cloud: &[[f32; 3]], voxel: f64, count: usize, seed: u64, net: &Network) -> DensityCheck {
    let down = shifted_downsample(cloud, voxel);
    let ka = sample_keypoints(cloud, count, seed);
    let kb = sample_keypoints(&down, count, seed ^ 0x5eed);
    let describe = |c: &[[f32; 3]], k: &[Vector3<f64>]| {
        matchfuse::registration::pair::describe(c, k.to_vec(), matchfuse::descriptor::Method::ThreeDMatch, net)
            .descriptors
    };
    let (da, db) = (describe(cloud, &ka), describe(&down, &kb));
    let near = |i: usize, j: usize| (ka[i] - kb[j]).norm() <= FMR_DISTANCE_M;
    let (mutual_matches, inlier_ratio) = mutual_inlier_ratio(&da, &db, net.descriptor_dim(), near);
    DensityCheck {
        voxel_m: voxel,
        downsampled_points: down.len(),
        mutual_matches,
        inlier_ratio,
        feature_match: inlier_ratio >= matchfuse::descriptor::metric::FMR_INLIER_RATIO,
    }
}
