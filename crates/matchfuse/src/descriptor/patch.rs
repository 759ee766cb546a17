//! How a cloud becomes the network's 30³ TDF patches: the input density,
//! the TDF voxel and the patch orientation, recorded in the weights file
//! beside the weights so that a model is always fed the patches it was
//! trained on.
//!
//! **One input density.** The same model serves dense fragments (our own,
//! ~6 mm between points) and the 3DMatch benchmark's 2.5 cm voxel
//! downsamples. A TDF sees a 6 mm surface as a continuous sheet and a
//! 2.5 cm one as dots, so with `density_m > 0` every cloud is first
//! voxel-downsampled to that spacing (one centroid per occupied voxel, the
//! benchmark's own rule): a dense fragment and its downsample then give the
//! same patches up to the grid's phase (test
//! `dense_and_downsampled_fragments_give_matching_descriptors`). It also
//! bounds the cost of a patch on dense input: the window holds the same
//! ~10³ points whatever the sensor's resolution.

use super::lrf::{FrameIndex, PatchFrame};
use super::tdf::{Occupancy, PatchScratch};
use crate::descriptor::handcrafted::voxel_downsample;
use crate::util::rng::Rng;
use nalgebra::{Rotation3, Vector3};

/// The patch construction of a model.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatchSpec {
    /// TDF voxel (metres); the patch spans 30 voxels.
    pub voxel_m: f64,
    /// Voxel-downsample clouds to this spacing first (metres; 0 = as given).
    #[serde(default)]
    pub density_m: f64,
}

impl Default for PatchSpec {
    /// The 3DMatch paper's: 1 cm voxels, clouds as given.
    fn default() -> Self {
        PatchSpec { voxel_m: 0.01, density_m: 0.0 }
    }
}

impl PatchSpec {
    /// The side of a patch (metres).
    pub fn extent_m(&self) -> f64 {
        self.voxel_m * super::tdf::PATCH as f64
    }

    /// `cloud` at the model's input density (finite points only).
    pub fn normalise(&self, cloud: &[[f32; 3]]) -> Vec<[f32; 3]> {
        let finite = cloud.iter().filter(|p| p.iter().all(|v| v.is_finite())).copied();
        if self.density_m <= 0.0 {
            return finite.collect();
        }
        let finite: Vec<[f32; 3]> = finite.collect();
        voxel_downsample(&finite, self.density_m).iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect()
    }
}

/// A cloud prepared for patches in one orientation.
pub enum PatchSource {
    /// Axis-aligned patches from an occupancy grid (the paper's).
    Camera(Occupancy),
    /// Patches in each keypoint's local reference frame.
    Local(FrameIndex),
}

impl PatchSource {
    /// Prepare `cloud` (fragment coordinates, its camera at the origin).
    /// Cost: the downsample and one grid or k-d tree, O(points).
    pub fn new(cloud: &[[f32; 3]], spec: &PatchSpec, frame: PatchFrame) -> Self {
        let pts = spec.normalise(cloud);
        match frame {
            PatchFrame::Camera => PatchSource::Camera(Occupancy::from_points(&pts, spec.voxel_m)),
            PatchFrame::Local => PatchSource::Local(FrameIndex::new(&pts, spec.voxel_m)),
        }
    }

    /// The patch at `center`. `augment` (training only) turns it: a
    /// camera-aligned patch by any angle about the camera's vertical axis;
    /// a local-frame patch about its normal, by at most `augment.1` radians
    /// where the frame is upright and by any angle elsewhere.
    pub fn patch(
        &self,
        center: &Vector3<f64>,
        augment: Option<(&mut Rng, f64)>,
        s: &mut PatchScratch,
        out: &mut [f32],
    ) {
        match (self, augment) {
            (PatchSource::Camera(occ), None) => occ.patch(center, s, out),
            (PatchSource::Camera(occ), Some((rng, _))) => {
                let yaw = Rotation3::from_axis_angle(&Vector3::y_axis(), rng.range(0.0, std::f64::consts::TAU));
                occ.patch_rotated(center, &yaw, s, out)
            }
            (PatchSource::Local(idx), spin) => idx.local_patch(center, spin, s, out),
        }
    }
}
