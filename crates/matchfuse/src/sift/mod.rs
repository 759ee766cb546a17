//! SIFT-style colour features (Lowe 2004, with the conventions of OpenCV's
//! implementation): a Gaussian scale space of `octave_layers + 3` images per
//! octave, difference-of-Gaussians extrema over 3×3×3 neighbourhoods,
//! sub-pixel/sub-scale refinement by a quadratic fit, rejection of low
//! contrast and of edges (principal-curvature ratio), one keypoint per
//! dominant orientation (36-bin histogram peaks ≥ 80 % of the maximum), and
//! 4×4×8 = 128-d descriptors with trilinear binning, clamped at 0.2 and
//! L2-normalised. Matching is GEMM distances with the ratio test
//! ([`crate::descriptor::matching`]); keypoints are lifted to 3-D with the
//! frame's depth, rejecting invalid depth and depth edges.
//!
//! Cost: O(pixels · octave_layers) for the scale space (separable blurs,
//! parallel over rows), O(keypoints · 16²) for orientations and descriptors
//! (parallel over keypoints). Memory: two float copies of the pyramid.

use crate::geometry::Intrinsics;
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Detector and descriptor settings (OpenCV's defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SiftParams {
    /// Scales sampled per octave. Default 3.
    pub octave_layers: usize,
    /// Blur of the first scale of each octave (pixels of that octave). Default 1.6.
    pub sigma: f64,
    /// Minimum |DoG| contrast of a refined extremum, for images in [0, 1], divided by `octave_layers`. Default 0.04.
    pub contrast_threshold: f64,
    /// Maximum principal-curvature ratio (edge rejection). Default 10.
    pub edge_threshold: f64,
    /// Keep at most this many keypoints, strongest |response| first (0 = all). Default 1500.
    pub max_features: usize,
    /// Double the image first (Lowe; finds ~4× more small features, ~3× slower). Default false.
    pub upsample: bool,
}

impl Default for SiftParams {
    fn default() -> Self {
        SiftParams {
            octave_layers: 3,
            sigma: 1.6,
            contrast_threshold: 0.04,
            edge_threshold: 10.0,
            max_features: 1500,
            upsample: false,
        }
    }
}

/// A keypoint in input-image pixels (x right, y down, pixel centres at integers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keypoint {
    pub x: f32,
    pub y: f32,
    /// Blur scale σ in input pixels.
    pub scale: f32,
    /// Dominant gradient orientation in radians, [0, 2π).
    pub angle: f32,
    /// |DoG| at the refined extremum.
    pub response: f32,
    octave: i32,
    layer: usize,
    /// Scale in the octave's own pixels.
    octave_scale: f32,
}

/// Keypoints and their descriptors (`keypoints.len() × 128`, row-major, unit length).
#[derive(Debug, Clone, Default)]
pub struct SiftFeatures {
    pub keypoints: Vec<Keypoint>,
    pub descriptors: Vec<f32>,
}

pub const DESCRIPTOR_DIM: usize = 128;

/// A single-channel float image.
#[derive(Debug, Clone)]
pub struct Plane {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

/// Row `y` of a plane with its neighbours above and below (image rows
/// grow downwards, so `up` is row y − 1).
struct RowsAround<'a> {
    row: &'a [f32],
    up: &'a [f32],
    down: &'a [f32],
}

impl RowsAround<'_> {
    /// Central differences at column x (0 < x < width − 1): (d/dx, −d/dy),
    /// the y axis pointing up.
    #[inline]
    fn gradient(&self, x: usize) -> (f32, f32) {
        (self.row[x + 1] - self.row[x - 1], self.up[x] - self.down[x])
    }
}

impl Plane {
    /// Rows y − 1, y and y + 1 (0 < y < height − 1).
    fn rows_around(&self, y: usize) -> RowsAround<'_> {
        let w = self.width;
        RowsAround {
            row: &self.data[y * w..(y + 1) * w],
            up: &self.data[(y - 1) * w..y * w],
            down: &self.data[(y + 1) * w..(y + 2) * w],
        }
    }

    #[inline]
    fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Grey levels in [0, 1] from interleaved RGB8 (ITU-R BT.601 weights).
    pub fn from_rgb(width: usize, height: usize, rgb: &[u8]) -> Plane {
        assert_eq!(rgb.len(), width * height * 3);
        let data = rgb
            .par_chunks(3)
            .map(|p| (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32) / 255.0)
            .collect();
        Plane { width, height, data }
    }

    /// Every other pixel (the next octave's base).
    fn half(&self) -> Plane {
        let (w, h) = (self.width / 2, self.height / 2);
        let mut data = vec![0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                data[y * w + x] = self.at(2 * x, 2 * y);
            }
        }
        Plane { width: w, height: h, data }
    }

    /// Bilinear doubling (Lowe's optional first step).
    fn double(&self) -> Plane {
        let (w, h) = (self.width * 2, self.height * 2);
        let mut data = vec![0f32; w * h];
        data.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            let sy = (y as f32 * 0.5).min((self.height - 1) as f32);
            let (y0, fy) = (sy.floor() as usize, sy.fract());
            let y1 = (y0 + 1).min(self.height - 1);
            for (x, out) in row.iter_mut().enumerate() {
                let sx = (x as f32 * 0.5).min((self.width - 1) as f32);
                let (x0, fx) = (sx.floor() as usize, sx.fract());
                let x1 = (x0 + 1).min(self.width - 1);
                let top = self.at(x0, y0) * (1.0 - fx) + self.at(x1, y0) * fx;
                let bot = self.at(x0, y1) * (1.0 - fx) + self.at(x1, y1) * fx;
                *out = top * (1.0 - fy) + bot * fy;
            }
        });
        Plane { width: w, height: h, data }
    }
}

/// atan2(y, x) in radians, [−π, π], to about 2e-4 rad (a minimax
/// polynomial on [0, 1] and octant folding; OpenCV's SIFT uses a similar
/// approximation). A hot path of orientations and descriptors.
#[inline]
fn fast_atan2(y: f32, x: f32) -> f32 {
    let (ax, ay) = (x.abs(), y.abs());
    let (mn, mx) = (ax.min(ay), ax.max(ay));
    if mx == 0.0 {
        return 0.0;
    }
    let a = mn / mx;
    let s = a * a;
    let mut r = ((-0.046_496_475 * s + 0.159_314_22) * s - 0.327_622_77) * s * a + a;
    if ay > ax {
        r = std::f32::consts::FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = std::f32::consts::PI - r;
    }
    if y < 0.0 {
        -r
    } else {
        r
    }
}

/// Mirror index into [0, n) (reflect-101, as OpenCV's default border).
#[inline]
fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let mut i = i;
    while i < 0 || i >= n {
        i = if i < 0 { -i } else { 2 * n - 2 - i };
    }
    i as usize
}

fn gaussian_kernel(sigma: f64) -> Vec<f32> {
    let r = ((sigma * 4.0).round() as usize).max(1);
    let mut k: Vec<f64> =
        (0..=2 * r).map(|i| (-((i as f64 - r as f64).powi(2)) / (2.0 * sigma * sigma)).exp()).collect();
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k.into_iter().map(|v| v as f32).collect()
}

/// Separable Gaussian blur, rows in parallel, reflect-101 borders.
pub fn blur(src: &Plane, sigma: f64) -> Plane {
    let (w, h) = (src.width, src.height);
    let k = gaussian_kernel(sigma);
    let r = (k.len() / 2) as isize;
    let mut tmp = vec![0f32; w * h];
    // Rows: each padded (reflect-101) once, then one shifted multiply-add per
    // tap over the whole row, which vectorises (a per-pixel dot product does not).
    tmp.par_chunks_mut(w).enumerate().for_each_init(
        || vec![0f32; w + 2 * r as usize],
        |padded, (y, row)| {
            let s = &src.data[y * w..(y + 1) * w];
            for (i, p) in padded.iter_mut().enumerate() {
                *p = s[reflect(i as isize - r, w)];
            }
            row.fill(0.0);
            for (i, kk) in k.iter().enumerate() {
                for (o, v) in row.iter_mut().zip(&padded[i..i + w]) {
                    *o += kk * v;
                }
            }
        },
    );
    let mut data = vec![0f32; w * h];
    data.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (i, kk) in k.iter().enumerate() {
            let sy = reflect(y as isize + i as isize - r, h);
            let s = &tmp[sy * w..(sy + 1) * w];
            for (o, v) in row.iter_mut().zip(s) {
                *o += kk * v;
            }
        }
    });
    Plane { width: w, height: h, data }
}

struct Octave {
    gauss: Vec<Plane>,
    dog: Vec<Plane>,
}

/// The border (octave pixels) inside which extrema are searched.
const BORDER: usize = 5;

fn build_pyramid(img: &Plane, p: &SiftParams) -> (Vec<Octave>, i32) {
    let s = p.octave_layers;
    let (base, first_octave) = if p.upsample {
        let d = img.double();
        (blur(&d, (p.sigma * p.sigma - 4.0 * 0.25).max(0.01).sqrt()), -1)
    } else {
        (blur(img, (p.sigma * p.sigma - 0.25).max(0.01).sqrt()), 0)
    };
    let n_oct = (((base.width.min(base.height)) as f64).log2().round() as i32 - 2).max(1) as usize;
    let k = 2f64.powf(1.0 / s as f64);
    // Incremental blurs between consecutive scales of an octave.
    let inc: Vec<f64> = (1..s + 3)
        .map(|i| {
            let prev = p.sigma * k.powi(i as i32 - 1);
            let total = prev * k;
            (total * total - prev * prev).sqrt()
        })
        .collect();
    let mut octaves: Vec<Octave> = Vec::with_capacity(n_oct);
    for o in 0..n_oct {
        let first = if o == 0 { base.clone() } else { octaves[o - 1].gauss[s].half() };
        if first.width < 2 * BORDER + 3 || first.height < 2 * BORDER + 3 {
            break;
        }
        let mut gauss = vec![first];
        let tb = std::time::Instant::now();
        for sig in &inc {
            let next = blur(gauss.last().unwrap(), *sig);
            gauss.push(next);
        }
        if crate::util::profiling() {
            eprintln!(
                "  octave {o}: {}x{} blurs {:.1} ms",
                gauss[0].width,
                gauss[0].height,
                tb.elapsed().as_secs_f64() * 1e3
            );
        }
        let dog: Vec<Plane> = gauss
            .windows(2)
            .map(|g| Plane {
                width: g[0].width,
                height: g[0].height,
                data: g[1].data.iter().zip(&g[0].data).map(|(a, b)| a - b).collect(),
            })
            .collect();
        octaves.push(Octave { gauss, dog });
    }
    (octaves, first_octave)
}

/// Quadratic refinement of a DoG extremum (OpenCV's adjustLocalExtrema).
/// Returns the refined keypoint, or None when it drifts out, has low
/// contrast or lies on an edge.
fn refine(
    oct: &Octave,
    o: usize,
    first_octave: i32,
    mut x: usize,
    mut y: usize,
    mut l: usize,
    p: &SiftParams,
) -> Option<Keypoint> {
    let s = p.octave_layers;
    let (w, h) = (oct.dog[0].width, oct.dog[0].height);
    let (mut xc, mut xr, mut xi) = (0f64, 0f64, 0f64);
    let mut converged = false;
    for _ in 0..5 {
        let (prev, cur, next) = (&oct.dog[l - 1], &oct.dog[l], &oct.dog[l + 1]);
        let v = cur.at(x, y) as f64;
        let dx = (cur.at(x + 1, y) - cur.at(x - 1, y)) as f64 * 0.5;
        let dy = (cur.at(x, y + 1) - cur.at(x, y - 1)) as f64 * 0.5;
        let ds = (next.at(x, y) - prev.at(x, y)) as f64 * 0.5;
        let dxx = cur.at(x + 1, y) as f64 + cur.at(x - 1, y) as f64 - 2.0 * v;
        let dyy = cur.at(x, y + 1) as f64 + cur.at(x, y - 1) as f64 - 2.0 * v;
        let dss = next.at(x, y) as f64 + prev.at(x, y) as f64 - 2.0 * v;
        let dxy =
            (cur.at(x + 1, y + 1) - cur.at(x - 1, y + 1) - cur.at(x + 1, y - 1) + cur.at(x - 1, y - 1)) as f64 * 0.25;
        let dxs = (next.at(x + 1, y) - next.at(x - 1, y) - prev.at(x + 1, y) + prev.at(x - 1, y)) as f64 * 0.25;
        let dys = (next.at(x, y + 1) - next.at(x, y - 1) - prev.at(x, y + 1) + prev.at(x, y - 1)) as f64 * 0.25;
        let hm = nalgebra::Matrix3::new(dxx, dxy, dxs, dxy, dyy, dys, dxs, dys, dss);
        let g = Vector3::new(dx, dy, ds);
        let sol = hm.lu().solve(&g)?;
        (xc, xr, xi) = (-sol[0], -sol[1], -sol[2]);
        if xc.abs() < 0.5 && xr.abs() < 0.5 && xi.abs() < 0.5 {
            converged = true;
            break;
        }
        if xc.abs() > 1e6 || xr.abs() > 1e6 || xi.abs() > 1e6 {
            return None;
        }
        let nx = x as i64 + xc.round() as i64;
        let ny = y as i64 + xr.round() as i64;
        let nl = l as i64 + xi.round() as i64;
        if nl < 1
            || nl > s as i64
            || nx < BORDER as i64
            || nx >= (w - BORDER) as i64
            || ny < BORDER as i64
            || ny >= (h - BORDER) as i64
        {
            return None;
        }
        (x, y, l) = (nx as usize, ny as usize, nl as usize);
    }
    if !converged {
        return None;
    }
    let (prev, cur, next) = (&oct.dog[l - 1], &oct.dog[l], &oct.dog[l + 1]);
    let v = cur.at(x, y) as f64;
    let dx = (cur.at(x + 1, y) - cur.at(x - 1, y)) as f64 * 0.5;
    let dy = (cur.at(x, y + 1) - cur.at(x, y - 1)) as f64 * 0.5;
    let ds = (next.at(x, y) - prev.at(x, y)) as f64 * 0.5;
    let contrast = v + 0.5 * (dx * xc + dy * xr + ds * xi);
    if contrast.abs() * (s as f64) < p.contrast_threshold {
        return None;
    }
    let dxx = cur.at(x + 1, y) as f64 + cur.at(x - 1, y) as f64 - 2.0 * v;
    let dyy = cur.at(x, y + 1) as f64 + cur.at(x, y - 1) as f64 - 2.0 * v;
    let dxy = (cur.at(x + 1, y + 1) - cur.at(x - 1, y + 1) - cur.at(x + 1, y - 1) + cur.at(x - 1, y - 1)) as f64 * 0.25;
    let tr = dxx + dyy;
    let det = dxx * dyy - dxy * dxy;
    let r = p.edge_threshold;
    if det <= 0.0 || tr * tr * r >= (r + 1.0) * (r + 1.0) * det {
        return None;
    }
    let oct_index = o as i32 + first_octave;
    let scale_to_input = 2f64.powi(oct_index);
    let octave_scale = p.sigma * 2f64.powf((l as f64 + xi) / s as f64);
    Some(Keypoint {
        x: ((x as f64 + xc) * scale_to_input) as f32,
        y: ((y as f64 + xr) * scale_to_input) as f32,
        scale: (octave_scale * scale_to_input) as f32,
        angle: 0.0,
        response: contrast.abs() as f32,
        octave: o as i32,
        layer: l,
        octave_scale: octave_scale as f32,
    })
}

/// Candidate extrema of one DoG layer, refined.
fn detect_layer(oct: &Octave, o: usize, first_octave: i32, l: usize, p: &SiftParams) -> Vec<Keypoint> {
    let (prev, cur, next) = (&oct.dog[l - 1], &oct.dog[l], &oct.dog[l + 1]);
    let (w, h) = (cur.width, cur.height);
    let thr = (0.5 * p.contrast_threshold / p.octave_layers as f64) as f32;
    let mut out = Vec::new();
    for y in BORDER..h - BORDER {
        for x in BORDER..w - BORDER {
            let v = cur.at(x, y);
            if v.abs() <= thr {
                continue;
            }
            let mut is_max = v > 0.0;
            let mut is_min = v < 0.0;
            'scan: for img in [prev, cur, next] {
                for yy in y - 1..=y + 1 {
                    let row = &img.data[yy * w + x - 1..yy * w + x + 2];
                    for &n in row {
                        if is_max && n > v {
                            is_max = false;
                        }
                        if is_min && n < v {
                            is_min = false;
                        }
                        if !is_max && !is_min {
                            break 'scan;
                        }
                    }
                }
            }
            if is_max || is_min {
                if let Some(k) = refine(oct, o, first_octave, x, y, l, p) {
                    out.push(k);
                }
            }
        }
    }
    out
}

const ORI_BINS: usize = 36;

/// Dominant orientations of a keypoint (OpenCV's calcOrientationHist and peak rule).
fn orientations(img: &Plane, kp: &Keypoint, first_octave: i32) -> Vec<f32> {
    let scl = kp.octave_scale as f64;
    let radius = (3.0 * 1.5 * scl).round() as isize;
    let sig = 1.5 * scl;
    let expf = -1.0 / (2.0 * sig * sig);
    let s = 2f64.powi(kp.octave + first_octave);
    let cx = (kp.x as f64 / s).round() as isize;
    let cy = (kp.y as f64 / s).round() as isize;
    let mut hist = [0f64; ORI_BINS];
    let (w, h) = (img.width as isize, img.height as isize);
    // exp(−(dx² + dy²)/2σ²) = g(dx)·g(dy).
    let g: Vec<f32> = (-radius..=radius).map(|d| (((d * d) as f64) * expf).exp() as f32).collect();
    let bins_per_rad = ORI_BINS as f32 / std::f32::consts::TAU;
    for dy in -radius..=radius {
        let y = cy + dy;
        if y <= 0 || y >= h - 1 {
            continue;
        }
        let gy_w = g[(dy + radius) as usize];
        let yu = y as usize;
        let rows = img.rows_around(yu);
        for dx in -radius..=radius {
            let x = cx + dx;
            if x <= 0 || x >= w - 1 {
                continue;
            }
            let xu = x as usize;
            let (gx, gy) = rows.gradient(xu);
            let wgt = gy_w * g[(dx + radius) as usize];
            let mag = (gx * gx + gy * gy).sqrt();
            let mut ang = fast_atan2(gy, gx);
            if ang < 0.0 {
                ang += std::f32::consts::TAU;
            }
            let mut bin = (ang * bins_per_rad).round() as usize;
            if bin >= ORI_BINS {
                bin -= ORI_BINS;
            }
            hist[bin] += (wgt * mag) as f64;
        }
    }
    let n = ORI_BINS;
    let mut smooth = [0f64; ORI_BINS];
    for i in 0..n {
        smooth[i] = (hist[(i + n - 2) % n] + hist[(i + 2) % n]) * (1.0 / 16.0)
            + (hist[(i + n - 1) % n] + hist[(i + 1) % n]) * (4.0 / 16.0)
            + hist[i] * (6.0 / 16.0);
    }
    let maxv = smooth.iter().cloned().fold(0.0, f64::max);
    let mut out = Vec::new();
    if maxv <= 0.0 {
        return out;
    }
    for i in 0..n {
        let l = smooth[(i + n - 1) % n];
        let r = smooth[(i + 1) % n];
        let c = smooth[i];
        if c > l && c > r && c >= 0.8 * maxv {
            let mut bin = i as f64 + 0.5 * (l - r) / (l - 2.0 * c + r);
            if bin < 0.0 {
                bin += n as f64;
            } else if bin >= n as f64 {
                bin -= n as f64;
            }
            // OpenCV stores 360 − angle (image y down); we keep the
            // mathematical angle with y up, consistent with `gy` above.
            out.push((bin * std::f64::consts::TAU / n as f64) as f32);
        }
    }
    out
}

const D: usize = 4;
const N_ORI: usize = 8;

/// The 128-d descriptor (OpenCV's calcSIFTDescriptor), unit length.
fn descriptor(img: &Plane, kp: &Keypoint, first_octave: i32, out: &mut [f32]) {
    let scl = kp.octave_scale as f64;
    let s = 2f64.powi(kp.octave + first_octave);
    let (px, py) = (kp.x as f64 / s, kp.y as f64 / s);
    let (cx, cy) = (px.round() as isize, py.round() as isize);
    let (cos_t, sin_t) = ((kp.angle as f64).cos(), (kp.angle as f64).sin());
    let bins_per_rad = N_ORI as f64 / std::f64::consts::TAU;
    let exp_scale = -1.0 / (D as f64 * D as f64 * 0.5);
    let hist_width = 3.0 * scl;
    let radius = ((hist_width * std::f64::consts::SQRT_2 * (D as f64 + 1.0) * 0.5).round() as isize)
        .min(((img.width * img.width + img.height * img.height) as f64).sqrt() as isize);
    let (cos_t, sin_t) = (cos_t / hist_width, sin_t / hist_width);
    let mut hist = [0f32; (D + 2) * (D + 2) * (N_ORI + 2)];
    let (w, h) = (img.width as isize, img.height as isize);
    // The rotation keeps the norm: exp((c_rot² + r_rot²)·s) = g(i)·g(j).
    let hw2 = 1.0 / (hist_width * hist_width);
    let g: Vec<f32> = (-radius..=radius).map(|d| (((d * d) as f64) * hw2 * exp_scale).exp() as f32).collect();
    let (cos_t, sin_t) = (cos_t as f32, sin_t as f32);
    let (kang, bpr) = (kp.angle, bins_per_rad as f32);
    let half = D as f32 / 2.0 - 0.5;
    for i in -radius..=radius {
        let y = cy + i;
        if y <= 0 || y >= h - 1 {
            continue;
        }
        let yu = y as usize;
        let rows = img.rows_around(yu);
        let gi = g[(i + radius) as usize];
        for j in -radius..=radius {
            // Rotate into the keypoint frame (y up: rows grow downwards, so flip i).
            let (jf, if_) = (j as f32, i as f32);
            let c_rot = jf * cos_t - if_ * sin_t;
            let r_rot = jf * sin_t + if_ * cos_t;
            let rbin = r_rot + half;
            let cbin = c_rot + half;
            if rbin <= -1.0 || rbin >= D as f32 || cbin <= -1.0 || cbin >= D as f32 {
                continue;
            }
            let x = cx + j;
            if x <= 0 || x >= w - 1 {
                continue;
            }
            let xu = x as usize;
            let (gx, gy) = rows.gradient(xu);
            let mut ang = fast_atan2(gy, gx) - kang;
            ang = ang.rem_euclid(std::f32::consts::TAU);
            let obin = ang * bpr;
            let mag = (gx * gx + gy * gy).sqrt() * gi * g[(j + radius) as usize];
            let (r0, c0, o0) = (rbin.floor(), cbin.floor(), obin.floor());
            let (fr, fc, fo) = (rbin - r0, cbin - c0, obin - o0);
            let (r0, c0) = (r0 as isize, c0 as isize);
            let mut o0 = o0 as isize;
            if o0 < 0 {
                o0 += N_ORI as isize;
            }
            if o0 >= N_ORI as isize {
                o0 -= N_ORI as isize;
            }
            for (dr, wr) in [(0, 1.0 - fr), (1, fr)] {
                for (dc, wc) in [(0, 1.0 - fc), (1, fc)] {
                    let v = mag * wr * wc;
                    let base =
                        (((r0 + 1 + dr) as usize * (D + 2)) + (c0 + 1 + dc) as usize) * (N_ORI + 2) + o0 as usize;
                    hist[base] += v * (1.0 - fo);
                    hist[base + 1] += v * fo;
                }
            }
        }
    }
    // Fold the wrapped orientation bins and drop the border cells.
    for r in 0..D {
        for c in 0..D {
            let base = ((r + 1) * (D + 2) + c + 1) * (N_ORI + 2);
            hist[base] += hist[base + N_ORI];
            hist[base + 1] += hist[base + N_ORI + 1];
            for o in 0..N_ORI {
                out[(r * D + c) * N_ORI + o] = hist[base + o];
            }
        }
    }
    let norm = out.iter().map(|v| v * v).sum::<f32>().sqrt();
    let thr = 0.2 * norm;
    for v in out.iter_mut() {
        *v = v.min(thr);
    }
    let norm = out.iter().map(|v| v * v).sum::<f32>().sqrt().max(f32::EPSILON);
    for v in out.iter_mut() {
        *v /= norm;
    }
}

/// Detect keypoints and compute their descriptors.
pub fn detect_and_describe(img: &Plane, p: &SiftParams) -> SiftFeatures {
    let t0 = std::time::Instant::now();
    let (octaves, first_octave) = build_pyramid(img, p);
    let t1 = std::time::Instant::now();
    let s = p.octave_layers;
    let jobs: Vec<(usize, usize)> = (0..octaves.len()).flat_map(|o| (1..=s).map(move |l| (o, l))).collect();
    let mut kps: Vec<Keypoint> =
        jobs.par_iter().flat_map_iter(|&(o, l)| detect_layer(&octaves[o], o, first_octave, l, p)).collect();
    // Strongest first (stable, so equal responses keep detection order).
    kps.sort_by(|a, b| b.response.total_cmp(&a.response));
    let n_detected = kps.len();
    let t2 = std::time::Instant::now();
    let oriented: Vec<Keypoint> = kps
        .par_iter()
        .flat_map_iter(|k| {
            let img = &octaves[k.octave as usize].gauss[k.layer];
            orientations(img, k, first_octave).into_iter().map(move |a| Keypoint { angle: a, ..*k })
        })
        .collect();
    let t3 = std::time::Instant::now();
    let mut keypoints = oriented;
    if p.max_features > 0 && keypoints.len() > p.max_features {
        keypoints.truncate(p.max_features);
    }
    let mut descriptors = vec![0f32; keypoints.len() * DESCRIPTOR_DIM];
    descriptors.par_chunks_mut(DESCRIPTOR_DIM).zip(keypoints.par_iter()).for_each(|(d, k)| {
        descriptor(&octaves[k.octave as usize].gauss[k.layer], k, first_octave, d);
    });
    if crate::util::profiling() {
        eprintln!(
            "sift: pyramid {:.1} ms, detect {:.1} ms ({} extrema), orientations {:.1} ms, descriptors {:.1} ms ({})",
            (t1 - t0).as_secs_f64() * 1e3,
            (t2 - t1).as_secs_f64() * 1e3,
            n_detected,
            (t3 - t2).as_secs_f64() * 1e3,
            t3.elapsed().as_secs_f64() * 1e3,
            keypoints.len()
        );
    }
    SiftFeatures { keypoints, descriptors }
}

/// Ratio-test matches `(i in a, j in b)` by GEMM distances; `mutual` also
/// requires the match to be the best both ways.
pub fn match_features(a: &SiftFeatures, b: &SiftFeatures, ratio: f32, mutual: bool) -> Vec<(usize, usize)> {
    if a.keypoints.is_empty() || b.keypoints.is_empty() {
        return Vec::new();
    }
    let nn = crate::descriptor::matching::nearest(&a.descriptors, &b.descriptors, DESCRIPTOR_DIM);
    crate::descriptor::matching::nearest_matches(&nn, Some(ratio), mutual)
}

/// The 3-D point (camera frame) of each keypoint from the depth image
/// (metres, 0 = invalid): nearest pixel, rejected when the depth is
/// invalid or outside [min, max], or when the 3×3 neighbourhood spans more
/// than `edge_fraction` of the depth (a depth edge: the point could be on
/// either surface).
pub fn lift(
    kps: &[Keypoint],
    depth: &[f32],
    k: &Intrinsics,
    depth_range: (f32, f32),
    edge_fraction: f32,
) -> Vec<Option<Vector3<f64>>> {
    let (w, h) = (k.width as usize, k.height as usize);
    kps.iter()
        .map(|kp| {
            let (u, v) = (kp.x.round() as isize, kp.y.round() as isize);
            if u < 1 || v < 1 || u >= w as isize - 1 || v >= h as isize - 1 {
                return None;
            }
            let (u, v) = (u as usize, v as usize);
            let z = depth[v * w + u];
            if !(z >= depth_range.0 && z <= depth_range.1) {
                return None;
            }
            let (mut lo, mut hi) = (f32::INFINITY, 0f32);
            for yy in v - 1..=v + 1 {
                for xx in u - 1..=u + 1 {
                    let d = depth[yy * w + xx];
                    if d <= 0.0 {
                        return None;
                    }
                    lo = lo.min(d);
                    hi = hi.max(d);
                }
            }
            if hi - lo > edge_fraction * z {
                return None;
            }
            Some(k.backproject(kp.x as f64, kp.y as f64, z as f64))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;

    /// A textured test image: random blobs of different sizes and contrasts.
    fn blobs(w: usize, h: usize, seed: u64) -> Plane {
        let mut rng = Rng::new(seed);
        let mut data = vec![0.5f32; w * h];
        for _ in 0..(w * h / 100) {
            let (cx, cy) = (rng.uniform() * w as f64, rng.uniform() * h as f64);
            let r = 1.5 + rng.uniform() * 5.0;
            let a = (rng.uniform() - 0.5) as f32 * 0.8;
            let (sx, sy) = (1.0 + rng.uniform(), 1.0 + rng.uniform());
            for y in 0..h {
                for x in 0..w {
                    let dx = (x as f64 - cx) / (r * sx);
                    let dy = (y as f64 - cy) / (r * sy);
                    let d2 = dx * dx + dy * dy;
                    if d2 < 9.0 {
                        data[y * w + x] += a * (-d2).exp() as f32;
                    }
                }
            }
        }
        Plane { width: w, height: h, data }
    }

    /// Rotate an image by `angle` about its centre and scale it (bilinear; outside = 0.5).
    fn warp(src: &Plane, angle: f64, scale: f64) -> Plane {
        let (w, h) = (src.width, src.height);
        let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let (c, s) = (angle.cos(), angle.sin());
        let mut data = vec![0.5f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let (dx, dy) = ((x as f64 - cx) / scale, (y as f64 - cy) / scale);
                let sx = c * dx + s * dy + cx;
                let sy = -s * dx + c * dy + cy;
                if sx >= 0.0 && sy >= 0.0 && sx < (w - 1) as f64 && sy < (h - 1) as f64 {
                    let (x0, y0) = (sx.floor() as usize, sy.floor() as usize);
                    let (fx, fy) = ((sx - x0 as f64) as f32, (sy - y0 as f64) as f32);
                    let t = src.at(x0, y0) * (1.0 - fx) + src.at(x0 + 1, y0) * fx;
                    let b = src.at(x0, y0 + 1) * (1.0 - fx) + src.at(x0 + 1, y0 + 1) * fx;
                    data[y * w + x] = t * (1.0 - fy) + b * fy;
                }
            }
        }
        Plane { width: w, height: h, data }
    }

    #[test]
    fn fast_atan2_is_within_3e4_rad_everywhere() {
        let mut worst = 0f64;
        for k in 0..3600 {
            let t = k as f64 * std::f64::consts::TAU / 3600.0 - std::f64::consts::PI;
            for r in [1e-3, 0.5, 7.0] {
                let (y, x) = ((r * t.sin()) as f32, (r * t.cos()) as f32);
                let e = (fast_atan2(y, x) as f64 - (y as f64).atan2(x as f64)).abs();
                worst = worst.max(e.min(std::f64::consts::TAU - e));
            }
        }
        assert!(worst < 3e-4, "worst error {worst}");
        assert_eq!(fast_atan2(0.0, 0.0), 0.0);
    }

    #[test]
    fn blur_keeps_mean_and_smooths() {
        let mut rng = Rng::new(3);
        let img = Plane { width: 64, height: 48, data: (0..64 * 48).map(|_| rng.uniform() as f32).collect() };
        let b = blur(&img, 2.0);
        let m0: f32 = img.data.iter().sum::<f32>() / img.data.len() as f32;
        let m1: f32 = b.data.iter().sum::<f32>() / b.data.len() as f32;
        assert!((m0 - m1).abs() < 2e-3, "{m0} {m1}");
        let var = |p: &Plane| p.data.iter().map(|v| (v - m0) * (v - m0)).sum::<f32>();
        assert!(var(&b) < 0.1 * var(&img));
        let k = gaussian_kernel(1.3);
        assert!((k.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }

    #[test]
    fn a_single_blob_is_found_at_its_centre_and_scale() {
        let (w, h) = (96, 96);
        let sigma_blob = 4.0;
        let mut data = vec![0.2f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let d2 = ((x as f64 - 47.3).powi(2) + (y as f64 - 50.6).powi(2)) / (2.0 * sigma_blob * sigma_blob);
                data[y * w + x] += 0.7 * (-d2).exp() as f32;
            }
        }
        let f = detect_and_describe(&Plane { width: w, height: h, data }, &SiftParams::default());
        let best = f.keypoints.first().expect("the blob is detected");
        assert!((best.x - 47.3).abs() < 0.3 && (best.y - 50.6).abs() < 0.3, "{best:?}");
        // A blob of σ is found at DoG scale ≈ σ (the scale-normalised Laplacian peaks at σ·√2 / √(1+k²)… ≈ σ).
        assert!(best.scale > 0.7 * sigma_blob as f32 && best.scale < 1.6 * sigma_blob as f32, "{best:?}");
        let n: f32 = f.descriptors[..128].iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-4);
    }

    #[test]
    fn matches_survive_rotation_and_scale() {
        let img = blobs(240, 200, 7);
        let angle = 0.6;
        let scale = 1.3;
        let other = warp(&img, angle, scale);
        let p = SiftParams { max_features: 0, ..Default::default() };
        let fa = detect_and_describe(&img, &p);
        let fb = detect_and_describe(&other, &p);
        assert!(fa.keypoints.len() > 40 && fb.keypoints.len() > 40, "{} {}", fa.keypoints.len(), fb.keypoints.len());
        let m = match_features(&fa, &fb, 0.8, true);
        let (cx, cy) = (119.5, 99.5);
        let (c, s) = (angle.cos(), angle.sin());
        let correct = m
            .iter()
            .filter(|&&(i, j)| {
                let a = fa.keypoints[i];
                let b = fb.keypoints[j];
                let (dx, dy) = (a.x as f64 - cx, a.y as f64 - cy);
                // Inverse of `warp`'s sampling map.
                let ex = scale * (c * dx - s * dy) + cx;
                let ey = scale * (s * dx + c * dy) + cy;
                ((ex - b.x as f64).powi(2) + (ey - b.y as f64).powi(2)).sqrt() < 3.0
            })
            .count();
        assert!(m.len() >= 20, "{} matches", m.len());
        assert!(correct as f64 >= 0.8 * m.len() as f64, "{correct} of {} matches correct", m.len());
    }

    #[test]
    fn lifting_rejects_invalid_depth_and_edges() {
        let k = Intrinsics { width: 20, height: 10, fx: 10.0, fy: 10.0, cx: 9.5, cy: 4.5 };
        let mut depth = vec![2.0f32; 200];
        for y in 0..10 {
            for x in 12..20 {
                depth[y * 20 + x] = 3.0;
            }
        }
        depth[5 * 20 + 3] = 0.0;
        let kp = |x: f32, y: f32| Keypoint {
            x,
            y,
            scale: 1.0,
            angle: 0.0,
            response: 1.0,
            octave: 0,
            layer: 1,
            octave_scale: 1.0,
        };
        let got = lift(&[kp(6.0, 5.0), kp(3.0, 5.0), kp(12.0, 5.0), kp(0.0, 0.0)], &depth, &k, (0.3, 6.0), 0.05);
        let p = got[0].expect("valid");
        assert!((p.z - 2.0).abs() < 1e-9 && (p.x - (6.0 - 9.5) * 0.2).abs() < 1e-9);
        assert!(got[1].is_none(), "invalid depth in the neighbourhood");
        assert!(got[2].is_none(), "depth edge");
        assert!(got[3].is_none(), "image border");
    }
}
