//! Quality figures against ground truth: ATE (RMSE of camera positions
//! after the best rigid alignment, Horn 1987) and RPE (RMSE of the
//! translational error of frame-to-frame motion, TUM's definition with a
//! one-frame step), mesh accuracy (distance of reconstructed vertices to the
//! true surface) and completeness (fraction of the true surface, sampled
//! uniformly by area, within a distance of the reconstruction).

pub mod registration;
pub mod tum;

use crate::datasets::Dataset;
use crate::error::Result;
use crate::fragments::{fragment_truth, FragmentSet, FramePoses};
use crate::geometry::mesh_distance::MeshDistance;
use crate::geometry::Pose;
use crate::io::ply::Mesh;
use crate::mapping::BaSection;
use crate::registration::fragment_pairs::{from_array, OverlapGrid, PairRecord};
use crate::registration::ransac::kabsch;
use crate::util::rng::Rng;
use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;

#[derive(Debug, Clone, Serialize)]
pub struct TrajectoryError {
    pub frames: usize,
    pub ate_rmse_m: f64,
    pub ate_median_m: f64,
    pub ate_max_m: f64,
    pub rpe_trans_m: f64,
    pub rpe_rot_deg: f64,
}

/// The rigid transform that best maps the estimated camera positions onto
/// the true ones (least squares over the frames; the ATE's alignment).
pub fn trajectory_alignment(est: &[Pose], truth: &[Pose]) -> Option<nalgebra::Isometry3<f64>> {
    if est.len() != truth.len() || est.len() < 2 {
        return None;
    }
    let a: Vec<Vector3<f64>> = est.iter().map(|p| p.translation.vector).collect();
    let b: Vec<Vector3<f64>> = truth.iter().map(|p| p.translation.vector).collect();
    // A degenerate estimate (fewer than three distinct positions, e.g. every
    // frame but the first failed to track) has no unique rotation: align the
    // centroids only.
    Some(kabsch(&a, &b).unwrap_or_else(|| {
        let c = |v: &[Vector3<f64>]| v.iter().sum::<Vector3<f64>>() / v.len() as f64;
        nalgebra::Isometry3::from_parts((c(&b) - c(&a)).into(), nalgebra::UnitQuaternion::identity())
    }))
}

/// The rigid transform that best maps the estimated frames onto the true
/// ones as whole poses: the chordal mean of `R_true · R_estᵀ` projected onto
/// SO(3), then the mean translation. Unlike the positions-only alignment of
/// the ATE it is well defined when the camera moved along a line or an arc
/// (what moving a mesh onto a reference needs).
pub fn pose_alignment(est: &[Pose], truth: &[Pose]) -> Option<nalgebra::Isometry3<f64>> {
    if est.len() != truth.len() || est.is_empty() {
        return None;
    }
    let m: nalgebra::Matrix3<f64> =
        est.iter().zip(truth).map(|(e, t)| (t.rotation * e.rotation.inverse()).to_rotation_matrix().into_inner()).sum();
    let r = nalgebra::UnitQuaternion::from_rotation_matrix(&crate::ba::init::project_to_so3(&m));
    let tr = est.iter().zip(truth).map(|(e, t)| t.translation.vector - r * e.translation.vector).sum::<Vector3<f64>>()
        / est.len() as f64;
    Some(nalgebra::Isometry3::from_parts(tr.into(), r))
}

/// Compare estimated and true world_from_camera poses of the same frames.
pub fn trajectory_error(est: &[Pose], truth: &[Pose]) -> Option<TrajectoryError> {
    let align = trajectory_alignment(est, truth)?;
    let errs: Vec<f64> = est
        .iter()
        .zip(truth)
        .map(|(x, y)| (align * nalgebra::Point3::from(x.translation.vector)).coords - y.translation.vector)
        .map(|d| d.norm())
        .collect();
    let ate = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
    let (mut t2, mut r2) = (0.0, 0.0);
    for i in 1..est.len() {
        let de = est[i - 1].inverse() * est[i];
        let dt = truth[i - 1].inverse() * truth[i];
        let e = dt.inverse() * de;
        t2 += e.translation.vector.norm_squared();
        r2 += e.rotation.angle().to_degrees().powi(2);
    }
    let m = (est.len() - 1) as f64;
    Some(TrajectoryError {
        frames: est.len(),
        ate_rmse_m: ate,
        ate_median_m: crate::util::stats::median(&mut errs.clone()),
        ate_max_m: errs.iter().cloned().fold(0.0, f64::max),
        rpe_trans_m: (t2 / m).sqrt(),
        rpe_rot_deg: (r2 / m).sqrt(),
    })
}

/// The ATE inside each fragment, each aligned on its own: what the
/// tracking contributes to the trajectory's error, apart from where the
/// registration and BA put the fragments (the whole run's ATE against
/// this one says how much the placement adds).
#[derive(Debug, Clone, Serialize)]
pub struct InFragmentError {
    /// RMSE over every frame, each against its own fragment's alignment.
    pub ate_rmse_m: f64,
    /// Each fragment's ATE RMSE (its frames aligned on their own; none
    /// for a fragment of one frame).
    pub per_fragment_rmse_m: Vec<Option<f64>>,
}

/// `InFragmentError` of frames whose poses come from the fragments
/// `fragment` (one per frame, non-decreasing, as `frame_poses` lists them).
pub fn in_fragment_error(est: &[Pose], truth: &[Pose], fragment: &[usize]) -> Option<InFragmentError> {
    if est.len() != truth.len() || est.len() != fragment.len() {
        return None;
    }
    let (mut sq, mut n, mut per) = (0.0, 0usize, Vec::new());
    let mut start = 0;
    while start < est.len() {
        let end = start + fragment[start..].iter().take_while(|&&k| k == fragment[start]).count();
        // A fragment of one frame has no error of its own to report.
        let e = trajectory_error(&est[start..end], &truth[start..end]);
        if let Some(e) = &e {
            sq += e.ate_rmse_m * e.ate_rmse_m * e.frames as f64;
            n += e.frames;
        }
        per.push(e.map(|e| e.ate_rmse_m));
        start = end;
    }
    (n > 0).then(|| InFragmentError { ate_rmse_m: (sq / n as f64).sqrt(), per_fragment_rmse_m: per })
}

#[derive(Debug, Clone, Serialize)]
pub struct MeshError {
    /// Reconstructed vertices scored (a sample of at most 200 000).
    pub vertices: usize,
    pub accuracy_median_m: f64,
    pub accuracy_p95_m: f64,
    /// Fraction of the true surface within `completeness_threshold_m` of the reconstruction.
    pub completeness: f64,
    pub completeness_threshold_m: f64,
    /// Distance from the true surface samples to the reconstruction.
    pub completeness_median_m: f64,
    pub completeness_p95_m: f64,
    pub truth_samples: usize,
}

/// Uniform samples on a mesh's triangles, one per `area_per_sample` m² (seeded).
pub fn sample_surface(m: &Mesh, area_per_sample: f64, max: usize, seed: u64) -> Vec<Vector3<f64>> {
    let v = |i: u32| {
        let p = m.vertices[i as usize];
        Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    };
    let areas: Vec<f64> =
        m.triangles.iter().map(|t| 0.5 * (v(t[1]) - v(t[0])).cross(&(v(t[2]) - v(t[0]))).norm()).collect();
    let total: f64 = areas.iter().sum();
    let count = ((total / area_per_sample) as usize).min(max).max(1);
    let mut cdf = Vec::with_capacity(areas.len());
    let mut acc = 0.0;
    for a in &areas {
        acc += a;
        cdf.push(acc);
    }
    let mut rng = Rng::new(seed);
    (0..count)
        .map(|_| {
            let x = rng.uniform() * total;
            let i = cdf.partition_point(|&c| c < x).min(m.triangles.len() - 1);
            let t = m.triangles[i];
            let (mut r1, mut r2) = (rng.uniform(), rng.uniform());
            if r1 + r2 > 1.0 {
                r1 = 1.0 - r1;
                r2 = 1.0 - r2;
            }
            v(t[0]) + (v(t[1]) - v(t[0])) * r1 + (v(t[2]) - v(t[0])) * r2
        })
        .collect()
}

/// Score a reconstructed mesh against the true surface. Completeness counts
/// only true surface seen from some camera (`seen` decides), so walls behind
/// furniture or outside every view do not count against a reconstruction.
pub fn mesh_error(
    est: &Mesh,
    truth: &Mesh,
    threshold: f64,
    seen: impl Fn(&Vector3<f64>) -> bool + Sync,
) -> Option<MeshError> {
    if est.vertices.is_empty() || truth.triangles.is_empty() {
        return None;
    }
    let cap = 0.5;
    let gt = MeshDistance::with_auto_cell(&truth.vertices, &truth.triangles);
    let step = (est.vertices.len() / 200_000).max(1);
    let mut acc: Vec<f64> = est
        .vertices
        .par_iter()
        .step_by(step)
        .map(|p| gt.distance(&Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64), cap))
        .collect();
    let vertices = acc.len();
    let samples: Vec<Vector3<f64>> =
        sample_surface(truth, 1e-4, 300_000, 7).into_par_iter().filter(|p| seen(p)).collect();
    let recon =
        if est.triangles.is_empty() { None } else { Some(MeshDistance::with_auto_cell(&est.vertices, &est.triangles)) };
    let mut comp: Vec<f64> = match &recon {
        Some(r) => samples.par_iter().map(|p| r.distance(p, cap)).collect(),
        None => Vec::new(),
    };
    let within = comp.iter().filter(|&&d| d <= threshold).count();
    let completeness = within as f64 / comp.len().max(1) as f64;
    Some(MeshError {
        vertices,
        accuracy_median_m: crate::util::stats::percentile(&mut acc, 0.5),
        accuracy_p95_m: crate::util::stats::percentile(&mut acc, 0.95),
        completeness,
        completeness_threshold_m: threshold,
        completeness_median_m: crate::util::stats::percentile(&mut comp, 0.5),
        completeness_p95_m: crate::util::stats::percentile(&mut comp, 0.95),
        truth_samples: comp.len(),
    })
}

/// The trajectory section of report.json: ATE/RPE against whatever poses
/// the dataset has, the TUM benchmark's protocol for TUM sequences, the
/// error inside each fragment, and the depth agreement across fragments.
#[derive(Debug, Clone, Serialize)]
pub struct TrajectorySection {
    pub frames: usize,
    pub ate_rmse_m: Option<f64>,
    pub rpe_trans_m: Option<f64>,
    pub detail: Option<TrajectoryError>,
    pub frames_without_ground_truth: usize,
    pub tum_benchmark: Option<crate::eval::tum::TumEvaluation>,
    pub in_fragment: Option<InFragmentError>,
    pub depth_agreement: DepthAgreementSection,
}

/// Depth agreement across fragments of our trajectory and of the dataset's poses.
#[derive(Debug, Clone, Serialize)]
pub struct DepthAgreementSection {
    pub ours: Option<f64>,
    pub given: Option<f64>,
    pub detail: crate::consistency::CrossAgreement,
}

/// Score the run's frames at their final poses: the section, and the
/// dataset's poses of those frames when it has them all.
pub fn trajectory_section(ds: &Dataset, fp: &FramePoses) -> Result<(TrajectorySection, Option<Vec<Pose>>)> {
    let (frames, frame_poses) = (&fp.frames[..], &fp.poses[..]);
    let truth = given_poses(ds, frames)?;
    // Every frame with a pose scores the trajectory; a dataset whose ground
    // truth misses some frames (motion capture associated by timestamp)
    // scores the frames that have one and counts the others.
    let (traj, without_truth) = match &truth {
        Some(t) => (trajectory_error(frame_poses, t), 0),
        None => {
            let (scored, missing) = partial_truth(ds, frames, frame_poses)?;
            (scored.and_then(|(e, t)| trajectory_error(&e, &t)), missing)
        }
    };
    let tum = tum_protocol(ds, frames, frame_poses)?;
    let in_fragment = truth.as_ref().and_then(|t| in_fragment_error(frame_poses, t, &fp.fragment));
    // Our trajectory against the depth itself, beside the dataset's poses when it has them.
    let mut trajectories = vec![frame_poses];
    if let Some(t) = truth.as_ref() {
        trajectories.push(t);
    }
    let agreement = crate::consistency::cross_fragment_agreement(ds, frames, &fp.fragment, &trajectories, 10, 0.02)?;
    let section = TrajectorySection {
        frames: frames.len(),
        ate_rmse_m: traj.as_ref().map(|t| t.ate_rmse_m),
        rpe_trans_m: traj.as_ref().map(|t| t.rpe_trans_m),
        detail: traj,
        frames_without_ground_truth: without_truth,
        tum_benchmark: tum,
        in_fragment,
        depth_agreement: DepthAgreementSection {
            ours: agreement.fractions.first().copied(),
            given: agreement.fractions.get(1).copied(),
            detail: agreement,
        },
    };
    Ok((section, truth))
}

/// The mesh section of report.json.
#[derive(Debug, Clone, Serialize)]
pub struct MeshSection {
    pub path: String,
    /// `gt_mesh.ply`, `fused from the dataset's poses` or `none`.
    pub reference: String,
    pub accuracy_median_m: Option<f64>,
    pub completeness: Option<f64>,
    pub detail: Option<MeshError>,
}

/// What the run's mesh is scored against.
pub enum MeshReference {
    /// The dataset's true surface (`gt_mesh.ply`, synthetic scenes): only
    /// the parts the frames saw count.
    Truth(Mesh),
    /// The mesh fused from the dataset's poses: ours is moved onto it by
    /// the alignment of our poses to `poses`.
    GivenPoses {
        mesh: Mesh,
        poses: Vec<Pose>,
    },
    None,
}

/// Score the mesh at `mesh_path` against `reference`.
pub fn mesh_section(ds: &Dataset, fp: &FramePoses, mesh_path: &Path, reference: &MeshReference) -> Result<MeshSection> {
    let (name, err) = match reference {
        MeshReference::Truth(truth_mesh) => {
            let est = crate::io::mesh::read_mesh_file(mesh_path)?;
            let seen = SeenTest::new(ds, &fp.frames, 10)?;
            ("gt_mesh.ply", mesh_error(&est, truth_mesh, 0.02, |p| seen.seen(p)))
        }
        MeshReference::GivenPoses { mesh, poses } => {
            let align = pose_alignment(&fp.poses, poses).expect("poses of the same frames");
            let mut est = crate::io::mesh::read_mesh_file(mesh_path)?;
            est.vertices = crate::geometry::transform_points(&align, &est.vertices);
            ("fused from the dataset's poses", mesh_error(&est, mesh, 0.02, |_| true))
        }
        MeshReference::None => ("none", None),
    };
    Ok(MeshSection {
        path: mesh_path.display().to_string(),
        reference: name.to_string(),
        accuracy_median_m: err.as_ref().map(|m| m.accuracy_median_m),
        completeness: err.as_ref().map(|m| m.completeness),
        detail: err,
    })
}

/// The registration section of report.json.
#[derive(Debug, Clone, Serialize)]
pub struct RegistrationSection {
    pub recall: Option<f64>,
    pub candidate_pairs: usize,
    pub registered_pairs: usize,
    pub detail: Option<RecallReport>,
}

/// Score the pair records against the dataset's fragment poses.
pub fn registration_section(
    ds: &Dataset,
    set: &FragmentSet,
    records: &[PairRecord],
    ba: &BaSection,
) -> Result<RegistrationSection> {
    let recall = registration_recall(ds, set, records, ba)?;
    Ok(RegistrationSection {
        recall: recall.as_ref().map(|r| r.recall),
        candidate_pairs: records.len(),
        registered_pairs: records.iter().filter(|r| r.verified).count(),
        detail: recall,
    })
}

/// Our poses and the dataset's of the same frames.
type ScoredPoses = (Vec<Pose>, Vec<Pose>);

/// When only some of `frames` have a pose: our poses and the dataset's of
/// those that do (at least three), and how many do not.
fn partial_truth(ds: &Dataset, frames: &[usize], est: &[Pose]) -> Result<(Option<ScoredPoses>, usize)> {
    let (mut e, mut t) = (Vec::new(), Vec::new());
    for (k, &i) in frames.iter().enumerate() {
        if let Some(p) = ds.pose(i)? {
            e.push(est[k]);
            t.push(p);
        }
    }
    let missing = frames.len() - t.len();
    Ok((if t.len() >= 3 { Some((e, t)) } else { None }, missing))
}

/// A TUM sequence's trajectory scored the TUM benchmark's way against the
/// whole of its `groundtruth.txt` (timestamp association within 20 ms, ATE,
/// RPE over 1 s), as published tables report it.
fn tum_protocol(ds: &Dataset, frames: &[usize], est: &[Pose]) -> Result<Option<crate::eval::tum::TumEvaluation>> {
    let gt_path = ds.root.join("groundtruth.txt");
    if ds.layout != crate::datasets::Layout::Tum || !gt_path.is_file() {
        return Ok(None);
    }
    let reference = crate::io::trajectory::parse_tum(&crate::io::text::read_text(&gt_path)?, &gt_path, true)?;
    let stamped: Vec<crate::io::trajectory::Stamped> = frames
        .iter()
        .zip(est)
        .filter_map(|(&i, p)| ds.frames[i].timestamp.map(|t| crate::io::trajectory::Stamped { timestamp: t, pose: *p }))
        .collect();
    Ok(crate::eval::tum::evaluate(&stamped, &reference, 0.0, crate::eval::tum::MAX_DT_S))
}

/// The dataset's poses of `frames` (read without decoding the images), or
/// None when the dataset has no poses or some frame lacks one.
pub fn given_poses(ds: &Dataset, frames: &[usize]) -> Result<Option<Vec<Pose>>> {
    if !ds.has_poses() {
        return Ok(None);
    }
    frames.iter().map(|&i| ds.pose(i)).collect()
}

#[derive(Debug, Clone, Serialize)]
pub struct RecallReport {
    /// Non-consecutive pairs whose true overlap is ≥ 30 %.
    pub true_pairs: usize,
    pub registered: usize,
    pub recall: f64,
    /// Verified pairs whose transform is > 0.2 m RMS from the truth.
    pub wrong: usize,
    /// Those pairs, `[a, b]`.
    pub wrong_pairs: Vec<[usize; 2]>,
    /// Wrong pairs kept in the final map (neither switched off by the line
    /// process nor rejected by BA): these bend the map.
    pub wrong_kept_by_ba: usize,
    /// Wrong pairs the line process switched off.
    pub wrong_switched_off: usize,
    /// Correct verified pairs (≤ 0.2 m RMS from the truth) it switched off.
    pub correct_switched_off: usize,
    /// Wrong pairs BA rejected.
    pub wrong_rejected_by_ba: usize,
    /// Wrong and correct pairs the depth check left out before the pose graph.
    pub wrong_contradicted_by_depth: usize,
    pub correct_contradicted_by_depth: usize,
    /// Wrong pairs whose raw depth frames agree with our relative pose at
    /// least as well as with the dataset's (the reference is doubtful there).
    pub wrong_but_depth_prefers_ours: Vec<[usize; 2]>,
}

/// Registration recall of the verified pairs against the true fragment poses
/// (Choi et al.'s rule: RMS error over the fragment's points ≤ 0.2 m; pairs
/// with j − i > 1 and true overlap ≥ 30 %).
pub fn registration_recall(
    ds: &Dataset,
    set: &FragmentSet,
    records: &[PairRecord],
    ba: &BaSection,
) -> Result<Option<RecallReport>> {
    let (ba_rejected, switched_off, contradicted) = (&ba.rejected(), &ba.switched_off(), &ba.depth_contradicted);
    let n = set.read_bases()?.len();
    let Some(truth) = fragment_truth(ds, set, n)? else { return Ok(None) };
    let grids: Vec<(OverlapGrid, Vec<Vector3<f64>>)> = (0..n)
        .into_par_iter()
        .map(|k| {
            let c = set.read_cloud(k)?;
            let sample: Vec<Vector3<f64>> = c
                .iter()
                .step_by((c.len() / 2000).max(1))
                .map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                .collect();
            Ok((OverlapGrid::new(&c), sample))
        })
        .collect::<Result<_>>()?;
    let (mut true_pairs, mut registered, mut wrong) = (0, 0, 0);
    for a in 0..n {
        for b in a + 2..n {
            let t = truth[a].inverse() * truth[b];
            if grids[a].0.overlap(&grids[b].0, &t) < 0.3 {
                continue;
            }
            true_pairs += 1;
            if let Some(r) = records.iter().find(|r| r.a == a && r.b == b && r.verified) {
                if rms(&from_array(&r.transform), &t, &grids[b].1) <= 0.2 {
                    registered += 1;
                }
            }
        }
    }
    let mut wrong_pairs = Vec::new();
    let mut correct_switched_off = 0;
    for r in records.iter().filter(|r| r.verified) {
        let t = truth[r.a].inverse() * truth[r.b];
        if rms(&from_array(&r.transform), &t, &grids[r.b].1) > 0.2 {
            wrong += 1;
            wrong_pairs.push([r.a, r.b]);
        } else if switched_off.contains(&[r.a, r.b]) {
            correct_switched_off += 1;
        }
    }
    let wrong_kept_by_ba = wrong_pairs
        .iter()
        .filter(|p| !ba_rejected.contains(p) && !switched_off.contains(p) && !contradicted.contains(p))
        .count();
    let wrong_contradicted_by_depth = wrong_pairs.iter().filter(|p| contradicted.contains(p)).count();
    let correct_contradicted_by_depth = contradicted.iter().filter(|p| !wrong_pairs.contains(p)).count();
    // A pair "wrong against the dataset's poses" whose raw depth agrees with
    // our pose at least as well as with the dataset's: the reference, not
    // the pair, is the doubtful one there.
    let check = |p: &[usize; 2]| ba.depth_check.iter().flatten().find(|c| [c.a, c.b] == *p);
    let wrong_but_depth_prefers_ours: Vec<[usize; 2]> = wrong_pairs
        .iter()
        .filter(|p| check(p).is_some_and(|c| matches!((c.ours_share, c.given_share), (Some(o), Some(g)) if o >= g)))
        .copied()
        .collect();
    let wrong_switched_off = wrong_pairs.iter().filter(|p| switched_off.contains(p)).count();
    let wrong_rejected_by_ba = wrong_pairs.iter().filter(|p| ba_rejected.contains(p)).count();
    Ok(Some(RecallReport {
        true_pairs,
        registered,
        recall: registered as f64 / true_pairs.max(1) as f64,
        wrong,
        wrong_pairs,
        wrong_kept_by_ba,
        wrong_switched_off,
        correct_switched_off,
        wrong_rejected_by_ba,
        wrong_contradicted_by_depth,
        correct_contradicted_by_depth,
        wrong_but_depth_prefers_ours,
    }))
}

pub fn rms(a: &Isometry3<f64>, b: &Isometry3<f64>, pts: &[Vector3<f64>]) -> f64 {
    if pts.is_empty() {
        return 0.0;
    }
    (pts.iter().map(|p| ((a * Point3::from(*p)) - (b * Point3::from(*p))).norm_squared()).sum::<f64>()
        / pts.len() as f64)
        .sqrt()
}

/// Whether a true-surface point was seen: it projects into one of a subset
/// of frames (given poses) where that frame's depth agrees within 3 cm.
pub(crate) struct SeenTest {
    pub(crate) views: Vec<(Pose, Vec<f32>)>,
    pub(crate) k: crate::geometry::Intrinsics,
}

impl SeenTest {
    pub(crate) fn new(ds: &Dataset, frames: &[usize], every: usize) -> Result<Self> {
        let mut views = Vec::new();
        for &i in frames.iter().step_by(every.max(1)) {
            let f = ds.read_frame(i)?;
            if let Some(p) = f.world_from_camera {
                views.push((p.inverse(), f.depth_m));
            }
        }
        Ok(SeenTest { views, k: ds.intrinsics })
    }

    pub(crate) fn seen(&self, p: &Vector3<f64>) -> bool {
        self.views.iter().any(|(cam_from_world, depth)| {
            let q = (cam_from_world * Point3::from(*p)).coords;
            if q.z <= 0.1 {
                return false;
            }
            let Some((u, v)) = self.k.project(&q) else { return false };
            let Some(idx) = self.k.pixel_index(u, v) else { return false };
            let d = depth[idx] as f64;
            d > 0.0 && (d - q.z).abs() < 0.03
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    /// Cameras along a straight line: the positions leave the rotation
    /// about the line free, the whole poses do not.
    #[test]
    fn pose_alignment_recovers_the_motion_of_a_straight_trajectory() {
        let truth: Vec<Pose> = (0..10)
            .map(|i| {
                Pose::from_parts(
                    Translation3::new(0.1 * i as f64, 0.0, 0.0),
                    UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.01 * i as f64, 0.0)),
                )
            })
            .collect();
        let g = Pose::from_parts(
            Translation3::new(0.5, -1.0, 2.0),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.7, 0.1, -0.2)),
        );
        let est: Vec<Pose> = truth.iter().map(|p| g.inverse() * p).collect();
        let a = pose_alignment(&est, &truth).unwrap();
        assert!((a.rotation.angle_to(&g.rotation)) < 1e-9, "{a:?}");
        assert!((a.translation.vector - g.translation.vector).norm() < 1e-9, "{a:?}");
    }

    #[test]
    fn a_degenerate_estimate_is_scored_by_its_centroid() {
        let truth: Vec<Pose> = (0..4).map(|i| Pose::translation(0.1 * i as f64, 0.0, 0.0)).collect();
        let stuck = vec![Pose::translation(5.0, 5.0, 5.0); 4];
        let e = trajectory_error(&stuck, &truth).unwrap();
        // Truth x = 0, 0.1, 0.2, 0.3 about its centroid 0.15.
        let expect = ((0.15f64.powi(2) * 2.0 + 0.05f64.powi(2) * 2.0) / 4.0).sqrt();
        assert!((e.ate_rmse_m - expect).abs() < 1e-12, "{e:?}");
    }

    /// `n` camera poses along a rising spiral, turning with it.
    fn spiral(n: usize) -> Vec<Pose> {
        (0..n)
            .map(|i| {
                let a = i as f64 * 0.1;
                Pose::from_parts(
                    Translation3::new(a.cos(), a.sin(), 0.1 * a),
                    UnitQuaternion::from_scaled_axis(Vector3::z() * a),
                )
            })
            .collect()
    }

    #[test]
    fn ate_is_zero_up_to_a_rigid_motion_and_sees_noise() {
        let truth = spiral(50);
        let g = Pose::from_parts(
            Translation3::new(1.0, -2.0, 0.5),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.1, 0.2, 0.3)),
        );
        let moved: Vec<Pose> = truth.iter().map(|p| g * p).collect();
        let e = trajectory_error(&moved, &truth).unwrap();
        assert!(e.ate_rmse_m < 1e-9 && e.rpe_trans_m < 1e-9, "{e:?}");
        let mut rng = Rng::new(1);
        let noisy: Vec<Pose> = truth
            .iter()
            .map(|p| {
                Pose::from_parts(
                    Translation3::from(
                        p.translation.vector + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.01,
                    ),
                    p.rotation,
                )
            })
            .collect();
        let e = trajectory_error(&noisy, &truth).unwrap();
        assert!(e.ate_rmse_m > 0.012 && e.ate_rmse_m < 0.022, "{e:?}");
    }

    #[test]
    fn in_fragment_error_separates_tracking_from_placement() {
        // A spiral of 60 frames in three fragments of 20 (and a last one of a
        // single frame); the second fragment is misplaced by a rigid motion,
        // the third tracked with 1 cm noise.
        let truth = spiral(61);
        let fragment: Vec<usize> = (0..61).map(|i| i / 20).collect();
        let misplace = Pose::from_parts(
            Translation3::new(0.1, 0.0, -0.05),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.05, 0.02)),
        );
        let mut rng = Rng::new(2);
        let est: Vec<Pose> = truth
            .iter()
            .zip(&fragment)
            .map(|(p, &k)| match k {
                1 => misplace * p,
                2 => Pose::from_parts(
                    Translation3::from(
                        p.translation.vector + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.01,
                    ),
                    p.rotation,
                ),
                _ => *p,
            })
            .collect();
        let whole = trajectory_error(&est, &truth).unwrap();
        let inside = in_fragment_error(&est, &truth, &fragment).unwrap();
        assert_eq!(inside.per_fragment_rmse_m.len(), 4);
        let per: Vec<f64> = inside.per_fragment_rmse_m[..3].iter().map(|e| e.unwrap()).collect();
        assert!(per[0] < 1e-9 && per[1] < 1e-9, "{per:?}");
        assert!(per[2] > 0.010 && per[2] < 0.025, "{per:?}");
        assert_eq!(inside.per_fragment_rmse_m[3], None, "one frame has no error of its own");
        // Pooled over the 60 frames the single noisy fragment counts a third.
        assert!((inside.ate_rmse_m - per[2] / 3f64.sqrt()).abs() < 1e-9, "{inside:?}");
        assert!(whole.ate_rmse_m > 3.0 * inside.ate_rmse_m, "{whole:?} vs {inside:?}");
    }

    #[test]
    fn mesh_scores_a_shifted_plane() {
        let square = |z: f32| Mesh {
            vertices: vec![[0.0, 0.0, z], [1.0, 0.0, z], [1.0, 1.0, z], [0.0, 1.0, z]],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            ..Default::default()
        };
        let e = mesh_error(&square(0.005), &square(0.0), 0.01, |_| true).unwrap();
        assert!((e.accuracy_median_m - 0.005).abs() < 1e-6);
        assert!((e.completeness - 1.0).abs() < 1e-9);
        let e = mesh_error(&square(0.02), &square(0.0), 0.01, |_| true).unwrap();
        assert_eq!(e.completeness, 0.0);
        let s = sample_surface(&square(0.0), 1e-4, 100_000, 1);
        assert_eq!(s.len(), 10_000);
    }
}
