//! `matchfuse bench registration SCENE.yaml …`: the geometric-registration
//! benchmark on our own scenes. Builds each scene's 50-frame fragments from
//! its poses, writes the scene's `gt.log`/`gt.info` (protocol rules), registers
//! every pair with each descriptor (+ RANSAC + ICP + the free-space check),
//! writes each method's result `.log` (a registered pair is reported when
//! its own estimated overlap exceeds 0.30, as the paper did) and scores it
//! with the evaluator; pairs whose true overlap is 10–30 % (the 3DLoMatch
//! range) are scored separately.

use matchfuse::descriptor::data::{gt_fragment_dir, gt_fragments, PatchPlan};
use matchfuse::descriptor::Method;
use matchfuse::error::{Error, Result};
use matchfuse::eval::registration::{score, write_info, InfoEntry, SceneScore};
use matchfuse::io::trajectory::{write_log, LogEntry};
use matchfuse::nn::Network;
use matchfuse::registration::compose::FragmentCloud;
use matchfuse::registration::groundtruth::ground_truth;
use matchfuse::registration::pair::{register, KeypointSampling, RegisterParams};
use matchfuse::registration::verify::VerifyParams;
use matchfuse::util::atomic::write_file;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Overlap above which a method reports a pair (the paper's rule).
pub const REPORT_OVERLAP: f64 = 0.3;

#[derive(Debug, Clone, serde::Serialize)]
pub struct MethodScene {
    pub method: String,
    pub score: SceneScore,
    /// The 10–30 % overlap pairs, scored on every registered pair (RANSAC
    /// found a transform and it passed the free-space check):
    /// their overlap is below the reporting threshold by definition, so
    /// the reported set would never hold them.
    pub low_overlap: SceneScore,
    pub seconds_per_pair: f64,
    pub ransac_seconds_per_pair: f64,
    pub matching_seconds_per_pair: f64,
    /// Describing one fragment's keypoints (seconds, mean over fragments).
    pub describe_seconds_per_fragment: f64,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct SceneReport {
    pub scene: String,
    pub fragments: usize,
    pub pairs: usize,
    pub dir: PathBuf,
    pub methods: Vec<MethodScene>,
}

fn save_log(path: &Path, entries: &[LogEntry]) -> Result<()> {
    write_file(path, |w| write_log(w, entries).map_err(|e| Error::io(path, e)))
}

fn save_info(path: &Path, entries: &[InfoEntry]) -> Result<()> {
    write_file(path, |w| write_info(w, entries).map_err(|e| Error::io(path, e)))
}

/// Run the benchmark on one scene.
pub fn run_scene(
    scene_file: &Path,
    methods: &[Method],
    net: &Network,
    keypoints: usize,
    sampling: KeypointSampling,
    seed: u64,
    verify: &VerifyParams,
) -> Result<SceneReport> {
    let scene = matchfuse::config::load_scene(scene_file)?;
    let mut frags = gt_fragments(&scene, &PatchPlan::of(net))?;
    let dir = gt_fragment_dir(&scene);
    // The clouds move out of the fragments (one copy in memory), into the ground truth and then the surfaces.
    let clouds: Vec<Vec<[f32; 3]>> = frags.iter_mut().map(|f| std::mem::take(&mut f.cloud)).collect();
    let poses: Vec<_> = frags.iter().map(|f| f.world_from_fragment).collect();
    // Ground truth at ≥ 30 % overlap, and the low-overlap (10–30 %) set.
    let (gt, info, overlaps) = ground_truth(&clouds, &poses, 0.1);
    let keep = |lo: bool| -> (Vec<LogEntry>, Vec<InfoEntry>) {
        gt.iter()
            .zip(&info)
            .zip(&overlaps)
            .filter(|(_, &o)| if lo { o < 0.3 } else { o >= 0.3 })
            .map(|((g, i), _)| (g.clone(), i.clone()))
            .unzip()
    };
    let (gt30, info30) = keep(false);
    let (gtlo, infolo) = keep(true);
    save_log(&dir.join("gt.log"), &gt30)?;
    save_info(&dir.join("gt.info"), &info30)?;
    save_log(&dir.join("gt-lo.log"), &gtlo)?;
    save_info(&dir.join("gt-lo.info"), &infolo)?;
    let n = frags.len();
    let fragments: Vec<FragmentCloud> = clouds
        .into_iter()
        .zip(&frags)
        .map(|(c, f)| FragmentCloud::with_cameras(c, &f.cameras, &f.intrinsics))
        .collect();
    let params = RegisterParams { seed, verify: *verify, ..Default::default() };
    let mut out = Vec::new();
    for &m in methods {
        let feats: Vec<_> = fragments
            .iter()
            .enumerate()
            .map(|(k, f)| f.features(keypoints, sampling, seed + k as u64, m, net))
            .collect();
        let t0 = Instant::now();
        let mut reported = Vec::new();
        let mut registered = Vec::new();
        let mut ransac_s = 0.0;
        let mut matching_s = 0.0;
        let mut pairs = 0;
        let mut csv = String::from("i,j,matches,inliers,trials,overlap,free_space_violation,registered,reported\n");
        for i in 0..n {
            for j in i + 1..n {
                let r = register(&feats[i], &feats[j], &fragments[i].surface, &fragments[j].surface, &params);
                ransac_s += r.ransac_seconds;
                matching_s += r.matching_seconds;
                pairs += 1;
                let ok = r.accepted();
                let v = &r.verification;
                let report = ok && v.overlap > REPORT_OVERLAP;
                csv += &format!(
                    "{i},{j},{},{},{},{:.4},{:.4},{},{}\n",
                    r.matches, r.inliers, r.trials, v.overlap, v.free_space, ok as u8, report as u8
                );
                if ok {
                    let entry = LogEntry { i, j, n, matrix: r.transform.to_homogeneous() };
                    if report {
                        reported.push(entry.clone());
                    }
                    registered.push(entry);
                }
            }
        }
        save_log(&dir.join(format!("{}.log", m.name())), &reported)?;
        let csv_path = dir.join(format!("{}-pairs.csv", m.name()));
        write_file(&csv_path, |w| w.write_all(csv.as_bytes()).map_err(|e| Error::io(&csv_path, e)))?;
        out.push(MethodScene {
            method: m.name().into(),
            score: score(&scene.name, &gt30, &info30, &reported),
            low_overlap: score(&scene.name, &gtlo, &infolo, &registered),
            seconds_per_pair: t0.elapsed().as_secs_f64() / pairs.max(1) as f64,
            ransac_seconds_per_pair: ransac_s / pairs.max(1) as f64,
            matching_seconds_per_pair: matching_s / pairs.max(1) as f64,
            describe_seconds_per_fragment: feats.iter().map(|f| f.seconds).sum::<f64>() / n.max(1) as f64,
        });
    }
    Ok(SceneReport { scene: scene.name, fragments: n, pairs: n * (n - 1) / 2, dir, methods: out })
}
