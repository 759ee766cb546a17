//! `matchfuse train configs/train.yaml`: self-supervised training of the
//! descriptor network (3DMatch §4): correspondences mined on the fly from
//! ground-truth fragments of the training scenes (never the test scenes),
//! balanced 1:1, the contrastive loss with margin 1, SGD with momentum and
//! weight decay, seeded. Every batch's pairs come from the sub-stream
//! (seed, iteration), so a resumed run continues exactly where it stopped.
//! Checkpoints (weights + momentum) every `checkpoint_every` iterations;
//! the FPR at 95 % recall on a fixed validation set every `validate_every`.
//!
//! Cost per iteration: `batch` pairs × (2 patches' distance transforms +
//! 2 forward + 2 backward passes), parallel over pairs.

use super::layers::{contrastive, Conv3};
use super::{weights, Network, PatchFrame, Provenance, Workspace, PATCH_VOXELS};
use crate::config::validate::Checker;
use crate::descriptor::data::{
    gt_fragments, Fragment, Miner, PairSample, MATCH_CAMERA_DISTANCE_M, NONMATCH_DISTANCE_M,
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

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Training scenes (YAML, relative to this file).
    pub scenes: Vec<PathBuf>,
    /// Scenes of the fixed validation set (held out from training).
    pub validation_scenes: Vec<PathBuf>,
    /// Width multiplier (1.0 = the paper).
    pub width: f64,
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
    fn check(&self, c: &mut Checker) {
        c.rule(!self.scenes.is_empty(), "scenes", "[]", "at least one training scene");
        c.rule(!self.validation_scenes.is_empty(), "validation_scenes", "[]", "at least one validation scene");
        c.rule(self.width > 0.0 && self.width <= 1.0, "width", self.width, "in (0, 1]");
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
    cfg.output = fix(&cfg.output);
    Ok(cfg)
}

/// Load every scene's ground-truth fragments (building them when missing).
pub fn load_scenes(paths: &[PathBuf]) -> Result<Vec<Fragment>> {
    let mut all = Vec::new();
    for p in paths {
        let scene = crate::config::load_scene(p)?;
        all.extend(gt_fragments(&scene)?);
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
                frags[p.a.fragment].patch(&p.a.center, net.frame, None, s, pa);
                frags[p.b.fragment].patch(&p.b.center, net.frame, None, s, pb);
                net.forward(pa, wa);
                net.forward(pb, wb);
                wa.output().iter().zip(wb.output()).map(|(x, y)| ((x - y) * (x - y)) as f64).sum::<f64>().sqrt()
            })
        })
        .collect()
}

/// Loss and gradients of one batch (gradients summed, not yet averaged).
fn batch_gradients(
    net: &Network,
    frags: &[Fragment],
    pairs: &[PairSample],
    margin: f32,
    augment: Option<u64>,
    spin_deg: f64,
) -> (f64, Vec<Conv3>) {
    pair_gradients(net, pairs.len(), margin, |i, s, pa, pb| {
        let p = &pairs[i];
        match (augment, net.frame) {
            (None, frame) => {
                frags[p.a.fragment].patch(&p.a.center, frame, None, s, pa);
                frags[p.b.fragment].patch(&p.b.center, frame, None, s, pb);
            }
            (Some(seed), PatchFrame::Local) => {
                let mut rng = crate::util::rng::Rng::substream(seed, i as u64);
                let max = spin_deg.to_radians();
                frags[p.a.fragment].patch(&p.a.center, PatchFrame::Local, Some((&mut rng, max)), s, pa);
                frags[p.b.fragment].patch(&p.b.center, PatchFrame::Local, Some((&mut rng, max)), s, pb);
            }
            (Some(seed), PatchFrame::Camera) => {
                let mut rng = crate::util::rng::Rng::substream(seed, i as u64);
                let ya = nalgebra::Rotation3::from_axis_angle(
                    &nalgebra::Vector3::y_axis(),
                    rng.range(0.0, std::f64::consts::TAU),
                );
                let yb = nalgebra::Rotation3::from_axis_angle(
                    &nalgebra::Vector3::y_axis(),
                    rng.range(0.0, std::f64::consts::TAU),
                );
                frags[p.a.fragment].occupancy.patch_rotated(&p.a.center, &ya, s, pa);
                frags[p.b.fragment].occupancy.patch_rotated(&p.b.center, &yb, s, pb);
            }
        }
        p.is_match
    })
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
        .reduce(
            || (0.0, net.zeros_like()),
            |(la, mut ga), (lb, gb)| {
                for (a, b) in ga.iter_mut().zip(&gb) {
                    a.w.iter_mut().zip(&b.w).for_each(|(x, y)| *x += y);
                    a.b.iter_mut().zip(&b.b).for_each(|(x, y)| *x += y);
                }
                (la + lb, ga)
            },
        )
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
    pub seconds: f64,
    pub model: PathBuf,
    pub params: usize,
}

/// Run (or resume) training.
pub fn run(cfg_path: &Path) -> Result<TrainSummary> {
    let cfg = load_config(cfg_path)?;
    let t0 = Instant::now();
    eprintln!(
        "train: loading fragments of {} training and {} validation scenes",
        cfg.scenes.len(),
        cfg.validation_scenes.len()
    );
    let frags = load_scenes(&cfg.scenes)?;
    let val_frags = load_scenes(&cfg.validation_scenes)?;
    let val_pairs = Miner::new(&val_frags, 2000, cfg.seed ^ 0x7a11, MATCH_CAMERA_DISTANCE_M)?.pairs(
        &val_frags,
        cfg.validation_pairs,
        cfg.seed ^ 0x5eed,
    );
    let miner = Miner::new(&frags, 20000, cfg.seed, MATCH_CAMERA_DISTANCE_M)?;
    eprintln!(
        "train: {} fragments, {} of {} sampled points have a match partner; {} validation pairs from {} fragments",
        frags.len(),
        miner.matchable(),
        miner.sampled,
        val_pairs.len(),
        val_frags.len()
    );
    let val_labels: Vec<bool> = val_pairs.iter().map(|p| p.is_match).collect();
    std::fs::create_dir_all(&cfg.output).map_err(|e| Error::io(&cfg.output, e))?;
    let ckpt = cfg.output.join("checkpoint.mfnet");
    let vel_path = cfg.output.join("checkpoint-momentum.mfnet");
    let (mut net, mut vel, start) = if ckpt.is_file() && vel_path.is_file() {
        let net = weights::load(&ckpt)?;
        let vel = weights::load(&vel_path)?;
        if net.width != cfg.width || net.frame != cfg.patch_frame {
            return Err(Error::input(
                &ckpt,
                format!(
                    "checkpoint width {} / patch frame {} differ from the config's {} / {}: remove the output folder to start over",
                    net.width,
                    net.frame.name(),
                    cfg.width,
                    cfg.patch_frame.name()
                ),
            ));
        }
        let it = net.provenance.iterations;
        eprintln!("train: resuming from {} at iteration {it}", ckpt.display());
        (net, vel.convs, it)
    } else {
        let mut net = Network::new(cfg.width, cfg.seed);
        net.frame = cfg.patch_frame;
        let vel = net.zeros_like();
        (net, vel, 0)
    };
    let data = format!(
        "{} fragments of {} (ground-truth poses); validation {} pairs from {}",
        frags.len(),
        cfg.scenes.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "),
        cfg.validation_pairs,
        cfg.validation_scenes.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    );
    let log_path = cfg.output.join("train_log.csv");
    let mut log =
        std::fs::OpenOptions::new().create(true).append(true).open(&log_path).map_err(|e| Error::io(&log_path, e))?;
    if start == 0 {
        use std::io::Write;
        writeln!(log, "iteration,loss,validation_fpr95,seconds").map_err(|e| Error::io(&log_path, e))?;
    }
    let pb = crate::synth::progress_bar(cfg.iterations, "train");
    pb.set_style(
        ProgressStyle::with_template("train {bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}] {msg}")
            .expect("template"),
    );
    pb.set_position(start);
    let mut last_loss = f64::NAN;
    let mut last_fpr = None;
    let mut smooth = None::<f64>;
    let margin = cfg.margin as f32;
    for it in start..cfg.iterations {
        let pairs = miner.pairs_offset(
            &frags,
            cfg.batch,
            cfg.seed.wrapping_mul(1_000_003).wrapping_add(it),
            cfg.positive_offset_m,
        );
        let augment = cfg.augment_yaw.then(|| cfg.seed.wrapping_mul(7_919).wrapping_add(it) ^ 0xa46);
        let (loss, grads) = batch_gradients(&net, &frags, &pairs, margin, augment, cfg.augment_spin_deg);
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
            let d = pair_distances(&net, &val_frags, &val_pairs);
            last_fpr = fpr_at_95_any(&d, &val_labels);
        }
        pb.set_message(format!(
            "loss {:.4} | val FPR@95 {}",
            smooth.unwrap_or(f64::NAN),
            last_fpr.map(|f| format!("{:.1}%", 100.0 * f)).unwrap_or_else(|| "-".into())
        ));
        pb.inc(1);
        if validate {
            use std::io::Write;
            writeln!(
                log,
                "{done},{:.6},{},{:.1}",
                smooth.unwrap_or(last_loss),
                last_fpr.map(|f| format!("{f:.5}")).unwrap_or_default(),
                t0.elapsed().as_secs_f64()
            )
            .map_err(|e| Error::io(&log_path, e))?;
        }
        if done % cfg.checkpoint_every == 0 || done == cfg.iterations {
            net.provenance = Provenance {
                data: data.clone(),
                iterations: done,
                seed: cfg.seed,
                note: format!(
                    "width {}, patch frame {}, batch {}, lr {}, momentum {}, weight decay {}; validation FPR@95 {}",
                    cfg.width,
                    cfg.patch_frame.name(),
                    cfg.batch,
                    cfg.learning_rate,
                    cfg.momentum,
                    cfg.weight_decay,
                    last_fpr.map(|f| format!("{:.2}%", 100.0 * f)).unwrap_or_else(|| "n/a".into())
                ),
            };
            let v =
                Network { width: net.width, frame: net.frame, convs: vel.clone(), provenance: net.provenance.clone() };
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
        let step: TrainConfig = serde_yaml::from_str(text).unwrap();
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
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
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
