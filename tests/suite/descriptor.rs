//! Descriptor benchmark surface: the paper's own keypoint-matching files,
//! bad log input.

use super::common::{data, matchfuse};

#[test]
fn paper_keypoint_logs_score_the_papers_fpr95() {
    let dir = tempfile::tempdir().unwrap();
    let log = data("keypoint-matching/3dmatch.log");
    let labels = data("keypoint-matching/validation-set-gt.log");
    let o = matchfuse(
        &["bench", "keypoints", "--log", log.to_str().unwrap(), "--labels", labels.to_str().unwrap()],
        dir.path(),
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert_eq!(o.stdout.trim(), "fpr95 35.17%");
}

#[test]
fn malformed_keypoint_logs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let labels = data("keypoint-matching/validation-set-gt.log");
    let bad = dir.path().join("bad.log");
    std::fs::write(&bad, "3\n0.1\nzero\n0.3\n").unwrap();
    let o = matchfuse(
        &["bench", "keypoints", "--log", bad.to_str().unwrap(), "--labels", labels.to_str().unwrap()],
        dir.path(),
    );
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("bad.log:3") && o.stderr.contains("zero"), "{}", o.stderr);
    // Count mismatch against the labels.
    std::fs::write(&bad, "2\n0.1\n0.2\n").unwrap();
    let o = matchfuse(
        &["bench", "keypoints", "--log", bad.to_str().unwrap(), "--labels", labels.to_str().unwrap()],
        dir.path(),
    );
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("10000 labels"), "{}", o.stderr);
}
