//! The TUM RGB-D benchmark's trajectory evaluation (Sturm et al. 2012,
//! `associate.py`, `evaluate_ate.py`, `evaluate_rpe.py`), so that figures
//! can be compared with published tables:
//!
//! - **association**: every (estimate, reference) pair of timestamps within
//!   `max_dt` (after adding `offset` to the estimate's), taken greedily by
//!   increasing time difference, each timestamp used once; unmatched poses
//!   on either side are left out and counted;
//! - **ATE**: the rigid motion (rotation and translation, no scale; Horn's
//!   closed form) that best maps the matched estimated positions onto the
//!   reference, then RMSE, mean, median, standard deviation, min and max of
//!   the position errors;
//! - **RPE**: for each matched pose i, the matched pose j nearest to
//!   `t_i + delta` seconds; the error of the estimated motion i→j against
//!   the reference's, RMSE of its translation (m) and rotation (degrees).
//!
//! Cost: association O((n + m) log m + candidates · log candidates), ATE
//! O(n), RPE O(n log n).

use crate::geometry::Pose;
use crate::io::trajectory::Stamped;
use crate::registration::ransac::kabsch;
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use serde::Serialize;

/// TUM's `associate.py` default: 20 ms.
pub const MAX_DT_S: f64 = 0.02;
/// `evaluate_rpe.py`'s default step: one second.
pub const RPE_DELTA_S: f64 = 1.0;

/// Matched (estimate index, reference index) pairs, in estimate time order.
pub fn associate(est: &[Stamped], reference: &[Stamped], offset_s: f64, max_dt_s: f64) -> Vec<(usize, usize)> {
    let mut ref_order: Vec<usize> = (0..reference.len()).collect();
    ref_order.sort_by(|&a, &b| reference[a].timestamp.total_cmp(&reference[b].timestamp));
    let ref_t: Vec<f64> = ref_order.iter().map(|&k| reference[k].timestamp).collect();
    let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
    for (i, e) in est.iter().enumerate() {
        let t = e.timestamp + offset_s;
        let lo = ref_t.partition_point(|&r| r < t - max_dt_s);
        for (k, &r) in ref_t.iter().enumerate().skip(lo) {
            if r > t + max_dt_s {
                break;
            }
            candidates.push(((r - t).abs(), i, ref_order[k]));
        }
    }
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let (mut est_used, mut ref_used) = (vec![false; est.len()], vec![false; reference.len()]);
    let mut pairs = Vec::new();
    for (_, i, j) in candidates {
        if !est_used[i] && !ref_used[j] {
            est_used[i] = true;
            ref_used[j] = true;
            pairs.push((i, j));
        }
    }
    pairs.sort_by(|a, b| est[a.0].timestamp.total_cmp(&est[b.0].timestamp));
    pairs
}

/// Summary statistics of a list of errors, as `evaluate_ate.py` prints them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ErrorStats {
    pub rmse: f64,
    pub mean: f64,
    pub median: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
}

impl ErrorStats {
    fn of(errors: &[f64]) -> Option<ErrorStats> {
        if errors.is_empty() {
            return None;
        }
        let n = errors.len() as f64;
        let mean = errors.iter().sum::<f64>() / n;
        let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
        Some(ErrorStats {
            rmse,
            mean,
            median: crate::util::stats::median(&mut errors.to_vec()),
            std: (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt(),
            min: errors.iter().cloned().fold(f64::INFINITY, f64::min),
            max: errors.iter().cloned().fold(0.0, f64::max),
        })
    }
}

/// A trajectory scored the TUM benchmark's way.
#[derive(Debug, Clone, Serialize)]
pub struct TumEvaluation {
    /// Estimated poses, reference poses, and the pairs matched between them.
    pub estimated: usize,
    pub reference: usize,
    pub matched: usize,
    /// Estimated poses with no reference pose within `max_dt_s` (left out).
    pub estimated_unmatched: usize,
    pub max_dt_s: f64,
    pub offset_s: f64,
    /// Position error after the rigid alignment (metres).
    pub ate_m: ErrorStats,
    /// Relative pose error over `rpe_delta_s` (none when the matched poses span less).
    pub rpe_delta_s: f64,
    pub rpe_pairs: usize,
    pub rpe_trans_m: Option<ErrorStats>,
    pub rpe_rot_deg: Option<ErrorStats>,
    /// The alignment applied to the estimate (reference_from_estimate, 4×4 row-major).
    pub alignment: [[f64; 4]; 4],
}

/// Score `est` against `reference` (both world_from_camera with timestamps).
/// `None` when fewer than three poses match.
pub fn evaluate(est: &[Stamped], reference: &[Stamped], offset_s: f64, max_dt_s: f64) -> Option<TumEvaluation> {
    let pairs = associate(est, reference, offset_s, max_dt_s);
    if pairs.len() < 3 {
        return None;
    }
    let a: Vec<Vector3<f64>> = pairs.iter().map(|&(i, _)| est[i].pose.translation.vector).collect();
    let b: Vec<Vector3<f64>> = pairs.iter().map(|&(_, j)| reference[j].pose.translation.vector).collect();
    // Collinear positions have no unique rotation: align the centroids only.
    let align = kabsch(&a, &b).unwrap_or_else(|| {
        let c = |v: &[Vector3<f64>]| v.iter().sum::<Vector3<f64>>() / v.len() as f64;
        Isometry3::from_parts((c(&b) - c(&a)).into(), UnitQuaternion::identity())
    });
    let ate: Vec<f64> = a.iter().zip(&b).map(|(p, q)| ((align * Point3::from(*p)).coords - q).norm()).collect();
    let times: Vec<f64> = pairs.iter().map(|&(i, _)| est[i].timestamp).collect();
    let (mut rpe_t, mut rpe_r) = (Vec::new(), Vec::new());
    for (k, &(i, j)) in pairs.iter().enumerate() {
        let target = times[k] + RPE_DELTA_S;
        let m = times.partition_point(|&t| t < target);
        // The matched pose nearest to t + delta, on either side of it.
        let best = [m.checked_sub(1), Some(m)]
            .into_iter()
            .flatten()
            .filter(|&c| c > k && c < pairs.len())
            .min_by(|&x, &y| (times[x] - target).abs().total_cmp(&(times[y] - target).abs()));
        let Some(l) = best else { continue };
        if times[l] - times[k] < 0.5 * RPE_DELTA_S {
            continue;
        }
        let (i2, j2) = pairs[l];
        let de: Pose = est[i].pose.inverse() * est[i2].pose;
        let dr: Pose = reference[j].pose.inverse() * reference[j2].pose;
        let e = dr.inverse() * de;
        rpe_t.push(e.translation.vector.norm());
        rpe_r.push(e.rotation.angle().to_degrees());
    }
    let m = align.to_homogeneous();
    Some(TumEvaluation {
        estimated: est.len(),
        reference: reference.len(),
        matched: pairs.len(),
        estimated_unmatched: est.len() - pairs.len(),
        max_dt_s,
        offset_s,
        ate_m: ErrorStats::of(&ate)?,
        rpe_delta_s: RPE_DELTA_S,
        rpe_pairs: rpe_t.len(),
        rpe_trans_m: ErrorStats::of(&rpe_t),
        rpe_rot_deg: ErrorStats::of(&rpe_r),
        alignment: std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)])),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    fn circle(n: usize, t0: f64, dt: f64) -> Vec<Stamped> {
        (0..n)
            .map(|k| {
                let t = t0 + k as f64 * dt;
                let a = 0.4 * t;
                Stamped {
                    timestamp: t,
                    pose: Pose::from_parts(
                        Translation3::new(a.cos(), a.sin(), 0.1 * t),
                        UnitQuaternion::from_euler_angles(0.1 * a, 0.0, a),
                    ),
                }
            })
            .collect()
    }

    #[test]
    fn association_is_one_to_one_within_the_limit_and_counts_the_rest() {
        // Reference at 100 Hz from t = 0.5 s; estimate at 30 Hz from 0: the
        // frames before 0.48 s have no reference within 20 ms.
        let reference = circle(500, 0.5, 0.01);
        let est = circle(150, 0.0, 1.0 / 30.0);
        let pairs = associate(&est, &reference, 0.0, MAX_DT_S);
        let first_matchable = est.iter().filter(|e| e.timestamp < 0.48).count();
        assert_eq!(pairs.len(), est.len() - first_matchable);
        let mut used: Vec<usize> = pairs.iter().map(|p| p.1).collect();
        used.sort();
        used.dedup();
        assert_eq!(used.len(), pairs.len(), "a reference pose is used once");
        for &(i, j) in &pairs {
            assert!((est[i].timestamp - reference[j].timestamp).abs() <= 0.005 + 1e-9, "nearest at 100 Hz");
        }
    }

    #[test]
    fn ate_is_zero_up_to_a_rigid_motion_and_sees_a_bump() {
        let reference = circle(400, 0.0, 0.01);
        let g =
            Isometry3::from_parts(Translation3::new(2.0, -1.0, 0.5), UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0));
        // Estimate stamps on the reference's (every third), so each matched
        // pair is the same instant.
        let est: Vec<Stamped> =
            circle(120, 0.0, 0.03).into_iter().map(|s| Stamped { timestamp: s.timestamp, pose: g * s.pose }).collect();
        let r = evaluate(&est, &reference, 0.0, MAX_DT_S).expect("matched");
        assert_eq!(r.matched, 120);
        assert!(r.ate_m.rmse < 1e-9, "{r:?}");
        assert!(r.rpe_trans_m.as_ref().unwrap().rmse < 1e-9 && r.rpe_pairs > 80, "{r:?}");
        // One pose 5 cm off: the RMSE sees it, the median does not.
        let mut bumped = est.clone();
        bumped[60].pose.translation.vector += g.rotation * Vector3::new(0.05, 0.0, 0.0);
        let r = evaluate(&bumped, &reference, 0.0, MAX_DT_S).unwrap();
        assert!((r.ate_m.max - 0.05).abs() < 0.005 && r.ate_m.median < 0.002, "{r:?}");
        assert!((r.ate_m.rmse - 0.05 / (120f64).sqrt()).abs() < 0.002, "{r:?}");
    }

    #[test]
    fn too_few_matches_are_no_evaluation() {
        let reference = circle(10, 100.0, 0.01);
        let est = circle(10, 0.0, 0.01);
        assert!(evaluate(&est, &reference, 0.0, MAX_DT_S).is_none());
        // The same with the offset that lines them up.
        assert_eq!(evaluate(&est, &reference, 100.0, MAX_DT_S).unwrap().matched, 10);
    }
}
