//! `matchfuse train configs/train.yaml`: self-supervised training of the
//! descriptor network (3DMatch §4): correspondences mined on the fly from
//! fragments with known world poses — synthetic or real scenes fused with
//! their own poses (`scenes`) and real fragment sets such as the 3DMatch
//! benchmark's SUN3D scenes (`fragment_sets`), mixed in every batch by
//! `real_fraction` — never from the test scenes. Two losses:
//!
//! * `contrastive` (the paper's): pairs balanced 1:1 between matches and
//!   random non-matches, `½d²` / `½max(0, m − d)²` with margin m;
//! * `hardest` (FCGF's hardest-contrastive, Choy et al. 2019): the batch is
//!   `batch` matches; each anchor's non-match is the hardest (nearest in
//!   descriptor space) of the other matches' patches that lies ≥ 0.1 m away
//!   in the world, in both directions, so the network learns to separate
//!   the look-alikes that mutual nearest-neighbour matching confuses.
//!
//! SGD with momentum and weight decay, seeded. Every batch's pairs come
//! from the sub-stream (seed, iteration), so a resumed run continues
//! exactly where it stopped. Checkpoints (weights + momentum) every
//! `checkpoint_every` iterations; every `validate_every`, the FPR at 95 %
//! recall on a fixed validation set and, with validation fragment sets,
//! the feature-match recall of up to 12 of their overlapping pairs.
//!
//! Cost per iteration: `batch` pairs × (2 patches' distance transforms +
//! 2 forward + 2 backward passes), parallel over pairs (`hardest`: one more
//! forward per patch, to find the negatives before the backward pass).

use super::layers::{contrastive, Conv3};
use super::{weights, Network, PatchFrame, Provenance, Workspace, PATCH_VOXELS};
use crate::config::validate::Checker;
use crate::descriptor::data::{
    gt_fragments, load_fragment_set, Fragment, Miner, PairSample, PatchPlan, MATCH_CAMERA_DISTANCE_M,
    NONMATCH_DISTANCE_M,
};
use crate::descriptor::metric::fpr_at_95_any;
use crate::descriptor::tdf::PatchScratch;
use crate::error::{ConfigErrors, Error, Result};
use indicatif::ProgressStyle;
use rayon::prelude::*;
use serde::Deserialize;
use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The training loss (see the module's notes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
pub enum Loss {
    #[default]
    #[serde(rename = "contrastive")]
    Contrastive,
    #[serde(rename = "hardest")]
    Hardest,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Training scenes (YAML, relative to this file).
    #[serde(default)]
    pub scenes: Vec<PathBuf>,
    /// Scenes of the fixed validation set (held out from training).
    #[serde(default)]
    pub validation_scenes: Vec<PathBuf>,
    /// Real fragment sets with world poses (3DMatch benchmark layout:
    /// `cloud_bin_K.ply` + `cloud_bin_K.info.txt`), relative to this file.
    #[serde(default)]
    pub fragment_sets: Vec<PathBuf>,
    /// Held-out fragment sets for validation.
    #[serde(default)]
    pub validation_fragment_sets: Vec<PathBuf>,
    /// Share of each batch's pairs mined from `fragment_sets` (the rest from
    /// `scenes`); default: 1 with fragment sets alone, 0 with scenes alone.
    #[serde(default)]
    pub real_fraction: Option<f64>,
    /// Width multiplier (1.0 = the paper) of the paper's layer layout.
    #[serde(default = "one")]
    pub width: f64,
    /// Output channels of each 3³ conv (instead of the paper's × width).
    #[serde(default)]
    pub channels: Option<Vec<usize>>,
    /// Convs (0-based) followed by a 2³ max-pool (default: the paper's [1]).
    #[serde(default)]
    pub pools: Option<Vec<usize>>,
    /// Patch construction (TDF voxel, input density); default the paper's.
    #[serde(default)]
    pub patch: crate::descriptor::patch::PatchSpec,
    #[serde(default)]
    pub loss: Loss,
    pub iterations: u64,
    /// Pairs per batch (half matches).
    pub batch: usize,
    pub learning_rate: f64,
    /// Multiply the learning rate by `lr_gamma` every `lr_step` iterations (0 = never).
    #[serde(default)]
    pub lr_step: u64,
    #[serde(default = "one")]
    pub lr_gamma: f64,
    /// Multiply the learning rate by `lr_gamma` at each of these iterations
    /// (a multi-step schedule; instead of `lr_step`).
    #[serde(default)]
    pub lr_milestones: Vec<u64>,
    pub momentum: f64,
    pub weight_decay: f64,
    #[serde(default = "one")]
    pub margin: f64,
    pub seed: u64,
    /// Rotate each training patch by a random angle about the camera's
    /// vertical axis (y), so the network learns the yaw invariance that
    /// matches between far-apart cameras need (not in the paper; its
    /// data had more views per point). With `patch_frame: lrf`, the patch
    /// spins about its normal instead (`augment_spin_deg`). Validation
    /// patches are never rotated.
    #[serde(default)]
    pub augment_yaw: bool,
    /// Patch orientation (`camera`, the paper's, or `lrf`, local frames).
    #[serde(default)]
    pub patch_frame: PatchFrame,
    /// With `patch_frame: lrf` and `augment_yaw`, upright frames turn by up
    /// to this many degrees about the normal (the camera's roll and normal
    /// errors), the others by any angle (their x is not repeatable).
    #[serde(default = "default_spin")]
    pub augment_spin_deg: f64,
    /// A training match's second centre is a random surface point within
    /// this distance of the true point (metres; 0 = the true point, the
    /// paper's rule), so that the descriptor tolerates the few centimetres
    /// between two fragments' independently sampled keypoints in
    /// registration. Validation pairs always use the true point.
    #[serde(default)]
    pub positive_offset_m: f64,
    pub validation_pairs: usize,
    pub validate_every: u64,
    pub checkpoint_every: u64,
    /// Also keep every checkpoint as `checkpoints/checkpoint-N.mfnet` (for
    /// choosing the model by validation FPR afterwards).
    #[serde(default)]
    pub keep_checkpoints: bool,
    /// Output folder (checkpoints, log, final model), relative to this file.
    pub output: PathBuf,
}

fn one() -> f64 {
    1.0
}

fn default_spin() -> f64 {
    10.0
}

impl TrainConfig {
    /// The share of real pairs per batch.
    pub fn real_share(&self) -> f64 {
        self.real_fraction.unwrap_or(if self.fragment_sets.is_empty() { 0.0 } else { 1.0 })
    }

    /// A fresh network of the configured layers.
    pub fn network(&self) -> std::result::Result<Network, String> {
        let mut net = match (&self.channels, &self.pools) {
            (None, None) => Network::new(self.width, self.seed),
            (ch, pools) => {
                let ch = ch.clone().unwrap_or_else(|| super::channels(self.width).to_vec());
                Network::build(&ch, pools.as_deref().unwrap_or(&super::PAPER_POOLS), self.seed)?
            }
        };
        net.frame = self.patch_frame;
        net.patch = self.patch;
        Ok(net)
    }

    fn check(&self, c: &mut Checker) {
        c.rule(
            !self.scenes.is_empty() || !self.fragment_sets.is_empty(),
            "scenes",
            "[]",
            "at least one training scene or fragment set",
        );
        c.rule(
            !self.validation_scenes.is_empty() || !self.validation_fragment_sets.is_empty(),
            "validation_scenes",
            "[]",
            "at least one validation scene or fragment set",
        );
        c.rule(self.width > 0.0 && self.width <= 1.0, "width", self.width, "in (0, 1]");
        if let Some(f) = self.real_fraction {
            c.in_range("real_fraction", f, 0.0, 1.0);
            c.rule(
                f == 0.0 || !self.fragment_sets.is_empty(),
                "real_fraction",
                f,
                "0 without fragment_sets to draw real pairs from",
            );
            c.rule(f == 1.0 || !self.scenes.is_empty(), "real_fraction", f, "1 without scenes to draw the rest from");
        }
        if let Err(e) = self.network() {
            c.rule(false, "channels", format!("{:?} pools {:?}", self.channels, self.pools), &e);
        }
        c.positive("patch.voxel_m", self.patch.voxel_m);
        c.in_range("patch.density_m", self.patch.density_m, 0.0, 0.1);
        c.at_least("iterations", self.iterations, 1);
        c.at_least("batch", self.batch, 2);
        c.positive("learning_rate", self.learning_rate);
        c.in_range("momentum", self.momentum, 0.0, 0.999);
        c.in_range("weight_decay", self.weight_decay, 0.0, 0.1);
        c.positive("margin", self.margin);
        c.in_range("augment_spin_deg", self.augment_spin_deg, 0.0, 180.0);
        c.in_range("positive_offset_m", self.positive_offset_m, 0.0, NONMATCH_DISTANCE_M / 2.0);
        c.in_range("lr_gamma", self.lr_gamma, 1e-6, 1.0);
        c.rule(
            self.lr_milestones.is_empty() || self.lr_step == 0,
            "lr_milestones",
            format!("{:?}", self.lr_milestones),
            "either lr_step or lr_milestones, not both",
        );
        c.rule(
            self.lr_milestones.windows(2).all(|w| w[0] < w[1]),
            "lr_milestones",
            format!("{:?}", self.lr_milestones),
            "increasing iteration numbers",
        );
        c.at_least("validation_pairs", self.validation_pairs, 100);
        c.at_least("validate_every", self.validate_every, 1);
        c.at_least("checkpoint_every", self.checkpoint_every, 1);
    }
}

/// Load and validate a training config; paths become relative to the caller.
pub fn load_config(path: &Path) -> Result<TrainConfig> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut cfg: TrainConfig = crate::config::yaml::parse(&text, path).map_err(|i| ConfigErrors(vec![i]))?;
    let mut c = Checker::new("");
    cfg.check(&mut c);
    if !c.violations.is_empty() {
        return Err(ConfigErrors(crate::config::located(c.violations, path, &text, &[])).into());
    }
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let fix = |p: &PathBuf| crate::config::normalize(&base.join(p));
    cfg.scenes = cfg.scenes.iter().map(fix).collect();
    cfg.validation_scenes = cfg.validation_scenes.iter().map(fix).collect();
    cfg.fragment_sets = cfg.fragment_sets.iter().map(fix).collect();
    cfg.validation_fragment_sets = cfg.validation_fragment_sets.iter().map(fix).collect();
    cfg.output = fix(&cfg.output);
    Ok(cfg)
}

/// Load every scene's ground-truth fragments (building them when missing).
pub fn load_scenes(paths: &[PathBuf], plan: &PatchPlan) -> Result<Vec<Fragment>> {
    let mut all = Vec::new();
    for p in paths {
        let scene = crate::config::load_scene(p)?;
        all.extend(gt_fragments(&scene, plan)?);
    }
    Ok(all)
}

/// Load every real fragment set.
pub fn load_sets(paths: &[PathBuf], plan: &PatchPlan) -> Result<Vec<Fragment>> {
    let mut all = Vec::new();
    for p in paths {
        all.extend(load_fragment_set(p, plan)?);
    }
    Ok(all)
}

/// Per-thread buffers of a pair: two workspaces, patch scratch, two patches.
type PairBuffers = (Workspace, Workspace, PatchScratch, Vec<f32>, Vec<f32>);

thread_local! {
    static PAIR: RefCell<PairBuffers> =
        RefCell::new((Workspace::default(), Workspace::default(), PatchScratch::default(), vec![0.0; PATCH_VOXELS], vec![0.0; PATCH_VOXELS]));
}

/// Descriptor distances of pairs (for validation and benchmarks).
pub fn pair_distances(net: &Network, frags: &[Fragment], pairs: &[PairSample]) -> Vec<f64> {
    pairs
        .par_iter()
        .map(|p| {
            PAIR.with(|cell| {
                let (wa, wb, s, pa, pb) = &mut *cell.borrow_mut();
                frags[p.a.fragment].patches.patch(&p.a.center, None, s, pa);
                frags[p.b.fragment].patches.patch(&p.b.center, None, s, pb);
                net.forward(pa, wa);
                net.forward(pb, wb);
                wa.output().iter().zip(wb.output()).map(|(x, y)| ((x - y) * (x - y)) as f64).sum::<f64>().sqrt()
            })
        })
        .collect()
}

/// One training batch: its pairs of fragment points, the contrastive margin,
/// and the augmentation (the iteration's seed, the largest spin about the
/// normal in degrees; `None`: patches as they are).
#[derive(Clone, Copy)]
struct Batch<'a> {
    frags: &'a [Fragment],
    pairs: &'a [PairSample],
    margin: f32,
    augment: Option<u64>,
    spin_deg: f64,
}

/// Loss and gradients of one batch (gradients summed, not yet averaged).
fn batch_gradients(net: &Network, batch: &Batch) -> (f64, Vec<Conv3>) {
    let Batch { frags, pairs, margin, augment, spin_deg } = *batch;
    pair_gradients(net, pairs.len(), margin, |i, s, pa, pb| {
        let p = &pairs[i];
        fill_pair(frags, p, augment.map(|seed| (seed, i as u64)), spin_deg, s, pa, pb);
        p.is_match
    })
}

/// Write pair `p`'s two patches; with `augment = (seed, i)` each turned at
/// random (`PatchSource::patch`) from the sub-stream (seed, i).
fn fill_pair(
    frags: &[Fragment],
    p: &PairSample,
    augment: Option<(u64, u64)>,
    spin_deg: f64,
    s: &mut PatchScratch,
    pa: &mut [f32],
    pb: &mut [f32],
) {
    match augment {
        None => {
            frags[p.a.fragment].patches.patch(&p.a.center, None, s, pa);
            frags[p.b.fragment].patches.patch(&p.b.center, None, s, pb);
        }
        Some((seed, i)) => {
            let mut rng = crate::util::rng::Rng::substream(seed, i);
            let max = spin_deg.to_radians();
            frags[p.a.fragment].patches.patch(&p.a.center, Some((&mut rng, max)), s, pa);
            frags[p.b.fragment].patches.patch(&p.b.center, Some((&mut rng, max)), s, pb);
        }
    }
}

/// The hardest-contrastive loss of a batch of matches and its summed
/// gradients: each pair's `½d²`, plus for each of its two patches
/// `½max(0, m − d)²` to the nearest (in descriptor space) patch of the
/// other side among the pairs whose point lies ≥ `NONMATCH_DISTANCE_M`
/// away (or in another scene). Three passes: patches and descriptors; the
/// loss and ∂L/∂descriptor; forward again and backward, per patch.
fn hardest_gradients(net: &Network, batch: &Batch) -> (f64, Vec<Conv3>) {
    let Batch { frags, pairs, margin, augment, spin_deg } = *batch;
    let n = pairs.len();
    let dim = net.descriptor_dim();
    // Pass 1: the 2n patches (a_i at 2i, b_i at 2i + 1) and descriptors.
    let mut patches = vec![0f32; 2 * n * PATCH_VOXELS];
    patches.par_chunks_mut(2 * PATCH_VOXELS).enumerate().for_each(|(i, two)| {
        let (pa, pb) = two.split_at_mut(PATCH_VOXELS);
        PAIR.with(|cell| {
            let s = &mut cell.borrow_mut().2;
            fill_pair(frags, &pairs[i], augment.map(|seed| (seed, i as u64)), spin_deg, s, pa, pb);
        });
    });
    let desc = net.describe(&patches);
    let world: Vec<(usize, nalgebra::Vector3<f64>)> =
        pairs.iter().map(|p| (p.a.fragment, frags[p.a.fragment].to_world(&p.a.center))).collect();
    let far = |i: usize, j: usize| {
        frags[world[i].0].scene != frags[world[j].0].scene || (world[i].1 - world[j].1).norm() >= NONMATCH_DISTANCE_M
    };
    let d = |x: usize, y: usize| -> f32 {
        desc[x * dim..(x + 1) * dim]
            .iter()
            .zip(&desc[y * dim..(y + 1) * dim])
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f32>()
            .sqrt()
    };
    // Pass 2: loss and ∂L/∂descriptor of every patch.
    let mut grad = vec![0f32; 2 * n * dim];
    let mut loss = 0.0f64;
    let mut g = vec![0f32; dim];
    for i in 0..n {
        let (a, b) = (2 * i, 2 * i + 1);
        loss += contrastive(&desc[a * dim..(a + 1) * dim], &desc[b * dim..(b + 1) * dim], true, margin, &mut g) as f64;
        for k in 0..dim {
            grad[a * dim + k] += g[k];
            grad[b * dim + k] -= g[k];
        }
        // a_i against the other pairs' b, and b_i against their a.
        for (x, side) in [(a, 1usize), (b, 0usize)] {
            let Some(y) = (0..n)
                .filter(|&j| j != i && far(i, j))
                .map(|j| 2 * j + side)
                .min_by(|&p, &q| d(x, p).total_cmp(&d(x, q)))
            else {
                continue;
            };
            let l = contrastive(&desc[x * dim..(x + 1) * dim], &desc[y * dim..(y + 1) * dim], false, margin, &mut g);
            loss += 0.5 * l as f64;
            for k in 0..dim {
                grad[x * dim + k] += 0.5 * g[k];
                grad[y * dim + k] -= 0.5 * g[k];
            }
        }
    }
    // Pass 3: backward every patch with its gradient.
    let grads = (0..2 * n)
        .into_par_iter()
        .fold(
            || net.zeros_like(),
            |mut grads, x| {
                PAIR.with(|cell| {
                    let wa = &mut cell.borrow_mut().0;
                    net.forward(&patches[x * PATCH_VOXELS..(x + 1) * PATCH_VOXELS], wa);
                    net.backward(&grad[x * dim..(x + 1) * dim], wa, &mut grads);
                });
                grads
            },
        )
        .reduce(|| net.zeros_like(), add_grads);
    (loss, grads)
}

fn add_grads(mut ga: Vec<Conv3>, gb: Vec<Conv3>) -> Vec<Conv3> {
    for (a, b) in ga.iter_mut().zip(&gb) {
        a.w.iter_mut().zip(&b.w).for_each(|(x, y)| *x += y);
        a.b.iter_mut().zip(&b.b).for_each(|(x, y)| *x += y);
    }
    ga
}

/// Loss and summed gradients of `n` pairs; `fill(i, scratch, a, b)` writes
/// pair i's two patches and returns whether they match. Parallel over pairs.
pub fn pair_gradients<F>(net: &Network, n: usize, margin: f32, fill: F) -> (f64, Vec<Conv3>)
where
    F: Fn(usize, &mut PatchScratch, &mut [f32], &mut [f32]) -> bool + Sync,
{
    (0..n)
        .into_par_iter()
        .fold(
            || (0.0f64, net.zeros_like()),
            |(loss, mut grads), i| {
                let l = PAIR.with(|cell| {
                    let (wa, wb, s, pa, pb) = &mut *cell.borrow_mut();
                    let is_match = fill(i, s, pa, pb);
                    net.forward(pa, wa);
                    net.forward(pb, wb);
                    let mut ga = vec![0.0; net.descriptor_dim()];
                    let l = contrastive(wa.output(), wb.output(), is_match, margin, &mut ga);
                    let gb: Vec<f32> = ga.iter().map(|v| -v).collect();
                    net.backward(&ga, wa, &mut grads);
                    net.backward(&gb, wb, &mut grads);
                    l
                });
                (loss + l as f64, grads)
            },
        )
        .reduce(|| (0.0, net.zeros_like()), |(la, ga), (lb, gb)| (la + lb, add_grads(ga, gb)))
}

/// SGD with momentum and weight decay (Caffe/Marvin form):
/// `v ← μ·v − lr·(g/B + λ·w)`, `w ← w + v` (no decay on biases).
pub fn sgd_step(net: &mut Network, vel: &mut [Conv3], grads: &[Conv3], batch: usize, lr: f64, mu: f64, wd: f64) {
    let (lr, mu, wd, inv) = (lr as f32, mu as f32, wd as f32, 1.0 / batch as f32);
    for ((c, v), g) in net.convs.iter_mut().zip(vel.iter_mut()).zip(grads) {
        for ((w, vw), gw) in c.w.iter_mut().zip(&mut v.w).zip(&g.w) {
            *vw = mu * *vw - lr * (gw * inv + wd * *w);
            *w += *vw;
        }
        for ((b, vb), gb) in c.b.iter_mut().zip(&mut v.b).zip(&g.b) {
            *vb = mu * *vb - lr * gb * inv;
            *b += *vb;
        }
    }
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct TrainSummary {
    pub iterations: u64,
    pub final_loss: f64,
    pub validation_fpr95: Option<f64>,
    /// Feature-match recall of the validation fragment sets' pairs.
    pub validation_fmr: Option<f64>,
    pub seconds: f64,
    pub model: PathBuf,
    pub params: usize,
}

/// The training fragments: synthetic/scene fragments first, then the real
/// fragment sets, with a miner for each group.
struct TrainingData {
    frags: Vec<Fragment>,
    scenes: Option<Miner>,
    real: Option<Miner>,
    real_share: f64,
}

impl TrainingData {
    fn load(cfg: &TrainConfig, plan: &PatchPlan) -> Result<Self> {
        let mut frags = load_scenes(&cfg.scenes, plan)?;
        let n_scene = frags.len();
        frags.extend(load_sets(&cfg.fragment_sets, plan)?);
        let scenes = (n_scene > 0).then(|| Miner::over(&frags, 0..n_scene, 20000, cfg.seed, MATCH_CAMERA_DISTANCE_M));
        // Real sets have several times more fragments per scene.
        let real = (frags.len() > n_scene)
            .then(|| Miner::over(&frags, n_scene..frags.len(), 5000, cfg.seed ^ 0x5e7, MATCH_CAMERA_DISTANCE_M));
        Ok(TrainingData { scenes: scenes.transpose()?, real: real.transpose()?, real_share: cfg.real_share(), frags })
    }

    /// Batch `it`'s pairs: each slot real with probability `real_share`,
    /// from the sub-stream (seed, it). `matches_only`: every slot a match.
    fn batch(&self, cfg: &TrainConfig, it: u64, matches_only: bool) -> Vec<PairSample> {
        let seed = cfg.seed.wrapping_mul(1_000_003).wrapping_add(it);
        let mut rng = crate::util::rng::Rng::substream(seed, u64::MAX);
        let real = (0..cfg.batch).filter(|_| rng.uniform() < self.real_share).count();
        let mut out = Vec::with_capacity(cfg.batch);
        for (miner, n, sub) in [(&self.real, real, 1u64), (&self.scenes, cfg.batch - real, 2)] {
            let (Some(m), true) = (miner, n > 0) else { continue };
            let s = seed.wrapping_mul(31).wrapping_add(sub);
            if matches_only {
                out.extend(m.matches(&self.frags, n, s, cfg.positive_offset_m));
            } else {
                out.extend(m.pairs_offset(&self.frags, n, s, cfg.positive_offset_m));
            }
        }
        out
    }
}

/// Fixed validation data: labelled pairs (FPR@95) and, from the validation
/// fragment sets, overlapping fragment pairs (feature-match recall).
struct Validation {
    frags: Vec<Fragment>,
    pairs: Vec<PairSample>,
    labels: Vec<bool>,
    fmr_pairs: Vec<(usize, usize)>,
}

/// Keypoints per fragment of the validation feature-match recall.
const VALIDATION_KEYPOINTS: usize = 1000;
/// Overlapping pairs of the validation feature-match recall.
const VALIDATION_FMR_PAIRS: usize = 12;

impl Validation {
    fn load(cfg: &TrainConfig, plan: &PatchPlan) -> Result<Self> {
        let mut frags = load_scenes(&cfg.validation_scenes, plan)?;
        let n_scene = frags.len();
        frags.extend(load_sets(&cfg.validation_fragment_sets, plan)?);
        let miner = Miner::new(&frags, 2000, cfg.seed ^ 0x7a11, MATCH_CAMERA_DISTANCE_M)?;
        let pairs = miner.pairs(&frags, cfg.validation_pairs, cfg.seed ^ 0x5eed);
        let labels = pairs.iter().map(|p| p.is_match).collect();
        let fmr_pairs = overlapping_pairs(&frags[n_scene..], 0.2, VALIDATION_FMR_PAIRS)
            .into_iter()
            .map(|(i, j)| (i + n_scene, j + n_scene))
            .collect();
        Ok(Validation { frags, pairs, labels, fmr_pairs })
    }

    /// FPR at 95 % recall, and the feature-match recall and mean inlier
    /// ratio of the overlapping pairs (None without them).
    fn score(&self, net: &Network, seed: u64) -> (Option<f64>, Option<(f64, f64)>) {
        let d = pair_distances(net, &self.frags, &self.pairs);
        let fpr = fpr_at_95_any(&d, &self.labels);
        if self.fmr_pairs.is_empty() {
            return (fpr, None);
        }
        let ratios: Vec<f64> = self
            .fmr_pairs
            .iter()
            .map(|&(i, j)| feature_match_inlier_ratio(net, &self.frags[i], &self.frags[j], VALIDATION_KEYPOINTS, seed))
            .collect();
        let fmr = ratios.iter().filter(|&&r| r >= crate::descriptor::metric::FMR_INLIER_RATIO).count() as f64
            / ratios.len() as f64;
        (fpr, Some((fmr, ratios.iter().sum::<f64>() / ratios.len() as f64)))
    }
}

/// Up to `count` pairs of the same scene whose overlap (the share of 300
/// points of the first with a partner on the second) is at least
/// `min_overlap`, spread evenly over the pairs found.
fn overlapping_pairs(frags: &[Fragment], min_overlap: f64, count: usize) -> Vec<(usize, usize)> {
    let cand: Vec<(usize, usize)> = (0..frags.len())
        .flat_map(|i| (i + 1..frags.len()).map(move |j| (i, j)))
        .filter(|&(i, j)| frags[i].scene == frags[j].scene)
        .collect();
    let found: Vec<(usize, usize)> = cand
        .into_par_iter()
        .filter(|&(i, j)| {
            let a = &frags[i];
            let step = (a.cloud.len() / 300).max(1);
            let pts: Vec<&[f32; 3]> = a.cloud.iter().step_by(step).collect();
            let hit = pts
                .iter()
                .filter(|p| {
                    frags[j]
                        .partner(&a.to_world(&nalgebra::Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)))
                        .is_some()
                })
                .count();
            hit as f64 >= min_overlap * pts.len() as f64
        })
        .collect();
    let step = (found.len() as f64 / count as f64).max(1.0);
    (0..count.min(found.len())).map(|k| found[(k as f64 * step) as usize]).collect()
}

/// The feature-match inlier ratio of fragments `a` and `b` (3DSmoothNet's
/// protocol): `keypoints` random points of each, described, mutual nearest
/// neighbours in descriptor space; the share of those within
/// `FMR_DISTANCE_M` of each other under the true alignment.
pub fn feature_match_inlier_ratio(net: &Network, a: &Fragment, b: &Fragment, keypoints: usize, seed: u64) -> f64 {
    use crate::descriptor::metric::{mutual_inlier_ratio, FMR_DISTANCE_M};
    use crate::descriptor::sample_keypoints;
    let describe = |f: &Fragment, s: u64| {
        let kps = sample_keypoints(&f.cloud, keypoints, s);
        let d = net.describe_each(kps.len(), |i, sc, p| f.patches.patch(&kps[i], None, sc, p));
        (kps, d)
    };
    let (ka, da) = describe(a, seed ^ a.index as u64);
    let (kb, db) = describe(b, seed ^ (b.index as u64).wrapping_mul(7919));
    let near = |i: usize, j: usize| (a.to_world(&ka[i]) - b.to_world(&kb[j])).norm() <= FMR_DISTANCE_M;
    mutual_inlier_ratio(&da, &db, net.descriptor_dim(), near).1
}

/// The checkpoint's network, momentum and iteration when both files are
/// there (and match the config's layers), else `fresh` from iteration 0.
fn resume_or_start(ckpt: &Path, vel_path: &Path, fresh: Network) -> Result<(Network, Vec<Conv3>, u64)> {
    if ckpt.is_file() && vel_path.is_file() {
        let net = weights::load(ckpt)?;
        let vel = weights::load(vel_path)?;
        let shape =
            |n: &Network| (n.convs.iter().map(|c| c.cout).collect::<Vec<_>>(), n.pools.clone(), n.frame, n.patch);
        if shape(&net) != shape(&fresh) {
            return Err(Error::input(
                ckpt,
                format!(
                    "checkpoint layers / patch frame / patch {:?} differ from the config's {:?}: remove the output folder to start over",
                    shape(&net),
                    shape(&fresh)
                ),
            ));
        }
        let it = net.provenance.iterations;
        eprintln!("train: resuming from {} at iteration {it}", ckpt.display());
        Ok((net, vel.convs, it))
    } else {
        let vel = fresh.zeros_like();
        Ok((fresh, vel, 0))
    }
}

/// Run (or resume) training.
pub fn run(cfg_path: &Path) -> Result<TrainSummary> {
    let cfg = load_config(cfg_path)?;
    let t0 = Instant::now();
    eprintln!(
        "train: loading {} training scenes and {} fragment sets, {} validation scenes and {} fragment sets",
        cfg.scenes.len(),
        cfg.fragment_sets.len(),
        cfg.validation_scenes.len(),
        cfg.validation_fragment_sets.len()
    );
    let fresh = cfg.network().map_err(|e| Error::Usage(format!("{}: {e}", cfg_path.display())))?;
    let plan = PatchPlan::of(&fresh);
    let data = TrainingData::load(&cfg, &plan)?;
    let val = Validation::load(&cfg, &plan)?;
    eprintln!(
        "train: {} fragments ({} matchable points in scenes, {} in fragment sets; {:.0} % of each batch real); \
         {} validation pairs and {} feature-match pairs from {} fragments",
        data.frags.len(),
        data.scenes.as_ref().map_or(0, Miner::matchable),
        data.real.as_ref().map_or(0, Miner::matchable),
        100.0 * data.real_share,
        val.pairs.len(),
        val.fmr_pairs.len(),
        val.frags.len()
    );
    std::fs::create_dir_all(&cfg.output).map_err(|e| Error::io(&cfg.output, e))?;
    let ckpt = cfg.output.join("checkpoint.mfnet");
    let vel_path = cfg.output.join("checkpoint-momentum.mfnet");
    let (mut net, mut vel, start) = resume_or_start(&ckpt, &vel_path, fresh)?;
    let names = |v: &[PathBuf]| v.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ");
    let provenance_data = format!(
        "{} fragments: scenes [{}] (ground-truth poses), real fragment sets [{}]; {:.0} % of each batch real; \
         validation: scenes [{}], fragment sets [{}]",
        data.frags.len(),
        names(&cfg.scenes),
        names(&cfg.fragment_sets),
        100.0 * data.real_share,
        names(&cfg.validation_scenes),
        names(&cfg.validation_fragment_sets)
    );
    let log_path = cfg.output.join("train_log.csv");
    let mut log =
        std::fs::OpenOptions::new().create(true).append(true).open(&log_path).map_err(|e| Error::io(&log_path, e))?;
    if start == 0 {
        use std::io::Write;
        writeln!(log, "iteration,loss,validation_fpr95,validation_fmr,validation_inlier_ratio,seconds")
            .map_err(|e| Error::io(&log_path, e))?;
    }
    let pb = crate::util::progress_bar(cfg.iterations, "train");
    pb.set_style(
        ProgressStyle::with_template("train {bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}] {msg}")
            .expect("template"),
    );
    pb.set_position(start);
    let mut last_loss = f64::NAN;
    let mut last_fpr = None;
    let mut last_fmr = None::<(f64, f64)>;
    let mut smooth = None::<f64>;
    let margin = cfg.margin as f32;
    let pct = |f: Option<f64>| f.map(|f| format!("{:.1}%", 100.0 * f)).unwrap_or_else(|| "-".into());
    for it in start..cfg.iterations {
        let hardest = cfg.loss == Loss::Hardest;
        let pairs = data.batch(&cfg, it, hardest);
        let augment = cfg.augment_yaw.then(|| cfg.seed.wrapping_mul(7_919).wrapping_add(it) ^ 0xa46);
        let batch = Batch { frags: &data.frags, pairs: &pairs, margin, augment, spin_deg: cfg.augment_spin_deg };
        let (loss, grads) = if hardest { hardest_gradients(&net, &batch) } else { batch_gradients(&net, &batch) };
        let lr = learning_rate(&cfg, it);
        sgd_step(&mut net, &mut vel, &grads, cfg.batch, lr, cfg.momentum, cfg.weight_decay);
        last_loss = loss / cfg.batch as f64;
        if !last_loss.is_finite() {
            return Err(Error::Usage(format!(
                "training diverged at iteration {it} (loss {last_loss}): lower learning_rate in {}",
                cfg_path.display()
            )));
        }
        smooth = Some(smooth.map_or(last_loss, |s| 0.98 * s + 0.02 * last_loss));
        let done = it + 1;
        let validate = done % cfg.validate_every == 0 || done == cfg.iterations;
        if validate {
            (last_fpr, last_fmr) = val.score(&net, cfg.seed);
        }
        pb.set_message(format!(
            "loss {:.4} | val FPR@95 {} | val FMR {}",
            smooth.unwrap_or(f64::NAN),
            pct(last_fpr),
            pct(last_fmr.map(|f| f.0))
        ));
        pb.inc(1);
        if validate {
            use std::io::Write;
            let opt = |v: Option<f64>| v.map(|f| format!("{f:.5}")).unwrap_or_default();
            writeln!(
                log,
                "{done},{:.6},{},{},{},{:.1}",
                smooth.unwrap_or(last_loss),
                opt(last_fpr),
                opt(last_fmr.map(|f| f.0)),
                opt(last_fmr.map(|f| f.1)),
                t0.elapsed().as_secs_f64()
            )
            .map_err(|e| Error::io(&log_path, e))?;
        }
        if done % cfg.checkpoint_every == 0 || done == cfg.iterations {
            net.provenance = Provenance {
                data: provenance_data.clone(),
                iterations: done,
                seed: cfg.seed,
                note: format!(
                    "channels {:?}, pools {:?}, patch voxel {} m, density {} m, patch frame {}, loss {:?}, batch {}, lr {}, momentum {}, weight decay {}; validation FPR@95 {}, feature-match recall {}",
                    net.convs.iter().map(|c| c.cout).collect::<Vec<_>>(),
                    net.pools,
                    net.patch.voxel_m,
                    net.patch.density_m,
                    net.frame.name(),
                    cfg.loss,
                    cfg.batch,
                    cfg.learning_rate,
                    cfg.momentum,
                    cfg.weight_decay,
                    pct(last_fpr),
                    pct(last_fmr.map(|f| f.0)),
                ),
            };
            let mut v = net.clone();
            v.convs = vel.clone();
            weights::save(&v, &vel_path)?;
            weights::save(&net, &ckpt)?;
            if cfg.keep_checkpoints {
                let dir = cfg.output.join("checkpoints");
                std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
                weights::save(&net, &dir.join(format!("checkpoint-{done}.mfnet")))?;
            }
        }
    }
    pb.finish_and_clear();
    let model = cfg.output.join("model.mfnet");
    weights::save(&net, &model)?;
    Ok(TrainSummary {
        iterations: cfg.iterations,
        final_loss: smooth.unwrap_or(last_loss),
        validation_fpr95: last_fpr,
        validation_fmr: last_fmr.map(|f| f.0),
        seconds: t0.elapsed().as_secs_f64(),
        model,
        params: net.params(),
    })
}

/// The learning rate of iteration `it` (0-based) under the config's schedule.
fn learning_rate(cfg: &TrainConfig, it: u64) -> f64 {
    let steps = if cfg.lr_milestones.is_empty() {
        it.checked_div(cfg.lr_step).unwrap_or(0)
    } else {
        cfg.lr_milestones.iter().filter(|&&m| it >= m).count() as u64
    };
    cfg.learning_rate * cfg.lr_gamma.powi(steps as i32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;

    /// TDF of a plane through the patch centre with normal `n` (offset `o` voxels).
    fn plane_patch(n: &nalgebra::Vector3<f64>, o: f64, out: &mut [f32]) {
        for z in 0..30 {
            for y in 0..30 {
                for x in 0..30 {
                    let p = nalgebra::Vector3::new(x as f64 - 14.5, y as f64 - 14.5, z as f64 - 14.5);
                    let d = (p.dot(n) - o).abs();
                    out[x + 30 * (y + 30 * z)] = (1.0 - (d / 5.0).min(1.0)) as f32;
                }
            }
        }
    }

    #[test]
    fn milestones_reproduce_the_step_schedule_before_the_first_extra_one() {
        let text = "scenes: [a.yaml]\nvalidation_scenes: [b.yaml]\nwidth: 0.125\niterations: 10\nbatch: 4\n\
                    learning_rate: 0.01\nmomentum: 0.9\nweight_decay: 0.0\nlr_step: 4000\nlr_gamma: 0.5\nseed: 1\n\
                    validation_pairs: 100\nvalidate_every: 5\ncheckpoint_every: 5\noutput: o\n";
        let step: TrainConfig = yaml_serde::from_str(text).unwrap();
        let mut multi = step.clone();
        multi.lr_step = 0;
        multi.lr_milestones = vec![4000, 7000, 8500];
        for it in [0, 3999, 4000, 6999] {
            assert_eq!(learning_rate(&step, it), learning_rate(&multi, it), "iteration {it}");
        }
        assert_eq!(learning_rate(&multi, 7000), 0.0025);
        assert_eq!(learning_rate(&multi, 8500), 0.00125);
        assert_eq!(learning_rate(&step, 8000), 0.0025);
        let mut c = Checker::new("");
        let mut both = multi.clone();
        both.lr_step = 4000;
        both.check(&mut c);
        assert_eq!(c.violations.len(), 1);
    }

    #[test]
    fn the_shipped_training_configs_load() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        for (file, frame, offset) in [
            ("train.yaml", PatchFrame::Local, 0.0),
            ("train-camera.yaml", PatchFrame::Camera, 0.0),
            ("train-offset.yaml", PatchFrame::Local, 0.03),
        ] {
            let cfg = load_config(&dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
            assert_eq!(cfg.width, 0.125);
            assert_eq!(cfg.patch_frame, frame, "{file}");
            assert_eq!(cfg.positive_offset_m, offset, "{file}");
            assert!(cfg.scenes.iter().chain(&cfg.validation_scenes).all(|p| p.is_file()), "{file}: {:?}", cfg.scenes);
            let is_test = |p: &PathBuf| p.parent().and_then(|d| d.file_name()).is_some_and(|d| d == "test");
            assert!(!cfg.scenes.iter().any(is_test), "{file} trains on a test scene");
        }
    }

    #[test]
    fn the_real_training_config_keeps_its_split() {
        // The fragment sets live in the developers' shared data, so only
        // the config itself is checked here.
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let cfg = load_config(&dir.join("train-real.yaml")).unwrap();
        let name = |p: &PathBuf| p.file_name().unwrap().to_string_lossy().to_string();
        let train: Vec<String> = cfg.fragment_sets.iter().map(name).collect();
        let val: Vec<String> = cfg.validation_fragment_sets.iter().map(name).collect();
        assert_eq!(train.len(), 4);
        assert!(val.iter().all(|v| !train.contains(v)), "validation {val:?} in training {train:?}");
        for test in ["sun3d-hotel_umd-maryland_hotel3", "sun3d-mit_lab_hj-lab_hj_tea_nov_2_2012_scan1_erika"] {
            assert!(!train.iter().chain(&val).any(|t| t == test), "{test} is a test scene");
        }
        assert_eq!(cfg.loss, Loss::Hardest);
        assert!((0.0..1.0).contains(&cfg.real_share()) && cfg.real_share() > 0.5);
        let net = cfg.network().unwrap();
        assert_eq!(net.pools, vec![0, 1, 3]);
        assert_eq!(net.patch.density_m, 0.025);
        assert_eq!(net.frame, PatchFrame::Local);
    }

    #[test]
    fn bad_layouts_and_mixes_are_config_errors() {
        let tmp = tempfile::tempdir().unwrap();
        let base = "validation_scenes: [b.yaml]\niterations: 10\nbatch: 4\nlearning_rate: 0.01\nmomentum: 0.9\n\
                    weight_decay: 0.0\nseed: 1\nvalidation_pairs: 100\nvalidate_every: 5\ncheckpoint_every: 5\noutput: o\n";
        for (extra, field) in [
            ("scenes: [a.yaml]\nchannels: [8, 16, 64]\npools: [0, 1]\n", "channels"),
            ("scenes: [a.yaml]\nreal_fraction: 0.5\n", "real_fraction"),
            ("fragment_sets: [f]\nreal_fraction: 0.5\n", "real_fraction"),
            ("scenes: [a.yaml]\npatch: {voxel_m: 0.0}\n", "patch.voxel_m"),
        ] {
            let p = tmp.path().join("t.yaml");
            std::fs::write(&p, format!("{base}{extra}")).unwrap();
            let e = load_config(&p).unwrap_err().to_string();
            assert!(e.contains(field) && e.contains("t.yaml"), "{extra}: {e}");
        }
    }

    /// Two overlapping views of a bumpy 1.6 m × 1.6 m terrain (1 cm
    /// points), 1.2 m apart, in one world.
    fn terrain_fragments(plan: &PatchPlan) -> Vec<Fragment> {
        let height = |x: f64, y: f64| 0.08 * (7.0 * x).sin() * (5.0 * y).cos() + 0.05 * (13.0 * x + 3.0 * y).sin();
        (0..2)
            .map(|k| {
                let shift = 0.3 * k as f64;
                let cloud: Vec<[f32; 3]> = (0..130)
                    .flat_map(|i| (0..160).map(move |j| (i, j)))
                    .map(|(i, j)| {
                        let (x, y) = (shift + i as f64 * 0.01, j as f64 * 0.01);
                        [(x - shift) as f32, y as f32, (1.5 + height(x, y)) as f32]
                    })
                    .collect();
                let pose = crate::geometry::Pose::translation(shift, 0.0, 0.0);
                let cams = vec![crate::geometry::Pose::translation(-1.5 * k as f64, 0.0, 0.0)];
                let path = PathBuf::from("terrain.ply");
                Fragment::new("terrain", k, cloud, pose, cams, crate::geometry::Intrinsics::KINECT_V1, plan, &path)
                    .unwrap()
            })
            .collect()
    }

    #[test]
    fn hardest_contrastive_training_separates_a_terrains_points() {
        let mut net = Network::build(&[4, 4, 8, 8], &[0, 1, 3], 3).unwrap();
        net.frame = PatchFrame::Local;
        net.patch = crate::descriptor::patch::PatchSpec { voxel_m: 0.015, density_m: 0.02 };
        let frags = terrain_fragments(&PatchPlan::of(&net));
        let miner = Miner::new(&frags, 2000, 1, 1.0).unwrap();
        let mut vel = net.zeros_like();
        let mut losses = Vec::new();
        for it in 0..40u64 {
            let pairs = miner.matches(&frags, 16, it, 0.0);
            assert!(pairs.iter().all(|p| p.is_match && p.a.fragment != p.b.fragment));
            let (loss, grads) = hardest_gradients(
                &net,
                &Batch { frags: &frags, pairs: &pairs, margin: 1.0, augment: None, spin_deg: 0.0 },
            );
            sgd_step(&mut net, &mut vel, &grads, pairs.len(), 0.01, 0.9, 0.0);
            losses.push(loss / pairs.len() as f64);
        }
        let first: f64 = losses[..5].iter().sum::<f64>() / 5.0;
        let last: f64 = losses[35..].iter().sum::<f64>() / 5.0;
        assert!(last < 0.8 * first, "loss {first} -> {last}");
    }

    #[test]
    fn a_tiny_training_run_lowers_the_loss() {
        // Matches: the same plane, slightly shifted; non-matches: planes of
        // very different orientation. A 1/32-width network learns to tell
        // them apart within a few dozen SGD steps.
        let mut net = Network::new(1.0 / 32.0, 2);
        let mut vel = net.zeros_like();
        let normals: Vec<nalgebra::Vector3<f64>> = (0..6)
            .map(|i| {
                let t = i as f64 * 0.5;
                nalgebra::Vector3::new(t.cos(), t.sin(), 0.3 * i as f64).normalize()
            })
            .collect();
        let batch = 16;
        let mut losses = Vec::new();
        for it in 0..40u64 {
            let (loss, grads) = pair_gradients(&net, batch, 1.0, |i, _, pa, pb| {
                let mut rng = Rng::substream(it, i as u64);
                let a = rng.below(normals.len());
                let is_match = i % 2 == 0;
                let b = if is_match { a } else { (a + 1 + rng.below(normals.len() - 1)) % normals.len() };
                plane_patch(&normals[a], rng.range(-1.0, 1.0), pa);
                plane_patch(&normals[b], rng.range(-1.0, 1.0), pb);
                is_match
            });
            sgd_step(&mut net, &mut vel, &grads, batch, 0.01, 0.9, 0.0);
            losses.push(loss / batch as f64);
        }
        let first: f64 = losses[..5].iter().sum::<f64>() / 5.0;
        let last: f64 = losses[35..].iter().sum::<f64>() / 5.0;
        assert!(last < 0.7 * first, "loss {first} -> {last}");
    }
}
