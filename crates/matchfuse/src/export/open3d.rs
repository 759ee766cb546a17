//! Open3D's pose graph (`open3d.io.read_pose_graph` / `write_pose_graph`
//! JSON): nodes hold node-to-world poses, an edge (source, target) the
//! transformation from source to target coordinates (so that it equals
//! `inv(pose[target]) · pose[source]` when the graph is consistent), its
//! 6×6 information matrix (rotation first, as Open3D orders twists) and
//! whether it is a loop closure (`uncertain`). Matrices are column-major.

use crate::error::{Error, Result};
use crate::geometry::Pose;
use crate::util::atomic::write_bytes;
use nalgebra::{Matrix4, Matrix6, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One edge of a pose graph.
#[derive(Debug, Clone)]
pub struct GraphEdge {
    pub source: usize,
    pub target: usize,
    /// Source coordinates to target coordinates.
    pub target_from_source: Pose,
    /// 6×6, rotation first.
    pub information: Matrix6<f64>,
    /// A loop closure (Open3D's `uncertain`), not odometry.
    pub uncertain: bool,
}

#[derive(Debug, Serialize, Deserialize)]
pub struct PoseGraphJson {
    pub class_name: String,
    pub version_major: u32,
    pub version_minor: u32,
    pub nodes: Vec<NodeJson>,
    pub edges: Vec<EdgeJson>,
}

#[derive(Debug, Serialize, Deserialize)]
pub struct NodeJson {
    pub class_name: String,
    pub version_major: u32,
    pub version_minor: u32,
    pub pose: Vec<f64>,
}

#[derive(Debug, Serialize, Deserialize)]
pub struct EdgeJson {
    pub class_name: String,
    pub version_major: u32,
    pub version_minor: u32,
    pub source_node_id: usize,
    pub target_node_id: usize,
    pub transformation: Vec<f64>,
    pub information: Vec<f64>,
    pub uncertain: bool,
    pub confidence: f64,
}

fn column_major4(m: &Matrix4<f64>) -> Vec<f64> {
    m.as_slice().to_vec()
}

/// A pose from 16 column-major numbers.
pub fn pose_of_column_major(v: &[f64]) -> Result<Pose> {
    if v.len() != 16 {
        return Err(Error::Internal(format!("{} numbers, expected 16", v.len())));
    }
    crate::geometry::pose::pose_from_matrix(&Matrix4::from_column_slice(v))
        .map_err(|e| Error::Internal(format!("pose: {e}")))
}

/// The information matrix of a rigid alignment supported by `points`
/// (target coordinates), in Open3D's order: Σ GᵀG with G = [−[q]× | I].
pub fn information(points: &[Vector3<f64>]) -> Matrix6<f64> {
    // `registration::groundtruth::information` orders translation first; swap the blocks.
    let m = crate::registration::groundtruth::information(points);
    let mut o = Matrix6::zeros();
    for (r, rr) in [3, 4, 5, 0, 1, 2].into_iter().enumerate() {
        for (c, cc) in [3, 4, 5, 0, 1, 2].into_iter().enumerate() {
            o[(r, c)] = m[(rr, cc)];
        }
    }
    o
}

/// Write the graph of `nodes` (node to world) and `edges` to `path`.
pub fn write(path: &Path, nodes: &[Pose], edges: &[GraphEdge]) -> Result<()> {
    let g = PoseGraphJson {
        class_name: "PoseGraph".into(),
        version_major: 1,
        version_minor: 0,
        nodes: nodes
            .iter()
            .map(|p| NodeJson {
                class_name: "PoseGraphNode".into(),
                version_major: 1,
                version_minor: 0,
                pose: column_major4(&p.to_homogeneous()),
            })
            .collect(),
        edges: edges
            .iter()
            .map(|e| EdgeJson {
                class_name: "PoseGraphEdge".into(),
                version_major: 1,
                version_minor: 0,
                source_node_id: e.source,
                target_node_id: e.target,
                transformation: column_major4(&e.target_from_source.to_homogeneous()),
                information: e.information.as_slice().to_vec(),
                uncertain: e.uncertain,
                confidence: 1.0,
            })
            .collect(),
    };
    write_bytes(path, serde_json::to_string_pretty(&g).expect("json").as_bytes())
}
