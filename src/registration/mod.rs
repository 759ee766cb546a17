//! Geometric registration of fragment pairs and its evaluation.

pub mod eval;
pub mod matching;
pub mod ransac;
