//! Ground-truth fragments and correspondence mining (3DMatch §3): patches
//! come from fragments placed by known world poses — our scenes fused
//! with the dataset's own poses, or real fragment sets such as the 3DMatch
//! benchmark's (`cloud_bin_K.ply` with `cloud_bin_K.info.txt`); a match
//! is a surface point of one fragment and its nearest neighbour on another
//! whose cameras are ≥ 1 m away (the point lies on both surfaces, so it was
//! inside both frustums and not occluded); a non-match is two surface
//! points ≥ 0.1 m apart. Mining is seeded and balanced 1:1.
//!
//! Cost: loading is O(points) per fragment (PLY read, a k-d tree in world
//! coordinates, the model's patch source); mining a pair is a few k-d tree
//! queries; a patch is a 40³ exact distance transform (≈ 0.3 ms).

use super::lrf::PatchFrame;
use super::patch::{PatchSource, PatchSpec};
use super::tdf::Occupancy;
use crate::config::pipeline::FragmentPoses;
use crate::config::{Scene, Source};
use crate::error::{Error, Result};
use crate::fragments::FragmentSet;
use crate::geometry::{Intrinsics, Pose};
use crate::util::rng::Rng;
use kiddo::ImmutableKdTree;
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Minimum distance between the cameras of a match (3DMatch: 1 m).
pub const MATCH_CAMERA_DISTANCE_M: f64 = 1.0;
/// Minimum distance between the points of a non-match (3DMatch: 0.1 m).
pub const NONMATCH_DISTANCE_M: f64 = 0.1;
/// A world point counts as seen by a fragment when its surface has a point
/// this close, or within 1.5 times the cloud's median point spacing when
/// that is wider (a 2.5 cm voxel downsample: median spacing ≈ 1.3 cm, its
/// nearest point to a shared surface point up to ~2 cm away).
pub const SEEN_DISTANCE_M: f64 = 0.01;

pub type Tree = ImmutableKdTree<f32, 3>;

/// One fragment with ground-truth placement.
pub struct Fragment {
    pub scene: String,
    pub index: usize,
    /// Surface points in fragment coordinates (`cloud_bin_K.ply`).
    pub cloud: Vec<[f32; 3]>,
    pub world_from_fragment: Pose,
    /// The fragment's cameras (fragment-from-camera, `fragment_K.log`).
    pub cameras: Vec<Pose>,
    /// Their sensor (the folder's `camera.txt`; `Intrinsics::KINECT_V1` when unknown).
    pub intrinsics: Intrinsics,
    /// `cloud` prepared for the model's patches.
    pub patches: PatchSource,
    /// `cloud` in world coordinates.
    pub tree_world: Tree,
    /// A world point within this distance of the surface is seen (metres).
    pub seen_m: f64,
    /// `cloud` snapped to a `seen_m` grid, for the O(1) test of `sees`.
    seen: Occupancy,
}

/// How the fragments' patches are built: the model's construction and orientation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatchPlan {
    pub spec: PatchSpec,
    pub frame: PatchFrame,
}

impl PatchPlan {
    pub fn of(net: &crate::nn::Network) -> Self {
        PatchPlan { spec: net.patch, frame: net.frame }
    }
}

impl Fragment {
    /// The fragment's middle camera centre (world).
    pub fn camera_world(&self) -> Vector3<f64> {
        let mid = self.cameras.get(self.cameras.len() / 2).copied().unwrap_or_else(Pose::identity);
        (self.world_from_fragment * mid).translation.vector
    }

    pub fn to_world(&self, p: &Vector3<f64>) -> Vector3<f64> {
        (self.world_from_fragment * Point3::from(*p)).coords
    }

    pub fn to_fragment(&self, w: &Vector3<f64>) -> Vector3<f64> {
        (self.world_from_fragment.inverse() * Point3::from(*w)).coords
    }

    /// Whether world point `w` lies on this fragment's surface: its nearest
    /// grid point of the `seen_m` grid is occupied (O(1), for mining;
    /// `partner` then finds the point).
    pub fn sees(&self, w: &Vector3<f64>) -> bool {
        self.seen.is_occupied(self.seen.grid_of(&self.to_fragment(w)))
    }

    /// The surface point of this fragment nearest to world point `w`
    /// (fragment coordinates), when it is within `seen_m`.
    pub fn partner(&self, w: &Vector3<f64>) -> Option<Vector3<f64>> {
        let q = [w.x as f32, w.y as f32, w.z as f32];
        let nn = self.tree_world.query(&q).nearest_one::<kiddo::SquaredEuclidean<f32>>().execute();
        if (nn.distance as f64).sqrt() > self.seen_m {
            return None;
        }
        let p = self.cloud[nn.item as usize];
        Some(Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
    }

    /// Place `cloud` (fragment coordinates, finite points) in the world and
    /// prepare it for patches.
    #[allow(clippy::too_many_arguments, reason = "the fields of one fragment, each named at the call")]
    pub fn new(
        scene: &str,
        index: usize,
        cloud: Vec<[f32; 3]>,
        world_from_fragment: Pose,
        cameras: Vec<Pose>,
        intrinsics: Intrinsics,
        plan: &PatchPlan,
        source: &Path,
    ) -> Result<Self> {
        let world = crate::geometry::transform_points(&world_from_fragment, &cloud);
        if world.len() < 3 {
            return Err(Error::input(source, "the fragment has fewer than 3 surface points"));
        }
        let tree_world = Tree::new_from_slice(&world).map_err(|e| Error::input(source, format!("k-d tree: {e:?}")))?;
        let seen_m = SEEN_DISTANCE_M.max(1.5 * crate::descriptor::handcrafted::spacing_of(&tree_world, &world, 1000));
        let patches = PatchSource::new(&cloud, &plan.spec, plan.frame);
        let seen = Occupancy::from_points(&cloud, seen_m);
        Ok(Fragment {
            seen,
            scene: scene.to_string(),
            index,
            cloud,
            world_from_fragment,
            cameras,
            intrinsics,
            patches,
            tree_world,
            seen_m,
        })
    }
}

/// The folder where `scene`'s ground-truth-pose fragments live.
pub fn gt_fragment_dir(scene: &Scene) -> PathBuf {
    scene.output.join("gt").join("fragments")
}

/// Build (if missing) and load the fragments of `scene` fused with its own
/// poses, synthesising a synthetic scene first when needed.
pub fn gt_fragments(scene: &Scene, plan: &PatchPlan) -> Result<Vec<Fragment>> {
    let dir = gt_fragment_dir(scene);
    // The fragments are rebuilt whenever what they are made of changes (the
    // scene's source, frames, intrinsics or fragment config).
    let stamp_path = dir.join("inputs.txt");
    let stamp =
        format!("{:?}\n{:?}\n{:?}\n{:?}\n", scene.source, scene.frames, scene.intrinsics, scene.pipeline.fragment);
    let mut stale = std::fs::read_to_string(&stamp_path).ok().as_deref() != Some(stamp.as_str());
    if let Source::Synthetic { spec, dir } = &scene.source {
        stale |= crate::synth::ensure(spec, dir)?.is_some();
    }
    if stale || !FragmentSet::new(&dir).is_built() {
        let mut s = scene.clone();
        s.pipeline.fragment.poses = FragmentPoses::Given;
        s.output = scene.output.join("gt");
        let ds = crate::datasets::scene::open_dataset(&s)?;
        crate::fragments::build(&crate::fragments::BuildConfig::of(&s.pipeline), &ds, &dir, &s.file, None)?;
        crate::util::atomic::write_file(&stamp_path, |w| {
            std::io::Write::write_all(w, stamp.as_bytes()).map_err(|e| Error::io(&stamp_path, e))
        })?;
    }
    load_fragments(&dir, &scene.name, plan)
}

/// Load the fragments of a built fragment set (its base poses, clouds and frame poses).
pub fn load_fragments(dir: &Path, scene: &str, plan: &PatchPlan) -> Result<Vec<Fragment>> {
    let set = FragmentSet::new(dir);
    let bases = set.read_bases()?;
    let intrinsics = set.read_camera()?.unwrap_or(Intrinsics::KINECT_V1);
    (0..bases.len())
        .into_par_iter()
        .map(|k| {
            let ply = set.cloud_path(k);
            let (_, rel) = set.read_frames(k)?;
            Fragment::new(scene, k, read_points(&ply)?, bases[k], rel, intrinsics, plan, &ply)
        })
        .collect()
}

/// The finite vertices of the PLY at `path`.
fn read_points(path: &Path) -> Result<Vec<[f32; 3]>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let mesh = crate::io::ply::read_mesh(&bytes).map_err(|m| Error::input(path, m))?;
    Ok(mesh.vertices.into_iter().filter(|p| p.iter().all(|v| v.is_finite())).collect())
}

/// Load a real fragment set in the 3DMatch benchmark's layout: every
/// `cloud_bin_K.ply` of `dir` with its `cloud_bin_K.info.txt` (a line
/// `scene  sequence  first  last`, then the fragment's 4×4 world pose).
/// Each fragment's only known camera is its first, at its origin (the
/// benchmark's convention), with `Intrinsics::KINECT_V1`. The scene is
/// the folder's name.
pub fn load_fragment_set(dir: &Path, plan: &PatchPlan) -> Result<Vec<Fragment>> {
    let scene = dir.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| dir.display().to_string());
    let set = FragmentSet::new(dir);
    let ks = set.cloud_indices()?;
    if ks.len() < 2 {
        return Err(Error::input(dir, format!("{} cloud_bin_K.ply files: a fragment set needs at least 2", ks.len())));
    }
    ks.into_par_iter()
        .map(|k| {
            let ply = set.cloud_path(k);
            let pose = read_info_pose(&set.info_path(k))?;
            Fragment::new(
                &scene,
                k,
                read_points(&ply)?,
                pose,
                vec![Pose::identity()],
                Intrinsics::KINECT_V1,
                plan,
                &ply,
            )
        })
        .collect()
}

/// The world pose of a `cloud_bin_K.info.txt`: the 16 numbers after its
/// first line, row-major, a rigid motion.
pub fn read_info_pose(path: &Path) -> Result<Pose> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut lines = text.lines();
    if lines.next().is_none() {
        return Err(Error::input(path, "empty: expected a header line, then a 4×4 world pose"));
    }
    let mut v = Vec::with_capacity(16);
    for (n, line) in lines.enumerate() {
        for tok in line.split_whitespace() {
            let x: f64 = tok.parse().map_err(|_| {
                Error::input(path, format!("line {}: `{tok}` is not a number (expected the 4×4 pose)", n + 2))
            })?;
            v.push(x);
        }
    }
    if v.len() != 16 {
        return Err(Error::input(path, format!("{} numbers after the header line, expected 16 (a 4×4 pose)", v.len())));
    }
    let m = nalgebra::Matrix4::from_row_slice(&v);
    crate::geometry::pose::pose_from_matrix(&m).map_err(|e| Error::input(path, format!("the 4×4 world pose: {e}")))
}

/// The cameras of the fragment `ply` (`cloud_bin_K.ply`) from the
/// `fragment_K.log` beside it, fragment-from-camera; None when the file is
/// not named so or has no such log (the 3DMatch benchmark's fragments).
pub fn fragment_cameras(ply: &Path) -> Result<Option<Vec<Pose>>> {
    let Some((set, k)) = FragmentSet::of_cloud(ply) else { return Ok(None) };
    if !set.frames_path(k).is_file() {
        return Ok(None);
    }
    Ok(Some(set.read_frames(k)?.1))
}

/// One patch: a fragment and a centre in its coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatchRef {
    pub fragment: usize,
    pub center: Vector3<f64>,
}

/// A labelled patch pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairSample {
    pub a: PatchRef,
    pub b: PatchRef,
    pub is_match: bool,
}

/// Points of each fragment that have at least one match partner (a
/// fragment whose camera is ≥ 1 m away and whose surface holds the point),
/// found once from `samples` random points per fragment: matches are then
/// drawn uniformly from this pool. (With cameras on a loop most points are
/// seen only from nearby cameras, so drawing blindly wastes most tries.)
pub struct Miner {
    pool: Vec<(usize, Vector3<f64>, Vec<usize>)>,
    /// The fragments pairs are drawn from.
    range: std::ops::Range<usize>,
    pub sampled: usize,
}

impl Miner {
    /// `min_camera_m`: the cameras of a match are at least this far apart
    /// (3DMatch: `MATCH_CAMERA_DISTANCE_M`).
    pub fn new(frags: &[Fragment], samples: usize, seed: u64, min_camera_m: f64) -> Result<Self> {
        Self::over(frags, 0..frags.len(), samples, seed, min_camera_m)
    }

    /// As `new`, drawing pairs from the fragments `range` of `frags` only
    /// (one group of a mixed training set).
    pub fn over(
        frags: &[Fragment],
        range: std::ops::Range<usize>,
        samples: usize,
        seed: u64,
        min_camera_m: f64,
    ) -> Result<Self> {
        if range.len() < 2 || range.end > frags.len() {
            return Err(Error::Usage(format!("mining needs at least 2 fragments, got {}", range.len())));
        }
        let cameras: Vec<Vector3<f64>> = frags.iter().map(Fragment::camera_world).collect();
        let pool: Vec<(usize, Vector3<f64>, Vec<usize>)> = range
            .clone()
            .into_par_iter()
            .flat_map_iter(|ia| {
                let a = &frags[ia];
                let mut rng = Rng::substream(seed, ia as u64);
                let mut out = Vec::new();
                for _ in 0..samples {
                    let p = a.cloud[rng.below(a.cloud.len())];
                    let pa = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                    let w = a.to_world(&pa);
                    let c: Vec<usize> = range
                        .clone()
                        .filter(|&j| {
                            j != ia
                                && same_scene(a, &frags[j])
                                && (cameras[j] - cameras[ia]).norm() >= min_camera_m
                                && frags[j].sees(&w)
                        })
                        .collect();
                    if !c.is_empty() {
                        out.push((ia, pa, c));
                    }
                }
                out
            })
            .collect();
        if pool.is_empty() {
            return Err(Error::Usage(format!(
                "no point of {} fragments is seen from cameras ≥ {min_camera_m} m apart: no matches to mine",
                range.len()
            )));
        }
        Ok(Miner { pool, sampled: samples * range.len(), range })
    }

    /// Matchable points found.
    pub fn matchable(&self) -> usize {
        self.pool.len()
    }

    /// `n` matches only (for the hardest-contrastive loss), from sub-streams of `seed`.
    pub fn matches(&self, frags: &[Fragment], n: usize, seed: u64, offset_m: f64) -> Vec<PairSample> {
        (0..n).into_par_iter().map(|i| self.one_match(frags, &mut Rng::substream(seed, i as u64), offset_m)).collect()
    }

    /// `n` pairs, alternating match / non-match (1:1), from sub-streams of `seed`.
    pub fn pairs(&self, frags: &[Fragment], n: usize, seed: u64) -> Vec<PairSample> {
        self.pairs_offset(frags, n, seed, 0.0)
    }

    /// As `pairs`, but with `offset_m > 0` a match's second centre is a
    /// random surface point of its fragment within `offset_m` of the true
    /// point (the true point when none is), as in registration, where two
    /// fragments' keypoints are sampled independently and the nearest
    /// partner of a keypoint lies a few centimetres from it.
    pub fn pairs_offset(&self, frags: &[Fragment], n: usize, seed: u64, offset_m: f64) -> Vec<PairSample> {
        (0..n)
            .into_par_iter()
            .map(|i| {
                let mut rng = Rng::substream(seed, i as u64);
                if i % 2 == 0 {
                    self.one_match(frags, &mut rng, offset_m)
                } else {
                    mine_nonmatch(frags, self.range.clone(), &mut rng)
                }
            })
            .collect()
    }

    fn one_match(&self, frags: &[Fragment], rng: &mut Rng, offset_m: f64) -> PairSample {
        let (ia, pa, c) = &self.pool[rng.below(self.pool.len())];
        let ib = c[rng.below(c.len())];
        let w = frags[*ia].to_world(pa);
        let b = &frags[ib];
        // The paper's rule: the partner is B's surface point nearest to w.
        let mut center = b.partner(&w).unwrap_or_else(|| b.to_fragment(&w));
        if offset_m > 0.0 {
            let q = [w.x as f32, w.y as f32, w.z as f32];
            let near = b
                .tree_world
                .query(&q)
                .within::<kiddo::SquaredEuclidean<f32>>((offset_m * offset_m) as f32)
                .unsorted()
                .execute();
            if !near.is_empty() {
                let p = b.cloud[near[rng.below(near.len())].item as usize];
                center = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            }
        }
        PairSample { a: PatchRef { fragment: *ia, center: *pa }, b: PatchRef { fragment: ib, center }, is_match: true }
    }
}

fn same_scene(a: &Fragment, b: &Fragment) -> bool {
    a.scene == b.scene
}

/// A non-match: two surface points of different fragments ≥ 0.1 m apart
/// (any two points of different scenes qualify).
fn mine_nonmatch(frags: &[Fragment], range: std::ops::Range<usize>, rng: &mut Rng) -> PairSample {
    loop {
        let ia = range.start + rng.below(range.len());
        let a = &frags[ia];
        let p = a.cloud[rng.below(a.cloud.len())];
        let pa = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let w = a.to_world(&pa);
        let ib = range.start + rng.below(range.len());
        if ib == ia {
            continue;
        }
        let b = &frags[ib];
        let q = b.cloud[rng.below(b.cloud.len())];
        let pb = Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64);
        if same_scene(a, b) && (b.to_world(&pb) - w).norm() < NONMATCH_DISTANCE_M {
            continue;
        }
        return PairSample {
            a: PatchRef { fragment: ia, center: pa },
            b: PatchRef { fragment: ib, center: pb },
            is_match: false,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    /// A fragment holding a 1 m × 1 m patch of the world plane z = 2 on a
    /// 5 mm grid, `shift` along x in its own coordinates.
    fn plane_fragment(index: usize, shift: f64, camera_x: f64) -> Fragment {
        let pose = Pose::from_parts(Translation3::new(-shift, 0.0, 0.0), UnitQuaternion::identity());
        let cloud: Vec<[f32; 3]> = (0..200)
            .flat_map(|i| (0..200).map(move |j| [(i as f64 * 0.005 + shift) as f32, (j as f64 * 0.005) as f32, 2.0]))
            .collect();
        // One camera, at world (camera_x, 0.5, 0).
        let cameras = vec![pose.inverse() * Pose::translation(camera_x, 0.5, 0.0)];
        let plan = PatchPlan { spec: PatchSpec::default(), frame: PatchFrame::Local };
        Fragment::new("plane", index, cloud, pose, cameras, Intrinsics::KINECT_V1, &plan, Path::new("plane.ply"))
            .unwrap()
    }

    #[test]
    fn a_fragments_cameras_come_from_the_log_beside_it() {
        let tmp = tempfile::tempdir().unwrap();
        let ply = tmp.path().join("cloud_bin_3.ply");
        // No log beside it, or not a cloud_bin_K.ply: no cameras, no error.
        assert!(fragment_cameras(&ply).unwrap().is_none());
        let m = |x: f64| Pose::from_parts(Translation3::new(x, 0.0, 0.0), UnitQuaternion::identity()).to_homogeneous();
        let entries: Vec<crate::io::trajectory::LogEntry> =
            (0..3).map(|k| crate::io::trajectory::LogEntry { i: k, j: k, n: 3, matrix: m(0.1 * k as f64) }).collect();
        let mut text = Vec::new();
        crate::io::trajectory::write_log(&mut text, &entries).unwrap();
        std::fs::write(tmp.path().join("fragment_3.log"), &text).unwrap();
        let cams = fragment_cameras(&ply).unwrap().expect("cameras");
        assert_eq!(cams.len(), 3);
        assert!((cams[2].translation.vector.x - 0.2).abs() < 1e-12);
        assert!(fragment_cameras(&tmp.path().join("cloud_bin_.ply")).unwrap().is_none());
        assert!(fragment_cameras(&tmp.path().join("scan_3.ply")).unwrap().is_none());
        // A broken log is an error naming it.
        std::fs::write(tmp.path().join("fragment_3.log"), "0 0 1\n1 2 3\n").unwrap();
        let e = fragment_cameras(&ply).unwrap_err().to_string();
        assert!(e.contains("fragment_3.log"), "{e}");
    }

    #[test]
    fn offset_matches_are_surface_points_near_the_true_point() {
        let frags = vec![plane_fragment(0, 0.0, 0.0), plane_fragment(1, 0.3, 1.5)];
        let miner = Miner::new(&frags, 500, 1, 1.0).unwrap();
        let dist = |p: &PairSample| {
            (frags[p.a.fragment].to_world(&p.a.center) - frags[p.b.fragment].to_world(&p.b.center)).norm()
        };
        let on_cloud = |p: &PatchRef| {
            frags[p.fragment]
                .cloud
                .iter()
                .any(|q| (Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64) - p.center).norm() < 1e-6)
        };
        let exact: Vec<PairSample> = miner.pairs(&frags, 200, 3).into_iter().filter(|p| p.is_match).collect();
        assert!(exact.iter().all(|p| dist(p) < 1e-6));
        let moved: Vec<PairSample> =
            miner.pairs_offset(&frags, 200, 3, 0.03).into_iter().filter(|p| p.is_match).collect();
        assert_eq!(moved.len(), 100);
        assert!(moved.iter().all(|p| dist(p) <= 0.03 + 1e-6 && on_cloud(&p.b)));
        let mean = moved.iter().map(dist).sum::<f64>() / moved.len() as f64;
        // Uniform over a 3 cm disc: mean distance 2 cm.
        assert!((mean - 0.02).abs() < 0.004, "mean offset {mean}");
    }
}
