//! The depth check of verified pairs, before they enter the pose graph: the
//! raw depth frames of both fragments, warped into each other at the pair's
//! relative pose, scored by free space
//! ([`crate::consistency::fragment_pair_agreement`]); beside it the same
//! frames at the odometry chain's relative pose and, where the dataset has
//! poses, at the dataset's. Pairwise verification sees two fused clouds; a
//! fragment its tracking bent still fuses into a plausible cloud, but its
//! raw frames cannot all agree with the other fragment's under one rigid
//! pose, and a wrong closure lets one fragment's surfaces stand in space the
//! other fragment's frames saw through.
//!
//! A pair is *contradicted* when its share of agreeing pixels falls clearly
//! below the odometry chain's on the same frames (the chain is the
//! alternative the pose graph weighs it against; a closure must not be
//! believed over it when the depth says the chain is the better of the
//! two) or below an absolute floor. Contradicted pairs are left out of the
//! pose graph and BA.
//!
//! The same shares say which fragments are *bent*. A pair's best account
//! of the depth is the better of its own pose and the odometry chain's; a
//! rigid fragment has partners for which that best account agrees as well
//! as the depth noise allows, a fragment its tracking bent has none, as no
//! single rigid pose fits all of its frames. A fragment whose pairs' median
//! best share is [`BENT_MARGIN`] below the run's median (over at least
//! [`BENT_MIN_PAIRS`] of its pairs, leaving out the pairs the line process
//! or BA found wrong) is judged bent.
//!
//! Cost: per pair, (frames per fragment)² warps of pixels / stride², twice.

use crate::consistency::{fragment_pair_agreement, FrameSet, FreeSpaceAgreement};
use crate::datasets::Dataset;
use crate::error::{Error, Result};
use crate::fragments::FragmentSet;
use crate::geometry::Pose;
use crate::registration::fragment_pairs::{from_array, PairRecord};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Frames of each fragment taken for the check (evenly spaced).
const FRAMES_PER_FRAGMENT: usize = 6;
/// Every 4th pixel in each direction.
const STRIDE: usize = 4;
/// A warped pixel agrees within this distance of the measured depth (m).
pub const TOLERANCE_M: f64 = 0.02;
/// A pair is contradicted below the odometry chain's share minus this …
pub const MARGIN: f64 = 0.15;
/// … or below this share whatever the chain's.
pub const FLOOR: f64 = 0.5;
/// A fragment is judged bent when the median share of its pairs is this far
/// below the median share of all checked pairs …
pub const BENT_MARGIN: f64 = 0.1;
/// … over at least this many of its pairs.
pub const BENT_MIN_PAIRS: usize = 3;
/// Fewer compared pixels than this say nothing (no overlap among the sampled frames).
const MIN_COMPARED: usize = 2000;

/// One verified pair's depth check.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PairDepthCheck {
    pub a: usize,
    pub b: usize,
    /// Free-space agreement at the pair's relative pose, the odometry
    /// chain's and the dataset's (when it has poses).
    pub ours: FreeSpaceAgreement,
    pub odometry: FreeSpaceAgreement,
    pub given: Option<FreeSpaceAgreement>,
    /// The shares agree / (agree + contradict) of the three.
    pub ours_share: Option<f64>,
    pub odometry_share: Option<f64>,
    pub given_share: Option<f64>,
    /// The depth contradicts the pair (see the module doc).
    pub contradicted: bool,
}

/// The sampled frames of fragment `k` (depth and fragment_from_camera).
fn frame_set(ds: &Dataset, set: &FragmentSet, k: usize) -> Result<FrameSet> {
    let (frames, local) = set.read_frames(k)?;
    let n = frames.len();
    if n == 0 {
        return Err(Error::input(set.frames_path(k), "no frames"));
    }
    let picks: Vec<usize> = if n <= FRAMES_PER_FRAGMENT {
        (0..n).collect()
    } else {
        (0..FRAMES_PER_FRAGMENT).map(|s| s * (n - 1) / (FRAMES_PER_FRAGMENT - 1)).collect()
    };
    let depths = picks.iter().map(|&p| ds.read_frame(frames[p]).map(|f| f.depth_m)).collect::<Result<Vec<_>>>()?;
    Ok(FrameSet { depths, poses: picks.iter().map(|&p| local[p]).collect() })
}

/// Check every verified pair of `records`. `bases` are the odometry chain's
/// world_from_fragment, `truth` the dataset's (when it has poses).
pub fn check_pairs(
    ds: &Dataset,
    set: &FragmentSet,
    records: &[PairRecord],
    bases: &[Pose],
    truth: Option<&[Pose]>,
) -> Result<Vec<PairDepthCheck>> {
    let verified: Vec<&PairRecord> = records.iter().filter(|r| r.verified).collect();
    let mut needed: Vec<usize> = verified.iter().flat_map(|r| [r.a, r.b]).collect();
    needed.sort_unstable();
    needed.dedup();
    let loaded: Vec<(usize, FrameSet)> =
        needed.par_iter().map(|&k| frame_set(ds, set, k).map(|s| (k, s))).collect::<Result<_>>()?;
    let mut sets: Vec<Option<FrameSet>> = (0..needed.last().map_or(0, |&k| k + 1)).map(|_| None).collect();
    for (k, s) in loaded {
        sets[k] = Some(s);
    }
    let set = |k: usize| sets[k].as_ref().expect("loaded above");
    let k = &ds.intrinsics;
    Ok(verified
        .iter()
        .map(|r| {
            let (sa, sb) = (set(r.a), set(r.b));
            let score = |t: &Pose| fragment_pair_agreement(k, sa, sb, t, STRIDE, TOLERANCE_M);
            let ours = score(&from_array(r.refined.as_ref().unwrap_or(&r.transform)));
            let odometry = score(&(bases[r.a].inverse() * bases[r.b]));
            let given = truth.map(|t| score(&(t[r.a].inverse() * t[r.b])));
            let informative = |a: &FreeSpaceAgreement| a.agree + a.contradict >= MIN_COMPARED;
            let contradicted = informative(&ours)
                && match (ours.share(), odometry.share()) {
                    (Some(o), Some(d)) if informative(&odometry) => o < FLOOR || o < d - MARGIN,
                    (Some(o), _) => o < FLOOR,
                    _ => false,
                };
            PairDepthCheck {
                a: r.a,
                b: r.b,
                ours_share: ours.share(),
                odometry_share: odometry.share(),
                given_share: given.and_then(|g| g.share()),
                ours,
                odometry,
                given,
                contradicted,
            }
        })
        .collect())
}

/// One fragment's agreement with the others at its pairs' own poses.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FragmentAgreement {
    pub fragment: usize,
    /// Checked pairs it is part of, and the median of their best shares.
    pub pairs: usize,
    pub median_share: f64,
    pub bent: bool,
}

/// Per fragment with checked pairs, the median of its pairs' best shares
/// (their own pose's or the odometry chain's, whichever agrees more) and
/// whether it is judged bent (see the module doc); the run's median best
/// share. Pairs in `wrong` (switched off, rejected) take no part.
pub fn fragment_agreement(checks: &[PairDepthCheck], wrong: &[[usize; 2]]) -> (Vec<FragmentAgreement>, Option<f64>) {
    let best = |c: &PairDepthCheck| c.ours_share.map(|o| o.max(c.odometry_share.unwrap_or(0.0)));
    let mut all: Vec<f64> = checks.iter().filter_map(best).collect();
    if all.is_empty() {
        return (Vec::new(), None);
    }
    let overall = crate::util::stats::median(&mut all);
    let n = checks.iter().map(|c| c.a.max(c.b) + 1).max().unwrap_or(0);
    let out = (0..n)
        .filter_map(|k| {
            let mut s: Vec<f64> = checks
                .iter()
                .filter(|c| (c.a == k || c.b == k) && !wrong.contains(&[c.a, c.b]))
                .filter_map(best)
                .collect();
            if s.is_empty() {
                return None;
            }
            let m = crate::util::stats::median(&mut s);
            Some(FragmentAgreement {
                fragment: k,
                pairs: s.len(),
                median_share: m,
                bent: s.len() >= BENT_MIN_PAIRS && m < overall - BENT_MARGIN,
            })
        })
        .collect();
    (out, Some(overall))
}
