//! The reader fuzz harness (`fuzzing.rs` beside this file) on generated samples and the
//! small real files of `tests/data`: no panic, no slow call, no allocation
//! above each reader's bound (measured by the counting allocator of
//! `tests/tests.rs`). `tools/fuzz N` runs the long version.

use super::common::data;
use super::fuzzing::{self as fuzz, AllocProbe};

struct Probe;

impl AllocProbe for Probe {
    fn reset(&self) {
        crate::alloc_count::reset_peak();
    }
    fn peak(&self) -> usize {
        crate::alloc_count::peak()
    }
}

fn real_seeds() -> Vec<(&'static str, Vec<u8>)> {
    let read = |p: &str| std::fs::read(data(p)).unwrap_or_else(|e| panic!("{p}: {e}"));
    let lab = "registration/sun3d-mit_lab_hj-lab_hj_tea_nov_2_2012_scan1_erika-evaluation";
    let bench = "3dmatch-bench/3dmatch-test-2.5cm/sun3d-hotel_umd-maryland_hotel3";
    vec![
        ("ply", read(&format!("{bench}/cloud_bin_28.ply"))),
        ("log", read(&format!("{lab}/gt.log"))),
        ("log", read(&format!("{lab}/3dmatch.log"))),
        ("info", read(&format!("{lab}/gt.info"))),
        ("trajectory-log", read("formats/RGBD/trajectory.log")),
        ("matrix", read("realsense-tote-50/frame-000015.pose.txt")),
        ("matrix", read("realsense-tote-50/intrinsics.K.txt")),
        ("depth-png", read("realsense-tote-50/frame-000015.depth.png")),
        ("colour-png", read("realsense-tote-50/frame-000015.color.png")),
    ]
}

/// Run `n` executions and fail on any finding, printing the figures.
pub fn fuzz_and_check(n: usize, seed: u64) {
    let scratch = tempfile::tempdir().unwrap();
    let targets = fuzz::targets(&real_seeds());
    // The real samples are valid to start with.
    for t in &targets {
        for s in &t.seeds {
            (t.read)(s, scratch.path()).unwrap_or_else(|e| panic!("seed of {}: {e}", t.name));
        }
    }
    let t0 = std::time::Instant::now();
    let reports = fuzz::run(n, seed, &targets, scratch.path(), Some(&Probe), |_| {});
    let mut found = Vec::new();
    for r in &reports {
        eprintln!(
            "fuzz {:<15} {:>8} executions, {:>7} accepted, {:>8} rejected, peak {:>9} bytes, {} findings",
            r.name,
            r.executions,
            r.accepted,
            r.rejected,
            r.max_peak_bytes,
            r.findings.len()
        );
        assert!(r.rejected > 0, "{}: no mutation was ever rejected", r.name);
        found.extend(r.findings.iter().map(|f| format!("{} {}: {} (input {:?})", r.name, f.kind, f.detail, f.input)));
    }
    eprintln!("fuzz: {n} executions in {:.1} s", t0.elapsed().as_secs_f64());
    assert!(found.is_empty(), "{} findings:\n{}", found.len(), found.join("\n"));
}

#[test]
fn readers_survive_mutated_inputs() {
    fuzz_and_check(6000, 1);
}

/// `tools/fuzz N [SEED]` runs this with MATCHFUSE_FUZZ_N executions.
#[test]
#[ignore]
fn fuzz_long() {
    let n = std::env::var("MATCHFUSE_FUZZ_N").ok().and_then(|v| v.parse().ok()).unwrap_or(100_000);
    let seed = std::env::var("MATCHFUSE_FUZZ_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(7);
    fuzz_and_check(n, seed);
}

#[test]
fn the_counting_allocator_sees_allocations() {
    crate::alloc_count::reset_peak();
    let v = vec![0u8; 1 << 20];
    assert!(crate::alloc_count::peak() >= 1 << 20);
    drop(v);
}
