//! Raycasting the TSDF (Parker et al. 1998 / KinectFusion): march each pixel's
//! ray with steps proportional to the distance value, skipping unallocated
//! blocks, and refine the +→− zero crossing by trilinear interpolation.
//! Produces depth, world points, normals (from the vertex map) and colour —
//! the model for frame-to-model tracking and the source of PNG previews.

use super::{local_index, TsdfVolume, BLOCK, BLOCK_VOXELS};
use crate::geometry::{Intrinsics, Pose};
use nalgebra::Vector3;
use rayon::prelude::*;

/// Raycast images; invalid pixels have depth 0 and NaN points.
#[derive(Debug, Clone)]
pub struct RaycastMaps {
    pub width: usize,
    pub height: usize,
    /// Depth along the camera's optical axis.
    pub depth: Vec<f32>,
    pub points: Vec<Vector3<f32>>,
    pub normals: Vec<Vector3<f32>>,
    pub color: Vec<[u8; 3]>,
    /// Pixels whose surface point has colour (`color` is black elsewhere).
    pub has_color: Vec<bool>,
}

/// Voxel lookups with a one-block cache (rays stay in a block for several steps).
pub struct Sampler<'a> {
    vol: &'a TsdfVolume,
    inv_vs: f64,
    cached_key: [i32; 3],
    cached: Option<usize>,
}

impl<'a> Sampler<'a> {
    pub fn new(vol: &'a TsdfVolume) -> Self {
        Sampler { vol, inv_vs: 1.0 / vol.params.voxel_size_m, cached_key: [i32::MIN; 3], cached: None }
    }

    #[inline]
    fn block(&mut self, key: [i32; 3]) -> Option<usize> {
        if key != self.cached_key {
            self.cached_key = key;
            self.cached = self.vol.block_index(key);
        }
        self.cached
    }

    /// Voxel at integer coordinates, if its block exists.
    #[inline]
    pub fn voxel(&mut self, g: [i32; 3]) -> Option<super::Voxel> {
        let b = BLOCK as i32;
        let key = [g[0].div_euclid(b), g[1].div_euclid(b), g[2].div_euclid(b)];
        let bi = self.block(key)?;
        let l = local_index(g[0].rem_euclid(b) as usize, g[1].rem_euclid(b) as usize, g[2].rem_euclid(b) as usize);
        Some(self.vol.voxel_at(bi * BLOCK_VOXELS + l))
    }

    /// Is the block containing `p` allocated?
    #[inline]
    pub fn block_exists(&mut self, p: &Vector3<f64>) -> bool {
        let s = self.inv_vs / BLOCK as f64;
        self.block([(p.x * s).floor() as i32, (p.y * s).floor() as i32, (p.z * s).floor() as i32]).is_some()
    }

    /// Nearest voxel to a world point.
    #[inline]
    pub fn nearest(&mut self, p: &Vector3<f64>) -> Option<super::Voxel> {
        let g = [
            (p.x * self.inv_vs).round() as i32,
            (p.y * self.inv_vs).round() as i32,
            (p.z * self.inv_vs).round() as i32,
        ];
        self.voxel(g).filter(|v| v.weight > 0.0)
    }

    /// Colour at a world point: the trilinear blend of the surrounding voxels
    /// that hold colour (the nearest voxel's colour is blocky at a voxel's
    /// scale, and near depth edges it is often one that never took colour).
    /// `None` when no surrounding voxel has colour.
    pub fn color(&mut self, p: &Vector3<f64>) -> Option<[u8; 3]> {
        let q = p * self.inv_vs;
        let g0 = [q.x.floor() as i32, q.y.floor() as i32, q.z.floor() as i32];
        let f = [(q.x - g0[0] as f64) as f32, (q.y - g0[1] as f64) as f32, (q.z - g0[2] as f64) as f32];
        let (mut acc, mut wsum) = ([0f32; 3], 0f32);
        for c in 0..8 {
            let o = [c & 1, (c >> 1) & 1, (c >> 2) & 1];
            let Some(v) = self.voxel([g0[0] + o[0], g0[1] + o[1], g0[2] + o[2]]) else { continue };
            if v.weight <= 0.0 || v.color_weight == 0 {
                continue;
            }
            let w = (if o[0] == 1 { f[0] } else { 1.0 - f[0] })
                * (if o[1] == 1 { f[1] } else { 1.0 - f[1] })
                * (if o[2] == 1 { f[2] } else { 1.0 - f[2] });
            for (a, &c) in acc.iter_mut().zip(&v.color) {
                *a += w * c as f32;
            }
            wsum += w;
        }
        (wsum > 1e-6).then(|| acc.map(|a| (a / wsum).round().clamp(0.0, 255.0) as u8))
    }

    /// Trilinear TSDF at a world point (None if any corner is unobserved).
    pub fn trilinear(&mut self, p: &Vector3<f64>) -> Option<f32> {
        let q = p * self.inv_vs;
        let g0 = [q.x.floor() as i32, q.y.floor() as i32, q.z.floor() as i32];
        let f = [(q.x - g0[0] as f64) as f32, (q.y - g0[1] as f64) as f32, (q.z - g0[2] as f64) as f32];
        let mut acc = 0.0;
        for c in 0..8 {
            let o = [c & 1, (c >> 1) & 1, (c >> 2) & 1];
            let v = self.voxel([g0[0] + o[0], g0[1] + o[1], g0[2] + o[2]])?;
            if v.weight <= 0.0 {
                return None;
            }
            let w = (if o[0] == 1 { f[0] } else { 1.0 - f[0] })
                * (if o[1] == 1 { f[1] } else { 1.0 - f[1] })
                * (if o[2] == 1 { f[2] } else { 1.0 - f[2] });
            acc += w * v.tsdf;
        }
        Some(acc)
    }
}

/// Cast one ray from `o` along unit `dir` between `t0` and `t1`; returns the
/// distance to the first +→− crossing.
#[allow(clippy::too_many_arguments)]
fn cast(
    s: &mut Sampler,
    o: &Vector3<f64>,
    dir: &Vector3<f64>,
    t0: f64,
    t1: f64,
    vs: f64,
    trunc: f64,
    through_back: bool,
) -> Option<f64> {
    let block = vs * BLOCK as f64;
    let mut t = t0;
    let mut prev: Option<(f64, f32)> = None;
    while t < t1 {
        let p = o + dir * t;
        if !s.block_exists(&p) {
            prev = None;
            t += 0.5 * block;
            continue;
        }
        let Some(v) = s.nearest(&p) else {
            // An unobserved voxel inside an allocated block (a hole in
            // speckled depth): keep the last observation, so a +, hole, −
            // sequence still counts as the surface instead of letting the
            // ray run on into whatever lies behind it.
            if prev.is_some_and(|(pt, _)| t - pt > 2.0 * trunc) {
                prev = None;
            }
            t += vs;
            continue;
        };
        if prev.is_none() && v.tsdf < 0.0 && !through_back {
            return None; // entered the back of a surface band: nothing seen from here
        }
        if let Some((pt, pv)) = prev {
            if pv > 0.0 && v.tsdf <= 0.0 {
                // Refine with trilinear values where available.
                let f0 = s.trilinear(&(o + dir * pt)).unwrap_or(pv);
                let f1 = s.trilinear(&p).unwrap_or(v.tsdf);
                let hit = if f0 > 0.0 && f1 <= 0.0 && f0 - f1 > 1e-6 {
                    pt + (t - pt) * (f0 / (f0 - f1)) as f64
                } else {
                    pt + (t - pt) * (pv / (pv - v.tsdf)) as f64
                };
                return Some(hit);
            }
            if pv < 0.0 && v.tsdf > 0.0 && !through_back {
                return None; // leaving a surface from behind: we started inside
            }
        }
        prev = Some((t, v.tsdf));
        t += (v.tsdf.abs() as f64 * trunc * 0.8).max(vs);
    }
    None
}

/// Raycast the volume from `world_from_camera` for depths in [near, far].
/// `hint` (a depth image from a nearby pose) starts each ray just before the
/// hinted surface, which makes tracking raycasts several times cheaper.
/// `through_back` looks through back faces (cut-away previews of rooms seen
/// from outside).
pub fn raycast(
    vol: &TsdfVolume,
    k: &Intrinsics,
    world_from_camera: &Pose,
    near: f64,
    far: f64,
    hint: Option<&[f32]>,
    through_back: bool,
) -> RaycastMaps {
    raycast_rays(vol, k, world_from_camera, near, far, hint, through_back, true)
}

/// [`raycast`] only around the surface of `depth` (a depth image at `k`,
/// e.g. the measured frame the model is raycast for): pixels without depth,
/// and pixels whose model surface is not within two truncations of it, stay
/// empty instead of marching the whole volume. For projective ICP of that
/// frame those pixels find no correspondence anyway.
pub fn raycast_near_depth(
    vol: &TsdfVolume,
    k: &Intrinsics,
    world_from_camera: &Pose,
    near: f64,
    far: f64,
    depth: &[f32],
) -> RaycastMaps {
    raycast_rays(vol, k, world_from_camera, near, far, Some(depth), false, false)
}

#[allow(clippy::too_many_arguments)]
fn raycast_rays(
    vol: &TsdfVolume,
    k: &Intrinsics,
    world_from_camera: &Pose,
    near: f64,
    far: f64,
    hint: Option<&[f32]>,
    through_back: bool,
    march_unhinted: bool,
) -> RaycastMaps {
    let (w, h) = (k.width as usize, k.height as usize);
    let vs = vol.params.voxel_size_m;
    let trunc = vol.params.truncation_m;
    let o = world_from_camera.translation.vector;
    let rot = world_from_camera.rotation;
    let bbox = volume_bounds(vol);
    #[allow(clippy::type_complexity)]
    let rows: Vec<(Vec<f32>, Vec<Vector3<f32>>, Vec<[u8; 3]>, Vec<bool>)> = (0..h)
        .into_par_iter()
        .map(|v| {
            let mut s = Sampler::new(vol);
            let mut depth = vec![0f32; w];
            let mut pts = vec![Vector3::repeat(f32::NAN); w];
            let mut col = vec![[0u8; 3]; w];
            let mut has = vec![false; w];
            for u in 0..w {
                let rc = Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
                let len = rc.norm();
                let dir = rot * (rc / len);
                let mut found = None;
                if let Some(hd) = hint.map(|hh| hh[v * w + u]).filter(|&d| d > 0.0) {
                    let th = hd as f64 * len;
                    found = cast(
                        &mut s,
                        &o,
                        &dir,
                        (th - 2.0 * trunc).max(near * len),
                        (th + 2.0 * trunc).min(far * len),
                        vs,
                        trunc,
                        through_back,
                    );
                }
                if found.is_none() && march_unhinted {
                    // Clip the march to the allocated volume's bounding box.
                    if let Some((t0, t1)) = bbox.and_then(|b| clip_to_box(&o, &dir, &b, near * len, far * len)) {
                        found = cast(&mut s, &o, &dir, t0, t1, vs, trunc, through_back);
                    }
                }
                if let Some(t) = found {
                    let p = o + dir * t;
                    depth[u] = (t / len) as f32;
                    pts[u] = p.cast::<f32>();
                    if let Some(c) = s.color(&p) {
                        col[u] = c;
                        has[u] = true;
                    }
                }
            }
            (depth, pts, col, has)
        })
        .collect();
    let mut maps = RaycastMaps {
        width: w,
        height: h,
        depth: Vec::with_capacity(w * h),
        points: Vec::with_capacity(w * h),
        normals: Vec::new(),
        color: Vec::with_capacity(w * h),
        has_color: Vec::with_capacity(w * h),
    };
    for (d, p, c, hc) in rows {
        maps.depth.extend(d);
        maps.points.extend(p);
        maps.color.extend(c);
        maps.has_color.extend(hc);
    }
    // Normals from the vertex map; where a neighbour is missing (holes in
    // speckled real depth), from the TSDF gradient around the hit. (The
    // gradient everywhere was worse: at voxel resolution it rounds corners,
    // and tracking drifted on synthetic rooms, 13 cm over test-01 frames 350–399.)
    let vm = vertex_map_normals(&maps.points, w, h, &o.cast::<f32>(), 1);
    let eye = o.cast::<f32>();
    maps.normals = maps
        .points
        .par_iter()
        .zip(vm.par_iter())
        .map(|(p, vn)| {
            if p.x.is_nan() || !vn.x.is_nan() {
                return *vn;
            }
            let mut s = Sampler::new(vol);
            match gradient(&mut s, &p.cast::<f64>()) {
                Some(g) => {
                    let n = g.cast::<f32>();
                    if n.dot(&(eye - p)) < 0.0 {
                        -n
                    } else {
                        n
                    }
                }
                None => *vn,
            }
        })
        .collect();
    maps
}

/// World-space box around every allocated block.
fn volume_bounds(vol: &TsdfVolume) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let mut it = vol.meta.iter();
    let first = it.next()?.key;
    let (mut lo, mut hi) = (first, first);
    for m in it {
        for a in 0..3 {
            lo[a] = lo[a].min(m.key[a]);
            hi[a] = hi[a].max(m.key[a]);
        }
    }
    let bs = vol.block_size_m();
    let f = |k: [i32; 3], d: i32| Vector3::new((k[0] + d) as f64 * bs, (k[1] + d) as f64 * bs, (k[2] + d) as f64 * bs);
    Some((f(lo, -1), f(hi, 2)))
}

/// The part of [t0, t1] along the ray inside the box (slab test).
fn clip_to_box(
    o: &Vector3<f64>,
    dir: &Vector3<f64>,
    b: &(Vector3<f64>, Vector3<f64>),
    t0: f64,
    t1: f64,
) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (t0, t1);
    for a in 0..3 {
        if dir[a].abs() < 1e-12 {
            if o[a] < b.0[a] || o[a] > b.1[a] {
                return None;
            }
            continue;
        }
        let (ta, tb) = ((b.0[a] - o[a]) / dir[a], (b.1[a] - o[a]) / dir[a]);
        lo = lo.max(ta.min(tb));
        hi = hi.min(ta.max(tb));
    }
    (lo < hi).then_some((lo, hi))
}

/// Unit TSDF gradient at the voxel nearest `p` (None if a neighbour is unobserved).
fn gradient(s: &mut Sampler, p: &Vector3<f64>) -> Option<Vector3<f64>> {
    let q = p * s.inv_vs;
    let g = [q.x.round() as i32, q.y.round() as i32, q.z.round() as i32];
    let mut d = [0f64; 3];
    for (a, da) in d.iter_mut().enumerate() {
        let mut lo = g;
        let mut hi = g;
        lo[a] -= 1;
        hi[a] += 1;
        let (vl, vh) = (s.voxel(lo)?, s.voxel(hi)?);
        if vl.weight <= 0.0 || vh.weight <= 0.0 {
            return None;
        }
        *da = (vh.tsdf - vl.tsdf) as f64;
    }
    let n = Vector3::new(d[0], d[1], d[2]);
    let len = n.norm();
    (len > 1e-6).then(|| n / len)
}

/// Normals of a vertex map by central differences over ±`step` pixels,
/// facing the viewer at `eye` (NaN where a neighbour is missing).
pub fn vertex_map_normals(
    points: &[Vector3<f32>],
    w: usize,
    h: usize,
    eye: &Vector3<f32>,
    step: usize,
) -> Vec<Vector3<f32>> {
    let nan = Vector3::repeat(f32::NAN);
    let s = step.max(1);
    (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (u, v) = (i % w, i / w);
            if u < s || v < s || u + s >= w || v + s >= h || points[i].x.is_nan() {
                return nan;
            }
            let (l, r, t, b) = (points[i - s], points[i + s], points[i - s * w], points[i + s * w]);
            if l.x.is_nan() || r.x.is_nan() || t.x.is_nan() || b.x.is_nan() {
                return nan;
            }
            let n = (r - l).cross(&(b - t));
            let len = n.norm();
            if len < 1e-12 {
                return nan;
            }
            let n = n / len;
            if n.dot(&(eye - points[i])) < 0.0 {
                -n
            } else {
                n
            }
        })
        .collect()
}

/// Cheap Lambert shading of raycast normals for previews.
pub fn shade_normals(maps: &RaycastMaps, light_dir: &Vector3<f32>) -> Vec<u8> {
    let mut out = vec![255u8; 3 * maps.width * maps.height];
    for (i, n) in maps.normals.iter().enumerate() {
        if n.x.is_nan() {
            if maps.depth[i] > 0.0 {
                out[3 * i..3 * i + 3].copy_from_slice(&[150, 150, 150]);
            }
            continue;
        }
        let l = (0.25 + 0.75 * n.dot(light_dir).abs()).min(1.0);
        let c = maps.color[i];
        let base = if c == [0, 0, 0] { [200.0, 200.0, 200.0] } else { [c[0] as f32, c[1] as f32, c[2] as f32] };
        for k in 0..3 {
            out[3 * i + k] = (base[k] * l).min(255.0) as u8;
        }
    }
    out
}
