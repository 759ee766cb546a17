//! Truncated distance function (TDF) volumes, the 3DMatch network's input:
//! voxel 0.01 m, value `1 − min(dist / trunc, 1)` (1 on the surface, 0 at or
//! beyond 5 voxels), `dist` the exact Euclidean distance from the voxel to
//! the nearest occupied voxel, computed with the separable exact distance
//! transform of Felzenszwalb & Huttenlocher (2012) — never a per-voxel
//! nearest-neighbour search.
//!
//! Points are snapped to the nearest grid point (grid point `i` sits at
//! `origin + i·voxel`). A fragment keeps only an occupancy bitset; a 30³
//! patch is computed on demand from a 40³ window (30 + 2 × 5 voxels of
//! margin), which gives exactly the values of the whole-fragment grid
//! because no occupied voxel farther than the truncation changes a value
//! (test `patch_equals_crop_of_dense_grid`). Patches are aligned to the
//! fragment's axes, i.e. its first camera's axes, as in 3DMatch.

use nalgebra::Vector3;

/// Side of a patch (voxels): the network's input.
pub const PATCH: usize = 30;
pub const PATCH_VOXELS: usize = PATCH * PATCH * PATCH;
/// Truncation in voxels (3DMatch: 5).
pub const TRUNC_VOXELS: usize = 5;
const WIN: usize = PATCH + 2 * TRUNC_VOXELS;
const FAR: f32 = 1e9;

/// Occupied grid points of one cloud.
#[derive(Debug, Clone)]
pub struct Occupancy {
    pub origin: Vector3<f64>,
    pub voxel: f64,
    pub dims: [usize; 3],
    bits: Vec<u64>,
    pub occupied: usize,
}

impl Occupancy {
    /// Snap `points` to a grid of `voxel` metres.
    pub fn from_points(points: &[[f32; 3]], voxel: f64) -> Self {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for p in points {
            let v = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            lo = lo.inf(&v);
            hi = hi.sup(&v);
        }
        if points.is_empty() {
            return Occupancy { origin: Vector3::zeros(), voxel, dims: [0; 3], bits: Vec::new(), occupied: 0 };
        }
        let origin = (lo / voxel).map(|v| v.floor()) * voxel;
        let ext = (hi - origin) / voxel;
        let dims = [ext.x.round() as usize + 1, ext.y.round() as usize + 1, ext.z.round() as usize + 1];
        let n = dims[0] * dims[1] * dims[2];
        let mut occ = Occupancy { origin, voxel, dims, bits: vec![0; n.div_ceil(64)], occupied: 0 };
        for p in points {
            if let Some(i) = occ.index_of(&Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)) {
                if occ.bits[i / 64] & (1 << (i % 64)) == 0 {
                    occ.occupied += 1;
                }
                occ.bits[i / 64] |= 1 << (i % 64);
            }
        }
        occ
    }

    /// Nearest grid point of `p` (None outside the grid).
    pub fn grid_of(&self, p: &Vector3<f64>) -> [i64; 3] {
        let g = (p - self.origin) / self.voxel;
        [g.x.round() as i64, g.y.round() as i64, g.z.round() as i64]
    }

    fn index_of(&self, p: &Vector3<f64>) -> Option<usize> {
        let g = self.grid_of(p);
        self.linear(g)
    }

    #[inline]
    fn linear(&self, g: [i64; 3]) -> Option<usize> {
        let [dx, dy, dz] = self.dims;
        if g[0] < 0 || g[1] < 0 || g[2] < 0 || g[0] >= dx as i64 || g[1] >= dy as i64 || g[2] >= dz as i64 {
            return None;
        }
        Some(g[0] as usize + dx * (g[1] as usize + dy * g[2] as usize))
    }

    #[inline]
    pub fn is_occupied(&self, g: [i64; 3]) -> bool {
        self.linear(g).map(|i| self.bits[i / 64] & (1 << (i % 64)) != 0).unwrap_or(false)
    }

    /// The 30³ TDF patch centred on `center` (fragment coordinates): grid
    /// points `c − 15 … c + 14` per axis around the nearest grid point `c`,
    /// x fastest. `scratch` is reused between calls.
    pub fn patch(&self, center: &Vector3<f64>, scratch: &mut PatchScratch, out: &mut [f32]) {
        assert_eq!(out.len(), PATCH_VOXELS);
        let c = self.grid_of(center);
        let h = (PATCH / 2 + TRUNC_VOXELS) as i64;
        let f = &mut scratch.f;
        f.resize(WIN * WIN * WIN, FAR);
        for z in 0..WIN {
            for y in 0..WIN {
                for x in 0..WIN {
                    let g = [c[0] - h + x as i64, c[1] - h + y as i64, c[2] - h + z as i64];
                    f[x + WIN * (y + WIN * z)] = if self.is_occupied(g) { 0.0 } else { FAR };
                }
            }
        }
        finish_window(scratch, out);
    }

    /// The patch in a frame rotated by `rot` (patch axes = `rot` applied to
    /// the fragment's axes) around `center`: the window's voxels sample the
    /// occupancy at their nearest grid point, then the exact distance
    /// transform runs in the patch frame. For training augmentation.
    pub fn patch_rotated(
        &self,
        center: &Vector3<f64>,
        rot: &nalgebra::Rotation3<f64>,
        scratch: &mut PatchScratch,
        out: &mut [f32],
    ) {
        assert_eq!(out.len(), PATCH_VOXELS);
        let h = (PATCH / 2 + TRUNC_VOXELS) as f64;
        let c = self.grid_of(center);
        let cg = Vector3::new(c[0] as f64, c[1] as f64, c[2] as f64);
        let m = rot.matrix();
        let f = &mut scratch.f;
        f.resize(WIN * WIN * WIN, FAR);
        for z in 0..WIN {
            for y in 0..WIN {
                for x in 0..WIN {
                    let v = Vector3::new(x as f64 - h, y as f64 - h, z as f64 - h);
                    let g = cg + m * v;
                    let gi = [g.x.round() as i64, g.y.round() as i64, g.z.round() as i64];
                    f[x + WIN * (y + WIN * z)] = if self.is_occupied(gi) { 0.0 } else { FAR };
                }
            }
        }
        finish_window(scratch, out);
    }

    /// The whole grid's TDF (x fastest), for export and tests.
    pub fn dense_tdf(&self) -> Vec<f32> {
        let [dx, dy, dz] = self.dims;
        let mut f: Vec<f32> =
            (0..dx * dy * dz).map(|i| if self.bits[i / 64] & (1 << (i % 64)) != 0 { 0.0 } else { FAR }).collect();
        edt3(&mut f, self.dims, &mut LineScratch::default());
        let t = TRUNC_VOXELS as f32;
        f.iter_mut().for_each(|v| *v = 1.0 - (v.sqrt() / t).min(1.0));
        f
    }
}

/// Reusable buffers of `Occupancy::patch`.
#[derive(Default)]
pub struct PatchScratch {
    f: Vec<f32>,
    line: LineScratch,
    /// Neighbour indices (frame-aligned patches).
    pub(crate) idx: Vec<usize>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<PatchScratch> = std::cell::RefCell::new(PatchScratch::default());
}

/// Run `f` with this thread's patch buffers, kept between calls: rayon's
/// per-job `for_each_init` would build them afresh hundreds of times a
/// describe, and every fresh half-megabyte of buffers is new pages the
/// kernel zero-fills.
pub fn with_scratch<R>(f: impl FnOnce(&mut PatchScratch) -> R) -> R {
    SCRATCH.with_borrow_mut(f)
}

impl PatchScratch {
    /// The (30 + 2·5)³ window, every voxel empty.
    pub(crate) fn window(&mut self) -> &mut [f32] {
        self.f.clear();
        self.f.resize(WIN * WIN * WIN, FAR);
        &mut self.f
    }
}

/// Distance-transform the window (0 at occupied voxels, `FAR` elsewhere)
/// and write its central 30³ as TDF values.
///
/// Only distances up to the truncation matter (beyond it the TDF is 0),
/// so the transform is separable with bounded windows: exact 1-D distances
/// along x (two sweeps, capped just past the truncation), then
/// `h(y) = min_{|dy| ≤ T} dy² + g(y + dy)` along y and the same along z.
/// A site nearer than T differs from the voxel by at most T on every
/// axis, so every distance ≤ T is exact and every other one is > T: the
/// TDF equals the exact transform's (test `patch_equals_crop_of_dense_grid`).
/// Each pass only computes what the next reads (the central 30 columns,
/// then the central 30 rows), about a third of the full passes' time
/// (docs/benchmarks.md).
pub(crate) fn finish_window(scratch: &mut PatchScratch, out: &mut [f32]) {
    const T: usize = TRUNC_VOXELS;
    // The window's margin is the truncation.
    const M: usize = TRUNC_VOXELS;
    // Anything beyond the truncation: its square exceeds T².
    const CAP: f32 = ((T + 1) * (T + 1)) as f32;
    let f = &mut scratch.f;
    // Pass 1, x: squared 1-D distance to the nearest site on the row, for
    // the central 30 columns of every row of the window.
    let g = &mut scratch.line.src;
    g.clear();
    g.resize(WIN * WIN * PATCH, CAP);
    for row in 0..WIN * WIN {
        let line = &f[row * WIN..(row + 1) * WIN];
        let dst = &mut g[row * PATCH..(row + 1) * PATCH];
        if line.iter().all(|&v| v >= FAR) {
            continue; // stays at CAP
        }
        // Forward sweep: distance to the last site at or before x.
        let mut last: Option<usize> = None;
        let mut fwd = [usize::MAX; WIN];
        for (x, &v) in line.iter().enumerate() {
            if v < FAR {
                last = Some(x);
            }
            if let Some(l) = last {
                fwd[x] = x - l;
            }
        }
        let mut next: Option<usize> = None;
        for x in (0..WIN).rev() {
            if line[x] < FAR {
                next = Some(x);
            }
            let back = next.map_or(usize::MAX, |n| n - x);
            if (M..M + PATCH).contains(&x) {
                let d = fwd[x].min(back);
                dst[x - M] = if d <= T { (d * d) as f32 } else { CAP };
            }
        }
    }
    // Pass 2, y: for every z of the window, the central 30 rows.
    let h = &mut scratch.line.dst;
    h.clear();
    h.resize(WIN * PATCH * PATCH, CAP);
    for z in 0..WIN {
        for y in 0..PATCH {
            let dst = &mut h[(z * PATCH + y) * PATCH..(z * PATCH + y + 1) * PATCH];
            let yc = y + M;
            for dy in -(T as isize)..=(T as isize) {
                let yy = yc as isize + dy;
                if !(0..WIN as isize).contains(&yy) {
                    continue;
                }
                let add = (dy * dy) as f32;
                let src = &g[(z * WIN + yy as usize) * PATCH..(z * WIN + yy as usize + 1) * PATCH];
                for (d, &s) in dst.iter_mut().zip(src) {
                    *d = d.min(s + add);
                }
            }
        }
    }
    // Pass 3, z: the central 30 slabs, then the TDF.
    let t = T as f32;
    let mut acc = [0f32; PATCH];
    for z in 0..PATCH {
        for y in 0..PATCH {
            acc.fill(CAP);
            for dz in -(T as isize)..=(T as isize) {
                let zz = (z + M) as isize + dz;
                let add = (dz * dz) as f32;
                let src = &h[(zz as usize * PATCH + y) * PATCH..(zz as usize * PATCH + y + 1) * PATCH];
                for (d, &s) in acc.iter_mut().zip(src) {
                    *d = d.min(s + add);
                }
            }
            let dst = &mut out[PATCH * (y + PATCH * z)..PATCH * (y + PATCH * z + 1)];
            for (o, &d2) in dst.iter_mut().zip(&acc) {
                *o = 1.0 - (d2.sqrt() / t).min(1.0);
            }
        }
    }
}

#[derive(Default)]
pub struct LineScratch {
    src: Vec<f32>,
    dst: Vec<f32>,
    v: Vec<usize>,
    z: Vec<f32>,
}

/// Squared Euclidean distance transform in place: `f` holds 0 at sites and
/// `FAR` elsewhere; afterwards each value is the squared distance (in
/// voxels²) to the nearest site. Three separable 1-D passes.
pub fn edt3(f: &mut [f32], dims: [usize; 3], s: &mut LineScratch) {
    let [nx, ny, nz] = dims;
    // x lines (contiguous)
    for z in 0..nz {
        for y in 0..ny {
            let base = nx * (y + ny * z);
            run_line(f, base, 1, nx, s);
        }
    }
    for z in 0..nz {
        for x in 0..nx {
            run_line(f, x + nx * ny * z, nx, ny, s);
        }
    }
    for y in 0..ny {
        for x in 0..nx {
            run_line(f, x + nx * y, nx * ny, nz, s);
        }
    }
}

fn run_line(f: &mut [f32], start: usize, stride: usize, n: usize, s: &mut LineScratch) {
    s.src.clear();
    s.src.extend((0..n).map(|i| f[start + i * stride]));
    if s.src.iter().all(|&v| v >= FAR) {
        return; // no site on this line yet: stays far
    }
    s.dst.resize(n, 0.0);
    dt1(&s.src, &mut s.dst, &mut s.v, &mut s.z);
    for i in 0..n {
        f[start + i * stride] = s.dst[i];
    }
}

/// Felzenszwalb–Huttenlocher 1-D: `d[q] = min_p (q − p)² + f[p]`, via the
/// lower envelope of parabolas.
fn dt1(f: &[f32], d: &mut [f32], v: &mut Vec<usize>, z: &mut Vec<f32>) {
    let n = f.len();
    v.clear();
    z.clear();
    v.resize(n, 0);
    z.resize(n + 1, 0.0);
    let mut k = 0usize;
    // Start from the first finite parabola (infinite ones never win).
    let first = match f.iter().position(|&x| x < FAR) {
        Some(i) => i,
        None => return,
    };
    v[0] = first;
    z[0] = f32::NEG_INFINITY;
    z[1] = f32::INFINITY;
    for q in first + 1..n {
        if f[q] >= FAR {
            continue;
        }
        let qf = q as f32;
        loop {
            let p = v[k] as f32;
            let s = ((f[q] + qf * qf) - (f[v[k]] + p * p)) / (2.0 * qf - 2.0 * p);
            if s <= z[k] && k > 0 {
                k -= 1;
                continue;
            }
            if s <= z[k] {
                // k == 0 and the new parabola dominates everywhere left of z[0] = −∞
                v[0] = q;
                z[1] = f32::INFINITY;
                break;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f32::INFINITY;
            break;
        }
    }
    k = 0;
    for (q, dq) in d.iter_mut().enumerate() {
        let qf = q as f32;
        while z[k + 1] < qf {
            k += 1;
        }
        let p = v[k] as f32;
        *dq = (qf - p) * (qf - p) + f[v[k]];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;

    /// Brute-force squared distances for comparison.
    fn brute(f: &[f32], dims: [usize; 3]) -> Vec<f32> {
        let [nx, ny, nz] = dims;
        let sites: Vec<[usize; 3]> =
            (0..nx * ny * nz).filter(|&i| f[i] == 0.0).map(|i| [i % nx, (i / nx) % ny, i / (nx * ny)]).collect();
        (0..nx * ny * nz)
            .map(|i| {
                let p = [i % nx, (i / nx) % ny, i / (nx * ny)];
                sites
                    .iter()
                    .map(|s| (0..3).map(|a| (p[a] as f32 - s[a] as f32).powi(2)).sum::<f32>())
                    .fold(FAR, f32::min)
            })
            .collect()
    }

    #[test]
    fn edt_is_exact() {
        let mut rng = Rng::new(3);
        let dims = [13, 9, 11];
        let n = dims.iter().product();
        let mut f: Vec<f32> = (0..n).map(|_| if rng.chance(0.02) { 0.0 } else { FAR }).collect();
        f[5] = 0.0;
        let want = brute(&f, dims);
        edt3(&mut f, dims, &mut LineScratch::default());
        for (a, b) in f.iter().zip(&want) {
            assert!((a - b).abs() < 1e-3, "{a} vs {b}");
        }
    }

    #[test]
    fn patch_equals_crop_of_dense_grid() {
        // Points on a sphere and a plane, 1 cm grid.
        let mut rng = Rng::new(4);
        let mut pts = Vec::new();
        for _ in 0..20000 {
            let v = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize() * 0.2;
            pts.push([v.x as f32, v.y as f32, v.z as f32]);
        }
        // A dense plane (every grid point covered).
        for i in 0..160 {
            for j in 0..160 {
                pts.push([-0.4 + 0.005 * i as f32, -0.4 + 0.005 * j as f32, -0.25]);
            }
        }
        let occ = Occupancy::from_points(&pts, 0.01);
        let dense = occ.dense_tdf();
        let [dx, dy, _] = occ.dims;
        let mut out = vec![0.0; PATCH_VOXELS];
        let mut s = PatchScratch::default();
        for c in [Vector3::new(0.2, 0.0, 0.0), Vector3::new(0.0, 0.1, -0.25), Vector3::new(-0.1, 0.1, 0.17)] {
            occ.patch(&c, &mut s, &mut out);
            let g = occ.grid_of(&c);
            let mut inside = 0;
            for z in 0..PATCH {
                for y in 0..PATCH {
                    for x in 0..PATCH {
                        let q = [g[0] - 15 + x as i64, g[1] - 15 + y as i64, g[2] - 15 + z as i64];
                        if let Some(i) = occ.linear(q) {
                            let want = dense[i];
                            let got = out[x + PATCH * (y + PATCH * z)];
                            assert!((want - got).abs() < 1e-5, "{q:?}: {got} vs {want}");
                            inside += 1;
                        }
                    }
                }
            }
            assert!(inside > 10000);
            let _ = (dx, dy);
        }
        // On the plane the TDF is 1; below it (away from the sphere) 0.6 at
        // two voxels and 0 beyond five.
        occ.patch(&Vector3::new(0.0, 0.0, -0.25), &mut s, &mut out);
        assert_eq!(out[15 + PATCH * (15 + PATCH * 15)], 1.0);
        assert_eq!(out[15 + PATCH * (15 + PATCH * 9)], 0.0);
        let v = out[15 + PATCH * (15 + PATCH * 13)];
        assert!((v - 0.6).abs() < 1e-5, "{v}");
    }

    #[test]
    fn rotated_patch_matches_the_rotated_geometry() {
        // A box corner: three dense planes.
        let mut pts = Vec::new();
        for i in 0..60 {
            for j in 0..60 {
                let (a, b) = (0.005 * i as f32, 0.005 * j as f32);
                pts.push([a, b, 0.0]);
                pts.push([a, 0.0, b]);
                pts.push([0.0, a, b]);
            }
        }
        let occ = Occupancy::from_points(&pts, 0.01);
        let c = Vector3::new(0.05, 0.05, 0.05);
        let mut s = PatchScratch::default();
        let (mut p0, mut p1) = (vec![0.0; PATCH_VOXELS], vec![0.0; PATCH_VOXELS]);
        occ.patch(&c, &mut s, &mut p0);
        occ.patch_rotated(&c, &nalgebra::Rotation3::identity(), &mut s, &mut p1);
        assert_eq!(p0, p1);
        // 90° about y maps grid points to grid points: patch voxel v holds
        // the value at R·v of the unrotated patch.
        let r = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        occ.patch_rotated(&c, &r, &mut s, &mut p1);
        let mut checked = 0;
        for z in 0..PATCH {
            for y in 0..PATCH {
                for x in 0..PATCH {
                    // Offsets from the centre voxel 15 (grid point c).
                    let v = Vector3::new(x as f64 - 15.0, y as f64 - 15.0, z as f64 - 15.0);
                    let w = r * v;
                    let q = [w.x.round() as i64 + 15, w.y.round() as i64 + 15, w.z.round() as i64 + 15];
                    if q.iter().all(|&k| (5..25).contains(&k)) && [x, y, z].iter().all(|&k| (5..25).contains(&k)) {
                        let want = p0[q[0] as usize + PATCH * (q[1] as usize + PATCH * q[2] as usize)];
                        assert!((p1[x + PATCH * (y + PATCH * z)] - want).abs() < 1e-5);
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 5000);
    }
}
