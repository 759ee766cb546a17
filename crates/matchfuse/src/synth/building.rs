//! A multi-room building and a camera path through it, for sequences of
//! any length at a constant density of frames per room: `rooms` rooms of the
//! room spec's size in a row along x, each with its own furniture, joined
//! by doors in the shared walls (staggered, so no line of sight runs along
//! the row). The camera, facing the way it walks with a slow look-around
//! swing, walks through every room and back: in each room
//! half a loop on the way out (the south half), half on the way back (the
//! north half), so every room is seen twice, minutes apart — loop closures
//! for the matching, a long chain for the optimisation.

use super::room::{generate_shell, Part, Room, Shell, WALL_T};
use crate::config::scene::{BuildingSpec, SynthSpec};
use crate::geometry::pose::look_at;
use crate::geometry::Pose;
use crate::util::rng::Rng;
use nalgebra::Vector3;
use std::f64::consts::PI;

/// Rooms for `frames` frames at `spec.frames_per_room` (at least one: a
/// one-room building is a loop in that room).
pub fn room_count(frames: usize, spec: &BuildingSpec) -> usize {
    ((frames as f64 / spec.frames_per_room as f64).round() as usize).max(1)
}

/// The building's geometry (one part a room) and the camera's
/// `world_from_camera` for each of `spec.frames` frames.
pub fn generate(spec: &SynthSpec, building: &BuildingSpec) -> (Room, Vec<Pose>) {
    let rooms = room_count(spec.frames, building);
    let (r, traj) = (&spec.room, &spec.trajectory);
    let l = r.length_m;
    // Each room's width: the spec's, ±15 % (rooms of one size would be
    // more alike than a building's); rooms side by side along x.
    let mut rng = Rng::substream(spec.seed, 0xB01D_5A2E);
    let layout: Vec<RoomPlace> = {
        let mut x = 0.0;
        (0..rooms)
            .map(|_| {
                let w = (r.width_m * rng.range(0.85, 1.15)).max(2.5);
                let place = RoomPlace { x, w, axes: (traj.radius_fraction * w / 2.0, traj.radius_fraction * l / 2.0) };
                x += w + 2.0 * WALL_T;
                place
            })
            .collect()
    };
    // The door between room i and i + 1 (its centre along the shared wall).
    let door_y: Vec<f64> =
        (0..rooms - 1).map(|i| if i % 2 == 0 { l / 2.0 + l / 6.0 } else { l / 2.0 - l / 6.0 }).collect();
    let mut merged: Option<Room> = None;
    for (i, at) in layout.iter().enumerate() {
        let (w, axes) = (at.w, at.axes);
        let mut doors = [None; 4];
        let mut corridors = Vec::new();
        if i + 1 < rooms {
            doors[1] = Some(door_y[i]);
            corridors.push(((w / 2.0 + axes.0, l / 2.0), (w, door_y[i])));
        }
        if i > 0 {
            doors[3] = Some(door_y[i - 1]);
            corridors.push(((0.0, door_y[i - 1]), (w / 2.0 - axes.0, l / 2.0)));
        }
        let seed = spec.seed.wrapping_add(0x9E37_79B9_7F4A_7C15u64.wrapping_mul(i as u64 + 1));
        let room_spec = crate::config::scene::RoomSpec { width_m: w, ..r.clone() };
        let room = generate_shell(&room_spec, traj, seed, &Shell::InBuilding { doors, corridors });
        let offset = Vector3::new(at.x, 0.0, 0.0);
        merged = Some(match merged {
            None => place(room, offset, w, l, r.height_m),
            Some(acc) => append(acc, room, offset, w, l, r.height_m),
        });
    }
    let room = merged.expect("at least one room");
    let poses = path(spec, &layout, &door_y);
    (room, poses)
}

/// Where a room of the building is: its west wall's inner face (x), its
/// width, and its camera loop's semi-axes.
struct RoomPlace {
    x: f64,
    w: f64,
    axes: (f64, f64),
}

/// A room moved by `offset`, as a one-part building.
fn place(mut room: Room, offset: Vector3<f64>, w: f64, l: f64, h: f64) -> Room {
    room.mesh.vertices.iter_mut().for_each(|v| *v += offset);
    room.light += offset;
    room.parts = vec![bounds(0, room.light, offset, w, l, h)];
    room
}

/// `acc` with `room` (moved by `offset`) appended as its next part.
fn append(mut acc: Room, room: Room, offset: Vector3<f64>, w: f64, l: f64, h: f64) -> Room {
    let base = acc.mesh.vertices.len() as u32;
    let first = acc.mesh.triangles.len();
    let mat_base = acc.materials.len() as u16;
    acc.mesh.vertices.extend(room.mesh.vertices.iter().map(|v| v + offset));
    acc.mesh.triangles.extend(room.mesh.triangles.iter().map(|t| [t[0] + base, t[1] + base, t[2] + base]));
    acc.mesh.material.extend(room.mesh.material.iter().map(|m| m + mat_base));
    acc.materials.extend(room.materials);
    acc.furniture.extend(room.furniture);
    acc.parts.push(bounds(first, room.light + offset, offset, w, l, h));
    acc
}

fn bounds(first_triangle: usize, light: Vector3<f64>, offset: Vector3<f64>, w: f64, l: f64, h: f64) -> Part {
    Part {
        first_triangle,
        light,
        lo: offset + Vector3::repeat(-WALL_T),
        hi: offset + Vector3::new(w + WALL_T, l + WALL_T, h + WALL_T),
    }
}

/// Path samples this far apart (metres).
const STEP_M: f64 = 0.01;
/// The view direction is averaged over this much path either side (metres),
/// so the right-angle turns where a loop meets a corridor take about 2 m.
const SMOOTH_M: f64 = 1.0;

/// Out through every room (south half-loops), back through every room (north half-loops).
fn path(spec: &SynthSpec, layout: &[RoomPlace], door_y: &[f64]) -> Vec<Pose> {
    let traj = &spec.trajectory;
    let rooms = layout.len();
    let cy = spec.room.length_m / 2.0;
    // Samples: position (x, y) and the direction the camera would face there (yaw).
    let mut pts: Vec<(f64, f64, f64)> = Vec::new();
    let arc = |pts: &mut Vec<(f64, f64, f64)>, i: usize, t0: f64, t1: f64| {
        let (cx, axes) = (layout[i].x + layout[i].w / 2.0, layout[i].axes);
        let n = ((t1 - t0) * axes.0.max(axes.1) / STEP_M).ceil() as usize;
        for k in 0..n {
            let t = t0 + (t1 - t0) * k as f64 / n as f64;
            // Counter-clockwise, facing the way it walks (the tangent).
            let yaw = (axes.1 * t.cos()).atan2(-axes.0 * t.sin());
            pts.push((cx + axes.0 * t.cos(), cy + axes.1 * t.sin(), yaw));
        }
    };
    let segment = |pts: &mut Vec<(f64, f64, f64)>, a: (f64, f64), b: (f64, f64)| {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let n = ((dx * dx + dy * dy).sqrt() / STEP_M).ceil() as usize;
        let yaw = dy.atan2(dx);
        for k in 0..n {
            let t = k as f64 / n as f64;
            pts.push((a.0 + dx * t, a.1 + dy * t, yaw));
        }
    };
    // Room i's loop points on its east and west sides, and door i (to room i + 1).
    let east = |i: usize| (layout[i].x + layout[i].w / 2.0 + layout[i].axes.0, cy);
    let west = |i: usize| (layout[i].x + layout[i].w / 2.0 - layout[i].axes.0, cy);
    let door = |i: usize| (layout[i].x + layout[i].w + WALL_T, door_y[i]);
    for i in 0..rooms {
        arc(&mut pts, i, PI, 2.0 * PI);
        if i + 1 < rooms {
            segment(&mut pts, east(i), door(i));
            segment(&mut pts, door(i), west(i + 1));
        }
    }
    for i in (0..rooms).rev() {
        arc(&mut pts, i, 0.0, PI);
        if i > 0 {
            segment(&mut pts, west(i), door(i - 1));
            segment(&mut pts, door(i - 1), east(i - 1));
        }
    }
    let last = pts[pts.len() - 1];
    pts.push((west(0).0, west(0).1, last.2));
    // Arc length at each sample; the view direction smoothed (prefix sums of unit vectors).
    let mut s = vec![0.0f64; pts.len()];
    for k in 1..pts.len() {
        s[k] = s[k - 1] + ((pts[k].0 - pts[k - 1].0).powi(2) + (pts[k].1 - pts[k - 1].1).powi(2)).sqrt();
    }
    let mut prefix = vec![(0.0f64, 0.0f64); pts.len() + 1];
    for (k, p) in pts.iter().enumerate() {
        prefix[k + 1] = (prefix[k].0 + p.2.cos(), prefix[k].1 + p.2.sin());
    }
    let half = (SMOOTH_M / STEP_M) as usize;
    let yaw_at = |k: usize| {
        let (a, b) = (k.saturating_sub(half), (k + half + 1).min(pts.len()));
        (prefix[b].1 - prefix[a].1).atan2(prefix[b].0 - prefix[a].0)
    };
    let mut rng = Rng::substream(spec.seed, 0xB01D_1A65);
    let swing_phase = rng.range(0.0, std::f64::consts::TAU);
    let look = traj.look_around_deg.to_radians();
    let pitch0 = traj.pitch_deg.to_radians();
    let total = s[s.len() - 1];
    let frames = spec.frames;
    let mut k = 0;
    (0..frames)
        .map(|j| {
            let sj = total * j as f64 / (frames - 1) as f64;
            while k + 1 < pts.len() && s[k + 1] <= sj {
                k += 1;
            }
            let f = if k + 1 < pts.len() && s[k + 1] > s[k] { (sj - s[k]) / (s[k + 1] - s[k]) } else { 0.0 };
            let next = pts[(k + 1).min(pts.len() - 1)];
            let (x, y) = (pts[k].0 + (next.0 - pts[k].0) * f, pts[k].1 + (next.1 - pts[k].1) * f);
            // A slow look-around swing (one period every 4 m of path) and a little bob.
            let phase = std::f64::consts::TAU * sj / 4.0 + swing_phase;
            let yaw = yaw_at(k) + look * phase.sin();
            let pitch = pitch0 + 0.2 * look * (1.7 * phase).sin();
            let eye = Vector3::new(x, y, traj.height_m + 0.04 * (std::f64::consts::TAU * sj / 1.5).sin());
            let fwd = Vector3::new(yaw.cos() * pitch.cos(), yaw.sin() * pitch.cos(), pitch.sin());
            look_at(eye, eye + fwd, Vector3::z())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(frames: usize) -> (SynthSpec, BuildingSpec) {
        // As scenes/building.yaml has it.
        let s: SynthSpec =
            yaml_serde::from_str(&format!("seed: 3\nframes: {frames}\ntrajectory: {{radius_fraction: 0.45}}\n"))
                .unwrap();
        (s, BuildingSpec { frames_per_room: 500 })
    }

    #[test]
    fn rooms_grow_with_the_frames_and_the_path_stays_inside() {
        let (s, b) = spec(2000);
        assert_eq!(room_count(2000, &b), 4);
        assert_eq!(room_count(300, &b), 1);
        let (room, poses) = generate(&s, &b);
        assert_eq!(room.parts.len(), 4);
        assert_eq!(poses.len(), 2000);
        // Rooms are 0.85-1.15 of the spec's width.
        let pitch = 1.15 * s.room.width_m + 2.0 * WALL_T;
        let (mut max_step, mut max_turn, mut at): (f64, f64, usize) = (0.0, 0.0, 0);
        for (j, p) in poses.iter().enumerate() {
            let e = p.translation.vector;
            assert!(e.x > 0.0 && e.x < 4.0 * pitch && e.y > 0.0 && e.y < s.room.length_m, "frame {j} at {e:?}");
            if j > 0 {
                max_step = max_step.max((e - poses[j - 1].translation.vector).norm());
                let turn = p.rotation.angle_to(&poses[j - 1].rotation).to_degrees();
                if turn > max_turn {
                    (max_turn, at) = (turn, j);
                }
            }
        }
        // Constant speed: every step is the same length, about 2.3 cm at this density.
        assert!(max_step < 0.04, "{max_step}");
        // No turn a tracker could not follow: at most 2.5° a frame.
        assert!(max_turn < 2.5, "{max_turn}° at {at}");
        // Out and back: the last frame is in the first room again.
        let narrow = 0.85 * s.room.width_m + 2.0 * WALL_T;
        assert!(poses[1999].translation.vector.x < pitch);
        assert!(poses.iter().any(|p| p.translation.vector.x > 3.0 * narrow));
    }

    /// No step of the camera passes through a wall or a piece of furniture:
    /// the doors are where the path crosses the walls, the corridors are clear.
    #[test]
    fn the_camera_walks_through_doors_not_walls() {
        let (s, b) = spec(1500);
        let (room, poses) = generate(&s, &b);
        let m = &room.mesh;
        for j in 1..poses.len() {
            let (p, q) = (poses[j - 1].translation.vector, poses[j].translation.vector);
            for t in 0..m.triangles.len() {
                let [a, b2, c] = m.triangle(t);
                assert!(!segment_hits(&p, &q, &a, &b2, &c), "frames {} to {j} pass through triangle {t}", j - 1);
            }
        }
    }

    /// Möller–Trumbore, restricted to the segment p–q.
    fn segment_hits(p: &Vector3<f64>, q: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>) -> bool {
        let d = q - p;
        let (e1, e2) = (b - a, c - a);
        let h = d.cross(&e2);
        let det = e1.dot(&h);
        if det.abs() < 1e-12 {
            return false;
        }
        let f = 1.0 / det;
        let sv = p - a;
        let u = f * sv.dot(&h);
        let qv = sv.cross(&e1);
        let v = f * d.dot(&qv);
        let t = f * e2.dot(&qv);
        (0.0..=1.0).contains(&u) && v >= 0.0 && u + v <= 1.0 && (0.0..=1.0).contains(&t)
    }
}
