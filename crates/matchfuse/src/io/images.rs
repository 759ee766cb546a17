//! Depth and colour image decoding and encoding. Depth PNGs are 16-bit
//! single-channel; what a raw value means (millimetres, 1/5000 m, SUN3D's
//! 3-bit circular shift) is a `DepthEncoding`.

use crate::error::{Error, IoContext, Result};
use image::{DynamicImage, ImageReader};
use serde::Serialize;
use std::path::Path;

/// How a dataset stores depth in a 16-bit PNG.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum DepthEncoding {
    /// Plain integer units (`metres_per_unit`), 0 invalid; `invalid_max`:
    /// 65535 is invalid too (raw 7-Scenes).
    Plain { metres_per_unit: f64, invalid_max: bool },
    /// SUN3D / APC: stored value rotated right by 3 bits: `d = (v >> 3) | (v << 13)`.
    Rotated3 { metres_per_unit: f64 },
}

impl DepthEncoding {
    pub const MILLIMETRES: DepthEncoding = DepthEncoding::Plain { metres_per_unit: 0.001, invalid_max: true };
    pub const TUM: DepthEncoding = DepthEncoding::Plain { metres_per_unit: 1.0 / 5000.0, invalid_max: false };
    pub const SUN3D: DepthEncoding = DepthEncoding::Rotated3 { metres_per_unit: 0.001 };
    pub const APC: DepthEncoding = DepthEncoding::Rotated3 { metres_per_unit: 0.0001 };

    /// Metres per stored unit when the stored value is the depth itself
    /// (not for the bit-rotated SUN3D / APC encoding).
    pub fn plain_metres_per_unit(&self) -> Option<f64> {
        match *self {
            DepthEncoding::Plain { metres_per_unit, .. } => Some(metres_per_unit),
            DepthEncoding::Rotated3 { .. } => None,
        }
    }

    #[inline]
    pub fn decode(&self, v: u16) -> f32 {
        match *self {
            DepthEncoding::Plain { metres_per_unit, invalid_max } => {
                if v == 0 || (invalid_max && v == u16::MAX) {
                    0.0
                } else {
                    (v as f64 * metres_per_unit) as f32
                }
            }
            DepthEncoding::Rotated3 { metres_per_unit } => {
                let d = v.rotate_right(3);
                if d == 0 {
                    0.0
                } else {
                    (d as f64 * metres_per_unit) as f32
                }
            }
        }
    }

    #[inline]
    pub fn encode(&self, metres: f32) -> u16 {
        let unit = match *self {
            DepthEncoding::Plain { metres_per_unit, .. } | DepthEncoding::Rotated3 { metres_per_unit } => {
                metres_per_unit
            }
        };
        let max = if matches!(self, DepthEncoding::Plain { invalid_max: true, .. }) { 65534.0 } else { 65535.0 };
        let raw =
            if metres.is_finite() && metres > 0.0 { (metres as f64 / unit).round().clamp(0.0, max) as u16 } else { 0 };
        match self {
            DepthEncoding::Plain { .. } => raw,
            DepthEncoding::Rotated3 { .. } => raw.rotate_left(3),
        }
    }

    pub fn name(&self) -> &'static str {
        match *self {
            DepthEncoding::Plain { metres_per_unit, .. } if (metres_per_unit - 0.001).abs() < 1e-12 => "uint16 mm",
            DepthEncoding::Plain { metres_per_unit, .. } if (metres_per_unit - 0.0002).abs() < 1e-12 => "uint16 / 5000",
            DepthEncoding::Plain { .. } => "uint16 scaled",
            DepthEncoding::Rotated3 { metres_per_unit } if (metres_per_unit - 0.001).abs() < 1e-12 => {
                "uint16 mm, 3-bit rotated"
            }
            DepthEncoding::Rotated3 { .. } => "uint16 0.1 mm, 3-bit rotated",
        }
    }
}

/// Largest image side accepted (a 16384² 16-bit depth image is 512 MiB).
pub const MAX_IMAGE_SIDE: u32 = 16384;

/// Decode with the dimensions checked against [`MAX_IMAGE_SIDE`] and the
/// decoder's allocations capped at 1 GiB before any pixel is allocated.
fn decode_image(path: &Path) -> Result<DynamicImage> {
    let reader = ImageReader::open(path).with_path(path)?;
    let mut reader = reader.with_guessed_format().with_path(path)?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits.max_alloc = Some(1 << 30);
    reader.limits(limits);
    reader.decode().map_err(|e| Error::input(path, format!("cannot decode image: {e}")))
}

/// Read a 16-bit single-channel depth PNG: (width, height, raw values).
pub fn read_depth_raw(path: &Path) -> Result<(u32, u32, Vec<u16>)> {
    let img = decode_image(path)?;
    let (w, h) = (img.width(), img.height());
    match img {
        DynamicImage::ImageLuma16(buf) => Ok((w, h, buf.into_raw())),
        other => {
            Err(Error::input(path, format!("expected a 16-bit single-channel depth image, found {:?}", other.color())))
        }
    }
}

/// Read a depth image in metres (0 = invalid).
pub fn read_depth(path: &Path, enc: DepthEncoding) -> Result<(u32, u32, Vec<f32>)> {
    let (w, h, raw) = read_depth_raw(path)?;
    Ok((w, h, raw.into_iter().map(|v| enc.decode(v)).collect()))
}

/// Read a colour image as interleaved RGB8.
pub fn read_color(path: &Path) -> Result<(u32, u32, Vec<u8>)> {
    let img = decode_image(path)?;
    let (w, h) = (img.width(), img.height());
    Ok((w, h, img.into_rgb8().into_raw()))
}

/// Encode a 16-bit grey PNG into bytes.
pub fn encode_png_u16(width: u32, height: u32, data: &[u16]) -> Result<Vec<u8>> {
    let buf: image::ImageBuffer<image::Luma<u16>, &[u16]> = image::ImageBuffer::from_raw(width, height, data)
        .ok_or_else(|| Error::Internal("depth buffer size mismatch".into()))?;
    let mut out = std::io::Cursor::new(Vec::new());
    buf.write_to(&mut out, image::ImageFormat::Png).map_err(|e| Error::Internal(format!("png encode: {e}")))?;
    Ok(out.into_inner())
}

/// Encode an RGB8 PNG into bytes.
pub fn encode_png_rgb(width: u32, height: u32, data: &[u8]) -> Result<Vec<u8>> {
    let buf: image::ImageBuffer<image::Rgb<u8>, &[u8]> = image::ImageBuffer::from_raw(width, height, data)
        .ok_or_else(|| Error::Internal("colour buffer size mismatch".into()))?;
    let mut out = std::io::Cursor::new(Vec::new());
    buf.write_to(&mut out, image::ImageFormat::Png).map_err(|e| Error::Internal(format!("png encode: {e}")))?;
    Ok(out.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotated_depth_round_trips() {
        for enc in [DepthEncoding::SUN3D, DepthEncoding::APC, DepthEncoding::MILLIMETRES, DepthEncoding::TUM] {
            for m in [0.4f32, 1.234, 3.9] {
                let v = enc.encode(m);
                assert!((enc.decode(v) - m).abs() < 2e-4, "{enc:?} {m}");
            }
            assert_eq!(enc.decode(enc.encode(0.0)), 0.0);
        }
        // SUN3D: raw 2000 mm stored as rotate_left(3).
        assert_eq!(DepthEncoding::SUN3D.decode(2000u16.rotate_left(3)), 2.0);
        assert_eq!(DepthEncoding::MILLIMETRES.decode(65535), 0.0);
    }
}
