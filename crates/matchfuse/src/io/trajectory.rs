//! Trajectory files.
//!
//! * `.log` (Redwood / Choi et al. 2015, also 3DMatch `gt.log`): blocks of
//!   five lines, a header `i j n` and a 4×4 matrix. For a camera trajectory
//!   the header is `frame frame frames` and the matrix is `world_from_camera`.
//! * TUM: `timestamp tx ty tz qx qy qz qw` per line, `#` comments,
//!   `world_from_camera`.

use crate::error::{Error, Result};
use crate::geometry::{pose_from_matrix, Pose};
use nalgebra::{Matrix4, Quaternion, Translation3, UnitQuaternion};
use std::io::Write;
use std::path::Path;

/// One block of a `.log` file.
#[derive(Debug, Clone, PartialEq)]
pub struct LogEntry {
    pub i: usize,
    pub j: usize,
    pub n: usize,
    pub matrix: Matrix4<f64>,
}

/// Parse a `.log` file's text (`path` is for error messages).
pub fn parse_log(text: &str, path: &Path) -> Result<Vec<LogEntry>> {
    Ok(parse_log_lines(text, path)?.into_iter().map(|(_, e)| e).collect())
}

/// [`parse_log`] with the line of each block's header (for later checks'
/// messages).
pub fn parse_log_lines(text: &str, path: &Path) -> Result<Vec<(usize, LogEntry)>> {
    Ok(parse_blocks(text, path, 4)?
        .into_iter()
        .map(|b| (b.line, LogEntry { i: b.i, j: b.j, n: b.n, matrix: Matrix4::from_row_slice(&b.values) }))
        .collect())
}

/// One block of a `.log`-style file: a header `i j n` and a `size`×`size`
/// matrix (row-major), with the header's line.
pub struct Block {
    pub line: usize,
    pub i: usize,
    pub j: usize,
    pub n: usize,
    pub values: Vec<f64>,
}

/// Parse blocks of `1 + size` non-empty lines: the header `i j n` of
/// non-negative integers, then `size` rows of `size` finite numbers (`.log`:
/// 4, `.info`: 6). Errors name the line.
pub fn parse_blocks(text: &str, path: &Path, size: usize) -> Result<Vec<Block>> {
    let per = size + 1;
    let lines: Vec<(usize, &str)> =
        text.lines().enumerate().map(|(k, l)| (k + 1, l.trim())).filter(|(_, l)| !l.is_empty()).collect();
    if !lines.len().is_multiple_of(per) {
        return Err(Error::input_at(
            path,
            lines.last().map(|l| l.0).unwrap_or(1),
            format!(
                "expected blocks of {per} lines (`i j n` then a {size}x{size} matrix), found {} non-empty lines",
                lines.len()
            ),
        ));
    }
    let mut out = Vec::with_capacity(lines.len() / per);
    for block in lines.chunks(per) {
        let (hl, header) = block[0];
        let ids: Vec<&str> = header.split_whitespace().collect();
        let parse_id = |s: &str| -> Result<usize> {
            s.parse::<usize>().map_err(|_| {
                Error::input_at(
                    path,
                    hl,
                    format!("expected a block header `i j n` of non-negative integers, found `{header}`"),
                )
            })
        };
        if ids.len() != 3 {
            return Err(Error::input_at(path, hl, format!("expected a block header `i j n`, found `{header}`")));
        }
        let (i, j, n) = (parse_id(ids[0])?, parse_id(ids[1])?, parse_id(ids[2])?);
        let mut values = Vec::with_capacity(size * size);
        for &(ln, row) in &block[1..] {
            let vals: Vec<&str> = row.split_whitespace().collect();
            if vals.len() != size {
                return Err(Error::input_at(
                    path,
                    ln,
                    format!("expected {size} numbers in a matrix row, found {}", vals.len()),
                ));
            }
            for v in vals {
                values.push(
                    v.parse::<f64>()
                        .ok()
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| Error::input_at(path, ln, format!("expected a number, found `{v}`")))?,
                );
            }
        }
        out.push(Block { line: hl, i, j, n, values });
    }
    Ok(out)
}

pub fn read_log(path: &Path) -> Result<Vec<LogEntry>> {
    parse_log(&crate::io::text::read_text(path)?, path)
}

pub fn write_log(w: &mut dyn Write, entries: &[LogEntry]) -> std::io::Result<()> {
    for e in entries {
        writeln!(w, "{}\t{}\t{}", e.i, e.j, e.n)?;
        for r in 0..4 {
            writeln!(
                w,
                "{:.10e} {:.10e} {:.10e} {:.10e}",
                e.matrix[(r, 0)],
                e.matrix[(r, 1)],
                e.matrix[(r, 2)],
                e.matrix[(r, 3)]
            )?;
        }
    }
    Ok(())
}

/// Poses of dataset frames as `.log` entries `frame frame n` (`n`: the
/// dataset's frame count), written atomically to `path`.
pub fn write_frame_log(path: &Path, frames: &[usize], poses: &[Pose], n: usize) -> Result<()> {
    let entries: Vec<LogEntry> =
        frames.iter().zip(poses).map(|(&i, p)| LogEntry { i, j: i, n, matrix: p.to_homogeneous() }).collect();
    crate::util::atomic::write_file(path, |w| write_log(w, &entries).map_err(|e| Error::io(path, e)))
}

/// A camera trajectory as `.log` entries `k k n`.
pub fn trajectory_to_log(poses: &[Pose]) -> Vec<LogEntry> {
    let n = poses.len();
    poses.iter().enumerate().map(|(k, p)| LogEntry { i: k, j: k, n, matrix: p.to_homogeneous() }).collect()
}

/// Poses of a `.log` camera trajectory in file order.
pub fn log_to_trajectory(entries: &[LogEntry], path: &Path) -> Result<Vec<Pose>> {
    entries
        .iter()
        .enumerate()
        .map(|(k, e)| {
            pose_from_matrix(&e.matrix)
                .map_err(|err| Error::input(path, format!("block {} (`{} {} {}`): {err}", k + 1, e.i, e.j, e.n)))
        })
        .collect()
}

/// One TUM ground-truth line.
#[derive(Debug, Clone, PartialEq)]
pub struct Stamped {
    pub timestamp: f64,
    pub pose: Pose,
}

/// Parse TUM trajectory text. `with_timestamp = false` reads lines of
/// `tx ty tz qx qy qz qw` without a timestamp (timestamps are then 0, 1, …).
pub fn parse_tum(text: &str, path: &Path, with_timestamp: bool) -> Result<Vec<Stamped>> {
    let rows = crate::io::text::parse_rows(text, path)?;
    let want = if with_timestamp { 8 } else { 7 };
    let mut out = Vec::with_capacity(rows.len());
    for (k, r) in rows.iter().enumerate() {
        if r.values.len() != want {
            let form = if with_timestamp { "timestamp tx ty tz qx qy qz qw" } else { "tx ty tz qx qy qz qw" };
            return Err(Error::input_at(
                path,
                r.line,
                format!("expected {want} numbers `{form}`, found {}", r.values.len()),
            ));
        }
        let (t, v) = if with_timestamp { (r.values[0], &r.values[1..]) } else { (k as f64, &r.values[..]) };
        let q = Quaternion::new(v[6], v[3], v[4], v[5]);
        if (q.norm() - 1.0).abs() > 0.01 {
            return Err(Error::input_at(path, r.line, format!("expected a unit quaternion, |q| = {:.4}", q.norm())));
        }
        let pose = Pose::from_parts(Translation3::new(v[0], v[1], v[2]), UnitQuaternion::from_quaternion(q));
        out.push(Stamped { timestamp: t, pose });
    }
    Ok(out)
}

pub fn write_tum(w: &mut dyn Write, poses: &[Stamped]) -> std::io::Result<()> {
    writeln!(w, "# timestamp tx ty tz qx qy qz qw")?;
    for s in poses {
        let t = s.pose.translation.vector;
        let q = s.pose.rotation.quaternion();
        writeln!(w, "{:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}", s.timestamp, t.x, t.y, t.z, q.i, q.j, q.k, q.w)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn log_round_trip() {
        let poses: Vec<Pose> = (0..3)
            .map(|k| Pose::new(Vector3::new(k as f64, 0.5, -1.0), Vector3::new(0.1 * k as f64, 0.2, 0.0)))
            .collect();
        let mut buf = Vec::new();
        write_log(&mut buf, &trajectory_to_log(&poses)).unwrap();
        let back = log_to_trajectory(
            &parse_log(std::str::from_utf8(&buf).unwrap(), Path::new("t.log")).unwrap(),
            Path::new("t.log"),
        )
        .unwrap();
        for (a, b) in poses.iter().zip(&back) {
            assert!((a.to_homogeneous() - b.to_homogeneous()).abs().max() < 1e-9);
        }
    }

    #[test]
    fn log_errors_name_lines() {
        let e = parse_log("0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 zz\n0 0 0 1\n", Path::new("a.log")).unwrap_err().to_string();
        assert!(e.contains("a.log:4"), "{e}");
        let e = parse_log("0 0 1\n1 0 0 0\n", Path::new("a.log")).unwrap_err().to_string();
        assert!(e.contains("blocks of 5"), "{e}");
    }

    #[test]
    fn tum_round_trip() {
        let s = vec![Stamped {
            timestamp: 1305031102.2159,
            pose: Pose::new(Vector3::new(1.3, 0.6, 1.6), Vector3::new(0.3, -0.2, 0.1)),
        }];
        let mut buf = Vec::new();
        write_tum(&mut buf, &s).unwrap();
        let back = parse_tum(std::str::from_utf8(&buf).unwrap(), Path::new("gt.txt"), true).unwrap();
        assert!((back[0].timestamp - s[0].timestamp).abs() < 1e-6);
        assert!((back[0].pose.to_homogeneous() - s[0].pose.to_homogeneous()).abs().max() < 1e-8);
    }
}
