//! Small shared helpers: atomic file output, seeded randomness, timing.

pub mod atomic;
pub mod rng;
