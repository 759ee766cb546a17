//! PLY output for triangle meshes and point clouds (binary little-endian or
//! ASCII), written by hand: a plain loop is far faster than generic PLY
//! crates. Used for `gt_mesh.ply` now and for fragments and meshes later.

use std::io::Write;

/// An indexed triangle mesh with optional per-vertex colours.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    pub vertices: Vec<[f32; 3]>,
    pub colors: Vec<[u8; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyFormat {
    BinaryLittleEndian,
    Ascii,
}

pub fn write_mesh(w: &mut dyn Write, mesh: &Mesh, format: PlyFormat) -> std::io::Result<()> {
    let has_color = !mesh.colors.is_empty();
    assert!(!has_color || mesh.colors.len() == mesh.vertices.len(), "one colour per vertex");
    let fmt = match format {
        PlyFormat::BinaryLittleEndian => "binary_little_endian",
        PlyFormat::Ascii => "ascii",
    };
    writeln!(w, "ply\nformat {fmt} 1.0\ncomment matchfuse")?;
    writeln!(w, "element vertex {}", mesh.vertices.len())?;
    writeln!(w, "property float x\nproperty float y\nproperty float z")?;
    if has_color {
        writeln!(w, "property uchar red\nproperty uchar green\nproperty uchar blue")?;
    }
    writeln!(w, "element face {}\nproperty list uchar int vertex_indices\nend_header", mesh.triangles.len())?;
    match format {
        PlyFormat::Ascii => {
            for (k, v) in mesh.vertices.iter().enumerate() {
                if has_color {
                    let c = mesh.colors[k];
                    writeln!(w, "{} {} {} {} {} {}", v[0], v[1], v[2], c[0], c[1], c[2])?;
                } else {
                    writeln!(w, "{} {} {}", v[0], v[1], v[2])?;
                }
            }
            for t in &mesh.triangles {
                writeln!(w, "3 {} {} {}", t[0], t[1], t[2])?;
            }
        }
        PlyFormat::BinaryLittleEndian => {
            let stride = 12 + if has_color { 3 } else { 0 };
            let mut buf = Vec::with_capacity(mesh.vertices.len() * stride + mesh.triangles.len() * 13);
            for (k, v) in mesh.vertices.iter().enumerate() {
                for c in v {
                    buf.extend_from_slice(&c.to_le_bytes());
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
