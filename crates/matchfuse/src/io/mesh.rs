//! Mesh files by extension: binary PLY with colours and normals (`.ply`) or
//! OBJ (`.obj`); any other extension is refused, so the bytes match the name.

use crate::error::{Error, Result};
use crate::io::ply::{write_mesh, Mesh, PlyFormat};
use crate::util::atomic::write_file;
use std::path::Path;

/// Whether a mesh path asks for OBJ (`.obj`) rather than PLY (`.ply`).
pub fn mesh_is_obj(path: &Path) -> Result<bool> {
    match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
        Some("obj") => Ok(true),
        Some("ply") => Ok(false),
        _ => Err(Error::Usage(format!("{}: expected a mesh file ending in .ply or .obj", path.display()))),
    }
}

/// Write a mesh (atomically) as binary PLY, or OBJ when the path ends in `.obj`.
pub fn write_mesh_file(path: &Path, mesh: &Mesh) -> Result<()> {
    let obj = mesh_is_obj(path)?;
    write_file(path, |w| {
        if obj { crate::io::obj::write_obj(w, mesh) } else { write_mesh(w, mesh, PlyFormat::BinaryLittleEndian) }
            .map_err(|e| Error::io(path, e))
    })
}

/// Read a PLY mesh file.
pub fn read_mesh_file(path: &Path) -> Result<Mesh> {
    let b = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    crate::io::ply::read_mesh(&b).map_err(|e| Error::input(path, e))
}
