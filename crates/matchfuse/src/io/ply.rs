//! PLY output for triangle meshes and point clouds (binary little-endian or
//! ASCII), written by hand: a plain loop is far faster than generic PLY
//! crates. Writes the ground-truth mesh, the fragments' clouds and meshes,
//! and the exported mesh; reads clouds and meshes back.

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

    fn is_float(&self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }

    /// The range of an integer type (None for floats).
    fn int_range(&self) -> Option<(f64, f64)> {
        Some(match self {
            Scalar::I8 => (i8::MIN as f64, i8::MAX as f64),
            Scalar::U8 => (0.0, u8::MAX as f64),
            Scalar::I16 => (i16::MIN as f64, i16::MAX as f64),
            Scalar::U16 => (0.0, u16::MAX as f64),
            Scalar::I32 => (i32::MIN as f64, i32::MAX as f64),
            Scalar::U32 => (0.0, u32::MAX as f64),
            Scalar::F32 | Scalar::F64 => return None,
        })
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

    fn name(&self) -> &'static str {
        match self {
            Scalar::I8 => "char",
            Scalar::U8 => "uchar",
            Scalar::I16 => "short",
            Scalar::U16 => "ushort",
            Scalar::I32 => "int",
            Scalar::U32 => "uint",
            Scalar::F32 => "float",
            Scalar::F64 => "double",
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
    /// Header line of the `element` declaration.
    line: usize,
}

impl Element {
    /// The fewest body bytes (binary) or values (ASCII) one item can take.
    fn min_item(&self, binary: bool) -> usize {
        self.props
            .iter()
            .map(|p| match (binary, p.list) {
                (true, Some(ct)) => ct.size(),
                (true, None) => p.ty.size(),
                (false, _) => 1,
            })
            .sum()
    }
}

/// Most corners one face may have (fanned into `corners − 2` triangles).
const MAX_FACE_CORNERS: usize = 1 << 16;

/// The parsed header: elements in file order, the body's format and offset.
struct Header {
    binary: bool,
    elements: Vec<Element>,
    /// Byte offset of the body.
    body: usize,
    /// Line number of the body's first line (ASCII errors).
    body_line: usize,
}

fn parse_header(bytes: &[u8]) -> Result<Header, String> {
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let mut format: Option<bool> = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        if pos >= bytes.len() {
            return Err("no `end_header` line: the header ends before the file does".into());
        }
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map(|k| pos + k).unwrap_or(bytes.len());
        line_no += 1;
        let raw = &bytes[pos..end];
        pos = end + 1;
        let l = std::str::from_utf8(raw).map_err(|_| format!("header line {line_no} is not text"))?.trim();
        let t: Vec<&str> = l.split_whitespace().collect();
        if line_no == 1 {
            if l != "ply" {
                return Err("not a PLY file (first line is not `ply`)".into());
            }
            continue;
        }
        let bad = |what: &str| format!("header line {line_no}: {what}, found `{l}`");
        match t.first().copied() {
            Some("end_header") => break,
            Some("format") => {
                format = Some(match t.get(1).copied() {
                    Some("ascii") => false,
                    Some("binary_little_endian") => true,
                    Some(other) => {
                        return Err(format!(
                    "header line {line_no}: unsupported PLY format `{other}` (expected ascii or binary_little_endian)"
                ))
                    }
                    None => return Err(bad("expected `format ascii|binary_little_endian 1.0`")),
                })
            }
            Some("element") => {
                let (Some(name), Some(count), None) = (t.get(1), t.get(2), t.get(3)) else {
                    return Err(bad("expected `element NAME COUNT`"));
                };
                let count: usize = count.parse().map_err(|_| bad("expected a non-negative element count"))?;
                if elements.iter().any(|e| e.name == *name) {
                    return Err(bad(&format!("element `{name}` is declared twice")));
                }
                elements.push(Element { name: name.to_string(), count, props: Vec::new(), line: line_no });
            }
            Some("property") => {
                let e = elements.last_mut().ok_or_else(|| bad("a property before any element"))?;
                let p = if t.get(1) == Some(&"list") {
                    let (Some(ct), Some(ty), Some(name), None) = (
                        t.get(2).and_then(|s| Scalar::parse(s)),
                        t.get(3).and_then(|s| Scalar::parse(s)),
                        t.get(4),
                        t.get(5),
                    ) else {
                        return Err(bad("expected `property list COUNT_TYPE TYPE NAME`"));
                    };
                    if ct.is_float() {
                        return Err(bad("a list's count type must be an integer type"));
                    }
                    Property { name: name.to_string(), ty, list: Some(ct) }
                } else {
                    let (Some(ty), Some(name), None) = (t.get(1).and_then(|s| Scalar::parse(s)), t.get(2), t.get(3))
                    else {
                        return Err(bad("expected `property TYPE NAME` with TYPE char, uchar, short, ushort, int, uint, float or double"));
                    };
                    Property { name: name.to_string(), ty, list: None }
                };
                if e.props.iter().any(|q| q.name == p.name) {
                    return Err(bad(&format!("property `{}` of element `{}` is declared twice", p.name, e.name)));
                }
                e.props.push(p);
            }
            Some("comment") | Some("obj_info") | None => {}
            Some(_) => return Err(bad("expected format, element, property, comment or end_header")),
        }
    }
    let binary = format.ok_or("the header has no `format` line")?;
    Ok(Header { binary, elements, body: pos.min(bytes.len()), body_line: line_no + 1 })
}

/// The body's values, read in order: binary little-endian or ASCII tokens
/// (with the line each came from, for errors).
struct Body<'a> {
    data: &'a [u8],
    pos: usize,
    binary: bool,
    line: usize,
}

impl Body<'_> {
    fn next(&mut self, ty: Scalar) -> Result<f64, String> {
        if self.binary {
            let n = ty.size();
            if self.pos + n > self.data.len() {
                return Err("unexpected end of data".into());
            }
            let v = ty.read_le(&self.data[self.pos..self.pos + n]);
            self.pos += n;
            return Ok(v);
        }
        let (tok, line) = self.token().ok_or("unexpected end of data")?;
        let v: f64 = tok.parse().map_err(|_| format!("line {line}: expected a {} value, found `{tok}`", ty.name()))?;
        if let Some((lo, hi)) = ty.int_range() {
            if v.fract() != 0.0 || v < lo || v > hi {
                return Err(format!("line {line}: `{tok}` is not a {} ({lo}..{hi})", ty.name()));
            }
        }
        Ok(v)
    }

    /// The next whitespace-separated ASCII token and its line.
    fn token(&mut self) -> Option<(&str, usize)> {
        while self.pos < self.data.len() && self.data[self.pos].is_ascii_whitespace() {
            if self.data[self.pos] == b'\n' {
                self.line += 1;
            }
            self.pos += 1;
        }
        if self.pos >= self.data.len() {
            return None;
        }
        let start = self.pos;
        while self.pos < self.data.len() && !self.data[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        // Non-UTF-8 bytes become a token that fails to parse as a number.
        Some((std::str::from_utf8(&self.data[start..self.pos]).unwrap_or("\u{fffd}"), self.line))
    }

    fn where_(&self) -> String {
        if self.binary {
            format!("body byte {}", self.pos)
        } else {
            format!("line {}", self.line)
        }
    }
}

/// Read a PLY mesh or point cloud (ASCII or binary little-endian): vertex
/// positions, normals and colours when present, and triangles (faces with
/// more corners are fanned). Other elements and properties are skipped.
///
/// Every count in the header is checked against the body's length before
/// anything is allocated, and every value against its type: integer values
/// in range, colours 0–255 (or 0–1 as floats), face indices whole, ≥ 0 and
/// below the vertex count, coordinates and normals finite. The result takes
/// at most about 24 bytes of memory per byte of input (a face of 255 corners
/// in 256 bytes fans into 253 triangles of 12 bytes, doubled by `Vec`
/// growth).
pub fn read_mesh(bytes: &[u8]) -> Result<Mesh, String> {
    let h = parse_header(bytes)?;
    let data = &bytes[h.body..];
    check_counts(&h, data)?;
    let mut body = Body { data, pos: 0, binary: h.binary, line: h.body_line };
    let mut mesh = Mesh::default();
    let mut faces_read = false;
    let mut vertices_read = false;
    for e in &h.elements {
        if e.props.is_empty() {
            continue;
        }
        let idx = |n: &str| e.props.iter().position(|p| p.name == n && p.list.is_none());
        let triple = |a: &str, b: &str, c: &str| match (idx(a), idx(b), idx(c)) {
            (Some(x), Some(y), Some(z)) => Some([x, y, z]),
            _ => None,
        };
        let is_vertex = e.name == "vertex";
        let is_face = e.name == "face";
        let (pos, rgb, nrm) = (triple("x", "y", "z"), triple("red", "green", "blue"), triple("nx", "ny", "nz"));
        if is_vertex {
            if pos.is_none() {
                return Err(format!("header line {}: element `vertex` has no x, y and z properties", e.line));
            }
            mesh.vertices.reserve(e.count);
            if rgb.is_some() {
                mesh.colors.reserve(e.count);
            }
            if nrm.is_some() {
                mesh.normals.reserve(e.count);
            }
        }
        let face_prop =
            e.props.iter().position(|p| p.list.is_some() && (p.name == "vertex_indices" || p.name == "vertex_index"));
        if is_face && face_prop.is_none() {
            return Err(format!("header line {}: element `face` has no `vertex_indices` list", e.line));
        }
        let mut vals = vec![0.0; e.props.len()];
        let mut face: Vec<u32> = Vec::new();
        vertices_read |= is_vertex && e.count == 0;
        for item in 0..e.count {
            face.clear();
            for (k, p) in e.props.iter().enumerate() {
                let Some(ct) = p.list else {
                    vals[k] = body.next(p.ty)?;
                    continue;
                };
                let at = body.where_();
                let n = body.next(ct)?;
                if n < 0.0 || n.fract() != 0.0 {
                    return Err(format!("{at}: list length {n} of `{}` {item} is not a count", e.name));
                }
                let n = n as usize;
                let keep = is_face && Some(k) == face_prop;
                if keep && n > MAX_FACE_CORNERS {
                    return Err(format!("{at}: face {item} has {n} corners (at most {MAX_FACE_CORNERS})"));
                }
                for _ in 0..n {
                    let at = body.where_();
                    let v = body.next(p.ty)?;
                    if keep {
                        if v < 0.0 || v.fract() != 0.0 || v >= u32::MAX as f64 {
                            return Err(format!("{at}: face {item} has vertex index {v}; expected a whole number ≥ 0"));
                        }
                        if vertices_read && v as usize >= mesh.vertices.len() {
                            return Err(format!(
                                "{at}: face {item} has vertex index {v}; the file has {} vertices",
                                mesh.vertices.len()
                            ));
                        }
                        face.push(v as u32);
                    }
                }
            }
            if is_vertex {
                let [x, y, z] = pos.expect("checked above");
                let v = [vals[x] as f32, vals[y] as f32, vals[z] as f32];
                if !v.iter().all(|c| c.is_finite()) {
                    return Err(format!(
                        "{}: vertex {item} has a coordinate that is not a finite float",
                        body.where_()
                    ));
                }
                mesh.vertices.push(v);
                if let Some([r, g, b]) = rgb {
                    let mut c = [0u8; 3];
                    for (o, &i) in c.iter_mut().zip(&[r, g, b]) {
                        *o = colour_byte(vals[i], e.props[i].ty).ok_or_else(|| {
                            format!(
                                "{}: vertex {item} has colour {}; expected 0..255 (or 0..1 as a float)",
                                body.where_(),
                                vals[i]
                            )
                        })?;
                    }
                    mesh.colors.push(c);
                }
                if let Some([a, b, c]) = nrm {
                    let n = [vals[a] as f32, vals[b] as f32, vals[c] as f32];
                    if !n.iter().all(|c| c.is_finite()) {
                        return Err(format!("{}: vertex {item} has a normal that is not finite", body.where_()));
                    }
                    mesh.normals.push(n);
                }
                vertices_read = item + 1 == e.count;
            } else if is_face {
                if face.len() < 3 {
                    return Err(format!(
                        "{}: face {item} has {} corners; expected at least 3",
                        body.where_(),
                        face.len()
                    ));
                }
                for k in 1..face.len() - 1 {
                    mesh.triangles.push([face[0], face[k], face[k + 1]]);
                }
                faces_read = true;
            }
        }
    }
    let rest = if h.binary { data.len() - body.pos } else { usize::from(body.token().is_some()) };
    if rest > 0 {
        return Err(format!("{}: data after the last element the header declares", body.where_()));
    }
    if faces_read && mesh.vertices.is_empty() {
        return Err("the file has faces but no vertices".into());
    }
    if let Some((t, bad)) = mesh
        .triangles
        .iter()
        .enumerate()
        .find_map(|(t, tri)| tri.iter().find(|&&i| i as usize >= mesh.vertices.len()).map(|&i| (t, i)))
    {
        return Err(format!("triangle {t} has vertex index {bad}; the file has {} vertices", mesh.vertices.len()));
    }
    Ok(mesh)
}

/// Every element's count against the body's length (before anything is
/// allocated): items of no property carry no data; the others must fit.
fn check_counts(h: &Header, data: &[u8]) -> Result<(), String> {
    let mut need = 0usize;
    for e in &h.elements {
        let per = e.min_item(h.binary);
        let total = e.count.checked_mul(per).and_then(|n| need.checked_add(n));
        // An ASCII value is at least one character and one separator.
        let room = if h.binary { data.len() } else { data.len() / 2 + 1 };
        match total {
            Some(t) if t <= room => need = t,
            _ => {
                return Err(format!(
                    "header line {}: {} `{}` elements cannot fit in the {} bytes of the body",
                    e.line,
                    e.count,
                    e.name,
                    data.len()
                ))
            }
        }
    }
    Ok(())
}

/// A colour channel as a byte: integer types 0–255, float types 0–1.
fn colour_byte(v: f64, ty: Scalar) -> Option<u8> {
    if ty.is_float() {
        (0.0..=1.0).contains(&v).then(|| (v * 255.0).round() as u8)
    } else {
        (0.0..=255.0).contains(&v).then_some(v as u8)
    }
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

    fn ascii(body: &str, header: &str) -> Result<Mesh, String> {
        read_mesh(format!("ply\nformat ascii 1.0\n{header}end_header\n{body}").as_bytes())
    }

    const TRI: &str = "element vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
                       element face 1\nproperty list uchar int vertex_indices\n";

    #[test]
    fn rejects_bad_face_indices_and_colours() {
        let verts = "0 0 0\n1 0 0\n0 1 0\n";
        assert!(ascii(&format!("{verts}3 0 1 2\n"), TRI).is_ok());
        for face in ["3 0 1 -1", "3 0 -7 2", "3 0 1.7 2", "3 0 1 3", "2 0 1", "3 0 1 2 5"] {
            let e = ascii(&format!("{verts}{face}\n"), TRI).unwrap_err();
            assert!(e.contains("line"), "{face}: {e}");
        }
        let col = "element vertex 1\nproperty float x\nproperty float y\nproperty float z\n\
                   property uchar red\nproperty uchar green\nproperty uchar blue\n";
        assert_eq!(ascii("0 0 0 1 2 255\n", col).unwrap().colors, vec![[1, 2, 255]]);
        for c in ["0 0 0 999 0 0", "0 0 0 -5 0 0", "0 0 0 1.5 0 0"] {
            let e = ascii(c, col).unwrap_err();
            assert!(e.contains("line 11"), "{c}: {e}");
        }
        let fcol = col.replace("uchar", "float");
        assert_eq!(ascii("0 0 0 1 0.5 0\n", &fcol).unwrap().colors, vec![[255, 128, 0]]);
        assert!(ascii("0 0 0 3 0 0\n", &fcol).is_err());
        // Binary: a negative int index.
        let mut b = b"ply\nformat binary_little_endian 1.0\n".to_vec();
        b.extend_from_slice(TRI.as_bytes());
        b.extend_from_slice(b"end_header\n");
        for _ in 0..9 {
            b.extend_from_slice(&0f32.to_le_bytes());
        }
        b.push(3);
        for i in [0i32, 1, -1] {
            b.extend_from_slice(&i.to_le_bytes());
        }
        assert!(read_mesh(&b).unwrap_err().contains("vertex index -1"));
    }

    #[test]
    fn rejects_headers_the_body_cannot_hold_without_looping_or_allocating() {
        let t = std::time::Instant::now();
        let e = ascii("", "element vertex 1000000000000\nproperty float x\nproperty float y\nproperty float z\n");
        assert!(e.unwrap_err().contains("cannot fit"));
        // An element without properties holds no data: skipped, not looped over.
        let m = ascii("", "element junk 1000000000000\n").unwrap();
        assert!(m.vertices.is_empty());
        assert!(t.elapsed().as_secs_f64() < 1.0);
        let e = ascii("0 0 0\n", "element vertex 1\nproperty float y\nproperty float z\nproperty float w\n");
        assert!(e.unwrap_err().contains("no x, y and z"));
        let e = ascii("0 0 zz\n", "element vertex 1\nproperty float x\nproperty float y\nproperty float z\n");
        let e = e.unwrap_err();
        assert!(e.contains("line 8") && e.contains("`zz`"), "{e}");
        let e = ascii("0 0 nan\n", "element vertex 1\nproperty float x\nproperty float y\nproperty float z\n");
        assert!(e.unwrap_err().contains("finite"));
        let mut buf = Vec::new();
        write_mesh(&mut buf, &sample(), PlyFormat::BinaryLittleEndian).unwrap();
        for cut in [buf.len() - 1, buf.len() - 14, 40] {
            assert!(read_mesh(&buf[..cut]).is_err(), "cut at {cut}");
        }
        buf.push(0);
        assert!(read_mesh(&buf).unwrap_err().contains("after the last element"));
    }
}
