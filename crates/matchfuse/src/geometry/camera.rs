//! Pinhole intrinsics (fx, fy, cx, cy) with 0-based pixel centres: pixel
//! (u, v) covers [u − ½, u + ½) and its centre projects to (u, v).

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// PrimeSense / Kinect v1 defaults used by Redwood, ICL-NUIM and TUM's ROS default.
    pub const PRIMESENSE: Intrinsics =
        Intrinsics { width: 640, height: 480, fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5 };

    /// Kinect v1 as 7-Scenes calibrates it (585 px): the narrowest frustum
    /// among the sensors of the RGB-D datasets we read (PrimeSense 525,
    /// SUN3D's Xtion 570), so a fragment whose camera is unknown is judged
    /// only where any of them would have looked.
    pub const KINECT_V1: Intrinsics =
        Intrinsics { width: 640, height: 480, fx: 585.0, fy: 585.0, cx: 320.0, cy: 240.0 };

    pub fn from_matrix(width: u32, height: u32, k: &Matrix3<f64>) -> Self {
        Intrinsics { width, height, fx: k[(0, 0)], fy: k[(1, 1)], cx: k[(0, 2)], cy: k[(1, 2)] }
    }

    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// The point at depth `z` (metres along the optical axis) seen at pixel (u, v).
    #[inline]
    pub fn backproject(&self, u: f64, v: f64, z: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)
    }

    /// Pixel coordinates of a camera-frame point (None behind the camera).
    #[inline]
    pub fn project(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        if p.z <= 1e-9 {
            return None;
        }
        Some((self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// Nearest pixel index of a projection, if inside the image.
    #[inline]
    pub fn pixel_index(&self, u: f64, v: f64) -> Option<usize> {
        let (ui, vi) = ((u + 0.5).floor(), (v + 0.5).floor());
        // Written so that NaN (which `as usize` would turn into 0) is outside.
        if !(ui >= 0.0 && vi >= 0.0 && ui < self.width as f64 && vi < self.height as f64) {
            return None;
        }
        Some(vi as usize * self.width as usize + ui as usize)
    }

    pub fn with_size(mut self, width: u32, height: u32) -> Self {
        self.width = width;
        self.height = height;
        self
    }

    /// The camera of the image downsampled 2× (each pixel the mean of a 2×2
    /// block: pixel centres move to (u + ½)/2 − ½).
    pub fn halved(&self) -> Intrinsics {
        Intrinsics {
            width: self.width / 2,
            height: self.height / 2,
            fx: self.fx / 2.0,
            fy: self.fy / 2.0,
            cx: (self.cx + 0.5) / 2.0 - 0.5,
            cy: (self.cy + 0.5) / 2.0 - 0.5,
        }
    }

    pub fn as_array(&self) -> [f64; 4] {
        [self.fx, self.fy, self.cx, self.cy]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_inverts_backproject() {
        let k = Intrinsics::PRIMESENSE;
        let p = k.backproject(100.25, 300.75, 2.5);
        let (u, v) = k.project(&p).unwrap();
        assert!((u - 100.25).abs() < 1e-9 && (v - 300.75).abs() < 1e-9);
        assert_eq!(k.pixel_index(0.49, 0.0), Some(0));
        assert_eq!(k.pixel_index(-0.51, 0.0), None);
        assert_eq!(k.pixel_index(639.4, 479.4), Some(480 * 640 - 1));
        assert_eq!(k.pixel_index(f64::NAN, 0.0), None);
    }
}
