//! `matchfuse bench convnet`: forward throughput of the descriptor network
//! (patches/s, ms/patch, GFLOP/s) at a width and batch size, on random TDF
//! patches or on patches from a file; optionally writes the descriptors so
//! a peer (tools/bench_convnet: PyTorch) can check it computes the same.

use matchfuse::error::{Error, Result};
use matchfuse::nn::{weights, Network, Workspace, PATCH_VOXELS};
use matchfuse::util::rng::Rng;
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
    /// A large square f32 GEMM on faer with all threads (the attainable
    /// peak), timed right after each forward run: the median of the runs.
    pub gemm_peak_gflop_per_s: f64,
    /// The median over the runs of each run's forward GFLOP/s over the
    /// GEMM's of the same moment (on a shared machine the two see the same
    /// load, so the fraction is steadier than either figure).
    pub fraction_of_gemm_peak: f64,
}

/// A 2048³ f32 GEMM on faer with every thread, the attainable peak.
struct GemmProbe {
    a: faer::Mat<f32>,
    b: faer::Mat<f32>,
    c: faer::Mat<f32>,
}

impl GemmProbe {
    const N: usize = 2048;

    fn new() -> Self {
        let n = Self::N;
        let mut probe = GemmProbe {
            a: faer::Mat::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f32 * 0.1),
            b: faer::Mat::from_fn(n, n, |i, j| ((i * 5 + j) % 13) as f32 * 0.1),
            c: faer::Mat::zeros(n, n),
        };
        probe.gflop_per_s(); // warm-up: threads started, pages touched
        probe
    }

    /// GFLOP/s of one product.
    fn gflop_per_s(&mut self) -> f64 {
        use faer::linalg::matmul::matmul;
        let t = Instant::now();
        matmul(self.c.as_mut(), faer::Accum::Replace, self.a.as_ref(), self.b.as_ref(), 1.0, faer::Par::rayon(0));
        2.0 * (Self::N as f64).powi(3) / t.elapsed().as_secs_f64() / 1e9
    }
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
                let ch = if ch.is_empty() { matchfuse::nn::channels(b.width).to_vec() } else { ch.clone() };
                let pools = if pools.is_empty() { matchfuse::nn::PAPER_POOLS.to_vec() } else { pools.clone() };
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
    let gflop = 2.0 * net.macs_per_patch() as f64 / 1e9;
    let mut probe = GemmProbe::new();
    let (mut runs, mut peaks, mut fractions) = (Vec::new(), Vec::new(), Vec::new());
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
        let ms = t.elapsed().as_secs_f64() * 1e3 / count as f64;
        let peak = probe.gflop_per_s();
        runs.push(ms);
        peaks.push(peak);
        fractions.push(gflop / (ms / 1e3) / peak);
    }
    if let Some(p) = &b.output {
        let bytes: Vec<u8> = out.iter().flat_map(|v| v.to_le_bytes()).collect();
        matchfuse::util::atomic::write_bytes(p, &bytes)?;
    }
    let med = matchfuse::util::stats::median(&mut runs.clone());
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
        gemm_peak_gflop_per_s: matchfuse::util::stats::median(&mut peaks),
        fraction_of_gemm_peak: matchfuse::util::stats::median(&mut fractions),
    })
}
