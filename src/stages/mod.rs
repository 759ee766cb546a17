//! The pipeline's stages, one module each: ingest, fragments, features,
//! matching, optimise (line process and bundle adjustment), refine
//! (frames re-aligned to the global model), fuse and evaluate. Each holds its work and its stage function: the typed section
//! it records, the key it is cached under and the report section it adds;
//! `runner` does the caching, timing and `--stop-after` for all of them.
//! `fuse_cmd` is the stand-alone `matchfuse fuse`.

pub mod evaluate;
pub mod features;
pub mod fragments;
pub mod fuse;
pub mod ingest;
pub mod matching;
pub mod optimise;
pub mod refine;
pub mod runner;
