//! Sparse voxel-block TSDF (Nießner et al. 2013's voxel hashing; the update
//! rule is 3DMatch's `fuseSceneFragments`): hashed 8³ blocks allocated only
//! around observed surfaces inside the camera frustum, the along-ray signed
//! distance `diff = (d − z)·sqrt(1 + (x/z)² + (y/z)²)`, skip when
//! `diff ≤ −trunc`, `tsdf = min(1, diff/trunc)`, a running average with
//! weight +1 up to a cap, RGB colour, nearest-pixel projection. Voxel `g`
//! (integer grid coordinates) sits at `g · voxel_size` in the world.
//! Integration is parallel over blocks (rayon); a memory budget turns
//! unbounded growth into a clear error.

pub mod chunks;
pub mod marching_cubes;
pub mod points;
pub mod raycast;

use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Pose};
use crate::util::hash::{pack, unpack, KeyMap};
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

pub const BLOCK: usize = 8;
pub const BLOCK_VOXELS: usize = BLOCK * BLOCK * BLOCK;

#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct Voxel {
    /// Normalised signed distance in [−1, 1] (positive in front of the surface).
    pub tsdf: f32,
    /// 0 = never observed.
    pub weight: f32,
    pub color: [u8; 3],
    /// Observations averaged into `color` (saturates at 255).
    pub color_weight: u8,
}

impl Default for Voxel {
    fn default() -> Self {
        Voxel { tsdf: 1.0, weight: 0.0, color: [0; 3], color_weight: 0 }
    }
}

/// Volume parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TsdfParams {
    pub voxel_size_m: f64,
    pub truncation_m: f64,
    pub max_weight: f32,
    /// Depth outside this range is ignored.
    pub depth_min_m: f32,
    pub depth_max_m: f32,
    /// Memory budget for voxels (bytes).
    pub memory_budget_bytes: usize,
}

impl TsdfParams {
    pub fn from_config(t: &crate::config::pipeline::TsdfConfig, i: &crate::config::pipeline::IngestConfig) -> Self {
        TsdfParams {
            voxel_size_m: t.voxel_size_m,
            truncation_m: t.truncation_m,
            max_weight: t.max_weight as f32,
            depth_min_m: i.depth_min_m as f32,
            depth_max_m: i.depth_max_m as f32,
            memory_budget_bytes: t.memory_budget_mb * 1024 * 1024,
        }
    }
}

/// Memory left to the rest of the process when the room, not the budget, bounds a volume.
const RESERVE_BYTES: usize = 48 << 20;

/// Storage of one voxel: TSDF, weight and colour (the per-block metadata
/// and map entry add under 0.1 byte per voxel).
const BYTES_PER_VOXEL: usize = 12;

/// Per-block bookkeeping.
#[derive(Debug, Clone, Copy)]
pub struct BlockMeta {
    pub key: [i32; 3],
    /// The last integration that touched the block.
    pub stamp: u32,
}

pub struct TsdfVolume {
    pub params: TsdfParams,
    map: KeyMap<u32>,
    pub meta: Vec<BlockMeta>,
    /// Voxel fields as separate arrays (so the update loop vectorises),
    /// `BLOCK_VOXELS` per block, block `b` at `b * BLOCK_VOXELS`, x fastest.
    pub tsdf: Vec<f32>,
    pub weight: Vec<f32>,
    /// RGB and the colour count.
    pub color: Vec<[u8; 4]>,
    frames: u32,
    /// Bytes the volume may take: the configured budget, or less when the
    /// machine has less free (see `util::memory`).
    limit_bytes: usize,
    /// What bounds the volume when it is not the budget: the machine's free
    /// memory or a cgroup's limit (see `util::memory`).
    machine_limit: Option<crate::util::memory::Room>,
    /// What the machine had free when the volume was made (usize::MAX when
    /// unknown): the bound on transient peaks while storage grows.
    machine_bytes: usize,
}

/// What one integration did.
#[derive(Debug, Clone, Copy, Default)]
pub struct IntegrateStats {
    pub new_blocks: usize,
    pub touched_blocks: usize,
}

#[inline]
pub fn local_index(x: usize, y: usize, z: usize) -> usize {
    x + BLOCK * (y + BLOCK * z)
}

impl TsdfVolume {
    pub fn new(params: TsdfParams) -> Self {
        let room = crate::util::memory::room();
        // A tenth, and RESERVE_BYTES, stay for the rest of the process (its
        // code, frames and buffers count against a cgroup limit too).
        let free = room.as_ref().map(|r| (r.bytes / 10 * 9).saturating_sub(RESERVE_BYTES));
        let machine_limit = room.filter(|_| free.is_some_and(|f| f < params.memory_budget_bytes));
        TsdfVolume {
            limit_bytes: free.map_or(params.memory_budget_bytes, |f| f.min(params.memory_budget_bytes)),
            machine_limit,
            machine_bytes: free.unwrap_or(usize::MAX),
            params,
            map: KeyMap::default(),
            meta: Vec::new(),
            tsdf: Vec::new(),
            weight: Vec::new(),
            color: Vec::new(),
            frames: 0,
        }
    }

    pub fn block_count(&self) -> usize {
        self.meta.len()
    }

    pub fn memory_bytes(&self) -> usize {
        self.tsdf.capacity() * 4
            + self.weight.capacity() * 4
            + self.color.capacity() * 4
            + self.meta.capacity() * std::mem::size_of::<BlockMeta>()
            + self.map.capacity() * 16
    }

    /// The error for a volume (or its mesh) that needs more than the limit.
    pub fn over_budget(&self, what: &str, need_bytes: usize) -> Error {
        use crate::util::memory::mib;
        let why = match &self.machine_limit {
            Some(room) => room.describe(self.limit_bytes),
            None => format!("tsdf.memory_budget_mb = {} MiB", mib(self.limit_bytes)),
        };
        Error::Usage(format!(
            "{what} needs more than {why} (about {} MiB for {} blocks of {}³ voxels at {} m): {}use larger voxels (tsdf.voxel_size_m) or fewer frames",
            mib(need_bytes),
            self.meta.len(),
            BLOCK,
            self.params.voxel_size_m,
            match &self.machine_limit {
                Some(crate::util::memory::Room { limit: crate::util::memory::Limit::Cgroup { .. }, .. }) =>
                    "a job with more memory, ",
                Some(_) => "free memory, ",
                None => "raise tsdf.memory_budget_mb, ",
            }
        ))
    }

    /// Bytes the volume may take in all (see `over_budget`).
    pub fn limit_bytes(&self) -> usize {
        self.limit_bytes
    }

    pub fn block_size_m(&self) -> f64 {
        self.params.voxel_size_m * BLOCK as f64
    }

    /// Index of block `key`, if allocated.
    #[inline]
    pub fn block_index(&self, key: [i32; 3]) -> Option<usize> {
        self.map.get(&pack(key)).map(|&i| i as usize)
    }

    /// The voxel at flat index `idx` (block · BLOCK_VOXELS + local).
    #[inline]
    pub fn voxel_at(&self, idx: usize) -> Voxel {
        let c = self.color[idx];
        Voxel { tsdf: self.tsdf[idx], weight: self.weight[idx], color: [c[0], c[1], c[2]], color_weight: c[3] }
    }

    /// The voxel at integer grid coordinates `g`, if its block exists.
    #[inline]
    pub fn voxel(&self, g: [i32; 3]) -> Option<Voxel> {
        let key = [g[0].div_euclid(BLOCK as i32), g[1].div_euclid(BLOCK as i32), g[2].div_euclid(BLOCK as i32)];
        let b = self.block_index(key)?;
        let l = local_index(
            g[0].rem_euclid(BLOCK as i32) as usize,
            g[1].rem_euclid(BLOCK as i32) as usize,
            g[2].rem_euclid(BLOCK as i32) as usize,
        );
        Some(self.voxel_at(b * BLOCK_VOXELS + l))
    }

    /// Allocate `key` (or find it). Fails when the memory budget would be
    /// exceeded; storage grows by half its size at a time (never past the
    /// limit), so what is counted is what is allocated.
    fn allocate(&mut self, key: [i32; 3]) -> Result<usize> {
        let packed = pack(key);
        if let Some(&i) = self.map.get(&packed) {
            return Ok(i as usize);
        }
        let need = self.tsdf.len() + BLOCK_VOXELS;
        if need > self.tsdf.capacity() {
            let limit_voxels = self.limit_bytes / BYTES_PER_VOXEL;
            let grown = (self.tsdf.capacity() * 3 / 2).max(BLOCK_VOXELS * 64).min(limit_voxels).max(need);
            // While the arrays move, old and new are both allocated.
            let moving = (self.tsdf.capacity() + grown) * BYTES_PER_VOXEL + self.map.capacity() * 32;
            if grown * BYTES_PER_VOXEL > self.limit_bytes || moving > self.machine_bytes {
                let bytes = if moving > self.machine_bytes { moving } else { need * BYTES_PER_VOXEL };
                return Err(self.over_budget("the TSDF", bytes));
            }
            let more = grown - self.tsdf.len();
            self.tsdf.reserve_exact(more);
            self.weight.reserve_exact(more);
            self.color.reserve_exact(more);
            self.meta.reserve_exact(grown / BLOCK_VOXELS - self.meta.len());
        }
        let i = self.meta.len();
        self.meta.push(BlockMeta { key, stamp: 0 });
        self.tsdf.resize(self.tsdf.len() + BLOCK_VOXELS, 1.0);
        self.weight.resize(self.weight.len() + BLOCK_VOXELS, 0.0);
        self.color.resize(self.color.len() + BLOCK_VOXELS, [0; 4]);
        self.map.insert(packed, i as u32);
        Ok(i)
    }

    /// Block keys within the truncation band of every valid pixel
    /// (sampled every `stride` pixels), deduplicated.
    pub fn touched_keys(&self, depth: &[f32], k: &Intrinsics, world_from_camera: &Pose) -> Vec<u64> {
        let (w, h) = (k.width as usize, k.height as usize);
        let p = &self.params;
        let block = self.block_size_m();
        let inv_block = 1.0 / block;
        let trunc = p.truncation_m;
        let steps = ((2.0 * trunc) / (0.5 * block)).ceil().max(1.0) as usize;
        // Pixel spacing at the far limit stays below half a block.
        // Pixel spacing at the frame's far depth (99th percentile of a
        // sample) stays below half a block, so no block in the band is missed.
        let far = depth_quantile(depth, 0.99, p.depth_min_m, p.depth_max_m).unwrap_or(p.depth_max_m) as f64;
        let stride = ((0.5 * block * k.fx / far).floor() as usize).clamp(1, 8);
        let rows: Vec<usize> = (0..h).step_by(stride).collect();
        // World point of pixel (u, v) at depth z is z·(a_u + b_v) + t with
        // a_u = R·e_x·(u − cx)/fx and b_v = R·e_y·(v − cy)/fy + R·e_z, so each
        // sample costs three multiply-adds. Sampling z over d ± trunc covers
        // the along-ray band d ± trunc (and a little more off-axis).
        let r = world_from_camera.rotation.to_rotation_matrix();
        let (c0, c1, c2) =
            (r.matrix().column(0).into_owned(), r.matrix().column(1).into_owned(), r.matrix().column(2).into_owned());
        let cols: Vec<Vector3<f32>> =
            (0..w).map(|u| (c0 * ((u as f64 - k.cx) / k.fx) * inv_block).cast::<f32>()).collect();
        let t = (world_from_camera.translation.vector * inv_block).cast::<f32>();
        let trunc_f = trunc as f32;
        let mut keys: Vec<u64> = rows
            .par_iter()
            .fold(Vec::new, |mut acc, &v| {
                let mut recent = [u64::MAX; 8];
                let mut slot = 0;
                let bv = ((c1 * ((v as f64 - k.cy) / k.fy) + c2) * inv_block).cast::<f32>();
                for u in (0..w).step_by(stride) {
                    let d = depth[v * w + u];
                    if !(d >= p.depth_min_m && d <= p.depth_max_m) {
                        continue;
                    }
                    let ray = cols[u] + bv;
                    for s in 0..=steps {
                        let z = d - trunc_f + 2.0 * trunc_f * s as f32 / steps as f32;
                        let q = ray * z + t;
                        let key = [fast_floor(q.x as f64), fast_floor(q.y as f64), fast_floor(q.z as f64)];
                        let kk = pack(key);
                        if !recent.contains(&kk) {
                            recent[slot] = kk;
                            slot = (slot + 1) % recent.len();
                            acc.push(kk);
                        }
                    }
                }
                acc
            })
            .reduce(Vec::new, |mut a, mut b| {
                a.append(&mut b);
                a
            });
        if keys.len() > 200_000 {
            keys.par_sort_unstable();
        } else {
            keys.sort_unstable();
        }
        keys.dedup();
        keys
    }

    /// Fuse one depth frame (metres, 0 = invalid) with optional RGB8 colour.
    pub fn integrate(
        &mut self,
        depth: &[f32],
        color: &[u8],
        k: &Intrinsics,
        world_from_camera: &Pose,
    ) -> Result<IntegrateStats> {
        self.integrate_within(depth, color, k, world_from_camera, |_| true)
    }

    /// [`TsdfVolume::integrate`] into the blocks whose key `keep` accepts
    /// only (a chunk of space): every voxel of them ends as it would in a
    /// volume fusing the frame everywhere.
    pub fn integrate_within(
        &mut self,
        depth: &[f32],
        color: &[u8],
        k: &Intrinsics,
        world_from_camera: &Pose,
        keep: impl Fn([i32; 3]) -> bool,
    ) -> Result<IntegrateStats> {
        assert_eq!(depth.len(), (k.width * k.height) as usize, "depth size");
        assert!(color.is_empty() || color.len() == 3 * depth.len(), "colour size");
        self.frames += 1;
        let stamp = self.frames;
        let t0 = std::time::Instant::now();
        let mut keys = self.touched_keys(depth, k, world_from_camera);
        keys.retain(|&kk| keep(unpack(kk)));
        let t1 = std::time::Instant::now();
        let before = self.meta.len();
        for &kk in &keys {
            let b = self.allocate(unpack(kk))?;
            self.meta[b].stamp = stamp;
        }
        let stats = IntegrateStats { new_blocks: self.meta.len() - before, touched_blocks: keys.len() };
        let t2 = std::time::Instant::now();
        let camera_from_world = world_from_camera.inverse();
        let rot = camera_from_world.rotation.to_rotation_matrix();
        let vs = self.params.voxel_size_m;
        let (dx, dy, dz) =
            (rot * Vector3::new(vs, 0.0, 0.0), rot * Vector3::new(0.0, vs, 0.0), rot * Vector3::new(0.0, 0.0, vs));
        let params = self.params;
        let (w, h) = (k.width as i64, k.height as i64);
        let kk = *k;
        let meta = &self.meta;
        // Collect the touched blocks first (a cheap sequential pass), so the
        // parallel split is over touched blocks only and balanced: new blocks
        // sit together at the end of the arrays.
        let work: Vec<(BlockMut, &BlockMeta)> = self
            .tsdf
            .chunks_mut(BLOCK_VOXELS)
            .zip(self.weight.chunks_mut(BLOCK_VOXELS))
            .zip(self.color.chunks_mut(BLOCK_VOXELS))
            .zip(meta.iter())
            .filter(|(_, m)| m.stamp == stamp)
            .map(|(((ts, ws), cs), m)| (BlockMut { tsdf: ts, weight: ws, color: cs }, m))
            .collect();
        work.into_par_iter().for_each(|(mut block, m)| {
            let origin = Vector3::new(m.key[0] as f64, m.key[1] as f64, m.key[2] as f64) * (BLOCK as f64 * vs);
            let base = camera_from_world * Point3::from(origin);
            integrate_block(&mut block, base.coords, dx, dy, dz, depth, color, &kk, w, h, &params);
        });
        if crate::util::profiling() {
            eprintln!(
                "integrate: keys {:.2} ms, allocate {:.2} ms, voxels {:.2} ms",
                (t1 - t0).as_secs_f64() * 1e3,
                (t2 - t1).as_secs_f64() * 1e3,
                t2.elapsed().as_secs_f64() * 1e3
            );
        }
        Ok(stats)
    }

    /// Fill blocks covering `[lo, hi]` from a signed distance function (tests,
    /// analytic shapes): tsdf = clamp(sdf/trunc, −1, 1), weight 1.
    pub fn fill_from_sdf(
        &mut self,
        lo: Vector3<f64>,
        hi: Vector3<f64>,
        sdf: impl Fn(&Vector3<f64>) -> f64 + Sync,
    ) -> Result<()> {
        let bs = self.block_size_m();
        let k0 = (lo / bs).map(|v| v.floor() as i32);
        let k1 = (hi / bs).map(|v| v.floor() as i32);
        for z in k0.z..=k1.z {
            for y in k0.y..=k1.y {
                for x in k0.x..=k1.x {
                    self.allocate([x, y, z])?;
                }
            }
        }
        let vs = self.params.voxel_size_m;
        let trunc = self.params.truncation_m;
        let meta = &self.meta;
        self.tsdf
            .par_chunks_mut(BLOCK_VOXELS)
            .zip(self.weight.par_chunks_mut(BLOCK_VOXELS))
            .zip(self.color.par_chunks_mut(BLOCK_VOXELS))
            .zip(meta.par_iter())
            .for_each(|(((ts, ws), cs), m)| {
                for z in 0..BLOCK {
                    for y in 0..BLOCK {
                        for x in 0..BLOCK {
                            let g = Vector3::new(
                                (m.key[0] * 8 + x as i32) as f64,
                                (m.key[1] * 8 + y as i32) as f64,
                                (m.key[2] * 8 + z as i32) as f64,
                            );
                            let d = sdf(&(g * vs));
                            let li = local_index(x, y, z);
                            ts[li] = (d / trunc).clamp(-1.0, 1.0) as f32;
                            ws[li] = 1.0;
                            cs[li] = [200, 200, 200, 1];
                        }
                    }
                }
            });
        Ok(())
    }

    pub fn frames_integrated(&self) -> u32 {
        self.frames
    }
}

/// Quantile `q` of valid depth, from about 2 000 evenly spread pixels.
fn depth_quantile(depth: &[f32], q: f64, lo: f32, hi: f32) -> Option<f32> {
    let step = (depth.len() / 2000).max(1);
    let mut v: Vec<f32> = depth.iter().step_by(step).copied().filter(|&d| d >= lo && d <= hi).collect();
    if v.is_empty() {
        return None;
    }
    let k = ((v.len() - 1) as f64 * q) as usize;
    v.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
    Some(v[k])
}

/// One block's voxel arrays, borrowed for an update.
pub struct BlockMut<'a> {
    pub tsdf: &'a mut [f32],
    pub weight: &'a mut [f32],
    pub color: &'a mut [[u8; 4]],
}

/// 65536 / (n + 1) for colour counts n = 0..=255.
const COLOR_RECIP: [i32; 256] = {
    let mut t = [0i32; 256];
    let mut n = 0;
    while n < 256 {
        t[n] = 65536 / (n as i32 + 1);
        n += 1;
    }
    t
};

/// floor() without a libm call on baseline x86-64.
#[inline]
pub fn fast_floor(x: f64) -> i32 {
    let t = x as i32;
    if (t as f64) > x {
        t - 1
    } else {
        t
    }
}

/// Local voxel coordinates of the flat block index (x fastest), as floats.
const LOCAL_XYZ: [[f32; BLOCK_VOXELS]; 3] = {
    let mut t = [[0f32; BLOCK_VOXELS]; 3];
    let mut i = 0;
    while i < BLOCK_VOXELS {
        t[0][i] = (i % BLOCK) as f32;
        t[1][i] = ((i / BLOCK) % BLOCK) as f32;
        t[2][i] = (i / (BLOCK * BLOCK)) as f32;
        i += 1;
    }
    t
};

/// Update one block. Every pass is a flat loop over the block's 512 voxels
/// with no branches, so LLVM's loop vectoriser turns each into 8-lane AVX2
/// code (projection, inside test, depth gather, tsdf/weight update);
/// mispredicted branches at the band's edges would cost more than the
/// arithmetic. Only the colour update, which touches a minority of voxels,
/// branches.
#[allow(clippy::too_many_arguments)]
#[inline]
fn integrate_block(
    vox: &mut BlockMut,
    base: Vector3<f64>,
    dx: Vector3<f64>,
    dy: Vector3<f64>,
    dz: Vector3<f64>,
    depth: &[f32],
    color: &[u8],
    k: &Intrinsics,
    w: i64,
    h: i64,
    p: &TsdfParams,
) {
    let trunc = p.truncation_m as f32;
    let inv_trunc = 1.0 / trunc;
    let (fx, fy, cx, cy) = (k.fx as f32, k.fy as f32, k.cx as f32 + 0.5, k.cy as f32 + 0.5);
    let (dx, dy, dz) = (dx.cast::<f32>(), dy.cast::<f32>(), dz.cast::<f32>());
    let base = base.cast::<f32>();
    let (wi, wf, hf) = (w as i32, w as f32, h as f32);
    assert_eq!(depth.len(), (w * h) as usize);
    let (lx, ly, lz) = (&LOCAL_XYZ[0], &LOCAL_XYZ[1], &LOCAL_XYZ[2]);
    let mut pix = [0i32; BLOCK_VOXELS];
    let mut zs = [0f32; BLOCK_VOXELS];
    let mut ray = [0f32; BLOCK_VOXELS];
    // Pass 1: camera coordinates, pixel index (−1 outside the image), depth
    // along the axis and the along-ray factor. The inside test runs on
    // floats, so the casts only see in-range values.
    for i in 0..BLOCK_VOXELS {
        let (x, y, z) = (lx[i], ly[i], lz[i]);
        let px = base.x + dx.x * x + dy.x * y + dz.x * z;
        let py = base.y + dx.y * x + dy.y * y + dz.y * z;
        let pz = base.z + dx.z * x + dy.z * y + dz.z * z;
        let iz = 1.0 / pz;
        let (xz, yz) = (px * iz, py * iz);
        let uf = fx * xz + cx;
        let vf = fy * yz + cy;
        let inside = (pz > 1e-4) & (uf >= 0.0) & (vf >= 0.0) & (uf < wf) & (vf < hf);
        let (uc, vc) = if inside { (uf, vf) } else { (0.0, 0.0) };
        let idx = (vc as i32) * wi + (uc as i32);
        pix[i] = if inside { idx } else { -1 };
        zs[i] = pz;
        ray[i] = (1.0 + xz * xz + yz * yz).sqrt();
    }
    // Pass 2: gather depth (0 outside the image).
    let mut dd = [0f32; BLOCK_VOXELS];
    for i in 0..BLOCK_VOXELS {
        // SAFETY: pix[i] is −1 or vi·w + ui with 0 ≤ ui < w and 0 ≤ vi < h,
        // so max(0) lies in 0..w·h = depth.len() (asserted above).
        let d = unsafe { *depth.get_unchecked(pix[i].max(0) as usize) };
        dd[i] = if pix[i] >= 0 { d } else { 0.0 };
    }
    // Pass 3: the along-ray update; `near` marks voxels inside the band
    // (these also take colour).
    let mut near = [false; BLOCK_VOXELS];
    let (ts, ws) = (&mut vox.tsdf[..BLOCK_VOXELS], &mut vox.weight[..BLOCK_VOXELS]);
    let (dmin, dmax, wmax) = (p.depth_min_m, p.depth_max_m, p.max_weight);
    for i in 0..BLOCK_VOXELS {
        let d = dd[i];
        let diff = (d - zs[i]) * ray[i];
        let update = (d > 0.0) & (d >= dmin) & (d <= dmax) & (diff > -trunc);
        let t = (diff * inv_trunc).min(1.0);
        let nw = ws[i] + 1.0;
        let new_tsdf = ts[i] + (t - ts[i]) / nw;
        ts[i] = if update { new_tsdf } else { ts[i] };
        ws[i] = if update { nw.min(wmax) } else { ws[i] };
        near[i] = update & (diff < trunc);
    }
    if color.is_empty() {
        return;
    }
    let cs = &mut vox.color[..BLOCK_VOXELS];
    for i in 0..BLOCK_VOXELS {
        if near[i] {
            // Integer running mean in 16.16 fixed point; colour has its own
            // count so free-space updates never darken it.
            let pi = pix[i] as usize;
            let c = &color[3 * pi..3 * pi + 3];
            let r = COLOR_RECIP[cs[i][3] as usize];
            for ch in 0..3 {
                let old = cs[i][ch] as i32;
                cs[i][ch] = (old + (((c[ch] as i32 - old) * r + 32768) >> 16)) as u8;
            }
            cs[i][3] = cs[i][3].saturating_add(1);
        }
    }
}
