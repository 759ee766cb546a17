//! Benchmarks that are part of the product (`matchfuse bench …`).

pub mod benchmark;
pub mod convnet;
pub mod describe;
pub mod keypoints;
pub mod registration;
pub mod sift;
