//! One function per top-level command (the bench commands are in `bench`).

use super::args::*;
use anyhow::Context;
use matchfuse::config::{self, Source};
use matchfuse::datasets::Dataset;
use matchfuse::Error;

/// `matchfuse run`: Run the pipeline on a scene: synth (if synthetic and not on disk) → ingest → fragments → features → matching → BA → global TSDF → export; up-to-date stages are skipped
pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let RunArgs { scene, mode, stop_after } = args;
    let scene = config::load_scene(&scene)?;
    let s = crate::pipeline::run(&scene, &crate::pipeline::RunOptions { result_dir: None, mode, stop_after })?;
    println!("{}", s.line);
    Ok(())
}

/// `matchfuse compare`: Run the scene with matching geometry, colour and both (into <output>/compare/<mode>/) and print one table
pub fn compare(args: CompareArgs) -> anyhow::Result<()> {
    let CompareArgs { scene, modes } = args;
    let scene = config::load_scene(&scene)?;
    let mut rows = Vec::new();
    let mut pages = Vec::new();
    for m in modes {
        let dir = scene.output.join("compare").join(m.name());
        let s = crate::pipeline::run(
            &scene,
            &crate::pipeline::RunOptions { result_dir: Some(dir), mode: Some(m), stop_after: None },
        )?;
        eprintln!("{}", s.line);
        pages.push(s.page);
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
    /// One row of compare.json.
    #[derive(serde::Serialize)]
    struct CompareRow<'a> {
        matching: matchfuse::config::pipeline::MatchingMode,
        metrics: &'a crate::pipeline::Metrics,
    }
    let j: Vec<CompareRow> = rows.iter().map(|(m, x)| CompareRow { matching: *m, metrics: x }).collect();
    let path = scene.output.join("compare").join("compare.json");
    matchfuse::util::atomic::write_bytes(&path, serde_json::to_string_pretty(&j)?.as_bytes())?;
    let page = crate::page::compare_page(&format!("{}: matching compared", scene.name), &pages);
    matchfuse::util::atomic::write_bytes(&scene.output.join("compare").join("report.html"), page.as_bytes())?;
    Ok(())
}

/// `matchfuse ba`: Solve a bundle-adjustment problem file (as `run` writes to ba_problem.txt), or write a synthetic one
pub fn ba(args: BaArgs) -> anyhow::Result<()> {
    let BaArgs { problem, generate, iterations, out } = args;
    use matchfuse::ba;
    if let Some(g) = generate {
        let v: Vec<usize> =
            g.split(',').map(|x| x.trim().parse::<usize>()).collect::<Result<_, _>>().map_err(|_| {
                Error::Usage(format!("--generate {g}: expected POSES,LANDMARKS,OBSERVATIONS_PER_LANDMARK"))
            })?;
        if v.len() != 3 || v[0] < 2 || v[2] < 2 {
            return Err(Error::Usage(format!(
                "--generate {g}: expected POSES,LANDMARKS,OBSERVATIONS_PER_LANDMARK (≥ 2 poses, ≥ 2 per landmark)"
            ))
            .into());
        }
        if v[2] > v[0] {
            return Err(Error::Usage(format!(
                "--generate {g}: {} observations per landmark from {} poses: expected at most one per pose",
                v[2], v[0]
            ))
            .into());
        }
        let need = ba::synthetic_problem_bytes(v[0], v[1], v[2]);
        if let Some(room) = matchfuse::util::memory::room() {
            let free = room.bytes / 10 * 9;
            if need > free {
                return Err(Error::Usage(format!(
                    "--generate {g}: the problem needs about {} MiB, more than {}",
                    matchfuse::util::memory::mib(need),
                    room.describe(free)
                ))
                .into());
            }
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
    Ok(())
}

/// `matchfuse fragments`: Build the scene's fragments (tracked or given poses) into <output>/fragments
pub fn fragments(args: FragmentsArgs) -> anyhow::Result<()> {
    let FragmentsArgs { scene } = args;
    let scene = config::load_scene(&scene)?;
    let mut ds = matchfuse::datasets::scene::open_scene_dataset(&scene)?;
    // The same colour as `run` tracks with (ingest's colour registration).
    if let Some(reg) =
        matchfuse::datasets::colour_align::estimate_colour_registration(&ds, scene.pipeline.ingest.colour_registration)?
    {
        if reg.applied {
            eprintln!("colour: {}", reg.verdict);
            ds.colour_mapping = Some(reg.mapping);
        }
    }
    let cfg = matchfuse::fragments::BuildConfig::of(&scene.pipeline);
    let r = matchfuse::fragments::build(&cfg, &ds, &scene.output.join("fragments"), &scene.file, None)?;
    for l in matchfuse::fragments::summary_lines(&r) {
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
    Ok(())
}

/// `matchfuse synth`: Write a synthetic RGB-D sequence with exact ground truth
pub fn synth(args: SynthArgs) -> anyhow::Result<()> {
    let SynthArgs { scene, out } = args;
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
    Ok(())
}

/// `matchfuse info`: Detect a dataset folder's layout and print what it holds
pub fn info(args: InfoArgs) -> anyhow::Result<()> {
    let InfoArgs { dir, layout, samples, json } = args;
    let ds = Dataset::open(&dir, layout, None)?;
    if samples == 0 {
        return Err(Error::Usage("--samples 0: expected at least 1 frame to sample".into()).into());
    }
    let stats = matchfuse::datasets::stats::sample_depth_stats(&ds, samples)?;
    let colour = matchfuse::datasets::colour_align::estimate_colour_registration(
        &ds,
        matchfuse::config::pipeline::ColourRegistrationMode::Auto,
    )?;
    let k = ds.intrinsics;
    if json {
        #[derive(serde::Serialize)]
        struct InfoReport {
            #[serde(flatten)]
            dataset: matchfuse::datasets::DatasetSummary,
            depth_valid_fraction: f64,
            depth_min_m: f64,
            depth_median_m: f64,
            depth_max_m: f64,
            depth_sampled_frames: usize,
            /// What `ingest.colour_registration: auto` would find (absent without colour).
            colour_registration: Option<matchfuse::datasets::colour_align::ColourRegistration>,
        }
        let v = InfoReport {
            dataset: ds.summary(),
            depth_valid_fraction: stats.valid_fraction,
            depth_min_m: stats.min_m,
            depth_median_m: stats.median_m,
            depth_max_m: stats.max_m,
            depth_sampled_frames: samples.min(ds.len()),
            colour_registration: colour,
        };
        println!("{}", serde_json::to_string(&v)?);
    } else {
        println!("{}", ds.root.display());
        println!("  layout      {}", ds.layout.name());
        println!("  frames      {} in {} sequence(s): {}", ds.len(), ds.sequences.len(), ds.sequences.join(", "));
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
        let with_pose = ds.frames.iter().filter(|f| f.pose != matchfuse::datasets::PoseRef::None).count();
        let poses = if missing.is_empty() {
            "yes".to_string()
        } else if with_pose >= 3 {
            format!("partly: {missing}; a run scores its trajectory on the {with_pose} that have one")
        } else {
            format!("no: {missing}")
        };
        println!("  poses       {poses}");
        if let Some(c) = &colour {
            println!("  colour      {}", c.verdict);
        }
    }
    Ok(())
}

/// `matchfuse ate`: the TUM benchmark's ATE and RPE of one trajectory file against another.
pub fn ate(args: AteArgs) -> anyhow::Result<()> {
    let AteArgs { estimate, reference, offset, max_difference, json } = args;
    if !(max_difference >= 0.0 && max_difference.is_finite() && offset.is_finite()) {
        return Err(Error::Usage(format!(
            "--max-difference {max_difference} --offset {offset}: expected finite seconds, the difference not negative"
        ))
        .into());
    }
    let read = |p: &std::path::Path| -> matchfuse::Result<Vec<matchfuse::io::trajectory::Stamped>> {
        let text = matchfuse::io::text::read_text(p)?;
        let t = matchfuse::io::trajectory::parse_tum(&text, p, true)?;
        if t.is_empty() {
            return Err(Error::input(p, "no poses: expected `timestamp tx ty tz qx qy qz qw` lines"));
        }
        Ok(t)
    };
    let (est, gt) = (read(&estimate)?, read(&reference)?);
    let r = matchfuse::eval::tum::evaluate(&est, &gt, offset, max_difference).ok_or_else(|| {
        Error::input(
            &estimate,
            format!(
                "fewer than 3 of its {} poses lie within {max_difference} s of a pose of {} ({} poses{}): nothing to score",
                est.len(),
                reference.display(),
                gt.len(),
                if offset != 0.0 { format!(", offset {offset} s") } else { String::new() }
            ),
        )
    })?;
    if json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    let a = &r.ate_m;
    println!(
        "compared_pose_pairs {} of {} estimated ({} without a reference pose within {} s)",
        r.matched, r.estimated, r.estimated_unmatched, r.max_dt_s
    );
    println!("absolute_translational_error.rmse {:.6} m", a.rmse);
    println!("absolute_translational_error.mean {:.6} m", a.mean);
    println!("absolute_translational_error.median {:.6} m", a.median);
    println!("absolute_translational_error.std {:.6} m", a.std);
    println!("absolute_translational_error.min {:.6} m", a.min);
    println!("absolute_translational_error.max {:.6} m", a.max);
    match (&r.rpe_trans_m, &r.rpe_rot_deg) {
        (Some(t), Some(rot)) => {
            println!("relative_pose_error ({} pairs, {} s apart)", r.rpe_pairs, r.rpe_delta_s);
            println!("translational_error.rmse {:.6} m", t.rmse);
            println!("translational_error.median {:.6} m", t.median);
            println!("rotational_error.rmse {:.6} deg", rot.rmse);
            println!("rotational_error.median {:.6} deg", rot.median);
        }
        _ => println!("relative_pose_error: the matched poses span less than {} s", r.rpe_delta_s),
    }
    Ok(())
}

/// `matchfuse check-poses`: Check poses: warp depth into a frame GAP steps later, count agreement within a tolerance
pub fn check_poses(args: CheckPosesArgs) -> anyhow::Result<()> {
    let CheckPosesArgs { dir, gap, tolerance, every, poses, layout, json } = args;
    if gap == 0 {
        return Err(Error::Usage("--gap must be >= 1".into()).into());
    }
    let mut ds = Dataset::open(&dir, layout, None)?;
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
                if ds.natural_pairs.is_some() { "(natural pairs)".to_string() } else { format!("{gap} frames") },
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
    Ok(())
}

/// `matchfuse fuse`: Fuse a sequence into one TSDF mesh (+ PNG preview) with given or tracked poses
pub fn fuse(args: FuseArgs) -> anyhow::Result<()> {
    let FuseArgs { input, frames, voxel, trunc, poses, out, chunks, json } = args;
    if chunks == Some(0) {
        return Err(Error::Usage("--chunks 0: expected at least 1".into()).into());
    }
    let opts = crate::cli::fuse::FuseOptions { frames, voxel, trunc, poses, out, chunks, json };
    crate::cli::fuse::run(&input, &opts)?;
    Ok(())
}

/// `matchfuse export`: Export a finished run for other tools
pub fn export(args: ExportArgs) -> anyhow::Result<()> {
    let ExportArgs { scene, formats, result, out } = args;
    let scene = config::load_scene(&scene)?;
    for (f, dir) in crate::export::export_run(&scene, &formats, result, out)? {
        println!("{}: {}", f.name(), dir.display());
    }
    Ok(())
}

/// `matchfuse ply-info`: Read a PLY mesh or point cloud and print its counts and bounds as JSON
pub fn ply_info(args: PlyInfoArgs) -> anyhow::Result<()> {
    let PlyInfoArgs { file } = args;
    let bytes = std::fs::read(&file).map_err(|e| Error::io(&file, e))?;
    let m = matchfuse::io::ply::read_mesh(&bytes).map_err(|e| Error::input(&file, e))?;
    let b = matchfuse::fusion::bounds(&m);
    let v = serde_json::json!({
        "file": file.display().to_string(),
        "vertices": m.vertices.len(),
        "triangles": m.triangles.len(),
        "has_colors": !m.colors.is_empty(),
        "has_normals": !m.normals.is_empty(),
        "bounds_p1_p99": b.map(|(lo, hi)| [lo.as_slice().to_vec(), hi.as_slice().to_vec()]),
    });
    println!("{v}");
    Ok(())
}

/// `matchfuse register`: Register two fragment clouds (B onto A): keypoints, descriptors, matches, RANSAC, ICP, the verifier
pub fn register(args: RegisterArgs) -> anyhow::Result<()> {
    let RegisterArgs {
        a,
        b,
        descriptor: method,
        keypoints,
        seed,
        weights,
        out,
        truth,
        pair: ab,
        sampling,
        camera,
        correspondences,
    } = args;
    use matchfuse::registration::pair;
    if keypoints < 3 {
        return Err(Error::Usage("--keypoints must be >= 3".into()).into());
    }
    let net = matchfuse::nn::load_or_shipped(weights.as_deref())?;
    let camera = camera.as_deref().map(matchfuse::io::camera::parse_camera_flag).transpose().map_err(Error::Usage)?;
    if ab.is_some() && truth.is_none() {
        return Err(Error::Usage("--pair chooses A and B in the --truth trajectory: give --truth too".into()).into());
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
                    return Err(
                        Error::input(t, format!("--pair {},{}: the trajectory has {n} poses", ab[0], ab[1])).into()
                    )
                }
            })
        }
    };
    let request = matchfuse::registration::compose::RegisterRequest {
        method,
        keypoints,
        sampling,
        seed,
        camera,
        params: pair::RegisterParams { seed, correspondences, ..Default::default() },
    };
    let report = matchfuse::registration::compose::register_files(&a, &b, &request, &net, truth.as_ref())?;
    let m = report.result.transform.to_homogeneous();
    for row in 0..4 {
        println!("{:>12.6} {:>12.6} {:>12.6} {:>12.6}", m[(row, 0)], m[(row, 1)], m[(row, 2)], m[(row, 3)]);
    }
    let entry = matchfuse::io::trajectory::LogEntry { i: 0, j: 1, n: 2, matrix: m };
    matchfuse::util::atomic::write_file(&out, |w| {
        matchfuse::io::trajectory::write_log(w, &[entry]).map_err(|e| Error::io(&out, e))
    })?;
    for line in report.lines(&out) {
        println!("{line}");
    }
    Ok(())
}

/// `matchfuse stage`: Run one unit of one stage (for a workflow engine)
pub fn stage(args: StageArgs) -> anyhow::Result<()> {
    use crate::pipeline::units::{parse_batch, Unit};
    let StageArgs { name, scene, fragment, pairs, chunk } = args;
    let scene = config::load_scene(&scene)?;
    let only = |what: &str| -> anyhow::Result<()> {
        if fragment.is_some() || pairs.is_some() || chunk.is_some() {
            return Err(Error::Usage(format!("stage {what}: takes no --fragment, --pairs or --chunk")).into());
        }
        Ok(())
    };
    let unit = match name {
        StageName::Plan => {
            only("plan")?;
            // What a unit holds in memory at most: one TSDF at its budget, plus the frames and features around it.
            let memory_mb = scene.pipeline.tsdf.memory_budget_mb + 1024;
            let v = serde_json::json!({"name": scene.name, "output": scene.output, "scene": scene.file, "memory_mb": memory_mb});
            println!("{v}");
            return Ok(());
        }
        StageName::Evaluate => {
            only("evaluate")?;
            let s = crate::pipeline::run(&scene, &crate::pipeline::RunOptions::default())?;
            println!("{}", s.line);
            return Ok(());
        }
        StageName::Ingest => Unit::Ingest,
        StageName::Fragments => fragment.map_or(Unit::Fragments, Unit::Fragment),
        StageName::Features => fragment.map_or(Unit::FeaturesAll, Unit::Features),
        StageName::Pairs => Unit::Pairs,
        StageName::Matching => match &pairs {
            Some(p) => Unit::Matching(parse_batch(p).map_err(Error::Usage)?),
            None => Unit::MatchingAll,
        },
        StageName::Ba => Unit::Ba,
        StageName::Refine => Unit::Refine,
        StageName::Chunks => Unit::Chunks,
        StageName::Fuse => chunk.map_or(Unit::Fuse, Unit::FuseChunk),
    };
    let takes_fragment = matches!(name, StageName::Fragments | StageName::Features);
    if (fragment.is_some() && !takes_fragment)
        || (pairs.is_some() && name != StageName::Matching)
        || (chunk.is_some() && name != StageName::Fuse)
    {
        return Err(Error::Usage(format!(
            "stage {:?}: --fragment goes with fragments and features, --pairs with matching, --chunk with fuse",
            name
        ))
        .into());
    }
    println!("{}", crate::pipeline::unit(&scene, &unit)?);
    Ok(())
}

/// `matchfuse describe`: Describe keypoints of a cloud into NumPy files: the descriptors and the keypoints
pub fn describe(args: DescribeCloudArgs) -> anyhow::Result<()> {
    let DescribeCloudArgs { cloud, descriptor: method, keypoints, seed, weights, out, repeat, json } = args;
    if keypoints == 0 || repeat == 0 {
        return Err(Error::Usage("--keypoints and --repeat must be at least 1".into()).into());
    }
    if out.extension().and_then(|e| e.to_str()) != Some("npy") {
        return Err(Error::Usage(format!("--out {}: expected a .npy path", out.display())).into());
    }
    let net = matchfuse::nn::load_or_shipped(weights.as_deref())?;
    let points = matchfuse::registration::pair::read_cloud(&cloud)?;
    let kp = matchfuse::descriptor::sample_keypoints(&points, keypoints, seed);
    let mut seconds = Vec::with_capacity(repeat);
    let mut features = None;
    for _ in 0..repeat {
        let f = matchfuse::registration::pair::describe(&points, kp.clone(), method, &net);
        seconds.push(f.seconds);
        features = Some(f);
    }
    let f = features.expect("repeat >= 1");
    let kp_path = out.with_extension("keypoints.npy");
    let flat: Vec<f64> = f.keypoints.iter().flat_map(|k| [k.x, k.y, k.z]).collect();
    matchfuse::util::atomic::write_file(&out, |w| {
        matchfuse::io::npy::write_npy(w, &[f.keypoints.len(), f.dim], &f.descriptors).map_err(|e| Error::io(&out, e))
    })?;
    matchfuse::util::atomic::write_file(&kp_path, |w| {
        matchfuse::io::npy::write_npy(w, &[f.keypoints.len(), 3], &flat).map_err(|e| Error::io(&kp_path, e))
    })?;
    let median = matchfuse::util::stats::median(&mut seconds.clone());
    if json {
        let v = serde_json::json!({
            "cloud": cloud.display().to_string(),
            "points": points.len(),
            "method": method.name(),
            "keypoints": f.keypoints.len(),
            "dimension": f.dim,
            "descriptors": out.display().to_string(),
            "keypoints_file": kp_path.display().to_string(),
            "describe_seconds": seconds,
            "describe_seconds_median": median,
        });
        println!("{v}");
    } else {
        println!(
            "describe {} ({} points, {} keypoints, dimension {}): {:.3} s (median of {repeat}) -> {}, {}",
            method.name(),
            points.len(),
            f.keypoints.len(),
            f.dim,
            median,
            out.display(),
            kp_path.display()
        );
    }
    Ok(())
}

/// `matchfuse train`: Train the 3DMatch descriptor network (self-supervised, from training scenes' fragments)
pub fn train(args: TrainArgs) -> anyhow::Result<()> {
    let TrainArgs { config } = args;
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
    Ok(())
}

/// `matchfuse check`: Load and validate a scene or pipeline config and print the resolved values
pub fn check(args: CheckArgs) -> anyhow::Result<()> {
    let CheckArgs { file, pipeline } = args;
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
    Ok(())
}
