//! Small shared helpers: atomic file output, a fast hasher for integer
//! cell keys, seeded randomness, timing.

pub mod atomic;
pub mod hash;
pub mod memory;
pub mod rng;

/// `MATCHFUSE_PROFILE` is set: print per-frame timings to stderr. Read once.
pub fn profiling() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var_os("MATCHFUSE_PROFILE").is_some())
}
