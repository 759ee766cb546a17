//! nerfstudio's `transforms.json` (its `nerfstudio-data` parser): shared
//! intrinsics, one entry per frame with the image, its depth and the
//! camera-to-world `transform_matrix` in the OpenGL convention, the depth
//! scale, and the scene's points as `ply_file_path` (a binary PLY beside it).

use super::ExportScene;
use crate::error::{Error, Result};
use crate::geometry::Pose;
use crate::io::ply::{write_mesh, Mesh, PlyFormat};
use crate::util::atomic::{write_bytes, write_file};
use nalgebra::Matrix4;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The file's fields (the part of nerfstudio's format written here).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Transforms {
    pub camera_model: String,
    pub fl_x: f64,
    pub fl_y: f64,
    pub cx: f64,
    pub cy: f64,
    pub w: u32,
    pub h: u32,
    /// Metres per stored depth unit (absent when the depth files cannot be read as plain depth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_unit_scale_factor: Option<f64>,
    pub ply_file_path: String,
    pub frames: Vec<TransformFrame>,
}

/// One frame.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TransformFrame {
    pub file_path: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_file_path: Option<String>,
    /// Camera to world, OpenGL axes (x right, y up, looking along −z), rows.
    pub transform_matrix: [[f64; 4]; 4],
}

/// OpenCV camera axes to OpenGL's: y and z flipped.
fn flip() -> Matrix4<f64> {
    Matrix4::from_diagonal(&nalgebra::Vector4::new(1.0, -1.0, -1.0, 1.0))
}

/// nerfstudio's `transform_matrix` of a world_from_camera pose.
pub fn transform_matrix(world_from_camera: &Pose) -> [[f64; 4]; 4] {
    let m = world_from_camera.to_homogeneous() * flip();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// world_from_camera (OpenCV axes) of a `transform_matrix`.
pub fn pose_of(transform_matrix: &[[f64; 4]; 4]) -> Result<Pose> {
    let m = Matrix4::from_fn(|r, c| transform_matrix[r][c]) * flip();
    crate::geometry::pose::pose_from_matrix(&m).map_err(|e| Error::Internal(format!("transform_matrix: {e}")))
}

/// Write `transforms.json` and `points.ply` into `dir`.
pub fn write(dir: &Path, scene: &ExportScene) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let k = &scene.intrinsics;
    let ply = dir.join("points.ply");
    let cloud = Mesh { vertices: scene.points.clone(), colors: scene.colours.clone(), ..Default::default() };
    write_file(&ply, |w| write_mesh(w, &cloud, PlyFormat::BinaryLittleEndian).map_err(|e| Error::io(&ply, e)))?;
    let t = Transforms {
        camera_model: "OPENCV".into(),
        fl_x: k.fx,
        fl_y: k.fy,
        // nerfstudio puts pixel (0, 0)'s centre at (0.5, 0.5).
        cx: k.cx + 0.5,
        cy: k.cy + 0.5,
        w: k.width,
        h: k.height,
        depth_unit_scale_factor: scene.depth_metres_per_unit,
        ply_file_path: "points.ply".into(),
        frames: scene
            .frames
            .iter()
            .map(|f| TransformFrame {
                file_path: f.image.display().to_string(),
                depth_file_path: f.depth.as_ref().map(|d| d.display().to_string()),
                transform_matrix: transform_matrix(&f.pose),
            })
            .collect(),
    };
    write_bytes(&dir.join("transforms.json"), serde_json::to_string_pretty(&t).expect("json").as_bytes())
}
