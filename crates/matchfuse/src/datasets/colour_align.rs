//! Colour-to-depth registration, estimated from the frames themselves.
//!
//! Many RGB-D datasets store colour that is *not* registered to depth:
//! 7-Scenes ships the raw Kinect v1 colour camera (about 525 px focal) beside
//! depth calibrated at 585 px, so pixel (u, v) of the colour image shows a
//! point up to 30 px away from the one depth pixel (u, v) measured. Every
//! consumer of colour here assumes registration — the photometric ICP term,
//! SIFT keypoints lifted with the depth under them, TSDF colour — and
//! misregistered colour biases all of them (on redkitchen it bent tracked
//! fragments by centimetres).
//!
//! Model: the colour camera is a pinhole beside the depth camera with a
//! horizontal baseline, so depth pixel (u, v) at depth z shows in colour at
//!
//! ```text
//! u_c = cx + s·(u − cx) + dx + b / z        v_c = cy + s·(v − cy) + dy
//! ```
//!
//! (s = colour focal / depth focal, (dx, dy) the principal-point offset,
//! b = colour focal × baseline in px·m). Identity is s = 1, dx = dy = b = 0.
//!
//! Estimation: occlusion boundaries in depth are edges in colour too. On a
//! sample of frames, the foreground pixels of depth jumps are mapped into the
//! colour image and the mapping that puts them on the strongest colour
//! gradients wins (grid search, then a pattern search with bilinear
//! sampling). Each frame's gradient is normalised by its own mean, so the
//! score reads as "edge contrast": how many times stronger than average the
//! colour gradient is where depth has an edge. A mapping is applied only when
//! it beats identity clearly and in most frames; otherwise colour is taken
//! as registered. Cost: O(frames × edge samples × grid) lookups, three
//! fits (all frames, then the even and the odd ones apart): about 9 s for
//! 16 Kinect frames on 2 cores (`matchfuse info`, redkitchen-500).

use crate::config::pipeline::ColourRegistrationMode;
use crate::datasets::Dataset;
use crate::error::Result;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Colour pixel of a depth pixel (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ColourMapping {
    /// Colour focal length over depth focal length.
    pub scale: f64,
    /// Principal-point offset of the colour image (pixels).
    pub dx_px: f64,
    pub dy_px: f64,
    /// Horizontal parallax at 1 m (pixels·metres): colour focal × baseline.
    pub baseline_px_m: f64,
}

impl ColourMapping {
    pub const IDENTITY: ColourMapping = ColourMapping { scale: 1.0, dx_px: 0.0, dy_px: 0.0, baseline_px_m: 0.0 };

    /// Colour-image coordinates of depth pixel (u, v) at depth `z_m`.
    #[inline]
    pub fn map(&self, cx: f64, cy: f64, u: f64, v: f64, z_m: f64) -> (f64, f64) {
        (cx + self.scale * (u - cx) + self.dx_px + self.baseline_px_m / z_m, cy + self.scale * (v - cy) + self.dy_px)
    }

    /// The largest displacement over the image corners and centre at depth `z_m` (pixels).
    pub fn max_shift_px(&self, w: u32, h: u32, cx: f64, cy: f64, z_m: f64) -> f64 {
        let (w, h) = (w as f64 - 1.0, h as f64 - 1.0);
        [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h), (cx, cy)]
            .iter()
            .map(|&(u, v)| {
                let (a, b) = self.map(cx, cy, u, v, z_m);
                ((a - u).powi(2) + (b - v).powi(2)).sqrt()
            })
            .fold(0.0, f64::max)
    }

    /// Resample `rgb` (the colour camera's image, the size of `k`'s) onto the depth
    /// pixels. Pixels without depth take the parallax of `fallback_z_m`;
    /// pixels that map outside the colour image take the nearest border pixel.
    pub fn register(&self, rgb: &[u8], depth_m: &[f32], k: &crate::geometry::Intrinsics, fallback_z_m: f64) -> Vec<u8> {
        let (w, h, cx, cy) = (k.width as usize, k.height as usize, k.cx, k.cy);
        let mut out = vec![0u8; rgb.len()];
        out.par_chunks_mut(3 * w).enumerate().for_each(|(v, row)| {
            for u in 0..w {
                let d = depth_m[v * w + u];
                let z = if d > 0.0 { d as f64 } else { fallback_z_m };
                let (x, y) = self.map(cx, cy, u as f64, v as f64, z);
                let x = x.clamp(0.0, (w - 1) as f64);
                let y = y.clamp(0.0, (h - 1) as f64);
                let (x0, y0) = (x.floor() as usize, y.floor() as usize);
                let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
                let (fx, fy) = (x - x0 as f64, y - y0 as f64);
                for c in 0..3 {
                    let p = |xx: usize, yy: usize| rgb[3 * (yy * w + xx) + c] as f64;
                    let top = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
                    let bot = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
                    row[3 * u + c] = (top * (1.0 - fy) + bot * fy).round().clamp(0.0, 255.0) as u8;
                }
            }
        });
        out
    }
}

/// What the estimate found, as `report.json` records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColourRegistration {
    /// The mapping in use (identity when none was applied).
    pub mapping: ColourMapping,
    /// The best mapping found, applied or not.
    pub estimated: ColourMapping,
    pub applied: bool,
    /// Frames and depth-edge samples the estimate used.
    pub frames: usize,
    pub edge_samples: usize,
    /// Edge contrast (colour gradient at depth edges over the mean gradient) with identity and with the estimate.
    pub contrast_identity: f64,
    pub contrast_estimated: f64,
    /// Share of the sampled frames whose own contrast the estimate raises.
    pub frames_improved: f64,
    /// The estimate's largest pixel displacement at the median edge depth.
    pub max_shift_px: f64,
    /// How far apart the fits of the even and of the odd sampled frames put
    /// pixels (none when too few frames have edges to split).
    pub half_disagreement_px: Option<f64>,
    /// Why it was or was not applied, in words.
    pub verdict: String,
}

/// One sampled frame: normalised colour-gradient magnitude and depth-edge samples.
pub struct EdgeFrame {
    w: usize,
    h: usize,
    /// |∇I| / mean |∇I|, smoothed.
    grad: Vec<f32>,
    /// Foreground pixels of depth jumps: (u, v, z).
    edges: Vec<(f32, f32, f32)>,
}

/// Edge samples kept per frame (evenly strided).
const MAX_EDGES_PER_FRAME: usize = 3000;
/// A jump counts as an occlusion edge beyond this depth difference (and 3 % of the depth).
const EDGE_JUMP_M: f32 = 0.05;
/// The estimate must raise edge contrast by this factor over identity…
const MIN_GAIN: f64 = 1.05;
/// …in this share of the sampled frames…
const MIN_FRAMES_IMPROVED: f64 = 0.75;
/// …and move some pixel by at least this much (pixels), else colour is taken as registered.
const MIN_SHIFT_PX: f64 = 1.5;
/// …and the even and odd frames' fits must agree within this many pixels or
/// this share of the shift, whichever is larger.
const MAX_HALF_DISAGREEMENT_PX: f64 = 2.0;
const MAX_HALF_DISAGREEMENT_SHARE: f64 = 0.10;

impl EdgeFrame {
    /// From one frame's depth (metres, 0 invalid) and interleaved RGB8.
    pub fn new(depth_m: &[f32], rgb: &[u8], w: usize, h: usize) -> EdgeFrame {
        let lum: Vec<f32> =
            rgb.chunks_exact(3).map(|p| 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32).collect();
        let mut mag = vec![0f32; w * h];
        for v in 1..h - 1 {
            for u in 1..w - 1 {
                let i = v * w + u;
                let gx = lum[i + 1] - lum[i - 1];
                let gy = lum[i + w] - lum[i - w];
                mag[i] = (gx * gx + gy * gy).sqrt();
            }
        }
        // 3×3 box blur twice (≈ Gaussian σ 1): the score surface gets smooth
        // enough for a pattern search and a 1-px mismatch still scores.
        let mut grad = mag;
        for _ in 0..2 {
            grad = box3(&grad, w, h);
        }
        let mean = (grad.iter().map(|&g| g as f64).sum::<f64>() / (w * h) as f64).max(1e-6) as f32;
        grad.iter_mut().for_each(|g| *g /= mean);
        let mut edges = Vec::new();
        let margin = 4;
        for v in margin..h - margin {
            for u in margin..w - margin {
                let z = depth_m[v * w + u];
                if z <= 0.0 {
                    continue;
                }
                let jump = EDGE_JUMP_M.max(0.03 * z);
                let fg = [v * w + u + 1, v * w + u - 1, (v + 1) * w + u, (v - 1) * w + u].iter().any(|&j| {
                    let zj = depth_m[j];
                    zj > 0.0 && zj - z > jump
                });
                if fg {
                    edges.push((u as f32, v as f32, z));
                }
            }
        }
        if edges.len() > MAX_EDGES_PER_FRAME {
            let step = edges.len() as f64 / MAX_EDGES_PER_FRAME as f64;
            edges = (0..MAX_EDGES_PER_FRAME).map(|k| edges[(k as f64 * step) as usize]).collect();
        }
        EdgeFrame { w, h, grad, edges }
    }

    pub fn edge_count(&self) -> usize {
        self.edges.len()
    }

    /// Mean normalised gradient at the mapped edge pixels (bilinear or nearest).
    fn contrast(&self, m: &ColourMapping, cx: f64, cy: f64, bilinear: bool) -> f64 {
        if self.edges.is_empty() {
            return 0.0;
        }
        let (w, h) = (self.w as f64, self.h as f64);
        let mut sum = 0.0;
        for &(u, v, z) in &self.edges {
            let (x, y) = m.map(cx, cy, u as f64, v as f64, z as f64);
            if !(x >= 0.0 && y >= 0.0 && x <= w - 2.0 && y <= h - 2.0) {
                continue; // off the colour image: scores nothing
            }
            sum += if bilinear {
                let (x0, y0) = (x as usize, y as usize);
                let (fx, fy) = (x - x0 as f64, y - y0 as f64);
                let g = |a: usize, b: usize| self.grad[b * self.w + a] as f64;
                (g(x0, y0) * (1.0 - fx) + g(x0 + 1, y0) * fx) * (1.0 - fy)
                    + (g(x0, y0 + 1) * (1.0 - fx) + g(x0 + 1, y0 + 1) * fx) * fy
            } else {
                self.grad[(y.round() as usize) * self.w + x.round() as usize] as f64
            };
        }
        sum / self.edges.len() as f64
    }
}

fn box3(src: &[f32], w: usize, h: usize) -> Vec<f32> {
    let mut tmp = vec![0f32; w * h];
    for v in 0..h {
        for u in 1..w - 1 {
            let i = v * w + u;
            tmp[i] = (src[i - 1] + src[i] + src[i + 1]) / 3.0;
        }
    }
    let mut out = vec![0f32; w * h];
    for v in 1..h - 1 {
        for u in 0..w {
            let i = v * w + u;
            out[i] = (tmp[i - w] + tmp[i] + tmp[i + w]) / 3.0;
        }
    }
    out
}

/// Mean contrast over frames (each frame weighs the same).
fn score(frames: &[&EdgeFrame], m: &ColourMapping, cx: f64, cy: f64, bilinear: bool) -> f64 {
    let used: Vec<&&EdgeFrame> = frames.iter().filter(|f| !f.edges.is_empty()).collect();
    used.iter().map(|f| f.contrast(m, cx, cy, bilinear)).sum::<f64>() / used.len().max(1) as f64
}

fn median_edge_depth(frames: &[&EdgeFrame]) -> f64 {
    let mut zs: Vec<f32> = frames.iter().flat_map(|f| f.edges.iter().map(|e| e.2)).collect();
    zs.sort_by(f32::total_cmp);
    zs.get(zs.len() / 2).map_or(2.0, |&z| z as f64)
}

/// The mapping that puts the depth edges of `frames` on the strongest
/// colour gradients, and its score.
fn fit(frames: &[&EdgeFrame], cx: f64, cy: f64) -> (ColourMapping, f64) {
    // Coarse grid at b = 0: scale 0.80–1.20, principal-point offset ±30 px.
    let mut grid = Vec::new();
    for si in -10..=10 {
        for xi in -10..=10 {
            for yi in -10..=10 {
                grid.push(ColourMapping {
                    scale: 1.0 + 0.02 * si as f64,
                    dx_px: 3.0 * xi as f64,
                    dy_px: 3.0 * yi as f64,
                    baseline_px_m: 0.0,
                });
            }
        }
    }
    let best = grid
        .par_iter()
        .map(|m| (score(frames, m, cx, cy, false), *m))
        .reduce(|| (f64::NEG_INFINITY, ColourMapping::IDENTITY), |a, b| if b.0 > a.0 { b } else { a });
    // Pattern search with bilinear sampling over (scale, shift at the median
    // edge depth, dy, b): dx and b trade off over a narrow depth range, so b
    // moves with the shift at the median depth held (dx = shift − b / z).
    let z_med = median_edge_depth(frames);
    let mut m = best.1;
    let mut s_best = score(frames, &m, cx, cy, true);
    let mut step = [0.01, 1.5, 1.5, 6.0];
    for _ in 0..6 {
        loop {
            let mut improved = false;
            for k in 0..4 {
                for sign in [-1.0, 1.0] {
                    let mut c = m;
                    match k {
                        0 => c.scale += sign * step[0],
                        1 => c.dx_px += sign * step[1],
                        2 => c.dy_px += sign * step[2],
                        _ => {
                            c.baseline_px_m += sign * step[3];
                            c.dx_px -= sign * step[3] / z_med;
                        }
                    }
                    if c.baseline_px_m.abs() > 60.0 {
                        continue;
                    }
                    let s = score(frames, &c, cx, cy, true);
                    if s > s_best + 1e-9 {
                        s_best = s;
                        m = c;
                        improved = true;
                    }
                }
            }
            if !improved {
                break;
            }
        }
        step.iter_mut().for_each(|x| *x *= 0.5);
    }
    (m, s_best)
}

/// Estimate the colour-to-depth mapping from sampled frames (principal point
/// `cx`, `cy` of the depth camera) and decide whether to apply it.
pub fn estimate(frames: &[EdgeFrame], cx: f64, cy: f64) -> ColourRegistration {
    let all: Vec<&EdgeFrame> = frames.iter().collect();
    let edge_samples: usize = frames.iter().map(|f| f.edges.len()).sum();
    let identity = score(&all, &ColourMapping::IDENTITY, cx, cy, true);
    let not_applied = |verdict: String| ColourRegistration {
        mapping: ColourMapping::IDENTITY,
        estimated: ColourMapping::IDENTITY,
        applied: false,
        frames: frames.len(),
        edge_samples,
        contrast_identity: identity,
        contrast_estimated: identity,
        frames_improved: 0.0,
        max_shift_px: 0.0,
        half_disagreement_px: None,
        verdict,
    };
    let used = frames.iter().filter(|f| f.edges.len() >= 50).count();
    if used < 2 || edge_samples < 500 {
        return not_applied(format!(
            "too few depth edges to estimate ({edge_samples} in {used} usable frames): colour taken as registered"
        ));
    }
    let (m, s_best) = fit(&all, cx, cy);
    let z_med = median_edge_depth(&all);
    let improved_frames = frames
        .iter()
        .filter(|f| f.edges.len() >= 50)
        .filter(|f| f.contrast(&m, cx, cy, true) > f.contrast(&ColourMapping::IDENTITY, cx, cy, true))
        .count() as f64
        / used as f64;
    let (w, h) = frames.first().map_or((0, 0), |f| (f.w as u32, f.h as u32));
    let shift = m.max_shift_px(w, h, cx, cy, z_med);
    let gain = s_best / identity.max(1e-9);
    // Split-half check: the even and the odd frames fitted alone must put
    // pixels where the whole sample does, else the edges were too few or
    // too particular (a close-range scene with mostly missing depth).
    let halves: Vec<Vec<&EdgeFrame>> =
        (0..2).map(|r| frames.iter().filter(|f| f.edges.len() >= 50).skip(r).step_by(2).collect()).collect();
    let half_disagreement = if halves.iter().all(|h| h.len() >= 2) {
        let fits: Vec<ColourMapping> = halves.iter().map(|h| fit(h, cx, cy).0).collect();
        Some(mapping_distance(&fits[0], &fits[1], w, h, cx, cy, z_med))
    } else {
        None
    };
    let agreement_limit = MAX_HALF_DISAGREEMENT_PX.max(MAX_HALF_DISAGREEMENT_SHARE * shift);
    let mut refusals = Vec::new();
    if gain < MIN_GAIN {
        refusals.push(format!("contrast gain x{gain:.2} < x{MIN_GAIN}"));
    }
    if improved_frames < MIN_FRAMES_IMPROVED {
        refusals.push(format!(
            "{:.0}% of frames better < {:.0}%",
            100.0 * improved_frames,
            100.0 * MIN_FRAMES_IMPROVED
        ));
    }
    if shift < MIN_SHIFT_PX {
        refusals.push(format!("largest shift {shift:.1} px < {MIN_SHIFT_PX} px"));
    }
    match half_disagreement {
        None => refusals.push("too few frames with depth edges for the split-half check".into()),
        Some(d) if d > agreement_limit => {
            refusals.push(format!("even and odd frames disagree by {d:.1} px > {agreement_limit:.1} px"))
        }
        Some(_) => {}
    }
    let apply = refusals.is_empty();
    let verdict = if apply {
        format!(
            "colour is not registered to depth: resampled (edge contrast {identity:.2} -> {s_best:.2}, {:.0}% of frames better, up to {shift:.1} px, halves agree within {:.1} px)",
            100.0 * improved_frames,
            half_disagreement.unwrap_or(0.0)
        )
    } else {
        format!(
            "colour taken as registered (best mapping: up to {shift:.1} px, contrast {identity:.2} -> {s_best:.2}; {})",
            refusals.join(", ")
        )
    };
    ColourRegistration {
        mapping: if apply { m } else { ColourMapping::IDENTITY },
        estimated: m,
        applied: apply,
        frames: frames.len(),
        edge_samples,
        contrast_identity: identity,
        contrast_estimated: s_best,
        frames_improved: improved_frames,
        max_shift_px: shift,
        half_disagreement_px: half_disagreement,
        verdict,
    }
}

/// The largest distance between where two mappings put the image corners
/// and centre at depth `z_m` (pixels).
fn mapping_distance(a: &ColourMapping, b: &ColourMapping, w: u32, h: u32, cx: f64, cy: f64, z_m: f64) -> f64 {
    let (w, h) = (w as f64 - 1.0, h as f64 - 1.0);
    [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h), (cx, cy)]
        .iter()
        .map(|&(u, v)| {
            let (p, q) = (a.map(cx, cy, u, v, z_m), b.map(cx, cy, u, v, z_m));
            ((p.0 - q.0).powi(2) + (p.1 - q.1).powi(2)).sqrt()
        })
        .fold(0.0, f64::max)
}

/// Frames sampled to estimate the colour registration.
const COLOUR_SAMPLE_FRAMES: usize = 16;
/// Estimate whether the dataset's colour is registered to its depth
/// (`ingest.colour_registration: auto`) from evenly spaced frames; `None`
/// when colour is taken as registered without looking (`off`, no colour).
pub fn estimate_colour_registration(ds: &Dataset, mode: ColourRegistrationMode) -> Result<Option<ColourRegistration>> {
    if mode == ColourRegistrationMode::Off || ds.frames.iter().all(|f| f.color.is_none()) {
        return Ok(None);
    }
    let with_colour: Vec<usize> = (0..ds.len()).filter(|&i| ds.frames[i].color.is_some()).collect();
    let n = with_colour.len();
    let picks: Vec<usize> = if n <= COLOUR_SAMPLE_FRAMES {
        with_colour
    } else {
        (0..COLOUR_SAMPLE_FRAMES).map(|k| with_colour[k * (n - 1) / (COLOUR_SAMPLE_FRAMES - 1)]).collect()
    };
    let (w, h) = (ds.intrinsics.width as usize, ds.intrinsics.height as usize);
    let frames = picks
        .par_iter()
        .map(|&i| ds.read_frame_with(i, None).map(|f| EdgeFrame::new(&f.depth_m, &f.color, w, h)))
        .collect::<Result<Vec<_>>>()?;
    Ok(Some(estimate(&frames, ds.intrinsics.cx, ds.intrinsics.cy)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fronto-parallel textured rectangles before a wall, seen by a depth
    /// camera and by a colour camera `m` away from it; returns (depth of the
    /// depth camera, colour of the colour camera).
    fn scene(m: &ColourMapping, seed: u64) -> (Vec<f32>, Vec<u8>) {
        let (w, h, f, cx, cy) = (640usize, 480usize, 585.0, 320.0, 240.0);
        let mut rng = crate::util::rng::Rng::new(seed);
        // (x0, x1, y0, y1 in metres, z, grey level)
        let rects: Vec<(f64, f64, f64, f64, f64, u8)> = (0..6)
            .map(|_| {
                let z = 1.0 + 1.5 * rng.uniform();
                let (x, y) = ((rng.uniform() - 0.5) * 1.6 * z, (rng.uniform() - 0.5) * 1.2 * z);
                let s = 0.15 + 0.3 * rng.uniform();
                (x, x + s * z, y, y + s * z, z, (40.0 + 200.0 * rng.uniform()) as u8)
            })
            .collect();
        let wall_z = 4.0;
        // What a ray through normalised image coordinates (a, b) from the
        // camera at x offset `ox` hits first: (depth, grey).
        let hit = |a: f64, b: f64, ox: f64| -> (f64, u8) {
            let mut best = (wall_z, 128u8);
            for r in &rects {
                let (x, y) = (a * r.4 + ox, b * r.4);
                if x >= r.0 && x < r.1 && y >= r.2 && y < r.3 && r.4 < best.0 {
                    best = (r.4, r.5);
                }
            }
            best
        };
        let mut depth = vec![0f32; w * h];
        for v in 0..h {
            for u in 0..w {
                depth[v * w + u] = hit((u as f64 - cx) / f, (v as f64 - cy) / f, 0.0).0 as f32;
            }
        }
        // Colour camera: focal s·f, principal point (cx + dx, cy + dy), at
        // x = −b / (s·f) from the depth camera (so that u_c gains b / z).
        let (fc, ccx, ccy) = (m.scale * f, cx + m.dx_px, cy + m.dy_px);
        let ox = -m.baseline_px_m / fc;
        let mut rgb = vec![0u8; 3 * w * h];
        for v in 0..h {
            for u in 0..w {
                let g = hit((u as f64 - ccx) / fc, (v as f64 - ccy) / fc, ox).1;
                rgb[3 * (v * w + u)..3 * (v * w + u) + 3].copy_from_slice(&[g, g, g]);
            }
        }
        (depth, rgb)
    }

    fn frames(m: &ColourMapping) -> Vec<EdgeFrame> {
        (0..4)
            .map(|s| {
                let (d, c) = scene(m, 11 + s);
                EdgeFrame::new(&d, &c, 640, 480)
            })
            .collect()
    }

    #[test]
    fn a_kinect_like_colour_camera_is_recovered_and_applied() {
        let truth = ColourMapping { scale: 525.0 / 585.0, dx_px: -6.0, dy_px: 3.0, baseline_px_m: 13.0 };
        let r = estimate(&frames(&truth), 320.0, 240.0);
        assert!(r.applied, "{r:?}");
        let e = r.mapping;
        // Compare where the two mappings put pixels rather than parameter by
        // parameter (dx and b trade off over a narrow depth range).
        for (u, v, z) in [(0.0, 0.0, 1.5), (639.0, 479.0, 2.0), (320.0, 240.0, 1.2), (100.0, 400.0, 2.5)] {
            let (a, b) = e.map(320.0, 240.0, u, v, z);
            let (ta, tb) = truth.map(320.0, 240.0, u, v, z);
            assert!(
                (a - ta).abs() < 1.5 && (b - tb).abs() < 1.5,
                "({u},{v},{z}): {a:.1},{b:.1} vs {ta:.1},{tb:.1}; {e:?}"
            );
        }
        assert!(r.contrast_estimated > 1.5 * r.contrast_identity, "{r:?}");
    }

    #[test]
    fn registered_colour_is_left_alone() {
        let r = estimate(&frames(&ColourMapping::IDENTITY), 320.0, 240.0);
        assert!(!r.applied, "{r:?}");
        assert_eq!(r.mapping, ColourMapping::IDENTITY);
        assert!(r.max_shift_px < MIN_SHIFT_PX, "{r:?}");
    }

    #[test]
    fn registering_puts_colour_edges_on_depth_edges() {
        let truth = ColourMapping { scale: 0.9, dx_px: -5.0, dy_px: 0.0, baseline_px_m: 10.0 };
        let (d, c) = scene(&truth, 5);
        let before = EdgeFrame::new(&d, &c, 640, 480);
        let k = crate::geometry::Intrinsics { width: 640, height: 480, fx: 585.0, fy: 585.0, cx: 320.0, cy: 240.0 };
        let reg = truth.register(&c, &d, &k, 2.0);
        let after = EdgeFrame::new(&d, &reg, 640, 480);
        let id = ColourMapping::IDENTITY;
        assert!(
            after.contrast(&id, 320.0, 240.0, true) > 1.5 * before.contrast(&id, 320.0, 240.0, true),
            "registered colour should have its edges where depth has them"
        );
    }

    #[test]
    fn frames_without_edges_are_not_estimated() {
        let d = vec![2.0f32; 640 * 480];
        let c = vec![100u8; 3 * 640 * 480];
        let r = estimate(&[EdgeFrame::new(&d, &c, 640, 480)], 320.0, 240.0);
        assert!(!r.applied && r.verdict.contains("too few"), "{r:?}");
    }
}
