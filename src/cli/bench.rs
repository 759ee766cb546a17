//! The `matchfuse bench …` commands.

use super::args::*;
use super::check_value;
use matchfuse::config;
use matchfuse::Error;
use std::path::PathBuf;

/// `matchfuse bench sift`: Colour features on frame pairs with known geometry: match precision and recall, ms per image (ours, or an external detector's output with --external)
pub fn sift(args: SiftArgs) -> anyhow::Result<()> {
    let SiftArgs { scene, pairs, gap, features, ratio, contrast, upsample, tolerance, list, external, name } = args;
    use crate::bench::sift as bs;
    check_value(contrast > 0.0 && contrast.is_finite(), "--contrast", contrast, "a positive threshold")?;
    check_value(tolerance > 0.0 && tolerance.is_finite(), "--tolerance", tolerance, "a positive distance in pixels")?;
    check_value(ratio > 0.0 && ratio <= 1.0, "--ratio", ratio, "a ratio in (0, 1]")?;
    let scene = config::load_scene(&scene)?;
    let ds = matchfuse::datasets::scene::open_scene_dataset(&scene)?;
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
    Ok(())
}

/// `matchfuse bench registration`: Geometric registration (Choi et al. protocol): with --eval, score NAME.log in each scene folder;
pub fn registration(args: RegistrationArgs) -> anyhow::Result<()> {
    let RegistrationArgs {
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
    } = args;
    check_value((0.0..=1.0).contains(&max_free_space), "--max-free-space", max_free_space, "a share in [0, 1]")?;
    use matchfuse::eval::registration as ev;
    if !(0.0..=1.0).contains(&max_free_space) {
        return Err(Error::Usage(format!("--max-free-space {max_free_space}: expected a share from 0 to 1")).into());
    }
    let verify = matchfuse::registration::verify::VerifyParams { max_free_space, ..Default::default() };
    if benchmark {
        let methods = if truth_only { Vec::new() } else { methods };
        let camera =
            camera.as_deref().map(matchfuse::io::camera::parse_camera_flag).transpose().map_err(Error::Usage)?;
        let net = matchfuse::nn::load_or_shipped(weights.as_deref())?;
        let run = crate::bench::benchmark::BenchmarkRun {
            methods: &methods,
            net: &net,
            keypoints,
            seed,
            estimator,
            correspondences,
            camera,
            verify,
            all_pairs,
            out: out.clone(),
        };
        let report = crate::bench::benchmark::run(&inputs, gt.as_deref(), &run)?;
        if json {
            println!("{}", serde_json::to_string(&report)?);
        } else {
            for line in crate::bench::benchmark::table(&report) {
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
    let net = matchfuse::nn::load_or_shipped(weights.as_deref())?;
    let mut reports = Vec::new();
    for s in &inputs {
        let r = crate::bench::registration::run_scene(s, &methods, &net, keypoints, sampling, seed, &verify)?;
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
    Ok(())
}

/// `matchfuse bench keypoints`: Keypoint matching (3DMatch Table 1): FPR at 95 % recall per method, or score external logs
pub fn keypoints(args: KeypointsArgs) -> anyhow::Result<()> {
    let KeypointsArgs {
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
    } = args;
    use crate::bench::keypoints as kp;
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
            let f = m.fpr95.or(m.fpr95_any).map(|f| format!("{:.2}%", 100.0 * f)).unwrap_or_else(|| "n/a".into());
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
    Ok(())
}

/// `matchfuse bench describe`: Where describing a cloud's keypoints with the 3DMatch network goes (density, index, frames, patches, forward), and whether the cloud's own downsample gives the same descriptors
pub fn describe(args: DescribeArgs) -> anyhow::Result<()> {
    let DescribeArgs { cloud, keypoints, weights, runs, downsample, seed, json } = args;
    if let Some(d) = downsample {
        check_value(d > 0.0 && d.is_finite(), "--downsample", d, "a positive voxel size in metres")?;
    }
    use crate::bench::describe as bd;
    if runs == 0 || keypoints == 0 {
        return Err(matchfuse::Error::Usage("--runs and --keypoints must be >= 1".into()).into());
    }
    if let Some(v) = downsample {
        if !(v.is_finite() && v > 0.0) {
            return Err(matchfuse::Error::Usage(format!("--downsample {v}: expected a voxel size > 0 (metres)")).into());
        }
    }
    let net = matchfuse::nn::load_or_shipped(weights.as_deref())?;
    let points = matchfuse::registration::pair::read_cloud(&cloud)?;
    let kps = matchfuse::descriptor::sample_keypoints(&points, keypoints, seed);
    let mut runs_p: Vec<bd::DescribeProfile> = (0..runs).map(|_| bd::profile(&points, &kps, &net).0).collect();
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
    Ok(())
}

/// `matchfuse bench convnet`: Forward patches/s of the 3DMatch network (random TDF patches unless --input)
pub fn convnet(args: ConvnetArgs) -> anyhow::Result<()> {
    let ConvnetArgs { width, channels, pools, batch, patches, runs, weights, save_weights, input, output, json } = args;
    check_value(width > 0.0 && width.is_finite(), "--width", width, "a positive width multiplier")?;
    let b = crate::bench::convnet::ConvnetBench {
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
    let r = crate::bench::convnet::run(&b)?;
    if json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "convnet width {} ({:?}, {} parameters, {:.2} GFLOP/patch), batch {}, {} threads: {:.2} ms/patch, {:.0} patches/s, {:.1} GFLOP/s; GEMM peak {:.0} GFLOP/s; {:.0}% of the peak, run by run (medians of {} runs over {} patches, a GEMM after each)",
            r.width, r.channels, r.params, r.gflop_per_patch, r.batch, r.threads, r.ms_per_patch_median, r.patches_per_s, r.gflop_per_s, r.gemm_peak_gflop_per_s, 100.0 * r.fraction_of_gemm_peak, r.runs_ms_per_patch.len(), r.patches
        );
    }
    Ok(())
}
