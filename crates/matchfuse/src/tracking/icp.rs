//! Frame-to-model point-to-plane ICP (Chen & Medioni 1992; projective data
//! association as in KinectFusion, Newcombe et al. 2011), optionally with a
//! photometric term on the model's raycast intensity (as in dense RGB-D
//! odometry, Steinbrücker et al. 2011). Gauss-Newton on a left se(3)
//! increment `T ← exp(ξ)·T`, ξ = [v; ω], with Huber weights.

use super::pyramid::{vertices, Level};
use crate::geometry::{Intrinsics, Pose};
use nalgebra::{Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};
use rayon::prelude::*;

/// The model seen from `world_from_model_camera`: world points/normals and
/// intensity per pixel, at one pyramid level.
pub struct ModelLevel {
    pub k: Intrinsics,
    pub points: Vec<Vector3<f32>>,
    pub normals: Vec<Vector3<f32>>,
    pub intensity: Vec<f32>,
    /// d intensity / d(u, v); NaN where undefined (no surface or no colour
    /// at the pixel or a 4-neighbour). `intensity` is NaN where there is no colour.
    pub grad: Vec<[f32; 2]>,
}

#[derive(Clone, Copy)]
pub struct IcpParams {
    pub max_distance_m: f64,
    pub min_normal_cos: f64,
    pub huber_m: f64,
    pub photometric_weight: f64,
    /// Coarsest pyramid level (0 = finest) that uses the photometric term.
    pub photometric_from_level: usize,
    /// 0: the photometric term in every direction. Otherwise only in the
    /// directions the geometry constrains weakly (eigenvalue of the
    /// point-to-plane normal matrix below this fraction of its largest).
    pub photometric_subspace_ratio: f64,
    /// With a subspace: the photometric residuals' weight, as a share of
    /// `photometric_weight`, in the directions the geometry does constrain
    /// (0: none there; 1: the full weight everywhere).
    pub photometric_constrained_weight: f64,
    /// The share above is raised (to √share, then to 1) while the step with
    /// it raises the geometric cost by at most this fraction over the
    /// geometry-only step's ([`Acc::system_adaptive`]).
    pub photometric_max_cost_increase: f64,
}

#[derive(Debug, Clone, Copy, Default)]
pub struct IcpOutcome {
    pub inliers: usize,
    /// Valid current pixels at the finest level (those the ICP samples).
    pub valid: usize,
    pub rmse_m: f64,
}

#[derive(Clone, Copy)]
struct Acc {
    a: [f64; 21],
    b: [f64; 6],
    n: usize,
    sq: f64,
    /// Σ w·r² of the geometric residuals (the cost the normal equations model).
    wsq: f64,
    /// Current against model intensity where both exist: n, Σc, Σm, Σc², Σcm
    /// (for the brightness gain and offset).
    ph: [f64; 5],
    /// The photometric residuals' normal equations, kept apart from the
    /// geometric ones (`a`, `b`) so they can be restricted to the
    /// directions the geometry leaves unconstrained.
    pa: [f64; 21],
    pb: [f64; 6],
}

impl Acc {
    fn zero() -> Self {
        Acc { a: [0.0; 21], b: [0.0; 6], n: 0, sq: 0.0, wsq: 0.0, ph: [0.0; 5], pa: [0.0; 21], pb: [0.0; 6] }
    }
    #[inline]
    fn add(&mut self, j: &[f64; 6], r: f64, w: f64) {
        add_normal(&mut self.a, &mut self.b, j, r, w);
    }
    #[inline]
    fn add_photometric(&mut self, j: &[f64; 6], r: f64) {
        add_normal(&mut self.pa, &mut self.pb, j, r, 1.0);
    }
    fn merge(mut self, o: Acc) -> Acc {
        for k in 0..21 {
            self.a[k] += o.a[k];
            self.pa[k] += o.pa[k];
        }
        for k in 0..6 {
            self.b[k] += o.b[k];
            self.pb[k] += o.pb[k];
        }
        self.n += o.n;
        self.sq += o.sq;
        self.wsq += o.wsq;
        for k in 0..5 {
            self.ph[k] += o.ph[k];
        }
        self
    }
    /// Least-squares `model ≈ a·current + b` over the pixels seen in both
    /// (auto-exposure changes a frame's brightness); identity when there are
    /// too few or the fit is implausible.
    fn brightness(&self) -> (f64, f64) {
        let [n, sc, sm, scc, scm] = self.ph;
        if n < 100.0 {
            return (1.0, 0.0);
        }
        let var = scc / n - (sc / n).powi(2);
        if var < 1e-6 {
            return (1.0, sm / n - sc / n);
        }
        let a = (scm / n - sc * sm / (n * n)) / var;
        if !(0.5..=2.0).contains(&a) {
            return (1.0, sm / n - sc / n);
        }
        (a, sm / n - a * sc / n)
    }
    fn matrix(&self) -> Matrix6<f64> {
        symmetric(&self.a)
    }

    /// The combined system: the geometric one plus the photometric one,
    /// whole (`ratio` 0) or at full weight on the eigenvectors of the
    /// geometric matrix whose eigenvalue is below `ratio` × its largest and
    /// at `constrained`² of it elsewhere (the residuals weighted by
    /// `constrained` in the directions the geometry fixes).
    fn system(&self, ratio: f64, constrained: f64) -> (Matrix6<f64>, Vector6<f64>) {
        let (ag, bg) = (self.matrix(), Vector6::from_column_slice(&self.b));
        let (ap, bp) = (symmetric(&self.pa), Vector6::from_column_slice(&self.pb));
        if ratio <= 0.0 {
            return (ag + ap, bg + bp);
        }
        let e = ag.symmetric_eigen();
        let top = e.eigenvalues.max();
        let mut proj = Matrix6::<f64>::zeros();
        for k in 0..6 {
            if e.eigenvalues[k] < ratio * top {
                let v = e.eigenvectors.column(k);
                proj += v * v.transpose();
            }
        }
        let c2 = constrained * constrained;
        (ag + ap * c2 + proj * ap * proj * (1.0 - c2), bg + bp * c2 + proj * bp * (1.0 - c2))
    }

    /// [`Acc::system`] with the share in the constrained directions chosen
    /// from the data: the largest of 1, √`constrained` and `constrained`
    /// whose step raises the geometric cost (its quadratic model) over the
    /// geometry-only step's by at most `max_increase` × the current
    /// geometric cost Σ w·r², so the colour moves the pose where the depth
    /// fixes it only as far as the depth tolerates. The full-weight step
    /// costs the geometry 1.4 % (median over a fragment's iterations) on
    /// clean synthetic colour, 58 % on 7-Scenes' registered Kinect colour
    /// (docs/fusion-and-tracking.md). Returns the system and the share taken.
    fn system_adaptive(&self, ratio: f64, constrained: f64, max_increase: f64) -> (Matrix6<f64>, Vector6<f64>, f64) {
        let fallback = |acc: &Acc| {
            let (a, b) = acc.system(ratio, constrained);
            (a, b, constrained)
        };
        if max_increase <= 0.0 || constrained >= 1.0 || self.pa.iter().all(|&x| x == 0.0) {
            return fallback(self);
        }
        let ag = self.matrix();
        let Some(dg) = damped_step(&ag, &Vector6::from_column_slice(&self.b)) else {
            return fallback(self);
        };
        let budget = max_increase * self.wsq;
        for share in [1.0, constrained.sqrt()] {
            let (a, b) = self.system(ratio, share);
            let Some(dc) = damped_step(&a, &b) else { continue };
            let e = dc - dg;
            if e.dot(&(ag * e)) <= budget {
                return (a, b, share);
            }
        }
        fallback(self)
    }
}

/// The Gauss-Newton step `−(A + εI)⁻¹ b` with the same tiny Levenberg
/// damping [`align`] uses (keeps degenerate, planar views stable).
fn damped_step(a: &Matrix6<f64>, b: &Vector6<f64>) -> Option<Vector6<f64>> {
    let mut a = *a;
    damp(&mut a);
    a.cholesky().map(|c| -c.solve(b))
}

fn damp(a: &mut Matrix6<f64>) {
    let d = 1e-6 * a.trace() / 6.0;
    for k in 0..6 {
        a[(k, k)] += d;
    }
}

/// `a += w·jᵀj` (lower triangle, row by row) and `b += w·j·r`.
#[inline]
fn add_normal(a: &mut [f64; 21], b: &mut [f64; 6], j: &[f64; 6], r: f64, w: f64) {
    let mut k = 0;
    for i in 0..6 {
        for l in 0..=i {
            a[k] += w * j[i] * j[l];
            k += 1;
        }
        b[i] += w * j[i] * r;
    }
}

fn symmetric(a: &[f64; 21]) -> Matrix6<f64> {
    let mut m = Matrix6::zeros();
    let mut k = 0;
    for i in 0..6 {
        for l in 0..=i {
            m[(i, l)] = a[k];
            m[(l, i)] = a[k];
            k += 1;
        }
    }
    m
}

pub fn exp_se3(xi: &Vector6<f64>) -> Pose {
    let v = Vector3::new(xi[0], xi[1], xi[2]);
    let w = Vector3::new(xi[3], xi[4], xi[5]);
    Pose::from_parts(Translation3::from(v), UnitQuaternion::from_scaled_axis(w))
}

/// Normals of a camera-frame vertex map by central differences over ±2
/// pixels (sensor noise makes ±1 px normals too rough for the angle test).
pub fn normals(vs: &[Vector3<f32>], w: usize, h: usize) -> Vec<Vector3<f32>> {
    crate::tsdf::raycast::vertex_map_normals(vs, w, h, &Vector3::zeros(), 2)
}

/// 5×5 average of the valid depths within 3 % of the centre's (a box-kernel
/// bilateral filter).
pub fn smooth_depth(d: &[f32], w: usize, h: usize) -> Vec<f32> {
    (0..h)
        .into_par_iter()
        .flat_map_iter(|v| {
            (0..w).map(move |u| {
                let c = d[v * w + u];
                if c <= 0.0 {
                    return 0.0;
                }
                let (mut s, mut n) = (0.0, 0.0);
                for y in v.saturating_sub(2)..(v + 3).min(h) {
                    for x in u.saturating_sub(2)..(u + 3).min(w) {
                        let e = d[y * w + x];
                        if e > 0.0 && (e - c).abs() < 0.03 * c {
                            s += e;
                            n += 1.0;
                        }
                    }
                }
                s / n
            })
        })
        .collect()
}

/// One Gauss-Newton accumulation at a level.
#[allow(clippy::too_many_arguments)]
fn accumulate(
    cur_v: &[Vector3<f32>],
    cur_n: &[Vector3<f32>],
    cur_i: &[f32],
    w: usize,
    model: &ModelLevel,
    model_from_world: &Pose,
    world_from_camera: &Pose,
    p: &IcpParams,
    dist: f64,
    stride: usize,
    gain: (f64, f64),
) -> Acc {
    let rot = world_from_camera.rotation.to_rotation_matrix();
    let t = world_from_camera.translation.vector;
    let mrot = model_from_world.rotation.to_rotation_matrix();
    let mt = model_from_world.translation.vector;
    let (mw, mh) = (model.k.width as i64, model.k.height as i64);
    let mk = model.k;
    let photo = p.photometric_weight > 0.0 && !cur_i.is_empty() && !model.intensity.is_empty();
    let h = cur_v.len() / w;
    // Fixed bands of rows, each summed in order, then the bands in order:
    // the sums (and so the poses) do not depend on how rayon schedules
    // them, which keeps runs, and resumed runs, byte-identical.
    let rows: Vec<usize> = (0..h).step_by(stride).collect();
    let bands: Vec<Acc> = rows
        .par_chunks(8)
        .map(|band| {
            let mut acc = Acc::zero();
            for &v in band {
                for u in (0..w).step_by(stride) {
                    let i = v * w + u;
                    let vc = cur_v[i];
                    if vc.x.is_nan() {
                        continue;
                    }
                    let pw = rot * vc.cast::<f64>() + t;
                    let q = mrot * pw + mt;
                    if q.z <= 1e-6 {
                        continue;
                    }
                    let (uf, vf) = (mk.fx * q.x / q.z + mk.cx, mk.fy * q.y / q.z + mk.cy);
                    let (ui, vi) = ((uf + 0.5).floor() as i64, (vf + 0.5).floor() as i64);
                    if ui < 1 || vi < 1 || ui >= mw - 1 || vi >= mh - 1 {
                        continue;
                    }
                    let mi = (vi * mw + ui) as usize;
                    let m = model.points[mi];
                    let nm = model.normals[mi];
                    if m.x.is_nan() || nm.x.is_nan() {
                        continue;
                    }
                    let (m, nm) = (m.cast::<f64>(), nm.cast::<f64>());
                    let diff = pw - m;
                    if diff.norm() > dist {
                        continue;
                    }
                    let nc = cur_n[i];
                    if !nc.x.is_nan() && (rot * nc.cast::<f64>()).dot(&nm) < p.min_normal_cos {
                        continue;
                    }
                    let r = nm.dot(&diff);
                    let wgt = if r.abs() <= p.huber_m { 1.0 } else { p.huber_m / r.abs() };
                    let c = pw.cross(&nm);
                    let j = [nm.x, nm.y, nm.z, c.x, c.y, c.z];
                    acc.add(&j, r, wgt);
                    acc.n += 1;
                    acc.sq += r * r;
                    acc.wsq += wgt * r * r;
                    if photo {
                        // Intensity and gradient bilinear at the projection
                        // (nearest-pixel sampling made a staircase of the cost).
                        let (fu, fv) = (uf.floor(), vf.floor());
                        let (au, av) = ((uf - fu) as f32, (vf - fv) as f32);
                        let b = (fv as i64 * mw + fu as i64) as usize;
                        let (c00, c10, c01, c11) = (b, b + 1, b + mw as usize, b + mw as usize + 1);
                        let gs = [model.grad[c00], model.grad[c10], model.grad[c01], model.grad[c11]];
                        let wts = [(1.0 - au) * (1.0 - av), au * (1.0 - av), (1.0 - au) * av, au * av];
                        let mut g = [0f32; 2];
                        let mut im = 0f32;
                        let mut ok = true;
                        for (k, &ci) in [c00, c10, c01, c11].iter().enumerate() {
                            ok &= gs[k][0].is_finite();
                            g[0] += wts[k] * gs[k][0];
                            g[1] += wts[k] * gs[k][1];
                            im += wts[k] * model.intensity[ci];
                        }
                        let ic = cur_i[i] as f64;
                        let im = im as f64;
                        if im.is_finite() {
                            acc.ph[0] += 1.0;
                            acc.ph[1] += ic;
                            acc.ph[2] += im;
                            acc.ph[3] += ic * ic;
                            acc.ph[4] += ic * im;
                        }
                        let rp = gain.0 * ic + gain.1 - im;
                        if ok && rp.abs() < 0.3 && (g[0] != 0.0 || g[1] != 0.0) {
                            // d(π(q))/dq, then dq/dp = mrot, dp/dξ = [I | −[p]×].
                            let (iz, iz2) = (1.0 / q.z, 1.0 / (q.z * q.z));
                            let gu = g[0] as f64;
                            let gv = g[1] as f64;
                            let dq = Vector3::new(
                                gu * mk.fx * iz,
                                gv * mk.fy * iz,
                                -(gu * mk.fx * q.x + gv * mk.fy * q.y) * iz2,
                            );
                            // r_p = I_c − I_m(π(q)): d r_p / dξ = −∇I_m · dπ/dq · mrot · [I | −[p]×].
                            let dp = -(mrot.transpose() * dq);
                            let dw = pw.cross(&dp);
                            let s = p.photometric_weight;
                            let jp = [s * dp.x, s * dp.y, s * dp.z, s * dw.x, s * dw.y, s * dw.z];
                            acc.add_photometric(&jp, s * rp);
                        }
                    }
                }
            }
            acc
        })
        .collect();
    bands.into_iter().fold(Acc::zero(), Acc::merge)
}

/// Align the current frame's pyramid to the model; returns the refined
/// `world_from_camera` and the finest level's outcome.
pub fn align(
    cur: &[Level],
    model: &[ModelLevel],
    world_from_model_camera: &Pose,
    init: &Pose,
    iterations: &[usize],
    p: &IcpParams,
) -> (Pose, IcpOutcome) {
    let model_from_world = world_from_model_camera.inverse();
    let mut pose = *init;
    let mut outcome = IcpOutcome::default();
    let mut gain = (1.0, 0.0);
    // The outcome is the finest level's that runs.
    let finest = iterations.iter().position(|&n| n > 0).unwrap_or(0);
    for level in (0..cur.len()).rev() {
        if iterations[level] == 0 {
            continue; // a level left out (refinement starts close enough for the coarse ones)
        }
        let c = &cur[level];
        let w = c.k.width as usize;
        let t0 = std::time::Instant::now();
        let cv = vertices(&c.k, &c.depth);
        // Normals from edge-preserving smoothed depth: raw sensor depth is
        // too rough for the normal-angle gate.
        let cn = normals(&vertices(&c.k, &smooth_depth(&c.depth, w, c.k.height as usize)), w, c.k.height as usize);
        let t1 = std::time::Instant::now();
        let dist = p.max_distance_m * (1 << level) as f64;
        // The finest level uses every second pixel in each direction: a
        // quarter of the cost, and the coarser levels have done the rest.
        let stride = if level == 0 && w >= 320 { 2 } else { 1 };
        let valid_sampled = if level == finest {
            (0..cv.len())
                .filter(|&i| (i % w).is_multiple_of(stride) && (i / w).is_multiple_of(stride) && !cv[i].x.is_nan())
                .count()
        } else {
            0
        };
        for _ in 0..iterations[level] {
            // Intensity only once the coarsest level has aligned the geometry
            // (real exposure changes pull a far-off start the wrong way).
            let pl = IcpParams {
                photometric_weight: if level <= p.photometric_from_level { p.photometric_weight } else { 0.0 },
                ..*p
            };
            let acc =
                accumulate(&cv, &cn, &c.intensity, w, &model[level], &model_from_world, &pose, &pl, dist, stride, gain);
            if acc.n < 6 {
                break;
            }
            // The current frame's brightness fitted to the model's (gain and offset).
            gain = acc.brightness();
            let (a, b, _share) = acc.system_adaptive(
                p.photometric_subspace_ratio,
                p.photometric_constrained_weight,
                p.photometric_max_cost_increase,
            );
            let Some(xi) = damped_step(&a, &b) else { break };
            pose = exp_se3(&xi) * pose;
            if level == finest {
                outcome = IcpOutcome { inliers: acc.n, valid: valid_sampled, rmse_m: (acc.sq / acc.n as f64).sqrt() };
            }
            if xi.norm() < 1e-7 {
                break;
            }
        }
        if crate::util::profiling() {
            eprintln!(
                "  level {level}: maps {:.1} ms, iterations {:.1} ms",
                (t1 - t0).as_secs_f64() * 1e3,
                t1.elapsed().as_secs_f64() * 1e3
            );
        }
    }
    (pose, outcome)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Geometry that fixes five directions and leaves the sixth (x) open;
    /// photometric residuals that see every direction.
    fn acc() -> Acc {
        let mut a = Acc::zero();
        for k in 1..6 {
            let mut j = [0.0; 6];
            j[k] = 1.0;
            a.add(&j, 0.01, 1.0);
        }
        for k in 0..6 {
            let mut j = [0.0; 6];
            j[k] = 2.0;
            a.add_photometric(&j, 0.5);
        }
        a
    }

    #[test]
    fn the_photometric_term_is_full_where_geometry_is_open_and_scaled_elsewhere() {
        let a = acc();
        let (full, bf) = a.system(0.0, 0.1);
        let (ag, ap) = (a.matrix(), symmetric(&a.pa));
        assert!((full - (ag + ap)).norm() < 1e-12 && (bf[0] - 1.0).abs() < 1e-12);
        // Subspace: x (eigenvalue 0) at full weight, the rest at 0.1² of it.
        let (m, b) = a.system(0.05, 0.1);
        assert!((m[(0, 0)] - 4.0).abs() < 1e-12, "{m}");
        assert!((m[(1, 1)] - (1.0 + 0.01 * 4.0)).abs() < 1e-12, "{m}");
        assert!((b[0] - 1.0).abs() < 1e-12 && (b[1] - (0.01 + 0.01 * 1.0)).abs() < 1e-12, "{b}");
        // Constrained weight 0: nothing of the term outside the open direction.
        let (m0a, _, share) = a.system_adaptive(0.05, 0.0, 0.0);
        assert!(share == 0.0 && (m0a - m0_expected(&a)).norm() < 1e-12);
        let (m0, _) = a.system(0.05, 0.0);
        assert!((m0[(1, 1)] - 1.0).abs() < 1e-12 && (m0[(0, 0)] - 4.0).abs() < 1e-12, "{m0}");
    }

    fn m0_expected(a: &Acc) -> Matrix6<f64> {
        a.system(0.05, 0.0).0
    }

    /// Colour whose step agrees with the depth keeps its full weight; colour
    /// that pulls the depth-fixed directions away drops to the constrained share.
    #[test]
    fn the_colour_keeps_full_weight_only_while_the_depth_tolerates_its_step() {
        // Geometry: five directions fixed at 0 (residual 0), x open.
        let geometry = || {
            let mut a = Acc::zero();
            for k in 1..6 {
                let mut j = [0.0; 6];
                j[k] = 1.0;
                for _ in 0..100 {
                    a.add(&j, 0.0, 1.0);
                    a.wsq += 1e-4; // 1 cm residual noise
                }
            }
            a
        };
        // Agreeing colour: its optimum is the geometry's (zero residual) in every direction.
        let mut agree = geometry();
        for k in 0..6 {
            let mut j = [0.0; 6];
            j[k] = 2.0;
            agree.add_photometric(&j, if k == 0 { 0.5 } else { 0.0 });
        }
        let (_, _, share) = agree.system_adaptive(0.05, 0.1, 0.05);
        assert_eq!(share, 1.0);
        // Disagreeing colour: pulls y by 0.5 / 2 = 0.25 against a geometry that fixes it.
        let mut pull = geometry();
        for k in 0..6 {
            let mut j = [0.0; 6];
            j[k] = 20.0;
            pull.add_photometric(&j, if k == 1 { 5.0 } else { 0.0 });
        }
        let (m, _, share) = pull.system_adaptive(0.05, 0.1, 0.05);
        assert_eq!(share, 0.1);
        assert!((m - pull.system(0.05, 0.1).0).norm() < 1e-12);
        // With no budget the constrained share always.
        assert_eq!(agree.system_adaptive(0.05, 0.1, 0.0).2, 0.1);
    }
}
