//! Global initialisation from pairwise relative poses, independent of the
//! odometry chain: rotation synchronisation as a convex relaxation (the
//! rotations relaxed to arbitrary 3×3 matrices, the L1 chordal residuals
//! ‖R_j − R_i R_ij‖₁ minimised as a linear programme, each result projected
//! back onto SO(3)), then L1 translation averaging with the rotations fixed
//! (‖t_j − t_i − R_i t_ij‖₁, again an LP). Both LPs are solved with
//! clarabel. The L1 norm makes a few wrong edges cost linearly, not
//! quadratically, so they do not bend the solution (Hartley et al. 2011;
//! Wilson & Snavely 2014 for L1 translations). Poses not connected to the
//! anchor are left out (None).
//!
//! Cost: two LPs with 9·(poses + edges) and 3·(poses + edges) variables;
//! interior-point time grows roughly linearly in the edges for pose graphs.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// A relative pose between nodes: `T_j = T_i · relative`.
#[derive(Debug, Clone, Copy)]
pub struct RelativeEdge {
    pub i: usize,
    pub j: usize,
    pub relative: Isometry3<f64>,
    pub weight: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct InitSummary {
    pub nodes: usize,
    pub connected: usize,
    pub edges: usize,
    pub rotation_seconds: f64,
    pub translation_seconds: f64,
    /// Median and maximum angle between R_j and R_i R_ij after projection (degrees).
    pub rotation_residual_median_deg: f64,
    pub rotation_residual_max_deg: f64,
    pub translation_residual_median_m: f64,
}

/// Nodes reachable from `anchor` over `edges`.
fn component(n: usize, edges: &[RelativeEdge], anchor: usize) -> Vec<bool> {
    let mut adj = vec![Vec::new(); n];
    for e in edges {
        adj[e.i].push(e.j);
        adj[e.j].push(e.i);
    }
    let mut seen = vec![false; n];
    let mut stack = vec![anchor];
    seen[anchor] = true;
    while let Some(v) = stack.pop() {
        for &w in &adj[v] {
            if !seen[w] {
                seen[w] = true;
                stack.push(w);
            }
        }
    }
    seen
}

/// One L1 residual row: (coefficients over unknowns, constant, weight).
type L1Row = (Vec<(usize, f64)>, f64, f64);

/// Minimise Σ_e w_e ‖residual_e‖₁ where each residual entry is affine in
/// the unknowns: rows of (coefficients over unknowns, constant).
fn l1_lp(n_vars: usize, rows: &[L1Row]) -> Result<Vec<f64>, String> {
    // Variables: unknowns, then one slack per residual entry.
    let m = rows.len();
    let nv = n_vars + m;
    let (mut ii, mut jj, mut vv) = (Vec::new(), Vec::new(), Vec::new());
    let mut b = Vec::with_capacity(2 * m);
    for (r, (coef, c, _)) in rows.iter().enumerate() {
        // coef·x + c − s ≤ 0  and  −coef·x − c − s ≤ 0.
        for (sign, row) in [(1.0, 2 * r), (-1.0, 2 * r + 1)] {
            for &(v, a) in coef {
                ii.push(row);
                jj.push(v);
                vv.push(sign * a);
            }
            ii.push(row);
            jj.push(n_vars + r);
            vv.push(-1.0);
            b.push(-sign * c);
        }
    }
    let a = CscMatrix::new_from_triplets(2 * m, nv, ii, jj, vv);
    let p = CscMatrix::<f64>::zeros((nv, nv));
    let mut q = vec![0.0; nv];
    for (r, (_, _, w)) in rows.iter().enumerate() {
        q[n_vars + r] = *w;
    }
    let settings =
        DefaultSettingsBuilder::default().verbose(false).max_iter(200).build().map_err(|e| format!("{e:?}"))?;
    let cones = [NonnegativeConeT(2 * m)];
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).map_err(|e| format!("clarabel: {e:?}"))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(solver.solution.x[..n_vars].to_vec()),
        s => Err(format!("clarabel LP status {s:?}")),
    }
}

/// The nearest rotation (Frobenius) to a 3×3 matrix.
pub fn project_to_so3(m: &Matrix3<f64>) -> Rotation3<f64> {
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    Rotation3::from_matrix_unchecked(u * d * vt)
}

/// Each node's pose (None outside the anchor's component) and the summary.
pub type GlobalPoses = (Vec<Option<Isometry3<f64>>>, InitSummary);

/// Global poses of `n` nodes from relative edges, node `anchor` held at `anchor_pose`.
pub fn global_poses(
    n: usize,
    edges: &[RelativeEdge],
    anchor: usize,
    anchor_pose: Isometry3<f64>,
) -> Result<GlobalPoses, String> {
    let inside = component(n, edges, anchor);
    let edges: Vec<&RelativeEdge> = edges.iter().filter(|e| inside[e.i] && inside[e.j] && e.i != e.j).collect();
    // Unknown index of each node (anchor and outside nodes: none).
    let mut var = vec![usize::MAX; n];
    let mut nu = 0;
    for v in 0..n {
        if inside[v] && v != anchor {
            var[v] = nu;
            nu += 1;
        }
    }
    let r0 = anchor_pose.rotation.to_rotation_matrix().into_inner();
    // Rotations: unknown R_v as 9 entries (row-major) at 9·var[v].
    let t = Instant::now();
    let mut rows = Vec::with_capacity(9 * edges.len());
    for e in &edges {
        let rij = e.relative.rotation.to_rotation_matrix().into_inner();
        for a in 0..3 {
            for bcol in 0..3 {
                // R_j[a,b] − Σ_c R_i[a,c] R_ij[c,b].
                let mut coef = Vec::with_capacity(4);
                let mut c0 = 0.0;
                if e.j == anchor {
                    c0 += r0[(a, bcol)];
                } else {
                    coef.push((9 * var[e.j] + 3 * a + bcol, 1.0));
                }
                for c in 0..3 {
                    if e.i == anchor {
                        c0 -= r0[(a, c)] * rij[(c, bcol)];
                    } else {
                        coef.push((9 * var[e.i] + 3 * a + c, -rij[(c, bcol)]));
                    }
                }
                rows.push((coef, c0, e.weight));
            }
        }
    }
    let mut rot: Vec<Option<Rotation3<f64>>> = vec![None; n];
    rot[anchor] = Some(Rotation3::from_matrix_unchecked(r0));
    if nu > 0 {
        let x = l1_lp(9 * nu, &rows)?;
        for v in 0..n {
            if var[v] != usize::MAX {
                let m = Matrix3::from_row_slice(&x[9 * var[v]..9 * var[v] + 9]);
                rot[v] = Some(project_to_so3(&m));
            }
        }
    }
    let rotation_seconds = t.elapsed().as_secs_f64();
    // Translations with the rotations fixed: t_j − t_i − R_i t_ij.
    let t = Instant::now();
    let t0 = anchor_pose.translation.vector;
    let mut rows = Vec::with_capacity(3 * edges.len());
    for e in &edges {
        let ri = rot[e.i].expect("inside");
        let rt = ri * e.relative.translation.vector;
        for a in 0..3 {
            let mut coef = Vec::with_capacity(2);
            let mut c0 = -rt[a];
            if e.j == anchor {
                c0 += t0[a];
            } else {
                coef.push((3 * var[e.j] + a, 1.0));
            }
            if e.i == anchor {
                c0 -= t0[a];
            } else {
                coef.push((3 * var[e.i] + a, -1.0));
            }
            rows.push((coef, c0, e.weight));
        }
    }
    let mut poses: Vec<Option<Isometry3<f64>>> = vec![None; n];
    poses[anchor] = Some(anchor_pose);
    if nu > 0 {
        let x = l1_lp(3 * nu, &rows)?;
        for v in 0..n {
            if var[v] != usize::MAX {
                let tv = Vector3::new(x[3 * var[v]], x[3 * var[v] + 1], x[3 * var[v] + 2]);
                poses[v] = Some(Isometry3::from_parts(
                    Translation3::from(tv),
                    UnitQuaternion::from_rotation_matrix(&rot[v].unwrap()),
                ));
            }
        }
    }
    let translation_seconds = t.elapsed().as_secs_f64();
    let mut rres: Vec<f64> = Vec::with_capacity(edges.len());
    let mut tres: Vec<f64> = Vec::with_capacity(edges.len());
    for e in &edges {
        let (pi, pj) = (poses[e.i].unwrap(), poses[e.j].unwrap());
        let d = (pi * e.relative).inverse() * pj;
        rres.push(d.rotation.angle().to_degrees());
        tres.push(d.translation.vector.norm());
    }
    let med = |v: &mut Vec<f64>| -> f64 {
        if v.is_empty() {
            return 0.0;
        }
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    let summary = InitSummary {
        nodes: n,
        connected: inside.iter().filter(|&&b| b).count(),
        edges: edges.len(),
        rotation_seconds,
        translation_seconds,
        rotation_residual_max_deg: rres.iter().cloned().fold(0.0, f64::max),
        rotation_residual_median_deg: med(&mut rres),
        translation_residual_median_m: med(&mut tres),
    };
    Ok((poses, summary))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;

    #[test]
    fn recovers_a_loop_despite_a_wrong_edge() {
        let mut rng = Rng::new(3);
        let n = 12;
        let truth: Vec<Isometry3<f64>> = (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                Isometry3::from_parts(
                    Translation3::new(2.0 * a.cos(), 2.0 * a.sin(), 0.0),
                    UnitQuaternion::from_scaled_axis(Vector3::new(0.1 * rng.normal(), 0.1 * rng.normal(), a)),
                )
            })
            .collect();
        let mut edges = Vec::new();
        for i in 0..n {
            for d in 1..=3 {
                let j = (i + d) % n;
                let noise = Isometry3::from_parts(
                    Translation3::new(0.005 * rng.normal(), 0.005 * rng.normal(), 0.005 * rng.normal()),
                    UnitQuaternion::from_scaled_axis(Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.003),
                );
                edges.push(RelativeEdge { i, j, relative: truth[i].inverse() * truth[j] * noise, weight: 1.0 });
            }
        }
        // A wrong loop closure: 90° and 1.5 m off.
        edges.push(RelativeEdge {
            i: 0,
            j: 6,
            relative: Isometry3::from_parts(
                Translation3::new(1.5, 0.0, 0.0),
                UnitQuaternion::from_scaled_axis(Vector3::z() * 1.5),
            ),
            weight: 1.0,
        });
        let (poses, s) = global_poses(n + 1, &edges, 0, truth[0]).unwrap();
        assert!(poses[n].is_none(), "an unconnected node has no pose");
        assert_eq!(s.connected, n);
        for (p, t) in poses.iter().zip(&truth) {
            let d = p.unwrap().inverse() * t;
            assert!(d.translation.vector.norm() < 0.03, "{}", d.translation.vector.norm());
            assert!(d.rotation.angle() < 0.01);
        }
        assert!(s.rotation_residual_max_deg > 45.0, "the wrong edge stays unexplained: {s:?}");
    }

    #[test]
    fn projection_gives_the_nearest_rotation() {
        let r = Rotation3::from_scaled_axis(Vector3::new(0.3, -0.2, 1.0));
        let noisy = r.into_inner() + Matrix3::new(0.01, -0.02, 0.0, 0.0, 0.015, 0.01, -0.01, 0.0, 0.02);
        let p = project_to_so3(&noisy);
        assert!((p.into_inner().determinant() - 1.0).abs() < 1e-12);
        assert!(p.angle_to(&r) < 0.03);
    }
}
