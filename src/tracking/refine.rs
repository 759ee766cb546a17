//! Frame-level refinement: every frame re-aligned, frame to model, to a
//! fixed model (the global TSDF of all frames at their bundle-adjusted
//! poses), starting at its current pose. Bundle adjustment moves each
//! fragment as one rigid body, so whatever tracking bent inside a fragment
//! stays bent; aligned to the whole map, each frame follows the surfaces the
//! other fragments saw as well.
//!
//! The model is read-only, so frames are aligned in parallel (one raycast
//! and one ICP each, decoded once). Cost O(frames · pixels).

use super::{TrackFailure, Tracker};
use crate::config::pipeline::{RefineConfig, TrackingConfig};
use crate::datasets::Dataset;
use crate::error::Result;
use crate::geometry::Pose;
use crate::tsdf::TsdfVolume;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// What one round of re-alignment did.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RoundSummary {
    pub frames: usize,
    /// Frames that moved to their re-aligned pose.
    pub refined: usize,
    /// Frames that kept their pose, by reason (too few pixels matched the
    /// model, a move or turn beyond the limits, no valid depth).
    pub kept: Vec<KeptFrame>,
    /// Camera-centre moves of the refined frames (metres).
    pub moved_median_m: f64,
    pub moved_p95_m: f64,
    pub moved_max_m: f64,
    /// Rotation of the refined frames, median (degrees).
    pub turned_median_deg: f64,
    pub seconds: f64,
}

/// A frame whose re-alignment was refused, and why.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct KeptFrame {
    pub frame: usize,
    pub reason: String,
}

/// The tracking settings for re-alignment: the refinement's iterations and
/// move limits, the rest (distances, normals, photometric weight, the
/// inlier minimum) as tracking has them.
fn settings(tracking: &TrackingConfig, cfg: &RefineConfig) -> TrackingConfig {
    TrackingConfig {
        iterations: cfg.iterations.clone(),
        max_step_m: cfg.max_move_m,
        max_step_deg: cfg.max_turn_deg,
        ..tracking.clone()
    }
}

/// Re-align `frames` (indices into `ds`, `world_from_camera` `poses`) to
/// `model`; returns the new poses (a refused frame keeps its pose) and what
/// the round did.
pub fn realign(
    ds: &Dataset,
    model: TsdfVolume,
    frames: &[usize],
    poses: &[Pose],
    tracking: &TrackingConfig,
    cfg: &RefineConfig,
    pb: Option<&indicatif::ProgressBar>,
) -> Result<(Vec<Pose>, RoundSummary)> {
    assert_eq!(frames.len(), poses.len());
    let t = std::time::Instant::now();
    let tracker = Tracker::over(model, ds.intrinsics, settings(tracking, cfg));
    let aligned: Vec<(Pose, Option<TrackFailure>)> = frames
        .par_iter()
        .zip(poses)
        .map(|(&i, pose)| {
            let f = ds.read_frame(i)?;
            let (p, _, why) = tracker.align_at(&f.depth_m, &f.color, pose);
            if let Some(pb) = pb {
                pb.inc(1);
            }
            Ok((p, why))
        })
        .collect::<Result<_>>()?;
    let mut out = Vec::with_capacity(poses.len());
    let mut kept = Vec::new();
    let (mut moved, mut turned) = (Vec::new(), Vec::new());
    for ((&i, old), (new, why)) in frames.iter().zip(poses).zip(aligned) {
        match why {
            Some(reason) => {
                kept.push(KeptFrame { frame: i, reason: reason.to_string() });
                out.push(*old);
            }
            None => {
                let d = old.inverse() * new;
                moved.push(d.translation.vector.norm());
                turned.push(d.rotation.angle().to_degrees());
                out.push(new);
            }
        }
    }
    let refined = moved.len();
    moved.sort_by(f64::total_cmp);
    let pick = |v: &[f64], q: f64| if v.is_empty() { 0.0 } else { v[((v.len() - 1) as f64 * q).round() as usize] };
    let summary = RoundSummary {
        frames: frames.len(),
        refined,
        kept,
        moved_median_m: pick(&moved, 0.5),
        moved_p95_m: pick(&moved, 0.95),
        moved_max_m: moved.last().copied().unwrap_or(0.0),
        turned_median_deg: crate::util::stats::median(&mut turned),
        seconds: t.elapsed().as_secs_f64(),
    };
    Ok((out, summary))
}
