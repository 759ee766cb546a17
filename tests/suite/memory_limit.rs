//! A process in a nested memory cgroup whose limit is below what fusion
//! needs refuses before allocating, with a message naming the cgroup's
//! limit and its file, and exits 2 — instead of being killed by the
//! kernel's OOM killer. The cgroup is made under this process's own (v1 or
//! v2), the way Slurm nests a job's.

use super::common::repo;
use std::path::PathBuf;
use std::process::Command;

/// This process's memory cgroup folder and the limit file's name (v2 first).
fn own_memory_cgroup() -> Option<(PathBuf, &'static str)> {
    let cg = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    for line in cg.lines() {
        let mut f = line.splitn(3, ':');
        let (id, ctrl, path) = (f.next()?, f.next()?, f.next()?);
        let rel = path.trim_start_matches('/');
        if id == "0" && ctrl.is_empty() {
            for mount in ["/sys/fs/cgroup", "/sys/fs/cgroup/unified"] {
                let d = PathBuf::from(mount).join(rel);
                let controllers = std::fs::read_to_string(d.join("cgroup.subtree_control")).unwrap_or_default();
                if d.join("memory.max").exists() || controllers.contains("memory") {
                    return Some((d, "memory.max"));
                }
            }
        }
    }
    for line in cg.lines() {
        let mut f = line.splitn(3, ':');
        let (_, ctrl, path) = (f.next()?, f.next()?, f.next()?);
        if ctrl.split(',').any(|c| c == "memory") {
            let d = PathBuf::from("/sys/fs/cgroup/memory").join(path.trim_start_matches('/'));
            if d.join("memory.limit_in_bytes").exists() {
                return Some((d, "memory.limit_in_bytes"));
            }
        }
    }
    None
}

#[test]
fn fusion_under_a_cgroup_limit_below_its_need_refuses_naming_the_limit() {
    let (parent, limit_file) = own_memory_cgroup()
        .expect("no memory cgroup of this process found (v1 or v2): the refusal under a cgroup limit was not checked, so this test is not passed");
    let dir = parent.join(format!("matchfuse-test-{}", std::process::id()));
    std::fs::create_dir(&dir).unwrap_or_else(|e| {
        panic!(
            "{}: cannot make a nested cgroup ({e}): the refusal was not checked, so this test is not passed",
            dir.display()
        )
    });
    let limit: u64 = 96 << 20;
    std::fs::write(dir.join(limit_file), limit.to_string()).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    // 1 mm voxels: the two frames need about 110 MiB of blocks.
    let o = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "echo $$ > {}/cgroup.procs && exec {} fuse {} --voxel 0.001 --trunc 0.005 --out {}/m.ply",
            dir.display(),
            env!("CARGO_BIN_EXE_matchfuse"),
            repo("tests/data/realsense-tote-50").display(),
            tmp.path().display()
        ))
        .env("MATCHFUSE_NO_PROGRESS", "1")
        .output()
        .unwrap();
    let _ = std::fs::remove_dir(&dir);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("cgroup memory limit of 96 MiB"), "{err}");
    assert!(err.contains(&dir.join(limit_file).display().to_string()), "{err}");
    assert!(!tmp.path().join("m.ply").exists(), "a refused run wrote its output");
}
