//! File formats: numeric text (matrices with line numbers for errors),
//! depth/colour images, trajectories (`.log`, TUM), PLY meshes and NumPy
//! arrays (`.npy`, written).
//! Readers take `impl Read`/`&str`, with path wrappers for errors.

pub mod camera;
pub mod images;
pub mod mesh;
pub mod npy;
pub mod obj;
pub mod ply;
pub mod text;
pub mod trajectory;
