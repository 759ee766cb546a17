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
use crate::config::pipeline::PipelineConfig;
use crate::config::pipeline::{RefineConfig, TrackingConfig};
use crate::datasets::Dataset;
use crate::error::Result;
use crate::fragments::FramePoses;
use crate::fusion::{fuse_selected, FusionConfig};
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

/// How refinement moved one fragment's frames: the rigid part (one motion
/// for the whole fragment) and what is left after it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FragmentBend {
    pub fragment: usize,
    /// Frames that took part (those whose re-alignment was not refused).
    pub frames: usize,
    /// The rigid part: the mean correction's rotation (degrees) and its move of the frames' centres (metres, mean).
    pub rigid_turn_deg: f64,
    pub rigid_move_m: f64,
    /// The rest: the largest angle between a frame's correction and the mean one (degrees) …
    pub bend_rotation_deg: f64,
    /// … and the largest distance between where a frame's correction and the mean one put its camera centre (metres).
    pub bend_translation_m: f64,
    pub bent: bool,
}
/// A fragment is judged bent beyond this residual rotation of its frames'
/// corrections (degrees; refinement's own per-frame noise on real Kinect
/// frames is a few tenths of a degree) …
pub const BENT_ROTATION_DEG: f64 = 1.5;
/// … or this residual move of a camera centre (metres).
pub const BENT_TRANSLATION_M: f64 = 0.03;
/// Each fragment's rigid and non-rigid share of the move from `before` to
/// `after` (world_from_camera per frame; `fragment` per frame; frames in
/// `refused` kept their pose and are left out).
pub fn fragment_bends(
    before: &[crate::geometry::Pose],
    after: &[crate::geometry::Pose],
    fragment: &[usize],
    refused: &[bool],
) -> Vec<FragmentBend> {
    use nalgebra::{Point3, Quaternion, UnitQuaternion, Vector3};
    let n_frag = fragment.iter().max().map_or(0, |&k| k + 1);
    (0..n_frag)
        .filter_map(|k| {
            let idx: Vec<usize> = (0..before.len()).filter(|&i| fragment[i] == k && !refused[i]).collect();
            if idx.is_empty() {
                return None;
            }
            // Per frame, the world-frame correction C = after · before⁻¹.
            let corr: Vec<crate::geometry::Pose> = idx.iter().map(|&i| after[i] * before[i].inverse()).collect();
            // Mean rotation: sign-aligned quaternion average; mean translation
            // of the corrections' moves of the frames' centres.
            let q0 = corr[0].rotation.into_inner();
            let sum = corr.iter().fold(Quaternion::new(0.0, 0.0, 0.0, 0.0), |acc, c| {
                let q = c.rotation.into_inner();
                if q.dot(&q0) < 0.0 {
                    acc - q
                } else {
                    acc + q
                }
            });
            let r_mean = UnitQuaternion::from_quaternion(sum);
            let centres: Vec<Vector3<f64>> = idx.iter().map(|&i| before[i].translation.vector).collect();
            // The mean correction's translation that moves the centres as the corrections do, on average.
            let t_mean = idx
                .iter()
                .zip(&corr)
                .zip(&centres)
                .map(|((_, c), p)| (c * Point3::from(*p)).coords - r_mean * p)
                .sum::<Vector3<f64>>()
                / idx.len() as f64;
            let mean = crate::geometry::Pose::from_parts(t_mean.into(), r_mean);
            let mut bend_r: f64 = 0.0;
            let mut bend_t: f64 = 0.0;
            let mut rigid_move = 0.0;
            for (c, p) in corr.iter().zip(&centres) {
                bend_r = bend_r.max((mean.rotation.inverse() * c.rotation).angle().to_degrees());
                let (by_c, by_mean) = (c * Point3::from(*p), mean * Point3::from(*p));
                bend_t = bend_t.max((by_c - by_mean).norm());
                rigid_move += (by_mean.coords - p).norm();
            }
            let bent = bend_r > BENT_ROTATION_DEG || bend_t > BENT_TRANSLATION_M;
            Some(FragmentBend {
                fragment: k,
                frames: idx.len(),
                rigid_turn_deg: r_mean.angle().to_degrees(),
                rigid_move_m: rigid_move / idx.len() as f64,
                bend_rotation_deg: bend_r,
                bend_translation_m: bend_t,
                bent,
            })
        })
        .collect()
}
/// The refine stage's report section.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RefineSection {
    pub rounds: Vec<RoundSummary>,
    /// Per fragment, how far refinement bent it (see [`fragment_bends`]).
    pub fragments: Vec<FragmentBend>,
    /// Fragments judged bent.
    pub bent: Vec<usize>,
}

/// What refinement reads of the pipeline config, and all it reads (the
/// refine stage's key hashes it whole): its own settings, tracking's, and
/// how the model is fused (`global.frame_step`, the TSDF and depth range).
#[derive(Debug, Clone, Serialize)]
pub struct RefineInput {
    pub refine: RefineConfig,
    pub tracking: TrackingConfig,
    pub fusion: FusionConfig,
}

impl RefineInput {
    pub fn of(p: &PipelineConfig) -> Self {
        Self { refine: p.refine.clone(), tracking: p.tracking.clone(), fusion: FusionConfig::of(p) }
    }
}

/// `refine.rounds` rounds over the run's frames: each fuses every frame
/// (every `global.frame_step`-th) at its current pose into a TSDF at the
/// refinement's resolution and re-aligns every frame to it. Returns the
/// refined poses and the section (rounds and each fragment's bend).
pub fn refine(cfg: &RefineInput, ds: &Dataset, fp: &FramePoses) -> Result<(Vec<Pose>, RefineSection)> {
    let (rc, tracking) = (&cfg.refine, &cfg.tracking);
    let res = (rc.voxel_size_m, rc.truncation_m, cfg.fusion.global.frame_step);
    let mut poses = fp.poses.clone();
    let mut rounds = Vec::new();
    for r in 0..rc.rounds {
        let (model, _, _) =
            fuse_selected(&cfg.fusion, ds, &fp.frames, &poses, res, &format!("refine {}: fuse", r + 1))?;
        let pb = crate::util::progress_bar(fp.frames.len() as u64, &format!("refine {}: align", r + 1));
        let (next, summary) = realign(ds, model, &fp.frames, &poses, tracking, rc, Some(&pb))?;
        pb.finish_and_clear();
        eprintln!(
            "refine round {}: {} of {} frames re-aligned, moved median {:.2} cm (95 % {:.2}, max {:.2}); {} kept their pose; {:.1} s",
            r + 1,
            summary.refined,
            summary.frames,
            100.0 * summary.moved_median_m,
            100.0 * summary.moved_p95_m,
            100.0 * summary.moved_max_m,
            summary.kept.len(),
            summary.seconds
        );
        poses = next;
        rounds.push(summary);
    }
    let mut refused = vec![false; fp.frames.len()];
    for r in &rounds {
        for kept in &r.kept {
            if let Some(i) = fp.frames.iter().position(|&f| f == kept.frame) {
                refused[i] = true;
            }
        }
    }
    let fragments = fragment_bends(&fp.poses, &poses, &fp.fragment, &refused);
    let bent: Vec<usize> = fragments.iter().filter(|b| b.bent).map(|b| b.fragment).collect();
    if !bent.is_empty() {
        eprintln!(
            "refine: fragments {bent:?} bent (their frames moved non-rigidly by up to {:.1} deg, {:.1} cm): their tracking drifted inside them",
            fragments.iter().filter(|b| b.bent).map(|b| b.bend_rotation_deg).fold(0.0, f64::max),
            100.0 * fragments.iter().filter(|b| b.bent).map(|b| b.bend_translation_m).fold(0.0, f64::max)
        );
    }
    Ok((poses, RefineSection { rounds, fragments, bent }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose;
    use nalgebra::{Translation3, UnitQuaternion};

    /// Two fragments of 20 frames along a line.
    fn frames() -> (Vec<Pose>, Vec<usize>) {
        let poses = (0..40)
            .map(|i| {
                Pose::from_parts(
                    Translation3::new(0.05 * i as f64, 0.0, 1.0),
                    UnitQuaternion::from_euler_angles(0.0, 0.02 * i as f64, 0.0),
                )
            })
            .collect();
        (poses, (0..40).map(|i| i / 20).collect())
    }

    #[test]
    fn a_rigid_move_is_not_a_bend_and_a_growing_turn_is() {
        let (before, fragment) = frames();
        let rigid =
            Pose::from_parts(Translation3::new(0.04, -0.02, 0.01), UnitQuaternion::from_euler_angles(0.02, 0.01, 0.0));
        // Fragment 0 moved rigidly; fragment 1 turned progressively by up to 4° about its first frame.
        let after: Vec<Pose> = before
            .iter()
            .enumerate()
            .map(|(i, p)| {
                if i < 20 {
                    rigid * p
                } else {
                    let c = before[20].translation.vector;
                    let r = UnitQuaternion::from_euler_angles(0.0, 0.0, (4.0f64).to_radians() * (i - 20) as f64 / 19.0);
                    let about = Pose::from_parts(Translation3::from(c - r * c), r);
                    about * p
                }
            })
            .collect();
        let refused = vec![false; 40];
        let b = fragment_bends(&before, &after, &fragment, &refused);
        assert_eq!(b.len(), 2);
        assert!(!b[0].bent && b[0].bend_rotation_deg < 1e-6 && b[0].bend_translation_m < 1e-9, "{:?}", b[0]);
        assert!((b[0].rigid_move_m - rigid.translation.vector.norm()).abs() < 0.03, "{:?}", b[0]);
        assert!(b[1].bent && (1.5..2.5).contains(&b[1].bend_rotation_deg), "{:?}", b[1]);
        // Refused frames (kept their pose) take no part.
        let mut refused = vec![false; 40];
        refused[20..40].iter_mut().for_each(|r| *r = true);
        let b = fragment_bends(&before, &after, &fragment, &refused);
        assert_eq!(b.len(), 1);
    }
}
