//! The verifier and the real-benchmark command on a small real subset of the
//! 3DMatch benchmark (tests/data/3dmatch-bench: five 2.5 cm SUN3D clouds of
//! hotel_umd3 and their published ground truth).

use super::common::{data, matchfuse};
use matchfuse::geometry::pose::pose_from_matrix;
use matchfuse::io::trajectory::read_log;
use matchfuse::registration::pair::{read_cloud, Surface};
use matchfuse::registration::verify::{verify, Verdict, VerifyParams};

const SCENE: &str = "3dmatch-bench/3dmatch-test-2.5cm/sun3d-hotel_umd-maryland_hotel3";

fn surface(k: usize) -> Surface {
    let p = data(&format!("{SCENE}/cloud_bin_{k}.ply"));
    Surface::of_file(&read_cloud(&p).unwrap(), &p, None).unwrap()
}

#[test]
fn the_verifier_accepts_real_true_alignments_and_rejects_a_real_wrong_one() {
    let gt = read_log(&data("3dmatch-bench/3dmatch-benchmark-gt/sun3d-hotel_umd-maryland_hotel3-evaluation/gt.log"))
        .unwrap();
    let p = VerifyParams::default();
    let s: std::collections::HashMap<usize, Surface> =
        [10, 16, 24, 27, 28].into_iter().map(|k| (k, surface(k))).collect();
    for e in &gt {
        let v = verify(&s[&e.i], &s[&e.j], &pose_from_matrix(&e.matrix).unwrap(), &p);
        assert_eq!(v.verdict, Verdict::Accepted, "true alignment {}-{}: {v:?}", e.i, e.j);
        assert!(v.overlap > 0.3 && v.inlier_rmse_m < 0.025, "{}-{}: {v:?}", e.i, e.j);
    }
    // A wrong alignment RANSAC found for 10-16 leaves surface in free space.
    let wrong = read_log(&data("3dmatch-bench/fpfh-wrong-10-16.log")).unwrap();
    let v = verify(&s[&10], &s[&16], &pose_from_matrix(&wrong[0].matrix).unwrap(), &p);
    assert_eq!(v.verdict, Verdict::FreeSpace, "{v:?}");
    assert!(v.free_space > 2.0 * p.max_free_space, "{v:?}");
    // The true alignment slid 0.4 m along the first camera's view axis:
    // fragment 24's far wall then stands in the room fragment 27's camera saw.
    let t = pose_from_matrix(&gt[1].matrix).unwrap();
    let slid = nalgebra::Translation3::new(0.0, 0.0, -0.4) * t;
    let v = verify(&s[&24], &s[&27], &slid, &p);
    assert_ne!(v.verdict, Verdict::Accepted, "{v:?}");
}

#[test]
fn bench_registration_scores_the_real_subset_by_every_protocol() {
    let tmp = tempfile::tempdir().unwrap();
    let clouds = data("3dmatch-bench/3dmatch-test-2.5cm");
    let o = matchfuse(
        &[
            "bench",
            "registration",
            "--benchmark",
            clouds.to_str().unwrap(),
            "--methods",
            "fpfh",
            "--out",
            "b",
            "--json",
        ],
        tmp.path(),
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    let r: serde_json::Value = serde_json::from_str(&o.stdout).unwrap();
    let scene = &r["scenes"][0];
    assert_eq!(scene["scene"], "sun3d-hotel_umd-maryland_hotel3");
    assert_eq!(scene["fragments"], 37);
    // Every true alignment passes the verifier.
    assert_eq!(scene["truth"]["pairs"], 4);
    assert_eq!(scene["truth"]["rejected"], 0, "{}", scene["truth"]);
    let m = &scene["methods"][0];
    assert_eq!(m["threedmatch"]["pairs"], 3);
    assert_eq!(m["threedmatch"]["counted"], 3);
    // FPFH registers 24-27 and 24-28; 10-16 has too few correct matches.
    let rr = m["threedmatch"]["registration_recall"].as_f64().unwrap();
    assert!(rr >= 2.0 / 3.0 - 1e-9, "{m}");
    assert_eq!(m["threedmatch"]["false_rejections"], 0, "{m}");
    assert_eq!(m["threedmatch"]["wrong_acceptances"], 0, "{m}");
    // 3DLoMatch's one pair is consecutive: listed, not counted.
    assert_eq!(m["lomatch"]["pairs"], 1);
    assert_eq!(m["lomatch"]["counted"], 0);
    let fmr = m["threedmatch"]["feature_match_recall"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&fmr) && m["threedmatch"]["inlier_ratio"].as_f64().unwrap() > 0.0, "{m}");
    // Result logs of every listed pair, the per-pair table, report.json.
    let out = tmp.path().join("b/sun3d-hotel_umd-maryland_hotel3");
    assert_eq!(read_log(&out.join("fpfh.log")).unwrap().len(), 3);
    assert_eq!(read_log(&out.join("fpfh-3dlomatch.log")).unwrap().len(), 1);
    assert_eq!(std::fs::read_to_string(out.join("fpfh-pairs.csv")).unwrap().lines().count(), 5);
    assert!(tmp.path().join("b/report.json").is_file());
    // The written estimates score the same recall through the evaluator (with
    // every listed pair reported, its recall is the registration recall).
    let gt = data("3dmatch-bench/3dmatch-benchmark-gt/sun3d-hotel_umd-maryland_hotel3-evaluation");
    for f in ["gt.log", "gt.info"] {
        std::fs::copy(gt.join(f), out.join(f)).unwrap();
    }
    let e = matchfuse(&["bench", "registration", "--eval", "fpfh.log", out.to_str().unwrap()], tmp.path());
    assert_eq!(e.code, 0, "{}", e.stderr);
    let last = e.stdout.lines().last().unwrap().to_string();
    assert!(last.starts_with(&format!("mean recall {:.2}%", 100.0 * rr)), "{last}");
}

#[test]
fn bench_registration_names_missing_ground_truth_and_bad_clouds() {
    let tmp = tempfile::tempdir().unwrap();
    let clouds = data("3dmatch-bench/3dmatch-test-2.5cm");
    let o = matchfuse(
        &["bench", "registration", "--benchmark", clouds.to_str().unwrap(), "--gt", "nowhere", "--truth-only"],
        tmp.path(),
    );
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("nowhere/sun3d-hotel_umd-maryland_hotel3-evaluation"), "{}", o.stderr);
    let o = matchfuse(&["bench", "registration", "--benchmark", tmp.path().to_str().unwrap()], tmp.path());
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("cloud_bin_K.ply"), "{}", o.stderr);
    // A gt.info that lacks a pair of gt.log is named.
    let root = tmp.path().join("gt");
    let ev = root.join("sun3d-hotel_umd-maryland_hotel3-evaluation");
    std::fs::create_dir_all(&ev).unwrap();
    let src = data("3dmatch-bench/3dmatch-benchmark-gt/sun3d-hotel_umd-maryland_hotel3-evaluation");
    std::fs::copy(src.join("gt.log"), ev.join("gt.log")).unwrap();
    let info = std::fs::read_to_string(src.join("gt.info")).unwrap();
    std::fs::write(ev.join("gt.info"), info.lines().take(14).collect::<Vec<_>>().join("\n")).unwrap();
    let o = matchfuse(
        &[
            "bench",
            "registration",
            "--benchmark",
            clouds.to_str().unwrap(),
            "--gt",
            root.to_str().unwrap(),
            "--truth-only",
        ],
        tmp.path(),
    );
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("gt.info") && o.stderr.contains("24 28"), "{}", o.stderr);
}

#[test]
fn register_reads_a_benchmark_cloud_without_colour_or_normals() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = read_log(&data("3dmatch-bench/3dmatch-benchmark-gt/sun3d-hotel_umd-maryland_hotel3-evaluation/gt.log"))
        .unwrap();
    let e = gt.iter().find(|e| (e.i, e.j) == (24, 28)).unwrap();
    let truth = tmp.path().join("truth.log");
    let one = matchfuse::io::trajectory::LogEntry { i: 0, j: 1, n: 2, ..e.clone() };
    let mut f = std::fs::File::create(&truth).unwrap();
    matchfuse::io::trajectory::write_log(&mut f, &[one]).unwrap();
    let (a, b) = (data(&format!("{SCENE}/cloud_bin_24.ply")), data(&format!("{SCENE}/cloud_bin_28.ply")));
    let o = matchfuse(
        &[
            "register",
            a.to_str().unwrap(),
            b.to_str().unwrap(),
            "--descriptor",
            "fpfh",
            "--truth",
            "truth.log",
            "--camera",
            "570.3,570.3,320,240,640,480",
        ],
        tmp.path(),
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(o.stdout.contains(": registered;"), "{}", o.stdout);
    assert!(o.stdout.contains("verdict: accepted"), "{}", o.stdout);
    let line = o.stdout.lines().find(|l| l.starts_with("error against the truth")).expect("error line");
    let cm: f64 = line.split("RMS over B's points ").nth(1).unwrap().trim_end_matches(" cm").parse().unwrap();
    assert!(cm < 5.0, "{line}");
    let o = matchfuse(&["register", a.to_str().unwrap(), b.to_str().unwrap(), "--camera", "570,570,320"], tmp.path());
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("--camera"), "{}", o.stderr);
}

/// `(mutual matches, correspondences)` from `register`'s summary line.
fn match_counts(stdout: &str) -> (usize, usize) {
    let line = stdout.lines().find(|l| l.starts_with("register ")).expect("summary line");
    let before = |what: &str| -> usize {
        let head = line.split(what).next().unwrap();
        head.rsplit(' ').next().unwrap().parse().unwrap()
    };
    (before(" mutual matches"), before(" correspondences"))
}

#[test]
fn register_sees_both_ways_correspondences_unless_told_mutual() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (data(&format!("{SCENE}/cloud_bin_24.ply")), data(&format!("{SCENE}/cloud_bin_28.ply")));
    let run = |extra: &[&str]| {
        let mut args = vec!["register", a.to_str().unwrap(), b.to_str().unwrap(), "--descriptor", "fpfh"];
        args.extend_from_slice(extra);
        matchfuse(&args, tmp.path())
    };
    let both = run(&[]);
    assert_eq!(both.code, 0, "{}", both.stderr);
    assert!(both.stdout.contains(": registered;"), "{}", both.stdout);
    let mutual = run(&["--correspondences", "mutual"]);
    assert_eq!(mutual.code, 0, "{}", mutual.stderr);
    assert!(mutual.stdout.contains(": registered;"), "{}", mutual.stdout);
    let ((mb, cb), (mm, cm)) = (match_counts(&both.stdout), match_counts(&mutual.stdout));
    // The same mutual matches either way; both ways adds the one-sided nearest neighbours.
    assert_eq!(mb, mm);
    assert_eq!(cm, mm);
    assert!(cb > 2 * mb, "{cb} correspondences for {mb} mutual matches");
    let bad = run(&["--correspondences", "all"]);
    assert_eq!(bad.code, 2);
    assert!(
        bad.stderr.contains("'all'") && bad.stderr.contains("--correspondences") && bad.stderr.contains("mutual, both"),
        "{}",
        bad.stderr
    );
    // A missing cloud: its path and the OS's reason, said once.
    let missing = matchfuse(&["register", "no-such-a.ply", b.to_str().unwrap()], tmp.path());
    assert_eq!(missing.code, 2);
    assert!(missing.stderr.contains("no-such-a.ply"), "{}", missing.stderr);
    assert_eq!(missing.stderr.matches("os error").count(), 1, "{}", missing.stderr);
}
