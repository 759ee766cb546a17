//! The registration evaluator against the paper's own result logs.

use super::common::{data, matchfuse};

fn dirs(prefix: &str) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(data("registration"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with(prefix))
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn last_line(log: &str, scenes: &[String]) -> (String, String) {
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec!["bench", "registration", "--eval", log];
    args.extend(scenes.iter().map(|s| s.as_str()));
    let o = matchfuse(&args, dir.path());
    assert_eq!(o.code, 0, "{}", o.stderr);
    (o.stdout.lines().last().unwrap().to_string(), o.stdout)
}

#[test]
fn paper_real_3dmatch_log_scores_the_papers_figures() {
    let mut real = dirs("sun3d-");
    real.extend(dirs("7-scenes-"));
    assert_eq!(real.len(), 8);
    let (last, all) = last_line("3dmatch.log", &real);
    assert_eq!(last, "mean recall 66.78% precision 40.09%");
    // The paper's redkitchen row: 85.3 % / 72.1 %.
    assert!(
        all.lines().any(|l| l.starts_with("7-scenes-redkitchen") && l.contains("85.30%") && l.contains("72.13%")),
        "{all}"
    );
}

#[test]
fn paper_synthetic_logs_score_the_papers_figures() {
    let syn = dirs("iclnuim-");
    assert_eq!(syn.len(), 4);
    for (log, want) in [
        ("3dmatch.log", "mean recall 65.13% precision 25.23%"),
        ("fpfh.log", "mean recall 46.09% precision 19.15%"),
        ("spin.log", "mean recall 51.97% precision 21.72%"),
    ] {
        assert_eq!(last_line(log, &syn).0, want, "{log}");
    }
    // pcl_modified.log holds a 180° rotation: scored (as a failure), no crash.
    let (last, _) = last_line("pcl_modified.log", &syn);
    assert!(last.starts_with("mean recall "), "{last}");
}

#[test]
fn missing_or_malformed_registration_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s");
    std::fs::create_dir_all(&scene).unwrap();
    std::fs::write(scene.join("gt.log"), "0 2 3\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n").unwrap();
    let o = matchfuse(&["bench", "registration", "--eval", "r.log", scene.to_str().unwrap()], dir.path());
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("gt.info"), "{}", o.stderr);
    std::fs::write(scene.join("gt.info"), "0 2 3\n1 2 3\n").unwrap();
    std::fs::write(scene.join("r.log"), "0 2 3\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n").unwrap();
    let o = matchfuse(&["bench", "registration", "--eval", "r.log", scene.to_str().unwrap()], dir.path());
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("gt.info:2"), "{}", o.stderr);
}
