//! `matchfuse run` end to end on a small generated scene: outputs, report
//! keys and quality, and resume after a kill.

use super::common::matchfuse;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Three 20-frame fragments along a short arc (every pair overlaps), small images.
const SCENE: &str = "name: small\nsource:\n  synthetic:\n    seed: 44\n    frames: 60\n    noise: kinect\n    camera: {width: 320, height: 240, fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5}\n    trajectory: {loops: 0.1}\noutput: out\noverrides:\n  fragment: {frames: 20}\n  features: {keypoints: 1500}\n  colour: {keyframe_every: 5}\n";

/// The first file called `name` under `dir`.
fn find_file(dir: &Path, name: &str) -> Option<std::path::PathBuf> {
    for e in std::fs::read_dir(dir).ok()?.flatten() {
        let p = e.path();
        if p.is_dir() {
            if let Some(f) = find_file(&p, name) {
                return Some(f);
            }
        } else if p.file_name().is_some_and(|n| n == name) {
            return Some(p);
        }
    }
    None
}

/// The run's report, checked against the documented schema.
fn report(dir: &Path) -> serde_json::Value {
    let r = serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    super::report_schema::assert_valid(&r);
    r
}

/// The names of the outputs that differ between two runs.
fn differing(a: &[(String, Vec<u8>)], b: &[(String, Vec<u8>)]) -> Vec<String> {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).filter(|(x, y)| x != y).map(|(x, _)| x.0.clone()).collect()
}

/// Files and folders named like our writers' temporaries (`.NAME.tmp-PID`,
/// `.NAME.partial-PID`) anywhere under `dir`.
fn stray_temporaries(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') && (name.contains(".tmp-") || name.contains(".partial-")) {
            out.push(p.clone());
        }
        if p.is_dir() {
            out.extend(stray_temporaries(&p));
        }
    }
    out
}

/// The run's outputs, byte for byte except the per-pair timings of
/// `pairs.json`: the final products, the optimised poses and BA problem, and
/// every fragment's trajectory and cloud.
fn outputs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut names: Vec<String> = [
        "fragments_optimised.log",
        "trajectory.log",
        "trajectory.tum",
        "mesh.ply",
        "mesh.obj",
        "preview.png",
        "ba_problem.txt",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for k in 0..3 {
        names.push(format!("fragments/fragment_{k}.log"));
        names.push(format!("fragments/cloud_bin_{k}.ply"));
    }
    let mut out: Vec<(String, Vec<u8>)> =
        names.iter().map(|f| (f.clone(), std::fs::read(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}")))).collect();
    let mut pairs: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("pairs.json")).unwrap()).unwrap();
    for p in pairs.as_array_mut().unwrap() {
        p.as_object_mut().unwrap().remove("seconds").expect("a per-pair time");
    }
    out.push(("pairs.json".into(), pairs.to_string().into_bytes()));
    out
}

#[test]
fn run_reconstructs_a_small_scene_and_resumes_after_a_kill() {
    // Uninterrupted run.
    let a = tempfile::tempdir().unwrap();
    std::fs::write(a.path().join("s.yaml"), SCENE).unwrap();
    let o = matchfuse(&["run", "s.yaml"], a.path());
    assert_eq!(o.code, 0, "{}", o.stderr);
    let out = a.path().join("out");
    let r = report(&out);
    // The finished run exported for COLMAP, nerfstudio and Open3D, and read back.
    super::export::check_exports(a.path(), "s.yaml", &out);
    let stages: Vec<&str> = r["stages"].as_array().unwrap().iter().map(|s| s["name"].as_str().unwrap()).collect();
    for s in ["ingest", "fragments", "features", "matching", "ba", "refine", "fuse", "evaluate"] {
        assert!(stages.contains(&s), "stage {s} in {stages:?}");
    }
    let ate = r["trajectory"]["ate_rmse_m"].as_f64().unwrap();
    assert!(ate < 0.01, "ATE {ate}");
    assert!(r["trajectory"]["rpe_trans_m"].as_f64().unwrap() < 0.01);
    let acc = r["mesh"]["accuracy_median_m"].as_f64().unwrap();
    assert!(acc < 0.01, "mesh accuracy {acc}");
    assert!(r["mesh"]["completeness"].as_f64().unwrap() > 0.5);
    // Every frame re-aligned to the global model, none refused on this clean scene.
    let round = &r["refine"]["rounds"][0];
    assert_eq!(round["refined"], round["frames"], "{}", r["refine"]);
    assert!(round["moved_max_m"].as_f64().unwrap() < 0.02, "{}", r["refine"]);
    // Depth agreement across fragments, ours beside the synthetic truth's.
    let agree = &r["trajectory"]["depth_agreement"];
    let (ours, given) = (agree["ours"].as_f64().unwrap(), agree["given"].as_f64().unwrap());
    assert!(given > 0.5 && ours > given - 0.05, "{agree}");
    // Pairwise recall is the registration's own (a wrong pair counts against it even when BA
    // rejects it); what must hold is that no wrong pair survives into the map.
    let recall = r["registration"]["recall"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&recall), "{}", r["registration"]);
    let det = &r["registration"]["detail"];
    assert_eq!(det["wrong_kept_by_ba"].as_u64(), Some(0), "{}", r["registration"]);
    assert_eq!(det["wrong"].as_u64().unwrap() as usize, det["wrong_pairs"].as_array().unwrap().len());
    // Two verified pairs link all three fragments (the third, 0–2, is the
    // weakest overlap and comes and goes with small changes upstream).
    assert!(r["matching"]["verified_pairs"].as_u64().unwrap() >= 2, "{}", r["matching"]);
    for f in ["mesh.ply", "mesh.obj", "preview.png", "trajectory.log", "trajectory.tum", "ba_problem.txt"] {
        assert!(out.join(f).exists(), "{f}");
    }
    assert!(o.stdout.contains("ATE") && o.stdout.contains("met"), "{}", o.stdout);
    // Pairs both modalities agree on are ICP-refined (and only those), and
    // their refinements enter BA.
    let pairs: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("pairs.json")).unwrap()).unwrap();
    let pairs = pairs.as_array().unwrap();
    assert!(pairs.iter().any(|p| p["kept"] == "both"), "no pair verified by both modalities");
    for p in pairs {
        assert_eq!(p["kept"] == "both", p["refined"].is_array(), "{} {} kept {}", p["a"], p["b"], p["kept"]);
    }
    let ba: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("ba.json")).unwrap()).unwrap();
    assert!(ba["observations_refined"].as_u64().unwrap() > 0, "{ba}");
    // The line process saw every verified pair; on this clean scene it
    // switches none of the correct ones off, and every wrong pair is
    // accounted for as switched off, rejected by BA or kept.
    let lp = &ba["line_process"];
    assert_eq!(lp["pair_edges"], r["matching"]["verified_pairs"], "{ba}");
    assert_eq!(det["correct_switched_off"].as_u64(), Some(0), "{}", r["registration"]);
    let n = |k: &str| det[k].as_u64().unwrap();
    assert_eq!(
        n("wrong"),
        n("wrong_switched_off") + n("wrong_rejected_by_ba") + n("wrong_kept_by_ba") + n("wrong_contradicted_by_depth"),
        "{det}"
    );
    // Every verified pair was checked against the raw depth, ours beside the
    // truth's relative pose; on this clean scene the depth contradicts no
    // correct pair and agrees with each about as well as with the truth.
    let checks = ba["depth_check"].as_array().expect("depth_check");
    assert_eq!(checks.len() as u64, r["matching"]["verified_pairs"].as_u64().unwrap(), "{ba}");
    assert_eq!(n("correct_contradicted_by_depth"), 0, "{det}");
    let wrong: Vec<&serde_json::Value> = det["wrong_pairs"].as_array().unwrap().iter().collect();
    for c in checks {
        if wrong.iter().any(|w| w[0] == c["a"] && w[1] == c["b"]) {
            continue;
        }
        let (ours, given) = (c["ours_share"].as_f64().unwrap(), c["given_share"].as_f64().unwrap());
        assert!(ours > 0.8 && ours > given - 0.1, "{c}");
    }
    // Nothing on this scene bends a fragment; each fragment's bend is reported.
    assert_eq!(r["refine"]["fragments"].as_array().unwrap().len(), 3, "{}", r["refine"]);
    assert_eq!(r["refine"]["bent"], serde_json::json!([]), "{}", r["refine"]);
    // A re-run skips every stage.
    let o2 = matchfuse(&["run", "s.yaml"], a.path());
    assert_eq!(o2.code, 0, "{}", o2.stderr);
    for s in ["fragments", "features", "matching", "ba", "refine", "fuse"] {
        assert!(o2.stderr.contains(&format!("{s}: up to date, skipped")), "{s}: {}", o2.stderr);
    }
    let reference = outputs(&out);

    // Without a true mesh (as on real data) the mesh is scored against one
    // fused the same way from the dataset's poses; only the evaluation runs again.
    let gt_mesh = find_file(&out, "gt_mesh.ply").expect("the synthetic sequence's gt_mesh.ply");
    std::fs::remove_file(&gt_mesh).unwrap();
    let o3 = matchfuse(&["run", "s.yaml"], a.path());
    assert_eq!(o3.code, 0, "{}", o3.stderr);
    let r3 = report(&out);
    assert_eq!(r3["mesh"]["reference"], "fused from the dataset's poses", "{}", r3["mesh"]);
    let acc = r3["mesh"]["accuracy_median_m"].as_f64().unwrap();
    assert!(acc < 0.005, "accuracy against the given-pose mesh {acc}");
    assert!(r3["mesh"]["completeness"].as_f64().unwrap() > 0.8, "{}", r3["mesh"]);
    assert_eq!(
        differing(&outputs(&out), &reference),
        Vec::<String>::new(),
        "an evaluation-only re-run changed the outputs"
    );

    // Killed inside every stage in turn (a moment after the stage before it
    // is marked done, or during synthesis; the long stages twice, early and
    // late), each run resuming the last; the
    // final run's outputs equal the uninterrupted run's and nothing
    // temporary is left anywhere.
    let b = tempfile::tempdir().unwrap();
    std::fs::write(b.path().join("s.yaml"), SCENE).unwrap();
    let stages = b.path().join("out/stages");
    let points = [
        ("synth", None, 150),
        ("ingest", Some("ingest.key"), 0),
        ("fragments", Some("ingest.key"), 300),
        ("fragments", Some("ingest.key"), 1500),
        ("features", Some("fragments.key"), 30),
        ("features", Some("fragments.key"), 600),
        ("colour features", Some("features-geometry.key"), 30),
        ("matching", Some("features-colour.key"), 30),
        ("ba", Some("matching.key"), 5),
        ("refine", Some("ba.key"), 30),
        ("fuse", Some("refine.key"), 30),
        ("evaluate", Some("fuse.key"), 5),
    ];
    let mut killed = Vec::new();
    for (stage, after, delay_ms) in points {
        let mut child = Command::new(env!("CARGO_BIN_EXE_matchfuse"))
            .args(["run", "s.yaml"])
            .current_dir(b.path())
            .env("MATCHFUSE_NO_PROGRESS", "1")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let t0 = Instant::now();
        let mut finished = false;
        if let Some(key) = after {
            while !stages.join(key).exists() {
                assert!(t0.elapsed() < Duration::from_secs(300), "{key} never appeared");
                if child.try_wait().unwrap().is_some() {
                    finished = true;
                    break;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        std::thread::sleep(Duration::from_millis(delay_ms));
        finished |= child.try_wait().unwrap().is_some();
        child.kill().unwrap();
        child.wait().unwrap();
        if !finished {
            killed.push(stage);
        }
    }
    eprintln!("killed inside {killed:?}");
    // At least the long stages were interrupted (the short ones may finish first).
    for s in ["synth", "fragments", "features"] {
        assert!(killed.contains(&s), "never killed inside {s}: {killed:?}");
    }
    let o = matchfuse(&["run", "s.yaml"], b.path());
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert_eq!(
        differing(&outputs(&b.path().join("out")), &reference),
        Vec::<String>::new(),
        "resumed outputs differ from an uninterrupted run (killed in {killed:?})"
    );
    let stray = stray_temporaries(b.path());
    assert!(stray.is_empty(), "left behind: {stray:?}");

    // A stop between stages (--stop-after) resumes the same way.
    let c = tempfile::tempdir().unwrap();
    std::fs::write(c.path().join("s.yaml"), SCENE).unwrap();
    let o = matchfuse(&["run", "s.yaml", "--stop-after", "matching"], c.path());
    assert_eq!(o.code, 2, "{}", o.stderr);
    let o = matchfuse(&["run", "s.yaml"], c.path());
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(o.stderr.contains("matching: up to date, skipped"), "{}", o.stderr);
    assert_eq!(differing(&outputs(&c.path().join("out")), &reference), Vec::<String>::new());
}

#[test]
fn compare_prints_one_row_per_mode_and_bad_modes_are_errors() {
    let a = tempfile::tempdir().unwrap();
    std::fs::write(a.path().join("s.yaml"), SCENE).unwrap();
    let o = matchfuse(&["run", "s.yaml", "--mode", "sideways"], a.path());
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("'sideways'") && o.stderr.contains("geometry, colour, both"), "{}", o.stderr);
    let o = matchfuse(&["compare", "s.yaml", "--modes", "colour,both"], a.path());
    assert_eq!(o.code, 0, "{}", o.stderr);
    let rows: Vec<&str> = o.stdout.lines().filter(|l| l.starts_with("| colour") || l.starts_with("| both")).collect();
    assert_eq!(rows.len(), 2, "{}", o.stdout);
    assert!(a.path().join("out/compare/both/mesh.ply").exists());
    assert!(a.path().join("out/compare/compare.json").exists());
    // One page with the modes side by side: a column per mode in each section.
    let page = std::fs::read_to_string(a.path().join("out/compare/report.html")).unwrap();
    assert!(
        page.contains("<h3>small [colour]</h3>") && page.contains("<h3>small [both]</h3>"),
        "{}",
        &page[..400.min(page.len())]
    );
    assert_eq!(page.matches("<img ").count(), 6, "three mesh views a mode");
}

#[test]
fn ba_solves_a_problem_file_writes_tum_poses_and_names_bad_lines() {
    let a = tempfile::tempdir().unwrap();
    let o = matchfuse(&["ba", "p.txt", "--generate", "20,500,3"], a.path());
    assert_eq!(o.code, 0, "{}", o.stderr);
    let o = matchfuse(&["ba", "p.txt", "--out", "poses.tum"], a.path());
    assert_eq!(o.code, 0, "{}", o.stderr);
    let s: serde_json::Value = serde_json::from_str(o.stdout.trim()).unwrap();
    assert!(s["final_cost"].as_f64().unwrap() < 0.1 * s["initial_cost"].as_f64().unwrap(), "{s}");
    let tum = std::fs::read_to_string(a.path().join("poses.tum")).unwrap();
    let rows: Vec<Vec<f64>> = tum
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 20);
    assert!(rows.iter().all(|r| r.len() == 8));
    // The first pose is the fixed gauge: written exactly as generated.
    let p = std::fs::read_to_string(a.path().join("p.txt")).unwrap();
    let first: Vec<f64> = p.lines().nth(1).unwrap().split_whitespace().map(|v| v.parse().unwrap()).collect();
    assert!((rows[0][1] - first[5]).abs() < 1e-8 && (rows[0][7] - first[1]).abs() < 1e-8, "{:?} vs {first:?}", rows[0]);
    // A damaged file is an error naming the file and the line.
    std::fs::write(a.path().join("bad.txt"), p.replacen("\n0 ", "\n0 x ", 1)).unwrap();
    let o = matchfuse(&["ba", "bad.txt"], a.path());
    assert_eq!(o.code, 2, "{}", o.stderr);
    assert!(o.stderr.contains("bad.txt") && o.stderr.contains("line"), "{}", o.stderr);
}

/// A TUM-layout copy of a synthetic sequence: depth in 1/5000 m, colour,
/// `rgb.txt`/`depth.txt` at 30 Hz, and a `groundtruth.txt` with 3 ms of
/// timestamp offset that misses `gap` (motion capture losing the markers).
fn tum_copy(seq: &Path, out: &Path, gap: std::ops::Range<usize>) -> usize {
    use matchfuse::io::images::{encode_png_u16, read_depth_raw};
    std::fs::create_dir_all(out.join("rgb")).unwrap();
    std::fs::create_dir_all(out.join("depth")).unwrap();
    let (mut rgb, mut depth, mut gt) =
        (String::from("# rgb\n"), String::from("# depth\n"), String::from("# timestamp tx ty tz qx qy qz qw\n"));
    let mut k = 0;
    loop {
        let stem = seq.join(format!("seq-01/frame-{k:06}"));
        let dpath = std::path::PathBuf::from(format!("{}.depth.png", stem.display()));
        if !dpath.exists() {
            break;
        }
        let t = 1000.0 + k as f64 / 30.0;
        let (w, h, mm) = read_depth_raw(&dpath).unwrap();
        let tum: Vec<u16> = mm.iter().map(|&d| d.saturating_mul(5)).collect();
        std::fs::write(out.join(format!("depth/{t:.6}.png")), encode_png_u16(w, h, &tum).unwrap()).unwrap();
        std::fs::copy(format!("{}.color.png", stem.display()), out.join(format!("rgb/{t:.6}.png"))).unwrap();
        rgb.push_str(&format!("{t:.6} rgb/{t:.6}.png\n"));
        depth.push_str(&format!("{t:.6} depth/{t:.6}.png\n"));
        if !gap.contains(&k) {
            let m = matchfuse::io::text::read_matrix4(Path::new(&format!("{}.pose.txt", stem.display()))).unwrap();
            let p = matchfuse::geometry::pose_from_matrix(&m).unwrap();
            let (tr, q) = (p.translation.vector, p.rotation.quaternion());
            gt.push_str(&format!("{:.6} {} {} {} {} {} {} {}\n", t + 0.003, tr.x, tr.y, tr.z, q.i, q.j, q.k, q.w));
        }
        k += 1;
    }
    std::fs::write(out.join("rgb.txt"), rgb).unwrap();
    std::fs::write(out.join("depth.txt"), depth).unwrap();
    std::fs::write(out.join("groundtruth.txt"), gt).unwrap();
    k
}

#[test]
fn a_tum_sequence_is_scored_against_motion_capture_with_frames_missing() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::write(
        d.join("gen.yaml"),
        "source:\n  synthetic:\n    seed: 7\n    frames: 40\n    noise: kinect\n    camera: {width: 320, height: 240, fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5}\n    trajectory: {loops: 0.08}\noutput: gen\n",
    )
    .unwrap();
    let o = matchfuse(&["synth", "gen.yaml", "--out", "seq"], d);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let n = tum_copy(&d.join("seq"), &d.join("tum"), 12..17);
    assert_eq!(n, 40);
    // `info` says the poses are partial and that runs score the rest.
    let o = matchfuse(&["info", "tum"], d);
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(o.stdout.contains("partly: 5 of 40 frames have no pose"), "{}", o.stdout);
    std::fs::write(
        d.join("s.yaml"),
        "source:\n  dataset:\n    path: tum\nintrinsics: {fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5}\noutput: out\noverrides:\n  fragment: {frames: 20}\n  features: {keypoints: 1500}\n",
    )
    .unwrap();
    let o = matchfuse(&["run", "s.yaml"], d);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let r = report(&d.join("out"));
    let t = &r["trajectory"];
    assert_eq!(t["frames_without_ground_truth"].as_u64(), Some(5), "{t}");
    assert_eq!(t["detail"]["frames"].as_u64(), Some(35), "{t}");
    let ate = t["ate_rmse_m"].as_f64().expect("an ATE from the frames with ground truth");
    assert!(ate < 0.02, "ATE {ate}");
    // The benchmark's own protocol against groundtruth.txt: 35 matched within
    // 20 ms, the 5 left out counted, the same trajectory's ATE.
    let tum = &t["tum_benchmark"];
    assert_eq!(tum["matched"].as_u64(), Some(35), "{tum}");
    assert_eq!(tum["estimated_unmatched"].as_u64(), Some(5), "{tum}");
    assert!((tum["ate_m"]["rmse"].as_f64().unwrap() - ate).abs() < 0.002, "{tum}");
    // `matchfuse ate` on the run's trajectory.tum gives the same figure.
    let o = matchfuse(&["ate", "out/trajectory.tum", "tum/groundtruth.txt", "--json"], d);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let cli: serde_json::Value = serde_json::from_str(&o.stdout).unwrap();
    assert_eq!(cli["matched"].as_u64(), Some(35), "{cli}");
    assert!((cli["ate_m"]["rmse"].as_f64().unwrap() - tum["ate_m"]["rmse"].as_f64().unwrap()).abs() < 1e-6);
    // Shifted by a second, nothing associates: a clear error, exit 2.
    let o = matchfuse(&["ate", "out/trajectory.tum", "tum/groundtruth.txt", "--offset", "100"], d);
    assert_eq!(o.code, 2, "{}", o.stderr);
    assert!(o.stderr.contains("out/trajectory.tum") && o.stderr.contains("nothing to score"), "{}", o.stderr);
}
