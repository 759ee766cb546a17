//! Wavefront OBJ export (vertices with colour as the common `v x y z r g b`
//! extension, normals, 1-based faces).

use super::ply::Mesh;
use std::io::Write;

pub fn write_obj(w: &mut dyn Write, mesh: &Mesh) -> std::io::Result<()> {
    writeln!(w, "# matchfuse mesh: {} vertices, {} triangles", mesh.vertices.len(), mesh.triangles.len())?;
    for (k, v) in mesh.vertices.iter().enumerate() {
        match mesh.colors.get(k) {
            Some(c) => writeln!(
                w,
                "v {} {} {} {:.4} {:.4} {:.4}",
                v[0],
                v[1],
                v[2],
                c[0] as f32 / 255.0,
                c[1] as f32 / 255.0,
                c[2] as f32 / 255.0
            )?,
            None => writeln!(w, "v {} {} {}", v[0], v[1], v[2])?,
        }
    }
    for n in &mesh.normals {
        writeln!(w, "vn {} {} {}", n[0], n[1], n[2])?;
    }
    let with_n = !mesh.normals.is_empty();
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| i + 1);
        if with_n {
            writeln!(w, "f {a}//{a} {b}//{b} {c}//{c}")?;
        } else {
            writeln!(w, "f {a} {b} {c}")?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_faces_one_based() {
        let m = Mesh {
            vertices: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            triangles: vec![[0, 1, 2]],
            ..Default::default()
        };
        let mut buf = Vec::new();
        write_obj(&mut buf, &m).unwrap();
        let s = String::from_utf8(buf).unwrap();
        assert!(s.contains("f 1 2 3") && s.matches("\nv ").count() == 3, "{s}");
    }
}
