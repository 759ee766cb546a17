//! The camera of a fragment folder (`camera.txt`): the depth sensor's image
//! size and pinhole intrinsics, so that whoever registers the folder's
//! fragments later (the free-space check of `registration::verify`) knows
//! which frustum each fragment pose saw. The fragment stage writes it beside
//! `fragment_K.log`; for clouds from elsewhere a user writes it by hand or
//! passes `--camera`. Format: `#` comments, then one line
//! `width height fx fy cx cy` (pixels, 0-based pixel centres).

use crate::error::{Error, Result};
use crate::geometry::Intrinsics;
use std::io::Write;
use std::path::Path;

/// Largest image side accepted (pixels).
const MAX_SIDE: u32 = 16_384;

/// Write the sidecar.
pub fn write_camera(w: &mut dyn Write, k: &Intrinsics) -> std::io::Result<()> {
    writeln!(w, "# matchfuse camera: width height fx fy cx cy (pixels), the sensor of this folder's fragments")?;
    writeln!(w, "{} {} {} {} {} {}", k.width, k.height, k.fx, k.fy, k.cx, k.cy)
}

/// Check six values `width height fx fy cx cy`; the message says which rule broke.
fn from_values(v: &[f64]) -> std::result::Result<Intrinsics, String> {
    if v.len() != 6 {
        return Err(format!("expected 6 numbers `width height fx fy cx cy`, found {}", v.len()));
    }
    let side = |x: f64, name: &str| -> std::result::Result<u32, String> {
        if x.fract() == 0.0 && x >= 1.0 && x <= MAX_SIDE as f64 {
            Ok(x as u32)
        } else {
            Err(format!("{name} = {x}: expected a whole number of pixels from 1 to {MAX_SIDE}"))
        }
    };
    let (width, height) = (side(v[0], "width")?, side(v[1], "height")?);
    for (x, name) in [(v[2], "fx"), (v[3], "fy")] {
        if !(x.is_finite() && x > 0.0) {
            return Err(format!("{name} = {x}: expected a focal length > 0 pixels"));
        }
    }
    for (x, name, size) in [(v[4], "cx", width), (v[5], "cy", height)] {
        if !(x.is_finite() && x >= -0.5 && x <= size as f64 - 0.5) {
            return Err(format!(
                "{name} = {x}: expected a principal point inside the image (-0.5 to {})",
                size as f64 - 0.5
            ));
        }
    }
    Ok(Intrinsics { width, height, fx: v[2], fy: v[3], cx: v[4], cy: v[5] })
}

/// Parse the sidecar's text (`path` names it in errors).
pub fn parse_camera(text: &str, path: &Path) -> Result<Intrinsics> {
    let mut lines =
        text.lines().enumerate().map(|(k, l)| (k + 1, l.trim())).filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let Some((line, row)) = lines.next() else {
        return Err(Error::input(path, "expected a line `width height fx fy cx cy`, found none"));
    };
    if let Some((extra, _)) = lines.next() {
        return Err(Error::input_at(path, extra, "expected one camera line, found a second"));
    }
    let mut v = Vec::new();
    for tok in row.split_whitespace() {
        v.push(
            tok.parse::<f64>().map_err(|_| Error::input_at(path, line, format!("expected a number, found `{tok}`")))?,
        );
    }
    from_values(&v).map_err(|m| Error::input_at(path, line, m))
}

/// Read `path`.
pub fn read_camera(path: &Path) -> Result<Intrinsics> {
    parse_camera(&crate::io::text::read_text(path)?, path)
}

/// A `--camera` value: `fx,fy,cx,cy,width,height`.
pub fn parse_camera_flag(s: &str) -> std::result::Result<Intrinsics, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>().map_err(|_| format!("--camera {s}: `{t}` is not a number")))
        .collect::<std::result::Result<_, _>>()?;
    if v.len() != 6 {
        return Err(format!("--camera {s}: expected fx,fy,cx,cy,width,height (6 numbers), found {}", v.len()));
    }
    from_values(&[v[4], v[5], v[0], v[1], v[2], v[3]]).map_err(|m| format!("--camera {s}: {m}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sidecar_round_trips_and_names_the_broken_field() {
        let k = Intrinsics { width: 640, height: 480, fx: 585.0, fy: 585.0, cx: 320.0, cy: 240.0 };
        let mut buf = Vec::new();
        write_camera(&mut buf, &k).unwrap();
        let p = Path::new("frags/camera.txt");
        assert_eq!(parse_camera(std::str::from_utf8(&buf).unwrap(), p).unwrap(), k);
        let e = parse_camera("# c\n640 480 -5 585 320 240\n", p).unwrap_err().to_string();
        assert!(e.contains("frags/camera.txt:2") && e.contains("fx = -5"), "{e}");
        let e = parse_camera("640.5 480 585 585 320 240", p).unwrap_err().to_string();
        assert!(e.contains("width"), "{e}");
        let e = parse_camera("640 480 585 585 900 240", p).unwrap_err().to_string();
        assert!(e.contains("cx = 900"), "{e}");
        assert!(parse_camera("640 480 585 585 320 240\n1 2 3 4 5 6", p).unwrap_err().to_string().contains(":2"));
        assert!(parse_camera("# nothing\n", p).is_err());
        assert!(parse_camera("640 480 585 585 320 NaN", p).is_err());
        assert_eq!(parse_camera_flag("585,585,320,240,640,480").unwrap(), k);
        assert!(parse_camera_flag("585,585,320,240").unwrap_err().contains("6 numbers"));
        assert!(parse_camera_flag("585,585,320,x,640,480").unwrap_err().contains("`x`"));
    }
}
