//! Each dataset layout, on real sample frames or files written here.

use super::common::{copy_dir, data};
use matchfuse::datasets::{Dataset, Layout};
use matchfuse::geometry::{Intrinsics, Pose};
use matchfuse::io::images::{encode_png_u16, read_depth_raw};
use nalgebra::Vector3;

fn median(mut v: Vec<f32>) -> f32 {
    v.retain(|&d| d > 0.0);
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

#[test]
fn threedmatch_sequences_in_subfolders() {
    let ds = Dataset::open(&data("sun3d-2frag"), None, None).unwrap();
    assert_eq!(ds.layout, Layout::ThreeDMatch);
    assert_eq!(ds.len(), 2);
    assert_eq!(ds.sequences, vec!["fragment-2-rgbd-frames"]);
    assert!((ds.intrinsics.fx - 570.342205).abs() < 1e-9 && ds.intrinsics.cx == 320.0);
    assert_eq!((ds.intrinsics.width, ds.intrinsics.height), (640, 480));
    assert!(ds.has_poses());
    let f = ds.read_frame(0).unwrap();
    assert_eq!(f.color.len(), 640 * 480 * 3);
    // fragment-2 median depth is about 2.3 m (sample README).
    let m = median(f.depth_m.clone());
    assert!((1.8..2.8).contains(&m), "median {m}");
    assert!(f.world_from_camera.is_some());
}

#[test]
fn threedmatch_flat_with_realsense_intrinsics() {
    let ds = Dataset::open(&data("realsense-tote-50"), None, None).unwrap();
    assert_eq!(ds.layout, Layout::ThreeDMatch);
    assert_eq!(ds.len(), 2);
    assert!((ds.intrinsics.fx - 615.1951904296875).abs() < 1e-9);
    let f = ds.read_frame(0).unwrap();
    assert_eq!(f.name, "frame-000015");
    // Pose of the first frame is the identity.
    assert!((f.world_from_camera.unwrap().to_homogeneous() - Pose::identity().to_homogeneous()).abs().max() < 1e-6);
    let m = median(f.depth_m);
    assert!((0.3..0.55).contains(&m), "median {m}");
}

#[test]
fn threedmatch_raw_7scenes_65535_is_invalid() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq-01");
    std::fs::create_dir_all(&seq).unwrap();
    std::fs::write(tmp.path().join("camera-intrinsics.txt"), "585 0 320\n0 585 240\n0 0 1\n").unwrap();
    let depth: Vec<u16> = vec![65535, 0, 1500, 2000];
    std::fs::write(seq.join("frame-000000.depth.png"), encode_png_u16(2, 2, &depth).unwrap()).unwrap();
    let ds = Dataset::open(tmp.path(), None, None).unwrap();
    let f = ds.read_frame(0).unwrap();
    assert_eq!(f.depth_m, vec![0.0, 0.0, 1.5, 2.0]);
    assert!(f.color.is_empty() && f.world_from_camera.is_none() && !ds.has_poses());
}

#[test]
fn apc_cam_info_and_rotated_tenth_millimetres() {
    let ds = Dataset::open(&data("apc-shelf"), None, None).unwrap();
    assert_eq!(ds.layout, Layout::Apc);
    assert_eq!(ds.len(), 1);
    assert!((ds.intrinsics.fx - 615.195190).abs() < 1e-6 && (ds.intrinsics.cy - 247.519196).abs() < 1e-6);
    let f = ds.read_frame(0).unwrap();
    let p = f.world_from_camera.unwrap();
    assert!((p.translation.vector - Vector3::new(1.17166368, -0.163230649, 1.15679915)).norm() < 1e-6);
    // Decoded range ~0.3–1.5 m, median ~0.55 m (sample README).
    let m = median(f.depth_m.clone());
    assert!((0.4..0.7).contains(&m), "median {m}");
}

#[test]
fn tum_pairs_layout() {
    let ds = Dataset::open(&data("tum-fr1-pairs"), None, None).unwrap();
    assert_eq!(ds.layout, Layout::TumPairs);
    assert_eq!(ds.len(), 2);
    assert_eq!(ds.natural_pairs, Some(vec![(0, 1)]));
    assert_eq!(ds.intrinsics.fx, 525.0);
    let f = ds.read_frame(0).unwrap();
    let t = f.world_from_camera.unwrap().translation.vector;
    assert!((t - Vector3::new(1.3303, 0.6256, 1.6464)).norm() < 1e-9);
}

#[test]
fn tum_association_by_nearest_timestamp() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("rgbd_dataset_freiburg1_xyz");
    std::fs::create_dir_all(d.join("depth")).unwrap();
    std::fs::create_dir_all(d.join("rgb")).unwrap();
    std::fs::copy(data("formats/other/TUM_depth.png"), d.join("depth/1.000000.png")).unwrap();
    std::fs::copy(data("formats/other/TUM_depth.png"), d.join("depth/1.033000.png")).unwrap();
    std::fs::copy(data("formats/other/TUM_depth.png"), d.join("depth/2.000000.png")).unwrap();
    for t in ["1.010000", "1.040000"] {
        image::RgbImage::new(640, 480).save(d.join(format!("rgb/{t}.png"))).unwrap();
    }
    std::fs::write(d.join("rgb.txt"), "# color images\n1.010000 rgb/1.010000.png\n1.040000 rgb/1.040000.png\n")
        .unwrap();
    std::fs::write(
        d.join("depth.txt"),
        "# depth maps\n1.000000 depth/1.000000.png\n1.033000 depth/1.033000.png\n2.000000 depth/2.000000.png\n",
    )
    .unwrap();
    std::fs::write(
        d.join("groundtruth.txt"),
        "# t tx ty tz qx qy qz qw\n0.999 1 2 3 0 0 0 1\n1.035 1.1 2 3 0 0 0.0499792 0.9987503\n",
    )
    .unwrap();
    let ds = Dataset::open(&d, None, None).unwrap();
    assert_eq!(ds.layout, Layout::Tum);
    // 2.0 has no colour within 20 ms and is dropped, as associate.py does.
    assert_eq!(ds.len(), 2);
    assert!(ds.frames[0].color.as_ref().unwrap().ends_with("1.010000.png"));
    assert!(ds.frames[1].color.as_ref().unwrap().ends_with("1.040000.png"));
    assert!((ds.intrinsics.fx - 517.3).abs() < 1e-9, "freiburg1 calibration from the folder name");
    let f = ds.read_frame(1).unwrap();
    assert!((f.world_from_camera.unwrap().translation.x - 1.1).abs() < 1e-12);
    // uint16 / 5000: compare with the raw PNG.
    let (_, _, raw) = read_depth_raw(&data("formats/other/TUM_depth.png")).unwrap();
    let k = raw.iter().position(|&v| v > 0).unwrap();
    assert!((f.depth_m[k] - raw[k] as f32 / 5000.0).abs() < 1e-6);
}

#[test]
fn sun3d_raw_shift_pairing_and_last_extrinsics() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    for sub in ["image", "depth", "extrinsics"] {
        std::fs::create_dir_all(d.join(sub)).unwrap();
    }
    std::fs::write(d.join("intrinsics.txt"), "570.342 0 320\n0 570.342 240\n0 0 1\n").unwrap();
    std::fs::copy(data("formats/other/SUN_color.jpg"), d.join("image/0000001-000000100000.jpg")).unwrap();
    std::fs::copy(data("formats/other/SUN_color.jpg"), d.join("image/0000002-000000200000.jpg")).unwrap();
    // Depth stamps: the second colour frame is nearest to depth 2.
    std::fs::copy(data("formats/other/SUN_depth.png"), d.join("depth/0000001-000000090000.png")).unwrap();
    std::fs::copy(data("formats/other/SUN_depth.png"), d.join("depth/0000002-000000210000.png")).unwrap();
    std::fs::write(d.join("extrinsics/20130101000000.txt"), "garbage that must not be read\n").unwrap();
    std::fs::write(d.join("extrinsics/20140101000000.txt"), "1 0 0 0\n0 1 0 0\n0 0 1 0\n1 0 0 0.5\n0 1 0 0\n0 0 1 0\n")
        .unwrap();
    let ds = Dataset::open(d, None, None).unwrap();
    assert_eq!(ds.layout, Layout::Sun3d);
    assert_eq!(ds.len(), 2);
    assert!(ds.frames[1].depth.ends_with("0000002-000000210000.png"));
    let f = ds.read_frame(1).unwrap();
    assert!((f.world_from_camera.unwrap().translation.x - 0.5).abs() < 1e-12);
    // The 3-bit circular shift decodes to a plausible indoor median (~2.7 m).
    let m = median(f.depth_m.clone());
    assert!((2.0..3.5).contains(&m), "median {m}");
}

#[test]
fn redwood_color_depth_and_log_trajectory() {
    let tmp = tempfile::tempdir().unwrap();
    copy_dir(&data("formats"), tmp.path());
    let ds = Dataset::open(&tmp.path().join("RGBD"), None, None).unwrap();
    assert_eq!(ds.layout, Layout::Redwood);
    assert_eq!(ds.len(), 2);
    assert_eq!(ds.intrinsics, Intrinsics::PRIMESENSE);
    assert!(ds.intrinsics_source.ends_with("camera_primesense.json"));
    let f = ds.read_frame(1).unwrap();
    let t = f.world_from_camera.unwrap().translation.vector;
    assert!((t - Vector3::new(-0.31035872146799454, 0.5963093994288613, 2.126036136362892)).norm() < 1e-9);
    let m = median(f.depth_m);
    assert!((1.0..3.0).contains(&m), "median {m}");
}

#[test]
fn writer_round_trips_the_3dmatch_layout() {
    use matchfuse::datasets::writer::{depth_to_mm, sequence_dir, write_frame, write_intrinsics};
    let tmp = tempfile::tempdir().unwrap();
    let k = Intrinsics { width: 4, height: 3, fx: 500.0, fy: 501.0, cx: 2.0, cy: 1.5 };
    write_intrinsics(tmp.path(), &k).unwrap();
    let seq = sequence_dir(tmp.path(), 1);
    let depth: Vec<f32> = (0..12).map(|i| if i == 3 { 0.0 } else { 0.5 + 0.25 * i as f32 }).collect();
    let color: Vec<u8> = (0..36).map(|i| (i * 7) as u8).collect();
    let pose = Pose::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.2, 0.1, -0.4));
    write_frame(&seq, 7, &k, &depth_to_mm(&depth), &color, Some(&pose)).unwrap();
    let ds = Dataset::open(tmp.path(), None, None).unwrap();
    assert_eq!(ds.intrinsics, k);
    let f = ds.read_frame(0).unwrap();
    assert_eq!(f.name, "seq-01/frame-000007");
    assert_eq!(f.depth_m, depth);
    assert_eq!(f.color, color);
    assert!((f.world_from_camera.unwrap().to_homogeneous() - pose.to_homogeneous()).abs().max() < 1e-9);
}

#[test]
fn frame_selection_and_streaming_index() {
    let mut ds = Dataset::open(
        &data("sun3d-2frag"),
        None,
        Some(Intrinsics { width: 0, height: 0, fx: 500.0, fy: 500.0, cx: 319.5, cy: 239.5 }),
    )
    .unwrap();
    assert_eq!(ds.intrinsics.fx, 500.0, "the scene's intrinsics override the file");
    assert_eq!(ds.intrinsics_source, "scene config");
    ds.select(1, None, 1);
    assert_eq!(ds.len(), 1);
    assert!(ds.frames[0].name.ends_with("003190"));
    // The index keeps paths, not pixels.
    assert!(matches!(ds.frames[0].pose, matchfuse::datasets::PoseRef::File(_)));
}
