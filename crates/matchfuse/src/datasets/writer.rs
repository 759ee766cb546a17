//! Writer for the 3DMatch RGB-D layout: `camera-intrinsics.txt` and
//! `seq-XX/frame-XXXXXX.{color.png,depth.png,pose.txt}` (depth uint16 mm,
//! pose 4×4 camera-to-world). Every file is written atomically.

use crate::error::Result;
use crate::geometry::{Intrinsics, Pose};
use crate::io::images::{encode_png_rgb, encode_png_u16, DepthEncoding};
use crate::io::text::format_matrix4;
use crate::util::atomic::write_bytes;
use std::path::{Path, PathBuf};

pub fn write_intrinsics(dir: &Path, k: &Intrinsics) -> Result<()> {
    let m = k.matrix();
    let mut s = String::new();
    for r in 0..3 {
        s.push_str(&format!("{:.8e}\t{:.8e}\t{:.8e}\n", m[(r, 0)], m[(r, 1)], m[(r, 2)]));
    }
    write_bytes(&dir.join("camera-intrinsics.txt"), s.as_bytes())
}

pub fn sequence_dir(dir: &Path, seq: usize) -> PathBuf {
    dir.join(format!("seq-{seq:02}"))
}

/// Encode a metric depth map as uint16 millimetres (0 = invalid).
pub fn depth_to_mm(depth_m: &[f32]) -> Vec<u16> {
    depth_m.iter().map(|&d| DepthEncoding::MILLIMETRES.encode(d)).collect()
}

/// Write one frame; `depth_mm` is already encoded.
pub fn write_frame(
    seq_dir: &Path,
    index: usize,
    k: &Intrinsics,
    depth_mm: &[u16],
    color: &[u8],
    world_from_camera: Option<&Pose>,
) -> Result<()> {
    let stem = seq_dir.join(format!("frame-{index:06}"));
    let with = |ext: &str| PathBuf::from(format!("{}.{ext}", stem.display()));
    write_bytes(&with("depth.png"), &encode_png_u16(k.width, k.height, depth_mm)?)?;
    if !color.is_empty() {
        write_bytes(&with("color.png"), &encode_png_rgb(k.width, k.height, color)?)?;
    }
    if let Some(p) = world_from_camera {
        write_bytes(&with("pose.txt"), format_matrix4(&p.to_homogeneous()).as_bytes())?;
    }
    Ok(())
}
