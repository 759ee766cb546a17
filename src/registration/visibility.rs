//! Free-space consistency of an alignment (the visibility test of range-scan
//! registration, Huber & Hebert 2003): a fragment's camera saw empty space
//! between itself and the surface it fused, so a correct alignment puts
//! almost none of the other fragment's surface there, while a wrong one
//! (a floor slid onto a floor, a wall onto a wall) leaves the other
//! fragment's furniture and walls floating in that space.
//!
//! Each fragment keeps a spherical depth map of its surface as seen from its
//! viewpoint (the fragment's first camera, its origin): 1° bins holding the
//! nearest range, then a 3 × 3 minimum so that the gaps between a near
//! surface's points do not show the surface behind it. A point of the
//! other fragment violates free space when it falls in a covered bin more
//! than `FREE_SPACE_MARGIN_M` in front of the range stored there.
//!
//! Cost: O(points) to build (64 800 bins), O(points) per test.

use nalgebra::{Isometry3, Point3, Vector3};
use std::f64::consts::PI;

/// Angular bin of the depth map (radians): 1°, about 1.7 cm at 1 m.
const BIN_RAD: f64 = PI / 180.0;
/// How far in front of the seen surface a point must be to violate free
/// space: well above depth noise and the fragments' 1 cm grid.
pub const FREE_SPACE_MARGIN_M: f64 = 0.1;
/// Points tested per fragment: every `TEST_STRIDE`-th surface point.
const TEST_STRIDE: usize = 8;

/// A spherical depth map of a surface around a viewpoint.
pub struct DepthPanorama {
    viewpoint: Vector3<f64>,
    width: usize,
    height: usize,
    range: Vec<f32>,
}

impl DepthPanorama {
    /// The map of `points` as seen from `viewpoint`.
    pub fn new(points: &[Vector3<f64>], viewpoint: Vector3<f64>) -> Self {
        let width = (2.0 * PI / BIN_RAD).ceil() as usize;
        let height = (PI / BIN_RAD).ceil() as usize;
        let mut nearest = vec![f32::INFINITY; width * height];
        let mut pano = DepthPanorama { viewpoint, width, height, range: Vec::new() };
        for p in points {
            if let Some((bin, r)) = pano.bin(p) {
                nearest[bin] = nearest[bin].min(r as f32);
            }
        }
        // 3 × 3 minimum, wrapping in azimuth.
        let mut range = vec![f32::INFINITY; width * height];
        for v in 0..height {
            for u in 0..width {
                let mut m = f32::INFINITY;
                for vv in v.saturating_sub(1)..(v + 2).min(height) {
                    for du in [width - 1, 0, 1] {
                        m = m.min(nearest[vv * width + (u + du) % width]);
                    }
                }
                range[v * width + u] = m;
            }
        }
        pano.range = range;
        pano
    }

    /// The bin of point `p` and its range from the viewpoint.
    fn bin(&self, p: &Vector3<f64>) -> Option<(usize, f64)> {
        let d = p - self.viewpoint;
        let r = d.norm();
        if r.is_nan() || r <= 1e-6 {
            return None;
        }
        let azimuth = d.y.atan2(d.x) + PI;
        let polar = (d.z / r).clamp(-1.0, 1.0).acos();
        let u = ((azimuth / BIN_RAD) as usize).min(self.width - 1);
        let v = ((polar / BIN_RAD) as usize).min(self.height - 1);
        Some((v * self.width + u, r))
    }

    /// Fraction of `points` (every `TEST_STRIDE`-th, moved by `t` into this
    /// map's frame) more than `FREE_SPACE_MARGIN_M` in front of the seen
    /// surface, among those falling in covered bins (0 when none does).
    pub fn violation(&self, points: &[Vector3<f64>], t: &Isometry3<f64>) -> f64 {
        let (mut covered, mut inside) = (0usize, 0usize);
        for p in points.iter().step_by(TEST_STRIDE) {
            let q = (t * Point3::from(*p)).coords;
            let Some((bin, r)) = self.bin(&q) else { continue };
            let seen = self.range[bin];
            if seen.is_finite() {
                covered += 1;
                if r < seen as f64 - FREE_SPACE_MARGIN_M {
                    inside += 1;
                }
            }
        }
        if covered == 0 {
            0.0
        } else {
            inside as f64 / covered as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    /// A box room around the origin: floor, ceiling and four walls at 1 cm.
    fn room(half: f64) -> Vec<Vector3<f64>> {
        let mut pts = Vec::new();
        let n = (2.0 * half / 0.02) as i32;
        for a in 0..=n {
            for b in 0..=n {
                let (x, y) = (-half + 0.02 * a as f64, -half + 0.02 * b as f64);
                for s in [-half, half] {
                    pts.push(Vector3::new(x, y, s));
                    pts.push(Vector3::new(x, s, y));
                    pts.push(Vector3::new(s, x, y));
                }
            }
        }
        pts
    }

    #[test]
    fn a_correct_alignment_is_free_space_consistent_and_a_shifted_one_is_not() {
        let pts = room(1.5);
        let pano = DepthPanorama::new(&pts, Vector3::zeros());
        // The same surface in place: nothing in front of itself.
        assert!(pano.violation(&pts, &Isometry3::identity()) < 0.001);
        // Slid 0.5 m along x (a floor onto the floor): the far wall comes
        // into the room, in front of what the camera saw.
        let shifted = Isometry3::from_parts(Translation3::new(0.5, 0.0, 0.0), UnitQuaternion::identity());
        let v = pano.violation(&pts, &shifted);
        assert!(v > 0.1, "violation {v}");
        // A surface beyond the seen walls is hidden, not a violation.
        let far: Vec<Vector3<f64>> = pts.iter().map(|p| p * 2.0).collect();
        assert_eq!(pano.violation(&far, &Isometry3::identity()), 0.0);
    }
}
