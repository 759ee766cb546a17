//! Hostile input against the command line: each case of the hostile-input
//! corpus (hangs and allocator aborts, silent acceptance, vague messages)
//! exits 2 with a message naming the file and the line or field, or is
//! handled correctly, and leaves no output behind.

use super::common::{copy_dir, data, matchfuse, tree};
use matchfuse::io::images::encode_png_u16;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A failing command: exit 2, no panic, the message names every `what`.
fn bad(args: &[&str], cwd: &Path, what: &[&str]) -> String {
    let o = matchfuse(args, cwd);
    assert_eq!(o.code, 2, "{args:?}: exit {} stderr {}", o.code, o.stderr);
    assert!(!o.stderr.contains("panicked"), "{}", o.stderr);
    for w in what {
        assert!(o.stderr.contains(w), "{args:?}: `{}` lacks `{w}`", o.stderr.trim());
    }
    o.stderr
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

const XYZ: &str = "property float x\nproperty float y\nproperty float z\n";

fn ply(body: &str, header: &str) -> String {
    format!("ply\nformat ascii 1.0\n{header}end_header\n{body}")
}

#[test]
fn ply_headers_faces_and_colours() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    // A property-less element of 10^12 items holds no data: read at once.
    let start = Instant::now();
    write(d, "junk.ply", &ply("", "element junk 1000000000000\n"));
    let o = matchfuse(&["ply-info", "junk.ply"], d);
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(o.stdout.contains("\"vertices\":0"), "{}", o.stdout);
    assert!(start.elapsed() < Duration::from_secs(10));
    write(d, "huge.ply", &ply("", &format!("element vertex 1000000000000\n{XYZ}")));
    bad(&["ply-info", "huge.ply"], d, &["huge.ply", "header line 3", "cannot fit"]);
    let tri = format!("element vertex 3\n{XYZ}element face 1\nproperty list uchar int vertex_indices\n");
    for (name, face) in [("m1", "3 0 1 -1"), ("m7", "3 0 -7 2"), ("frac", "3 0 1.7 2"), ("far", "3 0 1 3")] {
        let f = format!("{name}.ply");
        write(d, &f, &ply(&format!("0 0 0\n1 0 0\n0 1 0\n{face}\n"), &tri));
        bad(&["ply-info", &f], d, &[&f, "line 13"]);
    }
    let col = format!("element vertex 1\n{XYZ}property uchar red\nproperty uchar green\nproperty uchar blue\n");
    for (name, c) in [("c999", "999"), ("cneg", "-5")] {
        let f = format!("{name}.ply");
        write(d, &f, &ply(&format!("0 0 0 {c} 0 0\n"), &col));
        bad(&["ply-info", &f], d, &[&f, "line 11", c]);
    }
    write(d, "noxyz.ply", &ply("1 2\n", "element vertex 1\nproperty float u\nproperty float v\n"));
    bad(&["ply-info", "noxyz.ply"], d, &["noxyz.ply", "no x, y and z"]);
    write(d, "token.ply", &ply("0 0 0\n0 zz 0\n", &format!("element vertex 2\n{XYZ}")));
    bad(&["ply-info", "token.ply"], d, &["token.ply", "line 9", "`zz`"]);
    // Register refuses a cloud of NaN points instead of writing a transform.
    write(
        d,
        "nan.ply",
        &ply("nan nan nan\nnan nan nan\nnan nan nan\nnan nan nan\n", &format!("element vertex 4\n{XYZ}")),
    );
    bad(&["register", "nan.ply", "nan.ply", "--descriptor", "fpfh"], d, &["nan.ply", "finite"]);
    assert!(!d.join("register.log").exists());
}

/// A scene folder for `bench registration --eval`: 4 fragments, pairs
/// (0,2) (0,3) (1,3), identity transforms.
fn eval_scene(d: &Path, result: &str, info: Option<&str>) -> PathBuf {
    let s = d.join("scene-evaluation");
    std::fs::create_dir_all(&s).unwrap();
    let id = "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
    let info6: String =
        (0..6).map(|r| (0..6).map(|c| if r == c { "10 " } else { "0 " }).collect::<String>() + "\n").collect();
    let pairs = [(0, 2), (0, 3), (1, 3)];
    write(&s, "gt.log", &pairs.iter().map(|(i, j)| format!("{i} {j} 4\n{id}")).collect::<String>());
    let full: String = pairs.iter().map(|(i, j)| format!("{i} {j} 4\n{info6}")).collect();
    write(&s, "gt.info", info.unwrap_or(&full));
    write(&s, "r.log", &result.replace("ID", id));
    s
}

#[test]
fn registration_result_and_ground_truth_logs() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    let run = |result: &str, info: Option<&str>| {
        let s = eval_scene(d, result, info);
        (
            s.clone(),
            vec!["bench".to_string(), "registration".into(), s.display().to_string(), "--eval".into(), "r.log".into()],
        )
    };
    let (_, args) = run("0 2 4\nID", None);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = matchfuse(&args, d);
    assert_eq!(o.code, 0, "{}", o.stderr);
    for (result, want) in [
        ("0 9 4\nID", "r.log:1"),
        ("0 2 4\nID1 3 7\nID", "says 7 fragments"),
        ("0 2 4\nID0 2 4\nID", "listed twice"),
        ("3 3 4\nID", "i < j < n"),
        ("0 2 4\n1 0 0 0\n0 3 0 0\n0 0 1 0\n0 0 0 1\n", "not a rigid"),
    ] {
        let (_, args) = run(result, None);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        bad(&args, d, &["r.log", want]);
    }
    let (_, args) = run("0 2 4\nID", Some(""));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    bad(&args, d, &["gt.info", "no information matrix"]);
    let one: String = "0 2 4\n".to_string()
        + &(0..6)
            .map(|r| (0..6).map(|c| if r == c { "1 " } else { "0 " }).collect::<String>() + "\n")
            .collect::<String>();
    let (_, args) = run("0 2 4\nID", Some(&one));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    bad(&args, d, &["gt.info", "2 of 3 pairs have none"]);
}

#[test]
fn bundle_adjustment_problems_and_generation() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    bad(&["ba", "p.txt", "--generate", "5,1000000000000,3"], d, &["--generate", "MiB"]);
    assert!(!d.join("p.txt").exists());
    let o = matchfuse(&["ba", "p.txt", "--generate", "6,20,3"], d);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let text = std::fs::read_to_string(d.join("p.txt")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let with = |k: usize, new: String| {
        let mut l: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
        l[k] = new;
        l.join("\n")
    };
    let header: Vec<&str> = lines[0].split_whitespace().collect();
    let np: usize = header[0].parse().unwrap();
    let cases = [
        ("nanpose.txt", with(1, "0 1 0 0 0 nan 0 0".into()), "line 2"),
        ("nanlandmark.txt", with(np + 1, "0 nan 0".into()), &*format!("line {}", np + 2)),
        (
            "scale.txt",
            with(0, format!("{} {} {} {} -3", header[0], header[1], header[2], header[3])),
            "kernel scale -3",
        ),
        ("extra.txt", text.clone() + "0 0 0\n", "more lines than the header"),
        ("sigma.txt", with(lines.len() - 1, "0 0 0 0 1 0".into()), &*format!("line {}", lines.len())),
    ];
    for (name, body, want) in cases {
        write(d, name, &body);
        bad(&["ba", name, "--out", "poses.txt"], d, &[name, want]);
        assert!(!d.join("poses.txt").exists());
    }
    bad(&["ba", "p.txt", "--iterations", "-3"], d, &["--iterations", "-3"]);
}

/// A copy of the two-frame SUN3D sample with every depth pixel invalid.
fn invalid_depth_dataset(d: &Path) -> PathBuf {
    let ds = d.join("ds");
    copy_dir(&data("sun3d-2frag"), &ds);
    for e in std::fs::read_dir(ds.join("fragment-2-rgbd-frames")).unwrap().flatten() {
        if e.file_name().to_string_lossy().ends_with(".depth.png") {
            std::fs::write(e.path(), encode_png_u16(640, 480, &vec![0u16; 640 * 480]).unwrap()).unwrap();
        }
    }
    ds
}

#[test]
fn invalid_depth_everywhere_stops_before_writing() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    let ds = invalid_depth_dataset(d);
    bad(&["fuse", "ds", "--out", "m.ply"], d, &["ds", "empty"]);
    assert!(!d.join("m.ply").exists());
    write(d, "s.yaml", "source:\n  dataset:\n    path: ds\noutput: out\n");
    assert!(ds.is_dir());
    bad(&["run", "s.yaml"], d, &["ds: none of the 2 frames has a depth pixel"]);
    let left = tree(&d.join("out"));
    assert!(!left.iter().any(|f| f.starts_with("mesh") || f.contains("fragments/")), "{left:?}");
}

#[test]
fn flags_and_values() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    let ds = data("sun3d-2frag");
    let ds = ds.to_str().unwrap();
    bad(&["fuse", ds, "--out", "x.xyz"], d, &["x.xyz", ".ply or .obj"]);
    bad(&["fuse", ds, "--frames", "10..20"], d, &["--frames 10..20", "2 frames"]);
    bad(&["fuse", ds, "--voxel", "-1"], d, &["--voxel -1"]);
    bad(&["fuse", ds, "--trunc", "-0.01"], d, &["--trunc -0.01"]);
    bad(&["info", ds, "--samples", "0"], d, &["--samples 0"]);
    bad(&["check-poses", ds, "--every", "0"], d, &["--every 0"]);
    bad(&["check-poses", ds, "--tolerance", "-1"], d, &["--tolerance -1"]);
    let cloud = data("3dmatch-bench/3dmatch-test-2.5cm/sun3d-hotel_umd-maryland_hotel3/cloud_bin_28.ply");
    let cloud = cloud.to_str().unwrap();
    bad(&["register", cloud, cloud, "--pair", "0,1"], d, &["--pair", "--truth"]);
    bad(&["bench", "registration", ds, "--max-free-space", "-0.5"], d, &["--max-free-space -0.5"]);
    // Read-only output: the message names the path given, not our temporary.
    let e = bad(&["fuse", ds, "--out", "/proc/m.ply"], d, &["/proc/m.ply"]);
    assert!(!e.contains(".tmp-"), "{e}");
}

#[test]
fn poses_and_pose_overrides() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    let ds = d.join("ds");
    copy_dir(&data("sun3d-2frag"), &ds);
    // A missing pose file is named.
    std::fs::remove_file(ds.join("fragment-2-rgbd-frames/frame-003190.pose.txt")).unwrap();
    bad(&["fuse", "ds"], d, &["frame-003190", "no pose"]);
    bad(&["check-poses", "ds", "--gap", "1"], d, &["frame-003190"]);
    let o = matchfuse(&["info", "ds"], d);
    assert!(o.stdout.contains("1 of 2 frames have no pose"), "{}", o.stdout);
    // `--poses` logs: frames beyond the dataset and frames given twice.
    let id = "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
    write(d, "far.log", &format!("0 0 2\n{id}7 7 2\n{id}"));
    bad(&["check-poses", "ds", "--gap", "1", "--poses", "far.log"], d, &["far.log:6", "frame index 7"]);
    write(d, "twice.log", &format!("0 0 2\n{id}0 0 2\n{id}"));
    bad(&["check-poses", "ds", "--gap", "1", "--poses", "twice.log"], d, &["twice.log:6", "already has a pose"]);
    write(d, "pair.log", &format!("0 1 2\n{id}"));
    bad(&["check-poses", "ds", "--gap", "1", "--poses", "pair.log"], d, &["pair.log:1", "frame frame frames"]);
}

#[test]
fn configs_and_synthesis_sizes() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    write(d, "dup.yaml", "name: a\nsource:\n  synthetic:\n    seed: 1\n    frames: 10\nname: b\n");
    bad(&["check", "dup.yaml"], d, &["dup.yaml:6:1", "duplicate field `name`"]);
    write(d, "huge.yaml", "name: huge\nsource:\n  synthetic:\n    seed: 1\n    frames: 1000000000000\noutput: out\n");
    bad(&["check", "huge.yaml"], d, &["huge.yaml:5", "frames"]);
    bad(&["synth", "huge.yaml"], d, &["huge.yaml:5", "frames"]);
    assert!(!d.join("out").exists());
}

#[test]
fn reruns_sweep_what_a_killed_run_left() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    // Temporaries of a process that no longer exists (pid 0 never is one of
    // ours), and one of a live process (this test), which must stay.
    let out = d.join("out");
    std::fs::create_dir_all(out.join("stages")).unwrap();
    std::fs::create_dir_all(out.join(".fragments.partial-0")).unwrap();
    std::fs::write(out.join(".fragments.partial-0/cloud_bin_0.ply"), "x").unwrap();
    std::fs::write(out.join("stages/.ingest.key.tmp-0"), "x").unwrap();
    let live = out.join(format!(".mesh.ply.tmp-{}", std::process::id()));
    std::fs::write(&live, "x").unwrap();
    std::fs::write(out.join("notes.tmp-0"), "not ours").unwrap();
    let invalid = invalid_depth_dataset(d);
    assert!(invalid.is_dir());
    write(d, "s.yaml", "source:\n  dataset:\n    path: ds\noutput: out\n");
    let o = matchfuse(&["run", "s.yaml"], d);
    assert_eq!(o.code, 2, "{}", o.stderr);
    assert!(o.stderr.contains("removed 2 temporary"), "{}", o.stderr);
    assert!(!out.join(".fragments.partial-0").exists() && !out.join("stages/.ingest.key.tmp-0").exists());
    assert!(live.exists() && out.join("notes.tmp-0").exists());
}

#[test]
fn memory_budgets_refuse_before_allocating() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    let ds = data("sun3d-2frag");
    let scene = |budget: usize| {
        let name = format!("s{budget}.yaml");
        write(
            d,
            &name,
            &format!(
                "source:\n  dataset:\n    path: {}\noutput: out\noverrides:\n  tsdf: {{memory_budget_mb: {budget}}}\n",
                ds.display()
            ),
        );
        name
    };
    // 4 mm voxels over the two frames: a TSDF of about 250 MiB and a mesh of
    // about 290 MiB more.
    let s = scene(64);
    bad(
        &["fuse", &s, "--voxel", "0.004", "--trunc", "0.02", "--out", "m.ply"],
        d,
        &["the TSDF needs more than tsdf.memory_budget_mb = 64 MiB", "tsdf.voxel_size_m"],
    );
    let s = scene(320);
    bad(
        &["fuse", &s, "--voxel", "0.004", "--trunc", "0.02", "--out", "m.ply"],
        d,
        &["extracting the mesh needs more than tsdf.memory_budget_mb = 320 MiB"],
    );
    assert!(!d.join("m.ply").exists());
    // Under an address-space limit below the budget, that limit is the one
    // refused against, and named (no allocator abort).
    let o = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -v 1200000 && exec '{}' fuse '{}' --voxel 0.002 --trunc 0.01 --out m.ply",
            env!("CARGO_BIN_EXE_matchfuse"),
            ds.display()
        ))
        .current_dir(d)
        .env("MATCHFUSE_NO_PROGRESS", "1")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("left under the address-space limit (ulimit -v)"), "{err}");
    assert!(!d.join("m.ply").exists());
}
