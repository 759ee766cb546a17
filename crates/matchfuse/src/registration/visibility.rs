//! Free-space consistency of an alignment (the visibility test of range-scan
//! registration, Huber & Hebert 2003): a fragment's cameras saw empty space
//! between themselves and the surface they fused, so a correct alignment
//! puts almost none of the other fragment's surface there, while a wrong
//! one (a floor slid onto a floor, a wall onto a wall) leaves the other
//! fragment's furniture and walls floating in that space.
//!
//! A fragment keeps a depth map per camera of its trajectory (every
//! `CAMERA_STRIDE`-th frame and the last, from `fragment_K.log`; only the
//! first camera, its origin, when that is all there is), through the
//! fragment's real intrinsics (`camera.txt`) at 1/8 resolution: each fused
//! surface point is splatted as a disc of the cloud's point spacing, the
//! bins holding the nearest depth, so that the gaps between a near
//! surface's points (a 2.5 cm benchmark cloud seen from 0.5 m) do not show
//! the surface behind it. A point of the other fragment violates free space
//! when, in some camera's frustum, it lies in front of the depth `d` stored
//! there by more than the margin
//!
//! ```text
//! margin(d) = pose_m + pose_per_m · d + sigmas · σ(d),   σ(d) = a + b·(d − z0)²
//! ```
//!
//! the axial noise of a structured-light sensor (Nguyen et al. 2012, Kinect:
//! a = 1.2 mm, b = 1.9 mm/m², z0 = 0.4 m) plus the pose error a correct
//! registration still has after ICP (a translation, and a rotation whose
//! displacement grows with the distance). Inside a camera's frustum and
//! beyond the sensor's minimum range, whatever lies in front of the nearest
//! fused surface that camera would have seen itself; outside it, or nearer
//! than the sensor can measure, nobody may have looked. A share is only
//! judged over enough covered points (`MIN_COVERED`): a handful of points in
//! a frustum corner says nothing.
//!
//! Cost: O(cameras · points · splat²) to build, O(cameras · points) per test.

use crate::geometry::pose::Pose;
use crate::geometry::Intrinsics;
use nalgebra::{Isometry3, Point3, Vector3};

/// Points tested per fragment: every `TEST_STRIDE`-th surface point.
const TEST_STRIDE: usize = 8;
/// Cameras kept per fragment: every `CAMERA_STRIDE`-th frame, and the last.
pub const CAMERA_STRIDE: usize = 10;
/// Depth-map bins are blocks of 2^`BIN_HALVINGS` pixels a side (8 × 8: 80 × 60
/// bins at 640 × 480, about 0.8° each).
const BIN_HALVINGS: usize = 3;
/// Largest splat radius in bins (a point closer than this would cover more).
const MAX_SPLAT_BINS: i64 = 6;

/// Tested points that must lie in some camera's covered frustum before a
/// share is judged.
pub const MIN_COVERED: usize = 50;

/// The free-space margin: the sensor's axial depth noise plus a pose allowance.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FreeSpaceMargin {
    /// Pose error a correct registration keeps after ICP (metres, at any depth).
    pub pose_m: f64,
    /// Its part that grows with depth (metres per metre: a rotation error).
    pub pose_per_m: f64,
    /// Nearer than this the sensor measures nothing (metres).
    pub min_range_m: f64,
    /// How many standard deviations of depth noise.
    pub sigmas: f64,
    /// Axial noise σ(z) = a + b·(z − z0)² (metres).
    pub noise_a_m: f64,
    pub noise_b_per_m: f64,
    pub noise_z0_m: f64,
}

impl FreeSpaceMargin {
    /// Kinect v1 / PrimeSense structured light (Nguyen et al. 2012).
    pub const STRUCTURED_LIGHT: FreeSpaceMargin = FreeSpaceMargin {
        pose_m: 0.05,
        pose_per_m: 0.03,
        min_range_m: 0.5,
        sigmas: 3.0,
        noise_a_m: 0.0012,
        noise_b_per_m: 0.0019,
        noise_z0_m: 0.4,
    };

    /// The margin in front of a surface seen at depth `d`.
    pub fn at(&self, d: f64) -> f64 {
        let dz = d - self.noise_z0_m;
        self.pose_m + self.pose_per_m * d + self.sigmas * (self.noise_a_m + self.noise_b_per_m * dz * dz)
    }
}

/// Tested points of one fragment against the other's cameras.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FreeSpaceCount {
    /// Inside some camera's frustum, beyond its minimum range, in front of a seen bin.
    pub covered: usize,
    /// Of those, more than the margin in front of what some camera saw.
    pub violating: usize,
}

impl FreeSpaceCount {
    /// `violating / covered`, or 0 when fewer than `MIN_COVERED` points are covered.
    pub fn share(&self) -> f64 {
        if self.covered < MIN_COVERED {
            0.0
        } else {
            self.violating as f64 / self.covered as f64
        }
    }
}

/// One camera's depth map of the fused surface.
struct DepthView {
    camera_from_fragment: Isometry3<f64>,
    depth: Vec<f32>,
}

/// Bin and depth of camera-frame point `c`; None outside the frustum.
fn project(k: &Intrinsics, c: &Point3<f64>) -> Option<(f64, f64, f64)> {
    // `partial_cmp` refuses NaN as well as points behind the camera.
    if c.z.partial_cmp(&1e-3) != Some(std::cmp::Ordering::Greater) {
        return None;
    }
    let (u, v) = k.project(&c.coords)?;
    Some((u, v, c.z))
}

impl DepthView {
    fn new(points: &[Vector3<f64>], spacing_m: f64, fragment_from_camera: &Pose, k: &Intrinsics) -> Self {
        let camera_from_fragment = fragment_from_camera.inverse();
        let (w, h) = (k.width as i64, k.height as i64);
        let mut depth = vec![f32::INFINITY; (w * h) as usize];
        for p in points {
            let Some((u, v, z)) = project(k, &(camera_from_fragment * Point3::from(*p))) else { continue };
            // The point stands for a disc of the cloud's spacing: its radius in bins.
            let r = ((spacing_m * k.fx / z).ceil() as i64).clamp(1, MAX_SPLAT_BINS);
            let (ui, vi) = ((u + 0.5).floor() as i64, (v + 0.5).floor() as i64);
            if ui < -r || vi < -r || ui >= w + r || vi >= h + r {
                continue;
            }
            for vv in (vi - r).max(0)..(vi + r + 1).min(h) {
                for uu in (ui - r).max(0)..(ui + r + 1).min(w) {
                    let d = &mut depth[(vv * w + uu) as usize];
                    *d = d.min(z as f32);
                }
            }
        }
        DepthView { camera_from_fragment, depth }
    }
}

/// The depth maps of a fragment's cameras.
pub struct FreeSpace {
    views: Vec<DepthView>,
    bins: Intrinsics,
}

impl FreeSpace {
    /// The maps of `points` (fragment coordinates, about `spacing_m` apart)
    /// as seen by `cameras` (fragment-from-camera poses, the fragment's
    /// trajectory; empty: the origin alone) through `intrinsics`. Every
    /// `CAMERA_STRIDE`-th camera and the last are kept.
    pub fn new(points: &[Vector3<f64>], spacing_m: f64, cameras: &[Pose], intrinsics: &Intrinsics) -> Self {
        let origin = [Pose::identity()];
        let cams: &[Pose] = if cameras.is_empty() { &origin } else { cameras };
        let mut keep: Vec<&Pose> = cams.iter().step_by(CAMERA_STRIDE).collect();
        if !(cams.len() - 1).is_multiple_of(CAMERA_STRIDE) {
            keep.push(&cams[cams.len() - 1]);
        }
        let bins = (0..BIN_HALVINGS).fold(*intrinsics, |k, _| k.halved());
        FreeSpace { views: keep.into_iter().map(|c| DepthView::new(points, spacing_m, c, &bins)).collect(), bins }
    }

    /// Cameras kept.
    pub fn cameras(&self) -> usize {
        self.views.len()
    }

    /// Of `points` (every `TEST_STRIDE`-th, moved by `t` into this
    /// fragment's frame): those inside some camera's covered frustum, and
    /// those more than `margin` in front of the surface some camera saw.
    pub fn violation(&self, points: &[Vector3<f64>], t: &Isometry3<f64>, margin: &FreeSpaceMargin) -> FreeSpaceCount {
        let (mut covered, mut inside) = (0usize, 0usize);
        // Each camera's transform composed with `t` once, not per point.
        let to_camera: Vec<Isometry3<f64>> = self.views.iter().map(|view| view.camera_from_fragment * t).collect();
        for p in points.iter().step_by(TEST_STRIDE) {
            let p = Point3::from(*p);
            let (mut seen, mut free) = (false, false);
            for (view, m) in self.views.iter().zip(&to_camera) {
                let Some((u, v, z)) = project(&self.bins, &(m * p)) else { continue };
                if z < margin.min_range_m {
                    continue;
                }
                let Some(bin) = self.bins.pixel_index(u, v) else { continue };
                let d = view.depth[bin] as f64;
                if d.is_finite() {
                    seen = true;
                    if z < d - margin.at(d) {
                        free = true;
                        break;
                    }
                }
            }
            covered += seen as usize;
            inside += free as usize;
        }
        FreeSpaceCount { covered, violating: inside }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    const M: FreeSpaceMargin = FreeSpaceMargin::STRUCTURED_LIGHT;

    /// A box room around the origin: floor, ceiling and four walls at 1 cm.
    fn room(half: f64) -> Vec<Vector3<f64>> {
        let mut pts = Vec::new();
        let n = (2.0 * half / 0.02) as i32;
        // Wall by wall, so that every wall has points in the tested stride.
        for face in 0..6 {
            let s = if face % 2 == 0 { -half } else { half };
            for a in 0..=n {
                for b in 0..=n {
                    let (x, y) = (-half + 0.02 * a as f64, -half + 0.02 * b as f64);
                    pts.push(match face / 2 {
                        0 => Vector3::new(x, y, s),
                        1 => Vector3::new(x, s, y),
                        _ => Vector3::new(s, x, y),
                    });
                }
            }
        }
        pts
    }

    #[test]
    fn a_correct_alignment_is_free_space_consistent_and_a_shifted_one_is_not() {
        let pts = room(1.5);
        let pano = FreeSpace::new(&pts, 0.02, &[], &Intrinsics::PRIMESENSE);
        // The same surface in place: nothing in front of itself.
        assert!(pano.violation(&pts, &Isometry3::identity(), &M).share() < 0.001);
        // Slid 0.5 m towards the camera (a wall onto the wall): the far
        // wall comes into the room, in front of what the camera saw.
        let shifted = Isometry3::from_parts(Translation3::new(0.0, 0.0, -0.5), UnitQuaternion::identity());
        let v = pano.violation(&pts, &shifted, &M).share();
        assert!(v > 0.1, "violation {v}");
        // A surface beyond the seen walls is hidden, not a violation.
        let far: Vec<Vector3<f64>> = pts.iter().map(|p| p * 2.0).collect();
        assert_eq!(pano.violation(&far, &Isometry3::identity(), &M).violating, 0);
    }

    #[test]
    fn only_the_cameras_frusta_count() {
        // The x = ±1.5 walls and the back wall (z = -1.5) moved 0.5 m
        // inwards: the origin's camera, looking along +z, never saw that
        // space, so they are no violation for it.
        let pts = room(1.5);
        let side: Vec<Vector3<f64>> = pts.iter().filter(|p| p.x.abs() > 1.49 || p.z < -1.49).copied().collect();
        let inwards: Vec<Vector3<f64>> =
            side.iter().map(|p| Vector3::new(p.x * 0.66, p.y, if p.z < 0.0 { p.z * 0.66 } else { p.z })).collect();
        let origin = FreeSpace::new(&pts, 0.02, &[], &Intrinsics::PRIMESENSE);
        assert_eq!(origin.cameras(), 1);
        assert_eq!(origin.violation(&inwards, &Isometry3::identity(), &M).violating, 0);
        // A trajectory that also turns to look along +x (camera z = world
        // x, camera y = world y): that camera saw the x = 1.5 wall, so the
        // same wall moved inwards is in its free space.
        let turn = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        let mut cams = vec![Pose::identity(); 2 * CAMERA_STRIDE];
        cams[2 * CAMERA_STRIDE - 1] = Isometry3::from_parts(Translation3::identity(), turn);
        let both = FreeSpace::new(&pts, 0.02, &cams, &Intrinsics::PRIMESENSE);
        assert_eq!(both.cameras(), 3);
        let v = both.violation(&inwards, &Isometry3::identity(), &M).share();
        assert!(v > 0.1, "violation {v}");
        // The room itself stays consistent with every camera.
        assert!(both.violation(&pts, &Isometry3::identity(), &M).share() < 0.001);
    }
}
