//! Small shared helpers: atomic file output, a fast hasher for integer
//! cell keys, seeded randomness, timing.

pub mod atomic;
pub mod hash;
pub mod memory;
pub mod rng;
pub mod stats;

/// A progress bar for `len` steps of `what` (hidden when
/// `MATCHFUSE_NO_PROGRESS` is set, as in tests and CI).
pub fn progress_bar(len: u64, what: &str) -> indicatif::ProgressBar {
    use indicatif::{ProgressBar, ProgressStyle};
    let pb =
        if std::env::var_os("MATCHFUSE_NO_PROGRESS").is_some() { ProgressBar::hidden() } else { ProgressBar::new(len) };
    pb.set_style(
        ProgressStyle::with_template("{prefix:>10} [{bar:30}] {pos}/{len} {per_sec} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_prefix(what.to_string());
    pb
}

/// `MATCHFUSE_PROFILE` is set: print per-frame timings to stderr. Read once.
pub fn profiling() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var_os("MATCHFUSE_PROFILE").is_some())
}
