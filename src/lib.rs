//! matchfuse-cli: the staged pipeline over the `matchfuse` library — the
//! stage runner and its cache (`stages`), `matchfuse run` (`pipeline`), the
//! report (`report`), the benchmarks (`bench`) and the command line (`cli`).
//!
//! Layers, lowest first: `matchfuse (library) → report → stages::runner →
//! stages::{ingest, fragments, features, matching, optimise, refine, fuse,
//! evaluate} → export, page (`report.html`) → pipeline → bench → cli →
//! (bin)`. Each stage file is an
//! adapter: its config, its cache key, its outputs and one call into the
//! library.

pub mod bench;
pub mod cli;
pub mod export;
pub mod page;
pub mod pipeline;
pub mod report;
pub mod stages;
