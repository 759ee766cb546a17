//! Redwood / ICL-NUIM layout (Choi et al. 2015, Handa et al. 2014):
//! `color/*.jpg|png` and `depth/*.png` (uint16 mm) matched by sorted order,
//! a camera trajectory in `.log` format (`trajectory.log`, or the one `.log`
//! that is not `odometry.log`), intrinsics from an Open3D camera JSON
//! (`intrinsic_matrix`, column-major) beside or one level above, else
//! PrimeSense 525/525/319.5/239.5.

use super::{file_name, list_files, Dataset, FrameEntry, Layout, PoseRef};
use crate::error::{Error, Result};
use crate::geometry::Intrinsics;
use crate::io::images::DepthEncoding;
use crate::io::text::read_text;
use crate::io::trajectory::{log_to_trajectory, read_log};
use std::path::{Path, PathBuf};

pub fn looks_like(dir: &Path) -> bool {
    dir.join("color").is_dir() && dir.join("depth").is_dir()
}

fn images(dir: &Path, exts: &[&str]) -> Result<Vec<PathBuf>> {
    Ok(list_files(dir)?
        .into_iter()
        .filter(|p| p.extension().map(|e| exts.contains(&e.to_string_lossy().to_lowercase().as_str())).unwrap_or(false))
        .collect())
}

fn trajectory_file(dir: &Path) -> Result<Option<PathBuf>> {
    let t = dir.join("trajectory.log");
    if t.is_file() {
        return Ok(Some(t));
    }
    let logs: Vec<PathBuf> = list_files(dir)?
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "log") && file_name(p) != "odometry.log")
        .collect();
    Ok(if logs.len() == 1 { logs.into_iter().next() } else { None })
}

/// Open3D camera JSON: `width`, `height`, `intrinsic_matrix` (9, column-major).
pub fn parse_camera_json(text: &str, path: &Path) -> Result<Intrinsics> {
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| Error::input_at(path, e.line(), format!("invalid JSON: {e}")))?;
    let m: Vec<f64> = v
        .get("intrinsic_matrix")
        .and_then(|m| m.as_array())
        .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
        .unwrap_or_default();
    if m.len() != 9 {
        return Err(Error::input(path, "expected `intrinsic_matrix` with 9 numbers (column-major 3x3)"));
    }
    let w = v.get("width").and_then(|x| x.as_u64()).unwrap_or(0) as u32;
    let h = v.get("height").and_then(|x| x.as_u64()).unwrap_or(0) as u32;
    if m[0] <= 0.0 || m[4] <= 0.0 {
        return Err(Error::input(path, "expected fx, fy > 0 in `intrinsic_matrix`"));
    }
    Ok(Intrinsics { width: w, height: h, fx: m[0], fy: m[4], cx: m[6], cy: m[7] })
}

fn camera_json(dir: &Path) -> Option<PathBuf> {
    let candidates = ["camera_intrinsic.json", "camera_primesense.json", "camera.json", "intrinsic.json"];
    for d in [dir.to_path_buf(), dir.join("..")] {
        for c in candidates {
            let p = d.join(c);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

pub fn index(dir: &Path, intrinsics: Option<Intrinsics>) -> Result<Dataset> {
    let colors = images(&dir.join("color"), &["jpg", "jpeg", "png"])?;
    let depths = images(&dir.join("depth"), &["png"])?;
    if !colors.is_empty() && colors.len() != depths.len() {
        return Err(Error::input(
            dir,
            format!(
                "color/ has {} images but depth/ has {}: expected one colour image per depth image",
                colors.len(),
                depths.len()
            ),
        ));
    }
    let poses = match trajectory_file(dir)? {
        Some(p) => {
            let t = log_to_trajectory(&read_log(&p)?, &p)?;
            if t.len() != depths.len() {
                return Err(Error::input(
                    &p,
                    format!("trajectory has {} poses but depth/ has {} images", t.len(), depths.len()),
                ));
            }
            Some(t)
        }
        None => None,
    };
    let frames = depths
        .iter()
        .enumerate()
        .map(|(k, d)| FrameEntry {
            name: d.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
            depth: d.clone(),
            color: colors.get(k).cloned(),
            pose: poses.as_ref().map(|p| PoseRef::Inline(p[k])).unwrap_or(PoseRef::None),
            timestamp: None,
            sequence: 0,
        })
        .collect();
    let (k, src) = match (intrinsics, camera_json(dir)) {
        (Some(k), _) => (k, "scene config".to_string()),
        (None, Some(p)) => (parse_camera_json(&read_text(&p)?, &p)?, p.display().to_string()),
        (None, None) => (Intrinsics::PRIMESENSE, "PrimeSense default 525/525/319.5/239.5".to_string()),
    };
    Ok(Dataset {
        layout: Layout::Redwood,
        root: dir.to_path_buf(),
        intrinsics: k,
        intrinsics_source: src,
        depth_encoding: DepthEncoding::MILLIMETRES,
        frames,
        sequences: vec![".".into()],
        natural_pairs: None,
        colour_mapping: None,
    })
}
