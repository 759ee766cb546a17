//! Image pyramids for coarse-to-fine tracking: depth halved by averaging the
//! valid depths of each 2×2 block that lie near its nearest one (so edges do
//! not blend foreground into background), intensity by plain averaging, and
//! intrinsics scaled to match.

use crate::geometry::Intrinsics;
use nalgebra::Vector3;

/// One level: depth, intensity in [0, 1], intrinsics.
#[derive(Clone)]
pub struct Level {
    pub k: Intrinsics,
    pub depth: Vec<f32>,
    pub intensity: Vec<f32>,
}

pub fn intensity_of(rgb: &[u8]) -> Vec<f32> {
    rgb.chunks_exact(3).map(|c| (0.299 * c[0] as f32 + 0.587 * c[1] as f32 + 0.114 * c[2] as f32) / 255.0).collect()
}

pub fn build(k: &Intrinsics, depth: &[f32], intensity: Vec<f32>, levels: usize) -> Vec<Level> {
    let mut out = vec![Level { k: *k, depth: depth.to_vec(), intensity }];
    for _ in 1..levels {
        let prev = out.last().unwrap();
        let (w, h) = (prev.k.width as usize, prev.k.height as usize);
        let k2 = prev.k.halved();
        let (w2, h2) = (k2.width as usize, k2.height as usize);
        let mut d2 = vec![0f32; w2 * h2];
        let mut i2 = vec![0f32; if prev.intensity.is_empty() { 0 } else { w2 * h2 }];
        for v in 0..h2 {
            for u in 0..w2 {
                let idx = [
                    (2 * v) * w + 2 * u,
                    (2 * v) * w + 2 * u + 1,
                    (2 * v + 1) * w + 2 * u,
                    (2 * v + 1) * w + 2 * u + 1,
                ];
                let mut near = f32::MAX;
                for &i in &idx {
                    let d = prev.depth[i];
                    if d > 0.0 {
                        near = near.min(d);
                    }
                }
                if near < f32::MAX {
                    let (mut s, mut n) = (0.0, 0.0);
                    for &i in &idx {
                        let d = prev.depth[i];
                        if d > 0.0 && d - near < 0.03 * near.max(1.0) {
                            s += d;
                            n += 1.0;
                        }
                    }
                    d2[v * w2 + u] = s / n;
                }
                if !i2.is_empty() {
                    i2[v * w2 + u] = idx.iter().map(|&i| prev.intensity[i]).sum::<f32>() / 4.0;
                }
                let _ = h;
            }
        }
        out.push(Level { k: k2, depth: d2, intensity: i2 });
    }
    out
}

/// Camera-frame vertex map (NaN where depth is invalid).
pub fn vertices(k: &Intrinsics, depth: &[f32]) -> Vec<Vector3<f32>> {
    let w = k.width as usize;
    depth
        .iter()
        .enumerate()
        .map(|(i, &d)| {
            if d > 0.0 {
                let (u, v) = ((i % w) as f32, (i / w) as f32);
                Vector3::new((u - k.cx as f32) * d / k.fx as f32, (v - k.cy as f32) * d / k.fy as f32, d)
            } else {
                Vector3::repeat(f32::NAN)
            }
        })
        .collect()
}

/// Subsample a full-resolution map by 2^level (nearest, top-left).
pub fn subsample<T: Copy>(src: &[T], w: usize, h: usize, level: usize) -> Vec<T> {
    let s = 1 << level;
    let (w2, h2) = (w / s, h / s);
    let mut out = Vec::with_capacity(w2 * h2);
    for v in 0..h2 {
        for u in 0..w2 {
            out.push(src[(v * s) * w + u * s]);
        }
    }
    out
}
