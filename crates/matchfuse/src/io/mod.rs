//! File formats: numeric text (matrices with line numbers for errors),
//! depth/colour images, trajectories (`.log`, TUM) and PLY meshes.
//! Readers take `impl Read`/`&str`, with path wrappers for errors.

pub mod camera;
pub mod images;
pub mod mesh;
pub mod obj;
pub mod ply;
pub mod text;
pub mod trajectory;
