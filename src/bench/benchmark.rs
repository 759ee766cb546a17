//! `matchfuse bench registration --benchmark DIR…`: the real 3DMatch
//! registration benchmark on its published fragments (`cloud_bin_K.ply`,
//! any PLY cloud, e.g. the 2.5 cm downsampled clouds FCGF, Predator and
//! GeoTransformer are evaluated on) against the published `gt.log` /
//! `gt.info` of each scene and of 3DLoMatch. Every listed pair is
//! registered with each method (keypoints, descriptors, mutual matches,
//! RANSAC, ICP, the verifier) and scored by three protocols:
//!
//! * **registration recall** (RR) as the later papers compute it: the
//!   estimate of every pair counts, verified or not; a non-consecutive pair
//!   succeeds when its Choi error against `gt.info` is ≤ 0.2²;
//! * the **3DMatch paper's** recall and precision: a pair is reported when
//!   the verifier accepts it and its estimated overlap exceeds 0.30 (with
//!   `--all-pairs` every fragment pair is registered, so precision counts
//!   the wrong alignments of non-overlapping pairs too; without it only the
//!   listed pairs are, and precision is an upper bound);
//! * **feature-match recall** (FMR): the share of pairs whose mutual matches
//!   are ≥ 5 % within 10 cm under the truth, and the mean **inlier ratio**
//!   (IR), over all listed pairs.
//!
//! It also counts the verifier's **false rejections** (the estimate is
//! within the Choi threshold, the verifier says no) and **wrong
//! acceptances** (the estimate is wrong, the verifier says yes), and judges
//! each true alignment itself (its free-space share calibrates the limit).
//! Layout: `DIR` is a scene folder of clouds or a folder of scene folders;
//! the ground truth is `GT/<scene>-evaluation/gt.{log,info}` and
//! `GT/3DLoMatch/<scene>/gt.{log,info}`, with `GT` from `--gt` or the
//! `3dmatch-benchmark-gt` folder beside the clouds' root.
//!
//! Cost: describing is done once per fragment; a pair costs matching
//! O(k²·d), RANSAC O(trials · matches) and ICP + verification O(points).

use matchfuse::descriptor::Method;
use matchfuse::error::{Error, Result};
use matchfuse::eval::registration::{read_ground_truth, rmse2, score, InfoEntry, SceneScore, SUCCESS_RMSE2};
use matchfuse::fragments::FragmentSet;
use matchfuse::geometry::pose::pose_from_matrix;
use matchfuse::geometry::Intrinsics;
use matchfuse::io::trajectory::{write_log, LogEntry};
use matchfuse::nn::Network;
use matchfuse::registration::compose::FragmentCloud;
use matchfuse::registration::pair::{register, Features, KeypointSampling, RegisterParams};
use matchfuse::registration::verify::{verify, Verdict, VerifyParams};
use matchfuse::util::atomic::{write_bytes, write_file};
use nalgebra::{Matrix4, Point3};
use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};

/// Overlap above which a verified pair is reported (the 3DMatch paper's rule).
pub const REPORT_OVERLAP: f64 = 0.3;
pub use matchfuse::descriptor::metric::{FMR_DISTANCE_M, FMR_INLIER_RATIO};

pub use matchfuse::eval::registration::GroundTruth;

/// One benchmark scene: its clouds and ground truth.
#[derive(Debug, Clone)]
pub struct BenchmarkScene {
    pub name: String,
    pub dir: PathBuf,
    /// Fragments in the scene (the logs' `n`).
    pub fragments: usize,
    /// 3DMatch's pairs (≥ 30 % overlap).
    pub gt: GroundTruth,
    /// 3DLoMatch's pairs (10–30 %), when its files are there.
    pub lo: Option<GroundTruth>,
}

/// Whether `dir` holds a scene's clouds (some `cloud_bin_K.ply`).
fn is_scene(dir: &Path) -> bool {
    FragmentSet::new(dir).cloud_indices().is_ok_and(|ks| !ks.is_empty())
}

/// The scenes named by `inputs` (scene folders, or folders of them) with
/// their ground truth from `gt_root` (default: `3dmatch-benchmark-gt`
/// beside the clouds' root).
pub fn discover(inputs: &[PathBuf], gt_root: Option<&Path>) -> Result<Vec<BenchmarkScene>> {
    let mut dirs: Vec<PathBuf> = Vec::new();
    for input in inputs {
        if is_scene(input) {
            dirs.push(input.clone());
        } else if input.is_dir() {
            let mut subs: Vec<PathBuf> =
                matchfuse::datasets::list_dirs(input)?.into_iter().filter(|d| is_scene(d)).collect();
            if subs.is_empty() {
                return Err(Error::input(
                    input,
                    "expected a scene folder of cloud_bin_K.ply clouds, or a folder of them",
                ));
            }
            subs.sort();
            dirs.extend(subs);
        } else {
            return Err(Error::input(input, "expected a folder of benchmark clouds"));
        }
    }
    dirs.into_iter()
        .map(|dir| {
            let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let root = match gt_root {
                Some(r) => r.to_path_buf(),
                None => dir.parent().and_then(|p| p.parent()).unwrap_or(Path::new(".")).join("3dmatch-benchmark-gt"),
            };
            let gt_dir = root.join(format!("{name}-evaluation"));
            if !gt_dir.join("gt.log").is_file() {
                return Err(Error::input(
                    &gt_dir,
                    format!("expected gt.log and gt.info of scene `{name}` here (set the ground-truth root with --gt)"),
                ));
            }
            let gt = read_ground_truth(&gt_dir)?;
            let lo_dir = root.join("3DLoMatch").join(&name);
            let lo = if lo_dir.join("gt.log").is_file() { Some(read_ground_truth(&lo_dir)?) } else { None };
            let fragments = gt.log.first().map(|e| e.n).unwrap_or(0);
            if let Some(l) = lo.as_ref().and_then(|l| l.log.first()).filter(|e| e.n != fragments) {
                return Err(Error::input(
                    lo_dir.join("gt.log"),
                    format!("{} fragments, but the scene's gt.log says {fragments}", l.n),
                ));
            }
            Ok(BenchmarkScene { name, dir, fragments, gt, lo })
        })
        .collect()
}

/// Which protocol's list a pair comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PairSet {
    ThreeDMatch,
    LoMatch,
    /// Not a ground-truth pair (`--all-pairs`).
    Other,
}

/// One registered pair.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PairOutcome {
    pub i: usize,
    pub j: usize,
    pub set: PairSet,
    pub matches: usize,
    /// Share of the mutual matches within `FMR_DISTANCE_M` under the truth.
    pub inlier_ratio: Option<f64>,
    pub ransac_inliers: usize,
    pub overlap: f64,
    pub free_space: f64,
    pub verdict: Verdict,
    /// Choi error² of the estimate (None: not a ground-truth pair, or undefined).
    pub rmse2: Option<f64>,
    pub correct: bool,
    pub matching_seconds: f64,
    pub ransac_seconds: f64,
    pub verify_seconds: f64,
    pub transform: [f64; 16],
}

/// Scores of one method on one protocol's pairs.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ProtocolScore {
    pub pairs: usize,
    /// Non-consecutive pairs (what RR divides by).
    pub counted: usize,
    pub registration_recall: f64,
    pub feature_match_recall: f64,
    pub inlier_ratio: f64,
    pub false_rejections: usize,
    pub wrong_acceptances: usize,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct MethodScene {
    pub method: String,
    pub threedmatch: ProtocolScore,
    pub lomatch: Option<ProtocolScore>,
    /// The 3DMatch paper's protocol on the registered pairs.
    pub paper: SceneScore,
    pub describe_seconds_per_fragment: f64,
    pub matching_seconds_per_pair: f64,
    pub ransac_seconds_per_pair: f64,
    pub verify_seconds_per_pair: f64,
}

/// The verifier on the true alignments of the ground-truth pairs.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct TruthCheck {
    pub pairs: usize,
    /// True alignments the verifier rejects.
    pub rejected: usize,
    pub max_free_space: f64,
    /// The largest free-space shares, high first (up to 5), with their pairs.
    pub worst: Vec<(usize, usize, f64)>,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct SceneResult {
    pub scene: String,
    pub fragments: usize,
    pub truth: TruthCheck,
    pub methods: Vec<MethodScene>,
}

/// Settings of a benchmark run.
pub struct BenchmarkRun<'a> {
    pub methods: &'a [Method],
    pub net: &'a Network,
    pub keypoints: usize,
    pub seed: u64,
    pub estimator: matchfuse::registration::pair::PairEstimator,
    pub correspondences: matchfuse::registration::pair::Correspondences,
    /// The sensor of every fragment (`None`: the scene folder's `camera.txt`, else `Intrinsics::KINECT_V1`).
    pub camera: Option<Intrinsics>,
    pub verify: VerifyParams,
    /// Register every fragment pair (the paper's protocol), not only the listed ones.
    pub all_pairs: bool,
    pub out: PathBuf,
}

/// Score one protocol's outcomes.
fn protocol_score(outcomes: &[&PairOutcome]) -> ProtocolScore {
    let counted: Vec<&&PairOutcome> = outcomes.iter().filter(|o| o.j > o.i + 1).collect();
    let ir: Vec<f64> = outcomes.iter().filter_map(|o| o.inlier_ratio).collect();
    let n = outcomes.len().max(1) as f64;
    ProtocolScore {
        pairs: outcomes.len(),
        counted: counted.len(),
        registration_recall: counted.iter().filter(|o| o.correct).count() as f64 / counted.len().max(1) as f64,
        feature_match_recall: ir.iter().filter(|&&r| r >= FMR_INLIER_RATIO).count() as f64 / n,
        inlier_ratio: ir.iter().sum::<f64>() / n,
        false_rejections: outcomes.iter().filter(|o| o.correct && o.verdict != Verdict::Accepted).count(),
        wrong_acceptances: outcomes.iter().filter(|o| !o.correct && o.verdict == Verdict::Accepted).count(),
    }
}

fn save_log(path: &Path, entries: &[LogEntry]) -> Result<()> {
    write_file(path, |w| write_log(w, entries).map_err(|e| Error::io(path, e)))
}

/// Run the benchmark on one scene.
/// A listed pair's protocol, true transform and information matrix.
type PairTruth = (PairSet, Matrix4<f64>, nalgebra::Matrix6<f64>);

pub fn run_scene(scene: &BenchmarkScene, run: &BenchmarkRun) -> Result<SceneResult> {
    let n = scene.fragments;
    // The pairs: 3DMatch's, 3DLoMatch's, and with --all-pairs every other.
    let mut truth: HashMap<(usize, usize), PairTruth> = HashMap::new();
    for (set, gt) in [(PairSet::ThreeDMatch, Some(&scene.gt)), (PairSet::LoMatch, scene.lo.as_ref())] {
        let Some(gt) = gt else { continue };
        let info: HashMap<(usize, usize), &InfoEntry> = gt.info.iter().map(|e| ((e.i, e.j), e)).collect();
        for e in &gt.log {
            truth.entry((e.i, e.j)).or_insert((set, e.matrix, info[&(e.i, e.j)].info));
        }
    }
    let mut pairs: Vec<(usize, usize)> = truth.keys().copied().collect();
    if run.all_pairs {
        pairs = (0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))).collect();
    }
    pairs.sort_unstable();
    let used: BTreeSet<usize> = pairs.iter().flat_map(|&(i, j)| [i, j]).collect();
    let pb = matchfuse::util::progress_bar(used.len() as u64, "surfaces");
    let mut fragments: HashMap<usize, FragmentCloud> = HashMap::new();
    for &k in &used {
        fragments.insert(k, FragmentCloud::load(&FragmentSet::new(&scene.dir).cloud_path(k), run.camera)?);
        pb.inc(1);
    }
    let surface = |k: usize| &fragments[&k].surface;
    pb.finish_and_clear();
    // The verifier on the true alignments.
    let mut tc = TruthCheck::default();
    let mut worst: Vec<(usize, usize, f64)> = Vec::new();
    let mut csv = String::from("i,j,set,overlap,inlier_rmse_m,free_space,verdict\n");
    let mut listed: Vec<(&(usize, usize), &PairTruth)> = truth.iter().collect();
    listed.sort_by_key(|x| *x.0);
    for (&(i, j), (set, t, _)) in listed {
        let Ok(t) = pose_from_matrix(t) else { continue };
        let v = verify(surface(i), surface(j), &t, &run.verify);
        csv +=
            &format!("{i},{j},{set:?},{:.4},{:.4},{:.4},{:?}\n", v.overlap, v.inlier_rmse_m, v.free_space, v.verdict);
        tc.pairs += 1;
        tc.rejected += (!v.accepted()) as usize;
        tc.max_free_space = tc.max_free_space.max(v.free_space);
        worst.push((i, j, v.free_space));
    }
    worst.sort_by(|a, b| b.2.total_cmp(&a.2).then((a.0, a.1).cmp(&(b.0, b.1))));
    tc.worst = worst.into_iter().take(5).collect();
    let out_dir = run.out.join(&scene.name);
    write_bytes(&out_dir.join("truth.csv"), csv.as_bytes())?;

    let mut methods = Vec::new();
    for &m in run.methods {
        let pb = matchfuse::util::progress_bar(used.len() as u64, &format!("{} describe", m.name()));
        let mut feats: HashMap<usize, Features> = HashMap::new();
        for &k in &used {
            let f = fragments[&k].features(run.keypoints, KeypointSampling::Random, run.seed + k as u64, m, run.net);
            feats.insert(k, f);
            pb.inc(1);
        }
        pb.finish_and_clear();
        let pb = matchfuse::util::progress_bar(pairs.len() as u64, &format!("{} pairs", m.name()));
        let mut outcomes = Vec::with_capacity(pairs.len());
        for &(i, j) in &pairs {
            let params = RegisterParams {
                seed: run.seed,
                estimator: run.estimator,
                correspondences: run.correspondences,
                verify: run.verify,
            };
            let r = register(&feats[&i], &feats[&j], surface(i), surface(j), &params);
            let gt = truth.get(&(i, j));
            let est = r.transform.to_homogeneous();
            let inlier_ratio = gt.and_then(|(_, t, _)| {
                let t = pose_from_matrix(t).ok()?;
                let good = r
                    .matched
                    .iter()
                    .filter(|(pb, pa)| (t * Point3::from(*pb) - Point3::from(*pa)).norm() <= FMR_DISTANCE_M)
                    .count();
                Some(good as f64 / r.matched.len().max(1) as f64)
            });
            let rmse2 = gt.and_then(|(_, t, info)| rmse2(t, &est, info));
            outcomes.push(PairOutcome {
                i,
                j,
                set: gt.map(|g| g.0).unwrap_or(PairSet::Other),
                matches: r.matches,
                inlier_ratio,
                ransac_inliers: r.inliers,
                overlap: r.verification.overlap,
                free_space: r.verification.free_space,
                verdict: r.verification.verdict,
                rmse2,
                correct: rmse2.is_some_and(|p| p <= SUCCESS_RMSE2),
                matching_seconds: r.matching_seconds,
                ransac_seconds: r.ransac_seconds,
                verify_seconds: r.verify_seconds,
                transform: matchfuse::registration::fragment_pairs::to_array(&r.transform),
            });
            pb.inc(1);
        }
        pb.finish_and_clear();
        methods.push(score_method(scene, m, &outcomes, &feats, &out_dir)?);
    }
    Ok(SceneResult { scene: scene.name.clone(), fragments: n, truth: tc, methods })
}

/// Score and save one method's outcomes on a scene.
fn score_method(
    scene: &BenchmarkScene,
    m: Method,
    outcomes: &[PairOutcome],
    feats: &HashMap<usize, Features>,
    out_dir: &Path,
) -> Result<MethodScene> {
    let n = scene.fragments;
    let entry = |o: &PairOutcome| LogEntry { i: o.i, j: o.j, n, matrix: Matrix4::from_row_slice(&o.transform) };
    let of = |set: PairSet| -> Vec<&PairOutcome> { outcomes.iter().filter(|o| o.set == set).collect() };
    // Every estimate of each protocol's pairs (RR), and the paper's reported set.
    let all3: Vec<LogEntry> = of(PairSet::ThreeDMatch).into_iter().map(entry).collect();
    let reported: Vec<LogEntry> =
        outcomes.iter().filter(|o| o.verdict == Verdict::Accepted && o.overlap > REPORT_OVERLAP).map(entry).collect();
    save_log(&out_dir.join(format!("{}.log", m.name())), &all3)?;
    save_log(&out_dir.join(format!("{}-reported.log", m.name())), &reported)?;
    if scene.lo.is_some() {
        let lo: Vec<LogEntry> = of(PairSet::LoMatch).into_iter().map(entry).collect();
        save_log(&out_dir.join(format!("{}-3dlomatch.log", m.name())), &lo)?;
    }
    let mut csv = String::from(
        "i,j,set,matches,inlier_ratio,ransac_inliers,overlap,free_space,verdict,rmse2,correct,matching_s,ransac_s,verify_s\n",
    );
    for o in outcomes {
        csv += &format!(
            "{},{},{:?},{},{},{},{:.4},{:.4},{:?},{},{},{:.4},{:.4},{:.4}\n",
            o.i,
            o.j,
            o.set,
            o.matches,
            o.inlier_ratio.map(|r| format!("{r:.4}")).unwrap_or_default(),
            o.ransac_inliers,
            o.overlap,
            o.free_space,
            o.verdict,
            o.rmse2.map(|r| format!("{r:.5}")).unwrap_or_default(),
            o.correct as u8,
            o.matching_seconds,
            o.ransac_seconds,
            o.verify_seconds
        );
    }
    write_bytes(&out_dir.join(format!("{}-pairs.csv", m.name())), csv.as_bytes())?;
    let np = outcomes.len().max(1) as f64;
    Ok(MethodScene {
        method: m.name().into(),
        threedmatch: protocol_score(&of(PairSet::ThreeDMatch)),
        lomatch: scene.lo.as_ref().map(|_| protocol_score(&of(PairSet::LoMatch))),
        paper: score(&scene.name, &scene.gt.log, &scene.gt.info, &reported),
        describe_seconds_per_fragment: feats.values().map(|f| f.seconds).sum::<f64>() / feats.len().max(1) as f64,
        matching_seconds_per_pair: outcomes.iter().map(|o| o.matching_seconds).sum::<f64>() / np,
        ransac_seconds_per_pair: outcomes.iter().map(|o| o.ransac_seconds).sum::<f64>() / np,
        verify_seconds_per_pair: outcomes.iter().map(|o| o.verify_seconds).sum::<f64>() / np,
    })
}

/// Means over scenes of one method.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MethodMean {
    pub method: String,
    pub registration_recall: f64,
    pub lomatch_registration_recall: Option<f64>,
    pub feature_match_recall: f64,
    pub inlier_ratio: f64,
    pub paper_recall: f64,
    pub paper_precision: f64,
    pub false_rejections: usize,
    pub wrong_acceptances: usize,
    pub lomatch_false_rejections: usize,
    pub seconds_per_pair: f64,
    pub describe_seconds_per_fragment: f64,
}

/// The mean over scenes of each method.
pub fn means(results: &[SceneResult], methods: &[Method]) -> Vec<MethodMean> {
    methods
        .iter()
        .map(|m| {
            let rows: Vec<&MethodScene> =
                results.iter().flat_map(|r| r.methods.iter().filter(|x| x.method == m.name())).collect();
            let k = rows.len().max(1) as f64;
            let mean = |f: &dyn Fn(&MethodScene) -> f64| rows.iter().map(|r| f(r)).sum::<f64>() / k;
            let lo: Vec<&ProtocolScore> = rows.iter().filter_map(|r| r.lomatch.as_ref()).collect();
            let (pr, pp) =
                matchfuse::eval::registration::mean(&rows.iter().map(|r| r.paper.clone()).collect::<Vec<_>>());
            MethodMean {
                method: m.name().into(),
                registration_recall: mean(&|r| r.threedmatch.registration_recall),
                lomatch_registration_recall: (!lo.is_empty())
                    .then(|| lo.iter().map(|l| l.registration_recall).sum::<f64>() / lo.len() as f64),
                feature_match_recall: mean(&|r| r.threedmatch.feature_match_recall),
                inlier_ratio: mean(&|r| r.threedmatch.inlier_ratio),
                paper_recall: pr,
                paper_precision: pp,
                false_rejections: rows.iter().map(|r| r.threedmatch.false_rejections).sum(),
                wrong_acceptances: rows.iter().map(|r| r.threedmatch.wrong_acceptances).sum(),
                lomatch_false_rejections: lo.iter().map(|l| l.false_rejections).sum(),
                seconds_per_pair: mean(&|r| {
                    r.matching_seconds_per_pair + r.ransac_seconds_per_pair + r.verify_seconds_per_pair
                }),
                describe_seconds_per_fragment: mean(&|r| r.describe_seconds_per_fragment),
            }
        })
        .collect()
}

/// A whole benchmark run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchmarkReport {
    pub keypoints: usize,
    pub estimator: matchfuse::registration::pair::PairEstimator,
    pub seed: u64,
    pub all_pairs: bool,
    pub verify: VerifyParams,
    pub scenes: Vec<SceneResult>,
    pub means: Vec<MethodMean>,
    pub seconds: f64,
}

/// Run every scene of `inputs`, write `report.json` into the output folder.
pub fn run(inputs: &[PathBuf], gt_root: Option<&Path>, run: &BenchmarkRun) -> Result<BenchmarkReport> {
    let t0 = std::time::Instant::now();
    let scenes = discover(inputs, gt_root)?;
    let mut results = Vec::with_capacity(scenes.len());
    for s in &scenes {
        results.push(run_scene(s, run)?);
    }
    let report = BenchmarkReport {
        keypoints: run.keypoints,
        estimator: run.estimator,
        seed: run.seed,
        all_pairs: run.all_pairs,
        verify: run.verify,
        means: means(&results, run.methods),
        scenes: results,
        seconds: t0.elapsed().as_secs_f64(),
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| Error::Internal(e.to_string()))?;
    write_bytes(&run.out.join("report.json"), json.as_bytes())?;
    Ok(report)
}

fn pct(x: f64) -> String {
    format!("{:.2}", 100.0 * x)
}

/// The report as terminal lines: one row per scene and method, the means.
pub fn table(r: &BenchmarkReport) -> Vec<String> {
    let mut out = vec![format!(
        "{:<52} {:<8} {:>7} {:>8} {:>7} {:>7} {:>8} {:>9} {:>6} {:>6} {:>8} {:>8}",
        "scene", "method", "RR %", "LoRR %", "FMR %", "IR %", "paper R", "paper P", "FRej", "WAcc", "s/pair", "s/frag"
    )];
    for s in &r.scenes {
        for m in &s.methods {
            out.push(format!(
                "{:<52} {:<8} {:>7} {:>8} {:>7} {:>7} {:>8} {:>9} {:>6} {:>6} {:>8.3} {:>8.2}",
                s.scene,
                m.method,
                pct(m.threedmatch.registration_recall),
                m.lomatch.as_ref().map(|l| pct(l.registration_recall)).unwrap_or_else(|| "-".into()),
                pct(m.threedmatch.feature_match_recall),
                pct(m.threedmatch.inlier_ratio),
                pct(m.paper.recall),
                m.paper.precision.map(pct).unwrap_or_else(|| "-".into()),
                m.threedmatch.false_rejections + m.lomatch.as_ref().map(|l| l.false_rejections).unwrap_or(0),
                m.threedmatch.wrong_acceptances + m.lomatch.as_ref().map(|l| l.wrong_acceptances).unwrap_or(0),
                m.matching_seconds_per_pair + m.ransac_seconds_per_pair + m.verify_seconds_per_pair,
                m.describe_seconds_per_fragment
            ));
        }
        out.push(format!(
            "{:<52} truth    {} true alignments, {} rejected by the verifier, free space at most {}%",
            s.scene,
            s.truth.pairs,
            s.truth.rejected,
            pct(s.truth.max_free_space)
        ));
    }
    for m in &r.means {
        out.push(format!(
            "mean {:<8} RR {}% 3DLoMatch RR {}% FMR {}% IR {}% | paper recall {}% precision {}%{} | false rejections {} (3DLoMatch {}), wrong acceptances {} | {:.3} s/pair, {:.2} s/fragment",
            m.method,
            pct(m.registration_recall),
            m.lomatch_registration_recall.map(pct).unwrap_or_else(|| "-".into()),
            pct(m.feature_match_recall),
            pct(m.inlier_ratio),
            pct(m.paper_recall),
            pct(m.paper_precision),
            if r.all_pairs { "" } else { " (listed pairs only)" },
            m.false_rejections,
            m.lomatch_false_rejections,
            m.wrong_acceptances,
            m.seconds_per_pair,
            m.describe_seconds_per_fragment
        ));
    }
    out
}
