//! Hand-crafted baselines on the fragment's point cloud around each
//! keypoint (the paper gave them the same fused fragments):
//!
//! * **FPFH** (Rusu, Blodow & Beetz 2009): for each point the simplified
//!   point feature histogram (SPFH) of the Darboux-frame angles (α, φ, θ)
//!   to its neighbours within the feature radius, 11 bins each (33-d), then
//!   `FPFH(p) = SPFH(p) + 1/k · Σ SPFH(q)/‖p − q‖`. Computed on the cloud
//!   downsampled to `fpfh_voxel`, normals by PCA over `normal_radius`,
//!   oriented towards the fragment's camera (its origin).
//! * **Spin images** (Johnson & Hebert 1999): in the keypoint's normal
//!   frame, neighbours within the support radius vote, with bilinear
//!   weights, into (α = radial distance, β = signed height) bins, 9 × 17
//!   (153-d, PCL's default shape); compared after normalising to zero mean
//!   and unit norm, so the L2 distance ranks as the correlation coefficient
//!   does.
//!
//! Both use the 3DMatch patch's extent: support radius 0.15 m.
//! Cost: O(points · neighbours) for the SPFHs of a fragment (once), then
//! O(neighbours) per keypoint.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use std::collections::HashMap;

pub const SUPPORT_RADIUS_M: f64 = 0.15;
pub const FPFH_BINS: usize = 11;
pub const FPFH_DIM: usize = 3 * FPFH_BINS;
pub const SPIN_ALPHA_BINS: usize = 9;
pub const SPIN_BETA_BINS: usize = 17;
pub const SPIN_DIM: usize = SPIN_ALPHA_BINS * SPIN_BETA_BINS;

#[derive(Debug, Clone, Copy)]
pub struct HandcraftedParams {
    pub fpfh_voxel_m: f64,
    pub spin_voxel_m: f64,
    pub normal_radius_m: f64,
    pub support_radius_m: f64,
}

impl Default for HandcraftedParams {
    fn default() -> Self {
        HandcraftedParams {
            fpfh_voxel_m: 0.02,
            spin_voxel_m: 0.01,
            normal_radius_m: 0.05,
            support_radius_m: SUPPORT_RADIUS_M,
        }
    }
}

/// A cloud with normals and a k-d tree over it.
pub struct Oriented {
    pub points: Vec<Vector3<f64>>,
    pub normals: Vec<Vector3<f64>>,
    tree: ImmutableKdTree<f32, 3>,
}

/// Average the points falling into each `voxel` cell.
pub fn voxel_downsample(points: &[[f32; 3]], voxel: f64) -> Vec<Vector3<f64>> {
    let mut cells: HashMap<(i32, i32, i32), (Vector3<f64>, u32)> = HashMap::new();
    for p in points {
        let v = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let key = ((v.x / voxel).floor() as i32, (v.y / voxel).floor() as i32, (v.z / voxel).floor() as i32);
        let e = cells.entry(key).or_insert((Vector3::zeros(), 0));
        e.0 += v;
        e.1 += 1;
    }
    let mut out: Vec<((i32, i32, i32), Vector3<f64>)> =
        cells.into_iter().map(|(k, (s, n))| (k, s / n as f64)).collect();
    out.sort_by_key(|(k, _)| *k); // deterministic order
    out.into_iter().map(|(_, p)| p).collect()
}

/// Median distance to the nearest other point, over up to `samples`
/// evenly spread points of `pts` (indexed by `tree`); 0 for fewer than 2.
pub fn spacing_of(tree: &ImmutableKdTree<f32, 3>, pts: &[[f32; 3]], samples: usize) -> f64 {
    if pts.len() < 2 {
        return 0.0;
    }
    let step = (pts.len() / samples.max(1)).max(1);
    let two = std::num::NonZeroUsize::new(2).expect("2 > 0");
    let mut d: Vec<f32> = pts
        .iter()
        .step_by(step)
        .map(|q| {
            let nn = tree.query(q).nearest_n::<SquaredEuclidean<f32>>(two).execute();
            nn.get(1).map(|h| h.distance.sqrt()).unwrap_or(0.0)
        })
        .collect();
    d.sort_by(|a, b| a.total_cmp(b));
    d[d.len() / 2] as f64
}

fn tree_of(points: &[Vector3<f64>]) -> ImmutableKdTree<f32, 3> {
    let pts: Vec<[f32; 3]> = points.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
    ImmutableKdTree::new_from_slice(&pts).expect("k-d tree over finite points")
}

fn neighbours(tree: &ImmutableKdTree<f32, 3>, q: &Vector3<f64>, r: f64) -> Vec<usize> {
    let qq = [q.x as f32, q.y as f32, q.z as f32];
    tree.query(&qq)
        .within::<SquaredEuclidean<f32>>((r * r) as f32)
        .unsorted()
        .execute()
        .iter()
        .map(|n| n.item as usize)
        .collect()
}

/// PCA normal of the neighbourhood of `q` (smallest-eigenvalue direction),
/// flipped to face `viewpoint`. None with fewer than 3 neighbours.
fn normal_at(
    points: &[Vector3<f64>],
    idx: &[usize],
    q: &Vector3<f64>,
    viewpoint: &Vector3<f64>,
) -> Option<Vector3<f64>> {
    if idx.len() < 3 {
        return None;
    }
    let mean = idx.iter().map(|&i| points[i]).sum::<Vector3<f64>>() / idx.len() as f64;
    let mut c = Matrix3::zeros();
    for &i in idx {
        let d = points[i] - mean;
        c += d * d.transpose();
    }
    let e = c.symmetric_eigen();
    let k = (0..3).min_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b])).unwrap();
    let mut n: Vector3<f64> = e.eigenvectors.column(k).into_owned();
    if n.dot(&(viewpoint - q)) < 0.0 {
        n = -n;
    }
    Some(n)
}

impl Oriented {
    /// Downsample `cloud` to `voxel`, estimate normals facing `viewpoint`.
    pub fn new(cloud: &[[f32; 3]], voxel: f64, normal_radius: f64, viewpoint: Vector3<f64>) -> Self {
        let points = voxel_downsample(cloud, voxel);
        let tree = tree_of(&points);
        let normals: Vec<Vector3<f64>> = points
            .par_iter()
            .map(|p| {
                let idx = neighbours(&tree, p, normal_radius);
                normal_at(&points, &idx, p, &viewpoint).unwrap_or_else(|| (viewpoint - p).normalize())
            })
            .collect();
        Oriented { points, normals, tree }
    }

    fn normal_of_query(&self, q: &Vector3<f64>, normal_radius: f64, viewpoint: &Vector3<f64>) -> Vector3<f64> {
        let idx = neighbours(&self.tree, q, normal_radius);
        normal_at(&self.points, &idx, q, viewpoint).unwrap_or_else(|| (viewpoint - q).normalize())
    }
}

/// The (α, φ, θ) pair feature of PCL's `computePairFeatures`, with its
/// choice of source point (the one whose normal makes the smaller angle
/// with the line between them).
fn pair_feature(p1: &Vector3<f64>, n1: &Vector3<f64>, p2: &Vector3<f64>, n2: &Vector3<f64>) -> Option<(f64, f64, f64)> {
    let mut dp = p2 - p1;
    let d = dp.norm();
    if d < 1e-9 {
        return None;
    }
    let (mut n1c, mut n2c) = (*n1, *n2);
    let a1 = n1c.dot(&dp) / d;
    let a2 = n2c.dot(&dp) / d;
    if a1.abs().acos() > a2.abs().acos() {
        // Swap source and target.
        std::mem::swap(&mut n1c, &mut n2c);
        dp = -dp;
    }
    let f3 = if a1.abs().acos() > a2.abs().acos() { -a2 } else { a1 };
    let mut v = dp.cross(&n1c);
    let vn = v.norm();
    if vn < 1e-12 {
        return None;
    }
    v /= vn;
    let w = n1c.cross(&v);
    let f2 = v.dot(&n2c);
    let f1 = w.dot(&n2c).atan2(n1c.dot(&n2c));
    Some((f1, f2, f3))
}

fn bin(v: f64, lo: f64, hi: f64, bins: usize) -> usize {
    (((v - lo) / (hi - lo) * bins as f64).floor() as isize).clamp(0, bins as isize - 1) as usize
}

/// SPFH of a point over neighbour indices (normalised to percentages per
/// angle, as PCL does).
fn spfh(o: &Oriented, p: &Vector3<f64>, n: &Vector3<f64>, idx: &[usize]) -> [f64; FPFH_DIM] {
    let mut h = [0.0; FPFH_DIM];
    let mut count = 0.0;
    for &j in idx {
        if let Some((f1, f2, f3)) = pair_feature(p, n, &o.points[j], &o.normals[j]) {
            h[bin(f1, -std::f64::consts::PI, std::f64::consts::PI, FPFH_BINS)] += 1.0;
            h[FPFH_BINS + bin(f2, -1.0, 1.0, FPFH_BINS)] += 1.0;
            h[2 * FPFH_BINS + bin(f3, -1.0, 1.0, FPFH_BINS)] += 1.0;
            count += 1.0;
        }
    }
    if count > 0.0 {
        h.iter_mut().for_each(|v| *v *= 100.0 / count);
    }
    h
}

/// FPFH over one fragment's cloud, with the SPFHs of its points computed once.
pub struct FpfhIndex {
    o: Oriented,
    spfh: Vec<[f64; FPFH_DIM]>,
    params: HandcraftedParams,
    viewpoint: Vector3<f64>,
}

impl FpfhIndex {
    pub fn new(cloud: &[[f32; 3]], viewpoint: Vector3<f64>, params: HandcraftedParams) -> Self {
        let o = Oriented::new(cloud, params.fpfh_voxel_m, params.normal_radius_m, viewpoint);
        let spfh = (0..o.points.len())
            .into_par_iter()
            .map(|i| {
                let idx = neighbours(&o.tree, &o.points[i], params.support_radius_m);
                spfh(&o, &o.points[i], &o.normals[i], &idx)
            })
            .collect();
        FpfhIndex { o, spfh, params, viewpoint }
    }

    /// The 33-d FPFH at `q` (fragment coordinates).
    pub fn describe(&self, q: &Vector3<f64>) -> [f32; FPFH_DIM] {
        let n = self.o.normal_of_query(q, self.params.normal_radius_m, &self.viewpoint);
        let idx = neighbours(&self.o.tree, q, self.params.support_radius_m);
        let own = spfh(&self.o, q, &n, &idx);
        let mut acc = [0.0; FPFH_DIM];
        for &j in &idx {
            let d = (self.o.points[j] - q).norm();
            if d < 1e-9 {
                continue;
            }
            let w = 1.0 / d;
            for (a, s) in acc.iter_mut().zip(&self.spfh[j]) {
                *a += w * s;
            }
        }
        let mut out = [0f32; FPFH_DIM];
        // PCL normalises the weighted neighbour sum per angle to 100 before adding SPFH(p).
        for b in 0..3 {
            let s: f64 = acc[b * FPFH_BINS..(b + 1) * FPFH_BINS].iter().sum();
            let scale = if s > 0.0 { 100.0 / s } else { 0.0 };
            for k in 0..FPFH_BINS {
                let i = b * FPFH_BINS + k;
                out[i] = (own[i] + acc[i] * scale) as f32;
            }
        }
        out
    }
}

/// Spin images over one fragment's cloud (normals only at the keypoints).
pub struct SpinIndex {
    o: Oriented,
    params: HandcraftedParams,
    viewpoint: Vector3<f64>,
}

impl SpinIndex {
    pub fn new(cloud: &[[f32; 3]], viewpoint: Vector3<f64>, params: HandcraftedParams) -> Self {
        let points = voxel_downsample(cloud, params.spin_voxel_m);
        let tree = tree_of(&points);
        SpinIndex { o: Oriented { points, normals: Vec::new(), tree }, params, viewpoint }
    }

    /// The 153-d spin image at `q`, zero-mean and unit-norm.
    pub fn describe(&self, q: &Vector3<f64>) -> [f32; SPIN_DIM] {
        let r = self.params.support_radius_m;
        let n = self.o.normal_of_query(q, self.params.normal_radius_m, &self.viewpoint);
        let idx = neighbours(&self.o.tree, q, r);
        let mut img = [0f64; SPIN_DIM];
        // Bin size: α over [0, r] in SPIN_ALPHA_BINS − 1 steps, β over [−r, r]
        // in SPIN_BETA_BINS − 1 steps (bin centres on the grid, bilinear votes).
        let da = r / (SPIN_ALPHA_BINS - 1) as f64;
        let db = 2.0 * r / (SPIN_BETA_BINS - 1) as f64;
        for &j in &idx {
            let d = self.o.points[j] - q;
            let beta = n.dot(&d);
            let alpha = (d.norm_squared() - beta * beta).max(0.0).sqrt();
            let (fa, fb) = (alpha / da, (beta + r) / db);
            let (ia, ib) = (fa.floor() as isize, fb.floor() as isize);
            let (ta, tb) = (fa - ia as f64, fb - ib as f64);
            for (oa, wa) in [(0isize, 1.0 - ta), (1, ta)] {
                for (ob, wb) in [(0isize, 1.0 - tb), (1, tb)] {
                    let (a, b) = (ia + oa, ib + ob);
                    if a >= 0 && b >= 0 && (a as usize) < SPIN_ALPHA_BINS && (b as usize) < SPIN_BETA_BINS {
                        img[b as usize * SPIN_ALPHA_BINS + a as usize] += wa * wb;
                    }
                }
            }
        }
        let mean = img.iter().sum::<f64>() / SPIN_DIM as f64;
        img.iter_mut().for_each(|v| *v -= mean);
        let norm = img.iter().map(|v| v * v).sum::<f64>().sqrt();
        let mut out = [0f32; SPIN_DIM];
        if norm > 0.0 {
            for (o, v) in out.iter_mut().zip(&img) {
                *o = (v / norm) as f32;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3};

    /// A bumpy surface patch: z = 0.05·sin(6x)·cos(5y).
    fn surface() -> Vec<[f32; 3]> {
        let mut v = Vec::new();
        for i in 0..120 {
            for j in 0..120 {
                let (x, y) = (-0.6 + 0.01 * i as f64, -0.6 + 0.01 * j as f64);
                let z = 0.05 * (6.0 * x).sin() * (5.0 * y).cos() + 1.0;
                v.push([x as f32, y as f32, z as f32]);
            }
        }
        v
    }

    #[test]
    fn handcrafted_descriptors_are_rotation_invariant_and_discriminative() {
        let cloud = surface();
        let r = Rotation3::from_euler_angles(0.4, -0.3, 0.9);
        let t = Vector3::new(0.2, -0.1, 0.3);
        let moved: Vec<[f32; 3]> = cloud
            .iter()
            .map(|p| {
                let q = r * Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) + t;
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect();
        let view = Vector3::zeros();
        let params = HandcraftedParams::default();
        let (fa, fb) = (FpfhIndex::new(&cloud, view, params), FpfhIndex::new(&moved, r * view + t, params));
        let (sa, sb) = (SpinIndex::new(&cloud, view, params), SpinIndex::new(&moved, r * view + t, params));
        let p = Vector3::new(0.1, 0.05, 1.0 + 0.05 * (0.6f64).sin() * (0.25f64).cos());
        let other = Vector3::new(-0.25, 0.2, 1.0 + 0.05 * (-1.5f64).sin() * (1.0f64).cos());
        let dist = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f32>().sqrt();
        let same = dist(&fa.describe(&p), &fb.describe(&(r * p + t)));
        let diff = dist(&fa.describe(&p), &fa.describe(&other));
        assert!(same < 0.35 * diff, "FPFH same {same} vs different {diff}");
        let same = dist(&sa.describe(&p), &sb.describe(&(r * p + t)));
        let diff = dist(&sa.describe(&p), &sa.describe(&other));
        assert!(same < 0.35 * diff, "spin same {same} vs different {diff}");
    }
}
