//! TSDF fusion, marching cubes, mesh I/O, tracking and the fragment stage
//! against ground truth.

use super::common::{data, matchfuse};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use matchfuse::config::pipeline::PipelineConfig;
use matchfuse::config::scene::SynthSpec;
use matchfuse::datasets::Dataset;
use matchfuse::fusion::fuse_frames;
use matchfuse::geometry::mesh_distance::MeshDistance;
use matchfuse::io::ply::read_mesh;
use matchfuse::synth::synthesize;
use matchfuse::tsdf::{marching_cubes, TsdfParams};
use nalgebra::Point3;

fn spec(yaml: &str) -> SynthSpec {
    yaml_serde::from_str(yaml).unwrap()
}

fn params(voxel: f64, trunc: f64) -> TsdfParams {
    let c = PipelineConfig::default();
    TsdfParams { voxel_size_m: voxel, truncation_m: trunc, ..TsdfParams::from_config(&c.tsdf, &c.ingest) }
}

#[test]
fn fused_noise_free_mesh_lies_on_and_covers_the_ground_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    synthesize(&spec("seed: 41\nframes: 20\nnoise: none"), &dir).unwrap();
    let ds = Dataset::open(&dir, None, None).unwrap();
    let frames: Vec<usize> = (0..ds.len()).collect();
    let poses: Vec<_> = frames.iter().map(|&i| ds.read_frame(i).unwrap().world_from_camera.unwrap()).collect();
    let voxel = 0.006;
    let (vol, _) = fuse_frames(&ds, &frames, &poses, params(voxel, 0.03), None).unwrap();
    let mesh = marching_cubes::extract(&vol);
    assert!(mesh.vertices.len() > 50_000);
    // Accuracy: vertices against gt_mesh.ply.
    let gt = read_mesh(&std::fs::read(dir.join("gt_mesh.ply")).unwrap()).unwrap();
    let md = MeshDistance::new(&gt.vertices, &gt.triangles, 0.1);
    let mut d: Vec<f64> =
        mesh.vertices.iter().step_by(13).map(|v| md.distance(&Point3::from(*v).coords.cast::<f64>(), 0.2)).collect();
    d.sort_by(|a, b| a.total_cmp(b));
    let median = d[d.len() / 2];
    assert!(median < 0.5 * voxel, "median vertex distance {median} m (voxel {voxel})");
    // Completeness: surface points seen by the cameras (back-projected
    // exact depth) with a mesh vertex within 1.5 voxels.
    let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&mesh.vertices).unwrap();
    let (mut seen, mut covered) = (0usize, 0usize);
    for (n, &i) in frames.iter().enumerate().step_by(4) {
        let f = ds.read_frame(i).unwrap();
        let w = f.width as usize;
        for (k, &z) in f.depth_m.iter().enumerate().step_by(11) {
            if !(0.3..=6.0).contains(&z) {
                continue;
            }
            let p = poses[n] * Point3::from(ds.intrinsics.backproject((k % w) as f64, (k / w) as f64, z as f64));
            let q = [p.x as f32, p.y as f32, p.z as f32];
            let d2 = tree.query(&q).nearest_one::<SquaredEuclidean<f32>>().execute().distance;
            seen += 1;
            covered += usize::from(d2.sqrt() <= 1.5 * voxel as f32);
        }
    }
    let completeness = covered as f64 / seen as f64;
    assert!(completeness >= 0.95, "completeness {completeness:.3} over {seen} seen points");
}

fn ate(ds: &Dataset, frames: &[usize], poses: &[matchfuse::geometry::Pose]) -> (f64, f64) {
    let gt: Vec<_> = frames.iter().map(|&i| ds.read_frame(i).unwrap().world_from_camera.unwrap()).collect();
    let g0 = gt[0].inverse();
    let e: Vec<f64> = poses.iter().zip(&gt).map(|(p, g)| ((g0 * g).inverse() * p).translation.vector.norm()).collect();
    (e.iter().sum::<f64>() / e.len() as f64, e.iter().cloned().fold(0.0, f64::max))
}

/// Frame-to-model tracking on a noisy held-out-style sequence: a 50-frame
/// fragment stays within 1 cm mean / 2 cm max of the ground truth.
#[test]
fn tracking_a_noisy_fragment() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    // 50 frames at the speed of a 600-frame loop (about 0.6°/frame, hand-held-like).
    synthesize(&spec("seed: 42\nframes: 50\nnoise: kinect\ntrajectory: {loops: 0.083333}"), &dir).unwrap();
    let ds = Dataset::open(&dir, None, None).unwrap();
    let frames: Vec<usize> = (0..50).collect();
    let c = PipelineConfig::default();
    let tr =
        matchfuse::tracking::track_sequence(&ds, &frames, &c.tracking, TsdfParams::from_config(&c.tsdf, &c.ingest))
            .unwrap();
    assert!(tr.failed.is_empty(), "failed frames: {:?}", tr.frames.iter().filter(|f| !f.ok).collect::<Vec<_>>());
    let (mean, max) = ate(&ds, &frames, &tr.poses);
    assert!(mean < 0.01 && max < 0.02, "ATE mean {mean} max {max}");
}

/// Frame refinement after BA: the second half of a sequence bent away from
/// the truth (a growing offset and turn, as tracking bends a fragment) and
/// re-aligned to the model fused from every frame at its current pose, bent
/// ones included, comes back towards the truth while the first half stays;
/// with a tight move limit the bent frames keep their poses instead.
#[test]
fn refinement_unbends_frames_against_the_global_model() {
    use matchfuse::config::pipeline::RefineConfig;
    use matchfuse::geometry::Pose;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    synthesize(&spec("seed: 43\nframes: 30\nnoise: kinect\ntrajectory: {loops: 0.05}"), &dir).unwrap();
    let ds = Dataset::open(&dir, None, None).unwrap();
    let frames: Vec<usize> = (0..30).collect();
    let truth: Vec<Pose> = frames.iter().map(|&i| ds.pose(i).unwrap().unwrap()).collect();
    let bend = |n: usize| {
        let s = n.saturating_sub(14) as f64 / 15.0; // 0 for the first half, up to 1
        Pose::from_parts(
            Translation3::from(Vector3::new(0.02, -0.01, 0.015) * s),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), (0.8 * s).to_radians()),
        )
    };
    let poses: Vec<Pose> = truth.iter().enumerate().map(|(n, t)| t * bend(n)).collect();
    let err = |ps: &[Pose], r: std::ops::Range<usize>| {
        r.clone().map(|n| (truth[n].inverse() * ps[n]).translation.vector.norm()).sum::<f64>() / r.len() as f64
    };
    let before = err(&poses, 15..30);
    assert!(before > 0.01, "bend {before}");
    let c = PipelineConfig::default();
    let cfg = RefineConfig::default();
    let p = TsdfParams { voxel_size_m: cfg.voxel_size_m, truncation_m: cfg.truncation_m, ..params(0.006, 0.03) };
    let mut current = poses.clone();
    for _ in 0..2 {
        let (model, _) = fuse_frames(&ds, &frames, &current, p, None).unwrap();
        let (next, summary) =
            matchfuse::tracking::refine::realign(&ds, model, &frames, &current, &c.tracking, &cfg, None).unwrap();
        assert_eq!(summary.refined, 30, "{:?}", summary.kept);
        current = next;
    }
    let after = err(&current, 15..30);
    let first_half = err(&current, 0..15);
    let ate = |ps: &[Pose]| matchfuse::eval::trajectory_error(ps, &truth).unwrap().ate_rmse_m;
    let (ate_before, ate_after) = (ate(&poses), ate(&current));
    assert!(after < 0.3 * before, "bent half: {before} m before, {after} m after");
    // The bent frames blur the model the first half is aligned to as well,
    // so it gives way by millimetres; up to a rigid motion the whole improves.
    assert!(first_half < 0.005, "first half moved off the truth: {first_half} m");
    assert!(ate_after < 0.2 * ate_before, "ATE {ate_before} m before, {ate_after} m after");
    // A 2 mm limit: the most bent frames would move farther and keep their poses.
    let tight = RefineConfig { max_move_m: 0.002, ..cfg };
    let (model, _) = fuse_frames(&ds, &frames, &poses, p, None).unwrap();
    let (next, summary) =
        matchfuse::tracking::refine::realign(&ds, model, &frames, &poses, &c.tracking, &tight, None).unwrap();
    let kept: Vec<usize> = summary.kept.iter().map(|k| k.frame).collect();
    assert!((25..30).all(|n| kept.contains(&n)), "refused: {:?}", summary.kept);
    assert!(summary.kept.iter().all(|k| k.reason.contains("jump")), "{:?}", summary.kept);
    assert!(kept.iter().all(|&n| next[n] == poses[n]), "a refused frame keeps its pose");
    assert_eq!(summary.refined + kept.len(), 30);
}

/// Depth agreement across fragments: high for the true poses and the same
/// after any rigid motion of the whole trajectory, low when one fragment is
/// misplaced by 5 cm along its cameras' view (a move along the surfaces the
/// depth hardly sees); pairs inside one fragment are left out.
#[test]
fn depth_agreement_across_fragments_sees_a_misplaced_fragment() {
    use matchfuse::consistency::cross_fragment_agreement;
    use matchfuse::geometry::Pose;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    synthesize(&spec("seed: 44\nframes: 20\nnoise: kinect\ntrajectory: {loops: 0.03}"), &dir).unwrap();
    let ds = Dataset::open(&dir, None, None).unwrap();
    let frames: Vec<usize> = (0..20).collect();
    let fragment: Vec<usize> = (0..20).map(|n| n / 10).collect();
    let truth: Vec<Pose> = frames.iter().map(|&i| ds.pose(i).unwrap().unwrap()).collect();
    let moved: Vec<Pose> = truth.iter().map(|t| Pose::rotation(nalgebra::Vector3::new(0.1, 0.3, -0.2)) * t).collect();
    let misplaced: Vec<Pose> = truth
        .iter()
        .enumerate()
        .map(|(n, t)| if n < 10 { *t } else { t * Pose::translation(0.0, 0.0, 0.05) })
        .collect();
    let a = cross_fragment_agreement(&ds, &frames, &fragment, &[&truth, &moved, &misplaced], 2, 0.02).unwrap();
    assert_eq!(a.pairs, 2 * 5 * 5, "ordered pairs of sampled frames from different fragments");
    let [t, m, x] = [a.fractions[0], a.fractions[1], a.fractions[2]];
    assert!(t > 0.9, "true poses {t}");
    assert!((t - m).abs() < 1e-3, "a rigid motion of everything changed it: {t} against {m}");
    assert!(x < 0.6 * t, "a fragment 5 cm off: {x} against {t}");
}

/// TUM fr1/xyz case_1 against motion capture: relative pose error < 1 cm, < 1°.
#[test]
fn tracking_real_tum_pair() {
    let ds = Dataset::open(&data("tum-fr1-pairs"), None, None).unwrap();
    let mut c = PipelineConfig::default();
    c.ingest.depth_max_m = 4.0;
    let tr =
        matchfuse::tracking::track_sequence(&ds, &[0, 1], &c.tracking, TsdfParams::from_config(&c.tsdf, &c.ingest))
            .unwrap();
    assert!(tr.failed.is_empty());
    let g0 = ds.read_frame(0).unwrap().world_from_camera.unwrap();
    let g1 = ds.read_frame(1).unwrap().world_from_camera.unwrap();
    let e = (g0.inverse() * g1).inverse() * tr.poses[1];
    let (t, r) = (e.translation.vector.norm(), e.rotation.angle().to_degrees());
    assert!(t < 0.01 && r < 1.0, "RPE {t} m, {r} deg");
}

#[test]
fn fragments_command_writes_fragments() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(
        tmp.path().join("s.yaml"),
        "name: frag\nsource:\n  synthetic:\n    seed: 43\n    frames: 40\n    camera: {width: 320, height: 240, fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5}\n    trajectory: {loops: 0.1}\noutput: out\noverrides:\n  fragment: {frames: 20}\n",
    )
    .unwrap();
    let o = matchfuse(&["fragments", "s.yaml"], tmp.path());
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(o.stdout.contains("2 fragments of 20 frames"), "{}", o.stdout);
    let d = tmp.path().join("out/fragments");
    for k in 0..2 {
        let cloud = read_mesh(&std::fs::read(d.join(format!("cloud_bin_{k}.ply"))).unwrap()).unwrap();
        assert!(cloud.vertices.len() > 1000 && cloud.triangles.is_empty());
        let mesh = read_mesh(&std::fs::read(d.join(format!("mesh_{k}.ply"))).unwrap()).unwrap();
        assert!(mesh.triangles.len() > 1000 && mesh.normals.len() == mesh.vertices.len());
        let log = matchfuse::io::trajectory::read_log(&d.join(format!("fragment_{k}.log"))).unwrap();
        assert_eq!(log.len(), 20);
    }
    // Base poses: chained tracking against the ground truth of the fragments' first frames.
    let bases = matchfuse::io::trajectory::read_log(&d.join("fragments.log")).unwrap();
    assert_eq!(bases.len(), 2);
    let ds = Dataset::open(&tmp.path().join("out/sequence"), None, None).unwrap();
    let g0 = ds.read_frame(0).unwrap().world_from_camera.unwrap();
    let g20 = ds.read_frame(20).unwrap().world_from_camera.unwrap();
    let b0 = matchfuse::geometry::pose_from_matrix(&bases[0].matrix).unwrap();
    let b1 = matchfuse::geometry::pose_from_matrix(&bases[1].matrix).unwrap();
    let e = (g0.inverse() * g20).inverse() * (b0.inverse() * b1);
    assert!(e.translation.vector.norm() < 0.02, "fragment link error {} m", e.translation.vector.norm());
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("fragments.json")).unwrap()).unwrap();
    assert!(json[0]["ate_vs_given_mean_m"].as_f64().unwrap() < 0.01);
}

#[test]
fn fuse_command_writes_mesh_and_preview() {
    let tmp = tempfile::tempdir().unwrap();
    let o = matchfuse(
        &["fuse", data("realsense-tote-50").to_str().unwrap(), "--voxel", "0.004", "--trunc", "0.02", "--out", "m.ply"],
        tmp.path(),
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(o.stdout.contains("frames/s"), "{}", o.stdout);
    let m = read_mesh(&std::fs::read(tmp.path().join("m.ply")).unwrap()).unwrap();
    assert!(m.triangles.len() > 3_000, "{} triangles", m.triangles.len());
    let png = image::open(tmp.path().join("m.preview.png")).unwrap();
    assert_eq!(png.width(), 960);
    let o = matchfuse(
        &["fuse", data("realsense-tote-50").to_str().unwrap(), "--out", "m.obj", "--frames", "0..1"],
        tmp.path(),
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(std::fs::read_to_string(tmp.path().join("m.obj")).unwrap().contains("\nf "));
    // Tracked: the trajectory beside the mesh, and its drift against the given poses.
    let o = matchfuse(
        &["fuse", data("realsense-tote-50").to_str().unwrap(), "--poses", "track", "--out", "t.ply", "--json"],
        tmp.path(),
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    let v: serde_json::Value = serde_json::from_str(o.stdout.trim()).unwrap();
    let drift = v["tracking_vs_given_mean_m"].as_f64().unwrap();
    assert!(drift < 0.01, "tracked vs given: mean {drift} m");
    let log = matchfuse::io::trajectory::read_log(&tmp.path().join("t.log")).unwrap();
    assert_eq!(log.len(), 2);
    assert_eq!((log[1].i, log[1].j), (1, 1));
    let o = matchfuse(&["fuse", data("realsense-tote-50").to_str().unwrap(), "--frames", "5..2"], tmp.path());
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("--frames 5..2"), "{}", o.stderr);
}

#[test]
fn reads_matlab_style_3dmatch_cloud() {
    // 3DMatch's cloud_bin_*.ply come from MATLAB's pcwrite: binary little
    // endian, float xyz, uchar rgb, a comment line.
    let mut bytes = b"ply\nformat binary_little_endian 1.0\ncomment Created by MATLAB\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n".to_vec();
    for (p, c) in [([1.0f32, 2.0, 3.0], [10u8, 20, 30]), ([-1.5, 0.25, 4.0], [1, 2, 3])] {
        for v in p {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        bytes.extend_from_slice(&c);
    }
    let m = read_mesh(&bytes).unwrap();
    assert_eq!(m.vertices, vec![[1.0, 2.0, 3.0], [-1.5, 0.25, 4.0]]);
    assert_eq!(m.colors, vec![[10, 20, 30], [1, 2, 3]]);
}

/// The intensity term on a textureless room (its only intensity edges are
/// the outlines of differently coloured objects): started at the true pose
/// and weighted to dominate, it must keep the pose there. (Surface without
/// colour in the model, read as black, made false edges around every depth
/// edge and pulled the pose by millimetres per frame from the truth and by
/// 1–2 cm per frame from the previous pose.)
#[test]
fn photometric_term_holds_the_true_pose_on_a_textureless_room() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    synthesize(
        &spec(
            "seed: 211\nframes: 12\nnoise: kinect\nroom: {walls: textureless, floor: textureless, furniture: textureless}\ntrajectory: {loops: 0.02}",
        ),
        &dir,
    )
    .unwrap();
    let ds = Dataset::open(&dir, None, None).unwrap();
    let c = PipelineConfig::default();
    let cfg = matchfuse::config::pipeline::TrackingConfig { photometric_weight: 3.0, ..c.tracking.clone() };
    let mut tr = matchfuse::tracking::Tracker::new(ds.intrinsics, TsdfParams::from_config(&c.tsdf, &c.ingest), cfg);
    let g0 = ds.pose(0).unwrap().unwrap().inverse();
    let f = ds.read_frame(0).unwrap();
    tr.start(&f.depth_m, &f.color, matchfuse::geometry::Pose::identity()).unwrap();
    let mut errs = Vec::new();
    for i in 1..ds.len() {
        let truth = g0 * ds.pose(i).unwrap().unwrap();
        let f = ds.read_frame(i).unwrap();
        let (p, _, reason) = tr.align_from(&f.depth_m, &f.color, &truth);
        assert!(reason.is_none(), "frame {i}: {reason:?}");
        errs.push((truth.inverse() * p).translation.vector.norm());
        tr.fuse_at(&f.depth_m, &f.color, truth).unwrap();
    }
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    let max = errs.iter().cloned().fold(0.0, f64::max);
    assert!(mean < 0.0015 && max < 0.003, "from the truth: mean {mean} m, max {max} m ({errs:?})");
}

/// A mesh in a canonical order: vertices sorted by position, triangles as
/// sorted triples of those ranks, sorted; colours in vertex order.
type Canonical = (Vec<[f32; 3]>, Vec<[u32; 3]>, Vec<[u8; 3]>);

fn canonical(m: &matchfuse::io::ply::Mesh) -> Canonical {
    let mut order: Vec<usize> = (0..m.vertices.len()).collect();
    let bits = |v: &[f32; 3]| v.map(f32::to_bits);
    order.sort_by(|&a, &b| {
        m.vertices[a].partial_cmp(&m.vertices[b]).unwrap().then(bits(&m.vertices[a]).cmp(&bits(&m.vertices[b])))
    });
    let mut rank = vec![0u32; order.len()];
    for (r, &i) in order.iter().enumerate() {
        rank[i] = r as u32;
    }
    let mut tris: Vec<[u32; 3]> = m
        .triangles
        .iter()
        .map(|t| {
            let mut r = t.map(|i| rank[i as usize]);
            r.sort_unstable();
            r
        })
        .collect();
    tris.sort_unstable();
    (order.iter().map(|&i| m.vertices[i]).collect(), tris, order.iter().map(|&i| m.colors[i]).collect())
}

#[test]
fn chunked_fusion_gives_the_single_volumes_mesh_at_a_fraction_of_its_memory() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::write(
        d.join("gen.yaml"),
        "source:\n  synthetic:\n    seed: 9\n    frames: 30\n    camera: {width: 320, height: 240, fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5}\n    trajectory: {loops: 0.1}\noutput: gen\n",
    )
    .unwrap();
    let o = matchfuse(&["synth", "gen.yaml", "--out", "seq"], d);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let fuse = |extra: &[&str], out: &str| -> serde_json::Value {
        let mut args = vec!["fuse", "seq", "--voxel", "0.004", "--trunc", "0.02", "--json", "--out", out];
        args.extend_from_slice(extra);
        let o = matchfuse(&args, d);
        assert_eq!(o.code, 0, "{}", o.stderr);
        serde_json::from_str(o.stdout.lines().last().unwrap()).unwrap()
    };
    let single = fuse(&[], "single.ply");
    let chunked = fuse(&["--chunks", "6"], "chunked.ply");
    let c = &chunked["chunks"];
    assert!(c["chunks"].as_u64().unwrap() >= 4, "{c}");
    let (a, b) = (
        read_mesh(&std::fs::read(d.join("single.ply")).unwrap()).unwrap(),
        read_mesh(&std::fs::read(d.join("chunked.ply")).unwrap()).unwrap(),
    );
    assert!(a.triangles.len() > 100_000, "{}", a.triangles.len());
    assert_eq!((a.vertices.len(), a.triangles.len()), (b.vertices.len(), b.triangles.len()));
    let (va, ta, ca) = canonical(&a);
    let (vb, tb, cb) = canonical(&b);
    let worst =
        va.iter().zip(&vb).map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).abs()).fold(0f32, f32::max)).fold(0f32, f32::max);
    assert!(worst <= 1e-6, "vertices differ by {worst} m");
    assert!(ta == tb, "the triangles differ");
    assert!(ca == cb, "the colours differ");
    let (peak, whole) = (c["peak_volume_mb"].as_f64().unwrap(), single["memory_mb"].as_f64().unwrap());
    assert!(peak <= 0.4 * whole, "the largest chunk's volume takes {peak:.1} MiB, the single volume {whole:.1} MiB");
}

/// The pipeline's fuse: a volume over the memory budget is fused in chunks
/// without being asked (`global.chunks: 0`), and the mesh is the one
/// volume's; a preview is still written.
#[test]
fn fusion_over_the_budget_switches_to_chunks_and_gives_the_same_mesh() {
    use matchfuse::fusion::{fuse_and_export, FusionConfig};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("seq");
    synthesize(
        &spec("seed: 12\nframes: 24\ncamera: {width: 320, height: 240, fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5}\ntrajectory: {loops: 0.1}"),
        &dir,
    )
    .unwrap();
    let ds = Dataset::open(&dir, None, None).unwrap();
    let frames: Vec<usize> = (0..ds.len()).collect();
    let poses: Vec<_> = frames.iter().map(|&i| ds.read_frame(i).unwrap().world_from_camera.unwrap()).collect();
    let mut p = PipelineConfig::default();
    p.global.voxel_size_m = 0.005;
    p.global.truncation_m = 0.02;
    let (one, small) = (tmp.path().join("one"), tmp.path().join("small"));
    std::fs::create_dir_all(&one).unwrap();
    std::fs::create_dir_all(&small).unwrap();
    let a = fuse_and_export(&FusionConfig::of(&p), &ds, &frames, &poses, &one, None).unwrap();
    assert!(a.chunked.is_none() && a.integrate.is_some());
    let whole = a.integrate.as_ref().unwrap().memory_mb;
    // A budget of a third of the volume: it must not be refused, but divided.
    p.tsdf.memory_budget_mb = (whole / 3.0).ceil() as usize;
    let b = fuse_and_export(&FusionConfig::of(&p), &ds, &frames, &poses, &small, None).unwrap();
    let c = b.chunked.as_ref().expect("fused in chunks");
    assert!(c.chunks >= 4, "{c:?}");
    assert!(c.single_volume_mb > c.limit_mb && c.peak_volume_mb <= c.limit_mb, "{c:?}");
    let read = |d: &std::path::Path| read_mesh(&std::fs::read(d.join("mesh.ply")).unwrap()).unwrap();
    let (ma, mb) = (read(&one), read(&small));
    assert_eq!((ma.vertices.len(), ma.triangles.len()), (mb.vertices.len(), mb.triangles.len()));
    let (va, ta, _) = canonical(&ma);
    let (vb, tb, _) = canonical(&mb);
    assert!(va == vb && ta == tb, "the chunked mesh differs from the one volume's");
    assert!(std::fs::metadata(small.join("preview.png")).unwrap().len() > 1000);
}
