//! Pipeline stages, one module each; each is a function from a validated
//! scene (and earlier stages' files) to its outputs and a summary.

pub mod fragments;
pub mod fuse;
pub mod fuse_cmd;
pub mod ingest;
