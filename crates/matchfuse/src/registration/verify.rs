//! The one verifier of a fragment alignment, used by `register`, the
//! registration benchmarks and the pipeline's loop closures alike: given
//! two prepared surfaces and a transform (B into A) it measures
//!
//! * **overlap**: the fraction of A's points with a point of the aligned B
//!   within 3 cm (the ground truth's own rule, Choi et al. 2015), the RMS
//!   distance of those closest-point pairs (**inlier RMSE**), and the same
//!   fraction of B's points; the larger of the two must reach the minimum
//!   (a small fragment inside a large one overlaps fully, whichever is A);
//! * **free-space share**: the larger of B's fraction that A's cameras saw
//!   as empty space and A's fraction in B's (`visibility`), with a margin
//!   that follows the sensor's depth noise;
//!
//! and returns a [`Verification`] with the verdict and its reason. The
//! limit on the free-space share is calibrated on real scans: on the real
//! 3DMatch benchmark (seven SUN3D scenes, 2.5 cm clouds, the first camera
//! of each fragment only) the true alignments of the ground-truth pairs
//! stay below it (see docs/registration.md for the figures).

use super::groundtruth::OVERLAP_DISTANCE_M;
use super::pair::Surface;
use super::visibility::FreeSpaceMargin;
use nalgebra::Isometry3;

/// What the verifier accepts.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct VerifyParams {
    /// Largest accepted free-space share.
    pub max_free_space: f64,
    /// Smallest accepted `overlap_either`: below 3DLoMatch's 10 % lower
    /// bound, since the benchmark's 2.5 cm clouds measure its pairs as low
    /// as 7.8 % by our 3 cm rule.
    pub min_overlap: f64,
    pub margin: FreeSpaceMargin,
}

impl Default for VerifyParams {
    fn default() -> Self {
        VerifyParams { max_free_space: MAX_FREE_SPACE, min_overlap: 0.05, margin: FreeSpaceMargin::STRUCTURED_LIGHT }
    }
}

/// Alignments putting more than this share of a fragment's tested points in
/// the other's free space are rejected. Calibrated on the real benchmark's
/// true alignments (`bench registration --benchmark --truth-only`): those of
/// 3DMatch's 1 117 pairs reach 8.0 %; 18 of 3DLoMatch's 1 175 exceed 10 %
/// (objects moved between distant scans, depth holes of the first camera).
pub const MAX_FREE_SPACE: f64 = 0.10;

/// The verdict on an alignment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Accepted,
    /// RANSAC found no transform to judge.
    NoTransform,
    /// The aligned fragments hardly touch.
    LowOverlap,
    /// The alignment puts surface where the other fragment's cameras saw empty space.
    FreeSpace,
}

impl Verdict {
    /// Why, in words, for the terminal.
    pub fn reason(self) -> &'static str {
        match self {
            Verdict::Accepted => "accepted",
            Verdict::NoTransform => "no consistent transform",
            Verdict::LowOverlap => "the aligned fragments overlap too little",
            Verdict::FreeSpace => "the alignment puts surface in the other fragment's free space",
        }
    }
}

/// The verifier's report on one alignment.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Verification {
    /// Fraction of A's points within 3 cm of the aligned B.
    pub overlap: f64,
    /// The larger of that and B's fraction within 3 cm of A (what `min_overlap` bounds).
    pub overlap_either: f64,
    /// RMS distance of those closest-point pairs (m; 0 when none).
    pub inlier_rmse_m: f64,
    /// The larger of the two fragments' shares in the other's free space.
    pub free_space: f64,
    pub verdict: Verdict,
}

impl Verification {
    /// The report when there is no transform to judge.
    pub const NO_TRANSFORM: Verification = Verification {
        overlap: 0.0,
        overlap_either: 0.0,
        inlier_rmse_m: 0.0,
        free_space: 0.0,
        verdict: Verdict::NoTransform,
    };

    pub fn accepted(&self) -> bool {
        self.verdict == Verdict::Accepted
    }
}

/// Judge `t` (B into A).
pub fn verify(sa: &Surface, sb: &Surface, t: &Isometry3<f64>, p: &VerifyParams) -> Verification {
    let (overlap, inlier_rmse_m) = sb.overlap_stats(sa, &t.inverse(), OVERLAP_DISTANCE_M);
    let overlap_either = overlap.max(sa.overlap_stats(sb, t, OVERLAP_DISTANCE_M).0);
    let free_space = free_space_share(sa, sb, t, &p.margin);
    let verdict = if overlap_either < p.min_overlap {
        Verdict::LowOverlap
    } else if free_space > p.max_free_space {
        Verdict::FreeSpace
    } else {
        Verdict::Accepted
    };
    Verification { overlap, overlap_either, inlier_rmse_m, free_space, verdict }
}

/// The larger of B's share in A's free space and A's in B's, under `t` (B into A).
pub fn free_space_share(sa: &Surface, sb: &Surface, t: &Isometry3<f64>, margin: &FreeSpaceMargin) -> f64 {
    sa.view.violation(&sb.points, t, margin).share().max(sb.view.violation(&sa.points, &t.inverse(), margin).share())
}
