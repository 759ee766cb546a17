use matchfuse::config::scene::*;
use nalgebra::Point3;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let frames: usize = args[1].parse().unwrap();
    let loops: f64 = args[2].parse().unwrap();
    for seed in [5u64, 6, 7, 8] {
        let spec: SynthSpec = serde_yaml::from_str(&format!("seed: {seed}\nframes: {frames}\nnoise: kinect\ntrajectory: {{loops: {loops}}}")).unwrap();
        let scene = matchfuse::synth::SynthScene::new(&spec);
        let r = matchfuse::synth::render::Renderer::new(&scene.room);
        let k = scene.intrinsics; let w = 640usize;
        let (mut c, mut n, mut occl) = (0, 0, 0);
        let mut worst = 1.0f64;
        for i in (0..frames - 30).step_by(frames / 20) {
            let a = scene.render_frame(&r, i); let b = scene.render_frame(&r, i + 30);
            let t = scene.poses[i + 30].inverse() * scene.poses[i];
            let (mut cc, mut nn) = (0, 0);
            for (idx, &d) in a.depth_m.iter().enumerate() {
                if d <= 0.0 { continue; }
                let q = t * Point3::from(k.backproject((idx % w) as f64, (idx / w) as f64, d as f64));
                let Some((u, v)) = k.project(&q.coords) else { continue };
                let Some(p) = k.pixel_index(u, v) else { continue };
                let db = b.depth_m[p]; if db <= 0.0 { continue; }
                nn += 1; if (q.z - db as f64).abs() < 0.05 { cc += 1 } else if q.z > db as f64 { occl += 1 }
            }
            c += cc; n += nn; if nn > 0 { worst = worst.min(cc as f64 / nn as f64); }
        }
        let rot: f64 = (1..frames).map(|i| (scene.poses[i-1].inverse() * scene.poses[i]).rotation.angle().to_degrees()).sum::<f64>() / (frames - 1) as f64;
        println!("seed {seed}: {:.2} deg/frame pooled {:.1}% occl {:.1}% worst pair {:.1}%", rot, 100.0 * c as f64 / n as f64, 100.0 * occl as f64 / n as f64, 100.0 * worst);
    }
}
