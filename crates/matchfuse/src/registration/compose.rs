//! Registration composed from its parts, once for every caller: a fragment
//! read from a file (its cloud and its surface with cameras and sensor),
//! its keypoints and descriptors, the pair registered and verified, and —
//! when the truth is known — how far the estimate is from it. `matchfuse
//! register` prints a [`RegisterReport`]; the benchmarks use
//! [`FragmentCloud`] and [`FragmentCloud::features`] for every fragment of
//! a scene.

use super::pair::{describe, keypoints, pose_error, read_cloud, register, Features, KeypointSampling, PairResult};
use super::pair::{PoseError, RegisterParams, Surface};
use super::verify::{verify, Verdict, Verification};
use crate::descriptor::Method;
use crate::geometry::pose::Pose;
use crate::geometry::Intrinsics;
use crate::nn::Network;
use nalgebra::Isometry3;
use std::path::Path;
use std::time::Instant;

/// A fragment ready to register: its points and its surface.
pub struct FragmentCloud {
    pub cloud: Vec<[f32; 3]>,
    pub surface: Surface,
}

impl FragmentCloud {
    /// The cloud at `path` (at least 3 points) with the cameras of its
    /// `fragment_K.log` and its sensor (`camera`, else the `camera.txt`
    /// beside it, else `Intrinsics::KINECT_V1`).
    pub fn load(path: &Path, camera: Option<Intrinsics>) -> crate::Result<Self> {
        let cloud = read_cloud(path)?;
        let surface = Surface::of_file(&cloud, path, camera)?;
        Ok(FragmentCloud { cloud, surface })
    }

    /// A cloud in memory with its trajectory (fragment-from-camera poses) and sensor.
    pub fn with_cameras(cloud: Vec<[f32; 3]>, cameras: &[Pose], intrinsics: &Intrinsics) -> Self {
        let surface = Surface::with_cameras(&cloud, cameras, intrinsics);
        FragmentCloud { cloud, surface }
    }

    /// `count` keypoints (seeded) described by `method`.
    pub fn features(
        &self,
        count: usize,
        sampling: KeypointSampling,
        seed: u64,
        method: Method,
        net: &Network,
    ) -> Features {
        describe(&self.cloud, keypoints(&self.cloud, &self.surface, count, sampling, seed), method, net)
    }
}

/// How two fragments are registered.
#[derive(Debug, Clone, Copy)]
pub struct RegisterRequest {
    pub method: Method,
    pub keypoints: usize,
    pub sampling: KeypointSampling,
    /// A's keypoints use `seed`, B's `seed + 1`.
    pub seed: u64,
    pub camera: Option<Intrinsics>,
    pub params: RegisterParams,
}

/// The estimate against a known truth.
#[derive(Debug, Clone, Copy)]
pub struct TruthReport {
    pub error: PoseError,
    /// The verifier on the true alignment itself.
    pub verification: Verification,
}

/// One registered pair, ready to print.
#[derive(Debug, Clone)]
pub struct RegisterReport {
    pub method: Method,
    pub keypoints: usize,
    pub result: PairResult,
    /// Describing A and B (seconds).
    pub describe_seconds: [f64; 2],
    pub seconds: f64,
    pub truth: Option<TruthReport>,
}

/// Register the cloud at `b` onto the cloud at `a`; with `truth` (B into
/// A), judge the estimate against it.
pub fn register_files(
    a: &Path,
    b: &Path,
    req: &RegisterRequest,
    net: &Network,
    truth: Option<&Isometry3<f64>>,
) -> crate::Result<RegisterReport> {
    let t0 = Instant::now();
    let (fa, fb) = (FragmentCloud::load(a, req.camera)?, FragmentCloud::load(b, req.camera)?);
    let da = fa.features(req.keypoints, req.sampling, req.seed, req.method, net);
    let db = fb.features(req.keypoints, req.sampling, req.seed + 1, req.method, net);
    let result = register(&da, &db, &fa.surface, &fb.surface, &req.params);
    let truth = truth.map(|t| TruthReport {
        error: pose_error(&result, t, &fb.surface),
        verification: verify(&fa.surface, &fb.surface, t, &req.params.verify),
    });
    Ok(RegisterReport {
        method: req.method,
        keypoints: req.keypoints,
        describe_seconds: [da.seconds, db.seconds],
        result,
        seconds: t0.elapsed().as_secs_f64(),
        truth,
    })
}

impl RegisterReport {
    /// The summary line, then the truth's lines when known; `out` is where
    /// the result log went.
    pub fn lines(&self, out: &Path) -> Vec<String> {
        let r = &self.result;
        let outcome = match r.verification.verdict {
            Verdict::Accepted => "registered".to_string(),
            Verdict::NoTransform => "FAILED (no consistent transform)".to_string(),
            v => format!("REJECTED ({})", v.reason()),
        };
        let mut lines = vec![format!(
            "register {} ({} keypoints each): {outcome}; {} mutual matches, {} correspondences ({:.3} s), {} inliers after {} RANSAC trials ({:.3} s), overlap {:.1}% (inlier RMSE {:.2} cm), {:.1}% in free space ({:.3} s); describe {:.2} + {:.2} s, {:.2} s in all -> {}",
            self.method.name(),
            self.keypoints,
            r.matches,
            r.correspondences,
            r.matching_seconds,
            r.inliers,
            r.trials,
            r.ransac_seconds,
            100.0 * r.verification.overlap,
            100.0 * r.verification.inlier_rmse_m,
            100.0 * r.verification.free_space,
            r.verify_seconds,
            self.describe_seconds[0],
            self.describe_seconds[1],
            self.seconds,
            out.display()
        )];
        if let Some(t) = &self.truth {
            let e = &t.error;
            lines.push(format!(
                "matches within 5 cm under the truth: {} of {} ({:.1}%)",
                e.supported_matches,
                r.matches,
                100.0 * e.supported_matches as f64 / r.matches.max(1) as f64
            ));
            lines.push(format!(
                "the truth's alignment: overlap {:.1}%, {:.1}% in free space, verdict: {}",
                100.0 * t.verification.overlap,
                100.0 * t.verification.free_space,
                t.verification.verdict.reason()
            ));
            lines.push(format!(
                "error against the truth: rotation {:.2} deg, translation {:.2} cm, RMS over B's points {:.2} cm",
                e.rotation_rad.to_degrees(),
                100.0 * e.translation_m,
                100.0 * e.rms_m
            ));
        }
        lines
    }
}
