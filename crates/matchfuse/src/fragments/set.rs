//! The on-disk fragment set: one folder holding
//!
//! * `fragments.log` — each fragment's base pose (world_from_fragment), as
//!   `.log` blocks `k k n`;
//! * `fragment_K.log` — the poses of fragment K's frames in its own
//!   coordinates (fragment_from_camera), blocks `frame frame frames`;
//! * `cloud_bin_K.ply` — its surface points (3DMatch's name), `mesh_K.ply`
//!   its mesh;
//! * `camera.txt` — the depth camera the frames were taken with;
//! * `fragments.json` — per-fragment summaries of the build;
//! * in the 3DMatch benchmark's layout, `cloud_bin_K.info.txt` — the
//!   fragment's world pose instead of `fragments.log`.
//!
//! This is the only code that spells those names; everything else asks a
//! [`FragmentSet`] for a path or its contents.

use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Pose};
use crate::io::trajectory::{log_to_trajectory, read_log};
use std::path::{Path, PathBuf};

/// The camera file of a fragment folder.
pub const CAMERA_FILE: &str = "camera.txt";

/// A folder of fragments (see the module documentation for its files).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FragmentSet {
    pub dir: PathBuf,
}

impl FragmentSet {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// The fragment set a cloud file belongs to and its index, when the
    /// file is named `cloud_bin_K.ply`.
    pub fn of_cloud(cloud: &Path) -> Option<(Self, usize)> {
        let k = cloud_index(cloud.file_name()?.to_str()?)?;
        Some((Self::new(cloud.parent().unwrap_or(Path::new(""))), k))
    }

    /// `fragments.log`: the base poses.
    pub fn bases_path(&self) -> PathBuf {
        self.dir.join("fragments.log")
    }

    /// `fragment_K.log`: fragment K's frame poses.
    pub fn frames_path(&self, k: usize) -> PathBuf {
        self.dir.join(format!("fragment_{k}.log"))
    }

    /// `cloud_bin_K.ply`: fragment K's surface points.
    pub fn cloud_path(&self, k: usize) -> PathBuf {
        self.dir.join(format!("cloud_bin_{k}.ply"))
    }

    /// `cloud_bin_K.info.txt`: fragment K's world pose in the 3DMatch benchmark's layout.
    pub fn info_path(&self, k: usize) -> PathBuf {
        self.dir.join(format!("cloud_bin_{k}.info.txt"))
    }

    /// `mesh_K.ply`: fragment K's mesh.
    pub fn mesh_path(&self, k: usize) -> PathBuf {
        self.dir.join(format!("mesh_{k}.ply"))
    }

    /// `camera.txt`: the depth camera.
    pub fn camera_path(&self) -> PathBuf {
        self.dir.join(CAMERA_FILE)
    }

    /// `fragments.json`: the build's per-fragment summaries.
    pub fn summaries_path(&self) -> PathBuf {
        self.dir.join("fragments.json")
    }

    /// Whether the folder holds a built set (its `fragments.log`).
    pub fn is_built(&self) -> bool {
        self.bases_path().is_file()
    }

    /// world_from_fragment of every fragment (`fragments.log`).
    pub fn read_bases(&self) -> Result<Vec<Pose>> {
        let path = self.bases_path();
        log_to_trajectory(&read_log(&path)?, &path)
    }

    /// Fragment K's frames (dataset indices) and their fragment_from_camera poses.
    pub fn read_frames(&self, k: usize) -> Result<(Vec<usize>, Vec<Pose>)> {
        let path = self.frames_path(k);
        let log = read_log(&path)?;
        let poses = log_to_trajectory(&log, &path)?;
        Ok((log.iter().map(|e| e.i).collect(), poses))
    }

    /// The dataset index of fragment K's first frame.
    pub fn first_frame(&self, k: usize) -> Result<usize> {
        let path = self.frames_path(k);
        Ok(read_log(&path)?.first().ok_or_else(|| Error::input(&path, "no frames"))?.i)
    }

    /// Fragment K's surface points (`cloud_bin_K.ply`).
    pub fn read_cloud(&self, k: usize) -> Result<Vec<[f32; 3]>> {
        crate::registration::pair::read_points(&self.cloud_path(k))
    }

    /// The depth camera, when the folder has `camera.txt`.
    pub fn read_camera(&self) -> Result<Option<Intrinsics>> {
        let p = self.camera_path();
        if p.is_file() {
            crate::io::camera::read_camera(&p).map(Some)
        } else {
            Ok(None)
        }
    }

    /// The indices K of the folder's `cloud_bin_K.ply` files, sorted.
    pub fn cloud_indices(&self) -> Result<Vec<usize>> {
        let rd = std::fs::read_dir(&self.dir).map_err(|e| Error::io(&self.dir, e))?;
        let mut ks: Vec<usize> =
            rd.filter_map(|e| e.ok()).filter_map(|e| e.file_name().to_str().and_then(cloud_index)).collect();
        ks.sort_unstable();
        Ok(ks)
    }
}

/// K of a file named `cloud_bin_K.ply` (K decimal digits).
pub fn cloud_index(file_name: &str) -> Option<usize> {
    let k = file_name.strip_prefix("cloud_bin_")?.strip_suffix(".ply")?;
    if k.is_empty() || !k.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    k.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_indices() {
        let s = FragmentSet::new("/x/fragments");
        assert_eq!(s.cloud_path(3), Path::new("/x/fragments/cloud_bin_3.ply"));
        assert_eq!(s.frames_path(3), Path::new("/x/fragments/fragment_3.log"));
        assert_eq!(FragmentSet::of_cloud(&s.cloud_path(12)), Some((s.clone(), 12)));
        assert_eq!(FragmentSet::of_cloud(Path::new("/x/mesh_1.ply")), None);
        assert_eq!(cloud_index("cloud_bin_.ply"), None);
        assert_eq!(cloud_index("cloud_bin_7.ply"), Some(7));
    }
}
