//! SUN3D raw layout (Xiao et al. 2013): `intrinsics.txt` (3×3),
//! `image/<id>-<timestamp>.jpg`, `depth/<id>-<timestamp>.png` stored with a
//! 3-bit circular shift (`d = (v >> 3) | (v << 13)`, then mm) and
//! `extrinsics/*.txt`, of which the last file by name holds one stacked 3×4
//! camera-to-world matrix per colour frame. Each colour frame is paired with
//! the depth frame of nearest timestamp.

use super::{file_name, list_files, nearest, read_intrinsics_file, Dataset, FrameEntry, Layout, PoseRef};
use crate::error::{Error, Result};
use crate::geometry::{pose_from_matrix, Intrinsics};
use crate::io::images::DepthEncoding;
use crate::io::text::{matrix_rows, parse_rows, read_text};
use nalgebra::Matrix4;
use std::path::{Path, PathBuf};

pub fn looks_like(dir: &Path) -> bool {
    dir.join("intrinsics.txt").is_file() && dir.join("image").is_dir() && dir.join("depth").is_dir()
}

/// The timestamp in a SUN3D file name `<id>-<timestamp>.<ext>`.
pub fn timestamp_of(path: &Path) -> Option<f64> {
    let stem = path.file_stem()?.to_string_lossy().into_owned();
    stem.rsplit('-').next()?.parse::<f64>().ok()
}

fn stamped(dir: &Path, exts: &[&str]) -> Result<Vec<(f64, PathBuf)>> {
    let mut out = Vec::new();
    for p in list_files(dir)? {
        let ext = p.extension().map(|e| e.to_string_lossy().to_lowercase()).unwrap_or_default();
        if !exts.contains(&ext.as_str()) {
            continue;
        }
        let t =
            timestamp_of(&p).ok_or_else(|| Error::input(&p, "expected a SUN3D file name `<id>-<timestamp>.<ext>`"))?;
        out.push((t, p));
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(out)
}

pub fn index(dir: &Path, intrinsics: Option<Intrinsics>) -> Result<Dataset> {
    let kpath = dir.join("intrinsics.txt");
    let k = match intrinsics {
        Some(k) => k,
        None => read_intrinsics_file(&kpath)?,
    };
    let images = stamped(&dir.join("image"), &["jpg", "jpeg", "png"])?;
    let depths = stamped(&dir.join("depth"), &["png"])?;
    if images.is_empty() {
        return Err(Error::input(dir.join("image"), "no colour images `<id>-<timestamp>.jpg`"));
    }
    if depths.is_empty() {
        return Err(Error::input(dir.join("depth"), "no depth images `<id>-<timestamp>.png`"));
    }
    let poses = read_extrinsics(dir, images.len())?;
    let dts: Vec<f64> = depths.iter().map(|d| d.0).collect();
    let frames = images
        .iter()
        .enumerate()
        .map(|(n, (t, img))| {
            let d = nearest(&dts, *t).expect("depth list is not empty");
            FrameEntry {
                name: file_name(img),
                depth: depths[d].1.clone(),
                color: Some(img.clone()),
                pose: poses.as_ref().map(|p| PoseRef::Inline(p[n])).unwrap_or(PoseRef::None),
                timestamp: Some(*t),
                sequence: 0,
            }
        })
        .collect();
    Ok(Dataset {
        layout: Layout::Sun3d,
        root: dir.to_path_buf(),
        intrinsics: k,
        intrinsics_source: kpath.display().to_string(),
        depth_encoding: DepthEncoding::SUN3D,
        frames,
        sequences: vec![".".into()],
        natural_pairs: None,
        colour_mapping: None,
    })
}

/// Poses from the last `extrinsics/*.txt` (None when there is no such folder).
fn read_extrinsics(dir: &Path, n_frames: usize) -> Result<Option<Vec<crate::geometry::Pose>>> {
    let edir = dir.join("extrinsics");
    if !edir.is_dir() {
        return Ok(None);
    }
    let Some(last) = list_files(&edir)?.into_iter().rfind(|p| p.extension().is_some_and(|e| e == "txt")) else {
        return Ok(None);
    };
    let rows = parse_rows(&read_text(&last)?, &last)?;
    if rows.len() != 3 * n_frames {
        return Err(Error::input(&last, format!(
            "expected {n_frames} stacked 3x4 camera-to-world matrices ({} rows, one matrix per colour image), found {} rows",
            3 * n_frames,
            rows.len()
        )));
    }
    let mut poses = Vec::with_capacity(n_frames);
    for f in 0..n_frames {
        let v = matrix_rows(&rows, 3 * f, 3, 4, &last, "a 3x4 extrinsic matrix")?;
        let mut m = Matrix4::identity();
        for r in 0..3 {
            for c in 0..4 {
                m[(r, c)] = v[r * 4 + c];
            }
        }
        poses.push(
            pose_from_matrix(&m)
                .map_err(|e| Error::input_at(&last, rows[3 * f].line, format!("not a rigid pose: {e}")))?,
        );
    }
    Ok(Some(poses))
}
