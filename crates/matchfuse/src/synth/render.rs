//! Exact depth and colour of a triangle scene by z-buffered rasterisation.
//! Depth at each pixel centre is the exact intersection of the pixel's ray
//! with the triangle's plane (not an interpolated value), so back-projected
//! depth lands on `gt_mesh.ply` up to float precision. Triangles are
//! back-face culled (the scene's primitives are closed) and clipped at a near
//! plane. Shading is view-independent (see `texture::shade`).

use super::room::Room;
use super::texture::shade;
use crate::geometry::{Intrinsics, Pose};
use nalgebra::Vector3;

const NEAR_M: f64 = 0.02;
const SKY: [u8; 3] = [205, 222, 242];

/// Per-scene precomputation shared by all frames.
pub struct Renderer<'a> {
    room: &'a Room,
    normals: Vec<Vector3<f64>>,
    /// Parts of the scene (rooms of a building) whose bounds are farther
    /// from the eye than this are skipped: beyond the sensor's range, their
    /// depth would be dropped, and the walls between hide most of them.
    cull_m: f64,
}

/// One rendered view.
pub struct View {
    /// Exact depth along the optical axis (0 where nothing is hit).
    pub depth_m: Vec<f32>,
    pub color: Vec<u8>,
    /// |cos| of the incidence angle between the ray and the surface normal.
    pub cos_incidence: Vec<f32>,
}

impl<'a> Renderer<'a> {
    /// A renderer drawing every part.
    pub fn new(room: &'a Room) -> Self {
        Self::with_cull(room, f64::INFINITY)
    }

    /// A renderer drawing the parts within `cull_m` of the eye.
    pub fn with_cull(room: &'a Room, cull_m: f64) -> Self {
        let normals = (0..room.mesh.triangles.len())
            .map(|t| {
                let [a, b, c] = room.mesh.triangle(t);
                (b - a).cross(&(c - a)).normalize()
            })
            .collect();
        Renderer { room, normals, cull_m }
    }

    /// Triangle index per pixel and exact depth (u32::MAX / +inf = empty).
    pub fn rasterize(&self, k: &Intrinsics, world_from_camera: &Pose) -> (Vec<u32>, Vec<f64>) {
        let (w, h) = (k.width as usize, k.height as usize);
        let mut zbuf = vec![f64::INFINITY; w * h];
        let mut ids = vec![u32::MAX; w * h];
        let cam_from_world = world_from_camera.inverse();
        let eye = world_from_camera.translation.vector;
        let mesh = &self.room.mesh;
        let parts = &self.room.parts;
        // Parts farther from the eye than the cull distance are not drawn.
        let visible: Vec<std::ops::Range<usize>> = (0..parts.len())
            .filter(|&i| distance_to_box(&eye, &parts[i].lo, &parts[i].hi) <= self.cull_m)
            .map(|i| parts[i].first_triangle..parts.get(i + 1).map_or(mesh.triangles.len(), |p| p.first_triangle))
            .collect();
        for t in visible.into_iter().flatten() {
            let [a, b, c] = mesh.triangle(t);
            let n = &self.normals[t];
            if n.dot(&(a - eye)) >= 0.0 {
                continue; // back-facing
            }
            let pc = [
                cam_from_world * nalgebra::Point3::from(a),
                cam_from_world * nalgebra::Point3::from(b),
                cam_from_world * nalgebra::Point3::from(c),
            ];
            let pc = [pc[0].coords, pc[1].coords, pc[2].coords];
            if pc.iter().all(|p| p.z < NEAR_M) {
                continue;
            }
            let nc = cam_from_world.rotation * n;
            let d = nc.dot(&pc[0]);
            let poly = clip_near(&pc);
            for i in 1..poly.len().saturating_sub(1) {
                self.fill(k, [poly[0], poly[i], poly[i + 1]], &nc, d, t as u32, &mut zbuf, &mut ids);
            }
        }
        (ids, zbuf)
    }

    #[allow(clippy::too_many_arguments)]
    fn fill(
        &self,
        k: &Intrinsics,
        tri: [Vector3<f64>; 3],
        nc: &Vector3<f64>,
        d: f64,
        id: u32,
        zbuf: &mut [f64],
        ids: &mut [u32],
    ) {
        let (w, h) = (k.width as usize, k.height as usize);
        let proj = |p: &Vector3<f64>| (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);
        let (p0, p1, p2) = (proj(&tri[0]), proj(&tri[1]), proj(&tri[2]));
        let area = (p1.0 - p0.0) * (p2.1 - p0.1) - (p1.1 - p0.1) * (p2.0 - p0.0);
        if area.abs() < 1e-12 {
            return;
        }
        let s = area.signum();
        let umin = p0.0.min(p1.0).min(p2.0).floor().max(0.0);
        let umax = p0.0.max(p1.0).max(p2.0).ceil().min(w as f64 - 1.0);
        let vmin = p0.1.min(p1.1).min(p2.1).floor().max(0.0);
        let vmax = p0.1.max(p1.1).max(p2.1).ceil().min(h as f64 - 1.0);
        if umin > umax || vmin > vmax {
            return;
        }
        // Edge functions e_i(u, v) = A_i u + B_i v + C_i, >= 0 inside (after sign fix).
        let edge = |a: (f64, f64), b: (f64, f64)| {
            let (ea, eb) = (s * (a.1 - b.1), s * (b.0 - a.0));
            (ea, eb, -(ea * a.0 + eb * a.1))
        };
        let es = [edge(p1, p2), edge(p2, p0), edge(p0, p1)];
        let eps = -1e-9 * area.abs();
        for v in vmin as usize..=vmax as usize {
            let vf = v as f64;
            let ry = (vf - k.cy) / k.fy;
            let row = v * w;
            for u in umin as usize..=umax as usize {
                let uf = u as f64;
                if es.iter().any(|e| e.0 * uf + e.1 * vf + e.2 < eps) {
                    continue;
                }
                let rx = (uf - k.cx) / k.fx;
                let denom = nc.x * rx + nc.y * ry + nc.z;
                if denom.abs() < 1e-12 {
                    continue;
                }
                let z = d / denom;
                if z > NEAR_M && z < zbuf[row + u] {
                    zbuf[row + u] = z;
                    ids[row + u] = id;
                }
            }
        }
    }

    /// Render exact depth, colour and incidence from `world_from_camera`.
    pub fn render(&self, k: &Intrinsics, world_from_camera: &Pose) -> View {
        let (ids, zbuf) = self.rasterize(k, world_from_camera);
        let n = ids.len();
        let mut depth_m = vec![0.0f32; n];
        let mut color = vec![0u8; 3 * n];
        let mut cos_incidence = vec![0.0f32; n];
        let w = k.width as usize;
        let eye = world_from_camera.translation.vector;
        for i in 0..n {
            let id = ids[i];
            if id == u32::MAX {
                color[3 * i..3 * i + 3].copy_from_slice(&SKY);
                continue;
            }
            let z = zbuf[i];
            let (u, v) = ((i % w) as f64, (i / w) as f64);
            let p_cam = k.backproject(u, v, z);
            let p = world_from_camera * nalgebra::Point3::from(p_cam);
            let nrm = &self.normals[id as usize];
            let mat = &self.room.materials[self.room.mesh.material[id as usize] as usize];
            let rgb = shade(mat.albedo(&p.coords), &p.coords, nrm, self.room.light_of(id as usize));
            color[3 * i..3 * i + 3].copy_from_slice(&rgb);
            depth_m[i] = z as f32;
            let ray = (p.coords - eye).normalize();
            cos_incidence[i] = nrm.dot(&ray).abs() as f32;
        }
        View { depth_m, color, cos_incidence }
    }
}

/// Euclidean distance from `p` to the box `[lo, hi]` (0 inside).
fn distance_to_box(p: &Vector3<f64>, lo: &Vector3<f64>, hi: &Vector3<f64>) -> f64 {
    let d = Vector3::new(
        (lo.x - p.x).max(p.x - hi.x).max(0.0),
        (lo.y - p.y).max(p.y - hi.y).max(0.0),
        (lo.z - p.z).max(p.z - hi.z).max(0.0),
    );
    d.norm()
}

/// Clip a camera-space triangle against z >= NEAR_M (Sutherland–Hodgman).
fn clip_near(p: &[Vector3<f64>; 3]) -> Vec<Vector3<f64>> {
    let mut out = Vec::with_capacity(4);
    for i in 0..3 {
        let (a, b) = (p[i], p[(i + 1) % 3]);
        let (ina, inb) = (a.z >= NEAR_M, b.z >= NEAR_M);
        if ina {
            out.push(a);
        }
        if ina != inb {
            let t = (NEAR_M - a.z) / (b.z - a.z);
            out.push(a + (b - a) * t);
        }
    }
    out
}
