//! `matchfuse bench keypoints`: the keypoint-matching benchmark (3DMatch
//! Table 1). Patch pairs, 1:1 matches and non-matches, mined seeded from
//! ground-truth fragments of the given scenes (default: the held-out test
//! scenes) with the training rules; each method describes both keypoints of
//! every pair, the L2 distance is the score, and the error is the FPR at
//! 95 % recall with the toolbox's protocol. Writes each method's distances
//! and the labels in the 3DMatch log format.

use matchfuse::descriptor::data::{Fragment, Miner, PairSample, PatchPlan};
use matchfuse::descriptor::handcrafted::{FpfhIndex, HandcraftedParams, SpinIndex};
use matchfuse::descriptor::metric::{fpr_at_95, fpr_at_95_any, write_values};
use matchfuse::error::{Error, Result};
use matchfuse::nn::train::{load_scenes, load_sets, pair_distances};
use matchfuse::nn::Network;
use nalgebra::Vector3;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub use matchfuse::descriptor::Method;

#[derive(Debug, Clone, serde::Serialize)]
pub struct MethodResult {
    pub method: String,
    /// The toolbox's FPR at 95 % recall (None when no threshold lands in its recall window).
    pub fpr95: Option<f64>,
    /// FPR at the smallest threshold with ≥ 95 % recall (always defined).
    pub fpr95_any: Option<f64>,
    pub seconds: f64,
    pub log: PathBuf,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct KeypointReport {
    pub scenes: Vec<PathBuf>,
    pub fragment_sets: Vec<PathBuf>,
    pub pairs: usize,
    pub matches: usize,
    pub fragments: usize,
    pub seed: u64,
    pub methods: Vec<MethodResult>,
}

/// Distances of `pairs` under a hand-crafted method.
fn handcrafted_distances(frags: &[Fragment], pairs: &[PairSample], method: Method) -> Vec<f64> {
    let params = HandcraftedParams::default();
    // Only the fragments the pairs use; each keeps its viewpoint (the
    // fragment's first camera, its origin).
    let mut used: Vec<usize> = pairs.iter().flat_map(|p| [p.a.fragment, p.b.fragment]).collect();
    used.sort_unstable();
    used.dedup();
    let mut by_frag: Vec<Vec<(usize, bool, Vector3<f64>)>> = vec![Vec::new(); frags.len()];
    for (i, p) in pairs.iter().enumerate() {
        by_frag[p.a.fragment].push((i, false, p.a.center));
        by_frag[p.b.fragment].push((i, true, p.b.center));
    }
    let dim = match method {
        Method::Fpfh => matchfuse::descriptor::handcrafted::FPFH_DIM,
        _ => matchfuse::descriptor::handcrafted::SPIN_DIM,
    };
    let mut desc = vec![vec![0f32; dim]; 2 * pairs.len()];
    for &f in &used {
        let view = Vector3::zeros();
        let out: Vec<(usize, Vec<f32>)> = match method {
            Method::Fpfh => {
                let idx = FpfhIndex::new(&frags[f].cloud, view, params);
                by_frag[f].par_iter().map(|(i, b, c)| (2 * i + *b as usize, idx.describe(c).to_vec())).collect()
            }
            _ => {
                let idx = SpinIndex::new(&frags[f].cloud, view, params);
                by_frag[f].par_iter().map(|(i, b, c)| (2 * i + *b as usize, idx.describe(c).to_vec())).collect()
            }
        };
        for (k, d) in out {
            desc[k] = d;
        }
    }
    (0..pairs.len())
        .map(|i| desc[2 * i].iter().zip(&desc[2 * i + 1]).map(|(a, b)| ((a - b) * (a - b)) as f64).sum::<f64>().sqrt())
        .collect()
}

pub struct KeypointBench<'a> {
    pub scenes: Vec<PathBuf>,
    /// Real fragment sets (3DMatch layout) mined besides the scenes.
    pub fragment_sets: Vec<PathBuf>,
    pub patches: usize,
    pub seed: u64,
    pub methods: Vec<Method>,
    pub net: &'a Network,
    pub out: PathBuf,
    /// Cameras of a match at least this far apart (3DMatch: 1 m).
    pub min_camera_m: f64,
}

pub fn run(b: &KeypointBench) -> Result<KeypointReport> {
    if b.patches < 4 {
        return Err(Error::Usage("--patches must be >= 4".into()));
    }
    let plan = PatchPlan::of(b.net);
    let mut frags = load_scenes(&b.scenes, &plan)?;
    frags.extend(load_sets(&b.fragment_sets, &plan)?);
    let miner = Miner::new(&frags, 20000, b.seed, b.min_camera_m)?;
    let pairs = miner.pairs(&frags, b.patches / 2, b.seed ^ 0xbe7c);
    let labels: Vec<bool> = pairs.iter().map(|p| p.is_match).collect();
    std::fs::create_dir_all(&b.out).map_err(|e| Error::io(&b.out, e))?;
    let gt = b.out.join("gt.log");
    let lv: Vec<f64> = labels.iter().map(|&m| if m { 1.0 } else { 0.0 }).collect();
    matchfuse::util::atomic::write_file(&gt, |w| write_values(w, &lv).map_err(|e| Error::io(&gt, e)))?;
    let mut methods = Vec::new();
    for &m in &b.methods {
        let t = Instant::now();
        let d = match m {
            Method::ThreeDMatch => pair_distances(b.net, &frags, &pairs),
            _ => handcrafted_distances(&frags, &pairs, m),
        };
        let log = b.out.join(format!("{}.log", m.name()));
        matchfuse::util::atomic::write_file(&log, |w| write_values(w, &d).map_err(|e| Error::io(&log, e)))?;
        methods.push(MethodResult {
            method: m.name().into(),
            fpr95: fpr_at_95(&d, &labels),
            fpr95_any: fpr_at_95_any(&d, &labels),
            seconds: t.elapsed().as_secs_f64(),
            log,
        });
    }
    Ok(KeypointReport {
        scenes: b.scenes.clone(),
        fragment_sets: b.fragment_sets.clone(),
        pairs: pairs.len(),
        matches: labels.iter().filter(|&&m| m).count(),
        fragments: frags.len(),
        seed: b.seed,
        methods,
    })
}

/// Score an external distance log against a label log.
pub fn score_files(log: &Path, labels: &Path) -> Result<Option<f64>> {
    let d = matchfuse::descriptor::metric::read_values(log)?;
    let l = matchfuse::descriptor::metric::read_labels(labels)?;
    if d.len() != l.len() {
        return Err(Error::input(
            log,
            format!("{} distances but {} has {} labels", d.len(), labels.display(), l.len()),
        ));
    }
    Ok(fpr_at_95(&d, &l))
}
