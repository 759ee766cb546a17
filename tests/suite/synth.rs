//! The synthetic generator against its own ground truth: depth lands on the
//! mesh, noise matches its model, poses are consistent 30 frames apart,
//! trajectories revisit places, and the same seed gives the same bytes.

use super::common::tree;
use matchfuse::config::scene::SynthSpec;
use matchfuse::datasets::Dataset;
use matchfuse::geometry::mesh_distance::MeshDistance;
use matchfuse::io::ply::read_mesh;
use matchfuse::synth::{noise, render::Renderer, synthesize, SynthScene};
use nalgebra::Point3;

fn spec(yaml: &str) -> SynthSpec {
    yaml_serde::from_str(yaml).unwrap()
}

#[test]
fn noise_free_depth_backprojects_onto_gt_mesh() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    synthesize(&spec("seed: 21\nframes: 31\nnoise: none"), &dir).unwrap();
    let mesh = read_mesh(&std::fs::read(dir.join("gt_mesh.ply")).unwrap()).unwrap();
    let md = MeshDistance::new(&mesh.vertices, &mesh.triangles, 0.1);
    let ds = Dataset::open(&dir, None, None).unwrap();
    assert_eq!(ds.len(), 31);
    for i in [0, 30] {
        let f = ds.read_frame(i).unwrap();
        let pose = f.world_from_camera.unwrap();
        let w = f.width as usize;
        let mut d: Vec<f64> = f
            .depth_m
            .iter()
            .enumerate()
            .step_by(7)
            .filter(|(_, &z)| z > 0.0)
            .map(|(k, &z)| {
                let p = pose * Point3::from(ds.intrinsics.backproject((k % w) as f64, (k / w) as f64, z as f64));
                md.distance(&p.coords, 0.1)
            })
            .collect();
        assert!(d.len() > 20_000, "frame {i}: only {} valid samples", d.len());
        d.sort_by(|a, b| a.total_cmp(b));
        let median = d[d.len() / 2];
        assert!(median < 0.001, "frame {i}: median distance {median} m");
    }
}

#[test]
fn kinect_noise_spread_at_two_metres_matches_the_model() {
    let sc = SynthScene::new(&spec("seed: 22\nframes: 200\nnoise: kinect"));
    let r = Renderer::new(&sc.room);
    let (mut sum, mut n) = (0.0, 0usize);
    for i in (0..200).step_by(10) {
        let f = sc.render_frame(&r, i);
        for (k, (&z, &e)) in f.depth_m.iter().zip(&f.exact_depth_m).enumerate() {
            let _ = k;
            if z > 0.0 && (1.8..2.2).contains(&e) {
                let sigma = noise::predicted_sigma_m(e as f64);
                let err = (z - e) as f64 / sigma;
                if err.abs() < 5.0 {
                    sum += err * err;
                    n += 1;
                }
            }
        }
    }
    assert!(n > 50_000, "only {n} pixels at ~2 m");
    let ratio = (sum / n as f64).sqrt();
    assert!((ratio - 1.0).abs() < 0.2, "measured spread / predicted = {ratio:.3} over {n} pixels");
}

#[test]
fn depth_warped_thirty_frames_later_agrees() {
    // A hand-held-like speed (about 0.6°/frame, as in the real SUN3D sample).
    let sc = SynthScene::new(&spec("seed: 23\nframes: 600\nnoise: kinect\ntrajectory: {loops: 1.0}"));
    let r = Renderer::new(&sc.room);
    let k = sc.intrinsics;
    let w = k.width as usize;
    let (mut agree, mut total) = (0usize, 0usize);
    for i in (0..570).step_by(30) {
        let a = sc.render_frame(&r, i);
        let b = sc.render_frame(&r, i + 30);
        let j_from_i = sc.poses[i + 30].inverse() * sc.poses[i];
        for (idx, &d) in a.depth_m.iter().enumerate() {
            if d <= 0.0 {
                continue;
            }
            let q = j_from_i * Point3::from(k.backproject((idx % w) as f64, (idx / w) as f64, d as f64));
            let Some((u, v)) = k.project(&q.coords) else { continue };
            let Some(t) = k.pixel_index(u, v) else { continue };
            let db = b.depth_m[t];
            if db > 0.0 {
                total += 1;
                agree += usize::from((q.z - db as f64).abs() <= 0.05);
            }
        }
    }
    let frac = agree as f64 / total as f64;
    assert!(total > 1_000_000 && frac >= 0.95, "{:.2}% of {total} warped pixels within 5 cm", 100.0 * frac);
}

#[test]
fn trajectory_loops_and_has_wide_baselines() {
    let sc = SynthScene::new(&spec("seed: 24\nframes: 300\ntrajectory: {loops: 1.2}"));
    let p = &sc.poses;
    let far_apart =
        (0..p.len()).any(|i| (i..p.len()).any(|j| (p[i].translation.vector - p[j].translation.vector).norm() >= 1.0));
    assert!(far_apart, "no camera pairs >= 1 m apart");
    // A revisit: a frame far later in time, near in space and view direction.
    let revisit = (0..50).any(|i| {
        (200..p.len()).any(|j| {
            let rel = p[i].inverse() * p[j];
            rel.translation.vector.norm() < 0.3 && rel.rotation.angle().to_degrees() < 25.0
        })
    });
    assert!(revisit, "the trajectory never returns to its start");
    for q in p {
        assert!((q.translation.z - 1.5).abs() < 0.1, "human height");
    }
    assert!((8..=14).contains(&sc.room.furniture.len()), "{:?}", sc.room.furniture);
}

#[test]
fn camera_sees_no_closer_than_the_sensor_minimum_mostly() {
    let sc = SynthScene::new(&spec("seed: 25\nframes: 120"));
    let r = Renderer::new(&sc.room);
    for i in (0..120).step_by(20) {
        let f = sc.render_frame(&r, i);
        let valid = f.depth_m.iter().filter(|&&d| d > 0.0).count();
        assert!(valid as f64 > 0.6 * f.depth_m.len() as f64, "frame {i}: only {valid} valid depth pixels");
    }
}

#[test]
fn same_seed_same_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let s = spec("seed: 26\nframes: 3\ncamera: {width: 160, height: 120, fx: 131.25, fy: 131.25, cx: 79.5, cy: 59.5}");
    synthesize(&s, &tmp.path().join("a")).unwrap();
    synthesize(&s, &tmp.path().join("b")).unwrap();
    let ta = tree(&tmp.path().join("a"));
    assert_eq!(ta, tree(&tmp.path().join("b")));
    assert!(
        ta.contains(&"gt_mesh.ply".to_string()) && ta.contains(&"seq-01/frame-000002.depth.png".to_string()),
        "{ta:?}"
    );
    for f in &ta {
        assert_eq!(
            std::fs::read(tmp.path().join("a").join(f)).unwrap(),
            std::fs::read(tmp.path().join("b").join(f)).unwrap(),
            "{f} differs"
        );
    }
    let other = {
        synthesize(
            &spec("seed: 27\nframes: 3\ncamera: {width: 160, height: 120, fx: 131.25, fy: 131.25, cx: 79.5, cy: 59.5}"),
            &tmp.path().join("c"),
        )
        .unwrap();
        std::fs::read(tmp.path().join("c/seq-01/frame-000000.color.png")).unwrap()
    };
    assert_ne!(other, std::fs::read(tmp.path().join("a/seq-01/frame-000000.color.png")).unwrap());
}
