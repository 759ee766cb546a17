//! Exact point-to-triangle-mesh distance through a uniform grid of triangle
//! buckets (Ericson, *Real-Time Collision Detection*, §5.1.5 for the
//! closest point on a triangle). Used to score depth and meshes against a
//! ground-truth surface.

use nalgebra::Vector3;
use std::collections::HashMap;

pub struct MeshDistance {
    tris: Vec<[Vector3<f64>; 3]>,
    cell: f64,
    grid: HashMap<(i32, i32, i32), Vec<u32>>,
}

/// Closest point on triangle (a, b, c) to p.
pub fn closest_point_on_triangle(
    p: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
) -> Vector3<f64> {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

impl MeshDistance {
    /// Index triangles given as vertex positions and index triples.
    pub fn new(vertices: &[[f32; 3]], triangles: &[[u32; 3]], cell: f64) -> Self {
        let v = |i: u32| {
            let p = vertices[i as usize];
            Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
        };
        let tris: Vec<[Vector3<f64>; 3]> = triangles.iter().map(|t| [v(t[0]), v(t[1]), v(t[2])]).collect();
        let mut grid: HashMap<(i32, i32, i32), Vec<u32>> = HashMap::new();
        for (k, t) in tris.iter().enumerate() {
            let lo = t[0].inf(&t[1]).inf(&t[2]);
            let hi = t[0].sup(&t[1]).sup(&t[2]);
            let c0 = ((lo.x / cell).floor() as i32, (lo.y / cell).floor() as i32, (lo.z / cell).floor() as i32);
            let c1 = ((hi.x / cell).floor() as i32, (hi.y / cell).floor() as i32, (hi.z / cell).floor() as i32);
            for x in c0.0..=c1.0 {
                for y in c0.1..=c1.1 {
                    for z in c0.2..=c1.2 {
                        grid.entry((x, y, z)).or_default().push(k as u32);
                    }
                }
            }
        }
        MeshDistance { tris, cell, grid }
    }

    /// Index with a bucket size from the mesh itself: three median edge
    /// lengths, within [2, 10] cm. Any size gives the same distances; buckets
    /// much larger than the triangles make each query test thousands of them
    /// (docs/benchmarks.md), much smaller ones make large triangles fill many.
    pub fn with_auto_cell(vertices: &[[f32; 3]], triangles: &[[u32; 3]]) -> Self {
        let step = (triangles.len() / 10_000).max(1);
        let mut edges: Vec<f64> = triangles
            .iter()
            .step_by(step)
            .map(|t| {
                let (a, b) = (vertices[t[0] as usize], vertices[t[1] as usize]);
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt() as f64
            })
            .collect();
        let cell = (3.0 * crate::util::stats::median(&mut edges)).clamp(0.02, 0.1);
        Self::new(vertices, triangles, cell)
    }

    /// Distance from `p` to the mesh, searching at most `max_m` away
    /// (returns `max_m` if nothing is closer).
    pub fn distance(&self, p: &Vector3<f64>, max_m: f64) -> f64 {
        let c = ((p.x / self.cell).floor() as i32, (p.y / self.cell).floor() as i32, (p.z / self.cell).floor() as i32);
        let mut best = max_m;
        let rings = (max_m / self.cell).ceil() as i32 + 1;
        for r in 0..=rings {
            // Every point in ring r is at least (r - 1)·cell away.
            if (r - 1) as f64 * self.cell > best {
                break;
            }
            for x in -r..=r {
                for y in -r..=r {
                    for z in -r..=r {
                        if x.abs() != r && y.abs() != r && z.abs() != r {
                            continue;
                        }
                        if let Some(list) = self.grid.get(&(c.0 + x, c.1 + y, c.2 + z)) {
                            for &t in list {
                                let [a, b, cc] = &self.tris[t as usize];
                                let d = (closest_point_on_triangle(p, a, b, cc) - p).norm();
                                if d < best {
                                    best = d;
                                }
                            }
                        }
                    }
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_to_a_square() {
        let v = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]];
        let t = [[0, 1, 2], [0, 2, 3]];
        let md = MeshDistance::new(&v, &t, 0.1);
        assert!((md.distance(&Vector3::new(0.5, 0.5, 0.3), 1.0) - 0.3).abs() < 1e-12);
        assert!((md.distance(&Vector3::new(1.3, 0.5, 0.4), 1.0) - 0.5).abs() < 1e-12);
        assert_eq!(md.distance(&Vector3::new(5.0, 5.0, 5.0), 1.0), 1.0);
    }

    #[test]
    fn the_bucket_size_does_not_change_distances() {
        // A bumpy 1 m sheet of 1 cm triangles, queried above, below and off its edge.
        let n = 100;
        let mut v = Vec::new();
        for y in 0..=n {
            for x in 0..=n {
                let (fx, fy) = (x as f32 / n as f32, y as f32 / n as f32);
                v.push([fx, fy, 0.05 * (7.0 * fx).sin() * (5.0 * fy).cos()]);
            }
        }
        let mut t = Vec::new();
        for y in 0..n {
            for x in 0..n {
                let i = (y * (n + 1) + x) as u32;
                t.push([i, i + 1, i + n as u32 + 2]);
                t.push([i, i + n as u32 + 2, i + n as u32 + 1]);
            }
        }
        let auto = MeshDistance::with_auto_cell(&v, &t);
        assert!((auto.cell - 0.03).abs() < 0.005, "cell {}", auto.cell);
        let coarse = MeshDistance::new(&v, &t, 0.1);
        for k in 0..200 {
            let f = k as f64 / 200.0;
            let p = Vector3::new(1.4 * f - 0.2, (7.3 * f).fract(), 0.3 * (13.0 * f).sin());
            let (a, b) = (auto.distance(&p, 0.5), coarse.distance(&p, 0.5));
            assert!((a - b).abs() < 1e-12, "{p:?}: {a} against {b}");
        }
    }
}
