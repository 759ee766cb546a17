//! Atomic outputs: every file (and every output folder of a stage) is written
//! under a temporary name beside its destination and renamed into place, so
//! an interrupted or failed run never leaves a half-written output behind.

use crate::error::{IoContext, Result};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

fn temp_sibling(path: &Path, tag: &str) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = format!(".{name}.{tag}-{}", std::process::id());
    path.with_file_name(tmp)
}

/// Write `path` atomically: `fill` writes into a buffered temp file which is
/// flushed, synced and renamed over `path` only if `fill` succeeds.
pub fn write_file<F>(path: &Path, fill: F) -> Result<()>
where
    F: FnOnce(&mut dyn Write) -> Result<()>,
{
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_path(parent)?;
    }
    let tmp = temp_sibling(path, "tmp");
    let result = (|| {
        // Errors name the path the user asked for, not our temporary name.
        let file = std::fs::File::create(&tmp).with_path(path)?;
        let mut w = BufWriter::new(file);
        fill(&mut w)?;
        let file = w.into_inner().map_err(|e| crate::Error::io(path, e.into_error()))?;
        file.sync_all().with_path(path)?;
        std::fs::rename(&tmp, path).with_path(path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Remove what interrupted writers left in `root` and its subfolders (to
/// `depth` levels): files `.NAME.tmp-PID` and folders `.NAME.partial-PID`
/// (the only names [`write_file`] and [`write_dir`] make) whose process is
/// gone. Returns how many were removed.
pub fn sweep_stale(root: &Path, depth: usize) -> usize {
    let Ok(entries) = std::fs::read_dir(root) else { return 0 };
    let mut removed = 0;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let is_dir = e.file_type().is_ok_and(|t| t.is_dir());
        match stale_pid(&name) {
            Some((tag, pid)) if !process_alive(pid) => {
                let ok = match (tag, is_dir) {
                    ("tmp", false) => std::fs::remove_file(e.path()).is_ok(),
                    ("partial", true) => std::fs::remove_dir_all(e.path()).is_ok(),
                    _ => false,
                };
                removed += usize::from(ok);
            }
            None if is_dir && depth > 0 => removed += sweep_stale(&e.path(), depth - 1),
            _ => {}
        }
    }
    removed
}

/// `(tag, pid)` of a name `.NAME.TAG-PID` our writers make.
fn stale_pid(name: &str) -> Option<(&str, u32)> {
    let rest = name.strip_prefix('.')?;
    let (stem, pid) = rest.rsplit_once('-')?;
    let pid: u32 = pid.parse().ok()?;
    let (_, tag) = stem.rsplit_once('.')?;
    matches!(tag, "tmp" | "partial").then_some((tag, pid))
}

fn process_alive(pid: u32) -> bool {
    pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists()
}

/// Write bytes atomically.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    write_file(path, |w| w.write_all(bytes).with_path(path))
}

/// Build a whole output folder atomically: `fill` populates a temporary
/// sibling folder, which replaces `dir` only when `fill` succeeds.
pub fn write_dir<F, T>(dir: &Path, fill: F) -> Result<T>
where
    F: FnOnce(&Path) -> Result<T>,
{
    if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_path(parent)?;
    }
    let tmp = temp_sibling(dir, "partial");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).with_path(&tmp)?;
    }
    std::fs::create_dir_all(&tmp).with_path(dir)?;
    match fill(&tmp) {
        Ok(value) => {
            if dir.exists() {
                std::fs::remove_dir_all(dir).with_path(dir)?;
            }
            std::fs::rename(&tmp, dir).with_path(dir)?;
            Ok(value)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            Err(e)
        }
    }
}

/// `to` as a hard link of `from` (a copy where links cannot be made, e.g.
/// across file systems), replacing `to`: how a stage takes a file a
/// workflow unit wrote without copying its bytes.
pub fn link_or_copy(from: &Path, to: &Path) -> Result<()> {
    if let Some(parent) = to.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_path(parent)?;
    }
    if to.exists() {
        std::fs::remove_file(to).with_path(to)?;
    }
    if std::fs::hard_link(from, to).is_err() {
        std::fs::copy(from, to).with_path(from)?;
    }
    Ok(())
}
