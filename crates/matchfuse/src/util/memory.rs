//! How much memory this process may still take: the smallest of the
//! system's available memory (`/proc/meminfo` MemAvailable), the room left
//! under every memory limit of this process's own cgroup and its ancestors
//! (cgroup v2 `memory.max` less `memory.current`, v1
//! `memory.limit_in_bytes` less `memory.usage_in_bytes`; the cgroup is the
//! one `/proc/self/cgroup` names, found under its mount through
//! `/proc/self/mountinfo`, so a Slurm job's nested cgroup counts, not the
//! mount root's) and the address-space limit (`ulimit -v`). Stages compare
//! their estimates against it and the configured budget before allocating,
//! so a run that cannot fit refuses with a message naming the limit
//! instead of being killed.

use std::path::{Path, PathBuf};

/// What bounds the memory left.
#[derive(Debug, Clone, PartialEq)]
pub enum Limit {
    /// The machine's available memory.
    Machine,
    /// A cgroup's memory limit: its control file and the limit in bytes.
    Cgroup { file: PathBuf, limit_bytes: u64 },
    /// The address-space limit (`ulimit -v`).
    AddressSpace,
}

/// Bytes this process can still allocate and what bounds them.
#[derive(Debug, Clone, PartialEq)]
pub struct Room {
    pub bytes: usize,
    pub limit: Limit,
}

impl Room {
    /// What a message says of this room: "the 812 MiB this machine has
    /// free", "the 280 MiB left under the cgroup memory limit of 300 MiB
    /// (/sys/fs/cgroup/…/memory.max)".
    pub fn describe(&self, bytes: usize) -> String {
        match &self.limit {
            Limit::Machine => format!("the {} MiB this machine has free", mib(bytes)),
            Limit::Cgroup { file, limit_bytes } => format!(
                "the {} MiB left under the cgroup memory limit of {} MiB ({})",
                mib(bytes),
                mib(*limit_bytes as usize),
                file.display()
            ),
            Limit::AddressSpace => format!("the {} MiB left under the address-space limit (ulimit -v)", mib(bytes)),
        }
    }
}

/// Bytes this process can still allocate, or None where nothing is known
/// (not Linux).
pub fn available_bytes() -> Option<usize> {
    room().map(|r| r.bytes)
}

/// [`available_bytes`] with the limit that binds.
pub fn room() -> Option<Room> {
    let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
    let cgroup = cgroup_room(Path::new("/"), &read("/proc/self/cgroup"), &read("/proc/self/mountinfo"));
    let candidates = [
        meminfo_available().map(|b| (b, Limit::Machine)),
        cgroup,
        address_space_room().map(|b| (b, Limit::AddressSpace)),
    ];
    candidates
        .into_iter()
        .flatten()
        .min_by_key(|(b, _)| *b)
        .map(|(b, limit)| Room { bytes: b.min(usize::MAX as u64) as usize, limit })
}

fn meminfo_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// v1 reports "no limit" as a huge page-aligned number.
const V1_UNLIMITED: u64 = 1 << 60;

/// The memory controller's mount: (its root within the hierarchy, its mount point).
fn memory_mount(mountinfo: &str, v2: bool) -> Option<(String, PathBuf)> {
    mountinfo.lines().find_map(|l| {
        // `id parent major:minor root mountpoint options … - fstype source superoptions`
        let (left, right) = l.split_once(" - ")?;
        let f: Vec<&str> = left.split_whitespace().collect();
        let r: Vec<&str> = right.split_whitespace().collect();
        let fstype = *r.first()?;
        let ok = if v2 {
            fstype == "cgroup2"
        } else {
            fstype == "cgroup" && r.get(2).is_some_and(|o| o.split(',').any(|x| x == "memory"))
        };
        if !ok {
            return None;
        }
        Some((f.get(3)?.to_string(), PathBuf::from(f.get(4)?)))
    })
}

/// The cgroup folder of `path` (as `/proc/self/cgroup` gives it) under a
/// mount whose root is `root` at `mount`, and its ancestors up to the mount.
fn cgroup_dirs(sys_root: &Path, root: &str, mount: &Path, path: &str) -> Vec<PathBuf> {
    let rel = path.strip_prefix(root).unwrap_or(path).trim_start_matches('/');
    let base = sys_root.join(mount.strip_prefix("/").unwrap_or(mount));
    let mut dirs = vec![base.clone()];
    let mut d = base;
    for part in rel.split('/').filter(|p| !p.is_empty()) {
        d = d.join(part);
        dirs.push(d.clone());
    }
    dirs.reverse();
    dirs
}

fn read_u64(p: &Path) -> Option<u64> {
    std::fs::read_to_string(p).ok()?.trim().parse().ok()
}

/// The least room under the memory limits of this process's cgroup and its
/// ancestors (files read under `sys_root`, `/` outside tests).
pub fn cgroup_room(sys_root: &Path, proc_cgroup: &str, mountinfo: &str) -> Option<(u64, Limit)> {
    let mut best: Option<(u64, Limit)> = None;
    let mut take = |room: u64, file: PathBuf, limit_bytes: u64| {
        if best.as_ref().is_none_or(|(b, _)| room < *b) {
            best = Some((room, Limit::Cgroup { file, limit_bytes }));
        }
    };
    for line in proc_cgroup.lines() {
        let mut f = line.splitn(3, ':');
        let (Some(id), Some(ctrl), Some(path)) = (f.next(), f.next(), f.next()) else { continue };
        let v2 = id == "0" && ctrl.is_empty();
        if !v2 && !ctrl.split(',').any(|c| c == "memory") {
            continue;
        }
        let Some((root, mount)) = memory_mount(mountinfo, v2) else { continue };
        let (max_file, cur_file) =
            if v2 { ("memory.max", "memory.current") } else { ("memory.limit_in_bytes", "memory.usage_in_bytes") };
        for d in cgroup_dirs(sys_root, &root, &mount, path) {
            // "max" (v2) does not parse: no limit here.
            let Some(limit) = read_u64(&d.join(max_file)) else { continue };
            if !v2 && limit >= V1_UNLIMITED {
                continue;
            }
            let used = read_u64(&d.join(cur_file)).unwrap_or(0);
            take(limit.saturating_sub(used), d.join(max_file), limit);
        }
    }
    best
}

fn address_space_room() -> Option<u64> {
    let limits = std::fs::read_to_string("/proc/self/limits").ok()?;
    let line = limits.lines().find(|l| l.starts_with("Max address space"))?;
    let soft: u64 = line.split_whitespace().nth(3)?.parse().ok()?; // "unlimited" fails to parse
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let vm = status.lines().find(|l| l.starts_with("VmSize:"))?;
    let used: u64 = vm.split_whitespace().nth(1)?.parse::<u64>().ok()? * 1024;
    Some(soft.saturating_sub(used))
}

/// `MiB` of `bytes`, for messages.
/// The process's resident set now (`VmRSS` of `/proc/self/status`), bytes.
pub fn rss_bytes() -> Option<usize> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kib: usize = line["VmRSS:".len()..].trim().trim_end_matches("kB").trim().parse().ok()?;
    Some(kib * 1024)
}

/// The largest resident set a sampler thread (every 20 ms) saw since the
/// last [`restart_peak`]. Unlike the kernel's high-water mark, which can
/// only be reset for the whole process (and would falsify what `time` or a
/// parent reports), this is a window of our own.
static PEAK: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
static SAMPLER: std::sync::OnceLock<()> = std::sync::OnceLock::new();

/// Start a new peak window at the current resident set (the sampler thread
/// starts on first use); false where `/proc` is not there.
pub fn restart_peak() -> bool {
    let Some(now) = rss_bytes() else { return false };
    PEAK.store(now, std::sync::atomic::Ordering::Relaxed);
    SAMPLER.get_or_init(|| {
        let _ = std::thread::Builder::new().name("rss-sampler".into()).spawn(|| loop {
            if let Some(b) = rss_bytes() {
                PEAK.fetch_max(b, std::sync::atomic::Ordering::Relaxed);
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        });
    });
    true
}

/// The peak of the window [`restart_peak`] opened (with the resident set now), bytes.
pub fn window_peak_bytes() -> Option<usize> {
    let now = rss_bytes()?;
    Some(PEAK.fetch_max(now, std::sync::atomic::Ordering::Relaxed).max(now))
}

pub fn mib(bytes: usize) -> usize {
    bytes.div_ceil(1024 * 1024)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reports_some_room_on_linux() {
        if cfg!(target_os = "linux") {
            let b = available_bytes().expect("linux has /proc/meminfo");
            assert!(b > 1 << 20, "{b}");
        }
    }

    fn write(root: &Path, rel: &str, text: &str) {
        let p = root.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, text).unwrap();
    }

    #[test]
    fn a_nested_v2_cgroup_and_its_parents_limits_count_not_the_mount_roots() {
        let t = tempfile::tempdir().unwrap();
        let r = t.path();
        // Slurm's layout: the job's cgroup under the node's, the root without a limit.
        write(r, "sys/fs/cgroup/memory.max", "max\n");
        write(r, "sys/fs/cgroup/system.slice/slurmstepd.scope/memory.max", "8589934592\n");
        write(r, "sys/fs/cgroup/system.slice/slurmstepd.scope/memory.current", "1073741824\n");
        write(r, "sys/fs/cgroup/system.slice/slurmstepd.scope/job_7/memory.max", "314572800\n");
        write(r, "sys/fs/cgroup/system.slice/slurmstepd.scope/job_7/memory.current", "20971520\n");
        let cg = "0::/system.slice/slurmstepd.scope/job_7\n";
        let mi = "30 24 0:26 / /sys/fs/cgroup rw,nosuid - cgroup2 cgroup2 rw\n";
        let (room, limit) = cgroup_room(r, cg, mi).unwrap();
        assert_eq!(room, 314572800 - 20971520);
        let Limit::Cgroup { file, limit_bytes } = &limit else { panic!("{limit:?}") };
        assert_eq!(*limit_bytes, 314572800);
        assert!(file.ends_with("job_7/memory.max"), "{}", file.display());
        let room = Room { bytes: room as usize, limit };
        assert!(room.describe(room.bytes).contains("cgroup memory limit of 300 MiB"), "{}", room.describe(room.bytes));
        // A parent's tighter limit binds the child.
        write(r, "sys/fs/cgroup/system.slice/slurmstepd.scope/memory.current", "8485076992\n");
        assert_eq!(cgroup_room(r, cg, mi).unwrap().0, 100 << 20);
    }

    #[test]
    fn a_nested_v1_memory_cgroup_is_found_through_its_mount() {
        let t = tempfile::tempdir().unwrap();
        let r = t.path();
        let job = "sys/fs/cgroup/memory/process_api/abc/job_3";
        write(r, "sys/fs/cgroup/memory/memory.limit_in_bytes", "9223372036854771712\n");
        write(r, &format!("{job}/memory.limit_in_bytes"), "209715200\n");
        write(r, &format!("{job}/memory.usage_in_bytes"), "10485760\n");
        let cg = "4:memory:/process_api/abc/job_3\n3:cpuset:/\n0::/\n";
        let mi = "36 32 0:33 / /sys/fs/cgroup/memory rw,relatime - cgroup cgroup rw,memory\n\
                  42 32 0:39 / /sys/fs/cgroup/unified rw,relatime - cgroup2 cgroup2 rw\n";
        let (room, limit) = cgroup_room(r, cg, mi).unwrap();
        assert_eq!(room, 209715200 - 10485760);
        assert!(matches!(limit, Limit::Cgroup { limit_bytes: 209715200, .. }));
        // A container whose mount root is its own cgroup: the path is taken relative to it.
        let mi2 = "36 32 0:33 /process_api/abc /sys/fs/cgroup/memory rw - cgroup cgroup rw,memory\n";
        write(r, "sys/fs/cgroup/memory/job_3/memory.limit_in_bytes", "104857600\n");
        assert_eq!(cgroup_room(r, cg, mi2).unwrap().0, 104857600);
        // No limit anywhere: nothing to say.
        assert_eq!(cgroup_room(r, "4:memory:/\n", mi), None);
    }
}
