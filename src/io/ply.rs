//! PLY output for triangle meshes and point clouds (binary little-endian or
//! ASCII), written by hand: a plain loop is far faster than generic PLY
//! crates. Used for `gt_mesh.ply` now and for fragments and meshes later.

use std::io::Write;

/// An indexed triangle mesh with optional per-vertex colours.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    pub vertices: Vec<[f32; 3]>,
    /// Empty, or one per vertex.
    pub colors: Vec<[u8; 3]>,
    /// Empty, or one per vertex.
    pub normals: Vec<[f32; 3]>,
    /// Empty for a point cloud.
    pub triangles: Vec<[u32; 3]>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyFormat {
    BinaryLittleEndian,
    Ascii,
}

pub fn write_mesh(w: &mut dyn Write, mesh: &Mesh, format: PlyFormat) -> std::io::Result<()> {
    let has_color = !mesh.colors.is_empty();
    let has_normal = !mesh.normals.is_empty();
    assert!(!has_color || mesh.colors.len() == mesh.vertices.len(), "one colour per vertex");
    assert!(!has_normal || mesh.normals.len() == mesh.vertices.len(), "one normal per vertex");
    let fmt = match format {
        PlyFormat::BinaryLittleEndian => "binary_little_endian",
        PlyFormat::Ascii => "ascii",
    };
    writeln!(w, "ply\nformat {fmt} 1.0\ncomment matchfuse")?;
    writeln!(w, "element vertex {}", mesh.vertices.len())?;
    writeln!(w, "property float x\nproperty float y\nproperty float z")?;
    if has_normal {
        writeln!(w, "property float nx\nproperty float ny\nproperty float nz")?;
    }
    if has_color {
        writeln!(w, "property uchar red\nproperty uchar green\nproperty uchar blue")?;
    }
    if !mesh.triangles.is_empty() {
        writeln!(w, "element face {}\nproperty list uchar int vertex_indices", mesh.triangles.len())?;
    }
    writeln!(w, "end_header")?;
    match format {
        PlyFormat::Ascii => {
            for (k, v) in mesh.vertices.iter().enumerate() {
                write!(w, "{} {} {}", v[0], v[1], v[2])?;
                if has_normal {
                    let n = mesh.normals[k];
                    write!(w, " {} {} {}", n[0], n[1], n[2])?;
                }
                if has_color {
                    let c = mesh.colors[k];
                    write!(w, " {} {} {}", c[0], c[1], c[2])?;
                }
                writeln!(w)?;
            }
            for t in &mesh.triangles {
                writeln!(w, "3 {} {} {}", t[0], t[1], t[2])?;
            }
        }
        PlyFormat::BinaryLittleEndian => {
            let stride = 12 + if has_normal { 12 } else { 0 } + if has_color { 3 } else { 0 };
            let mut buf = Vec::with_capacity(mesh.vertices.len() * stride + mesh.triangles.len() * 13);
            for (k, v) in mesh.vertices.iter().enumerate() {
                for c in v {
                    buf.extend_from_slice(&c.to_le_bytes());
                }
                if has_normal {
                    for c in &mesh.normals[k] {
                        buf.extend_from_slice(&c.to_le_bytes());
                    }
                }
                if has_color {
                    buf.extend_from_slice(&mesh.colors[k]);
                }
            }
            for t in &mesh.triangles {
                buf.push(3);
                for i in t {
                    buf.extend_from_slice(&(*i as i32).to_le_bytes());
                }
            }
            w.write_all(&buf)?;
        }
    }
    Ok(())
}

/// Scalar types of PLY properties.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(&self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn read_le(&self, b: &[u8]) -> f64 {
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    }
}

#[derive(Debug, Clone)]
struct Property {
    name: String,
    ty: Scalar,
    /// For list properties: the count type.
    list: Option<Scalar>,
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

/// Read a PLY mesh or point cloud (ASCII or binary little-endian): vertex
/// positions, colours (`red green blue` when present) and triangles (faces
/// with more corners are fanned). Other elements and properties are skipped.
pub fn read_mesh(bytes: &[u8]) -> Result<Mesh, String> {
    let header_end = bytes.windows(10).position(|w| w == b"end_header").ok_or("no `end_header` line")?;
    let mut body = header_end + 10;
    while body < bytes.len() && bytes[body] != b'\n' {
        body += 1;
    }
    body += 1;
    let header = std::str::from_utf8(&bytes[..header_end]).map_err(|_| "header is not text")?;
    let mut lines = header.lines();
    if lines.next().map(str::trim) != Some("ply") {
        return Err("not a PLY file (first line is not `ply`)".into());
    }
    let mut binary = false;
    let mut elements: Vec<Element> = Vec::new();
    for l in lines {
        let t: Vec<&str> = l.split_whitespace().collect();
        match t.first().copied() {
            Some("format") => match t.get(1).copied() {
                Some("ascii") => binary = false,
                Some("binary_little_endian") => binary = true,
                Some(other) => return Err(format!("unsupported PLY format `{other}`")),
                None => return Err("format line without a format".into()),
            },
            Some("element") => {
                let count = t.get(2).and_then(|c| c.parse().ok()).ok_or_else(|| format!("bad element line `{l}`"))?;
                elements.push(Element { name: t.get(1).unwrap_or(&"").to_string(), count, props: Vec::new() });
            }
            Some("property") => {
                let e = elements.last_mut().ok_or("property before any element")?;
                let p = if t.get(1) == Some(&"list") {
                    let ct =
                        t.get(2).and_then(|s| Scalar::parse(s)).ok_or_else(|| format!("bad list property `{l}`"))?;
                    let ty =
                        t.get(3).and_then(|s| Scalar::parse(s)).ok_or_else(|| format!("bad list property `{l}`"))?;
                    Property { name: t.get(4).unwrap_or(&"").to_string(), ty, list: Some(ct) }
                } else {
                    let ty = t.get(1).and_then(|s| Scalar::parse(s)).ok_or_else(|| format!("bad property `{l}`"))?;
                    Property { name: t.get(2).unwrap_or(&"").to_string(), ty, list: None }
                };
                e.props.push(p);
            }
            _ => {}
        }
    }
    let mut mesh = Mesh::default();
    let data = &bytes[body.min(bytes.len())..];
    let mut pos = 0usize;
    let mut tokens = if binary {
        None
    } else {
        Some(std::str::from_utf8(data).map_err(|_| "ASCII body is not text")?.split_ascii_whitespace())
    };
    let mut next = |ty: Scalar| -> Result<f64, String> {
        match tokens.as_mut() {
            Some(it) => {
                it.next().ok_or("unexpected end of data")?.parse::<f64>().map_err(|_| "bad number in body".to_string())
            }
            None => {
                let n = ty.size();
                if pos + n > data.len() {
                    return Err("unexpected end of data".into());
                }
                let v = ty.read_le(&data[pos..pos + n]);
                pos += n;
                Ok(v)
            }
        }
    };
    for e in &elements {
        let idx = |n: &str| e.props.iter().position(|p| p.name == n);
        let (ix, iy, iz) = (idx("x"), idx("y"), idx("z"));
        let (ir, ig, ib) = (idx("red"), idx("green"), idx("blue"));
        let (inx, iny, inz) = (idx("nx"), idx("ny"), idx("nz"));
        let mut vals = vec![0.0; e.props.len()];
        for _ in 0..e.count {
            let mut face: Vec<u32> = Vec::new();
            for (k, p) in e.props.iter().enumerate() {
                if let Some(ct) = p.list {
                    let n = next(ct)? as usize;
                    let keep = e.name == "face" && (p.name == "vertex_indices" || p.name == "vertex_index");
                    for _ in 0..n {
                        let v = next(p.ty)?;
                        if keep {
                            face.push(v as u32);
                        }
                    }
                } else {
                    vals[k] = next(p.ty)?;
                }
            }
            if e.name == "vertex" {
                if let (Some(x), Some(y), Some(z)) = (ix, iy, iz) {
                    mesh.vertices.push([vals[x] as f32, vals[y] as f32, vals[z] as f32]);
                }
                if let (Some(r), Some(g), Some(b)) = (ir, ig, ib) {
                    mesh.colors.push([vals[r] as u8, vals[g] as u8, vals[b] as u8]);
                }
                if let (Some(a), Some(b), Some(c)) = (inx, iny, inz) {
                    mesh.normals.push([vals[a] as f32, vals[b] as f32, vals[c] as f32]);
                }
            } else if e.name == "face" {
                for k in 1..face.len().saturating_sub(1) {
                    mesh.triangles.push([face[0], face[k], face[k + 1]]);
                }
            }
        }
    }
    if let Some(bad) = mesh.triangles.iter().flatten().find(|&&i| i as usize >= mesh.vertices.len()) {
        return Err(format!("face index {bad} out of range ({} vertices)", mesh.vertices.len()));
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Mesh {
        Mesh {
            vertices: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.5], [0.25, 1.0, -2.0]],
            colors: vec![[1, 2, 3], [250, 0, 7], [9, 9, 9]],
            normals: vec![[0.0, 0.0, 1.0], [0.6, 0.8, 0.0], [-1.0, 0.0, 0.0]],
            triangles: vec![[0, 1, 2]],
        }
    }

    #[test]
    fn round_trips_binary_and_ascii() {
        for fmt in [PlyFormat::BinaryLittleEndian, PlyFormat::Ascii] {
            let mut buf = Vec::new();
            write_mesh(&mut buf, &sample(), fmt).unwrap();
            assert_eq!(read_mesh(&buf).unwrap(), sample(), "{fmt:?}");
        }
    }
}
