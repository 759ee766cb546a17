//! The 3DMatch descriptor network (Zeng et al. 2017, Sec. 4 and appendix),
//! written by hand on faer GEMM:
//!
//! ```text
//! 1×30³ TDF → conv(64) → conv(64) → maxpool 2 → conv(128) → conv(128)
//!           → conv(256) → conv(256) → conv(512) → conv(512) → 512-d
//! ```
//!
//! every conv 3³, stride 1, no padding, ReLU after all but the last, no
//! normalisation. The channel counts are the paper's times a width
//! multiplier (1.0 = the paper; the descriptor has `512 · width`
//! dimensions). A network may also have other channel counts and 2³
//! max-pools after other convs (`Network::build`), as long as the volume
//! shrinks to 1³: the compact model pools three times,
//!
//! ```text
//! 1×30³ → conv(8) → pool → conv(16) → pool → conv(64) → conv(64) → pool → 64-d
//!   30      28      14      12        6       4          2        1
//! ```
//!
//! 13.4 M multiply-adds a patch, 4× fewer than the paper's layout at width
//! 0.125 (54 M). One patch's forward runs single-threaded (`Par::Seq`
//! GEMMs); batches are parallel across patches (rayon), which beat batching
//! patches into one GEMM on this machine (CRATES.md).

pub mod layers;
pub mod marvin;
pub mod train;
pub mod weights;

use layers::{conv_backward, conv_forward, conv_out, maxpool_backward, maxpool_forward, Conv3};
use rayon::prelude::*;

pub use crate::descriptor::lrf::PatchFrame;
pub use crate::descriptor::patch::PatchSpec;
pub use crate::descriptor::tdf::{PATCH, PATCH_VOXELS};
/// The paper's channel counts.
pub const BASE_CHANNELS: [usize; 8] = [64, 64, 128, 128, 256, 256, 512, 512];
/// The paper's max-pool follows this conv (0-based).
pub const PAPER_POOLS: [usize; 1] = [1];

/// The shipped model's weights (trained by `matchfuse train configs/train.yaml`;
/// its header records width, data, iterations and seed).
static SHIPPED: &[u8] = include_bytes!("shipped.mfnet");

/// The shipped model, the default wherever weights are not named.
pub fn shipped() -> crate::Result<Network> {
    weights::from_bytes(SHIPPED, std::path::Path::new("<embedded shipped.mfnet>"))
}

/// The weights at `path` (`.mfnet` or Marvin), or the shipped model.
pub fn load_or_shipped(path: Option<&std::path::Path>) -> crate::Result<Network> {
    match path {
        Some(p) => weights::load(p),
        None => shipped(),
    }
}

/// Channel counts at width multiplier `width` (each at least 1).
pub fn channels(width: f64) -> [usize; 8] {
    BASE_CHANNELS.map(|c| ((c as f64 * width).round() as usize).max(1))
}

/// Where the weights came from (stored in the weights file's header).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// Training data (scenes, configs) in words.
    pub data: String,
    /// SGD iterations (batches) trained.
    pub iterations: u64,
    pub seed: u64,
    /// Free text (validation FPR, training time, …).
    pub note: String,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    pub width: f64,
    /// How its input patches are oriented (camera axes or local frames).
    pub frame: PatchFrame,
    /// The convs (0-based) followed by a 2³ max-pool.
    pub pools: Vec<usize>,
    /// How its input patches are built (density, TDF voxel).
    pub patch: PatchSpec,
    pub convs: Vec<Conv3>,
    pub provenance: Provenance,
}

/// The side of the volume after conv `i` and its pool, for every conv, or
/// why `convs` 3³ convs with max-pools after `pools` do not take a 30³
/// patch to 1³.
pub fn layer_sides(convs: usize, pools: &[usize]) -> std::result::Result<Vec<usize>, String> {
    if convs == 0 {
        return Err("no convolutions".into());
    }
    if let Some(p) = pools.iter().find(|&&p| p >= convs) {
        return Err(format!("a pool after conv {p}, but there are {convs} convs"));
    }
    let mut d = PATCH;
    let mut sides = Vec::with_capacity(convs);
    for i in 0..convs {
        if d < 3 {
            return Err(format!("conv {i} gets a {d}³ volume, smaller than its 3³ kernel"));
        }
        d -= 2;
        if pools.contains(&i) {
            if !d.is_multiple_of(2) {
                return Err(format!("the pool after conv {i} gets an odd {d}³ volume"));
            }
            d /= 2;
        }
        sides.push(d);
    }
    if d != 1 {
        return Err(format!("the last layer leaves a {d}³ volume, not 1³"));
    }
    Ok(sides)
}

/// Per-thread buffers for one patch's forward and backward pass.
#[derive(Default)]
pub struct Workspace {
    /// Input patch then every conv's output (after ReLU but the last):
    /// `acts[0]` input, `acts[i+1]` conv i.
    acts: Vec<Vec<f32>>,
    /// Conv i's pooled output and the pool's winners (convs with a pool).
    pooled: Vec<Vec<f32>>,
    arg: Vec<Vec<u32>>,
    /// The last conv is pooled: the descriptor is `pooled.last()`.
    last_pooled: bool,
    col: Vec<f32>,
    g: Vec<f32>,
    g2: Vec<f32>,
}

impl Network {
    /// Xavier/Glorot-uniform initialisation (`U(±sqrt(6 / (fan_in + fan_out)))`,
    /// fans counting the 27 taps), zero biases, seeded.
    pub fn new(width: f64, seed: u64) -> Self {
        let mut net = Self::build(&channels(width), &PAPER_POOLS, seed).expect("the paper's layers chain");
        net.width = width;
        net
    }

    /// A network with these output channels per 3³ conv and 2³ max-pools
    /// after the convs `pools`, initialised as `new`; its width is the
    /// last conv's channels over the paper's 512.
    pub fn build(channels: &[usize], pools: &[usize], seed: u64) -> std::result::Result<Self, String> {
        layer_sides(channels.len(), pools)?;
        if channels.contains(&0) {
            return Err(format!("channels {channels:?}: every count must be positive"));
        }
        let mut rng = crate::util::rng::Rng::new(seed);
        let mut convs = Vec::with_capacity(channels.len());
        let mut cin = 1;
        for &cout in channels {
            let mut c = Conv3::zeros(cin, cout);
            let a = (6.0 / (27.0 * (cin + cout) as f64)).sqrt();
            for w in &mut c.w {
                *w = rng.range(-a, a) as f32;
            }
            convs.push(c);
            cin = cout;
        }
        let mut pools = pools.to_vec();
        pools.sort_unstable();
        pools.dedup();
        Ok(Network {
            width: *channels.last().expect("checked") as f64 / BASE_CHANNELS[7] as f64,
            frame: PatchFrame::Camera,
            pools,
            patch: PatchSpec::default(),
            convs,
            provenance: Provenance::default(),
        })
    }

    fn pooled(&self, i: usize) -> bool {
        self.pools.contains(&i)
    }

    pub fn descriptor_dim(&self) -> usize {
        self.convs.last().map(|c| c.cout).unwrap_or(0)
    }

    pub fn params(&self) -> usize {
        self.convs.iter().map(|c| c.params()).sum()
    }

    /// Multiply-adds of one patch's forward pass.
    pub fn macs_per_patch(&self) -> u64 {
        let mut d = PATCH;
        let mut total = 0u64;
        for (i, c) in self.convs.iter().enumerate() {
            let o = conv_out(d);
            total += (o * o * o * c.k() * c.cout) as u64;
            d = if self.pooled(i) { o / 2 } else { o };
        }
        total
    }

    /// A zeroed copy (same shapes) for gradient accumulation.
    pub fn zeros_like(&self) -> Vec<Conv3> {
        self.convs.iter().map(|c| Conv3::zeros(c.cin, c.cout)).collect()
    }

    /// Forward one 30³ patch; the descriptor is left in the workspace
    /// (`ws.output()`), and every activation is kept for `backward`.
    pub fn forward(&self, patch: &[f32], ws: &mut Workspace) {
        self.forward_par(patch, ws, faer::Par::Seq)
    }

    /// `forward` with GEMM parallelism `par` (for one patch at a time on
    /// several threads; batches parallelise across patches instead).
    pub fn forward_par(&self, patch: &[f32], ws: &mut Workspace, par: faer::Par) {
        assert_eq!(patch.len(), PATCH_VOXELS, "a 3DMatch patch is 30³ voxels");
        let n = self.convs.len();
        ws.acts.resize_with(n + 1, Vec::new);
        ws.pooled.resize_with(n, Vec::new);
        ws.arg.resize_with(n, Vec::new);
        ws.acts[0].clear();
        ws.acts[0].extend_from_slice(patch);
        let mut d = PATCH;
        for i in 0..n {
            let c = &self.convs[i];
            let o = conv_out(d);
            let (before, after) = ws.acts.split_at_mut(i + 1);
            let input: &[f32] = if i > 0 && self.pooled(i - 1) { &ws.pooled[i - 1] } else { &before[i] };
            let out = &mut after[0];
            out.resize(o * o * o * c.cout, 0.0);
            conv_forward(c, input, d, &mut ws.col, out, i + 1 < n, par);
            d = o;
            if self.pooled(i) {
                let p = d / 2;
                ws.pooled[i].resize(p * p * p * c.cout, 0.0);
                maxpool_forward(&ws.acts[i + 1], d, c.cout, &mut ws.pooled[i], &mut ws.arg[i], par);
                d = p;
            }
        }
        ws.last_pooled = self.pooled(n - 1);
    }

    /// Backward from ∂L/∂descriptor after a `forward` with the same
    /// workspace; accumulates into `grads`.
    pub fn backward(&self, grad_out: &[f32], ws: &mut Workspace, grads: &mut [Conv3]) {
        let n = self.convs.len();
        // Input side of every conv.
        let mut sides = Vec::with_capacity(n);
        let mut d = PATCH;
        for i in 0..n {
            sides.push(d);
            d = conv_out(d);
            if self.pooled(i) {
                d /= 2;
            }
        }
        ws.g.clear();
        ws.g.extend_from_slice(grad_out);
        for i in (0..n).rev() {
            let c = &self.convs[i];
            if self.pooled(i) {
                // Through the pool to the full-resolution conv output.
                ws.g2.resize(ws.acts[i + 1].len(), 0.0);
                maxpool_backward(&ws.g, &ws.arg[i], &mut ws.g2);
                std::mem::swap(&mut ws.g, &mut ws.g2);
            }
            // ReLU: the gradient passes where the output was positive.
            if i + 1 < n {
                for (g, &a) in ws.g.iter_mut().zip(&ws.acts[i + 1]) {
                    if a <= 0.0 {
                        *g = 0.0;
                    }
                }
            }
            let d = sides[i];
            let input: &[f32] = if i > 0 && self.pooled(i - 1) { &ws.pooled[i - 1] } else { &ws.acts[i] };
            if i == 0 {
                conv_backward(c, input, d, &ws.g, &mut ws.col, &mut grads[i], None);
                break;
            }
            ws.g2.resize(d * d * d * c.cin, 0.0);
            conv_backward(c, input, d, &ws.g, &mut ws.col, &mut grads[i], Some(&mut ws.g2));
            std::mem::swap(&mut ws.g, &mut ws.g2);
        }
    }

    /// Describe patches (each 30³, concatenated), in parallel across
    /// patches; returns `count × descriptor_dim` row-major.
    pub fn describe(&self, patches: &[f32]) -> Vec<f32> {
        let dim = self.descriptor_dim();
        let count = patches.len() / PATCH_VOXELS;
        let mut out = vec![0f32; count * dim];
        out.par_chunks_mut(dim).zip(patches.par_chunks(PATCH_VOXELS)).for_each(|(o, p)| {
            with_workspace(|ws| {
                self.forward(p, ws);
                o.copy_from_slice(ws.output());
            })
        });
        out
    }
}

impl Network {
    /// Describe `count` patches that `fill(i, scratch, patch)` writes one
    /// at a time, in parallel: each thread builds a patch and runs it
    /// through the network before the next, so no more than one 30³ patch
    /// per thread exists at once (describing 5 000 keypoints by first
    /// building every patch held 540 MB). Returns `count × descriptor_dim`
    /// row-major.
    pub fn describe_each<F>(&self, count: usize, fill: F) -> Vec<f32>
    where
        F: Fn(usize, &mut crate::descriptor::tdf::PatchScratch, &mut [f32]) + Sync,
    {
        let dim = self.descriptor_dim();
        let mut out = vec![0f32; count * dim];
        out.par_chunks_mut(dim).enumerate().for_each(|(i, o)| {
            crate::descriptor::tdf::with_scratch(|s| {
                PATCH_BUF.with_borrow_mut(|patch| {
                    patch.resize(PATCH_VOXELS, 0.0);
                    fill(i, s, patch);
                    with_workspace(|ws| {
                        self.forward(patch, ws);
                        o.copy_from_slice(ws.output());
                    })
                })
            })
        });
        out
    }
}

thread_local! {
    /// One patch per thread for `describe_each`, kept between calls (see
    /// `tdf::with_scratch`).
    static PATCH_BUF: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
    /// One workspace per thread, kept between calls: a fresh one costs tens
    /// of MB of zero-filling (conv2's im2col), more than a patch's forward.
    static WORKSPACE: std::cell::RefCell<Workspace> = std::cell::RefCell::new(Workspace::default());
}

/// Run `f` with this thread's workspace.
pub fn with_workspace<R>(f: impl FnOnce(&mut Workspace) -> R) -> R {
    WORKSPACE.with(|w| f(&mut w.borrow_mut()))
}

impl Workspace {
    /// The descriptor of the last forward pass.
    pub fn output(&self) -> &[f32] {
        let last = if self.last_pooled { self.pooled.last() } else { self.acts.last() };
        last.map(|v| v.as_slice()).unwrap_or(&[])
    }
}

#[cfg(test)]
mod tests {
    use super::layers::*;
    use super::*;
    use crate::util::rng::Rng;
    use faer::Par;

    fn random(n: usize, rng: &mut Rng) -> Vec<f32> {
        (0..n).map(|_| rng.range(-1.0, 1.0) as f32).collect()
    }

    /// Central difference of `f` at `x[i]` (f64 accumulation of an f32 function).
    fn numeric(x: &mut [f32], i: usize, eps: f32, f: &mut dyn FnMut(&[f32]) -> f64) -> f64 {
        let keep = x[i];
        x[i] = keep + eps;
        let up = f(x);
        x[i] = keep - eps;
        let down = f(x);
        x[i] = keep;
        (up - down) / (2.0 * eps as f64)
    }

    fn close(analytic: f64, numeric: f64, tol: f64) -> bool {
        (analytic - numeric).abs() <= tol * (1.0 + analytic.abs().max(numeric.abs()))
    }

    #[test]
    fn conv_gradients_match_finite_differences() {
        let mut rng = Rng::new(7);
        let (d, cin, cout) = (5, 2, 3);
        let mut conv = Conv3::zeros(cin, cout);
        conv.w = random(conv.w.len(), &mut rng);
        conv.b = random(cout, &mut rng);
        let input = random(d * d * d * cin, &mut rng);
        let o = conv_out(d);
        let r = random(o * o * o * cout, &mut rng);
        let loss = |conv: &Conv3, input: &[f32]| -> f64 {
            let mut col = Vec::new();
            let mut out = vec![0.0; o * o * o * cout];
            conv_forward(conv, input, d, &mut col, &mut out, false, Par::Seq);
            out.iter().zip(&r).map(|(a, b)| (*a as f64) * (*b as f64)).sum()
        };
        let mut grad = Conv3::zeros(cin, cout);
        let mut gin = vec![0.0; input.len()];
        conv_backward(&conv, &input, d, &r, &mut Vec::new(), &mut grad, Some(&mut gin));
        for i in 0..conv.w.len() {
            let mut c = conv.clone();
            let n = numeric(&mut c.w, i, 1e-2, &mut |w| {
                let mut cc = conv.clone();
                cc.w.copy_from_slice(w);
                loss(&cc, &input)
            });
            assert!(close(grad.w[i] as f64, n, 1e-3), "dW[{i}] {} vs {n}", grad.w[i]);
        }
        for i in 0..cout {
            let mut b = conv.b.clone();
            let n = numeric(&mut b, i, 1e-2, &mut |b| {
                let mut cc = conv.clone();
                cc.b.copy_from_slice(b);
                loss(&cc, &input)
            });
            assert!(close(grad.b[i] as f64, n, 1e-3), "db[{i}] {} vs {n}", grad.b[i]);
        }
        let mut x = input.clone();
        for (i, &gi) in gin.iter().enumerate() {
            let n = numeric(&mut x, i, 1e-2, &mut |x| loss(&conv, x));
            assert!(close(gi as f64, n, 1e-3), "dx[{i}] {gi} vs {n}");
        }
    }

    #[test]
    fn maxpool_and_relu_gradients_match_finite_differences() {
        let mut rng = Rng::new(8);
        let (d, c) = (4, 3);
        let input = random(d * d * d * c, &mut rng);
        let o = d / 2;
        let r = random(o * o * o * c, &mut rng);
        let loss = |x: &[f32]| -> f64 {
            let mut out = vec![0.0; o * o * o * c];
            let mut arg = Vec::new();
            maxpool_forward(x, d, c, &mut out, &mut arg, faer::Par::Seq);
            out.iter().zip(&r).map(|(a, b)| (a.max(0.0) as f64) * (*b as f64)).sum()
        };
        let mut out = vec![0.0; o * o * o * c];
        let mut arg = Vec::new();
        maxpool_forward(&input, d, c, &mut out, &mut arg, faer::Par::Seq);
        let g: Vec<f32> = r.iter().zip(&out).map(|(r, o)| if *o > 0.0 { *r } else { 0.0 }).collect();
        let mut gin = vec![0.0; input.len()];
        maxpool_backward(&g, &arg, &mut gin);
        let mut x = input.clone();
        for (i, &gi) in gin.iter().enumerate() {
            let n = numeric(&mut x, i, 1e-3, &mut |x| loss(x));
            assert!(close(gi as f64, n, 1e-2), "dx[{i}] {gi} vs {n}");
        }
    }

    #[test]
    fn contrastive_gradient_matches_finite_differences() {
        let mut rng = Rng::new(9);
        for &(is_match, scale) in &[(true, 1.0f32), (false, 0.2), (false, 2.0)] {
            let a: Vec<f32> = random(6, &mut rng).iter().map(|v| v * scale).collect();
            let b: Vec<f32> = random(6, &mut rng).iter().map(|v| v * scale).collect();
            let mut g = vec![0.0; 6];
            contrastive(&a, &b, is_match, 1.0, &mut g);
            let mut x = a.clone();
            for (i, &gi) in g.iter().enumerate() {
                let n = numeric(&mut x, i, 1e-3, &mut |x| contrastive(x, &b, is_match, 1.0, &mut [0.0; 6]) as f64);
                assert!(close(gi as f64, n, 1e-2), "match {is_match} scale {scale}: {gi} vs {n}");
            }
        }
    }

    fn tiny() -> Network {
        with_biases(Network::new(1.0 / 32.0, 3))
    }

    fn with_biases(mut net: Network) -> Network {
        // Non-zero biases so ReLUs are not all on one side.
        let mut rng = Rng::new(4);
        for c in &mut net.convs {
            for b in &mut c.b {
                *b = rng.range(0.0, 0.1) as f32;
            }
        }
        net
    }

    #[test]
    fn network_gradients_match_finite_differences() {
        check_network_gradients(&tiny(), 48, 1e-3);
    }

    #[test]
    fn compact_network_gradients_match_finite_differences() {
        // Three pools, the last after the descriptor conv; 8 input-side
        // channels so the first layer takes the direct path.
        let net = with_biases(Network::build(&[8, 3, 4, 5], &[0, 1, 3], 6).unwrap());
        assert_eq!(net.descriptor_dim(), 5);
        check_network_gradients(&net, 24, 2e-4);
    }

    #[test]
    fn layouts_that_do_not_reach_one_voxel_are_refused() {
        assert!(layer_sides(8, &[1]).is_ok());
        assert!(layer_sides(4, &[0, 1, 3]).is_ok());
        assert!(layer_sides(4, &[0, 1]).unwrap_err().contains("2³"));
        assert!(layer_sides(5, &[0, 2, 4]).unwrap_err().contains("odd"));
        assert!(layer_sides(3, &[5]).is_err());
        assert!(Network::build(&[8, 0, 4, 5], &[0, 1, 3], 1).is_err());
    }

    #[test]
    fn the_direct_convolutions_equal_the_gemm() {
        let mut rng = Rng::new(21);
        // (cin, cout, d): the compact model's two direct layers, the paper
        // layout's 8 → 8, wider outputs (several channel blocks) and rows
        // the x-blocks do not divide (o = 10 for blocks of 7, o = 14 for
        // blocks of 6 and of 12).
        for (cin, cout, d) in
            [(1, 8, PATCH), (1, 16, 12), (1, 32, PATCH), (8, 16, 14), (8, 32, 16), (8, 16, 8), (8, 8, 16), (8, 24, 14)]
        {
            let mut conv = Conv3::zeros(cin, cout);
            conv.w = random(conv.w.len(), &mut rng);
            conv.b = random(cout, &mut rng);
            // A TDF-like input: zeros with a band of values.
            let input: Vec<f32> = (0..d * d * d * cin)
                .map(|i| if (i / (d * cin)) % 7 < 3 { rng.uniform() as f32 } else { 0.0 })
                .collect();
            let o = conv_out(d);
            let mut got = vec![f32::NAN; o * o * o * cout];
            conv_forward(&conv, &input, d, &mut Vec::new(), &mut got, true, Par::Seq);
            let mut split = vec![f32::NAN; o * o * o * cout];
            conv_forward(&conv, &input, d, &mut Vec::new(), &mut split, true, Par::rayon(2));
            assert_eq!(got, split, "cin {cin} cout {cout}: one thread and two differ");
            // The definition: im2col and a plain product.
            let k = 27 * cin;
            let mut col = vec![0.0; o * o * o * k];
            im2col(&input, d, cin, &mut col);
            for n in 0..o * o * o {
                for co in 0..cout {
                    let mut want = conv.b[co];
                    for t in 0..k {
                        want += conv.w[t * cout + co] * col[n * k + t];
                    }
                    let v = got[n * cout + co];
                    assert!(
                        (v - want.max(0.0)).abs() < 1e-4,
                        "cin {cin} cout {cout} d {d} voxel {n} channel {co}: {v} vs {want}"
                    );
                }
            }
        }
    }

    fn check_network_gradients(net: &Network, expect_checked: usize, eps: f32) {
        let net = net.clone();
        let mut rng = Rng::new(5);
        let pa: Vec<f32> = (0..PATCH_VOXELS).map(|_| rng.uniform() as f32).collect();
        let pb: Vec<f32> = (0..PATCH_VOXELS).map(|_| rng.uniform() as f32).collect();
        let loss = |net: &Network| -> f64 {
            let mut ws = Workspace::default();
            net.forward(&pa, &mut ws);
            let a = ws.output().to_vec();
            net.forward(&pb, &mut ws);
            let b = ws.output().to_vec();
            contrastive(&a, &b, true, 1.0, &mut vec![0.0; a.len()]) as f64
        };
        // Analytic: backward both branches of the siamese pair.
        let mut ws = Workspace::default();
        net.forward(&pa, &mut ws);
        let a = ws.output().to_vec();
        let mut wb = Workspace::default();
        net.forward(&pb, &mut wb);
        let b = wb.output().to_vec();
        let mut ga = vec![0.0; a.len()];
        contrastive(&a, &b, true, 1.0, &mut ga);
        let gb: Vec<f32> = ga.iter().map(|v| -v).collect();
        let mut grads = net.zeros_like();
        net.backward(&ga, &mut ws, &mut grads);
        net.backward(&gb, &mut wb, &mut grads);
        let mut checked = 0;
        for (layer, grad) in grads.iter().enumerate() {
            let len = net.convs[layer].w.len();
            // Tolerances relative to the layer's gradient scale, not to 1:
            // these gradients are small.
            let scale = grad.w.iter().map(|v| v.abs() as f64).fold(0.0, f64::max).max(1e-12);
            for s in 0..6 {
                let i = (s * 7919 + layer * 31) % len;
                let mut w = net.convs[layer].w.clone();
                let n = numeric(&mut w, i, eps, &mut |w| {
                    let mut nn = net.clone();
                    nn.convs[layer].w.copy_from_slice(w);
                    loss(&nn)
                });
                let an = grad.w[i] as f64;
                assert!((an - n).abs() <= 2e-2 * scale, "layer {layer} w[{i}]: {an} vs {n} (scale {scale})");
                checked += 1;
            }
            let mut bias = net.convs[layer].b.clone();
            let n = numeric(&mut bias, 0, 1e-4, &mut |b| {
                let mut nn = net.clone();
                nn.convs[layer].b.copy_from_slice(b);
                loss(&nn)
            });
            let an = grad.b[0] as f64;
            let bscale = grads[layer].b.iter().map(|v| v.abs() as f64).fold(scale, f64::max);
            assert!((an - n).abs() <= 2e-2 * bscale, "layer {layer} b[0]: {an} vs {n}");
        }
        assert_eq!(checked, expect_checked);
    }

    #[test]
    fn forward_is_deterministic_and_batch_independent() {
        let net = Network::new(1.0 / 16.0, 11);
        let mut rng = Rng::new(12);
        let patches: Vec<f32> = (0..3 * PATCH_VOXELS).map(|_| rng.uniform() as f32).collect();
        let all = net.describe(&patches);
        let again = net.describe(&patches);
        assert_eq!(all, again);
        let one = net.describe(&patches[PATCH_VOXELS..2 * PATCH_VOXELS]);
        assert_eq!(&all[net.descriptor_dim()..2 * net.descriptor_dim()], &one[..]);
        assert!(all.iter().all(|v| v.is_finite()));
        assert!(all.iter().any(|v| *v != 0.0));
        // One patch on several threads (the tiles shared out) gives the same bits.
        let mut ws = Workspace::default();
        net.forward_par(&patches[PATCH_VOXELS..2 * PATCH_VOXELS], &mut ws, faer::Par::rayon(2));
        assert_eq!(ws.output(), &one[..]);
    }

    #[test]
    fn weights_round_trip_in_both_formats() {
        let mut net = Network::new(1.0 / 8.0, 13);
        net.provenance = Provenance { data: "test".into(), iterations: 5, seed: 13, note: "n".into() };
        let bytes = weights::to_bytes(&net);
        let back = weights::from_bytes(&bytes, std::path::Path::new("x.mfnet")).unwrap();
        assert_eq!(back, net);
        // The patch frame travels in the header; files without it are camera-aligned.
        net.frame = PatchFrame::Local;
        let lrf = weights::from_bytes(&weights::to_bytes(&net), std::path::Path::new("x.mfnet")).unwrap();
        assert_eq!(lrf.frame, PatchFrame::Local);
        let text = String::from_utf8_lossy(&bytes[..200]).to_string();
        assert!(text.contains("\"frame\":\"camera\""), "{text}");
        net.frame = PatchFrame::Camera;
        let m = marvin::write_tensors(&marvin::to_tensors(&net));
        let back = marvin::from_bytes(&m, std::path::Path::new("x.marvin")).unwrap();
        assert_eq!(back.convs, net.convs);
        assert_eq!(back.width, net.width);
        // Other layouts and the patch construction travel in the header too.
        let mut compact = Network::build(&[8, 16, 64, 64], &[0, 1, 3], 2).unwrap();
        compact.patch = PatchSpec { voxel_m: 0.015, density_m: 0.025 };
        compact.frame = PatchFrame::Local;
        let back = weights::from_bytes(&weights::to_bytes(&compact), std::path::Path::new("c.mfnet")).unwrap();
        assert_eq!(back, compact);
        // A header whose layers do not reach 1³ is refused, naming the file.
        let mut bad = weights::to_bytes(&compact);
        let h = u32::from_le_bytes(bad[8..12].try_into().unwrap()) as usize;
        let json =
            String::from_utf8(bad[12..12 + h].to_vec()).unwrap().replace("\"pools\":[0,1,3]", "\"pools\":[0,1,2]");
        bad.splice(12..12 + h, json.into_bytes());
        let e = weights::from_bytes(&bad, std::path::Path::new("c.mfnet")).unwrap_err().to_string();
        assert!(e.contains("c.mfnet") && e.contains("pools"), "{e}");
        // Truncated files are clear errors.
        assert!(weights::from_bytes(&bytes[..bytes.len() - 1], std::path::Path::new("x.mfnet")).is_err());
        assert!(marvin::from_bytes(&m[..m.len() - 3], std::path::Path::new("x.marvin")).is_err());
    }

    #[test]
    fn macs_match_the_papers_network() {
        // The paper's network: ≈ 3.2 G multiply-adds per patch.
        let net = Network::new(1.0, 1);
        let g = net.macs_per_patch() as f64 / 1e9;
        assert!((3.0..3.4).contains(&g), "{g} G MACs");
        assert_eq!(net.descriptor_dim(), 512);
    }
}
