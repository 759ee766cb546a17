use matchfuse::config::pipeline::PipelineConfig;
use matchfuse::datasets::Dataset;
use matchfuse::tsdf::TsdfParams;
use std::time::Instant;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let ds = Dataset::open(std::path::Path::new(&args[1]), None, None).unwrap();
    let start: usize = args[2].parse().unwrap();
    let n: usize = args[3].parse().unwrap();
    let mut cfg = PipelineConfig::default();
    if let Ok(it) = std::env::var("ITERS") {
        cfg.tracking.iterations = it.split(",").map(|x| x.parse().unwrap()).collect();
    }
    if let Ok(v) = std::env::var("PFL") { cfg.tracking.photometric_from_level = v.parse().unwrap(); }
    cfg.tracking.photometric_weight = std::env::var("PW").ok().and_then(|v| v.parse().ok()).unwrap_or(0.2);
    let params = TsdfParams::from_config(&cfg.tsdf, &cfg.ingest);
    let frames: Vec<usize> = (start..(start + n).min(ds.len())).collect();
    let t = Instant::now();
    let tr = matchfuse::tracking::track_sequence(&ds, &frames, &cfg.tracking, params).unwrap();
    let el = t.elapsed().as_secs_f64();
    let gt: Vec<_> = frames.iter().map(|&i| ds.read_frame(i).unwrap().world_from_camera.unwrap()).collect();
    let g0 = gt[0].inverse();
    let mut errs = vec![];
    let mut rots = vec![];
    for (p, g) in tr.poses.iter().zip(&gt) {
        let rel = g0 * g;
        let e = rel.inverse() * p;
        errs.push(e.translation.vector.norm());
        rots.push(e.rotation.angle().to_degrees());
    }
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    let max = errs.iter().cloned().fold(0.0, f64::max);
    println!(
        "{} frames in {:.1}s ({:.0} ms/frame): ATE mean {:.2} cm max {:.2} cm, rot max {:.2} deg, failed {:?}",
        frames.len(),
        el,
        el * 1e3 / frames.len() as f64,
        mean * 100.0,
        max * 100.0,
        rots.iter().cloned().fold(0.0, f64::max),
        tr.failed
    );
    for (k, f) in tr.frames.iter().enumerate() {
        println!("  {} {:.2} {:.4} err {:.2} cm {:?}", f.frame, f.inlier_fraction, f.rmse_m, errs[k] * 100.0, f.reason);
    }
}
