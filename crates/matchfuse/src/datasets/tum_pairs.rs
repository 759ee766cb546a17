//! The TUM frame-pair layout of `tum-fr1-pairs` (dense-rgbd-visual-odometry's
//! examples): `case_N/{img,dep,pose}_{prev,curr}` with depth /5000 and
//! one-line `tx ty tz qx qy qz qw` poses, intrinsics in `kinect_params.txt`
//! (3×3) beside the cases. Each case is one natural frame pair.

use super::{file_name, list_dirs, read_intrinsics_file, Dataset, FrameEntry, Layout, PoseRef};
use crate::error::{Error, Result};
use crate::geometry::Intrinsics;
use crate::io::images::DepthEncoding;
use crate::io::text::read_text;
use crate::io::trajectory::parse_tum;
use std::path::{Path, PathBuf};

fn is_case(dir: &Path) -> bool {
    dir.join("dep_prev.png").is_file() && dir.join("dep_curr.png").is_file()
}

fn cases(dir: &Path) -> Vec<PathBuf> {
    if is_case(dir) {
        return vec![dir.to_path_buf()];
    }
    list_dirs(dir).map(|d| d.into_iter().filter(|c| is_case(c)).collect()).unwrap_or_default()
}

pub fn looks_like(dir: &Path) -> bool {
    !cases(dir).is_empty()
}

pub fn index(dir: &Path, intrinsics: Option<Intrinsics>) -> Result<Dataset> {
    let params = [dir.join("kinect_params.txt"), dir.join("../kinect_params.txt")].into_iter().find(|p| p.is_file());
    let (k, source) = match (params, intrinsics) {
        (Some(p), _) => (read_intrinsics_file(&p)?, p.display().to_string()),
        (None, Some(k)) => (k, "scene config".into()),
        (None, None) => (Intrinsics::PRIMESENSE, "default 525/525/319.5/239.5 (no kinect_params.txt)".into()),
    };
    let mut frames = Vec::new();
    let mut sequences = Vec::new();
    let mut pairs = Vec::new();
    for (s, case) in cases(dir).into_iter().enumerate() {
        sequences.push(file_name(&case));
        for which in ["prev", "curr"] {
            let pose_path = case.join(format!("pose_{which}.txt"));
            let pose = if pose_path.is_file() {
                let st = parse_tum(&read_text(&pose_path)?, &pose_path, false)?;
                if st.len() != 1 {
                    return Err(Error::input(
                        &pose_path,
                        format!("expected one pose line `tx ty tz qx qy qz qw`, found {}", st.len()),
                    ));
                }
                PoseRef::Inline(st[0].pose)
            } else {
                PoseRef::None
            };
            let color = Some(case.join(format!("img_{which}.png"))).filter(|p| p.is_file());
            frames.push(FrameEntry {
                name: format!("{}/{which}", file_name(&case)),
                depth: case.join(format!("dep_{which}.png")),
                color,
                pose,
                timestamp: None,
                sequence: s,
            });
        }
        pairs.push((frames.len() - 2, frames.len() - 1));
    }
    Ok(Dataset {
        layout: Layout::TumPairs,
        root: dir.to_path_buf(),
        intrinsics: k,
        intrinsics_source: source,
        depth_encoding: DepthEncoding::TUM,
        frames,
        sequences,
        natural_pairs: Some(pairs),
        colour_mapping: None,
    })
}
