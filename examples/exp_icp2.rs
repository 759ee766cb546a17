use matchfuse::config::pipeline::PipelineConfig;
use matchfuse::datasets::Dataset;
use matchfuse::geometry::Pose;
use matchfuse::tracking::Tracker;
use matchfuse::tsdf::TsdfParams;
fn main() {
    let ds = Dataset::open(std::path::Path::new(&std::env::args().nth(1).unwrap()), None, None).unwrap();
    let mut c = PipelineConfig::default();
    if let Ok(v) = std::env::var("VOX") {
        c.tsdf.voxel_size_m = v.parse().unwrap();
        c.tsdf.truncation_m = 5.0 * c.tsdf.voxel_size_m;
    }
    if let Ok(v) = std::env::var("DMIN") {
        c.ingest.depth_min_m = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("PW") {
        c.tracking.photometric_weight = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("ANG") {
        c.tracking.max_normal_angle_deg = v.parse().unwrap();
    }
    let p = TsdfParams::from_config(&c.tsdf, &c.ingest);
    let f0 = ds.read_frame(0).unwrap();
    let f1 = ds.read_frame(1).unwrap();
    let gt = f0.world_from_camera.unwrap().inverse() * f1.world_from_camera.unwrap();
    let mut tr = Tracker::new(ds.intrinsics, p, c.tracking.clone());
    tr.start(&f0.depth_m, &f0.color, Pose::identity()).unwrap();
    for (name, init) in [("identity", Pose::identity()), ("gt", gt)] {
        let (pose, out, reason) = tr.align_from(&f1.depth_m, &f1.color, &init);
        let e = gt.inverse() * pose;
        println!(
            "{name}: err {:.2} mm {:.2} deg, inliers {} / {} rmse {:.4} {:?}",
            e.translation.vector.norm() * 1e3,
            e.rotation.angle().to_degrees(),
            out.inliers,
            out.valid,
            out.rmse_m,
            reason
        );
    }
    println!("gt motion {:.2} cm {:.2} deg", gt.translation.vector.norm() * 100.0, gt.rotation.angle().to_degrees());
}
