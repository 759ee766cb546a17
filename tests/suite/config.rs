//! Config loading and validation: one test per rule, location reporting,
//! all-at-once collection, and every shipped YAML loads.

use super::common::repo;
use matchfuse::config::{load_pipeline, load_scene};
use matchfuse::error::ConfigIssue;
use matchfuse::Error;
use std::path::{Path, PathBuf};

const BASE: &str = "name: t
source:
  synthetic:
    seed: 3
    frames: 10
    camera:
      width: 64
      height: 48
      fx: 50.0
      fy: 50.0
      cx: 31.5
      cy: 23.5
    room:
      width_m: 4.0
      length_m: 3.5
      height_m: 2.6
    trajectory:
      height_m: 1.5
frames:
  start: 0
  stride: 1
output: out
overrides:
  fragment:
    frames: 50
";

/// Write BASE with `patch` deep-merged into it; return the file.
fn scene_with(dir: &Path, patch: &str) -> PathBuf {
    let mut v: yaml_serde::Value = yaml_serde::from_str(BASE).unwrap();
    let p: yaml_serde::Value = yaml_serde::from_str(patch).unwrap();
    matchfuse::config::yaml::merge(&mut v, p);
    let path = dir.join("scene.yaml");
    std::fs::write(&path, yaml_serde::to_string(&v).unwrap()).unwrap();
    path
}

fn issues_of(patch: &str) -> Vec<ConfigIssue> {
    let tmp = tempfile::tempdir().unwrap();
    let path = scene_with(tmp.path(), patch);
    match load_scene(&path) {
        Err(Error::Config(e)) => e.0,
        Err(other) => panic!("expected config errors, got {other}"),
        Ok(_) => Vec::new(),
    }
}

/// The patch breaks the rule whose message contains `want` (a patch may
/// break coupled rules too), and every issue names a line.
fn assert_rule(patch: &str, want: &str) {
    let issues = issues_of(patch);
    let msgs: Vec<String> = issues.iter().map(|i| i.to_string()).collect();
    assert!(msgs.iter().any(|m| m.contains(want)), "{patch}: no issue contains `{want}`: {msgs:#?}");
    assert!(issues.iter().all(|i| i.line.is_some()), "an issue without a line: {msgs:#?}");
}

#[test]
fn base_scene_is_valid() {
    assert!(issues_of("{}").is_empty());
}

macro_rules! rule {
    ($name:ident, $patch:expr, $want:expr) => {
        #[test]
        fn $name() {
            assert_rule($patch, $want);
        }
    };
}

// Pipeline rules (set through the scene's overrides).
rule!(ingest_depth_min_positive, "overrides: {ingest: {depth_min_m: 0.0}}", "ingest.depth_min_m = 0: must be > 0");
rule!(
    ingest_depth_max_positive,
    "overrides: {ingest: {depth_min_m: -1.0, depth_max_m: -0.5}}",
    "ingest.depth_max_m = -0.5: must be > 0"
);
rule!(
    ingest_depth_min_below_max,
    "overrides: {ingest: {depth_min_m: 3.0, depth_max_m: 2.0}}",
    "ingest.depth_min_m = 3: must be < ingest.depth_max_m (2)"
);
rule!(
    fragment_frames_at_least_two,
    "overrides: {fragment: {frames: 0}}",
    "fragment.frames = 0: must be in [2, 100000]"
);
rule!(
    fragment_overlap_below_frames,
    "overrides: {fragment: {frames: 10, overlap: 10}}",
    "fragment.overlap = 10: must be < fragment.frames (10)"
);
rule!(
    refine_needs_some_iterations,
    "overrides: {refine: {iterations: [0, 0]}}",
    "refine.iterations = [0, 0]: each level takes 0 to 100 iterations, and at least one level some"
);
rule!(refine_rounds_bounded, "overrides: {refine: {rounds: 11}}", "refine.rounds = 11: must be in [0, 10]");
rule!(
    refine_truncation_above_voxel,
    "overrides: {refine: {voxel_size_m: 0.01, truncation_m: 0.005}}",
    "refine.truncation_m = 0.005: must be > refine.voxel_size_m (0.01)"
);
rule!(
    tsdf_voxel_positive,
    "overrides: {tsdf: {voxel_size_m: -0.01, truncation_m: 0.03}}",
    "tsdf.voxel_size_m = -0.01: must be > 0"
);
rule!(
    tsdf_truncation_positive,
    "overrides: {tsdf: {voxel_size_m: -0.01, truncation_m: -0.03}}",
    "tsdf.truncation_m = -0.03: must be > 0"
);
rule!(
    tsdf_truncation_above_voxel,
    "overrides: {tsdf: {voxel_size_m: 0.01, truncation_m: 0.005}}",
    "tsdf.truncation_m = 0.005: must be > tsdf.voxel_size_m (0.01)"
);
rule!(
    keypoints_bounded,
    "overrides: {features: {keypoints: 100000000}}",
    "features.keypoints = 100000000: must be in [50, 1000000]"
);
rule!(tsdf_max_weight_at_least_one, "overrides: {tsdf: {max_weight: 0.5}}", "tsdf.max_weight = 0.5: must be >= 1");
rule!(
    tsdf_memory_budget,
    "overrides: {tsdf: {memory_budget_mb: 1}}",
    "tsdf.memory_budget_mb = 1: must be in [16, 1073741824]"
);
// Scene rules.
rule!(name_without_separators, "name: a/b", "name = \"a/b\": must be non-empty without path separators");
rule!(frames_stride_at_least_one, "frames: {stride: 0}", "frames.stride = 0: must be >= 1");
rule!(frames_end_after_start, "frames: {start: 5, end: 5}", "frames.end = 5: must be > frames.start (5)");
rule!(
    intrinsics_fx_positive,
    "intrinsics: {fx: 0.0, fy: 500.0, cx: 320.0, cy: 240.0}",
    "intrinsics.fx = 0: must be > 0"
);
rule!(
    intrinsics_fy_positive,
    "intrinsics: {fx: 500.0, fy: -1.0, cx: 320.0, cy: 240.0}",
    "intrinsics.fy = -1: must be > 0"
);
rule!(
    intrinsics_cx_non_negative,
    "intrinsics: {fx: 500.0, fy: 500.0, cx: -3.0, cy: 240.0}",
    "intrinsics.cx = -3: must be >= 0"
);
rule!(
    intrinsics_cy_non_negative,
    "intrinsics: {fx: 500.0, fy: 500.0, cx: 3.0, cy: -2.0}",
    "intrinsics.cy = -2: must be >= 0"
);
rule!(
    synth_frames_at_least_two,
    "source: {synthetic: {frames: 1}}",
    "source.synthetic.frames = 1: must be in [2, 100000]"
);
rule!(
    synth_frames_at_most_a_hundred_thousand,
    "source: {synthetic: {frames: 1000000000000}}",
    "source.synthetic.frames = 1000000000000: must be in [2, 100000]"
);
rule!(
    synth_width_range,
    "source: {synthetic: {camera: {width: 8}}}",
    "source.synthetic.camera.width = 8: must be in [16, 4096]"
);
rule!(
    synth_height_range,
    "source: {synthetic: {camera: {height: 5000}}}",
    "source.synthetic.camera.height = 5000: must be in [16, 4096]"
);
rule!(synth_fx_positive, "source: {synthetic: {camera: {fx: 0.0}}}", "source.synthetic.camera.fx = 0: must be > 0");
rule!(synth_fy_positive, "source: {synthetic: {camera: {fy: -5.0}}}", "source.synthetic.camera.fy = -5: must be > 0");
rule!(
    synth_cx_inside,
    "source: {synthetic: {camera: {cx: 100.0}}}",
    "source.synthetic.camera.cx = 100: must be in [0, camera.width = 64]"
);
rule!(
    synth_cy_inside,
    "source: {synthetic: {camera: {cy: -1.0}}}",
    "source.synthetic.camera.cy = -1: must be in [0, camera.height = 48]"
);
rule!(
    synth_depth_min_positive,
    "source: {synthetic: {camera: {depth_min_m: 0.0}}}",
    "source.synthetic.camera.depth_min_m = 0: must be > 0"
);
rule!(
    synth_depth_min_below_max,
    "source: {synthetic: {camera: {depth_min_m: 5.0, depth_max_m: 4.0}}}",
    "source.synthetic.camera.depth_min_m = 5: must be < source.synthetic.camera.depth_max_m (4)"
);
rule!(
    synth_depth_max_fits_uint16,
    "source: {synthetic: {camera: {depth_max_m: 70.0}}}",
    "source.synthetic.camera.depth_max_m = 70: must be <= 65"
);
rule!(
    room_width_range,
    "source: {synthetic: {room: {width_m: 1.0}}}",
    "source.synthetic.room.width_m = 1: must be in [2.5, 30]"
);
rule!(
    room_length_range,
    "source: {synthetic: {room: {length_m: 31.0}}}",
    "source.synthetic.room.length_m = 31: must be in [2.5, 30]"
);
rule!(
    room_height_range,
    "source: {synthetic: {room: {height_m: 1.5}, trajectory: {height_m: 1.0}}}",
    "source.synthetic.room.height_m = 1.5: must be in [2, 10]"
);
rule!(
    room_furniture_max_range,
    "source: {synthetic: {room: {furniture_min: 1, furniture_max: 41}}}",
    "source.synthetic.room.furniture_max = 41: must be in [0, 40]"
);
rule!(
    room_furniture_min_below_max,
    "source: {synthetic: {room: {furniture_min: 9, furniture_max: 8}}}",
    "source.synthetic.room.furniture_min = 9: must be <= room.furniture_max (8)"
);
rule!(
    trajectory_loops_range,
    "source: {synthetic: {trajectory: {loops: 0.0}}}",
    "source.synthetic.trajectory.loops = 0: must be in (0, 20]"
);
rule!(
    trajectory_height_below_ceiling,
    "source: {synthetic: {trajectory: {height_m: 2.5}}}",
    "source.synthetic.trajectory.height_m = 2.5: must be in (0.2, room.height_m - 0.2 = 2.40)"
);
rule!(
    trajectory_radius_range,
    "source: {synthetic: {trajectory: {radius_fraction: 0.9}}}",
    "source.synthetic.trajectory.radius_fraction = 0.9: must be in (0, 0.8)"
);
rule!(
    trajectory_look_around_range,
    "source: {synthetic: {trajectory: {look_around_deg: 100.0}}}",
    "source.synthetic.trajectory.look_around_deg = 100: must be in [0, 90]"
);
rule!(
    trajectory_pitch_range,
    "source: {synthetic: {trajectory: {pitch_deg: -80.0}}}",
    "source.synthetic.trajectory.pitch_deg = -80: must be in [-60, 60]"
);
rule!(
    source_needs_one_kind,
    "source: {dataset: {path: /tmp}}",
    "source = dataset + synthetic: must have exactly one of"
);
rule!(
    dataset_path_must_exist,
    "source: {synthetic: null, dataset: {path: /nonexistent/matchfuse-data}}",
    "source.dataset.path = /nonexistent/matchfuse-data: no such folder"
);

#[test]
fn every_violation_is_reported_at_once_with_lines() {
    let issues = issues_of(
        "overrides: {fragment: {frames: 1}, tsdf: {voxel_size_m: 0.05, truncation_m: 0.01}}\nframes: {stride: 0}",
    );
    assert_eq!(issues.len(), 3, "{issues:?}");
    let text: Vec<String> = issues.iter().map(|i| i.to_string()).collect();
    assert!(text.iter().any(|t| t.contains("fragment.frames = 1")));
    assert!(text.iter().any(|t| t.contains("tsdf.truncation_m = 0.01")));
    assert!(text.iter().any(|t| t.contains("frames.stride = 0")));
    assert!(issues.iter().all(|i| i.line.is_some()));
}

#[test]
fn unknown_key_names_file_line_and_column() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("s.yaml");
    std::fs::write(&p, "name: x\nsource:\n  synthetic:\n    seed: 1\n    rooom: {}\n").unwrap();
    let e = load_scene(&p).unwrap_err();
    let Error::Config(c) = &e else { panic!("{e}") };
    assert_eq!(c.0[0].line, Some(5), "{e}");
    assert!(e.to_string().contains("unknown field `rooom`"), "{e}");
    assert!(e.to_string().contains("s.yaml:5:"), "{e}");
}

#[test]
fn unknown_key_in_overrides_is_located_in_the_scene() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("s.yaml");
    std::fs::write(&p, "source:\n  synthetic:\n    seed: 1\noverrides:\n  tsdf:\n    trunk: 0.04\n").unwrap();
    let e = load_scene(&p).unwrap_err().to_string();
    assert!(e.contains("s.yaml:6:5") && e.contains("unknown field `trunk`") && e.contains("overrides.tsdf"), "{e}");
}

#[test]
fn wrong_type_names_field() {
    let issues = issues_of("overrides: {tsdf: {voxel_size_m: small}}");
    assert!(
        issues[0].message.contains("tsdf.voxel_size_m") && issues[0].message.contains("invalid type"),
        "{:?}",
        issues
    );
}

#[test]
fn unknown_descriptor_lists_the_choices() {
    let issues = issues_of("overrides: {features: {descriptor: sift}}");
    let m = &issues[0].message;
    assert!(
        m.contains("features.descriptor") && m.contains("`sift`") && m.contains("`3dmatch`, `fpfh`, `spin`"),
        "{issues:?}"
    );
    assert!(issues[0].line.is_some(), "{issues:?}");
}

#[test]
fn missing_source_is_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("s.yaml");
    std::fs::write(&p, "name: x\n").unwrap();
    let e = load_scene(&p).unwrap_err().to_string();
    assert!(e.contains("s.yaml") && e.contains("missing field `source`"), "{e}");
}

#[test]
fn pipeline_file_errors_point_into_the_pipeline_file() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("p.yaml"), "tsdf:\n  voxel_size_m: 0.05\n  truncation_m: 0.02\n").unwrap();
    let p = tmp.path().join("s.yaml");
    std::fs::write(&p, "source:\n  synthetic:\n    seed: 1\npipeline: p.yaml\n").unwrap();
    let e = load_scene(&p).unwrap_err();
    let Error::Config(c) = &e else { panic!("{e}") };
    assert!(c.0[0].file.ends_with("p.yaml") && c.0[0].line == Some(3), "{e}");
    assert!(load_pipeline(&tmp.path().join("p.yaml")).is_err());
}

#[test]
fn overrides_change_only_named_fields() {
    let tmp = tempfile::tempdir().unwrap();
    let s = load_scene(&scene_with(tmp.path(), "overrides: {tsdf: {voxel_size_m: 0.01, truncation_m: 0.04}}")).unwrap();
    assert_eq!(s.pipeline.tsdf.voxel_size_m, 0.01);
    assert_eq!(s.pipeline.tsdf.max_weight, 128.0);
    assert_eq!(s.pipeline.fragment.frames, 50);
}

/// Every YAML under configs/ and scenes/ loads and validates. Scenes of the
/// real samples point at `../shared/data`, which only developers have: for
/// them a missing dataset folder is the one acceptable issue.
#[test]
fn every_shipped_yaml_loads() {
    let mut n = 0;
    for entry in walk(&repo("configs")) {
        // Training configs (configs/train*.yaml) are not pipeline configs.
        if entry.file_name().is_some_and(|f| f.to_string_lossy().starts_with("train")) {
            let t = matchfuse::nn::train::load_config(&entry).unwrap_or_else(|e| panic!("{}: {e}", entry.display()));
            for s in t.scenes.iter().chain(&t.validation_scenes) {
                assert!(s.is_file(), "{}: scene {} missing", entry.display(), s.display());
                assert!(!s.to_string_lossy().contains("test"), "training on a test scene: {}", s.display());
            }
        } else {
            load_pipeline(&entry).unwrap_or_else(|e| panic!("{}: {e}", entry.display()));
        }
        n += 1;
    }
    for entry in walk(&repo("scenes")) {
        match load_scene(&entry) {
            Ok(_) => {}
            Err(Error::Config(c))
                if c.0.iter().all(|i| i.field == "source.dataset.path" && i.message.contains("no such folder")) => {}
            Err(e) => panic!("{}: {e}", entry.display()),
        }
        n += 1;
    }
    assert!(n >= 10, "only {n} YAML files found");
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else if p.extension().is_some_and(|x| x == "yaml" || x == "yml") {
            out.push(p);
        }
    }
    out
}

/// Key paths (`tracking.photometric_weight`) of a nested JSON object.
fn key_paths(v: &serde_json::Value, prefix: &str, out: &mut Vec<String>) {
    if let serde_json::Value::Object(m) = v {
        for (k, x) in m {
            let p = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            if x.is_object() {
                key_paths(x, &p, out);
            } else {
                out.push(p);
            }
        }
    }
}

/// The defaults live in `configs/default.yaml`: it names every field, its
/// values are the ones `PipelineConfig::default()` gives (what a section a
/// file leaves out takes, and what `fuse` without a scene takes), and the
/// README's config table states the same values.
#[test]
fn the_built_in_yaml_the_code_and_the_readme_give_the_same_defaults() {
    use matchfuse::config::pipeline::{PipelineConfig, DEFAULT_PIPELINE_YAML};
    let parsed: PipelineConfig = yaml_serde::from_str(DEFAULT_PIPELINE_YAML).unwrap();
    let code = PipelineConfig::default();
    assert_eq!(parsed, code, "configs/default.yaml and the code's Default impls disagree");
    let (mut written, mut fields) = (Vec::new(), Vec::new());
    key_paths(&yaml_serde::from_str(DEFAULT_PIPELINE_YAML).unwrap(), "", &mut written);
    let code = serde_json::to_value(&code).unwrap();
    key_paths(&code, "", &mut fields);
    written.sort();
    fields.sort();
    assert_eq!(written, fields, "configs/default.yaml must write out every field");

    let readme = std::fs::read_to_string(repo("README.md")).unwrap();
    let start = readme.find("| section | field | default | rule |").expect("README config table");
    let mut seen = Vec::new();
    for row in readme[start..].lines().skip(2).take_while(|l| l.starts_with('|')) {
        let cells: Vec<&str> = row.trim_matches('|').split(" | ").map(str::trim).collect();
        let section = cells[0].trim_matches('`');
        let names: Vec<&str> = cells[1].split(", ").map(|s| s.trim_matches('`')).collect();
        let values = split_top_level(cells[2]);
        assert_eq!(
            names.len(),
            values.len(),
            "README row {section}: {} fields, {} defaults",
            names.len(),
            values.len()
        );
        for (name, text) in names.iter().zip(&values) {
            let want = &code[section][*name];
            assert!(!want.is_null(), "README names {section}.{name}, which the config does not have");
            assert!(same_value(text, want), "README says {section}.{name} = {text}, the default is {want}");
            seen.push(format!("{section}.{name}"));
        }
    }
    seen.sort();
    assert_eq!(seen, fields, "the README's config table must list every field");
}

/// `a, [1, 2], b` → `["a", "[1, 2]", "b"]`.
fn split_top_level(s: &str) -> Vec<String> {
    let (mut out, mut cur, mut depth) = (Vec::new(), String::new(), 0);
    for ch in s.chars() {
        match ch {
            '[' => depth += 1,
            ']' => depth -= 1,
            ',' if depth == 0 => {
                out.push(cur.trim().to_string());
                cur.clear();
                continue;
            }
            _ => {}
        }
        cur.push(ch);
    }
    out.push(cur.trim().to_string());
    out
}

/// A README default (`0.05`, `` `auto` ``, `[6, 10, 20]`, `true`, "shipped
/// model" for the built-in weights) against the config's value.
fn same_value(text: &str, v: &serde_json::Value) -> bool {
    match v {
        serde_json::Value::Number(n) => text.parse::<f64>().is_ok_and(|t| (t - n.as_f64().unwrap()).abs() < 1e-12),
        serde_json::Value::Bool(b) => text == b.to_string(),
        serde_json::Value::String(s) if s.is_empty() => text == "shipped model",
        serde_json::Value::String(s) => text == format!("`{s}`"),
        serde_json::Value::Array(a) => {
            let body = text.strip_prefix('[').and_then(|t| t.strip_suffix(']')).unwrap_or(text).trim();
            let inner = if body.is_empty() { Vec::new() } else { split_top_level(body) };
            inner.len() == a.len() && inner.iter().zip(a).all(|(t, x)| same_value(t, x))
        }
        _ => false,
    }
}
