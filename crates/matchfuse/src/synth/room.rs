//! Procedural indoor rooms: floor, ceiling and walls (as closed slabs, with a
//! door and a window cut out), an exterior seen through the openings, posters
//! on the walls, 8–20 pieces of furniture built from boxes, cylinders and
//! spheres (tables, shelves, chairs, a sofa, cabinets, lamps, plants) and
//! clutter on their surfaces. Everything follows from the seed.

use super::shapes::SceneMesh;
use super::texture::{Material, Pattern};
use crate::config::scene::{RoomSpec, Surface, TrajectorySpec};
use crate::util::rng::Rng;
use nalgebra::Vector3;

/// A generated room: geometry, materials, the light, and the camera loop it
/// was laid out around.
pub struct Room {
    pub mesh: SceneMesh,
    pub materials: Vec<Material>,
    pub light: Vector3<f64>,
    pub width: f64,
    pub length: f64,
    pub height: f64,
    pub furniture: Vec<&'static str>,
    /// Semi-axes of the camera loop (x, y) around the room centre.
    pub loop_axes: (f64, f64),
    /// Runs of triangles with their own light and bounds (one for a room,
    /// one a room for a building), in triangle order.
    pub parts: Vec<Part>,
}

/// A run of a scene's triangles: its light and its axis-aligned bounds.
#[derive(Debug, Clone)]
pub struct Part {
    /// The first triangle of the run (the run ends where the next one starts).
    pub first_triangle: usize,
    pub light: Vector3<f64>,
    pub lo: Vector3<f64>,
    pub hi: Vector3<f64>,
}

impl Room {
    /// The light that shades triangle `t`.
    pub fn light_of(&self, t: usize) -> &Vector3<f64> {
        let i = self.parts.partition_point(|p| p.first_triangle <= t);
        &self.parts[i.saturating_sub(1)].light
    }
}

/// How a room's shell is built.
#[derive(Debug, Clone, Default)]
pub enum Shell {
    /// A room alone: a door and a window at random, the exterior seen through them.
    #[default]
    Standalone,
    /// A room of a building: doors (their centre along the wall) on the
    /// sides given (0: y = 0, 1: x = width, 2: y = length, 3: x = 0), no
    /// window, no exterior; furniture keeps clear of `corridors` (the camera's
    /// way from its loop to each door: segments `((x0, y0), (x1, y1))`).
    InBuilding { doors: [Option<f64>; 4], corridors: Vec<((f64, f64), (f64, f64))> },
}

/// Door width (metres).
pub const DOOR_W: f64 = 0.9;
/// Furniture keeps this far from a corridor's centre line.
const CORRIDOR_CLEARANCE: f64 = 0.7;

/// Wall thickness (metres).
pub const WALL_T: f64 = 0.1;

struct Builder<'a> {
    mesh: SceneMesh,
    materials: Vec<Material>,
    rng: &'a mut Rng,
    spec: &'a RoomSpec,
}

fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
    Vector3::new(x, y, z)
}

impl Builder<'_> {
    fn color(&mut self, lo: f32, hi: f32) -> [f32; 3] {
        [
            self.rng.range(lo as f64, hi as f64) as f32,
            self.rng.range(lo as f64, hi as f64) as f32,
            self.rng.range(lo as f64, hi as f64) as f32,
        ]
    }

    fn material(&mut self, pattern: Pattern, surface: Surface, scale: f32) -> u16 {
        let base = self.color(0.25, 0.85);
        let accent = self.color(0.05, 0.95);
        let offset =
            [self.rng.range(0.0, 100.0) as f32, self.rng.range(0.0, 100.0) as f32, self.rng.range(0.0, 100.0) as f32];
        let m = match surface {
            Surface::Textured => Material::contrasting(base, accent, pattern, scale, offset),
            Surface::Textureless => Material::plain(base),
        };
        self.materials.push(m);
        (self.materials.len() - 1) as u16
    }

    fn furniture_material(&mut self, pattern: Pattern, scale: f32) -> u16 {
        self.material(pattern, self.spec.furniture, scale)
    }

    fn boxed(&mut self, lo: Vector3<f64>, hi: Vector3<f64>, yaw: f64, pivot: Vector3<f64>, m: u16) {
        self.mesh.add_box(lo, hi, yaw, pivot, m);
    }
}

/// A wall along one side, as slabs around optional rectangular openings
/// `(start, end, bottom, top)` measured along the wall.
#[allow(clippy::too_many_arguments, reason = "a wall's geometry, each value named at the call")]
fn wall_with_openings(
    b: &mut Builder,
    along_x: bool,
    fixed: f64,
    outward: f64,
    len: f64,
    h: f64,
    openings: &[(f64, f64, f64, f64)],
    m: u16,
) {
    let mut cuts: Vec<(f64, f64, f64, f64)> = openings.to_vec();
    cuts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut pieces: Vec<(f64, f64, f64, f64)> = Vec::new(); // (s0, s1, z0, z1)
    let mut s = -WALL_T;
    for &(o0, o1, z0, z1) in &cuts {
        pieces.push((s, o0, 0.0, h));
        if z0 > 0.0 {
            pieces.push((o0, o1, 0.0, z0));
        }
        pieces.push((o0, o1, z1, h));
        s = o1;
    }
    pieces.push((s, len + WALL_T, 0.0, h));
    let (t0, t1) = if outward < 0.0 { (fixed - WALL_T, fixed) } else { (fixed, fixed + WALL_T) };
    for (s0, s1, z0, z1) in pieces {
        if s1 - s0 < 1e-6 || z1 - z0 < 1e-6 {
            continue;
        }
        let (lo, hi) = if along_x { (v(s0, t0, z0), v(s1, t1, z1)) } else { (v(t0, s0, z0), v(t1, s1, z1)) };
        b.boxed(lo, hi, 0.0, Vector3::zeros(), m);
    }
}

/// A placed footprint (axis-aligned after rotation) for overlap tests.
#[derive(Clone, Copy)]
struct Footprint {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
}

impl Footprint {
    fn overlaps(&self, o: &Footprint, margin: f64) -> bool {
        self.x0 < o.x1 + margin && o.x0 < self.x1 + margin && self.y0 < o.y1 + margin && o.y0 < self.y1 + margin
    }
}

/// One to three posters on wall `side` (of length `len`) of a `w × l × h`
/// room, skipping any that would overlap an opening.
fn posters(b: &mut Builder, side: usize, len: f64, (w, l, h): (f64, f64, f64), openings: &[(f64, f64, f64, f64)]) {
    let n = 1 + b.rng.below(3);
    for _ in 0..n {
        let pw = b.rng.range(0.4, 0.9);
        let ph = b.rng.range(0.3, 0.7);
        let s = b.rng.range(0.2, (len - pw - 0.2).max(0.21));
        let z = b.rng.range(1.1, (h - ph - 0.15).max(1.11));
        if openings.iter().any(|o| s < o.1 + 0.1 && o.0 < s + pw + 0.1) {
            continue;
        }
        let sc = b.rng.range(0.08, 0.2) as f32;
        let pm = b.material(Pattern::Poster, Surface::Textured, sc);
        let t = 0.012;
        let (lo, hi) = match side {
            0 => (v(s, 0.0, z), v(s + pw, t, z + ph)),
            1 => (v(w - t, s, z), v(w, s + pw, z + ph)),
            2 => (v(s, l - t, z), v(s + pw, l, z + ph)),
            _ => (v(0.0, s, z), v(t, s + pw, z + ph)),
        };
        b.boxed(lo, hi, 0.0, Vector3::zeros(), pm);
    }
}

/// Distance from a point to the camera loop (sampled ellipse).
fn distance_to_loop(x: f64, y: f64, c: (f64, f64), axes: (f64, f64)) -> f64 {
    (0..256)
        .map(|k| {
            let t = std::f64::consts::TAU * k as f64 / 256.0;
            let (px, py) = (c.0 + axes.0 * t.cos(), c.1 + axes.1 * t.sin());
            ((x - px).powi(2) + (y - py).powi(2)).sqrt()
        })
        .fold(f64::MAX, f64::min)
}

fn footprint_clear_of_loop(f: &Footprint, c: (f64, f64), axes: (f64, f64), clearance: f64) -> bool {
    let n = 6;
    for i in 0..=n {
        for j in 0..=n {
            let x = f.x0 + (f.x1 - f.x0) * i as f64 / n as f64;
            let y = f.y0 + (f.y1 - f.y0) * j as f64 / n as f64;
            if distance_to_loop(x, y, c, axes) < clearance {
                return false;
            }
        }
    }
    true
}

#[derive(Clone, Copy, Debug)]
enum Kind {
    Table,
    Shelf,
    Chair,
    Sofa,
    Cabinet,
    Lamp,
    RoundTable,
    Plant,
    Bin,
    Desk,
}

impl Kind {
    fn name(&self) -> &'static str {
        match self {
            Kind::Table => "table",
            Kind::Shelf => "shelf",
            Kind::Chair => "chair",
            Kind::Sofa => "sofa",
            Kind::Cabinet => "cabinet",
            Kind::Lamp => "lamp",
            Kind::RoundTable => "round table",
            Kind::Plant => "plant",
            Kind::Bin => "bin",
            Kind::Desk => "desk",
        }
    }

    /// (width, depth, height) ranges of the bounding box.
    fn size(&self, r: &mut Rng) -> (f64, f64, f64) {
        match self {
            Kind::Table => (r.range(0.9, 1.6), r.range(0.6, 0.9), r.range(0.72, 0.78)),
            Kind::Shelf => (r.range(0.7, 1.2), r.range(0.3, 0.4), r.range(1.5, 1.95)),
            Kind::Chair => (0.46, 0.46, 0.9),
            Kind::Sofa => (r.range(1.5, 2.1), r.range(0.8, 0.9), 0.8),
            Kind::Cabinet => (r.range(0.7, 1.2), r.range(0.4, 0.5), r.range(0.75, 1.0)),
            Kind::Lamp => (0.36, 0.36, r.range(1.4, 1.7)),
            Kind::RoundTable => {
                let d = r.range(0.7, 1.1);
                (d, d, r.range(0.7, 0.76))
            }
            Kind::Plant => (0.5, 0.5, r.range(0.7, 1.2)),
            Kind::Bin => (0.35, 0.35, r.range(0.3, 0.5)),
            Kind::Desk => (r.range(1.1, 1.5), r.range(0.6, 0.75), 0.75),
        }
    }

    fn against_wall(&self) -> bool {
        matches!(self, Kind::Shelf | Kind::Sofa | Kind::Cabinet | Kind::Desk)
    }
}

pub fn generate(spec: &RoomSpec, traj: &TrajectorySpec, seed: u64) -> Room {
    generate_shell(spec, traj, seed, &Shell::Standalone)
}

/// A room with the shell `shell`.
pub fn generate_shell(spec: &RoomSpec, traj: &TrajectorySpec, seed: u64, shell: &Shell) -> Room {
    let mut rng = Rng::substream(seed, 0x600D_F00D);
    let (w, l, h) = (spec.width_m, spec.length_m, spec.height_m);
    let mut b = Builder { mesh: SceneMesh::default(), materials: Vec::new(), rng: &mut rng, spec };

    // Shell: floor, ceiling, four walls with a door and a window.
    let tile = b.rng.range(0.3, 0.6) as f32;
    let floor_m = b.material(Pattern::Tiles, spec.floor, tile);
    let ceil_m = b.material(Pattern::Blobs, spec.walls, 0.8);
    b.boxed(v(-WALL_T, -WALL_T, -WALL_T), v(w + WALL_T, l + WALL_T, 0.0), 0.0, Vector3::zeros(), floor_m);
    b.boxed(v(-WALL_T, -WALL_T, h), v(w + WALL_T, l + WALL_T, h + WALL_T), 0.0, Vector3::zeros(), ceil_m);
    let door_wall = b.rng.below(4);
    let window_wall = (door_wall + 1 + b.rng.below(3)) % 4;
    for side in 0..4 {
        let along_x = side % 2 == 0;
        let len = if along_x { w } else { l };
        let mut openings = Vec::new();
        let standalone = matches!(shell, Shell::Standalone);
        if spec.door && side == door_wall {
            let s = b.rng.range(0.4, len - 1.3);
            if standalone {
                openings.push((s, s + DOOR_W, 0.0, 2.05_f64.min(h - 0.2)));
            }
        }
        if spec.window && side == window_wall {
            let ww = b.rng.range(0.9, 1.6).min(len - 0.8);
            let s = b.rng.range(0.3, len - ww - 0.3);
            if standalone {
                openings.push((s, s + ww, 0.9, (2.1_f64).min(h - 0.25)));
            }
        }
        if let Shell::InBuilding { doors, .. } = shell {
            if let Some(c) = doors[side] {
                openings.push((c - DOOR_W / 2.0, c + DOOR_W / 2.0, 0.0, 2.05_f64.min(h - 0.2)));
            }
        }
        let sc = b.rng.range(0.25, 0.6) as f32;
        let m = b.material(Pattern::Blobs, spec.walls, sc);
        let (fixed, outward) = match side {
            0 => (0.0, -1.0),
            1 => (w, 1.0),
            2 => (l, 1.0),
            _ => (0.0, -1.0),
        };
        wall_with_openings(&mut b, along_x, fixed, outward, len, h, &openings, m);
        // Posters: thin slabs on textured walls, away from the openings.
        if spec.walls == Surface::Textured {
            posters(&mut b, side, len, (w, l, h), &openings);
        }
    }
    // Exterior seen through the openings: ground and a facade 3 m out.
    let ext_m = b.material(Pattern::Blobs, Surface::Textured, 0.7);
    let gap = 1.8;
    let exterior = matches!(shell, Shell::Standalone);
    if exterior {
        b.boxed(
            v(-gap - 0.5, -gap - 0.5, -0.3),
            v(w + gap + 0.5, l + gap + 0.5, -WALL_T),
            0.0,
            Vector3::zeros(),
            ext_m,
        );
        b.boxed(v(-gap - 0.5, -gap - 0.5, -0.3), v(-gap, l + gap + 0.5, h + 1.5), 0.0, Vector3::zeros(), ext_m);
        b.boxed(v(w + gap, -gap - 0.5, -0.3), v(w + gap + 0.5, l + gap + 0.5, h + 1.5), 0.0, Vector3::zeros(), ext_m);
        b.boxed(v(-gap, -gap - 0.5, -0.3), v(w + gap, -gap, h + 1.5), 0.0, Vector3::zeros(), ext_m);
        b.boxed(v(-gap, l + gap, -0.3), v(w + gap, l + gap + 0.5, h + 1.5), 0.0, Vector3::zeros(), ext_m);
    }

    // Furniture around the camera loop.
    let centre = (w / 2.0, l / 2.0);
    let axes = (traj.radius_fraction * w / 2.0, traj.radius_fraction * l / 2.0);
    let count = spec.furniture_min + b.rng.below(spec.furniture_max - spec.furniture_min + 1);
    let kinds = [
        Kind::Table,
        Kind::Shelf,
        Kind::Chair,
        Kind::Sofa,
        Kind::Cabinet,
        Kind::Lamp,
        Kind::RoundTable,
        Kind::Plant,
        Kind::Bin,
        Kind::Desk,
    ];
    let mut placed: Vec<Footprint> = Vec::new();
    let mut names = Vec::new();
    let mut k = 0;
    let mut attempts = 0;
    while names.len() < count && attempts < 4000 {
        attempts += 1;
        // Cycle through kinds so every room has a table, a shelf, a chair and a sofa.
        let kind = if k < 4 { kinds[k] } else { kinds[b.rng.below(kinds.len())] };
        let (fw, fd, fh) = kind.size(b.rng);
        let (x, y, yaw, foot) = if kind.against_wall() || b.rng.chance(0.5) {
            // Back against a random wall, facing the room.
            let side = b.rng.below(4);
            let margin = 0.02;
            match side {
                0 => {
                    let x = b.rng.range(fw / 2.0 + 0.05, w - fw / 2.0 - 0.05);
                    let y = fd / 2.0 + margin;
                    (x, y, 0.0, Footprint { x0: x - fw / 2.0, y0: y - fd / 2.0, x1: x + fw / 2.0, y1: y + fd / 2.0 })
                }
                1 => {
                    let y = b.rng.range(fw / 2.0 + 0.05, l - fw / 2.0 - 0.05);
                    let x = w - fd / 2.0 - margin;
                    (
                        x,
                        y,
                        std::f64::consts::FRAC_PI_2,
                        Footprint { x0: x - fd / 2.0, y0: y - fw / 2.0, x1: x + fd / 2.0, y1: y + fw / 2.0 },
                    )
                }
                2 => {
                    let x = b.rng.range(fw / 2.0 + 0.05, w - fw / 2.0 - 0.05);
                    let y = l - fd / 2.0 - margin;
                    (
                        x,
                        y,
                        std::f64::consts::PI,
                        Footprint { x0: x - fw / 2.0, y0: y - fd / 2.0, x1: x + fw / 2.0, y1: y + fd / 2.0 },
                    )
                }
                _ => {
                    let y = b.rng.range(fw / 2.0 + 0.05, l - fw / 2.0 - 0.05);
                    let x = fd / 2.0 + margin;
                    (
                        x,
                        y,
                        -std::f64::consts::FRAC_PI_2,
                        Footprint { x0: x - fd / 2.0, y0: y - fw / 2.0, x1: x + fd / 2.0, y1: y + fw / 2.0 },
                    )
                }
            }
        } else {
            let x = b.rng.range(0.3, w - 0.3);
            let y = b.rng.range(0.3, l - 0.3);
            let yaw = b.rng.range(-0.6, 0.6);
            let r = 0.5 * (fw * fw + fd * fd).sqrt();
            (x, y, yaw, Footprint { x0: x - r, y0: y - r, x1: x + r, y1: y + r })
        };
        if foot.x0 < 0.0 || foot.y0 < 0.0 || foot.x1 > w || foot.y1 > l {
            continue;
        }
        // Tall pieces keep clear of the camera; low ones only of its feet.
        let clearance = if fh > traj.height_m - 0.6 { 0.9 } else { 0.35 };
        if !footprint_clear_of_loop(&foot, centre, axes, clearance) {
            continue;
        }
        if placed.iter().any(|p| p.overlaps(&foot, 0.08)) {
            continue;
        }
        if let Shell::InBuilding { corridors, .. } = shell {
            if corridors.iter().any(|&(a, c)| footprint_near_segment(&foot, a, c, CORRIDOR_CLEARANCE)) {
                continue;
            }
        }
        placed.push(foot);
        build_piece(&mut b, kind, x, y, yaw, fw, fd, fh);
        names.push(kind.name());
        k += 1;
    }
    let light = v(w / 2.0, l / 2.0, h - 0.3);
    Room {
        mesh: b.mesh,
        materials: b.materials,
        light,
        width: w,
        length: l,
        height: h,
        furniture: names,
        loop_axes: axes,
        parts: vec![Part {
            first_triangle: 0,
            light,
            lo: Vector3::repeat(f64::NEG_INFINITY),
            hi: Vector3::repeat(f64::INFINITY),
        }],
    }
}

/// Whether footprint `f` comes within `clearance` of the segment `a`–`c`.
fn footprint_near_segment(f: &Footprint, a: (f64, f64), c: (f64, f64), clearance: f64) -> bool {
    let grown = Footprint { x0: f.x0 - clearance, y0: f.y0 - clearance, x1: f.x1 + clearance, y1: f.y1 + clearance };
    (0..=32).any(|k| {
        let t = k as f64 / 32.0;
        let (x, y) = (a.0 + (c.0 - a.0) * t, a.1 + (c.1 - a.1) * t);
        x >= grown.x0 && x <= grown.x1 && y >= grown.y0 && y <= grown.y1
    })
}

/// Build one piece with its local frame centred at (x, y) on the floor,
/// width along local x, depth along local y (back at +y... turned by `yaw`).
#[allow(clippy::too_many_arguments)]
fn build_piece(b: &mut Builder, kind: Kind, x: f64, y: f64, yaw: f64, fw: f64, fd: f64, fh: f64) {
    let pivot = v(x, y, 0.0);
    let (hw, hd) = (fw / 2.0, fd / 2.0);
    let bx = |b: &mut Builder, x0: f64, y0: f64, z0: f64, x1: f64, y1: f64, z1: f64, m: u16| {
        b.boxed(v(x + x0, y + y0, z0), v(x + x1, y + y1, z1), yaw, pivot, m);
    };
    // Point in world from local offsets (for cylinders/spheres).
    let at = |lx: f64, ly: f64, z: f64| -> Vector3<f64> {
        let (s, c) = yaw.sin_cos();
        v(x + c * lx - s * ly, y + s * lx + c * ly, z)
    };
    match kind {
        Kind::Table | Kind::Desk => {
            let m = b.furniture_material(Pattern::Wood, 0.35);
            let t = 0.04;
            bx(b, -hw, -hd, fh - t, hw, hd, fh, m);
            let lm = b.furniture_material(Pattern::Plain, 1.0);
            for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let (cx, cy) = (sx * (hw - 0.06), sy * (hd - 0.06));
                bx(b, cx - 0.025, cy - 0.025, 0.0, cx + 0.025, cy + 0.025, fh - t, lm);
            }
            if matches!(kind, Kind::Desk) {
                // A monitor on a stand.
                let mm = b.furniture_material(Pattern::Poster, 0.1);
                bx(b, -0.3, -hd + 0.1, fh + 0.12, 0.3, -hd + 0.14, fh + 0.47, mm);
                bx(b, -0.04, -hd + 0.14, fh, 0.04, -hd + 0.2, fh + 0.12, lm);
            }
            clutter(b, &at, -hw + 0.1, hw - 0.1, -hd + 0.1, hd - 0.1, fh, yaw);
        }
        Kind::RoundTable => {
            let m = b.furniture_material(Pattern::Wood, 0.3);
            let c = at(0.0, 0.0, 0.0);
            b.mesh.add_cylinder(c + v(0.0, 0.0, fh - 0.04), hw, 0.04, 40, m);
            b.mesh.add_cylinder(c, 0.05, fh - 0.04, 16, m);
            b.mesh.add_cylinder(c, 0.25, 0.03, 24, m);
            let r = hw * 0.6;
            clutter(b, &at, -r, r, -r, r, fh, yaw);
        }
        Kind::Shelf => {
            let m = b.furniture_material(Pattern::Wood, 0.4);
            let t = 0.025;
            // Sides, back (against the wall at local -y), top, boards.
            bx(b, -hw, -hd, 0.0, -hw + t, hd, fh, m);
            bx(b, hw - t, -hd, 0.0, hw, hd, fh, m);
            bx(b, -hw + t, -hd, 0.0, hw - t, -hd + t, fh, m);
            let boards = 3 + b.rng.below(3);
            for k in 0..=boards {
                let z = 0.05 + (fh - 0.05 - t) * k as f64 / boards as f64;
                bx(b, -hw + t, -hd + t, z, hw - t, hd, z + t, m);
                if k < boards {
                    // Books.
                    let mut s = -hw + t + 0.02;
                    while s < hw - t - 0.08 {
                        let bw = b.rng.range(0.02, 0.06);
                        let bh = b.rng.range(0.15, ((fh - 0.1) / boards as f64 - 0.05).max(0.16));
                        if b.rng.chance(0.8) {
                            let bm = b.furniture_material(Pattern::Poster, 0.05);
                            let depth = b.rng.range(0.15, fd - 0.06);
                            bx(b, s, -hd + t + 0.01, z + t, s + bw, -hd + t + 0.01 + depth, z + t + bh, bm);
                        }
                        s += bw + b.rng.range(0.0, 0.05);
                    }
                }
            }
        }
        Kind::Chair => {
            let m = b.furniture_material(Pattern::Fabric, 0.15);
            let seat = 0.45;
            bx(b, -hw, -hd, seat - 0.05, hw, hd, seat, m);
            bx(b, -hw, -hd, seat, hw, -hd + 0.04, fh, m);
            let lm = b.furniture_material(Pattern::Plain, 1.0);
            for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let (cx, cy) = (sx * (hw - 0.03), sy * (hd - 0.03));
                bx(b, cx - 0.02, cy - 0.02, 0.0, cx + 0.02, cy + 0.02, seat - 0.05, lm);
            }
        }
        Kind::Sofa => {
            let m = b.furniture_material(Pattern::Fabric, 0.2);
            bx(b, -hw, -hd, 0.1, hw, hd, 0.42, m);
            bx(b, -hw, -hd, 0.42, hw, -hd + 0.2, fh, m);
            bx(b, -hw, -hd, 0.42, -hw + 0.18, hd, 0.62, m);
            bx(b, hw - 0.18, -hd, 0.42, hw, hd, 0.62, m);
            let fm = b.furniture_material(Pattern::Plain, 1.0);
            bx(b, -hw + 0.05, -hd + 0.05, 0.0, hw - 0.05, hd - 0.05, 0.1, fm);
            // Cushions.
            let cm = b.furniture_material(Pattern::Blobs, 0.1);
            let c = at(-hw * 0.45, -hd + 0.3, 0.55);
            b.mesh.add_sphere(c, 0.13, 10, 16, cm);
        }
        Kind::Cabinet => {
            let m = b.furniture_material(Pattern::Wood, 0.3);
            bx(b, -hw, -hd, 0.0, hw, hd, fh, m);
            let dm = b.furniture_material(Pattern::Blobs, 0.15);
            let drawers = 2 + b.rng.below(3);
            for k in 0..drawers {
                let z0 = 0.05 + (fh - 0.1) * k as f64 / drawers as f64;
                let z1 = 0.05 + (fh - 0.1) * (k + 1) as f64 / drawers as f64 - 0.03;
                bx(b, -hw + 0.03, hd, z0, hw - 0.03, hd + 0.015, z1, dm);
            }
            clutter(b, &at, -hw + 0.1, hw - 0.1, -hd + 0.1, hd - 0.1, fh, yaw);
        }
        Kind::Lamp => {
            let m = b.furniture_material(Pattern::Plain, 1.0);
            let c = at(0.0, 0.0, 0.0);
            b.mesh.add_cylinder(c, 0.15, 0.03, 24, m);
            b.mesh.add_cylinder(c, 0.015, fh - 0.25, 12, m);
            let sm = b.furniture_material(Pattern::Fabric, 0.1);
            b.mesh.add_cylinder(c + v(0.0, 0.0, fh - 0.28), 0.18, 0.28, 32, sm);
        }
        Kind::Plant => {
            let pm = b.furniture_material(Pattern::Blobs, 0.1);
            let c = at(0.0, 0.0, 0.0);
            b.mesh.add_cylinder(c, 0.16, 0.35, 24, pm);
            let fm = b.furniture_material(Pattern::Fabric, 0.06);
            let n = 3 + b.rng.below(3);
            for _ in 0..n {
                let off = v(b.rng.range(-0.1, 0.1), b.rng.range(-0.1, 0.1), b.rng.range(0.45, fh - 0.15));
                let r = b.rng.range(0.12, 0.22);
                b.mesh.add_sphere(c + off, r, 10, 16, fm);
            }
        }
        Kind::Bin => {
            let m = b.furniture_material(Pattern::Blobs, 0.08);
            if b.rng.chance(0.5) {
                b.mesh.add_cylinder(at(0.0, 0.0, 0.0), hw * 0.9, fh, 24, m);
            } else {
                bx(b, -hw * 0.9, -hd * 0.9, 0.0, hw * 0.9, hd * 0.9, fh, m);
            }
        }
    }
}

/// Small objects (books, mugs, bottles, balls) on a surface at height `z`
/// within the local rectangle.
#[allow(clippy::too_many_arguments)]
fn clutter(
    b: &mut Builder,
    at: &dyn Fn(f64, f64, f64) -> Vector3<f64>,
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    z: f64,
    yaw: f64,
) {
    if !b.spec.clutter || x1 <= x0 || y1 <= y0 {
        return;
    }
    let n = 1 + b.rng.below(4);
    let mut used: Vec<(f64, f64, f64)> = Vec::new();
    for _ in 0..n {
        let (lx, ly) = (b.rng.range(x0, x1), b.rng.range(y0, y1));
        if used.iter().any(|(ux, uy, r)| ((ux - lx).powi(2) + (uy - ly).powi(2)).sqrt() < r + 0.15) {
            continue;
        }
        let c = at(lx, ly, z);
        let pat = if b.rng.chance(0.5) { Pattern::Poster } else { Pattern::Blobs };
        let m = b.furniture_material(pat, 0.04);
        match b.rng.below(4) {
            0 => {
                let r = b.rng.range(0.03, 0.05);
                b.mesh.add_cylinder(c, r, b.rng.range(0.08, 0.12), 20, m);
                used.push((lx, ly, r));
            }
            1 => {
                let r = b.rng.range(0.03, 0.045);
                b.mesh.add_cylinder(c, r, b.rng.range(0.2, 0.3), 20, m);
                used.push((lx, ly, r));
            }
            2 => {
                let r = b.rng.range(0.05, 0.1);
                b.mesh.add_sphere(c + v(0.0, 0.0, r), r, 12, 20, m);
                used.push((lx, ly, r));
            }
            _ => {
                let (bw, bd, bh) = (b.rng.range(0.12, 0.25), b.rng.range(0.1, 0.18), b.rng.range(0.02, 0.06));
                let by = yaw + b.rng.range(-0.5, 0.5);
                b.mesh.add_box(c - v(bw / 2.0, bd / 2.0, 0.0), c + v(bw / 2.0, bd / 2.0, bh), by, c, m);
                used.push((lx, ly, 0.5 * (bw * bw + bd * bd).sqrt()));
            }
        }
    }
}
