//! Whitespace-separated numeric text, as in 3DMatch's `camera-intrinsics.txt`
//! and `frame-XXXXXX.pose.txt`, SUN3D's `intrinsics.txt` and extrinsics
//! stacks. Parse errors carry the 1-based line number.

use crate::error::{Error, IoContext, Result};
use nalgebra::{Matrix3, Matrix4};
use std::path::Path;

/// A row of numbers with the line it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct NumberRow {
    pub line: usize,
    pub values: Vec<f64>,
}

/// Parse every non-empty, non-comment (`#`) line into numbers.
pub fn parse_rows(text: &str, path: &Path) -> Result<Vec<NumberRow>> {
    let mut rows = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut values = Vec::new();
        for tok in line.split(|c: char| c.is_whitespace() || c == ',').filter(|t| !t.is_empty()) {
            let v: f64 =
                tok.parse().map_err(|_| Error::input_at(path, k + 1, format!("expected a number, found `{tok}`")))?;
            if !v.is_finite() {
                return Err(Error::input_at(path, k + 1, format!("expected a finite number, found `{tok}`")));
            }
            values.push(v);
        }
        rows.push(NumberRow { line: k + 1, values });
    }
    Ok(rows)
}

pub fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).with_path(path)?;
    String::from_utf8(bytes).map_err(|_| Error::input(path, "expected a UTF-8 text file"))
}

/// Take `n` rows of `m` numbers each from `rows[start..]`.
pub fn matrix_rows(rows: &[NumberRow], start: usize, n: usize, m: usize, path: &Path, what: &str) -> Result<Vec<f64>> {
    if rows.len() < start + n {
        let line = rows.last().map(|r| r.line).unwrap_or(1);
        return Err(Error::input_at(
            path,
            line,
            format!("expected {n} rows of {m} numbers for {what}, found {}", rows.len() - start.min(rows.len())),
        ));
    }
    let mut out = Vec::with_capacity(n * m);
    for r in &rows[start..start + n] {
        if r.values.len() != m {
            return Err(Error::input_at(
                path,
                r.line,
                format!("expected {m} numbers in a row of {what}, found {}", r.values.len()),
            ));
        }
        out.extend_from_slice(&r.values);
    }
    Ok(out)
}

/// Read a 3×3 intrinsic matrix (9 numbers in 3 rows).
pub fn read_matrix3(path: &Path) -> Result<Matrix3<f64>> {
    let text = read_text(path)?;
    let rows = parse_rows(&text, path)?;
    if rows.len() != 3 {
        let line = rows.get(3).map(|r| r.line).unwrap_or(rows.last().map(|r| r.line).unwrap_or(1));
        return Err(Error::input_at(
            path,
            line,
            format!("expected a 3x3 matrix (3 rows of 3 numbers), found {} rows", rows.len()),
        ));
    }
    let v = matrix_rows(&rows, 0, 3, 3, path, "a 3x3 matrix")?;
    Ok(Matrix3::from_row_slice(&v))
}

/// Check that `k` looks like a pinhole camera matrix.
pub fn check_intrinsic_matrix(k: &Matrix3<f64>, path: &Path) -> Result<()> {
    let ok = k[(0, 0)] > 0.0
        && k[(1, 1)] > 0.0
        && k[(1, 0)] == 0.0
        && k[(2, 0)] == 0.0
        && k[(2, 1)] == 0.0
        && (k[(2, 2)] - 1.0).abs() < 1e-9;
    if ok {
        Ok(())
    } else {
        Err(Error::input(path, "expected a pinhole intrinsic matrix [fx 0 cx; 0 fy cy; 0 0 1] with fx, fy > 0"))
    }
}

/// Read a 4×4 pose matrix file.
pub fn read_matrix4(path: &Path) -> Result<Matrix4<f64>> {
    let text = read_text(path)?;
    parse_matrix4(&text, path)
}

pub fn parse_matrix4(text: &str, path: &Path) -> Result<Matrix4<f64>> {
    let rows = parse_rows(text, path)?;
    if rows.len() != 4 {
        let line = rows.last().map(|r| r.line).unwrap_or(1);
        return Err(Error::input_at(
            path,
            line,
            format!("expected a 4x4 matrix (4 rows of 4 numbers), found {} rows", rows.len()),
        ));
    }
    let v = matrix_rows(&rows, 0, 4, 4, path, "a 4x4 matrix")?;
    Ok(Matrix4::from_row_slice(&v))
}

/// Format a 4×4 matrix as four rows with full precision.
pub fn format_matrix4(m: &Matrix4<f64>) -> String {
    let mut s = String::new();
    for r in 0..4 {
        let row: Vec<String> = (0..4).map(|c| format!("{:.17e}", m[(r, c)])).collect();
        s.push_str(&row.join(" "));
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_with_line_numbers() {
        let p = Path::new("pose.txt");
        let m = parse_matrix4("1 0 0 1\n0 1 0 2\n\n0 0 1 3\n0 0 0 1\n", p).unwrap();
        assert_eq!(m[(2, 3)], 3.0);
        let e = parse_matrix4("1 0 0 1\n0 1 x 2\n0 0 1 3\n0 0 0 1\n", p).unwrap_err().to_string();
        assert!(e.contains("pose.txt:2") && e.contains("`x`"), "{e}");
        let e = parse_matrix4("1 0 0 1\n0 1 0\n0 0 1 3\n0 0 0 1\n", p).unwrap_err().to_string();
        assert!(e.contains("pose.txt:2") && e.contains("expected 4 numbers"), "{e}");
    }
}
