//! 3DMatch / 7-Scenes RGB-D layout: `camera-intrinsics.txt` (or RealSense's
//! `intrinsics.K.txt`) and `seq-XX/frame-XXXXXX.{color.png,depth.png,pose.txt}`,
//! or the same frames flat in the root; any sub-folder holding frames counts
//! as a sequence (e.g. `fragment-1-rgbd-frames`). Depth is uint16 mm; 0 and
//! 65535 are invalid. Poses are 4×4 camera-to-world.

use super::{file_name, list_dirs, list_files, read_intrinsics_file, Dataset, FrameEntry, Layout, PoseRef};
use crate::error::{Error, Result};
use crate::geometry::Intrinsics;
use crate::io::images::DepthEncoding;
use std::path::{Path, PathBuf};

pub const INTRINSICS_FILES: [&str; 2] = ["camera-intrinsics.txt", "intrinsics.K.txt"];

fn has_frames(dir: &Path) -> bool {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok()).any(|e| {
                let n = e.file_name().to_string_lossy().into_owned();
                n.starts_with("frame-") && n.ends_with(".depth.png")
            })
        })
        .unwrap_or(false)
}

fn sequence_dirs(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if has_frames(dir) {
        out.push(dir.to_path_buf());
    }
    if let Ok(subs) = list_dirs(dir) {
        out.extend(subs.into_iter().filter(|s| has_frames(s)));
    }
    out
}

/// Frames in the folder itself, or an intrinsics file beside sequence folders.
pub fn looks_like(dir: &Path) -> bool {
    has_frames(dir) || (INTRINSICS_FILES.iter().any(|n| dir.join(n).is_file()) && !sequence_dirs(dir).is_empty())
}

pub fn index(dir: &Path, intrinsics: Option<Intrinsics>) -> Result<Dataset> {
    let (k, source) = match INTRINSICS_FILES.iter().map(|n| dir.join(n)).find(|p| p.is_file()) {
        Some(p) => (read_intrinsics_file(&p)?, p.display().to_string()),
        None => match intrinsics {
            Some(k) => (k, "scene config".to_string()),
            None => {
                return Err(Error::input(
                    dir.join(INTRINSICS_FILES[0]),
                    "missing camera intrinsics: expected a 3x3 matrix file camera-intrinsics.txt (or intrinsics.K.txt) in the dataset folder, or `intrinsics:` in the scene",
                ))
            }
        },
    };
    let seqs = sequence_dirs(dir);
    if seqs.is_empty() {
        return Err(Error::input(dir, "no frame-XXXXXX.depth.png files in the folder or its seq-XX sub-folders"));
    }
    let mut frames = Vec::new();
    let mut names = Vec::new();
    for (s, sdir) in seqs.iter().enumerate() {
        names.push(if sdir == dir { ".".to_string() } else { file_name(sdir) });
        for depth in list_files(sdir)?.into_iter().filter(|p| {
            let n = file_name(p);
            n.starts_with("frame-") && n.ends_with(".depth.png")
        }) {
            let stem = file_name(&depth).trim_end_matches(".depth.png").to_string();
            let color =
                ["color.png", "color.jpg"].iter().map(|ext| sdir.join(format!("{stem}.{ext}"))).find(|p| p.is_file());
            let pose_path = sdir.join(format!("{stem}.pose.txt"));
            let pose = if pose_path.is_file() { PoseRef::File(pose_path) } else { PoseRef::None };
            let name = if sdir == dir { stem } else { format!("{}/{stem}", file_name(sdir)) };
            frames.push(FrameEntry { name, depth, color, pose, timestamp: None, sequence: s });
        }
    }
    Ok(Dataset {
        layout: Layout::ThreeDMatch,
        root: dir.to_path_buf(),
        intrinsics: k,
        intrinsics_source: source,
        depth_encoding: DepthEncoding::MILLIMETRES,
        frames,
        sequences: names,
        natural_pairs: None,
        colour_mapping: None,
    })
}
