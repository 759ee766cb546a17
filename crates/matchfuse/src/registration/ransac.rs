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
    /// The inlier count when the model may beat `bar` inliers; `None` when
    /// a partial count already shows it will not (a bail-out test, Capel
    /// 2005). The default always counts everything.
    fn count_inliers_above(&self, model: &Self::Model, thr2: f64, scratch: &mut [f64], _bar: usize) -> Option<usize> {
        Some(self.count_inliers(model, thr2, scratch))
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

/// 3DMatch's trial budget.
pub const MAX_TRIALS: usize = 50_000;

impl Default for RansacParams {
    /// 3DMatch's registration settings: 0.05 m, 50 000 trials, 0.99.
    fn default() -> Self {
        RansacParams { threshold: 0.05, max_trials: MAX_TRIALS, confidence: 0.99, seed: 1, min_inliers: 3 }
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
        // A hypothesis must beat the best of the batches before to matter.
        let bar = best.as_ref().map_or(0, |b| b.0);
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
                        let Some(c) = e.count_inliers_above(&m, thr2, res, bar) else { continue };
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
    src: &'a [Vector3<f64>],
    dst: &'a [Vector3<f64>],
    /// Edge-length pre-check: every pair of sample points must have
    /// `min(l_src, l_dst) ≥ similarity · max(l_src, l_dst)` (Open3D: 0.9).
    edge_similarity: f64,
    /// The correspondences as f32 columns (source x, y, z, destination
    /// x, y, z), centred on the destination's mean: scoring a hypothesis is
    /// one vectorised pass over them (8 lanes with AVX2), which is what
    /// RANSAC spends its time on when it sees thousands of matches.
    columns: [Vec<f32>; 6],
    /// The same columns in a fixed random order, for scoring: any prefix
    /// is a random sample of the correspondences (the bail-out test).
    shuffled: [Vec<f32>; 6],
    centre: Vector3<f64>,
}

/// The bail-out test scores the first 1/`BAIL_FRACTION` of the shuffled
/// correspondences and gives up on a hypothesis whose count there is below
/// `BAIL_RATIO` of what the best so far would have there. It runs only when
/// that expectation is at least `BAIL_MIN_EXPECTED` inliers, so a model as
/// good as the best falls below the bar with a probability of a few
/// percent, and a clearly better one practically never.
const BAIL_FRACTION: usize = 8;
const BAIL_RATIO: f64 = 0.5;
const BAIL_MIN_EXPECTED: f64 = 8.0;

/// Inliers among `k0..k1` of the columns under the centred model `(r, t)`.
fn count_range(c: &[Vec<f32>; 6], r: &[f32; 9], t: [f32; 3], thr2: f32, k0: usize, k1: usize) -> usize {
    let [sx, sy, sz, dx, dy, dz] = c;
    // Slices of one length: the loop runs without bounds checks.
    let (sx, sy, sz, dx, dy, dz) = (&sx[k0..k1], &sy[k0..k1], &sz[k0..k1], &dx[k0..k1], &dy[k0..k1], &dz[k0..k1]);
    let n = sx.len();
    let (sy, sz, dx, dy, dz) = (&sy[..n], &sz[..n], &dx[..n], &dy[..n], &dz[..n]);
    let mut count = 0u32;
    for k in 0..n {
        let (x, y, z) = (sx[k], sy[k], sz[k]);
        let ex = r[0] * x + r[1] * y + r[2] * z + t[0] - dx[k];
        let ey = r[3] * x + r[4] * y + r[5] * z + t[1] - dy[k];
        let ez = r[6] * x + r[7] * y + r[8] * z + t[2] - dz[k];
        count += (ex * ex + ey * ey + ez * ez <= thr2) as u32;
    }
    count as usize
}

impl RigidEstimator<'_> {
    /// The model in the centred f32 columns: with both clouds shifted by
    /// the same `c`, `R·s + t − d` is `R·(s − c) + (t + R·c − c) − (d − c)`.
    fn centred(&self, m: &Isometry3<f64>) -> ([f32; 9], [f32; 3]) {
        let r = m.rotation.to_rotation_matrix().into_inner();
        let t = m.translation.vector + r * self.centre - self.centre;
        (std::array::from_fn(|k| r[(k / 3, k % 3)] as f32), [t.x as f32, t.y as f32, t.z as f32])
    }
}

impl<'a> RigidEstimator<'a> {
    pub fn new(src: &'a [Vector3<f64>], dst: &'a [Vector3<f64>], edge_similarity: f64) -> Self {
        assert_eq!(src.len(), dst.len(), "one destination per source point");
        let centre =
            if dst.is_empty() { Vector3::zeros() } else { dst.iter().sum::<Vector3<f64>>() / dst.len() as f64 };
        let column = |pts: &[Vector3<f64>], axis: usize, c: f64| pts.iter().map(|p| (p[axis] - c) as f32).collect();
        let columns: [Vec<f32>; 6] = [
            column(src, 0, centre.x),
            column(src, 1, centre.y),
            column(src, 2, centre.z),
            column(dst, 0, centre.x),
            column(dst, 1, centre.y),
            column(dst, 2, centre.z),
        ];
        let mut order: Vec<usize> = (0..src.len()).collect();
        let mut rng = Rng::new(0x5eed);
        for i in (1..order.len()).rev() {
            order.swap(i, rng.below(i + 1));
        }
        let shuffled = std::array::from_fn(|c| order.iter().map(|&i| columns[c][i]).collect());
        RigidEstimator { src, dst, edge_similarity, columns, shuffled, centre }
    }
}

impl Estimator for RigidEstimator<'_> {
    type Model = Isometry3<f64>;

    fn len(&self) -> usize {
        self.src.len()
    }

    fn sample_size(&self) -> usize {
        3
    }

    /// On the f32 columns: most draws fail this test, so it runs far more
    /// often than a hypothesis is scored.
    fn extend_ok(&self, s: &[usize]) -> bool {
        let Some((&last, before)) = s.split_last() else { return true };
        let sim2 = (self.edge_similarity * self.edge_similarity) as f32;
        let [sx, sy, sz, dx, dy, dz] = &self.columns;
        let len2 = |x: &[f32], y: &[f32], z: &[f32], a: usize, b: usize| {
            let (u, v, w) = (x[a] - x[b], y[a] - y[b], z[a] - z[b]);
            u * u + v * v + w * w
        };
        before.iter().all(|&a| {
            let ls = len2(sx, sy, sz, a, last);
            let ld = len2(dx, dy, dz, a, last);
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

    /// One vectorised pass over the centred f32 columns.
    fn count_inliers(&self, m: &Isometry3<f64>, thr2: f64, _scratch: &mut [f64]) -> usize {
        let (r, t) = self.centred(m);
        count_range(&self.shuffled, &r, t, thr2 as f32, 0, self.src.len())
    }

    fn count_inliers_above(&self, m: &Isometry3<f64>, thr2: f64, _scratch: &mut [f64], bar: usize) -> Option<usize> {
        let (r, t) = self.centred(m);
        let n = self.src.len();
        let head = n / BAIL_FRACTION;
        let expected = bar as f64 * head as f64 / n as f64;
        if expected < BAIL_MIN_EXPECTED {
            return Some(count_range(&self.shuffled, &r, t, thr2 as f32, 0, n));
        }
        let first = count_range(&self.shuffled, &r, t, thr2 as f32, 0, head);
        if (first as f64) < BAIL_RATIO * expected {
            return None;
        }
        Some(first + count_range(&self.shuffled, &r, t, thr2 as f32, head, n))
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
        let e = RigidEstimator::new(&src, &dst, 0.9);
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
        let e2 = RigidEstimator::new(&src[..2], &dst[..2], 0.9);
        assert!(!ransac(&e2, &RansacParams::default()).success);
    }

    #[test]
    fn the_vectorised_count_agrees_with_the_residuals() {
        // Far from the origin (as world coordinates are), so the centring
        // of the f32 columns matters.
        let truth = Isometry3::from_parts(
            Translation3::new(40.0, -25.0, 3.0),
            UnitQuaternion::from_euler_angles(0.1, 0.2, 2.5),
        );
        let (mut src, dst) = correspondences(9, &truth, 3000, [1.5, 1.5], [1.5, 1.5], |i| i % 3 == 0);
        let shift = Vector3::new(100.0, 50.0, -20.0);
        src.iter_mut().for_each(|s| *s += shift);
        let model = truth * Translation3::from(-shift);
        let e = RigidEstimator::new(&src, &dst, 0.9);
        let mut res = vec![0.0; src.len()];
        for thr in [0.005f64, 0.02, 0.05, 0.5] {
            e.residuals2(&model, &mut res);
            // Residuals within 1e-6 of the threshold may fall either way in f32.
            let sure = res.iter().filter(|&&r| r <= thr * thr - 1e-6).count();
            let maybe = res.iter().filter(|&&r| r <= thr * thr + 1e-6).count();
            let fast = e.count_inliers(&model, thr * thr, &mut res);
            assert!((sure..=maybe).contains(&fast), "threshold {thr}: {fast} not in {sure}..={maybe}");
        }
        assert!(e.count_inliers(&model, 0.05 * 0.05, &mut res) >= 990, "the 1 000 inliers (5 mm noise) are found");
        // The pre-check on the f32 columns: a rigid triple passes, a stretched one fails.
        let (a, b, c) = (0usize, 3usize, 6usize);
        assert!(e.extend_ok(&[a, b, c]));
        let mut stretched = dst.clone();
        stretched[b] = dst[a] + (dst[b] - dst[a]) * 1.5;
        assert!(!RigidEstimator::new(&src, &stretched, 0.9).extend_ok(&[a, b]));
    }

    /// The bail-out test: the true model, and a slightly worse one, are
    /// counted in full against a bar at their own level; a wrong model is
    /// given up on; with no bar everything is counted.
    #[test]
    fn the_bail_out_gives_up_on_bad_models_only() {
        let truth =
            Isometry3::from_parts(Translation3::new(0.3, -0.2, 0.1), UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3));
        let (src, dst) = correspondences(4, &truth, 8000, [1.5, 1.5], [1.5, 1.5], |i| i % 20 == 0);
        let e = RigidEstimator::new(&src, &dst, 0.9);
        let mut res = vec![0.0; src.len()];
        let thr2 = 0.05 * 0.05;
        let full = e.count_inliers(&truth, thr2, &mut res);
        assert!(full >= 395, "{full} of the 400 inliers");
        assert_eq!(e.count_inliers_above(&truth, thr2, &mut res, full), Some(full));
        let nudged = Translation3::new(0.046, 0.0, 0.0) * truth;
        let n = e.count_inliers(&nudged, thr2, &mut res);
        assert!(n < full && n > full / 2, "{n}");
        assert_eq!(e.count_inliers_above(&nudged, thr2, &mut res, full), Some(n));
        let wrong = Translation3::new(0.5, 0.0, 0.0) * truth;
        assert_eq!(e.count_inliers_above(&wrong, thr2, &mut res, full), None);
        let w = e.count_inliers(&wrong, thr2, &mut res);
        assert_eq!(e.count_inliers_above(&wrong, thr2, &mut res, 0), Some(w));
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
        let e = RigidEstimator::new(&src, &dst, 0.9);
        let r = ransac(&e, &RansacParams::default());
        assert!(r.success && r.trials <= 50_000);
        let err = r.model.unwrap().inverse() * truth;
        assert!(err.translation.vector.norm() < 0.02, "translation error {}", err.translation.vector.norm());
        assert!(r.inliers.len() >= 19, "{} inliers", r.inliers.len());
    }
}
