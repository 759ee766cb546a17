use matchfuse::datasets::Dataset;
use matchfuse::tsdf::*;
use std::time::Instant;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let vs: f64 = args[1].parse().unwrap();
    let tr: f64 = args[2].parse().unwrap();
    let ds = Dataset::open(std::path::Path::new("out/test-01/sequence"), None, None).unwrap();
    let params = TsdfParams {
        voxel_size_m: vs,
        truncation_m: tr,
        max_weight: 128.0,
        depth_min_m: 0.3,
        depth_max_m: 6.0,
        memory_budget_bytes: 8 << 30,
    };
    let mut vol = TsdfVolume::new(params);
    let frames: Vec<_> = (0..50).map(|i| ds.read_frame(i).unwrap()).collect();
    let t = Instant::now();
    let mut touched = 0;
    for f in &frames {
        let s = vol.integrate(&f.depth_m, &f.color, &ds.intrinsics, &f.world_from_camera.unwrap()).unwrap();
        touched += s.touched_blocks;
    }
    let t2 = Instant::now();
    for f in &frames {
        let _ = vol.touched_keys(&f.depth_m, &ds.intrinsics, &f.world_from_camera.unwrap());
    }
    println!("touched_keys {:.1} ms/frame", t2.elapsed().as_secs_f64() * 1e3 / 50.0);
    println!(
        "{:.1} ms/frame, {} blocks, touched/frame {}",
        t.elapsed().as_secs_f64() * 1e3 / 50.0,
        vol.block_count(),
        touched / 50
    );
}
#[allow(dead_code)]
fn x() {}
