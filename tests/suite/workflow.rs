//! The Snakemake workflow (`workflow/Snakefile`) on two small synthetic
//! scenes writes what `matchfuse run` writes, byte for byte (JSON compared
//! without its timing and memory fields, `report.html` without its stage times), and
//! a workflow killed mid-way resumes without recomputing a finished unit.
//! Through Slurm: `workflow_slurm.rs`.

use super::common::repo;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant, SystemTime};

/// Snakemake from the venv `.ci/run` makes (or MATCHFUSE_SNAKEMAKE).
pub fn snakemake() -> PathBuf {
    let p = std::env::var_os("MATCHFUSE_SNAKEMAKE")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo("target/venv-workflow/bin/snakemake"));
    let ok = Command::new(&p).arg("--version").output().is_ok_and(|o| o.status.success());
    assert!(
        ok,
        "{}: no Snakemake (.ci/run installs it into target/venv-workflow, or set MATCHFUSE_SNAKEMAKE): the workflow was not run, so this test is not passed",
        p.display()
    );
    p
}

/// Two small scenes (3 fragments, 3 candidate pairs each; b fused in 3 chunks) and a workflow config in `dir`.
pub fn write_scenes(dir: &Path, pair_batch: usize) {
    // Scene b's global TSDF is fused in three chunks (by three units).
    for (name, seed, extra) in [("a", 44, ""), ("b", 45, "  global: {chunks: 3}\n")] {
        let scene = format!(
            "name: {name}\nsource:\n  synthetic:\n    seed: {seed}\n    frames: 45\n    noise: kinect\n    camera: {{width: 320, height: 240, fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5}}\n    trajectory: {{loops: 0.08}}\noutput: out_{name}\noverrides:\n  fragment: {{frames: 15}}\n  features: {{keypoints: 1000}}\n  colour: {{keyframe_every: 5}}\n{extra}"
        );
        std::fs::write(dir.join(format!("{name}.yaml")), scene).unwrap();
    }
    let cfg =
        format!("scenes: [a.yaml, b.yaml]\nmatchfuse: {}\npair_batch: {pair_batch}\n", env!("CARGO_BIN_EXE_matchfuse"));
    std::fs::write(dir.join("workflow.yaml"), cfg).unwrap();
}

/// The two scenes run by `matchfuse run` in `dir/ref`.
pub fn reference(dir: &Path) -> PathBuf {
    let r = dir.join("ref");
    std::fs::create_dir_all(&r).unwrap();
    for s in ["a", "b"] {
        std::fs::copy(dir.join(format!("{s}.yaml")), r.join(format!("{s}.yaml"))).unwrap();
        let o = super::common::matchfuse(&["run", &format!("{s}.yaml")], &r);
        assert_eq!(o.code, 0, "{}", o.stderr);
    }
    r
}

pub fn snakemake_cmd(dir: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(snakemake());
    c.args(["-s", repo("workflow/Snakefile").to_str().unwrap(), "--configfile", "workflow.yaml"])
        .args(extra)
        .current_dir(dir)
        .env("MATCHFUSE_NO_PROGRESS", "1");
    c
}

/// Fields that measure the run (times, and the resident set a stage peaked at).
const TIMING: [&str; 6] = ["seconds", "_s", "_ms", "time", "per_second", "peak_rss"];

fn strip_timing(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(m) => {
            m.retain(|k, _| !TIMING.iter().any(|t| k.contains(t)));
            m.values_mut().for_each(strip_timing);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(strip_timing),
        _ => {}
    }
}

/// A page element without its numbers: elements that show times (the
/// summary line's total, the stage bars and their labels) differ only in
/// them; the figures themselves are compared in report.json.
fn without_numbers(e: &str) -> String {
    e.chars().filter(|c| !c.is_ascii_digit() && *c != '.').collect()
}

/// Every file of `expected` (but its `units/`) is in `got` with the same
/// bytes, JSON without its timing and memory fields, the page without its times.
pub fn same_outputs(expected: &Path, got: &Path) {
    let mut checked = 0;
    let mut stack = vec![expected.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            let rel = p.strip_prefix(expected).unwrap();
            if rel.starts_with("units") {
                continue;
            }
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            let (a, b) = (std::fs::read(&p).unwrap(), std::fs::read(got.join(rel)).unwrap_or_default());
            checked += 1;
            if a == b {
                continue;
            }
            let name = rel.display().to_string();
            if name.ends_with(".json") {
                let mut x: serde_json::Value = serde_json::from_slice(&a).unwrap();
                let mut y: serde_json::Value = serde_json::from_slice(&b).expect(&name);
                strip_timing(&mut x);
                strip_timing(&mut y);
                assert_eq!(x, y, "{name} differs beyond its timing and memory fields");
            } else if name.ends_with(".html") {
                let (x, y) = (String::from_utf8_lossy(&a), String::from_utf8_lossy(&b));
                let (xs, ys): (Vec<&str>, Vec<&str>) = (x.split('>').collect(), y.split('>').collect());
                assert_eq!(xs.len(), ys.len(), "{name}");
                for (u, v) in xs.iter().zip(&ys) {
                    assert!(u == v || without_numbers(u) == without_numbers(v), "{name}: {u} | {v}");
                }
            } else {
                panic!("{name}: {} bytes against {} (not byte-identical)", a.len(), b.len());
            }
        }
    }
    assert!(checked > 100, "only {checked} files compared");
}

/// Every unit marker and its modification time.
fn markers(dir: &Path) -> BTreeMap<PathBuf, SystemTime> {
    let mut m = BTreeMap::new();
    for out in ["out_a", "out_b"] {
        if let Ok(rd) = std::fs::read_dir(dir.join(out).join("units/done")) {
            for e in rd.flatten() {
                m.insert(e.path(), e.metadata().unwrap().modified().unwrap());
            }
        }
    }
    m
}

#[test]
fn the_workflow_writes_what_run_writes_and_resumes_after_a_kill() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    write_scenes(dir, 2);
    // Start, and kill the whole workflow (Snakemake and its running units) once a few units are done.
    let mut child = {
        use std::os::unix::process::CommandExt;
        snakemake_cmd(dir, &["--cores", "2", "-q"])
            .process_group(0)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap()
    };
    let t0 = Instant::now();
    while markers(dir).len() < 4 {
        assert!(t0.elapsed() < Duration::from_secs(300), "no unit finished in 300 s");
        assert!(child.try_wait().unwrap().is_none(), "the workflow ended before it was killed");
        std::thread::sleep(Duration::from_millis(100));
    }
    let killed = Command::new("kill").args(["-s", "KILL", "--", &format!("-{}", child.id())]).status().unwrap();
    assert!(killed.success());
    child.wait().unwrap();
    let before = markers(dir);
    let finished = ["out_a", "out_b"].iter().filter(|o| dir.join(o).join("report.json").exists()).count();
    assert!(before.len() >= 4 && finished < 2, "killed after {} units, {finished} scenes finished", before.len());

    // Resume: Snakemake's lock is left by the kill; the finished units are not run again.
    let o = snakemake_cmd(dir, &["--unlock"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = snakemake_cmd(dir, &["--cores", "2", "--rerun-incomplete"]).output().unwrap();
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{log}");
    let after = markers(dir);
    for (m, t) in &before {
        assert_eq!(after.get(m), Some(t), "{} was recomputed after the kill", m.display());
    }
    assert!(after.len() > before.len());

    let r = reference(dir);
    for s in ["out_a", "out_b"] {
        same_outputs(&r.join(s), &dir.join(s));
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join(s).join("report.json")).unwrap()).unwrap();
        super::report_schema::assert_valid(&report);
    }
    // Scene b's mesh was joined from three chunks, each a unit of its own.
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out_b/report.json")).unwrap()).unwrap();
    assert_eq!(b["fuse"]["chunked"]["chunks"], 3, "{}", b["fuse"]);
    for c in 0..3 {
        assert!(after.contains_key(&dir.join(format!("out_b/units/done/fuse-{c}.json"))), "no unit fuse-{c}");
    }
}

/// A single-node Slurm cluster (workflow/slurm/local-cluster), stopped when dropped.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
}

impl Cluster {
    fn start(dir: PathBuf) -> Cluster {
        let script = repo("workflow/slurm/local-cluster");
        let o = Command::new("bash").arg(&script).arg("start").arg(&dir).output().unwrap();
        assert!(
            o.status.success(),
            "could not start Slurm (.ci/run installs Debian's slurmctld, slurmd, slurm-client and munge): {}{}; the workflow did not run through Slurm, so this test is not passed",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        Cluster { conf: dir.join("slurm.conf"), dir }
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new("bash").arg(repo("workflow/slurm/local-cluster")).arg("stop").arg(&self.dir).status();
    }
}

#[test]
fn the_workflow_runs_through_a_real_slurm_cluster() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let cluster = Cluster::start(dir.join("slurm"));
    write_scenes(dir, 2);
    let profile = repo("workflow/profiles/slurm");
    let status = repo("workflow/slurm/status");
    let o = snakemake_cmd(dir, &["--profile", profile.to_str().unwrap()])
        .args(["--cluster-generic-status-cmd", status.to_str().unwrap()])
        .env("SLURM_CONF", &cluster.conf)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{log}");
    // Every unit ran as a Slurm job: 16 units a scene (3 fragments, 3 features, 2 batches of pairs and the per-scene units).
    let ctld = std::fs::read_to_string(dir.join("slurm/slurmctld.log")).unwrap();
    let allocated: Vec<&str> = ctld.lines().filter(|l| l.contains("sched: Allocate JobId=")).collect();
    let done: Vec<&str> = ctld.lines().filter(|l| l.contains("WEXITSTATUS 0")).collect();
    assert!(
        allocated.len() >= 32 && done.len() >= 32,
        "{} jobs allocated, {} ended with status 0:\n{ctld}",
        allocated.len(),
        done.len()
    );
    eprintln!("slurmctld: {} jobs; first {:?}, last {:?}", allocated.len(), allocated.first(), done.last());
    let r = reference(dir);
    for s in ["out_a", "out_b"] {
        same_outputs(&r.join(s), &dir.join(s));
    }
}
