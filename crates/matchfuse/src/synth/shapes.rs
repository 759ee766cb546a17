//! Triangle-mesh primitives for synthetic rooms: boxes, cylinders and
//! spheres, each closed with outward-facing triangles (so back-face culling
//! is exact) and tagged with a material index.

use nalgebra::{Rotation3, Vector3};

/// A triangle soup with one material per triangle.
#[derive(Debug, Clone, Default)]
pub struct SceneMesh {
    pub vertices: Vec<Vector3<f64>>,
    pub triangles: Vec<[u32; 3]>,
    pub material: Vec<u16>,
}

impl SceneMesh {
    fn push_quad(&mut self, q: [Vector3<f64>; 4], m: u16) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&q);
        self.triangles.push([base, base + 1, base + 2]);
        self.triangles.push([base, base + 2, base + 3]);
        self.material.extend([m, m]);
    }

    /// An axis-aligned box `[lo, hi]`, rotated by `yaw` (radians) about the
    /// vertical axis through `pivot`.
    pub fn add_box(&mut self, lo: Vector3<f64>, hi: Vector3<f64>, yaw: f64, pivot: Vector3<f64>, m: u16) {
        let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
        let c = |x: f64, y: f64, z: f64| rot * (Vector3::new(x, y, z) - pivot) + pivot;
        let (a, b) = (lo, hi);
        let v = [
            c(a.x, a.y, a.z),
            c(b.x, a.y, a.z),
            c(b.x, b.y, a.z),
            c(a.x, b.y, a.z),
            c(a.x, a.y, b.z),
            c(b.x, a.y, b.z),
            c(b.x, b.y, b.z),
            c(a.x, b.y, b.z),
        ];
        // Counter-clockwise seen from outside.
        self.push_quad([v[0], v[3], v[2], v[1]], m); // bottom (-z)
        self.push_quad([v[4], v[5], v[6], v[7]], m); // top (+z)
        self.push_quad([v[0], v[1], v[5], v[4]], m); // -y
        self.push_quad([v[2], v[3], v[7], v[6]], m); // +y
        self.push_quad([v[1], v[2], v[6], v[5]], m); // +x
        self.push_quad([v[3], v[0], v[4], v[7]], m); // -x
    }

    /// A vertical cylinder with base centre `c`, radius `r`, height `h`.
    pub fn add_cylinder(&mut self, c: Vector3<f64>, r: f64, h: f64, segments: usize, m: u16) {
        let base = self.vertices.len() as u32;
        let n = segments as u32;
        for k in 0..segments {
            let a = std::f64::consts::TAU * k as f64 / segments as f64;
            let (s, co) = a.sin_cos();
            self.vertices.push(c + Vector3::new(r * co, r * s, 0.0));
            self.vertices.push(c + Vector3::new(r * co, r * s, h));
        }
        let bottom = self.vertices.len() as u32;
        self.vertices.push(c);
        self.vertices.push(c + Vector3::new(0.0, 0.0, h));
        let top = bottom + 1;
        for k in 0..n {
            let (b0, t0) = (base + 2 * k, base + 2 * k + 1);
            let (b1, t1) = (base + 2 * ((k + 1) % n), base + 2 * ((k + 1) % n) + 1);
            self.triangles.push([b0, b1, t1]);
            self.triangles.push([b0, t1, t0]);
            self.triangles.push([bottom, b1, b0]);
            self.triangles.push([top, t0, t1]);
            self.material.extend([m; 4]);
        }
    }

    /// A UV sphere centred at `c`.
    pub fn add_sphere(&mut self, c: Vector3<f64>, r: f64, stacks: usize, slices: usize, m: u16) {
        let base = self.vertices.len() as u32;
        for i in 0..=stacks {
            let phi = std::f64::consts::PI * i as f64 / stacks as f64;
            for j in 0..slices {
                let th = std::f64::consts::TAU * j as f64 / slices as f64;
                self.vertices.push(c + r * Vector3::new(phi.sin() * th.cos(), phi.sin() * th.sin(), phi.cos()));
            }
        }
        let s = slices as u32;
        for i in 0..stacks as u32 {
            for j in 0..s {
                let a = base + i * s + j;
                let b = base + i * s + (j + 1) % s;
                let cc = base + (i + 1) * s + (j + 1) % s;
                let d = base + (i + 1) * s + j;
                if i != 0 {
                    self.triangles.push([a, d, b]);
                    self.material.push(m);
                }
                if i + 1 != stacks as u32 {
                    self.triangles.push([b, d, cc]);
                    self.material.push(m);
                }
            }
        }
    }

    pub fn triangle(&self, t: usize) -> [Vector3<f64>; 3] {
        let [a, b, c] = self.triangles[t];
        [self.vertices[a as usize], self.vertices[b as usize], self.vertices[c as usize]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Closed, outward-oriented meshes have volume > 0 by the divergence theorem.
    fn signed_volume(m: &SceneMesh) -> f64 {
        (0..m.triangles.len())
            .map(|t| {
                let [a, b, c] = m.triangle(t);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn primitives_are_closed_and_outward() {
        let mut m = SceneMesh::default();
        m.add_box(Vector3::new(0.0, 0.0, 0.0), Vector3::new(1.0, 2.0, 3.0), 0.3, Vector3::new(0.5, 1.0, 0.0), 0);
        assert!((signed_volume(&m) - 6.0).abs() < 1e-9);
        let mut m = SceneMesh::default();
        m.add_cylinder(Vector3::new(1.0, 1.0, 0.0), 0.5, 2.0, 64, 0);
        let want = std::f64::consts::PI * 0.25 * 2.0;
        assert!((signed_volume(&m) - want).abs() / want < 0.01);
        let mut m = SceneMesh::default();
        m.add_sphere(Vector3::new(1.0, 0.0, 2.0), 0.5, 32, 64, 0);
        let want = 4.0 / 3.0 * std::f64::consts::PI * 0.125;
        assert!((signed_volume(&m) - want).abs() / want < 0.01);
    }
}
