//! Point outputs of a TSDF: the 3DMatch fragment cloud (voxel centres with
//! |tsdf| < 0.2 and weight > 1, as `cloud_bin_K.ply`) and a dense grid
//! export of the TSDF for the descriptor stage.

use super::{local_index, TsdfVolume, BLOCK, BLOCK_VOXELS};
use crate::io::ply::Mesh;
use rayon::prelude::*;

/// 3DMatch's surface points (fuseSceneFragments: |tsdf| < 0.2, weight > 1).
pub fn surface_points(vol: &TsdfVolume, max_abs_tsdf: f32, min_weight: f32) -> Mesh {
    let vs = vol.params.voxel_size_m as f32;
    type Part = (Vec<[f32; 3]>, Vec<[u8; 3]>);
    let parts: Vec<Part> = (0..vol.block_count())
        .into_par_iter()
        .map(|b| {
            let key = vol.meta[b].key;
            let (mut p, mut c) = (Vec::new(), Vec::new());
            for z in 0..BLOCK {
                for y in 0..BLOCK {
                    for x in 0..BLOCK {
                        let v = vol.voxel_at(b * BLOCK_VOXELS + local_index(x, y, z));
                        if v.weight > min_weight && v.tsdf.abs() < max_abs_tsdf {
                            p.push([
                                (key[0] * 8 + x as i32) as f32 * vs,
                                (key[1] * 8 + y as i32) as f32 * vs,
                                (key[2] * 8 + z as i32) as f32 * vs,
                            ]);
                            c.push(v.color);
                        }
                    }
                }
            }
            (p, c)
        })
        .collect();
    let mut m = Mesh::default();
    for (p, c) in parts {
        m.vertices.extend(p);
        m.colors.extend(c);
    }
    m
}

/// A dense, axis-aligned grid of TSDF values (unobserved voxels = 1).
#[derive(Debug, Clone)]
pub struct DenseGrid {
    /// Grid coordinates of voxel (0, 0, 0).
    pub origin: [i32; 3],
    pub dims: [usize; 3],
    pub voxel_size_m: f64,
    /// x fastest.
    pub values: Vec<f32>,
}

/// Export the TSDF over the bounding box of its observed voxels.
pub fn dense_grid(vol: &TsdfVolume) -> DenseGrid {
    if vol.block_count() == 0 {
        return DenseGrid { origin: [0; 3], dims: [0; 3], voxel_size_m: vol.params.voxel_size_m, values: Vec::new() };
    }
    let mut lo = [i32::MAX; 3];
    let mut hi = [i32::MIN; 3];
    for m in &vol.meta {
        for a in 0..3 {
            lo[a] = lo[a].min(m.key[a]);
            hi[a] = hi[a].max(m.key[a]);
        }
    }
    let origin = lo.map(|v| v * BLOCK as i32);
    let dims = [0, 1, 2].map(|a| ((hi[a] - lo[a] + 1) as usize) * BLOCK);
    let mut values = vec![1.0f32; dims[0] * dims[1] * dims[2]];
    for (b, m) in vol.meta.iter().enumerate() {
        for z in 0..BLOCK {
            for y in 0..BLOCK {
                for x in 0..BLOCK {
                    let v = vol.voxel_at(b * BLOCK_VOXELS + local_index(x, y, z));
                    if v.weight > 0.0 {
                        let g = [
                            (m.key[0] - lo[0]) as usize * BLOCK + x,
                            (m.key[1] - lo[1]) as usize * BLOCK + y,
                            (m.key[2] - lo[2]) as usize * BLOCK + z,
                        ];
                        values[g[0] + dims[0] * (g[1] + dims[1] * g[2])] = v.tsdf;
                    }
                }
            }
        }
    }
    DenseGrid { origin, dims, voxel_size_m: vol.params.voxel_size_m, values }
}
