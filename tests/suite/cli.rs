//! The command line end to end: run, info, check-poses, and bad input (a
//! clear message naming the file, exit code 2, nothing half-written).

use super::common::{copy_dir, data, matchfuse, tree};
use std::path::Path;

const SMALL_SCENE: &str = "name: small
source:
  synthetic:
    seed: 31
    frames: 12
    camera: {width: 160, height: 120, fx: 131.25, fy: 131.25, cx: 79.5, cy: 59.5}
output: out
";

#[test]
fn run_synthesises_ingests_and_reports() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("s.yaml"), SMALL_SCENE).unwrap();
    let o = matchfuse(&["run", "s.yaml"], tmp.path());
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(o.stdout.contains("small [both]: 12 frames"), "{}", o.stdout);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("out/report.json")).unwrap()).unwrap();
    super::report_schema::assert_valid(&report);
    assert_eq!(report["frames"], 12);
    assert_eq!(report["source"]["layout"], "3dmatch");
    assert!(report["stages"].as_array().unwrap().iter().any(|s| s["name"] == "ingest"));
    assert!(report["depth"]["median_m"].as_f64().unwrap() > 0.5);
    // A synthetic scene has the truth: the trajectory is scored even when tracking
    // fails on most of these 12 widely spaced frames.
    assert!(report["trajectory"]["ate_rmse_m"].as_f64().is_some(), "{}", report["trajectory"]);
    // A second run reuses the synthesised sequence.
    let o2 = matchfuse(&["run", "s.yaml"], tmp.path());
    assert_eq!(o2.code, 0);
    assert!(!o2.stderr.contains("synth:"), "re-synthesised: {}", o2.stderr);
}

#[test]
fn info_json_reports_layout_frames_and_intrinsics() {
    let cases = [
        ("sun3d-2frag", "3dmatch", 2, [570.342205, 570.342205, 320.0, 240.0], true),
        (
            "realsense-tote-50",
            "3dmatch",
            2,
            [615.1951904296875, 615.1952514648438, 298.44268798828125, 247.51919555664062],
            true,
        ),
        ("apc-shelf", "apc", 1, [615.19519, 615.195251, 298.442688, 247.519196], true),
        ("tum-fr1-pairs", "tum-pairs", 2, [525.0, 525.0, 319.5, 239.5], true),
        ("formats/RGBD", "redwood", 2, [525.0, 525.0, 319.5, 239.5], true),
    ];
    for (dir, layout, frames, k, poses) in cases {
        let o = matchfuse(&["info", data(dir).to_str().unwrap(), "--json"], Path::new("."));
        assert_eq!(o.code, 0, "{dir}: {}", o.stderr);
        let v: serde_json::Value = serde_json::from_str(&o.stdout).unwrap();
        assert_eq!(v["layout"], layout, "{dir}");
        assert_eq!(v["frames"], frames, "{dir}");
        assert_eq!((v["width"].as_u64(), v["height"].as_u64()), (Some(640), Some(480)), "{dir}");
        for (a, b) in v["intrinsics"].as_array().unwrap().iter().zip(k) {
            assert!((a.as_f64().unwrap() - b).abs() < 1e-5, "{dir}: {a} vs {b}");
        }
        assert_eq!(v["has_poses"], poses, "{dir}");
        assert!(v["depth_median_m"].as_f64().unwrap() > 0.2, "{dir}");
    }
}

#[test]
fn check_poses_on_real_pairs() {
    // TUM fr1 case_1 with motion capture: 97 % within 5 cm (sample README).
    let o = matchfuse(&["check-poses", data("tum-fr1-pairs").to_str().unwrap(), "--json"], Path::new("."));
    assert_eq!(o.code, 0, "{}", o.stderr);
    let v: serde_json::Value = serde_json::from_str(&o.stdout).unwrap();
    let f = v["fraction"].as_f64().unwrap();
    assert!((0.95..0.99).contains(&f), "tum {f}");
    // RealSense 15 -> 25: the sample README gives 95 % within 5 cm (median 1.7 mm).
    let o = matchfuse(
        &["check-poses", data("realsense-tote-50").to_str().unwrap(), "--gap", "1", "--json"],
        Path::new("."),
    );
    let v: serde_json::Value = serde_json::from_str(&o.stdout).unwrap();
    let f = v["fraction"].as_f64().unwrap();
    assert!((0.93..=1.0).contains(&f), "realsense {f}");
    // SUN3D 3160 -> 3190: a good pair of fragment-2.
    let o = matchfuse(&["check-poses", data("sun3d-2frag").to_str().unwrap(), "--gap", "1", "--json"], Path::new("."));
    let v: serde_json::Value = serde_json::from_str(&o.stdout).unwrap();
    let f = v["fraction"].as_f64().unwrap();
    assert!((0.85..0.95).contains(&f), "sun3d {f}");
}

/// A failing command: exit 2, no panic, the message names `what`.
fn assert_bad_input(args: &[&str], cwd: &Path, what: &[&str]) {
    let o = matchfuse(args, cwd);
    assert_eq!(o.code, 2, "{args:?}: exit {} stderr {}", o.code, o.stderr);
    assert!(!o.stderr.contains("panicked"), "{}", o.stderr);
    for w in what {
        assert!(o.stderr.contains(w), "{args:?}: `{}` lacks `{w}`", o.stderr.trim());
    }
}

fn scene_for(dir: &Path, dataset: &Path) -> std::path::PathBuf {
    let p = dir.join("scene.yaml");
    std::fs::write(&p, format!("source:\n  dataset:\n    path: {}\noutput: out\n", dataset.display())).unwrap();
    p
}

#[test]
fn missing_intrinsics() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("ds");
    copy_dir(&data("sun3d-2frag"), &d);
    std::fs::remove_file(d.join("camera-intrinsics.txt")).unwrap();
    // Still recognised by its frames in a sub-folder only when an intrinsics file exists: with --layout it says what is missing.
    assert_bad_input(
        &["info", d.to_str().unwrap(), "--layout", "3dmatch"],
        tmp.path(),
        &["camera-intrinsics.txt", "missing camera intrinsics"],
    );
    let flat = tmp.path().join("flat");
    copy_dir(&data("realsense-tote-50"), &flat);
    std::fs::remove_file(flat.join("intrinsics.K.txt")).unwrap();
    scene_for(tmp.path(), &flat);
    assert_bad_input(&["run", "scene.yaml"], tmp.path(), &["camera-intrinsics.txt", "missing camera intrinsics"]);
    assert!(!tmp.path().join("out/report.json").exists());
}

#[test]
fn truncated_png() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("ds");
    copy_dir(&data("realsense-tote-50"), &d);
    let p = d.join("frame-000025.depth.png");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 3]).unwrap();
    scene_for(tmp.path(), &d);
    assert_bad_input(&["run", "scene.yaml"], tmp.path(), &["frame-000025.depth.png", "cannot decode image"]);
    assert!(!tmp.path().join("out/report.json").exists(), "report written after a failure");
}

#[test]
fn depth_colour_size_mismatch() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("ds");
    copy_dir(&data("realsense-tote-50"), &d);
    image::RgbImage::new(320, 240).save(d.join("frame-000015.color.png")).unwrap();
    scene_for(tmp.path(), &d);
    assert_bad_input(
        &["run", "scene.yaml"],
        tmp.path(),
        &["frame-000015.color.png", "320x240", "640x480", "expected the same size"],
    );
}

#[test]
fn non_numeric_pose_file() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("ds");
    copy_dir(&data("realsense-tote-50"), &d);
    std::fs::write(d.join("frame-000025.pose.txt"), "1 0 0 0\n0 1 0 0\n0 0 one 0\n0 0 0 1\n").unwrap();
    scene_for(tmp.path(), &d);
    assert_bad_input(
        &["run", "scene.yaml"],
        tmp.path(),
        &["frame-000025.pose.txt:3", "expected a number, found `one`"],
    );
}

#[test]
fn unknown_and_mistyped_yaml_keys() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("a.yaml"), SMALL_SCENE.replace("    frames: 12", "    frames: 12\n    noize: none"))
        .unwrap();
    assert_bad_input(&["run", "a.yaml"], tmp.path(), &["a.yaml:6:", "unknown field `noize`"]);
    std::fs::write(tmp.path().join("b.yaml"), SMALL_SCENE.replace("frames: 12", "frames: twelve")).unwrap();
    assert_bad_input(&["run", "b.yaml"], tmp.path(), &["b.yaml:5:", "frames", "invalid type"]);
    assert!(!tmp.path().join("out").exists(), "output created for a bad config");
}

#[test]
fn empty_folder() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(tmp.path().join("empty")).unwrap();
    assert_bad_input(&["info", "empty"], tmp.path(), &["empty", "the folder is empty"]);
    scene_for(tmp.path(), &tmp.path().join("empty"));
    assert_bad_input(&["run", "scene.yaml"], tmp.path(), &["empty", "the folder is empty"]);
}

#[test]
fn missing_scene_file_and_bad_flag_values() {
    let tmp = tempfile::tempdir().unwrap();
    assert_bad_input(&["run", "nope.yaml"], tmp.path(), &["nope.yaml", "No such file"]);
    assert_bad_input(
        &["info", data("tum-fr1-pairs").to_str().unwrap(), "--layout", "kinect"],
        tmp.path(),
        &["'kinect'", "--layout", "possible values: 3dmatch, sun3d"],
    );
    assert_bad_input(&["check-poses", data("tum-fr1-pairs").to_str().unwrap(), "--gap", "0"], tmp.path(), &["--gap"]);
}

#[test]
fn synth_failure_leaves_nothing_behind() {
    let tmp = tempfile::tempdir().unwrap();
    // An output path under a file cannot be created: the error names it and no partial folder stays.
    std::fs::write(tmp.path().join("blocker"), "x").unwrap();
    std::fs::write(tmp.path().join("s.yaml"), SMALL_SCENE).unwrap();
    let o = matchfuse(&["synth", "s.yaml", "--out", "blocker/seq"], tmp.path());
    assert_eq!(o.code, 2, "{}", o.stderr);
    assert!(o.stderr.contains("blocker"), "{}", o.stderr);
    assert_eq!(tree(tmp.path()), vec!["blocker".to_string(), "s.yaml".to_string()]);
}

#[test]
fn run_exports_the_formats_the_config_asks_for() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = format!("{SMALL_SCENE}overrides:\n  export: {{formats: [nerfstudio, open3d]}}\n");
    std::fs::write(tmp.path().join("s.yaml"), scene).unwrap();
    let o = matchfuse(&["run", "s.yaml"], tmp.path());
    assert_eq!(o.code, 0, "{}", o.stderr);
    let ex = tmp.path().join("out/export");
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ex.join("nerfstudio/transforms.json")).unwrap()).unwrap();
    let log = std::fs::read_to_string(tmp.path().join("out/trajectory.log")).unwrap();
    assert_eq!(t["frames"].as_array().unwrap().len(), log.lines().count() / 5);
    assert!(
        ex.join("open3d/pose_graph_fragments.json").is_file() && ex.join("open3d/pose_graph_frames.json").is_file()
    );
    assert!(!ex.join("colmap").exists(), "only the formats asked for");
    // An unknown format is a config error naming the field.
    let bad = format!("{SMALL_SCENE}overrides:\n  export: {{formats: [ply]}}\n");
    std::fs::write(tmp.path().join("b.yaml"), bad).unwrap();
    let o = matchfuse(&["run", "b.yaml"], tmp.path());
    assert_eq!(o.code, 2, "{}", o.stderr);
    assert!(o.stderr.contains("b.yaml") && o.stderr.contains("ply"), "{}", o.stderr);
}
