//! Kinect-style depth noise, following the Redwood simulation (Choi et al.
//! 2015, REFERENCE.md): lateral pixel jitter N(0, 0.25²) px, disparity noise
//! `z = B·8 / round((B/d + N(0,1)/36)·8)` with B = 35.130 (1/8 px
//! quantisation), and dropouts at grazing incidence and at depth edges,
//! plus the sensor's valid range.

use crate::geometry::Intrinsics;
use crate::util::rng::Rng;

/// Redwood's disparity constant (baseline × focal in its units).
pub const DISPARITY_B: f64 = 35.130;
pub const DISPARITY_SIGMA: f64 = 1.0 / 36.0;
pub const SUBPIXEL: f64 = 8.0;
pub const JITTER_SIGMA_PX: f64 = 0.25;

/// The model's axial standard deviation at depth `d` on a surface facing
/// the camera: disparity noise plus uniform 1/8 px quantisation, mapped to
/// depth by |∂z/∂disparity| = d²/B.
pub fn predicted_sigma_m(d: f64) -> f64 {
    let q = 1.0 / SUBPIXEL;
    (d * d / DISPARITY_B) * (DISPARITY_SIGMA.powi(2) + q * q / 12.0).sqrt()
}

/// Dropout probability from the incidence angle (cos θ): none below 70°,
/// all above 85°.
fn grazing_dropout(cos_theta: f32) -> f64 {
    let theta = (cos_theta.clamp(0.0, 1.0) as f64).acos().to_degrees();
    ((theta - 70.0) / 15.0).clamp(0.0, 1.0)
}

/// round(N(0, σ²)) for σ = 0.25 px, drawn from one uniform: the offset is
/// ±1 with probability 1 − Φ(0.5/σ) each (±2 has probability < 1e-9).
#[inline]
fn rounded_jitter(rng: &mut Rng) -> i64 {
    const P_SHIFT: f64 = 0.022_750_131_948_179_2; // 1 − Φ(2)
    debug_assert!((JITTER_SIGMA_PX - 0.25).abs() < 1e-12);
    let u = rng.uniform();
    if u < P_SHIFT {
        -1
    } else if u > 1.0 - P_SHIFT {
        1
    } else {
        0
    }
}

/// Apply the noise model to an exact depth map.
pub fn kinect(
    exact: &[f32],
    cos_incidence: &[f32],
    k: &Intrinsics,
    depth_range_m: (f64, f64),
    rng: &mut Rng,
) -> Vec<f32> {
    let (w, h) = (k.width as i64, k.height as i64);
    let mut out = vec![0.0f32; exact.len()];
    for v in 0..h {
        for u in 0..w {
            let i = (v * w + u) as usize;
            // Lateral jitter: read the exact depth at a jittered position.
            let su = (u + rounded_jitter(rng)).clamp(0, w - 1);
            let sv = (v + rounded_jitter(rng)).clamp(0, h - 1);
            let j = (sv * w + su) as usize;
            let d = exact[j] as f64;
            let n = rng.normal();
            let drop_roll = rng.uniform();
            if d <= 0.0 {
                continue;
            }
            if drop_roll < grazing_dropout(cos_incidence[j]) {
                continue;
            }
            // Depth edges: the IR pattern is shadowed or smeared there.
            let mut edge = false;
            for (du, dv) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let (nu, nv) = (su + du, sv + dv);
                if nu < 0 || nv < 0 || nu >= w || nv >= h {
                    continue;
                }
                let dn = exact[(nv * w + nu) as usize] as f64;
                if dn <= 0.0 || (dn - d).abs() > 0.05 * d {
                    edge = true;
                    break;
                }
            }
            if edge && drop_roll < 0.85 {
                continue;
            }
            let disparity = DISPARITY_B / d + n * DISPARITY_SIGMA;
            let q = (disparity * SUBPIXEL).round();
            if q <= 0.0 {
                continue;
            }
            let z = DISPARITY_B * SUBPIXEL / q;
            if z >= depth_range_m.0 && z <= depth_range_m.1 {
                out[i] = z as f32;
            }
        }
    }
    out
}

/// Clip exact depth to the sensor range (the `noise: none` path).
pub fn clip_range(exact: &[f32], depth_range_m: (f64, f64)) -> Vec<f32> {
    exact
        .iter()
        .map(|&d| if (d as f64) >= depth_range_m.0 && (d as f64) <= depth_range_m.1 { d } else { 0.0 })
        .collect()
}

/// Sensor noise on colour, approximately N(0, σ²) per channel: each value
/// is a sum of four random bytes (Irwin–Hall), two values per 64-bit draw —
/// a Box–Muller normal per channel would cost more than the shading.
pub fn color_noise(rgb: &mut [u8], sigma: f64, rng: &mut Rng) {
    const MEAN: f32 = 4.0 * 127.5;
    let scale = sigma as f32 / (4.0f32 * (256.0 * 256.0 - 1.0) / 12.0).sqrt();
    for pair in rgb.chunks_mut(2) {
        let r = rng.next_u64();
        for (k, c) in pair.iter_mut().enumerate() {
            let b = (r >> (32 * k)) as u32;
            let sum = (b & 0xFF) + ((b >> 8) & 0xFF) + ((b >> 16) & 0xFF) + (b >> 24);
            let n = (sum as f32 - MEAN) * scale;
            *c = (*c as f32 + n).round().clamp(0.0, 255.0) as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On a slanted plane at 1.8–2.2 m the spread of the simulated error
    /// matches the model's prediction.
    #[test]
    fn spread_matches_prediction_at_two_metres() {
        let k = Intrinsics::PRIMESENSE;
        let n = (k.width * k.height) as usize;
        let exact: Vec<f32> = (0..n).map(|i| 1.8 + 0.4 * (i % 640) as f32 / 640.0).collect();
        let cos = vec![1.0f32; n];
        let noisy = kinect(&exact, &cos, &k, (0.3, 8.0), &mut Rng::new(3));
        let (mut s, mut m) = (0.0, 0usize);
        for i in 0..n {
            if noisy[i] > 0.0 {
                let e = (noisy[i] - exact[i]) as f64 / predicted_sigma_m(exact[i] as f64);
                s += e * e;
                m += 1;
            }
        }
        let ratio = (s / m as f64).sqrt();
        assert!(m > n * 9 / 10 && (ratio - 1.0).abs() < 0.2, "normalised spread {ratio}, valid {m}");
    }
}
