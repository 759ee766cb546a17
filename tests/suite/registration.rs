//! The registration evaluator against the paper's own result logs.

use super::common::{data, matchfuse};

fn dirs(prefix: &str) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(data("registration"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with(prefix))
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn last_line(log: &str, scenes: &[String]) -> (String, String) {
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec!["bench", "registration", "--eval", log];
    args.extend(scenes.iter().map(|s| s.as_str()));
    let o = matchfuse(&args, dir.path());
    assert_eq!(o.code, 0, "{}", o.stderr);
    (o.stdout.lines().last().unwrap().to_string(), o.stdout)
}

#[test]
fn paper_real_3dmatch_log_scores_the_papers_figures() {
    let mut real = dirs("sun3d-");
    real.extend(dirs("7-scenes-"));
    assert_eq!(real.len(), 8);
    let (last, all) = last_line("3dmatch.log", &real);
    assert_eq!(last, "mean recall 66.78% precision 40.09%");
    // The paper's redkitchen row: 85.3 % / 72.1 %.
    assert!(
        all.lines().any(|l| l.starts_with("7-scenes-redkitchen") && l.contains("85.30%") && l.contains("72.13%")),
        "{all}"
    );
}

#[test]
fn paper_synthetic_logs_score_the_papers_figures() {
    let syn = dirs("iclnuim-");
    assert_eq!(syn.len(), 4);
    for (log, want) in [
        ("3dmatch.log", "mean recall 65.13% precision 25.23%"),
        ("fpfh.log", "mean recall 46.09% precision 19.15%"),
        ("spin.log", "mean recall 51.97% precision 21.72%"),
    ] {
        assert_eq!(last_line(log, &syn).0, want, "{log}");
    }
    // pcl_modified.log holds a 180° rotation: scored (as a failure), no crash.
    let (last, _) = last_line("pcl_modified.log", &syn);
    assert!(last.starts_with("mean recall "), "{last}");
}

#[test]
fn missing_or_malformed_registration_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s");
    std::fs::create_dir_all(&scene).unwrap();
    std::fs::write(scene.join("gt.log"), "0 2 3\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n").unwrap();
    let o = matchfuse(&["bench", "registration", "--eval", "r.log", scene.to_str().unwrap()], dir.path());
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("gt.info"), "{}", o.stderr);
    std::fs::write(scene.join("gt.info"), "0 2 3\n1 2 3\n").unwrap();
    std::fs::write(scene.join("r.log"), "0 2 3\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n").unwrap();
    let o = matchfuse(&["bench", "registration", "--eval", "r.log", scene.to_str().unwrap()], dir.path());
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("gt.info:2"), "{}", o.stderr);
}

/// A small synthetic scene: three 20-frame fragments along a short arc, so
/// every pair overlaps (the first and last frames are 36° apart).
const SMALL_SCENE: &str = "name: small\nsource:\n  synthetic:\n    seed: 44\n    frames: 60\n    noise: none\n    camera: {width: 320, height: 240, fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5}\n    trajectory: {loops: 0.1}\noutput: out\noverrides:\n  fragment: {frames: 20}\n";

#[test]
fn bench_registration_builds_ground_truth_and_registers_a_small_scene() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("s.yaml"), SMALL_SCENE).unwrap();
    let o = matchfuse(&["bench", "registration", "s.yaml", "--methods", "fpfh", "--keypoints", "2000"], tmp.path());
    assert_eq!(o.code, 0, "{}", o.stderr);
    let d = tmp.path().join("out/gt/fragments");
    // All three pairs overlap ≥ 30 %; only (0, 2) is non-consecutive, and FPFH finds it.
    let gt = matchfuse::io::trajectory::read_log(&d.join("gt.log")).unwrap();
    assert_eq!(gt.iter().map(|e| (e.i, e.j)).collect::<Vec<_>>(), vec![(0, 1), (0, 2), (1, 2)]);
    assert!(o.stdout.lines().any(|l| l == "fpfh mean recall 100.00% precision 100.00%"), "{}", o.stdout);
    // Scoring the written log again names the row after the scene's output folder.
    let e = matchfuse(&["bench", "registration", "--eval", "fpfh.log", "out/gt/fragments"], tmp.path());
    assert_eq!(e.code, 0, "{}", e.stderr);
    assert!(e.stdout.lines().nth(1).is_some_and(|l| l.starts_with("out ")), "{}", e.stdout);
    assert_eq!(e.stdout.lines().last(), Some("mean recall 100.00% precision 100.00%"));
    let csv = std::fs::read_to_string(d.join("fpfh-pairs.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
    // `register` against the truth, on the same fragments.
    let o = matchfuse(
        &[
            "register",
            "out/gt/fragments/cloud_bin_0.ply",
            "out/gt/fragments/cloud_bin_2.ply",
            "--descriptor",
            "fpfh",
            "--keypoints",
            "2000",
            "--truth",
            "out/gt/fragments/fragments.log",
            "--pair",
            "0,2",
            "--out",
            "r.log",
        ],
        tmp.path(),
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    // The true alignment of two overlapping fragments puts (almost) nothing in free space.
    let truth = o.stdout.lines().find(|l| l.starts_with("the truth's alignment")).expect("truth line");
    let free: f64 = truth.split(", ").nth(1).unwrap().trim_end_matches("% in free space").parse().unwrap();
    assert!(free < 1.0, "{truth}");
    assert!(o.stdout.contains(": registered;"), "{}", o.stdout);
    let line = o.stdout.lines().find(|l| l.starts_with("error against the truth")).expect("error line");
    let cm: f64 = line.split("RMS over B's points ").nth(1).unwrap().trim_end_matches(" cm").parse().unwrap();
    assert!(cm < 1.0, "{line}");
    let log = matchfuse::io::trajectory::read_log(&tmp.path().join("r.log")).unwrap();
    assert_eq!((log[0].i, log[0].j), (0, 1));
    // A --pair outside the trajectory is a clear error.
    let o = matchfuse(
        &[
            "register",
            "out/gt/fragments/cloud_bin_0.ply",
            "out/gt/fragments/cloud_bin_2.ply",
            "--truth",
            "out/gt/fragments/fragments.log",
            "--pair",
            "0,7",
        ],
        tmp.path(),
    );
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("fragments.log") && o.stderr.contains("3 poses"), "{}", o.stderr);
}
