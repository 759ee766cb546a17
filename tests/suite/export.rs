//! `matchfuse export` read back: the COLMAP images' world-to-camera poses,
//! nerfstudio's OpenGL `transform_matrix` and Open3D's column-major pose
//! graphs give back the run's own poses to 1e-6, with the conventions each
//! tool documents (COLMAP and nerfstudio put pixel (0, 0)'s centre at
//! (0.5, 0.5); an Open3D edge maps source into target coordinates).

use super::common::matchfuse;
use matchfuse::export::{colmap, nerfstudio, open3d};
use matchfuse::geometry::Pose;
use matchfuse::io::trajectory::{log_to_trajectory, read_log};
use std::path::Path;

fn poses(path: &Path) -> Vec<Pose> {
    log_to_trajectory(&read_log(path).unwrap(), path).unwrap()
}

/// Largest difference of two poses' 4×4 matrices.
fn diff(a: &Pose, b: &Pose) -> f64 {
    (a.to_homogeneous() - b.to_homogeneous()).abs().max()
}

/// Export the finished run of `scene` (in `cwd`, results in `out`) and check every format.
pub fn check_exports(cwd: &Path, scene: &str, out: &Path) {
    let o = matchfuse(&["export", scene], cwd);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let ours = poses(&out.join("trajectory.log"));
    let ex = out.join("export");

    // COLMAP: qw-first world-to-camera poses, one PINHOLE camera at +0.5 px.
    let images = colmap::read_images(&ex.join("colmap/images.txt")).unwrap();
    assert_eq!(images.len(), ours.len());
    for ((name, p), q) in images.iter().zip(&ours) {
        assert!(diff(p, q) < 1e-6, "{name}: {}", diff(p, q));
        assert!(!name.starts_with('/'), "image names are relative to the image root: {name}");
    }
    let (qw, t) = colmap::world_to_camera(&ours[0]);
    let centre = ours[0].translation.vector;
    let r = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qw[0], qw[1], qw[2], qw[3]));
    // The camera centre is −Rᵀt.
    assert!((-(r.inverse() * nalgebra::Vector3::from(t)) - centre).norm() < 1e-9);
    let cameras = std::fs::read_to_string(ex.join("colmap/cameras.txt")).unwrap();
    let line = cameras.lines().find(|l| !l.starts_with('#')).unwrap();
    let f: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(&f[..2], &["1", "PINHOLE"], "{line}");
    assert_eq!(f[6].parse::<f64>().unwrap(), 159.5 + 0.5, "cx moves by half a pixel: {line}");
    let points = std::fs::read_to_string(ex.join("colmap/points3D.txt")).unwrap();
    assert!(points.lines().filter(|l| !l.starts_with('#')).count() > 1000);

    // nerfstudio: camera to world in OpenGL axes; the centre is the last column.
    let t: nerfstudio::Transforms =
        serde_json::from_str(&std::fs::read_to_string(ex.join("nerfstudio/transforms.json")).unwrap()).unwrap();
    assert_eq!((t.w, t.h, t.cx, t.cy), (320, 240, 160.0, 120.0));
    assert_eq!(t.depth_unit_scale_factor, Some(0.001));
    assert_eq!(t.frames.len(), ours.len());
    for (f, q) in t.frames.iter().zip(&ours) {
        let m = &f.transform_matrix;
        let c = q.translation.vector;
        assert!((m[0][3] - c.x).abs() + (m[1][3] - c.y).abs() + (m[2][3] - c.z).abs() < 1e-9);
        // OpenGL looks along −z: minus the matrix's third column is our viewing direction (+z).
        let view = q.rotation * nalgebra::Vector3::z();
        assert!((view + nalgebra::Vector3::new(m[0][2], m[1][2], m[2][2])).norm() < 1e-9);
        assert!(diff(&nerfstudio::pose_of(m).unwrap(), q) < 1e-6);
        assert!(Path::new(&f.file_path).is_file() && Path::new(f.depth_file_path.as_ref().unwrap()).is_file());
    }
    assert!(ex.join("nerfstudio").join(&t.ply_file_path).is_file());

    // Open3D: nodes at the optimised fragment poses; odometry edges agree with the nodes.
    let g: open3d::PoseGraphJson =
        serde_json::from_str(&std::fs::read_to_string(ex.join("open3d/pose_graph_fragments.json")).unwrap()).unwrap();
    let nodes = poses(&out.join("fragments_optimised.log"));
    assert_eq!(g.nodes.len(), nodes.len());
    for (n, p) in g.nodes.iter().zip(&nodes) {
        assert!(diff(&open3d::pose_of_column_major(&n.pose).unwrap(), p) < 1e-6);
    }
    assert!(g.edges.iter().any(|e| !e.uncertain) && g.edges.iter().all(|e| e.information.len() == 36));
    for e in &g.edges {
        let t = open3d::pose_of_column_major(&e.transformation).unwrap();
        let implied = nodes[e.target_node_id].inverse() * nodes[e.source_node_id];
        // A consistent graph: the edge and the optimised nodes agree to a few centimetres.
        assert!((t.translation.vector - implied.translation.vector).norm() < 0.05, "edge {e:?}");
    }
    let frames: open3d::PoseGraphJson =
        serde_json::from_str(&std::fs::read_to_string(ex.join("open3d/pose_graph_frames.json")).unwrap()).unwrap();
    assert_eq!(frames.nodes.len(), ours.len());
    for e in &frames.edges {
        let t = open3d::pose_of_column_major(&e.transformation).unwrap();
        let implied = ours[e.target_node_id].inverse() * ours[e.source_node_id];
        assert!(diff(&t, &implied) < 1e-6);
    }
}

/// The Python with pycolmap and Open3D (`.ci/run` makes `target/venv-exports`).
fn reader_python() -> Option<std::path::PathBuf> {
    let p = std::env::var_os("MATCHFUSE_EXPORT_PYTHON")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| super::common::repo("target/venv-exports/bin/python"));
    let ok = std::process::Command::new(&p)
        .args(["-c", "import pycolmap, open3d, numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    ok.then_some(p)
}

#[test]
fn the_exports_open_in_pycolmap_and_open3d_with_our_poses() {
    let Some(python) = reader_python() else {
        panic!("no Python with pycolmap and open3d (.ci/run installs them into target/venv-exports, or set MATCHFUSE_EXPORT_PYTHON): the exports were not read by those tools, so this test is not passed");
    };
    let tmp = tempfile::tempdir().unwrap();
    let scene = "name: ex\nsource:\n  synthetic:\n    seed: 31\n    frames: 24\n    camera: {width: 160, height: 120, fx: 131.25, fy: 131.25, cx: 79.5, cy: 59.5}\noutput: out\noverrides:\n  fragment: {frames: 8}\n  export: {formats: [colmap, nerfstudio, open3d]}\n";
    std::fs::write(tmp.path().join("s.yaml"), scene).unwrap();
    let o = matchfuse(&["run", "s.yaml"], tmp.path());
    assert_eq!(o.code, 0, "{}", o.stderr);
    let out = std::process::Command::new(python)
        .arg(super::common::repo("tools/check_exports.py"))
        .arg(tmp.path().join("out"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        text.contains("pycolmap") && text.contains("read_pose_graph") && text.contains("all poses within 1e-6"),
        "{text}"
    );
}
