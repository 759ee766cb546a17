//! Dataset readers. Each layout module only *indexes* a folder (which files
//! make frame k, where its pose comes from, how depth is encoded); frames are
//! decoded on demand by [`Dataset::read_frame`], so a 1000-frame sequence is
//! never held in memory at once.
//!
//! Layouts: 3DMatch / 7-Scenes RGB-D (also the flat variant), SUN3D raw, TUM
//! RGB-D, Redwood / ICL-NUIM, APC / RealSense (`cam.info.txt`), and the
//! TUM frame-pair layout of `tum-fr1-pairs`.

pub mod apc;
pub mod colour_align;
pub mod redwood;
pub mod scene;
pub mod stats;
pub mod sun3d;
pub mod threedmatch;
pub mod tum;
pub mod tum_pairs;
pub mod writer;

use crate::error::{Error, IoContext, Result};
use crate::geometry::{pose_from_matrix, Intrinsics, Pose};
use crate::io::images::{read_color, read_depth, DepthEncoding};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A dataset's layout, size, camera and what it holds.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetSummary {
    pub path: String,
    pub layout: &'static str,
    pub frames: usize,
    pub sequences: Vec<String>,
    pub width: u32,
    pub height: u32,
    /// fx, fy, cx, cy (pixels).
    pub intrinsics: [f64; 4],
    pub intrinsics_source: String,
    pub depth_encoding: &'static str,
    pub has_poses: bool,
    pub has_color: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    #[serde(rename = "3dmatch")]
    #[cfg_attr(feature = "clap", value(name = "3dmatch"))]
    ThreeDMatch,
    Sun3d,
    Tum,
    Redwood,
    Apc,
    TumPairs,
}

impl Layout {
    pub const ALL: [Layout; 6] =
        [Layout::ThreeDMatch, Layout::Sun3d, Layout::Tum, Layout::Redwood, Layout::Apc, Layout::TumPairs];

    pub fn name(&self) -> &'static str {
        match self {
            Layout::ThreeDMatch => "3dmatch",
            Layout::Sun3d => "sun3d",
            Layout::Tum => "tum",
            Layout::Redwood => "redwood",
            Layout::Apc => "apc",
            Layout::TumPairs => "tum-pairs",
        }
    }

    pub fn parse(s: &str) -> Option<Layout> {
        Layout::ALL.into_iter().find(|l| l.name() == s)
    }

    /// Does `dir` look like this layout (cheap, file names only)?
    fn matches(&self, dir: &Path) -> bool {
        match self {
            Layout::ThreeDMatch => threedmatch::looks_like(dir),
            Layout::Sun3d => sun3d::looks_like(dir),
            Layout::Tum => tum::looks_like(dir),
            Layout::Redwood => redwood::looks_like(dir),
            Layout::Apc => apc::looks_like(dir),
            Layout::TumPairs => tum_pairs::looks_like(dir),
        }
    }

    fn index(&self, dir: &Path, intrinsics: Option<Intrinsics>) -> Result<Dataset> {
        match self {
            Layout::ThreeDMatch => threedmatch::index(dir, intrinsics),
            Layout::Sun3d => sun3d::index(dir, intrinsics),
            Layout::Tum => tum::index(dir, intrinsics),
            Layout::Redwood => redwood::index(dir, intrinsics),
            Layout::Apc => apc::index(dir, intrinsics),
            Layout::TumPairs => tum_pairs::index(dir, intrinsics),
        }
    }
}

/// Where a frame's pose comes from: parsed at indexing time (trajectory
/// files are small) or a per-frame file read with the frame.
#[derive(Debug, Clone, PartialEq)]
pub enum PoseRef {
    None,
    Inline(Pose),
    File(PathBuf),
}

#[derive(Debug, Clone, PartialEq)]
pub struct FrameEntry {
    pub name: String,
    pub depth: PathBuf,
    pub color: Option<PathBuf>,
    pub pose: PoseRef,
    pub timestamp: Option<f64>,
    /// Index into `Dataset::sequences`.
    pub sequence: usize,
}

/// One decoded RGB-D frame.
#[derive(Debug, Clone)]
pub struct Frame {
    pub index: usize,
    pub name: String,
    pub width: u32,
    pub height: u32,
    /// Depth along the optical axis in metres, row-major; 0 = invalid.
    pub depth_m: Vec<f32>,
    /// Interleaved RGB8, same size as depth; empty when the dataset has no colour.
    pub color: Vec<u8>,
    pub world_from_camera: Option<Pose>,
    pub timestamp: Option<f64>,
}

/// An indexed dataset folder.
#[derive(Debug, Clone)]
pub struct Dataset {
    pub layout: Layout,
    pub root: PathBuf,
    pub intrinsics: Intrinsics,
    /// Where the intrinsics came from (a file, a documented default, or the scene).
    pub intrinsics_source: String,
    pub depth_encoding: DepthEncoding,
    pub frames: Vec<FrameEntry>,
    pub sequences: Vec<String>,
    /// Frame pairs that belong together when the layout defines them
    /// (TUM pairs); otherwise pairs are formed within sequences.
    pub natural_pairs: Option<Vec<(usize, usize)>>,
    /// Where each depth pixel's colour is in the colour image, when colour is
    /// not registered to depth (estimated by `colour_align`); `read_frame`
    /// resamples colour onto the depth pixels with it.
    pub colour_mapping: Option<colour_align::ColourMapping>,
}

impl Dataset {
    /// Index `root`: with `layout`, as that layout; otherwise detect it (also
    /// one level down, for a folder holding exactly one dataset).
    pub fn open(root: &Path, layout: Option<Layout>, intrinsics: Option<Intrinsics>) -> Result<Dataset> {
        if !root.exists() {
            return Err(Error::input(root, "no such folder"));
        }
        if !root.is_dir() {
            return Err(Error::input(root, "expected a dataset folder, found a file"));
        }
        let (dir, layout) = match layout {
            Some(l) => (root.to_path_buf(), l),
            None => detect(root)?,
        };
        let mut ds = layout.index(&dir, intrinsics)?;
        if ds.frames.is_empty() {
            return Err(Error::input(&dir, format!("no frames found for the {} layout", layout.name())));
        }
        let (w, h) = image_size(&ds.frames[0].depth)?;
        if let Some(k) = intrinsics {
            ds.intrinsics = Intrinsics { width: w, height: h, ..k };
            ds.intrinsics_source = "scene config".into();
        } else {
            ds.intrinsics = ds.intrinsics.with_size(w, h);
        }
        Ok(ds)
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    pub fn has_poses(&self) -> bool {
        !self.frames.is_empty() && self.frames.iter().all(|f| f.pose != PoseRef::None)
    }

    /// What the dataset is, as `info` prints it and the run report records it.
    pub fn summary(&self) -> DatasetSummary {
        let k = &self.intrinsics;
        DatasetSummary {
            path: self.root.display().to_string(),
            layout: self.layout.name(),
            frames: self.len(),
            sequences: self.sequences.clone(),
            width: k.width,
            height: k.height,
            intrinsics: k.as_array(),
            intrinsics_source: self.intrinsics_source.clone(),
            depth_encoding: self.depth_encoding.name(),
            has_poses: self.has_poses(),
            has_color: self.frames.iter().all(|f| f.color.is_some()),
        }
    }

    /// Which frames lack a pose, for messages: `k of n frames have no pose
    /// (the first: NAME, beside DEPTH)`; empty when every frame has one.
    pub fn missing_poses(&self) -> String {
        let missing: Vec<&FrameEntry> = self.frames.iter().filter(|f| f.pose == PoseRef::None).collect();
        match missing.first() {
            None => String::new(),
            Some(f) => format!(
                "{} of {} frames have no pose (the first: {}, beside {})",
                missing.len(),
                self.frames.len(),
                f.name,
                f.depth.display()
            ),
        }
    }

    /// Keep frames `start..end` (end exclusive, clamped) with `stride`.
    pub fn select(&mut self, start: usize, end: Option<usize>, stride: usize) {
        let end = end.unwrap_or(self.frames.len()).min(self.frames.len());
        let keep: Vec<usize> = (start.min(end)..end).step_by(stride.max(1)).collect();
        if let Some(pairs) = &self.natural_pairs {
            let remap: std::collections::HashMap<usize, usize> =
                keep.iter().enumerate().map(|(n, &o)| (o, n)).collect();
            self.natural_pairs =
                Some(pairs.iter().filter_map(|(a, b)| Some((*remap.get(a)?, *remap.get(b)?))).collect());
        }
        self.frames = keep.into_iter().map(|k| self.frames[k].clone()).collect();
    }

    /// Decode frame `i`: depth in metres, colour, pose.
    pub fn read_frame(&self, i: usize) -> Result<Frame> {
        self.read_frame_with(i, self.colour_mapping.as_ref())
    }

    /// Frame `i`'s depth alone (metres, row-major; 0 = invalid), checked to
    /// be the size of the first frame's.
    pub fn read_depth(&self, i: usize) -> Result<Vec<f32>> {
        let e = &self.frames[i];
        let (w, h, depth_m) = read_depth(&e.depth, self.depth_encoding)?;
        if (w, h) != (self.intrinsics.width, self.intrinsics.height) {
            return Err(Error::input(
                &e.depth,
                format!(
                    "depth image is {w}x{h}, expected {}x{} like the first frame",
                    self.intrinsics.width, self.intrinsics.height
                ),
            ));
        }
        Ok(depth_m)
    }

    /// `read_frame` with colour resampled by `mapping` (None: colour as stored).
    pub fn read_frame_with(&self, i: usize, mapping: Option<&colour_align::ColourMapping>) -> Result<Frame> {
        let e = &self.frames[i];
        let depth_m = self.read_depth(i)?;
        let (w, h) = (self.intrinsics.width, self.intrinsics.height);
        let color = match &e.color {
            Some(p) => {
                let (cw, ch, rgb) = read_color(p)?;
                if (cw, ch) != (w, h) {
                    return Err(Error::input(p, format!(
                        "colour image is {cw}x{ch} but its depth image {} is {w}x{h}: expected the same size (depth registered to colour)",
                        e.depth.display()
                    )));
                }
                match mapping {
                    Some(m) => m.register(&rgb, &depth_m, &self.intrinsics.with_size(w, h), COLOUR_FALLBACK_DEPTH_M),
                    None => rgb,
                }
            }
            None => Vec::new(),
        };
        let world_from_camera = self.pose(i)?;
        Ok(Frame {
            index: i,
            name: e.name.clone(),
            width: w,
            height: h,
            depth_m,
            color,
            world_from_camera,
            timestamp: e.timestamp,
        })
    }

    /// The pose of frame `i` without decoding its images.
    pub fn pose(&self, i: usize) -> Result<Option<Pose>> {
        match &self.frames[i].pose {
            PoseRef::None => Ok(None),
            PoseRef::Inline(p) => Ok(Some(*p)),
            PoseRef::File(p) => read_pose_file(p).map(Some),
        }
    }

    /// Pairs (i, i + gap) inside each sequence, or the layout's own pairs.
    pub fn pairs_with_gap(&self, gap: usize) -> Vec<(usize, usize)> {
        self.pairs_with_gap_every(gap, 1)
    }

    /// Like `pairs_with_gap`, with first frames `every` frames apart
    /// (counted from the start of each sequence).
    pub fn pairs_with_gap_every(&self, gap: usize, every: usize) -> Vec<(usize, usize)> {
        if let Some(p) = &self.natural_pairs {
            return p.clone();
        }
        let mut out = Vec::new();
        let mut seq_start = 0;
        for i in 0..self.frames.len() {
            if i > 0 && self.frames[i].sequence != self.frames[i - 1].sequence {
                seq_start = i;
            }
            let j = i + gap;
            if (i - seq_start) % every.max(1) == 0
                && j < self.frames.len()
                && self.frames[i].sequence == self.frames[j].sequence
            {
                out.push((i, j));
            }
        }
        out
    }
}

/// The parallax depth of pixels without depth when colour is resampled onto
/// depth (indoor scenes' typical range; such pixels take part in nothing
/// geometric, their colour only fills SIFT's image between valid ones).
const COLOUR_FALLBACK_DEPTH_M: f64 = 2.0;

/// Read a 4×4 camera-to-world pose text file.
pub fn read_pose_file(path: &Path) -> Result<Pose> {
    let m = crate::io::text::read_matrix4(path)?;
    pose_from_matrix(&m).map_err(|e| Error::input(path, format!("not a rigid camera pose: {e}")))
}

fn image_size(path: &Path) -> Result<(u32, u32)> {
    image::ImageReader::open(path)
        .with_path(path)?
        .with_guessed_format()
        .with_path(path)?
        .into_dimensions()
        .map_err(|e| Error::input(path, format!("cannot read image header: {e}")))
}

/// Find the layout of `root`, or of its one sub-folder that holds a dataset.
pub fn detect(root: &Path) -> Result<(PathBuf, Layout)> {
    let here: Vec<Layout> = detection_order().into_iter().filter(|l| l.matches(root)).collect();
    if let Some(l) = here.first() {
        return Ok((root.to_path_buf(), *l));
    }
    let mut found = Vec::new();
    for sub in list_dirs(root)? {
        if let Some(l) = detection_order().into_iter().find(|l| l.matches(&sub)) {
            found.push((sub, l));
        }
    }
    match found.len() {
        1 => Ok(found.pop().unwrap()),
        0 => {
            let empty = std::fs::read_dir(root).with_path(root)?.next().is_none();
            let what = if empty { "the folder is empty" } else { "no known dataset layout" };
            Err(Error::input(root, format!(
                "{what}: expected a 3DMatch/7-Scenes folder (camera-intrinsics.txt + frame-XXXXXX.depth.png), SUN3D (intrinsics.txt, image/, depth/), TUM (rgb.txt, depth.txt), Redwood (color/, depth/), APC (cam.info.txt) or TUM pairs (case_*/dep_prev.png)"
            )))
        }
        _ => Err(Error::input(
            root,
            format!(
                "holds several datasets ({}): point at one of them",
                found.iter().map(|(p, l)| format!("{} [{}]", p.display(), l.name())).collect::<Vec<_>>().join(", ")
            ),
        )),
    }
}

fn detection_order() -> [Layout; 6] {
    [Layout::Tum, Layout::Sun3d, Layout::Apc, Layout::TumPairs, Layout::Redwood, Layout::ThreeDMatch]
}

/// Sorted file names in `dir` (not folders).
pub fn list_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_path(dir)?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.is_file())
        .collect();
    out.sort();
    Ok(out)
}

/// Sorted sub-folders of `dir`.
pub fn list_dirs(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_path(dir)?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    out.sort();
    Ok(out)
}

pub(crate) fn file_name(p: &Path) -> String {
    p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

/// Read a 3×3 intrinsics file into `Intrinsics` (size filled in later).
pub(crate) fn read_intrinsics_file(path: &Path) -> Result<Intrinsics> {
    let k = crate::io::text::read_matrix3(path)?;
    crate::io::text::check_intrinsic_matrix(&k, path)?;
    Ok(Intrinsics::from_matrix(0, 0, &k))
}

/// Index of the element of sorted `ts` nearest to `t`.
pub(crate) fn nearest(ts: &[f64], t: f64) -> Option<usize> {
    if ts.is_empty() {
        return None;
    }
    let k = ts.partition_point(|&x| x < t);
    let mut best = k.min(ts.len() - 1);
    if k > 0 && (t - ts[k - 1]).abs() <= (ts[best] - t).abs() {
        best = k - 1;
    }
    Some(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_picks_closest() {
        let ts = [0.0, 1.0, 2.0, 3.5];
        assert_eq!(nearest(&ts, -1.0), Some(0));
        assert_eq!(nearest(&ts, 1.4), Some(1));
        assert_eq!(nearest(&ts, 1.6), Some(2));
        assert_eq!(nearest(&ts, 9.0), Some(3));
        assert_eq!(nearest(&[], 1.0), None);
    }

    #[test]
    fn layout_names_round_trip() {
        for l in Layout::ALL {
            assert_eq!(Layout::parse(l.name()), Some(l));
        }
    }
}
