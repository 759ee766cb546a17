//! matchfuse: offline RGB-D reconstruction built around the 3DMatch local
//! geometric descriptor (Zeng et al., CVPR 2017).
//!
//! Layers, lowest first; nothing imports upward (outside tests):
//! `error → util → report → geometry → io → datasets → config → synth →
//! tsdf → tracking → stages::{runner, ingest, fragments, fuse, fuse_cmd} →
//! descriptor/nn → registration → sift → consistency, tum_benchmark → ba →
//! stages::{features, matching, optimise, evaluate} → pipeline →
//! bench → cli → (bin)`. Every pipeline stage lives in `stages`; the
//! first ones sit below the descriptor because training mines fragments
//! built by the fragments stage.

pub mod ba;
pub mod bench;
pub mod cli;
pub mod config;
pub mod consistency;
pub mod datasets;
pub mod descriptor;
pub mod error;
pub mod geometry;
pub mod io;
pub mod nn;
pub mod pipeline;
pub mod registration;
pub mod report;
pub mod sift;
pub mod stages;
pub mod synth;
pub mod tracking;
pub mod tsdf;
pub mod tum_benchmark;
pub mod util;

pub use error::{Error, Result};
