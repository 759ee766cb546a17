//! How much memory this process may still take: the smallest of the
//! system's available memory (`/proc/meminfo` MemAvailable), the cgroup's
//! limit less its usage (cgroup v2 `memory.max`, `memory.current`) and the
//! address-space limit (`ulimit -v`, from `/proc/self/limits`). Stages
//! compare their estimates against it and the configured budget before
//! allocating, so a run that cannot fit refuses with a message instead of
//! aborting in the allocator.

/// Bytes this process can still allocate, or None where nothing is known
/// (not Linux).
pub fn available_bytes() -> Option<usize> {
    let mut best: Option<u64> = None;
    let mut take = |v: Option<u64>| {
        if let Some(v) = v {
            best = Some(best.map_or(v, |b| b.min(v)));
        }
    };
    take(meminfo_available());
    take(cgroup_room());
    take(address_space_room());
    best.map(|b| b.min(usize::MAX as u64) as usize)
}

fn meminfo_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

fn cgroup_room() -> Option<u64> {
    let max = std::fs::read_to_string("/sys/fs/cgroup/memory.max").ok()?;
    let max: u64 = max.trim().parse().ok()?; // "max" (no limit) fails to parse
    let cur: u64 = std::fs::read_to_string("/sys/fs/cgroup/memory.current").ok()?.trim().parse().ok()?;
    Some(max.saturating_sub(cur))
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
pub fn mib(bytes: usize) -> usize {
    bytes.div_ceil(1024 * 1024)
}

#[cfg(test)]
mod tests {
    #[test]
    fn reports_some_room_on_linux() {
        if cfg!(target_os = "linux") {
            let b = super::available_bytes().expect("linux has /proc/meminfo");
            assert!(b > 1 << 20, "{b}");
        }
    }
}
