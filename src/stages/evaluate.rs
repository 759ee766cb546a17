//! The evaluation over [`matchfuse::eval`]: trajectory, mesh and registration
//! against whatever truth the dataset has (always recomputed: cheap, and
//! reads only outputs); the mesh fused from the dataset's poses, the
//! reference on real data, is cached.

use super::runner::{config_key, Cache, Ctx, Runner};
use crate::report::StageClock;
use matchfuse::error::Result;
use matchfuse::eval::{mesh_section, registration_section, trajectory_section, MeshReference};
use matchfuse::fragments::FramePoses;
use matchfuse::fusion::{fuse_global, FusionConfig};
use matchfuse::io::mesh::{read_mesh_file, write_mesh_file};
use matchfuse::mapping::BaSection;
use matchfuse::registration::fragment_pairs::PairRecord;
use serde::Serialize;

/// The figures `compare` tabulates.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Metrics {
    pub ate_rmse_m: Option<f64>,
    pub rpe_trans_m: Option<f64>,
    pub mesh_accuracy_median_m: Option<f64>,
    pub mesh_completeness: Option<f64>,
    pub registered_pairs: usize,
    pub candidate_pairs: usize,
    pub registration_recall: Option<f64>,
    /// Depth agreement across fragments (`consistency::cross_fragment_agreement`,
    /// every 10th frame, 2 cm) of our trajectory, and of the dataset's poses.
    pub depth_agreement: Option<f64>,
    pub depth_agreement_given: Option<f64>,
    pub seconds: f64,
}

/// What the report page takes from the evaluation besides the figures.
pub(crate) struct Evaluation {
    /// Verified pairs more than 20 cm from the dataset's relative pose.
    pub(crate) wrong: Vec<[usize; 2]>,
    /// The dataset's poses of the run's frames moved onto ours (aligned as whole poses), where it has them.
    pub(crate) truth: Option<Vec<matchfuse::geometry::Pose>>,
}

pub(crate) fn evaluate_stage(
    runner: &mut Runner,
    cx: &Ctx,
    key_ingest: &str,
    records: &[PairRecord],
    ba: &BaSection,
    fp: &FramePoses,
) -> Result<(Metrics, Evaluation)> {
    let t = StageClock::start();
    let (trajectory, truth) = trajectory_section(cx.ds, fp)?;
    let truth_for_page = truth.clone();
    let gt_mesh_path = cx.ds.root.join("gt_mesh.ply");
    let reference = if gt_mesh_path.exists() {
        MeshReference::Truth(read_mesh_file(&gt_mesh_path)?)
    } else if let Some(poses) = truth {
        MeshReference::GivenPoses { mesh: reference_mesh(runner, cx, key_ingest, fp, &poses)?, poses }
    } else {
        MeshReference::None
    };
    let mesh = mesh_section(cx.ds, fp, &cx.result_dir.join("mesh.ply"), &reference)?;
    let registration = registration_section(cx.ds, &cx.frags, records, ba)?;
    let metrics = Metrics {
        ate_rmse_m: trajectory.ate_rmse_m,
        rpe_trans_m: trajectory.rpe_trans_m,
        mesh_accuracy_median_m: mesh.accuracy_median_m,
        mesh_completeness: mesh.completeness,
        registered_pairs: registration.registered_pairs,
        candidate_pairs: registration.candidate_pairs,
        registration_recall: registration.recall,
        depth_agreement: trajectory.depth_agreement.ours,
        depth_agreement_given: trajectory.depth_agreement.given,
        seconds: 0.0,
    };
    runner.report.section("trajectory", &trajectory);
    runner.report.section("mesh", &mesh);
    runner.report.section("registration", &registration);
    runner.report.stage("evaluate", &t);
    let wrong = registration.detail.map(|d| d.wrong_pairs).unwrap_or_default();
    let aligned_truth = match &truth_for_page {
        Some(t) => matchfuse::eval::pose_alignment(t, &fp.poses).map(|a| t.iter().map(|p| a * p).collect()),
        None => None,
    };
    Ok((metrics, Evaluation { wrong, truth: aligned_truth }))
}

/// The mesh of the run's frames fused at the dataset's poses
/// (`mesh_given_poses.ply`), cached with the ingest key and the fusion config.
fn reference_mesh(
    runner: &mut Runner,
    cx: &Ctx,
    key_ingest: &str,
    fp: &FramePoses,
    truth: &[matchfuse::geometry::Pose],
) -> Result<matchfuse::io::ply::Mesh> {
    let ref_path = cx.result_dir.join("mesh_given_poses.ply");
    let cfg = FusionConfig::of(cx.p);
    let key = config_key("reference-mesh", &[key_ingest], &(&fp.frames, &cfg));
    let _: (String, bool) =
        runner.cached(Cache::Result.stage("reference-mesh", &key, std::slice::from_ref(&ref_path)), || {
            let (vol, _, _) = fuse_global(&cfg, cx.ds, &fp.frames, truth, "reference mesh")?;
            let m = matchfuse::tsdf::marching_cubes::extract_checked(&vol)?;
            write_mesh_file(&ref_path, &m)?;
            Ok(ref_path.display().to_string())
        })?;
    read_mesh_file(&ref_path)
}
