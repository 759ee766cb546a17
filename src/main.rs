//! The `matchfuse` command line: a thin layer over the library. Errors a user
//! can fix (bad files, configs, values) print one clear message and exit 2.

use anyhow::Context;
use clap::{Parser, Subcommand};
use matchfuse::config::pipeline::MatchingMode;
use matchfuse::config::{self, Source};
use matchfuse::datasets::{Dataset, Layout};
use matchfuse::Error;
use std::path::PathBuf;

/// mimalloc keeps freed memory for reuse; glibc's malloc unmaps every large
/// buffer on free, and page-faulting image-sized buffers back in cost half
/// of SIFT's time (Cargo.toml).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(name = "matchfuse", version, about = "Offline RGB-D reconstruction around the 3DMatch descriptor", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the pipeline on a scene: synth (if synthetic and not on disk) → ingest → fragments → features → matching → BA → global TSDF → export; up-to-date stages are skipped
    Run {
        /// Scene file (YAML)
        scene: PathBuf,
        /// Override `matching.mode`: geometry, colour or both
        #[arg(long)]
        mode: Option<String>,
        /// Stop after this stage (ingest, fragments, features, matching, ba): for testing resume
        #[arg(long, hide = true)]
        stop_after: Option<String>,
    },
    /// Run the scene with matching geometry, colour and both (into <output>/compare/<mode>/) and print one table
    Compare {
        /// Scene file (YAML)
        scene: PathBuf,
        /// Modes to run, comma-separated
        #[arg(long, default_value = "geometry,colour,both")]
        modes: String,
    },
    /// Solve a bundle-adjustment problem file (as `run` writes to ba_problem.txt), or write a synthetic one
    Ba {
        /// Problem file (text; see src/ba/mod.rs `write_text`)
        problem: PathBuf,
        /// Write a synthetic problem of POSES,LANDMARKS,OBSERVATIONS_PER_LANDMARK to PROBLEM instead
        #[arg(long)]
        generate: Option<String>,
        /// Levenberg–Marquardt iterations at most
        #[arg(allow_negative_numbers = true, long, default_value_t = 50)]
        iterations: usize,
        /// Write the solved poses (TUM text, the pose index as timestamp: index tx ty tz qx qy qz qw)
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Build the scene's fragments (tracked or given poses) into <output>/fragments
    Fragments {
        /// Scene file (YAML)
        scene: PathBuf,
    },
    /// Write a synthetic RGB-D sequence with exact ground truth
    Synth {
        /// Scene file with `source: synthetic: …`
        scene: PathBuf,
        /// Output folder (default: the scene's `source.synthetic.out` or `<output>/sequence`)
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Detect a dataset folder's layout and print what it holds
    Info {
        /// Dataset folder
        dir: PathBuf,
        /// Force a layout instead of detecting it (3dmatch, sun3d, tum, redwood, apc, tum-pairs)
        #[arg(long)]
        layout: Option<String>,
        /// Frames sampled for the depth statistics
        #[arg(allow_negative_numbers = true, long, default_value_t = 16)]
        samples: usize,
        /// Print one JSON object
        #[arg(long)]
        json: bool,
    },
    /// Check poses: warp depth into a frame GAP steps later, count agreement within a tolerance
    CheckPoses {
        /// Dataset folder with poses
        dir: PathBuf,
        /// Frame gap inside a sequence
        #[arg(allow_negative_numbers = true, long, default_value_t = 30)]
        gap: usize,
        /// Agreement tolerance in metres
        #[arg(allow_negative_numbers = true, long, default_value_t = 0.05)]
        tolerance: f64,
        /// Start a pair every N frames (1 = every frame)
        #[arg(allow_negative_numbers = true, long, default_value_t = 1)]
        every: usize,
        /// Use these poses instead of the dataset's: `.log` files whose
        /// block headers `i i n` name dataset frame indices (e.g. fragment_K.log)
        #[arg(long, num_args = 1..)]
        poses: Vec<PathBuf>,
        /// Force a layout instead of detecting it
        #[arg(long)]
        layout: Option<String>,
        /// Print one JSON object
        #[arg(long)]
        json: bool,
    },
    /// Fuse a sequence into one TSDF mesh (+ PNG preview) with given or tracked poses
    Fuse {
        /// A scene file, or a dataset folder
        input: PathBuf,
        /// Frame range A..B (B exclusive), e.g. 0..50
        #[arg(long)]
        frames: Option<String>,
        /// Voxel size in metres (default: the pipeline's tsdf.voxel_size_m)
        #[arg(allow_negative_numbers = true, long)]
        voxel: Option<f64>,
        /// Truncation in metres (default: the pipeline's tsdf.truncation_m)
        #[arg(allow_negative_numbers = true, long)]
        trunc: Option<f64>,
        /// given | track
        #[arg(long, default_value = "given")]
        poses: String,
        /// Output mesh (.ply or .obj); the preview is written beside it
        #[arg(long, default_value = "mesh.ply")]
        out: PathBuf,
        /// Print the statistics as one JSON object
        #[arg(long)]
        json: bool,
    },
    /// Read a PLY mesh or point cloud and print its counts and bounds as JSON
    PlyInfo {
        /// PLY file (ASCII or binary little-endian)
        file: PathBuf,
    },
    /// Register two fragment clouds (B onto A): keypoints, descriptors, matches, RANSAC, ICP, the verifier
    Register {
        /// Fragment A (PLY point cloud, e.g. cloud_bin_0.ply)
        a: PathBuf,
        /// Fragment B
        b: PathBuf,
        /// Descriptor: 3dmatch, fpfh or spin
        #[arg(long, default_value = "3dmatch")]
        descriptor: String,
        /// Keypoints per fragment
        #[arg(allow_negative_numbers = true, long, default_value_t = 5000)]
        keypoints: usize,
        #[arg(allow_negative_numbers = true, long, default_value_t = 1)]
        seed: u64,
        /// Network weights (default: the shipped model)
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Result .log (the transform mapping B into A; default register.log)
        #[arg(long, default_value = "register.log")]
        out: PathBuf,
        /// Ground truth to report the error against: a .log with one transform (B into A), or a
        /// trajectory of fragment poses (e.g. fragments.log) with --pair choosing A and B
        #[arg(long)]
        truth: Option<PathBuf>,
        /// Keypoint sampling: random (the paper) or salient (the most curved quarter of the surface)
        #[arg(long, default_value = "random")]
        sampling: String,
        /// Indices of A and B in the --truth trajectory
        #[arg(long, value_delimiter = ',')]
        pair: Option<Vec<usize>>,
        /// The depth sensor both fragments were fused from, fx,fy,cx,cy,width,height (default: the
        /// camera.txt beside each cloud, else the narrowest common sensor, 585,585,320,240,640,480)
        #[arg(long)]
        camera: Option<String>,
        /// The matches RANSAC sees: both (each keypoint's nearest neighbour, both ways) or mutual
        /// (mutual nearest neighbours only, the paper's)
        #[arg(long, default_value = "both")]
        correspondences: String,
    },
    /// Train the 3DMatch descriptor network (self-supervised, from training scenes' fragments)
    Train {
        /// Training config (YAML), e.g. configs/train.yaml
        config: PathBuf,
    },
    /// Benchmarks: descriptor network throughput, keypoint matching (FPR at 95 % recall)
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
    /// Load and validate a scene or pipeline config and print the resolved values
    Check {
        /// Scene file, or a pipeline config with --pipeline
        file: PathBuf,
        #[arg(long)]
        pipeline: bool,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Colour features on frame pairs with known geometry: match precision and recall, ms per image (ours, or an external detector's output with --external)
    Sift {
        /// A scene with depth, colour and poses (e.g. a synthetic one)
        scene: PathBuf,
        /// Frame pairs
        #[arg(allow_negative_numbers = true, long, default_value_t = 20)]
        pairs: usize,
        /// Frames between the two images of a pair
        #[arg(allow_negative_numbers = true, long, default_value_t = 10)]
        gap: usize,
        /// Keypoints per image (strongest)
        #[arg(allow_negative_numbers = true, long, default_value_t = 1000)]
        features: usize,
        /// Ratio test
        #[arg(allow_negative_numbers = true, long, default_value_t = 0.8)]
        ratio: f32,
        /// DoG contrast threshold (as OpenCV's contrastThreshold); lower it so both detectors reach --features
        #[arg(allow_negative_numbers = true, long, default_value_t = 0.04)]
        contrast: f64,
        /// Double the image first (as OpenCV does)
        #[arg(long)]
        upsample: bool,
        /// A match is correct within this many pixels of the true projection
        #[arg(allow_negative_numbers = true, long, default_value_t = 3.0)]
        tolerance: f64,
        /// Write the image pair list here (for tools/bench_sift)
        #[arg(long)]
        list: Option<PathBuf>,
        /// Score an external detector's pair_K.txt and times.txt in this folder instead
        #[arg(long)]
        external: Option<PathBuf>,
        /// Name printed for the scored method
        #[arg(long, default_value = "matchfuse")]
        name: String,
    },
    /// Geometric registration (Choi et al. protocol): with --eval, score NAME.log in each scene folder;
    /// with --benchmark, register the listed pairs of the real 3DMatch benchmark's clouds; otherwise
    /// build each scene's fragments, register all pairs per descriptor and score them
    Registration {
        /// Scene folders holding gt.log, gt.info and the result log (with --eval), folders of benchmark
        /// clouds (with --benchmark), or scene files (YAML)
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        /// The inputs are 3DMatch benchmark clouds (cloud_bin_K.ply per scene folder)
        #[arg(long, conflicts_with = "eval")]
        benchmark: bool,
        /// With --benchmark: the ground-truth root (<scene>-evaluation/gt.log, 3DLoMatch/<scene>/gt.log;
        /// default: 3dmatch-benchmark-gt beside the clouds' root)
        #[arg(long, requires = "benchmark")]
        gt: Option<PathBuf>,
        /// With --benchmark: register every fragment pair, so the paper's precision counts the
        /// non-overlapping pairs too
        #[arg(long, requires = "benchmark")]
        all_pairs: bool,
        /// With --benchmark: the sensor of the clouds, fx,fy,cx,cy,width,height (default: each scene
        /// folder's camera.txt, else 585,585,320,240,640,480)
        #[arg(long, requires = "benchmark")]
        camera: Option<String>,
        /// With --benchmark: how a transform is estimated from the matches: ransac (the paper's) or
        /// sc2 (second-order spatial compatibility)
        #[arg(long, default_value = "ransac", requires = "benchmark")]
        estimator: String,
        /// With --benchmark: the matches RANSAC sees: both (each keypoint's nearest neighbour, both
        /// ways) or mutual (mutual nearest neighbours only, the paper's)
        #[arg(long, default_value = "both", requires = "benchmark")]
        correspondences: String,
        /// The verifier's free-space limit: the largest share of a fragment's tested points an accepted
        /// alignment may put in the other's free space (calibrated on real scans; clean synthetic depth
        /// allows far less, e.g. 0.01)
        #[arg(allow_negative_numbers = true, long, default_value_t = matchfuse::registration::verify::MAX_FREE_SPACE)]
        max_free_space: f64,
        /// With --benchmark: only judge the ground truth's own alignments with the verifier (its
        /// calibration), registering nothing
        #[arg(long, requires = "benchmark")]
        truth_only: bool,
        /// With --benchmark: output folder (result logs, per-pair CSV, report.json)
        #[arg(long, default_value = "out/bench-3dmatch", requires = "benchmark")]
        out: PathBuf,
        /// Result log file name inside each folder (e.g. 3dmatch.log)
        #[arg(long)]
        eval: Option<String>,
        /// Methods, comma-separated: 3dmatch, fpfh, spin
        #[arg(long, default_value = "3dmatch,fpfh,spin", value_delimiter = ',')]
        methods: Vec<String>,
        /// Keypoints per fragment
        #[arg(allow_negative_numbers = true, long, default_value_t = 5000)]
        keypoints: usize,
        /// Keypoint sampling, the same for every method: random (the paper) or salient (the most curved quarter of the surface)
        #[arg(long, default_value = "random")]
        sampling: String,
        #[arg(allow_negative_numbers = true, long, default_value_t = 1)]
        seed: u64,
        /// Network weights (default: the shipped model)
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Print one JSON object
        #[arg(long)]
        json: bool,
    },
    /// Keypoint matching (3DMatch Table 1): FPR at 95 % recall per method, or score external logs
    Keypoints {
        /// Scenes to mine patch pairs from (default: the held-out test scenes)
        scenes: Vec<PathBuf>,
        /// Also mine from this real fragment set (3DMatch layout: cloud_bin_K.ply with cloud_bin_K.info.txt); repeatable
        #[arg(long = "fragment-set")]
        fragment_sets: Vec<PathBuf>,
        /// Patches (pairs × 2), 1:1 matches and non-matches
        #[arg(allow_negative_numbers = true, long, default_value_t = 30000)]
        patches: usize,
        #[arg(allow_negative_numbers = true, long, default_value_t = 1)]
        seed: u64,
        /// Methods, comma-separated: 3dmatch, fpfh, spin
        #[arg(long, default_value = "3dmatch,fpfh,spin", value_delimiter = ',')]
        methods: Vec<String>,
        /// Network weights (default: the shipped model)
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Output folder for gt.log and METHOD.log (default out/bench-keypoints)
        #[arg(long)]
        out: Option<PathBuf>,
        /// Cameras of a match at least this far apart (3DMatch: 1 m; short real captures need less)
        #[arg(allow_negative_numbers = true, long, default_value_t = 1.0)]
        min_camera_distance: f64,
        /// Score this distance log instead (with --labels)
        #[arg(long, requires = "labels")]
        log: Option<PathBuf>,
        /// Label log (1 = match, 0 = non-match) for --log
        #[arg(long, requires = "log")]
        labels: Option<PathBuf>,
        /// Print one JSON object
        #[arg(long)]
        json: bool,
    },
    /// Where describing a cloud's keypoints with the 3DMatch network goes (density, index, frames, patches, forward), and whether the cloud's own downsample gives the same descriptors
    Describe {
        /// A fragment cloud (PLY), its camera at the origin
        cloud: PathBuf,
        #[arg(allow_negative_numbers = true, long, default_value_t = 5000)]
        keypoints: usize,
        /// Network weights (default: the shipped model)
        #[arg(long)]
        weights: Option<PathBuf>,
        #[arg(allow_negative_numbers = true, long, default_value_t = 3)]
        runs: usize,
        /// Also describe the cloud's voxel downsample at this size (metres, grid shifted by half a voxel) and match the two
        #[arg(allow_negative_numbers = true, long)]
        downsample: Option<f64>,
        #[arg(allow_negative_numbers = true, long, default_value_t = 1)]
        seed: u64,
        /// Print one JSON object
        #[arg(long)]
        json: bool,
    },
    /// Forward patches/s of the 3DMatch network (random TDF patches unless --input)
    Convnet {
        /// Width multiplier (1.0 = the paper's 64…512 channels); ignored with --weights
        #[arg(allow_negative_numbers = true, long, default_value_t = 0.25)]
        width: f64,
        /// Output channels of each conv instead of the paper's × width (with --pools); ignored with --weights
        #[arg(long, value_delimiter = ',')]
        channels: Vec<usize>,
        /// Convs (0-based) followed by a 2³ max-pool (default: the paper's 1)
        #[arg(long, value_delimiter = ',')]
        pools: Vec<usize>,
        /// Patches per batch (1 = one patch at a time, threads inside the GEMMs)
        #[arg(allow_negative_numbers = true, long, default_value_t = 64)]
        batch: usize,
        /// Patches per run
        #[arg(allow_negative_numbers = true, long, default_value_t = 256)]
        patches: usize,
        #[arg(allow_negative_numbers = true, long, default_value_t = 3)]
        runs: usize,
        /// Weights file (.mfnet or Marvin .marvin)
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Save the weights used (for a peer to load)
        #[arg(long)]
        save_weights: Option<PathBuf>,
        /// Raw f32 LE patches (30³ each) to describe
        #[arg(long)]
        input: Option<PathBuf>,
        /// Write the descriptors as raw f32 LE
        #[arg(long)]
        output: Option<PathBuf>,
        /// Print one JSON object
        #[arg(long)]
        json: bool,
    },
}

fn parse_layout(s: &Option<String>) -> Result<Option<Layout>, Error> {
    match s {
        None => Ok(None),
        Some(s) => Layout::parse(s).map(Some).ok_or_else(|| {
            Error::Usage(format!("--layout {s}: expected one of {}", Layout::ALL.map(|l| l.name()).join(", ")))
        }),
    }
}

fn parse_mode(s: &str) -> Result<MatchingMode, Error> {
    match s {
        "geometry" => Ok(MatchingMode::Geometry),
        "colour" | "color" => Ok(MatchingMode::Colour),
        "both" => Ok(MatchingMode::Both),
        _ => Err(Error::Usage(format!("matching mode `{s}`: expected geometry, colour or both"))),
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run { scene, mode, stop_after } => {
            let scene = config::load_scene(&scene)?;
            let mode = mode.as_deref().map(parse_mode).transpose()?;
            let s = matchfuse::pipeline::run(
                &scene,
                &matchfuse::pipeline::RunOptions { result_dir: None, mode, stop_after },
            )?;
            println!("{}", s.line);
        }
        Command::Compare { scene, modes } => {
            let scene = config::load_scene(&scene)?;
            let modes: Vec<MatchingMode> = modes.split(',').map(|m| parse_mode(m.trim())).collect::<Result<_, _>>()?;
            let mut rows = Vec::new();
            for m in modes {
                let dir = scene.output.join("compare").join(m.name());
                let s = matchfuse::pipeline::run(
                    &scene,
                    &matchfuse::pipeline::RunOptions { result_dir: Some(dir), mode: Some(m), stop_after: None },
                )?;
                eprintln!("{}", s.line);
                rows.push((m, s.metrics));
            }
            let cm = |v: Option<f64>| v.map_or("n/a".to_string(), |x| format!("{:.2}", 100.0 * x));
            println!("{}: matching compared", scene.name);
            println!("| matching | ATE (cm) | RPE (cm) | mesh accuracy median (cm) | completeness | registered pairs | recall | seconds |");
            println!("|---|---|---|---|---|---|---|---|");
            for (m, x) in &rows {
                println!(
                    "| {} | {} | {} | {} | {} | {}/{} | {} | {:.1} |",
                    m.name(),
                    cm(x.ate_rmse_m),
                    cm(x.rpe_trans_m),
                    cm(x.mesh_accuracy_median_m),
                    x.mesh_completeness.map_or("n/a".to_string(), |c| format!("{:.1}%", 100.0 * c)),
                    x.registered_pairs,
                    x.candidate_pairs,
                    x.registration_recall.map_or("n/a".to_string(), |c| format!("{:.1}%", 100.0 * c)),
                    x.seconds
                );
            }
            let j: Vec<serde_json::Value> =
                rows.iter().map(|(m, x)| serde_json::json!({ "matching": m.name(), "metrics": x })).collect();
            let path = scene.output.join("compare").join("compare.json");
            matchfuse::util::atomic::write_bytes(&path, serde_json::to_string_pretty(&j)?.as_bytes())?;
        }
        Command::Ba { problem, generate, iterations, out } => {
            use matchfuse::ba;
            if let Some(g) = generate {
                let v: Vec<usize> =
                    g.split(',').map(|x| x.trim().parse::<usize>()).collect::<Result<_, _>>().map_err(|_| {
                        Error::Usage(format!("--generate {g}: expected POSES,LANDMARKS,OBSERVATIONS_PER_LANDMARK"))
                    })?;
                if v.len() != 3 || v[0] < 2 || v[2] < 2 {
                    return Err(Error::Usage(format!("--generate {g}: expected POSES,LANDMARKS,OBSERVATIONS_PER_LANDMARK (≥ 2 poses, ≥ 2 per landmark)")).into());
                }
                if v[2] > v[0] {
                    return Err(Error::Usage(format!(
                        "--generate {g}: {} observations per landmark from {} poses: expected at most one per pose",
                        v[2], v[0]
                    ))
                    .into());
                }
                let need = ba::synthetic_problem_bytes(v[0], v[1], v[2]);
                let free = matchfuse::util::memory::available_bytes().map_or(usize::MAX, |b| b / 10 * 9);
                if need > free {
                    return Err(Error::Usage(format!(
                        "--generate {g}: the problem needs about {} MiB, more than the {} MiB this machine has free",
                        matchfuse::util::memory::mib(need),
                        matchfuse::util::memory::mib(free)
                    ))
                    .into());
                }
                let p = ba::synthetic_problem(v[0], v[1], v[2], 1);
                let params = ba::BaParams::default();
                matchfuse::util::atomic::write_file(&problem, |w| {
                    ba::write_text(&p, &params, w).map_err(|e| Error::io(&problem, e))
                })?;
                println!(
                    "wrote {} poses, {} landmarks, {} observations to {}",
                    p.poses.len(),
                    p.landmarks.len(),
                    p.observations.len(),
                    problem.display()
                );
                return Ok(());
            }
            let text = matchfuse::io::text::read_text(&problem)?;
            let (mut p, kernel, kernel_scale) = ba::read_text(&text).map_err(|e| Error::input(&problem, e))?;
            let params = ba::BaParams { kernel, kernel_scale, max_iterations: iterations, ..Default::default() };
            let s = ba::solve(&mut p, &params).map_err(Error::Internal)?;
            if let Some(out) = out {
                use matchfuse::io::trajectory::{write_tum, Stamped};
                let stamped: Vec<Stamped> =
                    p.poses.iter().enumerate().map(|(i, &pose)| Stamped { timestamp: i as f64, pose }).collect();
                matchfuse::util::atomic::write_file(&out, |w| write_tum(w, &stamped).map_err(|e| Error::io(&out, e)))?;
            }
            println!("{}", serde_json::to_string(&s)?);
        }
        Command::Fragments { scene } => {
            let scene = config::load_scene(&scene)?;
            let ds = matchfuse::stages::ingest::open_scene_dataset(&scene)?;
            let r = matchfuse::stages::fragments::run(&scene, &ds)?;
            for l in matchfuse::stages::fragments::summary_lines(&r) {
                println!("{l}");
            }
            println!(
                "{}: {} fragments of {} frames ({:?} poses), {} frames failed, {:.1} s -> {}",
                scene.name,
                r.fragments.len(),
                r.frames_per_fragment,
                r.poses,
                r.failed_frames,
                r.seconds,
                scene.output.join("fragments").display()
            );
        }
        Command::Synth { scene, out } => {
            let sc = config::load_scene(&scene)?;
            let Source::Synthetic { spec, dir } = &sc.source else {
                return Err(Error::input(&scene, "source is a dataset, not `synthetic:`: nothing to synthesise").into());
            };
            let dir = out.unwrap_or_else(|| dir.clone());
            let r = matchfuse::synth::synthesize(spec, &dir)?;
            println!(
                "synth {}: {} frames, {} triangles, {} furniture pieces in {:.1} s ({:.1} frames/s; render {:.1} ms/frame/core) -> {}",
                sc.name, r.frames, r.triangles, r.furniture.len(), r.seconds, r.frames_per_second, r.render_ms_per_frame_one_core, dir.display()
            );
        }
        Command::Info { dir, layout, samples, json } => {
            let ds = Dataset::open(&dir, parse_layout(&layout)?, None)?;
            if samples == 0 {
                return Err(Error::Usage("--samples 0: expected at least 1 frame to sample".into()).into());
            }
            let stats = matchfuse::stages::ingest::sample_depth_stats(&ds, samples)?;
            let k = ds.intrinsics;
            let v = serde_json::json!({
                "path": ds.root.display().to_string(),
                "layout": ds.layout.name(),
                "frames": ds.len(),
                "sequences": ds.sequences,
                "width": k.width,
                "height": k.height,
                "intrinsics": [k.fx, k.fy, k.cx, k.cy],
                "intrinsics_source": ds.intrinsics_source,
                "depth_encoding": ds.depth_encoding.name(),
                "has_poses": ds.has_poses(),
                "has_color": ds.frames.iter().all(|f| f.color.is_some()),
                "depth_valid_fraction": stats.valid_fraction,
                "depth_min_m": stats.min_m,
                "depth_median_m": stats.median_m,
                "depth_max_m": stats.max_m,
                "depth_sampled_frames": samples.min(ds.len()),
            });
            if json {
                println!("{}", serde_json::to_string(&v)?);
            } else {
                println!("{}", ds.root.display());
                println!("  layout      {}", ds.layout.name());
                println!(
                    "  frames      {} in {} sequence(s): {}",
                    ds.len(),
                    ds.sequences.len(),
                    ds.sequences.join(", ")
                );
                println!("  resolution  {}x{}", k.width, k.height);
                println!(
                    "  intrinsics  fx {:.3} fy {:.3} cx {:.3} cy {:.3} ({})",
                    k.fx, k.fy, k.cx, k.cy, ds.intrinsics_source
                );
                println!(
                    "  depth       {} | valid {:.1}% | min {:.3} m, median {:.3} m, max {:.3} m (over {} frames)",
                    ds.depth_encoding.name(),
                    100.0 * stats.valid_fraction,
                    stats.min_m,
                    stats.median_m,
                    stats.max_m,
                    samples.min(ds.len())
                );
                let missing = ds.missing_poses();
                println!(
                    "  poses       {}",
                    if missing.is_empty() { "yes".to_string() } else { format!("no: {missing}") }
                );
            }
        }
        Command::CheckPoses { dir, gap, tolerance, every, poses, layout, json } => {
            if gap == 0 {
                return Err(Error::Usage("--gap must be >= 1".into()).into());
            }
            let mut ds = Dataset::open(&dir, parse_layout(&layout)?, None)?;
            if !poses.is_empty() {
                matchfuse::consistency::override_poses(&mut ds, &poses)?;
            }
            let r = matchfuse::consistency::check(&ds, gap, every, tolerance)?;
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                for s in &r.sequences {
                    println!(
                        "{} [{}] {}: {} pairs {} apart, {:.1}% of warped pixels within {:.0} cm, median |dz| {:.1} cm",
                        ds.root.display(),
                        ds.layout.name(),
                        s.sequence,
                        s.pairs,
                        if ds.natural_pairs.is_some() {
                            "(natural pairs)".to_string()
                        } else {
                            format!("{gap} frames")
                        },
                        100.0 * s.fraction,
                        100.0 * tolerance,
                        100.0 * s.median_abs_dz_m
                    );
                }
                if ds.natural_pairs.is_some() {
                    for p in &r.pairs {
                        println!(
                            "  {} -> {}: {:.1}% within {:.0} cm, median |dz| {:.1} mm",
                            p.name_i,
                            p.name_j,
                            100.0 * p.fraction,
                            100.0 * tolerance,
                            1000.0 * p.median_abs_dz_m
                        );
                    }
                }
                println!(
                    "all: {:.1}% of warped pixels within {:.0} cm over {} pairs",
                    100.0 * r.fraction,
                    100.0 * tolerance,
                    r.pairs.len()
                );
            }
        }
        Command::Fuse { input, frames, voxel, trunc, poses, out, json } => {
            let opts = matchfuse::stages::fuse_cmd::FuseOptions { frames, voxel, trunc, poses, out, json };
            matchfuse::stages::fuse_cmd::run(&input, &opts)?;
        }
        Command::PlyInfo { file } => {
            let bytes = std::fs::read(&file).map_err(|e| Error::io(&file, e))?;
            let m = matchfuse::io::ply::read_mesh(&bytes).map_err(|e| Error::input(&file, e))?;
            let b = matchfuse::stages::fuse::bounds(&m);
            let v = serde_json::json!({
                "file": file.display().to_string(),
                "vertices": m.vertices.len(),
                "triangles": m.triangles.len(),
                "has_colors": !m.colors.is_empty(),
                "has_normals": !m.normals.is_empty(),
                "bounds_p1_p99": b.map(|(lo, hi)| [lo.as_slice().to_vec(), hi.as_slice().to_vec()]),
            });
            println!("{v}");
        }
        Command::Register {
            a,
            b,
            descriptor,
            keypoints,
            seed,
            weights,
            out,
            truth,
            pair: ab,
            sampling,
            camera,
            correspondences,
        } => {
            use matchfuse::registration::pair;
            let method = matchfuse::descriptor::Method::parse(&descriptor)
                .ok_or_else(|| Error::Usage(format!("--descriptor {descriptor}: expected 3dmatch, fpfh or spin")))?;
            if keypoints < 3 {
                return Err(Error::Usage("--keypoints must be >= 3".into()).into());
            }
            let net = matchfuse::nn::load_or_shipped(weights.as_deref())?;
            let camera =
                camera.as_deref().map(matchfuse::io::camera::parse_camera_flag).transpose().map_err(Error::Usage)?;
            let sampling = pair::KeypointSampling::parse(&sampling)
                .ok_or_else(|| Error::Usage(format!("--sampling {sampling}: expected random or salient")))?;
            let correspondences = pair::Correspondences::parse(&correspondences)
                .ok_or_else(|| Error::Usage(format!("--correspondences {correspondences}: expected both or mutual")))?;
            if ab.is_some() && truth.is_none() {
                return Err(
                    Error::Usage("--pair chooses A and B in the --truth trajectory: give --truth too".into()).into()
                );
            }
            let ab = ab.unwrap_or_else(|| vec![0, 1]);
            if ab.len() != 2 || ab[0] == ab[1] {
                return Err(Error::Usage(format!("--pair: expected two different indices like 0,1, got {ab:?}")).into());
            }

            let truth = match &truth {
                None => None,
                Some(t) => {
                    use matchfuse::io::trajectory::{log_to_trajectory, read_log};
                    let poses = log_to_trajectory(&read_log(t)?, t)?;
                    Some(match poses.len() {
                        1 => poses[0],
                        n if ab[0] < n && ab[1] < n => poses[ab[0]].inverse() * poses[ab[1]],
                        n => {
                            return Err(Error::input(
                                t,
                                format!("--pair {},{}: the trajectory has {n} poses", ab[0], ab[1]),
                            )
                            .into())
                        }
                    })
                }
            };
            let t0 = std::time::Instant::now();
            let (ca, cb) = (pair::read_cloud(&a)?, pair::read_cloud(&b)?);
            let (sa, sb) = (pair::Surface::of_file(&ca, &a, camera)?, pair::Surface::of_file(&cb, &b, camera)?);
            let fa = pair::describe(&ca, pair::keypoints(&ca, &sa, keypoints, sampling, seed), method, &net);
            let fb = pair::describe(&cb, pair::keypoints(&cb, &sb, keypoints, sampling, seed + 1), method, &net);
            let params = pair::RegisterParams { seed, correspondences, ..Default::default() };
            let verify_params = params.verify;
            let r = pair::register(&fa, &fb, &sa, &sb, &params);
            let m = r.transform.to_homogeneous();
            for row in 0..4 {
                println!("{:>12.6} {:>12.6} {:>12.6} {:>12.6}", m[(row, 0)], m[(row, 1)], m[(row, 2)], m[(row, 3)]);
            }
            let entry = matchfuse::io::trajectory::LogEntry { i: 0, j: 1, n: 2, matrix: m };
            matchfuse::util::atomic::write_file(&out, |w| {
                matchfuse::io::trajectory::write_log(w, &[entry]).map_err(|e| Error::io(&out, e))
            })?;
            println!(
                "register {} ({} keypoints each): {}; {} mutual matches, {} correspondences ({:.3} s), {} inliers after {} RANSAC trials ({:.3} s), overlap {:.1}% (inlier RMSE {:.2} cm), {:.1}% in free space ({:.3} s); describe {:.2} + {:.2} s, {:.2} s in all -> {}",
                method.name(),
                keypoints,
                match r.verification.verdict {
                    matchfuse::registration::verify::Verdict::Accepted => "registered".to_string(),
                    matchfuse::registration::verify::Verdict::NoTransform => "FAILED (no consistent transform)".to_string(),
                    v => format!("REJECTED ({})", v.reason()),
                },
                r.matches,
                r.correspondences,
                r.matching_seconds,
                r.inliers,
                r.trials,
                r.ransac_seconds,
                100.0 * r.verification.overlap,
                100.0 * r.verification.inlier_rmse_m,
                100.0 * r.verification.free_space,
                r.verify_seconds,
                fa.seconds,
                fb.seconds,
                t0.elapsed().as_secs_f64(),
                out.display()
            );
            if let Some(t) = truth {
                let e = pair::pose_error(&r, &t, &sb);
                println!(
                    "matches within 5 cm under the truth: {} of {} ({:.1}%)",
                    e.supported_matches,
                    r.matches,
                    100.0 * e.supported_matches as f64 / r.matches.max(1) as f64
                );
                let v = matchfuse::registration::verify::verify(&sa, &sb, &t, &verify_params);
                println!(
                    "the truth's alignment: overlap {:.1}%, {:.1}% in free space, verdict: {}",
                    100.0 * v.overlap,
                    100.0 * v.free_space,
                    v.verdict.reason()
                );
                println!(
                    "error against the truth: rotation {:.2} deg, translation {:.2} cm, RMS over B's points {:.2} cm",
                    e.rotation_rad.to_degrees(),
                    100.0 * e.translation_m,
                    100.0 * e.rms_m
                );
            }
        }
        Command::Train { config } => {
            let r = matchfuse::nn::train::run(&config)?;
            println!(
                "train: {} iterations, loss {:.4}, validation FPR@95 {}, {} parameters, {:.0} s -> {}",
                r.iterations,
                r.final_loss,
                r.validation_fpr95.map(|f| format!("{:.2}%", 100.0 * f)).unwrap_or_else(|| "n/a".into()),
                r.params,
                r.seconds,
                r.model.display()
            );
        }
        Command::Bench { what } => match what {
            BenchCommand::Registration {
                inputs,
                benchmark,
                gt,
                all_pairs,
                camera,
                truth_only,
                max_free_space,
                estimator,
                correspondences,
                out,
                eval,
                methods,
                keypoints,
                sampling,
                seed,
                weights,
                json,
            } => {
                check_value(
                    (0.0..=1.0).contains(&max_free_space),
                    "--max-free-space",
                    max_free_space,
                    "a share in [0, 1]",
                )?;
                use matchfuse::registration::eval as ev;
                if !(0.0..=1.0).contains(&max_free_space) {
                    return Err(Error::Usage(format!(
                        "--max-free-space {max_free_space}: expected a share from 0 to 1"
                    ))
                    .into());
                }
                let verify = matchfuse::registration::verify::VerifyParams { max_free_space, ..Default::default() };
                if benchmark {
                    let methods = if truth_only { Vec::new() } else { matchfuse::descriptor::parse_methods(&methods)? };
                    let camera = camera
                        .as_deref()
                        .map(matchfuse::io::camera::parse_camera_flag)
                        .transpose()
                        .map_err(Error::Usage)?;
                    let net = matchfuse::nn::load_or_shipped(weights.as_deref())?;
                    let run = matchfuse::bench::benchmark::BenchmarkRun {
                        methods: &methods,
                        net: &net,
                        keypoints,
                        seed,
                        estimator: matchfuse::registration::pair::PairEstimator::parse(&estimator)
                            .ok_or_else(|| Error::Usage(format!("--estimator {estimator}: expected ransac or sc2")))?,
                        correspondences: matchfuse::registration::pair::Correspondences::parse(&correspondences)
                            .ok_or_else(|| {
                                Error::Usage(format!("--correspondences {correspondences}: expected both or mutual"))
                            })?,
                        camera,
                        verify,
                        all_pairs,
                        out: out.clone(),
                    };
                    let report = matchfuse::bench::benchmark::run(&inputs, gt.as_deref(), &run)?;
                    if json {
                        println!("{}", serde_json::to_string(&report)?);
                    } else {
                        for line in matchfuse::bench::benchmark::table(&report) {
                            println!("{line}");
                        }
                    }
                    return Ok(());
                }
                if let Some(eval) = eval {
                    let scores = inputs.iter().map(|d| ev::score_dir(d, &eval)).collect::<Result<Vec<_>, _>>()?;
                    let (r, p) = ev::mean(&scores);
                    if json {
                        println!("{}", serde_json::json!({"scenes": scores, "mean_recall": r, "mean_precision": p}));
                    } else {
                        println!(
                            "{:<56} {:>6} {:>8} {:>9} {:>8} {:>10}",
                            "scene", "gt", "reported", "correct", "recall", "precision"
                        );
                        for s in &scores {
                            println!(
                                "{:<56} {:>6} {:>8} {:>9} {:>7.2}% {:>9}",
                                s.scene,
                                s.gt_pairs,
                                s.reported,
                                s.successes,
                                100.0 * s.recall,
                                s.precision.map(|p| format!("{:.2}%", 100.0 * p)).unwrap_or_else(|| "-".into())
                            );
                        }
                        println!("mean recall {:.2}% precision {:.2}%", 100.0 * r, 100.0 * p);
                    }
                    return Ok(());
                }
                let methods = matchfuse::descriptor::parse_methods(&methods)?;
                let sampling = matchfuse::registration::pair::KeypointSampling::parse(&sampling)
                    .ok_or_else(|| Error::Usage(format!("--sampling {sampling}: expected random or salient")))?;
                let net = matchfuse::nn::load_or_shipped(weights.as_deref())?;
                let mut reports = Vec::new();
                for s in &inputs {
                    let r = matchfuse::bench::registration::run_scene(
                        s, &methods, &net, keypoints, sampling, seed, &verify,
                    )?;
                    if !json {
                        for m in &r.methods {
                            println!(
                                "{:<14} {:<8} recall {:>6.2}% precision {:>7} ({} of {} gt pairs, {} reported) | 10-30% overlap, any registered pair: recall {:>6.2}% of {} | {:.2} s/pair (matching {:.3} + RANSAC {:.3} s; describing {:.1} s/fragment)",
                                r.scene,
                                m.method,
                                100.0 * m.score.recall,
                                m.score.precision.map(|p| format!("{:.2}%", 100.0 * p)).unwrap_or_else(|| "-".into()),
                                m.score.successes,
                                m.score.gt_pairs,
                                m.score.reported,
                                100.0 * m.low_overlap.recall,
                                m.low_overlap.gt_pairs,
                                m.seconds_per_pair,
                                m.matching_seconds_per_pair,
                                m.ransac_seconds_per_pair,
                                m.describe_seconds_per_fragment
                            );
                        }
                    }
                    reports.push(r);
                }
                if json {
                    println!("{}", serde_json::to_string(&reports)?);
                } else {
                    for m in &methods {
                        let scores: Vec<ev::SceneScore> = reports
                            .iter()
                            .flat_map(|r| r.methods.iter().filter(|x| x.method == m.name()).map(|x| x.score.clone()))
                            .collect();
                        let (r, p) = ev::mean(&scores);
                        println!("{} mean recall {:.2}% precision {:.2}%", m.name(), 100.0 * r, 100.0 * p);
                    }
                }
            }
            BenchCommand::Keypoints {
                scenes,
                fragment_sets,
                patches,
                seed,
                methods,
                weights,
                out,
                min_camera_distance,
                log,
                labels,
                json,
            } => {
                use matchfuse::bench::keypoints as kp;
                check_value(
                    min_camera_distance >= 0.0 && min_camera_distance.is_finite(),
                    "--min-camera-distance",
                    min_camera_distance,
                    "a distance ≥ 0 in metres",
                )?;
                if let (Some(log), Some(labels)) = (&log, &labels) {
                    match kp::score_files(log, labels)? {
                        Some(f) => println!("fpr95 {:.2}%", 100.0 * f),
                        None => println!("fpr95 n/a (no threshold with recall in (0.949, 0.951))"),
                    }
                    return Ok(());
                }
                let methods = matchfuse::descriptor::parse_methods(&methods)?;
                let scenes = if scenes.is_empty() && fragment_sets.is_empty() {
                    (1..=3).map(|i| PathBuf::from(format!("scenes/test/test-0{i}.yaml"))).collect()
                } else {
                    scenes
                };
                let net = matchfuse::nn::load_or_shipped(weights.as_deref())?;
                let b = kp::KeypointBench {
                    scenes,
                    fragment_sets,
                    patches,
                    seed,
                    methods,
                    net: &net,
                    out: out.unwrap_or_else(|| PathBuf::from("out/bench-keypoints")),
                    min_camera_m: min_camera_distance,
                };
                let r = kp::run(&b)?;
                if json {
                    println!("{}", serde_json::to_string(&r)?);
                } else {
                    for m in &r.methods {
                        let f = m
                            .fpr95
                            .or(m.fpr95_any)
                            .map(|f| format!("{:.2}%", 100.0 * f))
                            .unwrap_or_else(|| "n/a".into());
                        println!("{} fpr95 {}", m.method, f);
                    }
                    println!(
                        "keypoints: {} pairs ({} matches) from {} fragments of {} scenes and {} fragment sets, seed {}; logs in {}",
                        r.pairs,
                        r.matches,
                        r.fragments,
                        r.scenes.len(),
                        r.fragment_sets.len(),
                        r.seed,
                        b.out.display()
                    );
                }
            }
            BenchCommand::Sift {
                scene,
                pairs,
                gap,
                features,
                ratio,
                contrast,
                upsample,
                tolerance,
                list,
                external,
                name,
            } => {
                use matchfuse::bench::sift as bs;
                check_value(contrast > 0.0 && contrast.is_finite(), "--contrast", contrast, "a positive threshold")?;
                check_value(
                    tolerance > 0.0 && tolerance.is_finite(),
                    "--tolerance",
                    tolerance,
                    "a positive distance in pixels",
                )?;
                check_value(ratio > 0.0 && ratio <= 1.0, "--ratio", ratio, "a ratio in (0, 1]")?;
                let scene = config::load_scene(&scene)?;
                let ds = matchfuse::stages::ingest::open_scene_dataset(&scene)?;
                let b = bs::SiftBench { pairs, gap, features, ratio, contrast, upsample, tolerance_px: tolerance };
                if let Some(l) = list {
                    bs::write_pair_list(&ds, &b, &l)?;
                }
                let s = match external {
                    Some(d) => bs::run_external(&ds, &b, &d)?,
                    None => bs::run_ours(&ds, &b)?,
                };
                println!(
                    "{name}: {} pairs (gap {gap}), {:.0} keypoints/image, {} matches, precision {:.1}%, recall {:.1}% ({} correct of {} repeatable), {:.1} ms/image",
                    s.pairs, s.keypoints_per_image, s.matches, 100.0 * s.precision, 100.0 * s.recall, s.correct, s.repeatable, s.ms_per_image
                );
            }
            BenchCommand::Describe { cloud, keypoints, weights, runs, downsample, seed, json } => {
                if let Some(d) = downsample {
                    check_value(d > 0.0 && d.is_finite(), "--downsample", d, "a positive voxel size in metres")?;
                }
                use matchfuse::bench::describe as bd;
                if runs == 0 || keypoints == 0 {
                    return Err(matchfuse::Error::Usage("--runs and --keypoints must be >= 1".into()).into());
                }
                if let Some(v) = downsample {
                    if !(v.is_finite() && v > 0.0) {
                        return Err(matchfuse::Error::Usage(format!(
                            "--downsample {v}: expected a voxel size > 0 (metres)"
                        ))
                        .into());
                    }
                }
                let net = matchfuse::nn::load_or_shipped(weights.as_deref())?;
                let points = matchfuse::registration::pair::read_cloud(&cloud)?;
                let kps = matchfuse::descriptor::sample_keypoints(&points, keypoints, seed);
                let mut runs_p: Vec<bd::DescribeProfile> =
                    (0..runs).map(|_| bd::profile(&points, &kps, &net).0).collect();
                runs_p.sort_by(|a, b| a.describe_s.total_cmp(&b.describe_s));
                let median = runs_p[runs_p.len() / 2].clone();
                let check = downsample.map(|v| bd::density_check(&points, v, keypoints, seed, &net));
                if json {
                    println!(
                        "{}",
                        serde_json::json!({"cloud": cloud, "threads": rayon::current_num_threads(), "runs": runs, "median": median, "density_check": check})
                    );
                } else {
                    let p = &median;
                    println!(
                        "describe {} keypoints of {} ({} points, {} after density normalisation), {} threads, median of {runs} runs: {:.2} s; by phase {:.2} s = normalise {:.2} + index {:.2} + frames {:.2} + patches {:.2} + forward {:.2}",
                        p.keypoints, cloud.display(), p.points, p.normalised_points, rayon::current_num_threads(), p.describe_s, p.total_s, p.normalise_s, p.index_s, p.frames_s, p.patches_s, p.forward_s
                    );
                    if let Some(c) = check {
                        println!(
                            "against its {:.3} m downsample ({} points): {} mutual matches, inlier ratio {:.1} % (feature match: {})",
                            c.voxel_m, c.downsampled_points, c.mutual_matches, 100.0 * c.inlier_ratio, if c.feature_match { "yes" } else { "no" }
                        );
                    }
                }
            }
            BenchCommand::Convnet {
                width,
                channels,
                pools,
                batch,
                patches,
                runs,
                weights,
                save_weights,
                input,
                output,
                json,
            } => {
                check_value(width > 0.0 && width.is_finite(), "--width", width, "a positive width multiplier")?;
                let b = matchfuse::bench::convnet::ConvnetBench {
                    width,
                    layers: (!channels.is_empty() || !pools.is_empty()).then_some((channels, pools)),
                    batch,
                    patches,
                    runs,
                    weights,
                    save_weights,
                    input,
                    output,
                };
                let r = matchfuse::bench::convnet::run(&b)?;
                if json {
                    println!("{}", serde_json::to_string(&r)?);
                } else {
                    println!(
                        "convnet width {} ({:?}, {} parameters, {:.2} GFLOP/patch), batch {}, {} threads: {:.2} ms/patch, {:.0} patches/s, {:.1} GFLOP/s = {:.0}% of GEMM peak {:.0} GFLOP/s (median of {} runs over {} patches)",
                        r.width, r.channels, r.params, r.gflop_per_patch, r.batch, r.threads, r.ms_per_patch_median, r.patches_per_s, r.gflop_per_s, 100.0 * r.fraction_of_gemm_peak, r.gemm_peak_gflop_per_s, r.runs_ms_per_patch.len(), r.patches
                    );
                }
            }
        },
        Command::Check { file, pipeline } => {
            if pipeline {
                let p = config::load_pipeline(&file)?;
                println!("{}: ok\n{}", file.display(), serde_json::to_string_pretty(&p)?);
            } else {
                let s = config::load_scene(&file).with_context(|| format!("checking {}", file.display()))?;
                println!(
                    "{}: ok (scene `{}`, output {}, pipeline {})",
                    file.display(),
                    s.name,
                    s.output.display(),
                    s.pipeline_file.display()
                );
            }
        }
    }
    Ok(())
}

/// A usage error unless `ok`: `FLAG VALUE: expected WHAT`.
fn check_value(ok: bool, flag: &str, value: impl std::fmt::Display, what: &str) -> Result<(), Error> {
    if ok {
        Ok(())
    } else {
        Err(Error::Usage(format!("{flag} {value}: expected {what}")))
    }
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        let code = e.chain().find_map(|c| c.downcast_ref::<Error>()).map(|e| e.exit_code()).unwrap_or(1);
        eprintln!("error: {}", error_message(&e));
        std::process::exit(code);
    }
}

/// The error and its causes joined by ": ", leaving out a cause its
/// predecessor already spells out (an I/O error names its OS cause itself).
fn error_message(e: &anyhow::Error) -> String {
    let mut message = String::new();
    for cause in e.chain().map(|c| c.to_string()) {
        if message.ends_with(&cause) {
            continue;
        }
        if !message.is_empty() {
            message.push_str(": ");
        }
        message.push_str(&cause);
    }
    message
}
