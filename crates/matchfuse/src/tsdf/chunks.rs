//! A TSDF too large for one volume, fused in chunks of space: the plan
//! (which blocks every frame touches, slabs of blocks across the axis the
//! scene spans most, cut into chunks of about equal block counts, and the
//! frames that reach each chunk), one chunk's volume and mesh part, and the
//! parts on disk for workflow units (`part-C.bin`). Each chunk integrates
//! only its frames, into its blocks and the slab beyond it (which its border
//! cubes read), so the parts join without seams into the single volume's
//! mesh (`marching_cubes::join_parts`: the same vertices and triangles, in
//! another order).
//!
//! Cost: the plan decodes every frame's depth once (in parallel, 64 frames
//! at a time) and holds a set of the scene's touched blocks (one hash-set
//! entry of a 64-bit key a block, against `bytes_per_block` in a volume);
//! a chunk holds its own blocks only.

use super::marching_cubes::{extract_part, MeshPart};
use super::{TsdfParams, TsdfVolume, BLOCK};
use crate::datasets::Dataset;
use crate::error::{Error, Result};
use crate::geometry::Pose;
use crate::util::hash::unpack;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::path::Path;

/// How a scene's volume is divided.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChunkPlan {
    /// The axis the slabs are cut across (0 = x).
    pub axis: usize,
    /// Block-key ranges [lo, hi) along it of each chunk's core.
    pub ranges: Vec<[i32; 2]>,
    /// The frames (positions in the fused frame list) that reach each chunk.
    pub frames: Vec<Vec<u32>>,
    /// Blocks one volume of the whole scene holds.
    pub scene_blocks: usize,
    /// What that one volume would take (MiB), and what a volume may take here.
    pub single_volume_mb: f64,
    pub limit_mb: f64,
}

impl ChunkPlan {
    pub fn chunks(&self) -> usize {
        self.ranges.len()
    }
}

/// Bytes a volume takes per block: TSDF, weight and colour per voxel, the
/// block's entry, and the growth slack of its storage.
pub fn bytes_per_block() -> usize {
    let voxels = BLOCK * BLOCK * BLOCK;
    (3 * 4 * voxels + 64) * 5 / 4
}

/// The plan for `frames` at `poses`: `chunks` chunks, or with `chunks == 0`
/// as few as keep each chunk's volume within half of what a volume may take
/// here (one when the whole scene fits).
pub fn plan(ds: &Dataset, frames: &[usize], poses: &[Pose], params: TsdfParams, chunks: usize) -> Result<ChunkPlan> {
    assert_eq!(frames.len(), poses.len());
    let probe = TsdfVolume::new(params);
    let pb = crate::util::progress_bar(frames.len() as u64, "chunk plan");
    let mut per_slab: [BTreeMap<i32, usize>; 3] = Default::default();
    let mut seen: HashSet<u64> = HashSet::new();
    let mut extent: Vec<Option<([i32; 3], [i32; 3])>> = Vec::with_capacity(frames.len());
    // Batches of frames' touched blocks (depth only) in parallel, merged in
    // frame order: the keys of one batch are held at a time.
    for batch in frames.iter().zip(poses).collect::<Vec<_>>().chunks(64) {
        let touched: Vec<Vec<u64>> = batch
            .par_iter()
            .map(|&(&i, pose)| {
                let depth = ds.read_depth(i)?;
                pb.inc(1);
                Ok(probe.touched_keys(&depth, &ds.intrinsics, pose))
            })
            .collect::<Result<_>>()?;
        for keys in &touched {
            let mut e: Option<([i32; 3], [i32; 3])> = None;
            for &k in keys {
                let g = unpack(k);
                let (lo, hi) = e.get_or_insert((g, g));
                for a in 0..3 {
                    lo[a] = lo[a].min(g[a]);
                    hi[a] = hi[a].max(g[a]);
                }
                if seen.insert(k) {
                    for (a, slabs) in per_slab.iter_mut().enumerate() {
                        *slabs.entry(g[a]).or_default() += 1;
                    }
                }
            }
            extent.push(e);
        }
    }
    pb.finish_and_clear();
    let total = seen.len();
    drop(seen);
    let mib = |b: usize| b as f64 / (1024.0 * 1024.0);
    let need = total * bytes_per_block();
    let limit = probe.limit_bytes();
    let chunks = match chunks {
        0 if need <= limit => 1,
        0 => need.div_ceil((limit / 2).max(1)),
        n => n,
    };
    // Along the axis with the most slabs (the finest cut), chunks of at most
    // about total/chunks blocks each, a slab never split.
    let axis = (0..3).max_by_key(|&a| per_slab[a].len()).expect("three axes");
    let slabs = &per_slab[axis];
    let target = total.div_ceil(chunks.max(1));
    let mut ranges: Vec<[i32; 2]> = Vec::new();
    let (mut acc, mut lo) = (0usize, slabs.keys().next().copied().unwrap_or(0));
    for (&x, &n) in slabs {
        if acc > 0 && acc + n > target && ranges.len() + 1 < chunks {
            ranges.push([lo, x]);
            (lo, acc) = (x, 0);
        }
        acc += n;
    }
    ranges.push([lo, slabs.keys().last().map_or(lo, |&x| x + 1).max(lo + 1)]);
    let frames_of = ranges
        .iter()
        .map(|&[lo, hi]| {
            (0..extent.len() as u32)
                .filter(|&f| extent[f as usize].is_some_and(|(a, b)| a[axis] <= hi && b[axis] >= lo))
                .collect()
        })
        .collect();
    Ok(ChunkPlan {
        axis,
        ranges,
        frames: frames_of,
        scene_blocks: total,
        single_volume_mb: mib(need),
        limit_mb: mib(limit),
    })
}

/// What fusing one chunk took.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ChunkStats {
    pub blocks: usize,
    pub frames: usize,
    pub volume_mb: f64,
    /// Integration and meshing (decoding included).
    pub seconds: f64,
}

/// Chunk `c` of `plan` fused and meshed.
pub fn fuse_chunk(
    ds: &Dataset,
    frames: &[usize],
    poses: &[Pose],
    params: TsdfParams,
    plan: &ChunkPlan,
    c: usize,
) -> Result<(MeshPart, ChunkStats)> {
    let t = std::time::Instant::now();
    let ([lo, hi], axis) = (plan.ranges[c], plan.axis);
    // The core [lo, hi) and the slab hi, which the core's last cubes read.
    let inside = |k: [i32; 3]| lo <= k[axis] && k[axis] <= hi;
    let mut vol = TsdfVolume::new(params);
    for &f in &plan.frames[c] {
        let fr = ds.read_frame(frames[f as usize])?;
        vol.integrate_within(&fr.depth_m, &fr.color, &ds.intrinsics, &poses[f as usize], inside)?;
    }
    let part = extract_part(&vol, |k| lo <= k[axis] && k[axis] < hi);
    let stats = ChunkStats {
        blocks: vol.block_count(),
        frames: plan.frames[c].len(),
        volume_mb: vol.memory_bytes() as f64 / (1024.0 * 1024.0),
        seconds: t.elapsed().as_secs_f64(),
    };
    Ok((part, stats))
}

/// A chunk plan a workflow unit wrote into `dir`, if there is one.
pub fn read_plan(dir: &Path) -> Result<Option<ChunkPlan>> {
    let p = dir.join("plan.json");
    let Ok(text) = std::fs::read_to_string(&p) else { return Ok(None) };
    serde_json::from_str(&text).map(Some).map_err(|e| Error::input(&p, format!("a chunk plan: {e}")))
}

pub fn write_plan(dir: &Path, plan: &ChunkPlan) -> Result<()> {
    let text = serde_json::to_string(plan).expect("json");
    crate::util::atomic::write_bytes(&dir.join("plan.json"), text.as_bytes())
}

/// Chunk `c`'s part and figures into `dir` (`part-C.bin`, then `part-C.json`).
pub fn write_chunk(dir: &Path, c: usize, part: &MeshPart, stats: &ChunkStats) -> Result<()> {
    write_part(&dir.join(format!("part-{c}.bin")), part)?;
    let text = serde_json::to_string(stats).expect("json");
    crate::util::atomic::write_bytes(&dir.join(format!("part-{c}.json")), text.as_bytes())
}

/// Chunk `c`'s part and figures a unit left in `dir`, if it finished.
pub fn read_chunk(dir: &Path, c: usize) -> Result<Option<(MeshPart, ChunkStats)>> {
    let p = dir.join(format!("part-{c}.json"));
    let Ok(text) = std::fs::read_to_string(&p) else { return Ok(None) };
    let stats: ChunkStats =
        serde_json::from_str(&text).map_err(|e| Error::input(&p, format!("a chunk's figures: {e}")))?;
    Ok(Some((read_part(&dir.join(format!("part-{c}.bin")))?, stats)))
}

const MAGIC: &[u8; 8] = b"MFPART01";
/// Bytes a vertex takes on disk: its edge (3 × i32 and the axis), position, colour.
const VERTEX_BYTES: usize = 13 + 12 + 3;

/// Write a mesh part (binary, little-endian) atomically.
pub fn write_part(path: &Path, p: &MeshPart) -> Result<()> {
    let mut b = Vec::with_capacity(24 + p.vertices.len() * VERTEX_BYTES + p.triangles.len() * 12);
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&(p.vertices.len() as u64).to_le_bytes());
    b.extend_from_slice(&(p.triangles.len() as u64).to_le_bytes());
    for i in 0..p.vertices.len() {
        let (g, axis) = p.edges[i];
        g.iter().for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
        b.push(axis);
        p.vertices[i].iter().for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
        b.extend_from_slice(&p.colors[i]);
    }
    for t in &p.triangles {
        t.iter().for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
    }
    crate::util::atomic::write_bytes(path, &b)
}

/// Read a mesh part; its counts are checked against the file's size before
/// anything is allocated, its indices against its vertices.
pub fn read_part(path: &Path) -> Result<MeshPart> {
    let b = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let bad = |what: String| Error::input(path, format!("a mesh part (matchfuse stage fuse --chunk): {what}"));
    if b.len() < 24 || &b[..8] != MAGIC {
        return Err(bad("no MFPART01 header".into()));
    }
    let u64_at = |o: usize| u64::from_le_bytes(b[o..o + 8].try_into().expect("8 bytes"));
    let (nv, nt) = (u64_at(8), u64_at(16));
    let want = (nv as u128) * VERTEX_BYTES as u128 + (nt as u128) * 12 + 24;
    if want != b.len() as u128 {
        return Err(bad(format!("{nv} vertices and {nt} triangles need {want} bytes, the file has {}", b.len())));
    }
    let (nv, nt) = (nv as usize, nt as usize);
    let f32_at = |o: usize| f32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes"));
    let i32_at = |o: usize| i32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes"));
    let u32_at = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes"));
    let mut p = MeshPart {
        edges: Vec::with_capacity(nv),
        vertices: Vec::with_capacity(nv),
        colors: Vec::with_capacity(nv),
        triangles: Vec::with_capacity(nt),
    };
    for i in 0..nv {
        let o = 24 + i * VERTEX_BYTES;
        p.edges.push(([i32_at(o), i32_at(o + 4), i32_at(o + 8)], b[o + 12]));
        p.vertices.push([f32_at(o + 13), f32_at(o + 17), f32_at(o + 21)]);
        p.colors.push([b[o + 25], b[o + 26], b[o + 27]]);
    }
    let base = 24 + nv * VERTEX_BYTES;
    for t in 0..nt {
        let o = base + t * 12;
        let tri = [u32_at(o), u32_at(o + 4), u32_at(o + 8)];
        if tri.iter().any(|&i| i as usize >= nv) {
            return Err(bad(format!("triangle {t} names a vertex beyond its {nv}")));
        }
        p.triangles.push(tri);
    }
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_part_reads_back_and_a_cut_one_is_refused() {
        let p = MeshPart {
            edges: vec![([1, -2, 3], 0), ([4, 5, -6], 2), ([7, 8, 9], 1)],
            vertices: vec![[0.5, 1.0, -2.0], [3.0, 4.0, 5.0], [-1.0, 0.0, 1.0]],
            colors: vec![[1, 2, 3], [4, 5, 6], [7, 8, 9]],
            triangles: vec![[0, 1, 2], [2, 1, 0]],
        };
        let dir = std::env::temp_dir().join(format!("mf-part-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("part-0.bin");
        write_part(&path, &p).unwrap();
        let q = read_part(&path).unwrap();
        assert_eq!((q.edges, q.vertices, q.colors, q.triangles), (p.edges, p.vertices, p.colors, p.triangles));
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 5]).unwrap();
        let e = read_part(&path).unwrap_err().to_string();
        assert!(e.contains("need") && e.contains("part-0.bin"), "{e}");
        // A count of 2^60 vertices is refused before any allocation.
        let mut huge = bytes.clone();
        huge[8..16].copy_from_slice(&(1u64 << 60).to_le_bytes());
        std::fs::write(&path, &huge).unwrap();
        assert!(read_part(&path).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
