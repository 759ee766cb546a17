//! Pose consistency check (`matchfuse check-poses`): warp each frame's depth
//! into a frame `gap` steps later (same sequence) with the dataset's poses
//! and count the pixels whose predicted depth agrees with the measured one
//! within a tolerance. This is how the sample READMEs validated their poses;
//! wrong or mis-ordered poses, wrong intrinsics or a wrong depth scale all
//! show up as a low fraction.

use crate::datasets::Dataset;
use crate::error::{Error, Result};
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
    let j_from_i = pj.inverse() * pi;
    let k = &ds.intrinsics;
    let w = k.width as usize;
    let mut dz = Vec::new();
    for (idx, &d) in fi.depth_m.iter().enumerate() {
        if d <= 0.0 {
            continue;
        }
        let p = k.backproject((idx % w) as f64, (idx / w) as f64, d as f64);
        let q = j_from_i * Point3::from(p);
        let Some((u, v)) = k.project(&q.coords) else { continue };
        let Some(t) = k.pixel_index(u, v) else { continue };
        let dj = fj.depth_m[t];
        if dj > 0.0 {
            dz.push((q.z - dj as f64).abs() as f32);
        }
    }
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
