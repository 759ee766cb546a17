//! TUM RGB-D layout (Sturm et al. 2012): `rgb.txt` and `depth.txt` list
//! `timestamp path`; `groundtruth.txt` holds `t tx ty tz qx qy qz qw`
//! (camera-to-world). Depth is uint16 / 5000 m. Each depth frame is
//! associated with the colour frame and the ground-truth sample of nearest
//! timestamp within `MAX_DT_S` (TUM's associate.py uses 0.02 s).
//! Intrinsics: TUM publishes none in the folder, so the calibrated values of
//! freiburg1/2/3 are chosen by folder name, else the ROS default 525/525/319.5/239.5.

use super::{nearest, Dataset, FrameEntry, Layout, PoseRef};
use crate::error::{Error, Result};
use crate::geometry::Intrinsics;
use crate::io::images::DepthEncoding;
use crate::io::text::read_text;
use crate::io::trajectory::parse_tum;
use std::path::{Path, PathBuf};

pub const MAX_DT_S: f64 = 0.02;

pub fn looks_like(dir: &Path) -> bool {
    dir.join("rgb.txt").is_file() && dir.join("depth.txt").is_file()
}

/// `timestamp relative/path` lines of `rgb.txt` / `depth.txt`.
pub fn parse_list(text: &str, path: &Path, root: &Path) -> Result<Vec<(f64, PathBuf)>> {
    let mut out = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let mut it = l.split_whitespace();
        let (Some(t), Some(p)) = (it.next(), it.next()) else {
            return Err(Error::input_at(path, k + 1, format!("expected `timestamp filename`, found `{l}`")));
        };
        let t: f64 =
            t.parse().map_err(|_| Error::input_at(path, k + 1, format!("expected a timestamp, found `{t}`")))?;
        out.push((t, root.join(p)));
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(out)
}

/// TUM's published calibrations by sensor (fx, fy, cx, cy).
pub fn intrinsics_for(dir: &Path) -> (Intrinsics, &'static str) {
    let name = dir.to_string_lossy().to_lowercase();
    let mk = |fx, fy, cx, cy| Intrinsics { width: 640, height: 480, fx, fy, cx, cy };
    if name.contains("freiburg1") || name.contains("fr1") {
        (mk(517.3, 516.5, 318.6, 255.3), "TUM freiburg1 calibration")
    } else if name.contains("freiburg2") || name.contains("fr2") {
        (mk(520.9, 521.0, 325.1, 249.7), "TUM freiburg2 calibration")
    } else if name.contains("freiburg3") || name.contains("fr3") {
        (mk(535.4, 539.2, 320.1, 247.6), "TUM freiburg3 calibration")
    } else {
        (Intrinsics::PRIMESENSE, "TUM default 525/525/319.5/239.5")
    }
}

pub fn index(dir: &Path, intrinsics: Option<Intrinsics>) -> Result<Dataset> {
    let rgb_path = dir.join("rgb.txt");
    let depth_path = dir.join("depth.txt");
    let rgb = parse_list(&read_text(&rgb_path)?, &rgb_path, dir)?;
    let depth = parse_list(&read_text(&depth_path)?, &depth_path, dir)?;
    let gt_path = dir.join("groundtruth.txt");
    let gt = if gt_path.is_file() { parse_tum(&read_text(&gt_path)?, &gt_path, true)? } else { Vec::new() };
    let rgb_t: Vec<f64> = rgb.iter().map(|r| r.0).collect();
    let gt_t: Vec<f64> = gt.iter().map(|g| g.timestamp).collect();
    let mut frames = Vec::new();
    for (t, dpath) in depth {
        let color = nearest(&rgb_t, t).filter(|&k| (rgb_t[k] - t).abs() <= MAX_DT_S).map(|k| rgb[k].1.clone());
        if color.is_none() && !rgb.is_empty() {
            continue; // unassociated depth frame, as associate.py drops it
        }
        let pose = nearest(&gt_t, t)
            .filter(|&k| (gt_t[k] - t).abs() <= MAX_DT_S)
            .map(|k| PoseRef::Inline(gt[k].pose))
            .unwrap_or(PoseRef::None);
        frames.push(FrameEntry { name: format!("{t:.6}"), depth: dpath, color, pose, timestamp: Some(t), sequence: 0 });
    }
    let (k, src) = match intrinsics {
        Some(k) => (k, "scene config".to_string()),
        None => {
            let (k, s) = intrinsics_for(dir);
            (k, s.to_string())
        }
    };
    Ok(Dataset {
        layout: Layout::Tum,
        root: dir.to_path_buf(),
        intrinsics: k,
        intrinsics_source: src,
        depth_encoding: DepthEncoding::TUM,
        frames,
        sequences: vec![".".into()],
        natural_pairs: None,
        colour_mapping: None,
    })
}
