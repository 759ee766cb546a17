//! Descriptor benchmark surface: the paper's own keypoint-matching files,
//! bad log input.

use super::common::{data, matchfuse};

/// The least inlier ratio between a dense fragment's descriptors and its
/// 2.5 cm downsample's (the shipped model: 99.6 % at 1 000 keypoints).
const DENSITY_MIN_INLIER_RATIO: f64 = 0.8;

#[test]
fn paper_keypoint_logs_score_the_papers_fpr95() {
    let dir = tempfile::tempdir().unwrap();
    let log = data("keypoint-matching/3dmatch.log");
    let labels = data("keypoint-matching/validation-set-gt.log");
    let o = matchfuse(
        &["bench", "keypoints", "--log", log.to_str().unwrap(), "--labels", labels.to_str().unwrap()],
        dir.path(),
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert_eq!(o.stdout.trim(), "fpr95 35.17%");
}

#[test]
fn malformed_keypoint_logs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let labels = data("keypoint-matching/validation-set-gt.log");
    let bad = dir.path().join("bad.log");
    std::fs::write(&bad, "3\n0.1\nzero\n0.3\n").unwrap();
    let o = matchfuse(
        &["bench", "keypoints", "--log", bad.to_str().unwrap(), "--labels", labels.to_str().unwrap()],
        dir.path(),
    );
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("bad.log:3") && o.stderr.contains("zero"), "{}", o.stderr);
    // Count mismatch against the labels.
    std::fs::write(&bad, "2\n0.1\n0.2\n").unwrap();
    let o = matchfuse(
        &["bench", "keypoints", "--log", bad.to_str().unwrap(), "--labels", labels.to_str().unwrap()],
        dir.path(),
    );
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("10000 labels"), "{}", o.stderr);
}

/// The real fixture: five hotel_umd3 fragments of the 3DMatch benchmark
/// (a test scene of the shipped model's split).
fn real_set() -> std::path::PathBuf {
    data("3dmatch-bench/3dmatch-test-2.5cm/sun3d-hotel_umd-maryland_hotel3")
}

fn plan_of(net: &matchfuse::nn::Network) -> matchfuse::descriptor::data::PatchPlan {
    matchfuse::descriptor::data::PatchPlan::of(net)
}

#[test]
fn a_real_fragment_set_loads_with_world_poses_that_agree_with_the_benchmark() {
    use matchfuse::descriptor::data::{load_fragment_set, Miner};
    let net = matchfuse::nn::shipped().unwrap();
    let frags = load_fragment_set(&real_set(), &plan_of(&net)).unwrap();
    assert_eq!(frags.iter().map(|f| f.index).collect::<Vec<_>>(), vec![10, 16, 24, 27, 28]);
    // gt.log holds inv(T_i)·T_j for its pairs.
    let gt = matchfuse::io::trajectory::read_log(&data(
        "3dmatch-bench/3dmatch-benchmark-gt/sun3d-hotel_umd-maryland_hotel3-evaluation/gt.log",
    ))
    .unwrap();
    let mut checked = 0;
    for e in &gt {
        let (Some(a), Some(b)) = (frags.iter().find(|f| f.index == e.i), frags.iter().find(|f| f.index == e.j)) else {
            continue;
        };
        let got = (a.world_from_fragment.inverse() * b.world_from_fragment).to_homogeneous();
        assert!((got - e.matrix).abs().max() < 1e-4, "{} {}: {got} vs {}", e.i, e.j, e.matrix);
        checked += 1;
    }
    assert!(checked >= 3, "{checked} pairs checked");
    // 2.5 cm clouds: a point is seen within ~2 cm, and matches can be mined
    // (the fragments' first cameras are up to metres apart).
    assert!(
        frags.iter().all(|f| (0.015..0.03).contains(&f.seen_m)),
        "{:?}",
        frags.iter().map(|f| f.seen_m).collect::<Vec<_>>()
    );
    let miner = Miner::new(&frags, 2000, 1, 0.0).unwrap();
    assert!(miner.matchable() > 500, "{} matchable points", miner.matchable());
    for p in miner.pairs(&frags, 200, 2).iter().filter(|p| p.is_match) {
        let d = (frags[p.a.fragment].to_world(&p.a.center) - frags[p.b.fragment].to_world(&p.b.center)).norm();
        assert!(d <= frags[p.b.fragment].seen_m + 1e-6, "a match {d} m apart");
    }
}

#[test]
fn a_broken_fragment_info_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let info = tmp.path().join("cloud_bin_0.info.txt");
    std::fs::write(&info, "scene\tseq-01\t0\t49\n1 0 0 0\n0 1 0 0\n0 0 1\n").unwrap();
    let e = matchfuse::descriptor::data::read_info_pose(&info).unwrap_err().to_string();
    assert!(e.contains("cloud_bin_0.info.txt") && e.contains("11 numbers"), "{e}");
    std::fs::write(&info, "scene\n2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n").unwrap();
    let e = matchfuse::descriptor::data::read_info_pose(&info).unwrap_err().to_string();
    assert!(e.contains("rotation") || e.contains("rigid") || e.contains("orthogonal"), "{e}");
    let e = matchfuse::descriptor::data::load_fragment_set(tmp.path(), &plan_of(&matchfuse::nn::shipped().unwrap()))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("at least 2"), "{e}");
}

#[test]
fn dense_and_downsampled_fragments_give_matching_descriptors() {
    // A real dense fragment (7-Scenes redkitchen, 5 mm points) and its own
    // 2.5 cm voxel downsample on a grid shifted by half a voxel, keypoints
    // drawn independently on each: their mutual matches must land on the
    // same places. (The density-blind model of configs/train.yaml scores 33.5 % here.)
    use matchfuse_cli::bench::describe::density_check;
    let net = matchfuse::nn::shipped().unwrap();
    let dense = matchfuse::registration::pair::read_cloud(&data("redkitchen-dense/cloud_bin_0_crop.ply")).unwrap();
    let c = density_check(&dense, 0.025, 500, 3, &net);
    assert!(c.downsampled_points < dense.len() / 10, "{} of {}", c.downsampled_points, dense.len());
    assert!(c.mutual_matches > 100, "{} mutual matches", c.mutual_matches);
    assert!(
        c.inlier_ratio >= DENSITY_MIN_INLIER_RATIO,
        "inlier ratio {:.3} over {} matches",
        c.inlier_ratio,
        c.mutual_matches
    );
}

#[test]
fn bench_describe_profiles_a_cloud_and_names_a_bad_one() {
    let cloud = data("redkitchen-dense/cloud_bin_0_crop.ply");
    let out = matchfuse(
        &["bench", "describe", cloud.to_str().unwrap(), "--keypoints", "200", "--runs", "1", "--json"],
        &data("."),
    );
    assert_eq!(out.code, 0, "{}", out.stderr);
    let v: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    let m = &v["median"];
    assert_eq!(m["keypoints"], 200);
    assert!(m["normalised_points"].as_u64().unwrap() < m["points"].as_u64().unwrap());
    for k in ["patches_s", "forward_s", "describe_s"] {
        assert!(m[k].as_f64().unwrap() > 0.0, "{k}");
    }
    let out = matchfuse(&["bench", "describe", "missing.ply"], &data("."));
    assert_eq!(out.code, 2);
    assert!(out.stderr.contains("missing.ply"), "{}", out.stderr);
    let out = matchfuse(&["bench", "describe", cloud.to_str().unwrap(), "--downsample", "0"], &data("."));
    assert_eq!(out.code, 2);
    assert!(out.stderr.contains("--downsample"), "{}", out.stderr);
}
