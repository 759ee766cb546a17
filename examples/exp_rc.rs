use matchfuse::config::pipeline::PipelineConfig;
use matchfuse::datasets::Dataset;
use matchfuse::tsdf::{raycast, TsdfParams, TsdfVolume};
fn main() {
    let ds = Dataset::open(std::path::Path::new(&std::env::args().nth(1).unwrap()), None, None).unwrap();
    let c = PipelineConfig::default();
    let p = TsdfParams::from_config(&c.tsdf, &c.ingest);
    let mut v = TsdfVolume::new(p);
    let f = ds.read_frame(0).unwrap();
    let pose = matchfuse::geometry::Pose::identity();
    v.integrate(&f.depth_m, &f.color, &ds.intrinsics, &pose).unwrap();
    let valid_in = f.depth_m.iter().filter(|&&d| d >= 0.3 && d <= 6.0).count();
    let m = raycast::raycast(&v, &ds.intrinsics, &pose, 0.27, 6.6, None);
    let valid = m.depth.iter().filter(|&&d| d > 0.0).count();
    let nrm = m.normals.iter().filter(|n| !n.x.is_nan()).count();
    let mut errs: Vec<f32> =
        m.depth.iter().zip(&f.depth_m).filter(|(a, b)| **a > 0.0 && **b > 0.0).map(|(a, b)| (a - b).abs()).collect();
    errs.sort_by(|a, b| a.total_cmp(b));
    println!(
        "input valid {valid_in}, raycast valid {valid}, normals {nrm}, median |d| {:?}, blocks {}",
        errs.get(errs.len() / 2),
        v.block_count()
    );
}
