use matchfuse::config::scene::*;
use std::time::Instant;
fn main() {
    let spec: SynthSpec = serde_yaml::from_str("seed: 1\nframes: 300\nroom: {width_m: 4.5, length_m: 4.0, height_m: 2.6, furniture_min: 9, furniture_max: 12}").unwrap();
    let scene = matchfuse::synth::SynthScene::new(&spec);
    let r = matchfuse::synth::render::Renderer::new(&scene.room);
    let k = scene.intrinsics;
    let (mut tr, mut ts, mut tn) = (0.0, 0.0, 0.0);
    for i in (0..300).step_by(10) {
        let t = Instant::now();
        let _ = r.rasterize(&k, &scene.poses[i]);
        tr += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let v = r.render(&k, &scene.poses[i]);
        ts += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let _ = matchfuse::synth::noise::kinect(&v.depth_m, &v.cos_incidence, &k, (0.4, 8.0), &mut matchfuse::util::rng::Rng::new(1));
        tn += t.elapsed().as_secs_f64();
    }
    let t = Instant::now();
    for i in 0..300 { let _ = scene.render_frame(&r, i); }
    println!("render_frame {:.1} ms", t.elapsed().as_secs_f64() / 300.0 * 1e3);
    println!("raster {:.1} ms, render(all) {:.1} ms, noise {:.1} ms", tr / 30.0 * 1e3, ts / 30.0 * 1e3, tn / 30.0 * 1e3);
}
