use matchfuse::config::pipeline::PipelineConfig;
use matchfuse::datasets::Dataset;
use matchfuse::geometry::Pose;
use matchfuse::tracking::Tracker;
use matchfuse::tsdf::TsdfParams;
use nalgebra::Vector3;
fn main() {
    let ds = Dataset::open(std::path::Path::new("out/test-01/sequence"), None, None).unwrap();
    let cfg = PipelineConfig::default();
    let params = TsdfParams::from_config(&cfg.tsdf, &cfg.ingest);
    let target: usize = std::env::args().nth(1).unwrap().parse().unwrap();
    let g0 = ds.read_frame(0).unwrap().world_from_camera.unwrap().inverse();
    let mut tr = Tracker::new(ds.intrinsics, params, cfg.tracking.clone());
    for i in 0..target {
        let f = ds.read_frame(i).unwrap();
        let p = g0 * f.world_from_camera.unwrap();
        if i == 0 {
            tr.start(&f.depth_m, &f.color, p).unwrap();
        } else if std::env::var_os("LIVE").is_some() {
            tr.track(i, &f.depth_m, &f.color).unwrap();
        } else {
            tr.fuse_at(&f.depth_m, &f.color, p).unwrap();
        }
    }
    let f = ds.read_frame(target).unwrap();
    let gt = g0 * f.world_from_camera.unwrap();
    let (lp, _, _) = tr.align(&f.depth_m, &f.color);
    println!("live align err {:.2} mm", (gt.inverse() * lp).translation.vector.norm() * 1e3);
    for off in [
        Vector3::zeros(),
        Vector3::new(0.005, 0.0, 0.0),
        Vector3::new(0.0, 0.005, 0.0),
        Vector3::new(0.0, 0.0, 0.005),
        Vector3::new(0.01, 0.01, 0.0),
    ] {
        let init = gt * Pose::new(off, Vector3::zeros());
        let (pose, out, reason) = tr.align_from(&f.depth_m, &f.color, &init);
        let e = gt.inverse() * pose;
        println!(
            "off {:?} -> err {:.2} mm (rot {:.3} deg) inl {} / {} {:?}",
            off.as_slice(),
            e.translation.vector.norm() * 1e3,
            e.rotation.angle().to_degrees(),
            out.inliers,
            out.valid,
            reason
        );
    }
}
