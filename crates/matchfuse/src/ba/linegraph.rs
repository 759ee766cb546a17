//! Pose-graph optimisation with a line process over the loop closures
//! (Choi, Zhou & Koltun, *Robust reconstruction of indoor scenes*, CVPR
//! 2015): every cycle of the graph is checked at once. Odometry edges are
//! always on; each loop-closure edge `(i, j)` carries a weight
//! `l ∈ [0, 1]`, and the energy
//!
//! ```text
//! E(T, l) = Σ_odometry w·f(T) + Σ_loops w·( l·f(T) + μ·(√l − 1)² )
//! ```
//!
//! is minimised alternately: Gauss–Newton on the poses with the weights
//! fixed, then each weight in closed form, `√l = μ / (μ + f)`. An edge's
//! `f` is the mean squared displacement of its points by the discrepancy
//! between the edge's transform and the poses' (`ξᵀ Λ ξ`, Λ the edge's
//! information matrix divided by its point count), so `μ = scale²` means
//! that an edge whose points are displaced by `scale` (RMS) ends at
//! `l = 1/4`, the prune threshold: edges below it are switched off. A wrong
//! loop closure that no cycle through the odometry and the other closures
//! supports keeps a large `f` and is switched off; a correct one, sharing
//! the drift of its loop with the odometry, keeps `l` near 1.
//!
//! Cost per iteration: O(edges · 36) to linearise and a dense 6·poses
//! Cholesky (poses are fragments: tens, not thousands).

use nalgebra::{DMatrix, DVector, Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// A relative pose measurement: `T_j = T_i · relative` (maps j's frame into i's).
#[derive(Debug, Clone, Copy)]
pub struct GraphEdge {
    pub i: usize,
    pub j: usize,
    pub relative: Isometry3<f64>,
    /// Mean of `GᵀG` over the edge's points in j's frame, `G = [I | −[p]×]`:
    /// `ξᵀ Λ ξ` is the mean squared displacement of those points by the
    /// small motion `ξ = (t, ω)`.
    pub information: Matrix6<f64>,
    /// The edge's weight against the others (its support).
    pub weight: f64,
    /// A loop closure (carries a line-process weight); odometry edges are fixed on.
    pub switchable: bool,
}

/// The line process's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LineProcessParams {
    /// RMS displacement (m) at which a loop closure's weight falls to the
    /// prune threshold (`μ = scale²`).
    pub scale_m: f64,
    /// Loop closures whose final weight is below this are switched off.
    pub prune_below: f64,
    /// Alternations at most.
    pub max_iterations: usize,
}

impl Default for LineProcessParams {
    fn default() -> Self {
        LineProcessParams { scale_m: 0.05, prune_below: 0.25, max_iterations: 100 }
    }
}

/// The optimised graph.
#[derive(Debug, Clone)]
pub struct LineProcessResult {
    pub poses: Vec<Isometry3<f64>>,
    /// Per edge: its final line-process weight (1 for odometry edges).
    pub line: Vec<f64>,
    /// Per edge: the RMS displacement of its points at the final poses (m).
    pub residual_m: Vec<f64>,
    pub iterations: usize,
}

impl LineProcessResult {
    /// Whether edge `k` stays on.
    pub fn kept(&self, k: usize, p: &LineProcessParams) -> bool {
        self.line[k] >= p.prune_below
    }
}

/// The discrepancy `(t, ω)` of an edge at the given poses: the motion that
/// takes j's points from where the edge puts them to where the poses do.
fn discrepancy(e: &GraphEdge, ti: &Isometry3<f64>, tj: &Isometry3<f64>) -> Vector6<f64> {
    let d = e.relative.inverse() * ti.inverse() * tj;
    let w = d.rotation.scaled_axis();
    let t = d.translation.vector;
    Vector6::new(t.x, t.y, t.z, w.x, w.y, w.z)
}

fn perturb(t: &Isometry3<f64>, k: usize, h: f64) -> Isometry3<f64> {
    let mut v = Vector6::zeros();
    v[k] = h;
    let step = Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        UnitQuaternion::from_scaled_axis(Vector3::new(v[3], v[4], v[5])),
    );
    step * t
}

/// `f` of an edge: the mean squared displacement of its points.
fn energy(e: &GraphEdge, poses: &[Isometry3<f64>]) -> f64 {
    let xi = discrepancy(e, &poses[e.i], &poses[e.j]);
    (xi.transpose() * e.information * xi)[(0, 0)].max(0.0)
}

/// Optimise `start` (world_from_node) over `edges`, holding `anchor` fixed.
/// Nodes no edge reaches keep their start.
pub fn optimise(
    start: &[Isometry3<f64>],
    anchor: usize,
    edges: &[GraphEdge],
    p: &LineProcessParams,
) -> LineProcessResult {
    let n = start.len();
    let mu = p.scale_m * p.scale_m;
    let mut poses = start.to_vec();
    let mut line: Vec<f64> = vec![1.0; edges.len()];
    // Each node's column block in the system (the anchor has none).
    let col: Vec<Option<usize>> = {
        let mut c = 0;
        (0..n)
            .map(|k| {
                (k != anchor).then(|| {
                    c += 1;
                    6 * (c - 1)
                })
            })
            .collect()
    };
    let dim = 6 * n.saturating_sub(1);
    let mut iterations = 0;
    let update_line = |poses: &[Isometry3<f64>], line: &mut [f64]| {
        for (k, e) in edges.iter().enumerate() {
            if e.switchable {
                let s = mu / (mu + energy(e, poses));
                line[k] = s * s;
            }
        }
    };
    update_line(&poses, &mut line);
    for _ in 0..p.max_iterations {
        iterations += 1;
        // Gauss–Newton on the poses with the line weights fixed; each
        // edge's residual is `L ξ` (L the Cholesky factor of Λ), its
        // Jacobian by central differences of ξ under left perturbations.
        let mut h = DMatrix::<f64>::zeros(dim, dim);
        let mut g = DVector::<f64>::zeros(dim);
        for (k, e) in edges.iter().enumerate() {
            let w = e.weight * line[k];
            if w <= 0.0 || e.i == e.j {
                continue;
            }
            let xi = discrepancy(e, &poses[e.i], &poses[e.j]);
            let mut jac = [Matrix6::<f64>::zeros(), Matrix6::<f64>::zeros()];
            const H: f64 = 1e-6;
            for d in 0..6 {
                let ci = (discrepancy(e, &perturb(&poses[e.i], d, H), &poses[e.j])
                    - discrepancy(e, &perturb(&poses[e.i], d, -H), &poses[e.j]))
                    / (2.0 * H);
                let cj = (discrepancy(e, &poses[e.i], &perturb(&poses[e.j], d, H))
                    - discrepancy(e, &poses[e.i], &perturb(&poses[e.j], d, -H)))
                    / (2.0 * H);
                jac[0].set_column(d, &ci);
                jac[1].set_column(d, &cj);
            }
            let nodes = [e.i, e.j];
            for a in 0..2 {
                let Some(ca) = col[nodes[a]] else { continue };
                let ja_l = jac[a].transpose() * e.information * w;
                let mut gv = g.rows_mut(ca, 6);
                gv += ja_l * xi;
                for b in 0..2 {
                    let Some(cb) = col[nodes[b]] else { continue };
                    let blk = ja_l * jac[b];
                    let mut v = h.view_mut((ca, cb), (6, 6));
                    v += blk;
                }
            }
        }
        // A node no weighted edge touches has an empty block: hold it.
        for k in 0..dim {
            if h[(k, k)] <= 0.0 {
                h[(k, k)] = 1.0;
            }
            h[(k, k)] *= 1.0 + 1e-9;
        }
        let Some(c) = h.clone().cholesky() else { break };
        let dx = c.solve(&(-&g));
        for (k, pose) in poses.iter_mut().enumerate() {
            let Some(ck) = col[k] else { continue };
            let v = dx.rows(ck, 6);
            let step = Isometry3::from_parts(
                Translation3::new(v[0], v[1], v[2]),
                UnitQuaternion::from_scaled_axis(Vector3::new(v[3], v[4], v[5])),
            );
            *pose = step * *pose;
        }
        let before = line.clone();
        update_line(&poses, &mut line);
        let change = line.iter().zip(&before).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        if dx.amax() < 1e-7 && change < 1e-6 {
            break;
        }
    }
    let residual_m = edges.iter().map(|e| energy(e, &poses).sqrt()).collect();
    LineProcessResult { poses, line, residual_m, iterations }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(points: &[Vector3<f64>]) -> Matrix6<f64> {
        crate::registration::groundtruth::information(points) / points.len() as f64
    }

    /// A ring of eight nodes 1 m apart, odometry with a small drift, true
    /// loop closures and one wrong one (1 m off): the wrong one is switched
    /// off, the true ones stay on, and the poses come back near the truth.
    #[test]
    fn a_wrong_loop_closure_is_switched_off_and_true_ones_kept() {
        let n = 8;
        let truth: Vec<Isometry3<f64>> = (0..n)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / n as f64;
                Isometry3::from_parts(
                    Translation3::new(2.0 * a.cos(), 2.0 * a.sin(), 0.0),
                    UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, a)),
                )
            })
            .collect();
        let pts: Vec<Vector3<f64>> =
            (0..27).map(|k| Vector3::new((k % 3) as f64 - 1.0, ((k / 3) % 3) as f64 - 1.0, (k / 9) as f64)).collect();
        let lam = info(&pts);
        let drift = Isometry3::from_parts(
            Translation3::new(0.01, -0.008, 0.004),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.002, -0.001, 0.004)),
        );
        let rel = |i: usize, j: usize| truth[i].inverse() * truth[j];
        let mut edges = Vec::new();
        for k in 0..n - 1 {
            edges.push(GraphEdge {
                i: k,
                j: k + 1,
                relative: rel(k, k + 1) * drift,
                information: lam,
                weight: 2.0,
                switchable: false,
            });
        }
        for &(i, j) in &[(0usize, 7usize), (1, 6), (2, 5)] {
            edges.push(GraphEdge { i, j, relative: rel(i, j), information: lam, weight: 1.0, switchable: true });
        }
        let wrong = Isometry3::from_parts(
            Translation3::new(1.0, 0.3, 0.0),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.5)),
        );
        edges.push(GraphEdge {
            i: 0,
            j: 4,
            relative: rel(0, 4) * wrong,
            information: lam,
            weight: 4.0,
            switchable: true,
        });
        let mut start = vec![truth[0]];
        for k in 0..n - 1 {
            let next = start[k] * edges[k].relative;
            start.push(next);
        }
        let p = LineProcessParams::default();
        let r = optimise(&start, 0, &edges, &p);
        let last = edges.len() - 1;
        assert!(!r.kept(last, &p), "wrong edge kept: l = {}", r.line[last]);
        for k in n - 1..last {
            assert!(r.kept(k, &p) && r.line[k] > 0.8, "true edge {k} weight {}", r.line[k]);
        }
        // The chain drifted by several centimetres at its far end; the closures
        // (weighted half as much as the links) pull it about halfway back.
        let err = |poses: &[Isometry3<f64>]| {
            poses
                .iter()
                .zip(&truth)
                .map(|(a, b)| (a.translation.vector - b.translation.vector).norm())
                .fold(0.0, f64::max)
        };
        assert!(err(&start) > 0.04, "start error {}", err(&start));
        assert!(err(&r.poses) < 0.6 * err(&start), "{} vs {}", err(&r.poses), err(&start));
        assert_eq!(r.poses[0], truth[0]);
    }

    /// Consistent edges only: nothing is switched off and the truth is a fixed point.
    #[test]
    fn consistent_graph_keeps_every_edge_and_the_truth() {
        let truth: Vec<Isometry3<f64>> = (0..4)
            .map(|k| Isometry3::from_parts(Translation3::new(k as f64, 0.0, 0.0), UnitQuaternion::identity()))
            .collect();
        let lam = info(&[Vector3::new(0.0, 0.0, 1.0), Vector3::new(1.0, 0.0, 1.0), Vector3::new(0.0, 1.0, 2.0)]);
        let e = |i: usize, j: usize, s: bool| GraphEdge {
            i,
            j,
            relative: truth[i].inverse() * truth[j],
            information: lam,
            weight: 1.0,
            switchable: s,
        };
        let edges = vec![e(0, 1, false), e(1, 2, false), e(2, 3, false), e(0, 2, true), e(1, 3, true)];
        let r = optimise(&truth, 0, &edges, &LineProcessParams::default());
        assert!(r.line.iter().all(|&l| (l - 1.0).abs() < 1e-9), "{:?}", r.line);
        for (a, b) in r.poses.iter().zip(&truth) {
            assert!((a.translation.vector - b.translation.vector).norm() < 1e-9);
        }
    }
}
