//! Camera tracking inside a fragment: each frame is aligned to the TSDF
//! built from the frames before it (frame-to-model, coarse to fine), then
//! fused. A frame whose alignment fails the checks (too few matched pixels,
//! an implausible jump) is reported and skipped — never silently fused.

pub mod icp;
pub mod pyramid;
pub mod refine;

use crate::config::pipeline::TrackingConfig;
use crate::datasets::Dataset;
use crate::error::Result;
use crate::geometry::{Intrinsics, Pose};
use crate::tsdf::{raycast, TsdfParams, TsdfVolume};
use icp::{IcpOutcome, IcpParams, ModelLevel};
use serde::{Deserialize, Serialize};

/// Why a frame failed to track (`Display` says it in words; report.json
/// holds it tagged by `kind`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TrackFailure {
    NoValidDepth,
    /// This share of pixels matched the model, below the configured minimum.
    FewInliers {
        fraction: f64,
        min: f64,
    },
    /// A step longer than `tracking.max_step_m` (metres).
    Jump {
        m: f64,
    },
    /// A turn beyond `tracking.max_step_deg` (degrees).
    Turn {
        deg: f64,
    },
}

impl std::fmt::Display for TrackFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            TrackFailure::NoValidDepth => write!(f, "no valid depth"),
            TrackFailure::FewInliers { fraction, min } => {
                write!(f, "only {:.0}% of pixels matched the model (< {:.0}%)", 100.0 * fraction, 100.0 * min)
            }
            TrackFailure::Jump { m } => write!(f, "implausible jump of {m:.2} m"),
            TrackFailure::Turn { deg } => write!(f, "implausible turn of {deg:.1}°"),
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FrameTrack {
    pub frame: usize,
    pub ok: bool,
    pub inlier_fraction: f64,
    pub rmse_m: f64,
    pub reason: Option<TrackFailure>,
}

/// Poses (`first_camera_from_camera`, the first frame is the identity) and per-frame outcomes.
pub struct TrackResult {
    pub poses: Vec<Pose>,
    pub frames: Vec<FrameTrack>,
    /// Positions (into `frames`) of frames that failed and were not fused.
    pub failed: Vec<usize>,
    /// The fused model (every tracked frame integrated).
    pub volume: TsdfVolume,
}

impl TrackResult {
    pub fn tracked(&self) -> usize {
        self.frames.len() - self.failed.len()
    }
}

/// Intrinsics of a top-left subsampling by 2^`level` (pixel (u, v) of the
/// result is pixel (2^l·u, 2^l·v) of the original).
fn subsampled(k: &Intrinsics, level: usize) -> Intrinsics {
    let s = (1u32 << level) as f64;
    Intrinsics {
        width: k.width >> level,
        height: k.height >> level,
        fx: k.fx / s,
        fy: k.fy / s,
        cx: k.cx / s,
        cy: k.cy / s,
    }
}

/// Model maps per pyramid level from a raycast at `k` (the half-resolution
/// raycast serves levels 0 and 1; coarser levels subsample it).
fn model_levels(maps: &raycast::RaycastMaps, k: &Intrinsics, levels: usize, half_res: bool) -> Vec<ModelLevel> {
    let (w, h) = (k.width as usize, k.height as usize);
    // NaN where the surface has no colour.
    let inten: Vec<f32> = maps
        .color
        .iter()
        .zip(&maps.has_color)
        .map(
            |(c, &has)| {
                if has {
                    (0.299 * c[0] as f32 + 0.587 * c[1] as f32 + 0.114 * c[2] as f32) / 255.0
                } else {
                    f32::NAN
                }
            },
        )
        .collect();
    let mut out = Vec::new();
    for level in 0..levels {
        let l = if half_res { level.saturating_sub(1) } else { level };
        let kl = subsampled(k, l);
        let points = pyramid::subsample(&maps.points, w, h, l);
        let normals = pyramid::subsample(&maps.normals, w, h, l);
        let intensity = pyramid::subsample(&inten, w, h, l);
        let (lw, lh) = (kl.width as usize, kl.height as usize);
        let mut grad = vec![[f32::NAN; 2]; lw * lh];
        for v in 1..lh.saturating_sub(1) {
            for u in 1..lw.saturating_sub(1) {
                let i = v * lw + u;
                // Only where the pixel and its four neighbours hit surface
                // with colour: an uncoloured pixel is no intensity at all
                // (taking it as black made a false edge around every depth
                // edge that pulled textureless tracking off; docs/benchmarks.md).
                if [i, i - 1, i + 1, i - lw, i + lw].iter().any(|&j| points[j].x.is_nan() || intensity[j].is_nan()) {
                    continue;
                }
                grad[i] = [0.5 * (intensity[i + 1] - intensity[i - 1]), 0.5 * (intensity[i + lw] - intensity[i - lw])];
            }
        }
        out.push(ModelLevel { k: kl, points, normals, intensity, grad });
    }
    out
}

/// A tracker holding the model of one fragment.
pub struct Tracker {
    pub volume: TsdfVolume,
    cfg: TrackingConfig,
    k: Intrinsics,
    /// Raycast of the model at the last good pose, and that pose.
    last_maps: Option<raycast::RaycastMaps>,
    last_pose: Pose,
    near: f64,
    far: f64,
}

impl Tracker {
    /// A tracker over an empty model.
    pub fn new(k: Intrinsics, params: TsdfParams, cfg: TrackingConfig) -> Self {
        Self::over(TsdfVolume::new(params), k, cfg)
    }

    /// Raycast the model at half resolution: a quarter of the rays, and the
    /// finest ICP level samples every second pixel anyway.
    fn model_intrinsics(&self) -> Intrinsics {
        subsampled(&self.k, usize::from(self.half_res_model()))
    }

    /// Only VGA-sized and larger frames: smaller ones keep every pixel.
    fn half_res_model(&self) -> bool {
        self.k.width >= 320
    }

    fn refresh_model(&mut self) {
        let hint = self.last_maps.as_ref().map(|m| m.depth.as_slice());
        let mk = self.model_intrinsics();
        let maps = raycast::raycast(&self.volume, &mk, &self.last_pose, self.near, self.far, hint, false);
        self.last_maps = Some(maps);
    }

    /// A tracker over an existing model (for example the global TSDF after
    /// bundle adjustment), with no reference view yet: `align_at` sets one.
    pub fn over(volume: TsdfVolume, k: Intrinsics, cfg: TrackingConfig) -> Self {
        let params = volume.params;
        Tracker {
            volume,
            cfg,
            k,
            last_maps: None,
            last_pose: Pose::identity(),
            near: params.depth_min_m as f64 * 0.9,
            far: params.depth_max_m as f64 * 1.1,
        }
    }

    /// Align a frame to the model as seen from `pose` (the model is raycast
    /// there and the frame starts there); neither the model nor the
    /// tracker's reference view change, so frames can be aligned in parallel.
    pub fn align_at(&self, depth: &[f32], color: &[u8], pose: &Pose) -> (Pose, IcpOutcome, Option<TrackFailure>) {
        let mk = self.model_intrinsics();
        // Rays only around the surface the frame itself saw (the pose is
        // within centimetres): marching the whole map for pixels without
        // depth was half the cost of refining 500 Kinect frames.
        let (w, h) = (self.k.width as usize, self.k.height as usize);
        let near_depth = pyramid::subsample(depth, w, h, usize::from(self.half_res_model()));
        let maps = raycast::raycast_near_depth(&self.volume, &mk, pose, self.near, self.far, &near_depth);
        self.align_to(&maps, pose, depth, color, pose)
    }

    /// Start the model with the first frame at `pose`.
    pub fn start(&mut self, depth: &[f32], color: &[u8], pose: Pose) -> Result<()> {
        self.volume.integrate(depth, color, &self.k, &pose)?;
        self.last_pose = pose;
        self.refresh_model();
        Ok(())
    }

    /// Fuse a frame at a known pose and make it the tracking reference.
    pub fn fuse_at(&mut self, depth: &[f32], color: &[u8], pose: Pose) -> Result<()> {
        self.volume.integrate(depth, color, &self.k, &pose)?;
        self.last_pose = pose;
        self.refresh_model();
        Ok(())
    }

    /// Align a frame without fusing it (e.g. the next fragment's first frame).
    pub fn align(&self, depth: &[f32], color: &[u8]) -> (Pose, IcpOutcome, Option<TrackFailure>) {
        // Start from the last pose, as KinectFusion does. (A constant-velocity
        // prediction made the model and the pose drift together where the
        // geometry constrains a direction only weakly: measured on test-01,
        // frames 33–39, the error doubled every frame.)
        let start = self.last_pose;
        self.align_from(depth, color, &start)
    }

    /// Align a frame starting from `predicted`.
    pub fn align_from(
        &self,
        depth: &[f32],
        color: &[u8],
        predicted: &Pose,
    ) -> (Pose, IcpOutcome, Option<TrackFailure>) {
        let maps = self.last_maps.as_ref().expect("tracker started");
        self.align_to(maps, &self.last_pose, depth, color, predicted)
    }

    /// Align a frame to `maps`, the model raycast from `view`, starting from
    /// `predicted`; the step checks measure the move from `view`.
    fn align_to(
        &self,
        maps: &raycast::RaycastMaps,
        view: &Pose,
        depth: &[f32],
        color: &[u8],
        predicted: &Pose,
    ) -> (Pose, IcpOutcome, Option<TrackFailure>) {
        let predicted = *predicted;
        let levels = self.cfg.iterations.len();
        let inten = if color.is_empty() || self.cfg.photometric_weight == 0.0 {
            Vec::new()
        } else {
            pyramid::intensity_of(color)
        };
        let mut filtered = depth.to_vec();
        let (lo, hi) = (self.volume.params.depth_min_m, self.volume.params.depth_max_m);
        for d in &mut filtered {
            if !(*d >= lo && *d <= hi) {
                *d = 0.0;
            }
        }
        let t0 = std::time::Instant::now();
        let cur = pyramid::build(&self.k, &filtered, inten, levels);
        let model = model_levels(maps, &self.model_intrinsics(), levels, self.half_res_model());
        if crate::util::profiling() {
            eprintln!("  pyramids {:.1} ms", t0.elapsed().as_secs_f64() * 1e3);
        }
        let p = IcpParams {
            max_distance_m: self.cfg.max_distance_m,
            min_normal_cos: self.cfg.max_normal_angle_deg.to_radians().cos(),
            huber_m: 0.01,
            photometric_weight: self.cfg.photometric_weight,
            photometric_from_level: self.cfg.photometric_from_level,
            photometric_subspace_ratio: self.cfg.photometric_subspace_ratio,
            photometric_constrained_weight: self.cfg.photometric_constrained_weight,
            photometric_max_cost_increase: self.cfg.photometric_max_cost_increase,
        };
        let (pose, out) = icp::align(&cur, &model, view, &predicted, &self.cfg.iterations, &p);
        let step = view.inverse() * pose;
        let frac = out.inliers as f64 / out.valid.max(1) as f64;
        let reason = if out.valid == 0 {
            Some(TrackFailure::NoValidDepth)
        } else if frac < self.cfg.min_inlier_fraction {
            Some(TrackFailure::FewInliers { fraction: frac, min: self.cfg.min_inlier_fraction })
        } else if step.translation.vector.norm() > self.cfg.max_step_m {
            Some(TrackFailure::Jump { m: step.translation.vector.norm() })
        } else if step.rotation.angle().to_degrees() > self.cfg.max_step_deg {
            Some(TrackFailure::Turn { deg: step.rotation.angle().to_degrees() })
        } else {
            None
        };
        (pose, out, reason)
    }

    /// Track and fuse one frame.
    pub fn track(&mut self, frame: usize, depth: &[f32], color: &[u8]) -> Result<(Pose, FrameTrack)> {
        let t0 = std::time::Instant::now();
        let (pose, out, reason) = self.align(depth, color);
        let frac = out.inliers as f64 / out.valid.max(1) as f64;
        let ok = reason.is_none();
        let t1 = std::time::Instant::now();
        if ok {
            self.volume.integrate(depth, color, &self.k, &pose)?;
            let t2 = std::time::Instant::now();
            self.last_pose = pose;
            self.refresh_model();
            if crate::util::profiling() {
                eprintln!(
                    "align {:.1} ms, integrate {:.1} ms, raycast {:.1} ms",
                    (t1 - t0).as_secs_f64() * 1e3,
                    (t2 - t1).as_secs_f64() * 1e3,
                    t2.elapsed().as_secs_f64() * 1e3
                );
            }
        }
        Ok((
            if ok { pose } else { self.last_pose },
            FrameTrack { frame, ok, inlier_fraction: frac, rmse_m: out.rmse_m, reason },
        ))
    }
}

/// Drift of tracked poses (`first_camera_from_camera`) against given ones
/// (any frame), both anchored at their first frame: the mean and the largest
/// camera-position error in metres. `None` unless every frame has a pose.
pub fn drift_vs_given(poses: &[Pose], given: &[Option<Pose>]) -> Option<(f64, f64)> {
    if poses.is_empty() || poses.len() != given.len() || given.iter().any(|g| g.is_none()) {
        return None;
    }
    let g0 = given[0].unwrap().inverse();
    let errs: Vec<f64> =
        poses.iter().zip(given).map(|(p, g)| ((g0 * g.unwrap()).inverse() * p).translation.vector.norm()).collect();
    Some((errs.iter().sum::<f64>() / errs.len() as f64, errs.iter().cloned().fold(0.0, f64::max)))
}

/// Track `frames` of `ds` (first frame at the identity) and fuse them.
pub fn track_sequence(ds: &Dataset, frames: &[usize], cfg: &TrackingConfig, params: TsdfParams) -> Result<TrackResult> {
    let mut tr = Tracker::new(ds.intrinsics, params, cfg.clone());
    let mut poses = Vec::with_capacity(frames.len());
    let mut out = Vec::with_capacity(frames.len());
    let mut failed = Vec::new();
    for (n, &i) in frames.iter().enumerate() {
        let f = ds.read_frame(i)?;
        if n == 0 {
            tr.start(&f.depth_m, &f.color, Pose::identity())?;
            poses.push(Pose::identity());
            out.push(FrameTrack { frame: i, ok: true, inlier_fraction: 1.0, rmse_m: 0.0, reason: None });
            continue;
        }
        let (pose, ft) = tr.track(i, &f.depth_m, &f.color)?;
        if !ft.ok {
            failed.push(n);
        }
        poses.push(pose);
        out.push(ft);
    }
    Ok(TrackResult { poses, frames: out, failed, volume: tr.volume })
}
