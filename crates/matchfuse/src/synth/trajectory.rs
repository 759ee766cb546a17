//! Hand-held-like camera paths: an elliptical loop around the room centre at
//! human height, travelled `loops` times (so places are revisited: loop
//! closures and camera pairs ≥ 1 m apart), looking outwards at the walls and
//! furniture with a slow look-around swing in yaw and pitch and a little bob.

use crate::config::scene::TrajectorySpec;
use crate::geometry::pose::look_at;
use crate::geometry::Pose;
use crate::util::rng::Rng;
use nalgebra::Vector3;

/// `world_from_camera` for each of `frames` frames.
pub fn generate(spec: &TrajectorySpec, centre: (f64, f64), axes: (f64, f64), frames: usize, seed: u64) -> Vec<Pose> {
    let mut rng = Rng::substream(seed, 0x7A1E_C702);
    // Random phases make every seed's path different.
    let phase0 = rng.range(0.0, std::f64::consts::TAU);
    let swing_phase = rng.range(0.0, std::f64::consts::TAU);
    let swings_per_loop = 1.0 + rng.range(0.0, 0.5);
    let dir = if rng.chance(0.5) { 1.0 } else { -1.0 };
    let look = spec.look_around_deg.to_radians();
    let pitch0 = spec.pitch_deg.to_radians();
    (0..frames)
        .map(|k| {
            let t = k as f64 / frames as f64;
            let th = phase0 + dir * std::f64::consts::TAU * spec.loops * t;
            let eye = Vector3::new(
                centre.0 + axes.0 * th.cos(),
                centre.1 + axes.1 * th.sin(),
                spec.height_m + 0.04 * (3.0 * th).sin(),
            );
            // Outward direction, turned towards the direction of travel, plus the swing.
            let swing = look * (swings_per_loop * th + swing_phase).sin();
            let yaw = th + dir * 0.5 + swing;
            let pitch = pitch0 + 0.4 * look * (1.7 * swings_per_loop * th + 2.0 * swing_phase).sin() * 0.5;
            let fwd = Vector3::new(yaw.cos() * pitch.cos(), yaw.sin() * pitch.cos(), pitch.sin());
            let roll = 0.03 * (5.0 * th).sin();
            let up = Vector3::new(roll.sin() * -yaw.sin(), roll.sin() * yaw.cos(), roll.cos());
            look_at(eye, eye + fwd, up)
        })
        .collect()
}
