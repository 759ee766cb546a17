//! Rigid registration from putative 3-D correspondences by second-order
//! spatial compatibility (SC², Chen et al., "SC²-PCR", CVPR 2022), for match
//! sets where few correspondences are right (descriptor matches between
//! real fragments: 1–10 %), which 3-point RANSAC samples only by luck.
//!
//! Two correspondences (pᵢ ↔ qᵢ), (pⱼ ↔ qⱼ) are *compatible* when a rigid
//! motion can map both: `|‖pᵢ − pⱼ‖ − ‖qᵢ − qⱼ‖| < compat_m`. Correct matches
//! are compatible with each other; wrong ones with few. The second-order
//! score `SC²ᵢⱼ = Cᵢⱼ · Σₖ CᵢₖCₖⱼ` counts the correspondences compatible with
//! both, which separates the correct clique far better than `C` alone.
//! Seeds are the correspondences with the highest score (the leading
//! eigenvector of SC², by power iteration) after spatial non-maximum
//! suppression; each seed grows a consensus set of its `k` most SC²-linked
//! partners, which gives a hypothesis by least squares (Kabsch), refined
//! twice on its own inliers. Hypotheses are ranked by their truncated
//! inlier score `Σ max(0, 1 − r²/τ²)`; `consensus_hypotheses` returns the
//! distinct ones best first (a caller may verify them in turn: the second
//! best is often right where the best leaves surface in free space), and
//! `register_consensus` the best.
//!
//! Cost: `C` as bit rows, O(n²) to build and O(n³/64) for SC² (n ≤
//! `MAX_CORRESPONDENCES`: 2 000 matches take ~0.1 s on 2 cores); O(seeds · n)
//! to score the hypotheses. Deterministic for any thread count.

use super::ransac::{kabsch, RansacReport};
use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;
use std::time::Instant;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ConsensusParams {
    /// Length difference under which two correspondences are compatible (m).
    pub compat_m: f64,
    /// Inlier threshold of a hypothesis (m).
    pub threshold_m: f64,
    /// Seeds tried (at most), as a share of the correspondences.
    pub seed_share: f64,
    /// Consensus set per seed.
    pub set_size: usize,
    /// Seeds closer than this (in the destination) to a better seed are suppressed (m).
    pub nms_radius_m: f64,
    /// Minimum inliers for success.
    pub min_inliers: usize,
}

impl Default for ConsensusParams {
    fn default() -> Self {
        ConsensusParams {
            compat_m: 0.1,
            threshold_m: 0.1,
            seed_share: 0.1,
            set_size: 30,
            nms_radius_m: 0.1,
            min_inliers: 3,
        }
    }
}

/// Correspondences considered at the most (the best by the caller's order).
pub const MAX_CORRESPONDENCES: usize = 3000;

/// Rows of the compatibility matrix as bit sets.
struct Compat {
    words: usize,
    bits: Vec<u64>,
}

impl Compat {
    fn new(src: &[Vector3<f64>], dst: &[Vector3<f64>], compat_m: f64) -> Self {
        let n = src.len();
        let words = n.div_ceil(64);
        let mut bits = vec![0u64; n * words];
        bits.par_chunks_mut(words.max(1)).enumerate().for_each(|(i, row)| {
            for j in 0..n {
                if j != i && ((src[i] - src[j]).norm() - (dst[i] - dst[j]).norm()).abs() < compat_m {
                    row[j / 64] |= 1 << (j % 64);
                }
            }
        });
        Compat { words, bits }
    }

    fn row(&self, i: usize) -> &[u64] {
        &self.bits[i * self.words..(i + 1) * self.words]
    }

    fn get(&self, i: usize, j: usize) -> bool {
        self.row(i)[j / 64] >> (j % 64) & 1 == 1
    }

    /// Correspondences compatible with both `i` and `j`.
    fn common(&self, i: usize, j: usize) -> u32 {
        self.row(i).iter().zip(self.row(j)).map(|(a, b)| (a & b).count_ones()).sum()
    }
}

/// Truncated inlier score and inlier count of `t` (src into dst).
fn score(t: &Isometry3<f64>, src: &[Vector3<f64>], dst: &[Vector3<f64>], thr2: f64) -> (f64, usize) {
    let r = t.rotation.to_rotation_matrix().into_inner();
    let tr = t.translation.vector;
    let (mut s, mut c) = (0.0, 0);
    for (p, q) in src.iter().zip(dst) {
        let e2 = (r * p + tr - q).norm_squared();
        if e2 < thr2 {
            s += 1.0 - e2 / thr2;
            c += 1;
        }
    }
    (s, c)
}

fn fit(idx: &[usize], src: &[Vector3<f64>], dst: &[Vector3<f64>]) -> Option<Isometry3<f64>> {
    let a: Vec<Vector3<f64>> = idx.iter().map(|&i| src[i]).collect();
    let b: Vec<Vector3<f64>> = idx.iter().map(|&i| dst[i]).collect();
    kabsch(&a, &b)
}

/// The inliers of `t` (indices).
fn inliers_of(t: &Isometry3<f64>, src: &[Vector3<f64>], dst: &[Vector3<f64>], thr2: f64) -> Vec<usize> {
    (0..src.len()).filter(|&i| (t * Point3::from(src[i]) - Point3::from(dst[i])).norm_squared() < thr2).collect()
}

/// One hypothesis: the motion, its truncated inlier score and inlier count.
#[derive(Debug, Clone, Copy)]
pub struct Hypothesis {
    pub model: Isometry3<f64>,
    pub score: f64,
    pub inliers: usize,
}

/// Hypotheses closer than this to a better one are the same one.
const SAME_ROTATION_RAD: f64 = 0.087; // 5°
const SAME_TRANSLATION_M: f64 = 0.1;

/// The distinct hypotheses for the motion mapping `src[i]` onto `dst[i]`
/// (the first `MAX_CORRESPONDENCES` are used), best first, and the number
/// of seeds tried.
pub fn consensus_hypotheses(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    p: &ConsensusParams,
) -> (Vec<Hypothesis>, usize) {
    let n = src.len().min(dst.len()).min(MAX_CORRESPONDENCES);
    let (src, dst) = (&src[..n], &dst[..n]);
    let fail = |trials| (Vec::new(), trials);
    if n < 3 {
        return fail(0);
    }
    let c = Compat::new(src, dst, p.compat_m);
    // SC² of every compatible pair, as rows of (partner, score).
    let sc2: Vec<Vec<(u32, u32)>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut row = Vec::new();
            for (w, &word) in c.row(i).iter().enumerate() {
                let mut bits = word;
                while bits != 0 {
                    let j = w * 64 + bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    let s = c.common(i, j);
                    if s > 0 {
                        row.push((j as u32, s));
                    }
                }
            }
            row
        })
        .collect();
    // Leading eigenvector of SC² by power iteration: each correspondence's
    // membership of the dominant consistent clique.
    let mut v = vec![1.0f64; n];
    for _ in 0..20 {
        let mut next: Vec<f64> =
            sc2.par_iter().map(|row| row.iter().map(|&(j, s)| s as f64 * v[j as usize]).sum()).collect();
        let norm = next.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm <= 0.0 {
            return fail(0);
        }
        next.iter_mut().for_each(|x| *x /= norm);
        v = next;
    }
    // Seeds: best first, none within `nms_radius_m` (destination) of a better one.
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| v[b].total_cmp(&v[a]).then(a.cmp(&b)));
    let want = ((p.seed_share * n as f64).ceil() as usize).clamp(1, n);
    let r2 = p.nms_radius_m * p.nms_radius_m;
    let mut seeds: Vec<usize> = Vec::with_capacity(want);
    for &i in &order {
        if seeds.len() == want {
            break;
        }
        if v[i] <= 0.0 {
            break;
        }
        if seeds.iter().all(|&s| (dst[s] - dst[i]).norm_squared() > r2) {
            seeds.push(i);
        }
    }
    let thr2 = p.threshold_m * p.threshold_m;
    let hypotheses: Vec<(f64, usize, Isometry3<f64>)> = seeds
        .par_iter()
        .filter_map(|&s| {
            // The seed's consensus set: its partners with the highest SC².
            let mut partners = sc2[s].clone();
            partners.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            let mut set: Vec<usize> = vec![s];
            set.extend(partners.iter().take(p.set_size.saturating_sub(1)).map(|&(j, _)| j as usize));
            if set.len() < 3 {
                return None;
            }
            // Keep the members compatible with most of the set.
            let need = set.len() / 2;
            let core: Vec<usize> = set
                .iter()
                .copied()
                .filter(|&i| set.iter().filter(|&&j| j != i && c.get(i, j)).count() >= need)
                .collect();
            let mut t = fit(if core.len() >= 3 { &core } else { &set }, src, dst)?;
            for _ in 0..2 {
                let inl = inliers_of(&t, src, dst, thr2);
                if inl.len() < 3 {
                    break;
                }
                t = fit(&inl, src, dst)?;
            }
            let (sc, cnt) = score(&t, src, dst, thr2);
            Some((sc, cnt, t))
        })
        .collect();
    // Best score first; ties go to the earlier seed (deterministic).
    let mut order: Vec<usize> = (0..hypotheses.len()).collect();
    order.sort_by(|&a, &b| hypotheses[b].0.total_cmp(&hypotheses[a].0).then(a.cmp(&b)));
    let mut distinct: Vec<Hypothesis> = Vec::new();
    for k in order {
        let (score, inliers, model) = hypotheses[k];
        let same = |h: &Hypothesis| {
            let d = h.model.inverse() * model;
            d.rotation.angle() < SAME_ROTATION_RAD && d.translation.vector.norm() < SAME_TRANSLATION_M
        };
        if !distinct.iter().any(same) {
            distinct.push(Hypothesis { model, score, inliers });
        }
    }
    (distinct, seeds.len())
}

/// The best hypothesis as a report (`trials` counts the seeds).
pub fn register_consensus(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    p: &ConsensusParams,
) -> RansacReport<Isometry3<f64>> {
    consensus_with_report(src, dst, p).1
}

/// A report for `model`: its inliers among the used correspondences.
fn report_of(
    model: Option<Isometry3<f64>>,
    trials: usize,
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    p: &ConsensusParams,
    t0: Instant,
) -> RansacReport<Isometry3<f64>> {
    let n = src.len().min(dst.len()).min(MAX_CORRESPONDENCES);
    let thr2 = p.threshold_m * p.threshold_m;
    let inliers = model.map(|m| inliers_of(&m, &src[..n], &dst[..n], thr2)).unwrap_or_default();
    RansacReport {
        success: inliers.len() >= p.min_inliers.max(3),
        trials,
        inliers,
        model,
        seconds: t0.elapsed().as_secs_f64(),
    }
}

/// The distinct hypotheses and the best one's report, from one estimation.
pub fn consensus_with_report(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    p: &ConsensusParams,
) -> (Vec<Hypothesis>, RansacReport<Isometry3<f64>>) {
    let t0 = Instant::now();
    let (hyps, trials) = consensus_hypotheses(src, dst, p);
    let r = report_of(hyps.first().map(|h| h.model), trials, src, dst, p, t0);
    (hyps, r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn finds_a_motion_held_by_two_percent_of_the_matches() {
        // 2 % inliers among 1 500 matches spread over a room-sized box: the
        // regime where 3-point samples rarely hit three correct matches.
        let truth =
            Isometry3::from_parts(Translation3::new(0.5, -0.3, 0.8), UnitQuaternion::from_euler_angles(0.4, -0.2, 1.0));
        let mut rng = Rng::new(11);
        let mut src = Vec::new();
        let mut dst = Vec::new();
        for i in 0..1500 {
            let p = Vector3::new(rng.range(-2.0, 2.0), rng.range(-1.5, 1.5), rng.range(0.5, 3.5));
            src.push(p);
            if i % 50 == 0 {
                let noise = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.01;
                dst.push((truth * Point3::from(p)).coords + noise);
            } else {
                dst.push(Vector3::new(rng.range(-2.5, 2.5), rng.range(-2.0, 2.0), rng.range(0.0, 4.0)));
            }
        }
        let r = register_consensus(&src, &dst, &ConsensusParams::default());
        assert!(r.success);
        let err = r.model.unwrap().inverse() * truth;
        assert!(err.translation.vector.norm() < 0.03, "translation error {}", err.translation.vector.norm());
        assert!(err.rotation.angle() < 0.02, "rotation error {}", err.rotation.angle());
        assert!(r.inliers.len() >= 28, "{} inliers", r.inliers.len());
        // Deterministic.
        assert_eq!(register_consensus(&src, &dst, &ConsensusParams::default()).inliers, r.inliers);
        // Too few matches: a counted failure.
        assert!(!register_consensus(&src[..2], &dst[..2], &ConsensusParams::default()).success);
    }
}
