//! Descriptor matching by batched GEMM distances (faer), not a k-d tree in
//! descriptor space: `‖a − b‖² = ‖a‖² + ‖b‖² − 2·a·b`, blocks of rows of A
//! against all of B, keeping each row's best and second best and each
//! column's best. Mutual nearest neighbours, optional ratio test.
//! Cost: O(n·m·d) multiply-adds, O(block·m) memory.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

/// Rows of A per GEMM block.
const BLOCK: usize = 1024;

/// Nearest neighbours both ways.
#[derive(Debug, Clone)]
pub struct NearestNeighbours {
    /// For each row of A: (index in B, squared distance, second-best squared distance).
    pub a_to_b: Vec<(usize, f32, f32)>,
    /// For each row of B: index in A.
    pub b_to_a: Vec<usize>,
}

/// `a` is `n × d`, `b` is `m × d`, both row-major.
pub fn nearest(a: &[f32], b: &[f32], d: usize) -> NearestNeighbours {
    assert!(d > 0 && a.len().is_multiple_of(d) && b.len().is_multiple_of(d));
    let (n, m) = (a.len() / d, b.len() / d);
    let nb: Vec<f32> = b.par_chunks(d).map(|r| r.iter().map(|v| v * v).sum()).collect();
    // Row-major n × d is column-major d × n: columns are descriptors.
    let bm = MatRef::from_column_major_slice(b, d, m);
    // Per block of rows: each row's (best, d1, d2), and each column's best (d, row).
    type Block = (Vec<(usize, f32, f32)>, Vec<(f32, usize)>);
    let blocks: Vec<Block> = (0..n)
        .step_by(BLOCK)
        .collect::<Vec<_>>()
        .into_par_iter()
        .map(|r0| {
            let r1 = (r0 + BLOCK).min(n);
            let rows = r1 - r0;
            let am = MatRef::from_column_major_slice(&a[r0 * d..r1 * d], d, rows);
            // dots (m × rows, column-major): column r holds row r's dot products with all of B.
            let mut dots = vec![0f32; m * rows];
            matmul(
                MatMut::from_column_major_slice_mut(&mut dots, m, rows),
                Accum::Replace,
                bm.transpose(),
                am,
                1.0f32,
                Par::Seq,
            );
            let mut best_rows = Vec::with_capacity(rows);
            let mut col_best = vec![(f32::INFINITY, usize::MAX); m];
            for r in 0..rows {
                let ar = &a[(r0 + r) * d..(r0 + r + 1) * d];
                let na: f32 = ar.iter().map(|v| v * v).sum();
                let col = &dots[r * m..(r + 1) * m];
                let (mut b1, mut d1, mut d2) = (usize::MAX, f32::INFINITY, f32::INFINITY);
                for (j, &dot) in col.iter().enumerate() {
                    let dist = (na + nb[j] - 2.0 * dot).max(0.0);
                    if dist < d1 {
                        d2 = d1;
                        d1 = dist;
                        b1 = j;
                    } else if dist < d2 {
                        d2 = dist;
                    }
                    if dist < col_best[j].0 {
                        col_best[j] = (dist, r0 + r);
                    }
                }
                best_rows.push((b1, d1, d2));
            }
            (best_rows, col_best)
        })
        .collect();
    let mut a_to_b = Vec::with_capacity(n);
    let mut col = vec![(f32::INFINITY, usize::MAX); m];
    for (rows, cb) in blocks {
        a_to_b.extend(rows);
        for (c, x) in col.iter_mut().zip(cb) {
            if x.0 < c.0 {
                *c = x;
            }
        }
    }
    NearestNeighbours { a_to_b, b_to_a: col.into_iter().map(|(_, i)| i).collect() }
}

/// Each row of A's nearest neighbour `(i in A, j in B)`, with `ratio`
/// also the ratio test `d1 < ratio · d2` (on distances, not squares), with
/// `mutual` only where it is B's row's nearest neighbour too.
pub fn nearest_matches(nn: &NearestNeighbours, ratio: Option<f32>, mutual: bool) -> Vec<(usize, usize)> {
    nn.a_to_b
        .iter()
        .enumerate()
        .filter(|(i, (j, d1, d2))| {
            *j != usize::MAX && (!mutual || nn.b_to_a[*j] == *i) && ratio.is_none_or(|r| d1.sqrt() < r * d2.sqrt())
        })
        .map(|(i, (j, _, _))| (i, *j))
        .collect()
}

/// Mutual nearest neighbours `(i in A, j in B)`; with `ratio < 1`, also the
/// ratio test.
pub fn mutual_matches(nn: &NearestNeighbours, ratio: Option<f32>) -> Vec<(usize, usize)> {
    nearest_matches(nn, ratio, true)
}

/// Every row's nearest neighbour both ways, A's in B and B's in A: their
/// union `(i in A, j in B)`, sorted, each pair once (the mutual ones are in
/// both halves).
pub fn both_ways_matches(nn: &NearestNeighbours) -> Vec<(usize, usize)> {
    let mut both: Vec<(usize, usize)> = nearest_matches(nn, None, false);
    both.extend(nn.b_to_a.iter().enumerate().filter(|&(_, &i)| i != usize::MAX).map(|(j, &i)| (i, j)));
    both.sort_unstable();
    both.dedup();
    both
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;

    #[test]
    fn gemm_neighbours_equal_brute_force() {
        let mut rng = Rng::new(1);
        let d = 16;
        let (n, m) = (1500, 1300);
        let a: Vec<f32> = (0..n * d).map(|_| rng.normal() as f32).collect();
        let b: Vec<f32> = (0..m * d).map(|_| rng.normal() as f32).collect();
        let nn = nearest(&a, &b, d);
        let dist = |i: usize, j: usize| -> f32 {
            a[i * d..(i + 1) * d].iter().zip(&b[j * d..(j + 1) * d]).map(|(x, y)| (x - y) * (x - y)).sum()
        };
        for i in (0..n).step_by(97) {
            let best = (0..m).min_by(|&x, &y| dist(i, x).total_cmp(&dist(i, y))).unwrap();
            assert_eq!(nn.a_to_b[i].0, best);
            assert!((nn.a_to_b[i].1 - dist(i, best)).abs() < 1e-3);
        }
        for j in (0..m).step_by(89) {
            let best = (0..n).min_by(|&x, &y| dist(x, j).total_cmp(&dist(y, j))).unwrap();
            assert_eq!(nn.b_to_a[j], best);
        }
        // B = A permuted: mutual matches recover the permutation.
        let perm: Vec<usize> = (0..n).map(|i| (i * 7 + 3) % n).collect();
        let mut b2 = vec![0f32; n * d];
        for (i, &p) in perm.iter().enumerate() {
            b2[p * d..(p + 1) * d].copy_from_slice(&a[i * d..(i + 1) * d]);
        }
        let m2 = mutual_matches(&nearest(&a, &b2, d), Some(0.9));
        assert_eq!(m2.len(), n);
        assert!(m2.iter().all(|&(i, j)| perm[i] == j));
    }

    #[test]
    fn both_ways_matches_are_the_union_of_each_sides_nearest_neighbours() {
        let mut rng = Rng::new(2);
        let d = 8;
        let (n, m) = (300, 200);
        let a: Vec<f32> = (0..n * d).map(|_| rng.normal() as f32).collect();
        let b: Vec<f32> = (0..m * d).map(|_| rng.normal() as f32).collect();
        let nn = nearest(&a, &b, d);
        let both = both_ways_matches(&nn);
        let mutual = mutual_matches(&nn, None);
        // A's n pairs and B's m pairs overlap in exactly the mutual ones.
        assert_eq!(both.len(), n + m - mutual.len());
        assert!(both.windows(2).all(|w| w[0] < w[1]), "sorted, each once");
        assert!(mutual.iter().all(|p| both.binary_search(p).is_ok()));
        assert!((0..n).all(|i| both.binary_search(&(i, nn.a_to_b[i].0)).is_ok()));
        assert!((0..m).all(|j| both.binary_search(&(nn.b_to_a[j], j)).is_ok()));
    }
}
