//! Pose consistency check (`matchfuse check-poses`): warp each frame's depth
//! into a frame `gap` steps later (same sequence) with the dataset's poses
//! and count the pixels whose predicted depth agrees with the measured one
//! within a tolerance. This is how the sample READMEs validated their poses;
//! wrong or mis-ordered poses, wrong intrinsics or a wrong depth scale all
//! show up as a low fraction.

use crate::datasets::Dataset;
use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Pose};
use nalgebra::Point3;
use rayon::prelude::*;
use serde::Serialize;

#[derive(Debug, Clone, Serialize)]
pub struct PairConsistency {
    pub i: usize,
    pub j: usize,
    pub name_i: String,
    pub name_j: String,
    /// Pixels of i that land on valid depth in j.
    pub compared: usize,
    pub within: usize,
    pub fraction: f64,
    pub median_abs_dz_m: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct SequenceConsistency {
    pub sequence: String,
    pub pairs: usize,
    /// Pooled over the sequence's pairs.
    pub fraction: f64,
    pub median_abs_dz_m: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct ConsistencyReport {
    pub gap: usize,
    pub tolerance_m: f64,
    pub pairs: Vec<PairConsistency>,
    pub sequences: Vec<SequenceConsistency>,
    pub fraction: f64,
}

/// Compare frame `i` warped into frame `j`.
pub fn warp_pair(ds: &Dataset, i: usize, j: usize, tolerance_m: f64) -> Result<(PairConsistency, Vec<f32>)> {
    let fi = ds.read_frame(i)?;
    let fj = ds.read_frame(j)?;
    let (Some(pi), Some(pj)) = (fi.world_from_camera, fj.world_from_camera) else {
        return Err(Error::input(
            &ds.root,
            format!("frames {} and {} need poses for a consistency check", fi.name, fj.name),
        ));
    };
    let mut dz = Vec::new();
    warp_depth(&ds.intrinsics, &fi.depth_m, &fj.depth_m, &(pj.inverse() * pi), 1, |e| dz.push(e));
    let within = dz.iter().filter(|&&e| (e as f64) <= tolerance_m).count();
    let median = crate::util::stats::median_f32(&mut dz.clone());
    Ok((
        PairConsistency {
            i,
            j,
            name_i: fi.name,
            name_j: fj.name,
            compared: dz.len(),
            within,
            fraction: if dz.is_empty() { 0.0 } else { within as f64 / dz.len() as f64 },
            median_abs_dz_m: median,
        },
        dz,
    ))
}

/// Warp every `stride`-th pixel (in each direction) of depth image `di`
/// into the camera of `dj` (`j_from_i`) and hand `|predicted − measured|`
/// of each pixel that lands on valid depth to `out`.
fn warp_depth(k: &Intrinsics, di: &[f32], dj: &[f32], j_from_i: &Pose, stride: usize, mut out: impl FnMut(f32)) {
    warp_depth_signed(k, di, dj, j_from_i, stride, |dz| out(dz.abs() as f32));
}

/// Depth agreement of trajectories across fragments: every pair of the
/// sampled frames that lie in different fragments, each frame's depth warped
/// into the other's camera; the pooled fraction of warped pixels within the
/// tolerance. Frames tracked inside one fragment agree by construction, so
/// only the pairs across fragments say whether the fragments were placed
/// (and bent) consistently: this is the check of a trajectory against the
/// depth itself, with or without the dataset's poses.
#[derive(Debug, Clone, Serialize)]
pub struct CrossAgreement {
    /// Every `every`-th frame of the run takes part.
    pub every: usize,
    pub tolerance_m: f64,
    /// Frame pairs from different fragments.
    pub pairs: usize,
    /// Per trajectory: the fraction of warped pixels within the tolerance.
    pub fractions: Vec<f64>,
    /// Per trajectory: how many warped pixels landed on valid depth.
    pub compared: Vec<usize>,
}

/// [`CrossAgreement`] of each of `trajectories` (world_from_camera of
/// `frames`, indices into `ds`; `fragment` gives each frame's fragment).
/// Pixels are taken every 2nd in each direction. Cost O(frames² / every²
/// · pixels / 4) per trajectory.
pub fn cross_fragment_agreement(
    ds: &Dataset,
    frames: &[usize],
    fragment: &[usize],
    trajectories: &[&[Pose]],
    every: usize,
    tolerance_m: f64,
) -> Result<CrossAgreement> {
    let sel: Vec<usize> = (0..frames.len()).step_by(every.max(1)).collect();
    let depths: Vec<Vec<f32>> =
        sel.par_iter().map(|&n| ds.read_frame(frames[n]).map(|f| f.depth_m)).collect::<Result<_>>()?;
    let mut pairs = Vec::new();
    for a in 0..sel.len() {
        for b in 0..sel.len() {
            if fragment[sel[a]] != fragment[sel[b]] {
                pairs.push((a, b));
            }
        }
    }
    let k = &ds.intrinsics;
    let mut fractions = Vec::new();
    let mut compared = Vec::new();
    for poses in trajectories {
        let (c, w) = pairs
            .par_iter()
            .map(|&(a, b)| {
                let b_from_a = poses[sel[b]].inverse() * poses[sel[a]];
                let (mut c, mut w) = (0usize, 0usize);
                warp_depth(k, &depths[a], &depths[b], &b_from_a, 2, |e| {
                    c += 1;
                    w += usize::from(e as f64 <= tolerance_m);
                });
                (c, w)
            })
            .reduce(|| (0, 0), |x, y| (x.0 + y.0, x.1 + y.1));
        fractions.push(if c == 0 { 0.0 } else { w as f64 / c as f64 });
        compared.push(c);
    }
    Ok(CrossAgreement { every, tolerance_m, pairs: pairs.len(), fractions, compared })
}

/// Replace frame poses with those of `.log` files (headers `i i n`, `i` the
/// dataset frame index); frames named in no file lose their pose. Frames of
/// one file share its frame, so only pairs inside one file are comparable:
/// each file becomes its own sequence.
pub fn override_poses(ds: &mut Dataset, logs: &[std::path::PathBuf]) -> Result<()> {
    for f in &mut ds.frames {
        f.pose = crate::datasets::PoseRef::None;
    }
    let mut names = Vec::new();
    let n_frames = ds.frames.len();
    let mut first_seen: Vec<Option<(usize, usize)>> = vec![None; n_frames];
    for (s, path) in logs.iter().enumerate() {
        let text = crate::io::text::read_text(path)?;
        let entries = crate::io::trajectory::parse_log_lines(&text, path)?;
        for (line, e) in entries {
            if e.i != e.j {
                return Err(Error::input_at(
                    path,
                    line,
                    format!(
                        "block header `{} {} {}`: expected `frame frame frames` (the same frame twice)",
                        e.i, e.j, e.n
                    ),
                ));
            }
            let pose = crate::geometry::pose_from_matrix(&e.matrix)
                .map_err(|err| Error::input_at(path, line, format!("frame {}: {err}", e.i)))?;
            let f = ds.frames.get_mut(e.i).ok_or_else(|| {
                Error::input_at(path, line, format!("frame index {} is beyond the dataset's {} frames", e.i, n_frames))
            })?;
            if let Some((ps, pl)) = first_seen[e.i] {
                return Err(Error::input_at(
                    path,
                    line,
                    format!("frame {} already has a pose ({}:{pl})", e.i, logs[ps].display()),
                ));
            }
            first_seen[e.i] = Some((s, line));
            f.pose = crate::datasets::PoseRef::Inline(pose);
            f.sequence = s;
        }
        names.push(path.display().to_string());
    }
    ds.frames.retain(|f| f.pose != crate::datasets::PoseRef::None);
    ds.sequences = names;
    ds.natural_pairs = None;
    Ok(())
}

pub fn check(ds: &Dataset, gap: usize, every: usize, tolerance_m: f64) -> Result<ConsistencyReport> {
    if gap == 0 || every == 0 {
        return Err(Error::Usage(format!("--gap {gap} --every {every}: both must be at least 1")));
    }
    if !(tolerance_m > 0.0 && tolerance_m.is_finite()) {
        return Err(Error::Usage(format!("--tolerance {tolerance_m}: expected a positive distance in metres")));
    }
    if !ds.has_poses() {
        let why = if ds.frames.is_empty() { "the dataset has no frames".to_string() } else { ds.missing_poses() };
        return Err(Error::input(&ds.root, format!("{why}: nothing to check")));
    }
    let pairs = ds.pairs_with_gap_every(gap, every);
    if pairs.is_empty() {
        return Err(Error::Usage(format!(
            "no frame pairs {gap} frames apart inside one sequence (sequences have {} frames in all)",
            ds.len()
        )));
    }
    let pb = crate::util::progress_bar(pairs.len() as u64, "warp");
    let results: Vec<(PairConsistency, Vec<f32>)> = pairs
        .par_iter()
        .map(|&(i, j)| {
            let r = warp_pair(ds, i, j, tolerance_m);
            pb.inc(1);
            r
        })
        .collect::<Result<_>>()?;
    pb.finish_and_clear();
    let mut sequences = Vec::new();
    for (s, name) in ds.sequences.iter().enumerate() {
        let mut dz: Vec<f32> = Vec::new();
        let mut n = 0;
        for (p, d) in &results {
            if ds.frames[p.i].sequence == s {
                dz.extend_from_slice(d);
                n += 1;
            }
        }
        if n == 0 {
            continue;
        }
        let within = dz.iter().filter(|&&e| (e as f64) <= tolerance_m).count();
        let fraction = if dz.is_empty() { 0.0 } else { within as f64 / dz.len() as f64 };
        sequences.push(SequenceConsistency {
            sequence: name.clone(),
            pairs: n,
            fraction,
            median_abs_dz_m: crate::util::stats::median_f32(&mut dz),
        });
    }
    let (c, w) = results.iter().fold((0usize, 0usize), |(c, w), (p, _)| (c + p.compared, w + p.within));
    Ok(ConsistencyReport {
        gap,
        tolerance_m,
        pairs: results.into_iter().map(|r| r.0).collect(),
        sequences,
        fraction: if c == 0 { 0.0 } else { w as f64 / c as f64 },
    })
}

/// How two sets of depth frames agree under a relative pose, counted the
/// way free space decides it: a pixel of one frame warped into the other
/// either lands on the measured surface (within the tolerance: it agrees),
/// in front of it (it claims space the other frame saw through: a
/// contradiction) or behind it (occluded there: it says nothing).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct FreeSpaceAgreement {
    pub agree: usize,
    pub contradict: usize,
}

impl FreeSpaceAgreement {
    /// agree / (agree + contradict); None when nothing was compared.
    pub fn share(&self) -> Option<f64> {
        let n = self.agree + self.contradict;
        (n > 0).then(|| self.agree as f64 / n as f64)
    }
}

/// Depth frames of one fragment: depth maps and their fragment_from_camera poses.
pub struct FrameSet {
    pub depths: Vec<Vec<f32>>,
    pub poses: Vec<Pose>,
}

/// [`FreeSpaceAgreement`] of every frame of `b` warped into every frame of
/// `a`, and of `a` into `b`, when the fragments are placed `a_from_b`
/// apart. Every `stride`-th pixel in each direction; cost O(|a|·|b| ·
/// pixels / stride²).
pub fn fragment_pair_agreement(
    k: &Intrinsics,
    a: &FrameSet,
    b: &FrameSet,
    a_from_b: &Pose,
    stride: usize,
    tolerance_m: f64,
) -> FreeSpaceAgreement {
    let mut jobs = Vec::new();
    for i in 0..a.depths.len() {
        for j in 0..b.depths.len() {
            jobs.push((i, j));
        }
    }
    jobs.par_iter()
        .map(|&(i, j)| {
            // frame j of b into frame i of a, and back.
            let i_from_j = a.poses[i].inverse() * a_from_b * b.poses[j];
            let mut acc = FreeSpaceAgreement::default();
            for (src, dst, t) in
                [(&b.depths[j], &a.depths[i], i_from_j), (&a.depths[i], &b.depths[j], i_from_j.inverse())]
            {
                warp_depth_signed(k, src, dst, &t, stride, |dz| {
                    if dz.abs() <= tolerance_m {
                        acc.agree += 1;
                    } else if dz < 0.0 {
                        acc.contradict += 1;
                    }
                });
            }
            acc
        })
        .reduce(FreeSpaceAgreement::default, |x, y| FreeSpaceAgreement {
            agree: x.agree + y.agree,
            contradict: x.contradict + y.contradict,
        })
}

/// Warp every `stride`-th pixel of `di` into the camera of `dj`
/// (`j_from_i`) and hand `predicted − measured` of each pixel that lands on
/// valid depth to `out` (negative: the warped point lies in front of the
/// surface the target frame measured).
fn warp_depth_signed(k: &Intrinsics, di: &[f32], dj: &[f32], j_from_i: &Pose, stride: usize, mut out: impl FnMut(f64)) {
    let (w, h) = (k.width as usize, k.height as usize);
    for v in (0..h).step_by(stride) {
        for u in (0..w).step_by(stride) {
            let d = di[v * w + u];
            if d <= 0.0 {
                continue;
            }
            let q = j_from_i * Point3::from(k.backproject(u as f64, v as f64, d as f64));
            let Some((x, y)) = k.project(&q.coords) else { continue };
            let Some(t) = k.pixel_index(x, y) else { continue };
            if dj[t] > 0.0 {
                out(q.z - dj[t] as f64);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    /// A wall at 2.5 m with a box 1 m in front of it, seen from `x` metres along the wall.
    fn view(k: &Intrinsics, x: f64) -> Vec<f32> {
        let (w, h) = (k.width as usize, k.height as usize);
        let mut d = vec![0f32; w * h];
        for v in 0..h {
            for u in 0..w {
                let (a, b) = ((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy);
                // The box: |X| < 0.3, |Y| < 0.3 at z = 1.5 (world X = camera X + x).
                let on_box = (a * 1.5 + x).abs() < 0.3 && (b * 1.5).abs() < 0.3;
                d[v * w + u] = if on_box { 1.5 } else { 2.5 };
            }
        }
        d
    }

    #[test]
    fn free_space_agreement_prefers_the_true_relative_pose() {
        let k = Intrinsics::PRIMESENSE;
        let at = |x: f64| Pose::from_parts(Translation3::new(x, 0.0, 0.0), UnitQuaternion::identity());
        // Fragment a: frames at x = 0, 0.1; fragment b (its own origin at x = 0.3): frames at 0.3, 0.4.
        let a = FrameSet { depths: vec![view(&k, 0.0), view(&k, 0.1)], poses: vec![at(0.0), at(0.1)] };
        let b = FrameSet { depths: vec![view(&k, 0.3), view(&k, 0.4)], poses: vec![at(0.0), at(0.1)] };
        let truth = fragment_pair_agreement(&k, &a, &b, &at(0.3), 4, 0.02);
        assert!(truth.share().unwrap() > 0.97, "{truth:?}");
        // 10 cm towards the wall: b's surfaces stand in space a saw through.
        let closer = Pose::from_parts(Translation3::new(0.3, 0.0, 0.1), UnitQuaternion::identity());
        let wrong = fragment_pair_agreement(&k, &a, &b, &closer, 4, 0.02);
        assert!(wrong.share().unwrap() < 0.1 && wrong.contradict > 1000, "{wrong:?}");
        // 15 cm along the wall: the wall still agrees (sliding along a plane
        // is seen only at the relief), the box's sides contradict.
        let slid = fragment_pair_agreement(&k, &a, &b, &at(0.45), 4, 0.02);
        assert!(slid.contradict > 2000 && truth.contradict == 0, "{slid:?} vs {truth:?}");
        assert!(slid.share().unwrap() < truth.share().unwrap() - 0.03, "{slid:?} vs {truth:?}");
        assert_eq!(FreeSpaceAgreement::default().share(), None);
    }
}
