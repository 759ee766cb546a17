//! The layers of the 3DMatch network, forward and backward, on dense
//! channels-last volumes: voxel `(x, y, z)` of a `d³` volume with `c`
//! channels holds its channels at `((z·d + y)·d + x)·c ..`, x fastest.
//!
//! conv3d (3³ kernel, stride 1, no padding) is an im2col GEMM on faer:
//! the column matrix is K × N column-major (K = 27·Cin taps of one output
//! voxel contiguous, N = output voxels), the weights are Cout × K
//! column-major (memory `[k][cout]`), so `out = W · col` lands directly in
//! channels-last order (`out[n·Cout + co]`). Backward: `dW += dOut · colᵀ`,
//! `dcol = Wᵀ · dOut`, then col2im scatters `dcol` into the input gradient.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// Taps of a 3³ kernel, `t = (kz·3 + ky)·3 + kx`.
pub const TAPS: usize = 27;

/// A 3³ convolution with bias.
#[derive(Debug, Clone, PartialEq)]
pub struct Conv3 {
    pub cin: usize,
    pub cout: usize,
    /// `[k][cout]`, k = tap·cin + ci (see the module docs).
    pub w: Vec<f32>,
    pub b: Vec<f32>,
}

impl Conv3 {
    pub fn zeros(cin: usize, cout: usize) -> Self {
        Conv3 { cin, cout, w: vec![0.0; TAPS * cin * cout], b: vec![0.0; cout] }
    }

    pub fn k(&self) -> usize {
        TAPS * self.cin
    }

    /// Weight at (output channel, input channel, kz, ky, kx) — the order of
    /// PyTorch's and Marvin's weight tensors.
    pub fn weight_index(&self, co: usize, ci: usize, kz: usize, ky: usize, kx: usize) -> usize {
        let tap = (kz * 3 + ky) * 3 + kx;
        (tap * self.cin + ci) * self.cout + co
    }

    pub fn params(&self) -> usize {
        self.w.len() + self.b.len()
    }
}

/// Output side of a valid 3³ convolution on a `d³` input.
pub fn conv_out(d: usize) -> usize {
    d - 2
}

/// im2col: `col[n·K + tap·cin + ci] = input[voxel(n) + offset(tap), ci]`.
pub fn im2col(input: &[f32], d: usize, cin: usize, col: &mut [f32]) {
    let o = conv_out(d);
    im2col_range(input, d, cin, 0, o * o * o, col);
}

/// im2col of output voxels `n0..n1` only (`col` holds `(n1 − n0)·K`).
pub fn im2col_range(input: &[f32], d: usize, cin: usize, n0: usize, n1: usize, col: &mut [f32]) {
    let o = conv_out(d);
    let k = TAPS * cin;
    debug_assert_eq!(input.len(), d * d * d * cin);
    debug_assert!(col.len() >= (n1 - n0) * k);
    for (j, n) in (n0..n1).enumerate() {
        let (x, y, z) = (n % o, (n / o) % o, n / (o * o));
        let dst = &mut col[j * k..(j + 1) * k];
        let mut t = 0;
        for kz in 0..3 {
            for ky in 0..3 {
                // The three kx taps are contiguous in the input.
                let src = (((z + kz) * d + y + ky) * d + x) * cin;
                if cin == 1 {
                    // (a memcpy call per 3 floats would cost more than the copy)
                    dst[t] = input[src];
                    dst[t + 1] = input[src + 1];
                    dst[t + 2] = input[src + 2];
                } else {
                    dst[t..t + 3 * cin].copy_from_slice(&input[src..src + 3 * cin]);
                }
                t += 3 * cin;
            }
        }
    }
}

/// Output voxels per im2col tile in the forward pass: the tile's columns
/// stay in cache between im2col and the GEMM.
const TILE: usize = 256;

/// col2im: the adjoint of `im2col`, accumulating into `grad_in`.
pub fn col2im(dcol: &[f32], d: usize, cin: usize, grad_in: &mut [f32]) {
    let o = conv_out(d);
    col2im_range(dcol, d, cin, 0, o * o * o, grad_in);
}

/// col2im of output voxels `n0..n1` (`dcol` holds `(n1 − n0)·K`).
pub fn col2im_range(dcol: &[f32], d: usize, cin: usize, n0: usize, n1: usize, grad_in: &mut [f32]) {
    let o = conv_out(d);
    let k = TAPS * cin;
    for (j, n) in (n0..n1).enumerate() {
        let (x, y, z) = (n % o, (n / o) % o, n / (o * o));
        let src = &dcol[j * k..(j + 1) * k];
        let mut t = 0;
        for kz in 0..3 {
            for ky in 0..3 {
                let dst = (((z + kz) * d + y + ky) * d + x) * cin;
                for (g, s) in grad_in[dst..dst + 3 * cin].iter_mut().zip(&src[t..t + 3 * cin]) {
                    *g += s;
                }
                t += 3 * cin;
            }
        }
    }
}

/// Forward of `conv` on a `d³ × cin` input into `out` (`(d−2)³ × cout`),
/// using `col` as scratch; `relu` clamps the output at 0.
pub fn conv_forward(conv: &Conv3, input: &[f32], d: usize, col: &mut Vec<f32>, out: &mut [f32], relu: bool, par: Par) {
    let o = conv_out(d);
    let n = o * o * o;
    let out = &mut out[..n * conv.cout];
    if conv_forward_direct(conv, input, d, out, relu, par) {
        return;
    }
    if matches!(par, Par::Seq) {
        conv_forward_tiles(conv, input, d, 0, col, out, relu, TILE, Par::Seq);
        return;
    }
    // One patch on several threads: the output tiles (im2col + a
    // single-threaded GEMM each) are shared out across the threads, so the
    // im2col is parallel too; one GEMM over the whole volume split by faer
    // left the im2col serial and, with Cout as small as 8, parallelised
    // poorly.
    use rayon::prelude::*;
    if n.div_ceil(TILE) < 2 * rayon::current_num_threads() {
        // Too few tiles to share out (the last, widest layers: 125 and 27
        // output voxels): one GEMM that faer splits across the threads.
        conv_forward_tiles(conv, input, d, 0, col, out, relu, n, par);
        return;
    }
    let chunk = TILE * conv.cout;
    out.par_chunks_mut(chunk).enumerate().for_each(|(t, dst)| {
        TILE_COL.with_borrow_mut(|col| conv_forward_tiles(conv, input, d, t * TILE, col, dst, relu, TILE, Par::Seq));
    });
}

/// The layers with few input channels as direct convolutions (see
/// `conv_direct`): a GEMM with K = 27·Cin ≤ 216 and 8 or 16 output rows
/// spends more on im2col and packing than on arithmetic. One input channel
/// (the first layer): blocks of 7 voxels × 8 channels; 8 input channels:
/// blocks of 6 voxels × 16 channels, or of 12 voxels × 8 channels where the
/// output channels are not a multiple of 16 (faster than the GEMM there:
/// docs/benchmarks.md).
/// Returns false, writing nothing, for the shapes
/// the GEMM serves. With a parallel `par`, the output z-planes are shared
/// out across the threads.
fn conv_forward_direct(conv: &Conv3, input: &[f32], d: usize, out: &mut [f32], relu: bool, par: Par) -> bool {
    let o = conv_out(d);
    let kernel: fn(&Conv3, &[f32], usize, usize, &mut [f32], bool) = match (conv.cin, conv.cout) {
        (1, c) if c.is_multiple_of(8) && o >= 7 => conv_direct::<1, 1, 7>,
        (8, c) if c.is_multiple_of(16) && o >= 6 => conv_direct::<8, 2, 6>,
        (8, c) if c.is_multiple_of(8) && o >= 12 => conv_direct::<8, 1, 12>,
        _ => return false,
    };
    let plane = o * o * conv.cout;
    if matches!(par, Par::Seq) {
        kernel(conv, input, d, 0, out, relu);
    } else {
        use rayon::prelude::*;
        out.par_chunks_mut(plane).enumerate().for_each(|(z, dst)| kernel(conv, input, d, z, dst, relu));
    }
    true
}

/// Direct 3³ convolution of the output z-planes `z0 ..` (as many as `out`
/// holds), output channels in vector lanes: a block of `XB` output voxels
/// along x times `8·CB` output channels is accumulated in registers over
/// every tap and input channel — `CB` weight vectors and `XB` input
/// broadcasts feed `XB·CB` fused multiply-adds — then written
/// channels-last (ReLU'd when `relu`). A row is covered by blocks of `XB`,
/// the last one shifted back to overlap its neighbour when `XB` does not
/// divide the row (the overlap is recomputed to the same values). Needs
/// `cin == CIN`, `cout` a multiple of `8·CB` and rows of at least `XB`.
fn conv_direct<const CIN: usize, const CB: usize, const XB: usize>(
    conv: &Conv3,
    input: &[f32],
    d: usize,
    z0: usize,
    out: &mut [f32],
    relu: bool,
) {
    let o = conv_out(d);
    let cout = conv.cout;
    assert!(conv.cin == CIN && o >= XB && cout.is_multiple_of(8 * CB), "conv_direct shape");
    let planes = out.len() / (o * o * cout);
    for z in z0..z0 + planes {
        for y in 0..o {
            let row_out = ((z - z0) * o + y) * o;
            let mut x0 = 0;
            loop {
                let xs = x0.min(o - XB);
                for c0 in (0..cout).step_by(8 * CB) {
                    let mut acc: [[[f32; 8]; CB]; XB] =
                        [std::array::from_fn(|j| conv.b[c0 + 8 * j..c0 + 8 * j + 8].try_into().expect("8 lanes")); XB];
                    for kz in 0..3 {
                        for ky in 0..3 {
                            let base = (((z + kz) * d + y + ky) * d + xs) * CIN;
                            let src = &input[base..base + (XB + 2) * CIN];
                            for kx in 0..3 {
                                for ci in 0..CIN {
                                    let wi = (((kz * 3 + ky) * 3 + kx) * CIN + ci) * cout + c0;
                                    let wv: [[f32; 8]; CB] = std::array::from_fn(|j| {
                                        conv.w[wi + 8 * j..wi + 8 * j + 8].try_into().expect("8 lanes")
                                    });
                                    for (x, a) in acc.iter_mut().enumerate() {
                                        let v = src[(x + kx) * CIN + ci];
                                        for (aj, wj) in a.iter_mut().zip(&wv) {
                                            for l in 0..8 {
                                                aj[l] = fused_mul_add(v, wj[l], aj[l]);
                                            }
                                        }
                                    }
                                }
                            }
                        }
                    }
                    for (x, a) in acc.iter().enumerate() {
                        let dst = &mut out[(row_out + xs + x) * cout + c0..][..8 * CB];
                        for (dv, &v) in dst.iter_mut().zip(a.as_flattened()) {
                            *dv = if relu { v.max(0.0) } else { v };
                        }
                    }
                }
                if xs + XB >= o {
                    break;
                }
                x0 += XB;
            }
        }
    }
}

/// `a·b + c` in one rounding where the target has FMA (x86-64-v3, set in
/// `.cargo/config.toml`); elsewhere a multiply and an add, since
/// `f32::mul_add` without the instruction is a libm call per element.
#[inline(always)]
fn fused_mul_add(a: f32, b: f32, c: f32) -> f32 {
    if cfg!(target_feature = "fma") {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

thread_local! {
    /// im2col scratch of the parallel single-patch forward, per thread.
    static TILE_COL: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Forward of the output voxels `n0 .. n0 + out.len()/cout`, `tile` voxels
/// at a time (each tile's columns stay in cache between im2col and the
/// GEMM), each tile's GEMM with parallelism `par`.
#[allow(clippy::too_many_arguments)]
fn conv_forward_tiles(
    conv: &Conv3,
    input: &[f32],
    d: usize,
    n0: usize,
    col: &mut Vec<f32>,
    out: &mut [f32],
    relu: bool,
    tile: usize,
    par: Par,
) {
    let k = conv.k();
    let count = out.len() / conv.cout;
    col.resize(tile.min(count) * k, 0.0);
    for v in out.chunks_exact_mut(conv.cout) {
        v.copy_from_slice(&conv.b);
    }
    let lhs = MatRef::from_column_major_slice(&conv.w, conv.cout, k);
    for a in (0..count).step_by(tile) {
        let b = (a + tile).min(count);
        let m = b - a;
        im2col_range(input, d, conv.cin, n0 + a, n0 + b, col);
        let dst = MatMut::from_column_major_slice_mut(&mut out[a * conv.cout..b * conv.cout], conv.cout, m);
        let rhs = MatRef::from_column_major_slice(&col[..m * k], k, m);
        matmul(dst, Accum::Add, lhs, rhs, 1.0f32, par);
    }
    if relu {
        for v in out.iter_mut() {
            *v = v.max(0.0);
        }
    }
}

/// Backward of `conv`: given the input (`d³ × cin`) and the gradient of the
/// pre-activation output `g` (`(d−2)³ × cout`), accumulates the weight and
/// bias gradients into `grad` and, when `grad_in` is given, writes the
/// input gradient there (overwriting).
pub fn conv_backward(
    conv: &Conv3,
    input: &[f32],
    d: usize,
    g: &[f32],
    col: &mut Vec<f32>,
    grad: &mut Conv3,
    mut grad_in: Option<&mut [f32]>,
) {
    let o = conv_out(d);
    let n = o * o * o;
    let k = conv.k();
    let co = conv.cout;
    for gv in g.chunks_exact(co) {
        for (b, x) in grad.b.iter_mut().zip(gv) {
            *b += x;
        }
    }
    if let Some(gi) = grad_in.as_deref_mut() {
        gi.iter_mut().for_each(|v| *v = 0.0);
    }
    // Tiles of output voxels, as in the forward pass: each tile's columns
    // stay in cache for both GEMMs and the scatter.
    let tile = TILE.min(n);
    col.resize(tile * k, 0.0);
    let wt = MatRef::from_column_major_slice(&conv.w, co, k).transpose();
    for n0 in (0..n).step_by(tile) {
        let n1 = (n0 + tile).min(n);
        let m = n1 - n0;
        im2col_range(input, d, conv.cin, n0, n1, col);
        let gm = MatRef::from_column_major_slice(&g[n0 * co..n1 * co], co, m);
        {
            // dW (Cout × K) += G (Cout × m) · colᵀ (m × K)
            let dw = MatMut::from_column_major_slice_mut(&mut grad.w, co, k);
            let colt = MatRef::from_column_major_slice(&col[..m * k], k, m).transpose();
            matmul(dw, Accum::Add, gm, colt, 1.0f32, Par::Seq);
        }
        if let Some(gi) = grad_in.as_deref_mut() {
            // dcol (K × m) = Wᵀ (K × Cout) · G (Cout × m), reusing `col`.
            let dcol = MatMut::from_column_major_slice_mut(&mut col[..m * k], k, m);
            matmul(dcol, Accum::Replace, wt, gm, 1.0f32, Par::Seq);
            col2im_range(&col[..m * k], d, conv.cin, n0, n1, gi);
        }
    }
}

/// 2³ max-pooling with stride 2 on a `d³ × c` volume (d even); `arg` records
/// the winning input index per output for the backward pass.
pub fn maxpool_forward(input: &[f32], d: usize, c: usize, out: &mut [f32], arg: &mut Vec<u32>, par: Par) {
    let o = d / 2;
    arg.resize(o * o * o * c, 0);
    let slab = o * o * c;
    let out = &mut out[..o * o * o * c];
    let pool_slab = |z: usize, out: &mut [f32], arg: &mut [u32]| match c {
        8 => pool_slab_of::<8>(input, d, z, out, arg),
        16 => pool_slab_of::<16>(input, d, z, out, arg),
        32 => pool_slab_of::<32>(input, d, z, out, arg),
        64 => pool_slab_of::<64>(input, d, z, out, arg),
        _ => pool_slab_any(input, d, c, z, out, arg),
    };
    if matches!(par, Par::Seq) {
        for (z, (o_, a_)) in out.chunks_mut(slab).zip(arg.chunks_mut(slab)).enumerate() {
            pool_slab(z, o_, a_);
        }
    } else {
        use rayon::prelude::*;
        out.par_chunks_mut(slab)
            .zip(arg.par_chunks_mut(slab))
            .enumerate()
            .for_each(|(z, (o_, a_))| pool_slab(z, o_, a_));
    }
}

/// One output z-slab of the pool: for each output voxel, the channel
/// vectors of its eight input voxels are compared lane-wise (channels are
/// contiguous), the winner's input index kept per lane.
fn pool_slab_any(input: &[f32], d: usize, c: usize, z: usize, out: &mut [f32], arg: &mut [u32]) {
    let o = d / 2;
    for y in 0..o {
        for x in 0..o {
            let dst = (y * o + x) * c;
            let (best, bi) = (&mut out[dst..dst + c], &mut arg[dst..dst + c]);
            for (k, (dz, dy, dx)) in CORNERS.into_iter().enumerate() {
                let i0 = (((2 * z + dz) * d + 2 * y + dy) * d + 2 * x + dx) * c;
                let src = &input[i0..i0 + c];
                if k == 0 {
                    best.copy_from_slice(src);
                    for (ch, a) in bi.iter_mut().enumerate() {
                        *a = (i0 + ch) as u32;
                    }
                    continue;
                }
                for (ch, ((b, a), &v)) in best.iter_mut().zip(bi.iter_mut()).zip(src).enumerate() {
                    if v > *b {
                        *b = v;
                        *a = (i0 + ch) as u32;
                    }
                }
            }
        }
    }
}

/// `pool_slab_any` for `C` channels known at compile time (branch-free
/// lane-wise selects; docs/benchmarks.md has the measurement).
fn pool_slab_of<const C: usize>(input: &[f32], d: usize, z: usize, out: &mut [f32], arg: &mut [u32]) {
    let o = d / 2;
    for y in 0..o {
        for x in 0..o {
            let dst = (y * o + x) * C;
            let mut best = [f32::NEG_INFINITY; C];
            let mut bi = [0u32; C];
            for (dz, dy, dx) in CORNERS {
                let i0 = (((2 * z + dz) * d + 2 * y + dy) * d + 2 * x + dx) * C;
                let src: &[f32; C] = input[i0..i0 + C].try_into().expect("C channels");
                for ch in 0..C {
                    let v = src[ch];
                    let take = v > best[ch];
                    best[ch] = if take { v } else { best[ch] };
                    bi[ch] = if take { (i0 + ch) as u32 } else { bi[ch] };
                }
            }
            out[dst..dst + C].copy_from_slice(&best);
            arg[dst..dst + C].copy_from_slice(&bi);
        }
    }
}

const CORNERS: [(usize, usize, usize); 8] =
    [(0, 0, 0), (0, 0, 1), (0, 1, 0), (0, 1, 1), (1, 0, 0), (1, 0, 1), (1, 1, 0), (1, 1, 1)];

/// Backward of max-pooling: routes each output gradient to its winner.
pub fn maxpool_backward(g: &[f32], arg: &[u32], grad_in: &mut [f32]) {
    grad_in.iter_mut().for_each(|v| *v = 0.0);
    for (gv, &a) in g.iter().zip(arg) {
        grad_in[a as usize] += gv;
    }
}

/// The contrastive loss of a pair (Hadsell et al. 2006, as in 3DMatch's
/// Marvin model): `½·d²` for a match, `½·max(0, m − d)²` for a non-match,
/// `d = ‖a − b‖`. Returns the loss and writes ∂L/∂a (∂L/∂b is its negative).
pub fn contrastive(a: &[f32], b: &[f32], is_match: bool, margin: f32, grad_a: &mut [f32]) -> f32 {
    let d2: f32 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
    let d = d2.sqrt();
    if is_match {
        for ((g, x), y) in grad_a.iter_mut().zip(a).zip(b) {
            *g = x - y;
        }
        0.5 * d2
    } else if d < margin {
        // ∂/∂a ½(m − d)² = −(m − d)·(a − b)/d
        let s = if d > 1e-12 { -(margin - d) / d } else { 0.0 };
        for ((g, x), y) in grad_a.iter_mut().zip(a).zip(b) {
            *g = s * (x - y);
        }
        0.5 * (margin - d) * (margin - d)
    } else {
        grad_a.iter_mut().for_each(|g| *g = 0.0);
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fixed_channel_pools_equal_the_general_one() {
        let mut rng = crate::util::rng::Rng::new(4);
        let d = 6;
        let o = d / 2;
        for c in [8usize, 16, 32, 64] {
            let input: Vec<f32> = (0..d * d * d * c).map(|_| rng.normal() as f32).collect();
            let slab = o * o * c;
            for z in 0..o {
                let (mut out_a, mut arg_a) = (vec![0f32; slab], vec![0u32; slab]);
                let (mut out_b, mut arg_b) = (vec![0f32; slab], vec![0u32; slab]);
                pool_slab_any(&input, d, c, z, &mut out_a, &mut arg_a);
                match c {
                    8 => pool_slab_of::<8>(&input, d, z, &mut out_b, &mut arg_b),
                    16 => pool_slab_of::<16>(&input, d, z, &mut out_b, &mut arg_b),
                    32 => pool_slab_of::<32>(&input, d, z, &mut out_b, &mut arg_b),
                    _ => pool_slab_of::<64>(&input, d, z, &mut out_b, &mut arg_b),
                }
                assert_eq!(out_a, out_b, "{c} channels, slab {z}");
                assert_eq!(arg_a, arg_b, "{c} channels, slab {z}");
            }
        }
    }
}
