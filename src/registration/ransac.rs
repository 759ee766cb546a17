//! A generic RANSAC (Fischler & Bolles 1981) with adaptive termination,
//! hypotheses evaluated in parallel (rayon) in seeded batches, and the rigid
//! Kabsch/Umeyama estimator over 3-D correspondences with a cheap
//! edge-length consistency pre-check (rigid motions preserve distances).
//! The same seed gives the same result for any thread count.

use crate::util::rng::Rng;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use std::time::Instant;

/// A model estimator for RANSAC.
pub trait Estimator: Sync {
    type Model: Clone + Send;
    /// Data points.
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Minimal sample size.
    fn sample_size(&self) -> usize;
    /// A cheap test, run as a sample grows, that its last element is
    /// consistent with the ones before it (which passed already), so that
    /// the sample can give a sensible model (default: yes).
    fn extend_ok(&self, _sample: &[usize]) -> bool {
        true
    }
    /// Models from a (minimal or larger) sample.
    fn estimate(&self, sample: &[usize]) -> Vec<Self::Model>;
    /// Squared residual of every data point under `model`.
    fn residuals2(&self, model: &Self::Model, out: &mut [f64]);
    /// How many data points have a squared residual ≤ `thr2` (`scratch`
    /// holds `len()` values); estimators may count faster than through
    /// `residuals2`, since this is what every hypothesis costs.
    fn count_inliers(&self, model: &Self::Model, thr2: f64, scratch: &mut [f64]) -> usize {
        self.residuals2(model, scratch);
        scratch.iter().filter(|&&r| r <= thr2).count()
    }
}

#[derive(Debug, Clone, Copy)]
pub struct RansacParams {
    /// Inlier threshold (residual, not squared).
    pub threshold: f64,
    pub max_trials: usize,
    pub confidence: f64,
    pub seed: u64,
    /// Minimum inliers for success.
    pub min_inliers: usize,
}

impl Default for RansacParams {
    /// 3DMatch's registration settings: 0.05 m, 50 000 trials, 0.99.
    fn default() -> Self {
        RansacParams { threshold: 0.05, max_trials: 50_000, confidence: 0.99, seed: 1, min_inliers: 3 }
    }
}

#[derive(Debug, Clone)]
pub struct RansacReport<M> {
    pub success: bool,
    pub trials: usize,
    pub inliers: Vec<usize>,
    pub model: Option<M>,
    pub seconds: f64,
}

/// Trials per parallel batch (adaptive termination is checked between batches).
const BATCH: usize = 256;

/// Draws per trial (as OpenCV's RANSAC redraws a sample its subset check
/// rejects): a trial is a scored hypothesis, so the trial budget is not
/// spent on samples the cheap check throws away. Each element is redrawn
/// until it agrees with the ones before it. With 1 % of matches correct,
/// most random triples fail the edge-length check; counting those as trials
/// left a few hundred scored hypotheses out of 50 000 and made
/// registration a lottery. A trial whose draws run out scores nothing.
const MAX_DRAWS: usize = 1000;

/// Run RANSAC, then refit the winner on its inliers (once).
pub fn ransac<E: Estimator>(e: &E, p: &RansacParams) -> RansacReport<E::Model> {
    let t0 = Instant::now();
    let n = e.len();
    let k = e.sample_size();
    if n < k {
        return RansacReport { success: false, trials: 0, inliers: Vec::new(), model: None, seconds: 0.0 };
    }
    let thr2 = p.threshold * p.threshold;
    let mut best: Option<(usize, E::Model)> = None;
    let mut needed = p.max_trials;
    let mut done = 0;
    while done < needed.min(p.max_trials) {
        let count = BATCH.min(p.max_trials - done);
        let batch: Vec<Option<(usize, E::Model)>> = (done..done + count)
            .into_par_iter()
            .map_init(
                || vec![0f64; n],
                |res, trial| {
                    let mut rng = Rng::substream(p.seed, trial as u64);
                    // Each element is drawn until it passes the pre-check
                    // against the ones before it.
                    let mut sample = Vec::with_capacity(k);
                    let mut draws = 0;
                    while sample.len() < k {
                        if draws == MAX_DRAWS {
                            return None;
                        }
                        draws += 1;
                        let i = rng.below(n);
                        if sample.contains(&i) {
                            continue;
                        }
                        sample.push(i);
                        if !e.extend_ok(&sample) {
                            sample.pop();
                        }
                    }
                    let mut best: Option<(usize, E::Model)> = None;
                    for m in e.estimate(&sample) {
                        let c = e.count_inliers(&m, thr2, res);
                        if best.as_ref().is_none_or(|b| c > b.0) {
                            best = Some((c, m));
                        }
                    }
                    best
                },
            )
            .collect();
        // The first best in trial order, so results do not depend on threads.
        for (c, m) in batch.into_iter().flatten() {
            if best.as_ref().is_none_or(|b| c > b.0) {
                best = Some((c, m));
            }
        }
        done += count;
        if let Some((c, _)) = &best {
            let w = *c as f64 / n as f64;
            let denom = (1.0 - w.powi(k as i32)).ln();
            if w > 0.0 && denom < 0.0 {
                needed = ((1.0 - p.confidence).ln() / denom).ceil().max(1.0) as usize;
            }
        }
    }
    let Some((_, model)) = best else {
        return RansacReport {
            success: false,
            trials: done,
            inliers: Vec::new(),
            model: None,
            seconds: t0.elapsed().as_secs_f64(),
        };
    };
    let mut res = vec![0f64; n];
    e.residuals2(&model, &mut res);
    let mut inliers: Vec<usize> = (0..n).filter(|&i| res[i] <= thr2).collect();
    let mut model = model;
    // Least-squares refit on the inliers, kept when it does not lose inliers.
    if inliers.len() > k {
        if let Some(m) = e.estimate(&inliers).into_iter().next() {
            e.residuals2(&m, &mut res);
            let refit: Vec<usize> = (0..n).filter(|&i| res[i] <= thr2).collect();
            if refit.len() >= inliers.len() {
                model = m;
                inliers = refit;
            }
        }
    }
    RansacReport {
        success: inliers.len() >= p.min_inliers.max(k),
        trials: done,
        inliers,
        model: Some(model),
        seconds: t0.elapsed().as_secs_f64(),
    }
}

/// Least-squares rigid transform `dst ≈ T·src` (Kabsch/Umeyama without
/// scale); None for degenerate (collinear) input.
pub fn kabsch(src: &[Vector3<f64>], dst: &[Vector3<f64>]) -> Option<Isometry3<f64>> {
    let n = src.len();
    if n < 3 || dst.len() != n {
        return None;
    }
    let cs = src.iter().sum::<Vector3<f64>>() / n as f64;
    let cd = dst.iter().sum::<Vector3<f64>>() / n as f64;
    let mut h = Matrix3::zeros();
    for (s, d) in src.iter().zip(dst) {
        h += (s - cs) * (d - cd).transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let sv = svd.singular_values;
    if sv[1] < 1e-12 * sv[0].max(1e-300) {
        return None; // collinear
    }
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = vt.transpose() * d * u.transpose();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = cd - rot * cs;
    Some(Isometry3::from_parts(Translation3::from(t), rot))
}

/// Rigid registration from 3-D correspondences `src[i] ↔ dst[i]`.
pub struct RigidEstimator<'a> {
    pub src: &'a [Vector3<f64>],
    pub dst: &'a [Vector3<f64>],
    /// Edge-length pre-check: every pair of sample points must have
    /// `min(l_src, l_dst) ≥ similarity · max(l_src, l_dst)` (Open3D: 0.9).
    pub edge_similarity: f64,
}

impl Estimator for RigidEstimator<'_> {
    type Model = Isometry3<f64>;

    fn len(&self) -> usize {
        self.src.len()
    }

    fn sample_size(&self) -> usize {
        3
    }

    fn extend_ok(&self, s: &[usize]) -> bool {
        let Some((&last, before)) = s.split_last() else { return true };
        let sim2 = self.edge_similarity * self.edge_similarity;
        before.iter().all(|&a| {
            let ls = (self.src[a] - self.src[last]).norm_squared();
            let ld = (self.dst[a] - self.dst[last]).norm_squared();
            ls.min(ld) >= sim2 * ls.max(ld)
        })
    }

    fn estimate(&self, s: &[usize]) -> Vec<Isometry3<f64>> {
        let src: Vec<Vector3<f64>> = s.iter().map(|&i| self.src[i]).collect();
        let dst: Vec<Vector3<f64>> = s.iter().map(|&i| self.dst[i]).collect();
        kabsch(&src, &dst).into_iter().collect()
    }

    fn residuals2(&self, m: &Isometry3<f64>, out: &mut [f64]) {
        for ((o, s), d) in out.iter_mut().zip(self.src).zip(self.dst) {
            *o = (m * Point3::from(*s) - Point3::from(*d)).norm_squared();
        }
    }

    /// The rotation as a matrix applied to each pair: no quaternion
    /// rotation and no stored residual per point.
    fn count_inliers(&self, m: &Isometry3<f64>, thr2: f64, _scratch: &mut [f64]) -> usize {
        let r = m.rotation.to_rotation_matrix().into_inner();
        let t = m.translation.vector;
        self.src
            .iter()
            .zip(self.dst)
            .filter(|(s, d)| {
                let e = r * *s + t - *d;
                e.norm_squared() <= thr2
            })
            .count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` source points in the box ±`src_half` (x, y) × [0.5, 3] (z); a
    /// destination is the true motion plus 5 mm noise where `inlier(i)`,
    /// else a random point of the box ±`dst_half` × [0, 4].
    fn correspondences(
        seed: u64,
        truth: &Isometry3<f64>,
        n: usize,
        src_half: [f64; 2],
        dst_half: [f64; 2],
        inlier: impl Fn(usize) -> bool,
    ) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
        let mut rng = Rng::new(seed);
        let src: Vec<Vector3<f64>> = (0..n)
            .map(|_| {
                Vector3::new(
                    rng.range(-src_half[0], src_half[0]),
                    rng.range(-src_half[1], src_half[1]),
                    rng.range(0.5, 3.0),
                )
            })
            .collect();
        let dst = src
            .iter()
            .enumerate()
            .map(|(i, s)| {
                if inlier(i) {
                    (truth * Point3::from(*s)).coords + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.005
                } else {
                    Vector3::new(
                        rng.range(-dst_half[0], dst_half[0]),
                        rng.range(-dst_half[1], dst_half[1]),
                        rng.range(0.0, 4.0),
                    )
                }
            })
            .collect();
        (src, dst)
    }

    #[test]
    fn ransac_recovers_a_rigid_motion_among_outliers() {
        let truth =
            Isometry3::from_parts(Translation3::new(0.3, -0.2, 1.1), UnitQuaternion::from_euler_angles(0.3, -0.5, 1.2));
        // 70 % outliers.
        let (src, dst) = correspondences(3, &truth, 1000, [1.0, 1.0], [2.0, 2.0], |i| i % 10 >= 7);
        let e = RigidEstimator { src: &src, dst: &dst, edge_similarity: 0.9 };
        let r = ransac(&e, &RansacParams::default());
        assert!(r.success);
        let m = r.model.unwrap();
        let err = (m.inverse() * truth).translation.vector.norm();
        assert!(err < 0.01, "translation error {err}");
        assert!(r.inliers.len() >= 290 && r.inliers.len() <= 310, "{} inliers", r.inliers.len());
        assert!(r.trials < 50_000, "adaptive termination: {} trials", r.trials);
        // Deterministic.
        let again = ransac(&e, &RansacParams::default());
        assert_eq!(again.inliers, r.inliers);
        // Too few points: a counted failure, not a panic.
        let e2 = RigidEstimator { src: &src[..2], dst: &dst[..2], edge_similarity: 0.9 };
        assert!(!ransac(&e2, &RansacParams::default()).success);
    }

    #[test]
    fn samples_the_pre_check_rejects_do_not_spend_the_trial_budget() {
        // 1 % inliers among 2 000 matches, the regime of descriptor matches
        // between fragments: an all-inlier triple is one draw in a million,
        // so 50 000 draws find one with probability 0.05, while 50 000
        // hypotheses that passed the edge-length check hold several.
        // (Counting rejected draws as trials fails this test.)
        let truth =
            Isometry3::from_parts(Translation3::new(-0.4, 0.1, 0.6), UnitQuaternion::from_euler_angles(-0.2, 0.4, 0.9));
        let (src, dst) = correspondences(5, &truth, 2000, [2.0, 1.0], [2.5, 1.5], |i| i % 100 == 0);
        let e = RigidEstimator { src: &src, dst: &dst, edge_similarity: 0.9 };
        let r = ransac(&e, &RansacParams::default());
        assert!(r.success && r.trials <= 50_000);
        let err = r.model.unwrap().inverse() * truth;
        assert!(err.translation.vector.norm() < 0.02, "translation error {}", err.translation.vector.norm());
        assert!(r.inliers.len() >= 19, "{} inliers", r.inliers.len());
    }
}
