//! APC 2016 / RealSense layout (apc-vision-toolbox): `cam.info.txt` holds the
//! colour and depth intrinsics and one camera-to-world pose per frame;
//! `frame-XXXXXX.depth.png` is registered to colour, bit-rotated by 3 like
//! SUN3D and in units of 0.1 mm (`rgbd-utils/matlab/readDepth.m`).

use super::{file_name, list_files, Dataset, FrameEntry, Layout, PoseRef};
use crate::error::{Error, Result};
use crate::geometry::{pose_from_matrix, Intrinsics};
use crate::io::images::DepthEncoding;
use crate::io::text::{parse_rows, read_text};
use nalgebra::{Matrix3, Matrix4};
use std::collections::HashMap;
use std::path::Path;

pub fn looks_like(dir: &Path) -> bool {
    dir.join("cam.info.txt").is_file()
}

/// The parsed `cam.info.txt`: colour intrinsics and per-frame poses.
pub struct CamInfo {
    pub color_intrinsics: Matrix3<f64>,
    pub poses: HashMap<String, Matrix4<f64>>,
}

pub fn parse_cam_info(text: &str, path: &Path) -> Result<CamInfo> {
    let lines: Vec<&str> = text.lines().collect();
    let mut color = None;
    let mut poses = HashMap::new();
    let mut k = 0;
    while k < lines.len() {
        let l = lines[k].trim();
        let take = |n: usize, k: usize| -> Result<Vec<f64>> {
            let body: String = lines[k + 1..(k + 1 + n).min(lines.len())].join("\n");
            let rows = parse_rows(&body, path).map_err(|e| match e {
                Error::Input { msg, line, .. } => Error::input_at(path, k + line.unwrap_or(1), msg),
                other => other,
            })?;
            if rows.len() != n || rows.iter().any(|r| r.values.len() != n) {
                return Err(Error::input_at(path, k + 2, format!("expected a {n}x{n} matrix after `{l}`")));
            }
            Ok(rows.into_iter().flat_map(|r| r.values).collect())
        };
        if l.starts_with("# Color camera intrinsic matrix") {
            color = Some(Matrix3::from_row_slice(&take(3, k)?));
            k += 4;
        } else if let Some(rest) = l.strip_prefix("# Camera-to-world extrinsic matrix (camera pose) for ") {
            poses.insert(rest.trim().to_string(), Matrix4::from_row_slice(&take(4, k)?));
            k += 5;
        } else {
            k += 1;
        }
    }
    let color_intrinsics =
        color.ok_or_else(|| Error::input(path, "expected a `# Color camera intrinsic matrix` section"))?;
    Ok(CamInfo { color_intrinsics, poses })
}

pub fn index(dir: &Path, intrinsics: Option<Intrinsics>) -> Result<Dataset> {
    let info_path = dir.join("cam.info.txt");
    let info = parse_cam_info(&read_text(&info_path)?, &info_path)?;
    crate::io::text::check_intrinsic_matrix(&info.color_intrinsics, &info_path)?;
    let mut frames = Vec::new();
    for depth in list_files(dir)?.into_iter().filter(|p| {
        let n = file_name(p);
        n.starts_with("frame-") && n.ends_with(".depth.png")
    }) {
        let stem = file_name(&depth).trim_end_matches(".depth.png").to_string();
        let color = Some(dir.join(format!("{stem}.color.png"))).filter(|p| p.is_file());
        let pose = match info.poses.get(&stem) {
            Some(m) => PoseRef::Inline(
                pose_from_matrix(m).map_err(|e| Error::input(&info_path, format!("pose of {stem}: {e}")))?,
            ),
            None => PoseRef::None,
        };
        frames.push(FrameEntry { name: stem, depth, color, pose, timestamp: None, sequence: 0 });
    }
    let k = intrinsics.unwrap_or_else(|| Intrinsics::from_matrix(0, 0, &info.color_intrinsics));
    Ok(Dataset {
        layout: Layout::Apc,
        root: dir.to_path_buf(),
        intrinsics: k,
        intrinsics_source: info_path.display().to_string(),
        depth_encoding: DepthEncoding::APC,
        frames,
        sequences: vec![".".into()],
        natural_pairs: None,
        colour_mapping: None,
    })
}
