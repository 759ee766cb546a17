//! Procedural solid textures (evaluated at the world point, so no UVs) and
//! view-independent shading. Textures mix value noise at several scales with
//! stripes, tiles and blobs, so difference-of-Gaussians detectors find
//! features at many scales; `Surface::Textureless` keeps only the albedo.

use nalgebra::Vector3;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pattern {
    Plain,
    /// Wood grain along x or y.
    Wood,
    /// Floor tiles with grout.
    Tiles,
    /// Two-colour blobs at several scales (wallpaper, posters, fabric).
    Blobs,
    /// High-contrast poster art: blobs plus stripes.
    Poster,
    /// Fine noise (fabric, foliage).
    Fabric,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    pub base: [f32; 3],
    pub accent: [f32; 3],
    pub pattern: Pattern,
    /// Feature size in metres.
    pub scale: f32,
    /// Offset into noise space, so two materials never look alike.
    pub offset: [f32; 3],
}

#[inline]
fn hash3(x: i32, y: i32, z: i32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8DA6_B343)
        ^ (y as u32).wrapping_mul(0xD816_3841)
        ^ (z as u32).wrapping_mul(0xCB1A_B31F);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h & 0x00FF_FFFF) as f32 / 16_777_215.0
}

#[inline]
fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Trilinear value noise in [0, 1].
#[inline]
pub fn value_noise(p: [f32; 3]) -> f32 {
    let (fx, fy, fz) = (p[0].floor(), p[1].floor(), p[2].floor());
    let (ix, iy, iz) = (fx as i32, fy as i32, fz as i32);
    let (tx, ty, tz) = (smooth(p[0] - fx), smooth(p[1] - fy), smooth(p[2] - fz));
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let c = |dx, dy, dz| hash3(ix + dx, iy + dy, iz + dz);
    let x00 = lerp(c(0, 0, 0), c(1, 0, 0), tx);
    let x10 = lerp(c(0, 1, 0), c(1, 1, 0), tx);
    let x01 = lerp(c(0, 0, 1), c(1, 0, 1), tx);
    let x11 = lerp(c(0, 1, 1), c(1, 1, 1), tx);
    lerp(lerp(x00, x10, ty), lerp(x01, x11, ty), tz)
}

/// Fractal sum of `octaves` noise layers, in [0, 1].
#[inline]
pub fn fbm(p: [f32; 3], octaves: u32) -> f32 {
    let (mut sum, mut amp, mut norm, mut f) = (0.0, 0.5, 0.0, 1.0);
    for o in 0..octaves {
        let q = [p[0] * f + o as f32 * 17.3, p[1] * f - o as f32 * 5.1, p[2] * f + o as f32 * 9.7];
        sum += amp * value_noise(q);
        norm += amp;
        amp *= 0.5;
        f *= 2.03;
    }
    sum / norm
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

fn scale3(a: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

impl Material {
    /// A pattern material whose accent colour clearly differs from the base.
    pub fn contrasting(base: [f32; 3], hue: [f32; 3], pattern: Pattern, scale: f32, offset: [f32; 3]) -> Self {
        let lum = |c: [f32; 3]| 0.3 * c[0] + 0.59 * c[1] + 0.11 * c[2];
        let shift = if lum(base) > 0.5 { -0.45 } else { 0.45 };
        let accent = [
            (0.5 * (base[0] + shift) + 0.5 * hue[0]).clamp(0.02, 0.98),
            (0.5 * (base[1] + shift) + 0.5 * hue[1]).clamp(0.02, 0.98),
            (0.5 * (base[2] + shift) + 0.5 * hue[2]).clamp(0.02, 0.98),
        ];
        Material { base, accent, pattern, scale, offset }
    }

    pub fn plain(base: [f32; 3]) -> Self {
        Material { base, accent: base, pattern: Pattern::Plain, scale: 1.0, offset: [0.0; 3] }
    }

    /// Albedo (linear 0..1) at world point `p`.
    pub fn albedo(&self, p: &Vector3<f64>) -> [f32; 3] {
        let s = 1.0 / self.scale;
        let q = [p.x as f32 * s + self.offset[0], p.y as f32 * s + self.offset[1], p.z as f32 * s + self.offset[2]];
        match self.pattern {
            Pattern::Plain => self.base,
            Pattern::Wood => {
                let n = fbm([q[0] * 0.5, q[1] * 0.5, q[2] * 4.0], 2);
                let ring = ((q[2] * 6.0 + n * 5.0) * std::f32::consts::PI).sin() * 0.5 + 0.5;
                let speck = value_noise([q[0] * 9.0, q[1] * 9.0, q[2] * 9.0]);
                mix(self.base, self.accent, 0.6 * ring + 0.4 * speck)
            }
            Pattern::Tiles => {
                let (u, v) = (q[0], q[1]);
                let (fu, fv) = (u - u.floor(), v - v.floor());
                let grout = fu < 0.04 || fv < 0.04;
                let tile = hash3(u.floor() as i32, v.floor() as i32, 7);
                let n = fbm([q[0] * 4.0, q[1] * 4.0, q[2]], 3);
                if grout {
                    scale3(self.accent, 0.5)
                } else {
                    mix(self.base, self.accent, 0.25 * tile + 0.6 * n)
                }
            }
            Pattern::Blobs => {
                // Sharp-edged blobs at the material scale plus finer spots.
                let n = fbm(q, 3);
                let big = ((n - 0.5) * 14.0).clamp(-1.0, 1.0) * 0.5 + 0.5;
                let fine = value_noise([q[0] * 4.0 + 3.1, q[1] * 4.0 - 1.7, q[2] * 4.0 + 0.3]);
                let spot = ((fine - 0.62) * 12.0).clamp(0.0, 1.0);
                let c = mix(self.base, self.accent, big);
                mix(c, [1.0 - c[0], 1.0 - c[1], 1.0 - c[2]], 0.6 * spot)
            }
            Pattern::Poster => {
                let n = fbm(q, 3);
                let stripes = ((q[0] + q[1] + q[2]) * 2.5 + n * 4.0).sin();
                let t = if n > 0.55 {
                    1.0
                } else if stripes > 0.6 {
                    0.65
                } else {
                    0.0
                };
                let hue = [
                    hash3(q[0].floor() as i32, 1, 2),
                    hash3(2, q[1].floor() as i32, 3),
                    hash3(3, 4, q[2].floor() as i32),
                ];
                mix(mix(self.base, hue, 0.35), self.accent, t)
            }
            Pattern::Fabric => {
                let n = fbm([q[0] * 3.0, q[1] * 3.0, q[2] * 3.0], 2);
                let c = fbm(q, 2);
                mix(self.base, self.accent, 0.5 * n + 0.5 * ((c - 0.5) * 3.0).clamp(-0.5, 0.5) + 0.25)
            }
        }
    }
}

/// sRGB encoding table: linear [0, 1] in 4096 steps → byte (powf per pixel
/// would cost a third of a frame's render time).
fn srgb_table() -> &'static [u8; 4097] {
    static TABLE: std::sync::OnceLock<[u8; 4097]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut t = [0u8; 4097];
        for (i, v) in t.iter_mut().enumerate() {
            *v = ((i as f32 / 4096.0).powf(1.0 / 2.2) * 255.0 + 0.5) as u8;
        }
        t
    })
}

/// View-independent Lambertian shading from a point light plus ambient, in
/// sRGB bytes. The light sits below the ceiling, so the image of a point does
/// not depend on the camera (good for feature matching).
#[inline]
pub fn shade(albedo: [f32; 3], p: &Vector3<f64>, n: &Vector3<f64>, light: &Vector3<f64>) -> [u8; 3] {
    let l = light - p;
    let d2 = l.norm_squared().max(1e-6);
    let ndotl = (n.dot(&l) / d2.sqrt()).max(0.0) as f32;
    let atten = (6.0 / (3.0 + d2 as f32)).min(1.5);
    let k = 0.3 + 0.7 * ndotl * atten;
    let table = srgb_table();
    let to_byte = |c: f32| table[((c * k).clamp(0.0, 1.0) * 4096.0) as usize];
    [to_byte(albedo[0]), to_byte(albedo[1]), to_byte(albedo[2])]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_and_varies() {
        let mut lo = f32::MAX;
        let mut hi = f32::MIN;
        for k in 0..1000 {
            let v = fbm([k as f32 * 0.37, k as f32 * 0.11, 1.5], 3);
            lo = lo.min(v);
            hi = hi.max(v);
        }
        assert!(lo >= 0.0 && hi <= 1.0 && hi - lo > 0.3, "{lo} {hi}");
    }
}
