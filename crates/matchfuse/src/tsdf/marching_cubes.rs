//! Marching cubes (Lorensen & Cline 1987) over the sparse TSDF, to an indexed
//! mesh with shared vertices, per-vertex colour and normals.
//!
//! The 256-case triangle table is *derived* at first use rather than typed
//! in: on each cube face, crossing edges are paired by walking the face's
//! corners counter-clockwise (seen from outside) and joining each
//! outside→inside crossing to the next inside→outside one; this separates
//! the inside corners on ambiguous faces, and since the rule depends only on
//! the face's four corners, neighbouring cubes agree and the mesh has no
//! cracks. The directed segments chain into loops, fanned into triangles
//! whose normals point to positive TSDF (free space). Cubes with an
//! unobserved corner (weight 0) are skipped, as Open3D and 3DMatch do.

use super::{local_index, TsdfVolume, Voxel, BLOCK, BLOCK_VOXELS};
use crate::io::ply::Mesh;
use rayon::prelude::*;
use std::sync::OnceLock;

/// Corner c of a unit cube at offset (c&1, c>>1&1, c>>2&1).
#[inline]
fn corner_offset(c: usize) -> [usize; 3] {
    [c & 1, (c >> 1) & 1, (c >> 2) & 1]
}

/// Edge e = axis·4 + j: from the corner with bit `axis` clear (the other two
/// bits taken from j) along `axis`.
#[inline]
fn edge_start(e: usize) -> (usize, usize) {
    let axis = e / 4;
    let j = e % 4;
    let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
    ((j & 1) << b | ((j >> 1) & 1) << c, axis)
}

fn edge_between(p: usize, q: usize) -> usize {
    let diff = p ^ q;
    let axis = diff.trailing_zeros() as usize;
    let lo = p & q;
    let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
    axis * 4 + ((lo >> b) & 1) + 2 * ((lo >> c) & 1)
}

/// Triangles (as edge triples) per cube case; bit c set = corner c inside (tsdf < 0).
pub fn table() -> &'static Vec<Vec<[u8; 3]>> {
    static TABLE: OnceLock<Vec<Vec<[u8; 3]>>> = OnceLock::new();
    TABLE.get_or_init(|| (0..256).map(triangulate_case).collect())
}

fn triangulate_case(case: usize) -> Vec<[u8; 3]> {
    let inside = |c: usize| case >> c & 1 == 1;
    let mut next_of = [usize::MAX; 12];
    for axis in 0..3 {
        let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
        for side in 0..2 {
            // Corners counter-clockwise about the outward normal (side ? +axis : −axis).
            let mut ring: Vec<usize> =
                [(0, 0), (1, 0), (1, 1), (0, 1)].iter().map(|&(i, j)| side << axis | i << b | j << c).collect();
            if side == 0 {
                ring.reverse();
            }
            let mut crossings: Vec<(usize, bool)> = Vec::new(); // (edge, out→in)
            for k in 0..4 {
                let (p, q) = (ring[k], ring[(k + 1) % 4]);
                if inside(p) != inside(q) {
                    crossings.push((edge_between(p, q), !inside(p)));
                }
            }
            let n = crossings.len();
            for k in 0..n {
                if crossings[k].1 {
                    // Join this out→in crossing to the next in→out crossing.
                    let mut m = (k + 1) % n;
                    while crossings[m].1 {
                        m = (m + 1) % n;
                    }
                    next_of[crossings[k].0] = crossings[m].0;
                }
            }
        }
    }
    let mut used = [false; 12];
    let mut tris = Vec::new();
    for start in 0..12 {
        if next_of[start] == usize::MAX || used[start] {
            continue;
        }
        let mut lp = Vec::new();
        let mut e = start;
        while !used[e] {
            used[e] = true;
            lp.push(e as u8);
            e = next_of[e];
        }
        for k in 1..lp.len().saturating_sub(1) {
            // The chained loop runs counter-clockwise about the normal pointing to free space.
            tris.push([lp[0], lp[k], lp[k + 1]]);
        }
    }
    tris
}

/// Indices of the 2×2×2 neighbourhood of blocks (this one and +x/+y/+z).
fn neighbour_blocks(vol: &TsdfVolume, key: [i32; 3]) -> [Option<usize>; 8] {
    let mut out = [None; 8];
    for (c, o) in out.iter_mut().enumerate() {
        let d = corner_offset(c);
        *o = vol.block_index([key[0] + d[0] as i32, key[1] + d[1] as i32, key[2] + d[2] as i32]);
    }
    out
}

/// The voxel at local coordinates `l` (each in 0..=8) relative to a block
/// with neighbourhood `nb`.
#[inline]
fn voxel_at(vol: &TsdfVolume, nb: &[Option<usize>; 8], l: [usize; 3]) -> Option<Voxel> {
    let c = (l[0] / BLOCK) | (l[1] / BLOCK) << 1 | (l[2] / BLOCK) << 2;
    let b = nb[c]?;
    Some(vol.voxel_at(b * BLOCK_VOXELS + local_index(l[0] % BLOCK, l[1] % BLOCK, l[2] % BLOCK)))
}

struct BlockVerts {
    /// (local edge id = voxel local index · 3 + axis), sorted.
    ids: Vec<u16>,
    pos: Vec<[f32; 3]>,
    col: Vec<[u8; 3]>,
}

/// Bytes extraction allocates per crossing edge at its peak: the per-block
/// vertices, the triangles (about two per vertex), the flattened copies and
/// the remap, the mesh with its normals, with `Vec` growth.
const MESH_BYTES_PER_EDGE: usize = 170;

/// Observed voxel edges with a sign change: the vertices extraction makes.
pub fn crossing_edges(vol: &TsdfVolume) -> usize {
    (0..vol.block_count())
        .into_par_iter()
        .map(|b| {
            let nb = neighbour_blocks(vol, vol.meta[b].key);
            let mut n = 0usize;
            for z in 0..BLOCK {
                for y in 0..BLOCK {
                    for x in 0..BLOCK {
                        let v0 = vol.voxel_at(b * BLOCK_VOXELS + local_index(x, y, z));
                        if v0.weight <= 0.0 {
                            continue;
                        }
                        for axis in 0..3 {
                            let mut l = [x, y, z];
                            l[axis] += 1;
                            if let Some(v1) = voxel_at(vol, &nb, l) {
                                n += usize::from(v1.weight > 0.0 && (v0.tsdf < 0.0) != (v1.tsdf < 0.0));
                            }
                        }
                    }
                }
            }
            n
        })
        .sum()
}

/// [`extract`] after checking that the mesh fits beside the volume in its
/// memory limit and the machine's free memory.
pub fn extract_checked(vol: &TsdfVolume) -> crate::error::Result<Mesh> {
    let need = crossing_edges(vol).saturating_mul(MESH_BYTES_PER_EDGE);
    let mut room = vol.limit_bytes().saturating_sub(vol.memory_bytes());
    if let Some(free) = crate::util::memory::available_bytes() {
        room = room.min(free / 10 * 9);
    }
    if need > room {
        return Err(vol.over_budget("extracting the mesh", vol.memory_bytes() + need));
    }
    Ok(extract(vol))
}

/// The two passes of extraction: a vertex on every observed edge with a
/// sign change (per block), and the triangles of the fully observed cubes
/// of the blocks `owns` accepts, as indices into the blocks' vertices laid
/// end to end (`offset[b]` is block b's first).
fn phases(vol: &TsdfVolume, owns: impl Fn([i32; 3]) -> bool + Sync) -> (Vec<BlockVerts>, Vec<u32>, Vec<[u32; 3]>) {
    let vs = vol.params.voxel_size_m;
    let nblocks = vol.block_count();
    // Phase 1: a vertex on every observed edge with a sign change, owned by
    // the block holding the edge's lower end.
    let verts: Vec<BlockVerts> = (0..nblocks)
        .into_par_iter()
        .map(|b| {
            let key = vol.meta[b].key;
            let nb = neighbour_blocks(vol, key);
            let mut bv = BlockVerts { ids: Vec::new(), pos: Vec::new(), col: Vec::new() };

            for z in 0..BLOCK {
                for y in 0..BLOCK {
                    for x in 0..BLOCK {
                        let li = local_index(x, y, z);
                        let v0 = vol.voxel_at(b * BLOCK_VOXELS + li);
                        if v0.weight <= 0.0 {
                            continue;
                        }
                        for axis in 0..3 {
                            let mut l = [x, y, z];
                            l[axis] += 1;
                            let Some(v1) = voxel_at(vol, &nb, l) else { continue };
                            if v1.weight <= 0.0 || (v0.tsdf < 0.0) == (v1.tsdf < 0.0) {
                                continue;
                            }
                            let t = v0.tsdf / (v0.tsdf - v1.tsdf);
                            let mut g = [
                                (key[0] * 8 + x as i32) as f32,
                                (key[1] * 8 + y as i32) as f32,
                                (key[2] * 8 + z as i32) as f32,
                            ];
                            g[axis] += t;
                            bv.ids.push((li * 3 + axis) as u16);
                            bv.pos.push([g[0] * vs as f32, g[1] * vs as f32, g[2] * vs as f32]);
                            let c = |a: u8, b: u8| (a as f32 * (1.0 - t) + b as f32 * t + 0.5) as u8;
                            bv.col.push([
                                c(v0.color[0], v1.color[0]),
                                c(v0.color[1], v1.color[1]),
                                c(v0.color[2], v1.color[2]),
                            ]);
                        }
                    }
                }
            }
            bv
        })
        .collect();
    let mut offset = Vec::with_capacity(nblocks + 1);
    offset.push(0u32);
    for v in &verts {
        offset.push(offset.last().unwrap() + v.ids.len() as u32);
    }
    // Phase 2: triangles of every fully observed cube.
    let tab = table();
    let triangles: Vec<[u32; 3]> = (0..nblocks)
        .into_par_iter()
        .filter(|&b| owns(vol.meta[b].key))
        .flat_map_iter(|b| {
            let key = vol.meta[b].key;
            let nb = neighbour_blocks(vol, key);
            let mut out = Vec::new();
            for z in 0..BLOCK {
                for y in 0..BLOCK {
                    'cube: for x in 0..BLOCK {
                        let mut case = 0usize;
                        for c in 0..8 {
                            let o = corner_offset(c);
                            let Some(v) = voxel_at(vol, &nb, [x + o[0], y + o[1], z + o[2]]) else { continue 'cube };
                            if v.weight <= 0.0 {
                                continue 'cube;
                            }
                            if v.tsdf < 0.0 {
                                case |= 1 << c;
                            }
                        }
                        for tri in &tab[case] {
                            let mut idx = [0u32; 3];
                            for (k, &e) in tri.iter().enumerate() {
                                let (c0, axis) = edge_start(e as usize);
                                let o = corner_offset(c0);
                                let l = [x + o[0], y + o[1], z + o[2]];
                                let cb = (l[0] / BLOCK) | (l[1] / BLOCK) << 1 | (l[2] / BLOCK) << 2;
                                let owner = nb[cb].expect("corner block exists");
                                let id = (local_index(l[0] % BLOCK, l[1] % BLOCK, l[2] % BLOCK) * 3 + axis) as u16;
                                let pos = verts[owner].ids.binary_search(&id).expect("edge vertex was created");
                                idx[k] = offset[owner] + pos as u32;
                            }
                            out.push(idx);
                        }
                    }
                }
            }
            out
        })
        .collect();
    (verts, offset, triangles)
}

/// Extract the zero level set as a mesh (world coordinates).
pub fn extract(vol: &TsdfVolume) -> Mesh {
    let (verts, offset, triangles) = phases(vol, |_| true);
    // Keep only vertices some triangle uses.
    let total = *offset.last().unwrap() as usize;
    let mut remap = vec![u32::MAX; total];
    let mut mesh = Mesh::default();
    let flat_pos: Vec<[f32; 3]> = verts.iter().flat_map(|v| v.pos.iter().copied()).collect();
    let flat_col: Vec<[u8; 3]> = verts.iter().flat_map(|v| v.col.iter().copied()).collect();
    mesh.triangles = triangles
        .into_iter()
        .map(|t| {
            t.map(|i| {
                let r = &mut remap[i as usize];
                if *r == u32::MAX {
                    *r = mesh.vertices.len() as u32;
                    mesh.vertices.push(flat_pos[i as usize]);
                    mesh.colors.push(flat_col[i as usize]);
                }
                *r
            })
        })
        .collect();
    mesh.normals = vertex_normals(&mesh);
    mesh
}

/// Area-weighted vertex normals.
pub fn vertex_normals(m: &Mesh) -> Vec<[f32; 3]> {
    let mut n = vec![[0f32; 3]; m.vertices.len()];
    for t in &m.triangles {
        let [a, b, c] = t.map(|i| nalgebra::Vector3::from(m.vertices[i as usize]));
        let f = (b - a).cross(&(c - a));
        for &i in t {
            for k in 0..3 {
                n[i as usize][k] += f[k];
            }
        }
    }
    for v in &mut n {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if l > 0.0 {
            *v = [v[0] / l, v[1] / l, v[2] / l];
        }
    }
    n
}

/// A vertex's identity across volumes: the voxel at its edge's lower end (global grid coordinates) and the edge's axis.
pub type EdgeKey = ([i32; 3], u8);

/// The mesh of one chunk of space, its vertices named by their edges so
/// that chunks join without seams ([`join_parts`]).
#[derive(Debug, Clone, Default)]
pub struct MeshPart {
    pub edges: Vec<EdgeKey>,
    pub vertices: Vec<[f32; 3]>,
    pub colors: Vec<[u8; 3]>,
    /// Indices into `edges` / `vertices`.
    pub triangles: Vec<[u32; 3]>,
}

/// The triangles of the cubes owned by the blocks `owns` accepts (a chunk's
/// core; the volume must also hold the blocks one step beyond it in +x, +y
/// and +z, which its cubes read), with the vertices they use.
pub fn extract_part(vol: &TsdfVolume, owns: impl Fn([i32; 3]) -> bool + Sync) -> MeshPart {
    let (verts, offset, triangles) = phases(vol, owns);
    let mut remap = vec![u32::MAX; *offset.last().unwrap() as usize];
    let mut part = MeshPart::default();
    // The block of each flat vertex index, to name its edge.
    for t in &triangles {
        let mut tri = [0u32; 3];
        for (k, &i) in t.iter().enumerate() {
            let r = &mut remap[i as usize];
            if *r == u32::MAX {
                let b = offset.partition_point(|&o| o <= i) - 1;
                let j = (i - offset[b]) as usize;
                let id = verts[b].ids[j] as usize;
                let (li, axis) = (id / 3, id % 3);
                let (x, y, z) = (li % BLOCK, (li / BLOCK) % BLOCK, li / (BLOCK * BLOCK));
                let key = vol.meta[b].key;
                let g = [key[0] * 8 + x as i32, key[1] * 8 + y as i32, key[2] * 8 + z as i32];
                *r = part.edges.len() as u32;
                part.edges.push((g, axis as u8));
                part.vertices.push(verts[b].pos[j]);
                part.colors.push(verts[b].col[j]);
            }
            tri[k] = *r;
        }
        part.triangles.push(tri);
    }
    part
}

/// One mesh of chunk parts: a vertex on an edge two chunks share is one
/// vertex (the first part's), the triangles in part order; normals over
/// the joined mesh.
pub fn join_parts(parts: &[MeshPart]) -> Mesh {
    let mut index: std::collections::HashMap<EdgeKey, u32> = std::collections::HashMap::new();
    let mut mesh = Mesh::default();
    for p in parts {
        let local: Vec<u32> = p
            .edges
            .iter()
            .enumerate()
            .map(|(i, e)| {
                *index.entry(*e).or_insert_with(|| {
                    mesh.vertices.push(p.vertices[i]);
                    mesh.colors.push(p.colors[i]);
                    (mesh.vertices.len() - 1) as u32
                })
            })
            .collect();
        mesh.triangles.extend(p.triangles.iter().map(|t| t.map(|i| local[i as usize])));
    }
    mesh.normals = vertex_normals(&mesh);
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tsdf::TsdfParams;
    use nalgebra::Vector3;
    use std::collections::HashMap;

    #[test]
    fn table_has_classic_shape() {
        let t = table();
        assert!(t[0].is_empty() && t[255].is_empty());
        assert_eq!(t[1].len(), 1);
        assert_eq!(t[3].len(), 2);
        assert!(t.iter().all(|c| c.len() <= 5 + 2), "MC cases need few triangles");
        // Complementary cases have the same number of triangles on unambiguous configurations.
        assert_eq!(t[1].len(), t[254].len());
    }

    fn sphere_volume(voxel: f64, r: f64) -> TsdfVolume {
        let params = TsdfParams {
            voxel_size_m: voxel,
            truncation_m: 4.0 * voxel,
            max_weight: 64.0,
            depth_min_m: 0.1,
            depth_max_m: 10.0,
            memory_budget_bytes: 1 << 30,
        };
        let mut v = TsdfVolume::new(params);
        let c = Vector3::new(0.013, -0.021, 0.007);
        let e = Vector3::repeat(r + 6.0 * voxel);
        v.fill_from_sdf(c - e, c + e, |p| (p - c).norm() - r).unwrap();
        v
    }

    #[test]
    fn sphere_radius_closed_and_oriented() {
        let (voxel, r) = (0.01, 0.2);
        let vol = sphere_volume(voxel, r);
        let m = extract(&vol);
        assert!(m.triangles.len() > 1000);
        let c = Vector3::new(0.013f32, -0.021, 0.007);
        let errs: Vec<f32> = m.vertices.iter().map(|v| ((Vector3::from(*v) - c).norm() - r as f32).abs()).collect();
        let max = errs.iter().cloned().fold(0.0, f32::max);
        let mean = errs.iter().sum::<f32>() / errs.len() as f32;
        eprintln!(
            "sphere r = {r} m, voxel {voxel} m: radius error mean {:.4} voxel, max {:.4} voxel",
            mean / voxel as f32,
            max / voxel as f32
        );
        assert!(max < 0.1 * voxel as f32, "radius error mean {mean} max {max}");
        // Closed and consistently oriented: every directed edge once, its reverse once.
        let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
        for t in &m.triangles {
            for k in 0..3 {
                *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &directed {
            assert_eq!(n, 1, "edge {a}->{b} used {n} times");
            assert_eq!(directed.get(&(b, a)), Some(&1), "edge {a}->{b} has no opposite: open or flipped");
        }
        // Normals point outward: positive enclosed volume.
        let vol6: f64 = m
            .triangles
            .iter()
            .map(|t| {
                let [a, b, cc] = t.map(|i| Vector3::from(m.vertices[i as usize]).cast::<f64>());
                a.dot(&b.cross(&cc))
            })
            .sum::<f64>()
            / 6.0;
        let want = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        assert!((vol6 - want).abs() / want < 0.01, "volume {vol6} vs {want}");
        // Shared vertices: Euler characteristic of a sphere.
        let edges = directed.len() / 2;
        assert_eq!(m.vertices.len() as i64 - edges as i64 + m.triangles.len() as i64, 2);
    }
}
