//! matchfuse: offline RGB-D reconstruction built around the 3DMatch local
//! geometric descriptor (Zeng et al., CVPR 2017) — the library. Everything
//! a Rust or Python user links: datasets and file formats, TSDF fusion,
//! tracking, the descriptor, registration, mapping (line process and
//! bundle adjustment) and evaluation. The staged pipeline, its cache and
//! the command line live in the `matchfuse-cli` crate above it, so nothing
//! here can import a stage.
//!
//! Layers, lowest first; nothing imports upward (outside tests):
//! `error → util → geometry → io → config → datasets → synth → tsdf →
//! fusion → tracking → fragments → nn/descriptor → registration → sift →
//! features → consistency → ba → mapping → eval`.

pub mod ba;
pub mod config;
pub mod consistency;
pub mod datasets;
pub mod descriptor;
pub mod error;
pub mod eval;
pub mod export;
pub mod features;
pub mod fragments;
pub mod fusion;
pub mod geometry;
pub mod io;
pub mod mapping;
pub mod nn;
pub mod registration;
pub mod sift;
pub mod synth;
pub mod tracking;
pub mod tsdf;
pub mod util;

pub use error::{Error, Result};
