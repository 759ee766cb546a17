//! Ground truth for a scene's fragments from its poses, with the protocol's
//! rules (3dmatch-toolbox `getGtInfoLog.m`): for every pair i < j,
//! `T_ij = inv(P_i)·P_j`; both clouds downsampled on a 1 cm grid; the pair
//! exists when ≥ 30 % of fragment i's points have a neighbour of the aligned
//! fragment j within 0.03 m; its information matrix `Λ = Σ GᵀG`,
//! `G = [I₃ | −[q]×]`, sums over up to 5000 of i's points `q` with a
//! neighbour within 0.006 m (evenly spaced when there are more).
//! Cost: O(pairs · points) neighbour queries (k-d trees, parallel over pairs).

use crate::descriptor::handcrafted::voxel_downsample;
use crate::eval::registration::InfoEntry;
use crate::geometry::Pose;
use crate::io::trajectory::LogEntry;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Matrix3x6, Matrix6, Point3, Vector3};
use rayon::prelude::*;

pub const GT_VOXEL_M: f64 = 0.01;
pub const OVERLAP_DISTANCE_M: f64 = 0.03;
pub const MIN_OVERLAP: f64 = 0.3;
pub const CORRESPONDENCE_DISTANCE_M: f64 = 0.006;
pub const MAX_CORRESPONDENCES: usize = 5000;

fn bounds(points: impl Iterator<Item = Vector3<f64>>) -> (Vector3<f64>, Vector3<f64>) {
    points.fold((Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY)), |(lo, hi), p| {
        (lo.inf(&p), hi.sup(&p))
    })
}

fn skew(q: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -q.z, q.y, q.z, 0.0, -q.x, -q.y, q.x, 0.0)
}

/// `Σ GᵀG` over `points`, `G = [I | −[q]×]`.
pub fn information(points: &[Vector3<f64>]) -> Matrix6<f64> {
    let mut m = Matrix6::zeros();
    for q in points {
        let mut g = Matrix3x6::zeros();
        g.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
        g.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-skew(q)));
        m += g.transpose() * g;
    }
    m
}

/// gt.log and gt.info entries for fragments with clouds (fragment
/// coordinates) and `world_from_fragment` poses, for pairs whose overlap is
/// at least `min_overlap` (the protocol: `MIN_OVERLAP`); also each pair's overlap.
pub fn ground_truth(
    clouds: &[Vec<[f32; 3]>],
    poses: &[Pose],
    min_overlap: f64,
) -> (Vec<LogEntry>, Vec<InfoEntry>, Vec<f64>) {
    let n = clouds.len();
    let down: Vec<Vec<Vector3<f64>>> = clouds.par_iter().map(|c| voxel_downsample(c, GT_VOXEL_M)).collect();
    let pairs: Vec<(usize, usize)> = (0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))).collect();
    let found: Vec<Option<(LogEntry, InfoEntry, f64)>> = pairs
        .par_iter()
        .map(|&(i, j)| {
            if down[i].is_empty() || down[j].is_empty() {
                return None;
            }
            let t = poses[i].inverse() * poses[j];
            let moved: Vec<[f32; 3]> = down[j]
                .iter()
                .map(|q| {
                    let p = t * Point3::from(*q);
                    [p.x as f32, p.y as f32, p.z as f32]
                })
                .collect();
            // Cheap rejections first: disjoint bounding boxes, then the
            // overlap of every 16th point far below the threshold.
            let (lo, hi) = bounds(moved.iter().map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)));
            let (lo_i, hi_i) = bounds(down[i].iter().copied());
            let m = Vector3::repeat(OVERLAP_DISTANCE_M);
            if (0..3).any(|k| lo[k] - m[k] > hi_i[k] || lo_i[k] - m[k] > hi[k]) {
                return None;
            }
            let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&moved).ok()?;
            let near = |p: &Vector3<f64>| {
                let q = [p.x as f32, p.y as f32, p.z as f32];
                tree.query(&q).nearest_one::<SquaredEuclidean<f32>>().execute().distance as f64
            };
            let sampled: Vec<&Vector3<f64>> = down[i].iter().step_by(16).collect();
            let est = sampled.iter().filter(|p| near(p) <= OVERLAP_DISTANCE_M * OVERLAP_DISTANCE_M).count() as f64
                / sampled.len().max(1) as f64;
            if est < 0.5 * min_overlap {
                return None;
            }
            let mut close = 0usize;
            let mut corr = Vec::new();
            for p in &down[i] {
                let q = [p.x as f32, p.y as f32, p.z as f32];
                let d2 = tree.query(&q).nearest_one::<SquaredEuclidean<f32>>().execute().distance as f64;
                if d2 <= OVERLAP_DISTANCE_M * OVERLAP_DISTANCE_M {
                    close += 1;
                }
                if d2 <= CORRESPONDENCE_DISTANCE_M * CORRESPONDENCE_DISTANCE_M {
                    corr.push(*p);
                }
            }
            let overlap = close as f64 / down[i].len() as f64;
            if overlap < min_overlap {
                return None;
            }
            if corr.len() > MAX_CORRESPONDENCES {
                let step = corr.len() as f64 / MAX_CORRESPONDENCES as f64;
                corr = (0..MAX_CORRESPONDENCES).map(|k| corr[(k as f64 * step) as usize]).collect();
            }
            let log = LogEntry { i, j, n, matrix: t.to_homogeneous() };
            let info = InfoEntry { i, j, n, info: information(&corr) };
            Some((log, info, overlap))
        })
        .collect();
    let mut logs = Vec::new();
    let mut infos = Vec::new();
    let mut overlaps = Vec::new();
    for (l, i, o) in found.into_iter().flatten() {
        logs.push(l);
        infos.push(i);
        overlaps.push(o);
    }
    (logs, infos, overlaps)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn overlapping_fragments_get_an_entry_and_disjoint_ones_none() {
        // A 1 m × 1 m floor seen by three fragments: 0 and 1 overlap fully,
        // 2 is moved away; each cloud in its own fragment frame.
        let floor: Vec<Vector3<f64>> =
            (0..100).flat_map(|i| (0..100).map(move |j| Vector3::new(0.01 * i as f64, 0.01 * j as f64, 0.0))).collect();
        let poses = [
            Pose::identity(),
            Pose::from_parts(Translation3::new(0.1, 0.0, 0.5), UnitQuaternion::from_euler_angles(0.2, 0.0, 0.3)),
            Pose::from_parts(Translation3::new(5.0, 0.0, 0.0), UnitQuaternion::identity()),
        ];
        let world_floor = |k: usize| -> Vec<[f32; 3]> {
            let shift = if k == 2 { Vector3::new(5.0, 0.0, 0.0) } else { Vector3::zeros() };
            floor
                .iter()
                .map(|p| {
                    let q = poses[k].inverse() * Point3::from(p + shift);
                    [q.x as f32, q.y as f32, q.z as f32]
                })
                .collect()
        };
        let clouds: Vec<Vec<[f32; 3]>> = (0..3).map(world_floor).collect();
        let (logs, infos, overlaps) = ground_truth(&clouds, &poses, MIN_OVERLAP);
        assert_eq!(logs.len(), 1);
        assert_eq!((logs[0].i, logs[0].j), (0, 1));
        assert!(overlaps[0] > 0.95);
        let t = poses[0].inverse() * poses[1];
        assert!((logs[0].matrix - t.to_homogeneous()).abs().max() < 1e-12);
        // Λ(1,1) counts the correspondences (capped at 5000).
        assert_eq!(infos[0].info[(0, 0)], 5000.0);
        assert!((infos[0].info - infos[0].info.transpose()).abs().max() < 1e-9);
    }
}
