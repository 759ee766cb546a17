//! Sparse bundle adjustment on faer: fragment poses (world_from_fragment,
//! se(3) increments) and landmark points are the unknowns; every
//! observation says "landmark `l` is at `point` in fragment `k`", residual
//! `(T_k · point − X_l) / σ` (3-D point-to-point, whitened by the
//! observation's depth-noise σ). Robust kernels (Huber, Cauchy,
//! Geman–McClure) by iteratively reweighted least squares inside
//! Levenberg–Marquardt. Landmarks are eliminated by a Schur complement
//! (their 3×3 blocks are multiples of the identity, so the inverse is a
//! scalar); the reduced pose system is solved with faer's sparse Cholesky,
//! its symbolic analysis (AMD ordering, elimination tree, supernodes) done
//! once per problem structure and reused every iteration. The gauge is
//! fixed by holding poses marked `fixed` (the first fragment).
//!
//! Cost per iteration: O(observations + Σ_landmarks obs²·36) to linearise
//! and build the Schur complement, plus the sparse factorisation of the
//! 6·poses system (its fill depends on the pose graph, not on landmarks).

pub mod init;
pub mod linegraph;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, MatMut, Par, Side, Spec};
use nalgebra::{Isometry3, Matrix3, Matrix6, Matrix6x3, Translation3, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::time::Instant;

/// One observation of a landmark in a pose's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    pub pose: usize,
    pub landmark: usize,
    /// The landmark's position measured in the pose's frame.
    pub point: Vector3<f64>,
    /// Standard deviation of the measurement per axis (metres).
    pub sigma: f64,
}

/// A bundle-adjustment problem.
#[derive(Debug, Clone, Default)]
pub struct Problem {
    /// world_from_pose.
    pub poses: Vec<Isometry3<f64>>,
    /// Poses held constant (the gauge).
    pub fixed: Vec<bool>,
    pub landmarks: Vec<Vector3<f64>>,
    pub observations: Vec<Observation>,
}

/// Robust kernels ρ(s) of the squared whitened residual s = ‖e‖² (the config's enum).
pub use crate::config::pipeline::RobustKernel as Kernel;

impl Kernel {
    /// (ρ(s), ρ'(s)) with scale δ.
    pub fn eval(self, s: f64, delta: f64) -> (f64, f64) {
        let d2 = delta * delta;
        match self {
            Kernel::Squared => (s, 1.0),
            Kernel::Huber => {
                if s <= d2 {
                    (s, 1.0)
                } else {
                    let r = s.sqrt();
                    (2.0 * delta * r - d2, delta / r)
                }
            }
            Kernel::Cauchy => (d2 * (s / d2).ln_1p(), 1.0 / (1.0 + s / d2)),
            Kernel::GemanMcclure => (d2 * s / (d2 + s), d2 * d2 / ((d2 + s) * (d2 + s))),
        }
    }
}

/// Solver settings (the config's `ba:` section).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaParams {
    /// `squared`, `huber`, `cauchy` or `geman_mcclure`. Default `cauchy`.
    pub kernel: Kernel,
    /// Kernel scale δ in whitened units (σ). Default 3.
    pub kernel_scale: f64,
    /// Levenberg–Marquardt iterations at most. Default 50.
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the cost by less than this fraction. Default 1e-7.
    pub function_tolerance: f64,
    /// Stop when the step is shorter than this (relative to the parameters). Default 1e-9.
    pub parameter_tolerance: f64,
    /// Initial damping (relative to the diagonal). Default 1e-4.
    pub initial_lambda: f64,
}

impl BaParams {
    /// The solver's settings from the pipeline's `ba` section (the rest at their defaults).
    pub fn from_config(cfg: &crate::config::pipeline::BaConfig) -> Self {
        BaParams {
            kernel: cfg.kernel,
            kernel_scale: cfg.kernel_scale,
            max_iterations: cfg.max_iterations,
            ..Default::default()
        }
    }
}

impl Default for BaParams {
    fn default() -> Self {
        BaParams {
            kernel: Kernel::Cauchy,
            kernel_scale: 3.0,
            max_iterations: 50,
            function_tolerance: 1e-7,
            parameter_tolerance: 1e-9,
            initial_lambda: 1e-4,
        }
    }
}

/// Why a solve stopped (serialised as the words of its `Display`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Termination {
    #[serde(rename = "nothing to optimise")]
    NothingToOptimise,
    #[serde(rename = "maximum iterations")]
    MaxIterations,
    #[serde(rename = "system not positive definite")]
    NotPositiveDefinite,
    #[serde(rename = "function tolerance")]
    FunctionTolerance,
    #[serde(rename = "parameter tolerance")]
    ParameterTolerance,
    #[serde(rename = "no step lowers the cost")]
    NoDescent,
}

impl std::fmt::Display for Termination {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Termination::NothingToOptimise => "nothing to optimise",
            Termination::MaxIterations => "maximum iterations",
            Termination::NotPositiveDefinite => "system not positive definite",
            Termination::FunctionTolerance => "function tolerance",
            Termination::ParameterTolerance => "parameter tolerance",
            Termination::NoDescent => "no step lowers the cost",
        })
    }
}

/// What a solve did.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Summary {
    pub initial_cost: f64,
    pub final_cost: f64,
    /// Linearisations (accepted + rejected steps).
    pub iterations: usize,
    pub accepted: usize,
    pub termination: Termination,
    pub seconds: f64,
    pub symbolic_seconds: f64,
    pub seconds_per_iteration: f64,
    pub poses: usize,
    pub landmarks: usize,
    pub observations: usize,
}

/// Whitened residual of one observation.
#[inline]
pub fn residual(p: &Isometry3<f64>, x: &Vector3<f64>, o: &Observation) -> Vector3<f64> {
    (p * nalgebra::Point3::from(o.point) - nalgebra::Point3::from(*x)) / o.sigma
}

/// Jacobians of [`residual`]: with respect to the pose increment δ = (ρ, φ)
/// applied as T ← [exp(φ) | ρ] · T, and with respect to the landmark.
#[inline]
pub fn jacobians(p: &Isometry3<f64>, o: &Observation) -> (nalgebra::Matrix3x6<f64>, Matrix3<f64>) {
    let q = (p * nalgebra::Point3::from(o.point)).coords;
    let mut jp = nalgebra::Matrix3x6::zeros();
    jp.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
    jp.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-q.cross_matrix()));
    (jp / o.sigma, -Matrix3::identity() / o.sigma)
}

/// Apply a pose increment δ = (ρ, φ): T ← [exp(φ) | ρ] · T.
pub fn apply_increment(p: &Isometry3<f64>, d: &Vector6<f64>) -> Isometry3<f64> {
    let r = UnitQuaternion::from_scaled_axis(Vector3::new(d[3], d[4], d[5]));
    let inc = Isometry3::from_parts(Translation3::new(d[0], d[1], d[2]), r);
    inc * p
}

impl Problem {
    /// Total robust cost ½ Σ ρ(‖e‖²).
    pub fn cost(&self, k: Kernel, delta: f64) -> f64 {
        0.5 * self
            .observations
            .iter()
            .map(|o| k.eval(residual(&self.poses[o.pose], &self.landmarks[o.landmark], o).norm_squared(), delta).0)
            .sum::<f64>()
    }

    /// Check indices and values; an error names the first bad observation.
    pub fn validate(&self) -> Result<(), String> {
        if self.fixed.len() != self.poses.len() {
            return Err(format!("{} fixed flags for {} poses", self.fixed.len(), self.poses.len()));
        }
        for (i, o) in self.observations.iter().enumerate() {
            if o.pose >= self.poses.len() || o.landmark >= self.landmarks.len() {
                return Err(format!(
                    "observation {i} refers to pose {} / landmark {} out of range",
                    o.pose, o.landmark
                ));
            }
            if !(o.sigma > 0.0 && o.sigma.is_finite() && o.point.iter().all(|v| v.is_finite())) {
                return Err(format!("observation {i} has sigma {} or a non-finite point", o.sigma));
            }
        }
        Ok(())
    }
}

/// The structure of the reduced (Schur complement) pose system, computed
/// once and reused by every iteration.
struct Structure {
    /// Free pose index of each pose (None = fixed).
    free: Vec<Option<usize>>,
    n_free: usize,
    /// Observations of each landmark (indices into `observations`), free-pose ones and all.
    by_landmark: Vec<Vec<usize>>,
    /// For each landmark, block ids of its (free a, free b) observation pairs with a ≥ b, in the order they are visited.
    pair_blocks: Vec<Vec<u32>>,
    /// Block (row pose, col pose) of each block id, row ≥ col.
    blocks: Vec<(usize, usize)>,
    /// CSC slot of each block's 36 entries (u32::MAX for the strict upper triangle of diagonal blocks).
    slots: Vec<[u32; 36]>,
    symbolic: SymbolicSparseColMat<usize>,
    cholesky: SymbolicCholesky<usize>,
}

fn analyse(p: &Problem) -> Result<Structure, String> {
    let mut free = vec![None; p.poses.len()];
    let mut n_free = 0;
    for (i, f) in p.fixed.iter().enumerate() {
        if !f {
            free[i] = Some(n_free);
            n_free += 1;
        }
    }
    let mut by_landmark = vec![Vec::new(); p.landmarks.len()];
    for (i, o) in p.observations.iter().enumerate() {
        by_landmark[o.landmark].push(i);
    }
    let mut index: HashMap<(usize, usize), u32> = HashMap::new();
    let mut blocks: Vec<(usize, usize)> = Vec::new();
    let mut block_id = |a: usize, b: usize, blocks: &mut Vec<(usize, usize)>| -> u32 {
        let key = (a.max(b), a.min(b));
        *index.entry(key).or_insert_with(|| {
            blocks.push(key);
            (blocks.len() - 1) as u32
        })
    };
    for f in 0..n_free {
        block_id(f, f, &mut blocks);
    }
    let mut pair_blocks = Vec::with_capacity(p.landmarks.len());
    for obs in &by_landmark {
        let fr: Vec<usize> = obs.iter().filter_map(|&i| free[p.observations[i].pose]).collect();
        let mut ids = Vec::with_capacity(fr.len() * (fr.len() + 1) / 2);
        for a in 0..fr.len() {
            for b in 0..=a {
                ids.push(block_id(fr[a], fr[b], &mut blocks));
            }
        }
        pair_blocks.push(ids);
    }
    // Lower-triangle CSC of the 6·n_free system.
    let n = 6 * n_free;
    let mut cols: Vec<Vec<usize>> = vec![Vec::new(); n];
    for &(r, c) in &blocks {
        for j in 0..6 {
            for i in 0..6 {
                let (row, col) = (6 * r + i, 6 * c + j);
                if row >= col {
                    cols[col].push(row);
                }
            }
        }
    }
    let mut col_ptr = Vec::with_capacity(n + 1);
    let mut row_idx = Vec::new();
    col_ptr.push(0usize);
    for c in cols.iter_mut() {
        c.sort_unstable();
        row_idx.extend_from_slice(c);
        col_ptr.push(row_idx.len());
    }
    let slots: Vec<[u32; 36]> = blocks
        .iter()
        .map(|&(r, c)| {
            let mut s = [u32::MAX; 36];
            for j in 0..6 {
                for i in 0..6 {
                    let (row, col) = (6 * r + i, 6 * c + j);
                    if row >= col {
                        let seg = &row_idx[col_ptr[col]..col_ptr[col + 1]];
                        let k = seg.binary_search(&row).expect("row in pattern");
                        s[j * 6 + i] = (col_ptr[col] + k) as u32;
                    }
                }
            }
            s
        })
        .collect();
    let symbolic = SymbolicSparseColMat::<usize>::new_checked(n, n, col_ptr, None, row_idx);
    let cholesky = factorize_symbolic_cholesky(
        symbolic.as_ref(),
        Side::Lower,
        SymmetricOrdering::Amd,
        CholeskySymbolicParams::default(),
    )
    .map_err(|e| format!("symbolic Cholesky: {e:?}"))?;
    Ok(Structure { free, n_free, by_landmark, pair_blocks, blocks, slots, symbolic, cholesky })
}

/// The buffers of one Levenberg–Marquardt solve, reused by every iteration:
/// the linearisation (per-pose and per-landmark blocks of JᵀJ and Jᵀe, and
/// each observation's pose–landmark block), the reduced pose system and
/// the factorisation's workspace.
struct Workspace {
    hpp: Vec<Matrix6<f64>>,
    gp: Vec<Vector6<f64>>,
    hll: Vec<f64>,
    gl: Vec<Vector3<f64>>,
    hpl: Vec<Matrix6x3<f64>>,
    /// The reduced system's 6×6 blocks, in `Structure::blocks` order.
    block_vals: Vec<Matrix6<f64>>,
    /// The reduced system's lower triangle in the symbolic CSC pattern.
    values: Vec<f64>,
    l_values: Vec<f64>,
    rhs: Vec<f64>,
    /// The pose step, solved in place from `rhs`.
    dp: Vec<f64>,
    mem: MemBuffer,
    /// The landmarks' right-hand side after the pose step.
    wl: Vec<Vector3<f64>>,
    /// One landmark's (free pose, observation) list.
    fr: Vec<(usize, usize)>,
}

impl Workspace {
    fn new(p: &Problem, st: &Structure) -> Self {
        let nl = p.landmarks.len();
        let req = st
            .cholesky
            .factorize_numeric_llt_scratch::<f64>(Par::Seq, Spec::default())
            .or(st.cholesky.solve_in_place_scratch::<f64>(1, Par::Seq));
        Workspace {
            hpp: vec![Matrix6::zeros(); st.n_free],
            gp: vec![Vector6::zeros(); st.n_free],
            hll: vec![0.0; nl],
            gl: vec![Vector3::zeros(); nl],
            hpl: vec![Matrix6x3::zeros(); p.observations.len()],
            block_vals: vec![Matrix6::zeros(); st.blocks.len()],
            values: vec![0.0; st.symbolic.row_idx().len()],
            l_values: vec![0.0; st.cholesky.len_val()],
            rhs: vec![0.0; 6 * st.n_free],
            dp: vec![0.0; 6 * st.n_free],
            mem: MemBuffer::new(req),
            wl: vec![Vector3::zeros(); nl],
            fr: Vec::new(),
        }
    }

    /// The robustly weighted normal equations' blocks at the current estimate.
    fn linearise(&mut self, p: &Problem, st: &Structure, k: Kernel, delta: f64) {
        self.hpp.iter_mut().for_each(|m| m.fill(0.0));
        self.gp.iter_mut().for_each(|v| v.fill(0.0));
        self.hll.iter_mut().for_each(|v| *v = 0.0);
        self.gl.iter_mut().for_each(|v| v.fill(0.0));
        for (i, o) in p.observations.iter().enumerate() {
            let pose = &p.poses[o.pose];
            let e = residual(pose, &p.landmarks[o.landmark], o);
            let (_, w) = k.eval(e.norm_squared(), delta);
            let inv_s = 1.0 / o.sigma;
            // J_l = −I/σ: H_ll += w/σ², g_l += J_lᵀ w e.
            self.hll[o.landmark] += w * inv_s * inv_s;
            self.gl[o.landmark] -= e * (w * inv_s);
            if let Some(f) = st.free[o.pose] {
                let (jp, _) = jacobians(pose, o);
                let jtw = jp.transpose() * w;
                self.hpp[f] += jtw * jp;
                self.gp[f] += jtw * e;
                self.hpl[i] = jtw * (-inv_s);
            }
        }
    }

    /// The damped Schur complement S = H_pp − H_pl H_ll⁻¹ H_lp into
    /// `values` and b = −g_p + H_pl H_ll⁻¹ g_l into `rhs`.
    fn reduce(&mut self, p: &Problem, st: &Structure, lambda: f64) {
        let Workspace { hpp, gp, hll, gl, hpl, block_vals, values, rhs, fr, .. } = self;
        block_vals.iter_mut().for_each(|m| m.fill(0.0));
        for (f, h) in hpp.iter().enumerate() {
            let mut d = *h;
            for j in 0..6 {
                d[(j, j)] += lambda * h[(j, j)].max(1e-6);
            }
            block_vals[f] = d; // diagonal blocks were created first, in order
        }
        for (f, g) in gp.iter().enumerate() {
            rhs[6 * f..6 * f + 6].copy_from_slice((-g).as_slice());
        }
        for l in 0..hll.len() {
            let inv = 1.0 / (hll[l] * (1.0 + lambda)).max(1e-12);
            fr.clear();
            fr.extend(st.by_landmark[l].iter().filter_map(|&i| st.free[p.observations[i].pose].map(|f| (f, i))));
            let mut id = 0;
            for a in 0..fr.len() {
                let ha = hpl[fr[a].1] * inv;
                let add = ha * gl[l];
                for r in 0..6 {
                    rhs[6 * fr[a].0 + r] += add[r];
                }
                for b in 0..=a {
                    let blk = st.pair_blocks[l][id] as usize;
                    id += 1;
                    let m = ha * hpl[fr[b].1].transpose();
                    let (br, _) = st.blocks[blk];
                    if a != b && fr[a].0 == fr[b].0 {
                        // Two observations in one pose: both off-diagonal terms land on its diagonal block.
                        block_vals[blk] -= m + m.transpose();
                    } else if br == fr[a].0 {
                        block_vals[blk] -= m;
                    } else {
                        block_vals[blk] -= m.transpose();
                    }
                }
            }
        }
        values.iter_mut().for_each(|v| *v = 0.0);
        for (b, m) in block_vals.iter().enumerate() {
            let s = &st.slots[b];
            for j in 0..6 {
                for i in 0..6 {
                    let slot = s[j * 6 + i];
                    if slot != u32::MAX {
                        values[slot as usize] += m[(i, j)];
                    }
                }
            }
        }
    }

    /// The pose step into `dp`: the reduced system factorised and solved;
    /// false when it is not positive definite.
    fn pose_step(&mut self, st: &Structure) -> bool {
        let a = SparseColMatRef::new(st.symbolic.as_ref(), &self.values);
        let llt = st.cholesky.factorize_numeric_llt::<f64>(
            &mut self.l_values,
            a,
            Side::Lower,
            LltRegularization::default(),
            Par::Seq,
            MemStack::new(&mut self.mem),
            Spec::default(),
        );
        let Ok(llt) = llt else { return false };
        self.dp.copy_from_slice(&self.rhs);
        let n = self.dp.len();
        llt.solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(&mut self.dp, n, 1),
            Par::Seq,
            MemStack::new(&mut self.mem),
        );
        true
    }

    /// The problem moved by the pose step `dp` and the landmarks' step
    /// back-substituted from it, dl = H_ll⁻¹ (−g_l − H_lp dp); with the
    /// squared step length and the squared scale of the moved unknowns
    /// (the parameter tolerance compares the two).
    fn apply(&mut self, p: &Problem, st: &Structure, lambda: f64) -> (Problem, f64, f64) {
        let dp = &self.dp;
        for (l, w) in self.wl.iter_mut().enumerate() {
            *w = -self.gl[l];
        }
        for (i, o) in p.observations.iter().enumerate() {
            if let Some(f) = st.free[o.pose] {
                let d = Vector6::from_column_slice(&dp[6 * f..6 * f + 6]);
                self.wl[o.landmark] -= self.hpl[i].transpose() * d;
            }
        }
        let mut trial = p.clone();
        let (mut step2, mut scale2) = (0.0, 0.0);
        for (i, pose) in trial.poses.iter_mut().enumerate() {
            if let Some(f) = st.free[i] {
                let d = Vector6::from_column_slice(&dp[6 * f..6 * f + 6]);
                step2 += d.norm_squared();
                scale2 += pose.translation.vector.norm_squared() + 1.0;
                *pose = apply_increment(pose, &d);
            }
        }
        for (l, x) in trial.landmarks.iter_mut().enumerate() {
            let d = self.wl[l] / (self.hll[l] * (1.0 + lambda)).max(1e-12);
            step2 += d.norm_squared();
            scale2 += x.norm_squared();
            *x += d;
        }
        (trial, step2, scale2)
    }
}

/// Solve in place with Levenberg–Marquardt.
pub fn solve(p: &mut Problem, params: &BaParams) -> Result<Summary, String> {
    p.validate()?;
    let t0 = Instant::now();
    let st = analyse(p)?;
    let symbolic_seconds = t0.elapsed().as_secs_f64();
    let (k, delta) = (params.kernel, params.kernel_scale);
    let mut cost = p.cost(k, delta);
    let mut lambda = params.initial_lambda;
    let mut summary = Summary {
        initial_cost: cost,
        final_cost: cost,
        iterations: 0,
        accepted: 0,
        termination: Termination::MaxIterations,
        seconds: 0.0,
        symbolic_seconds,
        seconds_per_iteration: 0.0,
        poses: p.poses.len(),
        landmarks: p.landmarks.len(),
        observations: p.observations.len(),
    };
    if st.n_free == 0 || p.observations.is_empty() {
        summary.termination = Termination::NothingToOptimise;
        summary.seconds = t0.elapsed().as_secs_f64();
        return Ok(summary);
    }
    let mut ws = Workspace::new(p, &st);
    let mut linearised = false;
    let small_step = |step2: f64, scale2: f64| {
        step2.sqrt() < params.parameter_tolerance * (scale2.sqrt() + params.parameter_tolerance)
    };
    loop {
        if summary.iterations >= params.max_iterations {
            summary.termination = Termination::MaxIterations;
            break;
        }
        summary.iterations += 1;
        if !linearised {
            ws.linearise(p, &st, k, delta);
            linearised = true;
        }
        ws.reduce(p, &st, lambda);
        if !ws.pose_step(&st) {
            lambda *= 10.0;
            if lambda > 1e12 {
                summary.termination = Termination::NotPositiveDefinite;
                break;
            }
            continue;
        };
        let (trial, step2, scale2) = ws.apply(p, &st, lambda);
        let new_cost = trial.cost(k, delta);
        if new_cost.is_finite() && new_cost < cost {
            let decrease = (cost - new_cost) / cost.max(1e-300);
            *p = trial;
            cost = new_cost;
            summary.accepted += 1;
            lambda = (lambda / 3.0).max(1e-12);
            linearised = false;
            if decrease < params.function_tolerance {
                summary.termination = Termination::FunctionTolerance;
                break;
            }
            if small_step(step2, scale2) {
                summary.termination = Termination::ParameterTolerance;
                break;
            }
        } else {
            lambda *= 4.0;
            if small_step(step2, scale2) {
                summary.termination = Termination::ParameterTolerance;
                break;
            }
            if lambda > 1e12 {
                summary.termination = Termination::NoDescent;
                break;
            }
        }
    }
    summary.final_cost = cost;
    summary.seconds = t0.elapsed().as_secs_f64();
    summary.seconds_per_iteration = (summary.seconds - symbolic_seconds) / summary.iterations.max(1) as f64;
    Ok(summary)
}

/// Write the problem as text for the Ceres harness (`tools/bench_ba`):
/// a header line `poses landmarks observations kernel scale`, one line per
/// pose `fixed qw qx qy qz tx ty tz`, per landmark `x y z`, per observation
/// `pose landmark px py pz sigma`.
pub fn write_text(p: &Problem, params: &BaParams, w: &mut dyn std::io::Write) -> std::io::Result<()> {
    let kname = serde_json::to_value(params.kernel).expect("kernel").as_str().unwrap_or("squared").to_string();
    writeln!(
        w,
        "{} {} {} {} {:.17e}",
        p.poses.len(),
        p.landmarks.len(),
        p.observations.len(),
        kname,
        params.kernel_scale
    )?;
    for (pose, f) in p.poses.iter().zip(&p.fixed) {
        let q = pose.rotation.quaternion();
        let t = pose.translation.vector;
        writeln!(
            w,
            "{} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e}",
            *f as u8, q.w, q.i, q.j, q.k, t.x, t.y, t.z
        )?;
    }
    for x in &p.landmarks {
        writeln!(w, "{:.17e} {:.17e} {:.17e}", x.x, x.y, x.z)?;
    }
    for o in &p.observations {
        writeln!(
            w,
            "{} {} {:.17e} {:.17e} {:.17e} {:.17e}",
            o.pose, o.landmark, o.point.x, o.point.y, o.point.z, o.sigma
        )?;
    }
    Ok(())
}

/// Read the text written by [`write_text`]: the problem and its kernel
/// settings. Every number must be finite, every index in range, sigma and
/// the kernel scale positive; errors name the line.
pub fn read_text(text: &str) -> Result<(Problem, Kernel, f64), String> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let mut next = |what: &str| -> Result<(usize, Vec<&str>), String> {
        let (n, l) = lines.next().ok_or_else(|| format!("unexpected end of file: expected {what}"))?;
        Ok((n + 1, l.split_whitespace().collect()))
    };
    let num = |line: usize, v: &str| -> Result<f64, String> {
        v.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("line {line}: `{v}` is not a finite number"))
    };
    let (ln, h) = next("the header `poses landmarks observations kernel scale`")?;
    if h.len() != 5 {
        return Err(format!("line {ln}: expected `poses landmarks observations kernel scale`"));
    }
    let count = |v: &str| v.parse::<usize>().map_err(|_| format!("line {ln}: `{v}` is not a count"));
    let (np, nl, no) = (count(h[0])?, count(h[1])?, count(h[2])?);
    // Each pose, landmark and observation takes a line of at least 16, 6 and
    // 12 bytes: counts the text cannot hold are refused before reading.
    let least = np.saturating_mul(16).saturating_add(nl.saturating_mul(6)).saturating_add(no.saturating_mul(12));
    if least > text.len() {
        return Err(format!(
            "line {ln}: {np} poses, {nl} landmarks and {no} observations cannot fit in {} bytes",
            text.len()
        ));
    }
    let kernel: Kernel = serde_json::from_value(serde_json::Value::String(h[3].to_string()))
        .map_err(|_| format!("line {ln}: kernel `{}`: expected squared, huber, cauchy or geman_mcclure", h[3]))?;
    let scale = num(ln, h[4])?;
    if scale <= 0.0 {
        return Err(format!("line {ln}: kernel scale {scale}: expected a positive number"));
    }
    let mut p = Problem::default();
    for _ in 0..np {
        let (ln, v) = next("a pose line `fixed qw qx qy qz tx ty tz`")?;
        if v.len() != 8 {
            return Err(format!("line {ln}: expected `fixed qw qx qy qz tx ty tz`, found {} values", v.len()));
        }
        let x: Vec<f64> = v.iter().map(|s| num(ln, s)).collect::<Result<_, _>>()?;
        if x[0] != 0.0 && x[0] != 1.0 {
            return Err(format!("line {ln}: fixed flag `{}`: expected 0 or 1", v[0]));
        }
        let q = nalgebra::Quaternion::new(x[1], x[2], x[3], x[4]);
        if (q.norm() - 1.0).abs() > 1e-3 {
            return Err(format!("line {ln}: quaternion of norm {:.6}: expected a unit quaternion", q.norm()));
        }
        p.fixed.push(x[0] != 0.0);
        p.poses.push(Isometry3::from_parts(Translation3::new(x[5], x[6], x[7]), UnitQuaternion::from_quaternion(q)));
    }
    for _ in 0..nl {
        let (ln, v) = next("a landmark line `x y z`")?;
        if v.len() != 3 {
            return Err(format!("line {ln}: expected `x y z`, found {} values", v.len()));
        }
        p.landmarks.push(Vector3::new(num(ln, v[0])?, num(ln, v[1])?, num(ln, v[2])?));
    }
    for _ in 0..no {
        let (ln, v) = next("an observation line `pose landmark px py pz sigma`")?;
        if v.len() != 6 {
            return Err(format!("line {ln}: expected `pose landmark px py pz sigma`, found {} values", v.len()));
        }
        let idx = |s: &str, n: usize, what: &str| {
            s.parse::<usize>()
                .ok()
                .filter(|&i| i < n)
                .ok_or_else(|| format!("line {ln}: {what} `{s}`: expected an index below {n}"))
        };
        let (pose, landmark) = (idx(v[0], np, "pose")?, idx(v[1], nl, "landmark")?);
        let sigma = num(ln, v[5])?;
        if sigma <= 0.0 {
            return Err(format!("line {ln}: sigma {sigma}: expected a positive number"));
        }
        p.observations.push(Observation {
            pose,
            landmark,
            point: Vector3::new(num(ln, v[2])?, num(ln, v[3])?, num(ln, v[4])?),
            sigma,
        });
    }
    if let Ok((ln, _)) = next("") {
        return Err(format!(
            "line {ln}: more lines than the header's {np} poses, {nl} landmarks and {no} observations"
        ));
    }
    p.validate()?;
    Ok((p, kernel, scale))
}

/// Bytes a synthetic problem of these sizes takes (poses, landmarks and
/// their observations, with the solver's per-observation state).
pub fn synthetic_problem_bytes(poses: usize, landmarks: usize, per_landmark: usize) -> usize {
    let obs = landmarks.saturating_mul(per_landmark.saturating_add(1));
    poses.saturating_mul(200).saturating_add(landmarks.saturating_mul(64)).saturating_add(obs.saturating_mul(160))
}

/// A synthetic problem for benchmarks: `poses` on a loop, `landmarks` each
/// seen by `per_landmark` nearby poses (and every 5th also from across the
/// loop), measurement noise of σ, and a start perturbed by ~3 cm / 2°.
pub fn synthetic_problem(poses: usize, landmarks: usize, per_landmark: usize, seed: u64) -> Problem {
    let mut rng = crate::util::rng::Rng::new(seed);
    let truth: Vec<Isometry3<f64>> = (0..poses)
        .map(|i| {
            let a = i as f64 / poses as f64 * std::f64::consts::TAU;
            let r = 2.0 + poses as f64 * 0.01;
            Isometry3::from_parts(
                Translation3::new(r * a.cos(), r * a.sin(), 0.1 * rng.normal()),
                UnitQuaternion::from_scaled_axis(Vector3::new(0.05 * rng.normal(), 0.05 * rng.normal(), a)),
            )
        })
        .collect();
    let mut p = Problem { poses: truth.clone(), fixed: (0..poses).map(|i| i == 0).collect(), ..Default::default() };
    for l in 0..landmarks {
        let k0 = l % poses;
        let x = truth[k0] * nalgebra::Point3::new(rng.normal(), rng.normal(), 2.0 + rng.uniform());
        p.landmarks.push(x.coords + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.05);
        let mut seen: Vec<usize> = (0..per_landmark.max(2)).map(|d| (k0 + d) % poses).collect();
        if l % 5 == 0 {
            seen.push((k0 + poses / 2) % poses);
        }
        seen.sort_unstable();
        seen.dedup();
        for k in seen {
            let sigma = 0.005 + 0.002 * rng.uniform();
            let local = truth[k].inverse() * x;
            let point = local.coords + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sigma;
            p.observations.push(Observation { pose: k, landmark: l, point, sigma });
        }
    }
    for (i, pose) in p.poses.iter_mut().enumerate() {
        if i > 0 {
            let d = Vector6::from_fn(|_, _| rng.normal()) * 0.03;
            *pose = apply_increment(pose, &d);
        }
    }
    p
}

/// Depth-noise model of a structured-light sensor (Nguyen et al. 2012):
/// axial σ(z) = 0.0012 + 0.0019 (z − 0.4)² metres.
pub fn depth_sigma(z: f64) -> f64 {
    0.0012 + 0.0019 * (z - 0.4).powi(2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::Rng;

    fn random_pose(rng: &mut Rng, rot: f64, trans: f64) -> Isometry3<f64> {
        let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * rot;
        let t = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * trans;
        Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_scaled_axis(axis))
    }

    /// Poses on a loop, landmarks seen by a few consecutive poses each (and some by far-apart ones).
    fn synthetic(rng: &mut Rng, n_poses: usize, n_landmarks: usize, noise: f64) -> (Problem, Problem) {
        let truth_poses: Vec<Isometry3<f64>> = (0..n_poses)
            .map(|i| {
                let a = i as f64 / n_poses as f64 * std::f64::consts::TAU;
                Isometry3::from_parts(
                    Translation3::new(2.0 * a.cos(), 2.0 * a.sin(), 0.1 * rng.normal()),
                    UnitQuaternion::from_scaled_axis(Vector3::new(0.05 * rng.normal(), 0.05 * rng.normal(), a)),
                )
            })
            .collect();
        let mut truth = Problem { poses: truth_poses.clone(), fixed: vec![false; n_poses], ..Default::default() };
        truth.fixed[0] = true;
        for l in 0..n_landmarks {
            let k0 = l % n_poses;
            let x = truth_poses[k0] * nalgebra::Point3::new(rng.normal(), rng.normal(), 2.0 + rng.uniform());
            truth.landmarks.push(x.coords);
            let mut seen = vec![k0, (k0 + 1) % n_poses];
            if l % 5 == 0 {
                seen.push((k0 + n_poses / 2) % n_poses);
            }
            for &k in &seen {
                let local = truth_poses[k].inverse() * x;
                let sigma = 0.005 + 0.002 * rng.uniform();
                let point = local.coords + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sigma * noise;
                truth.observations.push(Observation { pose: k, landmark: l, point, sigma });
            }
        }
        let mut start = truth.clone();
        for (i, p) in start.poses.iter_mut().enumerate() {
            if i > 0 {
                *p = random_pose(rng, 0.03, 0.05) * *p;
            }
        }
        for x in start.landmarks.iter_mut() {
            *x += Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.05;
        }
        (truth, start)
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let mut rng = Rng::new(5);
        for _ in 0..20 {
            let pose = random_pose(&mut rng, 1.0, 2.0);
            let x = Vector3::new(rng.normal(), rng.normal(), rng.normal());
            let o = Observation {
                pose: 0,
                landmark: 0,
                point: Vector3::new(rng.normal(), rng.normal(), rng.normal()),
                sigma: 0.01,
            };
            let (jp, jl) = jacobians(&pose, &o);
            let h = 1e-6;
            for c in 0..6 {
                let mut d = Vector6::zeros();
                d[c] = h;
                let plus = residual(&apply_increment(&pose, &d), &x, &o);
                d[c] = -h;
                let minus = residual(&apply_increment(&pose, &d), &x, &o);
                let fd = (plus - minus) / (2.0 * h);
                assert!(
                    (fd - jp.column(c)).norm() < 1e-5 * (1.0 + fd.norm()),
                    "pose column {c}: {fd} vs {}",
                    jp.column(c)
                );
            }
            for c in 0..3 {
                let mut dx = Vector3::zeros();
                dx[c] = h;
                let fd = (residual(&pose, &(x + dx), &o) - residual(&pose, &(x - dx), &o)) / (2.0 * h);
                assert!((fd - jl.column(c)).norm() < 1e-5 * (1.0 + fd.norm()));
            }
        }
    }

    #[test]
    fn text_format_round_trips_and_names_bad_lines() {
        let p = synthetic_problem(5, 30, 3, 2);
        let params = BaParams { kernel: Kernel::GemanMcclure, kernel_scale: 2.5, ..Default::default() };
        let mut buf = Vec::new();
        write_text(&p, &params, &mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let (q, k, s) = read_text(&text).unwrap();
        assert_eq!((k, s), (Kernel::GemanMcclure, 2.5));
        assert_eq!(q.observations.len(), p.observations.len());
        assert!((q.cost(k, s) - p.cost(k, s)).abs() < 1e-9 * p.cost(k, s));
        let bad = text.replacen(" cauchy ", " x ", 1).replacen("geman_mcclure", "tukey", 1);
        assert!(read_text(&bad).unwrap_err().contains("line 1"));
        let truncated: String = text.lines().take(10).collect::<Vec<_>>().join("\n");
        assert!(read_text(&truncated).unwrap_err().contains("cannot fit"));
        let lines: Vec<&str> = text.lines().collect();
        let truncated = lines[..lines.len() - 1].join("\n");
        assert!(read_text(&truncated).unwrap_err().contains("unexpected end"));
        // Non-finite numbers, a negative kernel scale, an index out of range,
        // a zero sigma and an extra line are refused at their line.
        let with = |line: usize, new: &str| {
            let mut l = lines.clone();
            l[line] = new;
            l.join("\n")
        };
        let e = read_text(&with(1, "0 1 0 0 0 nan 0 0")).unwrap_err();
        assert!(e.starts_with("line 2:") && e.contains("`nan`"), "{e}");
        let e = read_text(&with(6, "nan 0 0")).unwrap_err();
        assert!(e.starts_with("line 7:"), "{e}");
        let e = read_text(&with(0, &lines[0].replace("2.5", "-3"))).unwrap_err();
        assert!(e.contains("kernel scale -3"), "{e}");
        let obs = lines.len() - 1;
        let e = read_text(&with(obs, "9 0 0 0 1 0.01")).unwrap_err();
        assert!(e.starts_with(&format!("line {}:", obs + 1)) && e.contains("pose `9`"), "{e}");
        let e = read_text(&with(obs, "0 0 0 0 1 0")).unwrap_err();
        assert!(e.contains("sigma 0"), "{e}");
        let e = read_text(&(text.clone() + "1 2 3\n")).unwrap_err();
        assert!(e.contains("more lines than the header"), "{e}");
    }

    #[test]
    fn kernel_derivatives_match_finite_differences() {
        for k in [Kernel::Squared, Kernel::Huber, Kernel::Cauchy, Kernel::GemanMcclure] {
            for &s in &[0.1, 2.0, 8.9, 9.1, 50.0] {
                let h = 1e-6;
                let fd = (k.eval(s + h, 3.0).0 - k.eval(s - h, 3.0).0) / (2.0 * h);
                let (r, d) = k.eval(s, 3.0);
                assert!((fd - d).abs() < 1e-6, "{k:?} at {s}: {fd} vs {d}");
                assert!(r >= 0.0 && r <= s + 1e-12, "ρ(s) ≤ s");
            }
        }
    }

    #[test]
    fn recovers_poses_from_a_perturbed_start() {
        let mut rng = Rng::new(11);
        let (truth, mut p) = synthetic(&mut rng, 12, 600, 0.0);
        let s = solve(&mut p, &BaParams { kernel: Kernel::Squared, ..Default::default() }).unwrap();
        assert!(s.final_cost < 1e-12 * s.initial_cost.max(1.0), "{s:?}");
        for (a, b) in p.poses.iter().zip(&truth.poses) {
            assert!((a.inverse() * b).translation.vector.norm() < 1e-6);
            assert!((a.inverse() * b).rotation.angle() < 1e-6);
        }
        assert_eq!(p.poses[0], truth.poses[0], "the gauge pose stays fixed");
    }

    #[test]
    fn noisy_measurements_give_errors_at_the_noise_level() {
        let mut rng = Rng::new(12);
        let (truth, mut p) = synthetic(&mut rng, 12, 1500, 1.0);
        let params = BaParams { kernel: Kernel::Squared, ..Default::default() };
        let s = solve(&mut p, &params).unwrap();
        assert!(s.final_cost < s.initial_cost);
        let err: f64 = p
            .poses
            .iter()
            .zip(&truth.poses)
            .map(|(a, b)| (a.inverse() * b).translation.vector.norm())
            .fold(0.0, f64::max);
        assert!(err < 0.01, "max pose error {err}");
        // The same minimum as when starting from the truth.
        let mut from_truth = truth.clone();
        let s2 = solve(&mut from_truth, &params).unwrap();
        assert!((s.final_cost - s2.final_cost).abs() < 1e-6 * s2.final_cost, "{} vs {}", s.final_cost, s2.final_cost);
        // Whitened residuals ~ unit variance: the squared cost ≈ ½·3·(obs − landmarks).
        let dof = 3.0 * (p.observations.len() as f64 - p.landmarks.len() as f64 - 2.0 * (p.poses.len() - 1) as f64);
        let c = p.cost(Kernel::Squared, 1.0) * 2.0;
        assert!(c > 0.7 * dof && c < 1.3 * dof, "χ² {c} for {dof} dof");
    }

    #[test]
    fn robust_kernels_resist_outliers() {
        let mut rng = Rng::new(13);
        let (truth, mut p) = synthetic(&mut rng, 10, 800, 1.0);
        // 10 % of observations moved by 30 cm.
        for o in p.observations.iter_mut().step_by(10) {
            o.point += Vector3::new(0.3, -0.2, 0.1);
        }
        let err = |p: &Problem| -> f64 {
            p.poses
                .iter()
                .zip(&truth.poses)
                .map(|(a, b)| (a.inverse() * b).translation.vector.norm())
                .fold(0.0, f64::max)
        };
        let mut sq = p.clone();
        solve(&mut sq, &BaParams { kernel: Kernel::Squared, ..Default::default() }).unwrap();
        for k in [Kernel::Huber, Kernel::Cauchy, Kernel::GemanMcclure] {
            let mut q = p.clone();
            solve(&mut q, &BaParams { kernel: k, ..Default::default() }).unwrap();
            // Huber is not redescending: outliers still pull, linearly.
            let limit = if k == Kernel::Huber { 0.02 } else { 0.01 };
            assert!(err(&q) < 0.3 * err(&sq) && err(&q) < limit, "{k:?}: {} vs squared {}", err(&q), err(&sq));
        }
        p.observations.clear();
        let s = solve(&mut p, &BaParams::default()).unwrap();
        assert_eq!(s.termination, Termination::NothingToOptimise);
        assert_eq!(serde_json::to_value(s.termination).unwrap(), "nothing to optimise");
    }
}
