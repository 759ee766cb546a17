//! Geometric registration of fragment pairs and its evaluation.

pub mod compose;
pub mod consensus;
pub mod fragment_pairs;
pub mod groundtruth;
pub mod pair;
pub mod ransac;
pub mod retrieval;
pub mod verify;
pub mod visibility;
