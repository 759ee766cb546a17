//! Exports other tools read: the COLMAP text model, nerfstudio's
//! `transforms.json` and Open3D's pose-graph JSON.
//!
//! Conventions, ours first: poses are `world_from_camera` (camera to world,
//! 4×4), cameras look along +z with y down (OpenCV), pixel centres at
//! integer coordinates (pixel (0, 0)'s centre is (0, 0)).
//!
//! * **COLMAP** (`cameras.txt`, `images.txt`, `points3D.txt`): images hold
//!   world-to-camera poses, quaternion first as `QW QX QY QZ`, then `TX TY
//!   TZ`; pixel (0, 0)'s centre is (0.5, 0.5), so the principal point moves
//!   by half a pixel. One `PINHOLE` camera.
//! * **nerfstudio** (`transforms.json`): `transform_matrix` is camera to
//!   world in the OpenGL convention (y up, looking along −z): ours times
//!   diag(1, −1, −1, 1); intrinsics `fl_x fl_y cx cy w h` with pixel
//!   centres at +0.5 as in COLMAP; `depth_unit_scale_factor` turns the
//!   stored depth values into metres.
//! * **Open3D** (`PoseGraph` JSON, as `open3d.io.read_pose_graph` reads
//!   it): node poses are node to world; an edge (source, target) holds the
//!   transformation taking source coordinates to target coordinates and
//!   the 6×6 information matrix with rotation first; matrices column-major.

pub mod colmap;
pub mod nerfstudio;
pub mod open3d;
pub mod tracks;

use crate::geometry::{Intrinsics, Pose};
use std::path::PathBuf;

/// One exported camera: its image, depth and pose.
#[derive(Debug, Clone)]
pub struct ExportFrame {
    /// The colour image (COLMAP's image name, nerfstudio's `file_path`).
    pub image: PathBuf,
    /// The depth image, when other tools can read its values as depth
    /// (`depth_metres_per_unit`); not for bit-rotated encodings.
    pub depth: Option<PathBuf>,
    /// world_from_camera.
    pub pose: Pose,
}

/// What the COLMAP and nerfstudio exports describe: one camera model, its
/// frames, and the scene's points with colours.
#[derive(Debug, Clone)]
pub struct ExportScene {
    pub intrinsics: Intrinsics,
    /// The folder the images' names are relative to in the COLMAP model
    /// (COLMAP's `--image_path`); the frames' paths are absolute.
    pub image_root: PathBuf,
    pub frames: Vec<ExportFrame>,
    /// Metres per stored depth unit (1/1000 for millimetre PNGs), when
    /// the depth images store plain depth.
    pub depth_metres_per_unit: Option<f64>,
    pub points: Vec<[f32; 3]>,
    /// One per point, or empty.
    pub colours: Vec<[u8; 3]>,
    /// Landmarks seen in the frames (COLMAP's points with tracks).
    pub tracks: Vec<Track>,
}

/// A landmark and where it was seen.
#[derive(Debug, Clone)]
pub struct Track {
    /// World position (metres).
    pub position: [f64; 3],
    /// (index into `ExportScene::frames`, pixel `[u, v]` in our convention: pixel (0, 0)'s centre at (0, 0)).
    pub observations: Vec<(usize, [f64; 2])>,
}

pub use crate::config::pipeline::ExportFormat;
