//! Pairwise fragment registration, the paper's pipeline: random keypoints
//! on each fragment's surface (5000), descriptors (3DMatch, FPFH or spin
//! images), nearest neighbours by GEMM distances (the mutual ones are the
//! reported matches; by default RANSAC sees every keypoint's nearest
//! neighbour both ways, `Correspondences`), RANSAC over the
//! matched 3-D positions (3-point samples, 0.05 m, up to 50 000 trials,
//! confidence 0.99), then ICP refinement of the winner (point-to-plane,
//! held by its consensus set's matches where the surfaces leave a slide
//! free: `icp_anchored`) and the verifier (`verify`: overlap and the free-space check, which rejects
//! alignments that put one fragment's surface where the other's cameras saw
//! empty space).
//! A pair's transform `T` maps fragment B's points into fragment A's frame
//! (`gt.log`'s `T_ij` with A = i, B = j).
//!
//! Cost: describing is O(keypoints) patches per fragment (done once per
//! fragment and reused for all its pairs); matching O(k²·d); RANSAC
//! O(trials · matches); ICP O(iterations · points · log points).

use super::consensus::{consensus_with_report, ConsensusParams};
use super::ransac::{ransac, RansacParams, RigidEstimator, MAX_TRIALS};
use super::verify::{verify, Verification, VerifyParams};
use super::visibility::FreeSpace;
use crate::descriptor::handcrafted::{voxel_downsample, FpfhIndex, HandcraftedParams, SpinIndex};
use crate::descriptor::matching::{both_ways_matches, mutual_matches, nearest};
use crate::descriptor::patch::PatchSource;
use crate::descriptor::Method;
use crate::geometry::pose::Pose;
use crate::geometry::Intrinsics;
use crate::nn::Network;
use crate::util::hash::{pack, KeyMap};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use rayon::prelude::*;
use std::time::Instant;

/// Keypoints and their descriptors (row-major, `dim` each).
pub struct Features {
    pub keypoints: Vec<Vector3<f64>>,
    pub descriptors: Vec<f32>,
    pub dim: usize,
    pub seconds: f64,
}

pub use crate::descriptor::sample_keypoints;

/// How keypoints are chosen on a fragment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum KeypointSampling {
    /// Uniformly among the surface points (the paper).
    Random,
    /// Uniformly among the most curved quarter of the 1 cm surface points
    /// (surface variation), so few keypoints land on walls and floors,
    /// whose patches all look alike to every descriptor.
    Salient,
}

/// `count` keypoints of a fragment (seeded).
pub fn keypoints(
    cloud: &[[f32; 3]],
    surface: &Surface,
    count: usize,
    sampling: KeypointSampling,
    seed: u64,
) -> Vec<Vector3<f64>> {
    match sampling {
        KeypointSampling::Random => sample_keypoints(cloud, count, seed),
        KeypointSampling::Salient => {
            let mut order: Vec<usize> = (0..surface.points.len()).collect();
            order.sort_by(|&a, &b| surface.variation[b].total_cmp(&surface.variation[a]));
            let pool = (order.len() / 4).max(count.min(order.len()));
            let pts: Vec<[f32; 3]> =
                order[..pool].iter().map(|&i| surface.points[i].map(|v| v as f32).into()).collect();
            sample_keypoints(&pts, count, seed)
        }
    }
}

/// Describe `keypoints` of a fragment (cloud in fragment coordinates; the
/// camera, for normal orientation, at its origin).
pub fn describe(cloud: &[[f32; 3]], keypoints: Vec<Vector3<f64>>, method: Method, net: &Network) -> Features {
    let t0 = Instant::now();
    let (descriptors, dim) = match method {
        Method::ThreeDMatch => {
            let source = PatchSource::new(cloud, &net.patch, net.frame);
            let d = net.describe_each(keypoints.len(), |i, s, p| source.patch(&keypoints[i], None, s, p));
            (d, net.descriptor_dim())
        }
        Method::Fpfh => {
            let idx = FpfhIndex::new(cloud, Vector3::zeros(), HandcraftedParams::default());
            let d: Vec<f32> = keypoints.par_iter().flat_map_iter(|k| idx.describe(k)).collect();
            (d, crate::descriptor::handcrafted::FPFH_DIM)
        }
        Method::Spin => {
            let idx = SpinIndex::new(cloud, Vector3::zeros(), HandcraftedParams::default());
            let d: Vec<f32> = keypoints.par_iter().flat_map_iter(|k| idx.describe(k)).collect();
            (d, crate::descriptor::handcrafted::SPIN_DIM)
        }
    };
    Features { keypoints, descriptors, dim, seconds: t0.elapsed().as_secs_f64() }
}

/// A cloud prepared for ICP and overlap: 1 cm points, normals, k-d tree.
pub struct Surface {
    pub points: Vec<Vector3<f64>>,
    pub normals: Vec<Vector3<f64>>,
    /// Surface variation λ₀ / (λ₀ + λ₁ + λ₂) of each point's 5 cm
    /// neighbourhood (0 on a plane, up to 1/3 at corners and clutter).
    pub variation: Vec<f32>,
    /// The surface as the fragment's cameras saw it (free-space check).
    pub view: FreeSpace,
    /// Points by `CELL_M` cell, for bounded nearest-neighbour queries (a
    /// k-d tree's nearest query far from the surface visits most leaves).
    cells: KeyMap<Vec<u32>>,
}

/// Cell of the bounded-query grid; queries are bounded by this radius.
const CELL_M: f64 = 0.05;

fn cell_of(p: &Vector3<f64>) -> [i32; 3] {
    [(p.x / CELL_M).floor() as i32, (p.y / CELL_M).floor() as i32, (p.z / CELL_M).floor() as i32]
}

impl Surface {
    /// A fragment whose cameras are unknown: the free-space check uses its
    /// first camera (its origin, the 3DMatch convention) alone, as the
    /// narrowest common sensor (`Intrinsics::KINECT_V1`) would see.
    pub fn new(cloud: &[[f32; 3]]) -> Self {
        Self::with_cameras(cloud, &[], &Intrinsics::KINECT_V1)
    }

    /// A fragment with its trajectory (fragment-from-camera poses,
    /// `fragment_K.log`; empty: the origin alone) and its sensor. Points that
    /// are not finite are left out.
    pub fn with_cameras(cloud: &[[f32; 3]], cameras: &[Pose], intrinsics: &Intrinsics) -> Self {
        let finite: Vec<[f32; 3]> = cloud.iter().filter(|p| p.iter().all(|v| v.is_finite())).copied().collect();
        let points = voxel_downsample(&finite, 0.01);
        let pts: Vec<[f32; 3]> = points.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
        let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&pts).expect("finite points");
        let (normals, variation): (Vec<Vector3<f64>>, Vec<f32>) = points
            .par_iter()
            .map(|p| {
                let q = [p.x as f32, p.y as f32, p.z as f32];
                let nb: Vec<Vector3<f64>> = tree
                    .query(&q)
                    .within::<SquaredEuclidean<f32>>(0.05f32 * 0.05)
                    .unsorted()
                    .execute()
                    .iter()
                    .map(|h| points[h.item as usize])
                    .collect();
                if nb.len() < 3 {
                    return (-p.normalize(), 0.0);
                }
                let mean = nb.iter().sum::<Vector3<f64>>() / nb.len() as f64;
                let c = nb.iter().fold(nalgebra::Matrix3::zeros(), |c, x| c + (x - mean) * (x - mean).transpose());
                let e = c.symmetric_eigen();
                let k = (0..3).min_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b])).unwrap();
                let n: Vector3<f64> = e.eigenvectors.column(k).into_owned();
                let var = (e.eigenvalues[k] / e.eigenvalues.sum().max(1e-12)) as f32;
                (if n.dot(&(-p)) < 0.0 { -n } else { n }, var)
            })
            .unzip();
        let mut cells: KeyMap<Vec<u32>> = KeyMap::default();
        for (i, p) in points.iter().enumerate() {
            cells.entry(pack(cell_of(p))).or_default().push(i as u32);
        }
        let view = FreeSpace::new(&points, point_spacing(&tree, &pts), cameras, intrinsics);
        Surface { points, normals, variation, view, cells }
    }

    /// Nearest point within `r ≤ CELL_M` of `p`: (index, squared distance).
    fn nearest_within(&self, p: &Vector3<f64>, r: f64) -> Option<(usize, f64)> {
        debug_assert!(r <= CELL_M);
        let c = cell_of(p);
        let mut best: Option<(usize, f64)> = None;
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if let Some(ids) = self.cells.get(&pack([c[0] + dx, c[1] + dy, c[2] + dz])) {
                        for &i in ids {
                            let d2 = (self.points[i as usize] - p).norm_squared();
                            if d2 <= r * r && best.is_none_or(|b| d2 < b.1) {
                                best = Some((i as usize, d2));
                            }
                        }
                    }
                }
            }
        }
        best
    }

    /// Fraction of `other`'s points (moved by `t`) within `dist` of this
    /// surface, and the RMS distance of those closest-point pairs.
    pub fn overlap_stats(&self, other: &Surface, t: &Isometry3<f64>, dist: f64) -> (f64, f64) {
        if other.points.is_empty() {
            return (0.0, 0.0);
        }
        // Every 4th point estimates the fraction to well under a percent.
        let pts: Vec<&Vector3<f64>> = other.points.iter().step_by(4).collect();
        // The distances are found in parallel but summed in point order: a
        // parallel reduction's order follows the thread scheduling, so its
        // last bits (and a resumed run's report) would vary between runs.
        let d2: Vec<f64> = pts
            .par_iter()
            .filter_map(|p| self.nearest_within(&(t * Point3::from(**p)).coords, dist).map(|(_, d2)| d2))
            .collect();
        let close = d2.len();
        let sq: f64 = d2.iter().sum();
        (close as f64 / pts.len() as f64, if close > 0 { (sq / close as f64).sqrt() } else { 0.0 })
    }
}

/// The vertices of any PLY file (colour, normals and faces are ignored;
/// the reader refuses non-finite coordinates).
pub fn read_points(path: &std::path::Path) -> crate::Result<Vec<[f32; 3]>> {
    let bytes = std::fs::read(path).map_err(|e| crate::Error::io(path, e))?;
    Ok(crate::io::ply::read_mesh(&bytes).map_err(|e| crate::Error::input(path, e))?.vertices)
}

/// A fragment cloud to register: [`read_points`], at least 3 of them.
pub fn read_cloud(path: &std::path::Path) -> crate::Result<Vec<[f32; 3]>> {
    let points = read_points(path)?;
    if points.len() < 3 {
        return Err(crate::Error::input(path, format!("{} points: a fragment needs at least 3", points.len())));
    }
    Ok(points)
}

impl Surface {
    /// The surface of the cloud read from `path`, with the cameras of its
    /// `fragment_K.log` (if beside it) and its sensor: `camera` when given,
    /// else the folder's `camera.txt`, else `Intrinsics::KINECT_V1`.
    pub fn of_file(cloud: &[[f32; 3]], path: &std::path::Path, camera: Option<Intrinsics>) -> crate::Result<Self> {
        let cameras = crate::descriptor::data::fragment_cameras(path)?.unwrap_or_default();
        let intrinsics = match camera {
            Some(k) => k,
            None => crate::fragments::FragmentSet::new(path.parent().unwrap_or(std::path::Path::new("")))
                .read_camera()?
                .unwrap_or(Intrinsics::KINECT_V1),
        };
        Ok(Self::with_cameras(cloud, &cameras, &intrinsics))
    }
}

/// Median distance from a point of the cloud to its nearest neighbour, over
/// every 16th point (at least 5 mm): the spacing a point stands for.
fn point_spacing(tree: &ImmutableKdTree<f32, 3>, pts: &[[f32; 3]]) -> f64 {
    let mut d: Vec<f32> = pts
        .iter()
        .step_by(16)
        .filter_map(|q| {
            let nn =
                tree.query(q).nearest_n::<SquaredEuclidean<f32>>(std::num::NonZeroUsize::new(2).unwrap()).execute();
            nn.get(1).map(|h| h.distance.sqrt())
        })
        .collect();
    if d.is_empty() {
        return 0.01;
    }
    let mid = d.len() / 2;
    d.select_nth_unstable_by(mid, f32::total_cmp);
    (d[mid] as f64).max(0.005)
}

/// Point-to-plane ICP of `src` onto `dst` from `init` (Gauss-Newton on the
/// linearised rotation, correspondences within `max_dist`).
pub fn icp(dst: &Surface, src: &Surface, init: Isometry3<f64>, max_dist: f64, iterations: usize) -> Isometry3<f64> {
    icp_anchored(dst, src, init, max_dist, iterations, &Anchors::NONE)
}

/// Keypoint correspondences that hold an ICP in place along the directions
/// the surfaces leave free: point-to-point residuals of the consensus set's
/// matches (B's keypoint, A's keypoint), each counted while it stays within
/// `radius` of its partner.
pub struct Anchors<'a> {
    pub src: &'a [Vector3<f64>],
    pub dst: &'a [Vector3<f64>],
    pub radius: f64,
}

impl Anchors<'_> {
    pub const NONE: Anchors<'static> = Anchors { src: &[], dst: &[], radius: 0.0 };
}

/// [`icp`] with `anchors`: point-to-plane on the surfaces plus the
/// point-to-point residuals of the anchors. Between two walls or a floor
/// and a wall, point-to-plane residuals do not constrain a slide along the
/// planes, so a plain ICP drifts there with the noise; the anchors (a few
/// hundred at most, against thousands of surface points) weigh in where the
/// surfaces say nothing and barely elsewhere.
pub fn icp_anchored(
    dst: &Surface,
    src: &Surface,
    init: Isometry3<f64>,
    max_dist: f64,
    iterations: usize,
    anchors: &Anchors,
) -> Isometry3<f64> {
    let mut t = init;
    // Every 4th source point: a 1 cm cloud still has tens of thousands, plenty
    // for six unknowns, at a quarter of the neighbour queries.
    let sample: Vec<Vector3<f64>> = src.points.iter().step_by(4).copied().collect();
    let r2 = anchors.radius * anchors.radius;
    for _ in 0..iterations {
        // Fixed chunks summed in order: the result does not depend on how
        // rayon schedules them (runs and resumed runs stay byte-identical).
        let parts: Vec<(Matrix6<f64>, Vector6<f64>, usize)> = sample
            .par_chunks(1024)
            .map(|chunk| {
                let (mut h, mut g, mut c) = (Matrix6::<f64>::zeros(), Vector6::<f64>::zeros(), 0usize);
                for p in chunk {
                    let q = (t * Point3::from(*p)).coords;
                    let Some((j, _)) = dst.nearest_within(&q, max_dist) else { continue };
                    let n = dst.normals[j];
                    let r = (q - dst.points[j]).dot(&n);
                    let jac = Vector6::new(n.x, n.y, n.z, q.cross(&n).x, q.cross(&n).y, q.cross(&n).z);
                    h += jac * jac.transpose();
                    g += jac * r;
                    c += 1;
                }
                (h, g, c)
            })
            .collect();
        let (mut h, mut g, count) =
            parts.into_iter().fold((Matrix6::zeros(), Vector6::zeros(), 0), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2));
        if count < 6 {
            break;
        }
        for (s, d) in anchors.src.iter().zip(anchors.dst) {
            let q = (t * Point3::from(*s)).coords;
            let e = q - d;
            if e.norm_squared() > r2 {
                continue;
            }
            // Row k: d(q_k)/d(translation) = e_k, d(q_k)/d(rotation ω) = q × e_k.
            for (axis, r) in e.iter().enumerate() {
                let unit = Vector3::ith(axis, 1.0);
                let jr = q.cross(&unit);
                let jac = Vector6::new(unit.x, unit.y, unit.z, jr.x, jr.y, jr.z);
                h += jac * jac.transpose();
                g += jac * *r;
            }
        }
        let Some(dx) = h.cholesky().map(|c| c.solve(&(-g))) else { break };
        let step = Isometry3::from_parts(
            Translation3::new(dx[0], dx[1], dx[2]),
            UnitQuaternion::from_scaled_axis(Vector3::new(dx[3], dx[4], dx[5])),
        );
        t = step * t;
        if dx.norm() < 1e-6 {
            break;
        }
    }
    t
}

#[derive(Debug, Clone)]
pub struct PairResult {
    /// Maps B into A (the identity when RANSAC found nothing).
    pub transform: Isometry3<f64>,
    /// Mutual matches.
    pub matches: usize,
    /// Correspondences the estimator saw (`RegisterParams::correspondences`).
    pub correspondences: usize,
    /// The mutual matches' positions: (in B, in A).
    pub matched: Vec<(Vector3<f64>, Vector3<f64>)>,
    pub inliers: usize,
    pub trials: usize,
    /// The verifier's report on `transform`.
    pub verification: Verification,
    /// Descriptor matching (GEMM distances, mutual nearest neighbours).
    pub matching_seconds: f64,
    pub ransac_seconds: f64,
    /// ICP refinement and verification.
    pub verify_seconds: f64,
    pub seconds: f64,
}

impl PairResult {
    /// RANSAC found a transform and the verifier accepted it.
    pub fn accepted(&self) -> bool {
        self.verification.accepted()
    }
}

/// Runners-up of the consensus estimator tried, in order, when the verifier
/// rejects its best hypothesis.
const VERIFIED_ALTERNATIVES: usize = 4;

/// Trial budget of each runner-up RANSAC: all of them together cost what the
/// first search did, so a pair whose best hypothesis is rejected costs at
/// most about twice an accepted one.
const RUNNER_UP_TRIALS: usize = MAX_TRIALS / VERIFIED_ALTERNATIVES;

/// How a transform is estimated from the matches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum PairEstimator {
    /// 3-point RANSAC (the paper's: 0.05 m, 50 000 trials, 0.99).
    Ransac,
    /// Second-order spatial compatibility (`consensus`, SC²-PCR).
    #[cfg_attr(feature = "clap", value(name = "sc2"))]
    Consensus,
}

/// Which descriptor matches the estimator sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum Correspondences {
    /// Mutual nearest neighbours only (the paper's).
    Mutual,
    /// Every keypoint's nearest neighbour in the other fragment, both ways
    /// (the union). On real 2.5 cm FPFH matches this holds about four
    /// times as many correct correspondences as the mutual set (at about a
    /// third of its inlier ratio), which finds the true alignment of more
    /// hard pairs.
    Both,
}

/// How a pair is registered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegisterParams {
    pub seed: u64,
    pub estimator: PairEstimator,
    pub correspondences: Correspondences,
    pub verify: VerifyParams,
}

impl Default for RegisterParams {
    fn default() -> Self {
        RegisterParams {
            seed: 1,
            estimator: PairEstimator::Ransac,
            correspondences: Correspondences::Both,
            verify: VerifyParams::default(),
        }
    }
}

/// Register B onto A and verify the result.
pub fn register(a: &Features, b: &Features, sa: &Surface, sb: &Surface, p: &RegisterParams) -> PairResult {
    let t0 = Instant::now();
    let nn = nearest(&b.descriptors, &a.descriptors, b.dim);
    let mutual = mutual_matches(&nn, None);
    let both = (p.correspondences == Correspondences::Both).then(|| both_ways_matches(&nn));
    let m: &[(usize, usize)] = both.as_deref().unwrap_or(&mutual);
    let matching_seconds = t0.elapsed().as_secs_f64();
    let src: Vec<Vector3<f64>> = m.iter().map(|&(i, _)| b.keypoints[i]).collect();
    let dst: Vec<Vector3<f64>> = m.iter().map(|&(_, j)| a.keypoints[j]).collect();
    let (r, alternatives) = match p.estimator {
        PairEstimator::Ransac => {
            let e = RigidEstimator::new(&src, &dst, 0.9);
            (ransac(&e, &RansacParams { seed: p.seed, ..Default::default() }), Vec::new())
        }
        PairEstimator::Consensus => {
            // The most distinctive matches first (the estimator keeps a bounded number).
            let mut order: Vec<usize> = (0..m.len()).collect();
            // A match found only from A's side has no second best of its
            // own here: it ranks as the least distinctive.
            let ratio = |k: usize| {
                let (j, d1, d2) = nn.a_to_b[m[k].0];
                if j == m[k].1 {
                    d1 / d2.max(f32::MIN_POSITIVE)
                } else {
                    1.0
                }
            };
            order.sort_by(|&x, &y| ratio(x).total_cmp(&ratio(y)).then(x.cmp(&y)));
            let s: Vec<Vector3<f64>> = order.iter().map(|&k| src[k]).collect();
            let d: Vec<Vector3<f64>> = order.iter().map(|&k| dst[k]).collect();
            let cp = ConsensusParams::default();
            let (hyps, r) = consensus_with_report(&s, &d, &cp);
            let alt: Vec<Isometry3<f64>> = hyps.iter().skip(1).take(VERIFIED_ALTERNATIVES).map(|h| h.model).collect();
            (r, alt)
        }
    };
    let mut ransac_seconds = r.seconds;
    let t1 = Instant::now();
    let anchor_radius = RansacParams::default().threshold;
    let judge = |model: Isometry3<f64>| {
        // The model's consensus set holds the ICP where the surfaces leave it
        // free (walls and floors let a plain point-to-plane ICP slide).
        let (s, d): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) = src
            .iter()
            .zip(&dst)
            .filter(|(s, d)| ((model * Point3::from(**s)).coords - **d).norm() <= anchor_radius)
            .map(|(s, d)| (*s, *d))
            .unzip();
        let anchors = Anchors { src: &s, dst: &d, radius: anchor_radius };
        let refined = icp_anchored(sa, sb, icp_anchored(sa, sb, model, 0.05, 10, &anchors), 0.02, 10, &anchors);
        (refined, verify(sa, sb, &refined, &p.verify))
    };
    let mut inliers = r.inliers.len();
    let (transform, verification) = match r.model.filter(|_| r.success) {
        None => (Isometry3::identity(), Verification::NO_TRANSFORM),
        Some(model) => {
            // The best hypothesis, unless the verifier rejects it and a
            // runner-up passes.
            let best = judge(model);
            if best.1.accepted() {
                best
            } else if p.estimator == PairEstimator::Consensus {
                alternatives.into_iter().map(judge).find(|(_, v)| v.accepted()).unwrap_or(best)
            } else {
                match sequential_ransac(&src, &dst, &r.inliers, p.seed, &judge) {
                    (Some((t, v, n)), seconds) => {
                        ransac_seconds += seconds;
                        inliers = n;
                        (t, v)
                    }
                    (None, seconds) => {
                        ransac_seconds += seconds;
                        best
                    }
                }
            }
        }
    };
    let verify_seconds = t1.elapsed().as_secs_f64() - (ransac_seconds - r.seconds);
    let matched: Vec<(Vector3<f64>, Vector3<f64>)> =
        mutual.iter().map(|&(i, j)| (b.keypoints[i], a.keypoints[j])).collect();
    PairResult {
        transform,
        matches: mutual.len(),
        correspondences: m.len(),
        matched,
        inliers,
        trials: r.trials,
        verification,
        matching_seconds,
        ransac_seconds,
        verify_seconds,
        seconds: t0.elapsed().as_secs_f64(),
    }
}

/// RANSAC again without the inliers of each rejected model (sequential
/// RANSAC), up to `VERIFIED_ALTERNATIVES` times: the first model `judge`
/// accepts, with its verification and inlier count, and the RANSAC seconds.
fn sequential_ransac(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    rejected_inliers: &[usize],
    seed: u64,
    judge: &dyn Fn(Isometry3<f64>) -> (Isometry3<f64>, Verification),
) -> (Option<(Isometry3<f64>, Verification, usize)>, f64) {
    let drop: std::collections::HashSet<usize> = rejected_inliers.iter().copied().collect();
    let mut left: Vec<usize> = (0..src.len()).filter(|i| !drop.contains(i)).collect();
    let mut seconds = 0.0;
    for round in 0..VERIFIED_ALTERNATIVES {
        let (s, d): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) = left.iter().map(|&i| (src[i], dst[i])).unzip();
        let e = RigidEstimator::new(&s, &d, 0.9);
        let r = ransac(
            &e,
            &RansacParams {
                seed: seed.wrapping_add(1 + round as u64),
                max_trials: RUNNER_UP_TRIALS,
                ..Default::default()
            },
        );
        seconds += r.seconds;
        let Some(model) = r.model.filter(|_| r.success) else { break };
        let (t, v) = judge(model);
        if v.accepted() {
            return (Some((t, v, r.inliers.len())), seconds);
        }
        let drop: std::collections::HashSet<usize> = r.inliers.iter().map(|&k| left[k]).collect();
        left.retain(|i| !drop.contains(i));
    }
    (None, seconds)
}

/// How far a registration is from the truth: rotation error (radians),
/// translation error (m), the RMS distance between B's points moved by each
/// (m), and how many of its matches the truth maps within 5 cm.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct PoseError {
    pub rotation_rad: f64,
    pub translation_m: f64,
    pub rms_m: f64,
    pub supported_matches: usize,
}

pub fn pose_error(r: &PairResult, truth: &Isometry3<f64>, b: &Surface) -> PoseError {
    let est = &r.transform;
    let e = truth.inverse() * est;
    let sq: f64 = b.points.iter().map(|p| (est * Point3::from(*p) - truth * Point3::from(*p)).norm_squared()).sum();
    PoseError {
        rotation_rad: e.rotation.angle(),
        translation_m: e.translation.vector.norm(),
        rms_m: (sq / b.points.len().max(1) as f64).sqrt(),
        supported_matches: r
            .matched
            .iter()
            .filter(|(pb, pa)| (truth * Point3::from(*pb) - Point3::from(*pa)).norm() < 0.05)
            .count(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on a few boxes and a floor (a small "room corner"), 5 mm apart.
    fn scene() -> Vec<[f32; 3]> {
        let mut v = Vec::new();
        let mut face = |o: Vector3<f64>, a: Vector3<f64>, b: Vector3<f64>| {
            let (na, nb) = ((a.norm() / 0.005) as usize, (b.norm() / 0.005) as usize);
            for i in 0..na {
                for j in 0..nb {
                    let p = o + a * (i as f64 / na as f64) + b * (j as f64 / nb as f64);
                    v.push([p.x as f32, p.y as f32, p.z as f32]);
                }
            }
        };
        let (x, y, z) = (Vector3::x(), Vector3::y(), Vector3::z());
        face(Vector3::new(-0.8, -0.8, 0.0), x * 1.6, y * 1.6);
        for (c, s) in [
            (Vector3::new(-0.5, -0.4, 0.0), 0.3),
            (Vector3::new(0.2, 0.1, 0.0), 0.45),
            (Vector3::new(-0.1, 0.45, 0.0), 0.2),
        ] {
            face(c + z * s, x * s, y * s);
            face(c, x * s, z * s);
            face(c, y * s, z * s);
            face(c + x * s, y * s, z * s);
            face(c + y * s, x * s, z * s);
        }
        v
    }

    #[test]
    fn overlap_is_the_fraction_of_a_seen_by_b() {
        // A: the whole scene; B: its half with x < 0, moved by `t`.
        let a = scene();
        let t =
            Isometry3::from_parts(Translation3::new(0.3, 0.1, -0.2), UnitQuaternion::from_euler_angles(0.2, 0.1, -0.5));
        let inv = t.inverse();
        let left: Vec<[f32; 3]> = a.iter().filter(|p| p[0] < 0.0).copied().collect();
        let b = crate::geometry::transform_points(&inv, &left);
        let (sa, sb) = (Surface::new(&a), Surface::new(&b));
        let half = left.len() as f64 / a.len() as f64;
        let p = VerifyParams::default();
        let o = verify(&sa, &sb, &t, &p).overlap;
        assert!((o - half).abs() < 0.05, "overlap {o}, A's fraction in B {half}");
        // B's fraction in A would be 1; a wrong motion sees far less.
        assert!(verify(&sa, &sb, &Isometry3::identity(), &p).overlap < 0.5 * o);
    }

    #[test]
    fn fpfh_registration_recovers_a_known_motion() {
        let a = scene();
        let truth = Isometry3::from_parts(
            Translation3::new(0.12, -0.05, 0.03),
            UnitQuaternion::from_euler_angles(0.05, -0.03, 0.4),
        );
        // B in its own frame: p_b = truth⁻¹ · p_a, so truth maps B into A.
        let inv = truth.inverse();
        let b = crate::geometry::transform_points(&inv, &a);
        let net = crate::nn::Network::new(1.0 / 32.0, 1); // unused by FPFH
        let fa = describe(&a, sample_keypoints(&a, 1500, 1), Method::Fpfh, &net);
        let fb = describe(&b, sample_keypoints(&b, 1500, 2), Method::Fpfh, &net);
        let (sa, sb) = (Surface::new(&a), Surface::new(&b));
        let r = register(&fa, &fb, &sa, &sb, &RegisterParams::default());
        assert!(r.accepted(), "{r:?}");
        let err = r.transform.inverse() * truth;
        assert!(err.translation.vector.norm() < 0.01, "translation error {}", err.translation.vector.norm());
        assert!(err.rotation.angle() < 0.01, "rotation error {}", err.rotation.angle());
        assert!(r.verification.overlap > 0.9, "{:?}", r.verification);
        assert!(r.verification.inlier_rmse_m < 0.005, "{:?}", r.verification);
        let e = pose_error(&r, &truth, &sb);
        assert!(e.rms_m < 0.01 && e.rotation_rad < 0.01 && e.translation_m < 0.01, "{e:?}");
        // Mutual matches only: a subset of both ways' nearest neighbours,
        // the same alignment; the reported matches are the mutual ones either way.
        let mutual = RegisterParams { correspondences: Correspondences::Mutual, ..Default::default() };
        let rb = register(&fa, &fb, &sa, &sb, &mutual);
        assert!(rb.accepted() && rb.matches == r.matches && rb.correspondences == rb.matches, "{rb:?}");
        assert!(r.correspondences > r.matches, "{r:?}");
        let eb = rb.transform.inverse() * truth;
        assert!(eb.translation.vector.norm() < 0.01 && eb.rotation.angle() < 0.01, "{eb:?}");
        let off = Isometry3::from_parts(Translation3::new(0.1, 0.0, 0.0), UnitQuaternion::identity()) * truth;
        let shifted = PairResult { transform: off, ..r.clone() };
        assert!((pose_error(&shifted, &truth, &sb).rms_m - 0.1).abs() < 1e-9);
    }

    /// A floor and one wall leave a slide along their line free: plain
    /// point-to-plane ICP cannot see it and stays where it started, the
    /// anchored one follows the matched keypoints (1 cm noise) to the truth.
    #[test]
    fn anchors_hold_icp_where_the_surfaces_leave_a_slide_free() {
        let mut a = Vec::new();
        for i in 0..120 {
            for k in 0..60 {
                let (x, u) = (i as f32 * 0.01, k as f32 * 0.01);
                a.push([x, u, 0.0]); // floor
                a.push([x, 0.0, u + 0.01]); // wall
            }
        }
        // B is the middle of A, so none of its points sees A's ends (whose
        // normals would give the slide away).
        let b: Vec<[f32; 3]> = a.iter().filter(|p| (0.35..0.85).contains(&p[0])).copied().collect();
        let truth = Isometry3::identity();
        let slid = Isometry3::from_parts(Translation3::new(0.08, 0.0, 0.0), UnitQuaternion::identity());
        let (sa, sb) = (Surface::new(&a), Surface::new(&b));
        let plain = icp(&sa, &sb, slid, 0.05, 10);
        assert!((plain.translation.vector.x - 0.08).abs() < 0.01, "plain ICP moved along the free line: {plain:?}");
        let mut rng = crate::util::rng::Rng::new(3);
        let mut noise = || 0.01 * (rng.uniform() - 0.5);
        let src: Vec<Vector3<f64>> = (0..60).map(|k| sb.points[k * 97 % sb.points.len()]).collect();
        let dst: Vec<Vector3<f64>> = src.iter().map(|p| truth * p + Vector3::new(noise(), noise(), noise())).collect();
        let anchors = Anchors { src: &src, dst: &dst, radius: 0.1 };
        let held = icp_anchored(&sa, &sb, slid, 0.05, 10, &anchors);
        let err = held.inverse() * truth;
        assert!(err.translation.vector.norm() < 0.005, "anchored ICP: {held:?}");
        assert!(err.rotation.angle() < 0.005, "anchored ICP: {held:?}");
    }
}
