//! Free-space consistency of an alignment (the visibility test of range-scan
//! registration, Huber & Hebert 2003): a fragment's cameras saw empty space
//! between themselves and the surface they fused, so a correct alignment
//! puts almost none of the other fragment's surface there, while a wrong
//! one (a floor slid onto a floor, a wall onto a wall) leaves the other
//! fragment's furniture and walls floating in that space.
//!
//! A fragment keeps a depth map per camera of its trajectory (every
//! `CAMERA_STRIDE`-th frame and the last, from `fragment_K.log`; only the
//! first camera, its origin, when that is all there is): the fused surface
//! projected into the camera, 8 px bins holding the nearest depth, then a
//! 3 × 3 minimum so that the gaps between a near surface's points do not
//! show the surface behind it. A point of the other fragment violates free
//! space when, in some camera's frustum, it lies more than
//! `FREE_SPACE_MARGIN_M` in front of the depth stored there. Inside a
//! camera's frustum, whatever lies in front of the nearest fused surface
//! that camera would have seen itself; outside it, nobody may have looked.
//! (One spherical map around the origin, the first version, counted the
//! whole fragment as seen from there and rejected correct alignments:
//! test-02 4↔10 and test-03 6↔11 at 1.6–1.8 %.)
//!
//! Cost: O(cameras · points) to build and per test.

use crate::geometry::pose::Pose;
use crate::geometry::Intrinsics;
use crate::tracking::pyramid::half_intrinsics;
use nalgebra::{Isometry3, Point3, Vector3};

/// How far in front of the seen surface a point must be to violate free
/// space: well above depth noise and the fragments' 1 cm grid.
pub const FREE_SPACE_MARGIN_M: f64 = 0.1;
/// Points tested per fragment: every `TEST_STRIDE`-th surface point.
const TEST_STRIDE: usize = 8;
/// Cameras kept per fragment: every `CAMERA_STRIDE`-th frame, and the last.
pub const CAMERA_STRIDE: usize = 10;
/// The assumed camera, `Intrinsics::PRIMESENSE` (525 px focal length at
/// 640 × 480: Kinect, PrimeSense, our synthetic camera; SUN3D's and TUM's
/// are within a few pixels), looking along +z, x right, y down. A wider
/// camera is tested only inside this frustum, which is sound; a much
/// narrower one would count space it never saw. The depth map's bins are
/// its 8 × 8 pixel blocks (three halvings: 80 × 60 bins of about 0.9°,
/// 1.5 cm at 1 m).
fn bins() -> Intrinsics {
    half_intrinsics(&half_intrinsics(&half_intrinsics(&Intrinsics::PRIMESENSE)))
}

/// One camera's depth map of the fused surface.
struct DepthView {
    camera_from_fragment: Isometry3<f64>,
    depth: Vec<f32>,
}

impl DepthView {
    /// Bin and depth of camera-frame point `c`; None outside the frustum.
    fn project(k: &Intrinsics, c: &Point3<f64>) -> Option<(usize, f64)> {
        // `partial_cmp` refuses NaN as well as points behind the camera.
        if c.z.partial_cmp(&1e-3) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        let (u, v) = k.project(&c.coords)?;
        Some((k.pixel_index(u, v)?, c.z))
    }

    fn new(points: &[Vector3<f64>], fragment_from_camera: &Pose, k: &Intrinsics) -> Self {
        let camera_from_fragment = fragment_from_camera.inverse();
        let mut nearest = vec![f32::INFINITY; (k.width * k.height) as usize];
        for p in points {
            if let Some((bin, z)) = Self::project(k, &(camera_from_fragment * Point3::from(*p))) {
                nearest[bin] = nearest[bin].min(z as f32);
            }
        }
        // 3 × 3 minimum.
        let (w, h) = (k.width as usize, k.height as usize);
        let mut depth = vec![f32::INFINITY; w * h];
        for v in 0..h {
            for u in 0..w {
                let mut m = f32::INFINITY;
                for vv in v.saturating_sub(1)..(v + 2).min(h) {
                    for uu in u.saturating_sub(1)..(u + 2).min(w) {
                        m = m.min(nearest[vv * w + uu]);
                    }
                }
                depth[v * w + u] = m;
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
    /// The maps of `points` (fragment coordinates) as seen by `cameras`
    /// (fragment-from-camera poses, the fragment's trajectory; empty: the
    /// origin alone). Every `CAMERA_STRIDE`-th camera and the last are kept.
    pub fn new(points: &[Vector3<f64>], cameras: &[Pose]) -> Self {
        let origin = [Pose::identity()];
        let cams: &[Pose] = if cameras.is_empty() { &origin } else { cameras };
        let mut keep: Vec<&Pose> = cams.iter().step_by(CAMERA_STRIDE).collect();
        if !(cams.len() - 1).is_multiple_of(CAMERA_STRIDE) {
            keep.push(&cams[cams.len() - 1]);
        }
        let bins = bins();
        FreeSpace { views: keep.into_iter().map(|c| DepthView::new(points, c, &bins)).collect(), bins }
    }

    /// Cameras kept.
    pub fn cameras(&self) -> usize {
        self.views.len()
    }

    /// Fraction of `points` (every `TEST_STRIDE`-th, moved by `t` into this
    /// fragment's frame) more than `FREE_SPACE_MARGIN_M` in front of the
    /// surface some camera saw, among those inside some camera's covered
    /// frustum (0 when none is).
    pub fn violation(&self, points: &[Vector3<f64>], t: &Isometry3<f64>) -> f64 {
        let (mut covered, mut inside) = (0usize, 0usize);
        // Each camera's transform composed with `t` once, not per point.
        let to_camera: Vec<Isometry3<f64>> = self.views.iter().map(|view| view.camera_from_fragment * t).collect();
        for p in points.iter().step_by(TEST_STRIDE) {
            let p = Point3::from(*p);
            let (mut seen, mut free) = (false, false);
            for (view, m) in self.views.iter().zip(&to_camera) {
                let Some((bin, z)) = DepthView::project(&self.bins, &(m * p)) else { continue };
                let d = view.depth[bin];
                if d.is_finite() {
                    seen = true;
                    if z < d as f64 - FREE_SPACE_MARGIN_M {
                        free = true;
                        break;
                    }
                }
            }
            covered += seen as usize;
            inside += free as usize;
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
        let pano = FreeSpace::new(&pts, &[]);
        // The same surface in place: nothing in front of itself.
        assert!(pano.violation(&pts, &Isometry3::identity()) < 0.001);
        // Slid 0.5 m towards the camera (a wall onto the wall): the far
        // wall comes into the room, in front of what the camera saw.
        let shifted = Isometry3::from_parts(Translation3::new(0.0, 0.0, -0.5), UnitQuaternion::identity());
        let v = pano.violation(&pts, &shifted);
        assert!(v > 0.1, "violation {v}");
        // A surface beyond the seen walls is hidden, not a violation.
        let far: Vec<Vector3<f64>> = pts.iter().map(|p| p * 2.0).collect();
        assert_eq!(pano.violation(&far, &Isometry3::identity()), 0.0);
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
        let origin = FreeSpace::new(&pts, &[]);
        assert_eq!(origin.cameras(), 1);
        assert_eq!(origin.violation(&inwards, &Isometry3::identity()), 0.0);
        // A trajectory that also turns to look along +x (camera z = world
        // x, camera y = world y): that camera saw the x = 1.5 wall, so the
        // same wall moved inwards is in its free space.
        let turn = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        let mut cams = vec![Pose::identity(); 2 * CAMERA_STRIDE];
        cams[2 * CAMERA_STRIDE - 1] = Isometry3::from_parts(Translation3::identity(), turn);
        let both = FreeSpace::new(&pts, &cams);
        assert_eq!(both.cameras(), 3);
        let v = both.violation(&inwards, &Isometry3::identity());
        assert!(v > 0.1, "violation {v}");
        // The room itself stays consistent with every camera.
        assert!(both.violation(&pts, &Isometry3::identity()) < 0.001);
    }
}
