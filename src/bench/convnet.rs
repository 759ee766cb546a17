//! `matchfuse bench convnet`: forward throughput of the descriptor network
//! (patches/s, ms/patch, GFLOP/s) at a width and batch size, on random TDF
//! patches or on patches from a file; optionally writes the descriptors so
//! a peer (tools/bench_convnet: PyTorch) can check it computes the same.

use crate::error::{Error, Result};
use crate::nn::{weights, Network, Workspace, PATCH_VOXELS};
use crate::util::rng::Rng;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Clone)]
pub struct ConvnetBench {
    pub width: f64,
    /// Channels per conv and pools (instead of the paper's layout at `width`).
    pub layers: Option<(Vec<usize>, Vec<usize>)>,
    pub batch: usize,
    pub patches: usize,
    pub runs: usize,
    /// Weights to load (default: Xavier-initialised at `width`, seed 1).
    pub weights: Option<PathBuf>,
    /// Save the weights used here (for the peer).
    pub save_weights: Option<PathBuf>,
    /// Raw little-endian f32 patches (30³ each) to describe instead of random ones.
    pub input: Option<PathBuf>,
    /// Write the descriptors (raw f32 LE, row-major) here.
    pub output: Option<PathBuf>,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct ConvnetReport {
    pub width: f64,
    pub channels: Vec<usize>,
    pub params: usize,
    pub gflop_per_patch: f64,
    pub batch: usize,
    pub patches: usize,
    pub threads: usize,
    pub runs_ms_per_patch: Vec<f64>,
    pub ms_per_patch_median: f64,
    pub patches_per_s: f64,
    pub gflop_per_s: f64,
    /// A large square f32 GEMM on faer with all threads (the attainable peak).
    pub gemm_peak_gflop_per_s: f64,
    pub fraction_of_gemm_peak: f64,
}

/// GFLOP/s of a 2048³ f32 GEMM on faer with every thread (best of 3).
pub fn gemm_peak() -> f64 {
    use faer::linalg::matmul::matmul;
    use faer::{Accum, Mat, Par};
    let n = 2048;
    let a = Mat::<f32>::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f32 * 0.1);
    let b = Mat::<f32>::from_fn(n, n, |i, j| ((i * 5 + j) % 13) as f32 * 0.1);
    let mut c = Mat::<f32>::zeros(n, n);
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        matmul(c.as_mut(), Accum::Replace, a.as_ref(), b.as_ref(), 1.0, Par::rayon(0));
        best = best.min(t.elapsed().as_secs_f64());
    }
    2.0 * (n * n * n) as f64 / best / 1e9
}

pub fn run(b: &ConvnetBench) -> Result<ConvnetReport> {
    if b.batch == 0 || b.patches == 0 || b.runs == 0 {
        return Err(Error::Usage("--batch, --patches and --runs must be >= 1".into()));
    }
    let net = match &b.weights {
        Some(p) => weights::load(p)?,
        None => match &b.layers {
            None => Network::new(b.width, 1),
            Some((ch, pools)) => {
                let ch = if ch.is_empty() { crate::nn::channels(b.width).to_vec() } else { ch.clone() };
                let pools = if pools.is_empty() { crate::nn::PAPER_POOLS.to_vec() } else { pools.clone() };
                Network::build(&ch, &pools, 1)
                    .map_err(|e| Error::Usage(format!("--channels {ch:?} --pools {pools:?}: {e}")))?
            }
        },
    };
    if let Some(p) = &b.save_weights {
        weights::save(&net, p)?;
    }
    let patches: Vec<f32> = match &b.input {
        Some(p) => {
            let bytes = std::fs::read(p).map_err(|e| Error::io(p, e))?;
            if bytes.is_empty() || bytes.len() % (4 * PATCH_VOXELS) != 0 {
                return Err(Error::input(p, format!("{} bytes: expected a multiple of 30³ f32 values", bytes.len())));
            }
            bytes.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()
        }
        None => {
            // TDF-like values: a random plane's truncated distance field.
            let mut rng = Rng::new(5);
            let mut v = Vec::with_capacity(b.patches * PATCH_VOXELS);
            for _ in 0..b.patches {
                let n = nalgebra::Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
                let off = rng.range(-3.0, 3.0);
                for z in 0..30 {
                    for y in 0..30 {
                        for x in 0..30 {
                            let p = nalgebra::Vector3::new(x as f64 - 14.5, y as f64 - 14.5, z as f64 - 14.5);
                            let d = (p.dot(&n) - off).abs();
                            v.push((1.0 - (d / 5.0).min(1.0)) as f32);
                        }
                    }
                }
            }
            v
        }
    };
    let count = patches.len() / PATCH_VOXELS;
    let dim = net.descriptor_dim();
    let mut runs = Vec::with_capacity(b.runs);
    let mut out = vec![0f32; count * dim];
    for _ in 0..b.runs {
        let t = Instant::now();
        if b.batch == 1 {
            // One patch at a time, every thread inside its GEMMs.
            let mut ws = Workspace::default();
            for (p, o) in patches.chunks_exact(PATCH_VOXELS).zip(out.chunks_exact_mut(dim)) {
                net.forward_par(p, &mut ws, faer::Par::rayon(0));
                o.copy_from_slice(ws.output());
            }
        } else {
            for (p, o) in patches.chunks(b.batch * PATCH_VOXELS).zip(out.chunks_mut(b.batch * dim)) {
                o.copy_from_slice(&net.describe(p));
            }
        }
        runs.push(t.elapsed().as_secs_f64() * 1e3 / count as f64);
    }
    if let Some(p) = &b.output {
        let bytes: Vec<u8> = out.iter().flat_map(|v| v.to_le_bytes()).collect();
        crate::util::atomic::write_bytes(p, &bytes)?;
    }
    let mut sorted = runs.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let med = sorted[sorted.len() / 2];
    let gflop = 2.0 * net.macs_per_patch() as f64 / 1e9;
    let peak = gemm_peak();
    Ok(ConvnetReport {
        width: net.width,
        channels: net.convs.iter().map(|c| c.cout).collect(),
        params: net.params(),
        gflop_per_patch: gflop,
        batch: b.batch,
        patches: count,
        threads: rayon::current_num_threads(),
        runs_ms_per_patch: runs,
        ms_per_patch_median: med,
        patches_per_s: 1e3 / med,
        gflop_per_s: gflop / (med / 1e3),
        gemm_peak_gflop_per_s: peak,
        fraction_of_gemm_peak: gflop / (med / 1e3) / peak,
    })
}
