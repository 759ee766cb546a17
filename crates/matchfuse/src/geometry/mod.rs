//! Geometry core: rigid poses named `tgt_from_src` (COLMAP's convention) and
//! pinhole intrinsics. Depends on nothing else in the crate.

pub mod camera;
pub mod mesh_distance;
pub mod pose;

pub use camera::Intrinsics;
pub use pose::{pose_from_matrix, transform_points, Pose};
